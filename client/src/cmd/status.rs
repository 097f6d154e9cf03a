//! `viservo status [--watch] [--json]`: the daemon's latest status (history 1).

use std::time::Duration;

use anyhow::Result;
use viservo_protocol::{
    DaemonState, DaemonStatus, LawKind, PlannerKind, ScheduleMode, ScrewStatus, DEFAULT_PREFIX,
};

use crate::ipc::{exit_code, Ipc};

#[derive(clap::Args)]
pub struct Args {
    /// Keep printing the status every `--interval` seconds until interrupted.
    #[arg(long)]
    pub watch: bool,
    /// Seconds between two prints with --watch.
    #[arg(long, default_value_t = 1.0)]
    pub interval: f64,
    /// One JSON object per status instead of text.
    #[arg(long)]
    pub json: bool,
    /// Service-name prefix of the daemon.
    #[arg(long, default_value = DEFAULT_PREFIX)]
    pub prefix: String,
}

pub fn run(args: Args) -> Result<i32> {
    exit_code(run_inner(args))
}

fn run_inner(args: Args) -> Result<i32> {
    anyhow::ensure!(
        args.interval.is_finite() && args.interval > 0.0,
        "--interval must be a positive number of seconds"
    );
    let ipc = Ipc::new(&args.prefix)?;
    loop {
        // The daemon publishes its status at ~10 Hz; 2 s without one means it is not running.
        let s = ipc.status(Duration::from_secs(2))?;
        if args.json {
            println!("{}", to_json(&s));
        } else {
            print_text(&s);
        }
        if !args.watch {
            return Ok(0);
        }
        std::thread::sleep(Duration::from_secs_f64(args.interval));
    }
}

fn state_name(s: &DaemonStatus) -> &'static str {
    s.state().map(DaemonState::name).unwrap_or("unknown")
}

/// The status as JSON (field names follow the protocol's).
pub fn to_json(s: &DaemonStatus) -> serde_json::Value {
    let st = &s.stats;
    serde_json::json!({
        "state": state_name(s),
        "law": LawKind::from_u32(s.law).map(LawKind::name).unwrap_or("unknown"),
        "planner": PlannerKind::from_u32(s.planner).map(PlannerKind::name).unwrap_or("unknown"),
        "schedule": ScheduleMode::from_u32(s.schedule_mode).map(ScheduleMode::name).unwrap_or("unknown"),
        "last_fault": ScrewStatus::from_u32(s.last_fault).map(ScrewStatus::name).unwrap_or("unknown"),
        "goal_id": s.goal_id,
        "uptime_s": s.uptime_ns as f64 * 1e-9,
        "error_norm": s.error_norm,
        "image_error_px": s.image_error_px,
        "period_us": s.period_ns as f64 * 1e-3,
        "budget_us": s.budget_ns as f64 * 1e-3,
        "cycles": st.cycles,
        "deadline_misses": st.deadline_misses,
        "frame_gaps": st.frame_gaps,
        "deadline_misses_in_stalls": st.deadline_misses_in_stalls,
        "deadline_misses_outside_stalls": st.deadline_misses_outside_stalls,
        "stall_max_us": st.stall_max_ns as f64 * 1e-3,
        "over_budget": st.over_budget,
        "frames_received": st.frames_received,
        "frames_skipped": st.frames_skipped,
        "invalid_frames": st.invalid_frames,
        "stale_cycles": st.stale_cycles,
        "telemetry_dropped": st.telemetry_dropped,
        "allocations_in_cycles": st.allocations_in_cycles,
        "allocations_per_cycle": allocations_per_cycle(st.allocations_in_cycles, st.cycles),
        "latency_p50_us": st.latency_p50_ns as f64 * 1e-3,
        "latency_p99_us": st.latency_p99_ns as f64 * 1e-3,
        "latency_max_us": st.latency_max_ns as f64 * 1e-3,
        "lateness_p50_us": st.lateness_p50_ns as f64 * 1e-3,
        "lateness_p99_us": st.lateness_p99_ns as f64 * 1e-3,
        "lateness_max_us": st.lateness_max_ns as f64 * 1e-3,
    })
}

/// Allocations per cycle since the daemon started (NaN, JSON null, before the first cycle).
fn allocations_per_cycle(allocations: u64, cycles: u64) -> f64 {
    if cycles == 0 {
        f64::NAN
    } else {
        allocations as f64 / cycles as f64
    }
}

fn print_text(s: &DaemonStatus) {
    let j = to_json(s);
    let st = &s.stats;
    println!(
        "state {}  law {}  planner {}  goal {}  uptime {:.1} s  schedule {}",
        j["state"].as_str().unwrap_or("?"),
        j["law"].as_str().unwrap_or("?"),
        j["planner"].as_str().unwrap_or("?"),
        s.goal_id,
        s.uptime_ns as f64 * 1e-9,
        j["schedule"].as_str().unwrap_or("?"),
    );
    println!(
        "  error norm {:.6}  image error {:.3} px  last fault: {}",
        s.error_norm,
        s.image_error_px,
        j["last_fault"].as_str().unwrap_or("?")
    );
    println!(
        "  cycles {}  deadline misses {} ({} in stalls, {} outside; max stall {:.1} us)  frame gaps {}  over budget {}  frames {} (skipped {}, invalid {})  stale cycles {}  allocations in cycles {} ({:.3} per cycle)",
        st.cycles,
        st.deadline_misses,
        st.deadline_misses_in_stalls,
        st.deadline_misses_outside_stalls,
        st.stall_max_ns as f64 * 1e-3,
        st.frame_gaps,
        st.over_budget,
        st.frames_received,
        st.frames_skipped,
        st.invalid_frames,
        st.stale_cycles,
        st.allocations_in_cycles,
        allocations_per_cycle(st.allocations_in_cycles, st.cycles)
    );
    println!(
        "  latency p50 {:.1} us  p99 {:.1} us  max {:.1} us   lateness p50 {:.1} us  p99 {:.1} us  max {:.1} us",
        st.latency_p50_ns as f64 * 1e-3,
        st.latency_p99_ns as f64 * 1e-3,
        st.latency_max_ns as f64 * 1e-3,
        st.lateness_p50_ns as f64 * 1e-3,
        st.lateness_p99_ns as f64 * 1e-3,
        st.lateness_max_ns as f64 * 1e-3,
    );
}
