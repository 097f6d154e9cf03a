//! The choice among the decomposition candidates of an estimate with parallax
//! (`decompose::decompose_estimate`): on noise-free non-planar scenes the epipolar fit of all
//! points picks the true (R, t/d*) where no prior, or an indecisive one, is given, and a
//! decisive prior keeps precedence.

mod estimators_support;

use estimators_support::{random_rotation, random_translation, scene, Scene, Shape};
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use viservo_geometry::decompose::{decompose, decompose_estimate, Decomposition, PartialPose};
use viservo_geometry::homography::{hl, vp, HomographyEstimate};
use viservo_geometry::so3;

fn generic_scene(rng: &mut ChaCha8Rng, n: usize) -> Scene {
    let r = random_rotation(rng, 0.8);
    let t = random_translation(rng, 1.0) * rng.gen_range(0.05..0.3);
    scene(rng, n, Shape::Volume, r, t)
}

/// Unit normal and distance of the plane of the reference points 0, 1, 2.
fn reference_plane(s: &Scene) -> (Vector3<f64>, f64) {
    s.reference_plane([0, 1, 2])
}

fn is_true(pose: &PartialPose, s: &Scene) -> bool {
    let (_, d) = reference_plane(s);
    so3::distance(&pose.rotation, &s.rotation).to_degrees() < 1e-6
        && (pose.t_over_d - s.translation / d).norm() < 1e-8
}

/// The visible candidate other than the true one, if two are in front.
fn twin(dec: &Decomposition, s: &Scene) -> Option<PartialPose> {
    let visible = (0..dec.count).filter(|&i| dec.in_front[i]);
    let mut others = visible
        .map(|i| dec.candidates[i])
        .filter(|c| !is_true(c, s));
    others.next()
}

type Estimator = fn(
    &[nalgebra::Vector2<f64>],
    &[nalgebra::Vector2<f64>],
    Option<[usize; 3]>,
) -> viservo_geometry::Result<HomographyEstimate>;

#[test]
fn epipolar_fit_picks_the_true_candidate_where_the_prior_cannot() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let estimators: [(&str, Estimator); 2] = [("hl", hl::estimate), ("vp", vp::estimate)];
    let mut ambiguous = 0;
    for trial in 0..60 {
        let n = [8, 12, 28, 100][trial % 4];
        let s = generic_scene(&mut rng, n);
        for (name, f) in estimators {
            let est = f(&s.desired, &s.current, Some([0, 1, 2])).unwrap();
            assert!(est.epipole.is_some(), "{name}: parallax found");
            let plain = decompose(&est.h, &s.desired, &s.current, None).unwrap();
            let Some(twin) = twin(&plain, &s) else {
                continue; // one candidate in front: nothing to choose
            };
            ambiguous += 1;
            assert_eq!(plain.chosen, None, "{name}: two candidates, no prior");
            // No prior, then a prior halfway between the two normals (indecisive), then the
            // twin's own normal (decisive: it is kept, the caller's knowledge wins).
            let (normal, _) = reference_plane(&s);
            let halfway = (normal + twin.normal).normalize();
            for (what, prior) in [("no prior", None), ("halfway prior", Some(&halfway))] {
                let dec = decompose_estimate(&est, &s.desired, &s.current, prior).unwrap();
                let pose = dec.chosen_pose().expect("a chosen candidate");
                assert!(
                    is_true(pose, &s),
                    "{name} trial {trial} N {n} {what}: twin chosen"
                );
            }
            let dec = decompose_estimate(&est, &s.desired, &s.current, Some(&twin.normal)).unwrap();
            let pose = dec.chosen_pose().unwrap();
            assert!(
                !is_true(pose, &s),
                "{name} trial {trial}: a decisive prior decides"
            );
        }
    }
    assert!(
        ambiguous >= 40,
        "only {ambiguous} scenes had two candidates in front"
    );
}

#[test]
fn planar_targets_keep_the_prior_rule() {
    // No parallax: HL reports no epipole and the choice is decompose's, prior or none.
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    for trial in 0..40 {
        let n = [8, 12, 28, 100][trial % 4];
        let (r, t) = (
            random_rotation(&mut rng, 0.8),
            Vector3::new(0.1, -0.05, 0.08),
        );
        let s = scene(&mut rng, n, Shape::Planar, r, t);
        let est = hl::estimate(&s.desired, &s.current, Some([0, 1, 2])).unwrap();
        assert!(est.epipole.is_none());
        let (normal, _) = reference_plane(&s);
        for prior in [None, Some(&normal)] {
            let a = decompose(&est.h, &s.desired, &s.current, prior).unwrap();
            let b = decompose_estimate(&est, &s.desired, &s.current, prior).unwrap();
            assert_eq!(a, b, "trial {trial}");
        }
        let dec = decompose_estimate(&est, &s.desired, &s.current, Some(&normal)).unwrap();
        assert!(is_true(dec.chosen_pose().unwrap(), &s), "trial {trial}");
    }
}

/// A steep reference plane (x = 0.2 m, seen at a grazing angle) with points on the camera's
/// side of it: their rays never meet the plane in front of the camera, so the in-front test
/// of all points rejects the true candidate; its epipolar fit over all points is exact and
/// the twin's is not, so `decompose_estimate` still chooses it (`EPIPOLAR_OVERRULES`), and
/// reports the in-front test on the reference points. Noise-free, HL and VP, with and without
/// a normal prior.
#[test]
fn epipolar_fit_overrules_points_whose_rays_miss_the_plane() {
    let mut rng = ChaCha8Rng::seed_from_u64(17);
    let (mut overruled, mut trials) = (0, 0);
    for trial in 0..40 {
        let n = [8, 12, 28][trial % 3];
        let mut points = vec![
            Vector3::new(0.2, -0.15, 0.9),
            Vector3::new(0.2, 0.15, 1.0),
            Vector3::new(0.2, 0.0, 1.3),
        ];
        while points.len() < n {
            points.push(Vector3::new(
                rng.gen_range(-0.2..0.15),
                rng.gen_range(-0.2..0.2),
                rng.gen_range(0.8..1.3),
            ));
        }
        let r = random_rotation(&mut rng, 0.3);
        let t = random_translation(&mut rng, 1.0) * rng.gen_range(0.05..0.2);
        let cur: Vec<Vector3<f64>> = points.iter().map(|p| r * p + t).collect();
        if cur.iter().any(|p| p.z < 0.2) {
            continue;
        }
        let project = |p: &Vector3<f64>| nalgebra::Vector2::new(p.x / p.z, p.y / p.z);
        let s = Scene {
            desired: points.iter().map(project).collect(),
            current: cur.iter().map(project).collect(),
            points,
            rotation: r,
            translation: t,
        };
        let (normal, _) = reference_plane(&s);
        let estimators: [(&str, Estimator); 2] = [("hl", hl::estimate), ("vp", vp::estimate)];
        for (name, f) in estimators {
            let est = f(&s.desired, &s.current, Some([0, 1, 2])).unwrap();
            assert!(est.epipole.is_some(), "{name}: parallax found");
            let plain = decompose(&est.h, &s.desired, &s.current, None);
            let true_rejected = plain.map_or(true, |d| {
                (0..d.count).all(|i| !(d.in_front[i] && is_true(&d.candidates[i], &s)))
            });
            for prior in [None, Some(&normal)] {
                let dec = decompose_estimate(&est, &s.desired, &s.current, prior).unwrap();
                let chosen = dec.chosen_pose().expect("a candidate chosen");
                assert!(
                    is_true(chosen, &s),
                    "{name} trial {trial}: the twin was chosen"
                );
            }
            trials += 1;
            overruled += usize::from(true_rejected);
        }
    }
    // The scene does what it is for: most trials have a point whose ray misses the plane.
    assert!(overruled * 2 > trials, "{overruled} of {trials}");
}

/// Near the goal under pixel noise the normal of a planar target is unobservable, and now and
/// then every candidate's plane misses a ray (`decompose` finds none in front). Then
/// `decompose_estimate` answers with the pure rotation (`UNRESOLVED_TRANSLATION_GAP`), which is
/// as close to the true rotation as the noisy H allows (18 of the 4000 samples here take that
/// path); a large displacement with the points behind the cameras stays an error.
#[test]
fn an_unresolved_translation_near_the_goal_is_answered_with_the_rotation() {
    use rand_distr::{Distribution, Normal};
    use viservo_geometry::homography::dlt;
    use viservo_geometry::GeometryError;
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let noise = Normal::new(0.0, 1.0 / 800.0).unwrap(); // 1 px at f = 800 px
    let mut unresolved = 0;
    for _ in 0..4000 {
        let r = random_rotation(&mut rng, 0.002);
        let t = random_translation(&mut rng, 1.0) * 2e-4;
        let s = scene(&mut rng, 6, Shape::Planar, r, t);
        let mut jitter = |p: &nalgebra::Vector2<f64>| {
            p + nalgebra::Vector2::new(noise.sample(&mut rng), noise.sample(&mut rng))
        };
        let desired: Vec<_> = s.desired.iter().map(&mut jitter).collect();
        let current: Vec<_> = s.current.iter().map(&mut jitter).collect();
        let est = dlt::estimate(&desired, &current).unwrap();
        let prior = Vector3::new(0.0, 0.0, 1.0);
        let plain = decompose(&est.h, &desired, &current, Some(&prior));
        let dec = decompose_estimate(&est, &desired, &current, Some(&prior)).unwrap();
        if matches!(plain, Err(GeometryError::NoValidDecomposition)) {
            unresolved += 1;
            assert!(dec.pure_rotation);
            let pose = dec.chosen_pose().unwrap();
            assert_eq!(pose.t_over_d, Vector3::zeros());
            let err = so3::distance(&pose.rotation, &s.rotation).to_degrees();
            assert!(err < 1.0, "rotation off by {err} deg");
        } else {
            assert!(!dec.pure_rotation, "a decomposition in front is kept");
        }
    }
    assert!(unresolved > 0, "no sample exercised the fallback");
    // Far from the goal (gap ~0.3) with every point behind the cameras: still an error.
    let rotation = random_rotation(&mut rng, 0.3);
    let s = scene(
        &mut rng,
        8,
        Shape::Planar,
        rotation,
        Vector3::new(0.3, 0.0, 0.0),
    );
    let est = dlt::estimate(&s.desired, &s.current).unwrap();
    let flipped: Vec<_> = s.current.iter().map(|p| -p * 50.0).collect();
    let r = decompose_estimate(&est, &s.desired, &flipped, None);
    assert!(
        matches!(r, Err(GeometryError::NoValidDecomposition)),
        "{r:?}"
    );
}
