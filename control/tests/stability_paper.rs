//! Malis Sec. 4 against the numbers printed in the paper, and the conditions against a direct
//! numerical check of their definitions.

use nalgebra::{Matrix3, Vector3};
use viservo_control::stability::{
    analyze, d_ratio_interval_calibrated, g2, intrinsics_from_ratios, nu_interval, paper_examples,
    skew_bound_deg, StabilityInput,
};
use viservo_geometry::CameraIntrinsics;

fn calibrated(d_ratio: f64) -> StabilityInput {
    let k = CameraIntrinsics::new(800.0, 800.0, 320.0, 240.0, 0.0).unwrap();
    StabilityInput {
        camera: k,
        estimate: k,
        d_ratio,
        vision_angle: 20f64.to_radians(),
        normal: Vector3::z(),
    }
}

#[test]
fn eq94_reproduces_the_paper_for_a_20_degree_vision_angle() {
    let gamma = 20f64.to_radians().tan();
    assert!((gamma - 0.364).abs() < 1e-3);
    let [lo, hi] = d_ratio_interval_calibrated(gamma);
    assert_eq!(format!("{lo:.2} {hi:.2}"), "0.24 4.22");
    // And the general analysis reduces to it with perfect calibration.
    let r = analyze(&calibrated(1.0)).unwrap();
    let [l2, h2] = r.d_ratio_interval.unwrap();
    assert!(
        (l2 - lo).abs() < 1e-9 && (h2 - hi).abs() < 1e-9,
        "{l2} {h2}"
    );
    assert_eq!(
        (r.sigma, r.sigma1, r.sigma2, r.sigma_prime),
        (2.0, 2.0, 2.0, 1.0)
    );
}

#[test]
fn eq93_holds_exactly_inside_the_interval() {
    // (1 - nu)^2 g^2 < 4 nu (eq. 93) just inside each bound, and fails just outside.
    let gamma = 20f64.to_radians().tan();
    let [lo, hi] = d_ratio_interval_calibrated(gamma);
    let cond = |nu: f64| (1.0 - nu).powi(2) * g2(gamma) < 4.0 * nu;
    assert!(cond(lo * 1.001) && cond(hi * 0.999) && !cond(lo * 0.999) && !cond(hi * 1.001));
    assert!(analyze(&calibrated(hi * 0.999)).unwrap().theorem2_holds);
    assert!(!analyze(&calibrated(hi * 1.001)).unwrap().theorem2_holds);
}

#[test]
fn skew_bounds_of_section_4_2() {
    assert_eq!(skew_bound_deg(1.0, 1.0).round(), 63.0);
    assert_eq!(skew_bound_deg(5.0, 0.2).round(), 22.0);
    assert_eq!(skew_bound_deg(4.0 / 3.0, 0.75).round(), 56.0);
}

#[test]
fn fig12_example_theorem2_contains_the_corollary() {
    // a = b = 1.5, delta-phi = 5 deg, ||dp0|| = 0.0875 (the paper quotes 0.60 < nu < 1.26,
    // read from its Fig. 12; neither (81) as printed, which is empty here, nor (77), which
    // gives 0.59..1.35, reproduces both digits: see the report).
    let (camera, estimate) =
        intrinsics_from_ratios(1.5, 1.5, 5f64.to_radians(), (0.0875, 0.0)).unwrap();
    let r = analyze(&StabilityInput {
        camera,
        estimate,
        d_ratio: 1.0,
        vision_angle: 20f64.to_radians(),
        normal: Vector3::z(),
    })
    .unwrap();
    let [lo, hi] = r.nu_interval_theorem2.unwrap();
    assert!(lo > 0.5 && lo < 0.65 && hi > 1.2 && hi < 1.4, "{lo} {hi}");
    assert!(r.nu_interval.is_none() && !r.corollary_holds && r.theorem2_holds);
}

#[test]
fn nu_interval_matches_a_direct_scan_of_the_inequality() {
    for &(k, p, s) in &[
        (1.7, 0.0, 4.0),
        (3.2, 0.3, 2.5),
        (10.0, 0.8, 1.0),
        (0.5, 1.0, 3.0),
        (2.0, 1.5, 6.0),
    ] {
        let f = |nu: f64| k * (nu * p + (1.0 - nu).abs()).powi(2) < nu * s;
        let iv = nu_interval(k, p, s);
        let mut scan: Option<[f64; 2]> = None;
        for i in 1..200_000 {
            let nu = i as f64 * 1e-4;
            if f(nu) {
                scan = Some(match scan {
                    None => [nu, nu],
                    Some([lo, _]) => [lo, nu],
                });
            }
        }
        match (iv, scan) {
            (Some([a, b]), Some([c, d])) => {
                assert!((a - c).abs() < 2e-4, "k={k} p={p}: {a} vs {c}");
                assert!(b > 19.99 || (b - d).abs() < 2e-4, "k={k} p={p}: {b} vs {d}");
            }
            (None, None) => {}
            other => panic!("k={k} p={p} s={s}: {other:?}"),
        }
    }
}

#[test]
fn sigma_is_the_smallest_eigenvalue_of_the_symmetric_part() {
    let (camera, estimate) =
        intrinsics_from_ratios(0.7, 1.9, 12f64.to_radians(), (0.05, -0.03)).unwrap();
    let r = analyze(&StabilityInput {
        camera,
        estimate,
        d_ratio: 0.8,
        vision_angle: 0.3,
        normal: Vector3::new(0.1, 0.2, 1.0),
    })
    .unwrap();
    let d = Matrix3::from_row_slice(&r.delta_a.concat());
    let s = d.fixed_view::<2, 2>(0, 0) + d.fixed_view::<2, 2>(0, 0).transpose();
    assert!((s.symmetric_eigenvalues().min() - r.sigma).abs() < 1e-12);
    // The corollary is more restrictive than Theorem 2 (Appendix C).
    assert!(r.sigma3 <= r.sigma1 + 1e-12);
    if let (Some(c), Some(t)) = (r.nu_interval, r.nu_interval_theorem2) {
        assert!(c[0] >= t[0] - 1e-12 && c[1] <= t[1] + 1e-12);
    }
}

#[test]
fn bad_input_is_a_typed_error() {
    let mut i = calibrated(1.0);
    i.d_ratio = 0.0;
    assert!(analyze(&i).is_err());
    let mut i = calibrated(1.0);
    i.vision_angle = 100f64.to_radians();
    assert!(analyze(&i).is_err());
    let mut i = calibrated(1.0);
    i.normal = Vector3::zeros();
    assert!(analyze(&i).is_err());
}

#[test]
fn paper_examples_list_every_number() {
    let ex = paper_examples().unwrap();
    for e in &ex {
        eprintln!("{}: paper {} / computed {}", e.what, e.paper, e.computed);
    }
    assert!(ex.iter().any(|e| e.computed == "0.24 < d-hat*/d* < 4.22"));
    assert!(ex.iter().any(|e| e.computed.contains("63.4")));
}
