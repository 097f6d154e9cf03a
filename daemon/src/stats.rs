//! State the servo thread shares with the status side: relaxed atomics only (the servo thread
//! stores, the logging thread loads), so neither side ever waits for the other.

use std::sync::atomic::{AtomicU32, AtomicU64, Ordering::Relaxed};

use viservo_protocol::{CycleStats, DaemonState, ScrewStatus};

#[derive(Debug, Default)]
pub struct Shared {
    pub cycles: AtomicU64,
    pub deadline_misses: AtomicU64,
    pub over_budget: AtomicU64,
    pub frames_received: AtomicU64,
    pub frames_skipped: AtomicU64,
    pub invalid_frames: AtomicU64,
    pub stale_cycles: AtomicU64,
    pub telemetry_dropped: AtomicU64,
    pub allocations_in_cycles: AtomicU64,
    pub latency_max_ns: AtomicU64,
    pub lateness_max_ns: AtomicU64,
    /// Status of the latest screw (`ScrewStatus` as u32); u32::MAX before the first cycle.
    pub last_status: AtomicU32,
    pub last_fault: AtomicU32,
    pub last_fault_ns: AtomicU64,
    pub goal_id: AtomicU64,
    pub law: AtomicU32,
    pub planner: AtomicU32,
    pub error_norm_bits: AtomicU64,
    pub image_error_bits: AtomicU64,
    /// Set once the servo thread has published its final screw.
    pub servo_done: AtomicU32,
}

impl Shared {
    pub fn new() -> Self {
        let s = Self::default();
        s.last_status.store(u32::MAX, Relaxed);
        s
    }

    /// Counters of the servo thread (percentiles are filled by the logging thread).
    pub fn counters(&self) -> CycleStats {
        CycleStats {
            cycles: self.cycles.load(Relaxed),
            deadline_misses: self.deadline_misses.load(Relaxed),
            over_budget: self.over_budget.load(Relaxed),
            frames_received: self.frames_received.load(Relaxed),
            frames_skipped: self.frames_skipped.load(Relaxed),
            invalid_frames: self.invalid_frames.load(Relaxed),
            stale_cycles: self.stale_cycles.load(Relaxed),
            telemetry_dropped: self.telemetry_dropped.load(Relaxed),
            allocations_in_cycles: self.allocations_in_cycles.load(Relaxed),
            latency_max_ns: self.latency_max_ns.load(Relaxed),
            lateness_max_ns: self.lateness_max_ns.load(Relaxed),
            ..CycleStats::default()
        }
    }

    /// The daemon state implied by the latest screw.
    pub fn state(&self, shutting_down: bool) -> DaemonState {
        if shutting_down {
            return DaemonState::ShuttingDown;
        }
        match ScrewStatus::from_u32(self.last_status.load(Relaxed)) {
            None => DaemonState::Starting,
            Some(ScrewStatus::Ok) => DaemonState::Servoing,
            Some(ScrewStatus::Converged) => DaemonState::Converged,
            Some(ScrewStatus::NoGoal) => DaemonState::Idle,
            Some(ScrewStatus::Stopped) => DaemonState::Stopped,
            Some(ScrewStatus::ShuttingDown) => DaemonState::ShuttingDown,
            Some(_) => DaemonState::Faulted,
        }
    }

    pub fn error_norm(&self) -> f64 {
        f64::from_bits(self.error_norm_bits.load(Relaxed))
    }

    pub fn image_error_px(&self) -> f64 {
        f64::from_bits(self.image_error_bits.load(Relaxed))
    }
}
