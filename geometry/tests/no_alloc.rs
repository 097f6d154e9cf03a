//! The solvers allocate nothing: a counting #[global_allocator] (per thread, so parallel tests
//! do not disturb each other) around every estimator that exists, the decomposition, the
//! null-space solver, and nalgebra's fixed-size SVD for C = 3..=16.

mod core_support;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use core_support::*;
use nalgebra::{SMatrix, SVector, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use viservo_geometry::decompose::{decompose, decompose_estimate};
use viservo_geometry::homography::{self, HomographyOptions, Method};
use viservo_geometry::linalg::NullSpace;
use viservo_geometry::GeometryError;

struct Counting;

thread_local! {
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        // try_with: the thread-local may already be gone while a thread shuts down.
        let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Allocations made by `f` on this thread.
fn allocations<T>(f: impl FnOnce() -> T) -> (usize, T) {
    let before = ALLOCATIONS.with(|c| c.get());
    let out = std::hint::black_box(f());
    (ALLOCATIONS.with(|c| c.get()) - before, out)
}

#[test]
fn the_counter_counts() {
    let (n, v) = allocations(|| vec![1u8; 10]);
    assert_eq!((n, v.len()), (1, 10));
}

#[test]
fn estimators_and_decomposition_allocate_nothing() {
    let mut rng = ChaCha8Rng::seed_from_u64(31);
    for n in [8usize, 100, 256] {
        let planar = planar_scene(&mut rng, n, 0.8, 0.3);
        let (cube_d, cube_c, _, _) = cube_scene(&mut rng, n);
        for method in Method::ALL {
            // Without and with the image noise (HL's chi-square path at N <= 9).
            for image_noise in [None, Some(1.0 / 800.0)] {
                let opts = HomographyOptions {
                    method,
                    image_noise,
                    ..Default::default()
                };
                for (what, d, c) in [
                    ("planar", &planar.desired, &planar.current),
                    ("cube", &cube_d, &cube_c),
                ] {
                    let (count, res) = allocations(|| homography::estimate(d, c, &opts));
                    if let Err(GeometryError::ModelMismatch { reason }) = res {
                        if reason.contains("not built") {
                            continue;
                        }
                    }
                    assert_eq!(count, 0, "{method:?} on {what} N = {n} allocated ({res:?})");
                }
            }
        }
        let est = homography::estimate(
            &planar.desired,
            &planar.current,
            &HomographyOptions::default(),
        )
        .unwrap();
        let (count, dec) = allocations(|| {
            decompose(
                &est.h,
                &planar.desired,
                &planar.current,
                Some(&planar.normal),
            )
        });
        assert!(dec.is_ok());
        assert_eq!(count, 0, "decompose N = {n} allocated");
        let (count, dec) =
            allocations(|| decompose(&est.h, &planar.desired, &planar.current, None));
        assert!(dec.is_ok());
        assert_eq!(count, 0, "decompose (no prior) N = {n} allocated");
        // With parallax: the epipolar fit of every candidate over all points.
        let opts = HomographyOptions {
            method: Method::Hl,
            ..Default::default()
        };
        let est = homography::estimate(&cube_d, &cube_c, &opts).unwrap();
        assert!(est.epipole.is_some(), "cube N = {n}: parallax");
        let (count, dec) = allocations(|| decompose_estimate(&est, &cube_d, &cube_c, None));
        assert!(dec.is_ok());
        assert_eq!(count, 0, "decompose_estimate N = {n} allocated");
        // HL told a normal prior on noisy images: where the refined plane disagrees with it,
        // every start and the rotation grid run to the end (`hl/refine.rs`, step 4); with
        // four directions some disagree whatever the plane.
        let jitter = |p: &[nalgebra::Vector2<f64>], rng: &mut ChaCha8Rng| -> Vec<_> {
            p.iter()
                .map(|v| v.map(|x| x + rng.gen_range(-2e-3..2e-3)))
                .collect()
        };
        let told = |prior: Option<Vector3<f64>>| HomographyOptions {
            method: Method::Hl,
            image_noise: Some(1.0 / 800.0),
            normal_prior: prior,
            ..Default::default()
        };
        // Step 4's search runs wherever a prior disagrees with the winner's plane; at N = 8,
        // where its cost bound is widest, draws until it has replaced a winner (the whole
        // path then ran), at most 40 (at N = 100 none of 40 draws was replaced).
        let mut replaced = 0;
        for _ in 0..if n == 8 { 40 } else { 1 } {
            let (noisy_d, noisy_c) = (jitter(&cube_d, &mut rng), jitter(&cube_c, &mut rng));
            let untold = homography::estimate(&noisy_d, &noisy_c, &told(None)).unwrap();
            for prior in [Vector3::x(), Vector3::y(), Vector3::z(), -Vector3::z()] {
                let opts = told(Some(prior));
                let (count, res) = allocations(|| homography::estimate(&noisy_d, &noisy_c, &opts));
                assert_eq!(count, 0, "HL with the prior {prior:?}, N = {n}, allocated");
                replaced += usize::from((res.unwrap().h - untold.h).norm() > 1e-9);
            }
            if replaced > 0 {
                break;
            }
        }
        assert!(
            n > 8 || replaced > 0,
            "no prior changed HL's answer at N = 8"
        );
        // Error paths too.
        let (count, r) = allocations(|| {
            homography::estimate(
                &planar.desired[..3],
                &planar.current[..3],
                &HomographyOptions::default(),
            )
        });
        assert!(r.is_err());
        assert_eq!(count, 0);
    }
}

fn null_space_case<const C: usize>(rng: &mut ChaCha8Rng) {
    let rows: Vec<SVector<f64, C>> = (0..3 * C)
        .map(|_| SVector::from_fn(|_, _| rng.gen_range(-1.0..1.0)))
        .collect();
    let (count, res) = allocations(|| {
        let mut ns = NullSpace::<C>::new();
        for r in &rows {
            ns.push_row(r);
        }
        ns.solve()
    });
    assert!(res.is_ok());
    assert_eq!(count, 0, "NullSpace<{C}> allocated");
}

macro_rules! nalgebra_svd_case {
    ($rng:expr, $($c:literal),*) => {$({
        let m = SMatrix::<f64, $c, $c>::from_fn(|_, _| $rng.gen_range(-1.0..1.0));
        let (count, svd) = allocations(|| m.svd(true, true));
        assert!(svd.singular_values.iter().all(|s| s.is_finite()));
        assert_eq!(count, 0, "nalgebra SVD of SMatrix<f64, {}, {}> allocated", $c, $c);
    })*};
}

#[test]
fn null_space_and_fixed_size_svd_allocate_nothing() {
    let mut rng = ChaCha8Rng::seed_from_u64(32);
    null_space_case::<3>(&mut rng);
    null_space_case::<6>(&mut rng);
    null_space_case::<7>(&mut rng);
    null_space_case::<8>(&mut rng);
    null_space_case::<9>(&mut rng);
    null_space_case::<12>(&mut rng);
    null_space_case::<16>(&mut rng);
    // nalgebra's own fixed-size SVD (not used by the solvers, see linalg.rs) for the record.
    nalgebra_svd_case!(rng, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16);
    let _ = Vector3::<f64>::zeros();
}
