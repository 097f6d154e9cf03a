//! The running daemon: its three threads and their iceoryx2 ports. Each thread owns its own
//! node (iceoryx2 ipc ports are not `Send`).

use std::sync::atomic::{AtomicBool, Ordering::Relaxed};
use std::sync::Arc;
use std::time::Duration;

use crossbeam::channel::{bounded, Receiver, Sender};
use iceoryx2::prelude::{ipc, SignalHandlingMode};
use thiserror::Error;
use viservo_protocol::services::{self, ServiceLimits};
use viservo_protocol::{
    monotonic_ns, DaemonStatus, FeatureFrame, ProtocolError, ScheduleMode, ScrewStatus,
    ServiceNames, VelocityScrew,
};
use viservo_telemetry::{
    Recorder, RecorderConfig, Rotation, StatusRecord, TelemetryError, TelemetryRecord,
};

use crate::alloc_count;
use crate::config::{Config, Mode, Wake};
use crate::cycle::{CycleInput, CycleSettings, ServoCycle};
use crate::goals::{Command, GoalHandler};
use crate::library::{Library, LibraryError};
use crate::rate::RateLimiter;
use crate::rt::{self, RtError, RtReport};
use crate::servo_io::ServoIo;
use crate::stall::{self, StallLog, WaitProbe};
use crate::stats::Shared;
use crate::task::{Task, TaskDefaults};

#[derive(Debug, Error)]
pub enum RuntimeError {
    #[error(transparent)]
    Protocol(#[from] ProtocolError),
    #[error(transparent)]
    Realtime(#[from] RtError),
    #[error(transparent)]
    Library(#[from] LibraryError),
    #[error(transparent)]
    Telemetry(#[from] TelemetryError),
    #[error("iceoryx2: {what}: {reason}")]
    Ipc { what: &'static str, reason: String },
    #[error("camera configuration: {0}")]
    Camera(String),
    #[error("the {0} thread panicked")]
    Panicked(&'static str),
    #[error("cannot start a thread: {0}")]
    Spawn(std::io::Error),
}

fn ipc(what: &'static str) -> impl Fn(&dyn core::fmt::Debug) -> RuntimeError {
    move |e| RuntimeError::Ipc {
        what,
        reason: format!("{e:?}"),
    }
}

/// Runs the daemon until `shutdown` is set (SIGTERM/SIGINT), then publishes a zero screw and
/// returns. `on_rt` receives the servo thread's real-time outcome (to log it).
pub fn run(
    cfg: &Config,
    shutdown: Arc<AtomicBool>,
    on_rt: impl FnOnce(&RtReport),
) -> Result<(), RuntimeError> {
    let names = ServiceNames::new(&cfg.service.prefix)?;
    // Remove what a SIGKILLed predecessor left behind, before any port is created.
    let node = services::create_node_with_signals::<ipc::Service>(
        &names,
        "daemon",
        SignalHandlingMode::Disabled,
    )?;
    node.try_cleanup_dead_nodes();
    let defaults =
        TaskDefaults::from_config(cfg).map_err(|e| RuntimeError::Camera(e.to_string()))?;
    let library = Library::open(&cfg.library.path)?;
    let recorder = if cfg.telemetry.enabled {
        let mut rc = RecorderConfig::new(&cfg.telemetry.dir, "daemon");
        rc.rotation = Rotation {
            max_bytes: Some(cfg.telemetry.rotate_mb << 20),
            max_span_ns: Some(cfg.telemetry.rotate_minutes * 60_000_000_000),
        };
        Some(Recorder::create(rc)?)
    } else {
        None
    };
    drop(node);

    let shared = Arc::new(Shared::new());
    let (cmd_tx, cmd_rx) = bounded::<Command>(4);
    let (retired_tx, retired_rx) = bounded::<Box<Task>>(8);
    let (rec_tx, rec_rx) = bounded::<TelemetryRecord>(cfg.telemetry.channel_capacity);
    let (rt_tx, rt_rx) = bounded::<Result<RtReport, RtError>>(1);
    let servo_stop = Arc::new(AtomicBool::new(false));

    let servo = {
        let (cfg, names, shared, stop, shutdown) = (
            cfg.clone(),
            names.clone(),
            shared.clone(),
            servo_stop.clone(),
            shutdown.clone(),
        );
        std::thread::Builder::new()
            .name("viservo-servo".into())
            .spawn(move || {
                let r = servo_thread(
                    &cfg, &names, &shared, &stop, cmd_rx, retired_tx, rec_tx, rt_tx,
                );
                // A servo thread that failed must bring the whole daemon down (exit 1).
                shared.servo_done.store(1, Relaxed);
                shutdown.store(true, Relaxed);
                r
            })
            .map_err(RuntimeError::Spawn)?
    };
    match rt_rx.recv() {
        Ok(Ok(report)) => on_rt(&report),
        Ok(Err(e)) => {
            let _ = servo.join();
            return Err(e.into());
        }
        Err(_) => return join(servo, "servo").and(Err(RuntimeError::Panicked("servo"))),
    }
    let logger = {
        let (cfg, names, shared, shutdown) =
            (cfg.clone(), names.clone(), shared.clone(), shutdown.clone());
        std::thread::Builder::new()
            .name("viservo-log".into())
            .spawn(move || {
                let r = logging_thread(&cfg, &names, &shared, &shutdown, rec_rx, recorder);
                if r.is_err() {
                    // No status and no telemetry: stop rather than run unobserved.
                    shutdown.store(true, Relaxed);
                }
                r
            })
            .map_err(RuntimeError::Spawn)?
    };
    let handler = GoalHandler::new(defaults, library, cmd_tx, retired_rx)
        .with_view_timeout(cfg.frame_timeout_ns())
        .with_joint_timeout((cfg.arm.joint_state_timeout_ms * 1e6) as u64)
        .with_relay_min_shared(cfg.library.relay_min_shared);
    let goal_result = goal_loop(cfg, &names, &shutdown, handler);
    // Whatever ended the goal loop, the servo thread publishes its zero screw and stops.
    shutdown.store(true, Relaxed);
    servo_stop.store(true, Relaxed);
    let servo_result = join(servo, "servo");
    let log_result = join(logger, "logging");
    goal_result.and(servo_result).and(log_result)
}

fn join(
    h: std::thread::JoinHandle<Result<(), RuntimeError>>,
    name: &'static str,
) -> Result<(), RuntimeError> {
    h.join().map_err(|_| RuntimeError::Panicked(name))?
}

/// The goal thread (the caller's): answers requests until shutdown. Polls every 2 ms: goal
/// latency is not critical and polling needs no event pairing with every client.
fn goal_loop(
    cfg: &Config,
    names: &ServiceNames,
    shutdown: &AtomicBool,
    mut handler: GoalHandler,
) -> Result<(), RuntimeError> {
    let node = services::create_node_with_signals::<ipc::Service>(
        names,
        "daemon-goals",
        SignalHandlingMode::Disabled,
    )?;
    let limits = ServiceLimits {
        goal_max_clients: cfg.service.max_goal_clients,
    };
    let service = services::goal_server_side(&node, names, limits)?;
    let server = service
        .server_builder()
        .create()
        .map_err(|e| ipc("goal server")(&e))?;
    // The goal thread's own frame subscriber: the initial image of a plan, read without
    // touching the servo thread.
    let frames = services::frames(&node, names)?;
    let view = frames
        .subscriber_builder()
        .create()
        .map_err(|e| ipc("goal-thread frame subscriber")(&e))?;
    // The arm's joint state (eye-in-hand): read here for planning, never by the servo thread.
    let joints = services::joint_state(&node, names)?
        .subscriber_builder()
        .create()
        .map_err(|e| ipc("goal-thread joint-state subscriber")(&e))?;
    while !shutdown.load(Relaxed) {
        while let Ok(Some(frame)) = view.receive() {
            handler.observe_frame(&frame, monotonic_ns());
        }
        while let Ok(Some(state)) = joints.receive() {
            handler.observe_joints(&state);
        }
        while let Some(active) = server.receive().map_err(|e| ipc("goal receive")(&e))? {
            let response = handler.handle(&active);
            if let Err(e) = active.send_copy(response) {
                tracing::warn!("could not answer a goal request: {e:?}");
            }
        }
        handler.collect_retired();
        // A stereo task's calibration views, planned here off the servo thread.
        handler.poll_planning();
        std::thread::sleep(Duration::from_millis(2));
    }
    Ok(())
}

/// How frame mode waits for the next frame.
enum FrameWait {
    BusyPoll,
    // Boxed once at start-up: the listener is large and the enum lives for the whole run.
    Event(Box<iceoryx2::port::listener::Listener<ipc::Service>>),
}

#[allow(clippy::too_many_arguments)]
fn servo_thread(
    cfg: &Config,
    names: &ServiceNames,
    shared: &Shared,
    stop: &AtomicBool,
    commands: Receiver<Command>,
    retired: Sender<Box<Task>>,
    records: Sender<TelemetryRecord>,
    rt_report: Sender<Result<RtReport, RtError>>,
) -> Result<(), RuntimeError> {
    let report = match rt::setup_thread(&cfg.realtime) {
        Ok(r) => r,
        Err(e) => {
            let _ = rt_report.send(Err(e.clone()));
            return Err(e.into());
        }
    };
    let spin = report.spin_allowed();
    let fifo_applied = report.fifo.applied();
    let _ = rt_report.send(Ok(report));

    let node = services::create_node_with_signals::<ipc::Service>(
        names,
        "daemon-servo",
        SignalHandlingMode::Disabled,
    )?;
    let io = ServoIo::new(&node, names)?;
    let subscriber = &io.frames;
    let mut wait = FrameWait::BusyPoll;
    // Never spin under SCHED_FIFO (the kernel throttles a spinning FIFO thread): a busy-poll
    // configuration whose FIFO request succeeded waits on the frame event instead.
    let event_wake = cfg.schedule.wake == Wake::Event || fifo_applied;
    if cfg.schedule.mode == Mode::Frame && event_wake {
        let frame_event = services::wake_event(&node, &names.frames())?;
        let listener = frame_event
            .listener_builder()
            .create()
            .map_err(|e| ipc("frame listener")(&e))?;
        wait = FrameWait::Event(Box::new(listener));
    }

    let period_ns = cfg.period_ns();
    let budget_ns = cfg.budget_ns();
    let camera_id = cfg.camera.id;
    let mut cycle = ServoCycle::new(CycleSettings {
        frame_timeout_ns: cfg.frame_timeout_ns(),
        camera_id,
        convergence_filter_s: cfg.control.convergence_filter_s,
    });
    let mut limiter = RateLimiter::new(
        period_ns,
        (cfg.schedule.spin_us * 1e3) as u64,
        spin,
        monotonic_ns(),
    );
    let mut frame = FeatureFrame::EMPTY;
    let mut screw = VelocityScrew::zero(ScrewStatus::NoGoal);
    let mut record = TelemetryRecord::EMPTY;
    // Frame mode: a frame missing for more than 1.5 periods is a gap in the stream (the
    // source's lateness, counted in `frame_gaps`); the cycle then re-checks the held frame.
    let frame_wait_ns = period_ns + period_ns / 2;
    let spin_ns = (cfg.schedule.spin_us * 1e3) as u64;
    let mut final_until_ns = 0u64;
    // Frame mode: the servo thread's recent off-CPU intervals, each miss's attribution.
    let mut stalls = StallLog::new();
    let mut prev_end_ns = 0u64;

    loop {
        let shutting_down = stop.load(Relaxed);
        if shutting_down && final_until_ns == 0 {
            // Keep publishing the zero screw for a few periods so every subscriber gets it.
            final_until_ns = monotonic_ns() + 50_000_000;
        }
        if final_until_ns != 0 && monotonic_ns() > final_until_ns {
            break;
        }
        // Between cycles: swap tasks (moves of boxes; the old one goes back to be dropped).
        while let Ok(cmd) = commands.try_recv() {
            let old = match cmd {
                Command::SetTask(t) => {
                    shared.law.store(t.law_kind.as_u32(), Relaxed);
                    shared.planner.store(t.planner.as_u32(), Relaxed);
                    cycle.set_task(t)
                }
                Command::Stop => cycle.stop(),
            };
            if let Some(old) = old {
                // A full channel cannot happen (the goal thread drains it before each new
                // task); if it did, the task would be dropped here, which frees but never allocates.
                let _ = retired.try_send(old);
            }
        }

        let mut probe = WaitProbe::new(0);
        let mut cpu_start_ns = 0;
        let (deadline_ns, cycle_start_ns) = match (&cfg.schedule.mode, &wait) {
            (Mode::Clock, _) => {
                let tick = limiter.wait();
                if tick.skipped_deadlines > 0 || tick.lateness_ns() > period_ns {
                    shared
                        .deadline_misses
                        .fetch_add(tick.skipped_deadlines.max(1), Relaxed);
                }
                (tick.deadline_ns, tick.start_ns)
            }
            (Mode::Frame, w) => {
                if shutting_down {
                    // The final zero screws go out at the nominal rate, not back to back.
                    crate::rate::sleep_until(monotonic_ns() + period_ns);
                }
                // The thread's CPU clock before the wall clock, so the CPU time measured
                // covers the whole wall time (a 1.5 us syscall, off the frame's critical path
                // unless the frame is already there).
                cpu_start_ns = stall::thread_cpu_ns();
                let start = monotonic_ns();
                stall::between_cycles(&mut stalls, prev_end_ns, start);
                probe = WaitProbe::new(start);
                let until = start + frame_wait_ns;
                if matches!(w, FrameWait::BusyPoll) && frame.capture_ns != 0 && !shutting_down {
                    // Sleep, then spin: the next frame is not due before the held one's capture
                    // plus a period. Spinning only the last `spin_us` keeps this thread a
                    // sleeper to the scheduler, so it preempts other work when it wakes; a
                    // thread spinning all the time is a CPU hog that waits out other tasks'
                    // time slices on a loaded machine.
                    let wake_at = (frame.capture_ns + period_ns).saturating_sub(spin_ns);
                    if wake_at > start {
                        let target = wake_at.min(until);
                        crate::rate::sleep_until(target);
                        probe.woke(&mut stalls, target, monotonic_ns());
                    }
                }
                let mut got = false;
                while !got && !stop.load(Relaxed) {
                    got = subscriber.has_samples().unwrap_or(false);
                    let now = monotonic_ns();
                    probe.spun(&mut stalls, now);
                    if got || now >= until {
                        break;
                    }
                    if let FrameWait::Event(listener) = w {
                        let _ = listener.timed_wait(|_| {}, Duration::from_nanos(until - now));
                        // Woken by the frame's event, the thread should run at once.
                        probe.woke(&mut stalls, now, monotonic_ns());
                    } else {
                        std::hint::spin_loop();
                    }
                }
                if !got && !stop.load(Relaxed) {
                    shared.frame_gaps.fetch_add(1, Relaxed);
                }
                let now = monotonic_ns();
                probe.spun(&mut stalls, now);
                (now, now)
            }
        };

        // Peers that came or went are connected here, outside the counted region (opening a
        // connection allocates; see `ServoIo::maintain_connections`).
        io.maintain_connections();
        alloc_count::set_in_region(true);
        // The stereo rig's other camera is read by stereo tasks only.
        let received = io.receive_newest(camera_id, &mut frame, |other| {
            cycle.observe_second(other, monotonic_ns())
        });
        let n_new = received.new_frames;
        let receive_ns = monotonic_ns();
        let deadline_ns = if cfg.schedule.mode == Mode::Frame && n_new > 0 && frame.publish_ns != 0
        {
            frame.publish_ns.min(cycle_start_ns)
        } else {
            deadline_ns
        };
        let input = CycleInput {
            deadline_ns,
            cycle_start_ns,
            receive_ns,
            frame: (n_new > 0).then_some(&frame),
            shutting_down,
        };
        let status = cycle.step(&input, &mut screw, &mut record);
        screw.publish_ns = monotonic_ns();
        io.publish(&screw);
        alloc_count::set_in_region(false);
        let frame_cycle = cfg.schedule.mode == Mode::Frame && !shutting_down;
        if frame_cycle {
            // The wall clock before the CPU clock: the CPU time covers the wall time.
            let end_ns = monotonic_ns();
            let cpu_ns = stall::thread_cpu_ns().saturating_sub(cpu_start_ns);
            probe.finish(&mut stalls, cycle_start_ns, end_ns, cpu_ns);
            prev_end_ns = end_ns;
        }

        record.times.publish_ns = screw.publish_ns;
        let latency = screw.publish_ns.saturating_sub(receive_ns);
        let lateness = cycle_start_ns.saturating_sub(deadline_ns);
        shared.cycles.fetch_add(1, Relaxed);
        shared.frames_received.fetch_add(n_new, Relaxed);
        shared
            .frames_skipped
            .fetch_add(n_new.saturating_sub(1), Relaxed);
        if latency > budget_ns {
            shared.over_budget.fetch_add(1, Relaxed);
        }
        if frame_cycle {
            // The frame's deadline: answered within the budget of its publication, none
            // skipped; each miss attributed to the thread's stalls or not.
            let split = stall::split_frame_misses(
                n_new,
                received.oldest_publish_ns,
                frame.publish_ns,
                screw.publish_ns,
                budget_ns,
                &stalls,
            );
            if split.misses > 0 {
                shared.deadline_misses.fetch_add(split.misses, Relaxed);
                shared
                    .deadline_misses_in_stalls
                    .fetch_add(split.in_stalls, Relaxed);
                shared
                    .deadline_misses_outside_stalls
                    .fetch_add(split.misses - split.in_stalls, Relaxed);
            }
            shared.stall_max_ns.fetch_max(split.stall_ns, Relaxed);
        }
        shared.latency_max_ns.fetch_max(latency, Relaxed);
        shared.lateness_max_ns.fetch_max(lateness, Relaxed);
        match status {
            ScrewStatus::StaleFrame => {
                shared.stale_cycles.fetch_add(1, Relaxed);
            }
            ScrewStatus::InvalidFrame | ScrewStatus::TooFewPoints | ScrewStatus::UnknownIds => {
                shared.invalid_frames.fetch_add(1, Relaxed);
            }
            _ => {}
        }
        if !matches!(
            status,
            ScrewStatus::Ok
                | ScrewStatus::Converged
                | ScrewStatus::NoGoal
                | ScrewStatus::Calibrating
                | ScrewStatus::Planning
        ) {
            shared.last_fault.store(status.as_u32(), Relaxed);
            shared.last_fault_ns.store(screw.publish_ns, Relaxed);
        }
        shared.last_status.store(status.as_u32(), Relaxed);
        shared.goal_id.store(screw.goal_id, Relaxed);
        shared
            .error_norm_bits
            .store(screw.error_norm.to_bits(), Relaxed);
        shared
            .image_error_bits
            .store(screw.image_error_px.to_bits(), Relaxed);
        shared
            .allocations_in_cycles
            .store(alloc_count::allocations_in_regions(), Relaxed);
        if records.try_send(record).is_err() {
            shared.telemetry_dropped.fetch_add(1, Relaxed);
        }
    }
    shared.servo_done.store(1, Relaxed);
    Ok(())
}

fn histogram() -> Result<hdrhistogram::Histogram<u64>, RuntimeError> {
    // 1 ns .. 100 s at 3 significant digits: allocated once here, never resized.
    hdrhistogram::Histogram::new_with_bounds(1, 100_000_000_000, 3).map_err(|e| RuntimeError::Ipc {
        what: "latency histogram",
        reason: e.to_string(),
    })
}

/// The logging thread: telemetry records -> histograms and MCAP; the periodic status.
fn logging_thread(
    cfg: &Config,
    names: &ServiceNames,
    shared: &Shared,
    shutdown: &AtomicBool,
    records: Receiver<TelemetryRecord>,
    mut recorder: Option<Recorder>,
) -> Result<(), RuntimeError> {
    let node = services::create_node_with_signals::<ipc::Service>(
        names,
        "daemon-status",
        SignalHandlingMode::Disabled,
    )?;
    let service = services::status(&node, names)?;
    let publisher = service
        .publisher_builder()
        .create()
        .map_err(|e| ipc("status publisher")(&e))?;
    let (mut latency, mut lateness) = (histogram()?, histogram()?);
    let status_period_ns = (1e9 / cfg.status.rate_hz) as u64;
    let started_ns = monotonic_ns();
    let mut next_status_ns = started_ns;
    let mode = match (cfg.schedule.mode, cfg.schedule.wake) {
        (Mode::Clock, _) => ScheduleMode::Clock,
        (Mode::Frame, Wake::BusyPoll) => ScheduleMode::FrameBusyPoll,
        (Mode::Frame, Wake::Event) => ScheduleMode::FrameEvent,
    };
    loop {
        let mut drained = 0usize;
        while let Ok(rec) = records.try_recv() {
            drained += 1;
            if let Some(v) = rec.times.publish_ns.checked_sub(rec.times.receive_ns) {
                latency.saturating_record(v.max(1));
            }
            if let Some(v) = rec.times.cycle_start_ns.checked_sub(rec.times.deadline_ns) {
                lateness.saturating_record(v.max(1));
            }
            if let Some(r) = recorder.as_mut() {
                if let Err(e) = r.write_cycle(&rec) {
                    tracing::error!("telemetry disabled: cannot write the recording: {e}");
                    recorder = None;
                }
            }
        }
        let now = monotonic_ns();
        let finished = shared.servo_done.load(Relaxed) == 1 && records.is_empty();
        if now >= next_status_ns || finished {
            next_status_ns = now + status_period_ns;
            let mut st = DaemonStatus::new();
            st.state = shared.state(shutdown.load(Relaxed)).as_u32();
            st.law = shared.law.load(Relaxed);
            st.planner = shared.planner.load(Relaxed);
            st.last_fault = shared.last_fault.load(Relaxed);
            st.last_fault_ns = shared.last_fault_ns.load(Relaxed);
            st.schedule_mode = mode.as_u32();
            st.goal_id = shared.goal_id.load(Relaxed);
            st.publish_ns = now;
            st.uptime_ns = now - started_ns;
            st.period_ns = cfg.period_ns();
            st.budget_ns = cfg.budget_ns();
            st.error_norm = shared.error_norm();
            st.image_error_px = shared.image_error_px();
            st.stats = shared.counters();
            st.stats.latency_p50_ns = latency.value_at_quantile(0.5);
            st.stats.latency_p99_ns = latency.value_at_quantile(0.99);
            st.stats.lateness_p50_ns = lateness.value_at_quantile(0.5);
            st.stats.lateness_p99_ns = lateness.value_at_quantile(0.99);
            if let Err(e) = publisher.send_copy(st) {
                tracing::warn!("could not publish the status: {e:?}");
            }
            if let Some(r) = recorder.as_mut() {
                let rec = StatusRecord {
                    stamp_ns: now,
                    state: st.state,
                    law: st.law,
                    last_fault: st.last_fault,
                    error_norm: st.error_norm,
                    cycles: st.stats.cycles,
                    deadline_misses: st.stats.deadline_misses,
                    over_budget: st.stats.over_budget,
                    frames_skipped: st.stats.frames_skipped,
                    frame_gaps: st.stats.frame_gaps,
                    records_dropped: st.stats.telemetry_dropped,
                    allocations_in_cycles: st.stats.allocations_in_cycles,
                    latency_p50_ns: st.stats.latency_p50_ns,
                    latency_p99_ns: st.stats.latency_p99_ns,
                    latency_max_ns: st.stats.latency_max_ns,
                };
                if let Err(e) = r.write_status(&rec) {
                    tracing::error!("telemetry disabled: cannot write the recording: {e}");
                    recorder = None;
                }
            }
        }
        if finished {
            break;
        }
        if drained == 0 {
            // Poll, never block on the channel: a blocked receiver would make the servo
            // thread's send take the channel's wake-up lock.
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    if let Some(r) = recorder {
        let files = r.finish()?;
        tracing::info!("telemetry written to {files:?}");
    }
    Ok(())
}
