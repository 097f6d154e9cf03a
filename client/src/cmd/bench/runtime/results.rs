//! The results of a bench run: per-mode figures, the JSON object, the tables and the `--out`
//! directory.

use std::io::Write;
use std::path::Path;

use serde_json::{json, Value};
use viservo_protocol::DaemonStatus;

use super::measure::{PingPong, ScrewSamples};
use super::report::{self, Row};
use super::stats::{Latency, Summary};
use super::{Args, Mode};

/// Everything measured in one daemon mode.
pub struct ModeResult {
    pub mode: Mode,
    pub samples: ScrewSamples,
    /// Lateness of the cycle start after its deadline (clock, from telemetry) or after its
    /// frame's publication (frame modes, from the screws).
    pub lateness: Summary,
    /// Clock mode: the lateness histogram `lateness` summarises (from telemetry), to merge
    /// slices; None when it came from the status, and in frame modes (`samples.wake`).
    pub lateness_hist: Option<Latency>,
    pub lateness_source: &'static str,
    pub status_delta: StatusDelta,
    pub daemon_exit: String,
    /// The daemon's VmRSS 10 s into the window (or at its end if shorter) and at the end, KiB.
    pub rss_after_10s_kib: Option<u64>,
    pub rss_end_kib: Option<u64>,
}

impl ModeResult {
    /// Adds another slice of the same mode (`--rounds`): distributions and counters add up;
    /// the RSS figures become the later slice's (each slice runs its own daemon).
    pub fn merge(&mut self, other: ModeResult) -> anyhow::Result<()> {
        self.samples.merge(&other.samples)?;
        self.status_delta.merge(&other.status_delta);
        match (&mut self.lateness_hist, &other.lateness_hist) {
            (Some(a), Some(b)) => {
                a.merge(b)?;
                self.lateness = a.summary();
            }
            _ if self.mode != Mode::Clock => self.lateness = self.samples.wake.summary(),
            // A slice without telemetry: its status figures, the later slice's.
            _ => {
                self.lateness = other.lateness;
                self.lateness_hist = None;
                self.lateness_source = other.lateness_source;
            }
        }
        if other.daemon_exit != self.daemon_exit {
            self.daemon_exit = format!("{}; {}", self.daemon_exit, other.daemon_exit);
        }
        self.rss_after_10s_kib = other.rss_after_10s_kib;
        self.rss_end_kib = other.rss_end_kib;
        Ok(())
    }

    /// RSS at the end minus RSS after 10 s, KiB (None when either sample is missing).
    pub fn rss_growth_kib(&self) -> Option<i64> {
        Some(self.rss_end_kib? as i64 - self.rss_after_10s_kib? as i64)
    }
}

/// Counter increments of the daemon's status over the measured window.
#[derive(Default, Clone, Copy)]
pub struct StatusDelta {
    pub seen: bool,
    pub cycles: u64,
    pub deadline_misses: u64,
    /// Frame mode: the misses a stall of the servo thread explains, and the others.
    pub misses_in_stalls: u64,
    pub misses_outside_stalls: u64,
    /// Frame mode: the longest stall of a cycle's frame since the daemon started (so the
    /// warm-up's too), us.
    pub stall_max_us: f64,
    /// Frame mode: 1.5-period waits with no frame (the source's gaps, not the daemon's misses).
    pub frame_gaps: u64,
    pub over_budget: u64,
    pub frames_received: u64,
    pub frames_skipped: u64,
    pub invalid_frames: u64,
    pub stale_cycles: u64,
    pub telemetry_dropped: u64,
    pub allocations: u64,
    /// The daemon's own lateness figures at the end (since start; p50/p99/max only).
    pub lateness_p50_us: f64,
    pub lateness_p99_us: f64,
    pub lateness_max_us: f64,
}

impl StatusDelta {
    pub fn between(a: &DaemonStatus, b: &DaemonStatus) -> Self {
        let (x, y) = (&a.stats, &b.stats);
        StatusDelta {
            seen: true,
            cycles: y.cycles.saturating_sub(x.cycles),
            deadline_misses: y.deadline_misses.saturating_sub(x.deadline_misses),
            misses_in_stalls: y
                .deadline_misses_in_stalls
                .saturating_sub(x.deadline_misses_in_stalls),
            misses_outside_stalls: y
                .deadline_misses_outside_stalls
                .saturating_sub(x.deadline_misses_outside_stalls),
            stall_max_us: y.stall_max_ns as f64 / 1e3,
            frame_gaps: y.frame_gaps.saturating_sub(x.frame_gaps),
            over_budget: y.over_budget.saturating_sub(x.over_budget),
            frames_received: y.frames_received.saturating_sub(x.frames_received),
            frames_skipped: y.frames_skipped.saturating_sub(x.frames_skipped),
            invalid_frames: y.invalid_frames.saturating_sub(x.invalid_frames),
            stale_cycles: y.stale_cycles.saturating_sub(x.stale_cycles),
            telemetry_dropped: y.telemetry_dropped.saturating_sub(x.telemetry_dropped),
            allocations: y
                .allocations_in_cycles
                .saturating_sub(x.allocations_in_cycles),
            lateness_p50_us: y.lateness_p50_ns as f64 / 1e3,
            lateness_p99_us: y.lateness_p99_ns as f64 / 1e3,
            lateness_max_us: y.lateness_max_ns as f64 / 1e3,
        }
    }

    /// Adds another slice's increments (`--rounds`); counters are known only if known in
    /// every slice. The since-start figures become the larger of the two.
    pub fn merge(&mut self, o: &StatusDelta) {
        self.seen &= o.seen;
        self.cycles += o.cycles;
        self.deadline_misses += o.deadline_misses;
        self.misses_in_stalls += o.misses_in_stalls;
        self.misses_outside_stalls += o.misses_outside_stalls;
        self.stall_max_us = self.stall_max_us.max(o.stall_max_us);
        self.frame_gaps += o.frame_gaps;
        self.over_budget += o.over_budget;
        self.frames_received += o.frames_received;
        self.frames_skipped += o.frames_skipped;
        self.invalid_frames += o.invalid_frames;
        self.stale_cycles += o.stale_cycles;
        self.telemetry_dropped += o.telemetry_dropped;
        self.allocations += o.allocations;
        self.lateness_p50_us = self.lateness_p50_us.max(o.lateness_p50_us);
        self.lateness_p99_us = self.lateness_p99_us.max(o.lateness_p99_us);
        self.lateness_max_us = self.lateness_max_us.max(o.lateness_max_us);
    }

    pub fn allocations_per_cycle(&self) -> f64 {
        if self.seen && self.cycles > 0 {
            self.allocations as f64 / self.cycles as f64
        } else {
            f64::NAN
        }
    }
}

/// The machine's own loop: `viservo-daemon --bare-loop`.
pub struct BareLoop {
    pub lateness: Summary,
    /// Cycles late by more than a period, plus skipped deadlines.
    pub deadline_misses: u64,
    /// Cycles late by more than the daemon's budget (frame mode's threshold), plus skipped.
    pub late_over_budget: u64,
    pub budget_us: f64,
    /// The histogram `lateness` summarises, when the daemon handed it over (to merge slices).
    pub lateness_hist: Option<Latency>,
    pub cycles: u64,
}

impl BareLoop {
    /// Adds another slice's bare loop (`--rounds`). Without both histograms the lateness
    /// becomes the later slice's.
    pub fn merge(&mut self, other: BareLoop) -> anyhow::Result<()> {
        self.deadline_misses += other.deadline_misses;
        self.late_over_budget += other.late_over_budget;
        self.cycles += other.cycles;
        match (&mut self.lateness_hist, &other.lateness_hist) {
            (Some(a), Some(b)) => {
                a.merge(b)?;
                self.lateness = a.summary();
            }
            _ => {
                self.lateness = other.lateness;
                self.lateness_hist = None;
            }
        }
        Ok(())
    }
}

fn ratio(a: f64, b: f64) -> f64 {
    if b > 0.0 && a.is_finite() && b.is_finite() {
        a / b
    } else {
        f64::NAN
    }
}

fn mode_json(m: &ModeResult, raw_for_mode: &PingPong) -> Value {
    let s = &m.samples;
    let d = &m.status_delta;
    let e2e = s.end_to_end.summary();
    let compute = s.compute.summary();
    let raw = raw_for_mode.rtt.summary();
    let bound = 2.0 * raw.p99 + compute.p99;
    // The daemon's counters are unknown (null), not zero, when no fresh status arrived.
    let counter = |v: u64| if d.seen { json!(v) } else { Value::Null };
    let mut v = json!({
        "end_to_end_us": e2e,
        "frame_to_screw_publish_us": s.frame_to_screw_publish.summary(),
        "compute_us": compute,
        "receive_us": s.receive.summary(),
        "estimation_us": s.estimation.summary(),
        "control_us": s.control.summary(),
        "publish_us": s.publish.summary(),
        "daemon_lateness_us": m.lateness,
        "daemon_lateness_source": m.lateness_source,
        "frame_age_us": s.frame_age.summary(),
        "cycle_period_us": s.cycle_period.summary(),
        "screws": s.screws,
        "screws_by_status": s.by_status,
        "screws_missed_by_receiver": s.screws_missed,
        "answers_timed_out": s.answers_timed_out,
        "source_lateness_us": s.source_lateness.summary(),
        "source_frames_late_over_half_period": s.source_late_frames,
        "compute_first_60s_us": s.compute_first.summary(),
        "compute_last_60s_us": s.compute_last.summary(),
        "daemon_rss_after_10s_kib": m.rss_after_10s_kib,
        "daemon_rss_end_kib": m.rss_end_kib,
        "daemon_rss_growth_kib": m.rss_growth_kib(),
        "daemon_rss_steady_within_1mib": m.rss_growth_kib().map(|g| g.abs() <= 1024),
        "frames_unanswered": s.frames_unanswered,
        "status_seen": d.seen,
        "cycles": counter(d.cycles),
        "deadline_misses": counter(d.deadline_misses),
        "frame_gaps": counter(d.frame_gaps),
        "over_budget": counter(d.over_budget),
        "frames_received": counter(d.frames_received),
        "frames_skipped": counter(d.frames_skipped),
        "invalid_frames": counter(d.invalid_frames),
        "stale_cycles": counter(d.stale_cycles),
        "telemetry_dropped": counter(d.telemetry_dropped),
        "allocations_in_cycles": counter(d.allocations),
        "allocations_per_cycle": d.allocations_per_cycle(),
        "end_to_end_p99_over_raw_rtt_p99": ratio(e2e.p99, raw.p99),
        "end_to_end_p99_bound_us": bound,
        "end_to_end_p99_within_bound": e2e.p99 <= bound,
        "daemon_exit": m.daemon_exit,
    });
    // Apart from the object above (json!'s recursion limit): the misses' attribution.
    v["deadline_misses_in_stalls"] = counter(d.misses_in_stalls);
    v["deadline_misses_outside_stalls"] = counter(d.misses_outside_stalls);
    v["stall_max_us"] = if d.seen {
        json!(d.stall_max_us)
    } else {
        Value::Null
    };
    v["source_publish_delay_us"] = json!(s.source_publish_delay.summary());
    v["late_answers_seen_by_source"] = json!(s.late_answers);
    v["late_answers_in_source_stalls"] = json!(s.late_answers_in_source_stalls);
    v
}

/// The transport baseline a mode compares to: the event round trip for the event mode, the
/// busy-poll one otherwise.
fn raw_for<'a>(mode: Mode, busy: &'a PingPong, event: &'a PingPong) -> &'a PingPong {
    match mode {
        Mode::FrameEvent => event,
        _ => busy,
    }
}

pub fn build_json(
    args: &Args,
    modes: &[ModeResult],
    raw_busy: &PingPong,
    raw_event: &PingPong,
    bare: &BareLoop,
) -> Value {
    let mut per_mode = serde_json::Map::new();
    for m in modes {
        let raw = raw_for(m.mode, raw_busy, raw_event);
        per_mode.insert(m.mode.slug().into(), mode_json(m, raw));
    }
    // The headline figures are those of the default mode (frame busy-poll) when it ran.
    let main = modes
        .iter()
        .find(|m| m.mode == Mode::FrameBusyPoll)
        .or(modes.first());
    let main_json = main
        .map(|m| per_mode[m.mode.slug()].clone())
        .unwrap_or(Value::Null);
    let lat = main.map(|m| m.lateness).unwrap_or(Summary::UNMEASURED);
    // The bare loop is the clock-mode rate limiter alone: compare it with clock mode's
    // lateness (cycle start - deadline) when that mode ran.
    let clock_lat = modes
        .iter()
        .find(|m| m.mode == Mode::Clock)
        .map(|m| m.lateness)
        .unwrap_or(lat);
    let (cpus, load) = machine();
    let mut v = json!({
        "config": {
            "rate_hz": args.rate, "seconds": args.seconds, "baseline_seconds": args.baseline_seconds(),
            "source_wait": format!("{:?}", args.source_wait).to_lowercase(), "points": args.points,
            "law": format!("{:?}", args.law), "warmup_s": args.warmup,
            "modes": args.modes.iter().map(|m| m.slug()).collect::<Vec<_>>(),
            "rounds": args.rounds,
        },
        "machine": { "cpus": cpus, "loadavg_1min": load },
        "headline_mode": main.map(|m| m.mode.slug()),
        "end_to_end_us": main_json["end_to_end_us"],
        "compute_us": main_json["compute_us"],
        "daemon_lateness_us": lat,
        "deadline_misses": main_json["deadline_misses"],
        "deadline_misses_in_stalls": main_json["deadline_misses_in_stalls"],
        "deadline_misses_outside_stalls": main_json["deadline_misses_outside_stalls"],
        "stall_max_us": main_json["stall_max_us"],
        "frame_gaps": main_json["frame_gaps"],
        "source_frames_late_over_half_period": main_json["source_frames_late_over_half_period"],
        "frames_skipped": main_json["frames_skipped"],
        "allocations_per_cycle": main_json["allocations_per_cycle"],
        "compute_first_60s_us": main_json["compute_first_60s_us"],
        "compute_last_60s_us": main_json["compute_last_60s_us"],
        "daemon_rss_after_10s_kib": main_json["daemon_rss_after_10s_kib"],
        "daemon_rss_end_kib": main_json["daemon_rss_end_kib"],
        "raw_rtt_us": raw_busy.rtt.summary(),
        "raw_rtt_lost": raw_busy.lost,
        "raw_rtt_event_us": raw_event.rtt.summary(),
        "raw_rtt_event_lost": raw_event.lost,
        "bare_loop_lateness_us": bare.lateness,
        "bare_loop_deadline_misses": bare.deadline_misses,
        "bare_loop_late_over_budget": bare.late_over_budget,
        "bare_loop_budget_us": bare.budget_us,
        "bare_loop_cycles": bare.cycles,
        "clock_lateness_p99_over_bare_loop_p99": ratio(clock_lat.p99, bare.lateness.p99),
        "modes": per_mode,
    });
    // Apart from the object above (json!'s recursion limit).
    v["late_answers_in_source_stalls"] = main_json["late_answers_in_source_stalls"].clone();
    v
}

/// Online CPUs and the 1-minute load average (the bench shares the machine; say how busy).
fn machine() -> (usize, f64) {
    let cpus = std::thread::available_parallelism().map_or(0, |n| n.get());
    let load = std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|s| s.split_whitespace().next().and_then(|x| x.parse().ok()))
        .unwrap_or(f64::NAN);
    (cpus, load)
}

pub fn print_tables(
    o: &mut impl Write,
    args: &Args,
    modes: &[ModeResult],
    raw_busy: &PingPong,
    raw_event: &PingPong,
    bare: &BareLoop,
    summary: &Value,
) -> anyhow::Result<()> {
    writeln!(
        o,
        "viservo bench: {} Hz, {} points, law {:?}, {} s per mode, {} s per baseline, in {} round(s), receiver waits by {} (machine: {} CPUs, load {})",
        args.rate,
        args.points,
        args.law,
        args.seconds,
        args.baseline_seconds(),
        args.rounds,
        summary["config"]["source_wait"].as_str().unwrap_or("?"),
        summary["machine"]["cpus"],
        summary["machine"]["loadavg_1min"]
    )?;
    report::print_table(
        o,
        "baselines",
        &[
            Row {
                label: "raw RTT, echo busy-polls",
                summary: raw_busy.rtt.summary(),
            },
            Row {
                label: "raw RTT, echo on event",
                summary: raw_event.rtt.summary(),
            },
            Row {
                label: "bare loop lateness",
                summary: bare.lateness,
            },
        ],
    )?;
    writeln!(
        o,
        "  raw pongs lost: busy {} event {}; bare loop: {} cycles, {} late > 1 period (deadline misses), {} late > the {} us budget",
        raw_busy.lost,
        raw_event.lost,
        bare.cycles,
        bare.deadline_misses,
        bare.late_over_budget,
        bare.budget_us
    )?;
    for m in modes {
        let s = &m.samples;
        let d = &m.status_delta;
        let mj = &summary["modes"][m.mode.slug()];
        let mut rows = vec![
            Row {
                label: "end to end (frame pub -> screw rx)",
                summary: s.end_to_end.summary(),
            },
            Row {
                label: "  frame pub -> screw pub",
                summary: s.frame_to_screw_publish.summary(),
            },
            Row {
                label: "  daemon cycle start -> publish",
                summary: s.compute.summary(),
            },
            Row {
                label: "    receive",
                summary: s.receive.summary(),
            },
            Row {
                label: "    estimation",
                summary: s.estimation.summary(),
            },
            Row {
                label: "    control",
                summary: s.control.summary(),
            },
            Row {
                label: "    publish",
                summary: s.publish.summary(),
            },
            Row {
                label: "    first 60 s of the window",
                summary: s.compute_first.summary(),
            },
            Row {
                label: "    last 60 s of the window",
                summary: s.compute_last.summary(),
            },
            Row {
                label: "lateness",
                summary: m.lateness,
            },
            Row {
                label: "cycle period",
                summary: s.cycle_period.summary(),
            },
            Row {
                label: "source lateness (deadline -> pub)",
                summary: s.source_lateness.summary(),
            },
            Row {
                label: "source publish (stamp -> sent)",
                summary: s.source_publish_delay.summary(),
            },
        ];
        if m.mode == Mode::Clock {
            rows.push(Row {
                label: "frame age when used",
                summary: s.frame_age.summary(),
            });
        }
        report::print_table(o, &format!("daemon, mode {}", m.mode.slug()), &rows)?;
        writeln!(o, "  lateness: {}", m.lateness_source)?;
        writeln!(
            o,
            "  screws {} {:?}; sequence gaps {}; frames unanswered {}, answers timed out {}; frames published > period/2 late by the source {}",
            s.screws, s.by_status, s.screws_missed, s.frames_unanswered, s.answers_timed_out, s.source_late_frames
        )?;
        let kib = |v: Option<u64>| v.map_or("-".to_string(), |k| format!("{k} KiB"));
        writeln!(
            o,
            "  daemon RSS after 10 s {}, at the end {} (growth {})",
            kib(m.rss_after_10s_kib),
            kib(m.rss_end_kib),
            m.rss_growth_kib()
                .map_or("-".to_string(), |g| format!("{g} KiB"))
        )?;
        if d.seen {
            writeln!(
                o,
                "  status over the window: cycles {}, deadline misses {}, frame gaps {}, over budget {}, frames skipped {}, allocations/cycle {:.3}",
                d.cycles, d.deadline_misses, d.frame_gaps, d.over_budget, d.frames_skipped, d.allocations_per_cycle()
            )?;
            if m.mode != Mode::Clock {
                writeln!(
                    o,
                    "  deadline misses in the servo thread's stalls {}, outside stalls {}; longest stall of a frame {:.1} us (since the daemon started)",
                    d.misses_in_stalls, d.misses_outside_stalls, d.stall_max_us
                )?;
                writeln!(
                    o,
                    "  answers past the budget seen by the source {}, of which its own publish delay explains {}",
                    s.late_answers, s.late_answers_in_source_stalls
                )?;
            }
        } else {
            writeln!(o, "  no daemon status received: counters unknown")?;
        }
        writeln!(
            o,
            "  e2e p99 / raw RTT p99 = {:.2}; bound 2 x raw p99 + compute p99 = {:.1} us: {}",
            mj["end_to_end_p99_over_raw_rtt_p99"]
                .as_f64()
                .unwrap_or(f64::NAN),
            mj["end_to_end_p99_bound_us"].as_f64().unwrap_or(f64::NAN),
            if mj["end_to_end_p99_within_bound"].as_bool() == Some(true) {
                "met"
            } else {
                "NOT met"
            }
        )?;
    }
    writeln!(
        o,
        "\nclock-mode lateness p99 / bare loop p99 = {:.2}",
        summary["clock_lateness_p99_over_bare_loop_p99"]
            .as_f64()
            .unwrap_or(f64::NAN)
    )?;
    Ok(())
}

pub fn write_out(
    out: &Path,
    modes: &[ModeResult],
    raw_busy: &PingPong,
    raw_event: &PingPong,
) -> anyhow::Result<()> {
    let mut named: Vec<(String, &Latency)> = vec![
        ("raw_rtt_busy_poll".into(), &raw_busy.rtt),
        ("raw_rtt_event".into(), &raw_event.rtt),
    ];
    for m in modes {
        let s = &m.samples;
        let slug = m.mode.slug();
        named.push((format!("{slug}_end_to_end"), &s.end_to_end));
        named.push((format!("{slug}_compute"), &s.compute));
        named.push((format!("{slug}_wake"), &s.wake));
        named.push((format!("{slug}_frame_age"), &s.frame_age));
        named.push((format!("{slug}_cycle_period"), &s.cycle_period));
    }
    let files = report::write_histograms(&out.join("hdr"), &named)?;
    let plotted: Vec<(String, &Latency)> = named
        .iter()
        .filter(|(n, _)| {
            n.starts_with("raw") || n.ends_with("end_to_end") || n.ends_with("compute")
        })
        .map(|(n, l)| (n.clone(), *l))
        .collect();
    report::plot_percentiles(
        &out.join("latency.svg"),
        "viservo bench: latency percentiles",
        &plotted,
    )?;
    eprintln!(
        "viservo bench: wrote {} histograms, latency.svg and bench.json under {}",
        files.len(),
        out.display()
    );
    Ok(())
}
