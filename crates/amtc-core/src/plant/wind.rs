//! Wind disturbance of the plant (SPEC §3): a steady NED wind plus optional Dryden
//! turbulence per MIL-F-8785C, low altitude (below 1000 ft).
//!
//! Length scales: `L_w = h`, `L_u = L_v = h / (0.177 + 0.000823 h)^1.2`; intensities from the
//! vertical one: `σ_u = σ_v = σ_w / (0.177 + 0.000823 h)^0.4` (h in ft, floored at 10 ft).
//! Shaping filters (one-sided spectra, `∫₀^∞ Φ dω = σ²`):
//! `H_u = σ_u sqrt(2L_u/(πV)) / (1 + (L_u/V)s)`,
//! `H_{v,w} = σ sqrt(L/(πV)) (1 + √3 (L/V)s) / (1 + (L/V)s)²`.
//! Discretization is exact for a zero-mean white-noise input: the u filter as a first-order
//! Gauss–Markov process, the v and w filters as 2-state systems whose transition matrix and
//! process-noise covariance come from Van Loan's matrix exponential, recomputed every
//! sample because V, h and dt may change. The filters divide by airspeed, so V is floored
//! at `min_airspeed_ft_s` (default 10 ft/s) for hover. Gusts are generated along the
//! heading (u forward, v right, w down, in the horizontal heading frame) and rotated to NED.

use nalgebra::{Matrix2, Matrix4, Vector2};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::error::{in_range, positive, AmtcError, Result};
use crate::state::Vec3;

/// Dryden turbulence generator with its filter states and random source.
#[derive(Debug, Clone)]
pub struct Dryden {
    sigma_w_ft_s: f64,
    min_airspeed_ft_s: f64,
    rng: ChaCha8Rng,
    /// u filter output (ft/s).
    u_state: f64,
    /// v and w filter states (controllable canonical form, see `second_order`).
    v_state: Vector2<f64>,
    w_state: Vector2<f64>,
}

/// `x1' = x2, x2' = −x1/T² − 2x2/T + n`, output `y = g (x1 + √3 T x2)/T²`, where n is
/// white with two-sided intensity π (so that `∫₀^∞ |H|² dω` is the output variance).
/// Returns (Φ, Q_d) over `h`.
fn second_order(t: f64, h: f64) -> (Matrix2<f64>, Matrix2<f64>) {
    let a = Matrix2::new(0.0, 1.0, -1.0 / (t * t), -2.0 / t);
    let q = std::f64::consts::PI;
    // Van Loan: M = [[-A, Q],[0, Aᵀ]] h; exp(M) = [[·, Φ⁻¹Q_d],[0, Φᵀ]].
    let mut m = Matrix4::zeros();
    m.fixed_view_mut::<2, 2>(0, 0).copy_from(&(-a * h));
    m[(1, 3)] = q * h;
    m.fixed_view_mut::<2, 2>(2, 2)
        .copy_from(&(a.transpose() * h));
    let e = m.exp();
    let phi = e.fixed_view::<2, 2>(2, 2).transpose();
    let qd = phi * e.fixed_view::<2, 2>(0, 2);
    // Symmetrize against round-off.
    let qd = (qd + qd.transpose()) * 0.5;
    (phi, qd)
}

/// A sample of N(0, Q) for a 2×2 covariance, via a guarded Cholesky factor.
fn sample_2(rng: &mut ChaCha8Rng, qd: &Matrix2<f64>) -> Vector2<f64> {
    let n1: f64 = StandardNormal.sample(rng);
    let n2: f64 = StandardNormal.sample(rng);
    let l11 = qd[(0, 0)].max(0.0).sqrt();
    let l21 = if l11 > 0.0 { qd[(1, 0)] / l11 } else { 0.0 };
    let l22 = (qd[(1, 1)] - l21 * l21).max(0.0).sqrt();
    Vector2::new(l11 * n1, l21 * n1 + l22 * n2)
}

impl Dryden {
    /// Turbulence of vertical intensity `sigma_w_ft_s` (MIL-F-8785C: 0.1 × wind at 20 ft),
    /// driven by a ChaCha8 generator seeded with `seed`; airspeed floor 10 ft/s.
    ///
    /// # Errors
    /// [`AmtcError::Config`] if the intensity is negative or not finite.
    pub fn new(sigma_w_ft_s: f64, seed: u64) -> Result<Dryden> {
        Self::with_airspeed_floor(sigma_w_ft_s, seed, 10.0)
    }

    /// As [`Dryden::new`] with another airspeed floor for the shaping filters.
    ///
    /// # Errors
    /// [`AmtcError::Config`] for a negative or non-finite intensity, or a floor that is
    /// not positive and finite.
    pub fn with_airspeed_floor(
        sigma_w_ft_s: f64,
        seed: u64,
        min_airspeed_ft_s: f64,
    ) -> Result<Dryden> {
        if !in_range(sigma_w_ft_s, 0.0, 100.0) {
            return Err(AmtcError::config(
                "wind",
                "turbulence.sigma_w_ft_s",
                sigma_w_ft_s,
                "must lie in [0, 100] ft/s",
            ));
        }
        if !positive(min_airspeed_ft_s) {
            return Err(AmtcError::config(
                "wind",
                "turbulence.min_airspeed_ft_s",
                min_airspeed_ft_s,
                "must be positive",
            ));
        }
        Ok(Dryden {
            sigma_w_ft_s,
            min_airspeed_ft_s,
            rng: ChaCha8Rng::seed_from_u64(seed),
            u_state: 0.0,
            v_state: Vector2::zeros(),
            w_state: Vector2::zeros(),
        })
    }

    /// MIL-F-8785C low-altitude scales at altitude `altitude_ft`:
    /// `(L_u, L_v, L_w, σ_u, σ_v, σ_w)`.
    pub fn scales(&self, altitude_ft: f64) -> (f64, f64, f64, f64, f64, f64) {
        let h = if altitude_ft >= 10.0 {
            altitude_ft.min(1000.0)
        } else {
            10.0
        };
        let k = 0.177 + 0.000823 * h;
        let l_uv = h / k.powf(1.2);
        let s_uv = self.sigma_w_ft_s / k.powf(0.4);
        (l_uv, l_uv, h, s_uv, s_uv, self.sigma_w_ft_s)
    }

    /// Advance by `dt_s` and return the gust (forward, right, down) in the heading frame.
    pub fn advance(&mut self, dt_s: f64, airspeed_ft_s: f64, altitude_ft: f64) -> Vec3 {
        let v = if airspeed_ft_s >= self.min_airspeed_ft_s && airspeed_ft_s.is_finite() {
            airspeed_ft_s
        } else {
            self.min_airspeed_ft_s
        };
        if !(dt_s > 0.0 && dt_s.is_finite()) {
            return self.output(v, altitude_ft);
        }
        let (l_u, l_v, l_w, s_u, _, _) = self.scales(altitude_ft);
        // u: exact first-order Gauss–Markov with stationary variance σ_u².
        let decay = (-v * dt_s / l_u).exp();
        let n: f64 = StandardNormal.sample(&mut self.rng);
        self.u_state = decay * self.u_state + s_u * (1.0 - decay * decay).max(0.0).sqrt() * n;
        let (phi_v, q_v) = second_order(l_v / v, dt_s);
        let nv = sample_2(&mut self.rng, &q_v);
        self.v_state = phi_v * self.v_state + nv;
        let (phi_w, q_w) = second_order(l_w / v, dt_s);
        let nw = sample_2(&mut self.rng, &q_w);
        self.w_state = phi_w * self.w_state + nw;
        self.output(v, altitude_ft)
    }

    fn output(&self, v: f64, altitude_ft: f64) -> Vec3 {
        let (_, l_v, l_w, _, s_v, s_w) = self.scales(altitude_ft);
        let y = |x: &Vector2<f64>, l: f64, sigma: f64| {
            let t = l / v;
            let g = sigma * (l / (std::f64::consts::PI * v)).sqrt();
            g * (x[0] + 3f64.sqrt() * t * x[1]) / (t * t)
        };
        Vec3::new(
            self.u_state,
            y(&self.v_state, l_v, s_v),
            y(&self.w_state, l_w, s_w),
        )
    }
}

/// Steady wind plus optional turbulence.
#[derive(Debug, Clone)]
pub struct WindModel {
    /// Steady wind (velocity of the air), NED ft/s.
    pub steady_ned_ft_s: Vec3,
    pub turbulence: Option<Dryden>,
}

impl WindModel {
    /// No wind.
    pub fn calm() -> WindModel {
        WindModel {
            steady_ned_ft_s: Vec3::zeros(),
            turbulence: None,
        }
    }

    /// Steady wind only.
    pub fn steady(steady_ned_ft_s: Vec3) -> WindModel {
        WindModel {
            steady_ned_ft_s,
            turbulence: None,
        }
    }

    /// Advance the turbulence by `dt_s` and return the total wind, NED ft/s.
    /// Allocation-free; never panics.
    pub fn sample(
        &mut self,
        dt_s: f64,
        airspeed_ft_s: f64,
        altitude_ft: f64,
        heading_rad: f64,
    ) -> Vec3 {
        match &mut self.turbulence {
            None => self.steady_ned_ft_s,
            Some(d) => {
                let g = d.advance(dt_s, airspeed_ft_s, altitude_ft);
                let (s, c) = if heading_rad.is_finite() {
                    heading_rad.sin_cos()
                } else {
                    (0.0, 1.0)
                };
                self.steady_ned_ft_s + Vec3::new(c * g.x - s * g.y, s * g.x + c * g.y, g.z)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(seed: u64, n: usize, v: f64, h: f64) -> Vec<Vec3> {
        let mut w = WindModel {
            steady_ned_ft_s: Vec3::new(5.0, -2.0, 0.0),
            turbulence: Some(Dryden::new(3.0, seed).unwrap()),
        };
        (0..n).map(|_| w.sample(0.02, v, h, 0.3)).collect()
    }

    #[test]
    fn same_seed_bit_identical_other_seed_differs() {
        let a = run(7, 500, 30.0, 100.0);
        let b = run(7, 500, 30.0, 100.0);
        let c = run(8, 500, 30.0, 100.0);
        assert!(a.iter().zip(&b).all(|(x, y)| x == y));
        assert!(a.iter().zip(&c).filter(|(x, y)| x != y).count() > 490);
        // A clone is a snapshot: it continues exactly as the original.
        let mut w = WindModel {
            steady_ned_ft_s: Vec3::zeros(),
            turbulence: Some(Dryden::new(3.0, 1).unwrap()),
        };
        for _ in 0..50 {
            w.sample(0.02, 20.0, 50.0, 0.0);
        }
        let mut w2 = w.clone();
        for _ in 0..50 {
            assert_eq!(
                w.sample(0.02, 20.0, 50.0, 0.0),
                w2.sample(0.02, 20.0, 50.0, 0.0)
            );
        }
    }

    /// Long-run variances of the heading-frame gusts match the MIL-F-8785C intensities
    /// (checks the exact discretization and the output scaling of all three filters),
    /// at two sample times (the statistics must not depend on dt).
    #[test]
    fn stationary_variance_matches_intensity() {
        for &dt in &[0.05, 0.2] {
            let mut d = Dryden::new(3.0, 42).unwrap();
            let (lu, _, lw, su, sv, sw) = d.scales(100.0);
            let v = 40.0;
            // Many correlation times: L/V is about 13 s for u and v at 100 ft.
            let n = (3000.0 * lu / v / dt) as usize;
            let mut acc = Vec3::zeros();
            let mut mean = Vec3::zeros();
            for _ in 0..1000 {
                d.advance(dt, v, 100.0); // burn-in from zero states
            }
            for _ in 0..n {
                let g = d.advance(dt, v, 100.0);
                mean += g;
                acc += g.component_mul(&g);
            }
            let nn = n as f64;
            mean /= nn;
            let var = acc / nn - mean.component_mul(&mean);
            for (got, want) in [(var.x, su * su), (var.y, sv * sv), (var.z, sw * sw)] {
                assert!(
                    (got / want - 1.0).abs() < 0.12,
                    "dt {dt}: variance {got} vs {want}"
                );
            }
            assert!(lw == 100.0);
        }
    }

    #[test]
    fn steady_only_and_bad_config() {
        let mut w = WindModel::steady(Vec3::new(1.0, 2.0, 3.0));
        assert_eq!(w.sample(0.02, 0.0, 0.0, 0.0), Vec3::new(1.0, 2.0, 3.0));
        assert!(Dryden::new(f64::NAN, 1).is_err());
        assert!(Dryden::new(-1.0, 1).is_err());
        // Hover (airspeed below the floor) and ground level stay finite.
        let mut d = Dryden::new(3.0, 3).unwrap();
        for _ in 0..100 {
            let g = d.advance(0.002, 0.0, 0.0);
            assert!(g.iter().all(|c| c.is_finite()));
        }
    }
}
