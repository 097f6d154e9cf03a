//! The focal-length scale of K-hat from the two images, for the collineation at infinity.
//!
//! Why: the closed-form path is independent of the intrinsics only when G_inf = K R0 K^-1 is
//! known (Mezouar Prop. 1, Remark 2). Estimated by decomposing the homography with a wrong
//! K-hat, G_inf is not similar to a rotation THROUGH THE TRUE K, so the planned image motion is
//! not one the camera can make, and the tracking error keeps a floor that no gain removes
//! (measured on the generic 60 deg / 40 cm displacement: 2.7 px with f-hat = f/2, 5.6 px with
//! f-hat = 1.5 f, at gains 30 to 100). With points off the reference plane the images hold more
//! than the homography: the epipole e of their parallax gives the fundamental matrix
//! F = [e]x G0 (x^T F x* = 0, since x ~ G0 x* + tau e). For the right intrinsics,
//! E = K^T F K is an essential matrix, whose two non-zero singular values are equal
//! (Huang-Faugeras); Mendonca and Cipolla's self-calibration criterion
//! (sigma1 - sigma2) / sigma1 is zero there. Keeping K-hat's principal point, skew and aspect
//! ratio and scaling both focal lengths by s leaves a one-parameter search, well posed for a
//! generic displacement (not for parallel optical axes, or for a planar target, which has no
//! epipole). [`focal_scale`] returns s, or `None` when the criterion does not single one out.

use nalgebra::Matrix3;
use viservo_geometry::CameraIntrinsics;

/// The scales searched: K-hat's focal lengths may be off by a factor of up to 4 either way.
const SCALE_RANGE: (f64, f64) = (0.25, 4.0);
/// Points of the coarse log-spaced grid that brackets the minimum.
const GRID: usize = 65;
/// The minimum is accepted when the images are explained by an essential matrix within this
/// relative gap between its two singular values (noise-free images give ~1e-12; 0.05 px of
/// noise a few 1e-3).
const MAX_GAP: f64 = 0.02;
/// ... and when the criterion at s x/÷ 1.25 is at least this many times larger: a flat
/// valley means the focal length is not observable from this pair of images.
const MIN_CONTRAST: f64 = 3.0;

/// K-hat with both focal lengths (and the skew, which scales with them) multiplied by `s`.
pub fn scaled_camera(cam: &CameraIntrinsics, s: f64) -> Option<CameraIntrinsics> {
    CameraIntrinsics::new(cam.fx * s, cam.fy * s, cam.cx, cam.cy, cam.skew * s).ok()
}

/// Mendonca-Cipolla criterion (sigma1 - sigma2) / sigma1 of E = K_s^T F K_s.
pub fn essential_gap(f: &Matrix3<f64>, cam: &CameraIntrinsics, s: f64) -> f64 {
    let Some(k) = scaled_camera(cam, s) else {
        return f64::INFINITY;
    };
    let k = k.matrix();
    let sv = (k.transpose() * f * k).singular_values();
    let mut v = [sv[0], sv[1], sv[2]];
    v.sort_by(|a, b| b.total_cmp(a));
    if !(v[0].is_finite() && v[0] > 0.0) {
        return f64::INFINITY;
    }
    (v[0] - v[1]) / v[0]
}

/// The scale s of K-hat's focal lengths that makes K^T F K essential (see the module doc),
/// found on a log grid and refined by golden-section search; `None` when no scale in
/// [1/4, 4] does, or when the criterion's valley is too flat to pick one.
pub fn focal_scale(f: &Matrix3<f64>, cam: &CameraIntrinsics) -> Option<f64> {
    if !f.iter().all(|v| v.is_finite()) || f.norm() == 0.0 {
        return None;
    }
    let (lo, hi) = (SCALE_RANGE.0.ln(), SCALE_RANGE.1.ln());
    let step = (hi - lo) / (GRID - 1) as f64;
    let cost = |u: f64| essential_gap(f, cam, u.exp());
    let best = (0..GRID)
        .map(|k| (k, cost(lo + step * k as f64)))
        .min_by(|a, b| a.1.total_cmp(&b.1))?;
    // Golden-section search on the bracket around the best grid point (the criterion is
    // V-shaped at a noise-free minimum: unimodal, not smooth, so no Newton step).
    let centre = lo + step * best.0 as f64;
    let (mut a, mut b) = ((centre - step).max(lo), (centre + step).min(hi));
    let ratio = (5f64.sqrt() - 1.0) / 2.0;
    let (mut c, mut d) = (b - ratio * (b - a), a + ratio * (b - a));
    let (mut fc, mut fd) = (cost(c), cost(d));
    while b - a > 1e-12 {
        if fc < fd {
            (b, d, fd) = (d, c, fc);
            c = b - ratio * (b - a);
            fc = cost(c);
        } else {
            (a, c, fc) = (c, d, fd);
            d = a + ratio * (b - a);
            fd = cost(d);
        }
    }
    let u = (a + b) / 2.0;
    let gap = cost(u);
    let contrast = cost(u + 1.25f64.ln()).min(cost(u - 1.25f64.ln()));
    (gap.is_finite() && gap < MAX_GAP && contrast > MIN_CONTRAST * gap + 1e-9).then(|| u.exp())
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;
    use viservo_geometry::so3;

    /// F = K^-T [t]x R K^-1 of a known motion; the search must return f / f-hat for any K-hat
    /// with the right principal point, skew and aspect ratio.
    #[test]
    fn recovers_the_focal_scale_of_a_known_essential_matrix() {
        let k = CameraIntrinsics::new(420.0, 380.0, 310.0, 250.0, 2.0).unwrap();
        let r = so3::exp(&Vector3::new(0.3, -0.5, 0.4));
        let t = Vector3::new(0.2, 0.1, -0.3);
        let f = k.inverse_matrix().transpose() * t.cross_matrix() * r * k.inverse_matrix();
        for s in [0.3, 0.5, 0.8, 1.0, 1.5, 3.0] {
            let khat = scaled_camera(&k, s).unwrap();
            let found = focal_scale(&f, &khat).unwrap();
            assert!(
                (found * s - 1.0).abs() < 1e-8,
                "f-hat = {s} f: found {found}"
            );
        }
    }

    /// Parallel optical axes (translation orthogonal to the axis, rotation about it): the
    /// focal length is not observable (every scale gives an essential matrix), and the search
    /// says so instead of picking one.
    #[test]
    fn refuses_a_configuration_where_the_focal_is_not_observable() {
        let k = CameraIntrinsics::new(400.0, 400.0, 320.0, 240.0, 0.0).unwrap();
        let r = so3::exp(&Vector3::new(0.0, 0.0, 0.7));
        let t = Vector3::new(0.3, -0.2, 0.0);
        let f = k.inverse_matrix().transpose() * t.cross_matrix() * r * k.inverse_matrix();
        assert_eq!(focal_scale(&f, &k), None);
        assert_eq!(focal_scale(&Matrix3::zeros(), &k), None);
        assert_eq!(focal_scale(&(f * f64::NAN), &k), None);
    }
}
