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
//! - [`ControlAdaptation`] (one per transition): §7 steps 1–7 on the APM's linearization,
//!   with [`LqSweep13x5`] (the corrected `g(i+1) + S(i+1) Δf*`) and `d = u_j − u_i` (§9),
//!   guards that latch a freeze ([`FreezeReason`]) and the two run-time switches.
//!
//! Everything run per control step (`step`, `linearize`, `update`, `observe`) allocates
//! nothing and never panics; sizes are fixed at construction.

use crate::angles::wrap_pi;
use crate::control::ActiveControlModel;
use crate::control::{membership_vector, tracking_error};
use crate::error::{AmtcError, Result};
use crate::learning::fnn::{Fnn, FnnRls, FnnStatus, PremiseConfig};
use crate::learning::lq::{LqStatus, LqSweep13x5};
use crate::learning::rls::RlsStatus;
use crate::plant::wind::WindModel;
use crate::plant::{Helicopter, PlantConfig, SimulatedVehicle};
use crate::state::{all_finite, ix, Input, MatA, MatB, State, NU, NX};
use nalgebra::{DMatrix, SMatrix};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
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

/// Seeded uniform perturbations of the pre-training data: each element of the state
/// (heading frame) and input gets `± amplitude` around the interpolated trim.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PerturbationConfig {
    /// ± amplitude per state element (SPEC §2 units). x, y and ψ are ignored: heading and
    /// horizontal position are drawn at random anyway (the model must not depend on them).
    pub state_amplitude: State,
    /// ± amplitude per actuator; the perturbed input is clamped into the position limits.
    pub input_amplitude: Input,
    /// Interpolation runs over `t ∈ [−extension, 1 + extension]` of the trim polyline.
    pub extension: f64,
    /// Horizontal position drawn uniformly in ± this (ft), heading uniformly in (−π, π].
    pub position_range_ft: f64,
}

impl Default for PerturbationConfig {
    /// Amplitudes about a moderate gust / manoeuvre around the transition: altitude ±10 ft,
    /// φ, θ ±0.05 rad (≈3°), horizontal velocity ±3 ft/s, vertical ±2 ft/s, Euler rates
    /// ±0.2 rad/s, rotor ±20 rpm; throttle ±0.05, collective ±0.01 rad, cyclics ±0.01 rad,
    /// pedal ±0.02 rad; ±10 % extension beyond the trims; position in ±500 ft.
    fn default() -> Self {
        let mut s = State::zeros();
        s[ix::Z] = 10.0;
        s[ix::PHI] = 0.05;
        s[ix::THETA] = 0.05;
        s[ix::VX] = 3.0;
        s[ix::VY] = 3.0;
        s[ix::VZ] = 2.0;
        s[ix::PHI_DOT] = 0.2;
        s[ix::THETA_DOT] = 0.2;
        s[ix::PSI_DOT] = 0.2;
        s[ix::RPM] = 20.0;
        PerturbationConfig {
            state_amplitude: s,
            input_amplitude: Input::new(0.05, 0.01, 0.01, 0.01, 0.02),
            extension: 0.1,
            position_range_ft: 500.0,
        }
    }
}

impl PerturbationConfig {
    fn validate(&self) -> Result<()> {
        let src = "apm perturbation";
        if !self
            .state_amplitude
            .iter()
            .all(|v| *v >= 0.0 && v.is_finite())
        {
            return Err(AmtcError::config(
                src,
                "state_amplitude",
                "",
                "must be finite and >= 0",
            ));
        }
        if !self
            .input_amplitude
            .iter()
            .all(|v| *v >= 0.0 && v.is_finite())
        {
            return Err(AmtcError::config(
                src,
                "input_amplitude",
                "",
                "must be finite and >= 0",
            ));
        }
        if !(self.extension >= 0.0 && self.extension <= 1.0) {
            return Err(AmtcError::config(
                src,
                "extension",
                self.extension,
                "must be in [0, 1]",
            ));
        }
        if !(self.position_range_ft >= 0.0 && self.position_range_ft.is_finite()) {
            return Err(AmtcError::config(
                src,
                "position_range_ft",
                self.position_range_ft,
                "must be finite and >= 0",
            ));
        }
        Ok(())
    }
}

/// One plant sample `(x(k), u(k), x(k+1))`, NED states.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PlantSample {
    /// State at k (NED).
    pub x: State,
    /// Input held over the step (inside the position limits).
    pub u: Input,
    /// State at k+1 (NED, ψ wrapped).
    pub x_next: State,
}

/// `x_h` (heading frame, ψ row = relative heading) placed at heading `psi` in NED.
fn heading_to_ned(x_h: &State, psi: f64) -> State {
    let (s, c) = psi.sin_cos();
    let mut x = *x_h;
    // A(ψ)ᵀ = [[c, −s], [s, c]] takes heading-frame vectors to NED
    x[ix::X] = c * x_h[ix::X] - s * x_h[ix::Y];
    x[ix::Y] = s * x_h[ix::X] + c * x_h[ix::Y];
    x[ix::VX] = c * x_h[ix::VX] - s * x_h[ix::VY];
    x[ix::VY] = s * x_h[ix::VX] + c * x_h[ix::VY];
    x[ix::PSI] = wrap_pi(x_h[ix::PSI] + psi);
    x
}

/// Plant data around a transition: `samples` one-step ZOH responses of a fresh
/// [`SimulatedVehicle`] (calm air, default substep) from states interpolated on the
/// polyline of `trims` (each taken in its own heading frame), perturbed per `pert`, at a
/// random heading and position. The input is applied from the start of the step (the
/// vehicle is created with it), so no rate limit acts. Deterministic for a seed.
///
/// # Errors
/// [`AmtcError::Config`] (source `apm training`): fewer than 2 trims, a non-finite trim,
/// `dt_s` not finite and > 0, no samples, a bad perturbation option.
pub fn generate_plant_data(
    heli: &Helicopter,
    trims: &[(State, Input)],
    dt_s: f64,
    samples: usize,
    seed: u64,
    pert: &PerturbationConfig,
) -> Result<Vec<PlantSample>> {
    let src = "apm training";
    if trims.len() < 2 {
        return Err(AmtcError::config(
            src,
            "trims",
            trims.len(),
            "need >= 2 trims",
        ));
    }
    if !trims.iter().all(|(x, u)| all_finite(x) && all_finite(u)) {
        return Err(AmtcError::config(
            src,
            "trims",
            "non-finite",
            "trims must be finite",
        ));
    }
    if !(dt_s > 0.0 && dt_s.is_finite()) {
        return Err(AmtcError::config(
            src,
            "dt_s",
            dt_s,
            "must be finite and > 0",
        ));
    }
    if samples == 0 {
        return Err(AmtcError::config(src, "samples", 0, "must be >= 1"));
    }
    pert.validate()?;
    let heading: Vec<(State, Input)> = trims
        .iter()
        .map(|(x, u)| {
            let mut z = membership_vector(x);
            z[ix::X] = 0.0;
            z[ix::Y] = 0.0;
            (z, *u)
        })
        .collect();
    let n_seg = heading.len() - 1;
    let lim = *heli.limits();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let sym = |a: f64, rng: &mut ChaCha8Rng| a * (2.0 * rng.random::<f64>() - 1.0);
    let mut out = Vec::with_capacity(samples);
    for _ in 0..samples {
        let t = -pert.extension + (1.0 + 2.0 * pert.extension) * rng.random::<f64>();
        // piecewise-linear along the polyline, extrapolating the end segments
        let s = t * n_seg as f64;
        let seg = (s.floor().max(0.0) as usize).min(n_seg - 1);
        let w = s - seg as f64;
        let (x0, u0) = &heading[seg];
        let (x1, u1) = &heading[seg + 1];
        let mut x_h = x0 + (x1 - x0) * w;
        let mut u = u0 + (u1 - u0) * w;
        for i in 0..NX {
            x_h[i] += sym(pert.state_amplitude[i], &mut rng);
        }
        x_h[ix::X] = sym(pert.position_range_ft, &mut rng);
        x_h[ix::Y] = sym(pert.position_range_ft, &mut rng);
        x_h[ix::PSI] = 0.0;
        for i in 0..NU {
            u[i] += sym(pert.input_amplitude[i], &mut rng);
        }
        let u = lim.clamp(&u);
        let psi = sym(std::f64::consts::PI, &mut rng);
        let x = heading_to_ned(&x_h, psi);
        let mut veh = SimulatedVehicle::new(
            heli.clone(),
            x,
            u,
            WindModel::calm(),
            PlantConfig::default(),
        );
        let st = veh.step(&u, dt_s);
        if st.non_finite {
            return Err(AmtcError::Solver(format!(
                "apm training: plant step not finite at state {x:?}"
            )));
        }
        out.push(PlantSample {
            x,
            u,
            x_next: *veh.state(),
        });
    }
    Ok(out)
}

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
    dt_s: f64,
    offset: [f64; APM_N_IN],
    scale: [f64; APM_N_IN],
    delta_rms: State,
    fnn: Fnn,
    rls: FnnRls,
    training_error: f64,
    error_weight: f64,
    err_num: f64,
    err_den: f64,
    err_count: u64,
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
    fn fill_inputs(&self, z: &State, u: &Input, buf: &mut [f64; APM_N_IN]) {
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
    fn error_terms(&self, x_k: &State, u_k: &Input, x_k1: &State) -> Option<(f64, f64)> {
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
    fn validate(&self) -> Result<()> {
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
    config: AdaptConfig,
    sweep: LqSweep13x5,
    dx_d: Vec<State>,
    w: SMatrix<f64, NU, NU>,
    control_on: bool,
    plant_on: bool,
    frozen: Option<FreezeReason>,
    last_sweep_error: Option<LqStatus>,
    last: AdaptRecord,
    counters: AdaptCounters,
    phi: MatA,
    gamma: MatB,
    f_star: State,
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
            sweep: LqSweep13x5::new(config.horizon),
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
        })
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

    fn freeze(&mut self, r: FreezeReason) -> AdaptStatus {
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
        let df = f_star - z;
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

#[cfg(test)]
#[path = "apm_tests.rs"]
mod tests;

#[path = "apm_state.rs"]
mod state;
pub use state::*;
