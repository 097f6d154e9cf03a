//! The servo cycle, driven directly (no IPC): it converges on a synthetic scene, and every
//! kind of bad input gives an all-zero screw with its reason, every cycle, until valid frames
//! return — never a panic or a NaN.

mod common;

use common::*;
use proptest::prelude::*;
use viservo_daemon::config::Config;
use viservo_daemon::cycle::{CycleInput, CycleSettings, ServoCycle};
use viservo_geometry::se3::Pose;
use viservo_protocol::{FeatureFrame, FeaturePoint, ScrewStatus, VelocityScrew, PROTOCOL_VERSION};
use viservo_telemetry::TelemetryRecord;

fn servoing_cycle() -> (ServoCycle, FeatureFrame) {
    let cfg = Config::default();
    let cam = camera(&cfg);
    let mut cycle = new_cycle();
    cycle.set_task(task_for(&cfg, &goal_spec(&cam, &desired_pose())));
    (cycle, render(&cam, &start_pose(), 1, 1_000))
}

#[test]
fn closed_loop_converges_below_half_a_pixel() {
    let cfg = Config::default();
    let cam = camera(&cfg);
    let goal = render(&cam, &desired_pose(), 0, 0);
    let mut cycle = new_cycle();
    cycle.set_task(task_for(&cfg, &goal_spec(&cam, &desired_pose())));
    let mut pose = start_pose();
    let initial_error = max_px_error(&render(&cam, &pose, 0, 0), &goal);
    let mut now = 1_000_000_000;
    let mut last = VelocityScrew::zero(ScrewStatus::NoGoal);
    for k in 0..3000 {
        now += 10_000_000;
        let frame = render(&cam, &pose, k, now);
        last = step(&mut cycle, now, Some(&frame));
        assert!(
            matches!(
                last.status(),
                Some(ScrewStatus::Ok | ScrewStatus::Converged)
            ),
            "{last:?}"
        );
        // Saturation from the config holds on every component.
        assert!(last.screw[..3]
            .iter()
            .all(|v| v.abs() <= cfg.safety.max_linear + 1e-12));
        assert!(last.screw[3..]
            .iter()
            .all(|w| w.abs() <= cfg.safety.max_angular + 1e-12));
        pose = integrate(&pose, &last.screw, 0.01);
    }
    let final_error = max_px_error(&render(&cam, &pose, 0, 0), &goal);
    assert!(initial_error > 50.0, "the start is far: {initial_error} px");
    assert!(final_error < 0.5, "final image error {final_error} px");
    assert_eq!(last.status(), Some(ScrewStatus::Converged));
    // The screw reports the low-passed error (`control.convergence_filter_s`): for an error
    // decaying as exp(-lambda t) it reads 1 / (1 - lambda tau) times the measured one.
    let lag = 1.0 / (1.0 - cfg.control.gain * cfg.control.convergence_filter_s);
    let ratio = last.image_error_px / final_error;
    assert!(
        (ratio - lag).abs() < 0.01,
        "{} px reported against {final_error} px measured: {ratio}, not {lag}",
        last.image_error_px
    );
}

/// The daemon's second law: IBVS with a constant depth estimate and the mean interaction
/// matrix, through the same cycle.
#[test]
fn ibvs_goal_converges_through_the_cycle() {
    let cfg = Config::default();
    let cam = camera(&cfg);
    let goal = render(&cam, &desired_pose(), 0, 0);
    let mut spec = goal_spec(&cam, &desired_pose());
    spec.options.law = viservo_protocol::LawKind::Ibvs as u32;
    spec.options.interaction = viservo_protocol::InteractionKind::Mean as u32;
    let mut cycle = new_cycle();
    cycle.set_task(task_for(&cfg, &spec));
    let mut pose = start_pose();
    let mut now = 1_000_000_000;
    for k in 0..3000 {
        now += 10_000_000;
        let s = step(&mut cycle, now, Some(&render(&cam, &pose, k, now)));
        assert!(
            matches!(s.status(), Some(ScrewStatus::Ok | ScrewStatus::Converged)),
            "{s:?}"
        );
        pose = integrate(&pose, &s.screw, 0.01);
    }
    let final_error = max_px_error(&render(&cam, &pose, 0, 0), &goal);
    assert!(final_error < 0.5, "final image error {final_error} px");
}

fn assert_zero(screw: &VelocityScrew, status: ScrewStatus) {
    assert_eq!(screw.status(), Some(status), "{screw:?}");
    assert!(screw.is_zero(), "{screw:?}");
}

#[test]
fn no_goal_and_stop_give_zero_screws() {
    let mut cycle = new_cycle();
    let cfg = Config::default();
    let frame = render(&camera(&cfg), &start_pose(), 1, 10);
    assert_zero(&step(&mut cycle, 10, Some(&frame)), ScrewStatus::NoGoal);
    cycle.set_task(task_for(&cfg, &goal_spec(&camera(&cfg), &desired_pose())));
    assert_eq!(
        step(&mut cycle, 20, Some(&frame)).status(),
        Some(ScrewStatus::Ok)
    );
    assert!(cycle.stop().is_some(), "the old task is handed back");
    assert_zero(&step(&mut cycle, 30, Some(&frame)), ScrewStatus::Stopped);
}

#[test]
fn stale_frames_stop_the_robot_until_a_frame_returns() {
    let (mut cycle, frame) = servoing_cycle();
    assert_zero(&step(&mut cycle, 500, None), ScrewStatus::StaleFrame); // never a frame
    let t0 = 1_000_000;
    assert_eq!(
        step(&mut cycle, t0, Some(&frame)).status(),
        Some(ScrewStatus::Ok)
    );
    // Within the timeout the held frame keeps the law running.
    assert_eq!(
        step(&mut cycle, t0 + TIMEOUT_NS, None).status(),
        Some(ScrewStatus::Ok)
    );
    for k in 1..=5 {
        assert_zero(
            &step(&mut cycle, t0 + TIMEOUT_NS + k, None),
            ScrewStatus::StaleFrame,
        );
    }
    let t1 = t0 + 3 * TIMEOUT_NS;
    assert_eq!(
        step(&mut cycle, t1, Some(&frame)).status(),
        Some(ScrewStatus::Ok)
    );
}

#[test]
fn malformed_frames_give_their_reason_every_cycle_until_valid_frames_return() {
    let (mut cycle, good) = servoing_cycle();
    let mut nan = good;
    nan.points[1].v = f64::NAN;
    let mut inf = good;
    inf.points[0].u = f64::INFINITY;
    let mut version = good;
    version.version = PROTOCOL_VERSION + 1;
    let mut overfull = good;
    overfull.n_points = 65;
    let mut duplicate = good;
    duplicate.points[1].id = duplicate.points[0].id;
    let mut lost = good;
    lost.points[3].valid = 0;
    let mut unknown = good;
    for p in unknown.points.iter_mut() {
        p.id += 1000;
    }
    let mut missing = FeatureFrame::new(0, 9, 9);
    for p in &good.points()[..3] {
        missing.push(*p).unwrap();
    }
    let cases = [
        (nan, ScrewStatus::InvalidFrame),
        (inf, ScrewStatus::InvalidFrame),
        (version, ScrewStatus::InvalidFrame),
        (overfull, ScrewStatus::InvalidFrame),
        (duplicate, ScrewStatus::InvalidFrame),
        (lost, ScrewStatus::TooFewPoints),
        (unknown, ScrewStatus::UnknownIds),
        (missing, ScrewStatus::UnknownIds),
    ];
    let mut now = 1_000;
    for (frame, status) in cases {
        now += 1_000;
        assert_zero(&step(&mut cycle, now, Some(&frame)), status);
        // The bad frame is the newest: the reason repeats on the cycles without a new frame.
        now += 1_000;
        assert_zero(&step(&mut cycle, now, None), status);
        now += 1_000;
        assert_eq!(
            step(&mut cycle, now, Some(&good)).status(),
            Some(ScrewStatus::Ok)
        );
    }
}

#[test]
fn frames_of_another_camera_are_ignored() {
    let (mut cycle, good) = servoing_cycle();
    let mut other = good;
    other.camera_id = 1;
    other.points[0].u = f64::NAN;
    assert_zero(&step(&mut cycle, 10, Some(&other)), ScrewStatus::StaleFrame);
    assert_eq!(
        step(&mut cycle, 20, Some(&good)).status(),
        Some(ScrewStatus::Ok)
    );
    assert_eq!(
        step(&mut cycle, 30, Some(&other)).status(),
        Some(ScrewStatus::Ok)
    );
}

#[test]
fn shutting_down_publishes_a_zero_screw_with_its_reason() {
    let (mut cycle, good) = servoing_cycle();
    assert_eq!(
        step(&mut cycle, 10, Some(&good)).status(),
        Some(ScrewStatus::Ok)
    );
    let mut screw = VelocityScrew::zero(ScrewStatus::Ok);
    let mut record = TelemetryRecord::EMPTY;
    let input = CycleInput {
        deadline_ns: 20,
        cycle_start_ns: 20,
        receive_ns: 20,
        frame: Some(&good),
        shutting_down: true,
    };
    cycle.step(&input, &mut screw, &mut record);
    assert_zero(&screw, ScrewStatus::ShuttingDown);
    assert_eq!(record.status, ScrewStatus::ShuttingDown as u32);
}

#[test]
fn degenerate_geometry_is_a_zero_screw_not_a_nan() {
    let (mut cycle, good) = servoing_cycle();
    // Every point at the same pixel: the homography cannot be estimated.
    let mut collapsed = good;
    for p in collapsed.points.iter_mut() {
        p.u = 100.0;
        p.v = 100.0;
    }
    let s = step(&mut cycle, 10, Some(&collapsed));
    assert!(s.is_zero());
    assert!(
        matches!(
            s.status(),
            Some(ScrewStatus::EstimationFailed | ScrewStatus::ControlFailed)
        ),
        "{s:?}"
    );
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]
    /// Whatever the frame holds, the cycle answers with a finite screw and a known status,
    /// and a zero screw whenever the status is a fault.
    #[test]
    fn any_frame_gives_a_finite_screw(
        n in 0u32..70,
        ids in proptest::collection::vec(0u32..20, 64),
        coords in proptest::collection::vec(prop_oneof![
            -1e4f64..1e4, Just(f64::NAN), Just(f64::INFINITY), Just(0.0)], 128),
        valid in proptest::collection::vec(0u32..3, 64),
    ) {
        let (mut cycle, _) = servoing_cycle();
        let mut f = FeatureFrame::new(0, 1, 1);
        for i in 0..64 {
            f.points[i] = FeaturePoint { id: ids[i], valid: valid[i], u: coords[2 * i], v: coords[2 * i + 1] };
        }
        f.n_points = n;
        let s = step(&mut cycle, 100, Some(&f));
        let status = s.status();
        prop_assert!(status.is_some());
        prop_assert!(s.screw.iter().all(|c| c.is_finite()));
        if status.unwrap().forces_zero() {
            prop_assert!(s.is_zero());
        }
    }
}

/// Pixel noise does not hide convergence (`control.convergence_filter_s`): the camera held
/// 0.2 mm from the goal (a true largest image error of ~0.3 px), frames at 1 kHz with 1 px of
/// noise per coordinate. The largest error as measured stays above the 0.5 px threshold, so
/// without the filter no cycle reads `Converged`; with the default filter every cycle after the
/// first 0.5 s does, and reports an error under the threshold.
#[test]
fn noisy_frames_at_the_goal_read_converged_through_the_filter() {
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};
    let cfg = Config::default();
    let cam = camera(&cfg);
    let near = Pose::from_translation_theta_u(
        &(desired_pose().translation + nalgebra::Vector3::new(0.0002, 0.0, 0.0)),
        &nalgebra::Vector3::zeros(),
    );
    let goal = render(&cam, &desired_pose(), 0, 0);
    let true_error = max_px_error(&render(&cam, &near, 0, 0), &goal);
    assert!(true_error > 0.1 && true_error < 0.4, "{true_error} px");
    let noise = Normal::new(0.0, 1.0).unwrap();
    let run = |filter_s: f64| {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let mut cycle = ServoCycle::new(CycleSettings {
            frame_timeout_ns: TIMEOUT_NS,
            camera_id: 0,
            convergence_filter_s: filter_s,
        });
        cycle.set_task(task_for(&cfg, &goal_spec(&cam, &desired_pose())));
        let mut converged_after_half_a_second = 0;
        let mut largest_reported = 0.0f64;
        for k in 0..2000u64 {
            let now = 1_000_000_000 + k * 1_000_000;
            let clean = render(&cam, &near, k + 1, now);
            let mut frame = FeatureFrame::new(0, k + 1, now);
            frame.publish_ns = now;
            for p in clean.points() {
                let (du, dv) = (noise.sample(&mut rng), noise.sample(&mut rng));
                frame
                    .push(FeaturePoint::new(p.id, p.u + du, p.v + dv))
                    .unwrap();
            }
            let s = step(&mut cycle, now, Some(&frame));
            assert!(
                matches!(s.status(), Some(ScrewStatus::Ok | ScrewStatus::Converged)),
                "{s:?}"
            );
            if k >= 500 {
                converged_after_half_a_second +=
                    usize::from(s.status() == Some(ScrewStatus::Converged));
                largest_reported = largest_reported.max(s.image_error_px);
            }
        }
        (converged_after_half_a_second, largest_reported)
    };
    let (converged, _) = run(0.0);
    assert_eq!(
        converged, 0,
        "as measured, noise alone exceeds the threshold"
    );
    let (converged, largest) = run(cfg.control.convergence_filter_s);
    assert_eq!(converged, 1500, "largest error reported {largest} px");
    assert!(largest < cfg.control.convergence_px);
}
