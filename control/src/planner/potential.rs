//! Potential-field planning (Mezouar Sec. 8, eq. 40-41): the camera is pulled to the goal by an
//! attractive potential in SE(3) and pushed away from the image border (visibility) and from
//! the joint limits of the arm; the discretised path is projected into the image and
//! interpolated by a cubic B-spline, then tracked like the closed-form plan.
//!
//! Model-free, as in the paper: the scene is the scaled Euclidean reconstruction of the two
//! images (X_i* = d-hat rho_i* K-hat^-1 x_i*, eq. 3 / 27), the initial pose the one of the
//! collineation (R0 = K-hat^-1 G_inf K-hat, b0 = d-hat K-hat^-1 gamma0); no CAD model.
//!
//! Upsilon = (c*t_c, theta-u of c*R_c). The forces are expressed as camera-frame screws xi (the
//! gradient of V with respect to a displacement exp(xi) of the camera in its own frame):
//! - attractive V_a = (|c*t_c|^2 + |theta u|^2) / 2: F_a = -(R^T c*t_c, theta u) (the PBVS
//!   direction; L_w^T theta u = theta u);
//! - visibility V_s = sum over points and the four borders of Khatib's FIRAS barrier
//!   f(d) = (1/d - 1/d0)^2 / 2 for d < d0 (d: distance in pixels to the border), with
//!   d(pixel)/d(xi) = A L(x, y, Z) (A: the 2x2 part of K-hat, L: the point interaction matrix);
//! - joint limits V_q = sum over joints of the same barrier on the distance to each limit as a
//!   fraction of the range, with d q / d xi = J_c^+ (J_c: the camera Jacobian of the arm, J_c^+
//!   its damped least-squares inverse, `arm::damped_inverse`: the inverse away from
//!   singularities, bounded near them).
//!
//! The joints q_k are those the arm has at the planned camera pose: each step predicts
//! q + J_c^+ xi and corrects it by inverse kinematics onto bMc* c*Mc_k (`Arm::camera_ik`), so
//! the joint barrier acts on the arm's real joints (a first-order q += J_c^-1 xi drifts by
//! metres over the Sec. 8.2 path). The reconstruction is metric when d-hat* = d*.
//!
//! Total force F = F_a + gamma F_s + chi F_q (eq. 41); transition (eq. 40) on SE(3):
//! c*Mc_{k+1} = c*Mc_k exp(eps_k F / |F|), eps_k = min(step, |Upsilon_k|).

use nalgebra::{Matrix2, Vector2, Vector3, Vector6};
use viservo_geometry::se3::exp_map_direct;
use viservo_geometry::{so3, CameraIntrinsics, Pose};

use super::bspline::CubicBSpline;
use super::mezouar::image_setup;
use super::spec::{Criterion, GinfSource, PlanContext, PotentialSpec};
use super::{Plan, PlannedSample};
use crate::arm::{damped_inverse, Arm, Joints};
use crate::error::ControlError;
use crate::interaction::point_interaction;

/// The arm carrying the camera.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmMount {
    pub arm: Arm,
    pub initial_joints: Joints,
    /// eMc.
    pub hand_eye: Pose,
}

/// The scaled reconstruction the planner works on.
#[derive(Debug, Clone, PartialEq)]
pub struct Reconstruction {
    /// X_i* in the desired camera frame (metres, at the scale of d-hat*).
    pub points: Vec<Vector3<f64>>,
    /// c*Mc at the start.
    pub initial: Pose,
}

/// The scene and the start pose from the two images (see the module doc).
pub fn reconstruct(ctx: &PlanContext, ginf: GinfSource) -> Result<Reconstruction, ControlError> {
    if ginf == GinfSource::SelfCalibrated {
        // The reconstruction and the visibility potential below are in K-hat's frame.
        return Err(ControlError::InvalidParameter {
            name: "planner.ginf",
            reason: "\"selfcalibrated\" is implemented for the mezouar planner only",
        });
    }
    let setup = image_setup(ctx, ginf)?;
    let cam = &ctx.camera_estimate;
    let (kh, khinv) = (cam.matrix(), cam.inverse_matrix());
    let d = ctx.depth_estimate;
    let points = setup
        .points
        .desired
        .iter()
        .zip(&setup.points.rho_desired)
        .map(|(x, rho)| khinv * x * (d * rho))
        .collect();
    // R-hat = K-hat^-1 G_inf K-hat is a rotation when G_inf comes from the decomposition; with
    // a known G_inf and a wrong K-hat it is only similar to one: take the nearest rotation.
    let r = so3::orthonormalize(&(khinv * setup.start.ginf * kh));
    let b = khinv * setup.start.epipole * d;
    Ok(Reconstruction {
        points,
        initial: Pose::new(r, b).inverse(),
    })
}

/// Largest distance (metres, radians) between forward kinematics of the planned joints and
/// the planned camera pose.
pub const IK_TOLERANCE: f64 = 1e-9;

/// The discretised path: camera poses c*Mc and, with an arm, its joints (FK-consistent:
/// bMe(q_k) eMc = bMc* c*Mc_k within [`IK_TOLERANCE`], with bMc* = bMe(q_0) eMc (c*Mc_0)^-1).
#[derive(Debug, Clone, PartialEq)]
pub struct PotentialPath {
    pub poses: Vec<Pose>,
    pub joints: Vec<Joints>,
}

/// Khatib's FIRAS barrier f(d) = (1/d - 1/d0)^2 / 2 for 0 < d < d0: returns df/dd.
fn barrier_slope(d: f64, d0: f64) -> f64 {
    if d >= d0 {
        0.0
    } else {
        -(1.0 / d - 1.0 / d0) / (d * d)
    }
}

fn check_spec(spec: &PotentialSpec) -> Result<(), ControlError> {
    let bad = |name, reason| Err(ControlError::InvalidParameter { name, reason });
    if !(spec.step.is_finite() && spec.step > 0.0) {
        return bad("planner.potential.step", "must be finite and > 0");
    }
    if !(spec.visibility_gain.is_finite() && spec.visibility_gain >= 0.0) {
        return bad(
            "planner.potential.visibility_gain",
            "must be finite and >= 0",
        );
    }
    if !(spec.joint_gain.is_finite() && spec.joint_gain >= 0.0) {
        return bad("planner.potential.joint_gain", "must be finite and >= 0");
    }
    if !(spec.image_margin.is_finite() && spec.image_margin > 0.0) {
        return bad("planner.potential.image_margin", "must be finite and > 0");
    }
    if !(spec.joint_margin > 0.0 && spec.joint_margin < 0.5) {
        return bad("planner.potential.joint_margin", "must be in (0, 0.5)");
    }
    if spec.knots < 2 {
        return bad("planner.potential.knots", "at least 2");
    }
    Ok(())
}

/// Runs the transition equation (40) from the reconstruction's start to the goal.
pub fn descend(
    recon: &Reconstruction,
    cam: &CameraIntrinsics,
    image_size: (f64, f64),
    spec: &PotentialSpec,
    mount: Option<&ArmMount>,
) -> Result<PotentialPath, ControlError> {
    check_spec(spec)?;
    let (w, h) = image_size;
    let a = Matrix2::new(cam.fx, cam.skew, 0.0, cam.fy);
    let mut pose = recon.initial;
    let mut q = mount.map(|m| m.initial_joints).unwrap_or([0.0; 6]);
    // bMc* = bMc0 (c*Mc0)^-1: where the planned camera poses c*Mc_k sit in the arm's base.
    let mut b_m_desired = None;
    if let Some(m) = mount {
        m.arm.check_limits(&q)?;
        b_m_desired = Some(
            m.arm
                .camera_pose(&q, &m.hand_eye)
                .compose(&recon.initial.inverse()),
        );
    }
    let mut path = PotentialPath {
        poses: vec![pose],
        joints: vec![q],
    };
    for _ in 0..spec.max_steps {
        let t = pose.translation;
        let tu = so3::log(&pose.rotation);
        let dist = (t.norm_squared() + tu.norm_squared()).sqrt();
        if dist < 1e-9 {
            return Ok(path);
        }
        let rt = pose.rotation.transpose();
        let f_a = -stack(&(rt * t), &tu);
        // Visibility (the camera sees X_c = cMc* X*).
        let c_m_d = pose.inverse();
        let mut grad_s = Vector6::zeros();
        for (i, xd) in recon.points.iter().enumerate() {
            let xc = c_m_d.transform_point(xd);
            if xc.z <= 0.0 {
                return Err(ControlError::BehindCamera { index: i });
            }
            let m = Vector2::new(xc.x / xc.z, xc.y / xc.z);
            let px = cam.normalized_to_pixel(&m);
            let d = [px.x, w - px.x, px.y, h - px.y];
            if d.iter().any(|v| *v <= 0.0) {
                return Err(ControlError::Planner {
                    reason: "a point left the image during planning (raise visibility_gain)",
                });
            }
            let m0 = spec.image_margin;
            let g_px = Vector2::new(
                barrier_slope(d[0], m0) - barrier_slope(d[1], m0),
                barrier_slope(d[2], m0) - barrier_slope(d[3], m0),
            );
            if g_px != Vector2::zeros() {
                grad_s += (g_px.transpose() * a * point_interaction(m.x, m.y, xc.z)).transpose();
            }
        }
        let mut force = f_a - grad_s * spec.visibility_gain;
        // Joint limits (eq. 41's F_q), on joints q that the arm really has at `pose`.
        let mut jc_pinv = None;
        if let Some(mnt) = mount {
            let jc = mnt.arm.camera_jacobian(&q, &mnt.hand_eye);
            // Damped least squares (arm::damped_inverse): the exact inverse away from a
            // singularity, bounded near one.
            let pinv = damped_inverse(&jc);
            let mut grad_q = Vector6::zeros();
            for j in 0..6 {
                let (lo, hi) = mnt.arm.limits[j];
                let range = hi - lo;
                grad_q[j] = (barrier_slope((q[j] - lo) / range, spec.joint_margin)
                    - barrier_slope((hi - q[j]) / range, spec.joint_margin))
                    / range;
            }
            // dV_q/dxi = grad_q^T dq/dxi = grad_q^T J_c^+, so F_q = -J_c^+T grad_q.
            force -= pinv.transpose() * grad_q * spec.joint_gain;
            jc_pinv = Some(pinv);
        }
        let fnorm = force.norm();
        if !(fnorm.is_finite() && fnorm > 1e-12) {
            return Err(ControlError::Planner {
                reason: "the potential field has a local minimum",
            });
        }
        let mut xi = force * (spec.step.min(dist) / fnorm);
        // eps_k of eq. 40 is also shortened so that no point covers more than half its distance
        // to the border, and no joint more than half its distance to a limit, in one step: the
        // barriers then cannot be jumped over.
        let mut shrink = 1.0_f64;
        for xd in recon.points.iter() {
            let xc = c_m_d.transform_point(xd);
            let m = Vector2::new(xc.x / xc.z, xc.y / xc.z);
            let px = cam.normalized_to_pixel(&m);
            let dpx = a * point_interaction(m.x, m.y, xc.z) * xi;
            let room = px.x.min(w - px.x).min(px.y).min(h - px.y);
            let moved = dpx.abs().max();
            if moved > 0.5 * room {
                shrink = shrink.min(0.5 * room / moved);
            }
        }
        let mut dq = Vector6::zeros();
        if let (Some(mnt), Some(pinv)) = (mount, jc_pinv) {
            dq = pinv * xi;
            for j in 0..6 {
                let (lo, hi) = mnt.arm.limits[j];
                let room = (q[j] - lo).min(hi - q[j]);
                if dq[j].abs() > 0.5 * room {
                    shrink = shrink.min(0.5 * room / dq[j].abs());
                }
            }
        }
        if shrink < 1e-9 {
            return Err(ControlError::Planner {
                reason: "the potential field is stuck against a constraint",
            });
        }
        xi *= shrink;
        pose = pose.compose(&exp_map_direct(&xi, 1.0));
        if let (Some(mnt), Some(b_m_d)) = (mount, b_m_desired) {
            // First-order prediction q + J_c^+ xi, then corrected onto the planned pose by
            // inverse kinematics: FK(q_k) eMc is the planned camera pose b M c*  c*Mc_k at every
            // step (to IK_TOLERANCE), so the joint barrier acts on the arm's real joints.
            for j in 0..6 {
                q[j] += dq[j] * shrink;
            }
            q = mnt
                .arm
                .camera_ik(&q, &mnt.hand_eye, &b_m_d.compose(&pose), IK_TOLERANCE, 50)?;
            mnt.arm.check_limits(&q)?;
        }
        path.poses.push(pose);
        path.joints.push(q);
    }
    Err(ControlError::Planner {
        reason: "the potential field did not reach the goal in max_steps",
    })
}

fn stack(a: &Vector3<f64>, b: &Vector3<f64>) -> Vector6<f64> {
    Vector6::new(a.x, a.y, a.z, b.x, b.y, b.z)
}

/// The potential-field plan: the path's image trajectories and depths through a cubic B-spline,
/// run with the time law q of `criterion` over `duration`.
#[derive(Debug, Clone)]
pub struct PotentialPlan {
    spline: CubicBSpline,
    n: usize,
    duration: f64,
    criterion: Criterion,
    path: PotentialPath,
    knot_indices: Vec<usize>,
}

impl PotentialPlan {
    /// Builds the plan from a path (knots subsampled uniformly, the last pose always kept).
    pub fn from_path(
        recon: &Reconstruction,
        path: PotentialPath,
        knots: usize,
        criterion: Criterion,
        duration: f64,
    ) -> Result<Self, ControlError> {
        let steps = path.poses.len() - 1;
        let count = knots.clamp(2, steps.max(1) + 1);
        let knot_indices: Vec<usize> = (0..count)
            .map(|k| (k * steps + (count - 1) / 2) / (count - 1))
            .collect();
        let n = recon.points.len();
        let mut data = Vec::with_capacity(count * 3 * n);
        for &k in &knot_indices {
            let c_m_d = path.poses[k].inverse();
            for (i, xd) in recon.points.iter().enumerate() {
                let xc = c_m_d.transform_point(xd);
                if xc.z <= 0.0 {
                    return Err(ControlError::BehindCamera { index: i });
                }
                data.extend_from_slice(&[xc.x / xc.z, xc.y / xc.z, xc.z]);
            }
        }
        let spline = CubicBSpline::interpolate(&data, 3 * n)?;
        Ok(Self {
            spline,
            n,
            duration,
            criterion,
            path,
            knot_indices,
        })
    }

    /// The discretised path (all its steps).
    pub fn path(&self) -> &PotentialPath {
        &self.path
    }

    /// Which steps of the path are the spline's knots.
    pub fn knot_indices(&self) -> &[usize] {
        &self.knot_indices
    }
}

impl Plan for PotentialPlan {
    fn duration(&self) -> f64 {
        self.duration
    }

    fn sample(&self, t: f64, out: &mut PlannedSample) -> Result<(), ControlError> {
        if !t.is_finite() {
            return Err(ControlError::Planner {
                reason: "sample time is not finite",
            });
        }
        let tau = (t / self.duration).clamp(0.0, 1.0);
        let (q, dq) = self.criterion.profile(tau);
        let k = self.spline.intervals() as f64;
        let rate = if t >= self.duration {
            0.0
        } else {
            k * dq / self.duration
        };
        for i in 0..self.n {
            let (x, dx) = self.spline.eval_component(k * q, 3 * i);
            let (y, dy) = self.spline.eval_component(k * q, 3 * i + 1);
            let (z, _) = self.spline.eval_component(k * q, 3 * i + 2);
            if z.is_nan() || z <= 0.0 {
                return Err(ControlError::BehindCamera { index: i });
            }
            out.s[i] = Vector2::new(x, y);
            out.s_dot[i] = Vector2::new(dx, dy) * rate;
            out.depth[i] = z;
        }
        out.n = self.n;
        out.finished = t >= self.duration;
        Ok(())
    }
}

/// Builds the potential-field plan of a scenario.
pub fn build(
    ctx: &PlanContext,
    spec: &PotentialSpec,
    criterion: Criterion,
    ginf: GinfSource,
    duration: f64,
) -> Result<PotentialPlan, ControlError> {
    let recon = reconstruct(ctx, ginf)?;
    let mount = match &spec.arm {
        None => None,
        Some(a) => Some(ArmMount {
            arm: Arm::by_name(&a.model)?,
            initial_joints: a.initial_joints,
            hand_eye: match &a.hand_eye {
                Some(p) => p.to_pose("planner.potential.arm.hand_eye")?,
                None => Pose::identity(),
            },
        }),
    };
    let path = descend(
        &recon,
        &ctx.camera_estimate,
        ctx.image_size,
        spec,
        mount.as_ref(),
    )?;
    PotentialPlan::from_path(&recon, path, spec.knots, criterion, duration)
}
