//! Not a test of speed (nothing is asserted about time): prints the per-call cost of
//! `Pipeline25d::step` for the report. Run with
//! `cargo test --release -p viservo-control --test laws_step_timing -- --ignored --nocapture`.

use std::time::Instant;

use nalgebra::{Vector2, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use viservo_control::pipeline::{Pipeline25d, PipelineConfig};
use viservo_geometry::homography::Method;
use viservo_geometry::{CameraIntrinsics, Pose};

fn project(pose: &Pose, pts: &[Vector3<f64>]) -> Vec<Vector2<f64>> {
    pts.iter()
        .map(|p| {
            let x = pose.transform_point(p);
            Vector2::new(x.x / x.z, x.y / x.z)
        })
        .collect()
}

#[test]
#[ignore]
fn print_step_cost() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for (method, planar, n) in [
        (Method::Dlt, true, 8),
        (Method::Hl, false, 12),
        (Method::Hl, false, 100),
    ] {
        let pts: Vec<Vector3<f64>> = (0..n)
            .map(|i| {
                let z = if planar || i < 3 {
                    0.0
                } else {
                    rng.gen_range(-0.1..0.1)
                };
                Vector3::new(rng.gen_range(-0.15..0.15), rng.gen_range(-0.15..0.15), z)
            })
            .collect();
        let cdmo = Pose::from_translation_theta_u(&Vector3::new(0.0, 0.0, 0.6), &Vector3::zeros());
        let cmo = Pose::from_translation_theta_u(
            &Vector3::new(0.05, 0.03, 0.75),
            &Vector3::new(0.2, -0.1, 0.5),
        );
        let cfg = PipelineConfig {
            camera: CameraIntrinsics::new(800.0, 800.0, 320.0, 240.0, 0.0).unwrap(),
            reference_points: [0, 1, 2],
            control_point: 0,
            d_hat_star: 0.6,
            gain: 0.5,
            method,
            planar: Some(planar),
            image_noise: None,
            saturation: None,
            normal_prior: None,
        };
        let mut p = Pipeline25d::new(cfg, &project(&cdmo, &pts)).unwrap();
        let cur = project(&cmo, &pts);
        let mut times = Vec::with_capacity(20_000);
        for _ in 0..20_000 {
            let t0 = Instant::now();
            let s = p.step(&cur).unwrap();
            times.push(t0.elapsed().as_nanos() as f64 / 1e3);
            std::hint::black_box(s);
        }
        times.sort_by(|a, b| a.total_cmp(b));
        let q = |f: f64| times[((times.len() - 1) as f64 * f) as usize];
        eprintln!(
            "{method:?} N={n}: median {:.2} us, p99 {:.2} us",
            q(0.5),
            q(0.99)
        );
    }
}
