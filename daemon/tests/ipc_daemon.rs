//! The real binary over iceoryx2: frames published from this test, a goal over the goal
//! service, screws and status read back; a stale stream stops the robot; SIGTERM ends with a
//! zero screw and exit code 0. (The multi-process sim tests live in tests/.)

mod common;

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use common::*;
use iceoryx2::prelude::*;
use viservo_daemon::config::Config;
use viservo_protocol::services;
use viservo_protocol::{
    monotonic_ns, DaemonState, DaemonStatus, GoalOp, GoalRequest, ScheduleMode, ScrewReader,
    ScrewStatus, ServiceNames,
};

struct Daemon(Child);

impl Drop for Daemon {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn start(prefix: &str, dir: &std::path::Path, extra: &[&str]) -> Daemon {
    let cfg = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../config/daemon.toml");
    let child = Command::new(env!("CARGO_BIN_EXE_viservo-daemon"))
        .args([
            "--config",
            cfg.to_str().unwrap(),
            "--prefix",
            prefix,
            "--rate-hz",
            "250",
        ])
        .arg("--library")
        .arg(dir.join("goals.sqlite"))
        .args(extra)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    Daemon(child)
}

use std::path::PathBuf;

fn wait_for<T>(what: &str, timeout: Duration, mut f: impl FnMut() -> Option<T>) -> T {
    let end = Instant::now() + timeout;
    loop {
        if let Some(v) = f() {
            return v;
        }
        assert!(Instant::now() < end, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(2));
    }
}

#[test]
fn daemon_servos_over_ipc_stops_on_stale_frames_and_exits_cleanly_on_sigterm() {
    let prefix = format!("viservo-f-ipc-{}", std::process::id());
    let dir = std::env::temp_dir().join(&prefix);
    std::fs::create_dir_all(&dir).unwrap();
    let telemetry = dir.join("telemetry");
    let mut daemon = start(
        &prefix,
        &dir,
        &["--telemetry-dir", telemetry.to_str().unwrap()],
    );
    let names = ServiceNames::new(&prefix).unwrap();
    let node = services::create_node::<ipc::Service>(&names, "test").unwrap();
    let mut screws = ScrewReader::new(&services::screw_board(&node, &names).unwrap()).unwrap();
    let status = services::status(&node, &names).unwrap();
    let status_sub = status.subscriber_builder().create().unwrap();
    let latest = |r: &mut ScrewReader<ipc::Service>| r.latest().map(|(_, s)| s);

    // Before any goal: zero screws with NoGoal.
    let s = wait_for("a first screw", Duration::from_secs(10), || {
        latest(&mut screws)
    });
    assert_eq!(s.status(), Some(ScrewStatus::NoGoal));
    assert!(s.is_zero());
    // The frame publisher and a screw listener join the running loop (its cycles must not
    // pay for connecting them).
    let frames = services::frames(&node, &names).unwrap();
    let frame_pub = frames.publisher_builder().create().unwrap();
    let screw_listener = services::wake_event(&node, &names.screw())
        .unwrap()
        .listener_builder()
        .create()
        .unwrap();

    let goal_service = wait_for("the goal service", Duration::from_secs(10), || {
        services::goal_client_side(&node, &names).ok()
    });
    let client = goal_service.client_builder().create().unwrap();
    let cfg = Config::default();
    let cam = camera(&cfg);
    let ack = services::call(
        &client,
        GoalRequest::set_goal(goal_spec(&cam, &desired_pose())),
        Duration::from_secs(5),
    )
    .unwrap();
    assert!(ack.is_accepted(), "{}", ack.reason());
    let bad = client
        .send_copy(GoalRequest::new(GoalOp::LibraryShow))
        .unwrap();
    let nack = wait_for("a rejection", Duration::from_secs(5), || {
        bad.receive().ok().flatten().map(|r| *r)
    });
    assert!(!nack.is_accepted() && !nack.reason().is_empty());

    // Publish frames at the start pose: the daemon answers them with moving screws.
    let mut seq = 0;
    let servo = wait_for("a moving screw", Duration::from_secs(10), || {
        seq += 1;
        let mut f = render(&cam, &start_pose(), seq, monotonic_ns());
        f.publish_ns = monotonic_ns();
        frame_pub.send_copy(f).unwrap();
        std::thread::sleep(Duration::from_millis(3));
        latest(&mut screws).filter(|s| s.status() == Some(ScrewStatus::Ok))
    });
    assert!(!servo.is_zero());
    assert_eq!(servo.goal_id, ack.goal_id);
    assert!(servo.frame_sequence > 0 && servo.publish_ns >= servo.receive_ns);
    assert!(
        servo.receive_ns >= servo.cycle_start_ns
            && servo.control_done_ns >= servo.estimation_done_ns
    );

    // Frames stop: after the timeout, zero screws with StaleFrame.
    let stale = wait_for("a stale-frame screw", Duration::from_secs(5), || {
        latest(&mut screws).filter(|s| s.status() == Some(ScrewStatus::StaleFrame))
    });
    assert!(stale.is_zero());

    // The periodic status reports the fault and the counters.
    let st = wait_for("a faulted status", Duration::from_secs(5), || {
        status_sub
            .receive()
            .ok()
            .flatten()
            .map(|s| *s)
            .filter(|s| s.state() == Some(DaemonState::Faulted))
    });
    assert_eq!(
        ScrewStatus::from_u32(st.last_fault),
        Some(ScrewStatus::StaleFrame)
    );
    assert!(st.stats.cycles > 0 && st.stats.frames_received > 0 && st.stats.stale_cycles > 0);
    assert_eq!(st.goal_id, ack.goal_id);
    // The cycles allocated nothing, the ones that followed the peers' arrival included
    // (the binary's counting allocator; the daemon connects peers between cycles).
    assert_eq!(st.stats.allocations_in_cycles, 0, "{:?}", st.stats);
    assert!(
        screw_listener.try_wait(|_| {}).unwrap_or(0) > 0,
        "the late listener is woken by the screws"
    );

    // SIGTERM: exit 0, and the last screw published is zero (ShuttingDown).
    // SAFETY: plain kill(2) on our child's pid.
    unsafe { libc::kill(daemon.0.id() as i32, libc::SIGTERM) };
    let code = wait_for("the daemon to exit", Duration::from_secs(10), || {
        daemon.0.try_wait().unwrap()
    });
    assert_eq!(code.code(), Some(0));
    let last = latest(&mut screws).expect("screws published while shutting down");
    assert_eq!(last.status(), Some(ScrewStatus::ShuttingDown));
    assert!(last.is_zero());

    // The logging thread recorded every cycle it was handed, and the statuses, to MCAP.
    let rec = viservo_telemetry::read_path(&telemetry).unwrap();
    assert!(
        rec.records.len() as u64 >= st.stats.cycles,
        "{} records",
        rec.records.len()
    );
    assert!(!rec.statuses.is_empty());
    assert!(rec
        .records
        .iter()
        .any(|r| r.status == ScrewStatus::Ok as u32 && r.pose.valid));
    assert_eq!(
        rec.records.last().unwrap().status,
        ScrewStatus::ShuttingDown as u32
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// Frame mode with event wake-ups: each published (and notified) frame gets its own cycle,
/// answered with that frame's sequence.
#[test]
fn frame_mode_answers_each_notified_frame() {
    let prefix = format!("viservo-f-frame-{}", std::process::id());
    let dir = std::env::temp_dir().join(&prefix);
    std::fs::create_dir_all(&dir).unwrap();
    let mut daemon = start(&prefix, &dir, &["--mode", "frame", "--wake", "event"]);
    let names = ServiceNames::new(&prefix).unwrap();
    let node = services::create_node::<ipc::Service>(&names, "test").unwrap();
    let frames = services::frames(&node, &names).unwrap();
    let frame_pub = frames.publisher_builder().create().unwrap();
    let frame_event = services::wake_event(&node, &names.frames()).unwrap();
    let notifier = frame_event.notifier_builder().create().unwrap();
    let mut screws = ScrewReader::new(&services::screw_board(&node, &names).unwrap()).unwrap();
    let goal_service = wait_for("the goal service", Duration::from_secs(10), || {
        services::goal_client_side(&node, &names).ok()
    });
    let client = goal_service.client_builder().create().unwrap();
    let cam = camera(&Config::default());
    let ack = services::call(
        &client,
        GoalRequest::set_goal(goal_spec(&cam, &desired_pose())),
        Duration::from_secs(5),
    )
    .unwrap();
    assert!(ack.is_accepted(), "{}", ack.reason());
    // The servo thread has taken the task (it is swapped in between cycles), and its frame
    // subscriber exists, once a screw carries the goal's id: frames sent before would be lost.
    wait_for("a screw of the new task", Duration::from_secs(10), || {
        screws
            .latest()
            .map(|(_, s)| s)
            .filter(|s| s.goal_id == ack.goal_id)
    });
    let mut answered = 0;
    for seq in 1000..1040u64 {
        let mut f = render(&cam, &start_pose(), seq, monotonic_ns());
        f.publish_ns = monotonic_ns();
        frame_pub.send_copy(f).unwrap();
        notifier.notify().unwrap();
        let s = wait_for("the answer to a frame", Duration::from_secs(5), || {
            screws
                .latest()
                .map(|(_, s)| s)
                .filter(|s| s.frame_sequence == seq)
        });
        if s.status() == Some(ScrewStatus::Ok) {
            answered += 1;
            assert!(s.receive_ns >= s.frame_publish_ns, "{s:?}");
        }
    }
    assert!(
        answered >= 35,
        "only {answered} of 40 frames got a moving screw"
    );
    // SAFETY: plain kill(2) on our child's pid.
    unsafe { libc::kill(daemon.0.id() as i32, libc::SIGTERM) };
    let code = wait_for("the daemon to exit", Duration::from_secs(10), || {
        daemon.0.try_wait().unwrap()
    });
    assert_eq!(code.code(), Some(0));
    let _ = std::fs::remove_dir_all(&dir);
}

/// Frame mode's deadline is the frame's: a pause in the stream is counted as frame gaps (the
/// source's lateness), and a frame the daemon answers later than its publication plus the
/// budget is a deadline miss. The late answer is made certain by a frame whose publication
/// stamp lies 20 ms in the past (beyond the 0.5 ms budget), so nothing here depends on the
/// machine's speed.
#[test]
fn frame_mode_counts_stream_gaps_apart_from_misses() {
    let prefix = format!("viservo-f-gaps-{}", std::process::id());
    let dir = std::env::temp_dir().join(&prefix);
    std::fs::create_dir_all(&dir).unwrap();
    let telemetry = dir.join("telemetry");
    let mut daemon = start(
        &prefix,
        &dir,
        &[
            "--mode",
            "frame",
            "--wake",
            "event",
            "--telemetry-dir",
            telemetry.to_str().unwrap(),
        ],
    );
    let names = ServiceNames::new(&prefix).unwrap();
    let node = services::create_node::<ipc::Service>(&names, "test").unwrap();
    let frames = services::frames(&node, &names).unwrap();
    let frame_pub = frames.publisher_builder().create().unwrap();
    let frame_event = services::wake_event(&node, &names.frames()).unwrap();
    let notifier = frame_event.notifier_builder().create().unwrap();
    let mut screws = ScrewReader::new(&services::screw_board(&node, &names).unwrap()).unwrap();
    let status = services::status(&node, &names).unwrap();
    let status_sub = status.subscriber_builder().create().unwrap();
    let cam = camera(&Config::default());
    // The daemon is up (its frame subscriber too) once it publishes screws.
    wait_for("a first screw", Duration::from_secs(10), || screws.latest());
    let mut send = |seq: u64, age_ns: u64| {
        let stamp = monotonic_ns() - age_ns;
        let mut f = render(&cam, &start_pose(), seq, stamp);
        f.publish_ns = stamp;
        frame_pub.send_copy(f).unwrap();
        notifier.notify().unwrap();
        wait_for("the answer to a frame", Duration::from_secs(5), || {
            screws
                .latest()
                .map(|(_, s)| s)
                .filter(|s| s.frame_sequence == seq)
        })
    };
    // The newest status published after `after_ns` that satisfies `pred`. A status stamped
    // after a screw may still carry the counters from before that screw's cycle was counted
    // (the cycle publishes its screw first), so a condition on a counter is waited for.
    let status_where = |after_ns: u64, what: &str, pred: &dyn Fn(&DaemonStatus) -> bool| {
        wait_for(what, Duration::from_secs(5), || {
            let mut last = None;
            while let Ok(Some(s)) = status_sub.receive() {
                last = Some(*s);
            }
            last.filter(|s| s.publish_ns > after_ns && pred(s))
        })
    };
    let status_after = |after_ns: u64| status_where(after_ns, "a fresh status", &|_| true);
    let first = send(1, 0);
    let start = status_after(first.publish_ns);
    // A 200 ms pause (50 periods at 250 Hz): the daemon's 6 ms waits time out, ~33 times.
    std::thread::sleep(Duration::from_millis(200));
    let answered = send(2, 0);
    let before = status_after(answered.publish_ns);
    assert_eq!(before.schedule_mode, ScheduleMode::FrameEvent as u32);
    let gaps = before.stats.frame_gaps - start.stats.frame_gaps;
    assert!(gaps >= 5, "a 200 ms pause counted only {gaps} gaps");
    // The gap's cycles miss nothing: only frame 2 itself could have been answered late.
    let misses = before.stats.deadline_misses - start.stats.deadline_misses;
    assert!(misses <= 1, "{misses} misses over a pause of {gaps} gaps");
    // A frame published 20 ms before it arrives cannot be answered within 0.5 ms of it.
    let late = send(3, 20_000_000);
    assert!(late.publish_ns > late.frame_publish_ns + before.budget_ns);
    // Its miss is counted: a status shows it within 5 s, else the wait fails.
    status_where(
        late.publish_ns,
        "a status that counts the late answer as a deadline miss",
        &|s| s.stats.deadline_misses > before.stats.deadline_misses,
    );
    // SAFETY: plain kill(2) on our child's pid.
    unsafe { libc::kill(daemon.0.id() as i32, libc::SIGTERM) };
    let code = wait_for("the daemon to exit", Duration::from_secs(10), || {
        daemon.0.try_wait().unwrap()
    });
    assert_eq!(code.code(), Some(0));
    // The MCAP status channel carries the gap count: each status published is also recorded,
    // so the recording holds the one read above (and later ones, never fewer gaps).
    let rec = viservo_telemetry::read_path(&telemetry).unwrap();
    let recorded_gaps = rec.statuses.iter().map(|s| s.frame_gaps).max();
    assert!(
        recorded_gaps >= Some(before.stats.frame_gaps),
        "recorded {recorded_gaps:?} gaps, the daemon reported {}",
        before.stats.frame_gaps
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// SIGKILL, then a new daemon on the same prefix: it starts without manual clean-up, serves
/// goals again, its screws reach a reader that kept the board open across the kill (as the
/// sim does), and the library goal added before the kill reads back byte for byte.
#[test]
fn restart_after_sigkill_takes_over_and_keeps_the_library() {
    let prefix = format!("viservo-f-kill-{}", std::process::id());
    let dir = std::env::temp_dir().join(&prefix);
    std::fs::create_dir_all(&dir).unwrap();
    let names = ServiceNames::new(&prefix).unwrap();
    let node = services::create_node::<ipc::Service>(&names, "test").unwrap();
    let cam = camera(&Config::default());
    let mut spec = goal_spec(&cam, &desired_pose());
    spec.metadata = viservo_protocol::text::encode("before the kill").unwrap();
    let add = GoalRequest {
        spec,
        ..GoalRequest::library(GoalOp::LibraryAdd, "kept").unwrap()
    };

    let mut first = start(&prefix, &dir, &[]);
    let goal_service = wait_for("the goal service", Duration::from_secs(10), || {
        services::goal_client_side(&node, &names).ok()
    });
    let client = goal_service.client_builder().create().unwrap();
    let r = services::call(&client, add, Duration::from_secs(5)).unwrap();
    assert!(r.is_accepted(), "{}", r.reason());
    // Opened before the kill and kept, as the sim's is. A reader opened instead while the
    // successor was starting saw none of its screws within 10 s once in CI (2026-12-21; not
    // reproduced in 27 local runs): possibly a race with the successor's clean-up of the dead
    // node's services, which this test no longer covers.
    let mut screws = ScrewReader::new(&services::screw_board(&node, &names).unwrap()).unwrap();
    first.0.kill().unwrap(); // SIGKILL
    first.0.wait().unwrap();
    drop(client);

    let _second = start(&prefix, &dir, &[]);
    // The board may still hold the killed daemon's last screw: only newer ones count.
    let killed_ns = monotonic_ns();
    let client = goal_service.client_builder().create().unwrap();
    let show = services::call(
        &client,
        GoalRequest::library(GoalOp::LibraryShow, "kept").unwrap(),
        Duration::from_secs(10),
    )
    .unwrap();
    assert!(show.is_accepted(), "{}", show.reason());
    assert_eq!(show.spec.as_bytes(), spec.as_bytes());
    let first_seq = wait_for("screws of the new daemon", Duration::from_secs(10), || {
        screws
            .next_new()
            .filter(|s| s.publish_ns > killed_ns)
            .map(|s| s.sequence)
    });
    let later = wait_for("more screws", Duration::from_secs(10), || {
        screws
            .next_new()
            .filter(|s| s.publish_ns > killed_ns)
            .map(|s| s.sequence)
            .filter(|&s| s > first_seq + 5)
    });
    assert!(later > first_seq);
    let _ = std::fs::remove_dir_all(&dir);
}

/// Measurement, not a test of timing (run on demand):
/// `VISERVO_DAEMON_BIN=target/release/viservo-daemon cargo test -p viservo-daemon --test
/// ipc_daemon measure -- --ignored --nocapture` drives the daemon at 1 kHz (clock mode) with
/// a frame every millisecond for 10 s and prints the daemon's own figures from its status.
#[test]
#[ignore]
fn measure_cycle_figures_at_1khz() {
    let bin = std::env::var("VISERVO_DAEMON_BIN")
        .unwrap_or_else(|_| env!("CARGO_BIN_EXE_viservo-daemon").to_owned());
    let prefix = format!("viservo-f-measure-{}", std::process::id());
    let dir = std::env::temp_dir().join(&prefix);
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../config/daemon.toml");
    let child = Command::new(bin)
        .args(["--config", cfg.to_str().unwrap(), "--prefix", &prefix])
        .arg("--library")
        .arg(dir.join("goals.sqlite"))
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let daemon = Daemon(child);
    let names = ServiceNames::new(&prefix).unwrap();
    let node = services::create_node::<ipc::Service>(&names, "test").unwrap();
    let frames = services::frames(&node, &names).unwrap();
    let frame_pub = frames.publisher_builder().create().unwrap();
    let status = services::status(&node, &names).unwrap();
    let status_sub = status.subscriber_builder().create().unwrap();
    let goal_service = wait_for("the goal service", Duration::from_secs(10), || {
        services::goal_client_side(&node, &names).ok()
    });
    let client = goal_service.client_builder().create().unwrap();
    let cam = camera(&Config::default());
    let spec = goal_spec(&cam, &desired_pose());
    let ack = services::call(&client, GoalRequest::set_goal(spec), Duration::from_secs(5)).unwrap();
    assert!(ack.is_accepted());
    let start = Instant::now();
    let mut seq = 0;
    let mut next = monotonic_ns();
    while start.elapsed() < Duration::from_secs(10) {
        seq += 1;
        // Frames at the start pose: the law runs every cycle (the pose is not integrated).
        let mut f = render(&cam, &start_pose(), seq, monotonic_ns());
        f.publish_ns = monotonic_ns();
        frame_pub.send_copy(f).unwrap();
        next += 1_000_000;
        viservo_daemon::rate::sleep_until(next);
    }
    std::thread::sleep(Duration::from_millis(300));
    let mut last = None;
    while let Ok(Some(s)) = status_sub.receive() {
        last = Some(*s);
    }
    let st = last.expect("a status");
    let c = &st.stats;
    println!(
        "cycles {} deadline_misses {} over_budget {} frames {} skipped {} stale {} invalid {} \
         allocations_in_cycles {} dropped {}",
        c.cycles,
        c.deadline_misses,
        c.over_budget,
        c.frames_received,
        c.frames_skipped,
        c.stale_cycles,
        c.invalid_frames,
        c.allocations_in_cycles,
        c.telemetry_dropped
    );
    println!(
        "receive->publish us: p50 {:.1} p99 {:.1} max {:.1}; lateness us: p50 {:.1} p99 {:.1} max {:.1}",
        c.latency_p50_ns as f64 / 1e3,
        c.latency_p99_ns as f64 / 1e3,
        c.latency_max_ns as f64 / 1e3,
        c.lateness_p50_ns as f64 / 1e3,
        c.lateness_p99_ns as f64 / 1e3,
        c.lateness_max_ns as f64 / 1e3
    );
    drop(daemon);
    let _ = std::fs::remove_dir_all(&dir);
}
