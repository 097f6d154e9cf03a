//! End to end, over IPC with separate processes: the demo converges; SIGTERM to the daemon
//! makes its last screw zero and its exit code 0.

use std::time::Duration;

use viservo_protocol::{PoseWire, ScrewStatus, SimOp};
use viservo_tests::*;

#[test]
fn demo_converges_over_ipc_below_half_a_pixel() {
    run_demo("demo", &[]);
}

#[test]
fn demo_converges_with_the_camera_on_the_arm() {
    run_demo("demoarm", &["--eye-in-hand"]);
}

/// With 1 px of noise per coordinate on every frame: the largest measured error over the 12
/// points stays ~2.4 px at the goal, and the daemon judges convergence on the low-passed
/// errors (`control.convergence_filter_s`; before it, this demo ran into its 40 s timeout).
#[test]
fn demo_converges_with_pixel_noise() {
    run_demo("demonoise", &["--noise", "1"]);
}

fn run_demo(name: &str, extra: &[&str]) {
    let world = World::new(name);
    let s = world.demo_json(extra);
    assert!(s["iterations"].as_u64().unwrap() > 10);
    for key in [
        "seconds",
        "latency_p50_us",
        "latency_p99_us",
        "latency_max_us",
    ] {
        assert!(s[key].as_f64().unwrap() > 0.0, "{key}");
    }
    assert!(s["deadline_misses"].is_u64());
    let rot = s["start_rotation_deg"].as_f64().unwrap();
    let dist = s["start_distance_m"].as_f64().unwrap();
    assert!(
        (rot - 50.0).abs() < 1.0 && (dist - 0.3).abs() < 0.01,
        "start {rot} deg {dist} m"
    );
    let plots = s["plots"].as_array().unwrap();
    assert!(!plots.is_empty());
    for p in plots {
        assert!(std::path::Path::new(p.as_str().unwrap()).is_file());
    }
}

#[test]
fn sigterm_to_the_daemon_makes_the_last_screw_zero_and_exits_0() {
    let world = World::new("sigterm");
    let bus = Bus::new(&world);
    let sim = world.spawn_sim("[rates]\ncamera_hz = 250.0\nintegration_hz = 500.0\n");
    let mut daemon = world.spawn_daemon("");
    wait_sim_up(&bus, &sim);
    wait_daemon_up(&bus, &daemon);
    // A goal rendered by the sim at the taught pose (the sim's start pose), without moving.
    let at = sim_start_pose();
    let (t, r) = (at.translation, at.theta_u);
    let args: Vec<String> = [t[0], t[1], t[2], r[0], r[1], r[2]]
        .iter()
        .map(|v| v.to_string())
        .collect();
    let mut cmd = vec!["goal", "--at-pose"];
    cmd.extend(args.iter().map(String::as_str));
    let set = world.viservo(&cmd);
    assert_eq!(
        set.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&set.stderr)
    );
    let away = PoseWire {
        translation: [0.03, -0.02, 0.6],
        theta_u: [0.05, -0.05, 0.3],
    };
    assert_eq!(sim_request(&bus, SimOp::SetPose, away).unwrap().ok, 1);
    let mut screws = ScrewLog::new(&bus);
    let moving = screws.wait_until(Duration::from_secs(20), |s| {
        s.status() == Some(ScrewStatus::Ok) && !s.is_zero()
    });
    assert!(
        moving.is_some(),
        "the daemon never servoed; log:\n{}",
        daemon.log_text()
    );
    // `viservo status --json` reports the active goal.
    let status = world.viservo(&["status", "--json"]);
    assert_eq!(status.status.code(), Some(0));
    let j: serde_json::Value = serde_json::from_slice(&status.stdout).expect("status JSON");
    assert_eq!(j["goal_id"].as_u64(), moving.map(|s| s.goal_id));
    assert!(j["cycles"].as_u64().unwrap() > 0);

    daemon.signal(libc::SIGTERM);
    let status = daemon
        .wait_exit(Duration::from_secs(15))
        .expect("the daemon ignored SIGTERM");
    assert_eq!(status.code(), Some(0), "log:\n{}", daemon.log_text());
    // The board keeps the exited daemon's last screw (the log's thread may have missed it).
    let last = latest_screw(&bus).expect("the board's last screw");
    assert!(last.is_zero(), "last screw {:?}", last.screw);
    assert_eq!(last.status(), Some(ScrewStatus::ShuttingDown));
}
