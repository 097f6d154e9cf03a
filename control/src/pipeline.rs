//! The image-fed 2.5D servo the daemon runs every cycle: homography (any estimator) ->
//! decomposition (Malis eq. 36-38) -> 2.5D law (eq. 59-63) -> saturation.
//!
//! Built once per goal (validation happens there), then `step` runs on the servo thread:
//! fixed-size storage, no allocation, no lock, no log. The state kept between cycles is the
//! normal n* of the previous decomposition, which resolves the two-fold ambiguity of the
//! decomposition (geometry-pitfalls.md item 4) and stands in for the unobservable normal of a
//! pure rotation (item 3).

use nalgebra::{Matrix3, Vector2, Vector3, Vector6};
use viservo_geometry::decompose::{decompose_estimate, depth_ratio, PartialPose};
use viservo_geometry::homography::{
    estimate, validate_correspondences, HomographyOptions, Method, MIN_POINTS_NON_PLANAR,
};
use viservo_geometry::linalg::unit_vector;
use viservo_geometry::{so3, CameraIntrinsics, MAX_POINTS};

use crate::error::ControlError;
use crate::law::law25d::{Features25d, Law25d, Law25dConfig, LAW25D_MIN_POINTS};
use crate::law::saturation::Saturation;

/// Everything the pipeline is built from (besides the goal points).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PipelineConfig {
    /// The intrinsics the controller believes (K-hat); used for pixel conversions and the
    /// pixel error report.
    pub camera: CameraIntrinsics,
    /// The three points that define the reference plane (HL/VP/EL homography).
    pub reference_points: [usize; 3],
    /// The 2.5D control point; must be one of the reference points unless the target is
    /// declared planar (its Z/Z* is read from the plane's homography).
    pub control_point: usize,
    /// d-hat*, the estimated distance from the desired camera to the reference plane.
    pub d_hat_star: f64,
    /// lambda.
    pub gain: f64,
    /// Homography estimator.
    pub method: Method,
    /// What is known of the target's planarity (passed to the estimator).
    pub planar: Option<bool>,
    /// Standard deviation of the image noise in normalised units (pixels / fx), when known
    /// (passed to the estimator: `HomographyOptions::image_noise`).
    pub image_noise: Option<f64>,
    /// Optional velocity saturation (applied to the returned `screw`).
    pub saturation: Option<Saturation>,
    /// Initial guess of n* (desired frame) used to pick the first decomposition. `None` means
    /// (0, 0, 1): the taught goal view faces the reference plane. Documented assumption; the
    /// choice is then tracked cycle to cycle.
    pub normal_prior: Option<Vector3<f64>>,
}

/// One servo cycle's result.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServoStep {
    /// The screw to send (saturated when a saturation is configured), current camera frame.
    pub screw: Vector6<f64>,
    /// The screw as computed by the law, before saturation.
    pub screw_unsaturated: Vector6<f64>,
    /// The task error e = (x - x*, y - y*, log Z/Z*, theta-u(c*R_c)) (Malis eq. 59).
    pub error: Vector6<f64>,
    /// ||e||.
    pub error_norm: f64,
    /// The chosen partial pose: R = cR_c*, t/d*, n* (desired frame).
    pub pose: PartialPose,
    /// Z/Z* of the control point.
    pub depth_ratio: f64,
    /// rho = Z/d* of the control point (Malis eq. 38).
    pub rho: f64,
    /// The estimator that actually ran (never `Auto`).
    pub method: Method,
    /// The displacement was a pure rotation (n* from the prior).
    pub pure_rotation: bool,
    /// Largest image distance between a current point and its goal, pixels (through K-hat).
    pub image_error_max_px: f64,
    /// RMS of the same distances, pixels.
    pub image_error_rms_px: f64,
}

/// Fewest goal points the pipeline accepts with this estimator.
pub fn min_points(method: Method, planar: Option<bool>) -> usize {
    match (method, planar) {
        (Method::Dlt | Method::Auto, _) | (Method::Hl, Some(true)) => LAW25D_MIN_POINTS,
        _ => MIN_POINTS_NON_PLANAR,
    }
}

/// Goal-time validation (the daemon calls it before building a task): the count reaches the
/// law's minimum and fits MAX_POINTS, values are finite, no two points coincide, the reference
/// points are distinct, in range and not collinear, the control point is in range (and a
/// reference point unless the target is planar), and the scalar parameters are valid.
pub fn validate_goal(goal: &[Vector2<f64>], cfg: &PipelineConfig) -> Result<(), ControlError> {
    cfg.camera.validate()?;
    let needed = min_points(cfg.method, cfg.planar);
    validate_correspondences(goal, goal, needed)?;
    let n = goal.len();
    let [a, b, c] = cfg.reference_points;
    if a >= n || b >= n || c >= n {
        return Err(ControlError::InvalidParameter {
            name: "reference_points",
            reason: "index out of range",
        });
    }
    if a == b || b == c || a == c {
        return Err(ControlError::InvalidParameter {
            name: "reference_points",
            reason: "the three indices must differ",
        });
    }
    let (u, v) = (goal[b] - goal[a], goal[c] - goal[a]);
    let area = (u.x * v.y - u.y * v.x).abs();
    if area
        <= 1e-9
            * u.norm_squared()
                .max(v.norm_squared())
                .max(f64::MIN_POSITIVE)
    {
        return Err(ControlError::InvalidParameter {
            name: "reference_points",
            reason: "the three reference points are collinear",
        });
    }
    if cfg.control_point >= n {
        return Err(ControlError::InvalidParameter {
            name: "control_point",
            reason: "index out of range",
        });
    }
    if cfg.planar != Some(true) && !cfg.reference_points.contains(&cfg.control_point) {
        return Err(ControlError::InvalidParameter {
            name: "control_point",
            reason: "must be a reference point unless the target is planar",
        });
    }
    if let Some(p) = cfg.normal_prior {
        if unit_vector(&p).is_none() {
            return Err(ControlError::InvalidParameter {
                name: "normal_prior",
                reason: "must be finite and non-zero",
            });
        }
    }
    // Gain and d-hat* are checked by the law itself.
    Law25d::new(Law25dConfig {
        gain: cfg.gain,
        d_hat_star: cfg.d_hat_star,
    })?;
    Ok(())
}

/// The image-fed 2.5D servo.
#[derive(Debug, Clone)]
pub struct Pipeline25d {
    cfg: PipelineConfig,
    law: Law25d,
    n: usize,
    goal: [Vector2<f64>; MAX_POINTS],
    /// n* of the previous cycle (or the configured prior): picks the decomposition.
    normal: Vector3<f64>,
    /// With `Method::Auto`, the estimator chosen at the first cycle. Auto decides planarity
    /// from how well one homography fits all points, and near the goal (every point close to
    /// its goal) any target passes that test: re-deciding every cycle would switch a
    /// non-planar target to the planar DLT there and stall the loop.
    locked_method: Option<Method>,
}

impl Pipeline25d {
    /// From goal points in normalised coordinates (read with K-hat).
    pub fn new(
        cfg: PipelineConfig,
        goal_normalised: &[Vector2<f64>],
    ) -> Result<Self, ControlError> {
        validate_goal(goal_normalised, &cfg)?;
        let law = Law25d::new(Law25dConfig {
            gain: cfg.gain,
            d_hat_star: cfg.d_hat_star,
        })?;
        let mut goal = [Vector2::zeros(); MAX_POINTS];
        goal[..goal_normalised.len()].copy_from_slice(goal_normalised);
        let mut p = Self {
            cfg,
            law,
            n: goal_normalised.len(),
            goal,
            normal: Vector3::z(),
            locked_method: None,
        };
        p.reset();
        Ok(p)
    }

    /// From goal points in pixels, converted with K-hat (`cfg.camera`).
    pub fn from_goal_pixels(
        cfg: PipelineConfig,
        goal_px: &[Vector2<f64>],
    ) -> Result<Self, ControlError> {
        cfg.camera.validate()?;
        if goal_px.len() > MAX_POINTS {
            return Err(ControlError::Geometry(
                viservo_geometry::GeometryError::TooManyPoints {
                    max: MAX_POINTS,
                    got: goal_px.len(),
                },
            ));
        }
        let mut goal = [Vector2::zeros(); MAX_POINTS];
        for (g, p) in goal.iter_mut().zip(goal_px) {
            *g = cfg.camera.pixel_to_normalized(p);
        }
        Self::new(cfg, &goal[..goal_px.len()])
    }

    /// Forgets the tracked normal (back to the configured prior), e.g. before a new run.
    pub fn reset(&mut self) {
        self.normal = self
            .cfg
            .normal_prior
            .and_then(|p| unit_vector(&p))
            .unwrap_or_else(Vector3::z);
        self.locked_method = None;
    }

    pub fn config(&self) -> &PipelineConfig {
        &self.cfg
    }

    /// The goal points (normalised).
    pub fn goal(&self) -> &[Vector2<f64>] {
        &self.goal[..self.n]
    }

    /// The normal n* currently tracked.
    pub fn tracked_normal(&self) -> Vector3<f64> {
        self.normal
    }

    /// One servo cycle from the current points (normalised with K-hat, same order as the goal).
    pub fn step(&mut self, current: &[Vector2<f64>]) -> Result<ServoStep, ControlError> {
        let goal = &self.goal[..self.n];
        if current.len() != self.n {
            return Err(ControlError::TooFewFeatures {
                needed: self.n,
                got: current.len(),
            });
        }
        let options = HomographyOptions {
            method: self.locked_method.unwrap_or(self.cfg.method),
            reference_points: Some(self.cfg.reference_points),
            planar: self.cfg.planar,
            image_noise: self.cfg.image_noise,
            ..HomographyOptions::default()
        };
        let est = estimate(goal, current, &options)?;
        if self.cfg.method == Method::Auto {
            self.locked_method = Some(est.method);
        }
        let dec = decompose_estimate(&est, goal, current, Some(&self.normal))?;
        let chosen = dec.chosen_pose().ok_or(ControlError::Singular {
            reason: "no decomposition candidate could be chosen",
        })?;
        let mut pose = *chosen;
        if dec.pure_rotation || pose.normal.norm_squared() < 0.25 {
            pose.normal = self.normal; // n* is unobservable: keep the tracked one
        } else {
            self.normal = pose.normal;
        }
        let cp = self.cfg.control_point;
        let (m, ms) = (current[cp], goal[cp]);
        let z_ratio = depth_ratio(&dec.h_normalized, &ms, &m)?;
        // rho = Z/d* = (Z/Z*) (Z*/d*), Z*/d* = 1 / (n*^T m*) (Malis eq. 38 at the goal, r = 1).
        let nm = pose.normal.dot(&Vector3::new(ms.x, ms.y, 1.0));
        if nm.is_nan() || nm <= 0.0 {
            return Err(ControlError::BehindCamera { index: cp });
        }
        let rho = z_ratio / nm;
        let rc: Matrix3<f64> = pose.rotation.transpose(); // c*R_c = (cR_c*)^T
        let features = Features25d {
            point: m,
            point_star: ms,
            log_depth_ratio: z_ratio.ln(),
            rho,
            theta_u: so3::log(&rc),
        };
        let out = self.law.compute(&features)?;
        let screw = match &self.cfg.saturation {
            Some(s) => s.apply(&out.screw),
            None => out.screw,
        };
        let (max_px, rms_px) = pixel_errors(&self.cfg.camera, goal, current);
        Ok(ServoStep {
            screw,
            screw_unsaturated: out.screw,
            error: out.error,
            error_norm: out.error_norm,
            pose,
            depth_ratio: z_ratio,
            rho,
            method: est.method,
            pure_rotation: dec.pure_rotation,
            image_error_max_px: max_px,
            image_error_rms_px: rms_px,
        })
    }
}

/// Max and RMS of |K-hat (m - m*)|: the pixel distances as measured (K-hat is linear).
/// (The daemon measures its own from the matched pixels, `daemon/src/convergence.rs`.)
fn pixel_errors(
    camera: &CameraIntrinsics,
    goal: &[Vector2<f64>],
    current: &[Vector2<f64>],
) -> (f64, f64) {
    let (mut max, mut sum2) = (0.0f64, 0.0);
    for (g, c) in goal.iter().zip(current) {
        let d = c - g;
        let du = camera.fx * d.x + camera.skew * d.y;
        let dv = camera.fy * d.y;
        let e2 = du * du + dv * dv;
        max = max.max(e2.sqrt());
        sum2 += e2;
    }
    let n = goal.len().min(current.len()).max(1);
    (max, (sum2 / n as f64).sqrt())
}
