//! Issue #5 end to end, over IPC with separate processes: every law and planner runs in the
//! daemon, chosen in the goal, and `viservo demo` converges with it (below half a pixel at the
//! daemon and at the sim's true pose). Each plan lasts 3 s; each run takes a few seconds.

use viservo_tests::*;

/// Runs `viservo demo --json` with `extra` flags and checks it converged with that law/planner.
fn demo_converges(name: &str, extra: &[&str], law: &str, planner: &str) {
    let world = World::new(name);
    let root = workspace_root();
    let out = world.dir.join("out");
    let mut args = vec![
        "demo".to_string(),
        "--json".into(),
        "--rate".into(),
        "250".into(),
        "--timeout".into(),
        "20".into(),
        "--out".into(),
        out.display().to_string(),
        "--sim-config".into(),
        root.join("config/sim.toml").display().to_string(),
    ];
    let daemon_base = root.join("config/daemon.toml");
    if daemon_base.is_file() {
        args.extend(["--daemon-config".into(), daemon_base.display().to_string()]);
    }
    args.extend(extra.iter().map(|s| s.to_string()));
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let output = world.viservo(&args);
    let stdout = String::from_utf8_lossy(&output.stdout);
    let stderr = String::from_utf8_lossy(&output.stderr);
    let s: serde_json::Value = serde_json::from_str(stdout.trim())
        .unwrap_or_else(|e| panic!("{e}: stdout:\n{stdout}\nstderr:\n{stderr}"));
    assert_eq!(output.status.code(), Some(0), "{stdout}\n{stderr}");
    assert_eq!(s["converged"], true, "{stdout}");
    assert_eq!(s["law"], law, "{stdout}");
    assert_eq!(s["planner"], planner, "{stdout}");
    for key in ["final_error_px", "true_final_error_px"] {
        let e = s[key].as_f64().unwrap();
        assert!(e < 0.5, "{key} = {e}");
    }
    // The displacement was the demo's large one (not an accidental start at the goal).
    let rot = s["start_rotation_deg"].as_f64().unwrap();
    assert!((rot - 50.0).abs() < 1.0, "start {rot} deg");
}

#[test]
fn pbvs_converges_over_ipc() {
    demo_converges("lawpbvs", &["--law", "pbvs"], "pbvs", "none");
}

#[test]
fn ibvs_with_the_mean_interaction_matrix_converges_over_ipc() {
    demo_converges(
        "lawibvs",
        &["--law", "ibvs", "--interaction", "mean"],
        "ibvs",
        "none",
    );
}

#[test]
fn mezouar_plan_converges_over_ipc() {
    demo_converges(
        "lawmezouar",
        &["--planner", "mezouar", "--duration", "3"],
        "ibvs",
        "mezouar",
    );
}

#[test]
fn relay_plan_converges_over_ipc() {
    demo_converges(
        "lawrelay",
        &[
            "--planner",
            "relay",
            "--criterion",
            "acceleration",
            "--duration",
            "3",
        ],
        "ibvs",
        "relay",
    );
}

#[test]
fn potential_field_plan_converges_over_ipc() {
    demo_converges(
        "lawpotential",
        &["--planner", "potential", "--duration", "3"],
        "ibvs",
        "potential",
    );
}
