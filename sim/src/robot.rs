//! The robot carrying the camera, and the watchdog on its velocity command.
//!
//! Free-flying camera: the screw v = (vx, vy, vz, wx, wy, wz), expressed in the current camera
//! frame, is applied for dt with the exponential map, cMo_{k+1} = exp(v dt)^-1 cMo_k
//! (vpExponentialMap::direct, geometry::se3::exp_map_direct).

use nalgebra::Vector6;
use viservo_geometry::{se3, so3, Pose};

use crate::config::LimitsConfig;

/// Why a velocity command or a pose was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum RobotError {
    #[error("the velocity screw has a non-finite component")]
    NonFiniteScrew,
    #[error("the pose has a non-finite entry")]
    NonFinitePose,
    #[error("the rotation of the pose is not orthonormal")]
    NotARotation,
    #[error("a joint is outside its limits")]
    JointLimit,
    #[error("the arm is at a kinematic singularity")]
    Singular,
    #[error("the pose is out of the arm's reach")]
    Unreachable,
}

/// The robot carrying the camera.
// One per process: the arm variant's size (its DH table) is not worth a heap indirection.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, Copy)]
pub enum Robot {
    FreeFlying(FreeFlyingCamera),
    EyeInHand(crate::arm::EyeInHand),
}

impl Robot {
    /// The true cMo.
    pub fn pose(&self) -> Pose {
        match self {
            Robot::FreeFlying(r) => r.pose(),
            Robot::EyeInHand(r) => r.pose(),
        }
    }

    pub fn set_pose(&mut self, c_m_o: Pose) -> Result<(), RobotError> {
        check_pose(&c_m_o)?;
        match self {
            Robot::FreeFlying(r) => r.set_pose(c_m_o),
            Robot::EyeInHand(r) => r.set_pose(c_m_o),
        }
    }

    pub fn apply(&mut self, v: &Vector6<f64>, dt: f64) -> Result<Vector6<f64>, RobotError> {
        match self {
            Robot::FreeFlying(r) => r.apply(v, dt),
            Robot::EyeInHand(r) => r.apply(v, dt),
        }
    }
}

/// A free-flying camera: its state is the object pose in the camera frame, cMo.
#[derive(Debug, Clone, Copy)]
pub struct FreeFlyingCamera {
    c_m_o: Pose,
    limits: LimitsConfig,
    steps: u64,
}

impl FreeFlyingCamera {
    pub fn new(c_m_o: Pose, limits: LimitsConfig) -> Result<Self, RobotError> {
        check_pose(&c_m_o)?;
        Ok(Self {
            c_m_o,
            limits,
            steps: 0,
        })
    }

    /// The true cMo.
    pub fn pose(&self) -> Pose {
        self.c_m_o
    }

    /// Teleports the camera (used to set up a task).
    pub fn set_pose(&mut self, c_m_o: Pose) -> Result<(), RobotError> {
        check_pose(&c_m_o)?;
        self.c_m_o = c_m_o;
        Ok(())
    }

    /// Moves the camera by the screw `v` (camera frame) during `dt` seconds; the screw is first
    /// scaled down as a whole to the robot's limits. Returns the screw actually applied.
    pub fn apply(&mut self, v: &Vector6<f64>, dt: f64) -> Result<Vector6<f64>, RobotError> {
        if !v.iter().all(|x| x.is_finite()) {
            return Err(RobotError::NonFiniteScrew);
        }
        let v = saturate(v, &self.limits);
        // cMo_{k+1} = exp(v dt)^-1 cMo_k: c_k M c_{k+1} = exp(v dt), so c_{k+1} M o = (c_k M c_{k+1})^-1 c_k M o.
        self.c_m_o = se3::exp_map_direct(&v, dt).inverse().compose(&self.c_m_o);
        self.steps += 1;
        // Thousands of products per second drift off SO(3): re-project now and then.
        if self.steps.is_multiple_of(1024) {
            self.c_m_o.rotation = so3::orthonormalize(&self.c_m_o.rotation);
        }
        Ok(v)
    }
}

fn check_pose(p: &Pose) -> Result<(), RobotError> {
    if !p.is_finite() {
        return Err(RobotError::NonFinitePose);
    }
    let err = (p.rotation.transpose() * p.rotation - nalgebra::Matrix3::identity()).norm();
    if err > 1e-6 || p.rotation.determinant() < 0.0 {
        return Err(RobotError::NotARotation);
    }
    Ok(())
}

/// Scales the whole screw so that neither |v| <= max_linear nor |w| <= max_angular is exceeded
/// (direction kept, like vpRobot::saturateVelocities).
pub fn saturate(v: &Vector6<f64>, limits: &LimitsConfig) -> Vector6<f64> {
    let lin = v.fixed_rows::<3>(0).norm();
    let ang = v.fixed_rows::<3>(3).norm();
    let scale = 1.0_f64
        .min(limits.max_linear / lin.max(1e-300))
        .min(limits.max_angular / ang.max(1e-300));
    v * scale
}

/// The latest velocity command and the watchdog that stops the robot when commands stop coming.
#[derive(Debug, Clone, Copy)]
pub struct Command {
    screw: Vector6<f64>,
    received_ns: Option<u64>,
    timeout_ns: u64,
}

/// What the watchdog decided for the current step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WatchdogState {
    /// No screw has arrived yet: the robot holds still.
    NeverCommanded,
    /// The latest screw is fresh and is applied.
    Fresh,
    /// The latest screw is older than the timeout: the robot is stopped.
    Tripped,
}

impl Command {
    pub fn new(timeout_ms: f64) -> Self {
        Self {
            screw: Vector6::zeros(),
            received_ns: None,
            timeout_ns: (timeout_ms * 1e6) as u64,
        }
    }

    /// Records a screw received at `now_ns`. A non-finite screw is refused and the robot
    /// stops at once (a broken controller must not keep the previous command alive).
    pub fn receive(&mut self, screw: Vector6<f64>, now_ns: u64) -> Result<(), RobotError> {
        if !screw.iter().all(|x| x.is_finite()) {
            self.screw = Vector6::zeros();
            self.received_ns = Some(now_ns);
            return Err(RobotError::NonFiniteScrew);
        }
        self.screw = screw;
        self.received_ns = Some(now_ns);
        Ok(())
    }

    /// The screw to apply at `now_ns`: zero unless a screw arrived within the timeout.
    pub fn effective(&self, now_ns: u64) -> (Vector6<f64>, WatchdogState) {
        match self.received_ns {
            None => (Vector6::zeros(), WatchdogState::NeverCommanded),
            Some(t) if now_ns.saturating_sub(t) > self.timeout_ns => {
                (Vector6::zeros(), WatchdogState::Tripped)
            }
            Some(_) => (self.screw, WatchdogState::Fresh),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    fn limits() -> LimitsConfig {
        LimitsConfig {
            max_linear: 10.0,
            max_angular: 10.0,
        }
    }

    #[test]
    fn constant_screw_integrates_to_the_exponential_of_its_total() {
        // A constant screw applied in many small steps equals one exp of the whole motion:
        // exp(v T) = exp(v dt)^n for a constant body-frame twist.
        let start = Pose::from_translation_theta_u(
            &Vector3::new(0.1, 0.0, 0.8),
            &Vector3::new(0.2, 0.1, 0.0),
        );
        let v = Vector6::new(0.05, -0.02, 0.03, 0.1, -0.2, 0.3);
        let mut cam = FreeFlyingCamera::new(start, limits()).unwrap();
        for _ in 0..2000 {
            cam.apply(&v, 0.001).unwrap();
        }
        let expected = se3::exp_map_direct(&v, 2.0).inverse().compose(&start);
        let p = cam.pose();
        assert!((p.translation - expected.translation).norm() < 1e-9);
        assert!(so3::distance(&p.rotation, &expected.rotation) < 1e-9);
    }

    #[test]
    fn pure_forward_translation_brings_the_object_closer() {
        let start = Pose::from_translation_theta_u(&Vector3::new(0.0, 0.0, 1.0), &Vector3::zeros());
        let mut cam = FreeFlyingCamera::new(start, limits()).unwrap();
        cam.apply(&Vector6::new(0.0, 0.0, 0.1, 0.0, 0.0, 0.0), 1.0)
            .unwrap();
        assert!((cam.pose().translation.z - 0.9).abs() < 1e-12);
    }

    #[test]
    fn saturation_keeps_direction_and_respects_both_limits() {
        let l = LimitsConfig {
            max_linear: 0.5,
            max_angular: 1.0,
        };
        let v = Vector6::new(1.0, 1.0, 0.0, 0.0, 3.0, 0.0);
        let s = saturate(&v, &l);
        assert!(s.fixed_rows::<3>(0).norm() <= 0.5 + 1e-12);
        assert!(s.fixed_rows::<3>(3).norm() <= 1.0 + 1e-12);
        assert!((s.normalize() - v.normalize()).norm() < 1e-12);
        let small = Vector6::new(0.1, 0.0, 0.0, 0.0, 0.0, 0.1);
        assert_eq!(saturate(&small, &l), small);
    }

    #[test]
    fn non_finite_inputs_are_refused() {
        let mut cam = FreeFlyingCamera::new(Pose::identity(), limits()).unwrap();
        let bad = Vector6::new(f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0);
        assert_eq!(cam.apply(&bad, 0.001), Err(RobotError::NonFiniteScrew));
        assert_eq!(cam.pose(), Pose::identity());
        let mut p = Pose::identity();
        p.translation.x = f64::INFINITY;
        assert_eq!(cam.set_pose(p), Err(RobotError::NonFinitePose));
        let mut q = Pose::identity();
        q.rotation[(0, 0)] = 2.0;
        assert_eq!(cam.set_pose(q), Err(RobotError::NotARotation));
    }

    #[test]
    fn watchdog_stops_the_robot_after_the_timeout() {
        let mut c = Command::new(50.0);
        assert_eq!(c.effective(0).1, WatchdogState::NeverCommanded);
        let v = Vector6::new(0.1, 0.0, 0.0, 0.0, 0.0, 0.0);
        c.receive(v, 1_000_000).unwrap();
        assert_eq!(c.effective(50_000_000), (v, WatchdogState::Fresh));
        assert_eq!(
            c.effective(51_000_001),
            (Vector6::zeros(), WatchdogState::Tripped)
        );
        // A new screw revives it.
        c.receive(v, 60_000_000).unwrap();
        assert_eq!(c.effective(60_000_001).1, WatchdogState::Fresh);
        // A NaN screw stops the robot at once.
        assert!(c.receive(Vector6::repeat(f64::NAN), 61_000_000).is_err());
        assert_eq!(c.effective(61_000_001).0, Vector6::zeros());
    }
}
