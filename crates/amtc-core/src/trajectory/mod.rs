//! Middle level (SPEC §5): the trajectory generator — arc-length path, speed profile,
//! heading, trim schedule, completion check and preview.

mod generator;

pub use generator::*;
