//! Every law and planner the daemon serves, through the servo cycle on a synthetic closed loop
//! (no IPC): PBVS fed by the homography pipeline, IBVS with each interaction matrix, and
//! image-based tracking of the Mezouar, potential-field and relay plans built from images only.
//! Each converges below half a pixel; the straight-line laws keep the optical centre on the
//! line; a tracked plan is followed within a few pixels.

mod common;

use common::*;
use viservo_daemon::config::Config;
use viservo_daemon::cycle::ServoCycle;
use viservo_protocol::{
    GoalSpec, ImagePoints, InteractionKind, LawKind, MezouarCriterion, PlannerKind, ScrewStatus,
};

const DT: f64 = 0.01;

/// What a closed-loop run measured.
struct Run {
    final_error_px: f64,
    /// Largest distance of the optical centre from the start-goal segment (m).
    max_line_deviation_m: f64,
    /// Largest ||s - s*(t)|| reported by the law, times fx (px; the planned error for
    /// tracking, the goal error otherwise).
    max_law_error_px: f64,
    last_status: Option<ScrewStatus>,
}

fn run(mut cycle: ServoCycle, cfg: &Config, steps: u64) -> Run {
    let cam = camera(cfg);
    let goal = render(&cam, &desired_pose(), 0, 0);
    let (a, b) = (centre(&start_pose()), centre(&desired_pose()));
    let mut pose = start_pose();
    let mut now = 1_000_000_000u64;
    let (mut dev, mut law_err, mut last) = (0.0f64, 0.0f64, None);
    for k in 0..steps {
        now += (DT * 1e9) as u64;
        let s = step(&mut cycle, now, Some(&render(&cam, &pose, k, now)));
        assert!(
            matches!(s.status(), Some(ScrewStatus::Ok | ScrewStatus::Converged)),
            "cycle {k}: {s:?}"
        );
        assert!(s.screw[..3]
            .iter()
            .all(|v| v.abs() <= cfg.safety.max_linear + 1e-12));
        assert!(s.screw[3..]
            .iter()
            .all(|w| w.abs() <= cfg.safety.max_angular + 1e-12));
        law_err = law_err.max(s.error_norm * cam.fx);
        last = s.status();
        pose = integrate(&pose, &s.screw, DT);
        dev = dev.max(distance_to_segment(&centre(&pose), &a, &b));
    }
    Run {
        final_error_px: max_px_error(&render(&cam, &pose, 0, 0), &goal),
        max_line_deviation_m: dev,
        max_law_error_px: law_err,
        last_status: last,
    }
}

fn spec_with(law: LawKind, planner: PlannerKind) -> GoalSpec {
    let cfg = Config::default();
    let mut spec = goal_spec(&camera(&cfg), &desired_pose());
    spec.options.law = law as u32;
    spec.options.planner = planner as u32;
    spec.options.gain = 1.0;
    spec
}

fn converged(r: &Run, what: &str) {
    assert!(
        r.final_error_px < 0.5,
        "{what}: final error {} px",
        r.final_error_px
    );
    assert_eq!(r.last_status, Some(ScrewStatus::Converged), "{what}");
}

#[test]
fn pbvs_from_the_homography_converges_on_a_straight_line() {
    let cfg = Config::default();
    let mut cycle = new_cycle();
    cycle.set_task(task_for(&cfg, &spec_with(LawKind::Pbvs, PlannerKind::None)));
    let r = run(cycle, &cfg, 1500);
    converged(&r, "pbvs");
    // d-hat* is the true d*: c*t_c is exact and decays on the line (Malis Sec. 3.1).
    assert!(
        r.max_line_deviation_m < 2e-3,
        "the optical centre left the line by {} m",
        r.max_line_deviation_m
    );
}

#[test]
fn pbvs_with_a_wrong_depth_estimate_still_converges() {
    let cfg = Config::default();
    let mut spec = spec_with(LawKind::Pbvs, PlannerKind::None);
    spec.options.depth_estimate *= 1.6;
    let mut cycle = new_cycle();
    cycle.set_task(task_for(&cfg, &spec));
    converged(&run(cycle, &cfg, 2000), "pbvs, d-hat* = 1.6 d*");
}

#[test]
fn ibvs_converges_with_each_interaction_matrix() {
    let cfg = Config::default();
    for interaction in [
        InteractionKind::Current,
        InteractionKind::Desired,
        InteractionKind::Mean,
    ] {
        let mut spec = spec_with(LawKind::Ibvs, PlannerKind::None);
        spec.options.interaction = interaction as u32;
        let mut cycle = new_cycle();
        cycle.set_task(task_for(&cfg, &spec));
        converged(&run(cycle, &cfg, 2000), &format!("ibvs {interaction:?}"));
    }
}

fn tracked(planner: PlannerKind, spec: GoalSpec, steps: u64) -> Run {
    let cfg = Config::default();
    let mut cycle = new_cycle();
    let task = task_from_view(&cfg, &spec, &start_pose());
    assert_eq!(task.planner, planner);
    cycle.set_task(task);
    run(cycle, &cfg, steps)
}

#[test]
fn mezouar_plan_is_tracked_on_the_straight_line_to_the_goal() {
    for criterion in [MezouarCriterion::Energy, MezouarCriterion::Acceleration] {
        let mut spec = spec_with(LawKind::Ibvs, PlannerKind::Mezouar);
        spec.options.criterion = criterion as u32;
        spec.options.planner_duration_s = 4.0;
        let r = tracked(PlannerKind::Mezouar, spec, 1200);
        let what = format!("mezouar {criterion:?}");
        converged(&r, &what);
        // The plan's optical centre moves on the straight line (Remark 3), and the tracking
        // law follows it (eq. 35): right K-hat and d-hat* here.
        assert!(
            r.max_line_deviation_m < 5e-3,
            "{what}: off the line by {} m",
            r.max_line_deviation_m
        );
        assert!(
            r.max_law_error_px < 3.0,
            "{what}: s - s*(t) reached {} px",
            r.max_law_error_px
        );
    }
}

#[test]
fn potential_field_plan_is_tracked_to_the_goal() {
    let mut spec = spec_with(LawKind::Ibvs, PlannerKind::Potential);
    spec.options.planner_duration_s = 4.0;
    let r = tracked(PlannerKind::Potential, spec, 1200);
    converged(&r, "potential");
    assert!(r.max_law_error_px < 3.0, "{}", r.max_law_error_px);
}

#[test]
fn relay_plan_through_a_relay_image_is_tracked_to_the_goal() {
    let cfg = Config::default();
    let mut spec = spec_with(LawKind::Ibvs, PlannerKind::Relay);
    spec.options.planner_duration_s = 4.0;
    let relay = render(&camera(&cfg), &halfway_pose(), 0, 1);
    spec.relays[0] = ImagePoints::from_points(relay.points()).unwrap();
    spec.n_relays = 1;
    let r = tracked(PlannerKind::Relay, spec, 1200);
    converged(&r, "relay");
    assert!(r.max_law_error_px < 3.0, "{}", r.max_law_error_px);
}

/// The plan starts from the view the goal handler had; the cycle samples it from the task's
/// first cycle: at that cycle s*(0) is the current image, so the law's error is ~0.
#[test]
fn the_plan_starts_at_the_current_image() {
    let cfg = Config::default();
    let cam = camera(&cfg);
    let spec = spec_with(LawKind::Ibvs, PlannerKind::Mezouar);
    let mut cycle = new_cycle();
    cycle.set_task(task_from_view(&cfg, &spec, &start_pose()));
    let first = step(
        &mut cycle,
        5_000_000_000,
        Some(&render(&cam, &start_pose(), 0, 5_000_000_000)),
    );
    assert_eq!(first.status(), Some(ScrewStatus::Ok));
    assert!(first.error_norm * cam.fx < 1e-6, "{}", first.error_norm);
    // A plan from another view is off by the displacement at its start.
    let mut cycle = new_cycle();
    cycle.set_task(task_from_view(&cfg, &spec, &halfway_pose()));
    let s = step(
        &mut cycle,
        5_000_000_000,
        Some(&render(&cam, &start_pose(), 0, 5_000_000_000)),
    );
    assert!(s.error_norm * cam.fx > 10.0, "{}", s.error_norm);
}

/// The telemetry record's set-points are the plan's s*(t): the current image at the first
/// cycle, the goal once the plan is over.
#[test]
fn telemetry_records_the_planned_set_points() {
    use viservo_daemon::cycle::CycleInput;
    use viservo_protocol::VelocityScrew;
    use viservo_telemetry::TelemetryRecord;
    let cfg = Config::default();
    let cam = camera(&cfg);
    let mut spec = spec_with(LawKind::Ibvs, PlannerKind::Mezouar);
    spec.options.planner_duration_s = 1.0;
    let mut cycle = new_cycle();
    cycle.set_task(task_from_view(&cfg, &spec, &start_pose()));
    let view = render(&cam, &start_pose(), 0, 0);
    let goal = render(&cam, &desired_pose(), 0, 0);
    let record_at = |cycle: &mut ServoCycle, now: u64| {
        let (mut screw, mut record) = (
            VelocityScrew::zero(ScrewStatus::NoGoal),
            TelemetryRecord::EMPTY,
        );
        let frame = render(&cam, &start_pose(), 0, now);
        let input = CycleInput {
            deadline_ns: now,
            cycle_start_ns: now,
            receive_ns: now,
            frame: Some(&frame),
            shutting_down: false,
        };
        cycle.step(&input, &mut screw, &mut record);
        record
    };
    let worst = |r: &TelemetryRecord, image: &viservo_protocol::FeatureFrame| {
        image
            .points()
            .iter()
            .zip(&r.planned)
            .map(|(p, q)| ((p.u - q[0]).powi(2) + (p.v - q[1]).powi(2)).sqrt())
            .fold(0.0, f64::max)
    };
    let first = record_at(&mut cycle, 1_000_000_000);
    assert_eq!(first.n_points, 6);
    assert!(worst(&first, &view) < 1e-6, "{}", worst(&first, &view));
    assert!(worst(&first, &goal) > 50.0);
    let after = record_at(&mut cycle, 2_500_000_000);
    assert!(worst(&after, &goal) < 1e-6, "{}", worst(&after, &goal));
    // Without a planner the set-points are the goal.
    let mut plain = new_cycle();
    plain.set_task(task_for(&cfg, &spec_with(LawKind::Ibvs, PlannerKind::None)));
    let r = record_at(&mut plain, 1_000_000_000);
    assert!(worst(&r, &goal) < 1e-9);
}
