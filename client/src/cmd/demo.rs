//! `viservo demo`: the README's main command. Starts `viservo-daemon` and `viservo-sim` (found
//! next to this executable) under a service prefix of its own, teaches the sim's view as the
//! goal, moves the sim ~50 deg and ~30 cm away, servos to convergence over IPC, prints a
//! summary, writes the plots, and stops both processes with SIGTERM.
//!
//! Exit 0 only when the task converged: the daemon reports `Converged` (its measured image
//! error under the threshold, 0.5 px by default) and the noise-free view at the sim's true pose
//! is within that threshold of the goal too.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use hdrhistogram::Histogram;
use nalgebra::Vector3;
use viservo_geometry::{so3, Pose};
use viservo_protocol::services;
use viservo_protocol::{
    monotonic_ns, FeatureFrame, GoalRequest, GoalSpec, ImagePoints, LawKind, PlannerKind, PoseWire,
    ScrewStatus, SimOp, StereoTaskKind, VelocityScrew,
};

use crate::cmd::goal::{
    apply_options, apply_stereo_options, print_response, spec_from_frame, valid_points,
    GoalOptionArgs,
};
use crate::ipc::{pose_from_wire, pose_to_wire, pose_wire_from_args, Ipc, NotRunning};
use crate::plots::{self, RunSeries};

#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    pub options: GoalOptionArgs,
    /// Directory of the plots, the logs of both processes and their effective configs.
    #[arg(long, default_value = "out/demo")]
    pub out: PathBuf,
    /// Print the summary as one JSON object.
    #[arg(long)]
    pub json: bool,
    /// The sim's configuration (its start pose is the taught goal) [config/sim.toml;
    /// config/sim-stereo.toml with --law ruf-horaud].
    #[arg(long)]
    pub sim_config: Option<PathBuf>,
    /// The daemon's base configuration; the demo overrides its prefix, camera (the sim's,
    /// i.e. a calibrated camera), library and telemetry paths [config/daemon.toml if present].
    #[arg(long)]
    pub daemon_config: Option<PathBuf>,
    /// Start pose cMo (tx ty tz in m, theta-u in rad) instead of the default ~50 deg / 30 cm
    /// displacement from the goal.
    #[arg(long, num_args = 6, value_names = ["TX", "TY", "TZ", "RX", "RY", "RZ"], allow_negative_numbers = true)]
    pub start: Option<Vec<f64>>,
    /// Teach the goal as the view from cMo = (tx ty tz, theta-u) instead of the sim's start
    /// view; the servo then starts where the sim is (or at --start). On the arm this keeps the
    /// sim's configured joints at the start (robot.arm.q_start).
    #[arg(long, num_args = 6, value_names = ["TX", "TY", "TZ", "RX", "RY", "RZ"], allow_negative_numbers = true)]
    pub goal_pose: Option<Vec<f64>>,
    /// Daemon cycle rate (Hz) [the daemon config's].
    #[arg(long)]
    pub rate: Option<f64>,
    /// Pixel noise of the sim (px std) [the sim config's].
    #[arg(long)]
    pub noise: Option<f64>,
    /// Carry the camera on the sim's 6-DOF arm (PUMA 560) instead of free-flying.
    #[arg(long)]
    pub eye_in_hand: bool,
    /// Give up after this many seconds of servoing.
    #[arg(long, default_value_t = 40.0)]
    pub timeout: f64,
    /// Service prefix (default: unique per run, so concurrent demos and tests never collide).
    #[arg(long)]
    pub prefix: Option<String>,
}

/// The default displacement of the start from the goal, as c*Mc (the start camera seen from
/// the goal camera): 50 deg about an axis close to the optical axis, 30 cm mostly backwards.
pub fn default_displacement() -> Pose {
    let axis = Vector3::new(0.25, -0.2, 0.95).normalize();
    let t = Vector3::new(0.12, -0.08, -0.26);
    Pose::from_translation_theta_u(&(t * (0.3 / t.norm())), &(axis * 50f64.to_radians()))
}

/// cMo at the start from the goal's c*Mo and the displacement c*Mc: cMo = (c*Mc)^-1 c*Mo.
pub fn start_pose(goal_c_m_o: &Pose, displacement: &Pose) -> Pose {
    displacement.inverse().compose(goal_c_m_o)
}

/// The summary `--json` prints.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Summary {
    pub converged: bool,
    pub final_error_px: f64,
    pub true_final_error_px: f64,
    pub iterations: u64,
    pub seconds: f64,
    pub latency_p50_us: f64,
    pub latency_p99_us: f64,
    pub latency_max_us: f64,
    pub deadline_misses: u64,
    pub over_budget: u64,
    pub allocations_in_cycles: u64,
    pub start_rotation_deg: f64,
    pub start_distance_m: f64,
    pub prefix: String,
    pub plots: Vec<PathBuf>,
    pub reason: String,
    /// The law and planner the daemon ran (FORMAT.md spellings).
    pub law: String,
    pub planner: String,
    /// Relays the daemon retrieved from its library (`--relays library`), in visiting order.
    pub relays: Vec<String>,
    /// Smallest distance (px) of a goal point to the image border over the run's frames;
    /// negative when a goal point was missing from a frame (it left the image).
    pub min_border_px: Option<f64>,
    /// Eye-in-hand: the largest joint excursion over the run, max over joints and time of
    /// |2 (q - lo) / (hi - lo) - 1| (1 = at a limit), from the sim's joint state.
    pub max_joint_excursion: Option<f64>,
    /// Eye-in-hand: integration steps in which the sim stopped a joint at a limit.
    pub joint_limit_stops: Option<u64>,
    /// The Ruf-Horaud task (law ruf-horaud), else empty.
    pub task: String,
    /// The sim's true final pose against the taught goal pose: distance of the optical
    /// centres (m) and the rotation left (deg).
    pub true_final_distance_m: f64,
    pub true_final_rotation_deg: f64,
}

pub fn run(args: Args) -> Result<i32> {
    let prefix = args.prefix.clone().unwrap_or_else(|| {
        format!(
            "demo-{}-{}",
            std::process::id(),
            monotonic_ns() % 1_000_000_000
        )
    });
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let sim_name = if is_stereo(&args) {
        "sim-stereo.toml"
    } else {
        "sim.toml"
    };
    let sim_cfg = locate_config(args.sim_config.as_deref(), sim_name)?
        .with_context(|| format!("config/{sim_name} not found: pass --sim-config"))?;
    let daemon_base = locate_config(args.daemon_config.as_deref(), "daemon.toml")?;
    let sim_path = write_sim_config(&sim_cfg, &args, &prefix)?;
    let daemon_path = write_daemon_config(daemon_base.as_deref(), &sim_cfg, &args, &prefix)?;

    let mut children = Children::default();
    children.spawn("viservo-sim", &sim_path, &args.out)?;
    children.spawn("viservo-daemon", &daemon_path, &args.out)?;
    let result = servo(&args, &prefix);
    // Stop both processes cleanly whatever happened (the daemon first: its last screw is zero).
    let stopped = children.stop_all();
    let mut summary = match result {
        Ok(s) => s,
        Err(e) => {
            if e.downcast_ref::<NotRunning>().is_some() {
                eprintln!("viservo demo: {e:#} (logs in {})", args.out.display());
                return Ok(2);
            }
            return Err(e.context(format!("demo failed (logs in {})", args.out.display())));
        }
    };
    if let Err(e) = stopped {
        summary.reason = format!("{}; {e:#}", summary.reason);
    }
    if args.json {
        println!("{}", serde_json::to_string(&summary)?);
    } else {
        print_summary(&summary);
    }
    Ok(if summary.converged { 0 } else { 1 })
}

fn print_summary(s: &Summary) {
    println!(
        "viservo demo: {} ({}), {} law, planner {}",
        if s.converged {
            "converged"
        } else {
            "NOT converged"
        },
        s.reason,
        s.law,
        s.planner
    );
    println!(
        "  start: {:.1} deg, {:.3} m from the goal   prefix {}",
        s.start_rotation_deg, s.start_distance_m, s.prefix
    );
    println!(
        "  iterations {}   time {:.2} s   final image error {:.3} px (daemon), {:.3} px (true pose, noise-free)",
        s.iterations, s.seconds, s.final_error_px, s.true_final_error_px
    );
    println!(
        "  cycle latency (receive -> publish) p50 {:.1} us  p99 {:.1} us  max {:.1} us   deadline misses {}   over budget {}   allocations in cycles {}",
        s.latency_p50_us, s.latency_p99_us, s.latency_max_us, s.deadline_misses, s.over_budget, s.allocations_in_cycles
    );
    println!(
        "  true final pose: {:.2} mm, {:.3} deg from the goal{}",
        s.true_final_distance_m * 1e3,
        s.true_final_rotation_deg,
        if s.task.is_empty() {
            String::new()
        } else {
            format!("   ruf-horaud task {}", s.task)
        }
    );
    for p in &s.plots {
        println!("  plot: {}", p.display());
    }
}

/// The config file `name`: the one given, else `config/NAME` in the working directory, else
/// next to the workspace this executable was built in (target/<profile>/../../config).
fn locate_config(given: Option<&Path>, name: &str) -> Result<Option<PathBuf>> {
    if let Some(p) = given {
        anyhow::ensure!(p.is_file(), "{} does not exist", p.display());
        return Ok(Some(p.to_path_buf()));
    }
    let local = Path::new("config").join(name);
    if local.is_file() {
        return Ok(Some(local));
    }
    let exe = std::env::current_exe().context("locating this executable")?;
    Ok(exe
        .ancestors()
        .skip(1)
        .take(4)
        .map(|d| d.join("config").join(name))
        .find(|p| p.is_file()))
}

fn read_toml(path: &Path) -> Result<toml::Table> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    text.parse::<toml::Table>()
        .with_context(|| format!("parsing {}", path.display()))
}

fn section<'a>(t: &'a mut toml::Table, name: &str) -> Result<&'a mut toml::Table> {
    t.entry(name)
        .or_insert_with(|| toml::Value::Table(toml::Table::new()))
        .as_table_mut()
        .with_context(|| format!("`{name}` is not a table"))
}

fn write_sim_config(base: &Path, args: &Args, prefix: &str) -> Result<PathBuf> {
    let mut t = read_toml(base)?;
    t.insert("service_prefix".into(), prefix.into());
    if let Some(n) = args.noise {
        section(&mut t, "noise")?.insert("pixel_std".into(), n.into());
    }
    // The sim records its true pose next to the daemon's telemetry (`viservo plot DIR`).
    let tel = section(&mut t, "telemetry")?;
    tel.insert("enabled".into(), true.into());
    tel.insert(
        "dir".into(),
        args.out.join("telemetry").display().to_string().into(),
    );
    if args.eye_in_hand {
        section(&mut t, "robot")?.insert("mode".into(), "eye-in-hand".into());
    }
    let path = args.out.join("sim.toml");
    std::fs::write(&path, toml::to_string(&t)?)
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(path)
}

fn write_daemon_config(
    base: Option<&Path>,
    sim: &Path,
    args: &Args,
    prefix: &str,
) -> Result<PathBuf> {
    let mut t = match base {
        Some(p) => read_toml(p)?,
        None => toml::Table::new(),
    };
    section(&mut t, "service")?.insert("prefix".into(), prefix.into());
    let sim_t = read_toml(sim)?;
    let cam = sim_t
        .get("camera")
        .and_then(|c| c.as_table())
        .context("sim config has no [camera]")?;
    let dcam = section(&mut t, "camera")?;
    for key in ["fx", "fy", "cx", "cy", "skew", "width", "height"] {
        match cam.get(key) {
            // The sim writes the image size as integers; the daemon reads floats.
            Some(toml::Value::Integer(i)) => {
                dcam.insert(key.into(), (*i as f64).into());
            }
            Some(v) => {
                dcam.insert(key.into(), v.clone());
            }
            None => {}
        }
    }
    // An arm-carried camera: the daemon gets the sim's arm model and hand-eye mount.
    let robot = sim_t.get("robot").and_then(|r| r.as_table());
    let eye_in_hand = args.eye_in_hand
        || robot.and_then(|r| r.get("mode")).and_then(|m| m.as_str()) == Some("eye-in-hand");
    if eye_in_hand {
        let sim_arm = robot.and_then(|r| r.get("arm")).and_then(|a| a.as_table());
        let arm = section(&mut t, "arm")?;
        let model = sim_arm
            .and_then(|a| a.get("model"))
            .cloned()
            .unwrap_or_else(|| "puma560".into());
        arm.insert("model".into(), model);
        if let Some(m) = sim_arm.and_then(|a| a.get("e_m_c")) {
            arm.insert("e_m_c".into(), m.clone());
        }
    }
    let lib = args.out.join("demo-goals.sqlite");
    // A fresh library per run: the demo must not depend on an earlier one.
    let _ = std::fs::remove_file(&lib);
    section(&mut t, "library")?.insert("path".into(), lib.display().to_string().into());
    section(&mut t, "telemetry")?.insert(
        "dir".into(),
        args.out.join("telemetry").display().to_string().into(),
    );
    if let Some(r) = args.rate {
        section(&mut t, "schedule")?.insert("rate_hz".into(), r.into());
    }
    if let Some(st) = sim_t.get("stereo").and_then(|s| s.as_table()) {
        // The rig's second camera as the sim has it (a calibrated rig, like [camera]).
        let cam1 = st.get("camera").and_then(|c| c.as_table()).unwrap_or(cam);
        let dst = section(&mut t, "stereo")?;
        for key in ["fx", "fy", "cx", "cy", "skew"] {
            if let Some(v) = cam1.get(key) {
                dst.insert(key.into(), v.clone());
            }
        }
        let rig = st.get("c0_m_c1").context("sim [stereo] has no c0_m_c1")?;
        dst.insert("c0_m_c1".into(), rig.clone());
    }
    let path = args.out.join("daemon.toml");
    std::fs::write(&path, toml::to_string(&t)?)
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(path)
}

/// The daemon and sim child processes; stopped with SIGTERM (then SIGKILL after 5 s).
#[derive(Default)]
struct Children {
    procs: Vec<(String, Child)>,
}

impl Children {
    fn spawn(&mut self, bin: &str, config: &Path, out: &Path) -> Result<()> {
        let path = locate_binary(bin)?;
        let log = std::fs::File::create(out.join(format!("{bin}.log")))
            .with_context(|| format!("creating the log of {bin}"))?;
        let child = Command::new(&path)
            .arg("--config")
            .arg(config)
            .stdin(Stdio::null())
            .stdout(log.try_clone()?)
            .stderr(log)
            .spawn()
            .with_context(|| format!("starting {}", path.display()))?;
        self.procs.push((bin.to_string(), child));
        Ok(())
    }

    /// SIGTERM to each, newest first (the daemon before the sim), and wait.
    fn stop_all(&mut self) -> Result<()> {
        let mut problems = Vec::new();
        while let Some((name, mut child)) = self.procs.pop() {
            match terminate(&mut child, Duration::from_secs(5)) {
                Ok(Some(0)) => {}
                Ok(Some(code)) => problems.push(format!("{name} exited with {code}")),
                Ok(None) => problems.push(format!("{name} ignored SIGTERM and was killed")),
                Err(e) => problems.push(format!("{name}: {e:#}")),
            }
        }
        if problems.is_empty() {
            Ok(())
        } else {
            bail!("{}", problems.join("; "))
        }
    }
}

impl Drop for Children {
    fn drop(&mut self) {
        let _ = self.stop_all();
    }
}

/// SIGTERM, wait up to `grace`, then SIGKILL. The exit code, or None when it had to be killed
/// (or died of a signal).
fn terminate(child: &mut Child, grace: Duration) -> Result<Option<i32>> {
    if let Some(status) = child.try_wait()? {
        return Ok(status.code());
    }
    // SAFETY: kill(2) on the pid of our own child, which has not been reaped yet.
    unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) };
    let deadline = Instant::now() + grace;
    while Instant::now() < deadline {
        if let Some(status) = child.try_wait()? {
            return Ok(status.code());
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    child.kill()?;
    child.wait()?;
    Ok(None)
}

/// A sibling binary: next to this executable (or its parent, for test executables in deps/),
/// or in the directory named by VISERVO_BIN_DIR.
fn locate_binary(name: &str) -> Result<PathBuf> {
    let mut dirs = Vec::new();
    if let Some(d) = std::env::var_os("VISERVO_BIN_DIR") {
        dirs.push(PathBuf::from(d));
    }
    let exe = std::env::current_exe().context("locating this executable")?;
    dirs.extend(exe.ancestors().skip(1).take(2).map(Path::to_path_buf));
    dirs.iter()
        .map(|d| d.join(name))
        .find(|p| p.is_file())
        .with_context(|| {
            format!(
                "{name} not found next to {} (build the whole workspace: `cargo build --release`)",
                exe.display()
            )
        })
}

/// Retries `f` until it succeeds or `timeout` passes (the processes are starting).
fn retry<T>(timeout: Duration, mut f: impl FnMut() -> Result<T>) -> Result<T> {
    let deadline = Instant::now() + timeout;
    loop {
        match f() {
            Ok(v) => return Ok(v),
            Err(e) if Instant::now() >= deadline => return Err(e),
            Err(_) => std::thread::sleep(Duration::from_millis(50)),
        }
    }
}

/// True when the demo runs a Ruf-Horaud stereo task.
fn is_stereo(args: &Args) -> bool {
    args.options.law.as_deref() == Some("ruf-horaud")
}

/// The default displacement c*Mc of a stereo task's start: a pure translation for the
/// translation task (it keeps the orientation), 25 deg and 17 cm for the rotation tasks.
pub fn stereo_displacement(task: StereoTaskKind) -> Pose {
    let t = Vector3::new(0.08, -0.05, -0.15);
    match task {
        StereoTaskKind::Translation => Pose::from_translation_theta_u(&t, &Vector3::zeros()),
        _ => {
            let axis = Vector3::new(0.3, -0.5, 0.8).normalize();
            Pose::from_translation_theta_u(&t, &(axis * 25f64.to_radians()))
        }
    }
}

/// The second camera's goal image as a spec of its own (for [`max_pixel_error`]).
fn second_goal(spec: &GoalSpec) -> GoalSpec {
    let mut s = *spec;
    s.goal = spec.goal_second;
    s
}

/// Largest pixel distance between a view and the goal over the goal's points (a goal point
/// missing from the view counts as infinite).
pub fn max_pixel_error(view: &FeatureFrame, goal: &GoalSpec) -> f64 {
    goal.goal
        .points()
        .iter()
        .map(|g| {
            view.points()
                .iter()
                .find(|p| p.id == g.id && p.is_valid())
                .map(|p| ((p.u - g.u).powi(2) + (p.v - g.v).powi(2)).sqrt())
                .unwrap_or(f64::INFINITY)
        })
        .fold(0.0, f64::max)
}

fn servo(args: &Args, prefix: &str) -> Result<Summary> {
    let ipc = Ipc::new(prefix)?;
    // Both processes up: the sim answers, the daemon publishes its status.
    let startup = Duration::from_secs(15);
    retry(startup, || {
        ipc.sim_request(SimOp::GetPose, PoseWire::default())
    })?;
    let first_status = retry(startup, || ipc.status(Duration::from_millis(500)))?;
    ipc.wait_goal_service(startup)?;

    // Teach: the sim's current (start-up) view is the goal, or the view at --goal-pose.
    let taught = match &args.goal_pose {
        None => ipc.sim_request(SimOp::RenderCurrent, PoseWire::default())?,
        Some(v) => ipc.sim_request(SimOp::RenderAtPose, pose_wire_from_args(v)?)?,
    };
    anyhow::ensure!(
        taught.ok != 0 && taught.n_frames > 0,
        "the sim refused to render: {}",
        taught.reason()
    );
    // The sim answers with its own pose; a view rendered at --goal-pose was taken there.
    let goal_pose = match &args.goal_pose {
        Some(v) => pose_from_wire(&pose_wire_from_args(v)?),
        None => pose_from_wire(&taught.pose),
    };
    let mut spec = spec_from_frame(&taught.frames[0], "demo: taught at the sim's start pose")?;
    let stereo = is_stereo(args);
    if stereo {
        anyhow::ensure!(
            taught.n_frames == 2,
            "law ruf-horaud needs the sim's stereo rig ([stereo] in the sim config)"
        );
        spec.goal_second = valid_points(&taught.frames[1])?;
        apply_stereo_options(&mut spec.stereo, &args.options)?;
        if args.options.duration.is_none() {
            // The calibration takes a few seconds of its own; the path then runs 6 s.
            spec.options.planner_duration_s = 6.0;
        }
    }
    // Defaults of the demo: 2.5D, gain 1 (the daemon saturates the screw), d-hat* = the taught
    // depth of the target origin, 0.5 px threshold; each overridable by a flag. The stereo
    // tasks track a moving set-point: gain 4 keeps the tracking lag of the stacked IBVS to
    // about a millimetre (it scales as 1/gain).
    spec.options.gain = if stereo { 4.0 } else { 1.0 };
    spec.options.depth_estimate = goal_pose.translation.z;
    spec.options.convergence_px = 0.5;
    apply_options(&mut spec.options, &args.options)?;
    let planner = PlannerKind::from_u32(spec.options.planner).unwrap_or(PlannerKind::None);
    let threshold = spec.options.convergence_px;

    let task = StereoTaskKind::from_u32(spec.stereo.task).unwrap_or(StereoTaskKind::Translation);
    // Move away: the start pose, checked to show every goal point (with --goal-pose and no
    // --start, where the sim is).
    let current = ipc.sim_request(SimOp::GetPose, PoseWire::default())?;
    let start = match (&args.start, &args.goal_pose) {
        (Some(v), _) => pose_from_wire(&pose_wire_from_args(v)?),
        (None, Some(_)) => pose_from_wire(&current.pose),
        (None, None) if stereo => start_pose(&goal_pose, &stereo_displacement(task)),
        (None, None) => start_pose(&goal_pose, &default_displacement()),
    };
    let shown = ipc.sim_request(SimOp::RenderAtPose, pose_to_wire(&start))?;
    anyhow::ensure!(
        shown.ok != 0,
        "the sim refused the start pose: {}",
        shown.reason()
    );
    let visible = max_pixel_error(&shown.frames[0], &spec);
    anyhow::ensure!(
        visible.is_finite(),
        "a goal point is not visible from the start pose"
    );
    if stereo {
        anyhow::ensure!(
            shown.n_frames == 2
                && max_pixel_error(&shown.frames[1], &second_goal(&spec)).is_finite(),
            "a goal point is not visible by camera 1 from the start pose"
        );
    }
    let displacement = goal_pose.compose(&start.inverse()); // c*Mc
    let library_relays = spec.options.planner_flags
        & viservo_protocol::goal::planner_flags::RELAYS_FROM_LIBRARY
        != 0;
    if planner == PlannerKind::Relay && library_relays {
        store_library_relays(&ipc, &spec, &goal_pose, &displacement)?;
    } else if planner == PlannerKind::Relay {
        // One relay image, taken half-way (half the translation and half the rotation of the
        // displacement), as a relay library would provide it.
        let half = Pose::from_translation_theta_u(
            &(displacement.translation * 0.5),
            &(displacement.theta_u() * 0.5),
        );
        let relay_pose = half.inverse().compose(&goal_pose);
        let relay = ipc.sim_request(SimOp::RenderAtPose, pose_to_wire(&relay_pose))?;
        anyhow::ensure!(
            relay.ok != 0,
            "the sim refused the relay pose: {}",
            relay.reason()
        );
        anyhow::ensure!(
            max_pixel_error(&relay.frames[0], &spec).is_finite(),
            "a goal point is not visible from the relay pose"
        );
        spec.relays[0] = ImagePoints::from_points(relay.frames[0].points())?;
        spec.n_relays = 1;
    }
    if args.start.is_some() || args.goal_pose.is_none() {
        let moved = ipc.sim_request(SimOp::SetPose, pose_to_wire(&start))?;
        anyhow::ensure!(moved.ok != 0, "the sim refused to move: {}", moved.reason());
    }
    let moved_ns = monotonic_ns();

    // Subscribe before the goal is set so the whole run is seen.
    // The screw is a latest-value blackboard entry: polled every millisecond, the demo sees
    // most screws; the cycle count comes from the sequence numbers, not from what was seen.
    let mut screw_reader =
        viservo_protocol::ScrewReader::new(&services::screw_board(ipc.node(), ipc.names())?)?;
    let frames = services::frames(ipc.node(), ipc.names())?;
    let frame_sub = frames
        .subscriber_builder()
        .create()
        .context("frame subscriber")?;
    let poses = services::sim_pose(ipc.node(), ipc.names())?;
    let pose_sub = poses
        .subscriber_builder()
        .create()
        .context("pose subscriber")?;
    let joint_states = services::joint_state(ipc.node(), ipc.names())?;
    let joint_sub = joint_states
        .subscriber_builder()
        .create()
        .context("joint-state subscriber")?;
    let mut joints = JointWatch::default();
    let (width, height) = image_size(args)?;
    let mut min_border = None::<f64>;

    if planner != PlannerKind::None {
        // The daemon plans from the newest frame it has seen: wait for one taken at the start.
        let until = Instant::now() + Duration::from_secs(5);
        let mut seen = false;
        while !seen && Instant::now() < until {
            while let Some(f) = frame_sub.receive()? {
                seen |= f.publish_ns > moved_ns;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        anyhow::ensure!(seen, "no frame from the start pose within 5 s");
        // Past the daemon's 2 ms frame poll.
        std::thread::sleep(Duration::from_millis(10));
    }
    let response = ipc.goal_request(GoalRequest::set_goal(spec))?;
    if !response.is_accepted() {
        bail!("the daemon rejected the demo goal: {}", response.reason());
    }
    if !args.json {
        print_response("demo goal", &response);
    }
    let goal_id = response.goal_id;
    let relays: Vec<String> = response.names().map(str::to_owned).collect();

    let mut series = RunSeries::new(format!(
        "viservo demo: {} law, planner {}, {} points",
        LawKind::from_u32(spec.options.law)
            .map(|l| l.name())
            .unwrap_or("?"),
        planner.name(),
        spec.goal.n_points
    ));
    series.latency_label = "daemon cycle receive -> publish (us)".into();
    series.image_size = Some((640.0, 480.0));
    let mut latency = Histogram::<u64>::new_with_bounds(1, 10_000_000, 3)?;
    let t0 = monotonic_ns();
    let secs = |ns: u64| (ns as i64 - t0 as i64) as f64 * 1e-9;
    let mut latest_frame: Option<FeatureFrame> = None;
    let (mut iterations, mut converged_since, mut last_screw) =
        (0u64, None::<u64>, None::<VelocityScrew>);
    let mut first_sequence: Option<u64> = None;
    let mut pts: Vec<(u32, [f64; 2], [f64; 2])> = Vec::new();
    let deadline = Instant::now() + Duration::from_secs_f64(args.timeout.max(1.0));
    let mut reason = String::from("timed out");
    let converged = loop {
        while let Some(f) = frame_sub.receive()? {
            if f.camera_id == spec.camera_id {
                let d = border_distance(&f, &spec, width, height);
                min_border = Some(min_border.map_or(d, |m| m.min(d)));
            }
            latest_frame = Some(*f);
        }
        while let Some(q) = joint_sub.receive()? {
            joints.observe(&q);
        }
        while let Some(p) = pose_sub.receive()? {
            let pose = pose_from_wire(&p.pose);
            let centre = -(pose.rotation.transpose() * pose.translation);
            series.push_camera(secs(p.stamp_ns), centre.into());
        }
        while let Some(s) = screw_reader.next_new() {
            if s.goal_id != goal_id {
                continue;
            }
            let first = *first_sequence.get_or_insert(s.sequence);
            iterations = s.sequence.saturating_sub(first) + 1;
            let lat = (s.receive_ns > 0 && s.publish_ns >= s.receive_ns)
                .then(|| (s.publish_ns - s.receive_ns) as f64 / 1e3);
            if let Some(l) = lat {
                latency.saturating_record((l * 1e3) as u64);
            }
            pts.clear();
            if let Some(f) = &latest_frame {
                for g in spec.goal.points() {
                    let followed = f
                        .points()
                        .iter()
                        .find(|p| p.id == g.id && p.is_valid())
                        .map(|p| [p.u, p.v])
                        .unwrap_or([f64::NAN; 2]);
                    pts.push((g.id, followed, [g.u, g.v]));
                }
            }
            series.push_sample(secs(s.publish_ns), &pts, s.error_norm, s.screw, lat);
            match s.status() {
                Some(ScrewStatus::Converged) if s.image_error_px < threshold => {
                    converged_since.get_or_insert(s.publish_ns);
                }
                _ => converged_since = None,
            }
            last_screw = Some(s);
        }
        // Converged and staying so for 200 ms (noise can flicker the status at the threshold).
        if let (Some(since), Some(s)) = (converged_since, last_screw) {
            if s.publish_ns.saturating_sub(since) > 200_000_000 {
                reason = "converged".into();
                break true;
            }
        }
        if Instant::now() >= deadline {
            if let Some(s) = last_screw {
                reason = format!(
                    "timed out after {:.0} s, last status: {}",
                    args.timeout,
                    s.status().map(|x| x.name()).unwrap_or("unknown")
                );
            }
            break false;
        }
        std::thread::sleep(Duration::from_millis(1));
    };
    let seconds = secs(last_screw.map(|s| s.publish_ns).unwrap_or(t0));

    // Ground truth: the noise-free view at the sim's true pose against the goal.
    let truth = ipc.sim_request(SimOp::RenderCurrent, PoseWire::default())?;
    let mut true_error = max_pixel_error(&truth.frames[0], &spec);
    if stereo {
        let second = truth
            .frames()
            .get(1)
            .map_or(f64::INFINITY, |f| max_pixel_error(f, &second_goal(&spec)));
        true_error = true_error.max(second);
    }
    let residual = goal_pose.compose(&pose_from_wire(&truth.pose).inverse());
    let status = ipc.status(Duration::from_secs(2)).unwrap_or(first_status);
    let stop = ipc.goal_request(GoalRequest::new(viservo_protocol::GoalOp::Stop));
    if let Err(e) = stop {
        eprintln!("viservo demo: stop request failed: {e:#}");
    }
    let converged = converged && true_error < threshold;
    if !converged && reason == "converged" {
        reason =
            format!("the daemon reported convergence but the true error is {true_error:.3} px");
    }
    let plots = plots::render(&series, &args.out)?;
    let us = |q: f64| latency.value_at_quantile(q) as f64 / 1e3;
    Ok(Summary {
        converged,
        final_error_px: last_screw.map(|s| s.image_error_px).unwrap_or(f64::NAN),
        true_final_error_px: true_error,
        iterations,
        seconds,
        latency_p50_us: us(0.5),
        latency_p99_us: us(0.99),
        latency_max_us: latency.max() as f64 / 1e3,
        deadline_misses: status.stats.deadline_misses,
        over_budget: status.stats.over_budget,
        allocations_in_cycles: status.stats.allocations_in_cycles,
        start_rotation_deg: so3::angle(&displacement.rotation).to_degrees(),
        start_distance_m: displacement.translation.norm(),
        prefix: prefix.to_string(),
        plots,
        reason,
        law: LawKind::from_u32(spec.options.law)
            .map_or("?", |l| l.name())
            .into(),
        planner: planner.name().into(),
        relays,
        min_border_px: min_border,
        max_joint_excursion: joints.max_excursion,
        joint_limit_stops: joints.limit_stops,
        task: if stereo {
            task.name().into()
        } else {
            String::new()
        },
        true_final_distance_m: residual.translation.norm(),
        true_final_rotation_deg: so3::angle(&residual.rotation).to_degrees(),
    })
}

/// The image size of the sim's camera (the demo's sim config).
fn image_size(args: &Args) -> Result<(f64, f64)> {
    let path = args.out.join("sim.toml");
    let t = read_toml(&path)?;
    let cam = t.get("camera").and_then(|c| c.as_table());
    let get = |k: &str, d: f64| {
        cam.and_then(|c| c.get(k))
            .and_then(|v| v.as_integer().map(|i| i as f64).or_else(|| v.as_float()))
            .unwrap_or(d)
    };
    Ok((get("width", 640.0), get("height", 480.0)))
}

/// Smallest distance (px) of a goal point of `view` to the image border; -1 when a goal point
/// is missing or flagged invalid (outside the image).
pub fn border_distance(view: &FeatureFrame, goal: &GoalSpec, width: f64, height: f64) -> f64 {
    goal.goal
        .points()
        .iter()
        .map(|g| {
            view.points()
                .iter()
                .find(|p| p.id == g.id && p.is_valid())
                .map_or(-1.0, |p| p.u.min(width - p.u).min(p.v).min(height - p.v))
        })
        .fold(f64::INFINITY, f64::min)
}

/// The arm's joint excursion over a run, from the sim's joint states.
#[derive(Debug, Default)]
struct JointWatch {
    max_excursion: Option<f64>,
    limit_stops: Option<u64>,
}

impl JointWatch {
    fn observe(&mut self, s: &viservo_protocol::ArmJointState) {
        if !s.is_usable() {
            return;
        }
        // The sim's arm: the PUMA 560 (its only model).
        let normalized = viservo_control::arm::Arm::puma560().normalized(&s.joints);
        let e = normalized.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
        self.max_excursion = Some(self.max_excursion.map_or(e, |m| m.max(e)));
        self.limit_stops = Some(s.limit_stops);
    }
}

/// Stores relay images for `--relays library`: views rendered at poses between the start and
/// the goal, as a relay library taught beforehand would hold them (Mezouar Sec. 7.1). Two
/// candidates half-way: one seeing the whole target, one turned so that part of the target
/// leaves the image (it shares fewer features with both ends); the daemon's Dijkstra must
/// pick the first. Names: `demo-relay-half`, `demo-relay-turned`.
fn store_library_relays(
    ipc: &Ipc,
    goal: &GoalSpec,
    goal_pose: &Pose,
    displacement: &Pose,
) -> Result<()> {
    let half = Pose::from_translation_theta_u(
        &(displacement.translation * 0.5),
        &(displacement.theta_u() * 0.5),
    );
    // c*Mc of a camera at `half` turned by 40 deg about its own y axis.
    let turn = Pose::from_translation_theta_u(
        &Vector3::zeros(),
        &Vector3::new(0.0, 40f64.to_radians(), 0.0),
    );
    let mut seen = Vec::new();
    for (name, c_star_m_c) in [
        ("demo-relay-half", half),
        ("demo-relay-turned", half.compose(&turn)),
    ] {
        let pose = c_star_m_c.inverse().compose(goal_pose);
        let view = ipc.sim_request(SimOp::RenderAtPose, pose_to_wire(&pose))?;
        anyhow::ensure!(
            view.ok != 0 && view.n_frames > 0,
            "the sim refused the relay pose: {}",
            view.reason()
        );
        let mut relay = spec_from_frame(&view.frames[0], &format!("demo relay {name}"))?;
        seen.push(relay.goal.n_points);
        relay.camera_id = goal.camera_id;
        let mut req = GoalRequest::library(viservo_protocol::GoalOp::LibraryAdd, name)?;
        req.spec = relay;
        let r = ipc.goal_request(req)?;
        anyhow::ensure!(
            r.is_accepted(),
            "storing relay `{name}` failed: {}",
            r.reason()
        );
    }
    // The candidates must differ in what they share with both ends, or the graph has no
    // preference to show.
    anyhow::ensure!(
        seen[1] < seen[0],
        "the turned relay sees {} points, the half-way one {}: no weaker candidate",
        seen[1],
        seen[0]
    );
    Ok(())
}

#[cfg(test)]
mod tests;
