//! A standard 6R arm: the Unimation PUMA 560 with standard Denavit-Hartenberg parameters and
//! joint limits as published in P. Corke's Robotics Toolbox (`mdl_puma560.m`, kinematics from
//! P. Corke and B. Armstrong-Helouvry, "A search for consensus among model parameters reported
//! for the PUMA 560 robot", ICRA 1994). Forward kinematics, the geometric Jacobian, and the
//! mapping of a camera screw to joint velocities for an eye-in-hand camera.
//!
//! Standard DH: T_{i-1,i} = Rz(q_i + offset_i) Tz(d_i) Tx(a_i) Rx(alpha_i). At q = 0 the
//! end-effector sits at (0.4521, -0.15005, 0.4318) m in the base frame (checked in the tests).

use nalgebra::{Matrix3, Matrix6, Vector3, Vector6};
use viservo_geometry::{so3, Pose};

use crate::error::ControlError;

/// One standard DH link (metres, radians).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DhLink {
    pub a: f64,
    pub alpha: f64,
    pub d: f64,
    pub offset: f64,
}

const FRAC_PI_2: f64 = std::f64::consts::FRAC_PI_2;
const DEG: f64 = std::f64::consts::PI / 180.0;

/// PUMA 560 standard DH table (Corke's mdl_puma560).
pub const PUMA560_DH: [DhLink; 6] = [
    DhLink {
        a: 0.0,
        alpha: FRAC_PI_2,
        d: 0.0,
        offset: 0.0,
    },
    DhLink {
        a: 0.4318,
        alpha: 0.0,
        d: 0.0,
        offset: 0.0,
    },
    DhLink {
        a: 0.0203,
        alpha: -FRAC_PI_2,
        d: 0.15005,
        offset: 0.0,
    },
    DhLink {
        a: 0.0,
        alpha: FRAC_PI_2,
        d: 0.4318,
        offset: 0.0,
    },
    DhLink {
        a: 0.0,
        alpha: -FRAC_PI_2,
        d: 0.0,
        offset: 0.0,
    },
    DhLink {
        a: 0.0,
        alpha: 0.0,
        d: 0.0,
        offset: 0.0,
    },
];

/// PUMA 560 joint limits (rad), `qlim` of Corke's mdl_puma560: [-160, 160], [-45, 225],
/// [-225, 45], [-110, 170], [-100, 100], [-266, 266] degrees.
pub const PUMA560_LIMITS: [(f64, f64); 6] = [
    (-160.0 * DEG, 160.0 * DEG),
    (-45.0 * DEG, 225.0 * DEG),
    (-225.0 * DEG, 45.0 * DEG),
    (-110.0 * DEG, 170.0 * DEG),
    (-100.0 * DEG, 100.0 * DEG),
    (-266.0 * DEG, 266.0 * DEG),
];

/// A 6R serial arm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Arm {
    pub links: [DhLink; 6],
    pub limits: [(f64, f64); 6],
}

/// Joint angles of a 6R arm (rad).
pub type Joints = [f64; 6];

impl Arm {
    /// The PUMA 560.
    pub fn puma560() -> Self {
        Self {
            links: PUMA560_DH,
            limits: PUMA560_LIMITS,
        }
    }

    /// The arm named in a scenario (`"puma560"`).
    pub fn by_name(name: &str) -> Result<Self, ControlError> {
        match name {
            "puma560" => Ok(Self::puma560()),
            _ => Err(ControlError::InvalidParameter {
                name: "planner.potential.arm.model",
                reason: "unknown arm (only \"puma560\")",
            }),
        }
    }

    /// T_{i-1,i} of link i at angle q (standard DH).
    fn link_transform(link: &DhLink, q: f64) -> Pose {
        let (st, ct) = (q + link.offset).sin_cos();
        let (sa, ca) = link.alpha.sin_cos();
        Pose::new(
            Matrix3::new(ct, -st * ca, st * sa, st, ct * ca, -ct * sa, 0.0, sa, ca),
            Vector3::new(link.a * ct, link.a * st, link.d),
        )
    }

    /// Frames 0..6 in the base frame (frame 0 is the base itself).
    pub fn frames(&self, q: &Joints) -> [Pose; 7] {
        let mut out = [Pose::identity(); 7];
        for i in 0..6 {
            out[i + 1] = out[i].compose(&Self::link_transform(&self.links[i], q[i]));
        }
        out
    }

    /// Forward kinematics bMe.
    pub fn forward(&self, q: &Joints) -> Pose {
        self.frames(q)[6]
    }

    /// Geometric Jacobian in the BASE frame: (v, w) of the end-effector origin = J q-dot,
    /// column i = (z_{i-1} x (p_6 - p_{i-1}), z_{i-1}).
    pub fn jacobian(&self, q: &Joints) -> Matrix6<f64> {
        let f = self.frames(q);
        let pe = f[6].translation;
        let mut j = Matrix6::zeros();
        for (i, frame) in f.iter().take(6).enumerate() {
            let z = frame.rotation.column(2).into_owned();
            let v = z.cross(&(pe - frame.translation));
            j.fixed_view_mut::<3, 1>(0, i).copy_from(&v);
            j.fixed_view_mut::<3, 1>(3, i).copy_from(&z);
        }
        j
    }

    /// The Jacobian of a camera rigidly mounted at eMc: its screw (in the CAMERA frame, ViSP's
    /// order v, w) is J_c q-dot with J_c = cVe eJ, eJ = blockdiag(R^T, R^T) bJ and
    /// cVe = [[cRe, [c t_e]x cRe], [0, cRe]] (vpVelocityTwistMatrix).
    pub fn camera_jacobian(&self, q: &Joints, e_m_c: &Pose) -> Matrix6<f64> {
        let b_m_e = self.forward(q);
        let rt = b_m_e.rotation.transpose();
        let mut to_e = Matrix6::zeros();
        to_e.fixed_view_mut::<3, 3>(0, 0).copy_from(&rt);
        to_e.fixed_view_mut::<3, 3>(3, 3).copy_from(&rt);
        twist_matrix(&e_m_c.inverse()) * to_e * self.jacobian(q)
    }

    /// Joint velocities that produce the camera screw `v` (camera frame), or `Singular` near a
    /// kinematic singularity (|det J_c| below 1e-9).
    pub fn joint_velocity(
        &self,
        q: &Joints,
        e_m_c: &Pose,
        v: &Vector6<f64>,
    ) -> Result<Vector6<f64>, ControlError> {
        let j = self.camera_jacobian(q, e_m_c);
        if j.determinant().abs() < 1e-9 {
            return Err(ControlError::Singular {
                reason: "the arm is at a kinematic singularity",
            });
        }
        j.lu().solve(v).ok_or(ControlError::Singular {
            reason: "the arm Jacobian is singular",
        })
    }

    /// The camera pose in the base frame, bMc = bMe(q) eMc.
    pub fn camera_pose(&self, q: &Joints, e_m_c: &Pose) -> Pose {
        self.forward(q).compose(e_m_c)
    }

    /// Inverse kinematics of the camera: starting from `q`, damped Newton steps
    /// dq = J_c^+ (c t_c', theta-u(c R_c')) (J_c^+ of [`damped_inverse`], c M c' the remaining
    /// displacement to `b_m_c`) until the remaining displacement is below `tol` (metres and
    /// radians). Near a singularity the damping bounds the steps, and a pose the arm cannot
    /// reach gives `Singular` after `max_iter` steps. The result is not checked against the
    /// joint limits (see [`Arm::check_limits`]).
    pub fn camera_ik(
        &self,
        q: &Joints,
        e_m_c: &Pose,
        b_m_c: &Pose,
        tol: f64,
        max_iter: usize,
    ) -> Result<Joints, ControlError> {
        let mut q = *q;
        for _ in 0..max_iter {
            let rest = self.camera_pose(&q, e_m_c).inverse().compose(b_m_c);
            let t = rest.translation;
            let tu = so3::log(&rest.rotation);
            if !(t.norm() + tu.norm()).is_finite() {
                return Err(ControlError::NotFinite { index: 0 });
            }
            if t.norm().max(tu.norm()) < tol {
                return Ok(q);
            }
            let e = Vector6::new(t.x, t.y, t.z, tu.x, tu.y, tu.z);
            let mut dq = damped_inverse(&self.camera_jacobian(&q, e_m_c)) * e;
            // Far from the solution a full Newton step can jump to another branch of the
            // inverse kinematics (or wrap a joint): at most IK_MAX_STEP rad per joint.
            let largest = dq.amax();
            if largest > IK_MAX_STEP {
                dq *= IK_MAX_STEP / largest;
            }
            for (qi, d) in q.iter_mut().zip(dq.iter()) {
                *qi += d;
            }
        }
        Err(ControlError::Singular {
            reason: "the arm cannot reach the camera pose (out of reach or at a singularity)",
        })
    }

    /// Joint positions normalised to [-1, 1] between the limits (the paper's plots).
    pub fn normalized(&self, q: &Joints) -> Joints {
        let mut out = [0.0; 6];
        for i in 0..6 {
            let (lo, hi) = self.limits[i];
            out[i] = 2.0 * (q[i] - lo) / (hi - lo) - 1.0;
        }
        out
    }

    /// Ok when every joint is finite and within its limits; else the first offending joint.
    pub fn check_limits(&self, q: &Joints) -> Result<(), ControlError> {
        for (i, v) in q.iter().enumerate() {
            if !v.is_finite() {
                return Err(ControlError::NotFinite { index: i });
            }
            let (lo, hi) = self.limits[i];
            if *v < lo || *v > hi {
                return Err(ControlError::InvalidParameter {
                    name: JOINT_NAMES[i],
                    reason: "outside its joint limits",
                });
            }
        }
        Ok(())
    }
}

const JOINT_NAMES: [&str; 6] = ["q1", "q2", "q3", "q4", "q5", "q6"];

/// Largest joint step (rad) of one Newton iteration of [`Arm::camera_ik`].
pub const IK_MAX_STEP: f64 = 0.3;

/// Smallest singular value of J_c below which [`damped_inverse`] damps.
pub const DLS_THRESHOLD: f64 = 0.02;
/// Largest damping factor lambda of [`damped_inverse`] (reached at a singularity).
pub const DLS_MAX_DAMPING: f64 = 0.02;

/// Damped least-squares inverse of a Jacobian (Nakamura and Hanafusa 1986, with the variable
/// damping of Maciejewski and Klein 1988): J^+ = V diag(s_i / (s_i^2 + lambda^2)) U^T with
/// lambda^2 = lambda_max^2 (1 - (s_min / eps)^2) when s_min < eps, else 0. Away from a
/// singularity (s_min >= eps) this is the exact inverse; near one it trades a small error along
/// the degenerate direction for bounded joint steps instead of the unbounded ones of J^-1.
pub fn damped_inverse(j: &Matrix6<f64>) -> Matrix6<f64> {
    let svd = j.svd(true, true);
    let s_min = svd.singular_values.min();
    let lambda2 = if s_min < DLS_THRESHOLD {
        DLS_MAX_DAMPING * DLS_MAX_DAMPING * (1.0 - (s_min / DLS_THRESHOLD).powi(2))
    } else {
        0.0
    };
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        // svd(true, true) always computes both; keep the undamped inverse as the fallback.
        return j.try_inverse().unwrap_or_else(Matrix6::zeros);
    };
    let mut inv_s = Matrix6::zeros();
    for (i, s) in svd.singular_values.iter().enumerate() {
        inv_s[(i, i)] = s / (s * s + lambda2).max(f64::MIN_POSITIVE);
    }
    v_t.transpose() * inv_s * u.transpose()
}

/// Smallest singular value of a Jacobian (the distance to a singularity the DLS damping uses).
pub fn smallest_singular_value(j: &Matrix6<f64>) -> f64 {
    j.singular_values().min()
}

/// aVb: maps a screw expressed in frame b to frame a, for aMb = (R, t):
/// [[R, [t]x R], [0, R]] (ViSP's vpVelocityTwistMatrix).
pub fn twist_matrix(a_m_b: &Pose) -> Matrix6<f64> {
    let r = a_m_b.rotation;
    let mut m = Matrix6::zeros();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
    m.fixed_view_mut::<3, 3>(0, 3)
        .copy_from(&(so3::skew(&a_m_b.translation) * r));
    m.fixed_view_mut::<3, 3>(3, 3).copy_from(&r);
    m
}

/// Forward kinematics of the PUMA 560: bMe.
pub fn forward(q: &Joints) -> Pose {
    Arm::puma560().forward(q)
}

/// Geometric Jacobian of the PUMA 560 in its base frame.
pub fn jacobian(q: &Joints) -> Matrix6<f64> {
    Arm::puma560().jacobian(q)
}
