//! Frame mode's deadline misses attributed to the servo thread's own stalls: the times the
//! thread was kept off its CPU (host preemption, another task's time slice, a late timer)
//! between a frame's publication and the screw answering it. A miss is a *stall miss* when
//! that time is at least its lateness past the deadline: without the stall the frame would
//! have been answered in time. The rest are the misses outside stalls, the daemon's own.
//!
//! What the servo thread sees of its stalls (all allocation-free, lock-free, no I/O):
//! - a late wake-up: the sleep's target (or, waiting on the event, the wait's start) to the
//!   first clock read after it, counted from the frame's publication when that is later;
//! - a gap of the busy-poll spin: two consecutive clock reads further apart than the loop's
//!   own work ([`MIN_GAP_NS`]);
//! - the cycle's wall time minus its thread CPU time (`CLOCK_THREAD_CPUTIME_ID`, read before
//!   the wait and after the publish, off the frame's critical path): the off-CPU time the
//!   spin's gaps do not hold, placed in the cycle's compute phase. The guest kernel accounts
//!   host steal apart from a thread's CPU time (PARAVIRT_TIME_ACCOUNTING), so this sees the
//!   host's preemptions too; on this 2-vCPU VM a call costs about 1.5 us (a syscall; CLOCK_
//!   MONOTONIC is a 40 ns vDSO read).
//!
//! Every quantity is a lower bound (work inside a gap, the CPU time of the wait's own code
//! count as on-CPU), so "misses outside stalls" errs towards blaming the daemon.

pub use viservo_protocol::thread_cpu_ns;

/// Spin-loop gaps up to this are the loop's own work (a `has_samples` and a clock read take
/// ~0.1 us); a longer gap is the thread kept off its CPU. An interrupt shorter than this in
/// the spin is charged to the compute phase by the CPU-time difference.
pub const MIN_GAP_NS: u64 = 5_000;
/// Work between two cycles (two CPU-clock reads, counters, the telemetry hand-off, the
/// command channel), generously taken off a gap there before the rest counts as a stall.
pub const BETWEEN_CYCLES_WORK_NS: u64 = 10_000;
/// Off-CPU intervals remembered: a frame's stall may start in the previous cycle (a frame
/// published while that cycle was preempted is answered by the next one).
const SLOTS: usize = 16;

/// At least `ns` of off-CPU time somewhere in `[lo_ns, hi_ns]` (exactly the whole interval
/// when `ns == hi_ns - lo_ns`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct OffCpu {
    pub lo_ns: u64,
    pub hi_ns: u64,
    pub ns: u64,
}

impl OffCpu {
    /// The thread was off its CPU for the whole of `[lo_ns, hi_ns]` (empty when reversed).
    pub const fn exact(lo_ns: u64, hi_ns: u64) -> Self {
        Self::within(lo_ns, hi_ns, hi_ns.saturating_sub(lo_ns))
    }

    /// `ns` of off-CPU time somewhere in `[lo_ns, hi_ns]` (at most the interval's length).
    pub const fn within(lo_ns: u64, hi_ns: u64, ns: u64) -> Self {
        let span = hi_ns.saturating_sub(lo_ns);
        Self {
            lo_ns,
            hi_ns: lo_ns + span,
            ns: if ns < span { ns } else { span },
        }
    }

    /// The least of this off-CPU time that falls inside `[from_ns, to_ns]`: the parts of the
    /// interval outside it may hold all they can.
    pub const fn inside(&self, from_ns: u64, to_ns: u64) -> u64 {
        let span = self.hi_ns - self.lo_ns;
        let before = from_ns.saturating_sub(self.lo_ns);
        let after = self.hi_ns.saturating_sub(to_ns);
        let outside = (if before < span { before } else { span }).saturating_add(if after < span {
            after
        } else {
            span
        });
        self.ns.saturating_sub(outside)
    }
}

/// The servo thread's recent off-CPU intervals, disjoint and in time order (a ring).
#[derive(Debug, Clone)]
pub struct StallLog {
    slots: [OffCpu; SLOTS],
    next: usize,
}

impl Default for StallLog {
    fn default() -> Self {
        Self::new()
    }
}

impl StallLog {
    pub const fn new() -> Self {
        Self {
            slots: [OffCpu {
                lo_ns: 0,
                hi_ns: 0,
                ns: 0,
            }; SLOTS],
            next: 0,
        }
    }

    /// Remembers `s` (an empty one is dropped), forgetting the oldest.
    pub fn push(&mut self, s: OffCpu) {
        if s.ns == 0 {
            return;
        }
        self.slots[self.next] = s;
        self.next = (self.next + 1) % SLOTS;
    }

    /// The least time the thread was off its CPU within `[from_ns, to_ns]`. The intervals are
    /// disjoint, so their parts add up.
    pub fn inside(&self, from_ns: u64, to_ns: u64) -> u64 {
        self.slots
            .iter()
            .fold(0u64, |acc, s| acc.saturating_add(s.inside(from_ns, to_ns)))
    }
}

/// The frame-mode misses of one cycle, and how many of them a stall explains.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct MissSplit {
    /// As [`crate::stats::frame_mode_misses`] counts them.
    pub misses: u64,
    /// Misses whose frame's stall (off-CPU time between its publication and the screw's) is
    /// at least their lateness past the deadline.
    pub in_stalls: u64,
    /// The stall of the cycle's oldest new frame (the longest of its frames').
    pub stall_ns: u64,
}

/// Splits one cycle's frame-mode misses ([`crate::stats::frame_mode_misses`]) into stall
/// misses and the rest. The newest frame (published at `newest_publish_ns`) misses when the
/// screw went out past its publication + `budget_ns`; each superseded frame misses (it got no
/// answer), and it is a stall miss when the stall after the oldest superseded frame's
/// publication (`oldest_publish_ns`) is at least that frame's lateness had this screw
/// answered it. Frames in between have no stamp here: they take the oldest's verdict when it
/// is a stall miss (stall minus lateness only grows with the publication time, as the stall
/// after a later instant loses at most the time in between), else count outside stalls. An
/// unstamped frame (publish 0) cannot be attributed.
pub fn split_frame_misses(
    new_frames: u64,
    oldest_publish_ns: u64,
    newest_publish_ns: u64,
    screw_publish_ns: u64,
    budget_ns: u64,
    stalls: &StallLog,
) -> MissSplit {
    let misses =
        crate::stats::frame_mode_misses(new_frames, newest_publish_ns, screw_publish_ns, budget_ns);
    let mut split = MissSplit {
        misses,
        ..MissSplit::default()
    };
    if new_frames == 0 {
        return split;
    }
    // A frame's stall explains its miss when it covers the lateness past its deadline.
    let explained = |publish_ns: u64| -> (bool, u64) {
        if publish_ns == 0 || publish_ns > screw_publish_ns {
            return (false, 0);
        }
        let stall = stalls.inside(publish_ns, screw_publish_ns);
        let late = screw_publish_ns.saturating_sub(publish_ns.saturating_add(budget_ns));
        (late > 0 && stall >= late, stall)
    };
    let (newest_in_stall, newest_stall) = explained(newest_publish_ns);
    split.stall_ns = newest_stall;
    let newest_late = misses > new_frames - 1;
    if newest_late && newest_in_stall {
        split.in_stalls += 1;
    }
    if new_frames > 1 {
        let (oldest_in_stall, oldest_stall) = explained(oldest_publish_ns);
        split.stall_ns = split.stall_ns.max(oldest_stall);
        if oldest_in_stall {
            split.in_stalls += new_frames - 1;
        }
    }
    split
}

/// A chain of clock reads through one frame-mode wait: records the wait's late wake-up and
/// the spin's gaps into a [`StallLog`].
#[derive(Debug, Clone, Copy)]
pub struct WaitProbe {
    last_read_ns: u64,
    /// Summed spin gaps of this wait: the off-CPU time the CPU-time difference already has.
    gaps_ns: u64,
    /// When the wait's last sleep ended (its start when it did not sleep).
    woke_ns: u64,
}

impl WaitProbe {
    /// Starts the chain at `start_ns` (the wait's first clock read).
    pub const fn new(start_ns: u64) -> Self {
        Self {
            last_read_ns: start_ns,
            gaps_ns: 0,
            woke_ns: start_ns,
        }
    }

    /// After a sleep that should have ended at `eligible_ns` (a sleep's target; an event
    /// wait's start, as it should end as soon as the frame is there) and whose first clock
    /// read is `woke_ns`: the time past `eligible_ns` is off-CPU (from the frame's
    /// publication on, which [`StallLog::inside`] cuts).
    pub fn woke(&mut self, log: &mut StallLog, eligible_ns: u64, woke_ns: u64) {
        log.push(OffCpu::exact(eligible_ns, woke_ns));
        self.last_read_ns = woke_ns;
        self.woke_ns = woke_ns;
        self.gaps_ns = 0;
    }

    /// A clock read of the spin loop at `now_ns`: a gap since the previous read longer than
    /// the loop's work is off-CPU.
    pub fn spun(&mut self, log: &mut StallLog, now_ns: u64) {
        let gap = now_ns.saturating_sub(self.last_read_ns);
        if gap > MIN_GAP_NS {
            log.push(OffCpu::exact(self.last_read_ns, now_ns));
            self.gaps_ns += gap;
        }
        self.last_read_ns = now_ns;
    }

    /// The cycle's end: `cpu_ns` of thread CPU time from before the wait to `end_ns` (read
    /// after the publish). The thread could run from its last wake-up on, so whatever of
    /// that wall time was neither CPU time nor a spin gap was off-CPU in the compute phase
    /// (`cycle_start_ns` on).
    pub fn finish(&self, log: &mut StallLog, cycle_start_ns: u64, end_ns: u64, cpu_ns: u64) {
        let off = end_ns
            .saturating_sub(self.woke_ns)
            .saturating_sub(cpu_ns)
            .saturating_sub(self.gaps_ns);
        log.push(OffCpu::within(cycle_start_ns, end_ns, off));
    }
}

/// The gap from the previous cycle's end (`prev_end_ns`) to this wait's start: beyond the
/// work done there, off-CPU.
pub fn between_cycles(log: &mut StallLog, prev_end_ns: u64, start_ns: u64) {
    let gap = start_ns.saturating_sub(prev_end_ns);
    if prev_end_ns != 0 && gap > BETWEEN_CYCLES_WORK_NS {
        log.push(OffCpu::within(
            prev_end_ns,
            start_ns,
            gap - BETWEEN_CYCLES_WORK_NS,
        ));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const US: u64 = 1_000;
    const BUDGET: u64 = 500 * US;

    fn log_of(intervals: &[OffCpu]) -> StallLog {
        let mut log = StallLog::new();
        for &i in intervals {
            log.push(i);
        }
        log
    }

    #[test]
    fn an_interval_counts_only_its_part_inside_the_window() {
        let s = OffCpu::exact(100, 200);
        assert_eq!(s.inside(0, 1000), 100);
        assert_eq!(s.inside(150, 1000), 50);
        assert_eq!(s.inside(0, 120), 20);
        assert_eq!(s.inside(200, 1000), 0);
        assert_eq!(s.inside(300, 1000), 0);
        // 30 somewhere in [100, 200]: after 150 at least 30 - 50 < 0, after 80 all 30.
        let w = OffCpu::within(100, 200, 30);
        assert_eq!(
            (w.inside(80, 1000), w.inside(110, 1000), w.inside(150, 1000)),
            (30, 20, 0)
        );
        assert_eq!(w.inside(0, 190), 20);
        // More than the interval holds is clipped; a reversed interval is empty.
        assert_eq!(OffCpu::within(100, 200, 500).ns, 100);
        assert_eq!(OffCpu::exact(200, 100).ns, 0);
    }

    #[test]
    fn a_late_answer_inside_a_long_enough_stall_is_a_stall_miss() {
        // Frame published at 1 ms; a 2 ms host preemption from 1.1 ms; screw at 3.2 ms, 1.7 ms
        // past the deadline (1.5 ms): the stall (2 ms after publication) explains it.
        let p = 1_000 * US;
        let log = log_of(&[OffCpu::exact(1_100 * US, 3_100 * US)]);
        let s = split_frame_misses(1, p, p, 3_200 * US, BUDGET, &log);
        assert_eq!(
            s,
            MissSplit {
                misses: 1,
                in_stalls: 1,
                stall_ns: 2_000 * US
            }
        );
        // The same stall ending before the frame's publication explains nothing.
        let s = split_frame_misses(1, 3_150 * US, 3_150 * US, 3_700 * US, BUDGET, &log);
        assert_eq!((s.misses, s.in_stalls, s.stall_ns), (1, 0, 0));
    }

    #[test]
    fn a_stall_shorter_than_the_lateness_leaves_the_miss_outside() {
        // Screw 300 us late; only 200 us of stall after the frame's publication.
        let p = 10_000 * US;
        let log = log_of(&[
            OffCpu::exact(9_000 * US, 10_100 * US), // mostly before the frame
            OffCpu::within(10_300 * US, 10_800 * US, 100 * US),
        ]);
        let s = split_frame_misses(1, p, p, p + BUDGET + 300 * US, BUDGET, &log);
        assert_eq!(
            s,
            MissSplit {
                misses: 1,
                in_stalls: 0,
                stall_ns: 200 * US
            }
        );
        // An answer in time is no miss, whatever the stall.
        let s = split_frame_misses(1, p, p, p + BUDGET, BUDGET, &log);
        assert_eq!((s.misses, s.in_stalls), (0, 0));
    }

    #[test]
    fn superseded_frames_take_the_verdict_of_the_oldest() {
        // Three frames 1 ms apart arrive while the thread is preempted from 0.2 ms to 2.4 ms;
        // the screw answering the newest goes out at 2.45 ms, in time for it.
        let log = log_of(&[OffCpu::exact(200 * US, 2_400 * US)]);
        let s = split_frame_misses(3, 0, 2_000 * US, 2_450 * US, BUDGET, &log);
        // The oldest (published at 0) is unstamped: nothing is attributed.
        assert_eq!((s.misses, s.in_stalls), (2, 0));
        let s = split_frame_misses(3, 100 * US, 2_000 * US, 2_450 * US, BUDGET, &log);
        // Oldest: 1.85 ms late, 2.2 ms of stall -> both superseded frames are stall misses.
        assert_eq!(
            s,
            MissSplit {
                misses: 2,
                in_stalls: 2,
                stall_ns: 2_200 * US
            }
        );
        // A short stall: the oldest's lateness is not covered, the two misses stay outside.
        let log = log_of(&[OffCpu::exact(1_500 * US, 2_400 * US)]);
        let s = split_frame_misses(3, 100 * US, 2_000 * US, 2_450 * US, BUDGET, &log);
        assert_eq!(
            s,
            MissSplit {
                misses: 2,
                in_stalls: 0,
                stall_ns: 900 * US
            }
        );
    }

    #[test]
    fn stall_misses_never_exceed_misses_and_totals_match_frame_mode_misses() {
        let log = log_of(&[OffCpu::exact(0, u64::MAX / 2)]);
        for n in 0..5u64 {
            for (old, new, screw) in [(1, 2, 3), (1, 2, u64::MAX / 4), (5, 5, 0), (0, 0, 9)] {
                let s = split_frame_misses(n, old, new, screw, BUDGET, &log);
                let m = crate::stats::frame_mode_misses(n, new, screw, BUDGET);
                assert_eq!(s.misses, m);
                assert!(s.in_stalls <= s.misses, "{n} {old} {new} {screw}: {s:?}");
            }
        }
    }

    #[test]
    fn the_probe_records_a_late_wake_spin_gaps_and_the_off_cpu_rest() {
        let mut log = StallLog::new();
        // Sleep to 1000 us, woke at 1300 us; spin reads every 0.1 us, one 400 us gap.
        let mut probe = WaitProbe::new(0);
        probe.woke(&mut log, 1_000 * US, 1_300 * US);
        probe.spun(&mut log, 1_300 * US + 100);
        probe.spun(&mut log, 1_700 * US + 100);
        // Cycle 1700.1 -> 1800 us wall, 40 us of CPU over the wait and the cycle: of the
        // 500 us from the wake-up, 400 us were the gap, 60 us more off-CPU in the cycle.
        probe.finish(&mut log, 1_700 * US + 100, 1_800 * US, 40 * US);
        // A frame published at 1100 us: 200 us late wake-up + 400 us gap + 60 us.
        assert_eq!(log.inside(1_100 * US, 1_800 * US), 660 * US);
        // Published during the gap, at 1500 us: 200 us of it, and the 60 us.
        assert_eq!(log.inside(1_500 * US, 1_800 * US), 200 * US + 100 + 60 * US);
        // A short gap (the loop's work) is no stall.
        let mut quiet = StallLog::new();
        let mut probe = WaitProbe::new(0);
        probe.spun(&mut quiet, MIN_GAP_NS);
        assert_eq!(quiet.inside(0, u64::MAX), 0);
        between_cycles(&mut quiet, 1_000, 1_000 + BETWEEN_CYCLES_WORK_NS);
        assert_eq!(quiet.inside(0, u64::MAX), 0);
        between_cycles(&mut quiet, 1_000, 1_000 + BETWEEN_CYCLES_WORK_NS + 7);
        assert_eq!(quiet.inside(0, u64::MAX), 7);
    }

    #[test]
    fn the_ring_keeps_the_newest_intervals() {
        let mut log = StallLog::new();
        for k in 0..(SLOTS as u64 + 4) {
            log.push(OffCpu::exact(k * 10, k * 10 + 1));
        }
        assert_eq!(log.inside(0, u64::MAX), SLOTS as u64);
        assert_eq!(log.inside(0, 40), 0, "the four oldest are forgotten");
    }
}
