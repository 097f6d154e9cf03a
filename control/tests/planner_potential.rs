//! Potential-field planning (Mezouar Sec. 8) on the displacement of Sec. 8.2, where classical
//! IBVS and PBVS lose points from the image.

mod planner_common;

use nalgebra::{Vector2, Vector6};
use planner_common::{scenario, track, Scenario};
use viservo_control::arm::Arm;
use viservo_control::arm::Joints;
use viservo_control::interaction::{point_interaction, NormalEquations6};
use viservo_control::law::tracking::{Tracking, TrackingConfig};
use viservo_control::planner::potential::{build, descend, reconstruct, ArmMount, PotentialPath};
use viservo_control::planner::{
    build_plan, Criterion, GinfSource, Plan, PlanContext, PlannedSample,
};
use viservo_geometry::se3::exp_map_direct;
use viservo_geometry::{so3, Pose};

const NAME: &str = "potential_sec82_visibility_joints";

fn inside(ctx: &PlanContext, pose: &Pose) -> bool {
    ctx.target_points.iter().all(|p| {
        let x = pose.transform_point(p);
        ctx.camera.project(&x).is_some_and(|q| {
            q.x >= 0.0 && q.x <= ctx.image_size.0 && q.y >= 0.0 && q.y <= ctx.image_size.1
        })
    })
}

/// Runs a classical law (screw from the current pose) and says whether a point ever left the
/// image (or went behind the camera) before convergence.
fn loses_points(ctx: &PlanContext, law: impl Fn(&Pose) -> Vector6<f64>) -> bool {
    let mut pose = ctx.initial_pose;
    for _ in 0..3000 {
        if !inside(ctx, &pose) {
            return true;
        }
        pose = exp_map_direct(&law(&pose), 0.01).inverse().compose(&pose);
    }
    false
}

#[test]
fn classical_ibvs_and_pbvs_lose_points_from_the_image() {
    let sc = scenario(NAME);
    let ctx = &sc.ctx;
    // Mezouar Sec. 8.2's displacement: theta-u = (37, 45, 125) deg and |t| = |(82, 80, 45)| cm
    // (c*Mc; the file takes t = -(82, 80, 45) cm, which keeps the target in front of both views).
    let d = ctx.desired_pose.compose(&ctx.initial_pose.inverse());
    let tu = d.theta_u().map(f64::to_degrees);
    assert!(
        (tu - nalgebra::Vector3::new(37.0, 45.0, 125.0)).norm() < 1e-9,
        "{tu:?}"
    );
    assert!((d.translation + nalgebra::Vector3::new(0.82, 0.80, 0.45)).norm() < 1e-9);
    assert!(inside(ctx, &ctx.initial_pose) && inside(ctx, &ctx.desired_pose));
    let lambda = 1.0;
    // PBVS (FORMAT.md): v = -lambda R^T c*t_c, w = -lambda theta-u(c*R_c).
    let pbvs = |pose: &Pose| {
        let dc = ctx.desired_pose.compose(&pose.inverse());
        let v = -(dc.rotation.transpose() * dc.translation) * lambda;
        let w = -so3::log(&dc.rotation) * lambda;
        Vector6::new(v.x, v.y, v.z, w.x, w.y, w.z)
    };
    // IBVS with the interaction matrix at the desired features (the classical choice of
    // Mezouar Sec. 5) and the true desired depths.
    let desired: Vec<Vector2<f64>> = ctx
        .desired_pixels
        .iter()
        .map(|p| ctx.camera.pixel_to_normalized(p))
        .collect();
    let ibvs = |pose: &Pose| {
        let mut ne = NormalEquations6::new();
        for (p, sd) in ctx.target_points.iter().zip(&desired) {
            let x = pose.transform_point(p);
            let zd = ctx.desired_pose.transform_point(p).z;
            let s = Vector2::new(x.x / x.z, x.y / x.z);
            ne.push(&point_interaction(sd.x, sd.y, zd), &(s - sd));
        }
        ne.solve().unwrap() * -lambda
    };
    assert!(loses_points(ctx, pbvs), "PBVS kept every point");
    assert!(loses_points(ctx, ibvs), "IBVS kept every point");
}

fn plan_points_inside(sc: &Scenario, plan: &dyn viservo_control::planner::Plan) -> f64 {
    // Smallest distance (px) of a planned point to the image border over the whole plan.
    let mut sample = PlannedSample::default();
    let (w, h) = sc.ctx.image_size;
    let mut margin = f64::INFINITY;
    for k in 0..=2000 {
        plan.sample(plan.duration() * k as f64 / 2000.0, &mut sample)
            .unwrap();
        for i in 0..sample.n {
            let p = sc.ctx.camera_estimate.normalized_to_pixel(&sample.s[i]);
            margin = margin.min(p.x).min(w - p.x).min(p.y).min(h - p.y);
        }
    }
    margin
}

/// The scenario's arm: the PUMA 560 at its initial joints with its hand-eye mount.
fn mount(sc: &Scenario) -> ArmMount {
    let a = sc.spec.potential.clone().unwrap().arm.unwrap();
    ArmMount {
        arm: Arm::by_name(&a.model).unwrap(),
        initial_joints: a.initial_joints,
        hand_eye: a.hand_eye.unwrap().to_pose("hand_eye").unwrap(),
    }
}

/// Largest |normalised joint| (1 = at a limit) over a joint path.
fn worst_joint(arm: &Arm, joints: &[Joints]) -> f64 {
    joints.iter().fold(0.0_f64, |m, q| {
        arm.normalized(q).iter().fold(m, |m, v| m.max(v.abs()))
    })
}

/// Largest distance (m, rad) between forward kinematics of the planned joints and the planned
/// camera pose bMc* c*Mc_k, bMc* = bMe(q_0) eMc (c*Mc_0)^-1.
fn fk_inconsistency(m: &ArmMount, path: &PotentialPath) -> f64 {
    let b_m_d = m
        .arm
        .camera_pose(&path.joints[0], &m.hand_eye)
        .compose(&path.poses[0].inverse());
    path.poses
        .iter()
        .zip(&path.joints)
        .map(|(pose, q)| {
            let rest = m
                .arm
                .camera_pose(q, &m.hand_eye)
                .inverse()
                .compose(&b_m_d.compose(pose));
            rest.translation.norm().max(so3::angle(&rest.rotation))
        })
        .fold(0.0, f64::max)
}

#[test]
fn potential_plan_keeps_every_point_in_the_image_and_every_fk_consistent_joint_in_its_limits() {
    let sc = scenario(NAME);
    let pspec = sc.spec.potential.clone().unwrap();
    let plan = build(
        &sc.ctx,
        &pspec,
        Criterion::Acceleration,
        GinfSource::Estimated,
        12.0,
    )
    .unwrap();
    let margin = plan_points_inside(&sc, &plan);
    println!(
        "potential plan: {} steps, closest approach to the border {margin:.1} px",
        plan.path().poses.len()
    );
    assert!(
        margin > 0.0,
        "a planned point leaves the image ({margin} px)"
    );
    // The joints are those the arm has at the planned camera poses (d-hat* = d*: the
    // reconstruction is metric, so the planned poses are the arm's).
    let m = mount(&sc);
    let gap = fk_inconsistency(&m, plan.path());
    println!("largest |FK(q_k) - planned pose| {gap:.2e}");
    assert!(
        gap < 1e-8,
        "planned joints off the planned camera path by {gap}"
    );
    for q in &plan.path().joints {
        assert!(
            m.arm.check_limits(q).is_ok(),
            "joint limit violated at {q:?}"
        );
    }
    let worst = worst_joint(&m.arm, &plan.path().joints);
    println!("largest normalised joint position {worst:.3}");
    assert!(
        worst < 0.9,
        "a joint within 10% of the half-range of a limit: {worst}"
    );
    // The start and the goal postures are well inside the limits (PLANNERS.md, "Sec. 8.2 on
    // the PUMA 560"): at least 15% of each range from either limit.
    let b_m_o = m
        .arm
        .camera_pose(&m.initial_joints, &m.hand_eye)
        .compose(&sc.ctx.initial_pose);
    println!(
        "target in the base frame: t {:.3?}, theta-u {:.3?}",
        b_m_o.translation.as_slice(),
        b_m_o.theta_u().as_slice()
    );
    for q in [&plan.path().joints[0], plan.path().joints.last().unwrap()] {
        let n = m.arm.normalized(q);
        println!(
            "posture {:.1?} deg, normalised {n:.2?}",
            q.map(f64::to_degrees)
        );
        assert!(n.iter().all(|v| v.abs() < 0.7), "{n:?}");
    }
    // It ends on the desired image.
    let mut s = PlannedSample::default();
    plan.sample(plan.duration(), &mut s).unwrap();
    for i in 0..s.n {
        let p = sc.ctx.camera_estimate.normalized_to_pixel(&s.s[i]);
        assert!((p - sc.ctx.desired_pixels[i]).norm() < 1e-6);
    }
    // The same plan through the public entry point.
    assert!(build_plan(&sc.spec, &sc.ctx).is_ok());
}

#[test]
fn each_repulsive_potential_is_needed() {
    let sc = scenario(NAME);
    let pspec = sc.spec.potential.clone().unwrap();
    let recon = reconstruct(&sc.ctx, GinfSource::Estimated).unwrap();
    let m = mount(&sc);
    let run = |spec: &viservo_control::planner::PotentialSpec, arm: Option<&ArmMount>| {
        descend(
            &recon,
            &sc.ctx.camera_estimate,
            sc.ctx.image_size,
            spec,
            arm,
        )
    };
    // Without the visibility force the planner drives points out of the image (it stops
    // against the border).
    let mut no_vis = pspec.clone();
    no_vis.visibility_gain = 0.0;
    assert!(matches!(
        run(&no_vis, None),
        Err(viservo_control::ControlError::Planner { .. })
    ));
    // With both forces every joint stays inside.
    let with = run(&pspec, Some(&m)).unwrap();
    let worst = worst_joint(&m.arm, &with.joints);
    println!("largest normalised joint with the joint potential: {worst:.3}");
    assert!(worst < 0.9);
    // Without the joint force (visibility only, Mezouar Fig. 20) the camera path needs joints
    // beyond a limit: the arm following it by inverse kinematics leaves its range.
    let free = run(&pspec, None).unwrap();
    let mut q = m.initial_joints;
    let b_m_d = m
        .arm
        .camera_pose(&q, &m.hand_eye)
        .compose(&free.poses[0].inverse());
    // (The IK does not clamp: the joints it finds are the ones the path needs.)
    let mut beyond = (0, 0.0_f64);
    for pose in &free.poses {
        q = m
            .arm
            .camera_ik(&q, &m.hand_eye, &b_m_d.compose(pose), 1e-9, 50)
            .unwrap();
        for (j, v) in m.arm.normalized(&q).iter().enumerate() {
            if v.abs() > beyond.1 {
                beyond = (j, v.abs());
            }
        }
    }
    println!(
        "without the joint potential q{} reaches {:.3} of its half-range",
        beyond.0 + 1,
        beyond.1
    );
    assert!(
        beyond.1 > 1.0,
        "every joint stayed inside without the joint force"
    );
    // With the arm but no joint force the descent stops against that limit.
    let mut no_joint = pspec.clone();
    no_joint.joint_gain = 0.0;
    let stuck = run(&no_joint, Some(&m));
    assert!(
        matches!(stuck, Err(viservo_control::ControlError::Planner { .. })),
        "without the joint potential the arm should stop against a limit: {:?}",
        stuck.map(|p| p.poses.len())
    );
}

#[test]
fn potential_plan_is_tracked() {
    let sc = scenario(NAME);
    let plan = build_plan(&sc.spec, &sc.ctx).unwrap();
    let run = track(plan.as_ref(), &sc.ctx, sc.gain, sc.dt, 2.0);
    println!(
        "potential plan tracked: max {:.3} px, final {:.2e} px",
        run.max_tracking_px, run.final_px
    );
    assert!(run.max_tracking_px < 1.0 && run.final_px < 1e-3);
    assert!(run.poses.iter().all(|p| inside(&sc.ctx, p)));
}

/// The plan tracked by the camera on the arm (the in-process counterpart of the sim's
/// eye-in-hand mode): the tracking law's screw is mapped to joint velocities through J_c,
/// integrated at 1 kHz, and the camera pose follows from forward kinematics,
/// cMo = (bMe(q) eMc)^-1 bMo. Every joint stays inside its range, every point in the image,
/// and the arm reaches the goal.
#[test]
fn potential_plan_is_tracked_by_the_arm() {
    let sc = scenario(NAME);
    let plan = build_plan(&sc.spec, &sc.ctx).unwrap();
    let m = mount(&sc);
    let ctx = &sc.ctx;
    let law = Tracking::new(TrackingConfig {
        gain: sc.gain,
        feedforward: true,
    })
    .unwrap();
    let mut q = m.initial_joints;
    let b_m_o = m
        .arm
        .camera_pose(&q, &m.hand_eye)
        .compose(&ctx.initial_pose);
    let (dt, substeps) = (sc.dt, 10);
    let steps = ((plan.duration() + 2.0) / dt).round() as usize;
    let mut sample = PlannedSample::default();
    let mut current = vec![Vector2::zeros(); ctx.target_points.len()];
    let (mut worst, mut border) = (0.0_f64, f64::INFINITY);
    let (w, h) = ctx.image_size;
    let mut pose = ctx.initial_pose;
    for k in 0..=steps {
        plan.sample(k as f64 * dt, &mut sample).unwrap();
        for (i, p) in ctx.target_points.iter().enumerate() {
            let px = ctx
                .camera
                .project(&pose.transform_point(p))
                .expect("in front");
            border = border.min(px.x).min(w - px.x).min(px.y).min(h - px.y);
            current[i] = ctx.camera_estimate.pixel_to_normalized(&px);
        }
        let screw = law.compute(&current, &sample).unwrap().screw;
        for _ in 0..substeps {
            let q_dot = m.arm.joint_velocity(&q, &m.hand_eye, &screw).unwrap();
            for j in 0..6 {
                q[j] += q_dot[j] * dt / substeps as f64;
            }
            assert!(m.arm.check_limits(&q).is_ok(), "joint limit at {q:?}");
            worst = worst.max(worst_joint(&m.arm, &[q]));
            pose = m.arm.camera_pose(&q, &m.hand_eye).inverse().compose(&b_m_o);
        }
    }
    let final_px = ctx
        .target_points
        .iter()
        .zip(&ctx.desired_pixels)
        .map(|(p, d)| (ctx.camera.project(&pose.transform_point(p)).unwrap() - d).norm())
        .fold(0.0, f64::max);
    println!(
        "tracked on the arm: closest approach to the border {border:.1} px, largest \
         normalised joint {worst:.3}, final error {final_px:.2e} px"
    );
    assert!(border > 0.0);
    assert!(worst < 0.9);
    assert!(final_px < 1e-3);
}
