//! Trajectory planners. A plan is built off the servo thread (it may allocate) and then
//! sampled allocation-free at every cycle.
//!
//! - [`mezouar`]: the closed-form collineation path of Mezouar-Chaumette (Sec. 3-5);
//! - [`relay`]: the piecewise path through N+1 relay images and their retrieval (Sec. 7);
//! - [`potential`]: potential-field planning with visibility and joint-limit constraints,
//!   interpolated by a cubic B-spline ([`bspline`]) (Sec. 8);
//! - [`selfcalib`]: the focal lengths of K-hat from the two images, for `ginf: "selfcalibrated"`.
//!
//! Entry points: [`build_plan`] (the simulator) from a [`PlannerSpec`] (the scenario's
//! `planner` object) and a [`PlanContext`]; [`build_plan_from_images`] (the daemon) from a
//! context made of images only ([`PlanContext::from_images`]) and relay images.

pub mod bspline;
pub mod collineation;
pub mod mezouar;
pub mod potential;
pub mod relay;
pub mod selfcalib;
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

/// Builds a plan from images alone, as a servo daemon has them: the initial and desired images,
/// K-hat, d-hat* and, for `relay`, the relay images (pixels in the desired image's point
/// order). This is the setting of Mezouar-Chaumette: the plan is defined from the images,
/// G_inf (estimated from their homography) and d-hat*. `ctx` comes from
/// [`PlanContext::from_images`]; `ginf: "true"` and relay poses (which need the true poses and
/// the target model) are refused by name.
pub fn build_plan_from_images(
    spec: &PlannerSpec,
    ctx: &PlanContext,
    relay_images: &[Vec<Vector2<f64>>],
) -> Result<Box<dyn Plan>, ControlError> {
    if spec.ginf == GinfSource::True {
        return Err(ControlError::InvalidParameter {
            name: "planner.ginf",
            reason: "\"true\" needs the true poses; from images only G_inf is \"estimated\"",
        });
    }
    if !spec.relays.is_empty() {
        return Err(ControlError::InvalidParameter {
            name: "planner.relays",
            reason: "relay poses need the target model; give relay images instead",
        });
    }
    match spec.kind {
        PlannerKind::Relay => {
            if relay_images.is_empty() {
                return Err(ControlError::InvalidParameter {
                    name: "planner.relays",
                    reason: "a relay plan needs at least one relay image",
                });
            }
            if !(spec.duration.is_finite() && spec.duration > 0.0) {
                return Err(ControlError::InvalidParameter {
                    name: "planner.duration",
                    reason: "must be finite and > 0",
                });
            }
            ctx.validate()?;
            let criterion = spec.criterion.ok_or(ControlError::InvalidParameter {
                name: "planner.criterion",
                reason: "required: \"energy\" or \"acceleration\"",
            })?;
            Ok(Box::new(relay::build_from_images(
                ctx,
                relay_images,
                criterion,
                spec.path,
                spec.duration,
            )?))
        }
        _ if !relay_images.is_empty() => Err(ControlError::InvalidParameter {
            name: "planner.relays",
            reason: "relay images are only used by the relay planner",
        }),
        _ => build_plan(spec, ctx),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;
    use viservo_geometry::{CameraIntrinsics, Pose};

    fn camera() -> CameraIntrinsics {
        CameraIntrinsics::new(350.0, 350.0, 320.0, 240.0, 0.0).unwrap()
    }

    fn target(z: f64) -> Vec<Vector3<f64>> {
        let xy = [
            [-0.1, -0.1],
            [0.1, -0.1],
            [0.1, 0.1],
            [-0.1, 0.1],
            [0.0, -0.06],
            [0.06, 0.0],
            [-0.04, -0.03],
            [0.05, 0.04],
        ];
        // Every other point off the plane by `z` (0: a planar target).
        xy.iter()
            .enumerate()
            .map(|(i, p)| Vector3::new(p[0], p[1], if i % 2 == 1 { z } else { 0.0 }))
            .collect()
    }

    fn pose(t: [f64; 3], tu: [f64; 3]) -> Pose {
        Pose::from_translation_theta_u(&Vector3::from(t), &Vector3::from(tu))
    }

    fn desired() -> Pose {
        pose([0.0, 0.0, 0.5], [0.0, 0.0, 0.0])
    }
    fn initial() -> Pose {
        pose([0.06, -0.04, 0.7], [0.15, -0.2, 0.6])
    }
    fn relay() -> Pose {
        pose([0.03, -0.02, 0.6], [0.07, -0.1, 0.3])
    }

    fn image(points: &[Vector3<f64>], at: &Pose) -> Vec<Vector2<f64>> {
        points
            .iter()
            .map(|p| camera().project(&at.transform_point(p)).unwrap())
            .collect()
    }

    fn spec(kind: PlannerKind) -> PlannerSpec {
        PlannerSpec {
            kind,
            criterion: Some(Criterion::Acceleration),
            duration: 5.0,
            path: PathForm::Straight,
            ginf: GinfSource::Estimated,
            potential: None,
            relays: Vec::new(),
        }
    }

    fn images_only(points: &[Vector3<f64>], initial_px: Vec<Vector2<f64>>) -> PlanContext {
        PlanContext::from_images(
            camera(),
            (640.0, 480.0),
            initial_px,
            image(points, &desired()),
            0.5,
            None,
        )
    }

    /// The relay plan from relay IMAGES is the plan the simulator builds from relay POSES
    /// (which renders those same images), sample for sample.
    #[test]
    fn relay_plan_from_images_equals_the_one_from_poses() {
        let points = target(0.05);
        let full = PlanContext {
            target_points: points.clone(),
            initial_pose: initial(),
            desired_pose: desired(),
            ..images_only(&points, image(&points, &initial()))
        };
        let mut with_poses = spec(PlannerKind::Relay);
        with_poses.relays = vec![PoseSpec {
            t: relay().translation.into(),
            theta_u: relay().theta_u().into(),
        }];
        let a = build_plan(&with_poses, &full).unwrap();
        let b = build_plan_from_images(
            &spec(PlannerKind::Relay),
            &images_only(&points, image(&points, &initial())),
            &[image(&points, &relay())],
        )
        .unwrap();
        let (mut sa, mut sb) = (PlannedSample::default(), PlannedSample::default());
        for k in 0..=20 {
            let t = k as f64 * 0.25;
            a.sample(t, &mut sa).unwrap();
            b.sample(t, &mut sb).unwrap();
            assert_eq!(sa.n, sb.n);
            for i in 0..sa.n {
                assert!((sa.s[i] - sb.s[i]).norm() < 1e-9, "t {t} point {i}");
                assert!((sa.depth[i] - sb.depth[i]).abs() < 1e-9, "t {t} point {i}");
            }
        }
    }

    #[test]
    fn images_only_planning_refuses_what_needs_poses_by_name() {
        let points = target(0.05);
        let ctx = images_only(&points, image(&points, &initial()));
        let name = |r: Result<Box<dyn Plan>, ControlError>| match r.err() {
            Some(ControlError::InvalidParameter { name, .. }) => name,
            e => panic!("{e:?}"),
        };
        let mut true_ginf = spec(PlannerKind::Mezouar);
        true_ginf.ginf = GinfSource::True;
        assert_eq!(
            name(build_plan_from_images(&true_ginf, &ctx, &[])),
            "planner.ginf"
        );
        let relay_px = [image(&points, &relay())];
        assert_eq!(
            name(build_plan_from_images(&spec(PlannerKind::Relay), &ctx, &[])),
            "planner.relays"
        );
        assert_eq!(
            name(build_plan_from_images(
                &spec(PlannerKind::Mezouar),
                &ctx,
                &relay_px
            )),
            "planner.relays"
        );
        let short = [relay_px[0][..3].to_vec()];
        assert_eq!(
            name(build_plan_from_images(
                &spec(PlannerKind::Relay),
                &ctx,
                &short
            )),
            "planner.relays"
        );
    }

    /// Measured images of a planar target carry noise: its parallax "lines" are then noise
    /// and must not choose the decomposition candidate (`image_epipole` ignores parallax under
    /// a pixel). With 0.05 px of noise (the sim's), the plan ends with the true depths Z*
    /// (d-hat* = d*) within 1% at the corners; the epipole of the noise picked the other
    /// candidate and put a corner 46% off (and made the IPC demo converge in 12 s, not 3 s).
    #[test]
    fn mezouar_plan_of_a_noisy_planar_target_ends_at_the_true_depths() {
        let points = target(0.0);
        for seed in 1..=8 {
            let mut initial_px = image(&points, &initial());
            for (i, p) in initial_px.iter_mut().enumerate() {
                let k = (seed * 16 + 2 * i) as f64;
                *p += Vector2::new((k * 1.7).sin(), (k * 2.3 + 1.0).sin()) * 0.05;
            }
            let ctx = images_only(&points, initial_px);
            let plan = build_plan_from_images(&spec(PlannerKind::Mezouar), &ctx, &[]).unwrap();
            let mut end = PlannedSample::default();
            plan.sample(plan.duration(), &mut end).unwrap();
            for (i, p) in points.iter().enumerate() {
                let z_true = desired().transform_point(p).z;
                // The corners span the plane; interior points near the epipole get a noisy
                // tau_k (eq. 27 divides by |e x x_k|), hence the looser bound for them.
                let tolerance = if i < 4 { 0.01 } else { 0.15 };
                assert!(
                    (end.depth[i] - z_true).abs() < tolerance * z_true,
                    "seed {seed} point {i}: planned Z* {} m, true {z_true} m",
                    end.depth[i]
                );
            }
        }
    }
}
