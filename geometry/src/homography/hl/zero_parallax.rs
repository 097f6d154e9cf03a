//! Zero-parallax model choices of HL (module doc of `hl.rs`, step 4).
//!
//! 1. One homography or epipolar geometry? [`one_homography_explains`]: a nested F-test.
//!    The one-homography model constrained to the reference points (h, 2 dof) predicts
//!    m_j = H m*_j; the HL model adds the epipole (2 dof) and only predicts m_j on the line
//!    through e and H m*_j. Over the n non-reference points the residual degrees of freedom
//!    are 2 n - 2 and n - 4, so under zero parallax
//!    F = ((res_flat - res_epi) / (n + 2)) / (res_epi / (n - 4)) ~ F(n + 2, n - 4).
//!    The one-homography model is kept unless F exceeds its 95% quantile (and the variance
//!    ratio exceeds 2, see the function). A fixed ratio alone (the earlier rule) rejects
//!    zero parallax far too often at small n, where
//!    res_epi has one to five degrees of freedom and F(n + 2, n - 4) has a long tail
//!    (its 95% point is 19 at N = 9, 4.8 at N = 12, 1.9 at N = 35).
//! 2. Pure rotation or one plane? [`rotation_or_homography`].
//!
//! When the data are explained by one homography, two displacements fit: a pure rotation,
//! where every plane induces H = R (Malis eq. 36 with t = 0), and a planar target seen
//! after any motion. The 8-dof DLT fits both, but under noise
//! a pure rotation then receives a spurious t n*^T of the size of the noise, and decomposing
//! it (Faugeras, `decompose.rs`) turns that into degrees of rotation error: the singular values
//! of H are all ~1 and the split of H into R and t n*^T is ill conditioned. The rotation model
//! is chosen by Torr's GRIC (Torr 1998, "Geometric motion segmentation and model selection"):
//! both models are manifolds of dimension 2 in the 4-D space of correspondences, so only the
//! parameter penalty differs, lambda2 k with lambda2 = ln(4 N) (4 N: the measurements),
//! k = 8 (H) or 3 (R); the noise variance sigma^2 of a transfer is 2 s^2 when the caller gives
//! the image noise s (the current image's s^2 and the desired image's carried by H ~ R),
//! otherwise it comes from the DLT residual, which is unbiased for both models when the
//! rotation model holds (2 N - 8 degrees of freedom). Rotation wins when
//! res_R - res_H <= (8 - 3) ln(4 N) sigma^2. Why the stated noise when there is one: at small
//! N the estimate has few degrees of freedom (8 at N = 8) and a low draw rejects the rotation:
//! 35 of 373 seeded pure rotations judged zero-parallax at N = 8 fell to the DLT's homography
//! (`tests/estimators_zero_parallax.rs`; 2 with the stated noise), whose decomposition was
//! 5-12 deg off in `viservo compare-estimators` (pure rotation, N = 8-12).

use nalgebra::{Matrix2, Matrix3, Vector2, Vector3};

use crate::error::Result;
use crate::linalg::svd3;

/// One-sided standard normal quantile of the test level (95%).
const Z_95: f64 = 1.6449;

/// 95% quantile of the F(nu1, nu2) distribution, by Paulson's normal approximation of the
/// cube root of F (Abramowitz-Stegun 26.6.16; within a few percent for nu2 >= 3, an
/// underestimate for nu2 = 1, 2, where the exact values 236.8 and 19.4 are used).
pub(super) fn f_quantile_95(nu1: f64, nu2: f64) -> f64 {
    if nu2 < 1.5 {
        return 236.8;
    }
    if nu2 < 2.5 {
        return 19.4;
    }
    let (c, d) = (2.0 / (9.0 * nu2), 2.0 / (9.0 * nu1));
    let (a, b) = (1.0 - c, 1.0 - d);
    let z2 = Z_95 * Z_95;
    // (a y - b)^2 = z^2 (c y^2 + d), y = F^(1/3) > b / a: the larger root.
    let qa = a * a - z2 * c;
    let qb = -2.0 * a * b;
    let qc = b * b - z2 * d;
    let disc = (qb * qb - 4.0 * qa * qc).max(0.0);
    let y = (-qb + disc.sqrt()) / (2.0 * qa);
    y * y * y
}

/// The first test of [`one_homography_explains`], which needs no HL answer: the sum of squared
/// transfer distances `res_flat` over `n` points is at most `floor` per point.
pub(crate) fn fits_to_rounding(res_flat: f64, n: usize, floor: f64) -> bool {
    res_flat <= floor * n as f64
}

/// Whether the one-homography model (sum of squared transfer distances `res_flat` over the
/// `n` non-reference points) explains the data as well as the HL epipolar model (sum of
/// squared distances to the epipolar lines `res_epi`), by the F-test of the module doc.
/// `floor`: below this mean squared residual both fit to rounding and one homography is
/// taken (noise-free planar or pure-rotation data).
pub(crate) fn one_homography_explains(res_flat: f64, res_epi: f64, n: usize, floor: f64) -> bool {
    if fits_to_rounding(res_flat, n, floor) {
        return true;
    }
    if n <= 4 || !(res_epi >= 0.0) {
        return false;
    }
    let (nu1, nu2) = ((n + 2) as f64, (n - 4) as f64);
    let f = ((res_flat - res_epi) / nu1) / (res_epi / nu2);
    // The flat model passes exactly through the three noisy reference points, which
    // inflates res_flat beyond sigma^2 chi^2(2 n - 2); at large n the F-test alone then
    // rejects zero parallax too often (planar target, N = 28: 2.58 instead of 2.38 deg
    // median rotation error in `viservo compare-estimators`), so the per-degree-of-freedom
    // ratio test (variance ratio at most FLAT_VARIANCE_RATIO) is kept as a second way in.
    let variance_ratio = (res_flat / (2 * n - 2) as f64) / (res_epi / nu2);
    f <= f_quantile_95(nu1, nu2) || variance_ratio <= FLAT_VARIANCE_RATIO
}

/// Whether the F statistic of [`one_homography_explains`] is beyond [`SECOND_OPINION_MARGIN`]
/// times its 95% point (a parallax no second opinion is needed for). Below, `hl.rs` asks
/// [`epipolar_fits_better`] with the refined motion: under pure rotation the first test took
/// 14% of the samples for a parallax at N = 20 (5% expected), and the refinement then fitted
/// its t to the noise (rotation errors up to 50 deg in `viservo compare-estimators`).
pub(crate) fn clear_parallax(res_flat: f64, res_epi: f64, n: usize) -> bool {
    if n <= 4 || !(res_epi > 0.0) {
        return res_epi == 0.0 && res_flat > 0.0;
    }
    let (nu1, nu2) = ((n + 2) as f64, (n - 4) as f64);
    let f = ((res_flat - res_epi) / nu1) / (res_epi / nu2);
    f > SECOND_OPINION_MARGIN * f_quantile_95(nu1, nu2)
}

/// Chi-square test of one homography `h` (the all-points DLT) for the N points, with the
/// image noise sigma known (the same in both images): whether their first-order geometric
/// residual ([`homography_residual`]: r_i^T (I + J_i J_i^T)^-1 r_i / sigma^2 with
/// r_i = m_i - proj(H m*_i) and J_i the 2x2 Jacobian of proj(H .) at m*_i, the noise of m*_i
/// transferred by H), which sums to chi^2(2 N - 8) under the one-homography model (2
/// measurements per point, 8 parameters; Hartley-Zisserman Sec. 4.2.6 and 5.1.3), stays below
/// [`KNOWN_NOISE_MARGIN`] times its 95% point. Unlike the flat model of HL's frame, the DLT
/// fixes no point, so the noise of the reference points does not inflate it.
///
/// With the noise known this test decides zero parallax at every N (`hl.rs`), in place of the
/// F-tests on the data alone ([`one_homography_explains`], [`epipolar_fits_better`]), which
/// have to estimate the noise from the residuals. Those have no power at N <= 9, where HL's
/// epipolar model keeps n - 4 <= 2 residual degrees of freedom (the 95% points of
/// F(n + 2, 1) and F(n + 2, 2) are 237 and 19.4; at N = 8 the F-test declared zero parallax in
/// 172 of 200 noisy samples of a translation with ~10 px of parallax), and little at N = 10-20:
/// with them, `viservo compare-estimators --seed 3` (translation (6, 6, 6) cm, ~20 px of
/// parallax) took 46 of 100 samples at N = 10 for zero parallax, while the chi-square
/// statistic of every one of them was at least 3.6 times the 95% point.
pub(crate) fn one_homography_fits(
    desired: &[Vector2<f64>],
    current: &[Vector2<f64>],
    h: &Matrix3<f64>,
    sigma: f64,
) -> bool {
    let n = desired.len();
    if n <= 4 {
        return true;
    }
    let dof = (2 * n - 8) as f64;
    homography_residual(desired, current, h)
        <= KNOWN_NOISE_MARGIN * chi_square_quantile_95(dof) * sigma * sigma
}

/// The Sampson cost of a refined motion over `n` points is what image noise of standard
/// deviation `sigma` (normalised units) explains: below [`SAMPSON_NOISE_MARGIN`] times the
/// 95% point of its distribution at the optimum, sigma^2 chi^2(n - 5) (each Sampson term is
/// the squared first-order distance of a correspondence to the epipolar variety, one residual
/// per point; (R, t/|t|) takes 5).
pub(crate) fn noise_explains_sampson(cost: f64, n: usize, sigma: f64) -> bool {
    let dof = n.saturating_sub(5).max(1) as f64;
    cost <= SAMPSON_NOISE_MARGIN * chi_square_quantile_95(dof) * sigma * sigma
}

/// The margin of [`noise_explains_sampson`], which only sends the refinement to its global
/// search (`hl/refine.rs`), whose answer is kept when its cost is lower: a false alarm costs
/// time, not accuracy, so it is tighter than [`KNOWN_NOISE_MARGIN`] (a noise understated by
/// up to 1.2x passes). At 2 a local minimum ~14.5 deg from a pure translation with 2.2x the
/// true motion's cost passed at N = 100 (chi^2(95) concentrates: its 95% point is 1.24x its
/// mean). Measured on 2026-12-24 against 2, `viservo compare-estimators --seed 1..6`: N = 8..30
/// 12 HL figures better by more than 10% (pure translation maxima 18.7 -> 9.8, 18.2 -> 9.3 deg
/// at seed 4), 7 worse by more than 2% (seed 3, N = 22-23: 15.3 -> 20.4 deg, the lower cost
/// farther from the truth); `--sizes 30,40,50,70,100` 7 worse -> 2 (with the linear stage of
/// `hl.rs` on 64 points); no change in the instructions of `hl_count` (told, 1 px).
const SAMPSON_NOISE_MARGIN: f64 = 1.5;

/// How far beyond its 95% point the chi-square statistic of [`one_homography_fits`] must be
/// for a parallax: the false-alarm rate under zero parallax is then ~1e-4 at N = 8 and below
/// 1e-6 from N = 12, and a noise understated by up to 1.4x is tolerated. A parallax fitted to
/// noise is what costs (the refinement gives t the noise's direction and R absorbs the rest):
/// `viservo compare-estimators --seed 1..6`, against the 95% point itself at every N, cut the
/// maximum rotation error of pure rotations at N = 8-9 from 4.6-33 deg to 0.4-8.1 deg; 3 instead of
/// 2 missed more of the small-N translations (pure translation N = 8 median 10.5 -> 12.0 deg at
/// seed 6) for no gain on the rotations.
const KNOWN_NOISE_MARGIN: f64 = 2.0;

/// The first-order geometric residual of one homography `h` over the N points (normalised
/// units^2), as [`one_homography_fits`] defines it: sigma^2 chi^2(2 N - 8) under the
/// one-homography model. Infinite when a point maps to infinity.
pub(crate) fn homography_residual(
    desired: &[Vector2<f64>],
    current: &[Vector2<f64>],
    h: &Matrix3<f64>,
) -> f64 {
    let mut sum = 0.0;
    for (d, c) in desired.iter().zip(current) {
        let q = h * Vector3::new(d.x, d.y, 1.0);
        if !(q.z.abs() > 1e-12 * (q.x.abs() + q.y.abs())) {
            return f64::INFINITY;
        }
        let (u, v) = (q.x / q.z, q.y / q.z);
        // d proj(H x) / dx = (H_(0..1, 0..1) - (u, v)^T H_(2, 0..1)) / q.z
        let jacobian = Matrix2::new(
            h[(0, 0)] - u * h[(2, 0)],
            h[(0, 1)] - u * h[(2, 1)],
            h[(1, 0)] - v * h[(2, 0)],
            h[(1, 1)] - v * h[(2, 1)],
        ) / q.z;
        let covariance = Matrix2::identity() + jacobian * jacobian.transpose();
        let Some(information) = covariance.try_inverse() else {
            return f64::INFINITY;
        };
        let r = c - Vector2::new(u, v);
        sum += (r.transpose() * information * r)[(0, 0)];
    }
    sum
}

/// Second opinion on zero parallax, when [`one_homography_explains`] kept one homography but
/// HL's refinement found a motion: whether the refined epipolar geometry E = [t]x R (Sampson
/// cost `res_epipolar` over the N points, N - 5 residual degrees of freedom) explains the
/// images significantly better than the all-points DLT (`res_homography`, by
/// [`homography_residual`], 2 N - 8), by the nested F-test
/// F = ((res_H - res_E) / (N - 3)) / (res_E / (N - 5)) at 95%. Both residuals are first-order
/// geometric distances with the noise of both images, so under one homography (pure rotation,
/// a plane) both are sigma^2 chi^2 with those degrees of freedom.
/// Why: the first test compares HL's own residuals in the frame of the reference points, whose
/// noise inflates the epipolar one; under a real parallax of ~20 px (`viservo
/// compare-estimators`, translation (6, 6, 6) cm) it still took the images for zero parallax in
/// 23% of the samples at N = 10 and 15% at N = 20 with some targets, and the fallback's
/// rotation then absorbed the translation (17-28 deg of error).
pub(crate) fn epipolar_fits_better(res_homography: f64, res_epipolar: f64, n: usize) -> bool {
    if n <= 5 || !(res_epipolar >= 0.0) || !(res_homography >= res_epipolar) {
        return false;
    }
    let (nu1, nu2) = ((n - 3) as f64, (n - 5) as f64);
    if res_epipolar == 0.0 {
        return res_homography > 0.0;
    }
    let f = ((res_homography - res_epipolar) / nu1) / (res_epipolar / nu2);
    f > SECOND_OPINION_MARGIN * f_quantile_95(nu1, nu2)
}

/// How far beyond its 95% point the F statistic of [`epipolar_fits_better`] must be.
const SECOND_OPINION_MARGIN: f64 = 3.0;

/// 95% quantile of chi^2(k) by the Wilson-Hilferty cube-root approximation (Abramowitz-Stegun
/// 26.4.17; within 1% for k >= 3).
fn chi_square_quantile_95(k: f64) -> f64 {
    let c = 2.0 / (9.0 * k);
    let y = 1.0 - c + Z_95 * c.sqrt();
    k * y * y * y
}

/// Per-degree-of-freedom variance ratio below which one homography is kept whatever the
/// F-test says (the earlier rule of HL).
const FLAT_VARIANCE_RATIO: f64 = 2.0;

/// Sum of squared transfer distances |m_j - proj(H m*_j)|^2 over all points (infinite when a
/// point maps to infinity).
fn transfer_sum(h: &Matrix3<f64>, desired: &[Vector2<f64>], current: &[Vector2<f64>]) -> f64 {
    let mut sum = 0.0;
    for (d, c) in desired.iter().zip(current) {
        let q = h * Vector3::new(d.x, d.y, 1.0);
        if !(q.z.abs() > 1e-12 * (q.x.abs() + q.y.abs())) {
            return f64::INFINITY;
        }
        sum += (Vector2::new(q.x / q.z, q.y / q.z) - c).norm_squared();
    }
    sum
}

/// The rotation that best aligns the desired bearings with the current ones (orthogonal
/// Procrustes / Kabsch on unit vectors: R = U diag(1, 1, det U V^T) V^T of sum b_j b*_j^T).
fn fit_rotation(desired: &[Vector2<f64>], current: &[Vector2<f64>]) -> Result<Matrix3<f64>> {
    let mut b = Matrix3::zeros();
    for (d, c) in desired.iter().zip(current) {
        let bd = Vector3::new(d.x, d.y, 1.0).normalize();
        let bc = Vector3::new(c.x, c.y, 1.0).normalize();
        b += bc * bd.transpose();
    }
    let svd = svd3(&b)?;
    let mut u = svd.u;
    if (svd.u * svd.v.transpose()).determinant() < 0.0 {
        u.column_mut(2).neg_mut();
    }
    Ok(u * svd.v.transpose())
}

/// `h_flat` (the all-points DLT, Euclidean-normalised) or, when GRIC prefers it, the fitted
/// rotation (an exactly orthogonal H, which `decompose` reports as a pure rotation).
pub(crate) fn rotation_or_homography(
    desired: &[Vector2<f64>],
    current: &[Vector2<f64>],
    h_flat: &Matrix3<f64>,
    noise: Option<f64>,
) -> Result<Matrix3<f64>> {
    let n = desired.len();
    if n <= 4 {
        return Ok(*h_flat);
    }
    let rotation = fit_rotation(desired, current)?;
    let res_h = transfer_sum(h_flat, desired, current);
    let res_r = transfer_sum(&rotation, desired, current);
    let sigma2 = match noise {
        Some(s) => 2.0 * s * s,
        None => res_h / (2 * n - 8) as f64,
    };
    let penalty = 5.0 * (4.0 * n as f64).ln() * sigma2;
    if res_r.is_finite() && res_r - res_h <= penalty {
        Ok(rotation)
    } else {
        Ok(*h_flat)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn f_quantile_matches_tables() {
        // 95% points of F(nu1, nu2) from standard tables.
        for (nu1, nu2, want) in [
            (10.0, 5.0, 4.74),
            (12.0, 8.0, 3.28),
            (20.0, 10.0, 2.77),
            (24.0, 20.0, 2.08),
            (30.0, 30.0, 1.84),
            (8.0, 2.0, 19.37),
        ] {
            let got = f_quantile_95(nu1, nu2);
            assert!(
                (got / want - 1.0).abs() < 0.03,
                "F({nu1}, {nu2}): {got} vs {want}"
            );
        }
    }

    #[test]
    fn chi_square_quantile_matches_tables() {
        for (k, want) in [(2.0, 5.991), (8.0, 15.507), (10.0, 18.307), (30.0, 43.773)] {
            let got = chi_square_quantile_95(k);
            assert!(
                (got / want - 1.0).abs() < 0.01,
                "chi2({k}): {got} vs {want}"
            );
        }
    }

    #[test]
    fn f_test_keeps_one_homography_only_when_the_epipolar_fit_is_not_much_better() {
        // n = 20: F(22, 16) has its 95% point near 2.2.
        assert!(one_homography_explains(2.0, 1.0, 20, 0.0));
        assert!(!one_homography_explains(20.0, 1.0, 20, 0.0));
        // Below the floor both fit to rounding.
        assert!(one_homography_explains(1e-25, 0.0, 20, 1e-20));
        assert!(!one_homography_explains(1.0, f64::NAN, 20, 0.0));
    }
}
