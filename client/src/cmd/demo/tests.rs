use super::*;
use viservo_geometry::CameraIntrinsics;

/// A shipped sim config (config/NAME): the table, the camera's intrinsics and image size.
fn shipped_sim_config(name: &str) -> (toml::Table, CameraIntrinsics, f64, f64) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../config")
        .join(name);
    let t = read_toml(&path).unwrap();
    let cam = t["camera"].as_table().unwrap();
    let f = |k: &str| cam[k].as_float().unwrap();
    let k = CameraIntrinsics::new(f("fx"), f("fy"), f("cx"), f("cy"), 0.0).unwrap();
    let (w, h) = (
        cam["width"].as_integer().unwrap() as f64,
        cam["height"].as_integer().unwrap() as f64,
    );
    (t, k, w, h)
}

/// A TOML array of three floats.
fn v3(a: &toml::Value) -> Vector3<f64> {
    let a = a.as_array().unwrap();
    Vector3::new(
        a[0].as_float().unwrap(),
        a[1].as_float().unwrap(),
        a[2].as_float().unwrap(),
    )
}

#[test]
fn default_displacement_is_50_deg_and_30_cm() {
    let d = default_displacement();
    assert!((so3::angle(&d.rotation).to_degrees() - 50.0).abs() < 1e-9);
    assert!((d.translation.norm() - 0.3).abs() < 1e-12);
    // start_pose inverts it: c*Mo = c*Mc cMo.
    let goal = Pose::from_translation_theta_u(&Vector3::new(0.0, 0.0, 0.5), &Vector3::zeros());
    let back = d.compose(&start_pose(&goal, &d));
    assert!((back.translation - goal.translation).norm() < 1e-12);
}

#[test]
fn shipped_target_is_in_view_at_the_default_start() {
    let (t, k, w, h) = shipped_sim_config("sim.toml");
    let sp = t["start_pose"].as_table().unwrap();
    let goal = Pose::from_translation_theta_u(&v3(&sp["t"]), &v3(&sp["theta_u"]));
    let start = start_pose(&goal, &default_displacement());
    let margin = 20.0;
    for p in t["target"]["points"].as_array().unwrap() {
        let px = k.project(&start.transform_point(&v3(p))).unwrap();
        assert!(
            px.x > margin && px.x < w - margin && px.y > margin && px.y < h - margin,
            "{px:?}"
        );
    }
}

#[test]
fn stereo_target_is_in_view_of_both_cameras_at_every_calibration_pose() {
    let (t, k, w, h) = shipped_sim_config("sim-stereo.toml");
    let sp = t["start_pose"].as_table().unwrap();
    let goal = Pose::from_translation_theta_u(&v3(&sp["t"]), &v3(&sp["theta_u"]));
    let rig = t["stereo"]["c0_m_c1"].as_table().unwrap();
    let c0_m_c1 = Pose::from_translation_theta_u(&v3(&rig["t"]), &v3(&rig["theta_u"]));
    // The daemon's default `stereo.translations` (daemon/src/stereo.rs; the demo's daemon
    // config keeps them).
    let translations = [Vector3::new(0.1, 0.0, 0.0), Vector3::new(0.0, 0.08, 0.0)];
    let margin = 20.0;
    for task in StereoTaskKind::ALL {
        let start = start_pose(&goal, &stereo_displacement(*task));
        let poses = std::iter::once(Vector3::zeros())
            .chain(translations)
            .map(|d| Pose::new(nalgebra::Matrix3::identity(), -d).compose(&start));
        for pose in poses {
            for c_m_o in [pose, c0_m_c1.inverse().compose(&pose)] {
                for p in t["target"]["points"].as_array().unwrap() {
                    let px = k.project(&c_m_o.transform_point(&v3(p))).unwrap();
                    assert!(
                        px.x > margin && px.x < w - margin && px.y > margin && px.y < h - margin,
                        "{task:?}: {px:?}"
                    );
                }
            }
        }
    }
}

#[test]
fn max_pixel_error_counts_missing_points_as_infinite() {
    let mut goal = GoalSpec::EMPTY;
    goal.goal = viservo_protocol::ImagePoints::from_points(&[
        viservo_protocol::FeaturePoint::new(1, 10.0, 10.0),
        viservo_protocol::FeaturePoint::new(2, 20.0, 20.0),
    ])
    .unwrap();
    let mut view = FeatureFrame::new(0, 0, 0);
    view.push(viservo_protocol::FeaturePoint::new(2, 23.0, 24.0))
        .unwrap();
    view.push(viservo_protocol::FeaturePoint::new(1, 10.0, 10.0))
        .unwrap();
    assert!((max_pixel_error(&view, &goal) - 5.0).abs() < 1e-12);
    view.points[0].valid = 0;
    assert!(max_pixel_error(&view, &goal).is_infinite());
}
