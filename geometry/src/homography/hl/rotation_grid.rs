//! The 60 rotations of the icosahedral group, an even covering of SO(3), built from unit
//! quaternions: the 120 vertices of the 600-cell (Coxeter, *Regular Polytopes*, Sec. 8.7) up
//! to sign. HL's refinement searches it when no start from the linear answer converges
//! (`refine.rs`). Every rotation is within 45 deg of one of them (43.9 deg measured over
//! 20000 uniform random rotations, the tests).

use nalgebra::{Matrix3, Quaternion, UnitQuaternion};

/// Number of rotations of the grid.
pub(super) const GRID_ROTATIONS: usize = 60;

/// The grid, built without allocation.
pub(super) fn icosahedral_rotations() -> [Matrix3<f64>; GRID_ROTATIONS] {
    let phi = (1.0 + 5.0_f64.sqrt()) / 2.0;
    let mut out = [Matrix3::identity(); GRID_ROTATIONS];
    let mut k = 0;
    let mut push = |q: [f64; 4]| {
        // One of q and -q: the first non-zero coordinate positive.
        let lead = q.iter().find(|v| **v != 0.0).copied().unwrap_or(1.0);
        if lead > 0.0 {
            let u = UnitQuaternion::from_quaternion(Quaternion::new(q[0], q[1], q[2], q[3]));
            out[k] = *u.to_rotation_matrix().matrix();
            k += 1;
        }
    };
    for i in 0..4 {
        let mut q = [0.0; 4];
        q[i] = 1.0;
        push(q);
    }
    for s in 0..16 {
        let q = [0, 1, 2, 3].map(|b| if s >> b & 1 == 1 { -0.5 } else { 0.5 });
        push(q);
    }
    let base = [phi / 2.0, 0.5, 1.0 / (2.0 * phi), 0.0];
    for p in EVEN_PERMUTATIONS {
        for s in 0..8 {
            let signed = [0, 1, 2].map(|b| if s >> b & 1 == 1 { -base[b] } else { base[b] });
            let mut q = [0.0; 4];
            for (j, &slot) in p.iter().enumerate() {
                q[slot] = if j < 3 { signed[j] } else { 0.0 };
            }
            push(q);
        }
    }
    debug_assert_eq!(k, GRID_ROTATIONS);
    out
}

/// The 12 even permutations of (0, 1, 2, 3): `p[j]` is where element j goes.
const EVEN_PERMUTATIONS: [[usize; 4]; 12] = [
    [0, 1, 2, 3],
    [0, 2, 3, 1],
    [0, 3, 1, 2],
    [1, 0, 3, 2],
    [1, 2, 0, 3],
    [1, 3, 2, 0],
    [2, 0, 1, 3],
    [2, 1, 3, 0],
    [2, 3, 0, 1],
    [3, 0, 2, 1],
    [3, 1, 0, 2],
    [3, 2, 1, 0],
];

#[cfg(test)]
mod tests {
    use super::*;
    use crate::so3;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn nearest_deg(grid: &[Matrix3<f64>], r: &Matrix3<f64>) -> f64 {
        grid.iter()
            .map(|g| so3::distance(g, r).to_degrees())
            .fold(f64::INFINITY, f64::min)
    }

    #[test]
    fn the_grid_is_the_icosahedral_group() {
        let grid = icosahedral_rotations();
        for (i, a) in grid.iter().enumerate() {
            assert!((a.transpose() * a - Matrix3::identity()).norm() < 1e-14);
            assert!((a.determinant() - 1.0).abs() < 1e-14);
            // Distinct: the nearest other element is a 72 deg rotation away (the group's
            // smallest non-zero angle, a fifth of a turn about a 5-fold axis).
            let others: Vec<_> = grid
                .iter()
                .enumerate()
                .filter(|(j, _)| *j != i)
                .map(|(_, g)| *g)
                .collect();
            assert!((nearest_deg(&others, a) - 72.0).abs() < 1e-9);
            // Closed under composition.
            for b in &grid {
                assert!(nearest_deg(&grid, &(a * b)) < 1e-6);
            }
        }
    }

    /// An upper bound of the largest angle from a rotation to the grid, degrees.
    const COVERING_DEG: f64 = 45.0;

    #[test]
    fn every_rotation_is_near_the_grid() {
        let grid = icosahedral_rotations();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut worst: f64 = 0.0;
        for _ in 0..20000 {
            // Uniform on SO(3): a uniform unit quaternion (Gaussian coordinates, normalised).
            let q: [f64; 4] = [0; 4].map(|_| rng.sample(rand_distr::StandardNormal));
            let u = UnitQuaternion::from_quaternion(Quaternion::new(q[0], q[1], q[2], q[3]));
            worst = worst.max(nearest_deg(&grid, u.to_rotation_matrix().matrix()));
        }
        assert!(worst < COVERING_DEG, "{worst}");
        assert!(worst > 0.8 * COVERING_DEG, "{worst}: the bound is loose");
    }
}
