//! Scenarios with a `planner` are tracked (Mezouar eq. 35) and add the planned pixel columns;
//! scenarios with a `rig` go to control::stereo. Uses the planner and rig helpers' files.

use std::path::PathBuf;

use viservo_control::sim::{self, ScenarioOutput};

fn load(name: &str) -> serde_json::Value {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../config/scenarios")
        .join(format!("{name}.json"));
    serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap()
}

#[test]
fn a_planned_scenario_is_tracked_and_writes_the_planned_pixels() {
    let v = load("mezouar_energy_straight");
    let out = sim::run_json(&v).unwrap();
    let n = v["target_points"].as_array().unwrap().len();
    assert_eq!(out.header.len(), 15 + 4 * n);
    assert_eq!(out.header[15 + 2 * n], "us0");
    let dt = v["dt"].as_f64().unwrap();
    let duration = v["planner"]["duration"].as_f64().unwrap();
    assert!(out.rows.len() >= (duration / dt) as usize);
    // At the end the planned pixels are the goal and the measured ones reach them.
    let last = out.rows.last().unwrap();
    for i in 0..n {
        let (u, us) = (last[15 + 2 * i].unwrap(), last[15 + 2 * n + 2 * i].unwrap());
        assert!((u - us).abs() < 0.5, "point {i}: {u} vs planned {us}");
    }
}

#[test]
fn a_planned_scenario_must_be_tracked_by_ibvs() {
    let mut v = load("mezouar_energy_straight");
    v["law"] = serde_json::json!("pbvs");
    match sim::run_json(&v) {
        Err(sim::SimError::Field { field, .. }) => assert_eq!(field, "law"),
        other => panic!("{other:?}"),
    }
}

#[test]
fn a_rig_scenario_is_dispatched_to_the_stereo_module() {
    let v = load("stereo_translation");
    match sim::run_any(&v).unwrap() {
        ScenarioOutput::Rig(o) => assert!(o.header.iter().any(|h| h == "l_u0")),
        ScenarioOutput::Mono(_) => panic!("not dispatched"),
    }
}
