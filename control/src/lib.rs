//! viservo control: visual servoing laws (IBVS, PBVS, 2.5D), trajectory planners
//! (Mezouar-Chaumette, Ruf-Horaud), stability analysis (Malis Sec. 4) and the in-process
//! closed-loop simulator used by `viservo simulate` and by the tests.
//!
//! Every per-step function is allocation-free so the daemon can call it from its servo cycle;
//! planning (which may allocate) runs off that thread.

pub mod arm;
pub mod error;
pub mod interaction;
pub mod law;
pub mod pipeline;
pub mod planner;
pub mod sim;
pub mod stability;
pub mod stereo;

pub use error::ControlError;
