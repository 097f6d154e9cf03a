//! Issue #5, the Ruf-Horaud tasks over IPC with separate processes: `viservo demo --law
//! ruf-horaud --task ...` on the sim's stereo rig (config/sim-stereo.toml). The daemon
//! calibrates the plane at infinity by commanded translations, plans off the servo thread and
//! tracks both cameras' set-points; the demo converges below half a pixel in both cameras (at
//! the daemon and at the sim's true pose), and the sim's true final pose is within a few mm and
//! a fraction of a degree of the taught goal pose.

use viservo_tests::*;

fn stereo_task_converges(name: &str, task: &str, start_rotation_deg: f64) {
    let world = World::new(name);
    let s = world.demo_json_with_sim(
        "config/sim-stereo.toml",
        &["--timeout", "40", "--law", "ruf-horaud", "--task", task],
    );
    assert_eq!(s["law"], "ruf-horaud", "{s}");
    assert_eq!(s["task"], task, "{s}");
    // The start really was away from the goal (not an accidental start at the goal).
    let rot = s["start_rotation_deg"].as_f64().unwrap();
    let dist = s["start_distance_m"].as_f64().unwrap();
    assert!((rot - start_rotation_deg).abs() < 0.5, "start {rot} deg");
    assert!(dist > 0.15, "start {dist} m");
    // Ground truth from the sim: the rig ends at the goal pose.
    let d = s["true_final_distance_m"].as_f64().unwrap();
    let a = s["true_final_rotation_deg"].as_f64().unwrap();
    assert!(
        d < 3e-3,
        "{task}: the rig ends {:.2} mm from the goal",
        d * 1e3
    );
    assert!(a < 0.2, "{task}: the rig ends {a:.3} deg from the goal");
}

#[test]
fn ruf_horaud_translation_task_converges_over_ipc() {
    stereo_task_converges("stereotrans", "translation", 0.0);
}

#[test]
fn ruf_horaud_rotation_first_task_converges_over_ipc() {
    stereo_task_converges("stereorotfirst", "rotation-first", 25.0);
}

#[test]
fn ruf_horaud_rotation_last_task_converges_over_ipc() {
    stereo_task_converges("stereorotlast", "rotation-last", 25.0);
}
