//! The simulator's services (implemented by `viservo-sim`; the wire types live here so every
//! process shares one definition): a control request-response and the true-pose pub-sub.

use iceoryx2::prelude::ZeroCopySend;

use crate::frame::FeatureFrame;
use crate::text;
use crate::{wire_enum, MAX_CAMERAS, PROTOCOL_VERSION, REASON_LEN};

/// A rigid transform as translation (m) + theta-u (rad), ViSP's (t, theta-u) convention.
/// For a single camera it is cMo (the object in the camera frame, as `initial_pose` in
/// FORMAT.md); for the stereo rig it is eMo (the object in the end-effector frame).
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("viservo::PoseWire")]
#[repr(C)]
pub struct PoseWire {
    pub translation: [f64; 3],
    pub theta_u: [f64; 3],
}

impl PoseWire {
    /// True when every component is finite.
    pub fn is_finite(&self) -> bool {
        self.translation
            .iter()
            .chain(self.theta_u.iter())
            .all(|v| v.is_finite())
    }
}

/// What a [`SimControlRequest`] asks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum SimOp {
    /// Render the view of every camera at the current pose (teaching a goal).
    RenderCurrent = 1,
    /// Render the view at `pose` without moving.
    RenderAtPose = 2,
    /// Teleport to `pose` (demo and tests).
    SetPose = 3,
    /// Report the true pose (tests and plots only; the daemon never asks).
    GetPose = 4,
}

wire_enum!(SimOp { RenderCurrent = 1, RenderAtPose = 2, SetPose = 3, GetPose = 4 });

/// A request to the sim's control service.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("viservo::SimControlRequest")]
#[repr(C)]
pub struct SimControlRequest {
    pub version: u32,
    /// [`SimOp`].
    pub op: u32,
    /// Pose for RenderAtPose and SetPose.
    pub pose: PoseWire,
}

impl SimControlRequest {
    pub const fn new(op: SimOp, pose: PoseWire) -> Self {
        Self {
            version: PROTOCOL_VERSION,
            op: op as u32,
            pose,
        }
    }

    pub const fn op(&self) -> Option<SimOp> {
        SimOp::from_u32(self.op)
    }
}

/// The sim's answer.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("viservo::SimControlResponse")]
#[repr(C)]
pub struct SimControlResponse {
    pub version: u32,
    /// The request's op, echoed.
    pub op: u32,
    /// 1 done, 0 refused (see `reason`).
    pub ok: u32,
    /// Used slots of `frames` (render ops: one per camera).
    pub n_frames: u32,
    pub reason: [u8; REASON_LEN],
    /// The true pose after the op (every op).
    pub pose: PoseWire,
    /// Rendered views (render ops), camera id 0 first.
    pub frames: [FeatureFrame; MAX_CAMERAS],
}

impl SimControlResponse {
    /// A successful answer with no frames.
    pub fn ok(op: u32, pose: PoseWire) -> Self {
        Self {
            version: PROTOCOL_VERSION,
            op,
            ok: 1,
            n_frames: 0,
            reason: [0; REASON_LEN],
            pose,
            frames: [FeatureFrame::EMPTY; MAX_CAMERAS],
        }
    }

    /// A refusal with a reason.
    pub fn refused(op: u32, reason: &str) -> Self {
        let mut r = Self::ok(op, PoseWire::default());
        r.ok = 0;
        r.reason = text::encode_lossy(reason);
        r
    }

    pub fn reason(&self) -> &str {
        text::decode_lossy(&self.reason)
    }

    /// The rendered frames, clamped to the capacity.
    pub fn frames(&self) -> &[FeatureFrame] {
        &self.frames[..(self.n_frames as usize).min(MAX_CAMERAS)]
    }
}

/// The sim's true pose, published at its integration rate with history 1.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("viservo::SimTruePose")]
#[repr(C)]
pub struct SimTruePose {
    pub version: u32,
    pub _reserved: u32,
    /// Increases by one per published pose.
    pub sequence: u64,
    /// CLOCK_MONOTONIC ns of the pose.
    pub stamp_ns: u64,
    /// cMo (single camera) or eMo (rig), see [`PoseWire`].
    pub pose: PoseWire,
    /// The screw the sim is applying (after its watchdog: zero when stopped).
    pub applied_screw: [f64; 6],
}

impl SimTruePose {
    pub const fn new(sequence: u64, stamp_ns: u64, pose: PoseWire) -> Self {
        Self {
            version: PROTOCOL_VERSION,
            _reserved: 0,
            sequence,
            stamp_ns,
            pose,
            applied_screw: [0.0; 6],
        }
    }
}
