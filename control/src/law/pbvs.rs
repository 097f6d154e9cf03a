//! Position-based visual servoing (Malis Sec. 3.1) with s = (c*t_c, theta-u(c*R_c)):
//! v = -lambda R^T c*t_c, w = -lambda theta-u, R = c*R_c. The optical centre then moves on the
//! straight line to its goal (d(c*t_c)/dt = c*R_c v = -lambda c*t_c) and the rotation follows
//! the geodesic.

use nalgebra::{Vector3, Vector6};
use viservo_geometry::Pose;

use super::{check_gain, check_screw, LawOutput};
use crate::error::ControlError;

/// Typed configuration of [`Pbvs`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PbvsConfig {
    pub gain: f64,
}

/// The 3D law on the current camera pose seen from the desired one.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pbvs {
    cfg: PbvsConfig,
}

impl Pbvs {
    pub fn new(cfg: PbvsConfig) -> Result<Self, ControlError> {
        check_gain(cfg.gain)?;
        Ok(Self { cfg })
    }

    /// `cdmc` = c*M_c, the current camera frame expressed in the desired one.
    pub fn compute(&self, cdmc: &Pose) -> Result<LawOutput, ControlError> {
        if !cdmc.is_finite() {
            return Err(ControlError::NotFinite { index: 0 });
        }
        let t = cdmc.translation;
        let tu = cdmc.theta_u();
        let v: Vector3<f64> = cdmc.rotation.transpose() * t * -self.cfg.gain;
        let w: Vector3<f64> = tu * -self.cfg.gain;
        let screw = Vector6::new(v.x, v.y, v.z, w.x, w.y, w.z);
        check_screw(&screw)?;
        Ok(LawOutput {
            screw,
            error_norm: (t.norm_squared() + tu.norm_squared()).sqrt(),
        })
    }
}
