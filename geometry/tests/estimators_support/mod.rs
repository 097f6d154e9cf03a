//! Seeded synthetic two-view scenes with known ground truth, shared by the estimator tests.
//! Convention: X_cur = R X_des + t, H_e = R + t n*^T / d* for the plane n*.X_des = d*.
#![allow(dead_code)]

use nalgebra::{Matrix3, Vector2, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use viservo_geometry::so3;

/// 1 px at f = 800 px, in normalised coordinates: the image noise of the noisy tests.
pub const SIGMA: f64 = 1.0 / 800.0;

/// The points with Gaussian noise of standard deviation [`SIGMA`] on each coordinate.
pub fn noisy(rng: &mut ChaCha8Rng, p: &[Vector2<f64>]) -> Vec<Vector2<f64>> {
    let normal = Normal::new(0.0, SIGMA).unwrap();
    p.iter()
        .map(|v| v + Vector2::new(normal.sample(rng), normal.sample(rng)))
        .collect()
}

pub struct Scene {
    pub desired: Vec<Vector2<f64>>,
    pub current: Vec<Vector2<f64>>,
    pub points: Vec<Vector3<f64>>,
    pub rotation: Matrix3<f64>,
    pub translation: Vector3<f64>,
}

/// What the target looks like.
#[derive(Clone, Copy, Debug)]
pub enum Shape {
    /// All points on one random plane.
    Planar,
    /// Points in a box; the first three (the reference points) are kept well spread.
    Volume,
}

fn project(x: &Vector3<f64>) -> Vector2<f64> {
    Vector2::new(x.x / x.z, x.y / x.z)
}

/// A random rotation of angle at most `max_angle` radians.
pub fn random_rotation(rng: &mut ChaCha8Rng, max_angle: f64) -> Matrix3<f64> {
    let axis = Vector3::new(
        rng.gen_range(-1.0..1.0),
        rng.gen_range(-1.0..1.0),
        rng.gen_range(-1.0..1.0),
    );
    let axis = if axis.norm() > 1e-3 {
        axis.normalize()
    } else {
        Vector3::z()
    };
    so3::exp(&(axis * rng.gen_range(0.0..=max_angle)))
}

/// `n` points in front of the desired camera (depth 0.6..1.4 m, +-0.3 m laterally) seen by
/// a current camera displaced by (rotation, translation); retries until every point is in
/// front of both cameras.
pub fn scene(
    rng: &mut ChaCha8Rng,
    n: usize,
    shape: Shape,
    rotation: Matrix3<f64>,
    translation: Vector3<f64>,
) -> Scene {
    loop {
        let normal =
            Vector3::new(rng.gen_range(-0.4..0.4), rng.gen_range(-0.4..0.4), 1.0).normalize();
        let centre = Vector3::new(
            rng.gen_range(-0.05..0.05),
            rng.gen_range(-0.05..0.05),
            rng.gen_range(0.8..1.2),
        );
        let u = normal.cross(&Vector3::x()).normalize();
        let v = normal.cross(&u);
        let mut points = Vec::with_capacity(n);
        for i in 0..n {
            let p = match (shape, i) {
                // Reference triangle: large and well shaped on the plane.
                (_, 0..=2) => {
                    let a = i as f64 * 2.0944 + rng.gen_range(-0.3..0.3);
                    centre + (u * a.cos() + v * a.sin()) * 0.3
                }
                (Shape::Planar, _) => {
                    centre + u * rng.gen_range(-0.3..0.3) + v * rng.gen_range(-0.3..0.3)
                }
                (Shape::Volume, _) => {
                    centre
                        + u * rng.gen_range(-0.3..0.3)
                        + v * rng.gen_range(-0.3..0.3)
                        + normal * rng.gen_range(-0.25..0.25)
                }
            };
            points.push(p);
        }
        let cur: Vec<Vector3<f64>> = points.iter().map(|p| rotation * p + translation).collect();
        if points.iter().chain(cur.iter()).any(|p| p.z < 0.2) {
            continue;
        }
        return Scene {
            desired: points.iter().map(project).collect(),
            current: cur.iter().map(project).collect(),
            points,
            rotation,
            translation,
        };
    }
}

impl Scene {
    /// The unit normal n* (desired frame, oriented away from the camera) and the distance d*
    /// of the plane through points `refs`.
    pub fn reference_plane(&self, refs: [usize; 3]) -> (Vector3<f64>, f64) {
        let [a, b, c] = refs.map(|i| self.points[i]);
        let n = (b - a).cross(&(c - a)).normalize();
        let d = n.dot(&a);
        if d < 0.0 {
            (-n, -d)
        } else {
            (n, d)
        }
    }

    /// The true Euclidean homography of the plane through points `refs` (Malis eq. 36).
    pub fn homography(&self, refs: [usize; 3]) -> Matrix3<f64> {
        let (n, d) = self.reference_plane(refs);
        self.rotation + self.translation * n.transpose() / d
    }
}

/// A translation of norm `norm` in a uniformly drawn direction of the cube.
pub fn random_translation(rng: &mut ChaCha8Rng, norm: f64) -> Vector3<f64> {
    Vector3::new(
        rng.gen_range(-1.0..1.0),
        rng.gen_range(-1.0..1.0),
        rng.gen_range(-1.0..1.0),
    )
    .normalize()
        * norm
}

/// Frobenius distance between two homographies after scaling both to unit norm and fixing
/// the sign.
pub fn homography_distance(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    let (a, b) = (a / a.norm(), b / b.norm());
    (a - b).norm().min((a + b).norm())
}
