//! The canonical projective camera pair of a weakly calibrated rig and linear triangulation
//! (Ruf-Horaud Sec. 2.4, eq. 4: a reconstruction M = S_E^-1 X in a projective frame fixed by F).

use nalgebra::{Matrix3, Matrix3x4, Vector2, Vector3, Vector4};

use crate::error::{GeometryError, Result, MAX_POINTS};
use crate::fundamental::epipoles;
use crate::linalg::NullSpace;
use crate::so3::skew;

/// Projection matrices of the left and right camera in one projective frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraPair {
    pub left: Matrix3x4<f64>,
    pub right: Matrix3x4<f64>,
}

impl CameraPair {
    /// The canonical pair of F (x_right^T F x_left = 0): P1 = [I | 0], P2 = [[e']x F | e'],
    /// e' the right epipole (F^T e' = 0). Any reconstruction with this pair differs from the
    /// Euclidean one by a fixed 4x4 homography S_E (Ruf-Horaud eq. 4).
    pub fn from_fundamental(f: &Matrix3<f64>) -> Result<Self> {
        let (_, e2) = epipoles(f)?;
        let mut right = Matrix3x4::zeros();
        right
            .fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&(skew(&e2) * f));
        right.set_column(3, &e2);
        let mut left = Matrix3x4::zeros();
        left.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&Matrix3::identity());
        Ok(Self { left, right })
    }

    /// Projects a homogeneous point into both images (homogeneous pixel vectors, scale kept:
    /// the set-point interpolation of Ruf-Horaud eq. 33 works on these unnormalised vectors).
    pub fn project(&self, m: &Vector4<f64>) -> (Vector3<f64>, Vector3<f64>) {
        (self.left * m, self.right * m)
    }

    /// Linear triangulation of one correspondence (left pixel `xl`, right pixel `xr`): the
    /// null vector of the 4x4 system u P^3 - P^1, v P^3 - P^2 for both cameras, each row scaled
    /// to unit norm so that pixel magnitudes do not weight one camera over the other.
    /// Returns a unit-norm homogeneous point (sign arbitrary).
    pub fn triangulate(&self, xl: &Vector2<f64>, xr: &Vector2<f64>) -> Result<Vector4<f64>> {
        if !(xl.iter().chain(xr.iter()).all(|v| v.is_finite())) {
            return Err(GeometryError::NotFinite { index: 0 });
        }
        let mut ns = NullSpace::<4>::new();
        for (p, x) in [(&self.left, xl), (&self.right, xr)] {
            let r0 = p.row(2) * x.x - p.row(0);
            let r1 = p.row(2) * x.y - p.row(1);
            for r in [r0, r1] {
                let n = r.norm();
                if n.is_nan() || n <= 0.0 {
                    return Err(GeometryError::Degenerate {
                        reason: "null projection row",
                    });
                }
                let r = r / n;
                ns.push([r[0], r[1], r[2], r[3]]);
            }
        }
        let nv = ns.solve()?;
        if nv.second <= 1e-12 * nv.largest {
            return Err(GeometryError::Degenerate {
                reason: "point on the baseline: its depth is not determined",
            });
        }
        Ok(nv.vector)
    }

    /// Triangulates every correspondence into `out[..n]`; errors name the first bad point.
    pub fn triangulate_all(
        &self,
        left: &[Vector2<f64>],
        right: &[Vector2<f64>],
        out: &mut [Vector4<f64>; MAX_POINTS],
    ) -> Result<usize> {
        if left.len() != right.len() {
            return Err(GeometryError::LengthMismatch {
                desired: left.len(),
                current: right.len(),
            });
        }
        if left.len() > MAX_POINTS {
            return Err(GeometryError::TooManyPoints {
                max: MAX_POINTS,
                got: left.len(),
            });
        }
        for (i, (l, r)) in left.iter().zip(right).enumerate() {
            out[i] = self.triangulate(l, r).map_err(|e| match e {
                GeometryError::NotFinite { .. } => GeometryError::NotFinite { index: i },
                other => other,
            })?;
        }
        Ok(left.len())
    }
}
