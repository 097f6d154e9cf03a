//! Issue #5's daemon-side planner inputs, end to end with the real daemon and sim:
//! - the potential-field plan with the joint-limit force (Mezouar Sec. 8, eq. 41), the joint
//!   angles read by the daemon from the sim's `<prefix>/joints` service, on the Sec. 8.2
//!   displacement with the camera on the sim's PUMA 560 (config/scenarios/
//!   potential_sec82_visibility_joints.json): converges with every joint inside its limits and
//!   every point inside the image over the whole run;
//! - relays retrieved by the daemon from its goal library (Sec. 7.1: match graph, Dijkstra):
//!   the goal converges through the relay the graph finds, and the reply names it;
//! - the typed refusals: joint limits without a joint state, library relays without a path.

use std::time::Duration;

use viservo_protocol::goal::planner_flags;
use viservo_protocol::{
    GoalRequest, GoalSpec, ImagePoints, LawKind, PlannerKind, PoseWire, RejectCode, SimOp,
};
use viservo_tests::*;

/// The Sec. 8.2 scenario file.
fn sec82() -> serde_json::Value {
    let path = workspace_root().join("config/scenarios/potential_sec82_visibility_joints.json");
    serde_json::from_str(&std::fs::read_to_string(&path).expect("scenario")).expect("json")
}

fn arr(v: &serde_json::Value) -> Vec<f64> {
    v.as_array()
        .expect("array")
        .iter()
        .map(|x| x.as_f64().expect("number"))
        .collect()
}

fn toml_list(v: &[f64]) -> String {
    let items: Vec<String> = v.iter().map(|x| format!("{x:?}")).collect();
    format!("[{}]", items.join(", "))
}

/// Sim overrides reproducing the scenario: its camera, target, start pose (the scenario's
/// initial pose) and the arm at the scenario's initial joints with its hand-eye mount.
fn sec82_sim_overrides(s: &serde_json::Value) -> String {
    let c = &s["camera"];
    let points: Vec<String> = s["target_points"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| toml_list(&arr(p)))
        .collect();
    let ids: Vec<String> = (0..points.len()).map(|i| i.to_string()).collect();
    let arm = &s["planner"]["potential"]["arm"];
    format!(
        "[camera]\nfx = {:?}\nfy = {:?}\ncx = {:?}\ncy = {:?}\n\
         [target]\npoints = [{}]\nids = [{}]\n\
         [start_pose]\nt = {}\ntheta_u = {}\n\
         [robot]\nmode = \"eye-in-hand\"\n\
         [robot.arm]\nmodel = \"puma560\"\nq_start = {}\ne_m_c = {{ t = {}, theta_u = {} }}\n",
        c["fx"].as_f64().unwrap(),
        c["fy"].as_f64().unwrap(),
        c["cx"].as_f64().unwrap(),
        c["cy"].as_f64().unwrap(),
        points.join(", "),
        ids.join(", "),
        toml_list(&arr(&s["initial_pose"]["t"])),
        toml_list(&arr(&s["initial_pose"]["theta_u"])),
        toml_list(&arr(&arm["initial_joints"])),
        toml_list(&arr(&arm["hand_eye"]["t"])),
        toml_list(&arr(&arm["hand_eye"]["theta_u"])),
    )
}

/// Runs `viservo demo --json ARGS` and returns its exit code and summary.
fn demo(world: &World, args: &[&str]) -> (Option<i32>, serde_json::Value) {
    let out = world.dir.join("out");
    let daemon = workspace_root().join("config/daemon.toml");
    let mut all = vec![
        "demo".to_string(),
        "--json".into(),
        "--rate".into(),
        "250".into(),
        "--out".into(),
        out.display().to_string(),
        "--daemon-config".into(),
        daemon.display().to_string(),
    ];
    all.extend(args.iter().map(|s| s.to_string()));
    let all: Vec<&str> = all.iter().map(String::as_str).collect();
    let output = world.viservo(&all);
    let stdout = String::from_utf8_lossy(&output.stdout);
    let stderr = String::from_utf8_lossy(&output.stderr);
    let s = serde_json::from_str(stdout.trim())
        .unwrap_or_else(|e| panic!("{e}: stdout:\n{stdout}\nstderr:\n{stderr}"));
    (output.status.code(), s)
}

/// The default demo displacement (50 deg, 30 cm) with the camera on the sim's PUMA 560 at
/// Corke's nominal posture: the daemon reads the joints over IPC and plans with them; the run
/// converges with no joint stopped at a limit and every point in the image.
#[test]
fn potential_plan_with_joint_limits_converges_on_the_arm() {
    let world = World::new("potarm");
    let sim_cfg = workspace_root().join("config/sim.toml");
    let (code, s) = demo(
        &world,
        &[
            "--sim-config",
            sim_cfg.to_str().unwrap(),
            "--eye-in-hand",
            "--planner",
            "potential",
            "--joint-limits",
            "--duration",
            "3",
            "--timeout",
            "30",
        ],
    );
    assert_eq!(code, Some(0), "{s}");
    assert_eq!(s["converged"], true, "{s}");
    assert_eq!(s["planner"], "potential", "{s}");
    assert!(s["true_final_error_px"].as_f64().unwrap() < 0.5, "{s}");
    assert!(
        (s["start_rotation_deg"].as_f64().unwrap() - 50.0).abs() < 1.0,
        "{s}"
    );
    let excursion = s["max_joint_excursion"]
        .as_f64()
        .expect("joint states seen");
    assert!(excursion < 1.0, "joint excursion {excursion}: {s}");
    assert_eq!(s["joint_limit_stops"], 0, "{s}");
    assert!(
        s["min_border_px"].as_f64().expect("frames seen") > 0.0,
        "{s}"
    );
}

/// Mezouar Sec. 8.2 on the sim's PUMA 560, placed as config/scenarios/PLANNERS.md ("Sec. 8.2
/// on the PUMA 560") describes: the daemon plans with the joints it reads from the sim (the
/// planner keeps them consistent with its camera path by inverse kinematics) and the tracked
/// run keeps every joint inside its range and every point inside the image.
#[test]
fn potential_plan_with_joint_limits_keeps_the_arm_and_the_points_inside() {
    let world = World::new("potjoints");
    let s = sec82();
    let sim_cfg = world.sim_config(&sec82_sim_overrides(&s));
    let d = arr(&s["desired_pose"]["t"]);
    let dtu = arr(&s["desired_pose"]["theta_u"]);
    let goal_pose: Vec<String> = d.iter().chain(&dtu).map(|x| x.to_string()).collect();
    let mut args: Vec<&str> = vec!["--sim-config", sim_cfg.to_str().unwrap(), "--goal-pose"];
    args.extend(goal_pose.iter().map(String::as_str));
    args.extend([
        "--planner",
        "potential",
        "--joint-limits",
        "--criterion",
        "acceleration",
        "--duration",
        "12",
        "--depth",
        "0.6",
        "--reference-points",
        "0",
        "1",
        "2",
        "--timeout",
        "60",
    ]);
    let (code, summary) = demo(&world, &args);
    println!("{summary}");
    assert_eq!(code, Some(0), "{summary}");
    assert_eq!(summary["converged"], true, "{summary}");
    assert_eq!(summary["planner"], "potential", "{summary}");
    for key in ["final_error_px", "true_final_error_px"] {
        assert!(summary[key].as_f64().unwrap() < 0.5, "{key}: {summary}");
    }
    // The Sec. 8.2 displacement (about 1.2 m and 140 deg), not a start at the goal.
    assert!(
        summary["start_rotation_deg"].as_f64().unwrap() > 100.0,
        "{summary}"
    );
    assert!(
        summary["start_distance_m"].as_f64().unwrap() > 1.0,
        "{summary}"
    );
    // Every joint strictly inside its range for the whole run, never stopped at a limit
    // (from the sim's published joint states).
    let excursion = summary["max_joint_excursion"]
        .as_f64()
        .expect("joint states seen");
    assert!(excursion < 0.98, "joint excursion {excursion}: {summary}");
    assert_eq!(summary["joint_limit_stops"], 0, "{summary}");
    // Every goal point in every frame, inside the image.
    let border = summary["min_border_px"].as_f64().expect("frames seen");
    assert!(
        border > 0.0,
        "closest approach to the border {border} px: {summary}"
    );
}

#[test]
fn library_relay_goal_converges_through_the_relay_dijkstra_finds() {
    let world = World::new("librelay");
    let sim_cfg = workspace_root().join("config/sim.toml");
    let (code, summary) = demo(
        &world,
        &[
            "--sim-config",
            sim_cfg.to_str().unwrap(),
            "--planner",
            "relay",
            "--relays",
            "library",
            "--criterion",
            "acceleration",
            "--duration",
            "3",
            "--timeout",
            "30",
        ],
    );
    assert_eq!(code, Some(0), "{summary}");
    assert_eq!(summary["converged"], true, "{summary}");
    assert_eq!(summary["planner"], "relay", "{summary}");
    assert!(
        summary["true_final_error_px"].as_f64().unwrap() < 0.5,
        "{summary}"
    );
    // Of the two stored candidates the half-way view sees the whole target (12 shared
    // features with both ends) and the turned one only part of it: the shortest path is
    // current -> half -> goal.
    assert_eq!(
        summary["relays"],
        serde_json::json!(["demo-relay-half"]),
        "{summary}"
    );
}

/// A sim, a daemon with the PUMA 560 configured, and the test's bus.
fn free_flying_world(name: &str) -> (World, Proc, Proc, Bus) {
    let world = World::new(name);
    let sim = world.spawn_sim("");
    let daemon = world.spawn_daemon("[arm]\nmodel = \"puma560\"\n");
    let bus = Bus::new(&world);
    wait_sim_up(&bus, &sim);
    wait_daemon_up(&bus, &daemon);
    (world, sim, daemon, bus)
}

/// A goal from the sim's view at `pose` with `planner` and `flags`.
fn goal_at(bus: &Bus, pose: PoseWire, planner: PlannerKind, flags: u32) -> GoalSpec {
    let view = sim_request(bus, SimOp::RenderAtPose, pose).expect("sim answers");
    let mut spec = GoalSpec::EMPTY;
    spec.goal = ImagePoints::from_points(view.frames[0].points()).expect("points");
    spec.options.law = LawKind::Ibvs as u32;
    spec.options.planner = planner as u32;
    spec.options.planner_flags = flags;
    spec.options.depth_estimate = 0.5;
    spec
}

/// The answer to setting `spec`, asked again while the daemon's goal thread has no frame of
/// the last 100 ms to plan from (frames flow at 1 kHz, but a loaded machine can stall the sim
/// longer than that): the refusals under test are the planners' own.
fn set_goal_with_view(bus: &Bus, spec: GoalSpec) -> viservo_protocol::GoalResponse {
    let no_view = |r: &viservo_protocol::GoalResponse| {
        !r.is_accepted() && r.reason().contains("no recent frame")
    };
    wait_for(Duration::from_secs(20), || {
        let r = goal_request(bus, GoalRequest::set_goal(spec)).expect("answer");
        if no_view(&r) {
            std::thread::sleep(Duration::from_millis(20));
            None
        } else {
            Some(r)
        }
    })
    .expect("the goal thread sees a current frame within 20 s")
}

fn moved_pose() -> PoseWire {
    let mut p = sim_start_pose();
    p.translation[0] += 0.05;
    p.theta_u[2] += 0.3;
    p
}

#[test]
fn joint_limits_without_a_joint_state_and_relays_without_a_path_are_typed_refusals() {
    let (_world, _sim, _daemon, bus) = free_flying_world("plannerrefusals");
    let potential = goal_at(
        &bus,
        moved_pose(),
        PlannerKind::Potential,
        planner_flags::JOINT_LIMITS,
    );
    let r = set_goal_with_view(&bus, potential);
    assert!(!r.is_accepted());
    assert_eq!(
        r.reject_code(),
        Some(RejectCode::NoJointState),
        "{}",
        r.reason()
    );
    // The same goal without the flag is planned as before.
    let mut plain = potential;
    plain.options.planner_flags = 0;
    let r = set_goal_with_view(&bus, plain);
    assert!(r.is_accepted(), "{}", r.reason());
    // An empty library has no relay for the goal.
    let relay = goal_at(
        &bus,
        moved_pose(),
        PlannerKind::Relay,
        planner_flags::RELAYS_FROM_LIBRARY,
    );
    let r = set_goal_with_view(&bus, relay);
    assert!(!r.is_accepted());
    assert_eq!(
        r.reject_code(),
        Some(RejectCode::NoRelayPath),
        "{}",
        r.reason()
    );
    // Joint limits asked of the relay planner: refused as unsupported.
    let mut wrong = relay;
    wrong.options.planner_flags = planner_flags::JOINT_LIMITS;
    let r = set_goal_with_view(&bus, wrong);
    assert_eq!(
        r.reject_code(),
        Some(RejectCode::Unsupported),
        "{}",
        r.reason()
    );
}
