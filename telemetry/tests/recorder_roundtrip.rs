//! Writes recordings with the Recorder, reads them back with the `mcap` crate's own reader
//! (summary statistics, channels, schemas) and with our reader, on seeded synthetic runs.

use std::collections::BTreeMap;
use std::path::PathBuf;

use mcap::{MessageStream, Summary};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use viservo_telemetry::wire::TOPICS;
use viservo_telemetry::{
    read_recording, Recorder, RecorderConfig, Rotation, SimPoseRecord, StatusRecord,
    TelemetryRecord, TELEMETRY_MAX_POINTS,
};

/// A fresh, unique directory under the system temp dir.
fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("viservo-telemetry-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("scratch dir");
    dir
}

/// Cycle `k` of a 1 kHz synthetic run with `n` points, seeded.
fn synthetic_record(rng: &mut ChaCha8Rng, k: u64, n: usize) -> TelemetryRecord {
    let t0 = 5_000_000_000 + k * 1_000_000;
    let mut r = TelemetryRecord::EMPTY;
    r.cycle = k;
    r.frame_seq = 10 + k;
    r.frame_capture_ns = t0 - rng.gen_range(50_000..200_000);
    r.frame_publish_ns = r.frame_capture_ns + rng.gen_range(1_000..5_000);
    r.times.deadline_ns = t0;
    r.times.cycle_start_ns = t0 + rng.gen_range(0..20_000);
    r.times.receive_ns = r.times.cycle_start_ns + rng.gen_range(100..2_000);
    r.times.estimation_done_ns = r.times.receive_ns + rng.gen_range(1_000..30_000);
    r.times.control_done_ns = r.times.estimation_done_ns + rng.gen_range(100..5_000);
    r.times.publish_ns = r.times.control_done_ns + rng.gen_range(100..3_000);
    r.pose.theta_u = [rng.gen(), rng.gen(), rng.gen()];
    r.pose.t_over_d = [rng.gen(), rng.gen(), rng.gen()];
    r.pose.normal = [0.0, 0.0, 1.0];
    r.pose.valid = true;
    r.error_dim = 6;
    for e in &mut r.error {
        *e = rng.gen_range(-1.0..1.0);
    }
    r.error_norm = r.error.iter().map(|e| e * e).sum::<f64>().sqrt();
    for s in &mut r.screw {
        *s = rng.gen_range(-0.5..0.5);
    }
    r.status = (k % 3) as u32;
    r.n_points = n as u32;
    for i in 0..n {
        r.ids[i] = 100 + i as u32;
        r.measured[i] = [rng.gen_range(0.0..640.0), rng.gen_range(0.0..480.0)];
        r.planned[i] = [rng.gen_range(0.0..640.0), rng.gen_range(0.0..480.0)];
        if rng.gen_bool(0.9) {
            r.valid_mask |= 1 << i;
        }
    }
    r
}

fn close(a: f64, b: f64) -> bool {
    (a.is_nan() && b.is_nan()) || (a - b).abs() <= 1e-12 * (1.0 + a.abs())
}

fn assert_same(a: &TelemetryRecord, b: &TelemetryRecord) {
    assert_eq!(a.cycle, b.cycle);
    assert_eq!(a.frame_seq, b.frame_seq);
    assert_eq!(a.frame_capture_ns, b.frame_capture_ns);
    assert_eq!(a.frame_publish_ns, b.frame_publish_ns);
    assert_eq!(a.times, b.times);
    assert_eq!(a.status, b.status);
    assert_eq!(a.n_points, b.n_points);
    assert_eq!(a.valid_mask, b.valid_mask);
    assert_eq!(a.ids, b.ids);
    assert_eq!(a.pose.valid, b.pose.valid);
    assert_eq!(a.error_dim, b.error_dim);
    let floats = |r: &TelemetryRecord| {
        let mut v: Vec<f64> = Vec::new();
        v.extend(r.pose.theta_u);
        v.extend(r.pose.t_over_d);
        v.extend(r.pose.normal);
        v.extend(r.error);
        v.push(r.error_norm);
        v.extend(r.screw);
        v.extend(r.measured.iter().flatten());
        v.extend(r.planned.iter().flatten());
        v
    };
    for (x, y) in floats(a).into_iter().zip(floats(b)) {
        assert!(close(x, y), "cycle {}: {x} != {y}", a.cycle);
    }
}

/// Per-topic message counts from the files' summary sections, via the mcap crate.
fn summary_counts(files: &[PathBuf]) -> BTreeMap<String, u64> {
    let mut counts = BTreeMap::new();
    for f in files {
        let bytes = std::fs::read(f).expect("read back");
        let summary = Summary::read(&bytes)
            .expect("summary")
            .expect("has summary");
        let stats = summary.stats.expect("statistics");
        for (id, n) in stats.channel_message_counts {
            let channel = &summary.channels[&id];
            assert_eq!(channel.message_encoding, "json");
            let schema = channel.schema.as_ref().expect("every channel has a schema");
            assert_eq!(schema.encoding, "jsonschema");
            let parsed: serde_json::Value =
                serde_json::from_slice(&schema.data).expect("schema is JSON");
            assert_eq!(parsed["type"], "object");
            *counts.entry(channel.topic.clone()).or_insert(0) += n;
        }
        // The linear message stream agrees with the summary.
        let streamed = MessageStream::new(&bytes).expect("stream").count() as u64;
        assert_eq!(streamed, stats.message_count);
    }
    counts
}

/// Puts the record's log time (its publish stamp) exactly on the 1 kHz grid, for tests whose
/// expected counts depend on log-time limits.
fn on_grid(mut r: TelemetryRecord) -> TelemetryRecord {
    r.times.publish_ns = r.times.deadline_ns + 900_000;
    r
}

fn write_run(cfg: RecorderConfig, cycles: u64, statuses: u64, poses: u64) -> Vec<PathBuf> {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut rec = Recorder::create(cfg).expect("recorder");
    for k in 0..cycles {
        rec.write_cycle(&on_grid(synthetic_record(&mut rng, k, 12)))
            .expect("cycle");
        if k < statuses {
            let s = StatusRecord {
                stamp_ns: 5_000_000_000 + k * 1_000_000 + 500,
                cycles: k,
                frame_gaps: 3 * k + 1,
                ..Default::default()
            };
            rec.write_status(&s).expect("status");
        }
        if k < poses {
            let p = SimPoseRecord {
                stamp_ns: 5_000_000_000 + k * 1_000_000 + 700,
                seq: k,
                translation: [0.1, 0.0, 1.0],
                theta_u: [0.0, 0.2, 0.0],
            };
            rec.write_sim_pose(&p).expect("pose");
        }
    }
    rec.finish().expect("finish")
}

#[test]
fn every_channel_has_the_written_message_count() {
    let dir = scratch("counts");
    let files = write_run(RecorderConfig::new(&dir, "run"), 500, 50, 250);
    assert_eq!(files.len(), 1);
    let counts = summary_counts(&files);
    let expected: BTreeMap<String, u64> = [
        ("/viservo/cycle", 500),
        ("/viservo/screw", 500),
        ("/viservo/frame", 500),
        ("/viservo/status", 50),
        ("/sim/pose", 250),
    ]
    .into_iter()
    .map(|(t, n)| (t.to_string(), n))
    .collect();
    assert_eq!(counts, expected);
    assert_eq!(expected.len(), TOPICS.len());
}

#[test]
fn records_round_trip_through_the_reader() {
    let dir = scratch("roundtrip");
    let files = write_run(RecorderConfig::new(&dir, "run"), 300, 10, 30);
    let back = read_recording(&files).expect("read");
    assert!(back.truncated_files.is_empty());
    assert_eq!(back.records.len(), 300);
    assert_eq!(back.statuses.len(), 10);
    assert_eq!(back.sim_poses.len(), 30);
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for (k, got) in back.records.iter().enumerate() {
        assert_same(&on_grid(synthetic_record(&mut rng, k as u64, 12)), got);
    }
    assert_eq!(back.sim_poses[3].seq, 3);
    assert!((back.sim_poses[0].theta_u[1] - 0.2).abs() < 1e-15);
    for (k, s) in back.statuses.iter().enumerate() {
        assert_eq!((s.cycles, s.frame_gaps), (k as u64, 3 * k as u64 + 1));
    }
}

/// The status channel's JSON Schema declares `frame_gaps` and every status message carries it,
/// read with the mcap crate's own reader (what Foxglove sees, not our decoder).
#[test]
fn status_messages_and_schema_carry_frame_gaps() {
    let dir = scratch("frame-gaps");
    let files = write_run(RecorderConfig::new(&dir, "run"), 40, 20, 0);
    let bytes = std::fs::read(&files[0]).expect("read back");
    let summary = Summary::read(&bytes)
        .expect("summary")
        .expect("has summary");
    let status = summary
        .channels
        .values()
        .find(|c| c.topic == "/viservo/status")
        .expect("a status channel");
    let schema: serde_json::Value =
        serde_json::from_slice(&status.schema.as_ref().expect("schema").data).expect("JSON");
    assert_eq!(schema["properties"]["frame_gaps"]["type"], "integer");
    let mut seen = Vec::new();
    for m in MessageStream::new(&bytes).expect("stream") {
        let m = m.expect("message");
        if m.channel.topic != "/viservo/status" {
            continue;
        }
        let v: serde_json::Value = serde_json::from_slice(&m.data).expect("status JSON");
        let k = v["cycles"].as_u64().expect("cycles");
        assert_eq!(v["frame_gaps"].as_u64(), Some(3 * k + 1), "{v}");
        seen.push(k);
    }
    assert_eq!(seen, (0..20).collect::<Vec<u64>>());
}

/// A status message written before `frame_gaps` existed still decodes (as 0 gaps).
#[test]
fn a_status_message_without_frame_gaps_reads_as_zero_gaps() {
    use viservo_telemetry::wire::StatusMsg;
    let mut v = serde_json::to_value(StatusMsg::from(&StatusRecord {
        cycles: 9,
        frame_gaps: 4,
        ..Default::default()
    }))
    .expect("to JSON");
    assert_eq!(v["frame_gaps"], 4);
    v.as_object_mut().expect("object").remove("frame_gaps");
    let old: StatusMsg = serde_json::from_value(v).expect("an old message decodes");
    let rec = StatusRecord::from(&old);
    assert_eq!((rec.cycles, rec.frame_gaps), (9, 0));
}

#[test]
fn rotation_by_size_splits_files_and_loses_nothing() {
    let dir = scratch("rot-size");
    let mut cfg = RecorderConfig::new(&dir, "run");
    cfg.rotation = Rotation {
        max_bytes: Some(64 * 1024),
        max_span_ns: None,
    };
    let files = write_run(cfg, 400, 0, 0);
    assert!(files.len() >= 4, "only {} files", files.len());
    let counts = summary_counts(&files);
    assert_eq!(counts["/viservo/cycle"], 400);
    assert_eq!(counts["/viservo/frame"], 400);
    // Each file's cycles are complete (rotation only between cycles).
    for f in &files {
        let c = summary_counts(std::slice::from_ref(f));
        assert_eq!(c["/viservo/cycle"], c["/viservo/screw"]);
        assert_eq!(c["/viservo/cycle"], c["/viservo/frame"]);
    }
    let back = read_recording(&[dir]).expect("read dir");
    assert_eq!(back.records.len(), 400);
    assert!(back
        .records
        .windows(2)
        .all(|w| w[0].cycle + 1 == w[1].cycle));
}

#[test]
fn rotation_by_time_splits_at_the_span() {
    let dir = scratch("rot-time");
    let mut cfg = RecorderConfig::new(&dir, "run");
    // 1 kHz records, 100 ms per file -> 1000 cycles make 10 files.
    cfg.rotation = Rotation {
        max_bytes: None,
        max_span_ns: Some(100_000_000),
    };
    let files = write_run(cfg, 1000, 0, 0);
    assert_eq!(files.len(), 10);
    for f in &files {
        assert_eq!(
            summary_counts(std::slice::from_ref(f))["/viservo/cycle"],
            100
        );
    }
}

#[test]
fn a_restarted_recorder_does_not_overwrite_earlier_files() {
    let dir = scratch("restart");
    let first = write_run(RecorderConfig::new(&dir, "run"), 10, 0, 0);
    let second = write_run(RecorderConfig::new(&dir, "run"), 20, 0, 0);
    assert_ne!(first, second);
    assert_eq!(summary_counts(&first)["/viservo/cycle"], 10);
    assert_eq!(summary_counts(&second)["/viservo/cycle"], 20);
}

#[test]
fn non_finite_values_survive_as_nan() {
    let dir = scratch("nan");
    let mut r = TelemetryRecord::EMPTY;
    r.cycle = 1;
    r.times.publish_ns = 42;
    r.n_points = 2;
    r.measured[0] = [f64::NAN, 3.0];
    r.measured[1] = [f64::INFINITY, 4.0];
    r.error_norm = f64::NAN;
    let mut rec = Recorder::create(RecorderConfig::new(&dir, "nan")).expect("recorder");
    rec.write_cycle(&r).expect("write");
    let files = rec.finish().expect("finish");
    let back = read_recording(&files).expect("read");
    let got = &back.records[0];
    assert!(got.measured[0][0].is_nan() && got.measured[0][1] == 3.0);
    assert!(got.measured[1][0].is_nan());
    assert!(got.error_norm.is_nan());
}

#[test]
fn a_file_cut_by_a_crash_is_read_up_to_its_last_flush() {
    let dir = scratch("crash");
    let mut cfg = RecorderConfig::new(&dir, "crash");
    cfg.flush_every_ns = Some(50_000_000); // every 50 cycles
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut rec = Recorder::create(cfg).expect("recorder");
    for k in 0..120 {
        let r = on_grid(synthetic_record(&mut rng, k, TELEMETRY_MAX_POINTS));
        rec.write_cycle(&r).expect("cycle");
    }
    let path = rec.files()[0].clone();
    // Simulate SIGKILL: the writer never finishes (leaking it skips its Drop).
    std::mem::forget(rec);
    let back = read_recording(std::slice::from_ref(&path)).expect("read truncated");
    assert_eq!(back.truncated_files, vec![path]);
    // Flushed after cycles 50 and 100 (log time 50 ms and 100 ms after the first).
    assert_eq!(back.records.len(), 101);
    assert_eq!(back.records[0].point_count(), TELEMETRY_MAX_POINTS);
}

#[test]
fn bad_configurations_are_rejected() {
    let dir = scratch("config");
    let mut cfg = RecorderConfig::new(&dir, "x");
    cfg.rotation.max_bytes = Some(0);
    assert!(Recorder::create(cfg).is_err());
    let cfg = RecorderConfig::new(&dir, "");
    assert!(Recorder::create(cfg).is_err());
}

#[test]
fn reading_a_non_mcap_file_is_a_typed_error() {
    let dir = scratch("garbage");
    let path = dir.join("junk.mcap");
    std::fs::write(&path, b"definitely not mcap").expect("write");
    let err = read_recording(&[path]).expect_err("must fail");
    assert!(
        err.to_string().contains("not a readable MCAP file"),
        "{err}"
    );
}
