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

use crate::control::{
    membership_vector, tracking_error, Active, ControlStatus, Integrator, LocalController, MatKi,
    ModeMembership, ModeTransitionManager, VecXi,
};
use crate::error::{AmtcError, Result};
use crate::learning::fnn::{Fnn, FnnRls, FnnStatus, PremiseConfig};
use crate::learning::rls::RlsStatus;
use crate::state::{all_finite, ix, Input, MatK, State, NX};
use nalgebra::DMatrix;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

// ---------------------------------------------------------------------------------------
// Codes and labels
// ---------------------------------------------------------------------------------------

/// Number of unordered mode pairs, `n (n − 1) / 2`.
#[inline]
pub fn n_pairs(n_modes: usize) -> usize {
    n_modes * n_modes.saturating_sub(1) / 2
}

/// Index of the pair `(i, j)`, `i < j < n_modes`, in the lexicographic order
/// `0~1, 0~2, …, 0~(n−1), 1~2, …`; `None` unless `i < j < n_modes`.
#[inline]
pub fn pair_index(n_modes: usize, i: usize, j: usize) -> Option<usize> {
    if i < j && j < n_modes {
        // pairs before row i: Σ_{a<i} (n − 1 − a) = i (2n − i − 1) / 2
        Some(i * (2 * n_modes - i - 1) / 2 + (j - i - 1))
    } else {
        None
    }
}

/// Code of a selection: the mode index, or `n_modes + pair_index(i, j)` for a transition
/// (`usize::MAX` for a transition outside the mode set, which the manager never produces).
#[inline]
pub fn active_code(n_modes: usize, active: &Active) -> usize {
    match *active {
        Active::Mode(l) => l,
        Active::Transition { i, j, .. } => match pair_index(n_modes, i, j) {
            Some(p) => n_modes + p,
            None => usize::MAX,
        },
    }
}

/// Labels of the codes: the mode names, then `"a~b"` for every pair `a < b` in
/// [`pair_index`] order.
pub fn code_labels<S: AsRef<str>>(names: &[S]) -> Vec<String> {
    let n = names.len();
    let mut labels: Vec<String> = names.iter().map(|s| s.as_ref().to_string()).collect();
    for i in 0..n {
        for j in (i + 1)..n {
            labels.push(format!("{}~{}", names[i].as_ref(), names[j].as_ref()));
        }
    }
    labels
}

// ---------------------------------------------------------------------------------------
// Active control model
// ---------------------------------------------------------------------------------------

/// `μ_j/(μ_i + μ_j)` on a membership vector `z`, as `1/(1 + exp(e_j − e_i))` from the
/// exponents: defined (0 or 1, not 0/0) far from both centres; NaN only for a non-finite `z`
/// (or exponents that overflow to ∞ together).
#[inline]
pub fn membership_ratio(mode_i: &ModeMembership, mode_j: &ModeMembership, z: &State) -> f64 {
    let d = mode_j.exponent_of_vector(z) - mode_i.exponent_of_vector(z);
    1.0 / (1.0 + d.exp())
}

/// Where an [`ActiveControlModel::alpha`] value came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum AlphaSource {
    /// The FNN (projected onto the simplex).
    Fnn,
    /// The FNN's output or input was not finite: the membership ratio `μ_j/(μ_i + μ_j)`.
    MembershipRatio,
    /// Neither was finite (non-finite state): 0.5.
    Midpoint,
}

/// Offline training options of an [`ActiveControlModel`] (see the module docs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AcmTrainConfig {
    /// Points on the hypothetical transition trajectory (≥ 2 and ≥ the number of rules).
    pub samples: usize,
    /// The trajectory runs over `t ∈ [−extension, 1 + extension]` (fraction of the
    /// centre-to-centre segment, in [0, 1]).
    pub extension: f64,
    /// Premise placement (number of rules, k-means++ seed, widths).
    pub premise: PremiseConfig,
    /// Seeded uniform perturbation of each informative component, ±`jitter / s_r` (i.e. in
    /// units of the mode's deviation), to train off the segment too; 0 = on the segment.
    pub jitter: f64,
    /// RLS passes over the samples (λ = 1; one pass is the ridge fit).
    pub rls_passes: usize,
    /// Initial covariance `p0·I` of the RLS (ridge `1/p0`).
    pub p0: f64,
    /// Trace bound of the RLS covariance, as a multiple (≥ 1) of `n_regressors · p0`.
    pub max_trace_factor: f64,
    /// Forgetting factor set after training, for the on-line updates.
    pub lambda_online: f64,
}

impl AcmTrainConfig {
    /// Defaults: `samples` points, ±10 % extension, `n_rules` rules (seed `seed`, width 1.5 ×
    /// cluster spread), no jitter, one RLS pass with p0 = 1e4, trace factor 1, on-line λ = 0.995.
    pub fn new(samples: usize, n_rules: usize, seed: u64) -> Self {
        let mut premise = PremiseConfig::new(n_rules);
        premise.seed = seed;
        premise.width_factor = 1.5;
        AcmTrainConfig {
            samples,
            extension: 0.1,
            premise,
            jitter: 0.0,
            rls_passes: 1,
            p0: 1e4,
            max_trace_factor: 1.0,
            lambda_online: 0.995,
        }
    }

    fn validate(&self) -> Result<()> {
        let src = "acm training";
        let nr = self.premise.n_rules;
        if !(self.samples >= 2 && self.samples >= nr && nr >= 1) {
            return Err(AmtcError::config(
                src,
                "samples",
                self.samples,
                format!("need samples >= 2 and >= n_rules ({nr}), n_rules >= 1"),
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
        if !(self.jitter >= 0.0 && self.jitter.is_finite()) {
            return Err(AmtcError::config(
                src,
                "jitter",
                self.jitter,
                "must be finite and >= 0",
            ));
        }
        if self.rls_passes == 0 {
            return Err(AmtcError::config(src, "rls_passes", 0, "must be >= 1"));
        }
        if !(self.max_trace_factor >= 1.0 && self.max_trace_factor.is_finite()) {
            return Err(AmtcError::config(
                src,
                "max_trace_factor",
                self.max_trace_factor,
                "must be finite and >= 1",
            ));
        }
        // p0 and lambda_online are checked by Rls.
        Ok(())
    }
}

/// Serialized form of an [`ActiveControlModel`] (validated on load).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AcmData {
    /// Membership of mode i (α = 0).
    pub mode_i: ModeMembership,
    /// Membership of mode j (α = 1).
    pub mode_j: ModeMembership,
    /// Rows of the membership vector fed to the FNN, ascending.
    pub inputs: Vec<usize>,
    /// `c_r` per input (midpoint of the centres).
    pub offset: Vec<f64>,
    /// `s_r` per input (`max(σ_i, σ_j)`), > 0.
    pub scale: Vec<f64>,
    /// The net, 2 outputs `(g₁, g₂)`.
    pub fnn: Fnn,
    /// Its RLS (θ = the net's consequents, the covariance from training and adaptation).
    pub rls: FnnRls,
    /// RMS of `α − μ_j/(μ_i+μ_j)` over the training samples after training.
    pub training_rms: f64,
    /// Width, in membership, of the band inside the transition region next to each edge
    /// where α is shaped to 0 (edge with mode i) and 1 (edge with mode j), SPEC §6 blend
    /// continuity; 0 (the default): α unshaped (the paper's blend).
    #[serde(default)]
    pub edge_band: f64,
}

/// Active control model of a transition (i, j) (see the module docs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "AcmData", into = "AcmData")]
pub struct ActiveControlModel {
    mode_i: ModeMembership,
    mode_j: ModeMembership,
    inputs: Vec<usize>,
    offset: Vec<f64>,
    scale: Vec<f64>,
    fnn: Fnn,
    rls: FnnRls,
    training_rms: f64,
    edge_band: f64,
}

impl TryFrom<AcmData> for ActiveControlModel {
    type Error = AmtcError;
    fn try_from(d: AcmData) -> Result<Self> {
        let acm = ActiveControlModel {
            mode_i: d.mode_i,
            mode_j: d.mode_j,
            inputs: d.inputs,
            offset: d.offset,
            scale: d.scale,
            fnn: d.fnn,
            rls: d.rls,
            training_rms: d.training_rms,
            edge_band: d.edge_band,
        };
        acm.validate()?;
        Ok(acm)
    }
}

impl From<ActiveControlModel> for AcmData {
    fn from(a: ActiveControlModel) -> AcmData {
        AcmData {
            mode_i: a.mode_i,
            mode_j: a.mode_j,
            inputs: a.inputs,
            offset: a.offset,
            scale: a.scale,
            fnn: a.fnn,
            rls: a.rls,
            training_rms: a.training_rms,
            edge_band: a.edge_band,
        }
    }
}

impl ActiveControlModel {
    /// Train with [`AcmTrainConfig::new`]`(samples, n_rules, seed)`.
    ///
    /// # Errors
    /// As [`ActiveControlModel::train_with`].
    pub fn train(
        mode_i: &ModeMembership,
        mode_j: &ModeMembership,
        samples: usize,
        n_rules: usize,
        seed: u64,
    ) -> Result<Self> {
        Self::train_with(mode_i, mode_j, &AcmTrainConfig::new(samples, n_rules, seed))
    }

    /// Train offline on the hypothetical transition trajectory from the centre of mode i to
    /// the centre of mode j (module docs). α = 0 means mode i, α = 1 mode j.
    ///
    /// # Errors
    /// [`AmtcError::Config`]: a bad membership (source `acm mode_i`/`acm mode_j`), no row with
    /// nonzero Σ in either mode, a bad option (source `acm training`, or `fnn`/`rls` for the
    /// premise and RLS options). [`AmtcError::Solver`] if an RLS step is refused (non-finite).
    pub fn train_with(
        mode_i: &ModeMembership,
        mode_j: &ModeMembership,
        cfg: &AcmTrainConfig,
    ) -> Result<Self> {
        mode_i.validate("acm mode_i")?;
        mode_j.validate("acm mode_j")?;
        cfg.validate()?;
        let mut inputs = Vec::new();
        let mut offset = Vec::new();
        let mut scale = Vec::new();
        for r in 0..NX {
            let s = mode_i.sigma[r].max(mode_j.sigma[r]);
            if s > 0.0 {
                inputs.push(r);
                offset.push(0.5 * (mode_i.m[r] + mode_j.m[r]));
                scale.push(s);
            }
        }
        if inputs.is_empty() {
            return Err(AmtcError::config(
                "acm",
                "sigma",
                "0",
                "both modes have Σ = 0 everywhere: nothing tells them apart",
            ));
        }
        let n_in = inputs.len();
        let ns = cfg.samples;
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.premise.seed ^ 0x6163_6d5f_6a69_7474);
        let mut x_data = DMatrix::<f64>::zeros(ns, n_in);
        let mut y_data = DMatrix::<f64>::zeros(ns, 2);
        for k in 0..ns {
            let t = -cfg.extension + (1.0 + 2.0 * cfg.extension) * k as f64 / (ns - 1) as f64;
            let mut z = mode_i.m + (mode_j.m - mode_i.m) * t;
            if cfg.jitter > 0.0 {
                for (c, &r) in inputs.iter().enumerate() {
                    z[r] += cfg.jitter / scale[c] * (2.0 * rng.random::<f64>() - 1.0);
                }
            }
            for (c, &r) in inputs.iter().enumerate() {
                x_data[(k, c)] = scale[c] * (z[r] - offset[c]);
            }
            let a = membership_ratio(mode_i, mode_j, &z);
            y_data[(k, 0)] = 1.0 - a;
            y_data[(k, 1)] = a;
        }
        if !y_data.iter().all(|v| v.is_finite()) {
            return Err(AmtcError::Solver(
                "acm training: non-finite membership ratio on the trajectory".into(),
            ));
        }
        let mut fnn = Fnn::from_data(&x_data, 2, &cfg.premise)?;
        let max_trace = cfg.max_trace_factor * fnn.n_regressors() as f64 * cfg.p0;
        let mut rls = FnnRls::new(&fnn, 1.0, cfg.p0, max_trace)?;
        let mut xi = vec![0.0; n_in];
        for _ in 0..cfg.rls_passes {
            for k in 0..ns {
                xi.iter_mut()
                    .enumerate()
                    .for_each(|(c, v)| *v = x_data[(k, c)]);
                let y = [y_data[(k, 0)], y_data[(k, 1)]];
                let st = rls.update(&mut fnn, &xi, &y);
                if !st.applied() {
                    return Err(AmtcError::Solver(format!(
                        "acm training: RLS refused sample {k} ({st:?})"
                    )));
                }
            }
        }
        rls.rls.set_lambda(cfg.lambda_online)?;
        let mut acm = ActiveControlModel {
            mode_i: mode_i.clone(),
            mode_j: mode_j.clone(),
            inputs,
            offset,
            scale,
            fnn,
            rls,
            training_rms: 0.0,
            edge_band: 0.0,
        };
        let mut sq = 0.0;
        for k in 0..ns {
            xi.iter_mut()
                .enumerate()
                .for_each(|(c, v)| *v = x_data[(k, c)]);
            let (a, _) = acm.alpha_of_inputs(&xi, || f64::NAN);
            sq += (a - y_data[(k, 1)]).powi(2);
        }
        acm.training_rms = (sq / ns as f64).sqrt();
        acm.validate()?;
        Ok(acm)
    }

    /// Check the shapes and values (use after building by hand; run on deserializing).
    ///
    /// # Errors
    /// [`AmtcError::Config`] (source `acm`) naming the inconsistent field.
    pub fn validate(&self) -> Result<()> {
        self.mode_i.validate("acm mode_i")?;
        self.mode_j.validate("acm mode_j")?;
        let n = self.inputs.len();
        if n == 0 || n > NX || self.offset.len() != n || self.scale.len() != n {
            return Err(AmtcError::config(
                "acm",
                "inputs",
                format!(
                    "{n} inputs, {} offsets, {} scales",
                    self.offset.len(),
                    self.scale.len()
                ),
                format!("need 1..={NX} inputs and one offset and scale each"),
            ));
        }
        if !self.inputs.windows(2).all(|w| w[0] < w[1]) || self.inputs.iter().any(|&r| r >= NX) {
            return Err(AmtcError::config(
                "acm",
                "inputs",
                format!("{:?}", self.inputs),
                format!("must be ascending state rows < {NX}"),
            ));
        }
        if !self.offset.iter().all(|v| v.is_finite()) {
            return Err(AmtcError::config(
                "acm",
                "offset",
                "non-finite",
                "must be finite",
            ));
        }
        if !self.scale.iter().all(|v| *v > 0.0 && v.is_finite()) {
            return Err(AmtcError::config(
                "acm",
                "scale",
                "<= 0 or non-finite",
                "must be finite and > 0",
            ));
        }
        if self.fnn.n_in() != n || self.fnn.n_out() != 2 {
            return Err(AmtcError::config(
                "acm",
                "fnn",
                format!("{} in, {} out", self.fnn.n_in(), self.fnn.n_out()),
                format!("need {n} inputs and 2 outputs"),
            ));
        }
        let r = &self.rls.rls;
        if r.n_regressors() != self.fnn.n_regressors() || r.n_outputs() != 2 {
            return Err(AmtcError::config(
                "acm",
                "rls",
                format!("{} x {}", r.n_regressors(), r.n_outputs()),
                format!(
                    "need {} x 2 (the net's consequents)",
                    self.fnn.n_regressors()
                ),
            ));
        }
        if !(self.edge_band >= 0.0 && self.edge_band < 0.5) {
            return Err(AmtcError::config(
                "acm",
                "edge_band",
                self.edge_band,
                "must be in [0, 0.5)",
            ));
        }
        if r.theta() != self.fnn.consequents() {
            return Err(AmtcError::config(
                "acm",
                "rls.theta",
                "differs",
                "must equal the net's consequents",
            ));
        }
        Ok(())
    }

    /// The edge band (see [`AcmData::edge_band`]).
    pub fn edge_band(&self) -> f64 {
        self.edge_band
    }

    /// Set the edge band (see [`AcmData::edge_band`]).
    ///
    /// # Errors
    /// [`AmtcError::Config`] unless `band` is in [0, 0.5) (NaN fails); the model unchanged.
    pub fn set_edge_band(&mut self, band: f64) -> Result<()> {
        if !(0.0..0.5).contains(&band) {
            return Err(AmtcError::config(
                "acm",
                "edge_band",
                band,
                "must be in [0, 0.5)",
            ));
        }
        self.edge_band = band;
        Ok(())
    }

    /// α shaped toward the transition region's edges (SPEC §6): with `w(μ)` a smoothstep
    /// from 0 at `μ = 0.5 − band` to 1 at `μ = 0.5` (the edge of the mode's region),
    /// `α' = w(μ_j) + (1 − w(μ_i) − w(μ_j)) α`: exactly 0 where the region meets mode i,
    /// 1 where it meets mode j, α itself away from the edges, always in [0, 1]. With a zero
    /// band `alpha` is returned unchanged. Non-finite μ leaves α unshaped.
    #[inline]
    pub fn shape_alpha(&self, alpha: f64, mu_i: f64, mu_j: f64) -> f64 {
        let b = self.edge_band;
        if !(b > 0.0) || !mu_i.is_finite() || !mu_j.is_finite() {
            return alpha;
        }
        let w = |mu: f64| {
            let s = ((mu - (0.5 - b)) / b).clamp(0.0, 1.0);
            s * s * (3.0 - 2.0 * s)
        };
        let (wi, wj) = (w(mu_i), w(mu_j));
        let tot = wi + wj;
        let (wi, wj) = if tot > 1.0 {
            (wi / tot, wj / tot)
        } else {
            (wi, wj)
        };
        (wj + (1.0 - wi - wj) * alpha).clamp(0.0, 1.0)
    }

    /// `1 − w(μ_i) − w(μ_j)` of [`Self::shape_alpha`]: 0 at the transition's edges, 1 away
    /// from them (1 with a zero band or non-finite μ).
    #[inline]
    pub fn edge_weight(&self, mu_i: f64, mu_j: f64) -> f64 {
        let b = self.edge_band;
        if !(b > 0.0) || !mu_i.is_finite() || !mu_j.is_finite() {
            return 1.0;
        }
        let w = |mu: f64| {
            let s = ((mu - (0.5 - b)) / b).clamp(0.0, 1.0);
            s * s * (3.0 - 2.0 * s)
        };
        (1.0 - w(mu_i) - w(mu_j)).clamp(0.0, 1.0)
    }

    /// Membership of mode i (α = 0).
    pub fn mode_i(&self) -> &ModeMembership {
        &self.mode_i
    }
    /// Membership of mode j (α = 1).
    pub fn mode_j(&self) -> &ModeMembership {
        &self.mode_j
    }
    /// Rows of the membership vector the net sees.
    pub fn inputs(&self) -> &[usize] {
        &self.inputs
    }
    /// The net.
    pub fn fnn(&self) -> &Fnn {
        &self.fnn
    }
    /// The net's RLS (counters, covariance).
    pub fn rls(&self) -> &FnnRls {
        &self.rls
    }
    /// RMS of `α − μ_j/(μ_i+μ_j)` over the training samples.
    pub fn training_rms(&self) -> f64 {
        self.training_rms
    }
    /// Set the forgetting factor of the on-line updates.
    ///
    /// # Errors
    /// [`AmtcError::Config`] unless λ ∈ (0, 1].
    pub fn set_forgetting(&mut self, lambda: f64) -> Result<()> {
        self.rls.rls.set_lambda(lambda)
    }

    /// Fill `buf` with the net's input for membership vector `z`; returns the input length.
    #[inline]
    fn fill_inputs(&self, z: &State, buf: &mut [f64; NX]) -> usize {
        let mut n = 0;
        for (((b, &r), &s), &c) in buf
            .iter_mut()
            .zip(&self.inputs)
            .zip(&self.scale)
            .zip(&self.offset)
        {
            *b = s * (z.get(r).copied().unwrap_or(f64::NAN) - c);
            n += 1;
        }
        n
    }

    /// α from the net at its (scaled) input; when the net's output is not finite, the
    /// `fallback` ratio, or 0.5 when that is not finite either.
    #[inline]
    fn alpha_of_inputs(&self, inp: &[f64], fallback: impl FnOnce() -> f64) -> (f64, AlphaSource) {
        let mut g = [0.0; 2];
        if self.fnn.eval(inp, &mut g) == FnnStatus::Ok {
            let a = 0.5 * (1.0 + g[1] - g[0]);
            if a.is_finite() {
                return (a.clamp(0.0, 1.0), AlphaSource::Fnn);
            }
        }
        let ratio = fallback();
        if ratio.is_finite() {
            (ratio.clamp(0.0, 1.0), AlphaSource::MembershipRatio)
        } else {
            (0.5, AlphaSource::Midpoint)
        }
    }

    /// Blending gain α ∈ [0, 1] (weight of mode j) at membership vector `z`, and its source.
    /// Always finite. Allocation-free.
    #[inline]
    pub fn alpha_of_vector(&self, z: &State) -> (f64, AlphaSource) {
        let mut buf = [0.0; NX];
        let n = self.fill_inputs(z, &mut buf);
        let inp = buf.get(..n).unwrap_or(&[]);
        self.alpha_of_inputs(inp, || membership_ratio(&self.mode_i, &self.mode_j, z))
    }

    /// Blending gain α ∈ [0, 1] at vehicle state `x` (NED): `alpha_of_vector(membership_vector(x))`.
    /// Always finite. Allocation-free.
    #[inline]
    pub fn alpha(&self, x: &State) -> f64 {
        self.alpha_of_vector(&membership_vector(x)).0
    }

    /// The net's consequent parameters, column-major (what an ACM update message carries).
    pub fn consequents(&self) -> &[f64] {
        self.fnn.consequents().as_slice()
    }

    /// Replace the consequents (column-major, the shape of [`Self::consequents`]) with those
    /// of an adapted copy of this ACM (the adaptation mechanism's ACM update, SPEC §1);
    /// the RLS estimate follows. Allocation-free.
    ///
    /// # Errors
    /// [`AmtcError::Config`]: wrong length or a non-finite element (the model unchanged).
    pub fn set_consequents(&mut self, theta: &[f64]) -> Result<()> {
        self.fnn.set_consequents_slice(theta)?;
        self.rls.rls.set_theta(self.fnn.consequents())
    }

    /// One on-line RLS step of the net toward `[1 − α, α]` at state `x` (NED), SPEC §7 step 7.
    /// A finite `alpha_target` is clipped to [0, 1]; a non-finite one, or a non-finite state,
    /// is refused (`RejectedNonFinite`, the model unchanged). Allocation-free.
    pub fn rls_update(&mut self, x: &State, alpha_target: f64) -> RlsStatus {
        self.rls_update_vector(&membership_vector(x), alpha_target)
    }

    /// As [`ActiveControlModel::rls_update`] on a membership vector `z`.
    pub fn rls_update_vector(&mut self, z: &State, alpha_target: f64) -> RlsStatus {
        // a non-finite target goes to the RLS as NaN, which refuses and counts it
        let a = if alpha_target.is_finite() {
            alpha_target.clamp(0.0, 1.0)
        } else {
            f64::NAN
        };
        let mut buf = [0.0; NX];
        let n = self.fill_inputs(z, &mut buf);
        let inp = buf.get(..n).unwrap_or(&[]);
        self.rls.update(&mut self.fnn, inp, &[1.0 - a, a])
    }
}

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
    controllers: Vec<LocalController>,
    manager: ModeTransitionManager,
    /// One slot per pair, in [`pair_index`] order.
    acms: Vec<Option<ActiveControlModel>>,
    last_mode: usize,
    last_code: usize,
    counters: MtcCounters,
    /// Integral action, one ξ shared by every mode and blend (None: off).
    integrator: Option<Integrator>,
    /// The adaptation's bounded residual per pair (SPEC §7 step 8), added to the blend.
    residual: Vec<Input>,
    /// Pair of the last step's transition (a new passage starts with a zero residual).
    last_pair: Option<usize>,
}

/// `u = K e + u_trim`, or `K e + K_I ξ + u_trim` when `xi` is given.
#[inline]
fn local_u(c: &LocalController, e: &State, xi: Option<&VecXi>, u: &mut Input) -> ControlStatus {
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

    fn non_finite(&mut self, u: &mut Input) -> MtcOutput {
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
fn map_status(s: ControlStatus, ok: MtcStatus) -> MtcStatus {
    match s {
        ControlStatus::Ok => ok,
        ControlStatus::NonFinite => MtcStatus::NonFinite,
    }
}

// ---------------------------------------------------------------------------------------
// Gain-scheduled baseline
// ---------------------------------------------------------------------------------------

/// The gains and trims a [`GainScheduledController`] uses at one forward speed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Schedule {
    /// `K(v)`.
    pub k: MatK,
    /// `u_trim(v)`.
    pub u_trim: Input,
    /// `K_I(v)`.
    pub k_i: MatKi,
    /// `x_trim(v)`.
    pub x_trim: State,
    /// Design index (constructor order) of the lower neighbour.
    pub lower: usize,
    /// Design index of the upper neighbour (= `lower` when clamped at an end).
    pub upper: usize,
    /// Interpolation weight of `upper`, in [0, 1].
    pub weight: f64,
    /// Design index of the nearest design (`lower` on a tie).
    pub nearest: usize,
}

/// Classical gain-scheduled LQR: the local designs sorted by trim forward speed
/// `x_trim[VX]` (trimmed at ψ = 0, so the heading-frame forward speed), scheduled on the
/// vehicle's heading-frame forward speed `v = membership_vector(x)[VX]`; `K`, `u_trim` and
/// `x_trim` are linear in `v` between the two neighbouring designs and held at the end
/// designs beyond them; `u = K(v) e + u_trim(v)` with `e = tracking_error(x, x_d)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GainScheduledController {
    /// Designs, ascending trim speed.
    designs: Vec<LocalController>,
    /// Constructor index of each sorted design (the code reported).
    index: Vec<usize>,
    /// Integral action (None: off).
    #[serde(default)]
    integrator: Option<Integrator>,
}

impl GainScheduledController {
    /// Build from local designs in any order (codes refer to this order).
    ///
    /// # Errors
    /// [`AmtcError::Config`] (source `gain schedule`): no designs, a bad controller, or two
    /// designs with the same trim speed.
    pub fn new(designs: Vec<LocalController>) -> Result<Self> {
        if designs.is_empty() {
            return Err(AmtcError::config(
                "gain schedule",
                "modes",
                "[]",
                "at least one design is required",
            ));
        }
        for c in &designs {
            c.validate()?;
        }
        let mut order: Vec<usize> = (0..designs.len()).collect();
        order.sort_by(|&a, &b| designs[a].x_trim[ix::VX].total_cmp(&designs[b].x_trim[ix::VX]));
        for w in order.windows(2) {
            let (a, b) = (&designs[w[0]], &designs[w[1]]);
            if a.x_trim[ix::VX] >= b.x_trim[ix::VX] {
                return Err(AmtcError::config(
                    "gain schedule",
                    "x_trim[6]",
                    format!("{} & {}", a.name, b.name),
                    "two designs with the same trim speed",
                ));
            }
        }
        let sorted = order.iter().map(|&k| designs[k].clone()).collect();
        Ok(GainScheduledController {
            designs: sorted,
            index: order,
            integrator: None,
        })
    }

    /// Switch integral action on (ξ = 0), `K_I` scheduled like `K`.
    pub fn set_integrator(&mut self, integrator: Integrator) {
        self.integrator = Some(integrator);
    }

    /// The integrator, when integral action is on.
    pub fn integrator(&self) -> Option<&Integrator> {
        self.integrator.as_ref()
    }

    /// The designs, ascending trim speed.
    pub fn designs(&self) -> &[LocalController] {
        &self.designs
    }
    /// Trim speed of sorted design `k`, ft/s.
    fn speed(&self, k: usize) -> f64 {
        self.designs
            .get(k)
            .map(|d| d.x_trim[ix::VX])
            .unwrap_or(f64::NAN)
    }

    /// Gains and trims at forward speed `speed_ft_s` (a NaN speed gives the slowest design).
    /// Allocation-free.
    pub fn schedule(&self, speed_ft_s: f64) -> Schedule {
        let n = self.designs.len();
        let last = n.saturating_sub(1);
        // find the segment [lo, lo+1] holding v; clamped ends have weight 0
        let (lo, hi, w) = if speed_ft_s.is_nan() || speed_ft_s <= self.speed(0) {
            (0, 0, 0.0)
        } else if speed_ft_s >= self.speed(last) {
            (last, last, 0.0)
        } else {
            let mut lo = 0;
            while lo + 1 < last && speed_ft_s >= self.speed(lo + 1) {
                lo += 1;
            }
            let (s0, s1) = (self.speed(lo), self.speed(lo + 1));
            (lo, lo + 1, ((speed_ft_s - s0) / (s1 - s0)).clamp(0.0, 1.0))
        };
        let orig = |k: usize| self.index.get(k).copied().unwrap_or(0);
        let nearest = if w <= 0.5 { lo } else { hi };
        let (Some(a), Some(b)) = (self.designs.get(lo), self.designs.get(hi)) else {
            // unreachable: the constructor refuses an empty design list
            return Schedule {
                k: MatK::zeros(),
                k_i: MatKi::zeros(),
                u_trim: Input::zeros(),
                x_trim: State::zeros(),
                lower: 0,
                upper: 0,
                weight: 0.0,
                nearest: 0,
            };
        };
        let (k, u_trim, x_trim, k_i) = if w == 0.0 {
            (a.k, a.u_trim, a.x_trim, a.k_i)
        } else {
            (
                a.k * (1.0 - w) + b.k * w,
                a.u_trim * (1.0 - w) + b.u_trim * w,
                a.x_trim * (1.0 - w) + b.x_trim * w,
                a.k_i * (1.0 - w) + b.k_i * w,
            )
        };
        Schedule {
            k,
            k_i,
            u_trim,
            x_trim,
            lower: orig(lo),
            upper: orig(hi),
            weight: w,
            nearest: orig(nearest),
        }
    }

    /// `u = K(v) e + u_trim(v)`; returns the nearest design's index (constructor order) and
    /// the status. A non-finite state, set point or result gives `u = u_trim(v)` (the slowest
    /// design's if `v` itself is not finite) and [`ControlStatus::NonFinite`]. Allocation-free.
    pub fn compute(&mut self, x: &State, x_d: &State, u: &mut Input) -> (usize, ControlStatus) {
        let v = membership_vector(x)[ix::VX];
        let s = self.schedule(v);
        if !(all_finite(x) && all_finite(x_d)) {
            *u = s.u_trim;
            return (s.nearest, ControlStatus::NonFinite);
        }
        if let Some(int) = self.integrator.as_mut() {
            let e = tracking_error(x, x_d);
            let out = s.k * e + s.k_i * int.xi() + s.u_trim;
            if all_finite(&out) {
                *u = out;
                int.update(&e, u);
                return (s.nearest, ControlStatus::Ok);
            }
            *u = s.u_trim;
            return (s.nearest, ControlStatus::NonFinite);
        }
        let out = s.k * tracking_error(x, x_d) + s.u_trim;
        if all_finite(&out) {
            *u = out;
            (s.nearest, ControlStatus::Ok)
        } else {
            *u = s.u_trim;
            (s.nearest, ControlStatus::NonFinite)
        }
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
    manager: crate::control::ManagerState,
    /// One slot per pair ([`pair_index`] order): the ACM's consequents, column-major.
    consequents: Vec<Option<Vec<f64>>>,
    last_mode: usize,
    last_code: usize,
    counters: MtcCounters,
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

#[path = "transition_state.rs"]
mod state;
