//! The normal equations of Malis eq. 30 over all C(n, 3) triples, in O(n) by Cauchy-Binet.
//!
//! The paper stacks one row per triple (j, k, l) of non-reference points: the coefficients,
//! in the seven monomials x of eq. 31, of the cubic P_jkl(h) = det[l_j l_k l_l] (eq. 27) with
//! l_j(h) = m~_j x (D m~*_j). Its least-squares null vector needs only the 7 x 7 matrix
//! C^T C = sum_jkl c_jkl c_jkl^T, which is formed here without forming a single row:
//!
//! 1. Interpolation. A cubic with no cube terms (`cubic.rs`: D_aaa = 0) is fixed by its values
//!    at the seven points [`SAMPLES`], c = W P(samples) with the exact, sparse W of
//!    [`coefficients`]. So C^T C = W Q W^T with Q_ik = sum_jkl P_jkl(h_i) P_jkl(h_k).
//! 2. Cauchy-Binet. With Lambda(h) the n x 3 matrix whose rows are the lines l_j(h),
//!    P_jkl(h) is the 3 x 3 minor of Lambda(h) on rows (j, k, l), and for any n x 3 matrices
//!    A, B, sum over row triples S of det A_S det B_S = det(A^T B). Hence
//!    Q_ik = det(Lambda(h_i)^T Lambda(h_k)).
//! 3. Bilinearity. l_j(h) = sum_a h_a c_ja with c_ja = p_ja (m_j x e_a), so
//!    Lambda(h_i)^T Lambda(h_k) = sum_ab h_i,a h_k,b M_ab with M_ab = sum_j c_ja c_jb^T: six
//!    3 x 3 blocks (M_ba = M_ab^T) of four non-zero entries each (c_ja has no component a),
//!    24 multiply-adds per point.
//!
//! The price is the squaring of the normal equations: the null vector from C^T C carries an
//! error ~eps sigma_1^2 / sigma_6^2 instead of the QR's ~eps sigma_1 / sigma_6 (`hl.rs`
//! says when HL restores the rounding level).

use nalgebra::Matrix3;

use super::cubic::MONOMIALS;
use super::FramedPoints;

/// Where the cubics are evaluated: the monomials x(h) of these seven points (eq. 31 order:
/// hu^2 hv, hv^2 hu, hu^2 hw, hv^2 hw, hw^2 hu, hw^2 hv, hu hv hw) form an invertible matrix
/// whose inverse has entries 0, +-1/2, +-1 ([`coefficients`]); [`combine`] writes them out
/// (the test `samples_are_what_combine_and_coefficients_use` checks both against these).
#[cfg(test)]
const SAMPLES: [[f64; 3]; MONOMIALS] = [
    [1.0, 1.0, 0.0],
    [1.0, -1.0, 0.0],
    [1.0, 0.0, 1.0],
    [1.0, 0.0, -1.0],
    [0.0, 1.0, 1.0],
    [0.0, 1.0, -1.0],
    [1.0, 1.0, 1.0],
];

/// The monomial coefficients of a cubic without cube terms from its values at [`SAMPLES`]
/// (rows of W): x(1,1,0) = (1,1,0,0,0,0,0), x(1,-1,0) = (-1,1,0,..), x(1,0,+-1) gives slots
/// 2 and 4, x(0,1,+-1) slots 3 and 5, and x(1,1,1) = (1, .., 1) the last.
#[inline(always)]
fn coefficients(p: &[f64; MONOMIALS]) -> [f64; MONOMIALS] {
    [
        0.5 * (p[0] - p[1]),
        0.5 * (p[0] + p[1]),
        0.5 * (p[2] - p[3]),
        0.5 * (p[4] - p[5]),
        0.5 * (p[2] + p[3]),
        0.5 * (p[4] + p[5]),
        p[6] - p[0] - p[2] - p[4],
    ]
}

/// `x_0 + x_1`, `x_0 - x_1`, .. : the combination sum_a h_a x_a for the sample h of index
/// `sample` ([`SAMPLES`], entries 0 and +-1), written out.
#[inline(always)]
fn combine(sample: usize, x: &[Matrix3<f64>; 3]) -> Matrix3<f64> {
    match sample {
        0 => x[0] + x[1],
        1 => x[0] - x[1],
        2 => x[0] + x[2],
        3 => x[0] - x[2],
        4 => x[1] + x[2],
        5 => x[1] - x[2],
        _ => x[0] + x[1] + x[2],
    }
}

/// C^T C of eq. 30 over every triple of the framed non-reference points (full symmetric
/// matrix), equal to the sum of `cubic::triple_row` outer products up to rounding.
pub(crate) fn all_triples_gram<const CAP: usize>(
    pts: &FramedPoints<CAP>,
) -> [[f64; MONOMIALS]; MONOMIALS] {
    // Blocks M_ab = sum_j c_a c_b^T with c_a = p_a (m x e_a): m x e_0 = (0, m_z, -m_y),
    // m x e_1 = (-m_z, 0, m_x), m x e_2 = (m_y, -m_x, 0). Entry (r, s) of M_ab is zero for
    // r = a or s = b; the four others are accumulated, for a <= b.
    let mut acc = [[0.0f64; 4]; 6];
    for j in 0..pts.len {
        let (m, p) = (&pts.cur[j], &pts.des[j]);
        // The two non-zero entries of each c_a, in index order.
        let c = [
            [p.x * m.z, -p.x * m.y],
            [-p.y * m.z, p.y * m.x],
            [p.z * m.y, -p.z * m.x],
        ];
        let mut slot = 0;
        for a in 0..3 {
            for b in a..3 {
                let cell = &mut acc[slot];
                cell[0] += c[a][0] * c[b][0];
                cell[1] += c[a][0] * c[b][1];
                cell[2] += c[a][1] * c[b][0];
                cell[3] += c[a][1] * c[b][1];
                slot += 1;
            }
        }
    }
    // The non-zero indices of c_a: (1, 2), (0, 2), (0, 1).
    const OTHER: [[usize; 2]; 3] = [[1, 2], [0, 2], [0, 1]];
    let mut blocks = [[Matrix3::<f64>::zeros(); 3]; 3];
    let mut slot = 0;
    for a in 0..3 {
        for b in a..3 {
            let mut m = Matrix3::zeros();
            for (u, &r) in OTHER[a].iter().enumerate() {
                for (v, &c) in OTHER[b].iter().enumerate() {
                    m[(r, c)] = acc[slot][2 * u + v];
                }
            }
            blocks[a][b] = m;
            blocks[b][a] = m.transpose();
            slot += 1;
        }
    }
    // N_ib = Lambda_i^T C_b = sum_a h_i,a M_ab, then Lambda_i^T Lambda_k = sum_b h_k,b N_ib.
    let columns = |b: usize| [blocks[0][b], blocks[1][b], blocks[2][b]];
    let by_column = [columns(0), columns(1), columns(2)];
    let mut partial = [[Matrix3::<f64>::zeros(); 3]; MONOMIALS];
    for (i, n) in partial.iter_mut().enumerate() {
        for (b, nb) in n.iter_mut().enumerate() {
            *nb = combine(i, &by_column[b]);
        }
    }
    // Q is symmetric (det of a transpose): the upper triangle, then its mirror.
    let mut q = [[0.0; MONOMIALS]; MONOMIALS];
    for (i, (row, pi)) in q.iter_mut().zip(&partial).enumerate() {
        for (k, qik) in row.iter_mut().enumerate().skip(i) {
            *qik = combine(k, pi).determinant();
        }
    }
    for i in 1..MONOMIALS {
        let (upper, lower) = q.split_at_mut(i);
        for (k, qik) in lower[0].iter_mut().enumerate().take(i) {
            *qik = upper[k][i];
        }
    }
    // C^T C = W Q W^T: W applied to the columns of Q, then to the rows.
    let mut wq = [[0.0; MONOMIALS]; MONOMIALS];
    for k in 0..MONOMIALS {
        let column = std::array::from_fn(|i| q[i][k]);
        let c = coefficients(&column);
        for i in 0..MONOMIALS {
            wq[i][k] = c[i];
        }
    }
    let mut gram = [[0.0; MONOMIALS]; MONOMIALS];
    for (g, row) in gram.iter_mut().zip(&wq) {
        *g = coefficients(row);
    }
    gram
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::homography::hl::cubic::tests::lcg;
    use crate::homography::hl::cubic::{monomials, triple_row};
    use crate::homography::hl::frame::ReferenceFrame;
    use nalgebra::{Vector2, Vector3};

    #[test]
    fn equals_the_sum_over_every_triple_row() {
        let mut s = 3u64;
        for n in [8usize, 9, 12, 20, 40] {
            let des: Vec<Vector2<f64>> = (0..n)
                .map(|_| Vector2::new(lcg(&mut s), lcg(&mut s)))
                .collect();
            let cur: Vec<Vector2<f64>> = (0..n)
                .map(|_| Vector2::new(lcg(&mut s), lcg(&mut s)))
                .collect();
            let frame = ReferenceFrame::new(&des, &cur, [0, 1, 2]).unwrap();
            let pts = FramedPoints::<64>::new(&frame, &des, &cur, &[0, 1, 2]);
            let gram = all_triples_gram(&pts);
            let mut brute = [[0.0; MONOMIALS]; MONOMIALS];
            let v = |j: usize| (pts.cur[j], pts.des[j]);
            for j in 0..pts.len {
                for k in j + 1..pts.len {
                    for l in k + 1..pts.len {
                        let ((mj, pj), (mk, pk), (ml, pl)) = (v(j), v(k), v(l));
                        let row = triple_row([&mj, &mk, &ml], [&pj, &pk, &pl]);
                        for a in 0..MONOMIALS {
                            for b in 0..MONOMIALS {
                                brute[a][b] += row[a] * row[b];
                            }
                        }
                    }
                }
            }
            let scale = (0..MONOMIALS).map(|a| brute[a][a]).sum::<f64>();
            for a in 0..MONOMIALS {
                for b in 0..MONOMIALS {
                    let err = (gram[a][b] - brute[a][b]).abs();
                    assert!(
                        err < 1e-13 * scale,
                        "n {n} ({a}, {b}): {err:e} of {scale:e}"
                    );
                }
            }
        }
    }

    #[test]
    fn samples_are_what_combine_and_coefficients_use() {
        let mut s = 9u64;
        let x = [0, 1, 2].map(|_| Matrix3::from_fn(|_, _| lcg(&mut s)));
        for (i, h) in SAMPLES.iter().enumerate() {
            let want = x[0] * h[0] + x[1] * h[1] + x[2] * h[2];
            assert!((combine(i, &x) - want).norm() < 1e-15, "sample {i}");
        }
        // The coefficients of each monomial alone, from its values at the samples.
        for slot in 0..MONOMIALS {
            let values = SAMPLES.map(|h| monomials(&Vector3::from(h))[slot]);
            let c = coefficients(&values);
            for (k, &ck) in c.iter().enumerate() {
                assert_eq!(ck, if k == slot { 1.0 } else { 0.0 }, "slot {slot}");
            }
        }
    }
}
