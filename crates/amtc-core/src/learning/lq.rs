//! Finite-horizon LQ sweep of the control adaptation, SPEC §7 steps 3–5.
//!
//! Problem: minimize `½ Σ_{i=k}^{k+N−1} [(Δx_d(i) − Δx(i))ᵀ Q (Δx_d(i) − Δx(i)) + Δu(i)ᵀ R Δu(i)]
//! + ½ Δx(k+N)ᵀ S_N Δx(k+N) + g_Nᵀ Δx(k+N)` subject to `Δx(i+1) = Φ Δx(i) + Γ Δu(i) + Δf*`,
//! `Δx(k) = 0`. The adaptation's problem has no terminal cost (`S_N = 0`, `g_N = 0`,
//! [`LqSweep::solve`]); [`LqSweep::solve_terminal`] takes one. Backward sweep, i = k+N−1 … k,
//! from `S(k+N) = S_N`, `g(k+N) = g_N`:
//!
//! `M = R + Γᵀ S Γ = Lu Luᵀ` (Cholesky), `P = Γᵀ S Φ`, `h = g(i+1) + S Δf*`, `b = Γᵀ h`,
//! `[K(i) | −u_f(i)] = M⁻¹ [P | b]` (one factorization, two triangular solves),
//! `S(i) = Q + Φᵀ S Φ − Pᵀ M⁻¹ P = Q + Φᵀ S Φ − Y Yᵀ` with `Y = Pᵀ Lu⁻ᵀ`,
//! `g(i) = Φᵀ h − Kᵀ b − Q Δx_d(i)` (`Kᵀ b = Y Lu⁻¹ b`), with `S = S(i+1)`, and
//! `Δu(i) = u_f(i) − K(i) Δx(i)`. This is the SPEC's `L = Φ − Γ K`, `S(i) = Q + Φᵀ S L`,
//! `g(i) = Lᵀ h − Q Δx_d(i)` with L never formed (`Φᵀ S L = Φᵀ S Φ − Pᵀ K`), and the same
//! corrected affine term `g(i+1) + S(i+1) Δf*` (SPEC §9 erratum: the paper prints
//! `g(i+1) + Δf*`, which is wrong). S(i) is made exactly symmetric by mirroring its
//! lower triangle (an antisymmetric rounding part would grow as `Φᵀ A Φ` with an unstable Φ).
//!
//! Cost per stage at 13/5: ≈ 7.4k multiply-adds (`S [Γ Φ]`, `Γᵀ(SΓ)`, `Φᵀ(SΓ)`, `Φᵀ(SΦ)`,
//! `Y Yᵀ`), against ≈ 8.4k for the form with L (two 13³ products, two solves with M per
//! stage). The matrix recursion does not depend on the preview or Δf*; only the vector one
//! does. Inputs are checked once on entry and the whole result once at the end (a
//! non-finite value anywhere propagates to the stored sequence, which is what is checked).
//!
//! Speed: the kernels ([`lq_kernels`](self)) are axpy-form loops over compile-time sizes,
//! vectorized by the compiler across independent output elements; the sweep is compiled
//! twice and chosen at run time (`is_x86_feature_detected!`): an AVX2 clone on x86-64 CPUs
//! that have it (Haswell/Excavator and later), and the baseline clone (SSE2 on x86-64, the
//! target's own baseline elsewhere) everywhere else. Both use unfused multiply-adds in the
//! same order, so a flight gives the same bits on every CPU (`docs/performance.md`).
//!
//! Workspace for the whole horizon is allocated once (`max_horizon`); `solve` allocates
//! nothing and never panics. Generic over the sizes; the adaptation mechanism uses 13/5.

use super::lq_kernels::all_finite;
use nalgebra::{SMatrix, SVector};

/// AVX2 present (detected once, cached by the standard library).
fn has_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Why a sweep failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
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
    /// Form and keep `K(k)` only ([`Self::first_gain_only`]).
    first_gain_only: bool,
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
            first_gain_only: false,
        }
    }

    /// This workspace forms only the first gain `K(k)`, not `K(k+1 … k+N−1)`: the matrix
    /// and vector recursions do not use the gains (they use `Y = Pᵀ Lu⁻ᵀ` and `z`), so
    /// `u_f(k)`, every `u_f(k+i)` and `K(k)` are the full solve's bit for bit, and the
    /// backward solve for `Kᵀ` and its store are skipped at every other stage (≈ 9 % of a
    /// solve at N = 30). For a caller that applies only the first input, as the control
    /// adaptation does. [`Self::gain`] is then `None` beyond 0 and [`Self::rollout`], which
    /// needs every gain, writes nothing.
    pub fn first_gain_only(mut self) -> Self {
        self.first_gain_only = true;
        self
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
        self.run(phi, gamma, df, q, r, dx_d, n, None, false)
    }

    /// As [`Self::solve`], with a terminal cost `½ Δx(k+N)ᵀ S_N Δx(k+N) + g_Nᵀ Δx(k+N)`:
    /// the sweep starts from `S(k+N) = s_n`, `g(k+N) = g_n` (`solve` = both zero). `s_n`
    /// should be symmetric positive semidefinite; only its symmetric part counts (it is
    /// symmetrized on entry). For a cost `½ (Δx(k+N) − Δx_d(k+N))ᵀ S_N (…)` pass
    /// `g_n = −S_N Δx_d(k+N)`.
    ///
    /// # Errors
    /// As [`Self::solve`]; a non-finite `s_n` or `g_n` is [`LqStatus::NonFiniteInput`], and
    /// an `s_n` that makes `M` indefinite is [`LqStatus::NotPositiveDefinite`].
    #[allow(clippy::too_many_arguments)]
    pub fn solve_terminal(
        &mut self,
        phi: &SMatrix<f64, NX, NX>,
        gamma: &SMatrix<f64, NX, NU>,
        df: &SVector<f64, NX>,
        q: &SMatrix<f64, NX, NX>,
        r: &SMatrix<f64, NU, NU>,
        dx_d: &[SVector<f64, NX>],
        n: usize,
        s_n: &SMatrix<f64, NX, NX>,
        g_n: &SVector<f64, NX>,
    ) -> Result<SVector<f64, NU>, LqStatus> {
        self.run(phi, gamma, df, q, r, dx_d, n, Some((s_n, g_n)), false)
    }

    /// Which compiled clone of the sweep runs on this CPU: `"x86-64-avx2"` or `"baseline"`
    /// (for benches and logs; both give the same bits).
    pub fn kernel() -> &'static str {
        if has_avx2() {
            "x86-64-avx2"
        } else {
            "baseline"
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn run(
        &mut self,
        phi: &SMatrix<f64, NX, NX>,
        gamma: &SMatrix<f64, NX, NU>,
        df: &SVector<f64, NX>,
        q: &SMatrix<f64, NX, NX>,
        r: &SMatrix<f64, NU, NU>,
        dx_d: &[SVector<f64, NX>],
        n: usize,
        terminal: Option<(&SMatrix<f64, NX, NX>, &SVector<f64, NX>)>,
        force_baseline: bool,
    ) -> Result<SVector<f64, NU>, LqStatus> {
        self.horizon = 0;
        if n == 0 || n > self.k.len() || dx_d.len() < n {
            return Err(LqStatus::HorizonOutOfRange);
        }
        let finite = all_finite;
        if !(finite(phi.as_slice())
            && finite(gamma.as_slice())
            && finite(df.as_slice())
            && finite(q.as_slice())
            && finite(r.as_slice())
            && dx_d[..n].iter().all(|v| finite(v.as_slice()))
            && terminal.is_none_or(|(s, g)| finite(s.as_slice()) && finite(g.as_slice())))
        {
            return Err(LqStatus::NonFiniteInput);
        }
        self.phi = *phi;
        self.gamma = *gamma;
        self.df = *df;
        if force_baseline {
            return self.sweep::<false>(q, r, dx_d, n, terminal);
        }
        #[cfg(target_arch = "x86_64")]
        if has_avx2() {
            // SAFETY: the CPU has AVX2 (checked just above).
            return unsafe { self.sweep_avx2(q, r, dx_d, n, terminal) };
        }
        self.sweep::<false>(q, r, dx_d, n, terminal)
    }

    /// [`Self::solve`] on the baseline clone whatever the CPU (for the bench and the test
    /// that both clones give the same bits).
    #[doc(hidden)]
    #[allow(clippy::too_many_arguments)]
    pub fn solve_baseline_kernel(
        &mut self,
        phi: &SMatrix<f64, NX, NX>,
        gamma: &SMatrix<f64, NX, NU>,
        df: &SVector<f64, NX>,
        q: &SMatrix<f64, NX, NX>,
        r: &SMatrix<f64, NU, NU>,
        dx_d: &[SVector<f64, NX>],
        n: usize,
    ) -> Result<SVector<f64, NU>, LqStatus> {
        self.run(phi, gamma, df, q, r, dx_d, n, None, true)
    }

    /// The sweep compiled for AVX2 (4-wide vectors). Unfused multiply-adds like the baseline
    /// clone: same operations in the same order, so the same bits (FMA would be ≈ 8 % faster
    /// here and make results depend on the CPU).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn sweep_avx2(
        &mut self,
        q: &SMatrix<f64, NX, NX>,
        r: &SMatrix<f64, NU, NU>,
        dx_d: &[SVector<f64, NX>],
        n: usize,
        terminal: Option<(&SMatrix<f64, NX, NX>, &SVector<f64, NX>)>,
    ) -> Result<SVector<f64, NU>, LqStatus> {
        self.sweep::<false>(q, r, dx_d, n, terminal)
    }

    /// The backward sweep (module docs) on validated inputs; Φ, Γ, Δf* already stored.
    #[inline(always)]
    fn sweep<const F: bool>(
        &mut self,
        q: &SMatrix<f64, NX, NX>,
        r: &SMatrix<f64, NU, NU>,
        dx_d: &[SVector<f64, NX>],
        n: usize,
        terminal: Option<(&SMatrix<f64, NX, NX>, &SVector<f64, NX>)>,
    ) -> Result<SVector<f64, NU>, LqStatus> {
        use super::lq_kernels::{cholesky, gemm, gemv_acc, gemv_sub, madd, transpose, Mat};
        let phi: &Mat<NX, NX> = &self.phi.data.0;
        let gamma: &Mat<NX, NU> = &self.gamma.data.0;
        let df: &[f64; NX] = &self.df.data.0[0];
        let q: &Mat<NX, NX> = &q.data.0;
        let r: &Mat<NU, NU> = &r.data.0;
        let mut phi_t: Mat<NX, NX> = [[0.0; NX]; NX];
        let mut gamma_t: Mat<NU, NX> = [[0.0; NU]; NX];
        transpose(phi, &mut phi_t);
        transpose(gamma, &mut gamma_t);
        // S(k+N), g(k+N); `s_zero` skips the products of the first stage of `solve`.
        let mut s: Mat<NX, NX> = [[0.0; NX]; NX];
        let mut g = [0.0; NX];
        let mut s_zero = true;
        if let Some((s_n, g_n)) = terminal {
            let a = &s_n.data.0;
            for j in 0..NX {
                for i in 0..NX {
                    s[j][i] = 0.5 * (a[j][i] + a[i][j]);
                }
            }
            g = g_n.data.0[0];
            s_zero = false;
        }
        let mut xg: Mat<NX, NU> = [[0.0; NX]; NU]; // S Γ
        let mut xp: Mat<NX, NX> = [[0.0; NX]; NX]; // S Φ
        let mut m: Mat<NU, NU> = [[0.0; NU]; NU]; // R + Γᵀ S Γ
        let mut pt: Mat<NX, NU> = [[0.0; NX]; NU]; // Pᵀ = Φᵀ S Γ
        let mut t: Mat<NX, NX> = [[0.0; NX]; NX]; // Q + Φᵀ S Φ
        let mut lu: Mat<NU, NU> = [[0.0; NU]; NU];
        let mut inv_d = [0.0; NU];
        let mut y: Mat<NX, NU> = [[0.0; NX]; NU]; // Pᵀ Lu⁻ᵀ
        let mut kt: Mat<NX, NU> = [[0.0; NX]; NU]; // Kᵀ = Y Lu⁻¹
        for i in (0..n).rev() {
            if s_zero {
                m = *r;
                pt = [[0.0; NX]; NU];
                t = *q;
            } else {
                gemm::<F, NX, NX, NU>(&s, gamma, None, &mut xg);
                gemm::<F, NU, NX, NU>(&gamma_t, &xg, Some(r), &mut m);
                gemm::<F, NX, NX, NU>(&phi_t, &xg, None, &mut pt);
                gemm::<F, NX, NX, NX>(&s, phi, None, &mut xp);
                gemm::<F, NX, NX, NX>(&phi_t, &xp, Some(q), &mut t);
            }
            if let Err(_j) = cholesky(&m, &mut lu, &mut inv_d) {
                // Rounding or a bad R / S_N; a non-finite S(i+1) is reported as such.
                return Err(if all_finite(s.as_flattened()) {
                    LqStatus::NotPositiveDefinite(i)
                } else {
                    LqStatus::NonFiniteResult(i + 1)
                });
            }
            // Y = Pᵀ Lu⁻ᵀ: Y Luᵀ = Pᵀ, column by column forward.
            for c in 0..NU {
                let mut col = pt[c];
                for p in 0..c {
                    let s_ = -lu[p][c];
                    for e in 0..NX {
                        col[e] = madd::<F>(y[p][e], s_, col[e]);
                    }
                }
                for v in col.iter_mut() {
                    *v *= inv_d[c];
                }
                y[c] = col;
            }
            // Kᵀ = Y Lu⁻¹: Kᵀ Lu = Y, column by column backward, and K stored (only K(k) if
            // that is all that is wanted).
            if i == 0 || !self.first_gain_only {
                for c in (0..NU).rev() {
                    let mut col = y[c];
                    for p in c + 1..NU {
                        let s_ = -lu[c][p];
                        for e in 0..NX {
                            col[e] = madd::<F>(kt[p][e], s_, col[e]);
                        }
                    }
                    for v in col.iter_mut() {
                        *v *= inv_d[c];
                    }
                    kt[c] = col;
                }
                transpose(&kt, &mut self.k[i].data.0);
            }
            // h = g(i+1) + S(i+1) Δf*, b = Γᵀ h, z = Lu⁻¹ b, u_f = −Lu⁻ᵀ z.
            let mut h = g;
            if !s_zero {
                gemv_acc::<F, NX, NX>(&s, df, &mut h);
            }
            let mut b = [0.0; NU];
            gemv_acc::<F, NU, NX>(&gamma_t, &h, &mut b);
            let mut z = [0.0; NU];
            for c in 0..NU {
                let mut v = b[c];
                for p in 0..c {
                    v = madd::<F>(-lu[p][c], z[p], v);
                }
                z[c] = v * inv_d[c];
            }
            let mut uf = [0.0; NU];
            for c in (0..NU).rev() {
                let mut v = z[c];
                for p in c + 1..NU {
                    v = madd::<F>(-lu[c][p], uf[p], v);
                }
                uf[c] = v * inv_d[c];
            }
            for v in uf.iter_mut() {
                *v = -*v;
            }
            // g(i) = Φᵀ h − Y z − Q Δx_d(i)
            let mut g_new = [0.0; NX];
            gemv_acc::<F, NX, NX>(&phi_t, &h, &mut g_new);
            gemv_sub::<F, NX, NU>(&y, &z, &mut g_new);
            gemv_sub::<F, NX, NX>(q, &dx_d[i].data.0[0], &mut g_new);
            g = g_new;
            // S(i) = Q + Φᵀ S Φ − Y Yᵀ
            for j in 0..NX {
                let mut col = t[j];
                for p in 0..NU {
                    let s_ = -y[p][j];
                    for e in 0..NX {
                        col[e] = madd::<F>(y[p][e], s_, col[e]);
                    }
                }
                s[j] = col;
            }
            // Keep S exactly symmetric (lower triangle mirrored): an antisymmetric rounding
            // part would propagate as Φᵀ A Φ, undamped by the feedback, and grow with an
            // unstable Φ.
            for j in 1..NX {
                for i in 0..j {
                    s[j][i] = s[i][j];
                }
            }
            s_zero = false;
            self.uf[i] = SVector::from(uf);
        }
        // One check of everything the solve hands out (a non-finite value anywhere in the
        // recursion reaches the stored gains or the final S, g).
        if !(all_finite(s.as_flattened()) && all_finite(&g)) {
            return Err(LqStatus::NonFiniteResult(0));
        }
        for i in (0..n).rev() {
            let k_ok = (i > 0 && self.first_gain_only) || all_finite(self.k[i].as_slice());
            if !(k_ok && all_finite(self.uf[i].as_slice())) {
                return Err(LqStatus::NonFiniteResult(i));
            }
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
        if i < self.horizon && (i == 0 || !self.first_gain_only) {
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
    /// entries and returns how many (none on a [`Self::first_gain_only`] workspace).
    pub fn rollout(
        &self,
        du: &mut [SVector<f64, NU>],
        mut dx: Option<&mut [SVector<f64, NX>]>,
    ) -> usize {
        if self.first_gain_only {
            return 0;
        }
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
