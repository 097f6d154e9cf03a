//! Automatic choice of the three reference points: the triangle of largest area in the
//! desired image (Malis Sec. 6.1, "selecting the three points which maximize the surface of
//! the corresponding triangle").
//!
//! The largest triangle has its vertices on the convex hull, so: Andrew's monotone chain
//! (O(N log N)), then for each first vertex i a rotating pair (j, k) on the hull (for fixed
//! i and j the area is unimodal in k along a convex polygon, and the best k advances with j),
//! O(h^2) for h hull vertices (up to [`SMALL_HULL`] of them, every hull triangle instead).
//! Exact, heap-free, and about 65k area evaluations in the worst case (N = 256 points all on
//! the hull) instead of 2.8M for all triples. Up to 16 points, when at most 10 survive the
//! Akl-Toussaint filter (the points strictly inside the quadrilateral of the extreme points
//! are not hull vertices), every triangle of the survivors is formed instead of the sort and
//! the hull (`hl_count 12 hl+decompose`: 22.3k -> 21.3k instructions per call).

use nalgebra::Vector2;

use crate::error::{GeometryError, Result, MAX_POINTS};

use super::frame::triangle_shape;
use crate::homography::total_order_key;

/// The triangle is rejected as collinear below this shape factor (see `triangle_shape`).
const COLLINEAR_TOL: f64 = 1e-6;

fn cross(o: &Vector2<f64>, a: &Vector2<f64>, b: &Vector2<f64>) -> f64 {
    (a.x - o.x) * (b.y - o.y) - (a.y - o.y) * (b.x - o.x)
}

/// Up to this many hull vertices all C(h, 3) triangles cost less than the rotating search
/// (h ~ 7 for 12 random points: 35 areas instead of ~110 with the search's bookkeeping).
const SMALL_HULL: usize = 10;

/// Up to this many points left by the Akl-Toussaint filter (at N <= 16) all their triangles
/// are formed, without the sort and the hull.
const SMALL_SET: usize = 10;

/// A point with its index in the caller's slice: the hull and the rotating search read the
/// coordinates directly (through indices they were a visible part of HL's cost at N = 12).
#[derive(Debug, Clone, Copy)]
struct Vertex {
    p: Vector2<f64>,
    index: u16,
}

const NO_VERTEX: Vertex = Vertex {
    p: Vector2::new(0.0, 0.0),
    index: 0,
};

/// Indices of the three desired points spanning the triangle of largest area.
///
/// Errors: fewer than 3 or more than [`MAX_POINTS`] points, a non-finite coordinate, or all
/// points (nearly) collinear (`InvalidReferencePoints`).
pub fn choose_reference_points(desired: &[Vector2<f64>]) -> Result<[usize; 3]> {
    let n = desired.len();
    if n < 3 {
        return Err(GeometryError::TooFewPoints { needed: 3, got: n });
    }
    if n > MAX_POINTS {
        return Err(GeometryError::TooManyPoints {
            max: MAX_POINTS,
            got: n,
        });
    }
    if let Some(index) = desired
        .iter()
        .position(|p| !(p.x.is_finite() && p.y.is_finite()))
    {
        return Err(GeometryError::NotFinite { index });
    }
    // Fixed-capacity arrays are written on every call, so their size is picked near N (the
    // hull needs up to 2 N + 1 slots while it is built).
    let best = match n {
        0..=16 => largest_triangle::<16, 33>(desired),
        17..=64 => largest_triangle::<64, 129>(desired),
        65..=128 => largest_triangle::<128, 257>(desired),
        _ => largest_triangle::<MAX_POINTS, { 2 * MAX_POINTS + 1 }>(desired),
    };
    let Some(mut best) = best else {
        return Err(GeometryError::InvalidReferencePoints {
            reason: "all points are collinear",
        });
    };
    best.sort_unstable();
    if !(triangle_shape(&desired[best[0]], &desired[best[1]], &desired[best[2]]) > COLLINEAR_TOL) {
        return Err(GeometryError::InvalidReferencePoints {
            reason: "all points are collinear",
        });
    }
    Ok(best)
}

/// Up to this capacity every point is sorted with the library sort and its float comparator
/// (the filter and integer keys below measured within +-0.7% of this at N = 8 and 12,
/// depending on how the rest of the crate happened to be inlined).
const SMALL_SORT: usize = 16;

/// A test that is false only for points strictly inside the quadrilateral of the leftmost,
/// lowest, rightmost and highest points (first of each in input order), which are inside the
/// convex hull and never its vertices. A degenerate quadrilateral keeps every point.
fn outside_extremes(points: &[Vector2<f64>]) -> impl Fn(&Vector2<f64>) -> bool {
    let first = points.first().copied().unwrap_or_else(Vector2::zeros);
    let (mut left, mut low, mut right, mut high) = (first, first, first, first);
    for p in points {
        if p.x < left.x {
            left = *p;
        }
        if p.x > right.x {
            right = *p;
        }
        if p.y < low.y {
            low = *p;
        }
        if p.y > high.y {
            high = *p;
        }
    }
    // Counter-clockwise: left, low, right, high; inside means left of every edge.
    move |p: &Vector2<f64>| {
        !(cross(&left, &low, p) > 0.0
            && cross(&low, &right, p) > 0.0
            && cross(&right, &high, p) > 0.0
            && cross(&high, &left, p) > 0.0)
    }
}

/// The largest triangle of `desired` (finite, 3 <= N <= CAP points, HULL = 2 CAP + 1), None
/// when the hull has fewer than three vertices.
fn largest_triangle<const CAP: usize, const HULL: usize>(
    desired: &[Vector2<f64>],
) -> Option<[usize; 3]> {
    let desired = &desired[..desired.len().min(CAP)];
    if CAP <= SMALL_SORT {
        // Akl-Toussaint first: when few points survive it (about 8 of 12 random points), all
        // their triangles cost less than sorting and chaining every point.
        let outside = outside_extremes(desired);
        let mut kept = [NO_VERTEX; CAP];
        let mut count = 0;
        for (i, p) in desired.iter().enumerate() {
            if outside(p) {
                kept[count] = Vertex {
                    p: *p,
                    index: i as u16, // i < MAX_POINTS = 256
                };
                count += 1;
            }
        }
        if (3..=SMALL_SET).contains(&count) {
            return Some(every_triangle(&kept[..count]));
        }
        let mut sorted = [NO_VERTEX; CAP];
        for (i, (s, p)) in sorted.iter_mut().zip(desired).enumerate() {
            *s = Vertex {
                p: *p,
                index: i as u16, // i < MAX_POINTS = 256
            };
        }
        let n = desired.len();
        sorted[..n].sort_unstable_by(|a, b| a.p.x.total_cmp(&b.p.x).then(a.p.y.total_cmp(&b.p.y)));
        return hull_triangle::<CAP, HULL>(&sorted[..n]);
    }
    // Akl-Toussaint: the points strictly inside the quadrilateral of the extreme points in x
    // and y are inside the hull, so only the others are sorted and chained (about a third of
    // them for 100 points of the servo's targets), in arrays sized by their number.
    let mut kept = [0u16; CAP];
    let mut count = 0;
    let outside = outside_extremes(desired);
    for (i, p) in desired.iter().enumerate() {
        if outside(p) {
            kept[count] = i as u16; // i < MAX_POINTS = 256
            count += 1;
        }
    }
    let kept = &kept[..count];
    match count {
        0..=16 => sorted_hull_triangle::<16, 33>(desired, kept),
        17..=64 => sorted_hull_triangle::<64, 129>(desired, kept),
        65..=128 => sorted_hull_triangle::<128, 257>(desired, kept),
        _ => sorted_hull_triangle::<MAX_POINTS, { 2 * MAX_POINTS + 1 }>(desired, kept),
    }
}

/// [`hull_triangle`] of the points `kept` (at most K indices into `desired`) in (x, y) order:
/// sorted as single integers (the key of x in the order of `total_cmp` with its lowest 8 bits
/// replaced by the index, N <= 256), which orders x to within 256 ulp, then an insertion pass
/// on the exact (x, y) order that finds nothing to move unless points share x to 256 ulp
/// (tuples of both keys sorted instead cost ~6k more instructions at N = 100, `hl_count`).
fn sorted_hull_triangle<const K: usize, const HULL: usize>(
    desired: &[Vector2<f64>],
    kept: &[u16],
) -> Option<[usize; 3]> {
    let kept = &kept[..kept.len().min(K)];
    let n = kept.len();
    let mut keys = [0u64; K];
    for (k, &i) in keys.iter_mut().zip(kept) {
        *k = (total_order_key(desired[i as usize].x) & !0xff) | u64::from(i);
    }
    keys[..n].sort_unstable();
    let mut sorted = [NO_VERTEX; K];
    for (s, &key) in sorted.iter_mut().zip(&keys[..n]) {
        let index = (key & 0xff) as u16;
        *s = Vertex {
            p: desired[index as usize],
            index,
        };
    }
    let before = |a: &Vertex, b: &Vertex| {
        a.p.x.total_cmp(&b.p.x).then(a.p.y.total_cmp(&b.p.y)) == std::cmp::Ordering::Less
    };
    for a in 1..n {
        let mut b = a;
        while b > 0 && before(&sorted[b], &sorted[b - 1]) {
            sorted.swap(b, b - 1);
            b -= 1;
        }
    }
    hull_triangle::<K, HULL>(&sorted[..n])
}

/// The largest triangle with vertices among `sorted` (at most K points in (x, y) order, HULL =
/// 2 K + 1), None when their hull has fewer than three vertices.
fn hull_triangle<const K: usize, const HULL: usize>(sorted: &[Vertex]) -> Option<[usize; 3]> {
    let n = sorted.len().min(K);
    // Monotone chain: lower hull then upper hull, collinear points dropped. The chain holds
    // positions into `sorted` (u16: 2 bytes per slot to zero instead of 24).
    let mut chain = [0u16; HULL];
    let at = |c: u16| &sorted[c as usize].p;
    let mut h = 0usize;
    for (i, v) in sorted[..n].iter().enumerate() {
        while h >= 2 && cross(at(chain[h - 2]), at(chain[h - 1]), &v.p) <= 0.0 {
            h -= 1;
        }
        chain[h] = i as u16;
        h += 1;
    }
    let lower = h + 1;
    for (i, v) in sorted[..n.saturating_sub(1)].iter().enumerate().rev() {
        while h >= lower && cross(at(chain[h - 2]), at(chain[h - 1]), &v.p) <= 0.0 {
            h -= 1;
        }
        chain[h] = i as u16;
        h += 1;
    }
    let h = h.saturating_sub(1); // the last point repeats the first
    if h < 3 {
        return None;
    }
    // The hull's vertices themselves, for the search below (at most n of them).
    let mut hull = [NO_VERTEX; K];
    for (v, &c) in hull.iter_mut().zip(&chain[..h]) {
        *v = sorted[c as usize];
    }
    let hull = &hull[..h];
    if h <= SMALL_HULL {
        // Every triangle of the hull, without the rotating search's branches.
        return Some(every_triangle(hull));
    }
    let area = |a: usize, b: usize, c: usize| cross(&hull[a].p, &hull[b].p, &hull[c].p).abs();
    let (mut best, mut best_area) = ([0usize, 1, 2], -1.0f64);
    // Cyclic successor on the hull (no integer division in the inner loops).
    let next = |x: usize| if x + 1 == h { 0 } else { x + 1 };
    for i in 0..h {
        let mut k = next(next(i));
        let mut j = i;
        for _ in 1..(h - 1) {
            j = next(j);
            if k == j {
                k = next(k);
            }
            // Advance k while the area grows (unimodal along the hull), never past i; each
            // area is formed once.
            let mut a = area(i, j, k);
            while next(k) != i {
                let ahead = area(i, j, next(k));
                if !(ahead >= a) {
                    break;
                }
                k = next(k);
                a = ahead;
            }
            if a > best_area {
                best_area = a;
                best = [i, j, k];
            }
        }
    }
    Some(best.map(|v| hull[v].index as usize))
}

/// The largest of all C(n, 3) triangles of `points` (n >= 3; the first in their order among
/// equal areas), by their caller's indices.
fn every_triangle(points: &[Vertex]) -> [usize; 3] {
    let n = points.len();
    let (mut best, mut best_area) = ([0usize, 1, 2], -1.0f64);
    for i in 0..n {
        for j in i + 1..n {
            // The edge i -> j is shared by the inner loop's areas.
            let (o, u) = (points[i].p, points[j].p - points[i].p);
            for (k, q) in points.iter().enumerate().skip(j + 1) {
                let v = q.p - o;
                let a = (u.x * v.y - u.y * v.x).abs();
                if a > best_area {
                    best_area = a;
                    best = [i, j, k];
                }
            }
        }
    }
    best.map(|v| points[v].index as usize)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn brute_force(p: &[Vector2<f64>]) -> f64 {
        let mut best = 0.0f64;
        for i in 0..p.len() {
            for j in (i + 1)..p.len() {
                for k in (j + 1)..p.len() {
                    best = best.max(cross(&p[i], &p[j], &p[k]).abs());
                }
            }
        }
        best
    }

    #[test]
    fn matches_brute_force_on_pseudo_random_sets() {
        let mut s = 3u64;
        let mut rnd = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 11) as f64) / ((1u64 << 53) as f64)
        };
        for n in [3usize, 4, 5, 8, 13, 40, 120] {
            for _ in 0..20 {
                let p: Vec<Vector2<f64>> = (0..n).map(|_| Vector2::new(rnd(), rnd())).collect();
                let [a, b, c] = choose_reference_points(&p).unwrap();
                let got = cross(&p[a], &p[b], &p[c]).abs();
                assert!((got - brute_force(&p)).abs() < 1e-12, "n = {n}");
            }
        }
    }

    #[test]
    fn grids_with_shared_coordinates_match_brute_force() {
        // Columns of equal x (the integer sort keys tie, the insertion pass orders them by y),
        // jittered by a few ulp in some columns, in a shuffled input order.
        // Up to 16 points the filter and all triangles of what it keeps answer, by the hull
        // when more than 10 are kept: 3 x 3 and 2 x 4 keep at most 9 and 8, 4 x 4 its 12 edge
        // points; the rest go through the hull of the kept points.
        for (cols, rows) in [
            (3usize, 3usize),
            (2, 4),
            (4, 4),
            (5, 4),
            (10, 10),
            (3, 40),
            (17, 15),
        ] {
            let mut p: Vec<Vector2<f64>> = (0..cols * rows)
                .map(|i| {
                    let (c, r) = (i % cols, i / cols);
                    let x = 0.1 * c as f64 - 0.3;
                    let x = if c % 3 == 1 {
                        x + (r as f64) * f64::EPSILON
                    } else {
                        x
                    };
                    Vector2::new(x, 0.05 * r as f64 + 0.01 * c as f64)
                })
                .collect();
            let len = p.len();
            for i in 0..len {
                p.swap(i, (i * 7919 + 13) % len);
            }
            let [a, b, c] = choose_reference_points(&p).unwrap();
            let got = cross(&p[a], &p[b], &p[c]).abs();
            assert!((got - brute_force(&p)).abs() < 1e-12, "{cols} x {rows}");
        }
        // A tall column of equal x whose two ends, with the one point far right, are the only
        // largest triangle: both ends must survive the ordering into the hull.
        for shift in 0..9 {
            let mut p: Vec<Vector2<f64>> = (0..9)
                .map(|i| Vector2::new(0.0, ((i + shift) % 9) as f64 * 0.25 - 1.0))
                .collect();
            p.push(Vector2::new(1.0, 0.0));
            p.extend((0..8).map(|i| Vector2::new(0.3 + 0.05 * i as f64, 0.1 - 0.02 * i as f64)));
            let [a, b, c] = choose_reference_points(&p).unwrap();
            let got = cross(&p[a], &p[b], &p[c]).abs();
            assert!((got - 2.0).abs() < 1e-12, "shift {shift}: {got}");
        }
    }

    #[test]
    fn points_on_a_circle() {
        // Every point on the hull: the worst case of the rotating search.
        let p: Vec<Vector2<f64>> = (0..200)
            .map(|i| {
                let t = i as f64 * 0.0314159 * 1.0001;
                Vector2::new(t.cos(), t.sin())
            })
            .collect();
        let [a, b, c] = choose_reference_points(&p).unwrap();
        let got = cross(&p[a], &p[b], &p[c]).abs();
        assert!((got - brute_force(&p)).abs() < 1e-12);
    }

    #[test]
    fn collinear_points_are_rejected() {
        let p: Vec<Vector2<f64>> = (0..10)
            .map(|i| Vector2::new(i as f64, 2.0 * i as f64))
            .collect();
        assert!(matches!(
            choose_reference_points(&p),
            Err(GeometryError::InvalidReferencePoints { .. })
        ));
    }
}
