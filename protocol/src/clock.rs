//! CLOCK_MONOTONIC timestamps: every timestamp in a payload is nanoseconds of this clock, so
//! processes on one host can subtract each other's stamps.

/// Nanoseconds of CLOCK_MONOTONIC. Allocation-free and lock-free (a vDSO call on Linux).
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC always exists on Linux,
    // so the call cannot fail (its return value is 0).
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    (ts.tv_sec as u64) * 1_000_000_000 + ts.tv_nsec as u64
}
