//! IBVS (Malis eq. 46-49): the pseudo-inverse solve against a direct least-squares solution,
//! convergence with each interaction matrix from a small displacement, and bad input.

use nalgebra::{DMatrix, DVector, Vector2, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use viservo_control::interaction::point_interaction;
use viservo_control::law::ibvs::{Ibvs, IbvsConfig, IbvsDepth, InteractionAt};
use viservo_geometry::se3::exp_map_direct;
use viservo_geometry::Pose;

fn square() -> Vec<Vector3<f64>> {
    vec![
        Vector3::new(-0.1, -0.1, 0.0),
        Vector3::new(0.1, -0.1, 0.0),
        Vector3::new(0.1, 0.1, 0.0),
        Vector3::new(-0.1, 0.1, 0.0),
    ]
}

fn project(pose: &Pose, pts: &[Vector3<f64>]) -> (Vec<Vector2<f64>>, Vec<f64>) {
    pts.iter()
        .map(|p| {
            let x = pose.transform_point(p);
            (Vector2::new(x.x / x.z, x.y / x.z), x.z)
        })
        .unzip()
}

#[test]
fn screw_is_minus_lambda_pseudo_inverse_times_error() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for _ in 0..50 {
        let n = rng.gen_range(3..12);
        let des: Vec<Vector2<f64>> = (0..n)
            .map(|_| Vector2::new(rng.gen_range(-0.3..0.3), rng.gen_range(-0.3..0.3)))
            .collect();
        let cur: Vec<Vector2<f64>> = des
            .iter()
            .map(|d| d + Vector2::new(rng.gen_range(-0.05..0.05), rng.gen_range(-0.05..0.05)))
            .collect();
        let z: Vec<f64> = (0..n).map(|_| rng.gen_range(0.4..2.0)).collect();
        let law = Ibvs::new(
            IbvsConfig {
                gain: 0.7,
                interaction: InteractionAt::Current,
                depth: IbvsDepth::PerPoint,
            },
            &des,
            None,
        )
        .unwrap();
        let out = law.compute(&cur, Some(&z)).unwrap();
        // Direct: stack L (2N x 6) and solve with nalgebra's SVD pseudo-inverse.
        let mut l = DMatrix::zeros(2 * n, 6);
        let mut e = DVector::zeros(2 * n);
        for i in 0..n {
            l.fixed_view_mut::<2, 6>(2 * i, 0)
                .copy_from(&point_interaction(cur[i].x, cur[i].y, z[i]));
            e[2 * i] = cur[i].x - des[i].x;
            e[2 * i + 1] = cur[i].y - des[i].y;
        }
        let v = l.pseudo_inverse(1e-12).unwrap() * e * -0.7;
        for k in 0..6 {
            assert!(
                (v[k] - out.screw[k]).abs() < 1e-8 * (1.0 + v.norm()),
                "{v} vs {}",
                out.screw
            );
        }
    }
}

#[test]
fn every_interaction_choice_converges_from_a_small_displacement() {
    let pts = square();
    let cdmo = Pose::from_translation_theta_u(&Vector3::new(0.0, 0.0, 0.75), &Vector3::zeros());
    let (des, zd) = project(&cdmo, &pts);
    for at in [
        InteractionAt::Current,
        InteractionAt::Desired,
        InteractionAt::Mean,
    ] {
        for depth in [IbvsDepth::Constant(0.75), IbvsDepth::PerPoint] {
            let law = Ibvs::new(
                IbvsConfig {
                    gain: 0.5,
                    interaction: at,
                    depth,
                },
                &des,
                Some(&zd),
            )
            .unwrap();
            let mut cmo = Pose::from_translation_theta_u(
                &Vector3::new(0.05, -0.03, 0.85),
                &Vector3::new(0.1, -0.1, 0.3),
            );
            for _ in 0..800 {
                let (cur, z) = project(&cmo, &pts);
                let out = law.compute(&cur, Some(&z)).unwrap();
                cmo = exp_map_direct(&out.screw, 0.04).inverse().compose(&cmo);
            }
            let end = cdmo.compose(&cmo.inverse());
            assert!(end.translation.norm() < 1e-4, "{at:?} {depth:?}: {end:?}");
        }
    }
}

#[test]
fn bad_input_is_a_typed_error() {
    let des = vec![
        Vector2::new(0.0, 0.0),
        Vector2::new(0.1, 0.0),
        Vector2::new(0.0, 0.1),
        Vector2::new(0.1, 0.1),
    ];
    let cfg = IbvsConfig {
        gain: 0.5,
        interaction: InteractionAt::Current,
        depth: IbvsDepth::Constant(1.0),
    };
    assert!(Ibvs::new(cfg, &des[..2], None).is_err());
    assert!(Ibvs::new(IbvsConfig { gain: 0.0, ..cfg }, &des, None).is_err());
    assert!(Ibvs::new(
        IbvsConfig {
            depth: IbvsDepth::Constant(-1.0),
            ..cfg
        },
        &des,
        None
    )
    .is_err());
    // Desired matrix with per-point depths needs the desired depths.
    assert!(Ibvs::new(
        IbvsConfig {
            interaction: InteractionAt::Desired,
            depth: IbvsDepth::PerPoint,
            ..cfg
        },
        &des,
        None
    )
    .is_err());
    let law = Ibvs::new(cfg, &des, None).unwrap();
    let mut cur = des.clone();
    assert!(law.compute(&cur[..3], None).is_err());
    cur[1].x = f64::NAN;
    assert!(law.compute(&cur, None).is_err());
    let per_point = Ibvs::new(
        IbvsConfig {
            depth: IbvsDepth::PerPoint,
            ..cfg
        },
        &des,
        None,
    )
    .unwrap();
    assert!(per_point.compute(&des, None).is_err());
    assert!(per_point
        .compute(&des, Some(&[1.0, -1.0, 1.0, 1.0]))
        .is_err());
}
