//! Goal requests answered without IPC: malformed or impossible goals are rejected with a
//! reason (and the running task is not touched), valid ones are swapped in through the
//! channel; the library round-trips goals byte for byte across a reopen.

mod common;

use common::*;
use crossbeam::channel::bounded;
use viservo_daemon::config::Config;
use viservo_daemon::goals::{Command, GoalHandler};
use viservo_daemon::library::Library;
use viservo_daemon::task::TaskDefaults;
use viservo_protocol::{
    text, FeaturePoint, GoalOp, GoalRequest, GoalSpec, ImagePoints, LawKind, PlannerKind,
    RejectCode, PROTOCOL_VERSION,
};

fn handler(library: Library) -> (GoalHandler, crossbeam::channel::Receiver<Command>) {
    let cfg = Config::default();
    let (tx, rx) = bounded(4);
    let (_retired_tx, retired_rx) = bounded(8);
    (
        GoalHandler::new(
            TaskDefaults::from_config(&cfg).unwrap(),
            library,
            tx,
            retired_rx,
        ),
        rx,
    )
}

fn good_spec() -> GoalSpec {
    let cfg = Config::default();
    goal_spec(&camera(&cfg), &desired_pose())
}

#[test]
fn a_valid_goal_is_accepted_and_handed_to_the_servo_thread() {
    let (mut h, rx) = handler(Library::in_memory().unwrap());
    let r = h.handle(&GoalRequest::set_goal(good_spec()));
    assert!(r.is_accepted(), "{}", r.reason());
    assert_ne!(r.goal_id, 0);
    match rx.try_recv() {
        Ok(Command::SetTask(t)) => {
            assert_eq!(t.goal_id, r.goal_id);
            assert_eq!(t.ids(), &[10, 11, 12, 13, 14, 15]);
        }
        _ => panic!("no task was sent"),
    }
    let r = h.handle(&GoalRequest::new(GoalOp::Stop));
    assert!(r.is_accepted());
    assert!(matches!(rx.try_recv(), Ok(Command::Stop)));
}

/// A copy of a request re-sent because its answer was late (`services::call`) carries the
/// same id: it gets the first copy's answer and is not executed again; without an id, or
/// with another one, the same request is executed anew.
#[test]
fn a_repeated_request_id_gets_the_same_answer_without_a_second_execution() {
    let (mut h, rx) = handler(Library::in_memory().unwrap());
    let goal = GoalRequest::set_goal(good_spec()).with_request_id(41);
    let first = h.handle(&goal);
    assert!(first.is_accepted(), "{}", first.reason());
    assert!(matches!(rx.try_recv(), Ok(Command::SetTask(_))));
    assert_eq!(h.handle(&goal), first, "the copy gets the first answer");
    assert!(rx.try_recv().is_err(), "the copy started no second goal");
    let again = h.handle(&goal.with_request_id(42));
    assert!(again.is_accepted() && again.goal_id != first.goal_id);
    assert!(matches!(rx.try_recv(), Ok(Command::SetTask(_))));

    let mut add = GoalRequest::library(GoalOp::LibraryAdd, "home").unwrap();
    add.spec = good_spec();
    let add = add.with_request_id(7);
    assert!(h.handle(&add).is_accepted());
    // Its copy is accepted as the first was (executed again, it would be a duplicate name).
    assert!(h.handle(&add).is_accepted());
    let duplicate = h.handle(&add.with_request_id(0));
    assert_eq!(duplicate.reject_code(), Some(RejectCode::InvalidName));
    // The same id with another op is another request.
    let remove = GoalRequest::library(GoalOp::LibraryRemove, "home")
        .unwrap()
        .with_request_id(7);
    assert!(h.handle(&remove).is_accepted());
}

#[test]
fn malformed_and_impossible_goals_are_rejected_with_a_reason() {
    let (mut h, rx) = handler(Library::in_memory().unwrap());
    let base = good_spec();
    let with = |f: &dyn Fn(&mut GoalSpec)| {
        let mut s = base;
        f(&mut s);
        GoalRequest::set_goal(s)
    };
    let mut version = GoalRequest::set_goal(base);
    version.version = PROTOCOL_VERSION + 7;
    let mut bad_op = GoalRequest::set_goal(base);
    bad_op.op = 99;
    let three = ImagePoints::from_points(&base.goal.points()[..3]).unwrap();
    let cases: Vec<(GoalRequest, RejectCode, &str)> = vec![
        (version, RejectCode::VersionMismatch, "version"),
        (bad_op, RejectCode::UnknownValue, "op"),
        (
            with(&|s| s.goal.points[2].u = f64::NAN),
            RejectCode::InvalidValue,
            "not finite",
        ),
        (
            with(&|s| s.goal.points[1].valid = 0),
            RejectCode::InvalidValue,
            "invalid",
        ),
        (
            with(&|s| s.goal.points[4].id = s.goal.points[0].id),
            RejectCode::DuplicateIds,
            "share id",
        ),
        (
            with(&|s| s.goal = three),
            RejectCode::PointCount,
            "at least",
        ),
        (
            with(&|s| s.goal.n_points = 0),
            RejectCode::PointCount,
            "goal points",
        ),
        (
            with(&|s| s.goal.n_points = 1000),
            RejectCode::PointCount,
            "goal points",
        ),
        (
            with(&|s| s.options.law = 42),
            RejectCode::UnknownValue,
            "law",
        ),
        (
            with(&|s| {
                s.options.law = LawKind::Pbvs as u32;
                s.goal = three;
            }),
            RejectCode::PointCount,
            "PBVS",
        ),
        (
            with(&|s| s.options.interaction = 9),
            RejectCode::UnknownValue,
            "interaction",
        ),
        (
            with(&|s| {
                s.options.law = LawKind::Ibvs as u32;
                s.goal.n_points = 2;
            }),
            RejectCode::PointCount,
            "IBVS",
        ),
        (
            // A plan is tracked by the image-based law only.
            with(&|s| s.options.planner = PlannerKind::Mezouar as u32),
            RejectCode::Unsupported,
            "mezouar",
        ),
        (
            // No frame seen yet: no initial image to plan from.
            with(&|s| {
                s.options.law = LawKind::Ibvs as u32;
                s.options.planner = PlannerKind::Mezouar as u32;
            }),
            RejectCode::TaskFailed,
            "current image",
        ),
        (with(&|s| s.n_relays = 1), RejectCode::Unsupported, "relay"),
        (
            with(&|s| s.options.planner = 7),
            RejectCode::UnknownValue,
            "planner",
        ),
        (
            with(&|s| s.options.gain = f64::NAN),
            RejectCode::InvalidValue,
            "gain",
        ),
        (
            with(&|s| s.options.control_point = 17),
            RejectCode::InvalidValue,
            "control point",
        ),
        (
            with(&|s| s.options.reference_points = [0, 1, 40]),
            RejectCode::InvalidValue,
            "reference",
        ),
        (
            with(&|s| s.camera_id = 1),
            RejectCode::UnknownCamera,
            "camera",
        ),
        (
            with(&|s| {
                for (i, p) in s.goal.points.iter_mut().take(6).enumerate() {
                    *p = FeaturePoint::new(p.id, 10.0 * i as f64, 5.0 * i as f64);
                }
            }),
            RejectCode::InvalidValue,
            "collinear",
        ),
    ];
    for (req, code, needle) in cases {
        let r = h.handle(&req);
        assert!(!r.is_accepted(), "accepted: {needle}");
        assert_eq!(r.reject_code(), Some(code), "{needle}: {}", r.reason());
        assert!(
            r.reason().contains(needle),
            "reason `{}` should mention `{needle}`",
            r.reason()
        );
    }
    assert!(
        rx.try_recv().is_err(),
        "no rejected goal reached the servo thread"
    );
}

#[test]
fn library_ops_and_persistence_byte_for_byte() {
    let dir = std::env::temp_dir().join(format!("viservo-f-lib-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let path = dir.join("goals.sqlite");
    let mut spec = good_spec();
    spec.metadata = text::encode("taught at the desired pose").unwrap();
    spec.created_unix_s = 1_700_000_000;
    {
        let (mut h, _rx) = handler(Library::open(&path).unwrap());
        let add = h.handle(&GoalRequest {
            spec,
            ..GoalRequest::library(GoalOp::LibraryAdd, "home").unwrap()
        });
        assert!(add.is_accepted(), "{}", add.reason());
        let again = h.handle(&GoalRequest {
            spec,
            ..GoalRequest::library(GoalOp::LibraryAdd, "home").unwrap()
        });
        assert_eq!(
            again.reject_code(),
            Some(RejectCode::InvalidName),
            "{}",
            again.reason()
        );
        let mut bad = spec;
        bad.goal.points[0].v = f64::NAN;
        let r = h.handle(&GoalRequest {
            spec: bad,
            ..GoalRequest::library(GoalOp::LibraryAdd, "bad").unwrap()
        });
        assert_eq!(r.reject_code(), Some(RejectCode::InvalidValue));
        let r = h.handle(&GoalRequest::library(GoalOp::LibraryAdd, "").unwrap());
        assert_eq!(r.reject_code(), Some(RejectCode::InvalidName));
        for name in ["b-second", "a-first"] {
            let r = h.handle(&GoalRequest {
                spec,
                ..GoalRequest::library(GoalOp::LibraryAdd, name).unwrap()
            });
            assert!(r.is_accepted());
        }
        let r = h.handle(&GoalRequest::library(GoalOp::LibraryRemove, "b-second").unwrap());
        assert!(r.is_accepted());
        let r = h.handle(&GoalRequest::library(GoalOp::LibraryRemove, "b-second").unwrap());
        assert_eq!(r.reject_code(), Some(RejectCode::NotFound));
    }
    // Reopen (as after a restart): the goal is there, byte for byte.
    let (mut h, rx) = handler(Library::open(&path).unwrap());
    let list = h.handle(&GoalRequest::new(GoalOp::LibraryList));
    assert_eq!(list.names().collect::<Vec<_>>(), ["a-first", "home"]);
    assert_eq!(list.total_names, 2);
    let show = h.handle(&GoalRequest::library(GoalOp::LibraryShow, "home").unwrap());
    assert!(show.is_accepted());
    assert_eq!(show.spec.as_bytes(), spec.as_bytes());
    let missing = h.handle(&GoalRequest::library(GoalOp::LibraryShow, "nope").unwrap());
    assert_eq!(missing.reject_code(), Some(RejectCode::NotFound));
    let act = h.handle(&GoalRequest::library(GoalOp::LibraryActivate, "home").unwrap());
    assert!(act.is_accepted(), "{}", act.reason());
    assert!(matches!(rx.try_recv(), Ok(Command::SetTask(_))));
    let _ = std::fs::remove_dir_all(&dir);
}

/// Goals with a planner: planned from the goal thread's current view (its own subscriber's
/// newest frame), rejected with a reason when the view or the relay images do not allow it.
#[test]
fn planner_goals_are_planned_from_the_current_view_or_rejected_with_a_reason() {
    use viservo_protocol::monotonic_ns;
    let cfg = Config::default();
    let cam = camera(&cfg);
    let (mut h, rx) = handler(Library::in_memory().unwrap());
    let planned = |planner: PlannerKind| {
        let mut s = good_spec();
        s.options.law = LawKind::Ibvs as u32;
        s.options.planner = planner as u32;
        s
    };
    let view = render(&cam, &start_pose(), 3, 1);
    // A frame of another camera is not a view of this daemon's camera.
    let mut other = view;
    other.camera_id = 1;
    h.observe_frame(&other, monotonic_ns());
    let r = h.handle(&GoalRequest::set_goal(planned(PlannerKind::Mezouar)));
    assert_eq!(
        r.reject_code(),
        Some(RejectCode::TaskFailed),
        "{}",
        r.reason()
    );
    // A stale view (older than the frame timeout) is not used either.
    h.observe_frame(&view, monotonic_ns().saturating_sub(5_000_000_000));
    let r = h.handle(&GoalRequest::set_goal(planned(PlannerKind::Mezouar)));
    assert_eq!(
        r.reject_code(),
        Some(RejectCode::TaskFailed),
        "{}",
        r.reason()
    );
    assert!(r.reason().contains("current image"), "{}", r.reason());
    assert!(rx.try_recv().is_err(), "no task for a rejected goal");

    h.observe_frame(&view, monotonic_ns());
    let mut relay_spec = planned(PlannerKind::Relay);
    let relay = render(&cam, &halfway_pose(), 0, 1);
    relay_spec.relays[0] = ImagePoints::from_points(relay.points()).unwrap();
    relay_spec.n_relays = 1;
    for spec in [
        planned(PlannerKind::Mezouar),
        planned(PlannerKind::Potential),
        relay_spec,
    ] {
        // A view fresh for each plan (the view timeout is 100 ms; a debug-build plan on a
        // loaded machine can take longer than that).
        h.observe_frame(&view, monotonic_ns());
        let r = h.handle(&GoalRequest::set_goal(spec));
        assert!(r.is_accepted(), "{}", r.reason());
        assert!(r.reason().contains("plan"), "{}", r.reason());
        match rx.try_recv() {
            Ok(Command::SetTask(t)) => {
                assert_eq!(t.law_kind, LawKind::Ibvs);
                assert_eq!(t.planner.as_u32(), spec.options.planner);
            }
            _ => panic!("no task was sent"),
        }
    }

    let mut hidden = view;
    hidden.points[2].valid = 0;
    let mut no_id = relay_spec;
    no_id.relays[0].points[4].id = 99;
    let mut nan_duration = planned(PlannerKind::Mezouar);
    nan_duration.options.planner_duration_s = f64::NAN;
    let cases: Vec<(GoalSpec, RejectCode, &str)> = vec![
        (
            planned(PlannerKind::Relay),
            RejectCode::InvalidValue,
            "relay image",
        ),
        (no_id, RejectCode::InvalidValue, "relay image 0"),
        (nan_duration, RejectCode::InvalidValue, "planner_duration_s"),
        (
            {
                let mut s = planned(PlannerKind::Potential);
                s.options.law = LawKind::Law25d as u32;
                s
            },
            RejectCode::Unsupported,
            "eq. 35",
        ),
    ];
    for (spec, code, needle) in cases {
        h.observe_frame(&view, monotonic_ns());
        let r = h.handle(&GoalRequest::set_goal(spec));
        assert_eq!(r.reject_code(), Some(code), "{needle}: {}", r.reason());
        assert!(
            r.reason().contains(needle),
            "`{}` lacks `{needle}`",
            r.reason()
        );
    }
    // A goal point hidden in the current view: no initial image for it.
    h.observe_frame(&hidden, monotonic_ns());
    let r = h.handle(&GoalRequest::set_goal(planned(PlannerKind::Mezouar)));
    assert_eq!(
        r.reject_code(),
        Some(RejectCode::TaskFailed),
        "{}",
        r.reason()
    );
    assert!(r.reason().contains("id 12"), "{}", r.reason());
    assert!(rx.try_recv().is_err(), "no task for a rejected goal");
}
