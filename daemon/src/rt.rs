//! Real-time set-up of the servo thread, once at its start: SCHED_FIFO priority
//! (thread-priority), CPU affinity (sched_setaffinity) and, process-wide, mlockall. Each is
//! `required` (failure stops the daemon), `preferred` (warn and go on) or `off`.

use thiserror::Error;
use thread_priority::{
    set_thread_priority_and_policy, thread_native_id, RealtimeThreadSchedulePolicy, ThreadPriority,
    ThreadPriorityValue, ThreadSchedulePolicy,
};

use crate::config::{RealtimeSection, Requirement};

/// What happened to one setting.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Outcome {
    Applied,
    NotRequested,
    /// A `preferred` setting failed; the reason is logged at start-up.
    Failed(String),
}

impl Outcome {
    pub fn applied(&self) -> bool {
        *self == Outcome::Applied
    }
}

/// A `required` setting could not be applied.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("required real-time setting `{setting}` failed: {reason}")]
pub struct RtError {
    pub setting: &'static str,
    pub reason: String,
}

/// The outcome of the thread's set-up.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RtReport {
    pub fifo: Outcome,
    pub affinity: Outcome,
}

impl RtReport {
    /// Spinning is allowed only on a pinned thread that is not SCHED_FIFO.
    pub fn spin_allowed(&self) -> bool {
        self.affinity.applied() && !self.fifo.applied()
    }
}

fn settle(
    setting: &'static str,
    req: Requirement,
    result: Result<(), String>,
) -> Result<Outcome, RtError> {
    match (req, result) {
        (Requirement::Off, _) => Ok(Outcome::NotRequested),
        (_, Ok(())) => Ok(Outcome::Applied),
        (Requirement::Required, Err(reason)) => Err(RtError { setting, reason }),
        (Requirement::Preferred, Err(reason)) => Ok(Outcome::Failed(reason)),
    }
}

fn set_fifo(priority: i64) -> Result<(), String> {
    let value = u8::try_from(priority)
        .ok()
        .and_then(|p| ThreadPriorityValue::try_from(p).ok())
        .ok_or_else(|| format!("priority {priority} out of range"))?;
    set_thread_priority_and_policy(
        thread_native_id(),
        ThreadPriority::Crossplatform(value),
        ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo),
    )
    .map_err(|e| format!("{e:?}"))
}

fn set_affinity(cpu: usize) -> Result<(), String> {
    // SAFETY: cpu_set_t is plain data, zeroed is the empty set; CPU_SET is bounds-checked by
    // the config validation (cpu < CPU_SETSIZE); pid 0 is the calling thread.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        if libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) != 0 {
            return Err(std::io::Error::last_os_error().to_string());
        }
    }
    Ok(())
}

/// Applies priority and affinity to the calling thread.
pub fn setup_thread(cfg: &RealtimeSection) -> Result<RtReport, RtError> {
    let fifo = if cfg.fifo == Requirement::Off {
        Ok(())
    } else {
        set_fifo(cfg.priority)
    };
    let fifo = settle("realtime.fifo", cfg.fifo, fifo)?;
    let affinity = if cfg.affinity == Requirement::Off {
        Ok(())
    } else {
        set_affinity(cfg.cpu)
    };
    let affinity = settle("realtime.affinity", cfg.affinity, affinity)?;
    Ok(RtReport { fifo, affinity })
}

/// Locks current and future pages in memory (process-wide; call once before the threads).
pub fn lock_memory(req: Requirement) -> Result<Outcome, RtError> {
    let result = if req == Requirement::Off {
        Ok(())
    } else {
        // SAFETY: plain syscall with constant flags.
        let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
        if rc == 0 {
            Ok(())
        } else {
            Err(std::io::Error::last_os_error().to_string())
        }
    };
    settle("realtime.mlockall", req, result)
}
