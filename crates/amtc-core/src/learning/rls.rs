//! Recursive least squares with a forgetting factor, SPEC §7: trains the consequent
//! parameters of the FNNs (APM and ACM) on line.
//!
//! Model `y = θᵀ φ` with one regressor φ (n) shared by m outputs, θ (n×m), covariance P
//! (n×n). Update with forgetting λ ∈ (0, 1]:
//! `k = P φ / (λ + φᵀ P φ)`, `θ ← θ + k (y − θᵀ φ)ᵀ`, `P ← (P − k φᵀ P) / λ`, then P is
//! symmetrized. Guards: a sample with a non-finite φ or y is refused and counted (θ and P
//! stay bit-identical); so is an update whose result would be non-finite. Covariance
//! wind-up (λ < 1 with poor excitation makes P grow as λ⁻ᵏ) is bounded by a variable
//! forgetting factor: when the update with λ would take trace(P) over `max_trace`, the step
//! uses instead the λ_eff ∈ (λ, 1] that lands trace(P) exactly on `max_trace` (closed form,
//! a quadratic). Unlike a uniform rescale of P, this never shrinks the well-excited
//! directions below what λ = 1 would give. If P loses positive diagonal (rounding) it is
//! reset to `p0·I`.
//!
//! Sizes are fixed at construction; `update` allocates nothing (work vectors are held).

use crate::error::{AmtcError, Result};
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

/// What one [`Rls::update`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[must_use]
pub enum RlsStatus {
    /// θ and P updated.
    Updated,
    /// Updated with a forgetting factor raised toward 1 to keep trace(P) ≤ `max_trace`.
    UpdatedTraceBounded,
    /// Updated, and P lost positive diagonal so it was reset to `p0·I`.
    UpdatedCovarianceReset,
    /// φ or y had a non-finite element (or the update would have been non-finite): refused.
    RejectedNonFinite,
    /// φ or y had the wrong length: refused.
    RejectedDimension,
}

impl RlsStatus {
    /// True when θ changed.
    pub fn applied(self) -> bool {
        matches!(
            self,
            RlsStatus::Updated | RlsStatus::UpdatedTraceBounded | RlsStatus::UpdatedCovarianceReset
        )
    }
}

/// The mutable state of an [`Rls`] ([`Rls::save_state`]): θ and P column-major, λ (it may
/// be changed at run time) and the counters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RlsState {
    /// θ (n×m), column-major.
    pub theta: Vec<f64>,
    /// P (n×n), column-major.
    pub p: Vec<f64>,
    /// Forgetting factor λ.
    pub lambda: f64,
    /// Applied updates.
    pub updates: u64,
    /// Refused samples.
    pub rejected: u64,
    /// Trace-bounded updates.
    pub trace_bounded: u64,
    /// Covariance resets.
    pub resets: u64,
}

/// Multi-output recursive least squares (see the module docs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Rls {
    theta: DMatrix<f64>,
    #[serde(deserialize_with = "symmetric")]
    p: DMatrix<f64>,
    lambda: f64,
    p0: f64,
    max_trace: f64,
    updates: u64,
    rejected: u64,
    trace_bounded: u64,
    resets: u64,
    // work, preallocated
    p_phi: DVector<f64>,
    err: DVector<f64>,
    theta_new: DMatrix<f64>,
    p_new: DMatrix<f64>,
}

impl Rls {
    /// `n` regressors, `m` outputs, forgetting `lambda` ∈ (0, 1], initial covariance `p0·I`
    /// (p0 > 0), trace bound `max_trace ≥ n·p0`; θ starts at zero.
    ///
    /// # Errors
    /// [`AmtcError::Config`] (source `rls`) naming the bad parameter.
    pub fn new(n: usize, m: usize, lambda: f64, p0: f64, max_trace: f64) -> Result<Self> {
        if n == 0 || m == 0 {
            return Err(AmtcError::config(
                "rls",
                "n, m",
                format!("{n}, {m}"),
                "sizes must be >= 1",
            ));
        }
        if !(lambda > 0.0 && lambda <= 1.0) {
            return Err(AmtcError::config(
                "rls",
                "lambda",
                lambda,
                "forgetting factor must be in (0, 1]",
            ));
        }
        if !(p0 > 0.0 && p0.is_finite()) {
            return Err(AmtcError::config("rls", "p0", p0, "must be finite and > 0"));
        }
        if !(max_trace >= n as f64 * p0 && max_trace.is_finite()) {
            return Err(AmtcError::config(
                "rls",
                "max_trace",
                max_trace,
                "must be finite and >= n * p0",
            ));
        }
        Ok(Rls {
            theta: DMatrix::zeros(n, m),
            p: DMatrix::identity(n, n) * p0,
            lambda,
            p0,
            max_trace,
            updates: 0,
            rejected: 0,
            trace_bounded: 0,
            resets: 0,
            p_phi: DVector::zeros(n),
            err: DVector::zeros(m),
            theta_new: DMatrix::zeros(n, m),
            p_new: DMatrix::zeros(n, n),
        })
    }

    /// Number of regressors n.
    pub fn n_regressors(&self) -> usize {
        self.theta.nrows()
    }
    /// Number of outputs m.
    pub fn n_outputs(&self) -> usize {
        self.theta.ncols()
    }
    /// Parameters θ (n×m), `y = θᵀ φ`.
    pub fn theta(&self) -> &DMatrix<f64> {
        &self.theta
    }
    /// Covariance P (n×n).
    pub fn covariance(&self) -> &DMatrix<f64> {
        &self.p
    }
    /// Forgetting factor λ.
    pub fn lambda(&self) -> f64 {
        self.lambda
    }
    /// Set θ (e.g. from an offline batch fit).
    ///
    /// # Errors
    /// [`AmtcError::Config`] on a wrong shape or a non-finite element.
    pub fn set_theta(&mut self, theta: &DMatrix<f64>) -> Result<()> {
        if theta.shape() != self.theta.shape() {
            return Err(AmtcError::config(
                "rls",
                "theta",
                format!("{:?}", theta.shape()),
                format!("shape must be {:?}", self.theta.shape()),
            ));
        }
        if !theta.iter().all(|v| v.is_finite()) {
            return Err(AmtcError::config(
                "rls",
                "theta",
                "non-finite",
                "must be finite",
            ));
        }
        self.theta.copy_from(theta);
        Ok(())
    }
    /// Set the forgetting factor.
    ///
    /// # Errors
    /// [`AmtcError::Config`] unless λ ∈ (0, 1].
    pub fn set_lambda(&mut self, lambda: f64) -> Result<()> {
        if !(lambda > 0.0 && lambda <= 1.0) {
            return Err(AmtcError::config(
                "rls",
                "lambda",
                lambda,
                "forgetting factor must be in (0, 1]",
            ));
        }
        self.lambda = lambda;
        Ok(())
    }
    /// Reset P to `p0·I` (θ kept).
    pub fn reset_covariance(&mut self) {
        self.p.fill_with_identity();
        self.p *= self.p0;
    }
    /// Applied updates.
    pub fn updates(&self) -> u64 {
        self.updates
    }
    /// Refused samples (non-finite or wrong size).
    pub fn rejected(&self) -> u64 {
        self.rejected
    }
    /// Updates whose forgetting was reduced by the trace bound.
    pub fn trace_bounded(&self) -> u64 {
        self.trace_bounded
    }
    /// Updates after which P was reset to `p0·I`.
    pub fn resets(&self) -> u64 {
        self.resets
    }

    /// The mutable state: θ, P, λ and the counters (not `p0`, `max_trace` or the work
    /// buffers, which the construction gives).
    pub fn save_state(&self) -> RlsState {
        RlsState {
            theta: self.theta.as_slice().to_vec(),
            p: self.p.as_slice().to_vec(),
            lambda: self.lambda,
            updates: self.updates,
            rejected: self.rejected,
            trace_bounded: self.trace_bounded,
            resets: self.resets,
        }
    }

    /// Put back a state from [`Rls::save_state`] of an estimator of the same sizes.
    ///
    /// # Errors
    /// [`AmtcError::Config`] (source `snapshot`, field `what`) for a wrong size, a
    /// non-finite element or a λ outside (0, 1]; the estimator is then unchanged.
    pub fn load_state(&mut self, s: &RlsState, what: &str) -> Result<()> {
        let (n, m) = self.theta.shape();
        if s.theta.len() != n * m || s.p.len() != n * n {
            return Err(AmtcError::config(
                "snapshot",
                what,
                format!("{} θ, {} P elements", s.theta.len(), s.p.len()),
                format!("need {} and {} (a model of another size)", n * m, n * n),
            ));
        }
        if !(s.theta.iter().chain(&s.p).all(|v| v.is_finite()) && s.lambda > 0.0 && s.lambda <= 1.0)
        {
            return Err(AmtcError::config(
                "snapshot",
                what,
                "non-finite",
                "θ and P must be finite and λ in (0, 1]",
            ));
        }
        self.theta.copy_from_slice(&s.theta);
        self.p.copy_from_slice(&s.p);
        self.lambda = s.lambda;
        self.updates = s.updates;
        self.rejected = s.rejected;
        self.trace_bounded = s.trace_bounded;
        self.resets = s.resets;
        Ok(())
    }

    /// Prediction `y = θᵀ φ` into `y`; false (and `y` untouched) on a size mismatch.
    pub fn predict(&self, phi: &[f64], y: &mut [f64]) -> bool {
        let (n, m) = self.theta.shape();
        if phi.len() != n || y.len() != m {
            return false;
        }
        for (k, yk) in y.iter_mut().enumerate() {
            *yk = self
                .theta
                .column(k)
                .iter()
                .zip(phi)
                .map(|(a, b)| a * b)
                .sum();
        }
        true
    }

    /// One RLS step toward the sample `(φ, y)`. Allocation-free; never panics.
    ///
    /// The loops run over whole columns of the column-major θ and P (no per-element index
    /// checks, vectorizable across independent elements) and sum every element in the same
    /// order as the textbook element-by-element form, so the result is that form's, bit for
    /// bit. P is kept exactly symmetric (every write is symmetric by construction, and a
    /// loaded P is symmetrized), so the update reads each column once. Compiled twice and
    /// chosen at run time: an AVX2 clone on x86-64 CPUs that have it, the baseline
    /// elsewhere; both give the same bits.
    pub fn update(&mut self, phi: &[f64], y: &[f64]) -> RlsStatus {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2 (checked just above).
            return unsafe { self.update_avx2(phi, y) };
        }
        self.update_body(phi, y)
    }

    /// [`Self::update`] compiled for AVX2 (4-wide vectors): the same operations in the same
    /// order (no FMA, nothing re-associated), so the same bits as the baseline clone.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn update_avx2(&mut self, phi: &[f64], y: &[f64]) -> RlsStatus {
        self.update_body(phi, y)
    }

    #[inline(always)]
    fn update_body(&mut self, phi: &[f64], y: &[f64]) -> RlsStatus {
        let (n, m) = self.theta.shape();
        if phi.len() != n || y.len() != m {
            self.rejected += 1;
            return RlsStatus::RejectedDimension;
        }
        if !phi.iter().chain(y).all(|v| v.is_finite()) {
            self.rejected += 1;
            return RlsStatus::RejectedNonFinite;
        }
        // P φ (column by column: element i sums P(i,j) φ_j in j order), s = φᵀ P φ,
        // q = ‖P φ‖², trace(P)
        let p = self.p.as_slice();
        let p_phi = self.p_phi.as_mut_slice();
        p_phi.fill(-0.0);
        for (col, &s) in p.chunks_exact(n).zip(phi) {
            for (v, a) in p_phi.iter_mut().zip(col) {
                *v += a * s;
            }
        }
        let mut s_phi = 0.0;
        let mut q = 0.0;
        let mut trace = 0.0;
        for (i, (&v, &f)) in p_phi.iter().zip(phi).enumerate() {
            s_phi += f * v;
            q += v * v;
            trace += p[i * n + i];
        }
        if !(s_phi >= 0.0 && s_phi.is_finite() && q.is_finite()) {
            self.rejected += 1;
            return RlsStatus::RejectedNonFinite;
        }
        // a-priori errors e_k = y_k − θ_kᵀ φ: the m sums side by side (independent chains)
        let theta = self.theta.as_slice();
        let err = self.err.as_mut_slice();
        err.fill(-0.0);
        for (i, &f) in phi.iter().enumerate() {
            for (k, e) in err.iter_mut().enumerate() {
                *e += theta[k * n + i] * f;
            }
        }
        for (e, yk) in err.iter_mut().zip(y) {
            *e = yk - *e;
        }
        // Forgetting actually applied: λ, unless that would take trace(P) over the bound; then
        // the λ_eff ∈ (λ, 1] that puts trace(P_new) exactly on the bound. trace(P_new) =
        // (tr P − q/(λe + s))/λe = B  ⇔  B λe² + (B s − tr P) λe + (q − s tr P) = 0, whose larger
        // root lies in (λ, 1] when tr P ≤ B.
        let b_max = self.max_trace;
        let mut lam = self.lambda;
        let mut bounded = false;
        if (trace - q / (lam + s_phi)) / lam > b_max {
            let bq = b_max * s_phi - trace;
            let cq = q - s_phi * trace;
            let disc = (bq * bq - 4.0 * b_max * cq).max(0.0);
            let root = (-bq + disc.sqrt()) / (2.0 * b_max);
            lam = if root >= self.lambda && root <= 1.0 {
                root
            } else {
                1.0
            };
            bounded = true;
        }
        let denom = lam + s_phi;
        // θ_new = θ + (Pφ/denom) eᵀ ; P_new = (P − Pφ (Pφ)ᵀ/denom)/λ_eff, symmetric by
        // construction (P symmetric ⇒ k φᵀ P = Pφ (Pφ)ᵀ / denom; Pφ_i Pφ_j = Pφ_j Pφ_i).
        let inv_denom = 1.0 / denom;
        let inv_lambda = 1.0 / lam;
        let mut finite = inv_denom.is_finite();
        let theta_new = self.theta_new.as_mut_slice();
        for ((out, col), &e) in theta_new
            .chunks_exact_mut(n)
            .zip(theta.chunks_exact(n))
            .zip(&*err)
        {
            for ((o, &t), &v) in out.iter_mut().zip(col).zip(&*p_phi) {
                *o = t + v * inv_denom * e;
            }
        }
        finite &= all_finite(theta_new);
        let p_new = self.p_new.as_mut_slice();
        for ((out, col), &vj) in p_new
            .chunks_exact_mut(n)
            .zip(p.chunks_exact(n))
            .zip(&*p_phi)
        {
            for ((o, &a), &vi) in out.iter_mut().zip(col).zip(&*p_phi) {
                *o = (a - vi * vj * inv_denom) * inv_lambda;
            }
            // Checked while the column is still in L1 (P is larger than L1: a separate
            // pass over the whole of P_new would read it back from L2).
            finite &= all_finite(out);
        }
        let mut trace_new = 0.0;
        let mut pos_diag = true;
        for j in 0..n {
            let d = p_new[j * n + j];
            pos_diag &= d > 0.0;
            trace_new += d;
        }
        if !finite {
            self.rejected += 1;
            return RlsStatus::RejectedNonFinite;
        }
        std::mem::swap(&mut self.theta, &mut self.theta_new);
        std::mem::swap(&mut self.p, &mut self.p_new);
        self.updates += 1;
        if !pos_diag {
            self.reset_covariance();
            self.resets += 1;
            return RlsStatus::UpdatedCovarianceReset;
        }
        if trace_new > b_max {
            // only by rounding of the root; pull back onto the bound
            self.p *= b_max / trace_new;
            bounded = true;
        }
        if bounded {
            self.trace_bounded += 1;
            return RlsStatus::UpdatedTraceBounded;
        }
        RlsStatus::Updated
    }
}

/// `true` iff no element is NaN or ±∞ (x·0 is 0 for finite x, NaN otherwise; lanes of
/// four, so it vectorizes).
#[inline(always)]
fn all_finite(v: &[f64]) -> bool {
    let mut acc = [0.0f64; 4];
    let mut chunks = v.chunks_exact(4);
    for c in &mut chunks {
        for i in 0..4 {
            acc[i] += c[i] * 0.0;
        }
    }
    let mut tail = 0.0;
    for x in chunks.remainder() {
        tail += x * 0.0;
    }
    (acc[0] + acc[1] + acc[2] + acc[3] + tail) == 0.0
}

/// Deserialize P symmetrized, `(P + Pᵀ)/2` (bit-identical for a symmetric P), so
/// [`Rls::update`] may read it by columns only.
fn symmetric<'de, D: serde::Deserializer<'de>>(
    d: D,
) -> std::result::Result<DMatrix<f64>, D::Error> {
    let p = DMatrix::<f64>::deserialize(d)?;
    if !p.is_square() {
        return Ok(p);
    }
    let n = p.nrows();
    Ok(DMatrix::from_fn(n, n, |i, j| 0.5 * (p[(i, j)] + p[(j, i)])))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn data(
        seed: u64,
        n_samples: usize,
        n: usize,
        m: usize,
    ) -> (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>) {
        let mut r = ChaCha8Rng::seed_from_u64(seed);
        let phi = DMatrix::from_fn(n_samples, n, |_, _| r.random::<f64>() * 2.0 - 1.0);
        let theta = DMatrix::from_fn(n, m, |_, _| r.random::<f64>() * 4.0 - 2.0);
        let noise = DMatrix::from_fn(n_samples, m, |_, _| 0.1 * (r.random::<f64>() - 0.5));
        let y = &phi * &theta + noise;
        (phi, y, theta)
    }

    fn row(mat: &DMatrix<f64>, i: usize) -> Vec<f64> {
        mat.row(i).iter().copied().collect()
    }

    #[test]
    fn equals_batch_least_squares_with_lambda_one() {
        for (seed, n, m) in [(1, 3, 1), (2, 12, 4), (3, 40, 13)] {
            let ns = 6 * n;
            let (phi, y, _) = data(seed, ns, n, m);
            // Exact identity: RLS from θ0 = 0, P0 = p0 I minimizes Σ‖y − θᵀφ‖² + ‖θ‖²/p0.
            for p0 in [1e2, 1e9] {
                let mut rls = Rls::new(n, m, 1.0, p0, 1e300).unwrap();
                for i in 0..ns {
                    assert!(rls.update(&row(&phi, i), &row(&y, i)).applied());
                }
                let a = phi.transpose() * &phi + DMatrix::identity(n, n) / p0;
                let reg = a.qr().solve(&(phi.transpose() * &y)).unwrap();
                let rel = (rls.theta() - &reg).norm() / reg.norm();
                assert!(rel < 1e-8, "seed {seed} p0 {p0}: regularized rel {rel}");
                if p0 >= 1e9 {
                    let ls = phi.clone().svd(true, true).solve(&y, 1e-14).unwrap();
                    let rel = (rls.theta() - &ls).norm() / ls.norm();
                    assert!(rel < 1e-8, "seed {seed}: batch LS rel {rel}");
                }
            }
        }
    }

    #[test]
    fn forgetting_tracks_a_parameter_jump() {
        let (n, m) = (4, 2);
        let mut r = ChaCha8Rng::seed_from_u64(7);
        let th1 = DMatrix::from_fn(n, m, |_, _| r.random::<f64>() * 2.0 - 1.0);
        let th2 = &th1 + DMatrix::from_element(n, m, 1.5);
        let mut fast = Rls::new(n, m, 0.95, 1e3, 1e6).unwrap();
        let mut slow = Rls::new(n, m, 1.0, 1e3, 1e6).unwrap();
        for k in 0..600 {
            let phi: Vec<f64> = (0..n).map(|_| r.random::<f64>() * 2.0 - 1.0).collect();
            let th = if k < 300 { &th1 } else { &th2 };
            let y: Vec<f64> = (0..m)
                .map(|j| th.column(j).iter().zip(&phi).map(|(a, b)| a * b).sum())
                .collect();
            let _ = fast.update(&phi, &y);
            let _ = slow.update(&phi, &y);
            if k == 299 {
                assert!((fast.theta() - &th1).norm() < 1e-6);
            }
        }
        // 300 samples after the jump: λ = 0.95 has converged, λ = 1 is still near the mean.
        let e_fast = (fast.theta() - &th2).norm() / th2.norm();
        let e_slow = (slow.theta() - &th2).norm() / th2.norm();
        assert!(e_fast < 1e-6, "{e_fast}");
        assert!(e_slow > 0.1, "{e_slow}");
    }

    #[test]
    fn non_finite_samples_never_reach_theta() {
        let (phi, y, _) = data(9, 50, 5, 3);
        let mut rls = Rls::new(5, 3, 0.99, 10.0, 1e4).unwrap();
        for i in 0..20 {
            let _ = rls.update(&row(&phi, i), &row(&y, i));
        }
        let before = rls.clone();
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let mut p = row(&phi, 30);
            p[2] = bad;
            assert_eq!(rls.update(&p, &row(&y, 30)), RlsStatus::RejectedNonFinite);
            let mut yy = row(&y, 30);
            yy[1] = bad;
            assert_eq!(
                rls.update(&row(&phi, 30), &yy),
                RlsStatus::RejectedNonFinite
            );
        }
        // overflowing (finite) sample: the update would be non-finite
        let huge = vec![1e300; 5];
        assert_eq!(
            rls.update(&huge, &[1e300, 1e300, 1e300]),
            RlsStatus::RejectedNonFinite
        );
        assert_eq!(
            rls.update(&[1.0; 4], &row(&y, 30)),
            RlsStatus::RejectedDimension
        );
        assert_eq!(rls.rejected(), 8);
        assert!(rls
            .theta()
            .iter()
            .zip(before.theta().iter())
            .all(|(a, b)| a.to_bits() == b.to_bits()));
        assert!(rls
            .covariance()
            .iter()
            .zip(before.covariance().iter())
            .all(|(a, b)| a.to_bits() == b.to_bits()));
        assert_eq!(rls.updates(), before.updates());
    }

    #[test]
    fn trace_bound_holds_without_excitation() {
        // λ < 1 and φ always along e0: P grows as λ^-k in the other directions.
        let (n, max_trace) = (6, 600.0);
        let mut rls = Rls::new(n, 1, 0.9, 1.0, max_trace).unwrap();
        let mut phi = vec![0.0; n];
        phi[0] = 1.0;
        let mut plain = Rls::new(n, 1, 1.0, 1.0, max_trace).unwrap();
        let mut bounded = 0;
        for k in 0..500 {
            let target = if k < 200 { 2.0 } else { 3.0 };
            let _ = plain.update(&phi, &[target]);
            if rls.update(&phi, &[target]) == RlsStatus::UpdatedTraceBounded {
                bounded += 1;
            }
            let tr: f64 = rls.covariance().diagonal().sum();
            assert!(tr <= max_trace * (1.0 + 1e-12), "{tr}");
            let p = rls.covariance();
            assert!((p - p.transpose()).norm() == 0.0);
            assert!(p.clone().cholesky().is_some());
        }
        assert!(bounded > 400, "{bounded}");
        // the excited direction still learns with the bound active (a jump 2 → 3 at k = 200),
        // at least as fast as with no forgetting at all
        let (e, e_plain) = (
            (rls.theta()[(0, 0)] - 3.0).abs(),
            (plain.theta()[(0, 0)] - 3.0).abs(),
        );
        assert!(e < e_plain && e < 0.5, "{e} vs {e_plain}");
    }

    #[test]
    fn every_compiled_clone_gives_the_same_bits() {
        // `update` (the AVX2 clone where the CPU has it) against the baseline clone.
        let (phi, y, _) = data(31, 200, 90, 13);
        let mut a = Rls::new(90, 13, 0.98, 10.0, 5e3).unwrap();
        let mut b = a.clone();
        for i in 0..200 {
            let (p, t) = (row(&phi, i), row(&y, i));
            assert_eq!(a.update(&p, &t), b.update_body(&p, &t));
        }
        assert_eq!(a, b);
        assert!(a
            .theta()
            .iter()
            .zip(b.theta().iter())
            .all(|(x, y)| x.to_bits() == y.to_bits()));
        assert!(a
            .covariance()
            .iter()
            .zip(b.covariance().iter())
            .all(|(x, y)| x.to_bits() == y.to_bits()));
    }

    #[test]
    fn bad_parameters_are_rejected() {
        assert!(Rls::new(3, 1, 0.0, 1.0, 10.0).is_err());
        assert!(Rls::new(3, 1, f64::NAN, 1.0, 10.0).is_err());
        assert!(Rls::new(3, 1, 1.1, 1.0, 10.0).is_err());
        assert!(Rls::new(3, 1, 1.0, -1.0, 10.0).is_err());
        assert!(Rls::new(3, 1, 1.0, 10.0, 10.0).is_err());
        assert!(Rls::new(0, 1, 1.0, 1.0, 10.0).is_err());
    }
}
