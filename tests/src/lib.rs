//! Harness of the end-to-end tests in `tests/tests/`: starts the real `viservo-daemon`,
//! `viservo-sim` and `viservo` binaries as child processes, each test under its own service
//! prefix and scratch directory so tests run in parallel without colliding.
//!
//! Binaries are taken from the target directory of this test executable
//! (`target/<profile>/deps/<test>` -> `target/<profile>/`), after one `cargo build` of the
//! three packages for the same profile (a no-op when they are up to date).

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Output, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

use iceoryx2::node::Node;
use iceoryx2::prelude::*;
use viservo_protocol::{
    services, DaemonStatus, ScrewReader, ServiceNames, SimTruePose, VelocityScrew,
};

/// The workspace root (this crate lives in `<root>/tests`).
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ has a parent")
        .to_path_buf()
}

/// `target/<profile>/`: the parent of the `deps/` directory holding this test executable.
pub fn bin_dir() -> PathBuf {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let exe = std::env::current_exe().expect("current_exe");
        let dir = exe
            .parent()
            .and_then(Path::parent)
            .expect("target/<profile>/deps")
            .to_path_buf();
        // Cargo builds no binaries of other packages for these tests: build (or confirm
        // up to date) the three processes once per test executable, for the same profile and
        // target directory. VISERVO_E2E_NO_BUILD=1 skips this and uses what is there.
        if std::env::var_os("VISERVO_E2E_NO_BUILD").is_none() {
            let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
            let mut cmd = Command::new(cargo);
            cmd.current_dir(workspace_root())
                .args([
                    "build",
                    "--quiet",
                    "-p",
                    "viservo-sim",
                    "-p",
                    "viservo-daemon",
                    "-p",
                    "viservo-client",
                ])
                .env("CARGO_TARGET_DIR", dir.parent().expect("target dir"));
            if dir.file_name().is_some_and(|n| n == "release") {
                cmd.arg("--release");
            }
            let status = cmd.status().expect("running cargo build for the binaries");
            assert!(status.success(), "cargo build of the binaries failed");
        }
        for n in ["viservo-sim", "viservo-daemon", "viservo"] {
            assert!(
                dir.join(n).is_file(),
                "{n} is missing from {}",
                dir.display()
            );
        }
        dir
    })
    .clone()
}

/// One test's world: a unique prefix and a scratch directory under the target directory.
pub struct World {
    pub prefix: String,
    pub dir: PathBuf,
}

impl World {
    pub fn new(test: &str) -> Self {
        static COUNTER: AtomicU32 = AtomicU32::new(0);
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let prefix = format!("e2e-{test}-{}-{n}", std::process::id());
        let dir = bin_dir().join("e2e").join(&prefix);
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("creating the scratch directory");
        Self { prefix, dir }
    }

    /// Writes the sim's config: config/sim.toml with this world's prefix, then `overrides`
    /// (TOML text, merged table by table).
    pub fn sim_config(&self, overrides: &str) -> PathBuf {
        let mut t = read_toml(&workspace_root().join("config/sim.toml"));
        t.insert("service_prefix".into(), self.prefix.clone().into());
        merge(
            &mut t,
            overrides
                .parse::<toml::Table>()
                .expect("sim overrides are TOML"),
        );
        let path = self.dir.join("sim.toml");
        std::fs::write(&path, toml::to_string(&t).expect("toml")).expect("writing sim.toml");
        path
    }

    /// Writes the daemon's config: config/daemon.toml with this world's prefix, the sim's
    /// camera, a library and telemetry in the scratch directory, a modest 250 Hz rate (two
    /// cores shared by parallel tests), then `overrides`.
    pub fn daemon_config(&self, overrides: &str) -> PathBuf {
        let base = workspace_root().join("config/daemon.toml");
        let mut t = if base.is_file() {
            read_toml(&base)
        } else {
            toml::Table::new()
        };
        let sim = read_toml(&workspace_root().join("config/sim.toml"));
        let cam = sim["camera"].as_table().expect("[camera]").clone();
        let mut defaults = toml::Table::new();
        let mut c = toml::Table::new();
        for k in ["fx", "fy", "cx", "cy", "skew"] {
            if let Some(v) = cam.get(k) {
                c.insert(k.into(), v.clone());
            }
        }
        defaults.insert("camera".into(), c.into());
        let text = format!(
            "[service]\nprefix = {:?}\n[library]\npath = {:?}\n[telemetry]\ndir = {:?}\n[schedule]\nrate_hz = 250.0\n",
            self.prefix,
            self.dir.join("goals.sqlite").display().to_string(),
            self.dir.join("telemetry").display().to_string(),
        );
        merge(&mut defaults, text.parse::<toml::Table>().expect("toml"));
        merge(&mut t, defaults);
        merge(
            &mut t,
            overrides
                .parse::<toml::Table>()
                .expect("daemon overrides are TOML"),
        );
        let path = self.dir.join("daemon.toml");
        std::fs::write(&path, toml::to_string(&t).expect("toml")).expect("writing daemon.toml");
        path
    }

    /// Starts `viservo-sim` with [`World::sim_config`].
    pub fn spawn_sim(&self, overrides: &str) -> Proc {
        let cfg = self.sim_config(overrides);
        Proc::spawn(
            "viservo-sim",
            &["--config".as_ref(), cfg.as_os_str()],
            &self.dir,
        )
    }

    /// Starts `viservo-daemon` with [`World::daemon_config`].
    pub fn spawn_daemon(&self, overrides: &str) -> Proc {
        let cfg = self.daemon_config(overrides);
        Proc::spawn(
            "viservo-daemon",
            &["--config".as_ref(), cfg.as_os_str()],
            &self.dir,
        )
    }

    /// Runs `viservo ARGS --prefix <prefix>` to completion.
    pub fn viservo(&self, args: &[&str]) -> Output {
        let mut all: Vec<&str> = args.to_vec();
        all.extend(["--prefix", &self.prefix]);
        Command::new(bin_dir().join("viservo"))
            .args(&all)
            .current_dir(&self.dir)
            .env("IOX2_LOG_LEVEL", "error")
            .output()
            .expect("running viservo")
    }

    /// Runs `viservo demo --json` at 250 Hz with the repository's configs and `extra` flags,
    /// asserts it exited 0 with a converged summary, and returns that summary.
    pub fn demo_json(&self, extra: &[&str]) -> serde_json::Value {
        self.demo_json_with_sim("config/sim.toml", extra)
    }

    /// [`World::demo_json`] with another sim configuration (a path under the workspace root,
    /// e.g. "config/sim-stereo.toml").
    pub fn demo_json_with_sim(&self, sim_config: &str, extra: &[&str]) -> serde_json::Value {
        let root = workspace_root();
        let out = self.dir.join("out");
        let sim_cfg = root.join(sim_config);
        let mut args = vec![
            "demo".to_string(),
            "--json".into(),
            "--rate".into(),
            "250".into(),
        ];
        args.extend(["--out".into(), out.display().to_string()]);
        args.extend(["--sim-config".into(), sim_cfg.display().to_string()]);
        let daemon_base = root.join("config/daemon.toml");
        if daemon_base.is_file() {
            args.extend(["--daemon-config".into(), daemon_base.display().to_string()]);
        }
        args.extend(extra.iter().map(|s| s.to_string()));
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        // `viservo demo` picks its own unique prefix; World's --prefix is appended and used.
        let output = self.viservo(&args);
        let stdout = String::from_utf8_lossy(&output.stdout);
        let stderr = String::from_utf8_lossy(&output.stderr);
        // --json: stdout is the summary, one JSON object and nothing else.
        let s: serde_json::Value = serde_json::from_str(stdout.trim())
            .unwrap_or_else(|e| panic!("{e}: stdout:\n{stdout}\nstderr:\n{stderr}"));
        assert_eq!(output.status.code(), Some(0), "{stdout}\n{stderr}");
        assert_eq!(s["converged"], true, "{stdout}");
        for key in ["final_error_px", "true_final_error_px"] {
            let e = s[key].as_f64().unwrap();
            assert!(e < 0.5, "{key} = {e}");
        }
        s
    }
}

fn read_toml(path: &Path) -> toml::Table {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    text.parse()
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Deep merge: tables merge key by key, other values are replaced.
pub fn merge(into: &mut toml::Table, from: toml::Table) {
    for (k, v) in from {
        match (into.get_mut(&k), v) {
            (Some(toml::Value::Table(a)), toml::Value::Table(b)) => merge(a, b),
            (_, v) => {
                into.insert(k, v);
            }
        }
    }
}

/// A child process; killed (SIGKILL) when dropped if still running.
pub struct Proc {
    pub name: String,
    pub child: Child,
    pub log: PathBuf,
    /// CLOCK_MONOTONIC ns just before the spawn.
    pub started_ns: u64,
}

impl Proc {
    pub fn spawn(bin: &str, args: &[&std::ffi::OsStr], dir: &Path) -> Proc {
        static N: AtomicU32 = AtomicU32::new(0);
        let log = dir.join(format!("{bin}-{}.log", N.fetch_add(1, Ordering::Relaxed)));
        let file = std::fs::File::create(&log).expect("creating a log");
        let started_ns = viservo_protocol::monotonic_ns();
        let child = Command::new(bin_dir().join(bin))
            .args(args)
            .current_dir(dir)
            .env("IOX2_LOG_LEVEL", "error")
            .stdin(Stdio::null())
            .stdout(file.try_clone().expect("log"))
            .stderr(file)
            .spawn()
            .unwrap_or_else(|e| panic!("starting {bin}: {e}"));
        Proc {
            name: bin.to_string(),
            child,
            log,
            started_ns,
        }
    }

    pub fn signal(&self, sig: libc::c_int) {
        // SAFETY: kill(2) on our own, not yet reaped child.
        unsafe { libc::kill(self.child.id() as libc::pid_t, sig) };
    }

    /// True while the process runs.
    pub fn alive(&mut self) -> bool {
        matches!(self.child.try_wait(), Ok(None))
    }

    /// Waits for the exit (generous functional timeout); None when it did not exit.
    pub fn wait_exit(&mut self, timeout: Duration) -> Option<ExitStatus> {
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            if let Ok(Some(s)) = self.child.try_wait() {
                return Some(s);
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        None
    }

    /// SIGKILL and reap.
    pub fn kill9(&mut self) {
        self.signal(libc::SIGKILL);
        let _ = self.child.wait();
    }

    pub fn log_text(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if self.alive() {
            self.kill9();
        }
    }
}

/// The test's own iceoryx2 node under the world's prefix (to inject frames, read screws).
pub struct Bus {
    pub node: Node<ipc::Service>,
    pub names: ServiceNames,
}

impl Bus {
    pub fn new(world: &World) -> Self {
        set_log_level_from_env_or(LogLevel::Error);
        let names = ServiceNames::new(&world.prefix).expect("prefix");
        let node = NodeBuilder::new()
            .name(&names.node("test").as_str().try_into().expect("node name"))
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .expect("test node");
        Self { node, names }
    }
}

/// Polls `f` every 2 ms until it returns Some or `timeout` passes.
pub fn wait_for<T>(timeout: Duration, mut f: impl FnMut() -> Option<T>) -> Option<T> {
    let deadline = Instant::now() + timeout;
    loop {
        if let Some(v) = f() {
            return Some(v);
        }
        if Instant::now() >= deadline {
            return None;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
}

/// Screw reader that keeps every screw it sees. The screw is a latest-value blackboard
/// entry, so a thread of its own reads it every 100 us (a 1 kHz daemon's screws are all seen
/// unless this process is descheduled; gaps show in `sequence`).
pub struct ScrewLog {
    pending: std::sync::Arc<std::sync::Mutex<Vec<VelocityScrew>>>,
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    reader: Option<std::thread::JoinHandle<()>>,
    pub all: Vec<VelocityScrew>,
}

impl ScrewLog {
    pub fn new(bus: &Bus) -> Self {
        let pending = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let (names, out, quit) = (bus.names.clone(), pending.clone(), stop.clone());
        let (ready_tx, ready_rx) = std::sync::mpsc::channel();
        // iceoryx2 ipc ports are not Send: the thread builds its own node and reader.
        let reader = std::thread::spawn(move || {
            let node = NodeBuilder::new()
                .name(
                    &names
                        .node("test-screws")
                        .as_str()
                        .try_into()
                        .expect("node name"),
                )
                .signal_handling_mode(SignalHandlingMode::Disabled)
                .create::<ipc::Service>()
                .expect("screw reader node");
            let board = services::screw_board(&node, &names).expect("screw board");
            let mut reader = ScrewReader::new(&board).expect("screw reader");
            let _ = ready_tx.send(());
            while !quit.load(Ordering::Relaxed) {
                if let Some(s) = reader.next_new() {
                    out.lock().expect("screw log").push(s);
                }
                std::thread::sleep(Duration::from_micros(100));
            }
        });
        ready_rx
            .recv_timeout(Duration::from_secs(10))
            .expect("screw reader thread started");
        Self {
            pending,
            stop,
            reader: Some(reader),
            all: Vec::new(),
        }
    }

    /// Receives what is pending; returns how many arrived.
    pub fn poll(&mut self) -> usize {
        let mut pending = self.pending.lock().expect("screw log");
        let n = pending.len();
        self.all.append(&mut pending);
        n
    }

    /// Polls until a screw satisfies `pred` (returning it) or `timeout` passes.
    pub fn wait_until(
        &mut self,
        timeout: Duration,
        pred: impl Fn(&VelocityScrew) -> bool,
    ) -> Option<VelocityScrew> {
        let mut seen = self.all.len();
        wait_for(timeout, || {
            self.poll();
            let hit = self.all[seen..].iter().find(|s| pred(s)).copied();
            seen = self.all.len();
            hit
        })
    }
}

impl Drop for ScrewLog {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.reader.take() {
            let _ = t.join();
        }
    }
}

/// Latest daemon status (history 1).
pub fn daemon_status(bus: &Bus, timeout: Duration) -> Option<DaemonStatus> {
    daemon_status_after(bus, 0, timeout)
}

/// Latest daemon status published after `after_ns` (the history of a dead daemon is older).
pub fn daemon_status_after(bus: &Bus, after_ns: u64, timeout: Duration) -> Option<DaemonStatus> {
    let svc = services::status(&bus.node, &bus.names).ok()?;
    let sub = svc.subscriber_builder().create().ok()?;
    wait_for(timeout, || {
        let mut latest = None;
        while let Ok(Some(s)) = sub.receive() {
            if s.publish_ns > after_ns {
                latest = Some(*s);
            }
        }
        latest
    })
}

/// Latest sim true pose (history 1), waiting for one newer than `after_ns`.
pub fn sim_pose_after(bus: &Bus, after_ns: u64, timeout: Duration) -> Option<SimTruePose> {
    let svc = services::sim_pose(&bus.node, &bus.names).ok()?;
    let sub = svc.subscriber_builder().create().ok()?;
    wait_for(timeout, || {
        let mut latest = None;
        while let Ok(Some(s)) = sub.receive() {
            if s.stamp_ns > after_ns {
                latest = Some(*s);
            }
        }
        latest
    })
}

/// The first sim true pose newer than `after_ns` that satisfies `pred`, waiting up to
/// `timeout` (every pose published meanwhile is examined, not only the latest). For checks
/// of motion: one pose read after a fixed sleep may fall in a stall of the daemon longer than
/// the sim's watchdog, where the sim rightly applies zero.
pub fn sim_pose_where(
    bus: &Bus,
    after_ns: u64,
    timeout: Duration,
    pred: impl Fn(&SimTruePose) -> bool,
) -> Option<SimTruePose> {
    let svc = services::sim_pose(&bus.node, &bus.names).ok()?;
    let sub = svc.subscriber_builder().create().ok()?;
    wait_for(timeout, || {
        let mut hit = None;
        while let Ok(Some(s)) = sub.receive() {
            if hit.is_none() && s.stamp_ns > after_ns && pred(&s) {
                hit = Some(*s);
            }
        }
        hit
    })
}

/// The newest screw on the board, read now (a dead daemon's last screw stays there): exact
/// where a [`ScrewLog`], whose thread may have been descheduled, can miss the last ones.
pub fn latest_screw(bus: &Bus) -> Option<VelocityScrew> {
    let board = services::screw_board(&bus.node, &bus.names).ok()?;
    ScrewReader::new(&board).ok()?.latest().map(|(_, s)| s)
}

/// One request to the sim's control service (None when it does not answer in 5 s).
pub fn sim_request(
    bus: &Bus,
    op: viservo_protocol::SimOp,
    pose: viservo_protocol::PoseWire,
) -> Option<viservo_protocol::SimControlResponse> {
    let svc = services::sim_control_client_side(&bus.node, &bus.names).ok()?;
    let client = svc.client_builder().create().ok()?;
    let pending = client
        .send_copy(viservo_protocol::SimControlRequest::new(op, pose))
        .ok()?;
    wait_for(Duration::from_secs(5), || {
        pending.receive().ok().flatten().map(|r| *r)
    })
}

/// One request to the daemon's goal service (None when it does not answer in 5 s).
pub fn goal_request(
    bus: &Bus,
    req: viservo_protocol::GoalRequest,
) -> Option<viservo_protocol::GoalResponse> {
    let svc = services::goal_client_side(&bus.node, &bus.names).ok()?;
    let client = svc.client_builder().create().ok()?;
    let pending = client.send_copy(req).ok()?;
    wait_for(Duration::from_secs(5), || {
        pending.receive().ok().flatten().map(|r| *r)
    })
}

/// The noise-free view of config/sim.toml's target from `c_m_o` (t, theta-u), as a frame.
pub fn rendered_view(pose: viservo_protocol::PoseWire) -> viservo_protocol::FeatureFrame {
    let cfg =
        viservo_sim::SimConfig::load(&workspace_root().join("config/sim.toml")).expect("sim.toml");
    let camera = viservo_sim::render::Camera::from_config(&cfg).expect("camera");
    let p = viservo_sim::wire::pose_from_wire(&pose).expect("finite pose");
    viservo_sim::wire::image_to_frame(&camera.render(&p, None), 0, 0, 0)
}

/// The start pose of config/sim.toml (the pose the sim starts in, where goals are taught).
pub fn sim_start_pose() -> viservo_protocol::PoseWire {
    let cfg =
        viservo_sim::SimConfig::load(&workspace_root().join("config/sim.toml")).expect("sim.toml");
    viservo_protocol::PoseWire {
        translation: cfg.start_pose.t,
        theta_u: cfg.start_pose.theta_u,
    }
}

/// A goal file (the `viservo goal --file` format) from a frame's valid points.
pub fn goal_file_json(frame: &viservo_protocol::FeatureFrame) -> String {
    let points: Vec<serde_json::Value> = frame
        .points()
        .iter()
        .filter(|p| p.is_valid())
        .map(|p| serde_json::json!({"id": p.id, "u": p.u, "v": p.v}))
        .collect();
    serde_json::json!({"points": points, "options": {"law": "2.5d", "converge_px": 0.5}, "metadata": "e2e"})
        .to_string()
}

/// Waits until the daemon publishes its status and serves goals (its status comes first), or
/// panics with its log.
pub fn wait_daemon_up(bus: &Bus, daemon: &Proc) -> DaemonStatus {
    let status = daemon_status_after(bus, daemon.started_ns, Duration::from_secs(30));
    let status = status.unwrap_or_else(|| {
        panic!(
            "the daemon published no status; log:\n{}",
            daemon.log_text()
        )
    });
    let serving = wait_for(Duration::from_secs(30), || {
        services::goal_client_side(&bus.node, &bus.names)
            .ok()
            .map(|_| ())
    });
    assert!(
        serving.is_some(),
        "the daemon serves no goals; log:\n{}",
        daemon.log_text()
    );
    status
}

/// Waits until the sim answers control requests or panics with its log.
pub fn wait_sim_up(bus: &Bus, sim: &Proc) {
    let up = wait_for(Duration::from_secs(30), || {
        sim_request(bus, viservo_protocol::SimOp::GetPose, Default::default())
    });
    assert!(
        up.is_some(),
        "the sim does not answer; log:\n{}",
        sim.log_text()
    );
}
