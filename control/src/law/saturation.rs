//! Velocity saturation that scales the whole screw (ViSP's vpRobot::saturateVelocities).
//!
//! Scaling the whole screw, rather than clipping components, keeps its direction: the camera
//! still moves along the path the law asked for, only slower.

use nalgebra::Vector6;

use crate::error::ControlError;

/// Per-component limits: |vx|, |vy|, |vz| <= `linear` (m/s), |wx|, |wy|, |wz| <= `angular` (rad/s).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Saturation {
    linear: f64,
    angular: f64,
}

impl Saturation {
    /// Both limits must be finite and > 0.
    pub fn new(linear: f64, angular: f64) -> Result<Self, ControlError> {
        if !linear.is_finite() || linear <= 0.0 {
            return Err(ControlError::InvalidParameter {
                name: "saturation.linear",
                reason: "must be finite and > 0",
            });
        }
        if !angular.is_finite() || angular <= 0.0 {
            return Err(ControlError::InvalidParameter {
                name: "saturation.angular",
                reason: "must be finite and > 0",
            });
        }
        Ok(Self { linear, angular })
    }

    pub fn linear(&self) -> f64 {
        self.linear
    }

    pub fn angular(&self) -> f64 {
        self.angular
    }

    /// The scale in (0, 1] that brings every component within its limit: like ViSP,
    /// min over i of v_max_i / |v_i| for the components above their limit, else 1.
    pub fn scale(&self, v: &Vector6<f64>) -> f64 {
        let mut scale: f64 = 1.0;
        for (i, c) in v.iter().enumerate() {
            let limit = if i < 3 { self.linear } else { self.angular };
            let a = c.abs();
            if a > limit {
                scale = scale.min(limit / a);
            }
        }
        scale
    }

    /// The saturated screw: `v * scale(v)`.
    pub fn apply(&self, v: &Vector6<f64>) -> Vector6<f64> {
        v * self.scale(v)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scales_whole_screw_and_keeps_direction() {
        let s = Saturation::new(0.1, 0.5).unwrap();
        let v = Vector6::new(0.4, -0.05, 0.0, 0.2, 0.0, -1.0);
        let out = s.apply(&v);
        // Linear limit: 0.1/0.4 = 0.25; angular: 0.5/1.0 = 0.5; the smaller wins.
        assert!((out - v * 0.25).norm() < 1e-15);
        assert!(out.iter().take(3).all(|c| c.abs() <= 0.1 + 1e-15));
        assert!(out.iter().skip(3).all(|c| c.abs() <= 0.5 + 1e-15));
    }

    #[test]
    fn leaves_small_screws_alone() {
        let s = Saturation::new(1.0, 1.0).unwrap();
        let v = Vector6::new(0.4, -0.05, 0.0, 0.2, 0.0, -0.9);
        assert_eq!(s.apply(&v), v);
    }

    #[test]
    fn rejects_bad_limits() {
        assert!(Saturation::new(0.0, 1.0).is_err());
        assert!(Saturation::new(1.0, f64::NAN).is_err());
        assert!(Saturation::new(-1.0, 1.0).is_err());
    }
}
