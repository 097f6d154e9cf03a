//! `viservo stop`: drops the active goal; the daemon publishes zero screws (status Stopped).

use anyhow::Result;
use viservo_protocol::{GoalOp, GoalRequest, DEFAULT_PREFIX};

use crate::cmd::goal::print_response;
use crate::ipc::{exit_code, Ipc};

#[derive(clap::Args)]
pub struct Args {
    /// Service-name prefix of the daemon.
    #[arg(long, default_value = DEFAULT_PREFIX)]
    pub prefix: String,
}

pub fn run(args: Args) -> Result<i32> {
    exit_code((|| {
        let ipc = Ipc::new(&args.prefix)?;
        let r = ipc.goal_request(GoalRequest::new(GoalOp::Stop))?;
        Ok(print_response("stop", &r))
    })())
}
