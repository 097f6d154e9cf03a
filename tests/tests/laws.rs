//! Issue #5 end to end, over IPC with separate processes: every law and planner runs in the
//! daemon, chosen in the goal, and `viservo demo` converges with it (below half a pixel at the
//! daemon and at the sim's true pose). Each plan lasts 3 s; each run takes a few seconds.

use viservo_tests::*;

/// Runs `viservo demo --json` with `extra` flags and checks it converged with that law/planner.
fn demo_converges(name: &str, extra: &[&str], law: &str, planner: &str) {
    let world = World::new(name);
    let mut flags = vec!["--timeout", "20"];
    flags.extend_from_slice(extra);
    let s = world.demo_json(&flags);
    assert_eq!(s["law"], law, "{s}");
    assert_eq!(s["planner"], planner, "{s}");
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

/// The same with G_inf from the self-calibrated focal lengths (`--ginf selfcalibrated`, the
/// goal's `GINF_SELF_CALIBRATED` planner flag).
#[test]
fn mezouar_plan_with_a_self_calibrated_ginf_converges_over_ipc() {
    demo_converges(
        "lawmezouarsc",
        &[
            "--planner",
            "mezouar",
            "--ginf",
            "selfcalibrated",
            "--duration",
            "3",
        ],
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
