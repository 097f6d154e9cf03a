//! The daemon's status, published periodically with history 1 so a late subscriber (e.g.
//! `viservo status`) immediately sees the latest.

use iceoryx2::prelude::ZeroCopySend;

use crate::{wire_enum, PROTOCOL_VERSION};

/// What the daemon is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum DaemonState {
    /// Setting up (real-time configuration, services).
    Starting = 0,
    /// Running, no goal: publishing zero screws with `NoGoal`.
    Idle = 1,
    /// Servoing to the active goal.
    Servoing = 2,
    /// The active goal's image error is below its threshold.
    Converged = 3,
    /// Servoing is suspended by a safety fault (stale/invalid frames): zero screws.
    Faulted = 4,
    /// A stop request holds the robot.
    Stopped = 5,
    /// Exiting after SIGTERM/SIGINT.
    ShuttingDown = 6,
}

wire_enum!(DaemonState {
    Starting = 0,
    Idle = 1,
    Servoing = 2,
    Converged = 3,
    Faulted = 4,
    Stopped = 5,
    ShuttingDown = 6,
});

impl DaemonState {
    /// Short lower-case name.
    pub const fn name(self) -> &'static str {
        match self {
            DaemonState::Starting => "starting",
            DaemonState::Idle => "idle",
            DaemonState::Servoing => "servoing",
            DaemonState::Converged => "converged",
            DaemonState::Faulted => "faulted",
            DaemonState::Stopped => "stopped",
            DaemonState::ShuttingDown => "shutting down",
        }
    }
}

/// How the servo cycle is clocked (daemon config `schedule.mode` and `schedule.wake`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum ScheduleMode {
    /// Fixed rate from absolute deadlines; the newest frame is taken without blocking.
    Clock = 0,
    /// A cycle per frame, the daemon busy-polls the subscriber.
    FrameBusyPoll = 1,
    /// A cycle per frame, the daemon sleeps on the frame event.
    FrameEvent = 2,
}

wire_enum!(ScheduleMode { Clock = 0, FrameBusyPoll = 1, FrameEvent = 2 });

impl ScheduleMode {
    pub const fn name(self) -> &'static str {
        match self {
            ScheduleMode::Clock => "clock",
            ScheduleMode::FrameBusyPoll => "frame/busy-poll",
            ScheduleMode::FrameEvent => "frame/event",
        }
    }
}

/// Counters and latency figures of the servo cycle since the daemon started. Latency is a
/// cycle's receive -> publish time; lateness is how late the cycle started after its deadline
/// (clock mode) or after its frame was published (frame mode). Percentiles are over the cycles
/// the logging thread saw (see `telemetry_dropped`); maxima are over every cycle.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("viservo::CycleStats")]
#[repr(C)]
pub struct CycleStats {
    pub cycles: u64,
    /// Clock mode: cycles that started later than one period after their deadline. Frame
    /// mode (the deadline is the frame's): frames answered later than their publication plus
    /// the budget, and frames superseded before a cycle used them (no answer at all).
    pub deadline_misses: u64,
    /// Cycles whose receive -> publish time exceeded the configured budget.
    pub over_budget: u64,
    pub frames_received: u64,
    /// Frames that arrived but were superseded by a newer one before a cycle used them.
    pub frames_skipped: u64,
    /// Cycles that answered an invalid frame (NaN, too few points, unknown ids, ...).
    pub invalid_frames: u64,
    /// Cycles that had no frame younger than the timeout.
    pub stale_cycles: u64,
    /// Telemetry records the servo thread could not hand to the logging thread.
    pub telemetry_dropped: u64,
    /// Heap allocations made on the servo thread inside a cycle (0 is the contract).
    pub allocations_in_cycles: u64,
    pub latency_p50_ns: u64,
    pub latency_p99_ns: u64,
    pub latency_max_ns: u64,
    pub lateness_p50_ns: u64,
    pub lateness_p99_ns: u64,
    pub lateness_max_ns: u64,
    /// Frame mode: waits of 1.5 frame periods that saw no frame, i.e. gaps in the source's
    /// stream (its own lateness), not the daemon's misses. 0 in clock mode.
    pub frame_gaps: u64,
    /// Frame mode: deadline misses whose frame's stall (the time the servo thread was kept
    /// off its CPU between the frame's publication and the screw's: a late wake-up, a gap of
    /// its spin, wall minus thread CPU time) is at least the miss's lateness past the
    /// deadline: without the stall the frame would have been answered in time. 0 in clock
    /// mode.
    pub deadline_misses_in_stalls: u64,
    /// Frame mode: the other deadline misses (`deadline_misses` minus the ones in stalls).
    pub deadline_misses_outside_stalls: u64,
    /// Frame mode: the longest stall of a cycle's frame since the daemon started, ns.
    pub stall_max_ns: u64,
}

/// The daemon's periodic status.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("viservo::DaemonStatus")]
#[repr(C)]
pub struct DaemonStatus {
    /// [`PROTOCOL_VERSION`] of the daemon.
    pub version: u32,
    /// [`DaemonState`].
    pub state: u32,
    /// Active [`crate::LawKind`] (meaningful when a goal is set).
    pub law: u32,
    /// Active [`crate::PlannerKind`].
    pub planner: u32,
    /// Most recent non-Ok [`crate::ScrewStatus`] (Ok = none yet).
    pub last_fault: u32,
    /// [`ScheduleMode`].
    pub schedule_mode: u32,
    /// Id of the active goal (0 = none).
    pub goal_id: u64,
    /// CLOCK_MONOTONIC ns of this status.
    pub publish_ns: u64,
    /// ns since the daemon started.
    pub uptime_ns: u64,
    /// CLOCK_MONOTONIC ns of `last_fault` (0 = none).
    pub last_fault_ns: u64,
    /// Configured cycle period (clock mode) or expected frame period (frame mode), ns.
    pub period_ns: u64,
    /// Configured receive -> publish budget, ns.
    pub budget_ns: u64,
    /// Task error norm of the latest cycle.
    pub error_norm: f64,
    /// Image error of the latest cycle, pixels (as in `VelocityScrew::image_error_px`).
    pub image_error_px: f64,
    pub stats: CycleStats,
}

impl DaemonStatus {
    /// A status of the current version in state `Starting`, all zero.
    pub fn new() -> Self {
        Self {
            version: PROTOCOL_VERSION,
            state: DaemonState::Starting as u32,
            law: 0,
            planner: 0,
            last_fault: 0,
            schedule_mode: 0,
            goal_id: 0,
            publish_ns: 0,
            uptime_ns: 0,
            last_fault_ns: 0,
            period_ns: 0,
            budget_ns: 0,
            error_norm: 0.0,
            image_error_px: 0.0,
            stats: CycleStats::default(),
        }
    }

    pub const fn state(&self) -> Option<DaemonState> {
        DaemonState::from_u32(self.state)
    }
}

impl Default for DaemonStatus {
    fn default() -> Self {
        Self::new()
    }
}
