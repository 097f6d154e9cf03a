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
//! 0. Nothing to refine when the linear answer's own F = [e]x H fits to rounding (noise-free
//!    images): the linear answer is exact, and HL costs what the paper's does.
//! 1. Starts: the Faugeras-Lustman candidates (R, t/|t|) of HL's H (`decompose`) with the
//!    reference points in front (usually two), and the two rotations of F = [e]x H read as an
//!    essential matrix (a twisted pair, [`essential_starts`]), each with t re-solved.
//! 2. Levenberg-Marquardt on 5 dof (R <- exp([w]x) R on SO(3), t on the unit sphere) of the
//!    sum of the Sampson errors of E = [t]x R (Hartley-Zisserman eq. 11.9, the first-order
//!    geometric distance of a correspondence to the epipolar constraint m^T E m* = 0,
//!    Malis eq. 19) over all points, in normalised coordinates, with t re-solved for each new
//!    R (variable projection, [`best_translation`]). A step is taken only when it lowers the
//!    cost, and none below [`RESIDUAL_FLOOR`], so noise-free data stay exact. Every start runs
//!    [`TOURNAMENT_ITERATIONS`], then the lowest goes on alone; [`untwist`] puts the winner's
//!    points in front of the cameras.
//! 3. The three reference points triangulated with the refined (R, t), their plane n*, d*, and
//!    H_e = R + t n*^T / d* (Malis eq. 36, `el::reference_plane_homography`); the epipole is
//!    the refined t. With a reference point behind a camera there is no plane, only the
//!    refined cost, which `hl.rs` still uses to decide about zero parallax.

use nalgebra::{Matrix3, SMatrix, SVector, Vector2, Vector3};

use crate::decompose::decompose;
use crate::fundamental::sampson_error;
use crate::homography::el::{reference_plane_homography, triangulate};
use crate::linalg::svd3;
use crate::so3::{exp, skew};

use super::tangent_basis;

type Matrix5 = SMatrix<f64, 5, 5>;
type Vector5 = SVector<f64, 5>;

/// Levenberg-Marquardt iterations at most per start (each two passes over the points). With
/// the variable projection 5 give the medians of 10 on `viservo compare-estimators` (pure
/// translation N = 28: 1.39 vs 1.37 deg); without it 10 were not enough (3.9 deg).
const MAX_ITERATIONS: usize = 5;

/// Iterations of every start before the lowest goes on alone.
const TOURNAMENT_ITERATIONS: usize = 2;

/// Stop when a step lowers the cost by less than this fraction of it.
const CONVERGED: f64 = 1e-6;

/// Nothing to refine below this RMS Sampson error (normalised units, ~1e-7 px at f = 800 px):
/// the data are noise-free to rounding, the linear answer is already exact.
const RESIDUAL_FLOOR: f64 = 1e-10;

/// Initial damping, relative to the diagonal of J^T J (Marquardt's scaling).
const DAMPING: f64 = 1e-6;

/// What the refinement found: the Sampson cost of the refined E over all N points
/// (normalised units^2, for the zero-parallax decision of `hl.rs`) and, when the three
/// reference points are in front of both cameras under the refined motion, the homography of
/// their plane and the epipole (the unit translation).
#[derive(Debug, Clone, Copy)]
pub(super) struct Refined {
    pub cost: f64,
    pub plane: Option<(Matrix3<f64>, Vector3<f64>)>,
}

/// The refined homography of the plane of `refs` and the epipole (unit t), or None when the
/// refinement cannot run (no decomposition candidate in front, a reference point without
/// parallax) or does not explain the images better than the linear answer: the caller then
/// keeps the linear HL answer.
pub(super) fn refine(
    h: &Matrix3<f64>,
    epipole: &Vector3<f64>,
    desired: &[Vector2<f64>],
    current: &[Vector2<f64>],
    refs: [usize; 3],
) -> Option<Refined> {
    // The linear answer's own epipolar geometry F = [e]x H (Malis eq. 16-17): on noise-free
    // images it fits to rounding and there is nothing to refine (this also skips the
    // decomposition and the Jacobian passes, a quarter of HL's cost at N = 12, and the copy
    // of the points).
    let f_linear = skew(epipole) * h;
    let stride = refine_stride(desired.len());
    let linear_cost = sampson_of_slices(desired, current, stride, &f_linear);
    let used = desired.len().div_ceil(stride);
    if !(linear_cost > RESIDUAL_FLOOR * RESIDUAL_FLOOR * used as f64) {
        return None;
    }
    let points = Points::new(desired, current);
    let ref_des = refs.map(|i| desired[i]);
    let ref_cur = refs.map(|i| current[i]);
    let dec = decompose(h, &ref_des, &ref_cur, None).ok()?;
    // Every candidate with the reference points in front is a start: the one along HL's
    // epipole is not reliably the right one (under pure translation the epipole is far outside
    // the image and poorly determined), and from the wrong one Levenberg-Marquardt stops in a
    // local minimum ~15 deg away (measured in 40% of the samples at N = 28).
    let mut starts = [None; 6];
    let mut count = 0;
    for i in (0..dec.count).filter(|&i| dec.in_front[i]) {
        let pose = &dec.candidates[i];
        let norm = pose.t_over_d.norm();
        if norm > 0.0 {
            starts[count] = Some(State::new(&points, pose.rotation, pose.t_over_d / norm));
            count += 1;
        }
    }
    // One more start from the linear answer's F = [e]x H read as an essential matrix (its
    // nearest motion), which depends on the epipole and on all points, not only on the plane
    // of the reference points: under pure translation it cut the rotation error's mean
    // absolute deviation at N = 28 from 1.13 to 0.89 deg (`viservo compare-estimators`).
    for state in essential_starts(&points, &f_linear).into_iter().flatten() {
        starts[count] = Some(state);
        count += 1;
    }
    let starts = &mut starts[..count];
    starts.sort_unstable_by(|a, b| cost_of(a).total_cmp(&cost_of(b)));
    if !(cost_of(&starts[0]) > points.floor()) {
        return None; // noise-free to rounding (unreachable after the check on F above)
    }
    // A tournament: a few iterations from every start, then the lowest goes on alone (running
    // every start to the end cost ~2x, for the same answer in `viservo compare-estimators`).
    let mut best: Option<Search> = None;
    for start in starts.iter().flatten() {
        let search = Search::new(*start).run(&points, TOURNAMENT_ITERATIONS);
        if best.is_none_or(|b| search.state.cost < b.state.cost) {
            best = Some(search);
        }
    }
    let best = best?
        .run(&points, MAX_ITERATIONS - TOURNAMENT_ITERATIONS)
        .state;
    // The refined motion must explain the images about as well as the linear HL's own
    // epipolar geometry F = [e]x H (Malis eq. 16-17), which is projective: exact on noise-free
    // images read with wrong intrinsics, where no Euclidean E = [t]x R fits and the
    // refinement would spoil HL's independence of the calibration
    // (`control/tests/planner_mezouar.rs`). Costs per residual degree of freedom (a
    // fundamental matrix has 7, (R, t/|t|) 5), compared by the F-test of equal variances at
    // 95%: F(n - 5, n - 7) is 237 at N = 8, where F's one residual degree of freedom says
    // little, and 2.0 at N = 30. Measured (`viservo compare-estimators --seed 1..6`) against
    // the plain ratio test it replaced: 430 HL figures (median, mean absolute deviation, max)
    // better by more than 10%, 55 worse by more than 2%; generic N = 8 6.10 -> 4.14 deg,
    // pure translation N = 9 14.15 -> 9.61 deg (seed 1). (On 2026-12-19 this test made the
    // noisy 9-point 2.5D loop of `control/tests/sim_scenarios.rs` stop near the goal and
    // spoiled the self-calibration of `planner_tracking.rs`; with the untwisted plane and
    // `HomographyOptions::calibrated` both pass.)
    let n = points.len() as f64;
    let bound = super::zero_parallax::f_quantile_95(n - 5.0, n - 7.0);
    if !(best.cost / (n - 5.0) <= bound * linear_cost / (n - 7.0)) {
        return None;
    }
    let (r, t) = untwist(&points, &best);
    let cost = if points.stride == 1 {
        best.cost
    } else {
        sampson_of_slices(desired, current, 1, &(skew(&t) * r))
    };
    // The plane is rebuilt from the three reference points: each must be in front of both
    // cameras under the refined motion, or the plane (and H) is noise (near the goal, where
    // the parallax is of the size of the noise, `control/tests/sim_scenarios.rs`).
    let in_front = |&i: &usize| matches!(triangulate(&r, &t, &desired[i], &current[i]), Some((zd, zc)) if zd > 0.0 && zc > 0.0);
    let plane = refs
        .iter()
        .all(in_front)
        .then(|| reference_plane_homography(&r, &t, desired, current, refs).ok())
        .flatten()
        .map(|h| (h, t));
    Some(Refined { cost, plane })
}

/// Two starts from F taken as an essential matrix (Hartley-Zisserman Result 9.19:
/// R = U W V^T and U W^T V^T from F = U S V^T), t re-solved for each R ([`best_translation`]).
/// The two rotations are a twisted pair (R' = R_t(pi) R, E' = -E): both are kept because
/// Levenberg-Marquardt from the twisted one explores the mirror image of the same cost,
/// i.e. is a second start; [`untwist`] puts the winner in front of the cameras.
fn essential_starts(points: &Points, f: &Matrix3<f64>) -> [Option<State>; 2] {
    let Ok(svd) = svd3(f) else {
        return [None; 2];
    };
    let (mut u, mut v) = (svd.u, svd.v);
    if u.determinant() < 0.0 {
        u = -u;
    }
    if v.determinant() < 0.0 {
        v = -v;
    }
    let w = Matrix3::new(0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0);
    let u3: Vector3<f64> = u.column(2).into_owned();
    [u * w * v.transpose(), u * w.transpose() * v.transpose()].map(|r| {
        let t = best_translation(points, &r, &u3);
        Some(State::new(points, r, t))
    })
}

/// The motion of `state` or its twisted pair (R_t(pi) R, the same E up to sign), whichever
/// puts more points in front of both cameras; the sign of t is free (E is homogeneous and
/// `reference_plane_homography` gives the same H for t and -t).
fn untwist(points: &Points, state: &State) -> (Matrix3<f64>, Vector3<f64>) {
    let t = state.t;
    // R_t(pi) = 2 t t^T - I for unit t.
    let twisted = (t * t.transpose() * 2.0 - Matrix3::identity()) * state.r;
    let mut best = (0, state.r, t);
    for r in [state.r, twisted] {
        for t in [t, -t] {
            let in_front = points
                .iter_raw()
                .filter(|(d, c)| {
                    matches!(triangulate(&r, &t, d, c), Some((zd, zc)) if zd > 0.0 && zc > 0.0)
                })
                .count();
            if in_front > best.0 {
                best = (in_front, r, t);
            }
        }
    }
    (best.1, best.2)
}

fn cost_of(state: &Option<State>) -> f64 {
    state.map_or(f64::INFINITY, |s| s.cost)
}

/// The points the refinement runs on: every point up to [`MAX_REFINE_POINTS`], an evenly
/// strided subset beyond (the cost is linear in N; at N = 100 all points would double HL's),
/// copied once as homogeneous vectors m = (x, y, 1): the ~40 passes of Levenberg-Marquardt
/// then run over two contiguous arrays (a strided zip of the slices cost ~15k of the ~150k
/// instructions of HL at N = 12 under 1 px noise, `hl_count`).
struct Points<'a> {
    desired: &'a [Vector2<f64>],
    current: &'a [Vector2<f64>],
    stride: usize,
    des: [Vector3<f64>; MAX_REFINE_POINTS],
    cur: [Vector3<f64>; MAX_REFINE_POINTS],
    len: usize,
}

/// Beyond this many points the refinement uses a strided subset of about this size.
const MAX_REFINE_POINTS: usize = 40;

fn homogeneous(p: &Vector2<f64>) -> Vector3<f64> {
    Vector3::new(p.x, p.y, 1.0)
}

/// Every `stride`-th point: all up to [`MAX_REFINE_POINTS`], about that many beyond.
fn refine_stride(n: usize) -> usize {
    n.div_ceil(MAX_REFINE_POINTS).max(1)
}

/// [`sampson_cost`] of every `stride`-th point of the slices, without copying them.
fn sampson_of_slices(
    desired: &[Vector2<f64>],
    current: &[Vector2<f64>],
    stride: usize,
    f: &Matrix3<f64>,
) -> f64 {
    let mut cost = 0.0;
    for (d, c) in desired.iter().zip(current).step_by(stride) {
        cost += sampson_error(f, &homogeneous(d), &homogeneous(c));
    }
    cost
}

impl<'a> Points<'a> {
    fn new(desired: &'a [Vector2<f64>], current: &'a [Vector2<f64>]) -> Self {
        let stride = refine_stride(desired.len());
        let mut points = Self {
            desired,
            current,
            stride,
            des: [Vector3::zeros(); MAX_REFINE_POINTS],
            cur: [Vector3::zeros(); MAX_REFINE_POINTS],
            len: 0,
        };
        let strided = desired.iter().zip(current).step_by(stride);
        for (k, (d, c)) in strided.take(MAX_REFINE_POINTS).enumerate() {
            points.des[k] = homogeneous(d);
            points.cur[k] = homogeneous(c);
            points.len = k + 1;
        }
        points
    }

    /// The refinement's points (m*, m), homogeneous.
    fn iter(&self) -> impl Iterator<Item = (&Vector3<f64>, &Vector3<f64>)> {
        self.des[..self.len].iter().zip(&self.cur[..self.len])
    }

    /// The same points as given (for the triangulation of [`untwist`]).
    fn iter_raw(&self) -> impl Iterator<Item = (&'a Vector2<f64>, &'a Vector2<f64>)> {
        self.desired.iter().zip(self.current).step_by(self.stride)
    }

    /// How many points the refinement uses.
    fn len(&self) -> usize {
        self.len
    }

    /// The cost below which there is nothing to refine ([`RESIDUAL_FLOOR`] per point).
    fn floor(&self) -> f64 {
        RESIDUAL_FLOOR * RESIDUAL_FLOOR * self.len() as f64
    }
}

/// A point of the Levenberg-Marquardt iteration: the motion, its Sampson cost and, once a
/// step is to be taken from it, the normal equations in the tangent basis of t. They are
/// formed lazily ([`State::normal_equations`]): the Jacobian pass costs about twice a pass of
/// the cost alone, and the last point of every search, a tournament loser's included, takes
/// no step (11.9 of these passes per estimate at N = 12 under 1 px noise, 4.6 of them never
/// used).
#[derive(Clone, Copy)]
struct State {
    r: Matrix3<f64>,
    t: Vector3<f64>,
    cost: f64,
    normal: Option<([Vector3<f64>; 2], Normal)>,
}

impl State {
    /// A start: its cost and normal equations (every start takes a step in the tournament).
    fn new(points: &Points, r: Matrix3<f64>, t: Vector3<f64>) -> Self {
        let mut state = Self::trial(r, t, f64::NAN);
        state.cost = state.normal_equations(points).1.cost;
        state
    }

    /// A point whose cost [`sampson_cost`] gave; its normal equations are formed when needed.
    fn trial(r: Matrix3<f64>, t: Vector3<f64>, cost: f64) -> Self {
        Self {
            r,
            t,
            cost,
            normal: None,
        }
    }

    /// The tangent basis of t and the normal equations there, formed at the first call.
    fn normal_equations(&mut self, points: &Points) -> ([Vector3<f64>; 2], Normal) {
        *self.normal.get_or_insert_with(|| {
            let basis = tangent_basis(&self.t);
            (
                basis,
                sampson_normal_equations(points, &self.r, &self.t, &basis),
            )
        })
    }
}

/// Sum of the Sampson errors and the Gauss-Newton normal equations (J^T J, J^T r).
#[derive(Clone, Copy)]
struct Normal {
    cost: f64,
    jtj: Matrix5,
    jtr: Vector5,
}

/// Step 2: Levenberg-Marquardt on the Sampson cost (|t| = 1), resumable (the tournament of
/// `refine`). After each step t is re-solved for the new R ([`best_translation`]); a trial
/// point is judged by its cost alone, and its Jacobian formed only when it is taken.
#[derive(Clone, Copy)]
struct Search {
    state: State,
    lambda: f64,
    done: bool,
}

impl Search {
    fn new(state: State) -> Self {
        Self {
            state,
            lambda: DAMPING,
            done: false,
        }
    }

    fn run(mut self, points: &Points, iterations: usize) -> Self {
        let floor = points.floor();
        for _ in 0..iterations {
            if self.done || !(self.state.cost > floor) {
                self.done = true;
                break;
            }
            let (basis, normal) = self.state.normal_equations(points);
            let mut a = normal.jtj;
            for i in 0..5 {
                a[(i, i)] *= 1.0 + self.lambda;
            }
            let Some(chol) = a.cholesky() else {
                self.done = true;
                break;
            };
            let delta = -chol.solve(&normal.jtr);
            let state = &self.state;
            let r = exp(&Vector3::new(delta[0], delta[1], delta[2])) * state.r;
            let t = (state.t + basis[0] * delta[3] + basis[1] * delta[4]).normalize();
            let t = best_translation(points, &r, &t);
            let cost = sampson_cost(points, &(skew(&t) * r));
            if cost < state.cost {
                self.done = state.cost - cost <= CONVERGED * state.cost;
                self.state = State::trial(r, t, cost);
                self.lambda = (self.lambda * 0.1).max(DAMPING);
            } else {
                self.lambda *= 100.0;
            }
        }
        self
    }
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
/// (Hartley-Zisserman eq. 11.9), rounded as [`sampson_normal_equations`] rounds it: a trial
/// point's cost is compared with costs that pass gave.
fn sampson_cost(points: &Points, f: &Matrix3<f64>) -> f64 {
    let mut cost = 0.0;
    for (d, c) in points.iter() {
        let Epipolar { s, g, .. } = Epipolar::new(f, d, c);
        if g > 0.0 {
            let res = s * (1.0 / g.sqrt());
            cost += res * res;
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
    fn new(f: &Matrix3<f64>, m_des: &Vector3<f64>, m_cur: &Vector3<f64>) -> Self {
        let (m_des, m_cur) = (*m_des, *m_cur);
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
    let e = skew(t) * r;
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
        // d res / dE = G = (p m*^T - m q^T) / sqrt(g), p = m - (s/g) P a, q = (s/g) P b,
        // P = diag(1, 1, 0); d res = G : dE. With u = R m* and w = R q, by the triple
        // product: for dE = [t]x [e_j]x R (R <- exp([w]x) R), G : dE = e_j . (u x (p x t)
        // - w x (m x t)) / sqrt(g); for dE = [b]x R (t <- t + b), G : dE = b . (u x p - w x m)
        // / sqrt(g). (Half the flops of forming G and five 3x3 products.)
        let k = s / g;
        let p = Vector3::new(m_cur.x - k * a.x, m_cur.y - k * a.y, m_cur.z);
        let q = Vector3::new(k * b.x, k * b.y, 0.0);
        let (u, w) = (r * m_des, r * q);
        let rot = (u.cross(&p.cross(t)) - w.cross(&m_cur.cross(t))) * inv;
        let trans = (u.cross(&p) - w.cross(&m_cur)) * inv;
        let jac = Vector5::new(
            rot.x,
            rot.y,
            rot.z,
            basis[0].dot(&trans),
            basis[1].dot(&trans),
        );
        // J^T J is symmetric: the upper triangle, mirrored once after the loop.
        for i in 0..5 {
            for j in i..5 {
                out.jtj[(i, j)] += jac[i] * jac[j];
            }
        }
        out.jtr += jac * res;
    }
    for i in 0..5 {
        for j in 0..i {
            out.jtj[(i, j)] = out.jtj[(j, i)];
        }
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
