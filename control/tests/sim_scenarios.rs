//! The done-when scenarios of the laws, each a file in config/scenarios/, run by the simulator
//! against ground truth (the true poses and noise-free projections).

use std::path::PathBuf;

use nalgebra::Vector3;
use viservo_control::sim::{self, SimOutput};
use viservo_geometry::Pose;

fn load(name: &str) -> serde_json::Value {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../config/scenarios")
        .join(format!("{name}.json"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap()
}

fn run(name: &str) -> SimOutput {
    sim::run_json(&load(name)).unwrap_or_else(|e| panic!("{name}: {e}"))
}

fn pose(v: &serde_json::Value) -> Pose {
    let vec3 = |a: &serde_json::Value| {
        Vector3::new(
            a[0].as_f64().unwrap(),
            a[1].as_f64().unwrap(),
            a[2].as_f64().unwrap(),
        )
    };
    Pose::from_translation_theta_u(&vec3(&v["t"]), &vec3(&v["theta_u"]))
}

/// c*Mc of a scenario file: the camera displacement from the start to the goal.
fn displacement(name: &str) -> Pose {
    let v = load(name);
    pose(&v["desired_pose"]).compose(&pose(&v["initial_pose"]).inverse())
}

/// The done-when's pose for the IBVS / PBVS / 2.5D comparison: a rotation of 160-170 deg about
/// the optical axis, and nothing else.
fn assert_optical_axis_rotation_160_170(name: &str) {
    let d = displacement(name);
    let tu = d.theta_u();
    assert!(
        (160.0..=170.0).contains(&tu.norm().to_degrees()),
        "{name}: {tu:?}"
    );
    assert!(
        tu.x.abs() < 1e-12 && tu.y.abs() < 1e-12,
        "{name}: not about the optical axis"
    );
    assert!(d.translation.norm() < 1e-12, "{name}: {:?}", d.translation);
}

/// The done-when's "generic large displacement (about 50 deg and 30 cm)".
fn assert_generic_50_deg_30_cm(name: &str) {
    let d = displacement(name);
    let (angle, dist) = (d.theta_u().norm().to_degrees(), d.translation.norm());
    assert!((45.0..=55.0).contains(&angle), "{name}: {angle} deg");
    assert!((0.25..=0.35).contains(&dist), "{name}: {dist} m");
}

#[test]
fn ibvs_current_matrix_retreats_on_a_large_optical_axis_rotation() {
    assert_optical_axis_rotation_160_170("ibvs_rotation165_current");
    let out = run("ibvs_rotation165_current");
    assert!(out.summary.camera_retreat_m > 0.5, "{:?}", out.summary);
}

#[test]
fn ibvs_mean_matrix_rotates_in_place() {
    assert_optical_axis_rotation_160_170("ibvs_rotation165_mean");
    let out = run("ibvs_rotation165_mean");
    assert!(out.summary.camera_retreat_m < 0.01, "{:?}", out.summary);
    assert!(out.summary.converged, "{:?}", out.summary);
}

#[test]
fn pbvs_and_25d_converge_from_the_large_rotation() {
    for name in [
        "pbvs_rotation165",
        "law25d_rotation165",
        "law25d_rotation165_image",
    ] {
        assert_optical_axis_rotation_160_170(name);
        let s = run(name).summary;
        assert!(s.converged, "{name}: {s:?}");
        assert!(
            s.final_rotation_error_deg < 0.01 && s.final_translation_error_m < 1e-4,
            "{name}: {s:?}"
        );
        assert!(s.camera_retreat_m < 0.01, "{name}: {s:?}");
    }
}

#[test]
fn law25d_converges_from_a_generic_displacement_with_truth_features() {
    assert_generic_50_deg_30_cm("law25d_generic_truth");
    let s = run("law25d_generic_truth").summary;
    assert!(s.converged && s.final_error_norm < 1e-6, "{s:?}");
    assert!(s.final_translation_error_m < 1e-6, "{s:?}");
}

#[test]
fn image_fed_25d_on_a_planar_target_does_not_stall_near_the_goal() {
    assert_generic_50_deg_30_cm("law25d_planar_image");
    let s = run("law25d_planar_image").summary;
    assert!(s.final_error_norm < 1e-6, "{s:?}");
    assert!(s.final_translation_error_m < 1e-6, "{s:?}");
}

#[test]
fn image_fed_25d_converges_on_a_non_planar_target() {
    // HL homography (Malis Sec. 2.2.5) from noise-free images: the loop must not stall near
    // the goal (done-when: error below 1e-6; measured 2.9e-7). The true pose error is larger
    // (5.0e-6 m, 4.5e-4 deg): below HL's resolution (geometry hl.rs RESIDUAL_FLOOR) the
    // homography is the one-homography fallback, whose rotation the law's own error trusts.
    assert_generic_50_deg_30_cm("law25d_generic_image");
    let s = run("law25d_generic_image").summary;
    assert!(s.converged && s.final_error_norm < 1e-6, "{s:?}");
    assert!(s.final_translation_error_m < 1e-5, "{s:?}");
}

#[test]
fn image_fed_25d_with_noise_stays_near_the_goal() {
    let s = run("law25d_generic_image_noise").summary;
    assert!(s.converged && s.final_translation_error_m < 0.02, "{s:?}");
}

#[test]
fn control_point_moves_on_a_straight_image_line() {
    // d-hat* = d*, dt = 0.004 s: the discrete integration bends the line by O(lambda dt).
    for name in ["law25d_straight_line", "law25d_straight_line_image"] {
        // d-hat* = d*: the desired camera faces the reference plane (the reference points,
        // z = 0 in the object frame) from 0.6 m.
        let v = load(name);
        assert_eq!(v["depth_estimate"].as_f64(), Some(0.6), "{name}");
        let desired = pose(&v["desired_pose"]);
        assert!((desired.translation - Vector3::new(0.0, 0.0, 0.6)).norm() < 1e-12);
        assert!(desired.theta_u().norm() < 1e-12);
        for r in v["reference_points"].as_array().unwrap() {
            let i = r.as_u64().unwrap() as usize;
            assert_eq!(v["target_points"][i][2].as_f64(), Some(0.0), "{name}");
        }
        assert!(v["dt"].as_f64().unwrap() <= 0.004, "{name}: dt small");
        assert_generic_50_deg_30_cm(name);
        let s = run(name).summary;
        let dev = s.control_point_line_deviation_px.unwrap();
        assert!(dev < 1.0, "{name}: deviation {dev} px");
    }
}

#[test]
fn csv_rows_follow_the_format() {
    let out = run("law25d_generic_truth");
    assert_eq!(out.header.len(), 15 + 2 * 9);
    assert_eq!(&out.header[..4], &["iter", "t", "tx", "ty"]);
    assert_eq!(out.rows.len(), out.summary.iterations);
    // Row 0 is the initial pose, before the first command.
    let r0 = &out.rows[0];
    assert_eq!(r0[0], Some(0.0));
    assert!((r0[4].unwrap() - 0.8803).abs() < 1e-3);
    let mut buf = Vec::new();
    sim::write_csv(&out, &mut buf).unwrap();
    let text = String::from_utf8(buf).unwrap();
    assert_eq!(text.lines().count(), out.rows.len() + 1);
    assert!(text
        .lines()
        .all(|l| l.split(',').count() == out.header.len()));
}
