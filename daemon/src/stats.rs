//! State the servo thread shares with the status side: relaxed atomics only (the servo thread
//! stores, the logging thread loads), so neither side ever waits for the other.

use std::sync::atomic::{AtomicU32, AtomicU64, Ordering::Relaxed};

use viservo_protocol::{CycleStats, DaemonState, ScrewStatus};

#[derive(Debug, Default)]
pub struct Shared {
    pub cycles: AtomicU64,
    pub deadline_misses: AtomicU64,
    /// Frame mode: waits of 1.5 periods that saw no frame (the source's gaps, not misses).
    pub frame_gaps: AtomicU64,
    /// Frame mode: misses a stall of the servo thread explains, and the others
    /// (`crate::stall`); the longest stall of a cycle's frame.
    pub deadline_misses_in_stalls: AtomicU64,
    pub deadline_misses_outside_stalls: AtomicU64,
    pub stall_max_ns: AtomicU64,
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
            frame_gaps: self.frame_gaps.load(Relaxed),
            deadline_misses_in_stalls: self.deadline_misses_in_stalls.load(Relaxed),
            deadline_misses_outside_stalls: self.deadline_misses_outside_stalls.load(Relaxed),
            stall_max_ns: self.stall_max_ns.load(Relaxed),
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

/// Frame mode's deadline misses of one cycle: the deadline is the frame's, so a miss is a
/// frame the daemon did not answer in time. Every frame superseded before a cycle used it is
/// a miss (it got no answer at all), and the frame used is a miss when the screw went out
/// later than the frame's publication plus the cycle budget. A cycle with no new frame
/// misses nothing: a stream gap is the source's lateness, counted apart (`frame_gaps`).
/// `frame_publish_ns` 0 (a publisher that does not stamp) leaves only the skipped frames.
pub const fn frame_mode_misses(
    new_frames: u64,
    frame_publish_ns: u64,
    screw_publish_ns: u64,
    budget_ns: u64,
) -> u64 {
    if new_frames == 0 {
        return 0;
    }
    let late =
        frame_publish_ns != 0 && screw_publish_ns > frame_publish_ns.saturating_add(budget_ns);
    (new_frames - 1) + late as u64
}

#[cfg(test)]
mod tests {
    use super::*;

    const PERIOD: u64 = 1_000_000;
    const BUDGET: u64 = 500_000;

    /// One frame-mode cycle as the servo thread accounts it: a wait that saw no frame is a
    /// gap; a cycle with frames is charged by `frame_mode_misses`.
    fn account(shared: &Shared, new_frames: u64, frame_publish_ns: u64, screw_publish_ns: u64) {
        if new_frames == 0 {
            shared.frame_gaps.fetch_add(1, Relaxed);
        }
        let m = frame_mode_misses(new_frames, frame_publish_ns, screw_publish_ns, BUDGET);
        shared.deadline_misses.fetch_add(m, Relaxed);
    }

    #[test]
    fn a_gap_in_the_stream_is_a_gap_not_a_miss() {
        let shared = Shared::new();
        // Frames every period answered 20 us after publication, then 10 periods without a
        // frame (the daemon's waits time out 6 times at 1.5 periods), then frames again.
        for k in 0..5u64 {
            account(&shared, 1, k * PERIOD, k * PERIOD + 20_000);
        }
        for _ in 0..6 {
            account(&shared, 0, 0, 0);
        }
        for k in 15..20u64 {
            account(&shared, 1, k * PERIOD, k * PERIOD + 20_000);
        }
        let c = shared.counters();
        assert_eq!((c.frame_gaps, c.deadline_misses), (6, 0));
    }

    #[test]
    fn an_answer_past_the_budget_or_a_skipped_frame_is_a_miss() {
        let shared = Shared::new();
        // Within the budget (to the nanosecond): no miss.
        account(&shared, 1, 10 * PERIOD, 10 * PERIOD + BUDGET);
        assert_eq!(shared.counters().deadline_misses, 0);
        // One nanosecond past it: a miss.
        account(&shared, 1, 11 * PERIOD, 11 * PERIOD + BUDGET + 1);
        assert_eq!(shared.counters().deadline_misses, 1);
        // Three frames in one cycle, the newest answered in time: the two older ones got no
        // answer.
        account(&shared, 3, 14 * PERIOD, 14 * PERIOD + 10_000);
        assert_eq!(shared.counters().deadline_misses, 3);
        // Three frames, the newest answered late: all three missed.
        account(&shared, 3, 17 * PERIOD, 18 * PERIOD);
        let c = shared.counters();
        assert_eq!((c.deadline_misses, c.frame_gaps), (6, 0));
    }

    #[test]
    fn an_unstamped_frame_is_charged_only_for_skipped_frames() {
        assert_eq!(frame_mode_misses(1, 0, u64::MAX, BUDGET), 0);
        assert_eq!(frame_mode_misses(2, 0, u64::MAX, BUDGET), 1);
        assert_eq!(frame_mode_misses(0, 5, u64::MAX, BUDGET), 0);
    }
}
