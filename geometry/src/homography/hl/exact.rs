//! HL's answer on exact (noise-free) data from the linear form of its own constraint.
//!
//! In the reference frame the epipolar constraint of every non-reference point,
//! e~ . (m~_j x D m~*_j) = 0 with D = diag(h) (Malis eq. 24, the lines l_j of eq. 27 through
//! the epipole), is bilinear in (e~, h) and so linear in the six products
//! f = (e_x h_z, e_x h_y, e_y h_x, e_y h_z, e_z h_y, e_z h_x) of eq. 25 (the VP system, here in
//! HL's three-point frame: only D's diagonality is used). On exact data its null vector is
//! that of the true (h, e), which is also the exact solution of HL's concurrency system
//! (eq. 30 eliminates e from the same constraints): one answer, so HL returns it without
//! forming eq. 30. Noisy data have no exact solution: most fail the residual screen after one
//! inverse-iteration step ([`CONSISTENT_FLOOR`]); the rest (N = 8, where 5 rows for 6
//! products are always consistent, or a small parallax under little noise) fail HL's own
//! residual test at the end, which decides; all go on to eq. 30 as before, their answers
//! unchanged.
//!
//! Why: eq. 30 has 7 cubic monomials whose system is graded as parallax^2 (its normal matrix
//! cost 3.6k instructions at N = 12, its certified null vector 3.3k and the restoration 2.2k,
//! `hl_count`), eq. 25 has 6 linear ones graded as the parallax: a 6 x 6 normal matrix of 21
//! products per point (0.9k), its null vector (2.3k), mostly no restoration. Where it fails,
//! that is the price: 2.3k at N = 12 with 1 px of noise (of 127k), 1.5k at zero parallax.
//! Uniqueness is certified as for eq. 30, by the gap of the 6-column system
//! ([`PRODUCTS_GAP`]). At zero parallax (t = 0, or every point on the reference plane) any e
//! fits, the null space is 3-dimensional and nothing is certified; near it the gap shrinks as
//! the parallax (eq. 30's as its square).

use nalgebra::Vector3;

use crate::linalg::exact_null_vector_gram;

use super::{polish, FramedPoints};

/// Unknowns of eq. 25.
const PRODUCTS: usize = 6;

/// The gap of eq. 25 certified before its null vector is used (the second smallest singular
/// value above this times the Frobenius norm, which is stronger than over the largest): that
/// vector then carries at most ~eps / gap^2 = 1e-6, from which the Gauss-Newton steps of
/// `polish::restore_rounding` reach HL's exactness test (the answer is taken only there).
/// Lower than eq. 30's 1e-4 (`linear::POLISH_BELOW_GAP`) because this gap shrinks as the
/// parallax, not its square: with 1e-4, 13 of 30 sub-millimetre displacements of
/// `hl/tests.rs` were left to eq. 30, with 1e-5 two. Near zero parallax this path answers
/// before the zero-parallax fit of `hl.rs` (step 4), which on exact data answered from an RMS
/// transfer residual of 1e-6 down; on near-goal scenes shaped like `tests/hl_near_goal.rs`
/// the gap came out at 0.3-4 times that residual (a review's simulation), so the certified
/// gap starts 2.5-30 times above where the fit answers and the two do not overlap.
const PRODUCTS_GAP: f64 = 1e-5;

/// At or below this RMS of the unit-line epipolar residuals eq. 25's (h, e) is returned
/// without a Gauss-Newton step of `polish::restore_rounding` (1.9k instructions at N = 12,
/// `hl_count`), 1000 times below that step's exactness test: on `decompose_choice.rs`'s
/// grazing reference plane such an answer taken at 1e-10 RMS was 1e-6 deg off (the
/// tolerance of the exact tests), at 1e-12 within it; 1e-13 leaves a margin of 10.
const SETTLED_RMS: f64 = 1e-13;

/// After one Gauss-Newton step, at or below this RMS the answer is taken; above it a second
/// step is taken and kept when it lowers the unit-line residuals, the first being kept
/// otherwise (at HL's exactness test, `polish::Restored::exact`'s 1e-10, as eq. 30's answers
/// are: a step refused there is mostly at the residuals' rounding floor, ~1e-16 / parallax,
/// which near the goal is above this). A saving of one step where the first reached it.
const STEPPED_RMS: f64 = 1e-12;

/// Eq. 25's residual ||A f||^2 over the trace of its normal matrix above which the data are
/// taken as noisy without the certificate (`linalg::exact_null_vector_gram`): the normal
/// matrix's own rounding leaves ~6 eps = 1.3e-15 on exact data; 0.01 px of noise at f = 800 px
/// leaves ~1e-12 times the parallax (in the frame) squared. A screen only: at N = 8 (5 rows
/// for 6 products) every system passes it, at N = 9 or under a small parallax noise can, and
/// HL's own residual test (4 unknowns) decides.
const CONSISTENT_FLOOR: f64 = 1e-13;

/// (h, e) in the reference frame (unit norm) when the data are exact: the gap of eq. 25
/// certified, and HL's unit-line epipolar residuals at [`SETTLED_RMS`] as they come, or at
/// HL's exactness test (`polish::Restored::exact`) after one or two Gauss-Newton steps of
/// `polish::restore_rounding` ([`STEPPED_RMS`]: this path starts up to ~100x farther than
/// eq. 30's), away from the trivial roots h = e_a either way; None otherwise.
#[inline(always)]
pub(super) fn exact_from_products<const CAP: usize>(
    pts: &FramedPoints<CAP>,
) -> Option<(Vector3<f64>, Vector3<f64>)> {
    let gram = products_gram(pts);
    let f = exact_null_vector_gram(&gram, PRODUCTS_GAP, CONSISTENT_FLOOR)?;
    let (h, e) = split_products(&f.data.0[0])?;
    // The normal matrix leaves ~eps / gap^2 in f, mostly below SETTLED_RMS; above it,
    // Gauss-Newton steps take it back.
    if polish::residuals_within(pts, &h, &e, SETTLED_RMS) {
        return Some((h, e));
    }
    let once = polish::restore_rounding(pts, &h, &e);
    if !once.exact {
        return None;
    }
    // From up to ~1e-6 one step can stop above STEPPED_RMS: a second one goes on, kept only
    // when it lowers the unit-line residuals (refused, it returns its start, not exact).
    if once.unit_cost <= STEPPED_RMS * STEPPED_RMS * pts.len as f64 {
        return Some((once.h, once.e));
    }
    let twice = polish::restore_rounding(pts, &once.h, &once.e);
    let best = if twice.exact && twice.unit_cost < once.unit_cost {
        twice
    } else {
        once
    };
    Some((best.h, best.e))
}

/// The row of eq. 25 of one point in the frame (m = m~_j current, p = m~*_j desired):
/// e~ . (m x D p) written out in the products f, (m_y p_z, -m_z p_y, m_z p_x, -m_x p_z,
/// m_x p_y, -m_y p_x). Shared with `vp.rs`, whose system it is.
#[inline(always)]
pub(crate) fn products_row(m: &Vector3<f64>, p: &Vector3<f64>) -> [f64; PRODUCTS] {
    [
        m.y * p.z,
        -m.z * p.y,
        m.z * p.x,
        -m.x * p.z,
        m.x * p.y,
        -m.y * p.x,
    ]
}

/// The epipole e~ of the products f given h (f_0 h_z + f_1 h_y = e_x (h_z^2 + h_y^2) and
/// cyclically), not normalised; the caller checks that no denominator is zero. Shared with
/// `vp.rs`.
#[inline(always)]
pub(crate) fn epipole_from_products(f: &[f64; PRODUCTS], h: &Vector3<f64>) -> Vector3<f64> {
    let (x, y, z) = (h.x, h.y, h.z);
    Vector3::new(
        (f[0] * z + f[1] * y) / (z * z + y * y),
        (f[2] * x + f[3] * z) / (x * x + z * z),
        (f[4] * y + f[5] * x) / (y * y + x * x),
    )
}

/// The normal matrix of eq. 25 over the framed non-reference points (rows of
/// [`products_row`]).
fn products_gram<const CAP: usize>(pts: &FramedPoints<CAP>) -> [[f64; PRODUCTS]; PRODUCTS] {
    let mut g = [[0.0; PRODUCTS]; PRODUCTS];
    for (m, p) in pts.cur.iter().zip(&pts.des).take(pts.len) {
        let row = products_row(m, p);
        for (a, ga) in g.iter_mut().enumerate() {
            for b in a..PRODUCTS {
                ga[b] += row[a] * row[b];
            }
        }
    }
    // The upper triangle, mirrored.
    std::array::from_fn(|a| std::array::from_fn(|b| if b >= a { g[a][b] } else { g[b][a] }))
}

/// (h, e) from the products f of eq. 25 (unit norm each): h is orthogonal to the rows
/// (0, f_0, -f_1), (-f_3, 0, f_2), (f_4, -f_5, 0) (f_0 h_y = f_1 h_z = e_x h_y h_z, ..), taken
/// as the longest cross product of two of them; then e by [`epipole_from_products`]. None
/// when h is not recovered (every cross product zero, as with an epipole at a reference
/// point: e = e_x leaves only f_0 and f_1), when h has two zero components, or when e comes
/// out zero.
fn split_products(f: &[f64; PRODUCTS]) -> Option<(Vector3<f64>, Vector3<f64>)> {
    let rows = [
        Vector3::new(0.0, f[0], -f[1]),
        Vector3::new(-f[3], 0.0, f[2]),
        Vector3::new(f[4], -f[5], 0.0),
    ];
    let candidates = [
        rows[0].cross(&rows[1]),
        rows[1].cross(&rows[2]),
        rows[2].cross(&rows[0]),
    ];
    let h = candidates
        .into_iter()
        .max_by(|a, b| a.norm_squared().total_cmp(&b.norm_squared()))?;
    let h = h.try_normalize(0.0)?;
    let (x, y, z) = (h.x, h.y, h.z);
    if [y * y + z * z, z * z + x * x, x * x + y * y]
        .iter()
        .any(|&d| !(d > 0.0))
    {
        return None;
    }
    Some((h, epipole_from_products(f, &h).try_normalize(0.0)?))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::homography::hl::cubic::tests::lcg;

    #[test]
    fn products_split_back_into_h_and_e() {
        let mut s = 11u64;
        for _ in 0..200 {
            let h = Vector3::new(lcg(&mut s), lcg(&mut s), lcg(&mut s)).normalize();
            let e = Vector3::new(lcg(&mut s), lcg(&mut s), lcg(&mut s)).normalize();
            let f = [
                e.x * h.z,
                e.x * h.y,
                e.y * h.x,
                e.y * h.z,
                e.z * h.y,
                e.z * h.x,
            ];
            let (h2, e2) = split_products(&f).expect("generic h, e");
            // Up to the sign of each (f fixes only the sign of the pair).
            let sign = h2.dot(&h).signum();
            assert!((h2 * sign - h).norm() < 1e-12, "h {h} -> {h2}");
            assert!((e2 * sign - e).norm() < 1e-12, "e {e} -> {e2}");
        }
    }
}
