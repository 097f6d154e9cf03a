//! Potential-field planning (Mezouar Sec. 8) on the displacement of Sec. 8.2, where classical
//! IBVS and PBVS lose points from the image.

mod planner_common;

use nalgebra::{Vector2, Vector6};
use planner_common::{scenario, track, Scenario};
use viservo_control::arm::Arm;
use viservo_control::interaction::{point_interaction, NormalEquations6};
use viservo_control::planner::potential::{build, descend, reconstruct, ArmMount};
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

#[test]
fn potential_plan_keeps_every_point_in_the_image_and_every_joint_in_its_limits() {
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
    let arm = Arm::puma560();
    let worst = plan.path().joints.iter().fold(0.0_f64, |m, q| {
        assert!(arm.check_limits(q).is_ok(), "joint limit violated at {q:?}");
        arm.normalized(q).iter().fold(m, |m, v| m.max(v.abs()))
    });
    println!("largest normalised joint position {worst:.3}");
    assert!(worst < 1.0);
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
    let a = pspec.arm.clone().unwrap();
    let he = a.hand_eye.unwrap().to_pose("hand_eye").unwrap();
    let mount = ArmMount {
        arm: Arm::puma560(),
        initial_joints: a.initial_joints,
        hand_eye: he,
    };
    // Without the visibility force the planner drives points out of the image (it stops
    // against the border), without the joint force a joint reaches its limit (Fig. 19-20).
    let mut no_vis = pspec.clone();
    no_vis.visibility_gain = 0.0;
    no_vis.arm = None;
    assert!(descend(
        &recon,
        &sc.ctx.camera_estimate,
        sc.ctx.image_size,
        &no_vis,
        None
    )
    .is_err());
    let mut no_joint = pspec.clone();
    no_joint.joint_gain = 0.0;
    let arm = Arm::puma560();
    let worst = |p: &viservo_control::planner::potential::PotentialPath| {
        p.joints.iter().fold(0.0_f64, |m, q| {
            arm.normalized(q).iter().fold(m, |m, v| m.max(v.abs()))
        })
    };
    let with = descend(
        &recon,
        &sc.ctx.camera_estimate,
        sc.ctx.image_size,
        &pspec,
        Some(&mount),
    )
    .unwrap();
    println!(
        "largest normalised joint with the joint potential: {:.3}",
        worst(&with)
    );
    assert!(worst(&with) < 1.0);
    let stuck = descend(
        &recon,
        &sc.ctx.camera_estimate,
        sc.ctx.image_size,
        &no_joint,
        Some(&mount),
    );
    assert!(
        matches!(stuck, Err(viservo_control::ControlError::Planner { .. })),
        "without the joint potential the arm should stop against a limit: {stuck:?}"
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
