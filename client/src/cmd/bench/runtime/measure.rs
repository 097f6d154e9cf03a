//! The receiving side of the bench: collects the daemon's screws (end-to-end latency and the
//! per-stage breakdown from the stamps they carry) and runs the raw iceoryx2 ping-pong.
//!
//! The receiver must not steal the core the daemon spins on, so it sleeps until shortly before
//! the next screw can exist and spins only from there: in frame modes the next screw answers
//! the next frame, which the source publishes no earlier than its capture deadline (previous
//! capture + one period); in clock mode the next cycle starts about one period after the
//! previous one. A screw already waiting when the receiver wakes was observed late; those are
//! counted (`observed_late`) so a figure inflated by the receiver itself is visible, and the
//! receiver-independent part (frame publish -> screw publish, both stamped by the senders) is
//! reported beside the end-to-end figure.

use std::collections::BTreeMap;
use std::time::Duration;

use anyhow::Context;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::ipc;
use viservo_protocol::{monotonic_ns, FeatureFrame, ScrewStatus, VelocityScrew};

use super::stats::Latency;
use viservo_protocol::sleep_until;

/// What the daemon's screws say about one run.
pub struct ScrewSamples {
    /// Frame publish (source) -> screw receive (here).
    pub end_to_end: Latency,
    /// Frame publish (source) -> screw publish (daemon): no receiver in it.
    pub frame_to_screw_publish: Latency,
    /// Cycle start -> frame taken.
    pub receive: Latency,
    /// Frame taken -> estimation done.
    pub estimation: Latency,
    /// Estimation done -> control done.
    pub control: Latency,
    /// Control done -> publish.
    pub publish: Latency,
    /// Cycle start -> publish: the daemon's own work.
    pub compute: Latency,
    /// Frame publish -> cycle start: how late the cycle started after its frame (frame mode).
    pub wake: Latency,
    /// Frame capture -> cycle start: the frame's age when the cycle used it (clock mode).
    pub frame_age: Latency,
    /// Cycle start to the next cycle's start (consecutive screws only).
    pub cycle_period: Latency,
    pub screws: u64,
    /// Screw sequence numbers that never reached us.
    pub screws_missed: u64,
    /// Frames the daemon did not answer (gaps in the frame sequences it answered).
    pub frames_unanswered: u64,
    /// Screws already waiting when the receiver woke up (their end-to-end is an upper bound).
    pub observed_late: u64,
    /// Screws by status name (the non-Ok ones carry no timing).
    pub by_status: BTreeMap<String, u64>,
}

impl ScrewSamples {
    fn new() -> anyhow::Result<Self> {
        Ok(ScrewSamples {
            end_to_end: Latency::new()?,
            frame_to_screw_publish: Latency::new()?,
            receive: Latency::new()?,
            estimation: Latency::new()?,
            control: Latency::new()?,
            publish: Latency::new()?,
            compute: Latency::new()?,
            wake: Latency::new()?,
            frame_age: Latency::new()?,
            cycle_period: Latency::new()?,
            screws: 0,
            screws_missed: 0,
            frames_unanswered: 0,
            observed_late: 0,
            by_status: BTreeMap::new(),
        })
    }

    fn add(&mut self, s: &VelocityScrew, received_ns: u64, last: Option<&VelocityScrew>) {
        self.screws += 1;
        let status = s.status();
        let name = status.map(|st| st.name()).unwrap_or("unknown");
        *self.by_status.entry(name.to_string()).or_insert(0) += 1;
        if let Some(prev) = last {
            let gap = s.sequence.saturating_sub(prev.sequence);
            self.screws_missed += gap.saturating_sub(1);
            if gap == 1 && prev.cycle_start_ns != 0 && s.cycle_start_ns != 0 {
                self.cycle_period
                    .record_ns(s.cycle_start_ns as i64 - prev.cycle_start_ns as i64);
            }
            if s.frame_sequence > prev.frame_sequence && prev.frame_sequence != 0 {
                self.frames_unanswered += s.frame_sequence - prev.frame_sequence - 1;
            }
        }
        let timed = matches!(status, Some(ScrewStatus::Ok | ScrewStatus::Converged))
            && s.frame_sequence != 0;
        if !timed {
            return;
        }
        let d = |a: u64, b: u64| b as i64 - a as i64;
        // Clock mode answers the same frame on several cycles: its end-to-end and age count
        // once per cycle that used it, which is what the robot sees.
        self.end_to_end
            .record_ns(d(s.frame_publish_ns, received_ns));
        self.frame_to_screw_publish
            .record_ns(d(s.frame_publish_ns, s.publish_ns));
        self.receive.record_ns(d(s.cycle_start_ns, s.receive_ns));
        self.estimation
            .record_ns(d(s.receive_ns, s.estimation_done_ns));
        self.control
            .record_ns(d(s.estimation_done_ns, s.control_done_ns));
        self.publish.record_ns(d(s.control_done_ns, s.publish_ns));
        self.compute.record_ns(d(s.cycle_start_ns, s.publish_ns));
        self.wake.record_ns(d(s.frame_publish_ns, s.cycle_start_ns));
        self.frame_age
            .record_ns(d(s.frame_capture_ns, s.cycle_start_ns));
    }
}

/// When the screw after `s` can first exist (CLOCK_MONOTONIC ns).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NextScrew {
    /// Frame modes: not before the next frame's capture deadline.
    AfterNextFrame,
    /// Clock mode: about one period after this cycle's start, less a typical lateness.
    AfterNextCycle,
}

impl NextScrew {
    fn earliest_ns(self, s: &VelocityScrew, period_ns: u64) -> Option<u64> {
        match self {
            NextScrew::AfterNextFrame if s.frame_capture_ns != 0 => {
                Some(s.frame_capture_ns + period_ns)
            }
            NextScrew::AfterNextCycle if s.cycle_start_ns != 0 => {
                Some((s.cycle_start_ns + period_ns).saturating_sub(period_ns / 5))
            }
            _ => None,
        }
    }
}

/// One poll interval of the receiving side: yield the CPU rather than spin on it. With the
/// daemon spinning on one of the machine's two vCPUs, a receiver that held the other would be
/// the one preempted when the frame source wakes, and would see the screw a scheduler slice
/// (hundreds of us) late; yielding lets the source run at once and the receiver right after.
fn spin_politely() {
    std::thread::yield_now();
}

/// How long before the earliest arrival the receiver starts spinning (its own wake-up
/// latency on this kind of VM is tens of us).
fn spin_margin_ns(period_ns: u64) -> u64 {
    (period_ns / 4).min(100_000)
}

/// Receives screws for `seconds`, sleeping until shortly before each can arrive.
pub fn collect_screws(
    subscriber: &Subscriber<ipc::Service, VelocityScrew, ()>,
    period_ns: u64,
    next: NextScrew,
    seconds: f64,
    progress: &mut dyn FnMut(f64),
) -> anyhow::Result<ScrewSamples> {
    let mut out = ScrewSamples::new()?;
    // Drop what queued up during the warm-up.
    while subscriber.receive().context("draining screws")?.is_some() {}
    let start = monotonic_ns();
    let end = start + (seconds * 1e9) as u64;
    let margin = spin_margin_ns(period_ns);
    let mut last: Option<VelocityScrew> = None;
    let mut expected: Option<u64> = None;
    let mut next_progress = start;
    loop {
        let now = monotonic_ns();
        if now >= end {
            break;
        }
        if now >= next_progress {
            progress((now - start) as f64 / (end - start) as f64);
            next_progress = now + 100_000_000;
        }
        let mut slept = false;
        if let Some(due) = expected {
            if due > now + margin {
                sleep_until(due - margin);
                slept = true;
            }
        }
        // Spin until a screw arrives; give up on the prediction after two periods.
        let give_up = monotonic_ns() + 2 * period_ns + margin;
        let mut first_poll = true;
        loop {
            match subscriber.receive().context("receiving a screw")? {
                Some(sample) => {
                    let received = monotonic_ns();
                    let s = *sample.payload();
                    if slept && first_poll {
                        out.observed_late += 1;
                    }
                    out.add(&s, received, last.as_ref());
                    last = Some(s);
                    expected = next.earliest_ns(&s, period_ns);
                    // Several may be queued (after a stall): take them all before sleeping.
                    first_poll = false;
                    slept = false;
                    continue;
                }
                None if !first_poll => break,
                None => {
                    // Nothing was waiting at the wake-up: from here on arrivals are seen live.
                    slept = false;
                    if monotonic_ns() > give_up {
                        expected = None;
                        break;
                    }
                    spin_politely();
                }
            }
        }
    }
    progress(1.0);
    Ok(out)
}

/// The transport alone: ping (a FeatureFrame) -> echo process -> pong (a VelocityScrew).
pub struct PingPong {
    pub rtt: Latency,
    pub lost: u64,
}

/// The pinging side's ports.
#[derive(Clone, Copy)]
pub struct PingPorts<'a> {
    pub publisher: &'a Publisher<ipc::Service, FeatureFrame, ()>,
    pub frame_notifier: &'a Notifier<ipc::Service>,
    pub subscriber: &'a Subscriber<ipc::Service, VelocityScrew, ()>,
    /// Sleep on the pong event instead of busy-polling.
    pub listener: Option<&'a Listener<ipc::Service>>,
}

/// Pings at `rate_hz` for `seconds`; each pong is awaited by busy-polling, or by sleeping on
/// the screw event when the ports have a listener.
pub fn ping_pong(
    ports: &PingPorts,
    template: &FeatureFrame,
    rate_hz: f64,
    seconds: f64,
    progress: &mut dyn FnMut(f64),
) -> anyhow::Result<PingPong> {
    let PingPorts {
        publisher,
        frame_notifier,
        subscriber,
        listener,
    } = *ports;
    let mut out = PingPong {
        rtt: Latency::new()?,
        lost: 0,
    };
    let period_ns = (1e9 / rate_hz).round() as u64;
    let start = monotonic_ns();
    let end = start + (seconds * 1e9) as u64;
    let mut deadline = start + period_ns;
    let mut frame = *template;
    let mut seq = 0u64;
    let mut next_progress = start;
    while deadline < end {
        sleep_until(deadline);
        if monotonic_ns() < deadline {
            continue;
        }
        if deadline >= next_progress {
            progress((deadline - start) as f64 / (end - start) as f64);
            next_progress = deadline + 100_000_000;
        }
        seq += 1;
        frame.sequence = seq;
        frame.capture_ns = deadline;
        frame.publish_ns = monotonic_ns();
        let sample = publisher.loan_uninit().context("loaning a ping")?;
        sample
            .write_payload(frame)
            .send()
            .context("sending a ping")?;
        frame_notifier.notify().context("notifying a ping")?;
        let timeout = frame.publish_ns + 100_000_000;
        let mut answered = false;
        while !answered && monotonic_ns() < timeout {
            if let Some(l) = listener {
                l.timed_wait(|_| {}, Duration::from_millis(100))
                    .context("waiting on the pong event")?;
            }
            while let Some(pong) = subscriber.receive().context("receiving a pong")? {
                let received = monotonic_ns();
                if pong.frame_sequence == seq {
                    out.rtt.record_ns(received as i64 - frame.publish_ns as i64);
                    answered = true;
                }
            }
            if listener.is_none() {
                // The raw baseline has no third process to let through: a plain spin, as the
                // transport's best case.
                std::hint::spin_loop();
            }
        }
        if !answered {
            out.lost += 1;
        }
        let behind = monotonic_ns().saturating_sub(deadline) / period_ns;
        deadline += (behind + 1) * period_ns;
    }
    progress(1.0);
    Ok(out)
}
