//! End to end faults: a SIGKILLed sim or daemon, invalid frames, malformed goals, the goal
//! library across a SIGKILL of the daemon, and clients opening the screw board while daemons
//! are replaced. Each test has its own prefix and processes.

use std::time::{Duration, Instant};

use viservo_protocol::services;
use viservo_protocol::{
    monotonic_ns, FeatureFrame, FeaturePoint, GoalRequest, GoalSpec, ImagePoints, PoseWire,
    ScrewStatus, SimOp, VelocityScrew,
};
use viservo_tests::*;

const SIM_RATES: &str = "[rates]\ncamera_hz = 250.0\nintegration_hz = 500.0\n";
const AWAY: PoseWire = PoseWire {
    translation: [0.03, -0.02, 0.6],
    theta_u: [0.05, -0.05, 0.3],
};

fn servoing(s: &VelocityScrew) -> bool {
    s.status() == Some(ScrewStatus::Ok) && !s.is_zero()
}

#[test]
fn sigkilled_sim_gives_stale_frame_zero_screws_in_time_and_a_new_sim_resumes() {
    let world = World::new("killsim");
    let bus = Bus::new(&world);
    let mut sim = world.spawn_sim(SIM_RATES);
    let mut daemon = world.spawn_daemon("[safety]\nframe_timeout_ms = 100.0\n");
    wait_sim_up(&bus, &sim);
    wait_daemon_up(&bus, &daemon);
    assert_eq!(world.viservo(&["goal", "--teach"]).status.code(), Some(0));
    assert_eq!(sim_request(&bus, SimOp::SetPose, AWAY).unwrap().ok, 1);
    let mut screws = ScrewLog::new(&bus);
    assert!(
        screws
            .wait_until(Duration::from_secs(20), servoing)
            .is_some(),
        "{}",
        daemon.log_text()
    );

    sim.kill9();
    let stale = screws
        .wait_until(Duration::from_secs(10), |s| {
            s.status() == Some(ScrewStatus::StaleFrame)
        })
        .expect("no stale-frame screw after the sim died");
    assert!(stale.is_zero());
    // Within 3 cycles of the timeout, by the daemon's own clock: the held frame was taken at
    // the receive stamp of the first screw answering it; cycles starting more than the
    // timeout later must say StaleFrame, at most 3 of them late.
    let last_seq = screws
        .all
        .iter()
        .filter(|s| s.frame_sequence > 0)
        .map(|s| s.frame_sequence)
        .max()
        .unwrap();
    let held = screws
        .all
        .iter()
        .find(|s| s.frame_sequence == last_seq)
        .unwrap()
        .receive_ns;
    let timeout_ns = 100_000_000;
    let late = screws
        .all
        .iter()
        .filter(|s| s.cycle_start_ns > held + timeout_ns && s.sequence < stale.sequence)
        .count();
    eprintln!(
        "{late} cycles started past the 100 ms frame timeout before the first StaleFrame screw"
    );
    assert!(
        late <= 3,
        "{late} cycles past the timeout before StaleFrame"
    );
    // It keeps publishing zero stale screws and keeps running.
    std::thread::sleep(Duration::from_millis(300));
    screws.poll();
    let after: Vec<_> = screws
        .all
        .iter()
        .filter(|s| s.sequence > stale.sequence)
        .collect();
    assert!(after.len() > 10, "the daemon stopped publishing");
    assert!(after
        .iter()
        .all(|s| s.is_zero() && s.status() == Some(ScrewStatus::StaleFrame)));
    assert!(daemon.alive());

    // A new sim (starting at the taught pose) brings valid frames back: servoing resumes.
    let sim2 = world.spawn_sim(SIM_RATES);
    wait_sim_up(&bus, &sim2);
    assert_eq!(sim_request(&bus, SimOp::SetPose, AWAY).unwrap().ok, 1);
    let resumed = screws.wait_until(Duration::from_secs(20), servoing);
    assert!(
        resumed.is_some(),
        "no servoing after the new sim started; log:\n{}",
        daemon.log_text()
    );
}

#[test]
fn sigkilled_daemon_stops_the_robot_and_a_new_daemon_takes_over() {
    let world = World::new("killdaemon");
    let bus = Bus::new(&world);
    let sim = world.spawn_sim(SIM_RATES);
    let mut daemon = world.spawn_daemon("");
    wait_sim_up(&bus, &sim);
    wait_daemon_up(&bus, &daemon);
    let taught = world.viservo(&["goal", "--teach", "--save", "home"]);
    assert_eq!(
        taught.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&taught.stderr)
    );
    assert_eq!(sim_request(&bus, SimOp::SetPose, AWAY).unwrap().ok, 1);
    let mut screws = ScrewLog::new(&bus);
    assert!(screws
        .wait_until(Duration::from_secs(20), servoing)
        .is_some());
    assert!(
        sim_pose_where(
            &bus,
            monotonic_ns(),
            Duration::from_secs(5),
            applies_a_screw
        )
        .is_some(),
        "the robot is not moving"
    );

    // Watch the sim's true pose (100 Hz, with the screw it applies) across the kill.
    let pose_svc = services::sim_pose(&bus.node, &bus.names).unwrap();
    let pose_sub = pose_svc.subscriber_builder().create().unwrap();
    daemon.kill9();
    let killed_ns = monotonic_ns();
    let mut last_moving_ns = 0;
    let watch = Instant::now();
    while watch.elapsed() < Duration::from_millis(400) {
        while let Ok(Some(p)) = pose_sub.receive() {
            if p.applied_screw.iter().any(|&v| v != 0.0) {
                last_moving_ns = last_moving_ns.max(p.stamp_ns);
            }
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    // The board keeps the dead daemon's last screw (the log's thread may have missed it).
    let last_screw_ns = latest_screw(&bus)
        .expect("the board's last screw")
        .publish_ns;
    // The sim's watchdog is 50 ms: it stops applying the last screw 50 ms after receiving it
    // (the exact logic is unit-tested in sim/); here, a generous functional bound.
    let moved_for = last_moving_ns.saturating_sub(last_screw_ns) as f64 * 1e-6;
    eprintln!("robot moved {moved_for:.1} ms after the daemon's last screw (watchdog 50 ms)");
    assert!(
        moved_for < 300.0,
        "the robot moved {moved_for} ms after the last screw"
    );
    assert!(last_screw_ns <= killed_ns);
    let a = sim_pose_after(&bus, monotonic_ns(), Duration::from_secs(5)).unwrap();
    std::thread::sleep(Duration::from_millis(300));
    let b = sim_pose_after(&bus, monotonic_ns(), Duration::from_secs(5)).unwrap();
    assert_eq!(
        a.pose, b.pose,
        "the robot kept moving after the daemon died"
    );
    assert_eq!(b.applied_screw, [0.0; 6]);

    // A new daemon on the same prefix starts without manual clean-up and takes over.
    let daemon2 = world.spawn_daemon("");
    wait_daemon_up(&bus, &daemon2);
    let act = world.viservo(&["library", "activate", "home"]);
    assert_eq!(
        act.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&act.stderr)
    );
    let mut screws = ScrewLog::new(&bus);
    assert!(
        screws
            .wait_until(Duration::from_secs(20), servoing)
            .is_some(),
        "{}",
        daemon2.log_text()
    );
    let c = sim_pose_after(&bus, monotonic_ns(), Duration::from_secs(5)).unwrap();
    assert!(
        sim_pose_where(&bus, c.stamp_ns, Duration::from_secs(5), |d| d.pose
            != c.pose)
        .is_some(),
        "the new daemon does not move the robot"
    );
}

/// The sim applies a nonzero screw.
fn applies_a_screw(p: &viservo_protocol::SimTruePose) -> bool {
    p.applied_screw.iter().any(|&v| v != 0.0)
}

/// A long-running service survives any number of SIGKILL takeovers with the screw readers
/// (the sim, this test) holding the screw board throughout: 20 daemons in a row, more than
/// the board's 16 slots, each killed by SIGKILL while servoing and each successor driving the
/// sim again. (iceoryx2 0.10 never releases a dead writer's blackboard entry; the daemon
/// holds its entry only inside each write, so a killed daemon leaves its slot free.)
#[test]
fn twenty_sigkill_takeovers_in_a_row_each_new_daemon_drives_the_sim() {
    const TAKEOVERS: usize = 20;
    assert!(TAKEOVERS as u64 > viservo_protocol::services::limits::SCREW_SLOTS);
    let world = World::new("takeovers");
    let bus = Bus::new(&world);
    let sim = world.spawn_sim(SIM_RATES);
    wait_sim_up(&bus, &sim);
    let mut screws = ScrewLog::new(&bus);
    let mut daemon = world.spawn_daemon("");
    wait_daemon_up(&bus, &daemon);
    let taught = world.viservo(&["goal", "--teach", "--save", "home"]);
    assert_eq!(
        taught.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&taught.stderr)
    );
    for round in 0..=TAKEOVERS {
        if round > 0 {
            daemon.kill9();
            daemon = world.spawn_daemon("");
            wait_daemon_up(&bus, &daemon);
        }
        // Away from the goal, then the goal: only the new daemon can move the robot back.
        assert_eq!(sim_request(&bus, SimOp::SetPose, AWAY).unwrap().ok, 1);
        let act = world.viservo(&["library", "activate", "home"]);
        assert_eq!(
            act.status.code(),
            Some(0),
            "round {round}: {}\n{}",
            String::from_utf8_lossy(&act.stderr),
            daemon.log_text()
        );
        let started = daemon.started_ns;
        let screw = screws.wait_until(Duration::from_secs(20), |s| {
            servoing(s) && s.publish_ns > started
        });
        assert!(
            screw.is_some(),
            "round {round}: no moving screw from the new daemon; log:\n{}",
            daemon.log_text()
        );
        // A later pose, moved by a screw the sim applies (any one: a single pose read after
        // a sleep may fall in a stall of the daemon longer than the sim's 50 ms watchdog).
        let a = sim_pose_after(&bus, monotonic_ns(), Duration::from_secs(5)).unwrap();
        let b = sim_pose_where(&bus, a.stamp_ns, Duration::from_secs(5), |b| {
            b.pose != a.pose && applies_a_screw(b)
        });
        assert!(
            b.is_some(),
            "round {round}: the new daemon does not move the robot"
        );
    }
}

/// Publishes `frame` every 4 ms (fresh stamps) until a screw satisfies `pred`.
fn drive(
    publisher: &iceoryx2::port::publisher::Publisher<
        iceoryx2::prelude::ipc::Service,
        FeatureFrame,
        (),
    >,
    screws: &mut ScrewLog,
    frame: &FeatureFrame,
    pred: impl Fn(&VelocityScrew) -> bool,
) -> Option<VelocityScrew> {
    let deadline = Instant::now() + Duration::from_secs(10);
    let mut seq = 1000;
    let mut seen = screws.all.len();
    while Instant::now() < deadline {
        let mut f = *frame;
        seq += 1;
        f.sequence = seq;
        f.capture_ns = monotonic_ns();
        f.publish_ns = monotonic_ns();
        publisher.send_copy(f).ok()?;
        std::thread::sleep(Duration::from_millis(4));
        screws.poll();
        if let Some(s) = screws.all[seen..].iter().find(|s| pred(s)) {
            return Some(*s);
        }
        seen = screws.all.len();
    }
    None
}

#[test]
fn invalid_frames_and_malformed_goals_are_rejected_and_the_task_goes_on() {
    let world = World::new("invalid");
    let bus = Bus::new(&world);
    let daemon = world.spawn_daemon("");
    wait_daemon_up(&bus, &daemon);
    // The goal: the sim's start view; the frames: the view from a nearby pose.
    let goal_view = rendered_view(sim_start_pose());
    let near = rendered_view(PoseWire {
        translation: [0.01, 0.0, 0.52],
        theta_u: [0.0, 0.0, 0.05],
    });
    let goal_path = world.dir.join("goal.json");
    std::fs::write(&goal_path, goal_file_json(&goal_view)).unwrap();
    let set = world.viservo(&["goal", "--file", goal_path.to_str().unwrap()]);
    assert_eq!(
        set.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&set.stderr)
    );
    let svc = services::frames(&bus.node, &bus.names).unwrap();
    let publisher = svc.publisher_builder().create().unwrap();
    let mut screws = ScrewLog::new(&bus);
    let ok = drive(&publisher, &mut screws, &near, servoing).expect("no servoing on valid frames");
    let goal_id = ok.goal_id;

    let status_of = |st: ScrewStatus| move |s: &VelocityScrew| s.status() == Some(st);
    let mut nan = near;
    nan.points[3].u = f64::NAN;
    let s = drive(
        &publisher,
        &mut screws,
        &nan,
        status_of(ScrewStatus::InvalidFrame),
    )
    .expect("NaN frame");
    assert!(s.is_zero());
    let mut few = near;
    for p in few.points.iter_mut().skip(3) {
        p.valid = 0;
    }
    let s = drive(
        &publisher,
        &mut screws,
        &few,
        status_of(ScrewStatus::TooFewPoints),
    )
    .expect("3 points");
    assert!(s.is_zero());
    let mut unknown = near;
    for p in unknown.points.iter_mut() {
        p.id += 100;
    }
    let s = drive(
        &publisher,
        &mut screws,
        &unknown,
        status_of(ScrewStatus::UnknownIds),
    )
    .expect("ids");
    assert!(s.is_zero());

    // Malformed or impossible goals: each rejected with a reason, the running task kept.
    let dup = goal_file_json(&goal_view).replacen("\"id\":1,", "\"id\":0,", 1);
    std::fs::write(world.dir.join("dup.json"), dup).unwrap();
    let mut two = goal_view;
    two.n_points = 2;
    std::fs::write(world.dir.join("two.json"), goal_file_json(&two)).unwrap();
    for (file, word) in [("dup.json", "id"), ("two.json", "point")] {
        let out = world.viservo(&["goal", "--file", world.dir.join(file).to_str().unwrap()]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(3), "{file}: {err}");
        assert!(
            err.contains("rejected") && err.to_lowercase().contains(word),
            "{file}: {err}"
        );
    }
    let mut spec = GoalSpec::EMPTY;
    spec.goal = ImagePoints::from_points(goal_view.points()).unwrap();
    let mut nan_goal = spec;
    nan_goal.goal.points[2].v = f64::NAN;
    let mut bad_law = spec;
    bad_law.options.law = 99;
    let mut overfull = spec;
    overfull.goal.n_points = 65;
    let mut bad_version = GoalRequest::set_goal(spec);
    bad_version.version = 0;
    let mut bad_op = GoalRequest::set_goal(spec);
    bad_op.op = 77;
    let mut bad_gain = spec;
    bad_gain.options.gain = f64::INFINITY;
    for (what, req) in [
        ("NaN pixel", GoalRequest::set_goal(nan_goal)),
        ("unknown law", GoalRequest::set_goal(bad_law)),
        ("65 points", GoalRequest::set_goal(overfull)),
        ("old version", bad_version),
        ("unknown op", bad_op),
        ("infinite gain", GoalRequest::set_goal(bad_gain)),
    ] {
        let r = goal_request(&bus, req).unwrap_or_else(|| panic!("{what}: no answer"));
        assert!(!r.is_accepted(), "{what} was accepted");
        assert!(!r.reason().is_empty(), "{what}: no reason");
    }
    let s = drive(&publisher, &mut screws, &near, servoing).expect("the task did not survive");
    assert_eq!(s.goal_id, goal_id, "a rejected goal replaced the task");
    let status = daemon_status(&bus, Duration::from_secs(5)).unwrap();
    assert_eq!(status.goal_id, goal_id);
    assert!(status.stats.invalid_frames > 0);
}

#[test]
fn library_goal_survives_a_sigkill_of_the_daemon_byte_for_byte() {
    let world = World::new("library");
    let bus = Bus::new(&world);
    let mut daemon = world.spawn_daemon("");
    wait_daemon_up(&bus, &daemon);
    let view = rendered_view(sim_start_pose());
    let goal_path = world.dir.join("goal.json");
    std::fs::write(&goal_path, goal_file_json(&view)).unwrap();
    let add = world.viservo(&[
        "library",
        "add",
        "keep",
        "--file",
        goal_path.to_str().unwrap(),
    ]);
    assert_eq!(
        add.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&add.stderr)
    );
    let before = world.dir.join("before.bin");
    let show = world.viservo(&[
        "library",
        "show",
        "keep",
        "--bytes",
        before.to_str().unwrap(),
    ]);
    assert_eq!(
        show.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&show.stderr)
    );

    daemon.kill9();
    let daemon2 = world.spawn_daemon("");
    wait_daemon_up(&bus, &daemon2);
    let list = world.viservo(&["library", "list"]);
    assert!(String::from_utf8_lossy(&list.stdout)
        .lines()
        .any(|l| l == "keep"));
    let after = world.dir.join("after.bin");
    let show = world.viservo(&[
        "library",
        "show",
        "keep",
        "--bytes",
        after.to_str().unwrap(),
    ]);
    assert_eq!(show.status.code(), Some(0));
    let (a, b) = (
        std::fs::read(&before).unwrap(),
        std::fs::read(&after).unwrap(),
    );
    assert_eq!(a.len(), std::mem::size_of::<GoalSpec>());
    assert_eq!(a, b, "the stored goal changed across the SIGKILL");
    let spec = GoalSpec::from_bytes(&b).unwrap();
    let sent: Vec<FeaturePoint> = view
        .points()
        .iter()
        .copied()
        .filter(|p| p.is_valid())
        .collect();
    assert_eq!(spec.goal.points(), &sent[..]);
    // Remove works and a second show is NotFound.
    assert_eq!(
        world.viservo(&["library", "remove", "keep"]).status.code(),
        Some(0)
    );
    assert_eq!(
        world.viservo(&["library", "show", "keep"]).status.code(),
        Some(3)
    );
}

#[test]
fn clients_exit_2_when_nothing_runs() {
    let world = World::new("nothing");
    for args in [
        &["status"][..],
        &["stop"],
        &["goal", "--teach"],
        &["library", "list"],
    ] {
        let out = world.viservo(args);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        assert!(
            String::from_utf8_lossy(&out.stderr).contains("not running"),
            "{args:?}"
        );
    }
}

/// Client apps open the screw board at any moment, also while a daemon is being replaced: its
/// SIGKILLed predecessor's node is still registered, and the successor (and every client,
/// `client/src/ipc.rs`) cleans dead nodes, which can remove the board while it is being
/// opened. With no sim and no long-lived reader holding the board, the daemon is its only
/// owner, so each takeover goes through that removal. A thread opens the board afresh in a
/// loop the whole time (node, dead-node clean-up, board, reader, one read, as a client does);
/// every open must succeed, and after each takeover a freshly opened board must show the new
/// daemon's screws (one board, not a client's orphan next to the daemon's).
#[test]
fn clients_opening_the_screw_board_across_daemon_takeovers_always_get_the_live_board() {
    use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
    use std::sync::{Arc, Mutex};
    const TAKEOVERS: usize = 6;
    let world = World::new("reopen");
    let bus = Bus::new(&world);
    let stop = Arc::new(AtomicBool::new(false));
    let opened = Arc::new(AtomicUsize::new(0));
    let errors = Arc::new(Mutex::new(Vec::<String>::new()));
    let churn = {
        let (stop, opened, errors) = (stop.clone(), opened.clone(), errors.clone());
        let names = bus.names.clone();
        std::thread::spawn(move || {
            while !stop.load(Ordering::Relaxed) {
                let node = iceoryx2::prelude::NodeBuilder::new()
                    .name(&names.node("client").as_str().try_into().expect("node name"))
                    .signal_handling_mode(iceoryx2::prelude::SignalHandlingMode::Disabled)
                    .create::<iceoryx2::prelude::ipc::Service>()
                    .expect("client node");
                node.try_cleanup_dead_nodes();
                let opened_board = services::screw_board(&node, &names)
                    .and_then(|board| viservo_protocol::ScrewReader::new(&board));
                match opened_board {
                    Ok(mut reader) => {
                        let _ = reader.latest();
                        opened.fetch_add(1, Ordering::Relaxed);
                    }
                    Err(e) => errors.lock().expect("errors").push(e.to_string()),
                }
            }
        })
    };
    let fresh_screw_after = |after_ns: u64| {
        wait_for(Duration::from_secs(20), || {
            let board = services::screw_board(&bus.node, &bus.names).ok()?;
            let mut reader = viservo_protocol::ScrewReader::new(&board).ok()?;
            reader.latest().filter(|(_, s)| s.publish_ns > after_ns)
        })
    };
    for round in 0..=TAKEOVERS {
        let mut daemon = world.spawn_daemon("");
        wait_daemon_up(&bus, &daemon);
        assert!(
            fresh_screw_after(daemon.started_ns).is_some(),
            "round {round}: a freshly opened board shows no screw of the new daemon; log:\n{}",
            daemon.log_text()
        );
        daemon.kill9();
    }
    stop.store(true, Ordering::Relaxed);
    churn.join().expect("the client thread");
    let errors = errors.lock().expect("errors");
    let opened = opened.load(Ordering::Relaxed);
    eprintln!("{opened} board opens across {TAKEOVERS} takeovers");
    assert!(
        errors.is_empty(),
        "{} of {} opens failed, first: {:?}",
        errors.len(),
        errors.len() + opened,
        errors.first()
    );
    assert!(
        opened > TAKEOVERS,
        "the client thread barely ran: {opened} opens"
    );
}
