//! `viservo`: the client of the viservo daemon (goals, status, library, demo, bench) and the
//! offline tools (homography, compare-estimators, simulate, stability, plot).

mod cmd;
mod ipc;
mod plots;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "viservo",
    version,
    about = "viservo: real-time visual servoing client and tools"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run daemon + sim, teach a goal, servo to convergence, print a summary, write plots.
    Demo(cmd::demo::Args),
    /// Submit a goal to the daemon (taught, rendered at a pose, or from a file).
    Goal(cmd::goal::Args),
    /// Print the daemon's status (once, or --watch).
    Status(cmd::status::Args),
    /// Stop the active task (the daemon publishes zero screws).
    Stop(cmd::stop::Args),
    /// The daemon's goal library: list, add, show, remove.
    Library(cmd::library::Args),
    /// Benchmarks: the daemon end to end against raw iceoryx2, or `bench geometry`.
    Bench(cmd::bench::Args),
    /// Plot a recorded run (MCAP) as the papers' figures.
    Plot(cmd::plot::Args),
    /// Closed-loop simulation of a scenario file (in process).
    Simulate(cmd::simulate::Args),
    /// Stability conditions of the 2.5D law (Malis Sec. 4).
    Stability(cmd::stability::Args),
    /// Estimate a homography from JSON on stdin and decompose it (offline tool).
    Homography(cmd::homography::Args),
    /// Reproduce Malis Sec. 5 (Figures 14-18): accuracy of EL, VP, HL and DLT under noise.
    CompareEstimators(cmd::compare::Args),
    /// Internal: a frame source process used by `viservo bench`.
    #[command(hide = true)]
    BenchSource(cmd::bench::source::Args),
}

fn main() {
    let cli = Cli::parse();
    let code = match cli.command {
        Command::Demo(a) => cmd::demo::run(a),
        Command::Goal(a) => cmd::goal::run(a),
        Command::Status(a) => cmd::status::run(a),
        Command::Stop(a) => cmd::stop::run(a),
        Command::Library(a) => cmd::library::run(a),
        Command::Bench(a) => cmd::bench::run(a),
        Command::Plot(a) => cmd::plot::run(a),
        Command::Simulate(a) => cmd::simulate::run(a),
        Command::Stability(a) => cmd::stability::run(a),
        Command::Homography(a) => cmd::homography::run(a),
        Command::CompareEstimators(a) => cmd::compare::run(a),
        Command::BenchSource(a) => cmd::bench::source::run(a),
    };
    match code {
        Ok(c) => std::process::exit(c),
        Err(e) => {
            eprintln!("viservo: {e:#}");
            std::process::exit(1);
        }
    }
}
