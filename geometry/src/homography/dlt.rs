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
use crate::linalg::{
    apply_similarity, hartley_normalization, invert_similarity, smallest_eigenvalue_above,
    solve_separated_gram, NullSpace,
};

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
    estimate_unless_farther(desired, current, None)?.ok_or(GeometryError::Numerical {
        reason: "the DLT was not solved", // only with a tolerance (none here)
    })
}

/// [`estimate`], or `None` when no homography maps every desired point to within `tolerance`
/// (normalised units) of its current match, which the smallest singular value of the
/// normalised system certifies without solving it (`linalg::smallest_eigenvalue_above`):
/// `homography::estimate`'s `Auto` asks whether the DLT fits within its planarity tolerance,
/// and on a non-planar target the answer is no.
///
/// Why that bound holds: with m_j = (x, y, 1) and (u, v) the normalised points, the two rows
/// of point j times h are (h3 . m_j) (u - u'_j, v - v'_j), (u'_j, v'_j) the transfer of m_j,
/// and |h3 . m_j| <= |m_j| for |h| = 1, so ||A h||^2 <= max_j e'_j^2 sum_j |m_j|^2 with e'_j
/// the transfer distance there, s e_j for the normalising scale s of the current points and
/// e_j the distance in the caller's coordinates. So sigma_min(A)^2 > tolerance^2 s^2 sum_j
/// |m_j|^2 leaves max_j e_j > tolerance for every H. Measured (`hl_count ... auto`, non-planar
/// scenes, the noise not stated): noise-free N = 8 / 12 / 100 54.1k / 57.5k / 261.1k ->
/// 40.0k / 51.4k / 242.7k instructions per `Auto` estimate + decomposition; with 1 px of noise
/// 149.3k -> 152.6k at N = 12 (HL then needs the DLT more often and forms it itself), 592.9k
/// -> 586.9k at N = 100; near the goal (`near`, 0.05 px, where the DLT fits) 23.3k -> 23.5k,
/// the cost of the failed test (then on the QR's factor; on the normal matrix since the
/// DLT is solved from it).
pub(crate) fn estimate_within(
    desired: &[Vector2<f64>],
    current: &[Vector2<f64>],
    tolerance: f64,
) -> Result<Option<HomographyEstimate>> {
    estimate_unless_farther(desired, current, Some(tolerance))
}

/// The normal matrix's answer is taken when the gap sigma_8 / sigma_1 of the normalised system
/// is certified above this: its null vector's error, ~eps / gap^2, is then below ~1e-10
/// (a few 1e-16 at the gaps of 0.05-0.3 of well-spread points), and the rank test of the QR
/// path ([`RANK_TOL`], far below) would pass.
const GRAM_GAP: f64 = 1e-2;

#[inline(always)]
fn estimate_unless_farther(
    desired: &[Vector2<f64>],
    current: &[Vector2<f64>],
    tolerance: Option<f64>,
) -> Result<Option<HomographyEstimate>> {
    validate_correspondences(desired, current, MIN_POINTS)?;
    let t_des = hartley_normalization(desired)?;
    let t_cur = hartley_normalization(current)?;
    let normalised = desired.iter().zip(current).map(|(d, c)| {
        let m = apply_similarity(&t_des, d);
        let p = apply_similarity(&t_cur, c);
        (m.x, m.y, p.x, p.y)
    });
    // The normal matrix A^T A of the rows below, from four moments of m = (x, y, 1): the rows
    // of a point are [-m, 0, u m] and [0, -m, v m], so A^T A has the blocks S, S on the
    // diagonal, -S_u and -S_v beside them and S_uv below, with S = sum m m^T,
    // S_u = sum u m m^T, S_v = sum v m m^T, S_uv = sum (u^2 + v^2) m m^T: 24 multiply-adds per
    // point instead of the Householder fold of two 9-column rows: `hl_count dlt`, noise-free
    // N = 12, 21.0k -> 12.7k instructions (planar 17.9k -> 9.7k), near the goal `Auto` +
    // decomposition 23.6k -> 16.5k; `viservo compare-estimators` figures within 4e-12.
    let mut moments = [[0.0f64; 6]; 4];
    let mut norms_sq = 0.0;
    for (x, y, u, v) in normalised.clone() {
        norms_sq += x * x + y * y + 1.0;
        let mm = [x * x, x * y, x, y * y, y, 1.0];
        let weights = [1.0, u, v, u * u + v * v];
        for (moment, w) in moments.iter_mut().zip(weights) {
            for (acc, &e) in moment.iter_mut().zip(&mm) {
                *acc += w * e;
            }
        }
    }
    let g = normal_matrix(&moments);
    if let Some(tol) = tolerance {
        let scaled = tol * t_cur[(0, 0)];
        if smallest_eigenvalue_above(&g, scaled * scaled * norms_sq, 2 * desired.len()) {
            return Ok(None);
        }
    }
    let (hv, determined) = match solve_separated_gram(&g, GRAM_GAP)? {
        (hv, true) => (hv, true),
        // A small gap: the backward-stable QR of the rows themselves.
        _ => {
            let mut system = NullSpace::<9>::new();
            for (x, y, u, v) in normalised {
                system.push([-x, -y, -1.0, 0.0, 0.0, 0.0, u * x, u * y, u]);
                system.push([0.0, 0.0, 0.0, -x, -y, -1.0, v * x, v * y, v]);
            }
            system.solve_separated(RANK_TOL)?
        }
    };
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
    Ok(Some(HomographyEstimate {
        h,
        method: Method::Dlt,
        reference_points: None,
        epipole: None,
    }))
}

/// The 9 x 9 normal matrix of the DLT rows from the moments S, S_u, S_v, S_uv (each the upper
/// triangle of a symmetric 3 x 3, row-major) of [`estimate_unless_farther`].
fn normal_matrix(moments: &[[f64; 6]; 4]) -> [[f64; 9]; 9] {
    // Position of entry (a, b) in the upper triangle [00, 01, 02, 11, 12, 22].
    const UPPER: [[usize; 3]; 3] = [[0, 1, 2], [1, 3, 4], [2, 4, 5]];
    let sym = |m: &[f64; 6], a: usize, b: usize| m[UPPER[a][b]];
    let [s, su, sv, suv] = moments;
    let mut g = [[0.0f64; 9]; 9];
    for a in 0..3 {
        for b in 0..3 {
            g[a][b] = sym(s, a, b);
            g[3 + a][3 + b] = sym(s, a, b);
            g[a][6 + b] = -sym(su, a, b);
            g[6 + b][a] = -sym(su, a, b);
            g[3 + a][6 + b] = -sym(sv, a, b);
            g[6 + b][3 + a] = -sym(sv, a, b);
            g[6 + a][6 + b] = sym(suv, a, b);
        }
    }
    g
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::homography::max_transfer_error;
    use nalgebra::Vector3;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(300))]

        /// The certificate of `estimate_within` is never wrong: when it says no homography
        /// fits within the tolerance, the DLT's own H leaves a point farther than that. Scenes
        /// from planar (depth spread 0) to deep, with up to 2 px of noise, tolerances around
        /// the transfer errors they give.
        #[test]
        fn not_planar_is_only_said_of_data_the_dlt_does_not_fit(
            n in 4usize..40,
            depth_spread in prop_oneof![Just(0.0), 0.0..0.3f64],
            noise_px in prop_oneof![Just(0.0), 0.0..2.0f64],
            log_tolerance in -6.0..-1.0f64,
            seed in any::<u64>(),
        ) {
            use rand::{Rng, SeedableRng};
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            let axis = Vector3::new(rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0), 1.0);
            let r = crate::so3::exp(&(axis.normalize() * rng.gen_range(0.0..0.4)));
            let t = Vector3::new(rng.gen_range(-0.2..0.2), rng.gen_range(-0.2..0.2), 0.1);
            let jitter = |rng: &mut rand_chacha::ChaCha8Rng| noise_px / 800.0 * rng.gen_range(-1.0..1.0);
            let (mut des, mut cur) = (Vec::new(), Vec::new());
            for _ in 0..n {
                let p = Vector3::new(
                    rng.gen_range(-0.3..0.3),
                    rng.gen_range(-0.3..0.3),
                    1.0 + depth_spread * rng.gen_range(-1.0..1.0),
                );
                let q = r * p + t;
                des.push(Vector2::new(p.x / p.z + jitter(&mut rng), p.y / p.z + jitter(&mut rng)));
                cur.push(Vector2::new(q.x / q.z + jitter(&mut rng), q.y / q.z + jitter(&mut rng)));
            }
            let tolerance = 10f64.powf(log_tolerance);
            let full = estimate(&des, &cur);
            match estimate_within(&des, &cur, tolerance) {
                Ok(Some(est)) => prop_assert_eq!(Ok(est), full),
                Ok(None) => {
                    let est = full.expect("the certificate came from a solvable system");
                    let worst = max_transfer_error(&est.h, &des, &cur);
                    prop_assert!(worst > tolerance, "certified not planar, DLT fits: {} <= {}", worst, tolerance);
                }
                Err(e) => prop_assert_eq!(Err(e), full),
            }
        }
    }

    /// The certificate is not vacuous: deep scenes are told apart without solving.
    #[test]
    fn a_deep_target_is_certified_not_planar() {
        let des: Vec<_> = (0..12)
            .map(|i| {
                let p = Vector3::new(
                    ((i * 7) % 5) as f64 * 0.1 - 0.2,
                    ((i * 3) % 4) as f64 * 0.1 - 0.15,
                    0.8 + (i % 3) as f64 * 0.1,
                );
                (p, Vector2::new(p.x / p.z, p.y / p.z))
            })
            .collect();
        let cur: Vec<_> = des
            .iter()
            .map(|(p, _)| {
                let q = p + Vector3::new(0.1, 0.0, 0.0);
                Vector2::new(q.x / q.z, q.y / q.z)
            })
            .collect();
        let des: Vec<_> = des.into_iter().map(|(_, m)| m).collect();
        assert_eq!(estimate_within(&des, &cur, 1e-3), Ok(None));
        let full = estimate(&des, &cur).expect("DLT");
        assert!(max_transfer_error(&full.h, &des, &cur) > 1e-3);
    }
}
