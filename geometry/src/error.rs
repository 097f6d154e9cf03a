//! Typed, `Copy` errors of every geometric solver (cheap to return from the servo cycle).

use thiserror::Error;

/// The largest number of point correspondences a solver accepts. Solvers keep fixed-size
/// stack storage and never allocate; more points is a [`GeometryError::TooManyPoints`].
pub const MAX_POINTS: usize = 256;

/// Why a geometric computation refused its input or could not produce an answer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum GeometryError {
    /// A coordinate, matrix entry or parameter is NaN or infinite.
    #[error("input value is not finite (NaN or infinity) at point {index}")]
    NotFinite { index: usize },
    /// A camera parameter is invalid (focal length not positive, or not finite).
    #[error("invalid camera intrinsics: {reason}")]
    InvalidIntrinsics { reason: &'static str },
    /// The method needs more correspondences than it was given.
    #[error("too few points: the method needs at least {needed}, got {got}")]
    TooFewPoints { needed: usize, got: usize },
    /// More correspondences than the fixed capacity of the solvers.
    #[error("too many points: at most {max} are supported, got {got}")]
    TooManyPoints { max: usize, got: usize },
    /// The desired and current point lists differ in length.
    #[error("mismatched lengths: {desired} desired points but {current} current points")]
    LengthMismatch { desired: usize, current: usize },
    /// Two points of the same image coincide.
    #[error("points {first} and {second} coincide")]
    DuplicatePoints { first: usize, second: usize },
    /// The stated image noise is not a finite positive standard deviation.
    #[error("invalid image noise: {reason}")]
    InvalidNoise { reason: &'static str },
    /// The stated normal of the reference plane is zero or not finite.
    #[error("invalid normal prior: {reason}")]
    InvalidNormalPrior { reason: &'static str },
    /// The three reference points are (nearly) collinear, or an index is out of range or repeated.
    #[error("invalid reference points: {reason}")]
    InvalidReferencePoints { reason: &'static str },
    /// A homogeneous point has a (near) zero last coordinate where a finite point is needed,
    /// or an image point lies beyond `homography::MAX_COORDINATE` (normalised units).
    #[error("point {index} is at infinity")]
    PointAtInfinity { index: usize },
    /// The configuration does not determine the model (all points collinear, rank too low, ...).
    #[error("degenerate configuration: {reason}")]
    Degenerate { reason: &'static str },
    /// The data do not fit the model the caller asked for (e.g. DLT on a non-planar target).
    #[error("the data do not fit the model: {reason}")]
    ModelMismatch { reason: &'static str },
    /// No decomposition candidate satisfies the physical constraints (positive depths, det R = 1).
    #[error("no physically valid decomposition")]
    NoValidDecomposition,
    /// An iterative or spectral routine failed to converge.
    #[error("numerical failure: {reason}")]
    Numerical { reason: &'static str },
}

/// Result alias of the geometry crate.
pub type Result<T> = core::result::Result<T, GeometryError>;
