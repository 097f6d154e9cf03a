//! Automatic choice of the three reference points: the triangle of largest area in the
//! desired image (Malis Sec. 6.1, "selecting the three points which maximize the surface of
//! the corresponding triangle").
//!
//! The largest triangle has its vertices on the convex hull, so: Andrew's monotone chain
//! (O(N log N)), then for each first vertex i a rotating pair (j, k) on the hull (for fixed
//! i and j the area is unimodal in k along a convex polygon, and the best k advances with j),
//! O(h^2) for h hull vertices. Exact, heap-free, and about 65k area evaluations in the worst
//! case (N = 256 points all on the hull) instead of 2.8M for all triples.

use nalgebra::Vector2;

use crate::error::{GeometryError, Result, MAX_POINTS};

use super::frame::triangle_shape;

/// The triangle is rejected as collinear below this shape factor (see `triangle_shape`).
const COLLINEAR_TOL: f64 = 1e-6;

fn cross(o: &Vector2<f64>, a: &Vector2<f64>, b: &Vector2<f64>) -> f64 {
    (a.x - o.x) * (b.y - o.y) - (a.y - o.y) * (b.x - o.x)
}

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
    // u16 indices (n <= MAX_POINTS = 256): these fixed-capacity arrays are written on every
    // call, so their size shows in HL's time.
    let mut sorted = [0u16; MAX_POINTS];
    for (i, s) in sorted.iter_mut().enumerate().take(n) {
        *s = i as u16;
    }
    sorted[..n].sort_unstable_by(|&a, &b| {
        let (p, q) = (&desired[a as usize], &desired[b as usize]);
        p.x.total_cmp(&q.x).then(p.y.total_cmp(&q.y))
    });
    // Monotone chain: lower hull then upper hull, collinear points dropped.
    let mut hull = [0u16; 2 * MAX_POINTS + 1];
    let mut h = 0usize;
    let at = |i: u16| &desired[i as usize];
    for &i in &sorted[..n] {
        while h >= 2 && cross(at(hull[h - 2]), at(hull[h - 1]), at(i)) <= 0.0 {
            h -= 1;
        }
        hull[h] = i;
        h += 1;
    }
    let lower = h + 1;
    for &i in sorted[..n.saturating_sub(1)].iter().rev() {
        while h >= lower && cross(at(hull[h - 2]), at(hull[h - 1]), at(i)) <= 0.0 {
            h -= 1;
        }
        hull[h] = i;
        h += 1;
    }
    let h = h.saturating_sub(1); // the last point repeats the first
    if h < 3 {
        return Err(GeometryError::InvalidReferencePoints {
            reason: "all points are collinear",
        });
    }
    let area = |a: usize, b: usize, c: usize| cross(at(hull[a]), at(hull[b]), at(hull[c])).abs();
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
                best = [hull[i] as usize, hull[j] as usize, hull[k] as usize];
            }
        }
    }
    best.sort_unstable();
    if !(triangle_shape(&desired[best[0]], &desired[best[1]], &desired[best[2]]) > COLLINEAR_TOL) {
        return Err(GeometryError::InvalidReferencePoints {
            reason: "all points are collinear",
        });
    }
    Ok(best)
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
