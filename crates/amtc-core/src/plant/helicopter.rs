//! The nonlinear helicopter plant (SPEC §3), in the family of Heffley & Mnich's
//! minimum-complexity helicopter model (NASA CR-177476, 1988).
//!
//! [`Helicopter::derivatives`] is the complete model on the 13-element state of SPEC §2:
//! flapping is quasi-steady and the inflow of both rotors is solved algebraically, so no
//! hidden continuous state exists and a linearization with respect to `x` is the whole
//! story. Smoothness matters to the trim solver and the finite-difference linearization:
//! the inflow is solved by a FIXED number of Newton steps from a deterministic start (no
//! tolerance test), absolute values are smoothed (`sqrt(v² + ε²)`), and the only branches
//! act far from any trim (rotor speed below 10% of nominal, negative discriminants).
//!
//! Conventions (SPEC §2): body x forward, y right, z down; the main rotor turns
//! counter-clockwise seen from above (advancing blade on the right, torque reaction yaws
//! the nose right), so the tail rotor pushes toward +y. Actuator signs:
//! - `δc` main-rotor collective blade pitch, positive = more thrust;
//! - `δmp` longitudinal cyclic, positive tilts the tip-path plane FORWARD (nose-down, accelerate);
//! - `δmr` lateral cyclic, positive tilts the tip-path plane to the RIGHT (roll right);
//! - `δp` tail-rotor collective, positive = thrust toward +y = nose-LEFT yaw moment;
//! - `δt` throttle 0..1, engine torque `δt·P_max/Ω_nom` (power proportional to rpm).
//!
//! [`SimulatedVehicle`] integrates the model with fixed RK4 substeps, applies actuator
//! rate then position limits, samples the wind model and adds optional sensor noise.

use nalgebra::{Matrix3, Rotation3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::angles::wrap_pi;
use crate::plant::vehicle::{ActuatorLimits, VehicleParams};
use crate::plant::wind::WindModel;
use crate::state::{all_finite, iu, ix, Input, State, Vec3, NU, NX};
use crate::units::{FT_LBF_S_PER_HP, G_FT_S2, RAD_S_PER_RPM, RPM_PER_RAD_S};

/// Newton steps on the induced velocity (quadratic convergence from the axial start;
/// a test checks these reach the fully converged solution).
const N_NEWTON: usize = 8;
/// How the truth model solves the inflow: the same Newton iteration, capped at
/// [`N_NEWTON`] (+2 for the tail rotor) steps, stopped early once a step is below
/// [`TRUTH_INFLOW_TOL_PER_TIP`] of the tip speed. The iteration converges quadratically
/// there, so what the stop leaves out is of the order of that step squared (≈ 1e-14 ft/s),
/// below the round-off of the thrust: the answer is the converged one to round-off and
/// finite differences of the model stay smooth (tests far from trim). The quasi-steady
/// (issue-2) model keeps its fixed count, bit for bit.
const TRUTH_INFLOW_TOL_PER_TIP: f64 = 1e-9;

/// Iteration settings of the inflow solve: at most `steps` Newton steps, stopping after
/// the first (clamped) step whose size is not above `tol_per_tip × ΩR`. With
/// `tol_per_tip = 0` it stops only on an exactly zero step, after which every further step
/// would be zero too, so the result is that of exactly `steps` steps, bit for bit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct InflowSolve {
    pub(crate) steps: usize,
    pub(crate) tol_per_tip: f64,
}

impl InflowSolve {
    /// The quasi-steady model's fixed count.
    pub(crate) const FIXED: InflowSolve = InflowSolve {
        steps: N_NEWTON,
        tol_per_tip: 0.0,
    };
    /// The truth model's capped, tolerance-stopped solve.
    pub(crate) const TRUTH: InflowSolve = InflowSolve {
        steps: N_NEWTON,
        tol_per_tip: TRUTH_INFLOW_TOL_PER_TIP,
    };
    /// A fixed count of `steps` (tests: a tightly converged reference).
    #[cfg(test)]
    pub(crate) fn fixed(steps: usize) -> InflowSolve {
        InflowSolve {
            steps,
            tol_per_tip: 0.0,
        }
    }
    /// The tail rotor's solve: two more steps allowed.
    fn tail(self) -> InflowSolve {
        InflowSolve {
            steps: self.steps + 2,
            ..self
        }
    }
}
/// Smoothing of |v| and of the momentum-theory speed, ft/s.
const EPS_SPEED_FT_S: f64 = 0.5;
/// Below this fraction of nominal rotor speed the aerodynamics use the floor value.
const OMEGA_FLOOR_FRAC: f64 = 0.1;

#[inline]
fn sabs(v: f64) -> f64 {
    (v * v + EPS_SPEED_FT_S * EPS_SPEED_FT_S).sqrt()
}

/// Intermediate quantities of one model evaluation (for logs, tests and power figures).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Diagnostics {
    pub main_thrust_lbf: f64,
    pub main_inflow_ft_s: f64,
    pub main_torque_ft_lbf: f64,
    pub main_power_hp: f64,
    /// Part of main-rotor power that is induced (κ·T·v_i), hp.
    pub main_induced_power_hp: f64,
    pub main_profile_power_hp: f64,
    pub tail_thrust_lbf: f64,
    pub tail_inflow_ft_s: f64,
    pub tail_torque_ft_lbf: f64,
    pub tail_power_hp: f64,
    /// Main + tail rotor shaft power, hp.
    pub shaft_power_hp: f64,
    /// Engine output power `δt·P_max·Ω/Ω_nom`, hp.
    pub engine_power_hp: f64,
    /// Tip-path-plane tilt relative to the shaft: aft (a1) and to the right (b1).
    pub a1_rad: f64,
    pub b1_rad: f64,
    pub coning_rad: f64,
    /// Advance ratio of the main rotor (in-plane speed / tip speed).
    pub advance_ratio: f64,
    pub rotor_speed_rad_s: f64,
    /// Total aerodynamic force and moment about the CG, body axes.
    pub force_body_lbf: Vec3,
    pub moment_body_ft_lbf: Vec3,
    /// Air-relative velocity of the CG, body axes.
    pub air_velocity_body_ft_s: Vec3,
}

/// The tail rotor as [`Helicopter::airframe`] gets it: to be solved (the quasi-steady
/// model), or solved already (the truth model solves it with the main rotor).
#[derive(Debug, Clone, Copy)]
enum TailRotor {
    Solve(InflowSolve),
    Solved(RotorSolution),
}

impl Diagnostics {
    /// The record of one evaluation (both plant models): the main rotor's solution with
    /// its inflow and torque, the tail's with its torque, the engine torque at rotor speed
    /// ω, the flapping `(a1, b1, β0, μ²)` and the body loads and air velocity.
    fn of(
        (sol, vi, main_torque): (&RotorSolution, f64, f64),
        (tail, tail_torque): (&RotorSolution, f64),
        q_engine: f64,
        omega_rad_s: f64,
        (a1, b1, beta0, mu2): (f64, f64, f64, f64),
        (force, moment, v_air_b): (Vec3, Vec3, Vec3),
    ) -> Self {
        let hp = 1.0 / FT_LBF_S_PER_HP;
        Diagnostics {
            main_thrust_lbf: sol.thrust_lbf,
            main_inflow_ft_s: vi,
            main_torque_ft_lbf: main_torque,
            main_power_hp: sol.power_ft_lbf_s * hp,
            main_induced_power_hp: sol.induced_power_ft_lbf_s * hp,
            main_profile_power_hp: sol.profile_power_ft_lbf_s * hp,
            tail_thrust_lbf: tail.thrust_lbf,
            tail_inflow_ft_s: tail.inflow_ft_s,
            tail_torque_ft_lbf: tail_torque,
            tail_power_hp: tail.power_ft_lbf_s * hp,
            shaft_power_hp: (sol.power_ft_lbf_s + tail.power_ft_lbf_s) * hp,
            engine_power_hp: q_engine * omega_rad_s * hp,
            a1_rad: a1,
            b1_rad: b1,
            coning_rad: beta0,
            advance_ratio: mu2.sqrt(),
            rotor_speed_rad_s: omega_rad_s,
            force_body_lbf: force,
            moment_body_ft_lbf: moment,
            air_velocity_body_ft_s: v_air_b,
        }
    }
}

/// What [`Helicopter::airframe`] computes after the main rotor.
struct Airframe {
    xd: State,
    tail: RotorSolution,
    tail_torque: f64,
    q_engine: f64,
    force: Vec3,
    moment: Vec3,
}

/// Number of hidden states of the truth model (issue 10).
pub const NH: usize = 11;
/// The truth model's hidden states (not measured; not part of `x`).
pub type Hidden = nalgebra::SVector<f64, NH>;
/// Full state of the truth model: `x` (13) then the hidden states (11).
pub const NXF: usize = NX + NH;

/// Indices of the hidden states.
pub mod ih {
    /// Tip-path-plane tilt relative to the shaft, aft (rad).
    pub const A1: usize = 0;
    /// Tip-path-plane tilt relative to the shaft, right (rad).
    pub const B1: usize = 1;
    /// Stabilizer-bar flapping, aft (rad).
    pub const BAR_C: usize = 2;
    /// Stabilizer-bar flapping, right (rad).
    pub const BAR_D: usize = 3;
    /// Servo positions, in the order of the actuators (5).
    pub const SERVO: usize = 4;
    /// Yaw-rate damper's filtered yaw rate (rad/s).
    pub const GYRO: usize = 9;
    /// Governor integrator (throttle).
    pub const GOV: usize = 10;
}

/// Names of the hidden states, in the order of [`ih`].
pub const HIDDEN_NAMES: [&str; NH] = [
    "a1",
    "b1",
    "bar_c",
    "bar_d",
    "servo_throttle",
    "servo_collective",
    "servo_lon_cyclic",
    "servo_lat_cyclic",
    "servo_pedal",
    "gyro_r",
    "governor_integral",
];

/// Fixed-point passes that find the quasi-steady flapping of the residualized model.
const N_FLAP_PASSES: usize = 4;
/// Capacity of the transport-delay line, in plant substeps.
pub const DELAY_CAPACITY: usize = 256;

/// Derived constants of the truth model.
#[derive(Debug, Clone, Copy)]
struct TruthConsts {
    cross: f64,
    tau_bar: f64,
    bar_mix: f64,
    direct: f64,
    bar_input: f64,
    damper_gain: f64,
    tau_gyro: f64,
    gov_kp: f64,
    gov_ki: f64,
    tau_servo: f64,
    delay_s: f64,
}

impl TruthConsts {
    fn from_params(p: &VehicleParams) -> Option<TruthConsts> {
        let (Some(f), Some(b), Some(y), Some(g), Some(s)) = (
            &p.flapping,
            &p.stabilizer_bar,
            &p.yaw_damper,
            &p.governor,
            &p.servos,
        ) else {
            return None;
        };
        Some(TruthConsts {
            cross: f.cross_coupling,
            tau_bar: b.time_constant_s,
            bar_mix: b.mixing_gain,
            direct: b.direct_cyclic_fraction,
            bar_input: (1.0 - b.direct_cyclic_fraction) / b.mixing_gain,
            damper_gain: if y.enabled { y.gain_rad_per_rad_s } else { 0.0 },
            tau_gyro: y.time_constant_s,
            gov_kp: if g.enabled {
                g.proportional_per_frac
            } else {
                0.0
            },
            gov_ki: if g.enabled {
                g.integral_per_frac_s
            } else {
                0.0
            },
            tau_servo: s.time_constant_s,
            delay_s: s.transport_delay_s,
        })
    }
}

/// Constants of one rotor derived from its parameters.
#[derive(Debug, Clone, Copy)]
struct RotorConsts {
    radius_ft: f64,
    twist_rad: f64,
    /// ρ·a·B·c·R/4: thrust = this × ΩR × (w_b − v_i).
    kt_per_tip_speed: f64,
    /// ρ·A·R³·σ·cd0/8: profile power = this × Ω³ × (1 + 4.6 μ²).
    profile_coeff: f64,
    induced_power_factor: f64,
    two_rho_area: f64,
}

impl RotorConsts {
    #[allow(clippy::too_many_arguments)]
    fn new(
        rho: f64,
        radius: f64,
        chord: f64,
        blades: u32,
        a: f64,
        twist: f64,
        cd0: f64,
        kappa: f64,
    ) -> Self {
        let area = std::f64::consts::PI * radius * radius;
        let solidity = blades as f64 * chord / (std::f64::consts::PI * radius);
        RotorConsts {
            radius_ft: radius,
            twist_rad: twist,
            kt_per_tip_speed: rho * a * blades as f64 * chord * radius / 4.0,
            profile_coeff: rho * area * radius.powi(3) * solidity * cd0 / 8.0,
            induced_power_factor: kappa,
            two_rho_area: 2.0 * rho * area,
        }
    }
}

/// Result of the blade-element/momentum solution of one rotor.
#[derive(Debug, Clone, Copy)]
struct RotorSolution {
    thrust_lbf: f64,
    inflow_ft_s: f64,
    /// Velocity of the hub opposite to the thrust, normal to the tip-path plane.
    w_r_ft_s: f64,
    power_ft_lbf_s: f64,
    induced_power_ft_lbf_s: f64,
    profile_power_ft_lbf_s: f64,
}

/// Blade element + momentum with uniform inflow (Heffley & Mnich):
/// `T = ρ a B c R ΩR/4 · (w_b − v_i)`, `w_b = w_r + ΩR[⅔θ0(1 + 3/2 μ²) + ½θtw(1 + μ²)]`,
/// momentum `T = 2ρA v_i sqrt(V_t² + (v_i − w_r)²)`, `V_t² = u² + v²` in shaft axes.
/// `w_r` (velocity of the hub opposite to the thrust: air flowing up through the disc) is
/// affine in `v_i`, `w_r = c0 + c1·v_i`, because the tip-path-plane tilt that enters it
/// (Heffley's `w_r = w + a1·u − b1·v`) is itself affine in the inflow ratio; eliminating
/// it leaves one scalar equation in `v_i`, solved by a fixed number of Newton steps.
fn solve_rotor(
    rc: &RotorConsts,
    omega: f64,
    theta0: f64,
    c0: f64,
    c1: f64,
    vt2: f64,
    solve: InflowSolve,
) -> RotorSolution {
    let tip = omega * rc.radius_ft;
    let mu2 = vt2 / (tip * tip);
    let c_theta = theta0 * (2.0 / 3.0) * (1.0 + 1.5 * mu2) + 0.5 * rc.twist_rad * (1.0 + mu2);
    let kt = rc.kt_per_tip_speed * tip;
    let eps2 = EPS_SPEED_FT_S * EPS_SPEED_FT_S;
    let v_start = axial_start(rc, tip, kt, c_theta, c0);
    let mut v = v_start;
    // Safeguards for the vortex-ring region (axial descent through the disc at
    // −2 < V/v_h < 0, e.g. a tail rotor in a strong side gust), where the momentum
    // equation's slope can vanish: the slope is floored at a quarter of its
    // always-positive part and a step is limited to 20 % of the tip speed. Near trim
    // neither acts (the slope is far above the floor and the steps are tiny), so the
    // model stays smooth there.
    let max_step = 0.2 * tip.abs();
    let tol = solve.tol_per_tip * tip.abs();
    for _ in 0..solve.steps {
        let w_r = c0 + c1 * v;
        let d = v - w_r;
        let s = (vt2 + d * d + eps2).sqrt();
        let g = rc.two_rho_area * v * s - kt * (w_r + tip * c_theta - v);
        let dg = rc.two_rho_area * (s + v * d * (1.0 - c1) / s) + kt * (1.0 - c1);
        let floor = 0.25 * (rc.two_rho_area * s + kt * (1.0 - c1)).abs();
        let step = (g / dg.max(floor)).max(-max_step).min(max_step);
        v -= step;
        // `!(… > tol)`: a NaN step stops too (v is then NaN and falls back below).
        if !(step.abs() > tol) {
            break;
        }
    }
    if !v.is_finite() {
        v = v_start;
    }
    let w_r = c0 + c1 * v;
    let thrust = kt * (w_r + tip * c_theta - v);
    let induced = thrust * rc.induced_power_factor * v;
    let profile = rc.profile_coeff * omega * omega * omega * (1.0 + 4.6 * mu2);
    RotorSolution {
        thrust_lbf: thrust,
        inflow_ft_s: v,
        w_r_ft_s: w_r,
        power_ft_lbf_s: induced - thrust * w_r + profile,
        induced_power_ft_lbf_s: induced,
        profile_power_ft_lbf_s: profile,
    }
}

/// Start of the Newton iteration: the axial-flow solution `2ρA v² = K_T (w_b − v)`
/// (the discriminant guard acts only in strong climb at low collective, far from trim).
fn axial_start(rc: &RotorConsts, tip: f64, kt: f64, c_theta: f64, w_r: f64) -> f64 {
    let w_b = w_r + tip * c_theta;
    let disc = kt * kt + 4.0 * rc.two_rho_area * kt * w_b;
    (-kt + disc.max(0.0).sqrt()) / (2.0 * rc.two_rho_area)
}

/// One rotor's operating point for the truth model's inflow solve: rotor speed (floored),
/// collective, the velocity of the hub opposite to the thrust `w_r` (independent of the
/// inflow there: the disc tilt is a state) and the in-plane speed squared.
#[derive(Debug, Clone, Copy)]
struct RotorPoint {
    omega: f64,
    theta0: f64,
    w_r: f64,
    vt2: f64,
}

/// The truth model's inflow solve of the main and the tail rotor together: the momentum and
/// blade-element equations of [`solve_rotor`] with `w_r` fixed (`c1 = 0`), solved by the
/// same safeguarded Newton iteration from the same axial start, stopped by the same
/// tolerance (capped at `solve.steps` main, `solve.tail().steps` tail).
///
/// Two things make it cheaper than two calls of [`solve_rotor`], with the same iterates up
/// to rounding: each step is formed with one division instead of two (numerator and slope
/// both multiplied by `s = sqrt(V_t² + (v − w_r)² + ε²)`, so `s²` — known before the square
/// root — replaces `s` where it can), and the two rotors' iterations, which are independent,
/// run side by side in one loop (two lanes; the processor overlaps their square roots and
/// divisions, which are latency-bound chains). A lane that has stopped keeps its value.
///
/// `start`: where the iteration starts instead of the axial estimate, per rotor (main,
/// tail), e.g. the inflows of a nearby state (the RK4 stages, [`rk4_full`]); a value that
/// is not finite takes the axial estimate. The stop is the same tolerance, so the answer
/// is the same root to round-off, reached in fewer steps from a close start.
fn solve_rotors_truth(
    main: &RotorConsts,
    tail: &RotorConsts,
    pm: RotorPoint,
    pt: RotorPoint,
    solve: InflowSolve,
    start: Option<[f64; 2]>,
) -> (RotorSolution, RotorSolution) {
    let rcs = [main, tail];
    let pts = [pm, pt];
    let caps = [solve.steps, solve.tail().steps];
    let eps2 = EPS_SPEED_FT_S * EPS_SPEED_FT_S;
    let mut tip = [0.0; 2];
    let mut mu2 = [0.0; 2];
    let mut c_theta = [0.0; 2];
    let mut kt = [0.0; 2];
    let mut wb = [0.0; 2];
    let mut a = [0.0; 2];
    let mut c0 = [0.0; 2];
    let mut vt2e = [0.0; 2];
    let mut max_step = [0.0; 2];
    let mut tol = [0.0; 2];
    let mut v = [0.0; 2];
    for l in 0..2 {
        let (rc, p) = (rcs[l], &pts[l]);
        tip[l] = p.omega * rc.radius_ft;
        mu2[l] = p.vt2 / (tip[l] * tip[l]);
        c_theta[l] =
            p.theta0 * (2.0 / 3.0) * (1.0 + 1.5 * mu2[l]) + 0.5 * rc.twist_rad * (1.0 + mu2[l]);
        kt[l] = rc.kt_per_tip_speed * tip[l];
        c0[l] = p.w_r;
        wb[l] = p.w_r + tip[l] * c_theta[l];
        a[l] = rc.two_rho_area;
        vt2e[l] = p.vt2 + eps2;
        max_step[l] = 0.2 * tip[l].abs();
        tol[l] = solve.tol_per_tip * tip[l].abs();
        v[l] = match start {
            Some(s) if s[l].is_finite() => s[l],
            _ => axial_start(rc, tip[l], kt[l], c_theta[l], p.w_r),
        };
    }
    let v_start = v;
    let mut active = [caps[0] > 0, caps[1] > 0];
    let mut it = 0;
    while active[0] || active[1] {
        // g = a v s − kt (w_b − v), g' = a (s + v d / s) + kt, floored at a quarter of its
        // always-positive part a s + kt; step = g / g' = (g s) / (g' s).
        let mut step = [0.0; 2];
        for l in 0..2 {
            let d = v[l] - c0[l];
            let s2 = vt2e[l] + d * d;
            let s = s2.sqrt();
            let num = a[l] * v[l] * s2 - kt[l] * (wb[l] - v[l]) * s;
            let den = (a[l] * (s2 + v[l] * d) + kt[l] * s).max(0.25 * (a[l] * s2 + kt[l] * s));
            step[l] = (num / den).max(-max_step[l]).min(max_step[l]);
        }
        it += 1;
        for l in 0..2 {
            if active[l] {
                v[l] -= step[l];
                // `!(… > tol)`: a NaN step stops too (v is then NaN and falls back below).
                active[l] = step[l].abs() > tol[l] && it < caps[l];
            }
        }
    }
    let mut out = [RotorSolution {
        thrust_lbf: 0.0,
        inflow_ft_s: 0.0,
        w_r_ft_s: 0.0,
        power_ft_lbf_s: 0.0,
        induced_power_ft_lbf_s: 0.0,
        profile_power_ft_lbf_s: 0.0,
    }; 2];
    for l in 0..2 {
        let rc = rcs[l];
        let vl = if v[l].is_finite() { v[l] } else { v_start[l] };
        let w_r = c0[l];
        let thrust = kt[l] * (wb[l] - vl);
        let induced = thrust * rc.induced_power_factor * vl;
        let om = pts[l].omega;
        let profile = rc.profile_coeff * om * om * om * (1.0 + 4.6 * mu2[l]);
        out[l] = RotorSolution {
            thrust_lbf: thrust,
            inflow_ft_s: vl,
            w_r_ft_s: w_r,
            power_ft_lbf_s: induced - thrust * w_r + profile,
            induced_power_ft_lbf_s: induced,
            profile_power_ft_lbf_s: profile,
        };
    }
    (out[0], out[1])
}

/// Force of a lifting surface normal to its plane, with a smooth stall limit:
/// `½ρ S V² C_Lmax tanh(a·u_s·w_n / (C_Lmax V²))` ≈ `½ρ S a u w_n` at small angles.
#[inline]
fn surface_force(
    rho: f64,
    area: f64,
    a: f64,
    cl_max: f64,
    u_along: f64,
    w_normal: f64,
    v2: f64,
) -> f64 {
    if area <= 0.0 {
        return 0.0;
    }
    let q2 = v2 + EPS_SPEED_FT_S * EPS_SPEED_FT_S;
    -0.5 * rho * area * cl_max * q2 * (a * sabs(u_along) * w_normal / (cl_max * q2)).tanh()
}

/// Sines and cosines of roll and pitch, computed once per model evaluation: the body
/// rates, the body → NED rotation and the Euler-angle accelerations all need them (the
/// same values as computing them in each, so the same bits).
#[derive(Debug, Clone, Copy)]
struct RollPitchTrig {
    sphi: f64,
    cphi: f64,
    sth: f64,
    cth: f64,
}

impl RollPitchTrig {
    #[inline]
    fn new(phi: f64, theta: f64) -> Self {
        let (sphi, cphi) = phi.sin_cos();
        let (sth, cth) = theta.sin_cos();
        RollPitchTrig {
            sphi,
            cphi,
            sth,
            cth,
        }
    }

    /// Body → NED (3-2-1), nalgebra's `Rotation3::from_euler_angles(φ, θ, ψ)` term for term.
    #[inline]
    fn rotation(&self, psi: f64) -> Rotation3<f64> {
        let (sr, cr, sp, cp) = (self.sphi, self.cphi, self.sth, self.cth);
        let (sy, cy) = psi.sin_cos();
        Rotation3::from_matrix_unchecked(Matrix3::new(
            cy * cp,
            cy * sp * sr - sy * cr,
            cy * sp * cr + sy * sr,
            sy * cp,
            sy * sp * sr + cy * cr,
            sy * sp * cr - cy * sr,
            -sp,
            cp * sr,
            cp * cr,
        ))
    }

    #[inline]
    fn body_rates(&self, eta_dot: &Vec3) -> Vec3 {
        let (sphi, cphi, sth, cth) = (self.sphi, self.cphi, self.sth, self.cth);
        let (phid, thetad, psid) = (eta_dot.x, eta_dot.y, eta_dot.z);
        Vec3::new(
            phid - psid * sth,
            thetad * cphi + psid * sphi * cth,
            -thetad * sphi + psid * cphi * cth,
        )
    }

    #[inline]
    fn euler_accel(&self, eta_dot: &Vec3, omega_dot: &Vec3) -> Vec3 {
        let (sphi, cphi, sth, cth) = (self.sphi, self.cphi, self.sth, self.cth);
        let (phid, thetad, psid) = (eta_dot.x, eta_dot.y, eta_dot.z);
        let wdot_eta = Vec3::new(
            -psid * thetad * cth,
            -thetad * phid * sphi + psid * (phid * cphi * cth - thetad * sphi * sth),
            -thetad * phid * cphi - psid * (phid * sphi * cth + thetad * cphi * sth),
        );
        let a = omega_dot - wdot_eta;
        let s_qr = a.y * sphi + a.z * cphi;
        Vec3::new(a.x + s_qr * sth / cth, a.y * cphi - a.z * sphi, s_qr / cth)
    }
}

/// Body rates from Euler-angle rates (3-2-1): `ω = W(φ, θ) η̇`.
#[inline]
pub fn body_rates(phi: f64, theta: f64, eta_dot: &Vec3) -> Vec3 {
    RollPitchTrig::new(phi, theta).body_rates(eta_dot)
}

/// Euler-angle accelerations from the body angular acceleration:
/// `η̈ = W⁻¹(ω̇ − Ẇ η̇)`, with `Ẇ η̇` from differentiating `ω = W(φ, θ) η̇`.
/// Singular at θ = ±90° (as every 3-2-1 parameterization).
#[inline]
pub fn euler_accel(phi: f64, theta: f64, eta_dot: &Vec3, omega_dot: &Vec3) -> Vec3 {
    RollPitchTrig::new(phi, theta).euler_accel(eta_dot, omega_dot)
}

/// The helicopter: validated parameters plus derived constants.
#[derive(Debug, Clone)]
pub struct Helicopter {
    params: VehicleParams,
    limits: ActuatorLimits,
    mass_slug: f64,
    inertia: Matrix3<f64>,
    inertia_inv: Matrix3<f64>,
    rho: f64,
    main: RotorConsts,
    tail: RotorConsts,
    lock_number: f64,
    omega_nom: f64,
    r_hub: Vec3,
    r_tail: Vec3,
    r_hs: Vec3,
    r_vf: Vec3,
    engine_torque_max_ft_lbf: f64,
    truth: Option<TruthConsts>,
}

impl Helicopter {
    /// Build the plant. `params` should have passed [`VehicleParams::validate`] (all
    /// constructors of `VehicleParams` in this crate do).
    pub fn new(params: VehicleParams) -> Helicopter {
        let m = &params.mass;
        let inertia = Matrix3::new(
            m.ixx_slug_ft2,
            0.0,
            -m.ixz_slug_ft2,
            0.0,
            m.iyy_slug_ft2,
            0.0,
            -m.ixz_slug_ft2,
            0.0,
            m.izz_slug_ft2,
        );
        let inertia_inv = inertia.try_inverse().unwrap_or_else(Matrix3::identity);
        let rho = params.atmosphere.density_slug_ft3;
        let mr = &params.main_rotor;
        let tr = &params.tail_rotor;
        let main = RotorConsts::new(
            rho,
            mr.radius_ft,
            mr.chord_ft,
            mr.blades,
            mr.lift_slope_per_rad,
            mr.twist_rad,
            mr.profile_drag_coeff,
            mr.induced_power_factor,
        );
        let tail = RotorConsts::new(
            rho,
            tr.radius_ft,
            tr.chord_ft,
            tr.blades,
            tr.lift_slope_per_rad,
            tr.twist_rad,
            tr.profile_drag_coeff,
            tr.induced_power_factor,
        );
        let lock_number = rho * mr.lift_slope_per_rad * mr.chord_ft * mr.radius_ft.powi(4)
            / mr.blade_flap_inertia_slug_ft2;
        let omega_nom = params.nominal_omega_rad_s();
        let hs = &params.horizontal_stabilizer;
        let vf = &params.vertical_fin;
        Helicopter {
            limits: params.actuator_limits(),
            mass_slug: params.mass_slug(),
            inertia,
            inertia_inv,
            rho,
            main,
            tail,
            lock_number,
            omega_nom,
            r_hub: Vec3::new(mr.hub_forward_ft, 0.0, -mr.hub_height_ft),
            r_tail: Vec3::new(-tr.arm_ft, 0.0, -tr.height_ft),
            r_hs: Vec3::new(-hs.arm_ft, 0.0, -hs.height_ft),
            r_vf: Vec3::new(-vf.arm_ft, 0.0, -vf.height_ft),
            engine_torque_max_ft_lbf: params.max_power_ft_lbf_s() / omega_nom,
            truth: TruthConsts::from_params(&params),
            params,
        }
    }

    /// Validate `params` (see [`VehicleParams::validate`]) and build the plant.
    ///
    /// # Errors
    /// [`crate::error::AmtcError::Config`] naming the offending key.
    pub fn try_new(params: VehicleParams, source_name: &str) -> crate::error::Result<Helicopter> {
        params.validate(source_name)?;
        Ok(Helicopter::new(params))
    }

    /// The parameters the plant was built from.
    pub fn params(&self) -> &VehicleParams {
        &self.params
    }

    /// Actuator position and rate limits.
    pub fn limits(&self) -> &ActuatorLimits {
        &self.limits
    }

    /// Lock number of the main-rotor blades (sets the flapping time constant 16/(γΩ)).
    pub fn lock_number(&self) -> f64 {
        self.lock_number
    }

    /// Nominal main-rotor speed, rpm.
    pub fn nominal_rpm(&self) -> f64 {
        self.params.main_rotor.nominal_rpm
    }

    /// `ẋ = f(x, u, wind)`: the 13-element state derivative (SPEC §2 order).
    /// Allocation-free; a non-finite input gives a non-finite output (no panic).
    ///
    /// With the truth-model tables this is the REDUCED (residualized) model: the hidden
    /// states at their quasi-steady values for `(x, u)` ([`Helicopter::equilibrium_hidden`]),
    /// the governor's integrator at zero; the design (trim, linearization) uses it.
    pub fn derivatives(&self, x: &State, u: &Input, wind_ned_ft_s: &Vec3) -> State {
        let mut d = Diagnostics::default();
        self.evaluate(x, u, wind_ned_ft_s, &mut d)
    }

    /// Same as [`Helicopter::derivatives`], filling `diag` with intermediate quantities.
    pub fn evaluate(
        &self,
        x: &State,
        u: &Input,
        wind_ned_ft_s: &Vec3,
        diag: &mut Diagnostics,
    ) -> State {
        if self.truth.is_some() {
            let h = self.equilibrium_hidden(x, u, wind_ned_ft_s);
            return self.evaluate_full(x, &h, u, wind_ned_ft_s, diag).0;
        }
        self.evaluate_steps(x, u, wind_ned_ft_s, diag, InflowSolve::FIXED)
    }

    /// True when the plant is the truth model (hidden states, servos, delay).
    pub fn has_hidden_states(&self) -> bool {
        self.truth.is_some()
    }

    /// Transport delay between command and servo input, s (0 without the truth model).
    pub fn transport_delay_s(&self) -> f64 {
        self.truth.map(|t| t.delay_s).unwrap_or(0.0)
    }

    /// Servo inputs for the command `u` at the state `(x, h)`: the command plus the yaw
    /// damper on the pedal and the governor on the throttle, clamped into the limits.
    /// `clamp = false` for the design model, which must stay smooth beyond the limits so
    /// that a trim outside them is found and reported as such.
    fn servo_inputs(
        &self,
        tc: &TruthConsts,
        x: &State,
        h: &Hidden,
        u: &Input,
        clamp: bool,
    ) -> Input {
        let mut s = *u;
        let rpm_err = (self.omega_nom - x[ix::RPM] * RAD_S_PER_RPM) / self.omega_nom;
        s[iu::THROTTLE] += tc.gov_kp * rpm_err + h[ih::GOV];
        s[iu::PEDAL] += tc.damper_gain * h[ih::GYRO];
        if clamp {
            for i in [iu::THROTTLE, iu::PEDAL] {
                s[i] = clamp_no_panic(s[i], self.limits.min[i], self.limits.max[i]);
            }
        }
        s
    }

    /// Quasi-steady hidden states at `(x, u)`: servos at their inputs, gyro at the yaw
    /// rate, governor integrator at zero, bar and flapping at rest for the body rates
    /// (flapping by [`N_FLAP_PASSES`] fixed-point passes through the inflow). Zeros
    /// without the truth model.
    pub fn equilibrium_hidden(&self, x: &State, u: &Input, wind_ned_ft_s: &Vec3) -> Hidden {
        let mut h = Hidden::zeros();
        let Some(tc) = self.truth else { return h };
        let (phi, theta) = (x[ix::PHI], x[ix::THETA]);
        let w = body_rates(
            phi,
            theta,
            &Vec3::new(x[ix::PHI_DOT], x[ix::THETA_DOT], x[ix::PSI_DOT]),
        );
        h[ih::GYRO] = w.z;
        let s = self.servo_inputs(&tc, x, &h, u, false);
        for i in 0..NU {
            h[ih::SERVO + i] = s[i];
        }
        h[ih::BAR_C] = -tc.tau_bar * w.y - tc.bar_input * s[iu::LON_CYCLIC];
        h[ih::BAR_D] = -tc.tau_bar * w.x + tc.bar_input * s[iu::LAT_CYCLIC];
        let k = tc.cross;
        for _ in 0..N_FLAP_PASSES {
            let mut d = Diagnostics::default();
            let (_, (fa, fb)) =
                self.evaluate_full_forcing(x, &h, u, wind_ned_ft_s, &mut d, InflowSolve::TRUTH);
            // Steady state of τ ȧ = fa − a + k b, τ ḃ = fb − b − k a.
            let den = 1.0 + k * k;
            h[ih::A1] = (fa + k * fb) / den;
            h[ih::B1] = (fb - k * fa) / den;
        }
        h
    }

    /// The truth model: `(ẋ, ḣ)` at state `(x, h)` with the servo inputs driven by the
    /// (delayed, limited) command `u`. Allocation-free; non-finite in, non-finite out.
    /// Without the truth-model tables `ḣ = 0` and `ẋ` is [`Helicopter::evaluate`].
    pub fn evaluate_full(
        &self,
        x: &State,
        h: &Hidden,
        u: &Input,
        wind_ned_ft_s: &Vec3,
        diag: &mut Diagnostics,
    ) -> (State, Hidden) {
        let (out, _) = self.evaluate_full_forcing(x, h, u, wind_ned_ft_s, diag, InflowSolve::TRUTH);
        out
    }

    /// [`Helicopter::evaluate_full`] with a chosen number of inflow Newton steps (tests).
    #[cfg(test)]
    fn evaluate_full_steps(
        &self,
        x: &State,
        h: &Hidden,
        u: &Input,
        wind_ned_ft_s: &Vec3,
        diag: &mut Diagnostics,
        solve: InflowSolve,
    ) -> (State, Hidden) {
        self.evaluate_full_forcing(x, h, u, wind_ned_ft_s, diag, solve)
            .0
    }

    /// [`Helicopter::evaluate_full`] plus the flapping forcing `(f_a, f_b)`.
    fn evaluate_full_forcing(
        &self,
        x: &State,
        h: &Hidden,
        u: &Input,
        wind_ned_ft_s: &Vec3,
        diag: &mut Diagnostics,
        solve: InflowSolve,
    ) -> ((State, Hidden), (f64, f64)) {
        self.evaluate_full_impl::<true>(x, h, u, wind_ned_ft_s, diag, solve, None, &mut [0.0; 2])
    }

    /// The truth model's `(ẋ, ḣ)` without the diagnostics (what the integrator needs):
    /// the same operations on the state, so with `start = None` the same bits as
    /// [`Helicopter::evaluate_full`]. Also returns the inflows found (main, tail), and
    /// starts the inflow solve from `start` when given (see [`rk4_full`]).
    #[inline]
    fn evaluate_full_state(
        &self,
        x: &State,
        h: &Hidden,
        u: &Input,
        wind_ned_ft_s: &Vec3,
        solve: InflowSolve,
        start: Option<[f64; 2]>,
    ) -> (State, Hidden, [f64; 2]) {
        let mut unused = Diagnostics::default();
        let mut inflows = [f64::NAN; 2];
        let ((xd, hd), _) = self.evaluate_full_impl::<false>(
            x,
            h,
            u,
            wind_ned_ft_s,
            &mut unused,
            solve,
            start,
            &mut inflows,
        );
        (xd, hd, inflows)
    }

    /// The truth model; `DIAG` = whether `diag` is filled (the state derivatives do not
    /// depend on it: they are computed by the same code either way).
    /// `start` and `inflows`: the inflow solve's start (see [`solve_rotors_truth`]) and,
    /// out, the inflows it found (main, tail; left as they are for the quasi-steady model).
    fn evaluate_full_impl<const DIAG: bool>(
        &self,
        x: &State,
        h: &Hidden,
        u: &Input,
        wind_ned_ft_s: &Vec3,
        diag: &mut Diagnostics,
        solve: InflowSolve,
        start: Option<[f64; 2]>,
        inflows: &mut [f64; 2],
    ) -> ((State, Hidden), (f64, f64)) {
        let Some(tc) = self.truth else {
            // The quasi-steady model always takes its fixed count (bit for bit).
            let fixed = InflowSolve {
                tol_per_tip: 0.0,
                ..solve
            };
            let xd = self.evaluate_steps(x, u, wind_ned_ft_s, diag, fixed);
            return ((xd, Hidden::zeros()), (0.0, 0.0));
        };
        let (phi, theta, psi) = (x[ix::PHI], x[ix::THETA], x[ix::PSI]);
        let (phid, thetad, psid) = (x[ix::PHI_DOT], x[ix::THETA_DOT], x[ix::PSI_DOT]);
        let trig = RollPitchTrig::new(phi, theta);
        let omega_b = trig.body_rates(&Vec3::new(phid, thetad, psid));
        let (p, q) = (omega_b.x, omega_b.y);
        let r_nb = trig.rotation(psi);
        let v_ned = Vec3::new(x[ix::VX], x[ix::VY], x[ix::VZ]);
        let v_air_b = r_nb.inverse_transform_vector(&(v_ned - wind_ned_ft_s));
        let omega_rad_s = x[ix::RPM] * RAD_S_PER_RPM;
        let om = omega_rad_s.max(OMEGA_FLOOR_FRAC * self.omega_nom);
        let tip = om * self.main.radius_ft;

        // Swashplate and throttle as the servos hold them.
        let mut us = Input::zeros();
        for i in 0..NU {
            us[i] = h[ih::SERVO + i];
        }
        let (a1, b1) = (h[ih::A1], h[ih::B1]);

        // ---- Main rotor with the disc tilt as a state: inflow through the tilted disc,
        // then the quasi-steady forcing of the flap equation (the same terms as the
        // quasi-steady model, cyclic split between the blades and the bar).
        let v_hub = v_air_b + omega_b.cross(&self.r_hub);
        let mu_x = v_hub.x / tip;
        let mu_y = v_hub.y / tip;
        let mu2 = mu_x * mu_x + mu_y * mu_y;
        let theta0 = us[iu::COLLECTIVE];
        let twist = self.main.twist_rad;
        let gamma = self.lock_number;
        let (p_bar, q_bar) = (p / om, q / om);
        let long_den = 1.0 - 0.5 * mu2;
        let lat_den = 1.0 + 0.5 * mu2;
        let beta0_0 = gamma / 8.0 * (theta0 * (1.0 + mu2) + 0.8 * twist * (1.0 + 5.0 / 6.0 * mu2));
        let beta0_1 = -gamma / 6.0;
        let f0 = (8.0 / 3.0 * theta0 + 2.0 * twist) / long_den;
        let f1 = -2.0 / long_den;
        let g0 = 4.0 / 3.0 * beta0_0 / lat_den;
        let g1 = 4.0 / 3.0 * beta0_1 / lat_den;
        let w_r = v_hub.z + v_hub.x * a1 - v_hub.y * b1;
        let vt2 = v_hub.x * v_hub.x + v_hub.y * v_hub.y;
        // The tail rotor's operating point (as `airframe` forms it), solved with the main's.
        let om_t = om * self.params.tail_rotor.gear_ratio;
        let v_tr = v_air_b + omega_b.cross(&self.r_tail);
        let (sol, tail_sol) = solve_rotors_truth(
            &self.main,
            &self.tail,
            RotorPoint {
                omega: om,
                theta0,
                w_r,
                vt2,
            },
            RotorPoint {
                omega: om_t,
                theta0: us[iu::PEDAL],
                w_r: -v_tr.y,
                vt2: v_tr.x * v_tr.x + v_tr.z * v_tr.z,
            },
            solve,
            start,
        );
        *inflows = [sol.inflow_ft_s, tail_sol.inflow_ft_s];
        let vi = sol.inflow_ft_s;
        let lambda = (vi - sol.w_r_ft_s) / tip;
        let (bar_c, bar_d) = (h[ih::BAR_C], h[ih::BAR_D]);
        let fa = f0 * mu_x + g0 * mu_y + (f1 * mu_x + g1 * mu_y) * lambda
            - tc.direct * us[iu::LON_CYCLIC]
            + p_bar
            - 16.0 / gamma * q_bar
            + tc.bar_mix * bar_c;
        let fb = g0 * mu_x - f0 * mu_y
            + (g1 * mu_x - f1 * mu_y) * lambda
            + tc.direct * us[iu::LAT_CYCLIC]
            - q_bar
            - 16.0 / gamma * p_bar
            + tc.bar_mix * bar_d;
        let beta0 = beta0_0 + beta0_1 * lambda;
        let (sa, ca) = a1.sin_cos();
        let (sb, cb) = b1.sin_cos();
        let t_hat = Vec3::new(-sa * cb, sb, -ca * cb);
        let main_force = t_hat * sol.thrust_lbf;
        let main_torque = sol.power_ft_lbf_s / om;
        let k_beta = self.params.main_rotor.hub_stiffness_ft_lbf_per_rad;
        let moment =
            self.r_hub.cross(&main_force) + Vec3::new(k_beta * b1, k_beta * a1, main_torque);

        let Airframe {
            xd,
            tail,
            tail_torque,
            q_engine,
            force,
            moment,
        } = self.airframe(
            x,
            &trig,
            &omega_b,
            &v_air_b,
            &r_nb,
            &v_ned,
            om,
            vi,
            main_torque,
            us[iu::PEDAL],
            us[iu::THROTTLE],
            main_force,
            moment,
            TailRotor::Solved(tail_sol),
        );

        // ---- Hidden-state derivatives.
        let tau_f = 16.0 / (gamma * om);
        let k = tc.cross;
        let mut hd = Hidden::zeros();
        hd[ih::A1] = (fa - a1 + k * b1) / tau_f;
        hd[ih::B1] = (fb - b1 - k * a1) / tau_f;
        hd[ih::BAR_C] = (-bar_c - tc.tau_bar * q - tc.bar_input * us[iu::LON_CYCLIC]) / tc.tau_bar;
        hd[ih::BAR_D] = (-bar_d - tc.tau_bar * p + tc.bar_input * us[iu::LAT_CYCLIC]) / tc.tau_bar;
        let s_in = self.servo_inputs(&tc, x, h, u, true);
        for i in 0..NU {
            hd[ih::SERVO + i] = (s_in[i] - us[i]) / tc.tau_servo;
        }
        hd[ih::GYRO] = (omega_b.z - h[ih::GYRO]) / tc.tau_gyro;
        let rpm_err = (self.omega_nom - omega_rad_s) / self.omega_nom;
        // Conditional integration: the integrator stops while the throttle is saturated in
        // the direction the error pushes it (anti-windup).
        let thr = u[iu::THROTTLE] + tc.gov_kp * rpm_err + h[ih::GOV];
        let winding = (thr >= self.limits.max[iu::THROTTLE] && rpm_err > 0.0)
            || (thr <= self.limits.min[iu::THROTTLE] && rpm_err < 0.0);
        hd[ih::GOV] = if winding { 0.0 } else { tc.gov_ki * rpm_err };

        if DIAG {
            *diag = Diagnostics::of(
                (&sol, vi, main_torque),
                (&tail, tail_torque),
                q_engine,
                omega_rad_s,
                (a1, b1, beta0, mu2),
                (force, moment, v_air_b),
            );
        }
        ((xd, hd), (fa, fb))
    }

    /// The model with a chosen number of inflow Newton steps (a test compares the fixed
    /// count against a fully converged solution).
    fn evaluate_steps(
        &self,
        x: &State,
        u: &Input,
        wind_ned_ft_s: &Vec3,
        diag: &mut Diagnostics,
        solve: InflowSolve,
    ) -> State {
        let (phi, theta, psi) = (x[ix::PHI], x[ix::THETA], x[ix::PSI]);
        let (phid, thetad, psid) = (x[ix::PHI_DOT], x[ix::THETA_DOT], x[ix::PSI_DOT]);

        let trig = RollPitchTrig::new(phi, theta);
        let omega_b = trig.body_rates(&Vec3::new(phid, thetad, psid));
        let (p, q) = (omega_b.x, omega_b.y);

        let r_nb = trig.rotation(psi); // body → NED (3-2-1)
        let v_ned = Vec3::new(x[ix::VX], x[ix::VY], x[ix::VZ]);
        let v_air_b = r_nb.inverse_transform_vector(&(v_ned - wind_ned_ft_s));

        let omega_rad_s = x[ix::RPM] * RAD_S_PER_RPM;
        let om = omega_rad_s.max(OMEGA_FLOOR_FRAC * self.omega_nom);
        let tip = om * self.main.radius_ft;

        // ---- Main rotor: quasi-steady flapping and uniform inflow.
        // Flapping (tip-path-plane tilt relative to the shaft, aft a1 and right b1) from the
        // hinged-blade flap equation, quasi-steady: blowback along the wind (per unit μ,
        // `f_long`) and coning-induced tilt toward the advancing side (`g_lat`), rotated
        // from wind into shaft axes, which keeps them linear in (μx, μy) and smooth through
        // hover; the disc lags the shaft (−16/γ·q̄, −16/γ·p̄) and precesses (+p̄ in a1, −q̄
        // in b1) for a CCW rotor; cyclic tilts the disc directly. Both a1 and b1 are affine
        // in the inflow ratio λ: `a1 = A0 + A1 λ`, `b1 = B0 + B1 λ`.
        let v_hub = v_air_b + omega_b.cross(&self.r_hub);
        let mu_x = v_hub.x / tip;
        let mu_y = v_hub.y / tip;
        let mu2 = mu_x * mu_x + mu_y * mu_y;
        let theta0 = u[iu::COLLECTIVE];
        let twist = self.main.twist_rad;
        let gamma = self.lock_number;
        let (p_bar, q_bar) = (p / om, q / om);
        let long_den = 1.0 - 0.5 * mu2;
        let lat_den = 1.0 + 0.5 * mu2;
        let beta0_0 = gamma / 8.0 * (theta0 * (1.0 + mu2) + 0.8 * twist * (1.0 + 5.0 / 6.0 * mu2));
        let beta0_1 = -gamma / 6.0;
        let f0 = (8.0 / 3.0 * theta0 + 2.0 * twist) / long_den;
        let f1 = -2.0 / long_den;
        let g0 = 4.0 / 3.0 * beta0_0 / lat_den;
        let g1 = 4.0 / 3.0 * beta0_1 / lat_den;
        let a1_0 = f0 * mu_x + g0 * mu_y - u[iu::LON_CYCLIC] + p_bar - 16.0 / gamma * q_bar;
        let a1_1 = f1 * mu_x + g1 * mu_y;
        let b1_0 = g0 * mu_x - f0 * mu_y + u[iu::LAT_CYCLIC] - q_bar - 16.0 / gamma * p_bar;
        let b1_1 = g1 * mu_x - f1 * mu_y;
        // Heffley's w_r = w + a1·u − b1·v with λ = (v_i − w_r)/ΩR gives w_r = c0 + c1·v_i.
        let w0 = v_hub.z + v_hub.x * a1_0 - v_hub.y * b1_0;
        let w1 = (v_hub.x * a1_1 - v_hub.y * b1_1) / tip;
        let c0 = w0 / (1.0 + w1);
        let c1 = w1 / (1.0 + w1);
        let vt2 = v_hub.x * v_hub.x + v_hub.y * v_hub.y;
        let sol = solve_rotor(&self.main, om, theta0, c0, c1, vt2, solve);
        let vi = sol.inflow_ft_s;
        let lambda = (vi - sol.w_r_ft_s) / tip;
        let a1 = a1_0 + a1_1 * lambda;
        let b1 = b1_0 + b1_1 * lambda;
        let beta0 = beta0_0 + beta0_1 * lambda;
        let (sa, ca) = a1.sin_cos();
        let (sb, cb) = b1.sin_cos();
        let t_hat = Vec3::new(-sa * cb, sb, -ca * cb);
        let main_force = t_hat * sol.thrust_lbf;
        let main_torque = sol.power_ft_lbf_s / om;
        let k_beta = self.params.main_rotor.hub_stiffness_ft_lbf_per_rad;
        let moment =
            self.r_hub.cross(&main_force) + Vec3::new(k_beta * b1, k_beta * a1, main_torque);
        let force = main_force;

        let Airframe {
            xd,
            tail,
            tail_torque,
            q_engine,
            force,
            moment,
        } = self.airframe(
            x,
            &trig,
            &omega_b,
            &v_air_b,
            &r_nb,
            &v_ned,
            om,
            vi,
            main_torque,
            u[iu::PEDAL],
            u[iu::THROTTLE],
            force,
            moment,
            TailRotor::Solve(solve),
        );

        *diag = Diagnostics::of(
            (&sol, vi, main_torque),
            (&tail, tail_torque),
            q_engine,
            omega_rad_s,
            (a1, b1, beta0, mu2),
            (force, moment, v_air_b),
        );
        xd
    }

    /// Tail rotor, fuselage, stabilizers, rigid body and rotor speed: everything after the
    /// main rotor's force and moment (shared by the quasi-steady and the truth model).
    #[allow(clippy::too_many_arguments)]
    #[inline]
    fn airframe(
        &self,
        x: &State,
        trig: &RollPitchTrig,
        omega_b: &Vec3,
        v_air_b: &Vec3,
        r_nb: &Rotation3<f64>,
        v_ned: &Vec3,
        om: f64,
        vi: f64,
        main_torque: f64,
        pedal: f64,
        throttle: f64,
        mut force: Vec3,
        mut moment: Vec3,
        tail_rotor: TailRotor,
    ) -> Airframe {
        let (phid, thetad, psid) = (x[ix::PHI_DOT], x[ix::THETA_DOT], x[ix::PSI_DOT]);
        let omega_b = *omega_b;
        let v_air_b = *v_air_b;
        let r_nb = *r_nb;
        let v_ned = *v_ned;
        // ---- Tail rotor: thrust along +y, geared to the main rotor.
        let gear = self.params.tail_rotor.gear_ratio;
        let om_t = om * gear;
        let tail = match tail_rotor {
            TailRotor::Solved(t) => t,
            TailRotor::Solve(solve) => {
                let v_tr = v_air_b + omega_b.cross(&self.r_tail);
                let w_r_t = -v_tr.y;
                let vt2_t = v_tr.x * v_tr.x + v_tr.z * v_tr.z;
                solve_rotor(&self.tail, om_t, pedal, w_r_t, 0.0, vt2_t, solve.tail())
            }
        };
        let tail_force = Vec3::new(0.0, tail.thrust_lbf, 0.0);
        let tail_torque = tail.power_ft_lbf_s / om_t;
        force += tail_force;
        moment += self.r_tail.cross(&tail_force);

        // ---- Fuselage: flat-plate drag per axis, vertical axis in the rotor downwash.
        let fus = &self.params.fuselage;
        let half_rho = 0.5 * self.rho;
        let w_fus = v_air_b.z - fus.downwash_factor * vi;
        force += Vec3::new(
            -half_rho * fus.drag_area_x_ft2 * v_air_b.x * sabs(v_air_b.x),
            -half_rho * fus.drag_area_y_ft2 * v_air_b.y * sabs(v_air_b.y),
            -half_rho * fus.drag_area_z_ft2 * w_fus * sabs(w_fus),
        );

        // ---- Horizontal stabilizer (lift along z) and vertical fin (lift along y).
        let hs = &self.params.horizontal_stabilizer;
        let v_hs = v_air_b + omega_b.cross(&self.r_hs);
        let w_hs = v_hs.z - hs.downwash_factor * vi;
        let f_hs = Vec3::new(
            0.0,
            0.0,
            surface_force(
                self.rho,
                hs.area_ft2,
                hs.lift_slope_per_rad,
                hs.max_lift_coeff,
                v_hs.x,
                w_hs,
                v_hs.x * v_hs.x + w_hs * w_hs,
            ),
        );
        let vf = &self.params.vertical_fin;
        let v_vf = v_air_b + omega_b.cross(&self.r_vf);
        let v_vfy = v_vf.y - vf.downwash_factor * vi;
        let f_vf = Vec3::new(
            0.0,
            surface_force(
                self.rho,
                vf.area_ft2,
                vf.lift_slope_per_rad,
                vf.max_lift_coeff,
                v_vf.x,
                v_vfy,
                v_vf.x * v_vf.x + v_vfy * v_vfy,
            ),
            0.0,
        );
        force += f_hs + f_vf;
        moment += self.r_hs.cross(&f_hs) + self.r_vf.cross(&f_vf);

        // ---- Rigid body: translational (NED) and rotational (Euler's equations).
        let acc_ned = r_nb * (force / self.mass_slug) + Vec3::new(0.0, 0.0, G_FT_S2);
        let omega_dot = self.inertia_inv * (moment - omega_b.cross(&(self.inertia * omega_b)));
        let eta_dd = trig.euler_accel(&Vec3::new(phid, thetad, psid), &omega_dot);
        let (phidd, thetadd, psidd) = (eta_dd.x, eta_dd.y, eta_dd.z);

        // ---- Rotor speed: I·dΩ/dt = η·Q_engine − Q_main − n·Q_tail.
        let eta = self.params.engine.transmission_efficiency;
        let q_engine = throttle * self.engine_torque_max_ft_lbf;
        let omega_dot_rotor = (eta * q_engine - main_torque - gear * tail_torque)
            / self.params.main_rotor.drive_polar_inertia_slug_ft2;

        let mut xd = State::zeros();
        xd[ix::X] = v_ned.x;
        xd[ix::Y] = v_ned.y;
        xd[ix::Z] = v_ned.z;
        xd[ix::PHI] = phid;
        xd[ix::THETA] = thetad;
        xd[ix::PSI] = psid;
        xd[ix::VX] = acc_ned.x;
        xd[ix::VY] = acc_ned.y;
        xd[ix::VZ] = acc_ned.z;
        xd[ix::PHI_DOT] = phidd;
        xd[ix::THETA_DOT] = thetadd;
        xd[ix::PSI_DOT] = psidd;
        xd[ix::RPM] = omega_dot_rotor * RPM_PER_RAD_S;
        Airframe {
            xd,
            tail,
            tail_torque,
            q_engine,
            force,
            moment,
        }
    }
}

/// Additive measurement noise and bias on the measured state.
#[derive(Debug, Clone, PartialEq)]
pub struct SensorNoise {
    /// Standard deviation per state element (SPEC §2 units).
    pub std: State,
    /// Constant bias per state element.
    pub bias: State,
    pub seed: u64,
}

/// Integration and measurement settings of a [`SimulatedVehicle`].
#[derive(Debug, Clone, PartialEq)]
pub struct PlantConfig {
    /// Fixed RK4 substep, s (default 0.002 s).
    pub substep_s: f64,
    pub sensor_noise: Option<SensorNoise>,
}

impl Default for PlantConfig {
    fn default() -> Self {
        PlantConfig {
            substep_s: 0.002,
            sensor_noise: None,
        }
    }
}

/// What happened during one [`SimulatedVehicle::step`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PlantStatus {
    /// The command was outside `[min, max]` for this actuator at some substep.
    pub position_limited: [bool; NU],
    /// The applied value could not reach the command within the rate limit.
    pub rate_limited: [bool; NU],
    /// The command, the step length or the integrated state was not finite: the last
    /// applied input was held, or the state was left at its last finite value.
    pub non_finite: bool,
}

/// One RK4 step of length `h` with `u` and `wind` held.
fn rk4(heli: &Helicopter, x: &State, u: &Input, wind: &Vec3, h: f64) -> State {
    let k1 = heli.derivatives(x, u, wind);
    let k2 = heli.derivatives(&(x + k1 * (0.5 * h)), u, wind);
    let k3 = heli.derivatives(&(x + k2 * (0.5 * h)), u, wind);
    let k4 = heli.derivatives(&(x + k3 * h), u, wind);
    x + (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0)
}

/// How the stages of a truth-model RK4 step solve their inflows: the first stage's solve
/// and the later stages', and whether the later stages start from the inflows of the
/// stage before (`warm`) or from the axial estimate.
#[derive(Debug, Clone, Copy)]
struct StageInflows {
    first: InflowSolve,
    later: InflowSolve,
    warm: bool,
}

impl StageInflows {
    /// The integrator's ([`rk4_full`]): the truth model's solve in every stage, stages 2–4
    /// from the stage before.
    const WARM: StageInflows = StageInflows {
        first: InflowSolve::TRUTH,
        later: InflowSolve::TRUTH,
        warm: true,
    };
}

/// One RK4 step of the truth model, state `(x, h)`, with `u` and `wind` held; the
/// integrator passes [`StageInflows::WARM`] (the tests other choices).
///
/// The first stage solves the inflows from the axial estimate, as [`Helicopter::evaluate_full`]
/// does; each later stage starts its inflow solve from the inflows the stage before found
/// (a state less than one substep away), and stops by the same tolerance. So every stage
/// is the converged model at its state to round-off (test
/// `warm_started_substep_is_the_cold_substep`: ≤ 1e-12 relative over the far-from-trim
/// states and 3000 seeded ones), the substep is still a function of `(x, h, u, wind)`
/// alone (nothing carries over between substeps: snapshots hold all there is), and the
/// later stages take fewer Newton steps (the paper flight's SIL ≈ 16 % faster,
/// docs/performance.md).
#[inline]
fn rk4_full(
    heli: &Helicopter,
    x: &State,
    hs: &Hidden,
    u: &Input,
    wind: &Vec3,
    h: f64,
    inflows: StageInflows,
) -> (State, Hidden) {
    let StageInflows { first, later, warm } = inflows;
    // A later stage at `x + k·c`, `hs + l·c`, from the inflows `v` of the stage before.
    let stage = |k: &State, l: &Hidden, c: f64, v: [f64; 2]| {
        let start = if warm { Some(v) } else { None };
        heli.evaluate_full_state(&(x + k * c), &(hs + l * c), u, wind, later, start)
    };
    let (k1, l1, v1) = heli.evaluate_full_state(x, hs, u, wind, first, None);
    let (k2, l2, v2) = stage(&k1, &l1, 0.5 * h, v1);
    let (k3, l3, v3) = stage(&k2, &l2, 0.5 * h, v2);
    let (k4, l4, _) = stage(&k3, &l3, h, v3);
    (
        x + (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0),
        hs + (l1 + l2 * 2.0 + l3 * 2.0 + l4) * (h / 6.0),
    )
}

/// Fixed-capacity ring buffer of commands, one per plant substep: the transport delay.
#[derive(Debug, Clone)]
pub struct DelayLine {
    buf: [Input; DELAY_CAPACITY],
    head: usize,
}

impl DelayLine {
    fn filled(u: &Input) -> DelayLine {
        DelayLine {
            buf: [*u; DELAY_CAPACITY],
            head: 0,
        }
    }

    /// Push this substep's command; return the one `n` substeps old (`n` is capped at
    /// the capacity − 1; `n = 0` returns `u` itself).
    #[inline]
    fn push(&mut self, u: &Input, n: usize) -> Input {
        self.head = (self.head + 1) % DELAY_CAPACITY;
        self.buf[self.head] = *u;
        let n = n.min(DELAY_CAPACITY - 1);
        self.buf[(self.head + DELAY_CAPACITY - n) % DELAY_CAPACITY]
    }
}

/// The plant in the loop: state, applied actuators, wind, time and sensor noise.
/// `Clone` is a full snapshot (random generators, hidden states and delay line included).
#[derive(Debug, Clone)]
pub struct SimulatedVehicle {
    heli: Helicopter,
    x: State,
    /// Truth model: flapping, bar, servos, gyro, governor (zeros otherwise).
    hidden: Hidden,
    /// Truth model: servo positions (the actuators the rotor sees); otherwise `u_applied`.
    u_servo: Input,
    delay: Box<DelayLine>,
    u_applied: Input,
    wind: WindModel,
    wind_now_ned_ft_s: Vec3,
    config: PlantConfig,
    time_s: f64,
    noise_rng: ChaCha8Rng,
}

/// `v` limited to `[lo, hi]` without `f64::clamp`'s panic on unordered bounds.
#[inline]
fn clamp_no_panic(v: f64, lo: f64, hi: f64) -> f64 {
    if v > hi {
        hi
    } else if v < lo {
        lo
    } else {
        v
    }
}

/// The actuators the rotor sees: the servo states (truth model) or the applied input.
#[inline]
fn servo_positions(heli: &Helicopter, h: &Hidden, u_applied: &Input) -> Input {
    if heli.has_hidden_states() {
        Input::from_fn(|i, _| h[ih::SERVO + i])
    } else {
        *u_applied
    }
}

/// Largest number of substeps one `step` call performs.
const MAX_SUBSTEPS: usize = 1_000_000;

impl SimulatedVehicle {
    /// A vehicle at `x0` with `u0` applied (clamped into the position limits).
    pub fn new(
        heli: Helicopter,
        x0: State,
        u0: Input,
        wind: WindModel,
        config: PlantConfig,
    ) -> Self {
        let seed = config.sensor_noise.as_ref().map(|n| n.seed).unwrap_or(0);
        let u_applied = heli.limits().clamp(&u0);
        let wind_now = wind.steady_ned_ft_s;
        let hidden = heli.equilibrium_hidden(&x0, &u_applied, &wind_now);
        let u_servo = servo_positions(&heli, &hidden, &u_applied);
        SimulatedVehicle {
            delay: Box::new(DelayLine::filled(&u_applied)),
            hidden,
            u_servo,
            heli,
            x: x0,
            u_applied,
            wind,
            wind_now_ned_ft_s: wind_now,
            config,
            time_s: 0.0,
            noise_rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }

    /// Integrate `dt_s` toward the command `u_cmd`, with fixed RK4 substeps of at most
    /// `substep_s`. Each substep first moves the applied input toward the command within
    /// the rate limits, then clamps it into the position limits, samples the wind once,
    /// and takes one RK4 step. Allocation-free; never panics.
    pub fn step(&mut self, u_cmd: &Input, dt_s: f64) -> PlantStatus {
        let mut status = PlantStatus::default();
        if !(dt_s > 0.0 && dt_s.is_finite()) {
            status.non_finite = true;
            return status;
        }
        let target = if all_finite(u_cmd) {
            *u_cmd
        } else {
            status.non_finite = true;
            self.u_applied
        };
        let sub = if self.config.substep_s > 0.0 && self.config.substep_s.is_finite() {
            self.config.substep_s
        } else {
            0.002
        };
        let n = ((dt_s / sub).ceil() as usize).clamp(1, MAX_SUBSTEPS);
        let h = dt_s / n as f64;
        let lim = *self.heli.limits();
        let truth = self.heli.has_hidden_states();
        let n_delay = if truth {
            let d = (self.heli.transport_delay_s() / h).round();
            if d.is_finite() && d > 0.0 {
                (d as usize).min(DELAY_CAPACITY - 1)
            } else {
                0
            }
        } else {
            0
        };
        for _ in 0..n {
            // Truth model: the command reaches the servos `n_delay` substeps late.
            let target = if truth {
                self.delay.push(&target, n_delay)
            } else {
                target
            };
            for i in 0..NU {
                // Rate limit toward the command, then the position limit. The rate limit
                // is reported only when it binds short of the reachable (clamped) command.
                let max_du = lim.rate_per_s[i] * h;
                let outside = !(target[i] >= lim.min[i] && target[i] <= lim.max[i]);
                status.position_limited[i] |= outside;
                let reachable = clamp_no_panic(target[i], lim.min[i], lim.max[i]);
                let du = reachable - self.u_applied[i];
                let next = if du > max_du {
                    status.rate_limited[i] = true;
                    self.u_applied[i] + max_du
                } else if du < -max_du {
                    status.rate_limited[i] = true;
                    self.u_applied[i] - max_du
                } else {
                    reachable
                };
                self.u_applied[i] = clamp_no_panic(next, lim.min[i], lim.max[i]);
            }
            // Dryden's V is the mean airspeed: relative to the steady wind only. Feeding
            // back the gust itself would close a loop (gust → airspeed → filter gain →
            // gust) that diverges in hover, where the gusts are comparable to the speed.
            let airspeed = {
                let v = Vec3::new(self.x[ix::VX], self.x[ix::VY], self.x[ix::VZ]);
                (v - self.wind.steady_ned_ft_s).norm()
            };
            let altitude_ft = -self.x[ix::Z];
            self.wind_now_ned_ft_s = self.wind.sample(h, airspeed, altitude_ft, self.x[ix::PSI]);
            if truth {
                let (next, next_h) = rk4_full(
                    &self.heli,
                    &self.x,
                    &self.hidden,
                    &self.u_applied,
                    &self.wind_now_ned_ft_s,
                    h,
                    StageInflows::WARM,
                );
                if !(all_finite(&next) && next_h.iter().all(|v| v.is_finite())) {
                    status.non_finite = true;
                    break;
                }
                self.x = next;
                self.hidden = next_h;
                self.u_servo = servo_positions(&self.heli, &self.hidden, &self.u_applied);
                self.time_s += h;
                continue;
            }
            let next = rk4(
                &self.heli,
                &self.x,
                &self.u_applied,
                &self.wind_now_ned_ft_s,
                h,
            );
            if !all_finite(&next) {
                status.non_finite = true;
                break;
            }
            self.x = next;
            self.time_s += h;
        }
        if !truth {
            self.u_servo = self.u_applied;
        }
        self.x[ix::PSI] = wrap_pi(self.x[ix::PSI]);
        status
    }

    /// True state.
    pub fn state(&self) -> &State {
        &self.x
    }

    /// Measured state: true state + bias + white noise (if configured), ψ wrapped.
    pub fn measured_state(&mut self) -> State {
        let mut m = self.x;
        if let Some(noise) = &self.config.sensor_noise {
            for i in 0..NX {
                let n: f64 = StandardNormal.sample(&mut self.noise_rng);
                m[i] += noise.bias[i] + noise.std[i] * n;
            }
            m[ix::PSI] = wrap_pi(m[ix::PSI]);
        }
        m
    }

    /// Input currently applied (after rate and position limits); with the truth model
    /// the servo positions (after the delay, the limits and the servo lag).
    pub fn applied_input(&self) -> &Input {
        &self.u_servo
    }

    /// The truth model's hidden states (zeros without it), in the order of [`ih`].
    pub fn hidden_state(&self) -> &Hidden {
        &self.hidden
    }

    /// Overwrite the hidden states (tests, restores of an external snapshot).
    pub fn set_hidden_state(&mut self, h: Hidden) {
        self.hidden = h;
        self.u_servo = servo_positions(&self.heli, &self.hidden, &self.u_applied);
    }

    /// Wind at the vehicle at the last substep, NED ft/s.
    pub fn wind_ned_ft_s(&self) -> &Vec3 {
        &self.wind_now_ned_ft_s
    }

    /// Simulated time, s.
    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// The helicopter model.
    pub fn helicopter(&self) -> &Helicopter {
        &self.heli
    }

    /// Replace the helicopter (e.g. a payload change at run time); state, input and wind kept.
    pub fn set_helicopter(&mut self, heli: Helicopter) {
        self.heli = heli;
    }

    /// Overwrite the state (reset). The truth model's hidden states restart at rest for
    /// the new state and the applied input.
    pub fn set_state(&mut self, x: State) {
        self.x = x;
        if self.heli.has_hidden_states() {
            self.hidden =
                self.heli
                    .equilibrium_hidden(&self.x, &self.u_applied, &self.wind_now_ned_ft_s);
            self.u_servo = servo_positions(&self.heli, &self.hidden, &self.u_applied);
        }
    }

    /// Replace the wind model.
    pub fn set_wind(&mut self, wind: WindModel) {
        self.wind = wind;
    }
}

/// The mutable state of a [`SimulatedVehicle`] (for snapshots): state, applied input,
/// turbulence generator (filter states and random generator), last wind sample, time and
/// sensor-noise generator. The helicopter (its parameters), the steady wind and the plant
/// configuration are not in it.
#[derive(Debug, Clone)]
pub struct PlantState {
    x: State,
    /// Truth model: hidden states, servo positions and the delay line (issue 10).
    hidden: Hidden,
    u_servo: Input,
    delay: Box<DelayLine>,
    u_applied: Input,
    turbulence: Option<crate::plant::wind::Dryden>,
    wind_now_ned_ft_s: Vec3,
    time_s: f64,
    noise_rng: ChaCha8Rng,
}

impl SimulatedVehicle {
    /// Its mutable state (see [`PlantState`]).
    pub fn plant_state(&self) -> PlantState {
        PlantState {
            x: self.x,
            hidden: self.hidden,
            u_servo: self.u_servo,
            delay: self.delay.clone(),
            u_applied: self.u_applied,
            turbulence: self.wind.turbulence.clone(),
            wind_now_ned_ft_s: self.wind_now_ned_ft_s,
            time_s: self.time_s,
            noise_rng: self.noise_rng.clone(),
        }
    }

    /// Put back a state from [`Self::plant_state`]; the helicopter and the configuration
    /// stay this vehicle's.
    pub fn set_plant_state(&mut self, s: &PlantState) {
        self.x = s.x;
        self.hidden = s.hidden;
        self.u_servo = s.u_servo;
        self.delay.clone_from(&s.delay);
        self.u_applied = s.u_applied;
        self.wind.turbulence.clone_from(&s.turbulence);
        self.wind_now_ned_ft_s = s.wind_now_ned_ft_s;
        self.time_s = s.time_s;
        self.noise_rng.clone_from(&s.noise_rng);
    }
}

#[cfg(test)]
#[path = "helicopter_tests.rs"]
mod tests;
