//! Property test: for random generic displacements the straight closed-form plan is the
//! projection of the target along the true optimal camera path (Mezouar eq. 13 with the
//! optical centre on the straight line), for both criteria and both sources of G_inf.

mod planner_common;

use nalgebra::Vector3;
use planner_common::{context, desired_pose, look_at, target, wide_camera};
use proptest::prelude::*;
use viservo_control::planner::mezouar::build;
use viservo_control::planner::{Criterion, GinfSource, PathForm};
use viservo_geometry::{so3, Pose};

fn visible(pose: &Pose) -> bool {
    let cam = wide_camera();
    target().iter().all(|p| {
        cam.project(&pose.transform_point(p))
            .is_some_and(|q| q.x > 10.0 && q.x < 630.0 && q.y > 10.0 && q.y < 470.0)
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 32, ..ProptestConfig::default() })]
    #[test]
    fn straight_plan_is_the_optimal_path(
        cx in -0.35f64..0.35, cy in -0.35f64..0.35, cz in -0.9f64..-0.35,
        roll in -2.5f64..2.5, acc in any::<bool>(), true_ginf in any::<bool>(),
    ) {
        let initial = look_at(Vector3::new(cx, cy, cz), roll);
        let desired = desired_pose();
        prop_assume!(visible(&initial));
        let cam = wide_camera();
        let ctx = context(cam, cam, initial, desired, 0.6);
        let criterion = if acc { Criterion::Acceleration } else { Criterion::Energy };
        let ginf = if true_ginf { GinfSource::True } else { GinfSource::Estimated };
        let plan = build(&ctx, criterion, PathForm::Straight, ginf, 5.0).unwrap();
        let dc0 = desired.compose(&initial.inverse());
        for k in 0..=20 {
            let t = 5.0 * k as f64 / 20.0;
            let (q, _) = criterion.profile(t / 5.0);
            let r = so3::exp(&(so3::log(&dc0.rotation) * (1.0 - q)));
            let pose = Pose::new(r, dc0.translation * (1.0 - q)).inverse().compose(&desired);
            for (i, p) in ctx.target_points.iter().enumerate() {
                let truth = cam.project(&pose.transform_point(p)).unwrap();
                let planned = plan.pixel(t, i).unwrap();
                prop_assert!((planned - truth).norm() < 1e-6, "t={} point {}: {} px", t, i, (planned - truth).norm());
            }
        }
    }
}
