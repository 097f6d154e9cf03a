//! The 2.5D law (Malis eq. 63) against ground truth: the straight image line of the control
//! point tells the right sign of the L_omega coupling from the wrong one
//! (geometry-pitfalls.md item 2), and the rotation follows the geodesic.

use nalgebra::{Vector2, Vector3, Vector6};
use viservo_control::interaction::{extended_lv_inverse, extended_lw};
use viservo_control::law::law25d::{Features25d, Law25d, Law25dConfig};
use viservo_control::law::pbvs::{Pbvs, PbvsConfig};
use viservo_geometry::se3::exp_map_direct;
use viservo_geometry::{so3, Pose};

const F: f64 = 800.0;

fn poses() -> (Pose, Pose) {
    // ~50 deg and 30 cm (the scenario law25d_generic_truth).
    let cdmo = Pose::from_translation_theta_u(&Vector3::new(0.0, 0.0, 0.6), &Vector3::zeros());
    let cmo = Pose::from_translation_theta_u(
        &Vector3::new(0.091, 0.0784, 0.8803),
        &Vector3::new(-0.1519, 0.1519, -0.7596),
    );
    (cmo, cdmo)
}

/// Runs a truth-fed loop; returns the largest distance (px) of the control point from the
/// segment between its start and its goal, and the final error norm.
fn run(flip_coupling: bool, d_hat: f64, dt: f64, steps: usize) -> (f64, f64) {
    let (mut cmo, cdmo) = poses();
    let p = Vector3::new(-0.1, -0.1, 0.0);
    let d_star = 0.6;
    let lambda = 0.5;
    let law = Law25d::new(Law25dConfig {
        gain: lambda,
        d_hat_star: d_hat,
    })
    .unwrap();
    let start = Features25d::from_poses(&cmo, &cdmo, &p, d_star).unwrap();
    let (a, b) = (start.point * F, start.point_star * F);
    let mut dev: f64 = 0.0;
    let mut err = f64::NAN;
    for _ in 0..steps {
        let f = Features25d::from_poses(&cmo, &cdmo, &p, d_star).unwrap();
        let out = law.compute(&f).unwrap();
        let mut v = out.screw;
        if flip_coupling {
            // v = Z-hat L_v^-1 (-lambda e_p + L_omega w): the other sign of the coupling.
            let (x, y) = (f.point.x, f.point.y);
            let ep = Vector3::new(out.error[0], out.error[1], out.error[2]);
            let w = Vector3::new(v[3], v[4], v[5]);
            let lin = extended_lv_inverse(x, y)
                * (ep * -lambda + extended_lw(x, y) * w)
                * (d_hat * f.rho);
            v = Vector6::new(lin.x, lin.y, lin.z, w.x, w.y, w.z);
        }
        err = out.error_norm;
        let q = f.point * F;
        let ab = b - a;
        let t = ((q - a).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0);
        dev = dev.max((q - (a + ab * t)).norm());
        cmo = exp_map_direct(&v, dt).inverse().compose(&cmo);
    }
    (dev, err)
}

#[test]
fn correct_coupling_sign_keeps_the_control_point_on_a_straight_line() {
    let (dev, err) = run(false, 0.6, 0.004, 5000);
    assert!(dev < 1.0, "deviation {dev} px");
    assert!(err < 1e-3);
}

#[test]
fn flipped_coupling_sign_converges_but_bends_the_line() {
    let (dev, err) = run(true, 0.6, 0.004, 5000);
    eprintln!("flipped coupling: deviation {dev:.1} px");
    assert!(
        err < 1e-3,
        "the wrong law still converges (that is the pitfall)"
    );
    assert!(dev > 20.0, "deviation {dev} px");
}

#[test]
fn discrete_integration_bends_the_line_by_order_lambda_dt() {
    let (coarse, _) = run(false, 0.6, 0.04, 500);
    let (fine, _) = run(false, 0.6, 0.004, 5000);
    assert!(
        coarse > fine * 5.0 && coarse < 5.0,
        "coarse {coarse}, fine {fine}"
    );
}

#[test]
fn wrong_depth_estimate_bends_the_line_but_converges() {
    let (dev, err) = run(false, 0.3, 0.004, 8000);
    assert!(err < 1e-3);
    assert!(dev > 1.0, "d-hat* = d*/2 must not look exact: {dev}");
}

#[test]
fn rotation_follows_the_geodesic() {
    // theta-u(c*R_c) keeps its axis: w = -lambda theta-u and L_w theta-u = theta-u.
    let (mut cmo, cdmo) = poses();
    let p = Vector3::new(-0.1, -0.1, 0.0);
    let law = Law25d::new(Law25dConfig {
        gain: 0.5,
        d_hat_star: 0.6,
    })
    .unwrap();
    let tu0 = Features25d::from_poses(&cmo, &cdmo, &p, 0.6)
        .unwrap()
        .theta_u;
    for _ in 0..200 {
        let f = Features25d::from_poses(&cmo, &cdmo, &p, 0.6).unwrap();
        let axis_err = f.theta_u.normalize().cross(&tu0.normalize()).norm();
        assert!(axis_err < 1e-9, "axis drift {axis_err}");
        let out = law.compute(&f).unwrap();
        cmo = exp_map_direct(&out.screw, 0.04).inverse().compose(&cmo);
    }
}

#[test]
fn pbvs_moves_the_optical_centre_on_a_straight_line() {
    let (mut cmo, cdmo) = poses();
    let law = Pbvs::new(PbvsConfig { gain: 0.5 }).unwrap();
    let c0 = cdmo.compose(&cmo.inverse()).translation;
    for _ in 0..700 {
        let cdmc = cdmo.compose(&cmo.inverse());
        let dev = cdmc.translation.cross(&c0.normalize()).norm();
        // The exponential map applies v in the rotating frame: O(dt^2) bending per step (under 0.1% of the path).
        assert!(dev < 1e-3 * c0.norm(), "centre left the line by {dev} m");
        let out = law.compute(&cdmc).unwrap();
        cmo = exp_map_direct(&out.screw, 0.04).inverse().compose(&cmo);
    }
    let end = cdmo.compose(&cmo.inverse());
    assert!(end.translation.norm() < 1e-3 && so3::angle(&end.rotation) < 1e-3);
}

#[test]
fn law25d_rejects_bad_input() {
    assert!(Law25d::new(Law25dConfig {
        gain: 0.0,
        d_hat_star: 0.5
    })
    .is_err());
    assert!(Law25d::new(Law25dConfig {
        gain: 1.0,
        d_hat_star: f64::NAN
    })
    .is_err());
    let law = Law25d::new(Law25dConfig {
        gain: 1.0,
        d_hat_star: 0.5,
    })
    .unwrap();
    let mut f = Features25d {
        point: Vector2::new(0.1, 0.0),
        point_star: Vector2::zeros(),
        log_depth_ratio: 0.0,
        rho: 1.0,
        theta_u: Vector3::zeros(),
    };
    assert!(law.compute(&f).is_ok());
    f.rho = -1.0;
    assert!(law.compute(&f).is_err());
    f.rho = 1.0;
    f.point.x = f64::NAN;
    assert!(law.compute(&f).is_err());
}
