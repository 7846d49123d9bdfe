//! The active control model (ACM) of a transition, SPEC §6, and the mode codes and labels.
//! See `transition.rs` for the blend it drives (normalization, fallback, training targets).
//!
//! - [`ActiveControlModel`]: an [`Fnn`] from the membership vector `z = T(x, x[ψ])` to
//!   `(g₁, g₂)`; `α = clamp((1 + g₂ − g₁)/2, 0, 1)` (the projection onto the simplex), with the
//!   membership-ratio fallback ([`AlphaSource`]); trained offline by RLS from zero, its
//!   covariance kept for the on-line adaptation of SPEC §7 step 7.
//! - Mode codes (logs, plots): mode `l` → `l`; transition `(i, j)`, `i < j` → `n + p(i, j)`
//!   with `p` the lexicographic index over `i < j` ([`pair_index`]), labels from [`code_labels`].

use crate::control::{membership_vector, Active, ModeMembership};
use crate::error::{AmtcError, Result};
use crate::learning::fnn::{Fnn, FnnRls, FnnStatus, PremiseConfig};
use crate::learning::rls::RlsStatus;
use crate::state::{State, NX};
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

    pub(super) fn validate(&self) -> Result<()> {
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
    pub(super) mode_i: ModeMembership,
    pub(super) mode_j: ModeMembership,
    pub(super) inputs: Vec<usize>,
    pub(super) offset: Vec<f64>,
    pub(super) scale: Vec<f64>,
    pub(super) fnn: Fnn,
    pub(super) rls: FnnRls,
    pub(super) training_rms: f64,
    pub(super) edge_band: f64,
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
    pub(super) fn fill_inputs(&self, z: &State, buf: &mut [f64; NX]) -> usize {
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
    pub(super) fn alpha_of_inputs(
        &self,
        inp: &[f64],
        fallback: impl FnOnce() -> f64,
    ) -> (f64, AlphaSource) {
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
