//! The servo thread's IPC: the frame subscriber, the screw writer and the screw wake-up. The
//! runtime and the no-allocation test use this same code, so the test counts the real
//! receive and publish paths.
//!
//! Both paths allocate nothing: a received sample only clones the subscriber's `Rc`; the screw
//! goes to the blackboard ([`viservo_protocol::ScrewWriter`]) because a pub-sub publisher of
//! iceoryx2 0.10 allocates one `Rc` per loaned sample; its entry handle, taken and dropped in
//! each publish (so a SIGKILL does not leak the slot), only clones the writer's `Rc`;
//! `Notifier::notify` writes into shared memory.
//!
//! Except when a peer comes or goes: iceoryx2 updates a port's connections inside `receive`
//! and `notify` when the service's publisher or listener list changed, and opening or closing
//! a connection allocates (it maps the peer's segment; the notifier also builds a `Vec`). So
//! the runtime calls [`ServoIo::maintain_connections`] just before each counted region: the
//! change is taken there, and `receive`/`notify` then find their lists unchanged (one atomic
//! load each). A frame publisher that arrives in the few hundred nanoseconds between that
//! call and `receive` is still connected inside the cycle, and counted. A screw listener that
//! arrives while the cycle computes (the whole cycle: `notify` comes last) cannot wait for the
//! next cycle, since `notify` always updates first; [`ServoIo::publish`] connects it just
//! before, counted apart as connection setup ([`crate::alloc_count::connecting`], logged at
//! the daemon's stop), and its time stays in that cycle's latency.

use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::ipc;
use viservo_protocol::services::{self, ScrewWriter};
use viservo_protocol::{FeatureFrame, ProtocolError, ServiceNames, VelocityScrew};

/// What one [`ServoIo::receive_newest`] drained.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Received {
    /// Frames of the servo camera (all but the newest were superseded unanswered).
    pub new_frames: u64,
    /// Publish stamp of the oldest of them (0 when none, or unstamped).
    pub oldest_publish_ns: u64,
}

/// The servo thread's ports (iceoryx2 ipc ports are not `Send`: build them on that thread).
pub struct ServoIo {
    pub frames: Subscriber<ipc::Service, FeatureFrame, ()>,
    screws: ScrewWriter<ipc::Service>,
    screw_wake: Notifier<ipc::Service>,
}

fn port(what: &str, e: impl core::fmt::Debug) -> ProtocolError {
    ProtocolError::Service {
        name: what.to_owned(),
        reason: format!("{e:?}"),
    }
}

impl ServoIo {
    pub fn new(
        node: &iceoryx2::node::Node<ipc::Service>,
        names: &ServiceNames,
    ) -> Result<Self, ProtocolError> {
        let frames = services::frames(node, names)?
            .subscriber_builder()
            .create()
            .map_err(|e| port("frame subscriber", e))?;
        let screws = ScrewWriter::new(&services::screw_board(node, names)?)?;
        let screw_wake = services::wake_event(node, &names.screw())?
            .notifier_builder()
            .create()
            .map_err(|e| port("screw notifier", e))?;
        Ok(Self {
            frames,
            screws,
            screw_wake,
        })
    }

    /// Takes the frame publishers and screw listeners that came or went since the last call
    /// (opening a connection allocates; an unchanged list costs one atomic load per port).
    /// Call it between cycles, outside the counted region. A connection that cannot be
    /// opened is iceoryx2's to log, as it would be from `receive` or `notify`.
    #[inline]
    pub fn maintain_connections(&self) {
        let _ = self.frames.update_connections();
        let _ = self.screw_wake.update_connections();
    }

    /// Drains the subscriber; `frame` becomes the newest frame of `camera_id`, and every
    /// frame of another camera (the stereo rig's second one) goes to `other`. Returns how many
    /// frames of `camera_id` arrived and the oldest one's publish stamp (a superseded frame's
    /// miss is attributed from it, `crate::stall`).
    #[inline]
    pub fn receive_newest(
        &self,
        camera_id: u32,
        frame: &mut FeatureFrame,
        mut other: impl FnMut(&FeatureFrame),
    ) -> Received {
        let mut got = Received::default();
        while let Ok(Some(sample)) = self.frames.receive() {
            if sample.camera_id == camera_id {
                if got.new_frames == 0 {
                    got.oldest_publish_ns = sample.publish_ns;
                }
                *frame = *sample;
                got.new_frames += 1;
            } else {
                other(&sample);
            }
        }
        got
    }

    /// Publishes the screw and wakes the readers sleeping on the screw event (a failed
    /// wake-up only delays a sleeping reader to its own timeout). The write fails only if
    /// another process held this daemon's slot entry, impossible while it owns the board's
    /// writer port; were it to happen, the screw's absence stops the robot (the sim's
    /// watchdog judges screws by their stamp).
    #[inline]
    pub fn publish(&self, screw: &VelocityScrew) {
        let _ = self.screws.publish(*screw);
        crate::alloc_count::connecting(|| {
            let _ = self.screw_wake.update_connections();
        });
        let _ = self.screw_wake.notify();
    }
}
