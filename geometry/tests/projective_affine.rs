//! Plane at infinity, point-to-point translations, R-T decomposition and rotation powers
//! against Euclidean ground truth (Ruf-Horaud Sec. 3-4).

#[path = "projective_support.rs"]
mod support;

use nalgebra::{Matrix3, Matrix4, Vector3, Vector4};
use proptest::prelude::*;
use support::*;
use viservo_geometry::projective::{
    calibrate_plane_at_infinity, decompose_rt, estimate_displacement, rotation_angle,
    rotation_power, translation_between, DisplacementInvariants, RtOrder,
};
use viservo_geometry::{so3, GeometryError, Pose};

/// Observed projective translation of the scene by `t` (left frame), with pixel noise.
fn observed_translation(scene: &Scene, t: Vector3<f64>, noise_px: f64, seed: u64) -> Matrix4<f64> {
    let before = scene.reconstruct(&scene.points, noise_px, seed);
    let moved: Vec<_> = scene.points.iter().map(|x| x + t).collect();
    let after = scene.reconstruct(&moved, noise_px, seed + 1);
    estimate_displacement(&before, &after).unwrap()
}

/// The Euclidean form S_E H S_E^-1 of a projective map, scaled to a bottom-right 1.
fn euclidean_form(scene: &Scene, h: &Matrix4<f64>) -> Matrix4<f64> {
    let e = scene.s_e * h * scene.s_e.try_inverse().unwrap();
    e / e[(3, 3)]
}

/// sigma2 / sigma1 of the 4n x 4 stack of H0_k = H_k / (trace H_k / 4) - I (Ruf-Horaud
/// eq. 16, 22), by an SVD of the stack (no squaring of the condition number).
fn stacked_sigma_ratio(hs: &[Matrix4<f64>]) -> f64 {
    let mut stack = nalgebra::DMatrix::<f64>::zeros(4 * hs.len(), 4);
    for (k, h) in hs.iter().enumerate() {
        let h0 = h / (h.trace() / 4.0) - Matrix4::identity();
        stack.view_mut((4 * k, 0), (4, 4)).copy_from(&h0);
    }
    let mut sv: Vec<f64> = stack.singular_values().iter().copied().collect();
    sv.sort_by(|a, b| b.total_cmp(a));
    sv[1] / sv[0]
}

#[test]
fn plane_at_infinity_from_one_two_three_translations_is_exact() {
    let scene = Scene::new(21, 15);
    let ts = [
        Vector3::new(0.2, 0.0, 0.0),
        Vector3::new(0.0, 0.15, 0.05),
        Vector3::new(0.0, 0.0, 0.2),
    ];
    for n in 1..=3 {
        let hs: Vec<_> = ts[..n]
            .iter()
            .map(|t| observed_translation(&scene, *t, 0.0, 0))
            .collect();
        let cal = calibrate_plane_at_infinity(&hs).unwrap();
        assert_eq!(cal.count, n);
        assert!(parallelism(&cal.plane_at_infinity, &scene.true_plane_at_infinity()) > 1.0 - 1e-12);
        // The data are rank one to rounding: sigma2/sigma1 of the stacked H0_k by an SVD of
        // the stack itself.
        let stack_ratio = stacked_sigma_ratio(&hs);
        assert!(stack_ratio < 1e-12, "stacked sigma2/sigma1 = {stack_ratio}");
        // `rank_one_residual` is sqrt(l2 / l1) of the Gram matrix sum H0^T H0, whose
        // eigenvalue l2 carries a rounding error ~eps l1: its floor is sqrt(eps) = 1.5e-8
        // whatever the data (1.46e-8 measured here), so 1e-8 was below what the Gram form can
        // report. Limit: a few times that floor.
        assert!(
            cal.rank_one_residual < 5.0 * f64::EPSILON.sqrt(),
            "sigma2/sigma1 = {}",
            cal.rank_one_residual
        );
        for (k, t) in ts[..n].iter().enumerate() {
            // c3 is the vanishing point of the translation (Sec. 3.3): S_E c3 ~ (t, 0).
            let d = scene.s_e * cal.directions[k];
            assert!(d.w.abs() < 1e-9 * d.norm());
            assert!(parallelism(&d.xyz(), t) > 1.0 - 1e-12);
        }
    }
}

#[test]
fn longer_calibration_translations_give_a_better_plane_under_noise() {
    // notes/ruf-horaud.md: 20 cm translations calibrate 4-5x better than 5 cm ones.
    let mut err = [Vec::new(), Vec::new()];
    for seed in 0..12 {
        let scene = Scene::new(100 + seed, 20);
        let truth = scene.true_plane_at_infinity();
        for (i, len) in [0.05, 0.2].into_iter().enumerate() {
            let hs = [
                observed_translation(&scene, Vector3::new(len, 0.0, 0.0), 0.5, seed * 10),
                observed_translation(&scene, Vector3::new(0.0, len, 0.0), 0.5, seed * 10 + 5),
            ];
            let cal = calibrate_plane_at_infinity(&hs).unwrap();
            err[i].push(parallelism(&cal.plane_at_infinity, &truth).min(1.0).acos());
        }
    }
    for e in err.iter_mut() {
        e.sort_by(f64::total_cmp);
    }
    let (short, long) = (err[0][6], err[1][6]);
    eprintln!("median plane angle: 5 cm {short:.2e} rad, 20 cm {long:.2e} rad");
    assert!(
        long * 2.0 < short,
        "median angle: 5 cm {short:e}, 20 cm {long:e}"
    );
}

#[test]
fn calibration_rejects_bad_input() {
    assert_eq!(
        calibrate_plane_at_infinity(&[]),
        Err(GeometryError::TooFewPoints { needed: 1, got: 0 })
    );
    assert!(matches!(
        calibrate_plane_at_infinity(&[Matrix4::identity(); 2]),
        Err(GeometryError::Degenerate { .. })
    ));
    let mut nan = Matrix4::identity();
    nan[(1, 2)] = f64::NAN;
    assert!(matches!(
        calibrate_plane_at_infinity(&[nan]),
        Err(GeometryError::NotFinite { .. })
    ));
    let traceless = Matrix4::from_diagonal(&Vector4::new(1.0, -1.0, 1.0, -1.0));
    assert!(matches!(
        calibrate_plane_at_infinity(&[traceless]),
        Err(GeometryError::ModelMismatch { .. })
    ));
}

#[test]
fn point_to_point_translation_is_rigid_uniform_and_hits_the_target() {
    let scene = Scene::new(31, 12);
    let plane = scene.true_plane_at_infinity();
    let (m0, m1) = (scene.recon[0], scene.recon[5] * -3.7); // arbitrary scale and sign
    let ht = translation_between(&m0, &m1, &plane).unwrap();
    // Eq. 23 up to scale: H_T M0 = gamma^2 M1; trace H_T = 4 gamma (eq. 16).
    assert!((ht.h * m0 - m1 * ht.gamma.powi(2)).norm() < 1e-12 * m1.norm());
    assert!((ht.h.trace() - 4.0 * ht.gamma).abs() < 1e-12 * ht.gamma.abs());
    let inv = DisplacementInvariants::of(&ht.h).unwrap();
    assert_eq!(inv.rank(1e-9), 1);
    assert!(inv.rigidity_residual() < 1e-12 && (inv.char_poly[0] - 4.0).abs() < 1e-12);
    // Eq. 31: H_T(t) translates every point by t (X1 - X0).
    let delta = scene.points[5] - scene.points[0];
    for t in [0.0, 0.1, 0.25, 0.5, 0.9, 1.0, 1.5, -0.3] {
        let h_t = ht.at(t);
        for (x, m) in scene.points.iter().zip(&scene.recon) {
            let moved = scene.euclidean(&(h_t * m));
            assert!((moved - (x + delta * t)).norm() < 1e-10, "t = {t}");
        }
    }
    // Ignoring gamma (I + t H0 without the scale) is not uniform when gamma != 1.
    let naive = Matrix4::identity() * (1.0 - 0.5) + ht.h * 0.5;
    let x = scene.euclidean(&(naive * m0));
    assert!((x - (scene.points[0] + delta * 0.5)).norm() > 1e-3 || (ht.gamma - 1.0).abs() < 1e-6);
}

#[test]
fn translation_between_rejects_points_at_infinity() {
    let scene = Scene::new(3, 9);
    let plane = scene.true_plane_at_infinity();
    let at_inf = scene.s_e.try_inverse().unwrap() * Vector4::new(0.0, 1.0, 0.0, 0.0);
    assert_eq!(
        translation_between(&scene.recon[0], &at_inf, &plane),
        Err(GeometryError::PointAtInfinity { index: 1 })
    );
    assert!(
        translation_between(&Vector4::from_element(f64::NAN), &scene.recon[1], &plane).is_err()
    );
}

/// Checks an R-T decomposition of a true motion against ground truth; returns nothing.
fn check_decomposition(
    scene: &Scene,
    motion: &Pose,
    centre: Vector3<f64>,
    order: RtOrder,
    tol: f64,
) {
    let moved: Vec<_> = scene
        .points
        .iter()
        .map(|x| motion.transform_point(x))
        .collect();
    let h_rt = estimate_displacement(&scene.recon, &scene.reconstruct(&moved, 0.0, 0)).unwrap();
    let m0 = scene.reconstruct(&[centre], 0.0, 0)[0];
    let dec = decompose_rt(&h_rt, &m0, &scene.true_plane_at_infinity(), order).unwrap();
    let a = dec.rotation;
    let (fixed, product) = match order {
        RtOrder::RotationFirst => (dec.centre_start, dec.translation.h * a),
        RtOrder::RotationLast => (dec.centre_goal, a * dec.translation.h),
    };
    // The rotation axis passes through M0 (rotation first) or M1 (rotation last).
    assert!(
        parallelism(&(a * fixed), &fixed) > 1.0 - tol,
        "{order:?}: centre moved"
    );
    assert!(matrix_distance_up_to_scale(&product, &h_rt) < tol);
    // In Euclidean form H_R is [R, (I - R) c] with the true R and c the fixed centre.
    let e = euclidean_form(scene, &a);
    let r = e.fixed_view::<3, 3>(0, 0).into_owned();
    assert!((r - motion.rotation).norm() < tol, "{order:?}: R differs");
    let c = scene.euclidean(&fixed);
    let want_c = match order {
        RtOrder::RotationFirst => centre,
        RtOrder::RotationLast => motion.transform_point(&centre),
    };
    assert!((c - want_c).norm() < tol);
    let t = e.fixed_view::<3, 1>(0, 3).into_owned();
    assert!((t - (Matrix3::identity() - r) * c).norm() < tol);
    // The translation moves the centre by X1 - X0 (a pure translation in Euclidean form).
    let et = euclidean_form(scene, &dec.translation.h);
    assert!((et.fixed_view::<3, 3>(0, 0).into_owned() - Matrix3::identity()).norm() < tol);
    let d = et.fixed_view::<3, 1>(0, 3).into_owned();
    assert!((d - (motion.transform_point(&centre) - centre)).norm() < tol);
}

#[test]
fn rt_decomposition_fixes_the_centre_for_both_orders() {
    let scene = Scene::new(41, 14);
    let motion = Pose::new(
        so3::exp(&Vector3::new(0.2, -0.3, 0.4)),
        Vector3::new(0.05, 0.1, -0.05),
    );
    for order in [RtOrder::RotationFirst, RtOrder::RotationLast] {
        check_decomposition(&scene, &motion, Vector3::new(0.03, -0.02, 1.1), order, 1e-8);
    }
}

#[test]
fn rotation_power_is_the_rotation_by_a_fraction_of_the_angle() {
    let scene = Scene::new(51, 12);
    let c = Vector3::new(0.05, 0.0, 1.0);
    for theta_u in [
        Vector3::new(0.3, -0.5, 0.8),
        Vector3::new(1e-6, 0.0, 2e-6),
        Vector3::new(0.0, 2.8, 0.0),
    ] {
        let r = so3::exp(&theta_u);
        let motion = Pose::new(r, c - r * c);
        let a = scene.projective_motion(&motion);
        assert!((rotation_angle(&a).unwrap() - theta_u.norm()).abs() < 1e-9);
        for t in [0.0, 0.2, 0.5, 0.77, 1.0, 1.3] {
            let e = euclidean_form(&scene, &rotation_power(&a, t).unwrap());
            let rt = so3::exp(&(theta_u * t));
            assert!(
                (e.fixed_view::<3, 3>(0, 0).into_owned() - rt).norm() < 1e-8,
                "t = {t}"
            );
            let tr = e.fixed_view::<3, 1>(0, 3).into_owned();
            assert!((tr - (c - rt * c)).norm() < 1e-8);
        }
        // Rigid at every t: A^t is a projective displacement.
        let inv = DisplacementInvariants::of(&rotation_power(&a, 0.4).unwrap()).unwrap();
        assert!(inv.rigidity_residual() < 1e-9);
    }
    // The identity stays the identity; a half-turn is ambiguous.
    assert!(
        (rotation_power(&Matrix4::identity(), 0.3).unwrap() - Matrix4::identity()).norm() < 1e-15
    );
    let half_turn = Matrix4::from_diagonal(&Vector4::new(-1.0, -1.0, 1.0, 1.0));
    assert!(matches!(
        rotation_power(&half_turn, 0.5),
        Err(GeometryError::Degenerate { .. })
    ));
    assert!(rotation_power(&Matrix4::identity(), f64::NAN).is_err());
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(32))]
    #[test]
    fn rt_decomposition_holds_for_random_motions_and_centres(
        seed in 0u64..1000,
        rx in -0.6f64..0.6, ry in -0.6f64..0.6, rz in -0.6f64..0.6,
        tx in -0.2f64..0.2, ty in -0.2f64..0.2, tz in -0.2f64..0.2,
        cx in -0.1f64..0.1, cy in -0.1f64..0.1, cz in 0.8f64..1.4,
        first in any::<bool>(),
    ) {
        let scene = Scene::new(seed, 10);
        let motion = Pose::new(so3::exp(&Vector3::new(rx, ry, rz)), Vector3::new(tx, ty, tz));
        let order = if first { RtOrder::RotationFirst } else { RtOrder::RotationLast };
        check_decomposition(&scene, &motion, Vector3::new(cx, cy, cz), order, 1e-6);
    }
}
