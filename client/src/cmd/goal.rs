//! `viservo goal --teach | --at-pose tx ty tz rx ry rz | --file goal.json`: builds a goal and
//! sends it to the daemon. Teach and at-pose goals are rendered by the sim; the daemon only
//! ever receives points.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};
use viservo_protocol::goal::planner_flags;
use viservo_protocol::text;
use viservo_protocol::{
    EstimatorKind, FeatureFrame, FeaturePoint, GoalOp, GoalOptions, GoalRequest, GoalResponse,
    GoalSpec, ImagePoints, InteractionKind, LawKind, MezouarCriterion, PlannerKind, PoseWire,
    SimOp, StereoOptions, StereoProfileKind, StereoTaskKind, DEFAULT_PREFIX, MAX_RELAY_IMAGES,
};

use crate::ipc::{exit_code, pose_wire_from_args, Ipc};

/// Law and planner options shared by `goal`, `library add` and `demo`.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct GoalOptionArgs {
    /// Control law: ibvs, pbvs, 2.5d or ruf-horaud (the stereo rig's tasks) [2.5d; ibvs with a
    /// planner, which only it tracks].
    #[arg(long)]
    pub law: Option<String>,
    /// Planner: none, mezouar, potential or relay [none].
    #[arg(long)]
    pub planner: Option<String>,
    /// Homography estimator of the image-fed laws: auto, hl, dlt, vp, el [auto].
    #[arg(long)]
    pub estimator: Option<String>,
    /// IBVS interaction matrix: current, desired, mean [current].
    #[arg(long)]
    pub interaction: Option<String>,
    /// Mezouar criterion: energy or acceleration [energy].
    #[arg(long)]
    pub criterion: Option<String>,
    /// Gain lambda [daemon default].
    #[arg(long)]
    pub gain: Option<f64>,
    /// d-hat* (2.5D) or the constant IBVS depth, metres [daemon default].
    #[arg(long)]
    pub depth: Option<f64>,
    /// Seconds along the plan (planners) [daemon default].
    #[arg(long)]
    pub duration: Option<f64>,
    /// Image error (px) under which the task counts as converged [daemon default].
    #[arg(long)]
    pub converge_px: Option<f64>,
    /// Indices (into the goal points) of the three reference-plane points of the homography
    /// [chosen by the daemon].
    #[arg(long, num_args = 3, value_names = ["I", "J", "K"])]
    pub reference_points: Option<Vec<u32>>,
    /// Potential planner: add the joint-limit force of the eye-in-hand arm (Mezouar eq. 41);
    /// the daemon needs its `[arm]` model and the arm's joint state.
    #[arg(long)]
    pub joint_limits: bool,
    /// Relay planner: where the relay images come from: `goal` (given with the goal) or
    /// `library` (retrieved by the daemon from its goal library, Mezouar Sec. 7.1) [goal].
    #[arg(long)]
    pub relays: Option<String>,
    /// Ruf-Horaud task (law ruf-horaud): translation, rotation-first or rotation-last
    /// [translation].
    #[arg(long)]
    pub task: Option<String>,
    /// Ruf-Horaud velocity profile: trapezoid or constant [trapezoid].
    #[arg(long)]
    pub profile: Option<String>,
    /// Fractions of each phase accelerating / decelerating (trapezoid) [0.25 / 0.25].
    #[arg(long)]
    pub accel: Option<f64>,
    #[arg(long)]
    pub decel: Option<f64>,
    /// Fraction of the duration spent rotating (rotation tasks) [0.5].
    #[arg(long)]
    pub rotation_fraction: Option<f64>,
    /// Feature id of the Ruf-Horaud centre point [the first goal point].
    #[arg(long)]
    pub centre_id: Option<u32>,
    /// Mezouar planner: the collineation at infinity, `estimated` (Faugeras-Lustman with the
    /// daemon's K-hat) or `selfcalibrated` (K-hat's focal lengths self-calibrated from the
    /// images first; config/scenarios/PLANNERS.md, `planner.ginf`) [estimated].
    #[arg(long)]
    pub ginf: Option<String>,
}

/// Where the goal image comes from.
#[derive(clap::Args, Debug)]
#[group(required = true, multiple = false)]
pub struct GoalSource {
    /// Take the sim's current view as the goal.
    #[arg(long)]
    pub teach: bool,
    /// Ask the sim to render the view from cMo = (tx ty tz, theta-u rx ry rz), without moving.
    #[arg(long, num_args = 6, value_names = ["TX", "TY", "TZ", "RX", "RY", "RZ"], allow_negative_numbers = true)]
    pub at_pose: Option<Vec<f64>>,
    /// A JSON goal file: {"points": [{"id", "u", "v"}], optional "camera_id", "relays",
    /// "options", "metadata"}.
    #[arg(long)]
    pub file: Option<PathBuf>,
}

#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    pub source: GoalSource,
    #[command(flatten)]
    pub options: GoalOptionArgs,
    /// Also store the goal in the daemon's library under this name.
    #[arg(long)]
    pub save: Option<String>,
    /// Service-name prefix of the daemon and sim.
    #[arg(long, default_value = DEFAULT_PREFIX)]
    pub prefix: String,
}

pub fn run(args: Args) -> Result<i32> {
    exit_code(run_inner(args))
}

fn run_inner(args: Args) -> Result<i32> {
    let ipc = Ipc::new(&args.prefix)?;
    let spec = build_spec(&ipc, &args.source, &args.options)?;
    let response = ipc.goal_request(GoalRequest::set_goal(spec))?;
    let code = print_response("goal", &response);
    if code == 0 {
        if let Some(name) = &args.save {
            let mut req = GoalRequest::library(GoalOp::LibraryAdd, name)?;
            req.spec = spec;
            return Ok(print_response("library add", &ipc.goal_request(req)?));
        }
    }
    Ok(code)
}

/// Prints an answer; 0 when accepted, 3 when rejected (the reason is printed).
pub fn print_response(what: &str, r: &GoalResponse) -> i32 {
    if r.is_accepted() {
        println!("{what}: accepted (goal id {}): {}", r.goal_id, r.reason());
        if r.op == GoalOp::SetGoal as u32 || r.op == GoalOp::LibraryActivate as u32 {
            // With relays from the library, the names are the relays used, in order.
            let relays: Vec<&str> = r.names().collect();
            if !relays.is_empty() {
                println!("{what}: relays from the library: {}", relays.join(" -> "));
            }
        }
        0
    } else {
        let code = r
            .reject_code()
            .map(|c| format!("{c:?}"))
            .unwrap_or_else(|| r.reject.to_string());
        eprintln!("{what}: rejected ({code}): {}", r.reason());
        3
    }
}

/// The goal spec from a source: the sim's view (teach, at-pose) or a file, with the options.
pub fn build_spec(ipc: &Ipc, source: &GoalSource, options: &GoalOptionArgs) -> Result<GoalSpec> {
    let mut spec = if let Some(path) = &source.file {
        spec_from_file(path)?
    } else {
        let (op, pose, how) = match &source.at_pose {
            Some(v) => (SimOp::RenderAtPose, pose_wire_from_args(v)?, "at-pose"),
            None => (SimOp::RenderCurrent, PoseWire::default(), "teach"),
        };
        let answer = ipc.sim_request(op, pose)?;
        if answer.ok == 0 {
            bail!("the sim refused to render: {}", answer.reason());
        }
        let Some(frame) = answer.frames().first() else {
            bail!("the sim answered without a frame");
        };
        let p = answer.pose;
        let meta = format!(
            "{how}: cMo t = [{:.4}, {:.4}, {:.4}] theta-u = [{:.4}, {:.4}, {:.4}]",
            p.translation[0],
            p.translation[1],
            p.translation[2],
            p.theta_u[0],
            p.theta_u[1],
            p.theta_u[2]
        );
        let mut spec = spec_from_frame(frame, &meta)?;
        if let Some(second) = answer.frames().get(1) {
            // A stereo rig: the other camera's view is the second goal image.
            spec.goal_second = valid_points(second)?;
        }
        spec
    };
    apply_options(&mut spec.options, options)?;
    apply_stereo_options(&mut spec.stereo, options)?;
    Ok(spec)
}

/// A goal from a rendered frame: its valid points only (a point outside the taught view
/// cannot be a goal).
pub fn spec_from_frame(frame: &FeatureFrame, metadata: &str) -> Result<GoalSpec> {
    let mut spec = GoalSpec::EMPTY;
    let mut n = 0;
    for p in frame.points().iter().filter(|p| p.is_valid()) {
        spec.goal.points[n] = *p;
        n += 1;
    }
    if n == 0 {
        bail!("no target point is visible in that view");
    }
    spec.goal.n_points = n as u32;
    spec.camera_id = frame.camera_id;
    spec.created_unix_s = unix_now();
    spec.metadata = text::encode_lossy(metadata);
    Ok(spec)
}

fn unix_now() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0)
}

/// One point of a goal file.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FilePoint {
    pub id: u32,
    pub u: f64,
    pub v: f64,
}

/// Options of a goal file (every field optional; same meaning as the command-line flags).
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FileOptions {
    pub law: Option<String>,
    pub planner: Option<String>,
    pub estimator: Option<String>,
    pub interaction: Option<String>,
    pub criterion: Option<String>,
    pub gain: Option<f64>,
    pub depth_estimate: Option<f64>,
    pub duration: Option<f64>,
    pub converge_px: Option<f64>,
    pub control_point: Option<u32>,
    pub reference_points: Option<[u32; 3]>,
    pub max_linear: Option<f64>,
    pub max_angular: Option<f64>,
    /// As `--joint-limits`.
    pub joint_limits: Option<bool>,
    /// As `--relays`: "goal" or "library".
    pub relays: Option<String>,
    /// Ruf-Horaud (law ruf-horaud): as the flags `--task`, `--profile`, `--accel`, `--decel`,
    /// `--rotation-fraction`, `--centre-id`.
    pub task: Option<String>,
    pub profile: Option<String>,
    pub accel: Option<f64>,
    pub decel: Option<f64>,
    pub rotation_fraction: Option<f64>,
    pub centre_id: Option<u32>,
    /// As `--ginf`: "estimated" or "selfcalibrated".
    pub ginf: Option<String>,
}

/// The goal file format.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GoalFile {
    #[serde(default)]
    pub camera_id: u32,
    pub points: Vec<FilePoint>,
    /// The stereo rig's other camera's goal image, same ids (law ruf-horaud).
    #[serde(default)]
    pub points_second: Vec<FilePoint>,
    #[serde(default)]
    pub relays: Vec<Vec<FilePoint>>,
    #[serde(default)]
    pub options: FileOptions,
    #[serde(default)]
    pub metadata: String,
}

fn image_points(points: &[FilePoint], what: &str) -> Result<ImagePoints> {
    let pts: Vec<FeaturePoint> = points
        .iter()
        .map(|p| FeaturePoint::new(p.id, p.u, p.v))
        .collect();
    ImagePoints::from_points(&pts).with_context(|| format!("{what}: {} points", points.len()))
}

/// Reads a goal file. Values are passed on as given: the daemon validates them (finite,
/// counts, ids) and answers with a reason, so a malformed goal is reported by the daemon.
pub fn spec_from_file(path: &Path) -> Result<GoalSpec> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let file: GoalFile =
        serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
    spec_from_goal_file(&file)
}

pub fn spec_from_goal_file(file: &GoalFile) -> Result<GoalSpec> {
    let mut spec = GoalSpec::EMPTY;
    spec.camera_id = file.camera_id;
    spec.goal = image_points(&file.points, "points")?;
    if file.relays.len() > MAX_RELAY_IMAGES {
        bail!(
            "relays: {} images, at most {MAX_RELAY_IMAGES}",
            file.relays.len()
        );
    }
    for (i, r) in file.relays.iter().enumerate() {
        spec.relays[i] = image_points(r, "relays")?;
    }
    spec.n_relays = file.relays.len() as u32;
    spec.created_unix_s = unix_now();
    spec.metadata = text::encode(&file.metadata).context("metadata")?;
    let o = &file.options;
    let flags = GoalOptionArgs {
        law: o.law.clone(),
        planner: o.planner.clone(),
        estimator: o.estimator.clone(),
        interaction: o.interaction.clone(),
        criterion: o.criterion.clone(),
        gain: o.gain,
        depth: o.depth_estimate,
        duration: o.duration,
        converge_px: o.converge_px,
        reference_points: o.reference_points.map(|r| r.to_vec()),
        joint_limits: o.joint_limits.unwrap_or(false),
        relays: o.relays.clone(),
        task: o.task.clone(),
        profile: o.profile.clone(),
        accel: o.accel,
        decel: o.decel,
        rotation_fraction: o.rotation_fraction,
        centre_id: o.centre_id,
        ginf: o.ginf.clone(),
    };
    apply_options(&mut spec.options, &flags)?;
    apply_stereo_options(&mut spec.stereo, &flags)?;
    spec.goal_second = image_points(&file.points_second, "points_second")?;
    if let Some(c) = o.control_point {
        spec.options.control_point = c;
    }
    if let Some(r) = o.reference_points {
        spec.options.reference_points = r;
    }
    spec.options.max_linear = o.max_linear.unwrap_or(0.0);
    spec.options.max_angular = o.max_angular.unwrap_or(0.0);
    Ok(spec)
}

fn parse_name<T: Copy>(what: &str, value: &str, table: &[(&str, T)]) -> Result<T> {
    table
        .iter()
        .find(|(n, _)| *n == value)
        .map(|(_, v)| *v)
        .ok_or_else(|| {
            let names: Vec<&str> = table.iter().map(|(n, _)| *n).collect();
            anyhow::anyhow!("unknown {what} `{value}` (one of: {})", names.join(", "))
        })
}

/// The valid points of a frame (a point outside the view cannot be a goal).
pub fn valid_points(frame: &FeatureFrame) -> Result<ImagePoints> {
    let pts: Vec<FeaturePoint> = frame
        .points()
        .iter()
        .filter(|p| p.is_valid())
        .copied()
        .collect();
    Ok(ImagePoints::from_points(&pts)?)
}

/// Writes the Ruf-Horaud options into `s`; absent flags keep the defaults.
pub fn apply_stereo_options(s: &mut StereoOptions, a: &GoalOptionArgs) -> Result<()> {
    if let Some(v) = &a.task {
        let t = [
            ("translation", StereoTaskKind::Translation),
            ("rotation-first", StereoTaskKind::RotationFirst),
            ("rotation-last", StereoTaskKind::RotationLast),
        ];
        s.task = parse_name("task", v, &t)?.as_u32();
    }
    if let Some(v) = &a.profile {
        let t = [
            ("trapezoid", StereoProfileKind::Trapezoid),
            ("constant", StereoProfileKind::Constant),
        ];
        s.profile = parse_name("profile", v, &t)?.as_u32();
    }
    if let Some(v) = a.accel {
        s.accel = v;
    }
    if let Some(v) = a.decel {
        s.decel = v;
    }
    if let Some(v) = a.rotation_fraction {
        s.rotation_fraction = v;
    }
    if let Some(v) = a.centre_id {
        s.centre_id = v;
    }
    Ok(())
}

/// Writes the named options into `o`; absent flags keep the daemon's defaults.
pub fn apply_options(o: &mut GoalOptions, a: &GoalOptionArgs) -> Result<()> {
    if let Some(v) = &a.law {
        let t = [
            ("ibvs", LawKind::Ibvs),
            ("pbvs", LawKind::Pbvs),
            ("2.5d", LawKind::Law25d),
            ("ruf-horaud", LawKind::RufHoraud),
        ];
        o.law = parse_name("law", v, &t)?.as_u32();
    }
    if let Some(v) = &a.planner {
        let t = [
            ("none", PlannerKind::None),
            ("mezouar", PlannerKind::Mezouar),
            ("potential", PlannerKind::Potential),
            ("relay", PlannerKind::Relay),
        ];
        o.planner = parse_name("planner", v, &t)?.as_u32();
        if a.law.is_none() && o.planner != PlannerKind::None as u32 {
            // A plan is tracked by the image-based law (Mezouar eq. 35): the default then.
            o.law = LawKind::Ibvs as u32;
        }
    }
    if let Some(v) = &a.estimator {
        let t = [
            ("auto", EstimatorKind::Auto),
            ("hl", EstimatorKind::Hl),
            ("dlt", EstimatorKind::Dlt),
            ("vp", EstimatorKind::Vp),
            ("el", EstimatorKind::El),
        ];
        o.estimator = parse_name("estimator", v, &t)?.as_u32();
    }
    if let Some(v) = &a.interaction {
        let t = [
            ("current", InteractionKind::Current),
            ("desired", InteractionKind::Desired),
            ("mean", InteractionKind::Mean),
        ];
        o.interaction = parse_name("interaction", v, &t)?.as_u32();
    }
    if let Some(v) = &a.criterion {
        let t = [
            ("energy", MezouarCriterion::Energy),
            ("acceleration", MezouarCriterion::Acceleration),
        ];
        o.criterion = parse_name("criterion", v, &t)?.as_u32();
    }
    if let Some(v) = a.gain {
        o.gain = v;
    }
    if let Some(v) = a.depth {
        o.depth_estimate = v;
    }
    if let Some(v) = a.duration {
        o.planner_duration_s = v;
    }
    if let Some(v) = a.converge_px {
        o.convergence_px = v;
    }
    if let Some(r) = &a.reference_points {
        anyhow::ensure!(r.len() == 3, "reference points: three indices");
        o.reference_points = [r[0], r[1], r[2]];
    }
    if a.joint_limits {
        o.planner_flags |= planner_flags::JOINT_LIMITS;
    }
    if let Some(v) = &a.relays {
        let t = [("goal", false), ("library", true)];
        if parse_name("relays", v, &t)? {
            o.planner_flags |= planner_flags::RELAYS_FROM_LIBRARY;
        } else {
            o.planner_flags &= !planner_flags::RELAYS_FROM_LIBRARY;
        }
    }
    if let Some(v) = &a.ginf {
        let t = [("estimated", false), ("selfcalibrated", true)];
        if parse_name("ginf", v, &t)? {
            o.planner_flags |= planner_flags::GINF_SELF_CALIBRATED;
        } else {
            o.planner_flags &= !planner_flags::GINF_SELF_CALIBRATED;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn goal_file_round_trips_into_a_spec() {
        let json = r#"{"points": [{"id": 3, "u": 100.5, "v": 200.0}, {"id": 8, "u": 1.0, "v": 2.0}],
            "relays": [[{"id": 3, "u": 90.0, "v": 210.0}]],
            "options": {"law": "ibvs", "planner": "mezouar", "gain": 0.7, "converge_px": 0.3},
            "metadata": "hand-made"}"#;
        let file: GoalFile = serde_json::from_str(json).unwrap();
        let spec = spec_from_goal_file(&file).unwrap();
        assert_eq!(
            spec.goal.points(),
            &[
                FeaturePoint::new(3, 100.5, 200.0),
                FeaturePoint::new(8, 1.0, 2.0)
            ]
        );
        assert_eq!(spec.relays().len(), 1);
        assert_eq!(spec.options.law, LawKind::Ibvs.as_u32());
        assert_eq!(spec.options.planner, PlannerKind::Mezouar.as_u32());
        assert_eq!((spec.options.gain, spec.options.convergence_px), (0.7, 0.3));
        assert_eq!(spec.metadata().unwrap(), "hand-made");
    }

    #[test]
    fn a_stereo_goal_file_carries_both_images_and_the_task() {
        let json = r#"{"points": [{"id": 3, "u": 100.5, "v": 200.0}],
            "points_second": [{"id": 3, "u": 80.0, "v": 201.0}],
            "options": {"law": "ruf-horaud", "task": "rotation-last", "profile": "trapezoid",
                        "accel": 0.1, "decel": 0.2, "rotation_fraction": 0.4, "centre_id": 3}}"#;
        let file: GoalFile = serde_json::from_str(json).unwrap();
        let spec = spec_from_goal_file(&file).unwrap();
        assert_eq!(spec.options.law, LawKind::RufHoraud.as_u32());
        assert_eq!(
            spec.goal_second.points(),
            &[FeaturePoint::new(3, 80.0, 201.0)]
        );
        let s = spec.stereo;
        assert_eq!(s.task, StereoTaskKind::RotationLast.as_u32());
        assert_eq!(s.profile, StereoProfileKind::Trapezoid.as_u32());
        assert_eq!((s.accel, s.decel, s.rotation_fraction), (0.1, 0.2, 0.4));
        assert_eq!(s.centre_id, 3);
        let bad = GoalOptionArgs {
            task: Some("sideways".into()),
            ..Default::default()
        };
        let e = apply_stereo_options(&mut StereoOptions::default(), &bad)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("sideways") && e.contains("rotation-first"),
            "{e}"
        );
    }

    #[test]
    fn a_planner_without_a_law_is_tracked_by_ibvs() {
        let mut o = GoalOptions::DEFAULT;
        let planned = GoalOptionArgs {
            planner: Some("mezouar".into()),
            ..Default::default()
        };
        apply_options(&mut o, &planned).unwrap();
        assert_eq!(o.law, LawKind::Ibvs as u32);
        assert_eq!(o.planner, PlannerKind::Mezouar as u32);
        // An explicit law is kept (the daemon then says why it refuses the combination).
        let mut o = GoalOptions::DEFAULT;
        let explicit = GoalOptionArgs {
            law: Some("2.5d".into()),
            ..planned
        };
        apply_options(&mut o, &explicit).unwrap();
        assert_eq!(o.law, LawKind::Law25d as u32);
    }

    #[test]
    fn joint_limits_and_library_relays_set_their_flags() {
        let json = r#"{"points": [{"id": 1, "u": 1.0, "v": 2.0}],
            "options": {"planner": "relay", "relays": "library"}}"#;
        let spec = spec_from_goal_file(&serde_json::from_str(json).unwrap()).unwrap();
        assert_eq!(
            spec.options.planner_flags,
            planner_flags::RELAYS_FROM_LIBRARY
        );
        let mut o = GoalOptions::DEFAULT;
        let a = GoalOptionArgs {
            planner: Some("potential".into()),
            joint_limits: true,
            ..Default::default()
        };
        apply_options(&mut o, &a).unwrap();
        assert_eq!(o.planner_flags, planner_flags::JOINT_LIMITS);
        let bad = GoalOptionArgs {
            relays: Some("attic".into()),
            ..Default::default()
        };
        let e = apply_options(&mut o, &bad).unwrap_err().to_string();
        assert!(e.contains("attic") && e.contains("library"), "{e}");
    }

    #[test]
    fn ginf_selfcalibrated_sets_its_flag_and_estimated_clears_it() {
        let json = r#"{"points": [{"id": 1, "u": 1.0, "v": 2.0}],
            "options": {"planner": "mezouar", "ginf": "selfcalibrated"}}"#;
        let spec = spec_from_goal_file(&serde_json::from_str(json).unwrap()).unwrap();
        assert_eq!(
            spec.options.planner_flags,
            planner_flags::GINF_SELF_CALIBRATED
        );
        let mut o = spec.options;
        let a = GoalOptionArgs {
            ginf: Some("estimated".into()),
            ..Default::default()
        };
        apply_options(&mut o, &a).unwrap();
        assert_eq!(o.planner_flags, 0);
        let bad = GoalOptionArgs {
            ginf: Some("true".into()),
            ..Default::default()
        };
        let e = apply_options(&mut o, &bad).unwrap_err().to_string();
        assert!(e.contains("ginf") && e.contains("selfcalibrated"), "{e}");
    }

    #[test]
    fn unknown_option_names_and_fields_are_errors() {
        let mut o = GoalOptions::DEFAULT;
        let bad = GoalOptionArgs {
            law: Some("magic".into()),
            ..Default::default()
        };
        let e = apply_options(&mut o, &bad).unwrap_err().to_string();
        assert!(e.contains("magic") && e.contains("2.5d"), "{e}");
        let json = r#"{"points": [], "colour": 1}"#;
        assert!(serde_json::from_str::<GoalFile>(json).is_err());
    }

    #[test]
    fn too_many_points_are_refused_before_sending() {
        let pts: Vec<FilePoint> = (0..65)
            .map(|i| FilePoint {
                id: i,
                u: 0.0,
                v: 0.0,
            })
            .collect();
        let file = GoalFile {
            camera_id: 0,
            points: pts,
            points_second: vec![],
            relays: vec![],
            options: FileOptions::default(),
            metadata: String::new(),
        };
        assert!(spec_from_goal_file(&file).is_err());
    }

    #[test]
    fn a_frame_becomes_a_goal_of_its_valid_points() {
        let mut f = FeatureFrame::new(0, 1, 2);
        f.push(FeaturePoint::new(1, 10.0, 20.0)).unwrap();
        f.push(FeaturePoint {
            id: 2,
            valid: 0,
            u: 0.0,
            v: 0.0,
        })
        .unwrap();
        f.push(FeaturePoint::new(5, 30.0, 40.0)).unwrap();
        let spec = spec_from_frame(&f, "teach").unwrap();
        let ids: Vec<u32> = spec.goal.points().iter().map(|p| p.id).collect();
        assert_eq!(ids, vec![1, 5]);
        assert!(spec_from_frame(&FeatureFrame::new(0, 0, 0), "x").is_err());
    }
}
