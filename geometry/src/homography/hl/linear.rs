//! HL's linear stage on the framed points (Malis eq. 30-32): the null vector of the concurrency
//! system, h from it (eq. 32), and the epipole of the lines (eq. 16-17), by the path the gap
//! of the system allows (`hl.rs`, steps 2-3): the all-triples normal matrix of `hl/gram.rs`
//! where its gap is certified, the bounded rows' QR otherwise, then the polish where the gap
//! is small or the rows few (on exact data Gauss-Newton steps in O(N) instead).

use nalgebra::{Matrix3, Vector3};

use crate::error::{GeometryError, Result};
use crate::linalg::{NullSpace, RowSink};

use super::cubic::{diagonal_from_monomials, point_products, triple_row_with, MONOMIALS};
use super::frame::ReferenceFrame;
use super::triples::{choose3, TripleSchedule};
use super::{null_vector3, polish, FramedPoints, Solver, TripleSet};

/// Polish when the gap of the 7-column system (second smallest over largest singular value)
/// is below this: the rounding error of the linear solution, ~1e-16 / gap, could exceed 1e-12.
/// Also the gap the all-triples normal matrix must certify to be used (`hl/gram.rs`): its
/// error, ~1e-16 / gap^2, is then at most ~1e-8, which `polish::restore_rounding` removes.
pub(super) const POLISH_BELOW_GAP: f64 = 1e-4;

/// Polish when the system has fewer rows than this (4 per unknown): N = 8 and 9.
pub(super) const POLISH_BELOW_ROWS: usize = 28;

/// At or below this residual of eq. 30's null vector relative to the system (||C x|| /
/// ||C||_F) the data may be exact, and the polish is first tried without its pass over the
/// triples (`polish::restore_exact`, which decides). Measured (`hl_count .. near refs`,
/// N = 12, 8 scenes): exact data left 6e-17..1.2e-16 (the rounding of the rows), 1e-3 px of
/// noise 5e-12..4e-10, 0.05 px 9e-10..2e-8.
const EXACT_SYSTEM_RESIDUAL: f64 = 1e-12;

/// A homography of the reference plane (normalised coordinates) and the epipole in the
/// current image (unit norm), or why the lines determine none.
pub(super) type PlaneAndEpipole = Result<(Matrix3<f64>, Vector3<f64>)>;

/// What [`linear_hl`] found.
pub(super) struct LinearHl {
    /// The plane's homography and the epipole, or why the lines determine none.
    pub hl: PlaneAndEpipole,
    /// The gap of eq. 30 was certified (the Sampson refinement of `hl/refine.rs` runs only
    /// then).
    pub separated: bool,
    /// The certified all-triples answer, its rounding restored, has its epipolar residuals at
    /// rounding level (`polish::Restored::exact`): the data are exact and their parallax
    /// resolved (a certified gap, sigma_6 / sigma_1 > 1e-4, is far from zero parallax, where
    /// it vanishes as parallax^2), so neither the zero-parallax test nor the refinement can
    /// change the answer.
    pub exact: bool,
}

/// Eq. 30-32 by the bounded rows' QR (or the certified all-triples null vector `by_gram`,
/// whose rounding `polish::restore_rounding` removes on exact data), the polish where the gap
/// is small or the rows few. The outer error is the QR's (non-finite rows), the inner one the
/// lines' (no h, no common point).
#[inline(always)]
pub(super) fn linear_hl<const CAP: usize>(
    pts: &FramedPoints<CAP>,
    frame: &ReferenceFrame,
    by_gram: Option<nalgebra::SVector<f64, MONOMIALS>>,
    set: TripleSet,
    solver: Solver,
) -> Result<LinearHl> {
    let n = pts.len;
    // The triples' schedule, formed when the rows are (no Gram) or the polish needs it.
    let mut schedule = None;
    let new_schedule = || TripleSchedule::<CAP>::new(n, |j| pts.des_raw(j), set);
    // `exact`: the system's relative residual says the data may be exact.
    let (x, separated, rows, squared, exact) = match by_gram {
        Some(x) => (x, true, choose3(n), true, false),
        None => {
            let mut cubic = NullSpace::<MONOMIALS>::new();
            cubic_rows(pts, schedule.insert(new_schedule()), &mut cubic);
            let (x, separated, exact) = match solver {
                Solver::Fast => {
                    let (x, separated, residual) =
                        cubic.solve_separated_with_residual(POLISH_BELOW_GAP)?;
                    (x, separated, residual <= EXACT_SYSTEM_RESIDUAL)
                }
                Solver::Stable => {
                    let null = cubic.solve()?;
                    let separated = null.second > POLISH_BELOW_GAP * null.largest;
                    (null.vector, separated, false)
                }
            };
            (x, separated, cubic.rows(), false, exact)
        }
    };
    // Polish when rounding can matter (small gap: near zero parallax) or when few rows leave
    // the relaxed x far from any x(h) (N <= 9); otherwise the linear solution is the paper's.
    let polish = rows < POLISH_BELOW_ROWS || !separated;
    let mut restored_exact = false;
    let hl = diagonal_from_monomials(&x, solver).and_then(|h| {
        if polish && exact {
            // Exact data need no pass over the triples: their epipolar residuals have a common
            // zero that O(N) Gauss-Newton steps reach (`polish::restore_exact`).
            if let Some((h, e)) = frame_epipole(pts, &h, solver)
                .ok()
                .and_then(|e| polish::restore_exact(pts, &h, &e))
            {
                return Ok((frame.homography(&h), epipole_from_frame(frame, &e)?));
            }
        }
        let h = if polish {
            polish::polish(pts, schedule.get_or_insert_with(new_schedule), &h)
        } else {
            h
        };
        // The normal equations of `gram.rs` leave up to ~1e-8 of rounding in h, which matters
        // only on consistent (noise-free) data: restored there. Started first from the
        // epipole of two lines, kept when that reaches rounding level, which saves exact data
        // the least-squares epipole; otherwise (noise) the restoration is redone from that
        // epipole, as before, each attempt refused after its first point. Measured
        // (`hl_count N hl+decompose`, instructions per call, with the early refusal):
        // noise-free 21.3k -> 20.9k at N = 12, 35.9k -> 35.4k at 28, 82.2k -> 81.4k at 100;
        // 1 px noise 124.6k -> 124.1k, 171.5k -> 170.7k, 453.3k -> 448.0k.
        let from_two_lines = if squared {
            polish::two_line_epipole(pts, &h)
                .map(|e| polish::restore_rounding(pts, &h, &e))
                .filter(|restored| restored.exact)
        } else {
            None
        };
        let (h, e) = match from_two_lines {
            Some(restored) => {
                restored_exact = true;
                (restored.h, restored.e)
            }
            None => {
                let e = frame_epipole(pts, &h, solver)?;
                if squared {
                    let restored = polish::restore_rounding(pts, &h, &e);
                    restored_exact = restored.exact;
                    (restored.h, restored.e)
                } else {
                    (h, e)
                }
            }
        };
        Ok((frame.homography(&h), epipole_from_frame(frame, &e)?))
    });
    Ok(LinearHl {
        hl,
        separated,
        exact: restored_exact,
    })
}

/// (h, e) in the frame from the all-triples null vector x whose gap the normal matrix did not
/// certify, when the data are exact (`polish::restore_exact`); None otherwise, and the QR
/// answers. Near the goal x is far off (its error ~eps / gap^2 reaches 1e-2..1 in unit-line
/// residuals, `hl_count .. near`), but Gauss-Newton mostly converges from it all the same:
/// 6 of those 8 scenes at N = 12. (Kept out of line: it runs only near zero parallax, and
/// the generic path's code should not grow with it.)
#[inline(never)]
pub(super) fn exact_at_small_gap<const CAP: usize>(
    pts: &FramedPoints<CAP>,
    x: &nalgebra::SVector<f64, MONOMIALS>,
    solver: Solver,
) -> Option<(Vector3<f64>, Vector3<f64>)> {
    let h = diagonal_from_monomials(x, solver).ok()?;
    let e = frame_epipole(pts, &h, solver).ok()?;
    polish::restore_exact(pts, &h, &e)
}

/// The rows of C_h (eq. 30) over the scheduled triples.
fn cubic_rows<const CAP: usize>(
    pts: &FramedPoints<CAP>,
    schedule: &TripleSchedule<CAP>,
    sink: &mut NullSpace<MONOMIALS>,
) {
    let mut products = [[0.0; 6]; CAP];
    for (u, (p, m)) in products
        .iter_mut()
        .zip(pts.des.iter().zip(&pts.cur))
        .take(pts.len)
    {
        *u = point_products(p, m);
    }
    schedule.for_each(|j, k, l| {
        sink.push(triple_row_with(
            [&pts.cur[j], &pts.cur[k], &pts.cur[l]],
            [&pts.des[j], &pts.des[k], &pts.des[l]],
            [&products[j], &products[k], &products[l]],
        ));
    });
}

/// The epipole in the reference frame (unit norm): the common point of the lines
/// l_j = m~_j x D m~*_j (eq. 16-17), least squares over the unit lines.
pub(super) fn frame_epipole<const CAP: usize>(
    pts: &FramedPoints<CAP>,
    h: &Vector3<f64>,
    solver: Solver,
) -> Result<Vector3<f64>> {
    let d = Matrix3::from_diagonal(h);
    let (e, spectrum) = null_vector3(solver, |sink: &mut dyn RowSink<3>| {
        for j in 0..pts.len {
            let l = pts.cur[j].cross(&(d * pts.des[j]));
            let norm = l.norm();
            if norm > 0.0 {
                sink.push((l / norm).data.0[0]);
            }
        }
    })?;
    // A certified fast-path answer has its second eigenvalue far above this test's bound.
    if spectrum.is_some_and(|null| !(null.second > 1e-9 * null.largest)) {
        return Err(GeometryError::Degenerate {
            reason: "the epipolar lines do not meet at one point",
        });
    }
    Ok(e)
}

/// The epipole of the frame's [`frame_epipole`] in the current image (unit norm), mapped
/// back by M.
#[inline(always)]
pub(super) fn epipole_from_frame(frame: &ReferenceFrame, e: &Vector3<f64>) -> Result<Vector3<f64>> {
    let e = frame.current_from_frame(e);
    let norm = e.norm();
    if !(norm > 0.0 && norm.is_finite()) {
        return Err(GeometryError::Numerical {
            reason: "epipole has no direction",
        });
    }
    Ok(e / norm)
}
