//! Shared linear-algebra kernels of the estimators: Hartley normalisation, a heap-free
//! incremental least-squares null-space solver ([`NullSpace`], see `linalg/null_space.rs`),
//! its certified fast path for three columns ([`NormalEquations`], symmetric 3x3 eigenvalues
//! without trigonometry, see `linalg/normal_equations.rs`), and an accurate 3x3 SVD ([`svd3`]).
//!
//! Every homogeneous linear estimator of the crate (DLT, HL, VP, 8-point) solves
//! min ||A x|| subject to ||x|| = 1. Stacking A (N x C) and taking its SVD would need O(N C)
//! storage; [`NullSpace`] instead reduces A to a C x C triangular factor by orthogonal
//! transformations, which (unlike the normal equations A^T A, which square the condition
//! number and lose the smallest singular values below sqrt(eps)) are backward stable.
//!
//! Why not nalgebra's SVD: on a generic `SMatrix<f64, C, C>` it needs a dozen
//! dimension-arithmetic trait bounds that would leak into every caller; its sorting step
//! panics on NaN (`expect("Singular value was NaN")`); and for 3x3 it switches to an
//! eigen-decomposition of M^T M (squared condition number). It does not allocate for fixed
//! sizes (checked for C = 2..=16 in tests/no_alloc.rs). [`svd3`] uses a one-sided Jacobi SVD,
//! short, allocation-free by construction, and accurate to high relative precision even on the
//! smallest singular values (Demmel-Veselic 1992). [`NullSpace`] keeps it only as a fallback:
//! with Givens folding and Jacobi on its C x C factor the DLT took 9.2 us median at N = 8;
//! blocked Householder folding and inverse iteration brought it to 3.4 us
//! (`viservo bench geometry`, release build, shared 2-core VM).

mod normal_equations;
mod null_space;

use nalgebra::{Matrix3, Vector2, Vector3};

use crate::error::{GeometryError, Result};

use normal_equations::gram_eigenvectors;
pub use normal_equations::{refine_eigenvalue, symmetric3_eigenvalues, NormalEquations};
pub use null_space::{
    certified_null_vector_gram, exact_null_vector_gram, smallest_eigenvalue_above,
    solve_separated_gram, GramNullVector, NullSpace, NullVector, BLOCK,
};

/// Where the rows of a homogeneous system go: the same row builder can fill the fast
/// [`NormalEquations`] and, when those cannot certify their answer, the stable [`NullSpace`].
pub trait RowSink<const C: usize> {
    fn push(&mut self, row: [f64; C]);
}

impl<const C: usize> RowSink<C> for NullSpace<C> {
    #[inline]
    fn push(&mut self, row: [f64; C]) {
        NullSpace::push(self, row)
    }
}

impl<const C: usize> RowSink<C> for NormalEquations<C> {
    #[inline]
    fn push(&mut self, row: [f64; C]) {
        NormalEquations::push(self, row)
    }
}

/// The unit vector along `v`, None when v is zero or has a non-finite entry. v is divided by
/// its largest absolute entry first, so that no finite non-zero v over- or underflows on the
/// way: nalgebra's `normalize` turns (1e308, 1e308, 1e308) into zero (its norm is infinite)
/// and (1e-200, 0, 0) into (inf, NaN, NaN) (its norm squared underflows). For user-given directions (the
/// normal prior of the decomposition), whose scale carries no meaning.
pub fn unit_vector(v: &Vector3<f64>) -> Option<Vector3<f64>> {
    if !v.iter().all(|x| x.is_finite()) {
        return None;
    }
    let scale = v.amax();
    if !(scale > 0.0) {
        return None;
    }
    let w = v / scale;
    Some(w / w.norm())
}

/// Hartley's normalising similarity T: moves the centroid of `points` to the origin and scales
/// them so that their mean distance to it is sqrt(2) (Hartley 1997, "In defense of the
/// eight-point algorithm"). Returns T such that T (x, y, 1)^T are the normalised points.
///
/// Errors: no point (`TooFewPoints`), a non-finite coordinate (`NotFinite`), or all points
/// coinciding (`Degenerate`).
pub fn hartley_normalization(points: &[Vector2<f64>]) -> Result<Matrix3<f64>> {
    if points.is_empty() {
        return Err(GeometryError::TooFewPoints { needed: 1, got: 0 });
    }
    let mut centroid = Vector2::zeros();
    for (i, p) in points.iter().enumerate() {
        if !(p.x.is_finite() && p.y.is_finite()) {
            return Err(GeometryError::NotFinite { index: i });
        }
        centroid += p;
    }
    let n = points.len() as f64;
    centroid /= n;
    let mean_distance = points.iter().map(|p| (p - centroid).norm()).sum::<f64>() / n;
    // "Coincide" relative to the magnitude of the coordinates: below this, the differences are
    // rounding noise and scaling them up would amplify nothing but noise.
    let floor = 1e-13 * (1.0 + centroid.norm());
    if !(mean_distance > floor) || !mean_distance.is_finite() {
        return Err(GeometryError::Degenerate {
            reason: "all points coincide",
        });
    }
    let s = core::f64::consts::SQRT_2 / mean_distance;
    Ok(Matrix3::new(
        s,
        0.0,
        -s * centroid.x,
        0.0,
        s,
        -s * centroid.y,
        0.0,
        0.0,
        1.0,
    ))
}

/// Applies a normalising similarity from [`hartley_normalization`] to one point.
#[inline]
pub fn apply_similarity(t: &Matrix3<f64>, p: &Vector2<f64>) -> Vector2<f64> {
    Vector2::new(t[(0, 0)] * p.x + t[(0, 2)], t[(1, 1)] * p.y + t[(1, 2)])
}

/// Inverse of a normalising similarity [[s, 0, a], [0, s, b], [0, 0, 1]], in closed form.
#[inline]
pub fn invert_similarity(t: &Matrix3<f64>) -> Matrix3<f64> {
    let s = t[(0, 0)];
    Matrix3::new(
        1.0 / s,
        0.0,
        -t[(0, 2)] / s,
        0.0,
        1.0 / s,
        -t[(1, 2)] / s,
        0.0,
        0.0,
        1.0,
    )
}

/// Jacobi sweeps stop when every pair of columns is orthogonal to C times this relative
/// precision: rounding in a dot product of length C is ~C eps, so a tighter test could cycle.
const JACOBI_TOL: f64 = f64::EPSILON;
/// One-sided Jacobi converges quadratically; 30 sweeps is far beyond what C <= 16 needs
/// (typically 5-8), so reaching it means the input was not a finite matrix.
const JACOBI_MAX_SWEEPS: usize = 30;

/// One-sided (Hestenes) Jacobi SVD of the matrix whose columns are `cols`: on return `cols`
/// holds A V (orthogonal columns, norms = singular values), `v` holds V, and the squared column
/// norms are returned (unsorted). `v` is overwritten with the identity first.
pub fn jacobi_svd<const C: usize>(
    cols: &mut [[f64; C]; C],
    v: &mut [[f64; C]; C],
) -> Result<[f64; C]> {
    for (j, col) in v.iter_mut().enumerate() {
        *col = [0.0; C];
        col[j] = 1.0;
    }
    jacobi_sweeps(cols, v)
}

/// The sweeps of [`jacobi_svd`] on `cols` = A V0 with `v` = V0 orthogonal on entry (A V0 V0^T
/// = A): on return `cols` = A V, `v` = V. A V0 with nearly orthogonal columns needs fewer
/// sweeps; the answer is that of the sweeps whatever V0.
fn jacobi_sweeps<const C: usize>(
    cols: &mut [[f64; C]; C],
    v: &mut [[f64; C]; C],
) -> Result<[f64; C]> {
    let mut norms = [0.0f64; C];
    for j in 0..C {
        norms[j] = dot(&cols[j], &cols[j]);
    }
    if norms.iter().any(|n| !n.is_finite()) {
        return Err(GeometryError::Numerical {
            reason: "matrix entry not finite",
        });
    }
    let tol = JACOBI_TOL * C as f64;
    // A column whose norm is below eps ||A||_F is zero to working precision: its V column is
    // already a null vector as accurate as the data, and rotating it against others would only
    // shuffle rounding noise (and could cycle forever).
    let frobenius_sq: f64 = norms.iter().sum();
    let negligible = (f64::EPSILON * f64::EPSILON) * frobenius_sq;
    for _ in 0..JACOBI_MAX_SWEEPS {
        let mut rotated = false;
        for p in 0..C {
            for q in (p + 1)..C {
                let (alpha, beta) = (norms[p], norms[q]);
                if alpha <= negligible || beta <= negligible {
                    continue;
                }
                let gamma = dot(&cols[p], &cols[q]);
                if gamma.abs() <= tol * (alpha * beta).sqrt() {
                    continue;
                }
                rotated = true;
                // Rotation that diagonalises the 2x2 Gram block [[alpha, gamma], [gamma, beta]]
                // (Golub-Van Loan Alg. 8.4.1, the smaller of the two angles).
                let zeta = (beta - alpha) / (2.0 * gamma);
                let t = zeta.signum() / (zeta.abs() + (1.0 + zeta * zeta).sqrt());
                let c = 1.0 / (1.0 + t * t).sqrt();
                let s = c * t;
                rotate(cols, p, q, c, s);
                rotate(v, p, q, c, s);
                // Exact updates of the rotated squared norms (saves two dot products).
                norms[p] = (alpha - t * gamma).max(0.0);
                norms[q] = (beta + t * gamma).max(0.0);
            }
        }
        // Refresh the norms once per sweep so the incremental updates cannot drift.
        for j in 0..C {
            norms[j] = dot(&cols[j], &cols[j]);
        }
        if !rotated {
            return Ok(norms);
        }
    }
    Err(GeometryError::Numerical {
        reason: "Jacobi SVD did not converge",
    })
}

/// SVD of a 3x3 matrix, M = U diag(singular_values) V^T, singular values in descending order,
/// U and V orthogonal (not necessarily rotations).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Svd3 {
    pub u: Matrix3<f64>,
    pub singular_values: Vector3<f64>,
    pub v: Matrix3<f64>,
}

/// SVD of a 3x3 matrix by one-sided Jacobi (relative accuracy on every singular value, so the
/// gaps d1 - d2, d2 - d3 the homography decomposition divides by are exact to ~eps).
/// The third left vector is u1 x u2 (sign matched to M), so U stays orthonormal even when
/// M is (nearly) rank 2.
///
/// Errors: a non-finite entry (`NotFinite`), rank below 2 (`Degenerate`).
pub fn svd3(m: &Matrix3<f64>) -> Result<Svd3> {
    if let Some(i) = m.iter().position(|x| !x.is_finite()) {
        return Err(GeometryError::NotFinite { index: i });
    }
    // Jacobi from the eigenvectors of M^T M (closed form, rough near repeated eigenvalues):
    // M V0 has nearly orthogonal columns, so the sweeps (4-5 from V0 = I on the homographies
    // of `viservo bench geometry`) mostly only confirm, and the SVD keeps the accuracy of
    // one-sided Jacobi (V0 only has to be orthogonal, which it is to rounding).
    let gram = m.transpose() * m;
    let mut v =
        gram_eigenvectors(&gram).unwrap_or([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]);
    let mut cols = [[0.0f64; 3]; 3];
    for (col, vj) in cols.iter_mut().zip(&v) {
        let c = m * Vector3::from(*vj);
        *col = [c.x, c.y, c.z];
    }
    let norms = jacobi_sweeps(&mut cols, &mut v)?;
    // Sort descending (three elements: a fixed sorting network).
    let mut order = [0usize, 1, 2];
    if norms[order[0]] < norms[order[1]] {
        order.swap(0, 1);
    }
    if norms[order[1]] < norms[order[2]] {
        order.swap(1, 2);
    }
    if norms[order[0]] < norms[order[1]] {
        order.swap(0, 1);
    }
    let sigma = Vector3::new(
        norms[order[0]].max(0.0).sqrt(),
        norms[order[1]].max(0.0).sqrt(),
        norms[order[2]].max(0.0).sqrt(),
    );
    if !(sigma[1] > 1e-14 * sigma[0]) {
        return Err(GeometryError::Degenerate {
            reason: "matrix has rank below 2",
        });
    }
    let col = |k: usize| Vector3::new(cols[order[k]][0], cols[order[k]][1], cols[order[k]][2]);
    let vcol = |k: usize| Vector3::new(v[order[k]][0], v[order[k]][1], v[order[k]][2]);
    let u1 = col(0) / sigma[0];
    let mut u2 = col(1) / sigma[1];
    u2 -= u1 * u1.dot(&u2); // one Gram-Schmidt pass against rounding
    u2 /= u2.norm();
    let mut u3 = u1.cross(&u2);
    if col(2).dot(&u3) < 0.0 {
        u3 = -u3;
    }
    Ok(Svd3 {
        u: Matrix3::from_columns(&[u1, u2, u3]),
        singular_values: sigma,
        v: Matrix3::from_columns(&[vcol(0), vcol(1), vcol(2)]),
    })
}

#[inline]
fn dot<const C: usize>(a: &[f64; C], b: &[f64; C]) -> f64 {
    let mut s = 0.0;
    for i in 0..C {
        s += a[i] * b[i];
    }
    s
}

/// Columns p, q <- (c x_p - s x_q, s x_p + c x_q).
#[inline]
fn rotate<const C: usize>(m: &mut [[f64; C]; C], p: usize, q: usize, c: f64, s: f64) {
    // p < q always: split so both columns can be borrowed mutably.
    let (head, tail) = m.split_at_mut(q);
    for (xp, xq) in head[p].iter_mut().zip(tail[0].iter_mut()) {
        let (x, y) = (*xp, *xq);
        *xp = c * x - s * y;
        *xq = s * x + c * y;
    }
}
