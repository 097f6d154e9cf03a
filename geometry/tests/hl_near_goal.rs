//! Malis HL (Sec. 2.2.5) in the last cycles of a servo on a non-planar target: displacements
//! whose parallax (~1e-7 in normalised units) is below what the concurrency system of eq. 30
//! resolves in double precision. There HL's epipolar residual is rounding noise, sometimes
//! far below the zero-parallax fit's by chance, and an F-test on it flips between HL and the
//! one-homography fallback from one cycle to the next (their H differ by ~1e-5): the 2.5D loop
//! of `law25d_generic_image` then spiked from 1.3e-7 to 3.5e-6 in its error.

use nalgebra::{Matrix3, Vector2, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use viservo_geometry::homography::hl;
use viservo_geometry::so3;

/// Distance between two homographies up to scale and sign.
fn distance(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    let (a, b) = (a / a.norm(), b / b.norm());
    (a - b).norm().min((a + b).norm())
}

/// Nine points ~1 m in front of the desired camera: the first three (the reference points)
/// on the plane z = 1, the others up to 25 cm off it (a 30 cm target, as in the scenario).
fn target(rng: &mut ChaCha8Rng) -> Vec<Vector3<f64>> {
    (0..9)
        .map(|i| {
            if i < 3 {
                let a = i as f64 * 2.0944 + rng.gen_range(-0.3..0.3);
                Vector3::new(0.15 * a.cos(), 0.15 * a.sin(), 1.0)
            } else {
                let z = 1.0 + rng.gen_range(-0.25..0.25);
                Vector3::new(rng.gen_range(-0.15..0.15), rng.gen_range(-0.15..0.15), z)
            }
        })
        .collect()
}

#[test]
fn hl_is_continuous_along_a_converging_near_identity_sequence() {
    let project = |p: &Vector3<f64>| Vector2::new(p.x / p.z, p.y / p.z);
    for seed in 0..20u64 {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let points = target(&mut rng);
        let des: Vec<Vector2<f64>> = points.iter().map(project).collect();
        let axis = Vector3::new(0.3, -0.5, 0.8).normalize();
        let dir = Vector3::new(0.6, 0.2, -0.77).normalize();
        // A servo's last cycles: the displacement shrinks by 1% per cycle, |t| 4 -> 1.5 um.
        let mut previous: Option<Matrix3<f64>> = None;
        for k in 0..100 {
            let s = 0.99f64.powi(k);
            let r = so3::exp(&(axis * 2e-6 * s));
            let t = dir * 4e-6 * s;
            let cur: Vec<Vector2<f64>> = points.iter().map(|p| project(&(r * p + t))).collect();
            let est = hl::estimate(&des, &cur, Some([0, 1, 2])).unwrap();
            // The reference plane is z = 1: H = R + t n^T / d with n = e_z, d = 1.
            let truth = r + t * Vector3::z().transpose();
            let error = distance(&est.h, &truth);
            assert!(
                error < 5.0 * t.norm(),
                "seed {seed}, cycle {k}: H error {error:e} at |t| = {:e}",
                t.norm()
            );
            // Consecutive data differ by 1% of |t|: so must the estimates (no estimator flip).
            if let Some(p) = previous {
                let step = distance(&est.h, &p);
                assert!(
                    step < 0.2 * t.norm(),
                    "seed {seed}, cycle {k}: H jumped by {step:e} at |t| = {:e}",
                    t.norm()
                );
            }
            previous = Some(est.h);
        }
    }
}
