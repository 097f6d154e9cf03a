//! Where to put the PUMA 560 for the Mezouar Sec. 8.2 scenario
//! (config/scenarios/potential_sec82_visibility_joints.json; the choice is documented in
//! config/scenarios/PLANNERS.md, "Sec. 8.2 on the PUMA 560"). A seeded random search over the
//! target's pose in the arm's base frame (bMo) and the camera's tilt about the tool x axis
//! (eMc), then a local refinement of the best. For each placement the start camera pose
//! bMc0 = bMo (c0Mo)^-1 is solved by inverse kinematics from several seeds, and the arm follows
//! the geodesic camera path to bMc* = bMo (c*Mo)^-1 (the path of the attractive potential
//! alone). Score: the worst of the smallest singular value of J_c along that path (/ 0.05) and
//! of the joint margins at the start and the goal (/ 0.2, as a fraction of each range), kept
//! only when the path crosses a joint limit (so that the joint force of eq. 41 has to act).
//! The best placements are then run through the planner (eq. 40-41) with and without the
//! joint force.
//!
//! `cargo run -p viservo-control --release --example sec82_arm_placement` (about a minute).

use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use viservo_control::arm::{smallest_singular_value, Arm, Joints};
use viservo_control::planner::potential::{descend, ArmMount, PotentialPath, Reconstruction};
use viservo_control::planner::PotentialSpec;
use viservo_geometry::{so3, CameraIntrinsics, Pose};

const HAND_EYE_T: [f64; 3] = [0.0, 0.0, 0.1];

fn scenario_poses() -> (Pose, Pose) {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../config/scenarios/potential_sec82_visibility_joints.json"
    );
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).expect("scenario")).expect("json");
    let pose = |v: &serde_json::Value| {
        let f = |k: &str, i: usize| v[k][i].as_f64().expect("number");
        Pose::from_translation_theta_u(
            &Vector3::new(f("t", 0), f("t", 1), f("t", 2)),
            &Vector3::new(f("theta_u", 0), f("theta_u", 1), f("theta_u", 2)),
        )
    };
    (pose(&s["initial_pose"]), pose(&s["desired_pose"]))
}

/// Worst-case (singular value, limit margin) along the geodesic path from q0's camera pose.
fn follow(
    arm: &Arm,
    e_m_c: &Pose,
    q0: Joints,
    b_m_d: &Pose,
    d_m_c0: &Pose,
) -> Option<(f64, f64, f64, Joints)> {
    let t0 = d_m_c0.translation;
    let tu0 = so3::log(&d_m_c0.rotation);
    let mut q = q0;
    let (mut smin, mut margin, mut ends) = (f64::INFINITY, f64::INFINITY, f64::INFINITY);
    for k in 0..=100 {
        let s = 1.0 - k as f64 / 100.0;
        let d_m_c = Pose::new(so3::exp(&(tu0 * s)), t0 * s);
        q = arm
            .camera_ik(&q, e_m_c, &b_m_d.compose(&d_m_c), 1e-9, 100)
            .ok()?;
        smin = smin.min(smallest_singular_value(&arm.camera_jacobian(&q, e_m_c)));
        for (j, v) in q.iter().enumerate() {
            let (lo, hi) = arm.limits[j];
            let m = (v - lo).min(hi - v) / (hi - lo);
            margin = margin.min(m);
            if k == 0 || k == 100 {
                ends = ends.min(m);
            }
        }
    }
    Some((smin, margin, ends, q))
}

struct Candidate {
    score: f64,
    smin: f64,
    margin: f64,
    b_m_o: Pose,
    tilt: f64,
    q0: Joints,
    qd: Joints,
}

/// The best start posture (from `seeds`) of a placement and its score: the worst of the
/// smallest singular value along the path (/ 0.05), the joint margin along the path (/ 0.05)
/// and the joint margin at the start and the goal (/ 0.2).
fn evaluate(
    arm: &Arm,
    c0_m_o: &Pose,
    d_m_o: &Pose,
    b_m_o: Pose,
    tilt: f64,
    seeds: &[Joints],
) -> Option<Candidate> {
    let e_m_c = Pose::new(
        so3::exp(&Vector3::new(tilt, 0.0, 0.0)),
        Vector3::from(HAND_EYE_T),
    );
    let d_m_c0 = d_m_o.compose(&c0_m_o.inverse());
    let b_m_c0 = b_m_o.compose(&c0_m_o.inverse());
    let b_m_d = b_m_o.compose(&d_m_o.inverse());
    let mut found: Option<Candidate> = None;
    for seed in seeds {
        let Ok(q0) = arm.camera_ik(seed, &e_m_c, &b_m_c0, 1e-9, 300) else {
            continue;
        };
        if let Some((smin, margin, ends, qd)) = follow(arm, &e_m_c, q0, &b_m_d, &d_m_c0) {
            // Start and goal well inside, away from singularities; and the path of the
            // attractive force alone crossing a joint limit (the joint force must act).
            let crossing = if margin < 0.0 { 1.0 } else { -1.0 };
            let score = (smin / 0.05).min(ends / 0.2).min(crossing);
            if found.as_ref().is_none_or(|f| score > f.score) {
                found = Some(Candidate {
                    score,
                    smin,
                    margin,
                    b_m_o,
                    tilt,
                    q0,
                    qd,
                });
            }
        }
    }
    found
}

fn unit(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    loop {
        let v = Vector3::new(
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
        );
        if v.norm() > 1e-3 && v.norm() <= 1.0 {
            return v.normalize();
        }
    }
}

fn main() {
    let arm = Arm::puma560();
    let (c0_m_o, d_m_o) = scenario_poses();
    let mut rng = ChaCha8Rng::seed_from_u64(82);
    let mid_o = (c0_m_o.inverse().translation + d_m_o.inverse().translation) * 0.5;
    let mut best: Vec<Candidate> = Vec::new();
    for _ in 0..3000 {
        // Any orientation of the target; the midpoint of the two camera centres within
        // 0.15..0.45 m of the shoulder (both centres must be within the arm's ~0.9 m reach).
        let r_bo = so3::exp(&(unit(&mut rng) * rng.gen_range(0.0..std::f64::consts::PI)));
        let mid_b = unit(&mut rng) * rng.gen_range(0.15..0.45);
        let b_m_o = Pose::new(r_bo, mid_b - r_bo * mid_o);
        // The camera 10 cm along the tool axis, its optical axis tilted about the tool's x axis.
        let tilt = rng.gen_range(-1.6..1.6);
        let seeds: Vec<Joints> = (0..8)
            .map(|_| {
                let mut q = [0.0; 6];
                for (j, v) in q.iter_mut().enumerate() {
                    let (lo, hi) = arm.limits[j];
                    *v = rng.gen_range(lo..hi);
                }
                q
            })
            .collect();
        if let Some(c) = evaluate(&arm, &c0_m_o, &d_m_o, b_m_o, tilt, &seeds) {
            best.push(c);
        }
    }
    best.sort_by(|a, b| b.score.total_cmp(&a.score));
    best.truncate(24);
    // Local refinement of the best placements (start posture continued from the last one).
    for c in best.iter_mut() {
        for k in 0..120 {
            let size = 0.1 * (1.0 - k as f64 / 120.0) + 0.005;
            let r = so3::exp(&(unit(&mut rng) * size)) * c.b_m_o.rotation;
            let t = c.b_m_o.translation + unit(&mut rng) * size;
            let tilt = c.tilt + rng.gen_range(-size..size);
            if let Some(n) = evaluate(&arm, &c0_m_o, &d_m_o, Pose::new(r, t), tilt, &[c.q0]) {
                if n.score > c.score {
                    *c = n;
                }
            }
        }
    }
    best.sort_by(|a, b| b.score.total_cmp(&a.score));
    // The planner itself (Mezouar eq. 40-41) with and without the joint-limit force, on the
    // exact reconstruction (correct intrinsics: the one `reconstruct` gives).
    let cam = CameraIntrinsics::new(450.0, 450.0, 320.0, 240.0, 0.0).expect("camera");
    let recon = Reconstruction {
        points: scenario_points()
            .iter()
            .map(|p| d_m_o.transform_point(p))
            .collect(),
        initial: d_m_o.compose(&c0_m_o.inverse()),
    };
    let deg = |q: &Joints| q.map(|v| (v.to_degrees() * 10.0).round() / 10.0);
    for c in &best {
        let mount = ArmMount {
            arm,
            initial_joints: c.q0,
            hand_eye: Pose::new(
                so3::exp(&Vector3::new(c.tilt, 0.0, 0.0)),
                Vector3::from(HAND_EYE_T),
            ),
        };
        let spec = PotentialSpec::default();
        let no_joint = PotentialSpec {
            joint_gain: 0.0,
            ..PotentialSpec::default()
        };
        let worst = |p: &PotentialPath| {
            p.joints.iter().fold(0.0_f64, |m, q| {
                arm.normalized(q).iter().fold(m, |m, v| m.max(v.abs()))
            })
        };
        let with = descend(&recon, &cam, (640.0, 480.0), &spec, Some(&mount));
        let without = descend(&recon, &cam, (640.0, 480.0), &no_joint, Some(&mount));
        let show = |r: &Result<PotentialPath, viservo_control::ControlError>| match r {
            Ok(p) => format!("{} steps, worst |q| {:.3}", p.poses.len(), worst(p)),
            Err(e) => format!("error: {e}"),
        };
        println!(
            "score {:.3} s_min {:.4} margin {:.3} tilt {:.4} bMo t {:.4?} tu {:.4?}\n  q0 {:?} rad = {:?} deg\n  q* {:?} deg\n  with the joint force: {}\n  without: {}",
            c.score, c.smin, c.margin, c.tilt,
            c.b_m_o.translation.as_slice(),
            c.b_m_o.theta_u().as_slice(),
            c.q0.map(|v| (v * 1e4).round() / 1e4),
            deg(&c.q0),
            deg(&c.qd),
            show(&with),
            show(&without),
        );
    }
}

fn scenario_points() -> Vec<Vector3<f64>> {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../config/scenarios/potential_sec82_visibility_joints.json"
    );
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).expect("scenario")).expect("json");
    s["target_points"]
        .as_array()
        .expect("points")
        .iter()
        .map(|p| {
            Vector3::new(
                p[0].as_f64().unwrap(),
                p[1].as_f64().unwrap(),
                p[2].as_f64().unwrap(),
            )
        })
        .collect()
}
