//! The `viservo-sim` process on its own: frames, control requests, the watchdog, signals.
//! The test plays the daemon's part by publishing screws itself.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use iceoryx2::node::Node;
use iceoryx2::prelude::*;
use viservo_protocol::services;
use viservo_protocol::{
    monotonic_ns, PoseWire, ScrewStatus, ScrewWriter, ServiceNames, SimControlRequest,
    SimControlResponse, SimOp, SimTruePose, VelocityScrew,
};

struct Sim {
    child: Child,
    names: ServiceNames,
    node: Node<ipc::Service>,
}

impl Drop for Sim {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn scratch(test: &str) -> PathBuf {
    let d =
        Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("sim-{test}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Starts the sim with config/sim.toml, a unique prefix and modest rates (250 Hz camera,
/// 500 Hz integration), then the tables of `extra` (TOML) merged over it key by key.
fn start(test: &str, extra: &str) -> Sim {
    let prefix = format!("simtest-{test}-{}", std::process::id());
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/sim.toml");
    let mut base: toml::Table = std::fs::read_to_string(path).unwrap().parse().unwrap();
    let rates: toml::Table = "camera_hz = 250.0\nintegration_hz = 500.0".parse().unwrap();
    base.insert("rates".into(), rates.into());
    for (k, v) in extra.parse::<toml::Table>().unwrap() {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(a)), toml::Value::Table(b)) => a.extend(b),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
    let cfg = scratch(test).join("sim.toml");
    std::fs::write(&cfg, toml::to_string(&base).unwrap()).unwrap();
    let child = Command::new(env!("CARGO_BIN_EXE_viservo-sim"))
        .args([
            "--config".as_ref(),
            cfg.as_os_str(),
            "--prefix".as_ref(),
            prefix.as_ref(),
        ])
        .env("IOX2_LOG_LEVEL", "error")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    set_log_level_from_env_or(LogLevel::Error);
    let names = ServiceNames::new(&prefix).unwrap();
    let node = NodeBuilder::new()
        .name(&names.node("simtest").as_str().try_into().unwrap())
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .unwrap();
    let sim = Sim { child, names, node };
    // Ready when it answers a control request.
    let deadline = Instant::now() + Duration::from_secs(20);
    while request(
        &sim,
        SimControlRequest::new(SimOp::GetPose, PoseWire::default()),
    )
    .is_none()
    {
        assert!(Instant::now() < deadline, "the sim did not come up");
        std::thread::sleep(Duration::from_millis(50));
    }
    sim
}

fn request(sim: &Sim, req: SimControlRequest) -> Option<SimControlResponse> {
    let svc = services::sim_control_client_side(&sim.node, &sim.names).ok()?;
    let client = svc.client_builder().create().ok()?;
    let pending = client.send_copy(req).ok()?;
    let deadline = Instant::now() + Duration::from_secs(5);
    while Instant::now() < deadline {
        if let Ok(Some(r)) = pending.receive() {
            return Some(*r);
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    None
}

fn latest_pose(sim: &Sim, after_ns: u64) -> SimTruePose {
    let svc = services::sim_pose(&sim.node, &sim.names).unwrap();
    let sub = svc.subscriber_builder().create().unwrap();
    let deadline = Instant::now() + Duration::from_secs(5);
    loop {
        let mut latest = None;
        while let Some(s) = sub.receive().unwrap() {
            if s.stamp_ns > after_ns {
                latest = Some(*s);
            }
        }
        if let Some(p) = latest {
            return p;
        }
        assert!(Instant::now() < deadline, "no true pose published");
        std::thread::sleep(Duration::from_millis(2));
    }
}

#[test]
fn frames_carry_ids_monotonic_stamps_and_increasing_sequences() {
    let sim = start("frames", "");
    let svc = services::frames(&sim.node, &sim.names).unwrap();
    let sub = svc.subscriber_builder().create().unwrap();
    let mut frames = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(10);
    while frames.len() < 20 && Instant::now() < deadline {
        while let Some(f) = sub.receive().unwrap() {
            frames.push(*f);
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    assert!(frames.len() >= 20, "only {} frames", frames.len());
    let now = monotonic_ns();
    for w in frames.windows(2) {
        assert!(w[1].sequence > w[0].sequence);
        assert!(w[1].capture_ns > w[0].capture_ns);
    }
    for f in &frames {
        assert!(f.capture_ns <= f.publish_ns && f.publish_ns <= now);
        assert_eq!(f.n_points, 12);
        let ids: Vec<u32> = f.points().iter().map(|p| p.id).collect();
        assert_eq!(ids, (0..12).collect::<Vec<u32>>());
        assert!(
            f.points().iter().all(|p| p.is_valid()),
            "the start view shows every point"
        );
    }
}

#[test]
fn render_at_pose_does_not_move_set_pose_teleports_and_bad_requests_are_refused() {
    let sim = start("control", "");
    let before = request(
        &sim,
        SimControlRequest::new(SimOp::GetPose, PoseWire::default()),
    )
    .unwrap();
    let other = PoseWire {
        translation: [0.05, -0.02, 0.7],
        theta_u: [0.1, -0.2, 0.3],
    };
    let r = request(&sim, SimControlRequest::new(SimOp::RenderAtPose, other)).unwrap();
    assert_eq!((r.ok, r.n_frames), (1, 1));
    assert_eq!(r.pose, before.pose, "rendering must not move the robot");
    // The rendered view is the library's noise-free render at `other` (same camera, target).
    let cfg = viservo_sim::SimConfig::load(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/sim.toml"),
    )
    .unwrap();
    let camera = viservo_sim::render::Camera::from_config(&cfg).unwrap();
    let expected = camera.render(&viservo_sim::wire::pose_from_wire(&other).unwrap(), None);
    assert_eq!(r.frames[0].n_points as usize, expected.len);
    for (a, b) in r.frames[0].points().iter().zip(expected.points()) {
        assert_eq!(a.id, b.id);
        assert!(a.is_valid() == b.valid && (a.u - b.u).abs() < 1e-9 && (a.v - b.v).abs() < 1e-9);
    }

    let set = request(&sim, SimControlRequest::new(SimOp::SetPose, other)).unwrap();
    assert_eq!(set.ok, 1);
    let now = request(
        &sim,
        SimControlRequest::new(SimOp::GetPose, PoseWire::default()),
    )
    .unwrap();
    for i in 0..3 {
        assert!((now.pose.translation[i] - other.translation[i]).abs() < 1e-12);
        assert!((now.pose.theta_u[i] - other.theta_u[i]).abs() < 1e-9);
    }
    // The view at the current pose equals the view rendered at that pose earlier.
    let here = request(
        &sim,
        SimControlRequest::new(SimOp::RenderCurrent, PoseWire::default()),
    )
    .unwrap();
    for (a, b) in here.frames[0].points().iter().zip(r.frames[0].points()) {
        assert!((a.u - b.u).abs() < 1e-6 && (a.v - b.v).abs() < 1e-6);
    }

    let nan = PoseWire {
        translation: [f64::NAN, 0.0, 0.5],
        theta_u: [0.0; 3],
    };
    let refused = request(&sim, SimControlRequest::new(SimOp::SetPose, nan)).unwrap();
    assert_eq!(refused.ok, 0);
    assert!(
        refused.reason().contains("not finite"),
        "{}",
        refused.reason()
    );
    let mut unknown = SimControlRequest::new(SimOp::GetPose, PoseWire::default());
    unknown.op = 99;
    let refused = request(&sim, unknown).unwrap();
    assert!(refused.ok == 0 && refused.reason().contains("unknown"));
    let mut old = SimControlRequest::new(SimOp::GetPose, PoseWire::default());
    old.version = 0;
    assert_eq!(request(&sim, old).unwrap().ok, 0);
}

#[test]
fn robot_follows_screws_and_the_watchdog_stops_it_when_they_stop() {
    let sim = start("watchdog", "");
    let publisher =
        ScrewWriter::new(&services::screw_board(&sim.node, &sim.names).unwrap()).unwrap();
    let start_pose = latest_pose(&sim, 0);
    // 0.1 m/s towards the target until the robot has moved 3 cm (0.3 s of screws applied).
    // Not a fixed half second: this test or the sim can be held back longer than the 50 ms
    // watchdog while the other tests load the 2 cores, and that motion is rightly lost.
    let mut s = VelocityScrew::zero(ScrewStatus::Ok);
    s.screw = [0.0, 0.0, 0.1, 0.0, 0.0, 0.0];
    let start_z = start_pose.pose.translation[2];
    let t0 = Instant::now();
    let mut dz = 0.0;
    while dz < 0.03 && t0.elapsed() < Duration::from_secs(10) {
        for _ in 0..10 {
            // Each screw is new: the next sequence, a fresh stamp.
            s.sequence += 1;
            s.publish_ns = monotonic_ns();
            publisher.publish(s).unwrap();
            std::thread::sleep(Duration::from_millis(4));
        }
        dz = start_z - latest_pose(&sim, 0).pose.translation[2];
    }
    assert!(dz >= 0.03, "moved {dz} m in 10 s at 0.1 m/s");
    // The fresh screw is applied, read at the sim's first tick after a publish. A tick that
    // comes later than the 50 ms watchdog after the last screw applies zero (this 2-core VM
    // can hold the sim back that long while the other tests run: CI of 39257e7), so such a
    // tick is retried with a new screw, up to 20 times; a sim that ignores screws fails all.
    let mut applied = None;
    for _ in 0..20 {
        s.sequence += 1;
        s.publish_ns = monotonic_ns();
        publisher.publish(s).unwrap();
        let pose = latest_pose(&sim, s.publish_ns);
        if pose.applied_screw[2] == 0.1 {
            applied = Some(pose);
            break;
        }
    }
    let moving = applied.expect("the fresh screw is applied");
    // Never faster than commanded (a tick's step is capped at 50 ms of motion).
    let dz = start_z - moving.pose.translation[2];
    let bound = 0.1 * t0.elapsed().as_secs_f64() + 0.01;
    assert!(
        dz < bound,
        "moved {dz} m, more than 0.1 m/s allows ({bound} m)"
    );
    // No more screws: after the 50 ms watchdog the robot stands still.
    std::thread::sleep(Duration::from_millis(300));
    let a = latest_pose(&sim, monotonic_ns());
    std::thread::sleep(Duration::from_millis(200));
    let b = latest_pose(&sim, monotonic_ns());
    assert_eq!(a.pose, b.pose, "the robot kept moving without screws");
    assert_eq!(b.applied_screw, [0.0; 6]);
    // A NaN screw is refused and stops the robot at once.
    s.screw = [f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0];
    s.sequence += 1;
    s.publish_ns = monotonic_ns();
    publisher.publish(s).unwrap();
    std::thread::sleep(Duration::from_millis(100));
    let c = latest_pose(&sim, monotonic_ns());
    assert_eq!(c.pose, b.pose);
    assert!(c.pose.translation.iter().all(|v| v.is_finite()));
}

#[test]
fn sigterm_and_sigint_exit_zero() {
    for sig in [libc::SIGTERM, libc::SIGINT] {
        let mut sim = start(if sig == libc::SIGTERM { "term" } else { "int" }, "");
        // SAFETY: kill(2) on our own child.
        unsafe { libc::kill(sim.child.id() as libc::pid_t, sig) };
        let deadline = Instant::now() + Duration::from_secs(10);
        let status = loop {
            if let Some(s) = sim.child.try_wait().unwrap() {
                break s;
            }
            assert!(Instant::now() < deadline, "the sim ignored signal {sig}");
            std::thread::sleep(Duration::from_millis(10));
        };
        assert_eq!(status.code(), Some(0), "signal {sig}");
    }
}

#[test]
fn invalid_config_exits_2_naming_the_field() {
    let dir = scratch("badcfg");
    let base =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/sim.toml"))
            .unwrap();
    let cfg = dir.join("bad.toml");
    std::fs::write(&cfg, base.replace("timeout_ms = 50.0", "timeout_ms = -5.0")).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_viservo-sim"))
        .args(["--check-config", "--config"])
        .arg(&cfg)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("watchdog.timeout_ms"));
    let ok = Command::new(env!("CARGO_BIN_EXE_viservo-sim"))
        .args(["--check-config", "--config"])
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/sim.toml"))
        .output()
        .unwrap();
    assert_eq!(ok.status.code(), Some(0));
}

#[test]
fn stereo_rig_publishes_both_cameras_at_the_same_instant() {
    let sim = start(
        "stereo",
        "[stereo]\nc0_m_c1 = { t = [0.1, 0.0, 0.0], theta_u = [0.0, 0.0, 0.0] }\n",
    );
    let svc = services::frames(&sim.node, &sim.names).unwrap();
    let sub = svc.subscriber_builder().create().unwrap();
    let mut frames = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(10);
    while frames.len() < 40 && Instant::now() < deadline {
        while let Some(f) = sub.receive().unwrap() {
            frames.push(*f);
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let right: Vec<_> = frames.iter().filter(|f| f.camera_id == 1).collect();
    assert!(right.len() >= 10, "{} camera-1 frames", right.len());
    for r in &right {
        // Its camera-0 twin has the same sequence and capture instant.
        if let Some(l) = frames
            .iter()
            .find(|f| f.camera_id == 0 && f.sequence == r.sequence)
        {
            assert_eq!(l.capture_ns, r.capture_ns);
            // A 10 cm baseline along x: every point appears further left in camera 1.
            for (a, b) in l.points().iter().zip(r.points()) {
                assert!(b.u < a.u && (b.v - a.v).abs() < 1.0);
            }
        }
    }
    let r = request(
        &sim,
        SimControlRequest::new(SimOp::RenderCurrent, PoseWire::default()),
    )
    .unwrap();
    assert_eq!(r.n_frames, 2);
    assert_eq!((r.frames[0].camera_id, r.frames[1].camera_id), (0, 1));
}

#[test]
fn true_pose_is_recorded_to_mcap_when_enabled() {
    let dir = scratch("telemetry").join("rec");
    let _ = std::fs::remove_dir_all(&dir);
    let mut sim = start(
        "telemetry",
        &format!(
            "[telemetry]\nenabled = true\ndir = {:?}\n",
            dir.display().to_string()
        ),
    );
    std::thread::sleep(Duration::from_millis(500));
    // SAFETY: kill(2) on our own child.
    unsafe { libc::kill(sim.child.id() as libc::pid_t, libc::SIGTERM) };
    let deadline = Instant::now() + Duration::from_secs(10);
    while sim.child.try_wait().unwrap().is_none() {
        assert!(Instant::now() < deadline, "the sim ignored SIGTERM");
        std::thread::sleep(Duration::from_millis(10));
    }
    let files = viservo_telemetry::recording_files(std::slice::from_ref(&dir)).unwrap();
    assert!(!files.is_empty(), "no recording in {}", dir.display());
    let rec = viservo_telemetry::read_path(&dir).unwrap();
    // ~0.5 s at 100 Hz.
    assert!(rec.sim_poses.len() >= 10, "{} poses", rec.sim_poses.len());
    let p = rec.sim_poses.last().unwrap();
    assert_eq!(
        p.translation,
        [0.0, 0.0, 0.5],
        "the sim stood still at its start pose"
    );
}
