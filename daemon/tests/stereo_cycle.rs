//! The Ruf-Horaud stereo state machine through the real servo cycle, without IPC: a simulated
//! rig (camera 1 at c0Mc1 from camera 0, 3D target) integrates the published screws; the goal
//! side plans when the views arrive. Ground truth: the rig's true pose.

mod common;
mod rig;

use nalgebra::Vector3;
use viservo_daemon::config::Config;
use viservo_daemon::cycle::ServoCycle;
use viservo_daemon::task::{build_task, TaskDefaults};
use viservo_geometry::{so3, Pose};
use viservo_protocol::{GoalSpec, RejectCode, ScrewStatus, StereoTaskKind};
use viservo_telemetry::TelemetryRecord;

use common::{integrate, new_cycle, step, step_recorded};
use rig::{goal_at, goal_pose, render, rig_config};

struct Run {
    pose: Pose,
    statuses: Vec<ScrewStatus>,
    converged_at: Option<usize>,
    max_calibration_rotation: f64,
    /// (seconds since tracking began, c0Mo) of every tracking cycle.
    tracking: Vec<(f64, Pose)>,
    /// Camera 0's telemetry of every cycle.
    recorded: Vec<Recorded>,
}

/// What a cycle's telemetry record says of camera 0 (pixels, in the goal's order).
struct Recorded {
    status: ScrewStatus,
    planned: Vec<[f64; 2]>,
    measured: Vec<[f64; 2]>,
}

/// Runs the closed loop at 1 kHz for `seconds`; the goal side polls for planning every cycle.
fn run(spec: &GoalSpec, start: &Pose, seconds: f64) -> Run {
    let cfg = rig_config();
    let defaults = TaskDefaults::from_config(&cfg).unwrap();
    let mut task = Box::new(build_task(spec, &defaults, 7).unwrap());
    let mut planner = task
        .stereo_planner
        .take()
        .expect("a stereo task has a planner");
    let mut cycle: ServoCycle = new_cycle();
    cycle.set_task(task);
    let dt = 1e-3;
    let mut pose = *start;
    let mut statuses = Vec::new();
    let mut converged_at = None;
    let mut max_calibration_rotation: f64 = 0.0;
    let mut tracking = Vec::new();
    let mut tracking_start = None;
    let mut recorded = Vec::new();
    for k in 0..(seconds / dt) as usize {
        let now = 1_000_000 + k as u64 * 1_000_000;
        let [l, r] = render(&pose, k as u64 + 1, now);
        cycle.observe_second(&r, now);
        let mut record = TelemetryRecord::EMPTY;
        let screw = step_recorded(&mut cycle, now, Some(&l), &mut record);
        let status = screw.status().unwrap();
        let n = record.point_count();
        recorded.push(Recorded {
            status,
            planned: record.planned[..n].to_vec(),
            measured: record.measured[..n].to_vec(),
        });
        if statuses.last() != Some(&status) {
            statuses.push(status);
        }
        if status == ScrewStatus::Calibrating {
            let rot = so3::angle(&start.compose(&pose.inverse()).rotation);
            max_calibration_rotation = max_calibration_rotation.max(rot);
        }
        if matches!(status, ScrewStatus::Ok | ScrewStatus::Converged) {
            let t0 = *tracking_start.get_or_insert(k);
            tracking.push(((k - t0) as f64 * dt, pose));
        }
        if status == ScrewStatus::Converged && converged_at.is_none() {
            converged_at = Some(k);
        }
        planner.poll();
        pose = integrate(&pose, &screw.screw, dt);
    }
    Run {
        pose,
        statuses,
        converged_at,
        max_calibration_rotation,
        tracking,
        recorded,
    }
}

/// The centre point (target point 0, the default centre) in camera 0's frame.
fn centre_in_camera(pose: &Pose) -> Vector3<f64> {
    pose.transform_point(&rig::target()[0])
}

/// The path properties of Ruf-Horaud Sec. 5 on the tracked rig (the plan lasts 4 s, half of it
/// rotating): a translation keeps the orientation and moves the centre point on a straight
/// line; a rotation-first (-last) rotation keeps the centre point where it starts (ends).
fn check_path(task: StereoTaskKind, tracking: &[(f64, Pose)]) -> f64 {
    let (duration, half) = (4.0, 2.0);
    let at = |t: f64| {
        tracking
            .iter()
            .find(|(s, _)| *s >= t)
            .map(|(_, p)| *p)
            .unwrap()
    };
    let path = |a: f64, b: f64| tracking.iter().filter(move |(t, _)| *t >= a && *t <= b);
    match task {
        StereoTaskKind::Translation => {
            let (p0, p1) = (at(0.0), at(duration));
            let (a, b) = (centre_in_camera(&p0), centre_in_camera(&p1));
            let mut worst: f64 = 0.0;
            for (_, p) in path(0.0, duration) {
                let rot = so3::angle(&p0.compose(&p.inverse()).rotation).to_degrees();
                assert!(rot < 0.2, "the translation task rotated by {rot} deg");
                worst = worst.max(common::distance_to_segment(&centre_in_camera(p), &a, &b));
            }
            worst
        }
        StereoTaskKind::RotationFirst | StereoTaskKind::RotationLast => {
            let (a, b) = if task == StereoTaskKind::RotationFirst {
                (0.0, half)
            } else {
                (half, duration)
            };
            let fixed = centre_in_camera(&at(if task == StereoTaskKind::RotationFirst {
                0.0
            } else {
                duration
            }));
            path(a, b)
                .map(|(_, p)| (centre_in_camera(p) - fixed).norm())
                .fold(0.0, f64::max)
        }
    }
}

fn px_distance(a: &[f64; 2], b: &[f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// Largest point-to-point distance (px) between two images of the same points.
fn image_distance(a: &[[f64; 2]], b: &[[f64; 2]]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(p, q)| px_distance(p, q))
        .fold(0.0, f64::max)
}

/// The telemetry's `planned` points of camera 0 (what the record of each cycle says is tracked):
/// none (NaN) before the plan exists; during the path (4 s) the path's set-points, starting at
/// the image the rig sees, moving continuously and followed by the measured points; exactly the
/// goal from the path's end on, with no jump there.
fn check_planned(task: StereoTaskKind, spec: &GoalSpec, out: &Run) {
    let goal: Vec<[f64; 2]> = spec.goal.points().iter().map(|p| [p.u, p.v]).collect();
    let first = out
        .recorded
        .iter()
        .position(|r| r.status == ScrewStatus::Ok)
        .expect("the task tracked");
    // No set-point exists while the rig calibrates and the plan is made.
    for r in &out.recorded[..first] {
        let none = r.planned.iter().flatten().all(|c| c.is_nan());
        assert!(
            none,
            "{task:?}: {:?} before tracking: {:?}",
            r.status, r.planned
        );
    }
    let tracked = &out.recorded[first..];
    // The path ends where the record first shows the goal itself; from then on it stays.
    let end = tracked
        .iter()
        .position(|r| r.planned == goal)
        .expect("the recorded set-points reach the goal");
    let ends_at_s = (end + 1) as f64 * 1e-3; // the first tracking cycle is 1 ms into the path
    assert!(
        (ends_at_s - 4.0).abs() < 2.5e-3,
        "{task:?}: the path ended at {ends_at_s} s"
    );
    assert!(tracked[end..].iter().all(|r| r.planned == goal));
    let path = &tracked[..end];
    let (start_planned, start_measured) = (&path[0].planned, &path[0].measured);
    let start_to_goal = image_distance(start_measured, &goal);
    let begin_gap = image_distance(start_planned, start_measured);
    let last_gap = image_distance(&path[end - 1].planned, &goal);
    let max_step = path
        .windows(2)
        .map(|w| image_distance(&w[0].planned, &w[1].planned))
        .fold(0.0, f64::max);
    let max_lag = path
        .iter()
        .map(|r| image_distance(&r.planned, &r.measured))
        .fold(0.0, f64::max);
    let half = image_distance(&path[end / 2].planned, &goal);
    let half_from_start = image_distance(&path[end / 2].planned, start_planned);
    eprintln!(
        "{task:?}: start {start_to_goal:.1} px from the goal, planned-measured {begin_gap:.3} px \
         at the start, {max_lag:.3} px at most; step {max_step:.3} px; half-way {half:.1} px (goal) \
         {half_from_start:.1} px (start); last set-point {last_gap:.2e} px from the goal"
    );
    // The path starts at the current image (the plan begins where the rig is).
    assert!(start_to_goal > 30.0, "{task:?}: start {start_to_goal} px");
    assert!(begin_gap < 0.5, "{task:?}: {begin_gap} px");
    // Continuous (1 kHz steps), followed (the stacked IBVS's lag), ends at the goal.
    assert!(max_step < 0.5, "{task:?}: a jump of {max_step} px");
    assert!(max_lag < 0.1 * start_to_goal, "{task:?}: lag {max_lag} px");
    assert!(
        last_gap < 0.05,
        "{task:?}: the path ends {last_gap} px from the goal"
    );
    // It moved: half-way, the set-points are neither at the start nor at the goal.
    assert!(
        half.min(half_from_start) > 0.1 * start_to_goal,
        "{task:?}: half-way {half} px from the goal, {half_from_start} px from the start"
    );
    if task == StereoTaskKind::Translation {
        // A straight 3D path projects to a straight image path run once: every set-point
        // gets closer to its goal cycle by cycle.
        for w in path.windows(2) {
            for (i, g) in goal.iter().enumerate() {
                let (a, b) = (
                    px_distance(&w[0].planned[i], g),
                    px_distance(&w[1].planned[i], g),
                );
                assert!(b <= a + 1e-9, "{task:?}: point {i} moved away: {a} -> {b}");
            }
        }
    }
}

fn check(task: StereoTaskKind, start: Pose) {
    let goal = goal_pose();
    let spec = goal_at(&goal, task);
    let out = run(&spec, &start, 12.0);
    check_planned(task, &spec, &out);
    let deviation = check_path(task, &out.tracking);
    eprintln!("{task:?}: centre deviation {:.3} mm", deviation * 1e3);
    // At gain 4 the tracking lag of the stacked IBVS dominates (it scales as 1/gain).
    assert!(
        deviation < 3e-3,
        "{task:?}: the centre point deviates {deviation} m"
    );
    // Calibration, then planning, then tracking, then convergence, in this order.
    let order: Vec<_> = out
        .statuses
        .iter()
        .filter(|s| **s != ScrewStatus::Ok)
        .copied()
        .collect();
    assert_eq!(
        order,
        [
            ScrewStatus::Calibrating,
            ScrewStatus::Planning,
            ScrewStatus::Converged
        ],
        "{task:?}: {:?}",
        out.statuses
    );
    assert!(out.converged_at.is_some());
    // The calibration moves are pure translations.
    assert!(out.max_calibration_rotation < 1e-12);
    let residual = goal.compose(&out.pose.inverse());
    let dist = residual.translation.norm();
    let angle = so3::angle(&residual.rotation).to_degrees();
    assert!(dist < 1e-3, "{task:?}: {dist} m from the goal");
    assert!(angle < 0.1, "{task:?}: {angle} deg from the goal");
}

#[test]
fn translation_task_calibrates_plans_tracks_and_converges() {
    let start = Pose::from_translation_theta_u(&Vector3::new(0.06, -0.04, 0.75), &Vector3::zeros());
    check(StereoTaskKind::Translation, start);
}

#[test]
fn rotation_first_task_converges() {
    let start = Pose::from_translation_theta_u(
        &Vector3::new(0.06, -0.04, 0.75),
        &Vector3::new(0.15, -0.2, 0.3),
    );
    check(StereoTaskKind::RotationFirst, start);
}

#[test]
fn rotation_last_task_converges() {
    let start = Pose::from_translation_theta_u(
        &Vector3::new(-0.05, 0.04, 0.72),
        &Vector3::new(-0.1, 0.2, -0.35),
    );
    check(StereoTaskKind::RotationLast, start);
}

#[test]
fn a_missing_second_camera_frame_gives_a_zero_screw_and_the_loop_goes_on() {
    let cfg = rig_config();
    let defaults = TaskDefaults::from_config(&cfg).unwrap();
    let spec = goal_at(&goal_pose(), StereoTaskKind::Translation);
    let task = Box::new(build_task(&spec, &defaults, 7).unwrap());
    let mut cycle = new_cycle();
    cycle.set_task(task);
    let start = Pose::from_translation_theta_u(&Vector3::new(0.05, 0.0, 0.7), &Vector3::zeros());
    let [l, r] = render(&start, 1, 1_000_000);
    let s = step(&mut cycle, 1_000_000, Some(&l));
    assert_eq!(s.status(), Some(ScrewStatus::StaleFrame));
    assert_eq!(s.screw, [0.0; 6]);
    // Camera 1 with a NaN: invalid frame, zero screw.
    let mut bad = r;
    bad.points[3].u = f64::NAN;
    cycle.observe_second(&bad, 2_000_000);
    let s = step(&mut cycle, 2_000_000, Some(&l));
    assert_eq!(s.status(), Some(ScrewStatus::InvalidFrame));
    assert_eq!(s.screw, [0.0; 6]);
    // Camera 1 without one of the goal ids.
    let mut short = r;
    short.n_points -= 1;
    cycle.observe_second(&short, 3_000_000);
    let s = step(&mut cycle, 3_000_000, Some(&l));
    assert_eq!(s.status(), Some(ScrewStatus::UnknownIds));
    // A good pair again: the calibration starts.
    cycle.observe_second(&r, 4_000_000);
    let s = step(&mut cycle, 4_000_000, Some(&l));
    assert_eq!(s.status(), Some(ScrewStatus::Calibrating));
    // Stale again once camera 1 stops (frame timeout 100 ms).
    let s = step(&mut cycle, 200_000_000, Some(&l));
    assert_eq!(s.status(), Some(ScrewStatus::StaleFrame));
    assert_eq!(s.screw, [0.0; 6]);
}

#[test]
fn stereo_goals_are_validated_with_typed_reasons() {
    let cfg = rig_config();
    let defaults = TaskDefaults::from_config(&cfg).unwrap();
    let good = goal_at(&goal_pose(), StereoTaskKind::RotationLast);
    assert!(build_task(&good, &defaults, 1).is_ok());
    let code = |spec: &GoalSpec| build_task(spec, &defaults, 1).err().map(|r| r.code);
    let mut s = good;
    s.stereo.task = 7;
    assert_eq!(code(&s), Some(RejectCode::UnknownValue));
    let mut s = good;
    s.stereo.profile = 9;
    assert_eq!(code(&s), Some(RejectCode::UnknownValue));
    let mut s = good;
    s.stereo.accel = 0.7;
    s.stereo.decel = 0.6;
    assert_eq!(code(&s), Some(RejectCode::InvalidValue));
    let mut s = good;
    s.stereo.rotation_fraction = f64::NAN;
    assert_eq!(code(&s), Some(RejectCode::InvalidValue));
    let mut s = good;
    s.stereo.rotation_fraction = 1.0;
    assert_eq!(code(&s), Some(RejectCode::InvalidValue));
    let mut s = good;
    s.stereo.centre_id = 99;
    assert_eq!(code(&s), Some(RejectCode::InvalidValue));
    let mut s = good;
    s.goal_second.n_points = 11;
    assert_eq!(code(&s), Some(RejectCode::PointCount));
    let mut s = good;
    s.goal_second.points[4].id = 5;
    assert_eq!(code(&s), Some(RejectCode::DuplicateIds));
    let mut s = good;
    s.goal_second.points[2].v = f64::INFINITY;
    assert_eq!(code(&s), Some(RejectCode::InvalidValue));
    let mut s = good;
    s.goal.n_points = 7;
    s.goal_second.n_points = 7;
    assert_eq!(code(&s), Some(RejectCode::PointCount));
    let mut s = good;
    s.options.planner = viservo_protocol::PlannerKind::Mezouar.as_u32();
    assert_eq!(code(&s), Some(RejectCode::Unsupported));
    // A daemon without [stereo] refuses the law.
    let mut plain = cfg.clone();
    plain.stereo = None;
    let d = TaskDefaults::from_config(&plain).unwrap();
    assert_eq!(
        build_task(&good, &d, 1).err().map(|r| r.code),
        Some(RejectCode::Unsupported)
    );
}

#[test]
fn stereo_config_errors_name_their_field() {
    let base = "[stereo]\nfx = 350.0\nfy = 350.0\ncx = 320.0\ncy = 240.0\n\
                c0_m_c1 = { t = [0.1, 0.0, 0.0], theta_u = [0.0, 0.0, 0.0] }\n";
    let ok = Config::parse(base, std::path::Path::new("t.toml")).unwrap();
    assert_eq!(ok.stereo.as_ref().unwrap().camera_id, 1);
    for (extra, field) in [
        ("camera_id = 0\n", "stereo.camera_id"),
        (
            "translations = [[0.1, 0.0, 0.0], [0.2, 0.0, 0.0]]\n",
            "stereo.translations",
        ),
        ("translations = [[0.1, 0.0, 0.0]]\n", "stereo.translations"),
        ("move_s = 0.0\n", "stereo.move_s"),
        ("frames = 0\n", "stereo.frames"),
    ] {
        let text = format!("{base}{extra}");
        match Config::parse(&text, std::path::Path::new("t.toml")) {
            Err(viservo_daemon::config::ConfigError::Invalid { field: f, .. }) => {
                assert_eq!(f, field, "{extra}")
            }
            other => panic!("{extra}: {other:?}"),
        }
    }
}

#[test]
fn a_rig_that_does_not_move_fails_its_calibration_with_zero_screws_and_the_loop_goes_on() {
    // The commanded translations are never executed (the robot is held): every rest view is
    // the same, so the plane at infinity cannot be calibrated (Sec. 4.1 needs translations).
    let cfg = rig_config();
    let defaults = TaskDefaults::from_config(&cfg).unwrap();
    let spec = goal_at(&goal_pose(), StereoTaskKind::Translation);
    let mut task = Box::new(build_task(&spec, &defaults, 7).unwrap());
    let mut planner = task.stereo_planner.take().unwrap();
    let mut cycle = new_cycle();
    cycle.set_task(task);
    let held = Pose::from_translation_theta_u(&Vector3::new(0.05, 0.0, 0.7), &Vector3::zeros());
    let mut last = None;
    let mut moved = false;
    for k in 0..3000u64 {
        let now = 1_000_000 + k * 1_000_000;
        let [l, r] = render(&held, k + 1, now);
        cycle.observe_second(&r, now);
        let s = step(&mut cycle, now, Some(&l));
        moved |= s.status() == Some(ScrewStatus::Calibrating) && s.screw != [0.0; 6];
        planner.poll();
        last = Some(s);
    }
    assert!(moved, "the calibration commanded its translations");
    let last = last.unwrap();
    // The geometry of the plan failed: the estimation-failed status, zero screw, every cycle.
    assert_eq!(last.status(), Some(ScrewStatus::EstimationFailed));
    assert_eq!(last.screw, [0.0; 6]);
}

#[test]
fn a_stereo_goal_round_trips_through_the_library_and_activates() {
    use crossbeam::channel::bounded;
    use viservo_daemon::goals::{Command, GoalHandler};
    use viservo_daemon::library::Library;
    use viservo_protocol::{GoalOp, GoalRequest};
    let dir = std::env::temp_dir().join(format!("viservo-c-stereo-lib-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let path = dir.join("goals.sqlite");
    let mut spec = goal_at(&goal_pose(), StereoTaskKind::RotationFirst);
    spec.stereo.accel = 0.2;
    spec.stereo.decel = 0.3;
    spec.stereo.centre_id = 4;
    let defaults = TaskDefaults::from_config(&rig_config()).unwrap();
    {
        let (tx, _rx) = bounded(4);
        let (_rtx, rrx) = bounded(4);
        let mut h = GoalHandler::new(defaults, Library::open(&path).unwrap(), tx, rrx);
        let add = h.handle(&GoalRequest {
            spec,
            ..GoalRequest::library(GoalOp::LibraryAdd, "stereo").unwrap()
        });
        assert!(add.is_accepted(), "{}", add.reason());
    }
    // Reopened (a restart): byte for byte, then activated as a stereo task.
    let (tx, rx) = bounded(4);
    let (_rtx, rrx) = bounded(4);
    let mut h = GoalHandler::new(defaults, Library::open(&path).unwrap(), tx, rrx);
    let show = h.handle(&GoalRequest::library(GoalOp::LibraryShow, "stereo").unwrap());
    assert_eq!(show.spec.as_bytes(), spec.as_bytes());
    let act = h.handle(&GoalRequest::library(GoalOp::LibraryActivate, "stereo").unwrap());
    assert!(act.is_accepted(), "{}", act.reason());
    match rx.try_recv() {
        Ok(Command::SetTask(t)) => {
            assert_eq!(t.law_kind, viservo_protocol::LawKind::RufHoraud);
            assert_eq!(t.second.map(|s| s.0), Some(1));
            // The planning end stayed with the goal thread.
            assert!(t.stereo_planner.is_none());
        }
        _ => panic!("no task was sent"),
    }
    // Nothing to plan before the servo thread sends its views.
    assert!(!h.poll_planning());
    let _ = std::fs::remove_dir_all(&dir);
}
