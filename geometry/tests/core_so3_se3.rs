//! SO(3) / SE(3): exp-log round trips (including theta near 0 and near pi, Mezouar eq. 7-9),
//! the series helpers against high-precision references, and exp_map_direct against its
//! definition (vpExponentialMap::direct) and against the integration of a constant screw.

mod core_support;

use core_support::{random_rotation, random_unit};
use nalgebra::{Matrix3, Vector3, Vector6};
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use viservo_geometry::se3::{exp_map_direct, exp_map_inverse, Pose};
use viservo_geometry::so3;

fn is_rotation(r: &Matrix3<f64>, tol: f64) -> bool {
    (r.transpose() * r - Matrix3::identity()).norm() < tol && (r.determinant() - 1.0).abs() < tol
}

#[test]
fn series_helpers_match_their_definitions_without_cancellation() {
    // References: the series summed to convergence (alternating, terms decreasing for x < 1).
    let series = |x: f64, k0: u32| {
        // sum_{k>=0} (-1)^k x^(2k) / (2k + k0)!
        let mut term = 1.0;
        for i in 1..=k0 {
            term /= i as f64;
        }
        let (mut sum, mut k) = (0.0, 0u32);
        while term.abs() > 1e-30 {
            sum += if k % 2 == 0 { term } else { -term };
            term *= x * x / (((2 * k + k0 + 1) * (2 * k + k0 + 2)) as f64);
            k += 1;
        }
        sum
    };
    for &x in &[
        1e-9, 1e-6, 1e-4, 2e-4, 1e-3, 0.05, 0.099, 0.1, 0.101, 0.5, 0.99,
    ] {
        let sinc = series(x, 1);
        let mcosc = series(x, 2);
        let msinc = series(x, 3);
        assert!(((so3::sinc(x) - sinc) / sinc).abs() < 1e-15, "sinc({x})");
        assert!(
            ((so3::mcosc(x) - mcosc) / mcosc).abs() < 1e-14,
            "mcosc({x})"
        );
        assert!(
            ((so3::msinc(x) - msinc) / msinc).abs() < 1e-12,
            "msinc({x})"
        );
    }
    // Far from 0 the closed forms are the definitions.
    for &x in &[1.5f64, 3.0, std::f64::consts::PI - 1e-5] {
        assert!((so3::mcosc(x) - (1.0 - x.cos()) / (x * x)).abs() < 1e-15);
        assert!((so3::msinc(x) - (1.0 - x.sin() / x) / (x * x)).abs() < 1e-15);
    }
}

#[test]
fn exp_is_rodrigues_and_log_inverts_it_across_the_range() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let pi = std::f64::consts::PI;
    let angles = [
        0.0,
        1e-12,
        1e-8,
        1e-5,
        1e-3,
        0.3,
        1.0,
        2.0,
        2.6,
        2.7,
        3.0,
        pi - 1e-4,
        pi - 1e-7,
        pi - 1e-10,
    ];
    for &theta in &angles {
        for _ in 0..50 {
            let u = random_unit(&mut rng);
            let r = so3::exp(&(u * theta));
            assert!(is_rotation(&r, 1e-14));
            // Rodrigues with explicit trigonometry (Mezouar eq. 7).
            let w = so3::skew(&u);
            let rodrigues = Matrix3::identity() + w * theta.sin() + w * w * (1.0 - theta.cos());
            assert!((r - rodrigues).norm() < 1e-14, "theta {theta}");
            // Rotating the axis leaves it fixed.
            assert!((r * u - u).norm() < 1e-14);
            let back = so3::log(&r);
            // log has theta in [0, pi]; at pi, -u is equally valid.
            let err = (back - u * theta).norm().min(if theta > pi - 1e-6 {
                (back + u * theta).norm()
            } else {
                f64::MAX
            });
            // Near pi the axis comes from the symmetric part (R + R^T)/2, still exact to ~1e-12.
            let tol = if theta > 3.0 { 1e-12 } else { 1e-13 };
            assert!(err < tol, "theta {theta}: log error {err}");
            assert!(
                (so3::exp(&back) - r).norm() < 1e-13,
                "theta {theta}: exp(log R) != R"
            );
        }
    }
}

#[test]
fn log_at_exactly_pi_gives_a_valid_axis() {
    for axis in [
        Vector3::x(),
        Vector3::y(),
        Vector3::z(),
        Vector3::new(1.0, 2.0, -2.0) / 3.0,
    ] {
        let r = so3::exp(&(axis * std::f64::consts::PI));
        let back = so3::log(&r);
        assert!((back.norm() - std::f64::consts::PI).abs() < 1e-12);
        assert!((so3::exp(&back) - r).norm() < 1e-12);
    }
}

#[test]
fn orthonormalize_projects_to_the_nearest_rotation() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for _ in 0..100 {
        let r = random_rotation(&mut rng, 3.1);
        let mut noisy = r;
        for v in noisy.iter_mut() {
            *v += rng.gen_range(-1e-3..1e-3);
        }
        let p = so3::orthonormalize(&noisy);
        assert!(is_rotation(&p, 1e-14));
        // Nearest: closer to the perturbed matrix than the true rotation is (or equal).
        assert!((p - noisy).norm() <= (r - noisy).norm() + 1e-15);
        assert!(so3::distance(&p, &r) < 3e-3);
    }
    assert!(so3::try_orthonormalize(&Matrix3::zeros()).is_err());
    let mut nan = Matrix3::identity();
    nan[(1, 1)] = f64::NAN;
    assert!(so3::try_orthonormalize(&nan).is_err());
}

/// ViSP's vpExponentialMap::direct written out entry by entry (its source, with
/// vpMath::sinc/mcosc/msinc of the total angle).
fn visp_direct(v: &Vector6<f64>, dt: f64) -> (Matrix3<f64>, Vector3<f64>) {
    let u = Vector3::new(v[3], v[4], v[5]) * dt;
    let vd = Vector3::new(v[0], v[1], v[2]) * dt;
    let theta = u.norm();
    let (sinc, mcosc, msinc) = if theta < 1e-8 {
        (1.0, 0.5, 1.0 / 6.0)
    } else {
        (
            theta.sin() / theta,
            (1.0 - theta.cos()) / (theta * theta),
            (1.0 - theta.sin() / theta) / (theta * theta),
        )
    };
    let mut r = Matrix3::zeros();
    r[(0, 0)] = theta.cos() + mcosc * u[0] * u[0];
    r[(0, 1)] = -sinc * u[2] + mcosc * u[0] * u[1];
    r[(0, 2)] = sinc * u[1] + mcosc * u[0] * u[2];
    r[(1, 0)] = sinc * u[2] + mcosc * u[1] * u[0];
    r[(1, 1)] = theta.cos() + mcosc * u[1] * u[1];
    r[(1, 2)] = -sinc * u[0] + mcosc * u[1] * u[2];
    r[(2, 0)] = -sinc * u[1] + mcosc * u[2] * u[0];
    r[(2, 1)] = sinc * u[0] + mcosc * u[2] * u[1];
    r[(2, 2)] = theta.cos() + mcosc * u[2] * u[2];
    let t = Vector3::new(
        vd[0] * (sinc + u[0] * u[0] * msinc)
            + vd[1] * (u[0] * u[1] * msinc - u[2] * mcosc)
            + vd[2] * (u[0] * u[2] * msinc + u[1] * mcosc),
        vd[0] * (u[0] * u[1] * msinc + u[2] * mcosc)
            + vd[1] * (sinc + u[1] * u[1] * msinc)
            + vd[2] * (u[1] * u[2] * msinc - u[0] * mcosc),
        vd[0] * (u[0] * u[2] * msinc - u[1] * mcosc)
            + vd[1] * (u[1] * u[2] * msinc + u[0] * mcosc)
            + vd[2] * (sinc + u[2] * u[2] * msinc),
    );
    (r, t)
}

fn random_screw(rng: &mut ChaCha8Rng, w_max: f64) -> Vector6<f64> {
    let v = random_unit(rng) * rng.gen_range(0.0..0.5);
    let w = random_unit(rng) * rng.gen_range(0.0..w_max);
    Vector6::new(v.x, v.y, v.z, w.x, w.y, w.z)
}

#[test]
fn exp_map_direct_matches_visp_definition() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for _ in 0..500 {
        let v = random_screw(&mut rng, 3.0);
        let dt = rng.gen_range(0.001..1.0);
        let m = exp_map_direct(&v, dt);
        let (r, t) = visp_direct(&v, dt);
        assert!((m.rotation - r).norm() < 1e-13);
        assert!((m.translation - t).norm() < 1e-13);
    }
}

#[test]
fn exp_map_direct_integrates_a_constant_screw() {
    // A camera moving with constant body screw v obeys dM/dt = M [v]^ (velocity expressed in
    // the moving frame). Integrate that ODE by RK4 on (R, t) and compare with the closed form.
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    for _ in 0..20 {
        let v = random_screw(&mut rng, 2.0);
        let lin = Vector3::new(v[0], v[1], v[2]);
        let w = so3::skew(&Vector3::new(v[3], v[4], v[5]));
        let deriv = |r: &Matrix3<f64>| (r * w, r * lin);
        let (mut r, mut t) = (Matrix3::identity(), Vector3::zeros());
        let steps = 2000;
        let h = 1.0 / steps as f64;
        for _ in 0..steps {
            let (k1r, k1t) = deriv(&r);
            let (k2r, k2t) = deriv(&(r + k1r * (h / 2.0)));
            let (k3r, k3t) = deriv(&(r + k2r * (h / 2.0)));
            let (k4r, k4t) = deriv(&(r + k3r * h));
            r += (k1r + k2r * 2.0 + k3r * 2.0 + k4r) * (h / 6.0);
            t += (k1t + k2t * 2.0 + k3t * 2.0 + k4t) * (h / 6.0);
        }
        let m = exp_map_direct(&v, 1.0);
        assert!(
            (m.rotation - r).norm() < 1e-11,
            "R: {}",
            (m.rotation - r).norm()
        );
        assert!(
            (m.translation - t).norm() < 1e-11,
            "t: {}",
            (m.translation - t).norm()
        );
        // Finite difference at an intermediate time: M(s)^-1 dM/ds = [v]^ for every s.
        let s = 0.37;
        let e = 1e-5;
        let (a, b) = (exp_map_direct(&v, s - e), exp_map_direct(&v, s + e));
        let mid = exp_map_direct(&v, s);
        let dr = (b.rotation - a.rotation) / (2.0 * e);
        let dt = (b.translation - a.translation) / (2.0 * e);
        assert!((mid.rotation.transpose() * dr - w).norm() < 1e-8);
        assert!((mid.rotation.transpose() * dt - lin).norm() < 1e-8);
    }
}

#[test]
fn exp_map_inverse_inverts_direct_and_rejects_bad_dt() {
    let mut rng = ChaCha8Rng::seed_from_u64(13);
    for i in 0..500 {
        // Angles up to just below pi (the log's range), plus tiny ones.
        let v = if i % 5 == 0 {
            random_screw(&mut rng, 1e-6)
        } else {
            random_screw(&mut rng, 3.1)
        };
        let dt = 1.0;
        let m = exp_map_direct(&v, dt);
        let back = exp_map_inverse(&m, dt).unwrap();
        assert!((back - v).norm() < 1e-10, "{}", (back - v).norm());
    }
    let m = Pose::identity();
    assert!(exp_map_inverse(&m, 0.0).is_err());
    assert!(exp_map_inverse(&m, f64::NAN).is_err());
    let bad = Pose::new(Matrix3::identity(), Vector3::new(f64::INFINITY, 0.0, 0.0));
    assert!(exp_map_inverse(&bad, 1.0).is_err());
}

#[test]
fn pose_compose_inverse_and_homogeneous_agree() {
    let mut rng = ChaCha8Rng::seed_from_u64(14);
    for _ in 0..100 {
        let a = Pose::new(random_rotation(&mut rng, 3.0), random_unit(&mut rng));
        let b = Pose::new(random_rotation(&mut rng, 3.0), random_unit(&mut rng) * 2.0);
        let ab = a.compose(&b);
        assert!((ab.to_homogeneous() - a.to_homogeneous() * b.to_homogeneous()).norm() < 1e-13);
        let id = a.compose(&a.inverse());
        assert!((id.to_homogeneous() - nalgebra::Matrix4::identity()).norm() < 1e-13);
        let x = random_unit(&mut rng);
        assert!(
            (ab.transform_point(&x) - a.transform_point(&b.transform_point(&x))).norm() < 1e-13
        );
        let p = Pose::from_translation_theta_u(&a.translation, &a.theta_u());
        assert!((p.rotation - a.rotation).norm() < 1e-12);
    }
}

proptest! {
    #[test]
    fn log_never_returns_nan_for_rotations(x in -4.0f64..4.0, y in -4.0f64..4.0, z in -4.0f64..4.0) {
        let r = so3::exp(&Vector3::new(x, y, z));
        let u = so3::log(&r);
        prop_assert!(u.iter().all(|v| v.is_finite()));
        prop_assert!(u.norm() <= std::f64::consts::PI + 1e-12);
        prop_assert!((so3::exp(&u) - r).norm() < 1e-9);
    }
}
