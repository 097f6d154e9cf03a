//! Ruf-Horaud stereo-rig tasks against ground truth: rigid and uniform set-points, centre points
//! fixed by the rotations, velocity profile, closed-loop tracking to the goal, noise.

use nalgebra::{Vector2, Vector3, Vector4};
use serde_json::{json, Value};
use viservo_control::stereo::sim::prepare;
use viservo_control::stereo::{
    run_rig_scenario, PreparedTask, RigError, RigScenario, StereoSetpoints, TaskKind,
};
use viservo_geometry::projective::{estimate_displacement, DisplacementInvariants};
use viservo_geometry::Pose;

fn load(name: &str) -> Value {
    let path = format!(
        "{}/../config/scenarios/stereo_{name}.json",
        env!("CARGO_MANIFEST_DIR")
    );
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

const TASKS: [&str; 3] = ["translation", "rotation_first", "rotation_last"];

fn setup(json: &Value) -> (RigScenario, PreparedTask) {
    let scenario = RigScenario::from_json(json).unwrap();
    let prepared = prepare(&scenario).unwrap();
    (scenario, prepared)
}

/// The set-points at path parameter s triangulated with the TRUE rig: Euclidean points in the
/// true left camera frame.
fn euclidean_setpoints(scn: &RigScenario, p: &PreparedTask, s: f64) -> Vec<Vector3<f64>> {
    let mut sp = Box::<StereoSetpoints>::default();
    p.task.sample_path(s, 0.0, &mut sp).unwrap();
    (0..sp.n)
        .map(|i| scn.true_point(&sp.left[i], &sp.right[i]).unwrap())
        .collect()
}

fn euclidean_centre(scn: &RigScenario, p: &PreparedTask, s: f64) -> Vector3<f64> {
    let (l, r) = p.pair.project(&p.task.centre_at(s).unwrap());
    scn.true_point(&(l.xy() / l.z), &(r.xy() / r.z)).unwrap()
}

/// The reconstruction of the set-points at s (triangulated with the task's own camera pair).
fn reconstruction(p: &PreparedTask, s: f64) -> Vec<Vector4<f64>> {
    let mut sp = Box::<StereoSetpoints>::default();
    p.task.sample_path(s, 0.0, &mut sp).unwrap();
    (0..sp.n)
        .map(|i| p.pair.triangulate(&sp.left[i], &sp.right[i]).unwrap())
        .collect()
}

/// (translation phase interval, rotation phase interval) in path parameter.
fn phases(kind: TaskKind, f: f64) -> ((f64, f64), Option<(f64, f64)>) {
    match kind {
        TaskKind::Translation => ((0.0, 1.0), None),
        TaskKind::RotationFirst => ((f, 1.0), Some((0.0, f))),
        TaskKind::RotationLast => ((0.0, 1.0 - f), Some((1.0 - f, 1.0))),
    }
}

#[test]
fn noise_free_setpoints_are_rigid_projective_displacements_of_the_start() {
    for name in TASKS {
        let (scn, p) = setup(&load(name));
        let start = reconstruction(&p, 0.0);
        let (trans, rot) = phases(scn.task, scn.timing.rotation_fraction);
        for k in 0..=20 {
            let s = k as f64 / 20.0;
            let h = estimate_displacement(&start, &reconstruction(&p, s)).unwrap();
            let inv = DisplacementInvariants::of(&h).unwrap();
            assert!(
                inv.rigidity_residual() < 1e-9,
                "{name} s={s}: residual {}",
                inv.rigidity_residual()
            );
            // Sec. 3: rank(H/gamma - I) = 1 along a translation from the start, 2 along a rotation
            // about a fixed axis, up to 3 once both are composed.
            let rank = inv.rank(1e-6);
            let pure_translation = scn.task != TaskKind::RotationFirst && s <= trans.1 + 1e-12;
            let pure_rotation =
                scn.task == TaskKind::RotationFirst && rot.is_some_and(|r| s <= r.1);
            if s > 0.0 && pure_translation {
                assert_eq!(rank, 1, "{name} s={s} {:?}", inv.singular_values);
                assert!((inv.char_poly[0] - 4.0).abs() < 1e-9);
            } else if s > 0.0 && pure_rotation {
                assert_eq!(rank, 2, "{name} s={s} {:?}", inv.singular_values);
            } else {
                assert!(rank <= 3, "{name} s={s} {:?}", inv.singular_values);
            }
        }
        // Euclidean rigidity: the true distances between set-point configurations never change.
        let x0 = euclidean_setpoints(&scn, &p, 0.0);
        for k in 1..=10 {
            let x = euclidean_setpoints(&scn, &p, k as f64 / 10.0);
            for i in 0..x.len() {
                for j in (i + 1)..x.len() {
                    let d = ((x[i] - x[j]).norm() - (x0[i] - x0[j]).norm()).abs();
                    assert!(d < 1e-9, "{name}: distance {i}-{j} changed by {d} m");
                }
            }
        }
    }
}

#[test]
fn noise_free_translations_are_uniform_in_euclidean_distance() {
    for name in TASKS {
        let (scn, p) = setup(&load(name));
        let ((a, b), _) = phases(scn.task, scn.timing.rotation_fraction);
        let (xa, xb) = (
            euclidean_setpoints(&scn, &p, a),
            euclidean_setpoints(&scn, &p, b),
        );
        for k in 0..=16 {
            let u = k as f64 / 16.0;
            let x = euclidean_setpoints(&scn, &p, a + (b - a) * u);
            for i in 0..x.len() {
                let total = (xb[i] - xa[i]).norm();
                assert!(total > 0.05, "the translation is long enough to test");
                let want = xa[i] + (xb[i] - xa[i]) * u;
                assert!(
                    (x[i] - want).norm() / total < 1e-6,
                    "{name} u={u} point {i}"
                );
            }
        }
    }
}

#[test]
fn rotations_leave_the_centre_point_fixed_and_translations_carry_it_to_its_goal() {
    for name in TASKS {
        let (scn, p) = setup(&load(name));
        let start = scn.in_camera(0, &scn.initial, &scn.centre);
        let goal = scn.in_camera(0, &scn.desired, &scn.centre);
        let (_, rot) = phases(scn.task, scn.timing.rotation_fraction);
        if let Some((a, b)) = rot {
            // Rotation first: the start position stays put; rotation last: the goal position.
            let fixed = if scn.task == TaskKind::RotationFirst {
                start
            } else {
                goal
            };
            for k in 0..=10 {
                let c = euclidean_centre(&scn, &p, a + (b - a) * k as f64 / 10.0);
                assert!(
                    (c - fixed).norm() < 1e-8,
                    "{name}: centre moved by {} m",
                    (c - fixed).norm()
                );
            }
            // The rotation does move the other points.
            let (x0, x1) = (
                euclidean_setpoints(&scn, &p, a),
                euclidean_setpoints(&scn, &p, b),
            );
            assert!((x0[0] - x1[0]).norm() > 0.01);
        }
        assert!((euclidean_centre(&scn, &p, 0.0) - start).norm() < 1e-8);
        assert!(
            (euclidean_centre(&scn, &p, 1.0) - goal).norm() < 1e-8,
            "{name}: centre misses its goal"
        );
    }
}

#[test]
fn set_points_follow_the_trapezoid_profile_in_time() {
    let (scn, p) = setup(&load("translation"));
    let d = p.task.duration();
    let (s_half, v_half) = p.task.path_parameter(d / 2.0);
    assert!(
        (s_half - 0.5).abs() < 1e-12,
        "symmetric trapezoid: half way at half time"
    );
    assert!(
        (v_half - 1.0 / (0.75 * d)).abs() < 1e-12,
        "cruise speed 1/(lambda T)"
    );
    assert_eq!(p.task.path_parameter(0.0), (0.0, 0.0));
    assert!(p.task.path_parameter(d).1.abs() < 1e-12);
    // The feed-forward derivatives match finite differences of the set-points in time.
    let (mut a, mut b, mut c) = (
        Box::<StereoSetpoints>::default(),
        Box::<StereoSetpoints>::default(),
        Box::<StereoSetpoints>::default(),
    );
    let h = 1e-5;
    for t in [0.7, 2.5, 4.0, 6.9] {
        p.task.sample(t - h, &mut a).unwrap();
        p.task.sample(t + h, &mut b).unwrap();
        p.task.sample(t, &mut c).unwrap();
        for i in 0..c.n {
            let fd = (b.left[i] - a.left[i]) / (2.0 * h);
            assert!(
                (fd - c.left_dot[i]).norm() < 1e-6 * (1.0 + fd.norm()),
                "t={t}"
            );
        }
    }
    p.task.sample(d + 1.0, &mut c).unwrap();
    assert!(c.finished && c.left_dot[..c.n].iter().all(|v| *v == Vector2::zeros()));
    // Rotation-first: each phase starts and stops at rest.
    let (_, q) = setup(&load("rotation_first"));
    let f = scn.timing.rotation_fraction;
    let (s, v) = q.task.path_parameter(f * d);
    assert!((s - f).abs() < 1e-12 && v.abs() < 1e-12);
}

#[test]
fn noise_free_tracking_reaches_the_goal_within_a_hundredth_of_a_millimetre() {
    for name in TASKS {
        let out = run_rig_scenario(&load(name)).unwrap();
        let s = &out.summary;
        assert!(s.stopped.is_none() && s.converged, "{name}: {s:?}");
        eprintln!(
            "{name}: final error {:.2e} m, {:.2e} deg",
            s.final_translation_error_m, s.final_rotation_error_deg
        );
        assert!(
            s.final_translation_error_m < 1e-5,
            "{name}: {} m",
            s.final_translation_error_m
        );
        assert!(s.final_rotation_error_deg < 1e-3);
        assert_eq!(
            s.points_left_image, 0,
            "{name}: the scenario keeps every point in view"
        );
        // The CSV of FORMAT.md: 15 fixed columns, then 2 cameras x (pixels, planned pixels).
        let n = 12;
        assert_eq!(out.header.len(), 15 + 8 * n);
        assert_eq!(out.header[15], "l_u0");
        assert_eq!(out.header[15 + 4 * n], "l_us0");
        assert!(out.rows.iter().all(|r| r.len() == out.header.len()));
        assert_eq!(out.rows.len(), s.iterations);
        let mut csv = Vec::new();
        out.write_csv(&mut csv).unwrap();
        let text = String::from_utf8(csv).unwrap();
        assert_eq!(text.lines().count(), 1 + out.rows.len());
        assert!(
            text.starts_with("iter,t,tx,ty,tz,tux,tuy,tuz,vx,vy,vz,wx,wy,wz,err_norm,l_u0,l_v0,")
        );
        // The rig follows the plan in space: during the rotation phase the centre point stays at
        // its start (rotation first) or goal (rotation last) position in the left camera.
        let scn = RigScenario::from_json(&load(name)).unwrap();
        let (_, rot) = phases(scn.task, scn.timing.rotation_fraction);
        if let Some((a, b)) = rot {
            let fixed_pose = if scn.task == TaskKind::RotationFirst {
                scn.initial
            } else {
                scn.desired
            };
            let fixed = scn.in_camera(0, &fixed_pose, &scn.centre);
            let mut worst: f64 = 0.0;
            for row in &out.rows {
                let t = row[1].unwrap();
                let s = t / scn.timing.duration;
                if s > a + 0.02 && s < b - 0.02 {
                    let v = |k: usize| row[k].unwrap();
                    let pose = Pose::from_translation_theta_u(
                        &Vector3::new(v(2), v(3), v(4)),
                        &Vector3::new(v(5), v(6), v(7)),
                    );
                    worst = worst.max((scn.in_camera(0, &pose, &scn.centre) - fixed).norm());
                }
            }
            eprintln!(
                "{name}: centre drift during the rotation {:.3} mm",
                worst * 1e3
            );
            // ~4.5 mm: the feed-forward goes through the believed mounts (1 deg, 5 mm off).
            assert!(
                worst < 0.01,
                "{name}: the tracked centre drifts by {worst} m while rotating"
            );
        }
        // Row 0: the planned pixels are the start image; the last row: the goal.
        let last = out.rows.last().unwrap();
        for k in 0..(4 * n) {
            let (measured, planned) = (last[15 + k].unwrap(), last[15 + 4 * n + k].unwrap());
            assert!((measured - planned).abs() < 0.01, "{name}: column {k}");
        }
    }
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

#[test]
fn with_half_a_pixel_of_noise_paths_stay_uniform_and_the_rig_ends_near_the_goal() {
    for name in TASKS {
        let mut uniformity = Vec::new();
        let mut final_err = Vec::new();
        for seed in 0..20u64 {
            let mut json = load(name);
            json["noise_px"] = json!(0.5);
            json["seed"] = json!(seed);
            // Uniformity of the planned translation: the true position of the centre point along
            // it against the fraction of its total Euclidean distance.
            let (scn, p) = setup(&json);
            let ((a, b), _) = phases(scn.task, scn.timing.rotation_fraction);
            let c0 = euclidean_centre(&scn, &p, a);
            let c1 = euclidean_centre(&scn, &p, b);
            let mut worst: f64 = 0.0;
            for k in 1..10 {
                let u = k as f64 / 10.0;
                let frac =
                    (euclidean_centre(&scn, &p, a + (b - a) * u) - c0).norm() / (c1 - c0).norm();
                worst = worst.max((frac - u).abs());
            }
            uniformity.push(worst);
            // Closed loop (coarser period to keep the test short).
            json["tracking"]["dt"] = json!(0.04);
            let out = run_rig_scenario(&json).unwrap();
            assert!(
                out.summary.stopped.is_none(),
                "{name} seed {seed}: {:?}",
                out.summary.stopped
            );
            final_err.push(out.summary.final_translation_error_m);
        }
        let worst_final = final_err.iter().cloned().fold(0.0, f64::max);
        let (mu, mf) = (median(&mut uniformity), median(&mut final_err));
        eprintln!(
            "{name}: uniformity error median {:.3}%, final error median {:.1} mm, worst {:.1} mm",
            mu * 100.0,
            mf * 1e3,
            worst_final * 1e3
        );
        assert!(mu < 0.01, "{name}: uniformity median {mu}");
        assert!(
            worst_final < 0.025,
            "{name}: worst final error {worst_final} m"
        );
    }
}

#[test]
fn bad_rig_scenarios_are_rejected_with_the_field_named() {
    let base = load("rotation_first");
    let field_of = |j: &Value| match RigScenario::from_json(j) {
        Err(RigError::Field { field, .. }) => field,
        Err(RigError::Json(msg)) => format!("json: {msg}"),
        other => panic!("accepted: {other:?}"),
    };
    let mut j = base.clone();
    j["rig"]["cameras"].as_array_mut().unwrap().pop();
    assert_eq!(field_of(&j), "rig.cameras");
    let mut j = base.clone();
    j["task"]["type"] = json!("spiral");
    assert_eq!(field_of(&j), "task.type");
    let mut j = base.clone();
    j["affine_calibration"]["translations"] = json!([[0.0, 0.0, 0.0]]);
    assert_eq!(field_of(&j), "affine_calibration.translations");
    let mut j = base.clone();
    j["tracking"]["gain"] = json!(-1.0);
    assert_eq!(field_of(&j), "tracking");
    let mut j = base.clone();
    j["task"]["profile"] = json!({"type": "trapezoid", "accel": 0.7, "decel": 0.7});
    assert_eq!(field_of(&j), "task.profile");
    let mut j = base.clone();
    j["target_points"] = json!([[0.0, 0.0, 0.0]]);
    assert_eq!(field_of(&j), "target_points");
    let mut j = base.clone();
    j["rig"]["cameras"][0]["camera"]["fx"] = json!(-5.0);
    assert_eq!(field_of(&j), "rig.cameras[0].camera");
    let mut j = base.clone();
    j["tracking"]["bogus"] = json!(1);
    assert!(field_of(&j).starts_with("json:"));
    // A rotation fraction outside (0, 1) is refused by the planner.
    let mut j = base.clone();
    j["task"]["rotation_fraction"] = json!(1.5);
    assert!(matches!(
        run_rig_scenario(&j),
        Err(RigError::Control {
            stage: "planning",
            ..
        })
    ));
    // Coplanar calibration points leave F undetermined: a typed error, no panic.
    let mut j = base;
    let flat: Vec<Value> = (0..12)
        .map(|i| {
            json!([
                0.02 * i as f64 - 0.1,
                0.03 * ((i * 5) % 7) as f64 - 0.1,
                0.0
            ])
        })
        .collect();
    j["target_points"] = Value::Array(flat);
    assert!(matches!(
        run_rig_scenario(&j),
        Err(RigError::Control { .. })
    ));
}
