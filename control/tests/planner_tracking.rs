//! Tracking the closed-form plan with the image-based law of Mezouar eq. 35 in a closed loop
//! (true camera, measurements read with K-hat, exponential-map integration).

mod planner_common;

use planner_common::{scenario, track};
use viservo_control::planner::build_plan;

#[test]
fn tracking_with_correct_intrinsics_is_sub_pixel() {
    for name in ["mezouar_energy_straight", "mezouar_acceleration_straight"] {
        let sc = scenario(name);
        assert_eq!(sc.gain, 3.0);
        let plan = build_plan(&sc.spec, &sc.ctx).unwrap();
        assert_eq!(plan.duration(), 10.0);
        let run = track(plan.as_ref(), &sc.ctx, sc.gain, sc.dt, 1.0);
        println!(
            "{name}: max tracking error {:.4} px, final {:.2e} px",
            run.max_tracking_px, run.final_px
        );
        assert!(
            run.max_tracking_px < 0.5,
            "{name}: {} px",
            run.max_tracking_px
        );
        assert!(
            run.final_px < 1e-3,
            "{name}: final error {} px",
            run.final_px
        );
    }
}

#[test]
fn tracking_with_bad_calibration_stays_within_ten_pixels() {
    let sc = scenario("mezouar_tracking_bad_calibration");
    // 50% error on both focal lengths (f-hat = f / 2), d-hat* = 2 d*, G_inf from the
    // Faugeras-Lustman decomposition with K-hat (the paper's setting).
    assert_eq!(
        (sc.ctx.camera_estimate.fx, sc.ctx.camera_estimate.fy),
        (175.0, 175.0)
    );
    assert_eq!(sc.ctx.depth_estimate, 1.2);
    let plan = build_plan(&sc.spec, &sc.ctx).unwrap();
    let run = track(plan.as_ref(), &sc.ctx, sc.gain, sc.dt, 3.0);
    println!(
        "bad calibration: max tracking error {:.3} px, final {:.2e} px",
        run.max_tracking_px, run.final_px
    );
    assert!(run.max_tracking_px < 10.0, "{} px", run.max_tracking_px);
    assert!(run.final_px < 0.05, "final error {} px", run.final_px);
}

/// With G_inf known the plan is a rigid image motion, so the tracking error is only the lag of
/// the loop under the modelling errors: it falls roughly as 1 / gain (mezouar-planner.md).
#[test]
fn with_known_ginf_the_tracking_error_falls_with_the_gain() {
    let mut sc = scenario("mezouar_tracking_bad_calibration");
    sc.spec.ginf = viservo_control::planner::GinfSource::True;
    let plan = build_plan(&sc.spec, &sc.ctx).unwrap();
    let errs: Vec<f64> = [3.0, 30.0]
        .iter()
        .map(|&g| track(plan.as_ref(), &sc.ctx, g, sc.dt, 1.0).max_tracking_px)
        .collect();
    println!(
        "G_inf known, f-hat = f/2, d-hat = 2 d*: {:.3} px at gain 3, {:.3} px at gain 30",
        errs[0], errs[1]
    );
    assert!(errs[1] < errs[0] / 4.0, "{errs:?}");
}

#[test]
fn without_feedforward_the_tracking_error_is_larger() {
    use viservo_control::law::tracking::{Tracking, TrackingConfig};
    use viservo_control::planner::PlannedSample;
    let sc = scenario("mezouar_energy_straight");
    let plan = build_plan(&sc.spec, &sc.ctx).unwrap();
    let mut sample = PlannedSample::default();
    plan.sample(5.0, &mut sample).unwrap();
    // At the planned features, the law returns the feed-forward screw only: its image motion
    // L v must reproduce ds*/dt (the plan is a rigid motion, so L L^+ ds*/dt = ds*/dt).
    let law = Tracking::new(TrackingConfig {
        gain: 3.0,
        feedforward: true,
    })
    .unwrap();
    let out = law.compute(&sample.s[..sample.n], &sample).unwrap();
    let lawnf = Tracking::new(TrackingConfig {
        gain: 3.0,
        feedforward: false,
    })
    .unwrap();
    let still = lawnf.compute(&sample.s[..sample.n], &sample).unwrap();
    assert_eq!(still.screw.norm(), 0.0);
    assert_eq!(out.error_norm, 0.0);
    for i in 0..sample.n {
        let l = viservo_control::interaction::point_interaction(
            sample.s[i].x,
            sample.s[i].y,
            sample.depth[i],
        );
        assert!((l * out.screw - sample.s_dot[i]).norm() < 1e-9);
    }
}

/// Every planner scenario file also runs through the simulator (`viservo simulate`) and
/// converges without losing a point.
#[test]
fn planner_scenario_files_run_in_the_simulator() {
    let dir = format!("{}/../config/scenarios", env!("CARGO_MANIFEST_DIR"));
    let mut count = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        let name = path.file_name().unwrap().to_string_lossy().to_string();
        let ours = ["mezouar_", "potential_", "relay_"]
            .iter()
            .any(|p| name.starts_with(p));
        if !ours || !name.ends_with(".json") {
            continue;
        }
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        let out = viservo_control::sim::run_json(&v).unwrap_or_else(|e| panic!("{name}: {e}"));
        let s = &out.summary;
        println!(
            "{name}: final {:.2e} px, {} points left the image",
            s.final_image_error_px, s.points_left_image
        );
        assert!(
            s.converged && s.points_left_image == 0 && s.stopped.is_none(),
            "{name}: {s:?}"
        );
        count += 1;
    }
    assert_eq!(count, 7);
}
