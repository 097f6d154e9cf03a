//! The closed-form Mezouar-Chaumette plan against the true optimal camera path.

mod planner_common;

use nalgebra::{Matrix3, Vector3};
use planner_common::{displacement, scenario, Scenario};
use viservo_control::planner::collineation::{collineation_exp, collineation_log};
use viservo_control::planner::mezouar::{build, CollineationPlan};
use viservo_control::planner::{Criterion, GinfSource, PathForm, Plan, PlannedSample};
use viservo_geometry::{so3, CameraIntrinsics, Pose};

const D_STAR: f64 = 0.6; // distance of the reference plane (z = 0 of the object) at the goal

fn plan_of(sc: &Scenario) -> CollineationPlan {
    let s = &sc.spec;
    build(&sc.ctx, s.criterion.unwrap(), s.path, s.ginf, s.duration).unwrap()
}

/// The true minimum-energy/acceleration path at parameter q: c*R_c(q) on the geodesic to I,
/// c*t_c(q) = (1 - q) c*t_c(0) (Mezouar eq. 13 with the straight optical centre). Returns cMo.
fn optimal_pose(initial: &Pose, desired: &Pose, q: f64) -> Pose {
    let dc0 = desired.compose(&initial.inverse()); // c*Mc(0)
    let r = so3::exp(&(so3::log(&dc0.rotation) * (1.0 - q)));
    let dc = Pose::new(r, dc0.translation * (1.0 - q));
    dc.inverse().compose(desired)
}

/// The camera pose the plan implies at time t, read back from its collineation at infinity and
/// epipole with the TRUE K: R = K^-1 G_inf K, b/d* = K^-1 gamma; returns c*Mc.
fn planned_camera(plan: &CollineationPlan, k: &CameraIntrinsics, t: f64) -> Pose {
    let st = plan.state(t);
    let r = k.inverse_matrix() * st.ginf * k.matrix();
    let b = k.inverse_matrix() * st.epipole * D_STAR;
    Pose::new(r, b).inverse()
}

/// Max distance of the optical centre from the straight segment, over the path length, and the
/// max rotation error to the geodesic (rad).
fn path_errors(sc: &Scenario, plan: &CollineationPlan, criterion: Criterion) -> (f64, f64) {
    let c0 = planned_camera(plan, &sc.ctx.camera, 0.0).translation;
    let dc0 = sc.ctx.desired_pose.compose(&sc.ctx.initial_pose.inverse());
    assert!(
        (c0 - dc0.translation).norm() < 1e-9,
        "the plan starts at the initial pose"
    );
    let (len, u) = (c0.norm(), c0.normalize());
    let (mut dev, mut rot) = (0.0_f64, 0.0_f64);
    for k in 0..=200 {
        let t = plan.duration() * k as f64 / 200.0;
        let p = planned_camera(plan, &sc.ctx.camera, t);
        let c = p.translation;
        dev = dev.max((c - u * c.dot(&u)).norm() / len);
        let (q, _) = criterion.profile(t / plan.duration());
        let geodesic = so3::exp(&(so3::log(&dc0.rotation) * (1.0 - q)));
        rot = rot.max(so3::distance(&p.rotation, &geodesic));
    }
    (dev, rot)
}

#[test]
fn scenario_is_the_generic_displacement() {
    let sc = scenario("mezouar_energy_straight");
    let (angle, dist) = displacement(&sc.ctx.initial_pose, &sc.ctx.desired_pose);
    assert!(
        (50f64.to_radians()..70f64.to_radians()).contains(&angle),
        "angle {angle}"
    );
    assert!((0.35..0.45).contains(&dist), "distance {dist}");
}

#[test]
fn straight_plan_moves_centre_on_line_and_rotation_on_geodesic() {
    for name in ["mezouar_energy_straight", "mezouar_acceleration_straight"] {
        let sc = scenario(name);
        let plan = plan_of(&sc);
        let (dev, rot) = path_errors(&sc, &plan, sc.spec.criterion.unwrap());
        assert!(
            dev < 0.01,
            "{name}: centre deviation {dev} of the path length"
        );
        assert!(
            rot < 0.1f64.to_radians(),
            "{name}: rotation off the geodesic by {rot} rad"
        );
        // In fact both are exact to rounding:
        assert!(dev < 1e-9 && rot < 1e-9, "{name}: {dev} {rot}");
    }
}

#[test]
fn literal_form_curves_the_optical_centre() {
    let sc = scenario("mezouar_energy_literal");
    let plan = plan_of(&sc);
    let (dev, rot) = path_errors(&sc, &plan, Criterion::Energy);
    println!(
        "literal eq. 11 + 28: optical centre off the straight line by {:.1}% of the path",
        dev * 100.0
    );
    // The rotation is the same geodesic; only b(t) = (1 - q) b0 (straight in the moving frame)
    // bends the centre: 24% of the path length for this ~58 deg / 41 cm displacement (13.5% on
    // the note's 60 deg / 39 cm one).
    assert!(rot < 1e-9);
    assert!((0.15..0.35).contains(&dev), "deviation {dev}");
}

#[test]
fn planned_images_match_the_true_optimal_path() {
    for name in ["mezouar_energy_straight", "mezouar_acceleration_straight"] {
        let mut sc = scenario(name);
        for ginf in [GinfSource::Estimated, GinfSource::True] {
            sc.spec.ginf = ginf;
            let plan = plan_of(&sc);
            let (q_of, t_end) = (sc.spec.criterion.unwrap(), plan.duration());
            let mut worst = 0.0_f64;
            for k in 0..=100 {
                let t = t_end * k as f64 / 100.0;
                let (q, _) = q_of.profile(t / t_end);
                let pose = optimal_pose(&sc.ctx.initial_pose, &sc.ctx.desired_pose, q);
                for (i, p) in sc.ctx.target_points.iter().enumerate() {
                    let truth = sc.ctx.camera.project(&pose.transform_point(p)).unwrap();
                    worst = worst.max((plan.pixel(t, i).unwrap() - truth).norm());
                }
            }
            assert!(worst < 1e-6, "{name} {ginf:?}: {worst} px");
        }
    }
}

#[test]
fn with_known_ginf_the_plan_does_not_depend_on_the_intrinsics() {
    let bad = scenario("mezouar_true_ginf_bad_calibration");
    let mut good = scenario("mezouar_true_ginf_bad_calibration");
    good.ctx.camera_estimate = good.ctx.camera;
    let (pb, pg) = (plan_of(&bad), plan_of(&good));
    let mut worst = 0.0_f64;
    for k in 0..=100 {
        let t = pb.duration() * k as f64 / 100.0;
        for i in 0..bad.ctx.target_points.len() {
            worst = worst.max((pb.pixel(t, i).unwrap() - pg.pixel(t, i).unwrap()).norm());
        }
    }
    assert!(worst < 1e-6, "{worst} px between correct and wrong K-hat");
}

#[test]
fn estimated_ginf_with_wrong_intrinsics_still_starts_and_ends_on_the_images() {
    let mut sc = scenario("mezouar_true_ginf_bad_calibration");
    sc.spec.ginf = GinfSource::Estimated;
    let plan = plan_of(&sc);
    for (i, (a, b)) in sc
        .ctx
        .initial_pixels
        .iter()
        .zip(&sc.ctx.desired_pixels)
        .enumerate()
    {
        assert!((plan.pixel(0.0, i).unwrap() - a).norm() < 1e-6);
        assert!((plan.pixel(plan.duration(), i).unwrap() - b).norm() < 1e-6);
    }
}

#[test]
fn feedforward_and_depths_match_the_truth() {
    for name in [
        "mezouar_energy_straight",
        "mezouar_acceleration_straight",
        "mezouar_energy_literal",
    ] {
        let sc = scenario(name);
        let plan = plan_of(&sc);
        let (mut a, mut b, mut c) = (
            PlannedSample::default(),
            PlannedSample::default(),
            PlannedSample::default(),
        );
        let h = 1e-5;
        for k in 1..50 {
            let t = plan.duration() * k as f64 / 50.0;
            plan.sample(t - h, &mut a).unwrap();
            plan.sample(t + h, &mut b).unwrap();
            plan.sample(t, &mut c).unwrap();
            for i in 0..c.n {
                let fd = (b.s[i] - a.s[i]) / (2.0 * h);
                assert!(
                    (fd - c.s_dot[i]).norm() < 1e-7,
                    "{name} t={t} point {i}: {fd} vs {}",
                    c.s_dot[i]
                );
            }
        }
        // Planned depths: with d-hat* = d* and correct K they are the true depths along the
        // planned path (checked on the straight plans, whose poses are the optimal ones).
        if sc.spec.path == PathForm::Straight {
            let q_of = sc.spec.criterion.unwrap();
            for k in 0..=20 {
                let t = plan.duration() * k as f64 / 20.0;
                plan.sample(t, &mut c).unwrap();
                let (q, _) = q_of.profile(t / plan.duration());
                let pose = optimal_pose(&sc.ctx.initial_pose, &sc.ctx.desired_pose, q);
                for (i, p) in sc.ctx.target_points.iter().enumerate() {
                    let z = pose.transform_point(p).z;
                    assert!(
                        (c.depth[i] - z).abs() < 1e-9,
                        "{name}: depth {} vs {z}",
                        c.depth[i]
                    );
                }
            }
        }
        plan.sample(plan.duration() + 1.0, &mut c).unwrap();
        assert!(c.finished && c.s_dot[..c.n].iter().all(|v| v.norm() == 0.0));
    }
}

/// Pure rotation (Prop. 2) and pure translation (Prop. 3): the plan needs no G_inf and does not
/// depend on K-hat even with G_inf estimated.
#[test]
fn pure_rotation_and_translation_plans_do_not_depend_on_the_intrinsics() {
    let base = scenario("mezouar_true_ginf_bad_calibration");
    let desired = base.ctx.desired_pose;
    let rot =
        Pose::new(so3::exp(&Vector3::new(0.2, -0.3, 0.9)), Vector3::zeros()).compose(&desired);
    let trans = Pose::new(Matrix3::identity(), Vector3::new(0.1, -0.08, 0.25)).compose(&desired);
    for (label, initial) in [("rotation", rot), ("translation", trans)] {
        let mk = |est: CameraIntrinsics| {
            let mut ctx = planner_common::context(base.ctx.camera, est, initial, desired, 1.2);
            ctx.reference_points = Some([0, 1, 2]);
            let plan = build(
                &ctx,
                Criterion::Acceleration,
                PathForm::Straight,
                GinfSource::Estimated,
                4.0,
            )
            .unwrap_or_else(|e| panic!("{label} {est:?}: {e}"));
            (ctx, plan)
        };
        let (ctx, good) = mk(base.ctx.camera);
        let (_, bad) = mk(base.ctx.camera_estimate);
        let mut worst = (0.0_f64, 0.0_f64);
        for k in 0..=40 {
            let t = 4.0 * k as f64 / 40.0;
            let (q, _) = Criterion::Acceleration.profile(t / 4.0);
            let pose = optimal_pose(&ctx.initial_pose, &ctx.desired_pose, q);
            for (i, p) in ctx.target_points.iter().enumerate() {
                let truth = ctx.camera.project(&pose.transform_point(p)).unwrap();
                worst.0 = worst.0.max((good.pixel(t, i).unwrap() - truth).norm());
                worst.1 = worst.1.max((bad.pixel(t, i).unwrap() - truth).norm());
            }
        }
        assert!(worst.0 < 1e-6 && worst.1 < 1e-6, "{label}: {worst:?} px");
    }
}

#[test]
fn collineation_log_and_exp_invert_each_other_for_any_intrinsics() {
    let k = CameraIntrinsics::new(500.0, 420.0, 300.0, 200.0, 3.0).unwrap();
    for tu in [
        Vector3::new(0.1, 0.2, -0.3),
        Vector3::new(1.2, -2.0, 1.1),
        Vector3::new(0.0, 0.0, 3.1),
    ] {
        let r = so3::exp(&tu);
        // Any scale and sign of the collineation (eq. 21's real cube root).
        let m = k.matrix() * r * k.inverse_matrix() * -2.5;
        let log = collineation_log(&m).unwrap();
        assert!((log.theta - tu.norm()).abs() < 1e-9);
        let back = k.inverse_matrix() * collineation_exp(&log, 1.0) * k.matrix();
        assert!((back - r).norm() < 1e-9, "{tu}");
        let half = k.inverse_matrix() * collineation_exp(&log, 0.5) * k.matrix();
        assert!((half - so3::exp(&(tu * 0.5))).norm() < 1e-9);
    }
    // Not similar to a rotation: real eigenvalues off the unit circle, or a trace mismatch.
    assert!(collineation_log(&Matrix3::from_diagonal(&Vector3::new(2.0, 1.0, 0.5))).is_err());
    let stretched = k.matrix()
        * so3::exp(&Vector3::new(0.3, 0.1, 0.2))
        * Matrix3::from_diagonal(&Vector3::new(1.0, 1.3, 1.0));
    assert!(collineation_log(&stretched).is_err());
}

/// A planar target: no parallax, the epipole comes from Phi0 alone and every tau_i is 0; the
/// decomposition's two candidates are told apart by the normal facing the camera.
#[test]
fn planar_target_plan_matches_the_optimal_path() {
    let sc = scenario("mezouar_acceleration_straight");
    let mut ctx = sc.ctx.clone();
    ctx.target_points.iter_mut().for_each(|p| p.z = 0.0);
    ctx.desired_pixels =
        planner_common::project_all(&ctx.camera, &ctx.desired_pose, &ctx.target_points);
    ctx.initial_pixels =
        planner_common::project_all(&ctx.camera, &ctx.initial_pose, &ctx.target_points);
    for ginf in [GinfSource::Estimated, GinfSource::True] {
        let plan = build(
            &ctx,
            Criterion::Acceleration,
            PathForm::Straight,
            ginf,
            10.0,
        )
        .unwrap();
        assert!(plan.points().tau.iter().all(|t| t.abs() < 1e-9));
        let mut worst = 0.0_f64;
        for k in 0..=50 {
            let t = 10.0 * k as f64 / 50.0;
            let (q, _) = Criterion::Acceleration.profile(t / 10.0);
            let pose = optimal_pose(&ctx.initial_pose, &ctx.desired_pose, q);
            for (i, p) in ctx.target_points.iter().enumerate() {
                let truth = ctx.camera.project(&pose.transform_point(p)).unwrap();
                worst = worst.max((plan.pixel(t, i).unwrap() - truth).norm());
            }
        }
        assert!(worst < 1e-6, "{ginf:?}: {worst} px");
    }
}
