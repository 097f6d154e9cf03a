//! Image-based visual servoing (Malis Sec. 3.2, eq. 46-49): e = s - s*, T = -lambda L^+ e,
//! with the interaction matrix at the current, the desired or the mean features.

use nalgebra::{Vector2, Vector6};
use viservo_geometry::MAX_POINTS;

use super::{check_gain, check_screw, LawOutput};
use crate::error::ControlError;
use crate::interaction::{point_interaction, NormalEquations6};

/// Where the interaction matrix is evaluated (the choice of C in Malis eq. 48).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InteractionAt {
    /// L(s, Z): the current features and depths.
    Current,
    /// L(s*, Z*): constant, at the desired features.
    Desired,
    /// 0.5 (L(s, Z) + L(s*, Z*)).
    Mean,
}

/// Where the depths of the interaction matrix come from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum IbvsDepth {
    /// One constant estimate Z for every point, current and desired.
    Constant(f64),
    /// Depths supplied per point (desired ones at construction, current ones at each step).
    PerPoint,
}

/// Typed configuration of [`Ibvs`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IbvsConfig {
    pub gain: f64,
    pub interaction: InteractionAt,
    pub depth: IbvsDepth,
}

/// The classical 2D law on normalised point coordinates. Needs at least 3 points
/// (6 rows for 6 dof; 4 are advised to avoid the 3-point ambiguities).
#[derive(Debug, Clone)]
pub struct Ibvs {
    cfg: IbvsConfig,
    n: usize,
    desired: [Vector2<f64>; MAX_POINTS],
    desired_depth: [f64; MAX_POINTS],
}

/// The minimum number of points of [`Ibvs`].
pub const IBVS_MIN_POINTS: usize = 3;

impl Ibvs {
    /// `desired` are s* (normalised); `desired_depth` (Z* of each point) is required when the
    /// depth is `PerPoint` and the matrix uses the desired features.
    pub fn new(
        cfg: IbvsConfig,
        desired: &[Vector2<f64>],
        desired_depth: Option<&[f64]>,
    ) -> Result<Self, ControlError> {
        check_gain(cfg.gain)?;
        if let IbvsDepth::Constant(z) = cfg.depth {
            if !z.is_finite() || z <= 0.0 {
                return Err(ControlError::InvalidParameter {
                    name: "depth_estimate",
                    reason: "must be finite and > 0",
                });
            }
        }
        let n = desired.len();
        if n < IBVS_MIN_POINTS {
            return Err(ControlError::TooFewFeatures {
                needed: IBVS_MIN_POINTS,
                got: n,
            });
        }
        if n > MAX_POINTS {
            return Err(ControlError::InvalidParameter {
                name: "desired",
                reason: "more points than MAX_POINTS",
            });
        }
        let mut law = Self {
            cfg,
            n,
            desired: [Vector2::zeros(); MAX_POINTS],
            desired_depth: [0.0; MAX_POINTS],
        };
        for (i, d) in desired.iter().enumerate() {
            if !(d.x.is_finite() && d.y.is_finite()) {
                return Err(ControlError::NotFinite { index: i });
            }
            law.desired[i] = *d;
        }
        let needs_desired = cfg.interaction != InteractionAt::Current;
        match (cfg.depth, desired_depth) {
            (IbvsDepth::Constant(z), _) => law.desired_depth[..n].fill(z),
            (IbvsDepth::PerPoint, Some(zs)) => {
                if zs.len() != n {
                    return Err(ControlError::InvalidParameter {
                        name: "desired_depth",
                        reason: "one depth per desired point is required",
                    });
                }
                for (i, z) in zs.iter().enumerate() {
                    check_depth(i, *z)?;
                    law.desired_depth[i] = *z;
                }
            }
            (IbvsDepth::PerPoint, None) if needs_desired => {
                return Err(ControlError::InvalidParameter {
                    name: "desired_depth",
                    reason: "per-point depths at the desired pose are required",
                })
            }
            (IbvsDepth::PerPoint, None) => {}
        }
        Ok(law)
    }

    pub fn config(&self) -> &IbvsConfig {
        &self.cfg
    }

    /// The desired features s*.
    pub fn desired(&self) -> &[Vector2<f64>] {
        &self.desired[..self.n]
    }

    /// T = -lambda L^+ (s - s*) (Malis eq. 49 with C = L^+). `current_depth` (Z of each point)
    /// is required with `PerPoint` depths when the matrix uses the current features.
    pub fn compute(
        &self,
        current: &[Vector2<f64>],
        current_depth: Option<&[f64]>,
    ) -> Result<LawOutput, ControlError> {
        if current.len() != self.n {
            return Err(ControlError::TooFewFeatures {
                needed: self.n,
                got: current.len(),
            });
        }
        let uses_current = self.cfg.interaction != InteractionAt::Desired;
        if uses_current && self.cfg.depth == IbvsDepth::PerPoint {
            match current_depth {
                Some(z) if z.len() == self.n => {}
                _ => {
                    return Err(ControlError::InvalidParameter {
                        name: "current_depth",
                        reason: "one depth per current point is required",
                    })
                }
            }
        }
        let mut normal = NormalEquations6::new();
        let mut err2 = 0.0;
        for i in 0..self.n {
            let s = current[i];
            if !(s.x.is_finite() && s.y.is_finite()) {
                return Err(ControlError::NotFinite { index: i });
            }
            let sd = self.desired[i];
            let e = s - sd;
            err2 += e.norm_squared();
            let z = match (self.cfg.depth, current_depth) {
                (IbvsDepth::Constant(z), _) => z,
                (IbvsDepth::PerPoint, Some(zs)) => zs[i],
                (IbvsDepth::PerPoint, None) => 0.0, // not used: only the desired matrix is
            };
            if uses_current {
                check_depth(i, z)?;
            }
            let l = match self.cfg.interaction {
                InteractionAt::Current => point_interaction(s.x, s.y, z),
                InteractionAt::Desired => point_interaction(sd.x, sd.y, self.desired_depth[i]),
                InteractionAt::Mean => {
                    (point_interaction(s.x, s.y, z)
                        + point_interaction(sd.x, sd.y, self.desired_depth[i]))
                        * 0.5
                }
            };
            normal.push(&l, &e);
        }
        let screw: Vector6<f64> = normal.solve()? * -self.cfg.gain;
        check_screw(&screw)?;
        Ok(LawOutput {
            screw,
            error_norm: err2.sqrt(),
        })
    }
}

fn check_depth(index: usize, z: f64) -> Result<(), ControlError> {
    if !z.is_finite() {
        return Err(ControlError::NotFinite { index });
    }
    if z <= 0.0 {
        return Err(ControlError::BehindCamera { index });
    }
    Ok(())
}
