//! The closed-form Mezouar-Chaumette plan (Sec. 3-5): from the initial and desired images, the
//! collineation path G(t), the epipole path gamma(t), the image trajectories s*(t) (eq. 27-29),
//! their time derivatives (eq. 36) and the planned depths Z*(t) = d-hat rho*(t) (eq. 34).
//! The same sampler serves the piecewise relay plan (Sec. 7), which is a sequence of segments.

use nalgebra::{Matrix3, SymmetricEigen, Vector2, Vector3};
use viservo_geometry::{decompose, homography, CameraIntrinsics};

use super::collineation::{
    collineation_log, double_eigenvalue, rank_one_scale, unit_determinant, CollineationState,
    Segment, Waypoint,
};
use super::spec::{Criterion, GinfSource, PathForm, PlanContext};
use super::{Plan, PlannedSample};
use crate::error::ControlError;

/// The per-point constants of eq. 27 and eq. 34: x_i* (desired pixels), tau_i, rho_i* = Z_i*/d*.
#[derive(Debug, Clone, PartialEq)]
pub struct PointModel {
    pub desired: Vec<Vector3<f64>>,
    pub tau: Vec<f64>,
    pub rho_desired: Vec<f64>,
}

/// A plan made of collineation segments, each run with the time law q of `criterion`
/// (two images: one segment; relay images: one per pair).
#[derive(Debug, Clone)]
pub struct CollineationPlan {
    segments: Vec<Segment>,
    /// Segment boundaries in seconds: `times[0] = 0`, `times[segments.len()] = duration`.
    times: Vec<f64>,
    criterion: Criterion,
    points: PointModel,
    camera_estimate: CameraIntrinsics,
    depth_estimate: f64,
}

impl CollineationPlan {
    /// Checks the pieces and builds the plan. `times` has one more entry than `segments`,
    /// starts at 0 and increases strictly.
    pub fn new(
        segments: Vec<Segment>,
        times: Vec<f64>,
        criterion: Criterion,
        points: PointModel,
        camera_estimate: CameraIntrinsics,
        depth_estimate: f64,
    ) -> Result<Self, ControlError> {
        if segments.is_empty() || times.len() != segments.len() + 1 {
            return Err(ControlError::Planner {
                reason: "one more time than segments is needed",
            });
        }
        if times[0] != 0.0
            || times.windows(2).any(|w| {
                w[1].partial_cmp(&w[0]) != Some(std::cmp::Ordering::Greater) || !w[1].is_finite()
            })
        {
            return Err(ControlError::InvalidParameter {
                name: "planner.duration",
                reason: "segment times must start at 0 and increase",
            });
        }
        let n = points.desired.len();
        if points.tau.len() != n
            || points.rho_desired.len() != n
            || n > viservo_geometry::MAX_POINTS
        {
            return Err(ControlError::Planner {
                reason: "inconsistent point model",
            });
        }
        if !(depth_estimate.is_finite() && depth_estimate > 0.0) {
            return Err(ControlError::InvalidParameter {
                name: "depth_estimate",
                reason: "must be finite and > 0",
            });
        }
        Ok(Self {
            segments,
            times,
            criterion,
            points,
            camera_estimate,
            depth_estimate,
        })
    }

    /// The segment index, q, and dq/dt at time t (clamped to [0, duration]).
    fn locate(&self, t: f64) -> (usize, f64, f64) {
        let last = self.segments.len() - 1;
        let t = t.clamp(0.0, self.times[last + 1]);
        let mut k = 0;
        while k < last && t >= self.times[k + 1] {
            k += 1;
        }
        let span = self.times[k + 1] - self.times[k];
        let tau = ((t - self.times[k]) / span).clamp(0.0, 1.0);
        let (q, dq) = self.criterion.profile(tau);
        (k, q, dq / span)
    }

    /// G(t), gamma(t) and their TIME derivatives (the derivatives are zero once finished).
    pub fn state(&self, t: f64) -> CollineationState {
        let (k, q, qdot) = self.locate(t);
        let mut st = self.segments[k].at(q);
        let qdot = if t >= self.duration() { 0.0 } else { qdot };
        st.dg *= qdot;
        st.depipole *= qdot;
        st
    }

    /// Segment boundaries in seconds (the relay images are reached at these times).
    pub fn segment_times(&self) -> &[f64] {
        &self.times
    }

    /// The per-point constants.
    pub fn points(&self) -> &PointModel {
        &self.points
    }

    /// The planned pixels x_i*(t) through the collineation path (eq. 27, 29), for tests.
    pub fn pixel(&self, t: f64, i: usize) -> Option<Vector2<f64>> {
        let st = self.state(t);
        let h = st.g * self.points.desired.get(i)? + st.epipole * self.points.tau[i];
        (h.z > 0.0).then(|| Vector2::new(h.x / h.z, h.y / h.z))
    }
}

impl Plan for CollineationPlan {
    fn duration(&self) -> f64 {
        self.times[self.times.len() - 1]
    }

    /// s*(t) (eq. 27-29), ds*/dt (eq. 36, with dG/dt and dgamma/dt of the chosen form) and
    /// Z*(t) = d-hat rho_i*(t) with rho_i*(t) = alpha_i(t) rho_i* (alpha_i = Z_i(t)/Z_i* is the
    /// third component of h_i because G is at the Euclidean scale det M = 1): this is eq. 34
    /// evaluated from the plan's own quantities. No allocation.
    fn sample(&self, t: f64, out: &mut PlannedSample) -> Result<(), ControlError> {
        if !t.is_finite() {
            return Err(ControlError::Planner {
                reason: "sample time is not finite",
            });
        }
        let st = self.state(t);
        let cam = &self.camera_estimate;
        let n = self.points.desired.len();
        for i in 0..n {
            let xd = &self.points.desired[i];
            let tau = self.points.tau[i];
            let h = st.g * xd + st.epipole * tau;
            let dh = st.dg * xd + st.depipole * tau;
            let alpha = h.z;
            if !(alpha.is_finite() && alpha > 0.0) {
                return Err(ControlError::BehindCamera { index: i });
            }
            let px = Vector2::new(h.x / alpha, h.y / alpha);
            // Eq. 36: dx/dt = (dh/dt - (dalpha/dt) x) / alpha.
            let dpx = Vector2::new(dh.x - dh.z * px.x, dh.y - dh.z * px.y) / alpha;
            out.s[i] = cam.pixel_to_normalized(&px);
            let dy = dpx.y / cam.fy;
            out.s_dot[i] = Vector2::new((dpx.x - cam.skew * dy) / cam.fx, dy);
            out.depth[i] = self.depth_estimate * self.points.rho_desired[i] * alpha;
        }
        out.n = n;
        out.finished = t >= self.duration();
        Ok(())
    }
}

/// Result of reading the initial and desired images.
#[derive(Debug, Clone, PartialEq)]
pub struct ImageSetup {
    pub start: Waypoint,
    pub points: PointModel,
}

/// G0 (pixels), the decomposition of H-hat, and the desired and current points normalised
/// with K-hat.
type EstimatedCollineation = (
    Matrix3<f64>,
    decompose::Decomposition,
    Vec<Vector2<f64>>,
    Vec<Vector2<f64>>,
);

/// H-hat, and the desired and current points normalised with K-hat.
type NormalisedHomography = (Matrix3<f64>, Vec<Vector2<f64>>, Vec<Vector2<f64>>);

/// The homography of the reference plane in K-hat-normalised coordinates (H-hat = K-hat^-1 G
/// K-hat, at the estimator's scale), with the desired and current points normalised with K-hat.
/// `calibrated: false` when K-hat is known to be wrong (the self-calibration): HL is then the
/// paper's linear one, whose H is the collineation whatever K-hat (`HomographyOptions`).
fn estimate_homography(
    cam: &CameraIntrinsics,
    desired_px: &[Vector2<f64>],
    current_px: &[Vector2<f64>],
    reference_points: Option<[usize; 3]>,
    calibrated: bool,
) -> Result<NormalisedHomography, ControlError> {
    let md: Vec<Vector2<f64>> = desired_px
        .iter()
        .map(|p| cam.pixel_to_normalized(p))
        .collect();
    let mc: Vec<Vector2<f64>> = current_px
        .iter()
        .map(|p| cam.pixel_to_normalized(p))
        .collect();
    let opts = homography::HomographyOptions {
        reference_points,
        // Noise-free images are planar only when a homography transfers every point within
        // ~1e-6 (normalised); real noise calls for the scenario's reference points.
        planar_tolerance: 1e-6,
        calibrated,
        ..Default::default()
    };
    let est = homography::estimate(&md, &mc, &opts)?;
    Ok((est.h, md, mc))
}

/// The Euclidean-scaled collineation G0 (pixels) of the reference plane, estimated from the
/// images read with K-hat (H-hat = K-hat^-1 G K-hat), with its decomposition.
fn estimate_collineation(
    cam: &CameraIntrinsics,
    desired_px: &[Vector2<f64>],
    current_px: &[Vector2<f64>],
    reference_points: Option<[usize; 3]>,
) -> Result<EstimatedCollineation, ControlError> {
    let (h, md, mc) = estimate_homography(cam, desired_px, current_px, reference_points, true)?;
    let dec = decompose::decompose(&h, &md, &mc, None)?;
    let g0 = cam.matrix() * dec.h_normalized * cam.inverse_matrix();
    Ok((g0, dec, md, mc))
}

/// The epipole of the current image from the images alone: every point off the reference
/// plane sees its current position x_i, its plane transfer G0 x_i* and the epipole on one line
/// l_i = x_i x (H m_i*) (in K-hat-normalised coordinates, for conditioning); the epipole is the
/// least-squares common point of these lines. `None` when fewer than two independent lines
/// (a planar target, or a pure rotation).
///
/// A point whose parallax (distance of x_i to its plane transfer) is under `min_parallax`
/// (normalised units; the planner passes one pixel through K-hat) gives no line: on a planar
/// target measured with noise, those "lines" are noise and would pick the decomposition
/// candidate at random.
fn image_epipole(
    h: &Matrix3<f64>,
    md: &[Vector2<f64>],
    mc: &[Vector2<f64>],
    min_parallax: f64,
) -> Option<Vector3<f64>> {
    let mut scatter = Matrix3::zeros();
    let mut lines = 0usize;
    for (d, c) in md.iter().zip(mc) {
        let transfer = h * Vector3::new(d.x, d.y, 1.0);
        if transfer.z.abs() < f64::EPSILON {
            continue;
        }
        let parallax = (Vector2::new(transfer.x, transfer.y) / transfer.z - c).norm();
        if parallax.is_nan() || parallax < min_parallax {
            continue;
        }
        let l = Vector3::new(c.x, c.y, 1.0).cross(&transfer);
        scatter += l * l.transpose();
        lines += 1;
    }
    if lines < 2 {
        return None;
    }
    let eig = SymmetricEigen::new(scatter);
    let mut idx = [0usize, 1, 2];
    idx.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
    // Parallax lines of noise-free data are ~1e-2..1; rounding leaves ~1e-30 in the scatter.
    if eig.eigenvalues[idx[1]] < 1e-14 * md.len() as f64 {
        return None;
    }
    Some(eig.eigenvectors.column(idx[0]).into_owned())
}

/// tau_i of eq. 27 in least-squares form: x_i x (G0 x_i* + tau_i gamma0) = 0 solved over all
/// three components (the printed formula keeps only the first one).
fn point_tau(
    g0: &Matrix3<f64>,
    gamma0: &Vector3<f64>,
    xd: &Vector3<f64>,
    xc: &Vector3<f64>,
) -> f64 {
    let a = gamma0.cross(xc);
    let b = (g0 * xd).cross(xc);
    let aa = a.norm_squared();
    if aa < 1e-300 {
        0.0
    } else {
        -a.dot(&b) / aa
    }
}

/// Builds the start waypoint and the point constants from the two images (Sec. 2-4):
/// 1. G0 from the images (H-hat with K-hat, at the Euclidean scale);
/// 2. G_inf: from the Faugeras-Lustman decomposition with K-hat (`Estimated`), or K R0 K^-1
///    from the true camera (`True`, G0 then rescaled by the double eigenvalue of G_inf^-1 G0 so
///    that Phi0 = G0 - G_inf has rank one);
///    pure rotation (decomposition says t = 0): G_inf = G0 / det(G0)^(1/3) (eq. 23, Prop. 2);
///    pure translation (R = I): G_inf = I, G0 scaled by alpha0 of eq. 26 (Prop. 3);
/// 3. gamma0 from the images ([`image_epipole`]), else from Phi0's column space;
/// 4. w = n*^T K^-1 from Phi0 = gamma0 w (scale fixed by ||K-hat^T w|| = 1, i.e. a unit n-hat,
///    eq. 5-6), tau_i (eq. 27) and rho_i* = 1 / (tau_i + w x_i*) (from eq. 27 at t = 1; for a
///    point of the plane it is eq. 3, r / n^T m).
///
/// `SelfCalibrated` runs the same steps with the camera of [`self_calibrated_camera`].
pub fn image_setup(ctx: &PlanContext, ginf: GinfSource) -> Result<ImageSetup, ControlError> {
    match ginf {
        GinfSource::SelfCalibrated => match self_calibrated_camera(ctx)? {
            Some(cam) => image_setup_with(
                &PlanContext {
                    camera_estimate: cam,
                    ..ctx.clone()
                },
                GinfSource::Estimated,
            ),
            None => image_setup_with(ctx, GinfSource::Estimated),
        },
        _ => image_setup_with(ctx, ginf),
    }
}

/// K-hat with its focal lengths rescaled so that F = [e]x G0 of the two images becomes an
/// essential matrix (`selfcalib`): e is the epipole of the parallax of the points off the
/// reference plane ([`image_epipole`]), G0 the homography of the plane. `None` without
/// parallax (planar target, pure rotation) or when the focal lengths are not observable.
pub fn self_calibrated_camera(ctx: &PlanContext) -> Result<Option<CameraIntrinsics>, ControlError> {
    let cam = &ctx.camera_estimate;
    let (kh, khinv) = (cam.matrix(), cam.inverse_matrix());
    // The homography only: its decomposition with a wrong K-hat may fail, and F does not need
    // the Euclidean scale.
    let (h, md, mc) = estimate_homography(
        cam,
        &ctx.desired_pixels,
        &ctx.initial_pixels,
        ctx.reference_points,
        false,
    )?;
    let one_pixel = 1.0 / cam.fx.max(cam.fy);
    let Some(e) = image_epipole(&h, &md, &mc, one_pixel) else {
        return Ok(None);
    };
    let fundamental = (kh * e).cross_matrix() * kh * h * khinv;
    Ok(super::selfcalib::focal_scales(&fundamental, cam)
        .and_then(|(sx, sy)| super::selfcalib::scaled_camera(cam, sx, sy)))
}

fn image_setup_with(ctx: &PlanContext, ginf: GinfSource) -> Result<ImageSetup, ControlError> {
    let cam = &ctx.camera_estimate;
    let (kh, khinv) = (cam.matrix(), cam.inverse_matrix());
    let (mut g0, dec, md, mc) = estimate_collineation(
        cam,
        &ctx.desired_pixels,
        &ctx.initial_pixels,
        ctx.reference_points,
    )?;
    let h = khinv * g0 * kh;
    // One pixel of parallax through K-hat: less is within the noise of measured images.
    let one_pixel = 1.0 / cam.fx.max(cam.fy);
    let lines_epipole = image_epipole(&h, &md, &mc, one_pixel).map(|e| kh * e);
    // Prop. 2 and 3 need no G_inf: a pure rotation is recognised from the images by G0 being
    // similar to a rotation with no parallax, a pure translation by G0 - alpha0 I being of rank
    // one (both tests hold for any K-hat, unlike the decomposition's own flag).
    let pure_rotation =
        dec.pure_rotation || (lines_epipole.is_none() && collineation_log(&g0).is_ok());
    let pure_translation =
        !pure_rotation && rank_one_scale(&g0).is_some_and(|(_, score)| score < 1e-9);
    let g_inf = match ginf {
        GinfSource::True => {
            let k = &ctx.camera;
            let r0 = ctx.initial_pose.rotation * ctx.desired_pose.rotation.transpose();
            let gi = k.matrix() * r0 * k.inverse_matrix();
            let inv = gi.try_inverse().ok_or(ControlError::Planner {
                reason: "true G_inf is singular",
            })?;
            g0 /= double_eigenvalue(&(inv * g0))?;
            gi
        }
        GinfSource::Estimated | GinfSource::SelfCalibrated if pure_rotation => {
            // Eq. 23: K R0 K^-1 = G0 / det(G0)^(1/3); G0 itself is then at that scale.
            g0 = unit_determinant(&g0)?;
            g0
        }
        GinfSource::Estimated | GinfSource::SelfCalibrated if pure_translation => {
            g0 /= double_eigenvalue(&g0)?;
            Matrix3::identity()
        }
        GinfSource::Estimated | GinfSource::SelfCalibrated => {
            let pose = choose_candidate(&dec, lines_epipole.map(|e| khinv * e))?;
            kh * pose.rotation * khinv
        }
    };
    let phi0 = g0 - g_inf;
    let xd: Vec<Vector3<f64>> = ctx
        .desired_pixels
        .iter()
        .map(|p| Vector3::new(p.x, p.y, 1.0))
        .collect();
    let xc: Vec<Vector3<f64>> = ctx
        .initial_pixels
        .iter()
        .map(|p| Vector3::new(p.x, p.y, 1.0))
        .collect();
    let n = xd.len();
    if phi0.norm() <= 1e-10 * g_inf.norm() {
        // Pure rotation: no parallax, no depth information; Z* = d-hat for every point.
        let start = Waypoint {
            ginf: g_inf,
            phi: Matrix3::zeros(),
            epipole: Vector3::zeros(),
        };
        let points = PointModel {
            desired: xd,
            tau: vec![0.0; n],
            rho_desired: vec![1.0; n],
        };
        return Ok(ImageSetup { start, points });
    }
    let mut gamma0 = match lines_epipole {
        Some(e) => e,
        None => {
            let (mut best, mut j) = (0.0, 0);
            for c in 0..3 {
                if phi0.column(c).norm() > best {
                    best = phi0.column(c).norm();
                    j = c;
                }
            }
            phi0.column(j).into_owned()
        }
    };
    // Phi0 = sigma u v^T. n-hat^T = w K-hat must be a unit vector (eq. 5), which fixes |w|; the
    // epipole's scale then follows from |Phi0| = |gamma0| |w| (the image epipole may differ
    // from u by a small angle when G_inf is estimated with a wrong K-hat: keep its direction).
    let svd = phi0.svd(true, true);
    let (u, vt) = match (svd.u, svd.v_t) {
        (Some(u), Some(vt)) => (u, vt),
        _ => {
            return Err(ControlError::Planner {
                reason: "SVD of Phi0 failed",
            })
        }
    };
    let j = svd.singular_values.imax();
    let (sigma, u, v) = (
        svd.singular_values[j],
        u.column(j).into_owned(),
        vt.row(j).transpose(),
    );
    let scale = (kh.transpose() * v).norm();
    if !(scale.is_finite() && scale > 0.0) || gamma0.norm() == 0.0 {
        return Err(ControlError::Planner {
            reason: "the epipole is inconsistent with G0",
        });
    }
    let w = v / scale;
    let sign = if u.dot(&gamma0) < 0.0 { -1.0 } else { 1.0 };
    gamma0 *= sign * sigma * scale / gamma0.norm();
    let mut tau: Vec<f64> = (0..n)
        .map(|i| point_tau(&g0, &gamma0, &xd[i], &xc[i]))
        .collect();
    let mut inv_rho: Vec<f64> = (0..n).map(|i| tau[i] + w.dot(&xd[i])).collect();
    // (gamma0, w) and (-gamma0, -w) give the same Phi0: take the sign with the points in front.
    if inv_rho.iter().filter(|v| **v < 0.0).count() * 2 > n {
        gamma0 = -gamma0;
        tau.iter_mut().for_each(|t| *t = -*t);
        inv_rho.iter_mut().for_each(|r| *r = -*r);
    }
    let mut rho = Vec::with_capacity(n);
    for (i, ir) in inv_rho.iter().enumerate() {
        if !(ir.is_finite() && *ir > 0.0) {
            return Err(ControlError::BehindCamera { index: i });
        }
        rho.push(1.0 / ir);
    }
    let start = Waypoint {
        ginf: g_inf,
        phi: phi0,
        epipole: gamma0,
    };
    Ok(ImageSetup {
        start,
        points: PointModel {
            desired: xd,
            tau,
            rho_desired: rho,
        },
    })
}

/// The decomposition candidate to use: the chosen one, else (two candidates in front, pitfall 4)
/// the one whose t/d* points along the image epipole, else the one whose normal is closest to
/// the optical axis.
pub(crate) fn choose_candidate(
    dec: &decompose::Decomposition,
    epipole_normalised: Option<Vector3<f64>>,
) -> Result<decompose::PartialPose, ControlError> {
    if let Some(p) = dec.chosen_pose() {
        return Ok(*p);
    }
    let mut best: Option<(f64, usize)> = None;
    for i in 0..dec.count {
        if !dec.in_front[i] {
            continue;
        }
        let c = &dec.candidates[i];
        let score = match epipole_normalised {
            Some(e) => c.t_over_d.normalize().dot(&e.normalize()).abs(),
            None => c.normal.z,
        };
        if best.is_none_or(|(s, _)| score > s) {
            best = Some((score, i));
        }
    }
    best.map(|(_, i)| dec.candidates[i])
        .ok_or(ControlError::Geometry(
            viservo_geometry::GeometryError::NoValidDecomposition,
        ))
}

/// The closed-form plan between the initial and the desired image (Prop. 1-3, eq. 27-29).
pub fn build(
    ctx: &PlanContext,
    criterion: Criterion,
    form: PathForm,
    ginf: GinfSource,
    duration: f64,
) -> Result<CollineationPlan, ControlError> {
    let setup = image_setup(ctx, ginf)?;
    let segment = Segment::new(setup.start, Waypoint::goal(), form)?;
    CollineationPlan::new(
        vec![segment],
        vec![0.0, duration],
        criterion,
        setup.points,
        ctx.camera_estimate,
        ctx.depth_estimate,
    )
}
