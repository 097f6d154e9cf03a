//! viservo-sim: a simulated camera on a robot, as a separate process talking iceoryx2.
//!
//! The library holds everything that does not need IPC (configuration, the camera, the robot
//! and its watchdog, the stepped simulation) so it is tested without processes; `main.rs` is
//! the process around it.

pub mod arm;
pub mod config;
pub mod render;
pub mod robot;
pub mod simulator;
pub mod wire;

pub use config::{ConfigError, SimConfig};
pub use simulator::{SimStats, Simulator};
