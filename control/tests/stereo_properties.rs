//! Property tests of the planned stereo tasks over random goals (noise-free, ground truth).

use nalgebra::Vector3;
use proptest::prelude::*;
use serde_json::{json, Value};
use viservo_control::stereo::sim::prepare;
use viservo_control::stereo::{RigScenario, StereoSetpoints, TaskKind};
use viservo_geometry::so3;

fn base() -> Value {
    let path = format!(
        "{}/../config/scenarios/stereo_rotation_first.json",
        env!("CARGO_MANIFEST_DIR")
    );
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]
    #[test]
    fn random_goals_give_rigid_paths_whose_rotation_fixes_the_centre(
        tx in -0.08f64..0.08, ty in -0.06f64..0.06, tz in 0.8f64..1.1,
        rx in -0.3f64..0.3, ry in -0.3f64..0.3, rz in -0.5f64..0.5,
        kind in prop_oneof![Just("translation"), Just("rotation-first"), Just("rotation-last")],
        fraction in 0.2f64..0.8,
    ) {
        let mut j = base();
        j["desired_rig_pose"] = json!({"t": [tx, ty, tz], "theta_u": [rx, ry, rz]});
        j["task"]["type"] = json!(kind);
        j["task"]["rotation_fraction"] = json!(fraction);
        let scn = RigScenario::from_json(&j).unwrap();
        let p = prepare(&scn).unwrap();
        let mut sp = Box::<StereoSetpoints>::default();
        let euclid = |s: f64, sp: &mut StereoSetpoints| -> Vec<Vector3<f64>> {
            p.task.sample_path(s, 0.0, sp).unwrap();
            (0..sp.n).map(|i| scn.true_point(&sp.left[i], &sp.right[i]).unwrap()).collect()
        };
        let x0 = euclid(0.0, &mut sp);
        for k in 1..=8 {
            let s = k as f64 / 8.0;
            let x = euclid(s, &mut sp);
            // Rigid: every pairwise distance of the true configuration is kept.
            for i in 0..x.len() {
                for m in (i + 1)..x.len() {
                    prop_assert!(((x[i] - x[m]).norm() - (x0[i] - x0[m]).norm()).abs() < 1e-8);
                }
            }
            // The centre: fixed at its start during a first rotation, at its goal during a last one.
            let (l, r) = p.pair.project(&p.task.centre_at(s).unwrap());
            let c = scn.true_point(&(l.xy() / l.z), &(r.xy() / r.z)).unwrap();
            let start = scn.in_camera(0, &scn.initial, &scn.centre);
            let goal = scn.in_camera(0, &scn.desired, &scn.centre);
            match scn.task {
                TaskKind::RotationFirst if s <= fraction => prop_assert!((c - start).norm() < 1e-8),
                TaskKind::RotationLast if s >= 1.0 - fraction => prop_assert!((c - goal).norm() < 1e-8),
                _ => {}
            }
        }
        // Translation tasks keep the orientation; rotation tasks end with the goal's.
        let x1 = euclid(1.0, &mut sp);
        let goal: Vec<_> = scn.target_points.iter().map(|x| scn.in_camera(0, &scn.desired, x)).collect();
        let end_error = x1.iter().zip(&goal).map(|(a, b)| (a - b).norm()).fold(0.0, f64::max);
        if scn.task == TaskKind::Translation {
            let rotation = so3::angle(&(scn.desired.rotation.transpose() * scn.initial.rotation));
            prop_assert!(rotation < 1e-9 || end_error > 1e-6, "a rotated goal cannot be reached");
        } else {
            prop_assert!(end_error < 1e-8, "end of path misses the goal by {}", end_error);
        }
    }
}
