//! Collineation paths in pixel space: the closed-form G(t) and epipole gamma(t) of Mezouar
//! Sec. 3-4 and their piecewise extension through relay images (Sec. 7).
//!
//! Conventions (shared/notes/mezouar-planner.md): x ~ G x* maps desired pixels to current
//! pixels, K^-1 G K = R + b n*^T / d* with X_cur = R X_des + b. A waypoint of a path is an image
//! I_i described relative to the desired image by
//!   M_i   = K R_i K^-1           its collineation at infinity (det 1),
//!   Phi_i = K b_i n*^T K^-1 / d* the rank-1 part, so that G_i = M_i + Phi_i,
//!   gamma_i = K b_i / d*         its epipole (eq. 27).
//! Every quantity below is computed from these matrices only: no K appears, which is why the
//! path is independent of the intrinsics once the collineations at infinity are known
//! (eq. 14-16, with R-hat^-1 in place of R-hat^T as the note corrects).

use nalgebra::{Matrix3, Vector3};

use super::spec::PathForm;
use crate::error::ControlError;

/// {g} = K log(R) K^-1 of a matrix similar to a rotation, with theta = ||log R||.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CollineationLog {
    pub g: Matrix3<f64>,
    pub theta: f64,
}

/// Scales `m` to determinant 1 with the REAL cube root (det can be negative, note on eq. 21).
pub fn unit_determinant(m: &Matrix3<f64>) -> Result<Matrix3<f64>, ControlError> {
    let d = m.determinant();
    if !d.is_finite() || d.abs() < 1e-300 {
        return Err(ControlError::Planner {
            reason: "collineation is singular",
        });
    }
    Ok(m / d.cbrt())
}

/// The logarithm of a collineation at infinity M ~ K R K^-1 (Mezouar eq. 20-22, corrected):
/// with M scaled to det 1 (eq. 23), theta = arccos((Trace(M) - 1) / 2) and
/// {g} = theta / (2 sin theta) (M - M^-1) = K log(R) K^-1. (Eq. 21 gives the log of the inverse,
/// {g0} = log(R0^T), which is the negation of this.) Errors when M is not similar to a
/// rotation, or for a half turn, whose geodesic is not unique.
pub fn collineation_log(m: &Matrix3<f64>) -> Result<CollineationLog, ControlError> {
    let m = unit_determinant(m)?;
    let inv = m.try_inverse().ok_or(ControlError::Planner {
        reason: "collineation is singular",
    })?;
    let tr = m.trace();
    // A matrix similar to a rotation has Trace(M) = Trace(M^-1) = 1 + 2 cos(theta) in [-1, 3].
    let scale = m.norm().max(1.0);
    if (tr - inv.trace()).abs() > 1e-6 * scale || !(-1.0 - 1e-6..=3.0 + 1e-6).contains(&tr) {
        return Err(ControlError::Planner {
            reason: "collineation at infinity is not similar to a rotation",
        });
    }
    let c = ((tr - 1.0) * 0.5).clamp(-1.0, 1.0);
    let theta = c.acos();
    let s = theta.sin();
    if theta > 1.0 && s < 1e-9 {
        return Err(ControlError::Planner {
            reason: "rotation of 180 deg: the geodesic is not unique",
        });
    }
    // theta / (2 sin theta) -> 1/2 as theta -> 0.
    let kappa = if theta < 1e-6 {
        0.5 + theta * theta / 12.0
    } else {
        theta / (2.0 * s)
    };
    let log = CollineationLog {
        g: (m - inv) * kappa,
        theta,
    };
    // The trace test passes for shears too: a matrix similar to a rotation is exactly the
    // exponential of its log.
    if (collineation_exp(&log, 1.0) - m).norm() > 1e-6 * scale {
        return Err(ControlError::Planner {
            reason: "collineation at infinity is not similar to a rotation",
        });
    }
    Ok(log)
}

/// Gamma(q) = exp(q {g}) = I + sin(theta q)/theta {g} + (1 - cos(theta q))/theta^2 {g}^2
/// (Mezouar eq. 19; valid because {g} is similar to theta [u]x, so {g}^3 = -theta^2 {g}).
pub fn collineation_exp(log: &CollineationLog, q: f64) -> Matrix3<f64> {
    use viservo_geometry::so3::{mcosc, sinc};
    let a = log.theta * q;
    Matrix3::identity() + log.g * (q * sinc(a)) + log.g * log.g * (q * q * mcosc(a))
}

/// One image of a path, relative to the desired image (see the module doc).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Waypoint {
    /// M_i = K R_i K^-1, det 1.
    pub ginf: Matrix3<f64>,
    /// Phi_i = K b_i n*^T K^-1 / d* (rank 1, zero for a pure rotation).
    pub phi: Matrix3<f64>,
    /// gamma_i = K b_i / d* (zero at the desired image and for a pure rotation).
    pub epipole: Vector3<f64>,
}

impl Waypoint {
    /// The desired image itself: G = I, gamma = 0.
    pub fn goal() -> Self {
        Self {
            ginf: Matrix3::identity(),
            phi: Matrix3::zeros(),
            epipole: Vector3::zeros(),
        }
    }
}

/// G, gamma and their derivatives with respect to the segment parameter s (in [0, 1]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CollineationState {
    pub g: Matrix3<f64>,
    pub epipole: Vector3<f64>,
    pub dg: Matrix3<f64>,
    pub depipole: Vector3<f64>,
    /// K R(s) K^-1, the collineation at infinity at s (for tests and for plotting).
    pub ginf: Matrix3<f64>,
}

/// One segment between two waypoints: the geodesic of the rotation and the chosen
/// translation path.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Segment {
    start: Waypoint,
    end: Waypoint,
    log: CollineationLog,
    /// M_{i-1}^-1 Phi_{i-1} and M_i^-1 Phi_i (= K R^T b n*^T K^-1 / d*: the optical centre
    /// seen from the desired frame, times n*^T K^-1), and the same for the epipoles.
    centre_phi: [Matrix3<f64>; 2],
    centre_epipole: [Vector3<f64>; 2],
    form: PathForm,
}

impl Segment {
    /// The segment from `start` to `end`; [theta_i]x = log(R_{i-1}^T R_i) (Mezouar eq. 39).
    pub fn new(start: Waypoint, end: Waypoint, form: PathForm) -> Result<Self, ControlError> {
        let inv0 = start.ginf.try_inverse().ok_or(ControlError::Planner {
            reason: "collineation at infinity is singular",
        })?;
        let inv1 = end.ginf.try_inverse().ok_or(ControlError::Planner {
            reason: "collineation at infinity is singular",
        })?;
        let log = collineation_log(&(inv0 * end.ginf))?;
        Ok(Self {
            start,
            end,
            log,
            centre_phi: [inv0 * start.phi, inv1 * end.phi],
            centre_epipole: [inv0 * start.epipole, inv1 * end.epipole],
            form,
        })
    }

    /// The rotation angle of the segment.
    pub fn angle(&self) -> f64 {
        self.log.theta
    }

    /// G(s), gamma(s) and d/ds.
    ///
    /// Rotation (both forms): M(s) = M_{i-1} Gamma(s), Gamma(s) = exp(s {g_i}), dM/ds = M {g_i}.
    /// Literal (eq. 11, 28, 38): gamma(s) = (1 - s) gamma_{i-1} + s gamma_i and
    /// G = M(s) + (1 - s) Phi_{i-1} + s Phi_i.
    /// Straight: the optical centre c*t_c = -R^T b moves on a line, so R^T b interpolates
    /// linearly: b(s) = R(s) ((1 - s) R_{i-1}^T b_{i-1} + s R_i^T b_i), i.e.
    /// gamma(s) = M(s) ((1 - s) M_{i-1}^-1 gamma_{i-1} + s M_i^-1 gamma_i), same for Phi. With two
    /// images this is G(q) = Gamma(q) (G0 - q Phi0), gamma(q) = (1 - q) Gamma(q) gamma0
    /// (mezouar-planner.md).
    pub fn at(&self, s: f64) -> CollineationState {
        let gamma = collineation_exp(&self.log, s);
        let m = self.start.ginf * gamma;
        let dm = m * self.log.g;
        let (phi, dphi, e, de) = match self.form {
            PathForm::Literal => (
                self.start.phi * (1.0 - s) + self.end.phi * s,
                self.end.phi - self.start.phi,
                self.start.epipole * (1.0 - s) + self.end.epipole * s,
                self.end.epipole - self.start.epipole,
            ),
            PathForm::Straight => {
                let [c0, c1] = self.centre_phi;
                let [e0, e1] = self.centre_epipole;
                let cp = c0 * (1.0 - s) + c1 * s;
                let ce = e0 * (1.0 - s) + e1 * s;
                (
                    m * cp,
                    dm * cp + m * (c1 - c0),
                    m * ce,
                    dm * ce + m * (e1 - e0),
                )
            }
        };
        CollineationState {
            g: m + phi,
            epipole: e,
            dg: dm + dphi,
            depipole: de,
            ginf: m,
        }
    }
}

/// Real roots of a x^3 + b x^2 + c x + d = 0 (a != 0), by the trigonometric / Cardano method,
/// polished by Newton steps. Returns the roots and how many there are.
pub fn real_cubic_roots(a: f64, b: f64, c: f64, d: f64) -> ([f64; 3], usize) {
    let (p0, p1, p2) = (b / a, c / a, d / a);
    // Depressed cubic t^3 + p t + q with x = t - p0/3.
    let p = p1 - p0 * p0 / 3.0;
    let q = 2.0 * p0 * p0 * p0 / 27.0 - p0 * p1 / 3.0 + p2;
    let shift = -p0 / 3.0;
    let disc = q * q / 4.0 + p * p * p / 27.0;
    let mut roots = [0.0; 3];
    let count;
    if disc > 0.0 {
        let sq = disc.sqrt();
        roots[0] = (-q / 2.0 + sq).cbrt() + (-q / 2.0 - sq).cbrt() + shift;
        count = 1;
    } else {
        let r = (-p / 3.0).max(0.0).sqrt();
        let arg = if r > 0.0 {
            (3.0 * q / (2.0 * p * r)).clamp(-1.0, 1.0)
        } else {
            0.0
        };
        let phi = arg.acos() / 3.0;
        for (k, root) in roots.iter_mut().enumerate() {
            *root = 2.0 * r * (phi - 2.0 * std::f64::consts::PI * k as f64 / 3.0).cos() + shift;
        }
        count = 3;
    }
    for root in roots.iter_mut().take(count) {
        for _ in 0..3 {
            let x = *root;
            let f = ((x + p0) * x + p1) * x + p2;
            let df = (3.0 * x + 2.0 * p0) * x + p1;
            if df.abs() > 1e-300 {
                *root = x - f / df;
            }
        }
    }
    (roots, count)
}

/// The double eigenvalue alpha of a matrix alpha (I + u v^T): the scale that makes
/// G / alpha - I of rank one. It is a root of 2 alpha^3 - T alpha^2 + D = 0 (Mezouar eq. 26,
/// with T = Trace, D = det), which may have three real roots: the right one is the one for
/// which G - alpha I has rank one (mezouar-planner.md). Returns alpha and the rank-one residual
/// (second singular value of G - alpha I over |alpha|; 0 for exact data).
pub fn rank_one_scale(g: &Matrix3<f64>) -> Option<(f64, f64)> {
    let (t, d) = (g.trace(), g.determinant());
    let (roots, count) = real_cubic_roots(2.0, -t, 0.0, d);
    let mut best: Option<(f64, f64)> = None;
    for &alpha in roots.iter().take(count) {
        if alpha.abs() < 1e-300 || !alpha.is_finite() {
            continue;
        }
        let sv = (g - Matrix3::identity() * alpha).singular_values();
        let mut s = [sv[0], sv[1], sv[2]];
        s.sort_by(|a, b| b.total_cmp(a));
        let score = s[1] / alpha.abs();
        if best.is_none_or(|(_, b)| score < b) {
            best = Some((alpha, score));
        }
    }
    best
}

/// [`rank_one_scale`], accepting the best root unless it is clearly not of that form (noisy
/// images leave G only close to it).
pub fn double_eigenvalue(g: &Matrix3<f64>) -> Result<f64, ControlError> {
    match rank_one_scale(g) {
        Some((alpha, score)) if score < 0.05 => Ok(alpha),
        _ => Err(ControlError::Planner {
            reason: "no scale makes G - alpha I of rank one: not a translation-like collineation",
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cubic_roots_one_and_three_real() {
        // (x - 1)(x - 2)(x + 3) = x^3 - 7x + 6.
        let (r, n) = real_cubic_roots(1.0, 0.0, -7.0, 6.0);
        let mut r = r[..n].to_vec();
        r.sort_by(f64::total_cmp);
        assert_eq!(n, 3);
        assert!(
            (r[0] + 3.0).abs() < 1e-12 && (r[1] - 1.0).abs() < 1e-12 && (r[2] - 2.0).abs() < 1e-12
        );
        // x^3 + x + 1: one real root.
        let (r, n) = real_cubic_roots(1.0, 0.0, 1.0, 1.0);
        assert_eq!(n, 1);
        assert!((r[0].powi(3) + r[0] + 1.0).abs() < 1e-12);
    }

    #[test]
    fn eq_26_picks_the_double_eigenvalue_among_three_real_roots() {
        // G = alpha (I + u v^T) with alpha = 2, v.u = 0.5: eq. 26 is 2 a^3 - T a^2 + D = 0 with
        // T = 7, D = 12, whose roots are 2 (the double eigenvalue) and (3 +- sqrt 57) / 4.
        let u = Vector3::new(1.0, 0.0, 0.0);
        let v = Vector3::new(0.5, 2.0, -1.0);
        let g = (Matrix3::identity() + u * v.transpose()) * 2.0;
        let (roots, n) = real_cubic_roots(2.0, -g.trace(), 0.0, g.determinant());
        assert_eq!(n, 3);
        assert!(roots
            .iter()
            .all(|r| (2.0 * r.powi(3) - 7.0 * r * r + 12.0).abs() < 1e-9));
        assert!((double_eigenvalue(&g).unwrap() - 2.0).abs() < 1e-12);
    }
}
