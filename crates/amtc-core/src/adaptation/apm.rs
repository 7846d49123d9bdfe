//! Adaptation mechanism, SPEC §7: the active plant model (APM) of a transition, its offline
//! pre-training from plant data, and the control adaptation (§7 steps 1–7, with the §9
//! corrections) that drives the transition's active control model (ACM) toward the blend
//! of the two local controllers closest to the finite-horizon LQ optimum.
//!
//! - [`ActivePlantModel`]: a TSK [`Fnn`] `Δ(z, u) ≈ T(x(k+1), ψ(k)) − T(x(k), ψ(k))`, the
//!   one-step increment in the heading frame of `x(k)` (`z = membership_vector(x(k))`, the
//!   §7 "increment" form). Inputs ([`APM_STATE_INPUTS`] + `u`, 14): every element of `z`
//!   except position (x, y, z) and heading ψ, which the calm-air dynamics do not depend on;
//!   so the model is position- and heading-invariant by construction. Each input enters as
//!   `s_j (v_j − c_j)` (training mean and 1/std) so the regressors are O(1).
//!   The linearization ([`ActivePlantModel::linearize`]) is the full 13-state one in the
//!   frame fixed at ψ(k): the FNN's analytic Jacobian (chain rule through the scaling) plus
//!   the ψ column that invariance implies (a heading offset δψ rotates the velocity the net
//!   sees by A(δψ) and its predicted position/velocity increments back by A(δψ)ᵀ); the
//!   position columns are zero.
//! - [`ActivePlantModel::pretrain`]: plant data from [`SimulatedVehicle`] (one ZOH control
//!   step each, calm air) at states interpolated between the trims with seeded uniform
//!   perturbations ([`PerturbationConfig`], documented amplitudes), random heading and
//!   position (exercising the invariance); premises by [`Fnn::from_data`], consequents by
//!   batch least squares, then one RLS pass (λ = 1, starting from the batch θ: θ stays the
//!   batch fit and the covariance becomes `(ΦᵀΦ + I/p0)⁻¹`, ready for on-line use).
//!
//! Everything run per control step (`step`, `linearize`, `update`, `observe`) allocates
//! nothing and never panics; sizes are fixed at construction.

use super::plant_data::*;
use crate::angles::wrap_pi;
use crate::control::{membership_vector, tracking_error};
use crate::error::{AmtcError, Result};
use crate::learning::fnn::{Fnn, FnnRls, FnnStatus, PremiseConfig};
use crate::learning::rls::RlsStatus;
use crate::plant::Helicopter;
use crate::state::{all_finite, ix, Input, MatA, MatB, State, NU, NX};
use nalgebra::{DMatrix, SMatrix};
use serde::{Deserialize, Serialize};

// ---------------------------------------------------------------------------------------
// Active plant model
// ---------------------------------------------------------------------------------------

/// Rows of the heading-frame state `z` the APM sees (then the 5 inputs): φ, θ, forward,
/// right and down velocity, the three Euler rates and rotor rpm. Position and ψ are left
/// out: the dynamics in calm air are invariant to them.
pub const APM_STATE_INPUTS: [usize; 9] = [
    ix::PHI,
    ix::THETA,
    ix::VX,
    ix::VY,
    ix::VZ,
    ix::PHI_DOT,
    ix::THETA_DOT,
    ix::PSI_DOT,
    ix::RPM,
];
/// Number of FNN inputs of the APM (9 state rows + 5 actuators).
pub const APM_N_IN: usize = APM_STATE_INPUTS.len() + NU;

/// Offline training options of an [`ActivePlantModel`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ApmTrainConfig {
    /// Plant samples generated.
    pub samples: usize,
    /// Seed of the data generation.
    pub seed: u64,
    /// Premise placement (rules, k-means++ seed, widths).
    pub premise: PremiseConfig,
    /// Perturbations of the data.
    pub perturbation: PerturbationConfig,
    /// Initial covariance `p0·I` of the RLS pass (ridge 1/p0 around the batch fit).
    pub p0: f64,
    /// Trace bound of the RLS covariance, as a multiple (≥ 1) of `n_regressors · p0`.
    pub max_trace_factor: f64,
    /// Forgetting factor of the on-line updates, set after training.
    pub lambda_online: f64,
    /// Time constant (in samples) of the running prediction error.
    pub error_window: f64,
}

impl ApmTrainConfig {
    /// Defaults: `samples` samples with seed `seed`, `n_rules` rules (k-means++ seed `seed`,
    /// width 1.5 × cluster spread), [`PerturbationConfig::default`], p0 = 100, trace factor
    /// 1, on-line λ = 0.999, error window 50 samples (1 s at 50 Hz).
    pub fn new(samples: usize, n_rules: usize, seed: u64) -> Self {
        let mut premise = PremiseConfig::new(n_rules);
        premise.seed = seed;
        premise.width_factor = 1.5;
        ApmTrainConfig {
            samples,
            seed,
            premise,
            perturbation: PerturbationConfig::default(),
            p0: 100.0,
            max_trace_factor: 1.0,
            lambda_online: 0.999,
            error_window: 50.0,
        }
    }
}

/// Serialized form of an [`ActivePlantModel`] (validated on load).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ApmData {
    /// Control sample time the model predicts over, s.
    pub dt_s: f64,
    /// `c_j` per FNN input (training mean).
    pub offset: [f64; APM_N_IN],
    /// `s_j` per FNN input (1/std over training), > 0.
    pub scale: [f64; APM_N_IN],
    /// RMS of each increment element over training (> 0): the norm of the relative error.
    pub delta_rms: State,
    /// The net, 14 inputs, 13 outputs.
    pub fnn: Fnn,
    /// Its RLS.
    pub rls: FnnRls,
    /// Relative one-step error over the training data after the fit.
    pub training_error: f64,
    /// Weight `1/window` of the running error.
    pub error_weight: f64,
    /// Running mean of `‖e/rms‖²` (run-time state).
    #[serde(default)]
    pub err_num: f64,
    /// Running mean of `‖Δ/rms‖²` (run-time state).
    #[serde(default)]
    pub err_den: f64,
    /// Samples seen by the running error (run-time state).
    #[serde(default)]
    pub err_count: u64,
}

/// Active plant model of a transition (see the module docs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "ApmData", into = "ApmData")]
pub struct ActivePlantModel {
    pub(super) dt_s: f64,
    pub(super) offset: [f64; APM_N_IN],
    pub(super) scale: [f64; APM_N_IN],
    pub(super) delta_rms: State,
    pub(super) fnn: Fnn,
    pub(super) rls: FnnRls,
    pub(super) training_error: f64,
    pub(super) error_weight: f64,
    pub(super) err_num: f64,
    pub(super) err_den: f64,
    pub(super) err_count: u64,
}

impl TryFrom<ApmData> for ActivePlantModel {
    type Error = AmtcError;
    fn try_from(d: ApmData) -> Result<Self> {
        let m = ActivePlantModel {
            dt_s: d.dt_s,
            offset: d.offset,
            scale: d.scale,
            delta_rms: d.delta_rms,
            fnn: d.fnn,
            rls: d.rls,
            training_error: d.training_error,
            error_weight: d.error_weight,
            err_num: d.err_num,
            err_den: d.err_den,
            err_count: d.err_count,
        };
        m.validate()?;
        Ok(m)
    }
}

impl From<ActivePlantModel> for ApmData {
    fn from(m: ActivePlantModel) -> ApmData {
        ApmData {
            dt_s: m.dt_s,
            offset: m.offset,
            scale: m.scale,
            delta_rms: m.delta_rms,
            fnn: m.fnn,
            rls: m.rls,
            training_error: m.training_error,
            error_weight: m.error_weight,
            err_num: m.err_num,
            err_den: m.err_den,
            err_count: m.err_count,
        }
    }
}

/// Outcome of an APM evaluation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[must_use]
pub enum ApmStatus {
    /// Outputs written.
    Ok,
    /// A state or input element was not finite; outputs untouched.
    NonFiniteInput,
    /// The net's output (or Jacobian) was not finite; outputs untouched.
    NonFiniteOutput,
}

impl ActivePlantModel {
    /// Pre-train with [`ApmTrainConfig::new`]`(samples, n_rules, seed)`.
    ///
    /// # Errors
    /// As [`ActivePlantModel::pretrain_with`].
    pub fn pretrain(
        heli: &Helicopter,
        trims: &[(State, Input)],
        dt_s: f64,
        samples: usize,
        n_rules: usize,
        seed: u64,
    ) -> Result<Self> {
        Self::pretrain_with(
            heli,
            trims,
            dt_s,
            &ApmTrainConfig::new(samples, n_rules, seed),
        )
    }

    /// Pre-train offline on plant data around the transition through `trims` (the two mode
    /// trims, or a polyline of more): [`generate_plant_data`], premises by
    /// [`Fnn::from_data`], consequents by batch least squares then one RLS pass (module
    /// docs). Deterministic for the seeds in `cfg`.
    ///
    /// # Errors
    /// [`AmtcError::Config`] for bad trims or options (sources `apm training`, `fnn`, `rls`);
    /// [`AmtcError::Solver`] if the plant, the least squares or an RLS step fails.
    pub fn pretrain_with(
        heli: &Helicopter,
        trims: &[(State, Input)],
        dt_s: f64,
        cfg: &ApmTrainConfig,
    ) -> Result<Self> {
        let src = "apm training";
        if !(cfg.error_window >= 1.0 && cfg.error_window.is_finite()) {
            return Err(AmtcError::config(
                src,
                "error_window",
                cfg.error_window,
                "must be finite and >= 1",
            ));
        }
        if !(cfg.max_trace_factor >= 1.0 && cfg.max_trace_factor.is_finite()) {
            return Err(AmtcError::config(
                src,
                "max_trace_factor",
                cfg.max_trace_factor,
                "must be finite and >= 1",
            ));
        }
        let data =
            generate_plant_data(heli, trims, dt_s, cfg.samples, cfg.seed, &cfg.perturbation)?;
        let ns = data.len();
        let raw_in = |s: &PlantSample, j: usize| -> f64 {
            let z = membership_vector(&s.x);
            match APM_STATE_INPUTS.get(j) {
                Some(&r) => z[r],
                None => s.u[j - APM_STATE_INPUTS.len()],
            }
        };
        let mut offset = [0.0; APM_N_IN];
        let mut scale = [1.0; APM_N_IN];
        for j in 0..APM_N_IN {
            let mean = data.iter().map(|s| raw_in(s, j)).sum::<f64>() / ns as f64;
            let var = data
                .iter()
                .map(|s| (raw_in(s, j) - mean).powi(2))
                .sum::<f64>()
                / ns as f64;
            offset[j] = mean;
            // an input constant over the data (zero spread) keeps unit scale
            scale[j] = if var > 0.0 { 1.0 / var.sqrt() } else { 1.0 };
        }
        let x_data = DMatrix::from_fn(ns, APM_N_IN, |i, j| {
            scale[j] * (raw_in(&data[i], j) - offset[j])
        });
        let deltas: Vec<State> = data
            .iter()
            .map(|s| tracking_error(&s.x, &s.x_next))
            .collect();
        let y_data = DMatrix::from_fn(ns, NX, |i, k| deltas[i][k]);
        let mut delta_rms = State::zeros();
        for k in 0..NX {
            delta_rms[k] = (deltas.iter().map(|d| d[k] * d[k]).sum::<f64>() / ns as f64).sqrt();
        }
        // an element that never moves gets a floor so the relative norm stays defined
        let floor = delta_rms.max() * 1e-9;
        delta_rms
            .iter_mut()
            .for_each(|v| *v = v.max(floor).max(f64::MIN_POSITIVE));
        let mut fnn = Fnn::from_data(&x_data, NX, &cfg.premise)?;
        fnn.train_batch(&x_data, &y_data)?;
        let n_reg = fnn.n_regressors();
        let mut rls = FnnRls::new(
            &fnn,
            1.0,
            cfg.p0,
            cfg.max_trace_factor * n_reg as f64 * cfg.p0,
        )?;
        let mut xi = [0.0; APM_N_IN];
        for i in 0..ns {
            xi.iter_mut()
                .enumerate()
                .for_each(|(j, v)| *v = x_data[(i, j)]);
            let st = rls.update(&mut fnn, &xi, deltas[i].as_slice());
            if !st.applied() {
                return Err(AmtcError::Solver(format!(
                    "apm training: RLS refused sample {i} ({st:?})"
                )));
            }
        }
        rls.rls.set_lambda(cfg.lambda_online)?;
        let mut apm = ActivePlantModel {
            dt_s,
            offset,
            scale,
            delta_rms,
            fnn,
            rls,
            training_error: 0.0,
            error_weight: 1.0 / cfg.error_window,
            err_num: 0.0,
            err_den: 0.0,
            err_count: 0,
        };
        apm.training_error = apm.relative_error(&data);
        if !apm.training_error.is_finite() {
            return Err(AmtcError::Solver(
                "apm training: non-finite training error".into(),
            ));
        }
        Ok(apm)
    }

    /// Check shapes, finiteness and ranges (used after deserializing).
    ///
    /// # Errors
    /// [`AmtcError::Config`] (source `apm`) naming the field.
    pub fn validate(&self) -> Result<()> {
        let src = "apm";
        if !(self.dt_s > 0.0 && self.dt_s.is_finite()) {
            return Err(AmtcError::config(
                src,
                "dt_s",
                self.dt_s,
                "must be finite and > 0",
            ));
        }
        if self.fnn.n_in() != APM_N_IN || self.fnn.n_out() != NX {
            return Err(AmtcError::config(
                src,
                "fnn",
                format!("{} in, {} out", self.fnn.n_in(), self.fnn.n_out()),
                format!("need {APM_N_IN} inputs and {NX} outputs"),
            ));
        }
        if self.rls.rls.n_regressors() != self.fnn.n_regressors() || self.rls.rls.n_outputs() != NX
        {
            return Err(AmtcError::config(
                src,
                "rls",
                "shape",
                "does not match the fnn",
            ));
        }
        if !self.offset.iter().all(|v| v.is_finite()) {
            return Err(AmtcError::config(
                src,
                "offset",
                "non-finite",
                "must be finite",
            ));
        }
        if !self.scale.iter().all(|v| *v > 0.0 && v.is_finite()) {
            return Err(AmtcError::config(
                src,
                "scale",
                "",
                "must be finite and > 0",
            ));
        }
        if !self.delta_rms.iter().all(|v| *v > 0.0 && v.is_finite()) {
            return Err(AmtcError::config(
                src,
                "delta_rms",
                "",
                "must be finite and > 0",
            ));
        }
        if !(self.error_weight > 0.0 && self.error_weight <= 1.0) {
            return Err(AmtcError::config(
                src,
                "error_weight",
                self.error_weight,
                "must be in (0, 1]",
            ));
        }
        if !(self.err_num >= 0.0
            && self.err_num.is_finite()
            && self.err_den >= 0.0
            && self.err_den.is_finite())
        {
            return Err(AmtcError::config(
                src,
                "err_num, err_den",
                "",
                "must be finite and >= 0",
            ));
        }
        Ok(())
    }

    /// Control sample time the model predicts over, s.
    pub fn dt_s(&self) -> f64 {
        self.dt_s
    }
    /// The net.
    pub fn fnn(&self) -> &Fnn {
        &self.fnn
    }
    /// The net's RLS (counters, covariance).
    pub fn rls(&self) -> &FnnRls {
        &self.rls
    }
    /// Relative one-step error over the training data (see [`Self::relative_error`]).
    pub fn training_error(&self) -> f64 {
        self.training_error
    }
    /// RMS of each increment element over training (the weights of the relative error).
    pub fn delta_rms(&self) -> &State {
        &self.delta_rms
    }
    /// Set the forgetting factor of the on-line updates.
    ///
    /// # Errors
    /// [`AmtcError::Config`] unless λ ∈ (0, 1].
    pub fn set_forgetting(&mut self, lambda: f64) -> Result<()> {
        self.rls.rls.set_lambda(lambda)
    }

    #[inline]
    pub(super) fn fill_inputs(&self, z: &State, u: &Input, buf: &mut [f64; APM_N_IN]) {
        for (j, b) in buf.iter_mut().enumerate() {
            let raw = match APM_STATE_INPUTS.get(j) {
                Some(&r) => z[r],
                None => u[j - APM_STATE_INPUTS.len()],
            };
            *b = self.scale[j] * (raw - self.offset[j]);
        }
    }

    /// Heading-frame increment `Δ = T(x(k+1), ψ(k)) − T(x(k), ψ(k))` predicted at state `x`
    /// (NED or already heading-frame: `membership_vector` is idempotent) and input `u`.
    /// Allocation-free.
    pub fn increment(&self, x: &State, u: &Input, delta: &mut State) -> ApmStatus {
        if !(all_finite(x) && all_finite(u)) {
            return ApmStatus::NonFiniteInput;
        }
        let z = membership_vector(x);
        let mut buf = [0.0; APM_N_IN];
        self.fill_inputs(&z, u, &mut buf);
        let mut d = State::zeros();
        match self.fnn.eval(&buf, d.as_mut_slice()) {
            FnnStatus::Ok if all_finite(&d) => {
                *delta = d;
                ApmStatus::Ok
            }
            FnnStatus::NonFiniteInput => ApmStatus::NonFiniteInput,
            _ => ApmStatus::NonFiniteOutput,
        }
    }

    /// Estimate of `x(k+1)` (NED, ψ wrapped) from the NED state `x = x(k)` and `u = u(k)`.
    /// All NaN when the state, the input or the net's output is not finite. Allocation-free.
    pub fn predict(&self, x: &State, u: &Input) -> State {
        let mut d = State::zeros();
        if self.increment(x, u, &mut d) != ApmStatus::Ok {
            return State::from_element(f64::NAN);
        }
        let psi = x[ix::PSI];
        // increments in the heading frame of x back to NED by A(ψ)ᵀ
        let mut d_ned = heading_to_ned(&d, psi);
        d_ned[ix::PSI] = d[ix::PSI];
        let mut x1 = x + d_ned;
        x1[ix::PSI] = wrap_pi(x1[ix::PSI]);
        x1
    }

    /// Linearization at the operating point `(x*, u*)`, all in the heading frame fixed at
    /// ψ(x) (SPEC §7 step 2): `Φ = I + ∂Δ/∂x`, `Γ = ∂Δ/∂u` from the net's analytic Jacobian
    /// (plus the ψ column invariance implies, module docs), `f* = x* + Δ(x*, u*)` with
    /// `x* = membership_vector(x)`. `x` may be NED or already transformed. Allocation-free;
    /// on a non-`Ok` status the outputs are untouched.
    pub fn linearize(
        &self,
        x: &State,
        u: &Input,
        phi: &mut MatA,
        gamma: &mut MatB,
        f_star: &mut State,
    ) -> ApmStatus {
        if !(all_finite(x) && all_finite(u)) {
            return ApmStatus::NonFiniteInput;
        }
        let z = membership_vector(x);
        let mut buf = [0.0; APM_N_IN];
        self.fill_inputs(&z, u, &mut buf);
        let mut g = State::zeros();
        if self.fnn.eval(&buf, g.as_mut_slice()) != FnnStatus::Ok {
            return ApmStatus::NonFiniteOutput;
        }
        let mut jac = SMatrix::<f64, NX, APM_N_IN>::zeros();
        if self.fnn.jacobian(&buf, &mut jac) != FnnStatus::Ok {
            return ApmStatus::NonFiniteOutput;
        }
        let mut dd = MatA::zeros();
        let mut gm = MatB::zeros();
        for (j, &r) in APM_STATE_INPUTS.iter().enumerate() {
            dd.set_column(r, &(jac.column(j) * self.scale[j]));
        }
        for a in 0..NU {
            let j = APM_STATE_INPUTS.len() + a;
            gm.set_column(a, &(jac.column(j) * self.scale[j]));
        }
        // ψ column: the velocity the net sees turns by A(δψ) (∂/∂δψ = (v_y, −v_x)), the
        // predicted position/velocity increments turn back by A(δψ)ᵀ (∂ = (−g_y, g_x)).
        let mut col = dd.column(ix::VX) * z[ix::VY] - dd.column(ix::VY) * z[ix::VX];
        col[ix::X] -= g[ix::Y];
        col[ix::Y] += g[ix::X];
        col[ix::VX] -= g[ix::VY];
        col[ix::VY] += g[ix::VX];
        dd.set_column(ix::PSI, &col);
        let fs = z + g;
        if !(dd.iter().all(|v| v.is_finite())
            && gm.iter().all(|v| v.is_finite())
            && all_finite(&fs))
        {
            return ApmStatus::NonFiniteOutput;
        }
        *phi = MatA::identity() + dd;
        *gamma = gm;
        *f_star = fs;
        ApmStatus::Ok
    }

    /// Weighted squared norms `(‖e/rms‖², ‖Δ/rms‖²)` of the one-step prediction error
    /// and of the true increment for a sample; `None` if not finite.
    pub(super) fn error_terms(&self, x_k: &State, u_k: &Input, x_k1: &State) -> Option<(f64, f64)> {
        let truth = tracking_error(x_k, x_k1);
        let mut pred = State::zeros();
        if self.increment(x_k, u_k, &mut pred) != ApmStatus::Ok || !all_finite(&truth) {
            return None;
        }
        let mut e2 = 0.0;
        let mut d2 = 0.0;
        for k in 0..NX {
            let w = 1.0 / self.delta_rms[k];
            e2 += ((pred[k] - truth[k]) * w).powi(2);
            d2 += (truth[k] * w).powi(2);
        }
        Some((e2, d2))
    }

    /// Relative one-step error over a data set: `sqrt(Σ‖e/rms‖² / Σ‖Δ/rms‖²)`, each increment
    /// element weighted by its training RMS so rotor rpm and attitude count alike (NaN if a
    /// sample cannot be evaluated or the set is empty).
    pub fn relative_error(&self, data: &[PlantSample]) -> f64 {
        let mut e = 0.0;
        let mut d = 0.0;
        for s in data {
            match self.error_terms(&s.x, &s.u, &s.x_next) {
                Some((e2, d2)) => {
                    e += e2;
                    d += d2;
                }
                None => return f64::NAN,
            }
        }
        if d > 0.0 {
            (e / d).sqrt()
        } else {
            f64::NAN
        }
    }

    /// Feed one observed step to the running prediction error only (plant adaptation off).
    /// Returns false (and changes nothing) if the sample is not finite. Allocation-free.
    pub fn observe(&mut self, x_k: &State, u_k: &Input, x_k1: &State) -> bool {
        match self.error_terms(x_k, u_k, x_k1) {
            Some((e2, d2)) if e2.is_finite() && d2.is_finite() => {
                let a = self.error_weight;
                self.err_num += a * (e2 - self.err_num);
                self.err_den += a * (d2 - self.err_den);
                self.err_count += 1;
                true
            }
            _ => false,
        }
    }

    /// Plant adaptation step: the a-priori error goes to the running error
    /// ([`Self::observe`]), then one RLS step of the net toward the observed increment.
    /// A non-finite sample is refused (`RejectedNonFinite`, model unchanged). Allocation-free.
    pub fn update(&mut self, x_k: &State, u_k: &Input, x_k1: &State) -> RlsStatus {
        if !self.observe(x_k, u_k, x_k1) {
            return RlsStatus::RejectedNonFinite;
        }
        let z = membership_vector(x_k);
        let truth = tracking_error(x_k, x_k1);
        let mut buf = [0.0; APM_N_IN];
        self.fill_inputs(&z, u_k, &mut buf);
        self.rls.update(&mut self.fnn, &buf, truth.as_slice())
    }

    /// Running relative one-step prediction error `sqrt(mean ‖e/rms‖² / mean ‖Δ/rms‖²)`
    /// (exponential window, [`ApmTrainConfig::error_window`]); 0 before any sample.
    pub fn prediction_error(&self) -> f64 {
        if self.err_count == 0 {
            0.0
        } else if self.err_den > 0.0 {
            (self.err_num / self.err_den).sqrt()
        } else {
            f64::INFINITY
        }
    }
    /// Samples seen by the running prediction error.
    pub fn prediction_samples(&self) -> u64 {
        self.err_count
    }
    /// Forget the running prediction error (e.g. after a reset of the vehicle).
    pub fn reset_prediction_error(&mut self) {
        self.err_num = 0.0;
        self.err_den = 0.0;
        self.err_count = 0;
    }
}

#[cfg(test)]
#[path = "apm_tests.rs"]
mod tests;
