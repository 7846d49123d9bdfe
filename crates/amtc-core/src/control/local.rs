//! Low-level mode transition control, SPEC §6: the heading transform `T(x, ψ_x)`, the
//! tracking error `e(k) = T(x_d) − T(x)`, local LQR controllers `u = K_i e + u_trim,i`,
//! Gaussian mode memberships `μ_i(x) = exp(−(x − m_i)ᵀ Σ_iᵀ Σ_i (x − m_i))`, the check that
//! the regions `μ_i ≥ 0.5` are disjoint, the mode transition manager that picks the active
//! mode or transition, and the two baselines (switched LQR, single hover LQR).
//!
//! The membership vector: a mode membership sees the vehicle state in its own heading
//! frame, `z = T(x, x[ψ])` (see [`membership_vector`]): position rotated by the vehicle's
//! heading, ψ row identically 0, velocity as (forward, right, down) in the heading frame,
//! the rest (altitude, attitude, rates, rpm) as is. A mode centre `m_i` is therefore a trim
//! state trimmed at ψ = 0 (its NED velocity is then the heading-frame velocity). Because the
//! x, y and ψ rows of `z` carry no information about the flight condition, their Σ entries
//! must be zero (checked by [`ModeMembership::validate`]); with that, the membership space
//! is plain Euclidean (no wrapped coordinate) and the disjointness check is exact.

use crate::angles::wrap_pi;
use crate::error::{AmtcError, Result};
use crate::state::{all_finite, ix, Input, MatK, State, NU, NX};
use nalgebra::{SMatrix, SVector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// `μ ≥ 0.5` ⇔ exponent `≤ ln 2`.
const LN_2: f64 = std::f64::consts::LN_2;

/// Heading transform `T(x, ψ_x)` of SPEC §6: rotate (x, y) and (ẋ, ẏ) by
/// `A(ψ_x) = [[cos ψ_x, sin ψ_x], [−sin ψ_x, cos ψ_x]]` (NED → heading frame), replace ψ by
/// `wrap(ψ − ψ_x)`, leave the other elements unchanged.
#[inline]
pub fn heading_transform(x: &State, psi_x: f64) -> State {
    let (s, c) = psi_x.sin_cos();
    let mut t = *x;
    t[ix::X] = c * x[ix::X] + s * x[ix::Y];
    t[ix::Y] = -s * x[ix::X] + c * x[ix::Y];
    t[ix::VX] = c * x[ix::VX] + s * x[ix::VY];
    t[ix::VY] = -s * x[ix::VX] + c * x[ix::VY];
    t[ix::PSI] = wrap_pi(x[ix::PSI] - psi_x);
    t
}

/// Tracking error `e = T(x_d, ψ) − T(x, ψ)` with the ACTUAL heading `ψ = x[ψ]` (SPEC §6).
///
/// Position and velocity errors come out in the vehicle's heading frame (forward, right,
/// down); the ψ component is `wrap(ψ_d − ψ)`, so a heading near ±180° never flips.
#[inline]
pub fn tracking_error(x: &State, x_d: &State) -> State {
    let psi_x = x[ix::PSI];
    let mut e = heading_transform(x_d, psi_x) - heading_transform(x, psi_x);
    e[ix::PSI] = wrap_pi(e[ix::PSI]);
    e
}

/// The vector a [`ModeMembership`] sees: `T(x, x[ψ])`, the state in its own heading frame
/// (ψ row 0, velocity forward/right/down).
#[inline]
pub fn membership_vector(x: &State) -> State {
    heading_transform(x, x[ix::PSI])
}

/// Outcome of one controller evaluation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[must_use]
pub enum ControlStatus {
    /// `u` holds the control law's output.
    Ok,
    /// The state, the set point or the result was not finite; `u` holds `u_trim` instead.
    NonFinite,
}

/// Number of integrated error components (SPEC §6 integral action).
pub const NI: usize = 4;
/// Rows of the tracking error that are integrated: x, y, z (heading frame: along-track,
/// cross-track, down) and ψ.
pub const XI_ROWS: [usize; NI] = [ix::X, ix::Y, ix::Z, ix::PSI];
/// Integral gain `K_I` (5×4).
pub type MatKi = SMatrix<f64, NU, NI>;
/// Integrator state ξ (4).
pub type VecXi = SVector<f64, NI>;

fn zero_ki() -> MatKi {
    MatKi::zeros()
}

/// Run-time settings of the integral action shared by a controller's modes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IntegratorConfig {
    /// Integration step (the control period the LQI was designed for), s.
    pub dt_s: f64,
    /// Bound on |ξ| per component (ft·s, ft·s, ft·s, rad·s).
    pub xi_limit: [f64; NI],
    /// Actuator position limits: while a command is outside them, ξ is held (anti-windup).
    pub u_min: [f64; NU],
    /// Upper position limits.
    pub u_max: [f64; NU],
}

/// A mode's LQI design as the flight configuration carries it: `K_I` (5 rows of 4) and the
/// integrator's settings (the same in every mode of a flight; the first mode's are used).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IntegralDesign {
    /// `K_I`, 5 rows of 4.
    pub k_i: Vec<Vec<f64>>,
    /// Integration step, s.
    pub dt_s: f64,
    /// Bound on |ξ| per component.
    pub xi_limit: [f64; NI],
    /// Actuator lower limits.
    pub u_min: [f64; NU],
    /// Actuator upper limits.
    pub u_max: [f64; NU],
}

impl IntegralDesign {
    /// `K_I` as a matrix.
    ///
    /// # Errors
    /// [`AmtcError::Config`] for a wrong shape or a non-finite element.
    pub fn gain(&self, mode: &str) -> Result<MatKi> {
        if self.k_i.len() != NU || self.k_i.iter().any(|r| r.len() != NI) {
            return Err(AmtcError::config(
                "design",
                format!("modes.{mode}.integral.k_i"),
                "shape",
                "K_I must be 5×4",
            ));
        }
        let k = MatKi::from_fn(|r, c| self.k_i[r][c]);
        if !k.iter().all(|v| v.is_finite()) {
            return Err(AmtcError::config(
                "design",
                format!("modes.{mode}.integral.k_i"),
                "non-finite",
                "K_I must be finite",
            ));
        }
        Ok(k)
    }

    /// The integrator settings.
    pub fn config(&self) -> IntegratorConfig {
        IntegratorConfig {
            dt_s: self.dt_s,
            xi_limit: self.xi_limit,
            u_min: self.u_min,
            u_max: self.u_max,
        }
    }
}

/// The integrator state ξ of SPEC §6, one per controller, shared by every mode and blend
/// (so switching and blending stay bumpless): `ξ(k+1) = ξ(k) + dt · e(k)[XI_ROWS]`, clamped to
/// `±xi_limit`, and held (conditional integration, the anti-windup) in a step whose command
/// lies outside the actuator position limits or whose error is not finite.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Integrator {
    config: IntegratorConfig,
    xi: VecXi,
    held_steps: u64,
}

impl Integrator {
    /// An integrator at ξ = 0.
    ///
    /// # Errors
    /// [`AmtcError::Config`] (source `integrator`): `dt_s` not > 0, a limit not ≥ 0, or
    /// `u_min > u_max` (NaN fails).
    #[allow(clippy::neg_cmp_op_on_partial_ord)]
    pub fn new(config: IntegratorConfig) -> Result<Self> {
        if !(config.dt_s > 0.0 && config.dt_s.is_finite()) {
            return Err(AmtcError::config(
                "integrator",
                "dt_s",
                config.dt_s,
                "must be finite and > 0",
            ));
        }
        if !config.xi_limit.iter().all(|v| *v >= 0.0 && v.is_finite()) {
            return Err(AmtcError::config(
                "integrator",
                "xi_limit",
                format!("{:?}", config.xi_limit),
                "must be finite and ≥ 0",
            ));
        }
        if !(0..NU).all(|c| config.u_min[c] <= config.u_max[c]) {
            return Err(AmtcError::config(
                "integrator",
                "u_min",
                format!("{:?}", config.u_min),
                "must be ≤ u_max",
            ));
        }
        Ok(Integrator {
            config,
            xi: VecXi::zeros(),
            held_steps: 0,
        })
    }

    /// ξ.
    pub fn xi(&self) -> &VecXi {
        &self.xi
    }

    /// Steps in which ξ was held by the anti-windup.
    pub fn held_steps(&self) -> u64 {
        self.held_steps
    }

    /// Back to ξ = 0.
    pub fn reset(&mut self) {
        self.xi = VecXi::zeros();
    }

    /// Set ξ (a controller swap carries it over). Non-finite values are refused.
    pub fn set_xi(&mut self, xi: &VecXi) {
        if xi.iter().all(|v| v.is_finite()) {
            self.xi = *xi;
        }
    }

    /// Advance ξ with the step's error `e` and the command `u` it produced.
    /// Allocation-free; never panics.
    #[inline]
    pub fn update(&mut self, e: &State, u: &Input) {
        let c = &self.config;
        let saturated = (0..NU).any(|i| !(u[i] >= c.u_min[i] && u[i] <= c.u_max[i]));
        let finite = XI_ROWS.iter().all(|&r| e[r].is_finite());
        if saturated || !finite {
            self.held_steps += 1;
            return;
        }
        for (k, &r) in XI_ROWS.iter().enumerate() {
            let lim = c.xi_limit[k];
            self.xi[k] = (self.xi[k] + c.dt_s * e[r]).max(-lim).min(lim);
        }
    }
}

/// Local controller of one mode (SPEC §6): `u = K e + u_trim`, `e` from [`tracking_error`].
///
/// The gain is the discrete LQR gain designed for the state deviation `δx = x − x_trim`
/// with the law `u = u_trim − K_lqr δx`. With `e = x_d − x` (transformed) and `x_d` the trim
/// set point, `−δx = e`, so `K = K_lqr` (no sign change). `x_trim` is kept for the record
/// (and for the membership centre); the law itself only needs `K` and `u_trim`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LocalController {
    /// Mode name (e.g. `hover`, `fwd20`).
    pub name: String,
    /// Gain `K` (5×13), `u = K e + u_trim`.
    pub k: MatK,
    /// Trim state of the mode (heading frame, ψ = 0).
    pub x_trim: State,
    /// Trim actuator vector of the mode.
    pub u_trim: Input,
    /// Integral gain `K_I` (5×4) of the LQI design, `u = K e + K_I ξ + u_trim` (zero: none).
    #[serde(default = "zero_ki")]
    pub k_i: MatKi,
}

impl LocalController {
    /// A local controller.
    ///
    /// # Errors
    /// [`AmtcError::Config`] (field `k`, `x_trim` or `u_trim`) when an element is not finite.
    pub fn new(name: impl Into<String>, k: MatK, x_trim: State, u_trim: Input) -> Result<Self> {
        let c = LocalController {
            name: name.into(),
            k,
            x_trim,
            u_trim,
            k_i: MatKi::zeros(),
        };
        c.validate()?;
        Ok(c)
    }

    /// Check that every element is finite (use after deserializing).
    ///
    /// # Errors
    /// [`AmtcError::Config`] naming the controller and the non-finite field.
    pub fn validate(&self) -> Result<()> {
        let src = format!("controller {}", self.name);
        if !self.k.iter().all(|v| v.is_finite()) {
            return Err(AmtcError::config(
                src,
                "k",
                "non-finite",
                "gain must be finite",
            ));
        }
        if !self.k_i.iter().all(|v| v.is_finite()) {
            return Err(AmtcError::config(
                src.clone(),
                "k_i",
                "non-finite",
                "integral gain must be finite",
            ));
        }
        if !all_finite(&self.x_trim) {
            return Err(AmtcError::config(
                src,
                "x_trim",
                "non-finite",
                "trim state must be finite",
            ));
        }
        if !all_finite(&self.u_trim) {
            return Err(AmtcError::config(
                src,
                "u_trim",
                "non-finite",
                "trim input must be finite",
            ));
        }
        Ok(())
    }

    /// `u = K e + u_trim` with `e = tracking_error(x, x_d)`.
    #[inline]
    pub fn compute(&self, x: &State, x_d: &State, u: &mut Input) -> ControlStatus {
        self.compute_from_error(&tracking_error(x, x_d), u)
    }

    /// `u = K e + u_trim` from a precomputed tracking error (the ACM evaluates two local
    /// controllers on the same `e`). A non-finite result is replaced by `u_trim`.
    #[inline]
    pub fn compute_from_error(&self, e: &State, u: &mut Input) -> ControlStatus {
        let v = self.k * e + self.u_trim;
        if all_finite(&v) {
            *u = v;
            ControlStatus::Ok
        } else {
            *u = self.u_trim;
            ControlStatus::NonFinite
        }
    }

    /// `u = K e + K_I ξ + u_trim` (LQI, SPEC §6). A non-finite result is replaced by `u_trim`.
    #[inline]
    pub fn compute_with_integral(&self, e: &State, xi: &VecXi, u: &mut Input) -> ControlStatus {
        let v = self.k * e + self.k_i * xi + self.u_trim;
        if all_finite(&v) {
            *u = v;
            ControlStatus::Ok
        } else {
            *u = self.u_trim;
            ControlStatus::NonFinite
        }
    }
}

/// Gaussian mode membership of SPEC §6, evaluated on the [`membership_vector`]
/// `z = T(x, x[ψ])`: `μ(z) = exp(−Σ_r (σ_r (z_r − m_r))²)`.
///
/// `sigma` holds the diagonal of Σ (inverse deviations, ≥ 0); a zero entry means the
/// component does not define the mode. The x, y and ψ entries must be zero (those rows of
/// `z` are the heading-rotated position and a constant 0).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModeMembership {
    /// Centre: the mode's trim state in the heading frame (trimmed at ψ = 0).
    pub m: State,
    /// Diagonal of Σ, ≥ 0.
    pub sigma: State,
}

impl ModeMembership {
    /// A membership function.
    ///
    /// # Errors
    /// As [`ModeMembership::validate`].
    pub fn new(m: State, sigma: State) -> Result<Self> {
        let mm = ModeMembership { m, sigma };
        mm.validate("mode")?;
        Ok(mm)
    }

    /// Check the centre is finite, Σ is finite and ≥ 0, and Σ is zero on x, y, ψ.
    ///
    /// # Errors
    /// [`AmtcError::Config`] with source `name`, field `m[r]` or `sigma[r]`.
    pub fn validate(&self, name: &str) -> Result<()> {
        for r in 0..NX {
            if !self.m[r].is_finite() {
                return Err(AmtcError::config(
                    name,
                    format!("m[{r}]"),
                    self.m[r],
                    "must be finite",
                ));
            }
            let s = self.sigma[r];
            if !in_range_nonneg(s) {
                return Err(AmtcError::config(
                    name,
                    format!("sigma[{r}]"),
                    s,
                    "must be finite and >= 0",
                ));
            }
            if (r == ix::X || r == ix::Y || r == ix::PSI) && s != 0.0 {
                return Err(AmtcError::config(
                    name,
                    format!("sigma[{r}]"),
                    s,
                    "must be 0: x, y and psi of the heading-frame state do not define a mode",
                ));
            }
        }
        Ok(())
    }

    /// Exponent `Σ_r (σ_r (z_r − m_r))²` on a membership vector `z` (μ = exp(−exponent)).
    /// Ranking modes by the exponent instead of μ keeps the order when μ underflows.
    #[inline]
    pub fn exponent_of_vector(&self, z: &State) -> f64 {
        let mut s = 0.0;
        for r in 0..NX {
            let d = self.sigma[r] * (z[r] - self.m[r]);
            if self.sigma[r] != 0.0 {
                s += d * d;
            }
        }
        s
    }

    /// μ on a membership vector `z` (already in the heading frame).
    #[inline]
    pub fn mu_of_vector(&self, z: &State) -> f64 {
        (-self.exponent_of_vector(z)).exp()
    }

    /// μ of a vehicle state `x` (NED): `mu_of_vector(membership_vector(x))`.
    #[inline]
    pub fn mu(&self, x: &State) -> f64 {
        self.mu_of_vector(&membership_vector(x))
    }

    /// Whether a vehicle state `x` (NED) lies in this mode's region `μ ≥ 0.5` — the test the
    /// mode transition manager applies (exponent `≤ ln 2`).
    #[inline]
    pub fn in_region(&self, x: &State) -> bool {
        self.exponent_of_vector(&membership_vector(x)) <= LN_2
    }
}

#[inline]
fn in_range_nonneg(v: f64) -> bool {
    v >= 0.0 && v.is_finite()
}

/// Number of points on each centre-to-centre segment in [`check_modes_disjoint`].
const SEGMENT_POINTS: usize = 2001;
/// Seeded random samples per pair in [`check_modes_disjoint`].
const RANDOM_SAMPLES: usize = 4000;

/// Check that the regions `μ_i ≥ 0.5` of a mode set do not overlap (SPEC §6).
///
/// For every pair (i, j) three tests run, any of which rejects the set:
/// 1. the straight segment between the centres, at 2001 points;
/// 2. the exact test: the minimum over z of `max(f_i(z), f_j(z))` (f the exponents) lies on
///    the curve of minimizers of `(1−s) f_i + s f_j`, s ∈ [0, 1], where `f_i − f_j` changes
///    sign; it is found by bisection and compared with ln 2 (the regions are axis-aligned
///    ellipsoidal cylinders, so this is exact);
/// 3. 4000 seeded random points (fixed seed: deterministic) spread around the segment on
///    the scale of the two regions.
///
/// # Errors
/// [`AmtcError::Config`] with source `modes`, field `modes`, value `"<a> & <b>"` naming the
/// two overlapping modes; or the error of [`ModeMembership::validate`] for a bad mode.
pub fn check_modes_disjoint<S: AsRef<str>>(modes: &[(S, ModeMembership)]) -> Result<()> {
    for (name, m) in modes {
        m.validate(name.as_ref())?;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(0x616d_7463);
    for a in 0..modes.len() {
        for b in (a + 1)..modes.len() {
            let (na, ma) = (&modes[a].0, &modes[a].1);
            let (nb, mb) = (&modes[b].0, &modes[b].1);
            let overlap =
                |z: &State| ma.exponent_of_vector(z) <= LN_2 && mb.exponent_of_vector(z) <= LN_2;
            let fail = |how: &str, z: &State| {
                Err(AmtcError::config(
                    "modes",
                    "modes",
                    format!("{} & {}", na.as_ref(), nb.as_ref()),
                    format!(
                        "regions mu >= 0.5 overlap ({how}: mu = {:.4} and {:.4})",
                        ma.mu_of_vector(z),
                        mb.mu_of_vector(z)
                    ),
                ))
            };
            // 1. segment between centres
            for p in 0..SEGMENT_POINTS {
                let t = p as f64 / (SEGMENT_POINTS - 1) as f64;
                let z = ma.m + (mb.m - ma.m) * t;
                if overlap(&z) {
                    return fail("on the segment between centres", &z);
                }
            }
            // 2. exact minimax along the Pareto curve
            let z = minimax_point(ma, mb);
            if overlap(&z) {
                return fail("closest point of the two regions", &z);
            }
            // 3. seeded random samples around the segment
            let mut z = State::zeros();
            for _ in 0..RANDOM_SAMPLES {
                let t: f64 = rng.random();
                for r in 0..NX {
                    let scale = region_scale(ma.sigma[r]).max(region_scale(mb.sigma[r]));
                    let u: f64 = rng.random::<f64>() * 2.0 - 1.0;
                    z[r] = ma.m[r] + (mb.m[r] - ma.m[r]) * t + u * scale;
                }
                if overlap(&z) {
                    return fail("at a random sample", &z);
                }
            }
        }
    }
    Ok(())
}

/// Half-width of a region `μ ≥ 0.5` along one axis (0 where the axis is unconstrained).
fn region_scale(sigma: f64) -> f64 {
    if sigma > 0.0 {
        LN_2.sqrt() / sigma
    } else {
        0.0
    }
}

/// Point on the curve of minimizers of `(1−s) f_a + s f_b` where `f_a = f_b` (or an end):
/// the minimizer of `max(f_a, f_b)`.
fn minimax_point(a: &ModeMembership, b: &ModeMembership) -> State {
    let point = |s: f64| {
        let mut z = State::zeros();
        for r in 0..NX {
            let (wa, wb) = (a.sigma[r] * a.sigma[r], b.sigma[r] * b.sigma[r]);
            z[r] = if wa == 0.0 {
                b.m[r]
            } else if wb == 0.0 {
                a.m[r]
            } else {
                ((1.0 - s) * wa * a.m[r] + s * wb * b.m[r]) / ((1.0 - s) * wa + s * wb)
            };
        }
        z
    };
    // h(s) = f_a − f_b rises from ≤ 0 at s = 0 to ≥ 0 at s = 1.
    let h = |s: f64| {
        let z = point(s);
        a.exponent_of_vector(&z) - b.exponent_of_vector(&z)
    };
    if h(0.0) >= 0.0 {
        return point(0.0);
    }
    if h(1.0) <= 0.0 {
        return point(1.0);
    }
    let (mut lo, mut hi) = (0.0, 1.0);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if h(mid) < 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    point(0.5 * (lo + hi))
}

/// Which controller the mode transition manager selects.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Active {
    /// Local mode `l` (`μ_l ≥ 0.5`): use its local controller.
    Mode(usize),
    /// Transition between the two modes of highest μ, ordered `i < j` by mode index (the
    /// order of the mode list; the ACM's `α = g₂` weighs mode `j`). `configured` says whether
    /// an ACM exists for the pair; if not, the fallback is the local controller `dominant`
    /// (the one of the two with the higher μ; ties go to `i`).
    Transition {
        i: usize,
        j: usize,
        configured: bool,
        dominant: usize,
    },
}

impl Active {
    /// The local controller to use when no ACM runs: the mode itself, or `dominant`.
    #[inline]
    pub fn fallback_mode(&self) -> usize {
        match *self {
            Active::Mode(l) => l,
            Active::Transition { dominant, .. } => dominant,
        }
    }
}

/// Mode transition manager of SPEC §6.
///
/// Each update computes every mode's exponent on [`membership_vector`]`(x)`. If the best
/// mode has `μ ≥ 0.5` it is active; otherwise the transition between the two best modes is.
/// Modes are ranked by exponent (smallest first; ties to the lower index), which is the μ
/// order without underflow ties far from every mode. A non-finite state keeps the previous
/// selection (initially `Mode(0)`) and is counted in [`ModeTransitionManager::rejected_samples`].
/// Entering a transition pair that has no ACM is counted (once per entry) in
/// [`ModeTransitionManager::unconfigured_events`] for the caller to log.
#[derive(Debug, Clone, PartialEq)]
pub struct ModeTransitionManager {
    names: Vec<String>,
    modes: Vec<ModeMembership>,
    /// n×n, symmetric: an ACM exists for (i, j).
    configured: Vec<bool>,
    mu: Vec<f64>,
    exponent: Vec<f64>,
    active: Active,
    changed: bool,
    rejected_samples: u64,
    unconfigured_events: u64,
}

impl ModeTransitionManager {
    /// Build from named modes and the pairs that have an ACM (by mode name, either order).
    ///
    /// # Errors
    /// [`AmtcError::Config`]: fewer than one mode, duplicate names, a transition naming an
    /// unknown mode or a mode with itself, or overlapping modes ([`check_modes_disjoint`]).
    pub fn new<S: AsRef<str>, T: AsRef<str>>(
        modes: &[(S, ModeMembership)],
        transitions: &[(T, T)],
    ) -> Result<Self> {
        if modes.is_empty() {
            return Err(AmtcError::config(
                "modes",
                "modes",
                "[]",
                "at least one mode is required",
            ));
        }
        let names: Vec<String> = modes.iter().map(|(n, _)| n.as_ref().to_string()).collect();
        for (a, n) in names.iter().enumerate() {
            if names[..a].contains(n) {
                return Err(AmtcError::config(
                    "modes",
                    "modes",
                    n,
                    "duplicate mode name",
                ));
            }
        }
        check_modes_disjoint(modes)?;
        let n = names.len();
        let mut configured = vec![false; n * n];
        for (t, (a, b)) in transitions.iter().enumerate() {
            let find = |s: &str| names.iter().position(|m| m == s);
            let field = format!("transitions[{t}]");
            let (ia, ib) = match (find(a.as_ref()), find(b.as_ref())) {
                (Some(ia), Some(ib)) => (ia, ib),
                _ => {
                    return Err(AmtcError::config(
                        "modes",
                        field,
                        format!("{} -> {}", a.as_ref(), b.as_ref()),
                        "unknown mode name",
                    ))
                }
            };
            if ia == ib {
                return Err(AmtcError::config(
                    "modes",
                    field,
                    a.as_ref(),
                    "a transition needs two different modes",
                ));
            }
            configured[ia * n + ib] = true;
            configured[ib * n + ia] = true;
        }
        Ok(ModeTransitionManager {
            names,
            modes: modes.iter().map(|(_, m)| m.clone()).collect(),
            configured,
            mu: vec![0.0; n],
            exponent: vec![f64::INFINITY; n],
            active: Active::Mode(0),
            changed: false,
            rejected_samples: 0,
            unconfigured_events: 0,
        })
    }

    /// Select the active mode or transition for state `x` (NED). Allocation-free.
    pub fn update(&mut self, x: &State) -> Active {
        if !all_finite(x) {
            self.rejected_samples += 1;
            self.changed = false;
            return self.active;
        }
        let z = membership_vector(x);
        let (mut best, mut second) = (usize::MAX, usize::MAX);
        for (l, m) in self.modes.iter().enumerate() {
            let s = m.exponent_of_vector(&z);
            self.exponent[l] = s;
            self.mu[l] = (-s).exp();
            if best == usize::MAX || s < self.exponent[best] {
                second = best;
                best = l;
            } else if second == usize::MAX || s < self.exponent[second] {
                second = l;
            }
        }
        let new = if self.exponent[best] <= LN_2 || second == usize::MAX {
            Active::Mode(best)
        } else {
            let (i, j) = if best < second {
                (best, second)
            } else {
                (second, best)
            };
            let n = self.modes.len();
            Active::Transition {
                i,
                j,
                configured: self.configured[i * n + j],
                dominant: best,
            }
        };
        self.changed = new != self.active;
        if let Active::Transition {
            i,
            j,
            configured: false,
            ..
        } = new
        {
            let same_pair = matches!(self.active, Active::Transition { i: pi, j: pj, .. } if (pi, pj) == (i, j));
            if !same_pair {
                self.unconfigured_events += 1;
            }
        }
        self.active = new;
        new
    }

    /// The last selection.
    pub fn active(&self) -> Active {
        self.active
    }
    /// Whether the last update changed the selection (including the fallback `dominant`).
    pub fn changed(&self) -> bool {
        self.changed
    }
    /// μ of every mode at the last valid update.
    pub fn mu(&self) -> &[f64] {
        &self.mu
    }
    /// Mode names, in index order.
    pub fn names(&self) -> &[String] {
        &self.names
    }
    /// The memberships, in index order.
    pub fn modes(&self) -> &[ModeMembership] {
        &self.modes
    }
    /// Whether an ACM is configured for (i, j) (either order; false out of range).
    pub fn is_configured(&self, i: usize, j: usize) -> bool {
        let n = self.modes.len();
        i < n && j < n && self.configured[i * n + j]
    }
    /// Non-finite states seen (each kept the previous selection).
    pub fn rejected_samples(&self) -> u64 {
        self.rejected_samples
    }
    /// Times an unconfigured transition was entered (the fallback controller ran).
    pub fn unconfigured_events(&self) -> u64 {
        self.unconfigured_events
    }
}

/// Index of the mode with the smallest exponent (highest μ) on `z`; `None` if none is
/// finite. Ties go to the lower index.
#[inline]
fn best_mode(modes: &[ModeMembership], z: &State) -> Option<usize> {
    let mut best: Option<(usize, f64)> = None;
    for (l, m) in modes.iter().enumerate() {
        let s = m.exponent_of_vector(z);
        if s.is_nan() {
            continue;
        }
        match best {
            Some((_, sb)) if s >= sb => {}
            _ => best = Some((l, s)),
        }
    }
    best.map(|(l, _)| l)
}

/// Switched (gain-scheduled by selection) baseline: the local controller of the mode with
/// the highest μ runs alone, with no blending. Allocation-free.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SwitchedController {
    controllers: Vec<LocalController>,
    memberships: Vec<ModeMembership>,
    last_mode: usize,
    #[serde(default)]
    integrator: Option<Integrator>,
}

impl SwitchedController {
    /// Build from (controller, membership) pairs, one per mode.
    ///
    /// # Errors
    /// [`AmtcError::Config`]: no modes, a bad controller or membership, or overlapping modes.
    pub fn new(modes: Vec<(LocalController, ModeMembership)>) -> Result<Self> {
        if modes.is_empty() {
            return Err(AmtcError::config(
                "modes",
                "modes",
                "[]",
                "at least one mode is required",
            ));
        }
        for (c, _) in &modes {
            c.validate()?;
        }
        let named: Vec<(&str, ModeMembership)> = modes
            .iter()
            .map(|(c, m)| (c.name.as_str(), m.clone()))
            .collect();
        check_modes_disjoint(&named)?;
        let (controllers, memberships) = modes.into_iter().unzip();
        Ok(SwitchedController {
            controllers,
            memberships,
            last_mode: 0,
            integrator: None,
        })
    }

    /// Switch integral action on (ξ = 0), shared by every mode.
    pub fn set_integrator(&mut self, integrator: Integrator) {
        self.integrator = Some(integrator);
    }

    /// The integrator, when integral action is on.
    pub fn integrator(&self) -> Option<&Integrator> {
        self.integrator.as_ref()
    }

    /// Compute `u` with the highest-μ mode's controller; returns that mode's index and the
    /// status. A non-finite state keeps the last mode and returns its `u_trim`.
    pub fn compute(&mut self, x: &State, x_d: &State, u: &mut Input) -> (usize, ControlStatus) {
        if all_finite(x) {
            if let Some(l) = best_mode(&self.memberships, &membership_vector(x)) {
                self.last_mode = l;
            }
        }
        let l = self.last_mode;
        match (self.controllers.get(l), self.integrator.as_mut()) {
            (Some(c), None) => (l, c.compute(x, x_d, u)),
            (Some(c), Some(int)) => {
                let e = tracking_error(x, x_d);
                let st = c.compute_with_integral(&e, int.xi(), u);
                int.update(&e, u);
                (l, st)
            }
            (None, _) => (l, ControlStatus::NonFinite),
        }
    }

    /// The local controllers, in mode order.
    pub fn controllers(&self) -> &[LocalController] {
        &self.controllers
    }
}

/// Single hover LQR baseline: one [`LocalController`] everywhere.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HoverLqr {
    /// The hover controller.
    pub controller: LocalController,
    /// Integral action (None: off).
    #[serde(default)]
    pub integrator: Option<Integrator>,
}

impl HoverLqr {
    /// Wrap a (validated) controller.
    ///
    /// # Errors
    /// As [`LocalController::validate`].
    pub fn new(controller: LocalController) -> Result<Self> {
        controller.validate()?;
        Ok(HoverLqr {
            controller,
            integrator: None,
        })
    }

    /// `u = K e + u_trim` of the hover controller (`+ K_I ξ` with integral action).
    #[inline]
    pub fn compute(&mut self, x: &State, x_d: &State, u: &mut Input) -> ControlStatus {
        match self.integrator.as_mut() {
            None => self.controller.compute(x, x_d, u),
            Some(int) => {
                let e = tracking_error(x, x_d);
                let st = self.controller.compute_with_integral(&e, int.xi(), u);
                int.update(&e, u);
                st
            }
        }
    }
}

// ---------------------------------------------------------------------------------------
// Mutable state, for snapshots (see `control/controller.rs`): what changes while flying,
// none of the design (gains, trims, memberships, names).

/// The mutable state of a [`ModeTransitionManager`] (its names and memberships are design).
#[derive(Debug, Clone, PartialEq)]
pub struct ManagerState {
    mu: Vec<f64>,
    exponent: Vec<f64>,
    active: Active,
    changed: bool,
    rejected_samples: u64,
    unconfigured_events: u64,
}

impl ModeTransitionManager {
    /// Its mutable state (selection, last μ and exponents, counters).
    pub fn state(&self) -> ManagerState {
        ManagerState {
            mu: self.mu.clone(),
            exponent: self.exponent.clone(),
            active: self.active,
            changed: self.changed,
            rejected_samples: self.rejected_samples,
            unconfigured_events: self.unconfigured_events,
        }
    }

    /// Put back a state from [`Self::state`] of a manager with as many modes.
    ///
    /// # Errors
    /// [`AmtcError::Config`] when the state has another number of modes or selects a mode
    /// this manager does not have (the manager unchanged).
    pub fn set_state(&mut self, s: &ManagerState) -> Result<()> {
        let n = self.mu.len();
        let in_range = match s.active {
            Active::Mode(l) => l < n,
            Active::Transition { i, j, dominant, .. } => i < n && j < n && dominant < n,
        };
        if s.mu.len() != n || s.exponent.len() != n || !in_range {
            return Err(AmtcError::config(
                "snapshot",
                "controller.manager",
                s.mu.len(),
                format!("state of a manager with another number of modes (this one has {n})"),
            ));
        }
        self.mu.copy_from_slice(&s.mu);
        self.exponent.copy_from_slice(&s.exponent);
        self.active = s.active;
        self.changed = s.changed;
        self.rejected_samples = s.rejected_samples;
        self.unconfigured_events = s.unconfigured_events;
        Ok(())
    }
}

impl SwitchedController {
    /// The mode flown at the last step (its only mutable state).
    pub fn last_mode(&self) -> usize {
        self.last_mode
    }

    /// Put back the mode flown at the last step.
    ///
    /// # Errors
    /// [`AmtcError::Config`] for a mode this controller does not have (unchanged).
    pub fn set_last_mode(&mut self, l: usize) -> Result<()> {
        if l >= self.controllers.len() {
            return Err(AmtcError::config(
                "snapshot",
                "controller.last_mode",
                l,
                format!(
                    "no such mode (this controller has {})",
                    self.controllers.len()
                ),
            ));
        }
        self.last_mode = l;
        Ok(())
    }
}

#[cfg(test)]
#[path = "local_tests.rs"]
mod tests;

// ---------------------------------------------------------------------------------------
// Input feed-forward (SPEC §5, issue 11 on the truth model)
// ---------------------------------------------------------------------------------------

/// Rows of `ẋ` the input feed-forward inverts: heave, the three Euler accelerations and
/// the rotor-speed derivative (five rows for the five actuators; the forward and lateral
/// accelerations follow from the attitude set point).
pub const FF_ROWS: [usize; NU] = [ix::VZ, ix::PHI_DOT, ix::THETA_DOT, ix::PSI_DOT, ix::RPM];
/// `B_r⁻¹` (5×5) of one design point.
pub type MatFfP = SMatrix<f64, NU, NU>;

/// One design point of the input feed-forward: the mode's trim and `P = B_r⁻¹`,
/// `PA = B_r⁻¹ A_r` (rows [`FF_ROWS`] of the design model's continuous `(A, B)`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FeedForwardPoint {
    /// Trim speed, ft/s (ascending over the points).
    pub speed_ft_s: f64,
    /// Trim state (heading 0).
    pub x_trim: [f64; NX],
    /// `B_r⁻¹`, 5 rows of 5.
    pub p: Vec<Vec<f64>>,
    /// `B_r⁻¹ A_r`, 5 rows of 13.
    pub pa: Vec<Vec<f64>>,
}

/// The input feed-forward's configuration (Python: `amtc.design.feedforward`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FeedForwardConfig {
    /// Design points, ascending in speed (at least one).
    pub points: Vec<FeedForwardPoint>,
    /// Control period, s.
    pub dt_s: f64,
    /// Lead: the feed-forward is computed for the set point extrapolated this far ahead,
    /// s (the actuator delay, servo and rotor lag the design model does not carry).
    pub lead_s: f64,
    /// Bound on |δu_ff| per actuator (same units as the actuators).
    pub limit: [f64; NU],
}

#[derive(Debug, Clone, PartialEq)]
struct FfPoint {
    speed: f64,
    x_trim: State,
    p: MatFfP,
    pa: MatK,
}

/// Mutable state of an [`InputFeedForward`]: the previous set point and its acceleration.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FeedForwardState {
    /// Previous set point (NED), if any.
    pub prev: Option<State>,
    /// Previous set-point acceleration (NED), ft/s².
    pub prev_acc: [f64; 3],
    /// Last output.
    pub last: Input,
}

/// The input feed-forward of SPEC §5 that the attitude set point alone does not give: the
/// actuator offsets `δu_ff = B_r⁻¹ (ẋ_d,r − A_r δx_d)` that make the design model's heave,
/// Euler accelerations and rotor-speed derivative follow the set point — above all the
/// cyclic that holds the set point's attitude RATE against the rotor's rate damping, which
/// a law `K e` only gives through an error. `δx_d` is the set point, extrapolated by
/// `lead_s` from its last two samples and expressed in its own heading frame, minus the
/// trim interpolated in its speed; `ẋ_d,r` is its heave acceleration (the Euler and rotor
/// accelerations are taken as zero: they step where the jerk does). Added to every
/// controller's command in the controller box, so all of them get the same. Allocation-free.
#[derive(Debug, Clone, PartialEq)]
pub struct InputFeedForward {
    points: Vec<FfPoint>,
    dt: f64,
    lead_steps: f64,
    limit: Input,
    state: FeedForwardState,
}

fn ff_matrix<const R: usize, const C: usize>(
    rows: &[Vec<f64>],
    field: &str,
) -> Result<SMatrix<f64, R, C>> {
    if rows.len() != R || rows.iter().any(|r| r.len() != C) {
        return Err(AmtcError::config(
            "design",
            field,
            "shape",
            format!("must be {R}×{C}"),
        ));
    }
    let m = SMatrix::<f64, R, C>::from_fn(|r, c| rows[r][c]);
    if !m.iter().all(|v| v.is_finite()) {
        return Err(AmtcError::config(
            "design",
            field,
            "non-finite",
            "must be finite",
        ));
    }
    Ok(m)
}

impl InputFeedForward {
    /// From its configuration.
    ///
    /// # Errors
    /// [`AmtcError::Config`] (source `design`, field `input_feedforward.*`): no points,
    /// speeds not ascending, a wrong shape, a non-finite value, `dt_s ≤ 0`, `lead_s < 0`,
    /// a limit < 0 (NaN fails).
    #[allow(clippy::neg_cmp_op_on_partial_ord)]
    pub fn new(c: &FeedForwardConfig) -> Result<Self> {
        let f = "input_feedforward";
        if c.points.is_empty() {
            return Err(AmtcError::config(
                "design",
                format!("{f}.points"),
                "[]",
                "at least one point",
            ));
        }
        if !(c.dt_s > 0.0 && c.dt_s.is_finite()) {
            return Err(AmtcError::config(
                "design",
                format!("{f}.dt_s"),
                c.dt_s,
                "must be finite and > 0",
            ));
        }
        if !(c.lead_s >= 0.0 && c.lead_s <= 1.0) {
            return Err(AmtcError::config(
                "design",
                format!("{f}.lead_s"),
                c.lead_s,
                "must be in 0..=1 s",
            ));
        }
        if !c.limit.iter().all(|v| *v >= 0.0 && v.is_finite()) {
            return Err(AmtcError::config(
                "design",
                format!("{f}.limit"),
                format!("{:?}", c.limit),
                "must be finite and ≥ 0",
            ));
        }
        let mut points = Vec::with_capacity(c.points.len());
        for (i, p) in c.points.iter().enumerate() {
            let x_trim = State::from_column_slice(&p.x_trim);
            if !(p.speed_ft_s >= 0.0 && p.speed_ft_s.is_finite() && all_finite(&x_trim)) {
                return Err(AmtcError::config(
                    "design",
                    format!("{f}.points[{i}]"),
                    p.speed_ft_s,
                    "speed and trim must be finite, speed ≥ 0",
                ));
            }
            if let Some(prev) = points.last() {
                let prev: &FfPoint = prev;
                if !(p.speed_ft_s > prev.speed) {
                    return Err(AmtcError::config(
                        "design",
                        format!("{f}.points[{i}].speed_ft_s"),
                        p.speed_ft_s,
                        "speeds must be strictly ascending",
                    ));
                }
            }
            points.push(FfPoint {
                speed: p.speed_ft_s,
                x_trim,
                p: ff_matrix::<NU, NU>(&p.p, &format!("{f}.points[{i}].p"))?,
                pa: ff_matrix::<NU, NX>(&p.pa, &format!("{f}.points[{i}].pa"))?,
            });
        }
        Ok(InputFeedForward {
            points,
            dt: c.dt_s,
            lead_steps: c.lead_s / c.dt_s,
            limit: Input::from_column_slice(&c.limit),
            state: FeedForwardState {
                prev: None,
                prev_acc: [0.0; 3],
                last: Input::zeros(),
            },
        })
    }

    /// The same feed-forward fed once every `dt_s` (another box's period: the adaptation
    /// mechanism replays it from the set points it sees); keeps the lead in seconds.
    /// A `dt_s` that is not finite and > 0 leaves it unchanged.
    pub fn with_period(mut self, dt_s: f64) -> Self {
        if dt_s > 0.0 && dt_s.is_finite() {
            self.lead_steps *= self.dt / dt_s;
            self.dt = dt_s;
        }
        self
    }

    /// The mutable state (for a snapshot).
    pub fn state(&self) -> FeedForwardState {
        self.state
    }

    /// Put back a state from [`InputFeedForward::state`].
    pub fn set_state(&mut self, s: &FeedForwardState) {
        self.state = *s;
    }

    /// Interpolated `(x_trim, P, PA)` at forward speed `v` (clamped to the points' range).
    fn at(&self, v: f64) -> (State, MatFfP, MatK) {
        let pts = &self.points;
        let last = pts.len() - 1;
        if !(v > pts[0].speed) {
            return (pts[0].x_trim, pts[0].p, pts[0].pa);
        }
        if v >= pts[last].speed {
            return (pts[last].x_trim, pts[last].p, pts[last].pa);
        }
        let mut i = 0;
        while i + 1 < last && v >= pts[i + 1].speed {
            i += 1;
        }
        let (a, b) = (&pts[i], &pts[i + 1]);
        let w = (v - a.speed) / (b.speed - a.speed);
        (
            a.x_trim * (1.0 - w) + b.x_trim * w,
            a.p * (1.0 - w) + b.p * w,
            a.pa * (1.0 - w) + b.pa * w,
        )
    }

    /// `δu_ff` for the set point `x_d` (NED) of this control step (the first step, with no
    /// previous set point, without the extrapolation and the heave acceleration); zero
    /// whenever anything is not finite. Allocation-free; never panics.
    pub fn compute(&mut self, x_d: &State) -> Input {
        let prev = match self.state.prev {
            Some(p) if all_finite(&p) => p,
            _ => *x_d,
        };
        let mut d = x_d - prev;
        d[ix::PSI] = wrap_pi(d[ix::PSI]);
        let acc = [
            d[ix::VX] / self.dt,
            d[ix::VY] / self.dt,
            d[ix::VZ] / self.dt,
        ];
        let l = self.lead_steps;
        let mut xl = x_d + d * l;
        xl[ix::PSI] = wrap_pi(xl[ix::PSI]);
        let a_down = acc[2] + l * (acc[2] - self.state.prev_acc[2]);
        self.state.prev = Some(*x_d);
        self.state.prev_acc = acc;
        let z = heading_transform(&xl, xl[ix::PSI]);
        let speed = z[ix::VX].hypot(z[ix::VY]);
        let (x_trim, p, pa) = self.at(speed);
        let mut dx = z - x_trim;
        for r in [ix::X, ix::Y, ix::Z, ix::PSI] {
            dx[r] = 0.0;
        }
        // The heave acceleration is NOT fed forward (`ẋ_d,r = 0`): from two samples of the
        // set point it is a difference, and on a bus a late or repeated set point turns it
        // into a spike of the collective (the APM's prediction error in a distributed
        // flight rose from 0.2 to 0.33 with it). `p` stays in the design for it.
        let _ = (p, a_down);
        let mut u = -(pa * dx);
        if !all_finite(&u) {
            u = Input::zeros();
        }
        for i in 0..NU {
            u[i] = u[i].max(-self.limit[i]).min(self.limit[i]);
        }
        self.state.last = u;
        u
    }
}
