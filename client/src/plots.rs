//! The papers' figures of one servo run, as SVG files (plotters):
//! image trajectories of the points, followed and planned (Mezouar-Chaumette Fig. 6-9, Malis
//! Fig. 20), task error vs time, camera velocities vs time (Malis Fig. 21-22), the camera path
//! in 3D (true pose from the sim when known) and the cycle latency histogram.
//!
//! Producers: `viservo plot` fills a [`RunSeries`] from a recording
//! ([`RunSeries::from_recording`]); `viservo demo` fills one while it runs
//! ([`RunSeries::push_sample`], [`RunSeries::push_camera`]). Both call [`render`].

use std::path::{Path, PathBuf};

use anyhow::Context;
use plotters::coord::Shift;
use plotters::prelude::*;
use viservo_telemetry::Recording;

/// One feature's image trajectory; both vectors are indexed like [`RunSeries::time_s`].
/// Pixels; NaN where the point was invalid or had no set-point.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PointTrack {
    pub id: u32,
    pub followed: Vec<[f64; 2]>,
    pub planned: Vec<[f64; 2]>,
}

/// The time series of one run. Sample vectors (`error_norm`, `task_error`, `screw`,
/// `latency_us` and each track) share `time_s`; the camera path has its own time base.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RunSeries {
    /// Title put on every figure (e.g. "2.5D, 12 points").
    pub title: String,
    /// Image size in pixels, for the image-trajectory axes (None: fit the data).
    pub image_size: Option<(f64, f64)>,
    /// Seconds since the run's start, one per cycle.
    pub time_s: Vec<f64>,
    pub points: Vec<PointTrack>,
    /// Norm of the task error per cycle.
    pub error_norm: Vec<f64>,
    /// The 6 task error components per cycle (2.5D law: Malis eq. 22); empty if not known.
    pub task_error: Vec<[f64; 6]>,
    /// The screw per cycle: v (m/s) then omega (rad/s), camera frame.
    pub screw: Vec<[f64; 6]>,
    /// Seconds since the run's start, one per camera position.
    pub camera_time_s: Vec<f64>,
    /// Camera centre in the object frame (m), the sim's true pose when known.
    pub camera_positions: Vec<[f64; 3]>,
    /// Per-cycle latency (us) for the histogram, e.g. receive -> publish.
    pub latency_us: Vec<f64>,
    /// What `latency_us` measures (axis label).
    pub latency_label: String,
}

/// Longest polyline drawn per series: SVGs stay small for long 1 kHz runs.
const MAX_DRAWN: usize = 2_000;
const SIZE: (u32, u32) = (900, 650);
const STROKE: u32 = 2;

impl RunSeries {
    pub fn new(title: impl Into<String>) -> Self {
        RunSeries {
            title: title.into(),
            latency_label: "cycle latency (us)".into(),
            ..Default::default()
        }
    }

    /// Appends one cycle. `points` holds (feature id, followed pixel, planned pixel); a feature
    /// seen for the first time gets a track back-filled with NaN.
    pub fn push_sample(
        &mut self,
        t_s: f64,
        points: &[(u32, [f64; 2], [f64; 2])],
        error_norm: f64,
        screw: [f64; 6],
        latency_us: Option<f64>,
    ) {
        let k = self.time_s.len();
        self.time_s.push(t_s);
        for &(id, followed, planned) in points {
            let idx = match self.points.iter().position(|p| p.id == id) {
                Some(i) => i,
                None => {
                    self.points.push(PointTrack {
                        id,
                        followed: vec![[f64::NAN; 2]; k],
                        planned: vec![[f64::NAN; 2]; k],
                    });
                    self.points.len() - 1
                }
            };
            self.points[idx].followed.push(followed);
            self.points[idx].planned.push(planned);
        }
        // Tracks absent from this cycle stay aligned with time_s.
        for track in &mut self.points {
            track.followed.resize(k + 1, [f64::NAN; 2]);
            track.planned.resize(k + 1, [f64::NAN; 2]);
        }
        self.error_norm.push(error_norm);
        self.screw.push(screw);
        if let Some(l) = latency_us {
            self.latency_us.push(l);
        }
    }

    /// Appends one camera position (object frame, m).
    pub fn push_camera(&mut self, t_s: f64, position: [f64; 3]) {
        self.camera_time_s.push(t_s);
        self.camera_positions.push(position);
    }

    /// A recording's cycles and (if present) the sim's true poses, timed from the first cycle.
    /// Latency is each cycle's receive -> publish time inside the daemon.
    pub fn from_recording(rec: &Recording, title: impl Into<String>) -> Self {
        let mut s = RunSeries::new(title);
        s.latency_label = "daemon cycle start -> publish (us)".into();
        let t0 = rec
            .records
            .first()
            .map(|r| r.log_time_ns())
            .or_else(|| rec.sim_poses.first().map(|p| p.stamp_ns))
            .unwrap_or(0);
        let secs = |ns: u64| (ns as i64 - t0 as i64) as f64 * 1e-9;
        let mut pts = Vec::new();
        for r in &rec.records {
            pts.clear();
            for i in 0..r.point_count() {
                let followed = if r.is_valid(i) {
                    r.measured[i]
                } else {
                    [f64::NAN; 2]
                };
                pts.push((r.ids[i], followed, r.planned[i]));
            }
            let latency = r.times.compute_ns().map(|ns| ns as f64 / 1e3);
            s.push_sample(secs(r.log_time_ns()), &pts, r.error_norm, r.screw, latency);
            if r.error_len() == 6 {
                s.task_error.push(r.error);
            }
        }
        if s.task_error.len() != s.time_s.len() {
            s.task_error.clear();
        }
        for p in &rec.sim_poses {
            s.push_camera(secs(p.stamp_ns), p.camera_position_in_object());
        }
        s
    }
}

/// Writes the figures into `dir` (created if missing) and returns the files written. A figure
/// with no data (e.g. no camera path without a sim) is skipped.
pub fn render(series: &RunSeries, dir: &Path) -> anyhow::Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut written = Vec::new();
    let mut emit = |name: &str,
                    draw: &dyn Fn(&DrawingArea<SVGBackend, Shift>) -> anyhow::Result<()>|
     -> anyhow::Result<()> {
        let path = dir.join(name);
        {
            let root = SVGBackend::new(&path, SIZE).into_drawing_area();
            root.fill(&WHITE).map_err(plot_err)?;
            draw(&root).with_context(|| format!("drawing {}", path.display()))?;
            root.present().map_err(plot_err)?;
        }
        written.push(path);
        Ok(())
    };
    if series
        .points
        .iter()
        .any(|p| has_finite(&p.followed) || has_finite(&p.planned))
    {
        emit("image_trajectories.svg", &|root| {
            draw_image_trajectories(series, root)
        })?;
    }
    if !series.error_norm.is_empty() {
        emit("error.svg", &|root| draw_error(series, root))?;
    }
    if !series.screw.is_empty() {
        emit("velocities.svg", &|root| draw_velocities(series, root))?;
    }
    if !series.camera_positions.is_empty() {
        emit("camera_path.svg", &|root| draw_camera_path(series, root))?;
    }
    if series.latency_us.iter().any(|x| x.is_finite()) {
        emit("latency_histogram.svg", &|root| {
            draw_latency_histogram(series, root)
        })?;
    }
    Ok(written)
}

fn plot_err<E: std::error::Error + Send + Sync + 'static>(
    e: DrawingAreaErrorKind<E>,
) -> anyhow::Error {
    anyhow::anyhow!("plotters: {e}")
}

fn has_finite(xs: &[[f64; 2]]) -> bool {
    xs.iter().any(|p| p[0].is_finite() && p[1].is_finite())
}

/// Every `step`-th index so at most [`MAX_DRAWN`] samples are drawn, plus the last one.
fn decimated(len: usize) -> impl Iterator<Item = usize> {
    let step = len.div_ceil(MAX_DRAWN).max(1);
    (0..len)
        .step_by(step)
        .chain((len > 0 && !(len - 1).is_multiple_of(step)).then(|| len - 1))
}

/// Splits a series at non-finite values, so gaps are not bridged by a straight line.
fn finite_runs<T: Copy>(items: impl Iterator<Item = Option<T>>) -> Vec<Vec<T>> {
    let mut runs = vec![Vec::new()];
    for item in items {
        match item {
            Some(x) => runs.last_mut().map(|r| r.push(x)).unwrap_or(()),
            None => {
                if runs.last().is_some_and(|r| !r.is_empty()) {
                    runs.push(Vec::new());
                }
            }
        }
    }
    runs.retain(|r| !r.is_empty());
    runs
}

/// Range covering the finite values, padded by 5 % (a constant series gets +-1).
fn padded_range(values: impl Iterator<Item = f64>) -> std::ops::Range<f64> {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return 0.0..1.0;
    }
    let pad = if hi > lo { 0.05 * (hi - lo) } else { 1.0 };
    (lo - pad)..(hi + pad)
}

fn time_range(t: &[f64]) -> std::ops::Range<f64> {
    let end = t
        .iter()
        .copied()
        .filter(|x| x.is_finite())
        .fold(0.0, f64::max);
    let start = t
        .iter()
        .copied()
        .filter(|x| x.is_finite())
        .fold(end, f64::min);
    if end > start {
        start..end
    } else {
        start..start + 1.0
    }
}

fn draw_image_trajectories(
    s: &RunSeries,
    root: &DrawingArea<SVGBackend, Shift>,
) -> anyhow::Result<()> {
    let all = || {
        s.points
            .iter()
            .flat_map(|p| p.followed.iter().chain(&p.planned))
    };
    let (xr, yr) = match s.image_size {
        Some((w, h)) => (0.0..w, 0.0..h),
        None => (
            padded_range(all().map(|p| p[0])),
            padded_range(all().map(|p| p[1])),
        ),
    };
    // Image rows grow downwards: plot -v so the figure looks like the image.
    let mut chart = ChartBuilder::on(root)
        .caption(
            format!("{}: image trajectories", s.title),
            ("sans-serif", 22),
        )
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(xr, -yr.end..-yr.start)
        .map_err(plot_err)?;
    chart
        .configure_mesh()
        .x_desc("u (pixels)")
        .y_desc("v (pixels)")
        .y_label_formatter(&|y| format!("{:.0}", -y))
        .draw()
        .map_err(plot_err)?;
    for (i, track) in s.points.iter().enumerate() {
        let colour = Palette99::pick(i).to_rgba();
        let xy = |p: &[f64; 2]| (p[0].is_finite() && p[1].is_finite()).then_some((p[0], -p[1]));
        for run in finite_runs(decimated(track.followed.len()).map(|k| xy(&track.followed[k]))) {
            chart
                .draw_series(LineSeries::new(run, colour.stroke_width(STROKE)))
                .map_err(plot_err)?;
        }
        for run in finite_runs(decimated(track.planned.len()).map(|k| xy(&track.planned[k]))) {
            chart
                .draw_series(DashedLineSeries::new(run, 6, 4, colour.stroke_width(1)))
                .map_err(plot_err)?;
        }
        // Start (circle) and end (cross) of the followed trajectory, as in the papers.
        let finite: Vec<(f64, f64)> = track.followed.iter().filter_map(xy).collect();
        if let (Some(&a), Some(&b)) = (finite.first(), finite.last()) {
            chart
                .draw_series([Circle::new(a, 5, colour.stroke_width(STROKE))])
                .map_err(plot_err)?;
            chart
                .draw_series([Cross::new(b, 5, colour.stroke_width(STROKE))])
                .map_err(plot_err)?;
        }
        if let Some(goal) = track.planned.iter().rev().find_map(xy) {
            chart
                .draw_series([TriangleMarker::new(goal, 5, colour.filled())])
                .map_err(plot_err)?;
        }
    }
    root.draw(&Text::new(
        "solid: followed, dashed: planned; o start, x end, triangle goal",
        (70, SIZE.1 as i32 - 18),
        ("sans-serif", 14),
    ))
    .map_err(plot_err)?;
    Ok(())
}

fn draw_lines(
    area: &DrawingArea<SVGBackend, Shift>,
    caption: &str,
    y_desc: &str,
    t: &[f64],
    series: &[(&str, Vec<f64>)],
) -> anyhow::Result<()> {
    let yr = padded_range(series.iter().flat_map(|(_, v)| v.iter().copied()));
    let mut chart = ChartBuilder::on(area)
        .caption(caption, ("sans-serif", 20))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(70)
        .build_cartesian_2d(time_range(t), yr)
        .map_err(plot_err)?;
    chart
        .configure_mesh()
        .x_desc("time (s)")
        .y_desc(y_desc)
        .draw()
        .map_err(plot_err)?;
    for (i, (name, values)) in series.iter().enumerate() {
        let colour = Palette99::pick(i).to_rgba();
        let n = values.len().min(t.len());
        let pts = decimated(n)
            .map(|k| (t[k].is_finite() && values[k].is_finite()).then(|| (t[k], values[k])));
        let mut first = true;
        for run in finite_runs(pts) {
            let drawn = chart
                .draw_series(LineSeries::new(run, colour.stroke_width(STROKE)))
                .map_err(plot_err)?;
            if first {
                drawn.label(*name).legend(move |(x, y)| {
                    PathElement::new([(x, y), (x + 18, y)], colour.stroke_width(STROKE))
                });
                first = false;
            }
        }
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(plot_err)?;
    Ok(())
}

fn draw_error(s: &RunSeries, root: &DrawingArea<SVGBackend, Shift>) -> anyhow::Result<()> {
    let title = format!("{}: task error", s.title);
    if s.task_error.len() == s.time_s.len() && !s.task_error.is_empty() {
        let (top, bottom) = root.split_vertically(SIZE.1 / 2);
        draw_lines(
            &top,
            &title,
            "||e||",
            &s.time_s,
            &[("||e||", s.error_norm.clone())],
        )?;
        // Malis eq. 22: e = (x - x*, y - y*, log(Z/Z*), theta u).
        let names = [
            "e_x",
            "e_y",
            "e_z (log Z/Z*)",
            "theta u_x",
            "theta u_y",
            "theta u_z",
        ];
        let comps: Vec<(&str, Vec<f64>)> = names
            .iter()
            .enumerate()
            .map(|(j, n)| (*n, s.task_error.iter().map(|e| e[j]).collect()))
            .collect();
        draw_lines(&bottom, "error components", "e", &s.time_s, &comps)
    } else {
        draw_lines(
            root,
            &title,
            "||e||",
            &s.time_s,
            &[("||e||", s.error_norm.clone())],
        )
    }
}

fn draw_velocities(s: &RunSeries, root: &DrawingArea<SVGBackend, Shift>) -> anyhow::Result<()> {
    let (top, bottom) = root.split_vertically(SIZE.1 / 2);
    let comp = |j: usize| s.screw.iter().map(|v| v[j]).collect::<Vec<f64>>();
    draw_lines(
        &top,
        &format!("{}: translational velocity", s.title),
        "v (m/s)",
        &s.time_s,
        &[("v_x", comp(0)), ("v_y", comp(1)), ("v_z", comp(2))],
    )?;
    draw_lines(
        &bottom,
        "rotational velocity",
        "omega (rad/s)",
        &s.time_s,
        &[("w_x", comp(3)), ("w_y", comp(4)), ("w_z", comp(5))],
    )
}

fn draw_camera_path(s: &RunSeries, root: &DrawingArea<SVGBackend, Shift>) -> anyhow::Result<()> {
    let c = &s.camera_positions;
    let r = |j: usize| padded_range(c.iter().map(|p| p[j]));
    let mut chart = ChartBuilder::on(root)
        .caption(
            format!("{}: camera path (object frame, m)", s.title),
            ("sans-serif", 22),
        )
        .margin(20)
        .build_cartesian_3d(r(0), r(1), r(2))
        .map_err(plot_err)?;
    chart.with_projection(|mut pb| {
        pb.yaw = 0.6;
        pb.pitch = 0.35;
        pb.scale = 0.85;
        pb.into_matrix()
    });
    chart
        .configure_axes()
        .x_formatter(&|x| format!("x {x:.2}"))
        .y_formatter(&|y| format!("y {y:.2}"))
        .z_formatter(&|z| format!("z {z:.2}"))
        .draw()
        .map_err(plot_err)?;
    let xyz = |p: &[f64; 3]| {
        p.iter()
            .all(|v| v.is_finite())
            .then_some((p[0], p[1], p[2]))
    };
    for run in finite_runs(decimated(c.len()).map(|k| xyz(&c[k]))) {
        chart
            .draw_series(LineSeries::new(run, BLUE.stroke_width(STROKE)))
            .map_err(plot_err)?;
    }
    let finite: Vec<(f64, f64, f64)> = c.iter().filter_map(xyz).collect();
    if let (Some(&a), Some(&b)) = (finite.first(), finite.last()) {
        chart
            .draw_series([Circle::new(a, 6, GREEN.filled())])
            .map_err(plot_err)?
            .label("start")
            .legend(|(x, y)| Circle::new((x, y), 5, GREEN.filled()));
        chart
            .draw_series([Circle::new(b, 6, RED.filled())])
            .map_err(plot_err)?
            .label("end")
            .legend(|(x, y)| Circle::new((x, y), 5, RED.filled()));
        chart
            .configure_series_labels()
            .border_style(BLACK)
            .draw()
            .map_err(plot_err)?;
    }
    Ok(())
}

/// Bin edges and counts of the finite values: 60 equal bins up to the 99.9th percentile, plus
/// one overflow bin for the tail up to the maximum (so one stall does not squash the figure).
pub fn histogram_bins(values: &[f64]) -> Vec<(f64, f64, u64)> {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return Vec::new();
    }
    v.sort_by(f64::total_cmp);
    let lo = v[0];
    let max = v[v.len() - 1];
    let p999 = v[((v.len() - 1) as f64 * 0.999).round() as usize];
    let hi = if p999 > lo { p999 } else { lo + 1.0 };
    const BINS: usize = 60;
    let width = (hi - lo) / BINS as f64;
    let mut bins: Vec<(f64, f64, u64)> = (0..BINS)
        .map(|i| (lo + i as f64 * width, lo + (i + 1) as f64 * width, 0))
        .collect();
    let mut overflow = 0u64;
    for x in v {
        if x > hi {
            overflow += 1;
        } else {
            let i = (((x - lo) / width) as usize).min(BINS - 1);
            bins[i].2 += 1;
        }
    }
    if overflow > 0 {
        bins.push((hi, max.max(hi + width), overflow));
    }
    bins
}

fn draw_latency_histogram(
    s: &RunSeries,
    root: &DrawingArea<SVGBackend, Shift>,
) -> anyhow::Result<()> {
    let bins = histogram_bins(&s.latency_us);
    let top = bins.iter().map(|b| b.2).max().unwrap_or(1).max(1) as f64;
    let x_end = bins.last().map(|b| b.1).unwrap_or(1.0);
    let x_start = bins.first().map(|b| b.0).unwrap_or(0.0);
    let n = s.latency_us.iter().filter(|x| x.is_finite()).count();
    let mut chart = ChartBuilder::on(root)
        .caption(
            format!("{}: latency ({} cycles)", s.title, n),
            ("sans-serif", 22),
        )
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(x_start..x_end, (0.8..top * 1.5).log_scale())
        .map_err(plot_err)?;
    chart
        .configure_mesh()
        .x_desc(s.latency_label.as_str())
        .y_desc("cycles (log)")
        .draw()
        .map_err(plot_err)?;
    chart
        .draw_series(bins.iter().filter(|b| b.2 > 0).map(|&(a, b, count)| {
            Rectangle::new([(a, 0.8), (b, count as f64)], BLUE.mix(0.6).filled())
        }))
        .map_err(plot_err)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decimation_keeps_first_and_last_and_bounds_the_count() {
        for len in [0usize, 1, 2, 1999, 2000, 2001, 10_007] {
            let idx: Vec<usize> = decimated(len).collect();
            assert!(idx.len() <= MAX_DRAWN + 1, "len {len}: {}", idx.len());
            if len > 0 {
                assert_eq!(idx[0], 0);
                assert_eq!(*idx.last().unwrap(), len - 1);
            }
        }
    }

    #[test]
    fn histogram_counts_every_finite_value_once() {
        let mut v: Vec<f64> = (0..10_000).map(|i| (i % 97) as f64).collect();
        v.push(f64::NAN);
        v.push(5_000.0); // a stall goes to the overflow bin
        let bins = histogram_bins(&v);
        assert_eq!(bins.iter().map(|b| b.2).sum::<u64>(), 10_001);
        let last = bins.last().unwrap();
        assert!(last.1 >= 5_000.0 && last.2 >= 1);
    }

    #[test]
    fn push_sample_keeps_tracks_aligned_when_points_come_and_go() {
        let mut s = RunSeries::new("t");
        s.push_sample(0.0, &[(1, [1.0, 1.0], [0.0, 0.0])], 1.0, [0.0; 6], None);
        s.push_sample(
            0.1,
            &[(2, [2.0, 2.0], [0.0, 0.0])],
            0.5,
            [0.0; 6],
            Some(3.0),
        );
        assert_eq!(s.points.len(), 2);
        for p in &s.points {
            assert_eq!(p.followed.len(), 2);
            assert_eq!(p.planned.len(), 2);
        }
        assert!(s.points[0].followed[1][0].is_nan());
        assert!(s.points[1].followed[0][0].is_nan());
        assert_eq!(s.latency_us, vec![3.0]);
    }

    #[test]
    fn finite_runs_split_at_gaps() {
        let runs = finite_runs([Some(1), None, None, Some(2), Some(3), None].into_iter());
        assert_eq!(runs, vec![vec![1], vec![2, 3]]);
    }
}
