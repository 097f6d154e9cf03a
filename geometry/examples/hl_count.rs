//! Instruction-count probe for HL (+ decomposition): `valgrind --tool=callgrind` on this
//! binary counts per-call instructions, which (unlike wall-clock time on the shared 2-core
//! machine) are stable to a fraction of a percent. Scenes as `viservo bench geometry`: N points
//! in a 20 cm cube 0.8 m in front of the desired camera, generic displacement, seeded.
//!
//! `cargo build --release --example hl_count -p viservo-geometry`, then
//! `valgrind --tool=callgrind --callgrind-out-file=/tmp/cg.out target/release/examples/hl_count 12 hl 1000`
//! and divide the total (`callgrind_annotate`) by the number of calls (calls x 8 scenes).
//! `what`: `hl`, `hl+decompose`, `hl-linear`, `hl-linear+decompose` (the paper's linear HL),
//! `auto`, `auto+decompose` (`Method::Auto`, what the daemon runs by default: the DLT's
//! planarity test, then HL), `dlt` (the planar DLT alone, `Method::Dlt`).
//! With a further argument `time` it prints the fastest per-call wall-clock time over batches
//! of 800 calls instead; with `noise=P` the images carry Gaussian noise of P pixels (f = 800 px),
//! where HL's refinement runs (on noise-free images it stops at its first check); `told` also
//! gives HL that noise (`HomographyOptions::image_noise`). `planar` puts the points on the plane
//! z = 0.8, `rotation` makes the displacement a pure rotation (both zero parallax: HL answers
//! with its fallback, the all-points DLT or the best rotation). `refs` chooses the reference
//! points once per scene and gives them to every call, as the daemon does once per goal.
//! `prior=X,Y,Z` gives HL that normal prior (`HomographyOptions::normal_prior`): one far from
//! the scenes' reference planes measures step 4 of `hl/refine.rs` (every start and the
//! rotation grid run to the end) wherever the refinement runs, its worst case. The planes are
//! those of three points of the cube, spread across the image, so their normals lean towards
//! the optical axis and `prior=1,0,0` is usually, not always, far from them.

use std::hint::black_box;

use nalgebra::{Matrix3, Vector2, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use viservo_geometry::decompose::decompose;
use viservo_geometry::homography::{self, HomographyOptions, Method};
use viservo_geometry::so3;

// The seeded helpers of the core tests (random_unit).
#[path = "../tests/core_support/mod.rs"]
mod support;
use support::random_unit;

const SCENES: usize = 8;

type Scene = (Vec<Vector2<f64>>, Vec<Vector2<f64>>);

/// What the scenes hold: the generic displacement of a cube target (default), the same with
/// the points on the plane z = 0.8 (`planar`), a pure rotation (`rotation`, t = 0), or the
/// displacement divided by 100 (`near`: 0.5-3 mm, 0.06-0.3 deg, the servo's last cycles).
#[derive(Clone, Copy, PartialEq)]
enum Kind {
    Generic,
    Planar,
    Rotation,
    Near,
}

fn scene(rng: &mut ChaCha8Rng, n: usize, noise: f64, kind: Kind) -> Scene {
    let normal = rand_distr::Normal::new(0.0, noise / 800.0).expect("finite noise");
    let jitter = |v: Vector2<f64>, rng: &mut ChaCha8Rng| {
        if noise > 0.0 {
            v + Vector2::new(rng.sample(normal), rng.sample(normal))
        } else {
            v
        }
    };
    'retry: loop {
        let w = random_unit(rng) * rng.gen_range(0.1..0.5);
        let t = random_unit(rng) * rng.gen_range(0.05..0.3);
        let (w, t) = match kind {
            Kind::Rotation => (w, Vector3::zeros()),
            Kind::Near => (w / 100.0, t / 100.0),
            Kind::Generic | Kind::Planar => (w, t),
        };
        let r: Matrix3<f64> = so3::exp(&w);
        let (mut des, mut cur) = (Vec::new(), Vec::new());
        for _ in 0..n {
            let (x, y, dz) = (
                rng.gen_range(-0.1..0.1),
                rng.gen_range(-0.1..0.1),
                rng.gen_range(-0.1..0.1),
            );
            let z = if kind == Kind::Planar { 0.8 } else { 0.8 + dz };
            let p = Vector3::new(x, y, z);
            let q = r * p + t;
            if q.z < 0.1 {
                continue 'retry;
            }
            des.push(jitter(Vector2::new(p.x / p.z, p.y / p.z), rng));
            cur.push(jitter(Vector2::new(q.x / q.z, q.y / q.z), rng));
        }
        return (des, cur);
    }
}

fn main() {
    let mut args = std::env::args().skip(1);
    let n: usize = args.next().and_then(|a| a.parse().ok()).unwrap_or(12);
    let what = args.next().unwrap_or_else(|| "hl".into());
    let calls: usize = args.next().and_then(|a| a.parse().ok()).unwrap_or(1000);
    let rest: Vec<String> = args.collect();
    let timed = rest.iter().any(|a| a == "time");
    let noise: f64 = rest
        .iter()
        .find_map(|a| a.strip_prefix("noise=")?.parse().ok())
        .unwrap_or(0.0);
    let kind = if rest.iter().any(|a| a == "planar") {
        Kind::Planar
    } else if rest.iter().any(|a| a == "rotation") {
        Kind::Rotation
    } else if rest.iter().any(|a| a == "near") {
        Kind::Near
    } else {
        Kind::Generic
    };
    let mut rng = ChaCha8Rng::seed_from_u64(2026);
    let scenes: Vec<Scene> = (0..SCENES)
        .map(|_| scene(&mut rng, n, noise, kind))
        .collect();
    // `hl-linear...`: the paper's linear HL (what `calibrated: false` runs).
    // `told`: HL is given the noise (as the daemon with `control.image_noise_px`), so the
    // chi-square test of the all-points DLT decides zero parallax.
    let told = rest.iter().any(|a| a == "told") && noise > 0.0;
    let options = HomographyOptions {
        method: if what.starts_with("auto") {
            Method::Auto
        } else if what.starts_with("dlt") {
            Method::Dlt
        } else {
            Method::Hl
        },
        calibrated: !what.starts_with("hl-linear"),
        image_noise: told.then_some(noise / 800.0),
        normal_prior: rest.iter().find_map(|a| a.strip_prefix("prior=")).map(|p| {
            let v: Vec<f64> = p
                .split(',')
                .map(|x| x.parse().expect("prior=X,Y,Z"))
                .collect();
            assert_eq!(v.len(), 3, "prior=X,Y,Z");
            Vector3::new(v[0], v[1], v[2])
        }),
        ..Default::default()
    };
    // `refs`: the reference points are chosen once per scene, before the calls, as the daemon
    // chooses them once per goal (`daemon/src/task.rs`), and passed to every call.
    let given_refs = rest.iter().any(|a| a == "refs");
    let per_scene: Vec<HomographyOptions> = scenes
        .iter()
        .map(|(d, _)| HomographyOptions {
            reference_points: given_refs
                .then(|| homography::hl::choose_reference_points(d).expect("a triangle")),
            ..options
        })
        .collect();
    let mut checksum = 0.0;
    let mut run = |calls: usize| {
        for _ in 0..calls {
            for ((d, c), options) in scenes.iter().zip(&per_scene) {
                let e = homography::estimate(black_box(d), black_box(c), options).unwrap();
                checksum += e.h[(0, 0)];
                if what.ends_with("+decompose") {
                    let r = e.reference_points.unwrap_or([0, 1, 2]);
                    let dec = decompose(&e.h, &r.map(|i| d[i]), &r.map(|i| c[i]), None).unwrap();
                    checksum += dec.det_h;
                }
            }
        }
    };
    if timed {
        // Wall-clock on a shared machine: the fastest of many short batches, which a
        // preemption rarely spoils entirely (a median would mix in the other load).
        let batch = 100;
        let mut best = f64::INFINITY;
        for _ in 0..calls.div_ceil(batch) {
            let start = std::time::Instant::now();
            run(batch);
            let per_call = start.elapsed().as_secs_f64() / (batch * SCENES) as f64;
            best = best.min(per_call);
        }
        println!(
            "{what} N = {n}: fastest batch {:.3} us per call",
            best * 1e6
        );
    } else {
        run(calls);
    }
    println!("{checksum}");
}
