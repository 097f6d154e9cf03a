//! A counting global allocator: counts heap allocations made by a thread while it is inside a
//! marked region (the servo cycle). The binary installs it as `#[global_allocator]`, the
//! no-allocation test does the same; the servo thread reports the count in the status.
//!
//! Counting costs one thread-local read per allocation (a const-initialised `Cell`, which
//! itself never allocates) and one relaxed atomic add when inside a region.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicU64, Ordering};

/// Allocations (alloc, alloc_zeroed, realloc) made inside regions, all threads together.
static IN_REGION_ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

thread_local! {
    static IN_REGION: Cell<bool> = const { Cell::new(false) };
    static THREAD_ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

/// The system allocator plus the count. Install with
/// `#[global_allocator] static A: CountingAllocator = CountingAllocator;`.
pub struct CountingAllocator;

#[inline]
fn note() {
    // `try_with` so an allocation during thread-local teardown is never a panic.
    if IN_REGION.try_with(|c| c.get()).unwrap_or(false) {
        IN_REGION_ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        let _ = THREAD_ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
    }
}

// SAFETY: every call is forwarded unchanged to `System`; counting has no effect on memory.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note();
        System.alloc(layout)
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note();
        System.alloc_zeroed(layout)
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note();
        System.realloc(ptr, layout, new_size)
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        System.dealloc(ptr, layout)
    }
}

/// Marks the calling thread as inside (true) or outside (false) a counted region.
#[inline]
pub fn set_in_region(inside: bool) {
    let _ = IN_REGION.try_with(|c| c.set(inside));
}

/// Allocations counted so far (0 when the counting allocator is not installed).
pub fn allocations_in_regions() -> u64 {
    IN_REGION_ALLOCATIONS.load(Ordering::Relaxed)
}

/// Allocations counted inside regions of the calling thread only (unaffected by other
/// threads, e.g. tests running in parallel).
pub fn allocations_in_regions_on_this_thread() -> u64 {
    THREAD_ALLOCATIONS.try_with(|c| c.get()).unwrap_or(0)
}

/// Runs `f` as a counted region (restores "outside" afterwards, also on unwind).
pub fn counted<R>(f: impl FnOnce() -> R) -> R {
    struct Leave;
    impl Drop for Leave {
        fn drop(&mut self) {
            set_in_region(false);
        }
    }
    set_in_region(true);
    let _leave = Leave;
    f()
}
