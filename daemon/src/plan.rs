//! Planning on the goal thread from what a daemon has: the goal image, the newest frame of the
//! camera (the initial image), K-hat, the image size, d-hat* and the goal's relay images. The
//! daemon knows neither the target's 3D model nor any true pose, so plans are built by
//! `viservo_control::planner::build_plan_from_images`: G_inf is estimated from the images
//! (Mezouar-Chaumette Sec. 3-5 define the plan from images, G_inf and d-hat* only).

use nalgebra::Vector2;
use viservo_control::planner::{
    build_plan_from_images, Criterion, GinfSource, PathForm, Plan, PlanContext, PlannerKind,
    PlannerSpec, PotentialSpec,
};
use viservo_control::ControlError;
use viservo_protocol::goal::INDEX_DEFAULT;
use viservo_protocol::{FeatureFrame, GoalSpec, ImagePoints, MezouarCriterion, RejectCode};

use crate::task::{Rejection, TaskDefaults};

/// A validated goal's planning inputs (the goal's own points are already checked).
pub struct PlanRequest<'a> {
    pub spec: &'a GoalSpec,
    pub defaults: &'a TaskDefaults,
    /// Not `None` (the caller dispatches on it).
    pub planner: viservo_protocol::PlannerKind,
    /// Goal ids and pixels, in the task's point order.
    pub goal_px: &'a [(u32, f64, f64)],
    /// d-hat* (m).
    pub depth: f64,
    pub duration_s: f64,
}

/// The pixels of `image` in the order of `goal_px` (by feature id); `what` names the image.
fn in_goal_order(
    points: &[viservo_protocol::FeaturePoint],
    goal_px: &[(u32, f64, f64)],
    what: &str,
    code: RejectCode,
) -> Result<Vec<Vector2<f64>>, Rejection> {
    goal_px
        .iter()
        .map(|&(id, _, _)| {
            let p = points
                .iter()
                .find(|p| p.id == id && p.is_valid())
                .ok_or_else(|| {
                    Rejection::new(code, format!("goal point id {id} is not visible in {what}"))
                })?;
            if p.u.is_finite() && p.v.is_finite() {
                Ok(Vector2::new(p.u, p.v))
            } else {
                Err(Rejection::new(
                    code,
                    format!("goal point id {id} is not finite in {what}"),
                ))
            }
        })
        .collect()
}

/// Builds the plan of a goal from the current view (`None` when the daemon has no fresh frame
/// of the goal's camera).
pub fn plan_from_view(
    req: &PlanRequest<'_>,
    view: Option<&FeatureFrame>,
) -> Result<Box<dyn Plan>, Rejection> {
    use RejectCode as R;
    let o = &req.spec.options;
    let view = view.ok_or_else(|| {
        Rejection::new(
            R::TaskFailed,
            format!(
                "no recent frame of camera {}: a plan starts from the current image",
                req.defaults.camera_id
            ),
        )
    })?;
    let initial = in_goal_order(
        view.points(),
        req.goal_px,
        "the current image",
        R::TaskFailed,
    )?;
    let desired: Vec<Vector2<f64>> = req
        .goal_px
        .iter()
        .map(|&(_, u, v)| Vector2::new(u, v))
        .collect();
    let relays = req
        .spec
        .relays()
        .iter()
        .enumerate()
        .map(|(i, r): (usize, &ImagePoints)| {
            in_goal_order(
                r.points(),
                req.goal_px,
                &format!("relay image {i}"),
                R::InvalidValue,
            )
        })
        .collect::<Result<Vec<_>, _>>()?;
    let criterion = match MezouarCriterion::from_u32(o.criterion) {
        Some(MezouarCriterion::Acceleration) => Criterion::Acceleration,
        _ => Criterion::Energy,
    };
    let kind = match req.planner {
        viservo_protocol::PlannerKind::Mezouar => PlannerKind::Mezouar,
        viservo_protocol::PlannerKind::Potential => PlannerKind::Potential,
        viservo_protocol::PlannerKind::Relay => PlannerKind::Relay,
        viservo_protocol::PlannerKind::None => {
            return Err(Rejection::new(R::InvalidValue, "no planner was asked for"))
        }
    };
    let spec = PlannerSpec {
        kind,
        criterion: Some(criterion),
        duration: req.duration_s,
        path: PathForm::Straight,
        ginf: GinfSource::Estimated,
        // No arm model in a goal: the potential field keeps the points in the image only.
        potential: (kind == PlannerKind::Potential).then(PotentialSpec::default),
        relays: Vec::new(),
    };
    let reference_points = if o.reference_points == [INDEX_DEFAULT; 3] {
        None // the planner picks the plane's points
    } else if o
        .reference_points
        .iter()
        .all(|&r| (r as usize) < desired.len())
    {
        Some(o.reference_points.map(|r| r as usize))
    } else {
        return Err(Rejection::new(
            R::InvalidValue,
            format!(
                "reference points {:?} out of 0..{}",
                o.reference_points,
                desired.len()
            ),
        ));
    };
    let ctx = PlanContext::from_images(
        req.defaults.camera,
        req.defaults.image_size,
        initial,
        desired,
        req.depth,
        reference_points,
    );
    build_plan_from_images(&spec, &ctx, &relays).map_err(|e| {
        let code = match e {
            ControlError::InvalidParameter { .. }
            | ControlError::NotFinite { .. }
            | ControlError::TooFewFeatures { .. } => R::InvalidValue,
            _ => R::TaskFailed,
        };
        Rejection::new(code, format!("the {} planner failed: {e}", kind_name(kind)))
    })
}

fn kind_name(kind: PlannerKind) -> &'static str {
    match kind {
        PlannerKind::Mezouar => "mezouar",
        PlannerKind::Potential => "potential",
        PlannerKind::Relay => "relay",
    }
}
