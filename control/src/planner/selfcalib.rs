//! The focal lengths of K-hat from the two images, for the collineation at infinity.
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
//! (sigma1 - sigma2) / sigma1 is zero there. Keeping K-hat's principal point and skew angle
//! and scaling the two focal lengths by (sx, sy) leaves two unknowns, which the two
//! constraints of an essential matrix (Kruppa) determine for a generic displacement (not for
//! parallel optical axes, nor for a planar target, which has no epipole). [`focal_scales`]
//! returns (sx, sy), or `None` when the criterion does not single them out.

use nalgebra::Matrix3;
use viservo_geometry::CameraIntrinsics;

/// The scales searched: K-hat's focal lengths may be off by a factor of up to 4 either way.
const SCALE_RANGE: (f64, f64) = (0.25, 4.0);
/// Points per axis of the coarse log-spaced grid that brackets the minimum.
const GRID: usize = 33;
/// The minimum is accepted when the images are explained by an essential matrix within this
/// relative gap between its two singular values (noise-free images give ~1e-12; 0.05 px of
/// noise a few 1e-3).
const MAX_GAP: f64 = 0.02;
/// ... and when the criterion is at least this many times larger at the eight neighbours
/// (each scale x/÷ 1.25): a flat valley means the focal lengths are not observable from this
/// pair of images.
const MIN_CONTRAST: f64 = 3.0;

/// K-hat with its focal lengths multiplied by `sx` and `sy` (the skew, which scales with fx,
/// by `sx`).
pub fn scaled_camera(cam: &CameraIntrinsics, sx: f64, sy: f64) -> Option<CameraIntrinsics> {
    CameraIntrinsics::new(cam.fx * sx, cam.fy * sy, cam.cx, cam.cy, cam.skew * sx).ok()
}

/// The two non-zero singular values of E = K^T F K, largest first (`None` if degenerate).
fn essential_singular_values(
    f: &Matrix3<f64>,
    cam: &CameraIntrinsics,
    sx: f64,
    sy: f64,
) -> Option<(f64, f64)> {
    let k = scaled_camera(cam, sx, sy)?.matrix();
    let sv = (k.transpose() * f * k).singular_values();
    let mut v = [sv[0], sv[1], sv[2]];
    v.sort_by(|a, b| b.total_cmp(a));
    (v[0].is_finite() && v[0] > 0.0).then_some((v[0], v[1]))
}

/// Mendonca-Cipolla criterion (sigma1 - sigma2) / sigma1 of E = K^T F K, K = K-hat with its
/// focal lengths scaled by (sx, sy): 0 for the right intrinsics.
pub fn essential_gap(f: &Matrix3<f64>, cam: &CameraIntrinsics, sx: f64, sy: f64) -> f64 {
    essential_singular_values(f, cam, sx, sy).map_or(f64::INFINITY, |(a, b)| (a - b) / a)
}

/// The same criterion in a form that is smooth at its minimum, (sigma1 - sigma2)^2 /
/// (sigma1^2 + sigma2^2), for the pattern search (the gap itself is a cone there).
fn smooth_gap(f: &Matrix3<f64>, cam: &CameraIntrinsics, u: [f64; 2]) -> f64 {
    essential_singular_values(f, cam, u[0].exp(), u[1].exp())
        .map_or(f64::INFINITY, |(a, b)| (a - b) * (a - b) / (a * a + b * b))
}

/// The scales (sx, sy) of K-hat's two focal lengths that make K^T F K essential (see the
/// module doc): the best point of a log grid over [1/4, 4]^2, refined by a compass search on
/// the smooth form of the criterion. `None` when no scales do, or when the criterion does not
/// rise in every direction around them (the focal lengths are then not observable).
pub fn focal_scales(f: &Matrix3<f64>, cam: &CameraIntrinsics) -> Option<(f64, f64)> {
    if !f.iter().all(|v| v.is_finite()) || f.norm() == 0.0 {
        return None;
    }
    let (lo, hi) = (SCALE_RANGE.0.ln(), SCALE_RANGE.1.ln());
    let step = (hi - lo) / (GRID - 1) as f64;
    let cost = |u: [f64; 2]| smooth_gap(f, cam, u);
    let grid = (0..GRID * GRID).map(|k| {
        let u = [lo + step * (k / GRID) as f64, lo + step * (k % GRID) as f64];
        (u, cost(u))
    });
    let (mut u, mut best) = grid.min_by(|a, b| a.1.total_cmp(&b.1))?;
    let mut h = step;
    while h > 1e-12 {
        let mut moved = false;
        for d in NEIGHBOURS {
            let v = [u[0] + d[0] * h, u[1] + d[1] * h];
            let c = cost(v);
            if c < best {
                (u, best, moved) = (v, c, true);
            }
        }
        if !moved {
            h *= 0.5;
        }
    }
    let (sx, sy) = (u[0].exp(), u[1].exp());
    let gap = essential_gap(f, cam, sx, sy);
    let r = 1.25f64.ln();
    let contrast = NEIGHBOURS
        .iter()
        .map(|d| essential_gap(f, cam, (u[0] + d[0] * r).exp(), (u[1] + d[1] * r).exp()))
        .fold(f64::INFINITY, f64::min);
    let inside = |v: f64| (lo..=hi).contains(&v);
    (gap.is_finite()
        && gap < MAX_GAP
        && contrast > MIN_CONTRAST * gap + 1e-9
        && inside(u[0])
        && inside(u[1]))
    .then_some((sx, sy))
}

/// The eight directions of the compass search and of the observability test (the diagonals
/// matter: with parallel optical axes the criterion is zero along sx = sy).
const NEIGHBOURS: [[f64; 2]; 8] = [
    [1.0, 0.0],
    [-1.0, 0.0],
    [0.0, 1.0],
    [0.0, -1.0],
    [1.0, 1.0],
    [-1.0, -1.0],
    [1.0, -1.0],
    [-1.0, 1.0],
];

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;
    use viservo_geometry::so3;

    /// F = K^-T [t]x R K^-1 of a known motion; the search must return (fx / fx-hat,
    /// fy / fy-hat) for any K-hat with the right principal point and skew angle.
    #[test]
    fn recovers_the_focal_scales_of_a_known_essential_matrix() {
        let k = CameraIntrinsics::new(420.0, 380.0, 310.0, 250.0, 2.0).unwrap();
        let r = so3::exp(&Vector3::new(0.3, -0.5, 0.4));
        let t = Vector3::new(0.2, 0.1, -0.3);
        let f = k.inverse_matrix().transpose() * t.cross_matrix() * r * k.inverse_matrix();
        for (sx, sy) in [
            (0.5, 0.5),
            (1.0, 1.0),
            (1.5, 1.5),
            (1.5, 0.5),
            (0.5, 1.5),
            (0.3, 3.0),
        ] {
            let khat = scaled_camera(&k, sx, sy).unwrap();
            let (fx, fy) = focal_scales(&f, &khat).unwrap();
            assert!(
                (fx * sx - 1.0).abs() < 1e-8 && (fy * sy - 1.0).abs() < 1e-8,
                "f-hat = ({sx}, {sy}) f: found ({fx}, {fy})"
            );
        }
    }

    /// Parallel optical axes (translation orthogonal to the axis, rotation about it): the
    /// focal length is not observable (every common scale gives an essential matrix), and the
    /// search says so instead of picking one.
    #[test]
    fn refuses_a_configuration_where_the_focal_is_not_observable() {
        let k = CameraIntrinsics::new(400.0, 400.0, 320.0, 240.0, 0.0).unwrap();
        let r = so3::exp(&Vector3::new(0.0, 0.0, 0.7));
        let t = Vector3::new(0.3, -0.2, 0.0);
        let f = k.inverse_matrix().transpose() * t.cross_matrix() * r * k.inverse_matrix();
        assert_eq!(focal_scales(&f, &k), None);
        assert_eq!(focal_scales(&Matrix3::zeros(), &k), None);
        assert_eq!(focal_scales(&(f * f64::NAN), &k), None);
    }
}
