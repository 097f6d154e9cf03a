//! A simulated stereo rig for the daemon tests: camera 1 at c0Mc1 from camera 0, a non-planar
//! target, a daemon configuration with a matching `[stereo]` section.
#![allow(dead_code)]

use nalgebra::Vector3;
use viservo_daemon::config::Config;
use viservo_daemon::stereo::StereoSection;
use viservo_geometry::{CameraIntrinsics, Pose};
use viservo_protocol::{
    FeatureFrame, FeaturePoint, GoalSpec, ImagePoints, LawKind, StereoTaskKind,
};

/// A non-planar target (the projective reconstruction needs depth), ids 0..12.
pub fn target() -> Vec<Vector3<f64>> {
    [
        [-0.1, -0.08, 0.0],
        [0.1, -0.08, 0.03],
        [0.1, 0.08, -0.04],
        [-0.1, 0.08, 0.06],
        [0.0, -0.06, 0.08],
        [0.08, 0.0, -0.06],
        [0.0, 0.07, 0.05],
        [-0.09, 0.0, -0.05],
        [0.05, 0.04, 0.1],
        [-0.05, -0.04, -0.08],
        [0.06, -0.03, -0.02],
        [-0.03, 0.05, 0.04],
    ]
    .iter()
    .map(|p| Vector3::new(p[0], p[1], p[2]))
    .collect()
}

pub fn rig_config() -> Config {
    let mut cfg = Config::default();
    cfg.camera.fx = 350.0;
    cfg.camera.fy = 350.0;
    cfg.control.gain = 4.0;
    cfg.safety.max_linear = 0.3;
    cfg.stereo = Some(StereoSection {
        camera_id: 1,
        fx: 350.0,
        fy: 350.0,
        cx: 320.0,
        cy: 240.0,
        skew: 0.0,
        // The believed rig transform is a few mm / mrad off the true one below.
        c0_m_c1: viservo_daemon::stereo::PoseSection {
            t: [0.097, 0.002, -0.003],
            theta_u: [0.004, -0.006, 0.002],
        },
        translations: vec![[0.08, 0.0, 0.0], [0.0, 0.08, 0.0]],
        move_s: 0.5,
        settle_s: 0.05,
        frames: 10,
    });
    cfg.validate(std::path::Path::new("test.toml")).unwrap();
    cfg
}

pub fn true_c0_m_c1() -> Pose {
    Pose::from_translation_theta_u(&Vector3::new(0.1, 0.0, 0.0), &Vector3::zeros())
}

pub fn camera() -> CameraIntrinsics {
    CameraIntrinsics::new(350.0, 350.0, 320.0, 240.0, 0.0).unwrap()
}

/// The frames of both cameras at c0Mo = `pose`.
pub fn render(pose: &Pose, sequence: u64, stamp_ns: u64) -> [FeatureFrame; 2] {
    let k = camera();
    let c1_m_o = true_c0_m_c1().inverse().compose(pose);
    [(0u32, *pose), (1, c1_m_o)].map(|(id, p)| {
        let mut f = FeatureFrame::new(id, sequence, stamp_ns);
        f.publish_ns = stamp_ns;
        for (i, x) in target().iter().enumerate() {
            let px = k.project(&p.transform_point(x)).expect("in front");
            f.push(FeaturePoint::new(i as u32, px.x, px.y)).unwrap();
        }
        f
    })
}

pub fn goal_at(pose: &Pose, task: StereoTaskKind) -> GoalSpec {
    let [l, r] = render(pose, 0, 1);
    let mut spec = GoalSpec::EMPTY;
    spec.goal = ImagePoints::from_points(l.points()).unwrap();
    spec.goal_second = ImagePoints::from_points(r.points()).unwrap();
    spec.options.law = LawKind::RufHoraud.as_u32();
    spec.options.planner_duration_s = 4.0;
    spec.options.convergence_px = 0.2;
    spec.stereo.task = task.as_u32();
    spec
}

pub fn goal_pose() -> Pose {
    Pose::from_translation_theta_u(&Vector3::new(0.0, 0.0, 0.6), &Vector3::zeros())
}
