//! Control laws: each a type with typed configuration and an allocation-free `compute`.
//! Screws are (vx, vy, vz, wx, wy, wz) in the current camera frame (ViSP's convention).

pub mod ibvs;
pub mod law25d;
pub mod pbvs;
pub mod saturation;
pub mod tracking;

use nalgebra::Vector6;

use crate::error::ControlError;

/// What a law returns every step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LawOutput {
    /// The commanded screw (before any saturation).
    pub screw: Vector6<f64>,
    /// ||e||, the norm of the task error the law regulates.
    pub error_norm: f64,
}

/// Checks that a gain is finite and positive.
pub(crate) fn check_gain(gain: f64) -> Result<(), ControlError> {
    if !gain.is_finite() || gain <= 0.0 {
        return Err(ControlError::InvalidParameter {
            name: "gain",
            reason: "must be finite and > 0",
        });
    }
    Ok(())
}

/// Checks that every component of a screw is finite (a law never returns NaN).
pub(crate) fn check_screw(v: &Vector6<f64>) -> Result<(), ControlError> {
    if v.iter().all(|c| c.is_finite()) {
        Ok(())
    } else {
        Err(ControlError::Singular {
            reason: "the control law produced a non-finite screw",
        })
    }
}
