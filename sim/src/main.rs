//! `viservo-sim --config config/sim.toml [--prefix NAME]`: the simulated robot + camera.
//!
//! One loop at `rates.integration_hz`, clocked by absolute CLOCK_MONOTONIC deadlines: take the
//! newest screw, integrate the robot (watchdog applied), publish a frame when the camera is due,
//! publish the true pose when due, answer control requests. SIGTERM/SIGINT: exit 0.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use anyhow::{Context, Result};
use clap::Parser;
use iceoryx2::prelude::*;
use nalgebra::Vector6;
use viservo_protocol::services;
use viservo_protocol::{
    monotonic_ns, sleep_until, ArmJointState, ScrewReader, ServiceNames, SimControlRequest,
    SimControlResponse, SimOp, SimTruePose, VelocityScrew, PROTOCOL_VERSION,
};
use viservo_sim::robot::WatchdogState;
use viservo_sim::wire::{image_to_frame, pose_from_wire, pose_to_wire};
use viservo_sim::{SimConfig, Simulator};
use viservo_telemetry::{Recorder, RecorderConfig, SimPoseRecord};

#[derive(Parser)]
#[command(
    name = "viservo-sim",
    version,
    about = "Simulated camera on a robot (iceoryx2)"
)]
struct Cli {
    /// Configuration file (TOML, see config/sim.toml).
    #[arg(long, default_value = "config/sim.toml")]
    config: PathBuf,
    /// Service-name prefix; overrides `service_prefix` of the file.
    #[arg(long)]
    prefix: Option<String>,
    /// Parse and validate the configuration, print it, exit (0 valid, 2 invalid).
    #[arg(long)]
    check_config: bool,
}

fn main() {
    let cli = Cli::parse();
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
    set_log_level_from_env_or(LogLevel::Error);
    let mut cfg = match SimConfig::load(&cli.config) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("viservo-sim: {e}");
            std::process::exit(2);
        }
    };
    if let Some(p) = cli.prefix {
        cfg.service_prefix = p;
        if let Err(e) = cfg.validate() {
            eprintln!("viservo-sim: --prefix: {e}");
            std::process::exit(2);
        }
    }
    if cli.check_config {
        println!("{cfg:#?}");
        std::process::exit(0);
    }
    match run(&cfg) {
        Ok(()) => std::process::exit(0),
        Err(e) => {
            eprintln!("viservo-sim: {e:#}");
            std::process::exit(1);
        }
    }
}

/// Advances a periodic deadline past `now`; after a stall it restarts from `now` instead of
/// publishing a burst of catch-up frames.
fn next_deadline(deadline: u64, period: u64, now: u64) -> u64 {
    let next = deadline + period;
    if next + period <= now {
        now + period
    } else {
        next
    }
}

fn run(cfg: &SimConfig) -> Result<()> {
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        signal_hook::flag::register(sig, Arc::clone(&stop)).context("installing signal handler")?;
    }
    let names = ServiceNames::new(&cfg.service_prefix)?;
    let node = NodeBuilder::new()
        .name(&names.node("sim").as_str().try_into()?)
        // Our own signal-hook flag handles SIGTERM/SIGINT.
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .context("creating the iceoryx2 node")?;
    // A previous sim or daemon killed with SIGKILL leaves its node behind (iceoryx2.md, 5).
    node.try_cleanup_dead_nodes();

    let mut sim = Simulator::new(cfg)?;
    let frames = services::frames(&node, &names)?;
    let frame_pub = frames
        .publisher_builder()
        .create()
        .context("frame publisher")?;
    let frame_event = services::wake_event(&node, &names.frames())?;
    let frame_notifier = frame_event
        .notifier_builder()
        .create()
        .context("frame notifier")?;
    // The screw is a latest-value blackboard entry: a new screw is one with a new sequence
    // (or from a new daemon); the watchdog below judges its age by the arrival time.
    let mut screw_reader = ScrewReader::new(&services::screw_board(&node, &names)?)?;
    let poses = services::sim_pose(&node, &names)?;
    let pose_pub = poses
        .publisher_builder()
        .create()
        .context("pose publisher")?;
    // Eye-in-hand: the arm's joints, read by the daemon when it plans with joint limits.
    let joint_pub = if sim.joints().is_some() {
        let svc = services::joint_state(&node, &names)?;
        Some(
            svc.publisher_builder()
                .create()
                .context("joint-state publisher")?,
        )
    } else {
        None
    };
    let control = services::sim_control_server_side(&node, &names)?;
    let server = control
        .server_builder()
        .create()
        .context("sim control server")?;

    let mut recorder = PoseRecorder::start(cfg)?;
    let step_ns = (1e9 / cfg.rates.integration_hz) as u64;
    let frame_ns = (1e9 / cfg.rates.camera_hz) as u64;
    let pose_period_ns = (1e9 / cfg.rates.pose_hz) as u64;
    tracing::info!(
        prefix = %cfg.service_prefix,
        camera_hz = cfg.rates.camera_hz,
        integration_hz = cfg.rates.integration_hz,
        watchdog_ms = cfg.watchdog.timeout_ms,
        points = cfg.target.points.len(),
        "viservo-sim running"
    );

    let watchdog_ns = (cfg.watchdog.timeout_ms * 1e6) as u64;
    let start = monotonic_ns();
    let (mut next_step, mut next_frame, mut next_pose) = (start, start, start);
    // Frame sequences start at 1: 0 means "no frame" in a screw's `frame_sequence`.
    let (mut frame_seq, mut pose_seq) = (1u64, 0u64);
    let mut last_state = WatchdogState::NeverCommanded;
    let mut applied = Vector6::zeros();
    while !stop.load(Ordering::Relaxed) {
        let now = monotonic_ns();
        // The interval since the previous step ran under the previous command.
        let state = sim.step(now);
        if state != last_state {
            match state {
                WatchdogState::Tripped => {
                    tracing::warn!("watchdog: no screw for too long, robot stopped")
                }
                WatchdogState::Fresh => tracing::info!("screws arriving, robot moving"),
                WatchdogState::NeverCommanded => {}
            }
            last_state = state;
        }
        // A screw older than the watchdog timeout (a dead daemon's last value, still on the
        // board) is no command.
        let newest: Option<VelocityScrew> = screw_reader
            .next_new()
            .filter(|s| now.saturating_sub(s.publish_ns) <= watchdog_ns);
        if let Some(s) = newest {
            if s.version == PROTOCOL_VERSION {
                let v = Vector6::from(s.screw);
                if sim.receive_screw(v, now).is_err() {
                    tracing::warn!(
                        sequence = s.sequence,
                        "non-finite screw refused, robot stopped"
                    );
                }
            }
        }
        applied = match sim.watchdog(now) {
            WatchdogState::Fresh => newest.map(|s| Vector6::from(s.screw)).unwrap_or(applied),
            _ => Vector6::zeros(),
        };

        if now >= next_frame {
            let image = sim.capture();
            let second = sim.capture_second();
            let mut frame = image_to_frame(&image, 0, frame_seq, now);
            let sample = frame_pub.loan_uninit().context("loaning a frame")?;
            frame.publish_ns = monotonic_ns();
            sample
                .write_payload(frame)
                .send()
                .context("sending a frame")?;
            // The rig's camera 1: same instant, same sequence number, camera id 1.
            if let Some(img) = second {
                let mut frame = image_to_frame(&img, 1, frame_seq, now);
                let sample = frame_pub.loan_uninit().context("loaning a frame")?;
                frame.publish_ns = monotonic_ns();
                sample
                    .write_payload(frame)
                    .send()
                    .context("sending a frame")?;
            }
            frame_seq += 1;
            // The daemon may sleep on this event (frame scheduling mode); a failed wake-up
            // only delays it to its next poll.
            let _ = frame_notifier.notify();
            next_frame = next_deadline(next_frame, frame_ns, now);
        }
        if now >= next_pose {
            let mut msg = SimTruePose::new(pose_seq, now, pose_to_wire(&sim.pose()));
            msg.applied_screw = applied.into();
            if let Some(r) = recorder.as_mut() {
                r.record(&msg);
            }
            if let (Some(publisher), Some((q, stops))) = (&joint_pub, sim.joints()) {
                let mut joints = ArmJointState::new(pose_seq, now, q);
                joints.limit_stops = stops;
                publisher
                    .send_copy(joints)
                    .context("sending the joint state")?;
            }
            pose_seq += 1;
            pose_pub.send_copy(msg).context("sending the true pose")?;
            next_pose = next_deadline(next_pose, pose_period_ns, now);
        }
        while let Some(request) = server.receive().context("receiving a control request")? {
            let answer = handle_control(&mut sim, request.payload());
            if let Err(e) = request.send_copy(answer) {
                tracing::warn!("control response not delivered: {e:?}");
            }
        }

        next_step = next_deadline(next_step, step_ns, monotonic_ns());
        sleep_until(next_step);
    }
    if let Some(r) = recorder {
        r.finish();
    }
    let s = sim.stats();
    tracing::info!(
        steps = s.steps,
        frames = s.frames,
        screws = s.screws,
        rejected_screws = s.rejected_screws,
        watchdog_trips = s.watchdog_trips,
        refused_motions = s.refused_motions,
        "viservo-sim exiting"
    );
    Ok(())
}

/// Answers one control request; a malformed request gets a refusal with a reason.
fn handle_control(sim: &mut Simulator, req: &SimControlRequest) -> SimControlResponse {
    if req.version != PROTOCOL_VERSION {
        return SimControlResponse::refused(req.op, "protocol version mismatch");
    }
    let Some(op) = req.op() else {
        return SimControlResponse::refused(req.op, "unknown operation");
    };
    let pose = || pose_from_wire(&req.pose);
    // The camera-0 pose to render from, for the render ops.
    let view = match op {
        SimOp::RenderCurrent => Some(sim.pose()),
        SimOp::RenderAtPose => match pose() {
            Some(p) => Some(p),
            None => return SimControlResponse::refused(req.op, "the pose is not finite"),
        },
        SimOp::SetPose => {
            let Some(p) = pose() else {
                return SimControlResponse::refused(req.op, "the pose is not finite");
            };
            if let Err(e) = sim.set_pose(p) {
                return SimControlResponse::refused(req.op, &e.to_string());
            }
            tracing::info!(t = ?req.pose.translation, theta_u = ?req.pose.theta_u, "pose set");
            None
        }
        SimOp::GetPose => None,
    };
    let mut answer = SimControlResponse::ok(req.op, pose_to_wire(&sim.pose()));
    if let Some(p) = view {
        let Ok(img) = sim.render_at(&p) else {
            return SimControlResponse::refused(req.op, "the pose is not finite");
        };
        let now = monotonic_ns();
        answer.frames[0] = image_to_frame(&img, 0, 0, now);
        answer.n_frames = 1;
        if let Some(img) = sim.render_second_at(&p) {
            answer.frames[1] = image_to_frame(&img, 1, 0, now);
            answer.n_frames = 2;
        }
    }
    answer
}

/// The true-pose recorder: the loop hands records to a writer thread through a bounded
/// channel (no file I/O in the loop); a full channel drops the record and counts it.
struct PoseRecorder {
    tx: std::sync::mpsc::SyncSender<SimPoseRecord>,
    writer: std::thread::JoinHandle<()>,
    dropped: u64,
}

impl PoseRecorder {
    fn start(cfg: &SimConfig) -> Result<Option<Self>> {
        if !cfg.telemetry.enabled {
            return Ok(None);
        }
        let mut recorder = Recorder::create(RecorderConfig::new(&cfg.telemetry.dir, "sim"))
            .with_context(|| format!("creating a recording in {}", cfg.telemetry.dir.display()))?;
        let (tx, rx) = std::sync::mpsc::sync_channel::<SimPoseRecord>(1024);
        let writer = std::thread::Builder::new()
            .name("sim-telemetry".into())
            .spawn(move || {
                for rec in rx {
                    if let Err(e) = recorder.write_sim_pose(&rec) {
                        tracing::error!("telemetry write failed, recording stopped: {e}");
                        return;
                    }
                }
                match recorder.finish() {
                    Ok(files) => tracing::info!(?files, "telemetry written"),
                    Err(e) => tracing::error!("telemetry finish failed: {e}"),
                }
            })
            .context("starting the telemetry thread")?;
        Ok(Some(Self {
            tx,
            writer,
            dropped: 0,
        }))
    }

    fn record(&mut self, pose: &SimTruePose) {
        let rec = SimPoseRecord {
            stamp_ns: pose.stamp_ns,
            seq: pose.sequence,
            translation: pose.pose.translation,
            theta_u: pose.pose.theta_u,
        };
        if self.tx.try_send(rec).is_err() {
            self.dropped += 1;
        }
    }

    fn finish(self) {
        if self.dropped > 0 {
            tracing::warn!(dropped = self.dropped, "telemetry records dropped");
        }
        drop(self.tx);
        if self.writer.join().is_err() {
            tracing::error!("the telemetry thread panicked");
        }
    }
}
