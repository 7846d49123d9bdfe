//! amtc-core: everything that runs each control step of the amtc flight-control stack.
//!
//! Plain Rust (nalgebra, serde, thiserror): no Python, no network. A flight computer can
//! link this crate with no interpreter. Module map (SPEC.md sections in brackets):
//!
//! - [`state`], [`units`], [`angles`]: the 13-element state and 5-element input, units
//!   and heading wrap-around (§2).
//! - [`vehicle`], [`plant`], [`wind`]: the nonlinear helicopter, its parameters, steady wind
//!   and Dryden turbulence (§3).
//! - [`task`], [`mission`]: tasks and the mission planner (§4).
//! - [`trajectory`]: the trajectory generator (§5).
//! - [`control`]: heading transform, local LQR controllers, mode membership (§6).
//! - [`fnn`], [`rls`], [`lq`]: TSK fuzzy neural nets, recursive least squares and the
//!   finite-horizon LQ sweep of the adaptation mechanism (§7).
//! - [`runtime`]: components, ports and the deterministic multi-rate scheduler (§8).
//! - [`error`]: the one error enum of the crate.

pub mod adaptation;
pub mod angles;
pub mod bridge;
pub mod control;
pub mod error;
pub mod fnn;
pub mod lq;
pub mod mission;
pub mod mtc;
pub mod plant;
pub mod rls;
pub mod runtime;
pub mod sim;
pub mod state;
pub mod task;
pub mod trajectory;
pub mod units;
pub mod vehicle;
pub mod wind;

pub use error::{AmtcError, Result};
