//! Wire layout, enum and name round trips, and an in-process round trip through every service.

use std::mem::{align_of, size_of};

use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use viservo_protocol::*;

#[test]
fn payload_sizes_and_alignments_are_fixed() {
    // The sizes are the wire contract: a change here must bump PROTOCOL_VERSION.
    assert_eq!(size_of::<FeaturePoint>(), 24);
    assert_eq!(size_of::<FeatureFrame>(), 40 + 24 * MAX_FRAME_POINTS);
    assert_eq!(size_of::<VelocityScrew>(), 8 + 10 * 8 + 6 * 8 + 2 * 8 + 8);
    assert_eq!(size_of::<ImagePoints>(), 8 + 24 * MAX_FRAME_POINTS);
    assert_eq!(size_of::<GoalOptions>(), 10 * 4 + 6 * 8);
    assert_eq!(
        size_of::<GoalSpec>(),
        16 + size_of::<GoalOptions>()
            + (2 + MAX_RELAY_IMAGES) * size_of::<ImagePoints>()
            + size_of::<StereoOptions>()
            + METADATA_LEN
    );
    assert_eq!(size_of::<StereoOptions>(), 4 * 4 + 3 * 8);
    assert_eq!(size_of::<CycleStats>(), 19 * 8);
    assert_eq!(
        size_of::<DaemonStatus>(),
        6 * 4 + 6 * 8 + 2 * 8 + size_of::<CycleStats>()
    );
    assert_eq!(size_of::<PoseWire>(), 48);
    assert_eq!(size_of::<SimTruePose>(), 24 + 48 + 48);
    for align in [
        align_of::<FeatureFrame>(),
        align_of::<VelocityScrew>(),
        align_of::<GoalRequest>(),
        align_of::<GoalResponse>(),
        align_of::<DaemonStatus>(),
        align_of::<SimControlRequest>(),
        align_of::<SimControlResponse>(),
        align_of::<SimTruePose>(),
    ] {
        assert_eq!(align, 8);
    }
}

#[test]
fn type_names_are_the_wire_identity() {
    // SAFETY: reading the declared identity; layouts are checked above.
    unsafe {
        assert_eq!(
            <FeatureFrame as ZeroCopySend>::type_name(),
            "viservo::FeatureFrame"
        );
        assert_eq!(
            <VelocityScrew as ZeroCopySend>::type_name(),
            "viservo::VelocityScrew"
        );
        assert_eq!(
            <GoalRequest as ZeroCopySend>::type_name(),
            "viservo::GoalRequest"
        );
        assert_eq!(
            <GoalResponse as ZeroCopySend>::type_name(),
            "viservo::GoalResponse"
        );
        assert_eq!(
            <DaemonStatus as ZeroCopySend>::type_name(),
            "viservo::DaemonStatus"
        );
        assert_eq!(
            <SimTruePose as ZeroCopySend>::type_name(),
            "viservo::SimTruePose"
        );
    }
}

#[test]
fn wire_enums_round_trip_and_reject_unknown_values() {
    for s in ScrewStatus::ALL {
        assert_eq!(ScrewStatus::from_u32(s.as_u32()), Some(*s));
    }
    for op in GoalOp::ALL {
        assert_eq!(GoalOp::from_u32(op.as_u32()), Some(*op));
    }
    for c in RejectCode::ALL {
        assert_eq!(RejectCode::from_u32(c.as_u32()), Some(*c));
    }
    for s in DaemonState::ALL {
        assert_eq!(DaemonState::from_u32(s.as_u32()), Some(*s));
    }
    assert_eq!(ScrewStatus::from_u32(13), None);
    assert_eq!(GoalOp::from_u32(0), None);
    assert_eq!(LawKind::from_u32(4), None);
    for k in StereoTaskKind::ALL {
        assert_eq!(StereoTaskKind::from_u32(k.as_u32()), Some(*k));
    }
    assert_eq!(StereoTaskKind::from_u32(3), None);
    assert_eq!(StereoProfileKind::from_u32(2), None);
    // A calibration translation is a commanded motion; waiting for the plan holds the robot.
    assert!(!ScrewStatus::Calibrating.forces_zero());
    assert!(ScrewStatus::Planning.forces_zero());
    assert_eq!(SimOp::from_u32(99), None);
    assert!(ScrewStatus::StaleFrame.forces_zero());
    assert!(!ScrewStatus::Ok.forces_zero());
}

#[test]
fn service_names_carry_the_prefix_and_reject_bad_prefixes() {
    let n = ServiceNames::new("robot-2.cell_a").unwrap();
    assert_eq!(n.frames(), "robot-2.cell_a/frames");
    assert_eq!(n.screw(), "robot-2.cell_a/screw");
    assert_eq!(n.goal(), "robot-2.cell_a/goal");
    assert_eq!(n.status(), "robot-2.cell_a/status");
    assert_eq!(n.sim_control(), "robot-2.cell_a/sim/control");
    assert_eq!(n.sim_pose(), "robot-2.cell_a/sim/pose");
    assert_eq!(n.node("daemon"), "robot-2.cell_a-daemon");
    assert_eq!(ServiceNames::default().prefix(), DEFAULT_PREFIX);
    for bad in ["", "a/b", "with space", &"x".repeat(65)] {
        assert!(
            matches!(
                ServiceNames::new(bad),
                Err(ProtocolError::InvalidPrefix { .. })
            ),
            "{bad:?}"
        );
    }
}

#[test]
fn frame_push_respects_capacity() {
    let mut f = FeatureFrame::new(1, 7, 123);
    for i in 0..MAX_FRAME_POINTS {
        f.push(FeaturePoint::new(i as u32, i as f64, 2.0 * i as f64))
            .unwrap();
    }
    assert_eq!(
        f.push(FeaturePoint::new(99, 0.0, 0.0)),
        Err(ProtocolError::TooManyPoints {
            capacity: MAX_FRAME_POINTS
        })
    );
    assert_eq!(f.points().len(), MAX_FRAME_POINTS);
    assert_eq!(f.points()[5], FeaturePoint::new(5, 5.0, 10.0));
    // A sender that lies about n_points is clamped, never read out of bounds.
    f.n_points = u32::MAX;
    assert_eq!(f.points().len(), MAX_FRAME_POINTS);
}

#[test]
fn goal_spec_bytes_round_trip() {
    let mut spec = GoalSpec::EMPTY;
    spec.camera_id = 1;
    spec.goal = ImagePoints::from_points(&[
        FeaturePoint::new(3, 100.5, 200.25),
        FeaturePoint::new(9, -1.0, 1e-9),
    ])
    .unwrap();
    spec.options.gain = 0.7;
    spec.options.law = LawKind::RufHoraud.as_u32();
    spec.goal_second = ImagePoints::from_points(&[
        FeaturePoint::new(3, 90.5, 201.0),
        FeaturePoint::new(9, -3.0, 2.0),
    ])
    .unwrap();
    spec.stereo.task = StereoTaskKind::RotationLast.as_u32();
    spec.stereo.centre_id = 9;
    spec.stereo.accel = 0.1;
    spec.stereo.decel = 0.3;
    spec.stereo.rotation_fraction = 0.4;
    spec.metadata = text::encode("taught at pose A").unwrap();
    let bytes = spec.as_bytes().to_vec();
    assert_eq!(bytes.len(), size_of::<GoalSpec>());
    let back = GoalSpec::from_bytes(&bytes).unwrap();
    assert_eq!(back, spec);
    assert_eq!(back.as_bytes(), &bytes[..]);
    assert_eq!(back.metadata().unwrap(), "taught at pose A");
    assert!(GoalSpec::from_bytes(&bytes[1..]).is_none());
}

#[test]
fn goal_request_and_response_helpers() {
    let r = GoalRequest::library(GoalOp::LibraryShow, "home").unwrap();
    assert_eq!(r.op(), Some(GoalOp::LibraryShow));
    assert_eq!(r.name().unwrap(), "home");
    assert!(GoalRequest::library(GoalOp::LibraryAdd, &"n".repeat(NAME_LEN + 1)).is_err());
    let no = GoalResponse::reject(GoalOp::SetGoal.as_u32(), RejectCode::PointCount, "too few");
    assert!(!no.is_accepted());
    assert_eq!(no.reject_code(), Some(RejectCode::PointCount));
    assert_eq!(no.reason(), "too few");
    let yes = GoalResponse::accept(GoalOp::Stop.as_u32(), "stopped");
    assert!(yes.is_accepted());
    assert_eq!(yes.reject_code(), Some(RejectCode::None));
}

/// Builds every service in-process (local services, so the test leaves no shared memory),
/// and round-trips one payload through each.
#[test]
fn every_service_round_trips_in_process() {
    let names = ServiceNames::new("protocol-test").unwrap();
    let node = services::create_node::<local::Service>(&names, "test").unwrap();

    let frames = services::frames(&node, &names).unwrap();
    let fpub = frames.publisher_builder().create().unwrap();
    let fsub = frames.subscriber_builder().create().unwrap();
    let mut frame = FeatureFrame::new(0, 42, 1000);
    frame.push(FeaturePoint::new(4, 1.5, 2.5)).unwrap();
    fpub.send_copy(frame).unwrap();
    assert_eq!(*fsub.receive().unwrap().unwrap(), frame);

    let board = services::screw_board(&node, &names).unwrap();
    let mut reader = services::ScrewReader::new(&board).unwrap();
    assert_eq!(reader.next_new(), None, "nothing before the first screw");
    let writer = services::ScrewWriter::new(&board).unwrap();
    assert_eq!(writer.slot(), 0);
    let mut screw = VelocityScrew::zero(ScrewStatus::Ok);
    screw.screw = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
    screw.sequence = 1;
    screw.publish_ns = 10;
    writer.publish(screw).unwrap();
    assert_eq!(reader.next_new(), Some(screw));
    assert_eq!(reader.next_new(), None, "the same screw is not new twice");
    // A reader opened later sees the latest value (the board holds it).
    let opened = services::screw_board(&node, &names).unwrap();
    assert_eq!(
        services::ScrewReader::new(&opened).unwrap().next_new(),
        Some(screw)
    );
    // One live writer per board: a second daemon on the prefix is refused.
    assert!(services::ScrewWriter::new(&opened).is_err());
    // A successor of a cleanly stopped writer gets the slot back; its screws (newer stamps,
    // sequence restarted) are new to the reader.
    drop(writer);
    let successor = services::ScrewWriter::new(&board).unwrap();
    assert_eq!(successor.slot(), 0);
    screw.sequence = 1;
    screw.publish_ns = 20;
    successor.publish(screw).unwrap();
    assert_eq!(reader.next_new(), Some(screw));

    let status = services::status(&node, &names).unwrap();
    let stpub = status.publisher_builder().create().unwrap();
    let mut st = DaemonStatus::new();
    st.stats.cycles = 77;
    stpub.send_copy(st).unwrap();
    let stsub = status.subscriber_builder().create().unwrap();
    stpub.update_connections().unwrap();
    assert_eq!(stsub.receive().unwrap().unwrap().stats.cycles, 77);

    let goal = services::goal_server_side(&node, &names, ServiceLimits::default()).unwrap();
    let opened = services::goal_client_side(&node, &names).unwrap();
    let server = goal.server_builder().create().unwrap();
    let client = opened.client_builder().create().unwrap();
    let pending = client.send_copy(GoalRequest::new(GoalOp::Stop)).unwrap();
    let active = server.receive().unwrap().unwrap();
    assert_eq!(active.op(), Some(GoalOp::Stop));
    active
        .send_copy(GoalResponse::accept(active.op, "ok"))
        .unwrap();
    drop(active);
    let answer = pending.receive().unwrap().unwrap();
    assert!(answer.is_accepted());

    let sim = services::sim_control_server_side(&node, &names).unwrap();
    let sim_client_side = services::sim_control_client_side(&node, &names).unwrap();
    let sim_server = sim.server_builder().create().unwrap();
    let sim_client = sim_client_side.client_builder().create().unwrap();
    let pose = PoseWire {
        translation: [0.1, 0.2, 1.0],
        theta_u: [0.0, 0.0, 0.3],
    };
    let pending = sim_client
        .send_copy(SimControlRequest::new(SimOp::SetPose, pose))
        .unwrap();
    let active = sim_server.receive().unwrap().unwrap();
    assert_eq!(active.pose, pose);
    active
        .send_copy(SimControlResponse::ok(active.op, active.pose))
        .unwrap();
    drop(active);
    assert_eq!(pending.receive().unwrap().unwrap().pose, pose);

    let poses = services::sim_pose(&node, &names).unwrap();
    let ppub = poses.publisher_builder().create().unwrap();
    let psub = poses.subscriber_builder().create().unwrap();
    ppub.send_copy(SimTruePose::new(5, 9, pose)).unwrap();
    assert_eq!(psub.receive().unwrap().unwrap().sequence, 5);

    let evt = services::wake_event(&node, &names.frames()).unwrap();
    let notifier = evt.notifier_builder().create().unwrap();
    let listener = evt.listener_builder().create().unwrap();
    notifier.notify().unwrap();
    let mut woken = 0;
    listener.try_wait(|_| woken += 1).unwrap();
    assert_eq!(woken, 1);
}

#[test]
fn goal_client_side_fails_without_a_server() {
    let names = ServiceNames::new("protocol-test-nobody").unwrap();
    let node = services::create_node::<local::Service>(&names, "test").unwrap();
    assert!(matches!(
        services::goal_client_side(&node, &names),
        Err(ProtocolError::Service { .. })
    ));
}

#[test]
fn request_ids_are_nonzero_and_change_from_call_to_call() {
    let ids: Vec<u32> = (0..1000).map(|_| services::fresh_request_id()).collect();
    assert!(ids.iter().all(|&id| id != 0));
    assert!(
        ids.windows(2).all(|w| w[0] != w[1]),
        "two calls in a row share an id"
    );
    // `call` keeps an id its request already has.
    use services::Request;
    let r = GoalRequest::new(GoalOp::Stop).with_request_id(5);
    assert_eq!(r.with_call_id(9).request_id, 5);
    assert_eq!(GoalRequest::new(GoalOp::Stop).with_call_id(9).request_id, 9);
}

#[test]
fn call_reports_a_missing_server_after_its_timeout() {
    let names = ServiceNames::new("protocol-test-call").unwrap();
    let node = services::create_node::<local::Service>(&names, "test").unwrap();
    let service = services::goal_server_side(&node, &names, ServiceLimits::default()).unwrap();
    let client = service.client_builder().create().unwrap();
    let err = services::call(
        &client,
        GoalRequest::new(GoalOp::Stop),
        std::time::Duration::from_millis(50),
    )
    .unwrap_err();
    assert!(err.to_string().contains("no server connected"), "{err}");
}

#[test]
fn goal_spec_layout_version_is_pinned_to_its_size() {
    // The goal library stores GoalSpec bytes tagged with GOAL_SPEC_LAYOUT. A change of
    // GoalSpec's size must bump GOAL_SPEC_LAYOUT (and this pair); a change of its field order
    // at equal size must too (goal.rs says so at the constant).
    assert_eq!((GOAL_SPEC_LAYOUT, size_of::<GoalSpec>()), (2, 15840));
}
