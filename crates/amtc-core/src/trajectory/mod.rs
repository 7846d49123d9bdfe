//! Middle level (SPEC §5): the trajectory generator — arc-length path, speed profile,
//! heading, trim schedule, completion check and preview.

mod config;
mod generator;
mod path;
mod trim;

pub use config::*;
pub use generator::*;
pub use trim::*;
