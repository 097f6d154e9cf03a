//! Normalised 8-point F and the canonical camera pair against a known Euclidean rig.

#[path = "projective_support.rs"]
mod support;

use nalgebra::{Vector2, Vector3};
use proptest::prelude::*;
use support::*;
use viservo_geometry::fundamental::{eight_point, epipolar_residual, epipoles};
use viservo_geometry::projective::CameraPair;
use viservo_geometry::GeometryError;

fn images(rig: &Rig, points: &[Vector3<f64>]) -> (Vec<Vector2<f64>>, Vec<Vector2<f64>>) {
    points.iter().map(|x| rig.project(x)).unzip()
}

#[test]
fn eight_point_recovers_the_true_f_up_to_scale() {
    for seed in 0..10 {
        let rig = Rig::standard();
        let pts = random_points(&mut rng(seed), 8 + seed as usize * 3);
        let (l, r) = images(&rig, &pts);
        let f = eight_point(&l, &r).unwrap();
        let truth = rig.true_f();
        let (f, truth) = (f / f.norm(), truth / truth.norm());
        let err = (f - truth).norm().min((f + truth).norm());
        assert!(err < 1e-9, "seed {seed}: |F - F_true| = {err}");
        assert!(f.determinant().abs() < 1e-12);
        // Unseen points satisfy the epipolar constraint too.
        for x in random_points(&mut rng(seed + 100), 5) {
            let (a, b) = rig.project(&x);
            assert!(epipolar_residual(&f, &a, &b).abs() < 1e-9);
        }
    }
}

#[test]
fn epipoles_are_the_images_of_the_other_centre() {
    let rig = Rig::standard();
    let (l, r) = images(&rig, &random_points(&mut rng(3), 12));
    let (e1, e2) = epipoles(&eight_point(&l, &r).unwrap()).unwrap();
    // Right centre in the left frame: C_r = -R^T t; left centre in the right frame: t.
    let p = rig.right_from_left;
    let c_r = -(p.rotation.transpose() * p.translation);
    let true_e1 = rig.k_left * c_r;
    let true_e2 = rig.k_right * p.translation;
    assert!(parallelism(&e1, &true_e1) > 1.0 - 1e-12);
    assert!(parallelism(&e2, &true_e2) > 1.0 - 1e-12);
}

#[test]
fn canonical_pair_reprojects_and_is_a_projectivity_of_the_true_rig() {
    let scene = Scene::new(7, 20);
    for (x, m) in scene.points.iter().zip(&scene.recon) {
        let (a, b) = scene.rig.project(x);
        let (pa, pb) = scene.pair.project(m);
        assert!((pa.xy() / pa.z - a).norm() < 1e-8);
        assert!((pb.xy() / pb.z - b).norm() < 1e-8);
        assert!((scene.euclidean(m) - x).norm() < 1e-9, "S_E maps M to X");
    }
    // S_E found from 20 points also maps unseen points.
    for x in random_points(&mut rng(77), 10) {
        let m = &scene.reconstruct(&[x], 0.0, 0)[0];
        assert!((scene.euclidean(m) - x).norm() < 1e-9);
    }
    // P1 = [I | 0] and P2 = [[e']x F | e'] (Ruf-Horaud Sec. 2.4 canonical form).
    assert_eq!(
        scene.pair.left.fixed_view::<3, 3>(0, 0).into_owned(),
        nalgebra::Matrix3::identity()
    );
    let (_, e2) = epipoles(&scene.f).unwrap();
    assert!(parallelism(&scene.pair.right.column(3).into_owned(), &e2) > 1.0 - 1e-15);
}

#[test]
fn eight_point_rejects_bad_input() {
    let rig = Rig::standard();
    let (l, r) = images(&rig, &random_points(&mut rng(1), 10));
    assert_eq!(
        eight_point(&l[..7], &r[..7]),
        Err(GeometryError::TooFewPoints { needed: 8, got: 7 })
    );
    assert!(matches!(
        eight_point(&l, &r[..9]),
        Err(GeometryError::LengthMismatch { .. })
    ));
    let mut bad = l.clone();
    bad[4].x = f64::NAN;
    assert_eq!(
        eight_point(&bad, &r),
        Err(GeometryError::NotFinite { index: 4 })
    );
    // A planar scene does not determine F.
    let planar: Vec<_> = (0..12)
        .map(|i| {
            Vector3::new(
                -0.2 + 0.035 * i as f64,
                0.1 * ((i * 7) % 5) as f64 - 0.2,
                1.0,
            )
        })
        .collect();
    let (pl, pr) = images(&rig, &planar);
    assert!(matches!(
        eight_point(&pl, &pr),
        Err(GeometryError::Degenerate { .. })
    ));
    assert!(matches!(
        epipoles(&nalgebra::Matrix3::identity()),
        Err(GeometryError::ModelMismatch { .. })
    ));
    assert!(CameraPair::from_fundamental(&nalgebra::Matrix3::from_element(f64::NAN)).is_err());
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]
    #[test]
    fn eight_point_is_exact_on_noise_free_rigs(seed in 0u64..10_000, n in 8usize..60) {
        let rig = Rig::standard();
        let (l, r) = images(&rig, &random_points(&mut rng(seed), n));
        let f = eight_point(&l, &r).unwrap();
        for (a, b) in l.iter().zip(&r) {
            // Residual in pixels: distance of b to the epipolar line F a.
            let line = f * nalgebra::Vector3::new(a.x, a.y, 1.0);
            let d = epipolar_residual(&f, a, b).abs() / line.xy().norm();
            prop_assert!(d < 1e-6, "distance to epipolar line {}", d);
        }
    }
}
