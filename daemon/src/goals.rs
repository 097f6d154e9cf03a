//! The goal service's logic, without IPC: validate each request, answer accepted/rejected
//! with a reason, build tasks off the servo thread and hand them over through a bounded
//! channel; old tasks come back through another channel and are dropped here.

use crossbeam::channel::{Receiver, Sender, TrySendError};
use viservo_protocol::{
    monotonic_ns, text, FeatureFrame, GoalOp, GoalRequest, GoalResponse, GoalSpec, RejectCode,
    MAX_LIST_NAMES, PROTOCOL_VERSION,
};

use viservo_protocol::goal::planner_flags;
use viservo_protocol::PlannerKind;

use crate::library::{check_name, Library, LibraryError};
use crate::library_relays;
use crate::task::{build_task_with_joints, Rejection, Task, TaskDefaults};

/// What the goal side asks the servo thread to do between two cycles.
pub enum Command {
    SetTask(Box<Task>),
    Stop,
}

pub struct GoalHandler {
    defaults: TaskDefaults,
    library: Library,
    commands: Sender<Command>,
    retired: Receiver<Box<Task>>,
    last_goal_id: u64,
    /// The newest frame of the served camera seen by the goal thread's own subscriber, and
    /// when it was received (CLOCK_MONOTONIC ns, 0 = never): the initial image of a plan.
    view: Box<FeatureFrame>,
    view_receive_ns: u64,
    /// A view older than this is not used for planning.
    view_timeout_ns: u64,
    /// The arm's newest joint state (its `stamp_ns` decides its age) and the oldest age used.
    joints: Option<viservo_protocol::ArmJointState>,
    joint_timeout_ns: u64,
    /// Match-graph threshold of relays from the library (`library.relay_min_shared`).
    relay_min_shared: usize,
    /// The planning end of the active stereo task, if any.
    stereo_planner: Option<crate::stereo::StereoPlanner>,
    /// The latest answers to requests that carried an id, for their repeated copies.
    answered: Box<AnsweredRequests>,
}

/// How many answered requests are remembered: a client re-sends within a quarter second, so
/// a copy finds its answer here unless more than this many other clients' requests came in
/// between.
const ANSWERED_REQUESTS: usize = 8;

/// A ring of the latest (request id, op, response) answered.
struct AnsweredRequests {
    entries: [Option<(u32, u32, GoalResponse)>; ANSWERED_REQUESTS],
    next: usize,
}

impl AnsweredRequests {
    fn new() -> Self {
        Self {
            entries: [None; ANSWERED_REQUESTS],
            next: 0,
        }
    }

    fn find(&self, req: &GoalRequest) -> Option<GoalResponse> {
        self.entries.iter().flatten().find_map(|(id, op, r)| {
            (req.request_id != 0 && *id == req.request_id && *op == req.op).then_some(*r)
        })
    }

    fn remember(&mut self, req: &GoalRequest, response: GoalResponse) {
        if req.request_id != 0 {
            self.entries[self.next] = Some((req.request_id, req.op, response));
            self.next = (self.next + 1) % ANSWERED_REQUESTS;
        }
    }
}

fn unix_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

fn library_rejection(e: LibraryError) -> Rejection {
    match e {
        LibraryError::Exists(_) | LibraryError::InvalidName(_) => {
            Rejection::new(RejectCode::InvalidName, e.to_string())
        }
        _ => Rejection::new(RejectCode::Library, e.to_string()),
    }
}

impl GoalHandler {
    pub fn new(
        defaults: TaskDefaults,
        library: Library,
        commands: Sender<Command>,
        retired: Receiver<Box<Task>>,
    ) -> Self {
        Self {
            defaults,
            library,
            commands,
            retired,
            last_goal_id: 0,
            view: Box::new(FeatureFrame::EMPTY),
            view_receive_ns: 0,
            view_timeout_ns: 100_000_000,
            joints: None,
            joint_timeout_ns: 500_000_000,
            relay_min_shared: 8,
            stereo_planner: None,
            answered: Box::new(AnsweredRequests::new()),
        }
    }

    /// Joint states older than `ns` are not used for planning.
    pub fn with_joint_timeout(mut self, ns: u64) -> Self {
        self.joint_timeout_ns = ns;
        self
    }

    /// Two library images are joined in the relay graph when they share >= `n` feature ids.
    pub fn with_relay_min_shared(mut self, n: usize) -> Self {
        self.relay_min_shared = n;
        self
    }

    /// Keeps the arm's joint state (from the `<prefix>/joints` service) when it is usable.
    pub fn observe_joints(&mut self, state: &viservo_protocol::ArmJointState) {
        if state.is_usable() {
            self.joints = Some(*state);
        }
    }

    /// The joint angles if they are fresh (stamped at most the joint timeout ago).
    fn fresh_joints(&self) -> Option<[f64; 6]> {
        let s = self.joints.as_ref()?;
        (monotonic_ns().saturating_sub(s.stamp_ns) <= self.joint_timeout_ns).then_some(s.joints)
    }

    /// Frames older than `ns` are not used as the initial image of a plan.
    pub fn with_view_timeout(mut self, ns: u64) -> Self {
        self.view_timeout_ns = ns;
        self
    }

    /// Keeps `frame` as the current view when it is of the served camera (`receive_ns`:
    /// CLOCK_MONOTONIC when it was taken).
    pub fn observe_frame(&mut self, frame: &FeatureFrame, receive_ns: u64) {
        if frame.camera_id == self.defaults.camera_id {
            *self.view = *frame;
            self.view_receive_ns = receive_ns;
        }
    }

    /// The current view if it is fresh.
    fn fresh_view(&self) -> Option<&FeatureFrame> {
        let fresh = self.view_receive_ns != 0
            && monotonic_ns().saturating_sub(self.view_receive_ns) <= self.view_timeout_ns;
        fresh.then_some(&*self.view)
    }

    /// Plans the active stereo task's calibration views if they have arrived (Ruf-Horaud
    /// Sec. 2.4-5, tens of ms at most); true when a plan was sent back.
    pub fn poll_planning(&mut self) -> bool {
        self.stereo_planner.as_mut().is_some_and(|p| p.poll())
    }

    /// Drops the tasks the servo thread handed back (here, off the servo thread).
    pub fn collect_retired(&mut self) -> usize {
        self.retired.try_iter().count()
    }

    /// Answers one request; a repeated copy of one answered recently (same nonzero
    /// `request_id` and op) gets the same response and is not executed again.
    pub fn handle(&mut self, req: &GoalRequest) -> GoalResponse {
        if let Some(r) = self.answered.find(req) {
            return r;
        }
        let mut response = match self.dispatch(req) {
            Ok(r) => r,
            Err(rej) => GoalResponse::reject(req.op, rej.code, &rej.reason),
        };
        response.name = req.name;
        self.answered.remember(req, response);
        response
    }

    fn dispatch(&mut self, req: &GoalRequest) -> Result<GoalResponse, Rejection> {
        if req.version != PROTOCOL_VERSION {
            return Err(Rejection::new(
                RejectCode::VersionMismatch,
                format!(
                    "protocol version {} (daemon speaks {PROTOCOL_VERSION})",
                    req.version
                ),
            ));
        }
        let op = req.op().ok_or_else(|| {
            Rejection::new(RejectCode::UnknownValue, format!("unknown op {}", req.op))
        })?;
        let name = || {
            req.name()
                .map_err(|e| Rejection::new(RejectCode::InvalidName, e.to_string()))
                .and_then(|n| check_name(n).map(|_| n).map_err(library_rejection))
        };
        match op {
            GoalOp::SetGoal => self.activate(req.op, &req.spec),
            GoalOp::Stop => {
                self.send(Command::Stop)?;
                Ok(GoalResponse::accept(
                    req.op,
                    "stopped: zero screws until a new goal",
                ))
            }
            GoalOp::LibraryList => {
                let (names, total) = self
                    .library
                    .list(req.list_offset as usize, MAX_LIST_NAMES)
                    .map_err(library_rejection)?;
                let mut r = GoalResponse::accept(req.op, &format!("{total} goals"));
                r.total_names = total as u32;
                for (slot, n) in r.names.iter_mut().zip(&names) {
                    *slot = text::encode_lossy(n);
                }
                r.n_names = names.len().min(MAX_LIST_NAMES) as u32;
                Ok(r)
            }
            GoalOp::LibraryAdd => {
                let name = name()?;
                check_points(&req.spec)?;
                self.library
                    .add(name, &req.spec)
                    .map_err(library_rejection)?;
                Ok(GoalResponse::accept(req.op, &format!("stored `{name}`")))
            }
            GoalOp::LibraryShow => {
                let name = name()?;
                let spec = self.lookup(name)?;
                let mut r = GoalResponse::accept(req.op, &format!("goal `{name}`"));
                r.spec = spec;
                Ok(r)
            }
            GoalOp::LibraryRemove => {
                let name = name()?;
                if self.library.remove(name).map_err(library_rejection)? {
                    Ok(GoalResponse::accept(req.op, &format!("removed `{name}`")))
                } else {
                    Err(Rejection::new(
                        RejectCode::NotFound,
                        format!("no goal named `{name}`"),
                    ))
                }
            }
            GoalOp::LibraryActivate => {
                let spec = self.lookup(name()?)?;
                self.activate(req.op, &spec)
            }
        }
    }

    fn lookup(&self, name: &str) -> Result<GoalSpec, Rejection> {
        self.library
            .get(name)
            .map_err(library_rejection)?
            .ok_or_else(|| Rejection::new(RejectCode::NotFound, format!("no goal named `{name}`")))
    }

    fn activate(&mut self, op: u32, spec: &GoalSpec) -> Result<GoalResponse, Rejection> {
        let goal_id = unix_ns().max(self.last_goal_id + 1);
        let relays = if spec.options.planner_flags & planner_flags::RELAYS_FROM_LIBRARY != 0
            && spec.options.planner == PlannerKind::Relay as u32
        {
            let stored = self
                .library
                .goals_of_camera(spec.camera_id)
                .map_err(library_rejection)?;
            Some(library_relays::resolve(
                spec,
                self.fresh_view(),
                &stored,
                self.relay_min_shared,
            )?)
        } else {
            None
        };
        let spec = relays.as_ref().map_or(spec, |r| &r.spec);
        let joints = self.fresh_joints();
        let mut task = build_task_with_joints(
            spec,
            &self.defaults,
            goal_id,
            self.fresh_view(),
            joints.as_ref(),
        )?;
        let (n, law, planner) = (task.n, task.law_kind.name(), task.planner);
        let stereo_planner = task.stereo_planner.take();
        let stereo = task.second.is_some();
        self.collect_retired();
        self.send(Command::SetTask(Box::new(task)))?;
        self.last_goal_id = goal_id;
        // The previous stereo task's planning end (if any) goes with its task.
        self.stereo_planner = stereo_planner;
        let summary = match planner {
            _ if stereo => format!(
                "calibrating, then tracking the stereo task to {n} points with the {law} law"
            ),
            viservo_protocol::PlannerKind::None => {
                format!("servoing to {n} points with the {law} law")
            }
            p => format!(
                "tracking the {} plan to {n} points with the {law} law",
                p.name()
            ),
        };
        let summary = match &relays {
            None => summary,
            Some(r) => format!(
                "{summary} via library relays {}{}",
                r.names.join(", "),
                if r.dropped_points > 0 {
                    format!(
                        " ({} goal points unseen by a relay left out)",
                        r.dropped_points
                    )
                } else {
                    String::new()
                }
            ),
        };
        let mut r = GoalResponse::accept(op, &summary);
        r.goal_id = goal_id;
        if let Some(relays) = &relays {
            // The relays used, in visiting order (at most MAX_RELAY_IMAGES < MAX_LIST_NAMES).
            for (slot, name) in r.names.iter_mut().zip(&relays.names) {
                *slot = text::encode_lossy(name);
            }
            r.n_names = relays.names.len().min(MAX_LIST_NAMES) as u32;
            r.total_names = r.n_names;
        }
        Ok(r)
    }

    fn send(&self, command: Command) -> Result<(), Rejection> {
        self.commands.try_send(command).map_err(|e| match e {
            TrySendError::Full(_) => Rejection::new(
                RejectCode::Busy,
                "the servo thread has not taken the previous command yet",
            ),
            TrySendError::Disconnected(_) => {
                Rejection::new(RejectCode::Busy, "the daemon is shutting down")
            }
        })
    }
}

/// Checks a goal's points before it is stored: 1..=64 valid, finite points with unique ids.
fn check_points(spec: &GoalSpec) -> Result<(), Rejection> {
    let n = spec.goal.n_points as usize;
    if n == 0 || n > viservo_protocol::MAX_FRAME_POINTS {
        return Err(Rejection::new(
            RejectCode::PointCount,
            format!("{n} goal points: 1..=64 are accepted"),
        ));
    }
    let points = spec.goal.points();
    for (i, p) in points.iter().enumerate() {
        if !p.is_valid() || !p.u.is_finite() || !p.v.is_finite() {
            return Err(Rejection::new(
                RejectCode::InvalidValue,
                format!("goal point {i} is invalid or not finite"),
            ));
        }
        if points[..i].iter().any(|q| q.id == p.id) {
            return Err(Rejection::new(
                RejectCode::DuplicateIds,
                format!("goal id {} appears twice", p.id),
            ));
        }
    }
    Ok(())
}
