//! The Gauss-Newton polish of HL's linear solution (step 3 of `hl.rs`): the sum over the
//! triples of the concurrency cubic det[l_j l_k l_l]^2 (Malis eq. 27), now with x = x(h) of
//! eq. 31 enforced and evaluated from the lines themselves.

use nalgebra::{Matrix2, Vector2, Vector3};

use super::cubic::concurrency_with_gradient;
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
    schedule.for_each(|j, k, l| {
        let (f, g) = concurrency_with_gradient(
            [&pts.cur[j], &pts.cur[k], &pts.cur[l]],
            [&pts.des[j], &pts.des[k], &pts.des[l]],
            h,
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
