//! Whole-flight checks of the graph: the hot loop of a complete flight (planner, trajectory
//! generator, mode transition controller, adaptation mechanism, plant with turbulence)
//! allocates nothing between events, and two flights of the same configuration are
//! bit-identical.
//!
//! The fixture `tests/data/hover-short-amtc.simconfig.json` is the built-in `hover-short`
//! scenario's `SimConfig` (written by `amtc.flight.sim_config`, turbulence 2 ft/s) with
//! its ACMs and APMs removed to keep it small; they are trained here in Rust with the same
//! library calls the design step makes.

use super::*;
use crate::adaptation::ActivePlantModel;
use crate::runtime::tests::count_allocs;

pub(super) fn config() -> SimConfig {
    let text = include_str!("../../tests/data/hover-short-amtc.simconfig.json");
    let mut cfg: SimConfig = serde_json::from_str(text).expect("fixture parses");
    let params = VehicleParams::from_toml_str(&cfg.vehicle_toml, "fixture").expect("vehicle");
    let heli = Helicopter::new(params);
    let modes = cfg.modes.clone();
    for t in &mut cfg.transitions {
        let find = |n: &str| {
            modes
                .iter()
                .find(|m| m.name == n)
                .expect("mode of the transition")
        };
        let (a, b) = (find(&t.modes[0]), find(&t.modes[1]));
        let ma = membership(a).expect("membership");
        let mb = membership(b).expect("membership");
        t.acm = Some(ActiveControlModel::train(&ma, &mb, 400, 7, 1).expect("acm"));
        let trims = [
            (
                State::from_column_slice(&a.x_trim),
                Input::from_column_slice(&a.u_trim),
            ),
            (
                State::from_column_slice(&b.x_trim),
                Input::from_column_slice(&b.u_trim),
            ),
        ];
        t.apm = Some(ActivePlantModel::pretrain(&heli, &trims, cfg.dt_s, 1500, 6, 7).expect("apm"));
    }
    cfg
}

#[test]
fn a_whole_flight_allocates_nothing_between_events() {
    let cfg = config();
    let mut sim = Simulation::new(&cfg).expect("flight builds");
    assert!(
        sim.adaptation().is_some(),
        "the amtc flight has its adaptation box"
    );
    // Through the first task boundaries (events are logged: they may allocate).
    sim.advance_to(2.0);
    let events_before = sim.events().len();
    // A stretch of hover with turbulence: every component fires, no event is due.
    let (_, n) = count_allocs(|| sim.advance_to(12.0));
    assert_eq!(
        sim.events().len(),
        events_before,
        "no event in the measured window"
    );
    assert_eq!(
        n, 0,
        "allocations in 10 s of flight (5000 plant steps, 500 control steps)"
    );
    // The rest of the flight (transitions, adaptation updates) still allocates only for events.
    let (_, n_rest) = count_allocs(|| sim.run());
    let events = sim.events().len() - events_before;
    assert!(sim.mission_done() && sim.fault().is_none());
    assert!(
        sim.adaptation()
            .map(|a| a.counts().acm_updates)
            .unwrap_or(0)
            > 0,
        "the ACM was adapted"
    );
    assert!(
        n_rest <= 16 * events as u64 + 16,
        "{n_rest} allocations for {events} events over the rest of the flight"
    );
}

#[test]
fn same_configuration_same_flight_bit_for_bit() {
    let cfg = config();
    let mut a = Simulation::new(&cfg).expect("flight builds");
    let mut b = Simulation::new(&cfg).expect("flight builds");
    a.run();
    b.run();
    assert_eq!(a.log().len(), b.log().len());
    assert!(a
        .log()
        .iter()
        .zip(b.log())
        .all(|(x, y)| x.to_bits() == y.to_bits()));
    let mut c_cfg = cfg.clone();
    c_cfg.wind.turbulence_seed += 1;
    let mut c = Simulation::new(&c_cfg).expect("flight builds");
    c.run();
    assert!(
        a.log()
            .iter()
            .zip(c.log())
            .any(|(x, y)| x.to_bits() != y.to_bits()),
        "another seed, another flight"
    );
}

#[test]
fn every_box_reports_the_kind_it_is_registered_under() {
    let parts = FlightParts::new(&config()).expect("parts");
    assert!(parts.has_adaptation());
    for name in parts.components() {
        let spec = BOXES
            .iter()
            .find(|b| b.name == name)
            .expect("a box of the graph");
        let comp = parts.component(name).expect("component");
        assert_eq!(comp.kind(), spec.kind, "box {name}");
    }
}

/// The mid level's incremental preview equals a full recomputation at every control step
/// (entry j sampled at the time of tick + j·period), and entry 1 is, bit for bit, the set
/// point the next step produces whenever no new task arrived in between. The previous
/// scheme sampled at `t + j·dt`, which is not the time of the step at that tick for a
/// large part of the entries (so reusing its entries would not have been exact).
#[test]
fn incremental_preview_is_the_full_preview_and_the_future_set_points() {
    let cfg = config();
    let mut sim = Simulation::new(&cfg).expect("flight builds");
    let id_prev = sim.graph().output_id("mid_level.preview").expect("port");
    let id_sp = sim.graph().output_id("mid_level.setpoint").expect("port");
    let base = sim.graph().base_dt_s();
    let p = sim.control_ticks;
    let mut last: Option<(u64, Vec<f64>, u64)> = None; // (tick, preview, task seq)
    let (mut checked, mut matched_next, mut matched_old, mut old_total) = (0, 0, 0, 0);
    // Stop after each control tick (the outputs then hold that tick's values).
    let mut next = 0u64;
    loop {
        if sim.advance_to((next + 1) as f64 * base) || next > 40_000 {
            break;
        }
        let tick = next;
        next = sim.graph().tick() + p - 1;
        if !tick.is_multiple_of(p) {
            continue;
        }
        let g = sim.graph();
        let prev = g.output_by_id(id_prev).to_vec();
        let sp = g.output_by_id(id_sp).to_vec();
        let ml = g.component::<MidLevel>("mid_level").expect("mid level");
        let seq = ml.last_task_seq;
        for (j, chunk) in prev.chunks_exact(NX).enumerate() {
            let mut full = [State::zeros()];
            let t_j = (tick + j as u64 * p) as f64 * base;
            ml.generator().preview(t_j, 0.0, &mut full);
            assert_eq!(chunk, full[0].as_slice(), "tick {tick}, entry {j}");
        }
        assert_eq!(
            &prev[..NX],
            &sp[..],
            "tick {tick}: entry 0 is the set point"
        );
        if let Some((t0, old, seq0)) = &last {
            if *t0 + p == tick && *seq0 == seq {
                checked += 1;
                matched_next += usize::from(old[NX..2 * NX] == sp[..]);
                // The previous scheme's sample times t + j·dt against the times of the
                // steps at those ticks.
                let dt = sim.parts.cfg.dt_s;
                let n = prev.len() / NX;
                for j in 1..n {
                    let old_t = tick as f64 * base + j as f64 * dt;
                    matched_old += usize::from(old_t == (tick + j as u64 * p) as f64 * base);
                    old_total += 1;
                }
            }
        }
        last = Some((tick, prev, seq));
    }
    assert!(checked > 500, "{checked} steps checked");
    assert_eq!(matched_next, checked, "entry 1 is the next set point");
    // The step takes its set point from the kept preview (not sampled again) whenever
    // the plan did not change: at least at every step checked above, and the published
    // set point was compared with a fresh sample at every control step.
    let reused = sim
        .graph()
        .component::<MidLevel>("mid_level")
        .expect("mid level")
        .setpoints_from_preview;
    assert!(
        reused >= checked as u64,
        "{reused} set points reused, {checked} steps checked"
    );
    assert!(
        (matched_old as f64) < 0.8 * old_total as f64,
        "t + j·dt would hit the steps' times too ({matched_old} of {old_total}): the check could not tell"
    );
    eprintln!("previous scheme: {matched_old} of {old_total} preview times were the steps' times");
}
