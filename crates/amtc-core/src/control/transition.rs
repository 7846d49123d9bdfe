//! Mode transition control, SPEC §6: the active control model (ACM) of a transition, its
//! offline training, the mode transition controller that blends two local controllers by
//! the ACM's gain, and the classical gain-scheduled LQR it is compared with.
//!
//! - [`ActiveControlModel`]: an [`Fnn`] from the membership vector `z = T(x, x[ψ])` to
//!   `(g₁, g₂)`; at run time `α = g₂` is forced onto the simplex, `u = (1 − α) u_i + α u_j`
//!   (SPEC §6: g₂ = α weighs mode j). FNN input: only the rows of `z` where `Σ_i` or `Σ_j`
//!   is nonzero carry information about the transition (μ_i and μ_j do not depend on the
//!   others), each as `s_r (z_r − c_r)` with `s_r = max(σ_i,r, σ_j,r)` and `c_r` the midpoint
//!   of the two centres: O(1) on the transition, so the net is small (one input when Σ is
//!   set on the forward speed only) and its regressors are well conditioned.
//! - Normalization: `α = clamp((1 + g₂ − g₁)/2, 0, 1)`, the Euclidean projection of `(g₁, g₂)`
//!   onto the simplex `{g₁ + g₂ = 1, g ≥ 0}`; it equals `g₂` when the net keeps `g₁ + g₂ = 1`
//!   (its training targets always sum to 1) and, unlike `g₂/(g₁ + g₂)`, has no pole where
//!   the sum crosses 0. A non-finite net output (or input) falls back to the membership ratio
//!   `μ_j/(μ_i + μ_j)`, and to 0.5 if that is not finite either ([`AlphaSource`]).
//! - Training (SPEC §6 with §9's corrected targets `[μ_i/(μ_i+μ_j), μ_j/(μ_i+μ_j)]`): points
//!   `z(t) = m_i + t (m_j − m_i)`, t uniform on `[−ext, 1 + ext]`; the ratio in the log domain,
//!   `μ_j/(μ_i+μ_j) = 1/(1 + exp(e_j − e_i))` (e the exponents), so it is defined far from
//!   both centres; premises by [`Fnn::from_data`] (clustering along the trajectory);
//!   consequents by RLS from zero with `λ = 1`, `P₀ = p0·I` ([`FnnRls`]) — one pass equals the
//!   ridge least-squares fit with ridge `1/p0`; the trained covariance is kept for the on-line
//!   adaptation of SPEC §7 step 7 ([`ActiveControlModel::rls_update`]).
//! - [`ModeTransitionController`]: [`ModeTransitionManager`] + local controllers + one ACM per
//!   configured pair; fallback for an unconfigured pair: the higher-μ local controller.
//!   At the edge of a region `μ ≥ 0.5` the manager switches between a local law and the
//!   blend, whose α there is the ratio `μ_j/(μ_i+μ_j)` ≠ 0 (1/9 for equal σ = √ln2/(gap/3)),
//!   so `u` steps by that fraction of `u_j − u_i`: a property of SPEC §6's manager and
//!   targets, not of the net (tested).
//! - [`GainScheduledController`]: `K`, `u_trim`, `x_trim` linearly interpolated in the
//!   heading-frame forward speed between neighbouring designs.
//!
//! Mode codes (logs, plots): mode `l` → `l`; transition `(i, j)`, `i < j` → `n + p(i, j)`
//! with `p` the lexicographic index over `i < j` ([`pair_index`]), labels from [`code_labels`].

use super::acm::*;
use crate::control::{
    membership_vector, tracking_error, Active, ControlStatus, Integrator, LocalController,
    ModeMembership, ModeTransitionManager, VecXi,
};
use crate::error::{AmtcError, Result};
use crate::state::{all_finite, Input, State};
use serde::{Deserialize, Serialize};

// ---------------------------------------------------------------------------------------
// Mode transition controller
// ---------------------------------------------------------------------------------------

/// What one [`ModeTransitionController::compute`] did (most severe first).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[must_use]
pub enum MtcStatus {
    /// `u` is the local controller (in a mode) or the ACM blend (in a transition).
    Ok,
    /// Transition whose ACM output was not finite: blended with the membership ratio (or 0.5).
    AlphaFallback,
    /// Transition with no ACM configured: `u` is the higher-μ local controller.
    Unconfigured,
    /// State, set point or result not finite: `u` is the `u_trim` of the last active mode
    /// (in a transition: its higher-μ mode); the selection is kept.
    NonFinite,
}

/// Output of one [`ModeTransitionController::compute`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MtcOutput {
    /// The manager's selection.
    pub active: Active,
    /// Mode code (module docs): `l`, or `n_modes + pair_index(i, j)`.
    pub code: usize,
    /// Blending gain of mode j in a transition; NaN in a mode (and on a non-finite step).
    /// In an unconfigured transition it is 0 or 1: the weight the fallback gives mode j.
    pub alpha: f64,
    /// What was done.
    pub status: MtcStatus,
}

/// Step counters of a [`ModeTransitionController`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct MtcCounters {
    /// Calls of `compute`.
    pub steps: u64,
    /// Steps in a transition with an ACM.
    pub blended_steps: u64,
    /// Steps in a transition without ACM (fallback controller).
    pub unconfigured_steps: u64,
    /// Blended steps whose α came from the fallback ratio.
    pub alpha_fallback_steps: u64,
    /// Steps with a non-finite state, set point or result.
    pub non_finite_steps: u64,
}

/// The adaptive mode transition controller of SPEC §6 (its ACMs are adapted from outside
/// through [`ModeTransitionController::acm_mut`]).
#[derive(Debug, Clone)]
pub struct ModeTransitionController {
    pub(super) controllers: Vec<LocalController>,
    pub(super) manager: ModeTransitionManager,
    /// One slot per pair, in [`pair_index`] order.
    pub(super) acms: Vec<Option<ActiveControlModel>>,
    pub(super) last_mode: usize,
    pub(super) last_code: usize,
    pub(super) counters: MtcCounters,
    /// Integral action, one ξ shared by every mode and blend (None: off).
    pub(super) integrator: Option<Integrator>,
    /// The adaptation's bounded residual per pair (SPEC §7 step 8), added to the blend.
    pub(super) residual: Vec<Input>,
    /// Pair of the last step's transition (a new passage starts with a zero residual).
    pub(super) last_pair: Option<usize>,
}

/// `u = K e + u_trim`, or `K e + K_I ξ + u_trim` when `xi` is given.
#[inline]
pub(super) fn local_u(
    c: &LocalController,
    e: &State,
    xi: Option<&VecXi>,
    u: &mut Input,
) -> ControlStatus {
    match xi {
        None => c.compute_from_error(e, u),
        Some(xi) => c.compute_with_integral(e, xi, u),
    }
}

impl ModeTransitionController {
    /// Build from (controller, membership) per mode (the controller's name is the mode name)
    /// and the ACMs, each with the names of its two modes `(i, j)`: the ACM must have been
    /// trained with `mode_i` = the membership of the first name, `mode_j` of the second, and
    /// the first must come first in the mode list (α weighs the later mode).
    ///
    /// # Errors
    /// [`AmtcError::Config`]: no modes, a bad controller, overlapping or duplicate modes (from
    /// [`ModeTransitionManager::new`]); an ACM for unknown names, in the wrong order, twice, or
    /// trained for other memberships; an invalid ACM.
    pub fn new(
        modes: Vec<(LocalController, ModeMembership)>,
        acms: Vec<(String, String, ActiveControlModel)>,
    ) -> Result<Self> {
        for (c, _) in &modes {
            c.validate()?;
        }
        let named: Vec<(&str, ModeMembership)> = modes
            .iter()
            .map(|(c, m)| (c.name.as_str(), m.clone()))
            .collect();
        let pairs: Vec<(&str, &str)> = acms
            .iter()
            .map(|(a, b, _)| (a.as_str(), b.as_str()))
            .collect();
        let manager = ModeTransitionManager::new(&named, &pairs)?;
        let n = modes.len();
        let mut slots: Vec<Option<ActiveControlModel>> = vec![None; n_pairs(n)];
        for (t, (a, b, acm)) in acms.into_iter().enumerate() {
            let field = format!("transitions[{t}]");
            let find = |s: &str| manager.names().iter().position(|m| m == s);
            let (i, j) = match (find(&a), find(&b)) {
                (Some(i), Some(j)) => (i, j),
                _ => {
                    return Err(AmtcError::config(
                        "modes",
                        field,
                        format!("{a}~{b}"),
                        "unknown mode name",
                    ))
                }
            };
            let Some(p) = pair_index(n, i, j) else {
                return Err(AmtcError::config(
                    "modes",
                    field,
                    format!("{a}~{b}"),
                    "list a transition in mode order (i before j; α weighs j): train the ACM with the modes swapped",
                ));
            };
            acm.validate()?;
            if acm.mode_i != modes[i].1 || acm.mode_j != modes[j].1 {
                return Err(AmtcError::config(
                    "modes",
                    field,
                    format!("{a}~{b}"),
                    "the ACM was trained for other mode memberships",
                ));
            }
            if slots[p].is_some() {
                return Err(AmtcError::config(
                    "modes",
                    field,
                    format!("{a}~{b}"),
                    "duplicate transition",
                ));
            }
            slots[p] = Some(acm);
        }
        let (controllers, _): (Vec<_>, Vec<_>) = modes.into_iter().unzip();
        let n_pairs_total = n_pairs(controllers.len());
        Ok(ModeTransitionController {
            controllers,
            manager,
            acms: slots,
            last_mode: 0,
            last_code: 0,
            counters: MtcCounters::default(),
            integrator: None,
            residual: vec![Input::zeros(); n_pairs_total],
            last_pair: None,
        })
    }

    /// Set the residual added to the blend of transition (i, j) (from the adaptation's ACM
    /// update). Non-finite residuals are ignored. The residual is weighted by the ACM's
    /// edge weight, so it is zero at the transition's edges.
    pub fn set_residual(&mut self, i: usize, j: usize, r: &Input) {
        if let Some(slot) =
            pair_index(self.controllers.len(), i, j).and_then(|p| self.residual.get_mut(p))
        {
            if all_finite(r) {
                *slot = *r;
            }
        }
    }

    /// The residual of transition (i, j).
    pub fn residual(&self, i: usize, j: usize) -> Option<&Input> {
        pair_index(self.controllers.len(), i, j).and_then(|p| self.residual.get(p))
    }

    /// Switch integral action on (ξ = 0), shared by every mode and blend.
    pub fn set_integrator(&mut self, integrator: Integrator) {
        self.integrator = Some(integrator);
    }

    /// The integrator, when integral action is on.
    pub fn integrator(&self) -> Option<&Integrator> {
        self.integrator.as_ref()
    }

    /// Train an ACM for each listed transition (names in either order; trained as (i, j) in
    /// mode order) with `cfg`, then [`ModeTransitionController::new`].
    ///
    /// # Errors
    /// As [`ActiveControlModel::train_with`] and [`ModeTransitionController::new`].
    pub fn train<S: AsRef<str>>(
        modes: Vec<(LocalController, ModeMembership)>,
        transitions: &[(S, S)],
        cfg: &AcmTrainConfig,
    ) -> Result<Self> {
        let mut acms = Vec::with_capacity(transitions.len());
        for (t, (a, b)) in transitions.iter().enumerate() {
            let find = |s: &str| modes.iter().position(|(c, _)| c.name == s);
            let (ia, ib) = match (find(a.as_ref()), find(b.as_ref())) {
                (Some(ia), Some(ib)) if ia != ib => (ia, ib),
                _ => {
                    return Err(AmtcError::config(
                        "modes",
                        format!("transitions[{t}]"),
                        format!("{}~{}", a.as_ref(), b.as_ref()),
                        "unknown mode name or a mode with itself",
                    ))
                }
            };
            let (i, j) = (ia.min(ib), ia.max(ib));
            let acm = ActiveControlModel::train_with(&modes[i].1, &modes[j].1, cfg)?;
            acms.push((modes[i].0.name.clone(), modes[j].0.name.clone(), acm));
        }
        Self::new(modes, acms)
    }

    /// Compute `u` for state `x` and set point `x_d` (NED): select with the manager, then the
    /// local controller (mode), the ACM blend `(1 − α) u_i + α u_j` of both local controllers
    /// on the same tracking error (configured transition), or the higher-μ local controller
    /// (unconfigured). Allocation-free; never panics.
    pub fn compute(&mut self, x: &State, x_d: &State, u: &mut Input) -> MtcOutput {
        self.counters.steps += 1;
        if !(all_finite(x) && all_finite(x_d)) {
            return self.non_finite(u);
        }
        let active = self.manager.update(x);
        let n = self.controllers.len();
        let code = active_code(n, &active);
        let e = tracking_error(x, x_d);
        let xi_now = self.integrator.as_ref().map(|i| *i.xi());
        let xi = xi_now.as_ref();
        let (alpha, status, mode) = match active {
            Active::Mode(l) => {
                let Some(c) = self.controllers.get(l) else {
                    return self.non_finite(u);
                };
                (
                    f64::NAN,
                    map_status(local_u(c, &e, xi, u), MtcStatus::Ok),
                    l,
                )
            }
            Active::Transition { i, j, dominant, .. } => {
                let acm = pair_index(n, i, j)
                    .and_then(|p| self.acms.get(p))
                    .and_then(|a| a.as_ref());
                let (Some(ci), Some(cj)) = (self.controllers.get(i), self.controllers.get(j))
                else {
                    return self.non_finite(u);
                };
                match acm {
                    Some(acm) => {
                        self.counters.blended_steps += 1;
                        let (alpha, src) = acm.alpha_of_vector(&membership_vector(x));
                        let mu = self.manager.mu();
                        let alpha = acm.shape_alpha(
                            alpha,
                            mu.get(i).copied().unwrap_or(f64::NAN),
                            mu.get(j).copied().unwrap_or(f64::NAN),
                        );
                        let ok = if src == AlphaSource::Fnn {
                            MtcStatus::Ok
                        } else {
                            self.counters.alpha_fallback_steps += 1;
                            MtcStatus::AlphaFallback
                        };
                        let (mut ui, mut uj) = (Input::zeros(), Input::zeros());
                        let si = local_u(ci, &e, xi, &mut ui);
                        let sj = local_u(cj, &e, xi, &mut uj);
                        *u = ui * (1.0 - alpha) + uj * alpha;
                        let p = pair_index(n, i, j);
                        if p != self.last_pair {
                            if let Some(r) = p.and_then(|p| self.residual.get_mut(p)) {
                                *r = Input::zeros();
                            }
                        }
                        if let Some(r) = p.and_then(|p| self.residual.get(p)) {
                            if r.iter().any(|v| *v != 0.0) {
                                let w = acm.edge_weight(
                                    mu.get(i).copied().unwrap_or(f64::NAN),
                                    mu.get(j).copied().unwrap_or(f64::NAN),
                                );
                                *u += r * w;
                            }
                        }
                        let st = if si == ControlStatus::Ok
                            && sj == ControlStatus::Ok
                            && all_finite(u)
                        {
                            ok
                        } else {
                            MtcStatus::NonFinite
                        };
                        (alpha, st, dominant)
                    }
                    None => {
                        self.counters.unconfigured_steps += 1;
                        let c = if dominant == j { cj } else { ci };
                        let alpha = if dominant == j { 1.0 } else { 0.0 };
                        (
                            alpha,
                            map_status(local_u(c, &e, xi, u), MtcStatus::Unconfigured),
                            dominant,
                        )
                    }
                }
            }
        };
        self.last_mode = mode;
        self.last_code = code;
        self.last_pair = match active {
            Active::Transition { i, j, .. } => pair_index(n, i, j),
            Active::Mode(_) => None,
        };
        if status == MtcStatus::NonFinite {
            return self.non_finite(u);
        }
        if let Some(int) = self.integrator.as_mut() {
            int.update(&e, u);
        }
        MtcOutput {
            active,
            code,
            alpha,
            status,
        }
    }

    pub(super) fn non_finite(&mut self, u: &mut Input) -> MtcOutput {
        self.counters.non_finite_steps += 1;
        if let Some(c) = self.controllers.get(self.last_mode) {
            *u = c.u_trim;
        }
        MtcOutput {
            active: self.manager.active(),
            code: self.last_code,
            alpha: f64::NAN,
            status: MtcStatus::NonFinite,
        }
    }

    /// Number of modes.
    pub fn n_modes(&self) -> usize {
        self.controllers.len()
    }
    /// The local controllers, in mode order.
    pub fn controllers(&self) -> &[LocalController] {
        &self.controllers
    }
    /// The mode transition manager (μ, names, unconfigured-entry count).
    pub fn manager(&self) -> &ModeTransitionManager {
        &self.manager
    }
    /// The ACM of transition (i, j), `i < j`, if configured.
    pub fn acm(&self, i: usize, j: usize) -> Option<&ActiveControlModel> {
        pair_index(self.n_modes(), i, j)
            .and_then(|p| self.acms.get(p))
            .and_then(|a| a.as_ref())
    }
    /// The ACM of transition (i, j), `i < j`, for on-line adaptation.
    pub fn acm_mut(&mut self, i: usize, j: usize) -> Option<&mut ActiveControlModel> {
        let n = self.n_modes();
        pair_index(n, i, j)
            .and_then(move |p| self.acms.get_mut(p))
            .and_then(|a| a.as_mut())
    }
    /// Step counters.
    pub fn counters(&self) -> MtcCounters {
        self.counters
    }
    /// Labels of the codes this controller emits ([`code_labels`] of the mode names).
    pub fn code_labels(&self) -> Vec<String> {
        code_labels(self.manager.names())
    }
}

#[inline]
pub(super) fn map_status(s: ControlStatus, ok: MtcStatus) -> MtcStatus {
    match s {
        ControlStatus::Ok => ok,
        ControlStatus::NonFinite => MtcStatus::NonFinite,
    }
}

// ---------------------------------------------------------------------------------------
// Mutable state, for snapshots (see `control/controller.rs`): what changes while flying,
// none of the design (gains, trims, memberships, ACM premises).

/// The mutable state of a [`ModeTransitionController`]: the manager's, the last mode and
/// code, the counters, and each ACM's consequents (the only part of an ACM that an ACM
/// update changes while flying; the controller runs no RLS step of its own).
#[derive(Debug, Clone, PartialEq)]
pub struct MtcState {
    pub(super) manager: crate::control::ManagerState,
    /// One slot per pair ([`pair_index`] order): the ACM's consequents, column-major.
    pub(super) consequents: Vec<Option<Vec<f64>>>,
    pub(super) last_mode: usize,
    pub(super) last_code: usize,
    pub(super) counters: MtcCounters,
}

impl ModeTransitionController {
    /// Its mutable state (see [`MtcState`]).
    pub fn state(&self) -> MtcState {
        MtcState {
            manager: self.manager.state(),
            consequents: self
                .acms
                .iter()
                .map(|a| a.as_ref().map(|a| a.consequents().to_vec()))
                .collect(),
            last_mode: self.last_mode,
            last_code: self.last_code,
            counters: self.counters,
        }
    }

    /// Put back a state from [`Self::state`] of a controller with the same modes and
    /// transitions (its gains may differ: they are not part of the state).
    ///
    /// # Errors
    /// [`AmtcError::Config`] when the state does not fit this controller (other modes,
    /// other transitions with an ACM, other consequent shapes); the controller unchanged.
    pub fn set_state(&mut self, s: &MtcState) -> Result<()> {
        let n = self.n_modes();
        let fits = s.consequents.len() == self.acms.len()
            && s.consequents
                .iter()
                .zip(&self.acms)
                .all(|(t, a)| match (t, a) {
                    (Some(t), Some(a)) => {
                        t.len() == a.consequents().len() && t.iter().all(|v| v.is_finite())
                    }
                    (None, None) => true,
                    _ => false,
                })
            && s.last_mode < n
            && s.last_code < n + n_pairs(n);
        if !fits {
            return Err(AmtcError::config(
                "snapshot",
                "controller",
                "amtc",
                "state of a mode transition controller with other modes or transitions",
            ));
        }
        // Checked above: from here on nothing can fail half-way.
        let mut manager = self.manager.clone();
        manager.set_state(&s.manager)?;
        for (t, a) in s.consequents.iter().zip(self.acms.iter_mut()) {
            if let (Some(t), Some(a)) = (t, a) {
                a.set_consequents(t)?;
            }
        }
        self.manager = manager;
        self.last_mode = s.last_mode;
        self.last_code = s.last_code;
        self.counters = s.counters;
        Ok(())
    }
}

#[cfg(test)]
#[path = "transition_tests.rs"]
mod tests;
