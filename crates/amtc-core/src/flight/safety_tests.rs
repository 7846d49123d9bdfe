//! Safety functions in a whole flight (issue 12): a breach triggers the configured action
//! and the flight ends with a reason, never below ground; a crash ends the flight.

use super::*;

fn hover_config() -> SimConfig {
    let text = include_str!("../../tests/data/hover-short-amtc.simconfig.json");
    let mut cfg: SimConfig = serde_json::from_str(text).expect("fixture parses");
    cfg.controller = "gain-scheduled".into();
    cfg.trajectory.jerk_window_s = 0.6;
    cfg.trajectory.attitude_feedforward = true;
    cfg
}

fn altitudes(sim: &Simulation) -> Vec<f64> {
    sim.log()
        .chunks(LOG_WIDTH)
        .map(|r| -r[col::X + ix::Z])
        .collect()
}

/// A payload the vehicle cannot lift (+120 lb on 207 lb: no hover trim above ~260 lb).
fn heavy(cfg: &mut SimConfig, action: BreachAction) {
    cfg.payload_events = vec![PayloadEvent {
        at_s: 5.0,
        delta_weight_lb: 120.0,
    }];
    cfg.safety.breach_action = action;
}

#[test]
fn a_payload_the_vehicle_cannot_lift_triggers_hold_and_ends_the_flight_at_the_ground_with_a_reason()
{
    let mut cfg = hover_config();
    heavy(&mut cfg, BreachAction::Hold);
    let mut sim = Simulation::new(&cfg).expect("flight");
    sim.run();
    let ev: Vec<&str> = sim.events().iter().map(|e| e.3.as_str()).collect();
    let breach = ev
        .iter()
        .position(|e| e.starts_with("safety:") && e.contains("breach_action hold: hold at"))
        .unwrap_or_else(|| panic!("no hold: {ev:?}"));
    let fault = sim.fault().expect("the flight ends with a reason");
    eprintln!(
        "breach: {}\nend: {fault}\nat t = {:.2} s",
        ev[breach],
        sim.time_s()
    );
    assert!(fault.starts_with("crash: ground contact"), "{fault}");
    assert!(
        sim.time_s() < 100.0,
        "ended at the ground, not at the duration limit"
    );
    let alt = altitudes(&sim);
    let lowest = alt.iter().copied().fold(f64::MAX, f64::min);
    assert!(lowest >= 0.0, "a log row below ground: {lowest}");
    // The old behaviour (a breach logged once, the flight flying on to the duration limit
    // of 120 s) fails both: the vehicle sinks through the ground at ~25 s.
}

#[test]
fn a_breach_with_warn_flies_on_and_a_crash_still_ends_the_flight() {
    let mut cfg = hover_config();
    heavy(&mut cfg, BreachAction::Warn);
    let mut sim = Simulation::new(&cfg).expect("flight");
    sim.run();
    let ev: Vec<&str> = sim.events().iter().map(|e| e.3.as_str()).collect();
    assert!(
        ev.iter().any(|e| e.contains("breach_action warn")),
        "{ev:?}"
    );
    assert!(sim
        .fault()
        .unwrap_or("")
        .starts_with("crash: ground contact"));
    assert!(altitudes(&sim).iter().all(|a| *a >= 0.0));
}

#[test]
fn land_descends_where_the_vehicle_is_and_touches_down_gently() {
    // A breach at once: the start (50 ft) is above the fence's ceiling of 48 ft.
    let mut cfg = hover_config();
    cfg.mission_json =
        r#"{"geofence":{"radius_ft":1000.0,"min_altitude_ft":10.0,"max_altitude_ft":48.0},
        "sections":[{"limits":{"max_speed_ft_s":15.0,"max_accel_ft_s2":3.0},
        "commands":[{"hover":{"duration_s":60.0}}]}]}"#
            .into();
    cfg.safety.breach_action = BreachAction::Land;
    let mut sim = Simulation::new(&cfg).expect("flight");
    sim.run();
    let ev: Vec<&str> = sim.events().iter().map(|e| e.3.as_str()).collect();
    let fault = sim.fault().unwrap_or("");
    eprintln!("{fault} at {:.1} s", sim.time_s());
    assert!(
        ev.iter().any(|e| e.contains("breach_action land: land at")),
        "{ev:?}"
    );
    assert!(fault.contains("landed: touchdown"), "{fault} / {ev:?}");
    assert!(altitudes(&sim).iter().all(|a| *a >= 0.0));
    let x = sim.graph().output_by_id(sim.id_true_state);
    let drift = x[ix::X].hypot(x[ix::Y]);
    assert!(drift < 5.0, "landed {drift:.1} ft from where it was");
}

#[test]
fn tilt_beyond_the_limit_is_a_crash_and_nan_is_one_too() {
    let s = SafetyConfig::default();
    let mut x = [0.0; NX];
    x[ix::Z] = -50.0;
    assert!(s.crash(&x, false).is_none());
    x[ix::PHI] = 61f64.to_radians();
    assert!(matches!(s.crash(&x, false), Some(CrashOrLanding::Crash(m)) if m.contains("attitude")));
    x[ix::PHI] = f64::NAN;
    assert!(matches!(s.crash(&x, false), Some(CrashOrLanding::Crash(_))));
    let bad = SafetyConfig {
        max_tilt_deg: f64::NAN,
        ..SafetyConfig::default()
    };
    assert!(bad.validate().is_err());
}
