//! `viservo compare-estimators [--out DIR] [--samples 100] [--seed S] [--quick] [--sizes N,..]`: reproduces
//! the simulations of Malis Sec. 5 (Figures 14-18). For each displacement (planar target;
//! null rotation; rotation (6, 6, 6) deg; translation (6, 6, 6) cm; generic t = (-38, 38, 45)
//! cm, u theta = (64, -16, 138) deg) and each number of points N = 8..30, `samples` noisy image
//! pairs (1 px by default) are given to EL (R, t from the essential matrix), VP, HL (refined
//! by the Sampson error over all points and told the true normal of the reference plane,
//! `hl::estimate_with_normal_prior`), HL-linear (the paper's linear HL),
//! HL over all triples (as printed, linear, O(N^3)) and the planar DLT (all points for the planar target, the
//! 4 coplanar points alone otherwise). Homographies are decomposed and the candidate closest
//! to the true normal kept (the paper's second plane or known normal), unless that prior is
//! indecisive and the estimate's parallax tells the candidates apart
//! (`decompose::decompose_estimate`). HL also uses that normal to choose among the minima of its
//! refinement (the same knowledge, put to the same use: telling apart motions the images
//! barely distinguish). Errors (Sec. 5): the
//! rotation angle of R R-hat^T and the angle between t and t-hat, in degrees.
//! Prints the medians, writes compare_estimators.csv (median, mean absolute deviation, max,
//! failures) and one SVG per displacement into --out. `--sizes` replaces N = 8..30 (the paper's
//! range) by a list, up to 256 points; HL-all, O(N^3), is not run beyond N = 30 (its cells are
//! empty, as if every sample had failed, but without counting failures).

mod plot;
mod scene;
mod stats;

use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::{bail, Context};
use nalgebra::{Matrix3, Vector2, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::Normal;
use viservo_geometry::decompose::decompose_estimate;
use viservo_geometry::homography::{dlt, el, hl, vp, HomographyEstimate};
use viservo_geometry::{so3, Result as GeoResult};

use scene::{Case, CASES, TARGET_POINTS};
use stats::{summarize, Summary};

#[derive(clap::Args)]
pub struct Args {
    /// Directory for compare_estimators.csv and the SVG plots.
    #[arg(long, default_value = "out/compare-estimators")]
    pub out: PathBuf,
    /// Noisy samples per displacement and number of points.
    #[arg(long, default_value_t = 100)]
    pub samples: usize,
    /// Seed of the targets and of the noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Standard deviation of the image noise, pixels.
    #[arg(long, default_value_t = 1.0)]
    pub noise: f64,
    /// N in {8, 12, 20, 28} and at most 20 samples (for tests and debug builds).
    #[arg(long)]
    pub quick: bool,
    /// Numbers of points to compare, e.g. `30,50,100` (8..=256; default 8..=30, the paper's).
    #[arg(long, value_delimiter = ',', num_args = 1..)]
    pub sizes: Option<Vec<usize>>,
}

/// Beyond this N HL over all triples (O(N^3): 152k rows at N = 100) is not run.
const ALL_TRIPLES_MAX_N: usize = 30;

/// The estimators compared, in the order of the table.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Estimator {
    El,
    Vp,
    /// HL refined by the Sampson error over all points, told the true normal
    /// (`hl::estimate_with_normal_prior`; the daemon's HL is not told the normal).
    Hl,
    /// The paper's linear HL (`hl::estimate_linear`).
    HlLinear,
    HlAll,
    /// Planar DLT: all points (planar target) or the 4 coplanar points (non-planar).
    Dlt,
}

const ESTIMATORS: [Estimator; 6] = [
    Estimator::El,
    Estimator::Vp,
    Estimator::Hl,
    Estimator::HlLinear,
    Estimator::HlAll,
    Estimator::Dlt,
];

impl Estimator {
    pub fn label(self, planar: bool) -> &'static str {
        match self {
            Estimator::El => "EL",
            Estimator::Vp => "VP",
            Estimator::Hl => "HL",
            Estimator::HlLinear => "HL-linear",
            Estimator::HlAll => "HL-all",
            Estimator::Dlt if planar => "DLT",
            Estimator::Dlt => "DLT-coplanar",
        }
    }
}

/// The errors of one estimator at one N over the samples.
pub struct Cell {
    pub rotation: Summary,
    pub translation: Summary,
    pub failures: usize,
}

/// All cells of one displacement: `cells[n_index][estimator]`.
pub struct CaseResult {
    pub case: Case,
    pub sizes: Vec<usize>,
    pub cells: Vec<Vec<Cell>>,
    /// Points of the target, and how many of them leave the image.
    pub points: usize,
    pub outside_image: usize,
}

pub fn run(args: Args) -> anyhow::Result<i32> {
    if !(args.noise.is_finite() && args.noise >= 0.0) {
        bail!("--noise must be a finite non-negative number of pixels");
    }
    if args.samples == 0 {
        bail!("--samples must be at least 1");
    }
    let sizes: Vec<usize> = match (&args.sizes, args.quick) {
        (Some(sizes), _) => sizes.clone(),
        (None, true) => vec![8, 12, 20, 28],
        (None, false) => (hl::MIN_POINTS..=TARGET_POINTS).collect(),
    };
    if let Some(&n) = sizes
        .iter()
        .find(|&&n| !(hl::MIN_POINTS..=viservo_geometry::MAX_POINTS).contains(&n))
    {
        bail!(
            "--sizes: {n} is outside {}..={} (HL needs {} points)",
            hl::MIN_POINTS,
            viservo_geometry::MAX_POINTS,
            hl::MIN_POINTS
        );
    }
    let samples = if args.quick {
        args.samples.min(20)
    } else {
        args.samples
    };
    let noise = Normal::new(0.0, args.noise).context("noise distribution")?;
    let mut results = Vec::new();
    for (k, case) in CASES.iter().enumerate() {
        results.push(run_case(
            case,
            &sizes,
            samples,
            &noise,
            args.seed.wrapping_add(k as u64),
        ));
    }
    print!("{}", table(&results, samples, args.noise));
    print!("{}", claims(&results));
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let csv_path = args.out.join("compare_estimators.csv");
    std::fs::write(&csv_path, csv(&results))
        .with_context(|| format!("writing {}", csv_path.display()))?;
    let mut written = vec![csv_path];
    for r in &results {
        written.push(plot::write_case(r, &args.out)?);
    }
    for w in written {
        println!("wrote {}", w.display());
    }
    Ok(0)
}

/// Rotation errors, translation errors and failures of one estimator at one N.
type SampleErrors = (Vec<f64>, Vec<f64>, usize);

fn run_case(
    case: &Case,
    sizes: &[usize],
    samples: usize,
    noise: &Normal<f64>,
    seed: u64,
) -> CaseResult {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    // HL is told the noise the simulation adds (normalised units), which it needs at N <= 9
    // to tell zero parallax from a real one (`hl::estimate_with_noise`; the same holds for
    // `hl::estimate_with_normal_prior`).
    let image_noise = Some(noise.std_dev() / scene::camera().fx).filter(|s| *s > 0.0);
    let count = sizes.iter().copied().fold(TARGET_POINTS, usize::max);
    let points = scene::target(&mut rng, case.planar, count);
    let (normal, _) = scene::reference_plane(&points);
    let (des_px, cur_px, outside_image) = scene::project(&points, case);
    // errors[n_index][estimator]
    let mut errors: Vec<Vec<SampleErrors>> = sizes
        .iter()
        .map(|_| {
            ESTIMATORS
                .iter()
                .map(|_| (Vec::new(), Vec::new(), 0))
                .collect()
        })
        .collect();
    for _ in 0..samples {
        let des = scene::noisy_normalised(&mut rng, &des_px, noise);
        let cur = scene::noisy_normalised(&mut rng, &cur_px, noise);
        for (ni, &n) in sizes.iter().enumerate() {
            for (ei, &e) in ESTIMATORS.iter().enumerate() {
                if e == Estimator::HlAll && n > ALL_TRIPLES_MAX_N {
                    continue;
                }
                let slot = &mut errors[ni][ei];
                match motion(e, case.planar, &des[..n], &cur[..n], &normal, image_noise) {
                    Some((r, t)) => {
                        let (er, et) = motion_errors(case, &r, &t);
                        slot.0.push(er);
                        slot.1.push(et);
                    }
                    None => slot.2 += 1,
                }
            }
        }
    }
    let cells = errors
        .into_iter()
        .map(|row| {
            row.into_iter()
                .map(|(r, t, failures)| Cell {
                    rotation: summarize(&r),
                    translation: summarize(&t),
                    failures,
                })
                .collect()
        })
        .collect();
    CaseResult {
        case: *case,
        sizes: sizes.to_vec(),
        cells,
        points: count,
        outside_image,
    }
}

/// (R-hat, t-hat) of one estimator, or None when it fails (an error or no decomposition).
fn motion(
    e: Estimator,
    planar: bool,
    des: &[Vector2<f64>],
    cur: &[Vector2<f64>],
    normal: &Vector3<f64>,
    image_noise: Option<f64>,
) -> Option<(Matrix3<f64>, Vector3<f64>)> {
    let refs = Some([0, 1, 2]);
    let est: GeoResult<HomographyEstimate> = match e {
        Estimator::El => {
            let m = el::estimate_motion(des, cur).ok()?;
            return Some((m.rotation, m.translation));
        }
        Estimator::Vp => vp::estimate(des, cur, refs),
        Estimator::Hl => hl::estimate_with_normal_prior(des, cur, refs, image_noise, normal),
        Estimator::HlLinear => hl::estimate_linear(des, cur, refs, image_noise),
        Estimator::HlAll => hl::estimate_all_triples(des, cur, refs),
        Estimator::Dlt if planar => dlt::estimate(des, cur),
        Estimator::Dlt => dlt::estimate(&des[..4], &cur[..4]),
    };
    let est = est.ok()?;
    let dec = decompose_estimate(&est, des, cur, Some(normal)).ok()?;
    let pose = dec.chosen_pose()?;
    Some((pose.rotation, pose.t_over_d))
}

/// Rotation error (angle of R R-hat^T) and translation-direction error, degrees; the latter
/// is NaN when the true t is zero (undefined), 90 when t-hat is zero (no direction).
fn motion_errors(case: &Case, r: &Matrix3<f64>, t: &Vector3<f64>) -> (f64, f64) {
    let rot = so3::distance(&case.rotation(), r).to_degrees();
    let truth = case.translation();
    let trans = if truth.norm() == 0.0 {
        f64::NAN
    } else if t.norm().is_nan() || t.norm() == 0.0 {
        90.0
    } else {
        (truth.dot(t) / (truth.norm() * t.norm()))
            .clamp(-1.0, 1.0)
            .acos()
            .to_degrees()
    };
    (rot, trans)
}

fn fmt(v: f64) -> String {
    if v.is_finite() {
        format!("{v:6.2}")
    } else {
        "     -".into()
    }
}

fn table(results: &[CaseResult], samples: usize, noise: f64) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "Malis Sec. 5: median rotation / translation-direction error (deg), {samples} samples, {noise} px noise");
    for r in results {
        let c = &r.case;
        let _ = writeln!(
            s,
            "\n{} ({}): t = {:?} m, u theta = {:?} deg{}",
            c.name,
            c.figure,
            c.t,
            c.theta_u_deg,
            if r.outside_image > 0 {
                format!(
                    " ({} of the {} points leave the 640x480 image)",
                    r.outside_image, r.points
                )
            } else {
                String::new()
            }
        );
        let mut head = format!("{:>3}", "N");
        for e in ESTIMATORS {
            let _ = write!(head, " | {:>15}", e.label(c.planar));
        }
        let _ = writeln!(s, "{head}");
        for (ni, n) in r.sizes.iter().enumerate() {
            let mut line = format!("{n:>3}");
            for cell in &r.cells[ni] {
                let fail = if cell.failures > 0 { "*" } else { " " };
                let _ = write!(
                    line,
                    " | {} {}{}",
                    fmt(cell.rotation.median),
                    fmt(cell.translation.median),
                    fail
                );
            }
            let _ = writeln!(s, "{line}");
        }
    }
    let _ = writeln!(
        s,
        "\n(* some samples failed: see the failures column of the CSV)"
    );
    s
}

/// Up to this N HL on the bounded triple set must be at least as accurate as on all triples.
const ALL_TRIPLES_BOUND_N: usize = 28;

/// Malis's claims (Sec. 5): HL (the refined default) at least as accurate as EL and VP for the
/// planar target, the pure rotations and the pure translation; HL against HL on all triples
/// up to [`ALL_TRIPLES_BOUND_N`] (the bound on the bounded triple set); and the
/// linear HL on the bounded triples against all triples (the same algorithm on fewer rows).
fn claims(results: &[CaseResult]) -> String {
    let idx = |e: Estimator| ESTIMATORS.iter().position(|&x| x == e).unwrap_or(0);
    let (hl, linear, all, elx, vpx, dltx) = (
        idx(Estimator::Hl),
        idx(Estimator::HlLinear),
        idx(Estimator::HlAll),
        idx(Estimator::El),
        idx(Estimator::Vp),
        idx(Estimator::Dlt),
    );
    let mut s = String::from("\nClaims (median errors, per N):\n");
    for r in results {
        let (mut rot_ok, mut trans_ok, mut trans_n, mut ratio_sum) = (0, 0, 0, 0.0);
        let (mut vs_all_ok, mut vs_all_n, mut ratio_n) = (0, 0, 0);
        for (row, &size) in r.cells.iter().zip(&r.sizes) {
            if size <= ALL_TRIPLES_BOUND_N {
                vs_all_n += 1;
                if row[hl].rotation.median <= row[all].rotation.median {
                    vs_all_ok += 1;
                }
            }
            let best = row[elx].rotation.median.min(row[vpx].rotation.median);
            if row[hl].rotation.median <= best || best.is_nan() {
                rot_ok += 1;
            }
            let best_t = row[elx].translation.median.min(row[vpx].translation.median);
            if row[hl].translation.median.is_finite() {
                trans_n += 1;
                if row[hl].translation.median <= best_t || best_t.is_nan() {
                    trans_ok += 1;
                }
            }
            let ratio = row[linear].rotation.median / row[all].rotation.median;
            if ratio.is_finite() {
                ratio_sum += ratio;
                ratio_n += 1;
            }
        }
        let n = r.cells.len();
        let _ = write!(
            s,
            "  {:<16} HL <= min(EL, VP): rotation {rot_ok}/{n}",
            r.case.name
        );
        if trans_n > 0 {
            let _ = write!(s, ", translation {trans_ok}/{trans_n}");
        }
        let _ = writeln!(
            s,
            "; HL <= HL-all (N <= {ALL_TRIPLES_BOUND_N}) {vs_all_ok}/{vs_all_n}; mean HL-linear / HL-all rotation median {:.3}",
            ratio_sum / ratio_n as f64
        );
    }
    if let Some(g) = results.iter().find(|r| r.case.name == "generic") {
        for (ni, n) in g.sizes.iter().enumerate() {
            if [8, 12, 28].contains(n) {
                let row = &g.cells[ni];
                let _ = writeln!(
                    s,
                    "  generic N = {n:>2}: rotation median HL {} HL-linear {} HL-all {} EL {} VP {} DLT-coplanar {}",
                    fmt(row[hl].rotation.median),
                    fmt(row[linear].rotation.median),
                    fmt(row[all].rotation.median),
                    fmt(row[elx].rotation.median),
                    fmt(row[vpx].rotation.median),
                    fmt(row[dltx].rotation.median)
                );
            }
        }
    }
    s
}

fn csv(results: &[CaseResult]) -> String {
    let mut s = String::from(
        "case,figure,n,estimator,rot_median_deg,rot_mad_deg,rot_max_deg,trans_median_deg,trans_mad_deg,trans_max_deg,samples_ok,failures\n",
    );
    for r in results {
        for (ni, n) in r.sizes.iter().enumerate() {
            for (ei, e) in ESTIMATORS.iter().enumerate() {
                let c = &r.cells[ni][ei];
                let _ = writeln!(
                    s,
                    "{},{},{},{},{},{},{},{},{},{},{},{}",
                    r.case.name,
                    r.case.figure,
                    n,
                    e.label(r.case.planar),
                    c.rotation.median,
                    c.rotation.mean_abs_dev,
                    c.rotation.max,
                    c.translation.median,
                    c.translation.mean_abs_dev,
                    c.translation.max,
                    c.rotation.count,
                    c.failures
                );
            }
        }
    }
    s
}
