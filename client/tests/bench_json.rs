//! `viservo bench --json` end to end with the real daemon (short, low rate, event wake-up so
//! nothing spins on the shared machine, two rounds so the slices' figures are merged).
//! Checks that every figure is present and counted, never how fast anything is.

use std::path::PathBuf;
use std::process::Command;

use serde_json::Value;

fn daemon_binary() -> Option<PathBuf> {
    let viservo = PathBuf::from(env!("CARGO_BIN_EXE_viservo"));
    let daemon = viservo.parent()?.join("viservo-daemon");
    daemon.is_file().then_some(daemon)
}

fn assert_distribution(v: &Value, name: &str) {
    let d = &v[name];
    for k in ["p50", "p90", "p99", "p999", "max"] {
        assert!(d[k].as_f64().is_some_and(|x| x >= 0.0), "{name}.{k} in {d}");
    }
    assert!(
        d["count"].as_u64().is_some_and(|n| n > 0),
        "{name} has no samples: {d}"
    );
    assert!(
        d["p50"].as_f64() <= d["p99"].as_f64(),
        "{name} percentiles out of order"
    );
    assert!(
        d["p99"].as_f64() <= d["max"].as_f64(),
        "{name} percentiles out of order"
    );
}

#[test]
fn bench_json_carries_every_figure() {
    // `cargo test --workspace` builds every binary of the workspace before any test runs; a
    // missing daemon is a set-up error, not a reason to pass.
    let daemon = daemon_binary().expect(
        "viservo-daemon is not built next to viservo: run `cargo test --workspace` \
         (or `cargo build -p viservo-daemon` first)",
    );
    let out = std::env::temp_dir().join(format!("viservo-bench-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let result = Command::new(env!("CARGO_BIN_EXE_viservo"))
        .args([
            "bench",
            "--json",
            "--rate",
            "200",
            "--seconds",
            "1",
            "--warmup",
            "0.3",
            "--rounds",
            "2",
        ])
        .args(["--modes", "frame-event,clock"])
        .arg("--daemon")
        .arg(&daemon)
        .arg("--out")
        .arg(&out)
        .output()
        .expect("run viservo bench");
    let stderr = String::from_utf8_lossy(&result.stderr);
    assert!(result.status.success(), "bench failed: {stderr}");
    let v: Value = serde_json::from_slice(&result.stdout).expect("one JSON object on stdout");
    for name in [
        "end_to_end_us",
        "compute_us",
        "daemon_lateness_us",
        "raw_rtt_us",
        "raw_rtt_event_us",
        "bare_loop_lateness_us",
    ] {
        assert_distribution(&v, name);
    }
    assert!(v["deadline_misses"].is_u64(), "{}", v["deadline_misses"]);
    // Frame mode counts the source's stream gaps apart from the daemon's misses.
    assert!(v["frame_gaps"].is_u64(), "{}", v["frame_gaps"]);
    assert_eq!(v["modes"]["clock"]["frame_gaps"].as_u64(), Some(0));
    // Frame mode splits every miss into one a stall of the servo thread explains or not.
    let (misses, in_stalls, outside) = (
        v["deadline_misses"].as_u64().unwrap(),
        v["deadline_misses_in_stalls"].as_u64(),
        v["deadline_misses_outside_stalls"].as_u64(),
    );
    assert_eq!(
        in_stalls.zip(outside).map(|(a, b)| a + b),
        Some(misses),
        "{v}"
    );
    assert!(v["stall_max_us"].as_f64().is_some_and(|x| x >= 0.0));
    assert!(v["late_answers_in_source_stalls"].is_u64());
    assert_distribution(&v["modes"]["frame-event"], "source_publish_delay_us");
    // The bare loop's cycles late past the budget include those late past a period (the
    // budget is at most the period).
    let over_budget = v["bare_loop_late_over_budget"].as_u64().unwrap();
    assert!(
        over_budget >= v["bare_loop_deadline_misses"].as_u64().unwrap(),
        "{v}"
    );
    assert!(
        v["allocations_per_cycle"].is_number(),
        "{}",
        v["allocations_per_cycle"]
    );
    // The servo cycle, its frame receive and its screw publish allocate nothing (the daemon's
    // counting allocator, reported in its status).
    for mode in ["frame-event", "clock"] {
        assert_eq!(
            v["modes"][mode]["allocations_per_cycle"].as_f64(),
            Some(0.0),
            "{mode}: {}",
            v["modes"][mode]
        );
    }
    // Steadiness figures: the daemon's RSS sampled by the bench, the compute time of the
    // window's first and last part.
    for key in ["daemon_rss_after_10s_kib", "daemon_rss_end_kib"] {
        assert!(v[key].as_u64().is_some_and(|k| k > 0), "{key}: {}", v[key]);
    }
    assert_distribution(&v, "compute_first_60s_us");
    assert_distribution(&v, "compute_last_60s_us");
    assert_eq!(v["headline_mode"], "frame-event");
    // Two rounds: each phase ran twice, every slice's daemon and bare loop counted.
    assert_eq!(v["config"]["rounds"], 2);
    assert!(out.join("frame-event-round2/daemon.toml").is_file());
    assert!(out.join("bare-loop-round2/daemon.toml").is_file());
    let bare_cycles = v["bare_loop_cycles"].as_u64().unwrap();
    assert_eq!(
        v["bare_loop_lateness_us"]["count"].as_u64(),
        Some(bare_cycles)
    );
    let clock = &v["modes"]["clock"];
    assert_distribution(clock, "frame_age_us");
    assert_distribution(clock, "cycle_period_us");
    // --out: the HDR histograms, the plot and the JSON.
    assert!(out.join("latency.svg").is_file());
    assert!(out.join("bench.json").is_file());
    assert!(out.join("hdr/frame-event_end_to_end.hdr").is_file());
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn bench_rejects_too_few_points() {
    let result = Command::new(env!("CARGO_BIN_EXE_viservo"))
        .args(["bench", "--points", "3"])
        .output()
        .expect("run viservo bench");
    assert_eq!(result.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&result.stderr).contains("--points"));
}
