//! Pinhole camera with skew: pixel <-> normalised round trips, K and K^-1, validation.

use nalgebra::{Matrix3, Vector2, Vector3};
use proptest::prelude::*;
use viservo_geometry::{CameraIntrinsics, GeometryError};

fn cam() -> CameraIntrinsics {
    CameraIntrinsics::new(812.5, 795.0, 321.7, 238.2, 3.5).unwrap()
}

#[test]
fn pixel_normalized_round_trip_with_skew_matches_k() {
    let c = cam();
    let k = c.matrix();
    let k_inv = c.inverse_matrix();
    assert!((k * k_inv - Matrix3::identity()).norm() < 1e-15);
    assert!((k_inv - k.try_inverse().unwrap()).norm() < 1e-15);
    for &(u, v) in &[(0.0, 0.0), (640.0, 480.0), (321.7, 238.2), (-50.0, 1000.0)] {
        let p = Vector2::new(u, v);
        let m = c.pixel_to_normalized(&p);
        let mh = k_inv * Vector3::new(u, v, 1.0);
        assert!((m - Vector2::new(mh.x, mh.y)).norm() < 1e-15);
        assert!((c.normalized_to_pixel(&m) - p).norm() < 1e-12);
    }
    // The skew shifts u by skew * y: a point on the principal row is unaffected.
    let m = c.pixel_to_normalized(&Vector2::new(400.0, 238.2));
    assert!(m.y.abs() < 1e-15 && (m.x - (400.0 - 321.7) / 812.5).abs() < 1e-15);
}

#[test]
fn project_rejects_points_behind_and_matches_k() {
    let c = cam();
    let x = Vector3::new(0.1, -0.2, 1.5);
    let p = c.project(&x).unwrap();
    let ph = c.matrix() * x;
    assert!((p - Vector2::new(ph.x / ph.z, ph.y / ph.z)).norm() < 1e-12);
    assert!(c.project(&Vector3::new(0.1, 0.1, 0.0)).is_none());
    assert!(c.project(&Vector3::new(0.1, 0.1, -1.0)).is_none());
    assert!(c.project(&Vector3::new(f64::NAN, 0.1, 1.0)).is_none());
}

#[test]
fn invalid_intrinsics_are_typed_errors() {
    for (fx, fy, cx) in [
        (0.0, 800.0, 320.0),
        (-1.0, 800.0, 320.0),
        (800.0, f64::NAN, 320.0),
        (800.0, 800.0, f64::INFINITY),
    ] {
        assert!(matches!(
            CameraIntrinsics::new(fx, fy, cx, 240.0, 0.0),
            Err(GeometryError::InvalidIntrinsics { .. })
        ));
    }
    let mut k = cam().matrix();
    assert_eq!(CameraIntrinsics::from_matrix(&k).unwrap(), cam());
    k[(2, 0)] = 0.1;
    assert!(CameraIntrinsics::from_matrix(&k).is_err());
    let mut k = cam().matrix();
    k[(2, 2)] = 2.0;
    assert!(CameraIntrinsics::from_matrix(&k).is_err());
}

proptest! {
    #[test]
    fn round_trip_for_any_valid_camera(
        fx in 50.0f64..3000.0, fy in 50.0f64..3000.0, cx in -100.0f64..1000.0,
        cy in -100.0f64..1000.0, skew in -20.0f64..20.0, u in -2000.0f64..2000.0, v in -2000.0f64..2000.0,
    ) {
        let c = CameraIntrinsics::new(fx, fy, cx, cy, skew).unwrap();
        let p = Vector2::new(u, v);
        prop_assert!((c.normalized_to_pixel(&c.pixel_to_normalized(&p)) - p).norm() < 1e-9);
        prop_assert!((c.matrix() * c.inverse_matrix() - Matrix3::identity()).norm() < 1e-12);
    }
}
