//! Shared synthetic scenes and a small closed loop for the planner tests.
#![allow(dead_code)]

use nalgebra::{Matrix3, Vector2, Vector3};
use viservo_control::law::tracking::{Tracking, TrackingConfig};
use viservo_control::planner::{Plan, PlanContext, PlannedSample};
use viservo_geometry::se3::exp_map_direct;
use viservo_geometry::{so3, CameraIntrinsics, Pose};

pub const WIDTH: f64 = 640.0;
pub const HEIGHT: f64 = 480.0;

/// Wide-angle camera (geometry-pitfalls.md item 8).
pub fn wide_camera() -> CameraIntrinsics {
    CameraIntrinsics::new(350.0, 350.0, 320.0, 240.0, 0.0).unwrap()
}

/// Non-planar target (the first three points define the reference plane).
pub fn target() -> Vec<Vector3<f64>> {
    [
        [-0.1, -0.1, 0.0],
        [0.12, -0.08, 0.0],
        [0.0, 0.12, 0.0],
        [0.1, 0.1, 0.05],
        [-0.12, 0.08, -0.06],
        [0.05, -0.15, 0.08],
        [-0.05, 0.02, 0.1],
        [0.15, 0.02, -0.05],
        [-0.15, -0.05, 0.04],
    ]
    .iter()
    .map(|p| Vector3::from(*p))
    .collect()
}

/// The camera at `centre` (object frame) looking at the object origin, rolled by `roll`
/// about its optical axis: returns cMo.
pub fn look_at(centre: Vector3<f64>, roll: f64) -> Pose {
    let z = (-centre).normalize();
    let up = if z.y.abs() < 0.9 {
        Vector3::y()
    } else {
        Vector3::x()
    };
    let x = up.cross(&z).normalize();
    let y = z.cross(&x);
    let r_oc = Matrix3::from_columns(&[x, y, z]) * so3::exp(&Vector3::new(0.0, 0.0, roll));
    Pose::new(r_oc.transpose(), -(r_oc.transpose() * centre))
}

/// Desired pose: 0.6 m in front of the target, facing it.
pub fn desired_pose() -> Pose {
    Pose::new(Matrix3::identity(), Vector3::new(0.0, 0.0, 0.6))
}

/// The generic displacement of the done-when (about 60 deg and 40 cm from the desired pose).
pub fn generic_initial_pose() -> Pose {
    look_at(Vector3::new(0.3, -0.2, -0.4), 0.85)
}

pub fn project_all(cam: &CameraIntrinsics, pose: &Pose, pts: &[Vector3<f64>]) -> Vec<Vector2<f64>> {
    pts.iter()
        .map(|p| {
            cam.project(&pose.transform_point(p))
                .expect("point in front")
        })
        .collect()
}

/// Angle between the optical axes' frames and distance between the optical centres.
pub fn displacement(a: &Pose, b: &Pose) -> (f64, f64) {
    let ab = a.compose(&b.inverse());
    (so3::angle(&ab.rotation), ab.translation.norm())
}

pub fn context(
    cam: CameraIntrinsics,
    cam_estimate: CameraIntrinsics,
    initial: Pose,
    desired: Pose,
    depth_estimate: f64,
) -> PlanContext {
    let pts = target();
    PlanContext {
        camera: cam,
        camera_estimate: cam_estimate,
        image_size: (WIDTH, HEIGHT),
        desired_pixels: project_all(&cam, &desired, &pts),
        initial_pixels: project_all(&cam, &initial, &pts),
        target_points: pts,
        initial_pose: initial,
        desired_pose: desired,
        depth_estimate,
        reference_points: Some([0, 1, 2]),
    }
}

/// Result of [`track`].
pub struct TrackRun {
    /// max over the run of the largest per-point distance |x - x*(t)| (pixels, true camera).
    pub max_tracking_px: f64,
    /// largest per-point distance to the desired image at the end (pixels).
    pub final_px: f64,
    /// the true camera poses visited.
    pub poses: Vec<Pose>,
}

/// Closed loop of FORMAT.md: measure through the true camera, read with K-hat, tracking law
/// (eq. 35), cMo_{k+1} = exp(v dt)^-1 cMo_k; runs the plan then `settle` more seconds.
pub fn track(plan: &dyn Plan, ctx: &PlanContext, gain: f64, dt: f64, settle: f64) -> TrackRun {
    let law = Tracking::new(TrackingConfig {
        gain,
        feedforward: true,
    })
    .unwrap();
    let mut sample = PlannedSample::default();
    let mut pose = ctx.initial_pose;
    let steps = ((plan.duration() + settle) / dt).round() as usize;
    let (mut max_px, mut poses) = (0.0_f64, Vec::with_capacity(steps));
    let mut current = vec![Vector2::zeros(); ctx.target_points.len()];
    for k in 0..=steps {
        let t = k as f64 * dt;
        plan.sample(t, &mut sample).unwrap();
        for (i, p) in ctx.target_points.iter().enumerate() {
            let px = ctx
                .camera
                .project(&pose.transform_point(p))
                .expect("point in front");
            current[i] = ctx.camera_estimate.pixel_to_normalized(&px);
            // The planned pixels are s*(t) read back with K-hat (the image the plan targets).
            let planned_px = ctx.camera_estimate.normalized_to_pixel(&sample.s[i]);
            max_px = max_px.max((px - planned_px).norm());
        }
        poses.push(pose);
        let out = law.compute(&current, &sample).unwrap();
        pose = exp_map_direct(&out.screw, dt).inverse().compose(&pose);
    }
    let last = project_all(&ctx.camera, &pose, &ctx.target_points);
    let final_px = last
        .iter()
        .zip(&ctx.desired_pixels)
        .map(|(a, b)| (a - b).norm())
        .fold(0.0, f64::max);
    TrackRun {
        max_tracking_px: max_px,
        final_px,
        poses,
    }
}

/// A scenario file of config/scenarios read into what the planner tests need.
pub struct Scenario {
    pub ctx: PlanContext,
    pub spec: viservo_control::planner::PlannerSpec,
    pub gain: f64,
    pub dt: f64,
    pub json: serde_json::Value,
}

fn vec3(v: &serde_json::Value) -> Vector3<f64> {
    Vector3::new(
        v[0].as_f64().unwrap(),
        v[1].as_f64().unwrap(),
        v[2].as_f64().unwrap(),
    )
}

fn intrinsics(v: &serde_json::Value) -> CameraIntrinsics {
    let f = |k: &str| v[k].as_f64().unwrap();
    CameraIntrinsics::new(
        f("fx"),
        f("fy"),
        f("cx"),
        f("cy"),
        v["skew"].as_f64().unwrap_or(0.0),
    )
    .unwrap()
}

pub fn pose(v: &serde_json::Value) -> Pose {
    Pose::from_translation_theta_u(&vec3(&v["t"]), &vec3(&v["theta_u"]))
}

/// Reads config/scenarios/<name>.json (relative to the workspace).
pub fn scenario(name: &str) -> Scenario {
    let path = format!(
        "{}/../config/scenarios/{name}.json",
        env!("CARGO_MANIFEST_DIR")
    );
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).expect("scenario file")).unwrap();
    let cam = intrinsics(&json["camera"]);
    let est = intrinsics(&json["camera_estimate"]);
    let pts: Vec<Vector3<f64>> = json["target_points"]
        .as_array()
        .unwrap()
        .iter()
        .map(vec3)
        .collect();
    let (initial, desired) = (pose(&json["initial_pose"]), pose(&json["desired_pose"]));
    let refs = json["reference_points"]
        .as_array()
        .map(|r| [0, 1, 2].map(|k| r[k].as_u64().unwrap() as usize));
    let ctx = PlanContext {
        camera: cam,
        camera_estimate: est,
        image_size: (
            json["camera"]["width"].as_f64().unwrap(),
            json["camera"]["height"].as_f64().unwrap(),
        ),
        desired_pixels: project_all(&cam, &desired, &pts),
        initial_pixels: project_all(&cam, &initial, &pts),
        target_points: pts,
        initial_pose: initial,
        desired_pose: desired,
        depth_estimate: json["depth_estimate"].as_f64().unwrap(),
        reference_points: refs,
    };
    let spec = serde_json::from_value(json["planner"].clone()).expect("planner object");
    Scenario {
        ctx,
        spec,
        gain: json["gain"].as_f64().unwrap(),
        dt: json["dt"].as_f64().unwrap(),
        json,
    }
}
