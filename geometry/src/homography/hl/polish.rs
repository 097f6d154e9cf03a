//! The Gauss-Newton polish of HL's linear solution (step 3 of `hl.rs`): the sum over the
//! triples of the concurrency cubic det[l_j l_k l_l]^2 (Malis eq. 27), now with x = x(h) of
//! eq. 31 enforced and evaluated from the lines themselves.

use nalgebra::{Matrix2, Matrix4, Vector2, Vector3, Vector4};

use super::cubic::{concurrency_with_gradient, frame_line};
use super::triples::TripleSchedule;
use super::FramedPoints;

/// Sum over the triples of f(h)^2 and, with `basis`, the 2x2 Gauss-Newton normal equations
/// in the tangent plane of the unit sphere at h.
fn concurrency_cost<const CAP: usize>(
    pts: &FramedPoints<CAP>,
    schedule: &TripleSchedule<CAP>,
    h: &Vector3<f64>,
    basis: Option<&[Vector3<f64>; 2]>,
) -> (f64, Matrix2<f64>, Vector2<f64>) {
    let (mut cost, mut jtj, mut jtf) = (0.0, Matrix2::zeros(), Vector2::zeros());
    let mut lines = [Vector3::zeros(); CAP];
    for ((line, m), p) in lines.iter_mut().zip(&pts.cur).zip(&pts.des).take(pts.len) {
        *line = frame_line(m, p, h);
    }
    schedule.for_each(|j, k, l| {
        let (f, g) = concurrency_with_gradient(
            [&lines[j], &lines[k], &lines[l]],
            [&pts.cur[j], &pts.cur[k], &pts.cur[l]],
            [&pts.des[j], &pts.des[k], &pts.des[l]],
        );
        cost += f * f;
        if let Some([b1, b2]) = basis {
            let jt = Vector2::new(g.dot(b1), g.dot(b2));
            jtj += jt * jt.transpose();
            jtf += jt * f;
        }
    });
    (cost, jtj, jtf)
}

/// Gauss-Newton steps after the linear solution (3 passes over the triples in all).
const REFINE_STEPS: usize = 2;

/// Polishes the linear HL solution by Gauss-Newton steps on the same cost, the sum of
/// det[l_j l_k l_l]^2 over the triples, with the constraint x = x(h) of eq. 31 now enforced
/// (the linear step relaxes it to any x in R^7) and |h| = 1. Why: the linear system is formed
/// from O(1) monomial coefficients whose combination near the solution is O(parallax^2), so as
/// t -> 0 rounding alone costs ~1e-16 / parallax^2 (1e-7 at |t| = 0.7 mm); the cost evaluated
/// from the lines (`concurrency_with_gradient`) keeps full accuracy, and Gauss-Newton converges
/// quadratically from the linear solution (two steps reach rounding level). A step that does
/// not lower the cost is refused.
#[inline]
pub(super) fn polish<const CAP: usize>(
    pts: &FramedPoints<CAP>,
    schedule: &TripleSchedule<CAP>,
    h0: &Vector3<f64>,
) -> Vector3<f64> {
    let mut h = h0.normalize();
    let mut basis = tangent_basis(&h);
    let (mut cost, mut jtj, mut jtf) = concurrency_cost(pts, schedule, &h, Some(&basis));
    for step in 0..REFINE_STEPS {
        let Some(inv) = jtj.try_inverse() else { break };
        let delta = -(inv * jtf);
        let candidate = (h + basis[0] * delta.x + basis[1] * delta.y).normalize();
        let next_basis = tangent_basis(&candidate);
        let last = step + 1 == REFINE_STEPS;
        let (new_cost, new_jtj, new_jtf) = concurrency_cost(
            pts,
            schedule,
            &candidate,
            if last { None } else { Some(&next_basis) },
        );
        if !(new_cost < cost) {
            break;
        }
        (h, basis, cost, jtj, jtf) = (candidate, next_basis, new_cost, new_jtj, new_jtf);
    }
    h
}

/// Two unit vectors completing the unit vector h to an orthonormal basis.
pub(super) fn tangent_basis(h: &Vector3<f64>) -> [Vector3<f64>; 2] {
    let axis = if h.x.abs() <= h.y.abs() && h.x.abs() <= h.z.abs() {
        Vector3::x()
    } else if h.y.abs() <= h.z.abs() {
        Vector3::y()
    } else {
        Vector3::z()
    };
    let b1 = h.cross(&axis).normalize();
    [b1, h.cross(&b1)]
}

/// Below this RMS of the algebraic epipolar residuals e . l_j / |l_j| of HL's linear answer
/// (~1e-4 px at f = 800 px) the data are consistent to far below any image noise, and
/// [`restore_rounding`] brings h to rounding level; above it h is left as the linear
/// algorithm gave it.
const CONSISTENT_RMS: f64 = 1e-5;

/// A basis of the tangent plane of a unit vector ([`tangent_basis`]).
type Basis = [Vector3<f64>; 2];

/// Over the points, with r_j = e . l_j, l_j = m~_j x D m~*_j (the epipolar constraint of
/// Malis eq. 16-17 in the reference frame, bilinear in (h, e)): the sum of r_j^2, and of
/// r_j^2 / |l_j|^2 (the residuals of unit lines), with the 4 x 4 Gauss-Newton normal
/// equations in the tangent planes `bases` of h and e (d r / d h = p o (e x m),
/// d r / d e = l). None when the sum over unit lines exceeds `bound` (which every caller
/// refuses), known after the first point on noisy data (1 px is ~1e-3 in these coordinates,
/// the bounds ~1e-5 RMS): the pass is then left there. (Checked at every point, it cost the
/// exact path 0.1k instructions at N = 12 and 0.9k at N = 100, `hl_count`.)
/// [`unit_residuals`] is its copy without the Jacobian.
#[inline(always)]
fn epipolar_cost<const CAP: usize>(
    pts: &FramedPoints<CAP>,
    h: &Vector3<f64>,
    e: &Vector3<f64>,
    (bh, be): (&Basis, &Basis),
    bound: f64,
) -> Option<EpipolarCost> {
    let mut out = EpipolarCost {
        cost: 0.0,
        unit_cost: 0.0,
        jtj: Matrix4::zeros(),
        jtr: Vector4::zeros(),
    };
    for j in 0..pts.len {
        let (m, p) = (&pts.cur[j], &pts.des[j]);
        let l = m.cross(&p.component_mul(h));
        let r = e.dot(&l);
        out.cost += r * r;
        let norm_sq = l.norm_squared();
        if norm_sq > 0.0 {
            out.unit_cost += r * r / norm_sq;
        }
        if j == 0 && !(out.unit_cost <= bound) {
            return None;
        }
        let dh = p.component_mul(&e.cross(m));
        let jt = Vector4::new(dh.dot(&bh[0]), dh.dot(&bh[1]), l.dot(&be[0]), l.dot(&be[1]));
        out.jtj += jt * jt.transpose();
        out.jtr += jt * r;
    }
    (out.unit_cost <= bound).then_some(out)
}

/// What [`epipolar_cost`] sums.
struct EpipolarCost {
    cost: f64,
    unit_cost: f64,
    jtj: Matrix4<f64>,
    jtr: Vector4<f64>,
}

/// HL's linear h and the epipole e of its lines (reference frame, unit norm) with the
/// rounding of the squared normal equations removed, when the data are consistent
/// (noise-free up to [`CONSISTENT_RMS`]); unchanged otherwise. With whether the answer is
/// exact: its unit-line epipolar residuals at rounding level ([`EXACT_RMS`]), away from the
/// trivial roots of [`restore_exact`].
///
/// Why: the all-triples system is solved from its normal matrix (`hl/gram.rs`), whose null
/// vector carries ~eps sigma_1^2 / sigma_6^2 (up to 1e-8 at the certified gap sigma_6 /
/// sigma_1 > 1e-4) instead of the QR's eps sigma_1 / sigma_6: the epipolar residuals of
/// noise-free data were up to 3e-6 RMS (`hl/tests.rs`, seed 249322, N = 19), far below any
/// image noise (1 px is ~1e-3) but the whole error on exact data. The exact (h, e) is the
/// common zero of the residuals r_j(h, e) of [`epipolar_cost`], first order in their errors,
/// so one Gauss-Newton step from the linear answer converges quadratically (3e-6 RMS to
/// 3e-16), in O(N), where the concurrency polish above costs a pass over the triples. A step
/// that does not lower the cost is refused.
pub(super) fn restore_rounding<const CAP: usize>(
    pts: &FramedPoints<CAP>,
    h: &Vector3<f64>,
    e: &Vector3<f64>,
) -> Restored {
    let h = h.normalize();
    let unchanged = Restored {
        h,
        e: *e,
        exact: false,
        unit_cost: f64::INFINITY,
    };
    let bases = (tangent_basis(&h), tangent_basis(e));
    let bound = CONSISTENT_RMS * CONSISTENT_RMS * pts.len as f64;
    let Some(at) = epipolar_cost(pts, &h, e, (&bases.0, &bases.1), bound) else {
        return unchanged;
    };
    let Some(step) = at.jtj.cholesky().map(|c| -c.solve(&at.jtr)) else {
        return unchanged;
    };
    let h_next = (h + bases.0[0] * step[0] + bases.0[1] * step[1]).normalize();
    let e_next = (e + bases.1[0] * step[2] + bases.1[1] * step[3]).normalize();
    let (cost, unit_cost) = unit_residuals(pts, &h_next, &e_next);
    if !(cost < at.cost) {
        return unchanged;
    }
    Restored {
        h: h_next,
        e: e_next,
        exact: unit_cost <= EXACT_RMS * EXACT_RMS * pts.len as f64 && off_trivial_roots(&h_next),
        unit_cost,
    }
}

/// A start for [`restore_rounding`] cheaper than the least-squares epipole of
/// `linear::frame_epipole` (1.35k instructions at N = 12, `hl_count`): the meet of the
/// longest line l_a and the line at the largest angle to it; None when every line is zero or
/// parallel to l_a to within a sine of 1e-6. On exact data the lines meet at the epipole,
/// so this is as exact as h is (the Gauss-Newton step then corrects h and e together); on
/// noisy data its residuals fail [`CONSISTENT_RMS`] and the caller falls back.
pub(super) fn two_line_epipole<const CAP: usize>(
    pts: &FramedPoints<CAP>,
    h: &Vector3<f64>,
) -> Option<Vector3<f64>> {
    let lines = (0..pts.len).map(|j| frame_line(&pts.cur[j], &pts.des[j], h));
    let (mut longest, mut longest_sq) = (Vector3::zeros(), 0.0);
    for l in lines.clone() {
        let sq = l.norm_squared();
        if sq > longest_sq {
            (longest, longest_sq) = (l, sq);
        }
    }
    // The largest sin^2 = |l_a x l|^2 / (|l_a|^2 |l|^2), compared without a division.
    let (mut meet, mut meet_sq, mut other_sq) = (Vector3::zeros(), 0.0, 1.0);
    for l in lines {
        let (c, sq) = (longest.cross(&l), l.norm_squared());
        let c_sq = c.norm_squared();
        if c_sq * other_sq > meet_sq * sq {
            (meet, meet_sq, other_sq) = (c, c_sq, sq);
        }
    }
    (meet_sq > 1e-12 * longest_sq * other_sq).then(|| meet / meet_sq.sqrt())
}

/// What [`restore_rounding`] gives: (h, e) and whether they are exact to rounding.
#[derive(Debug, Clone, Copy)]
pub(super) struct Restored {
    pub h: Vector3<f64>,
    pub e: Vector3<f64>,
    pub exact: bool,
    /// The sum over the points of the squared unit-line residuals after the step (infinite
    /// when no step was taken or the step was refused).
    pub unit_cost: f64,
}

/// The sums of r_j^2 and of r_j^2 / |l_j|^2 of [`epipolar_cost`], without its Jacobian.
fn unit_residuals<const CAP: usize>(
    pts: &FramedPoints<CAP>,
    h: &Vector3<f64>,
    e: &Vector3<f64>,
) -> (f64, f64) {
    let (mut cost, mut unit_cost) = (0.0, 0.0);
    for j in 0..pts.len {
        let l = frame_line(&pts.cur[j], &pts.des[j], h);
        let r = e.dot(&l);
        cost += r * r;
        let norm_sq = l.norm_squared();
        if norm_sq > 0.0 {
            unit_cost += r * r / norm_sq;
        }
    }
    (cost, unit_cost)
}

/// Whether (h, e) (unit norm, reference frame) has its unit-line epipolar residuals at or
/// below `rms` and keeps away from the trivial roots ([`Restored::exact`] with `rms` for
/// [`EXACT_RMS`]).
pub(super) fn residuals_within<const CAP: usize>(
    pts: &FramedPoints<CAP>,
    h: &Vector3<f64>,
    e: &Vector3<f64>,
    rms: f64,
) -> bool {
    let (_, unit_cost) = unit_residuals(pts, h, e);
    unit_cost <= rms * rms * pts.len as f64 && off_trivial_roots(h)
}

/// Below this RMS of the unit-line epipolar residuals the data are exact to rounding for
/// [`restore_exact`] and [`restore_rounding`] (~1e-7 px at f = 800 px: far below any image
/// noise, and above the rounding of the residuals, ~1e-16 / parallax, for a parallax above
/// `RESIDUAL_FLOOR` of `hl.rs`, where one homography is taken anyway).
const EXACT_RMS: f64 = 1e-10;

/// [`restore_exact`] starts only from a unit-line RMS below this: the residuals of unit lines
/// are relative to the parallax, and near the goal the QR's null vector, whose error is
/// ~eps / gap with gap ~ parallax^2, leaves them large (1e-5 at 0.7 mm, 0.1 deg, 1 m away,
/// `hl/tests.rs`), the normal matrix's (~eps / gap^2) larger still, though Gauss-Newton
/// converges from most of them. Measured on the near-goal scenes of `hl_count` (N = 12, 28,
/// 100): from the normal matrix, exact data started at 2e-8..0.29 (those at 0.18 at N = 12 did
/// not converge), 0.05 px of noise at 0.18..0.54 (every one refused after its first step).
const EXACT_START_RMS: f64 = 0.15;

/// Each step of [`restore_exact`] must divide the unit-line RMS by at least this: exact data
/// converge quadratically (2e-3 -> 2e-6 -> 2e-12 from the normal matrix's start), noisy data
/// stall at their noise, and are refused after a step or two.
const EXACT_CONVERGENCE: f64 = 10.0;

/// [`restore_exact`] refuses an answer with |h_u h_v h_w| (|h| = 1) at or below this: the
/// trivial roots h = e_a of its residuals (see there).
const TRIVIAL_ROOT_DET: f64 = 1e-6;

/// det D = h_u h_v h_w of a unit h is above [`TRIVIAL_ROOT_DET`] (false for NaN).
fn off_trivial_roots(h: &Vector3<f64>) -> bool {
    (h.x * h.y * h.z).abs() > TRIVIAL_ROOT_DET
}

/// Gauss-Newton steps [`restore_exact`] takes at most (three reached rounding level from
/// every start of the near-goal scenes that converged).
const EXACT_STEPS: usize = 5;

/// (h, e) of exact data from HL's linear answer where the polish would run (eq. 30's gap
/// below 1e-4, near zero parallax: the servo's last cycles; or N = 8-9), by Gauss-Newton
/// steps on the residuals of [`epipolar_cost`]; None unless they reach [`EXACT_RMS`]. Why:
/// the polish takes passes over the triples (until 2026-12-24 it answered there: noise-free
/// N = 12 near the goal, 80k instructions per HL + decomposition, `hl_count 12 hl+decompose
/// .. near refs`); exact data have a common zero of these residuals, which the steps reach
/// in O(N) each. Noisy data have none: they are refused and keep the polish (their answers
/// unchanged).
pub(super) fn restore_exact<const CAP: usize>(
    pts: &FramedPoints<CAP>,
    h: &Vector3<f64>,
    e: &Vector3<f64>,
) -> Option<(Vector3<f64>, Vector3<f64>)> {
    let n = pts.len as f64;
    let (mut h, mut e) = (h.normalize(), *e);
    let mut bases = (tangent_basis(&h), tangent_basis(&e));
    let start_bound = EXACT_START_RMS * EXACT_START_RMS * n;
    let mut at = epipolar_cost(pts, &h, &e, (&bases.0, &bases.1), start_bound)?;
    // A root with h = e_a (and e = e_a) is exact for every data set: D m~* is then e_a for
    // every point and all lines meet there (x(h) = 0, which eq. 30 excludes by |x| = 1). A
    // start far off can converge to it (seed 282582 of `hl/tests.rs`, N = 28 from the normal
    // matrix's start: h -> (1, 4e-16, 4e-16)), so it is refused: the true h is a homography's,
    // det D = h_u h_v h_w well away from 0 (~0.19 near the goal, where H ~ I).
    let accepted = |at: &EpipolarCost, h: &Vector3<f64>| {
        at.unit_cost <= EXACT_RMS * EXACT_RMS * n && off_trivial_roots(h)
    };
    for _ in 0..EXACT_STEPS {
        if accepted(&at, &h) {
            return Some((h, e));
        }
        let step = at.jtj.cholesky().map(|c| -c.solve(&at.jtr))?;
        let h_next = (h + bases.0[0] * step[0] + bases.0[1] * step[1]).normalize();
        let e_next = (e + bases.1[0] * step[2] + bases.1[1] * step[3]).normalize();
        if !off_trivial_roots(&h_next) {
            return None;
        }
        let next_bases = (tangent_basis(&h_next), tangent_basis(&e_next));
        let next_bases_ref = (&next_bases.0, &next_bases.1);
        let next = epipolar_cost(pts, &h_next, &e_next, next_bases_ref, f64::INFINITY)?;
        let converging = EXACT_CONVERGENCE * EXACT_CONVERGENCE;
        if !(next.cost < at.cost && next.unit_cost * converging <= at.unit_cost) {
            return None;
        }
        (h, e, bases, at) = (h_next, e_next, next_bases, next);
    }
    accepted(&at, &h).then_some((h, e))
}
