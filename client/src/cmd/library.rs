//! `viservo library list | add NAME | show NAME | remove NAME | activate NAME`: the daemon's
//! goal library (SQLite on the daemon's side), through its goal service.

use std::path::PathBuf;

use anyhow::{Context, Result};
use viservo_protocol::goal::planner_flags;
use viservo_protocol::{
    EstimatorKind, GoalOp, GoalRequest, GoalSpec, ImagePoints, InteractionKind, LawKind,
    MezouarCriterion, PlannerKind, StereoOptions, StereoProfileKind, StereoTaskKind,
    DEFAULT_PREFIX,
};

use crate::cmd::goal::{
    build_spec, print_response, FileOptions, FilePoint, GoalFile, GoalOptionArgs, GoalSource,
};
use crate::ipc::{exit_code, Ipc};

#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    pub op: Op,
    /// Service-name prefix of the daemon (and of the sim, for add --teach/--at-pose).
    #[arg(long, default_value = DEFAULT_PREFIX, global = true)]
    pub prefix: String,
}

// Parsed once per process: the size of the `Add` variant costs nothing worth boxing for.
#[allow(clippy::large_enum_variant)]
#[derive(clap::Subcommand)]
pub enum Op {
    /// List the stored goal names.
    List,
    /// Store a goal (taught, rendered at a pose, or from a file) under NAME.
    Add {
        name: String,
        #[command(flatten)]
        source: GoalSource,
        #[command(flatten)]
        options: GoalOptionArgs,
    },
    /// Print the goal stored under NAME as a goal file (JSON, usable with `goal --file`).
    Show {
        name: String,
        /// Also write the stored spec's raw bytes (exactly what the library holds) to FILE.
        #[arg(long)]
        bytes: Option<PathBuf>,
    },
    /// Delete the goal stored under NAME.
    Remove { name: String },
    /// Servo to the goal stored under NAME.
    Activate { name: String },
}

pub fn run(args: Args) -> Result<i32> {
    exit_code(run_inner(args))
}

fn run_inner(args: Args) -> Result<i32> {
    let ipc = Ipc::new(&args.prefix)?;
    match args.op {
        Op::List => {
            let mut offset = 0u32;
            loop {
                let mut req = GoalRequest::new(GoalOp::LibraryList);
                req.list_offset = offset;
                let r = ipc.goal_request(req)?;
                if !r.is_accepted() {
                    return Ok(print_response("library list", &r));
                }
                for name in r.names() {
                    println!("{name}");
                }
                offset += r.n_names;
                if r.n_names == 0 || offset >= r.total_names {
                    return Ok(0);
                }
            }
        }
        Op::Add {
            name,
            source,
            options,
        } => {
            let spec = build_spec(&ipc, &source, &options)?;
            let mut req = GoalRequest::library(GoalOp::LibraryAdd, &name)?;
            req.spec = spec;
            Ok(print_response("library add", &ipc.goal_request(req)?))
        }
        Op::Show { name, bytes } => {
            let r = ipc.goal_request(GoalRequest::library(GoalOp::LibraryShow, &name)?)?;
            if !r.is_accepted() {
                return Ok(print_response("library show", &r));
            }
            if let Some(path) = bytes {
                std::fs::write(&path, r.spec.as_bytes())
                    .with_context(|| format!("writing {}", path.display()))?;
            }
            println!("{}", serde_json::to_string_pretty(&goal_file_of(&r.spec))?);
            Ok(0)
        }
        Op::Remove { name } => {
            let r = ipc.goal_request(GoalRequest::library(GoalOp::LibraryRemove, &name)?)?;
            Ok(print_response("library remove", &r))
        }
        Op::Activate { name } => {
            let r = ipc.goal_request(GoalRequest::library(GoalOp::LibraryActivate, &name)?)?;
            Ok(print_response("library activate", &r))
        }
    }
}

fn file_points(p: &ImagePoints) -> Vec<FilePoint> {
    p.points()
        .iter()
        .map(|p| FilePoint {
            id: p.id,
            u: p.u,
            v: p.v,
        })
        .collect()
}

fn positive(v: f64) -> Option<f64> {
    (v > 0.0).then_some(v)
}

/// A stored spec as a goal file, the inverse of `goal::spec_from_goal_file` (invalid points of a
/// stored goal do not occur: goals hold measured points only).
pub fn goal_file_of(spec: &GoalSpec) -> GoalFile {
    let o = &spec.options;
    let index = |i: u32| (i != viservo_protocol::goal::INDEX_DEFAULT).then_some(i);
    let refs = o.reference_points;
    // The stereo options are shown for stereo goals (or when they differ from the defaults).
    let st = spec.stereo;
    let stereo =
        (o.law == LawKind::RufHoraud.as_u32() || st != StereoOptions::DEFAULT).then_some(st);
    GoalFile {
        camera_id: spec.camera_id,
        points: file_points(&spec.goal),
        points_second: file_points(&spec.goal_second),
        relays: spec.relays().iter().map(file_points).collect(),
        options: FileOptions {
            law: LawKind::from_u32(o.law).map(|k| k.name().to_string()),
            planner: PlannerKind::from_u32(o.planner).map(|k| k.name().to_string()),
            estimator: EstimatorKind::from_u32(o.estimator)
                .map(|k| format!("{k:?}").to_lowercase()),
            interaction: InteractionKind::from_u32(o.interaction)
                .map(|k| format!("{k:?}").to_lowercase()),
            criterion: MezouarCriterion::from_u32(o.criterion)
                .map(|k| format!("{k:?}").to_lowercase()),
            gain: positive(o.gain),
            depth_estimate: positive(o.depth_estimate),
            duration: positive(o.planner_duration_s),
            converge_px: positive(o.convergence_px),
            control_point: index(o.control_point),
            reference_points: refs.iter().all(|&r| index(r).is_some()).then_some(refs),
            max_linear: positive(o.max_linear),
            max_angular: positive(o.max_angular),
            joint_limits: (o.planner_flags & planner_flags::JOINT_LIMITS != 0).then_some(true),
            relays: (o.planner_flags & planner_flags::RELAYS_FROM_LIBRARY != 0)
                .then(|| "library".to_string()),
            task: stereo
                .and_then(|s| StereoTaskKind::from_u32(s.task))
                .map(|k| k.name().to_string()),
            profile: stereo
                .and_then(|s| StereoProfileKind::from_u32(s.profile))
                .map(|k| format!("{k:?}").to_lowercase()),
            accel: stereo.map(|s| s.accel),
            decel: stereo.map(|s| s.decel),
            rotation_fraction: stereo.map(|s| s.rotation_fraction),
            centre_id: stereo.and_then(|s| index(s.centre_id)),
            ginf: (o.planner_flags & planner_flags::GINF_SELF_CALIBRATED != 0)
                .then(|| "selfcalibrated".to_string()),
        },
        metadata: spec.metadata().unwrap_or("").to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cmd::goal::spec_from_goal_file;

    #[test]
    fn shown_stereo_goal_file_rebuilds_the_same_spec() {
        let json = r#"{"points": [{"id": 3, "u": 100.5, "v": 200.25}],
            "points_second": [{"id": 3, "u": 90.0, "v": 201.0}],
            "options": {"law": "ruf-horaud", "task": "rotation-first", "profile": "constant",
                        "accel": 0.0, "decel": 0.1, "rotation_fraction": 0.3, "centre_id": 3}}"#;
        let file: GoalFile = serde_json::from_str(json).unwrap();
        let mut a = spec_from_goal_file(&file).unwrap();
        let mut b = spec_from_goal_file(&goal_file_of(&a)).unwrap();
        a.created_unix_s = 0;
        b.created_unix_s = 0;
        assert_eq!(a.as_bytes(), b.as_bytes());
        assert_eq!(b.stereo.centre_id, 3);
    }

    #[test]
    fn shown_goal_file_rebuilds_the_same_spec() {
        let json = r#"{"points": [{"id": 3, "u": 100.5, "v": 200.25}, {"id": 8, "u": 1.0, "v": 2.0}],
            "relays": [[{"id": 3, "u": 90.0, "v": 210.0}]],
            "options": {"law": "pbvs", "estimator": "dlt", "interaction": "mean", "criterion": "acceleration",
                        "gain": 0.7, "reference_points": [0, 1, 2], "control_point": 1},
            "metadata": "m"}"#;
        let file: GoalFile = serde_json::from_str(json).unwrap();
        let mut a = spec_from_goal_file(&file).unwrap();
        let mut b = spec_from_goal_file(&goal_file_of(&a)).unwrap();
        a.created_unix_s = 0;
        b.created_unix_s = 0;
        assert_eq!(a.as_bytes(), b.as_bytes());
    }
}
