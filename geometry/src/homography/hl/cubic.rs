//! The cubic concurrency constraint of Malis HL (eq. 26-32, Appendix A), derived again.
//!
//! In the reference frame (see `frame.rs`) the epipolar line of point j is
//! l_j(h) = m~_j x (D m~*_j) with D = diag(h_u, h_v, h_w) (eq. 16 in the new frame), i.e.
//! l_j = sum_a h_a p_ja (m_j x e_a) with p = m~* and m = m~. Three lines through the epipole
//! have det[l_j l_k l_l] = 0 (eq. 27): a cubic form in h, trilinear in the three lines:
//!   det = sum_{a,b,c} h_a h_b h_c p_ja p_kb p_lc D_abc,  D_abc = det[m_j x e_a, m_k x e_b, m_l x e_c].
//! D_aaa = 0 (three vectors orthogonal to e_a), so the cubes are absent and seven monomials
//! remain (eq. 31). With P_xy = m_x x m_y and the identities (A x c) x (B x c) = det[A B c] c
//! and (A x B) x (C x D) = det[A B D] C - det[A B C] D:
//!   D_aab = (P_jk)_a (m_l . (e_b x e_a)),  D_aba = -(P_jl)_a (m_k . (e_b x e_a)),
//!   D_baa = (P_kl)_a (m_j . (e_b x e_a)),
//!   D_abc (a, b, c distinct, s = sign of the permutation) = s [(m_j)_c (P_kl)_c - (P_jk)_a (m_l)_a].
//! These are the coefficients of Appendix A up to the roles of the two images, which the
//! extraction garbled; the test `matches_brute_force_determinant` checks them against the
//! determinant itself.

use nalgebra::{SVector, Vector3};

use crate::error::{GeometryError, Result};
use crate::homography::hl::{null_vector3, Solver};
use crate::linalg::RowSink;

/// Number of monomials of eq. 31.
pub(crate) const MONOMIALS: usize = 7;

/// Monomials of eq. 31 as (squared index, linear index); index 6 is h_u h_v h_w.
/// x = [hu^2 hv, hv^2 hu, hu^2 hw, hv^2 hw, hw^2 hu, hw^2 hv, hu hv hw].
const SQUARED: [(usize, usize); 6] = [(0, 1), (1, 0), (0, 2), (1, 2), (2, 0), (2, 1)];

/// The six ordered pairs (a, b), a != b, with c the third index and s the sign of the
/// permutation (a, b, c), in the slot order of `SQUARED` (x_slot = h_a^2 h_b).
const PAIRS: [(usize, usize, usize, f64); 6] = [
    (0, 1, 2, 1.0),
    (1, 0, 2, -1.0),
    (0, 2, 1, -1.0),
    (1, 2, 0, 1.0),
    (2, 0, 1, 1.0),
    (2, 1, 0, -1.0),
];
const _: () = {
    let mut i = 0;
    while i < 6 {
        assert!(PAIRS[i].0 == SQUARED[i].0 && PAIRS[i].1 == SQUARED[i].1);
        i += 1;
    }
};

/// The first index a of each slot's pair (`triple_row_with` spreads its factors this way).
const SLOT_A: [usize; 6] = [0, 1, 0, 1, 2, 2];
const _: () = {
    let mut i = 0;
    while i < 6 {
        assert!(PAIRS[i].0 == SLOT_A[i]);
        i += 1;
    }
};

/// -s p_b m_c for the slots' pairs (a, b) with c the third index and s the sign of (a, b, c)
/// (see `PAIRS`): the products of one point's two images that every x_(a,b) coefficient
/// below is built from, in slot order and with the slot's sign (multiplying by -1 is exact,
/// so the row is the same as with the sign applied to the sum).
#[inline(always)]
fn pm(p: &Vector3<f64>, m: &Vector3<f64>) -> [f64; 6] {
    let mut u = [0.0; 6];
    for (u, &(_, b, c, s)) in u.iter_mut().zip(&PAIRS) {
        *u = -s * (p[b] * m[c]);
    }
    u
}

/// One row of C_h (eq. 30): the coefficients of det[l_j l_k l_l] in the monomials x.
/// `m` are the current points m~ and `p` the desired points m~* of the triple (j, k, l).
///
/// The coefficients of the module doc (Malis eq. 30-31, Appendix A), with the products
/// regrouped so each is formed once: m . (e_b x e_a) = -s m_c, so for the slot (a, b)
///   x_(a,b) coefficient = -s [E_a p_k,a p_l,b m_l,c - B_a p_k,b m_k,c + C_a p_j,b m_j,c]
/// with E_a = p_j,a (P_jk)_a, B_a = p_j,a p_l,a (P_jl)_a, C_a = p_k,a p_l,a (P_kl)_a, and the
/// h_u h_v h_w coefficient sum_(a,b) s p_k,b [p_l,c (P_kl)_c p_j,a m_j,c - E_a p_l,c m_l,a].
#[cfg(test)]
pub(crate) fn triple_row(m: [&Vector3<f64>; 3], p: [&Vector3<f64>; 3]) -> [f64; MONOMIALS] {
    let u = [0, 1, 2].map(|i| point_products(p[i], m[i]));
    triple_row_with(m, p, [&u[0], &u[1], &u[2]])
}

/// The signed products -s p_b m_c of one point's two images (see `pm`), which depend on the
/// point alone: `cubic_rows` forms them once per point instead of once per triple (each point
/// is in up to 18 triples).
pub(crate) type PointProducts = [f64; 6];

/// [`PointProducts`] of the point with desired image `p` and current image `m`.
#[inline]
pub(crate) fn point_products(p: &Vector3<f64>, m: &Vector3<f64>) -> PointProducts {
    pm(p, m)
}

/// [`triple_row`] with the three points' [`PointProducts`] given (bit-identical result).
#[inline(always)]
pub(crate) fn triple_row_with(
    m: [&Vector3<f64>; 3],
    p: [&Vector3<f64>; 3],
    u: [&PointProducts; 3],
) -> [f64; MONOMIALS] {
    let [mj, mk, ml] = m;
    let [pj, pk, pl] = p;
    let [uj, uk, ul] = u;
    // The products p_a (P_xy)_a without the cross products: (P_xy)_a = m_x,a+1 m_y,a+2 -
    // m_x,a+2 m_y,a+1 (indices mod 3), and p_a m_a+1, p_a m_a+2 are entries of the point's
    // products (`pm` holds -s p_b m_c for every b != c): A = (p0 m1, p1 m2, p2 m0) is
    // -(u4, u0, u3), B = (p0 m2, p1 m0, p2 m1) is (u1, u5, u2). 12 multiplications fewer than
    // forming P_jk, P_jl, P_kl; the signs are carried (n = -A, f = -e) rather than applied.
    let n_of = |u: &PointProducts| [u[4], u[0], u[3]];
    let b_of = |u: &PointProducts| [u[1], u[5], u[2]];
    let (nj, bj, nl, bl) = (n_of(uj), b_of(uj), n_of(ul), b_of(ul));
    // f = -e with e_a = p_j,a (P_jk)_a, b_a = p_j,a p_l,a (P_jl)_a, d_a = p_l,a (P_kl)_a.
    let f = [
        nj[0] * mk[2] + bj[0] * mk[1],
        nj[1] * mk[0] + bj[1] * mk[2],
        nj[2] * mk[1] + bj[2] * mk[0],
    ];
    let b = [
        bj[0] * nl[0] - nj[0] * bl[0],
        bj[1] * nl[1] - nj[1] * bl[1],
        bj[2] * nl[2] - nj[2] * bl[2],
    ];
    let d = Vector3::new(
        mk[1] * bl[0] + mk[2] * nl[0],
        mk[2] * bl[1] + mk[0] * nl[1],
        mk[0] * bl[2] + mk[1] * nl[2],
    );
    let fk = [f[0] * pk[0], f[1] * pk[1], f[2] * pk[2]];
    let c = [pk[0] * d[0], pk[1] * d[1], pk[2] * d[2]];
    let mut row = [0.0; MONOMIALS];
    // Slot by slot with the factors spread to the slots first: six independent lanes that
    // the compiler packs two by two. x_(a,b) coefficient = e_a p_k,a u_l - b_a u_k + c_a u_j.
    let spread = |v: [f64; 3]| [v[0], v[1], v[0], v[1], v[2], v[2]]; // v[SLOT_A[i]]
    let (fk6, b6, c6) = (spread(fk), spread(b), spread(c));
    for i in 0..6 {
        row[i] = c6[i] * uj[i] - (fk6[i] * ul[i] + b6[i] * uk[i]);
    }
    // The h_u h_v h_w coefficient of the module doc summed over the six permutations (a, b, c)
    // with their signs s: two determinants, det[p_j, p_k, D o m_j] - det[E o m_l, p_k, p_l]
    // (D_c = p_l,c (P_kl)_c, o the entrywise product), 34 flops instead of 36 in six terms.
    let fm = Vector3::new(f[0] * ml[0], f[1] * ml[1], f[2] * ml[2]);
    row[6] = pj.dot(&pk.cross(&d.component_mul(mj))) + fm.dot(&pk.cross(pl));
    row
}

/// Recovers h from a (noisy) monomial vector x by the homogeneous system of eq. 32, which
/// the extraction printed with a wrong last column; re-derived here: each row equates two
/// products that are equal for x = x(h), e.g. x1 h_v = x2 h_u = h_u^2 h_v^2.
pub(crate) fn diagonal_from_monomials(
    x: &SVector<f64, MONOMIALS>,
    solver: Solver,
) -> Result<Vector3<f64>> {
    let rows: [[f64; 3]; 9] = [
        [-x[1], x[0], 0.0], // hv^2hu hu = hu^2hv hv
        [x[4], 0.0, -x[2]], // hw^2hu hu = hu^2hw hw
        [-x[6], x[2], 0.0], // huhvhw hu = hu^2hw hv
        [x[6], 0.0, -x[0]], // huhvhw hu = hu^2hv hw
        [-x[3], x[6], 0.0], // hv^2hw hu = huhvhw hv
        [x[3], 0.0, -x[1]], // hv^2hw hu = hv^2hu hw
        [-x[5], x[4], 0.0], // hw^2hv hu = hw^2hu hv
        [x[5], 0.0, -x[6]], // hw^2hv hu = huhvhw hw
        [0.0, -x[5], x[3]], // hw^2hv hv = hv^2hw hw
    ];
    let (h, spectrum) = null_vector3(solver, |sink: &mut dyn RowSink<3>| {
        for r in rows {
            sink.push(r);
        }
    })?;
    // A certified fast-path answer has its second eigenvalue far above this test's bound.
    if spectrum.is_some_and(|null| !(null.second > 1e-12 * null.largest)) {
        return Err(GeometryError::Degenerate {
            reason: "the monomial vector does not determine the homography",
        });
    }
    Ok(h)
}

/// The epipolar line l = m~ x D m~* of eq. 27 in the reference frame (D = diag(h)).
#[inline(always)]
pub(crate) fn frame_line(m: &Vector3<f64>, p: &Vector3<f64>, h: &Vector3<f64>) -> Vector3<f64> {
    m.cross(&p.component_mul(h))
}

/// Value and gradient in h of the concurrency cubic f(h) = det[l_j l_k l_l] (eq. 27) of the
/// lines `l` ([`frame_line`] of the points `m`, `p` at h), evaluated from the lines
/// themselves, so that near zero parallax (lines of size eps) it keeps its relative accuracy
/// instead of cancelling O(1) monomial terms down to O(eps^2).
/// d f / d h_a = sum over the three lines of p_a ((l_k x l_l) x m)_a.
/// The lines are the caller's: each point is in several triples, and forming its line once
/// per pass instead of once per triple, with the same bits, cut HL + decomposition near the
/// goal under 0.05 px of noise (where the polish answers) from 88.2k to 85.2k instructions at
/// N = 12 and from 229.3k to 212.7k at N = 28 (`hl_count N hl+decompose .. noise=0.05 near`).
#[inline]
pub(crate) fn concurrency_with_gradient(
    l: [&Vector3<f64>; 3],
    m: [&Vector3<f64>; 3],
    p: [&Vector3<f64>; 3],
) -> (f64, Vector3<f64>) {
    let c = [l[1].cross(l[2]), l[2].cross(l[0]), l[0].cross(l[1])];
    let value = l[0].dot(&c[0]);
    let mut grad = Vector3::zeros();
    for i in 0..3 {
        grad += p[i].component_mul(&c[i].cross(m[i]));
    }
    (value, grad)
}

/// The monomial vector x(h) of eq. 31 (for tests and for judging the fit).
#[cfg(test)]
pub(crate) fn monomials(h: &Vector3<f64>) -> SVector<f64, MONOMIALS> {
    let (u, v, w) = (h[0], h[1], h[2]);
    SVector::<f64, MONOMIALS>::from([
        u * u * v,
        v * v * u,
        u * u * w,
        v * v * w,
        w * w * u,
        w * w * v,
        u * v * w,
    ])
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use nalgebra::Matrix3;

    /// A seeded uniform draw in [-1, 1) (a 64-bit LCG), for the unit tests of HL's modules.
    pub(crate) fn lcg(state: &mut u64) -> f64 {
        *state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((*state >> 11) as f64) / ((1u64 << 53) as f64) * 2.0 - 1.0
    }

    fn random_vec(state: &mut u64) -> Vector3<f64> {
        Vector3::new(lcg(state), lcg(state), lcg(state))
    }

    #[test]
    fn matches_brute_force_determinant() {
        let mut s = 7u64;
        for _ in 0..50 {
            let m = [random_vec(&mut s), random_vec(&mut s), random_vec(&mut s)];
            let p = [random_vec(&mut s), random_vec(&mut s), random_vec(&mut s)];
            let h = random_vec(&mut s);
            let d = Matrix3::from_diagonal(&h);
            let lines = Matrix3::from_columns(&[
                m[0].cross(&(d * p[0])),
                m[1].cross(&(d * p[1])),
                m[2].cross(&(d * p[2])),
            ]);
            let row = triple_row([&m[0], &m[1], &m[2]], [&p[0], &p[1], &p[2]]);
            let by_row: f64 = row
                .iter()
                .zip(monomials(&h).iter())
                .map(|(a, b)| a * b)
                .sum();
            let det = lines.determinant();
            assert!(
                (by_row - det).abs() < 1e-12 * (1.0 + det.abs()),
                "{by_row} vs {det}"
            );
        }
    }

    #[test]
    fn recovers_diagonal_from_exact_monomials() {
        let mut s = 11u64;
        for _ in 0..50 {
            let h = random_vec(&mut s) + Vector3::new(2.0, 2.0, 2.0);
            let got = diagonal_from_monomials(&monomials(&h).normalize(), Solver::Fast).unwrap();
            let want = h.normalize();
            let err = (got - want).norm().min((got + want).norm());
            assert!(err < 1e-12, "{err}");
        }
    }
    #[test]
    fn concurrency_gradient_matches_finite_differences() {
        let mut s = 5u64;
        for _ in 0..20 {
            let m = [random_vec(&mut s), random_vec(&mut s), random_vec(&mut s)];
            let p = [random_vec(&mut s), random_vec(&mut s), random_vec(&mut s)];
            let h = random_vec(&mut s);
            let at = |h: &Vector3<f64>| {
                let l = [0, 1, 2].map(|i| frame_line(&m[i], &p[i], h));
                concurrency_with_gradient(
                    [&l[0], &l[1], &l[2]],
                    [&m[0], &m[1], &m[2]],
                    [&p[0], &p[1], &p[2]],
                )
            };
            let (f, g) = at(&h);
            let row = triple_row([&m[0], &m[1], &m[2]], [&p[0], &p[1], &p[2]]);
            let by_row: f64 = row
                .iter()
                .zip(monomials(&h).iter())
                .map(|(a, b)| a * b)
                .sum();
            assert!((f - by_row).abs() < 1e-12);
            for a in 0..3 {
                let mut hp = h;
                let step = 1e-6;
                hp[a] += step;
                let (fp, _) = at(&hp);
                let mut hm = h;
                hm[a] -= step;
                let (fm, _) = at(&hm);
                assert!(((fp - fm) / (2.0 * step) - g[a]).abs() < 1e-7);
            }
        }
    }
}
