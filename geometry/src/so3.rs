//! SO(3): skew matrices, the exponential map (Rodrigues) and its inverse as theta-u,
//! robust near theta = 0 and theta = pi (Mezouar eq. 7-9).

use nalgebra::{Matrix3, Vector3};

use crate::error::Result;
use crate::linalg::svd3;

/// [v]x such that [v]x w = v x w.
pub fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// sin(x)/x, with its Taylor series near 0 (ViSP's vpMath::sinc).
pub fn sinc(x: f64) -> f64 {
    if x.abs() < 1e-4 {
        1.0 - x * x / 6.0
    } else {
        x.sin() / x
    }
}

/// (1 - cos x)/x^2 (ViSP's vpMath::mcosc), computed as sinc(x/2)^2 / 2 from
/// 1 - cos x = 2 sin^2(x/2): the textbook form loses half the digits to cancellation for
/// small x (relative error ~1e-8 at x = 1e-4).
pub fn mcosc(x: f64) -> f64 {
    let s = sinc(0.5 * x);
    0.5 * s * s
}

/// (1 - sinc x)/x^2 (ViSP's vpMath::msinc). The direct form cancels as 1 - sinc x ~ x^2/6,
/// so below 0.1 its Taylor series is used (next term x^8/39916800 < 3e-16).
pub fn msinc(x: f64) -> f64 {
    if x.abs() < 0.1 {
        let x2 = x * x;
        1.0 / 6.0 - x2 * (1.0 / 120.0 - x2 * (1.0 / 5040.0 - x2 / 362_880.0))
    } else {
        (1.0 - x.sin() / x) / (x * x)
    }
}

/// R = exp([theta u]x) = I + sinc(theta) [theta u]x + mcosc(theta) [theta u]x^2
/// (Rodrigues; Mezouar eq. 7).
pub fn exp(theta_u: &Vector3<f64>) -> Matrix3<f64> {
    let theta = theta_u.norm();
    let w = skew(theta_u);
    Matrix3::identity() + w * sinc(theta) + w * w * mcosc(theta)
}

/// theta-u = log(R) with theta in [0, pi] (Mezouar eq. 8-9).
///
/// theta = atan2(|R - R^T| / 2, (tr R - 1) / 2) rather than eq. 9's arccos, which near 0 only
/// resolves theta to ~sqrt(eps) = 1e-8 rad (and near pi likewise).
///
/// Near 0 the axis comes from the antisymmetric part divided by sinc (exact to first order);
/// near pi the antisymmetric part vanishes, so the axis is read from the symmetric part
/// (R + I)/2 = u u^T (largest column), with its sign fixed by the antisymmetric part.
/// `r` is assumed to be a rotation; a non-orthogonal input gives the log of its nearest
/// reading, never NaN.
pub fn log(r: &Matrix3<f64>) -> Vector3<f64> {
    let a = Vector3::new(
        r[(2, 1)] - r[(1, 2)],
        r[(0, 2)] - r[(2, 0)],
        r[(1, 0)] - r[(0, 1)],
    );
    let c = ((r.trace() - 1.0) * 0.5).clamp(-1.0, 1.0);
    let s = 0.5 * a.norm(); // sin(theta)
    let theta = s.atan2(c);
    if c > -0.9 {
        // theta < ~154 deg: a = 2 sin(theta) u is well conditioned.
        return a * (0.5 / sinc(theta));
    }
    // Near pi: u u^T = (R - cos(theta) I) / (1 - cos(theta)) from the symmetric part.
    let sym = (r + r.transpose()) * 0.5;
    let m = (sym - Matrix3::identity() * c) / (1.0 - c);
    let (mut k, mut best) = (0, m[(0, 0)]);
    for i in 1..3 {
        if m[(i, i)] > best {
            k = i;
            best = m[(i, i)];
        }
    }
    let mut u: Vector3<f64> = m.column(k).into_owned() / best.max(f64::MIN_POSITIVE).sqrt();
    let un = u.norm();
    if un > 0.0 {
        u /= un;
    }
    if u.dot(&a) < 0.0 {
        u = -u;
    }
    u * theta
}

/// Angle of a rotation matrix in [0, pi], from the same atan2 as [`log`].
pub fn angle(r: &Matrix3<f64>) -> f64 {
    log(r).norm()
}

/// Projects a 3x3 matrix onto SO(3): the nearest rotation in Frobenius norm, U diag(1, 1,
/// det(U V^T)) V^T (Kabsch / polar factor), det = +1.
///
/// Errors: a non-finite entry (`NotFinite`), rank below 2 (`Degenerate`: no unique nearest
/// rotation).
pub fn try_orthonormalize(m: &Matrix3<f64>) -> Result<Matrix3<f64>> {
    let svd = svd3(m)?;
    let mut d = Matrix3::identity();
    if (svd.u * svd.v.transpose()).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    Ok(svd.u * d * svd.v.transpose())
}

/// [`try_orthonormalize`] for matrices known to be close to a rotation (re-projection after
/// integration). A matrix with no nearest rotation (non-finite, rank < 2) is returned
/// unchanged, so a caller that needs to detect it must use [`try_orthonormalize`].
pub fn orthonormalize(m: &Matrix3<f64>) -> Matrix3<f64> {
    try_orthonormalize(m).unwrap_or(*m)
}

/// The rotation error angle between two rotations: angle(a^T b), in radians.
pub fn distance(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    angle(&(a.transpose() * b))
}
