//! gesturegen: speech → upper-body gesture motion (BVH).
//!
//! The binary is a thin layer over the workspace crates (`audio`, `text`, `model`, `smooth`, `bvh`,
//! `viewer`); this library holds the command-line wiring so that the thin bins (`generate`,
//! `preview`) and the integration tests share it.

pub mod cli;
pub mod cmd;
pub mod input;
pub mod interrupt;
pub mod live;
#[cfg(feature = "sound")]
pub mod mic;
pub mod npy;
pub mod pipeline;
