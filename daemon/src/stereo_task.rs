//! The servo-thread state machine of a Ruf-Horaud stereo goal:
//! rest (average a few stereo frames) -> move (a commanded pure translation) -> rest -> ...
//! -> planning (the views go to the goal thread, the cycle polls for the plan) -> tracking
//! (stacked IBVS on both cameras' set-points, then on the goal images once the path ends).
//! Every step is allocation-free and lock-free: the views travel in a box allocated on the goal
//! thread, through bounded channels polled with `try_*`.

use crossbeam::channel::{Receiver, Sender};
use nalgebra::{Vector2, Vector6};
use viservo_control::law::saturation::Saturation;
use viservo_control::stereo::{
    camera_twist_from_effector, stereo_ibvs, CameraFeatures, DepthTriangulator, StereoIbvsConfig,
    StereoSetpoints,
};
use viservo_control::ControlError;
use viservo_geometry::{CameraIntrinsics, Pose, MAX_POINTS};
use viservo_protocol::{ScrewStatus, MAX_FRAME_POINTS};

use crate::stereo::{CalibrationViews, StereoDefaults};
use crate::task::{LawOutput, ServoLaw};

/// What the stereo law needs besides the goal.
#[derive(Debug, Clone, Copy)]
pub struct StereoServoConfig {
    pub rig: StereoDefaults,
    /// K-hat of the first camera (camera 0, the rig frame).
    pub first_camera: CameraIntrinsics,
    pub gain: f64,
    /// Depth (m) of a point whose triangulated depth is not positive.
    pub depth_fallback: f64,
    pub saturation: Saturation,
}

/// Where the task is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StereoPhase {
    /// At rest for view `view`: wait `settle_ns` from `since_ns`, then average `frames`
    /// distinct stereo frames (`count` so far).
    Resting {
        view: usize,
        since_ns: u64,
        count: u32,
    },
    /// Translating towards the pose of view `view` until `until_ns` (0 = not started).
    Moving { view: usize, until_ns: u64 },
    /// The views are with the goal thread.
    Planning,
    /// Tracking the plan since `t0_ns`.
    Tracking { t0_ns: u64 },
    /// Calibration or planning failed: zero screws with the reason until a new goal.
    Failed(ControlError),
}

pub struct StereoServo {
    config: StereoServoConfig,
    phase: StereoPhase,
    /// None while the goal thread has the views.
    views: Option<Box<CalibrationViews>>,
    requests: Sender<Box<CalibrationViews>>,
    replies: Receiver<Box<CalibrationViews>>,
    last_sequence: u64,
    n: usize,
    goal_left: [Vector2<f64>; MAX_FRAME_POINTS],
    goal_right: [Vector2<f64>; MAX_FRAME_POINTS],
    setpoints: Box<StereoSetpoints>,
    law: StereoIbvsConfig,
    depths: DepthTriangulator,
    /// Sized as the control crate's point capacity (its triangulator's output).
    depth_left: [f64; MAX_POINTS],
    depth_right: [f64; MAX_POINTS],
}

const ZEROS: [Vector2<f64>; MAX_FRAME_POINTS] = [Vector2::new(0.0, 0.0); MAX_FRAME_POINTS];

impl StereoServo {
    /// A task at the start of its calibration (built on the goal thread).
    pub fn new(
        config: StereoServoConfig,
        goal_left: &[Vector2<f64>],
        goal_right: &[Vector2<f64>],
        views: Box<CalibrationViews>,
        requests: Sender<Box<CalibrationViews>>,
        replies: Receiver<Box<CalibrationViews>>,
    ) -> Result<Self, ControlError> {
        let n = goal_left.len();
        if n == 0 || n > MAX_FRAME_POINTS || goal_right.len() != n || views.n != n {
            return Err(ControlError::InvalidParameter {
                name: "goal",
                reason: "both goal images need the same 1..=64 points",
            });
        }
        if !(config.gain.is_finite() && config.gain > 0.0) {
            return Err(ControlError::InvalidParameter {
                name: "gain",
                reason: "must be > 0",
            });
        }
        let (mut gl, mut gr) = (ZEROS, ZEROS);
        gl[..n].copy_from_slice(goal_left);
        gr[..n].copy_from_slice(goal_right);
        // The rig frame is camera 0's: its mount is the identity, camera 1's is c0Mc1.
        let left_mount = Pose::identity();
        let right_mount = config.rig.c0_m_c1;
        Ok(Self {
            config,
            phase: StereoPhase::Resting {
                view: 0,
                since_ns: 0,
                count: 0,
            },
            views: Some(views),
            requests,
            replies,
            last_sequence: 0,
            n,
            goal_left: gl,
            goal_right: gr,
            setpoints: Box::default(),
            law: StereoIbvsConfig {
                gain: config.gain,
                feedforward: true,
                left_twist: camera_twist_from_effector(&left_mount),
                right_twist: camera_twist_from_effector(&right_mount),
            },
            depths: DepthTriangulator::new(&left_mount, &right_mount),
            depth_left: [config.depth_fallback; MAX_POINTS],
            depth_right: [config.depth_fallback; MAX_POINTS],
        })
    }

    pub fn phase(&self) -> StereoPhase {
        self.phase
    }

    /// The translation (rig frame) from the start pose to the pose of view `view`.
    fn offset(&self, view: usize) -> nalgebra::Vector3<f64> {
        match view {
            0 => nalgebra::Vector3::zeros(),
            k => self.config.rig.translations[k - 1],
        }
    }

    fn rest(&mut self, now_ns: u64, sequence: u64, left: &[Vector2<f64>], right: &[Vector2<f64>]) {
        let StereoPhase::Resting {
            view,
            since_ns,
            count,
        } = self.phase
        else {
            return;
        };
        let since_ns = if since_ns == 0 { now_ns } else { since_ns };
        let mut count = count;
        let settled = now_ns.saturating_sub(since_ns) >= self.config.rig.settle_ns;
        if let Some(v) = self.views.as_deref_mut() {
            if settled && sequence != self.last_sequence {
                // Sums now, means when the view is complete.
                if count == 0 {
                    v.left[view] = ZEROS;
                    v.right[view] = ZEROS;
                }
                for i in 0..self.n {
                    v.left[view][i] += left[i];
                    v.right[view][i] += right[i];
                }
                count += 1;
                self.last_sequence = sequence;
            }
            if count >= self.config.rig.frames {
                let k = 1.0 / count as f64;
                for i in 0..self.n {
                    v.left[view][i] *= k;
                    v.right[view][i] *= k;
                }
                v.n_views = view + 1;
            }
        }
        self.phase = if count < self.config.rig.frames {
            StereoPhase::Resting {
                view,
                since_ns,
                count,
            }
        } else if view < self.config.rig.n_translations {
            StereoPhase::Moving {
                view: view + 1,
                until_ns: 0,
            }
        } else {
            self.send_views()
        };
    }

    /// Hands the views to the goal thread (a move of the box, no allocation).
    fn send_views(&mut self) -> StereoPhase {
        let Some(views) = self.views.take() else {
            return StereoPhase::Failed(ControlError::Planner {
                reason: "the calibration views are missing",
            });
        };
        match self.requests.try_send(views) {
            Ok(()) => StereoPhase::Planning,
            Err(e) => {
                self.views = Some(e.into_inner());
                StereoPhase::Failed(ControlError::Planner {
                    reason: "the planning side of the goal thread is gone",
                })
            }
        }
    }

    /// The commanded calibration screw of a move (constant velocity over `move_ns`).
    fn moving(&mut self, now_ns: u64, out: &mut LawOutput) {
        let StereoPhase::Moving { view, until_ns } = self.phase else {
            return;
        };
        let until_ns = if until_ns == 0 {
            now_ns + self.config.rig.move_ns
        } else {
            until_ns
        };
        if now_ns >= until_ns {
            self.phase = StereoPhase::Resting {
                view,
                since_ns: now_ns,
                count: 0,
            };
            return;
        }
        self.phase = StereoPhase::Moving { view, until_ns };
        // A pure translation of the rig (no angular velocity), camera 0's frame.
        let d = self.offset(view) - self.offset(view - 1);
        let secs = self.config.rig.move_ns as f64 * 1e-9;
        let v = Vector6::new(d.x / secs, d.y / secs, d.z / secs, 0.0, 0.0, 0.0);
        let s = self.config.saturation.apply(&v);
        out.screw = s.into();
        out.saturated = s != v;
    }

    fn planning(&mut self, now_ns: u64) {
        let Ok(views) = self.replies.try_recv() else {
            return;
        };
        self.phase = match views.plan {
            Some(Ok(_)) => StereoPhase::Tracking { t0_ns: now_ns },
            Some(Err(e)) => StereoPhase::Failed(e),
            None => StereoPhase::Failed(ControlError::Planner {
                reason: "the goal thread answered without a plan",
            }),
        };
        self.views = Some(views);
    }

    /// Stacked IBVS on the set-points of both cameras (the goal images once the path ends).
    fn track(
        &mut self,
        now_ns: u64,
        t0_ns: u64,
        left: &[Vector2<f64>],
        right: &[Vector2<f64>],
        out: &mut LawOutput,
    ) -> Result<(), ControlError> {
        let task = match self.views.as_deref().and_then(|v| v.plan.as_ref()) {
            Some(Ok(task)) => task,
            _ => {
                return Err(ControlError::Planner {
                    reason: "tracking without a plan",
                })
            }
        };
        let n = self.n;
        let t = now_ns.saturating_sub(t0_ns) as f64 * 1e-9;
        task.sample(t, &mut self.setpoints)?;
        let sp = &*self.setpoints;
        let finished = sp.finished;
        type Images<'a> = (
            &'a [Vector2<f64>],
            &'a [Vector2<f64>],
            &'a [Vector2<f64>],
            &'a [Vector2<f64>],
        );
        let (dl, dr, fl, fr): Images = if finished {
            (&self.goal_left, &self.goal_right, &ZEROS, &ZEROS)
        } else {
            (&sp.left, &sp.right, &sp.left_dot, &sp.right_dot)
        };
        self.depths.depths(
            left,
            right,
            self.config.depth_fallback,
            &mut self.depth_left,
            &mut self.depth_right,
        );
        let l = CameraFeatures {
            current: left,
            desired: &dl[..n],
            desired_dot: &fl[..n],
            depth: &self.depth_left[..n],
        };
        let r = CameraFeatures {
            current: right,
            desired: &dr[..n],
            desired_dot: &fr[..n],
            depth: &self.depth_right[..n],
        };
        let (v, err) = stereo_ibvs(&self.law, &l, &r)?;
        let s = self.config.saturation.apply(&v);
        out.screw = s.into();
        out.saturated = s != v;
        out.error_norm = err;
        // Convergence is judged against the goal only once the path has ended.
        out.status = (!finished).then_some(ScrewStatus::Ok);
        Ok(())
    }
}

impl ServoLaw for StereoServo {
    fn step(
        &mut self,
        _now_ns: u64,
        _current: &[Vector2<f64>],
        _out: &mut LawOutput,
    ) -> Result<(), ControlError> {
        Err(ControlError::InvalidParameter {
            name: "law",
            reason: "the ruf-horaud law needs both cameras' frames",
        })
    }

    /// The path's camera-0 set-point while it runs (Ruf-Horaud Sec. 5: the image trajectory
    /// the stacked IBVS tracks); `None` (the goal) once the path has ended. NaN while no
    /// set-point exists (calibration moves, planning, a failure): a plot then shows no jump
    /// from the goal to the path's start.
    fn planned_point(&self, i: usize) -> Option<Vector2<f64>> {
        let sp = &*self.setpoints;
        match self.phase {
            StereoPhase::Tracking { .. } if sp.finished => None,
            StereoPhase::Tracking { .. } if i < sp.n.min(self.n) => Some(sp.left[i]),
            _ => Some(Vector2::repeat(f64::NAN)),
        }
    }

    fn step_stereo(
        &mut self,
        now_ns: u64,
        sequence: u64,
        left: &[Vector2<f64>],
        right: &[Vector2<f64>],
        out: &mut LawOutput,
    ) -> Result<(), ControlError> {
        if left.len() != self.n || right.len() != self.n {
            return Err(ControlError::TooFewFeatures {
                needed: self.n,
                got: left.len().min(right.len()),
            });
        }
        if let Some(i) = left
            .iter()
            .chain(right)
            .position(|p| !(p.x.is_finite() && p.y.is_finite()))
        {
            return Err(ControlError::NotFinite { index: i });
        }
        out.error_norm = 0.0;
        match self.phase {
            StereoPhase::Resting { .. } => {
                self.rest(now_ns, sequence, left, right);
                out.status = Some(ScrewStatus::Calibrating);
            }
            StereoPhase::Moving { .. } => {
                self.moving(now_ns, out);
                out.status = Some(ScrewStatus::Calibrating);
            }
            StereoPhase::Planning => {
                self.planning(now_ns);
                out.status = Some(ScrewStatus::Planning);
            }
            StereoPhase::Tracking { t0_ns } => {
                return self.track(now_ns, t0_ns, left, right, out);
            }
            StereoPhase::Failed(e) => return Err(e),
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crossbeam::channel::bounded;
    use nalgebra::Vector3;

    fn servo() -> (
        StereoServo,
        Receiver<Box<CalibrationViews>>,
        Sender<Box<CalibrationViews>>,
    ) {
        let camera = CameraIntrinsics::new(350.0, 350.0, 320.0, 240.0, 0.0).unwrap();
        let mut translations = [Vector3::zeros(); crate::stereo::MAX_TRANSLATIONS];
        translations[0] = Vector3::new(0.1, 0.0, 0.0);
        translations[1] = Vector3::new(0.0, 0.08, 0.0);
        let rig = StereoDefaults {
            camera_id: 1,
            camera,
            c0_m_c1: Pose::from_translation_theta_u(
                &Vector3::new(0.1, 0.0, 0.0),
                &Vector3::zeros(),
            ),
            translations,
            n_translations: 2,
            move_ns: 500_000_000,
            settle_ns: 50_000_000,
            frames: 5,
        };
        let config = StereoServoConfig {
            rig,
            first_camera: camera,
            gain: 2.0,
            depth_fallback: 0.7,
            saturation: Saturation::new(1.0, 1.0).unwrap(),
        };
        let goal: Vec<_> = (0..8)
            .map(|i| Vector2::new(0.01 * i as f64, -0.02))
            .collect();
        let (req_tx, req_rx) = bounded(1);
        let (rep_tx, rep_rx) = bounded(1);
        let s = StereoServo::new(
            config,
            &goal,
            &goal,
            CalibrationViews::new(8),
            req_tx,
            rep_rx,
        )
        .unwrap();
        (s, req_rx, rep_tx)
    }

    #[test]
    fn calibration_rests_moves_by_the_configured_translations_and_hands_over_its_views() {
        let (mut s, requests, replies) = servo();
        let left: Vec<_> = (0..8).map(|i| Vector2::new(0.02 * i as f64, 0.1)).collect();
        let right: Vec<_> = (0..8)
            .map(|i| Vector2::new(0.02 * i as f64 - 0.1, 0.1))
            .collect();
        let mut displacement = Vector3::zeros();
        let mut rests_completed = Vec::new();
        let dt = 1e-3;
        let mut k = 0u64;
        while s.phase() != StereoPhase::Planning {
            assert!(k < 10_000, "the calibration never ended: {:?}", s.phase());
            let now = 1_000_000 + k * 1_000_000;
            let before = s.phase();
            let mut out = LawOutput::default();
            s.step_stereo(now, k + 1, &left, &right, &mut out).unwrap();
            assert_eq!(out.status, Some(ScrewStatus::Calibrating));
            // Pure translations only.
            assert_eq!(&out.screw[3..], &[0.0; 3]);
            displacement += Vector3::new(out.screw[0], out.screw[1], out.screw[2]) * dt;
            if matches!(before, StereoPhase::Resting { .. })
                && !matches!(s.phase(), StereoPhase::Resting { .. })
            {
                rests_completed.push(displacement);
            }
            k += 1;
        }
        // Three rest views: at the start, after t1, after t2 (the moves are t1 then t2 - t1).
        assert_eq!(rests_completed.len(), 3);
        let expected = [
            Vector3::zeros(),
            Vector3::new(0.1, 0.0, 0.0),
            Vector3::new(0.0, 0.08, 0.0),
        ];
        for (got, want) in rests_completed.iter().zip(&expected) {
            // Within one cycle of motion (1 ms at 0.2 m/s).
            assert!((got - want).norm() < 2.5e-4, "{got:?} vs {want:?}");
        }
        let views = requests.try_recv().expect("the views were handed over");
        assert_eq!(views.n_views, 3);
        for v in 0..3 {
            for i in 0..8 {
                assert!((views.left[v][i] - left[i]).norm() < 1e-15);
                assert!((views.right[v][i] - right[i]).norm() < 1e-15);
            }
        }
        // Waiting for the plan: zero screw, Planning.
        let mut out = LawOutput::default();
        s.step_stereo(9e9 as u64, 1, &left, &right, &mut out)
            .unwrap();
        assert_eq!(out.status, Some(ScrewStatus::Planning));
        assert_eq!(out.screw, [0.0; 6]);
        // A failed plan: every later step fails with its reason (the cycle zeroes the screw).
        let mut views = views;
        let failure = ControlError::Planner { reason: "test" };
        views.plan = Some(Err(failure));
        replies.try_send(views).unwrap();
        s.step_stereo(9.001e9 as u64, 2, &left, &right, &mut out)
            .unwrap();
        assert_eq!(s.phase(), StereoPhase::Failed(failure));
        assert_eq!(
            s.step_stereo(9.002e9 as u64, 3, &left, &right, &mut out),
            Err(failure)
        );
    }

    #[test]
    fn non_finite_or_short_features_are_refused() {
        let (mut s, _requests, _replies) = servo();
        let mut left: Vec<_> = (0..8).map(|i| Vector2::new(0.02 * i as f64, 0.1)).collect();
        let right = left.clone();
        let mut out = LawOutput::default();
        assert!(matches!(
            s.step_stereo(1, 1, &left[..7], &right, &mut out),
            Err(ControlError::TooFewFeatures { .. })
        ));
        left[2].y = f64::NAN;
        assert_eq!(
            s.step_stereo(1, 1, &left, &right, &mut out),
            Err(ControlError::NotFinite { index: 2 })
        );
    }
}
