//! Sampling a plan and computing the tracking law allocate nothing (counting allocator).

mod planner_common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use nalgebra::Vector2;
use planner_common::scenario;
use viservo_control::law::tracking::{Tracking, TrackingConfig};
use viservo_control::planner::{build_plan, PlannedSample};

struct Counting;

thread_local! {
    // Per thread: the test harness's own threads allocate concurrently and must not count.
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

fn count() -> usize {
    ALLOCATIONS.with(|c| c.get())
}

fn bump() {
    // `try_with`: the allocator may run while the thread-local is being torn down.
    let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        bump();
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        bump();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn sampling_and_tracking_do_not_allocate() {
    // The counter sees this thread's allocations.
    let b = count();
    let v = std::hint::black_box(vec![1u8; 10]);
    assert!(count() > b && v.len() == 10);
    let names = [
        "mezouar_energy_straight",
        "relay_two_views",
        "potential_sec82_visibility_joints",
    ];
    for name in names {
        let sc = scenario(name);
        let plan = build_plan(&sc.spec, &sc.ctx).unwrap();
        let law = Tracking::new(TrackingConfig {
            gain: 3.0,
            feedforward: true,
        })
        .unwrap();
        let mut sample = Box::new(PlannedSample::default());
        let current = vec![Vector2::new(0.01, -0.02); sc.ctx.target_points.len()];
        let mut acc = 0.0;
        let before = count();
        for k in 0..2000 {
            let t = plan.duration() * k as f64 / 1999.0;
            plan.sample(t, &mut sample).unwrap();
            acc += law.compute(&current, &sample).unwrap().screw.norm();
        }
        let after = count();
        assert!(acc.is_finite());
        assert_eq!(after - before, 0, "{name}: {} allocations", after - before);
    }
}
