//! The passes over the points of HL's refinement (`hl/refine.rs`): the Sampson cost of an
//! essential matrix (Hartley-Zisserman eq. 11.9), its Gauss-Newton normal equations in the
//! 5 parameters of (R, t/|t|), and the translation of least frozen-denominator cost for a
//! fixed R (the variable projection).
//!
//! Why a module of its own: these three passes run ~30 times per estimate and were about half
//! of HL's instructions at N = 12 under 1 px noise (`geometry/examples/hl_count.rs`). The
//! points are stored as a structure of arrays in blocks of [`LANES`], and each pass computes
//! the lanes of a block side by side with one accumulator per lane and no branch (a
//! correspondence without epipolar lines, g = 0, weighs 0, as does the padding of the last
//! block), which the compiler turns into vector instructions.

use nalgebra::{Matrix3, SMatrix, SVector, Vector2, Vector3};

use crate::error::MAX_POINTS;
use crate::so3::skew;

pub(super) type Matrix5 = SMatrix<f64, 5, 5>;
pub(super) type Vector5 = SVector<f64, 5>;

/// Points per block: independent lanes of every pass.
pub(super) const LANES: usize = 4;

/// [`LANES`] correspondences: desired (dx, dy, 1) and current (cx, cy, 1), normalised.
#[derive(Clone, Copy)]
struct Block {
    dx: [f64; LANES],
    dy: [f64; LANES],
    cx: [f64; LANES],
    cy: [f64; LANES],
    /// 1 for a point, 0 for the padding of the last block.
    weight: [f64; LANES],
}

const EMPTY_BLOCK: Block = Block {
    dx: [0.0; LANES],
    dy: [0.0; LANES],
    cx: [0.0; LANES],
    cy: [0.0; LANES],
    weight: [0.0; LANES],
};

/// Blocks of [`Points`] for N points: the refinement dispatches on N to one of these
/// capacities (`refine::refine`), since a points array is written on every call and one of
/// MAX_POINTS entries (10 KB) for 12 points cost ~2% of a refined HL (`hl_count`, 1 px).
pub(super) const SMALL_BLOCKS: usize = 16usize.div_ceil(LANES);
pub(super) const MEDIUM_BLOCKS: usize = 64usize.div_ceil(LANES);
pub(super) const MAX_BLOCKS: usize = MAX_POINTS.div_ceil(LANES);

/// The points the refinement runs on, all of them, copied once into blocks (a zip of the
/// slices in every pass cost ~15k of the ~150k instructions of HL at N = 12 under 1 px
/// noise, `hl_count`). Every point: until 2026-12-24 an evenly strided subset of about 40
/// was used beyond 40 points, which made HL less accurate than EL from N = 50 (`viservo
/// compare-estimators` extended to N = 100, seed 1: pure translation 2.01 vs 1.39 deg at
/// N = 50, 1.53 vs 1.00 at N = 100; with every point 1.23 and 0.91), for 30% fewer
/// instructions at N = 100 under 1 px noise. B blocks hold up to LANES B points.
pub(super) struct Points<'a, const B: usize> {
    desired: &'a [Vector2<f64>],
    current: &'a [Vector2<f64>],
    blocks: [Block; B],
    len: usize,
}

impl<'a, const B: usize> Points<'a, B> {
    /// The first LANES B correspondences (callers pick B >= N / LANES).
    pub fn new(desired: &'a [Vector2<f64>], current: &'a [Vector2<f64>]) -> Self {
        let len = desired.len().min(current.len()).min(B * LANES);
        let (desired, current) = (&desired[..len], &current[..len]);
        let mut points = Self {
            desired,
            current,
            blocks: [EMPTY_BLOCK; B],
            len,
        };
        for (k, (d, c)) in desired.iter().zip(current).enumerate() {
            let (block, lane) = (&mut points.blocks[k / LANES], k % LANES);
            block.dx[lane] = d.x;
            block.dy[lane] = d.y;
            block.cx[lane] = c.x;
            block.cy[lane] = c.y;
            block.weight[lane] = 1.0;
        }
        points
    }

    fn blocks(&self) -> &[Block] {
        &self.blocks[..self.len.div_ceil(LANES)]
    }

    /// The same points as given (for the triangulations of `refine::untwist`).
    pub fn iter_raw(&self) -> impl Iterator<Item = (&'a Vector2<f64>, &'a Vector2<f64>)> {
        self.desired.iter().zip(self.current)
    }

    /// How many points the refinement uses.
    pub fn len(&self) -> usize {
        self.len
    }
}

/// The entries of a 3x3 matrix by rows, read once before a pass.
fn entries(m: &Matrix3<f64>) -> [[f64; 3]; 3] {
    let row = |i: usize| [m[(i, 0)], m[(i, 1)], m[(i, 2)]];
    [row(0), row(1), row(2)]
}

/// The terms of the Sampson error of the correspondence m* = (dx, dy, 1), m = (cx, cy, 1)
/// under F: a = F m*, (b0, b1) of b = F^T m, the algebraic residual s = m^T F m* and the
/// denominator g = a0^2 + a1^2 + b0^2 + b1^2 (Hartley-Zisserman eq. 11.9).
#[inline(always)]
fn terms(f: &[[f64; 3]; 3], dx: f64, dy: f64, cx: f64, cy: f64) -> ([f64; 3], [f64; 2], f64, f64) {
    // Written out: with `[0, 1, 2].map(..)` here and in `best_translation` the lane loops
    // were not fully unrolled (123.3k instead of 113.2k instructions per refined HL +
    // decomposition at N = 12 under 1 px noise, `hl_count`).
    let a = [
        f[0][0] * dx + f[0][1] * dy + f[0][2],
        f[1][0] * dx + f[1][1] * dy + f[1][2],
        f[2][0] * dx + f[2][1] * dy + f[2][2],
    ];
    let b = [
        f[0][0] * cx + f[1][0] * cy + f[2][0],
        f[0][1] * cx + f[1][1] * cy + f[2][1],
    ];
    let s = cx * a[0] + cy * a[1] + a[2];
    let g = a[0] * a[0] + a[1] * a[1] + b[0] * b[0] + b[1] * b[1];
    (a, b, s, g)
}

/// 1 / sqrt(g), 0 for a correspondence without epipolar lines (g = 0: no constraint).
#[inline(always)]
fn inverse_sqrt(g: f64) -> f64 {
    if g > 0.0 {
        1.0 / g.sqrt()
    } else {
        0.0
    }
}

fn lane_sum(acc: &[f64; LANES]) -> f64 {
    (acc[0] + acc[1]) + (acc[2] + acc[3])
}

/// The Sampson error of a fundamental (or essential) matrix F summed over the points
/// (Hartley-Zisserman eq. 11.9), as (s / sqrt(g))^2, rounded as [`sampson_normal_equations`]
/// rounds it: a trial point's cost is compared with costs that pass gave.
pub(super) fn sampson_cost<const B: usize>(points: &Points<B>, f: &Matrix3<f64>) -> f64 {
    let f = entries(f);
    let mut acc = [0.0; LANES];
    for b in points.blocks() {
        // (Lane indices, not iterators: one index addresses the block's arrays and the
        // accumulators alike, the shape the vectoriser wants.)
        #[allow(clippy::needless_range_loop)]
        for l in 0..LANES {
            let (_, _, s, g) = terms(&f, b.dx[l], b.dy[l], b.cx[l], b.cy[l]);
            let res = s * (inverse_sqrt(g) * b.weight[l]);
            acc[l] += res * res;
        }
    }
    lane_sum(&acc)
}

/// For a fixed R, the t (unit) minimising the Sampson cost with its denominators frozen at
/// (R, t0): sum w_i (t . c_i)^2, c_i = R m*_i x m_i (m^T [t]x R m* = t . (R m* x m)), w_i = 1/g_i,
/// i.e. the eigenvector of the smallest eigenvalue of M = sum w_i c_i c_i^T, by two steps of
/// inverse iteration from t0 with the adjugate of M (stable when M is singular, as on
/// noise-free data). Why: the translation direction is the fast variable of the valley of the
/// Sampson cost (the rotation / translation ambiguity of small fields of view); putting t at
/// its optimum for each R is variable projection (Golub-Pereyra), and lets Levenberg-Marquardt
/// follow the valley in a few steps instead of dozens.
pub(super) fn best_translation<const B: usize>(
    points: &Points<B>,
    r: &Matrix3<f64>,
    t0: &Vector3<f64>,
) -> Vector3<f64> {
    let e = entries(&(skew(t0) * r));
    let rot = entries(r);
    // The upper triangle of M, row by row: (0,0) (0,1) (0,2) (1,1) (1,2) (2,2).
    let mut acc = [[0.0; LANES]; 6];
    for b in points.blocks() {
        #[allow(clippy::needless_range_loop)]
        for l in 0..LANES {
            let (dx, dy, cx, cy) = (b.dx[l], b.dy[l], b.cx[l], b.cy[l]);
            let (_, _, _, g) = terms(&e, dx, dy, cx, cy);
            let w = if g > 0.0 { 1.0 / g } else { 0.0 } * b.weight[l];
            let u = [
                rot[0][0] * dx + rot[0][1] * dy + rot[0][2],
                rot[1][0] * dx + rot[1][1] * dy + rot[1][2],
                rot[2][0] * dx + rot[2][1] * dy + rot[2][2],
            ];
            // c = u x (cx, cy, 1)
            let c = [u[1] - u[2] * cy, u[2] * cx - u[0], u[0] * cy - u[1] * cx];
            let wc = [w * c[0], w * c[1], w * c[2]];
            acc[0][l] += wc[0] * c[0];
            acc[1][l] += wc[0] * c[1];
            acc[2][l] += wc[0] * c[2];
            acc[3][l] += wc[1] * c[1];
            acc[4][l] += wc[1] * c[2];
            acc[5][l] += wc[2] * c[2];
        }
    }
    let [m00, m01, m02, m11, m12, m22] = acc.map(|a| lane_sum(&a));
    let m = Matrix3::new(m00, m01, m02, m01, m11, m12, m02, m12, m22);
    let adj = adjugate(&m);
    let x = adj * (adj * t0);
    let norm = x.norm();
    if !(norm > 0.0 && norm.is_finite()) {
        return *t0;
    }
    let x = x / norm;
    if x.dot(t0) < 0.0 {
        -x
    } else {
        x
    }
}

/// adj(A) = det(A) A^-1 of a symmetric 3x3 matrix, by cofactors.
fn adjugate(a: &Matrix3<f64>) -> Matrix3<f64> {
    let c = |i: usize, j: usize| {
        let (i1, i2) = ((i + 1) % 3, (i + 2) % 3);
        let (j1, j2) = ((j + 1) % 3, (j + 2) % 3);
        a[(i1, j1)] * a[(i2, j2)] - a[(i1, j2)] * a[(i2, j1)]
    };
    Matrix3::from_fn(|i, j| c(j, i))
}

/// Sum of the Sampson errors and the Gauss-Newton normal equations (J^T J, J^T r).
#[derive(Clone, Copy)]
pub(super) struct Normal {
    pub cost: f64,
    pub jtj: Matrix5,
    pub jtr: Vector5,
}

/// Index pairs (i <= j) of the upper triangle of the 5x5 J^T J, row by row.
const UPPER: [(usize, usize); 15] = {
    let mut pairs = [(0, 0); 15];
    let (mut i, mut k) = (0, 0);
    while i < 5 {
        let mut j = i;
        while j < 5 {
            pairs[k] = (i, j);
            k += 1;
            j += 1;
        }
        i += 1;
    }
    pairs
};

/// The Sampson error of E = [t]x R summed over all points (Hartley-Zisserman eq. 11.9:
/// (m^T E m*)^2 / ((E m*)_1^2 + (E m*)_2^2 + (E^T m)_1^2 + (E^T m)_2^2)), with the Jacobian
/// of each residual r = m^T E m* / sqrt(g) in the 5 parameters: dE = [t]x [w]x R for
/// R <- exp([w]x) R and dE = [b]x R for t <- t + b (b in the tangent plane of the sphere).
pub(super) fn sampson_normal_equations<const B: usize>(
    points: &Points<B>,
    r: &Matrix3<f64>,
    t: &Vector3<f64>,
    basis: &[Vector3<f64>; 2],
) -> Normal {
    let e = entries(&(skew(t) * r));
    let mut cost = [0.0; LANES];
    let mut jtj = [[0.0; LANES]; 15];
    let mut jtr = [[0.0; LANES]; 5];
    for b in points.blocks() {
        for l in 0..LANES {
            let (cx, cy) = (b.cx[l], b.cy[l]);
            let (a, bb, s, g) = terms(&e, b.dx[l], b.dy[l], cx, cy);
            let inv = inverse_sqrt(g) * b.weight[l];
            let res = s * inv;
            cost[l] += res * res;
            // d res / dE = G = (p m*^T - m q^T) / sqrt(g), p = m - (s/g) P a, q = (s/g) P b,
            // P = diag(1, 1, 0); d res = G : dE. With u = R m* and w = R q, by the triple
            // product: for dE = [t]x [e_j]x R (R <- exp([w]x) R), G : dE = e_j . (u x (p x t)
            // - w x (m x t)) / sqrt(g); for dE = [b]x R (t <- t + b), G : dE = b . (u x p - w x m)
            // / sqrt(g). (Half the flops of forming G and five 3x3 products.)
            let k = s * inv * inv;
            let m_cur = Vector3::new(cx, cy, 1.0);
            let p = Vector3::new(cx - k * a[0], cy - k * a[1], 1.0);
            let q = Vector3::new(k * bb[0], k * bb[1], 0.0);
            let (u, w) = (r * Vector3::new(b.dx[l], b.dy[l], 1.0), r * q);
            let rot = (u.cross(&p.cross(t)) - w.cross(&m_cur.cross(t))) * inv;
            let trans = (u.cross(&p) - w.cross(&m_cur)) * inv;
            let jac = [
                rot.x,
                rot.y,
                rot.z,
                basis[0].dot(&trans),
                basis[1].dot(&trans),
            ];
            for (acc, &(i, j)) in jtj.iter_mut().zip(&UPPER) {
                acc[l] += jac[i] * jac[j];
            }
            for (acc, j) in jtr.iter_mut().zip(jac) {
                acc[l] += j * res;
            }
        }
    }
    let mut out = Normal {
        cost: lane_sum(&cost),
        jtj: Matrix5::zeros(),
        jtr: Vector5::from_fn(|i, _| lane_sum(&jtr[i])),
    };
    for (acc, &(i, j)) in jtj.iter().zip(&UPPER) {
        out.jtj[(i, j)] = lane_sum(acc);
        out.jtj[(j, i)] = out.jtj[(i, j)];
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fundamental::sampson_error;
    use crate::homography::hl::polish::tangent_basis;
    use crate::so3::exp;

    /// The analytic Jacobian of each Sampson residual matches central differences.
    #[test]
    fn sampson_jacobian_matches_finite_differences() {
        let r = exp(&Vector3::new(0.1, -0.2, 0.3));
        let t = Vector3::new(0.3, 0.5, 1.0).normalize();
        let des = [
            Vector2::new(0.1, 0.2),
            Vector2::new(-0.15, 0.05),
            Vector2::new(0.3, -0.1),
        ];
        let cur = [
            Vector2::new(0.12, 0.25),
            Vector2::new(-0.1, 0.02),
            Vector2::new(0.33, -0.13),
        ];
        let basis = tangent_basis(&t);
        for k in 0..3 {
            let points = Points::<SMALL_BLOCKS>::new(&des[k..k + 1], &cur[k..k + 1]);
            let at = sampson_normal_equations(&points, &r, &t, &basis);
            // One point: jtr = J r and cost = r^2 with r > 0 on these data.
            let res = at.cost.sqrt();
            let analytic = at.jtr / res;
            let residual = |d: &Vector5| {
                let r2 = exp(&Vector3::new(d[0], d[1], d[2])) * r;
                let t2 = t + basis[0] * d[3] + basis[1] * d[4];
                sampson_normal_equations(&points, &r2, &t2, &basis)
                    .cost
                    .sqrt()
            };
            let h = 1e-6;
            for j in 0..5 {
                let mut d = Vector5::zeros();
                d[j] = h;
                let fd = (residual(&d) - residual(&-d)) / (2.0 * h);
                assert!(
                    (fd - analytic[j]).abs() < 1e-7,
                    "point {k}, parameter {j}: {fd} vs {}",
                    analytic[j]
                );
            }
        }
    }

    /// The blocked passes agree with the per-point Sampson error over every fill of the last
    /// block (N = 1..=13: padding of 3, 2, 1 and 0 lanes), and the padding weighs nothing.
    #[test]
    fn blocked_cost_matches_the_per_point_sum() {
        let r = exp(&Vector3::new(0.05, 0.1, -0.2));
        let t = Vector3::new(-0.2, 0.4, 1.0).normalize();
        let e = skew(&t) * r;
        let point = |i: usize| {
            let x = i as f64;
            let d = Vector2::new(0.3 * (0.7 * x).sin(), 0.25 * (1.3 * x).cos());
            let c = Vector2::new(d.x + 0.02 * (0.9 * x).cos(), d.y - 0.03 * (0.4 * x).sin());
            (d, c)
        };
        let (des, cur): (Vec<_>, Vec<_>) = (0..13).map(point).unzip();
        for n in 1..=13 {
            let points = Points::<SMALL_BLOCKS>::new(&des[..n], &cur[..n]);
            let expected: f64 = (0..n)
                .map(|i| sampson_error(&e, &des[i].push(1.0), &cur[i].push(1.0)))
                .sum();
            let basis = tangent_basis(&t);
            for cost in [
                sampson_cost(&points, &e),
                sampson_normal_equations(&points, &r, &t, &basis).cost,
            ] {
                assert!(
                    (cost - expected).abs() <= 1e-14 * expected,
                    "N = {n}: {cost} vs {expected}"
                );
            }
        }
    }
}
