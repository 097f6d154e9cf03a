//! Measurement (ignored by default): where the tracking error of eq. 35 under bad calibration
//! comes from. Each column replaces one modelled quantity of the loop by the truth:
//!   as is     K-hat and d-hat in L-hat (the law of the project);
//!   d*        the planned depths rescaled by d* / d-hat;
//!   K, d*     the law reads the images with the true K, and d*;
//!   K, Z      the true K and the true current depths: what is left is the plan itself (a
//!             planned image motion the camera cannot make);
//!   dt/10     as is with a ten times smaller step (the discretisation);
//!   no ff     as is without the feed-forward term.
//! `inf`: a point went behind the camera (the loop diverged).
//! Run: cargo test -p viservo-control --test planner_tracking_contributions -- --ignored --nocapture

mod planner_common;

use nalgebra::Vector2;
use planner_common::scenario;
use viservo_control::interaction::{point_interaction, NormalEquations6};
use viservo_control::planner::{build_plan, GinfSource, Plan, PlanContext, PlannedSample};
use viservo_geometry::se3::exp_map_direct;
use viservo_geometry::CameraIntrinsics;

/// What the law is given instead of its own model.
#[derive(Clone, Copy)]
struct Oracle {
    true_camera: bool,
    true_depth_scale: bool,
    true_depths: bool,
    feedforward: bool,
}

const AS_IS: Oracle = Oracle {
    true_camera: false,
    true_depth_scale: false,
    true_depths: false,
    feedforward: true,
};

/// Max over the run of the largest distance (pixels) between a point and its planned image;
/// eq. 35 with L-hat = L(s*(t), Z*(t)) as in `law::tracking`, pieces replaced per `oracle`.
fn max_tracking_px(plan: &dyn Plan, ctx: &PlanContext, dt: f64, oracle: Oracle) -> f64 {
    let (k_hat, k) = (ctx.camera_estimate, ctx.camera);
    let read = if oracle.true_camera { k } else { k_hat };
    let mut sample = PlannedSample::default();
    let mut pose = ctx.initial_pose;
    let mut max_px = 0.0_f64;
    let steps = ((plan.duration() + 1.0) / dt).round() as usize;
    for step in 0..=steps {
        plan.sample(step as f64 * dt, &mut sample).unwrap();
        let mut normal = NormalEquations6::new();
        for (i, p) in ctx.target_points.iter().enumerate() {
            let x = pose.transform_point(p);
            // A point behind the camera: the loop has diverged.
            let Some(px) = k.project(&x) else {
                return f64::INFINITY;
            };
            let planned_px = k_hat.normalized_to_pixel(&sample.s[i]);
            max_px = max_px.max((px - planned_px).norm());
            // The planned pixel velocity, read back with the camera the law uses.
            let sd = sample.s_dot[i];
            let pdot = Vector2::new(k_hat.fx * sd.x + k_hat.skew * sd.y, k_hat.fy * sd.y);
            let dy = pdot.y / read.fy;
            let s_dot = Vector2::new((pdot.x - read.skew * dy) / read.fx, dy);
            let s_star = read.pixel_to_normalized(&planned_px);
            let z = if oracle.true_depths {
                x.z
            } else if oracle.true_depth_scale {
                sample.depth[i] * 0.6 / ctx.depth_estimate
            } else {
                sample.depth[i]
            };
            let ff = if oracle.feedforward {
                s_dot
            } else {
                Vector2::zeros()
            };
            let rhs = ff - (read.pixel_to_normalized(&px) - s_star) * 3.0;
            normal.push(&point_interaction(s_star.x, s_star.y, z), &rhs);
        }
        let Ok(v) = normal.solve() else {
            return f64::INFINITY;
        };
        pose = exp_map_direct(&v, dt).inverse().compose(&pose);
    }
    max_px
}

#[test]
#[ignore = "measurement: prints the contributions to the tracking error"]
fn tracking_error_contributions() {
    println!("gain 3, d-hat = 2 d*, PC1 over 10 s; max tracking error (px)");
    println!("fx-hat fy-hat G_inf           as is    d*   K,d*   K,Z  dt/10  no ff");
    for (fx_hat, fy_hat) in [(175.0, 175.0), (525.0, 525.0), (525.0, 175.0)] {
        for ginf in [
            GinfSource::Estimated,
            GinfSource::SelfCalibrated,
            GinfSource::True,
        ] {
            let mut sc = scenario("mezouar_tracking_bad_calibration");
            assert_eq!(sc.ctx.desired_pose.translation.z, 0.6);
            sc.ctx.camera_estimate =
                CameraIntrinsics::new(fx_hat, fy_hat, 320.0, 240.0, 0.0).unwrap();
            sc.spec.ginf = ginf;
            let plan = build_plan(&sc.spec, &sc.ctx).unwrap();
            let run = |dt, o| max_tracking_px(plan.as_ref(), &sc.ctx, dt, o);
            let depth = Oracle {
                true_depth_scale: true,
                ..AS_IS
            };
            let k_depth = Oracle {
                true_camera: true,
                ..depth
            };
            let k_z = Oracle {
                true_depths: true,
                ..k_depth
            };
            let no_ff = Oracle {
                feedforward: false,
                ..AS_IS
            };
            let (as_is, fine) = (run(0.01, AS_IS), run(0.001, AS_IS));
            println!(
                "{fx_hat:6} {fy_hat:6} {:15} {as_is:6.2} {:5.2} {:5.2} {:5.2} {fine:6.2} {:6.2}",
                format!("{ginf:?}"),
                run(0.01, depth),
                run(0.01, k_depth),
                run(0.01, k_z),
                run(0.01, no_ff)
            );
            // The step is not where the error comes from.
            assert!(
                (as_is - fine).abs() < 0.05 || as_is.min(fine) > 100.0,
                "{as_is} vs {fine}"
            );
        }
    }
}
