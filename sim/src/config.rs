//! `config/sim.toml`: the simulated camera, target, robot and rates. Every field is documented in
//! the shipped file; unknown fields are rejected so a typo never silently falls back to a default.

use std::path::Path;

use nalgebra::Vector3;
use serde::Deserialize;
use thiserror::Error;
use viservo_geometry::{CameraIntrinsics, Pose};

/// Most points one frame carries. The protocol's feature frame has a fixed capacity; the sim
/// refuses a target that would not fit instead of truncating it.
pub const MAX_TARGET_POINTS: usize = 64;

/// Why a configuration was refused. Each variant names the offending field.
#[derive(Debug, Error)]
pub enum ConfigError {
    #[error("cannot read {path}: {source}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: {source}")]
    Parse {
        path: String,
        source: toml::de::Error,
    },
    #[error("invalid field `{field}`: {reason}")]
    Invalid { field: &'static str, reason: String },
}

fn invalid(field: &'static str, reason: impl Into<String>) -> ConfigError {
    ConfigError::Invalid {
        field,
        reason: reason.into(),
    }
}

/// The whole file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimConfig {
    /// Prefix of every iceoryx2 service name (the command line's `--prefix` overrides it).
    #[serde(default = "default_prefix")]
    pub service_prefix: String,
    pub camera: CameraConfig,
    pub target: TargetConfig,
    pub start_pose: PoseConfig,
    #[serde(default)]
    pub noise: NoiseConfig,
    #[serde(default)]
    pub rates: RatesConfig,
    #[serde(default)]
    pub watchdog: WatchdogConfig,
    #[serde(default)]
    pub limits: LimitsConfig,
    #[serde(default)]
    pub robot: RobotConfig,
    /// A second camera rigidly fixed to the first (a stereo rig, camera id 1). Absent: one camera.
    #[serde(default)]
    pub stereo: Option<StereoConfig>,
    #[serde(default)]
    pub telemetry: TelemetryConfig,
}

/// Recording of the true pose (MCAP channel "/sim/pose", viservo-telemetry's Recorder), at
/// `rates.pose_hz`, written by a thread of its own.
#[derive(Debug, Clone, Deserialize, PartialEq, Eq)]
#[serde(deny_unknown_fields)]
pub struct TelemetryConfig {
    #[serde(default)]
    pub enabled: bool,
    /// Directory of the files `sim-NNNN.mcap` (created if missing).
    #[serde(default = "default_telemetry_dir")]
    pub dir: std::path::PathBuf,
}

fn default_telemetry_dir() -> std::path::PathBuf {
    "viservo-telemetry".into()
}

impl Default for TelemetryConfig {
    fn default() -> Self {
        Self {
            enabled: false,
            dir: default_telemetry_dir(),
        }
    }
}

/// The rig's second camera. The rig frame is camera 0's: the robot state, the screw and the
/// published true pose are camera 0's; camera 1 sees the object at c1Mo = (c0Mc1)^-1 c0Mo.
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StereoConfig {
    /// c0Mc1: camera 1's pose in camera 0's frame (e.g. a 10 cm baseline along x).
    pub c0_m_c1: PoseConfig,
    /// Camera 1's TRUE intrinsics and image size; default: the same as `[camera]`.
    #[serde(default)]
    pub camera: Option<CameraConfig>,
}

fn default_prefix() -> String {
    "viservo".to_string()
}

/// The TRUE camera of the simulation (the daemon has its own, possibly wrong, estimate).
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraConfig {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    #[serde(default)]
    pub skew: f64,
    pub width: u32,
    pub height: u32,
}

impl CameraConfig {
    pub fn intrinsics(&self) -> Result<CameraIntrinsics, ConfigError> {
        CameraIntrinsics::new(self.fx, self.fy, self.cx, self.cy, self.skew)
            .map_err(|e| invalid("camera", e.to_string()))
    }
}

/// Object points in the object frame, with the feature id each is published under.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TargetConfig {
    pub points: Vec<[f64; 3]>,
    /// Feature ids, one per point; default 0, 1, 2, ...
    #[serde(default)]
    pub ids: Option<Vec<u32>>,
}

/// cMo as a translation (m) and a theta-u vector (rad), ViSP's vpHomogeneousMatrix(t, thetau).
#[derive(Debug, Clone, Copy, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PoseConfig {
    pub t: [f64; 3],
    pub theta_u: [f64; 3],
}

impl PoseConfig {
    pub fn pose(&self) -> Pose {
        Pose::from_translation_theta_u(&Vector3::from(self.t), &Vector3::from(self.theta_u))
    }
}

#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoiseConfig {
    /// Standard deviation of the Gaussian noise on each pixel coordinate (0 = none).
    #[serde(default)]
    pub pixel_std: f64,
    /// Seed of the noise generator (ChaCha8): the same seed gives the same noise sequence.
    #[serde(default = "default_seed")]
    pub seed: u64,
}

fn default_seed() -> u64 {
    1
}

impl Default for NoiseConfig {
    fn default() -> Self {
        Self {
            pixel_std: 0.0,
            seed: default_seed(),
        }
    }
}

#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RatesConfig {
    /// Frames published per second, 30 to 1000.
    #[serde(default = "default_camera_hz")]
    pub camera_hz: f64,
    /// Integration steps of the robot per second; at least `camera_hz`, at most 10000.
    #[serde(default = "default_integration_hz")]
    pub integration_hz: f64,
    /// True-pose publications per second (for plots and tests), 1 to 1000.
    #[serde(default = "default_pose_hz")]
    pub pose_hz: f64,
}

fn default_camera_hz() -> f64 {
    1000.0
}
fn default_integration_hz() -> f64 {
    1000.0
}
fn default_pose_hz() -> f64 {
    100.0
}

impl Default for RatesConfig {
    fn default() -> Self {
        Self {
            camera_hz: default_camera_hz(),
            integration_hz: default_integration_hz(),
            pose_hz: default_pose_hz(),
        }
    }
}

#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WatchdogConfig {
    /// No screw received for longer than this (ms): the robot stops until screws return.
    #[serde(default = "default_timeout_ms")]
    pub timeout_ms: f64,
}

fn default_timeout_ms() -> f64 {
    50.0
}

impl Default for WatchdogConfig {
    fn default() -> Self {
        Self {
            timeout_ms: default_timeout_ms(),
        }
    }
}

/// The robot's own velocity limits: a screw above them is scaled down as a whole (direction
/// kept), as a real controller would. They protect the simulation from a runaway command.
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LimitsConfig {
    /// m/s
    #[serde(default = "default_max_linear")]
    pub max_linear: f64,
    /// rad/s
    #[serde(default = "default_max_angular")]
    pub max_angular: f64,
}

fn default_max_linear() -> f64 {
    1.0
}
fn default_max_angular() -> f64 {
    3.0
}

impl Default for LimitsConfig {
    fn default() -> Self {
        Self {
            max_linear: default_max_linear(),
            max_angular: default_max_angular(),
        }
    }
}

/// How the camera is carried.
#[derive(Debug, Clone, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RobotConfig {
    #[serde(default)]
    pub mode: RobotMode,
    /// The arm of `mode = "eye-in-hand"`.
    #[serde(default)]
    pub arm: ArmConfig,
}

#[derive(Debug, Clone, Copy, Default, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum RobotMode {
    /// The camera moves exactly as commanded (a free-flying camera).
    #[default]
    FreeFlying,
    /// The camera is on a 6-DOF arm: the screw goes through the arm's Jacobian, joints stop
    /// at their limits.
    EyeInHand,
}

/// The arm carrying the camera in eye-in-hand mode.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ArmConfig {
    /// Arm model (control::arm): only "puma560".
    #[serde(default = "default_arm_model")]
    pub model: String,
    /// Joint angles at start-up (rad), inside the limits and away from singularities.
    #[serde(default = "default_q0")]
    pub q_start: [f64; 6],
    /// eMc: the camera's pose in the end-effector frame.
    #[serde(default = "default_e_m_c")]
    pub e_m_c: PoseConfig,
}

fn default_arm_model() -> String {
    "puma560".into()
}
/// Corke's nominal PUMA 560 pose qn = (0, 45, 180, 0, 45, 0) deg, with q3 = -180 deg (the same
/// posture inside the q3 limits [-225, 45] deg).
fn default_q0() -> [f64; 6] {
    let d = std::f64::consts::PI / 180.0;
    [0.0, 45.0 * d, -180.0 * d, 0.0, 45.0 * d, 0.0]
}
fn default_e_m_c() -> PoseConfig {
    PoseConfig {
        t: [0.0, 0.0, 0.05],
        theta_u: [0.0; 3],
    }
}

impl Default for ArmConfig {
    fn default() -> Self {
        Self {
            model: default_arm_model(),
            q_start: default_q0(),
            e_m_c: default_e_m_c(),
        }
    }
}

impl SimConfig {
    /// Reads, parses and validates a file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.display().to_string(),
            source,
        })?;
        Self::parse(&text, &path.display().to_string())
    }

    /// Parses and validates TOML text; `origin` names the source in errors.
    pub fn parse(text: &str, origin: &str) -> Result<Self, ConfigError> {
        let cfg: SimConfig = toml::from_str(text).map_err(|source| ConfigError::Parse {
            path: origin.to_string(),
            source,
        })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Checks every field's range; the first violation is returned.
    pub fn validate(&self) -> Result<(), ConfigError> {
        viservo_protocol::ServiceNames::new(&self.service_prefix)
            .map_err(|e| invalid("service_prefix", e.to_string()))?;
        let c = &self.camera;
        self.camera.intrinsics()?;
        if c.width == 0 || c.height == 0 {
            return Err(invalid("camera.width/height", "must be > 0"));
        }
        let n = self.target.points.len();
        if n == 0 || n > MAX_TARGET_POINTS {
            return Err(invalid(
                "target.points",
                format!("needs 1 to {MAX_TARGET_POINTS} points, got {n}"),
            ));
        }
        if self.target.points.iter().flatten().any(|v| !v.is_finite()) {
            return Err(invalid("target.points", "a coordinate is not finite"));
        }
        if let Some(ids) = &self.target.ids {
            if ids.len() != n {
                return Err(invalid(
                    "target.ids",
                    format!("{} ids for {n} points", ids.len()),
                ));
            }
            for (i, id) in ids.iter().enumerate() {
                if ids[..i].contains(id) {
                    return Err(invalid("target.ids", format!("id {id} appears twice")));
                }
            }
        }
        let p = &self.start_pose;
        if p.t.iter().chain(p.theta_u.iter()).any(|v| !v.is_finite()) {
            return Err(invalid("start_pose", "a value is not finite"));
        }
        if !(self.noise.pixel_std.is_finite() && self.noise.pixel_std >= 0.0) {
            return Err(invalid("noise.pixel_std", "must be finite and >= 0"));
        }
        let r = &self.rates;
        if !(30.0..=1000.0).contains(&r.camera_hz) {
            return Err(invalid(
                "rates.camera_hz",
                format!("{} not in 30..=1000", r.camera_hz),
            ));
        }
        if !(r.camera_hz..=10000.0).contains(&r.integration_hz) {
            return Err(invalid(
                "rates.integration_hz",
                format!("{} not in camera_hz..=10000", r.integration_hz),
            ));
        }
        if !(1.0..=1000.0).contains(&r.pose_hz) {
            return Err(invalid(
                "rates.pose_hz",
                format!("{} not in 1..=1000", r.pose_hz),
            ));
        }
        let t = self.watchdog.timeout_ms;
        if !(t.is_finite() && t > 0.0 && t <= 10_000.0) {
            return Err(invalid(
                "watchdog.timeout_ms",
                format!("{t} not in (0, 10000]"),
            ));
        }
        let l = &self.limits;
        if !(l.max_linear.is_finite() && l.max_linear > 0.0) {
            return Err(invalid("limits.max_linear", "must be finite and > 0"));
        }
        if !(l.max_angular.is_finite() && l.max_angular > 0.0) {
            return Err(invalid("limits.max_angular", "must be finite and > 0"));
        }
        if let Some(st) = &self.stereo {
            let p = &st.c0_m_c1;
            if p.t.iter().chain(p.theta_u.iter()).any(|v| !v.is_finite()) {
                return Err(invalid("stereo.c0_m_c1", "a value is not finite"));
            }
            if let Some(c) = &st.camera {
                c.intrinsics()
                    .map_err(|e| invalid("stereo.camera", e.to_string()))?;
                if c.width == 0 || c.height == 0 {
                    return Err(invalid("stereo.camera.width/height", "must be > 0"));
                }
            }
        }
        let arm = &self.robot.arm;
        viservo_control::arm::Arm::by_name(&arm.model).map_err(|_| {
            invalid(
                "robot.arm.model",
                format!("unknown arm `{}` (only \"puma560\")", arm.model),
            )
        })?;
        let e = &arm.e_m_c;
        if arm
            .q_start
            .iter()
            .chain(e.t.iter())
            .chain(e.theta_u.iter())
            .any(|v| !v.is_finite())
        {
            return Err(invalid("robot.arm", "a value is not finite"));
        }
        Ok(())
    }

    /// The feature id of target point `i`.
    pub fn feature_id(&self, i: usize) -> u32 {
        match &self.target.ids {
            Some(ids) => ids[i],
            None => i as u32,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MINIMAL: &str = r#"
        [camera]
        fx = 350.0
        fy = 350.0
        cx = 320.0
        cy = 240.0
        width = 640
        height = 480
        [target]
        points = [[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.0, 0.1, 0.0], [0.1, 0.1, 0.0]]
        [start_pose]
        t = [0.0, 0.0, 0.5]
        theta_u = [0.0, 0.0, 0.0]
    "#;

    #[test]
    fn minimal_file_gets_documented_defaults() {
        let c = SimConfig::parse(MINIMAL, "minimal").unwrap();
        assert_eq!(c.service_prefix, "viservo");
        assert_eq!(c.rates.camera_hz, 1000.0);
        assert_eq!(c.watchdog.timeout_ms, 50.0);
        assert_eq!(c.robot.mode, RobotMode::FreeFlying);
        assert_eq!(c.feature_id(3), 3);
    }

    #[test]
    fn unknown_field_is_rejected_and_named() {
        let text = format!("{MINIMAL}\n[noise]\npixel_sdt = 1.0\n");
        let e = SimConfig::parse(&text, "typo.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("pixel_sdt") && e.contains("typo.toml"), "{e}");
    }

    #[test]
    fn out_of_range_values_name_their_field() {
        let cases = [
            ("[rates]\ncamera_hz = 10.0\n", "rates.camera_hz"),
            (
                "[rates]\ncamera_hz = 500.0\nintegration_hz = 100.0\n",
                "rates.integration_hz",
            ),
            ("[watchdog]\ntimeout_ms = 0.0\n", "watchdog.timeout_ms"),
            ("[noise]\npixel_std = -1.0\n", "noise.pixel_std"),
            ("[limits]\nmax_linear = 0.0\n", "limits.max_linear"),
        ];
        for (extra, field) in cases {
            let text = format!("{MINIMAL}\n{extra}");
            let e = SimConfig::parse(&text, "x").unwrap_err().to_string();
            assert!(e.contains(field), "{extra}: {e}");
        }
    }

    #[test]
    fn duplicate_or_miscounted_ids_are_rejected() {
        let dup = MINIMAL.replace("[start_pose]", "ids = [1, 2, 2, 3]\n[start_pose]");
        assert!(SimConfig::parse(&dup, "x")
            .unwrap_err()
            .to_string()
            .contains("twice"));
        let short = MINIMAL.replace("[start_pose]", "ids = [1, 2]\n[start_pose]");
        assert!(SimConfig::parse(&short, "x")
            .unwrap_err()
            .to_string()
            .contains("target.ids"));
    }

    #[test]
    fn bad_focal_length_is_rejected() {
        let text = MINIMAL.replace("fx = 350.0", "fx = -1.0");
        assert!(SimConfig::parse(&text, "x")
            .unwrap_err()
            .to_string()
            .contains("camera"));
    }

    #[test]
    fn shipped_config_is_valid() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/sim.toml");
        SimConfig::load(&path).unwrap();
    }
}
