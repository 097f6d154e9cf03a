//! HL's zero-parallax model choice under noise (hl/rotation.rs): a noisy pure rotation gives
//! an exactly orthogonal H (the rotation model, Torr's GRIC) as accurate as EL or better,
//! while a planar target seen after a real translation keeps its general homography.

#[path = "estimators_support/mod.rs"]
mod estimators_support;

use estimators_support::{random_rotation, scene, Shape};
use nalgebra::{Matrix3, Vector2, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use viservo_geometry::homography::{el, hl};
use viservo_geometry::so3;

/// 1 px at f = 800 px, in normalised coordinates.
const SIGMA: f64 = 1.0 / 800.0;

fn noisy(rng: &mut ChaCha8Rng, p: &[Vector2<f64>]) -> Vec<Vector2<f64>> {
    let normal = Normal::new(0.0, SIGMA).unwrap();
    p.iter()
        .map(|v| v + Vector2::new(normal.sample(rng), normal.sample(rng)))
        .collect()
}

fn orthogonality_error(h: &Matrix3<f64>) -> f64 {
    (h.transpose() * h - Matrix3::identity()).norm()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

#[test]
fn noisy_pure_rotation_gives_a_rotation_at_least_as_accurate_as_el() {
    for (seed, n) in [(3u64, 12usize), (4, 20)] {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (mut hl_err, mut el_err, mut orthogonal) = (Vec::new(), Vec::new(), 0);
        for _ in 0..40 {
            let rotation = random_rotation(&mut rng, 0.2);
            let s = scene(&mut rng, n, Shape::Volume, rotation, Vector3::zeros());
            let (des, cur) = (noisy(&mut rng, &s.desired), noisy(&mut rng, &s.current));
            let h = hl::estimate(&des, &cur, Some([0, 1, 2])).unwrap().h;
            if orthogonality_error(&h) < 1e-9 {
                orthogonal += 1;
            }
            hl_err.push(so3::distance(&rotation, &h).to_degrees());
            let m = el::estimate_motion(&des, &cur).unwrap();
            el_err.push(so3::distance(&rotation, &m.rotation).to_degrees());
        }
        let (hl_med, el_med) = (median(hl_err), median(el_err));
        assert!(orthogonal >= 32, "N = {n}: {orthogonal}/40 orthogonal");
        assert!(
            hl_med <= el_med,
            "N = {n}: HL {hl_med} deg vs EL {el_med} deg"
        );
    }
}

#[test]
fn noisy_planar_target_after_translation_keeps_a_general_homography() {
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    for _ in 0..30 {
        let rotation = random_rotation(&mut rng, 0.3);
        let t = Vector3::new(0.15, -0.1, 0.1);
        let s = scene(&mut rng, 12, Shape::Planar, rotation, t);
        let (des, cur) = (noisy(&mut rng, &s.desired), noisy(&mut rng, &s.current));
        let h = hl::estimate(&des, &cur, Some([0, 1, 2])).unwrap().h;
        assert!(
            orthogonality_error(&h) > 1e-3,
            "planar target taken for a rotation"
        );
    }
}
