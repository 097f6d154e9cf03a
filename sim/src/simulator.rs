//! The simulation without IPC: robot + camera + watchdog, stepped by the caller's clock.
//! The process (`main.rs`) feeds it screws and monotonic timestamps; tests drive it directly.

use nalgebra::Vector6;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use viservo_geometry::Pose;

use crate::arm::EyeInHand;
use crate::config::RobotMode;
use crate::config::{ConfigError, SimConfig};
use crate::render::{Camera, Image};
use crate::robot::{Command, FreeFlyingCamera, Robot, RobotError, WatchdogState};

/// Counters reported in the sim's log on exit and used by tests.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SimStats {
    pub steps: u64,
    pub frames: u64,
    pub screws: u64,
    pub rejected_screws: u64,
    /// Times the watchdog went from a fresh command to stopped.
    pub watchdog_trips: u64,
    /// Steps the robot refused to move (the arm at a singularity).
    pub refused_motions: u64,
}

pub struct Simulator {
    camera: Camera,
    /// The rig's camera 1 and c1Mc0, when the rig has one.
    second: Option<(Camera, Pose)>,
    robot: Robot,
    command: Command,
    rng: ChaCha8Rng,
    last_step_ns: Option<u64>,
    max_step_s: f64,
    last_state: WatchdogState,
    stats: SimStats,
}

impl Simulator {
    pub fn new(cfg: &SimConfig) -> Result<Self, ConfigError> {
        let start = cfg.start_pose.pose();
        let robot = match cfg.robot.mode {
            RobotMode::FreeFlying => {
                FreeFlyingCamera::new(start, cfg.limits).map(Robot::FreeFlying)
            }
            RobotMode::EyeInHand => {
                let a = &cfg.robot.arm;
                let arm = viservo_control::arm::Arm::by_name(&a.model).map_err(|e| {
                    ConfigError::Invalid {
                        field: "robot.arm.model",
                        reason: e.to_string(),
                    }
                })?;
                EyeInHand::new(arm, a.q_start, a.e_m_c.pose(), start, cfg.limits)
                    .map(Robot::EyeInHand)
            }
        }
        .map_err(|e| ConfigError::Invalid {
            field: "start_pose / robot.arm",
            reason: e.to_string(),
        })?;
        let second = match &cfg.stereo {
            None => None,
            Some(st) => {
                let cam = Camera::with_camera(cfg, st.camera.as_ref().unwrap_or(&cfg.camera))?;
                Some((cam, st.c0_m_c1.pose().inverse()))
            }
        };
        Ok(Self {
            camera: Camera::from_config(cfg)?,
            second,
            robot,
            command: Command::new(cfg.watchdog.timeout_ms),
            rng: ChaCha8Rng::seed_from_u64(cfg.noise.seed),
            last_step_ns: None,
            // Never apply one command for longer than the watchdog allows, even if this process
            // was descheduled for a while: the robot would otherwise jump.
            max_step_s: cfg.watchdog.timeout_ms * 1e-3,
            last_state: WatchdogState::NeverCommanded,
            stats: SimStats::default(),
        })
    }

    /// A screw (camera frame) received at `now_ns`.
    pub fn receive_screw(&mut self, v: Vector6<f64>, now_ns: u64) -> Result<(), RobotError> {
        let r = self.command.receive(v, now_ns);
        match r {
            Ok(()) => self.stats.screws += 1,
            Err(_) => self.stats.rejected_screws += 1,
        }
        r
    }

    /// Integrates the robot from the previous step to `now_ns` with the command the watchdog
    /// allows. The first call only starts the clock.
    pub fn step(&mut self, now_ns: u64) -> WatchdogState {
        let (v, state) = self.command.effective(now_ns);
        if state == WatchdogState::Tripped && self.last_state == WatchdogState::Fresh {
            self.stats.watchdog_trips += 1;
        }
        self.last_state = state;
        if let Some(prev) = self.last_step_ns {
            let dt = (now_ns.saturating_sub(prev) as f64 * 1e-9).min(self.max_step_s);
            if dt > 0.0 && state == WatchdogState::Fresh {
                // `v` passed Command::receive's finiteness check; an arm at a singularity
                // refuses to move, which is what a real controller does.
                if self.robot.apply(&v, dt).is_err() {
                    self.stats.refused_motions += 1;
                }
            }
        }
        self.last_step_ns = Some(now_ns);
        self.stats.steps += 1;
        state
    }

    /// The current view with pixel noise (a camera frame).
    pub fn capture(&mut self) -> Image {
        self.stats.frames += 1;
        let pose = self.robot.pose();
        self.camera.render(&pose, Some(&mut self.rng))
    }

    /// Camera 1's view with pixel noise, when the rig has a second camera (call right after
    /// [`Simulator::capture`]: same instant).
    pub fn capture_second(&mut self) -> Option<Image> {
        let pose = self.robot.pose();
        let (cam, c1_m_c0) = self.second.as_ref()?;
        Some(cam.render(&c1_m_c0.compose(&pose), Some(&mut self.rng)))
    }

    /// Camera 1's noise-free view when camera 0 sees the object at `c_m_o`.
    pub fn render_second_at(&self, c_m_o: &Pose) -> Option<Image> {
        let (cam, c1_m_c0) = self.second.as_ref()?;
        Some(cam.render(&c1_m_c0.compose(c_m_o), None))
    }

    /// The noise-free view from `c_m_o`, without moving (teaching goals).
    pub fn render_at(&self, c_m_o: &Pose) -> Result<Image, RobotError> {
        if !c_m_o.is_finite() {
            return Err(RobotError::NonFinitePose);
        }
        Ok(self.camera.render(c_m_o, None))
    }

    /// The noise-free current view.
    pub fn render_current(&self) -> Image {
        self.camera.render(&self.robot.pose(), None)
    }

    /// The true cMo (tests and plots only; the daemon never sees it).
    pub fn pose(&self) -> Pose {
        self.robot.pose()
    }

    /// Teleports the camera; the pending command is dropped so the robot does not carry an old
    /// screw into the new pose.
    pub fn set_pose(&mut self, c_m_o: Pose) -> Result<(), RobotError> {
        self.robot.set_pose(c_m_o)?;
        self.command = Command::new(self.max_step_s * 1e3);
        self.last_state = WatchdogState::NeverCommanded;
        Ok(())
    }

    /// The arm's joint angles and how many integration steps stopped a joint at a limit, in
    /// eye-in-hand mode; `None` for a free-flying camera (it has no joints to publish).
    pub fn joints(&self) -> Option<(viservo_control::arm::Joints, u64)> {
        match &self.robot {
            Robot::FreeFlying(_) => None,
            Robot::EyeInHand(arm) => Some((arm.joints(), arm.limit_stops)),
        }
    }

    /// The current watchdog decision without stepping.
    pub fn watchdog(&self, now_ns: u64) -> WatchdogState {
        self.command.effective(now_ns).1
    }

    pub fn stats(&self) -> SimStats {
        self.stats
    }

    pub fn camera(&self) -> &Camera {
        &self.camera
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    fn sim() -> Simulator {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/sim.toml");
        Simulator::new(&SimConfig::load(&path).unwrap()).unwrap()
    }

    const MS: u64 = 1_000_000;

    #[test]
    fn joints_exist_only_on_the_arm() {
        assert!(
            sim().joints().is_none(),
            "a free-flying camera has no joints"
        );
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/sim.toml");
        let mut cfg = SimConfig::load(&path).unwrap();
        cfg.robot.mode = RobotMode::EyeInHand;
        let s = Simulator::new(&cfg).unwrap();
        let (q, stops) = s.joints().unwrap();
        assert_eq!(q, cfg.robot.arm.q_start);
        assert_eq!(stops, 0);
    }

    #[test]
    fn robot_moves_only_while_commands_are_fresh() {
        let mut s = sim();
        let start = s.pose();
        s.step(0);
        s.step(10 * MS);
        assert_eq!(s.pose(), start, "no command yet: the robot holds still");
        let v = Vector6::new(0.0, 0.0, 0.1, 0.0, 0.0, 0.0);
        s.receive_screw(v, 10 * MS).unwrap();
        for k in 1..=40 {
            s.step(10 * MS + k * MS);
        }
        // 40 ms at 0.1 m/s forward: 4 mm closer.
        let moved = start.translation.z - s.pose().translation.z;
        assert!((moved - 0.004).abs() < 1e-9, "moved {moved}");
        // No screw after 10 ms: the 50 ms watchdog trips at 60 ms and the robot stops.
        for k in 41..=200 {
            s.step(10 * MS + k * MS);
        }
        let moved = start.translation.z - s.pose().translation.z;
        assert!((moved - 0.005).abs() < 2e-4, "moved {moved}");
        assert_eq!(s.watchdog(210 * MS), WatchdogState::Tripped);
        assert_eq!(s.stats().watchdog_trips, 1);
    }

    #[test]
    fn render_at_does_not_move_and_teleport_drops_the_command() {
        let mut s = sim();
        let start = s.pose();
        let other = Pose::from_translation_theta_u(
            &Vector3::new(0.1, 0.0, 0.7),
            &Vector3::new(0.0, 0.3, 0.0),
        );
        let img = s.render_at(&other).unwrap();
        assert_eq!(s.pose(), start);
        assert_eq!(img.points(), s.camera().render(&other, None).points());
        s.receive_screw(Vector6::repeat(0.01), 0).unwrap();
        s.set_pose(other).unwrap();
        assert_eq!(s.watchdog(1), WatchdogState::NeverCommanded);
        assert_eq!(s.pose(), other);
    }

    #[test]
    fn the_rig_camera_sees_the_target_from_its_own_pose() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/sim.toml");
        let text = std::fs::read_to_string(path).unwrap()
            + "\n[stereo]\nc0_m_c1 = { t = [0.1, 0.0, 0.0], theta_u = [0.0, -0.1, 0.0] }\n";
        let cfg = SimConfig::parse(&text, "stereo").unwrap();
        let mut s = Simulator::new(&cfg).unwrap();
        let c0_m_c1 = Pose::from_translation_theta_u(
            &Vector3::new(0.1, 0.0, 0.0),
            &Vector3::new(0.0, -0.1, 0.0),
        );
        let c1_m_o = c0_m_c1.inverse().compose(&s.pose());
        let expected = s.camera().render(&c1_m_o, None);
        let second = s.render_second_at(&s.pose()).unwrap();
        assert_eq!(second.points(), expected.points());
        // The baseline shifts the image: camera 1 is 10 cm to the right, points move left.
        let first = s.render_current();
        assert!(second.points()[0].u < first.points()[0].u);
        assert!(s.capture_second().is_some());
        // Without a rig there is no camera 1.
        assert!(sim().render_second_at(&Pose::identity()).is_none());
    }

    #[test]
    fn a_long_stall_never_applies_a_command_longer_than_the_timeout() {
        let mut s = sim();
        let start = s.pose();
        s.step(0);
        s.receive_screw(Vector6::new(0.0, 0.0, 0.1, 0.0, 0.0, 0.0), 0)
            .unwrap();
        // The process was descheduled for 40 ms (within the timeout): 4 mm, applied once.
        s.step(40 * MS);
        assert!((start.translation.z - s.pose().translation.z - 0.004).abs() < 1e-9);
    }
}
