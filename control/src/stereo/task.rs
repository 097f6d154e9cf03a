//! Complete-path set-points of the Ruf-Horaud tasks for a stereo rig (Sec. 5): translation-only,
//! rotation-first and rotation-last, uniform in Euclidean distance (eq. 30-33) and timed by a
//! velocity profile (eq. 34).
//!
//! A task is planned once from the start and goal reconstructions (it may fail, never
//! allocates either) and then sampled allocation-free at every servo cycle.

use nalgebra::{Matrix4, Vector2, Vector3, Vector4};
use viservo_geometry::projective::{
    decompose_rt, estimate_displacement, rotation_power, translation_between, CameraPair,
    ProjectiveTranslation, RtOrder,
};
use viservo_geometry::{GeometryError, MAX_POINTS};

use crate::error::ControlError;
use crate::stereo::profile::VelocityProfile;

/// Which Ruf-Horaud task to generate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TaskKind {
    /// The straight-line translation that takes the centre point to its goal (Sec. 5); the
    /// orientation does not change, so the path ends at H_T S(0), not at the goal when the
    /// goal needs a rotation.
    Translation,
    /// Rotation about the start position of the centre point, then the translation.
    RotationFirst,
    /// The translation, then the rotation about the goal position of the centre point.
    RotationLast,
}

/// Timing of a task.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TaskTiming {
    /// Seconds from the start to the end of the path.
    pub duration: f64,
    /// Fraction of `duration` spent rotating (rotation tasks only), in (0, 1).
    pub rotation_fraction: f64,
    /// Velocity profile of each phase (each phase starts and ends at its own rest).
    pub profile: VelocityProfile,
}

/// Set-points of both cameras at one instant, in the image coordinates the task was planned in.
#[derive(Debug, Clone, Copy)]
pub struct StereoSetpoints {
    /// Number of valid points.
    pub n: usize,
    pub left: [Vector2<f64>; MAX_POINTS],
    pub right: [Vector2<f64>; MAX_POINTS],
    /// Time derivatives (feed-forward).
    pub left_dot: [Vector2<f64>; MAX_POINTS],
    pub right_dot: [Vector2<f64>; MAX_POINTS],
    /// Path parameter s in [0, 1] (fraction of the whole path, phase by phase).
    pub path: f64,
    /// True once t >= duration (the set-points are then the end of the path, at rest).
    pub finished: bool,
}

impl Default for StereoSetpoints {
    fn default() -> Self {
        let z = [Vector2::zeros(); MAX_POINTS];
        Self {
            n: 0,
            left: z,
            right: z,
            left_dot: z,
            right_dot: z,
            path: 0.0,
            finished: false,
        }
    }
}

/// One phase of the path, on the path-parameter interval [start, end].
#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    Translate,
    Rotate,
}

/// A planned stereo task: S*(s) = G(s) S(0) projected through both cameras.
#[derive(Debug, Clone, Copy)]
pub struct StereoTask {
    kind: TaskKind,
    timing: TaskTiming,
    pair: CameraPair,
    n: usize,
    start: [Vector4<f64>; MAX_POINTS],
    centre: Vector4<f64>,
    /// H_T from the centre's start to its goal position (eq. 26).
    translation: ProjectiveTranslation,
    /// The normalised rotation H_R / gamma_R (identity for a translation task).
    rotation: Matrix4<f64>,
    /// (phase, path-parameter end of the phase); the first starts at 0.
    phases: [(Phase, f64); 2],
    phase_count: usize,
}

fn geometry(e: GeometryError) -> ControlError {
    ControlError::Geometry(e)
}

impl StereoTask {
    /// Plans a task from the start reconstruction `start` and the goal reconstruction `goal`
    /// (same points, same projective frame of `pair`), the calibrated plane at infinity and
    /// the centre point (its start position, homogeneous, in the same frame).
    ///
    /// H_RT = DLT(start -> goal) (Ruf-Horaud eq. 5); for a translation task H_T takes the
    /// centre to H_RT M0 (eq. 26); rotation tasks use the R-T decomposition (Sec. 4.3,
    /// order as in notes/ruf-horaud.md).
    pub fn plan(
        kind: TaskKind,
        timing: TaskTiming,
        pair: &CameraPair,
        plane_at_infinity: &Vector4<f64>,
        start: &[Vector4<f64>],
        goal: &[Vector4<f64>],
        centre: &Vector4<f64>,
    ) -> Result<Self, ControlError> {
        if !(timing.duration.is_finite() && timing.duration > 0.0) {
            return Err(ControlError::InvalidParameter {
                name: "task.duration",
                reason: "must be > 0",
            });
        }
        let f = timing.rotation_fraction;
        if kind != TaskKind::Translation && !(f.is_finite() && f > 0.0 && f < 1.0) {
            return Err(ControlError::InvalidParameter {
                name: "task.rotation_fraction",
                reason: "must be in (0, 1)",
            });
        }
        let h_rt = estimate_displacement(start, goal).map_err(geometry)?;
        let (translation, rotation) = match kind {
            TaskKind::Translation => {
                let m1 = h_rt * centre;
                (
                    translation_between(centre, &m1, plane_at_infinity).map_err(geometry)?,
                    Matrix4::identity(),
                )
            }
            TaskKind::RotationFirst | TaskKind::RotationLast => {
                let order = if kind == TaskKind::RotationFirst {
                    RtOrder::RotationFirst
                } else {
                    RtOrder::RotationLast
                };
                let d = decompose_rt(&h_rt, centre, plane_at_infinity, order).map_err(geometry)?;
                // Fail now rather than at the first sample if the rotation cannot be split.
                rotation_power(&d.rotation, 0.5).map_err(geometry)?;
                (d.translation, d.rotation)
            }
        };
        let (phases, phase_count) = match kind {
            TaskKind::Translation => ([(Phase::Translate, 1.0), (Phase::Translate, 1.0)], 1),
            TaskKind::RotationFirst => ([(Phase::Rotate, f), (Phase::Translate, 1.0)], 2),
            TaskKind::RotationLast => ([(Phase::Translate, 1.0 - f), (Phase::Rotate, 1.0)], 2),
        };
        let mut s0 = [Vector4::zeros(); MAX_POINTS];
        s0[..start.len()].copy_from_slice(start);
        Ok(Self {
            kind,
            timing,
            pair: *pair,
            n: start.len(),
            start: s0,
            centre: *centre,
            translation,
            rotation,
            phases,
            phase_count,
        })
    }

    pub fn kind(&self) -> TaskKind {
        self.kind
    }

    pub fn duration(&self) -> f64 {
        self.timing.duration
    }

    /// The start reconstruction S(0).
    pub fn start(&self) -> &[Vector4<f64>] {
        &self.start[..self.n]
    }

    /// The centre point M0.
    pub fn centre(&self) -> Vector4<f64> {
        self.centre
    }

    /// The camera pair the task projects through.
    pub fn pair(&self) -> &CameraPair {
        &self.pair
    }

    /// The phase containing path parameter s and its interval [lo, hi].
    fn phase_at(&self, s: f64) -> (Phase, f64, f64) {
        let mut lo = 0.0;
        for &(phase, hi) in &self.phases[..self.phase_count] {
            if s <= hi {
                return (phase, lo, hi);
            }
            lo = hi;
        }
        let (phase, hi) = self.phases[self.phase_count - 1];
        (phase, lo, hi)
    }

    /// G(s): the projective displacement from S(0) to the configuration at path parameter
    /// s in [0, 1]. Translation phases use eq. 31 divided by gamma (H_T(u)/gamma =
    /// (1 - u) I + u H_T/gamma, same points, continuous with the rotation phase); rotation
    /// phases use (H_R/gamma_R)^u.
    pub fn path_map(&self, s: f64) -> Result<Matrix4<f64>, ControlError> {
        if !s.is_finite() {
            return Err(ControlError::NotFinite { index: 0 });
        }
        let s = s.clamp(0.0, 1.0);
        let (phase, lo, hi) = self.phase_at(s);
        let u = if hi > lo { (s - lo) / (hi - lo) } else { 1.0 };
        let translate = |u: f64| self.translation.at(u) / self.translation.gamma;
        let m = match (self.kind, phase) {
            (TaskKind::Translation, _) => translate(u),
            (TaskKind::RotationFirst, Phase::Rotate) => self.rotate(u)?,
            (TaskKind::RotationFirst, Phase::Translate) => translate(u) * self.rotation,
            (TaskKind::RotationLast, Phase::Translate) => translate(u),
            (TaskKind::RotationLast, Phase::Rotate) => self.rotate(u)? * translate(1.0),
        };
        Ok(m)
    }

    fn rotate(&self, u: f64) -> Result<Matrix4<f64>, ControlError> {
        rotation_power(&self.rotation, u).map_err(geometry)
    }

    /// Path parameter s(t) and ds/dt: each phase lasts its fraction of the duration and is
    /// dilated by the velocity profile (eq. 34).
    pub fn path_parameter(&self, t: f64) -> (f64, f64) {
        let d = self.timing.duration;
        let t = if t.is_nan() { 0.0 } else { t.clamp(0.0, d) };
        let mut lo = 0.0;
        for &(_, hi) in &self.phases[..self.phase_count] {
            let (t0, t1) = (lo * d, hi * d);
            if t <= t1 || hi >= 1.0 {
                let span = (t1 - t0).max(f64::MIN_POSITIVE);
                let (x, dx) = self.timing.profile.dilate((t - t0) / span);
                return (lo + (hi - lo) * x, (hi - lo) * dx / span);
            }
            lo = hi;
        }
        (1.0, 0.0)
    }

    /// Set-points at time t (seconds from the start of the path).
    pub fn sample(&self, t: f64, out: &mut StereoSetpoints) -> Result<(), ControlError> {
        if !t.is_finite() {
            return Err(ControlError::NotFinite { index: 0 });
        }
        let (s, ds_dt) = self.path_parameter(t);
        self.sample_path(s, ds_dt, out)?;
        out.finished = t >= self.timing.duration;
        Ok(())
    }

    /// Set-points at path parameter s, with derivatives scaled by ds/dt (central difference in
    /// s within the current phase: the path is smooth inside a phase).
    pub fn sample_path(
        &self,
        s: f64,
        ds_dt: f64,
        out: &mut StereoSetpoints,
    ) -> Result<(), ControlError> {
        if s.is_nan() || !ds_dt.is_finite() {
            return Err(ControlError::NotFinite { index: 0 });
        }
        let s = s.clamp(0.0, 1.0);
        let g = self.path_map(s)?;
        self.project_config(&g, &mut out.left, &mut out.right)?;
        out.n = self.n;
        out.path = s;
        out.finished = s >= 1.0;
        if ds_dt == 0.0 {
            out.left_dot[..self.n].fill(Vector2::zeros());
            out.right_dot[..self.n].fill(Vector2::zeros());
            return Ok(());
        }
        const H: f64 = 1e-6;
        let (_, lo, hi) = self.phase_at(s);
        let (a, b) = ((s - H).max(lo), (s + H).min(hi));
        let (ga, gb) = (self.path_map(a)?, self.path_map(b)?);
        let mut la = [Vector2::zeros(); MAX_POINTS];
        let mut ra = [Vector2::zeros(); MAX_POINTS];
        self.project_config(&ga, &mut la, &mut ra)?;
        self.project_config(&gb, &mut out.left_dot, &mut out.right_dot)?;
        let k = ds_dt / (b - a);
        for i in 0..self.n {
            out.left_dot[i] = (out.left_dot[i] - la[i]) * k;
            out.right_dot[i] = (out.right_dot[i] - ra[i]) * k;
        }
        Ok(())
    }

    /// Projects G S(0) through both cameras (eq. 29) and dehomogenises.
    fn project_config(
        &self,
        g: &Matrix4<f64>,
        left: &mut [Vector2<f64>; MAX_POINTS],
        right: &mut [Vector2<f64>; MAX_POINTS],
    ) -> Result<(), ControlError> {
        for i in 0..self.n {
            let (l, r) = self.pair.project(&(g * self.start[i]));
            left[i] = dehomogenise(&l).ok_or(ControlError::Planner {
                reason: "set-point at infinity",
            })?;
            right[i] = dehomogenise(&r).ok_or(ControlError::Planner {
                reason: "set-point at infinity",
            })?;
        }
        Ok(())
    }

    /// The centre point at path parameter s (homogeneous, in the task's frame).
    pub fn centre_at(&self, s: f64) -> Result<Vector4<f64>, ControlError> {
        Ok(self.path_map(s)? * self.centre)
    }
}

fn dehomogenise(p: &Vector3<f64>) -> Option<Vector2<f64>> {
    if p.z.abs() <= 1e-12 * p.norm() || !p.iter().all(|v| v.is_finite()) {
        return None;
    }
    Some(Vector2::new(p.x / p.z, p.y / p.z))
}
