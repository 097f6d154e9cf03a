//! `viservo plot` on recordings written with the telemetry Recorder: a seeded synthetic run
//! whose points converge to their goal, the sim's true poses in a second file.

use std::path::{Path, PathBuf};
use std::process::Command;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use viservo_telemetry::{Recorder, RecorderConfig, SimPoseRecord, TelemetryRecord};

const CYCLES: u64 = 400;
const POINTS: usize = 12;

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("viservo-plot-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("scratch dir");
    dir
}

/// Daemon file: points move exponentially from a random start to a random goal, the planned
/// set-points along the straight line; the sim file: the camera centre moving towards the target.
fn write_synthetic_run(dir: &Path) {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let start: Vec<[f64; 2]> = (0..POINTS)
        .map(|_| [rng.gen_range(50.0..590.0), rng.gen_range(50.0..430.0)])
        .collect();
    let goal: Vec<[f64; 2]> = (0..POINTS)
        .map(|_| [rng.gen_range(50.0..590.0), rng.gen_range(50.0..430.0)])
        .collect();
    let mut daemon = Recorder::create(RecorderConfig::new(dir, "daemon")).expect("recorder");
    let mut sim = Recorder::create(RecorderConfig::new(dir, "sim")).expect("recorder");
    for k in 0..CYCLES {
        let t = 1_000_000_000 + k * 2_000_000; // 500 Hz
        let s = (-(k as f64) / 80.0).exp();
        let mut r = TelemetryRecord::EMPTY;
        r.cycle = k;
        r.frame_seq = k;
        r.frame_capture_ns = t - 300_000;
        r.times.deadline_ns = t;
        r.times.cycle_start_ns = t + rng.gen_range(0..5_000);
        r.times.receive_ns = r.times.cycle_start_ns + 1_000;
        r.times.estimation_done_ns = r.times.receive_ns + rng.gen_range(5_000..20_000);
        r.times.control_done_ns = r.times.estimation_done_ns + 2_000;
        r.times.publish_ns = r.times.control_done_ns + 1_000;
        r.n_points = POINTS as u32;
        r.valid_mask = (1 << POINTS) - 1;
        let mut e2 = 0.0;
        for i in 0..POINTS {
            r.ids[i] = i as u32;
            for j in 0..2 {
                r.measured[i][j] = goal[i][j] + s * (start[i][j] - goal[i][j]);
                r.planned[i][j] = goal[i][j] + s.powf(1.2) * (start[i][j] - goal[i][j]);
                e2 += (r.measured[i][j] - goal[i][j]).powi(2);
            }
        }
        r.error_dim = 6;
        r.error = [0.01 * s, -0.02 * s, 0.1 * s, 0.3 * s, -0.1 * s, 0.05 * s];
        r.error_norm = e2.sqrt();
        r.screw = [0.05 * s, -0.01 * s, 0.02 * s, 0.2 * s, 0.0, -0.1 * s];
        r.pose.valid = true;
        daemon.write_cycle(&r).expect("cycle");
        sim.write_sim_pose(&SimPoseRecord {
            stamp_ns: t + 100_000,
            seq: k,
            translation: [0.3 * s, 0.0, 1.0 + 0.2 * s],
            theta_u: [0.0, 0.8 * s, 0.0],
        })
        .expect("pose");
    }
    daemon.finish().expect("finish");
    sim.finish().expect("finish");
}

fn viservo() -> Command {
    Command::new(env!("CARGO_BIN_EXE_viservo"))
}

#[test]
fn plot_renders_every_figure_of_a_recording() {
    let dir = scratch("all");
    write_synthetic_run(&dir);
    let out = dir.join("figs");
    let result = viservo()
        .arg("plot")
        .arg(&dir)
        .arg("--out")
        .arg(&out)
        .args(["--title", "synthetic"])
        .output()
        .expect("run viservo plot");
    let stdout = String::from_utf8_lossy(&result.stdout);
    assert!(
        result.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&result.stderr)
    );
    assert!(
        stdout.contains(&format!("{CYCLES} cycles, {CYCLES} sim poses")),
        "{stdout}"
    );
    for name in [
        "image_trajectories.svg",
        "error.svg",
        "velocities.svg",
        "camera_path.svg",
        "latency_histogram.svg",
    ] {
        let svg = std::fs::read_to_string(out.join(name)).expect(name);
        assert!(svg.starts_with("<svg"), "{name} is not SVG");
        assert!(svg.contains("synthetic"), "{name} has no title");
    }
    let traj = std::fs::read_to_string(out.join("image_trajectories.svg")).expect("read");
    // One solid polyline per followed track at least (the planned ones are dashed segments).
    assert!(
        traj.matches("<polyline").count() >= POINTS,
        "too few trajectories"
    );
    let hist = std::fs::read_to_string(out.join("latency_histogram.svg")).expect("read");
    assert!(
        hist.contains(&format!("({CYCLES} cycles)")),
        "histogram lost cycles"
    );
    let err = std::fs::read_to_string(out.join("error.svg")).expect("read");
    assert!(err.contains("theta u_x"), "error components missing");
}

#[test]
fn plot_without_a_sim_file_skips_the_camera_path() {
    let dir = scratch("nosim");
    write_synthetic_run(&dir);
    let out = dir.join("figs");
    let daemon_file = dir.join("daemon-0000.mcap");
    let result = viservo()
        .arg("plot")
        .arg(&daemon_file)
        .arg("--out")
        .arg(&out)
        .output()
        .expect("run viservo plot");
    assert!(
        result.status.success(),
        "{}",
        String::from_utf8_lossy(&result.stderr)
    );
    assert!(out.join("image_trajectories.svg").exists());
    assert!(!out.join("camera_path.svg").exists());
}

#[test]
fn plot_of_a_non_mcap_file_fails_with_a_clear_message() {
    let dir = scratch("bad");
    let bad = dir.join("bad.mcap");
    std::fs::write(&bad, b"not an mcap file").expect("write");
    let result = viservo()
        .arg("plot")
        .arg(&bad)
        .output()
        .expect("run viservo plot");
    assert_eq!(result.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&result.stderr);
    assert!(stderr.contains("not a readable MCAP file"), "{stderr}");
}
