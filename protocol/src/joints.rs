//! The arm's joint state, published by whatever drives an arm (the sim in eye-in-hand mode, a
//! robot controller): the daemon's goal thread reads the newest one when it plans a
//! potential-field goal with the joint-limit force (Mezouar-Chaumette Sec. 8, eq. 41). The
//! daemon never reads it on the servo cycle.

use iceoryx2::prelude::ZeroCopySend;

use crate::PROTOCOL_VERSION;

/// Joints of the 6-DOF arm carrying the camera.
pub const ARM_JOINTS: usize = 6;

/// Limits of the joint-state service (part of the protocol, like `services::limits`).
pub mod joint_state_limits {
    /// The sim or robot driver, a successor starting before the dead one is cleaned, a test.
    pub const PUBLISHERS: usize = 4;
    /// The daemon's goal thread, the demo, tests, tools.
    pub const SUBSCRIBERS: usize = 8;
    pub const BUFFER: usize = 2;
}

/// The arm's joint angles at one instant, published with history 1.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("viservo::ArmJointState")]
#[repr(C)]
pub struct ArmJointState {
    pub version: u32,
    pub _reserved: u32,
    /// Increases by one per publication.
    pub sequence: u64,
    /// CLOCK_MONOTONIC ns of the joint angles.
    pub stamp_ns: u64,
    /// Joint angles q1..q6 (rad).
    pub joints: [f64; ARM_JOINTS],
    /// Integration steps so far in which a joint was stopped at one of its limits (0 when the
    /// arm never touched a limit).
    pub limit_stops: u64,
}

impl ArmJointState {
    pub const fn new(sequence: u64, stamp_ns: u64, joints: [f64; ARM_JOINTS]) -> Self {
        Self {
            version: PROTOCOL_VERSION,
            _reserved: 0,
            sequence,
            stamp_ns,
            joints,
            limit_stops: 0,
        }
    }

    /// True when the version is ours and every joint angle is finite.
    pub fn is_usable(&self) -> bool {
        self.version == PROTOCOL_VERSION && self.joints.iter().all(|q| q.is_finite())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_has_no_padding() {
        // 2 x u32 + 2 x u64 + 6 x f64 + u64: every byte is a field byte.
        assert_eq!(core::mem::size_of::<ArmJointState>(), 8 + 16 + 48 + 8);
    }

    #[test]
    fn usable_only_with_our_version_and_finite_joints() {
        let mut s = ArmJointState::new(1, 2, [0.1; ARM_JOINTS]);
        assert!(s.is_usable());
        s.joints[3] = f64::NAN;
        assert!(!s.is_usable());
        let mut v = ArmJointState::new(1, 2, [0.1; ARM_JOINTS]);
        v.version = PROTOCOL_VERSION + 1;
        assert!(!v.is_usable());
    }
}
