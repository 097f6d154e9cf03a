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
/// Allocations of iceoryx2's connection setup inside regions ([`connecting`]).
static CONNECTING_ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

/// The thread's state: outside any region, inside a counted one, or in a connection setup
/// inside one.
const OUTSIDE: u8 = 0;
const COUNTED: u8 = 1;
const CONNECTING: u8 = 2;

thread_local! {
    static STATE: Cell<u8> = const { Cell::new(OUTSIDE) };
    static THREAD_ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

/// The system allocator plus the count. Install with
/// `#[global_allocator] static A: CountingAllocator = CountingAllocator;`.
pub struct CountingAllocator;

#[inline]
fn note() {
    // `try_with` so an allocation during thread-local teardown is never a panic.
    match STATE.try_with(|c| c.get()).unwrap_or(OUTSIDE) {
        COUNTED => {
            IN_REGION_ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
            let _ = THREAD_ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
        }
        CONNECTING => {
            CONNECTING_ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        _ => {}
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
    let _ = STATE.try_with(|c| c.set(if inside { COUNTED } else { OUTSIDE }));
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

/// Runs `f` as connection setup: an allocation it makes inside a counted region goes to
/// [`allocations_connecting_peers`] instead of the cycle's count; the state it found is
/// restored afterwards (also on unwind). Only for iceoryx2's connection of a screw listener
/// that joined mid-cycle ([`crate::servo_io::ServoIo::publish`]), the one allocation the
/// daemon cannot move out of the cycle; its time stays in the cycle's measured latency.
pub fn connecting<R>(f: impl FnOnce() -> R) -> R {
    struct Restore(u8);
    impl Drop for Restore {
        fn drop(&mut self) {
            let _ = STATE.try_with(|c| c.set(self.0));
        }
    }
    let found = STATE.try_with(|c| c.get()).unwrap_or(OUTSIDE);
    let _restore = Restore(found);
    if found == COUNTED {
        let _ = STATE.try_with(|c| c.set(CONNECTING));
    }
    f()
}

/// Allocations of connection setup made inside regions ([`connecting`]), all threads.
pub fn allocations_connecting_peers() -> u64 {
    CONNECTING_ALLOCATIONS.load(Ordering::Relaxed)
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
