//! The daemon's TOML configuration: parsed with unknown fields rejected, then validated so
//! every error names the field and the file (`viservo-daemon --check-config`).

use std::fmt;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use thiserror::Error;
use viservo_protocol::services::{limits, DEFAULT_PREFIX};
use viservo_protocol::ServiceNames;

/// Why a configuration was refused.
#[derive(Debug, Error)]
pub enum ConfigError {
    #[error("{file}: cannot read: {source}")]
    Read {
        file: PathBuf,
        source: std::io::Error,
    },
    /// Syntax errors, unknown fields, wrong types (the toml message names the field).
    #[error("{file}: {message}")]
    Parse { file: PathBuf, message: String },
    /// A value out of its domain.
    #[error("{file}: field `{field}`: {reason}")]
    Invalid {
        file: PathBuf,
        field: &'static str,
        reason: String,
    },
}

/// `required`: fail to start when the setting cannot be applied; `preferred`: warn and go on;
/// `off`: do not try.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Requirement {
    Required,
    Preferred,
    Off,
}

/// How cycles are clocked.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// Fixed rate from absolute deadlines; the newest frame is taken without blocking.
    Clock,
    /// One cycle per arriving frame: the camera is the clock.
    Frame,
}

/// How `frame` mode waits for a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Wake {
    /// Spin on the subscriber (lowest latency, one core at 100%; refused under SCHED_FIFO).
    BusyPoll,
    /// Sleep on the frame event service until the publisher notifies.
    Event,
}

/// Homography estimator of the 2.5D pipeline (FORMAT.md `estimator`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Estimator {
    Auto,
    Hl,
    Dlt,
    Vp,
    El,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ServiceSection {
    pub prefix: String,
    pub max_goal_clients: usize,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ScheduleSection {
    pub mode: Mode,
    pub rate_hz: f64,
    pub wake: Wake,
    pub budget_us: f64,
    pub spin_us: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RealtimeSection {
    pub fifo: Requirement,
    pub priority: i64,
    pub affinity: Requirement,
    pub cpu: usize,
    pub mlockall: Requirement,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraSection {
    pub id: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub skew: f64,
    /// Image size in pixels (the planners' visibility potential).
    pub width: f64,
    pub height: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControlSection {
    pub gain: f64,
    pub depth_estimate: f64,
    pub estimator: Estimator,
    pub convergence_px: f64,
    /// Time constant, seconds, of the low-pass on each goal point's image error that
    /// `convergence_px` is tested against (`crate::convergence`); 0 = as measured.
    pub convergence_filter_s: f64,
    pub planar_target: Option<bool>,
    /// Standard deviation of the feature noise, pixels, when known (HL's tests use it).
    pub image_noise_px: Option<f64>,
    /// Seconds along a planned trajectory when the goal gives none.
    pub planner_duration_s: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SafetySection {
    pub frame_timeout_ms: f64,
    pub max_linear: f64,
    pub max_angular: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StatusSection {
    pub rate_hz: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TelemetrySection {
    pub enabled: bool,
    pub dir: PathBuf,
    pub channel_capacity: usize,
    pub rotate_mb: u64,
    pub rotate_minutes: u64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LibrarySection {
    pub path: PathBuf,
    /// Relays from the library (Mezouar Sec. 7.1): two images are joined in the match graph
    /// when they share at least this many feature ids.
    pub relay_min_shared: usize,
}

/// The arm model of an eye-in-hand camera (the joint-limit force of the potential planner).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ArmModel {
    /// No arm known: goals asking for joint limits are refused.
    None,
    /// The PUMA 560 of `viservo_control::arm` (Corke's DH table and joint limits).
    Puma560,
}

/// A rigid transform as translation (m) + theta-u (rad).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MountPose {
    pub t: [f64; 3],
    pub theta_u: [f64; 3],
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ArmSection {
    pub model: ArmModel,
    /// eMc: the camera in the end-effector frame (the hand-eye calibration).
    pub e_m_c: MountPose,
    /// A joint state older than this (ms) is not used for planning.
    pub joint_state_timeout_ms: f64,
}

/// The whole configuration; every section and field is optional (defaults below, the same
/// as config/daemon.toml).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    pub service: ServiceSection,
    pub schedule: ScheduleSection,
    pub realtime: RealtimeSection,
    pub camera: CameraSection,
    pub control: ControlSection,
    pub safety: SafetySection,
    pub status: StatusSection,
    pub telemetry: TelemetrySection,
    pub library: LibrarySection,
    pub arm: ArmSection,
    /// The stereo rig's second camera, for Ruf-Horaud goals; absent = no stereo goals.
    pub stereo: Option<crate::stereo::StereoSection>,
}

impl Default for ServiceSection {
    fn default() -> Self {
        Self {
            prefix: DEFAULT_PREFIX.into(),
            max_goal_clients: limits::GOAL_CLIENTS_DEFAULT,
        }
    }
}
impl Default for ScheduleSection {
    fn default() -> Self {
        Self {
            mode: Mode::Clock,
            rate_hz: 1000.0,
            wake: Wake::BusyPoll,
            budget_us: 500.0,
            spin_us: 100.0,
        }
    }
}
impl Default for RealtimeSection {
    fn default() -> Self {
        Self {
            fifo: Requirement::Preferred,
            priority: 80,
            affinity: Requirement::Off,
            cpu: 1,
            mlockall: Requirement::Preferred,
        }
    }
}
impl Default for CameraSection {
    fn default() -> Self {
        Self {
            id: 0,
            fx: 800.0,
            fy: 800.0,
            cx: 320.0,
            cy: 240.0,
            skew: 0.0,
            width: 640.0,
            height: 480.0,
        }
    }
}
impl Default for ControlSection {
    fn default() -> Self {
        Self {
            gain: 0.5,
            depth_estimate: 1.0,
            estimator: Estimator::Auto,
            convergence_px: 0.5,
            convergence_filter_s: 0.1,
            planar_target: None,
            image_noise_px: None,
            planner_duration_s: 10.0,
        }
    }
}
impl Default for SafetySection {
    fn default() -> Self {
        Self {
            frame_timeout_ms: 100.0,
            max_linear: 0.5,
            max_angular: 1.0,
        }
    }
}
impl Default for StatusSection {
    fn default() -> Self {
        Self { rate_hz: 10.0 }
    }
}
impl Default for TelemetrySection {
    fn default() -> Self {
        Self {
            enabled: false,
            dir: PathBuf::from("viservo-telemetry"),
            channel_capacity: 4096,
            rotate_mb: 256,
            rotate_minutes: 60,
        }
    }
}
impl Default for LibrarySection {
    fn default() -> Self {
        Self {
            path: PathBuf::from("viservo-goals.sqlite"),
            relay_min_shared: 8,
        }
    }
}
impl Default for ArmSection {
    fn default() -> Self {
        Self {
            model: ArmModel::None,
            e_m_c: MountPose {
                t: [0.0, 0.0, 0.05],
                theta_u: [0.0; 3],
            },
            joint_state_timeout_ms: 500.0,
        }
    }
}

impl Config {
    /// Reads, parses and validates `file`.
    pub fn load(file: &Path) -> Result<Config, ConfigError> {
        let text = std::fs::read_to_string(file).map_err(|source| ConfigError::Read {
            file: file.to_owned(),
            source,
        })?;
        Self::parse(&text, file)
    }

    /// Parses and validates TOML text; `file` names the source in errors.
    pub fn parse(text: &str, file: &Path) -> Result<Config, ConfigError> {
        let cfg: Config = toml::from_str(text).map_err(|e| ConfigError::Parse {
            file: file.to_owned(),
            message: e.to_string().trim_end().to_owned(),
        })?;
        cfg.validate(file)?;
        Ok(cfg)
    }

    /// Cycle period in ns (clock mode), or expected frame period (frame mode).
    pub fn period_ns(&self) -> u64 {
        (1e9 / self.schedule.rate_hz).round() as u64
    }

    pub fn budget_ns(&self) -> u64 {
        (self.schedule.budget_us * 1e3).round() as u64
    }

    pub fn frame_timeout_ns(&self) -> u64 {
        (self.safety.frame_timeout_ms * 1e6).round() as u64
    }

    /// Checks every value's domain; the first error names its field.
    pub fn validate(&self, file: &Path) -> Result<(), ConfigError> {
        let bad = |field: &'static str, reason: &str| {
            Err(ConfigError::Invalid {
                file: file.to_owned(),
                field,
                reason: reason.to_owned(),
            })
        };
        let positive = |v: f64| v.is_finite() && v > 0.0;
        if let Err(e) = ServiceNames::new(&self.service.prefix) {
            return bad("service.prefix", &e.to_string());
        }
        if self.service.max_goal_clients == 0 || self.service.max_goal_clients > 256 {
            return bad("service.max_goal_clients", "must be in 1..=256");
        }
        let s = &self.schedule;
        if !positive(s.rate_hz) {
            return bad("schedule.rate_hz", "must be a finite rate > 0 Hz");
        }
        if s.rate_hz > 100_000.0 {
            return bad("schedule.rate_hz", "must be at most 100000 Hz");
        }
        if !positive(s.budget_us) {
            return bad("schedule.budget_us", "must be > 0");
        }
        if self.budget_ns() > self.period_ns() {
            return bad(
                "schedule.budget_us",
                &format!(
                    "{} us is larger than the cycle period {} us (1 / rate_hz)",
                    s.budget_us,
                    self.period_ns() as f64 / 1e3
                ),
            );
        }
        if !s.spin_us.is_finite() || s.spin_us < 0.0 || s.spin_us * 1e3 > self.period_ns() as f64 {
            return bad("schedule.spin_us", "must be in 0..=the cycle period");
        }
        let r = &self.realtime;
        if !(1..=99).contains(&r.priority) {
            return bad("realtime.priority", "SCHED_FIFO priority must be in 1..=99");
        }
        if r.cpu >= libc::CPU_SETSIZE as usize {
            return bad("realtime.cpu", "CPU index out of range");
        }
        if s.mode == Mode::Frame && s.wake == Wake::BusyPoll && r.fifo == Requirement::Required {
            return bad(
                "schedule.wake",
                "busy-poll under a required SCHED_FIFO would be throttled by the kernel; use \
                 wake = \"event\" or realtime.fifo = \"preferred\"/\"off\"",
            );
        }
        let c = &self.camera;
        if c.id as usize >= viservo_protocol::MAX_CAMERAS {
            return bad("camera.id", "must be 0 or 1");
        }
        for (field, v) in [("camera.fx", c.fx), ("camera.fy", c.fy)] {
            if !positive(v) {
                return bad(field, "focal length must be finite and > 0");
            }
        }
        for (field, v) in [
            ("camera.cx", c.cx),
            ("camera.cy", c.cy),
            ("camera.skew", c.skew),
        ] {
            if !v.is_finite() {
                return bad(field, "must be finite");
            }
        }
        let k = &self.control;
        if !positive(k.gain) {
            return bad("control.gain", "must be finite and > 0");
        }
        if !positive(k.depth_estimate) {
            return bad("control.depth_estimate", "d-hat* must be finite and > 0 m");
        }
        if !positive(k.convergence_px) {
            return bad("control.convergence_px", "must be finite and > 0");
        }
        if !(k.convergence_filter_s.is_finite() && k.convergence_filter_s >= 0.0) {
            return bad("control.convergence_filter_s", "must be finite and >= 0 s");
        }
        if k.image_noise_px.is_some_and(|px| !positive(px)) {
            return bad(
                "control.image_noise_px",
                "must be finite and > 0 px when given",
            );
        }
        if !positive(self.control.planner_duration_s) {
            return bad("control.planner_duration_s", "must be finite and > 0 s");
        }
        for (field, v) in [("camera.width", c.width), ("camera.height", c.height)] {
            if !positive(v) {
                return bad(field, "must be finite and > 0 pixels");
            }
        }
        let f = &self.safety;
        if !positive(f.frame_timeout_ms) {
            return bad("safety.frame_timeout_ms", "must be finite and > 0");
        }
        if !positive(f.max_linear) {
            return bad("safety.max_linear", "must be finite and > 0 m/s");
        }
        if !positive(f.max_angular) {
            return bad("safety.max_angular", "must be finite and > 0 rad/s");
        }
        if !positive(self.status.rate_hz) || self.status.rate_hz > 1000.0 {
            return bad("status.rate_hz", "must be in (0, 1000] Hz");
        }
        let t = &self.telemetry;
        if t.channel_capacity == 0 {
            return bad("telemetry.channel_capacity", "must be > 0");
        }
        if t.rotate_mb == 0 {
            return bad("telemetry.rotate_mb", "must be > 0");
        }
        if t.rotate_minutes == 0 {
            return bad("telemetry.rotate_minutes", "must be > 0");
        }
        if t.enabled && t.dir.as_os_str().is_empty() {
            return bad(
                "telemetry.dir",
                "must not be empty when telemetry is enabled",
            );
        }
        if self.library.path.as_os_str().is_empty() {
            return bad("library.path", "must not be empty");
        }
        if self.library.relay_min_shared == 0 {
            return bad("library.relay_min_shared", "must be at least 1");
        }
        let a = &self.arm;
        if !a
            .e_m_c
            .t
            .iter()
            .chain(&a.e_m_c.theta_u)
            .all(|v| v.is_finite())
        {
            return bad("arm.e_m_c", "every component must be finite");
        }
        if !positive(a.joint_state_timeout_ms) {
            return bad("arm.joint_state_timeout_ms", "must be finite and > 0");
        }
        if let Some(st) = &self.stereo {
            if let Err((field, reason)) = st.validate(c.id) {
                return bad(field, &reason);
            }
        }
        Ok(())
    }
}

impl fmt::Display for Config {
    /// The effective configuration as TOML (what `--check-config` prints).
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match toml::to_string(self) {
            Ok(s) => f.write_str(&s),
            Err(_) => Err(fmt::Error),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Config, ConfigError> {
        Config::parse(text, Path::new("test.toml"))
    }

    #[test]
    fn empty_file_gives_the_defaults() {
        assert_eq!(parse("").unwrap(), Config::default());
    }

    #[test]
    fn printed_configuration_parses_back_identically() {
        let mut cfg = Config::default();
        cfg.control.planar_target = Some(true);
        cfg.control.image_noise_px = Some(0.5);
        cfg.schedule.mode = Mode::Frame;
        cfg.schedule.wake = Wake::Event;
        let text = cfg.to_string();
        assert_eq!(parse(&text).unwrap(), cfg);
    }

    #[test]
    fn invalid_values_name_their_field() {
        let cases = [
            ("[schedule]\nrate_hz = 0\n", "schedule.rate_hz"),
            (
                "[schedule]\nrate_hz = 1000\nbudget_us = 1500\n",
                "schedule.budget_us",
            ),
            ("[realtime]\npriority = 0\n", "realtime.priority"),
            ("[realtime]\npriority = 100\n", "realtime.priority"),
            ("[camera]\nfx = -1\n", "camera.fx"),
            ("[control]\nimage_noise_px = 0\n", "control.image_noise_px"),
            (
                "[control]\nconvergence_filter_s = -0.1\n",
                "control.convergence_filter_s",
            ),
            (
                "[control]\nimage_noise_px = -0.5\n",
                "control.image_noise_px",
            ),
            ("[safety]\nmax_linear = nan\n", "safety.max_linear"),
            ("[service]\nprefix = \"a b\"\n", "service.prefix"),
            (
                "[library]\nrelay_min_shared = 0\n",
                "library.relay_min_shared",
            ),
            (
                "[arm]\ne_m_c = { t = [0, 0, nan], theta_u = [0, 0, 0] }\n",
                "arm.e_m_c",
            ),
            (
                "[arm]\njoint_state_timeout_ms = 0\n",
                "arm.joint_state_timeout_ms",
            ),
        ];
        for (text, field) in cases {
            match parse(text) {
                Err(ConfigError::Invalid { field: f, file, .. }) => {
                    assert_eq!(f, field, "{text}");
                    assert_eq!(file, Path::new("test.toml"));
                }
                other => panic!("{text}: expected an error on {field}, got {other:?}"),
            }
        }
    }

    #[test]
    fn unknown_fields_are_rejected_by_name() {
        let err = parse("[schedule]\nrate_hz = 500\nratee = 3\n")
            .unwrap_err()
            .to_string();
        assert!(err.contains("ratee") && err.contains("test.toml"), "{err}");
        let err = parse("[bogus]\n").unwrap_err().to_string();
        assert!(err.contains("bogus"), "{err}");
    }

    #[test]
    fn arm_section_names_the_model_and_the_mount() {
        let cfg =
            parse("[arm]\nmodel = \"puma560\"\ne_m_c = { t = [0, 0, 0.1], theta_u = [0, 0, 0] }\n")
                .unwrap();
        assert_eq!(cfg.arm.model, ArmModel::Puma560);
        assert_eq!(cfg.arm.e_m_c.t, [0.0, 0.0, 0.1]);
        assert_eq!(parse("").unwrap().arm.model, ArmModel::None);
        let err = parse("[arm]\nmodel = \"ur5\"\n").unwrap_err().to_string();
        assert!(err.contains("ur5") || err.contains("model"), "{err}");
    }
}
