//! The mutable state of an [`ActivePlantModel`] and of a [`ControlAdaptation`] (what the
//! adaptation mechanism's snapshot and state file hold; see `mechanism_state.rs`).

use serde::{Deserialize, Serialize};

use super::*;
use crate::adaptation::{AdaptCounters, ControlAdaptation, FreezeReason};
use crate::learning::fnn::FnnRlsState;
use crate::learning::lq::LqStatus;

/// An APM's mutable state: its RLS (θ = the net's consequents, P, λ, counters) and the
/// running prediction error. Not in it: premises, normalisation, the training figures.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ApmState {
    /// The RLS of the consequents.
    pub rls: FnnRlsState,
    /// Running mean of `‖e/rms‖²`.
    pub err_num: f64,
    /// Running mean of `‖Δ/rms‖²`.
    pub err_den: f64,
    /// Samples seen by the running error.
    pub err_count: u64,
}

impl ActivePlantModel {
    /// The mutable state only ([`ApmState`]).
    pub fn save_state(&self) -> ApmState {
        ApmState {
            rls: self.rls.save_state(),
            err_num: self.err_num,
            err_den: self.err_den,
            err_count: self.err_count,
        }
    }

    /// Put back a state from [`ActivePlantModel::save_state`] of a model of the same size.
    ///
    /// # Errors
    /// [`AmtcError::Config`] (source `snapshot`, field `what`) for another size or a
    /// non-finite value; the model is then unchanged.
    pub fn load_state(&mut self, s: &ApmState, what: &str) -> Result<()> {
        if !(s.err_num.is_finite() && s.err_den.is_finite()) {
            return Err(AmtcError::config(
                "snapshot",
                format!("{what}.err_num"),
                "non-finite",
                "the running error must be finite",
            ));
        }
        self.rls.load_state(&mut self.fnn, &s.rls, what)?;
        self.err_num = s.err_num;
        self.err_den = s.err_den;
        self.err_count = s.err_count;
        Ok(())
    }
}

/// A control adaptation's mutable state: its switches, freeze and counters. Not in it: the
/// options (weights, horizon, guards), the sweep's workspace, the last step's record (each
/// step writes it before it is read).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControlAdaptationState {
    /// Control adaptation on.
    pub control_on: bool,
    /// Plant adaptation on.
    pub plant_on: bool,
    /// The latched freeze, if frozen.
    pub frozen: Option<FreezeReason>,
    /// The sweep failure that froze it, if that was the cause.
    pub last_sweep_error: Option<LqStatus>,
    /// Step counters.
    pub counters: AdaptCounters,
}

impl ControlAdaptation {
    /// The mutable state only ([`ControlAdaptationState`]).
    pub fn save_state(&self) -> ControlAdaptationState {
        ControlAdaptationState {
            control_on: self.control_on,
            plant_on: self.plant_on,
            frozen: self.frozen,
            last_sweep_error: self.last_sweep_error,
            counters: self.counters,
        }
    }

    /// Put back a state from [`ControlAdaptation::save_state`].
    pub fn load_state(&mut self, s: &ControlAdaptationState) {
        self.control_on = s.control_on;
        self.plant_on = s.plant_on;
        self.frozen = s.frozen;
        self.last_sweep_error = s.last_sweep_error;
        self.counters = s.counters;
    }
}
