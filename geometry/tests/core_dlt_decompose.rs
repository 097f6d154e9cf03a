//! DLT + decomposition on noise-free seeded planar scenes: exact recovery of R (< 1e-6 deg),
//! t/d* (< 1e-8) and n*, for generic poses, pure rotations and displacements below 1 mm;
//! the candidates, the choice, r = det H (Malis eq. 37), rho (eq. 38) and Z/Z*.

mod core_support;

use core_support::*;
use nalgebra::{Matrix3, Vector3};
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use viservo_geometry::decompose::{decompose, depth_ratio, Decomposition};
use viservo_geometry::homography::{self, dlt, HomographyOptions, Method};
use viservo_geometry::so3;

/// Index of the candidate equal to the ground truth (R, t/d*, n*), if any.
fn matching_candidate(
    dec: &Decomposition,
    s: &PlanarScene,
    r_deg: f64,
    t_tol: f64,
) -> Option<usize> {
    (0..dec.count).find(|&i| {
        let c = &dec.candidates[i];
        rotation_error_deg(&c.rotation, &s.rotation) < r_deg
            && (c.t_over_d - s.t_over_d()).norm() < t_tol
    })
}

fn check_candidates_are_exact_decompositions(dec: &Decomposition) {
    for c in &dec.candidates[..dec.count] {
        assert!((c.rotation.determinant() - 1.0).abs() < 1e-12);
        assert!((c.rotation.transpose() * c.rotation - Matrix3::identity()).norm() < 1e-12);
        if !dec.pure_rotation {
            assert!((c.normal.norm() - 1.0).abs() < 1e-12);
            let rebuilt = c.rotation + c.t_over_d * c.normal.transpose();
            assert!(
                (rebuilt - dec.h_normalized).norm() < 1e-12,
                "R + t n^T != H"
            );
            // Malis eq. 37 (with R^T, see PartialPose::distance_ratio): r = det H.
            assert!((c.distance_ratio() - dec.det_h).abs() < 1e-12);
        }
    }
}

#[test]
fn dlt_and_decomposition_recover_generic_poses() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut ambiguous = 0;
    for trial in 0..300 {
        let n = 4 + trial % 97;
        let s = planar_scene(&mut rng, n, 1.0, 0.4);
        let est = dlt::estimate(&s.desired, &s.current).unwrap();
        assert_eq!(est.method, Method::Dlt);
        let h_true = s.homography();
        assert!(
            (est.h - h_true).norm() < 1e-11,
            "trial {trial}: H error {}",
            (est.h - h_true).norm()
        );
        // With the true normal as prior, at any scale: the chosen candidate is the truth.
        for scale in [1e-300, 1e300] {
            let prior = s.normal * scale;
            let dec = decompose(&est.h, &s.desired, &s.current, Some(&prior)).unwrap();
            let c = dec.chosen_pose().unwrap();
            assert!(
                rotation_error_deg(&c.rotation, &s.rotation) < 1e-6,
                "trial {trial}"
            );
        }
        let dec = decompose(&est.h, &s.desired, &s.current, Some(&s.normal)).unwrap();
        check_candidates_are_exact_decompositions(&dec);
        assert_eq!(dec.count, 4);
        let c = dec.chosen_pose().unwrap();
        let r_err = rotation_error_deg(&c.rotation, &s.rotation);
        let t_err = (c.t_over_d - s.t_over_d()).norm();
        assert!(r_err < 1e-6, "trial {trial}: R error {r_err} deg");
        assert!(t_err < 1e-8, "trial {trial}: t/d error {t_err}");
        assert!((c.normal - s.normal).norm() < 1e-8);
        // Without a prior: the truth is among the candidates in front; chosen only if unique.
        let dec = decompose(&est.h, &s.desired, &s.current, None).unwrap();
        let truth = matching_candidate(&dec, &s, 1e-6, 1e-8).expect("truth among candidates");
        assert!(dec.in_front[truth]);
        match dec.chosen {
            Some(i) => assert_eq!(i, truth),
            None => {
                assert!(dec.visible_count() >= 2);
                ambiguous += 1;
            }
        }
        // r = d/d* from the ground truth: d = n.X_cur = d* + n*^T R^T t.
        let r_true = 1.0 + s.normal.dot(&(s.rotation.transpose() * s.translation)) / s.distance;
        assert!((dec.det_h - r_true).abs() < 1e-12);
        // rho = Z/d* and Z/Z* per point (Malis eq. 38).
        for (d, m) in s.desired.iter().zip(&s.current) {
            let x_des = Vector3::new(d.x, d.y, 1.0)
                * (s.distance / s.normal.dot(&Vector3::new(d.x, d.y, 1.0)));
            let x_cur = s.rotation * x_des + s.translation;
            let rho = c.rho(dec.det_h, m).unwrap();
            assert!((rho - x_cur.z / s.distance).abs() < 1e-10 * rho);
            let zr = depth_ratio(&dec.h_normalized, d, m).unwrap();
            assert!((zr - x_cur.z / x_des.z).abs() < 1e-10 * zr);
        }
    }
    // Pitfall 4: usually two candidates stay in front; the test must have seen both cases.
    assert!(ambiguous > 30 && ambiguous < 300, "ambiguous {ambiguous}");
}

#[test]
fn pure_rotation_is_reported_with_exact_rotation_and_no_normal() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    for trial in 0..100 {
        let n = 4 + trial % 60;
        let rotation = random_rotation(&mut rng, 0.6);
        let s = planar_scene_with(&mut rng, n, rotation, Vector3::zeros());
        let est = dlt::estimate(&s.desired, &s.current).unwrap();
        assert!((est.h - rotation).norm() < 1e-12);
        let dec = decompose(&est.h, &s.desired, &s.current, None).unwrap();
        assert!(dec.pure_rotation);
        assert_eq!((dec.count, dec.chosen), (1, Some(0)));
        let c = &dec.candidates[0];
        assert!(rotation_error_deg(&c.rotation, &rotation) < 1e-9);
        assert_eq!(c.t_over_d, Vector3::zeros());
        assert_eq!(c.normal, Vector3::zeros(), "no made-up normal");
        assert!(c.rho(dec.det_h, &s.current[0]).is_err());
        assert!((dec.det_h - 1.0).abs() < 1e-12);
        // With a prior the normal is the prior's (any plane is consistent with t = 0), and rho
        // is that of the prior's plane.
        // Its scale carries no meaning, down to 1e-300 and up to 1e300 (where the norm
        // under- and overflows).
        for scale in [1e-300, 3.0, 1e300] {
            let prior = s.normal * scale;
            let dec = decompose(&est.h, &s.desired, &s.current, Some(&prior)).unwrap();
            assert!(
                (dec.candidates[0].normal - s.normal).norm() < 1e-15,
                "scale {scale:e}"
            );
        }
        let dec = decompose(&est.h, &s.desired, &s.current, Some(&(s.normal * 3.0))).unwrap();
        let rho = dec.candidates[0].rho(dec.det_h, &s.current[0]).unwrap();
        let m = Vector3::new(s.desired[0].x, s.desired[0].y, 1.0);
        let z = (rotation * m * (s.distance / s.normal.dot(&m))).z;
        assert!((rho - z / s.distance).abs() < 1e-12);
    }
}

#[test]
fn near_the_goal_everything_stays_exact() {
    // |t| from 1 mm down to 1 nm, rotations from 1e-3 rad down to 0: the last cycles of a
    // servo loop converging to 1e-6.
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for trial in 0..240 {
        let t_abs = 10f64.powf(-3.0 - (trial % 7) as f64);
        let angle = if trial % 3 == 0 {
            0.0
        } else {
            10f64.powf(-3.0 - (trial % 5) as f64)
        };
        let rotation = so3::exp(&(random_unit(&mut rng) * angle));
        let translation = random_unit(&mut rng) * t_abs;
        let n = 4 + trial % 40;
        let s = planar_scene_with(&mut rng, n, rotation, translation);
        let est = dlt::estimate(&s.desired, &s.current).unwrap();
        let dec = decompose(&est.h, &s.desired, &s.current, Some(&s.normal)).unwrap();
        check_candidates_are_exact_decompositions(&dec);
        let c = dec.chosen_pose().unwrap();
        let r_err = rotation_error_deg(&c.rotation, &s.rotation);
        let t_err = (c.t_over_d - s.t_over_d()).norm();
        assert!(
            r_err < 1e-6,
            "trial {trial} |t| {t_abs}: R error {r_err} deg"
        );
        assert!(t_err < 1e-8, "trial {trial} |t| {t_abs}: t/d error {t_err}");
        // Much better than required: absolute errors at rounding level, so even |t| = 1 nm
        // has its direction right to ~1e-5.
        assert!(
            t_err < 1e-12,
            "trial {trial} |t| {t_abs}: t/d error {t_err}"
        );
        assert!(
            r_err < 1e-9,
            "trial {trial} |t| {t_abs}: R error {r_err} deg"
        );
        // n* is unobservable as t -> 0: its error grows as eps / (|t|/d*), no faster.
        let n_err = (c.normal - s.normal).norm();
        assert!(
            n_err < 1e-12 * s.distance / t_abs,
            "trial {trial} |t| {t_abs}: n error {n_err}"
        );
        assert!(
            !dec.pure_rotation,
            "|t|/d* = {} is not a pure rotation",
            t_abs / s.distance
        );
    }
}

#[test]
fn double_singular_value_gives_two_candidates() {
    // Translation along the normal: H = I + a n n^T has singular values (1 + a, 1, 1).
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let normal = Vector3::new(0.0, 0.0, 1.0);
    let s = {
        let mut s = planar_scene_with(&mut rng, 10, Matrix3::identity(), Vector3::zeros());
        // Rebuild on the fronto-parallel plane z = 1, moved back by 0.2.
        s.normal = normal;
        s.distance = 1.0;
        s.translation = normal * 0.2;
        s.current = s
            .desired
            .iter()
            .map(|m| {
                let x = Vector3::new(m.x, m.y, 1.0) + s.translation;
                nalgebra::Vector2::new(x.x / x.z, x.y / x.z)
            })
            .collect();
        s
    };
    let dec = decompose(&s.homography(), &s.desired, &s.current, None).unwrap();
    assert_eq!(dec.count, 2);
    let c = dec.chosen_pose().unwrap();
    assert!((c.t_over_d - s.t_over_d()).norm() < 1e-12 && (c.normal - normal).norm() < 1e-12);
}

#[test]
fn auto_picks_dlt_for_planar_data_and_not_for_a_cube() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for n in [4usize, 7, 8, 30] {
        let s = planar_scene(&mut rng, n, 0.8, 0.3);
        let est =
            homography::estimate(&s.desired, &s.current, &HomographyOptions::default()).unwrap();
        assert_eq!(est.method, Method::Dlt);
        assert!((est.h - s.homography()).norm() < 1e-10);
    }
    for n in [8usize, 12, 50] {
        let (d, c, _, _) = cube_scene(&mut rng, n);
        let res = homography::estimate(&d, &c, &HomographyOptions::default());
        // A cube is not planar: whatever HL returns, Auto must not hand back the DLT fit.
        if let Ok(est) = res {
            assert_ne!(est.method, Method::Dlt, "n {n}");
        }
        let forced = homography::estimate(
            &d,
            &c,
            &HomographyOptions {
                planar: Some(true),
                ..Default::default()
            },
        )
        .unwrap();
        assert_eq!(forced.method, Method::Dlt);
        assert!(homography::max_transfer_error(&forced.h, &d, &c) > 1e-3);
    }
}

#[test]
fn normalize_euclidean_fixes_scale_and_sign() {
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    for _ in 0..50 {
        let s = planar_scene(&mut rng, 4, 1.0, 0.4);
        let h = s.homography();
        let scale: f64 = rng.gen_range(-100.0..100.0);
        let back = homography::normalize_euclidean(&(h * scale)).unwrap();
        assert!((back - h).norm() < 1e-12);
        let sv = back.svd(false, false).singular_values;
        let mut sv: Vec<f64> = sv.iter().copied().collect();
        sv.sort_by(f64::total_cmp);
        assert!((sv[1] - 1.0).abs() < 1e-12 && back.determinant() > 0.0);
    }
    assert!(homography::normalize_euclidean(&Matrix3::new(
        1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0
    ))
    .is_err());
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]
    #[test]
    fn decomposition_of_any_planar_displacement_contains_the_truth(seed in 0u64..u64::MAX, n in 4usize..60) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let s = planar_scene(&mut rng, n, 1.2, 0.5);
        let est = dlt::estimate(&s.desired, &s.current).unwrap();
        let dec = decompose(&est.h, &s.desired, &s.current, None).unwrap();
        let truth = matching_candidate(&dec, &s, 1e-6, 1e-8);
        prop_assert!(truth.is_some());
        prop_assert!(dec.in_front[truth.unwrap()]);
    }
}
