//! Bad scenario input gives an error naming the field; trouble during a run (points leaving
//! the image, going behind the camera) is reported, not a crash.

use serde_json::{json, Value};
use viservo_control::sim::{self, SimError};

fn base() -> Value {
    json!({
        "name": "bad", "camera": {"fx": 800, "fy": 800, "cx": 320, "cy": 240, "width": 640, "height": 480},
        "camera_estimate": {"fx": 800, "fy": 800, "cx": 320, "cy": 240},
        "target_points": [[-0.1, -0.1, 0], [0.1, -0.1, 0], [0.1, 0.1, 0], [-0.1, 0.1, 0]],
        "reference_points": [0, 1, 2],
        "initial_pose": {"t": [0.05, -0.02, 0.8], "theta_u": [0.1, -0.1, 0.4]},
        "desired_pose": {"t": [0, 0, 0.6], "theta_u": [0, 0, 0]},
        "law": "2.5d", "gain": 0.5, "dt": 0.04, "iterations": 50, "depth_estimate": 0.6,
        "noise_px": 0.0, "seed": 1
    })
}

fn field_of(v: &Value) -> String {
    match sim::run_json(v) {
        Err(SimError::Field { field, .. }) => field,
        Err(e) => panic!("expected a field error, got {e}"),
        Ok(_) => panic!("expected an error"),
    }
}

fn with(key: &str, value: Value) -> Value {
    let mut v = base();
    v[key] = value;
    v
}

#[test]
fn the_base_scenario_runs() {
    assert!(sim::run_json(&base()).is_ok());
}

#[test]
fn missing_fields_are_named() {
    for key in [
        "camera",
        "gain",
        "dt",
        "iterations",
        "law",
        "initial_pose",
        "target_points",
        "seed",
    ] {
        let mut v = base();
        v.as_object_mut().unwrap().remove(key);
        assert_eq!(field_of(&v), key);
    }
}

#[test]
fn unknown_fields_are_named() {
    assert_eq!(field_of(&with("gian", json!(0.5))), "gian");
    let mut v = base();
    v["camera"]["fz"] = json!(1);
    assert_eq!(field_of(&v), "camera");
    let err = sim::run_json(&v).unwrap_err().to_string();
    assert!(err.contains("fz"), "{err}");
}

#[test]
fn unknown_law_and_estimator_are_named() {
    assert_eq!(field_of(&with("law", json!("3d"))), "law");
    assert_eq!(field_of(&with("estimator", json!("ransac"))), "estimator");
    assert_eq!(
        field_of(&with("interaction", json!("median"))),
        "interaction"
    );
}

#[test]
fn out_of_domain_values_are_named() {
    assert_eq!(field_of(&with("gain", json!(-1.0))), "gain");
    assert_eq!(field_of(&with("dt", json!(0.0))), "dt");
    assert_eq!(field_of(&with("iterations", json!(0))), "iterations");
    assert_eq!(
        field_of(&with("depth_estimate", json!(0.0))),
        "depth_estimate"
    );
    assert_eq!(field_of(&with("noise_px", json!(-0.5))), "noise_px");
    assert_eq!(field_of(&with("gain", json!("fast"))), "gain");
    assert_eq!(
        field_of(&with("reference_points", json!([0, 1, 7]))),
        "reference_points"
    );
    assert_eq!(
        field_of(&with("reference_points", json!([0, 1, 1]))),
        "reference_points"
    );
    assert_eq!(field_of(&with("control_point", json!(9))), "control_point");
    assert_eq!(
        field_of(&with("saturation", json!({"linear": 0.0, "angular": 1.0}))),
        "saturation"
    );
    let mut v = base();
    v["camera"]["fx"] = json!(-800);
    assert_eq!(field_of(&v), "camera");
}

#[test]
fn non_finite_numbers_are_rejected() {
    // JSON has no NaN: serde_json refuses the literal, and 1e999 overflows to an error.
    assert!(serde_json::from_str::<Value>(r#"{"gain": NaN}"#).is_err());
    let text = base().to_string().replace("\"gain\":0.5", "\"gain\":1e999");
    assert!(serde_json::from_str::<Value>(&text).is_err());
}

#[test]
fn points_behind_the_camera_at_start_are_named() {
    let v = with(
        "initial_pose",
        json!({"t": [0, 0, -0.5], "theta_u": [0, 0, 0]}),
    );
    assert_eq!(field_of(&v), "initial_pose");
    let v = with(
        "desired_pose",
        json!({"t": [0, 0, 0.0], "theta_u": [0, 0, 0]}),
    );
    assert_eq!(field_of(&v), "desired_pose");
}

fn scenario_text(name: &str) -> String {
    let path = format!("{}/../config/scenarios/{name}", env!("CARGO_MANIFEST_DIR"));
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"))
}

/// The done-when's bad inputs as files (config/scenarios/invalid/), read as `viservo
/// simulate` reads them (`sim::parse_text`, then the field-by-field parser): each error names
/// the field. NaN cannot reach the field parser (JSON has no NaN): the JSON error names it.
#[test]
fn invalid_scenario_files_name_the_field() {
    for (file, field) in [
        ("missing_gain.json", "gain"),
        ("unknown_law.json", "law"),
        ("behind_camera_at_start.json", "initial_pose"),
        ("nan_gain.json", "gain"),
    ] {
        let text = scenario_text(&format!("invalid/{file}"));
        let err = sim::parse_text(&text).and_then(|v| sim::run_json(&v).map(|_| ()));
        match err {
            Err(SimError::Field { field: f, message }) => {
                assert_eq!(f, field, "{file}: {message}");
                println!("{file}: scenario field `{f}`: {message}");
            }
            other => panic!("{file}: expected an error naming `{field}`, got {other:?}"),
        }
    }
    let err = sim::parse_text(&scenario_text("invalid/nan_gain.json")).unwrap_err();
    assert!(err.to_string().contains("line 69"), "{err}");
    assert!(matches!(sim::parse_text("[1, 2"), Err(SimError::Json(_))));
}

#[test]
fn leaving_the_image_is_reported_not_fatal() {
    // PBVS from a pose where the target starts near the border: it leaves the image. The
    // summary counts the points and the first iteration; the CSV rows carry their pixels
    // outside [0, width) x [0, height) (the simulated sensor is unbounded, FORMAT.md).
    let v = sim::parse_text(&scenario_text("pbvs_leaves_image.json")).unwrap();
    let out = sim::run_json(&v).unwrap();
    let s = &out.summary;
    assert!(s.points_left_image > 0, "{s:?}");
    assert!(s.stopped.is_none(), "{s:?}");
    assert_eq!(out.rows.len(), 600);
    assert!(s.converged, "PBVS still reaches the goal: {s:?}");
    let first = s.first_left_image_iteration.expect("an iteration");
    let outside = |row: &[Option<f64>]| {
        row[15..]
            .chunks(2)
            .filter(|uv| {
                let (u, v) = (uv[0].unwrap(), uv[1].unwrap());
                !((0.0..640.0).contains(&u) && (0.0..480.0).contains(&v))
            })
            .count()
    };
    assert_eq!(
        outside(&out.rows[first - 1]),
        0,
        "iteration {first} is the first"
    );
    assert!(outside(&out.rows[first]) > 0);
    let most = out.rows.iter().map(|r| outside(r)).max().unwrap();
    assert!(most <= s.points_left_image && most > 0, "{most} {s:?}");
    // The same in the CSV text written by `viservo simulate --out`.
    let mut buf = Vec::new();
    sim::write_csv(&out, &mut buf).unwrap();
    let text = String::from_utf8(buf).unwrap();
    let row: Vec<f64> = text
        .lines()
        .nth(first + 1)
        .unwrap()
        .split(',')
        .map(|f| f.parse().unwrap())
        .collect();
    let row: Vec<Option<f64>> = row.into_iter().map(Some).collect();
    assert!(outside(&row) > 0);
}

#[test]
fn a_point_going_behind_the_camera_stops_an_image_fed_run_with_a_report() {
    // lambda dt = 2.4 > 2: the discrete IBVS loop diverges until a point goes behind the
    // camera. The run stops there with a report and empty pixel fields, no panic.
    let v = sim::parse_text(&scenario_text("ibvs_diverges_behind_camera.json")).unwrap();
    let out = sim::run_json(&v).unwrap();
    let s = &out.summary;
    assert!(s.points_behind_camera > 0, "{s:?}");
    assert!(
        s.stopped.as_deref().unwrap_or("").contains("behind"),
        "{s:?}"
    );
    assert!(!s.converged);
    let last = out.rows.last().unwrap();
    assert!(last[15..].iter().any(|f| f.is_none()));
    assert!(
        last[8..15].iter().all(|f| f.is_none()),
        "no screw in the failed row"
    );
}
