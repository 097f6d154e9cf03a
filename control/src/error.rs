//! Typed, `Copy` errors of the control crate (cheap to return from the servo cycle).

use thiserror::Error;
use viservo_geometry::GeometryError;

/// Why a control step, a plan or a simulation refused its input.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum ControlError {
    /// The geometric estimation under the law failed.
    #[error("geometry: {0}")]
    Geometry(#[from] GeometryError),
    /// A configuration value is out of its domain (named).
    #[error("invalid parameter `{name}`: {reason}")]
    InvalidParameter {
        name: &'static str,
        reason: &'static str,
    },
    /// The law needs more valid features than it was given.
    #[error("too few features: the law needs {needed}, got {got}")]
    TooFewFeatures { needed: usize, got: usize },
    /// A feature value is NaN or infinite.
    #[error("feature {index} is not finite")]
    NotFinite { index: usize },
    /// A point has a non-positive depth (behind the camera).
    #[error("point {index} is behind the camera")]
    BehindCamera { index: usize },
    /// The interaction matrix (or another system) is singular.
    #[error("singular system: {reason}")]
    Singular { reason: &'static str },
    /// A plan was sampled outside its domain or could not be built.
    #[error("planner: {reason}")]
    Planner { reason: &'static str },
}
