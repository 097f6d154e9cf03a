//! Output of `viservo bench`: the percentile tables, the `--out` directory (HDR histograms in
//! hdrhistogram's V2 format and a latency plot) and the progress bar.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::Context;
use plotters::prelude::*;

use super::stats::{Latency, Summary};

/// One table row: a label and its distribution.
pub struct Row<'a> {
    pub label: &'a str,
    pub summary: Summary,
}

fn cell(x: f64) -> String {
    if x.is_finite() {
        format!("{x:>9.1}")
    } else {
        format!("{:>9}", "-")
    }
}

/// Prints `rows` as a table of p50/p90/p99/p99.9/max (us) and count.
pub fn print_table(out: &mut impl Write, title: &str, rows: &[Row]) -> std::io::Result<()> {
    writeln!(out, "\n{title}")?;
    writeln!(
        out,
        "  {:<34}{:>9}{:>9}{:>9}{:>9}{:>9}{:>9}",
        "(us)", "p50", "p90", "p99", "p99.9", "max", "count"
    )?;
    for r in rows {
        let s = &r.summary;
        writeln!(
            out,
            "  {:<34}{}{}{}{}{}{:>9}",
            r.label,
            cell(s.p50),
            cell(s.p90),
            cell(s.p99),
            cell(s.p999),
            cell(s.max),
            s.count
        )?;
    }
    Ok(())
}

/// A progress bar on stderr, drawn only when stderr is a terminal.
pub struct Progress {
    enabled: bool,
}

impl Progress {
    pub fn new() -> Self {
        // SAFETY: isatty on a standard descriptor has no preconditions.
        let enabled = unsafe { libc::isatty(2) } == 1;
        Progress { enabled }
    }

    pub fn draw(&self, phase: &str, fraction: f64) {
        if !self.enabled {
            return;
        }
        let width = 30usize;
        let done = ((fraction.clamp(0.0, 1.0)) * width as f64).round() as usize;
        eprint!(
            "\r  {phase:<28} [{}{}] {:>3.0}%",
            "#".repeat(done),
            " ".repeat(width - done),
            fraction.clamp(0.0, 1.0) * 100.0
        );
        if fraction >= 1.0 {
            eprintln!();
        }
    }

    /// A phase line when no bar is drawn (logs keep a trace of what ran).
    pub fn announce(&self, phase: &str) {
        if !self.enabled {
            eprintln!("  {phase} ...");
        }
    }
}

/// Writes each histogram as `<dir>/<name>.hdr` (V2, uncompressed) and returns the paths.
pub fn write_histograms(dir: &Path, named: &[(String, &Latency)]) -> anyhow::Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut paths = Vec::new();
    for (name, lat) in named {
        if lat.len() == 0 {
            continue;
        }
        let path = dir.join(format!("{name}.hdr"));
        std::fs::write(&path, lat.serialize()?)
            .with_context(|| format!("writing {}", path.display()))?;
        paths.push(path);
    }
    Ok(paths)
}

/// The percentile distribution of each histogram (x: 1/(1-q) on a log axis, the classic HDR
/// plot; y: latency in us, log axis).
pub fn plot_percentiles(
    path: &Path,
    title: &str,
    named: &[(String, &Latency)],
) -> anyhow::Result<()> {
    let curves: Vec<(String, Vec<(f64, f64)>)> = named
        .iter()
        .filter(|(_, l)| l.len() > 0)
        .map(|(n, l)| {
            let pts = l
                .percentile_curve()
                .into_iter()
                .map(|(q, us)| (1.0 / (1.0 - q.min(0.99999)), us.max(0.1)))
                .collect();
            (n.clone(), pts)
        })
        .collect();
    let y_max = curves
        .iter()
        .flat_map(|(_, c)| c.iter().map(|p| p.1))
        .fold(1.0, f64::max);
    let root = SVGBackend::new(path, (1000, 650)).into_drawing_area();
    let err = |e| anyhow::anyhow!("plotting {}: {e}", path.display());
    root.fill(&WHITE).map_err(err)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(
            (1.0..100_000.0f64).log_scale(),
            (0.1..y_max * 2.0).log_scale(),
        )
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("percentile")
        .y_desc("latency (us)")
        .x_label_formatter(&|x| format!("{:.3}%", 100.0 * (1.0 - 1.0 / x)))
        .draw()
        .map_err(err)?;
    for (i, (name, pts)) in curves.iter().enumerate() {
        let colour = Palette99::pick(i).to_rgba();
        chart
            .draw_series(LineSeries::new(pts.clone(), colour.stroke_width(2)))
            .map_err(err)?
            .label(name.as_str())
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 18, y)], colour.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(err)?;
    root.present().map_err(err)?;
    Ok(())
}
