//! Projective stereo geometry of a weakly calibrated rig (Ruf-Horaud Sec. 2.4-4.3).
//!
//! Frame: the canonical pair of the fundamental matrix, P1 = [I | 0], P2 = [[e']x F | e'];
//! a reconstruction M is a projectivity S_E^-1 away from the Euclidean one (eq. 4). A rigid
//! motion T of the scene shows as the projective displacement H = gamma S_E^-1 T S_E (eq. 6).
//! Points are homogeneous 4-vectors of arbitrary scale and sign.

pub mod affine;
pub mod camera_pair;
pub mod displacement;

pub use affine::{
    calibrate_plane_at_infinity, decompose_rt, rotation_angle, rotation_power, translation_between,
    AffineCalibration, ProjectiveTranslation, RtDecomposition, RtOrder, MAX_TRANSLATIONS,
};
pub use camera_pair::CameraPair;
pub use displacement::{
    displacement_gamma, estimate_displacement, estimate_homography4, normalize_displacement,
    DisplacementInvariants,
};
