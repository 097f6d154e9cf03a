//! `viservo plot RUN.mcap... [--out DIR]`: the papers' figures from a recording
//! (telemetry reader -> RunSeries -> plots::render).

use std::path::PathBuf;

use anyhow::Context;

use crate::plots::{render, RunSeries};

#[derive(clap::Args)]
pub struct Args {
    /// Recording files or directories (a rotated daemon run and the sim's file merge by time).
    #[arg(required = true)]
    pub inputs: Vec<PathBuf>,
    /// Directory for the SVG figures.
    #[arg(long, default_value = "out/plot")]
    pub out: PathBuf,
    /// Title on the figures (default: the first input's file name).
    #[arg(long)]
    pub title: Option<String>,
    /// Image width and height in pixels for the image-trajectory axes (default: fit the data).
    #[arg(long, num_args = 2, value_names = ["W", "H"])]
    pub image_size: Option<Vec<f64>>,
}

pub fn run(args: Args) -> anyhow::Result<i32> {
    let recording = viservo_telemetry::read_recording(&args.inputs)
        .with_context(|| format!("reading {}", display_list(&args.inputs)))?;
    for f in &recording.truncated_files {
        eprintln!(
            "viservo plot: {} ended without a summary (writer killed?); read up to its last flush",
            f.display()
        );
    }
    if recording.records.is_empty() && recording.sim_poses.is_empty() {
        anyhow::bail!(
            "{} holds no servo cycles and no sim poses (messages per topic: {:?})",
            display_list(&args.inputs),
            recording.message_counts
        );
    }
    let title = args.title.clone().unwrap_or_else(|| {
        args.inputs[0]
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "run".into())
    });
    let mut series = RunSeries::from_recording(&recording, title);
    if let Some(wh) = &args.image_size {
        if wh.len() == 2 && wh.iter().all(|v| v.is_finite() && *v > 0.0) {
            series.image_size = Some((wh[0], wh[1]));
        } else {
            anyhow::bail!("--image-size needs two positive numbers, got {wh:?}");
        }
    }
    let files = render(&series, &args.out)?;
    println!(
        "{} cycles, {} sim poses from {} file(s); wrote:",
        recording.records.len(),
        recording.sim_poses.len(),
        recording.files.len()
    );
    for f in &files {
        println!("  {}", f.display());
    }
    Ok(0)
}

fn display_list(paths: &[PathBuf]) -> String {
    paths
        .iter()
        .map(|p| p.display().to_string())
        .collect::<Vec<_>>()
        .join(", ")
}
