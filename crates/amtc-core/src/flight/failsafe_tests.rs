//! The vehicle link's failsafe (issue 12): commands cut at speed, the hold, the hand-back.
//!
//! A flight at ~50 ft/s (the fixture's three modes, the gain-scheduled controller, the
//! scenarios' jerk window and attitude feed-forward, Dryden turbulence of 2 ft/s) is flown
//! in process; at that instant
//! the commands stop. The failsafe must bring the vehicle to a hover near its hold point,
//! never losing more than a few feet of height; the old behaviour (the vehicle link holds
//! the last command) is flown from the same instant and must fail the same bounds.

use super::*;
use crate::flight::host::ComponentHost;

fn config_at_speed() -> SimConfig {
    let text = include_str!("../../tests/data/hover-short-amtc.simconfig.json");
    let mut cfg: SimConfig = serde_json::from_str(text).expect("fixture parses");
    cfg.controller = "gain-scheduled".into();
    cfg.trajectory.jerk_window_s = 0.6;
    cfg.trajectory.attitude_feedforward = true;
    cfg.mission_json =
        r#"{"geofence":{"radius_ft":20000.0,"min_altitude_ft":10.0,"max_altitude_ft":400.0},
        "sections":[{"limits":{"max_speed_ft_s":50.0,"max_accel_ft_s2":4.0},
        "commands":[{"goto_hover":{"position_ned_ft":[6000.0,0.0,-50.0],"speed_ft_s":50.0}}]}]}"#
            .into();
    cfg.duration_limit_s = 400.0;
    cfg
}

/// Fly in process until the vehicle is at `speed` ft/s; the vehicle and the last command.
fn at_speed(cfg: &SimConfig, speed: f64) -> (SimulatedVehicle, Input) {
    let mut sim = Simulation::new(cfg).expect("flight builds");
    let mut t = 0.0;
    loop {
        t += 0.1;
        assert!(!sim.advance_to(t), "the flight ended before {speed} ft/s");
        let link = sim
            .graph()
            .component::<VehicleLink>("vehicle")
            .expect("link");
        let x = link.vehicle().state();
        if x[ix::VX].hypot(x[ix::VY]) >= speed {
            let id = sim.graph().output_id("controller.u").expect("u");
            let u = Input::from_column_slice(sim.graph().output_by_id(id));
            return (link.vehicle().clone(), u);
        }
        assert!(t < 120.0, "never reached {speed} ft/s");
    }
}

struct Cut {
    /// Link output per control step.
    u: Vec<Input>,
    x: Vec<State>,
}

/// Fly `seconds` from the vehicle `v`; `command(k, x)` gives the command of control step k
/// and its age, or `None` to bypass the failsafe (the old link: the command is applied).
fn fly(
    v: &mut SimulatedVehicle,
    fs: Option<&mut LinkFailsafe>,
    seconds: f64,
    dt: f64,
    ticks: u32,
    mut command: impl FnMut(usize, &State) -> (Input, f64),
) -> Cut {
    let mut out = Cut {
        u: Vec::new(),
        x: Vec::new(),
    };
    let n = (seconds / dt).round() as usize;
    let sub = dt / f64::from(ticks);
    let mut fs = fs;
    for k in 0..n {
        let x = v.measured_state();
        let (u_cmd, age) = command(k, &x);
        let u = match fs.as_deref_mut() {
            Some(f) => f.step(k as f64 * dt, &x, &u_cmd, age, 0.0).0,
            None => u_cmd,
        };
        for _ in 0..ticks {
            v.step(&u, sub);
        }
        out.u.push(u);
        out.x.push(*v.state());
    }
    out
}

#[test]
fn commands_cut_at_speed_the_link_brakes_to_a_hover_near_its_hold_point_above_ground() {
    let cfg = config_at_speed();
    let parts = FlightParts::new(&cfg).expect("parts");
    let dt = cfg.dt_s;
    let ticks = parts.control_ticks;
    let (v0, u_last) = at_speed(&cfg, 48.0);
    let z0 = v0.state()[ix::Z];
    let p0 = Vec3::new(v0.state()[ix::X], v0.state()[ix::Y], z0);

    // With the failsafe: commands stop (the last one held, its age growing).
    let mut fs = parts.link_failsafe().expect("failsafe");
    let deadline = fs.params().command_deadline_s;
    let mut v = v0.clone();
    let run = fly(&mut v, Some(&mut fs), 40.0, dt, ticks, |k, _| {
        (u_last, k as f64 * dt)
    });
    assert_eq!(fs.phase(), FailsafePhase::Holding);
    assert_eq!(fs.engagements(), 1);
    let hold = fs.hold_point();
    // The hold point lies ahead, at about the stopping distance at the braking rate.
    let d_stop = (hold - p0).norm();
    let v_stop = 48.0_f64;
    let a = fs.params().brake_accel_ft_s2;
    assert!(
        d_stop >= v_stop * v_stop / (2.0 * a) && d_stop <= 2.0 * v_stop * v_stop / (2.0 * a) + 60.0,
        "hold point {d_stop:.0} ft ahead"
    );
    let lowest = run.x.iter().map(|x| x[ix::Z]).fold(f64::MIN, f64::max);
    let highest = run.x.iter().map(|x| x[ix::Z]).fold(f64::MAX, f64::min);
    let xe = run.x.last().unwrap();
    let pe = Vec3::new(xe[ix::X], xe[ix::Y], xe[ix::Z]);
    let speed_end = Vec3::new(xe[ix::VX], xe[ix::VY], xe[ix::VZ]).norm();
    let tilt = run
        .x
        .iter()
        .map(|x| x[ix::PHI].abs().max(x[ix::THETA].abs()))
        .fold(0.0, f64::max);
    eprintln!(
        "failsafe: hold {d_stop:.0} ft ahead, end {:.4} ft from it at {speed_end:.4} ft/s, \
         height {:.1}..{:.1} ft (start {:.1}), max tilt {:.1} deg",
        (pe - hold).norm(),
        -lowest,
        -highest,
        -z0,
        tilt.to_degrees()
    );
    assert!(lowest - z0 < 10.0, "lost {:.1} ft of height", lowest - z0);
    assert!(lowest < 0.0, "below ground");
    assert!(
        (pe - hold).norm() < 5.0,
        "{:.1} ft from the hold point",
        (pe - hold).norm()
    );
    assert!(speed_end < 1.0, "still at {speed_end:.2} ft/s");
    assert!(
        tilt < 35f64.to_radians(),
        "tilt {:.0} deg",
        tilt.to_degrees()
    );
    // The take-over steps nothing: per control step the output moves by the blend's
    // share of the gap, far less than the gap itself.
    let k0 = (deadline / dt).ceil() as usize;
    let step_max = run.u[k0..k0 + 10]
        .windows(2)
        .map(|w| (w[1] - w[0]).amax())
        .fold(0.0, f64::max);
    assert!(step_max < 0.01, "take-over steps u by {step_max}");

    // The old link: the last command held for as long. It does not come to a hover near
    // the hold point (it flies on, or falls).
    let mut v = v0.clone();
    let old = fly(&mut v, None, 40.0, dt, ticks, |_, _| (u_last, 0.0));
    let xo = old
        .x
        .iter()
        .rposition(all_finite)
        .map(|i| old.x[i])
        .unwrap();
    let po = Vec3::new(xo[ix::X], xo[ix::Y], xo[ix::Z]);
    let old_lowest = old.x.iter().map(|x| x[ix::Z]).fold(f64::MIN, f64::max);
    eprintln!(
        "old link: end {:.0} ft from the hold point, lowest {:.0} ft altitude",
        (po - hold).norm(),
        -old_lowest
    );
    assert!(
        (po - hold).norm() > 50.0 || old_lowest - z0 > 10.0,
        "the old link would pass this test"
    );
}

#[test]
fn fresh_commands_are_taken_back_without_a_step() {
    let cfg = config_at_speed();
    let parts = FlightParts::new(&cfg).expect("parts");
    let dt = cfg.dt_s;
    let ticks = parts.control_ticks;
    let (v0, u_last) = at_speed(&cfg, 48.0);
    let mut fs = parts.link_failsafe().expect("failsafe");
    let mut v = v0.clone();
    // Cut for 25 s (the hold settles), then the commands come back from a fresh
    // controller holding a hover 8 ft north of and 3 ft above the hold point: its command
    // differs from the hold law's, which an instant switch would step.
    let _ = fly(&mut v, Some(&mut fs), 25.0, dt, ticks, |k, _| {
        (u_last, k as f64 * dt)
    });
    let hold = fs.hold_point();
    let mut target = parts.hover_trim();
    target[ix::X] = hold.x + 8.0;
    target[ix::Y] = hold.y;
    target[ix::Z] = hold.z - 3.0;
    target[ix::PSI] = v.state()[ix::PSI];
    let (_, mut ctrl) = parts.catalog.build("gain-scheduled").expect("controller");
    let t0 = 25.0;
    let mut k_fs = (t0 / dt).round() as usize;
    let x = v.measured_state();
    let first = ctrl.compute(&x, &target).u;
    // One more step of the hold (commands still lost): what the link gives now.
    let u_fs_now = fs.step(k_fs as f64 * dt, &x, &u_last, 1e9, 0.0).0;
    k_fs += 1;
    let jump = (first - u_fs_now).amax();
    let mut prev = u_fs_now;
    let mut max_step = 0.0_f64;
    let mut lowest = f64::MIN;
    let n = (10.0 / dt) as usize;
    for i in 0..n {
        let x = v.measured_state();
        let u_cmd = ctrl.compute(&x, &target).u;
        let (u, _) = fs.step(k_fs as f64 * dt, &x, &u_cmd, 0.0, 0.0);
        k_fs += 1;
        if i < (2.0 / dt) as usize {
            max_step = max_step.max((u - prev).amax());
        }
        prev = u;
        for _ in 0..ticks {
            v.step(&u, dt / f64::from(ticks));
        }
        lowest = lowest.max(v.state()[ix::Z]);
    }
    assert_eq!(
        fs.phase(),
        FailsafePhase::Passing,
        "handed back within 10 s"
    );
    eprintln!("hand-back: an instant switch steps u by {jump:.4}, the blend by at most {max_step:.4} per step");
    assert!(jump > 0.02, "the test needs commands that differ: {jump}");
    assert!(
        max_step < 0.25 * jump,
        "hand-back steps u by {max_step} (instant switch: {jump})"
    );
    assert!(lowest < 0.0, "below ground");
    let xe = v.state();
    let pe = Vec3::new(xe[ix::X], xe[ix::Y], xe[ix::Z]);
    let te = Vec3::new(target[ix::X], target[ix::Y], target[ix::Z]);
    assert!(
        (pe - te).norm() < 5.0,
        "the fresh commands fly: {:.1} ft off",
        (pe - te).norm()
    );
}

#[test]
fn the_vehicle_host_passes_commands_bit_for_bit_holds_when_they_stop_and_hands_back() {
    let text = include_str!("../../tests/data/hover-short-amtc.simconfig.json");
    let mut cfg: SimConfig = serde_json::from_str(text).expect("fixture parses");
    cfg.controller = "gain-scheduled".into();
    let mut h = ComponentHost::new(&cfg, "vehicle").expect("host");
    let u0: Vec<f64> = h.input("u").unwrap().to_vec();
    let sp = cfg.start_state.to_vec();
    let mode = [0.0, f64::NAN];
    let dt = h.control_period_s();
    // Supervised, fresh: the plant gets the command unchanged.
    for _ in 0..5 {
        h.set_input("u", &u0).unwrap();
        h.vehicle_command_age(0.0, 0.0).unwrap();
        h.vehicle_step(&sp, -1.0, &mode, f64::NAN).unwrap();
        assert_eq!(h.input("u").unwrap(), u0.as_slice());
    }
    assert_eq!(h.failsafe_phase(), Some(FailsafePhase::Passing));
    // Commands stop.
    let deadline = h.link_failsafe().unwrap().params().command_deadline_s;
    let mut age = 0.0;
    let mut took_over_at = None;
    for k in 0..200 {
        age += dt;
        h.vehicle_command_age(age, 0.0).unwrap();
        h.vehicle_step(&sp, -1.0, &mode, f64::NAN).unwrap();
        if took_over_at.is_none() && h.failsafe_phase() == Some(FailsafePhase::Holding) {
            took_over_at = Some(k);
        }
    }
    let k = took_over_at.expect("the failsafe took over");
    assert!((k as f64 + 1.0) * dt > deadline - 1e-9 && (k as f64) * dt <= deadline + dt);
    let ev = h.drain_events();
    assert!(
        ev.iter()
            .any(|e| e.3.starts_with("link failsafe: no command for")),
        "{ev:?}"
    );
    // Commands again: hand-back, then passing.
    for _ in 0..100 {
        h.set_input("u", &u0).unwrap();
        h.vehicle_command_age(0.0, 0.0).unwrap();
        h.vehicle_step(&sp, -1.0, &mode, f64::NAN).unwrap();
    }
    assert_eq!(h.failsafe_phase(), Some(FailsafePhase::Passing));
    let ev = h.drain_events();
    assert!(ev.iter().any(|e| e.3.contains("handed back")), "{ev:?}");
    assert!(h.vehicle_command_age(0.0, 0.0).is_ok());
    let mut other = ComponentHost::new(&cfg, "controller").expect("host");
    assert!(other.vehicle_command_age(0.0, 0.0).is_err());
}
