//! The feature frame: the measured image points of one camera at one instant.

use iceoryx2::prelude::ZeroCopySend;

use crate::error::ProtocolError;
use crate::{MAX_FRAME_POINTS, PROTOCOL_VERSION};

/// One tracked image feature, in pixels of the camera that saw it.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("viservo::FeaturePoint")]
#[repr(C)]
pub struct FeaturePoint {
    /// Stable identity of the feature (the goal refers to features by id, not by position).
    pub id: u32,
    /// 1 when the tracker measured the point in this frame, 0 when it is lost (out of the
    /// image, occluded, behind the camera). Invalid points carry no meaningful u, v.
    pub valid: u32,
    /// Pixel column.
    pub u: f64,
    /// Pixel row.
    pub v: f64,
}

impl FeaturePoint {
    /// An all-zero, invalid point (fills unused slots).
    pub const EMPTY: FeaturePoint = FeaturePoint {
        id: 0,
        valid: 0,
        u: 0.0,
        v: 0.0,
    };

    /// A valid measured point.
    pub const fn new(id: u32, u: f64, v: f64) -> Self {
        Self { id, valid: 1, u, v }
    }

    /// True when the tracker flagged the point valid.
    pub const fn is_valid(&self) -> bool {
        self.valid != 0
    }
}

/// The points one camera measured in one image, with CLOCK_MONOTONIC stamps. For the stereo
/// rig each camera publishes its own frame (camera id 0 and 1).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("viservo::FeatureFrame")]
#[repr(C)]
pub struct FeatureFrame {
    /// [`PROTOCOL_VERSION`] of the sender.
    pub version: u32,
    /// Which camera of the rig (0 for a single camera).
    pub camera_id: u32,
    /// Increases by one per published frame of this camera.
    pub sequence: u64,
    /// CLOCK_MONOTONIC ns when the image was exposed.
    pub capture_ns: u64,
    /// CLOCK_MONOTONIC ns just before the frame was sent.
    pub publish_ns: u64,
    /// Number of used slots of `points` (at most [`MAX_FRAME_POINTS`]).
    pub n_points: u32,
    pub _reserved: u32,
    /// The points; only the first `n_points` are meaningful.
    pub points: [FeaturePoint; MAX_FRAME_POINTS],
}

impl FeatureFrame {
    /// A frame of the current version with no points and zero stamps.
    pub const EMPTY: FeatureFrame = FeatureFrame {
        version: PROTOCOL_VERSION,
        camera_id: 0,
        sequence: 0,
        capture_ns: 0,
        publish_ns: 0,
        n_points: 0,
        _reserved: 0,
        points: [FeaturePoint::EMPTY; MAX_FRAME_POINTS],
    };

    /// An empty frame of `camera_id` with its sequence and capture stamp.
    pub const fn new(camera_id: u32, sequence: u64, capture_ns: u64) -> Self {
        let mut f = Self::EMPTY;
        f.camera_id = camera_id;
        f.sequence = sequence;
        f.capture_ns = capture_ns;
        f
    }

    /// Appends a point; an error when the frame is full.
    pub fn push(&mut self, point: FeaturePoint) -> Result<(), ProtocolError> {
        let n = self.n_points as usize;
        if n >= MAX_FRAME_POINTS {
            return Err(ProtocolError::TooManyPoints {
                capacity: MAX_FRAME_POINTS,
            });
        }
        self.points[n] = point;
        self.n_points += 1;
        Ok(())
    }

    /// The used slots. A sender that claims more than the capacity is clamped here; receivers
    /// that must reject such frames check `n_points` against [`MAX_FRAME_POINTS`] first.
    pub fn points(&self) -> &[FeaturePoint] {
        &self.points[..(self.n_points as usize).min(MAX_FRAME_POINTS)]
    }
}

impl Default for FeatureFrame {
    fn default() -> Self {
        Self::EMPTY
    }
}
