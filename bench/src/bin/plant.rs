//! Plant benchmark: the cost of the helicopter model and of its RK4 integration (SPEC §3).
//!
//! Prints one JSON object (see `bench/README.md`):
//! - `derivatives.<point>`: [`Helicopter::derivatives`] evaluations per second at hover and
//!   at a 50 ft/s trim, the points found here by a few Newton steps on the 7 trim equations;
//! - `rk4_500hz.<point>`: [`SimulatedVehicle::step`] with one 0.002 s RK4 substep per call,
//!   as simulated seconds per wall second (the state is put back to the trim every 0.5 s
//!   simulated, so the open-loop plant never leaves the trim region);
//! - `ratio_rk4_substep_to_derivative.<point>`: wall time of one RK4 substep ÷ wall time of
//!   one derivative evaluation, both measured in the same repetition; ≈ 4 (four evaluations)
//!   plus the rate/position limits, the wind sample and the state combinations.
//!
//! - `quasi_steady`: the same three figures for the issue-2 vehicle file (quasi-steady
//!   flapping, no hidden states), flown in the same run, and `truth_over_quasi_steady`:
//!   per point, the truth model's wall time per RK4 substep ÷ the quasi-steady model's
//!   (median of per-repetition ratios): what the hidden states, servos and delay line cost.
//!
//! For the truth model the "derivative" is [`Helicopter::evaluate_full`] (what the plant
//! integrates), not the residualized [`Helicopter::derivatives`] the design uses.
//!
//! Every figure is the median over [`REPS`] repetitions, interleaved so that a burst of
//! load on the (shared) machine hits all of them alike; `rel_spread` is (max − min) / median.

use std::hint::black_box;
use std::time::Instant;

use amtc_core::plant::vehicle::VehicleParams;
use amtc_core::plant::wind::WindModel;
use amtc_core::plant::{Diagnostics, Helicopter, PlantConfig, SimulatedVehicle};
use amtc_core::state::{ix, Input, State, Vec3};
use nalgebra::{SMatrix, SVector};
use serde_json::{json, Value};

/// Repetitions of every measurement.
const REPS: usize = 21;
/// Alternating rounds of the truth-model and quasi-steady measurements.
const ROUNDS: usize = 3;
/// Derivative evaluations per repetition and point.
const EVALS_PER_REP: usize = 50_000;
/// RK4 substeps per repetition and point (20 s simulated).
const SUBSTEPS_PER_REP: usize = 10_000;
/// Substeps between resets to the trim state (0.5 s simulated).
const RESET_EVERY: usize = 250;
/// Plant substep, s (500 Hz).
const SUBSTEP_S: f64 = 0.002;
/// Trim points: name and forward speed, ft/s.
const POINTS: [(&str, f64); 2] = [("hover", 0.0), ("fwd50", 50.0)];

/// Trim unknowns: the 5 actuators, roll and pitch.
type Unknowns = SVector<f64, 7>;

/// State and input of a level trim at `speed_ft_s` (heading north, nominal rotor speed).
fn trial(heli: &Helicopter, speed_ft_s: f64, z: &Unknowns) -> (State, Input) {
    let mut x = State::zeros();
    x[ix::Z] = -50.0;
    x[ix::VX] = speed_ft_s;
    x[ix::PHI] = z[5];
    x[ix::THETA] = z[6];
    x[ix::RPM] = heli.nominal_rpm();
    (x, Input::from_fn(|i, _| z[i]))
}

/// Trim residual: NED accelerations, Euler-angle accelerations and rotor acceleration.
fn residual(heli: &Helicopter, speed_ft_s: f64, z: &Unknowns) -> Unknowns {
    let (x, u) = trial(heli, speed_ft_s, z);
    let d = heli.derivatives(&x, &u, &Vec3::zeros());
    Unknowns::from_fn(|i, _| d[ix::VX + i])
}

/// A trim by Newton's method with a central-difference Jacobian: `(x, u, |residual|, steps)`.
fn trim(heli: &Helicopter, speed_ft_s: f64) -> (State, Input, f64, usize) {
    let mut z = Unknowns::from_column_slice(&[0.6, 0.17, 0.0, 0.0, 0.2, 0.0, 0.0]);
    let mut r = residual(heli, speed_ft_s, &z);
    let mut steps = 0;
    while steps < 20 && r.norm() > 1e-10 {
        let h = 1e-6;
        let mut jac = SMatrix::<f64, 7, 7>::zeros();
        for j in 0..7 {
            let mut zp = z;
            let mut zm = z;
            zp[j] += h;
            zm[j] -= h;
            let col =
                (residual(heli, speed_ft_s, &zp) - residual(heli, speed_ft_s, &zm)) / (2.0 * h);
            jac.set_column(j, &col);
        }
        let Some(dz) = jac.lu().solve(&r) else { break };
        z -= dz;
        r = residual(heli, speed_ft_s, &z);
        steps += 1;
    }
    let (x, u) = trial(heli, speed_ft_s, &z);
    (x, u, r.norm(), steps)
}

fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let n = s.len();
    if n == 0 {
        f64::NAN
    } else if n % 2 == 1 {
        s[n / 2]
    } else {
        0.5 * (s[n / 2 - 1] + s[n / 2])
    }
}

/// Median and relative spread `(max − min) / median` of per-repetition values.
fn summary(v: &[f64]) -> (f64, f64) {
    let m = median(v);
    let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    (m, (hi - lo) / m)
}

/// Wall seconds of `EVALS_PER_REP` derivative evaluations (the full model's for the truth
/// model, hidden states at rest).
fn time_derivatives(heli: &Helicopter, x: &State, u: &Input) -> f64 {
    let w = Vec3::zeros();
    let t0 = Instant::now();
    if heli.has_hidden_states() {
        let h = heli.equilibrium_hidden(x, u, &w);
        let mut d = Diagnostics::default();
        for _ in 0..EVALS_PER_REP {
            black_box(heli.evaluate_full(
                black_box(x),
                black_box(&h),
                black_box(u),
                black_box(&w),
                &mut d,
            ));
        }
    } else {
        for _ in 0..EVALS_PER_REP {
            black_box(heli.derivatives(black_box(x), black_box(u), black_box(&w)));
        }
    }
    t0.elapsed().as_secs_f64()
}

/// Wall seconds of `SUBSTEPS_PER_REP` one-substep vehicle steps; also whether any was non-finite.
fn time_rk4(veh: &mut SimulatedVehicle, x: &State, u: &Input) -> (f64, bool) {
    let mut bad = false;
    let t0 = Instant::now();
    for _ in 0..SUBSTEPS_PER_REP / RESET_EVERY {
        veh.set_state(*x);
        for _ in 0..RESET_EVERY {
            let st = veh.step(black_box(u), black_box(SUBSTEP_S));
            bad |= st.non_finite;
        }
    }
    (t0.elapsed().as_secs_f64(), bad)
}

fn main() {
    let params = match VehicleParams::builtin("rmax") {
        Ok(p) => p,
        Err(e) => {
            eprintln!("plant bench: {e}");
            std::process::exit(2);
        }
    };
    let qs_params = match VehicleParams::from_toml_str(
        include_str!("../../../crates/amtc-core/vehicles/rmax-quasi-steady.toml"),
        "rmax-quasi-steady.toml",
    ) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("plant bench: {e}");
            std::process::exit(2);
        }
    };
    let wall0 = Instant::now();
    // Rounds alternate the two vehicles so that a burst of load on the shared machine
    // hits both alike; the ratio is the median over rounds of the per-round ratio of
    // median substep times.
    let truth_heli = Helicopter::new(params);
    let qs_heli = Helicopter::new(qs_params);
    let mut round_ratios: std::collections::BTreeMap<&'static str, Vec<f64>> = Default::default();
    let mut truth = measure(truth_heli.clone());
    let mut qs = measure(qs_heli.clone());
    for round in 0..ROUNDS {
        if round > 0 {
            truth = measure(truth_heli.clone());
            qs = measure(qs_heli.clone());
        }
        for (name, _) in POINTS {
            round_ratios
                .entry(name)
                .or_default()
                .push(median(&truth.2[name]) / median(&qs.2[name]));
        }
    }
    let mut over = serde_json::Map::new();
    for (name, _) in POINTS {
        let (m, spread) = summary(&round_ratios[name]);
        over.insert(
            name.into(),
            json!({ "substep_cost_ratio": m, "rel_spread": spread, "rounds": ROUNDS }),
        );
    }
    let out: Value = json!({
        "vehicle": "rmax",
        "repetitions": REPS,
        "evals_per_rep": EVALS_PER_REP,
        "substeps_per_rep": SUBSTEPS_PER_REP,
        "substep_s": SUBSTEP_S,
        "trim": truth.0["trim"],
        "derivatives": truth.0["derivatives"],
        "rk4_500hz": truth.0["rk4_500hz"],
        "ratio_rk4_substep_to_derivative": truth.0["ratio_rk4_substep_to_derivative"],
        "quasi_steady": qs.0,
        "truth_over_quasi_steady": over,
        "bench_wall_s": wall0.elapsed().as_secs_f64(),
    });
    println!("{out}");
}

/// The figures of one vehicle: the JSON block, and per point the per-repetition wall
/// seconds per substep (for ratios against another vehicle measured the same way).
#[allow(clippy::type_complexity)]
fn measure(
    heli: Helicopter,
) -> (
    Value,
    (),
    std::collections::BTreeMap<&'static str, Vec<f64>>,
) {
    struct Point {
        name: &'static str,
        speed_ft_s: f64,
        x: State,
        u: Input,
        residual: f64,
        steps: usize,
        vehicle: SimulatedVehicle,
        eval_s: Vec<f64>,
        substep_s: Vec<f64>,
        ratio: Vec<f64>,
        non_finite: bool,
    }
    let mut points: Vec<Point> = POINTS
        .iter()
        .map(|&(name, speed_ft_s)| {
            let (x, u, residual, steps) = trim(&heli, speed_ft_s);
            let vehicle = SimulatedVehicle::new(
                heli.clone(),
                x,
                u,
                WindModel::calm(),
                PlantConfig {
                    substep_s: SUBSTEP_S,
                    sensor_noise: None,
                },
            );
            Point {
                name,
                speed_ft_s,
                x,
                u,
                residual,
                steps,
                vehicle,
                eval_s: Vec::with_capacity(REPS),
                substep_s: Vec::with_capacity(REPS),
                ratio: Vec::with_capacity(REPS),
                non_finite: false,
            }
        })
        .collect();

    // Warm-up (caches, branch predictors, CPU frequency), not recorded.
    for p in &mut points {
        time_derivatives(&heli, &p.x, &p.u);
        time_rk4(&mut p.vehicle, &p.x, &p.u);
    }
    for _ in 0..REPS {
        for p in &mut points {
            let te = time_derivatives(&heli, &p.x, &p.u) / EVALS_PER_REP as f64;
            let (tr, bad) = time_rk4(&mut p.vehicle, &p.x, &p.u);
            let tr = tr / SUBSTEPS_PER_REP as f64;
            p.non_finite |= bad;
            p.eval_s.push(te);
            p.substep_s.push(tr);
            p.ratio.push(tr / te);
        }
    }

    let mut trims = serde_json::Map::new();
    let mut derivs = serde_json::Map::new();
    let mut rk4 = serde_json::Map::new();
    let mut ratios = serde_json::Map::new();
    for p in &points {
        trims.insert(
            p.name.into(),
            json!({
                "speed_ft_s": p.speed_ft_s,
                "newton_steps": p.steps,
                "residual_norm": p.residual,
            }),
        );
        let evals_per_s: Vec<f64> = p.eval_s.iter().map(|t| 1.0 / t).collect();
        let (eps, eps_spread) = summary(&evals_per_s);
        derivs.insert(
            p.name.into(),
            json!({
                "evals_per_s": eps,
                "ns_per_eval": median(&p.eval_s) * 1e9,
                "rel_spread": eps_spread,
            }),
        );
        let rtf: Vec<f64> = p.substep_s.iter().map(|t| SUBSTEP_S / t).collect();
        let (rtf_med, rtf_spread) = summary(&rtf);
        rk4.insert(
            p.name.into(),
            json!({
                "sim_s_per_wall_s": rtf_med,
                "substeps_per_s": rtf_med / SUBSTEP_S,
                "ns_per_substep": median(&p.substep_s) * 1e9,
                "rel_spread": rtf_spread,
                "non_finite": p.non_finite,
            }),
        );
        let (r, r_spread) = summary(&p.ratio);
        ratios.insert(
            p.name.into(),
            json!({ "median": r, "rel_spread": r_spread }),
        );
    }

    let per_point = points
        .iter()
        .map(|p| (p.name, p.substep_s.clone()))
        .collect();
    (
        json!({
            "trim": trims,
            "derivatives": derivs,
            "rk4_500hz": rk4,
            "ratio_rk4_substep_to_derivative": ratios,
        }),
        (),
        per_point,
    )
}
