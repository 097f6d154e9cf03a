//! The 2 1/2 D visual servoing law (Malis Sec. 3.3, eq. 54-63).
//!
//! Task e = (x - x*, y - y*, log(Z/Z*), theta-u(c*R_c)) for one control point P on the
//! reference plane (eq. 59; log(rho) - log(rho*) = log(Z/Z*)). Its interaction matrix is upper
//! triangular (eq. 61): d(p_e)/dt = (1/Z) L_v v + L_omega w, d(theta u)/dt = L_w w.
//! The law (eq. 63): w = -lambda theta-u, and v cancels the image motion that w causes:
//! v = Z-hat L_v^-1 (-lambda (p_e - p_e*) - L_omega w), Z-hat = d-hat* rho.
//! Expanded, v = -lambda Z-hat L_v^-1 (p_e - p_e*) + lambda Z-hat L_v^-1 L_omega theta-u: the
//! coupling term has a PLUS sign (geometry-pitfalls.md item 2; with d-hat* = d* the control
//! point then moves on a straight image line, which the tests check).

use nalgebra::{Vector2, Vector3, Vector6};
use viservo_geometry::{so3, Pose};

use super::{check_gain, check_screw};
use crate::error::ControlError;
use crate::interaction::{extended_lv_inverse, extended_lw};

/// Typed configuration of [`Law25d`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Law25dConfig {
    pub gain: f64,
    /// d-hat*, the estimated distance from the desired camera to the reference plane (metres).
    pub d_hat_star: f64,
}

/// The measured 2.5D features of one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Features25d {
    /// Current normalised coordinates (x, y) of the control point.
    pub point: Vector2<f64>,
    /// Desired normalised coordinates (x*, y*) of the control point.
    pub point_star: Vector2<f64>,
    /// log(Z/Z*) of the control point (Malis eq. 54: log rho - log rho*).
    pub log_depth_ratio: f64,
    /// rho = Z/d* of the control point (Malis eq. 38), for Z-hat = d-hat* rho.
    pub rho: f64,
    /// theta-u of c*R_c (the current frame seen from the desired one).
    pub theta_u: Vector3<f64>,
}

impl Features25d {
    /// Exact features from the true poses: `cmo` = cMo, `cdmo` = c*Mo, the control point in the
    /// object frame and d* (distance from the desired camera to the reference plane).
    pub fn from_poses(
        cmo: &Pose,
        cdmo: &Pose,
        control_point: &Vector3<f64>,
        d_star: f64,
    ) -> Result<Self, ControlError> {
        let x = cmo.transform_point(control_point);
        let xd = cdmo.transform_point(control_point);
        if !(x.iter().chain(xd.iter()).all(|v| v.is_finite()) && d_star.is_finite()) {
            return Err(ControlError::NotFinite { index: 0 });
        }
        if x.z <= 0.0 || xd.z <= 0.0 {
            return Err(ControlError::BehindCamera { index: 0 });
        }
        if d_star <= 0.0 {
            return Err(ControlError::InvalidParameter {
                name: "d_star",
                reason: "must be > 0",
            });
        }
        let cdrc = cdmo.rotation * cmo.rotation.transpose();
        Ok(Self {
            point: Vector2::new(x.x / x.z, x.y / x.z),
            point_star: Vector2::new(xd.x / xd.z, xd.y / xd.z),
            log_depth_ratio: (x.z / xd.z).ln(),
            rho: x.z / d_star,
            theta_u: so3::log(&cdrc),
        })
    }

    fn is_finite(&self) -> bool {
        self.point
            .iter()
            .chain(self.point_star.iter())
            .chain(self.theta_u.iter())
            .all(|v| v.is_finite())
            && self.log_depth_ratio.is_finite()
            && self.rho.is_finite()
    }
}

/// Output of one 2.5D step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Output25d {
    pub screw: Vector6<f64>,
    /// The task error e of eq. 59.
    pub error: Vector6<f64>,
    pub error_norm: f64,
}

/// The minimum number of points of the 2.5D law fed by a homography (three reference points
/// plus enough points for the estimator; 4 for a planar target).
pub const LAW25D_MIN_POINTS: usize = 4;

/// The 2.5D law (Malis eq. 63).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Law25d {
    cfg: Law25dConfig,
}

impl Law25d {
    pub fn new(cfg: Law25dConfig) -> Result<Self, ControlError> {
        check_gain(cfg.gain)?;
        if !cfg.d_hat_star.is_finite() || cfg.d_hat_star <= 0.0 {
            return Err(ControlError::InvalidParameter {
                name: "depth_estimate",
                reason: "d-hat* must be finite and > 0",
            });
        }
        Ok(Self { cfg })
    }

    pub fn config(&self) -> &Law25dConfig {
        &self.cfg
    }

    /// Malis eq. 63.
    pub fn compute(&self, f: &Features25d) -> Result<Output25d, ControlError> {
        if !f.is_finite() {
            return Err(ControlError::NotFinite { index: 0 });
        }
        if f.rho <= 0.0 {
            return Err(ControlError::BehindCamera { index: 0 });
        }
        let lambda = self.cfg.gain;
        let (x, y) = (f.point.x, f.point.y);
        let ep = Vector3::new(x - f.point_star.x, y - f.point_star.y, f.log_depth_ratio);
        let w = f.theta_u * -lambda; // Malis eq. 63, bottom row
        let z_hat = self.cfg.d_hat_star * f.rho;
        // Malis eq. 63, top row, written as the cancellation of the image motion due to w.
        let v = extended_lv_inverse(x, y) * (ep * -lambda - extended_lw(x, y) * w) * z_hat;
        let screw = Vector6::new(v.x, v.y, v.z, w.x, w.y, w.z);
        check_screw(&screw)?;
        let error = Vector6::new(ep.x, ep.y, ep.z, f.theta_u.x, f.theta_u.y, f.theta_u.z);
        Ok(Output25d {
            screw,
            error,
            error_norm: error.norm(),
        })
    }
}
