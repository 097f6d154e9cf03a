//! `viservo homography`: a known scene round-trips through the binary; bad input exits 2 with
//! `{"error": ...}` on stdout.

use std::io::Write;
use std::process::{Command, Stdio};

use nalgebra::{Matrix3, Vector3};
use serde_json::{json, Value};

fn run(args: &[&str], stdin: &str) -> (i32, Value) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_viservo"))
        .arg("homography")
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn viservo");
    child
        .stdin
        .take()
        .unwrap()
        .write_all(stdin.as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    let text = String::from_utf8(out.stdout).unwrap();
    let value: Value = serde_json::from_str(text.trim()).unwrap_or_else(|e| panic!("{e}: {text}"));
    (out.status.code().unwrap(), value)
}

fn rotation(theta_u: Vector3<f64>) -> Matrix3<f64> {
    nalgebra::Rotation3::new(theta_u).into_inner()
}

const K: [[f64; 3]; 3] = [[800.0, 0.0, 320.0], [0.0, 790.0, 240.0], [0.0, 0.0, 1.0]];

/// A 20 cm non-planar target 0.6 m in front of the desired camera, its first three points on
/// the plane z = 0.6, seen after X_cur = R X_des + t.
fn scene(planar: bool, r: &Matrix3<f64>, t: &Vector3<f64>) -> (Vec<[f64; 2]>, Vec<[f64; 2]>) {
    let offsets = [
        [-0.1, -0.1, 0.0],
        [0.1, -0.08, 0.0],
        [0.0, 0.1, 0.0],
        [0.08, 0.09, 0.05],
        [-0.09, 0.07, -0.06],
        [0.05, -0.1, 0.08],
        [-0.05, 0.02, 0.1],
        [0.1, 0.02, -0.05],
        [-0.1, -0.05, 0.04],
        [0.02, 0.05, -0.09],
        [0.06, -0.03, 0.03],
        [-0.03, -0.07, -0.04],
    ];
    let k = Matrix3::from_fn(|i, j| K[i][j]);
    let px = |x: Vector3<f64>| {
        let p = k * (x / x.z);
        [p.x, p.y]
    };
    let mut des = Vec::new();
    let mut cur = Vec::new();
    for o in offsets {
        let x = Vector3::new(o[0], o[1], 0.6 + if planar { 0.0 } else { o[2] });
        des.push(px(x));
        cur.push(px(r * x + t));
    }
    (des, cur)
}

fn matrix(v: &Value) -> Matrix3<f64> {
    Matrix3::from_fn(|i, j| v[i][j].as_f64().unwrap())
}

#[test]
fn known_non_planar_scene_round_trips() {
    let r = rotation(Vector3::new(0.1, -0.2, 0.3));
    let t = Vector3::new(0.05, -0.03, 0.1);
    let (des, cur) = scene(false, &r, &t);
    let input = json!({
        "K": K, "points_desired": des, "points_current": cur,
        "reference_points": [0, 1, 2], "normal_prior": [0.0, 0.0, 1.0],
    });
    for method in ["hl", "vp", "el", "auto"] {
        let (code, out) = run(&["--method", method], &input.to_string());
        assert_eq!(code, 0, "{method}: {out}");
        let expected = if method == "auto" { "hl" } else { method };
        assert_eq!(out["method"], expected);
        assert_eq!(out["reference_points"], json!([0, 1, 2]));
        // Plane z = 0.6 of the desired frame: H_e = R + t n^T / d with n = (0, 0, 1).
        let h_true = r + t * Vector3::z().transpose() / 0.6;
        let h_e = matrix(&out["H_euclidean"]);
        assert!((h_e - h_true).norm() < 1e-8, "{method}: {h_e} vs {h_true}");
        let h = matrix(&out["H"]);
        assert!((h[(2, 2)] - 1.0).abs() < 1e-12);
        let chosen = out["chosen"].as_u64().expect("a chosen solution") as usize;
        let sol = &out["solutions"][chosen];
        assert!((matrix(&sol["R"]) - r).norm() < 1e-8, "{method}");
        let t_d: Vec<f64> = sol["t_over_d"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        assert!((Vector3::from_vec(t_d) - t / 0.6).norm() < 1e-8, "{method}");
        assert_eq!(out["pure_rotation"], json!(false));
        let r_ratio = out["r"].as_f64().unwrap();
        assert!((r_ratio - h_true.determinant()).abs() < 1e-8);
        // Only the reference plane maps by H: the other points carry parallax.
        assert!(out["transfer_rms_px"].as_f64().unwrap() > 1.0);
    }
}

#[test]
fn the_normal_prior_is_a_direction_at_any_scale() {
    // Its norm over- or underflows at these scales; the answer is that of the unit prior.
    let r = rotation(Vector3::new(0.1, -0.2, 0.3));
    let (des, cur) = scene(false, &r, &Vector3::new(0.05, -0.03, 0.1));
    let with_prior = |prior: [f64; 3]| {
        let input = json!({
            "K": K, "points_desired": des, "points_current": cur, "normal_prior": prior,
        });
        let (code, out) = run(&["--method", "hl"], &input.to_string());
        assert_eq!(code, 0, "{prior:?}: {out}");
        out
    };
    let unit = with_prior([0.0, 0.0, 1.0]);
    assert!(unit["chosen"].is_u64(), "{unit}");
    for prior in [[0.0, 0.0, 1e308], [0.0, 0.0, 1e-300], [1e-320, 0.0, 1e300]] {
        assert_eq!(with_prior(prior), unit, "{prior:?}");
    }
}

#[test]
fn planar_scene_and_pure_rotation() {
    let r = rotation(Vector3::new(-0.2, 0.1, 0.4));
    let t = Vector3::new(-0.04, 0.02, 0.05);
    let (des, cur) = scene(true, &r, &t);
    let input = json!({"K": K, "points_desired": des, "points_current": cur, "planar": true});
    let (code, out) = run(&[], &input.to_string());
    assert_eq!(code, 0, "{out}");
    assert_eq!(out["method"], "dlt");
    assert!(out["transfer_rms_px"].as_f64().unwrap() < 1e-8);
    assert!((matrix(&out["H_euclidean"]) - (r + t * Vector3::z().transpose() / 0.6)).norm() < 1e-8);

    let (des, cur) = scene(false, &r, &Vector3::zeros());
    let input = json!({"K": K, "points_desired": des, "points_current": cur});
    let (code, out) = run(&["--method", "hl"], &input.to_string());
    assert_eq!(code, 0, "{out}");
    assert_eq!(out["pure_rotation"], json!(true));
    assert!((matrix(&out["H_euclidean"]) - r).norm() < 1e-8);
}

#[test]
fn bad_input_exits_2_with_an_error() {
    let r = rotation(Vector3::new(0.1, 0.0, 0.0));
    let (des, cur) = scene(false, &r, &Vector3::new(0.05, 0.0, 0.0));
    // A point 1e12 px out: beyond homography::MAX_COORDINATE once normalised.
    let mut far = des.clone();
    far[3] = [1e12, 240.0];
    let cases = [
        (json!({"K": K, "points_desired": far, "points_current": cur}).to_string(), vec![], Some("point 3 is at infinity")),
        ("not json".to_string(), vec![], None),
        (json!({"K": K, "points_desired": des, "points_current": cur, "extra": 1}).to_string(), vec![], None),
        (json!({"K": K, "points_desired": des[..5], "points_current": cur[..5]}).to_string(), vec!["--method", "hl"], None),
        (json!({"K": K, "points_desired": des, "points_current": cur[..11]}).to_string(), vec![], None),
        (json!({"K": [[0, 0, 320], [0, 800, 240], [0, 0, 1]], "points_desired": des, "points_current": cur}).to_string(), vec![], None),
        (json!({"K": K, "points_desired": des, "points_current": cur, "reference_points": [0, 0, 1]}).to_string(), vec!["--method", "hl"], None),
        (json!({"K": K, "points_desired": des, "points_current": cur}).to_string(), vec!["--method", "bogus"], None),
        (json!({"K": K, "points_desired": des, "points_current": cur, "normal_prior": [0, 0, 0]}).to_string(), vec![], None),
        (json!({"K": K, "points_desired": des, "points_current": cur, "planar": "yes"}).to_string(), vec![], None),
        (json!({"K": K, "points_desired": des, "points_current": cur, "image_noise_px": -1.0}).to_string(), vec!["--method", "hl"], None),
    ];
    for (input, args, expected) in cases {
        let (code, out) = run(&args, &input);
        assert_eq!(code, 2, "{input}: {out}");
        assert!(
            out["error"].as_str().is_some_and(|s| !s.is_empty()),
            "{out}"
        );
        assert_eq!(out.as_object().unwrap().len(), 1);
        // The far point is named as such (before MAX_COORDINATE it was "all points are
        // collinear").
        if let Some(error) = expected {
            assert_eq!(out["error"], error, "{out}");
        }
    }
}

#[test]
fn without_a_prior_the_epipolar_fit_chooses_and_the_noise_is_accepted() {
    let r = rotation(Vector3::new(0.1, -0.2, 0.3));
    let t = Vector3::new(0.05, -0.03, 0.1);
    let (des, cur) = scene(false, &r, &t);
    let input = json!({
        "K": K, "points_desired": des, "points_current": cur,
        "reference_points": [0, 1, 2], "image_noise_px": 0.5,
    });
    for method in ["hl", "vp"] {
        let (code, out) = run(&["--method", method], &input.to_string());
        assert_eq!(code, 0, "{method}: {out}");
        assert_eq!(
            out["solutions"].as_array().unwrap().len(),
            2,
            "{method}: {out}"
        );
        let chosen = out["chosen"].as_u64().expect("a chosen solution") as usize;
        let sol = &out["solutions"][chosen];
        assert!((matrix(&sol["R"]) - r).norm() < 1e-8, "{method}: {out}");
    }
}

/// The normal prior reaches HL, not only the decomposition: on noisy images of a pure
/// translation of 5 cm at N = 8, where the minima of HL's refinement include motions whose
/// plane is far from the true normal, the binary's H_e with the prior is that of the library
/// told it (`HomographyOptions::normal_prior`), which differs from the answer without it in
/// some draws (5 of 40 here, by 2e-3 to 0.3). Equal to 1e-12: the pixels cross JSON exactly
/// (serde_json's `float_roundtrip`; without it a 1-ulp change moved H_e by 2e-12).
#[test]
fn the_normal_prior_reaches_hl() {
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};
    use viservo_geometry::homography::{self, HomographyOptions, Method};
    use viservo_geometry::CameraIntrinsics;

    let (des, cur) = scene(false, &Matrix3::identity(), &Vector3::new(0.03, 0.03, 0.03));
    let (des, cur) = (&des[..8], &cur[..8]);
    let camera = CameraIntrinsics::from_matrix(&Matrix3::from_fn(|i, j| K[i][j])).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let pixel = Normal::new(0.0, 1.0).unwrap();
    let mut noisy = |pts: &[[f64; 2]]| -> Vec<[f64; 2]> {
        pts.iter()
            .map(|p| [p[0] + pixel.sample(&mut rng), p[1] + pixel.sample(&mut rng)])
            .collect()
    };
    let library = |des: &[[f64; 2]], cur: &[[f64; 2]], prior: Option<Vector3<f64>>| {
        let normalised = |pts: &[[f64; 2]]| -> Vec<_> {
            pts.iter()
                .map(|p| camera.pixel_to_normalized(&nalgebra::Vector2::new(p[0], p[1])))
                .collect()
        };
        let options = HomographyOptions {
            method: Method::Hl,
            reference_points: Some([0, 1, 2]),
            image_noise: Some(1.0 / camera.fx),
            normal_prior: prior,
            ..HomographyOptions::default()
        };
        homography::estimate(&normalised(des), &normalised(cur), &options).map(|e| e.h)
    };
    let mut differing = 0;
    for _ in 0..40 {
        let (des, cur) = (noisy(des), noisy(cur));
        let (Ok(told), Ok(untold)) = (
            library(&des, &cur, Some(Vector3::z())),
            library(&des, &cur, None),
        ) else {
            continue;
        };
        if (told - untold).norm() < 1e-9 {
            continue;
        }
        differing += 1;
        for (prior, expected) in [(Some([0.0, 0.0, 1.0]), told), (None, untold)] {
            let mut input = json!({
                "K": K, "points_desired": des, "points_current": cur,
                "reference_points": [0, 1, 2], "image_noise_px": 1.0,
            });
            if let Some(p) = prior {
                input["normal_prior"] = json!(p);
            }
            let (code, out) = run(&["--method", "hl"], &input.to_string());
            assert_eq!(code, 0, "{out}");
            let h_e = matrix(&out["H_euclidean"]);
            assert!(
                (h_e - expected).norm() < 1e-12,
                "{prior:?}: {h_e} vs {expected}"
            );
        }
    }
    assert!(differing > 0, "no draw where the prior changes HL's answer");
}
