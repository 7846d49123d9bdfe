//! Snapshots hold mutable state only: a snapshot of a flight restores across a scheduled
//! controller swap (the box rebuilds the implementation that flew then, from the flight's
//! configuration), and the controller's gains are not in it (restored into a flight with
//! other gains, the other gains fly).

use super::tests::config;
use super::*;
use crate::control::{tracking_error, MtcState};

/// The fixture flight with swaps: `switched` requested at 5 s (carried out at the end of
/// the 20 s hover), `amtc` again requested at 25 s (at the next task boundary).
fn swap_config() -> SimConfig {
    let mut cfg = config();
    cfg.controller_events = vec![
        ControllerEvent {
            at_s: 5.0,
            controller: "switched".into(),
        },
        ControllerEvent {
            at_s: 25.0,
            controller: "amtc".into(),
        },
    ];
    cfg
}

fn flying(sim: &Simulation) -> &'static str {
    sim.graph()
        .component::<ControllerBox>("controller")
        .expect("controller box")
        .implementation_name()
}

fn swap_times(sim: &Simulation) -> Vec<(f64, String)> {
    sim.events()
        .iter()
        .filter(|e| e.3.starts_with("controller swapped to"))
        .map(|e| (e.0, e.3.clone()))
        .collect()
}

fn same_bits(a: &[f64], b: &[f64]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
}

#[test]
fn a_snapshot_taken_before_a_controller_swap_restores_and_the_flight_repeats_bit_for_bit() {
    let cfg = swap_config();
    // The reference: one flight straight through.
    let mut reference = Simulation::new(&cfg).expect("flight builds");
    reference.run();
    let swaps = swap_times(&reference);
    assert_eq!(swaps.len(), 2, "both swaps happened: {swaps:?}");
    let (t_first, t_second) = (swaps[0].0, swaps[1].0);
    assert!(
        10.0 < t_first && t_first < 22.0 && 22.0 < t_second,
        "swap times {swaps:?}"
    );
    assert!(reference.mission_done() && reference.fault().is_none());

    // The same flight, with snapshots before the first swap (amtc flying) and between the
    // swaps (switched flying), run to the end (amtc flying again), then restored.
    let mut sim = Simulation::new(&cfg).expect("flight builds");
    sim.advance_to(10.0);
    assert_eq!(flying(&sim), "amtc");
    let before_swap = sim.snapshot();
    sim.advance_to(22.0);
    assert_eq!(flying(&sim), "switched");
    let between_swaps = sim.snapshot();
    sim.run();
    assert_eq!(flying(&sim), "amtc");
    assert!(
        same_bits(sim.log(), reference.log()),
        "the snapshots did not disturb the flight"
    );

    // Back to 10 s: the pre-swap controller flies until the swap comes due again.
    let rows_at_10 = before_swap.log_len;
    sim.restore(&before_swap)
        .expect("a snapshot from before the swap restores");
    assert_eq!(sim.log().len(), rows_at_10);
    assert_eq!(
        flying(&sim),
        "amtc",
        "the controller flying at the snapshot is back"
    );
    sim.advance_to(t_first - 0.05);
    assert_eq!(
        flying(&sim),
        "amtc",
        "still the pre-swap controller just before the swap"
    );
    sim.advance_to(t_first + 0.05);
    assert_eq!(flying(&sim), "switched", "the swap happened again");
    sim.run();
    assert!(
        same_bits(&sim.log()[rows_at_10..], &reference.log()[rows_at_10..]),
        "log from the restore point"
    );
    assert!(same_bits(sim.log(), reference.log()));
    // The restore cut the events back to the snapshot's; the swaps were logged anew.
    assert_eq!(
        swap_times(&sim),
        swaps,
        "the restored flight swapped again, at the same times"
    );

    // Back to 22 s (switched was flying, amtc is): the switched controller is rebuilt.
    sim.restore(&between_swaps)
        .expect("a snapshot from between the swaps restores");
    assert_eq!(flying(&sim), "switched");
    sim.run();
    assert!(
        same_bits(sim.log(), reference.log()),
        "log after restoring between the swaps"
    );
}

#[test]
fn the_controller_snapshot_holds_state_not_gains() {
    let cfg = swap_config();
    let mut a = Simulation::new(&cfg).expect("flight builds");
    a.advance_to(10.0);
    let snap = a.snapshot();
    // What the controller box keeps: the implementation's name and its state type, which
    // has no field for a gain, trim or membership.
    let ci = a.graph().component_index("controller").expect("controller");
    let st = snap.graph.states[ci]
        .downcast_ref::<ControllerBoxState>()
        .expect("the box's state-only snapshot");
    assert_eq!(st.implementation, "amtc");
    assert!(st
        .controller
        .downcast_ref::<crate::control::Saved<MtcState>>()
        .is_some());
    assert!(st
        .controller
        .downcast_ref::<ModeTransitionController>()
        .is_none());
    a.advance_to(12.0);

    // A second flight of the same configuration takes the snapshot: it then repeats the
    // first flight bit for bit (the state carried everything that changes).
    let mut same = Simulation::new(&cfg).expect("flight builds");
    same.advance_to(12.0);
    same.restore(&snap)
        .expect("restores into another flight of the same configuration");
    a.restore(&snap).expect("restores");
    a.run();
    same.run();
    assert!(same_bits(a.log(), same.log()));

    // A flight whose local LQR gains are 1.5 times larger takes the snapshot: the next
    // command is the one its own gains give (K_C e + u_trim from the restored state and
    // set point), not the snapshot flight's.
    let mut other_cfg = cfg.clone();
    for m in &mut other_cfg.modes {
        for row in &mut m.k {
            for k in row.iter_mut() {
                *k *= 1.5;
            }
        }
    }
    let mut other = Simulation::new(&other_cfg).expect("flight builds");
    other.advance_to(12.0);
    other
        .restore(&snap)
        .expect("restores into a flight with other gains");
    let x = State::from_column_slice(other.graph().output("vehicle.state").expect("state"));
    other.graph_mut().step_tick();
    let xd = State::from_column_slice(
        other
            .graph()
            .output("mid_level.setpoint")
            .expect("setpoint"),
    );
    let u = Input::from_column_slice(other.graph().output("controller.u").expect("u"));
    let mode = other.graph().output("controller.mode").expect("mode");
    assert_eq!(mode[0], 0.0, "hover at 10 s");
    let e = tracking_error(&x, &xd);
    let hover = |c: &SimConfig| local_controller(&c.modes[0]).expect("hover design");
    let (kc, ka) = (hover(&other_cfg), hover(&cfg));
    let expect_c = kc.k * e + kc.u_trim;
    let expect_a = ka.k * e + ka.u_trim;
    let err_c = (u - expect_c).amax();
    let gap = (expect_c - expect_a).amax();
    assert!(
        err_c <= 1e-12 * (1.0 + expect_c.amax()),
        "u = K_C e + u_trim: error {err_c:e}"
    );
    assert!(
        gap > 1e3 * err_c.max(1e-15),
        "the two designs give different commands here ({gap:e})"
    );
}

#[test]
fn a_vehicle_snapshot_before_a_payload_change_restores_the_weight_and_the_flight() {
    let mut cfg = config();
    cfg.payload_events = vec![PayloadEvent {
        at_s: 15.0,
        delta_weight_lb: 25.0,
    }];
    let mut reference = Simulation::new(&cfg).expect("flight builds");
    reference.run();
    let weight = |s: &Simulation| {
        s.graph()
            .component::<VehicleLink>("vehicle")
            .expect("vehicle")
            .vehicle()
            .helicopter()
            .params()
            .weight_lb()
    };
    let mut sim = Simulation::new(&cfg).expect("flight builds");
    sim.advance_to(10.0);
    let w0 = weight(&sim);
    let snap = sim.snapshot();
    let vi = sim.graph().component_index("vehicle").expect("vehicle");
    assert!(
        snap.graph.states[vi]
            .downcast_ref::<VehicleLinkState>()
            .is_some(),
        "state-only vehicle snapshot"
    );
    sim.run();
    assert_eq!(weight(&sim), w0 + 25.0, "the payload was picked up");
    sim.restore(&snap).expect("restores");
    assert_eq!(
        weight(&sim).to_bits(),
        w0.to_bits(),
        "the weight at the snapshot is back"
    );
    sim.run();
    assert!(
        same_bits(sim.log(), reference.log()),
        "the restored flight repeats the reference bit for bit"
    );
}

#[test]
fn a_controller_state_that_does_not_fit_is_refused_and_changes_nothing() {
    let cfg = swap_config();
    let mut a = Simulation::new(&cfg).expect("flight builds");
    a.advance_to(10.0);
    let snap = a.snapshot();
    let ci = a.graph().component_index("controller").expect("controller");
    let state = &*snap.graph.states[ci];
    // A box of a flight with two of the three modes (and their transition only).
    let modes = cfg.modes[..2].to_vec();
    let names: Vec<&str> = modes.iter().map(|m| m.name.as_str()).collect();
    let transitions: Vec<TransitionDesign> = cfg
        .transitions
        .iter()
        .filter(|t| t.modes.iter().all(|m| names.contains(&m.as_str())))
        .cloned()
        .collect();
    let catalog = Arc::new(ControllerCatalog::new(modes, transitions, vec![]));
    for flying in ["amtc", "switched"] {
        let mut small =
            ControllerBox::new(Arc::clone(&catalog), flying, Input::zeros(), 10).expect("box");
        let before = small.snapshot();
        let err = small
            .restore(state)
            .expect_err("a three-mode amtc state into a two-mode flight");
        assert!(err.to_string().contains("snapshot"), "{err}");
        assert_eq!(
            small.implementation_name(),
            flying,
            "unchanged after the refusal"
        );
        let after = small.snapshot();
        let (b, f) = (
            before.downcast_ref::<ControllerBoxState>().expect("state"),
            after.downcast_ref::<ControllerBoxState>().expect("state"),
        );
        assert_eq!(
            (b.implementation, b.last_code.to_bits(), b.last_acm_seq),
            (f.implementation, f.last_code.to_bits(), f.last_acm_seq)
        );
    }
    // A state of another component type is refused too.
    let vi = a.graph().component_index("vehicle").expect("vehicle");
    let mut fresh =
        ControllerBox::new(Arc::clone(&catalog), "switched", Input::zeros(), 10).expect("box");
    assert!(fresh.restore(&*snap.graph.states[vi]).is_err());
}
