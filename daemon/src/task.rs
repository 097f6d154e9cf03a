//! A servo task: a validated goal turned into a law that runs every cycle. Built off the servo
//! thread (validation and construction may allocate), handed over boxed, stepped allocation-free.

use nalgebra::{Vector2, Vector3};
use viservo_control::law::ibvs::{Ibvs, IbvsConfig, IbvsDepth, InteractionAt, IBVS_MIN_POINTS};
use viservo_control::law::pbvs::{Pbvs, PbvsConfig};
use viservo_control::law::saturation::Saturation;
use viservo_control::law::tracking::{Tracking, TrackingConfig};
use viservo_control::pipeline::{self, Pipeline25d, PipelineConfig};
use viservo_control::planner::PoseSpec;
use viservo_control::ControlError;
use viservo_geometry::homography::{hl, Method};
use viservo_geometry::CameraIntrinsics;
use viservo_protocol::goal::INDEX_DEFAULT;
use viservo_protocol::{
    EstimatorKind, FeatureFrame, GoalSpec, InteractionKind, LawKind, MezouarCriterion, PlannerKind,
    RejectCode, ScrewStatus, MAX_FRAME_POINTS,
};

use crate::config::{ArmModel, Config, Estimator};
use crate::laws::{IbvsServo, PbvsServo, TrackingServo};
use crate::plan::{check_planner_flags, plan_from_view, ArmDefaults, JointAngles, PlanRequest};

/// What one law step produced (filled in place by [`ServoLaw::step`]).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LawOutput {
    /// The screw to send (already saturated), current camera frame.
    pub screw: [f64; 6],
    /// The saturation scaled the law's screw down.
    pub saturated: bool,
    /// The task error vector (`error_dim` components).
    pub error: [f64; 6],
    pub error_dim: u32,
    pub error_norm: f64,
    /// Estimated partial pose: theta-u of cR_c*, t/d*, n* (when `pose_valid`).
    pub theta_u: [f64; 3],
    pub t_over_d: [f64; 3],
    pub normal: [f64; 3],
    pub pose_valid: bool,
    /// The status the law chose (a stereo task's `Calibrating` / `Planning`, or `Ok` while a
    /// path is still running); `None` = the cycle decides from the goal points' image errors
    /// (`crate::convergence`).
    pub status: Option<ScrewStatus>,
}

/// A control law as the servo cycle sees it. `step` must not allocate, lock, log or block.
pub trait ServoLaw: Send {
    /// One step at `now_ns` (CLOCK_MONOTONIC, the cycle's start) from the current points
    /// (normalised with K-hat, in the goal's order).
    fn step(
        &mut self,
        now_ns: u64,
        current: &[Vector2<f64>],
        out: &mut LawOutput,
    ) -> Result<(), ControlError>;

    /// Set-point `i` of the last step (normalised, the first camera's) when the law tracks
    /// set-points that differ from the goal: a plan's s*(t), a stereo path's camera-0 image.
    /// `None` = the goal is tracked; NaN = no set-point at all (a stereo calibration). Read
    /// after every step to fill the telemetry record.
    fn planned_point(&self, _i: usize) -> Option<Vector2<f64>> {
        None
    }

    /// One step of a stereo law from both cameras' current points (normalised with each
    /// camera's K-hat, in the goal's order); `sequence` is the first camera's frame sequence
    /// (a rest view averages distinct frames). Monocular laws refuse it.
    fn step_stereo(
        &mut self,
        _now_ns: u64,
        _sequence: u64,
        _left: &[Vector2<f64>],
        _right: &[Vector2<f64>],
        _out: &mut LawOutput,
    ) -> Result<(), ControlError> {
        Err(ControlError::InvalidParameter {
            name: "law",
            reason: "not a stereo law",
        })
    }
}

impl ServoLaw for Pipeline25d {
    // Homography -> decomposition (Malis eq. 36-38) -> 2.5D law (Malis eq. 59-63) ->
    // saturation, all inside the control crate's pipeline.
    fn step(
        &mut self,
        _now_ns: u64,
        current: &[Vector2<f64>],
        out: &mut LawOutput,
    ) -> Result<(), ControlError> {
        let s = Pipeline25d::step(self, current)?;
        out.screw = s.screw.into();
        out.saturated = s.screw != s.screw_unsaturated;
        out.error = s.error.into();
        out.error_dim = 6;
        out.error_norm = s.error_norm;
        out.theta_u = viservo_geometry::so3::log(&s.pose.rotation).into();
        out.t_over_d = s.pose.t_over_d.into();
        out.normal = s.pose.normal.into();
        out.pose_valid = true;
        Ok(())
    }
}

/// A goal refused, with its code and a human-readable reason (off the hot path).
#[derive(Debug, Clone, PartialEq)]
pub struct Rejection {
    pub code: RejectCode,
    pub reason: String,
}

impl Rejection {
    pub fn new(code: RejectCode, reason: impl Into<String>) -> Self {
        Self {
            code,
            reason: reason.into(),
        }
    }
}

/// The daemon-side defaults a goal's options fall back to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TaskDefaults {
    pub camera: CameraIntrinsics,
    pub camera_id: u32,
    pub gain: f64,
    pub depth_estimate: f64,
    pub method: Method,
    pub planar: Option<bool>,
    /// The image noise in normalised units (`control.image_noise_px` / fx), when configured.
    pub image_noise: Option<f64>,
    pub convergence_px: f64,
    pub max_linear: f64,
    pub max_angular: f64,
    /// Image size (pixels), for the potential-field planner's visibility barrier.
    pub image_size: (f64, f64),
    /// Seconds along a plan when the goal gives none.
    pub planner_duration_s: f64,
    /// The eye-in-hand arm of `[arm]` (None: `model = "none"`).
    pub arm: Option<ArmDefaults>,
    /// The rig's second camera (`[stereo]`), for Ruf-Horaud goals.
    pub stereo: Option<crate::stereo::StereoDefaults>,
}

impl TaskDefaults {
    /// From a validated configuration.
    pub fn from_config(cfg: &Config) -> Result<Self, ControlError> {
        let c = &cfg.camera;
        let camera = CameraIntrinsics::new(c.fx, c.fy, c.cx, c.cy, c.skew)?;
        Ok(Self {
            camera,
            camera_id: c.id,
            gain: cfg.control.gain,
            depth_estimate: cfg.control.depth_estimate,
            method: match cfg.control.estimator {
                Estimator::Auto => Method::Auto,
                Estimator::Hl => Method::Hl,
                Estimator::Dlt => Method::Dlt,
                Estimator::Vp => Method::Vp,
                Estimator::El => Method::El,
            },
            planar: cfg.control.planar_target,
            image_noise: cfg.control.image_noise_px.map(|px| px / c.fx),
            convergence_px: cfg.control.convergence_px,
            max_linear: cfg.safety.max_linear,
            max_angular: cfg.safety.max_angular,
            image_size: (c.width, c.height),
            planner_duration_s: cfg.control.planner_duration_s,
            arm: match cfg.arm.model {
                ArmModel::None => None,
                ArmModel::Puma560 => Some(ArmDefaults {
                    model: "puma560",
                    hand_eye: PoseSpec {
                        t: cfg.arm.e_m_c.t,
                        theta_u: cfg.arm.e_m_c.theta_u,
                    },
                }),
            },
            stereo: cfg.stereo.as_ref().map(|s| s.defaults()).transpose()?,
        })
    }
}

/// A validated goal with its law, ready for the servo thread.
pub struct Task {
    /// Changes with every accepted goal (CLOCK_REALTIME ns at acceptance).
    pub goal_id: u64,
    pub law_kind: LawKind,
    pub planner: PlannerKind,
    pub camera_id: u32,
    /// Goal feature ids and pixels, in the order the law expects the current points.
    pub n: usize,
    pub ids: [u32; MAX_FRAME_POINTS],
    pub goal_px: [[f64; 2]; MAX_FRAME_POINTS],
    /// A stereo task's goal pixels in its second camera, in the same order (zero otherwise).
    pub goal_second_px: [[f64; 2]; MAX_FRAME_POINTS],
    /// Image error (px, each goal point's low-passed by `crate::convergence`, the largest)
    /// below which the status is `Converged`.
    pub convergence_px: f64,
    /// K-hat, to normalise measured pixels.
    pub camera: CameraIntrinsics,
    /// A stereo task's second camera: its id and K-hat (its frames carry the same ids).
    pub second: Option<(u32, CameraIntrinsics)>,
    /// A stereo task's planning end, taken by the goal thread before the hand-over.
    pub stereo_planner: Option<crate::stereo::StereoPlanner>,
    law: Box<dyn ServoLaw>,
}

impl Task {
    /// A task around any law (tests use a trivial one; the daemon uses [`build_task`]).
    #[allow(clippy::too_many_arguments)]
    pub fn with_law(
        goal_id: u64,
        law_kind: LawKind,
        camera_id: u32,
        goal: &[(u32, f64, f64)],
        convergence_px: f64,
        camera: CameraIntrinsics,
        law: Box<dyn ServoLaw>,
    ) -> Result<Self, Rejection> {
        if goal.is_empty() || goal.len() > MAX_FRAME_POINTS {
            return Err(Rejection::new(RejectCode::PointCount, "1..=64 goal points"));
        }
        let mut ids = [0; MAX_FRAME_POINTS];
        let mut goal_px = [[0.0; 2]; MAX_FRAME_POINTS];
        for (i, &(id, u, v)) in goal.iter().enumerate() {
            ids[i] = id;
            goal_px[i] = [u, v];
        }
        Ok(Self {
            goal_id,
            law_kind,
            planner: PlannerKind::None,
            camera_id,
            n: goal.len(),
            ids,
            goal_px,
            goal_second_px: [[0.0; 2]; MAX_FRAME_POINTS],
            convergence_px,
            camera,
            second: None,
            stereo_planner: None,
            law,
        })
    }

    /// One stereo law step (see [`ServoLaw::step_stereo`]).
    pub fn step_stereo(
        &mut self,
        now_ns: u64,
        sequence: u64,
        left: &[Vector2<f64>],
        right: &[Vector2<f64>],
        out: &mut LawOutput,
    ) -> Result<(), ControlError> {
        self.law.step_stereo(now_ns, sequence, left, right, out)
    }

    /// One law step (see [`ServoLaw::step`]).
    pub fn step(
        &mut self,
        now_ns: u64,
        current: &[Vector2<f64>],
        out: &mut LawOutput,
    ) -> Result<(), ControlError> {
        self.law.step(now_ns, current, out)
    }

    pub fn ids(&self) -> &[u32] {
        &self.ids[..self.n]
    }

    /// Set-point `i` of the last step in pixels (through K-hat): the plan's s*(t) (a stereo
    /// task's camera-0 set-point) when the task tracks one, the goal otherwise.
    pub fn planned_px(&self, i: usize) -> [f64; 2] {
        match self.law.planned_point(i) {
            Some(s) => self.camera.normalized_to_pixel(&s).into(),
            None => self.goal_px[i],
        }
    }
}

/// A numeric option: `<= 0` means the default, NaN/infinity is refused.
pub(crate) fn option_or(value: f64, default: f64, field: &str) -> Result<f64, Rejection> {
    if !value.is_finite() {
        return Err(Rejection::new(
            RejectCode::InvalidValue,
            format!("option {field} is not finite"),
        ));
    }
    Ok(if value > 0.0 { value } else { default })
}

/// [`build_task_from_view`] without a current image: goals with a planner are then refused
/// (a plan starts from the current image).
pub fn build_task(
    spec: &GoalSpec,
    defaults: &TaskDefaults,
    goal_id: u64,
) -> Result<Task, Rejection> {
    build_task_from_view(spec, defaults, goal_id, None)
}

/// Validates a goal against the daemon's defaults and builds its task; `view` is the newest
/// frame of the goal's camera (the initial image of a plan). Every refusal says which value is
/// wrong and why. Planning happens here, on the goal thread.
pub fn build_task_from_view(
    spec: &GoalSpec,
    defaults: &TaskDefaults,
    goal_id: u64,
    view: Option<&FeatureFrame>,
) -> Result<Task, Rejection> {
    build_task_with_joints(spec, defaults, goal_id, view, None)
}

/// [`build_task_from_view`] with the arm's newest joint angles (`None`: no recent joint
/// state), which the potential planner needs for its joint-limit force.
pub fn build_task_with_joints(
    spec: &GoalSpec,
    defaults: &TaskDefaults,
    goal_id: u64,
    view: Option<&FeatureFrame>,
    joints: Option<&JointAngles>,
) -> Result<Task, Rejection> {
    use RejectCode as R;
    if spec.camera_id != defaults.camera_id {
        return Err(Rejection::new(
            R::UnknownCamera,
            format!(
                "goal is for camera {}, this daemon serves camera {}",
                spec.camera_id, defaults.camera_id
            ),
        ));
    }
    let o = &spec.options;
    let law = LawKind::from_u32(o.law)
        .ok_or_else(|| Rejection::new(R::UnknownValue, format!("unknown law {}", o.law)))?;
    let planner = PlannerKind::from_u32(o.planner)
        .ok_or_else(|| Rejection::new(R::UnknownValue, format!("unknown planner {}", o.planner)))?;
    let estimator = EstimatorKind::from_u32(o.estimator).ok_or_else(|| {
        Rejection::new(
            R::UnknownValue,
            format!("unknown estimator {}", o.estimator),
        )
    })?;
    let Some(interaction) = InteractionKind::from_u32(o.interaction) else {
        return Err(Rejection::new(
            R::UnknownValue,
            format!("unknown interaction {}", o.interaction),
        ));
    };
    if MezouarCriterion::from_u32(o.criterion).is_none() {
        return Err(Rejection::new(
            R::UnknownValue,
            format!("unknown criterion {}", o.criterion),
        ));
    }
    if planner != PlannerKind::None && law != LawKind::Ibvs {
        return Err(Rejection::new(
            R::Unsupported,
            format!(
                "law {} with planner {}: a plan is tracked by the image-based law of Mezouar \
                 eq. 35 (law ibvs)",
                law.name(),
                planner.name()
            ),
        ));
    }
    check_planner_flags(o.planner_flags, planner)?;
    if spec.n_relays != 0 && planner != PlannerKind::Relay {
        return Err(Rejection::new(
            R::Unsupported,
            "relay images need the relay planner",
        ));
    }
    if spec.n_relays as usize > viservo_protocol::MAX_RELAY_IMAGES {
        return Err(Rejection::new(
            R::InvalidValue,
            format!(
                "{} relay images: at most {} fit a goal",
                spec.n_relays,
                viservo_protocol::MAX_RELAY_IMAGES
            ),
        ));
    }
    let n = spec.goal.n_points as usize;
    if n == 0 || n > MAX_FRAME_POINTS {
        return Err(Rejection::new(
            R::PointCount,
            format!("{n} goal points: 1..=64 are accepted"),
        ));
    }
    let points = &spec.goal.points[..n];
    let mut goal_norm = [Vector2::zeros(); MAX_FRAME_POINTS];
    let mut goal_px = [(0u32, 0.0, 0.0); MAX_FRAME_POINTS];
    for (i, p) in points.iter().enumerate() {
        if !p.is_valid() {
            return Err(Rejection::new(
                R::InvalidValue,
                format!("goal point {i} (id {}) is flagged invalid", p.id),
            ));
        }
        if !p.u.is_finite() || !p.v.is_finite() {
            return Err(Rejection::new(
                R::InvalidValue,
                format!("goal point {i} (id {}) is not finite", p.id),
            ));
        }
        if let Some(j) = points[..i].iter().position(|q| q.id == p.id) {
            return Err(Rejection::new(
                R::DuplicateIds,
                format!("goal points {j} and {i} share id {}", p.id),
            ));
        }
        goal_norm[i] = defaults.camera.pixel_to_normalized(&Vector2::new(p.u, p.v));
        goal_px[i] = (p.id, p.u, p.v);
    }
    let max_linear =
        option_or(o.max_linear, defaults.max_linear, "max_linear")?.min(defaults.max_linear);
    let max_angular =
        option_or(o.max_angular, defaults.max_angular, "max_angular")?.min(defaults.max_angular);
    let saturation = Saturation::new(max_linear, max_angular)
        .map_err(|e| Rejection::new(R::InvalidValue, e.to_string()))?;
    let gain = option_or(o.gain, defaults.gain, "gain")?;
    let depth = option_or(o.depth_estimate, defaults.depth_estimate, "depth_estimate")?;
    let convergence_px = option_or(o.convergence_px, defaults.convergence_px, "convergence_px")?;
    // A value a law refuses is the goal's fault; anything else is a build failure.
    let refused = |what: &str, e: ControlError| {
        let code = match e {
            ControlError::InvalidParameter { .. }
            | ControlError::NotFinite { .. }
            | ControlError::TooFewFeatures { .. }
            | ControlError::Geometry(_) => R::InvalidValue,
            _ => R::TaskFailed,
        };
        Rejection::new(code, format!("the {what} refused the goal: {e}"))
    };
    let law_impl: Box<dyn ServoLaw> = match (law, planner) {
        (LawKind::Law25d, _) => {
            let cfg = pipeline_config(
                spec,
                defaults,
                estimator,
                &goal_norm[..n],
                depth,
                gain,
                "2.5D law",
            )?;
            let cfg = PipelineConfig {
                saturation: Some(saturation),
                ..cfg
            };
            Box::new(
                Pipeline25d::new(cfg, &goal_norm[..n]).map_err(|e| refused("2.5D pipeline", e))?,
            )
        }
        (LawKind::Pbvs, _) => {
            // The pose comes from the same image-fed front end as the 2.5D law.
            let cfg = pipeline_config(
                spec,
                defaults,
                estimator,
                &goal_norm[..n],
                depth,
                gain,
                "PBVS law",
            )?;
            Box::new(PbvsServo {
                front: Pipeline25d::new(cfg, &goal_norm[..n])
                    .map_err(|e| refused("PBVS pose estimation", e))?,
                law: Pbvs::new(PbvsConfig { gain }).map_err(|e| refused("PBVS law", e))?,
                d_hat_star: depth,
                saturation,
            })
        }
        (LawKind::Ibvs, PlannerKind::None) => {
            if n < IBVS_MIN_POINTS {
                return Err(Rejection::new(
                    R::PointCount,
                    format!("the IBVS law needs at least {IBVS_MIN_POINTS} points, got {n}"),
                ));
            }
            let cfg = IbvsConfig {
                gain,
                interaction: match interaction {
                    InteractionKind::Current => InteractionAt::Current,
                    InteractionKind::Desired => InteractionAt::Desired,
                    InteractionKind::Mean => InteractionAt::Mean,
                },
                depth: IbvsDepth::Constant(depth),
            };
            let ibvs = Ibvs::new(cfg, &goal_norm[..n], None).map_err(|e| refused("IBVS law", e))?;
            Box::new(IbvsServo {
                law: ibvs,
                saturation,
            })
        }
        (LawKind::RufHoraud, _) => {
            let common = crate::stereo::CommonOptions {
                gain,
                depth,
                convergence_px,
                duration_s: option_or(
                    o.planner_duration_s,
                    defaults.planner_duration_s,
                    "planner_duration_s",
                )?,
                saturation,
            };
            // The stereo task carries its own law, second camera and planning end.
            return crate::stereo::build_stereo_task(
                spec,
                defaults,
                goal_id,
                &goal_px[..n],
                &common,
            );
        }
        (LawKind::Ibvs, planner) => {
            let request = PlanRequest {
                spec,
                defaults,
                planner,
                goal_px: &goal_px[..n],
                depth,
                duration_s: option_or(
                    o.planner_duration_s,
                    defaults.planner_duration_s,
                    "planner_duration_s",
                )?,
                joints,
            };
            let plan = plan_from_view(&request, view)?;
            let law = Tracking::new(TrackingConfig {
                gain,
                feedforward: true,
            })
            .map_err(|e| refused("tracking law", e))?;
            Box::new(TrackingServo::new(law, plan, saturation))
        }
    };
    let mut task = Task::with_law(
        goal_id,
        law,
        spec.camera_id,
        &goal_px[..n],
        convergence_px,
        defaults.camera,
        law_impl,
    )?;
    task.planner = planner;
    Ok(task)
}

/// The homography front end's configuration from a goal's options (2.5D and PBVS): the
/// estimator's minimum point count, the reference triangle (the largest one by default, Malis
/// Sec. 6.1) and the control point. No saturation: the caller adds its own.
fn pipeline_config(
    spec: &GoalSpec,
    defaults: &TaskDefaults,
    estimator: EstimatorKind,
    goal_norm: &[Vector2<f64>],
    depth: f64,
    gain: f64,
    what: &str,
) -> Result<PipelineConfig, Rejection> {
    use RejectCode as R;
    let o = &spec.options;
    let n = goal_norm.len();
    let method = match estimator {
        EstimatorKind::Auto => defaults.method,
        EstimatorKind::Hl => Method::Hl,
        EstimatorKind::Dlt => Method::Dlt,
        EstimatorKind::Vp => Method::Vp,
        EstimatorKind::El => Method::El,
    };
    let needed = pipeline::min_points(method, defaults.planar);
    if n < needed {
        return Err(Rejection::new(
            R::PointCount,
            format!(
                "the {what} with the {} estimator needs at least {needed} points, got {n}",
                method.name()
            ),
        ));
    }
    let reference_points = if o.reference_points == [INDEX_DEFAULT; 3] {
        // The triangle of largest area (Malis Sec. 6.1), as HL itself would choose it.
        hl::choose_reference_points(goal_norm)
            .map_err(|e| Rejection::new(R::InvalidValue, format!("goal points: {e}")))?
    } else if o.reference_points.iter().all(|&r| (r as usize) < n) {
        o.reference_points.map(|r| r as usize)
    } else {
        return Err(Rejection::new(
            R::InvalidValue,
            format!("reference points {:?} out of 0..{n}", o.reference_points),
        ));
    };
    let control_point = match o.control_point {
        INDEX_DEFAULT => reference_points[0],
        c if (c as usize) < n => c as usize,
        c => {
            return Err(Rejection::new(
                R::InvalidValue,
                format!("control point {c} out of 0..{n}"),
            ))
        }
    };
    Ok(PipelineConfig {
        camera: defaults.camera,
        reference_points,
        control_point,
        d_hat_star: depth,
        gain,
        method,
        planar: defaults.planar,
        image_noise: defaults.image_noise,
        saturation: None,
        normal_prior: Some(Vector3::z()),
    })
}
