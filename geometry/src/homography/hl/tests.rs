//! The fast paths of HL against the all-QR reference path, and the zero-parallax decision, on
//! seeded noise-free scenes with known ground truth.

use nalgebra::{Matrix3, Vector2, Vector3};
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::{estimate_with, Solver, TripleSet};
use crate::so3;

/// Noise-free scene: `n` points 0.6..1.4 m in front of the desired camera, the first three
/// well spread on the plane z = 1 (the reference points), the others on that plane (`planar`)
/// or up to 25 cm off it; the current camera X_cur = R X_des + t.
fn scene(
    rng: &mut ChaCha8Rng,
    n: usize,
    planar: bool,
    r: &Matrix3<f64>,
    t: &Vector3<f64>,
) -> (Vec<Vector2<f64>>, Vec<Vector2<f64>>) {
    loop {
        let points: Vec<Vector3<f64>> = (0..n)
            .map(|i| {
                if i < 3 {
                    let a = i as f64 * 2.0944 + rng.gen_range(-0.3..0.3);
                    Vector3::new(0.3 * a.cos(), 0.3 * a.sin(), 1.0)
                } else {
                    let z = if planar {
                        0.0
                    } else {
                        rng.gen_range(-0.25..0.25)
                    };
                    Vector3::new(rng.gen_range(-0.3..0.3), rng.gen_range(-0.3..0.3), 1.0 + z)
                }
            })
            .collect();
        let cur: Vec<Vector3<f64>> = points.iter().map(|p| r * p + t).collect();
        if cur.iter().any(|p| p.z < 0.2) {
            continue;
        }
        let project = |p: &Vector3<f64>| Vector2::new(p.x / p.z, p.y / p.z);
        return (
            points.iter().map(project).collect(),
            cur.iter().map(project).collect(),
        );
    }
}

fn random_unit(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    loop {
        let v = Vector3::new(
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
        );
        if v.norm() > 0.1 && v.norm() <= 1.0 {
            return v.normalize();
        }
    }
}

/// Distance between two homographies up to scale and sign.
fn distance(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    let (a, b) = (a / a.norm(), b / b.norm());
    (a - b).norm().min((a + b).norm())
}

/// The displacements of the checks: generic, sub-millimetre (the servo's last cycles), pure
/// rotation, identity, and a planar target after a generic motion.
#[derive(Debug, Clone, Copy)]
enum Kind {
    Generic,
    SubMillimetre,
    PureRotation,
    Identity,
    Planar,
}

fn displacement(rng: &mut ChaCha8Rng, kind: Kind) -> (Matrix3<f64>, Vector3<f64>, bool) {
    let (angle, trans, planar) = match kind {
        Kind::Generic => (0.6, 0.3, false),
        Kind::SubMillimetre => (0.002, 7e-4, false),
        Kind::PureRotation => (0.6, 0.0, false),
        Kind::Identity => (0.0, 0.0, false),
        Kind::Planar => (0.6, 0.3, true),
    };
    let r = so3::exp(&(random_unit(rng) * rng.gen_range(0.0..=angle)));
    let t = random_unit(rng) * trans;
    (r, t, planar)
}

const KINDS: [Kind; 5] = [
    Kind::Generic,
    Kind::SubMillimetre,
    Kind::PureRotation,
    Kind::Identity,
    Kind::Planar,
];

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    /// The fast path (normal equations, certified gaps) and the all-QR path give the same H
    /// and the same zero-parallax decision on noise-free data of every kind and size.
    #[test]
    fn fast_path_matches_the_qr_path(seed in 0u64..1_000_000, kind in 0usize..5, n in 8usize..=60) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (r, t, planar) = displacement(&mut rng, KINDS[kind]);
        let (des, cur) = scene(&mut rng, n, planar, &r, &t);
        let refs = Some([0, 1, 2]);
        let fast = estimate_with(&des, &cur, refs, None, TripleSet::Bounded, Solver::Fast);
        let stable = estimate_with(&des, &cur, refs, None, TripleSet::Bounded, Solver::Stable);
        let (fast, stable) = (fast.unwrap(), stable.unwrap());
        prop_assert_eq!(fast.epipole.is_some(), stable.epipole.is_some());
        let d = distance(&fast.h, &stable.h);
        prop_assert!(d < 1e-10, "{:?} n = {}: H differs by {:e}", KINDS[kind], n, d);
    }

    /// Zero parallax is detected exactly when it holds: no epipole (the one-homography
    /// fallback) for pure rotations, the identity and planar targets; an epipole for generic
    /// and sub-millimetre translations of a non-planar target. Either way H is exact.
    #[test]
    fn zero_parallax_detected_exactly_when_it_holds(seed in 0u64..1_000_000, kind in 0usize..5, n in 8usize..=60) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let kind = KINDS[kind];
        let (r, t, planar) = displacement(&mut rng, kind);
        let (des, cur) = scene(&mut rng, n, planar, &r, &t);
        let est = estimate_with(&des, &cur, Some([0, 1, 2]), None, TripleSet::Bounded, Solver::Fast).unwrap();
        let zero_parallax = matches!(kind, Kind::PureRotation | Kind::Identity | Kind::Planar);
        prop_assert_eq!(est.epipole.is_none(), zero_parallax, "{:?} n = {}", kind, n);
        // The reference plane is z = 1 in the desired frame: H = R + t n^T / d, n = e_z, d = 1.
        let truth = r + t * Vector3::z().transpose();
        let d = distance(&est.h, &truth);
        prop_assert!(d < 1e-9, "{:?} n = {}: H error {:e}", kind, n, d);
    }

    /// With the noise known (1 px at f = 800 px) the chi-square test that decides zero
    /// parallax (at every N) is exact on noise-free data: no epipole for pure rotations, the
    /// identity and planar targets; an epipole for generic motions of a non-planar target
    /// whose parallax no homography absorbs to within the stated noise. Left out: the
    /// sub-millimetre translations, and the generic draws (0.16% of them at N = 8, 9) whose
    /// translation runs nearly along the line of sight, so that the all-points DLT absorbs the
    /// parallax (up to 37 px on some points) to below the noise: no test at that noise can
    /// see it, and taking them for zero parallax is then the right answer.
    #[test]
    fn zero_parallax_with_known_noise_is_exact(seed in 0u64..1_000_000, kind in prop::sample::select(&[Kind::Generic, Kind::PureRotation, Kind::Identity, Kind::Planar][..]), n in 8usize..=40) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (r, t, planar) = displacement(&mut rng, kind);
        let (des, cur) = scene(&mut rng, n, planar, &r, &t);
        let sigma = 1.0 / 800.0;
        if matches!(kind, Kind::Generic) {
            // Visible parallax: one homography does not fit even at 1.25 times the noise.
            let flat = crate::homography::dlt::estimate(&des, &cur).unwrap();
            prop_assume!(!super::zero_parallax::one_homography_fits(&des, &cur, &flat.h, 1.25 * sigma));
        }
        let est = estimate_with(&des, &cur, Some([0, 1, 2]), Some(sigma), TripleSet::Bounded, Solver::Fast).unwrap();
        let zero_parallax = matches!(kind, Kind::PureRotation | Kind::Identity | Kind::Planar);
        prop_assert_eq!(est.epipole.is_none(), zero_parallax, "{:?} n = {}", kind, n);
        let truth = r + t * Vector3::z().transpose();
        let d = distance(&est.h, &truth);
        prop_assert!(d < 1e-9, "{:?} n = {}: H error {:e}", kind, n, d);
    }
}

/// The frame's exact diagonal h of the homography `truth`: H(h) = M diag(h) M*^-1 is linear
/// in h, fitted to the truth.
fn frame_diagonal(frame: &super::frame::ReferenceFrame, truth: &Matrix3<f64>) -> Vector3<f64> {
    let basis = [Vector3::x(), Vector3::y(), Vector3::z()].map(|e| frame.homography(&e));
    let a = nalgebra::SMatrix::<f64, 9, 3>::from_fn(|k, i| basis[i][k]);
    let b = nalgebra::SVector::<f64, 9>::from_fn(|k, _| truth[k]);
    (a.transpose() * a).try_inverse().unwrap() * (a.transpose() * b)
}

/// A noise-free [`scene`] of `n` points after (r, t), with its homography H = R + t n^T (the
/// reference plane is z = 1 in the desired frame: n = e_z, d = 1), the frame of the reference
/// points 0, 1, 2 and that homography's diagonal h in the frame ([`frame_diagonal`]).
struct FramedTruth {
    des: Vec<Vector2<f64>>,
    cur: Vec<Vector2<f64>>,
    truth: Matrix3<f64>,
    frame: super::frame::ReferenceFrame,
    h: Vector3<f64>,
}

const REFS: [usize; 3] = [0, 1, 2];

fn framed_truth(
    rng: &mut ChaCha8Rng,
    n: usize,
    planar: bool,
    r: &Matrix3<f64>,
    t: &Vector3<f64>,
) -> FramedTruth {
    let (des, cur) = scene(rng, n, planar, r, t);
    let truth = r + t * Vector3::z().transpose();
    let frame = super::frame::ReferenceFrame::new(&des, &cur, REFS).unwrap();
    let h = frame_diagonal(&frame, &truth);
    FramedTruth {
        des,
        cur,
        truth,
        frame,
        h,
    }
}

/// Moves the non-reference current points by up to 1.25e-5 (0.01 px at f = 800 px) in each
/// coordinate.
fn jitter(cur: &mut [Vector2<f64>], rng: &mut ChaCha8Rng) {
    for c in cur.iter_mut().skip(3) {
        *c += Vector2::new(rng.gen_range(-1.0..1.0), rng.gen_range(-1.0..1.0)) * 1.25e-5;
    }
}

/// The exact path of the all-triples answer (`hl/linear.rs`): from an h 1e-8 off (the
/// rounding the normal matrix leaves), the epipole of two lines and one Gauss-Newton step
/// (`polish::restore_rounding`) give the true homography to rounding and say it is exact;
/// with 0.01 px of noise they do not, nor on a planar target (every line zero at the true h
/// but for rounding, which meets nowhere in particular).
#[test]
fn rounding_restored_from_two_lines() {
    use super::polish::{restore_rounding, two_line_epipole};
    use super::FramedPoints;
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for trial in 0..40 {
        let (r, t, _) = displacement(&mut rng, Kind::Generic);
        let n = 10 + trial % 30;
        let mut s = framed_truth(&mut rng, n, false, &r, &t);
        let h0 = (s.h.normalize() + random_unit(&mut rng) * 1e-8).normalize();
        let pts = FramedPoints::<64>::new(&s.frame, &s.des, &s.cur, &REFS);
        let e0 = two_line_epipole(&pts, &h0).expect("lines that meet");
        let restored = restore_rounding(&pts, &h0, &e0);
        assert!(
            restored.exact,
            "trial {trial}, n = {n}: not taken for exact"
        );
        let d = distance(&s.frame.homography(&restored.h), &s.truth);
        assert!(d < 1e-12, "trial {trial}, n = {n}: H error {d:e}");
        let flat = framed_truth(&mut rng, n, true, &r, &t);
        let flat_pts = FramedPoints::<64>::new(&flat.frame, &flat.des, &flat.cur, &REFS);
        let flat_exact = two_line_epipole(&flat_pts, &flat.h)
            .is_some_and(|e| restore_rounding(&flat_pts, &flat.h, &e).exact);
        assert!(
            !flat_exact,
            "trial {trial}: a planar target's lines taken to meet"
        );
        jitter(&mut s.cur, &mut rng);
        let noisy = FramedPoints::<64>::new(&s.frame, &s.des, &s.cur, &REFS);
        let e0 = two_line_epipole(&noisy, &h0).expect("lines that meet");
        assert!(
            !restore_rounding(&noisy, &h0, &e0).exact,
            "trial {trial}: noisy data taken for exact"
        );
    }
}

/// `polish::restore_exact` (the small-gap path of exact data, `hl/linear.rs`) takes a start
/// 1e-9 off the exact (h, e) of sub-millimetre displacements (the QR's null vector left
/// 3e-9..1e-6 of unit-line residual on the near-goal scenes of `hl_count`) back to the true
/// homography, to rounding; it refuses the trivial root h = e_1 that every data set has, and
/// the same data with 0.01 px of noise (which keep the polish).
#[test]
fn exact_restoration_near_the_goal() {
    use super::linear::frame_epipole;
    use super::polish::restore_exact;
    use super::FramedPoints;
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for trial in 0..40 {
        let (r, t, _) = displacement(&mut rng, Kind::SubMillimetre);
        let n = 10 + trial % 30;
        let mut s = framed_truth(&mut rng, n, false, &r, &t);
        let h = s.h;
        let pts = FramedPoints::<64>::new(&s.frame, &s.des, &s.cur, &REFS);
        let e = frame_epipole(&pts, &h, Solver::Stable).unwrap();
        let off = |v: &Vector3<f64>, rng: &mut ChaCha8Rng| {
            (v.normalize() + random_unit(rng) * 1e-9).normalize()
        };
        let (h0, e0) = (off(&h, &mut rng), off(&e, &mut rng));
        let (h1, _) = restore_exact(&pts, &h0, &e0).expect("exact data are restored");
        let d = distance(&s.frame.homography(&h1), &s.truth);
        assert!(d < 1e-10, "trial {trial}, n = {n}: H error {d:e}");
        // Near the trivial root h = e = e_1, which every data set has, it refuses to go on.
        let trivial = Vector3::new(1.0, 3e-3, -2e-3).normalize();
        assert!(
            restore_exact(&pts, &trivial, &Vector3::x()).is_none(),
            "trial {trial}: the trivial root taken"
        );
        jitter(&mut s.cur, &mut rng);
        let noisy = FramedPoints::<64>::new(&s.frame, &s.des, &s.cur, &REFS);
        assert!(
            restore_exact(&noisy, &h0, &e0).is_none(),
            "trial {trial}: noisy data taken for exact"
        );
    }
}

/// The exact-data path of eq. 25 (`hl/exact.rs`): on noise-free generic displacements it
/// gives the true homography and epipole from 5 to 37 points off the plane, and on
/// sub-millimetre ones (the servo's last cycles, where its gap shrinks as the parallax) in at
/// least 28 of 30 trials, as exactly; it gives nothing for a pure rotation or a planar target
/// (zero parallax: any epipole fits), nor with 0.01 px of noise (HL's eq. 30 answers those).
#[test]
fn exact_data_answered_by_the_products_of_eq_25() {
    use super::exact::exact_from_products;
    use super::FramedPoints;
    let mut rng = ChaCha8Rng::seed_from_u64(13);
    let mut near_answered = 0;
    for trial in 0..60 {
        let n = 8 + trial % 33;
        let near = trial % 2 == 1;
        let kind = if near {
            Kind::SubMillimetre
        } else {
            Kind::Generic
        };
        let (r, t, _) = displacement(&mut rng, kind);
        let mut s = framed_truth(&mut rng, n, false, &r, &t);
        let pts = FramedPoints::<64>::new(&s.frame, &s.des, &s.cur, &REFS);
        match exact_from_products(&pts) {
            Some((h, e)) => {
                let d = distance(&s.frame.homography(&h), &s.truth);
                assert!(d < 1e-10, "trial {trial}, n = {n}: H error {d:e}");
                let epipole = s.frame.current_from_frame(&e).normalize();
                let sine = epipole.cross(&t.normalize()).norm();
                assert!(
                    sine < 1e-8,
                    "trial {trial}, n = {n}: epipole off by {sine:e}"
                );
                near_answered += usize::from(near);
            }
            None => assert!(near, "trial {trial}, n = {n}: exact data not answered"),
        }
        for zero_parallax in [
            framed_truth(&mut rng, n, true, &r, &t),
            framed_truth(&mut rng, n, false, &r, &Vector3::zeros()),
        ] {
            let z = &zero_parallax;
            let flat = FramedPoints::<64>::new(&z.frame, &z.des, &z.cur, &REFS);
            assert!(
                exact_from_products(&flat).is_none(),
                "trial {trial}, n = {n}: zero parallax answered"
            );
        }
        jitter(&mut s.cur, &mut rng);
        let noisy = FramedPoints::<64>::new(&s.frame, &s.des, &s.cur, &REFS);
        assert!(
            exact_from_products(&noisy).is_none(),
            "trial {trial}, n = {n}: noisy data answered"
        );
    }
    assert!(near_answered >= 28, "{near_answered} of 30 near the goal");
}
