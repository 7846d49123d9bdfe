//! Benchmark of the finite-horizon LQ sweep (SPEC §7 steps 3–5) at nx = 13, nu = 5.
//!
//! Reads one problem as JSON (argv[1]: `phi` 13×13, `gamma` 13×5, `df` 13, `q` 13×13,
//! `r` 5×5, `dx_d` (N+1)×13, `n`), times `LqSweep::solve` over many repetitions and
//! prints `{"n", "reps", "ns_per_solve" (median of batches), "u_f"}` so `bench/run.py`
//! can check the answer against its numpy implementation and form the ratio.

use std::time::Instant;

use amtc_core::learning::lq::LqSweep13x5;
use nalgebra::{SMatrix, SVector};

fn mat<const R: usize, const C: usize>(v: &serde_json::Value) -> SMatrix<f64, R, C> {
    SMatrix::<f64, R, C>::from_fn(|i, j| v[i][j].as_f64().expect("number"))
}

fn main() {
    let path = std::env::args().nth(1).expect("usage: lq PROBLEM.json");
    let p: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(path).expect("read")).expect("json");
    let phi = mat::<13, 13>(&p["phi"]);
    let gamma = mat::<13, 5>(&p["gamma"]);
    let q = mat::<13, 13>(&p["q"]);
    let r = mat::<5, 5>(&p["r"]);
    let df = SVector::<f64, 13>::from_fn(|i, _| p["df"][i].as_f64().expect("number"));
    let n = p["n"].as_u64().expect("n") as usize;
    let dx_d: Vec<SVector<f64, 13>> = (0..=n)
        .map(|k| SVector::<f64, 13>::from_fn(|i, _| p["dx_d"][k][i].as_f64().expect("number")))
        .collect();
    let mut sweep = LqSweep13x5::new(n.max(1));
    let mut u_f = sweep.solve(&phi, &gamma, &df, &q, &r, &dx_d, n).expect("solve");
    let reps = 2000;
    let mut batches = Vec::with_capacity(9);
    for _ in 0..9 {
        let t0 = Instant::now();
        for _ in 0..reps {
            u_f = sweep
                .solve(std::hint::black_box(&phi), &gamma, std::hint::black_box(&df), &q, &r, &dx_d, n)
                .expect("solve");
        }
        batches.push(t0.elapsed().as_nanos() as f64 / reps as f64);
    }
    batches.sort_by(f64::total_cmp);
    let out = serde_json::json!({
        "n": n,
        "reps": reps * 9,
        "ns_per_solve": batches[batches.len() / 2],
        "u_f": u_f.as_slice(),
    });
    println!("{out}");
}
