//! SE(3) rigid transforms and the exponential map used to integrate a velocity screw
//! (ViSP's vpExponentialMap::direct).

use nalgebra::{Matrix3, Matrix4, Vector3, Vector6};

use crate::error::{GeometryError, Result};
use crate::so3;

/// A rigid transform aMb: X_a = rotation * X_b + translation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    pub rotation: Matrix3<f64>,
    pub translation: Vector3<f64>,
}

impl Default for Pose {
    fn default() -> Self {
        Self::identity()
    }
}

impl Pose {
    pub fn identity() -> Self {
        Self {
            rotation: Matrix3::identity(),
            translation: Vector3::zeros(),
        }
    }

    pub fn new(rotation: Matrix3<f64>, translation: Vector3<f64>) -> Self {
        Self {
            rotation,
            translation,
        }
    }

    /// From a translation and a theta-u vector (ViSP's vpHomogeneousMatrix(t, thetau)).
    pub fn from_translation_theta_u(t: &Vector3<f64>, theta_u: &Vector3<f64>) -> Self {
        Self {
            rotation: so3::exp(theta_u),
            translation: *t,
        }
    }

    /// theta-u of the rotation.
    pub fn theta_u(&self) -> Vector3<f64> {
        so3::log(&self.rotation)
    }

    /// aMb * bMc = aMc.
    pub fn compose(&self, other: &Pose) -> Pose {
        Pose {
            rotation: self.rotation * other.rotation,
            translation: self.rotation * other.translation + self.translation,
        }
    }

    /// (aMb)^-1 = bMa.
    pub fn inverse(&self) -> Pose {
        let rt = self.rotation.transpose();
        Pose {
            rotation: rt,
            translation: -(rt * self.translation),
        }
    }

    /// X_a = R X_b + t.
    pub fn transform_point(&self, x: &Vector3<f64>) -> Vector3<f64> {
        self.rotation * x + self.translation
    }

    /// The 4x4 homogeneous matrix.
    pub fn to_homogeneous(&self) -> Matrix4<f64> {
        let mut m = Matrix4::identity();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(&self.rotation);
        m.fixed_view_mut::<3, 1>(0, 3).copy_from(&self.translation);
        m
    }

    /// True when every entry is finite.
    pub fn is_finite(&self) -> bool {
        self.rotation
            .iter()
            .chain(self.translation.iter())
            .all(|v| v.is_finite())
    }
}

/// The displacement c_k M c_{k+1} produced by applying the screw v = (vx, vy, vz, wx, wy, wz),
/// expressed in the current frame, for `dt` seconds (vpExponentialMap::direct):
/// R = exp(w dt), t = (sinc I + mcosc [u]x + msinc u u^T) v dt with u = w dt.
/// A simulated camera is then moved with cMo_{k+1} = exp_map_direct(v, dt)^-1 cMo_k.
pub fn exp_map_direct(v: &Vector6<f64>, dt: f64) -> Pose {
    let vl = Vector3::new(v[0], v[1], v[2]) * dt;
    let u = Vector3::new(v[3], v[4], v[5]) * dt;
    let theta = u.norm();
    let w = so3::skew(&u);
    let jac = Matrix3::identity() * so3::sinc(theta)
        + w * so3::mcosc(theta)
        + u * u.transpose() * so3::msinc(theta);
    Pose {
        rotation: so3::exp(&u),
        translation: jac * vl,
    }
}

/// Inverse of [`exp_map_direct`]: the screw v that, applied for `dt`, produces `m`
/// (vpExponentialMap::inverse), with theta-u = log R, theta in [0, pi].
/// The translation part inverts the SE(3) left Jacobian J = sinc I + mcosc [u]x + msinc u u^T
/// in closed form, J^-1 = I - [u]x / 2 + c(theta) [u]x^2 with
/// c = (1 - (theta/2) cot(theta/2)) / theta^2 (regular on [0, pi]; Taylor below 1e-2).
///
/// Errors: `dt` not finite and positive, or `m` not finite (`NotFinite`).
pub fn exp_map_inverse(m: &Pose, dt: f64) -> Result<Vector6<f64>> {
    if !dt.is_finite() || dt <= 0.0 || !m.is_finite() {
        return Err(GeometryError::NotFinite { index: 0 });
    }
    let u = so3::log(&m.rotation);
    let theta = u.norm();
    let w = so3::skew(&u);
    let c = if theta < 1e-2 {
        let t2 = theta * theta;
        1.0 / 12.0 + t2 / 720.0 + t2 * t2 / 30240.0
    } else {
        let half = 0.5 * theta;
        (1.0 - half * half.cos() / half.sin()) / (theta * theta)
    };
    let jac_inv = Matrix3::identity() - w * 0.5 + w * w * c;
    let vl = jac_inv * m.translation;
    Ok(Vector6::new(
        vl.x / dt,
        vl.y / dt,
        vl.z / dt,
        u.x / dt,
        u.y / dt,
        u.z / dt,
    ))
}
