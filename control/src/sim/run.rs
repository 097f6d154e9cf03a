//! The closed loop of FORMAT.md, "Semantics".

use nalgebra::{Vector2, Vector3, Vector6};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use viservo_geometry::se3::exp_map_direct;
use viservo_geometry::{so3, Pose};

use super::scenario::{FeatureSource, IbvsDepthKind, LawKind, Scenario};
use super::{SimError, SimOutput, Summary};
use crate::error::ControlError;
use crate::law::ibvs::{Ibvs, IbvsConfig, IbvsDepth};
use crate::law::law25d::{Features25d, Law25d, Law25dConfig};
use crate::law::pbvs::{Pbvs, PbvsConfig};
use crate::law::tracking::{Tracking, TrackingConfig};
use crate::pipeline::{Pipeline25d, PipelineConfig};
use crate::planner::{build_plan, Plan, PlanContext, PlannedSample, PlannerSpec};

/// The law of a run with its feature source.
enum Controller {
    Ibvs(Box<Ibvs>),
    PbvsTruth(Pbvs),
    PbvsImage(Pbvs, Box<Pipeline25d>),
    Law25dTruth {
        law: Law25d,
        control_point: Vector3<f64>,
        d_star: f64,
    },
    Law25dImage(Box<Pipeline25d>),
    /// IBVS tracking a plan (Mezouar eq. 35).
    Tracking {
        plan: Box<dyn Plan>,
        law: Tracking,
        sample: Box<PlannedSample>,
    },
}

/// d*: distance from the desired camera to the plane of the reference points.
fn reference_plane_distance(s: &Scenario) -> Result<f64, SimError> {
    let p = s
        .reference_points
        .map(|i| s.desired_pose.transform_point(&s.target_points[i]));
    let n = (p[1] - p[0]).cross(&(p[2] - p[0]));
    let norm = n.norm();
    if norm < 1e-12 {
        return Err(SimError::Field {
            field: "reference_points".into(),
            message: "the three reference points are collinear".into(),
        });
    }
    Ok((n / norm).dot(&p[0]).abs())
}

fn pipeline_config(s: &Scenario, control_point: usize) -> PipelineConfig {
    PipelineConfig {
        camera: s.camera_estimate,
        reference_points: s.reference_points,
        control_point,
        d_hat_star: s.depth_estimate,
        gain: s.gain,
        method: s.estimator,
        planar: Some(target_is_planar(s)),
        image_noise: None,
        saturation: None, // the loop saturates, so the CSV can show the unsaturated screw
        normal_prior: None,
    }
}

/// The simulator knows the target: planar when every point lies on the reference plane.
fn target_is_planar(s: &Scenario) -> bool {
    let p = s.reference_points.map(|i| s.target_points[i]);
    let n = (p[1] - p[0]).cross(&(p[2] - p[0]));
    let norm = n.norm();
    if norm < 1e-12 {
        return false;
    }
    let n = n / norm;
    s.target_points
        .iter()
        .all(|x| (x - p[0]).dot(&n).abs() < 1e-9)
}

fn field_of(e: ControlError, default: &str) -> SimError {
    let field = match e {
        ControlError::InvalidParameter { name, .. } => name.to_string(),
        _ => default.to_string(),
    };
    SimError::Field {
        field,
        message: e.to_string(),
    }
}

/// A scenario with `planner`: the plan of `crate::planner::build_plan`, tracked by IBVS with
/// feed-forward (FORMAT.md, "Planners").
fn build_tracking(
    s: &Scenario,
    planner: &serde_json::Value,
    desired_px: &[Vector2<f64>],
) -> Result<Controller, SimError> {
    if s.law != LawKind::Ibvs {
        return Err(SimError::Field {
            field: "law".into(),
            message: "a planned scenario is tracked by \"ibvs\"".into(),
        });
    }
    let spec: PlannerSpec =
        serde_json::from_value(planner.clone()).map_err(|e| SimError::Field {
            field: "planner".into(),
            message: e.to_string(),
        })?;
    let mut initial = Vec::new();
    s.project(&s.initial_pose, &mut initial);
    let ctx = PlanContext {
        camera: s.camera,
        camera_estimate: s.camera_estimate,
        image_size: (s.width, s.height),
        target_points: s.target_points.clone(),
        initial_pose: s.initial_pose,
        desired_pose: s.desired_pose,
        desired_pixels: desired_px.to_vec(),
        initial_pixels: initial.iter().map(|p| p.unwrap_or_default()).collect(),
        depth_estimate: s.depth_estimate,
        reference_points: Some(s.reference_points),
    };
    let plan = build_plan(&spec, &ctx).map_err(|e| field_of(e, "planner"))?;
    let law = Tracking::new(TrackingConfig {
        gain: s.gain,
        feedforward: true,
    })
    .map_err(|e| field_of(e, "gain"))?;
    Ok(Controller::Tracking {
        plan,
        law,
        sample: Box::default(),
    })
}

fn build_controller(
    s: &Scenario,
    desired: &[Vector2<f64>],
    desired_depth: &[f64],
) -> Result<Controller, SimError> {
    Ok(match (s.law, s.features) {
        (LawKind::Ibvs, _) => {
            let depth = match s.ibvs_depth {
                IbvsDepthKind::Estimate => IbvsDepth::Constant(s.depth_estimate),
                IbvsDepthKind::True => IbvsDepth::PerPoint,
            };
            let cfg = IbvsConfig {
                gain: s.gain,
                interaction: s.interaction,
                depth,
            };
            Controller::Ibvs(Box::new(
                Ibvs::new(cfg, desired, Some(desired_depth))
                    .map_err(|e| field_of(e, "target_points"))?,
            ))
        }
        (LawKind::Pbvs, FeatureSource::Truth) => Controller::PbvsTruth(
            Pbvs::new(PbvsConfig { gain: s.gain }).map_err(|e| field_of(e, "gain"))?,
        ),
        (LawKind::Pbvs, FeatureSource::Image) => {
            let pbvs = Pbvs::new(PbvsConfig { gain: s.gain }).map_err(|e| field_of(e, "gain"))?;
            let p = Pipeline25d::new(pipeline_config(s, s.reference_points[0]), desired)
                .map_err(|e| field_of(e, "target_points"))?;
            Controller::PbvsImage(pbvs, Box::new(p))
        }
        (LawKind::Law25d, FeatureSource::Truth) => Controller::Law25dTruth {
            law: Law25d::new(Law25dConfig {
                gain: s.gain,
                d_hat_star: s.depth_estimate,
            })
            .map_err(|e| field_of(e, "gain"))?,
            control_point: s.target_points[s.control_point],
            d_star: reference_plane_distance(s)?,
        },
        (LawKind::Law25d, FeatureSource::Image) => Controller::Law25dImage(Box::new(
            Pipeline25d::new(pipeline_config(s, s.control_point), desired)
                .map_err(|e| field_of(e, "target_points"))?,
        )),
    })
}

impl Controller {
    /// The screw (before saturation) and ||e|| at the current state.
    fn compute(
        &mut self,
        s: &Scenario,
        cmo: &Pose,
        measured: &[Vector2<f64>],
        depth: &[f64],
    ) -> Result<(Vector6<f64>, f64), ControlError> {
        match self {
            Controller::Ibvs(law) => {
                let out = law.compute(measured, Some(depth))?;
                Ok((out.screw, out.error_norm))
            }
            Controller::PbvsTruth(law) => {
                let cdmc = s.desired_pose.compose(&cmo.inverse());
                let out = law.compute(&cdmc)?;
                Ok((out.screw, out.error_norm))
            }
            Controller::PbvsImage(law, pipeline) => {
                let step = pipeline.step(measured)?;
                // R = cR_c*, t/d* = c t_c* / d*: c*M_c = (R^T, -R^T t), t scaled by d-hat*.
                let rt = step.pose.rotation.transpose();
                let cdmc = Pose::new(rt, -(rt * step.pose.t_over_d) * s.depth_estimate);
                let out = law.compute(&cdmc)?;
                Ok((out.screw, out.error_norm))
            }
            Controller::Law25dTruth {
                law,
                control_point,
                d_star,
            } => {
                let f = Features25d::from_poses(cmo, &s.desired_pose, control_point, *d_star)?;
                let out = law.compute(&f)?;
                Ok((out.screw, out.error_norm))
            }
            Controller::Law25dImage(pipeline) => {
                let step = pipeline.step(measured)?;
                Ok((step.screw_unsaturated, step.error_norm))
            }
            Controller::Tracking { law, sample, .. } => {
                let out = law.compute(measured, sample)?;
                Ok((out.screw, out.error_norm))
            }
        }
    }

    /// Samples the plan at time t (planned scenarios only); the planned pixels K-hat s*(t).
    fn sample_plan(
        &mut self,
        s: &Scenario,
        t: f64,
        out: &mut Vec<Option<Vector2<f64>>>,
    ) -> Result<(), ControlError> {
        out.clear();
        if let Controller::Tracking { plan, sample, .. } = self {
            plan.sample(t, sample)?;
            out.extend(
                sample.s[..sample.n]
                    .iter()
                    .map(|m| Some(s.camera_estimate.normalized_to_pixel(m))),
            );
        }
        Ok(())
    }

    fn uses_image(&self) -> bool {
        !matches!(
            self,
            Controller::PbvsTruth(_) | Controller::Law25dTruth { .. }
        )
    }
}

/// CSV header of a run with `n` points.
pub fn header(n: usize) -> Vec<String> {
    let mut h: Vec<String> = "iter,t,tx,ty,tz,tux,tuy,tuz,vx,vy,vz,wx,wy,wz,err_norm"
        .split(',')
        .map(str::to_string)
        .collect();
    for i in 0..n {
        h.push(format!("u{i}"));
        h.push(format!("v{i}"));
    }
    h
}

/// Distance of p from the segment [a, b].
fn segment_distance(p: &Vector2<f64>, a: &Vector2<f64>, b: &Vector2<f64>) -> f64 {
    let ab = b - a;
    let len2 = ab.norm_squared();
    let t = if len2 > 0.0 {
        ((p - a).dot(&ab) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (p - (a + ab * t)).norm()
}

/// Runs the closed loop of a validated scenario.
pub fn run(s: &Scenario) -> Result<SimOutput, SimError> {
    let n = s.target_points.len();
    let mut pixels = Vec::with_capacity(n);
    s.project(&s.desired_pose, &mut pixels);
    // The taught image, read with K-hat (FORMAT.md, Semantics).
    let desired_px: Vec<Vector2<f64>> = pixels.iter().map(|p| p.unwrap_or_default()).collect();
    let desired: Vec<Vector2<f64>> = desired_px
        .iter()
        .map(|p| s.camera_estimate.pixel_to_normalized(p))
        .collect();
    let desired_depth: Vec<f64> = s
        .target_points
        .iter()
        .map(|p| s.desired_pose.transform_point(p).z)
        .collect();
    let mut controller = match &s.planner {
        Some(p) => build_tracking(s, p, &desired_px)?,
        None => build_controller(s, &desired, &desired_depth)?,
    };
    // FORMAT.md: with a planner the run lasts max(iterations, duration/dt + 1) iterations.
    let iterations = match &controller {
        Controller::Tracking { plan, .. } => s
            .iterations
            .max((plan.duration() / s.dt).ceil() as usize + 1),
        _ => s.iterations,
    };
    let planned_run = s.planner.is_some();
    let mut planned_px: Vec<Option<Vector2<f64>>> = Vec::with_capacity(n);

    let noise = if s.noise_px > 0.0 {
        Some(Normal::new(0.0, s.noise_px).map_err(|e| SimError::Field {
            field: "noise_px".into(),
            message: e.to_string(),
        })?)
    } else {
        None
    };
    let mut rng = ChaCha8Rng::seed_from_u64(s.seed);
    let mut cmo = s.initial_pose;
    let tz0 = cmo.translation.z;
    let mut rows = Vec::with_capacity(iterations);
    let mut measured = vec![Vector2::zeros(); n];
    let mut depth = vec![0.0; n];
    let mut left = vec![false; n];
    let mut behind = vec![false; n];
    let mut first_left = None;
    let mut retreat: f64 = 0.0;
    let mut stopped = None;
    let mut errors = (f64::NAN, f64::NAN);
    let cp = s.control_point;
    let cp_start = pixels_at(s, &s.initial_pose, cp);
    let cp_goal = desired_px[cp];
    let mut cp_dev: f64 = 0.0;

    for k in 0..iterations {
        s.project(&cmo, &mut pixels);
        let mut any_behind = None;
        for (i, p) in pixels.iter().enumerate() {
            depth[i] = cmo.transform_point(&s.target_points[i]).z;
            match p {
                None => {
                    behind[i] = true;
                    any_behind.get_or_insert(i);
                }
                Some(px) => {
                    if !s.in_image(px) {
                        left[i] = true;
                        first_left.get_or_insert(k);
                    }
                    let mut m = *px;
                    if let Some(d) = &noise {
                        m.x += d.sample(&mut rng);
                        m.y += d.sample(&mut rng);
                    }
                    measured[i] = s.camera_estimate.pixel_to_normalized(&m);
                }
            }
        }
        retreat = retreat.max(cmo.translation.z - tz0);
        if let (Some(p), Some(a)) = (pixels[cp], cp_start) {
            cp_dev = cp_dev.max(segment_distance(&p, &a, &cp_goal));
        }
        let result = match any_behind {
            Some(i) if controller.uses_image() => Err(ControlError::BehindCamera { index: i }),
            _ => controller
                .sample_plan(s, k as f64 * s.dt, &mut planned_px)
                .and_then(|_| controller.compute(s, &cmo, &measured, &depth)),
        };
        let mut row: Vec<Option<f64>> = Vec::with_capacity(15 + 2 * n);
        row.push(Some(k as f64));
        row.push(Some(k as f64 * s.dt));
        let tu = cmo.theta_u();
        row.extend(cmo.translation.iter().chain(tu.iter()).map(|v| Some(*v)));
        match result {
            Ok((v, e)) => {
                row.extend(v.iter().map(|c| Some(*c)));
                row.push(Some(e));
                if k == 0 {
                    errors.0 = e;
                }
                errors.1 = e;
                for p in pixels.iter().chain(planned_px.iter()) {
                    row.push(p.map(|p| p.x));
                    row.push(p.map(|p| p.y));
                }
                rows.push(row);
                let applied = match &s.saturation {
                    Some(sat) => sat.apply(&v),
                    None => v,
                };
                // cMo_{k+1} = exp(v dt)^-1 cMo_k (vpExponentialMap::direct).
                cmo = exp_map_direct(&applied, s.dt).inverse().compose(&cmo);
            }
            Err(e) => {
                row.extend(std::iter::repeat_n(None, 7));
                for p in &pixels {
                    row.push(p.map(|p| p.x));
                    row.push(p.map(|p| p.y));
                }
                if planned_run {
                    row.extend(std::iter::repeat_n(None, 2 * n));
                }
                rows.push(row);
                stopped = Some(format!("iteration {k}: {e}"));
                break;
            }
        }
    }

    // Final state = the last row's pose (the state before its command).
    let last_pose = last_row_pose(&rows).unwrap_or(cmo);
    s.project(&last_pose, &mut pixels);
    let final_px = pixels
        .iter()
        .zip(&desired_px)
        .map(|(p, d)| p.map_or(f64::INFINITY, |p| (p - d).norm()))
        .fold(0.0, f64::max);
    let cdmc = s.desired_pose.compose(&last_pose.inverse());
    let summary = Summary {
        name: s.name.clone(),
        law: s.law.name().to_string(),
        iterations: rows.len(),
        converged: stopped.is_none() && final_px < s.convergence_px,
        initial_error_norm: errors.0,
        final_error_norm: errors.1,
        final_image_error_px: final_px,
        final_translation_error_m: cdmc.translation.norm(),
        final_rotation_error_deg: so3::angle(&cdmc.rotation).to_degrees(),
        points_left_image: left.iter().filter(|&&b| b).count(),
        first_left_image_iteration: first_left,
        points_behind_camera: behind.iter().filter(|&&b| b).count(),
        camera_retreat_m: retreat,
        control_point_line_deviation_px: (s.law == LawKind::Law25d).then_some(cp_dev),
        stopped,
    };
    let mut header = header(n);
    if planned_run {
        for i in 0..n {
            header.push(format!("us{i}"));
            header.push(format!("vs{i}"));
        }
    }
    Ok(SimOutput {
        header,
        rows,
        summary,
    })
}

fn pixels_at(s: &Scenario, pose: &Pose, i: usize) -> Option<Vector2<f64>> {
    s.camera.project(&pose.transform_point(&s.target_points[i]))
}

fn last_row_pose(rows: &[Vec<Option<f64>>]) -> Option<Pose> {
    let r = rows.last()?;
    let g = |i: usize| r.get(i).copied().flatten();
    let t = Vector3::new(g(2)?, g(3)?, g(4)?);
    let tu = Vector3::new(g(5)?, g(6)?, g(7)?);
    Some(Pose::from_translation_theta_u(&t, &tu))
}
