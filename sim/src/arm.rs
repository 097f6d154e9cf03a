//! Eye-in-hand mode: the camera rides a 6-DOF arm (control::arm, the PUMA 560 the planners
//! use). The screw is mapped to joint velocities through the arm's camera Jacobian,
//! q-dot = J_c(q)^-1 v (J_c = cVe eJ, control::arm::Arm::camera_jacobian), integrated, and held
//! inside the joint limits. The camera pose follows from forward kinematics:
//! cMo = (bMe(q) eMc)^-1 bMo, with the object fixed in the base frame.

use nalgebra::Vector6;
use viservo_control::arm::{Arm, Joints};
use viservo_geometry::{se3, Pose};

use crate::config::LimitsConfig;
use crate::robot::{saturate, RobotError};

/// A camera on an arm.
#[derive(Debug, Clone, Copy)]
pub struct EyeInHand {
    arm: Arm,
    q: Joints,
    e_m_c: Pose,
    b_m_o: Pose,
    limits: LimitsConfig,
    /// Integration steps that stopped a joint at its limit.
    pub limit_stops: u64,
}

impl EyeInHand {
    /// An arm at joints `q0` whose camera (mounted at eMc) sees the object at cMo = `c_m_o`:
    /// this fixes bMo = bMe(q0) eMc cMo.
    pub fn new(
        arm: Arm,
        q0: Joints,
        e_m_c: Pose,
        c_m_o: Pose,
        limits: LimitsConfig,
    ) -> Result<Self, RobotError> {
        arm.check_limits(&q0).map_err(|_| RobotError::JointLimit)?;
        if !(e_m_c.is_finite() && c_m_o.is_finite()) {
            return Err(RobotError::NonFinitePose);
        }
        let b_m_o = arm.forward(&q0).compose(&e_m_c).compose(&c_m_o);
        Ok(Self {
            arm,
            q: q0,
            e_m_c,
            b_m_o,
            limits,
            limit_stops: 0,
        })
    }

    pub fn joints(&self) -> Joints {
        self.q
    }

    /// The true cMo.
    pub fn pose(&self) -> Pose {
        camera_pose(&self.arm, &self.q, &self.e_m_c, &self.b_m_o)
    }

    /// Applies the screw (camera frame) for `dt`: saturated, mapped to joint velocities, and
    /// integrated; a joint reaching its limit stops there. Returns the saturated screw.
    pub fn apply(&mut self, v: &Vector6<f64>, dt: f64) -> Result<Vector6<f64>, RobotError> {
        if !v.iter().all(|x| x.is_finite()) {
            return Err(RobotError::NonFiniteScrew);
        }
        let v = saturate(v, &self.limits);
        let q_dot = self
            .arm
            .joint_velocity(&self.q, &self.e_m_c, &v)
            .map_err(|_| RobotError::Singular)?;
        let mut stopped = false;
        for i in 0..6 {
            let (lo, hi) = self.arm.limits[i];
            let next = self.q[i] + q_dot[i] * dt;
            self.q[i] = next.clamp(lo, hi);
            stopped |= next != self.q[i];
        }
        if stopped {
            self.limit_stops += 1;
        }
        Ok(v)
    }

    /// Moves the arm so the camera sees the object at `c_m_o` (inverse kinematics by
    /// Newton steps on the camera Jacobian, starting from the current joints). Refused, and
    /// the arm left where it was, when the pose is out of reach or beyond a joint limit.
    pub fn set_pose(&mut self, c_m_o: Pose) -> Result<(), RobotError> {
        if !c_m_o.is_finite() {
            return Err(RobotError::NonFinitePose);
        }
        let mut q = self.q;
        for _ in 0..100 {
            let current = camera_pose(&self.arm, &q, &self.e_m_c, &self.b_m_o);
            // c M c_goal = cMo (c_goal M o)^-1; its screw over one unit of time.
            let step = current.compose(&c_m_o.inverse());
            let v = se3::exp_map_inverse(&step, 1.0).map_err(|_| RobotError::NonFinitePose)?;
            if v.norm() < 1e-10 {
                self.arm
                    .check_limits(&q)
                    .map_err(|_| RobotError::JointLimit)?;
                self.q = q;
                return Ok(());
            }
            let dq = self
                .arm
                .joint_velocity(&q, &self.e_m_c, &v)
                .map_err(|_| RobotError::Singular)?;
            for i in 0..6 {
                q[i] += dq[i];
            }
        }
        Err(RobotError::Unreachable)
    }
}

fn camera_pose(arm: &Arm, q: &Joints, e_m_c: &Pose, b_m_o: &Pose) -> Pose {
    arm.forward(q).compose(e_m_c).inverse().compose(b_m_o)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;
    use viservo_geometry::so3;

    const DEG: f64 = std::f64::consts::PI / 180.0;
    const Q0: Joints = [0.0, 45.0 * DEG, -180.0 * DEG, 0.0, 45.0 * DEG, 0.0];

    fn robot() -> EyeInHand {
        let start = Pose::from_translation_theta_u(&Vector3::new(0.0, 0.0, 0.5), &Vector3::zeros());
        let e_m_c =
            Pose::from_translation_theta_u(&Vector3::new(0.0, 0.0, 0.05), &Vector3::zeros());
        let limits = LimitsConfig {
            max_linear: 10.0,
            max_angular: 10.0,
        };
        EyeInHand::new(Arm::puma560(), Q0, e_m_c, start, limits).unwrap()
    }

    #[test]
    fn start_pose_is_the_configured_one() {
        let r = robot();
        assert!((r.pose().translation - Vector3::new(0.0, 0.0, 0.5)).norm() < 1e-12);
        assert!(so3::angle(&r.pose().rotation) < 1e-12);
    }

    #[test]
    fn small_steps_follow_the_commanded_camera_screw() {
        // Over a short time the camera moves as the free-flying exponential map says: the arm
        // realises the screw (first order in dt per step).
        let mut r = robot();
        let start = r.pose();
        let v = Vector6::new(0.02, -0.01, 0.03, 0.05, -0.04, 0.1);
        for _ in 0..200 {
            r.apply(&v, 0.0005).unwrap();
        }
        let expected = se3::exp_map_direct(&v, 0.1).inverse().compose(&start);
        let p = r.pose();
        assert!(
            (p.translation - expected.translation).norm() < 1e-5,
            "{}",
            (p.translation - expected.translation).norm()
        );
        assert!(so3::distance(&p.rotation, &expected.rotation) < 1e-5);
    }

    #[test]
    fn joints_stop_at_their_limits() {
        let mut r = robot();
        // Spin about the optical axis for long: the wrist joints saturate, never exceed.
        let v = Vector6::new(0.0, 0.0, 0.0, 0.0, 0.0, 3.0);
        for _ in 0..5000 {
            if r.apply(&v, 0.002).is_err() {
                break;
            }
        }
        let arm = Arm::puma560();
        assert!(arm.check_limits(&r.joints()).is_ok());
        assert!(r.limit_stops > 0);
    }

    #[test]
    fn inverse_kinematics_reaches_a_nearby_pose_and_refuses_a_far_one() {
        let mut r = robot();
        let target = Pose::from_translation_theta_u(
            &Vector3::new(0.05, -0.03, 0.6),
            &Vector3::new(0.1, 0.2, -0.3),
        );
        r.set_pose(target).unwrap();
        assert!((r.pose().translation - target.translation).norm() < 1e-9);
        assert!(so3::distance(&r.pose().rotation, &target.rotation) < 1e-9);
        let before = r.joints();
        let far = Pose::from_translation_theta_u(&Vector3::new(0.0, 0.0, 5.0), &Vector3::zeros());
        assert!(r.set_pose(far).is_err());
        assert_eq!(r.joints(), before);
    }
}
