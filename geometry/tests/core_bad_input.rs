//! Bad input gets a typed error, never a panic or a NaN: NaN/inf, too few points, duplicates,
//! mismatched lengths, more than MAX_POINTS, points (nearly) at infinity, collinear points;
//! and random garbage through every entry point.

mod core_support;

use core_support::*;
use nalgebra::{Matrix3, Vector2, Vector3};
use proptest::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use viservo_geometry::decompose::{decompose, depth_ratio};
use viservo_geometry::homography::{self, dlt, HomographyOptions, Method, MAX_COORDINATE};
use viservo_geometry::{GeometryError, MAX_POINTS};

fn scene(n: usize) -> PlanarScene {
    let mut rng = ChaCha8Rng::seed_from_u64(99);
    planar_scene(&mut rng, n, 0.5, 0.3)
}

fn all_estimates(
    d: &[Vector2<f64>],
    c: &[Vector2<f64>],
) -> Vec<Result<homography::HomographyEstimate, GeometryError>> {
    Method::ALL
        .iter()
        .map(|&method| {
            homography::estimate(
                d,
                c,
                &HomographyOptions {
                    method,
                    ..Default::default()
                },
            )
        })
        .collect()
}

/// Errors that mean "this method is not available", not "your input is bad".
fn not_built(e: &GeometryError) -> bool {
    matches!(e, GeometryError::ModelMismatch { reason } if reason.contains("not built"))
}

#[test]
fn non_finite_coordinates_are_reported_with_their_index() {
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let s = scene(10);
        let mut d = s.desired.clone();
        d[6].y = bad;
        assert_eq!(
            dlt::estimate(&d, &s.current).unwrap_err(),
            GeometryError::NotFinite { index: 6 }
        );
        let mut c = s.current.clone();
        c[3].x = bad;
        assert_eq!(
            dlt::estimate(&s.desired, &c).unwrap_err(),
            GeometryError::NotFinite { index: 3 }
        );
        assert_eq!(
            decompose(&s.homography(), &s.desired, &c, None).unwrap_err(),
            GeometryError::NotFinite { index: 3 }
        );
        for r in all_estimates(&d, &s.current) {
            let e = r.unwrap_err();
            assert!(
                matches!(e, GeometryError::NotFinite { .. }) || not_built(&e),
                "{e:?}"
            );
        }
        let mut h = s.homography();
        h[(1, 2)] = bad;
        assert!(matches!(
            decompose(&h, &s.desired, &s.current, None),
            Err(GeometryError::NotFinite { .. })
        ));
        assert!(homography::normalize_euclidean(&h).is_err());
        let prior = Vector3::new(0.0, bad, 1.0);
        assert!(matches!(
            decompose(&s.homography(), &s.desired, &s.current, Some(&prior)),
            Err(GeometryError::InvalidNormalPrior { .. })
        ));
    }
}

#[test]
fn counts_and_lengths_are_checked() {
    let s = scene(MAX_POINTS + 1);
    assert_eq!(
        dlt::estimate(&s.desired[..3], &s.current[..3]).unwrap_err(),
        GeometryError::TooFewPoints { needed: 4, got: 3 }
    );
    assert_eq!(
        dlt::estimate(&[], &[]).unwrap_err(),
        GeometryError::TooFewPoints { needed: 4, got: 0 }
    );
    assert_eq!(
        dlt::estimate(&s.desired[..10], &s.current[..9]).unwrap_err(),
        GeometryError::LengthMismatch {
            desired: 10,
            current: 9
        }
    );
    assert_eq!(
        dlt::estimate(&s.desired, &s.current).unwrap_err(),
        GeometryError::TooManyPoints {
            max: MAX_POINTS,
            got: MAX_POINTS + 1
        }
    );
    assert!(dlt::estimate(&s.desired[..MAX_POINTS], &s.current[..MAX_POINTS]).is_ok());
    let h = s.homography();
    assert!(matches!(
        decompose(&h, &s.desired, &s.current, None),
        Err(GeometryError::TooManyPoints { .. })
    ));
    assert!(matches!(
        decompose(&h, &s.desired[..3], &s.current[..4], None),
        Err(GeometryError::LengthMismatch { .. })
    ));
    assert!(matches!(
        decompose(&h, &[], &[], None),
        Err(GeometryError::TooFewPoints { .. })
    ));
    for r in all_estimates(&s.desired[..3], &s.current[..3]) {
        let e = r.unwrap_err();
        assert!(
            matches!(e, GeometryError::TooFewPoints { .. }) || not_built(&e),
            "{e:?}"
        );
    }
    for r in all_estimates(&s.desired, &s.current) {
        let e = r.unwrap_err();
        assert!(
            matches!(e, GeometryError::TooManyPoints { .. }) || not_built(&e),
            "{e:?}"
        );
    }
}

#[test]
fn duplicates_and_collinear_points_are_rejected() {
    let s = scene(8);
    let mut d = s.desired.clone();
    d[5] = d[2];
    assert_eq!(
        dlt::estimate(&d, &s.current).unwrap_err(),
        GeometryError::DuplicatePoints {
            first: 2,
            second: 5
        }
    );
    let mut c = s.current.clone();
    c[7] = c[0];
    assert_eq!(
        dlt::estimate(&s.desired, &c).unwrap_err(),
        GeometryError::DuplicatePoints {
            first: 0,
            second: 7
        }
    );
    // All points on a line (in both images, as a plane seen edge-on would give).
    let line: Vec<Vector2<f64>> = (0..8)
        .map(|i| Vector2::new(0.1 * i as f64, 0.05 + 0.02 * i as f64))
        .collect();
    let line_c: Vec<Vector2<f64>> = line
        .iter()
        .map(|p| Vector2::new(p.x * 1.1 + 0.01, p.y * 0.9))
        .collect();
    assert!(matches!(
        dlt::estimate(&line, &line_c),
        Err(GeometryError::Degenerate { .. })
    ));
    // Three of four collinear: the four points do not determine H.
    let d4 = [
        Vector2::new(0.0, 0.0),
        Vector2::new(0.1, 0.1),
        Vector2::new(0.2, 0.2),
        Vector2::new(0.3, -0.1),
    ];
    let c4 = [
        Vector2::new(0.01, 0.0),
        Vector2::new(0.11, 0.12),
        Vector2::new(0.2, 0.25),
        Vector2::new(0.3, -0.1),
    ];
    assert!(matches!(
        dlt::estimate(&d4, &c4),
        Err(GeometryError::Degenerate { .. })
    ));
}

#[test]
fn points_near_infinity_and_behind_the_cameras_are_typed_errors() {
    let s = scene(12);
    // A point at 1e200 or just beyond MAX_COORDINATE (a direction, practically at
    // infinity), in either image: every estimator names it, none answers.
    for far in [1e200, MAX_COORDINATE * (1.0 + 1e-15), f64::MAX] {
        let mut d = s.desired.clone();
        d[4] = Vector2::new(far, -1.0);
        let mut c = s.current.clone();
        c[7] = Vector2::new(0.5, -far);
        for (d, c, index) in [(&d, &s.current, 4), (&s.desired, &c, 7)] {
            for (method, r) in Method::ALL.iter().zip(all_estimates(d, c)) {
                assert_eq!(
                    r.unwrap_err(),
                    GeometryError::PointAtInfinity { index },
                    "{method:?} at {far:e}"
                );
            }
        }
    }
    // At the bound itself the point is accepted (whatever the estimators then make of it).
    let mut d = s.desired.clone();
    d[4] = Vector2::new(MAX_COORDINATE, -MAX_COORDINATE);
    assert_eq!(
        homography::validate_correspondences(&d, &s.current, 4),
        Ok(())
    );
    for r in all_estimates(&d, &s.current) {
        assert!(finite_or_error(&r, |e| e.h.iter().all(|v| v.is_finite())));
    }
    // A homography that sends a desired point to infinity (plane through the current centre
    // is singular; a point on the vanishing line maps to z = 0).
    let h = s.homography();
    let z_row = h.row(2);
    let on_vanishing_line = Vector2::new(-(z_row[2]) / z_row[0], 0.0);
    let q = h * Vector3::new(on_vanishing_line.x, on_vanishing_line.y, 1.0);
    assert!(q.z.abs() < 1e-12);
    assert!(depth_ratio(&h, &on_vanishing_line, &Vector2::new(0.0, 0.0)).is_err());
    // Points behind the cameras for every candidate.
    let flipped: Vec<Vector2<f64>> = s.current.iter().map(|p| -p * 50.0).collect();
    let r = decompose(&h, &s.desired, &flipped, None);
    assert!(
        matches!(r, Err(GeometryError::NoValidDecomposition))
            || r.is_ok_and(|d| d.visible_count() > 0)
    );
    assert!(matches!(
        decompose(&Matrix3::zeros(), &s.desired, &s.current, None),
        Err(GeometryError::Degenerate { .. })
    ));
    assert!(matches!(
        decompose(&h, &s.desired, &s.current, Some(&Vector3::zeros())),
        Err(GeometryError::InvalidNormalPrior { .. })
    ));
}

fn finite_or_error<T>(r: &Result<T, GeometryError>, ok: impl Fn(&T) -> bool) -> bool {
    match r {
        Ok(v) => ok(v),
        Err(_) => true,
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]
    #[test]
    fn garbage_never_panics(
        pts in proptest::collection::vec(
            (prop_oneof![-1e3f64..1e3, Just(f64::NAN), Just(0.0), -1e-12f64..1e-12, Just(1e300)],
             -2.0f64..2.0, -2.0f64..2.0, -2.0f64..2.0), 0..40),
        h in proptest::array::uniform9(prop_oneof![-10.0f64..10.0, Just(0.0), Just(f64::INFINITY)]),
        extra in 0usize..3,
    ) {
        let d: Vec<Vector2<f64>> = pts.iter().map(|p| Vector2::new(p.0, p.1)).collect();
        let mut c: Vec<Vector2<f64>> = pts.iter().map(|p| Vector2::new(p.2, p.3)).collect();
        c.extend((0..extra).map(|i| Vector2::new(i as f64, 0.5)));
        let c = &c[..d.len().min(c.len()) + if extra == 2 { 1.min(extra) } else { 0 }];
        for r in all_estimates(&d, c) {
            prop_assert!(finite_or_error(&r, |e| e.h.iter().all(|v| v.is_finite())));
        }
        let hm = Matrix3::from_row_slice(&h);
        let r = decompose(&hm, &d, c, Some(&Vector3::new(0.0, 0.0, 1.0)));
        prop_assert!(finite_or_error(&r, |dec| dec.candidates.iter().all(|p| p.rotation.iter().chain(p.t_over_d.iter()).chain(p.normal.iter()).all(|v| v.is_finite()))));
        let _ = homography::normalize_euclidean(&hm);
    }
}

/// The duplicate verdict by the definition: the lexicographically first pair (i, j) closer
/// than 1e-12 in either image, tested over all pairs.
fn all_pairs_verdict(d: &[Vector2<f64>], c: &[Vector2<f64>]) -> Result<(), GeometryError> {
    for i in 0..d.len() {
        for j in (i + 1)..d.len() {
            if (d[i] - d[j]).norm_squared() < 1e-24 || (c[i] - c[j]).norm_squared() < 1e-24 {
                return Err(GeometryError::DuplicatePoints {
                    first: i,
                    second: j,
                });
            }
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]
    /// The hash-grid duplicate search (N > 8) reports exactly the pair the all-pairs
    /// definition does: the lexicographically first (i, j) coinciding in either image.
    #[test]
    fn duplicate_detection_matches_the_all_pairs_definition(
        seed in 0u64..u64::MAX, n in 2usize..120, dups in proptest::collection::vec((0usize..120, 0usize..120, proptest::bool::ANY), 0..4),
    ) {
        use rand::Rng;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut d: Vec<Vector2<f64>> = (0..n).map(|_| Vector2::new(rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0))).collect();
        let mut c: Vec<Vector2<f64>> = (0..n).map(|_| Vector2::new(rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0))).collect();
        for (a, b, in_desired) in dups {
            let (a, b) = (a % n, b % n);
            if a != b {
                // Same x, nearly the same y (below tolerance) or the exact point.
                let target = if in_desired { &mut d } else { &mut c };
                target[b] = target[a] + Vector2::new(0.0, 1e-13 * rng.gen_range(0.0..1.0));
            }
        }
        prop_assert_eq!(homography::validate_correspondences(&d, &c, 1), all_pairs_verdict(&d, &c));
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]
    /// Pairs closer than the tolerance in any direction, anywhere (straddling multiples of
    /// 1e-6 and 1e-3, on a grid of equal coordinates, at magnitudes up to MAX_COORDINATE and,
    /// beyond it, refused as points at infinity), are found
    /// exactly as the all-pairs definition finds them, and pairs just beyond it are not.
    #[test]
    fn duplicates_are_found_wherever_the_points_lie(
        seed in 0u64..u64::MAX, n in 9usize..200, scale_exp in -3i32..9, grid in proptest::bool::ANY,
        pairs in proptest::collection::vec((0usize..200, 0usize..200, 0.0f64..std::f64::consts::TAU, 0.0f64..2.0), 0..4),
    ) {
        use rand::Rng;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let scale = 10f64.powi(scale_exp);
        let side = (n as f64).sqrt().ceil() as usize;
        let mut d: Vec<Vector2<f64>> = (0..n)
            .map(|i| {
                if grid {
                    Vector2::new((i % side) as f64, (i / side) as f64) * 1e-3
                } else {
                    // Near multiples of 1e-6: where the cells of a grid search would split.
                    let k = rng.gen_range(-1_000_000i64..1_000_000) as f64 * 1e-6;
                    Vector2::new(k, rng.gen_range(-1.0..1.0)) * scale
                }
            })
            .collect();
        let c: Vec<Vector2<f64>> = (0..n).map(|_| Vector2::new(rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0))).collect();
        for (a, b, angle, r) in pairs {
            let (a, b) = (a % n, b % n);
            if a != b {
                // Up to twice the tolerance away: about half of these are duplicates.
                d[b] = d[a] + Vector2::new(angle.cos(), angle.sin()) * (r * 1e-12);
            }
        }
        // Beyond MAX_COORDINATE (scales from 1e6 on) the first such point is refused first.
        let far = d.iter().zip(&c).position(|(d, c)| d.amax().max(c.amax()) > MAX_COORDINATE);
        let verdict = match far {
            Some(index) => Err(GeometryError::PointAtInfinity { index }),
            None => all_pairs_verdict(&d, &c),
        };
        prop_assert_eq!(homography::validate_correspondences(&d, &c, 1), verdict);
    }
}
