//! Tests of lq.rs: the sweep against a direct KKT solution of the same problem (states and
//! inputs as unknowns), the paper's misprinted affine term against the same, and the
//! long-horizon gain against an independently iterated infinite-horizon DARE.

use super::*;
use nalgebra::{DMatrix, DVector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const X: usize = 13;
const U: usize = 5;
type Mx = SMatrix<f64, X, X>;
type Mb = SMatrix<f64, X, U>;
type Mr = SMatrix<f64, U, U>;
type Vx = SVector<f64, X>;
type Vu = SVector<f64, U>;

struct Problem {
    phi: Mx,
    gamma: Mb,
    df: Vx,
    q: Mx,
    r: Mr,
    dx_d: Vec<Vx>,
}

fn uni(r: &mut ChaCha8Rng) -> f64 {
    r.random::<f64>() * 2.0 - 1.0
}

fn problem(seed: u64, n: usize, with_df: bool) -> Problem {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    let phi = Mx::identity() * 0.9 + Mx::from_fn(|_, _| 0.3 * uni(&mut r));
    let gamma = Mb::from_fn(|_, _| uni(&mut r));
    let aq = Mx::from_fn(|_, _| uni(&mut r));
    let ar = Mr::from_fn(|_, _| uni(&mut r));
    let q = aq.transpose() * aq + Mx::identity() * 0.1;
    let r_ = ar.transpose() * ar + Mr::identity() * 0.1;
    let df = if with_df {
        Vx::from_fn(|_, _| uni(&mut r))
    } else {
        Vx::zeros()
    };
    let dx_d = (0..=n).map(|_| Vx::from_fn(|_, _| uni(&mut r))).collect();
    Problem {
        phi,
        gamma,
        df,
        q,
        r: r_,
        dx_d,
    }
}

/// Direct solution: unknowns z = [Δx(1..=N), Δu(0..N)], KKT system with the dynamics as
/// equality constraints, solved by LU.
fn batch(p: &Problem, n: usize) -> Vec<Vu> {
    batch_terminal(p, n, &Mx::zeros(), &Vx::zeros())
}

/// As [`batch`], with the terminal cost `½ Δx(N)ᵀ S_N Δx(N) + g_Nᵀ Δx(N)` on the last state.
fn batch_terminal(p: &Problem, n: usize, s_n: &Mx, g_n: &Vx) -> Vec<Vu> {
    let nx_all = n * X;
    let nz = nx_all + n * U;
    let nc = n * X;
    let dim = nz + nc;
    let mut kkt = DMatrix::<f64>::zeros(dim, dim);
    let mut rhs = DVector::<f64>::zeros(dim);
    let xi = |i: usize| (i - 1) * X; // Δx(i), i ≥ 1
    let ui = |i: usize| nx_all + i * U; // Δu(i)
                                        // cost ½ Σ_{i<N} (Δx(i) − Δx_d(i))ᵀ Q (…) + Δu(i)ᵀ R Δu(i); Δx(0) = 0 is fixed, Δx(N) free
    for i in 1..n {
        kkt.view_mut((xi(i), xi(i)), (X, X)).copy_from(&p.q);
        rhs.rows_mut(xi(i), X).copy_from(&(p.q * p.dx_d[i]));
    }
    for i in 0..n {
        kkt.view_mut((ui(i), ui(i)), (U, U)).copy_from(&p.r);
    }
    {
        let mut blk = kkt.view_mut((xi(n), xi(n)), (X, X));
        blk += s_n;
        let mut rr = rhs.rows_mut(xi(n), X);
        rr -= g_n;
    }
    // constraints Δx(i+1) − Φ Δx(i) − Γ Δu(i) = Δf*
    for i in 0..n {
        let c = nz + i * X;
        let mut put = |row: usize, col: usize, blk: &DMatrix<f64>| {
            kkt.view_mut((row, col), blk.shape()).copy_from(blk);
            kkt.view_mut((col, row), (blk.ncols(), blk.nrows()))
                .copy_from(&blk.transpose());
        };
        put(c, xi(i + 1), &DMatrix::identity(X, X));
        if i >= 1 {
            put(
                c,
                xi(i),
                &DMatrix::from_iterator(X, X, (-p.phi).iter().copied()),
            );
        }
        put(
            c,
            ui(i),
            &DMatrix::from_iterator(X, U, (-p.gamma).iter().copied()),
        );
        rhs.rows_mut(c, X).copy_from(&p.df);
    }
    let z = kkt.lu().solve(&rhs).expect("KKT system singular");
    (0..n)
        .map(|i| Vu::from_iterator(z.rows(ui(i), U).iter().copied()))
        .collect()
}

fn sweep_sequence(p: &Problem, n: usize) -> Vec<Vu> {
    let mut lq = LqSweep::<X, U>::new(64);
    let uf0 = lq
        .solve(&p.phi, &p.gamma, &p.df, &p.q, &p.r, &p.dx_d, n)
        .unwrap();
    let mut du = vec![Vu::zeros(); n];
    assert_eq!(lq.rollout(&mut du, None), n);
    assert_eq!(du[0], uf0); // Δx(k) = 0 ⇒ Δu(k) = u_f(k)
    du
}

/// The sweep with the paper's printed affine term `g(i+1) + Δf*` (wrong).
fn misprinted_sweep_first(p: &Problem, n: usize) -> Vu {
    let mut s = Mx::zeros();
    let mut g = Vx::zeros();
    let mut uf = Vu::zeros();
    for i in (0..n).rev() {
        let m = p.r + p.gamma.transpose() * s * p.gamma;
        let minv = m.try_inverse().unwrap();
        let k = minv * p.gamma.transpose() * s * p.phi;
        let l = p.phi - p.gamma * k;
        let h = g + p.df; // paper eq. 14/15 as printed
        uf = -minv * p.gamma.transpose() * h;
        let s_new = p.q + p.phi.transpose() * s * l;
        g = l.transpose() * h - p.q * p.dx_d[i];
        s = s_new;
    }
    uf
}

fn rel(a: &[Vu], b: &[Vu]) -> f64 {
    let num: f64 = a
        .iter()
        .zip(b)
        .map(|(x, y)| (x - y).norm_squared())
        .sum::<f64>()
        .sqrt();
    let den: f64 = b.iter().map(|y| y.norm_squared()).sum::<f64>().sqrt();
    num / den.max(1e-300)
}

#[test]
fn sweep_equals_batch_kkt_solution() {
    for n in [1usize, 2, 5, 20, 50] {
        for seed in 0..3u64 {
            let p = problem(100 * n as u64 + seed, n, true);
            let sw = sweep_sequence(&p, n);
            let bt = batch(&p, n);
            if n == 1 {
                // Δx(k+1) carries no cost: the optimum is Δu(k) = 0
                assert!(sw[0].norm() == 0.0 && bt[0].norm() < 1e-12);
                continue;
            }
            let e = rel(&sw, &bt);
            eprintln!("N = {n}, seed {seed}: sweep vs KKT rel {e:e}");
            assert!(e < 1e-9, "N = {n}, seed {seed}: rel {e:e}");
        }
    }
}

/// A random symmetric positive semidefinite terminal weight of rank `rank` and a linear term.
fn terminal(seed: u64, rank: usize) -> (Mx, Vx) {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    let mut s = Mx::zeros();
    for _ in 0..rank {
        let v = Vx::from_fn(|_, _| uni(&mut r));
        s += v * v.transpose();
    }
    (s, Vx::from_fn(|_, _| uni(&mut r)))
}

#[test]
fn terminal_cost_sweep_equals_batch_kkt_solution() {
    let mut lq = LqSweep::<X, U>::new(64);
    for n in [1usize, 2, 5, 20, 50] {
        for (seed, rank) in [(0u64, X), (1, 4), (2, X)] {
            let p = problem(300 * n as u64 + seed, n, true);
            let (s_n, g_n) = terminal(900 + 10 * n as u64 + seed, rank);
            let uf0 = lq
                .solve_terminal(&p.phi, &p.gamma, &p.df, &p.q, &p.r, &p.dx_d, n, &s_n, &g_n)
                .unwrap();
            let mut sw = vec![Vu::zeros(); n];
            assert_eq!(lq.rollout(&mut sw, None), n);
            assert_eq!(sw[0], uf0);
            let bt = batch_terminal(&p, n, &s_n, &g_n);
            let e = rel(&sw, &bt);
            eprintln!("N = {n}, seed {seed}, rank {rank}: terminal sweep vs KKT rel {e:e}");
            assert!(e < 1e-9, "N = {n}, seed {seed}: rel {e:e}");
            // the terminal cost matters: without it the answer is another one
            let free = batch(&p, n);
            assert!(
                rel(&free, &bt) > 1e-3,
                "N = {n}: terminal cost changed nothing"
            );
        }
    }
    // zero terminal cost is `solve`, bit for bit
    let p = problem(42, 20, true);
    let a = lq
        .solve_terminal(
            &p.phi,
            &p.gamma,
            &p.df,
            &p.q,
            &p.r,
            &p.dx_d,
            20,
            &Mx::zeros(),
            &Vx::zeros(),
        )
        .unwrap();
    let b = lq
        .solve(&p.phi, &p.gamma, &p.df, &p.q, &p.r, &p.dx_d, 20)
        .unwrap();
    assert_eq!(a, b);
    // a non-finite terminal cost is refused
    let mut bad = Mx::zeros();
    bad[(2, 2)] = f64::NAN;
    assert_eq!(
        lq.solve_terminal(
            &p.phi,
            &p.gamma,
            &p.df,
            &p.q,
            &p.r,
            &p.dx_d,
            20,
            &bad,
            &Vx::zeros()
        ),
        Err(LqStatus::NonFiniteInput)
    );
    assert_eq!(lq.horizon(), 0);
}

#[test]
fn misprinted_affine_term_disagrees_with_batch() {
    for n in [5usize, 20] {
        for seed in 0..3u64 {
            let p = problem(7000 + 10 * n as u64 + seed, n, true);
            let bt = batch(&p, n);
            let wrong = misprinted_sweep_first(&p, n);
            let right = sweep_sequence(&p, n)[0];
            let e_wrong = (wrong - bt[0]).norm() / bt[0].norm();
            let e_right = (right - bt[0]).norm() / bt[0].norm();
            assert!(e_right < 1e-9, "{e_right:e}");
            eprintln!("N = {n}, seed {seed}: right {e_right:e}, paper's form {e_wrong:e}");
            assert!(e_wrong > 1e-2, "paper's form should disagree: {e_wrong:e}");
        }
    }
}

#[test]
fn long_horizon_gain_converges_to_dare_gain() {
    for seed in 0..3u64 {
        let p = problem(500 + seed, 1, false);
        // Independent: Riccati difference equation in its textbook form, explicit inverse,
        // iterated to a fixed point; the fixed point is checked against the DARE.
        let (a, b, q, r) = (p.phi, p.gamma, p.q, p.r);
        let mut pm = q;
        for _ in 0..20000 {
            let w = (r + b.transpose() * pm * b).try_inverse().unwrap();
            let next =
                q + a.transpose() * pm * a - a.transpose() * pm * b * w * b.transpose() * pm * a;
            let d = (next - pm).norm();
            pm = next;
            if d < 1e-14 * pm.norm() {
                break;
            }
        }
        let w = (r + b.transpose() * pm * b).try_inverse().unwrap();
        let resid =
            q + a.transpose() * pm * a - a.transpose() * pm * b * w * b.transpose() * pm * a - pm;
        assert!(resid.norm() < 1e-10 * pm.norm());
        let k_inf = w * b.transpose() * pm * a;
        let mut lq = LqSweep::<X, U>::new(400);
        let zeros = vec![Vx::zeros(); 400];
        let uf = lq.solve(&a, &b, &Vx::zeros(), &q, &r, &zeros, 400).unwrap();
        assert_eq!(uf, Vu::zeros());
        let k0 = lq.gain(0).unwrap();
        let e = (k0 - k_inf).norm() / k_inf.norm();
        eprintln!("seed {seed}: K(k) vs DARE gain rel {e:e}");
        assert!(e < 1e-9, "seed {seed}: {e:e}");
        // a short horizon is far from it (the test can fail)
        let _ = lq.solve(&a, &b, &Vx::zeros(), &q, &r, &zeros, 2).unwrap();
        assert!((lq.gain(0).unwrap() - k_inf).norm() / k_inf.norm() > 1e-3);
    }
}

#[test]
fn bad_inputs_are_reported() {
    let p = problem(1, 10, true);
    let mut lq = LqSweep::<X, U>::new(8);
    let solve = |lq: &mut LqSweep<X, U>, phi: &Mx, r: &Mr, n: usize| {
        lq.solve(phi, &p.gamma, &p.df, &p.q, r, &p.dx_d, n)
    };
    assert_eq!(
        solve(&mut lq, &p.phi, &p.r, 9),
        Err(LqStatus::HorizonOutOfRange)
    );
    assert_eq!(
        solve(&mut lq, &p.phi, &p.r, 0),
        Err(LqStatus::HorizonOutOfRange)
    );
    let mut bad = p.phi;
    bad[(3, 4)] = f64::NAN;
    assert_eq!(solve(&mut lq, &bad, &p.r, 5), Err(LqStatus::NonFiniteInput));
    assert_eq!(lq.horizon(), 0);
    assert!(lq.gain(0).is_none());
    let neg = -Mr::identity();
    assert!(matches!(
        solve(&mut lq, &p.phi, &neg, 5),
        Err(LqStatus::NotPositiveDefinite(_))
    ));
    assert!(solve(&mut lq, &p.phi, &p.r, 8).is_ok());
    assert_eq!(lq.horizon(), 8);
}

#[test]
fn every_compiled_clone_gives_the_same_bits() {
    // The clone chosen for this CPU (AVX2 where present) against the baseline clone.
    eprintln!("kernel on this CPU: {}", LqSweep::<X, U>::kernel());
    let mut a = LqSweep::<X, U>::new(64);
    let mut b = LqSweep::<X, U>::new(64);
    for (seed, n) in [(1u64, 5usize), (2, 20), (3, 50)] {
        let p = problem(seed, n, true);
        let ua = a
            .solve(&p.phi, &p.gamma, &p.df, &p.q, &p.r, &p.dx_d, n)
            .unwrap();
        let ub = b
            .solve_baseline_kernel(&p.phi, &p.gamma, &p.df, &p.q, &p.r, &p.dx_d, n)
            .unwrap();
        assert_eq!(
            ua.as_slice()
                .iter()
                .map(|v| v.to_bits())
                .collect::<Vec<_>>(),
            ub.as_slice()
                .iter()
                .map(|v| v.to_bits())
                .collect::<Vec<_>>()
        );
        for i in 0..n {
            let (ka, kb) = (a.gain(i).unwrap(), b.gain(i).unwrap());
            assert!(
                ka.iter()
                    .zip(kb.iter())
                    .all(|(x, y)| x.to_bits() == y.to_bits()),
                "K({i})"
            );
        }
    }
}
/// Random symmetric positive semi-definite terminal weight.
fn terminal_weight(seed: u64) -> Mx {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    let a = Mx::from_fn(|_, _| uni(&mut r));
    a.transpose() * a
}

#[test]
fn sweep_with_terminal_cost_equals_batch_kkt_solution() {
    for n in [1usize, 2, 5, 20, 50] {
        for seed in 0..3u64 {
            let p = problem(9100 + 100 * n as u64 + seed, n, true);
            let s_n = terminal_weight(seed + 17);
            let g_n = -s_n * p.dx_d[n]; // the caller's choice in the flight
            let mut lq = LqSweep::<X, U>::new(64);
            let uf0 = lq
                .solve_terminal(&p.phi, &p.gamma, &p.df, &p.q, &p.r, &p.dx_d, n, &s_n, &g_n)
                .unwrap();
            let mut sw = vec![Vu::zeros(); n];
            assert_eq!(lq.rollout(&mut sw, None), n);
            assert_eq!(sw[0], uf0);
            let bt = batch_terminal(&p, n, &s_n, &g_n);
            let e = rel(&sw, &bt);
            eprintln!("terminal N = {n}, seed {seed}: sweep vs KKT rel {e:e}");
            assert!(e < 1e-9, "terminal N = {n}, seed {seed}: rel {e:e}");
            // the terminal cost changes the answer (the test could fail by ignoring it),
            // even at N = 1 where without it the optimum is 0
            let free = batch(&p, n);
            assert!(
                rel(&free, &bt) > 1e-3,
                "terminal cost had no effect at N = {n}"
            );
        }
    }
}

#[test]
fn solve_is_solve_terminal_with_zeros() {
    let n = 12;
    let p = problem(4242, n, true);
    let mut a = LqSweep::<X, U>::new(n);
    let mut b = LqSweep::<X, U>::new(n);
    let ua = a
        .solve(&p.phi, &p.gamma, &p.df, &p.q, &p.r, &p.dx_d, n)
        .unwrap();
    let ub = b
        .solve_terminal(
            &p.phi,
            &p.gamma,
            &p.df,
            &p.q,
            &p.r,
            &p.dx_d,
            n,
            &Mx::zeros(),
            &Vx::zeros(),
        )
        .unwrap();
    assert_eq!(ua, ub);
    for i in 0..n {
        assert_eq!(a.gain(i), b.gain(i));
    }
    let mut bad = Mx::zeros();
    bad[(0, 0)] = f64::NAN;
    assert_eq!(
        b.solve_terminal(
            &p.phi,
            &p.gamma,
            &p.df,
            &p.q,
            &p.r,
            &p.dx_d,
            n,
            &bad,
            &Vx::zeros()
        ),
        Err(LqStatus::NonFiniteInput)
    );
}

#[test]
fn dare_terminal_cost_makes_a_short_horizon_exact() {
    // With S(k+N) = the DARE solution, every horizon's first gain is the infinite-horizon
    // gain (what a terminal cost is for); without it, a short horizon is far from it.
    let p = problem(777, 1, false);
    let (a, b, q, r) = (p.phi, p.gamma, p.q, p.r);
    let mut pm = q;
    for _ in 0..20000 {
        let w = (r + b.transpose() * pm * b).try_inverse().unwrap();
        let next = q + a.transpose() * pm * a - a.transpose() * pm * b * w * b.transpose() * pm * a;
        let d = (next - pm).norm();
        pm = (next + next.transpose()) * 0.5;
        if d < 1e-14 * pm.norm() {
            break;
        }
    }
    let k_inf = (r + b.transpose() * pm * b).try_inverse().unwrap() * b.transpose() * pm * a;
    let zeros = vec![Vx::zeros(); 4];
    let mut lq = LqSweep::<X, U>::new(4);
    lq.solve_terminal(&a, &b, &Vx::zeros(), &q, &r, &zeros, 3, &pm, &Vx::zeros())
        .unwrap();
    let e = (lq.gain(0).unwrap() - k_inf).norm() / k_inf.norm();
    assert!(e < 1e-9, "{e:e}");
    lq.solve(&a, &b, &Vx::zeros(), &q, &r, &zeros, 3).unwrap();
    assert!((lq.gain(0).unwrap() - k_inf).norm() / k_inf.norm() > 1e-3);
}

#[test]
fn first_gain_only_is_the_full_solve_bit_for_bit() {
    // K(k), every u_f and the status of a workspace that forms only the first gain are
    // the full solve's, with and without a terminal cost, over seeded problems; the other
    // gains are not handed out.
    let mut full = LqSweep::<X, U>::new(60);
    let mut first = LqSweep::<X, U>::new(60).first_gain_only();
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    for seed in 0..60u64 {
        let n = 1 + (seed as usize * 7) % 50;
        let p = problem(70_000 + seed, n, seed % 3 != 0);
        let (a, b) = if seed % 2 == 0 {
            (
                full.solve(&p.phi, &p.gamma, &p.df, &p.q, &p.r, &p.dx_d, n),
                first.solve(&p.phi, &p.gamma, &p.df, &p.q, &p.r, &p.dx_d, n),
            )
        } else {
            let s_n = terminal_weight(seed);
            let g_n = -s_n * p.dx_d[n];
            (
                full.solve_terminal(&p.phi, &p.gamma, &p.df, &p.q, &p.r, &p.dx_d, n, &s_n, &g_n),
                first.solve_terminal(&p.phi, &p.gamma, &p.df, &p.q, &p.r, &p.dx_d, n, &s_n, &g_n),
            )
        };
        assert_eq!(
            bits(a.unwrap().as_slice()),
            bits(b.unwrap().as_slice()),
            "seed {seed}"
        );
        assert_eq!(
            bits(full.gain(0).unwrap().as_slice()),
            bits(first.gain(0).unwrap().as_slice())
        );
        for i in 0..n {
            assert_eq!(
                bits(full.feedforward(i).unwrap().as_slice()),
                bits(first.feedforward(i).unwrap().as_slice()),
                "seed {seed}, u_f({i})"
            );
        }
        assert!(n == 1 || first.gain(1).is_none());
        let mut du = vec![Vu::zeros(); n];
        assert_eq!(first.rollout(&mut du, None), 0);
        assert_eq!(full.rollout(&mut du, None), n);
    }
    // A failure is reported the same way (an indefinite R at the first stage).
    let p = problem(4, 5, true);
    let bad_r = -p.r;
    assert_eq!(
        full.solve(&p.phi, &p.gamma, &p.df, &p.q, &bad_r, &p.dx_d, 5),
        first.solve(&p.phi, &p.gamma, &p.df, &p.q, &bad_r, &p.dx_d, 5)
    );
}
