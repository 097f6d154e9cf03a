//! Which triples of epipolar lines enter the HL system (Malis eq. 30).
//!
//! The paper stacks all C(n, 3) triples of the n non-reference points: O(N^3) rows
//! (2925 at N = 30, 152096 at N = 100). The concurrency of n lines has only n - 2
//! independent constraints, so a bounded set of well-spread triples carries the same
//! information at O(N) cost: the points are ordered by angle about their centroid (epipolar
//! lines through points far apart in angle meet at large angles, which conditions their
//! concurrency), and each point j is combined with the points at fixed fractions of the
//! turn away from it, (j, j + a, j + b) mod n for [`OFFSET_FRACTIONS`]: six per point up to
//! 30 points, then fewer (down to three) as n grows (see [`MIN_PER_POINT`]), less the triples
//! that rounding of the fractions repeats at small n (`distinct_starts`: 39 of 54 at N = 12).
//! `viservo compare-estimators` compares this set with all triples under noise. (Since
//! 2026-12-24 HL's fast path solves every triple from its normal matrix, `hl/gram.rs`, and
//! falls back on these rows where that matrix is not accurate enough.)

use nalgebra::Vector2;

use crate::error::MAX_POINTS;
use crate::homography::total_order_key;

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

/// Six triples per point up to 30 non-reference points (every N of `viservo compare-estimators`,
/// where the set is compared with all triples); beyond, as many per point as keep this many
/// rows, but at least [`MIN_PER_POINT`].
const BOUNDED_ROWS: usize = 180;

/// Fewest triples per point of the bounded set (from 60 non-reference points on). With 1 px
/// noise on 20 cm cube targets (1 m away, generic displacement, 300 samples), 4 per point
/// instead of 6 left the median rotation error of the linear HL unchanged at N = 50 (6.00 vs
/// 5.98 deg) and N = 100 (5.12 vs 5.29 deg), the mean within 2%. 3 instead of 4 (2026-12-24,
/// `viservo compare-estimators --sizes 30,40,50,70,100 --seed 1..6`, the N = 70 and 100 cells):
/// the refined HL's figures moved by a geometric mean factor of 1.0005 (rotation median),
/// 0.9999 (its mean absolute deviation), 0.9998 (its maximum), 1.0022 (translation median),
/// none by more than 3%; the linear HL's by 1.001-1.010; the refined HL + decomposition at
/// N = 100 took 175k instead of 199k instructions (`hl_count`, noise-free; its linear stage
/// has 64 points, `hl.rs`).
const MIN_PER_POINT: usize = 3;

/// Which triples to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TripleSet {
    /// O(N): three to six well-spread triples per point (all triples when that is fewer).
    /// HL's fast solver uses these rows at N = 8-9 and where the all-triples normal matrix
    /// (`hl/gram.rs`, also O(N)) cannot certify its gap; the polish of `hl/polish.rs` too.
    Bounded,
    /// All C(n, 3) triples, O(N^3), as in the paper (for comparisons only).
    All,
}

/// Number of triples of n points.
pub(super) fn choose3(n: usize) -> usize {
    if n < 3 {
        0
    } else {
        n * (n - 1) * (n - 2) / 6
    }
}

/// The bounded set's parameters for one n (`offsets`, `starts`, `per_point` of
/// [`TripleSchedule`]), which depend on n alone.
#[derive(Debug, Clone, Copy)]
struct Offsets {
    offsets: [(u16, u16); OFFSET_FRACTIONS.len()],
    starts: [u16; OFFSET_FRACTIONS.len()],
    per_point: usize,
}

/// [`Offsets`] of n points (n >= 3): the offset pairs (a, b) = the fractions of the turn
/// rounded, their distinct starts and the triples per point.
const fn offsets_of(n: usize) -> Offsets {
    let mut offsets = [(0u16, 0u16); OFFSET_FRACTIONS.len()];
    let mut i = 0;
    while i < OFFSET_FRACTIONS.len() {
        let (fa, fb) = OFFSET_FRACTIONS[i];
        let a = clamp((fa * n as f64).round() as usize, 1, n - 2);
        let b = clamp((fb * n as f64).round() as usize, a + 1, n - 1);
        offsets[i] = (a as u16, b as u16);
        i += 1;
    }
    let per_point = clamp(
        BOUNDED_ROWS.div_ceil(n),
        MIN_PER_POINT,
        OFFSET_FRACTIONS.len(),
    );
    Offsets {
        offsets,
        starts: distinct_starts(n, &offsets, per_point),
        per_point,
    }
}

const fn clamp(x: usize, lo: usize, hi: usize) -> usize {
    if x < lo {
        lo
    } else if x > hi {
        hi
    } else {
        x
    }
}

/// [`offsets_of`] for every n <= MAX_POINTS, at compile time: rounding the fractions and
/// finding the repeated pairs took ~1k instructions per estimate at N = 12, a sixth of the
/// cubic system's own cost. (Entries for n < 3 are unused: those n take every triple.)
const OFFSET_TABLE: [Offsets; MAX_POINTS + 1] = {
    let mut table = [Offsets {
        offsets: [(0, 0); OFFSET_FRACTIONS.len()],
        starts: [0; OFFSET_FRACTIONS.len()],
        per_point: 0,
    }; MAX_POINTS + 1];
    let mut n = 3;
    while n <= MAX_POINTS {
        table[n] = offsets_of(n);
        n += 1;
    }
    table
};

/// The triples of positions into the non-reference points, computed once per estimate (the
/// angular order is sorted once and reused by every pass over the triples). CAP >= n is the
/// capacity of the caller's point arrays: the order (and the keys sorted to find it) are
/// arrays of CAP, not MAX_POINTS, entries, since zeroing and moving 256-entry arrays cost
/// ~1.1k instructions per estimate at N = 12.
pub(crate) struct TripleSchedule<const CAP: usize> {
    /// Positions in angular order (u16: n <= MAX_POINTS = 256; the array is written per call).
    order: [u16; CAP],
    /// The offset pairs, their starting points and the triples per point (`Offsets`); the
    /// starts are n, n / 3 for the pair (n/3, 2n/3), 0 for a pair that repeats an earlier
    /// one's triples (`distinct_starts`).
    offsets: &'static Offsets,
    n: usize,
    all: bool,
}

impl<const CAP: usize> TripleSchedule<CAP> {
    /// The schedule of `n` points, point j of the desired image being `point(j)`.
    pub(crate) fn new(n: usize, point: impl Fn(usize) -> Vector2<f64>, set: TripleSet) -> Self {
        let n = n.min(CAP).min(MAX_POINTS);
        let all = set == TripleSet::All || choose3(n) <= OFFSET_FRACTIONS.len() * n;
        let order = if all {
            [0u16; CAP]
        } else {
            angular_order(n, point)
        };
        Self {
            order,
            offsets: &OFFSET_TABLE[n],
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
        let Offsets {
            offsets,
            starts,
            per_point,
        } = self.offsets;
        for (&(a, b), &starts) in offsets.iter().zip(starts).take(*per_point) {
            // (j, j + a, j + b) mod n, with the wrap-around taken by hand (no division).
            let (mut k, mut l) = (a as usize, b as usize);
            for &oj in &order[..starts as usize] {
                f(oj as usize, order[k] as usize, order[l] as usize);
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

/// For each offset pair (a, b) of the schedule, how many starting points j give triples
/// (j, j + a, j + b) mod n not already given: the triple's cyclic gaps (a, b - a, n - b) fix
/// its set of n triples up to the start, so a pair whose gaps are a rotation of an earlier
/// pair's repeats that pair's triples (0 starts), and gaps (n/3, n/3, n/3) repeat each triple
/// three times (n / 3 starts). The fractions are not rotations of each other, but rounding
/// makes them so at small n: at n = 9 (N = 12) 15 of the 54 triples were repeats, which
/// only weighted a few rows double and cost 28% of the cubic system's time.
const fn distinct_starts(
    n: usize,
    offsets: &[(u16, u16); OFFSET_FRACTIONS.len()],
    per_point: usize,
) -> [u16; OFFSET_FRACTIONS.len()] {
    const fn gaps(n: usize, (a, b): (u16, u16)) -> [usize; 3] {
        [a as usize, (b - a) as usize, n - b as usize]
    }
    let mut starts = [0; OFFSET_FRACTIONS.len()];
    let mut i = 0;
    while i < per_point {
        let g = gaps(n, offsets[i]);
        let mut repeated = false;
        let mut o = 0;
        while o < i {
            let h = gaps(n, offsets[o]);
            let mut r = 0;
            while r < 3 {
                if h[r] == g[0] && h[(r + 1) % 3] == g[1] && h[(r + 2) % 3] == g[2] {
                    repeated = true;
                }
                r += 1;
            }
            o += 1;
        }
        starts[i] = if repeated {
            0
        } else if g[0] == g[1] && g[1] == g[2] {
            (n / 3) as u16
        } else {
            n as u16
        };
        i += 1;
    }
    starts
}

/// A pseudo-angle of (dx, dy), strictly increasing with the true angle over one turn starting
/// at -90 deg (values in [-1, 3)), without atan2: the triples are taken cyclically on the
/// order, so only the cyclic order matters, not where the turn starts.
#[inline]
fn pseudo_angle(dx: f64, dy: f64) -> f64 {
    let s = dx.abs() + dy.abs();
    if !(s > 0.0) {
        return 0.0;
    }
    let r = dy / s;
    if dx >= 0.0 {
        r
    } else {
        2.0 - r
    }
}

/// Positions 0..n sorted by the angle of the point about the centroid (heap-free).
fn angular_order<const CAP: usize>(n: usize, point: impl Fn(usize) -> Vector2<f64>) -> [u16; CAP] {
    let n = n.min(CAP).min(MAX_POINTS);
    let centroid = (0..n).fold(Vector2::zeros(), |acc, j| acc + point(j)) / n as f64;
    let angle = |j: usize| {
        let d = point(j) - centroid;
        pseudo_angle(d.x, d.y)
    };
    // Fast path: single integers, the angle's key in the order of total_cmp with its lowest 8
    // bits replaced by the position (n <= 256), sorted in place (~half the instructions of
    // sorting positions by their float angles, 14k at N = 100). When those truncated keys
    // are all distinct the angles are too, their order is unique and this is it; otherwise
    // (equal or nearly equal angles) the positions are sorted as before, so that ties come
    // out in the order they always did.
    let mut keys = [0u64; CAP];
    for (j, k) in keys.iter_mut().enumerate().take(n) {
        *k = (total_order_key(angle(j)) & !0xff) | j as u64;
    }
    keys[..n].sort_unstable();
    let mut order = [0u16; CAP];
    if keys[..n].windows(2).all(|w| (w[0] ^ w[1]) >> 8 != 0) {
        for (o, k) in order.iter_mut().zip(&keys[..n]) {
            *o = (k & 0xff) as u16;
        }
        return order;
    }
    let mut angles = [0.0f64; CAP];
    for (j, a) in angles.iter_mut().enumerate().take(n) {
        *a = angle(j);
    }
    for (i, o) in order.iter_mut().enumerate().take(n) {
        *o = i as u16;
    }
    order[..n].sort_unstable_by(|&i, &j| angles[i as usize].total_cmp(&angles[j as usize]));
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
            TripleSchedule::<MAX_POINTS>::new(n, |j| pts[j], TripleSet::Bounded).for_each(
                |j, k, l| {
                    assert!(j < n && k < n && l < n && j != k && k != l && j != l);
                    seen[j] += 1;
                    seen[k] += 1;
                    seen[l] += 1;
                    count += 1;
                },
            );
            assert!(count <= 6 * n, "n = {n}: {count} triples");
            if n >= 60 {
                assert_eq!(count, 3 * n, "n = {n}: three per point");
            }
            assert!(seen.iter().all(|&s| s > 0), "every point used at n = {n}");
        }
    }

    #[test]
    fn bounded_set_repeats_no_triple() {
        // Rounding of the fractions makes some offset pairs equivalent at n = 8, 9, 12, 15, 18.
        for n in 8usize..=60 {
            let pts = circle(n);
            let mut seen = std::collections::HashSet::new();
            let mut count = 0;
            TripleSchedule::<MAX_POINTS>::new(n, |j| pts[j], TripleSet::Bounded).for_each(
                |j, k, l| {
                    let mut t = [j, k, l];
                    t.sort_unstable();
                    assert!(seen.insert(t), "n = {n}: {t:?} twice");
                    count += 1;
                },
            );
            // At least four per point (three from 60 points on) survive rounding's repeats.
            let per_point = BOUNDED_ROWS.div_ceil(n).clamp(MIN_PER_POINT, 4);
            assert!(
                count >= per_point * n - 2 * n / 3,
                "n = {n}: only {count} triples"
            );
        }
    }

    #[test]
    fn pseudo_angle_orders_like_atan2_cyclically() {
        let mut s = 9u64;
        let mut rnd = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 11) as f64) / ((1u64 << 53) as f64) * 2.0 - 1.0
        };
        for _ in 0..2000 {
            let (a, b) = ((rnd(), rnd()), (rnd(), rnd()));
            // Both measured from the same start of the turn (-90 deg).
            let turn = |(x, y): (f64, f64)| {
                let t = f64::atan2(y, x) + core::f64::consts::FRAC_PI_2;
                if t < 0.0 {
                    t + 2.0 * core::f64::consts::PI
                } else {
                    t
                }
            };
            let by_atan = turn(a) < turn(b);
            let by_pseudo = pseudo_angle(a.0, a.1) < pseudo_angle(b.0, b.1);
            assert_eq!(by_atan, by_pseudo, "{a:?} {b:?}");
        }
    }

    /// The positions sorted by their float angles (the order the schedule always used).
    fn reference_order(pts: &[Vector2<f64>]) -> Vec<u16> {
        let n = pts.len();
        let centroid = pts.iter().fold(Vector2::zeros(), |a, p| a + p) / n as f64;
        let angles: Vec<f64> = pts
            .iter()
            .map(|p| pseudo_angle(p.x - centroid.x, p.y - centroid.y))
            .collect();
        let mut order: Vec<u16> = (0..n as u16).collect();
        order.sort_unstable_by(|&i, &j| angles[i as usize].total_cmp(&angles[j as usize]));
        order
    }

    #[test]
    fn angular_order_is_the_float_sort_with_and_without_ties() {
        // Spirals (distinct angles) and grids centred on their centroid (points on one ray
        // from it have exactly equal pseudo-angles: the tie path).
        for n in [5usize, 9, 13, 30, 97, 256] {
            let pts = circle(n);
            assert_eq!(
                &angular_order::<MAX_POINTS>(n, |j| pts[j])[..n],
                &reference_order(&pts)[..]
            );
        }
        for side in [3usize, 4, 5, 9, 16] {
            let pts: Vec<Vector2<f64>> = (0..side * side)
                .map(|i| Vector2::new((i % side) as f64 * 0.25, (i / side) as f64 * 0.25))
                .collect();
            let n = pts.len();
            assert_eq!(
                &angular_order::<MAX_POINTS>(n, |j| pts[j])[..n],
                &reference_order(&pts)[..]
            );
        }
    }

    #[test]
    fn all_set_is_every_triple() {
        let pts = circle(12);
        let mut count = 0;
        TripleSchedule::<MAX_POINTS>::new(pts.len(), |j| pts[j], TripleSet::All)
            .for_each(|_, _, _| count += 1);
        assert_eq!(count, 220);
    }
}
