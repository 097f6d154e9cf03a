//! In-process closed-loop simulation of a stereo-rig scenario (shared/scenarios/FORMAT.md,
//! "Stereo rig"): weak calibration (F from the rig's own views), affine calibration by
//! commanded translations (Ruf-Horaud Sec. 4.1), planning (Sec. 4.3-5.4) and stacked-IBVS
//! tracking, with the CSV rows of FORMAT.md.

use nalgebra::{Matrix3, Vector2, Vector3, Vector4};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::Normal;
use serde::Serialize;
use serde_json::Value;
use thiserror::Error;
use viservo_geometry::fundamental::eight_point;
use viservo_geometry::projective::{
    calibrate_plane_at_infinity, estimate_displacement, AffineCalibration, CameraPair,
};
use viservo_geometry::se3::exp_map_direct;
use viservo_geometry::{so3, GeometryError, Pose, MAX_POINTS};

use crate::error::ControlError;
use crate::stereo::law::{
    camera_twist_from_effector, stereo_ibvs, CameraFeatures, DepthTriangulator, StereoIbvsConfig,
};
use crate::stereo::scenario::{RigScenario, TrackingDepth};
use crate::stereo::task::{StereoSetpoints, StereoTask, TaskKind, TaskTiming};

/// Why a rig scenario could not be run.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum RigError {
    /// Not a valid rig scenario object (serde's message names the field).
    #[error("rig scenario is not valid: {0}")]
    Json(String),
    /// A field is out of its domain.
    #[error("scenario field `{field}`: {message}")]
    Field { field: String, message: String },
    /// A calibration, planning or control step failed.
    #[error("{stage}: {source}")]
    Control {
        stage: &'static str,
        source: ControlError,
    },
}

impl RigError {
    pub(crate) fn field(field: &str, message: &str) -> Self {
        RigError::Field {
            field: field.to_string(),
            message: message.to_string(),
        }
    }

    fn at(stage: &'static str) -> impl Fn(ControlError) -> RigError {
        move |source| RigError::Control { stage, source }
    }

    fn geometry(stage: &'static str) -> impl Fn(GeometryError) -> RigError {
        move |e| RigError::Control {
            stage,
            source: ControlError::Geometry(e),
        }
    }
}

/// Summary of a run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RigSummary {
    pub name: String,
    pub task: String,
    /// Rows written.
    pub iterations: usize,
    /// The final noise-free pixels are within `tracking.convergence_px` of the path's end.
    pub converged: bool,
    /// ||s - s*|| of the last row (normalised coordinates of the believed cameras).
    pub final_error_norm: f64,
    /// Largest distance of a noise-free pixel from its final set-point after the last step.
    pub final_setpoint_error_px: f64,
    /// Distance of the end-effector from its goal pose (metres) and the rotation left (deg).
    pub final_translation_error_m: f64,
    pub final_rotation_error_deg: f64,
    /// Distinct target points that left the image of either camera at some iteration (the
    /// simulated cameras still see them; a real one would not).
    pub points_left_image: usize,
    /// sigma2/sigma1 of the stacked H0 of the affine calibration.
    pub plane_at_infinity_residual: f64,
    /// Why the loop stopped early, if it did.
    pub stopped: Option<String>,
}

/// What a run produced (the same CSV shape as the monocular simulator).
#[derive(Debug, Clone)]
pub struct RigRunOutput {
    pub header: Vec<String>,
    /// One row per iteration; `None` is an empty field (a point behind a camera).
    pub rows: Vec<Vec<Option<f64>>>,
    pub summary: RigSummary,
}

impl RigRunOutput {
    /// Writes the CSV text: the header, then one line per row, empty fields for `None`, numbers
    /// in Rust's shortest round-trip form (the format of the monocular simulator).
    pub fn write_csv<W: std::io::Write>(&self, w: &mut W) -> std::io::Result<()> {
        writeln!(w, "{}", self.header.join(","))?;
        let mut line = String::new();
        for row in &self.rows {
            line.clear();
            for (i, v) in row.iter().enumerate() {
                if i > 0 {
                    line.push(',');
                }
                if let Some(v) = v {
                    use std::fmt::Write as _;
                    let _ = write!(line, "{v}");
                }
            }
            writeln!(w, "{line}")?;
        }
        Ok(())
    }
}

/// Everything perception and planning produce before the loop starts.
#[derive(Debug, Clone)]
pub struct PreparedTask {
    /// The weak calibration of the rig (in the believed-normalised image coordinates).
    pub fundamental: Matrix3<f64>,
    pub pair: CameraPair,
    pub calibration: AffineCalibration,
    pub task: StereoTask,
    /// The taught goal images (noise-free), believed-normalised.
    pub goal_left: Vec<Vector2<f64>>,
    pub goal_right: Vec<Vector2<f64>>,
}

/// The measurement source of a run: the scenario's truth plus seeded pixel noise.
struct Sensor<'a> {
    scenario: &'a RigScenario,
    rng: ChaCha8Rng,
    normal: Option<Normal<f64>>,
}

impl<'a> Sensor<'a> {
    fn new(scenario: &'a RigScenario) -> Result<Self, RigError> {
        let normal = if scenario.noise_px > 0.0 {
            Some(
                Normal::new(0.0, scenario.noise_px)
                    .map_err(|_| RigError::field("noise_px", "invalid"))?,
            )
        } else {
            None
        };
        Ok(Self {
            scenario,
            rng: ChaCha8Rng::seed_from_u64(scenario.seed),
            normal,
        })
    }

    /// Observes every target point in camera `cam` at the rig pose eMo.
    fn observe(
        &mut self,
        cam: usize,
        e_m_o: &Pose,
        out: &mut [Vector2<f64>],
    ) -> Result<(), RigError> {
        for (i, x) in self.scenario.target_points.iter().enumerate() {
            out[i] = self.observe_point(cam, e_m_o, x).ok_or(RigError::Control {
                stage: "measurement",
                source: ControlError::BehindCamera { index: i },
            })?;
        }
        Ok(())
    }

    /// The mean of `frames` observations of every target point (the rig at rest).
    fn observe_mean(
        &mut self,
        cam: usize,
        e_m_o: &Pose,
        frames: usize,
        out: &mut [Vector2<f64>],
    ) -> Result<(), RigError> {
        let mut one = vec![Vector2::zeros(); out.len()];
        out.fill(Vector2::zeros());
        for _ in 0..frames {
            self.observe(cam, e_m_o, &mut one)?;
            for (o, x) in out.iter_mut().zip(&one) {
                *o += x / frames as f64;
            }
        }
        Ok(())
    }

    fn observe_point(
        &mut self,
        cam: usize,
        e_m_o: &Pose,
        x: &Vector3<f64>,
    ) -> Option<Vector2<f64>> {
        let noise = self.normal.as_ref().map(|n| (&mut self.rng, n));
        self.scenario.observe(cam, e_m_o, x, noise)
    }
}

/// eMo after the end-effector translates by `d` (its own frame): e'Mo = [I | -d] eMo.
fn translated(e_m_o: &Pose, d: &Vector3<f64>) -> Pose {
    Pose::new(Matrix3::identity(), -d).compose(e_m_o)
}

fn triangulate(
    pair: &CameraPair,
    l: &[Vector2<f64>],
    r: &[Vector2<f64>],
) -> Result<Vec<Vector4<f64>>, RigError> {
    let mut buf = [Vector4::zeros(); MAX_POINTS];
    let n = pair
        .triangulate_all(l, r, &mut buf)
        .map_err(RigError::geometry("triangulation"))?;
    Ok(buf[..n].to_vec())
}

/// Perception and planning: F from the views of the calibration (Sec. 2.4), the plane at
/// infinity from the commanded translations (Sec. 4.1), the start, goal and centre
/// reconstructions, and the task (Sec. 4.3-5).
pub fn prepare(scenario: &RigScenario) -> Result<PreparedTask, RigError> {
    let mut sensor = Sensor::new(scenario)?;
    prepare_with(scenario, &mut sensor)
}

fn prepare_with(scenario: &RigScenario, sensor: &mut Sensor) -> Result<PreparedTask, RigError> {
    let n = scenario.target_points.len();
    let mut views = Vec::with_capacity(1 + scenario.calibration_translations.len());
    for pose in std::iter::once(scenario.initial).chain(
        scenario
            .calibration_translations
            .iter()
            .map(|d| translated(&scenario.initial, d)),
    ) {
        let (mut l, mut r) = (vec![Vector2::zeros(); n], vec![Vector2::zeros(); n]);
        let visible = scenario.target_points.iter().all(|x| {
            scenario.cameras.iter().enumerate().all(|(cam, c)| {
                scenario
                    .pixel(cam, &pose, x)
                    .is_some_and(|p| p.x >= 0.0 && p.y >= 0.0 && p.x <= c.width && p.y <= c.height)
            })
        });
        if !visible {
            return Err(RigError::field(
                "affine_calibration.translations",
                "a target point leaves the image at a calibration pose",
            ));
        }
        sensor.observe_mean(0, &pose, scenario.calibration_frames, &mut l)?;
        sensor.observe_mean(1, &pose, scenario.calibration_frames, &mut r)?;
        views.push((l, r));
    }
    // The taught goal images: noise-free projections at the goal pose.
    let (mut goal_left, mut goal_right) = (vec![Vector2::zeros(); n], vec![Vector2::zeros(); n]);
    for (i, x) in scenario.target_points.iter().enumerate() {
        let behind = || RigError::field("desired_rig_pose", "a target point is behind a camera");
        goal_left[i] = scenario
            .observe(0, &scenario.desired, x, None)
            .ok_or_else(behind)?;
        goal_right[i] = scenario
            .observe(1, &scenario.desired, x, None)
            .ok_or_else(behind)?;
    }
    // The centre point is observed like a feature (a marked point) at the start.
    let behind = || RigError::field("task.centre", "the centre point is behind a camera");
    let cl = sensor
        .observe_point(0, &scenario.initial, &scenario.centre)
        .ok_or_else(behind)?;
    let cr = sensor
        .observe_point(1, &scenario.initial, &scenario.centre)
        .ok_or_else(behind)?;
    let measured = MeasuredViews {
        views: &views,
        start_view: 0,
        goal_left: &goal_left,
        goal_right: &goal_right,
        centre: (cl, cr),
    };
    plan_from_views(&measured, scenario.task, scenario.timing)
}

/// One stereo view: the (left, right) images of the target points.
pub type StereoView = (Vec<Vector2<f64>>, Vec<Vector2<f64>>);

/// What the rig measured before a task: the rest views of the affine calibration and the goal.
#[derive(Debug, Clone, Copy)]
pub struct MeasuredViews<'a> {
    /// (left, right) images of the target points (believed-normalised, same order in every
    /// view) at rest: view 0, then one after each commanded pure translation of the rig.
    pub views: &'a [StereoView],
    /// The view the task starts from (where the rig is when tracking begins).
    pub start_view: usize,
    /// The goal images, same points and order.
    pub goal_left: &'a [Vector2<f64>],
    pub goal_right: &'a [Vector2<f64>],
    /// The centre point's images (left, right) at the start view.
    pub centre: (Vector2<f64>, Vector2<f64>),
}

/// Perception and planning from measured views (the simulator's teleported views or the
/// daemon's rest views): F from all views (Sec. 2.4; the rig is rigid, so every view constrains
/// the same F), the canonical pair, the plane at infinity from the displacements view 0 ->
/// view k, which are pure translations (Sec. 4.1), the start, goal and centre reconstructions
/// and the task (Sec. 4.3-5).
pub fn plan_from_views(
    measured: &MeasuredViews,
    kind: TaskKind,
    timing: TaskTiming,
) -> Result<PreparedTask, RigError> {
    let views = measured.views;
    if views.len() < 2 || measured.start_view >= views.len() {
        return Err(RigError::field(
            "affine_calibration.translations",
            "needs at least one translation view and a start view among the views",
        ));
    }
    let n = views[0].0.len();
    if n == 0
        || views.iter().any(|(l, r)| l.len() != n || r.len() != n)
        || measured.goal_left.len() != n
        || measured.goal_right.len() != n
    {
        return Err(RigError::field(
            "views",
            "every view and the goal must have the same points in both cameras",
        ));
    }
    let (mut all_l, mut all_r) = (Vec::new(), Vec::new());
    for (l, r) in views.iter().take((MAX_POINTS / n).max(1)) {
        all_l.extend_from_slice(l);
        all_r.extend_from_slice(r);
    }
    let fundamental =
        eight_point(&all_l, &all_r).map_err(RigError::geometry("fundamental matrix"))?;
    let pair =
        CameraPair::from_fundamental(&fundamental).map_err(RigError::geometry("camera pair"))?;
    let origin = triangulate(&pair, &views[0].0, &views[0].1)?;
    let mut translations = Vec::with_capacity(views.len() - 1);
    for (l, r) in &views[1..] {
        let moved = triangulate(&pair, l, r)?;
        translations.push(
            estimate_displacement(&origin, &moved)
                .map_err(RigError::geometry("calibration displacement"))?,
        );
    }
    let calibration = calibrate_plane_at_infinity(&translations)
        .map_err(RigError::geometry("plane at infinity"))?;
    let (sl, sr) = &views[measured.start_view];
    let start = triangulate(&pair, sl, sr)?;
    let goal = triangulate(&pair, measured.goal_left, measured.goal_right)?;
    let (cl, cr) = measured.centre;
    let centre = pair
        .triangulate(&cl, &cr)
        .map_err(RigError::geometry("centre point"))?;
    let task = StereoTask::plan(
        kind,
        timing,
        &pair,
        &calibration.plane_at_infinity,
        &start,
        &goal,
        &centre,
    )
    .map_err(RigError::at("planning"))?;
    Ok(PreparedTask {
        fundamental,
        pair,
        calibration,
        task,
        goal_left: measured.goal_left.to_vec(),
        goal_right: measured.goal_right.to_vec(),
    })
}

fn task_name(kind: TaskKind) -> &'static str {
    match kind {
        TaskKind::Translation => "translation",
        TaskKind::RotationFirst => "rotation-first",
        TaskKind::RotationLast => "rotation-last",
    }
}

fn header(n: usize) -> Vec<String> {
    let mut h: Vec<String> = [
        "iter", "t", "tx", "ty", "tz", "tux", "tuy", "tuz", "vx", "vy", "vz", "wx", "wy", "wz",
        "err_norm",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    for suffix in ["", "s"] {
        for cam in ["l", "r"] {
            for i in 0..n {
                h.push(format!("{cam}_u{suffix}{i}"));
                h.push(format!("{cam}_v{suffix}{i}"));
            }
        }
    }
    h
}

/// Runs a scenario with a "rig" field (FORMAT.md, "Stereo rig") in closed loop.
pub fn run_rig_scenario(json: &Value) -> Result<RigRunOutput, RigError> {
    let scenario = RigScenario::from_json(json)?;
    run(&scenario)
}

/// Runs a parsed rig scenario.
pub fn run(scenario: &RigScenario) -> Result<RigRunOutput, RigError> {
    let mut sensor = Sensor::new(scenario)?;
    let prepared = prepare_with(scenario, &mut sensor)?;
    let task = &prepared.task;
    let tr = scenario.tracking;
    let n = scenario.target_points.len();
    let [left_cam, right_cam] = &scenario.cameras;
    let config = StereoIbvsConfig {
        gain: tr.gain,
        feedforward: tr.feedforward,
        left_twist: camera_twist_from_effector(&left_cam.mount_estimate),
        right_twist: camera_twist_from_effector(&right_cam.mount_estimate),
    };
    let depths = DepthTriangulator::new(&left_cam.mount_estimate, &right_cam.mount_estimate);
    let iterations = ((task.duration() + tr.settle) / tr.dt).ceil() as usize + 1;
    let mut rows = Vec::with_capacity(iterations);
    let mut pose = scenario.initial;
    let mut sp = Box::<StereoSetpoints>::default();
    let (mut cur_l, mut cur_r) = (vec![Vector2::zeros(); n], vec![Vector2::zeros(); n]);
    let (mut zl, mut zr) = (Box::new([0.0; MAX_POINTS]), Box::new([0.0; MAX_POINTS]));
    let mut stopped = None;
    let mut left_image = vec![false; n];
    let mut last_err = f64::NAN;
    for k in 0..iterations {
        let t = k as f64 * tr.dt;
        let step = (|| -> Result<_, RigError> {
            sensor.observe(0, &pose, &mut cur_l)?;
            sensor.observe(1, &pose, &mut cur_r)?;
            task.sample(t, &mut sp)
                .map_err(RigError::at("set-points"))?;
            match tr.depth {
                TrackingDepth::Stereo => {
                    depths.depths(&cur_l, &cur_r, tr.depth_estimate, &mut zl, &mut zr)
                }
                TrackingDepth::Constant => {
                    zl.fill(tr.depth_estimate);
                    zr.fill(tr.depth_estimate);
                }
            }
            let left = CameraFeatures {
                current: &cur_l,
                desired: &sp.left[..n],
                desired_dot: &sp.left_dot[..n],
                depth: &zl[..n],
            };
            let right = CameraFeatures {
                current: &cur_r,
                desired: &sp.right[..n],
                desired_dot: &sp.right_dot[..n],
                depth: &zr[..n],
            };
            stereo_ibvs(&config, &left, &right).map_err(RigError::at("tracking law"))
        })();
        let (v, err) = match step {
            Ok(x) => x,
            Err(e) => {
                stopped = Some(format!("iteration {k}: {e}"));
                break;
            }
        };
        last_err = err;
        let mut row = Vec::with_capacity(15 + 8 * n);
        row.push(Some(k as f64));
        row.push(Some(t));
        row.extend(
            pose.translation
                .iter()
                .chain(pose.theta_u().iter())
                .map(|v| Some(*v)),
        );
        row.extend(v.iter().map(|x| Some(*x)));
        row.push(Some(err));
        for (cam, c) in scenario.cameras.iter().enumerate() {
            for (i, x) in scenario.target_points.iter().enumerate() {
                let p = scenario.pixel(cam, &pose, x);
                let inside = p
                    .is_some_and(|p| p.x >= 0.0 && p.y >= 0.0 && p.x <= c.width && p.y <= c.height);
                left_image[i] |= !inside;
                row.push(p.map(|p| p.x));
                row.push(p.map(|p| p.y));
            }
        }
        for (cam, s) in [(0, &sp.left), (1, &sp.right)] {
            for m in &s[..n] {
                let p = scenario.to_pixel(cam, m);
                row.push(Some(p.x));
                row.push(Some(p.y));
            }
        }
        rows.push(row);
        pose = exp_map_direct(&v, tr.dt).inverse().compose(&pose);
    }
    // Final state against the end of the path and against the goal pose.
    task.sample(task.duration(), &mut sp)
        .map_err(RigError::at("set-points"))?;
    let mut setpoint_err: f64 = 0.0;
    for (cam, s) in [(0, &sp.left), (1, &sp.right)] {
        for (i, x) in scenario.target_points.iter().enumerate() {
            let d = match scenario.pixel(cam, &pose, x) {
                Some(p) => (p - scenario.to_pixel(cam, &s[i])).norm(),
                None => f64::INFINITY,
            };
            setpoint_err = setpoint_err.max(d);
        }
    }
    let residual = scenario.desired.compose(&pose.inverse());
    let summary = RigSummary {
        name: scenario.name.clone(),
        task: task_name(scenario.task).to_string(),
        iterations: rows.len(),
        converged: stopped.is_none() && setpoint_err < tr.convergence_px,
        final_error_norm: last_err,
        final_setpoint_error_px: setpoint_err,
        final_translation_error_m: residual.translation.norm(),
        final_rotation_error_deg: so3::angle(&residual.rotation).to_degrees(),
        points_left_image: left_image.iter().filter(|&&b| b).count(),
        plane_at_infinity_residual: prepared.calibration.rank_one_residual,
        stopped,
    };
    Ok(RigRunOutput {
        header: header(n),
        rows,
        summary,
    })
}
