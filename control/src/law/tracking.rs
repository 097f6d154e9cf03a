//! Image-based tracking of a planned trajectory with feed-forward (Mezouar eq. 30-35):
//! e = L-hat^+ (s - s*(t)), T = -lambda e + L-hat^+ ds*/dt, with L-hat = L(s*(t), Z-hat*(t))
//! the interaction matrix at the PLANNED features and the planned depths
//! Z-hat*(t) = d-hat* rho*(t) (Sec. 5: condition (32) then holds along the whole plan, not only
//! near the goal). For a motionless target the feed-forward term is -de/dt estimated by
//! -L-hat^+ ds*/dt (the line before eq. 35).

use nalgebra::{Vector2, Vector6};

use super::{check_gain, check_screw, LawOutput};
use crate::error::ControlError;
use crate::interaction::{point_interaction, NormalEquations6};
use crate::planner::PlannedSample;

/// Typed configuration of [`Tracking`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackingConfig {
    /// lambda of eq. 31.
    pub gain: f64,
    /// Whether to add the feed-forward term L-hat^+ ds*/dt of eq. 35 (true in the paper).
    pub feedforward: bool,
}

/// The tracking law of Mezouar eq. 35 on normalised image coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tracking {
    cfg: TrackingConfig,
}

/// The minimum number of tracked points (6 rows for 6 dof).
pub const TRACKING_MIN_POINTS: usize = 3;

impl Tracking {
    pub fn new(cfg: TrackingConfig) -> Result<Self, ControlError> {
        check_gain(cfg.gain)?;
        Ok(Self { cfg })
    }

    pub fn config(&self) -> &TrackingConfig {
        &self.cfg
    }

    /// T = L-hat^+ (-lambda (s - s*(t)) + ds*/dt) (eq. 35, both terms through one
    /// least-squares solve), with L-hat stacked from `point_interaction(s*_i, Z*_i)` (eq. 33).
    /// `current[i]` is the measured normalised point matching `planned.s[i]`.
    /// `error_norm` is ||s - s*(t)|| (normalised units). No allocation.
    pub fn compute(
        &self,
        current: &[Vector2<f64>],
        planned: &PlannedSample,
    ) -> Result<LawOutput, ControlError> {
        let n = planned.n;
        if current.len() != n {
            return Err(ControlError::TooFewFeatures {
                needed: n,
                got: current.len(),
            });
        }
        if n < TRACKING_MIN_POINTS {
            return Err(ControlError::TooFewFeatures {
                needed: TRACKING_MIN_POINTS,
                got: n,
            });
        }
        let mut normal = NormalEquations6::new();
        let mut err2 = 0.0;
        for (i, &s) in current.iter().enumerate() {
            let (sd, sd_dot, z) = (planned.s[i], planned.s_dot[i], planned.depth[i]);
            let finite = [s.x, s.y, sd.x, sd.y, sd_dot.x, sd_dot.y, z];
            if !finite.iter().all(|v| v.is_finite()) {
                return Err(ControlError::NotFinite { index: i });
            }
            if z <= 0.0 {
                return Err(ControlError::BehindCamera { index: i });
            }
            let e = s - sd;
            err2 += e.norm_squared();
            let ff = if self.cfg.feedforward {
                sd_dot
            } else {
                Vector2::zeros()
            };
            let rhs = ff - e * self.cfg.gain;
            normal.push(&point_interaction(sd.x, sd.y, z), &rhs);
        }
        let screw: Vector6<f64> = normal.solve()?;
        check_screw(&screw)?;
        Ok(LawOutput {
            screw,
            error_norm: err2.sqrt(),
        })
    }
}
