//! Planar DLT, Hartley-normalised (N >= 4).
//!
//! For a planar target every correspondence satisfies m_cur ~ H m_des (Malis eq. 15, written
//! for all points of a planar object). With m_des = (x, y, 1) and m_cur = (u, v, 1),
//! m_cur x (H m_des) = 0 gives two independent linear equations in h = vec_row(H):
//!   [-x -y -1  0  0  0  ux uy u] h = 0
//!   [ 0  0  0 -x -y -1  vx vy v] h = 0
//! (Hartley-Zisserman Alg. 4.2). Both point sets are first normalised (Hartley 1997) so that
//! the 2N x 9 system is well conditioned; its null vector is found by [`NullSpace`], then
//! de-normalised, H = T_cur^-1 H_n T_des, and scaled by [`normalize_euclidean`].

use nalgebra::{Matrix3, Vector2};

use crate::error::{GeometryError, Result};
use crate::homography::{
    normalize_euclidean, validate_correspondences, HomographyEstimate, Method,
};
use crate::linalg::{apply_similarity, hartley_normalization, invert_similarity, NullSpace};

/// Fewest correspondences that determine a homography (8 equations, 8 degrees of freedom).
pub const MIN_POINTS: usize = 4;

/// Rank test: the data determine H only if the 8th singular value of the normalised system is
/// clearly non-zero. Normalised entries are O(1), so a relative threshold works for any N.
const RANK_TOL: f64 = 1e-9;

/// Planar DLT estimate of the Euclidean homography (normalised coordinates in and out).
///
/// Errors: the checks of [`validate_correspondences`] (lengths, count, finiteness,
/// duplicates), and `Degenerate` when the points do not determine a homography (three of
/// four collinear, all collinear, ...). Noise or non-planar data are not errors here: the
/// least-squares homography is returned; use `max_transfer_error` to judge its fit.
pub fn estimate(desired: &[Vector2<f64>], current: &[Vector2<f64>]) -> Result<HomographyEstimate> {
    validate_correspondences(desired, current, MIN_POINTS)?;
    let t_des = hartley_normalization(desired)?;
    let t_cur = hartley_normalization(current)?;
    let mut system = NullSpace::<9>::new();
    for (d, c) in desired.iter().zip(current) {
        let m = apply_similarity(&t_des, d);
        let p = apply_similarity(&t_cur, c);
        let (x, y, u, v) = (m.x, m.y, p.x, p.y);
        system.push([-x, -y, -1.0, 0.0, 0.0, 0.0, u * x, u * y, u]);
        system.push([0.0, 0.0, 0.0, -x, -y, -1.0, v * x, v * y, v]);
    }
    // The rank test is certified without the spectrum estimates when the gap is clear (the
    // usual case), which is most of the cost of a full `solve`.
    let (hv, determined) = system.solve_separated(RANK_TOL)?;
    if !determined {
        return Err(GeometryError::Degenerate {
            reason: "points do not determine a homography (collinear subsets)",
        });
    }
    let h_n = Matrix3::new(
        hv[0], hv[1], hv[2], hv[3], hv[4], hv[5], hv[6], hv[7], hv[8],
    );
    let h = invert_similarity(&t_cur) * h_n * t_des;
    let h = normalize_euclidean(&h)?;
    Ok(HomographyEstimate {
        h,
        method: Method::Dlt,
        reference_points: None,
        epipole: None,
    })
}
