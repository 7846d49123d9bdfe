//! amtc-core: everything that runs each control step of the amtc flight-control stack.
//!
//! Plain Rust (nalgebra, serde, thiserror): no Python, no network. A flight computer can
//! link this crate with no interpreter. The folders follow the levels of SPEC §1 (section
//! numbers in brackets; `docs/architecture.md` draws the map):
//!
//! - [`state`], [`units`], [`angles`], [`error`]: the 13-element state and 5-element
//!   input, units, heading wrap-around (§2), and the one error enum of the crate.
//! - [`plant`]: the nonlinear helicopter, its vehicle parameters, steady wind and Dryden
//!   turbulence (§3).
//! - [`mission`]: tasks and the mission planner — the high level (§4).
//! - [`trajectory`]: the trajectory generator — the middle level (§5).
//! - [`control`]: heading transform, local LQRs, mode membership, transition manager,
//!   active control models and the controllers — the low level (§6).
//! - [`learning`]: TSK fuzzy neural nets, recursive least squares and the finite-horizon
//!   LQ sweep (§7).
//! - [`adaptation`]: active plant models, control adaptation and the adaptation mechanism
//!   (§7).
//! - [`runtime`]: ports, components, the graph as data, the registry and the
//!   deterministic multi-rate scheduler (§8).
//! - [`flight`]: the five boxes as components, their messages and configuration, the
//!   flight graph, the simulation runner and the component host (§1, §8).

// Range checks are written `!(x > 0.0)` on purpose, so that NaN fails them (STYLE.md);
// numerical kernels index several arrays in one loop, which reads better than zipped iterators.
#![allow(
    clippy::neg_cmp_op_on_partial_ord,
    clippy::needless_range_loop,
    clippy::too_many_arguments
)]

pub mod adaptation;
pub mod angles;
pub mod control;
pub mod error;
pub mod event_text;
pub mod flight;
pub mod learning;
pub mod mission;
pub mod plant;
pub mod runtime;
pub mod state;
pub mod trajectory;
pub mod units;

pub use error::{AmtcError, Result};
