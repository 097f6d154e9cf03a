//! Pinhole camera with skew: pixel <-> normalised image coordinates.
//!
//! K = [[fx, skew, cx], [0, fy, cy], [0, 0, 1]] (Malis eq. 1; ViSP's alpha_uv is `skew`),
//! p = K m with p = (u, v, 1) in pixels and m = (x, y, 1) = (X/Z, Y/Z, 1).

use nalgebra::{Matrix3, Vector2, Vector3};

use crate::error::{GeometryError, Result};

/// Intrinsic parameters of a pinhole camera, in pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraIntrinsics {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub skew: f64,
}

impl CameraIntrinsics {
    /// Checked constructor: focal lengths must be positive and every value finite.
    pub fn new(fx: f64, fy: f64, cx: f64, cy: f64, skew: f64) -> Result<Self> {
        let c = Self {
            fx,
            fy,
            cx,
            cy,
            skew,
        };
        c.validate()?;
        Ok(c)
    }

    /// Reads K = [[fx, s, cx], [0, fy, cy], [0, 0, 1]]; the bottom row must be (0, 0, 1).
    pub fn from_matrix(k: &Matrix3<f64>) -> Result<Self> {
        if k.iter().any(|v| !v.is_finite()) {
            return Err(GeometryError::InvalidIntrinsics {
                reason: "K has a non-finite entry",
            });
        }
        let bottom = [k[(1, 0)], k[(2, 0)], k[(2, 1)]];
        if bottom.iter().any(|v| v.abs() > 1e-12) || (k[(2, 2)] - 1.0).abs() > 1e-12 {
            return Err(GeometryError::InvalidIntrinsics {
                reason: "K must be upper triangular with K[2][2] = 1",
            });
        }
        Self::new(k[(0, 0)], k[(1, 1)], k[(0, 2)], k[(1, 2)], k[(0, 1)])
    }

    /// Checks that focal lengths are positive and every value is finite.
    pub fn validate(&self) -> Result<()> {
        let all = [self.fx, self.fy, self.cx, self.cy, self.skew];
        if all.iter().any(|v| !v.is_finite()) {
            return Err(GeometryError::InvalidIntrinsics {
                reason: "a parameter is not finite",
            });
        }
        if self.fx <= 0.0 || self.fy <= 0.0 {
            return Err(GeometryError::InvalidIntrinsics {
                reason: "focal lengths must be > 0",
            });
        }
        Ok(())
    }

    /// The calibration matrix K.
    pub fn matrix(&self) -> Matrix3<f64> {
        Matrix3::new(
            self.fx, self.skew, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0,
        )
    }

    /// K^-1 in closed form (upper triangular).
    pub fn inverse_matrix(&self) -> Matrix3<f64> {
        let (fx, fy, s) = (self.fx, self.fy, self.skew);
        Matrix3::new(
            1.0 / fx,
            -s / (fx * fy),
            (s * self.cy - self.cx * fy) / (fx * fy),
            0.0,
            1.0 / fy,
            -self.cy / fy,
            0.0,
            0.0,
            1.0,
        )
    }

    /// Pixel (u, v) -> normalised (x, y) = first two coordinates of K^-1 (u, v, 1).
    pub fn pixel_to_normalized(&self, p: &Vector2<f64>) -> Vector2<f64> {
        let y = (p.y - self.cy) / self.fy;
        let x = (p.x - self.cx - self.skew * y) / self.fx;
        Vector2::new(x, y)
    }

    /// Normalised (x, y) -> pixel (u, v) = first two coordinates of K (x, y, 1).
    pub fn normalized_to_pixel(&self, m: &Vector2<f64>) -> Vector2<f64> {
        Vector2::new(
            self.fx * m.x + self.skew * m.y + self.cx,
            self.fy * m.y + self.cy,
        )
    }

    /// Projects a point of the camera frame to pixels; `None` when it is not in front (Z <= 0).
    pub fn project(&self, x: &Vector3<f64>) -> Option<Vector2<f64>> {
        if x.z <= 0.0 || !x.iter().all(|v| v.is_finite()) {
            return None;
        }
        Some(self.normalized_to_pixel(&Vector2::new(x.x / x.z, x.y / x.z)))
    }
}
