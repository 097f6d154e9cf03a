//! The done-when scenarios of the laws, each a file in config/scenarios/, run by the simulator
//! against ground truth (the true poses and noise-free projections).

use std::path::PathBuf;

use viservo_control::sim::{self, SimOutput};

fn run(name: &str) -> SimOutput {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../config/scenarios")
        .join(format!("{name}.json"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let value: serde_json::Value = serde_json::from_str(&text).unwrap();
    sim::run_json(&value).unwrap_or_else(|e| panic!("{name}: {e}"))
}

#[test]
fn ibvs_current_matrix_retreats_on_a_large_optical_axis_rotation() {
    let out = run("ibvs_rotation165_current");
    assert!(out.summary.camera_retreat_m > 0.5, "{:?}", out.summary);
}

#[test]
fn ibvs_mean_matrix_rotates_in_place() {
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
    let s = run("law25d_generic_truth").summary;
    assert!(s.converged && s.final_error_norm < 1e-6, "{s:?}");
    assert!(s.final_translation_error_m < 1e-6, "{s:?}");
}

#[test]
fn image_fed_25d_on_a_planar_target_does_not_stall_near_the_goal() {
    let s = run("law25d_planar_image").summary;
    assert!(s.final_error_norm < 1e-6, "{s:?}");
    assert!(s.final_translation_error_m < 1e-6, "{s:?}");
}

#[test]
fn image_fed_25d_converges_on_a_non_planar_target() {
    // HL homography (Malis Sec. 2.2.5); its accuracy near the goal bounds the final error.
    let s = run("law25d_generic_image").summary;
    assert!(s.converged && s.final_error_norm < 1e-4, "{s:?}");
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
