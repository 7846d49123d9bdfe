//! Adaptation (SPEC §7): active plant models, control adaptation, and the adaptation
//! mechanism that runs them in the flight graph.

mod apm;
mod control_adaptation;
mod mechanism;
mod plant_data;

pub use apm::*;
pub use control_adaptation::*;
pub use mechanism::*;
pub use plant_data::*;
