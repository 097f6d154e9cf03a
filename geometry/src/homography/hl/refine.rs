//! Refinement of HL's motion by the Sampson epipolar error over all points, then the
//! homography of the reference plane rebuilt from the refined motion.
//!
//! Why: the linear HL (Malis eq. 30-32) works in the frame of the three reference points,
//! which it takes as exact, so their noise enters H whatever N (`hl.rs`, "Why step 5").
//! The epipolar geometry of all points does not single them out: E = [t]x R is fitted to
//! every point alike, starting from HL's answer, and the reference points only fix the plane
//! afterwards (n*, d*), which the rotation and the translation direction no longer depend on.
//!
//! Steps:
//! 1. Starts: the Faugeras-Lustman candidates (R, t/|t|) of HL's H (`decompose`) with the
//!    reference points in front (usually two), in order of their cost.
//! 2. Levenberg-Marquardt on 5 dof (R <- exp([w]x) R on SO(3), t on the unit sphere) of the
//!    sum of the Sampson errors of E = [t]x R (Hartley-Zisserman eq. 11.9, the first-order
//!    geometric distance of a correspondence to the epipolar constraint m^T E m* = 0,
//!    Malis eq. 19) over all points, in normalised coordinates, with t re-solved for each new
//!    R (variable projection, [`best_translation`]). A step is taken only when it lowers the
//!    cost, and none below [`RESIDUAL_FLOOR`], so noise-free data stay exact (and a start at
//!    the floor ends the search). The lowest final cost of the starts is kept.
//! 3. The three reference points triangulated with the refined (R, t), their plane n*, d*, and
//!    H_e = R + t n*^T / d* (Malis eq. 36, `el::reference_plane_homography`); the epipole is
//!    the refined t.

use nalgebra::{Matrix3, SMatrix, SVector, Vector2, Vector3};

use crate::decompose::decompose;
use crate::homography::el::reference_plane_homography;
use crate::so3::{exp, skew};

use super::tangent_basis;

type Matrix5 = SMatrix<f64, 5, 5>;
type Vector5 = SVector<f64, 5>;

/// Levenberg-Marquardt iterations at most per start (each two passes over the points). With
/// the variable projection 5 give the medians of 10 on `viservo compare-estimators` (pure
/// translation N = 28: 1.39 vs 1.37 deg); without it 10 were not enough (3.9 deg).
const MAX_ITERATIONS: usize = 5;

/// Stop when a step lowers the cost by less than this fraction of it.
const CONVERGED: f64 = 1e-6;

/// Nothing to refine below this RMS Sampson error (normalised units, ~1e-7 px at f = 800 px):
/// the data are noise-free to rounding, the linear answer is already exact.
const RESIDUAL_FLOOR: f64 = 1e-10;

/// Initial damping, relative to the diagonal of J^T J (Marquardt's scaling).
const DAMPING: f64 = 1e-6;

/// The refined homography of the plane of `refs` and the epipole (unit t), or None when the
/// refinement cannot run (no decomposition candidate in front, a reference point without
/// parallax): the caller then keeps the linear HL answer.
pub(super) fn refine(
    h: &Matrix3<f64>,
    epipole: &Vector3<f64>,
    desired: &[Vector2<f64>],
    current: &[Vector2<f64>],
    refs: [usize; 3],
) -> Option<(Matrix3<f64>, Vector3<f64>)> {
    let ref_des = refs.map(|i| desired[i]);
    let ref_cur = refs.map(|i| current[i]);
    let dec = decompose(h, &ref_des, &ref_cur, None).ok()?;
    let points = Points::new(desired, current);
    // Every candidate with the reference points in front is a start: the one along HL's
    // epipole is not reliably the right one (under pure translation the epipole is far outside
    // the image and poorly determined), and from the wrong one Levenberg-Marquardt stops in a
    // local minimum ~15 deg away (measured in 40% of the samples at N = 28).
    let mut starts = [None; 4];
    let mut count = 0;
    for i in (0..dec.count).filter(|&i| dec.in_front[i]) {
        let pose = &dec.candidates[i];
        let norm = pose.t_over_d.norm();
        if norm > 0.0 {
            starts[count] = Some(State::new(&points, pose.rotation, pose.t_over_d / norm));
            count += 1;
        }
    }
    let starts = &mut starts[..count];
    starts.sort_unstable_by(|a, b| cost_of(a).total_cmp(&cost_of(b)));
    let mut best: Option<State> = None;
    for start in starts.iter().flatten() {
        let state = minimise_sampson(&points, *start);
        if best.is_none_or(|b| state.normal.cost < b.normal.cost) {
            best = Some(state);
        }
        if !(start.normal.cost > points.floor()) {
            break; // noise-free to rounding: the best start is the answer
        }
    }
    let best = best?;
    // The refined motion must explain the images better than the linear HL's own epipolar
    // geometry F = [e]x H (Malis eq. 16-17), which is projective: exact on noise-free images
    // read with wrong intrinsics, where no Euclidean E = [t]x R fits and the refinement would
    // spoil HL's independence of the calibration (`control/tests/planner_mezouar.rs`).
    // Costs per residual degree of freedom: a fundamental matrix has 7, (R, t/|t|) 5, and at
    // N = 8 the raw costs would favour F whatever the data.
    let n = points.len() as f64;
    let linear = sampson_cost(&points, &(skew(epipole) * h)) / (n - 7.0);
    if !(best.normal.cost / (n - 5.0) < linear) {
        return None;
    }
    let h = reference_plane_homography(&best.r, &best.t, desired, current, refs).ok()?;
    Some((h, best.t))
}

fn cost_of(state: &Option<State>) -> f64 {
    state.map_or(f64::INFINITY, |s| s.normal.cost)
}

/// The points the refinement runs on: every point up to [`MAX_REFINE_POINTS`], an evenly
/// strided subset beyond (the cost is linear in N; at N = 100 all points would double HL's).
#[derive(Clone, Copy)]
struct Points<'a> {
    desired: &'a [Vector2<f64>],
    current: &'a [Vector2<f64>],
    stride: usize,
}

/// Beyond this many points the refinement uses a strided subset of about this size.
const MAX_REFINE_POINTS: usize = 40;

impl<'a> Points<'a> {
    fn new(desired: &'a [Vector2<f64>], current: &'a [Vector2<f64>]) -> Self {
        Self {
            desired,
            current,
            stride: desired.len().div_ceil(MAX_REFINE_POINTS).max(1),
        }
    }

    fn iter(&self) -> impl Iterator<Item = (&'a Vector2<f64>, &'a Vector2<f64>)> {
        self.desired.iter().zip(self.current).step_by(self.stride)
    }

    /// How many points the refinement uses.
    fn len(&self) -> usize {
        self.desired.len().div_ceil(self.stride)
    }

    /// The cost below which there is nothing to refine ([`RESIDUAL_FLOOR`] per point).
    fn floor(&self) -> f64 {
        RESIDUAL_FLOOR * RESIDUAL_FLOOR * self.len() as f64
    }
}

/// A point of the Levenberg-Marquardt iteration.
#[derive(Clone, Copy)]
struct State {
    r: Matrix3<f64>,
    t: Vector3<f64>,
    basis: [Vector3<f64>; 2],
    normal: Normal,
}

impl State {
    fn new(points: &Points, r: Matrix3<f64>, t: Vector3<f64>) -> Self {
        let basis = tangent_basis(&t);
        let normal = sampson_normal_equations(points, &r, &t, &basis);
        Self {
            r,
            t,
            basis,
            normal,
        }
    }
}

/// Sum of the Sampson errors and the Gauss-Newton normal equations (J^T J, J^T r).
#[derive(Clone, Copy)]
struct Normal {
    cost: f64,
    jtj: Matrix5,
    jtr: Vector5,
}

/// Step 2: Levenberg-Marquardt on the Sampson cost from `state` (|t| = 1). After each step t
/// is re-solved for the new R ([`best_translation`]).
fn minimise_sampson(points: &Points, mut state: State) -> State {
    let mut lambda = DAMPING;
    let floor = points.floor();
    for _ in 0..MAX_ITERATIONS {
        if !(state.normal.cost > floor) {
            break;
        }
        let mut a = state.normal.jtj;
        for i in 0..5 {
            a[(i, i)] *= 1.0 + lambda;
        }
        let Some(chol) = a.cholesky() else { break };
        let delta = -chol.solve(&state.normal.jtr);
        let r = exp(&Vector3::new(delta[0], delta[1], delta[2])) * state.r;
        let t = (state.t + state.basis[0] * delta[3] + state.basis[1] * delta[4]).normalize();
        let t = best_translation(points, &r, &t);
        let next = State::new(points, r, t);
        if next.normal.cost < state.normal.cost {
            let converged = state.normal.cost - next.normal.cost <= CONVERGED * state.normal.cost;
            state = next;
            lambda = (lambda * 0.1).max(DAMPING);
            if converged {
                break;
            }
        } else {
            lambda *= 100.0;
        }
    }
    state
}

/// For a fixed R, the t (unit) minimising the Sampson cost with its denominators frozen at
/// (R, t0): sum w_i (t . c_i)^2, c_i = R m*_i x m_i (m^T [t]x R m* = t . (R m* x m)), w_i = 1/g_i,
/// i.e. the eigenvector of the smallest eigenvalue of M = sum w_i c_i c_i^T, by two steps of
/// inverse iteration from t0 with the adjugate of M (stable when M is singular, as on
/// noise-free data). Why: the translation direction is the fast variable of the valley of the
/// Sampson cost (the rotation / translation ambiguity of small fields of view); putting t at
/// its optimum for each R is variable projection (Golub-Pereyra), and lets Levenberg-Marquardt
/// follow the valley in a few steps instead of dozens.
fn best_translation(points: &Points, r: &Matrix3<f64>, t0: &Vector3<f64>) -> Vector3<f64> {
    let e = skew(t0) * r;
    let mut m = Matrix3::zeros();
    for (d, c) in points.iter() {
        let p = Epipolar::new(&e, d, c);
        if !(p.g > 0.0) {
            continue;
        }
        let ci = (r * p.m_des).cross(&p.m_cur);
        m += ci * ci.transpose() / p.g;
    }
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

/// The Sampson error of a fundamental (or essential) matrix F summed over the points
/// (Hartley-Zisserman eq. 11.9).
fn sampson_cost(points: &Points, f: &Matrix3<f64>) -> f64 {
    let mut cost = 0.0;
    for (d, c) in points.iter() {
        let p = Epipolar::new(f, d, c);
        if p.g > 0.0 {
            cost += p.s * p.s / p.g;
        }
    }
    cost
}

/// The terms of the Sampson error of one correspondence under F: a = F m*, b = F^T m, the
/// algebraic residual s = m^T F m* and the denominator g (Hartley-Zisserman eq. 11.9).
struct Epipolar {
    m_des: Vector3<f64>,
    m_cur: Vector3<f64>,
    a: Vector3<f64>,
    b: Vector3<f64>,
    s: f64,
    g: f64,
}

impl Epipolar {
    fn new(f: &Matrix3<f64>, d: &Vector2<f64>, c: &Vector2<f64>) -> Self {
        let m_des = Vector3::new(d.x, d.y, 1.0);
        let m_cur = Vector3::new(c.x, c.y, 1.0);
        let a = f * m_des;
        let b = f.tr_mul(&m_cur);
        Self {
            m_des,
            m_cur,
            a,
            b,
            s: m_cur.dot(&a),
            g: a.x * a.x + a.y * a.y + b.x * b.x + b.y * b.y,
        }
    }
}

/// The Sampson error of E = [t]x R summed over all points (Hartley-Zisserman eq. 11.9:
/// (m^T E m*)^2 / ((E m*)_1^2 + (E m*)_2^2 + (E^T m)_1^2 + (E^T m)_2^2)), with the Jacobian
/// of each residual r = m^T E m* / sqrt(g) in the 5 parameters: dE = [t]x [w]x R for
/// R <- exp([w]x) R and dE = [b]x R for t <- t + b (b in the tangent plane of the sphere).
fn sampson_normal_equations(
    points: &Points,
    r: &Matrix3<f64>,
    t: &Vector3<f64>,
    basis: &[Vector3<f64>; 2],
) -> Normal {
    let tx = skew(t);
    let e = tx * r;
    let de = [
        tx * skew(&Vector3::x()) * r,
        tx * skew(&Vector3::y()) * r,
        tx * skew(&Vector3::z()) * r,
        skew(&basis[0]) * r,
        skew(&basis[1]) * r,
    ];
    let mut out = Normal {
        cost: 0.0,
        jtj: Matrix5::zeros(),
        jtr: Vector5::zeros(),
    };
    for (d, c) in points.iter() {
        let Epipolar {
            m_des,
            m_cur,
            a,
            b,
            s,
            g,
        } = Epipolar::new(&e, d, c);
        if !(g > 0.0) {
            // Both epipolar lines undefined (the point is at an epipole): no constraint.
            continue;
        }
        let inv = 1.0 / g.sqrt();
        let res = s * inv;
        out.cost += res * res;
        // d res / dE = (m m*^T - (s/g) (P a m*^T + m (P b)^T)) / sqrt(g), P = diag(1, 1, 0).
        let k = s / g;
        let p = Vector3::new(m_cur.x - k * a.x, m_cur.y - k * a.y, m_cur.z);
        let q = Vector3::new(k * b.x, k * b.y, 0.0);
        let grad = (p * m_des.transpose() - m_cur * q.transpose()) * inv;
        let jac = Vector5::from_fn(|j, _| grad.dot(&de[j]));
        out.jtj += jac * jac.transpose();
        out.jtr += jac * res;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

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
            let points = Points::new(&des[k..k + 1], &cur[k..k + 1]);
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
}
