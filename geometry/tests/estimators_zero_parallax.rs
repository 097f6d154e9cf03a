//! HL's zero-parallax model choice under noise (hl/rotation.rs): a noisy pure rotation gives
//! an exactly orthogonal H (the rotation model, Torr's GRIC) as accurate as EL or better,
//! while a planar target seen after a real translation keeps its general homography.

#[path = "estimators_support/mod.rs"]
mod estimators_support;

use estimators_support::{noisy, random_rotation, scene, Shape, SIGMA};
use nalgebra::{Matrix3, Vector2, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use viservo_geometry::homography::{dlt, el, hl};
use viservo_geometry::{so3, GeometryError};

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

/// How many of `samples` noisy views of the scene HL (told the noise) declares zero parallax.
fn zero_parallax_declared(
    rng: &mut ChaCha8Rng,
    s: &estimators_support::Scene,
    samples: usize,
) -> usize {
    let mut declared = 0;
    for _ in 0..samples {
        let (des, cur) = (noisy(rng, &s.desired), noisy(rng, &s.current));
        let est = hl::estimate_with_noise(&des, &cur, Some([0, 1, 2]), Some(SIGMA)).unwrap();
        if est.epipole.is_none() {
            declared += 1;
        }
    }
    declared
}

/// The parallax of a noise-free scene as the noncentrality of the chi-square test HL makes:
/// the transfer residual of the best homography (the all-points DLT) over 2 sigma^2.
fn parallax_noncentrality(s: &estimators_support::Scene) -> f64 {
    let h = dlt::estimate(&s.desired, &s.current).unwrap().h;
    let mut sum = 0.0;
    for (d, c) in s.desired.iter().zip(&s.current) {
        let q = h * Vector3::new(d.x, d.y, 1.0);
        sum += (Vector2::new(q.x / q.z, q.y / q.z) - c).norm_squared();
    }
    sum / (2.0 * SIGMA * SIGMA)
}

/// With the noise known a chi-square test of the all-points DLT decides zero parallax
/// (hl/zero_parallax.rs), at every N. Translations of (6, 6, 6) cm before a target 50 cm deep
/// whose parallax no homography absorbs (noncentrality at least 50, i.e. a few pixels) must be
/// taken for what they are in at least 98% of 200 noisy samples, three targets per N. The
/// data-only F-tests it replaced cannot: at N = 8 (one residual degree of freedom, 95% point of
/// F(7, 1) 237) they declared zero parallax in 172 of 200 samples; with the chi-square test at
/// N <= 9 only they still did in 35 of 200 at N = 10 and 90 of 200 at N = 14 with these
/// targets (none now).
#[test]
fn noisy_pure_translation_told_the_noise_is_not_taken_for_zero_parallax() {
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    let t = Vector3::new(0.06, 0.06, 0.06);
    for n in [8, 10, 12, 14, 20] {
        let mut tested = 0;
        while tested < 3 {
            let s = scene(&mut rng, n, Shape::Volume, Matrix3::identity(), t);
            let lambda = parallax_noncentrality(&s);
            if lambda < 50.0 {
                continue;
            }
            let declared = zero_parallax_declared(&mut rng, &s, 200);
            assert!(
                declared <= 4,
                "N = {n}, noncentrality {lambda}: zero parallax declared in {declared}/200 samples"
            );
            tested += 1;
        }
    }
}

/// The other side of the same decision: a noisy pure rotation told the noise is recognised as
/// zero parallax (and given the rotation model) in at least 99% of 400 samples (4 rotations)
/// per N. HL declares a parallax only beyond twice the chi-square test's 95% point; with the
/// 95% point itself at N <= 9 and the F-tests beyond, 340-387 of 400 were (seeded runs, N = 8-28).
#[test]
fn noisy_pure_rotation_told_the_noise_is_taken_for_zero_parallax() {
    let mut rng = ChaCha8Rng::seed_from_u64(22);
    for n in [8, 9, 10, 12, 16, 20, 28] {
        let mut declared = 0;
        for _ in 0..4 {
            let rotation = random_rotation(&mut rng, 0.2);
            let s = scene(&mut rng, n, Shape::Volume, rotation, Vector3::zeros());
            declared += zero_parallax_declared(&mut rng, &s, 100);
        }
        assert!(
            declared >= 396,
            "N = {n}: zero parallax declared in {declared}/400 samples"
        );
    }
}

#[test]
fn image_noise_must_be_positive_and_finite() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let s = scene(
        &mut rng,
        8,
        Shape::Volume,
        Matrix3::identity(),
        Vector3::x() * 0.1,
    );
    for bad in [0.0, -1e-3, f64::NAN, f64::INFINITY] {
        let res = hl::estimate_with_noise(&s.desired, &s.current, None, Some(bad));
        assert!(
            matches!(res, Err(GeometryError::InvalidNoise { .. })),
            "noise {bad}: {res:?}"
        );
    }
    assert!(hl::estimate_with_noise(&s.desired, &s.current, None, Some(SIGMA)).is_ok());
}

/// With the image noise told, the choice between the rotation and the homography model once
/// zero parallax is declared uses that noise, not the DLT residual's estimate of it, which at
/// N = 8-12 has 8-16 degrees of freedom: a noisy pure rotation gets the rotation model (an
/// exactly orthogonal H) in at least 99% of the samples where zero parallax is declared
/// (with the estimate: 338 of 373 at N = 8).
#[test]
fn noisy_pure_rotation_told_the_noise_gets_the_rotation_model() {
    let mut rng = ChaCha8Rng::seed_from_u64(19);
    for n in [8, 10, 12] {
        let (mut declared, mut orthogonal) = (0, 0);
        for _ in 0..400 {
            let rotation = random_rotation(&mut rng, 0.2);
            let s = scene(&mut rng, n, Shape::Volume, rotation, Vector3::zeros());
            let (des, cur) = (noisy(&mut rng, &s.desired), noisy(&mut rng, &s.current));
            let told = hl::estimate_with_noise(&des, &cur, Some([0, 1, 2]), Some(SIGMA)).unwrap();
            if told.epipole.is_none() {
                declared += 1;
                orthogonal += usize::from(orthogonality_error(&told.h) < 1e-9);
            }
        }
        assert!(declared >= 300, "N = {n}: zero parallax in {declared}/400");
        assert!(
            orthogonal * 100 >= declared * 99,
            "N = {n}: rotation model in {orthogonal} of {declared}"
        );
    }
}

/// `Auto` hands HL the DLT it formed for its planarity test (`hl::estimate_after_dlt`), which
/// HL's zero-parallax test and fallback then use instead of forming it again: its answer must
/// be HL's own to the bit, with and without the noise stated, at zero parallax (pure
/// rotations), with a parallax (translations) and at the N where HL's tests differ.
#[test]
fn auto_on_non_planar_data_answers_exactly_as_hl() {
    use viservo_geometry::homography::{estimate, HomographyOptions, Method};
    let mut rng = ChaCha8Rng::seed_from_u64(23);
    let mut compared = 0;
    for n in [8, 9, 12, 20, 40] {
        for translation in [0.0, 0.02, 0.1] {
            for _ in 0..6 {
                let rotation = random_rotation(&mut rng, 0.3);
                let t = estimators_support::random_translation(&mut rng, translation);
                let s = scene(&mut rng, n, Shape::Volume, rotation, t);
                let (des, cur) = (noisy(&mut rng, &s.desired), noisy(&mut rng, &s.current));
                for noise in [None, Some(SIGMA)] {
                    let options = HomographyOptions {
                        method: Method::Auto,
                        image_noise: noise,
                        ..Default::default()
                    };
                    let auto = estimate(&des, &cur, &options).unwrap();
                    if auto.method != Method::Hl {
                        continue; // taken for planar: the DLT itself
                    }
                    let own = hl::estimate_with_noise(&des, &cur, None, noise).unwrap();
                    assert_eq!(auto, own, "N = {n}, |t| = {translation}, noise {noise:?}");
                    compared += 1;
                }
            }
        }
    }
    // Nearly every case reaches HL: 1 px of noise puts the DLT's worst transfer error above
    // the default planarity tolerance (1e-3, 0.8 px).
    assert!(compared >= 170, "only {compared} of 180 cases reached HL");
}
