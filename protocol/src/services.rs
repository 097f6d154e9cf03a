//! The one place every viservo service is built. Whoever creates a service first fixes its
//! limits and an opener is only checked on the values it sets (iceoryx2.md gotcha 1), so every
//! process must build its services through these functions, never with its own builder.
//!
//! Names: `<prefix>/frames`, `<prefix>/screw`, `<prefix>/goal`, `<prefix>/status`,
//! `<prefix>/sim/control`, `<prefix>/sim/pose`, `<prefix>/joints`; each pub-sub /
//! request-response / blackboard service has an event service of the same name for wake-ups
//! (subscribers and servers cannot be waited on).
//!
//! The velocity screw is not a pub-sub: iceoryx2 0.10's `Publisher::loan_uninit` (and with it
//! `loan`, `loan_slice` and `send_copy`, for `ipc` and `ipc_threadsafe` alike) allocates one
//! `Rc`/`Arc` per sample (`ChunkMutSharedState::new`), and the servo cycle allocates nothing.
//! A screw is latest-value state (the sim's watchdog judges it by its stamp), so it lives in a
//! blackboard, whose `update_with_copy` is a copy into shared memory and one atomic add:
//! see [`ScrewWriter`] and [`ScrewReader`].
//! The prefix (default [`DEFAULT_PREFIX`]) lets several robots, or parallel tests, share a host.

use iceoryx2::node::Node;
use iceoryx2::port::reader::{BlackboardValue, EntryHandle, Reader};
use iceoryx2::port::writer::{EntryHandleMutError, Writer};
use iceoryx2::prelude::{NodeBuilder, NodeName, ServiceName};
use iceoryx2::service::builder::blackboard::{BlackboardCreateError, BlackboardOpenError};
use iceoryx2::service::port_factory::{blackboard, event, publish_subscribe, request_response};
use iceoryx2::service::Service;

use crate::error::ProtocolError;
use crate::frame::FeatureFrame;
use crate::goal::{GoalRequest, GoalResponse};
use crate::joints::{joint_state_limits, ArmJointState};
use crate::screw::{ScrewStatus, VelocityScrew};
use crate::sim::{SimControlRequest, SimControlResponse, SimTruePose};
use crate::status::DaemonStatus;

/// Service-name prefix when none is configured.
pub const DEFAULT_PREFIX: &str = "viservo";
/// Longest accepted prefix (iceoryx2 names are limited; leave room for the suffixes).
pub const MAX_PREFIX_LEN: usize = 64;

/// Fixed limits of every service. They are part of the protocol: changing one requires
/// changing [`crate::PROTOCOL_VERSION`] so old and new processes do not meet.
pub mod limits {
    /// Frame publishers: the sim (or camera driver) per camera, plus test injectors.
    pub const FRAME_PUBLISHERS: usize = 4;
    pub const FRAME_SUBSCRIBERS: usize = 8;
    /// Two cameras x two frames, overwritten oldest-first: the daemon keeps the newest.
    pub const FRAME_BUFFER: usize = 4;
    /// Slots of the screw blackboard ([`super::screw_board`]): a daemon writes the first free
    /// one, holding its entry only for the copy of each publish (see [`super::ScrewWriter`]),
    /// so a SIGKILLed daemon leaves its slot taken only if it died inside that copy. Such a
    /// slot stays taken until no process has the board open (iceoryx2 0.10 releases a dead
    /// writer's port, never its entries); this many of those deaths are survived.
    pub const SCREW_SLOTS: u64 = 16;
    /// Screw readers: the sim, clients, the bench, tests.
    pub const SCREW_READERS: usize = 16;
    pub const STATUS_PUBLISHERS: usize = 2;
    pub const STATUS_SUBSCRIBERS: usize = 16;
    pub const STATUS_BUFFER: usize = 2;
    /// Goal servers: the daemon and a successor starting before the dead one is cleaned.
    pub const GOAL_SERVERS: usize = 2;
    /// Default goal clients (the daemon's config may raise it).
    pub const GOAL_CLIENTS_DEFAULT: usize = 8;
    pub const SIM_CONTROL_SERVERS: usize = 2;
    pub const SIM_CONTROL_CLIENTS: usize = 8;
    pub const SIM_POSE_PUBLISHERS: usize = 2;
    pub const SIM_POSE_SUBSCRIBERS: usize = 8;
    pub const SIM_POSE_BUFFER: usize = 4;
    /// Outstanding requests per client and buffered responses per request.
    pub const ACTIVE_REQUESTS_PER_CLIENT: usize = 2;
    pub const RESPONSE_BUFFER: usize = 2;
    /// Nodes attached to one service.
    pub const MAX_NODES: usize = 24;
    pub const EVENT_NOTIFIERS: usize = 8;
    pub const EVENT_LISTENERS: usize = 8;
}

/// Limits a process may choose (only the goal clients, set by the daemon that creates the
/// goal service).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ServiceLimits {
    pub goal_max_clients: usize,
}

impl Default for ServiceLimits {
    fn default() -> Self {
        Self {
            goal_max_clients: limits::GOAL_CLIENTS_DEFAULT,
        }
    }
}

/// Service names under one prefix.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServiceNames {
    prefix: String,
}

impl ServiceNames {
    /// Checks the prefix: 1..=[`MAX_PREFIX_LEN`] characters of [A-Za-z0-9_.-].
    pub fn new(prefix: &str) -> Result<Self, ProtocolError> {
        let bad = |reason| ProtocolError::InvalidPrefix {
            prefix: prefix.to_owned(),
            reason,
        };
        if prefix.is_empty() {
            return Err(bad("it is empty"));
        }
        if prefix.len() > MAX_PREFIX_LEN {
            return Err(bad("it is longer than 64 characters"));
        }
        if !prefix
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b"_.-".contains(&b))
        {
            return Err(bad(
                "only ASCII letters, digits, '_', '.' and '-' are allowed",
            ));
        }
        Ok(Self {
            prefix: prefix.to_owned(),
        })
    }

    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    pub fn frames(&self) -> String {
        format!("{}/frames", self.prefix)
    }
    pub fn screw(&self) -> String {
        format!("{}/screw", self.prefix)
    }
    pub fn goal(&self) -> String {
        format!("{}/goal", self.prefix)
    }
    pub fn status(&self) -> String {
        format!("{}/status", self.prefix)
    }
    pub fn sim_control(&self) -> String {
        format!("{}/sim/control", self.prefix)
    }
    pub fn sim_pose(&self) -> String {
        format!("{}/sim/pose", self.prefix)
    }
    pub fn joint_state(&self) -> String {
        format!("{}/joints", self.prefix)
    }
    /// Node name of a process role ("daemon", "sim", "client", ...).
    pub fn node(&self, role: &str) -> String {
        format!("{}-{}", self.prefix, role)
    }
}

impl Default for ServiceNames {
    fn default() -> Self {
        Self {
            prefix: DEFAULT_PREFIX.to_owned(),
        }
    }
}

fn service_name(name: &str) -> Result<ServiceName, ProtocolError> {
    name.try_into()
        .map_err(|_| ProtocolError::InvalidServiceName {
            name: name.to_owned(),
        })
}

fn failed(name: &str, e: impl core::fmt::Debug) -> ProtocolError {
    ProtocolError::Service {
        name: name.to_owned(),
        reason: format!("{e:?}"),
    }
}

/// Creates the node of a process `role` under the prefix of `names`.
pub fn create_node<S: Service>(names: &ServiceNames, role: &str) -> Result<Node<S>, ProtocolError> {
    let node_name = names.node(role);
    let n: NodeName =
        node_name
            .as_str()
            .try_into()
            .map_err(|_| ProtocolError::InvalidServiceName {
                name: node_name.clone(),
            })?;
    NodeBuilder::new()
        .name(&n)
        .create::<S>()
        .map_err(|e| failed(&node_name, e))
}

/// The feature-frame pub-sub (no history: a frame older than the timeout is useless).
pub fn frames<S: Service>(
    node: &Node<S>,
    names: &ServiceNames,
) -> Result<publish_subscribe::PortFactory<S, FeatureFrame, ()>, ProtocolError> {
    let name = names.frames();
    node.service_builder(&service_name(&name)?)
        .publish_subscribe::<FeatureFrame>()
        .max_publishers(limits::FRAME_PUBLISHERS)
        .max_subscribers(limits::FRAME_SUBSCRIBERS)
        .subscriber_max_buffer_size(limits::FRAME_BUFFER)
        .history_size(0)
        .enable_safe_overflow(true)
        .max_nodes(limits::MAX_NODES)
        .open_or_create()
        .map_err(|e| failed(&name, e))
}

/// The velocity-screw blackboard: keys `0..SCREW_SLOTS`, each a [`VelocityScrew`] starting
/// as a never-written zero screw (`publish_ns == 0`). Opened when it exists, else created
/// (whoever comes first, daemon or reader); a concurrent creation or removal is waited out.
///
/// `ServiceInCorruptedState` is one of those transient states in iceoryx2 0.10: a blackboard's
/// static config is readable from the moment its creator unlocks it until its last owner
/// removes it, but its management and payload segments exist only in between, and an opener
/// that reads the config outside that window fails to open them with this error
/// (`BlackboardResources::open`). Measured: with a client opening and dropping the board in
/// a loop while daemons start and are SIGKILLed (the end-to-end test
/// `clients_opening_the_screw_board_across_daemon_takeovers_always_get_the_live_board`), 6
/// runs of 16 had a daemon exit on it or a client open fail while it was taken as final; 0 of
/// 20 since it is waited out (2026-12-24).
pub fn screw_board<S: Service>(
    node: &Node<S>,
    names: &ServiceNames,
) -> Result<blackboard::PortFactory<S, u64>, ProtocolError> {
    let name = names.screw();
    let service = service_name(&name)?;
    let mut last = String::from("nothing");
    // A service being created or removed by another process is a transient state.
    for _ in 0..2000 {
        match node
            .service_builder(&service)
            .blackboard_opener::<u64>()
            .open()
        {
            Ok(f) => return Ok(f),
            Err(BlackboardOpenError::DoesNotExist) => {}
            Err(
                e @ (BlackboardOpenError::IsMarkedForDestruction
                | BlackboardOpenError::ServiceInCorruptedState),
            ) => {
                last = format!("{e:?}");
                std::thread::sleep(core::time::Duration::from_millis(1));
                continue;
            }
            Err(e) => return Err(failed(&name, e)),
        }
        let mut creator = node
            .service_builder(&service)
            .blackboard_creator::<u64>()
            .max_readers(limits::SCREW_READERS)
            .max_nodes(limits::MAX_NODES);
        for slot in 0..limits::SCREW_SLOTS {
            creator = creator.add::<VelocityScrew>(slot, VelocityScrew::zero(ScrewStatus::NoGoal));
        }
        match creator.create() {
            Ok(f) => return Ok(f),
            Err(
                e @ (BlackboardCreateError::AlreadyExists
                | BlackboardCreateError::IsBeingCreatedByAnotherInstance
                | BlackboardCreateError::ServiceInCorruptedState),
            ) => {
                last = format!("{e:?}");
                std::thread::sleep(core::time::Duration::from_millis(1));
            }
            Err(e) => return Err(failed(&name, e)),
        }
    }
    Err(failed(
        &name,
        format!("neither opened nor created within 2 s (last: {last})"),
    ))
}

/// The daemon's side of the screw board: one slot, written by [`ScrewWriter::publish`],
/// which allocates nothing and takes no lock.
///
/// The slot's entry handle (iceoryx2's `EntryHandleMut`, the entry's producer flag) is taken
/// and released inside each publish, never held between them. iceoryx2 0.10 cannot give a
/// SIGKILLed writer's entry back: the dead-node clean-up removes the writer port from the
/// board (so a successor can create its writer) but does nothing for a writer's resources
/// (`UniquePortId::Writer(_) => {}` in `service::Service::__internal_remove_node_from_service`),
/// and the producer flag (`UnrestrictedAtomicMgmt::has_producer`) is only reset by the
/// handle's `Drop`. A handle held for the process's life therefore leaked the slot on every
/// SIGKILL; taken per publish, the flag is down only during the copy (a compare-exchange, the
/// copy, an atomic add, a store), so a killed daemon almost always leaves its slot free and
/// its successor writes the same slot. The board has one writer port, so no other process can
/// take the entry meanwhile.
pub struct ScrewWriter<S: Service> {
    writer: Writer<S, u64>,
    slot: u64,
}

impl<S: Service> ScrewWriter<S> {
    /// Takes the first free slot. Fails when another live writer holds the board (a second
    /// daemon on the same prefix) or when every slot is held.
    pub fn new(board: &blackboard::PortFactory<S, u64>) -> Result<Self, ProtocolError> {
        let name = format!(
            "{}",
            iceoryx2::service::port_factory::PortFactory::name(board)
        );
        let writer = board.writer_builder().create().map_err(|e| {
            failed(
                &name,
                format!("{e:?}: another daemon is writing screws on this prefix"),
            )
        })?;
        for slot in 0..limits::SCREW_SLOTS {
            // The probe's handle is dropped at once: the slot is only reserved by this
            // process owning the board's one writer port.
            match writer.entry::<VelocityScrew>(&slot) {
                Ok(_probe) => return Ok(Self { writer, slot }),
                Err(EntryHandleMutError::HandleAlreadyExists) => continue,
                Err(e) => return Err(failed(&name, e)),
            }
        }
        Err(failed(
            &name,
            format!(
                "all {} screw slots are held by daemons killed in the middle of a screw write \
                 while screw readers kept the board open (iceoryx2 0.10 cannot release a dead \
                 writer's entry): restart the screw readers (sim, clients) so the board is \
                 recreated",
                limits::SCREW_SLOTS
            ),
        ))
    }

    /// The slot this writer owns.
    pub fn slot(&self) -> u64 {
        self.slot
    }

    /// Makes `screw` the latest value of this writer's slot: takes the slot's entry handle,
    /// copies, releases it (dropped at the end of this call). Fails only if the entry is
    /// held, which no other process can do while this one owns the writer port.
    #[inline]
    pub fn publish(&self, screw: VelocityScrew) -> Result<(), EntryHandleMutError> {
        self.writer
            .entry::<VelocityScrew>(&self.slot)?
            .update_with_copy(screw);
        Ok(())
    }
}

/// A reader of the screw board: the newest screw over all slots (the largest `publish_ns`;
/// a dead daemon's last screw is older than its successor's), and whether it is new.
pub struct ScrewReader<S: Service> {
    // Declared before the reader port they borrow from.
    entries: Vec<EntryHandle<S, u64, VelocityScrew>>,
    last_values: Vec<Option<BlackboardValue<VelocityScrew>>>,
    _reader: Reader<S, u64>,
    /// (slot, sequence, publish_ns) of the screw [`ScrewReader::next_new`] returned last.
    last_returned: Option<(u64, u64, u64)>,
}

impl<S: Service> ScrewReader<S> {
    pub fn new(board: &blackboard::PortFactory<S, u64>) -> Result<Self, ProtocolError> {
        let name = format!(
            "{}",
            iceoryx2::service::port_factory::PortFactory::name(board)
        );
        let reader = board
            .reader_builder()
            .create()
            .map_err(|e| failed(&name, e))?;
        let entries = (0..limits::SCREW_SLOTS)
            .map(|slot| {
                reader
                    .entry::<VelocityScrew>(&slot)
                    .map_err(|e| failed(&name, e))
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self {
            last_values: entries.iter().map(|_| None).collect(),
            entries,
            _reader: reader,
            last_returned: None,
        })
    }

    /// The newest screw ever written on the board, with its slot (`None` before the first).
    /// Allocates nothing; re-reads only the slots that changed since the previous call.
    pub fn latest(&mut self) -> Option<(u64, VelocityScrew)> {
        let mut best: Option<(u64, VelocityScrew)> = None;
        for (slot, (entry, last)) in self.entries.iter().zip(&mut self.last_values).enumerate() {
            let fresh = !matches!(last, Some(v) if entry.is_up_to_date(v));
            if fresh {
                *last = Some(entry.get());
            }
            if let Some(v) = last {
                let s: VelocityScrew = **v;
                if s.publish_ns != 0 && best.is_none_or(|(_, b)| s.publish_ns > b.publish_ns) {
                    best = Some((slot as u64, s));
                }
            }
        }
        best
    }

    /// The newest screw if it differs from the one this method returned last. A reader
    /// polling slower than the daemon's cycle misses screws: their count is the gap in
    /// `sequence` (per slot; a new daemon restarts it).
    pub fn next_new(&mut self) -> Option<VelocityScrew> {
        let (slot, s) = self.latest()?;
        let id = (slot, s.sequence, s.publish_ns);
        if self.last_returned == Some(id) {
            return None;
        }
        self.last_returned = Some(id);
        Some(s)
    }
}

/// The daemon-status pub-sub (history 1).
pub fn status<S: Service>(
    node: &Node<S>,
    names: &ServiceNames,
) -> Result<publish_subscribe::PortFactory<S, DaemonStatus, ()>, ProtocolError> {
    let name = names.status();
    node.service_builder(&service_name(&name)?)
        .publish_subscribe::<DaemonStatus>()
        .max_publishers(limits::STATUS_PUBLISHERS)
        .max_subscribers(limits::STATUS_SUBSCRIBERS)
        .subscriber_max_buffer_size(limits::STATUS_BUFFER)
        .history_size(1)
        .enable_safe_overflow(true)
        .max_nodes(limits::MAX_NODES)
        .open_or_create()
        .map_err(|e| failed(&name, e))
}

/// The sim's true-pose pub-sub (history 1).
pub fn sim_pose<S: Service>(
    node: &Node<S>,
    names: &ServiceNames,
) -> Result<publish_subscribe::PortFactory<S, SimTruePose, ()>, ProtocolError> {
    let name = names.sim_pose();
    node.service_builder(&service_name(&name)?)
        .publish_subscribe::<SimTruePose>()
        .max_publishers(limits::SIM_POSE_PUBLISHERS)
        .max_subscribers(limits::SIM_POSE_SUBSCRIBERS)
        .subscriber_max_buffer_size(limits::SIM_POSE_BUFFER)
        .history_size(1)
        .enable_safe_overflow(true)
        .max_nodes(limits::MAX_NODES)
        .open_or_create()
        .map_err(|e| failed(&name, e))
}

/// The arm's joint-state pub-sub (history 1: the daemon's goal thread reads the newest when it
/// plans; see [`crate::joints`]).
pub fn joint_state<S: Service>(
    node: &Node<S>,
    names: &ServiceNames,
) -> Result<publish_subscribe::PortFactory<S, ArmJointState, ()>, ProtocolError> {
    let name = names.joint_state();
    node.service_builder(&service_name(&name)?)
        .publish_subscribe::<ArmJointState>()
        .max_publishers(joint_state_limits::PUBLISHERS)
        .max_subscribers(joint_state_limits::SUBSCRIBERS)
        .subscriber_max_buffer_size(joint_state_limits::BUFFER)
        .history_size(1)
        .enable_safe_overflow(true)
        .max_nodes(limits::MAX_NODES)
        .open_or_create()
        .map_err(|e| failed(&name, e))
}

/// Goal service as the daemon (server) builds it: open-or-create with every limit set.
pub fn goal_server_side<S: Service>(
    node: &Node<S>,
    names: &ServiceNames,
    service_limits: ServiceLimits,
) -> Result<request_response::PortFactory<S, GoalRequest, (), GoalResponse, ()>, ProtocolError> {
    let name = names.goal();
    node.service_builder(&service_name(&name)?)
        .request_response::<GoalRequest, GoalResponse>()
        .max_servers(limits::GOAL_SERVERS)
        .max_clients(service_limits.goal_max_clients)
        .max_active_requests_per_client(limits::ACTIVE_REQUESTS_PER_CLIENT)
        .max_response_buffer_size(limits::RESPONSE_BUFFER)
        .max_nodes(limits::MAX_NODES.max(service_limits.goal_max_clients + 4))
        .open_or_create()
        .map_err(|e| failed(&name, e))
}

/// Goal service as a client opens it: open only (an error when no daemon created it), with
/// no limit requested, so it works whatever client limit the daemon configured.
pub fn goal_client_side<S: Service>(
    node: &Node<S>,
    names: &ServiceNames,
) -> Result<request_response::PortFactory<S, GoalRequest, (), GoalResponse, ()>, ProtocolError> {
    let name = names.goal();
    node.service_builder(&service_name(&name)?)
        .request_response::<GoalRequest, GoalResponse>()
        .open()
        .map_err(|e| failed(&name, e))
}

/// Sim control as the sim (server) builds it.
pub fn sim_control_server_side<S: Service>(
    node: &Node<S>,
    names: &ServiceNames,
) -> Result<
    request_response::PortFactory<S, SimControlRequest, (), SimControlResponse, ()>,
    ProtocolError,
> {
    let name = names.sim_control();
    node.service_builder(&service_name(&name)?)
        .request_response::<SimControlRequest, SimControlResponse>()
        .max_servers(limits::SIM_CONTROL_SERVERS)
        .max_clients(limits::SIM_CONTROL_CLIENTS)
        .max_active_requests_per_client(limits::ACTIVE_REQUESTS_PER_CLIENT)
        .max_response_buffer_size(limits::RESPONSE_BUFFER)
        .max_nodes(limits::MAX_NODES)
        .open_or_create()
        .map_err(|e| failed(&name, e))
}

/// Sim control as a client opens it (open only: an error when no sim is running).
pub fn sim_control_client_side<S: Service>(
    node: &Node<S>,
    names: &ServiceNames,
) -> Result<
    request_response::PortFactory<S, SimControlRequest, (), SimControlResponse, ()>,
    ProtocolError,
> {
    let name = names.sim_control();
    node.service_builder(&service_name(&name)?)
        .request_response::<SimControlRequest, SimControlResponse>()
        .open()
        .map_err(|e| failed(&name, e))
}

/// The wake-up event paired with the service called `service` (one of the names above):
/// senders notify after sending, receivers drain their listener and then poll.
pub fn wake_event<S: Service>(
    node: &Node<S>,
    service: &str,
) -> Result<event::PortFactory<S>, ProtocolError> {
    node.service_builder(&service_name(service)?)
        .event()
        .max_notifiers(limits::EVENT_NOTIFIERS)
        .max_listeners(limits::EVENT_LISTENERS)
        .max_nodes(limits::MAX_NODES)
        .open_or_create()
        .map_err(|e| failed(service, e))
}

/// As [`create_node`], choosing whether iceoryx2 installs its SIGINT/SIGTERM handlers
/// (a process that handles signals itself, e.g. with signal-hook, passes `Disabled`).
pub fn create_node_with_signals<S: Service>(
    names: &ServiceNames,
    role: &str,
    mode: iceoryx2::prelude::SignalHandlingMode,
) -> Result<Node<S>, ProtocolError> {
    let node_name = names.node(role);
    let n: NodeName =
        node_name
            .as_str()
            .try_into()
            .map_err(|_| ProtocolError::InvalidServiceName {
                name: node_name.clone(),
            })?;
    NodeBuilder::new()
        .name(&n)
        .signal_handling_mode(mode)
        .create::<S>()
        .map_err(|e| failed(&node_name, e))
}

/// A request [`call`] may deliver more than once.
pub trait Request: core::fmt::Debug + iceoryx2::prelude::ZeroCopySend + Copy {
    /// This request marked with `id`, the same in every copy one call sends, so that the
    /// server answers a repeated copy without executing it again. A request that already has
    /// an id keeps it.
    fn with_call_id(self, id: u32) -> Self;
}

impl Request for crate::GoalRequest {
    fn with_call_id(self, id: u32) -> Self {
        if self.request_id == 0 {
            self.with_request_id(id)
        } else {
            self
        }
    }
}

impl Request for crate::SimControlRequest {
    /// Every op of the sim's control service is safe to repeat (get, render, set a pose).
    fn with_call_id(self, _id: u32) -> Self {
        self
    }
}

/// A fresh nonzero request id: the process id, the clock and a counter, mixed (splitmix64's
/// finaliser), so that ids of different clients and calls almost never meet.
pub fn fresh_request_id() -> u32 {
    use std::sync::atomic::{AtomicU64, Ordering};
    static CALLS: AtomicU64 = AtomicU64::new(0);
    let n = CALLS.fetch_add(1, Ordering::Relaxed);
    let mut z = (u64::from(std::process::id()) << 40)
        ^ crate::monotonic_ns()
        ^ n.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    ((z >> 32) as u32).max(1)
}

/// Sends `request` on `client` and waits up to `timeout` for its answer. A request sent
/// before the server port is connected is never delivered (the server's service may exist a
/// moment before its port), and after a server was SIGKILLed the client may still count its
/// dead connection; so the request is re-sent every 250 ms without an answer (every 5 ms
/// while no server is connected). A copy can therefore arrive after an earlier one was
/// executed but answered late: every copy carries the call's id ([`Request`],
/// [`fresh_request_id`]), and the daemon answers a repeated goal request with the response it
/// gave, without executing it again. Not for hot paths (it sleeps).
pub fn call<S, Req, Resp>(
    client: &iceoryx2::port::client::Client<S, Req, (), Resp, ()>,
    request: Req,
    timeout: core::time::Duration,
) -> Result<Resp, ProtocolError>
where
    S: Service,
    Req: Request,
    Resp: core::fmt::Debug + iceoryx2::prelude::ZeroCopySend + Copy,
{
    use std::time::Instant;
    let request = request.with_call_id(fresh_request_id());
    let end = Instant::now() + timeout;
    let attempt = core::time::Duration::from_millis(250);
    let fail = |reason: String| ProtocolError::Service {
        name: "request-response call".into(),
        reason,
    };
    let mut connected = false;
    while Instant::now() < end {
        let pending = client
            .send_copy(request)
            .map_err(|e| fail(format!("{e:?}")))?;
        if pending.number_of_server_connections() == 0 {
            drop(pending);
            std::thread::sleep(core::time::Duration::from_millis(5));
            continue;
        }
        connected = true;
        let attempt_end = (Instant::now() + attempt).min(end);
        while Instant::now() < attempt_end {
            if let Some(r) = pending.receive().map_err(|e| fail(format!("{e:?}")))? {
                return Ok(*r);
            }
            std::thread::sleep(core::time::Duration::from_micros(200));
        }
    }
    Err(fail(if connected {
        format!("no answer within {timeout:?}")
    } else {
        format!("no server connected within {timeout:?}")
    }))
}
