//! The `camera`, `camera_estimate` and pose objects of a scenario file (FORMAT.md), shared by
//! the monocular parser (`sim::scenario`) and the stereo-rig one (`stereo::scenario`): the
//! same JSON shapes, read the same way. The checks return plain reasons; each caller wraps
//! them in its own error type with the name of the field it is reading.

use nalgebra::Vector3;
use serde::Deserialize;
use viservo_geometry::{CameraIntrinsics, Pose};

/// `camera`: the true intrinsics and the image size (pixels).
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct CameraSpec {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub width: f64,
    pub height: f64,
    #[serde(default)]
    pub skew: f64,
}

impl CameraSpec {
    /// Every number of the object, for a finiteness check.
    pub fn values(&self) -> [f64; 7] {
        [
            self.fx,
            self.fy,
            self.cx,
            self.cy,
            self.width,
            self.height,
            self.skew,
        ]
    }

    /// The intrinsics, or why `CameraIntrinsics` refuses them.
    pub fn intrinsics(&self) -> Result<CameraIntrinsics, String> {
        EstimateSpec {
            fx: self.fx,
            fy: self.fy,
            cx: self.cx,
            cy: self.cy,
            skew: self.skew,
        }
        .intrinsics()
    }
}

/// `camera_estimate`: the intrinsics the controller believes (no image size).
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct EstimateSpec {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    #[serde(default)]
    pub skew: f64,
}

impl EstimateSpec {
    /// The intrinsics, or why `CameraIntrinsics` refuses them.
    pub fn intrinsics(&self) -> Result<CameraIntrinsics, String> {
        CameraIntrinsics::new(self.fx, self.fy, self.cx, self.cy, self.skew)
            .map_err(|e| e.to_string())
    }
}

/// A pose `{"t": [..], "theta_u": [..]}`.
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct PoseSpec {
    pub t: [f64; 3],
    pub theta_u: [f64; 3],
}

impl PoseSpec {
    /// The pose, `None` when a component is not finite.
    pub fn pose(&self) -> Option<Pose> {
        self.t
            .iter()
            .chain(&self.theta_u)
            .all(|v| v.is_finite())
            .then(|| {
                Pose::from_translation_theta_u(&Vector3::from(self.t), &Vector3::from(self.theta_u))
            })
    }
}
