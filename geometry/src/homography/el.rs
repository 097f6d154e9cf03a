//! EL: the essential matrix by the normalised 8-point algorithm with the Huang-Faugeras
//! constraints imposed a posteriori (Malis Sec. 2.2.3 and 2.3.1, eq. 19-20, 33-34), then the
//! homography of the plane of the three reference points (eq. 36).
//!
//! In normalised coordinates the fundamental matrix of `fundamental::eight_point` is the
//! essential matrix E = [t]x R (eq. 33-34, A = I). Huang-Faugeras: with E = U diag(s1, s2, s3)
//! V^T, the closest essential matrix is U diag(s, s, 0) V^T, s = (s1 + s2) / 2; it factors as
//! [t]x R with t = +-u3 and R = U W V^T or U W^T V^T, W = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]
//! (Tsai-Huang, Hartley-Zisserman Result 9.19); of the four, the one that puts the most
//! points in front of both cameras is kept. The three reference points are triangulated
//! with it (|t| = 1), their plane n*.X = d* gives H_e = R + t n*^T / d* (eq. 36): the scale
//! of t cancels in t / d*.

use nalgebra::{Matrix3, Vector2, Vector3};

use crate::error::{GeometryError, Result};
use crate::fundamental::eight_point;
use crate::homography::hl::resolve_reference_points;
use crate::homography::{
    normalize_euclidean, validate_correspondences, HomographyEstimate, Method,
};
use crate::linalg::svd3;

/// The normalised 8-point algorithm needs eight correspondences.
pub const MIN_POINTS: usize = 8;

/// The motion read from the essential matrix: R and the unit translation direction
/// (X_cur = R X_des + t, |t| = 1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EssentialMotion {
    pub rotation: Matrix3<f64>,
    pub translation: Vector3<f64>,
    /// How many points lie in front of both cameras with this motion.
    pub in_front: usize,
}

/// R and t / |t| from the essential matrix with the Huang-Faugeras constraints (EL).
///
/// Errors: those of `fundamental::eight_point` (`Degenerate` for planar targets and pure
/// rotations, where E is undetermined), `NoValidDecomposition` when no candidate puts a
/// point in front of both cameras.
pub fn estimate_motion(
    desired: &[Vector2<f64>],
    current: &[Vector2<f64>],
) -> Result<EssentialMotion> {
    validate_correspondences(desired, current, MIN_POINTS)?;
    let e = eight_point(desired, current)?;
    let svd = svd3(&e)?;
    // Rotations from U and V: flip signs so both are proper (E is defined up to sign).
    let mut u = svd.u;
    let mut v = svd.v;
    if u.determinant() < 0.0 {
        u = -u;
    }
    if v.determinant() < 0.0 {
        v = -v;
    }
    let w = Matrix3::new(0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0);
    let t: Vector3<f64> = u.column(2).into_owned();
    let mut best: Option<EssentialMotion> = None;
    for r in [u * w * v.transpose(), u * w.transpose() * v.transpose()] {
        for t in [t, -t] {
            let in_front = desired
                .iter()
                .zip(current)
                .filter(|(d, c)| matches!(triangulate(&r, &t, d, c), Some((zd, zc)) if zd > 0.0 && zc > 0.0))
                .count();
            if best.is_none_or(|b| in_front > b.in_front) {
                best = Some(EssentialMotion {
                    rotation: r,
                    translation: t,
                    in_front,
                });
            }
        }
    }
    match best {
        Some(m) if m.in_front > 0 => Ok(m),
        _ => Err(GeometryError::NoValidDecomposition),
    }
}

/// Depths (Z*, Z) of a correspondence under (R, t): Z* minimises |m x (Z* R m* + t)| and
/// Z = (R X* + t)_z. None when the rays are parallel (no parallax for this point).
pub(crate) fn triangulate(
    r: &Matrix3<f64>,
    t: &Vector3<f64>,
    des: &Vector2<f64>,
    cur: &Vector2<f64>,
) -> Option<(f64, f64)> {
    let m_des = Vector3::new(des.x, des.y, 1.0);
    let m_cur = Vector3::new(cur.x, cur.y, 1.0);
    let a = m_cur.cross(&(r * m_des));
    let b = m_cur.cross(t);
    let aa = a.norm_squared();
    if !(aa > 1e-24) {
        return None;
    }
    let z_des = -a.dot(&b) / aa;
    let z_cur = (r * m_des * z_des + t).z;
    Some((z_des, z_cur))
}

/// H_e = R + t n*^T / d* (Malis eq. 36) of the plane through the three reference points,
/// triangulated with the motion (R, t) (any scale of t: it cancels in t / d*), and the plane's
/// unit normal n* (desired frame, d* > 0: oriented away from the camera).
///
/// Errors: `Degenerate` when a reference point has no parallax or the plane passes through
/// the desired optical centre.
pub(crate) fn reference_plane_homography(
    r: &Matrix3<f64>,
    t: &Vector3<f64>,
    desired: &[Vector2<f64>],
    current: &[Vector2<f64>],
    refs: [usize; 3],
) -> Result<(Matrix3<f64>, Vector3<f64>)> {
    let mut x = [Vector3::zeros(); 3];
    for (xi, &i) in x.iter_mut().zip(&refs) {
        let (z_des, _) =
            triangulate(r, t, &desired[i], &current[i]).ok_or(GeometryError::Degenerate {
                reason: "a reference point has no parallax",
            })?;
        *xi = Vector3::new(desired[i].x, desired[i].y, 1.0) * z_des;
    }
    let mut n = (x[1] - x[0]).cross(&(x[2] - x[0]));
    let norm = n.norm();
    let mut d = n.dot(&x[0]);
    if !(norm > 0.0) || !(d.abs() > 1e-12 * norm * x[0].norm()) {
        return Err(GeometryError::Degenerate {
            reason: "the reference plane passes through the camera",
        });
    }
    if d < 0.0 {
        n = -n;
        d = -d;
    }
    Ok((r + t * n.transpose() / d, n / norm))
}

/// EL estimate of the Euclidean homography of the plane of `reference_points` (largest
/// desired triangle when `None`); the epipole is t (current image, normalised coordinates).
///
/// Errors: as [`estimate_motion`], `InvalidReferencePoints`, and `Degenerate` when the
/// reference plane passes through the desired optical centre or a reference point cannot be
/// triangulated.
pub fn estimate(
    desired: &[Vector2<f64>],
    current: &[Vector2<f64>],
    reference_points: Option<[usize; 3]>,
) -> Result<HomographyEstimate> {
    validate_correspondences(desired, current, MIN_POINTS)?;
    let refs = resolve_reference_points(desired, current, reference_points)?;
    let motion = estimate_motion(desired, current)?;
    let (r, t) = (motion.rotation, motion.translation);
    let (h, _) = reference_plane_homography(&r, &t, desired, current, refs)?;
    Ok(HomographyEstimate {
        h: normalize_euclidean(&h)?,
        method: Method::El,
        reference_points: Some(refs),
        epipole: Some(t),
    })
}
