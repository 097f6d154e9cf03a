//! Refinement of HL's motion by the Sampson epipolar error over all points, then the
//! homography of the reference plane rebuilt from the refined motion.
//!
//! Why: the linear HL (Malis eq. 30-32) works in the frame of the three reference points,
//! which it takes as exact, so their noise enters H whatever N ("Why the refinement", below).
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
//! 3. When the winner fails the F-test below, leaves a reference point behind a camera, or
//!    (image noise known) has a cost the noise does not explain, the same search from the
//!    best rotations of a 60-rotation grid of SO(3) ([`grid_starts`]); the answer with the
//!    reference points in front wins, then the lower cost.
//! 4. With the normal n* of the reference plane known (the caller's prior, Malis Sec. 2.3.1:
//!    it is what removes the decomposition's ambiguity, and it does not change while the camera
//!    moves), a winner whose plane is more than [`PRIOR_AGREES_DEG`] from it is replaced by the
//!    lowest minimum whose plane agrees, every start and the grid's run to the end, if its
//!    cost is within [`PRIOR_COST_MARGIN`] s^2 of the winner's (s^2 the winner's cost per
//!    residual degree of freedom, [`agreeing_minimum`]).
//! 5. The three reference points triangulated with the refined (R, t), their plane n*, d*, and
//!    H_e = R + t n*^T / d* (Malis eq. 36, `el::reference_plane_homography`); the epipole is
//!    the refined t. With a reference point behind a camera there is no plane, only the
//!    refined cost, which `hl.rs` still uses to decide about zero parallax.
//!
//! Why the refinement (`hl.rs`, step 5), measured (`viservo compare-estimators`, pure
//! translation (6, 6, 6) cm, 1 px):
//! the linear HL lost to EL (rotation 5.14 vs 2.30 deg median at N = 28, 7.62 vs 4.56 at
//! N = 12): the frame M takes the three reference points as exact, so their noise enters H
//! whatever N (with noise on those three points alone it got 4.3 deg at N = 28, EL 0.8).
//! Refined: 1.39 deg at N = 28, 3.76 at N = 12 (EL 2.30, 4.56), HL <= min(EL, VP) at 20 of 23
//! N; generic case 1.92 / 3.07 / 6.25 deg at N = 28 / 12 / 8 (linear 5.15 / 7.27 / 12.27,
//! EL 2.85 / 5.19 / 53.94); planar, null and pure rotations unchanged (the zero-parallax
//! fallback answers there). What the refinement needed: starting from the candidate along
//! HL's epipole alone, 40% of the samples at N = 28 stopped in a local minimum ~15 deg away
//! (2.66 deg median even with 60 iterations); every candidate as a start fixes that. Without
//! the variable projection, 10 iterations left it in the rotation / translation valley
//! (3.9 deg at N = 28; EL as the start got 1.35, the true motion 1.36: the cost was right).
//! The test against F = [e]x H was first a plain ratio of the costs per degree of freedom,
//! which at N = 8-9 (F keeps one or two residual degrees of freedom) threw away good
//! refinements; the F-test took generic N = 8 from 6.10 to 4.14 deg (seed 1).
//!
//! Starts from F = [e]x H: from the candidates of H alone, some samples ended in a second
//! basin ~15 deg away whose cost was above the true motion's (seed 1, pure translation,
//! N = 20: the rotation error's maximum over 100 samples is 7.1 deg from the true motion, 24.4
//! from the candidates, 16.3 with the starts from F); the motion nearest F adds the
//! epipole's information. Tried and not kept: EL's motion as a
//! start (it needs the 8-point solve, and did no better), the Procrustes rotation of the
//! bearings (no better under translation, worse tails under rotation).
//!
//! The claim (HL at least as accurate as EL and VP, median rotation error, `viservo
//! compare-estimators --seed 1..6`): planar, null and pure rotations 23 of 23 N with every
//! target; generic 23 of 23 (no failure in 100 samples at N = 8-9 since the global search
//! of step 3 and its cheirality rules, 33-56 for two targets before); pure translation
//! 23 / 23 / 23 / 22 / 23 / 22 of 23 since HL is told the plane's normal (step 4, 2026-12-25;
//! 21 / 22 / 18 / 21 / 23 / 20 without it, 20 / 19 / 5 / 13 / 19 / 17 before the starts from
//! F), the candidate chosen by `decompose::decompose_estimate`; translation-direction median
//! 22-23 of 23. Where it still loses: N = 8 with the targets of seeds 4 and 6 (12.6 and 10.3
//! deg against EL's 8.1 and 7.1). Seed 1 at N = 8 / 9 / 10 / 12 / 28: 8.50 / 5.77 / 3.01 /
//! 2.97 / 1.37 deg (without the prior 10.61 / 8.73 / 3.38 / 3.29 / 1.37; EL 9.05 / 6.72 / 4.85
//! / 4.56 / 2.30). Without the prior a third of the samples at N = 8 had a minimum of the
//! Sampson cost below the true motion's 20-45 deg away (seed 1: 35 of 100; without them the
//! median was 5.45 deg), the data's own ambiguity, which EL's worse fit happened to land
//! nearer; at N = 13-18 with seed 3's target (4.5 vs 3.9 deg at N = 14) the same, fewer. The
//! paper's own claim for this case is about the tails (Malis Sec. 5.2.2: "the median error is
//! similar for all algorithms, the average deviation and the maximal error are divided by
//! factor 2 using the HL and VP algorithms"): the rotation's tails of the refined HL are not
//! reliably below EL's under pure translation (mean absolute deviation at 1-21 of 23 N per
//! seed, 73 of 138 in all, 36 without the prior; maximum 3-15 of 23, 38 of 138, 12 without),
//! though its translation direction's are (20-23 of 23). The maxima are single samples: a
//! minimum of the true motion whose plane noise tilts beyond step 4's angle, or a wrong one
//! whose plane agrees.
//! Tried and not kept: HL on K = 2..4 disjoint reference triangles, each decomposed, the
//! rotations averaged (pure translation N = 28: 3.02 deg; it hurt the generic case and the
//! rotations); the refinement from the lowest-cost start alone (generic N = 8: 6.1 deg
//! instead of 4.2).

use nalgebra::{Matrix3, Vector2, Vector3};

use crate::decompose::decompose;
use crate::fundamental::sampson_error;
use crate::homography::el::{reference_plane_homography, triangulate};
use crate::linalg::svd3;
use crate::so3::{exp, skew};

use super::polish::tangent_basis;
use super::rotation_grid::icosahedral_rotations;
use super::sampson::{
    best_translation, sampson_cost, sampson_normal_equations, Normal, Points, LANES, MAX_BLOCKS,
    MEDIUM_BLOCKS, SMALL_BLOCKS,
};
use super::zero_parallax::noise_explains_sampson;

/// Levenberg-Marquardt iterations at most per start (each two passes over the points, the
/// variable projection and the trial's cost, and a third, the normal equations, when a step
/// is taken from the new point). With the variable projection 5 give the medians of 10 on
/// `viservo compare-estimators` (pure translation N = 28: 1.39 vs 1.37 deg); without it 10
/// were not enough (3.9 deg).
const MAX_ITERATIONS: usize = 5;

/// Rotations of the grid kept as starts of the global search.
const GRID_STARTS: usize = 4;

/// Iterations of every start before the lowest goes on alone.
const TOURNAMENT_ITERATIONS: usize = 2;

/// Stop when a step lowers the cost by less than this fraction of it.
const CONVERGED: f64 = 1e-6;

/// Nothing to refine below this RMS Sampson error (normalised units, ~1e-7 px at f = 800 px):
/// the data are noise-free to rounding, the linear answer is already exact.
const RESIDUAL_FLOOR: f64 = 1e-10;

/// Initial damping, relative to the diagonal of J^T J (Marquardt's scaling).
const DAMPING: f64 = 1e-6;

/// Step 4: a refined plane within this angle of the known normal agrees with it. Under 1 px
/// the plane of the true motion's minimum is mostly within a few degrees of the true normal
/// (its three points are ~17 cm apart, 60 cm away in `viservo compare-estimators`), and the
/// other basins' planes tens of degrees away, but not always: noise on the three points can
/// tilt the true minimum's plane by 18 deg (seed 2, N = 30), and a wrong minimum's plane can
/// agree. Measured (`viservo compare-estimators --seed 1..6`, pure translation, 138 cells:
/// those where HL's rotation median / mean absolute deviation / max is at least as good as
/// EL's and VP's, with [`PRIOR_COST_MARGIN`] at 6): 8 deg 136 / 61 / 32, 10 deg 136 / 69 / 34,
/// 12 deg 136 / 73 / 38, 15 deg 136 / 73 / 36, 20 deg 133 / 57 / 21, 30 deg 130 / 36 / 14
/// (125 / 36 / 12 without the prior). At 12 deg two HL figures of the six seeds' 690 cells
/// are worse than without the prior by more than 2% (by 5.5% at most), 388 better by more
/// than 10%; at 15 deg 11 and 354. The maxima are single samples, and swing with the angle.
/// An earlier form without the grid among the starts (30 deg, and a fixed bound of 5x the
/// winner's Sampson cost) took seed 1's N = 8 from 10.6 to 13.7 deg.
const PRIOR_AGREES_DEG: f64 = 12.0;

/// Step 4: a minimum that agrees with the prior replaces the winner only when its Sampson
/// cost exceeds the winner's by at most this many times s^2 = cost / (N - 5), the winner's
/// cost per residual degree of freedom (the noise it implies). A heuristic, chosen by the
/// measurements below: 5.99 is the 95% point of a chi-square with two degrees of freedom, and
/// the other basins differ from the true motion's mostly along the rotation / translation
/// ambiguity of a small field of view, about two directions of the five. The bound
/// is 3x the winner's cost at N = 8 and 1.24x at N = 30. A fixed ratio did worse at large N,
/// where the noise explains less: with 2x (and 15 deg), the true minimum of a sample of seed 2
/// at N = 30 (its plane 18.9 deg off) lost to a minimum 15.9 deg from the true rotation, whose
/// plane agreed, at 1.96x its cost; the rotation's maximum went from 5.9 to 15.9 deg.
/// Measured (as above; at 15 deg): 3 135 / 69 / 33, 6 136 / 73 / 36, 10 136 / 72 / 37, 20
/// 136 / 73 / 37, with 20 a maximum of seed 2 from 10.1 to 17.6 deg at N = 22; at 12 deg 3
/// 135 / 69, 6 136 / 73, 10 136 / 71 (median / deviation).
/// With 6 and 12 deg one HL figure of `--sizes 30,40,50,70,100` changed by more than 2% (a
/// maximum, by 2.2%).
const PRIOR_COST_MARGIN: f64 = 6.0;

/// What the refinement found: the Sampson cost of the refined E over all N points
/// (normalised units^2, for the zero-parallax decision of `hl.rs`; the lowest the search
/// found, when step 4 kept a costlier minimum for the prior) and, when the three
/// reference points are in front of both cameras under the refined motion, the homography of
/// their plane and the epipole (the unit translation); no plane either when step 4's
/// replacement failed the final test its winner passed (`hl.rs` keeps its linear H).
#[derive(Debug, Clone, Copy)]
pub(super) struct Refined {
    pub cost: f64,
    pub plane: Option<(Matrix3<f64>, Vector3<f64>)>,
    /// The unit normal n* of that plane (desired frame, oriented away from the camera as
    /// `decompose`'s candidates are), for the prior of step 4.
    pub normal: Option<Vector3<f64>>,
}

/// The refined homography of the plane of `refs` and the epipole (unit t), or None when the
/// refinement cannot run (no decomposition candidate in front, a reference point without
/// parallax) or does not explain the images better than the linear answer: the caller then
/// keeps the linear HL answer. `known`: the image noise (step 3) and the reference plane's
/// normal (step 4), when the caller knows them.
pub(super) fn refine(
    h: &Matrix3<f64>,
    epipole: &Vector3<f64>,
    desired: &[Vector2<f64>],
    current: &[Vector2<f64>],
    refs: [usize; 3],
    known: Known,
) -> Option<Refined> {
    // The linear answer's own epipolar geometry F = [e]x H (Malis eq. 16-17): on noise-free
    // images it fits to rounding and there is nothing to refine (this also skips the
    // decomposition and the Jacobian passes, a quarter of HL's cost at N = 12, and the copy
    // of the points).
    let f_linear = skew(epipole) * h;
    let linear_cost = sampson_of_slices(desired, current, &f_linear);
    if !(linear_cost > RESIDUAL_FLOOR * RESIDUAL_FLOOR * desired.len() as f64) {
        return None;
    }
    let linear = Linear {
        h,
        f: &f_linear,
        cost: linear_cost,
    };
    match desired.len() {
        n if n <= LANES * SMALL_BLOCKS => {
            refine_with::<SMALL_BLOCKS>(&linear, desired, current, refs, known)
        }
        n if n <= LANES * MEDIUM_BLOCKS => {
            refine_with::<MEDIUM_BLOCKS>(&linear, desired, current, refs, known)
        }
        _ => refine_with::<MAX_BLOCKS>(&linear, desired, current, refs, known),
    }
}

/// What the caller knows besides the points: the standard deviation of the image noise
/// (normalised units) and the unit normal n* of the reference plane (desired frame).
#[derive(Clone, Copy)]
pub(super) struct Known {
    pub noise: Option<f64>,
    pub normal: Option<Vector3<f64>>,
}

/// The linear answer [`refine`] starts from: H, its F = [e]x H and that F's Sampson cost.
struct Linear<'a> {
    h: &'a Matrix3<f64>,
    f: &'a Matrix3<f64>,
    cost: f64,
}

/// [`refine`] past its noise-free check, with the points in B blocks (LANES B >= N).
fn refine_with<const B: usize>(
    linear: &Linear,
    desired: &[Vector2<f64>],
    current: &[Vector2<f64>],
    refs: [usize; 3],
    known: Known,
) -> Option<Refined> {
    let Known { noise, normal } = known;
    let &Linear {
        h,
        f: f_linear,
        cost: linear_cost,
    } = linear;
    let points = Points::<B>::new(desired, current);
    let ref_des = refs.map(|i| desired[i]);
    let ref_cur = refs.map(|i| current[i]);
    // A linear H with no candidate in front (it can be noise alone at N = 8-9 under a large
    // rotation) leaves the starts from F below.
    let dec = decompose(h, &ref_des, &ref_cur, None).ok();
    // Every candidate with the reference points in front is a start: the one along HL's
    // epipole is not reliably the right one (under pure translation the epipole is far outside
    // the image and poorly determined), and from the wrong one Levenberg-Marquardt stops in a
    // local minimum ~15 deg away (measured in 40% of the samples at N = 28).
    let mut starts = [None; 6];
    let mut count = 0;
    let visible = dec.iter().flat_map(|d| {
        (0..d.count)
            .filter(|&i| d.in_front[i])
            .map(|i| d.candidates[i])
    });
    for pose in visible {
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
    for state in essential_starts(&points, f_linear).into_iter().flatten() {
        starts[count] = Some(state);
        count += 1;
    }
    if count == 0 {
        return None;
    }
    let starts = &mut starts[..count];
    if !starts.iter().all(|s| cost_of(s) > cost_floor(&points)) {
        return None; // noise-free to rounding (unreachable after the check on F above)
    }
    let n = points.len() as f64;
    let bound = super::zero_parallax::f_quantile_95(n - 5.0, n - 7.0);
    let passes = |cost: f64| cost / (n - 5.0) <= bound * linear_cost / (n - 7.0);
    let mut best = tournament(&points, starts)?;
    let mut answer = finish(&points, &best, desired, current, refs);
    // No start reached a motion that passes (below) with the reference points in front and,
    // when the image noise is known, a cost it explains: the global search of the rotation
    // grid ([`grid_starts`]). At N = 8-9 under the generic displacement of `viservo
    // compare-estimators` (a 153 deg rotation) every start from HL's linear answer ended in
    // a local minimum ~300x the true motion's cost for some targets, and HL failed on 33-56%
    // of their samples (seeds 1 and 3); with the grid on 0-1%.
    let explained =
        |cost: f64| noise.is_none_or(|sigma| noise_explains_sampson(cost, points.len(), sigma));
    // Kept for step 4, which needs the grid's starts too.
    let mut grid = None;
    if !(passes(best.cost) && answer.plane.is_some() && explained(best.cost)) {
        if let Some(global) = tournament(&points, grid.insert(grid_starts(&points))) {
            let found = finish(&points, &global, desired, current, refs);
            // The reference points in front (cheirality, a hard constraint: they are real
            // points seen by both cameras) first, then the lower cost. By the cost alone a
            // grid answer with them in front lost to a cheaper one without (seed 4, pure
            // translation, N = 9 of `viservo compare-estimators`: median 8.87 -> 7.46 deg,
            // EL 7.75, no other HL figure changed by 2%).
            let key = |r: &Refined, cost: f64| (r.plane.is_none(), cost);
            if key(&found, global.cost) < key(&answer, best.cost) {
                best = global;
                answer = found;
            }
        }
    }
    // Step 4: the known normal chooses among the minima the Sampson cost cannot tell apart.
    // `lowest`: the cost of the winner a replacement stands in for.
    let mut lowest = None;
    if let Some(prior) = normal.filter(|p| !agrees(&answer, p)) {
        let search = Agreeing {
            starts,
            grid: grid.as_ref(),
            prior: &prior,
            winner_cost: best.cost,
        };
        // The replacement meets the test below in the winner's stead: when it fails, HL keeps
        // its linear answer rather than a winner the prior rejects. Keeping the winner then
        // instead (`viservo compare-estimators --seed 2`, N = 9 and 10): the rotation's maximum
        // 25.6 -> 42.2 and 24.6 -> 43.2 deg, no other figure better.
        if let Some((state, mut found)) = agreeing_minimum(&points, &search, desired, current, refs)
        {
            // What the images say about the parallax is the lowest cost, whatever the prior.
            found.cost = found.cost.min(best.cost);
            lowest = Some(best.cost);
            best = state;
            answer = found;
        }
    }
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
    // `HomographyOptions::calibrated` both pass.) Without a candidate of the linear H in
    // front there is nothing to fall back on (its decomposition fails), and a refined motion
    // with the reference points in front is kept whatever the test: at N = 8-9, where F keeps
    // one or two residual degrees of freedom, F's cost can be ~1e-4 of the noise's by chance
    // (seed 1 generic N = 8, sample 48 of `viservo compare-estimators`: 2.4e-10 against the
    // motion's 5.7e-6, which 1 px of noise explains), and HL failed there.
    let linear_in_front = dec.is_some_and(|d| d.in_front[..d.count].contains(&true));
    if passes(best.cost) || (!linear_in_front && answer.plane.is_some()) {
        return Some(answer);
    }
    // A replacement that fails where its winner passed: no plane (HL keeps its linear H), and
    // the winner's cost for `hl.rs`'s zero-parallax decision, which the prior then leaves as
    // it is without it (`None` here would change it without the noise: taken for zero
    // parallax where one homography was kept, the second opinion skipped where the parallax
    // was marginal).
    lowest.filter(|&cost| passes(cost)).map(|cost| Refined {
        cost,
        plane: None,
        normal: None,
    })
}

/// The [`GRID_STARTS`] rotations of the icosahedral grid of lowest Sampson cost, t re-solved
/// for each (variable projection from the optical axis, twice: the frozen denominators of
/// [`best_translation`] start from an arbitrary t; a third pass changed no figure of
/// `viservo compare-estimators --seed 1..6`, a single one made one worse). A global search
/// of R, the slow variable: with t at its optimum for each R the cost over SO(3) has a few
/// wide basins, and every rotation is within 45 deg of the grid ([`super::rotation_grid`]).
/// Its cost, 60 rotations x 3 passes over the points, is ~230k instructions at N = 12 (two
/// to three estimates' worth), paid only where the first search failed.
fn grid_starts<const B: usize>(points: &Points<B>) -> [Option<State>; GRID_STARTS] {
    let mut best: [Option<State>; GRID_STARTS] = [None; GRID_STARTS];
    let axis = Vector3::new(0.0, 0.0, 1.0);
    for r in icosahedral_rotations() {
        let t = best_translation(points, &r, &best_translation(points, &r, &axis));
        let cost = sampson_cost(points, &(skew(&t) * r));
        // Replace the highest kept (an empty slot is infinitely high).
        let mut worst = 0;
        for k in 1..GRID_STARTS {
            if cost_of(&best[k]) > cost_of(&best[worst]) {
                worst = k;
            }
        }
        if cost < cost_of(&best[worst]) {
            best[worst] = Some(State::trial(r, t, cost));
        }
    }
    best.map(|s| s.map(|s| State::new(points, s.r, s.t)))
}

/// Whether the plane of `answer` is within [`PRIOR_AGREES_DEG`] of the unit `prior`.
fn agrees(answer: &Refined, prior: &Vector3<f64>) -> bool {
    let cos_bound = PRIOR_AGREES_DEG.to_radians().cos();
    answer.normal.is_some_and(|n| n.dot(prior) >= cos_bound)
}

/// What step 4 searches from and for: the starts of the first search, the grid's when step 3
/// formed them, the unit prior and the cost of the winner it would replace.
struct Agreeing<'a> {
    starts: &'a [Option<State>],
    grid: Option<&'a [Option<State>; GRID_STARTS]>,
    prior: &'a Vector3<f64>,
    winner_cost: f64,
}

/// Step 4: every start of the search (the first search's, then the grid's) run to the end; of
/// those whose plane agrees with the prior, the lowest, if its cost is within
/// [`PRIOR_COST_MARGIN`] s^2 of the winner's. Its cost, paid only where the winner disagrees:
/// up to 10 searches of [`MAX_ITERATIONS`], and the grid's 60 rotations unless step 3 ran.
fn agreeing_minimum<const B: usize>(
    points: &Points<B>,
    search: &Agreeing,
    desired: &[Vector2<f64>],
    current: &[Vector2<f64>],
    refs: [usize; 3],
) -> Option<(State, Refined)> {
    // N > 7 here (HL needs 8 points).
    let bound = search.winner_cost * (1.0 + PRIOR_COST_MARGIN / (points.len() as f64 - 5.0));
    let grid = search.grid.copied().unwrap_or_else(|| grid_starts(points));
    let mut kept: Option<(State, Refined)> = None;
    for start in search.starts.iter().chain(&grid).flatten() {
        let state = Search::new(*start).run(points, MAX_ITERATIONS).state;
        let lower = kept.is_none_or(|(k, _)| state.cost < k.cost);
        if !(lower && state.cost <= bound) {
            continue;
        }
        let found = finish(points, &state, desired, current, refs);
        if agrees(&found, search.prior) {
            kept = Some((state, found));
        }
    }
    kept
}

/// A tournament: a few iterations from every start, then the lowest goes on alone (running
/// every start to the end cost ~2x, for the same answer in `viservo compare-estimators`).
fn tournament<const B: usize>(points: &Points<B>, starts: &mut [Option<State>]) -> Option<State> {
    starts.sort_unstable_by(|a, b| cost_of(a).total_cmp(&cost_of(b)));
    let mut best: Option<Search> = None;
    for start in starts.iter().flatten() {
        let search = Search::new(*start).run(points, TOURNAMENT_ITERATIONS);
        if best.is_none_or(|b| search.state.cost < b.state.cost) {
            best = Some(search);
        }
    }
    Some(
        best?
            .run(points, MAX_ITERATIONS - TOURNAMENT_ITERATIONS)
            .state,
    )
}

/// Step 5: the winner untwisted, its cost over all points, and the plane of the reference
/// points when they are in front of both cameras.
fn finish<const B: usize>(
    points: &Points<B>,
    best: &State,
    desired: &[Vector2<f64>],
    current: &[Vector2<f64>],
    refs: [usize; 3],
) -> Refined {
    let (r, t) = untwist(points, best);
    let cost = best.cost;
    // The plane is rebuilt from the three reference points: each must be in front of both
    // cameras under the refined motion, or the plane (and H) is noise (near the goal, where
    // the parallax is of the size of the noise, `control/tests/sim_scenarios.rs`).
    let in_front = |&i: &usize| matches!(triangulate(&r, &t, &desired[i], &current[i]), Some((zd, zc)) if zd > 0.0 && zc > 0.0);
    let reference_plane = refs
        .iter()
        .all(in_front)
        .then(|| reference_plane_homography(&r, &t, desired, current, refs).ok())
        .flatten();
    Refined {
        cost,
        plane: reference_plane.map(|(h, _)| (h, t)),
        normal: reference_plane.map(|(_, n)| n),
    }
}

/// Two starts from F taken as an essential matrix (Hartley-Zisserman Result 9.19:
/// R = U W V^T and U W^T V^T from F = U S V^T), t re-solved for each R ([`best_translation`]).
/// The two rotations are a twisted pair (R' = R_t(pi) R, E' = -E): both are kept because
/// Levenberg-Marquardt from the twisted one explores the mirror image of the same cost,
/// i.e. is a second start; [`untwist`] puts the winner in front of the cameras.
fn essential_starts<const B: usize>(points: &Points<B>, f: &Matrix3<f64>) -> [Option<State>; 2] {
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
fn untwist<const B: usize>(points: &Points<B>, state: &State) -> (Matrix3<f64>, Vector3<f64>) {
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

/// The cost below which there is nothing to refine ([`RESIDUAL_FLOOR`] per point).
fn cost_floor<const B: usize>(points: &Points<B>) -> f64 {
    RESIDUAL_FLOOR * RESIDUAL_FLOOR * points.len() as f64
}

fn cost_of(state: &Option<State>) -> f64 {
    state.map_or(f64::INFINITY, |s| s.cost)
}

fn homogeneous(p: &Vector2<f64>) -> Vector3<f64> {
    Vector3::new(p.x, p.y, 1.0)
}

/// [`sampson_cost`] of the slices, without copying them.
fn sampson_of_slices(desired: &[Vector2<f64>], current: &[Vector2<f64>], f: &Matrix3<f64>) -> f64 {
    let mut cost = 0.0;
    for (d, c) in desired.iter().zip(current) {
        cost += sampson_error(f, &homogeneous(d), &homogeneous(c));
    }
    cost
}

/// A point of the Levenberg-Marquardt iteration: the motion, its Sampson cost and, once a
/// step is to be taken from it, the normal equations in the tangent basis of t. They are
/// formed lazily ([`State::normal_equations`]): the Jacobian pass costs about twice a pass of
/// the cost alone, and the last point of every search, a tournament loser's included, takes
/// no step (9.0 of these passes per estimate at N = 12 under 1 px noise, 11.9 when every
/// point taken formed them, `hl_count`).
#[derive(Clone, Copy)]
struct State {
    r: Matrix3<f64>,
    t: Vector3<f64>,
    cost: f64,
    normal: Option<([Vector3<f64>; 2], Normal)>,
}

impl State {
    /// A start: its cost and normal equations (every start takes a step in the tournament).
    fn new<const B: usize>(points: &Points<B>, r: Matrix3<f64>, t: Vector3<f64>) -> Self {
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
    fn normal_equations<const B: usize>(
        &mut self,
        points: &Points<B>,
    ) -> ([Vector3<f64>; 2], Normal) {
        *self.normal.get_or_insert_with(|| {
            let basis = tangent_basis(&self.t);
            (
                basis,
                sampson_normal_equations(points, &self.r, &self.t, &basis),
            )
        })
    }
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

    fn run<const B: usize>(mut self, points: &Points<B>, iterations: usize) -> Self {
        let floor = cost_floor(points);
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
