//! One module per subcommand; each exposes `Args` (clap) and `run(Args) -> anyhow::Result<i32>`
//! returning the process exit code.

pub mod bench;
pub mod compare;
pub mod demo;
pub mod goal;
pub mod homography;
pub mod library;
pub mod plot;
pub mod simulate;
pub mod stability;
pub mod status;
pub mod stop;
