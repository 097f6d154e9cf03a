//! Normalised 8-point fundamental matrix with rank 2 (Hartley's conditioning; the weak
//! calibration of the stereo rig that Ruf-Horaud Sec. 2.4 starts from).
//!
//! Convention: x2^T F x1 = 0 for homogeneous pixels x1 (first image) and x2 (second image);
//! F e1 = 0 and F^T e2 = 0.

use nalgebra::{Matrix3, Vector2, Vector3};

use crate::error::{GeometryError, Result};
use crate::homography::validate_correspondences;
use crate::linalg::{hartley_normalization, svd3, NullSpace};

/// Normalised 8-point algorithm (Hartley 1997): condition both images, solve the linear
/// system x2^T F x1 = 0 by a heap-free QR null space, enforce rank 2 by zeroing the smallest
/// singular value, undo the conditioning. Returns F with unit Frobenius norm.
///
/// Needs N >= 8 correspondences in general position (not all on one plane, the rig's baseline
/// not zero); otherwise the null space is not one-dimensional and a
/// [`GeometryError::Degenerate`] is returned.
pub fn eight_point(x1: &[Vector2<f64>], x2: &[Vector2<f64>]) -> Result<Matrix3<f64>> {
    validate_correspondences(x1, x2, 8)?;
    let t1 = hartley_normalization(x1)?;
    let t2 = hartley_normalization(x2)?;
    let mut ns = NullSpace::<9>::new();
    for (a, b) in x1.iter().zip(x2) {
        let p = t1 * Vector3::new(a.x, a.y, 1.0);
        let q = t2 * Vector3::new(b.x, b.y, 1.0);
        // q^T F p = sum_ij q_i F_ij p_j, with F stored row-major in the unknown vector.
        let mut row = [0.0; 9];
        for i in 0..3 {
            for j in 0..3 {
                row[3 * i + j] = q[i] * p[j];
            }
        }
        ns.push(row);
    }
    // A unique F needs a one-dimensional null space: the second smallest singular value must
    // stay clear of zero (planar scenes or a zero baseline leave a 3-dimensional one). The
    // test is certified without the spectrum estimates when the gap is clear.
    let (f, determined) = ns.solve_separated(1e-10)?;
    if !determined {
        return Err(GeometryError::Degenerate {
            reason: "the correspondences do not determine F (planar scene or zero baseline?)",
        });
    }
    let f_hat = Matrix3::new(f[0], f[1], f[2], f[3], f[4], f[5], f[6], f[7], f[8]);
    let f_hat = enforce_rank2(&f_hat)?;
    let f = t2.transpose() * f_hat * t1;
    let norm = f.norm();
    if !(norm > 0.0 && norm.is_finite()) {
        return Err(GeometryError::Numerical {
            reason: "F vanished after de-normalisation",
        });
    }
    Ok(f / norm)
}

/// Closest rank-2 matrix in Frobenius norm: F - sigma3 u3 v3^T (subtracting the smallest
/// singular triplet rather than recomposing, so F is untouched when it is already rank 2).
/// The Jacobi SVD of crate::linalg is used: nalgebra's 3x3 SVD goes through M^T M and misses
/// a rank-2 F by ~1e-10 relative on recomposition.
fn enforce_rank2(f: &Matrix3<f64>) -> Result<Matrix3<f64>> {
    let s = svd3(f)?;
    Ok(f - s.u.column(2) * s.v.column(2).transpose() * s.singular_values[2])
}

/// The epipoles of F: e1 (first image, F e1 = 0) and e2 (second image, F^T e2 = 0), as unit
/// homogeneous 3-vectors (sign arbitrary; a third coordinate near 0 means an epipole at
/// infinity, which is valid). Errors on a non-finite F or one whose rank is not 2.
pub fn epipoles(f: &Matrix3<f64>) -> Result<(Vector3<f64>, Vector3<f64>)> {
    if let Some(i) = f.iter().position(|v| !v.is_finite()) {
        return Err(GeometryError::NotFinite { index: i });
    }
    let s = svd3(f)?; // Degenerate below rank 2
    let sv = s.singular_values;
    if sv[2] > 1e-6 * sv[0] {
        return Err(GeometryError::ModelMismatch {
            reason: "F is not rank 2",
        });
    }
    let e1 = s.v.column(2).normalize();
    let e2 = s.u.column(2).normalize();
    Ok((e1, e2))
}

/// Algebraic epipolar residual x2^T F x1 of one correspondence (pixels in, F as above).
pub fn epipolar_residual(f: &Matrix3<f64>, x1: &Vector2<f64>, x2: &Vector2<f64>) -> f64 {
    Vector3::new(x2.x, x2.y, 1.0).dot(&(f * Vector3::new(x1.x, x1.y, 1.0)))
}

/// Sampson error of one correspondence under F (Hartley-Zisserman eq. 11.9), the first-order
/// squared geometric distance to x2^T F x1 = 0:
/// (x2^T F x1)^2 / ((F x1)_1^2 + (F x1)_2^2 + (F^T x2)_1^2 + (F^T x2)_2^2), for homogeneous
/// x1, x2 with last coordinate 1; zero when both epipolar lines are undefined (the point is at
/// both epipoles).
pub fn sampson_error(f: &Matrix3<f64>, x1: &Vector3<f64>, x2: &Vector3<f64>) -> f64 {
    let a = f * x1;
    let b = f.tr_mul(x2);
    let s = x2.dot(&a);
    let g = a.x * a.x + a.y * a.y + b.x * b.x + b.y * b.y;
    if g > 0.0 {
        s * s / g
    } else {
        0.0
    }
}
