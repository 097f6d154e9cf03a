//! Interaction matrices against finite differences of the true motion (ground truth: move a
//! camera with a small constant screw through the exponential map and re-measure).

use nalgebra::{Matrix3, Vector2, Vector3, Vector6};
use proptest::prelude::*;
use viservo_control::interaction::{
    extended_lv_inverse, extended_lw, point_interaction, theta_u_interaction,
};
use viservo_control::law::law25d::{Features25d, Law25d, Law25dConfig};
use viservo_geometry::se3::exp_map_direct;
use viservo_geometry::{so3, Pose};

const H: f64 = 1e-6;

/// X in the camera frame after the camera moved with screw v for h seconds.
fn moved(x: &Vector3<f64>, v: &Vector6<f64>, h: f64) -> Vector3<f64> {
    exp_map_direct(v, h).inverse().transform_point(x)
}

fn screw(a: [f64; 6]) -> Vector6<f64> {
    Vector6::from_column_slice(&a)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// Malis eq. 47: d(x, y)/dt = L(x, y, Z) T.
    #[test]
    fn point_interaction_matches_finite_differences(
        px in -0.3f64..0.3, py in -0.3f64..0.3, pz in 0.3f64..2.0,
        v in proptest::array::uniform6(-1.0f64..1.0),
    ) {
        let x = Vector3::new(px, py, pz);
        let v = screw(v);
        let x1 = moved(&x, &v, H);
        let x0 = moved(&x, &v, -H);
        let fd = (Vector2::new(x1.x / x1.z, x1.y / x1.z) - Vector2::new(x0.x / x0.z, x0.y / x0.z)) / (2.0 * H);
        let l = point_interaction(x.x / x.z, x.y / x.z, x.z);
        prop_assert!((l * v - fd).norm() < 1e-6, "L v = {:?}, fd = {:?}", l * v, fd);
    }

    /// Malis eq. 57-58: d(x, y, log Z)/dt = (1/Z) L_v v + L_omega w.
    #[test]
    fn extended_coordinates_match_finite_differences(
        px in -0.3f64..0.3, py in -0.3f64..0.3, pz in 0.3f64..2.0,
        v in proptest::array::uniform6(-1.0f64..1.0),
    ) {
        let x = Vector3::new(px, py, pz);
        let v = screw(v);
        let pe = |p: Vector3<f64>| Vector3::new(p.x / p.z, p.y / p.z, p.z.ln());
        let fd = (pe(moved(&x, &v, H)) - pe(moved(&x, &v, -H))) / (2.0 * H);
        let (mx, my) = (x.x / x.z, x.y / x.z);
        // L_v^-1 is the inverse of L_v (eq. 56).
        let lv = extended_lv_inverse(mx, my).try_inverse().unwrap();
        let lin = Vector3::new(v[0], v[1], v[2]);
        let ang = Vector3::new(v[3], v[4], v[5]);
        let model = lv * lin / x.z + extended_lw(mx, my) * ang;
        prop_assert!((model - fd).norm() < 1e-6, "model {:?} fd {:?}", model, fd);
    }

    /// geometry-pitfalls.md item 1: L_w of theta-u(c*R_c), with c*R_c(t + h) = c*R_c exp(w h).
    #[test]
    fn theta_u_interaction_matches_finite_differences(
        axis in proptest::array::uniform3(-1.0f64..1.0),
        angle in 0.05f64..3.0,
        w in proptest::array::uniform3(-1.0f64..1.0),
    ) {
        let a = Vector3::from(axis);
        prop_assume!(a.norm() > 0.1);
        let tu = a.normalize() * angle;
        let r = so3::exp(&tu);
        let w = Vector3::from(w);
        let fd = (so3::log(&(r * so3::exp(&(w * H)))) - so3::log(&(r * so3::exp(&(w * -H))))) / (2.0 * H);
        let lw = theta_u_interaction(&tu);
        prop_assert!((lw * w - fd).norm() < 1e-5, "L_w w = {:?}, fd = {:?}", lw * w, fd);
    }
}

/// The "-theta/2" form of L_w belongs to the other convention and must fail the same check.
#[test]
fn the_other_theta_u_convention_fails_finite_differences() {
    let tu = Vector3::new(0.3, -0.5, 0.9);
    let r = so3::exp(&tu);
    let w = Vector3::new(0.2, 0.7, -0.4);
    let fd =
        (so3::log(&(r * so3::exp(&(w * H)))) - so3::log(&(r * so3::exp(&(w * -H))))) / (2.0 * H);
    let theta = tu.norm();
    let ux = so3::skew(&(tu / theta));
    let half = so3::sinc(theta / 2.0);
    let wrong: Matrix3<f64> = Matrix3::identity() - ux * (theta / 2.0)
        + ux * ux * (1.0 - so3::sinc(theta) / (half * half));
    assert!((theta_u_interaction(&tu) * w - fd).norm() < 1e-6);
    assert!((wrong * w - fd).norm() > 0.1);
}

/// With exact features and d-hat* = d*, the 2.5D screw makes d(p_e)/dt = -lambda (p_e - p_e*)
/// exactly (Malis eq. 63): checked by finite differences of the true motion.
#[test]
fn law25d_gives_exponential_decrease_of_extended_coordinates() {
    let cdmo = Pose::from_translation_theta_u(&Vector3::new(0.0, 0.0, 0.6), &Vector3::zeros());
    let cmo = Pose::from_translation_theta_u(
        &Vector3::new(0.1, 0.05, 0.85),
        &Vector3::new(0.3, -0.2, 0.7),
    );
    let p = Vector3::new(-0.1, -0.1, 0.0);
    let d_star = 0.6;
    let lambda = 0.7;
    let law = Law25d::new(Law25dConfig {
        gain: lambda,
        d_hat_star: d_star,
    })
    .unwrap();
    let f = Features25d::from_poses(&cmo, &cdmo, &p, d_star).unwrap();
    let out = law.compute(&f).unwrap();
    let at = |h: f64| {
        let c = exp_map_direct(&out.screw, h).inverse().compose(&cmo);
        Features25d::from_poses(&c, &cdmo, &p, d_star).unwrap()
    };
    let (f1, f0) = (at(H), at(-H));
    let dx = (f1.point - f0.point) / (2.0 * H);
    let dz = (f1.log_depth_ratio - f0.log_depth_ratio) / (2.0 * H);
    let dtu = (f1.theta_u - f0.theta_u) / (2.0 * H);
    let e = out.error;
    assert!(
        (dx - Vector2::new(e[0], e[1]) * -lambda).norm() < 1e-6,
        "dx {dx:?} e {e:?}"
    );
    assert!((dz + lambda * e[2]).abs() < 1e-6);
    assert!((dtu + f.theta_u * lambda).norm() < 1e-6);
}
