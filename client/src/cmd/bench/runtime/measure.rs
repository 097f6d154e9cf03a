//! The receiving side of the bench: the frame source's wait for the screw answering each
//! frame (end-to-end latency and the per-stage breakdown from the stamps the screw carries),
//! its report to the bench parent, and the raw iceoryx2 ping-pong.
//!
//! Placement: the frame source is the receiver, as the pinging side of the raw round trip
//! is: it publishes a frame, waits for the screw answering it (spinning in busy-poll mode,
//! sleeping on the screw event otherwise), records, then sleeps to its next absolute
//! deadline. So only the daemon spins between frames, as only the echo does in the raw
//! baseline; the bench parent sleeps and reads the source's report at the end.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Duration;

use anyhow::Context;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::ipc;
use serde::{Deserialize, Serialize};
use viservo_protocol::{monotonic_ns, FeatureFrame, ScrewReader, ScrewStatus, VelocityScrew};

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
    /// The same over the window's first and last `edge` seconds (steadiness of long runs).
    pub compute_first: Latency,
    pub compute_last: Latency,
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
    /// Frames whose answer did not come within the receiver's timeout (100 ms).
    pub answers_timed_out: u64,
    /// The source's own lateness: frame deadline (its capture stamp) -> publish.
    pub source_lateness: Latency,
    /// Frames the source published more than half a period after their deadline (a frame-mode
    /// daemon waiting 1.5 periods from its previous cycle counts a miss for such a frame).
    pub source_late_frames: u64,
    /// The source's own publish: its frame's publish stamp -> sent and notified.
    pub source_publish_delay: Latency,
    /// Answers later than the frame's publication + the daemon's budget (frame mode's
    /// misses as the receiver sees them), and those the source's publish delay explains (at
    /// least the lateness: the daemon could not see the frame before).
    pub late_answers: u64,
    pub late_answers_in_source_stalls: u64,
    /// Publish stamps before which a screw counts in `compute_first`, from which in
    /// `compute_last`.
    first_until_ns: u64,
    last_from_ns: u64,
    /// Screws by status name (the non-Ok ones carry no timing).
    pub by_status: BTreeMap<String, u64>,
}

impl ScrewSamples {
    /// Empty samples; screws published before `first_until_ns` also count in
    /// `compute_first`, those from `last_from_ns` on in `compute_last`.
    pub fn new(first_until_ns: u64, last_from_ns: u64) -> anyhow::Result<Self> {
        Ok(ScrewSamples {
            end_to_end: Latency::new()?,
            frame_to_screw_publish: Latency::new()?,
            receive: Latency::new()?,
            estimation: Latency::new()?,
            control: Latency::new()?,
            publish: Latency::new()?,
            compute: Latency::new()?,
            compute_first: Latency::new()?,
            compute_last: Latency::new()?,
            wake: Latency::new()?,
            frame_age: Latency::new()?,
            cycle_period: Latency::new()?,
            screws: 0,
            screws_missed: 0,
            frames_unanswered: 0,
            answers_timed_out: 0,
            source_lateness: Latency::new()?,
            source_late_frames: 0,
            source_publish_delay: Latency::new()?,
            late_answers: 0,
            late_answers_in_source_stalls: 0,
            first_until_ns,
            last_from_ns,
            by_status: BTreeMap::new(),
        })
    }

    pub fn add(&mut self, s: &VelocityScrew, received_ns: u64, last: Option<&VelocityScrew>) {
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
        if s.publish_ns < self.first_until_ns {
            self.compute_first
                .record_ns(d(s.cycle_start_ns, s.publish_ns));
        }
        if s.publish_ns >= self.last_from_ns {
            self.compute_last
                .record_ns(d(s.cycle_start_ns, s.publish_ns));
        }
        self.wake.record_ns(d(s.frame_publish_ns, s.cycle_start_ns));
        self.frame_age
            .record_ns(d(s.frame_capture_ns, s.cycle_start_ns));
    }
}

/// The histograms by name, in a fixed order (the report's layout).
macro_rules! histograms {
    ($s:expr) => {
        [
            ("end_to_end", &$s.end_to_end),
            ("frame_to_screw_publish", &$s.frame_to_screw_publish),
            ("receive", &$s.receive),
            ("estimation", &$s.estimation),
            ("control", &$s.control),
            ("publish", &$s.publish),
            ("compute", &$s.compute),
            ("compute_first", &$s.compute_first),
            ("compute_last", &$s.compute_last),
            ("wake", &$s.wake),
            ("frame_age", &$s.frame_age),
            ("cycle_period", &$s.cycle_period),
            ("source_lateness", &$s.source_lateness),
            ("source_publish_delay", &$s.source_publish_delay),
        ]
    };
}

/// What the source hands the bench parent: the counters and every histogram in
/// hdrhistogram's V2 format.
#[derive(Serialize, Deserialize)]
struct Report {
    screws: u64,
    screws_missed: u64,
    frames_unanswered: u64,
    answers_timed_out: u64,
    source_late_frames: u64,
    late_answers: u64,
    late_answers_in_source_stalls: u64,
    by_status: BTreeMap<String, u64>,
    /// name -> (V2 bytes, negative samples).
    histograms: BTreeMap<String, (Vec<u8>, u64)>,
}

impl ScrewSamples {
    /// Writes the report to `path` (through a temporary file and a rename, so the parent
    /// never reads half of it).
    pub fn write_report(&self, path: &Path) -> anyhow::Result<()> {
        let mut histograms = BTreeMap::new();
        for (name, l) in histograms!(self) {
            histograms.insert(name.to_string(), (l.serialize()?, l.negative));
        }
        let report = Report {
            screws: self.screws,
            screws_missed: self.screws_missed,
            frames_unanswered: self.frames_unanswered,
            answers_timed_out: self.answers_timed_out,
            source_late_frames: self.source_late_frames,
            late_answers: self.late_answers,
            late_answers_in_source_stalls: self.late_answers_in_source_stalls,
            by_status: self.by_status.clone(),
            histograms,
        };
        let tmp = path.with_extension("tmp");
        std::fs::write(&tmp, serde_json::to_vec(&report)?)
            .with_context(|| format!("writing {}", tmp.display()))?;
        std::fs::rename(&tmp, path).with_context(|| format!("renaming to {}", path.display()))?;
        Ok(())
    }

    /// Reads a report written by [`ScrewSamples::write_report`].
    pub fn read_report(path: &Path) -> anyhow::Result<Self> {
        let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
        let report: Report = serde_json::from_slice(&bytes)
            .with_context(|| format!("parsing the source's report {}", path.display()))?;
        let mut out = ScrewSamples::new(0, u64::MAX)?;
        out.screws = report.screws;
        out.screws_missed = report.screws_missed;
        out.frames_unanswered = report.frames_unanswered;
        out.answers_timed_out = report.answers_timed_out;
        out.source_late_frames = report.source_late_frames;
        out.late_answers = report.late_answers;
        out.late_answers_in_source_stalls = report.late_answers_in_source_stalls;
        out.by_status = report.by_status;
        let mut missing = Vec::new();
        let names: Vec<&str> = histograms!(out).iter().map(|(n, _)| *n).collect();
        for name in names {
            let Some((bytes, negative)) = report.histograms.get(name) else {
                missing.push(name);
                continue;
            };
            *out.histogram_mut(name) = Latency::deserialize(bytes, *negative)?;
        }
        anyhow::ensure!(
            missing.is_empty(),
            "the source's report lacks the histograms {missing:?}"
        );
        Ok(out)
    }
}

impl ScrewSamples {
    /// The histogram named `name` in [`histograms!`] (the last one for any other name).
    fn histogram_mut(&mut self, name: &str) -> &mut Latency {
        match name {
            "end_to_end" => &mut self.end_to_end,
            "frame_to_screw_publish" => &mut self.frame_to_screw_publish,
            "receive" => &mut self.receive,
            "estimation" => &mut self.estimation,
            "control" => &mut self.control,
            "publish" => &mut self.publish,
            "compute" => &mut self.compute,
            "compute_first" => &mut self.compute_first,
            "compute_last" => &mut self.compute_last,
            "wake" => &mut self.wake,
            "frame_age" => &mut self.frame_age,
            "cycle_period" => &mut self.cycle_period,
            "source_lateness" => &mut self.source_lateness,
            _ => &mut self.source_publish_delay,
        }
    }

    /// Adds another slice's samples of the same mode (`--rounds`).
    pub fn merge(&mut self, other: &ScrewSamples) -> anyhow::Result<()> {
        for (name, l) in histograms!(other) {
            self.histogram_mut(name).merge(l)?;
        }
        self.screws += other.screws;
        self.screws_missed += other.screws_missed;
        self.frames_unanswered += other.frames_unanswered;
        self.answers_timed_out += other.answers_timed_out;
        self.source_late_frames += other.source_late_frames;
        self.late_answers += other.late_answers;
        self.late_answers_in_source_stalls += other.late_answers_in_source_stalls;
        for (k, v) in &other.by_status {
            *self.by_status.entry(k.clone()).or_insert(0) += v;
        }
        Ok(())
    }
}

/// How the receiver waits for a screw: spinning on the board, or sleeping on the screw event
/// (the daemon and the echo notify it after every screw).
#[derive(Clone, Copy)]
pub enum AnswerWait<'a> {
    Spin,
    Event(&'a Listener<ipc::Service>),
}

/// Waits until the newest screw answers frame `sequence` (its `frame_sequence` is at least
/// `sequence`: in clock mode the first cycle that used the frame) or `until_ns` passes.
/// Returns the screw and when it was seen.
pub fn await_answer(
    reader: &mut ScrewReader<ipc::Service>,
    wait: AnswerWait,
    sequence: u64,
    until_ns: u64,
) -> anyhow::Result<Option<(VelocityScrew, u64)>> {
    loop {
        if let Some((_, s)) = reader.latest() {
            if s.frame_sequence >= sequence {
                return Ok(Some((s, monotonic_ns())));
            }
        }
        let now = monotonic_ns();
        if now >= until_ns {
            return Ok(None);
        }
        match wait {
            AnswerWait::Spin => std::hint::spin_loop(),
            AnswerWait::Event(l) => {
                l.timed_wait(|_| {}, Duration::from_nanos(until_ns - now))
                    .context("waiting on the screw event")?;
            }
        }
    }
}

/// The transport alone: ping (a FeatureFrame) -> echo process -> pong (a VelocityScrew on
/// the screw board), the daemon's two transports with no work between them.
pub struct PingPong {
    pub rtt: Latency,
    pub lost: u64,
}

impl PingPong {
    /// Adds another slice's round trips (`--rounds`).
    pub fn merge(&mut self, other: &PingPong) -> anyhow::Result<()> {
        self.lost += other.lost;
        self.rtt.merge(&other.rtt)
    }
}

/// The pinging side's ports.
pub struct PingPorts<'a> {
    pub publisher: &'a Publisher<ipc::Service, FeatureFrame, ()>,
    pub frame_notifier: &'a Notifier<ipc::Service>,
    pub reader: &'a mut ScrewReader<ipc::Service>,
    /// Sleep on the pong event instead of busy-polling.
    pub listener: Option<&'a Listener<ipc::Service>>,
}

/// Pings at `rate_hz` for `seconds`; each pong is awaited by busy-polling, or by sleeping on
/// the screw event when the ports have a listener.
pub fn ping_pong(
    ports: &mut PingPorts,
    template: &FeatureFrame,
    rate_hz: f64,
    seconds: f64,
    progress: &mut dyn FnMut(f64),
) -> anyhow::Result<PingPong> {
    let (publisher, frame_notifier) = (ports.publisher, ports.frame_notifier);
    let wait = match ports.listener {
        Some(l) => AnswerWait::Event(l),
        None => AnswerWait::Spin,
    };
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
        match await_answer(ports.reader, wait, seq, timeout)? {
            Some((pong, received)) if pong.frame_sequence == seq => {
                out.rtt.record_ns(received as i64 - frame.publish_ns as i64);
            }
            _ => out.lost += 1,
        }
        let behind = monotonic_ns().saturating_sub(deadline) / period_ns;
        deadline += (behind + 1) * period_ns;
    }
    progress(1.0);
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn screw(sequence: u64, frame_sequence: u64, t0: u64) -> VelocityScrew {
        let mut s = VelocityScrew::zero(ScrewStatus::Ok);
        s.sequence = sequence;
        s.frame_sequence = frame_sequence;
        s.frame_capture_ns = t0;
        s.frame_publish_ns = t0 + 1_000;
        s.cycle_start_ns = t0 + 3_000;
        s.receive_ns = t0 + 4_000;
        s.estimation_done_ns = t0 + 9_000;
        s.control_done_ns = t0 + 9_500;
        // Compute time grows with the sequence: 7 us, 8 us, ...
        s.publish_ns = t0 + 9_000 + sequence * 1_000;
        s
    }

    #[test]
    fn stamps_gaps_and_the_window_edges_are_counted_and_survive_the_report() {
        // First part: screws published before 2.5 ms; last part: from 4.5 ms on.
        let mut samples = ScrewSamples::new(2_500_000, 4_500_000).unwrap();
        let mut last = None;
        // Sequence 4 never arrives (a gap), frame 4 is never answered.
        for (k, seq) in [1u64, 2, 3, 5, 6].iter().enumerate() {
            let s = screw(*seq, *seq, (k as u64 + 1) * 1_000_000);
            samples.add(&s, s.publish_ns + 2_000, last.as_ref());
            last = Some(s);
        }
        assert_eq!(samples.screws, 5);
        assert_eq!(samples.screws_missed, 1);
        assert_eq!(samples.frames_unanswered, 1);
        // end to end = frame publish -> receive = 10 us + sequence us.
        assert_eq!(samples.end_to_end.len(), 5);
        assert!((samples.end_to_end.summary().max - 16.0).abs() < 0.05);
        // compute = cycle start -> publish = 6 us + sequence us; first part: sequences 1, 2.
        assert_eq!(samples.compute_first.len(), 2);
        assert!((samples.compute_first.summary().max - 8.0).abs() < 0.05);
        assert_eq!(samples.compute_last.len(), 1);
        assert!((samples.compute_last.summary().max - 12.0).abs() < 0.05);

        let path = std::env::temp_dir().join(format!("viservo-report-{}.json", std::process::id()));
        samples.write_report(&path).unwrap();
        let back = ScrewSamples::read_report(&path).unwrap();
        let mut twice = ScrewSamples::read_report(&path).unwrap();
        let _ = std::fs::remove_file(&path);
        assert_eq!(back.screws, 5);
        assert_eq!(back.screws_missed, 1);
        assert_eq!(back.frames_unanswered, 1);
        assert_eq!(back.by_status, samples.by_status);
        for ((name, a), (_, b)) in histograms!(samples).iter().zip(histograms!(back).iter()) {
            assert_eq!(a.len(), b.len(), "{name}");
            if a.len() > 0 {
                assert_eq!(a.summary(), b.summary(), "{name}");
            }
        }

        // Two slices of `--rounds`: every histogram and counter adds up.
        twice.merge(&back).unwrap();
        assert_eq!((twice.screws, twice.screws_missed), (10, 2));
        assert_eq!(twice.by_status.values().sum::<u64>(), 10);
        for ((name, a), (_, b)) in histograms!(samples).iter().zip(histograms!(twice).iter()) {
            assert_eq!(2 * a.len(), b.len(), "{name}");
        }
    }
}
