//! Planning on the goal thread from what a daemon has: the goal image, the newest frame of the
//! camera (the initial image), K-hat, the image size, d-hat* and the goal's relay images. The
//! daemon knows neither the target's 3D model nor any true pose, so plans are built by
//! `viservo_control::planner::build_plan_from_images`: G_inf is estimated from the images
//! (Mezouar-Chaumette Sec. 3-5 define the plan from images, G_inf and d-hat* only).

use nalgebra::Vector2;
use viservo_control::planner::{
    build_plan_from_images, ArmSpec, Criterion, GinfSource, PathForm, Plan, PlanContext,
    PlannerKind, PlannerSpec, PoseSpec, PotentialSpec,
};
use viservo_control::ControlError;
use viservo_protocol::goal::INDEX_DEFAULT;
use viservo_protocol::{FeatureFrame, GoalSpec, ImagePoints, MezouarCriterion, RejectCode};

use crate::task::{Rejection, TaskDefaults};

/// The arm the daemon's `[arm]` section names (model and hand-eye mount): with a joint state,
/// the potential planner adds the joint-limit force (Mezouar eq. 41).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmDefaults {
    /// A model name of `viservo_control::arm::Arm::by_name`.
    pub model: &'static str,
    /// eMc.
    pub hand_eye: PoseSpec,
}

/// The arm's joint angles the goal thread last received, with their age check done.
pub type JointAngles = viservo_control::arm::Joints;

/// Checks `options.planner_flags` against the planner (unknown bits, and a flag meant for
/// another planner, are refused).
pub fn check_planner_flags(
    flags: u32,
    planner: viservo_protocol::PlannerKind,
) -> Result<(), Rejection> {
    use viservo_protocol::goal::planner_flags as F;
    use viservo_protocol::PlannerKind as P;
    if flags & !F::ALL != 0 {
        return Err(Rejection::new(
            RejectCode::UnknownValue,
            format!("unknown planner flags {:#x}", flags & !F::ALL),
        ));
    }
    if flags & F::JOINT_LIMITS != 0 && planner != P::Potential {
        return Err(Rejection::new(
            RejectCode::Unsupported,
            "joint limits are a force of the potential planner (Mezouar Sec. 8)",
        ));
    }
    if flags & F::GINF_SELF_CALIBRATED != 0 && planner != P::Mezouar {
        return Err(Rejection::new(
            RejectCode::Unsupported,
            "a self-calibrated G_inf is implemented for the mezouar planner only",
        ));
    }
    if flags & F::RELAYS_FROM_LIBRARY != 0 {
        let reason = if planner == P::Relay {
            "relays from the library are retrieved by the goal service (with its library)"
        } else {
            "relays from the library need the relay planner"
        };
        return Err(Rejection::new(RejectCode::Unsupported, reason));
    }
    Ok(())
}

/// The potential planner's arm: `None` when the goal does not ask for joint limits; a
/// `NoJointState` rejection when it asks and the daemon has no arm model or no joint state.
fn potential_arm(
    flags: u32,
    arm: Option<&ArmDefaults>,
    joints: Option<&JointAngles>,
) -> Result<Option<ArmSpec>, Rejection> {
    if flags & viservo_protocol::goal::planner_flags::JOINT_LIMITS == 0 {
        return Ok(None);
    }
    let arm = arm.ok_or_else(|| {
        Rejection::new(
            RejectCode::NoJointState,
            "joint limits asked, but the daemon knows no arm (config [arm] model = \"none\")",
        )
    })?;
    let joints = joints.ok_or_else(|| {
        Rejection::new(
            RejectCode::NoJointState,
            "joint limits asked, but no recent joint state of the arm was received \
             (a free-flying camera publishes none)",
        )
    })?;
    Ok(Some(ArmSpec {
        model: arm.model.to_owned(),
        initial_joints: *joints,
        hand_eye: Some(arm.hand_eye),
    }))
}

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
    /// The newest joint state of the arm (potential planner with joint limits).
    pub joints: Option<&'a JointAngles>,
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
        // G_inf from the images: Faugeras-Lustman with K-hat, or with K-hat's focal lengths
        // self-calibrated first (the goal's GINF_SELF_CALIBRATED flag).
        ginf: if o.planner_flags & viservo_protocol::goal::planner_flags::GINF_SELF_CALIBRATED != 0
        {
            GinfSource::SelfCalibrated
        } else {
            GinfSource::Estimated
        },
        // Without joint limits the potential field keeps the points in the image only.
        potential: if kind == PlannerKind::Potential {
            Some(PotentialSpec {
                arm: potential_arm(o.planner_flags, req.defaults.arm.as_ref(), req.joints)?,
                ..PotentialSpec::default()
            })
        } else {
            None
        },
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

#[cfg(test)]
mod tests {
    use super::*;
    use viservo_protocol::goal::planner_flags as F;
    use viservo_protocol::PlannerKind as P;

    #[test]
    fn a_self_calibrated_ginf_is_accepted_for_the_mezouar_planner_only() {
        assert!(check_planner_flags(F::GINF_SELF_CALIBRATED, P::Mezouar).is_ok());
        for planner in [P::Potential, P::Relay, P::None] {
            let r = check_planner_flags(F::GINF_SELF_CALIBRATED, planner).unwrap_err();
            assert_eq!(r.code, RejectCode::Unsupported, "{planner:?}");
        }
        let r = check_planner_flags(1 << 7, P::Mezouar).unwrap_err();
        assert_eq!(r.code, RejectCode::UnknownValue);
    }
}
