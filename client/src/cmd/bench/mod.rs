//! `viservo bench ...`: measured speed, never asserted in tests.
//! `viservo bench [--rate ..]` runs the daemon end to end (runtime.rs);
//! `viservo bench geometry` times the solvers (geometry.rs).

pub mod geometry;
pub mod runtime;
pub mod source;

#[derive(clap::Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct Args {
    #[command(subcommand)]
    pub what: Option<What>,
    #[command(flatten)]
    pub runtime: runtime::Args,
}

#[derive(clap::Subcommand)]
pub enum What {
    /// Per-call median and p99 of each estimator and of the decomposition.
    Geometry(geometry::Args),
}

pub fn run(args: Args) -> anyhow::Result<i32> {
    match args.what {
        Some(What::Geometry(a)) => geometry::run(a),
        None => runtime::run(args.runtime),
    }
}
