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

use common::{integrate, new_cycle, step};
use rig::{goal_at, goal_pose, render, rig_config};

struct Run {
    pose: Pose,
    statuses: Vec<ScrewStatus>,
    converged_at: Option<usize>,
    max_calibration_rotation: f64,
}

/// Runs the closed loop at 1 kHz for `seconds`; the goal side polls for planning every cycle.
fn run(spec: &GoalSpec, start: &Pose, seconds: f64) -> Run {
    let cfg = rig_config();
    let defaults = TaskDefaults::from_config(&cfg).unwrap();
    let mut task = Box::new(build_task(spec, &defaults, 7).unwrap());
    let mut planner = task.stereo_planner.take().expect("a stereo task has a planner");
    let mut cycle: ServoCycle = new_cycle();
    cycle.set_task(task);
    let dt = 1e-3;
    let mut pose = *start;
    let mut statuses = Vec::new();
    let mut converged_at = None;
    let mut max_calibration_rotation: f64 = 0.0;
    for k in 0..(seconds / dt) as usize {
        let now = 1_000_000 + k as u64 * 1_000_000;
        let [l, r] = render(&pose, k as u64 + 1, now);
        cycle.observe_second(&r, now);
        let screw = step(&mut cycle, now, Some(&l));
        let status = screw.status().unwrap();
        if statuses.last() != Some(&status) {
            statuses.push(status);
        }
        if status == ScrewStatus::Calibrating {
            let rot = so3::angle(&start.compose(&pose.inverse()).rotation);
            max_calibration_rotation = max_calibration_rotation.max(rot);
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
    }
}

fn check(task: StereoTaskKind, start: Pose) {
    let goal = goal_pose();
    let spec = goal_at(&goal, task);
    let out = run(&spec, &start, 12.0);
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
