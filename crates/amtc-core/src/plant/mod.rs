//! The vehicle (SPEC §3): the nonlinear helicopter, its parameters, steady wind and
//! Dryden turbulence.

mod helicopter;
pub mod validated_range;
pub mod vehicle;
pub mod wind;

pub use helicopter::*;
