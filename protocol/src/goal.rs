//! Goal request-response: set a goal from points with ids, stop, and the goal library
//! (list/add/show/remove/activate by name). Teach / at-pose goals are resolved by the client
//! through the sim, so the daemon only ever receives points.

use iceoryx2::prelude::ZeroCopySend;

use crate::error::ProtocolError;
use crate::frame::FeaturePoint;
use crate::text;
use crate::{
    wire_enum, MAX_FRAME_POINTS, MAX_LIST_NAMES, MAX_RELAY_IMAGES, METADATA_LEN, NAME_LEN,
    PROTOCOL_VERSION, REASON_LEN,
};

/// What a [`GoalRequest`] asks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum GoalOp {
    /// Validate `spec` and servo to it.
    SetGoal = 1,
    /// Drop the active goal; the daemon publishes zero screws with status `Stopped`.
    Stop = 2,
    /// List library names from `list_offset` (a page of at most [`MAX_LIST_NAMES`]).
    LibraryList = 3,
    /// Store `spec` under `name` (rejected when the name exists: remove it first).
    LibraryAdd = 4,
    /// Return the goal stored under `name` in the response's `spec`.
    LibraryShow = 5,
    /// Delete the goal stored under `name`.
    LibraryRemove = 6,
    /// Servo to the goal stored under `name` (as `SetGoal` with that spec).
    LibraryActivate = 7,
}

wire_enum!(GoalOp {
    SetGoal = 1,
    Stop = 2,
    LibraryList = 3,
    LibraryAdd = 4,
    LibraryShow = 5,
    LibraryRemove = 6,
    LibraryActivate = 7,
});

/// The control law (FORMAT.md `law`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum LawKind {
    /// Image-based (Malis eq. 46-49).
    Ibvs = 0,
    /// Position-based, s = (c*t_c, theta-u).
    Pbvs = 1,
    /// 2 1/2 D (Malis eq. 63), fed by the homography pipeline.
    Law25d = 2,
    /// A Ruf-Horaud task of the stereo rig (affine calibration, planning, stacked-IBVS
    /// tracking of both cameras' set-points); its parameters are [`GoalSpec::stereo`].
    RufHoraud = 3,
}

wire_enum!(LawKind {
    Ibvs = 0,
    Pbvs = 1,
    Law25d = 2,
    RufHoraud = 3
});

impl LawKind {
    /// FORMAT.md spelling.
    pub const fn name(self) -> &'static str {
        match self {
            LawKind::Ibvs => "ibvs",
            LawKind::Pbvs => "pbvs",
            LawKind::Law25d => "2.5d",
            LawKind::RufHoraud => "ruf-horaud",
        }
    }
}

/// The trajectory planner (FORMAT.md `planner.kind`; `None` servos straight to the goal).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum PlannerKind {
    None = 0,
    /// Mezouar-Chaumette closed-form collineation path.
    Mezouar = 1,
    /// Mezouar-Chaumette potential field (Sec. 8).
    Potential = 2,
    /// Through the relay images, in order.
    Relay = 3,
}

wire_enum!(PlannerKind { None = 0, Mezouar = 1, Potential = 2, Relay = 3 });

impl PlannerKind {
    /// FORMAT.md spelling ("none" when no planner).
    pub const fn name(self) -> &'static str {
        match self {
            PlannerKind::None => "none",
            PlannerKind::Mezouar => "mezouar",
            PlannerKind::Potential => "potential",
            PlannerKind::Relay => "relay",
        }
    }
}

/// Homography estimator of the image-fed laws (FORMAT.md `estimator`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum EstimatorKind {
    Auto = 0,
    Hl = 1,
    Dlt = 2,
    Vp = 3,
    El = 4,
}

wire_enum!(EstimatorKind { Auto = 0, Hl = 1, Dlt = 2, Vp = 3, El = 4 });

/// IBVS interaction matrix (FORMAT.md `interaction`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum InteractionKind {
    Current = 0,
    Desired = 1,
    Mean = 2,
}

wire_enum!(InteractionKind { Current = 0, Desired = 1, Mean = 2 });

/// Mezouar planner criterion (FORMAT.md `planner.criterion`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum MezouarCriterion {
    Energy = 0,
    Acceleration = 1,
}

wire_enum!(MezouarCriterion { Energy = 0, Acceleration = 1 });

/// The Ruf-Horaud task of a stereo goal (Ruf-Horaud Sec. 5).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum StereoTaskKind {
    /// Straight-line translation of the centre point, orientation unchanged.
    Translation = 0,
    /// Rotation about the start position of the centre point, then the translation.
    RotationFirst = 1,
    /// The translation, then the rotation about the goal position of the centre point.
    RotationLast = 2,
}

wire_enum!(StereoTaskKind {
    Translation = 0,
    RotationFirst = 1,
    RotationLast = 2
});

impl StereoTaskKind {
    /// FORMAT.md spelling (`task.type` of a rig scenario).
    pub const fn name(self) -> &'static str {
        match self {
            StereoTaskKind::Translation => "translation",
            StereoTaskKind::RotationFirst => "rotation-first",
            StereoTaskKind::RotationLast => "rotation-last",
        }
    }
}

/// Velocity profile of a stereo task (Ruf-Horaud eq. 34).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum StereoProfileKind {
    /// Constant speed along the path.
    Constant = 0,
    /// Accelerate / cruise / decelerate (Ruf-Horaud Fig. 7), fractions `accel` and `decel`.
    Trapezoid = 1,
}

wire_enum!(StereoProfileKind {
    Constant = 0,
    Trapezoid = 1
});

/// Parameters of a Ruf-Horaud stereo goal (law [`LawKind::RufHoraud`]); ignored by the other
/// laws. The duration of the path is [`GoalOptions::planner_duration_s`].
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("viservo::StereoOptions")]
#[repr(C)]
pub struct StereoOptions {
    /// [`StereoTaskKind`].
    pub task: u32,
    /// Feature id of the centre point of the R-T decomposition (Sec. 4.3), seen by both
    /// cameras; [`INDEX_DEFAULT`] = the first goal point.
    pub centre_id: u32,
    /// [`StereoProfileKind`].
    pub profile: u32,
    pub _reserved: u32,
    /// Fractions of each phase spent accelerating / decelerating (trapezoid), each in [0, 1],
    /// accel + decel <= 1.
    pub accel: f64,
    pub decel: f64,
    /// Fraction of the duration spent rotating (rotation tasks), in (0, 1); <= 0 = 0.5.
    pub rotation_fraction: f64,
}

impl StereoOptions {
    /// Translation task about the first goal point, trapezoid 0.25 / 0.25, rotation half.
    pub const DEFAULT: StereoOptions = StereoOptions {
        task: StereoTaskKind::Translation as u32,
        centre_id: INDEX_DEFAULT,
        profile: StereoProfileKind::Trapezoid as u32,
        _reserved: 0,
        accel: 0.25,
        decel: 0.25,
        rotation_fraction: 0.0,
    };
}

impl Default for StereoOptions {
    fn default() -> Self {
        Self::DEFAULT
    }
}

/// Why a goal request was rejected ([`RejectCode::None`] when accepted).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum RejectCode {
    None = 0,
    /// The request's protocol version differs from the daemon's.
    VersionMismatch = 1,
    /// `op` or an option enum holds an unknown value.
    UnknownValue = 2,
    /// A coordinate or parameter is NaN, infinite or out of its domain.
    InvalidValue = 3,
    /// Fewer valid goal points than the law needs, or more than the capacity.
    PointCount = 4,
    /// Two goal points share an id.
    DuplicateIds = 5,
    /// The law/planner combination is not available in this daemon.
    Unsupported = 6,
    /// No library goal under that name.
    NotFound = 7,
    /// The library name is empty, not UTF-8, or already taken (add).
    InvalidName = 8,
    /// The library database failed (I/O, corruption).
    Library = 9,
    /// The daemon could not build the task (planning failed, geometry degenerate).
    TaskFailed = 10,
    /// The daemon is shutting down or the task queue is full.
    Busy = 11,
    /// The goal's camera id is not one the daemon serves.
    UnknownCamera = 12,
    /// The goal asks for joint limits but the daemon has no recent joint state of the arm
    /// (e.g. a free-flying sim) or no arm model.
    NoJointState = 13,
    /// The goal asks for relays from the library and no relay sequence joins the current
    /// image to the goal image.
    NoRelayPath = 14,
}

wire_enum!(RejectCode {
    None = 0,
    VersionMismatch = 1,
    UnknownValue = 2,
    InvalidValue = 3,
    PointCount = 4,
    DuplicateIds = 5,
    Unsupported = 6,
    NotFound = 7,
    InvalidName = 8,
    Library = 9,
    TaskFailed = 10,
    Busy = 11,
    UnknownCamera = 12,
    NoJointState = 13,
    NoRelayPath = 14,
});

/// The points of one image (goal or relay), in pixels, identified by feature id.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("viservo::ImagePoints")]
#[repr(C)]
pub struct ImagePoints {
    /// Used slots of `points`.
    pub n_points: u32,
    pub _reserved: u32,
    pub points: [FeaturePoint; MAX_FRAME_POINTS],
}

impl ImagePoints {
    pub const EMPTY: ImagePoints = ImagePoints {
        n_points: 0,
        _reserved: 0,
        points: [FeaturePoint::EMPTY; MAX_FRAME_POINTS],
    };

    /// From a slice; an error when it exceeds the capacity.
    pub fn from_points(points: &[FeaturePoint]) -> Result<Self, ProtocolError> {
        if points.len() > MAX_FRAME_POINTS {
            return Err(ProtocolError::TooManyPoints {
                capacity: MAX_FRAME_POINTS,
            });
        }
        let mut out = Self::EMPTY;
        out.points[..points.len()].copy_from_slice(points);
        out.n_points = points.len() as u32;
        Ok(out)
    }

    /// The used slots, clamped to the capacity.
    pub fn points(&self) -> &[FeaturePoint] {
        &self.points[..(self.n_points as usize).min(MAX_FRAME_POINTS)]
    }
}

/// Sentinel of an index option meaning "the daemon's default".
pub const INDEX_DEFAULT: u32 = u32::MAX;

/// Bits of [`GoalOptions::planner_flags`]; unknown bits are rejected (`UnknownValue`).
pub mod planner_flags {
    /// Potential planner: add the joint-limit force of the eye-in-hand arm (Mezouar eq. 41),
    /// from the newest joint state and the daemon's `[arm]` model; refused with
    /// `NoJointState` when the daemon has no recent joint state.
    pub const JOINT_LIMITS: u32 = 1 << 0;
    /// Relay planner: the relay images are retrieved from the goal library (Mezouar Sec. 7.1:
    /// match graph, Dijkstra) instead of the goal's own `relays`; refused with `NoRelayPath`
    /// when no sequence joins the current and the goal image.
    pub const RELAYS_FROM_LIBRARY: u32 = 1 << 1;
    /// Mezouar planner: the collineation at infinity from the images with the two focal
    /// lengths of K-hat self-calibrated (Mendonca-Cipolla; `GinfSource::SelfCalibrated` of
    /// viservo_control) instead of the Faugeras-Lustman decomposition with K-hat as given.
    pub const GINF_SELF_CALIBRATED: u32 = 1 << 2;
    /// Every defined bit.
    pub const ALL: u32 = JOINT_LIMITS | RELAYS_FROM_LIBRARY | GINF_SELF_CALIBRATED;
}

/// Law and planner parameters of a goal. Enums travel as u32; a zero or negative value of an
/// optional float means "the daemon's configured default" (documented per field).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("viservo::GoalOptions")]
#[repr(C)]
pub struct GoalOptions {
    /// [`LawKind`].
    pub law: u32,
    /// [`PlannerKind`].
    pub planner: u32,
    /// [`EstimatorKind`].
    pub estimator: u32,
    /// [`InteractionKind`] (IBVS).
    pub interaction: u32,
    /// [`MezouarCriterion`] (Mezouar planner).
    pub criterion: u32,
    /// Index into the goal points of the 2.5D control point; [`INDEX_DEFAULT`] = the first
    /// reference point.
    pub control_point: u32,
    /// Indices into the goal points of the three reference-plane points (HL homography);
    /// all [`INDEX_DEFAULT`] = chosen by the daemon.
    pub reference_points: [u32; 3],
    /// Planner constraints and sources, a set of [`planner_flags`] bits (0 = none: what older
    /// clients send in this formerly reserved word).
    pub planner_flags: u32,
    /// lambda; <= 0 = the daemon's default gain.
    pub gain: f64,
    /// d-hat* (2.5D) or the constant IBVS depth Z (m); <= 0 = the daemon's default.
    pub depth_estimate: f64,
    /// Seconds along the plan (planners); <= 0 = the daemon's default.
    pub planner_duration_s: f64,
    /// Image error (px) under which the status becomes `Converged`; <= 0 = the default.
    pub convergence_px: f64,
    /// Extra linear saturation (m/s) below the daemon's own; <= 0 = the daemon's only.
    pub max_linear: f64,
    /// Extra angular saturation (rad/s) below the daemon's own; <= 0 = the daemon's only.
    pub max_angular: f64,
}

impl GoalOptions {
    /// 2.5D, no planner, automatic estimator, every numeric option at the daemon's default.
    pub const DEFAULT: GoalOptions = GoalOptions {
        law: LawKind::Law25d as u32,
        planner: PlannerKind::None as u32,
        estimator: EstimatorKind::Auto as u32,
        interaction: InteractionKind::Current as u32,
        criterion: MezouarCriterion::Energy as u32,
        control_point: INDEX_DEFAULT,
        reference_points: [INDEX_DEFAULT; 3],
        planner_flags: 0,
        gain: 0.0,
        depth_estimate: 0.0,
        planner_duration_s: 0.0,
        convergence_px: 0.0,
        max_linear: 0.0,
        max_angular: 0.0,
    };
}

impl Default for GoalOptions {
    fn default() -> Self {
        Self::DEFAULT
    }
}

/// Version of [`GoalSpec`]'s byte layout, which the goal library stores beside each goal.
/// Kept apart from [`crate::PROTOCOL_VERSION`] (which also changes with the status and
/// frame payloads) so that goals taught under an earlier protocol stay loadable as long as
/// their own layout has not changed. Bump it with any change to `GoalSpec` or to a type it
/// contains; it was last changed with protocol version 2 (the stereo goal image).
pub const GOAL_SPEC_LAYOUT: u32 = 2;

/// A complete goal: the desired image (points with ids, pixels of camera `camera_id`),
/// optional relay images, options and metadata. Stored byte for byte in the library.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("viservo::GoalSpec")]
#[repr(C)]
pub struct GoalSpec {
    /// Camera whose pixels the points are in (0 for a single camera).
    pub camera_id: u32,
    /// Used slots of `relays`.
    pub n_relays: u32,
    /// CLOCK_REALTIME seconds when the goal was taught or submitted (informative).
    pub created_unix_s: u64,
    pub options: GoalOptions,
    /// The desired image.
    pub goal: ImagePoints,
    /// Intermediate images, in the order they are to be reached.
    pub relays: [ImagePoints; MAX_RELAY_IMAGES],
    /// The desired image of the rig's other camera (camera id 1 when `camera_id` is 0), same
    /// feature ids as `goal`; used by the stereo law only (empty otherwise).
    pub goal_second: ImagePoints,
    /// Parameters of the stereo law.
    pub stereo: StereoOptions,
    /// Free UTF-8 text (how the goal was taught, the pose, ...), NUL-padded.
    pub metadata: [u8; METADATA_LEN],
}

impl GoalSpec {
    pub const EMPTY: GoalSpec = GoalSpec {
        camera_id: 0,
        n_relays: 0,
        created_unix_s: 0,
        options: GoalOptions::DEFAULT,
        goal: ImagePoints::EMPTY,
        relays: [ImagePoints::EMPTY; MAX_RELAY_IMAGES],
        goal_second: ImagePoints::EMPTY,
        stereo: StereoOptions::DEFAULT,
        metadata: [0; METADATA_LEN],
    };

    /// The used relay images, clamped to the capacity.
    pub fn relays(&self) -> &[ImagePoints] {
        &self.relays[..(self.n_relays as usize).min(MAX_RELAY_IMAGES)]
    }

    /// The metadata as text.
    pub fn metadata(&self) -> Result<&str, ProtocolError> {
        text::decode(&self.metadata)
    }

    /// The spec as raw bytes (what the library stores; `GoalSpec` is `repr(C)`, `Copy` and
    /// every bit pattern of its fields is a valid value, so the bytes are the value).
    pub fn as_bytes(&self) -> &[u8] {
        // SAFETY: `GoalSpec` is repr(C) plain old data made of integers, floats and arrays of
        // them; it has no padding (checked by a unit test), so every byte is initialised.
        unsafe {
            core::slice::from_raw_parts(
                (self as *const GoalSpec).cast::<u8>(),
                core::mem::size_of::<GoalSpec>(),
            )
        }
    }

    /// Rebuilds a spec from [`GoalSpec::as_bytes`]; `None` when the length differs.
    pub fn from_bytes(bytes: &[u8]) -> Option<GoalSpec> {
        if bytes.len() != core::mem::size_of::<GoalSpec>() {
            return None;
        }
        let mut out = GoalSpec::EMPTY;
        // SAFETY: same size, `GoalSpec` is plain old data for which every bit pattern is a
        // valid value (u32/u64/f64/u8 fields only), and the regions do not overlap.
        unsafe {
            core::ptr::copy_nonoverlapping(
                bytes.as_ptr(),
                (&mut out as *mut GoalSpec).cast::<u8>(),
                bytes.len(),
            );
        }
        Some(out)
    }
}

impl Default for GoalSpec {
    fn default() -> Self {
        Self::EMPTY
    }
}

/// A request to the daemon's goal service.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("viservo::GoalRequest")]
#[repr(C)]
pub struct GoalRequest {
    /// [`PROTOCOL_VERSION`] of the client.
    pub version: u32,
    /// [`GoalOp`].
    pub op: u32,
    /// Library name (LibraryAdd/Show/Remove/Activate), NUL-padded UTF-8; optional label for
    /// SetGoal.
    pub name: [u8; NAME_LEN],
    /// First name of the page (LibraryList).
    pub list_offset: u32,
    /// The client's id of this request, nonzero (0: none). [`crate::services::call`] sends a
    /// request again when its answer is late, each copy with the same id, and the daemon
    /// answers a copy whose id and op it answered recently with that same response, without
    /// executing it again (a second SetGoal would start a second goal).
    pub request_id: u32,
    /// The goal (SetGoal, LibraryAdd).
    pub spec: GoalSpec,
}

impl GoalRequest {
    /// A request of the current version.
    pub const fn new(op: GoalOp) -> Self {
        Self {
            version: PROTOCOL_VERSION,
            op: op as u32,
            name: [0; NAME_LEN],
            list_offset: 0,
            request_id: 0,
            spec: GoalSpec::EMPTY,
        }
    }

    /// This request with `id` as its [`GoalRequest::request_id`].
    pub const fn with_request_id(mut self, id: u32) -> Self {
        self.request_id = id;
        self
    }

    /// `SetGoal` with `spec`.
    pub const fn set_goal(spec: GoalSpec) -> Self {
        let mut r = Self::new(GoalOp::SetGoal);
        r.spec = spec;
        r
    }

    /// A library op on `name` (an error when the name does not fit).
    pub fn library(op: GoalOp, name: &str) -> Result<Self, ProtocolError> {
        let mut r = Self::new(op);
        r.name = text::encode(name)?;
        Ok(r)
    }

    /// The decoded op.
    pub const fn op(&self) -> Option<GoalOp> {
        GoalOp::from_u32(self.op)
    }

    /// The name as text.
    pub fn name(&self) -> Result<&str, ProtocolError> {
        text::decode(&self.name)
    }
}

/// The daemon's answer to a [`GoalRequest`].
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("viservo::GoalResponse")]
#[repr(C)]
pub struct GoalResponse {
    /// [`PROTOCOL_VERSION`] of the daemon.
    pub version: u32,
    /// The request's op, echoed.
    pub op: u32,
    /// 1 accepted, 0 rejected.
    pub accepted: u32,
    /// [`RejectCode`] (None when accepted).
    pub reject: u32,
    /// Human-readable reason (rejection) or summary (acceptance), NUL-padded UTF-8.
    pub reason: [u8; REASON_LEN],
    /// Id of the goal now active (SetGoal/LibraryActivate accepted).
    pub goal_id: u64,
    /// The name the op was about, echoed.
    pub name: [u8; NAME_LEN],
    /// Used slots of `names` (LibraryList; SetGoal/LibraryActivate with relays from the
    /// library: the relays used, in visiting order).
    pub n_names: u32,
    /// Names in the whole library (LibraryList), to page with `list_offset`.
    pub total_names: u32,
    pub names: [[u8; NAME_LEN]; MAX_LIST_NAMES],
    /// The stored goal (LibraryShow).
    pub spec: GoalSpec,
}

impl GoalResponse {
    /// An acceptance of `op` with a summary.
    pub fn accept(op: u32, summary: &str) -> Self {
        Self {
            version: PROTOCOL_VERSION,
            op,
            accepted: 1,
            reject: RejectCode::None as u32,
            reason: text::encode_lossy(summary),
            goal_id: 0,
            name: [0; NAME_LEN],
            n_names: 0,
            total_names: 0,
            names: [[0; NAME_LEN]; MAX_LIST_NAMES],
            spec: GoalSpec::EMPTY,
        }
    }

    /// A rejection of `op` with its code and reason.
    pub fn reject(op: u32, code: RejectCode, reason: &str) -> Self {
        let mut r = Self::accept(op, reason);
        r.accepted = 0;
        r.reject = code as u32;
        r
    }

    /// True when accepted.
    pub const fn is_accepted(&self) -> bool {
        self.accepted != 0
    }

    /// The decoded rejection code.
    pub const fn reject_code(&self) -> Option<RejectCode> {
        RejectCode::from_u32(self.reject)
    }

    /// The reason as text.
    pub fn reason(&self) -> &str {
        text::decode_lossy(&self.reason)
    }

    /// The listed names (LibraryList).
    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.names[..(self.n_names as usize).min(MAX_LIST_NAMES)]
            .iter()
            .map(|n| text::decode_lossy(n))
    }
}
