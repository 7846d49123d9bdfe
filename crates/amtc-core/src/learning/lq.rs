//! Finite-horizon LQ sweep of the control adaptation, SPEC §7 steps 3–5.
//!
//! Problem: minimize `½ Σ_{i=k}^{k+N−1} [(Δx_d(i) − Δx(i))ᵀ Q (Δx_d(i) − Δx(i)) + Δu(i)ᵀ R Δu(i)]`
//! subject to `Δx(i+1) = Φ Δx(i) + Γ Δu(i) + Δf*`, `Δx(k) = 0`; the final state Δx(k+N)
//! carries no cost (`S(k+N) = 0`, `g(k+N) = 0`). Backward sweep, i = k+N−1 … k:
//! `M = R + Γᵀ S(i+1) Γ`, `K(i) = M⁻¹ Γᵀ S(i+1) Φ`, `L = Φ − Γ K(i)`,
//! `S(i) = Q + Φᵀ S(i+1) L`, `h = g(i+1) + S(i+1) Δf*`, `g(i) = Lᵀ h − Q Δx_d(i)`,
//! `u_f(i) = −M⁻¹ Γᵀ h`, and `Δu(i) = u_f(i) − K(i) Δx(i)`. (`L = Φ − Γ M⁻¹ Γᵀ S Φ` as in the
//! SPEC.) The affine term is `g(i+1) + S(i+1) Δf*` (SPEC §9 erratum: the paper prints
//! `g(i+1) + Δf*`, which is wrong).
//!
//! M is factored by Cholesky (R > 0, S ≥ 0 make it SPD); S(i) is symmetrized against
//! rounding. Workspace for the whole horizon is allocated once (`max_horizon`); `solve`
//! allocates nothing. Generic over the sizes; the adaptation mechanism uses 13/5.

use nalgebra::{SMatrix, SVector};

/// Why a sweep failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LqStatus {
    /// `horizon` is 0 or above the workspace's `max_horizon`, or the preview is shorter than it.
    HorizonOutOfRange,
    /// An input (Φ, Γ, Δf*, Q, R or the preview) has a non-finite element.
    NonFiniteInput,
    /// `M = R + Γᵀ S Γ` was not positive definite at this horizon step (0 = step k).
    NotPositiveDefinite(usize),
    /// The sweep produced a non-finite value at this step.
    NonFiniteResult(usize),
}

/// Finite-horizon LQ sweep with a preallocated workspace.
#[derive(Debug, Clone)]
pub struct LqSweep<const NX: usize, const NU: usize> {
    k: Vec<SMatrix<f64, NU, NX>>,
    uf: Vec<SVector<f64, NU>>,
    phi: SMatrix<f64, NX, NX>,
    gamma: SMatrix<f64, NX, NU>,
    df: SVector<f64, NX>,
    horizon: usize,
}

/// The sweep at the state/input sizes of the vehicle (13/5).
pub type LqSweep13x5 = LqSweep<{ crate::state::NX }, { crate::state::NU }>;

impl<const NX: usize, const NU: usize> LqSweep<NX, NU> {
    /// Workspace for horizons up to `max_horizon` (≥ 1).
    pub fn new(max_horizon: usize) -> Self {
        let h = max_horizon.max(1);
        LqSweep {
            k: vec![SMatrix::zeros(); h],
            uf: vec![SVector::zeros(); h],
            phi: SMatrix::zeros(),
            gamma: SMatrix::zeros(),
            df: SVector::zeros(),
            horizon: 0,
        }
    }

    /// Largest horizon the workspace holds.
    pub fn max_horizon(&self) -> usize {
        self.k.len()
    }

    /// Run the sweep for horizon `n` and return `u_f(k)` (the correction `u*(k) = u* + u_f(k)`
    /// since `Δx(k) = 0`). `dx_d` is the preview `Δx_d(k), Δx_d(k+1), …`; its first `n`
    /// entries are used (`Δx_d(k+N)` would weigh the final state, which carries no cost).
    /// The gains and feed-forwards of the whole horizon stay available ([`Self::gain`],
    /// [`Self::feedforward`], [`Self::rollout`]) until the next solve.
    ///
    /// # Errors
    /// [`LqStatus`]: horizon out of range, non-finite input, M not positive definite or a
    /// non-finite result. On error the stored sequence is invalid (horizon reads 0).
    #[allow(clippy::too_many_arguments)]
    pub fn solve(
        &mut self,
        phi: &SMatrix<f64, NX, NX>,
        gamma: &SMatrix<f64, NX, NU>,
        df: &SVector<f64, NX>,
        q: &SMatrix<f64, NX, NX>,
        r: &SMatrix<f64, NU, NU>,
        dx_d: &[SVector<f64, NX>],
        n: usize,
    ) -> Result<SVector<f64, NU>, LqStatus> {
        self.horizon = 0;
        if n == 0 || n > self.k.len() || dx_d.len() < n {
            return Err(LqStatus::HorizonOutOfRange);
        }
        let finite = |s: &[f64]| s.iter().all(|v| v.is_finite());
        if !(finite(phi.as_slice())
            && finite(gamma.as_slice())
            && finite(df.as_slice())
            && finite(q.as_slice())
            && finite(r.as_slice())
            && dx_d[..n].iter().all(|v| finite(v.as_slice())))
        {
            return Err(LqStatus::NonFiniteInput);
        }
        self.phi = *phi;
        self.gamma = *gamma;
        self.df = *df;
        let mut s_next = SMatrix::<f64, NX, NX>::zeros(); // S(k+N)
        let mut g_next = SVector::<f64, NX>::zeros(); // g(k+N)
        for i in (0..n).rev() {
            let gts = gamma.transpose() * s_next; // Γᵀ S(i+1)
            let m = r + gts * gamma;
            let chol = m.cholesky().ok_or(LqStatus::NotPositiveDefinite(i))?;
            let k_i = chol.solve(&(gts * phi));
            let l = phi - gamma * k_i;
            let h = g_next + s_next * df;
            let uf_i = -chol.solve(&(gamma.transpose() * h));
            let s_i = q + phi.transpose() * s_next * l;
            let g_i = l.transpose() * h - q * dx_d[i];
            if !(finite(s_i.as_slice())
                && finite(g_i.as_slice())
                && finite(k_i.as_slice())
                && finite(uf_i.as_slice()))
            {
                return Err(LqStatus::NonFiniteResult(i));
            }
            self.k[i] = k_i;
            self.uf[i] = uf_i;
            s_next = (s_i + s_i.transpose()) * 0.5;
            g_next = g_i;
        }
        self.horizon = n;
        Ok(self.uf[0])
    }

    /// Horizon of the last successful solve (0 if none).
    pub fn horizon(&self) -> usize {
        self.horizon
    }

    /// `K(k+i)` of the last solve (`None` beyond its horizon).
    pub fn gain(&self, i: usize) -> Option<&SMatrix<f64, NU, NX>> {
        if i < self.horizon {
            self.k.get(i)
        } else {
            None
        }
    }

    /// `u_f(k+i)` of the last solve (`None` beyond its horizon).
    pub fn feedforward(&self, i: usize) -> Option<&SVector<f64, NU>> {
        if i < self.horizon {
            self.uf.get(i)
        } else {
            None
        }
    }

    /// The optimal sequence of the last solve: `Δu(k+i) = u_f − K Δx`, `Δx(k) = 0`, into
    /// `du` (and the states `Δx(k+1 … k+N)` into `dx` if given). Writes `min(len, horizon)`
    /// entries and returns how many.
    pub fn rollout(
        &self,
        du: &mut [SVector<f64, NU>],
        mut dx: Option<&mut [SVector<f64, NX>]>,
    ) -> usize {
        let n = self.horizon.min(du.len());
        let mut x = SVector::<f64, NX>::zeros();
        for (i, du_i) in du.iter_mut().enumerate().take(n) {
            let u = self.uf[i] - self.k[i] * x;
            *du_i = u;
            x = self.phi * x + self.gamma * u + self.df;
            if let Some(d) = dx.as_deref_mut() {
                if let Some(slot) = d.get_mut(i) {
                    *slot = x;
                }
            }
        }
        n
    }
}

#[cfg(test)]
#[path = "lq_tests.rs"]
mod tests;
