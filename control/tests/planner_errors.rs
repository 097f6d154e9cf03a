//! Bad planner input gives a typed error naming the problem, never a panic or a NaN.

mod planner_common;

use planner_common::scenario;
use viservo_control::planner::{build_plan, PlannedSample, PlannerSpec};
use viservo_control::ControlError;

fn spec(json: &str) -> Result<PlannerSpec, serde_json::Error> {
    serde_json::from_str(json)
}

#[test]
fn the_spec_rejects_unknown_fields_and_values() {
    assert!(spec(r#"{"kind": "mezouar", "criterion": "energy", "duration": 5}"#).is_ok());
    let e = spec(r#"{"kind": "mezouar", "criterion": "energy", "duration": 5, "speed": 2}"#);
    assert!(e.unwrap_err().to_string().contains("speed"));
    assert!(spec(r#"{"kind": "rrt", "duration": 5}"#).is_err());
    assert!(spec(r#"{"kind": "mezouar", "criterion": "jerk", "duration": 5}"#).is_err());
    assert!(spec(r#"{"kind": "mezouar", "duration": 5, "path": "curvy"}"#).is_err());
    assert!(spec(r#"{"kind": "potential", "duration": 5, "potential": {"gain": 1}}"#).is_err());
}

fn param_name(e: ControlError) -> &'static str {
    match e {
        ControlError::InvalidParameter { name, .. } => name,
        other => panic!("expected InvalidParameter, got {other:?}"),
    }
}

#[test]
fn bad_values_are_named() {
    let sc = scenario("mezouar_energy_straight");
    let mut s = sc.spec.clone();
    s.duration = 0.0;
    assert_eq!(
        param_name(build_plan(&s, &sc.ctx).err().unwrap()),
        "planner.duration"
    );
    s.duration = f64::NAN;
    assert_eq!(
        param_name(build_plan(&s, &sc.ctx).err().unwrap()),
        "planner.duration"
    );
    let mut s = sc.spec.clone();
    s.criterion = None;
    assert_eq!(
        param_name(build_plan(&s, &sc.ctx).err().unwrap()),
        "planner.criterion"
    );
    let relay = spec(r#"{"kind": "relay", "criterion": "energy", "duration": 5}"#).unwrap();
    assert_eq!(
        param_name(build_plan(&relay, &sc.ctx).err().unwrap()),
        "planner.relays"
    );
    let mut ctx = sc.ctx.clone();
    ctx.depth_estimate = -1.0;
    assert_eq!(
        param_name(build_plan(&sc.spec, &ctx).err().unwrap()),
        "depth_estimate"
    );
    let mut ctx = sc.ctx.clone();
    ctx.initial_pixels.pop();
    assert_eq!(
        param_name(build_plan(&sc.spec, &ctx).err().unwrap()),
        "initial_pixels"
    );
    let mut ctx = sc.ctx.clone();
    ctx.initial_pixels[3].x = f64::NAN;
    assert!(matches!(
        build_plan(&sc.spec, &ctx),
        Err(ControlError::NotFinite { index: 3 })
    ));
    let mut ctx = sc.ctx.clone();
    ctx.desired_pixels.truncate(3);
    ctx.initial_pixels.truncate(3);
    assert!(matches!(
        build_plan(&sc.spec, &ctx),
        Err(ControlError::TooFewFeatures { .. })
    ));
}

#[test]
fn bad_arm_input_is_named() {
    let sc = scenario("potential_sec82_visibility_joints");
    let mut s = sc.spec.clone();
    s.potential.as_mut().unwrap().arm.as_mut().unwrap().model = "ur5".into();
    assert_eq!(
        param_name(build_plan(&s, &sc.ctx).err().unwrap()),
        "planner.potential.arm.model"
    );
    let mut s = sc.spec.clone();
    s.potential
        .as_mut()
        .unwrap()
        .arm
        .as_mut()
        .unwrap()
        .initial_joints[4] = 2.0; // > 100 deg
    assert_eq!(param_name(build_plan(&s, &sc.ctx).err().unwrap()), "q5");
    let mut s = sc.spec.clone();
    s.potential.as_mut().unwrap().step = 0.0;
    assert_eq!(
        param_name(build_plan(&s, &sc.ctx).err().unwrap()),
        "planner.potential.step"
    );
}

#[test]
fn sampling_at_a_bad_time_is_an_error() {
    let sc = scenario("mezouar_energy_straight");
    let plan = build_plan(&sc.spec, &sc.ctx).unwrap();
    let mut out = PlannedSample::default();
    assert!(plan.sample(f64::NAN, &mut out).is_err());
    // Before the start the plan holds the start, after the end the goal.
    plan.sample(-1.0, &mut out).unwrap();
    assert!(!out.finished);
    plan.sample(1e9, &mut out).unwrap();
    assert!(out.finished);
}

/// `"selfcalibrated"` is parsed, and refused by name by the planners it is not implemented
/// for (their reconstruction is in K-hat's frame).
#[test]
fn self_calibrated_ginf_is_refused_by_name_outside_the_closed_form_plan() {
    let sc = scenario("mezouar_energy_straight");
    let relay = spec(
        r#"{"kind": "relay", "criterion": "energy", "duration": 5, "ginf": "selfcalibrated",
            "relays": [{"t": [0.05, -0.05, 0.55], "theta_u": [0.2, 0.1, -0.2]}]}"#,
    )
    .unwrap();
    assert_eq!(
        param_name(build_plan(&relay, &sc.ctx).err().unwrap()),
        "planner.ginf"
    );
    let potential =
        spec(r#"{"kind": "potential", "duration": 5, "ginf": "selfcalibrated"}"#).unwrap();
    assert_eq!(
        param_name(build_plan(&potential, &sc.ctx).err().unwrap()),
        "planner.ginf"
    );
    let mezouar = spec(
        r#"{"kind": "mezouar", "criterion": "energy", "duration": 5, "ginf": "selfcalibrated"}"#,
    )
    .unwrap();
    assert!(build_plan(&mezouar, &sc.ctx).is_ok());
}
