//! Affine structure of a projective frame: the plane at infinity from observed translations
//! (Ruf-Horaud Sec. 4.1), the projective translation between two points (Sec. 4.2), the R-T
//! decomposition about a centre point (Sec. 4.3) and the interpolation of both parts
//! (eq. 31 for translations; a fractional power for rotations, which the paper leaves open).

use nalgebra::{Matrix4, SymmetricEigen, Vector4};

use crate::error::{GeometryError, Result};
use crate::projective::displacement::normalize_displacement;
use crate::so3::{mcosc, sinc};

/// The largest number of calibration translations [`calibrate_plane_at_infinity`] accepts.
pub const MAX_TRANSLATIONS: usize = 16;

/// The plane at infinity and the direction (vanishing point) of each calibration translation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AffineCalibration {
    /// r4 = Pi_inf in the projective frame (unit norm, sign arbitrary; Ruf-Horaud eq. 7, 22).
    pub plane_at_infinity: Vector4<f64>,
    /// c3 of each translation (Ruf-Horaud eq. 21): H0_k = c3_k r4^T; only `[..count]` is valid.
    pub directions: [Vector4<f64>; MAX_TRANSLATIONS],
    /// Number of translations used.
    pub count: usize,
    /// sigma2 / sigma1 of the stacked H0: 0 on exact data, grows with noise.
    pub rank_one_residual: f64,
}

/// Affine calibration from n >= 1 projective translations (any scale), all between
/// reconstructions in the same projective frame (Ruf-Horaud Sec. 4.1, eq. 16-22, as corrected
/// in notes/ruf-horaud.md): gamma_k = trace(H_k)/4, H0_k = H_k/gamma_k - I (eq. 16), stack
/// the n H0_k into a 4n x 4 matrix of rank one [c3_1; ...; c3_n] r4^T; its first right singular
/// vector is r4 = v1 (eq. 22), and c3_k = H0_k v1 (= sigma1 u1 restricted to block k, eq. 21).
/// v1 is the dominant eigenvector of the 4x4 Gram matrix sum_k H0_k^T H0_k (the stack's
/// V Sigma^2 V^T): the rank-one gap sigma1 >> sigma2 makes it as accurate as an SVD of the
/// stack, with fixed-size storage whatever n.
pub fn calibrate_plane_at_infinity(translations: &[Matrix4<f64>]) -> Result<AffineCalibration> {
    let n = translations.len();
    if n == 0 {
        return Err(GeometryError::TooFewPoints { needed: 1, got: 0 });
    }
    if n > MAX_TRANSLATIONS {
        return Err(GeometryError::TooManyPoints {
            max: MAX_TRANSLATIONS,
            got: n,
        });
    }
    let mut h0s = [Matrix4::zeros(); MAX_TRANSLATIONS];
    let mut gram = Matrix4::zeros();
    for (k, h) in translations.iter().enumerate() {
        if let Some(i) = h.iter().position(|v| !v.is_finite()) {
            return Err(GeometryError::NotFinite { index: 16 * k + i });
        }
        let gamma = h.trace() / 4.0; // eq. 16; the determinant is unstable (Sec. 4.1)
        if gamma.abs() <= 1e-12 * h.norm() {
            return Err(GeometryError::ModelMismatch {
                reason: "trace 0: not a translation",
            });
        }
        h0s[k] = h / gamma - Matrix4::identity();
        gram += h0s[k].transpose() * h0s[k];
    }
    let eig = SymmetricEigen::new(gram);
    let mut order = [0usize, 1, 2, 3];
    order.sort_unstable_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
    let (l1, l2) = (
        eig.eigenvalues[order[0]],
        eig.eigenvalues[order[1]].max(0.0),
    );
    if l1.is_nan() || l1 <= 1e-24 {
        return Err(GeometryError::Degenerate {
            reason: "the translations are all zero",
        });
    }
    let r4: Vector4<f64> = eig.eigenvectors.column(order[0]).normalize();
    let mut directions = [Vector4::zeros(); MAX_TRANSLATIONS];
    for k in 0..n {
        directions[k] = h0s[k] * r4;
    }
    Ok(AffineCalibration {
        plane_at_infinity: r4,
        directions,
        count: n,
        rank_one_residual: (l2 / l1).sqrt(),
    })
}

/// A projective translation H_T = gamma (I + c3 r4^T) (Ruf-Horaud eq. 12-13).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProjectiveTranslation {
    /// H_T, scaled as eq. 26 gives it (trace H_T = 4 gamma).
    pub h: Matrix4<f64>,
    /// gamma = trace(H_T)/4 = r4^T M0 / r4^T M1 (eq. 25).
    pub gamma: f64,
}

impl ProjectiveTranslation {
    /// H_T(t) = gamma (1 - t) I + t H_T (Ruf-Horaud eq. 31): the t-fraction of the Euclidean
    /// distance, rigid for every t (extrapolates for t < 0 or t > 1).
    pub fn at(&self, t: f64) -> Matrix4<f64> {
        Matrix4::identity() * (self.gamma * (1.0 - t)) + self.h * t
    }
}

/// |r4^T M| relative to |r4| |M|: below this a point counts as being at infinity.
const AT_INFINITY_TOL: f64 = 1e-12;

/// The projective translation that moves the point M0 to M1 (Ruf-Horaud eq. 24-26):
/// H_T = gamma (I + M1 r4^T / r4^T M1 - M0 r4^T / r4^T M0), gamma = r4^T M0 / r4^T M1.
/// With this scale H_T M0 = gamma^2 M1 (eq. 23 holds up to scale, notes/ruf-horaud.md).
/// Errors if either point lies on the plane at infinity.
pub fn translation_between(
    m0: &Vector4<f64>,
    m1: &Vector4<f64>,
    plane_at_infinity: &Vector4<f64>,
) -> Result<ProjectiveTranslation> {
    let r4 = plane_at_infinity;
    for (i, v) in [m0, m1, r4].into_iter().enumerate() {
        if !v.iter().all(|x| x.is_finite()) {
            return Err(GeometryError::NotFinite { index: i });
        }
    }
    let (w0, w1) = (r4.dot(m0), r4.dot(m1));
    for (i, (w, m)) in [(w0, m0), (w1, m1)].into_iter().enumerate() {
        if w.abs() <= AT_INFINITY_TOL * r4.norm() * m.norm() {
            return Err(GeometryError::PointAtInfinity { index: i });
        }
    }
    let gamma = w0 / w1; // eq. 25
    let h = (Matrix4::identity() + m1 * r4.transpose() / w1 - m0 * r4.transpose() / w0) * gamma;
    Ok(ProjectiveTranslation { h, gamma })
}

/// Which part of an R-T decomposition comes first along the path.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RtOrder {
    /// Rotate about the start position of the centre point, then translate:
    /// H_RT = H_T H_R, H_R = H_T^-1 H_RT.
    RotationFirst,
    /// Translate, then rotate about the goal position of the centre point:
    /// H_RT = H_R H_T, H_R = H_RT H_T^-1 (the order of Ruf-Horaud eq. 27).
    RotationLast,
}

/// A projective displacement split into a translation of the centre point and a rotation whose
/// axis passes through it (Ruf-Horaud Sec. 4.3).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RtDecomposition {
    pub order: RtOrder,
    /// Moves the centre point from `centre_start` to `centre_goal` (eq. 26).
    pub translation: ProjectiveTranslation,
    /// The rotation H_R normalised to H_R/gamma_R (|det| = 1, fixed points: eigenvalue 1).
    pub rotation: Matrix4<f64>,
    /// M0, the centre point before the displacement.
    pub centre_start: Vector4<f64>,
    /// M1 = H_RT M0.
    pub centre_goal: Vector4<f64>,
}

/// R-T decomposition of a projective displacement `h_rt` about the centre point `centre`
/// (Ruf-Horaud Sec. 4.3, with the order fixed as in notes/ruf-horaud.md): M1 = H_RT M0, H_T
/// from eq. 26, then H_R = H_T^-1 H_RT (rotation first, axis through M0) or H_RT H_T^-1
/// (rotation last, axis through M1).
pub fn decompose_rt(
    h_rt: &Matrix4<f64>,
    centre: &Vector4<f64>,
    plane_at_infinity: &Vector4<f64>,
    order: RtOrder,
) -> Result<RtDecomposition> {
    let m1 = h_rt * centre;
    let translation = translation_between(centre, &m1, plane_at_infinity)?;
    let h_t_inv = translation
        .h
        .try_inverse()
        .ok_or(GeometryError::Degenerate {
            reason: "singular projective translation",
        })?;
    let h_r = match order {
        RtOrder::RotationFirst => h_t_inv * h_rt,
        RtOrder::RotationLast => h_rt * h_t_inv,
    };
    let rotation = normalize_displacement(&h_r)?;
    Ok(RtDecomposition {
        order,
        translation,
        rotation,
        centre_start: *centre,
        centre_goal: m1,
    })
}

/// Rotation angle theta in [0, pi] of a normalised projective rotation A (real eigenvalue 1):
/// cos from trace A = 2 + 2 cos theta, sin from trace((A - A^-1)^2) = -8 sin^2 theta, so that
/// small angles are as accurate as large ones.
pub fn rotation_angle(a: &Matrix4<f64>) -> Result<f64> {
    let a_inv = a.try_inverse().ok_or(GeometryError::Degenerate {
        reason: "singular projective rotation",
    })?;
    let d = a - a_inv;
    let sin2 = (-(d * d).trace() / 8.0).max(0.0);
    let cos = (a.trace() - 2.0) / 2.0;
    let theta = sin2.sqrt().atan2(cos);
    if !theta.is_finite() {
        return Err(GeometryError::NotFinite { index: 0 });
    }
    Ok(theta)
}

/// A^t for a normalised projective rotation A (rigid rotation by t theta about the same axis).
///
/// A is similar to diag(R_z(theta), 1, 1), so its minimal polynomial is
/// (lambda - 1)(lambda^2 - 2 cos(theta) lambda + 1) and A^t = a0 I + a1 A + a2 A^2, where the
/// quadratic interpolates lambda^t at 1 and e^{+-i theta}:
/// a0 + a2 = (1 - cos((t-1) theta)) / (1 - cos theta), a2 - a0 = sin((t-1) theta) / sin theta,
/// a1 = 1 - (a0 + a2); written with sinc and (1 - cos x)/x^2 to stay exact as theta -> 0.
/// Errors near theta = pi, where the sense of the rotation is undetermined.
pub fn rotation_power(a: &Matrix4<f64>, t: f64) -> Result<Matrix4<f64>> {
    if !t.is_finite() {
        return Err(GeometryError::NotFinite { index: 0 });
    }
    let theta = rotation_angle(a)?;
    if sinc(theta) < 1e-6 {
        return Err(GeometryError::Degenerate {
            reason: "rotation of ~180 degrees: its interpolation is ambiguous",
        });
    }
    let u = t - 1.0;
    let s = u * u * mcosc(u * theta) / mcosc(theta);
    let d = u * sinc(u * theta) / sinc(theta);
    let (a0, a2) = ((s - d) / 2.0, (s + d) / 2.0);
    Ok(Matrix4::identity() * a0 + a * (1.0 - s) + a * a * a2)
}
