//! The fixed-size, `Copy` records the servo side hands to the logging thread.
//!
//! The servo thread fills a [`TelemetryRecord`] on the stack each cycle and sends it through a
//! bounded channel; nothing here allocates. The logging thread passes it to the
//! [`crate::Recorder`], which is the only place that turns records into (allocated) JSON.

/// How many points a record carries: the protocol's feature-frame capacity (64), so a frame
/// always fits. Point `i` of `measured`, `planned` and `ids` is the same physical feature.
pub const TELEMETRY_MAX_POINTS: usize = 64;

/// Dimension of the stored task error. The 2.5D law's error is 6-dimensional (Malis eq. 22);
/// an image-based law's error (2N) is not stored here because it is `measured - planned`,
/// which the record already holds point by point.
pub const TELEMETRY_ERROR_DIM: usize = 6;

/// CLOCK_MONOTONIC instants (ns) of one cycle's stages; 0 means "stage not reached" (e.g. the
/// cycle stopped at a stale frame and never estimated).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct StageTimes {
    /// When the cycle was due: the clock deadline (clock mode) or the frame's arrival (frame mode).
    pub deadline_ns: u64,
    /// When the cycle actually started (after the wake-up).
    pub cycle_start_ns: u64,
    /// When the newest frame had been taken from the subscriber.
    pub receive_ns: u64,
    /// When the partial pose (homography decomposition) was available.
    pub estimation_done_ns: u64,
    /// When the control law had produced the screw.
    pub control_done_ns: u64,
    /// When the screw had been handed to iceoryx2.
    pub publish_ns: u64,
}

/// Signed difference `later - earlier` in ns, or `None` when either stage was not reached.
fn span_ns(earlier: u64, later: u64) -> Option<i64> {
    if earlier == 0 || later == 0 {
        return None;
    }
    Some(later as i64 - earlier as i64)
}

impl StageTimes {
    /// Wake-up lateness: cycle start minus deadline.
    pub fn lateness_ns(&self) -> Option<i64> {
        span_ns(self.deadline_ns, self.cycle_start_ns)
    }
    /// Cycle start to frame taken.
    pub fn receive_ns(&self) -> Option<i64> {
        span_ns(self.cycle_start_ns, self.receive_ns)
    }
    /// Frame taken to partial pose estimated.
    pub fn estimation_ns(&self) -> Option<i64> {
        span_ns(self.receive_ns, self.estimation_done_ns)
    }
    /// Estimation done to screw computed.
    pub fn control_ns(&self) -> Option<i64> {
        span_ns(self.estimation_done_ns, self.control_done_ns)
    }
    /// Screw computed to screw published.
    pub fn publish_span_ns(&self) -> Option<i64> {
        span_ns(self.control_done_ns, self.publish_ns)
    }
    /// The daemon's own work: cycle start to publish.
    pub fn compute_ns(&self) -> Option<i64> {
        span_ns(self.cycle_start_ns, self.publish_ns)
    }
}

/// The partial pose the 2.5D law estimates from the homography (Malis Sec. 3):
/// the rotation cRc* as theta-u, the translation scaled by the unknown depth t/d*, and the
/// plane normal n* (all in the camera frames Malis uses).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PartialPose {
    pub theta_u: [f64; 3],
    pub t_over_d: [f64; 3],
    pub normal: [f64; 3],
    /// False when the cycle produced no estimate (the other fields are then zero).
    pub valid: bool,
}

/// Everything one servo cycle did, for the logging thread. Fixed size (about 2.6 KiB), `Copy`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TelemetryRecord {
    /// The daemon's cycle counter.
    pub cycle: u64,
    /// Sequence number of the frame the cycle used.
    pub frame_seq: u64,
    /// CLOCK_MONOTONIC instant the frame was captured (ns).
    pub frame_capture_ns: u64,
    /// CLOCK_MONOTONIC instant the frame was published by its source (ns).
    pub frame_publish_ns: u64,
    pub times: StageTimes,
    pub pose: PartialPose,
    /// The task error; `error_dim` components are meaningful (6 for the 2.5D law).
    pub error: [f64; TELEMETRY_ERROR_DIM],
    pub error_dim: u32,
    /// Norm of the full task error (for image-based laws the norm of the 2N image error).
    pub error_norm: f64,
    /// The published velocity screw in the camera frame: v (m/s) then omega (rad/s).
    pub screw: [f64; 6],
    /// The status code carried by the screw (the protocol's status enum as u32).
    pub status: u32,
    /// How many entries of `ids`, `measured` and `planned` are meaningful.
    pub n_points: u32,
    /// Bit i set: measured point i was valid in the frame.
    pub valid_mask: u64,
    pub ids: [u32; TELEMETRY_MAX_POINTS],
    /// The measured image points (pixels) of the frame used.
    pub measured: [[f64; 2]; TELEMETRY_MAX_POINTS],
    /// The set-points s*(t) of this cycle (the planned trajectory, or the goal without planner;
    /// NaN while none is tracked, e.g. a stereo task's calibration).
    pub planned: [[f64; 2]; TELEMETRY_MAX_POINTS],
}

impl TelemetryRecord {
    /// An all-zero record (no points, invalid pose), to be filled in place.
    pub const EMPTY: TelemetryRecord = TelemetryRecord {
        cycle: 0,
        frame_seq: 0,
        frame_capture_ns: 0,
        frame_publish_ns: 0,
        times: StageTimes {
            deadline_ns: 0,
            cycle_start_ns: 0,
            receive_ns: 0,
            estimation_done_ns: 0,
            control_done_ns: 0,
            publish_ns: 0,
        },
        pose: PartialPose {
            theta_u: [0.0; 3],
            t_over_d: [0.0; 3],
            normal: [0.0; 3],
            valid: false,
        },
        error: [0.0; TELEMETRY_ERROR_DIM],
        error_dim: 0,
        error_norm: 0.0,
        screw: [0.0; 6],
        status: 0,
        n_points: 0,
        valid_mask: 0,
        ids: [0; TELEMETRY_MAX_POINTS],
        measured: [[0.0; 2]; TELEMETRY_MAX_POINTS],
        planned: [[0.0; 2]; TELEMETRY_MAX_POINTS],
    };

    /// Number of meaningful points, clamped to the capacity (a corrupt count never indexes
    /// out of bounds).
    pub fn point_count(&self) -> usize {
        (self.n_points as usize).min(TELEMETRY_MAX_POINTS)
    }

    /// Number of meaningful error components, clamped to [`TELEMETRY_ERROR_DIM`].
    pub fn error_len(&self) -> usize {
        (self.error_dim as usize).min(TELEMETRY_ERROR_DIM)
    }

    /// Whether measured point `i` was valid.
    pub fn is_valid(&self, i: usize) -> bool {
        i < TELEMETRY_MAX_POINTS && self.valid_mask & (1u64 << i) != 0
    }

    /// The instant this record is logged at: publish, else cycle start, else frame capture.
    pub fn log_time_ns(&self) -> u64 {
        [
            self.times.publish_ns,
            self.times.cycle_start_ns,
            self.frame_capture_ns,
        ]
        .into_iter()
        .find(|&t| t != 0)
        .unwrap_or(0)
    }
}

impl Default for TelemetryRecord {
    fn default() -> Self {
        Self::EMPTY
    }
}

/// The daemon's periodic status (written at the status rate, e.g. 10 Hz, never per cycle).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StatusRecord {
    /// CLOCK_MONOTONIC instant of the snapshot (ns).
    pub stamp_ns: u64,
    /// The daemon's state (the protocol's state enum as u32).
    pub state: u32,
    /// The active law (the protocol's law enum as u32).
    pub law: u32,
    /// The last fault (the protocol's status code as u32; 0 = none).
    pub last_fault: u32,
    pub error_norm: f64,
    pub cycles: u64,
    pub deadline_misses: u64,
    pub over_budget: u64,
    pub frames_skipped: u64,
    /// Frame mode: gaps of the frame stream (the source late or silent for more than a
    /// period), counted apart from the daemon's own deadline misses.
    pub frame_gaps: u64,
    /// Telemetry records the servo thread could not hand over (channel full).
    pub records_dropped: u64,
    /// Heap allocations counted on the servo thread inside cycles (should stay 0).
    pub allocations_in_cycles: u64,
    pub latency_p50_ns: u64,
    pub latency_p99_ns: u64,
    pub latency_max_ns: u64,
}

/// The simulator's true pose cMo (ViSP convention: the object frame seen from the camera),
/// for plots and tests only; the daemon never sees it.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SimPoseRecord {
    /// CLOCK_MONOTONIC instant of the pose (ns).
    pub stamp_ns: u64,
    /// The sim's step counter.
    pub seq: u64,
    /// Translation of cMo (m).
    pub translation: [f64; 3],
    /// Rotation of cMo as theta-u (rad).
    pub theta_u: [f64; 3],
}

impl SimPoseRecord {
    /// The camera centre in the object frame, -R^T t (R = exp([theta u]x), Rodrigues).
    pub fn camera_position_in_object(&self) -> [f64; 3] {
        let r = rotation_from_theta_u(self.theta_u);
        let t = self.translation;
        let mut c = [0.0; 3];
        for (j, cj) in c.iter_mut().enumerate() {
            *cj = -(r[0][j] * t[0] + r[1][j] * t[1] + r[2][j] * t[2]);
        }
        c
    }
}

/// Rodrigues' formula R = I + sin(th)[u]x + (1 - cos(th))[u]x^2, row-major.
fn rotation_from_theta_u(w: [f64; 3]) -> [[f64; 3]; 3] {
    let th = (w[0] * w[0] + w[1] * w[1] + w[2] * w[2]).sqrt();
    if th < 1e-12 {
        // First order: R = I + [w]x (exact enough below 1e-12 rad).
        return [[1.0, -w[2], w[1]], [w[2], 1.0, -w[0]], [-w[1], w[0], 1.0]];
    }
    let u = [w[0] / th, w[1] / th, w[2] / th];
    let (s, c) = th.sin_cos();
    let k = 1.0 - c;
    [
        [
            c + u[0] * u[0] * k,
            u[0] * u[1] * k - u[2] * s,
            u[0] * u[2] * k + u[1] * s,
        ],
        [
            u[1] * u[0] * k + u[2] * s,
            c + u[1] * u[1] * k,
            u[1] * u[2] * k - u[0] * s,
        ],
        [
            u[2] * u[0] * k - u[1] * s,
            u[2] * u[1] * k + u[0] * s,
            c + u[2] * u[2] * k,
        ],
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stage_spans_are_none_when_a_stage_was_not_reached() {
        let t = StageTimes {
            deadline_ns: 1_000,
            cycle_start_ns: 1_200,
            receive_ns: 1_500,
            estimation_done_ns: 0,
            control_done_ns: 0,
            publish_ns: 2_000,
        };
        assert_eq!(t.lateness_ns(), Some(200));
        assert_eq!(t.receive_ns(), Some(300));
        assert_eq!(t.estimation_ns(), None);
        assert_eq!(t.control_ns(), None);
        assert_eq!(t.compute_ns(), Some(800));
    }

    #[test]
    fn camera_position_of_a_rotated_pose_matches_hand_computation() {
        // cMo: object 1 m in front, camera rotated 90 deg about y. R = Ry(90):
        // [[0,0,1],[0,1,0],[-1,0,0]]; c = -R^T t with t = (0,0,1) -> -(R^T t) = -(-1,0,0).
        let p = SimPoseRecord {
            translation: [0.0, 0.0, 1.0],
            theta_u: [0.0, std::f64::consts::FRAC_PI_2, 0.0],
            ..Default::default()
        };
        let c = p.camera_position_in_object();
        let expected = [1.0, 0.0, 0.0];
        for k in 0..3 {
            assert!((c[k] - expected[k]).abs() < 1e-12, "{c:?}");
        }
    }

    #[test]
    fn point_count_is_clamped_to_capacity() {
        let r = TelemetryRecord {
            n_points: 10_000,
            ..TelemetryRecord::EMPTY
        };
        assert_eq!(r.point_count(), TELEMETRY_MAX_POINTS);
        assert!(!r.is_valid(TELEMETRY_MAX_POINTS));
    }
}
