//! Trajectory planners. A plan is built off the servo thread (it may allocate) and then
//! sampled allocation-free at every cycle.
//!
//! - [`mezouar`]: the closed-form collineation path of Mezouar-Chaumette (Sec. 3-5);
//! - [`relay`]: the piecewise path through N+1 relay images and their retrieval (Sec. 7);
//! - [`potential`]: potential-field planning with visibility and joint-limit constraints,
//!   interpolated by a cubic B-spline ([`bspline`]) (Sec. 8).
//!
//! Entry point for the simulator and the daemon: [`build_plan`] from a [`PlannerSpec`] (the
//! scenario's `planner` object) and a [`PlanContext`].

pub mod bspline;
pub mod collineation;
pub mod mezouar;
pub mod potential;
pub mod relay;
pub mod spec;

use nalgebra::Vector2;
use viservo_geometry::MAX_POINTS;

use crate::error::ControlError;

pub use spec::{
    ArmSpec, Criterion, GinfSource, PathForm, PlanContext, PlannerKind, PlannerSpec, PoseSpec,
    PotentialSpec,
};

/// One sample of a planned image trajectory at time t (normalised image coordinates).
#[derive(Debug, Clone, Copy)]
pub struct PlannedSample {
    /// Number of valid points in the arrays below.
    pub n: usize,
    /// s*(t): planned normalised coordinates of each point.
    pub s: [Vector2<f64>; MAX_POINTS],
    /// ds*/dt: their time derivatives (feed-forward term of Mezouar eq. 35).
    pub s_dot: [Vector2<f64>; MAX_POINTS],
    /// Planned depth of each point (Z*(t) = d-hat* rho*(t)), for the interaction matrix.
    pub depth: [f64; MAX_POINTS],
    /// True once t >= the plan's duration (the sample is then the goal, with s_dot = 0).
    pub finished: bool,
}

impl Default for PlannedSample {
    fn default() -> Self {
        Self {
            n: 0,
            s: [Vector2::zeros(); MAX_POINTS],
            s_dot: [Vector2::zeros(); MAX_POINTS],
            depth: [0.0; MAX_POINTS],
            finished: false,
        }
    }
}

/// A planned image trajectory, sampled allocation-free.
pub trait Plan: Send + Sync {
    /// Seconds from the start to the goal.
    fn duration(&self) -> f64;
    /// Writes the sample at time `t` (clamped to [0, duration]) into `out`.
    fn sample(&self, t: f64, out: &mut PlannedSample) -> Result<(), ControlError>;
}

/// Builds the plan a scenario's `planner` object asks for.
///
/// Errors name the offending field (`planner.duration`, `planner.criterion`, ...) or say why the
/// images do not allow the plan (homography, decomposition, a point behind the camera).
pub fn build_plan(spec: &PlannerSpec, ctx: &PlanContext) -> Result<Box<dyn Plan>, ControlError> {
    if !(spec.duration.is_finite() && spec.duration > 0.0) {
        return Err(ControlError::InvalidParameter {
            name: "planner.duration",
            reason: "must be finite and > 0",
        });
    }
    ctx.validate()?;
    let criterion = || {
        spec.criterion.ok_or(ControlError::InvalidParameter {
            name: "planner.criterion",
            reason: "required: \"energy\" or \"acceleration\"",
        })
    };
    match spec.kind {
        PlannerKind::Mezouar => Ok(Box::new(mezouar::build(
            ctx,
            criterion()?,
            spec.path,
            spec.ginf,
            spec.duration,
        )?)),
        PlannerKind::Potential => {
            let pspec = spec.potential.clone().unwrap_or_default();
            let criterion = spec.criterion.unwrap_or(Criterion::Acceleration);
            Ok(Box::new(potential::build(
                ctx,
                &pspec,
                criterion,
                spec.ginf,
                spec.duration,
            )?))
        }
        PlannerKind::Relay => {
            if spec.relays.is_empty() {
                return Err(ControlError::InvalidParameter {
                    name: "planner.relays",
                    reason: "a relay plan needs at least one relay pose",
                });
            }
            let poses = spec
                .relays
                .iter()
                .map(|p| p.to_pose("planner.relays"))
                .collect::<Result<Vec<_>, _>>()?;
            Ok(Box::new(relay::build(
                ctx,
                &poses,
                criterion()?,
                spec.path,
                spec.ginf,
                spec.duration,
            )?))
        }
    }
}
