//! Client-side iceoryx2 helpers: one node per command, request-response round trips with a
//! timeout, the daemon's latest status. A daemon or sim that is not running is a
//! [`NotRunning`] error, which the commands turn into exit code 2.

use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use iceoryx2::node::Node;
use iceoryx2::prelude::*;
use nalgebra::Vector3;
use viservo_geometry::Pose;
use viservo_protocol::services;
use viservo_protocol::{
    DaemonStatus, GoalRequest, GoalResponse, PoseWire, ServiceNames, SimControlRequest,
    SimControlResponse, SimOp,
};

/// How long a request waits for its answer before the peer is declared not running.
pub const REQUEST_TIMEOUT: Duration = Duration::from_secs(3);

/// The daemon or the sim does not answer (no service, no server, or no reply in time).
#[derive(Debug)]
pub struct NotRunning {
    pub what: &'static str,
    pub prefix: String,
    pub detail: String,
}

impl std::fmt::Display for NotRunning {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} is not running (service prefix `{}`): {}",
            self.what, self.prefix, self.detail
        )
    }
}

impl std::error::Error for NotRunning {}

/// Maps a command's result to its exit code: [`NotRunning`] prints its message and gives 2;
/// other errors propagate (exit 1 in main).
pub fn exit_code(result: Result<i32>) -> Result<i32> {
    match result {
        Err(e) if e.downcast_ref::<NotRunning>().is_some() => {
            eprintln!("viservo: {e:#}");
            Ok(2)
        }
        other => other,
    }
}

/// One client node under a service prefix.
pub struct Ipc {
    node: Node<ipc::Service>,
    names: ServiceNames,
}

impl Ipc {
    pub fn new(prefix: &str) -> Result<Self> {
        set_log_level_from_env_or(LogLevel::Error);
        let names = ServiceNames::new(prefix)?;
        let node = NodeBuilder::new()
            .name(&names.node("client").as_str().try_into()?)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .context("creating the iceoryx2 node")?;
        // A daemon or sim killed with SIGKILL leaves its node; cleaning it makes its services
        // disappear, so "not running" is detected instead of waiting on a dead server.
        node.try_cleanup_dead_nodes();
        Ok(Self { node, names })
    }

    pub fn node(&self) -> &Node<ipc::Service> {
        &self.node
    }

    pub fn names(&self) -> &ServiceNames {
        &self.names
    }

    fn not_running(&self, what: &'static str, detail: impl Into<String>) -> anyhow::Error {
        NotRunning {
            what,
            prefix: self.names.prefix().to_string(),
            detail: detail.into(),
        }
        .into()
    }

    /// One request to the sim's control service.
    pub fn sim_request(&self, op: SimOp, pose: PoseWire) -> Result<SimControlResponse> {
        let service = services::sim_control_client_side(&self.node, &self.names)
            .map_err(|e| self.not_running("viservo-sim", e.to_string()))?;
        let client = service
            .client_builder()
            .create()
            .context("sim control client")?;
        let answer = round_trip(&client, SimControlRequest::new(op, pose), || ())?;
        if let Some(r) = answer {
            return Ok(r);
        }
        Err(self.not_running("viservo-sim", "no answer to a control request within 3 s"))
    }

    /// Waits until the daemon's goal service exists (a starting daemon publishes its status
    /// before its goal server is up).
    pub fn wait_goal_service(&self, timeout: Duration) -> Result<()> {
        let deadline = Instant::now() + timeout;
        loop {
            match services::goal_client_side(&self.node, &self.names) {
                Ok(_) => return Ok(()),
                Err(e) if Instant::now() >= deadline => {
                    return Err(self.not_running("viservo-daemon", e.to_string()))
                }
                Err(_) => std::thread::sleep(Duration::from_millis(20)),
            }
        }
    }

    /// One request to the daemon's goal service.
    pub fn goal_request(&self, request: GoalRequest) -> Result<GoalResponse> {
        let service = services::goal_client_side(&self.node, &self.names)
            .map_err(|e| self.not_running("viservo-daemon", e.to_string()))?;
        let client = service.client_builder().create().context("goal client")?;
        let event = services::wake_event(&self.node, &self.names.goal())?;
        let notifier = event.notifier_builder().create().context("goal notifier")?;
        // The daemon's goal thread may sleep on this event; without it, it finds the request
        // at its next poll.
        let answer = round_trip(&client, request, || {
            let _ = notifier.notify();
        })?;
        if let Some(r) = answer {
            return Ok(r);
        }
        Err(self.not_running("viservo-daemon", "no answer to a goal request within 3 s"))
    }

    /// The daemon's latest status (history 1), waiting up to `timeout` for one.
    pub fn status(&self, timeout: Duration) -> Result<DaemonStatus> {
        let service = services::status(&self.node, &self.names)?;
        let subscriber = service
            .subscriber_builder()
            .create()
            .context("status subscriber")?;
        let deadline = Instant::now() + timeout;
        loop {
            let mut latest = None;
            while let Some(s) = subscriber.receive().context("receiving the status")? {
                latest = Some(*s);
            }
            if let Some(s) = latest {
                return Ok(s);
            }
            if Instant::now() >= deadline {
                return Err(self.not_running(
                    "viservo-daemon",
                    format!("no status published within {:.1} s", timeout.as_secs_f64()),
                ));
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }
}

/// Sends `request` and waits up to [`REQUEST_TIMEOUT`] for the answer. A request sent while no
/// server is connected (a daemon restarting) is never delivered, so it is sent again until a
/// server sees it. `None` when nobody answered in time.
fn round_trip<Req, Resp>(
    client: &iceoryx2::port::client::Client<ipc::Service, Req, (), Resp, ()>,
    request: Req,
    notify: impl Fn(),
) -> Result<Option<Resp>>
where
    Req: std::fmt::Debug + ZeroCopySend + Copy,
    Resp: std::fmt::Debug + ZeroCopySend + Copy,
{
    let deadline = Instant::now() + REQUEST_TIMEOUT;
    while Instant::now() < deadline {
        let pending = client.send_copy(request).context("sending a request")?;
        notify();
        if pending.number_of_server_connections() == 0 {
            drop(pending);
            std::thread::sleep(Duration::from_millis(20));
            continue;
        }
        while Instant::now() < deadline {
            if let Some(r) = pending.receive().context("receiving an answer")? {
                return Ok(Some(*r));
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    Ok(None)
}

/// A pose given on the command line as tx ty tz (m) rx ry rz (theta-u, rad).
pub fn pose_wire_from_args(v: &[f64]) -> Result<PoseWire> {
    anyhow::ensure!(v.len() == 6, "a pose is 6 numbers: tx ty tz rx ry rz");
    anyhow::ensure!(
        v.iter().all(|x| x.is_finite()),
        "a pose component is not finite"
    );
    Ok(PoseWire {
        translation: [v[0], v[1], v[2]],
        theta_u: [v[3], v[4], v[5]],
    })
}

pub fn pose_from_wire(p: &PoseWire) -> Pose {
    Pose::from_translation_theta_u(&Vector3::from(p.translation), &Vector3::from(p.theta_u))
}

pub fn pose_to_wire(p: &Pose) -> PoseWire {
    let tu = p.theta_u();
    PoseWire {
        translation: p.translation.into(),
        theta_u: [tu.x, tu.y, tu.z],
    }
}
