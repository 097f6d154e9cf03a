//! Errors of the recorder and the reader. Not on the hot path (only the logging thread and
//! offline tools see them), so they carry the file path and the underlying error.

use std::path::PathBuf;

use thiserror::Error;

#[derive(Debug, Error)]
pub enum TelemetryError {
    /// The recorder configuration cannot work (e.g. a zero rotation limit).
    #[error("invalid recorder configuration: {0}")]
    Config(&'static str),
    /// The recording directory or a file in it could not be created.
    #[error("cannot create telemetry file {path}: {source}")]
    Create {
        path: PathBuf,
        source: std::io::Error,
    },
    /// Writing to an open recording failed; the file was closed and the next write opens a new one.
    #[error("writing telemetry to {path} failed: {source}")]
    Write {
        path: PathBuf,
        source: mcap::McapError,
    },
    /// A recording could not be read from disk.
    #[error("cannot read {path}: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    /// A file is not MCAP (bad magic, corrupt records).
    #[error("{path} is not a readable MCAP file: {source}")]
    Parse {
        path: PathBuf,
        source: mcap::McapError,
    },
    /// A message's JSON does not match its channel's schema.
    #[error("message {index} on {topic} in {path} does not decode: {source}")]
    Decode {
        path: PathBuf,
        topic: String,
        index: u64,
        source: serde_json::Error,
    },
    /// A path given to the reader holds no `.mcap` file.
    #[error("no .mcap file found at {0}")]
    NoFiles(PathBuf),
}
