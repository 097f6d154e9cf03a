//! Noise-free synthetic scenes: every estimator whose model fits the data recovers the
//! homography of the reference plane, and through the decomposition R to 1e-6 deg and t/d*
//! to 1e-8; estimators whose model does not fit (VP, EL on planar targets or pure rotations)
//! say so with a typed error.

mod estimators_support;

use estimators_support::{
    homography_distance, random_rotation, random_translation, scene, Scene, Shape,
};
use nalgebra::{Matrix3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use viservo_geometry::decompose::decompose;
use viservo_geometry::homography::{el, hl, vp, HomographyEstimate, Method};
use viservo_geometry::{so3, GeometryError, Result};

type Estimator = fn(
    &[nalgebra::Vector2<f64>],
    &[nalgebra::Vector2<f64>],
    Option<[usize; 3]>,
) -> Result<HomographyEstimate>;

const ESTIMATORS: [(&str, Estimator); 4] = [
    ("hl", hl::estimate),
    ("hl-all", hl::estimate_all_triples),
    ("vp", vp::estimate),
    ("el", el::estimate),
];

/// Checks an estimate against the scene: H to 1e-9, and the decomposition closest to the
/// true normal gives R to 1e-6 deg and t/d* to 1e-8.
fn check(name: &str, est: &HomographyEstimate, s: &Scene, refs: [usize; 3]) {
    let h_true = s.homography(refs);
    let err = homography_distance(&est.h, &h_true);
    assert!(err < 1e-9, "{name}: H error {err:e}");
    let (n, d) = s.reference_plane(refs);
    let dec = decompose(&est.h, &s.desired, &s.current, Some(&n)).expect("decomposition");
    let pose = dec.chosen_pose().expect("a chosen candidate");
    let r_err = so3::distance(&pose.rotation, &s.rotation).to_degrees();
    assert!(r_err < 1e-6, "{name}: R error {r_err:e} deg");
    let t_err = (pose.t_over_d - s.translation / d).norm();
    assert!(t_err < 1e-8, "{name}: t/d error {t_err:e}");
}

fn run_generic(seed: u64, sizes: &[usize], rot: f64, trans: f64, trials: usize) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    for trial in 0..trials {
        let n = sizes[trial % sizes.len()];
        let r = random_rotation(&mut rng, rot);
        let t = random_translation(&mut rng, trans);
        let s = scene(&mut rng, n, Shape::Volume, r, t);
        for (name, f) in ESTIMATORS {
            if name == "hl-all" && n > 30 {
                continue;
            }
            let est = f(&s.desired, &s.current, Some([0, 1, 2]))
                .unwrap_or_else(|e| panic!("{name} trial {trial} n {n}: {e}"));
            assert_eq!(est.reference_points, Some([0, 1, 2]));
            assert!(est.epipole.is_some(), "{name}: epipole determined");
            check(&format!("{name} trial {trial} n {n}"), &est, &s, [0, 1, 2]);
        }
    }
}

#[test]
fn every_estimator_exact_on_generic_non_planar_scenes() {
    run_generic(1, &[8, 9, 12, 20, 28, 50, 100, 256], 0.8, 0.3, 80);
}

#[test]
fn every_estimator_exact_for_sub_millimetre_translation() {
    // |t| = 0.7 mm with a 0.1 deg rotation: where a servo loop spends its last cycles.
    run_generic(2, &[8, 12, 28, 100], 0.002, 7e-4, 40);
}

#[test]
fn epipole_is_the_translation_direction() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for _ in 0..20 {
        let (r, t) = (
            random_rotation(&mut rng, 0.5),
            random_translation(&mut rng, 0.2),
        );
        let s = scene(&mut rng, 15, Shape::Volume, r, t);
        let t = s.translation.normalize();
        for (name, f) in ESTIMATORS {
            let e = f(&s.desired, &s.current, Some([0, 1, 2]))
                .unwrap()
                .epipole
                .unwrap();
            let err = (e - t).norm().min((e + t).norm());
            assert!(err < 1e-8, "{name}: epipole error {err:e}");
        }
    }
}

#[test]
fn hl_exact_for_pure_rotation_and_identity() {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    for trial in 0..40 {
        let n = [8, 12, 30, 100][trial % 4];
        let r = if trial % 5 == 0 {
            Matrix3::identity()
        } else {
            random_rotation(&mut rng, 0.8)
        };
        let s = scene(&mut rng, n, Shape::Volume, r, Vector3::zeros());
        for (name, f) in [ESTIMATORS[0], ESTIMATORS[1]] {
            if name == "hl-all" && n > 30 {
                continue; // O(N^3): exercised at small N only
            }
            let est = f(&s.desired, &s.current, Some([0, 1, 2])).unwrap();
            assert_eq!(est.method, Method::Hl);
            assert!(
                est.epipole.is_none(),
                "{name}: no epipole for a pure rotation"
            );
            let err = homography_distance(&est.h, &r);
            assert!(err < 1e-9, "{name} trial {trial}: H error {err:e}");
            let dec = decompose(&est.h, &s.desired, &s.current, None).unwrap();
            assert!(dec.pure_rotation);
            let rot = dec.candidates[0].rotation;
            assert!(so3::distance(&rot, &r).to_degrees() < 1e-6);
        }
    }
}

#[test]
fn hl_exact_on_planar_targets() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for trial in 0..40 {
        let n = [8, 10, 25, 100][trial % 4];
        let r = random_rotation(&mut rng, 0.8);
        let t = random_translation(&mut rng, 0.3);
        let s = scene(&mut rng, n, Shape::Planar, r, t);
        for (name, f) in [ESTIMATORS[0], ESTIMATORS[1]] {
            if name == "hl-all" && n > 30 {
                continue;
            }
            let est = f(&s.desired, &s.current, None).unwrap();
            let refs = est.reference_points.unwrap();
            assert!(
                est.epipole.is_none(),
                "{name}: the epipole of a planar target is undetermined"
            );
            check(&format!("{name} planar trial {trial}"), &est, &s, refs);
        }
    }
}

#[test]
fn automatic_reference_points_are_the_largest_triangle() {
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    for _ in 0..20 {
        let (r, t) = (
            random_rotation(&mut rng, 0.5),
            random_translation(&mut rng, 0.2),
        );
        let s = scene(&mut rng, 20, Shape::Volume, r, t);
        let refs = hl::choose_reference_points(&s.desired).unwrap();
        for (name, f) in ESTIMATORS {
            let est = f(&s.desired, &s.current, None).unwrap();
            assert_eq!(est.reference_points, Some(refs), "{name}");
            check(name, &est, &s, refs);
        }
    }
}

#[test]
fn vp_and_el_report_their_degenerate_cases() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for trial in 0..20 {
        let r = random_rotation(&mut rng, 0.5);
        let planar = trial % 2 == 0;
        let (shape, t) = if planar {
            (Shape::Planar, random_translation(&mut rng, 0.2))
        } else {
            (Shape::Volume, Vector3::zeros())
        };
        let s = scene(&mut rng, 16, shape, r, t);
        for (name, f) in [ESTIMATORS[2], ESTIMATORS[3]] {
            match f(&s.desired, &s.current, Some([0, 1, 2])) {
                Err(GeometryError::Degenerate { .. }) => {}
                other => panic!("{name} planar={planar}: expected Degenerate, got {other:?}"),
            }
        }
    }
}

#[test]
fn el_motion_is_exact() {
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    for _ in 0..30 {
        let (r, t) = (
            random_rotation(&mut rng, 1.0),
            random_translation(&mut rng, 0.3),
        );
        let s = scene(&mut rng, 12, Shape::Volume, r, t);
        let m = el::estimate_motion(&s.desired, &s.current).unwrap();
        assert!(so3::distance(&m.rotation, &s.rotation).to_degrees() < 1e-6);
        assert!((m.translation - s.translation.normalize()).norm() < 1e-8);
        assert_eq!(m.in_front, 12);
    }
}
