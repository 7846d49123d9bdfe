//! High level (SPEC §4): tasks, mission files, the expansion of commands into tasks, and
//! the mission planner with its task queue.

mod expand;
mod file;
mod planner;
pub mod task;

pub use expand::leg_time_s;
pub use file::*;
pub use planner::*;

#[cfg(test)]
mod fence_tests;
