//! The "Stereo rig" scenario extension of shared/scenarios/FORMAT.md, parsed field by field so
//! that every error names its field.

use nalgebra::{Vector2, Vector3};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::Deserialize;
use serde_json::Value;
use viservo_geometry::{CameraIntrinsics, Pose, MAX_POINTS};

use crate::sim::camera_spec::{CameraSpec, EstimateSpec, PoseSpec};
use crate::stereo::profile::VelocityProfile;
use crate::stereo::sim::RigError;
use crate::stereo::task::{TaskKind, TaskTiming};

/// A pose object of the rig scenario, or an error naming `field`.
fn rig_pose(spec: &PoseSpec, field: &str) -> Result<Pose, RigError> {
    spec.pose()
        .ok_or_else(|| RigError::field(field, "not finite"))
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct RigCameraSpec {
    name: String,
    camera: CameraSpec,
    camera_estimate: EstimateSpec,
    #[serde(rename = "eMc")]
    e_m_c: PoseSpec,
    #[serde(rename = "eMc_estimate")]
    e_m_c_estimate: PoseSpec,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct RigSpec {
    cameras: Vec<RigCameraSpec>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct CalibrationSpec {
    translations: Vec<[f64; 3]>,
    #[serde(default = "default_frames")]
    frames: usize,
}

fn default_frames() -> usize {
    1
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct CentreSpec {
    object_xyz: [f64; 3],
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, tag = "type")]
enum ProfileSpec {
    #[serde(rename = "trapezoid")]
    Trapezoid { accel: f64, decel: f64 },
    #[serde(rename = "constant")]
    Constant,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct TaskSpec {
    #[serde(rename = "type")]
    kind: String,
    centre: CentreSpec,
    duration: f64,
    #[serde(default = "default_rotation_fraction")]
    rotation_fraction: f64,
    #[serde(default)]
    profile: Option<ProfileSpec>,
}

fn default_rotation_fraction() -> f64 {
    0.5
}

/// How the tracking law gets the depths of its interaction matrices.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TrackingDepth {
    /// Triangulated at every step with the believed intrinsics and mounts.
    Stereo,
    /// One constant `depth_estimate` for every point.
    Constant,
}

/// The `tracking` block.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Tracking {
    pub gain: f64,
    pub dt: f64,
    /// Seconds run after the end of the path.
    pub settle: f64,
    pub depth: TrackingDepth,
    /// The constant depth, and the fallback of a failed stereo depth (metres).
    pub depth_estimate: f64,
    pub feedforward: bool,
    /// Final pixel error (noise-free, to the end of the path) below which the run converged.
    #[serde(default = "default_convergence_px")]
    pub convergence_px: f64,
}

fn default_convergence_px() -> f64 {
    0.5
}

#[derive(Debug, Clone, Deserialize)]
struct RigScenarioSpec {
    #[serde(default)]
    name: String,
    rig: RigSpec,
    target_points: Vec<[f64; 3]>,
    initial_rig_pose: PoseSpec,
    desired_rig_pose: PoseSpec,
    affine_calibration: CalibrationSpec,
    task: TaskSpec,
    tracking: Tracking,
    #[serde(default)]
    noise_px: f64,
    #[serde(default)]
    seed: u64,
}

/// One camera of the rig: truth and belief.
#[derive(Debug, Clone, PartialEq)]
pub struct RigCamera {
    pub name: String,
    pub camera: CameraIntrinsics,
    pub width: f64,
    pub height: f64,
    pub estimate: CameraIntrinsics,
    /// eMc, the true pose of the camera in the end-effector frame, and the believed one.
    pub mount: Pose,
    pub mount_estimate: Pose,
}

/// A parsed stereo-rig scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct RigScenario {
    pub name: String,
    /// Left, right.
    pub cameras: [RigCamera; 2],
    pub target_points: Vec<Vector3<f64>>,
    /// eMo at the start and at the goal.
    pub initial: Pose,
    pub desired: Pose,
    /// Calibration translations of the end-effector (metres, end-effector frame).
    pub calibration_translations: Vec<Vector3<f64>>,
    /// Images averaged at each calibration pose (the rig is at rest there), >= 1.
    pub calibration_frames: usize,
    pub task: TaskKind,
    /// The centre point in the object frame.
    pub centre: Vector3<f64>,
    pub timing: TaskTiming,
    pub tracking: Tracking,
    pub noise_px: f64,
    pub seed: u64,
}

impl RigScenario {
    /// Parses and checks a scenario with a "rig" field.
    pub fn from_json(value: &Value) -> Result<Self, RigError> {
        let spec: RigScenarioSpec =
            serde_json::from_value(value.clone()).map_err(|e| RigError::Json(e.to_string()))?;
        if spec.rig.cameras.len() != 2 {
            return Err(RigError::field(
                "rig.cameras",
                "exactly two cameras (left, right) are needed",
            ));
        }
        let mut cams = Vec::with_capacity(2);
        for (i, c) in spec.rig.cameras.iter().enumerate() {
            let f = |s: &str| format!("rig.cameras[{i}].{s}");
            let k = c.camera;
            let e = c.camera_estimate;
            if !(k.width > 0.0 && k.height > 0.0) {
                return Err(RigError::field(
                    &f("camera"),
                    "width and height must be > 0",
                ));
            }
            cams.push(RigCamera {
                name: c.name.clone(),
                camera: k
                    .intrinsics()
                    .map_err(|m| RigError::field(&f("camera"), &m))?,
                width: k.width,
                height: k.height,
                estimate: e
                    .intrinsics()
                    .map_err(|m| RigError::field(&f("camera_estimate"), &m))?,
                mount: rig_pose(&c.e_m_c, &f("eMc"))?,
                mount_estimate: rig_pose(&c.e_m_c_estimate, &f("eMc_estimate"))?,
            });
        }
        let n = spec.target_points.len();
        if !(8..=MAX_POINTS).contains(&n) {
            return Err(RigError::field(
                "target_points",
                "between 8 and 256 points are needed",
            ));
        }
        let finite3 = |a: &[f64; 3]| a.iter().all(|v| v.is_finite());
        if !spec.target_points.iter().all(finite3) {
            return Err(RigError::field("target_points", "not finite"));
        }
        let translations = &spec.affine_calibration.translations;
        if translations.is_empty()
            || translations.len() > viservo_geometry::projective::MAX_TRANSLATIONS
        {
            return Err(RigError::field(
                "affine_calibration.translations",
                "between 1 and 16 translations",
            ));
        }
        if !translations
            .iter()
            .all(|t| finite3(t) && Vector3::from(*t).norm() > 1e-6)
        {
            return Err(RigError::field(
                "affine_calibration.translations",
                "finite and non-zero",
            ));
        }
        if !(1..=1000).contains(&spec.affine_calibration.frames) {
            return Err(RigError::field(
                "affine_calibration.frames",
                "between 1 and 1000",
            ));
        }
        let task = match spec.task.kind.as_str() {
            "translation" => TaskKind::Translation,
            "rotation-first" => TaskKind::RotationFirst,
            "rotation-last" => TaskKind::RotationLast,
            _ => {
                return Err(RigError::field(
                    "task.type",
                    "one of \"translation\", \"rotation-first\", \"rotation-last\"",
                ))
            }
        };
        let profile = match spec.task.profile {
            None | Some(ProfileSpec::Constant) => VelocityProfile::Constant,
            Some(ProfileSpec::Trapezoid { accel, decel }) => {
                VelocityProfile::trapezoid(accel, decel)
                    .map_err(|e| RigError::field("task.profile", &e.to_string()))?
            }
        };
        if !(spec.task.duration.is_finite() && spec.task.duration > 0.0) {
            return Err(RigError::field("task.duration", "must be > 0"));
        }
        let t = spec.tracking;
        let positive = |v: f64| v.is_finite() && v > 0.0;
        if !positive(t.gain)
            || !positive(t.dt)
            || !positive(t.depth_estimate)
            || !positive(t.convergence_px)
        {
            return Err(RigError::field(
                "tracking",
                "gain, dt, depth_estimate, convergence_px must be > 0",
            ));
        }
        if !(t.settle.is_finite() && t.settle >= 0.0) {
            return Err(RigError::field("tracking.settle", "must be >= 0"));
        }
        if !(spec.noise_px.is_finite() && spec.noise_px >= 0.0) {
            return Err(RigError::field("noise_px", "must be >= 0"));
        }
        if !finite3(&spec.task.centre.object_xyz) {
            return Err(RigError::field("task.centre.object_xyz", "not finite"));
        }
        let right = cams
            .pop()
            .ok_or(RigError::field("rig.cameras", "missing"))?;
        let left = cams
            .pop()
            .ok_or(RigError::field("rig.cameras", "missing"))?;
        Ok(Self {
            name: spec.name,
            cameras: [left, right],
            target_points: spec
                .target_points
                .iter()
                .map(|p| Vector3::from(*p))
                .collect(),
            initial: rig_pose(&spec.initial_rig_pose, "initial_rig_pose")?,
            desired: rig_pose(&spec.desired_rig_pose, "desired_rig_pose")?,
            calibration_translations: translations.iter().map(|t| Vector3::from(*t)).collect(),
            calibration_frames: spec.affine_calibration.frames,
            task,
            centre: Vector3::from(spec.task.centre.object_xyz),
            timing: TaskTiming {
                duration: spec.task.duration,
                rotation_fraction: spec.task.rotation_fraction,
                profile,
            },
            tracking: t,
            noise_px: spec.noise_px,
            seed: spec.seed,
        })
    }

    /// A point of the object in camera `cam`'s frame for the rig pose eMo.
    pub fn in_camera(&self, cam: usize, e_m_o: &Pose, x: &Vector3<f64>) -> Vector3<f64> {
        self.cameras[cam]
            .mount
            .inverse()
            .compose(e_m_o)
            .transform_point(x)
    }

    /// Noise-free pixel of an object point in camera `cam` (None when behind the camera).
    pub fn pixel(&self, cam: usize, e_m_o: &Pose, x: &Vector3<f64>) -> Option<Vector2<f64>> {
        self.cameras[cam]
            .camera
            .project(&self.in_camera(cam, e_m_o, x))
    }

    /// What the controller sees: the pixel (plus Gaussian noise when `noise` is given) read
    /// with the believed intrinsics (normalised coordinates of the believed camera).
    pub fn observe(
        &self,
        cam: usize,
        e_m_o: &Pose,
        x: &Vector3<f64>,
        noise: Option<(&mut ChaCha8Rng, &Normal<f64>)>,
    ) -> Option<Vector2<f64>> {
        let mut p = self.pixel(cam, e_m_o, x)?;
        if let Some((rng, normal)) = noise {
            p += Vector2::new(normal.sample(rng), normal.sample(rng));
        }
        Some(self.cameras[cam].estimate.pixel_to_normalized(&p))
    }

    /// Believed-normalised image coordinates back to pixels (the set-points in the image).
    pub fn to_pixel(&self, cam: usize, m: &Vector2<f64>) -> Vector2<f64> {
        self.cameras[cam].estimate.normalized_to_pixel(m)
    }

    /// Triangulates believed-normalised left/right coordinates with the TRUE rig: the Euclidean
    /// point in the true left camera frame (ground truth for tests and diagnostics).
    pub fn true_point(&self, left: &Vector2<f64>, right: &Vector2<f64>) -> Option<Vector3<f64>> {
        let truth = crate::stereo::law::DepthTriangulator::new(
            &self.cameras[0].mount,
            &self.cameras[1].mount,
        );
        let l = self.cameras[0]
            .camera
            .pixel_to_normalized(&self.to_pixel(0, left));
        let r = self.cameras[1]
            .camera
            .pixel_to_normalized(&self.to_pixel(1, right));
        truth.point(&l, &r)
    }
}
