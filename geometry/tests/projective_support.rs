//! Seeded synthetic stereo rigs with Euclidean ground truth, shared by the projective tests
//! (included with `#[path]`; compiled alone it holds no tests).
#![allow(dead_code)]

use nalgebra::{Matrix3, Matrix3x4, Matrix4, Vector2, Vector3, Vector4};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use viservo_geometry::fundamental::eight_point;
use viservo_geometry::projective::{estimate_homography4, CameraPair};
use viservo_geometry::{so3, Pose};

/// A stereo rig: left camera frame = rig frame; X_right = right_from_left X_left.
pub struct Rig {
    pub k_left: Matrix3<f64>,
    pub k_right: Matrix3<f64>,
    pub right_from_left: Pose,
}

impl Rig {
    pub fn standard() -> Self {
        Self {
            k_left: Matrix3::new(800.0, 0.0, 320.0, 0.0, 790.0, 240.0, 0.0, 0.0, 1.0),
            k_right: Matrix3::new(760.0, 1.5, 330.0, 0.0, 770.0, 250.0, 0.0, 0.0, 1.0),
            // 20 cm baseline, right camera toed in by 5 degrees.
            right_from_left: Pose::new(
                so3::exp(&Vector3::new(0.01, -0.087, 0.02)),
                Vector3::new(-0.2, 0.005, 0.01),
            ),
        }
    }

    pub fn p_left(&self) -> Matrix3x4<f64> {
        let mut p = Matrix3x4::zeros();
        p.fixed_view_mut::<3, 3>(0, 0).copy_from(&self.k_left);
        p
    }

    pub fn p_right(&self) -> Matrix3x4<f64> {
        let h = self.right_from_left.to_homogeneous();
        self.k_right * h.fixed_view::<3, 4>(0, 0)
    }

    /// The true F: x_r^T F x_l = 0.
    pub fn true_f(&self) -> Matrix3<f64> {
        let (r, t) = (
            self.right_from_left.rotation,
            self.right_from_left.translation,
        );
        self.k_right.try_inverse().unwrap().transpose()
            * so3::skew(&t)
            * r
            * self.k_left.try_inverse().unwrap()
    }

    pub fn project(&self, x: &Vector3<f64>) -> (Vector2<f64>, Vector2<f64>) {
        let h = Vector4::new(x.x, x.y, x.z, 1.0);
        let (l, r) = (self.p_left() * h, self.p_right() * h);
        (l.xy() / l.z, r.xy() / r.z)
    }
}

/// `n` random points in the left camera frame, in a box 0.4 m wide at 0.8..1.4 m depth.
pub fn random_points(rng: &mut ChaCha8Rng, n: usize) -> Vec<Vector3<f64>> {
    (0..n)
        .map(|_| {
            Vector3::new(
                rng.gen_range(-0.2..0.2),
                rng.gen_range(-0.2..0.2),
                rng.gen_range(0.8..1.4),
            )
        })
        .collect()
}

pub fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

pub fn homogeneous(x: &Vector3<f64>) -> Vector4<f64> {
    Vector4::new(x.x, x.y, x.z, 1.0)
}

/// A scene observed by the rig and its projective reconstruction, with the Euclideanising
/// homography X ~ S_E M recovered from ground truth.
pub struct Scene {
    pub rig: Rig,
    pub pair: CameraPair,
    pub f: Matrix3<f64>,
    pub points: Vec<Vector3<f64>>,
    pub recon: Vec<Vector4<f64>>,
    pub s_e: Matrix4<f64>,
}

impl Scene {
    pub fn new(seed: u64, n: usize) -> Self {
        let rig = Rig::standard();
        let mut r = rng(seed);
        let points = random_points(&mut r, n);
        let (l, rt): (Vec<_>, Vec<_>) = points.iter().map(|x| rig.project(x)).unzip();
        let f = eight_point(&l, &rt).unwrap();
        let pair = CameraPair::from_fundamental(&f).unwrap();
        let recon: Vec<_> = l
            .iter()
            .zip(&rt)
            .map(|(a, b)| pair.triangulate(a, b).unwrap())
            .collect();
        let xs: Vec<_> = points.iter().map(homogeneous).collect();
        let s_e = estimate_homography4(&recon, &xs).unwrap();
        Self {
            rig,
            pair,
            f,
            points,
            recon,
            s_e,
        }
    }

    /// Reconstructs points given in the left camera frame in this scene's projective frame.
    pub fn reconstruct(
        &self,
        points: &[Vector3<f64>],
        noise_px: f64,
        seed: u64,
    ) -> Vec<Vector4<f64>> {
        let mut r = rng(seed);
        let normal = Normal::new(0.0, noise_px.max(1e-300)).unwrap();
        let mut noise = || {
            if noise_px > 0.0 {
                normal.sample(&mut r)
            } else {
                0.0
            }
        };
        points
            .iter()
            .map(|x| {
                let (l, rt) = self.rig.project(x);
                let l = l + Vector2::new(noise(), noise());
                let rt = rt + Vector2::new(noise(), noise());
                self.pair.triangulate(&l, &rt).unwrap()
            })
            .collect()
    }

    /// Euclidean point of a projective one.
    pub fn euclidean(&self, m: &Vector4<f64>) -> Vector3<f64> {
        let x = self.s_e * m;
        x.xyz() / x.w
    }

    /// The projective plane at infinity: Pi^T X = 0 with Pi = (0,0,0,1) => (S_E^T Pi)^T M = 0.
    pub fn true_plane_at_infinity(&self) -> Vector4<f64> {
        (self.s_e.transpose() * Vector4::new(0.0, 0.0, 0.0, 1.0)).normalize()
    }

    /// The projective form S_E^-1 T S_E of a Euclidean scene motion T (eq. 6), |det| = 1.
    pub fn projective_motion(&self, motion: &Pose) -> Matrix4<f64> {
        let h = self.s_e.try_inverse().unwrap() * motion.to_homogeneous() * self.s_e;
        h / h.determinant().powf(0.25)
    }
}

/// |cos| of the angle between two vectors (1 when parallel, any sign or scale).
pub fn parallelism<const D: usize>(
    a: &nalgebra::SVector<f64, D>,
    b: &nalgebra::SVector<f64, D>,
) -> f64 {
    a.dot(b).abs() / (a.norm() * b.norm())
}

/// Frobenius distance between two matrices after matching scale and sign.
pub fn matrix_distance_up_to_scale(a: &Matrix4<f64>, b: &Matrix4<f64>) -> f64 {
    let (a, b) = (a / a.norm(), b / b.norm());
    (a - b).norm().min((a + b).norm())
}
