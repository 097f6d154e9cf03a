//! `viservo-daemon --config config/daemon.toml`: the servo daemon (see daemon/README.md).
//!
//! Exit codes: 0 clean exit (also after SIGTERM/SIGINT, and `--check-config` on a valid file),
//! 1 runtime failure (IPC, library, thread), 2 invalid configuration or usage, 3 a `required`
//! real-time setting could not be applied.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

use clap::Parser;
use viservo_daemon::alloc_count::CountingAllocator;
use viservo_daemon::config::{Config, Mode, Wake};
use viservo_daemon::rate;
use viservo_daemon::rt::{self, Outcome};
use viservo_daemon::runtime::{self, RuntimeError};

/// Counts heap allocations made on the servo thread inside a cycle (reported in the status).
#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

#[derive(Debug, Parser)]
#[command(
    name = "viservo-daemon",
    version,
    about = "Real-time visual servoing daemon"
)]
struct Args {
    /// TOML configuration (every field optional; see config/daemon.toml).
    #[arg(long, default_value = "config/daemon.toml")]
    config: PathBuf,
    /// Parse and validate the configuration, print the effective one, exit (0 ok, 2 invalid).
    #[arg(long)]
    check_config: bool,
    /// Run the clock-mode rate limiter with no work for SECONDS and print its lateness.
    #[arg(long, value_name = "SECONDS")]
    bare_loop: Option<f64>,
    /// With --bare-loop: print one JSON object.
    #[arg(long)]
    json: bool,
    /// Override service.prefix.
    #[arg(long)]
    prefix: Option<String>,
    /// Override library.path.
    #[arg(long, value_name = "PATH")]
    library: Option<PathBuf>,
    /// Override telemetry.dir and enable telemetry.
    #[arg(long, value_name = "DIR")]
    telemetry_dir: Option<PathBuf>,
    /// Override schedule.rate_hz.
    #[arg(long, value_name = "HZ")]
    rate_hz: Option<f64>,
    /// Override schedule.mode.
    #[arg(long, value_enum)]
    mode: Option<ModeArg>,
    /// Override schedule.wake.
    #[arg(long, value_enum)]
    wake: Option<WakeArg>,
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum ModeArg {
    Clock,
    Frame,
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum WakeArg {
    BusyPoll,
    Event,
}

const EXIT_RUNTIME: u8 = 1;
const EXIT_CONFIG: u8 = 2;
const EXIT_REALTIME: u8 = 3;

fn load(args: &Args) -> Result<Config, String> {
    let mut cfg = Config::load(&args.config).map_err(|e| e.to_string())?;
    if let Some(p) = &args.prefix {
        cfg.service.prefix = p.clone();
    }
    if let Some(p) = &args.library {
        cfg.library.path = p.clone();
    }
    if let Some(d) = &args.telemetry_dir {
        cfg.telemetry.dir = d.clone();
        cfg.telemetry.enabled = true;
    }
    if let Some(r) = args.rate_hz {
        cfg.schedule.rate_hz = r;
        // Keep the budget meaningful at a lower rate given on the command line.
        cfg.schedule.budget_us = cfg.schedule.budget_us.min(0.5e6 / r.max(f64::MIN_POSITIVE));
        cfg.schedule.spin_us = cfg.schedule.spin_us.min(0.5e6 / r.max(f64::MIN_POSITIVE));
    }
    if let Some(m) = args.mode {
        cfg.schedule.mode = match m {
            ModeArg::Clock => Mode::Clock,
            ModeArg::Frame => Mode::Frame,
        };
    }
    if let Some(w) = args.wake {
        cfg.schedule.wake = match w {
            WakeArg::BusyPoll => Wake::BusyPoll,
            WakeArg::Event => Wake::Event,
        };
    }
    cfg.validate(&args.config)
        .map_err(|e| format!("{e} (after command-line overrides)"))?;
    Ok(cfg)
}

fn log_outcome(setting: &str, outcome: &Outcome) {
    match outcome {
        Outcome::Applied => tracing::info!("{setting}: applied"),
        Outcome::NotRequested => tracing::info!("{setting}: off"),
        Outcome::Failed(reason) => {
            tracing::warn!("{setting}: not applied ({reason}); continuing (preferred)")
        }
    }
}

fn bare_loop(cfg: &Config, seconds: f64, json: bool) -> ExitCode {
    let report = match rt::setup_thread(&cfg.realtime) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("viservo-daemon: {e}");
            return ExitCode::from(EXIT_REALTIME);
        }
    };
    let spin = report.spin_allowed();
    let spin_ns = (cfg.schedule.spin_us * 1e3) as u64;
    let result = match rate::bare_loop(
        cfg.schedule.rate_hz,
        spin_ns,
        spin,
        seconds,
        cfg.budget_ns(),
    ) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("viservo-daemon: {e}");
            return ExitCode::from(EXIT_RUNTIME);
        }
    };
    if json {
        match serde_json::to_string(&result) {
            Ok(s) => println!("{s}"),
            Err(e) => {
                eprintln!("viservo-daemon: {e}");
                return ExitCode::from(EXIT_RUNTIME);
            }
        }
    } else {
        let l = &result.lateness_us;
        println!(
            "bare loop {} Hz for {} s (spin {}): {} cycles, {} late > 1 period (deadline misses), {} late > the {} us budget",
            result.rate_hz,
            result.seconds,
            result.spin,
            result.cycles,
            result.deadline_misses,
            result.late_over_budget,
            result.budget_us
        );
        println!(
            "lateness us: p50 {:.1}  p90 {:.1}  p99 {:.1}  p99.9 {:.1}  max {:.1}  (n = {})",
            l.p50, l.p90, l.p99, l.p999, l.max, l.count
        );
    }
    ExitCode::SUCCESS
}

fn main() -> ExitCode {
    let args = Args::parse();
    // iceoryx2 logs only errors unless IOX2_LOG_LEVEL says otherwise (its "no config file"
    // notice is not an error of ours).
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();

    let cfg = match load(&args) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("viservo-daemon: invalid configuration: {e}");
            return ExitCode::from(EXIT_CONFIG);
        }
    };
    if args.check_config {
        println!("# effective configuration of {}", args.config.display());
        print!("{cfg}");
        return ExitCode::SUCCESS;
    }
    if let Some(seconds) = args.bare_loop {
        if !(seconds.is_finite() && seconds > 0.0) {
            eprintln!("viservo-daemon: --bare-loop needs a duration > 0 s");
            return ExitCode::from(EXIT_CONFIG);
        }
        return bare_loop(&cfg, seconds, args.json);
    }

    let shutdown = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        if let Err(e) = signal_hook::flag::register(signal, shutdown.clone()) {
            eprintln!("viservo-daemon: cannot install the signal handler: {e}");
            return ExitCode::from(EXIT_RUNTIME);
        }
    }
    match rt::lock_memory(cfg.realtime.mlockall) {
        Ok(o) => log_outcome("realtime.mlockall", &o),
        Err(e) => {
            eprintln!("viservo-daemon: {e}");
            return ExitCode::from(EXIT_REALTIME);
        }
    }
    tracing::info!(
        "viservo-daemon: prefix `{}`, {:?} mode at {} Hz, budget {} us, library {}",
        cfg.service.prefix,
        cfg.schedule.mode,
        cfg.schedule.rate_hz,
        cfg.schedule.budget_us,
        cfg.library.path.display()
    );
    let result = runtime::run(&cfg, shutdown, |report| {
        log_outcome("realtime.fifo", &report.fifo);
        log_outcome("realtime.affinity", &report.affinity);
        tracing::info!(
            "servo thread spins before deadlines: {}",
            report.spin_allowed()
        );
        if cfg.schedule.mode == Mode::Frame
            && cfg.schedule.wake == Wake::BusyPoll
            && report.fifo.applied()
        {
            tracing::warn!(
                "schedule.wake = \"busy-poll\" under SCHED_FIFO would be throttled by the kernel: \
                 waiting on the frame event instead (set realtime.fifo = \"off\" to busy-poll)"
            );
        }
    });
    match result {
        Ok(()) => {
            let connecting = viservo_daemon::alloc_count::allocations_connecting_peers();
            if connecting > 0 {
                tracing::info!(
                    "screw listeners that joined mid-cycle were connected inside their cycles: \
                     {connecting} allocations by iceoryx2 (not in allocations_in_cycles)"
                );
            }
            tracing::info!("viservo-daemon: stopped cleanly");
            ExitCode::SUCCESS
        }
        Err(RuntimeError::Realtime(e)) => {
            eprintln!("viservo-daemon: {e}");
            ExitCode::from(EXIT_REALTIME)
        }
        Err(e) => {
            eprintln!("viservo-daemon: {e}");
            ExitCode::from(EXIT_RUNTIME)
        }
    }
}
