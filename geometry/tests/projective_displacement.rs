//! 4x4 projective displacements against known Euclidean motions (Ruf-Horaud Sec. 2.5-3).

#[path = "projective_support.rs"]
mod support;

use nalgebra::{Matrix4, Vector3, Vector4};
use proptest::prelude::*;
use support::*;
use viservo_geometry::projective::{
    estimate_displacement, normalize_displacement, DisplacementInvariants,
};
use viservo_geometry::{so3, GeometryError, Pose};

/// Scene points moved by `motion` (left camera frame) and reconstructed in the scene's frame.
fn moved_reconstruction(scene: &Scene, motion: &Pose) -> Vec<Vector4<f64>> {
    let moved: Vec<_> = scene
        .points
        .iter()
        .map(|x| motion.transform_point(x))
        .collect();
    scene.reconstruct(&moved, 0.0, 0)
}

/// A rotation about an axis through `centre`: X' = R (X - c) + c.
fn rotation_about(theta_u: Vector3<f64>, centre: Vector3<f64>) -> Pose {
    let r = so3::exp(&theta_u);
    Pose::new(r, centre - r * centre)
}

#[test]
fn dlt_recovers_the_similar_form_of_the_true_motion() {
    let scene = Scene::new(11, 12);
    let motion = Pose::new(
        so3::exp(&Vector3::new(0.1, -0.2, 0.3)),
        Vector3::new(0.05, -0.02, 0.1),
    );
    let h = estimate_displacement(&scene.recon, &moved_reconstruction(&scene, &motion)).unwrap();
    // Ruf-Horaud eq. 6: H = gamma S_E^-1 T S_E.
    let truth = scene.projective_motion(&motion);
    assert!(matrix_distance_up_to_scale(&h, &truth) < 1e-9);
    // Normalised: det = 1 and the real eigenvalue is +1.
    assert!((h.determinant() - 1.0).abs() < 1e-9);
    let inv = DisplacementInvariants::of(&h).unwrap();
    assert!(
        inv.rigidity_residual() < 1e-9,
        "residual {}",
        inv.rigidity_residual()
    );
    assert!((inv.gamma - 1.0).abs() < 1e-9);
    let theta = so3::angle(&motion.rotation);
    assert!((inv.cos_theta() - theta.cos()).abs() < 1e-9);
    assert_eq!(inv.rank(1e-7), 3, "general screw: rank(H/gamma - I) = 3");
}

#[test]
fn rank_of_h_minus_i_tells_translation_rotation_and_screw_apart() {
    let scene = Scene::new(5, 15);
    let cases = [
        (
            Pose::new(
                nalgebra::Matrix3::identity(),
                Vector3::new(0.1, 0.05, -0.08),
            ),
            1,
        ),
        (
            rotation_about(Vector3::new(0.0, 0.3, 0.1), Vector3::new(0.02, 0.0, 1.1)),
            2,
        ),
        // Rotation about x with a translation perpendicular to the axis is still a rotation
        // (about a shifted axis): rank 2. A component along the axis makes it a screw: rank 3.
        (
            Pose::new(
                so3::exp(&Vector3::new(0.2, 0.0, 0.0)),
                Vector3::new(0.0, 0.1, 0.0),
            ),
            2,
        ),
        (
            Pose::new(
                so3::exp(&Vector3::new(0.2, 0.0, 0.0)),
                Vector3::new(0.05, 0.1, 0.0),
            ),
            3,
        ),
    ];
    for (motion, rank) in cases {
        let h =
            estimate_displacement(&scene.recon, &moved_reconstruction(&scene, &motion)).unwrap();
        let inv = DisplacementInvariants::of(&h).unwrap();
        assert_eq!(
            inv.rank(1e-7),
            rank,
            "{motion:?}: singular values {:?}",
            inv.singular_values
        );
        assert!(inv.rigidity_residual() < 1e-9);
    }
    // A pure translation: characteristic polynomial (lambda - 1)^4 (Sec. 3: trace 4 gamma).
    let t = Pose::new(nalgebra::Matrix3::identity(), Vector3::new(0.0, 0.2, 0.1));
    let h = estimate_displacement(&scene.recon, &moved_reconstruction(&scene, &t)).unwrap();
    let inv = DisplacementInvariants::of(&h).unwrap();
    for (c, want) in inv.char_poly.iter().zip([4.0, 6.0, 4.0, 1.0]) {
        assert!((c - want).abs() < 1e-9, "{:?}", inv.char_poly);
    }
}

#[test]
fn a_general_projectivity_is_not_rigid() {
    let scene = Scene::new(9, 10);
    // An affine squash of the scene is a projectivity but no rigid motion.
    let squash = Matrix4::from_diagonal(&Vector4::new(1.0, 1.3, 0.8, 1.0));
    let moved: Vec<_> = scene
        .points
        .iter()
        .map(|x| {
            let y = squash * homogeneous(x);
            y.xyz() / y.w
        })
        .collect();
    let h = estimate_displacement(&scene.recon, &scene.reconstruct(&moved, 0.0, 0)).unwrap();
    let inv = DisplacementInvariants::of(&h).unwrap();
    assert!(
        inv.rigidity_residual() > 1e-3,
        "residual {}",
        inv.rigidity_residual()
    );
}

#[test]
fn dlt_rejects_bad_input() {
    let scene = Scene::new(2, 8);
    let r = &scene.recon;
    assert_eq!(
        estimate_displacement(&r[..4], &r[..4]),
        Err(GeometryError::TooFewPoints { needed: 5, got: 4 })
    );
    assert!(matches!(
        estimate_displacement(&r[..6], &r[..5]),
        Err(GeometryError::LengthMismatch { .. })
    ));
    let mut bad = r.clone();
    bad[3].z = f64::INFINITY;
    assert_eq!(
        estimate_displacement(&bad, r),
        Err(GeometryError::NotFinite { index: 3 })
    );
    // Coplanar points leave the 4x4 homography undetermined.
    let planar: Vec<_> = (0..9)
        .map(|i| {
            Vector3::new(
                -0.1 + 0.025 * i as f64,
                0.05 * ((i * 5) % 4) as f64,
                1.0 + 0.01 * i as f64,
            )
        })
        .collect();
    let m = scene.reconstruct(&planar, 0.0, 0);
    assert!(matches!(
        estimate_displacement(&m, &m),
        Err(GeometryError::Degenerate { .. })
    ));
    // A reflection has det < 0: not a displacement.
    let reflect = Matrix4::from_diagonal(&Vector4::new(-1.0, 1.0, 1.0, 1.0));
    assert!(matches!(
        normalize_displacement(&reflect),
        Err(GeometryError::ModelMismatch { .. })
    ));
    assert!(DisplacementInvariants::of(&Matrix4::zeros()).is_err());
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(40))]
    #[test]
    fn every_rigid_motion_gives_a_rigid_projective_displacement(
        seed in 0u64..1000,
        rx in -0.5f64..0.5, ry in -0.5f64..0.5, rz in -0.5f64..0.5,
        tx in -0.2f64..0.2, ty in -0.2f64..0.2, tz in -0.2f64..0.2,
        n in 5usize..40,
    ) {
        let scene = Scene::new(seed, n.max(8));
        let motion = Pose::new(so3::exp(&Vector3::new(rx, ry, rz)), Vector3::new(tx, ty, tz));
        let h = estimate_displacement(&scene.recon, &moved_reconstruction(&scene, &motion)).unwrap();
        prop_assert!(matrix_distance_up_to_scale(&h, &scene.projective_motion(&motion)) < 1e-7);
        let inv = DisplacementInvariants::of(&h).unwrap();
        prop_assert!(inv.rigidity_residual() < 1e-7, "residual {}", inv.rigidity_residual());
        prop_assert!((inv.cos_theta() - so3::angle(&motion.rotation).cos()).abs() < 1e-7);
    }
}
