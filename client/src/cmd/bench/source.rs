//! `viservo bench-source` (hidden): the frame generator of `viservo bench`, a separate process.
//!
//! Default role: replays a synthetic camera stream at a fixed rate: N points of a seeded planar
//! target seen from a camera that moves smoothly around the goal pose (so the daemon's
//! homography estimation and law do real work every cycle), published on `<prefix>/frames`
//! with CLOCK_MONOTONIC capture and publish stamps, followed by a wake-up on the frame event.
//! The stream is an open loop (the same whatever the daemon does). With `--wait` the source is
//! also the bench's receiving side: after each frame it waits for the screw answering it
//! (spinning or on the screw event), records its stamps over the window of `--seconds` from
//! `--window-start-ns`, writes the histograms to `--report` when the window ends, and goes on
//! publishing until stopped (the parent reads the daemon's status after the window).
//!
//! `--echo` role: the transport baseline. Every frame received on `<prefix>/frames` is answered
//! at once with a screw on the screw board carrying the frame's stamps, with no computation,
//! so the pinging side measures iceoryx2's own round trip for the daemon's payloads and
//! transports.

use std::time::Duration;

use anyhow::Context;
use iceoryx2::prelude::*;
use nalgebra::{Rotation3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::PathBuf;

use viservo_protocol::services::{self, ServiceNames};
use viservo_protocol::{
    monotonic_ns, sleep_until, FeatureFrame, FeaturePoint, ScrewReader, ScrewStatus, ScrewWriter,
    VelocityScrew,
};

use super::runtime::measure::{await_answer, AnswerWait, ScrewSamples};

/// How the source waits for the screw answering each frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Wait {
    /// Busy-poll the screw board (frame busy-poll mode, like the raw busy-poll ping).
    Spin,
    /// Sleep on the screw event.
    Event,
}

/// Intrinsics of the synthetic camera; the bench writes the same values into the daemon's
/// configuration.
pub const FX: f64 = 800.0;
pub const FY: f64 = 800.0;
pub const CX: f64 = 320.0;
pub const CY: f64 = 240.0;
/// Distance of the target plane from the camera at the goal pose (m).
pub const GOAL_DEPTH: f64 = 1.0;

#[derive(clap::Args, Debug, Clone)]
pub struct Args {
    /// Service-name prefix (the bench gives each run its own).
    #[arg(long)]
    pub prefix: String,
    /// Frames per second.
    #[arg(long, default_value_t = 1000.0)]
    pub rate: f64,
    /// Points per frame.
    #[arg(long, default_value_t = 12)]
    pub points: usize,
    /// Seed of the target's points.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Exit after this many seconds even if nobody stops us (a safety net for a dead parent).
    #[arg(long, default_value_t = 600.0)]
    pub max_seconds: f64,
    /// Echo frames back as screws (transport round-trip baseline) instead of generating them.
    #[arg(long)]
    pub echo: bool,
    /// In echo mode, sleep on the frame event instead of busy-polling.
    #[arg(long)]
    pub event: bool,
    /// Wait for the answer to each frame and measure (without it: an open-loop stream).
    #[arg(long, value_enum)]
    pub wait: Option<Wait>,
    /// Start of the measured window (CLOCK_MONOTONIC ns; frames before it warm up).
    #[arg(long, default_value_t = 0)]
    pub window_start_ns: u64,
    /// Length of the measured window (s).
    #[arg(long, default_value_t = 10.0)]
    pub seconds: f64,
    /// Span of the window's first and last parts whose compute time is kept apart (s).
    #[arg(long, default_value_t = 60.0)]
    pub edge_seconds: f64,
    /// The daemon's budget: an answer later than a frame's publication + this is a miss,
    /// checked against the source's own publish delay (us).
    #[arg(long, default_value_t = 500.0)]
    pub budget_us: f64,
    /// Where to write the measurement when the window ends (needs `--wait`).
    #[arg(long)]
    pub report: Option<PathBuf>,
}

/// The synthetic scene: a planar target (object frame, z = 0) and a camera trajectory.
#[derive(Debug, Clone)]
pub struct Scene {
    pub target: Vec<Vector3<f64>>,
}

impl Scene {
    /// `n` points spread over a 0.3 m square, at least 2 cm apart, from `seed`.
    pub fn new(n: usize, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut target: Vec<Vector3<f64>> = Vec::with_capacity(n);
        while target.len() < n {
            let p = Vector3::new(rng.gen_range(-0.15..0.15), rng.gen_range(-0.15..0.15), 0.0);
            if target.iter().all(|q| (q - p).norm() > 0.02) {
                target.push(p);
            }
        }
        Scene { target }
    }

    /// The camera pose cMo at `t` seconds: a smooth, never-repeating-quickly motion of a few
    /// centimetres and up to ~12 degrees around the goal pose (object straight ahead at 1 m).
    pub fn pose_at(t: f64) -> (Rotation3<f64>, Vector3<f64>) {
        let w = |f: f64| (2.0 * std::f64::consts::PI * f * t).sin();
        let theta_u = Vector3::new(0.12 * w(0.13), 0.10 * w(0.17), 0.20 * w(0.11));
        let trans = Vector3::new(0.05 * w(0.19), 0.04 * w(0.23), GOAL_DEPTH + 0.15 * w(0.07));
        (Rotation3::from_scaled_axis(theta_u), trans)
    }

    /// Pixels of the target seen from pose (r, t): u = fx x/z + cx, v = fy y/z + cy.
    pub fn project(&self, r: &Rotation3<f64>, t: &Vector3<f64>, out: &mut FeatureFrame) {
        out.n_points = 0;
        for (i, p) in self.target.iter().enumerate() {
            let c = r * p + t;
            let point = if c.z > 1e-6 {
                FeaturePoint::new(i as u32, FX * c.x / c.z + CX, FY * c.y / c.z + CY)
            } else {
                FeaturePoint {
                    id: i as u32,
                    ..FeaturePoint::EMPTY
                }
            };
            if out.push(point).is_err() {
                break; // more points than a frame holds: the bench refuses that earlier
            }
        }
    }

    /// The goal image: the target seen from the goal pose (no rotation, 1 m ahead).
    pub fn goal_points(&self) -> Vec<FeaturePoint> {
        let mut f = FeatureFrame::EMPTY;
        self.project(
            &Rotation3::identity(),
            &Vector3::new(0.0, 0.0, GOAL_DEPTH),
            &mut f,
        );
        f.points().to_vec()
    }
}

pub fn run(args: Args) -> anyhow::Result<i32> {
    if !(args.rate.is_finite() && args.rate > 0.0 && args.rate <= 100_000.0) {
        anyhow::bail!("--rate must be in (0, 100000] Hz, got {}", args.rate);
    }
    if args.points == 0 || args.points > viservo_protocol::MAX_FRAME_POINTS {
        anyhow::bail!(
            "--points must be in 1..={}, got {}",
            viservo_protocol::MAX_FRAME_POINTS,
            args.points
        );
    }
    let names = ServiceNames::new(&args.prefix)?;
    let role = if args.echo {
        "bench-echo"
    } else {
        "bench-source"
    };
    let node = services::create_node::<ipc::Service>(&names, role)?;
    if args.echo {
        echo(&node, &names, &args)
    } else {
        generate(&node, &names, &args)
    }
}

/// True once SIGTERM/SIGINT was received (iceoryx2's handler, checked without sleeping).
fn terminated(node: &Node<ipc::Service>) -> bool {
    node.wait(Duration::ZERO).is_err()
}

fn generate(node: &Node<ipc::Service>, names: &ServiceNames, args: &Args) -> anyhow::Result<i32> {
    let frames = services::frames(node, names)?;
    let publisher = frames
        .publisher_builder()
        .create()
        .context("creating the frame publisher")?;
    let wake = services::wake_event(node, &names.frames())?;
    let notifier = wake
        .notifier_builder()
        .create()
        .context("creating the frame notifier")?;
    let scene = Scene::new(args.points, args.seed);
    let period_ns = (1e9 / args.rate).round() as u64;
    let mut receiver = match args.wait {
        Some(w) => Some(Receiver::new(node, names, args, w)?),
        None => None,
    };
    let start = monotonic_ns();
    let stop_at = start + (args.max_seconds * 1e9) as u64;
    let mut deadline = start + period_ns;
    let mut frame = FeatureFrame::EMPTY;
    let mut seq = 0u64;
    // Pure sleep between frames (no spin): every latency is measured from the publish stamp,
    // and only the daemon should spin while no frame is due.
    while deadline < stop_at && !terminated(node) {
        sleep_until(deadline);
        let now = monotonic_ns();
        if now < deadline {
            continue; // woken by a signal
        }
        seq += 1;
        let (r, t) = Scene::pose_at((deadline - start) as f64 * 1e-9);
        frame.sequence = seq;
        frame.capture_ns = deadline;
        scene.project(&r, &t, &mut frame);
        frame.publish_ns = monotonic_ns();
        let sample = publisher.loan_uninit().context("loaning a frame sample")?;
        sample
            .write_payload(frame)
            .send()
            .context("sending a frame")?;
        notifier.notify().context("notifying the frame event")?;
        // Stamp -> sent and notified: a stall here delays the frame past its stamp, unseen
        // by the daemon.
        let sent_ns = monotonic_ns();
        if let Some(rx) = receiver.as_mut() {
            rx.answer(&frame, sent_ns)?;
        }
        // Keep the phase; after a stall skip the missed frames instead of bursting.
        let behind = monotonic_ns().saturating_sub(deadline) / period_ns;
        deadline += (behind + 1) * period_ns;
    }
    Ok(0)
}

/// The source's receiving side (`--wait`).
struct Receiver {
    reader: ScrewReader<ipc::Service>,
    listener: Option<iceoryx2::port::listener::Listener<ipc::Service>>,
    samples: ScrewSamples,
    last: Option<VelocityScrew>,
    window: (u64, u64),
    period_ns: u64,
    budget_ns: u64,
    report: Option<PathBuf>,
}

impl Receiver {
    fn new(
        node: &Node<ipc::Service>,
        names: &ServiceNames,
        args: &Args,
        wait: Wait,
    ) -> anyhow::Result<Self> {
        let reader = ScrewReader::new(&services::screw_board(node, names)?)?;
        let listener = match wait {
            Wait::Spin => None,
            Wait::Event => Some(
                services::wake_event(node, &names.screw())?
                    .listener_builder()
                    .create()
                    .context("creating the screw listener")?,
            ),
        };
        let start = args.window_start_ns;
        let end = start + (args.seconds * 1e9) as u64;
        let edge = (args.edge_seconds.min(args.seconds) * 1e9) as u64;
        Ok(Receiver {
            reader,
            listener,
            samples: ScrewSamples::new(start + edge, end - edge)?,
            last: None,
            window: (start, end),
            period_ns: (1e9 / args.rate).round() as u64,
            budget_ns: (args.budget_us.max(0.0) * 1e3) as u64,
            report: args.report.clone(),
        })
    }

    /// Waits up to 100 ms for the screw answering `frame` (sent and notified at `sent_ns`),
    /// records it when the frame is in the window, and writes the report once the window has
    /// ended.
    fn answer(&mut self, frame: &FeatureFrame, sent_ns: u64) -> anyhow::Result<()> {
        let wait = match &self.listener {
            Some(l) => AnswerWait::Event(l),
            None => AnswerWait::Spin,
        };
        let until = frame.publish_ns + 100_000_000;
        let answer = await_answer(&mut self.reader, wait, frame.sequence, until)?;
        let (start, end) = self.window;
        if frame.publish_ns < start {
            return Ok(());
        }
        if frame.publish_ns < end {
            // The frame's capture stamp is the source's deadline.
            let late = frame.publish_ns.saturating_sub(frame.capture_ns);
            self.samples.source_lateness.record_ns(late as i64);
            if late > self.period_ns / 2 {
                self.samples.source_late_frames += 1;
            }
            let delay = sent_ns.saturating_sub(frame.publish_ns);
            self.samples.source_publish_delay.record_ns(delay as i64);
            match answer {
                Some((s, received)) => {
                    let deadline = frame.publish_ns + self.budget_ns;
                    if s.frame_sequence == frame.sequence && s.publish_ns > deadline {
                        self.samples.late_answers += 1;
                        if delay >= s.publish_ns - deadline {
                            self.samples.late_answers_in_source_stalls += 1;
                        }
                    }
                    self.samples.add(&s, received, self.last.as_ref());
                    self.last = Some(s);
                }
                None => self.samples.answers_timed_out += 1,
            }
        } else if let Some(path) = self.report.take() {
            self.samples.write_report(&path)?;
        }
        Ok(())
    }
}

/// How long before a ping is due the busy-poll echo starts spinning: the bench daemon's
/// `schedule.spin_us`, min(100 us, period / 10).
fn spin_margin_ns(period_ns: u64) -> u64 {
    (period_ns / 10).min(100_000)
}

fn echo(node: &Node<ipc::Service>, names: &ServiceNames, args: &Args) -> anyhow::Result<i32> {
    let frames = services::frames(node, names)?;
    let subscriber = frames
        .subscriber_builder()
        .create()
        .context("creating the frame subscriber")?;
    let writer = ScrewWriter::new(&services::screw_board(node, names)?)?;
    let frame_wake = services::wake_event(node, &names.frames())?;
    let listener = frame_wake
        .listener_builder()
        .create()
        .context("creating the frame listener")?;
    let screw_wake = services::wake_event(node, &names.screw())?;
    let notifier = screw_wake
        .notifier_builder()
        .create()
        .context("creating the screw notifier")?;
    let stop_at = monotonic_ns() + (args.max_seconds * 1e9) as u64;
    let period_ns = (1e9 / args.rate).round() as u64;
    let mut idle_polls = 0u32;
    let mut last_capture_ns = 0u64;
    let mut next_termination_check_ns = 0u64;
    loop {
        if args.event {
            // Sleep until a frame is announced (or 100 ms pass, to check for termination).
            listener
                .timed_wait(|_| {}, Duration::from_millis(100))
                .context("waiting on the frame event")?;
        }
        let mut answered = false;
        while let Some(sample) = subscriber.receive().context("receiving a frame")? {
            let f = *sample.payload();
            let mut s = VelocityScrew::zero(ScrewStatus::Ok);
            s.sequence = f.sequence;
            s.frame_sequence = f.sequence;
            s.frame_capture_ns = f.capture_ns;
            s.frame_publish_ns = f.publish_ns;
            s.receive_ns = monotonic_ns();
            s.publish_ns = s.receive_ns;
            writer
                .publish(s)
                .map_err(|e| anyhow::anyhow!("writing the screw: {e:?}"))?;
            notifier.notify().context("notifying the screw event")?;
            answered = true;
            last_capture_ns = f.capture_ns;
        }
        if answered {
            idle_polls = 0;
            if !args.event {
                // As the daemon's busy-poll does: sleep until the spin margin before the next
                // ping is due (the pinger's deadline schedule), then spin.
                let wake_at =
                    (last_capture_ns + period_ns).saturating_sub(spin_margin_ns(period_ns));
                if wake_at > monotonic_ns() {
                    sleep_until(wake_at);
                }
            }
        } else {
            idle_polls += 1;
            std::hint::spin_loop();
        }
        // Checking for SIGTERM is a nanosleep(0), a scheduling point: on a loaded machine the
        // spinning echo can lose its CPU for a time slice there. So it is done on event
        // wake-ups, and while busy-polling only when idle and at most every 100 ms.
        let check = args.event
            || (idle_polls.is_multiple_of(4096) && {
                let now = monotonic_ns();
                now >= next_termination_check_ns && {
                    next_termination_check_ns = now + 100_000_000;
                    true
                }
            });
        if check && (terminated(node) || monotonic_ns() >= stop_at) {
            return Ok(0);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn goal_image_is_the_pinhole_projection_at_one_metre() {
        let scene = Scene::new(12, 5);
        let goal = scene.goal_points();
        assert_eq!(goal.len(), 12);
        for (p, x) in goal.iter().zip(&scene.target) {
            assert!(p.is_valid());
            assert!((p.u - (FX * x.x / GOAL_DEPTH + CX)).abs() < 1e-9);
            assert!((p.v - (FY * x.y / GOAL_DEPTH + CY)).abs() < 1e-9);
        }
    }

    #[test]
    fn every_frame_of_a_minute_keeps_all_points_in_a_640x480_image() {
        let scene = Scene::new(64, 9);
        let mut f = FeatureFrame::EMPTY;
        for k in 0..6000 {
            let (r, t) = Scene::pose_at(k as f64 * 0.01);
            scene.project(&r, &t, &mut f);
            assert_eq!(f.points().len(), 64);
            for p in f.points() {
                assert!(p.is_valid(), "t={}", k as f64 * 0.01);
                assert!(
                    (0.0..640.0).contains(&p.u) && (0.0..480.0).contains(&p.v),
                    "{p:?}"
                );
            }
        }
    }

    #[test]
    fn target_points_are_distinct_and_seeded() {
        let a = Scene::new(20, 3);
        let b = Scene::new(20, 3);
        assert_eq!(a.target, b.target);
        for i in 0..20 {
            for j in 0..i {
                assert!((a.target[i] - a.target[j]).norm() > 0.02);
            }
        }
    }
}
