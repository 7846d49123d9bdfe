//! Low level (SPEC §6): the heading transform, local LQR controllers, mode membership,
//! the mode transition manager, active control models, and the controllers that fill the
//! controller box (amtc, switched, gain-scheduled, hover-lqr) behind the [`Controller`] trait.

mod acm;
mod controller;
mod gain_scheduled;
mod local;
mod transition;

pub use acm::*;
pub use controller::*;
pub use gain_scheduled::*;
pub use local::*;
pub use transition::*;
