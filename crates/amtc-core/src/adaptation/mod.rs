//! Adaptation (SPEC §7): active plant models, control adaptation, and the adaptation
//! mechanism that runs them in the flight graph.

mod apm;
mod mechanism;
mod mechanism_state;

pub use apm::*;
pub use mechanism::*;
pub use mechanism_state::*;
