//! viservo geometry: the pure, allocation-free geometric core.
//!
//! Conventions (Malis eq. 12-15, 36; see `shared/notes/geometry-pitfalls.md`):
//! p_cur ~ H p_des in pixels; in normalised coordinates m = K^-1 p,
//! H_e = K^-1 H K = R + (t/d*) n*^T with X_cur = R X_des + t and n*.X_des = d*.
//!
//! Every solver takes slices of at most [`MAX_POINTS`] points, keeps fixed-size stack storage,
//! and returns a `Result` with a `Copy` [`GeometryError`].

// `!(x > tol)` is this crate's idiom for "not above the tolerance, or NaN": it rejects NaN
// where `x <= tol` would let it through, which is the point of writing it that way.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod camera;
pub mod decompose;
pub mod error;
pub mod fundamental;
pub mod homography;
pub mod linalg;
pub mod projective;
pub mod se3;
pub mod so3;

pub use camera::CameraIntrinsics;
pub use error::{GeometryError, Result, MAX_POINTS};
pub use se3::Pose;
