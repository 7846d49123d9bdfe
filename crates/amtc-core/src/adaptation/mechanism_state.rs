//! The adaptation mechanism's mutable state ([`AdaptationState`]): what a snapshot holds and
//! what a restarted adaptation process resumes from (SPEC §7; issue 9 item 6, issue 12
//! item 3).
//!
//! **State, not parameters.** Per adapted transition: the ACM's consequents with their RLS
//! covariance, the APM's consequents with their RLS covariance and running prediction
//! error, the control adaptation's switches, freeze and counters, and the bounded residual.
//! For the box: the last sample x(k−1), the active transition, the switches and the ones
//! still pending, the message sequence, the counters and the replayed integrator. Not in
//! it: the local LQR gains, the modes' Q, R and S, the premises (centres, widths) and
//! normalisations of the nets, the LQ sweep's workspace — the flight's configuration gives
//! them, and [`AdaptationMechanism::load_state`] checks that the state fits them.

use serde::{Deserialize, Serialize};

use super::*;
use crate::error::{AmtcError, Result};
use crate::learning::fnn::FnnRlsState;
use crate::state::{Input, State};

/// One adapted transition's mutable state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AdaptSlotState {
    /// `mode_i~mode_j`: the transition (checked on load).
    pub label: String,
    /// The ACM's RLS (θ = its consequents, P, λ, counters).
    pub acm: FnnRlsState,
    /// The APM's RLS and running prediction error.
    pub apm: ApmState,
    /// The control adaptation's switches, freeze and counters.
    pub adaptation: ControlAdaptationState,
    /// The low-passed residual (SPEC §7 step 8).
    pub residual: Input,
    /// The low-passed one-step disturbance estimate (zero without one).
    #[serde(default)]
    pub disturbance: State,
}

/// The adaptation mechanism's mutable state (see the module docs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AdaptationState {
    /// Per adapted transition, in the box's order.
    pub slots: Vec<AdaptSlotState>,
    /// The previous state x(k−1) and whether it is valid.
    pub x_prev: State,
    /// Whether `x_prev` holds a sample.
    pub has_prev: bool,
    /// Index of the transition active at the last firing.
    pub active: Option<usize>,
    /// Control adaptation switched on.
    pub control_on: bool,
    /// Plant adaptation switched on.
    pub plant_on: bool,
    /// Switches not yet applied (times in the box's clock).
    pub pending_switches: Vec<AdaptationSwitch>,
    /// Sequence number of the last ACM update sent.
    pub seq: u64,
    /// Counters.
    pub counts: AdaptationCounts,
    /// The replayed integrator of the controller (integral action), if any.
    pub integrator: Option<crate::control::Integrator>,
    /// Residual statistics: largest |r_c|/range_c, sum of squares, steps.
    pub residual_max: f64,
    /// Sum of squares of the per-step largest residual.
    pub residual_sq: f64,
    /// Steps the residual was applied.
    pub residual_steps: u64,
}

impl AdaptationState {
    /// Move every time in the state by `dt_s` (from one clock to another: a restarted
    /// process's clock starts at its join time).
    pub fn shift_times(&mut self, dt_s: f64) {
        for s in &mut self.pending_switches {
            s.at_s += dt_s;
        }
    }

    /// The adapted ACM consequents per transition, `(label, θ)` (for comparisons and logs).
    pub fn acm_consequents(&self) -> Vec<(String, Vec<f64>)> {
        self.slots
            .iter()
            .map(|s| (s.label.clone(), s.acm.rls.theta.clone()))
            .collect()
    }
}

fn misfit(field: impl Into<String>, value: impl std::fmt::Display, why: &str) -> AmtcError {
    AmtcError::config("snapshot", field, value, why)
}

impl AdaptationMechanism {
    /// The mutable state only ([`AdaptationState`]).
    pub fn save_state(&self) -> AdaptationState {
        AdaptationState {
            slots: self
                .slots
                .iter()
                .map(|s| AdaptSlotState {
                    label: s.label.clone(),
                    acm: s.acm.rls().save_state(),
                    apm: s.apm.save_state(),
                    adaptation: s.ca.save_state(),
                    residual: s.residual,
                    disturbance: s.disturbance,
                })
                .collect(),
            x_prev: self.x_prev,
            has_prev: self.has_prev,
            active: self.active,
            control_on: self.control_on,
            plant_on: self.plant_on,
            pending_switches: self.switches[self.next_switch..].to_vec(),
            seq: self.seq,
            counts: self.counts,
            integrator: self.integrator.clone(),
            residual_max: self.residual_max,
            residual_sq: self.residual_sq,
            residual_steps: self.residual_steps,
        }
    }

    /// Put back a state from [`AdaptationMechanism::save_state`] of a box built from the
    /// same modes and transitions (the gains, weights and options may differ: they are the
    /// configuration's). All or nothing.
    ///
    /// # Errors
    /// [`AmtcError::Config`] (source `snapshot`) naming what does not fit: another set of
    /// transitions, nets of another size, a non-finite value; the box is then unchanged.
    pub fn load_state(&mut self, s: &AdaptationState) -> Result<()> {
        if s.slots.len() != self.slots.len() {
            return Err(misfit(
                "adaptation.slots",
                s.slots.len(),
                &format!(
                    "this flight adapts {} transitions (a state of another flight)",
                    self.slots.len()
                ),
            ));
        }
        if s.active.is_some_and(|k| k >= self.slots.len()) {
            return Err(misfit(
                "adaptation.active",
                s.active.unwrap_or(0),
                "not a transition of this flight",
            ));
        }
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        if !finite(s.x_prev.as_slice()) {
            return Err(misfit("adaptation.x_prev", "non-finite", "must be finite"));
        }
        if s.integrator.is_some() != self.integrator.is_some() {
            return Err(misfit(
                "adaptation.integrator",
                s.integrator.is_some(),
                "integral action differs from this flight's",
            ));
        }
        // Check every slot on a copy first: all or nothing.
        let mut slots = self.slots.clone();
        for (k, (slot, st)) in slots.iter_mut().zip(&s.slots).enumerate() {
            let at = |what: &str| format!("adaptation.slots[{k}].{what}");
            if st.label != slot.label {
                return Err(misfit(
                    at("label"),
                    &st.label,
                    &format!("expected {}", slot.label),
                ));
            }
            if !finite(st.residual.as_slice()) {
                return Err(misfit(at("residual"), "non-finite", "must be finite"));
            }
            if !finite(st.disturbance.as_slice()) {
                return Err(misfit(at("disturbance"), "non-finite", "must be finite"));
            }
            slot.acm.load_rls_state(&st.acm, &at("acm"))?;
            slot.apm.load_state(&st.apm, &at("apm"))?;
            slot.ca.load_state(&st.adaptation);
            slot.residual = st.residual;
            slot.disturbance = st.disturbance;
            slot.ca.set_disturbance(&st.disturbance);
        }
        self.slots = slots;
        self.x_prev = s.x_prev;
        self.has_prev = s.has_prev;
        self.active = s.active;
        self.control_on = s.control_on;
        self.plant_on = s.plant_on;
        self.switches = s.pending_switches.clone();
        self.next_switch = 0;
        self.seq = s.seq;
        self.counts = s.counts;
        self.integrator.clone_from(&s.integrator);
        self.residual_max = s.residual_max;
        self.residual_sq = s.residual_sq;
        self.residual_steps = s.residual_steps;
        Ok(())
    }

    /// What changes when the state does in a way worth persisting (models updated, a
    /// freeze, a switch, a transition entered or left).
    pub(crate) fn revision(&self) -> (u64, u64, u64, bool, bool, Option<usize>, usize) {
        (
            self.counts.acm_updates,
            self.counts.apm_updates,
            self.counts.frozen_events,
            self.control_on,
            self.plant_on,
            self.active,
            self.switches.len() - self.next_switch,
        )
    }

    /// The transition active at the last firing, if any.
    pub fn active_transition(&self) -> Option<&str> {
        self.active.map(|k| self.slots[k].label.as_str())
    }
}
