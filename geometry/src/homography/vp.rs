//! VP: the homography of the reference plane estimated jointly with the epipole, by the
//! virtual parallax of Boufama et al. as presented in Malis Sec. 2.2.4 (eq. 21-25).
//!
//! In Boufama's four-point frame (three reference points -> basis vectors, a fourth point ->
//! (1, 1, 1), eq. 21-22) the reference homography is diagonal, D = diag(h_u, h_v, h_w)
//! (eq. 23), and each point gives the epipolar constraint e~^T (m~ x D m~*) = 0 (eq. 24),
//! bilinear in (e~, h). Written out with m~ = (u, v, w), m~* = (u*, v*, w*):
//!   e_x (v w* h_w - w v* h_v) + e_y (w u* h_u - u w* h_w) + e_z (u v* h_v - v u* h_u) = 0,
//! linear in the six products f~ = (e_x h_w, e_x h_v, e_y h_u, e_y h_w, e_z h_v, e_z h_u)
//! (eq. 25). The 6-column system (one row per non-reference point, >= 5 of them) is solved by
//! QR; h then follows from the ratios f~1 h_v = f~2 h_w, f~3 h_w = f~4 h_u, f~5 h_u = f~6 h_v,
//! and e~ from least squares. Singular cases (Sec. 2.2.4): an undetermined epipole (planar
//! target, pure rotation) and an epipole at a reference point give `Degenerate` on exact
//! data; with noise the paper's algorithm returns whatever the system gives, and so does this.

use nalgebra::{Vector2, Vector3};

use crate::error::{GeometryError, Result, MAX_POINTS};
use crate::homography::hl::exact::{epipole_from_products, products_row};
use crate::homography::hl::frame::{triangle_shape, ReferenceFrame};
use crate::homography::hl::{
    resolve_reference_points, FramedPoints, MEDIUM_CAPACITY, SMALL_CAPACITY,
};
use crate::homography::{
    normalize_euclidean, validate_correspondences, HomographyEstimate, Method,
};
use crate::linalg::NullSpace;

/// Three reference points, a fourth for the frame, and five off the plane in all.
pub const MIN_POINTS: usize = 8;

/// Rank tolerance of the 6-column system (relative to its largest singular value).
const RANK_TOL: f64 = 1e-10;

/// VP estimate of the Euclidean homography of the plane of `reference_points` (largest
/// desired triangle when `None`), with the epipole.
///
/// Errors: as `hl::estimate`, plus `Degenerate` for the singular cases above.
pub fn estimate(
    desired: &[Vector2<f64>],
    current: &[Vector2<f64>],
    reference_points: Option<[usize; 3]>,
) -> Result<HomographyEstimate> {
    validate_correspondences(desired, current, MIN_POINTS)?;
    let refs = resolve_reference_points(desired, current, reference_points)?;
    let fourth = fourth_point(desired, current, refs)?;
    let frame = ReferenceFrame::with_unit_point(desired, current, refs, fourth)?;
    // The rank tests below are certified without the spectrum estimates when the gap is clear.
    let (f, determined) = match desired.len() {
        n if n <= SMALL_CAPACITY => {
            epipolar_system::<SMALL_CAPACITY>(&frame, desired, current, &refs)
        }
        n if n <= MEDIUM_CAPACITY => {
            epipolar_system::<MEDIUM_CAPACITY>(&frame, desired, current, &refs)
        }
        _ => epipolar_system::<MAX_POINTS>(&frame, desired, current, &refs),
    }
    .solve_separated(RANK_TOL)?;
    if !determined {
        return Err(GeometryError::Degenerate {
            reason: "the epipole is undetermined (planar target or pure rotation)",
        });
    }
    let mut ratios = NullSpace::<3>::new();
    ratios.push([0.0, f[0], -f[1]]);
    ratios.push([-f[3], 0.0, f[2]]);
    ratios.push([f[4], -f[5], 0.0]);
    let (hn, determined) = ratios.solve_separated(RANK_TOL)?;
    if !determined {
        return Err(GeometryError::Degenerate {
            reason: "the epipole is at a reference point (singular case of VP)",
        });
    }
    let h = Vector3::new(hn[0], hn[1], hn[2]);
    let e_frame = epipole_from_products(&f.data.0[0], &h);
    let e = frame.current_from_frame(&e_frame);
    let norm = e.norm();
    let epipole = if norm > 0.0 && norm.is_finite() {
        Some(e / norm)
    } else {
        None
    };
    Ok(HomographyEstimate {
        h: normalize_euclidean(&frame.homography(&h))?,
        method: Method::Vp,
        reference_points: Some(refs),
        epipole,
    })
}

/// The 6-column system of the non-reference points in the frame (arrays of capacity CAP >= N).
fn epipolar_system<const CAP: usize>(
    frame: &ReferenceFrame,
    desired: &[Vector2<f64>],
    current: &[Vector2<f64>],
    refs: &[usize; 3],
) -> NullSpace<6> {
    let pts = FramedPoints::<CAP>::new(frame, desired, current, refs);
    let mut system = NullSpace::<6>::new();
    for j in 0..pts.len {
        system.push(products_row(&pts.cur[j], &pts.des[j]));
    }
    system
}

/// The fourth point of Boufama's frame: the non-reference point farthest from being
/// collinear with any two reference points, in both images (no three of the four collinear).
fn fourth_point(
    desired: &[Vector2<f64>],
    current: &[Vector2<f64>],
    refs: [usize; 3],
) -> Result<usize> {
    let mut best = (usize::MAX, 0.0f64);
    for i in 0..desired.len() {
        if refs.contains(&i) {
            continue;
        }
        let mut worst = f64::INFINITY;
        for image in [desired, current] {
            for (a, b) in [(0, 1), (0, 2), (1, 2)] {
                worst = worst.min(triangle_shape(&image[refs[a]], &image[refs[b]], &image[i]));
            }
        }
        if worst > best.1 {
            best = (i, worst);
        }
    }
    if best.0 == usize::MAX || !(best.1 > 1e-6) {
        return Err(GeometryError::Degenerate {
            reason: "no fourth point in general position with the reference points",
        });
    }
    Ok(best.0)
}
