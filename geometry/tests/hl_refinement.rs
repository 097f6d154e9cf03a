//! HL's Sampson refinement under noise (hl/refine.rs): at N = 8 and 9, where the linear
//! answer's F = [e]x H keeps one or two residual degrees of freedom, the refined motion is
//! kept unless its cost per degree of freedom is significantly higher (an F-test), and it is
//! clearly more accurate than the paper's linear HL. Beyond 40 points it still uses every
//! point, and gains from them.

mod estimators_support;

use estimators_support::{
    homography_distance, noisy, random_rotation, random_translation, scene, Shape, SIGMA,
};
use nalgebra::{Matrix3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use viservo_geometry::decompose::decompose_estimate;
use viservo_geometry::homography::{self, el, hl, HomographyEstimate, HomographyOptions, Method};
use viservo_geometry::{so3, GeometryError};

fn median(v: Vec<f64>) -> f64 {
    quantile(&v, 0.5)
}

/// The `p` quantile of `v` (the sample of rank p * len).
fn quantile(v: &[f64], p: f64) -> f64 {
    let mut v = v.to_vec();
    v.sort_by(f64::total_cmp);
    v[((p * v.len() as f64) as usize).min(v.len() - 1)]
}

#[test]
fn refined_hl_beats_the_linear_hl_at_eight_and_nine_points() {
    let mut rng = ChaCha8Rng::seed_from_u64(23);
    for n in [8, 9] {
        let (mut refined, mut linear, mut kept) = (Vec::new(), Vec::new(), 0);
        for _ in 0..300 {
            let r = random_rotation(&mut rng, 0.5);
            let t = Vector3::new(
                rng.gen_range(-1.0..1.0),
                rng.gen_range(-1.0..1.0),
                rng.gen_range(-1.0..1.0),
            )
            .normalize()
                * 0.2;
            let s = scene(&mut rng, n, Shape::Volume, r, t);
            let (des, cur) = (noisy(&mut rng, &s.desired), noisy(&mut rng, &s.current));
            let error = |est: &viservo_geometry::homography::HomographyEstimate| {
                let dec = decompose_estimate(est, &des, &cur, None).ok()?;
                let pose = dec.chosen_pose()?;
                Some(so3::distance(&pose.rotation, &r).to_degrees())
            };
            let refs = Some([0, 1, 2]);
            let a = hl::estimate_with_noise(&des, &cur, refs, Some(SIGMA)).unwrap();
            let b = hl::estimate_linear(&des, &cur, refs, Some(SIGMA)).unwrap();
            // The refinement rebuilds H from the refined motion: it differs from the linear H
            // exactly when the refined answer was kept.
            kept += usize::from((a.h - b.h).norm() > 1e-9);
            refined.push(error(&a).unwrap_or(180.0));
            linear.push(error(&b).unwrap_or(180.0));
        }
        let (a, b) = (median(refined), median(linear));
        // With the plain ratio test of the costs that the F-test replaced: 218 and 262 of
        // 300 kept, 2.06 and 1.56 deg (now 276 and 295, 1.67 and 1.34 deg; linear 5.08, 3.42).
        assert!(kept >= 270, "N = {n}: refined answer kept in {kept} of 300");
        assert!(a < 0.8 * b, "N = {n}: refined {a} deg vs linear {b} deg");
    }
}

/// A target of `n` points as `viservo compare-estimators` draws them (Malis Sec. 5): the
/// first four on the plane Z = 0.6 m, the others in a 20 cm cube about it.
fn malis_target(rng: &mut ChaCha8Rng, n: usize) -> Vec<Vector3<f64>> {
    let corners = [[-0.08, -0.08], [0.09, -0.07], [0.0, 0.09], [0.07, 0.06]];
    let mut points: Vec<Vector3<f64>> = corners
        .iter()
        .map(|c| {
            let jitter = [0; 2].map(|_| rng.gen_range(-0.01..0.01));
            Vector3::new(c[0] + jitter[0], c[1] + jitter[1], 0.6)
        })
        .collect();
    while points.len() < n {
        let c = [0; 3].map(|_| rng.gen_range(-0.1..0.1));
        points.push(Vector3::new(c[0], c[1], 0.6 + c[2]));
    }
    points
}

fn project(p: &Vector3<f64>) -> nalgebra::Vector2<f64> {
    nalgebra::Vector2::new(p.x / p.z, p.y / p.z)
}

/// Malis Sec. 5.2.3's generic displacement (theta-u (64, -16, 138) deg, a 153 deg rotation,
/// t = (-38, 38, 45) cm) of targets in a 20 cm cube 0.6 m away with their first four points
/// coplanar, as `viservo compare-estimators` draws them, 1 px of noise, N = 8 and 9: for some
/// targets no start taken from HL's linear answer reaches the true motion's basin in about
/// half the samples, and the refinement has to search globally (`hl/refine.rs`, the rotation
/// grid). Without the search HL failed (an error, or no candidate in front) on 33-56% of the
/// samples of two of six targets in `viservo compare-estimators`. The decomposition's choice
/// is checked too, with the true normal as the prior.
#[test]
fn refined_hl_finds_a_large_rotation_from_eight_and_nine_points() {
    let rotation = so3::exp(&Vector3::new(64.0_f64, -16.0, 138.0).map(f64::to_radians));
    let translation = Vector3::new(-0.38, 0.38, 0.45);
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for n in [8, 9] {
        let (mut failed, mut errors) = (0, Vec::new());
        for _target in 0..8 {
            let points = malis_target(&mut rng, n);
            let des: Vec<_> = points.iter().map(project).collect();
            let cur: Vec<_> = points
                .iter()
                .map(|p| project(&(rotation * p + translation)))
                .collect();
            for _ in 0..40 {
                let (des, cur) = (noisy(&mut rng, &des), noisy(&mut rng, &cur));
                let error = hl::estimate_with_noise(&des, &cur, Some([0, 1, 2]), Some(SIGMA))
                    .ok()
                    .and_then(|est| decompose_estimate(&est, &des, &cur, Some(&Vector3::z())).ok())
                    .and_then(|dec| dec.chosen_pose().copied())
                    .map(|pose| so3::distance(&pose.rotation, &rotation).to_degrees());
                match error {
                    Some(e) if e < 45.0 => errors.push(e),
                    _ => failed += 1,
                }
            }
        }
        let m = median(errors);
        assert!(failed <= 3, "N = {n}: {failed} of 320 failed");
        assert!(m < 10.0, "N = {n}: median rotation error {m} deg");
    }
}

/// Malis Sec. 5.2.2's pure translation (6, 6, 6) cm, 1 px of noise, targets of 100 points as
/// `viservo compare-estimators` draws them, their first 30, 60 and 100 points: the refined HL
/// gains from more points and is at least about as accurate as EL (which uses all of them).
/// Until 2026-12-24 the refinement ran on a strided subset of about 40 beyond 40 points (25
/// of them at N = 50), and HL lost to EL from N = 50 (`viservo compare-estimators --sizes
/// 30,40,50,70,100 --seed 1..6`: in 35 of 60 cells of this case and the generic one).
#[test]
fn refined_hl_gains_from_every_point_beyond_forty() {
    let translation = Vector3::new(0.06, 0.06, 0.06);
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let sizes = [30, 60, 100];
    let (mut hl_errors, mut el_errors) = (vec![Vec::new(); 3], Vec::new());
    for _target in 0..4 {
        let points = malis_target(&mut rng, 100);
        let des: Vec<_> = points.iter().map(project).collect();
        let cur: Vec<_> = points.iter().map(|p| project(&(p + translation))).collect();
        for _ in 0..30 {
            let (des, cur) = (noisy(&mut rng, &des), noisy(&mut rng, &cur));
            for (errors, &n) in hl_errors.iter_mut().zip(&sizes) {
                let (des, cur) = (&des[..n], &cur[..n]);
                let error = hl::estimate_with_noise(des, cur, Some([0, 1, 2]), Some(SIGMA))
                    .ok()
                    .and_then(|est| decompose_estimate(&est, des, cur, Some(&Vector3::z())).ok())
                    .and_then(|dec| dec.chosen_pose().copied())
                    .map_or(180.0, |pose| {
                        so3::distance(&pose.rotation, &Matrix3::identity()).to_degrees()
                    });
                errors.push(error);
            }
            let motion = el::estimate_motion(&des, &cur).unwrap();
            el_errors.push(so3::distance(&motion.rotation, &Matrix3::identity()).to_degrees());
        }
    }
    let [m30, m60, m100] = [0, 1, 2].map(|i| median(hl_errors[i].clone()));
    let el100 = median(el_errors);
    assert!(m60 < 0.9 * m30, "N = 60: {m60} deg, N = 30: {m30}");
    assert!(m100 < 0.8 * m30, "N = 100: {m100} deg, N = 30: {m30}");
    assert!(m100 <= 1.1 * el100, "N = 100: HL {m100} deg, EL {el100}");
}

/// Malis Sec. 5.2.2's pure translation (6, 6, 6) cm, 1 px of noise, N = 8 and 9, targets as
/// `viservo compare-estimators` draws them: HL's answer is 20 deg or more off in 38 and 24 of
/// 300 samples at N = 8 and 9, mostly minima of the Sampson cost below the true motion's whose
/// reference plane is tilted far from the target's. Told that plane's normal (z), HL keeps
/// the minimum whose plane agrees (`hl/refine.rs`, step 4): fewer samples that far off, a
/// lower median and a lower 90% quantile.
#[test]
fn the_known_normal_keeps_hl_out_of_the_other_basins_under_pure_translation() {
    let translation = Vector3::new(0.06, 0.06, 0.06);
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for n in [8, 9] {
        let (mut told, mut untold) = (Vec::new(), Vec::new());
        for _target in 0..10 {
            let points = malis_target(&mut rng, n);
            let des: Vec<_> = points.iter().map(project).collect();
            let cur: Vec<_> = points.iter().map(|p| project(&(p + translation))).collect();
            for _ in 0..30 {
                let (des, cur) = (noisy(&mut rng, &des), noisy(&mut rng, &cur));
                let refs = Some([0, 1, 2]);
                let error = |est: HomographyEstimate| {
                    decompose_estimate(&est, &des, &cur, Some(&Vector3::z()))
                        .ok()
                        .and_then(|dec| dec.chosen_pose().copied())
                        .map_or(180.0, |pose| {
                            so3::distance(&pose.rotation, &Matrix3::identity()).to_degrees()
                        })
                };
                let prior =
                    hl::estimate_with_normal_prior(&des, &cur, refs, Some(SIGMA), &Vector3::z());
                told.push(error(prior.unwrap()));
                untold.push(error(
                    hl::estimate_with_noise(&des, &cur, refs, Some(SIGMA)).unwrap(),
                ));
            }
        }
        let far = |v: &[f64]| v.iter().filter(|&&e| e > 20.0).count();
        let (far_told, far_untold) = (far(&told), far(&untold));
        let [m_told, m_untold] = [&told, &untold].map(|v| quantile(v, 0.5));
        let [q_told, q_untold] = [&told, &untold].map(|v| quantile(v, 0.9));
        // Measured: N = 8 far 25 / 38, median 4.9 / 7.6 deg, 90% 18.9 / 22.5; N = 9 20 / 24,
        // 4.8 / 5.5, 15.6 / 18.3.
        let summary = format!("N = {n}: far {far_told} / {far_untold}, median {m_told} / ")
            + &format!("{m_untold}, 90% {q_told} / {q_untold}");
        assert!(
            far_untold >= 20,
            "{summary}: the scenes should show the other basins"
        );
        assert!(far_told < far_untold, "{summary}");
        assert!(m_told < 0.95 * m_untold, "{summary}");
        assert!(q_told < 0.9 * q_untold, "{summary}");
    }
}

/// The normal prior changes nothing on noise-free images, even a wrong one (the refinement,
/// where the prior acts, does not run: the linear answer is exact); under noise a wrong prior
/// still gives an answer; a zero or non-finite prior is a typed error for every method.
#[test]
fn a_normal_prior_leaves_exact_data_exact_and_a_bad_one_is_refused() {
    let mut rng = ChaCha8Rng::seed_from_u64(41);
    let refs = [0, 1, 2];
    for n in [8, 12, 40] {
        for _ in 0..10 {
            let r = random_rotation(&mut rng, 0.6);
            let t = random_translation(&mut rng, 0.2);
            let s = scene(&mut rng, n, Shape::Volume, r, t);
            let (normal, _) = s.reference_plane(refs);
            let truth = s.homography(refs);
            // Perpendicular to the plane's normal, 90 deg from it.
            let wrong = normal.cross(&Vector3::x()).normalize();
            for prior in [normal, wrong] {
                let est = hl::estimate_with_normal_prior(
                    &s.desired,
                    &s.current,
                    Some(refs),
                    None,
                    &prior,
                )
                .unwrap();
                let d = homography_distance(&est.h, &truth);
                assert!(d < 1e-9, "N = {n}: H off by {d} with prior {prior:?}");
            }
            let (des, cur) = (noisy(&mut rng, &s.desired), noisy(&mut rng, &s.current));
            let est = hl::estimate_with_normal_prior(&des, &cur, Some(refs), Some(SIGMA), &wrong)
                .unwrap();
            assert!(est.h.iter().all(|v| v.is_finite()));
        }
    }
    let r = random_rotation(&mut rng, 0.3);
    let s = scene(&mut rng, 12, Shape::Volume, r, Vector3::x() * 0.1);
    for bad in [
        Vector3::zeros(),
        Vector3::new(f64::NAN, 0.0, 1.0),
        Vector3::new(0.0, f64::INFINITY, 1.0),
    ] {
        let refused = |r: Result<HomographyEstimate, GeometryError>| {
            matches!(r, Err(GeometryError::InvalidNormalPrior { .. }))
        };
        let direct = hl::estimate_with_normal_prior(&s.desired, &s.current, None, None, &bad);
        assert!(refused(direct), "{bad:?}");
        for method in Method::ALL {
            let options = HomographyOptions {
                method,
                normal_prior: Some(bad),
                ..Default::default()
            };
            let r = homography::estimate(&s.desired, &s.current, &options);
            assert!(refused(r), "{method:?} with {bad:?}");
        }
    }
    // Any finite non-zero scale is a direction.
    let options = HomographyOptions {
        normal_prior: Some(Vector3::new(0.0, 0.0, 1e-300)),
        ..Default::default()
    };
    assert!(homography::estimate(&s.desired, &s.current, &options).is_ok());
}
