//! Which triples of epipolar lines enter the HL system (Malis eq. 30).
//!
//! The paper stacks all C(n, 3) triples of the n non-reference points: O(N^3) rows
//! (2925 at N = 30, 152096 at N = 100). The concurrency of n lines has only n - 2
//! independent constraints, so a bounded set of well-spread triples carries the same
//! information at O(N) cost: the points are ordered by angle about their centroid (epipolar
//! lines through points far apart in angle meet at large angles, which conditions their
//! concurrency), and each point j is combined with the points at fixed fractions of the
//! turn away from it, (j, j + a, j + b) mod n for [`OFFSET_FRACTIONS`].
//! `viservo compare-estimators` compares this set with all triples under noise.

use nalgebra::Vector2;

use crate::error::MAX_POINTS;

/// The fractions of the turn (a/n, b/n) of the bounded set: six triples per point, spread
/// over the circle and none symmetric under rotation (so no triple is generated twice
/// except for rounding at small n).
const OFFSET_FRACTIONS: [(f64, f64); 6] = [
    (0.31, 0.64),
    (0.13, 0.52),
    (0.42, 0.79),
    (0.07, 0.36),
    (0.21, 0.71),
    (0.55, 0.88),
];

/// Which triples to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TripleSet {
    /// O(N): six well-spread triples per point (all triples when that is fewer).
    Bounded,
    /// All C(n, 3) triples, O(N^3), as in the paper (for comparisons only).
    All,
}

/// Number of triples of n points.
fn choose3(n: usize) -> usize {
    if n < 3 {
        0
    } else {
        n * (n - 1) * (n - 2) / 6
    }
}

/// The triples of positions into the non-reference points, computed once per estimate (the
/// angular order is sorted once and reused by every pass over the triples).
pub(crate) struct TripleSchedule {
    order: [usize; MAX_POINTS],
    offsets: [(usize, usize); OFFSET_FRACTIONS.len()],
    n: usize,
    all: bool,
}

impl TripleSchedule {
    pub(crate) fn new(points: &[Vector2<f64>], set: TripleSet) -> Self {
        let n = points.len().min(MAX_POINTS);
        let all = set == TripleSet::All || choose3(n) <= OFFSET_FRACTIONS.len() * n;
        let mut offsets = [(0, 0); OFFSET_FRACTIONS.len()];
        let order = if all {
            [0; MAX_POINTS]
        } else {
            for (o, (fa, fb)) in offsets.iter_mut().zip(OFFSET_FRACTIONS) {
                let a = ((fa * n as f64).round() as usize).clamp(1, n - 2);
                let b = ((fb * n as f64).round() as usize).clamp(a + 1, n - 1);
                *o = (a, b);
            }
            angular_order(&points[..n])
        };
        Self {
            order,
            offsets,
            n,
            all,
        }
    }

    /// Calls `f(j, k, l)` for each triple.
    pub(crate) fn for_each(&self, mut f: impl FnMut(usize, usize, usize)) {
        let n = self.n;
        if self.all {
            for j in 0..n {
                for k in (j + 1)..n {
                    for l in (k + 1)..n {
                        f(j, k, l);
                    }
                }
            }
            return;
        }
        let order = &self.order[..n];
        for &(a, b) in &self.offsets {
            // (j, j + a, j + b) mod n, with the wrap-around taken by hand (no division).
            let (mut k, mut l) = (a, b);
            for &oj in order {
                f(oj, order[k], order[l]);
                k += 1;
                if k == n {
                    k = 0;
                }
                l += 1;
                if l == n {
                    l = 0;
                }
            }
        }
    }
}

/// Positions 0..n sorted by the angle of the point about the centroid (heap-free).
fn angular_order(points: &[Vector2<f64>]) -> [usize; MAX_POINTS] {
    let n = points.len();
    let centroid = points.iter().fold(Vector2::zeros(), |acc, p| acc + p) / n as f64;
    let mut angle = [0.0f64; MAX_POINTS];
    for (a, p) in angle.iter_mut().zip(points) {
        let d = p - centroid;
        *a = d.y.atan2(d.x);
    }
    let mut order = [0usize; MAX_POINTS];
    for (i, o) in order.iter_mut().enumerate().take(n) {
        *o = i;
    }
    order[..n].sort_unstable_by(|&i, &j| angle[i].total_cmp(&angle[j]));
    order
}

#[cfg(test)]
mod tests {
    use super::*;

    fn circle(n: usize) -> Vec<Vector2<f64>> {
        (0..n)
            .map(|i| {
                let t = i as f64 * 2.4;
                Vector2::new(t.cos() * (1.0 + 0.1 * i as f64), t.sin())
            })
            .collect()
    }

    #[test]
    fn bounded_set_is_linear_and_valid() {
        for n in [5usize, 6, 7, 9, 20, 97, 253] {
            let pts = circle(n);
            let mut count = 0;
            let mut seen = vec![0usize; n];
            TripleSchedule::new(&pts, TripleSet::Bounded).for_each(|j, k, l| {
                assert!(j < n && k < n && l < n && j != k && k != l && j != l);
                seen[j] += 1;
                seen[k] += 1;
                seen[l] += 1;
                count += 1;
            });
            assert!(count <= 6 * n, "n = {n}: {count} triples");
            assert!(seen.iter().all(|&s| s > 0), "every point used at n = {n}");
        }
    }

    #[test]
    fn all_set_is_every_triple() {
        let pts = circle(12);
        let mut count = 0;
        TripleSchedule::new(&pts, TripleSet::All).for_each(|_, _, _| count += 1);
        assert_eq!(count, 220);
    }
}
