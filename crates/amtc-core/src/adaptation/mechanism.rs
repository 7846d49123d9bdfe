//! AdaptationMechanism (SPEC §1, §7): the active plant models, the finite-horizon LQ
//! problem and the RLS training of APM and ACM, as a runtime component of the flight graph.

use std::any::Any;

use nalgebra::SMatrix;
use serde::{Deserialize, Serialize};

use super::*;
use crate::control::{ActiveControlModel, LocalController};
use crate::error::{AmtcError, Result};
use crate::flight::*;
use crate::runtime::{
    Component, ComponentStatus, EventKind, InitContext, Inputs, Outputs, PortSpec, StepContext,
};
use crate::state::{Input, State, NU, NX};

/// Size of the adaptation's `status` port: `[apm_error, control_on, plant_on, frozen,
/// acm_updates, apm_updates, frozen_events, alpha_target]` — `apm_error` the active
/// transition's running relative one-step prediction error
/// ([`ActivePlantModel::prediction_error`]) and `alpha_target` the last α of SPEC §7
/// step 6, both NaN outside a transition with adaptation; `frozen` 1 while that
/// transition's adaptation is frozen.
pub const ADAPT_STATUS_SIZE: usize = 8;

/// A switch of control and/or plant adaptation at a time (scenario event or bus command).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AdaptationSwitch {
    /// Simulated time, s.
    pub at_s: f64,
    /// New state of control adaptation (None: unchanged).
    #[serde(default)]
    pub control: Option<bool>,
    /// New state of plant adaptation (None: unchanged).
    #[serde(default)]
    pub plant: Option<bool>,
}

pub(crate) fn default_true() -> bool {
    true
}
pub(crate) fn default_horizon() -> usize {
    DEFAULT_HORIZON
}

/// Adaptation options of a flight (scenario key `adaptation:`).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AdaptationConfig {
    /// Control adaptation (ACM updates) on at the start.
    #[serde(default = "default_true")]
    pub control: bool,
    /// Plant adaptation (APM updates) on at the start.
    #[serde(default = "default_true")]
    pub plant: bool,
    /// Horizon N of the LQ problem and of the mid level's preview.
    #[serde(default = "default_horizon")]
    pub horizon: usize,
    /// Override of the freeze bound on the APM's running prediction error (default
    /// [`AdaptGuards::new`]'s 0.5).
    #[serde(default)]
    pub max_prediction_error: Option<f64>,
    /// Switches at run time.
    #[serde(default)]
    pub switches: Vec<AdaptationSwitch>,
    /// Terminal cost of the LQ problem from the modes' Riccati matrices (`ModeDesign.s`;
    /// SPEC §7 step 5). False: the paper's `S(k+N) = 0`.
    #[serde(default)]
    pub terminal_cost: bool,
    /// Bound ρ of the residual `r = sat(u*(k) − u_blend, ±ρ·range)` added to the blend
    /// (SPEC §7 step 8); 0: the paper's pure blend.
    #[serde(default)]
    pub residual_rho: f64,
    /// Per-step weight β of the residual's low-pass `r ← r + β (r_target − r)` (0, 1].
    #[serde(default = "default_residual_beta")]
    pub residual_beta: f64,
    /// Per-step weight of the disturbance estimate's low-pass (the APM's one-step
    /// prediction error, added to `Δf*`); 0: no estimate.
    #[serde(default)]
    pub disturbance_beta: f64,
}

pub(crate) fn default_residual_beta() -> f64 {
    0.1
}

impl Default for AdaptationConfig {
    fn default() -> Self {
        AdaptationConfig {
            control: true,
            plant: true,
            horizon: DEFAULT_HORIZON,
            max_prediction_error: None,
            switches: Vec::new(),
            terminal_cost: false,
            residual_rho: 0.0,
            residual_beta: default_residual_beta(),
            disturbance_beta: 0.0,
        }
    }
}

/// One adapted transition: its models and its control adaptation.
#[derive(Clone)]
pub(crate) struct AdaptSlot {
    pub(crate) i: usize,
    pub(crate) j: usize,
    pub(crate) pair: usize,
    pub(crate) label: String,
    pub(crate) acm: ActiveControlModel,
    pub(crate) apm: ActivePlantModel,
    pub(crate) ca: ControlAdaptation,
    /// The low-passed residual sent with the ACM updates.
    pub(crate) residual: Input,
    /// The low-passed one-step prediction error of the APM (heading frame).
    pub(crate) disturbance: State,
}

/// Counters of the adaptation box.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct AdaptationCounts {
    /// ACM updates sent.
    pub acm_updates: u64,
    /// APM RLS updates applied.
    pub apm_updates: u64,
    /// Freezes (each logged with its reason).
    pub frozen_events: u64,
}

/// The adaptation mechanism box (SPEC §1, §7). Inputs: `state` (13, x(k)), `applied_u`
/// (5, the vehicle's applied actuators over the last step = u(k−1)), `preview`
/// (`(N+1)·13`, the mid level's), `mode` (`[code, alpha]`, the controller's). Outputs:
/// `acm_update` ([`AcmUpdateMsg`]) and `status` ([`ADAPT_STATUS_SIZE`]).
///
/// While a transition with an ACM and an APM is active it runs, each firing: plant
/// adaptation on the sample `(x(k−1), u(k−1), x(k))` ([`ControlAdaptation::plant_step`]),
/// then control adaptation ([`ControlAdaptation::step`]) on its own copies of the two
/// local controllers, the ACM and the APM, and sends each updated ACM's consequents to
/// the controller. A freeze (latched, the controller keeps the last good ACM) lasts until
/// the transition is next entered or control adaptation is switched on again. Events:
/// each freeze with its reason, each switch. Allocation-free per step except events.
#[derive(Clone)]
pub struct AdaptationMechanism {
    pub(crate) period_ticks: u32,
    pub(crate) n_modes: usize,
    pub(crate) locals: Vec<LocalController>,
    pub(crate) slots: Vec<AdaptSlot>,
    /// Pair index → slot.
    pub(crate) by_pair: Vec<Option<usize>>,
    pub(crate) inputs: Vec<PortSpec>,
    pub(crate) preview: Vec<State>,
    pub(crate) x_prev: State,
    pub(crate) has_prev: bool,
    pub(crate) active: Option<usize>,
    pub(crate) control_on: bool,
    pub(crate) plant_on: bool,
    pub(crate) switches: Vec<AdaptationSwitch>,
    pub(crate) next_switch: usize,
    pub(crate) seq: u64,
    pub(crate) counts: AdaptationCounts,
    /// The controller's integrator, replayed from the same errors (integral action).
    pub(crate) integrator: Option<crate::control::Integrator>,
    pub(crate) u_range: Input,
    pub(crate) residual_rho: f64,
    pub(crate) residual_beta: f64,
    pub(crate) disturbance_beta: f64,
    /// Largest |r_c| / range_c so far and the sum of squares of that per step (for the
    /// summary).
    pub(crate) residual_max: f64,
    pub(crate) residual_sq: f64,
    pub(crate) residual_steps: u64,
    /// The controller box's input feed-forward, replayed from the same set points, so
    /// that the blend the adaptation measures against is the one flown (SPEC §5, §7).
    pub(crate) feedforward: Option<crate::control::InputFeedForward>,
}

pub(crate) static AD_OUT: [PortSpec; 2] = [
    PortSpec::new("acm_update", AcmUpdateMsg::SIZE),
    PortSpec::new("status", ADAPT_STATUS_SIZE),
];

impl AdaptationMechanism {
    /// The adaptation box over `modes` (local designs, with `q`, `r`) and the transitions
    /// that carry both an ACM and an APM; `u_range` the actuator ranges (max − min).
    ///
    /// # Errors
    /// [`AmtcError::Config`] for a bad design (missing weights, an ACM too large for the
    /// message, bad options).
    pub fn new(
        modes: &[ModeDesign],
        transitions: &[TransitionDesign],
        cfg: &AdaptationConfig,
        u_range: Input,
        period_ticks: u32,
    ) -> Result<Self> {
        let n = modes.len();
        let mut locals = Vec::with_capacity(n);
        for m in modes {
            locals.push(local_controller(m)?);
        }
        let mut slots = Vec::new();
        let mut by_pair = vec![None; crate::control::n_pairs(n)];
        for (t_idx, t) in transitions.iter().enumerate() {
            let (Some(acm), Some(apm)) = (&t.acm, &t.apm) else {
                continue;
            };
            let find = |name: &str| modes.iter().position(|m| m.name == name);
            let (Some(a), Some(b)) = (find(&t.modes[0]), find(&t.modes[1])) else {
                return Err(AmtcError::config(
                    "design",
                    format!("transitions[{t_idx}].modes"),
                    t.modes.join("~"),
                    "unknown mode",
                ));
            };
            let (i, j) = if a < b { (a, b) } else { (b, a) };
            if acm.consequents().len() > AcmUpdateMsg::MAX_CONSEQUENTS {
                return Err(AmtcError::config(
                    "design",
                    format!("transitions[{t_idx}].acm"),
                    acm.consequents().len(),
                    format!(
                        "at most {} consequents fit an ACM update",
                        AcmUpdateMsg::MAX_CONSEQUENTS
                    ),
                ));
            }
            let (qi, ri) = weights(&modes[i])?;
            let (qj, rj) = weights(&modes[j])?;
            let mut ac = AdaptConfig::blended(&qi, &ri, &qj, &rj, u_range);
            ac.horizon = cfg.horizon;
            if cfg.terminal_cost {
                ac.terminal = Some((riccati(&modes[i])?, riccati(&modes[j])?));
            }
            if let Some(e) = cfg.max_prediction_error {
                ac.guards.max_prediction_error = e;
            }
            let mut ca = ControlAdaptation::new(ac)?;
            ca.set_control_adaptation(cfg.control);
            ca.set_plant_adaptation(cfg.plant);
            let pair = crate::control::pair_index(n, i, j).ok_or_else(|| {
                AmtcError::config(
                    "design",
                    format!("transitions[{t_idx}]"),
                    t.modes.join("~"),
                    "not a pair of modes",
                )
            })?;
            by_pair[pair] = Some(slots.len());
            slots.push(AdaptSlot {
                i,
                j,
                pair,
                label: format!("{}~{}", modes[i].name, modes[j].name),
                acm: acm.clone(),
                apm: apm.clone(),
                ca,
                residual: Input::zeros(),
                disturbance: State::zeros(),
            });
        }
        let mut switches = cfg.switches.clone();
        for (k, s) in switches.iter().enumerate() {
            if !(s.at_s >= 0.0 && s.at_s.is_finite()) {
                return Err(AmtcError::config(
                    "scenario",
                    format!("adaptation.switches[{k}].at_s"),
                    s.at_s,
                    "must be ≥ 0",
                ));
            }
        }
        switches.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));
        if !(cfg.residual_rho >= 0.0 && cfg.residual_rho <= 1.0) {
            return Err(AmtcError::config(
                "scenario",
                "adaptation.residual_rho",
                cfg.residual_rho,
                "must be in [0, 1]",
            ));
        }
        if !(cfg.residual_beta > 0.0 && cfg.residual_beta <= 1.0) {
            return Err(AmtcError::config(
                "scenario",
                "adaptation.residual_beta",
                cfg.residual_beta,
                "must be in (0, 1]",
            ));
        }
        if !(cfg.disturbance_beta >= 0.0 && cfg.disturbance_beta <= 1.0) {
            return Err(AmtcError::config(
                "scenario",
                "adaptation.disturbance_beta",
                cfg.disturbance_beta,
                "must be in [0, 1]",
            ));
        }
        let h = cfg.horizon;
        let inputs = vec![
            PortSpec::new("state", NX),
            PortSpec::new("applied_u", NU),
            PortSpec::new("preview", (h + 1) * NX),
            PortSpec::new("mode", MODE_MSG_SIZE),
        ];
        Ok(AdaptationMechanism {
            period_ticks,
            n_modes: n,
            locals,
            slots,
            by_pair,
            inputs,
            preview: vec![State::zeros(); h + 1],
            x_prev: State::zeros(),
            has_prev: false,
            active: None,
            control_on: cfg.control,
            plant_on: cfg.plant,
            switches,
            next_switch: 0,
            seq: 0,
            counts: AdaptationCounts::default(),
            integrator: integrator_of(modes)?,
            u_range,
            residual_rho: cfg.residual_rho,
            residual_beta: cfg.residual_beta,
            disturbance_beta: cfg.disturbance_beta,
            residual_max: 0.0,
            residual_sq: 0.0,
            residual_steps: 0,
            feedforward: None,
        })
    }

    /// With the controller box's input feed-forward (fed at this box's period `dt_s`).
    pub fn with_feedforward(
        mut self,
        ff: Option<crate::control::InputFeedForward>,
        dt_s: f64,
    ) -> Self {
        self.feedforward = ff.map(|f| f.with_period(dt_s));
        self
    }

    /// The residual's largest |r_c|/range_c over the flight and its RMS over the steps it
    /// was applied (0, 0 without one).
    pub fn residual_stats(&self) -> (f64, f64) {
        let rms = if self.residual_steps > 0 {
            (self.residual_sq / self.residual_steps as f64).sqrt()
        } else {
            0.0
        };
        (self.residual_max, rms)
    }

    /// Counters so far.
    pub fn counts(&self) -> AdaptationCounts {
        self.counts
    }

    /// Control and plant adaptation switched on?
    pub fn switches_on(&self) -> (bool, bool) {
        (self.control_on, self.plant_on)
    }

    /// The adapted ACM of transition (i, j), if this box adapts it.
    pub fn acm(&self, i: usize, j: usize) -> Option<&ActiveControlModel> {
        self.slots
            .iter()
            .find(|s| s.i == i && s.j == j)
            .map(|s| &s.acm)
    }

    /// The APM of transition (i, j), if this box adapts it.
    pub fn apm(&self, i: usize, j: usize) -> Option<&ActivePlantModel> {
        self.slots
            .iter()
            .find(|s| s.i == i && s.j == j)
            .map(|s| &s.apm)
    }

    /// Switch control and/or plant adaptation (a scenario event or a command from the bus);
    /// switching control adaptation on clears a freeze. Logged.
    pub fn switch(
        &mut self,
        ctx: &mut StepContext<'_>,
        control: Option<bool>,
        plant: Option<bool>,
    ) {
        if let Some(c) = control {
            self.control_on = c;
            for s in &mut self.slots {
                s.ca.set_control_adaptation(c);
                if c {
                    s.ca.unfreeze();
                }
            }
        }
        if let Some(p) = plant {
            self.plant_on = p;
            for s in &mut self.slots {
                s.ca.set_plant_adaptation(p);
            }
        }
        let on = |b: bool| if b { "on" } else { "off" };
        ctx.emit(
            EventKind::Reconfig,
            format!(
                "adaptation: control {}, plant {}",
                on(self.control_on),
                on(self.plant_on)
            ),
        );
    }

    /// Queue a switch (a command from the bus) applied, and logged, at the first firing
    /// at or after `s.at_s` (local time), after the switches already due by then.
    pub fn schedule_switch(&mut self, s: AdaptationSwitch) {
        let rest = &self.switches[self.next_switch..];
        let pos = self.next_switch + rest.partition_point(|w| w.at_s <= s.at_s);
        self.switches.insert(pos, s);
    }

    /// Forget the previous sample x(k−1): the next firing learns no plant sample (the
    /// inputs had a gap, e.g. a late or missing message on a distributed bus).
    pub fn forget_sample(&mut self) {
        self.has_prev = false;
    }
}

pub(crate) fn riccati(m: &ModeDesign) -> Result<crate::state::MatA> {
    let Some(s) = &m.s else {
        return Err(AmtcError::config(
            "design",
            format!("modes.{}.s", m.name),
            "missing",
            "the terminal cost needs each mode's Riccati matrix S",
        ));
    };
    if s.len() != NX * NX || !s.iter().all(|v| v.is_finite()) {
        return Err(AmtcError::config(
            "design",
            format!("modes.{}.s", m.name),
            "shape",
            "S needs 169 finite elements (row-major)",
        ));
    }
    let m_ = crate::state::MatA::from_row_slice(s);
    Ok((m_ + m_.transpose()) * 0.5)
}

pub(crate) fn weights(m: &ModeDesign) -> Result<(crate::state::MatA, SMatrix<f64, NU, NU>)> {
    let (Some(q), Some(r)) = (&m.q, &m.r) else {
        return Err(AmtcError::config(
            "design",
            format!("modes.{}.q", m.name),
            "missing",
            "the adaptation needs each mode's Q and R diagonals",
        ));
    };
    if q.len() != NX || r.len() != NU {
        return Err(AmtcError::config(
            "design",
            format!("modes.{}.q", m.name),
            "shape",
            "Q needs 13 and R 5 diagonal elements",
        ));
    }
    let q = crate::state::MatA::from_diagonal(&State::from_column_slice(q));
    let r = SMatrix::<f64, NU, NU>::from_diagonal(&Input::from_column_slice(r));
    Ok((q, r))
}

impl Component for AdaptationMechanism {
    fn kind(&self) -> &'static str {
        "adaptation_mechanism"
    }
    fn inputs(&self) -> &[PortSpec] {
        &self.inputs
    }
    fn outputs(&self) -> &[PortSpec] {
        &AD_OUT
    }
    fn period_ticks(&self) -> u32 {
        self.period_ticks
    }

    fn init(&mut self, _ctx: &InitContext<'_>, outputs: &mut Outputs<'_>) -> Result<()> {
        let out = outputs.get_mut(1);
        out[0] = f64::NAN;
        out[1] = if self.control_on { 1.0 } else { 0.0 };
        out[2] = if self.plant_on { 1.0 } else { 0.0 };
        out[7] = f64::NAN;
        Ok(())
    }

    fn step(
        &mut self,
        ctx: &mut StepContext<'_>,
        inputs: &Inputs<'_>,
        outputs: &mut Outputs<'_>,
    ) -> ComponentStatus {
        let (Some(x), Some(u_prev)) = (inputs.vector::<NX>(0), inputs.vector::<NU>(1)) else {
            return ComponentStatus::Fault(1);
        };
        while self.next_switch < self.switches.len()
            && self.switches[self.next_switch].at_s <= ctx.time_s + 1e-9
        {
            let s = self.switches[self.next_switch];
            self.next_switch += 1;
            self.switch(ctx, s.control, s.plant);
        }
        for (slot, chunk) in self.preview.iter_mut().zip(inputs.get(2).chunks_exact(NX)) {
            slot.copy_from_slice(chunk);
        }
        let u_ff = match self.feedforward.as_mut() {
            Some(ff) => ff.compute(&self.preview[0]),
            None => Input::zeros(),
        };
        let mode = inputs.get(3);
        let code = mode.first().copied().unwrap_or(-1.0);
        let slot = if code.is_finite() && code >= self.n_modes as f64 {
            self.by_pair
                .get(code as usize - self.n_modes)
                .copied()
                .flatten()
        } else {
            None
        };
        if slot != self.active {
            if let Some(k) = slot {
                // A new passage through the transition: a freeze of the last one is lifted.
                let s = &mut self.slots[k];
                s.residual = Input::zeros();
                s.disturbance = State::zeros();
                if s.ca.frozen().is_some() {
                    s.ca.unfreeze();
                    ctx.emit(
                        EventKind::Reconfig,
                        format!("adaptation of {} resumed", s.label),
                    );
                }
            }
            self.active = slot;
        }
        let mut apm_error = f64::NAN;
        let mut alpha_target = f64::NAN;
        let mut frozen = false;
        if let Some(k) = slot {
            let s = &mut self.slots[k];
            if self.has_prev && self.disturbance_beta > 0.0 {
                let mut pred = State::zeros();
                if matches!(
                    s.apm.increment(&self.x_prev, &u_prev, &mut pred),
                    crate::adaptation::ApmStatus::Ok
                ) {
                    let actual = crate::control::tracking_error(&self.x_prev, &x);
                    let e = actual - pred;
                    if crate::state::all_finite(&e) {
                        s.disturbance += (e - s.disturbance) * self.disturbance_beta;
                    }
                }
            }
            if self.disturbance_beta > 0.0 {
                s.ca.set_disturbance(&s.disturbance);
            }
            if self.has_prev {
                if let crate::adaptation::PlantUpdate::Updated(st) =
                    s.ca.plant_step(&mut s.apm, &self.x_prev, &u_prev, &x)
                {
                    if st.applied() {
                        self.counts.apm_updates += 1;
                    }
                }
            }
            apm_error = s.apm.prediction_error();
            let (mut u_i, mut u_j) = (Input::zeros(), Input::zeros());
            let xd = self.preview[0];
            match &self.integrator {
                None => {
                    let _ = self.locals[s.i].compute(&x, &xd, &mut u_i);
                    let _ = self.locals[s.j].compute(&x, &xd, &mut u_j);
                }
                Some(int) => {
                    let e = crate::control::tracking_error(&x, &xd);
                    let _ = self.locals[s.i].compute_with_integral(&e, int.xi(), &mut u_i);
                    let _ = self.locals[s.j].compute_with_integral(&e, int.xi(), &mut u_j);
                }
            }
            u_i += u_ff;
            u_j += u_ff;
            let was_frozen = s.ca.frozen().is_some();
            let status =
                s.ca.step(&x, &u_prev, &self.preview, &u_i, &u_j, &mut s.acm, &s.apm);
            if self.residual_rho > 0.0 && matches!(status, AdaptStatus::Disabled) {
                // Control adaptation off: the residual goes with it (one last message).
                if s.residual.iter().any(|v| *v != 0.0) {
                    s.residual = Input::zeros();
                    self.seq += 1;
                    let out = outputs.get_mut(0);
                    let _ = AcmUpdateMsg::encode(self.seq, s.pair, s.acm.consequents(), out);
                    AcmUpdateMsg::set_residual(out, &s.residual);
                }
            } else if self.residual_rho > 0.0 {
                // SPEC §7 step 8: the part of u*(k) off the blend, bounded and low-passed;
                // it decays while no new optimum is available.
                let beta = self.residual_beta;
                let alpha_c = mode.get(1).copied().unwrap_or(f64::NAN);
                let target = if matches!(status, AdaptStatus::Updated(_)) && alpha_c.is_finite() {
                    let u_blend = u_i * (1.0 - alpha_c) + u_j * alpha_c;
                    let raw = s.ca.last().u_star_k - u_blend;
                    let mut t = Input::zeros();
                    for c in 0..NU {
                        let b = self.residual_rho * self.u_range[c];
                        t[c] = raw[c].max(-b).min(b);
                    }
                    t
                } else {
                    Input::zeros()
                };
                let before = s.residual;
                s.residual += (target - s.residual) * beta;
                if !crate::state::all_finite(&s.residual) {
                    s.residual = Input::zeros();
                }
                // Once it has decayed below 1e-6 of the range, it is zero (no more messages).
                if (0..NU).all(|c| (s.residual[c] / self.u_range[c]).abs() < 1e-6)
                    && target == Input::zeros()
                {
                    s.residual = Input::zeros();
                }
                let changed = s.residual != before || matches!(status, AdaptStatus::Updated(_));
                let mut worst: f64 = 0.0;
                for c in 0..NU {
                    worst = worst.max((s.residual[c] / self.u_range[c]).abs());
                }
                self.residual_max = self.residual_max.max(worst);
                self.residual_sq += worst * worst;
                self.residual_steps += 1;
                if changed {
                    self.seq += 1;
                    let out = outputs.get_mut(0);
                    let _ = AcmUpdateMsg::encode(self.seq, s.pair, s.acm.consequents(), out);
                    AcmUpdateMsg::set_residual(out, &s.residual);
                }
            }
            match status {
                AdaptStatus::Updated(_) => {
                    self.counts.acm_updates += 1;
                    alpha_target = s.ca.last().alpha;
                    if self.residual_rho <= 0.0 {
                        self.seq += 1;
                        let _ = AcmUpdateMsg::encode(
                            self.seq,
                            s.pair,
                            s.acm.consequents(),
                            outputs.get_mut(0),
                        );
                    }
                }
                AdaptStatus::Frozen(r) if !was_frozen => {
                    self.counts.frozen_events += 1;
                    ctx.emit(
                        EventKind::Warning,
                        format!(
                            "adaptation of {} frozen: {r:?} (prediction error {:.3}); the last good ACM keeps flying",
                            s.label, apm_error
                        ),
                    );
                }
                _ => {}
            }
            frozen = s.ca.frozen().is_some();
        }
        if let Some(int) = self.integrator.as_mut() {
            // The controller's ξ, replayed: the same errors, held where the applied input
            // sat at a limit (the controller holds on its command; they differ only there).
            let e = crate::control::tracking_error(&x, &self.preview[0]);
            int.update(&e, &u_prev);
        }
        self.x_prev = x;
        self.has_prev = true;
        let out = outputs.get_mut(1);
        if out.len() == ADAPT_STATUS_SIZE {
            out[0] = apm_error;
            out[1] = if self.control_on { 1.0 } else { 0.0 };
            out[2] = if self.plant_on { 1.0 } else { 0.0 };
            out[3] = if frozen { 1.0 } else { 0.0 };
            out[4] = self.counts.acm_updates as f64;
            out[5] = self.counts.apm_updates as f64;
            out[6] = self.counts.frozen_events as f64;
            out[7] = alpha_target;
        }
        ComponentStatus::Ok
    }

    /// The mutable state only ([`AdaptationState`]): adapted models, switches, counters.
    fn snapshot(&self) -> Box<dyn Any + Send> {
        Box::new(self.save_state())
    }
    /// Puts the state back ([`AdaptationMechanism::load_state`]); on error nothing changes.
    fn restore(&mut self, s: &dyn Any) -> Result<()> {
        let Some(s) = s.downcast_ref::<AdaptationState>() else {
            return Err(AmtcError::config(
                "snapshot",
                "adaptation",
                "?",
                "snapshot was taken from a component of another type",
            ));
        };
        self.load_state(s)
    }
}
