//! Seeded synthetic scenes with known ground truth, shared by the core_* tests.
#![allow(dead_code)]

use nalgebra::{Matrix3, Vector2, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use viservo_geometry::so3;

/// A planar scene: desired camera at the origin, X_cur = R X_des + t, n*.X_des = d*.
pub struct PlanarScene {
    pub rotation: Matrix3<f64>,
    pub translation: Vector3<f64>,
    pub normal: Vector3<f64>,
    pub distance: f64,
    pub desired: Vec<Vector2<f64>>,
    pub current: Vec<Vector2<f64>>,
}

impl PlanarScene {
    /// H_e = R + t n*^T / d* (Malis eq. 36).
    pub fn homography(&self) -> Matrix3<f64> {
        self.rotation + self.translation * self.normal.transpose() / self.distance
    }
    pub fn t_over_d(&self) -> Vector3<f64> {
        self.translation / self.distance
    }
}

pub fn random_unit(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    loop {
        let v = Vector3::new(
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
        );
        let n = v.norm();
        if n > 0.1 && n <= 1.0 {
            return v / n;
        }
    }
}

/// Random rotation of angle in [0, max_angle].
pub fn random_rotation(rng: &mut ChaCha8Rng, max_angle: f64) -> Matrix3<f64> {
    let axis = random_unit(rng);
    so3::exp(&(axis * rng.gen_range(0.0..=max_angle)))
}

/// A plane facing the desired camera (normal within 50 deg of the optical axis), `n` points
/// seen by both cameras, displacement (rotation up to `max_angle`, translation of norm
/// `t_norm` times d*).
pub fn planar_scene(rng: &mut ChaCha8Rng, n: usize, max_angle: f64, t_norm: f64) -> PlanarScene {
    loop {
        let mut normal = random_unit(rng);
        if normal.z < 0.0 {
            normal = -normal;
        }
        if normal.z < 0.65 {
            continue;
        }
        let distance = rng.gen_range(0.5..2.0);
        let rotation = random_rotation(rng, max_angle);
        let translation = random_unit(rng) * t_norm * distance;
        let mut desired = Vec::with_capacity(n);
        let mut current = Vec::with_capacity(n);
        let mut ok = true;
        for _ in 0..n {
            let m = Vector3::new(rng.gen_range(-0.4..0.4), rng.gen_range(-0.4..0.4), 1.0);
            let x_des = m * (distance / normal.dot(&m));
            let x_cur = rotation * x_des + translation;
            if x_des.z < 0.05 || x_cur.z < 0.05 {
                ok = false;
                break;
            }
            desired.push(Vector2::new(m.x, m.y));
            current.push(Vector2::new(x_cur.x / x_cur.z, x_cur.y / x_cur.z));
        }
        if ok {
            return PlanarScene {
                rotation,
                translation,
                normal,
                distance,
                desired,
                current,
            };
        }
    }
}

/// Angle between two rotations, in degrees.
pub fn rotation_error_deg(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    so3::distance(a, b).to_degrees()
}

/// Desired points, current points, R, t of a non-planar scene.
pub type CubeScene = (
    Vec<Vector2<f64>>,
    Vec<Vector2<f64>>,
    Matrix3<f64>,
    Vector3<f64>,
);

/// A non-planar target: `n` points in a 20 cm cube centred 0.8 m in front of the desired
/// camera, seen after a generic displacement. Returns (desired, current, R, t).
pub fn cube_scene(rng: &mut ChaCha8Rng, n: usize) -> CubeScene {
    loop {
        let rotation = random_rotation(rng, 0.5);
        let translation = random_unit(rng) * rng.gen_range(0.05..0.3);
        let mut desired = Vec::with_capacity(n);
        let mut current = Vec::with_capacity(n);
        let mut ok = true;
        for _ in 0..n {
            let x = Vector3::new(
                rng.gen_range(-0.1..0.1),
                rng.gen_range(-0.1..0.1),
                0.8 + rng.gen_range(-0.1..0.1),
            );
            let y = rotation * x + translation;
            if y.z < 0.1 {
                ok = false;
                break;
            }
            desired.push(Vector2::new(x.x / x.z, x.y / x.z));
            current.push(Vector2::new(y.x / y.z, y.y / y.z));
        }
        if ok {
            return (desired, current, rotation, translation);
        }
    }
}

/// A planar scene with a prescribed displacement.
pub fn planar_scene_with(
    rng: &mut ChaCha8Rng,
    n: usize,
    rotation: Matrix3<f64>,
    translation: Vector3<f64>,
) -> PlanarScene {
    let normal = Vector3::new(rng.gen_range(-0.3..0.3), rng.gen_range(-0.3..0.3), 1.0).normalize();
    let distance = rng.gen_range(0.5..1.5);
    let mut desired = Vec::with_capacity(n);
    let mut current = Vec::with_capacity(n);
    while desired.len() < n {
        let m = Vector3::new(rng.gen_range(-0.4..0.4), rng.gen_range(-0.4..0.4), 1.0);
        let x_des = m * (distance / normal.dot(&m));
        let x_cur = rotation * x_des + translation;
        if x_cur.z > 0.05 {
            desired.push(Vector2::new(m.x, m.y));
            current.push(Vector2::new(x_cur.x / x_cur.z, x_cur.y / x_cur.z));
        }
    }
    PlanarScene {
        rotation,
        translation,
        normal,
        distance,
        desired,
        current,
    }
}
