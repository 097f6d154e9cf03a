//! `viservo bench geometry [--json]`: per-call median and p99 of each homography estimator and
//! of the decomposition, and of `Auto` + decomposition (what the daemon runs by default), for
//! N = 8, 12, 28, 100 points.
//!
//! Scenes (seeded, in normalised coordinates, noise-free unless `--noise`): the non-planar
//! target is N points in a 20 cm cube 0.8 m in front of the desired camera, seen after a
//! generic displacement (rotation up to ~30 deg, translation 5-30 cm); DLT is timed on a
//! planar target of N points.
//! The row `hl+decompose-near` times HL + decomposition on the same target after that
//! displacement divided by 100 (0.5-3 mm, 0.06-0.3 deg: the servo's last cycles).
//! The row `servo-step` times what the daemon's 2.5D task computes each cycle
//! (`viservo_control::pipeline::Pipeline25d::step`): the estimator locked by the first cycle's
//! `Auto` (HL on these scenes), the reference points chosen once per goal (so not per call,
//! unlike `hl+decompose`), the decomposition with the tracked normal as prior, and the 2.5D
//! law.
//! `--noise P` adds Gaussian noise of P pixels (f = 800 px) to both images: what a servo loop
//! on real features sees, and where HL's Sampson refinement (`hl/refine.rs`) runs; on
//! noise-free images it stops at its first check, so the default times the linear path.
//! Each call is timed alone with `Instant` after a warm-up, over a few scenes in turn (so one
//! lucky branch pattern does not dominate), into an HDR histogram at 1 ns resolution.
//! Timing is measured and printed here, never asserted anywhere.

use std::hint::black_box;
use std::io::Write;
use std::time::Instant;

use anyhow::Context;
use hdrhistogram::Histogram;
use nalgebra::{Matrix3, Vector2, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use viservo_control::pipeline::{Pipeline25d, PipelineConfig};
use viservo_geometry::decompose::decompose;
use viservo_geometry::homography::{self, hl, HomographyEstimate, HomographyOptions, Method};
use viservo_geometry::{so3, CameraIntrinsics, GeometryError};

#[derive(clap::Args)]
pub struct Args {
    /// Print a JSON list of {"estimator", "n", "median_us", "p99_us"} instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Timed calls per estimator and point count (after the warm-up).
    #[arg(long, default_value_t = 20_000)]
    pub samples: usize,
    /// Time only this estimator (dlt, hl, vp, el, decompose, hl-linear, hl-linear+decompose,
    /// hl+decompose, auto+decompose, hl+decompose-near), e.g. for a profiler.
    #[arg(long)]
    pub only: Option<String>,
    /// Time only this point count (one of 8, 12, 28, 100), e.g. for a profiler.
    #[arg(long)]
    pub n: Option<usize>,
    /// Standard deviation of the image noise, pixels (at a focal length of 800 px).
    #[arg(long, default_value_t = 0.0)]
    pub noise: f64,
}

/// Focal length (pixels) at which `--noise` is converted to normalised coordinates.
const FOCAL_PX: f64 = 800.0;

const POINT_COUNTS: [usize; 4] = [8, 12, 28, 100];
const SCENES: usize = 8;

#[derive(serde::Serialize)]
struct Row {
    estimator: &'static str,
    n: usize,
    median_us: f64,
    p99_us: f64,
}

struct Scene {
    desired: Vec<Vector2<f64>>,
    current: Vec<Vector2<f64>>,
}

fn random_unit(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    loop {
        let v = Vector3::new(
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
        );
        let n = v.norm();
        if n > 0.1 && n <= 1.0 {
            return v / n;
        }
    }
}

/// Projects object points `x` (desired frame) in both cameras; `None` if one is behind.
fn project(x: &[Vector3<f64>], r: &Matrix3<f64>, t: &Vector3<f64>) -> Option<Scene> {
    let mut desired = Vec::with_capacity(x.len());
    let mut current = Vec::with_capacity(x.len());
    for p in x {
        let q = r * p + t;
        if p.z < 0.1 || q.z < 0.1 {
            return None;
        }
        desired.push(Vector2::new(p.x / p.z, p.y / p.z));
        current.push(Vector2::new(q.x / q.z, q.y / q.z));
    }
    Some(Scene { desired, current })
}

/// The displacement of the scenes: generic, or divided by [`NEAR_GOAL_FACTOR`].
#[derive(Clone, Copy, PartialEq)]
enum Displacement {
    Generic,
    NearGoal,
}

/// The near-goal scenes' displacement is the generic one divided by this (0.5-3 mm,
/// 0.06-0.3 deg: the servo's last cycles, where eq. 30's gap is small).
const NEAR_GOAL_FACTOR: f64 = 100.0;

fn scene(
    rng: &mut ChaCha8Rng,
    n: usize,
    planar: bool,
    displacement: Displacement,
    noise: &Normal<f64>,
) -> Scene {
    let mut s = noise_free_scene(rng, n, planar, displacement);
    if noise.std_dev() > 0.0 {
        for p in s.desired.iter_mut().chain(s.current.iter_mut()) {
            *p += Vector2::new(noise.sample(rng), noise.sample(rng));
        }
    }
    s
}

fn noise_free_scene(
    rng: &mut ChaCha8Rng,
    n: usize,
    planar: bool,
    displacement: Displacement,
) -> Scene {
    let scale = match displacement {
        Displacement::Generic => 1.0,
        Displacement::NearGoal => 1.0 / NEAR_GOAL_FACTOR,
    };
    loop {
        let r = so3::exp(&(random_unit(rng) * rng.gen_range(0.1..0.5) * scale));
        let t = random_unit(rng) * rng.gen_range(0.05..0.3) * scale;
        let x: Vec<Vector3<f64>> = (0..n)
            .map(|_| {
                let (a, b) = (rng.gen_range(-0.1..0.1), rng.gen_range(-0.1..0.1));
                // The planar target is the cube's tilted mid-plane z = 0.8 + 0.3 a.
                let c = if planar {
                    0.3 * a
                } else {
                    rng.gen_range(-0.1..0.1)
                };
                Vector3::new(a, b, 0.8 + c)
            })
            .collect();
        if let Some(s) = project(&x, &r, &t) {
            return s;
        }
    }
}

/// Times `f` on every scene in turn; `Ok(None)` if the estimator is not built.
fn time<S, T, E: Into<anyhow::Error>>(
    scenes: &[S],
    samples: usize,
    mut f: impl FnMut(&S) -> Result<T, E>,
) -> anyhow::Result<Option<(f64, f64)>> {
    for s in scenes {
        if let Err(e) = f(s) {
            let e: anyhow::Error = e.into();
            if let Some(GeometryError::ModelMismatch { reason }) = e.downcast_ref() {
                if reason.contains("not built") {
                    return Ok(None);
                }
            }
            anyhow::bail!("solver failed on a benchmark scene: {e}");
        }
    }
    let warmup = (samples / 10).max(100);
    for i in 0..warmup {
        let _ = black_box(f(black_box(&scenes[i % scenes.len()])));
    }
    let mut hist = Histogram::<u64>::new_with_bounds(1, 60_000_000_000, 3).context("histogram")?;
    for i in 0..samples {
        let s = black_box(&scenes[i % scenes.len()]);
        let start = Instant::now();
        let out = f(s);
        let ns = start.elapsed().as_nanos() as u64;
        let _ = black_box(out);
        hist.record(ns.max(1)).context("recording a sample")?;
    }
    Ok(Some((
        hist.value_at_quantile(0.5) as f64 / 1e3,
        hist.value_at_quantile(0.99) as f64 / 1e3,
    )))
}

/// The (desired, current) reference points of an estimate; points 0, 1, 2 when it has none
/// (HL falling back to the DLT on data without parallax).
type RefPoints = ([Vector2<f64>; 3], [Vector2<f64>; 3]);

fn reference_points(s: &Scene, e: &HomographyEstimate) -> RefPoints {
    let r = e.reference_points.unwrap_or([0, 1, 2]);
    (r.map(|i| s.desired[i]), r.map(|i| s.current[i]))
}

fn estimate(s: &Scene, method: Method) -> Result<HomographyEstimate, GeometryError> {
    homography::estimate(
        &s.desired,
        &s.current,
        &HomographyOptions {
            method,
            ..Default::default()
        },
    )
}

/// The rows this benchmark times, in the order it prints them (`--only` takes one).
const ESTIMATORS: [&str; 11] = [
    "dlt",
    "hl",
    "vp",
    "el",
    "decompose",
    "hl-linear",
    "hl-linear+decompose",
    "hl+decompose",
    "auto+decompose",
    "hl+decompose-near",
    "servo-step",
];

pub fn run(args: Args) -> anyhow::Result<i32> {
    anyhow::ensure!(args.samples > 0, "--samples must be positive");
    anyhow::ensure!(
        args.noise.is_finite() && args.noise >= 0.0,
        "--noise must be a finite non-negative number of pixels"
    );
    let noise = Normal::new(0.0, args.noise / FOCAL_PX).context("noise distribution")?;
    let mut rng = ChaCha8Rng::seed_from_u64(2026);
    let mut rows = Vec::new();
    let mut skipped = Vec::new();
    if let Some(n) = args.n {
        anyhow::ensure!(
            POINT_COUNTS.contains(&n),
            "--n must be one of {POINT_COUNTS:?}"
        );
    }
    if let Some(only) = args.only.as_deref() {
        anyhow::ensure!(
            ESTIMATORS.contains(&only),
            "--only must be one of {ESTIMATORS:?}"
        );
    }
    for &n in &POINT_COUNTS {
        let cube: Vec<Scene> = (0..SCENES)
            .map(|_| scene(&mut rng, n, false, Displacement::Generic, &noise))
            .collect();
        let plane: Vec<Scene> = (0..SCENES)
            .map(|_| scene(&mut rng, n, true, Displacement::Generic, &noise))
            .collect();
        // Drawn after the others, so that their scenes stay those of earlier releases.
        let near: Vec<Scene> = (0..SCENES)
            .map(|_| scene(&mut rng, n, false, Displacement::NearGoal, &noise))
            .collect();
        // Every N's scenes are drawn, so that `--n` times those of the full run.
        if args.n.is_some_and(|m| m != n) {
            continue;
        }
        let wanted = |name: &str| args.only.as_deref().is_none_or(|o| o == name);
        let mut push = |name: &'static str, r: Option<(f64, f64)>| match r {
            Some((median_us, p99_us)) => rows.push(Row {
                estimator: name,
                n,
                median_us,
                p99_us,
            }),
            None => skipped.push(format!("{name} (N = {n}): not built, skipped")),
        };
        if wanted("dlt") {
            push(
                "dlt",
                time(&plane, args.samples, |s| estimate(s, Method::Dlt))?,
            );
        }
        for (name, method) in [("hl", Method::Hl), ("vp", Method::Vp), ("el", Method::El)] {
            if wanted(name) {
                push(name, time(&cube, args.samples, |s| estimate(s, method))?);
            }
        }
        // The decomposition alone, of each cube scene's HL homography, tested on the points
        // of its reference plane (the three reference points; see `decompose`).
        if wanted("decompose") {
            let with_h: Vec<(Matrix3<f64>, RefPoints)> = cube
                .iter()
                .map(|s| estimate(s, Method::Hl).map(|e| (e.h, reference_points(s, &e))))
                .collect::<Result<_, _>>()
                .context("HL homography of a benchmark scene")?;
            push(
                "decompose",
                time(&with_h, args.samples, |(h, (d, c))| {
                    decompose(h, d, c, None)
                })?,
            );
        }
        // The paper's linear HL without the Sampson refinement of `hl/refine.rs` (the issue's
        // speed targets were set for it; on these noise-free scenes the refinement stops early,
        // under 1 px of noise it costs about twice as much at N = 12).
        if wanted("hl-linear") {
            push(
                "hl-linear",
                time(&cube, args.samples, |s| {
                    hl::estimate_linear(&s.desired, &s.current, None, None)
                })?,
            );
        }
        if wanted("hl-linear+decompose") {
            push(
                "hl-linear+decompose",
                time(&cube, args.samples, |s| {
                    let e = hl::estimate_linear(&s.desired, &s.current, None, None)?;
                    let (d, c) = reference_points(s, &e);
                    decompose(&e.h, &d, &c, None)
                })?,
            );
        }
        // HL + decomposition, and what the daemon runs by default (`Method::Auto`: the DLT's
        // planarity test, which these non-planar scenes fail, then HL) + decomposition.
        for (name, method) in [
            ("hl+decompose", Method::Hl),
            ("auto+decompose", Method::Auto),
        ] {
            if wanted(name) {
                push(
                    name,
                    time(&cube, args.samples, |s| {
                        let e = estimate(s, method)?;
                        let (d, c) = reference_points(s, &e);
                        decompose(&e.h, &d, &c, None)
                    })?,
                );
            }
        }
        // HL + decomposition near the goal: eq. 30's gap is below what the normal matrix
        // certifies there (`hl/linear.rs`), the servo's last cycles.
        if wanted("hl+decompose-near") {
            push(
                "hl+decompose-near",
                time(&near, args.samples, |s| {
                    let e = estimate(s, Method::Hl)?;
                    let (d, c) = reference_points(s, &e);
                    decompose(&e.h, &d, &c, None)
                })?,
            );
        }
        if wanted("servo-step") {
            let mut pipelines = cube
                .iter()
                .map(servo_pipeline)
                .collect::<anyhow::Result<Vec<_>>>()?;
            let scenes: Vec<usize> = (0..cube.len()).collect();
            push(
                "servo-step",
                time(&scenes, args.samples, |&i| {
                    pipelines[i].step(&cube[i].current)
                })?,
            );
        }
    }
    let mut out = String::new();
    if args.json {
        out = serde_json::to_string_pretty(&rows)? + "\n";
        for s in &skipped {
            eprintln!("{s}");
        }
    } else {
        out += &format!(
            "per-call time ({} samples each, after warm-up; {SCENES} scenes per N; {} px noise; \
             built for {})\n",
            args.samples,
            args.noise,
            build_target()
        );
        out += &format!(
            "{:<20} {:>4} {:>12} {:>12}\n",
            "estimator", "N", "median_us", "p99_us"
        );
        for r in &rows {
            out += &format!(
                "{:<20} {:>4} {:>12.3} {:>12.3}\n",
                r.estimator, r.n, r.median_us, r.p99_us
            );
        }
        for s in &skipped {
            out += &format!("{s}\n");
        }
    }
    // A closed pipe (`| head`) is the reader's choice, not a failure of the benchmark.
    match std::io::stdout().lock().write_all(out.as_bytes()) {
        Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => {
            Err(e).context("writing the results")
        }
        _ => Ok(0),
    }
}

/// The 2.5D pipeline of a goal at `s.desired`, as the daemon builds it when a goal arrives
/// (reference points: the largest triangle, the control point the first of them), after one
/// step, in which `Auto` locks the estimator.
fn servo_pipeline(s: &Scene) -> anyhow::Result<Pipeline25d> {
    let reference_points = hl::choose_reference_points(&s.desired)?;
    let cfg = PipelineConfig {
        camera: CameraIntrinsics::new(FOCAL_PX, FOCAL_PX, 320.0, 240.0, 0.0)?,
        reference_points,
        control_point: reference_points[0],
        d_hat_star: 0.8,
        gain: 0.5,
        method: Method::Auto,
        planar: None,
        image_noise: None,
        saturation: None,
        normal_prior: None,
    };
    let mut pipeline = Pipeline25d::new(cfg, &s.desired)?;
    pipeline.step(&s.current)?;
    Ok(pipeline)
}

/// The architecture and SIMD features this binary was compiled for. A build with
/// `RUSTFLAGS="-C target-cpu=native"` (AVX2 and FMA on this machine) ran HL + decomposition
/// 8-9% faster in this benchmark (7-12% in `hl_count`'s fastest batches) with bit-identical
/// answers (README, "Deployment build"), so figures of the two builds are not comparable.
fn build_target() -> String {
    let features: Vec<&str> = [
        ("avx512f", cfg!(target_feature = "avx512f")),
        ("avx2", cfg!(target_feature = "avx2")),
        ("fma", cfg!(target_feature = "fma")),
        ("sse4.2", cfg!(target_feature = "sse4.2")),
    ]
    .into_iter()
    .filter_map(|(name, on)| on.then_some(name))
    .collect();
    if features.is_empty() {
        format!("{}, baseline features", std::env::consts::ARCH)
    } else {
        format!("{}, {}", std::env::consts::ARCH, features.join("+"))
    }
}
