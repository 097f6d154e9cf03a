//! Malis HL: the homography of the plane of three reference points, estimated linearly from
//! the concurrency of the epipolar lines without estimating the epipole (Malis Sec. 2.2.5,
//! eq. 26-32, Appendix A).
//!
//! Steps (normalised coordinates in, Euclidean homography out):
//! 1. Three reference points (given, or the largest triangle, Sec. 6.1) define the frame
//!    M, M* in which the homography of their plane is diagonal (eq. 21-23, `hl/frame.rs`).
//! 2. Each triple of epipolar lines l_j = m~_j x D m~*_j meets at the epipole, a cubic in
//!    h = diag(D) with seven monomials (eq. 27, 30-31, `hl/cubic.rs`). From N = 10 on, the
//!    system of every triple, as printed, is solved from its 7 x 7 normal matrix, which
//!    `hl/gram.rs` forms in O(N) without forming a row (interpolation of the cubics at seven
//!    points and Cauchy-Binet: the sum over all triples of products of 3 x 3 minors is one
//!    3 x 3 determinant). Its null vector x gives h by eq. 32 (corrected). Squaring the
//!    system costs accuracy (the singular values of C are graded, ~1, 1e-1..1e-2,
//!    1e-3..1e-4, 0 on generic scenes, so the null vector carries up to ~1e-8 instead of
//!    ~1e-12): the normal matrix is used only when its gap sigma_6 / sigma_1 is certified
//!    above 1e-4, and on consistent (noise-free) data one Gauss-Newton step on the epipolar
//!    constraints restores rounding level (`polish::restore_rounding`). Otherwise, and at
//!    N = 8-9, the rows of a bounded set of triples (`hl/triples.rs`, O(N)) are folded into a
//!    7-column QR (`linalg::NullSpace`), as until 2026-12-24. Measured (`viservo
//!    compare-estimators --seed 1..6`, N = 10..30): the refined HL's rotation medians by a
//!    geometric mean factor of ~0.999, the linear HL's ~0.98 (all triples, not a bounded set).
//!    The 3-column systems (the zero-parallax fit of step 4, eq. 32, the epipole) go through
//!    the normal equations and a trig-free 3x3 eigen-solve when their gap is certified large
//!    enough for that to be exact to ~1e-12 (`linalg::NormalEquations`), the QR otherwise;
//!    `tests.rs` checks that both paths give the same H.
//!    When that restored answer is exact (unit-line epipolar residuals at 1e-10 RMS, away
//!    from the trivial roots), it is returned as it is: the zero-parallax test of step 4
//!    (a certified gap is far from zero parallax) and the refinement of step 5 (whose first
//!    check finds nothing to refine) are skipped, with the same answer.
//!    Before all this, exact data are answered by the linear form of the same constraints
//!    (`hl/exact.rs`): e~ . l_j(h) = 0 is linear in the six products e_a h_b of eq. 25,
//!    whose 6 x 6 normal matrix takes 21 products per point; its null vector, the gap
//!    certified (above 1e-5: it shrinks as the parallax, eq. 30's as its square) and HL's
//!    residuals at rounding level, is the exact solution of eq. 30 as well. Noisy data fail
//!    those tests (most of them a residual screen after one inverse-iteration step) and go
//!    on as above, their answers unchanged (`viservo compare-estimators --seed 1..6`, both
//!    size sets: byte-identical CSVs).
//!    Measured (`hl_count`, noise-free, HL + decomposition, since 2026-12-25): N = 8 / 12 /
//!    28 / 100 21.5k / 21.1k / 35.8k / 82.8k -> 11.9k / 14.7k / 25.5k / 64.7k instructions,
//!    near the goal at N = 12 / 28 / 100 38.5k / 60.5k / 142.6k -> 17.5k / 32.2k / 81.8k;
//!    the price, where it fails: 1 px of noise 124.5k -> 126.8k, zero parallax +1.5k.
//! 3. Small parallax (t -> 0, e.g. |t| < 1 mm). The linear system combines O(1) monomial
//!    coefficients into a value O(parallax^2), so rounding alone costs ~1e-16 / parallax^2
//!    (1e-7 at |t| = 0.7 mm). When the gap of the system says so (sigma_6 / sigma_1 not
//!    certified above 1e-4 by `NullSpace::solve_separated`), two Gauss-Newton steps on the
//!    same cost, evaluated from the lines themselves with x = x(h) enforced (`hl/polish.rs`),
//!    bring h back to rounding level. They are also taken when there are fewer than 28 rows,
//!    because under noise the relaxation is then poor: at N = 8 (10 triples, 7 unknowns)
//!    the relaxed linear x is far from any x(h) and the polish cuts the median rotation error
//!    of the generic case of `viservo compare-estimators` from 51 to 12 deg. Exact data need
//!    neither the QR nor the polish there (`hl/linear.rs`, since 2026-12-24): the epipolar
//!    residuals e . l_j(h) have a common zero, which Gauss-Newton steps on (h, e) reach in
//!    O(N) each (`polish::restore_exact`), started from the all-triples null vector even
//!    where its gap is not certified, else from the QR's when that system's residual says the
//!    data may be exact; the answer is accepted only at rounding level (1e-10 RMS over unit
//!    lines, ~1e-7 px) and away from the trivial roots h = e_a that every data set has.
//!    Measured (`hl_count .. near`, noise-free, the displacement / 100): HL + decomposition at
//!    N = 12 / 28 / 100 79.9k / 214.8k / 309.1k -> 39.8k / 61.9k / 146.7k instructions, at
//!    N = 8 (generic) 28.0k -> 22.4k; noisy data keep the polish, their answers unchanged
//!    (`viservo compare-estimators --seed 1..6`: every figure identical).
//! 4. Zero parallax. With t = 0, or every point on the reference plane, all lines vanish at
//!    the true h and the cubic system is degenerate (its null space is 6-dimensional: any
//!    epipole is consistent), so eq. 30 alone cannot give h; near it (t -> 0) it loses
//!    accuracy. Detect and fall back: the same frame also gives the 3-unknown linear fit of
//!    the zero-parallax model m~_j x D m~*_j = 0 (a DLT constrained to the reference points).
//!    When a nested F-test (`hl/zero_parallax.rs`) finds its transfer residual no worse than
//!    the epipolar residual of the HL solution (exactly zero on noise-free planar or
//!    pure-rotation data), the data are explained by one homography and the Hartley-normalised
//!    DLT of all points is returned instead (exact for planar targets and pure rotations,
//!    where every plane induces H = R); Torr's GRIC then chooses between that H and the best
//!    pure rotation (H = R exactly), which under noise is far more accurate than decomposing a
//!    noisy H ~ R. This is a detect-and-fall-back, not a reformulation; the epipole is then
//!    reported as undetermined. Without the noise, and where neither `hl/exact.rs` answered
//!    nor the all-triples gap of step 2 is certified, that fit comes before HL's linear
//!    stage, and one that fits to rounding (RMS transfer residual below 1e-6) answers alone,
//!    as the F-test's own first test would after it (since 2026-12-25: noise-free pure
//!    rotation at N = 12, 92k -> 34k instructions per HL + decomposition, `hl_count`). When
//!    the caller gives the image noise, a chi-square test of
//!    the all-points DLT's residual against it decides instead of the F-tests below, at every
//!    N (`zero_parallax::one_homography_fits`); without it, at N <= 9 the F-test cannot decide.
//!    The F-test sees HL's linear residuals, in which the noise of the three reference points
//!    inflates the epipolar one: when it keeps one homography, or finds a parallax within 3x
//!    of its 95% point, the refined motion of step 5 gets a second opinion, a nested F-test
//!    of its Sampson cost over all points against the all-points DLT's geometric residual
//!    (`zero_parallax::epipolar_fits_better`). Measured (`viservo compare-estimators`, 6
//!    targets): under pure translation the first test alone took 23% of the samples at
//!    N = 10 for zero parallax (88% with one target), and under pure rotation 14% at N = 20
//!    for a parallax; with the second opinion the rotation tails (mean absolute deviation and
//!    maximum) went from better than EL and VP at 4-16 of 23 N to 19-23 of 23.
//!
//! 5. Refinement (`hl/refine.rs`), where eq. 30 resolved the parallax (an epipole, no
//!    small-gap polish): HL's H is decomposed; from each candidate with the reference points
//!    in front, and from the motion nearest F = [e]x H, Levenberg-Marquardt on (R, t/|t|)
//!    minimises the Sampson error of E = [t]x R
//!    (Hartley-Zisserman eq. 11.9) over all points, with t re-solved for each R (variable
//!    projection); the lowest cost wins (told the plane's normal, the lowest whose plane
//!    agrees with it, `refine.rs` step 4), the three reference points are triangulated with it
//!    and H_e = R + t n*^T / d* (eq. 36) is rebuilt, the epipole being the refined t. Steps
//!    are taken only when they lower the cost, none below a floor (noise-free data stay
//!    exact), and the result is kept unless its cost per degree of freedom is significantly
//!    above that of the linear answer's own F = [e]x H (F-test at 95%): E assumes the
//!    intrinsics, HL does not, and on images read with wrong intrinsics the linear H stays the
//!    exact collineation (`control/tests/planner_mezouar.rs`). It runs on every point (on a
//!    strided subset of about 40 beyond 40 points until 2026-12-24, which made HL less
//!    accurate than EL from N = 50, `hl/sampson.rs`). [`estimate_linear`] is the paper's
//!    algorithm without this step. Beyond 67 points the linear steps 1-4 of this estimate run
//!    on 64 evenly spread non-reference points ([`LINEAR_STAGE_POINTS`]), this step on all.
//!
//! Why step 5, what it gains, where HL still loses to EL and what was tried: the module
//! documentation of `hl/refine.rs`.

mod cubic;
pub(crate) mod exact;
pub(crate) mod frame;
mod framed;
mod gram;
mod linear;
mod polish;
mod reference;
mod refine;
mod rotation_grid;
mod sampson;
mod triples;
mod zero_parallax;

use nalgebra::{Matrix3, Vector2, Vector3};

use crate::error::{GeometryError, Result, MAX_POINTS};
use crate::homography::{
    dlt, normalize_euclidean, valid_normal_prior, validate_correspondences, HomographyEstimate,
    Method,
};
use crate::linalg::{
    certified_null_vector_gram, GramNullVector, NormalEquations, NullSpace, NullVector, RowSink,
};

use frame::{validate_reference_points, ReferenceFrame};
use linear::{
    epipole_from_frame, exact_at_small_gap, linear_hl, POLISH_BELOW_GAP, POLISH_BELOW_ROWS,
};
use triples::choose3;

pub(crate) use framed::FramedPoints;
pub use reference::choose_reference_points;

#[cfg(test)]
mod tests;
pub use triples::TripleSet;

/// HL needs three reference points and five points off their plane (Malis Sec. 2.2.5).
pub const MIN_POINTS: usize = 8;

/// Below this RMS transfer residual of the zero-parallax fit (normalised units, ~1e-3 px at
/// f = 800 px) the parallax is below what eq. 30 resolves in double precision, and the
/// one-homography model is taken without the F-test. Measured on `law25d_generic_image`
/// (9 points, 30 cm target 1 m away): down to ~1e-6 HL's epipolar residual stays well below
/// the fit's; from ~8e-7 it is rounding noise (at 4e-7 epi / flat anywhere in 1e-10..50, HL's
/// H off by ~1e-5), so with the earlier floor (1e-10, the fit's own rounding) the F-test
/// picked HL or the fallback by chance. `tests/hl_near_goal.rs` checks that H is continuous
/// along a converging near-identity sequence. The closed loop still crosses this floor: the
/// fallback's H (a rotation) does not see the remaining translation, so the 2.5D loop stalls
/// just below it and takes an HL step whenever the parallax drifts above it.
const RESIDUAL_FLOOR: f64 = 1e-6;

/// Malis HL with the bounded O(N) triple set, refined by the Sampson error over all points
/// (step 5 of the module documentation). `reference_points`: the three points that
/// define the plane of the homography; `None` chooses the largest triangle of the desired
/// image.
///
/// Errors: the checks of `validate_correspondences` (N >= 8), `InvalidReferencePoints`
/// (out of range, repeated, collinear in either image), `Degenerate` when the data determine
/// no homography.
pub fn estimate(
    desired: &[Vector2<f64>],
    current: &[Vector2<f64>],
    reference_points: Option<[usize; 3]>,
) -> Result<HomographyEstimate> {
    estimate_with_noise(desired, current, reference_points, None)
}

/// [`estimate`] with the standard deviation of the image noise (normalised units), when
/// known. It matters twice. Whether one homography explains the data is then a chi-square
/// test of the all-points DLT against the stated noise, at every N
/// (`zero_parallax::one_homography_fits`): the data-only F-tests of [`estimate`] must estimate
/// the noise from the residuals, which at N <= 9 leave HL's epipolar model one or two degrees
/// of freedom (almost any target is taken for zero parallax at N = 8) and up to N ~ 20 still
/// too few (46 of 100 noisy (6, 6, 6) cm translations at N = 10 taken for zero parallax with
/// one target of `viservo compare-estimators`). And once zero parallax is declared, the
/// choice between a pure rotation and one plane's homography uses the stated noise instead of
/// its estimate from the DLT residual (`zero_parallax::rotation_or_homography`).
/// Errors: those of [`estimate`], `InvalidNoise` unless noise > 0 and finite.
pub fn estimate_with_noise(
    desired: &[Vector2<f64>],
    current: &[Vector2<f64>],
    reference_points: Option<[usize; 3]>,
    noise: Option<f64>,
) -> Result<HomographyEstimate> {
    estimate_told(desired, current, reference_points, noise, None)
}

/// [`estimate_with_noise`] told the normal n* of the reference plane (desired frame, any finite
/// non-zero scale, oriented away from the camera as `decompose`'s candidates are): a refined
/// motion whose plane is more than 12 deg from it gives way to the lowest minimum of the
/// Sampson cost whose plane agrees, within a margin of its cost (`hl/refine.rs`, step 4,
/// which says why and what it gains). Give the plane's actual normal
/// (the target's model, or an earlier disambiguated decomposition), not a guess: a prior
/// more than 12 deg off sends every noisy estimate the refinement runs on through the full
/// search (3-5x HL's instructions under 1 px, `hl_count`) and may trade the true motion for a
/// slightly costlier one. Noise-free data are answered exactly whatever the prior (the
/// refinement does not run). Errors: those of [`estimate_with_noise`], `InvalidNormalPrior`
/// for a zero or non-finite prior.
pub fn estimate_with_normal_prior(
    desired: &[Vector2<f64>],
    current: &[Vector2<f64>],
    reference_points: Option<[usize; 3]>,
    noise: Option<f64>,
    normal_prior: &Vector3<f64>,
) -> Result<HomographyEstimate> {
    let normal = valid_normal_prior(normal_prior)?;
    estimate_told(desired, current, reference_points, noise, Some(normal))
}

/// [`estimate_with_noise`], or [`estimate_with_normal_prior`] with the unit `normal` its
/// caller has validated (`homography::estimate` validates the prior for every method).
pub(crate) fn estimate_told(
    desired: &[Vector2<f64>],
    current: &[Vector2<f64>],
    reference_points: Option<[usize; 3]>,
    noise: Option<f64>,
    normal: Option<Vector3<f64>>,
) -> Result<HomographyEstimate> {
    let prior = Prior {
        normal,
        ..NOTHING_DONE
    };
    estimate_bounded(desired, current, reference_points, noise, true, prior)
}

/// The paper's linear HL (Malis Sec. 2.2.5, eq. 26-32) without the Sampson refinement of
/// `hl/refine.rs`: [`estimate_with_noise`] minus step 5 of the module documentation. For
/// comparisons (`viservo compare-estimators`, column HL-linear).
pub fn estimate_linear(
    desired: &[Vector2<f64>],
    current: &[Vector2<f64>],
    reference_points: Option<[usize; 3]>,
    noise: Option<f64>,
) -> Result<HomographyEstimate> {
    estimate_bounded(
        desired,
        current,
        reference_points,
        noise,
        false,
        NOTHING_DONE,
    )
}

/// [`estimate_told`] (`refine`) or [`estimate_linear`] (not `refine`: no `normal`) on
/// correspondences the caller has validated (`validate_correspondences`, at least
/// [`MIN_POINTS`]), with `dlt`, their all-points DLT (`dlt::estimate`), when it has formed
/// it: HL's zero-parallax test and fallback then take it instead of forming it again, with
/// the same answer (`Auto` forms it for its planarity test; forming it again cost 21k
/// instructions at N = 12, `hl_count`, and the validation 1.4k).
pub(crate) fn estimate_after_dlt(
    desired: &[Vector2<f64>],
    current: &[Vector2<f64>],
    reference_points: Option<[usize; 3]>,
    noise: Option<f64>,
    refine: bool,
    dlt: Option<HomographyEstimate>,
    normal: Option<Vector3<f64>>,
) -> Result<HomographyEstimate> {
    let prior = Prior {
        validated: true,
        dlt,
        normal,
    };
    estimate_bounded(desired, current, reference_points, noise, refine, prior)
}

/// What the caller of [`estimate_configured`] has done already: validated the
/// correspondences, formed their all-points DLT ([`estimate_after_dlt`]); and what it knows:
/// the unit normal of the reference plane ([`estimate_with_normal_prior`]).
#[derive(Clone, Copy)]
struct Prior {
    validated: bool,
    dlt: Option<HomographyEstimate>,
    normal: Option<Vector3<f64>>,
}

const NOTHING_DONE: Prior = Prior {
    validated: false,
    dlt: None,
    normal: None,
};

/// [`estimate_with_noise`] (`refine`) or [`estimate_linear`]: the noise checked, the bounded
/// triple set, the fast solver; `prior` as in [`estimate_after_dlt`].
fn estimate_bounded(
    desired: &[Vector2<f64>],
    current: &[Vector2<f64>],
    reference_points: Option<[usize; 3]>,
    noise: Option<f64>,
    refine: bool,
    prior: Prior,
) -> Result<HomographyEstimate> {
    if noise.is_some_and(|s| !(s > 0.0 && s.is_finite())) {
        return Err(GeometryError::InvalidNoise {
            reason: "the standard deviation must be positive and finite",
        });
    }
    let config = (TripleSet::Bounded, Solver::Fast, refine);
    estimate_configured(desired, current, reference_points, noise, config, prior)
}

/// Malis HL with every triple of epipolar lines, exactly as printed (O(N^3) rows, linear, no
/// refinement). For comparisons with [`estimate`] only (`viservo compare-estimators`).
pub fn estimate_all_triples(
    desired: &[Vector2<f64>],
    current: &[Vector2<f64>],
    reference_points: Option<[usize; 3]>,
) -> Result<HomographyEstimate> {
    estimate_configured(
        desired,
        current,
        reference_points,
        None,
        (TripleSet::All, Solver::Fast, false),
        NOTHING_DONE,
    )
}

/// Validated reference points: the given ones, or the largest desired triangle (which must
/// also be a triangle in the current image).
pub(crate) fn resolve_reference_points(
    desired: &[Vector2<f64>],
    current: &[Vector2<f64>],
    reference_points: Option<[usize; 3]>,
) -> Result<[usize; 3]> {
    let refs = match reference_points {
        Some(r) => r,
        None => choose_reference_points(desired)?,
    };
    validate_reference_points(desired, current, refs)?;
    Ok(refs)
}

/// Which solver runs the small null-vector problems of HL.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Solver {
    /// Normal equations when their answer is certified accurate (`linalg::NormalEquations`),
    /// the QR of `linalg::NullSpace` otherwise. For eq. 30 with [`TripleSet::Bounded`] from
    /// N = 10 on: every triple through the normal matrix of `hl/gram.rs` when its gap is
    /// certified, the bounded set's rows in the QR otherwise.
    Fast,
    /// Always the QR (the reference the fast path is tested against).
    #[cfg_attr(not(test), allow(dead_code))]
    Stable,
}

/// The 3-column fast path's answer is taken when the gap between the two smallest eigenvalues
/// of the normal matrix is certified above this fraction of its trace: its error,
/// ~eps / gap, is then ~1e-12, and every rank test made on the QR's spectrum (1e-9 and below on
/// singular values, 1e-18 on eigenvalues) would pass.
const FAST_GAP: f64 = 1e-4;

/// Null vector of a 3-column system whose rows `fill` writes: normal equations first, the QR
/// when they cannot certify their answer (or `Solver::Stable`). With the QR, its spectrum is
/// returned too. Inlined at each call: when a third caller (`hl/linear.rs`) left it out of
/// line, HL + decomposition took 0.6k more instructions at N = 12 (`hl_count`).
#[inline(always)]
pub(crate) fn null_vector3(
    solver: Solver,
    fill: impl Fn(&mut dyn RowSink<3>),
) -> Result<(Vector3<f64>, Option<NullVector<3>>)> {
    if solver == Solver::Fast {
        let mut normal = NormalEquations::<3>::new();
        fill(&mut normal);
        if let Some(x) = normal.solve(FAST_GAP)? {
            return Ok((x, None));
        }
    }
    let mut qr = NullSpace::<3>::new();
    fill(&mut qr);
    let null = qr.solve()?;
    Ok((null.vector, Some(null)))
}

/// Zero-parallax model rows: m~_j x D m~*_j = 0, three rows (rank 2) per point, linear in h.
fn flat_rows<const CAP: usize>(pts: &FramedPoints<CAP>, sink: &mut dyn RowSink<3>) {
    for j in 0..pts.len {
        let (m, p) = (&pts.cur[j], &pts.des[j]);
        sink.push([0.0, -m.z * p.y, m.y * p.z]);
        sink.push([m.z * p.x, 0.0, -m.x * p.z]);
        sink.push([-m.y * p.x, m.x * p.y, 0.0]);
    }
}

/// HL refined by `hl/refine.rs` (the default) with the given triple set and solver.
#[cfg(test)]
pub(crate) fn estimate_with(
    desired: &[Vector2<f64>],
    current: &[Vector2<f64>],
    reference_points: Option<[usize; 3]>,
    noise: Option<f64>,
    set: TripleSet,
    solver: Solver,
) -> Result<HomographyEstimate> {
    estimate_configured(
        desired,
        current,
        reference_points,
        noise,
        (set, solver, true),
        NOTHING_DONE,
    )
}

/// HL with (triple set, solver, Sampson refinement), `prior` as in [`estimate_after_dlt`].
fn estimate_configured(
    desired: &[Vector2<f64>],
    current: &[Vector2<f64>],
    reference_points: Option<[usize; 3]>,
    noise: Option<f64>,
    (set, solver, refine): (TripleSet, Solver, bool),
    prior: Prior,
) -> Result<HomographyEstimate> {
    if !prior.validated {
        validate_correspondences(desired, current, MIN_POINTS)?;
    }
    let refs = resolve_reference_points(desired, current, reference_points)?;
    let frame = ReferenceFrame::new(desired, current, refs)?;
    let input = Input {
        desired,
        current,
        refs,
        noise,
        set,
        solver,
        refine,
        dlt: prior.dlt,
        normal: prior.normal,
    };
    match desired.len() {
        n if n <= SMALL_CAPACITY => estimate_framed::<SMALL_CAPACITY>(&frame, &input),
        n if n <= MEDIUM_CAPACITY || refine => {
            estimate_framed::<LINEAR_STAGE_POINTS>(&frame, &input)
        }
        _ => estimate_framed::<MAX_POINTS>(&frame, &input),
    }
}

/// The refined HL's linear stage (eq. 30-32 and the zero-parallax tests) runs on at most this
/// many non-reference points, evenly spread (`FramedPoints::new`); the refinement of step 5
/// and the all-points DLT of the zero-parallax fallback see every point, and so set the
/// accuracy under noise (noise-free, any 64 points give the exact answer). [`estimate_linear`],
/// the paper's algorithm, keeps every point. Measured on 2026-12-24 against every point:
/// noise-free N = 100 303k -> 213k instructions per HL + decomposition (`hl_count`), 1 px
/// (told) 735k -> 652k; `viservo compare-estimators --sizes 30,40,50,70,100 --seed 1..6`, 600
/// HL figures: 7 worse by more than 2% (one sample of seed 4 at N = 100 in a local minimum
/// 14.5 deg away, which the tighter trigger of the global search, `SAMPSON_NOISE_MARGIN` of
/// `hl/zero_parallax.rs`, then caught: 2 worse, by 4%); with 33 points (a stride of 3) 9
/// worse, with 25 39 (the rotation's maximum under pure translation 4-6 -> 14-17 deg: the
/// linear start decides the basin).
const LINEAR_STAGE_POINTS: usize = MEDIUM_CAPACITY;

/// Capacities of [`FramedPoints`] below MAX_POINTS, picked by N: the servo's targets
/// (8..16 points) and mid-size sets.
pub(crate) const SMALL_CAPACITY: usize = 16;
pub(crate) const MEDIUM_CAPACITY: usize = 64;

/// The validated arguments of [`estimate_with`].
struct Input<'a> {
    desired: &'a [Vector2<f64>],
    current: &'a [Vector2<f64>],
    refs: [usize; 3],
    noise: Option<f64>,
    set: TripleSet,
    solver: Solver,
    /// Step 5: the Sampson refinement of `hl/refine.rs`.
    refine: bool,
    /// The all-points DLT, when the caller has formed it ([`estimate_after_dlt`]).
    dlt: Option<HomographyEstimate>,
    /// The known unit normal of the reference plane ([`estimate_with_normal_prior`]).
    normal: Option<Vector3<f64>>,
}

/// HL in the reference frame with the non-reference points in arrays of capacity CAP >= N.
fn estimate_framed<const CAP: usize>(
    frame: &ReferenceFrame,
    input: &Input,
) -> Result<HomographyEstimate> {
    let Input {
        desired,
        current,
        refs,
        noise,
        set,
        solver,
        refine: refine_motion,
        dlt: given_dlt,
        normal,
    } = *input;
    // With the noise stated, its chi-square test of the all-points DLT decides zero parallax
    // (`zero_parallax::one_homography_fits`), and it comes first: when one homography explains
    // the data the answer is the zero-parallax fallback's, and neither HL's linear stage nor
    // its refinement is needed. (Until 2026-12-24 both ran first and their answer was then
    // discarded: 1 px, N = 12, 284k instructions per call for a pure rotation and 125k for a
    // planar target, now 32k and 33k, `hl_count ... told rotation`, `planar`; in `viservo
    // compare-estimators` at N = 12, 609 of the 612 global searches of the refinement were
    // for samples answered by one homography. The CSVs of `--seed 1..6`, N = 8..30 and
    // 30..100, are byte-identical.)
    let told_dlt = match noise {
        Some(sigma) => match told_zero_parallax(desired, current, sigma, refs, given_dlt)? {
            Told::ZeroParallax(answer) => return Ok(answer),
            Told::Parallax { dlt } => Some(dlt),
        },
        None => None,
    };
    let pts = FramedPoints::<CAP>::new(frame, desired, current, &refs);
    let n = pts.len;
    // Exact data: eq. 25's linear form gives HL's exact answer (`hl/exact.rs`, step 2).
    let fast = set == TripleSet::Bounded && solver == Solver::Fast;
    if let Some((h, e)) = fast.then(|| exact::exact_from_products(&pts)).flatten() {
        return hl_answer(&frame.homography(&h), epipole_from_frame(frame, &e)?, refs);
    }

    // HL: eq. 30 over the chosen triples, then eq. 32.
    // Every triple through the normal matrix when its gap is certified (sigma_6 / sigma_1 is
    // 1e-4..1e-2 on generic scenes, `viservo bench geometry`, so it loses up to 1e-8, which
    // `restore_rounding` takes back on exact data). Below that gap (near zero parallax) its
    // null vector still starts the restoration of exact data (`polish::restore_exact`);
    // otherwise the bounded rows' QR answers.
    let gram_null = if fast && choose3(n) >= POLISH_BELOW_ROWS {
        Some(certified_null_vector_gram(
            &gram::all_triples_gram(&pts),
            POLISH_BELOW_GAP,
        )?)
    } else {
        None
    };
    let by_gram = match gram_null {
        Some(GramNullVector::Certified(x)) => Some(x),
        _ => None,
    };

    // Zero-parallax model (without the noise): its residual decides whether one homography
    // explains the data. Fitted before HL's linear stage unless the gap was certified (a
    // parallax far from zero): one that fits to rounding ([`RESIDUAL_FLOOR`], the first test
    // of `zero_parallax::one_homography_explains`) decides alone, and HL is not run (its
    // answer would be discarded). Measured (`hl_count N hl+decompose .. rotation`, `planar`,
    // noise-free, instructions per call) at N = 8 / 12 / 28 / 100: pure rotation 49.0k /
    // 92.3k / 232.0k / 363.7k -> 18.5k / 34.2k / 52.6k / 118.8k, planar target 51.0k / 97.6k /
    // 224.0k / 369.3k -> 19.4k / 35.4k / 54.2k / 123.7k; the generic scenes moved by +0.2k /
    // +0.2k / +0.2k / +0.7k with the code's layout.
    let floor = RESIDUAL_FLOOR * RESIDUAL_FLOOR;
    let flat_residual = match (noise, by_gram) {
        (None, None) => Some(flat_fit_residual(&pts, frame, solver)?),
        _ => None,
    };
    let mut flat_dlt = told_dlt.or(given_dlt);
    if flat_residual.is_some_and(|r| zero_parallax::fits_to_rounding(r, n, floor)) {
        return zero_parallax_answer(desired, current, flat_dlt, noise, refs);
    }

    let small_gap_exact = match gram_null {
        Some(GramNullVector::Uncertified(x)) => {
            x.and_then(|x| exact_at_small_gap(&pts, &x, solver))
        }
        _ => None,
    };
    let (hl, separated, rounding_exact) = match small_gap_exact {
        // As the polish's answer would be: not separated, so no Sampson refinement below.
        Some((h, e)) => (
            epipole_from_frame(frame, &e).map(|e| (frame.homography(&h), e)),
            false,
            false,
        ),
        None => {
            let linear = linear_hl(&pts, frame, by_gram, set, solver)?;
            (linear.hl, linear.separated, linear.exact)
        }
    };

    // `flat_dlt`: the all-points DLT of the zero-parallax answer, formed at most once.
    let hl_choice = match hl {
        // Exact data with a certified gap (`linear::LinearHl::exact`): the zero-parallax test
        // would find a clear parallax and the refinement nothing to refine (its first check),
        // so both are skipped, with the same answer (module doc, step 2).
        Ok(linear) if rounding_exact => Some(linear),
        Ok((homography, epipole)) => {
            // Without the noise, the zero-parallax model fitted above, or fitted now (after a
            // certified gap).
            let flat_residual = match (noise, flat_residual) {
                (None, Some(r)) => Some(r),
                (None, None) => Some(flat_fit_residual(&pts, frame, solver)?),
                (Some(_), _) => None,
            };
            let (explained, clear) = match flat_residual {
                // The stated noise found a parallax above.
                None => (false, true),
                Some(flat_residual) => {
                    let epi = epipolar_residual(&homography, &epipole, &pts);
                    let explained =
                        zero_parallax::one_homography_explains(flat_residual, epi, n, floor);
                    (
                        explained,
                        explained || zero_parallax::clear_parallax(flat_residual, epi, n),
                    )
                }
            };
            // Step 5, only where eq. 30 resolved the parallax (no polish for a small gap).
            let refined = if refine_motion && separated {
                let known = refine::Known { noise, normal };
                refine::refine(&homography, &epipole, desired, current, refs, known)
            } else {
                None
            };
            let linear = Some((homography, epipole));
            match refined {
                Some(r) if !explained && clear => r.plane.or(linear),
                None if !explained => linear,
                // Without the noise, one homography was kept, or a parallax found only
                // marginally, on HL's linear residuals: the refined motion's residual over all
                // points gets a second opinion (`epipolar_fits_better`).
                Some(r) if noise.is_none() => {
                    let flat = match flat_dlt {
                        Some(flat) => flat,
                        None => dlt::estimate(desired, current)?,
                    };
                    let res_h = zero_parallax::homography_residual(desired, current, &flat.h);
                    flat_dlt = Some(flat);
                    if zero_parallax::epipolar_fits_better(res_h, r.cost, desired.len()) {
                        r.plane.or(linear)
                    } else {
                        None
                    }
                }
                _ => None,
            }
        }
        // The concurrency system has no unique solution: only zero parallax explains that.
        Err(GeometryError::Degenerate { .. }) => None,
        Err(e) => return Err(e),
    };
    match hl_choice {
        Some((homography, epipole)) => hl_answer(&homography, epipole, refs),
        None => zero_parallax_answer(desired, current, flat_dlt, noise, refs),
    }
}

/// HL's answer with a parallax: the plane's homography, normalised, and the epipole.
fn hl_answer(
    homography: &Matrix3<f64>,
    epipole: Vector3<f64>,
    refs: [usize; 3],
) -> Result<HomographyEstimate> {
    Ok(HomographyEstimate {
        h: normalize_euclidean(homography)?,
        method: Method::Hl,
        reference_points: Some(refs),
        epipole: Some(epipole),
    })
}

/// The transfer residual ([`transfer_residual`]) of the zero-parallax model, the 3-unknown
/// fit of m~_j x D m~*_j = 0 (step 4 of the module doc).
fn flat_fit_residual<const CAP: usize>(
    pts: &FramedPoints<CAP>,
    frame: &ReferenceFrame,
    solver: Solver,
) -> Result<f64> {
    let (h_flat, _) = null_vector3(solver, |sink| flat_rows(pts, sink))?;
    Ok(transfer_residual(&frame.homography(&h_flat), pts))
}

/// The zero-parallax fallback's answer ([`zero_parallax_estimate`]) from the all-points DLT
/// `flat_dlt`, formed here when the caller has none.
fn zero_parallax_answer(
    desired: &[Vector2<f64>],
    current: &[Vector2<f64>],
    flat_dlt: Option<HomographyEstimate>,
    noise: Option<f64>,
    refs: [usize; 3],
) -> Result<HomographyEstimate> {
    let flat = match flat_dlt {
        Some(flat) => flat,
        None => dlt::estimate(desired, current)?,
    };
    zero_parallax_estimate(desired, current, &flat.h, noise, refs)
}

/// What the stated noise's chi-square test found ([`told_zero_parallax`]).
enum Told {
    /// One homography explains the data: HL's answer.
    ZeroParallax(HomographyEstimate),
    /// A parallax; the all-points DLT, for the zero-parallax fallback should HL need it.
    Parallax { dlt: HomographyEstimate },
}

/// With the image noise `sigma` stated: whether the all-points DLT (`given_dlt`, or formed
/// here) fits within it (`zero_parallax::one_homography_fits`), with HL's zero-parallax
/// answer when it does. (Not inlined: the path without the noise is the one whose cost
/// `hl_count` tracks.)
#[inline(never)]
fn told_zero_parallax(
    desired: &[Vector2<f64>],
    current: &[Vector2<f64>],
    sigma: f64,
    refs: [usize; 3],
    given_dlt: Option<HomographyEstimate>,
) -> Result<Told> {
    let flat = match given_dlt {
        Some(flat) => flat,
        None => dlt::estimate(desired, current)?,
    };
    if zero_parallax::one_homography_fits(desired, current, &flat.h, sigma) {
        let answer = zero_parallax_estimate(desired, current, &flat.h, Some(sigma), refs)?;
        return Ok(Told::ZeroParallax(answer));
    }
    Ok(Told::Parallax { dlt: flat })
}

/// HL's answer at zero parallax: the best pure rotation or the all-points DLT `flat`
/// (`zero_parallax::rotation_or_homography`), the epipole undetermined.
fn zero_parallax_estimate(
    desired: &[Vector2<f64>],
    current: &[Vector2<f64>],
    flat: &Matrix3<f64>,
    noise: Option<f64>,
    refs: [usize; 3],
) -> Result<HomographyEstimate> {
    Ok(HomographyEstimate {
        h: zero_parallax::rotation_or_homography(desired, current, flat, noise)?,
        method: Method::Hl,
        reference_points: Some(refs),
        epipole: None,
    })
}

/// The transfer H m* in the current image, or None when it is at infinity. (Inlined: out of
/// line after the split of `hl/linear.rs` it cost 0.2k instructions at N = 12, `hl_count`.)
#[inline(always)]
fn transfer(h: &Matrix3<f64>, p: &Vector2<f64>) -> Option<Vector3<f64>> {
    let q = h * Vector3::new(p.x, p.y, 1.0);
    if q.z.abs() > 1e-12 * (q.x.abs() + q.y.abs()) {
        Some(q / q.z)
    } else {
        None
    }
}

/// Sum of squared transfer distances |m_j - H m*_j|^2 over the non-reference points.
fn transfer_residual<const CAP: usize>(h: &Matrix3<f64>, pts: &FramedPoints<CAP>) -> f64 {
    let mut sum = 0.0;
    for j in 0..pts.len {
        sum += match transfer(h, &pts.des_raw(j)) {
            Some(q) => (Vector2::new(q.x, q.y) - pts.cur_raw(j)).norm_squared(),
            None => f64::INFINITY,
        };
    }
    sum
}

/// Signed distance from the current point `c` to its epipolar line, the line through the
/// epipole `e` and H d (eq. 16-17); 0 when the line is undefined (H d = e), None when H d is
/// at infinity.
fn epipolar_distance(
    h: &Matrix3<f64>,
    e: &Vector3<f64>,
    d: &Vector2<f64>,
    c: &Vector2<f64>,
) -> Option<f64> {
    let q = transfer(h, d)?;
    let line = e.cross(&q);
    let scale = line.x * line.x + line.y * line.y;
    if scale > 0.0 {
        Some((line.x * c.x + line.y * c.y + line.z) / scale.sqrt())
    } else {
        Some(0.0)
    }
}

/// Sum of squared distances from each current point to its epipolar line (eq. 16-17) over
/// the non-reference points.
fn epipolar_residual<const CAP: usize>(
    h: &Matrix3<f64>,
    e: &Vector3<f64>,
    pts: &FramedPoints<CAP>,
) -> f64 {
    let mut sum = 0.0;
    for j in 0..pts.len {
        let Some(r) = epipolar_distance(h, e, &pts.des_raw(j), &pts.cur_raw(j)) else {
            return f64::INFINITY;
        };
        sum += r * r;
    }
    sum
}
