//! `viservo bench [--rate HZ] [--seconds S] [--points N] [--law ..] [--modes ..] [--json]
//! [--out DIR]`: the real daemon end to end, against the raw transport and the bare machine.
//!
//! For each scheduling mode (frame busy-poll, frame event, clock) it starts `viservo-daemon`
//! and a frame source (`viservo bench-source`) as separate processes under a fresh service
//! prefix and submits a goal for the source's synthetic target. The source is the receiving
//! side: it publishes a frame, waits for the screw answering it and measures from the
//! CLOCK_MONOTONIC stamps the payloads carry (frame publish -> screw receive, the daemon's
//! stage breakdown, the cycle period), then sleeps to its next deadline; it hands its
//! histograms to this process, which only sleeps, reads the daemon's status (deadline misses,
//! split into those the servo thread's own stalls explain and the rest, skipped frames,
//! allocations per cycle) and samples the daemon's RSS. Then the same payloads
//! ping-pong over the same transports (frame pub-sub, screw board) with an echo process doing
//! no work, in the same placement (the pinging side sleeps between pings, only the echo
//! spins): the raw round trip, busy-poll and event. And the daemon's rate limiter runs alone
//! (`viservo-daemon --bare-loop`), so the daemon's figures are ratios to the transport and
//! to the machine; its late cycles are counted past a period (clock mode's miss) and past the
//! budget (frame mode's threshold), to compare with the daemon's misses outside stalls. The
//! source also times its own publish (stamp -> sent and notified): a late answer that delay
//! explains is the source's stall, not the daemon's. With `--rounds K` the phases run in K
//! slices round-robin (each slice its own daemon, source, echo and bare loop, after its own
//! warm-up), so they see the same machine conditions; distributions and counters are merged
//! over the slices (the RSS figures and the first/last-60 s split are per slice). Speed is
//! measured and reported here, never asserted in a test.

pub(super) mod measure;
mod procs;
mod report;
mod results;
mod stats;

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use serde_json::Value;
use viservo_protocol::services::{self, ServiceNames};
use viservo_protocol::{
    monotonic_ns, sleep_until, DaemonStatus, FeatureFrame, GoalOptions, GoalRequest, GoalSpec,
    ImagePoints, LawKind, ScrewReader,
};

use super::source::{self, Scene};
use measure::PingPong;
use procs::Child;
use report::Progress;
use results::{build_json, print_tables, write_out, BareLoop, ModeResult, StatusDelta};
use stats::{Latency, Summary};

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Law {
    #[value(name = "2.5d")]
    Law25d,
    Ibvs,
    Pbvs,
}

/// A scheduling and wake-up mode of the daemon.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Mode {
    /// A cycle per frame, the daemon spins on the subscriber.
    FrameBusyPoll,
    /// A cycle per frame, the daemon sleeps on the frame event.
    FrameEvent,
    /// Fixed-rate cycles from absolute deadlines.
    Clock,
}

impl Mode {
    fn slug(self) -> &'static str {
        match self {
            Mode::FrameBusyPoll => "frame-busy-poll",
            Mode::FrameEvent => "frame-event",
            Mode::Clock => "clock",
        }
    }
    fn config(self) -> (&'static str, &'static str) {
        match self {
            Mode::FrameBusyPoll => ("frame", "busy-poll"),
            Mode::FrameEvent => ("frame", "event"),
            Mode::Clock => ("clock", "busy-poll"),
        }
    }
}

#[derive(clap::Args, Debug, Clone)]
// `bench`'s own Args flattens this one: a distinct group id avoids clap's duplicate "Args".
#[group(id = "bench-runtime")]
pub struct Args {
    /// Frame rate of the source and cycle rate of the daemon (Hz).
    #[arg(long, default_value_t = 1000.0)]
    pub rate: f64,
    /// Measured seconds per phase (each mode, each ping-pong, the bare loop).
    #[arg(long, default_value_t = 10.0)]
    pub seconds: f64,
    /// Points per frame.
    #[arg(long, default_value_t = 12)]
    pub points: usize,
    /// Control law of the goal.
    #[arg(long, value_enum, default_value = "2.5d")]
    pub law: Law,
    /// Modes to run, comma separated.
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_value = "frame-busy-poll,frame-event,clock"
    )]
    pub modes: Vec<Mode>,
    /// Print one JSON object on stdout instead of the tables.
    #[arg(long)]
    pub json: bool,
    /// Write HDR histograms, a latency plot, logs and telemetry here.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// The daemon binary (default: viservo-daemon next to this executable).
    #[arg(long)]
    pub daemon: Option<PathBuf>,
    /// Seconds of each phase discarded before measuring.
    #[arg(long, default_value_t = 1.0)]
    pub warmup: f64,
    /// Seed of the synthetic target.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Measured seconds of each baseline (the two raw round trips, the bare loop); default
    /// `--seconds`. A long steadiness run of one mode needs no equally long baselines.
    #[arg(long)]
    pub baseline_seconds: Option<f64>,
    /// How the receiving side (the frame source, and the pinging side of the raw round trip)
    /// waits for each screw: sleeping on the screw event, or spinning on the screw board.
    /// Spinning is the lower bound on an idle machine; on a loaded one the scheduler starves
    /// a spinning process (it waits out other tasks' time slices), so `event` is the default.
    #[arg(long, value_enum, default_value = "event")]
    pub source_wait: super::source::Wait,
    /// Run the phases (each mode, the two raw round trips, the bare loop) in this many
    /// slices, round-robin, so all of them see the same machine conditions; each slice lasts
    /// 1/K of `--seconds` (`--baseline-seconds`) after its own warm-up, and the figures are
    /// aggregated over the slices.
    #[arg(long, default_value_t = 1)]
    pub rounds: u32,
}

impl Args {
    pub fn baseline_seconds(&self) -> f64 {
        self.baseline_seconds.unwrap_or(self.seconds)
    }
}

pub fn run(args: Args) -> anyhow::Result<i32> {
    check_args(&args)?;
    iceoryx2::prelude::set_log_level_from_env_or(LogLevel::Error);
    let daemon_bin = match &args.daemon {
        Some(p) => p.clone(),
        None => procs::sibling_binary("viservo-daemon")?,
    };
    let me = std::env::current_exe().context("locating viservo")?;
    let work = match &args.out {
        Some(d) => d.clone(),
        None => std::env::temp_dir().join(format!("viservo-bench-{}", std::process::id())),
    };
    std::fs::create_dir_all(&work).with_context(|| format!("creating {}", work.display()))?;
    let progress = Progress::new();
    let scene = Scene::new(args.points, args.seed);

    // One slice of every phase per round; a single round is the whole run.
    let slice = Args {
        seconds: args.seconds / f64::from(args.rounds),
        baseline_seconds: Some(args.baseline_seconds() / f64::from(args.rounds)),
        ..args.clone()
    };
    let mut modes: Vec<ModeResult> = Vec::new();
    let mut baselines: Option<(PingPong, PingPong, BareLoop)> = None;
    for round in 0..args.rounds {
        let tag = if args.rounds == 1 {
            String::new()
        } else {
            format!("-round{}", round + 1)
        };
        for (k, &mode) in args.modes.iter().enumerate() {
            let m = run_mode(
                &slice,
                mode,
                &tag,
                &daemon_bin,
                &me,
                &work,
                &scene,
                &progress,
            )?;
            match modes.get_mut(k) {
                Some(acc) => acc.merge(m)?,
                None => modes.push(m),
            }
        }
        let raw_busy = run_ping_pong(&slice, false, &tag, &me, &work, &scene, &progress)?;
        let raw_event = run_ping_pong(&slice, true, &tag, &me, &work, &scene, &progress)?;
        let bare = run_bare_loop(&slice, &tag, &daemon_bin, &work, &progress)?;
        match baselines.as_mut() {
            Some((b, e, l)) => {
                b.merge(&raw_busy)?;
                e.merge(&raw_event)?;
                l.merge(bare)?;
            }
            None => baselines = Some((raw_busy, raw_event, bare)),
        }
    }
    let (raw_busy, raw_event, bare) = baselines.context("no round ran")?;

    let summary = build_json(&args, &modes, &raw_busy, &raw_event, &bare);
    if let Some(out) = &args.out {
        write_out(out, &modes, &raw_busy, &raw_event)?;
        std::fs::write(out.join("bench.json"), serde_json::to_vec_pretty(&summary)?)?;
    } else {
        let _ = std::fs::remove_dir_all(&work);
    }
    let stdout = std::io::stdout();
    let mut o = stdout.lock();
    if args.json {
        writeln!(o, "{}", serde_json::to_string(&summary)?)?;
    } else {
        print_tables(
            &mut o, &args, &modes, &raw_busy, &raw_event, &bare, &summary,
        )?;
    }
    Ok(0)
}

fn check_args(args: &Args) -> anyhow::Result<()> {
    if !(args.rate.is_finite() && args.rate >= 1.0 && args.rate <= 20_000.0) {
        bail!("--rate must be in [1, 20000] Hz, got {}", args.rate);
    }
    if !(args.seconds.is_finite() && args.seconds > 0.0 && args.seconds <= 3600.0) {
        bail!("--seconds must be in (0, 3600], got {}", args.seconds);
    }
    if !(args.warmup.is_finite() && (0.0..=60.0).contains(&args.warmup)) {
        bail!("--warmup must be in [0, 60] s, got {}", args.warmup);
    }
    if args.points < 4 || args.points > viservo_protocol::MAX_FRAME_POINTS {
        bail!(
            "--points must be in 4..={} (the homography needs 4), got {}",
            viservo_protocol::MAX_FRAME_POINTS,
            args.points
        );
    }
    if let Some(b) = args.baseline_seconds {
        if !(b.is_finite() && b > 0.0 && b <= 3600.0) {
            bail!("--baseline-seconds must be in (0, 3600], got {b}");
        }
    }
    if args.modes.is_empty() {
        bail!("--modes names no mode");
    }
    if !(1..=100).contains(&args.rounds) {
        bail!("--rounds must be in 1..=100, got {}", args.rounds);
    }
    Ok(())
}

/// The daemon's budget in the bench (frame mode's deadline past a frame's publication), us.
fn budget_us(args: &Args) -> f64 {
    (1e6 / args.rate * 0.5).min(500.0)
}

/// The daemon configuration of one mode (written into the run's directory).
fn daemon_config(args: &Args, mode: Mode, prefix: &str, dir: &Path) -> String {
    let (sched, wake) = mode.config();
    let period_us = 1e6 / args.rate;
    // A spinning thread under SCHED_FIFO is throttled by the kernel (iceoryx2.md): the
    // busy-poll mode runs without FIFO, the sleeping modes ask for it.
    let fifo = if mode == Mode::FrameBusyPoll {
        "off"
    } else {
        "preferred"
    };
    format!(
        r#"# written by viservo bench
[service]
prefix = "{prefix}"

[schedule]
mode = "{sched}"
wake = "{wake}"
rate_hz = {rate}
budget_us = {budget}
spin_us = {spin}

[realtime]
fifo = "{fifo}"

[camera]
fx = {fx}
fy = {fy}
cx = {cx}
cy = {cy}

[control]
depth_estimate = {depth}

[safety]
frame_timeout_ms = {timeout}

[telemetry]
enabled = true
dir = "{telemetry}"

[library]
path = "{library}"
"#,
        rate = args.rate,
        budget = budget_us(args),
        spin = (period_us * 0.1).min(100.0),
        fx = source::FX,
        fy = source::FY,
        cx = source::CX,
        cy = source::CY,
        depth = source::GOAL_DEPTH,
        timeout = (5.0 * period_us / 1e3).max(100.0),
        telemetry = dir.join("telemetry").display(),
        library = dir.join("goals.sqlite").display(),
    )
}

fn goal_spec(args: &Args, scene: &Scene) -> anyhow::Result<GoalSpec> {
    let mut spec = GoalSpec::EMPTY;
    spec.goal = ImagePoints::from_points(&scene.goal_points())?;
    let mut options = GoalOptions::DEFAULT;
    options.law = match args.law {
        Law::Law25d => LawKind::Law25d,
        Law::Ibvs => LawKind::Ibvs,
        Law::Pbvs => LawKind::Pbvs,
    } as u32;
    spec.options = options;
    Ok(spec)
}

/// Submits the goal, retrying while the daemon is still creating its services.
fn submit_goal(prefix: &str, spec: GoalSpec, daemon: &mut Child) -> anyhow::Result<()> {
    let ipc = crate::ipc::Ipc::new(prefix)?;
    let until = Instant::now() + Duration::from_secs(15);
    loop {
        daemon.ensure_running()?;
        match ipc.goal_request(GoalRequest::set_goal(spec)) {
            Ok(r) if r.is_accepted() => return Ok(()),
            Ok(r) => bail!("the daemon rejected the bench goal: {}", r.reason()),
            Err(e) if Instant::now() < until => {
                let _ = e;
                std::thread::sleep(Duration::from_millis(100));
            }
            Err(e) => return Err(e.context("the daemon did not accept a goal within 15 s")),
        }
    }
}

/// The newest status, waiting up to `timeout` for one published at or after `after_ns`.
fn latest_status(
    sub: &Subscriber<ipc::Service, DaemonStatus, ()>,
    after_ns: u64,
    timeout: Duration,
    latest: &mut Option<DaemonStatus>,
) -> anyhow::Result<Option<DaemonStatus>> {
    let until = Instant::now() + timeout;
    loop {
        while let Some(s) = sub.receive().context("receiving the status")? {
            *latest = Some(*s);
        }
        match latest {
            Some(s) if s.publish_ns >= after_ns => return Ok(Some(*s)),
            _ if Instant::now() >= until => return Ok(*latest),
            _ => std::thread::sleep(Duration::from_millis(5)),
        }
    }
}

#[allow(clippy::too_many_arguments)]
fn run_mode(
    args: &Args,
    mode: Mode,
    tag: &str,
    daemon_bin: &Path,
    me: &Path,
    work: &Path,
    scene: &Scene,
    progress: &Progress,
) -> anyhow::Result<ModeResult> {
    let slug = format!("{}{tag}", mode.slug());
    let prefix = format!("bench{}-{slug}", std::process::id());
    let dir = work.join(&slug);
    std::fs::create_dir_all(&dir)?;
    let cfg_path = dir.join("daemon.toml");
    std::fs::write(&cfg_path, daemon_config(args, mode, &prefix, &dir))?;
    progress.announce(&slug);

    let names = ServiceNames::new(&prefix)?;
    let node = services::create_node_with_signals::<ipc::Service>(
        &names,
        "bench",
        SignalHandlingMode::Disabled,
    )?;
    let status_sub = services::status(&node, &names)?
        .subscriber_builder()
        .create()
        .context("creating the status subscriber")?;

    let mut cmd = Command::new(daemon_bin);
    cmd.arg("--config").arg(&cfg_path);
    let mut daemon = Child::spawn("daemon", cmd, &dir)?;
    submit_goal(&prefix, goal_spec(args, scene)?, &mut daemon)?;

    // The measured window, on the clock every process shares; before it, warm-up (caches,
    // page faults, the source's start).
    let window_start = monotonic_ns() + ((args.warmup + 0.5) * 1e9) as u64;
    let window_end = window_start + (args.seconds * 1e9) as u64;
    let report_path = dir.join("source-report.json");
    let _ = std::fs::remove_file(&report_path);
    let wait = match args.source_wait {
        super::source::Wait::Spin => "spin",
        super::source::Wait::Event => "event",
    };
    let mut src_cmd = Command::new(me);
    src_cmd
        .arg("bench-source")
        .args(["--prefix", &prefix])
        .args(["--rate", &args.rate.to_string()])
        .args(["--points", &args.points.to_string()])
        .args(["--seed", &args.seed.to_string()])
        .args(["--wait", wait])
        .args(["--budget-us", &budget_us(args).to_string()])
        .args(["--window-start-ns", &window_start.to_string()])
        .args(["--seconds", &args.seconds.to_string()])
        .arg("--report")
        .arg(&report_path)
        .args([
            "--max-seconds",
            &(args.seconds + args.warmup + 60.0).to_string(),
        ]);
    let mut src = Child::spawn("source", src_cmd, &dir)?;

    sleep_until(window_start);
    daemon.ensure_running()?;
    src.ensure_running()?;
    let mut latest = None;
    let before = latest_status(&status_sub, 0, Duration::from_millis(500), &mut latest)?;
    // This process only sleeps while the source measures: the progress bar, the RSS sample
    // after 10 s, and a check that both children live.
    let label = format!("daemon {slug}");
    let rss_at = (window_start + 10_000_000_000).min(window_end);
    let mut rss_after_10s = None;
    let give_up = window_end + 30_000_000_000;
    while !report_path.exists() {
        let now = monotonic_ns();
        if now >= give_up {
            bail!(
                "the frame source wrote no report within 30 s of the window's end; see {}",
                src.log_path().display()
            );
        }
        if rss_after_10s.is_none() && now >= rss_at {
            rss_after_10s = daemon.rss_kib();
        }
        progress.draw(
            &label,
            (now.saturating_sub(window_start) as f64 / (window_end - window_start) as f64).min(1.0),
        );
        daemon.ensure_running()?;
        src.ensure_running()?;
        std::thread::sleep(Duration::from_millis(100));
    }
    let rss_end = daemon.rss_kib();
    // A window shorter than 10 s: the "after 10 s" sample is the end one.
    let rss_after_10s = rss_after_10s.or(rss_end);
    let mut samples = measure::ScrewSamples::read_report(&report_path)?;
    let after = latest_status(&status_sub, window_end, Duration::from_secs(2), &mut latest)?;
    daemon.ensure_running()?;
    src.stop(Duration::from_secs(3))?;
    let exit = daemon.stop(Duration::from_secs(5))?;
    // Counters are only known when a status newer than the first one arrived.
    let status_delta = match (before, after) {
        (Some(a), Some(b)) if b.publish_ns > a.publish_ns => StatusDelta::between(&a, &b),
        _ => StatusDelta::default(),
    };
    let (lateness, lateness_source, lateness_hist) = if mode == Mode::Clock {
        let clock = clock_lateness(
            &dir.join("telemetry"),
            window_start,
            window_end,
            &status_delta,
        );
        // The screw is a latest-value board: the source reads the screw answering its own
        // frame, not every cycle's, so consecutive cycles are best timed from the daemon's
        // own telemetry, which records every cycle.
        if let Some(period) = clock.2 {
            samples.cycle_period = period;
        }
        (clock.0, clock.1, clock.3)
    } else {
        (
            samples.wake.summary(),
            "frame publish -> cycle start (screw stamps)",
            None,
        )
    };
    if samples.end_to_end.len() == 0 {
        eprintln!(
            "viservo bench: {}: no timed screw (statuses {:?}); see {}",
            mode.slug(),
            samples.by_status,
            daemon.log_path().display()
        );
    }
    Ok(ModeResult {
        mode,
        samples,
        lateness,
        lateness_hist,
        lateness_source,
        status_delta,
        daemon_exit: exit.to_string(),
        rss_after_10s_kib: rss_after_10s,
        rss_end_kib: rss_end,
    })
}

/// Clock-mode lateness: cycle start - deadline of every cycle in the window, from the daemon's
/// MCAP telemetry (the status' p50/p99/max when no telemetry was written), the cycle
/// period between consecutive cycles of that telemetry, and the lateness histogram.
fn clock_lateness(
    dir: &Path,
    start_ns: u64,
    end_ns: u64,
    status: &StatusDelta,
) -> (Summary, &'static str, Option<Latency>, Option<Latency>) {
    let from_status = || {
        let mut s = Summary::UNMEASURED;
        if status.seen {
            s.p50 = status.lateness_p50_us;
            s.p99 = status.lateness_p99_us;
            s.max = status.lateness_max_us;
            s.count = status.cycles;
        }
        (
            s,
            "daemon status (since start; p90/p99.9 not published)",
            None,
            None,
        )
    };
    let Ok(rec) = viservo_telemetry::read_path(dir) else {
        return from_status();
    };
    let (Ok(mut lat), Ok(mut period)) = (Latency::new(), Latency::new()) else {
        return from_status();
    };
    let mut previous: Option<(u64, u64)> = None;
    for r in &rec.records {
        let t = &r.times;
        if t.deadline_ns >= start_ns && t.deadline_ns < end_ns {
            if let Some(ns) = t.lateness_ns() {
                lat.record_ns(ns);
            }
            if let Some((cycle, start)) = previous {
                if r.cycle == cycle + 1 && t.cycle_start_ns > start {
                    period.record_ns((t.cycle_start_ns - start) as i64);
                }
            }
            previous = Some((r.cycle, t.cycle_start_ns));
        }
    }
    if lat.len() == 0 {
        return from_status();
    }
    let period = (period.len() > 0).then_some(period);
    (
        lat.summary(),
        "cycle start - deadline (daemon telemetry)",
        period,
        Some(lat),
    )
}

fn run_ping_pong(
    args: &Args,
    event: bool,
    tag: &str,
    me: &Path,
    work: &Path,
    scene: &Scene,
    progress: &Progress,
) -> anyhow::Result<PingPong> {
    let slug = if event { "raw-event" } else { "raw-busy-poll" };
    let slug = &format!("{slug}{tag}");
    let prefix = format!("bench{}-{slug}", std::process::id());
    let dir = work.join(slug);
    std::fs::create_dir_all(&dir)?;
    progress.announce(slug);
    let names = ServiceNames::new(&prefix)?;
    let node = services::create_node_with_signals::<ipc::Service>(
        &names,
        "bench",
        SignalHandlingMode::Disabled,
    )?;
    let publisher = services::frames(&node, &names)?
        .publisher_builder()
        .create()
        .context("creating the ping publisher")?;
    let frame_notifier = services::wake_event(&node, &names.frames())?
        .notifier_builder()
        .create()
        .context("creating the ping notifier")?;
    let mut reader = ScrewReader::new(&services::screw_board(&node, &names)?)?;
    let listener = services::wake_event(&node, &names.screw())?
        .listener_builder()
        .create()
        .context("creating the pong listener")?;
    let mut cmd = Command::new(me);
    cmd.arg("bench-source")
        .arg("--echo")
        .args(["--prefix", &prefix])
        .args(["--rate", &args.rate.to_string()])
        .args([
            "--max-seconds",
            &(args.baseline_seconds() + args.warmup + 60.0).to_string(),
        ]);
    if event {
        cmd.arg("--event");
    }
    let mut echo = Child::spawn("echo", cmd, &dir)?;
    // Wait until the echo's subscriber is connected, then warm up.
    let until = Instant::now() + Duration::from_secs(10);
    while frames_subscribers(&node, &names)? == 0 {
        echo.ensure_running()?;
        if Instant::now() >= until {
            bail!(
                "the echo process did not subscribe within 10 s; see {}",
                echo.log_path().display()
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let mut template = FeatureFrame::EMPTY;
    let (r, t) = Scene::pose_at(0.0);
    scene.project(&r, &t, &mut template);
    let mut ports = measure::PingPorts {
        publisher: &publisher,
        frame_notifier: &frame_notifier,
        reader: &mut reader,
        // The pinging side waits as the frame source does (the same placement); the event
        // phase also has the echo sleep on the frame event.
        listener: (event || args.source_wait == super::source::Wait::Event).then_some(&listener),
    };
    measure::ping_pong(&mut ports, &template, args.rate, args.warmup, &mut |_| {})?;
    let result = measure::ping_pong(
        &mut ports,
        &template,
        args.rate,
        args.baseline_seconds(),
        &mut |f| progress.draw(slug, f),
    )?;
    echo.ensure_running()?;
    echo.stop(Duration::from_secs(3))?;
    Ok(result)
}

fn frames_subscribers(node: &Node<ipc::Service>, names: &ServiceNames) -> anyhow::Result<usize> {
    let svc = services::frames(node, names)?;
    Ok(svc.dynamic_config().number_of_subscribers())
}

fn run_bare_loop(
    args: &Args,
    tag: &str,
    daemon_bin: &Path,
    work: &Path,
    progress: &Progress,
) -> anyhow::Result<BareLoop> {
    let dir = work.join(format!("bare-loop{tag}"));
    std::fs::create_dir_all(&dir)?;
    let prefix = format!("bench{}-bare{tag}", std::process::id());
    let cfg_path = dir.join("daemon.toml");
    std::fs::write(&cfg_path, daemon_config(args, Mode::Clock, &prefix, &dir))?;
    progress.announce("bare loop");
    progress.draw("bare loop (viservo-daemon)", 0.0);
    let output = Command::new(daemon_bin)
        .arg("--config")
        .arg(&cfg_path)
        .args([
            "--bare-loop",
            &args.baseline_seconds().to_string(),
            "--json",
        ])
        .env("IOX2_LOG_LEVEL", "error")
        .output()
        .with_context(|| format!("running {} --bare-loop", daemon_bin.display()))?;
    progress.draw("bare loop (viservo-daemon)", 1.0);
    if !output.status.success() {
        bail!(
            "viservo-daemon --bare-loop failed ({}): {}",
            output.status,
            String::from_utf8_lossy(&output.stderr)
        );
    }
    let text = String::from_utf8_lossy(&output.stdout);
    let v: Value = text
        .lines()
        .rev()
        .find_map(|l| serde_json::from_str(l.trim()).ok())
        .with_context(|| format!("no JSON object in the bare loop's output: {text}"))?;
    let l = &v["lateness_us"];
    let f = |k: &str| l[k].as_f64().unwrap_or(f64::NAN);
    Ok(BareLoop {
        lateness: Summary {
            p50: f("p50"),
            p90: f("p90"),
            p99: f("p99"),
            p999: f("p999"),
            max: f("max"),
            count: l["count"].as_u64().unwrap_or(0),
        },
        deadline_misses: v["deadline_misses"].as_u64().unwrap_or(0),
        late_over_budget: v["late_over_budget"].as_u64().unwrap_or(0),
        budget_us: v["budget_us"].as_f64().unwrap_or(f64::NAN),
        lateness_hist: v["lateness_hdr_v2"]
            .as_array()
            .and_then(|a| a.iter().map(|b| b.as_u64().map(|b| b as u8)).collect())
            .and_then(|bytes: Vec<u8>| Latency::deserialize(&bytes, 0).ok()),
        cycles: v["cycles"].as_u64().unwrap_or(0),
    })
}
