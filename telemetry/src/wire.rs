//! The JSON messages of each MCAP channel and their JSON Schemas (so Foxglove Studio can plot
//! every field). Only the logging thread and offline readers touch this module.
//!
//! JSON has no NaN: a non-finite number is written as `null` and read back as NaN, so an
//! invalid frame (the daemon records what it rejected) survives the round trip.

use serde::{Deserialize, Serialize};
use serde_json::{json, Value};

use crate::record::{SimPoseRecord, StatusRecord, TelemetryRecord};

pub const TOPIC_CYCLE: &str = "/viservo/cycle";
pub const TOPIC_SCREW: &str = "/viservo/screw";
pub const TOPIC_FRAME: &str = "/viservo/frame";
pub const TOPIC_STATUS: &str = "/viservo/status";
pub const TOPIC_SIM_POSE: &str = "/sim/pose";

/// Every topic, in the order the recorder assigns channel slots.
pub const TOPICS: [&str; 5] = [
    TOPIC_CYCLE,
    TOPIC_SCREW,
    TOPIC_FRAME,
    TOPIC_STATUS,
    TOPIC_SIM_POSE,
];

type Num = Option<f64>;

fn num(x: f64) -> Num {
    x.is_finite().then_some(x)
}

fn nums<const N: usize>(xs: [f64; N]) -> [Num; N] {
    xs.map(num)
}

fn unnum(x: Num) -> f64 {
    x.unwrap_or(f64::NAN)
}

fn unnums<const N: usize>(xs: [Num; N]) -> [f64; N] {
    xs.map(unnum)
}

fn ns_to_us(ns: Option<i64>) -> Num {
    ns.map(|n| n as f64 / 1e3)
}

/// One image point with its feature id.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PointMsg {
    pub id: u32,
    pub u: Num,
    pub v: Num,
    pub valid: bool,
}

/// Raw CLOCK_MONOTONIC stamps of a cycle (ns; 0 = stage not reached).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StampsMsg {
    pub deadline_ns: u64,
    pub cycle_start_ns: u64,
    pub receive_ns: u64,
    pub estimation_done_ns: u64,
    pub control_done_ns: u64,
    pub publish_ns: u64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PoseMsg {
    pub theta_u: [Num; 3],
    pub t_over_d: [Num; 3],
    pub normal: [Num; 3],
    pub valid: bool,
}

/// "/viservo/cycle": the stage durations (us, precomputed so Foxglove plots them directly),
/// the partial pose, the task error and the set-points.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CycleMsg {
    pub cycle: u64,
    pub frame_seq: u64,
    pub status: u32,
    pub lateness_us: Num,
    pub receive_us: Num,
    pub estimation_us: Num,
    pub control_us: Num,
    pub publish_us: Num,
    pub compute_us: Num,
    /// Frame capture to cycle start: how old the frame was when the cycle used it.
    pub frame_age_us: Num,
    pub stamps: StampsMsg,
    pub pose: PoseMsg,
    pub error: Vec<Num>,
    pub error_norm: Num,
    pub planned: Vec<PointMsg>,
}

/// "/viservo/screw": the published velocity screw (camera frame).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScrewMsg {
    pub cycle: u64,
    pub frame_seq: u64,
    pub status: u32,
    pub v: [Num; 3],
    pub omega: [Num; 3],
}

/// "/viservo/frame": the frame the cycle used.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrameMsg {
    pub cycle: u64,
    pub seq: u64,
    pub capture_ns: u64,
    pub publish_ns: u64,
    pub points: Vec<PointMsg>,
}

/// "/viservo/status".
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StatusMsg {
    pub stamp_ns: u64,
    pub state: u32,
    pub law: u32,
    pub last_fault: u32,
    pub error_norm: Num,
    pub cycles: u64,
    pub deadline_misses: u64,
    pub over_budget: u64,
    pub frames_skipped: u64,
    /// Absent from recordings made before the field existed: read as 0.
    #[serde(default)]
    pub frame_gaps: u64,
    pub records_dropped: u64,
    pub allocations_in_cycles: u64,
    pub latency_p50_ns: u64,
    pub latency_p99_ns: u64,
    pub latency_max_ns: u64,
}

/// "/sim/pose": the true cMo and, for convenience, the camera centre in the object frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SimPoseMsg {
    pub stamp_ns: u64,
    pub seq: u64,
    pub translation: [Num; 3],
    pub theta_u: [Num; 3],
    pub camera_position: [Num; 3],
}

fn points(rec: &TelemetryRecord, coords: &[[f64; 2]]) -> Vec<PointMsg> {
    (0..rec.point_count())
        .map(|i| PointMsg {
            id: rec.ids[i],
            u: num(coords[i][0]),
            v: num(coords[i][1]),
            valid: rec.is_valid(i),
        })
        .collect()
}

impl CycleMsg {
    pub fn from_record(rec: &TelemetryRecord) -> Self {
        let t = &rec.times;
        let age = (rec.frame_capture_ns != 0 && t.cycle_start_ns != 0)
            .then(|| t.cycle_start_ns as i64 - rec.frame_capture_ns as i64);
        CycleMsg {
            cycle: rec.cycle,
            frame_seq: rec.frame_seq,
            status: rec.status,
            lateness_us: ns_to_us(t.lateness_ns()),
            receive_us: ns_to_us(t.receive_ns()),
            estimation_us: ns_to_us(t.estimation_ns()),
            control_us: ns_to_us(t.control_ns()),
            publish_us: ns_to_us(t.publish_span_ns()),
            compute_us: ns_to_us(t.compute_ns()),
            frame_age_us: ns_to_us(age),
            stamps: StampsMsg {
                deadline_ns: t.deadline_ns,
                cycle_start_ns: t.cycle_start_ns,
                receive_ns: t.receive_ns,
                estimation_done_ns: t.estimation_done_ns,
                control_done_ns: t.control_done_ns,
                publish_ns: t.publish_ns,
            },
            pose: PoseMsg {
                theta_u: nums(rec.pose.theta_u),
                t_over_d: nums(rec.pose.t_over_d),
                normal: nums(rec.pose.normal),
                valid: rec.pose.valid,
            },
            error: rec.error[..rec.error_len()]
                .iter()
                .copied()
                .map(num)
                .collect(),
            error_norm: num(rec.error_norm),
            planned: points(rec, &rec.planned),
        }
    }
}

impl ScrewMsg {
    pub fn from_record(rec: &TelemetryRecord) -> Self {
        let s = rec.screw;
        ScrewMsg {
            cycle: rec.cycle,
            frame_seq: rec.frame_seq,
            status: rec.status,
            v: nums([s[0], s[1], s[2]]),
            omega: nums([s[3], s[4], s[5]]),
        }
    }

    pub fn screw(&self) -> [f64; 6] {
        let [a, b, c] = unnums(self.v);
        let [d, e, f] = unnums(self.omega);
        [a, b, c, d, e, f]
    }
}

impl FrameMsg {
    pub fn from_record(rec: &TelemetryRecord) -> Self {
        FrameMsg {
            cycle: rec.cycle,
            seq: rec.frame_seq,
            capture_ns: rec.frame_capture_ns,
            publish_ns: rec.frame_publish_ns,
            points: points(rec, &rec.measured),
        }
    }
}

impl PointMsg {
    pub fn uv(&self) -> [f64; 2] {
        [unnum(self.u), unnum(self.v)]
    }
}

impl From<&StatusRecord> for StatusMsg {
    fn from(s: &StatusRecord) -> Self {
        StatusMsg {
            stamp_ns: s.stamp_ns,
            state: s.state,
            law: s.law,
            last_fault: s.last_fault,
            error_norm: num(s.error_norm),
            cycles: s.cycles,
            deadline_misses: s.deadline_misses,
            over_budget: s.over_budget,
            frames_skipped: s.frames_skipped,
            frame_gaps: s.frame_gaps,
            records_dropped: s.records_dropped,
            allocations_in_cycles: s.allocations_in_cycles,
            latency_p50_ns: s.latency_p50_ns,
            latency_p99_ns: s.latency_p99_ns,
            latency_max_ns: s.latency_max_ns,
        }
    }
}

impl From<&StatusMsg> for StatusRecord {
    fn from(s: &StatusMsg) -> Self {
        StatusRecord {
            stamp_ns: s.stamp_ns,
            state: s.state,
            law: s.law,
            last_fault: s.last_fault,
            error_norm: unnum(s.error_norm),
            cycles: s.cycles,
            deadline_misses: s.deadline_misses,
            over_budget: s.over_budget,
            frames_skipped: s.frames_skipped,
            frame_gaps: s.frame_gaps,
            records_dropped: s.records_dropped,
            allocations_in_cycles: s.allocations_in_cycles,
            latency_p50_ns: s.latency_p50_ns,
            latency_p99_ns: s.latency_p99_ns,
            latency_max_ns: s.latency_max_ns,
        }
    }
}

impl From<&SimPoseRecord> for SimPoseMsg {
    fn from(p: &SimPoseRecord) -> Self {
        SimPoseMsg {
            stamp_ns: p.stamp_ns,
            seq: p.seq,
            translation: nums(p.translation),
            theta_u: nums(p.theta_u),
            camera_position: nums(p.camera_position_in_object()),
        }
    }
}

impl From<&SimPoseMsg> for SimPoseRecord {
    fn from(p: &SimPoseMsg) -> Self {
        SimPoseRecord {
            stamp_ns: p.stamp_ns,
            seq: p.seq,
            translation: unnums(p.translation),
            theta_u: unnums(p.theta_u),
        }
    }
}

/// Rebuilds the servo-side record from the three messages one cycle wrote.
pub fn record_from_messages(c: &CycleMsg, s: &ScrewMsg, f: &FrameMsg) -> TelemetryRecord {
    let mut rec = TelemetryRecord::EMPTY;
    rec.cycle = c.cycle;
    rec.frame_seq = c.frame_seq;
    rec.frame_capture_ns = f.capture_ns;
    rec.frame_publish_ns = f.publish_ns;
    rec.times.deadline_ns = c.stamps.deadline_ns;
    rec.times.cycle_start_ns = c.stamps.cycle_start_ns;
    rec.times.receive_ns = c.stamps.receive_ns;
    rec.times.estimation_done_ns = c.stamps.estimation_done_ns;
    rec.times.control_done_ns = c.stamps.control_done_ns;
    rec.times.publish_ns = c.stamps.publish_ns;
    rec.pose.theta_u = unnums(c.pose.theta_u);
    rec.pose.t_over_d = unnums(c.pose.t_over_d);
    rec.pose.normal = unnums(c.pose.normal);
    rec.pose.valid = c.pose.valid;
    let n_err = c.error.len().min(rec.error.len());
    for (dst, src) in rec.error.iter_mut().zip(&c.error[..n_err]) {
        *dst = unnum(*src);
    }
    rec.error_dim = n_err as u32;
    rec.error_norm = unnum(c.error_norm);
    rec.screw = s.screw();
    rec.status = s.status;
    let n = f.points.len().min(rec.ids.len());
    rec.n_points = n as u32;
    for (i, p) in f.points[..n].iter().enumerate() {
        rec.ids[i] = p.id;
        rec.measured[i] = p.uv();
        if p.valid {
            rec.valid_mask |= 1u64 << i;
        }
    }
    for (i, p) in c.planned.iter().take(n).enumerate() {
        rec.planned[i] = p.uv();
    }
    rec
}

fn nullable_number() -> Value {
    json!({ "type": ["number", "null"] })
}

fn vec3(description: &str) -> Value {
    json!({ "type": "array", "items": nullable_number(), "minItems": 3, "maxItems": 3,
            "description": description })
}

fn point_schema() -> Value {
    json!({ "type": "object", "properties": {
        "id": { "type": "integer" }, "u": nullable_number(), "v": nullable_number(),
        "valid": { "type": "boolean" } } })
}

fn object(title: &str, properties: Value) -> Value {
    json!({ "$schema": "https://json-schema.org/draft/2020-12/schema", "title": title,
            "type": "object", "properties": properties })
}

/// The JSON Schema of `topic`'s messages (schema name, schema text).
pub fn schema_for(topic: &str) -> Option<(&'static str, Value)> {
    let int = || json!({ "type": "integer" });
    let us = |d: &str| json!({ "type": ["number", "null"], "description": d });
    Some(match topic {
        TOPIC_CYCLE => (
            "viservo.Cycle",
            object(
                "viservo.Cycle",
                json!({
                    "cycle": int(), "frame_seq": int(), "status": int(),
                    "lateness_us": us("cycle start - deadline"),
                    "receive_us": us("cycle start -> frame taken"),
                    "estimation_us": us("frame taken -> partial pose"),
                    "control_us": us("partial pose -> screw"),
                    "publish_us": us("screw -> published"),
                    "compute_us": us("cycle start -> published"),
                    "frame_age_us": us("frame capture -> cycle start"),
                    "stamps": { "type": "object", "description": "CLOCK_MONOTONIC ns, 0 = not reached" },
                    "pose": { "type": "object", "properties": {
                        "theta_u": vec3("rotation cRc* as theta-u (rad)"),
                        "t_over_d": vec3("translation over d*"),
                        "normal": vec3("plane normal n*"),
                        "valid": { "type": "boolean" } } },
                    "error": { "type": "array", "items": nullable_number() },
                    "error_norm": nullable_number(),
                    "planned": { "type": "array", "items": point_schema() }
                }),
            ),
        ),
        TOPIC_SCREW => (
            "viservo.Screw",
            object(
                "viservo.Screw",
                json!({ "cycle": int(), "frame_seq": int(), "status": int(),
                        "v": vec3("linear velocity (m/s), camera frame"),
                        "omega": vec3("angular velocity (rad/s), camera frame") }),
            ),
        ),
        TOPIC_FRAME => (
            "viservo.Frame",
            object(
                "viservo.Frame",
                json!({ "cycle": int(), "seq": int(), "capture_ns": int(), "publish_ns": int(),
                        "points": { "type": "array", "items": point_schema() } }),
            ),
        ),
        TOPIC_STATUS => (
            "viservo.Status",
            object(
                "viservo.Status",
                json!({ "stamp_ns": int(), "state": int(), "law": int(), "last_fault": int(),
                        "error_norm": nullable_number(), "cycles": int(),
                        "deadline_misses": int(), "over_budget": int(),
                        "frames_skipped": int(),
                        "frame_gaps": { "type": "integer",
                            "description": "frame mode: gaps of the frame stream (the source's lateness), apart from deadline_misses" },
                        "records_dropped": int(),
                        "allocations_in_cycles": int(), "latency_p50_ns": int(),
                        "latency_p99_ns": int(), "latency_max_ns": int() }),
            ),
        ),
        TOPIC_SIM_POSE => (
            "viservo.SimPose",
            object(
                "viservo.SimPose",
                json!({ "stamp_ns": int(), "seq": int(),
                        "translation": vec3("cMo translation (m)"),
                        "theta_u": vec3("cMo rotation as theta-u (rad)"),
                        "camera_position": vec3("camera centre in the object frame (m)") }),
            ),
        ),
        _ => return None,
    })
}
