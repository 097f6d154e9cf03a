//! Image-based tracking of stereo set-points: one IBVS law on the stacked features of both
//! cameras of an eye-in-hand rig, with the screw expressed in the end-effector frame.

use nalgebra::{Matrix3, Matrix3x4, Matrix6, Vector2, Vector3, Vector6};
use viservo_geometry::projective::CameraPair;
use viservo_geometry::{so3, Pose, MAX_POINTS};

use crate::error::ControlError;
use crate::interaction::{point_interaction, NormalEquations6};

/// cVe: maps an end-effector screw (expressed in e) to the screw of a camera fixed on it,
/// expressed in the camera frame, for the camera pose eMc = (R, t):
/// w_c = R^T w_e, v_c = R^T (v_e + w_e x t) = R^T v_e - R^T [t]x w_e.
pub fn camera_twist_from_effector(e_m_c: &Pose) -> Matrix6<f64> {
    let rt = e_m_c.rotation.transpose();
    let mut m = Matrix6::zeros();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(&rt);
    m.fixed_view_mut::<3, 3>(0, 3)
        .copy_from(&(-rt * so3::skew(&e_m_c.translation)));
    m.fixed_view_mut::<3, 3>(3, 3).copy_from(&rt);
    m
}

/// Configuration of the stacked law.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StereoIbvsConfig {
    /// lambda > 0.
    pub gain: f64,
    /// Add the set-point velocity L^+ ds*/dt (tracking of a moving set-point).
    pub feedforward: bool,
    /// The believed camera mounts: cVe of the left and the right camera.
    pub left_twist: Matrix6<f64>,
    pub right_twist: Matrix6<f64>,
}

/// Features of one camera for one step (normalised image coordinates of the believed camera).
#[derive(Debug, Clone, Copy)]
pub struct CameraFeatures<'a> {
    pub current: &'a [Vector2<f64>],
    pub desired: &'a [Vector2<f64>],
    pub desired_dot: &'a [Vector2<f64>],
    /// Depth of each current point in this camera (metres, > 0).
    pub depth: &'a [f64],
}

/// The end-effector screw (v, w) of the stacked law and ||e||:
/// v_e = L^+ (-lambda e + feed-forward ds*/dt), L = [L_l cVe_l; L_r cVe_r], e = s - s*,
/// L_i the point interaction matrices (Malis eq. 47) at the current features and depths.
/// Allocation-free; L^+ through the 6x6 normal equations.
pub fn stereo_ibvs(
    config: &StereoIbvsConfig,
    left: &CameraFeatures,
    right: &CameraFeatures,
) -> Result<(Vector6<f64>, f64), ControlError> {
    if !(config.gain.is_finite() && config.gain > 0.0) {
        return Err(ControlError::InvalidParameter {
            name: "tracking.gain",
            reason: "must be > 0",
        });
    }
    let mut normal = NormalEquations6::new();
    let mut err2 = 0.0;
    let mut index = 0;
    for (cam, twist) in [(left, &config.left_twist), (right, &config.right_twist)] {
        let n = cam.current.len();
        if cam.desired.len() != n || cam.desired_dot.len() != n || cam.depth.len() != n {
            return Err(ControlError::InvalidParameter {
                name: "features",
                reason: "current, desired, their derivatives and depths differ in length",
            });
        }
        for i in 0..n {
            let (s, sd, z) = (cam.current[i], cam.desired[i], cam.depth[i]);
            if !(s
                .iter()
                .chain(sd.iter())
                .chain(cam.desired_dot[i].iter())
                .all(|v| v.is_finite()))
                || !z.is_finite()
            {
                return Err(ControlError::NotFinite { index });
            }
            if z <= 0.0 {
                return Err(ControlError::BehindCamera { index });
            }
            let l = point_interaction(s.x, s.y, z) * twist;
            let e = s - sd;
            err2 += e.norm_squared();
            let ff = if config.feedforward {
                cam.desired_dot[i]
            } else {
                Vector2::zeros()
            };
            normal.push(&l, &(ff - e * config.gain));
            index += 1;
        }
    }
    if normal.rows() < 6 {
        return Err(ControlError::TooFewFeatures {
            needed: 3,
            got: normal.rows() / 2,
        });
    }
    Ok((normal.solve()?, err2.sqrt()))
}

/// Euclidean triangulation with the believed calibration, for the depths of the interaction
/// matrices (notes/ruf-horaud.md: rough per-point depths work where one constant depth can be
/// unstable). `right_from_left` is crMcl from the believed mounts.
#[derive(Debug, Clone, Copy)]
pub struct DepthTriangulator {
    pair: CameraPair,
    right_from_left: Pose,
}

impl DepthTriangulator {
    pub fn new(left_mount: &Pose, right_mount: &Pose) -> Self {
        let right_from_left = right_mount.inverse().compose(left_mount);
        let mut left = Matrix3x4::zeros();
        left.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&Matrix3::identity());
        let mut right = Matrix3x4::zeros();
        right
            .fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&right_from_left.rotation);
        right.set_column(3, &right_from_left.translation);
        Self {
            pair: CameraPair { left, right },
            right_from_left,
        }
    }

    /// Euclidean point in the left camera frame (None when at infinity or not finite).
    pub fn point(&self, left: &Vector2<f64>, right: &Vector2<f64>) -> Option<Vector3<f64>> {
        let m = self.pair.triangulate(left, right).ok()?;
        if m.w.abs() <= 1e-12 * m.norm() {
            return None;
        }
        Some(m.xyz() / m.w)
    }

    /// Depths of each point in the left and the right camera; a point whose triangulated depth
    /// is not positive (noise on a far point) gets `fallback` in both.
    pub fn depths(
        &self,
        left: &[Vector2<f64>],
        right: &[Vector2<f64>],
        fallback: f64,
        left_depth: &mut [f64; MAX_POINTS],
        right_depth: &mut [f64; MAX_POINTS],
    ) {
        for i in 0..left.len().min(right.len()).min(MAX_POINTS) {
            let (zl, zr) = match self.point(&left[i], &right[i]) {
                Some(x) => (x.z, self.right_from_left.transform_point(&x).z),
                None => (f64::NAN, f64::NAN),
            };
            let valid = zl.is_finite() && zr.is_finite() && zl > 0.0 && zr > 0.0;
            left_depth[i] = if valid { zl } else { fallback };
            right_depth[i] = if valid { zr } else { fallback };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use viservo_geometry::se3::exp_map_direct;

    #[test]
    fn camera_twist_matches_the_motion_of_a_mounted_camera() {
        // Move the effector by a small screw; the camera's own displacement must be
        // exp(cVe v dt) to first order.
        let mount = Pose::from_translation_theta_u(
            &Vector3::new(0.1, -0.05, 0.02),
            &Vector3::new(0.2, 0.4, -0.1),
        );
        let v = Vector6::new(0.1, -0.2, 0.05, 0.3, -0.1, 0.2);
        let dt = 1e-6;
        let e_motion = exp_map_direct(&v, dt);
        let c_motion = mount.inverse().compose(&e_motion).compose(&mount);
        let vc = camera_twist_from_effector(&mount) * v;
        let expected = exp_map_direct(&vc, dt);
        assert!((c_motion.translation - expected.translation).norm() < 1e-12);
        assert!((c_motion.rotation - expected.rotation).norm() < 1e-12);
    }

    #[test]
    fn depth_triangulator_recovers_depths_in_both_cameras() {
        let left = Pose::identity();
        let right = Pose::from_translation_theta_u(
            &Vector3::new(0.2, 0.0, 0.0),
            &Vector3::new(0.0, -0.05, 0.0),
        );
        let tri = DepthTriangulator::new(&left, &right);
        let x = Vector3::new(0.05, -0.03, 1.2);
        let xr = right.inverse().transform_point(&x);
        let (l, r) = (
            [Vector2::new(x.x / x.z, x.y / x.z)],
            [Vector2::new(xr.x / xr.z, xr.y / xr.z)],
        );
        let (mut zl, mut zr) = ([0.0; MAX_POINTS], [0.0; MAX_POINTS]);
        tri.depths(&l, &r, 1.0, &mut zl, &mut zr);
        assert!((zl[0] - x.z).abs() < 1e-9 && (zr[0] - xr.z).abs() < 1e-9);
    }

    #[test]
    fn stacked_law_rejects_bad_features() {
        let cfg = StereoIbvsConfig {
            gain: 1.0,
            feedforward: false,
            left_twist: Matrix6::identity(),
            right_twist: Matrix6::identity(),
        };
        let s = [Vector2::new(0.1, 0.0), Vector2::new(0.0, 0.1)];
        let z = [1.0, -1.0];
        let cam = CameraFeatures {
            current: &s,
            desired: &s,
            desired_dot: &s,
            depth: &z,
        };
        assert_eq!(
            stereo_ibvs(&cfg, &cam, &cam),
            Err(ControlError::BehindCamera { index: 1 })
        );
        let bad = CameraFeatures {
            current: &s[..1],
            desired: &s,
            desired_dot: &s,
            depth: &z,
        };
        assert!(stereo_ibvs(&cfg, &bad, &cam).is_err());
    }
}
