//! The `planner` object of a scenario (shared/scenarios/FORMAT.md, section "Planners", and
//! config/scenarios/PLANNERS.md for the fields this project adds) and the context a plan is
//! built from.

use nalgebra::{Vector2, Vector3};
use serde::Deserialize;
use viservo_geometry::{CameraIntrinsics, Pose};

use crate::error::ControlError;

/// Which planner builds the image trajectories.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PlannerKind {
    /// Closed-form collineation path (Mezouar Sec. 3-5).
    Mezouar,
    /// Potential field with visibility and joint-limit constraints (Mezouar Sec. 8).
    Potential,
    /// Piecewise collineation path through N+1 relay images (Mezouar Sec. 7).
    Relay,
}

/// The optimality criterion, i.e. the time law q(tau) of the closed-form path.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Criterion {
    /// PC1, minimum energy: q = tau (velocity jumps at the start and the end).
    Energy,
    /// PC2, minimum acceleration: q = 3 tau^2 - 2 tau^3 (zero velocity at both ends).
    Acceleration,
}

impl Criterion {
    /// q(tau) and dq/dtau for tau in [0, 1] (Mezouar Prop. 1).
    pub fn profile(self, tau: f64) -> (f64, f64) {
        match self {
            Criterion::Energy => (tau, 1.0),
            Criterion::Acceleration => (tau * tau * (3.0 - 2.0 * tau), 6.0 * tau * (1.0 - tau)),
        }
    }
}

/// How the optical centre moves along the closed-form path.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PathForm {
    /// Optical centre on the straight line c*t_c(q) = (1 - q) c*t_c(0) (Remark 3's promise):
    /// G(q) = Gamma(q) (G0 - q Phi0), gamma(q) = (1 - q) Gamma(q) gamma0.
    #[default]
    Straight,
    /// Eq. 11 + eq. 28 as printed: b(q) = (1 - q) b0 is straight in the MOVING frame, so the
    /// optical centre curves whenever the camera rotates.
    Literal,
}

/// Where the collineation at infinity G_inf = K R0 K^-1 comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum GinfSource {
    /// From the images: homography with `camera_estimate`, decomposed (Faugeras-Lustman).
    #[default]
    Estimated,
    /// From the true camera and the true poses (for tests of the K-independence).
    True,
    /// From the images, with K-hat's two focal lengths rescaled so that the epipolar geometry
    /// of the points off the reference plane is Euclidean (`selfcalib`), then decomposed like
    /// `Estimated`: the plan no longer depends on the focal lengths of K-hat. Needs points off
    /// the plane and a displacement where the focal lengths are observable; otherwise it is
    /// `Estimated`. Closed-form (`mezouar`) plans only.
    #[serde(rename = "selfcalibrated")]
    SelfCalibrated,
}

/// A pose `{"t": [..], "theta_u": [..]}` (object pose in a camera frame, like FORMAT.md).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseSpec {
    pub t: [f64; 3],
    pub theta_u: [f64; 3],
}

impl PoseSpec {
    /// The pose, or an error naming `field` when a value is not finite.
    pub fn to_pose(&self, field: &'static str) -> Result<Pose, ControlError> {
        if !self
            .t
            .iter()
            .chain(self.theta_u.iter())
            .all(|v| v.is_finite())
        {
            return Err(ControlError::InvalidParameter {
                name: field,
                reason: "not finite",
            });
        }
        Ok(Pose::from_translation_theta_u(
            &Vector3::from(self.t),
            &Vector3::from(self.theta_u),
        ))
    }
}

/// The 6R arm the camera is mounted on (eye-in-hand), for the joint-limit potential.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArmSpec {
    /// Only `"puma560"` (see `crate::arm`).
    pub model: String,
    /// Joint angles (rad) at the initial camera pose.
    pub initial_joints: [f64; 6],
    /// Camera pose in the end-effector frame (eMc) [identity].
    #[serde(default)]
    pub hand_eye: Option<PoseSpec>,
}

/// Parameters of the potential-field planner (Mezouar Sec. 8, eq. 40-41).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PotentialSpec {
    /// epsilon_k of eq. 40: length of one increment of Upsilon (metres and radians) [0.005].
    #[serde(default = "default_step")]
    pub step: f64,
    /// Upper bound on the number of increments [20000].
    #[serde(default = "default_max_steps")]
    pub max_steps: usize,
    /// gamma of eq. 41: weight of the image-border (visibility) force [1].
    #[serde(default = "one")]
    pub visibility_gain: f64,
    /// chi of eq. 41: weight of the joint-limit force [1].
    #[serde(default = "one")]
    pub joint_gain: f64,
    /// Distance to the image border (pixels) below which the visibility potential acts [60].
    #[serde(default = "default_image_margin")]
    pub image_margin: f64,
    /// Fraction of each joint range, next to each limit, where the joint potential acts [0.1].
    #[serde(default = "default_joint_margin")]
    pub joint_margin: f64,
    /// The arm; without it there is no joint-limit force.
    #[serde(default)]
    pub arm: Option<ArmSpec>,
    /// Number of spline knots kept from the discretised path (a subsample) [200].
    #[serde(default = "default_knots")]
    pub knots: usize,
}

impl Default for PotentialSpec {
    fn default() -> Self {
        Self {
            step: default_step(),
            max_steps: default_max_steps(),
            visibility_gain: 1.0,
            joint_gain: 1.0,
            image_margin: default_image_margin(),
            joint_margin: default_joint_margin(),
            arm: None,
            knots: default_knots(),
        }
    }
}

fn default_step() -> f64 {
    0.005
}
fn default_max_steps() -> usize {
    20000
}
fn one() -> f64 {
    1.0
}
fn default_image_margin() -> f64 {
    60.0
}
fn default_joint_margin() -> f64 {
    0.1
}
fn default_knots() -> usize {
    200
}

/// The `planner` object of a scenario.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlannerSpec {
    pub kind: PlannerKind,
    /// Required for `mezouar` and `relay`; for `potential` it is the time law along the
    /// interpolated path [acceleration].
    #[serde(default)]
    pub criterion: Option<Criterion>,
    /// Seconds from the start to the goal along the plan.
    pub duration: f64,
    #[serde(default)]
    pub path: PathForm,
    #[serde(default)]
    pub ginf: GinfSource,
    /// `potential`: the field's parameters [all defaults, no arm].
    #[serde(default)]
    pub potential: Option<PotentialSpec>,
    /// `relay`: the poses (object in the relay camera frame) where the relay images were
    /// taken, in the order the plan visits them, initial and desired poses excluded.
    #[serde(default)]
    pub relays: Vec<PoseSpec>,
}

/// What a plan is built from. The pixels are those of the TRUE camera (the images); the plan
/// reads them with `camera_estimate`. `camera`, `target_points` and the poses are used only by
/// `ginf: "true"` and to render the relay images.
#[derive(Debug, Clone, PartialEq)]
pub struct PlanContext {
    /// The true intrinsics.
    pub camera: CameraIntrinsics,
    /// The intrinsics the controller believes (K-hat).
    pub camera_estimate: CameraIntrinsics,
    /// Image size in pixels (width, height), for the visibility potential.
    pub image_size: (f64, f64),
    /// Object points in the object frame.
    pub target_points: Vec<Vector3<f64>>,
    /// cMo at the start.
    pub initial_pose: Pose,
    /// c*Mo at the goal.
    pub desired_pose: Pose,
    /// The desired image (pixels).
    pub desired_pixels: Vec<Vector2<f64>>,
    /// The initial image (pixels).
    pub initial_pixels: Vec<Vector2<f64>>,
    /// d-hat*: the controller's estimate of the distance of the reference plane to the
    /// desired camera.
    pub depth_estimate: f64,
    /// The three points defining the reference plane; `None` picks them automatically.
    pub reference_points: Option<[usize; 3]>,
}

impl PlanContext {
    /// A context from images only (what a servo daemon knows): K-hat stands for the true
    /// camera too, there is no target model and the poses are unknown (identity placeholders
    /// that only `ginf: "true"` and relay poses would read; [`super::build_plan_from_images`]
    /// refuses both).
    pub fn from_images(
        camera_estimate: CameraIntrinsics,
        image_size: (f64, f64),
        initial_pixels: Vec<Vector2<f64>>,
        desired_pixels: Vec<Vector2<f64>>,
        depth_estimate: f64,
        reference_points: Option<[usize; 3]>,
    ) -> Self {
        Self {
            camera: camera_estimate,
            camera_estimate,
            image_size,
            target_points: Vec::new(),
            initial_pose: Pose::identity(),
            desired_pose: Pose::identity(),
            desired_pixels,
            initial_pixels,
            depth_estimate,
            reference_points,
        }
    }

    /// Checks sizes and finiteness (named errors).
    pub fn validate(&self) -> Result<(), ControlError> {
        let n = self.desired_pixels.len();
        if self.initial_pixels.len() != n {
            return Err(ControlError::InvalidParameter {
                name: "initial_pixels",
                reason: "not as many points as the desired image",
            });
        }
        if n > viservo_geometry::MAX_POINTS {
            return Err(ControlError::InvalidParameter {
                name: "target_points",
                reason: "more than MAX_POINTS points",
            });
        }
        if n < 4 {
            return Err(ControlError::TooFewFeatures { needed: 4, got: n });
        }
        let all = self.desired_pixels.iter().chain(self.initial_pixels.iter());
        for (i, p) in all.enumerate() {
            if !(p.x.is_finite() && p.y.is_finite()) {
                return Err(ControlError::NotFinite { index: i % n });
            }
        }
        if !(self.depth_estimate.is_finite() && self.depth_estimate > 0.0) {
            return Err(ControlError::InvalidParameter {
                name: "depth_estimate",
                reason: "must be finite and > 0",
            });
        }
        let (w, h) = self.image_size;
        if !(w.is_finite() && h.is_finite() && w > 0.0 && h > 0.0) {
            return Err(ControlError::InvalidParameter {
                name: "camera.width/height",
                reason: "must be finite and > 0",
            });
        }
        self.camera.validate()?;
        self.camera_estimate.validate()?;
        Ok(())
    }
}
