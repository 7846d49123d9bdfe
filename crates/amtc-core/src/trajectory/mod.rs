//! Middle level (SPEC §5): the trajectory generator — arc-length path, speed profile,
//! heading, trim schedule, completion check and preview.

mod config;
mod generator;
mod path;
mod trim;

pub use config::*;
pub use generator::*;
pub use path::{goto_path_leaves, PATH_CHECK_SAMPLES};
pub use trim::*;

#[cfg(test)]
mod replan_tests;
