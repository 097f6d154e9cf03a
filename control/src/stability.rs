//! Stability conditions of the 2.5D law under calibration errors and a wrong d-hat*
//! (Malis Sec. 4, eq. 64-95, Appendices B-C).
//!
//! Notation: A the true intrinsics, A-hat the estimate, dA = A-hat^-1 A (Malis eq. 40), dA11
//! its 2x2 pixel-length block, dp0 its principal-point column; a = alpha_u/alpha-hat_u,
//! b = alpha_v/alpha-hat_v; gamma-bar = tan(vision angle); nu = (d-hat*/d*) ||dA^-T n*||
//! (eq. 66). Norms are spectral (l2) norms, as in Appendix B.
//!
//! Corrections of the printed text (each checked numerically, see the tests):
//! - eq. 92 divides by 2 c0; the roots of c2 nu^2 + c1 nu + c0 are (-c1 +- sqrt(..)) / (2 c2)
//!   (the two agree only when c0 = c2, e.g. with perfect calibration).
//! - eq. 89-90 are garbled; expanding (81) gives c2 = K (P - s)^2, c1 = 2 s K (P - s) - S,
//!   c0 = K with s = sign(1 - nu), K the left side of (81) without its nu-dependent factor,
//!   P = ||I - dA11|| + ||dp0|| and S = sigma2 sigma3.
//! - eq. 93-94 (0.24 < d-hat*/d* < 4.22 at gamma-bar = 0.364) follow from condition (77)
//!   of Theorem 2 with ||dA|| = mu = 1, not from (81): the bound ||dA|| <= ||dA11|| +
//!   sqrt(1 + ||dp0||^2) used by the corollary is 2 for dA = I, which gives the narrower
//!   0.47 < nu < 2.15. `d_ratio_interval` is therefore computed from (77) (worst case over the
//!   rotation axis, mu = 1 / sigma_min(dA)), and equals eq. 94 with perfect calibration.
//! - In Sec. 4.2 the 56 deg bound of |delta-phi| is eq. 85 for b/a = 9/16, i.e.
//!   alpha_u/alpha_v = 4/3 with alpha-hat_u/alpha-hat_v = 3/4 (the text swaps the two ratios;
//!   as printed, eq. 85 gives 69 deg).
//! - NOT reproduced: the Fig. 12 example (0.60 < nu < 1.26 for a = b = 1.5, delta-phi = 5 deg,
//!   ||dp0|| = 0.0875). Condition (81) as printed has no solution there; (77) gives
//!   0.59 < nu < 1.35. `paper_examples` prints both next to the paper's numbers.

use nalgebra::{Matrix2, Matrix3, Vector3};
use serde::Serialize;
use viservo_geometry::CameraIntrinsics;

use crate::error::ControlError;

/// What the analysis is run on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StabilityInput {
    /// The true intrinsics A.
    pub camera: CameraIntrinsics,
    /// The controller's estimate A-hat.
    pub estimate: CameraIntrinsics,
    /// d-hat*/d*.
    pub d_ratio: f64,
    /// The vision angle psi (radians): gamma-bar = tan(psi) bounds sqrt(x^2 + y^2).
    pub vision_angle: f64,
    /// n*, the normal of the reference plane in the desired frame (made unit).
    pub normal: Vector3<f64>,
}

/// Every quantity of Sec. 4, in the paper's names.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StabilityReport {
    pub gamma_bar: f64,
    /// g^2(gamma-bar) (eq. 78).
    pub g2: f64,
    /// dA = A-hat^-1 A, row-major.
    pub delta_a: [[f64; 3]; 3],
    /// a = alpha_u / alpha-hat_u and b = alpha_v / alpha-hat_v.
    pub alpha_u_ratio: f64,
    pub alpha_v_ratio: f64,
    /// ||dp0||: the true principal point read with A-hat (normalised units).
    pub principal_point_error: f64,
    /// Local asymptotic stability, Theorem 1 (eq. 69).
    pub local_stability: bool,
    /// nu = (d-hat*/d*) ||dA^-T n*|| (eq. 66).
    pub nu: f64,
    /// mu = 1/||dA u|| at its worst over the rotation axes u: 1 / sigma_min(dA).
    pub mu_max: f64,
    /// Theorem 2: sigma (74), sigma1 (75), sigma2 (76), both sides of (77) at `mu_max`.
    pub sigma: f64,
    pub sigma1: f64,
    pub sigma2: f64,
    pub theorem2_lhs: f64,
    pub theorem2_rhs: f64,
    pub theorem2_holds: bool,
    /// Corollary: sigma (79), sigma3 (80), sigma' (82), both sides of (81).
    pub sigma3: f64,
    pub sigma_prime: f64,
    pub corollary_lhs: f64,
    pub corollary_rhs: f64,
    pub corollary_holds: bool,
    /// The nu interval of the corollary (eq. 88-92); `None` when empty.
    pub nu_interval: Option<[f64; 2]>,
    /// The nu interval of condition (77) at `mu_max`.
    pub nu_interval_theorem2: Option<[f64; 2]>,
    /// d-hat*/d* interval: `nu_interval_theorem2` / ||dA^-T n*|| (eq. 94 when calibrated).
    pub d_ratio_interval: Option<[f64; 2]>,
    /// The closed form of eq. 94 (perfect calibration).
    pub d_ratio_interval_eq94: [f64; 2],
    /// d-hat*/d* interval valid for every normal n* (eq. 95 from the corollary's nu interval).
    pub d_ratio_interval_any_normal: Option<[f64; 2]>,
    /// Bound of |delta-phi| (eq. 85), degrees, for these a and b.
    pub skew_bound_deg: f64,
    /// Bound of ||dp0|| (eq. 87).
    pub principal_point_bound: f64,
}

/// g^2(gamma) = (2 + gamma^2 + sqrt(gamma^2 (gamma^2 + 4)))/2 (1 + gamma^2) (Malis eq. 78, 114):
/// ||L_v||^2 ||p||^2 at the border of the field of view.
pub fn g2(gamma: f64) -> f64 {
    let g = gamma * gamma;
    (2.0 + g + (g * (g + 4.0)).sqrt()) * 0.5 * (1.0 + g)
}

/// Closed form of Malis eq. 94: the d-hat*/d* interval with perfect calibration.
pub fn d_ratio_interval_calibrated(gamma_bar: f64) -> [f64; 2] {
    let g = g2(gamma_bar);
    let r = (g + 1.0).sqrt();
    [1.0 + 2.0 * (1.0 - r) / g, 1.0 + 2.0 * (1.0 + r) / g]
}

/// Bound of |delta-phi| (Malis eq. 85), degrees: arctan(2 sqrt(b / a)) with
/// a = alpha_u/alpha-hat_u, b = alpha_v/alpha-hat_v, for alpha-hat_uv = 0.
pub fn skew_bound_deg(a: f64, b: f64) -> f64 {
    (2.0 * (b / a).sqrt()).atan().to_degrees()
}

fn norm2(m: &Matrix3<f64>) -> f64 {
    m.singular_values().max()
}

fn norm2_2(m: &Matrix2<f64>) -> f64 {
    m.singular_values().max()
}

/// The interval of nu > 0 where K (nu P + |1 - nu|)^2 < nu S (the form of both (77) and (81)),
/// solved branch by branch on s = sign(1 - nu) (Malis eq. 88-92, with the roots over 2 c2).
pub fn nu_interval(k: f64, p: f64, s_rhs: f64) -> Option<[f64; 2]> {
    if !(k > 0.0 && s_rhs > 0.0 && p >= 0.0) {
        return None;
    }
    let branch = |s: f64| -> Option<[f64; 2]> {
        let (c2, c1, c0) = (k * (p - s) * (p - s), 2.0 * s * k * (p - s) - s_rhs, k);
        let (lo, hi) = if c2.abs() < 1e-300 {
            // c1 nu + c0 < 0.
            if c1 >= 0.0 {
                return None;
            }
            (-c0 / c1, f64::INFINITY)
        } else {
            let disc = c1 * c1 - 4.0 * c2 * c0;
            if disc <= 0.0 {
                return None;
            }
            let r = disc.sqrt();
            ((-c1 - r) / (2.0 * c2), (-c1 + r) / (2.0 * c2))
        };
        let (dom_lo, dom_hi) = if s > 0.0 {
            (0.0, 1.0)
        } else {
            (1.0, f64::INFINITY)
        };
        let (lo, hi) = (lo.max(dom_lo), hi.min(dom_hi));
        (lo < hi).then_some([lo, hi])
    };
    match (branch(1.0), branch(-1.0)) {
        (Some(a), Some(b)) => Some([a[0], b[1]]),
        (Some(a), None) => Some(a),
        (None, Some(b)) => Some(b),
        (None, None) => None,
    }
}

/// Runs the analysis of Malis Sec. 4.
pub fn analyze(input: &StabilityInput) -> Result<StabilityReport, ControlError> {
    input.camera.validate()?;
    input.estimate.validate()?;
    if !(input.d_ratio.is_finite() && input.d_ratio > 0.0) {
        return Err(ControlError::InvalidParameter {
            name: "d_ratio",
            reason: "must be finite and > 0",
        });
    }
    let psi = input.vision_angle;
    if !(psi.is_finite() && psi > 0.0 && psi < std::f64::consts::FRAC_PI_2) {
        return Err(ControlError::InvalidParameter {
            name: "vision_angle",
            reason: "must be in (0, 90) degrees",
        });
    }
    let nn = input.normal.norm();
    if !(nn.is_finite() && nn > 0.0) {
        return Err(ControlError::InvalidParameter {
            name: "normal",
            reason: "must be finite and non-zero",
        });
    }
    let normal = input.normal / nn;
    let gamma_bar = psi.tan();
    let g2v = g2(gamma_bar);
    let da: Matrix3<f64> = input.estimate.inverse_matrix() * input.camera.matrix(); // Malis eq. 40
    let da11 = da.fixed_view::<2, 2>(0, 0).into_owned();
    let dp0 = (da[(0, 2)] * da[(0, 2)] + da[(1, 2)] * da[(1, 2)]).sqrt();
    let (a, b, c) = (da[(0, 0)], da[(1, 1)], da[(0, 1)]);
    let one_plus_g = 1.0 + gamma_bar * gamma_bar;

    // Theorem 1 (eq. 69): alpha-hat_u/alpha_u, alpha-hat_v/alpha_v, d-hat*/d* > 0.
    let local_stability = a > 0.0 && b > 0.0 && input.d_ratio > 0.0;
    let da_inv_t = da
        .try_inverse()
        .ok_or(ControlError::Singular {
            reason: "dA is singular",
        })?
        .transpose();
    let nu = input.d_ratio * (da_inv_t * normal).norm(); // eq. 66
    let sv = da.singular_values();
    let mu_max = 1.0 / sv.min();

    // Theorem 2 (eq. 74-77).
    let sigma = a + b - ((a - b) * (a - b) + c * c).sqrt();
    let i_da = norm2(&(Matrix3::identity() - da));
    let sigma1 = sigma + 1.0 - ((sigma - 1.0).powi(2) + i_da * i_da * one_plus_g).sqrt();
    let sigma2 = sigma + 1.0 - ((sigma - 1.0).powi(2) + dp0 * dp0).sqrt();
    let da_n = norm2(&da);
    let k2 = mu_max * da_n * da_n * g2v;
    let theorem2_lhs = k2 * (nu * i_da + (1.0 - nu).abs()).powi(2);
    let theorem2_rhs = nu * sigma1 * sigma2;
    let theorem2_holds = local_stability
        && sigma > 0.0
        && sigma1 > 0.0
        && sigma2 > 0.0
        && theorem2_lhs < theorem2_rhs;

    // Corollary (eq. 79-82).
    let i_da11 = norm2_2(&(Matrix2::identity() - da11));
    let da11_n = norm2_2(&da11);
    let p = i_da11 + dp0;
    let sigma3 = sigma + 1.0 - ((sigma - 1.0).powi(2) + p * p * one_plus_g).sqrt();
    let sigma_prime = (da11.transpose() * da11).symmetric_eigenvalues().min(); // eq. 82 / 123
    let mu_bound_den = sigma_prime + 1.0
        - ((sigma_prime - 1.0).powi(2) + 4.0 * da11_n * da11_n * dp0 * dp0).sqrt();
    let dc = da11_n + (1.0 + dp0 * dp0).sqrt();
    let k81 = if mu_bound_den > 0.0 {
        std::f64::consts::SQRT_2 * dc * dc * g2v / mu_bound_den.sqrt()
    } else {
        f64::INFINITY
    };
    let corollary_lhs = k81 * (nu * p + (1.0 - nu).abs()).powi(2);
    let corollary_rhs = nu * sigma2 * sigma3;
    let corollary_holds =
        local_stability && sigma > 0.0 && sigma3 > 0.0 && corollary_lhs < corollary_rhs;

    let nu_iv = if sigma > 0.0 && sigma3 > 0.0 && k81.is_finite() {
        nu_interval(k81, p, sigma2 * sigma3)
    } else {
        None
    };
    let nu_iv2 = if sigma > 0.0 && sigma1 > 0.0 && sigma2 > 0.0 {
        nu_interval(k2, i_da, sigma1 * sigma2)
    } else {
        None
    };
    let scale = (da_inv_t * normal).norm();
    let d_ratio_interval = nu_iv2.map(|[lo, hi]| [lo / scale, hi / scale]);
    let svi = da_inv_t.singular_values();
    let d_ratio_interval_any_normal = nu_iv
        .map(|[lo, hi]| [lo / svi.min(), hi / svi.max()])
        .filter(|[lo, hi]| lo < hi);

    Ok(StabilityReport {
        gamma_bar,
        g2: g2v,
        delta_a: [
            [da[(0, 0)], da[(0, 1)], da[(0, 2)]],
            [da[(1, 0)], da[(1, 1)], da[(1, 2)]],
            [da[(2, 0)], da[(2, 1)], da[(2, 2)]],
        ],
        alpha_u_ratio: a,
        alpha_v_ratio: b,
        principal_point_error: dp0,
        local_stability,
        nu,
        mu_max,
        sigma,
        sigma1,
        sigma2,
        theorem2_lhs,
        theorem2_rhs,
        theorem2_holds,
        sigma3,
        sigma_prime,
        corollary_lhs,
        corollary_rhs,
        corollary_holds,
        nu_interval: nu_iv,
        nu_interval_theorem2: nu_iv2,
        d_ratio_interval,
        d_ratio_interval_eq94: d_ratio_interval_calibrated(gamma_bar),
        d_ratio_interval_any_normal,
        skew_bound_deg: skew_bound_deg(a, b),
        principal_point_bound: 2.0 * sigma.max(0.0).sqrt() / one_plus_g.sqrt() - i_da11,
    })
}

/// Intrinsics for the paper's parameterisation: A-hat = I (normalised, alpha-hat_uv = 0) and
/// A with alpha_u = a, alpha_v = b, alpha_uv = a cot(phi) = a tan(delta-phi) (Malis eq. 8 with
/// phi = pi/2 - delta-phi) and principal point dp0: then dA = A exactly.
pub fn intrinsics_from_ratios(
    a: f64,
    b: f64,
    delta_phi: f64,
    dp0: (f64, f64),
) -> Result<(CameraIntrinsics, CameraIntrinsics), ControlError> {
    let camera = CameraIntrinsics::new(a, b, dp0.0, dp0.1, a * delta_phi.tan())?;
    let estimate = CameraIntrinsics::new(1.0, 1.0, 0.0, 0.0, 0.0)?;
    Ok((camera, estimate))
}

/// One number of Malis Sec. 4.2 recomputed.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PaperExample {
    pub what: &'static str,
    pub paper: &'static str,
    pub computed: String,
}

/// Recomputes the numbers quoted in Malis Sec. 4.2.
pub fn paper_examples() -> Result<Vec<PaperExample>, ControlError> {
    let deg = |d: f64| d.to_radians();
    let gamma20 = 20f64.to_radians();
    let mut out = Vec::new();
    let [lo, hi] = d_ratio_interval_calibrated(gamma20.tan());
    out.push(PaperExample {
        what: "eq. 94, perfect calibration, 20 deg vision angle",
        paper: "0.24 < d-hat*/d* < 4.22",
        computed: format!("{lo:.2} < d-hat*/d* < {hi:.2}"),
    });
    out.push(PaperExample {
        what: "eq. 85, ratios well estimated (b/a = 1)",
        paper: "|delta-phi| < 63 deg",
        computed: format!("|delta-phi| < {:.1} deg", skew_bound_deg(1.0, 1.0)),
    });
    out.push(PaperExample {
        what: "eq. 85, alpha-hat_u/alpha-hat_v = 1/5, alpha_u/alpha_v = 5 (b/a = 1/25)",
        paper: "|delta-phi| < 22 deg",
        computed: format!("|delta-phi| < {:.1} deg", skew_bound_deg(5.0, 1.0 / 5.0)),
    });
    out.push(PaperExample {
        what: "eq. 85, alpha_u/alpha_v = 4/3, alpha-hat_u/alpha-hat_v = 3/4 (b/a = 9/16; the text swaps the ratios)",
        paper: "|delta-phi| < 56 deg",
        computed: format!("|delta-phi| < {:.1} deg", skew_bound_deg(4.0 / 3.0, 3.0 / 4.0)),
    });
    // Fig. 12 example: a = b = 1.5, delta-phi = 5 deg, ||dp0|| = 0.0875, gamma-bar = 0.364.
    let (camera, estimate) = intrinsics_from_ratios(1.5, 1.5, deg(5.0), (0.0875, 0.0))?;
    let r = analyze(&StabilityInput {
        camera,
        estimate,
        d_ratio: 1.0,
        vision_angle: gamma20,
        normal: Vector3::z(),
    })?;
    let fmt = |iv: Option<[f64; 2]>, name: &str| match iv {
        Some([lo, hi]) => format!("{lo:.2} < {name} < {hi:.2}"),
        None => "empty".to_string(),
    };
    out.push(PaperExample {
        what: "eq. 92 (corollary, as printed), a = b = 1.5, delta-phi = 5 deg, ||dp0|| = 0.0875",
        paper: "0.60 < nu < 1.26 (NOT reproduced: read from Fig. 12)",
        computed: fmt(r.nu_interval, "nu"),
    });
    out.push(PaperExample {
        what: "same case, condition (77) of Theorem 2 (worst rotation axis)",
        paper: "0.60 < nu < 1.26 (NOT reproduced: read from Fig. 12)",
        computed: fmt(r.nu_interval_theorem2, "nu"),
    });
    Ok(out)
}
