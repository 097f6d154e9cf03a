//! Relay images (Mezouar Sec. 7): retrieval by Dijkstra in the match graph, and the piecewise
//! collineation path through the relays.

mod planner_common;

use planner_common::{pose, project_all, scenario, track};
use viservo_control::planner::relay::{build, relay_sequence};
use viservo_control::planner::GinfSource;
use viservo_control::ControlError;
use viservo_geometry::Pose;

/// Images 0..=6 along a path; image i holds features 10 i .. 10 i + 25, so neighbours share 15
/// features and images two apart share 5.
fn chain_library() -> Vec<(u64, Vec<u64>)> {
    (0..7u64)
        .map(|i| (i, (10 * i..10 * i + 25).collect()))
        .collect()
}

#[test]
fn dijkstra_finds_the_expected_relay_sequence() {
    let mut lib = chain_library();
    // Steps of one cost 6 / 15 = 0.4, steps of two 3 / 5 = 0.6.
    assert_eq!(
        relay_sequence(&lib, 0, 6, 2).unwrap(),
        vec![0, 1, 2, 3, 4, 5, 6]
    );
    assert_eq!(relay_sequence(&lib, 6, 2, 2).unwrap(), vec![6, 5, 4, 3, 2]);
    // With at least 16 shared features no edge is left.
    assert!(matches!(
        relay_sequence(&lib, 0, 6, 16),
        Err(ControlError::Planner { .. })
    ));
    // A decoy sharing 3 features with both ends is a worse route (2 / 3 > 0.4)...
    lib.push((99, vec![0, 1, 2, 60, 61, 62]));
    assert_eq!(
        relay_sequence(&lib, 0, 6, 2).unwrap(),
        vec![0, 1, 2, 3, 4, 5, 6]
    );
    // ...one sharing 20 with each end is better (2 / 20).
    lib.pop();
    lib.push((99, (0..20).chain(60..80).collect()));
    assert_eq!(relay_sequence(&lib, 0, 6, 2).unwrap(), vec![0, 99, 6]);
    assert!(relay_sequence(&lib, 0, 1234, 2).is_err());
    assert!(relay_sequence(&lib, 0, 6, 0).is_err());
    lib.push((3, vec![]));
    assert!(relay_sequence(&lib, 0, 6, 2).is_err(), "repeated image id");
}

#[test]
fn relay_plan_passes_through_each_relay_image() {
    let base = scenario("relay_two_views");
    let relays: Vec<Pose> = base.json["planner"]["relays"]
        .as_array()
        .unwrap()
        .iter()
        .map(pose)
        .collect();
    let mut bad = base.ctx.clone();
    bad.camera_estimate =
        viservo_geometry::CameraIntrinsics::new(525.0, 175.0, 350.0, 220.0, 0.0).unwrap();
    for (label, ctx, ginf) in [
        (
            "estimated G_inf, correct K",
            &base.ctx,
            GinfSource::Estimated,
        ),
        ("true G_inf, correct K", &base.ctx, GinfSource::True),
        ("true G_inf, wrong K", &bad, GinfSource::True),
    ] {
        let plan = build(
            ctx,
            &relays,
            base.spec.criterion.unwrap(),
            base.spec.path,
            ginf,
            12.0,
        )
        .unwrap();
        let times = plan.segment_times().to_vec();
        assert_eq!(times.len(), relays.len() + 2);
        let mut views = vec![ctx.initial_pose];
        views.extend(relays.iter().copied());
        views.push(ctx.desired_pose);
        let mut worst = 0.0_f64;
        for (t, view) in times.iter().zip(&views) {
            let image = project_all(&ctx.camera, view, &ctx.target_points);
            for (i, p) in image.iter().enumerate() {
                worst = worst.max((plan.pixel(*t, i).unwrap() - p).norm());
            }
        }
        println!("{label}: segment times {times:.2?}, worst {worst:.2e} px at the relays");
        assert!(worst < 1e-6, "{label}: {worst} px");
    }
}

#[test]
fn relay_plan_is_tracked() {
    let sc = scenario("relay_two_views");
    let plan = viservo_control::planner::build_plan(&sc.spec, &sc.ctx).unwrap();
    assert_eq!(plan.duration(), 12.0);
    let run = track(plan.as_ref(), &sc.ctx, sc.gain, sc.dt, 1.0);
    println!(
        "relay plan tracked: max {:.3} px, final {:.2e} px",
        run.max_tracking_px, run.final_px
    );
    assert!(run.max_tracking_px < 0.5 && run.final_px < 1e-3);
}
