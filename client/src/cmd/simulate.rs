//! `viservo simulate --scenario FILE.json --out run.csv [--plot DIR] [--json]`: runs a scenario
//! in process (control::sim), writes the CSV of FORMAT.md and prints a summary.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::PathBuf;

use anyhow::{Context, Result};
use viservo_control::sim::{self, ScenarioOutput, SimOutput};

#[path = "simulate_plot.rs"]
mod simulate_plot;

#[derive(clap::Args)]
pub struct Args {
    /// Scenario file (JSON, see config/scenarios/FORMAT.md).
    #[arg(long)]
    scenario: PathBuf,
    /// Where to write the CSV.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Directory for SVG plots (image trajectories, error, velocities, camera path).
    #[arg(long)]
    plot: Option<PathBuf>,
    /// Print the summary as JSON.
    #[arg(long)]
    json: bool,
}

pub fn run(args: Args) -> Result<i32> {
    let text = std::fs::read_to_string(&args.scenario)
        .with_context(|| format!("reading {}", args.scenario.display()))?;
    let value =
        sim::parse_text(&text).with_context(|| format!("scenario {}", args.scenario.display()))?;
    let out =
        sim::run_any(&value).with_context(|| format!("scenario {}", args.scenario.display()))?;
    if let Some(path) = &args.out {
        write_csv(&out, path)?;
    }
    if let Some(dir) = &args.plot {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        simulate_plot::write_all(out.header(), out.rows(), dir)?;
    }
    match &out {
        ScenarioOutput::Mono(o) => print_summary(o, args.json)?,
        ScenarioOutput::Rig(_) => {
            println!("{}", serde_json::to_string_pretty(&out.summary_json()?)?)
        }
    }
    Ok(if out.converged() { 0 } else { 3 })
}

fn write_csv(out: &ScenarioOutput, path: &PathBuf) -> Result<()> {
    let f = File::create(path).with_context(|| format!("creating {}", path.display()))?;
    let mut w = BufWriter::new(f);
    sim::write_csv_rows(out.header(), out.rows(), &mut w)
        .with_context(|| format!("writing {}", path.display()))?;
    w.flush()?;
    Ok(())
}

fn print_summary(out: &SimOutput, json: bool) -> Result<()> {
    let s = &out.summary;
    if json {
        println!("{}", serde_json::to_string_pretty(s)?);
        return Ok(());
    }
    println!(
        "scenario {} (law {}): {} iterations",
        s.name, s.law, s.iterations
    );
    println!("  converged: {}", s.converged);
    println!(
        "  error norm: {:.3e} -> {:.3e}",
        s.initial_error_norm, s.final_error_norm
    );
    println!(
        "  final image error: {:.4} px (max over points)",
        s.final_image_error_px
    );
    println!(
        "  final pose error: {:.3e} m, {:.3e} deg",
        s.final_translation_error_m, s.final_rotation_error_deg
    );
    println!(
        "  camera retreat (max tz increase): {:.4} m",
        s.camera_retreat_m
    );
    match s.first_left_image_iteration {
        Some(k) => println!(
            "  points that left the image: {} (first at iteration {k})",
            s.points_left_image
        ),
        None => println!("  points that left the image: 0"),
    }
    println!("  points behind the camera: {}", s.points_behind_camera);
    if let Some(d) = s.control_point_line_deviation_px {
        println!("  control point deviation from its straight image line: {d:.4} px");
    }
    if let Some(r) = &s.stopped {
        println!("  stopped early: {r}");
    }
    Ok(())
}
