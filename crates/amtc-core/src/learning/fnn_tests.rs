//! Tests of fnn.rs: analytic Jacobian vs central differences, y = Θᵀφ, the one-rule net
//! equals an affine least-squares fit, fit error falls with rules, RLS training reaches the
//! batch fit, absurd inputs stay finite, serde round trip and validation.

use super::*;
use nalgebra::{DVector, SMatrix};

fn uni(r: &mut ChaCha8Rng, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * r.random::<f64>()
}

fn random_net(seed: u64, n_in: usize, n_out: usize, n_rules: usize) -> Fnn {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    let c = DMatrix::from_fn(n_rules, n_in, |_, _| uni(&mut r, -1.0, 1.0));
    let w = DMatrix::from_fn(n_rules, n_in, |_, _| uni(&mut r, 0.4, 1.5));
    let mut f = Fnn::new(c, w, n_out).unwrap();
    let th = DMatrix::from_fn(f.n_regressors(), n_out, |_, _| uni(&mut r, -1.0, 1.0));
    f.set_consequents(&th).unwrap();
    f
}

#[test]
fn jacobian_matches_central_differences() {
    for (seed, n_in, n_out, nr) in [
        (1, 1, 1, 1),
        (2, 1, 1, 3),
        (3, 3, 2, 4),
        (4, 6, 3, 10),
        (5, 18, 13, 8),
    ] {
        let f = random_net(seed, n_in, n_out, nr);
        let mut r = ChaCha8Rng::seed_from_u64(seed + 100);
        let mut jac = DMatrix::zeros(n_out, n_in);
        let mut fd = DMatrix::zeros(n_out, n_in);
        let (mut yp, mut ym) = (vec![0.0; n_out], vec![0.0; n_out]);
        for _ in 0..20 {
            let x: Vec<f64> = (0..n_in).map(|_| uni(&mut r, -1.5, 1.5)).collect();
            assert_eq!(f.jacobian(&x, &mut jac), FnnStatus::Ok);
            for j in 0..n_in {
                let h = 1e-5;
                let mut xp = x.clone();
                let mut xm = x.clone();
                xp[j] += h;
                xm[j] -= h;
                let _ = f.eval(&xp, &mut yp);
                let _ = f.eval(&xm, &mut ym);
                for k in 0..n_out {
                    fd[(k, j)] = (yp[k] - ym[k]) / (2.0 * h);
                }
            }
            let e = (&jac - &fd).norm() / jac.norm().max(1e-12);
            assert!(
                e < 1e-6,
                "net {seed} ({n_in}->{n_out}, {nr} rules): rel {e:e}"
            );
        }
    }
    // fixed-size output (the APM's 13 × (13+5) Jacobian)
    let f = random_net(9, 18, 13, 5);
    let x = vec![0.3; 18];
    let mut js = SMatrix::<f64, 13, 18>::zeros();
    let mut jd = DMatrix::zeros(13, 18);
    assert_eq!(f.jacobian(&x, &mut js), FnnStatus::Ok);
    let _ = f.jacobian(&x, &mut jd);
    assert!(js.iter().zip(jd.iter()).all(|(a, b)| a == b));
    assert_eq!(
        f.jacobian(&x, &mut SMatrix::<f64, 13, 17>::zeros()),
        FnnStatus::DimensionMismatch
    );
}

#[test]
fn output_is_linear_in_the_consequents() {
    let f = random_net(11, 4, 3, 6);
    let mut r = ChaCha8Rng::seed_from_u64(12);
    let mut y = vec![0.0; 3];
    let mut phi = vec![0.0; f.n_regressors()];
    let mut w = vec![0.0; 6];
    for _ in 0..50 {
        let x: Vec<f64> = (0..4).map(|_| uni(&mut r, -2.0, 2.0)).collect();
        let _ = f.eval(&x, &mut y);
        let _ = f.regressor(&x, &mut phi);
        let _ = f.firing(&x, &mut w);
        assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        let y2 = f.consequents().transpose() * DVector::from_column_slice(&phi);
        for k in 0..3 {
            assert!((y[k] - y2[k]).abs() < 1e-12);
        }
        // direct definition, product of Gaussians
        let wr: Vec<f64> = (0..6)
            .map(|rr| {
                (0..4)
                    .map(|j| {
                        (-(x[j] - f.centres()[(rr, j)]).powi(2)
                            / (2.0 * f.widths()[(rr, j)].powi(2)))
                        .exp()
                    })
                    .product()
            })
            .collect();
        let s: f64 = wr.iter().sum();
        for rr in 0..6 {
            assert!((w[rr] - wr[rr] / s).abs() < 1e-12);
        }
    }
}

fn target(x: &[f64]) -> [f64; 2] {
    [(2.0 * x[0]).sin() + 0.5 * (3.0 * x[1]).cos(), x[0] * x[1]]
}

fn dataset(seed: u64, n: usize) -> (DMatrix<f64>, DMatrix<f64>) {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    let x = DMatrix::from_fn(n, 2, |_, _| uni(&mut r, -1.0, 1.0));
    let y = DMatrix::from_fn(n, 2, |i, k| target(&[x[(i, 0)], x[(i, 1)]])[k]);
    (x, y)
}

fn rms(f: &Fnn, x: &DMatrix<f64>, y: &DMatrix<f64>) -> f64 {
    let mut out = vec![0.0; f.n_out()];
    let mut s = 0.0;
    for i in 0..x.nrows() {
        let _ = f.eval(&[x[(i, 0)], x[(i, 1)]], &mut out);
        s += (0..f.n_out())
            .map(|k| (out[k] - y[(i, k)]).powi(2))
            .sum::<f64>();
    }
    (s / (x.nrows() * f.n_out()) as f64).sqrt()
}

#[test]
fn one_rule_is_affine_least_squares_and_rules_improve_the_fit() {
    let (xt, yt) = dataset(21, 600);
    let (xv, yv) = dataset(22, 300);
    // one rule: normalized firing is 1, the net is an affine map fitted by least squares
    let mut f1 = Fnn::from_data(&xt, 2, &PremiseConfig::new(1)).unwrap();
    f1.train_batch(&xt, &yt).unwrap();
    let a = DMatrix::from_fn(600, 3, |i, j| if j == 0 { 1.0 } else { xt[(i, j - 1)] });
    let ls = (a.transpose() * &a)
        .cholesky()
        .unwrap()
        .solve(&(a.transpose() * &yt));
    assert!((f1.consequents() - &ls).norm() < 1e-10 * ls.norm());
    let mut errs = Vec::new();
    for nr in [1usize, 4, 16, 36] {
        let mut f = Fnn::from_data(&xt, 2, &PremiseConfig::new(nr)).unwrap();
        f.train_batch(&xt, &yt).unwrap();
        errs.push(rms(&f, &xv, &yv));
    }
    for w in errs.windows(2) {
        assert!(w[1] < 0.8 * w[0], "{errs:?}");
    }
    assert!(errs[3] < 0.03, "{errs:?}");
}

#[test]
fn premise_placement_is_deterministic_and_covers_the_data() {
    let (xt, _) = dataset(31, 400);
    let a = Fnn::from_data(&xt, 1, &PremiseConfig::new(9)).unwrap();
    let b = Fnn::from_data(&xt, 1, &PremiseConfig::new(9)).unwrap();
    assert_eq!(a, b);
    // every sample is within ~2 widths of some centre; widths positive and ≤ data range
    for i in 0..400 {
        let best = (0..9)
            .map(|r| {
                (0..2)
                    .map(|j| ((xt[(i, j)] - a.centres()[(r, j)]) / a.widths()[(r, j)]).powi(2))
                    .sum::<f64>()
            })
            .fold(f64::INFINITY, f64::min);
        assert!(best.sqrt() < 3.0, "sample {i}: {best}");
    }
    assert!(a.widths().iter().all(|&w| w > 0.0 && w < 2.0));
    // a constant input gets the configured width for every rule
    let xc = DMatrix::from_fn(50, 2, |i, j| if j == 0 { i as f64 } else { 7.0 });
    let f = Fnn::from_data(&xc, 1, &PremiseConfig::new(5)).unwrap();
    assert!(f.widths().column(1).iter().all(|&w| w == 1.0));
    assert!(f
        .centres()
        .column(1)
        .iter()
        .all(|&c| (c - 7.0).abs() < 1e-12));
    assert!(Fnn::from_data(&xc, 1, &PremiseConfig::new(51)).is_err());
}

#[test]
fn rls_training_reaches_the_batch_fit() {
    let (xt, yt) = dataset(41, 500);
    let mut batch = Fnn::from_data(&xt, 2, &PremiseConfig::new(6)).unwrap();
    batch.train_batch(&xt, &yt).unwrap();
    let mut online = Fnn::from_data(&xt, 2, &PremiseConfig::new(6)).unwrap();
    let mut tr = FnnRls::new(&online, 1.0, 1e8, 1e12).unwrap();
    for i in 0..500 {
        let st = tr.update(
            &mut online,
            &[xt[(i, 0)], xt[(i, 1)]],
            &[yt[(i, 0)], yt[(i, 1)]],
        );
        assert!(st.applied());
    }
    let e = (online.consequents() - batch.consequents()).norm() / batch.consequents().norm();
    assert!(e < 1e-5, "{e:e}");
    let before = online.clone();
    assert_eq!(
        tr.update(&mut online, &[f64::NAN, 0.0], &[0.0, 0.0]),
        RlsStatus::RejectedNonFinite
    );
    assert_eq!(
        tr.update(&mut online, &[0.0, 0.0], &[f64::INFINITY, 0.0]),
        RlsStatus::RejectedNonFinite
    );
    assert_eq!(online, before);
    assert_eq!(tr.rejected_inputs() + tr.rls.rejected(), 2);
}

#[test]
fn absurd_inputs_give_finite_outputs() {
    let f = random_net(51, 18, 13, 8);
    let mut y = vec![0.0; 13];
    let mut jac = DMatrix::zeros(13, 18);
    let mut phi = vec![0.0; f.n_regressors()];
    for v in [1e6, -1e6, 1e100, -1e100] {
        for mixed in [false, true] {
            let x: Vec<f64> = (0..18)
                .map(|j| if mixed && j % 2 == 0 { -v } else { v })
                .collect();
            assert_eq!(f.eval(&x, &mut y), FnnStatus::Ok);
            assert!(y.iter().all(|a| a.is_finite()), "{v}: {y:?}");
            assert_eq!(f.regressor(&x, &mut phi), FnnStatus::Ok);
            assert!(phi.iter().all(|a| a.is_finite()));
            if v.abs() <= 1e6 {
                assert_eq!(f.jacobian(&x, &mut jac), FnnStatus::Ok);
                assert!(jac.iter().all(|a| a.is_finite()));
            }
        }
    }
    // far away along one axis, the nearest rule takes over
    let g = random_net(52, 1, 1, 3);
    let mut w = vec![0.0; 3];
    let _ = g.firing(&[1e6], &mut w);
    assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-12 && w.contains(&1.0));
    assert_eq!(f.eval(&[f64::NAN; 18], &mut y), FnnStatus::NonFiniteInput);
    assert_eq!(f.eval(&[0.0; 17], &mut y), FnnStatus::DimensionMismatch);
}

#[test]
fn serde_round_trip_and_validation() {
    let f = random_net(61, 3, 2, 4);
    let s = serde_json::to_string(&f).unwrap();
    let g: Fnn = serde_json::from_str(&s).unwrap();
    let (mut a, mut b) = (vec![0.0; 2], vec![0.0; 2]);
    let x = [0.1, -0.7, 0.4];
    let _ = f.eval(&x, &mut a);
    let _ = g.eval(&x, &mut b);
    assert!(a.iter().zip(&b).all(|(p, q)| p.to_bits() == q.to_bits()));
    let mut data: FnnData = f.clone().into();
    data.widths[(1, 2)] = -0.5;
    let bad = serde_json::to_string(&data).unwrap();
    assert!(serde_json::from_str::<Fnn>(&bad).is_err());
    data.widths[(1, 2)] = 0.5;
    data.consequents = DMatrix::zeros(3, 2);
    assert!(serde_json::from_str::<Fnn>(&serde_json::to_string(&data).unwrap()).is_err());
}

/// The Jacobian as written before issue 14 (firing strengths recomputed for every output
/// and rule, element-by-element indexing), verbatim: the reference of the faster one.
fn jacobian_before_issue_14(f: &Fnn, x: &[f64], jac: &mut DMatrix<f64>) {
    let (n, m) = (f.n_in(), f.n_out());
    let lmax = f.max_log_firing(x);
    let sum: f64 = (0..f.n_rules())
        .map(|r| (f.log_firing(r, x) - lmax).exp())
        .sum();
    jac.fill(0.0);
    for k in 0..m {
        let mut yk = 0.0;
        for r in 0..f.n_rules() {
            yk += (f.log_firing(r, x) - lmax).exp() / sum * f.consequent(r, k, x);
        }
        for r in 0..f.n_rules() {
            let wbar = (f.log_firing(r, x) - lmax).exp() / sum;
            if wbar == 0.0 {
                continue;
            }
            let dev = f.consequent(r, k, x) - yk;
            let base = r * (n + 1);
            for j in 0..n {
                let iw = f.inv_width[(r, j)];
                let dl = -(x[j] - f.centres[(r, j)]) * iw * iw;
                jac[(k, j)] += wbar * (f.consequents[(base + 1 + j, k)] + dev * dl);
            }
        }
    }
}

#[test]
fn jacobian_is_the_previous_formula_bit_for_bit() {
    // sizes on both sides of the stack-buffer limits, inputs near and far from the centres
    // (far: some rules' w̄ underflow to 0 and are skipped)
    for (seed, n_in, n_out, nr) in [
        (11u64, 18usize, 13usize, 5usize),
        (12, 18, 13, 12),
        (13, 3, 2, 70),   // > JAC_STACK rules: unbuffered path
        (14, 18, 13, 40), // > JAC_STACK_CONSEQUENTS rules × outputs
        (15, 1, 1, 1),
    ] {
        let f = random_net(seed, n_in, n_out, nr);
        let mut r = ChaCha8Rng::seed_from_u64(seed + 7);
        let mut a = DMatrix::zeros(n_out, n_in);
        let mut b = DMatrix::zeros(n_out, n_in);
        for case in 0..50 {
            let span = if case % 5 == 4 { 40.0 } else { 1.5 };
            let x: Vec<f64> = (0..n_in).map(|_| uni(&mut r, -span, span)).collect();
            assert_eq!(f.jacobian(&x, &mut a), FnnStatus::Ok);
            jacobian_before_issue_14(&f, &x, &mut b);
            assert!(
                a.iter()
                    .zip(b.iter())
                    .all(|(p, q)| p.to_bits() == q.to_bits()),
                "seed {seed} case {case}: max diff {:e}",
                (&a - &b).amax()
            );
        }
    }
}

/// The RLS update as written before issue 14 (dynamic-matrix indexing element by element,
/// P symmetrized on every update), verbatim on (θ, P): the reference of the faster one.
fn rls_update_before_issue_14(
    theta: &mut DMatrix<f64>,
    p: &mut DMatrix<f64>,
    lambda: f64,
    b_max: f64,
    phi: &[f64],
    y: &[f64],
) -> bool {
    let (n, m) = theta.shape();
    let mut p_phi = vec![0.0; n];
    let mut err = vec![0.0; m];
    let (mut s_phi, mut q, mut trace) = (0.0, 0.0, 0.0);
    for i in 0..n {
        let v: f64 = (0..n).map(|j| p[(i, j)] * phi[j]).sum();
        p_phi[i] = v;
        s_phi += phi[i] * v;
        q += v * v;
        trace += p[(i, i)];
    }
    for (k, yk) in y.iter().enumerate() {
        let yhat: f64 = theta.column(k).iter().zip(phi).map(|(a, b)| a * b).sum();
        err[k] = yk - yhat;
    }
    let mut lam = lambda;
    if (trace - q / (lam + s_phi)) / lam > b_max {
        let bq = b_max * s_phi - trace;
        let cq = q - s_phi * trace;
        let disc = (bq * bq - 4.0 * b_max * cq).max(0.0);
        let root = (-bq + disc.sqrt()) / (2.0 * b_max);
        lam = if root >= lambda && root <= 1.0 {
            root
        } else {
            1.0
        };
    }
    let inv_denom = 1.0 / (lam + s_phi);
    let inv_lambda = 1.0 / lam;
    let mut theta_new = theta.clone();
    let mut p_new = p.clone();
    for k in 0..m {
        for i in 0..n {
            theta_new[(i, k)] = theta[(i, k)] + p_phi[i] * inv_denom * err[k];
        }
    }
    let mut trace_new = 0.0;
    for j in 0..n {
        for i in j..n {
            let a = 0.5 * (p[(i, j)] + p[(j, i)]);
            let v = (a - p_phi[i] * p_phi[j] * inv_denom) * inv_lambda;
            p_new[(i, j)] = v;
            p_new[(j, i)] = v;
        }
        trace_new += p_new[(j, j)];
    }
    *theta = theta_new;
    *p = p_new;
    if trace_new > b_max {
        *p *= b_max / trace_new;
    }
    true
}

#[test]
fn rls_update_is_the_previous_formula_bit_for_bit() {
    // the APM's size (90 regressors, 13 outputs) and a small one; forgetting with and
    // without the trace bound biting (poorly excited regressors make it bite)
    for (seed, n, m, lambda, max_trace, excite) in [
        (21u64, 90usize, 13usize, 0.995, 1e6, 1.0),
        (22, 90, 13, 0.95, 2e3, 0.05),
        (23, 7, 2, 1.0, 1e9, 1.0),
    ] {
        let mut r = ChaCha8Rng::seed_from_u64(seed);
        let mut rls = Rls::new(n, m, lambda, 10.0, max_trace).unwrap();
        let mut theta = rls.theta().clone();
        let mut p = rls.covariance().clone();
        let mut bounded = 0;
        for step in 0..300 {
            let phi: Vec<f64> = (0..n)
                .map(|i| uni(&mut r, -1.0, 1.0) * if i % 3 == 0 { 1.0 } else { excite })
                .collect();
            let y: Vec<f64> = (0..m).map(|_| uni(&mut r, -2.0, 2.0)).collect();
            let st = rls.update(&phi, &y);
            assert!(st.applied(), "seed {seed} step {step}: {st:?}");
            bounded += (st == RlsStatus::UpdatedTraceBounded) as u32;
            assert!(rls_update_before_issue_14(
                &mut theta, &mut p, lambda, max_trace, &phi, &y
            ));
            let same = |a: &DMatrix<f64>, b: &DMatrix<f64>| {
                a.iter()
                    .zip(b.iter())
                    .all(|(x, y)| x.to_bits() == y.to_bits())
            };
            assert!(
                same(rls.theta(), &theta),
                "seed {seed} step {step}: θ differs"
            );
            assert!(
                same(rls.covariance(), &p),
                "seed {seed} step {step}: P differs"
            );
        }
        if seed == 22 {
            assert!(bounded > 10, "the trace bound never bit: {bounded}");
        }
    }
}
