//! The servo cycle without IPC: frame in -> screw out. The runtime feeds it the newest frame
//! (or none), stamps and publishes its screw; tests drive it directly.
//!
//! Safety rules (every cycle, until valid frames return): no task -> `NoGoal`/`Stopped`; no
//! frame younger than the timeout -> `StaleFrame`; a malformed frame -> `InvalidFrame`; goal
//! ids missing from the frame -> `UnknownIds`; a goal point flagged invalid -> `TooFewPoints`;
//! estimation or law failure -> `EstimationFailed`/`ControlFailed`. Each of these publishes an
//! all-zero screw. Nothing here allocates, locks, logs or blocks.

use nalgebra::Vector2;
use viservo_control::ControlError;
use viservo_protocol::screw::SCREW_FLAG_SATURATED;
use viservo_protocol::{
    FeatureFrame, ScrewStatus, VelocityScrew, MAX_FRAME_POINTS, PROTOCOL_VERSION,
};
use viservo_telemetry::TelemetryRecord;

use crate::convergence::ImageErrorFilter;
use crate::task::{LawOutput, Task};

/// What the runtime tells the cycle.
#[derive(Debug, Clone, Copy)]
pub struct CycleInput<'a> {
    /// When the cycle was due (clock deadline, or the frame's arrival in frame mode).
    pub deadline_ns: u64,
    /// When it started.
    pub cycle_start_ns: u64,
    /// When the newest frame had been taken (equal to the start when none).
    pub receive_ns: u64,
    /// The newest frame received since the previous cycle, if any.
    pub frame: Option<&'a FeatureFrame>,
    /// The daemon is exiting: publish the final zero screw.
    pub shutting_down: bool,
}

/// Fixed settings of the cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CycleSettings {
    /// A frame older than this (since it was received) is stale.
    pub frame_timeout_ns: u64,
    /// The camera whose frames are used; frames of other cameras are ignored.
    pub camera_id: u32,
    /// Time constant (s) of the low-pass on each goal point's image error that the
    /// convergence test and the screw's `image_error_px` read (`crate::convergence`); 0 = the
    /// errors as measured.
    pub convergence_filter_s: f64,
}

/// Why the cycle's frame is unusable, before any law runs.
fn check_frame(frame: &FeatureFrame) -> Result<(), ScrewStatus> {
    if frame.version != PROTOCOL_VERSION || frame.n_points as usize > MAX_FRAME_POINTS {
        return Err(ScrewStatus::InvalidFrame);
    }
    let points = frame.points();
    for (i, p) in points.iter().enumerate() {
        if p.is_valid() && !(p.u.is_finite() && p.v.is_finite()) {
            return Err(ScrewStatus::InvalidFrame);
        }
        if points[..i].iter().any(|q| q.id == p.id) {
            return Err(ScrewStatus::InvalidFrame);
        }
    }
    Ok(())
}

/// The servo state carried from cycle to cycle.
pub struct ServoCycle {
    settings: CycleSettings,
    task: Option<Box<Task>>,
    stopped: bool,
    /// The newest frame of our camera and when it was received (0 = never).
    held: FeatureFrame,
    held_receive_ns: u64,
    sequence: u64,
    current: [Vector2<f64>; MAX_FRAME_POINTS],
    law_out: LawOutput,
    /// When the law (estimation inside it) returned this cycle (0 = it did not run).
    estimation_done_ns: u64,
    /// The newest frame of the rig's other camera (stereo tasks) and when it was received.
    held_second: FeatureFrame,
    held_second_receive_ns: u64,
    current_second: [Vector2<f64>; MAX_FRAME_POINTS],
    /// This cycle's image error of each goal point (measured - goal, pixels), per camera.
    errors_px: [[[f64; 2]; MAX_FRAME_POINTS]; 2],
    /// Those errors low-passed: what the convergence test reads.
    image_error: ImageErrorFilter,
    /// Its largest error this cycle (0 when no law ran): the screw's `image_error_px`.
    image_error_px: f64,
}

impl ServoCycle {
    pub fn new(settings: CycleSettings) -> Self {
        Self {
            settings,
            task: None,
            stopped: false,
            held: FeatureFrame::EMPTY,
            held_receive_ns: 0,
            sequence: 0,
            current: [Vector2::zeros(); MAX_FRAME_POINTS],
            law_out: LawOutput::default(),
            estimation_done_ns: 0,
            held_second: FeatureFrame::EMPTY,
            held_second_receive_ns: 0,
            current_second: [Vector2::zeros(); MAX_FRAME_POINTS],
            errors_px: [[[0.0; 2]; MAX_FRAME_POINTS]; 2],
            image_error: ImageErrorFilter::new(settings.convergence_filter_s),
            image_error_px: 0.0,
        }
    }

    /// Keeps a frame of the stereo rig's other camera (any camera id but the served one),
    /// taken at `receive_ns`; only a stereo task reads it. Call before [`ServoCycle::step`].
    pub fn observe_second(&mut self, frame: &FeatureFrame, receive_ns: u64) {
        if frame.camera_id != self.settings.camera_id {
            self.held_second = *frame;
            self.held_second_receive_ns = receive_ns;
        }
    }

    /// Swaps in a new task (between cycles); returns the old one so the caller can drop it off
    /// the servo thread.
    pub fn set_task(&mut self, task: Box<Task>) -> Option<Box<Task>> {
        self.stopped = false;
        self.image_error.reset();
        self.task.replace(task)
    }

    /// Drops the goal: zero screws with `Stopped` until a new task arrives.
    pub fn stop(&mut self) -> Option<Box<Task>> {
        self.stopped = true;
        self.image_error.reset();
        self.task.take()
    }

    pub fn task(&self) -> Option<&Task> {
        self.task.as_deref()
    }

    /// One cycle: fills `screw` (all fields but `publish_ns`, which the publisher stamps) and
    /// `record` (all but `times.publish_ns`). Returns the status.
    pub fn step(
        &mut self,
        input: &CycleInput<'_>,
        screw: &mut VelocityScrew,
        record: &mut TelemetryRecord,
    ) -> ScrewStatus {
        if let Some(f) = input.frame {
            if f.camera_id == self.settings.camera_id {
                self.held = *f;
                self.held_receive_ns = input.receive_ns;
            }
        }
        self.sequence += 1;
        *screw = VelocityScrew::zero(ScrewStatus::Ok);
        screw.sequence = self.sequence;
        screw.cycle_start_ns = input.cycle_start_ns;
        screw.receive_ns = input.receive_ns;
        *record = TelemetryRecord::EMPTY;
        record.cycle = self.sequence;
        record.times.deadline_ns = input.deadline_ns;
        record.times.cycle_start_ns = input.cycle_start_ns;
        record.times.receive_ns = input.receive_ns;
        if self.held_receive_ns != 0 {
            screw.frame_sequence = self.held.sequence;
            screw.frame_capture_ns = self.held.capture_ns;
            screw.frame_publish_ns = self.held.publish_ns;
            record.frame_seq = self.held.sequence;
            record.frame_capture_ns = self.held.capture_ns;
            record.frame_publish_ns = self.held.publish_ns;
        }
        let status = self.run(input);
        if status.forces_zero() {
            screw.screw = [0.0; 6];
        } else {
            screw.screw = self.law_out.screw;
            screw.error_norm = self.law_out.error_norm;
            screw.image_error_px = self.image_error_px;
            if self.law_out.saturated {
                screw.flags |= SCREW_FLAG_SATURATED;
            }
        }
        let done = viservo_protocol::monotonic_ns();
        screw.status = status.as_u32();
        screw.goal_id = self.task.as_ref().map_or(0, |t| t.goal_id);
        screw.estimation_done_ns = self.estimation_done_ns;
        screw.control_done_ns = done;
        self.fill_record(screw, record);
        status
    }

    /// The decision chain of the module comment; leaves the law's result in `law_out`.
    fn run(&mut self, input: &CycleInput<'_>) -> ScrewStatus {
        self.law_out = LawOutput::default();
        self.estimation_done_ns = 0;
        self.image_error_px = 0.0;
        if input.shutting_down {
            return ScrewStatus::ShuttingDown;
        }
        let Some(task) = self.task.as_deref_mut() else {
            return if self.stopped {
                ScrewStatus::Stopped
            } else {
                ScrewStatus::NoGoal
            };
        };
        if self.held_receive_ns == 0
            || input.cycle_start_ns.saturating_sub(self.held_receive_ns)
                > self.settings.frame_timeout_ns
        {
            return ScrewStatus::StaleFrame;
        }
        if let Err(status) = check_frame(&self.held) {
            return status;
        }
        let points = self.held.points();
        for (i, &id) in task.ids().iter().enumerate() {
            let Some(p) = points.iter().find(|p| p.id == id) else {
                return ScrewStatus::UnknownIds;
            };
            if !p.is_valid() {
                return ScrewStatus::TooFewPoints;
            }
            self.current[i] = task.camera.pixel_to_normalized(&Vector2::new(p.u, p.v));
            let goal = task.goal_px[i];
            self.errors_px[0][i] = [p.u - goal[0], p.v - goal[1]];
        }
        let n = task.n;
        self.image_error
            .update(0, self.held_receive_ns, &self.errors_px[0][..n]);
        let result = match task.second {
            None => task.step(input.cycle_start_ns, &self.current[..n], &mut self.law_out),
            Some((second_id, second_camera)) => {
                // A stereo task: the other camera's frame obeys the same rules.
                if self.held_second_receive_ns == 0
                    || self.held_second.camera_id != second_id
                    || input
                        .cycle_start_ns
                        .saturating_sub(self.held_second_receive_ns)
                        > self.settings.frame_timeout_ns
                {
                    return ScrewStatus::StaleFrame;
                }
                if let Err(status) = check_frame(&self.held_second) {
                    return status;
                }
                let points = self.held_second.points();
                for (i, &id) in task.ids().iter().enumerate() {
                    let Some(p) = points.iter().find(|p| p.id == id) else {
                        return ScrewStatus::UnknownIds;
                    };
                    if !p.is_valid() {
                        return ScrewStatus::TooFewPoints;
                    }
                    self.current_second[i] =
                        second_camera.pixel_to_normalized(&Vector2::new(p.u, p.v));
                    let goal = task.goal_second_px[i];
                    self.errors_px[1][i] = [p.u - goal[0], p.v - goal[1]];
                }
                self.image_error
                    .update(1, self.held_second_receive_ns, &self.errors_px[1][..n]);
                task.step_stereo(
                    input.cycle_start_ns,
                    self.held.sequence,
                    &self.current[..n],
                    &self.current_second[..n],
                    &mut self.law_out,
                )
            }
        };
        // The pipeline estimates and runs the law in one call; the law itself is a few
        // microseconds of the cycle, so this stamp closes "estimation".
        self.estimation_done_ns = viservo_protocol::monotonic_ns();
        match result {
            Ok(()) => {}
            Err(ControlError::Geometry(_)) => return ScrewStatus::EstimationFailed,
            Err(ControlError::TooFewFeatures { .. }) => return ScrewStatus::TooFewPoints,
            Err(_) => return ScrewStatus::ControlFailed,
        }
        let out = &self.law_out;
        if !out.screw.iter().all(|c| c.is_finite()) || !out.error_norm.is_finite() {
            // A law must never make the robot move on a NaN.
            return ScrewStatus::ControlFailed;
        }
        let cameras = if task.second.is_some() { 2 } else { 1 };
        self.image_error_px = self.image_error.max_px(cameras);
        if let Some(status) = out.status {
            return status;
        }
        if self.image_error_px.is_finite() && self.image_error_px < task.convergence_px {
            ScrewStatus::Converged
        } else {
            ScrewStatus::Ok
        }
    }

    fn fill_record(&self, screw: &VelocityScrew, record: &mut TelemetryRecord) {
        record.times.estimation_done_ns = screw.estimation_done_ns;
        record.times.control_done_ns = screw.control_done_ns;
        record.status = screw.status;
        record.screw = screw.screw;
        record.error_norm = screw.error_norm;
        let out = &self.law_out;
        if out.pose_valid {
            record.pose.theta_u = out.theta_u;
            record.pose.t_over_d = out.t_over_d;
            record.pose.normal = out.normal;
            record.pose.valid = true;
            record.error = out.error;
            record.error_dim = out.error_dim;
        }
        let Some(task) = self.task.as_deref() else {
            return;
        };
        let points = if self.held_receive_ns != 0 {
            self.held.points()
        } else {
            &[]
        };
        record.n_points = task.n as u32;
        for (i, &id) in task.ids().iter().enumerate() {
            record.ids[i] = id;
            record.planned[i] = task.planned_px(i);
            if let Some(p) = points.iter().find(|p| p.id == id) {
                record.measured[i] = [p.u, p.v];
                if p.is_valid() {
                    record.valid_mask |= 1u64 << i;
                }
            }
        }
    }
}
