//! Flight benchmark: the whole flight graph (planner, trajectory generator, controller,
//! plant) against the plant alone, with per-component step times (SPEC §8).
//!
//! `flight SIMCONFIG.json` reads a native [`SimConfig`] (as `bench/run.py` or `amtc fly`
//! builds it), builds the [`Simulation`], switches the graph's profiling on, flies it to the
//! end and prints one JSON object (see `bench/README.md`). The flight is repeated [`REPS`]
//! times; wall times and ratios are medians, `rel_spread` is (max − min) / median.
//!
//! - `flight_time_s`, `wall_s`, `real_time_factor` of the full graph (profiling on; the
//!   build of the simulation is not timed);
//! - `components`: calls, total, mean, p50, p99 and max step time per component (from the
//!   repetition of median wall time);
//! - `plant_alone`: the same vehicle, wind and start state integrating the same simulated
//!   time with the start input held (state put back to the start every 1 s simulated, since
//!   the open-loop helicopter is unstable);
//! - `ratio_graph_to_plant_rtf`: real-time factor of the graph ÷ that of the plant alone,
//!   the in-run baseline (1 would mean everything but the plant is free);
//! - `profiling_overhead`: wall time of the profiled flight ÷ the same flight flown again
//!   with profiling off (neighbouring measurements).
//!
//! Exits 2 for a missing or invalid configuration, 1 when the flight faulted.

use std::time::Instant;

use amtc_core::flight::{SimConfig, Simulation};
use amtc_core::plant::vehicle::VehicleParams;
use amtc_core::plant::wind::{Dryden, WindModel};
use amtc_core::plant::{Helicopter, PlantConfig, SimulatedVehicle};
use amtc_core::state::{Input, State, Vec3};
use serde_json::json;

/// Repetitions of the flight (each about 1 s of wall time for the paper mission).
const REPS: usize = 5;
/// Plant-alone substeps between resets to the start state (1 s at 500 Hz).
const RESET_EVERY_S: f64 = 1.0;

fn fail(code: i32, msg: impl std::fmt::Display) -> ! {
    eprintln!("flight bench: {msg}");
    std::process::exit(code)
}

/// Builds and flies the whole flight; returns the simulation and the wall time, s.
fn fly(cfg: &SimConfig, profiling: bool) -> (Simulation, f64) {
    let mut sim = Simulation::new(cfg).unwrap_or_else(|e| fail(2, e));
    sim.graph_mut().set_profiling(profiling);
    let t0 = Instant::now();
    sim.run();
    (sim, t0.elapsed().as_secs_f64())
}

/// The flight's vehicle alone, from the same config, for `ticks` substeps:
/// `(wall s, resets to the start state, any substep non-finite)`.
fn plant_alone(cfg: &SimConfig, ticks: u64) -> (f64, u64, bool) {
    let params = VehicleParams::from_toml_str(&cfg.vehicle_toml, &cfg.vehicle_source)
        .unwrap_or_else(|e| fail(2, e));
    let heli = Helicopter::new(params);
    let x0 = State::from_column_slice(&cfg.start_state);
    let u0 = Input::from_column_slice(&cfg.start_input);
    let w = cfg.wind.steady_ned_ft_s;
    let turbulence = if cfg.wind.turbulence_intensity_ft_s > 0.0 {
        Some(
            Dryden::new(cfg.wind.turbulence_intensity_ft_s, cfg.wind.turbulence_seed)
                .unwrap_or_else(|e| fail(2, e)),
        )
    } else {
        None
    };
    let wind = WindModel {
        steady_ned_ft_s: Vec3::new(w[0], w[1], w[2]),
        turbulence,
    };
    let mut veh = SimulatedVehicle::new(
        heli,
        x0,
        u0,
        wind,
        PlantConfig {
            substep_s: cfg.substep_s,
            sensor_noise: None,
        },
    );
    let reset_every = ((RESET_EVERY_S / cfg.substep_s).round() as u64).max(1);
    let mut resets = 0;
    let mut non_finite = false;
    let t0 = Instant::now();
    for i in 0..ticks {
        if i > 0 && i % reset_every == 0 {
            veh.set_state(x0);
            resets += 1;
        }
        let st = veh.step(std::hint::black_box(&u0), cfg.substep_s);
        non_finite |= st.non_finite;
    }
    std::hint::black_box(veh.state());
    (t0.elapsed().as_secs_f64(), resets, non_finite)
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

/// `(max − min) / median`.
fn rel_spread(v: &[f64]) -> f64 {
    let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    (hi - lo) / median(v)
}

fn main() {
    let Some(path) = std::env::args().nth(1) else {
        fail(
            2,
            "usage: flight SIMCONFIG.json (a native SimConfig, e.g. written by bench/run.py)",
        )
    };
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| fail(2, format!("{path}: {e}")));
    let cfg: SimConfig =
        serde_json::from_str(&text).unwrap_or_else(|e| fail(2, format!("{path}: {e}")));

    // Each repetition flies the profiled graph, then the plant alone over the same simulated
    // time, then the unprofiled graph, so that the ratios compare neighbouring measurements.
    let mut profiled: Vec<(Simulation, f64)> = Vec::with_capacity(REPS);
    let mut plant: Vec<(f64, u64, bool)> = Vec::with_capacity(REPS);
    let mut unprofiled_s = Vec::with_capacity(REPS);
    for _ in 0..REPS {
        let (sim, wall_s) = fly(&cfg, true);
        let ticks = sim.graph().tick();
        plant.push(plant_alone(&cfg, ticks));
        let (sim_off, wall_off_s) = fly(&cfg, false);
        // The flight is deterministic: every repetition runs the same ticks.
        if sim_off.graph().tick() != ticks
            || profiled
                .first()
                .is_some_and(|(s, _)| s.graph().tick() != ticks)
        {
            fail(
                1,
                "the repetitions of the flight ran different numbers of ticks",
            );
        }
        unprofiled_s.push(wall_off_s);
        profiled.push((sim, wall_s));
    }

    let walls: Vec<f64> = profiled.iter().map(|(_, w)| *w).collect();
    let plant_walls: Vec<f64> = plant.iter().map(|p| p.0).collect();
    // RTF(graph) / RTF(plant) over the same simulated time = wall(plant) / wall(graph).
    let ratio: Vec<f64> = walls.iter().zip(&plant_walls).map(|(g, p)| p / g).collect();
    let overhead: Vec<f64> = walls
        .iter()
        .zip(&unprofiled_s)
        .map(|(on, off)| on / off)
        .collect();
    let wall_s = median(&walls);

    // Step times of the repetition with the median wall time.
    let mut order: Vec<usize> = (0..REPS).collect();
    order.sort_by(|&a, &b| walls[a].total_cmp(&walls[b]));
    let (sim, rep_wall_s) = &profiled[order[REPS / 2]];
    let graph = sim.graph();
    let ticks = graph.tick();
    let flight_time_s = sim.time_s();
    let components = graph.profile();
    let stepped_s: f64 = components.iter().map(|c| c.total_s).sum();
    let counts = sim.counts();
    let (_, resets, plant_non_finite) = plant[order[REPS / 2]];
    let plant_wall_s = median(&plant_walls);
    let unprofiled_wall_s = median(&unprofiled_s);

    let out = json!({
        "scenario": cfg.name,
        "controller": cfg.controller,
        "repetitions": REPS,
        "flight_time_s": flight_time_s,
        "ticks": ticks,
        "mission_done": sim.mission_done(),
        "fault": sim.fault(),
        "tasks": { "total": counts.total, "succeeded": counts.succeeded, "failed": counts.failed },
        "wall_s": wall_s,
        "real_time_factor": flight_time_s / wall_s,
        "rel_spread": rel_spread(&walls),
        "components": components,
        "components_share_of_wall": stepped_s / rep_wall_s,
        "plant_alone": {
            "wall_s": plant_wall_s,
            "real_time_factor": flight_time_s / plant_wall_s,
            "substeps": ticks,
            "resets_to_start": resets,
            "non_finite": plant_non_finite,
            "rel_spread": rel_spread(&plant_walls),
        },
        "ratio_graph_to_plant_rtf": { "median": median(&ratio), "rel_spread": rel_spread(&ratio) },
        "unprofiled": {
            "wall_s": unprofiled_wall_s,
            "real_time_factor": flight_time_s / unprofiled_wall_s,
            "rel_spread": rel_spread(&unprofiled_s),
        },
        "profiling_overhead": { "median": median(&overhead), "rel_spread": rel_spread(&overhead) },
    });
    println!("{out}");
    if sim.fault().is_some() {
        std::process::exit(1);
    }
}
