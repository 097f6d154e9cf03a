//! Loads recordings back into time series: one or more MCAP files (a rotated daemon run plus
//! the sim's own file), merged and sorted by log time.
//!
//! A file whose writer was killed (no summary, no end magic) is read up to its last complete
//! chunk and listed in [`Recording::truncated_files`] instead of failing the whole load.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use mcap::read::Options;
use mcap::{MessageStream, MAGIC};
use serde::de::DeserializeOwned;

use crate::error::TelemetryError;
use crate::record::{SimPoseRecord, StatusRecord, TelemetryRecord};
use crate::wire::{
    record_from_messages, CycleMsg, FrameMsg, ScrewMsg, SimPoseMsg, StatusMsg, TOPIC_CYCLE,
    TOPIC_FRAME, TOPIC_SCREW, TOPIC_SIM_POSE, TOPIC_STATUS,
};

/// A run loaded from disk. Every series is sorted by time.
#[derive(Debug, Default, Clone)]
pub struct Recording {
    /// The per-cycle records, rebuilt from the cycle, screw and frame messages of each cycle.
    pub records: Vec<TelemetryRecord>,
    pub statuses: Vec<StatusRecord>,
    pub sim_poses: Vec<SimPoseRecord>,
    /// Messages per topic as found in the files (unknown topics included).
    pub message_counts: BTreeMap<String, u64>,
    pub files: Vec<PathBuf>,
    /// Files that ended without a summary (writer killed); their complete chunks were read.
    pub truncated_files: Vec<PathBuf>,
}

/// Expands each path: a directory contributes its `*.mcap` files (sorted by name), a file
/// itself.
pub fn recording_files(paths: &[PathBuf]) -> Result<Vec<PathBuf>, TelemetryError> {
    let mut out = Vec::new();
    for path in paths {
        if path.is_dir() {
            let read_err = |source| TelemetryError::Read {
                path: path.clone(),
                source,
            };
            let mut found: Vec<PathBuf> = std::fs::read_dir(path)
                .map_err(read_err)?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
                .collect();
            if found.is_empty() {
                return Err(TelemetryError::NoFiles(path.clone()));
            }
            found.sort();
            out.extend(found);
        } else {
            out.push(path.clone());
        }
    }
    if out.is_empty() {
        return Err(TelemetryError::NoFiles(PathBuf::from("(no path given)")));
    }
    Ok(out)
}

/// Key joining the three messages one cycle wrote: log time and cycle index (the cycle counter
/// alone repeats when a daemon restarts).
type CycleKey = (u64, u64);

#[derive(Default)]
struct Parts {
    cycle: Option<CycleMsg>,
    screw: Option<ScrewMsg>,
    frame: Option<FrameMsg>,
}

/// Reads and merges the given files (see [`recording_files`] for directories).
pub fn read_recording(paths: &[PathBuf]) -> Result<Recording, TelemetryError> {
    let files = recording_files(paths)?;
    let mut rec = Recording::default();
    let mut parts: BTreeMap<CycleKey, Parts> = BTreeMap::new();
    for path in &files {
        let bytes = std::fs::read(path).map_err(|source| TelemetryError::Read {
            path: path.clone(),
            source,
        })?;
        let complete = bytes.len() >= 2 * MAGIC.len() && bytes.ends_with(MAGIC);
        let options = if complete {
            Default::default()
        } else {
            Options::IgnoreEndMagic.into()
        };
        let parse_err = |source| TelemetryError::Parse {
            path: path.clone(),
            source,
        };
        let stream = MessageStream::new_with_options(&bytes, options).map_err(parse_err)?;
        let mut index_by_topic: HashMap<String, u64> = HashMap::new();
        for message in stream {
            let message = match message {
                Ok(m) => m,
                // A killed writer leaves a partial chunk at the end: keep what came before.
                Err(_) if !complete => {
                    rec.truncated_files.push(path.clone());
                    break;
                }
                Err(source) => return Err(parse_err(source)),
            };
            let topic = message.channel.topic.as_str();
            let index = index_by_topic.entry(topic.to_owned()).or_insert(0);
            *rec.message_counts.entry(topic.to_owned()).or_insert(0) += 1;
            let log_ns = message.log_time;
            let data: &[u8] = &message.data;
            match topic {
                TOPIC_CYCLE => {
                    let m: CycleMsg = decode(path, topic, *index, data)?;
                    let key = (log_ns, m.cycle);
                    parts.entry(key).or_default().cycle = Some(m);
                }
                TOPIC_SCREW => {
                    let m: ScrewMsg = decode(path, topic, *index, data)?;
                    let key = (log_ns, m.cycle);
                    parts.entry(key).or_default().screw = Some(m);
                }
                TOPIC_FRAME => {
                    let m: FrameMsg = decode(path, topic, *index, data)?;
                    let key = (log_ns, m.cycle);
                    parts.entry(key).or_default().frame = Some(m);
                }
                TOPIC_STATUS => {
                    let m: StatusMsg = decode(path, topic, *index, data)?;
                    rec.statuses.push(StatusRecord::from(&m));
                }
                TOPIC_SIM_POSE => {
                    let m: SimPoseMsg = decode(path, topic, *index, data)?;
                    rec.sim_poses.push(SimPoseRecord::from(&m));
                }
                _ => {}
            }
            *index += 1;
        }
    }
    // BTreeMap order is log-time order; a cycle missing a part (cut by a crash) is left out.
    rec.records = parts
        .values()
        .filter_map(|p| match (&p.cycle, &p.screw, &p.frame) {
            (Some(c), Some(s), Some(f)) => Some(record_from_messages(c, s, f)),
            _ => None,
        })
        .collect();
    rec.statuses.sort_by_key(|s| s.stamp_ns);
    rec.sim_poses.sort_by_key(|p| p.stamp_ns);
    rec.files = files;
    Ok(rec)
}

/// Convenience for a single file or directory.
pub fn read_path(path: &Path) -> Result<Recording, TelemetryError> {
    read_recording(&[path.to_path_buf()])
}

fn decode<T: DeserializeOwned>(
    path: &Path,
    topic: &str,
    index: u64,
    data: &[u8],
) -> Result<T, TelemetryError> {
    serde_json::from_slice(data).map_err(|source| TelemetryError::Decode {
        path: path.to_path_buf(),
        topic: topic.to_owned(),
        index,
        source,
    })
}
