//! Interpolating uniform cubic B-spline of a sampled vector-valued path (Mezouar Sec. 8: "the
//! discretised trajectories are interpolated using cubic B-spline functions").
//!
//! Knots at u = 0, 1, ..., K; the curve through the data D_0..D_K is
//!   C(u) = sum_j c_j B(u - j),   C(k) = (c_{k-1} + 4 c_k + c_{k+1}) / 6 = D_k,
//! with natural end conditions (C'' = 0 at both ends, i.e. c_{-1} = 2 c_0 - c_1, which makes
//! c_0 = D_0 and c_K = D_K). The interior control points solve a tridiagonal system
//! (Thomas algorithm, diagonally dominant so always stable). Evaluation is allocation-free.

use crate::error::ControlError;

/// A cubic B-spline through `K + 1` samples of dimension `dim`.
#[derive(Debug, Clone, PartialEq)]
pub struct CubicBSpline {
    dim: usize,
    /// Control points c_{-1} .. c_{K+1}, `dim` values each (row-major).
    control: Vec<f64>,
    /// K, the number of intervals.
    intervals: usize,
}

impl CubicBSpline {
    /// Interpolates `data` (`samples` rows of `dim` values, row-major), `samples >= 2`.
    pub fn interpolate(data: &[f64], dim: usize) -> Result<Self, ControlError> {
        if dim == 0 || !data.len().is_multiple_of(dim) || data.len() / dim < 2 {
            return Err(ControlError::Planner {
                reason: "a spline needs at least two samples",
            });
        }
        if !data.iter().all(|v| v.is_finite()) {
            return Err(ControlError::Planner {
                reason: "spline data are not finite",
            });
        }
        let k = data.len() / dim - 1;
        let at = |i: usize, d: usize| data[i * dim + d];
        // c_0..c_K; interior 1..K-1 from c_{i-1} + 4 c_i + c_{i+1} = 6 D_i.
        let mut c = vec![0.0; (k + 1) * dim];
        for d in 0..dim {
            c[d] = at(0, d);
            c[k * dim + d] = at(k, d);
        }
        if k >= 2 {
            let m = k - 1; // unknowns c_1..c_{K-1}
            let mut cp = vec![0.0; m]; // modified super-diagonal
            let mut dp = vec![0.0; m * dim];
            for i in 0..m {
                let denom = 4.0 - if i > 0 { cp[i - 1] } else { 0.0 };
                cp[i] = 1.0 / denom;
                for d in 0..dim {
                    let mut rhs = 6.0 * at(i + 1, d);
                    if i == 0 {
                        rhs -= c[d];
                    } else {
                        rhs -= dp[(i - 1) * dim + d];
                    }
                    if i == m - 1 {
                        rhs -= c[k * dim + d];
                    }
                    dp[i * dim + d] = rhs / denom;
                }
            }
            for i in (0..m).rev() {
                for d in 0..dim {
                    let next = if i + 1 < m { c[(i + 2) * dim + d] } else { 0.0 };
                    let val = dp[i * dim + d] - if i + 1 < m { cp[i] * next } else { 0.0 };
                    c[(i + 1) * dim + d] = val;
                }
            }
        }
        // Ghost control points from the natural end conditions.
        let mut control = Vec::with_capacity((k + 3) * dim);
        for d in 0..dim {
            control.push(2.0 * c[d] - c[dim + d]);
        }
        control.extend_from_slice(&c);
        for d in 0..dim {
            control.push(2.0 * c[k * dim + d] - c[(k - 1) * dim + d]);
        }
        Ok(Self {
            dim,
            control,
            intervals: k,
        })
    }

    pub fn dim(&self) -> usize {
        self.dim
    }

    /// K: the parameter runs over [0, K].
    pub fn intervals(&self) -> usize {
        self.intervals
    }

    /// Component `d` of C(u) and of dC/du; u is clamped to [0, K]. No allocation.
    pub fn eval_component(&self, u: f64, d: usize) -> (f64, f64) {
        let (seg, b, db) = self.basis(u);
        let (mut v, mut dv) = (0.0, 0.0);
        for j in 0..4 {
            let c = self.control[(seg + j) * self.dim + d];
            v += b[j] * c;
            dv += db[j] * c;
        }
        (v, dv)
    }

    /// The segment of u and the four basis values and derivatives there.
    fn basis(&self, u: f64) -> (usize, [f64; 4], [f64; 4]) {
        let u = u.clamp(0.0, self.intervals as f64);
        let seg = (u.floor() as usize).min(self.intervals - 1);
        let s = u - seg as f64;
        // Uniform cubic B-spline basis on [seg, seg + 1] with control points seg-1 .. seg+2
        // (stored at offsets seg .. seg+3 because of the ghost point c_{-1}).
        let s2 = s * s;
        let s3 = s2 * s;
        let b = [
            (1.0 - s).powi(3) / 6.0,
            (3.0 * s3 - 6.0 * s2 + 4.0) / 6.0,
            (-3.0 * s3 + 3.0 * s2 + 3.0 * s + 1.0) / 6.0,
            s3 / 6.0,
        ];
        let db = [
            -(1.0 - s).powi(2) / 2.0,
            (3.0 * s2 - 4.0 * s) / 2.0,
            (-3.0 * s2 + 2.0 * s + 1.0) / 2.0,
            s2 / 2.0,
        ];
        (seg, b, db)
    }

    /// Writes C(u) into `value` and dC/du into `deriv` (both `dim` long); u is clamped to
    /// [0, K]. No allocation.
    pub fn eval(&self, u: f64, value: &mut [f64], deriv: &mut [f64]) {
        for d in 0..self.dim {
            (value[d], deriv[d]) = self.eval_component(u, d);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interpolates_the_samples_and_reproduces_lines() {
        let data: Vec<f64> = (0..7)
            .flat_map(|k| [k as f64 * 2.0 + 1.0, (k as f64).sin()])
            .collect();
        let sp = CubicBSpline::interpolate(&data, 2).unwrap();
        let (mut v, mut d) = ([0.0; 2], [0.0; 2]);
        for k in 0..7 {
            sp.eval(k as f64, &mut v, &mut d);
            assert!((v[0] - data[2 * k]).abs() < 1e-12 && (v[1] - data[2 * k + 1]).abs() < 1e-12);
            // A straight line is reproduced exactly, with its slope.
            assert!((d[0] - 2.0).abs() < 1e-12);
        }
        // Derivative by finite differences.
        let h = 1e-6;
        let (mut a, mut b) = ([0.0; 2], [0.0; 2]);
        sp.eval(2.3 - h, &mut a, &mut d);
        sp.eval(2.3 + h, &mut b, &mut d);
        sp.eval(2.3, &mut v, &mut d);
        assert!(((b[1] - a[1]) / (2.0 * h) - d[1]).abs() < 1e-8);
        assert!(CubicBSpline::interpolate(&[1.0], 1).is_err());
        assert!(CubicBSpline::interpolate(&[1.0, f64::NAN], 1).is_err());
    }
}
