//! The fixed-rate limiter of clock mode: absolute deadlines on CLOCK_MONOTONIC, sleep with
//! clock_nanosleep(TIMER_ABSTIME) to just before the deadline, then spin to it only when
//! spinning is allowed (thread pinned and not SCHED_FIFO: a FIFO thread that spins is
//! throttled by the kernel, iceoryx2.md). Also the `--bare-loop` measurement.

use serde::Serialize;
use viservo_protocol::monotonic_ns;
pub use viservo_protocol::sleep_until;

/// One wake-up of the limiter.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Tick {
    /// The deadline this cycle belongs to.
    pub deadline_ns: u64,
    /// When the wait returned.
    pub start_ns: u64,
    /// Whole periods that passed without a cycle (the cycle before overran): each is a miss.
    pub skipped_deadlines: u64,
}

impl Tick {
    pub fn lateness_ns(&self) -> u64 {
        self.start_ns.saturating_sub(self.deadline_ns)
    }
}

/// Absolute-deadline rate limiter. Allocation-free.
#[derive(Debug, Clone)]
pub struct RateLimiter {
    period_ns: u64,
    spin_ns: u64,
    spin: bool,
    next_deadline_ns: u64,
}

impl RateLimiter {
    /// First deadline one period after `start_ns`.
    pub fn new(period_ns: u64, spin_ns: u64, spin: bool, start_ns: u64) -> Self {
        Self {
            period_ns,
            spin_ns: spin_ns.min(period_ns),
            spin,
            next_deadline_ns: start_ns + period_ns,
        }
    }

    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// Waits for the next deadline and returns it. When the caller overran past later
    /// deadlines, those are skipped (counted) so the loop keeps its phase instead of bursting.
    pub fn wait(&mut self) -> Tick {
        let deadline = self.next_deadline_ns;
        let sleep_target = if self.spin {
            deadline.saturating_sub(self.spin_ns)
        } else {
            deadline
        };
        let mut now = monotonic_ns();
        while now < sleep_target {
            sleep_until(sleep_target);
            now = monotonic_ns();
        }
        if self.spin {
            while now < deadline {
                std::hint::spin_loop();
                now = monotonic_ns();
            }
        } else {
            while now < deadline {
                sleep_until(deadline);
                now = monotonic_ns();
            }
        }
        let behind = (now - deadline) / self.period_ns;
        self.next_deadline_ns = deadline + (behind + 1) * self.period_ns;
        Tick {
            deadline_ns: deadline,
            start_ns: now,
            skipped_deadlines: behind,
        }
    }
}

/// Percentiles of a latency distribution, microseconds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Percentiles {
    pub p50: f64,
    pub p90: f64,
    pub p99: f64,
    pub p999: f64,
    pub max: f64,
    pub count: u64,
}

impl Percentiles {
    pub fn from_histogram_ns(h: &hdrhistogram::Histogram<u64>) -> Self {
        let us = |q: f64| h.value_at_quantile(q) as f64 / 1e3;
        Self {
            p50: us(0.5),
            p90: us(0.9),
            p99: us(0.99),
            p999: us(0.999),
            max: h.max() as f64 / 1e3,
            count: h.len(),
        }
    }
}

/// What `--bare-loop` prints.
#[derive(Debug, Clone, Serialize)]
pub struct BareLoopReport {
    pub rate_hz: f64,
    pub seconds: f64,
    pub spin: bool,
    pub cycles: u64,
    /// Cycles that started more than one period late, plus skipped deadlines (clock mode's
    /// miss).
    pub deadline_misses: u64,
    /// The budget the next count uses (frame mode's miss threshold), us.
    pub budget_us: f64,
    /// Cycles that started more than the budget late, plus skipped deadlines: the machine's
    /// own late wake-ups at the threshold frame mode counts a miss at.
    pub late_over_budget: u64,
    pub lateness_us: Percentiles,
    /// The lateness histogram (ns) in hdrhistogram's V2 format, so slices of a run can be
    /// merged (`viservo bench --rounds`).
    pub lateness_hdr_v2: Vec<u8>,
}

/// Runs the limiter with no work for `seconds` and measures each wake-up's lateness, counting
/// late cycles past a period and past `budget_ns`.
pub fn bare_loop(
    rate_hz: f64,
    spin_ns: u64,
    spin: bool,
    seconds: f64,
    budget_ns: u64,
) -> Result<BareLoopReport, hdrhistogram::CreationError> {
    let period_ns = (1e9 / rate_hz).round() as u64;
    let mut hist = hdrhistogram::Histogram::<u64>::new_with_bounds(1, 10_000_000_000, 3)?;
    let start = monotonic_ns();
    let end = start + (seconds * 1e9) as u64;
    let mut limiter = RateLimiter::new(period_ns, spin_ns, spin, start);
    let (mut cycles, mut misses, mut over_budget) = (0u64, 0u64, 0u64);
    loop {
        let tick = limiter.wait();
        if tick.start_ns >= end {
            break;
        }
        cycles += 1;
        let late = tick.lateness_ns();
        misses += tick.skipped_deadlines + u64::from(late > period_ns);
        over_budget += tick.skipped_deadlines + u64::from(late > budget_ns);
        hist.saturating_record(late.max(1));
    }
    let mut lateness_hdr_v2 = Vec::new();
    // Serialising into a Vec fails only on a histogram it cannot encode: then no histogram.
    if hdrhistogram::serialization::Serializer::serialize(
        &mut hdrhistogram::serialization::V2Serializer::new(),
        &hist,
        &mut lateness_hdr_v2,
    )
    .is_err()
    {
        lateness_hdr_v2.clear();
    }
    Ok(BareLoopReport {
        rate_hz,
        seconds,
        spin,
        cycles,
        deadline_misses: misses,
        budget_us: budget_ns as f64 / 1e3,
        late_over_budget: over_budget,
        lateness_us: Percentiles::from_histogram_ns(&hist),
        lateness_hdr_v2,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Phase property, whatever the scheduler does: every deadline is start + k periods, a tick
    /// never starts before its deadline, and the next deadline comes right after the skipped
    /// ones (no burst of catch-up cycles, no drift).
    #[test]
    fn deadlines_advance_by_whole_periods_and_skip_when_overrun() {
        let period = 2_000_000;
        let start = monotonic_ns();
        let mut l = RateLimiter::new(period, 0, false, start);
        let a = l.wait();
        assert_eq!(a.deadline_ns, start + period);
        assert!(a.start_ns >= a.deadline_ns);
        // Overrun to 2.5 periods past `a`'s deadline: the deadlines that passed meanwhile are
        // skipped and counted, keeping the phase.
        sleep_until(a.deadline_ns + 2 * period + period / 2);
        let b = l.wait();
        assert_eq!(
            b.deadline_ns,
            a.deadline_ns + (a.skipped_deadlines + 1) * period
        );
        assert!(b.start_ns >= a.deadline_ns + 2 * period + period / 2);
        assert_eq!(b.skipped_deadlines, (b.start_ns - b.deadline_ns) / period);
        // Deadlines a + p and a + 2p both passed before `b` started; at most one of them is
        // b's, so at least one was skipped, by `a` (when it started late itself) or by `b`.
        assert!(
            a.skipped_deadlines + b.skipped_deadlines >= 1,
            "{a:?} {b:?}"
        );
        let c = l.wait();
        assert_eq!(
            c.deadline_ns,
            b.deadline_ns + (b.skipped_deadlines + 1) * period
        );
        assert_eq!((c.deadline_ns - start) % period, 0);
        assert!(c.start_ns >= c.deadline_ns);
    }
}
