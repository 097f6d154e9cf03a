//! Ruf-Horaud tasks for an eye-in-hand stereo rig with uncalibrated cameras ("Visual
//! trajectories from uncalibrated stereo", Sec. 4-5): the plane at infinity calibrated from a
//! few commanded translations (Sec. 4.1), the projective displacement from the current to the
//! goal stereo views, its R-T decomposition about a centre point (Sec. 4.3), uniform
//! complete-path set-points for translation-only, rotation-first and rotation-last tasks
//! (eq. 30-33) under a velocity profile (eq. 34), tracked by IBVS on the stacked features of
//! both cameras.
//!
//! `profile`, `task` and `law` are the reusable parts (planning allocates nothing; sampling and
//! the law are allocation-free); `sim` runs a scenario with a "rig" field in closed loop.

pub mod law;
pub mod profile;
pub mod scenario;
pub mod sim;
pub mod task;

pub use law::{
    camera_twist_from_effector, stereo_ibvs, CameraFeatures, DepthTriangulator, StereoIbvsConfig,
};
pub use profile::VelocityProfile;
pub use scenario::{RigCamera, RigScenario, Tracking, TrackingDepth};
pub use sim::{
    plan_from_views, run_rig_scenario, MeasuredViews, PreparedTask, RigError, RigRunOutput,
    RigSummary,
};
pub use task::{StereoSetpoints, StereoTask, TaskKind, TaskTiming};
