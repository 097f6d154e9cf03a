//! SVG plots of a simulated run (plotters), read from the CSV columns by name so monocular and
//! stereo-rig runs share them: image trajectories, error and velocities vs iteration, and the
//! camera (or end-effector) path in 3D as three orthogonal projections.

use std::path::Path;

use anyhow::{anyhow, Result};
use nalgebra::Vector3;
use plotters::prelude::*;
use viservo_geometry::Pose;

type Rows = [Vec<Option<f64>>];

fn column(header: &[String], name: &str) -> Option<usize> {
    header.iter().position(|h| h == name)
}

fn series(rows: &Rows, x: usize, y: usize) -> Vec<(f64, f64)> {
    rows.iter()
        .filter_map(|r| Some((r.get(x).copied().flatten()?, r.get(y).copied().flatten()?)))
        .filter(|(a, b)| a.is_finite() && b.is_finite())
        .collect()
}

fn bounds(points: impl Iterator<Item = (f64, f64)>) -> Option<(f64, f64, f64, f64)> {
    let mut b: Option<(f64, f64, f64, f64)> = None;
    for (x, y) in points {
        b = Some(match b {
            None => (x, x, y, y),
            Some((x0, x1, y0, y1)) => (x0.min(x), x1.max(x), y0.min(y), y1.max(y)),
        });
    }
    b.map(|(x0, x1, y0, y1)| {
        let (dx, dy) = ((x1 - x0).max(1e-9) * 0.05, (y1 - y0).max(1e-9) * 0.05);
        (x0 - dx, x1 + dx, y0 - dy, y1 + dy)
    })
}

fn err<E: std::fmt::Display>(e: E) -> anyhow::Error {
    anyhow!("plotting: {e}")
}

/// Writes image.svg (one per camera prefix), error.svg, velocity.svg and path.svg into `dir`.
pub fn write_all(header: &[String], rows: &Rows, dir: &Path) -> Result<()> {
    for prefix in ["", "l_", "r_"] {
        plot_image(header, rows, prefix, dir)?;
    }
    plot_error(header, rows, dir)?;
    plot_velocity(header, rows, dir)?;
    plot_path(header, rows, dir)?;
    Ok(())
}

fn plot_image(header: &[String], rows: &Rows, prefix: &str, dir: &Path) -> Result<()> {
    let mut tracks = Vec::new();
    let mut planned = Vec::new();
    let mut i = 0;
    while let (Some(u), Some(v)) = (
        column(header, &format!("{prefix}u{i}")),
        column(header, &format!("{prefix}v{i}")),
    ) {
        tracks.push(series(rows, u, v));
        if let (Some(us), Some(vs)) = (
            column(header, &format!("{prefix}us{i}")),
            column(header, &format!("{prefix}vs{i}")),
        ) {
            planned.push(series(rows, us, vs));
        }
        i += 1;
    }
    if tracks.is_empty() {
        return Ok(());
    }
    let Some((x0, x1, y0, y1)) = bounds(tracks.iter().chain(planned.iter()).flatten().copied())
    else {
        return Ok(());
    };
    let name = if prefix.is_empty() {
        "image.svg".to_string()
    } else {
        format!("image_{}.svg", prefix.trim_end_matches('_'))
    };
    let path = dir.join(name);
    let root = SVGBackend::new(&path, (800, 640)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    // Image v grows downwards: flip the y range.
    let mut chart = ChartBuilder::on(&root)
        .caption("image trajectories (pixels)", ("sans-serif", 20))
        .margin(10)
        .x_label_area_size(30)
        .y_label_area_size(50)
        .build_cartesian_2d(x0..x1, y1..y0)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("u")
        .y_desc("v")
        .draw()
        .map_err(err)?;
    for (k, t) in tracks.iter().enumerate() {
        let color = Palette99::pick(k).to_rgba();
        chart
            .draw_series(LineSeries::new(t.iter().copied(), color.stroke_width(2)))
            .map_err(err)?;
        if let (Some(a), Some(b)) = (t.first(), t.last()) {
            chart
                .draw_series([Circle::new(*a, 4, color.filled())])
                .map_err(err)?;
            chart
                .draw_series([Cross::new(*b, 5, color.stroke_width(2))])
                .map_err(err)?;
        }
    }
    for (k, t) in planned.iter().enumerate() {
        let color = Palette99::pick(k).mix(0.4);
        chart
            .draw_series(LineSeries::new(t.iter().copied(), color.stroke_width(1)))
            .map_err(err)?;
    }
    root.present().map_err(err)?;
    Ok(())
}

fn plot_error(header: &[String], rows: &Rows, dir: &Path) -> Result<()> {
    let (Some(it), Some(e)) = (column(header, "iter"), column(header, "err_norm")) else {
        return Ok(());
    };
    let pts: Vec<(f64, f64)> = series(rows, it, e)
        .into_iter()
        .filter(|p| p.1 > 0.0)
        .map(|(k, v)| (k, v.log10()))
        .collect();
    let Some((x0, x1, y0, y1)) = bounds(pts.iter().copied()) else {
        return Ok(());
    };
    let path = dir.join("error.svg");
    let root = SVGBackend::new(&path, (800, 480)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let mut chart = ChartBuilder::on(&root)
        .caption("task error", ("sans-serif", 20))
        .margin(10)
        .x_label_area_size(30)
        .y_label_area_size(60)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("iteration")
        .y_desc("log10 ||e||")
        .draw()
        .map_err(err)?;
    chart
        .draw_series(LineSeries::new(pts, BLUE.stroke_width(2)))
        .map_err(err)?;
    root.present().map_err(err)?;
    Ok(())
}

fn plot_velocity(header: &[String], rows: &Rows, dir: &Path) -> Result<()> {
    let Some(it) = column(header, "iter") else {
        return Ok(());
    };
    let names = ["vx", "vy", "vz", "wx", "wy", "wz"];
    let all: Vec<(usize, Vec<(f64, f64)>)> = names
        .iter()
        .enumerate()
        .filter_map(|(k, n)| column(header, n).map(|c| (k, series(rows, it, c))))
        .collect();
    let Some((x0, x1, y0, y1)) = bounds(all.iter().flat_map(|(_, s)| s.iter().copied())) else {
        return Ok(());
    };
    let path = dir.join("velocity.svg");
    let root = SVGBackend::new(&path, (800, 480)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "velocity screw (m/s, rad/s), before saturation",
            ("sans-serif", 20),
        )
        .margin(10)
        .x_label_area_size(30)
        .y_label_area_size(60)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("iteration")
        .draw()
        .map_err(err)?;
    for (k, s) in all {
        let color = Palette99::pick(k).to_rgba();
        chart
            .draw_series(LineSeries::new(s, color.stroke_width(2)))
            .map_err(err)?
            .label(names[k])
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(err)?;
    root.present().map_err(err)?;
    Ok(())
}

fn plot_path(header: &[String], rows: &Rows, dir: &Path) -> Result<()> {
    let cols: Option<Vec<usize>> = ["tx", "ty", "tz", "tux", "tuy", "tuz"]
        .iter()
        .map(|n| column(header, n))
        .collect();
    let Some(cols) = cols else {
        return Ok(());
    };
    // The rows hold cMo (eMo for a rig): the camera centre in the object frame is -R^T t.
    let centres: Vec<Vector3<f64>> = rows
        .iter()
        .filter_map(|r| {
            let v: Option<Vec<f64>> = cols.iter().map(|&c| r.get(c).copied().flatten()).collect();
            let v = v?;
            let pose = Pose::from_translation_theta_u(
                &Vector3::new(v[0], v[1], v[2]),
                &Vector3::new(v[3], v[4], v[5]),
            );
            Some(pose.inverse().translation)
        })
        .collect();
    if centres.is_empty() {
        return Ok(());
    }
    let path = dir.join("path.svg");
    let root = SVGBackend::new(&path, (1200, 420)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let panels = root.split_evenly((1, 3));
    for (panel, (a, b, label)) in
        panels
            .iter()
            .zip([(0, 1, ("X", "Y")), (0, 2, ("X", "Z")), (1, 2, ("Y", "Z"))])
    {
        let pts: Vec<(f64, f64)> = centres.iter().map(|c| (c[a], c[b])).collect();
        let Some((x0, x1, y0, y1)) = bounds(pts.iter().copied()) else {
            continue;
        };
        let mut chart = ChartBuilder::on(panel)
            .caption(
                format!("camera centre, object frame ({}{})", label.0, label.1),
                ("sans-serif", 16),
            )
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(50)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc(label.0)
            .y_desc(label.1)
            .draw()
            .map_err(err)?;
        chart
            .draw_series(LineSeries::new(pts.iter().copied(), RED.stroke_width(2)))
            .map_err(err)?;
        chart
            .draw_series([Circle::new(pts[0], 4, RED.filled())])
            .map_err(err)?;
    }
    root.present().map_err(err)?;
    Ok(())
}
