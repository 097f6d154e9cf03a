//! CLOCK_MONOTONIC timestamps: every timestamp in a payload is nanoseconds of this clock, so
//! processes on one host can subtract each other's stamps.

/// Nanoseconds of CLOCK_MONOTONIC. Allocation-free and lock-free (a vDSO call on Linux).
pub fn monotonic_ns() -> u64 {
    read_clock(libc::CLOCK_MONOTONIC)
}

/// CPU time of the calling thread, ns (CLOCK_THREAD_CPUTIME_ID). Allocation-free and
/// lock-free, but a syscall (about 1.5 us on the 2-vCPU VM; CLOCK_MONOTONIC: 40 ns).
pub fn thread_cpu_ns() -> u64 {
    read_clock(libc::CLOCK_THREAD_CPUTIME_ID)
}

fn read_clock(id: libc::clockid_t) -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; both clocks read here always exist on
    // Linux (the calling thread's CPU clock included), so the call cannot fail (its return
    // value is 0).
    unsafe { libc::clock_gettime(id, &mut ts) };
    (ts.tv_sec as u64) * 1_000_000_000 + ts.tv_nsec as u64
}

/// Sleeps until CLOCK_MONOTONIC reaches the absolute time `target_ns`
/// (clock_nanosleep with TIMER_ABSTIME, so the wake-up does not drift with the time spent
/// computing). A signal ends the sleep early: callers re-check the clock.
pub fn sleep_until(target_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (target_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (target_ns % 1_000_000_000) as libc::c_long,
    };
    // SAFETY: a valid timespec; with TIMER_ABSTIME the remaining-time pointer may be null.
    // EINTR just ends the sleep early, which the doc above hands to the caller.
    unsafe {
        libc::clock_nanosleep(
            libc::CLOCK_MONOTONIC,
            libc::TIMER_ABSTIME,
            &ts,
            std::ptr::null_mut(),
        );
    }
}
