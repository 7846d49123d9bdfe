//! State-only snapshots of the planner, the trajectory generator and the adaptation
//! mechanism, and the state files a restarted process resumes from (issue 9 item 6,
//! issue 12 item 3).

use super::persist::*;
use super::tests::config;
use super::*;
use crate::adaptation::AdaptationState;
use crate::flight::host::ComponentHost;

/// An edit of a state file's JSON.
type Edit = dyn Fn(&mut serde_json::Value);

fn same_bits(a: &[f64], b: &[f64]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
}

/// Numbers in a JSON value.
fn numbers(v: &serde_json::Value) -> usize {
    match v {
        serde_json::Value::Number(_) => 1,
        serde_json::Value::Array(a) => a.iter().map(numbers).sum(),
        serde_json::Value::Object(o) => o.values().map(numbers).sum(),
        _ => 0,
    }
}

fn tmp_dir(tag: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("amtc-persist-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

fn adaptation_state(sim: &Simulation) -> AdaptationState {
    sim.adaptation().expect("adaptation box").save_state()
}

#[test]
fn the_adaptation_snapshot_holds_the_adapted_models_not_the_design() {
    let cfg = config();
    let mut sim = Simulation::new(&cfg).expect("flight builds");
    sim.run();
    let a = sim.adaptation().expect("adaptation box");
    assert!(a.counts().acm_updates > 20, "{:?}", a.counts());
    let s = a.save_state();
    let json = serde_json::to_value(&s).expect("serialises");
    // What the state must hold: per transition the ACM's and the APM's θ and P.
    let mut learned = 0;
    for slot in &s.slots {
        for r in [&slot.acm.rls, &slot.apm.rls.rls] {
            learned += r.theta.len() + r.p.len();
        }
    }
    let small = numbers(&json) - learned;
    eprintln!(
        "adaptation state: {} numbers, {learned} of them θ and P; ACM design {} numbers vs its state {}",
        numbers(&json),
        numbers(&serde_json::to_value(cfg.transitions[0].acm.as_ref().unwrap()).unwrap()),
        numbers(&serde_json::to_value(&s.slots[0].acm).unwrap())
    );
    // The rest: x(k−1), the integrator, residuals, counters, switches — a few dozen values.
    assert!(small <= 120, "{small} numbers beside θ and P");
    // The design it leaves out is larger than that: one mode's LQR gain alone (5 × 13), and
    // the ACM's premises (centres and widths) and the APM's normalisation.
    let k_len: usize = cfg.modes[0].k.iter().map(Vec::len).sum();
    assert!(k_len >= 65 && k_len > small / 2, "{k_len}");
    let acm_design = serde_json::to_value(cfg.transitions[0].acm.as_ref().unwrap()).unwrap();
    let acm_state = serde_json::to_value(&s.slots[0].acm).unwrap();
    let acm_theta_p = s.slots[0].acm.rls.theta.len() + s.slots[0].acm.rls.p.len();
    assert!(numbers(&acm_state) <= acm_theta_p + 8);
    assert!(
        numbers(&acm_design) > numbers(&acm_state) + 40,
        "the ACM's design carries premises the state does not: {} vs {}",
        numbers(&acm_design),
        numbers(&acm_state)
    );
    // The adapted consequents are the box's.
    let acm = a.acm(0, 1).expect("hover~fwd20");
    assert_eq!(s.slots[0].label, "hover~fwd20");
    assert!(same_bits(&s.slots[0].acm.rls.theta, acm.consequents()));
}

#[test]
fn an_adaptation_state_restores_across_a_reconfiguration_and_a_misfit_is_refused() {
    let cfg = config();
    let mut sim = Simulation::new(&cfg).expect("flight builds");
    sim.run();
    let adapted = adaptation_state(&sim);
    // Another configuration of the same flight: other weights, other guards and residual.
    let mut other = cfg.clone();
    for m in &mut other.modes {
        if let Some(q) = &mut m.q {
            q[0] *= 4.0;
        }
    }
    other.adaptation.max_prediction_error = Some(0.25);
    let fresh = Simulation::new(&other).expect("other flight builds");
    let mut box2 = fresh.adaptation().expect("adaptation").clone();
    let before = box2.save_state();
    assert!(
        !same_bits(
            &before.slots[0].acm.rls.theta,
            &adapted.slots[0].acm.rls.theta
        ),
        "the flight adapted its ACM (else this test shows nothing)"
    );
    box2.load_state(&adapted)
        .expect("the state fits the other configuration");
    let after = box2.save_state();
    assert_eq!(after, adapted, "the adapted models and counters are back");
    let acm = box2.acm(0, 1).expect("hover~fwd20");
    assert!(same_bits(
        acm.consequents(),
        &adapted.slots[0].acm.rls.theta
    ));

    // A state that does not fit (a net of another size, another transition) is refused
    // naming the field, and changes nothing.
    let mut bad = adapted.clone();
    bad.slots[0].apm.rls.rls.p.pop();
    let e = box2.load_state(&bad).unwrap_err().to_string();
    assert!(e.contains("adaptation.slots[0].apm"), "{e}");
    let mut bad = adapted.clone();
    bad.slots[0].label = "fwd20~fwd50".into();
    let e = box2.load_state(&bad).unwrap_err().to_string();
    assert!(e.contains("label") && e.contains("hover~fwd20"), "{e}");
    let mut bad = adapted.clone();
    bad.slots[1].acm.rls.theta[0] = f64::NAN;
    assert!(box2.load_state(&bad).is_err());
    assert_eq!(box2.save_state(), adapted, "unchanged after the refusals");
}

#[test]
fn planner_and_generator_snapshots_hold_state_and_restore_across_a_reconfiguration() {
    let cfg = config();
    let mut sim = Simulation::new(&cfg).expect("flight builds");
    sim.advance_to(25.0); // on the goto (task 1) after the 20 s hover
    let hl = sim.graph().component::<HighLevel>("high_level").unwrap();
    let ml = sim.graph().component::<MidLevel>("mid_level").unwrap();
    let hs = hl.save_state();
    let ms = ml.save_state();
    assert_eq!(hs.planner.current.as_ref().map(|q| q.task.id), Some(1));
    assert_eq!(ms.generator.task_id(), Some(1));
    assert!(
        ms.generator.profile_len() > 10,
        "the goto's profile is state"
    );
    // The planner's state is the queue and progress only: no geofence in it.
    let json = serde_json::to_string(&hs).unwrap();
    assert!(
        !json.contains("radius_ft") && !json.contains("policy"),
        "{json}"
    );

    // Restored into a flight of another configuration (wider fence, tighter tolerances):
    // the progress is back, the other configuration stays.
    let mut other = cfg.clone();
    other.mission_json = other
        .mission_json
        .replace("\"radius_ft\":1000.0", "\"radius_ft\":1500.0");
    let mut sim2 = Simulation::new(&other).expect("other flight");
    let g = sim2.graph_mut();
    let hl2 = g.component_mut::<HighLevel>("high_level").unwrap();
    assert_eq!(
        hl2.planner().queue_len(),
        4,
        "a fresh planner starts at task 0"
    );
    hl2.load_state(&hs).expect("fits");
    assert_eq!(hl2.planner().current().map(|t| t.id), Some(1));
    assert_eq!(hl2.planner().queue_len(), hl.planner().queue_len());
    assert_eq!(hl2.planner().geofence().radius_ft, 1500.0);
    assert_eq!(hl2.save_state(), hs);
    let ml2 = g.component_mut::<MidLevel>("mid_level").unwrap();
    ml2.load_state(&ms);
    // The generator gives the same set points from the restored profile.
    let (mut a, mut b) = ([State::zeros(); 5], [State::zeros(); 5]);
    ml.generator().preview(25.0, 0.02, &mut a);
    ml2.generator().preview(25.0, 0.02, &mut b);
    for (x, y) in a.iter().zip(&b) {
        assert!(same_bits(x.as_slice(), y.as_slice()));
    }

    // A planner state whose tasks lie outside this flight's fence is refused (another
    // mission's), and changes nothing.
    let mut narrow = cfg.clone();
    narrow.mission_json = narrow
        .mission_json
        .replace("\"radius_ft\":1000.0", "\"radius_ft\":80.0");
    narrow.mission_json = narrow
        .mission_json
        .replace("[100.0,0.0,-50.0]", "[50.0,0.0,-50.0]");
    narrow.mission_json = narrow
        .mission_json
        .replace("[150.0,0.0,-50.0]", "[-50.0,0.0,-50.0]");
    let mut sim3 = Simulation::new(&narrow).unwrap_or_else(|e| panic!("narrow flight: {e}"));
    let hl3 = sim3
        .graph_mut()
        .component_mut::<HighLevel>("high_level")
        .unwrap();
    let before = hl3.save_state();
    let e = hl3.load_state(&hs).unwrap_err().to_string();
    assert!(e.contains("planner.tasks") && e.contains("geofence"), "{e}");
    assert_eq!(hl3.save_state(), before);
}

#[test]
fn a_whole_flight_snapshot_mid_transition_restores_bit_for_bit() {
    let cfg = config();
    let mut reference = Simulation::new(&cfg).expect("flight builds");
    reference.run();
    let mut sim = Simulation::new(&cfg).expect("flight builds");
    // Find a time inside an adapted transition.
    let t_in = reference
        .log()
        .chunks(LOG_WIDTH)
        .find(|r| r[col::MODE] >= cfg.modes.len() as f64)
        .map(|r| r[0] + 0.5)
        .expect("the flight blends");
    sim.advance_to(t_in);
    let snap = sim.snapshot();
    sim.run();
    assert!(same_bits(sim.log(), reference.log()));
    sim.restore(&snap).expect("restores");
    sim.run();
    assert!(
        same_bits(sim.log(), reference.log()),
        "the flight from a mid-transition snapshot repeats bit for bit"
    );
}

#[test]
fn a_state_file_round_trips_and_every_misfit_is_a_typed_error_naming_the_file() {
    let cfg = config();
    let dir = tmp_dir("file");
    let path = dir.join(state_file_name("high_level"));
    let p = path.to_str().unwrap();
    let mut sim = Simulation::new(&cfg).expect("flight");
    sim.advance_to(25.0);
    let hs = sim
        .graph()
        .component::<HighLevel>("high_level")
        .unwrap()
        .save_state();
    // A host of the same flight, given the simulation's state, writes it; another resumes.
    let mut h = ComponentHost::new(&cfg, "high_level").expect("host");
    assert!(h.persists_state());
    let e = h.resume_from(p, 0.0).unwrap_err().to_string();
    assert!(e.contains(p) && e.contains("unreadable"), "{e}");
    write_state_file(
        &path,
        &cfg.name,
        "high_level",
        25.0,
        &ComponentState::HighLevel(hs.clone()),
    )
    .expect("written");
    assert!(!dir.join("high_level.state.json.tmp").exists(), "renamed");
    let msg = h.resume_from(p, 10.0).expect("resumes");
    assert!(msg.contains("task 1 in progress"), "{msg}");
    let Some(ComponentState::HighLevel(back)) = h.component_state() else {
        panic!("high level state");
    };
    let mut want = hs.clone();
    want.shift_times(-10.0);
    assert_eq!(back, want, "times moved to the host's clock");
    h.save_state(p, 10.0).expect("saved");
    let text = std::fs::read_to_string(&path).unwrap();
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(v["format"], STATE_FORMAT);
    assert_eq!(v["version"], STATE_VERSION);
    assert_eq!(v["component"], "high_level");
    let again: HighLevelState = serde_json::from_value(v["state"].clone()).unwrap();
    assert_eq!(again, hs, "global times on disk");

    let edit = |f: &dyn Fn(&mut serde_json::Value)| {
        let mut w = v.clone();
        f(&mut w);
        std::fs::write(&path, serde_json::to_string(&w).unwrap()).unwrap();
    };
    let before = h.component_state();
    let cases: [(&Edit, &str); 6] = [
        (&|w| w["version"] = 2.into(), "version = 2"),
        (&|w| w["format"] = "x".into(), "format"),
        (&|w| w["flight"] = "other".into(), "flight = other"),
        (
            &|w| w["component"] = "adaptation".into(),
            "component = adaptation",
        ),
        (&|w| w["state"]["next_id"] = "x".into(), "state = malformed"),
        (
            &|w| w["state"]["planner"]["next_id"] = 0.into(),
            "does not fit",
        ),
    ];
    for (f, want) in cases {
        edit(f);
        let e = h.resume_from(p, 0.0).unwrap_err().to_string();
        assert!(e.starts_with(p) && e.contains(want), "{want}: {e}");
        assert_eq!(h.component_state(), before, "unchanged after {want}");
    }
    std::fs::write(&path, "{\"format\": ").unwrap();
    let e = h.resume_from(p, 0.0).unwrap_err().to_string();
    assert!(e.contains("not a state file"), "{e}");
    // Components without state keep no file.
    let mut c = ComponentHost::new(&cfg, "controller").expect("host");
    assert!(!c.persists_state());
    assert!(c.save_state(p, 0.0).is_err());
    std::fs::remove_dir_all(&dir).ok();
}

/// Step a planner host `n` times; the ids of the tasks it sent.
fn drive_planner(h: &mut ComponentHost, n: usize) -> Vec<f64> {
    let mut ids = Vec::new();
    for _ in 0..n {
        let _ = h.step();
        let task = h.output("task").unwrap();
        if task[0] >= 1.0 {
            ids.push(task[1]);
        }
    }
    ids
}

#[test]
fn a_restarted_planner_resumes_the_current_task_instead_of_task_zero() {
    let cfg = config();
    let dir = tmp_dir("planner");
    let path = dir.join(state_file_name("high_level"));
    let p = path.to_str().unwrap();
    let mut sim = Simulation::new(&cfg).expect("flight");
    sim.advance_to(25.0);
    let hs = sim
        .graph()
        .component::<HighLevel>("high_level")
        .unwrap()
        .save_state();
    let row = sim.log().chunks(LOG_WIDTH).last().unwrap();
    let x = State::from_column_slice(&row[col::X..col::X + NX]);
    write_state_file(
        &path,
        &cfg.name,
        "high_level",
        25.0,
        &ComponentState::HighLevel(hs),
    )
    .expect("written");
    // The restarted process without its state file sends task 0 again (the fault of issue
    // 12); with it, it sends nothing until the current task (1) is answered.
    let mut fresh = ComponentHost::new(&cfg, "high_level").expect("host");
    fresh.set_input("state", x.as_slice()).unwrap();
    let _ = fresh.step();
    let t = fresh.output("task").unwrap().to_vec();
    assert!(
        t[0] >= 1.0 && t[1] == 0.0,
        "a fresh planner starts at task 0: {t:?}"
    );
    let mut resumed = ComponentHost::new(&cfg, "high_level").expect("host");
    resumed.resume_from(p, 25.0).expect("resumes");
    resumed.set_input("state", x.as_slice()).unwrap();
    let ids = drive_planner(&mut resumed, 10);
    assert!(
        ids.is_empty(),
        "no task re-sent while task 1 flies: {ids:?}"
    );
    // Task 1 answered (success): the next task is 2.
    let mut status = vec![0.0; StatusMsg::SIZE];
    StatusMsg::encode(&TaskStatus::Success { task_id: 1 }, 77, &mut status);
    resumed.set_input("task_status", &status).unwrap();
    let _ = resumed.step();
    let t = resumed.output("task").unwrap();
    assert!(
        t[0] >= 1.0 && t[1] == 2.0,
        "the queue goes on at task 2: {t:?}"
    );
    std::fs::remove_dir_all(&dir).ok();
}
