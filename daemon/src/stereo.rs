//! Ruf-Horaud stereo goals in the daemon: the `[stereo]` configuration (the rig's second
//! camera), the validation of a stereo goal, and the goal-thread side of its planning.
//!
//! A stereo goal runs as a state machine in the servo cycle (`stereo_task.rs`): the affine
//! calibration of Ruf-Horaud Sec. 4.1 (commanded pure translations of the rig, rest views
//! averaged over a few stereo frames), then planning OFF the servo thread (the views go to the
//! goal thread in a preallocated box through a bounded channel and come back with the plan:
//! F, the canonical camera pair, the plane at infinity, the start / goal / centre
//! reconstructions and the task, by `control::stereo::plan_from_views`, the code the
//! in-process simulator runs), then stacked-IBVS tracking of both cameras' set-points.

use crossbeam::channel::{bounded, Receiver, Sender};
use nalgebra::{Vector2, Vector3};
use serde::{Deserialize, Serialize};
use viservo_control::law::saturation::Saturation;
use viservo_control::stereo::{
    plan_from_views, MeasuredViews, RigError, StereoTask, TaskKind, TaskTiming, VelocityProfile,
};
use viservo_control::ControlError;
use viservo_geometry::{CameraIntrinsics, Pose};
use viservo_protocol::goal::INDEX_DEFAULT;
use viservo_protocol::{
    GoalSpec, RejectCode, StereoProfileKind, StereoTaskKind, MAX_CAMERAS, MAX_FRAME_POINTS,
};

use crate::stereo_task::{StereoServo, StereoServoConfig};
use crate::task::{option_or, Rejection, Task, TaskDefaults};

/// Commanded calibration translations a configuration may list (views = translations + 1).
pub const MAX_TRANSLATIONS: usize = 4;
/// Rest views of a calibration: the first one and one per translation.
pub const MAX_VIEWS: usize = MAX_TRANSLATIONS + 1;
/// Points a stereo goal needs: eight for the weak calibration (eight-point F, Ruf-Horaud
/// Sec. 2.4) from one view, and more than the five of the 4x4 DLT (eq. 5).
pub const STEREO_MIN_POINTS: usize = 8;

/// A pose in the TOML (translation m, theta-u rad).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseSection {
    pub t: [f64; 3],
    pub theta_u: [f64; 3],
}

/// `[stereo]` of config/daemon.toml: what the image-based tracking law needs of the rig's
/// second camera, and the affine calibration's motions. Everything else (F, the plane at
/// infinity, the reconstructions) is measured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StereoSection {
    /// Frames of this camera id are the rig's second camera.
    #[serde(default = "default_second_id")]
    pub camera_id: u32,
    /// K-hat of the second camera (pixels).
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    #[serde(default)]
    pub skew: f64,
    /// Approximate pose of the second camera in the first camera's frame (the rig frame,
    /// where the screw is expressed): only the tracking law's cVe and its depths use it.
    pub c0_m_c1: PoseSection,
    /// Pure translations of the rig (m, rig frame) from its start pose, one rest view each
    /// (Ruf-Horaud Sec. 4.1); the rig moves start -> t1 -> t2 ... and the task starts at the
    /// last one. 2..=4, not parallel.
    #[serde(default = "default_translations")]
    pub translations: Vec<[f64; 3]>,
    /// Seconds each calibration move lasts (constant velocity).
    #[serde(default = "default_move_s")]
    pub move_s: f64,
    /// Seconds of rest before a view's frames are averaged.
    #[serde(default = "default_settle_s")]
    pub settle_s: f64,
    /// Stereo frames averaged per rest view.
    #[serde(default = "default_frames")]
    pub frames: u32,
}

fn default_second_id() -> u32 {
    1
}
fn default_translations() -> Vec<[f64; 3]> {
    vec![[0.1, 0.0, 0.0], [0.0, 0.08, 0.0]]
}
fn default_move_s() -> f64 {
    1.0
}
fn default_settle_s() -> f64 {
    0.2
}
fn default_frames() -> u32 {
    20
}

impl StereoSection {
    /// Domain checks; the error names the field.
    pub fn validate(&self, first_camera_id: u32) -> Result<(), (&'static str, String)> {
        let positive = |v: f64| v.is_finite() && v > 0.0;
        if self.camera_id as usize >= MAX_CAMERAS || self.camera_id == first_camera_id {
            return Err((
                "stereo.camera_id",
                format!("must be 0 or 1 and differ from camera.id ({first_camera_id})"),
            ));
        }
        if let Err(e) = self.intrinsics() {
            return Err(("stereo.fx", e.to_string()));
        }
        let p = &self.c0_m_c1;
        if !p.t.iter().chain(&p.theta_u).all(|v| v.is_finite()) {
            return Err(("stereo.c0_m_c1", "must be finite".into()));
        }
        let n = self.translations.len();
        if !(2..=MAX_TRANSLATIONS).contains(&n) {
            return Err((
                "stereo.translations",
                format!("{n} translations: 2..={MAX_TRANSLATIONS} are accepted"),
            ));
        }
        let d: Vec<Vector3<f64>> = self
            .translations
            .iter()
            .map(|t| Vector3::from(*t))
            .collect();
        if d.iter()
            .any(|t| !t.iter().all(|v| v.is_finite()) || t.norm() < 1e-3)
        {
            return Err((
                "stereo.translations",
                "each translation must be finite and at least 1 mm".into(),
            ));
        }
        // The plane at infinity needs two independent directions (Sec. 4.1, eq. 19-22).
        if !d
            .iter()
            .skip(1)
            .any(|t| t.cross(&d[0]).norm() > 0.05 * t.norm() * d[0].norm())
        {
            return Err((
                "stereo.translations",
                "all translations are parallel: the plane at infinity needs two directions".into(),
            ));
        }
        if !positive(self.move_s) {
            return Err(("stereo.move_s", "must be finite and > 0 s".into()));
        }
        if !(self.settle_s.is_finite() && self.settle_s >= 0.0) {
            return Err(("stereo.settle_s", "must be finite and >= 0 s".into()));
        }
        if self.frames == 0 || self.frames > 10_000 {
            return Err(("stereo.frames", "must be in 1..=10000".into()));
        }
        Ok(())
    }

    fn intrinsics(&self) -> Result<CameraIntrinsics, viservo_geometry::GeometryError> {
        CameraIntrinsics::new(self.fx, self.fy, self.cx, self.cy, self.skew)
    }

    /// The fixed-size form the servo thread uses (call on a validated section).
    pub fn defaults(&self) -> Result<StereoDefaults, ControlError> {
        let mut translations = [Vector3::zeros(); MAX_TRANSLATIONS];
        let n = self.translations.len().min(MAX_TRANSLATIONS);
        for (slot, t) in translations.iter_mut().zip(&self.translations) {
            *slot = Vector3::from(*t);
        }
        Ok(StereoDefaults {
            camera_id: self.camera_id,
            camera: self.intrinsics()?,
            c0_m_c1: Pose::from_translation_theta_u(
                &Vector3::from(self.c0_m_c1.t),
                &Vector3::from(self.c0_m_c1.theta_u),
            ),
            translations,
            n_translations: n,
            move_ns: (self.move_s * 1e9) as u64,
            settle_ns: (self.settle_s * 1e9) as u64,
            frames: self.frames,
        })
    }
}

/// The validated `[stereo]` section, fixed-size.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StereoDefaults {
    pub camera_id: u32,
    pub camera: CameraIntrinsics,
    pub c0_m_c1: Pose,
    pub translations: [Vector3<f64>; MAX_TRANSLATIONS],
    pub n_translations: usize,
    pub move_ns: u64,
    pub settle_ns: u64,
    pub frames: u32,
}

/// The rest views of a calibration, filled by the servo thread, and the plan the goal thread
/// answers with. Allocated once per goal (on the goal thread) and moved back and forth, so the
/// servo thread never allocates or frees it.
pub struct CalibrationViews {
    /// Points per image (the goal's, in the goal's order).
    pub n: usize,
    /// Views filled.
    pub n_views: usize,
    /// Sums, then (once a view is complete) means of the normalised images.
    pub left: [[Vector2<f64>; MAX_FRAME_POINTS]; MAX_VIEWS],
    pub right: [[Vector2<f64>; MAX_FRAME_POINTS]; MAX_VIEWS],
    /// The goal thread's answer.
    pub plan: Option<Result<StereoTask, ControlError>>,
}

impl CalibrationViews {
    pub fn new(n: usize) -> Box<Self> {
        Box::new(Self {
            n,
            n_views: 0,
            left: [[Vector2::zeros(); MAX_FRAME_POINTS]; MAX_VIEWS],
            right: [[Vector2::zeros(); MAX_FRAME_POINTS]; MAX_VIEWS],
            plan: None,
        })
    }
}

/// The goal thread's end of a stereo task's planning: receives the views, plans, answers.
pub struct StereoPlanner {
    requests: Receiver<Box<CalibrationViews>>,
    replies: Sender<Box<CalibrationViews>>,
    kind: TaskKind,
    timing: TaskTiming,
    goal_left: Vec<Vector2<f64>>,
    goal_right: Vec<Vector2<f64>>,
    centre_index: usize,
}

impl StereoPlanner {
    /// Plans if the servo thread has sent its views; true when it answered.
    pub fn poll(&mut self) -> bool {
        let Ok(mut views) = self.requests.try_recv() else {
            return false;
        };
        let started = std::time::Instant::now();
        let plan = self.plan(&views);
        let ms = started.elapsed().as_secs_f64() * 1e3;
        match &plan {
            Ok(_) => tracing::info!(ms, "stereo task planned from the calibration views"),
            Err(e) => tracing::warn!(ms, "stereo planning failed: {e}"),
        }
        views.plan = Some(plan);
        // A full or closed channel means the task is gone: the views are dropped here.
        self.replies.try_send(views).is_ok()
    }

    /// Ruf-Horaud Sec. 2.4-5 from the measured rest views (the task starts at the last one).
    pub fn plan(&self, views: &CalibrationViews) -> Result<StereoTask, ControlError> {
        let n = views.n;
        let measured: Vec<_> = (0..views.n_views.min(MAX_VIEWS))
            .map(|k| (views.left[k][..n].to_vec(), views.right[k][..n].to_vec()))
            .collect();
        let start = measured.len().checked_sub(1).ok_or(ControlError::Planner {
            reason: "no calibration views",
        })?;
        let centre = (
            measured[start].0[self.centre_index],
            measured[start].1[self.centre_index],
        );
        let m = MeasuredViews {
            views: &measured,
            start_view: start,
            goal_left: &self.goal_left,
            goal_right: &self.goal_right,
            centre,
        };
        match plan_from_views(&m, self.kind, self.timing) {
            Ok(p) => Ok(p.task),
            Err(RigError::Control { source, .. }) => Err(source),
            Err(_) => Err(ControlError::Planner {
                reason: "the calibration views and the goal differ in their points",
            }),
        }
    }
}

/// The numeric options every law shares, already resolved against the daemon's defaults.
#[derive(Debug, Clone, Copy)]
pub struct CommonOptions {
    pub gain: f64,
    pub depth: f64,
    pub convergence_px: f64,
    pub duration_s: f64,
    pub saturation: Saturation,
}

/// Validates the stereo part of a goal (law `ruf-horaud`) and builds its task. `goal_px` is the
/// first camera's goal (id, u, v) in the goal's order, already checked.
pub fn build_stereo_task(
    spec: &GoalSpec,
    defaults: &TaskDefaults,
    goal_id: u64,
    goal_px: &[(u32, f64, f64)],
    common: &CommonOptions,
) -> Result<Task, Rejection> {
    use RejectCode as R;
    let Some(rig) = defaults.stereo else {
        return Err(Rejection::new(
            R::Unsupported,
            "law ruf-horaud needs the daemon's [stereo] section (the rig's second camera)",
        ));
    };
    let n = goal_px.len();
    if n < STEREO_MIN_POINTS {
        return Err(Rejection::new(
            R::PointCount,
            format!("the ruf-horaud law needs at least {STEREO_MIN_POINTS} points, got {n}"),
        ));
    }
    let second = spec.goal_second.points();
    if second.len() != n || spec.goal_second.n_points as usize > MAX_FRAME_POINTS {
        return Err(Rejection::new(
            R::PointCount,
            format!(
                "goal_second has {} points, goal has {n}: both cameras need the same points",
                spec.goal_second.n_points
            ),
        ));
    }
    if let Some((i, p)) = second
        .iter()
        .enumerate()
        .find(|(i, p)| second[..*i].iter().any(|q| q.id == p.id))
    {
        return Err(Rejection::new(
            R::DuplicateIds,
            format!("goal_second point {i} repeats id {}", p.id),
        ));
    }
    let mut goal_left = Vec::with_capacity(n);
    let mut goal_right = Vec::with_capacity(n);
    let mut goal_second_px = [[0.0; 2]; MAX_FRAME_POINTS];
    for (i, &(id, u, v)) in goal_px.iter().enumerate() {
        let Some(p) = second.iter().find(|p| p.id == id) else {
            return Err(Rejection::new(
                R::InvalidValue,
                format!("goal point {i} (id {id}) is missing from goal_second"),
            ));
        };
        if !p.is_valid() || !p.u.is_finite() || !p.v.is_finite() {
            return Err(Rejection::new(
                R::InvalidValue,
                format!("goal_second point of id {id} is invalid or not finite"),
            ));
        }
        goal_left.push(defaults.camera.pixel_to_normalized(&Vector2::new(u, v)));
        goal_right.push(rig.camera.pixel_to_normalized(&Vector2::new(p.u, p.v)));
        goal_second_px[i] = [p.u, p.v];
    }
    let o = &spec.stereo;
    let kind = match StereoTaskKind::from_u32(o.task) {
        Some(StereoTaskKind::Translation) => TaskKind::Translation,
        Some(StereoTaskKind::RotationFirst) => TaskKind::RotationFirst,
        Some(StereoTaskKind::RotationLast) => TaskKind::RotationLast,
        None => {
            return Err(Rejection::new(
                R::UnknownValue,
                format!("unknown stereo task {}", o.task),
            ))
        }
    };
    let profile = match StereoProfileKind::from_u32(o.profile) {
        Some(StereoProfileKind::Constant) => VelocityProfile::Constant,
        Some(StereoProfileKind::Trapezoid) => VelocityProfile::trapezoid(o.accel, o.decel)
            .map_err(|e| {
                Rejection::new(R::InvalidValue, format!("stereo profile accel/decel: {e}"))
            })?,
        None => {
            return Err(Rejection::new(
                R::UnknownValue,
                format!("unknown stereo profile {}", o.profile),
            ))
        }
    };
    let rotation_fraction = option_or(o.rotation_fraction, 0.5, "stereo.rotation_fraction")?;
    if rotation_fraction >= 1.0 {
        return Err(Rejection::new(
            R::InvalidValue,
            format!("stereo.rotation_fraction {rotation_fraction} must be in (0, 1)"),
        ));
    }
    let centre_index = if o.centre_id == INDEX_DEFAULT {
        0
    } else {
        goal_px
            .iter()
            .position(|g| g.0 == o.centre_id)
            .ok_or_else(|| {
                Rejection::new(
                    R::InvalidValue,
                    format!("stereo centre id {} is not a goal point", o.centre_id),
                )
            })?
    };
    let timing = TaskTiming {
        duration: common.duration_s,
        rotation_fraction,
        profile,
    };
    let (requests_tx, requests_rx) = bounded(1);
    let (replies_tx, replies_rx) = bounded(1);
    let config = StereoServoConfig {
        rig,
        first_camera: defaults.camera,
        gain: common.gain,
        depth_fallback: common.depth,
        saturation: common.saturation,
    };
    let law = StereoServo::new(
        config,
        &goal_left,
        &goal_right,
        CalibrationViews::new(n),
        requests_tx,
        replies_rx,
    )
    .map_err(|e| Rejection::new(R::InvalidValue, format!("the stereo law refused: {e}")))?;
    let mut task = Task::with_law(
        goal_id,
        viservo_protocol::LawKind::RufHoraud,
        spec.camera_id,
        goal_px,
        common.convergence_px,
        defaults.camera,
        Box::new(law),
    )?;
    task.second = Some((rig.camera_id, rig.camera));
    task.goal_second_px = goal_second_px;
    task.stereo_planner = Some(StereoPlanner {
        requests: requests_rx,
        replies: replies_tx,
        kind,
        timing,
        goal_left,
        goal_right,
        centre_index,
    });
    Ok(task)
}
