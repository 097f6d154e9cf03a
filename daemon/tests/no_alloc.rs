//! The servo cycle allocates nothing: thousands of cycles of the real 2.5D pipeline, with
//! fresh, held, invalid and stale frames, under the counting global allocator.

mod common;
mod rig;

use common::*;
use viservo_daemon::alloc_count::{
    allocations_in_regions, allocations_in_regions_on_this_thread as on_this_thread, counted,
    CountingAllocator,
};
use viservo_daemon::config::Config;
use viservo_protocol::{ScrewStatus, VelocityScrew};

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

#[test]
fn the_allocator_counts_inside_regions_only() {
    let (before, global_before) = (on_this_thread(), allocations_in_regions());
    let v = counted(|| vec![1u8; 100]);
    assert_eq!(
        on_this_thread(),
        before + 1,
        "a Vec inside a region is counted"
    );
    assert!(
        allocations_in_regions() > global_before,
        "and in the process-wide count"
    );
    let w = vec![2u8; 100];
    assert_eq!(
        on_this_thread(),
        before + 1,
        "outside a region nothing is counted"
    );
    drop((v, w));
}

#[test]
fn thousands_of_cycles_allocate_nothing() {
    let cfg = Config::default();
    let cam = camera(&cfg);
    let spec = goal_spec(&cam, &desired_pose());
    let mut cycle = new_cycle();
    cycle.set_task(task_for(&cfg, &spec));
    let mut pose = start_pose();
    let dt = 0.01;
    let (mut now, mut statuses) = (1_000_000_000u64, [0usize; 16]);
    let mut bad = render(&cam, &pose, 0, now);
    bad.points[2].u = f64::NAN;

    let before = on_this_thread();
    for k in 0..5000u64 {
        now += 1_000_000;
        let frame = render(&cam, &pose, k, now);
        let screw: VelocityScrew = counted(|| match k % 50 {
            // An invalid frame now and then, and cycles without a new frame (held frame).
            7 => step(&mut cycle, now, Some(&bad)),
            8 | 9 => step(&mut cycle, now, None),
            _ => step(&mut cycle, now, Some(&frame)),
        });
        statuses[screw.status as usize] += 1;
        pose = integrate(&pose, &screw.screw, dt);
    }
    // Stale: no frame for longer than the timeout.
    let stale = counted(|| step(&mut cycle, now + 2 * TIMEOUT_NS, None));
    let allocations = on_this_thread() - before;

    assert_eq!(allocations, 0, "the cycle allocated {allocations} times");
    assert_eq!(stale.status(), Some(ScrewStatus::StaleFrame));
    let moving = statuses[ScrewStatus::Ok as usize] + statuses[ScrewStatus::Converged as usize];
    assert!(moving > 4000, "the law ran on most cycles: {statuses:?}");
    assert_eq!(
        statuses[ScrewStatus::InvalidFrame as usize],
        3 * 100,
        "{statuses:?}"
    );
}

/// Every other task kind — PBVS, IBVS with each interaction matrix, and the tracking of each
/// plan (sampled every cycle) — runs its cycles without an allocation too.
#[test]
fn every_law_and_planner_cycle_allocates_nothing() {
    use viservo_protocol::{
        GoalSpec, ImagePoints, InteractionKind, LawKind, MezouarCriterion, PlannerKind,
    };
    let cfg = Config::default();
    let cam = camera(&cfg);
    let base = goal_spec(&cam, &desired_pose());
    let with = |law: LawKind, planner: PlannerKind, f: &dyn Fn(&mut GoalSpec)| {
        let mut s = base;
        s.options.law = law as u32;
        s.options.planner = planner as u32;
        s.options.planner_duration_s = 2.0;
        f(&mut s);
        (format!("{law:?}/{planner:?}"), s)
    };
    let relay = render(&cam, &halfway_pose(), 0, 1);
    let kinds = [
        with(LawKind::Pbvs, PlannerKind::None, &|_| {}),
        with(LawKind::Ibvs, PlannerKind::None, &|s| {
            s.options.interaction = InteractionKind::Desired as u32
        }),
        with(LawKind::Ibvs, PlannerKind::None, &|s| {
            s.options.interaction = InteractionKind::Mean as u32
        }),
        with(LawKind::Ibvs, PlannerKind::Mezouar, &|s| {
            s.options.criterion = MezouarCriterion::Acceleration as u32
        }),
        with(LawKind::Ibvs, PlannerKind::Potential, &|_| {}),
        with(LawKind::Ibvs, PlannerKind::Relay, &|s| {
            s.relays[0] = ImagePoints::from_points(relay.points()).unwrap();
            s.n_relays = 1;
        }),
    ];
    for (name, spec) in kinds {
        let mut cycle = new_cycle();
        cycle.set_task(task_from_view(&cfg, &spec, &start_pose()));
        let mut pose = start_pose();
        let mut now = 1_000_000_000u64;
        let mut moving = 0;
        let before = on_this_thread();
        // 400 cycles of 10 ms: through the whole 2 s plan and past its end.
        for k in 0..400u64 {
            now += 10_000_000;
            let frame = render(&cam, &pose, k, now);
            let screw: VelocityScrew = counted(|| step(&mut cycle, now, Some(&frame)));
            if matches!(
                screw.status(),
                Some(ScrewStatus::Ok | ScrewStatus::Converged)
            ) {
                moving += 1;
            }
            pose = integrate(&pose, &screw.screw, 0.01);
        }
        let allocations = on_this_thread() - before;
        assert_eq!(
            allocations, 0,
            "{name}: {allocations} allocations in cycles"
        );
        assert_eq!(moving, 400, "{name}: the law ran on every cycle");
    }
}

/// A Ruf-Horaud stereo task through all its phases — calibration rests and moves, the
/// hand-over of the views, waiting for the plan, tracking (rotation-last, the longest path
/// map) — with both cameras' frames: no cycle allocates. The planning itself runs outside the
/// counted regions, as on the goal thread.
#[test]
fn stereo_task_cycles_allocate_nothing() {
    use viservo_daemon::task::{build_task, TaskDefaults};
    let cfg = rig::rig_config();
    let defaults = TaskDefaults::from_config(&cfg).unwrap();
    let spec = rig::goal_at(
        &rig::goal_pose(),
        viservo_protocol::StereoTaskKind::RotationLast,
    );
    let mut task = Box::new(build_task(&spec, &defaults, 3).unwrap());
    let mut planner = task.stereo_planner.take().unwrap();
    let mut cycle = new_cycle();
    cycle.set_task(task);
    let mut pose = viservo_geometry::Pose::from_translation_theta_u(
        &nalgebra::Vector3::new(-0.05, 0.04, 0.72),
        &nalgebra::Vector3::new(-0.1, 0.2, -0.35),
    );
    let mut statuses = [0usize; 16];
    let before = on_this_thread();
    for k in 0..6000u64 {
        let now = 1_000_000 + k * 1_000_000;
        let [left, right] = rig::render(&pose, k + 1, now);
        let screw: VelocityScrew = counted(|| {
            cycle.observe_second(&right, now);
            step(&mut cycle, now, Some(&left))
        });
        statuses[screw.status as usize] += 1;
        planner.poll();
        pose = integrate(&pose, &screw.screw, 1e-3);
    }
    let allocations = on_this_thread() - before;
    assert_eq!(
        allocations, 0,
        "the stereo cycles allocated {allocations} times"
    );
    for s in [
        ScrewStatus::Calibrating,
        ScrewStatus::Planning,
        ScrewStatus::Ok,
    ] {
        assert!(statuses[s as usize] > 0, "no {s:?} cycle: {statuses:?}");
    }
    assert!(
        statuses[ScrewStatus::Ok as usize] > 2000,
        "tracking ran: {statuses:?}"
    );
}

/// The servo thread's whole counted region over real iceoryx2 ports: frame receive (the
/// runtime's `ServoIo::receive_newest`), the 2.5D cycle, and the screw publish with its
/// wake-up (`ServoIo::publish`, the screw blackboard) allocate nothing, and every screw
/// reaches a reader with the frame it answers. The frame-mode stall accounting (the CPU
/// clock, the wait probe, the miss split) runs inside the region too.
#[test]
fn cycles_with_the_ipc_receive_and_publish_allocate_nothing() {
    use iceoryx2::prelude::ipc;
    use viservo_daemon::cycle::CycleInput;
    use viservo_daemon::servo_io::ServoIo;
    use viservo_protocol::services::{self, ScrewReader};
    use viservo_protocol::{monotonic_ns, FeatureFrame, ServiceNames};
    use viservo_telemetry::TelemetryRecord;

    iceoryx2::prelude::set_log_level(iceoryx2::prelude::LogLevel::Error);
    let names =
        ServiceNames::new(&format!("noalloc{}-{}", std::process::id(), monotonic_ns())).unwrap();
    let node = services::create_node::<ipc::Service>(&names, "test").unwrap();
    let frame_pub = services::frames(&node, &names)
        .unwrap()
        .publisher_builder()
        .create()
        .unwrap();
    let io = ServoIo::new(&node, &names).unwrap();
    let mut reader = ScrewReader::new(&services::screw_board(&node, &names).unwrap()).unwrap();

    let cfg = Config::default();
    let cam = camera(&cfg);
    let spec = goal_spec(&cam, &desired_pose());
    let mut cycle = new_cycle();
    cycle.set_task(task_for(&cfg, &spec));
    let mut pose = start_pose();
    let (mut held, mut screw, mut record) = (
        FeatureFrame::EMPTY,
        VelocityScrew::zero(ScrewStatus::NoGoal),
        TelemetryRecord::EMPTY,
    );
    let mut moving = 0;
    let mut stalls = viservo_daemon::stall::StallLog::new();
    let before = on_this_thread();
    for k in 1..=3000u64 {
        let now = monotonic_ns();
        // The sender's side (the sim's), outside the counted region.
        frame_pub.send_copy(render(&cam, &pose, k, now)).unwrap();
        counted(|| {
            use viservo_daemon::stall::{self, WaitProbe};
            let cpu_start = stall::thread_cpu_ns();
            let mut probe = WaitProbe::new(monotonic_ns());
            probe.spun(&mut stalls, monotonic_ns());
            let received = io.receive_newest(0, &mut held, |_| {});
            let n_new = received.new_frames;
            let t = monotonic_ns();
            let input = CycleInput {
                deadline_ns: t,
                cycle_start_ns: t,
                receive_ns: t,
                frame: (n_new > 0).then_some(&held),
                shutting_down: false,
            };
            cycle.step(&input, &mut screw, &mut record);
            screw.sequence = k;
            screw.publish_ns = monotonic_ns();
            io.publish(&screw);
            let end = monotonic_ns();
            probe.finish(&mut stalls, t, end, stall::thread_cpu_ns() - cpu_start);
            let split = stall::split_frame_misses(
                n_new,
                received.oldest_publish_ns,
                held.publish_ns,
                screw.publish_ns,
                500_000,
                &stalls,
            );
            std::hint::black_box(split);
        });
        let got = reader.next_new().expect("every screw is new to the reader");
        assert_eq!((got.sequence, got.frame_sequence), (k, k));
        if matches!(got.status(), Some(ScrewStatus::Ok | ScrewStatus::Converged)) {
            moving += 1;
        }
        pose = integrate(&pose, &got.screw, 0.01);
    }
    let allocations = on_this_thread() - before;
    assert_eq!(
        allocations, 0,
        "{allocations} allocations in 3000 IPC cycles"
    );
    assert!(
        moving > 2900,
        "the law ran on the received frames: {moving}"
    );
}

/// Cycles over real ports while peers come and go: a second frame publisher joins between
/// cycles and a screw listener in the middle of one (between its receive and its publish),
/// as a client or the sim starting late does, and both leave later. Returns the allocations
/// counted inside the cycles' regions (receive and publish only; the law is covered above).
fn allocations_in_cycles_with_peer_churn(maintain_between_cycles: bool) -> u64 {
    use iceoryx2::prelude::ipc;
    use viservo_daemon::servo_io::ServoIo;
    use viservo_protocol::services;
    use viservo_protocol::{monotonic_ns, FeatureFrame, ServiceNames};

    iceoryx2::prelude::set_log_level(iceoryx2::prelude::LogLevel::Error);
    let names =
        ServiceNames::new(&format!("churn{}-{}", std::process::id(), monotonic_ns())).unwrap();
    let node = services::create_node::<ipc::Service>(&names, "test").unwrap();
    let frames = services::frames(&node, &names).unwrap();
    let first_pub = frames.publisher_builder().create().unwrap();
    let wake = services::wake_event(&node, &names.screw()).unwrap();
    let io = ServoIo::new(&node, &names).unwrap();
    let (mut held, screw) = (
        FeatureFrame::EMPTY,
        VelocityScrew::zero(ScrewStatus::NoGoal),
    );
    let (mut late_pub, mut listener) = (None, None);
    let (mut received, mut notified) = (0, 0);
    let before = on_this_thread();
    for k in 1..=500u64 {
        // Outside the regions: the peers' own side.
        match k {
            100 => late_pub = Some(frames.publisher_builder().create().unwrap()),
            300 => late_pub = None,
            400 => listener = None,
            _ => {}
        }
        let mut frame = FeatureFrame::EMPTY;
        frame.sequence = k;
        match &late_pub {
            Some(p) => p.send_copy(frame).unwrap(),
            None => first_pub.send_copy(frame).unwrap(),
        };
        if maintain_between_cycles {
            io.maintain_connections();
        }
        received += counted(|| io.receive_newest(0, &mut held, |_| {}).new_frames);
        if k == 200 {
            listener = Some(wake.listener_builder().create().unwrap());
        }
        counted(|| io.publish(&screw));
        if let Some(l) = &listener {
            notified += l.try_wait(|_| {}).unwrap_or(0);
        }
    }
    // Frames from both publishers arrived (a new publisher's first frame may precede the
    // subscriber's connection to it and be lost; none other is).
    assert!(received >= 495, "{received} of 500 frames received");
    assert!(notified > 0, "the late listener was woken by the screws");
    on_this_thread() - before
}

/// Peers coming and going cost the servo cycle no allocation: the runtime connects them in
/// `ServoIo::maintain_connections` between cycles, and a listener that joined mid-cycle in
/// `ServoIo::publish`, counted apart. Without the first the same churn is connected inside
/// `receive` and `notify`, and allocates there (CI of 6ac14b7: 124 allocations counted in a
/// clock-mode bench whose frame source started late).
#[test]
fn peers_joining_and_leaving_mid_run_allocate_nothing_in_the_cycle() {
    let connecting_before = viservo_daemon::alloc_count::allocations_connecting_peers();
    assert_eq!(allocations_in_cycles_with_peer_churn(true), 0);
    assert!(
        viservo_daemon::alloc_count::allocations_connecting_peers() > connecting_before,
        "the listener that joined mid-cycle was connected as connection setup"
    );
    let unmaintained = allocations_in_cycles_with_peer_churn(false);
    assert!(
        unmaintained > 0,
        "the churn reaches the ports' connection updates"
    );
}
