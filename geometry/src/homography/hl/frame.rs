//! The change of projective coordinates of Malis Sec. 2.2.4-2.2.5 (eq. 21-23).
//!
//! With M = [m1 m2 m3] and M* = [m1* m2* m3*] built from the three reference points
//! (homogeneous normalised coordinates), m~ = M^-1 m and m~* = M*^-1 m* send the reference
//! points to the basis vectors, so the homography of their plane becomes diagonal:
//! H~ = M^-1 H M* = diag(h_u, h_v, h_w) (eq. 23) and H = M diag(h) M*^-1.
//! Since every column of M has last coordinate 1, M^-1 (x, y, 1) are the barycentric
//! coordinates of the point in the reference triangle: the change of frame also conditions
//! the data (Malis Sec. 2.2.5, "the change of coordinates normalizes the data").

use nalgebra::{Matrix3, Vector2, Vector3};

use crate::error::{GeometryError, Result};

/// A triangle is taken as collinear when twice its area is below this fraction of its
/// longest squared side (its height is below 1e-6 of its longest side).
const COLLINEAR_TOL: f64 = 1e-6;

/// Twice the area of the triangle (a, b, c) over its longest squared side: 0 for collinear
/// points, sqrt(3)/3 ~ 0.29 for an equilateral triangle.
pub(crate) fn triangle_shape(a: &Vector2<f64>, b: &Vector2<f64>, c: &Vector2<f64>) -> f64 {
    let (ab, ac, bc) = (b - a, c - a, c - b);
    let twice_area = (ab.x * ac.y - ab.y * ac.x).abs();
    let longest = ab
        .norm_squared()
        .max(ac.norm_squared())
        .max(bc.norm_squared());
    if longest > 0.0 {
        twice_area / longest
    } else {
        0.0
    }
}

/// Checks three reference indices: in range, distinct, not collinear in either image.
pub(crate) fn validate_reference_points(
    desired: &[Vector2<f64>],
    current: &[Vector2<f64>],
    refs: [usize; 3],
) -> Result<()> {
    let n = desired.len().min(current.len());
    if refs.iter().any(|&i| i >= n) {
        return Err(GeometryError::InvalidReferencePoints {
            reason: "index out of range",
        });
    }
    if refs[0] == refs[1] || refs[0] == refs[2] || refs[1] == refs[2] {
        return Err(GeometryError::InvalidReferencePoints {
            reason: "repeated index",
        });
    }
    for image in [desired, current] {
        if !(triangle_shape(&image[refs[0]], &image[refs[1]], &image[refs[2]]) > COLLINEAR_TOL) {
            return Err(GeometryError::InvalidReferencePoints {
                reason: "the three points are collinear in an image",
            });
        }
    }
    Ok(())
}

/// The matrices M (current image) and M* (desired image) of eq. 21 and their inverses.
#[derive(Debug, Clone, Copy)]
pub(crate) struct ReferenceFrame {
    m_cur: Matrix3<f64>,
    m_des_inv: Matrix3<f64>,
    inv_cur: Matrix3<f64>,
    inv_des: Matrix3<f64>,
}

fn homogeneous(p: &Vector2<f64>) -> Vector3<f64> {
    Vector3::new(p.x, p.y, 1.0)
}

impl ReferenceFrame {
    /// M = [m1 m2 m3] from the reference points (HL, Malis Sec. 2.2.5). The indices must have
    /// passed [`validate_reference_points`].
    pub(crate) fn new(
        desired: &[Vector2<f64>],
        current: &[Vector2<f64>],
        refs: [usize; 3],
    ) -> Result<Self> {
        let m_cur = Matrix3::from_columns(&refs.map(|i| homogeneous(&current[i])));
        let m_des = Matrix3::from_columns(&refs.map(|i| homogeneous(&desired[i])));
        Self::from_matrices(m_cur, m_des)
    }

    /// Boufama's four-point frame (VP, Malis eq. 21-22): M = [m1 m2 m3] diag(lambda) with
    /// lambda = [m1 m2 m3]^-1 m4, so that the fourth point becomes (1, 1, 1) in both images.
    pub(crate) fn with_unit_point(
        desired: &[Vector2<f64>],
        current: &[Vector2<f64>],
        refs: [usize; 3],
        fourth: usize,
    ) -> Result<Self> {
        let base = Self::new(desired, current, refs)?;
        let l_cur = base.inv_cur * homogeneous(&current[fourth]);
        let l_des = base.inv_des * homogeneous(&desired[fourth]);
        if l_cur.iter().chain(l_des.iter()).any(|v| !(v.abs() > 1e-9)) {
            return Err(GeometryError::Degenerate {
                reason: "the fourth point is collinear with two reference points",
            });
        }
        let m_cur = base.m_cur * Matrix3::from_diagonal(&l_cur);
        let m_des = Matrix3::from_columns(&refs.map(|i| homogeneous(&desired[i])))
            * Matrix3::from_diagonal(&l_des);
        Self::from_matrices(m_cur, m_des)
    }

    fn from_matrices(m_cur: Matrix3<f64>, m_des: Matrix3<f64>) -> Result<Self> {
        const NOT_INVERTIBLE: GeometryError = GeometryError::InvalidReferencePoints {
            reason: "reference triangle is singular",
        };
        let inv_cur = m_cur.try_inverse().ok_or(NOT_INVERTIBLE)?;
        let inv_des = m_des.try_inverse().ok_or(NOT_INVERTIBLE)?;
        if inv_cur.iter().chain(inv_des.iter()).any(|v| !v.is_finite()) {
            return Err(NOT_INVERTIBLE);
        }
        Ok(Self {
            m_cur,
            m_des_inv: inv_des,
            inv_cur,
            inv_des,
        })
    }

    /// m~ = M^-1 m of a current point, scaled to unit norm (the homogeneous scale is free;
    /// unit norm gives every point the same weight in the linear systems).
    pub(crate) fn current(&self, p: &Vector2<f64>) -> Vector3<f64> {
        (self.inv_cur * homogeneous(p)).normalize()
    }

    /// m~* = M*^-1 m* of a desired point, unit norm.
    pub(crate) fn desired(&self, p: &Vector2<f64>) -> Vector3<f64> {
        (self.inv_des * homogeneous(p)).normalize()
    }

    /// A homogeneous point of the current image given in the new frame, back in normalised
    /// coordinates (M v).
    pub(crate) fn current_from_frame(&self, v: &Vector3<f64>) -> Vector3<f64> {
        self.m_cur * v
    }

    /// H = M diag(h) M*^-1 (inverse of eq. 23).
    pub(crate) fn homography(&self, h: &Vector3<f64>) -> Matrix3<f64> {
        self.m_cur * Matrix3::from_diagonal(h) * self.m_des_inv
    }
}
