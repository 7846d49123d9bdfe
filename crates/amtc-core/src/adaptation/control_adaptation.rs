//! Control adaptation, SPEC §7 steps 1–7 with the §9 corrections (one per transition):
//! the finite-horizon LQ optimum on the APM's linearization ([`LqSweep13x5`], the corrected
//! `g(i+1) + S(i+1) Δf*`, `d = u_j − u_i`), the ACM's on-line update toward it, the bounded
//! residual, guards that latch a freeze ([`FreezeReason`]) and the two run-time switches.
//!
//! `step` and `update` allocate nothing and never panic; sizes are fixed at construction.

use super::apm::*;
use crate::control::ActiveControlModel;
use crate::control::{membership_vector, tracking_error};
use crate::error::{AmtcError, Result};
use crate::learning::lq::{LqStatus, LqSweep13x5};
use crate::learning::rls::RlsStatus;
use crate::state::{all_finite, Input, MatA, MatB, State, NU, NX};
use nalgebra::SMatrix;
use serde::{Deserialize, Serialize};

// ---------------------------------------------------------------------------------------
// Control adaptation
// ---------------------------------------------------------------------------------------

/// Inner product of the blending-gain formula (SPEC §7 step 6).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum AlphaInnerProduct {
    /// `α = d·(u* − u_i) / d·d`.
    Euclidean,
    /// `α = dᵀR(u* − u_i) / dᵀR d` with the sweep's R: the closest blend in the metric the
    /// LQ cost charges for actuator deviations (the actuators' scales differ).
    RWeighted,
}

/// Bounds whose violation freezes the adaptation of a transition.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AdaptGuards {
    /// Largest running relative prediction error of the APM ([`ActivePlantModel::prediction_error`]).
    pub max_prediction_error: f64,
    /// The error guard acts once the APM has seen this many samples.
    pub min_prediction_samples: u64,
    /// Largest |element| of `Φ − I`.
    pub max_phi_dev: f64,
    /// Largest |element| of Γ.
    pub max_gamma: f64,
    /// Actuator range `max − min` (> 0): `|u*(k) − u_i(k)|` may not exceed it, element-wise.
    pub u_range: Input,
}

impl AdaptGuards {
    /// Defaults for a vehicle with actuator range `u_range`: prediction error 0.5 after 25
    /// samples, `|Φ − I| ≤ 100`, `|Γ| ≤ 1e4` (SPEC units, per control step; orders of
    /// magnitude above the RMax's, so they catch a diverged model, not a nonlinearity).
    pub fn new(u_range: Input) -> Self {
        AdaptGuards {
            max_prediction_error: 0.5,
            min_prediction_samples: 25,
            max_phi_dev: 100.0,
            max_gamma: 1e4,
            u_range,
        }
    }
}

/// Options of a [`ControlAdaptation`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AdaptConfig {
    /// Horizon N of the LQ problem (≥ 1; N ≥ 2 for the optimum to differ from u*, SPEC §7).
    pub horizon: usize,
    /// State weight Q (13×13, symmetric ≥ 0) of the transition's LQ problem.
    pub q: MatA,
    /// Input weight R (5×5, symmetric > 0).
    pub r: SMatrix<f64, NU, NU>,
    /// Inner product of the α formula.
    pub inner_product: AlphaInnerProduct,
    /// `d·d` (in the chosen inner product) at or below this skips the update.
    pub min_dd: f64,
    /// Freeze guards.
    pub guards: AdaptGuards,
    /// Terminal cost (SPEC §7 step 5): the Riccati matrices `(S_i, S_j)` of the two local
    /// designs (`dlqr`); the sweep starts from `S(k+N) = (1 − α) S_i + α S_j` (α the ACM's
    /// at x(k)) and `g(k+N) = −S(k+N) Δx_d(k+N)`. None: the paper's `S(k+N) = 0`.
    #[serde(default)]
    pub terminal: Option<(MatA, MatA)>,
}

impl AdaptConfig {
    /// Horizon 20, the given weights, Euclidean α, `min_dd = 1e-12`, [`AdaptGuards::new`].
    pub fn new(q: MatA, r: SMatrix<f64, NU, NU>, u_range: Input) -> Self {
        AdaptConfig {
            horizon: 20,
            q,
            r,
            inner_product: AlphaInnerProduct::Euclidean,
            min_dd: 1e-12,
            guards: AdaptGuards::new(u_range),
            terminal: None,
        }
    }

    /// As [`Self::new`] with the weights of the transition's two modes blended equally,
    /// `Q = (Q_i + Q_j)/2`, `R = (R_i + R_j)/2` (the transition sits between the modes).
    pub fn blended(
        q_i: &MatA,
        r_i: &SMatrix<f64, NU, NU>,
        q_j: &MatA,
        r_j: &SMatrix<f64, NU, NU>,
        u_range: Input,
    ) -> Self {
        Self::new((q_i + q_j) * 0.5, (r_i + r_j) * 0.5, u_range)
    }

    #[allow(clippy::neg_cmp_op_on_partial_ord)] // `!(a <= b)` is the NaN-safe form
    pub(super) fn validate(&self) -> Result<()> {
        let src = "adaptation";
        if !(self.horizon >= 1 && self.horizon <= 10_000) {
            return Err(AmtcError::config(
                src,
                "horizon",
                self.horizon,
                "must be in 1..=10000",
            ));
        }
        let sym = |m: &[f64], n: usize| -> bool {
            (0..n).all(|i| {
                (0..n).all(|j| {
                    (m[i * n + j] - m[j * n + i]).abs() <= 1e-12 * (1.0 + m[i * n + j].abs())
                })
            })
        };
        if !(self.q.iter().all(|v| v.is_finite()) && sym(self.q.as_slice(), NX)) {
            return Err(AmtcError::config(
                src,
                "q",
                "",
                "must be finite and symmetric",
            ));
        }
        // Q ≥ 0: Cholesky of Q + tiny·I (semidefinite allowed)
        let tr = self.q.trace().abs().max(1.0);
        if (self.q + MatA::identity() * (1e-12 * tr))
            .cholesky()
            .is_none()
        {
            return Err(AmtcError::config(
                src,
                "q",
                "",
                "must be positive semidefinite",
            ));
        }
        if !(self.r.iter().all(|v| v.is_finite())
            && sym(self.r.as_slice(), NU)
            && self.r.cholesky().is_some())
        {
            return Err(AmtcError::config(
                src,
                "r",
                "",
                "must be finite, symmetric, positive definite",
            ));
        }
        if !(self.min_dd >= 0.0 && self.min_dd.is_finite()) {
            return Err(AmtcError::config(
                src,
                "min_dd",
                self.min_dd,
                "must be finite and >= 0",
            ));
        }
        let g = &self.guards;
        if !(g.max_prediction_error > 0.0) {
            return Err(AmtcError::config(
                src,
                "guards.max_prediction_error",
                g.max_prediction_error,
                "must be > 0",
            ));
        }
        if !(g.max_phi_dev > 0.0 && g.max_phi_dev.is_finite()) {
            return Err(AmtcError::config(
                src,
                "guards.max_phi_dev",
                g.max_phi_dev,
                "must be finite and > 0",
            ));
        }
        if !(g.max_gamma > 0.0 && g.max_gamma.is_finite()) {
            return Err(AmtcError::config(
                src,
                "guards.max_gamma",
                g.max_gamma,
                "must be finite and > 0",
            ));
        }
        if !g.u_range.iter().all(|v| *v > 0.0 && v.is_finite()) {
            return Err(AmtcError::config(
                src,
                "guards.u_range",
                "",
                "must be finite and > 0",
            ));
        }
        Ok(())
    }
}

/// Why the adaptation of a transition froze (latched until [`ControlAdaptation::unfreeze`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum FreezeReason {
    /// x(k), u(k−1), u_i, u_j or a preview element was not finite.
    NonFiniteInput,
    /// The APM's running prediction error exceeded `max_prediction_error`.
    PredictionError,
    /// Φ, Γ or f* was not finite.
    NonFiniteModel,
    /// |Φ − I| or |Γ| exceeded its bound.
    ModelOutOfBounds,
    /// The LQ sweep failed (see [`ControlAdaptation::last_sweep_error`]).
    SweepFailed,
    /// u*(k) was not finite or `|u*(k) − u_i(k)|` exceeded the actuator range.
    InputOutOfBounds,
    /// α was not finite.
    NonFiniteAlpha,
}

/// Why a step did nothing without freezing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum SkipReason {
    /// `d·d ≈ 0`: the two local controllers agree, α is undetermined (SPEC §7 step 6).
    Degenerate,
    /// The preview holds fewer than N set points.
    PreviewTooShort,
}

/// What one [`ControlAdaptation::step`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[must_use]
pub enum AdaptStatus {
    /// The ACM was RLS-updated toward `[1 − α, α]` ([`ControlAdaptation::last`] holds α).
    Updated(RlsStatus),
    /// α was computed but the ACM's RLS refused the sample (model unchanged).
    AcmRejected(RlsStatus),
    /// Nothing done (not frozen).
    Skipped(SkipReason),
    /// Control adaptation is switched off; the ACM is untouched.
    Disabled,
    /// Frozen (now or earlier): the ACM is untouched and keeps flying.
    Frozen(FreezeReason),
}

/// Quantities of the last step that got past the sweep (for logs and benches).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AdaptRecord {
    /// Optimal first input `u*(k) = u* + u_f(k)`.
    pub u_star_k: Input,
    /// `u_f(k)`.
    pub u_f: Input,
    /// Target blending gain α (NaN until computed).
    pub alpha: f64,
    /// `d·d` in the chosen inner product.
    pub dd: f64,
}

/// Step counters.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct AdaptCounters {
    /// Calls of `step`.
    pub steps: u64,
    /// ACM updates applied.
    pub updates: u64,
    /// Steps skipped (degenerate d, short preview) or refused by the ACM's RLS.
    pub skipped: u64,
    /// Steps while frozen (including the one that froze).
    pub frozen_steps: u64,
    /// Times the adaptation froze.
    pub freezes: u64,
}

/// What [`ControlAdaptation::plant_step`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[must_use]
pub enum PlantUpdate {
    /// Plant adaptation on: the APM's RLS step (running error updated first).
    Updated(RlsStatus),
    /// Plant adaptation off: only the running error was updated (the model is kept).
    Observed,
    /// The sample was not finite: nothing changed.
    Rejected,
}

/// Control adaptation of one transition (i, j), SPEC §7 steps 1–7 (module docs).
/// Workspace (sweep gains, preview offsets) is allocated at construction.
#[derive(Debug, Clone)]
pub struct ControlAdaptation {
    pub(super) config: AdaptConfig,
    pub(super) sweep: LqSweep13x5,
    pub(super) dx_d: Vec<State>,
    pub(super) w: SMatrix<f64, NU, NU>,
    pub(super) control_on: bool,
    pub(super) plant_on: bool,
    pub(super) frozen: Option<FreezeReason>,
    pub(super) last_sweep_error: Option<LqStatus>,
    pub(super) last: AdaptRecord,
    pub(super) counters: AdaptCounters,
    pub(super) phi: MatA,
    pub(super) gamma: MatB,
    pub(super) f_star: State,
    /// Estimated one-step disturbance added to `Δf*` (zero unless the mechanism sets it).
    pub(super) disturbance: State,
}

impl ControlAdaptation {
    /// A control adaptation with both switches on.
    ///
    /// # Errors
    /// [`AmtcError::Config`] (source `adaptation`) naming the bad option.
    pub fn new(config: AdaptConfig) -> Result<Self> {
        config.validate()?;
        let w = match config.inner_product {
            AlphaInnerProduct::Euclidean => SMatrix::identity(),
            AlphaInnerProduct::RWeighted => config.r,
        };
        Ok(ControlAdaptation {
            sweep: LqSweep13x5::new(config.horizon).first_gain_only(),
            dx_d: vec![State::zeros(); config.horizon],
            w,
            config,
            control_on: true,
            plant_on: true,
            frozen: None,
            last_sweep_error: None,
            last: AdaptRecord {
                u_star_k: Input::zeros(),
                u_f: Input::zeros(),
                alpha: f64::NAN,
                dd: f64::NAN,
            },
            counters: AdaptCounters::default(),
            phi: MatA::identity(),
            gamma: MatB::zeros(),
            f_star: State::zeros(),
            disturbance: State::zeros(),
        })
    }

    /// Set the estimated one-step disturbance (heading frame) the LQ problem adds to `Δf*`
    /// (an offset-free prediction: the part of the plant's increment the APM misses).
    pub fn set_disturbance(&mut self, d: &State) {
        self.disturbance = if all_finite(d) { *d } else { State::zeros() };
    }

    /// The options.
    pub fn config(&self) -> &AdaptConfig {
        &self.config
    }
    /// Switch control adaptation (ACM updates) on or off.
    pub fn set_control_adaptation(&mut self, on: bool) {
        self.control_on = on;
    }
    /// Control adaptation switched on?
    pub fn control_adaptation(&self) -> bool {
        self.control_on
    }
    /// Switch plant adaptation (APM RLS updates in [`Self::plant_step`]) on or off.
    pub fn set_plant_adaptation(&mut self, on: bool) {
        self.plant_on = on;
    }
    /// Plant adaptation switched on?
    pub fn plant_adaptation(&self) -> bool {
        self.plant_on
    }
    /// The latched freeze reason, if frozen.
    pub fn frozen(&self) -> Option<FreezeReason> {
        self.frozen
    }
    /// Resume adaptation after a freeze (the cause should be gone; the ACM is as it was).
    pub fn unfreeze(&mut self) {
        self.frozen = None;
        self.last_sweep_error = None;
    }
    /// Unfreeze and zero the counters and the last record; switches and options kept.
    pub fn reset(&mut self) {
        self.unfreeze();
        self.counters = AdaptCounters::default();
        self.last.alpha = f64::NAN;
        self.last.dd = f64::NAN;
        self.last.u_f = Input::zeros();
        self.last.u_star_k = Input::zeros();
    }
    /// The sweep failure that froze the adaptation, if that was the cause.
    pub fn last_sweep_error(&self) -> Option<LqStatus> {
        self.last_sweep_error
    }
    /// Quantities of the last step that reached the sweep.
    pub fn last(&self) -> &AdaptRecord {
        &self.last
    }
    /// Counters.
    pub fn counters(&self) -> AdaptCounters {
        self.counters
    }
    /// `(Φ, Γ, f*)` of the last APM linearization in [`Self::step`] (heading frame of x(k)).
    pub fn last_linearization(&self) -> (&MatA, &MatB, &State) {
        (&self.phi, &self.gamma, &self.f_star)
    }
    /// The sweep (its gains and feed-forwards of the last solve, for logs and benches).
    pub fn sweep(&self) -> &LqSweep13x5 {
        &self.sweep
    }

    pub(super) fn freeze(&mut self, r: FreezeReason) -> AdaptStatus {
        self.frozen = Some(r);
        self.counters.freezes += 1;
        self.counters.frozen_steps += 1;
        AdaptStatus::Frozen(r)
    }

    /// Plant adaptation of the active transition's APM with the last step's sample
    /// `(x(k−1), u(k−1), x(k))`: an RLS step when plant adaptation is on, otherwise only the
    /// running prediction error is updated (the model kept). Independent of a control freeze
    /// (a learning APM is how a prediction-error freeze can be cleared). Allocation-free.
    pub fn plant_step(
        &self,
        apm: &mut ActivePlantModel,
        x_prev: &State,
        u_prev: &Input,
        x_now: &State,
    ) -> PlantUpdate {
        if !(all_finite(x_prev) && all_finite(u_prev) && all_finite(x_now)) {
            return PlantUpdate::Rejected;
        }
        if self.plant_on {
            PlantUpdate::Updated(apm.update(x_prev, u_prev, x_now))
        } else if apm.observe(x_prev, u_prev, x_now) {
            PlantUpdate::Observed
        } else {
            PlantUpdate::Rejected
        }
    }

    /// One control-adaptation step (SPEC §7 steps 1–7) while transition (i, j) is active:
    /// linearize `apm` at `(x*, u*) = (x(k), u(k−1))` (heading frame of x(k)), solve the
    /// LQ problem toward the preview, and RLS-update `acm` toward the closest blend
    /// (see [`Self::step_with_model`]). `x` is the NED state x(k), `u_prev` = u(k−1),
    /// `preview` the NED set points `x_d(k), x_d(k+1), …` (≥ N), `u_i`, `u_j` the two local
    /// controllers' outputs at `(x(k), x_d(k))`. Allocation-free; never panics.
    #[allow(clippy::neg_cmp_op_on_partial_ord)] // `!(a <= b)` is the NaN-safe form
    #[allow(clippy::too_many_arguments)]
    pub fn step(
        &mut self,
        x: &State,
        u_prev: &Input,
        preview: &[State],
        u_i: &Input,
        u_j: &Input,
        acm: &mut ActiveControlModel,
        apm: &ActivePlantModel,
    ) -> AdaptStatus {
        if !self.control_on {
            return AdaptStatus::Disabled;
        }
        if let Some(r) = self.frozen {
            self.counters.steps += 1;
            self.counters.frozen_steps += 1;
            return AdaptStatus::Frozen(r);
        }
        let g = &self.config.guards;
        if apm.prediction_samples() >= g.min_prediction_samples
            && !(apm.prediction_error() <= g.max_prediction_error)
        {
            self.counters.steps += 1;
            return self.freeze(FreezeReason::PredictionError);
        }
        let (mut phi, mut gamma, mut f_star) = (self.phi, self.gamma, self.f_star);
        match apm.linearize(x, u_prev, &mut phi, &mut gamma, &mut f_star) {
            ApmStatus::Ok => {}
            ApmStatus::NonFiniteInput => {
                self.counters.steps += 1;
                return self.freeze(FreezeReason::NonFiniteInput);
            }
            ApmStatus::NonFiniteOutput => {
                self.counters.steps += 1;
                return self.freeze(FreezeReason::NonFiniteModel);
            }
        }
        self.phi = phi;
        self.gamma = gamma;
        self.f_star = f_star;
        self.step_with_model(x, u_prev, preview, u_i, u_j, acm, &phi, &gamma, &f_star)
    }

    /// Steps 3–7 with a given linear model in the heading frame of x(k): `Φ`, `Γ`, `f*`
    /// (`Δf* = f* − x*`, `x* = membership_vector(x)`). [`Self::step`] calls it with the APM's
    /// linearization; tests and benches call it with a known model. `Δx_d(i) = T(x_d(i), ψ(k))
    /// − x*` (ψ wrapped) = `tracking_error(x, x_d(i))`; `u*(k) = u(k−1) + u_f(k)`;
    /// `d = u_j − u_i`; `α = sat(⟨d, u*(k) − u_i⟩ / ⟨d, d⟩)` ([`AlphaInnerProduct`]); the ACM is
    /// updated toward `[1 − α, α]` at x(k). Guards as in the module docs. Allocation-free.
    #[allow(clippy::neg_cmp_op_on_partial_ord)] // `!(a <= b)` is the NaN-safe form
    #[allow(clippy::too_many_arguments)]
    pub fn step_with_model(
        &mut self,
        x: &State,
        u_prev: &Input,
        preview: &[State],
        u_i: &Input,
        u_j: &Input,
        acm: &mut ActiveControlModel,
        phi: &MatA,
        gamma: &MatB,
        f_star: &State,
    ) -> AdaptStatus {
        if !self.control_on {
            return AdaptStatus::Disabled;
        }
        self.counters.steps += 1;
        if let Some(r) = self.frozen {
            self.counters.frozen_steps += 1;
            return AdaptStatus::Frozen(r);
        }
        let n = self.config.horizon;
        if !(all_finite(x) && all_finite(u_prev) && all_finite(u_i) && all_finite(u_j)) {
            return self.freeze(FreezeReason::NonFiniteInput);
        }
        if !(phi.iter().all(|v| v.is_finite())
            && gamma.iter().all(|v| v.is_finite())
            && all_finite(f_star))
        {
            return self.freeze(FreezeReason::NonFiniteModel);
        }
        let g = &self.config.guards;
        let phi_dev = phi
            .iter()
            .enumerate()
            .map(|(idx, v)| {
                if idx % (NX + 1) == 0 {
                    (v - 1.0).abs()
                } else {
                    v.abs()
                }
            })
            .fold(0.0, f64::max);
        let gamma_max = gamma.iter().map(|v| v.abs()).fold(0.0, f64::max);
        if !(phi_dev <= g.max_phi_dev && gamma_max <= g.max_gamma) {
            return self.freeze(FreezeReason::ModelOutOfBounds);
        }
        let Some(pv) = preview.get(..n) else {
            self.counters.skipped += 1;
            return AdaptStatus::Skipped(SkipReason::PreviewTooShort);
        };
        let mut finite = true;
        for (slot, xd) in self.dx_d.iter_mut().zip(pv) {
            *slot = tracking_error(x, xd);
            finite &= all_finite(slot);
        }
        if !finite {
            return self.freeze(FreezeReason::NonFiniteInput);
        }
        let d = u_j - u_i;
        let wd = self.w * d;
        let dd = d.dot(&wd);
        self.last.dd = dd;
        if !(dd > self.config.min_dd) {
            if dd.is_finite() {
                self.counters.skipped += 1;
                return AdaptStatus::Skipped(SkipReason::Degenerate);
            }
            return self.freeze(FreezeReason::NonFiniteInput);
        }
        let z = membership_vector(x);
        let df = f_star - z + self.disturbance;
        let solved = match &self.config.terminal {
            None => self.sweep.solve(
                phi,
                gamma,
                &df,
                &self.config.q,
                &self.config.r,
                &self.dx_d,
                n,
            ),
            Some((s_i, s_j)) => {
                let a = acm.alpha(x);
                let s_n = s_i * (1.0 - a) + s_j * a;
                let g_n = match preview.get(n) {
                    Some(xd) => -(s_n * tracking_error(x, xd)),
                    None => State::zeros(),
                };
                self.sweep.solve_terminal(
                    phi,
                    gamma,
                    &df,
                    &self.config.q,
                    &self.config.r,
                    &self.dx_d,
                    n,
                    &s_n,
                    &g_n,
                )
            }
        };
        let uf = match solved {
            Ok(uf) => uf,
            Err(e) => {
                self.last_sweep_error = Some(e);
                return self.freeze(FreezeReason::SweepFailed);
            }
        };
        let u_star_k = u_prev + uf;
        self.last.u_f = uf;
        self.last.u_star_k = u_star_k;
        self.last.alpha = f64::NAN;
        let rng = &self.config.guards.u_range;
        let within = (0..NU).all(|c| {
            let dev = u_star_k[c] - u_i[c];
            dev >= -rng[c] && dev <= rng[c]
        });
        if !within {
            return self.freeze(FreezeReason::InputOutOfBounds);
        }
        let alpha_raw = wd.dot(&(u_star_k - u_i)) / dd;
        if !alpha_raw.is_finite() {
            return self.freeze(FreezeReason::NonFiniteAlpha);
        }
        let alpha = alpha_raw.clamp(0.0, 1.0);
        self.last.alpha = alpha;
        let st = acm.rls_update(x, alpha);
        if st.applied() {
            self.counters.updates += 1;
            AdaptStatus::Updated(st)
        } else {
            self.counters.skipped += 1;
            AdaptStatus::AcmRejected(st)
        }
    }
}
