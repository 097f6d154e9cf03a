//! viservo protocol: the wire types every viservo process exchanges over iceoryx2, and the one
//! module ([`services`]) that builds every service with explicit limits (the velocity screw
//! travels on a blackboard, [`ScrewWriter`] / [`ScrewReader`], whose write allocates nothing).
//!
//! Every payload is `#[repr(C)]`, `Copy`, [`ZeroCopySend`](iceoryx2::prelude::ZeroCopySend) with
//! a `#[type_name]` (its wire identity, independent of the Rust path) and starts with a
//! `version` field equal to [`PROTOCOL_VERSION`]. Enums travel as `u32` (a `#[repr(u32)]` Rust
//! enum with a checked `from_u32`), strings as fixed, NUL-padded UTF-8 byte arrays ([`text`]).
//!
//! Fixed capacities (change them only together with [`PROTOCOL_VERSION`]):
//! - [`MAX_FRAME_POINTS`] = 64 feature points per frame / per goal image;
//! - [`MAX_RELAY_IMAGES`] = 8 relay images in a goal (Ruf-Horaud / relay planners);
//! - [`MAX_CAMERAS`] = 2 (the stereo rig: camera id 0 and 1);
//! - [`NAME_LEN`] = 64 bytes per library name, [`REASON_LEN`] = 128 bytes per reason string,
//!   [`METADATA_LEN`] = 256 bytes of free-text goal metadata, [`MAX_LIST_NAMES`] = 32 names per
//!   library-list page.

pub mod clock;
pub mod error;
pub mod frame;
pub mod goal;
pub mod joints;
pub mod screw;
pub mod services;
pub mod sim;
pub mod status;
pub mod text;

pub use clock::{monotonic_ns, sleep_until, thread_cpu_ns};
pub use error::ProtocolError;
pub use frame::{FeatureFrame, FeaturePoint};
pub use goal::{
    EstimatorKind, GoalOp, GoalOptions, GoalRequest, GoalResponse, GoalSpec, ImagePoints,
    InteractionKind, LawKind, MezouarCriterion, PlannerKind, RejectCode, StereoOptions,
    StereoProfileKind, StereoTaskKind, GOAL_SPEC_LAYOUT,
};
pub use joints::{ArmJointState, ARM_JOINTS};
pub use screw::{ScrewStatus, VelocityScrew};
pub use services::{ScrewReader, ScrewWriter, ServiceLimits, ServiceNames, DEFAULT_PREFIX};
pub use sim::{PoseWire, SimControlRequest, SimControlResponse, SimOp, SimTruePose};
pub use status::{CycleStats, DaemonState, DaemonStatus, ScheduleMode};

/// Version of the wire format; every payload carries it in its first field. A receiver
/// rejects (or reports) a payload whose version differs.
/// 2: goals carry the second camera's image and the stereo options (`GoalSpec::goal_second`,
/// `GoalSpec::stereo`), and the screw statuses `Calibrating` / `Planning`.
/// 3: the status' cycle statistics attribute frame-mode misses to the servo thread's stalls
/// (`CycleStats::deadline_misses_in_stalls`, `_outside_stalls`, `stall_max_ns`).
pub const PROTOCOL_VERSION: u32 = 3;
/// Feature points per frame and per goal image.
pub const MAX_FRAME_POINTS: usize = 64;
/// Relay (intermediate) images a goal may carry.
pub const MAX_RELAY_IMAGES: usize = 8;
/// Cameras of a rig (camera id 0 and 1).
pub const MAX_CAMERAS: usize = 2;
/// Bytes of a library goal name.
pub const NAME_LEN: usize = 64;
/// Bytes of a human-readable reason.
pub const REASON_LEN: usize = 128;
/// Bytes of free-text goal metadata.
pub const METADATA_LEN: usize = 256;
/// Library names returned by one list response (page with `list_offset`).
pub const MAX_LIST_NAMES: usize = 32;

/// Implements a checked `u32 -> enum` conversion and `as_u32` for a fieldless `#[repr(u32)]`
/// enum, so wire values out of range become a typed error instead of undefined behaviour.
macro_rules! wire_enum {
    ($name:ident { $($variant:ident = $value:expr),+ $(,)? }) => {
        impl $name {
            /// Every variant, in wire order.
            pub const ALL: &'static [$name] = &[$($name::$variant),+];

            /// The wire value.
            pub const fn as_u32(self) -> u32 {
                self as u32
            }

            /// Decodes a wire value; `None` when it names no variant.
            pub const fn from_u32(value: u32) -> Option<Self> {
                match value {
                    $(v if v == $value => Some($name::$variant),)+
                    _ => None,
                }
            }
        }
    };
}
pub(crate) use wire_enum;
