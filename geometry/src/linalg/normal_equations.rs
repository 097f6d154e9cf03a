//! The fast path of the small homogeneous least-squares problems (min ||A x||, ||x|| = 1) with
//! three columns, and the positive-definiteness test that certifies a spectral gap.
//!
//! Why two paths. Forming N = A^T A squares the condition number: the null vector then carries
//! an error ~ eps lambda_1 / (lambda_2 - lambda_3) instead of QR's ~ eps sigma_1 / sigma_2 (see
//! `null_space.rs`). When the two smallest eigenvalues of N are well separated that error is
//! below 1e-11, and N costs 6 multiply-adds per row and a 3x3 eigen-solve (Newton on the
//! characteristic cubic, no trigonometry) instead of a Householder fold and inverse iteration. When they are not (rank-deficient or nearly
//! degenerate data), [`NormalEquations::solve`] says so (`None`) and the caller runs the
//! backward-stable [`super::NullSpace`] on the same rows.
//!
//! [`positive_definite`] (a Cholesky factorisation) also certifies gaps for `NullSpace`: for a unit x and B > 0 the eigenvalues of
//! G + B x x^T interlace those of G from above (a positive rank-one update), so its smallest is
//! at most lambda_2(G); if G + B x x^T - mu I has a Cholesky factor it is positive definite, so
//! lambda_2(G) > mu (Cholesky is backward stable: its rounding, ~C eps ||G||, is far below the
//! mu used).

use nalgebra::{Matrix3, SVector, Vector3};

use crate::error::{GeometryError, Result};

/// Accumulated normal equations N = A^T A of a homogeneous system with C columns.
#[derive(Debug, Clone, Copy)]
pub struct NormalEquations<const C: usize> {
    /// Upper triangle of N, row-major (entries below the diagonal unused).
    n: [[f64; C]; C],
    rows: usize,
    first_non_finite: Option<usize>,
}

impl<const C: usize> Default for NormalEquations<C> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const C: usize> NormalEquations<C> {
    pub const fn new() -> Self {
        Self {
            n: [[0.0; C]; C],
            rows: 0,
            first_non_finite: None,
        }
    }

    /// Number of rows pushed so far.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Adds one row of A: N += a a^T (upper triangle).
    #[inline]
    pub fn push(&mut self, row: [f64; C]) {
        if self.first_non_finite.is_none() && row.iter().any(|v| !v.is_finite()) {
            self.first_non_finite = Some(self.rows);
        }
        self.rows += 1;
        for (i, (ni, &ri)) in self.n.iter_mut().zip(&row).enumerate() {
            for (nij, &rj) in ni[i..].iter_mut().zip(&row[i..]) {
                *nij += ri * rj;
            }
        }
    }
}

impl NormalEquations<3> {
    /// The unit least-squares null vector (sign: largest entry positive) when the gap between
    /// the two smallest eigenvalues of N is certified above `min_gap` trace(N); `Ok(None)`
    /// otherwise (then solve the same rows with [`super::NullSpace`]).
    ///
    /// Method: the two smallest eigenvalues of the symmetric 3x3 N by Newton's method on its
    /// characteristic cubic (`two_smallest_eigenvalues`); the eigenvector of the smallest,
    /// lambda_3, as the largest cross product of two rows of N - lambda_3 I (rank 2 when
    /// lambda_2 - lambda_3 > 0), then once more with the Rayleigh quotient for lambda_3, accurate
    /// to ~eps lambda_1 / (lambda_2 - lambda_3) < 1e-11 once certified. nalgebra's
    /// `SymmetricEigen` gives the same in ~1 us on this machine; this takes ~0.05 us, and HL
    /// solves three such systems per estimate (the trigonometric closed form,
    /// [`symmetric3_eigenvalues`], cost ~250 instructions more per solve).
    ///
    /// Errors: as `NullSpace::solve`: a non-finite row (`NotFinite`), fewer than 2 rows
    /// (`TooFewPoints`).
    pub fn solve(&self, min_gap: f64) -> Result<Option<SVector<f64, 3>>> {
        if let Some(index) = self.first_non_finite {
            return Err(GeometryError::NotFinite { index });
        }
        if self.rows < 2 {
            return Err(GeometryError::TooFewPoints {
                needed: 2,
                got: self.rows,
            });
        }
        let n = &self.n;
        let trace = n[0][0] + n[1][1] + n[2][2];
        if !(trace > 0.0 && trace.is_finite()) {
            return Ok(None);
        }
        let Some((smallest, middle)) = two_smallest_eigenvalues(n, trace) else {
            return Ok(None);
        };
        if !(middle - smallest > min_gap * trace) {
            return Ok(None);
        }
        let Some(v) = eigenvector(&self.n, smallest) else {
            return Ok(None);
        };
        // One Rayleigh-quotient step: the eigenvalue's own error, amplified by 1 / gap in the
        // vector, is replaced by v^T N v, exact to rounding plus gap |error of v|^2.
        let Some(best) = eigenvector(&self.n, rayleigh(&self.n, &v)) else {
            return Ok(None);
        };
        Ok(Some(canonical_sign(best.data.0[0])))
    }
}

/// Newton steps allowed on the characteristic cubic. From below the iterates rise monotonically
/// to the smallest root (left of it the cubic is increasing and concave); at a simple root well
/// below the others that takes 2-3 steps, and a root within 1e-4 of the next one (the gap the
/// callers require) takes about 12 linear steps before the quadratic ones, so an iteration
/// that has not stopped by then has no certifiable gap.
const NEWTON_STEPS: usize = 40;

/// The two smallest eigenvalues (smallest, middle) of the symmetric positive semi-definite N
/// (upper triangle, trace `trace` > 0), without trigonometry: Newton's method from 0 on the
/// characteristic cubic q(l) = l^3 - c2 l^2 + c1 l - c0 of N / trace for the smallest, then
/// the other two from their sum c2 - l and product c1 - l (c2 - l). The smallest is exact to
/// ~eps trace (the callers refine it by a Rayleigh quotient anyway); the middle one, which
/// only serves the gap test, to ~eps trace, or ~sqrt(eps) trace when the two largest coincide
/// (far below the gaps tested, 1e-4 trace). The closed form of [`symmetric3_eigenvalues`]
/// costs an acos and two cos, as much as the rest of a solve. None when no gap can be found
/// (c1 <= 0: two eigenvalues are zero) or the iteration does not settle.
fn two_smallest_eigenvalues(n: &[[f64; 3]; 3], trace: f64) -> Option<(f64, f64)> {
    let s = 1.0 / trace; // entries of N / trace are at most 1: no overflow in the cubic
    let (a00, a01, a02) = (n[0][0] * s, n[0][1] * s, n[0][2] * s);
    let (a11, a12, a22) = (n[1][1] * s, n[1][2] * s, n[2][2] * s);
    let c2 = a00 + a11 + a22;
    let c1 = a00 * a11 - a01 * a01 + a00 * a22 - a02 * a02 + a11 * a22 - a12 * a12;
    let c0 = a00 * (a11 * a22 - a12 * a12) - a01 * (a01 * a22 - a12 * a02)
        + a02 * (a01 * a12 - a11 * a02);
    if !(c1 > 0.0) {
        return None;
    }
    let tol = 4.0 * f64::EPSILON * c2;
    // Start at c0 / c1 = l1 l2 l3 / (l1 l2 + l1 l3 + l2 l3), between l3 / 3 and l3: still left
    // of the smallest root, where the iterates rise monotonically, but a few steps from it
    // (from 0 it took ~10 when the eigenvalues are of one size, as those of H^T H in `svd3`).
    let mut l = (c0 / c1).max(0.0);
    let mut settled = false;
    for _ in 0..NEWTON_STEPS {
        let q = ((l - c2) * l + c1) * l - c0;
        let dq = (3.0 * l - 2.0 * c2) * l + c1;
        if !(dq > 0.0) {
            return None;
        }
        let step = q / dq;
        l -= step;
        if !(step.abs() > tol) {
            settled = step.abs() <= tol;
            break;
        }
    }
    if !settled {
        return None;
    }
    let sum = c2 - l;
    let product = c1 - l * sum;
    if !(product > 0.0) {
        return None;
    }
    let disc = (sum * sum - 4.0 * product).max(0.0);
    let middle = 2.0 * product / (sum + disc.sqrt());
    Some((l * trace, middle * trace))
}

/// The eigenvalue of the symmetric `a` near its simple eigenvalue `lambda`, refined by the
/// Rayleigh quotient of the eigenvector for `lambda`: an error d in `lambda` becomes ~eps ||a||
/// + d^2 / gap (gap: the distance to the other eigenvalues). None when no eigenvector is found.
pub fn refine_eigenvalue(a: &Matrix3<f64>, lambda: f64) -> Option<f64> {
    let upper = [
        [a[(0, 0)], a[(0, 1)], a[(0, 2)]],
        [0.0, a[(1, 1)], a[(1, 2)]],
        [0.0, 0.0, a[(2, 2)]],
    ];
    let v = eigenvector(&upper, lambda)?;
    Some(rayleigh(&upper, &v))
}

/// v^T N v for the symmetric N stored as its upper triangle.
fn rayleigh(n: &[[f64; 3]; 3], v: &Vector3<f64>) -> f64 {
    (0..3)
        .map(|i| (0..3).map(|j| sym(n, i, j) * v[i] * v[j]).sum::<f64>())
        .sum()
}

/// Entry (i, j) of a symmetric matrix stored as its upper triangle.
#[inline]
fn sym(n: &[[f64; 3]; 3], i: usize, j: usize) -> f64 {
    if i <= j {
        n[i][j]
    } else {
        n[j][i]
    }
}

/// Unit eigenvector of the symmetric N (upper triangle) for the simple eigenvalue `lambda`:
/// the largest cross product of two rows of N - lambda I (which has rank 2).
fn eigenvector(n: &[[f64; 3]; 3], lambda: f64) -> Option<Vector3<f64>> {
    let row = |i: usize| {
        Vector3::new(
            sym(n, i, 0) - if i == 0 { lambda } else { 0.0 },
            sym(n, i, 1) - if i == 1 { lambda } else { 0.0 },
            sym(n, i, 2) - if i == 2 { lambda } else { 0.0 },
        )
    };
    let (r0, r1, r2) = (row(0), row(1), row(2));
    let best = [r0.cross(&r1), r0.cross(&r2), r1.cross(&r2)]
        .into_iter()
        .max_by(|a, b| a.norm_squared().total_cmp(&b.norm_squared()))?;
    let norm = best.norm();
    if norm > 0.0 && norm.is_finite() {
        Some(best / norm)
    } else {
        None
    }
}

/// An orthonormal basis of eigenvectors of the symmetric positive semi-definite `g` (columns
/// v[0], v[1], v[2] for the eigenvalues in descending order, det +1), rough where eigenvalues
/// are close (the start of `svd3`'s Jacobi sweeps, which only needs it orthogonal): the
/// smallest and largest eigenvalues by `two_smallest_eigenvalues`, their eigenvectors as
/// cross products, the second made orthogonal to the first. None when no gap is found.
pub(crate) fn gram_eigenvectors(g: &Matrix3<f64>) -> Option<[[f64; 3]; 3]> {
    let upper = [
        [g[(0, 0)], g[(0, 1)], g[(0, 2)]],
        [0.0, g[(1, 1)], g[(1, 2)]],
        [0.0, 0.0, g[(2, 2)]],
    ];
    let trace = upper[0][0] + upper[1][1] + upper[2][2];
    if !(trace > 0.0 && trace.is_finite()) {
        return None;
    }
    let (smallest, middle) = two_smallest_eigenvalues(&upper, trace)?;
    let largest = trace - smallest - middle;
    let v1 = eigenvector(&upper, largest)?;
    let v3 = eigenvector(&upper, smallest)?;
    let v3 = v3 - v1 * v1.dot(&v3);
    let norm = v3.norm();
    if !(norm > 0.5) {
        return None; // the two vectors were not near orthogonal: no gap to speak of
    }
    let v3 = v3 / norm;
    let v2 = v3.cross(&v1);
    Some([v1.data.0[0], v2.data.0[0], v3.data.0[0]])
}

/// Below this distance of |r| from 1, [`symmetric3_eigenvalues`] declines (close eigenvalues).
pub const CLOSE_EIGENVALUES: f64 = 1e-12;

/// Eigenvalues of a symmetric 3x3 matrix (only its upper triangle is read), in descending
/// order, by the trigonometric solution of the characteristic cubic (Smith 1961, "Eigenvalues
/// of a symmetric 3 x 3 matrix"). Its angle is acos(r) / 3 with |r| <= 1, and |r| = 1 exactly
/// when two eigenvalues coincide, where acos amplifies rounding by 1 / sqrt(1 - r^2): each
/// eigenvalue is within ~eps p / sqrt(1 - |r|) of the truth (p ~ their spread), so the answer
/// is given only while 1 - |r| >= [`CLOSE_EIGENVALUES`] (error < 1e-9 p); callers needing
/// more refine by a Rayleigh quotient ([`refine_eigenvalue`]). None for (nearly) repeated
/// eigenvalues or a non-finite entry.
pub fn symmetric3_eigenvalues(a: &Matrix3<f64>) -> Option<[f64; 3]> {
    let (a00, a01, a02, a11, a12, a22) = (
        a[(0, 0)],
        a[(0, 1)],
        a[(0, 2)],
        a[(1, 1)],
        a[(1, 2)],
        a[(2, 2)],
    );
    let q = (a00 + a11 + a22) / 3.0;
    let off = a01 * a01 + a02 * a02 + a12 * a12;
    let (d0, d1, d2) = (a00 - q, a11 - q, a22 - q);
    let p = ((d0 * d0 + d1 * d1 + d2 * d2 + 2.0 * off) / 6.0).sqrt();
    if !p.is_finite() || !q.is_finite() {
        return None;
    }
    if !(p > 0.0) {
        return None; // a = q I: all three coincide
    }
    // B = (a - q I) / p has eigenvalues 2 cos(phi + 2 pi k / 3), det B = 2 cos(3 phi).
    let det_b = (d0 * (d1 * d2 - a12 * a12) - a01 * (a01 * d2 - a12 * a02)
        + a02 * (a01 * a12 - d1 * a02))
        / (p * p * p);
    let r = 0.5 * det_b;
    if !(1.0 - r.abs() >= CLOSE_EIGENVALUES) {
        return None;
    }
    let phi = r.acos() / 3.0;
    let largest = q + 2.0 * p * phi.cos();
    let smallest = q + 2.0 * p * (phi + 2.0 * core::f64::consts::FRAC_PI_3).cos();
    let middle = 3.0 * q - largest - smallest;
    if !(largest.is_finite() && middle.is_finite() && smallest.is_finite()) {
        return None; // overflow inside the cubic (entries beyond ~1e100)
    }
    Some([largest, middle.max(smallest).min(largest), smallest])
}

/// Whether the symmetric `a` is (numerically) positive definite: its Cholesky factor L
/// (L L^T = a) exists. Computed row by row in place on the lower triangle of `a`, which it
/// overwrites (no factor returned: the gap test of `NullSpace::solve_separated` needs only
/// the answer, and a copied factor cost as much as the factorisation).
pub(crate) fn positive_definite<const C: usize>(a: &mut [[f64; C]; C]) -> bool {
    for j in 0..C {
        let (done, rest) = a.split_at_mut(j);
        let row = &mut rest[0];
        // Row j of L: l_jk = (a_jk - sum_(m<k) l_jm l_km) / l_kk for k < j, then l_jj.
        for (k, lk) in done.iter().enumerate() {
            let s = row[k]
                - lk[..k]
                    .iter()
                    .zip(&row[..k])
                    .map(|(x, y)| x * y)
                    .sum::<f64>();
            row[k] = s / lk[k];
        }
        let d = row[j] - row[..j].iter().map(|v| v * v).sum::<f64>();
        if !(d > 0.0 && d.is_finite()) {
            return false;
        }
        row[j] = d.sqrt();
    }
    true
}

/// The vector with its largest entry positive (the convention of `NullSpace`).
fn canonical_sign<const C: usize>(x: [f64; C]) -> SVector<f64, C> {
    let v = SVector::<f64, C>::from(x);
    let big = (0..C).fold(0, |b, j| if v[j].abs() > v[b].abs() { j } else { b });
    if v[big] < 0.0 {
        -v
    } else {
        v
    }
}
