//! The MCAP recorder: JSON messages with JSON Schemas on the channels of [`crate::wire`], files
//! rotated by size or by recorded time span, flushed periodically, finished on drop.
//!
//! It allocates and does file I/O: run it on a logging thread, never on the servo thread.

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::fs::{File, OpenOptions};
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use mcap::records::{MessageHeader, Metadata};
use mcap::{Channel, Compression, Schema, WriteOptions, Writer};
use serde::Serialize;

use crate::error::TelemetryError;
use crate::record::{SimPoseRecord, StatusRecord, TelemetryRecord};
use crate::wire::{self, CycleMsg, FrameMsg, ScrewMsg, SimPoseMsg, StatusMsg, TOPICS};

/// When to close the current file and start the next one. `None` disables a limit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Rotation {
    /// Close the file before its message payload (uncompressed JSON bytes) would exceed this.
    /// The file on disk is smaller (LZ4 chunks) plus a few KiB of index.
    pub max_bytes: Option<u64>,
    /// Close the file before a message more than this many ns (log time) after its first one.
    pub max_span_ns: Option<u64>,
}

impl Rotation {
    /// No rotation: one file for the whole run.
    pub const NEVER: Rotation = Rotation {
        max_bytes: None,
        max_span_ns: None,
    };
}

impl Default for Rotation {
    /// 256 MiB or one hour per file, whichever comes first (about 45 min at 1 kHz, 12 points).
    fn default() -> Self {
        Rotation {
            max_bytes: Some(256 << 20),
            max_span_ns: Some(3_600_000_000_000),
        }
    }
}

/// Where and how to record.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RecorderConfig {
    /// Directory of the files (created if missing).
    pub dir: PathBuf,
    /// Files are named `{stem}-{index:04}.mcap`; indices already on disk are skipped, so a
    /// restarted process never overwrites an earlier recording.
    pub stem: String,
    pub rotation: Rotation,
    /// Close the current chunk and flush to disk when this many ns of log time have passed
    /// since the last flush, so a crash loses at most that much.
    pub flush_every_ns: Option<u64>,
    /// LZ4-compress the chunks (see `start_file` for why not zstd).
    pub compress: bool,
}

impl RecorderConfig {
    /// Defaults: [`Rotation::default`], flush every second, compressed.
    pub fn new(dir: impl Into<PathBuf>, stem: impl Into<String>) -> Self {
        RecorderConfig {
            dir: dir.into(),
            stem: stem.into(),
            rotation: Rotation::default(),
            flush_every_ns: Some(1_000_000_000),
            compress: true,
        }
    }

    fn validate(&self) -> Result<(), TelemetryError> {
        if self.stem.is_empty() || self.stem.contains(std::path::MAIN_SEPARATOR) {
            return Err(TelemetryError::Config(
                "stem must be a non-empty file name without separators",
            ));
        }
        if self.rotation.max_bytes == Some(0) || self.rotation.max_span_ns == Some(0) {
            return Err(TelemetryError::Config(
                "a rotation limit of 0 would rotate on every message",
            ));
        }
        if self.flush_every_ns == Some(0) {
            return Err(TelemetryError::Config(
                "flush_every_ns of 0 would flush on every message",
            ));
        }
        Ok(())
    }
}

/// One open MCAP file.
struct OpenFile {
    writer: Writer<'static, BufWriter<File>>,
    path: PathBuf,
    channel_ids: [Option<u16>; TOPICS.len()],
    sequences: [u32; TOPICS.len()],
    payload_bytes: u64,
    first_log_ns: Option<u64>,
    last_flush_ns: u64,
}

/// Writes telemetry to rotating MCAP files. Dropping it finishes the current file.
pub struct Recorder {
    config: RecorderConfig,
    current: Option<OpenFile>,
    next_index: u32,
    files: Vec<PathBuf>,
    messages: u64,
}

impl Recorder {
    /// Checks the configuration and creates the directory; the first file is opened by the
    /// first message (so an idle recorder leaves no empty file).
    pub fn create(config: RecorderConfig) -> Result<Self, TelemetryError> {
        config.validate()?;
        std::fs::create_dir_all(&config.dir).map_err(|source| TelemetryError::Create {
            path: config.dir.clone(),
            source,
        })?;
        Ok(Recorder {
            config,
            current: None,
            next_index: 0,
            files: Vec::new(),
            messages: 0,
        })
    }

    /// One servo cycle: "/viservo/cycle", "/viservo/screw" and "/viservo/frame", always in the
    /// same file (rotation happens between cycles).
    pub fn write_cycle(&mut self, rec: &TelemetryRecord) -> Result<(), TelemetryError> {
        let cycle = to_json(&CycleMsg::from_record(rec));
        let screw = to_json(&ScrewMsg::from_record(rec));
        let frame = to_json(&FrameMsg::from_record(rec));
        let log_ns = rec.log_time_ns();
        let total = (cycle.len() + screw.len() + frame.len()) as u64;
        self.prepare(log_ns, total)?;
        let publish_ns = rec.times.publish_ns;
        self.write_message(0, log_ns, publish_ns, &cycle)?;
        self.write_message(1, log_ns, publish_ns, &screw)?;
        self.write_message(2, log_ns, rec.frame_publish_ns, &frame)?;
        self.after_write(log_ns)
    }

    /// The daemon's periodic status on "/viservo/status".
    pub fn write_status(&mut self, status: &StatusRecord) -> Result<(), TelemetryError> {
        self.write_single(3, status.stamp_ns, &to_json(&StatusMsg::from(status)))
    }

    /// The simulator's true pose on "/sim/pose".
    pub fn write_sim_pose(&mut self, pose: &SimPoseRecord) -> Result<(), TelemetryError> {
        self.write_single(4, pose.stamp_ns, &to_json(&SimPoseMsg::from(pose)))
    }

    /// Closes the current chunk and flushes it to disk.
    pub fn flush(&mut self) -> Result<(), TelemetryError> {
        let Some(file) = self.current.as_mut() else {
            return Ok(());
        };
        if let Err(source) = file.writer.flush() {
            let path = file.path.clone();
            self.abandon_current();
            return Err(TelemetryError::Write { path, source });
        }
        Ok(())
    }

    /// Finishes the current file (summary, indices) and returns every file written.
    pub fn finish(mut self) -> Result<Vec<PathBuf>, TelemetryError> {
        self.close_current()?;
        Ok(std::mem::take(&mut self.files))
    }

    /// The files opened so far (the last one may still be open).
    pub fn files(&self) -> &[PathBuf] {
        &self.files
    }

    /// Messages written so far, over all files.
    pub fn message_count(&self) -> u64 {
        self.messages
    }

    fn write_single(
        &mut self,
        slot: usize,
        log_ns: u64,
        payload: &[u8],
    ) -> Result<(), TelemetryError> {
        self.prepare(log_ns, payload.len() as u64)?;
        self.write_message(slot, log_ns, log_ns, payload)?;
        self.after_write(log_ns)
    }

    /// Rotates if the next `incoming` bytes at `log_ns` would break a limit, then makes sure
    /// a file is open.
    fn prepare(&mut self, log_ns: u64, incoming: u64) -> Result<(), TelemetryError> {
        if let Some(file) = &self.current {
            let rot = self.config.rotation;
            let too_big = rot
                .max_bytes
                .is_some_and(|max| file.payload_bytes > 0 && file.payload_bytes + incoming > max);
            let too_long = match (rot.max_span_ns, file.first_log_ns) {
                (Some(span), Some(first)) => log_ns.saturating_sub(first) >= span,
                _ => false,
            };
            if too_big || too_long {
                self.close_current()?;
            }
        }
        if self.current.is_none() {
            self.current = Some(self.open_next(log_ns)?);
        }
        Ok(())
    }

    fn write_message(
        &mut self,
        slot: usize,
        log_ns: u64,
        publish_ns: u64,
        payload: &[u8],
    ) -> Result<(), TelemetryError> {
        let Some(file) = self.current.as_mut() else {
            return Err(TelemetryError::Config(
                "no open file (internal ordering bug)",
            ));
        };
        let result = write_to(file, slot, log_ns, publish_ns, payload);
        if let Err(source) = result {
            let path = file.path.clone();
            self.abandon_current();
            return Err(TelemetryError::Write { path, source });
        }
        self.messages += 1;
        Ok(())
    }

    fn after_write(&mut self, log_ns: u64) -> Result<(), TelemetryError> {
        let due = match (self.config.flush_every_ns, self.current.as_ref()) {
            (Some(every), Some(file)) => log_ns.saturating_sub(file.last_flush_ns) >= every,
            _ => false,
        };
        if due {
            self.flush()?;
            if let Some(file) = self.current.as_mut() {
                file.last_flush_ns = log_ns;
            }
        }
        Ok(())
    }

    fn open_next(&mut self, log_ns: u64) -> Result<OpenFile, TelemetryError> {
        loop {
            let path = file_path(&self.config.dir, &self.config.stem, self.next_index);
            self.next_index += 1;
            match OpenOptions::new().write(true).create_new(true).open(&path) {
                Ok(f) => return self.start_file(f, path, log_ns),
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
                Err(source) => return Err(TelemetryError::Create { path, source }),
            }
        }
    }

    fn start_file(
        &mut self,
        f: File,
        path: PathBuf,
        log_ns: u64,
    ) -> Result<OpenFile, TelemetryError> {
        // LZ4, not zstd: mcap 0.9 builds a new zstd encoder for every chunk with
        // `multithread(physical cores)`, so each chunk (~0.27 s of telemetry at 1 kHz) mapped
        // and unmapped a 40 MB buffer and spawned and joined two worker threads (strace of the
        // daemon's logging thread). Under mlockall every map is faulted in at once: the
        // daemon's RSS swung by 16-40 MB and the other core lost that work. lz4_flex's frame
        // encoder is single-threaded with small buffers; Foxglove and the mcap reader read both.
        let compression = self.config.compress.then_some(Compression::Lz4);
        let write_err = |source| TelemetryError::Write {
            path: path.clone(),
            source,
        };
        let mut writer = WriteOptions::new()
            .compression(compression)
            .profile("")
            .create(BufWriter::new(f))
            .map_err(write_err)?;
        let metadata = Metadata {
            name: "viservo".into(),
            metadata: BTreeMap::from([
                (
                    "clock".into(),
                    "CLOCK_MONOTONIC ns (log and publish times)".into(),
                ),
                ("stem".into(), self.config.stem.clone()),
                ("file_index".into(), (self.next_index - 1).to_string()),
                (
                    "writer".into(),
                    concat!("viservo-telemetry ", env!("CARGO_PKG_VERSION")).into(),
                ),
            ]),
        };
        if let Err(source) = writer.write_metadata(&metadata) {
            // The writer is finished on drop; a second error there would panic inside mcap.
            let _ = writer.finish();
            return Err(write_err(source));
        }
        self.files.push(path.clone());
        Ok(OpenFile {
            writer,
            path,
            channel_ids: [None; TOPICS.len()],
            sequences: [0; TOPICS.len()],
            payload_bytes: 0,
            first_log_ns: None,
            last_flush_ns: log_ns,
        })
    }

    fn close_current(&mut self) -> Result<(), TelemetryError> {
        let Some(mut file) = self.current.take() else {
            return Ok(());
        };
        file.writer
            .finish()
            .map_err(|source| TelemetryError::Write {
                path: file.path.clone(),
                source,
            })
    }

    /// After a write error: close what can be closed and forget the file, so the next write
    /// starts a fresh one (a full disk that recovers does not end the recording).
    fn abandon_current(&mut self) {
        if let Some(mut file) = self.current.take() {
            // mcap's Writer::finish leaves it inert even when it fails, so its Drop (which
            // unwraps finish) cannot panic afterwards.
            let _ = file.writer.finish();
        }
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        // Errors cannot be reported from drop; call finish() to see them.
        self.abandon_current();
    }
}

fn write_to(
    file: &mut OpenFile,
    slot: usize,
    log_ns: u64,
    publish_ns: u64,
    payload: &[u8],
) -> Result<(), mcap::McapError> {
    let channel_id = match file.channel_ids[slot] {
        Some(id) => id,
        None => {
            let id = file.writer.add_channel(&channel(TOPICS[slot]))?;
            file.channel_ids[slot] = Some(id);
            id
        }
    };
    let sequence = file.sequences[slot];
    file.sequences[slot] = sequence.wrapping_add(1);
    file.writer.write_to_known_channel(
        &MessageHeader {
            channel_id,
            sequence,
            log_time: log_ns,
            publish_time: publish_ns,
        },
        payload,
    )?;
    file.payload_bytes += payload.len() as u64;
    file.first_log_ns.get_or_insert(log_ns);
    Ok(())
}

fn channel(topic: &str) -> Channel<'static> {
    let schema = wire::schema_for(topic).map(|(name, value)| {
        Arc::new(Schema {
            name: name.into(),
            encoding: "jsonschema".into(),
            data: Cow::Owned(value.to_string().into_bytes()),
        })
    });
    Channel {
        topic: topic.into(),
        schema,
        message_encoding: "json".into(),
        metadata: BTreeMap::new(),
    }
}

fn to_json<T: Serialize>(msg: &T) -> Vec<u8> {
    // The wire types hold only numbers, strings and Option<f64> (NaN already mapped to None),
    // which serde_json always serialises; an empty object is the harmless fallback.
    serde_json::to_vec(msg).unwrap_or_else(|_| b"{}".to_vec())
}

/// The path the recorder would use for file `index` (tests and tools).
pub fn file_path(dir: &Path, stem: &str, index: u32) -> PathBuf {
    dir.join(format!("{stem}-{index:04}.mcap"))
}
