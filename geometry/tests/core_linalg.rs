//! Hartley normalisation, the Givens/Jacobi null-space solver and the 3x3 Jacobi SVD,
//! against nalgebra's dynamic SVD of the stacked matrix and against known null vectors.

use nalgebra::{DMatrix, Matrix3, SVector, Vector2, Vector3};
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use viservo_geometry::linalg::{
    apply_similarity, certified_null_vector_gram, exact_null_vector_gram, hartley_normalization,
    invert_similarity, solve_separated_gram, svd3, symmetric3_eigenvalues, unit_vector,
    GramNullVector, NormalEquations, NullSpace,
};
use viservo_geometry::GeometryError;

#[test]
fn hartley_normalization_centres_and_scales() {
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    for n in [1usize, 2, 5, 50, 256] {
        let pts: Vec<Vector2<f64>> = (0..n)
            .map(|_| Vector2::new(rng.gen_range(-3.0..5.0), rng.gen_range(100.0..101.0)))
            .collect();
        if n == 1 {
            assert!(matches!(
                hartley_normalization(&pts),
                Err(GeometryError::Degenerate { .. })
            ));
            continue;
        }
        let t = hartley_normalization(&pts).unwrap();
        let q: Vec<Vector2<f64>> = pts.iter().map(|p| apply_similarity(&t, p)).collect();
        let c = q.iter().sum::<Vector2<f64>>() / n as f64;
        let mean = q.iter().map(|p| p.norm()).sum::<f64>() / n as f64;
        assert!(c.norm() < 1e-12);
        assert!((mean - 2f64.sqrt()).abs() < 1e-12);
        assert!((invert_similarity(&t) * t - Matrix3::identity()).norm() < 1e-12);
    }
    assert!(matches!(
        hartley_normalization(&[]),
        Err(GeometryError::TooFewPoints { .. })
    ));
    let same = [Vector2::new(1.0, 2.0); 4];
    assert!(matches!(
        hartley_normalization(&same),
        Err(GeometryError::Degenerate { .. })
    ));
    let bad = [Vector2::new(1.0, 2.0), Vector2::new(f64::NAN, 0.0)];
    assert_eq!(
        hartley_normalization(&bad),
        Err(GeometryError::NotFinite { index: 1 })
    );
}

/// A rows x C matrix with a planted spectrum: singular values log-spaced from 1 down to 1e-3
/// and a smallest one a random fraction (at most half) of the next, as in an estimation
/// problem with a determined solution.
fn planted<const C: usize>(rng: &mut ChaCha8Rng, rows: usize) -> DMatrix<f64> {
    let q = |rng: &mut ChaCha8Rng, n: usize, k: usize| {
        DMatrix::<f64>::from_fn(n, k, |_, _| rng.gen_range(-1.0..1.0))
            .qr()
            .q()
    };
    let u = q(rng, rows, C);
    let v = q(rng, C, C);
    let mut s = DMatrix::<f64>::zeros(C, C);
    for i in 0..C - 1 {
        s[(i, i)] = 10f64.powf(-3.0 * i as f64 / (C - 2).max(1) as f64);
    }
    s[(C - 1, C - 1)] = 1e-3 * rng.gen_range(0.0..0.5) * if rng.gen_bool(0.2) { 0.0 } else { 1.0 };
    u * s * v.transpose()
}

fn compare_with_dynamic_svd<const C: usize>(a: &DMatrix<f64>) {
    let rows = a.nrows();
    let mut ns = NullSpace::<C>::new();
    for i in 0..rows {
        let row = SVector::<f64, C>::from_fn(|j, _| a[(i, j)]);
        ns.push_row(&row);
    }
    assert_eq!(ns.rows(), rows);
    let got = ns.solve().unwrap();
    let svd = a.clone().svd(false, true);
    let mut sv: Vec<(f64, usize)> = svd.singular_values.iter().copied().zip(0..).collect();
    sv.sort_by(|x, y| x.0.total_cmp(&y.0));
    let (smin, imin) = sv[0];
    let top = sv[C - 1].0;
    assert!(
        (got.smallest - smin).abs() < 1e-13 * top,
        "smallest {} vs {}",
        got.smallest,
        smin
    );
    // Rank-test estimates: within 5% of s2 and of s_max (planted spectra are separated).
    assert!(
        (got.second - sv[1].0).abs() < 5e-2 * sv[1].0,
        "second {} vs {}",
        got.second,
        sv[1].0
    );
    assert!((got.largest - top).abs() < 5e-2 * top);
    let v = svd.v_t.unwrap().row(imin).transpose();
    let dot = got
        .vector
        .iter()
        .zip(v.iter())
        .map(|(x, y)| x * y)
        .sum::<f64>()
        .abs();
    // Same direction (sign free), to the conditioning of the smallest singular value.
    assert!(1.0 - dot < 1e-14, "dot {dot}");
    assert!((got.vector.norm() - 1.0).abs() < 1e-14);
}

#[test]
fn null_space_matches_svd_of_stacked_matrix() {
    let mut rng = ChaCha8Rng::seed_from_u64(22);
    for _ in 0..30 {
        let extra = rng.gen_range(0..200);
        compare_with_dynamic_svd::<3>(&planted::<3>(&mut rng, 3 + extra));
        compare_with_dynamic_svd::<6>(&planted::<6>(&mut rng, 6 + extra));
        compare_with_dynamic_svd::<7>(&planted::<7>(&mut rng, 7 + extra));
        compare_with_dynamic_svd::<9>(&planted::<9>(&mut rng, 9 + extra));
        compare_with_dynamic_svd::<12>(&planted::<12>(&mut rng, 12 + extra));
        compare_with_dynamic_svd::<16>(&planted::<16>(&mut rng, 16 + extra));
    }
}

#[test]
fn null_space_of_unstructured_data_is_a_least_squares_answer() {
    // Dense random rows: s1 and s2 can be close, where no vector is well determined; the
    // answer must still be a unit vector whose residual is the smallest singular value.
    let mut rng = ChaCha8Rng::seed_from_u64(25);
    for _ in 0..50 {
        let rows = rng.gen_range(9..100);
        let a = DMatrix::<f64>::from_fn(rows, 9, |_, _| rng.gen_range(-1.0..1.0));
        let mut ns = NullSpace::<9>::new();
        for i in 0..rows {
            ns.push_row(&SVector::<f64, 9>::from_fn(|j, _| a[(i, j)]));
        }
        let got = ns.solve().unwrap();
        let mut sv: Vec<f64> = a
            .clone()
            .svd(false, false)
            .singular_values
            .iter()
            .copied()
            .collect();
        sv.sort_by(f64::total_cmp);
        let residual = (&a * nalgebra::DVector::from_column_slice(got.vector.as_slice())).norm();
        assert!((residual - got.smallest).abs() < 1e-12 * sv[8]);
        // Slow inverse iteration hands over to the Jacobi SVD: the residual is s1 exactly.
        assert!(
            (residual - sv[0]).abs() <= 1e-12 * sv[8],
            "residual {residual} vs s1 {}",
            sv[0]
        );
        assert!(got.second >= sv[1] * (1.0 - 1e-9) && got.second <= sv[2] * (1.0 + 5e-2));
    }
}

/// `solve_separated_with_residual`: the residual ||A x|| / ||A||_F is the smallest singular
/// value over the Frobenius norm (planted spectra, against nalgebra's SVD), ~eps when the
/// null vector is exact (a fifth of the draws), and the vector and flag are
/// `solve_separated`'s.
#[test]
fn null_vector_residual_is_the_smallest_singular_value() {
    let mut rng = ChaCha8Rng::seed_from_u64(29);
    let mut exact = 0;
    for _ in 0..40 {
        let rows = 7 + rng.gen_range(0..60);
        let a = planted::<7>(&mut rng, rows);
        let mut ns = NullSpace::<7>::new();
        for i in 0..a.nrows() {
            ns.push_row(&SVector::<f64, 7>::from_fn(|j, _| a[(i, j)]));
        }
        let (x, separated, residual) = ns.solve_separated_with_residual(1e-4).unwrap();
        assert_eq!((x, separated), ns.solve_separated(1e-4).unwrap());
        let sv = a.clone().svd(false, false).singular_values;
        let smin = sv.iter().copied().fold(f64::INFINITY, f64::min);
        let want = smin / a.norm();
        if smin < 1e-14 * a.norm() {
            assert!(residual < 1e-14, "exact null vector, residual {residual:e}");
            exact += 1;
        } else {
            assert!(
                (residual - want).abs() <= 1e-6 * want,
                "{residual:e} vs {want:e}"
            );
        }
    }
    assert!(exact > 0, "no exact draw");
}

/// The normal-matrix entry of `solve_separated_gram` against the QR of the same rows on
/// planted spectra (sigma_1 = 1 down to sigma_6 = 1e-3, sigma_7 below): the same gap
/// decision, and the null vector within the squared conditioning eps / sigma_6^2 (~1e-10);
/// `certified_null_vector_gram` gives that vector only where the QR separates.
#[test]
fn null_vector_from_the_normal_matrix_matches_the_qr() {
    let mut rng = ChaCha8Rng::seed_from_u64(23);
    let (mut certified, mut refused) = (0, 0);
    for _ in 0..40 {
        let rows = 7 + rng.gen_range(0..100);
        let a = planted::<7>(&mut rng, rows);
        let mut ns = NullSpace::<7>::new();
        let mut g = [[0.0; 7]; 7];
        for i in 0..a.nrows() {
            ns.push_row(&SVector::<f64, 7>::from_fn(|j, _| a[(i, j)]));
            for (j, gj) in g.iter_mut().enumerate() {
                for (k, gjk) in gj.iter_mut().enumerate() {
                    *gjk += a[(i, j)] * a[(i, k)];
                }
            }
        }
        for ratio in [1e-4, 1e-2] {
            let (want, want_separated) = ns.solve_separated(ratio).unwrap();
            let (got, got_separated) = solve_separated_gram(&g, ratio).unwrap();
            assert_eq!(got_separated, want_separated, "ratio {ratio}");
            let err = (got - want).norm().min((got + want).norm());
            assert!(err < 1e-9, "{err:e}");
            // The certificate alone: never a vector the QR would not separate, the same one.
            match certified_null_vector_gram(&g, ratio).unwrap() {
                GramNullVector::Certified(v) => {
                    assert!(want_separated, "ratio {ratio}: certified, not separated");
                    assert!((v - got).norm() < 1e-15, "ratio {ratio}: another vector");
                    certified += 1;
                }
                GramNullVector::Uncertified(v) => {
                    // Still the best start at hand: the null vector to the squared conditioning.
                    let v = v.expect("a non-zero G");
                    let err = (v - want).norm().min((v + want).norm());
                    assert!(
                        err < 1e-9,
                        "ratio {ratio}: uncertified start off by {err:e}"
                    );
                    refused += 1;
                }
            }
        }
    }
    // The planted spectra put the gap on both sides of both ratios.
    assert!(
        certified >= 20 && refused >= 20,
        "{certified} certified, {refused} refused"
    );
    let mut bad = [[0.0; 7]; 7];
    bad[3][3] = f64::NAN;
    assert!(matches!(
        solve_separated_gram(&bad, 1e-4),
        Err(GeometryError::Numerical { .. })
    ));
    assert!(matches!(
        certified_null_vector_gram(&bad, 1e-4),
        Err(GeometryError::Numerical { .. })
    ));
}

#[test]
fn null_space_is_accurate_where_normal_equations_fail() {
    // Rows orthogonal to a known x, with columns scaled over 6 decades: cond(A) ~ 1e6, so
    // A^T A has cond ~ 1e12 and its eigenvector would carry errors ~1e-4; the QR + Jacobi path
    // keeps ~eps cond(A).
    let mut rng = ChaCha8Rng::seed_from_u64(23);
    let scales = SVector::<f64, 9>::from_fn(|i, _| 10f64.powf(-(i as f64) * 0.75));
    for _ in 0..20 {
        let x = SVector::<f64, 9>::from_fn(|_, _| rng.gen_range(-1.0..1.0)).normalize();
        let mut ns = NullSpace::<9>::new();
        for _ in 0..40 {
            let mut r = SVector::<f64, 9>::from_fn(|_, _| rng.gen_range(-1.0..1.0));
            r -= x * r.dot(&x);
            ns.push_row(&r.component_mul(&scales.map(|s| 1.0 / s)));
        }
        // A diag(1/s) y = 0 has the null vector y = diag(s) x.
        let expected = x.component_mul(&scales).normalize();
        let got = ns.solve().unwrap();
        let err = (got.vector - expected)
            .norm()
            .min((got.vector + expected).norm());
        assert!(err < 1e-9, "null vector error {err}");
        assert!(got.smallest < 1e-9 * got.largest);
    }
}

#[test]
fn null_space_reports_rank_deficiency_and_bad_rows() {
    let mut ns = NullSpace::<4>::new();
    ns.push([1.0, 0.0, 0.0, 0.0]);
    ns.push([0.0, 1.0, 0.0, 0.0]);
    assert!(matches!(
        ns.solve(),
        Err(GeometryError::TooFewPoints { needed: 3, got: 2 })
    ));
    // The same row three times: enough rows, but a 3-dimensional null space.
    let mut ns = NullSpace::<4>::new();
    for _ in 0..3 {
        ns.push([1.0, 2.0, 3.0, 4.0]);
    }
    let s = ns.solve().unwrap();
    assert!(s.second < 1e-14 * s.largest);
    let mut ns = NullSpace::<4>::new();
    ns.push([1.0, 0.0, 0.0, 0.0]);
    ns.push([0.0, f64::NAN, 0.0, 0.0]);
    ns.push([0.0, 0.0, 1.0, 0.0]);
    assert_eq!(ns.solve(), Err(GeometryError::NotFinite { index: 1 }));
    ns.clear();
    assert_eq!(ns.rows(), 0);
}

#[test]
fn svd3_is_exact_on_close_singular_values() {
    let mut rng = ChaCha8Rng::seed_from_u64(24);
    for k in 0..200 {
        let gap = 10f64.powi(-(k % 12));
        let u = viservo_geometry::so3::exp(&SVector::<f64, 3>::from_fn(|_, _| {
            rng.gen_range(-2.0..2.0)
        }));
        let v = viservo_geometry::so3::exp(&SVector::<f64, 3>::from_fn(|_, _| {
            rng.gen_range(-2.0..2.0)
        }));
        let d = nalgebra::Vector3::new(1.0 + gap, 1.0, 1.0 - 0.5 * gap);
        let m = u * Matrix3::from_diagonal(&d) * v.transpose();
        let s = svd3(&m).unwrap();
        // Singular values to ~eps absolute, so the gaps are exact to ~eps.
        assert!(
            (s.singular_values - d).norm() < 1e-14,
            "gap {gap}: {:?}",
            s.singular_values - d
        );
        let rebuilt = s.u * Matrix3::from_diagonal(&s.singular_values) * s.v.transpose();
        assert!((rebuilt - m).norm() < 1e-14);
        assert!((s.u.transpose() * s.u - Matrix3::identity()).norm() < 1e-14);
        assert!((s.v.transpose() * s.v - Matrix3::identity()).norm() < 1e-14);
    }
    assert!(svd3(&Matrix3::zeros()).is_err());
    let mut nan = Matrix3::identity();
    nan[(0, 1)] = f64::INFINITY;
    assert!(matches!(svd3(&nan), Err(GeometryError::NotFinite { .. })));
}

proptest! {
    #[test]
    fn null_space_never_panics_or_returns_nan(rows in proptest::collection::vec(proptest::array::uniform5(-1e6f64..1e6), 0..40)) {
        let mut ns = NullSpace::<5>::new();
        for r in &rows {
            ns.push(*r);
        }
        if let Ok(s) = ns.solve() {
            prop_assert!(s.vector.iter().all(|v| v.is_finite()));
            prop_assert!((s.vector.norm() - 1.0).abs() < 1e-12);
            prop_assert!(s.smallest <= s.second && s.second <= s.largest);
        }
    }
}

#[test]
fn solve_vector_is_the_null_vector_of_solve() {
    let mut rng = ChaCha8Rng::seed_from_u64(41);
    for rows in [6usize, 16, 17, 40] {
        let mut ns = NullSpace::<7>::new();
        // Rows orthogonal to a known vector plus a little noise: a well-separated null space.
        let truth = SVector::<f64, 7>::from_fn(|i, _| 1.0 + i as f64).normalize();
        for _ in 0..rows {
            let mut row = SVector::<f64, 7>::from_fn(|_, _| rng.gen_range(-1.0..1.0));
            row -= truth * row.dot(&truth);
            row[0] += rng.gen_range(-1e-6..1e-6);
            ns.push_row(&row);
        }
        let full = ns.solve().unwrap();
        let alone = ns.solve_vector().unwrap();
        assert_eq!(alone, full.vector, "rows = {rows}");
        assert!((alone - truth).norm().min((alone + truth).norm()) < 1e-5);
    }
    assert_eq!(
        NullSpace::<7>::new().solve_vector(),
        Err(GeometryError::TooFewPoints { needed: 6, got: 0 })
    );
}

#[test]
fn symmetric3_eigenvalues_match_nalgebra() {
    let mut rng = ChaCha8Rng::seed_from_u64(41);
    for trial in 0..500 {
        let a = DMatrix::<f64>::from_fn(3, 3, |_, _| rng.gen_range(-1.0..1.0));
        let mut s = &a + a.transpose();
        if trial % 5 == 0 {
            // Repeated eigenvalues: Q diag(1, 1, x) Q^T.
            let q = a.clone().qr().q();
            let d = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(vec![
                1.0,
                1.0,
                rng.gen_range(-2.0..2.0),
            ]));
            s = &q * d * q.transpose();
        }
        let m = Matrix3::from_fn(|i, j| s[(i, j)]);
        let Some(got) = symmetric3_eigenvalues(&m) else {
            // Declined only for (nearly) repeated eigenvalues.
            assert!(trial % 5 == 0, "declined a generic matrix");
            continue;
        };
        let mut want: Vec<f64> = s
            .clone()
            .symmetric_eigen()
            .eigenvalues
            .iter()
            .copied()
            .collect();
        want.sort_by(|x, y| y.total_cmp(x));
        for k in 0..3 {
            assert!(
                (got[k] - want[k]).abs() < 1e-13 * (1.0 + want[0].abs()),
                "{got:?} vs {want:?}"
            );
        }
    }
    assert!(symmetric3_eigenvalues(&Matrix3::from_element(f64::NAN)).is_none());
    assert!(symmetric3_eigenvalues(&Matrix3::from_element(1e300)).is_none());
    assert_eq!(symmetric3_eigenvalues(&(Matrix3::identity() * 2.0)), None);
    // The Rayleigh refinement recovers the last digits near a double eigenvalue.
    let q = svd3(&Matrix3::new(0.3, 1.0, -0.2, 0.5, 0.1, 0.9, -0.7, 0.4, 0.2))
        .unwrap()
        .u;
    let m =
        q * Matrix3::from_diagonal(&nalgebra::Vector3::new(1.0, 1.0 - 1e-5, 0.2)) * q.transpose();
    let got = symmetric3_eigenvalues(&m).unwrap();
    let refined = viservo_geometry::linalg::refine_eigenvalue(&m, got[2]).unwrap();
    assert!((refined - 0.2).abs() < 1e-15, "{refined}");
}

/// rows x 3 with singular values 1, s2 in [0.03, 1] and s3 a random fraction (at most half)
/// of s2: gaps the normal equations can certify.
fn separated3(rng: &mut ChaCha8Rng, rows: usize) -> DMatrix<f64> {
    let u = DMatrix::<f64>::from_fn(rows, 3, |_, _| rng.gen_range(-1.0..1.0))
        .qr()
        .q();
    let v = DMatrix::<f64>::from_fn(3, 3, |_, _| rng.gen_range(-1.0..1.0))
        .qr()
        .q();
    let s2 = 10f64.powf(-rng.gen_range(0.0..1.5));
    let s3 = s2 * rng.gen_range(0.0..0.5) * if rng.gen_bool(0.2) { 0.0 } else { 1.0 };
    let s = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(vec![1.0, s2, s3]));
    u * s * v.transpose()
}

/// Pushes the rows of `a` (3 columns) into normal equations.
fn normal_of(a: &DMatrix<f64>) -> NormalEquations<3> {
    let mut ne = NormalEquations::<3>::new();
    for i in 0..a.nrows() {
        ne.push([a[(i, 0)], a[(i, 1)], a[(i, 2)]]);
    }
    ne
}

#[test]
fn normal_equations_agree_with_null_space_when_they_answer() {
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    let mut answered = 0;
    for _ in 0..300 {
        let rows = rng.gen_range(3..40);
        let a = separated3(&mut rng, rows);
        let mut ns = NullSpace::<3>::new();
        for i in 0..rows {
            ns.push([a[(i, 0)], a[(i, 1)], a[(i, 2)]]);
        }
        let qr = ns.solve().unwrap();
        if let Some(x) = normal_of(&a).solve(1e-4).unwrap() {
            answered += 1;
            assert!((x - qr.vector).norm() < 1e-11, "{x} vs {}", qr.vector);
            // Certified: the QR's gap is at least as large.
            assert!(qr.second * qr.second >= 1e-4 * qr.largest * qr.largest * 0.9);
        }
    }
    assert!(answered > 250, "{answered}/300 answered");
}

#[test]
fn normal_equations_refuse_what_they_cannot_certify() {
    let mut rng = ChaCha8Rng::seed_from_u64(43);
    for _ in 0..100 {
        // A two-dimensional null space (every row along one direction): no unique answer.
        let d = SVector::<f64, 3>::from_fn(|_, _| rng.gen_range(-1.0..1.0));
        let mut ne = NormalEquations::<3>::new();
        for _ in 0..10 {
            let s = rng.gen_range(-2.0..2.0);
            ne.push([d[0] * s, d[1] * s, d[2] * s]);
        }
        assert_eq!(ne.solve(1e-4).unwrap(), None);
        // Two close small singular values (1e-3 and 2e-3 of the largest): gap below 1e-4.
        let a = DMatrix::from_row_slice(3, 3, &[1.0, 0.0, 0.0, 0.0, 2e-3, 0.0, 0.0, 0.0, 1e-3]);
        assert_eq!(normal_of(&a).solve(1e-4).unwrap(), None);
    }
    let mut bad = NormalEquations::<3>::new();
    bad.push([1.0, 0.0, 0.0]);
    assert!(matches!(
        bad.solve(1e-4),
        Err(GeometryError::TooFewPoints { .. })
    ));
    bad.push([0.0, f64::INFINITY, 0.0]);
    assert!(matches!(
        bad.solve(1e-4),
        Err(GeometryError::NotFinite { index: 1 })
    ));
}

#[test]
fn solve_separated_agrees_with_solve() {
    let mut rng = ChaCha8Rng::seed_from_u64(44);
    for _ in 0..200 {
        let rows = rng.gen_range(7..60);
        let a = planted::<7>(&mut rng, rows);
        let mut ns = NullSpace::<7>::new();
        for i in 0..rows {
            ns.push(std::array::from_fn(|j| a[(i, j)]));
        }
        let full = ns.solve().unwrap();
        for ratio in [1e-5, 1e-4, 1e-3, 1e-2, 0.5] {
            let (x, separated) = ns.solve_separated(ratio).unwrap();
            assert!((x - full.vector).norm() < 1e-12);
            let estimate = full.second / full.largest;
            // The certificate is exact; the estimates of `solve` are within a few percent.
            if estimate > 1.1 * ratio {
                assert!(separated, "ratio {ratio}: estimate {estimate}");
            } else if estimate < 0.9 * ratio {
                assert!(!separated, "ratio {ratio}: estimate {estimate}");
            }
        }
    }
}

/// Rows of 1e155 and 1e160 (their squares overflow, so the fold takes its scaled path) and of
/// 1e152 (squares finite, the unscaled path) give the null vector of the unit-scale system.
/// At 1e200 the solve after the fold overflows: a typed error, never a non-finite vector.
#[test]
fn null_space_is_scale_invariant_up_to_overflowing_squares() {
    let mut rng = ChaCha8Rng::seed_from_u64(23);
    for rows in [7usize, 12, 40, 100] {
        let a = planted::<7>(&mut rng, rows);
        let solve_scaled = |scale: f64| {
            let mut ns = NullSpace::<7>::new();
            for i in 0..rows {
                ns.push_row(&SVector::<f64, 7>::from_fn(|j, _| a[(i, j)] * scale));
            }
            ns.solve_vector().unwrap()
        };
        let reference = solve_scaled(1.0);
        for scale in [1e152, 1e155, 1e160] {
            let got = solve_scaled(scale);
            assert!(got.iter().all(|v| v.is_finite()), "scale {scale}");
            assert!(
                1.0 - got.dot(&reference).abs() < 1e-13,
                "rows {rows}, scale {scale}"
            );
        }
        let mut ns = NullSpace::<7>::new();
        for i in 0..rows {
            ns.push_row(&SVector::<f64, 7>::from_fn(|j, _| a[(i, j)] * 1e200));
        }
        match ns.solve_vector() {
            Ok(v) => assert!(v.iter().all(|x| x.is_finite()), "rows {rows}: {v}"),
            Err(e) => assert!(
                matches!(e, viservo_geometry::GeometryError::Numerical { .. }),
                "rows {rows}: {e:?}"
            ),
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(500))]
    /// A direction at any finite scale, 1e-300 to 1e300, gives the same unit vector (where
    /// nalgebra's `normalize` returns zero or NaN: the norm over- or underflows).
    #[test]
    fn unit_vector_does_not_depend_on_the_scale(
        v in prop::array::uniform3(-1.0f64..1.0),
        exponent in -300i32..=300,
    ) {
        let v = Vector3::from(v);
        prop_assume!(v.amax() > 1e-3);
        let unit = unit_vector(&v).unwrap();
        prop_assert!((unit.norm() - 1.0).abs() < 1e-15);
        prop_assert!((unit - v / v.norm()).norm() < 1e-15);
        let scaled = unit_vector(&(v * 10f64.powi(exponent))).unwrap();
        prop_assert!((scaled - unit).norm() < 1e-15, "10^{}: {} vs {}", exponent, scaled, unit);
    }
}

#[test]
fn unit_vector_of_zero_or_non_finite_is_none() {
    for v in [
        Vector3::zeros(),
        Vector3::new(0.0, f64::NAN, 1.0),
        Vector3::new(f64::INFINITY, 0.0, 0.0),
        Vector3::new(1.0, f64::NEG_INFINITY, 0.0),
    ] {
        assert_eq!(unit_vector(&v), None, "{v}");
    }
    // Subnormal entries still have a direction.
    let tiny = unit_vector(&Vector3::new(0.0, 5e-324, 0.0)).unwrap();
    assert_eq!(tiny, Vector3::y());
}

/// `exact_null_vector_gram` on 6-column normal matrices: rows orthogonal to a unit x (an
/// exact system) give x; rows off it by up to 1e-3 at random (a residual far above the floor;
/// with fewer rows than unknowns any system is consistent, hence n >= 6), rows orthogonal to
/// two directions (a two-dimensional null space) or a second direction scaled by 1e-5 (a gap
/// below the ratio), a zero or a non-finite matrix give None.
#[test]
fn exact_null_vector_is_given_for_exact_systems_only() {
    let mut rng = ChaCha8Rng::seed_from_u64(31);
    let unit = |rng: &mut ChaCha8Rng| {
        SVector::<f64, 6>::from_fn(|_, _| rng.gen_range(-1.0..1.0)).normalize()
    };
    let gram = |rows: &[SVector<f64, 6>]| {
        let mut g = [[0.0; 6]; 6];
        for r in rows {
            for a in 0..6 {
                for b in 0..6 {
                    g[a][b] += r[a] * r[b];
                }
            }
        }
        g
    };
    let off = |r: SVector<f64, 6>, x: &SVector<f64, 6>| r - x * x.dot(&r);
    for _ in 0..100 {
        let n = rng.gen_range(6..40);
        let x = unit(&mut rng);
        let y = off(unit(&mut rng), &x).normalize();
        let raw: Vec<_> = (0..n).map(|_| unit(&mut rng)).collect();
        let exact: Vec<_> = raw.iter().map(|r| off(*r, &x)).collect();
        let got = exact_null_vector_gram(&gram(&exact), 1e-4, 1e-13)
            .unwrap_or_else(|| panic!("exact system, n {n}"));
        let sign = got.dot(&x).signum();
        assert!((got * sign - x).norm() < 1e-12, "n {n}: {got} vs {x}");
        let noisy: Vec<_> = exact
            .iter()
            .map(|r| r + x * (1e-3 * rng.gen_range(-1.0..1.0)))
            .collect();
        assert_eq!(
            exact_null_vector_gram(&gram(&noisy), 1e-4, 1e-13),
            None,
            "noisy, n {n}"
        );
        let two: Vec<_> = exact.iter().map(|r| off(*r, &y)).collect();
        assert_eq!(
            exact_null_vector_gram(&gram(&two), 1e-4, 1e-13),
            None,
            "two, n {n}"
        );
        let graded: Vec<_> = two
            .iter()
            .zip(&exact)
            .map(|(t, r)| t + y * (1e-5 * y.dot(r)))
            .collect();
        assert_eq!(
            exact_null_vector_gram(&gram(&graded), 1e-4, 1e-13),
            None,
            "gap, n {n}"
        );
    }
    assert_eq!(exact_null_vector_gram(&[[0.0; 6]; 6], 1e-4, 1e-13), None);
    let mut bad = [[0.0; 6]; 6];
    bad[2][2] = f64::NAN;
    assert_eq!(exact_null_vector_gram(&bad, 1e-4, 1e-13), None);
}
