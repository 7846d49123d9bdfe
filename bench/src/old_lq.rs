//! The LQ sweep as it was before issue 14 (commit 9c3d78d, `crates/amtc-core/src/lq.rs`),
//! kept only as the baseline of `lq.speedup_vs_previous`: it forms `L = Φ − Γ K` explicitly,
//! does two 13³ products for S, solves with M twice, symmetrizes and scans for non-finite
//! values every stage, all with nalgebra's generic fixed-size operators. Not in the library.

use nalgebra::{SMatrix, SVector};

/// The previous sweep's workspace (gains and feed-forwards of the horizon).
pub struct OldLqSweep<const NX: usize, const NU: usize> {
    k: Vec<SMatrix<f64, NU, NX>>,
    uf: Vec<SVector<f64, NU>>,
}

impl<const NX: usize, const NU: usize> OldLqSweep<NX, NU> {
    pub fn new(max_horizon: usize) -> Self {
        let h = max_horizon.max(1);
        OldLqSweep {
            k: vec![SMatrix::zeros(); h],
            uf: vec![SVector::zeros(); h],
        }
    }

    /// `u_f(k)`, or `None` where the old code returned an error.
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
    ) -> Option<SVector<f64, NU>> {
        if n == 0 || n > self.k.len() || dx_d.len() < n {
            return None;
        }
        let finite = |s: &[f64]| s.iter().all(|v| v.is_finite());
        if !(finite(phi.as_slice())
            && finite(gamma.as_slice())
            && finite(df.as_slice())
            && finite(q.as_slice())
            && finite(r.as_slice())
            && dx_d[..n].iter().all(|v| finite(v.as_slice())))
        {
            return None;
        }
        let mut s_next = SMatrix::<f64, NX, NX>::zeros();
        let mut g_next = SVector::<f64, NX>::zeros();
        for i in (0..n).rev() {
            let gts = gamma.transpose() * s_next;
            let m = r + gts * gamma;
            let chol = m.cholesky()?;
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
                return None;
            }
            self.k[i] = k_i;
            self.uf[i] = uf_i;
            s_next = (s_i + s_i.transpose()) * 0.5;
            g_next = g_i;
        }
        Some(self.uf[0])
    }
}
