//! Homography estimators between the desired and the current image.
//!
//! All estimators take NORMALISED image coordinates (m = K-hat^-1 p) of matched points,
//! `desired[i]` <-> `current[i]`, and return the Euclidean homography H_e with
//! m_cur ~ H_e m_des, H_e = R + (t/d*) n*^T (Malis eq. 12-15, 36), scaled so that its middle
//! singular value is 1 and det(H_e) > 0 (so H_e is exactly R + t n^T/d, Malis eq. 36-37).
//!
//! Methods: planar DLT (Hartley-normalised), Malis HL (Sec. 2.2.5, three reference points),
//! VP (Sec. 2.2.4, joint epipole), EL (Sec. 2.2.3 / 2.3.1, essential matrix with the
//! Huang-Faugeras constraints), and `Auto`.

pub mod dlt;
pub mod el;
pub mod hl;
pub mod vp;

use nalgebra::{Matrix3, Vector2, Vector3};

use crate::error::{GeometryError, Result, MAX_POINTS};
use crate::linalg::{refine_eigenvalue, svd3, symmetric3_eigenvalues, unit_vector};

/// Fewest points for which `Auto` considers the non-planar estimators (HL needs 3 reference
/// points and 5 off the plane, Malis Sec. 2.2.5).
pub const MIN_POINTS_NON_PLANAR: usize = 8;
// `Auto` hands HL correspondences the DLT validated, with at least this many (`hl::MIN_POINTS`).
const _: () = assert!(MIN_POINTS_NON_PLANAR >= hl::MIN_POINTS);

/// Estimates the Euclidean homography of `current` relative to `desired` (normalised
/// coordinates) with the method of `options`.
///
/// `Auto`: DLT when the target is planar (`options.planar == Some(true)`, or `None` and the DLT
/// homography fits every point within `options.planar_tolerance`) or when there are fewer than
/// [`MIN_POINTS_NON_PLANAR`] points; otherwise HL. The returned `method` says which ran.
pub fn estimate(
    desired: &[Vector2<f64>],
    current: &[Vector2<f64>],
    options: &HomographyOptions,
) -> Result<HomographyEstimate> {
    let normal = options
        .normal_prior
        .as_ref()
        .map(valid_normal_prior)
        .transpose()?;
    match options.method {
        Method::Dlt => dlt::estimate(desired, current),
        Method::Hl if options.calibrated => hl::estimate_told(
            desired,
            current,
            options.reference_points,
            options.image_noise,
            normal,
        ),
        Method::Hl => hl::estimate_linear(
            desired,
            current,
            options.reference_points,
            options.image_noise,
        ),
        Method::Vp => vp::estimate(desired, current, options.reference_points),
        Method::El => el::estimate(desired, current, options.reference_points),
        Method::Auto => {
            let n = desired.len();
            if options.planar == Some(true) || n < MIN_POINTS_NON_PLANAR {
                return dlt::estimate(desired, current);
            }
            if options.planar.is_none() {
                // One homography fitting all points is the definition of planar data.
                // With the noise stated HL needs the DLT itself (its chi-square test), so it is
                // solved even when the certificate of `estimate_within` could say "not planar"
                // without solving it (1 px, N = 12: 154k -> 166k instructions that way).
                let tolerance = options.planar_tolerance;
                let dlt = match options.image_noise {
                    Some(_) => dlt::estimate(desired, current).map(Some),
                    None => dlt::estimate_within(desired, current, tolerance),
                };
                if let Ok(dlt) = dlt {
                    if let Some(est) = dlt {
                        if max_transfer_error(&est.h, desired, current) <= tolerance {
                            return Ok(est);
                        }
                    }
                    // HL's zero-parallax test and fallback need this DLT too (when it was
                    // solved), and the correspondences are valid (the DLT checked them).
                    return hl::estimate_after_dlt(
                        desired,
                        current,
                        options.reference_points,
                        options.image_noise,
                        options.calibrated,
                        dlt,
                        normal,
                    );
                }
            }
            estimate(
                desired,
                current,
                &HomographyOptions {
                    method: Method::Hl,
                    ..*options
                },
            )
        }
    }
}

/// The unit vector along a caller's normal prior, `InvalidNormalPrior` unless it is finite and
/// non-zero.
pub(crate) fn valid_normal_prior(prior: &Vector3<f64>) -> Result<Vector3<f64>> {
    unit_vector(prior).ok_or(GeometryError::InvalidNormalPrior {
        reason: "the normal prior must be a finite non-zero vector",
    })
}

/// Largest distance between a current point and the transfer H m_des of its desired match
/// (normalised units); infinite when some point maps to infinity.
pub fn max_transfer_error(
    h: &Matrix3<f64>,
    desired: &[Vector2<f64>],
    current: &[Vector2<f64>],
) -> f64 {
    let mut worst = 0.0f64;
    for (d, c) in desired.iter().zip(current) {
        let q = h * Vector3::new(d.x, d.y, 1.0);
        if !(q.z.abs() > f64::EPSILON * (q.x.abs() + q.y.abs())) {
            return f64::INFINITY;
        }
        let e = (Vector2::new(q.x / q.z, q.y / q.z) - c).norm();
        if !e.is_finite() {
            return f64::INFINITY;
        }
        worst = worst.max(e);
    }
    worst
}

/// Scales a homography known up to scale so that its middle singular value is 1 and its
/// determinant positive: then H = R + (t/d*) n*^T exactly (Malis eq. 36; the middle singular
/// value of R + t n^T is 1, Faugeras-Lustman 1988), and det H = r = d/d* > 0 (Malis eq. 37)
/// expresses that both cameras see the same side of the plane.
///
/// Errors: a non-finite entry (`NotFinite`), rank below 3 (`Degenerate`: the plane would pass
/// through a camera centre).
pub fn normalize_euclidean(h: &Matrix3<f64>) -> Result<Matrix3<f64>> {
    if let Some(i) = h.iter().position(|x| !x.is_finite()) {
        return Err(GeometryError::NotFinite { index: i });
    }
    // sigma_i^2 are the eigenvalues of H^T H. The middle one, from the closed form refined by
    // its Rayleigh quotient, is accurate to ~eps sigma_1^2, i.e. relatively to
    // ~eps (sigma_1 / sigma_2)^2, at a seventh of the cost of the Jacobi SVD, which remains for
    // (nearly) repeated singular values (H ~ R at the goal). The smallest, too small to read
    // from H^T H, comes from |det H| = sigma_1 sigma_2 sigma_3, which is accurate.
    let gram = h.transpose() * h;
    let closed_form = symmetric3_eigenvalues(&gram)
        .and_then(|[l1, l2, _]| Some((l1, refine_eigenvalue(&gram, l2)?)));
    let (sigma1, sigma2) = match closed_form {
        Some((l1, l2)) => (l1.max(0.0).sqrt(), l2.max(0.0).sqrt()),
        None => {
            let sigma = svd3(h)?.singular_values;
            (sigma[0], sigma[1])
        }
    };
    let det = h.determinant();
    if !(sigma2 > 1e-14 * sigma1) || !(det.abs() > 1e-12 * sigma1 * sigma1 * sigma2) {
        return Err(GeometryError::Degenerate {
            reason: "homography is singular",
        });
    }
    let scale = if det > 0.0 {
        1.0 / sigma2
    } else {
        -1.0 / sigma2
    };
    Ok(h * scale)
}

/// Which estimator to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Method {
    /// Planar DLT, N >= 4 (all points on one plane).
    Dlt,
    /// Malis HL: linear, three reference points, N >= 8 (non-planar) or planar fallback.
    Hl,
    /// Homography jointly estimated with the epipole (Malis Sec. 2.2.4).
    Vp,
    /// Essential matrix by the normalised 8-point algorithm with the Huang-Faugeras
    /// constraints, then the homography of the reference plane.
    El,
    /// Pick from the point count and the planarity of the data.
    Auto,
}

impl Method {
    /// Every method, in the order of the enum.
    pub const ALL: [Method; 5] = [
        Method::Dlt,
        Method::Hl,
        Method::Vp,
        Method::El,
        Method::Auto,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Method::Dlt => "dlt",
            Method::Hl => "hl",
            Method::Vp => "vp",
            Method::El => "el",
            Method::Auto => "auto",
        }
    }

    pub fn parse(s: &str) -> Option<Method> {
        Method::ALL.into_iter().find(|m| m.name() == s)
    }
}

/// Options of [`estimate`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HomographyOptions {
    pub method: Method,
    /// Indices of the three reference points that define the plane (HL, VP, EL);
    /// `None` chooses the triangle of largest area in the desired image (Malis Sec. 6.1).
    pub reference_points: Option<[usize; 3]>,
    /// What the caller knows of the target: `Some(true)` planar, `Some(false)` not planar,
    /// `None` unknown (then `Auto` decides from the data).
    pub planar: Option<bool>,
    /// `Auto` with `planar: None`: the data are taken as planar when the DLT homography maps
    /// every desired point to within this distance of its current match, in normalised
    /// units (1e-3 is 0.8 px at f = 800 px). Set it at about 3 times the image noise.
    pub planar_tolerance: f64,
    /// Standard deviation of the image noise in normalised units (1 px / f), when known.
    /// HL (and `Auto`) then decide zero parallax by a chi-square test against it, which the
    /// data-only tests cannot match at small N (none works at N <= 9), and choose between a
    /// pure rotation and a plane with it once zero parallax is declared
    /// (`hl::estimate_with_noise`); `None` keeps the data-only tests.
    pub image_noise: Option<f64>,
    /// Whether the normalised coordinates were read with the true intrinsics. HL refines its
    /// motion by the Sampson error of E = [t]x R (`hl::estimate`), which assumes them; `false`
    /// runs the paper's linear HL (`hl::estimate_linear`), whose homography is the exact
    /// collineation on noise-free images whatever the intrinsics (Mezouar's self-calibration
    /// reads the images with a wrong K-hat to find it).
    pub calibrated: bool,
    /// The known normal n* of the reference plane (desired frame, oriented away from the
    /// desired camera, any finite non-zero scale). The calibrated HL (and `Auto` when it runs
    /// it) keeps, among the minima of its refinement, one whose reference plane agrees with it
    /// (`hl::estimate_with_normal_prior`, which says what a wrong prior costs); the other
    /// methods ignore it. A zero or non-finite prior is `InvalidNormalPrior` for every method.
    pub normal_prior: Option<Vector3<f64>>,
}

impl Default for HomographyOptions {
    fn default() -> Self {
        Self {
            method: Method::Auto,
            reference_points: None,
            planar: None,
            planar_tolerance: 1e-3,
            image_noise: None,
            calibrated: true,
            normal_prior: None,
        }
    }
}

/// The result of an estimator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HomographyEstimate {
    /// Euclidean homography in normalised coordinates, middle singular value 1, det > 0.
    pub h: Matrix3<f64>,
    /// The method that produced it (never `Auto`).
    pub method: Method,
    /// The reference points that define the plane of `h` (None for DLT).
    pub reference_points: Option<[usize; 3]>,
    /// The epipole in the current image (homogeneous, unit norm), when the method estimates
    /// it and the data determine it (None for DLT, pure rotations, planar data).
    pub epipole: Option<Vector3<f64>>,
}

/// Normalised coordinates beyond this are refused as points at infinity: a ray 1e-6 rad from
/// the image plane (89.99994 deg off the optical axis; 8e8 px from the centre at f = 800 px),
/// which no pinhole camera images. Up to it every solver's sums stay far from overflow and
/// the duplicate search's cells exact (they need below ~2e9). Before this bound a point at
/// 1e200 was answered as "degenerate" or, chosen as a reference point, "collinear".
pub const MAX_COORDINATE: f64 = 1e6;

/// Checks a correspondence set: equal lengths, at least `needed`, at most [`MAX_POINTS`],
/// all finite and within [`MAX_COORDINATE`] (`PointAtInfinity` beyond), no duplicate point
/// within either image.
pub fn validate_correspondences(
    desired: &[Vector2<f64>],
    current: &[Vector2<f64>],
    needed: usize,
) -> Result<()> {
    if desired.len() != current.len() {
        return Err(GeometryError::LengthMismatch {
            desired: desired.len(),
            current: current.len(),
        });
    }
    let n = desired.len();
    if n > MAX_POINTS {
        return Err(GeometryError::TooManyPoints {
            max: MAX_POINTS,
            got: n,
        });
    }
    if n < needed {
        return Err(GeometryError::TooFewPoints { needed, got: n });
    }
    for (i, (d, c)) in desired.iter().zip(current).enumerate() {
        // One comparison per coordinate, false for NaN and infinities too, combined without
        // branches; which of the two failed is told apart only then.
        let beyond = |v: f64| !(v.abs() <= MAX_COORDINATE);
        if beyond(d.x) | beyond(d.y) | beyond(c.x) | beyond(c.y) {
            return Err(if [d.x, d.y, c.x, c.y].iter().all(|v| v.is_finite()) {
                GeometryError::PointAtInfinity { index: i }
            } else {
                GeometryError::NotFinite { index: i }
            });
        }
    }
    let dup = if n <= SMALL_SET {
        first_duplicate_quadratic(desired, current)
    } else {
        // Option's order puts None first, so take the min over the pairs actually found.
        first_duplicate(desired)
            .into_iter()
            .chain(first_duplicate(current))
            .min()
    };
    if let Some((first, second)) = dup {
        return Err(GeometryError::DuplicatePoints { first, second });
    }
    Ok(())
}

/// Two points closer than this (normalised units, ~1e-9 px) are the same point.
const DUP_TOL: f64 = 1e-12;

/// Up to this many points the all-pairs test (28 pairs at 8) is cheaper than the hash grid
/// of [`first_duplicate`] (by ~200 instructions at N = 8, `hl_count`; equal at N = 12).
const SMALL_SET: usize = 8;

/// The lexicographically first pair (i < j) that coincides in either image, by testing all
/// pairs (for small sets).
fn first_duplicate_quadratic(
    desired: &[Vector2<f64>],
    current: &[Vector2<f64>],
) -> Option<(usize, usize)> {
    let n = desired.len().min(current.len());
    let close = |a: &Vector2<f64>, b: &Vector2<f64>| (a - b).norm_squared() < DUP_TOL * DUP_TOL;
    for i in 0..n {
        let (d, c) = (desired[i], current[i]);
        // Without early exit the pair tests have no branch and vectorise (the partner is
        // searched only in the rare row that may have one): 11% fewer instructions at N = 12.
        // The test is on x alone (|dx| < DUP_TOL is necessary for a distance below it), half
        // the arithmetic; rows it lets through (equal x, as on a grid) are checked exactly.
        let mut maybe = false;
        for (dj, cj) in desired[i + 1..n].iter().zip(&current[i + 1..n]) {
            maybe |= ((d.x - dj.x).abs() < DUP_TOL) | ((c.x - cj.x).abs() < DUP_TOL);
        }
        if maybe {
            if let Some(j) = (i + 1..n).find(|&j| close(&d, &desired[j]) || close(&c, &current[j]))
            {
                return Some((i, j));
            }
        }
    }
    None
}

/// The lexicographically first pair (i < j) of coinciding points of one image, in O(N):
/// each point is looked up in a fixed-capacity hash grid of the points before it, then
/// inserted (sorting the points by x instead, the earlier way, cost ~11k instructions per
/// image at N = 100, `hl_count`). Points must be finite.
fn first_duplicate(points: &[Vector2<f64>]) -> Option<(usize, usize)> {
    let n = points.len().min(MAX_POINTS);
    // Fixed-capacity storage is written on every call, so its size is picked near N.
    if n <= 64 {
        first_duplicate_hashed::<64, 128>(&points[..n])
    } else {
        first_duplicate_hashed::<MAX_POINTS, { 2 * MAX_POINTS }>(&points[..n])
    }
}

/// Side of the cells of the hash grid (normalised units): far above DUP_TOL, so the
/// tolerance square of a point almost always lies in one cell (one lookup per point), and far
/// below the spacing of distinct image points (1e-6 ~ 1e-3 px), so cells rarely share points.
const DUP_CELL: f64 = 1e-6;

/// The cell key of v: the bits of v / DUP_CELL + 1.5 * 2^52, i.e. (below 2^51 cells) a
/// constant plus v / DUP_CELL rounded to an integer, in one addition (a float-to-integer
/// cast, which Rust saturates, cost ~6 instructions, four per point). The rounding is
/// monotone in v, and an interval of width 4 DUP_TOL meets at most two keys at any
/// magnitude (beyond ~2e9 it is a single float), which is all the search needs.
#[inline]
fn dup_cell(v: f64) -> u64 {
    const SNAP: f64 = 6_755_399_441_055_744.0; // 1.5 * 2^52
    (v * (1.0 / DUP_CELL) + SNAP).to_bits()
}

/// The bucket of cell (cx, cy) among B (a power of two): multiplicative hashing.
#[inline]
fn dup_bucket<const B: usize>(cx: u64, cy: u64) -> usize {
    let h = cx.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ cy.wrapping_mul(0xC2B2_AE3D_27D4_EB4F);
    (h >> (64 - B.trailing_zeros())) as usize
}

/// [`first_duplicate`] of at most CAP <= 256 points with B >= CAP buckets (a power of two).
/// A pair closer than DUP_TOL has its second point's cell within the cells of the first
/// point moved by +-2 DUP_TOL in x and y (the cell is monotone in each coordinate; the factor
/// 2 covers the rounding of the distance test), so looking up those (one to four) cells finds
/// every such pair; the answer is the smallest pair found, whatever the hashing.
fn first_duplicate_hashed<const CAP: usize, const B: usize>(
    points: &[Vector2<f64>],
) -> Option<(usize, usize)> {
    const EMPTY: u16 = u16::MAX;
    let mut head = [EMPTY; B];
    let mut next = [EMPTY; CAP];
    let reach = 2.0 * DUP_TOL;
    let mut best: Option<(usize, usize)> = None;
    for (i, p) in points.iter().enumerate().take(CAP) {
        let (x0, x1) = (dup_cell(p.x - reach), dup_cell(p.x + reach));
        let (y0, y1) = (dup_cell(p.y - reach), dup_cell(p.y + reach));
        let mut scan = |cx: u64, cy: u64| {
            let mut j = head[dup_bucket::<B>(cx, cy)];
            while let Some(q) = points.get(j as usize) {
                if (q - p).norm_squared() < DUP_TOL * DUP_TOL {
                    let pair = (j as usize, i);
                    best = Some(best.map_or(pair, |b| b.min(pair)));
                }
                j = next[j as usize];
            }
        };
        let own = if x0 == x1 && y0 == y1 {
            // Almost always: the tolerance square lies in one cell. A branch of its own: the
            // general branch alone cost 0.4k more instructions per HL at N = 12, 3.7k at 100.
            scan(x0, y0);
            (x0, y0)
        } else {
            // Each distinct cell once (a repeated one would only find the same pairs again).
            scan(x0, y0);
            if x1 != x0 {
                scan(x1, y0);
            }
            if y1 != y0 {
                scan(x0, y1);
                if x1 != x0 {
                    scan(x1, y1);
                }
            }
            (dup_cell(p.x), dup_cell(p.y))
        };
        let b = dup_bucket::<B>(own.0, own.1);
        next[i] = head[b];
        head[b] = i as u16; // i < CAP <= 256
    }
    best
}

/// An unsigned integer whose order is that of `f64::total_cmp` on `v`.
#[inline]
pub(crate) fn total_order_key(v: f64) -> u64 {
    let bits = v.to_bits() as i64;
    // total_cmp's own key (a signed integer), then the sign bit flipped to order unsigned.
    ((bits ^ ((((bits >> 63) as u64) >> 1) as i64)) as u64) ^ (1 << 63)
}

#[cfg(test)]
mod tests {
    use super::Method;

    /// `Method::ALL` holds every variant once (`parse` reads names through it): the match
    /// below stops compiling when a variant is added, and its arms, counted in `VARIANTS`, must
    /// be as many as `ALL`'s entries, each in its place.
    #[test]
    fn every_method_is_in_all_and_parses_back() {
        const VARIANTS: usize = 5;
        assert_eq!(Method::ALL.len(), VARIANTS);
        let position = |m: Method| match m {
            Method::Dlt => 0,
            Method::Hl => 1,
            Method::Vp => 2,
            Method::El => 3,
            Method::Auto => 4,
        };
        for (i, m) in Method::ALL.into_iter().enumerate() {
            assert_eq!(position(m), i, "{m:?}");
            assert_eq!(Method::parse(m.name()), Some(m));
        }
        assert_eq!(Method::parse("hl+"), None);
    }
}
