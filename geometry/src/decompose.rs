//! Decomposition of the Euclidean homography H_e = R + (t/d*) n*^T (Malis eq. 36) into every
//! physically valid (R, t/d*, n*), the choice among them, and the scaled structure of Malis
//! eq. 37-38 (r = d/d* = det H_e, rho = Z/d*) and Z/Z* per point.
//!
//! Method: Faugeras-Lustman (1988) by SVD, derived here in the form used.
//! Let H = R + t n^T (t = t/d*, |n| = 1) be scaled so that its middle singular value is 1 and
//! det H > 0 (`normalize_euclidean`), and H = U diag(d1, d2, d3) V^T with d1 >= d2 = 1 >= d3.
//! Since det H > 0, s = det U det V = +1, and with R' = U^T R V, t' = U^T t, n' = V^T n:
//!     diag(d1, d2, d3) = R' + t' n'^T.
//! Every vector x orthogonal to n' keeps its norm through the left side (R' is a rotation),
//! which forces n'_2 = 0 and
//!     n'_1 = e1 sqrt((d1^2 - d2^2) / (d1^2 - d3^2)),  n'_3 = e3 sqrt((d2^2 - d3^2) / (d1^2 - d3^2)),
//! e1, e3 = +-1. Matching the entries of diag(d) - t' n'^T with a rotation about the 2nd axis:
//!     R' = [[c, 0, -s], [0, 1, 0], [s, 0, c]],  s = (d1 - d3) n'_1 n'_3 / d2,
//!     c = (d1 n'_3^2 + d3 n'_1^2) / d2,          t' = (d1 - d3) (n'_1, 0, -n'_3)
//! (check: entry (1,1) is c + (d1 - d3) n'_1^2 = d1, entry (1,3) is -s + (d1 - d3) n'_1 n'_3 = 0).
//! Then R = U R' V^T, t/d* = U t', n* = V n'. The four sign choices give four candidates with
//! det R = +1; (e1, e3) and (-e1, -e3) differ only by the sign of (t, n). The case d' = -d2 of
//! Faugeras' paper corresponds to det H < 0, excluded by the normalisation (both cameras on the
//! same side of the plane, r > 0).
//!
//! Why SVD-based and not Malis-Vargas' analytic formulas: the SVD form divides only by the
//! gap d1 - d3, which is O(|t|/d*), and every result except n* is a product of that gap with
//! quantities of error O(eps / gap), so R and t/d* stay exact to ~eps all the way to the goal;
//! n* (unobservable at t = 0) degrades as eps / (|t|/d*), the best any method can do.
//! The singular values come from a one-sided Jacobi SVD ([`crate::linalg::svd3`]) so the gaps
//! themselves are exact to ~eps.
//!
//! Pure rotation (d1 - d3 below [`PURE_ROTATION_GAP`]): H = R, every plane induces the same
//! homography and n* is undefined. One candidate is returned, t = 0, `pure_rotation = true`,
//! and its normal is the caller's prior when given, zero otherwise (never a made-up vector).
//! [`decompose_estimate`] answers the same way for a small gap whose candidates all fail the
//! in-front test: a translation the (noisy) homography does not resolve
//! ([`UNRESOLVED_TRANSLATION_GAP`]).

use nalgebra::{Matrix3, Vector2, Vector3};

use crate::error::{GeometryError, Result, MAX_POINTS};
use crate::fundamental::sampson_error;
use crate::homography::{valid_normal_prior, HomographyEstimate};
use crate::linalg::{svd3, unit_vector, Svd3};

/// Below this gap d1 - d3 between the extreme singular values of the normalised H, the
/// displacement is reported as a pure rotation. At the gap g, n* carries an error ~eps / g, so
/// 1e-10 keeps it below ~1e-6 rad; t/d* itself is then below 1e-10 (sub-nanometre at d* = 1 m).
pub const PURE_ROTATION_GAP: f64 = 1e-10;

/// Without a normal prior, visible candidates whose normals and t/d* agree to this are one
/// answer (near a double singular value the two solutions merge continuously).
const SAME_SOLUTION_TOL: f64 = 1e-6;

/// The epipolar fit chooses a candidate when its Sampson cost over all points is below this
/// fraction of every other visible candidate's (on a planar target the two costs differ by
/// the noise alone; with parallax the twin's is the parallax itself).
pub const EPIPOLAR_DECIDES: f64 = 0.25;

/// A candidate with only the reference points in front is chosen when its Sampson cost is
/// below this fraction of that of every candidate of another rotation
/// (`overruled_by_epipolar_fit`; 0.1 gave the same figures on
/// `viservo compare-estimators --seed 1..6`).
pub const EPIPOLAR_OVERRULES: f64 = 0.05;

/// A normal prior decides by itself when the nearest candidate's normal is within this
/// fraction of the angle to the next one's.
pub const PRIOR_DECIDES: f64 = 0.5;

/// One candidate of the decomposition: X_cur = R X_des + t, n*.X_des = d* (desired frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PartialPose {
    /// Rotation cR_c* (det +1).
    pub rotation: Matrix3<f64>,
    /// t / d*.
    pub t_over_d: Vector3<f64>,
    /// Unit normal n* of the reference plane in the desired frame; zero for a pure rotation
    /// without a prior (undefined).
    pub normal: Vector3<f64>,
}

impl PartialPose {
    /// Identity rotation, zero translation, undefined (zero) normal: the filler of unused slots.
    pub fn identity() -> Self {
        Self {
            rotation: Matrix3::identity(),
            t_over_d: Vector3::zeros(),
            normal: Vector3::zeros(),
        }
    }

    /// The normal in the current frame, n = R n*.
    pub fn current_normal(&self) -> Vector3<f64> {
        self.rotation * self.normal
    }

    /// r = d/d* = 1 + n*^T R^T t/d* = 1 + n^T t/d* (Malis eq. 37; the text prints R where
    /// R^T is needed for X_cur = R X_des + t: d = n.X_cur with n = R n*). Equal to det H_e.
    pub fn distance_ratio(&self) -> f64 {
        1.0 + self.current_normal().dot(&self.t_over_d)
    }

    /// rho = Z/d* = r / (n^T m) of a current normalised point m on the reference plane
    /// (Malis eq. 38, n = R n* in the current frame).
    ///
    /// Errors: the normal is undefined (pure rotation without a prior) or the point's ray does
    /// not meet the plane in front of the camera (`Degenerate`), non-finite input (`NotFinite`).
    pub fn rho(&self, r: f64, m_cur: &Vector2<f64>) -> Result<f64> {
        if !(r.is_finite() && m_cur.x.is_finite() && m_cur.y.is_finite()) {
            return Err(GeometryError::NotFinite { index: 0 });
        }
        if self.normal.norm_squared() < 0.25 {
            return Err(GeometryError::Degenerate {
                reason: "normal undefined (pure rotation)",
            });
        }
        let n = self.current_normal();
        let nm = n.x * m_cur.x + n.y * m_cur.y + n.z;
        let rho = r / nm;
        if !(nm > 0.0 && rho > 0.0 && rho.is_finite()) {
            return Err(GeometryError::Degenerate {
                reason: "point ray misses the plane",
            });
        }
        Ok(rho)
    }
}

/// All candidates, the chosen one, and the scaled structure.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decomposition {
    /// The algebraic solutions with det R = +1: `candidates[..count]`.
    pub candidates: [PartialPose; 4],
    /// 4 in general, 2 when two singular values are exactly equal, 1 for a pure rotation.
    pub count: usize,
    /// `in_front[i]`: every point is in front of both cameras for candidate i
    /// (n*^T m* > 0 and n^T m > 0, i.e. the plane is seen from its positive side).
    pub in_front: [bool; 4],
    /// The candidate retained: the one in front closest to the normal prior, or the only one
    /// in front; `None` when two different candidates remain and no prior was given.
    pub chosen: Option<usize>,
    /// t = 0: the normal is unobservable (see the module documentation). Also set by
    /// [`decompose_estimate`] for a translation the homography does not resolve
    /// ([`UNRESOLVED_TRANSLATION_GAP`]).
    pub pure_rotation: bool,
    /// det of the normalised H_e = r = d/d* (Malis eq. 37).
    pub det_h: f64,
    /// The normalised H_e (middle singular value 1, det > 0) the candidates decompose.
    pub h_normalized: Matrix3<f64>,
}

impl Decomposition {
    /// The chosen candidate, if any.
    pub fn chosen_pose(&self) -> Option<&PartialPose> {
        self.chosen.map(|i| &self.candidates[i])
    }

    /// Candidates that pass the in-front test.
    pub fn visible_count(&self) -> usize {
        self.in_front[..self.count].iter().filter(|&&v| v).count()
    }
}

/// Z/Z* of a point of the reference plane: from Z m_cur = Z* H_e m_des (Malis eq. 12 with
/// epsilon = 0), the least-squares scale (m_cur^T H_e m_des) / (m_cur^T m_cur), exact on
/// noise-free data. `h_e` must be the normalised Euclidean homography (H = R + t n^T / d*).
///
/// Errors: non-finite input (`NotFinite`), a non-positive ratio (`Degenerate`: the point would
/// be behind one of the cameras).
pub fn depth_ratio(h_e: &Matrix3<f64>, m_des: &Vector2<f64>, m_cur: &Vector2<f64>) -> Result<f64> {
    let q = h_e * Vector3::new(m_des.x, m_des.y, 1.0);
    let m = Vector3::new(m_cur.x, m_cur.y, 1.0);
    let ratio = m.dot(&q) / m.norm_squared();
    if !ratio.is_finite() {
        return Err(GeometryError::NotFinite { index: 0 });
    }
    if ratio <= 0.0 {
        return Err(GeometryError::Degenerate {
            reason: "point behind a camera (Z/Z* <= 0)",
        });
    }
    Ok(ratio)
}

/// Decomposes `h_e` (any scale) into its candidates, tests them against the points
/// (normalised coordinates, `desired[i]` <-> `current[i]`, at least one pair) and chooses one.
///
/// The in-front test asks every given ray to meet the reference plane in front of both
/// cameras, so pass points of that plane: all points of a planar target; for HL/VP/EL on a
/// non-planar target, the three reference points (the ray of a point far off the plane may
/// miss it, and would reject the true candidate).
///
/// Errors: mismatched lengths, no point, more than [`MAX_POINTS`], a non-finite value
/// (`NotFinite`; index = point, or 0 for H), a singular H (`Degenerate`), a zero or
/// non-finite prior (`InvalidNormalPrior`, as `homography::estimate` gives for the same prior),
/// or no candidate with all points in front (`NoValidDecomposition`).
pub fn decompose(
    h_e: &Matrix3<f64>,
    desired: &[Vector2<f64>],
    current: &[Vector2<f64>],
    normal_prior: Option<&Vector3<f64>>,
) -> Result<Decomposition> {
    check_points(desired, current)?;
    // Any finite non-zero scale, 1e-300 or 1e300 alike (`unit_vector`).
    let prior = normal_prior.map(valid_normal_prior).transpose()?;
    let (mut out, svd) = normalized(h_e)?;
    let (d1, d2, d3) = (
        svd.singular_values[0],
        svd.singular_values[1],
        svd.singular_values[2],
    );
    if d1 - d3 <= PURE_ROTATION_GAP * d2 {
        return pure_rotation(out, &svd, prior, desired, current);
    }

    // Gaps as products (d1 - d2)(d1 + d2): no cancellation when the singular values are close.
    let span = (d1 - d3) * (d1 + d3);
    let x1 = (((d1 - d2) * (d1 + d2)) / span).max(0.0).sqrt();
    let x3 = (((d2 - d3) * (d2 + d3)) / span).max(0.0).sqrt();
    let (u, v) = (svd.u, svd.v);
    let signs: &[(f64, f64)] = if x1 == 0.0 || x3 == 0.0 {
        // A double singular value: n' = +-e3 or +-e1, only the overall sign remains.
        &[(1.0, 1.0), (-1.0, -1.0)]
    } else {
        &[(1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0)]
    };
    for &(e1, e3) in signs {
        let (n1, n3) = (e1 * x1, e3 * x3);
        let sin = (d1 - d3) * n1 * n3 / d2;
        let cos = (d1 * n3 * n3 + d3 * n1 * n1) / d2;
        let r_prime = Matrix3::new(cos, 0.0, -sin, 0.0, 1.0, 0.0, sin, 0.0, cos);
        let mut rotation = u * r_prime * v.transpose();
        if rotation.determinant() < 0.0 {
            // U, V are orthogonal with det U = det V (det H > 0), so this cannot happen
            // unless rounding flipped a near-zero sign; keep det R = +1 by construction.
            rotation = -rotation;
        }
        let t_over_d = u * Vector3::new((d1 - d3) * n1, 0.0, -(d1 - d3) * n3);
        let normal = v * Vector3::new(n1, 0.0, n3);
        let k = out.count;
        out.candidates[k] = PartialPose {
            rotation,
            t_over_d,
            normal,
        };
        out.in_front[k] = in_front(&out.candidates[k], desired, current);
        out.count += 1;
    }

    out.chosen = choose(&out, prior.as_ref());
    if out.visible_count() == 0 {
        return Err(GeometryError::NoValidDecomposition);
    }
    Ok(out)
}

/// The decomposition of `h_e` before its candidates (H normalised: middle singular value 1,
/// det > 0) and the SVD of that H. One SVD serves both the normalisation (as in
/// `normalize_euclidean`) and the decomposition: scaling H by k = sign(det H) / s2 scales the
/// singular values by 1/s2 and, when the sign flips, U by -1. (Inlined: out of line, its
/// answer returned by value cost `decompose` 53 more instructions per HL + decomposition at
/// N = 12, `hl_count`; inlined, 75 fewer than before this function was split out.)
#[inline(always)]
fn normalized(h_e: &Matrix3<f64>) -> Result<(Decomposition, Svd3)> {
    let raw = svd3(h_e)?;
    let sigma = raw.singular_values;
    if !(sigma[2] > 1e-12 * sigma[0]) {
        return Err(GeometryError::Degenerate {
            reason: "homography is singular",
        });
    }
    let sign = if h_e.determinant() > 0.0 { 1.0 } else { -1.0 };
    let h = h_e * (sign / sigma[1]);
    let svd = Svd3 {
        u: raw.u * sign,
        singular_values: sigma / sigma[1],
        v: raw.v,
    };
    let out = Decomposition {
        candidates: [PartialPose::identity(); 4],
        count: 0,
        in_front: [false; 4],
        chosen: None,
        pure_rotation: false,
        det_h: h.determinant(),
        h_normalized: h,
    };
    Ok((out, svd))
}

/// The pure-rotation answer for the H of `out` (its SVD `svd`): H = R, the polar factor
/// U V^T, with t = 0 and n* the prior (zero without one). `NoValidDecomposition` unless it puts
/// every point in front of both cameras.
fn pure_rotation(
    mut out: Decomposition,
    svd: &Svd3,
    prior: Option<Vector3<f64>>,
    desired: &[Vector2<f64>],
    current: &[Vector2<f64>],
) -> Result<Decomposition> {
    let rotation = svd.u * svd.v.transpose();
    out.pure_rotation = true;
    out.count = 1;
    out.candidates[0] = PartialPose {
        rotation,
        t_over_d: Vector3::zeros(),
        normal: prior.unwrap_or_else(Vector3::zeros),
    };
    // In front of both cameras: Z/Z* = m^T R m* / |m|^2 > 0 for every point.
    out.in_front[0] = desired.iter().zip(current).all(|(d, c)| {
        let q = rotation * Vector3::new(d.x, d.y, 1.0);
        q.x * c.x + q.y * c.y + q.z > 0.0
    });
    if !out.in_front[0] {
        return Err(GeometryError::NoValidDecomposition);
    }
    out.chosen = Some(0);
    Ok(out)
}

/// Below this gap d1 - d3 of the normalised H (|t|/d* below ~5%), a homography none of whose
/// candidates puts the points in front is taken for a translation the images do not resolve,
/// and [`decompose_estimate`] answers with the pure rotation (when that puts them in front).
///
/// Why: as t -> 0 the normal n* becomes unobservable (its error grows as the noise of H over the
/// gap), so near the goal under pixel noise every candidate's plane can miss a ray: with 1 px of
/// noise on the 6-point planar target of `daemon/tests/cycle_safety.rs` held 0.2 mm from the goal
/// (|t|/d* = 3e-4), 6 of 5000 DLT homographies had no candidate in front, at gaps of 0.006-0.015,
/// and the daemon sent a zero screw with `EstimationFailed` for each. Beyond this gap the normal
/// is resolved well enough that the true candidate passes the test (a translation of 5% of d* and
/// H noisy to 1% tilt it by ~10 deg), so a homography without one stays an error.
pub const UNRESOLVED_TRANSLATION_GAP: f64 = 0.05;

/// [`decompose`] of a [`HomographyEstimate`], and when the estimator found parallax (it reports
/// an epipole: HL or VP on a non-planar target) the candidates in front told apart by the
/// points off the plane: the one whose E = [t]x R explains all the points clearly better
/// ([`EPIPOLAR_DECIDES`]) is chosen, the normal prior deciding otherwise.
///
/// Why: the two candidates of a plane's homography explain the plane's points equally well,
/// but only the true one has the epipolar geometry of the others (Malis eq. 16-19). A normal
/// prior alone picks the twin when the estimated plane is noisy (three reference points,
/// small parallax): under pure translation (`viservo compare-estimators --seed 4`, true normal
/// as the prior), the refined HL's rotation error at N = 8 / 10 went from 15.2 / 14.8 deg median
/// and 127 / 118 deg max to 12.6 / 12.9 and 55 / 28 with this test, and no HL figure of seeds
/// 1-6 got worse by more than 2% (one: a mean absolute deviation, 5.12 -> 5.24 deg; measured
/// before the F-test of `hl/refine.rs`, which changed the refined answers at small N). Neither
/// rule alone was safe: with the epipolar fit before the prior, generic and planar samples at
/// N = 8-12 reached 64-68 deg (a falsely detected parallax on a planar target, or at N = 8
/// four points off the plane, let the twin fit best); so a prior that clearly prefers one
/// candidate ([`PRIOR_DECIDES`]) is kept, and only an indecisive or absent prior is overruled.
/// The points serve both tests: the in-front test of [`decompose`] and the epipolar fit,
/// which needs points off the plane. Before both, a candidate that fits the epipolar geometry
/// far better than every other ([`EPIPOLAR_OVERRULES`]) but fails the in-front test on a
/// point off the plane is chosen (`overruled_by_epipolar_fit`).
///
/// Last, a homography with no candidate in front (and none overruled) whose gap is below
/// [`UNRESOLVED_TRANSLATION_GAP`] is answered with its pure rotation (`pure_rotation = true`):
/// near the goal the noise of H can tilt every candidate's plane away from a ray.
///
/// Errors: those of [`decompose`], `NoValidDecomposition` only above that gap (or when even
/// the pure rotation leaves a point behind a camera).
pub fn decompose_estimate(
    estimate: &HomographyEstimate,
    desired: &[Vector2<f64>],
    current: &[Vector2<f64>],
    normal_prior: Option<&Vector3<f64>>,
) -> Result<Decomposition> {
    let all = decompose(&estimate.h, desired, current, normal_prior);
    if let Some(dec) = overruled_by_epipolar_fit(estimate, &all, desired, current, normal_prior) {
        return Ok(dec);
    }
    let mut dec = match all {
        Err(GeometryError::NoValidDecomposition) => {
            unresolved_translation(&estimate.h, desired, current, normal_prior)?
        }
        other => other?,
    };
    let prior_decides = normal_prior.is_some_and(|p| prior_is_decisive(&dec, p));
    if estimate.epipole.is_some() && !dec.pure_rotation && !prior_decides {
        let visible = dec.in_front;
        if let Some(i) = choose_by_epipolar_fit(
            &dec,
            &visible,
            |_, k| visible[k],
            desired,
            current,
            EPIPOLAR_DECIDES,
        ) {
            dec.chosen = Some(i);
        }
    }
    Ok(dec)
}

/// The pure rotation of `h_e` when its gap is below [`UNRESOLVED_TRANSLATION_GAP`]
/// (`NoValidDecomposition` otherwise): for [`decompose_estimate`], once [`decompose`] found no
/// candidate in front and no epipolar fit overruled it.
fn unresolved_translation(
    h_e: &Matrix3<f64>,
    desired: &[Vector2<f64>],
    current: &[Vector2<f64>],
    normal_prior: Option<&Vector3<f64>>,
) -> Result<Decomposition> {
    let (out, svd) = normalized(h_e)?;
    let d = svd.singular_values;
    if !(d[0] - d[2] <= UNRESOLVED_TRANSLATION_GAP * d[1]) {
        return Err(GeometryError::NoValidDecomposition);
    }
    let prior = normal_prior.and_then(unit_vector);
    pure_rotation(out, &svd, prior, desired, current)
}

/// With parallax, the decomposition tested on the reference points alone (the rays of the
/// points off the plane need not meet it, and with a noisy normal some of the true
/// candidate's do not), when one of its candidates in front has a Sampson cost over all
/// points below [`EPIPOLAR_OVERRULES`] times that of every candidate of another rotation and
/// the usual test of all points rejected it; its `in_front` then refers to the reference
/// points. None otherwise (and for an error other than no candidate in front: the caller
/// returns it).
///
/// Why: under pure translation at N = 8-10 (`viservo compare-estimators`, seeds 1-6) HL's
/// refined motion had a quarter to a tenth of the true motion's cost, its twin 3-30 times
/// the true cost, and the twin was chosen because a point or two of the refined motion's
/// rays missed the plane: 10 HL figures better by more than 10% (seed 1, N = 8: the rotation's
/// median 13.0 -> 10.6 deg), none worse by more than 2%. The prior is not overruled: at
/// N = 8 on the generic displacement the twin of the true motion can fit best.
fn overruled_by_epipolar_fit(
    estimate: &HomographyEstimate,
    all: &Result<Decomposition>,
    desired: &[Vector2<f64>],
    current: &[Vector2<f64>],
    normal_prior: Option<&Vector3<f64>>,
) -> Option<Decomposition> {
    if !matches!(all, Ok(_) | Err(GeometryError::NoValidDecomposition)) {
        return None;
    }
    let refs = estimate
        .reference_points
        .filter(|_| estimate.epipole.is_some())?;
    if refs.iter().any(|&i| i >= desired.len()) {
        return None;
    }
    let (ref_des, ref_cur) = (refs.map(|i| desired[i]), refs.map(|i| current[i]));
    // The candidates depend on H alone: only the in-front test is redone, on the reference
    // points (the decomposition itself only when no candidate passed the test of all points).
    let mut dec = match all {
        Ok(a) => *a,
        Err(_) => decompose(&estimate.h, &ref_des, &ref_cur, normal_prior).ok()?,
    };
    if dec.pure_rotation {
        return None;
    }
    let visible_all = all.as_ref().map_or([false; 4], |a| a.in_front);
    for k in 0..dec.count {
        dec.in_front[k] = in_front(&dec.candidates[k], &ref_des, &ref_cur);
    }
    if (0..dec.count).all(|k| visible_all[k] || !dec.in_front[k]) {
        return None; // no candidate that only the points off the plane rejected
    }
    // Against every candidate of another rotation, in front or not: the winner must stand out
    // by its fit alone (it may be the only one with the reference points in front). The
    // candidate (R, -t/d*, -n*) has the same E up to sign, hence the same cost.
    let rotations = dec.candidates.map(|c| c.rotation);
    let other_rotation = |a: usize, b: usize| (rotations[a] - rotations[b]).norm() > 1e-9;
    let contenders = dec.in_front;
    let i = choose_by_epipolar_fit(
        &dec,
        &contenders,
        other_rotation,
        desired,
        current,
        EPIPOLAR_OVERRULES,
    )?;
    if visible_all[i] {
        return None; // in front of every point: the usual rules apply
    }
    dec.chosen = Some(i);
    Some(dec)
}

/// The prior tells the visible candidates apart: the angle from it to the nearest candidate's
/// normal is below [`PRIOR_DECIDES`] times the angle to every other's.
fn prior_is_decisive(out: &Decomposition, prior: &Vector3<f64>) -> bool {
    // `decompose` has accepted the prior, so it has a direction.
    let Some(p) = unit_vector(prior) else {
        return false;
    };
    let mut angles = [f64::INFINITY; 4];
    for i in (0..out.count).filter(|&i| out.in_front[i]) {
        angles[i] = out.candidates[i].normal.dot(&p).clamp(-1.0, 1.0).acos();
    }
    angles.sort_unstable_by(f64::total_cmp);
    !angles[1].is_finite() || angles[0] < PRIOR_DECIDES * angles[1]
}

fn check_points(desired: &[Vector2<f64>], current: &[Vector2<f64>]) -> Result<()> {
    if desired.len() != current.len() {
        return Err(GeometryError::LengthMismatch {
            desired: desired.len(),
            current: current.len(),
        });
    }
    if desired.is_empty() {
        return Err(GeometryError::TooFewPoints { needed: 1, got: 0 });
    }
    if desired.len() > MAX_POINTS {
        return Err(GeometryError::TooManyPoints {
            max: MAX_POINTS,
            got: desired.len(),
        });
    }
    for (i, (d, c)) in desired.iter().zip(current).enumerate() {
        if !(d.x.is_finite() && d.y.is_finite() && c.x.is_finite() && c.y.is_finite()) {
            return Err(GeometryError::NotFinite { index: i });
        }
    }
    Ok(())
}

/// Every desired ray meets the plane in front of C* (n*^T m* = d*/Z* > 0) and every current
/// ray in front of C (n^T m = d/Z > 0, n = R n*).
fn in_front(c: &PartialPose, desired: &[Vector2<f64>], current: &[Vector2<f64>]) -> bool {
    let n_star = c.normal;
    let n = c.current_normal();
    desired.iter().zip(current).all(|(d, m)| {
        n_star.x * d.x + n_star.y * d.y + n_star.z > 0.0 && n.x * m.x + n.y * m.y + n.z > 0.0
    })
}

fn choose(out: &Decomposition, prior: Option<&Vector3<f64>>) -> Option<usize> {
    let visible = || (0..out.count).filter(|&i| out.in_front[i]);
    match prior {
        Some(p) => visible().max_by(|&a, &b| {
            let (da, db) = (
                out.candidates[a].normal.dot(p),
                out.candidates[b].normal.dot(p),
            );
            da.total_cmp(&db)
        }),
        None => {
            let first = visible().next()?;
            let a = &out.candidates[first];
            let all_same = visible().all(|i| {
                let b = &out.candidates[i];
                (a.normal - b.normal).norm() <= SAME_SOLUTION_TOL
                    && (a.t_over_d - b.t_over_d).norm() <= SAME_SOLUTION_TOL
            });
            all_same.then_some(first)
        }
    }
}

/// The contender whose E = [t]x R has the smallest Sampson cost over all points
/// (Hartley-Zisserman eq. 11.9), when that cost is below `ratio` times that of every other
/// candidate `rival(best, k)` admits; None otherwise (no rival, or no parallax to tell them
/// apart). The usual rule: the visible candidates against each other, [`EPIPOLAR_DECIDES`].
fn choose_by_epipolar_fit(
    out: &Decomposition,
    contenders: &[bool; 4],
    rival: impl Fn(usize, usize) -> bool,
    desired: &[Vector2<f64>],
    current: &[Vector2<f64>],
    ratio: f64,
) -> Option<usize> {
    let cost = |i: usize| {
        let c = &out.candidates[i];
        let e = crate::so3::skew(&c.t_over_d) * c.rotation;
        desired
            .iter()
            .zip(current)
            .map(|(d, m)| sampson_error(&e, &d.push(1.0), &m.push(1.0)))
            .sum::<f64>()
    };
    // Each cost at most once: the contenders', then the rivals' not yet known.
    let mut costs = [f64::NAN; 4];
    for i in (0..out.count).filter(|&i| contenders[i]) {
        costs[i] = cost(i);
    }
    let best = (0..out.count)
        .filter(|&i| contenders[i])
        .min_by(|&a, &b| costs[a].total_cmp(&costs[b]))?;
    let runner_up = (0..out.count)
        .filter(|&i| i != best && rival(best, i))
        .map(|i| if contenders[i] { costs[i] } else { cost(i) })
        .fold(f64::INFINITY, f64::min);
    (runner_up.is_finite() && costs[best] < ratio * runner_up).then_some(best)
}
