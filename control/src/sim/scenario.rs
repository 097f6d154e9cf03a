//! The scenario file of `viservo simulate` (shared/scenarios/FORMAT.md, extended in
//! config/scenarios/FORMAT.md): parsed field by field so that every error names its field.

use nalgebra::{Vector2, Vector3};
use serde::de::DeserializeOwned;
use serde::Deserialize;
use serde_json::{Map, Value};
use viservo_geometry::homography::Method;
use viservo_geometry::{CameraIntrinsics, Pose, MAX_POINTS};

use super::camera_spec::{CameraSpec, EstimateSpec, PoseSpec};
use super::SimError;
use crate::law::ibvs::InteractionAt;
use crate::law::saturation::Saturation;

/// The law a scenario runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
pub enum LawKind {
    #[serde(rename = "ibvs")]
    Ibvs,
    #[serde(rename = "pbvs")]
    Pbvs,
    #[serde(rename = "2.5d")]
    Law25d,
}

impl LawKind {
    pub fn name(self) -> &'static str {
        match self {
            LawKind::Ibvs => "ibvs",
            LawKind::Pbvs => "pbvs",
            LawKind::Law25d => "2.5d",
        }
    }
}

/// `ibvs_depth`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum IbvsDepthKind {
    Estimate,
    True,
}

/// `features`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FeatureSource {
    Truth,
    Image,
}

#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(rename_all = "lowercase")]
enum InteractionSpec {
    Current,
    Desired,
    Mean,
}

#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields)]
struct SaturationSpec {
    linear: f64,
    angular: f64,
}

/// A validated scenario (everything typed and checked; see FORMAT.md for the meaning).
#[derive(Debug, Clone)]
pub struct Scenario {
    pub name: String,
    pub camera: CameraIntrinsics,
    pub width: f64,
    pub height: f64,
    pub camera_estimate: CameraIntrinsics,
    pub target_points: Vec<Vector3<f64>>,
    pub reference_points: [usize; 3],
    pub initial_pose: Pose,
    pub desired_pose: Pose,
    pub law: LawKind,
    pub gain: f64,
    pub dt: f64,
    pub iterations: usize,
    pub depth_estimate: f64,
    pub noise_px: f64,
    pub seed: u64,
    pub interaction: InteractionAt,
    pub ibvs_depth: IbvsDepthKind,
    pub features: FeatureSource,
    pub estimator: Method,
    pub saturation: Option<Saturation>,
    pub control_point: usize,
    /// Convergence threshold of the summary: final max image error (noise-free pixels).
    pub convergence_px: f64,
    /// The raw `planner` object (parsed by the planner module).
    pub planner: Option<Value>,
}

/// The most iterations a scenario may ask for (a typo guard: 10^7 rows is a 5 GB CSV).
pub const MAX_ITERATIONS: usize = 1_000_000;

/// The most CSV cells a run may produce (rows x columns).
pub const MAX_CELLS: usize = 20_000_000;

const FIELDS: &[&str] = &[
    "name",
    "camera",
    "camera_estimate",
    "target_points",
    "reference_points",
    "initial_pose",
    "desired_pose",
    "law",
    "gain",
    "dt",
    "iterations",
    "depth_estimate",
    "noise_px",
    "seed",
    "interaction",
    "ibvs_depth",
    "features",
    "estimator",
    "saturation",
    "control_point",
    "convergence_px",
    "planner",
];

fn field_err(field: &str, message: impl Into<String>) -> SimError {
    SimError::Field {
        field: field.to_string(),
        message: message.into(),
    }
}

fn required<T: DeserializeOwned>(obj: &Map<String, Value>, name: &str) -> Result<T, SimError> {
    match obj.get(name) {
        None => Err(field_err(name, "missing")),
        Some(v) => serde_json::from_value(v.clone()).map_err(|e| field_err(name, e.to_string())),
    }
}

fn optional<T: DeserializeOwned>(
    obj: &Map<String, Value>,
    name: &str,
) -> Result<Option<T>, SimError> {
    match obj.get(name) {
        None | Some(Value::Null) => Ok(None),
        Some(v) => serde_json::from_value(v.clone())
            .map(Some)
            .map_err(|e| field_err(name, e.to_string())),
    }
}

fn finite(field: &str, values: &[f64]) -> Result<(), SimError> {
    if values.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(field_err(field, "value is not finite"))
    }
}

fn positive(field: &str, v: f64) -> Result<f64, SimError> {
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(field_err(field, format!("must be finite and > 0, got {v}")))
    }
}

fn pose(obj: &Map<String, Value>, name: &str) -> Result<Pose, SimError> {
    let p: PoseSpec = required(obj, name)?;
    p.pose()
        .ok_or_else(|| field_err(name, "value is not finite"))
}

impl Scenario {
    /// Parses and validates a scenario (not a stereo-rig one: those go to `crate::stereo`).
    pub fn from_json(value: &Value) -> Result<Self, SimError> {
        let obj = value
            .as_object()
            .ok_or_else(|| SimError::Json("top level must be an object".into()))?;
        for key in obj.keys() {
            if !FIELDS.contains(&key.as_str()) {
                return Err(field_err(key, "unknown field"));
            }
        }
        let name: String = optional(obj, "name")?.unwrap_or_default();
        let cam: CameraSpec = required(obj, "camera")?;
        finite("camera", &cam.values())?;
        let camera = cam.intrinsics().map_err(|e| field_err("camera", e))?;
        positive("camera.width", cam.width)?;
        positive("camera.height", cam.height)?;
        let est: EstimateSpec = required(obj, "camera_estimate")?;
        let camera_estimate = est
            .intrinsics()
            .map_err(|e| field_err("camera_estimate", e))?;

        let pts: Vec<[f64; 3]> = required(obj, "target_points")?;
        if pts.is_empty() || pts.len() > MAX_POINTS {
            return Err(field_err(
                "target_points",
                format!("needs 1..={MAX_POINTS} points, got {}", pts.len()),
            ));
        }
        for p in &pts {
            finite("target_points", p)?;
        }
        let target_points: Vec<Vector3<f64>> = pts.iter().map(|p| Vector3::from(*p)).collect();
        let n = target_points.len();
        let reference_points: [usize; 3] = required(obj, "reference_points")?;
        if reference_points.iter().any(|&i| i >= n) {
            return Err(field_err(
                "reference_points",
                format!("index out of range (there are {n} points)"),
            ));
        }
        let [a, b, c] = reference_points;
        if a == b || b == c || a == c {
            return Err(field_err(
                "reference_points",
                "the three indices must differ",
            ));
        }
        let initial_pose = pose(obj, "initial_pose")?;
        let desired_pose = pose(obj, "desired_pose")?;
        for (field, p) in [
            ("initial_pose", &initial_pose),
            ("desired_pose", &desired_pose),
        ] {
            for (i, x) in target_points.iter().enumerate() {
                if p.transform_point(x).z <= 0.0 {
                    return Err(field_err(
                        field,
                        format!("target point {i} is behind the camera"),
                    ));
                }
            }
        }
        let law: LawKind = required(obj, "law")?;
        let gain = positive("gain", required(obj, "gain")?)?;
        let dt = positive("dt", required(obj, "dt")?)?;
        let iterations: usize = required(obj, "iterations")?;
        if iterations == 0 || iterations > MAX_ITERATIONS {
            return Err(field_err(
                "iterations",
                format!("must be in 1..={MAX_ITERATIONS}"),
            ));
        }
        // Every row is kept in memory: bound the table (~320 MB at 16 bytes a cell).
        let cells = iterations.saturating_mul(15 + 4 * n);
        if cells > MAX_CELLS {
            return Err(field_err(
                "iterations",
                format!(
                    "{iterations} rows of {} points exceed the {MAX_CELLS}-cell CSV limit",
                    n
                ),
            ));
        }
        let depth_estimate = positive("depth_estimate", required(obj, "depth_estimate")?)?;
        let noise_px: f64 = required(obj, "noise_px")?;
        if !(noise_px.is_finite() && noise_px >= 0.0) {
            return Err(field_err("noise_px", "must be finite and >= 0"));
        }
        let seed: u64 = required(obj, "seed")?;
        let interaction = match optional::<InteractionSpec>(obj, "interaction")? {
            None | Some(InteractionSpec::Current) => InteractionAt::Current,
            Some(InteractionSpec::Desired) => InteractionAt::Desired,
            Some(InteractionSpec::Mean) => InteractionAt::Mean,
        };
        let ibvs_depth = optional(obj, "ibvs_depth")?.unwrap_or(IbvsDepthKind::Estimate);
        let features = optional(obj, "features")?.unwrap_or(FeatureSource::Truth);
        let estimator = match optional::<String>(obj, "estimator")? {
            None => Method::Auto,
            Some(s) => Method::parse(&s).ok_or_else(|| {
                field_err(
                    "estimator",
                    format!("unknown estimator `{s}` (hl, dlt, vp, el, auto)"),
                )
            })?,
        };
        let saturation = match optional::<SaturationSpec>(obj, "saturation")? {
            None => None,
            Some(s) => Some(
                Saturation::new(s.linear, s.angular)
                    .map_err(|e| field_err("saturation", e.to_string()))?,
            ),
        };
        let control_point = optional(obj, "control_point")?.unwrap_or(reference_points[0]);
        if control_point >= n {
            return Err(field_err(
                "control_point",
                format!("index out of range (there are {n} points)"),
            ));
        }
        let convergence_px = match optional::<f64>(obj, "convergence_px")? {
            None => 0.5,
            Some(v) => positive("convergence_px", v)?,
        };
        let planner = obj.get("planner").cloned();
        Ok(Self {
            name,
            camera,
            width: cam.width,
            height: cam.height,
            camera_estimate,
            target_points,
            reference_points,
            initial_pose,
            desired_pose,
            law,
            gain,
            dt,
            iterations,
            depth_estimate,
            noise_px,
            seed,
            interaction,
            ibvs_depth,
            features,
            estimator,
            saturation,
            control_point,
            convergence_px,
            planner,
        })
    }

    /// Noise-free pixels of the target at `pose` through the TRUE camera (None behind it).
    pub fn project(&self, pose: &Pose, out: &mut Vec<Option<Vector2<f64>>>) {
        out.clear();
        out.extend(
            self.target_points
                .iter()
                .map(|p| self.camera.project(&pose.transform_point(p))),
        );
    }

    /// True when a pixel lies inside the image [0, width) x [0, height).
    pub fn in_image(&self, p: &Vector2<f64>) -> bool {
        p.x >= 0.0 && p.y >= 0.0 && p.x < self.width && p.y < self.height
    }
}
