//! The image-fed 2.5D pipeline against ground truth: exact partial pose and features on
//! noise-free synthetic images, the pure-rotation case, goal validation and saturation.

use nalgebra::{Vector2, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use viservo_control::law::law25d::{Features25d, Law25d, Law25dConfig};
use viservo_control::law::saturation::Saturation;
use viservo_control::pipeline::{min_points, validate_goal, Pipeline25d, PipelineConfig};
use viservo_control::ControlError;
use viservo_geometry::homography::Method;
use viservo_geometry::{so3, CameraIntrinsics, Pose};

fn camera() -> CameraIntrinsics {
    CameraIntrinsics::new(800.0, 780.0, 320.0, 240.0, 0.0).unwrap()
}

fn config(method: Method, planar: bool) -> PipelineConfig {
    PipelineConfig {
        camera: camera(),
        reference_points: [0, 1, 2],
        control_point: 0,
        d_hat_star: 0.6,
        gain: 0.5,
        method,
        planar: Some(planar),
        image_noise: None,
        saturation: None,
        normal_prior: None,
    }
}

fn target(rng: &mut ChaCha8Rng, n: usize, planar: bool) -> Vec<Vector3<f64>> {
    (0..n)
        .map(|i| {
            let z = if planar || i < 3 {
                0.0
            } else {
                rng.gen_range(-0.1..0.1)
            };
            Vector3::new(rng.gen_range(-0.15..0.15), rng.gen_range(-0.15..0.15), z)
        })
        .collect()
}

fn project(pose: &Pose, pts: &[Vector3<f64>]) -> Vec<Vector2<f64>> {
    pts.iter()
        .map(|p| {
            let x = pose.transform_point(p);
            Vector2::new(x.x / x.z, x.y / x.z)
        })
        .collect()
}

#[test]
fn step_recovers_the_true_features_and_screw() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for (method, planar) in [(Method::Dlt, true), (Method::Hl, false)] {
        for _ in 0..20 {
            let pts = target(&mut rng, 12, planar);
            let cdmo =
                Pose::from_translation_theta_u(&Vector3::new(0.0, 0.0, 0.6), &Vector3::zeros());
            let tu = Vector3::new(
                rng.gen_range(-0.4..0.4),
                rng.gen_range(-0.4..0.4),
                rng.gen_range(-1.0..1.0),
            );
            let t = Vector3::new(
                rng.gen_range(-0.1..0.1),
                rng.gen_range(-0.1..0.1),
                rng.gen_range(0.5..0.9),
            );
            let cmo = Pose::from_translation_theta_u(&t, &tu);
            let mut cfg = config(method, planar);
            cfg.d_hat_star = 0.6; // = d*: the plane z = 0 is 0.6 m from the desired camera
            let mut p = Pipeline25d::new(cfg, &project(&cdmo, &pts)).unwrap();
            let step = p.step(&project(&cmo, &pts)).unwrap();
            let truth = Features25d::from_poses(&cmo, &cdmo, &pts[0], 0.6).unwrap();
            let law = Law25d::new(Law25dConfig {
                gain: 0.5,
                d_hat_star: 0.6,
            })
            .unwrap();
            let expected = law.compute(&truth).unwrap();
            // cR_c* and t/d* from the true poses: X_cur = R X_des + t.
            let cmcd = cmo.compose(&cdmo.inverse());
            assert!(
                so3::distance(&step.pose.rotation, &cmcd.rotation) < 1e-6,
                "{method:?}"
            );
            assert!(
                (step.pose.t_over_d - cmcd.translation / 0.6).norm() < 1e-6,
                "{method:?}"
            );
            assert!(
                (step.pose.normal - Vector3::z()).norm() < 1e-6,
                "{method:?}: {:?}",
                step.pose.normal
            );
            assert!((step.rho - truth.rho).abs() < 1e-6);
            assert!((step.error - expected.error).norm() < 1e-6, "{method:?}");
            assert!((step.screw - expected.screw).norm() < 1e-6, "{method:?}");
        }
    }
}

#[test]
fn pure_rotation_keeps_the_tracked_normal() {
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let pts = target(&mut rng, 8, true);
    let cdmo = Pose::from_translation_theta_u(&Vector3::new(0.0, 0.0, 0.6), &Vector3::zeros());
    // Rotate the camera about its own centre: c*M_c has t = 0.
    let cdmc = Pose::new(so3::exp(&Vector3::new(0.1, -0.05, 0.3)), Vector3::zeros());
    let cmo = cdmc.inverse().compose(&cdmo);
    let mut p = Pipeline25d::new(config(Method::Dlt, true), &project(&cdmo, &pts)).unwrap();
    let step = p.step(&project(&cmo, &pts)).unwrap();
    assert!(step.pure_rotation);
    assert!((step.pose.normal - Vector3::z()).norm() < 1e-12);
    assert!(step.screw.iter().all(|v| v.is_finite()));
    assert!(
        (so3::log(&step.pose.rotation.transpose()) - Vector3::new(0.1, -0.05, 0.3)).norm() < 1e-9
    );
    // A configured prior is a direction: at 1e-300 or 1e300 (its norm under- or overflows)
    // the pure rotation keeps the unit prior as its normal.
    let tilted = Vector3::new(0.1, -0.2, 1.0);
    for scale in [1e-300, 1.0, 1e300] {
        let mut cfg = config(Method::Dlt, true);
        cfg.normal_prior = Some(tilted * scale);
        let mut p = Pipeline25d::new(cfg, &project(&cdmo, &pts)).unwrap();
        let step = p.step(&project(&cmo, &pts)).unwrap();
        assert!(step.pure_rotation, "scale {scale:e}");
        let normal = step.pose.normal;
        assert!(
            (normal - tilted.normalize()).norm() < 1e-12,
            "scale {scale:e}: {normal}"
        );
    }
}

#[test]
fn saturation_scales_the_screw_sent() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let pts = target(&mut rng, 8, true);
    let cdmo = Pose::from_translation_theta_u(&Vector3::new(0.0, 0.0, 0.6), &Vector3::zeros());
    let cmo =
        Pose::from_translation_theta_u(&Vector3::new(0.1, 0.0, 0.9), &Vector3::new(0.0, 0.3, 0.8));
    let mut cfg = config(Method::Dlt, true);
    cfg.saturation = Some(Saturation::new(0.01, 0.05).unwrap());
    let mut p = Pipeline25d::new(cfg, &project(&cdmo, &pts)).unwrap();
    let step = p.step(&project(&cmo, &pts)).unwrap();
    let scale = step.screw.norm() / step.screw_unsaturated.norm();
    assert!(scale < 1.0 && (step.screw - step.screw_unsaturated * scale).norm() < 1e-12);
    assert!(step.screw.iter().take(3).all(|v| v.abs() <= 0.01 + 1e-12));
    assert!(step.screw.iter().skip(3).all(|v| v.abs() <= 0.05 + 1e-12));
    // The pixel error through K-hat: largest distance between a point and its goal.
    let goal = project(&cdmo, &pts);
    let cur = project(&cmo, &pts);
    let k = camera();
    let max = goal
        .iter()
        .zip(&cur)
        .map(|(g, c)| (k.normalized_to_pixel(c) - k.normalized_to_pixel(g)).norm())
        .fold(0.0, f64::max);
    assert!((step.image_error_max_px - max).abs() < 1e-9);
}

#[test]
fn goal_validation_names_the_problem() {
    let g: Vec<Vector2<f64>> = (0..8)
        .map(|i| Vector2::new(0.01 * i as f64, 0.02 * (i * i) as f64))
        .collect();
    assert!(validate_goal(&g, &config(Method::Dlt, true)).is_ok());
    assert_eq!(min_points(Method::Hl, Some(false)), 8);
    assert_eq!(min_points(Method::Dlt, None), 4);
    let too_few = validate_goal(&g[..3], &config(Method::Dlt, true));
    assert!(
        matches!(too_few, Err(ControlError::Geometry(_))),
        "{too_few:?}"
    );
    let mut bad = g.clone();
    bad[4].x = f64::NAN;
    assert!(validate_goal(&bad, &config(Method::Dlt, true)).is_err());
    let mut cfg = config(Method::Dlt, true);
    cfg.reference_points = [0, 1, 9];
    assert!(matches!(
        validate_goal(&g, &cfg),
        Err(ControlError::InvalidParameter {
            name: "reference_points",
            ..
        })
    ));
    cfg.reference_points = [0, 0, 1];
    assert!(matches!(
        validate_goal(&g, &cfg),
        Err(ControlError::InvalidParameter {
            name: "reference_points",
            ..
        })
    ));
    let line: Vec<Vector2<f64>> = (0..8).map(|i| Vector2::new(0.01 * i as f64, 0.0)).collect();
    assert!(matches!(
        validate_goal(&line, &config(Method::Dlt, true)),
        Err(ControlError::InvalidParameter {
            name: "reference_points",
            ..
        })
    ));
    let mut cfg = config(Method::Hl, false);
    cfg.control_point = 5;
    assert!(matches!(
        validate_goal(&g, &cfg),
        Err(ControlError::InvalidParameter {
            name: "control_point",
            ..
        })
    ));
    for bad in [Vector3::zeros(), Vector3::new(0.0, f64::NAN, 1.0)] {
        let mut cfg = config(Method::Dlt, true);
        cfg.normal_prior = Some(bad);
        assert!(matches!(
            validate_goal(&g, &cfg),
            Err(ControlError::InvalidParameter {
                name: "normal_prior",
                ..
            })
        ));
    }
    let mut cfg = config(Method::Dlt, true);
    cfg.gain = -1.0;
    assert!(validate_goal(&g, &cfg).is_err());
    cfg.gain = 1.0;
    cfg.d_hat_star = 0.0;
    assert!(validate_goal(&g, &cfg).is_err());
}

#[test]
fn step_rejects_a_frame_of_the_wrong_size_or_with_nan() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let pts = target(&mut rng, 8, true);
    let cdmo = Pose::from_translation_theta_u(&Vector3::new(0.0, 0.0, 0.6), &Vector3::zeros());
    let goal = project(&cdmo, &pts);
    let mut p = Pipeline25d::new(config(Method::Dlt, true), &goal).unwrap();
    assert!(p.step(&goal[..7]).is_err());
    let mut bad = goal.clone();
    bad[2].y = f64::INFINITY;
    assert!(p.step(&bad).is_err());
    // At the goal itself: zero screw, zero error.
    let step = p.step(&goal).unwrap();
    assert!(step.screw.norm() < 1e-12 && step.error_norm < 1e-12);
}
