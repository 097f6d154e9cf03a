//! Interaction matrices of image points, of the 2.5D extended image coordinates and of theta-u.
//!
//! Screws are T = (v, w) = (vx, vy, vz, wx, wy, wz) in the current camera frame (ViSP's order).

use nalgebra::{Matrix2x6, Matrix3, Matrix6, SymmetricEigen, Vector2, Vector3, Vector6};
use viservo_geometry::so3;

use crate::error::ControlError;

/// Interaction matrix of a normalised image point (x, y) at depth z (Malis eq. 47):
/// d(x, y)/dt = L T.
pub fn point_interaction(x: f64, y: f64, z: f64) -> Matrix2x6<f64> {
    let iz = 1.0 / z;
    Matrix2x6::new(
        -iz,
        0.0,
        x * iz,
        x * y,
        -(1.0 + x * x),
        y,
        0.0,
        -iz,
        y * iz,
        1.0 + y * y,
        -x * y,
        -x,
    )
}

/// L_v of the extended image coordinates (Malis eq. 56), upper triangular.
pub fn extended_lv(x: f64, y: f64) -> Matrix3<f64> {
    Matrix3::new(-1.0, 0.0, x, 0.0, -1.0, y, 0.0, 0.0, -1.0)
}

/// Inverse of [`extended_lv`] in closed form: L_v = -(I - N) with N = [[0, 0, x], [0, 0, y],
/// [0, 0, 0]] nilpotent (N^2 = 0), so L_v^-1 = -(I + N).
pub fn extended_lv_inverse(x: f64, y: f64) -> Matrix3<f64> {
    Matrix3::new(-1.0, 0.0, -x, 0.0, -1.0, -y, 0.0, 0.0, -1.0)
}

/// L_omega of the extended image coordinates (x, y, log Z/d*) (Malis eq. 58, the printed
/// matrix). It equals -L_v [p]x with p = (x, y, 1): the text's "L_v [p]x" drops that sign,
/// the matrix itself (which matches the rotational part of eq. 47) is the right one.
pub fn extended_lw(x: f64, y: f64) -> Matrix3<f64> {
    Matrix3::new(
        x * y,
        -(1.0 + x * x),
        y,
        1.0 + y * y,
        -x * y,
        -x,
        -y,
        x,
        0.0,
    )
}

/// Interaction matrix of theta-u of c*R_c (the current frame seen from the desired one):
/// d(theta u)/dt = L_w w with
/// L_w = I + (theta/2)[u]x + (1 - sinc(theta)/sinc^2(theta/2))[u]x^2
/// (ViSP's vpFeatureThetaU for cdRc; geometry-pitfalls.md item 1; checked by finite
/// differences in the tests). L_w (theta u) = theta u, so w = -lambda theta-u gives
/// exactly d(theta u)/dt = -lambda theta u (Malis eq. 50, 61).
pub fn theta_u_interaction(theta_u: &Vector3<f64>) -> Matrix3<f64> {
    let theta = theta_u.norm();
    if theta < 1e-12 {
        return Matrix3::identity();
    }
    let u = theta_u / theta;
    let ux = so3::skew(&u);
    let half = so3::sinc(theta * 0.5);
    Matrix3::identity() + ux * (theta * 0.5) + ux * ux * (1.0 - so3::sinc(theta) / (half * half))
}

/// Accumulates L^T L and L^T e over 2x6 point blocks, so that L^+ e of a 2N x 6 stacked
/// system is computed with fixed 6x6 storage whatever N (no allocation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NormalEquations6 {
    ltl: Matrix6<f64>,
    lte: Vector6<f64>,
    rows: usize,
}

impl Default for NormalEquations6 {
    fn default() -> Self {
        Self::new()
    }
}

impl NormalEquations6 {
    pub fn new() -> Self {
        Self {
            ltl: Matrix6::zeros(),
            lte: Vector6::zeros(),
            rows: 0,
        }
    }

    /// Adds the two rows `l` of one point with its error `e`.
    pub fn push(&mut self, l: &Matrix2x6<f64>, e: &Vector2<f64>) {
        self.ltl += l.transpose() * l;
        self.lte += l.transpose() * e;
        self.rows += 2;
    }

    /// Number of rows pushed.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// L^+ e, the minimum-norm least-squares solution of L x = e (like ViSP's pseudoInverse:
    /// singular directions below 1e-6 of the largest singular value are dropped). Computed from
    /// the eigen-decomposition of L^T L: fixed-size, no allocation.
    pub fn solve(&self) -> Result<Vector6<f64>, ControlError> {
        if !self
            .ltl
            .iter()
            .chain(self.lte.iter())
            .all(|v| v.is_finite())
        {
            return Err(ControlError::Singular {
                reason: "interaction matrix is not finite",
            });
        }
        let eig = SymmetricEigen::new(self.ltl);
        let max = eig.eigenvalues.iter().fold(0.0_f64, |m, v| m.max(*v));
        if max <= 0.0 {
            return Err(ControlError::Singular {
                reason: "interaction matrix is zero",
            });
        }
        // Singular values s_i = sqrt(eig_i): keep s_i > 1e-6 s_max, i.e. eig_i > 1e-12 eig_max.
        let threshold = max * 1e-12;
        let mut x = Vector6::zeros();
        for i in 0..6 {
            let ev = eig.eigenvalues[i];
            if ev > threshold {
                let q = eig.eigenvectors.column(i);
                x += q * (q.dot(&self.lte) / ev);
            }
        }
        Ok(x)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn extended_lv_inverse_is_the_inverse() {
        let (x, y) = (0.3, -0.7);
        let p = extended_lv(x, y) * extended_lv_inverse(x, y);
        assert!((p - Matrix3::identity()).norm() < 1e-15);
    }

    #[test]
    fn extended_lw_is_minus_lv_times_skew_p() {
        let (x, y) = (0.21, -0.13);
        let p = Vector3::new(x, y, 1.0);
        let expected = -extended_lv(x, y) * so3::skew(&p);
        assert!((extended_lw(x, y) - expected).norm() < 1e-15);
    }

    #[test]
    fn theta_u_interaction_preserves_theta_u() {
        let tu = Vector3::new(0.4, -1.1, 0.8);
        assert!((theta_u_interaction(&tu) * tu - tu).norm() < 1e-12);
    }
}
