//! Bad input to the HL, VP and EL estimators gives a typed error, never a panic or a NaN.

mod estimators_support;

use estimators_support::{random_rotation, scene, Shape};
use nalgebra::{Vector2, Vector3};
use proptest::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use viservo_geometry::homography::{el, hl, vp, HomographyEstimate};
use viservo_geometry::{GeometryError, Result, MAX_POINTS};

type Estimator =
    fn(&[Vector2<f64>], &[Vector2<f64>], Option<[usize; 3]>) -> Result<HomographyEstimate>;

const ESTIMATORS: [(&str, Estimator); 4] = [
    ("hl", hl::estimate),
    ("hl-all", hl::estimate_all_triples),
    ("vp", vp::estimate),
    ("el", el::estimate),
];

fn good_scene(n: usize) -> (Vec<Vector2<f64>>, Vec<Vector2<f64>>) {
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    let r = random_rotation(&mut rng, 0.3);
    let s = scene(
        &mut rng,
        n,
        Shape::Volume,
        r,
        Vector3::new(0.1, -0.05, 0.08),
    );
    (s.desired, s.current)
}

#[test]
fn non_finite_input_is_rejected() {
    let (d, c) = good_scene(12);
    for (name, f) in ESTIMATORS {
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let mut d2 = d.clone();
            d2[5].y = bad;
            assert_eq!(
                f(&d2, &c, None),
                Err(GeometryError::NotFinite { index: 5 }),
                "{name}"
            );
            let mut c2 = c.clone();
            c2[7].x = bad;
            assert_eq!(
                f(&d, &c2, Some([0, 1, 2])),
                Err(GeometryError::NotFinite { index: 7 }),
                "{name}"
            );
        }
    }
}

#[test]
fn too_few_too_many_and_mismatched() {
    let (d, c) = good_scene(12);
    for (name, f) in ESTIMATORS {
        assert_eq!(
            f(&d[..7], &c[..7], None),
            Err(GeometryError::TooFewPoints { needed: 8, got: 7 }),
            "{name}"
        );
        assert_eq!(
            f(&d, &c[..11], None),
            Err(GeometryError::LengthMismatch {
                desired: 12,
                current: 11
            }),
            "{name}"
        );
        assert_eq!(
            f(&[], &[], None),
            Err(GeometryError::TooFewPoints { needed: 8, got: 0 }),
            "{name}"
        );
    }
    let (d, c) = good_scene(MAX_POINTS + 1);
    for (name, f) in ESTIMATORS {
        assert_eq!(
            f(&d, &c, None),
            Err(GeometryError::TooManyPoints {
                max: MAX_POINTS,
                got: MAX_POINTS + 1
            }),
            "{name}"
        );
    }
}

#[test]
fn duplicate_points_are_rejected() {
    let (mut d, c) = good_scene(12);
    d[9] = d[4];
    for (name, f) in ESTIMATORS {
        assert_eq!(
            f(&d, &c, None),
            Err(GeometryError::DuplicatePoints {
                first: 4,
                second: 9
            }),
            "{name}"
        );
    }
}

#[test]
fn invalid_reference_points_are_rejected() {
    let (mut d, mut c) = good_scene(12);
    for (name, f) in ESTIMATORS {
        for refs in [[0, 1, 12], [3, 3, 4], [0, 1, 99]] {
            assert!(
                matches!(
                    f(&d, &c, Some(refs)),
                    Err(GeometryError::InvalidReferencePoints { .. })
                ),
                "{name} {refs:?}"
            );
        }
    }
    // Make points 0, 1, 2 collinear in the desired image, then in the current one.
    d[2] = d[0] + (d[1] - d[0]) * 0.37;
    for (name, f) in ESTIMATORS {
        assert!(
            matches!(
                f(&d, &c, Some([0, 1, 2])),
                Err(GeometryError::InvalidReferencePoints { .. })
            ),
            "{name}"
        );
    }
    let (d, _) = good_scene(12);
    c[2] = c[0] + (c[1] - c[0]) * 0.61;
    for (name, f) in ESTIMATORS {
        assert!(
            matches!(
                f(&d, &c, Some([0, 1, 2])),
                Err(GeometryError::InvalidReferencePoints { .. })
            ),
            "{name}"
        );
    }
}

#[test]
fn all_points_collinear_is_an_error() {
    let d: Vec<Vector2<f64>> = (0..12)
        .map(|i| Vector2::new(0.01 * i as f64, 0.02 * i as f64 - 0.1))
        .collect();
    let c: Vec<Vector2<f64>> = d
        .iter()
        .map(|p| Vector2::new(p.x + 0.01, p.y * 1.1))
        .collect();
    for (name, f) in ESTIMATORS {
        assert!(
            matches!(
                f(&d, &c, None),
                Err(GeometryError::InvalidReferencePoints { .. })
            ),
            "{name}"
        );
    }
    assert!(matches!(
        hl::choose_reference_points(&d),
        Err(GeometryError::InvalidReferencePoints { .. })
    ));
}

fn check_output(name: &str, r: &Result<HomographyEstimate>) {
    if let Ok(est) = r {
        assert!(
            est.h.iter().all(|v| v.is_finite()),
            "{name}: non-finite H {:?}",
            est.h
        );
        // Normalised so that det > 0; allow rounding on nearly singular answers to garbage.
        let det = est.h.determinant();
        assert!(det > -1e-9 * est.h.norm().powi(3), "{name}: det H = {det}");
        if let Some(e) = est.epipole {
            assert!(
                e.iter().all(|v| v.is_finite()),
                "{name}: non-finite epipole"
            );
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    /// Random garbage (any finite or non-finite values, any lengths): never a panic, and
    /// any Ok result is finite.
    #[test]
    fn garbage_never_panics(
        d in prop::collection::vec((prop::num::f64::ANY, prop::num::f64::ANY), 0..40),
        c in prop::collection::vec((prop::num::f64::ANY, prop::num::f64::ANY), 0..40),
        refs in prop::option::of((0usize..45, 0usize..45, 0usize..45)),
    ) {
        let d: Vec<Vector2<f64>> = d.into_iter().map(|(x, y)| Vector2::new(x, y)).collect();
        let c: Vec<Vector2<f64>> = c.into_iter().map(|(x, y)| Vector2::new(x, y)).collect();
        let refs = refs.map(|(a, b, c)| [a, b, c]);
        for (name, f) in ESTIMATORS {
            check_output(name, &f(&d, &c, refs));
        }
        let _ = hl::choose_reference_points(&d);
    }

    /// Finite random point clouds of plausible size (no geometric model at all).
    #[test]
    fn random_clouds_give_finite_results_or_errors(
        pts in prop::collection::vec((-2.0f64..2.0, -2.0f64..2.0, -2.0f64..2.0, -2.0f64..2.0), 8..36),
    ) {
        let d: Vec<Vector2<f64>> = pts.iter().map(|p| Vector2::new(p.0, p.1)).collect();
        let c: Vec<Vector2<f64>> = pts.iter().map(|p| Vector2::new(p.2, p.3)).collect();
        for (name, f) in ESTIMATORS {
            check_output(name, &f(&d, &c, None));
        }
    }

    /// Tiny and huge coordinate scales.
    #[test]
    fn extreme_scales_do_not_panic(
        pts in prop::collection::vec((-1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0), 8..20),
        exp in -150i32..150,
    ) {
        let s = 10f64.powi(exp);
        let d: Vec<Vector2<f64>> = pts.iter().map(|p| Vector2::new(p.0 * s, p.1 * s)).collect();
        let c: Vec<Vector2<f64>> = pts.iter().map(|p| Vector2::new(p.2 * s, p.3 * s)).collect();
        for (name, f) in ESTIMATORS {
            check_output(name, &f(&d, &c, None));
        }
    }
}
