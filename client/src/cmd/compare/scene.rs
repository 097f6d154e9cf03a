//! The simulated set-up of Malis Sec. 5: a target of 30 points or more (planar, or in a 20 cm
//! cube with the first 4 coplanar), the five displacements of Sec. 5.1-5.2.3, and noisy
//! images (Gaussian, `noise_px` standard deviation on every pixel coordinate).
//!
//! The paper does not give its camera: we use f = 800 px, 640 x 480, principal point at the
//! centre, the desired camera 0.6 m from the centre of the target, looking at it. The
//! displacement is X_cur = R X_des + t (Malis eq. 12, H_e = R + t n*^T / d*).

use nalgebra::{Matrix3, Vector2, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use viservo_geometry::{so3, CameraIntrinsics};

/// Points of a target by default (the figures go from 8 to 30); `--sizes` beyond it draws
/// more, the first 30 being the same.
pub const TARGET_POINTS: usize = 30;

/// Depth of the target centre in the desired camera frame (metres).
const TARGET_DEPTH: f64 = 0.6;

/// One displacement of Sec. 5.
#[derive(Debug, Clone, Copy)]
pub struct Case {
    pub name: &'static str,
    pub figure: &'static str,
    pub planar: bool,
    /// Translation t in metres.
    pub t: [f64; 3],
    /// Rotation theta-u in degrees.
    pub theta_u_deg: [f64; 3],
}

/// The five cases, in the paper's order.
pub const CASES: [Case; 5] = [
    Case {
        name: "planar",
        figure: "Fig. 14",
        planar: true,
        t: [-0.38, 0.38, 0.45],
        theta_u_deg: [64.0, -16.0, 138.0],
    },
    Case {
        name: "null-rotation",
        figure: "Fig. 15",
        planar: false,
        t: [0.0, 0.0, 0.0],
        theta_u_deg: [0.0, 0.0, 0.0],
    },
    Case {
        name: "pure-rotation",
        figure: "Fig. 16",
        planar: false,
        t: [0.0, 0.0, 0.0],
        theta_u_deg: [6.0, 6.0, 6.0],
    },
    Case {
        name: "pure-translation",
        figure: "Fig. 17",
        planar: false,
        t: [0.06, 0.06, 0.06],
        theta_u_deg: [0.0, 0.0, 0.0],
    },
    Case {
        name: "generic",
        figure: "Fig. 18",
        planar: false,
        t: [-0.38, 0.38, 0.45],
        theta_u_deg: [64.0, -16.0, 138.0],
    },
];

impl Case {
    pub fn rotation(&self) -> Matrix3<f64> {
        so3::exp(&Vector3::from(self.theta_u_deg.map(f64::to_radians)))
    }

    pub fn translation(&self) -> Vector3<f64> {
        Vector3::from(self.t)
    }
}

/// The camera of the simulation.
pub fn camera() -> CameraIntrinsics {
    CameraIntrinsics {
        fx: 800.0,
        fy: 800.0,
        cx: 320.0,
        cy: 240.0,
        skew: 0.0,
    }
}

/// The target in the desired camera frame: the first four points on the plane Z = 0.6 m
/// (a well-spread quadrilateral, jittered; points 0, 1, 2 are the reference points), the
/// others uniform in the 20 cm cube (non-planar) or on the same plane (planar); `count` >= 4
/// points in all.
pub fn target(rng: &mut ChaCha8Rng, planar: bool, count: usize) -> Vec<Vector3<f64>> {
    let corners = [[-0.08, -0.08], [0.09, -0.07], [0.0, 0.09], [0.07, 0.06]];
    let mut points = Vec::with_capacity(count);
    for c in corners {
        let (x, y) = (
            c[0] + rng.gen_range(-0.01..0.01),
            c[1] + rng.gen_range(-0.01..0.01),
        );
        points.push(Vector3::new(x, y, TARGET_DEPTH));
    }
    while points.len() < count {
        let (x, y) = (rng.gen_range(-0.1..0.1), rng.gen_range(-0.1..0.1));
        let z = if planar {
            0.0
        } else {
            rng.gen_range(-0.1..0.1)
        };
        points.push(Vector3::new(x, y, TARGET_DEPTH + z));
    }
    points
}

/// Unit normal n* (desired frame) and distance d* of the plane of the reference points 0, 1, 2.
pub fn reference_plane(points: &[Vector3<f64>]) -> (Vector3<f64>, f64) {
    let n = (points[1] - points[0])
        .cross(&(points[2] - points[0]))
        .normalize();
    let n = if n.dot(&points[0]) < 0.0 { -n } else { n };
    (n, n.dot(&points[0]))
}

/// Noise-free pixels of the points in the desired and current views, and how many fall
/// outside the 640 x 480 image in either (reported, not removed: the estimators do not care).
pub fn project(
    points: &[Vector3<f64>],
    case: &Case,
) -> (Vec<Vector2<f64>>, Vec<Vector2<f64>>, usize) {
    let cam = camera();
    let (r, t) = (case.rotation(), case.translation());
    let mut outside = 0;
    let mut des = Vec::with_capacity(points.len());
    let mut cur = Vec::with_capacity(points.len());
    for p in points {
        let q = r * p + t;
        let a = cam.normalized_to_pixel(&Vector2::new(p.x / p.z, p.y / p.z));
        let b = cam.normalized_to_pixel(&Vector2::new(q.x / q.z, q.y / q.z));
        let inside = |v: &Vector2<f64>| (0.0..640.0).contains(&v.x) && (0.0..480.0).contains(&v.y);
        if !(inside(&a) && inside(&b)) || q.z <= 0.0 {
            outside += 1;
        }
        des.push(a);
        cur.push(b);
    }
    (des, cur, outside)
}

/// Adds Gaussian noise to pixels and returns normalised coordinates.
pub fn noisy_normalised(
    rng: &mut ChaCha8Rng,
    pixels: &[Vector2<f64>],
    normal: &Normal<f64>,
) -> Vec<Vector2<f64>> {
    let cam = camera();
    pixels
        .iter()
        .map(|p| {
            let q = Vector2::new(p.x + normal.sample(rng), p.y + normal.sample(rng));
            cam.pixel_to_normalized(&q)
        })
        .collect()
}
