//! Benchmark of the finite-horizon LQ sweep (SPEC §7 steps 3–5) at nx = 13, nu = 5: the
//! library's sweep (`LqSweep::solve`) against the previous sweep (`bench/src/old_lq.rs`,
//! the code before issue 14) on the same problems, in interleaved batches.
//!
//! Reads one or more problems as JSON (argv[1..]: `phi` 13×13, `gamma` 13×5, `df` 13,
//! `q` 13×13, `r` 5×5, `dx_d` (N+1)×13, `n`) and prints, per problem, `{"n", "reps",
//! "ns_per_solve", "previous_ns_per_solve", "speedup_vs_previous", "u_f",
//! "previous_max_relative_difference"}` (medians over batches), plus the `kernel` clone
//! that ran, as `{"kernel": …, "problems": [...]}`, so `bench/run.py` can check the answer
//! against its numpy twin and form the ratios.

#[path = "../old_lq.rs"]
mod old_lq;

use std::time::Instant;

use amtc_core::learning::lq::LqSweep13x5;
use nalgebra::{SMatrix, SVector};

fn mat<const R: usize, const C: usize>(v: &serde_json::Value) -> SMatrix<f64, R, C> {
    SMatrix::<f64, R, C>::from_fn(|i, j| v[i][j].as_f64().expect("number"))
}

const BATCHES: usize = 21;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn one(path: &str) -> serde_json::Value {
    let p: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).expect("read")).expect("json");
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
    let mut old = old_lq::OldLqSweep::<13, 5>::new(n.max(1));
    let mut u_f = sweep
        .solve(&phi, &gamma, &df, &q, &r, &dx_d, n)
        .expect("solve");
    let mut u_old = old
        .solve(&phi, &gamma, &df, &q, &r, &dx_d, n)
        .expect("old solve");
    let diff = (u_f - u_old).amax() / u_old.amax().max(1e-300);
    // ≈ 10 ms per batch for the new sweep whatever N
    let reps = (400_000 / (n * 1000).max(1)).clamp(4, 1000);
    let (mut t_new, mut t_old) = (Vec::new(), Vec::new());
    for _ in 0..BATCHES {
        let t0 = Instant::now();
        for _ in 0..reps {
            u_f = sweep
                .solve(
                    std::hint::black_box(&phi),
                    &gamma,
                    std::hint::black_box(&df),
                    &q,
                    &r,
                    &dx_d,
                    n,
                )
                .expect("solve");
        }
        t_new.push(t0.elapsed().as_nanos() as f64 / reps as f64);
        let t0 = Instant::now();
        for _ in 0..reps {
            u_old = old
                .solve(
                    std::hint::black_box(&phi),
                    &gamma,
                    std::hint::black_box(&df),
                    &q,
                    &r,
                    &dx_d,
                    n,
                )
                .expect("old solve");
        }
        t_old.push(t0.elapsed().as_nanos() as f64 / reps as f64);
    }
    std::hint::black_box(u_old);
    let ratios: Vec<f64> = t_old.iter().zip(&t_new).map(|(o, nw)| o / nw).collect();
    let (ns, ns_old) = (median(t_new.clone()), median(t_old.clone()));
    let best = |v: &[f64]| v.iter().copied().fold(f64::INFINITY, f64::min);
    serde_json::json!({
        "n": n,
        "reps": reps * BATCHES,
        "ns_per_solve": ns,
        "previous_ns_per_solve": ns_old,
        "speedup_vs_previous": median(ratios),
        "best_ns_per_solve": best(&t_new),
        "previous_best_ns_per_solve": best(&t_old),
        "u_f": u_f.as_slice(),
        "previous_max_relative_difference": diff,
    })
}

fn main() {
    let paths: Vec<String> = std::env::args().skip(1).collect();
    assert!(!paths.is_empty(), "usage: lq PROBLEM.json...");
    let problems: Vec<serde_json::Value> = paths.iter().map(|p| one(p)).collect();
    let out = serde_json::json!({"kernel": LqSweep13x5::kernel(), "problems": problems});
    println!("{out}");
}
