//! viservo-daemon: the real-time visual-servoing daemon.
//!
//! Threads: the servo thread (fixed-rate or frame-driven cycle: newest frame -> estimate ->
//! law -> screw; real-time set-up once at its start), the goal thread (goal request-response
//! and the SQLite library; builds tasks and swaps them in through a bounded channel) and the
//! logging thread (telemetry records from a bounded channel -> MCAP, latency histograms, and
//! the periodic status). The servo thread allocates, locks, logs and does I/O beyond iceoryx2
//! never; the binary's counting allocator proves the first and reports it in the status.

pub mod alloc_count;
pub mod config;
pub mod convergence;
pub mod cycle;
pub mod goals;
pub mod laws;
pub mod library;
pub mod library_relays;
pub mod plan;
pub mod rate;
pub mod rt;
pub mod runtime;
pub mod servo_io;
pub mod stall;
pub mod stats;
pub mod stereo;
pub mod stereo_task;
pub mod task;
