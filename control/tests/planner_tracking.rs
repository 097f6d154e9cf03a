//! Tracking the closed-form plan with the image-based law of Mezouar eq. 35 in a closed loop
//! (true camera, measurements read with K-hat, exponential-map integration).

mod planner_common;

use planner_common::{scenario, track, TrackRun};
use viservo_control::planner::{build_plan, mezouar, GinfSource, PlannedSample};

/// Prints a run's errors and asserts its largest tracking error and its final error (px).
fn assert_tracked(name: &str, run: &TrackRun, max_px: f64, final_px: f64) {
    println!(
        "{name}: max tracking error {:.4} px, final {:.2e} px",
        run.max_tracking_px, run.final_px
    );
    assert!(
        run.max_tracking_px < max_px,
        "{name}: {} px",
        run.max_tracking_px
    );
    assert!(
        run.final_px < final_px,
        "{name}: final error {} px",
        run.final_px
    );
}

#[test]
fn tracking_with_correct_intrinsics_is_sub_pixel() {
    for name in ["mezouar_energy_straight", "mezouar_acceleration_straight"] {
        let sc = scenario(name);
        assert_eq!(sc.gain, 3.0);
        let plan = build_plan(&sc.spec, &sc.ctx).unwrap();
        assert_eq!(plan.duration(), 10.0);
        let run = track(plan.as_ref(), &sc.ctx, sc.gain, sc.dt, 1.0);
        assert_tracked(name, &run, 0.5, 1e-3);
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
    assert_tracked("bad calibration, estimated G_inf", &run, 10.0, 0.05);
}

/// The done-when's bad-calibration bullet for both signs of the focal error, f-hat = f / 2,
/// f-hat = 1.5 f, and fx-hat = 1.5 fx with fy-hat = fy / 2 (d-hat* = 2 d*, gain 3, 10 s), with
/// G_inf from the images through the self-calibrated focal lengths (planner/selfcalib.rs):
/// the images of the points off the plane determine them, so the plan is the true optimal
/// path (the one G_inf known gives, within 1e-6 px) whatever the focal lengths of K-hat, and
/// what is left of the tracking error is the lag of eq. 35 under the wrong L-hat (measured:
/// 4.50, 6.99 and 6.08 px). With the paper's G_inf (Faugeras-Lustman with K-hat) they give
/// 5.15, 12.3 and 540 px: see `estimated_ginf_leaves_an_error_floor_that_the_gain_does_not_remove`.
#[test]
fn self_calibrated_ginf_tracks_within_ten_pixels_for_both_focal_errors() {
    for (name, f_hat) in [
        (
            "mezouar_tracking_selfcalibrated_short_focal",
            (175.0, 175.0),
        ),
        ("mezouar_tracking_selfcalibrated_long_focal", (525.0, 525.0)),
        (
            "mezouar_tracking_selfcalibrated_opposite_focal",
            (525.0, 175.0),
        ),
    ] {
        let sc = scenario(name);
        assert_eq!(
            (sc.ctx.camera_estimate.fx, sc.ctx.camera_estimate.fy),
            f_hat
        );
        assert_eq!((sc.ctx.camera.fx, sc.ctx.camera.fy), (350.0, 350.0));
        assert_eq!(sc.ctx.depth_estimate, 1.2);
        assert_eq!((sc.gain, sc.spec.duration), (3.0, 10.0));
        assert_eq!(sc.spec.ginf, GinfSource::SelfCalibrated);
        let found = mezouar::self_calibrated_camera(&sc.ctx)
            .unwrap()
            .expect("the focal length is observable here");
        assert!((found.fx - 350.0).abs() < 1e-6 && (found.fy - 350.0).abs() < 1e-6);
        let plan = build_plan(&sc.spec, &sc.ctx).unwrap();
        let mut known = sc.spec.clone();
        known.ginf = GinfSource::True;
        let reference = build_plan(&known, &sc.ctx).unwrap();
        let k_hat = sc.ctx.camera_estimate;
        let (mut a, mut b) = (PlannedSample::default(), PlannedSample::default());
        for k in 0..=100 {
            let t = k as f64 * 0.1;
            plan.sample(t, &mut a).unwrap();
            reference.sample(t, &mut b).unwrap();
            for i in 0..a.n {
                let d = k_hat.normalized_to_pixel(&a.s[i]) - k_hat.normalized_to_pixel(&b.s[i]);
                assert!(d.norm() < 1e-6, "{name}: t {t} point {i}: {} px", d.norm());
            }
        }
        let run = track(plan.as_ref(), &sc.ctx, sc.gain, sc.dt, 3.0);
        assert_tracked(name, &run, 10.0, 0.05);
    }
    // A planar target has no parallax epipole: nothing to calibrate from, `estimated` is used.
    let mut planar = scenario("mezouar_tracking_selfcalibrated_long_focal").ctx;
    planar.target_points.iter_mut().for_each(|p| p.z = 0.0);
    planar.desired_pixels =
        planner_common::project_all(&planar.camera, &planar.desired_pose, &planar.target_points);
    planar.initial_pixels =
        planner_common::project_all(&planar.camera, &planar.initial_pose, &planar.target_points);
    assert_eq!(mezouar::self_calibrated_camera(&planar).unwrap(), None);
}

/// The self-calibration is meant for clean images: with 0.05 px of noise (the IPC sim's level)
/// on both images, over 10 seeds, the focal lengths found are within 10% of the true ones
/// (measured: within 7%; with 0.5 px they can be 60% off, PLANNERS.md).
#[test]
fn self_calibrated_focal_lengths_with_a_twentieth_of_a_pixel_of_noise() {
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};
    let noise = Normal::new(0.0, 0.05).unwrap();
    let mut worst = 0.0_f64;
    for seed in 0..10u64 {
        let mut ctx = scenario("mezouar_tracking_selfcalibrated_long_focal").ctx;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        for p in ctx
            .initial_pixels
            .iter_mut()
            .chain(ctx.desired_pixels.iter_mut())
        {
            p.x += noise.sample(&mut rng);
            p.y += noise.sample(&mut rng);
        }
        let found = mezouar::self_calibrated_camera(&ctx)
            .unwrap()
            .unwrap_or_else(|| panic!("seed {seed}: refused"));
        worst = worst.max(
            (found.fx / 350.0 - 1.0)
                .abs()
                .max((found.fy / 350.0 - 1.0).abs()),
        );
    }
    println!(
        "0.05 px of noise: focal lengths within {:.1}%",
        worst * 100.0
    );
    assert!(worst < 0.1, "{worst}");
}

/// Where the paper's G_inf leaves the error: with f-hat = 1.5 f, G_inf from the decomposition
/// with K-hat is not K R0 K^-1 for the true K, so the planned image motion is not one the
/// camera can make; raising the gain tenfold removes the lag but not that floor (measured
/// 12.3 px at gain 3, 5.7 px at gain 30). With the self-calibrated G_inf the plan is
/// realisable and the error falls with the gain like the lag it is (7.0 -> 0.7 px).
#[test]
fn estimated_ginf_leaves_an_error_floor_that_the_gain_does_not_remove() {
    let mut sc = scenario("mezouar_tracking_selfcalibrated_long_focal");
    let at = |sc: &planner_common::Scenario, gain: f64| {
        let plan = build_plan(&sc.spec, &sc.ctx).unwrap();
        track(plan.as_ref(), &sc.ctx, gain, sc.dt, 1.0).max_tracking_px
    };
    let self_calibrated = [at(&sc, 3.0), at(&sc, 30.0)];
    sc.spec.ginf = GinfSource::Estimated;
    let estimated = [at(&sc, 3.0), at(&sc, 30.0)];
    println!(
        "f-hat = 1.5 f, d-hat = 2 d*: estimated G_inf {:.2} px at gain 3, {:.2} px at gain 30; \
         self-calibrated {:.2} / {:.2} px",
        estimated[0], estimated[1], self_calibrated[0], self_calibrated[1]
    );
    assert!(estimated[0] > 10.0 && estimated[1] > 4.0, "{estimated:?}");
    assert!(
        self_calibrated[1] < self_calibrated[0] / 5.0,
        "{self_calibrated:?}"
    );
}

/// With G_inf known the plan is a rigid image motion, so the tracking error is only the lag of
/// the loop under the modelling errors: it falls roughly as 1 / gain (mezouar-planner.md).
#[test]
fn with_known_ginf_the_tracking_error_falls_with_the_gain() {
    let mut sc = scenario("mezouar_tracking_bad_calibration");
    sc.spec.ginf = GinfSource::True;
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
    assert_eq!(count, 10);
}
