//! PUMA 560 forward kinematics and Jacobians against known values and finite differences.

use nalgebra::{Vector3, Vector6};
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use viservo_control::arm::{
    damped_inverse, forward, jacobian, smallest_singular_value, Arm, DLS_MAX_DAMPING,
    DLS_THRESHOLD, PUMA560_LIMITS,
};
use viservo_geometry::se3::exp_map_direct;
use viservo_geometry::{so3, Pose};

#[test]
fn zero_configuration_matches_the_published_model() {
    // Corke's p560.fkine(qz): translation (0.4521, -0.15005, 0.4318), identity rotation.
    let p = forward(&[0.0; 6]);
    assert!((p.translation - Vector3::new(0.4521, -0.15005, 0.4318)).norm() < 1e-12);
    assert!((p.rotation - nalgebra::Matrix3::identity()).norm() < 1e-12);
}

#[test]
fn limits_are_checked_and_normalised() {
    let arm = Arm::puma560();
    assert!(arm.check_limits(&[0.0; 6]).is_ok());
    let mut q = [0.0; 6];
    q[4] = 101f64.to_radians();
    assert!(arm.check_limits(&q).is_err());
    q[4] = PUMA560_LIMITS[4].1;
    assert!((arm.normalized(&q)[4] - 1.0).abs() < 1e-12);
    assert!(arm
        .check_limits(&[f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0])
        .is_err());
    assert!(Arm::by_name("ur5").is_err());
}

fn joints() -> impl Strategy<Value = [f64; 6]> {
    let l = PUMA560_LIMITS;
    (
        l[0].0..l[0].1,
        l[1].0..l[1].1,
        l[2].0..l[2].1,
        l[3].0..l[3].1,
        l[4].0..l[4].1,
        l[5].0..l[5].1,
    )
        .prop_map(|(a, b, c, d, e, f)| [a, b, c, d, e, f])
}

proptest! {
    /// The base-frame Jacobian is the derivative of the forward kinematics.
    #[test]
    fn jacobian_matches_finite_differences(q in joints()) {
        let j = jacobian(&q);
        let h = 1e-6;
        for i in 0..6 {
            let (mut qp, mut qm) = (q, q);
            qp[i] += h;
            qm[i] -= h;
            let (fp, fm) = (forward(&qp), forward(&qm));
            let v = (fp.translation - fm.translation) / (2.0 * h);
            let w = so3::log(&(fp.rotation * fm.rotation.transpose())) / (2.0 * h);
            let col = j.column(i);
            prop_assert!((Vector3::new(col[0], col[1], col[2]) - v).norm() < 1e-6);
            prop_assert!((Vector3::new(col[3], col[4], col[5]) - w).norm() < 1e-6);
        }
    }

    /// joint_velocity inverts the camera Jacobian: moving the joints by q-dot dt moves the
    /// camera by exp(v dt) (in its own frame).
    #[test]
    fn camera_screw_round_trip(q in joints(), v in prop::array::uniform6(-0.2f64..0.2)) {
        let arm = Arm::puma560();
        let e_m_c = Pose::from_translation_theta_u(&Vector3::new(0.0, 0.05, 0.1), &Vector3::new(0.0, 0.0, 0.3));
        let v = Vector6::from_column_slice(&v);
        let jc = arm.camera_jacobian(&q, &e_m_c);
        prop_assume!(jc.determinant().abs() > 1e-3);
        let qdot = arm.joint_velocity(&q, &e_m_c, &v).unwrap();
        // Near a singularity q-dot is large and the step's second-order term grows with
        // |q-dot dt|^2: keep the joint step at 1e-6 rad and judge the camera motion against
        // its own first-order size, so a wrong inverse (an O(1) relative error) still fails.
        let dt = 1e-6 / qdot.amax().max(1.0);
        let mut q2 = q;
        for i in 0..6 { q2[i] += qdot[i] * dt; }
        let c1 = arm.forward(&q).compose(&e_m_c);
        let c2 = arm.forward(&q2).compose(&e_m_c);
        let expected = c1.compose(&exp_map_direct(&v, dt));
        let motion = v.norm() * dt;
        prop_assert!((c2.translation - expected.translation).norm() < 1e-3 * motion + 1e-14);
        prop_assert!(so3::distance(&c2.rotation, &expected.rotation) < 1e-3 * motion + 1e-14);
    }
}

/// Camera mount of the tests below: 10 cm along the tool axis, tilted.
fn mount() -> Pose {
    Pose::from_translation_theta_u(&Vector3::new(0.0, 0.02, 0.1), &Vector3::new(0.5, 0.0, 0.1))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// Away from singularities the damped inverse is the inverse; everywhere J J^+ J = J up to
    /// the damping, and its norm is bounded by 1 / (2 lambda_min) near a singularity.
    #[test]
    fn damped_inverse_is_the_inverse_away_from_singularities(q in joints()) {
        let arm = Arm::puma560();
        let j = arm.camera_jacobian(&q, &mount());
        let pinv = damped_inverse(&j);
        let s_min = smallest_singular_value(&j);
        if s_min >= DLS_THRESHOLD {
            let inv = j.try_inverse().unwrap();
            prop_assert!((pinv - inv).norm() < 1e-6 * inv.norm().max(1.0));
        }
        // The largest singular value of J^+ is s / (s^2 + lambda^2) <= 1 / s_min when
        // undamped, and never above 1 / (2 lambda) when damped.
        let bound = if s_min >= DLS_THRESHOLD {
            1.0 / s_min
        } else {
            (1.0 / s_min).min(1.0 / (2.0 * (DLS_MAX_DAMPING * DLS_MAX_DAMPING
                * (1.0 - (s_min / DLS_THRESHOLD).powi(2))).sqrt()))
        };
        prop_assert!(pinv.singular_values().max() <= bound * (1.0 + 1e-9));
    }

    /// Inverse kinematics from a perturbed posture recovers a posture whose camera is at the
    /// target pose (ground truth: forward kinematics of a random posture).
    #[test]
    fn camera_ik_reaches_the_camera_pose_of_a_posture(q in joints(), seed in any::<u64>()) {
        let arm = Arm::puma560();
        let e_m_c = mount();
        let j = arm.camera_jacobian(&q, &e_m_c);
        prop_assume!(smallest_singular_value(&j) > 0.05);
        let target = arm.camera_pose(&q, &e_m_c);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut start = q;
        for v in start.iter_mut() {
            *v += rng.gen_range(-0.1..0.1);
        }
        let sol = arm.camera_ik(&start, &e_m_c, &target, 1e-10, 100).unwrap();
        let rest = arm.camera_pose(&sol, &e_m_c).inverse().compose(&target);
        prop_assert!(rest.translation.norm() < 1e-10);
        prop_assert!(so3::angle(&rest.rotation) < 1e-10);
    }
}

#[test]
fn camera_ik_refuses_a_pose_out_of_reach() {
    let arm = Arm::puma560();
    let far = Pose::from_translation_theta_u(&Vector3::new(2.0, 0.0, 0.0), &Vector3::zeros());
    let r = arm.camera_ik(&[0.0; 6], &mount(), &far, 1e-9, 200);
    assert!(matches!(
        r,
        Err(viservo_control::ControlError::Singular { .. })
    ));
}
