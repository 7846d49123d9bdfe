//! Benchmark of one full adaptive control step (SPEC §7 steps 1–7): APM linearization,
//! the finite-horizon LQ sweep at the configured N, the optimal blending gain and the
//! ACM's RLS update — `ControlAdaptation::step` — plus the plant adaptation step before
//! it (`plant_step`, the APM's RLS), as the adaptation box runs them each control period.
//!
//! Reads a flight `SimConfig` (argv[1], the `amtc` controller's, with the design's ACMs
//! and APMs), takes the first transition (hover~fwd20 in `paper`), and drives it on a
//! realistic state: the midpoint of the two mode trims with a small seeded wobble, a
//! preview accelerating along the path, the two local controllers' outputs. Prints
//! `{"horizon", "calls", "control_step_us": {"p50", "p99", "mean"}, "plant_step_us":
//! {...}, "updates", "frozen"}` (times per call, µs; `updates` should be ≈ `calls`).

use std::time::Instant;

use amtc_core::adaptation::{AdaptConfig, ControlAdaptation};
use amtc_core::control::LocalController;
use amtc_core::flight::SimConfig;
use amtc_core::plant::vehicle::VehicleParams;
use amtc_core::plant::Helicopter;
use amtc_core::state::{Input, MatA, State, NU, NX};
use nalgebra::SMatrix;

fn local(m: &amtc_core::flight::ModeDesign) -> LocalController {
    let k = SMatrix::<f64, NU, NX>::from_fn(|r, c| m.k[r][c]);
    LocalController::new(
        m.name.clone(),
        k,
        State::from_column_slice(&m.x_trim),
        Input::from_column_slice(&m.u_trim),
    )
    .expect("local controller")
}

fn weights(m: &amtc_core::flight::ModeDesign) -> (MatA, SMatrix<f64, NU, NU>) {
    let q = m.q.as_ref().expect("q");
    let r = m.r.as_ref().expect("r");
    (
        MatA::from_diagonal(&State::from_column_slice(q)),
        SMatrix::<f64, NU, NU>::from_diagonal(&Input::from_column_slice(r)),
    )
}

fn stats(mut v: Vec<f64>) -> serde_json::Value {
    v.sort_by(f64::total_cmp);
    let pct = |p: f64| v[((v.len() - 1) as f64 * p).round() as usize];
    serde_json::json!({"p50": pct(0.5), "p99": pct(0.99), "mean": v.iter().sum::<f64>() / v.len() as f64})
}

fn main() {
    let path = std::env::args()
        .nth(1)
        .expect("usage: adapt SIMCONFIG.json");
    let cfg: SimConfig = serde_json::from_str(&std::fs::read_to_string(path).expect("read"))
        .expect("SimConfig json");
    let t = cfg.transitions.first().expect("a transition");
    let mut acm = t.acm.clone().expect("transition has an ACM");
    let apm = t.apm.clone().expect("transition has an APM");
    let mut apm_train = apm.clone();
    let find = |n: &str| cfg.modes.iter().find(|m| m.name == n).expect("mode");
    let (mi, mj) = (find(&t.modes[0]), find(&t.modes[1]));
    let (li, lj) = (local(mi), local(mj));
    let (qi, ri) = weights(mi);
    let (qj, rj) = weights(mj);
    let params =
        VehicleParams::from_toml_str(&cfg.vehicle_toml, &cfg.vehicle_source).expect("vehicle");
    let lim = *Helicopter::new(params).limits();
    let mut ac = AdaptConfig::blended(&qi, &ri, &qj, &rj, lim.max - lim.min);
    ac.horizon = cfg.adaptation.horizon;
    let n = ac.horizon;
    let mut ca = ControlAdaptation::new(ac).expect("adaptation");
    let xi = State::from_column_slice(&mi.x_trim);
    let xj = State::from_column_slice(&mj.x_trim);
    let ui = Input::from_column_slice(&mi.u_trim);
    let uj = Input::from_column_slice(&mj.u_trim);
    let x_mid = (xi + xj) * 0.5;
    let u_mid = (ui + uj) * 0.5;
    let dt = cfg.dt_s;
    let calls = 20_000usize;
    let (mut t_ctrl, mut t_plant) = (Vec::with_capacity(calls), Vec::with_capacity(calls));
    let mut preview = vec![State::zeros(); n + 1];
    let mut x_prev = x_mid;
    let mut updates = 0u64;
    let mut frozen = 0u64;
    for k in 0..calls {
        let s = (k as f64 * 0.37).sin();
        let mut x = x_mid;
        x[6] += 1.5 * s; // forward speed wobble, ft/s
        x[4] += 0.01 * s;
        x[0] = x[6] * k as f64 * dt;
        for (i, p) in preview.iter_mut().enumerate() {
            *p = x_mid;
            p[6] = x_mid[6] + 0.09 * i as f64; // accelerating 4.5 ft/s² along the path
            p[0] = x[0] + p[6] * i as f64 * dt;
        }
        let u_prev = u_mid + Input::from_element(0.002 * s);
        let (mut u_i, mut u_j) = (Input::zeros(), Input::zeros());
        let _ = li.compute(&x, &preview[0], &mut u_i);
        let _ = lj.compute(&x, &preview[0], &mut u_j);
        let t0 = Instant::now();
        // Timed on a copy: these synthetic samples are not the plant's, and training the
        // flown APM on them would drive it out of its bounds (and freeze every step).
        let _ = ca.plant_step(&mut apm_train, &x_prev, &u_prev, &x);
        let t_p = Instant::now();
        let t1 = Instant::now();
        let st = ca.step(
            std::hint::black_box(&x),
            &u_prev,
            &preview,
            &u_i,
            &u_j,
            &mut acm,
            &apm,
        );
        let t2 = Instant::now();
        if matches!(st, amtc_core::adaptation::AdaptStatus::Updated(_)) {
            updates += 1;
        }
        if ca.frozen().is_some() {
            frozen += 1;
            ca.unfreeze(); // keep timing the full step
        }
        t_plant.push((t_p - t0).as_nanos() as f64 / 1e3);
        t_ctrl.push((t2 - t1).as_nanos() as f64 / 1e3);
        x_prev = x;
    }
    let out = serde_json::json!({
        "horizon": n,
        "calls": calls,
        "control_step_us": stats(t_ctrl),
        "plant_step_us": stats(t_plant),
        "updates": updates,
        "frozen": frozen,
    });
    println!("{out}");
}
