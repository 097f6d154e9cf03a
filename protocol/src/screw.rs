//! The velocity screw the daemon publishes every cycle, with the timestamps of each stage.

use iceoryx2::prelude::ZeroCopySend;

use crate::{wire_enum, PROTOCOL_VERSION};

/// Why the screw has the value it has. Every status other than [`ScrewStatus::Ok`] comes with
/// an all-zero screw (the robot must stop), except [`ScrewStatus::Converged`], whose screw is
/// the (small) law output at the goal, and [`ScrewStatus::Calibrating`], whose screw is the
/// commanded calibration translation of a stereo task.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum ScrewStatus {
    /// The law ran on a valid frame.
    Ok = 0,
    /// No goal is set (or it was stopped and none set since).
    NoGoal = 1,
    /// No new frame for longer than the daemon's frame timeout (or none yet).
    StaleFrame = 2,
    /// The frame is malformed: non-finite coordinates, more points than the capacity, another
    /// protocol version, or a camera the goal does not use.
    InvalidFrame = 3,
    /// Fewer valid goal points in the frame than the law needs.
    TooFewPoints = 4,
    /// The frame's ids do not match the goal's ids.
    UnknownIds = 5,
    /// The geometric estimation (homography, decomposition) failed on this frame.
    EstimationFailed = 6,
    /// A stop request holds the robot.
    Stopped = 7,
    /// The daemon is exiting (SIGTERM/SIGINT): the last screw it publishes.
    ShuttingDown = 8,
    /// The image error is below the goal's convergence threshold.
    Converged = 9,
    /// The control law failed (singular interaction matrix, invalid parameter).
    ControlFailed = 10,
    /// A stereo task is calibrating the plane at infinity (Ruf-Horaud Sec. 4.1): the screw is
    /// the commanded calibration translation (or zero while the rig rests for its views).
    Calibrating = 11,
    /// A stereo task waits for its plan (computed off the servo thread): zero screw.
    Planning = 12,
}

wire_enum!(ScrewStatus {
    Ok = 0,
    NoGoal = 1,
    StaleFrame = 2,
    InvalidFrame = 3,
    TooFewPoints = 4,
    UnknownIds = 5,
    EstimationFailed = 6,
    Stopped = 7,
    ShuttingDown = 8,
    Converged = 9,
    ControlFailed = 10,
    Calibrating = 11,
    Planning = 12,
});

impl ScrewStatus {
    /// Short lower-case name for logs and the client.
    pub const fn name(self) -> &'static str {
        match self {
            ScrewStatus::Ok => "ok",
            ScrewStatus::NoGoal => "no goal",
            ScrewStatus::StaleFrame => "stale frame",
            ScrewStatus::InvalidFrame => "invalid frame",
            ScrewStatus::TooFewPoints => "too few points",
            ScrewStatus::UnknownIds => "unknown ids",
            ScrewStatus::EstimationFailed => "estimation failed",
            ScrewStatus::Stopped => "stopped",
            ScrewStatus::ShuttingDown => "shutting down",
            ScrewStatus::Converged => "converged",
            ScrewStatus::ControlFailed => "control failed",
            ScrewStatus::Calibrating => "calibrating",
            ScrewStatus::Planning => "planning",
        }
    }

    /// True for the statuses that force a zero screw (a calibration translation is a
    /// commanded motion, so `Calibrating` carries the law's screw).
    pub const fn forces_zero(self) -> bool {
        !matches!(
            self,
            ScrewStatus::Ok | ScrewStatus::Converged | ScrewStatus::Calibrating
        )
    }
}

/// Bit of [`VelocityScrew::flags`]: the law's output was scaled down by the saturation.
pub const SCREW_FLAG_SATURATED: u32 = 1;

/// A camera velocity screw (vx, vy, vz, wx, wy, wz) in the current camera frame (m/s, rad/s;
/// ViSP's convention), answering one frame. Stamps are CLOCK_MONOTONIC ns; 0 means "did not
/// happen" (e.g. no frame was received this cycle).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("viservo::VelocityScrew")]
#[repr(C)]
pub struct VelocityScrew {
    /// [`PROTOCOL_VERSION`] of the sender.
    pub version: u32,
    /// A [`ScrewStatus`] as u32.
    pub status: u32,
    /// Increases by one per published screw (per daemon cycle).
    pub sequence: u64,
    /// Sequence of the frame this screw answers (0 when none).
    pub frame_sequence: u64,
    /// That frame's capture stamp.
    pub frame_capture_ns: u64,
    /// That frame's publish stamp.
    pub frame_publish_ns: u64,
    /// When the cycle started (after its deadline wait or its frame wake-up).
    pub cycle_start_ns: u64,
    /// When the newest frame had been taken from the subscriber.
    pub receive_ns: u64,
    /// When the geometric estimation was done.
    pub estimation_done_ns: u64,
    /// When the control law (and saturation) was done.
    pub control_done_ns: u64,
    /// Just before the screw was sent.
    pub publish_ns: u64,
    /// Id of the goal being servoed (0 when none); changes with every accepted goal.
    pub goal_id: u64,
    /// (vx, vy, vz, wx, wy, wz).
    pub screw: [f64; 6],
    /// Norm of the task error vector of the law (NaN never: 0 when not computed).
    pub error_norm: f64,
    /// Image error in pixels: the largest over the goal points of each point's error
    /// (measured - goal) low-passed over the frames (the daemon's
    /// `control.convergence_filter_s`), which is what `Converged` is judged on; 0 when not
    /// computed.
    pub image_error_px: f64,
    /// Bit set of `SCREW_FLAG_*`.
    pub flags: u32,
    pub _reserved: u32,
}

impl VelocityScrew {
    /// A zero screw of the current version with the given status and no stamps.
    pub const fn zero(status: ScrewStatus) -> Self {
        Self {
            version: PROTOCOL_VERSION,
            status: status as u32,
            sequence: 0,
            frame_sequence: 0,
            frame_capture_ns: 0,
            frame_publish_ns: 0,
            cycle_start_ns: 0,
            receive_ns: 0,
            estimation_done_ns: 0,
            control_done_ns: 0,
            publish_ns: 0,
            goal_id: 0,
            screw: [0.0; 6],
            error_norm: 0.0,
            image_error_px: 0.0,
            flags: 0,
            _reserved: 0,
        }
    }

    /// The decoded status; `None` when the wire value is unknown.
    pub const fn status(&self) -> Option<ScrewStatus> {
        ScrewStatus::from_u32(self.status)
    }

    /// True when all six components are exactly zero.
    pub fn is_zero(&self) -> bool {
        self.screw.iter().all(|&c| c == 0.0)
    }
}

impl Default for VelocityScrew {
    fn default() -> Self {
        Self::zero(ScrewStatus::NoGoal)
    }
}
