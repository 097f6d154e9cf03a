//! Heap-free incremental least squares: min ||A x|| subject to ||x|| = 1.
//!
//! Rows are buffered by blocks of [`BLOCK`] and folded into an upper-triangular C x C factor R
//! with Householder reflections (A = Q R, Q never formed): the same orthogonal reduction as
//! Givens rotations row by row, but with C square roots per block instead of C per row, and
//! contiguous inner loops (about 3x faster on the sizes used here). Memory is O(C^2 + C BLOCK)
//! whatever N, cost O(N C^2).
//!
//! R has the singular values and right singular vectors of A. The null vector is found by
//! inverse iteration on R^T R done as two triangular solves with R (never forming R^T R, so
//! the conditioning is that of A, not its square): each step multiplies the error by
//! (s1/s2)^2, so noise-free data converge in one step and noisy data in a few tens. The second
//! smallest singular value (for rank tests) comes from the same iteration restricted to the
//! complement of the null vector, the largest from power iteration.

use nalgebra::SVector;

use super::jacobi_svd;

mod fold;
use super::normal_equations::positive_definite;
use crate::error::{GeometryError, Result};
use fold::{first_non_finite, fold, fold_prefix};

/// Rows buffered before a Householder fold.
/// 24: HL at N = 12 (39 rows, 24 + 15) takes two folds instead of three with 16, which pays
/// more than the longer zeroing of the block (`hl_count`: 1.4-1.8% fewer instructions per
/// HL + decomposition at N = 8, 12, 28, 100); 32 saved 1-2% more at N = 28 and 100 but cost
/// 4-6% at N = 8 and 12.
pub const BLOCK: usize = 24;
const _: () = assert!(
    BLOCK == 24,
    "`NullSpace::factor` folds partial blocks of 4..=BLOCK rows"
);

/// Inverse-iteration limits: the null vector stops moving (change below STEP_TOL) within
/// 2 steps on exact data and ~25 at s1/s2 = 0.5. Slower convergence (s1 close to s2, the
/// near-degenerate case) switches to a one-sided Jacobi SVD of R after MAX_STEPS, so the
/// answer is always that of an SVD.
const STEP_TOL: f64 = 1e-15;
const MAX_STEPS: usize = 30;
/// Spectrum estimates (second, largest) serve rank tests with thresholds of 1e-9 and below,
/// so a few percent is plenty; iterating them to full precision would cost more than the
/// null vector itself when s2 ~ s3.
const VALUE_TOL: f64 = 1e-3;
const MAX_VALUE_STEPS: usize = 8;

/// The least-squares null vector of the stacked rows, with the spectrum needed to judge it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NullVector<const C: usize> {
    /// Unit right singular vector of the smallest singular value (sign: largest entry > 0).
    pub vector: SVector<f64, C>,
    /// The smallest singular value of A (the residual ||A x||).
    pub smallest: f64,
    /// The second smallest singular value, for rank tests: an upper bound within a few
    /// percent when s2 is separated from s3 (between s2 and s3 otherwise); `smallest /
    /// second` near 1 means the null space is not one-dimensional.
    pub second: f64,
    /// The largest singular value (a lower bound, same accuracy), to make the two above
    /// relative: `second / largest` near 0 means the rank of A is below C - 1.
    pub largest: f64,
}

/// Heap-free incremental solver of min ||A x||, ||x|| = 1, for A with C columns.
///
/// ```
/// use nalgebra::SVector;
/// use viservo_geometry::linalg::NullSpace;
/// let mut ns = NullSpace::<3>::new();
/// ns.push_row(&SVector::<f64, 3>::new(1.0, 1.0, 0.0));
/// ns.push_row(&SVector::<f64, 3>::new(0.0, 1.0, 1.0));
/// let x = ns.solve().unwrap().vector; // orthogonal to both rows
/// assert!((x - SVector::<f64, 3>::new(1.0, -1.0, 1.0) / 3f64.sqrt()).norm() < 1e-12);
/// ```
#[derive(Debug, Clone, Copy)]
pub struct NullSpace<const C: usize> {
    /// Upper-triangular factor, row-major: r[i][j] = R_ij, zero below the diagonal.
    r: [[f64; C]; C],
    /// Rows not yet folded, column-major: block[j][i] = entry j of buffered row i.
    block: [[f64; BLOCK]; C],
    buffered: usize,
    rows: usize,
    first_non_finite: Option<usize>,
}

impl<const C: usize> Default for NullSpace<C> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const C: usize> NullSpace<C> {
    pub const fn new() -> Self {
        Self {
            r: [[0.0; C]; C],
            block: [[0.0; BLOCK]; C],
            buffered: 0,
            rows: 0,
            first_non_finite: None,
        }
    }

    /// Forgets every row pushed so far.
    pub fn clear(&mut self) {
        *self = Self::new();
    }

    /// Number of rows pushed so far.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Adds one row of A. A non-finite row is remembered and reported by [`NullSpace::solve`].
    pub fn push_row(&mut self, row: &SVector<f64, C>) {
        self.push(row.data.0[0]);
    }

    /// Adds one row of A given as an array (callers building rows in place).
    #[inline(never)]
    pub fn push(&mut self, row: [f64; C]) {
        self.rows += 1;
        // buffered < BLOCK always (it is reset on reaching it); the clamp tells the compiler
        // so, which drops a bounds check per column.
        let i = self.buffered.min(BLOCK - 1);
        for (col, &v) in self.block.iter_mut().zip(&row) {
            col[i] = v;
        }
        self.buffered += 1;
        if self.buffered == BLOCK {
            self.check_finite();
            fold::<C, BLOCK>(&mut self.r, &mut self.block);
            self.buffered = 0;
        }
    }

    /// Records the first non-finite buffered row, if none was found before.
    fn check_finite(&mut self) {
        if self.first_non_finite.is_none() {
            self.first_non_finite =
                first_non_finite(&self.block, self.buffered).map(|i| self.rows - self.buffered + i);
        }
    }

    /// The null vector: unit right singular vector of the smallest singular value of A, and
    /// the singular values that tell whether it is well determined.
    ///
    /// Errors: fewer than C - 1 rows (`TooFewPoints`, counted in rows), a non-finite row
    /// (`NotFinite`, index of the row).
    pub fn solve(&self) -> Result<NullVector<C>> {
        Ok(smallest_singular_vector(&self.factor()?, true, None))
    }

    /// The null vector alone, as [`NullSpace::solve`] but without the spectrum estimates
    /// (`second` and `largest` are returned as 0): for callers that make no rank test, which
    /// saves the deflation and the two extra iterations.
    ///
    /// Errors: as [`NullSpace::solve`].
    pub fn solve_vector(&self) -> Result<SVector<f64, C>> {
        let v = smallest_singular_vector(&self.factor()?, false, None).vector;
        // Rows near f64::MAX overflow inside the factorisation: say so rather than hand a
        // non-finite vector on.
        if v.iter().all(|x| x.is_finite()) {
            Ok(v)
        } else {
            Err(GeometryError::Numerical {
                reason: "null vector is not finite (rows too large to factor)",
            })
        }
    }

    /// The null vector and whether the second smallest singular value of A exceeds `ratio`
    /// times the largest, for callers whose only rank test is that one comparison.
    ///
    /// The comparison is first certified (`normal_equations::positive_definite`'s interlacing test on
    /// G = R^T R with mu = ratio^2 ||R||_F^2 >= ratio^2 sigma_1^2), which costs one C x C
    /// product and Cholesky; only when that fails are the spectrum estimates of
    /// [`NullSpace::solve`] computed, and compared as they would be there.
    ///
    /// Errors: as [`NullSpace::solve`].
    pub fn solve_separated(&self, ratio: f64) -> Result<(SVector<f64, C>, bool)> {
        Ok(separated(&self.factor()?, ratio, None))
    }

    /// [`NullSpace::solve_separated`] with the residual of the null vector relative to the
    /// system, ||A x|| / ||A||_F (0 for an all-zero system): ~eps on exact data, whatever the
    /// gap, which tells them from noisy data before any work that only exact data need.
    ///
    /// Errors: as [`NullSpace::solve`].
    pub fn solve_separated_with_residual(
        &self,
        ratio: f64,
    ) -> Result<(SVector<f64, C>, bool, f64)> {
        let r = self.factor()?;
        let (x, flag) = separated(&r, ratio, None);
        let frobenius: f64 = r.iter().flatten().map(|v| v * v).sum::<f64>().sqrt();
        let residual = norm_r(&r, &x.data.0[0]);
        let relative = if frobenius > 0.0 {
            residual / frobenius
        } else {
            0.0
        };
        Ok((x, flag, relative))
    }

    /// R with the buffered rows folded in, after the checks of [`NullSpace::solve`].
    fn factor(&self) -> Result<[[f64; C]; C]> {
        let in_block =
            || first_non_finite(&self.block, self.buffered).map(|i| self.rows - self.buffered + i);
        if let Some(index) = self.first_non_finite.or_else(in_block) {
            return Err(GeometryError::NotFinite { index });
        }
        if C == 0 || self.rows + 1 < C {
            return Err(GeometryError::TooFewPoints {
                needed: C.saturating_sub(1),
                got: self.rows,
            });
        }
        let mut r = self.r;
        // The last, partial block is folded over its rows rounded up to a multiple of four
        // (the unused slots are zero): the cost of a fold is proportional to its length.
        match self.buffered.div_ceil(4) {
            0 => {}
            1 => fold_prefix::<C, 4>(&mut r, &self.block),
            2 => fold_prefix::<C, 8>(&mut r, &self.block),
            3 => fold_prefix::<C, 12>(&mut r, &self.block),
            4 => fold_prefix::<C, 16>(&mut r, &self.block),
            5 => fold_prefix::<C, 20>(&mut r, &self.block),
            _ => fold_prefix::<C, BLOCK>(&mut r, &self.block),
        }
        Ok(r)
    }
}

/// `extra(i, j)` + (R^T R)_ij for an upper-triangular R, where (R^T R)_ij = sum_k R_ki R_kj
/// over k <= min(i, j), summed in that order after `extra` (symmetric).
#[inline(always)]
fn gram_plus<const C: usize>(
    r: &[[f64; C]; C],
    extra: impl Fn(usize, usize) -> f64,
) -> [[f64; C]; C] {
    let mut g = [[0.0f64; C]; C];
    for i in 0..C {
        for j in i..C {
            let mut s = extra(i, j);
            for row in r.iter().take(i + 1) {
                s += row[i] * row[j];
            }
            g[i][j] = s;
            g[j][i] = s;
        }
    }
    g
}

/// The body of [`NullSpace::solve_separated`] on the factor R.
/// `gram`: R^T R when the caller has it (`solve_separated_gram`), instead of forming it
/// again for the certificate.
fn separated<const C: usize>(
    r: &[[f64; C]; C],
    ratio: f64,
    gram: Option<&[[f64; C]; C]>,
) -> (SVector<f64, C>, bool) {
    let iterated = match certify(r, ratio, gram) {
        Certificate::Certified(x) => return (canonical_sign(x), true),
        Certificate::Uncertified(x, converged) => Some((x, converged)),
        Certificate::NoIteration => None,
    };
    let null = smallest_singular_vector(r, true, iterated);
    (null.vector, null.second > ratio * null.largest)
}

/// What [`certify`] found.
enum Certificate<const C: usize> {
    /// The second smallest singular value is certified above the ratio: the null vector.
    Certified([f64; C]),
    /// Not certified: the inverse-iteration iterate and whether it converged, which
    /// [`smallest_singular_vector`] takes instead of iterating again from the same start.
    Uncertified([f64; C], bool),
    /// R is zero or not finite: nothing was iterated.
    NoIteration,
}

/// The certificate of [`NullSpace::solve_separated`] on the factor R (one Cholesky): whether
/// the second smallest singular value is above `ratio` times the largest, with the null
/// vector by inverse iteration, without the spectrum estimates that would decide otherwise.
fn certify<const C: usize>(
    r: &[[f64; C]; C],
    ratio: f64,
    gram: Option<&[[f64; C]; C]>,
) -> Certificate<C> {
    let Some((x, converged, frobenius_sq)) = iterate(r, MAX_STEPS) else {
        return Certificate::NoIteration;
    };
    if !converged {
        return Certificate::Uncertified(x, false);
    }
    if gap_certified(r, &x, frobenius_sq, ratio, gram) {
        Certificate::Certified(x)
    } else {
        Certificate::Uncertified(x, true)
    }
}

/// Inverse iteration on R^T R from the fixed start, at most `max_steps` steps: the iterate,
/// whether it stopped moving, and ||R||_F^2; None when R is zero or not finite.
fn iterate<const C: usize>(r: &[[f64; C]; C], max_steps: usize) -> Option<([f64; C], bool, f64)> {
    let (d, frobenius_sq) = iteration_pivots(r)?;
    let (x, converged) = inverse_iteration(r, &d, start(0.0), max_steps, STEP_TOL);
    Some((x, converged, frobenius_sq))
}

/// The pivots' reciprocals of [`pivots`] and ||R||_F^2, for [`inverse_iteration`]; None when
/// R is zero or not finite.
fn iteration_pivots<const C: usize>(r: &[[f64; C]; C]) -> Option<([f64; C], f64)> {
    let frobenius_sq: f64 = r.iter().flat_map(|row| row.iter()).map(|v| v * v).sum();
    if !(frobenius_sq > 0.0 && frobenius_sq.is_finite()) {
        return None;
    }
    let scale = r
        .iter()
        .flat_map(|row| row.iter())
        .fold(0.0f64, |a, v| a.max(v.abs()));
    Some((pivots(r, scale), frobenius_sq))
}

/// Whether G + ||R||_F^2 x x^T - mu I, mu = ratio^2 ||R||_F^2, is positive definite (one
/// Cholesky; G = `gram` when the caller has it, R^T R otherwise): then the second smallest
/// eigenvalue of G is above mu, whatever the unit x (by interlacing, lambda_min(G + c x x^T)
/// <= lambda_2(G)), i.e. the second smallest singular value of the system above `ratio`
/// ||R||_F; x near the null vector is what lets it pass.
fn gap_certified<const C: usize>(
    r: &[[f64; C]; C],
    x: &[f64; C],
    frobenius_sq: f64,
    ratio: f64,
    gram: Option<&[[f64; C]; C]>,
) -> bool {
    let mu = ratio * ratio * frobenius_sq;
    let plus = |i: usize, j: usize| frobenius_sq * x[i] * x[j];
    let mut g = match gram {
        Some(g) => std::array::from_fn(|i| std::array::from_fn(|j| g[i][j] + plus(i, j))),
        None => gram_plus(r, plus),
    };
    for (i, row) in g.iter_mut().enumerate() {
        row[i] -= mu;
    }
    positive_definite(&mut g)
}

/// Inverse-iteration steps of [`exact_null_vector_gram`] after its first (exact data's null
/// vector stops moving within 2 steps in all, see [`MAX_STEPS`]).
const SHARPENING_STEPS: usize = 1;

/// The null vector of the normal matrix G = A^T A (full symmetric C x C) when the system is
/// consistent to `floor` (x^T G x = ||A x||^2 at most `floor` trace G) and its gap certified
/// above `ratio` (as [`certified_null_vector_gram`]); None otherwise, and soon: after the
/// Cholesky factor when it closed two rows or more (a null space of two or more dimensions),
/// after one inverse-iteration step when its residual is above the floor (noise). The
/// iterate, [`SHARPENING_STEPS`] steps further, need not have stopped moving: callers test
/// what they make of it (HL's `hl/exact.rs`, which has another solver for the rest).
/// (Not the Cholesky's pivots as the test of consistency: on exact data whose null vector
/// has a small last component the zero pivot comes out amplified, 1.6e-6 after pivots of
/// 0.027 in one random system of the kind `exact_null_vector_is_given_for_exact_systems_only`
/// draws, found while writing it.)
pub fn exact_null_vector_gram<const C: usize>(
    g: &[[f64; C]; C],
    ratio: f64,
    floor: f64,
) -> Option<SVector<f64, C>> {
    let r = cholesky_factor(g).ok()?;
    // Two pivots at rounding level (rows the factor closed): all but surely a null space of
    // two or more dimensions, which the certificate would refuse after the steps below (a
    // caller's exact data refused here by mistake go to its other solver all the same).
    if (0..C).filter(|&i| r[i][i] == 0.0).count() > 1 {
        return None;
    }
    let (d, frobenius_sq) = iteration_pivots(&r)?;
    // One step from a generic start leaves exact data's iterate within ~eps / gap^2 of the
    // null vector, so its residual already tells noise (above the floor) apart.
    let (x, _) = inverse_iteration(&r, &d, start(0.0), 1, STEP_TOL);
    let residual_sq: f64 = mul_r(&r, &x).iter().map(|v| v * v).sum();
    if !(residual_sq <= floor * frobenius_sq) {
        return None;
    }
    // The certificate holds for any x (lambda_min(G + c x x^T) <= lambda_2(G)), so the
    // iterate need not have stopped moving: its steps only sharpen the answer, which the
    // caller tests.
    let (x, _) = inverse_iteration(&r, &d, x, SHARPENING_STEPS, STEP_TOL);
    gap_certified(&r, &x, frobenius_sq, ratio, Some(g)).then(|| canonical_sign(x))
}

/// What [`certified_null_vector_gram`] found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum GramNullVector<const C: usize> {
    /// The gap is certified above the ratio: the null vector (sign: largest entry > 0).
    Certified(SVector<f64, C>),
    /// Not certified: the last inverse-iteration iterate, a start for callers that can judge
    /// it by other means (HL's restoration of exact data), None when G is zero.
    Uncertified(Option<SVector<f64, C>>),
}

fn dot<const C: usize>(a: &[f64; C], b: &[f64; C]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

fn normalize<const C: usize>(x: &mut [f64; C]) -> f64 {
    let n = dot(x, x).sqrt();
    if n > 0.0 && n.is_finite() {
        for v in x.iter_mut() {
            *v /= n;
        }
    }
    n
}

/// y = R x (R upper triangular, row-major).
fn mul_r<const C: usize>(r: &[[f64; C]; C], x: &[f64; C]) -> [f64; C] {
    let mut y = [0.0; C];
    for (i, yi) in y.iter_mut().enumerate() {
        *yi = r[i][i..].iter().zip(&x[i..]).map(|(a, b)| a * b).sum();
    }
    y
}

/// Solves R^T y = x then R z = y in place (z = (R^T R)^-1 x), with `d` the reciprocals of the
/// pivots (the diagonal of R, floored away from zero): each substitution step then waits for
/// a multiplication instead of a division (the chain of 2 C dependent divisions was a visible
/// part of HL's latency at N = 12).
fn inverse_step<const C: usize>(r: &[[f64; C]; C], d: &[f64; C], x: &mut [f64; C]) {
    // Forward: R^T is lower triangular, (R^T)_ij = R_ji.
    for i in 0..C {
        let mut s = x[i];
        for k in 0..i {
            s -= r[k][i] * x[k];
        }
        x[i] = s * d[i];
    }
    normalize(x); // keeps the iterate in range when s1 is ~0
    for i in (0..C).rev() {
        let s: f64 = x[i]
            - r[i][i + 1..]
                .iter()
                .zip(&x[i + 1..])
                .map(|(a, b)| a * b)
                .sum::<f64>();
        x[i] = s * d[i];
    }
    normalize(x);
}

/// Unit vector from a fixed start with no structure (not orthogonal to any simple vector).
fn start<const C: usize>(phase: f64) -> [f64; C] {
    let mut x = [0.0; C];
    for (i, v) in x.iter_mut().enumerate() {
        *v = 1.5 + (phase + 1.3 * i as f64).cos();
    }
    normalize(&mut x);
    x
}

/// The reciprocals of the diagonal of R, with zero pivots (rank deficiency) floored at
/// eps ||R||: a backward perturbation of the size of the rounding already in R, which keeps
/// the solves finite.
fn pivots<const C: usize>(r: &[[f64; C]; C], scale: f64) -> [f64; C] {
    let floor = f64::EPSILON * scale;
    let mut d = [0.0; C];
    for (i, di) in d.iter_mut().enumerate() {
        let p = r[i][i];
        *di = 1.0
            / if p.abs() >= floor {
                p
            } else if p < 0.0 {
                -floor
            } else {
                floor
            };
    }
    d
}

/// Inverse iteration from `x` until the iterate stops moving (or `max_steps`); the flag says
/// whether it stopped moving.
fn inverse_iteration<const C: usize>(
    r: &[[f64; C]; C],
    d: &[f64; C],
    mut x: [f64; C],
    max_steps: usize,
    tol: f64,
) -> ([f64; C], bool) {
    for _ in 0..max_steps {
        let mut y = x;
        inverse_step(r, d, &mut y);
        if dot(&y, &x) < 0.0 {
            for v in y.iter_mut() {
                *v = -*v;
            }
        }
        let change = y
            .iter()
            .zip(&x)
            .map(|(a, b)| (a - b) * (a - b))
            .sum::<f64>()
            .sqrt();
        x = y;
        if change <= tol {
            return (x, true);
        }
    }
    (x, false)
}

fn norm_r<const C: usize>(r: &[[f64; C]; C], x: &[f64; C]) -> f64 {
    let y = mul_r(r, x);
    dot(&y, &y).sqrt()
}

/// Rotates coordinates so that x becomes the last axis, keeping R triangular: R' = Q^T R G
/// with G^T x = e_(C-1) (column rotations in planes (k, k+1)) and Q the row rotations that
/// clear the subdiagonal entry each one creates (O(C^2) in all). The singular values of R on
/// the complement of x are then exactly those of the leading (C-1) x (C-1) block of R'; the
/// last row and column are replaced by `big` on the diagonal so that block can be iterated
/// on in place. Deflating this way, instead of iterating on R with x projected out, matters
/// when s1 ~ 0: there (R^T R)^-1 amplifies the rounding left along x by 1/s1^2 and
/// projection cannot remove what it has already swamped.
fn deflate<const C: usize>(r: &[[f64; C]; C], x: &[f64; C], big: f64) -> [[f64; C]; C] {
    let (mut r, mut x) = (*r, *x);
    for k in 0..C.saturating_sub(1) {
        let (a, b) = (x[k], x[k + 1]);
        let h = a.hypot(b);
        if h == 0.0 {
            continue;
        }
        let (c, s) = (b / h, a / h);
        x[k] = 0.0;
        x[k + 1] = h;
        for row in r.iter_mut().take(k + 2) {
            let (p, q) = (row[k], row[k + 1]);
            row[k] = c * p - s * q;
            row[k + 1] = s * p + c * q;
        }
        let (p, q) = (r[k][k], r[k + 1][k]);
        let h2 = p.hypot(q);
        if h2 == 0.0 {
            continue;
        }
        let (c2, s2) = (p / h2, q / h2);
        let (top, bottom) = r.split_at_mut(k + 1);
        for (u, v) in top[k][k..].iter_mut().zip(bottom[0][k..].iter_mut()) {
            let (p, q) = (*u, *v);
            *u = c2 * p + s2 * q;
            *v = c2 * q - s2 * p;
        }
        bottom[0][k] = 0.0;
    }
    if C > 0 {
        for row in r.iter_mut() {
            row[C - 1] = 0.0;
        }
        r[C - 1][C - 1] = big;
    }
    r
}

/// With `spectrum` false, `second` and `largest` are not estimated (returned as 0).
/// `iterated`: the inverse iteration of `certify` on the same R (the same pivots, start and
/// steps, so the same iterate), instead of running it again (near zero parallax HL's QR
/// spent ~3k instructions at N = 12 on the repeat, `hl_count 12 hl+decompose .. near`).
fn smallest_singular_vector<const C: usize>(
    r: &[[f64; C]; C],
    spectrum: bool,
    iterated: Option<([f64; C], bool)>,
) -> NullVector<C> {
    let scale = r
        .iter()
        .flat_map(|row| row.iter())
        .fold(0.0f64, |a, v| a.max(v.abs()));
    if scale == 0.0 {
        // A = 0: every vector is a null vector, and the rank test says so.
        let mut vector = SVector::<f64, C>::zeros();
        vector[0] = 1.0;
        return NullVector {
            vector,
            smallest: 0.0,
            second: 0.0,
            largest: 0.0,
        };
    }
    let (x, converged) = match iterated {
        Some(it) => it,
        None => inverse_iteration(r, &pivots(r, scale), start(0.0), MAX_STEPS, STEP_TOL),
    };
    if !converged {
        if let Some(exact) = jacobi_fallback(r) {
            return exact;
        }
    }
    let smallest = norm_r(r, &x);
    if !spectrum {
        return NullVector {
            vector: canonical_sign(x),
            smallest,
            second: 0.0,
            largest: 0.0,
        };
    }

    // Second smallest: min ||R y|| over unit y orthogonal to x (Courant-Fischer), the
    // smallest singular value of the deflated block.
    let second = if C < 2 {
        0.0
    } else {
        let big = 1e8 * scale;
        let r2 = deflate(r, &x, big);
        let d2 = pivots(&r2, scale);
        let mut y = start::<C>(0.7);
        y[C - 1] = 0.0;
        normalize(&mut y);
        let mut value = f64::INFINITY;
        for _ in 0..MAX_VALUE_STEPS {
            y = inverse_iteration(&r2, &d2, y, 1, 0.0).0;
            let v = norm_r(&r2, &y);
            let done = (value - v).abs() <= VALUE_TOL * v;
            value = v;
            if done {
                break;
            }
        }
        value
    };

    // Largest: power iteration on R^T R.
    let mut z = start::<C>(1.9);
    let mut largest = 0.0;
    for _ in 0..MAX_VALUE_STEPS {
        let rz = mul_r(r, &z);
        let v = dot(&rz, &rz).sqrt();
        let mut next = [0.0; C];
        for (i, row) in r.iter().enumerate() {
            for (n, a) in next[i..].iter_mut().zip(&row[i..]) {
                *n += a * rz[i];
            }
        }
        normalize(&mut next);
        z = next;
        let done = (v - largest).abs() <= VALUE_TOL * v;
        largest = v;
        if done {
            break;
        }
    }

    NullVector {
        vector: canonical_sign(x),
        smallest,
        second: second.max(smallest),
        largest: largest.max(second),
    }
}

/// The vector with its largest entry positive, so repeated solves of the same data agree.
fn canonical_sign<const C: usize>(x: [f64; C]) -> SVector<f64, C> {
    let vector = SVector::<f64, C>::from(x);
    let big = (0..C).fold(0, |b, j| {
        if vector[j].abs() > vector[b].abs() {
            j
        } else {
            b
        }
    });
    if vector[big] < 0.0 {
        -vector
    } else {
        vector
    }
}

/// The full SVD of R by one-sided Jacobi (slower, exact for close s1, s2); `None` if it does
/// not converge, then the caller keeps the inverse-iteration answer.
fn jacobi_fallback<const C: usize>(r: &[[f64; C]; C]) -> Option<NullVector<C>> {
    let mut cols = [[0.0f64; C]; C];
    for (i, row) in r.iter().enumerate() {
        for (j, &x) in row.iter().enumerate() {
            cols[j][i] = x;
        }
    }
    let mut v = [[0.0f64; C]; C];
    let norms = jacobi_svd(&mut cols, &mut v).ok()?;
    let mut order = [0usize; C];
    for (i, o) in order.iter_mut().enumerate() {
        *o = i;
    }
    order.sort_unstable_by(|&a, &b| norms[a].total_cmp(&norms[b]));
    let sv = |k: usize| norms[order[k]].max(0.0).sqrt();
    let mut x = v[order[0]];
    normalize(&mut x);
    Some(NullVector {
        vector: canonical_sign(x),
        smallest: sv(0),
        second: if C > 1 { sv(1) } else { 0.0 },
        largest: sv(C - 1),
    })
}

/// [`NullSpace::solve_separated`] for a system given by its normal matrix G = A^T A (full
/// symmetric C x C) instead of its rows: R is G's Cholesky factor, a pivot at or below the
/// rounding of G (C eps trace G) closing its row (G positive semi-definite of lower rank).
/// The squaring is the caller's to judge: the null vector's error is ~eps sigma_1^2 / sigma_2^2
/// rather than the QR's eps sigma_1 / sigma_2.
///
/// Errors: `Numerical` when G has a non-finite entry.
pub fn solve_separated_gram<const C: usize>(
    g: &[[f64; C]; C],
    ratio: f64,
) -> Result<(SVector<f64, C>, bool)> {
    Ok(separated(&cholesky_factor(g)?, ratio, Some(g)))
}

/// [`solve_separated_gram`] for callers with another solver to fall back on: the null vector
/// when the Cholesky certificate shows the gap above `ratio`, an uncertified one otherwise,
/// without the spectrum estimates that [`solve_separated_gram`] then forms (near zero
/// parallax, HL's eq. 30 spent ~9k instructions at N = 12 on them only to turn to its QR,
/// `hl_count`).
///
/// Errors: `Numerical` when G has a non-finite entry.
pub fn certified_null_vector_gram<const C: usize>(
    g: &[[f64; C]; C],
    ratio: f64,
) -> Result<GramNullVector<C>> {
    Ok(match certify(&cholesky_factor(g)?, ratio, Some(g)) {
        Certificate::Certified(x) => GramNullVector::Certified(canonical_sign(x)),
        Certificate::Uncertified(x, _) => GramNullVector::Uncertified(Some(canonical_sign(x))),
        Certificate::NoIteration => GramNullVector::Uncertified(None),
    })
}

/// G's Cholesky factor R (upper triangular), a pivot at or below the rounding of G
/// (C eps trace G) closing its row.
fn cholesky_factor<const C: usize>(g: &[[f64; C]; C]) -> Result<[[f64; C]; C]> {
    if g.iter().flatten().any(|v| !v.is_finite()) {
        return Err(GeometryError::Numerical {
            reason: "normal matrix is not finite",
        });
    }
    let trace: f64 = (0..C).map(|i| g[i][i]).sum();
    let tol = C as f64 * f64::EPSILON * trace;
    let mut r = [[0.0f64; C]; C];
    for i in 0..C {
        let d = g[i][i] - (0..i).map(|k| r[k][i] * r[k][i]).sum::<f64>();
        if !(d > tol) {
            continue;
        }
        let rii = d.sqrt();
        r[i][i] = rii;
        for j in i + 1..C {
            let s = g[i][j] - (0..i).map(|k| r[k][i] * r[k][j]).sum::<f64>();
            r[i][j] = s / rii;
        }
    }
    Ok(r)
}

/// Whether the smallest eigenvalue of the symmetric positive semi-definite G (full C x C) is
/// certified above `floor_sq`: for callers that only need to know that no unit x makes
/// x^T G x = ||A x||^2 that small (G = A^T A, summed over `rows` rows), which one Cholesky
/// tells without the null vector (that of G - mu I succeeds only if lambda_min > mu). mu is
/// raised by the rounding of G's sums and of the Cholesky, below (C + rows) eps trace G, so
/// the answer holds for the exact A^T A. False for a non-finite G or floor.
pub fn smallest_eigenvalue_above<const C: usize>(
    g: &[[f64; C]; C],
    floor_sq: f64,
    rows: usize,
) -> bool {
    let trace: f64 = (0..C).map(|i| g[i][i]).sum();
    let mu = floor_sq + 16.0 * (C + rows) as f64 * f64::EPSILON * trace;
    if !mu.is_finite() {
        return false;
    }
    let mut shifted = *g;
    for (i, row) in shifted.iter_mut().enumerate() {
        row[i] -= mu;
    }
    positive_definite(&mut shifted)
}
