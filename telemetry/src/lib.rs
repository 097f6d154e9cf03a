//! viservo telemetry: the per-cycle [`TelemetryRecord`] the servo thread fills (fixed size,
//! `Copy`, no allocation), the MCAP [`Recorder`] the logging thread feeds (JSON-schema'd
//! channels that open in Foxglove Studio, rotation by size or time, finished on drop), and the
//! reader that loads a recording back into time series.
//!
//! Channels: "/viservo/cycle" (stage timings, partial pose, task error, set-points),
//! "/viservo/screw", "/viservo/frame" (the measured points), "/viservo/status" (periodic
//! daemon status) and "/sim/pose" (the simulator's true pose, in the sim's own file).
//! All times are CLOCK_MONOTONIC nanoseconds, so the daemon's and the sim's files merge.
//!
//! Usage on the daemon's logging thread:
//! ```no_run
//! use viservo_telemetry::{Recorder, RecorderConfig, TelemetryRecord};
//! let mut recorder = Recorder::create(RecorderConfig::new("/var/lib/viservo/runs", "daemon"))?;
//! let rec = TelemetryRecord::EMPTY; // received from the servo thread
//! recorder.write_cycle(&rec)?;
//! let files = recorder.finish()?;
//! # Ok::<(), viservo_telemetry::TelemetryError>(())
//! ```

mod error;
mod reader;
mod record;
mod recorder;
pub mod wire;

pub use error::TelemetryError;
pub use reader::{read_path, read_recording, recording_files, Recording};
pub use record::{
    PartialPose, SimPoseRecord, StageTimes, StatusRecord, TelemetryRecord, TELEMETRY_ERROR_DIM,
    TELEMETRY_MAX_POINTS,
};
pub use recorder::{file_path, Recorder, RecorderConfig, Rotation};
