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
