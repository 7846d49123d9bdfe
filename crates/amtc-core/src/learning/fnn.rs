//! First-order Takagi–Sugeno fuzzy neural network (FNN), SPEC §7: the active plant model
//! (`FNN(x, u) ≈ x(k+1)` or its increment) and the active control model (blending gains).
//!
//! Rule r has a Gaussian membership per input (centre `c_rj`, width `σ_rj`) and a linear
//! consequent per output: `f_rk(x) = a_rk0 + Σ_j a_rkj x_j`. Firing `w_r = Π_j exp(−(x_j −
//! c_rj)²/(2σ_rj²))` is computed in the log domain and normalized with a log-sum-exp shift,
//! `w̄_r = exp(ℓ_r − max ℓ) / Σ_s exp(ℓ_s − max ℓ)`, so the sum is ≥ 1 and absurd inputs still
//! give finite outputs (the nearest rule, in the scaled distance, takes over). Output
//! `y_k = Σ_r w̄_r f_rk(x)`.
//!
//! Linear in the consequents: `y = Θᵀ φ(x)` with `φ = [w̄_1, w̄_1 x, …, w̄_R, w̄_R x]` (R·(n_in+1))
//! and Θ (R·(n_in+1) × n_out), row `r·(n_in+1)` holding `a_r·0` and row `r·(n_in+1)+1+j`
//! holding `a_r·j`: so [`Rls`] trains Θ (per sample, [`FnnRls`]) and least squares fits it
//! in batch ([`Fnn::train_batch`]). Premises are fixed from data ([`Fnn::from_data`]).
//!
//! Evaluation needs no heap scratch: `eval`, `regressor` and `jacobian` take `&self` and
//! allocate nothing (`jacobian` computes the firing strengths once per call, on the stack).

use crate::error::{AmtcError, Result};
use crate::learning::rls::{Rls, RlsStatus};
use nalgebra::{DMatrix, Dim, Matrix, StorageMut};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Largest number of rules, inputs and outputs for which [`Fnn::jacobian`] holds the
/// firing strengths on the stack (larger nets take a slower path).
pub const JAC_STACK: usize = 64;
/// Largest rules × outputs for which [`Fnn::jacobian`] holds the consequents on the stack.
pub const JAC_STACK_CONSEQUENTS: usize = 512;

/// Scaled distances are clamped here before squaring so ℓ never overflows to −∞.
const D_CLAMP: f64 = 1e150;

/// Outcome of an evaluation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[must_use]
pub enum FnnStatus {
    /// Output written.
    Ok,
    /// Input or output has the wrong size; output untouched.
    DimensionMismatch,
    /// The input has a non-finite element; output untouched.
    NonFiniteInput,
}

/// How [`Fnn::from_data`] places the premises.
///
/// k-means++ (seeded, deterministic) on the inputs scaled by their standard deviation over
/// the data, then Lloyd iterations; centres are the cluster means. Width of rule r along
/// input j: `max(width_factor · std_rj, min_width_frac · std_j)` where `std_rj` is the spread
/// of the cluster's points and `std_j` the data's; an input constant over the data gets
/// `constant_width` for every rule (it then cancels in the normalization).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PremiseConfig {
    /// Number of rules R.
    pub n_rules: usize,
    /// Seed of the k-means++ initialization.
    pub seed: u64,
    /// Maximum Lloyd iterations.
    pub max_iter: usize,
    /// Width = this × cluster spread.
    pub width_factor: f64,
    /// Floor on the width, as a fraction of the input's spread over all data.
    pub min_width_frac: f64,
    /// Width used for inputs that are constant over the data.
    pub constant_width: f64,
}

impl PremiseConfig {
    /// Defaults for `n_rules` rules: seed 0, 100 iterations, width = 1.0 × spread, floor
    /// 0.05 × data spread, constant inputs width 1.0.
    pub fn new(n_rules: usize) -> Self {
        PremiseConfig {
            n_rules,
            seed: 0,
            max_iter: 100,
            width_factor: 1.0,
            min_width_frac: 0.05,
            constant_width: 1.0,
        }
    }
}

/// Serialized form of an [`Fnn`] (validated on load).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FnnData {
    /// Centres, R × n_in.
    pub centres: DMatrix<f64>,
    /// Widths σ, R × n_in, > 0.
    pub widths: DMatrix<f64>,
    /// Consequents Θ, R·(n_in+1) × n_out.
    pub consequents: DMatrix<f64>,
}

/// First-order Takagi–Sugeno FNN (see the module docs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "FnnData", into = "FnnData")]
pub struct Fnn {
    centres: DMatrix<f64>,
    /// 1/σ, stored for the hot path.
    inv_width: DMatrix<f64>,
    widths: DMatrix<f64>,
    consequents: DMatrix<f64>,
}

impl TryFrom<FnnData> for Fnn {
    type Error = AmtcError;
    fn try_from(d: FnnData) -> Result<Fnn> {
        let mut f = Fnn::new(d.centres, d.widths, 1)?;
        f.set_consequents(&d.consequents)?;
        Ok(f)
    }
}

impl From<Fnn> for FnnData {
    fn from(f: Fnn) -> FnnData {
        FnnData {
            centres: f.centres,
            widths: f.widths,
            consequents: f.consequents,
        }
    }
}

impl Fnn {
    /// An FNN with the given premises (R × n_in each) and zero consequents for `n_out` outputs.
    ///
    /// # Errors
    /// [`AmtcError::Config`] (source `fnn`): empty or mismatched shapes, non-finite centres,
    /// widths not finite and > 0, `n_out` = 0.
    pub fn new(centres: DMatrix<f64>, widths: DMatrix<f64>, n_out: usize) -> Result<Fnn> {
        let (r, n) = centres.shape();
        if r == 0 || n == 0 || n_out == 0 {
            return Err(AmtcError::config(
                "fnn",
                "centres",
                format!("{r}x{n}, n_out {n_out}"),
                "need >= 1 rule, input and output",
            ));
        }
        if widths.shape() != (r, n) {
            return Err(AmtcError::config(
                "fnn",
                "widths",
                format!("{:?}", widths.shape()),
                format!("shape must be {:?}", (r, n)),
            ));
        }
        if let Some(v) = centres.iter().find(|v| !v.is_finite()) {
            return Err(AmtcError::config("fnn", "centres", v, "must be finite"));
        }
        if let Some(v) = widths.iter().find(|v| !(**v > 0.0 && v.is_finite())) {
            return Err(AmtcError::config(
                "fnn",
                "widths",
                v,
                "must be finite and > 0",
            ));
        }
        let inv_width = widths.map(|s| 1.0 / s);
        if let Some(v) = inv_width
            .iter()
            .find(|v| !((**v) * (**v) > 0.0 && (v.powi(2)).is_finite()))
        {
            return Err(AmtcError::config(
                "fnn",
                "widths",
                1.0 / v,
                "1/width^2 must be finite and > 0",
            ));
        }
        Ok(Fnn {
            centres,
            inv_width,
            widths,
            consequents: DMatrix::zeros(r * (n + 1), n_out),
        })
    }

    /// Number of inputs.
    pub fn n_in(&self) -> usize {
        self.centres.ncols()
    }
    /// Number of outputs.
    pub fn n_out(&self) -> usize {
        self.consequents.ncols()
    }
    /// Number of rules R.
    pub fn n_rules(&self) -> usize {
        self.centres.nrows()
    }
    /// Length of the regressor, R·(n_in+1).
    pub fn n_regressors(&self) -> usize {
        self.consequents.nrows()
    }
    /// Centres (R × n_in).
    pub fn centres(&self) -> &DMatrix<f64> {
        &self.centres
    }
    /// Widths σ (R × n_in).
    pub fn widths(&self) -> &DMatrix<f64> {
        &self.widths
    }
    /// Consequents Θ (R·(n_in+1) × n_out), `y = Θᵀ φ`.
    pub fn consequents(&self) -> &DMatrix<f64> {
        &self.consequents
    }

    /// Set the consequents (the number of outputs follows Θ's columns).
    ///
    /// # Errors
    /// [`AmtcError::Config`]: wrong number of rows, no columns, or a non-finite element.
    pub fn set_consequents(&mut self, theta: &DMatrix<f64>) -> Result<()> {
        if theta.nrows() != self.n_regressors() || theta.ncols() == 0 {
            return Err(AmtcError::config(
                "fnn",
                "consequents",
                format!("{:?}", theta.shape()),
                format!("need {} rows and >= 1 column", self.n_regressors()),
            ));
        }
        if !theta.iter().all(|v| v.is_finite()) {
            return Err(AmtcError::config(
                "fnn",
                "consequents",
                "non-finite",
                "must be finite",
            ));
        }
        if theta.shape() == self.consequents.shape() {
            self.consequents.copy_from(theta);
        } else {
            self.consequents = theta.clone();
        }
        Ok(())
    }

    /// Overwrite the consequents from a column-major slice of the same shape (an update
    /// received as a message); allocation-free.
    ///
    /// # Errors
    /// [`AmtcError::Config`]: wrong length or a non-finite element (the net unchanged).
    pub fn set_consequents_slice(&mut self, theta: &[f64]) -> Result<()> {
        if theta.len() != self.consequents.len() {
            return Err(AmtcError::config(
                "fnn",
                "consequents",
                theta.len(),
                format!("need {} elements", self.consequents.len()),
            ));
        }
        if !theta.iter().all(|v| v.is_finite()) {
            return Err(AmtcError::config(
                "fnn",
                "consequents",
                "non-finite",
                "must be finite",
            ));
        }
        self.consequents.as_mut_slice().copy_from_slice(theta);
        Ok(())
    }

    /// Log firing strength ℓ_r(x) = −½ Σ_j (x_j − c_rj)²/σ_rj².
    #[inline]
    fn log_firing(&self, r: usize, x: &[f64]) -> f64 {
        let mut s = 0.0;
        for (j, xj) in x.iter().enumerate() {
            let d = ((xj - self.centres[(r, j)]) * self.inv_width[(r, j)]).clamp(-D_CLAMP, D_CLAMP);
            s += d * d;
        }
        -0.5 * s
    }

    #[inline]
    fn max_log_firing(&self, x: &[f64]) -> f64 {
        (0..self.n_rules())
            .map(|r| self.log_firing(r, x))
            .fold(f64::NEG_INFINITY, f64::max)
    }

    /// Consequent f_rk(x).
    #[inline]
    fn consequent(&self, r: usize, k: usize, x: &[f64]) -> f64 {
        let base = r * (self.n_in() + 1);
        let col = self.consequents.column(k);
        let mut f = col[base];
        for (j, xj) in x.iter().enumerate() {
            f += col[base + 1 + j] * xj;
        }
        f
    }

    fn check_input(&self, x: &[f64]) -> FnnStatus {
        if x.len() != self.n_in() {
            FnnStatus::DimensionMismatch
        } else if !x.iter().all(|v| v.is_finite()) {
            FnnStatus::NonFiniteInput
        } else {
            FnnStatus::Ok
        }
    }

    /// Outputs `y` (n_out) at `x` (n_in). Allocation-free.
    pub fn eval(&self, x: &[f64], y: &mut [f64]) -> FnnStatus {
        let st = self.check_input(x);
        if st != FnnStatus::Ok {
            return st;
        }
        if y.len() != self.n_out() {
            return FnnStatus::DimensionMismatch;
        }
        let lmax = self.max_log_firing(x);
        y.iter_mut().for_each(|v| *v = 0.0);
        let mut sum = 0.0;
        for r in 0..self.n_rules() {
            let w = (self.log_firing(r, x) - lmax).exp();
            sum += w;
            for (k, yk) in y.iter_mut().enumerate() {
                *yk += w * self.consequent(r, k, x);
            }
        }
        y.iter_mut().for_each(|v| *v /= sum);
        FnnStatus::Ok
    }

    /// Normalized firing strengths `w̄` (R) at `x`. Allocation-free.
    pub fn firing(&self, x: &[f64], wbar: &mut [f64]) -> FnnStatus {
        let st = self.check_input(x);
        if st != FnnStatus::Ok {
            return st;
        }
        if wbar.len() != self.n_rules() {
            return FnnStatus::DimensionMismatch;
        }
        let lmax = self.max_log_firing(x);
        for (r, w) in wbar.iter_mut().enumerate() {
            *w = (self.log_firing(r, x) - lmax).exp();
        }
        let sum: f64 = wbar.iter().sum();
        wbar.iter_mut().for_each(|w| *w /= sum);
        FnnStatus::Ok
    }

    /// Regressor `φ(x)` (R·(n_in+1)) with `y = Θᵀ φ`. Allocation-free.
    pub fn regressor(&self, x: &[f64], phi: &mut [f64]) -> FnnStatus {
        let st = self.check_input(x);
        if st != FnnStatus::Ok {
            return st;
        }
        if phi.len() != self.n_regressors() {
            return FnnStatus::DimensionMismatch;
        }
        let n = self.n_in();
        let lmax = self.max_log_firing(x);
        let mut sum = 0.0;
        for r in 0..self.n_rules() {
            let w = (self.log_firing(r, x) - lmax).exp();
            sum += w;
            let base = r * (n + 1);
            phi[base] = w;
            for (j, xj) in x.iter().enumerate() {
                phi[base + 1 + j] = w * xj;
            }
        }
        phi.iter_mut().for_each(|v| *v /= sum);
        FnnStatus::Ok
    }

    /// Analytic Jacobian `∂y/∂x` (n_out × n_in) into `jac` (any nalgebra matrix of that
    /// shape, e.g. `SMatrix<f64, 13, 18>`), including the dependence of the normalized
    /// firing strengths on x:
    /// `J_kj = Σ_r w̄_r [a_rkj + (f_rk − y_k) ∂ℓ_r/∂x_j]`, `∂ℓ_r/∂x_j = −(x_j − c_rj)/σ_rj²`.
    /// Allocation-free: the firing strengths are computed once per call into a stack
    /// buffer (nets of up to [`JAC_STACK`] rules, inputs and outputs and
    /// [`JAC_STACK_CONSEQUENTS`] rules × outputs; larger ones take a slower path that
    /// recomputes them per output). Both paths sum each element in the
    /// same order and give the same bits.
    pub fn jacobian<R: Dim, C: Dim, S: StorageMut<f64, R, C>>(
        &self,
        x: &[f64],
        jac: &mut Matrix<f64, R, C, S>,
    ) -> FnnStatus {
        let st = self.check_input(x);
        if st != FnnStatus::Ok {
            return st;
        }
        let (n, m) = (self.n_in(), self.n_out());
        if jac.nrows() != m || jac.ncols() != n {
            return FnnStatus::DimensionMismatch;
        }
        let nr = self.n_rules();
        if nr > JAC_STACK || n > JAC_STACK || m > JAC_STACK || nr * m > JAC_STACK_CONSEQUENTS {
            self.jacobian_unbuffered(x, jac);
            return FnnStatus::Ok;
        }
        let lmax = self.max_log_firing(x);
        let mut wbar = [0.0; JAC_STACK];
        let wbar = &mut wbar[..nr];
        let mut sum = 0.0;
        for (r, w) in wbar.iter_mut().enumerate() {
            *w = (self.log_firing(r, x) - lmax).exp();
            sum += *w;
        }
        for w in wbar.iter_mut() {
            *w /= sum;
        }
        // f_rk for all rules and outputs (column-major m × nr), y_k = Σ_r w̄_r f_rk
        let mut f = [0.0; JAC_STACK_CONSEQUENTS];
        let mut y = [0.0; JAC_STACK];
        let y = &mut y[..m];
        for (r, &w) in wbar.iter().enumerate() {
            let fr = &mut f[r * m..(r + 1) * m];
            for (k, (fk, yk)) in fr.iter_mut().zip(y.iter_mut()).enumerate() {
                *fk = self.consequent(r, k, x);
                *yk += w * *fk;
            }
        }
        jac.fill(0.0);
        let theta = self.consequents.as_slice();
        let p = self.consequents.nrows();
        let mut dl = [0.0; JAC_STACK];
        let dl = &mut dl[..n];
        for (r, &w) in wbar.iter().enumerate() {
            if w == 0.0 {
                continue;
            }
            for (j, d) in dl.iter_mut().enumerate() {
                let iw = self.inv_width[(r, j)];
                *d = -(x[j] - self.centres[(r, j)]) * iw * iw;
            }
            let base = r * (n + 1) + 1;
            let fr = &f[r * m..(r + 1) * m];
            for (k, (&fk, &yk)) in fr.iter().zip(y.iter()).enumerate() {
                let dev = fk - yk;
                let a = &theta[k * p + base..k * p + base + n];
                for (j, (&akj, &dlj)) in a.iter().zip(dl.iter()).enumerate() {
                    jac[(k, j)] += w * (akj + dev * dlj);
                }
            }
        }
        FnnStatus::Ok
    }

    /// The Jacobian with w̄ recomputed per output (no buffer; any size), for nets above
    /// [`JAC_STACK`]. Same sums in the same order as the buffered path.
    fn jacobian_unbuffered<R: Dim, C: Dim, S: StorageMut<f64, R, C>>(
        &self,
        x: &[f64],
        jac: &mut Matrix<f64, R, C, S>,
    ) {
        let (n, m) = (self.n_in(), self.n_out());
        let lmax = self.max_log_firing(x);
        let mut sum = 0.0;
        for r in 0..self.n_rules() {
            sum += (self.log_firing(r, x) - lmax).exp();
        }
        jac.fill(0.0);
        for k in 0..m {
            let mut yk = 0.0;
            for r in 0..self.n_rules() {
                yk += (self.log_firing(r, x) - lmax).exp() / sum * self.consequent(r, k, x);
            }
            for r in 0..self.n_rules() {
                let wbar = (self.log_firing(r, x) - lmax).exp() / sum;
                if wbar == 0.0 {
                    continue;
                }
                let dev = self.consequent(r, k, x) - yk;
                let base = r * (n + 1);
                for j in 0..n {
                    let iw = self.inv_width[(r, j)];
                    let dl = -(x[j] - self.centres[(r, j)]) * iw * iw;
                    jac[(k, j)] += wbar * (self.consequents[(base + 1 + j, k)] + dev * dl);
                }
            }
        }
    }

    /// Place premises from training inputs `x_data` (N × n_in, one sample per row) by
    /// seeded k-means++ (see [`PremiseConfig`]); consequents zero, `n_out` outputs.
    ///
    /// # Errors
    /// [`AmtcError::Config`] (source `fnn`): fewer samples than rules, non-finite data, bad
    /// configuration values.
    pub fn from_data(x_data: &DMatrix<f64>, n_out: usize, cfg: &PremiseConfig) -> Result<Fnn> {
        let (ns, n) = x_data.shape();
        let nr = cfg.n_rules;
        if nr == 0 || ns < nr || n == 0 {
            return Err(AmtcError::config(
                "fnn",
                "n_rules",
                nr,
                format!("need 1 <= n_rules <= samples ({ns}) and >= 1 input"),
            ));
        }
        if !x_data.iter().all(|v| v.is_finite()) {
            return Err(AmtcError::config(
                "fnn",
                "x_data",
                "non-finite",
                "training inputs must be finite",
            ));
        }
        if !(cfg.width_factor > 0.0 && cfg.width_factor.is_finite()) {
            return Err(AmtcError::config(
                "fnn",
                "width_factor",
                cfg.width_factor,
                "must be finite and > 0",
            ));
        }
        if !(cfg.min_width_frac > 0.0 && cfg.min_width_frac.is_finite()) {
            return Err(AmtcError::config(
                "fnn",
                "min_width_frac",
                cfg.min_width_frac,
                "must be finite and > 0",
            ));
        }
        if !(cfg.constant_width > 0.0 && cfg.constant_width.is_finite()) {
            return Err(AmtcError::config(
                "fnn",
                "constant_width",
                cfg.constant_width,
                "must be finite and > 0",
            ));
        }
        // global spread per input
        let mean: Vec<f64> = (0..n).map(|j| x_data.column(j).mean()).collect();
        let std: Vec<f64> = (0..n)
            .map(|j| {
                (x_data
                    .column(j)
                    .iter()
                    .map(|v| (v - mean[j]).powi(2))
                    .sum::<f64>()
                    / ns as f64)
                    .sqrt()
            })
            .collect();
        let scale: Vec<f64> = std.iter().map(|&s| if s > 0.0 { s } else { 1.0 }).collect();
        let z = DMatrix::from_fn(ns, n, |i, j| (x_data[(i, j)] - mean[j]) / scale[j]);
        let dist2 = |i: usize, c: &DMatrix<f64>, r: usize| -> f64 {
            (0..n).map(|j| (z[(i, j)] - c[(r, j)]).powi(2)).sum()
        };
        // k-means++ seeding
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
        let mut cz = DMatrix::<f64>::zeros(nr, n);
        let first = rng.random_range(0..ns);
        cz.row_mut(0).copy_from(&z.row(first));
        let mut d2: Vec<f64> = (0..ns).map(|i| dist2(i, &cz, 0)).collect();
        for r in 1..nr {
            let total: f64 = d2.iter().sum();
            let pick = if total > 0.0 {
                let mut t = rng.random::<f64>() * total;
                let mut idx = ns - 1;
                for (i, d) in d2.iter().enumerate() {
                    if t < *d {
                        idx = i;
                        break;
                    }
                    t -= d;
                }
                idx
            } else {
                rng.random_range(0..ns)
            };
            cz.row_mut(r).copy_from(&z.row(pick));
            for (i, d) in d2.iter_mut().enumerate() {
                *d = d.min(dist2(i, &cz, r));
            }
        }
        // Lloyd iterations
        let mut assign = vec![usize::MAX; ns];
        for _ in 0..cfg.max_iter.max(1) {
            let mut moved = false;
            for (i, a) in assign.iter_mut().enumerate() {
                let mut best = (0, f64::INFINITY);
                for r in 0..nr {
                    let d = dist2(i, &cz, r);
                    if d < best.1 {
                        best = (r, d);
                    }
                }
                moved |= *a != best.0;
                *a = best.0;
            }
            let mut count = vec![0usize; nr];
            let mut sum = DMatrix::<f64>::zeros(nr, n);
            for (i, &a) in assign.iter().enumerate() {
                count[a] += 1;
                for j in 0..n {
                    sum[(a, j)] += z[(i, j)];
                }
            }
            for r in 0..nr {
                if count[r] > 0 {
                    for j in 0..n {
                        cz[(r, j)] = sum[(r, j)] / count[r] as f64;
                    }
                } else {
                    // empty cluster: move it to the point farthest from its centre
                    let far = (0..ns)
                        .map(|i| (i, dist2(i, &cz, assign[i])))
                        .fold((0, -1.0), |b, c| if c.1 > b.1 { c } else { b })
                        .0;
                    cz.row_mut(r).copy_from(&z.row(far));
                    moved = true;
                }
            }
            if !moved {
                break;
            }
        }
        // back to input units; widths from cluster spread with floors
        let centres = DMatrix::from_fn(nr, n, |r, j| mean[j] + cz[(r, j)] * scale[j]);
        let mut widths = DMatrix::<f64>::zeros(nr, n);
        for r in 0..nr {
            let members: Vec<usize> = (0..ns).filter(|&i| assign[i] == r).collect();
            for j in 0..n {
                widths[(r, j)] = if std[j] > 0.0 {
                    let spread = if members.is_empty() {
                        0.0
                    } else {
                        (members
                            .iter()
                            .map(|&i| (x_data[(i, j)] - centres[(r, j)]).powi(2))
                            .sum::<f64>()
                            / members.len() as f64)
                            .sqrt()
                    };
                    (cfg.width_factor * spread).max(cfg.min_width_frac * std[j])
                } else {
                    cfg.constant_width
                };
            }
        }
        Fnn::new(centres, widths, n_out)
    }

    /// Fit the consequents by least squares on `x_data` (N × n_in) → `y_data` (N × n_out),
    /// one sample per row (minimum-norm solution by SVD, singular values below 1e-12 of the
    /// largest treated as zero). Premises unchanged.
    ///
    /// # Errors
    /// [`AmtcError::Config`] on mismatched shapes or non-finite data; [`AmtcError::Solver`]
    /// if the SVD fails.
    pub fn train_batch(&mut self, x_data: &DMatrix<f64>, y_data: &DMatrix<f64>) -> Result<()> {
        let ns = x_data.nrows();
        if x_data.ncols() != self.n_in() || y_data.nrows() != ns || y_data.ncols() == 0 || ns == 0 {
            return Err(AmtcError::config(
                "fnn",
                "train_batch",
                format!("x {:?}, y {:?}", x_data.shape(), y_data.shape()),
                format!("x must be N x {}, y N x n_out", self.n_in()),
            ));
        }
        if !x_data.iter().chain(y_data.iter()).all(|v| v.is_finite()) {
            return Err(AmtcError::config(
                "fnn",
                "train_batch",
                "non-finite",
                "training data must be finite",
            ));
        }
        let p = self.n_regressors();
        let mut phi_mat = DMatrix::<f64>::zeros(ns, p);
        let mut phi = vec![0.0; p];
        let mut xi = vec![0.0; self.n_in()];
        for i in 0..ns {
            xi.iter_mut()
                .enumerate()
                .for_each(|(j, v)| *v = x_data[(i, j)]);
            if self.regressor(&xi, &mut phi) != FnnStatus::Ok {
                return Err(AmtcError::Solver(format!(
                    "fnn regressor failed at sample {i}"
                )));
            }
            phi_mat
                .row_mut(i)
                .iter_mut()
                .zip(&phi)
                .for_each(|(a, b)| *a = *b);
        }
        let svd = phi_mat.svd(true, true);
        let smax = svd.singular_values.max();
        let theta = svd
            .solve(y_data, smax * 1e-12)
            .map_err(|e| AmtcError::Solver(format!("fnn least squares: {e}")))?;
        if !theta.iter().all(|v| v.is_finite()) {
            return Err(AmtcError::Solver(
                "fnn least squares: non-finite consequents".into(),
            ));
        }
        self.consequents = theta;
        Ok(())
    }
}

/// The mutable state of an [`FnnRls`] ([`FnnRls::save_state`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FnnRlsState {
    /// The estimator's state (θ = the consequents).
    pub rls: crate::learning::rls::RlsState,
    /// Samples refused before the RLS.
    pub rejected_inputs: u64,
}

/// Per-sample RLS training of an [`Fnn`]'s consequents (SPEC §7): holds the [`Rls`] and a
/// preallocated regressor; θ of the RLS is the source of truth and is copied into the FNN
/// after each applied update. Allocation-free per sample.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FnnRls {
    /// The estimator (θ = the FNN's consequents).
    pub rls: Rls,
    phi: Vec<f64>,
    rejected_inputs: u64,
}

impl FnnRls {
    /// Start from the FNN's current consequents, forgetting `lambda`, covariance `p0·I`,
    /// trace bound `max_trace` (see [`Rls::new`]).
    ///
    /// # Errors
    /// As [`Rls::new`].
    pub fn new(fnn: &Fnn, lambda: f64, p0: f64, max_trace: f64) -> Result<FnnRls> {
        let mut rls = Rls::new(fnn.n_regressors(), fnn.n_out(), lambda, p0, max_trace)?;
        rls.set_theta(fnn.consequents())?;
        Ok(FnnRls {
            rls,
            phi: vec![0.0; fnn.n_regressors()],
            rejected_inputs: 0,
        })
    }

    /// Samples refused before reaching the RLS (input of wrong size or non-finite); samples
    /// the RLS itself refuses are in `rls.rejected()`.
    pub fn rejected_inputs(&self) -> u64 {
        self.rejected_inputs
    }

    /// The mutable state: the RLS's θ (= the FNN's consequents), P, λ and counters.
    pub fn save_state(&self) -> FnnRlsState {
        FnnRlsState {
            rls: self.rls.save_state(),
            rejected_inputs: self.rejected_inputs,
        }
    }

    /// Put back a state from [`FnnRls::save_state`], into this estimator and the consequents
    /// of `fnn` (θ is the source of truth).
    ///
    /// # Errors
    /// As [`Rls::load_state`]; `fnn` and the estimator are then unchanged.
    pub fn load_state(&mut self, fnn: &mut Fnn, s: &FnnRlsState, what: &str) -> Result<()> {
        if fnn.n_regressors() != self.rls.n_regressors() || fnn.n_out() != self.rls.n_outputs() {
            return Err(AmtcError::config(
                "snapshot",
                what,
                "shape",
                "the net and its estimator differ in size",
            ));
        }
        self.rls.load_state(&s.rls, what)?;
        fnn.consequents.copy_from(self.rls.theta());
        self.rejected_inputs = s.rejected_inputs;
        Ok(())
    }

    /// One RLS step of `fnn` toward target `y` at input `x`.
    pub fn update(&mut self, fnn: &mut Fnn, x: &[f64], y: &[f64]) -> RlsStatus {
        if fnn.n_regressors() != self.rls.n_regressors() || fnn.n_out() != self.rls.n_outputs() {
            self.rejected_inputs += 1;
            return RlsStatus::RejectedDimension;
        }
        match fnn.regressor(x, &mut self.phi) {
            FnnStatus::Ok => {}
            FnnStatus::DimensionMismatch => {
                self.rejected_inputs += 1;
                return RlsStatus::RejectedDimension;
            }
            FnnStatus::NonFiniteInput => {
                self.rejected_inputs += 1;
                return RlsStatus::RejectedNonFinite;
            }
        }
        let st = self.rls.update(&self.phi, y);
        if st.applied() {
            fnn.consequents.copy_from(self.rls.theta());
        }
        st
    }
}

#[cfg(test)]
#[path = "fnn_tests.rs"]
mod tests;
