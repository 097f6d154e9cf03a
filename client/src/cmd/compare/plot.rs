//! One SVG per displacement: median rotation and translation-direction errors against the
//! number of points, one line per estimator (the layout of Malis Figures 14-18).

use std::path::{Path, PathBuf};

use anyhow::{anyhow, Result};
use plotters::prelude::*;

use super::{CaseResult, ESTIMATORS};

const COLOURS: [RGBColor; 6] = [
    RGBColor(200, 30, 30),
    RGBColor(30, 120, 200),
    RGBColor(20, 150, 60),
    RGBColor(150, 200, 60),
    RGBColor(140, 60, 170),
    RGBColor(90, 90, 90),
];

fn err<E: std::fmt::Display>(e: E) -> anyhow::Error {
    anyhow!("plotting: {e}")
}

/// Writes `<case>.svg` into `dir` and returns its path.
pub fn write_case(r: &CaseResult, dir: &Path) -> Result<PathBuf> {
    let path = dir.join(format!("{}.svg", r.case.name));
    draw(r, &path)?;
    Ok(path)
}

fn draw(r: &CaseResult, path: &Path) -> Result<()> {
    let root = SVGBackend::new(path, (1100, 450)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let panels = root.split_evenly((1, 2));
    let n0 = *r.sizes.first().unwrap_or(&8) as f64;
    let n1 = (*r.sizes.last().unwrap_or(&30) as f64).max(n0 + 1.0);
    for (panel, (title, pick)) in panels.iter().zip([
        ("rotation error (deg), median", 0usize),
        ("translation error (deg), median", 1),
    ]) {
        let value = |ni: usize, ei: usize| {
            let c = &r.cells[ni][ei];
            if pick == 0 {
                c.rotation.median
            } else {
                c.translation.median
            }
        };
        let mut y_max = 1e-2f64;
        for ni in 0..r.sizes.len() {
            for ei in 0..ESTIMATORS.len() {
                let v = value(ni, ei);
                if v.is_finite() {
                    y_max = y_max.max(v);
                }
            }
        }
        let mut chart = ChartBuilder::on(panel)
            .caption(
                format!("{} ({}): {title}", r.case.name, r.case.figure),
                ("sans-serif", 16),
            )
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(50)
            .build_cartesian_2d(n0..n1, (1e-3f64..y_max * 1.5).log_scale())
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("number of points")
            .draw()
            .map_err(err)?;
        for (ei, e) in ESTIMATORS.iter().enumerate() {
            let colour = COLOURS[ei % COLOURS.len()];
            let pts: Vec<(f64, f64)> = r
                .sizes
                .iter()
                .enumerate()
                .map(|(ni, &n)| (n as f64, value(ni, ei)))
                .filter(|(_, v)| v.is_finite() && *v > 0.0)
                .collect();
            if pts.is_empty() {
                continue;
            }
            chart
                .draw_series(LineSeries::new(pts.iter().copied(), colour.stroke_width(2)))
                .map_err(err)?
                .label(e.label(r.case.planar))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
                });
            chart
                .draw_series(pts.iter().map(|&p| Circle::new(p, 3, colour.filled())))
                .map_err(err)?;
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(err)?;
    }
    root.present().map_err(err)?;
    Ok(())
}
