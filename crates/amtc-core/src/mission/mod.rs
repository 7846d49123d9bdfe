//! High level (SPEC §4): tasks, mission files, the mission planner and its task queue.

mod planner;
pub mod task;

pub use planner::*;
