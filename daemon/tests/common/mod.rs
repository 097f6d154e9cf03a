//! Synthetic scenes for the daemon tests: a planar target seen by the configured camera.
#![allow(dead_code)]

use nalgebra::{Vector2, Vector3, Vector6};
use viservo_daemon::config::Config;
use viservo_daemon::cycle::{CycleInput, CycleSettings, ServoCycle};
use viservo_daemon::task::{build_task, Task, TaskDefaults};
use viservo_geometry::se3::{exp_map_direct, Pose};
use viservo_geometry::CameraIntrinsics;
use viservo_protocol::{
    FeatureFrame, FeaturePoint, GoalSpec, ImagePoints, ScrewStatus, VelocityScrew,
};
use viservo_telemetry::TelemetryRecord;

pub const TIMEOUT_NS: u64 = 100_000_000;

/// Object points of a planar target (z = 0), ids 10, 11, ...
pub fn target() -> Vec<Vector3<f64>> {
    [
        [-0.1, -0.1],
        [0.1, -0.1],
        [0.1, 0.1],
        [-0.1, 0.1],
        [0.03, -0.05],
        [-0.04, 0.06],
    ]
    .iter()
    .map(|p| Vector3::new(p[0], p[1], 0.0))
    .collect()
}

pub fn camera(cfg: &Config) -> CameraIntrinsics {
    let c = &cfg.camera;
    CameraIntrinsics::new(c.fx, c.fy, c.cx, c.cy, c.skew).unwrap()
}

pub fn desired_pose() -> Pose {
    Pose::from_translation_theta_u(&Vector3::new(0.0, 0.0, 0.6), &Vector3::zeros())
}

/// About 35 degrees and 20 cm away from the desired pose.
pub fn start_pose() -> Pose {
    Pose::from_translation_theta_u(
        &Vector3::new(0.08, -0.05, 0.75),
        &Vector3::new(0.2, -0.25, 0.45),
    )
}

/// The frame the camera sees at cMo = `pose`.
pub fn render(cam: &CameraIntrinsics, pose: &Pose, sequence: u64, stamp_ns: u64) -> FeatureFrame {
    let mut f = FeatureFrame::new(0, sequence, stamp_ns);
    f.publish_ns = stamp_ns;
    for (i, x) in target().iter().enumerate() {
        let p = cam
            .project(&pose.transform_point(x))
            .expect("target in front of the camera");
        f.push(FeaturePoint::new(10 + i as u32, p.x, p.y)).unwrap();
    }
    f
}

/// A goal spec from the view at `pose`.
pub fn goal_spec(cam: &CameraIntrinsics, pose: &Pose) -> GoalSpec {
    let f = render(cam, pose, 0, 1);
    let mut spec = GoalSpec::EMPTY;
    spec.goal = ImagePoints::from_points(f.points()).unwrap();
    spec.options.depth_estimate = pose.translation.z;
    spec
}

pub fn task_for(cfg: &Config, spec: &GoalSpec) -> Box<Task> {
    let defaults = TaskDefaults::from_config(cfg).unwrap();
    Box::new(build_task(spec, &defaults, 1).unwrap())
}

pub fn new_cycle() -> ServoCycle {
    ServoCycle::new(CycleSettings {
        frame_timeout_ns: TIMEOUT_NS,
        camera_id: 0,
        convergence_filter_s: Config::default().control.convergence_filter_s,
    })
}

/// One cycle at time `now_ns` with an optional frame; returns the screw.
pub fn step(cycle: &mut ServoCycle, now_ns: u64, frame: Option<&FeatureFrame>) -> VelocityScrew {
    let mut record = TelemetryRecord::EMPTY;
    step_recorded(cycle, now_ns, frame, &mut record)
}

/// [`step`], keeping the cycle's telemetry record.
pub fn step_recorded(
    cycle: &mut ServoCycle,
    now_ns: u64,
    frame: Option<&FeatureFrame>,
    record: &mut TelemetryRecord,
) -> VelocityScrew {
    let mut screw = VelocityScrew::zero(ScrewStatus::NoGoal);
    let input = CycleInput {
        deadline_ns: now_ns,
        cycle_start_ns: now_ns,
        receive_ns: now_ns,
        frame,
        shutting_down: false,
    };
    cycle.step(&input, &mut screw, record);
    screw
}

/// Applies `screw` for `dt` s to the camera: cMo_{k+1} = exp(v dt)^-1 cMo_k.
pub fn integrate(pose: &Pose, screw: &[f64; 6], dt: f64) -> Pose {
    exp_map_direct(&Vector6::from_column_slice(screw), dt)
        .inverse()
        .compose(pose)
}

/// Largest pixel distance between two frames' points.
pub fn max_px_error(a: &FeatureFrame, b: &FeatureFrame) -> f64 {
    a.points()
        .iter()
        .zip(b.points())
        .map(|(p, q)| (Vector2::new(p.u, p.v) - Vector2::new(q.u, q.v)).norm())
        .fold(0.0, f64::max)
}

/// A task built with the frame the camera sees at `view` as the current image (planners).
pub fn task_from_view(cfg: &Config, spec: &GoalSpec, view: &Pose) -> Box<Task> {
    let defaults = TaskDefaults::from_config(cfg).unwrap();
    let frame = render(&camera(cfg), view, 0, 1);
    Box::new(viservo_daemon::task::build_task_from_view(spec, &defaults, 1, Some(&frame)).unwrap())
}

/// Roughly half-way between `start_pose()` and `desired_pose()` (a relay view).
pub fn halfway_pose() -> Pose {
    Pose::from_translation_theta_u(
        &Vector3::new(0.04, -0.025, 0.675),
        &Vector3::new(0.1, -0.125, 0.225),
    )
}

/// The optical centre of the camera at cMo = `pose`, in the object frame.
pub fn centre(pose: &Pose) -> Vector3<f64> {
    -(pose.rotation.transpose() * pose.translation)
}

/// Distance of `p` from the segment a-b.
pub fn distance_to_segment(p: &Vector3<f64>, a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    let ab = b - a;
    let s = ((p - a).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0);
    (p - (a + ab * s)).norm()
}
