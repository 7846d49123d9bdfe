//! Tests of mtc.rs: the ACM reproduces the membership ratio along its training trajectory,
//! its offline RLS equals the ridge least-squares fit, the blend is convex for any state,
//! the controller's output equals the independently recomputed local/blended/fallback law,
//! codes match the label table, the gain schedule equals each design at its speed and the
//! hand interpolation between, serde round trips are bit-identical, bad configs are refused.

use super::*;
use crate::learning::fnn::FnnStatus;
use crate::learning::rls::RlsStatus;
use crate::state::{ix, MatK, NX};
use nalgebra::DMatrix;
use rand::{Rng, SeedableRng};

use crate::angles::wrap_pi;
use crate::control::*;
use rand_chacha::ChaCha8Rng;

fn uni(r: &mut ChaCha8Rng, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * r.random::<f64>()
}

const SPEEDS: [f64; 3] = [0.0, 20.0, 50.0];
const NAMES: [&str; 3] = ["hover", "fwd20", "fwd50"];

/// Trim-like centres: forward speed 0/20/50 ft/s, nose-down pitch growing with speed, a small
/// roll and rpm difference; Σ only on the forward speed, σ = √ln2 / (gap/3) with the gap to
/// the nearer neighbour (so each region μ ≥ 0.5 is a third of that gap on each side).
fn memberships() -> Vec<ModeMembership> {
    let gaps = [20.0, 20.0, 30.0];
    (0..3)
        .map(|l| {
            let mut m = State::zeros();
            m[ix::VX] = SPEEDS[l];
            m[ix::THETA] = -0.002 * SPEEDS[l];
            m[ix::PHI] = 0.01 + 0.001 * l as f64;
            m[ix::RPM] = 850.0 + 2.0 * l as f64;
            let mut s = State::zeros();
            s[ix::VX] = std::f64::consts::LN_2.sqrt() / (gaps[l] / 3.0);
            ModeMembership::new(m, s).unwrap()
        })
        .collect()
}

/// μ straight from its definition (no log domain), for independent checks.
fn mu_direct(m: &ModeMembership, x: &State) -> f64 {
    let z = membership_vector(x);
    let mut q = 0.0;
    for r in 0..NX {
        q += (m.sigma[r] * (z[r] - m.m[r])).powi(2);
    }
    (-q).exp()
}

fn local_controllers(seed: u64) -> Vec<LocalController> {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    let ms = memberships();
    (0..3)
        .map(|l| {
            let k = MatK::from_fn(|_, _| uni(&mut r, -0.05, 0.05));
            let ut = Input::from_fn(|_, _| uni(&mut r, -0.1, 0.6));
            LocalController::new(NAMES[l], k, ms[l].m, ut).unwrap()
        })
        .collect()
}

/// A random NED state whose heading-frame forward speed is `v`.
fn state_at_speed(r: &mut ChaCha8Rng, v: f64) -> State {
    let mut x = State::zeros();
    for i in 0..NX {
        x[i] = uni(r, -1.0, 1.0);
    }
    x[ix::X] = uni(r, -500.0, 500.0);
    x[ix::Y] = uni(r, -500.0, 500.0);
    x[ix::Z] = uni(r, -200.0, 0.0);
    let psi = uni(r, -3.5, 3.5);
    x[ix::PSI] = psi;
    let side = uni(r, -3.0, 3.0);
    // heading frame (v, side) → NED: inverse of A(ψ)
    x[ix::VX] = psi.cos() * v - psi.sin() * side;
    x[ix::VY] = psi.sin() * v + psi.cos() * side;
    x[ix::RPM] = uni(r, 820.0, 880.0);
    x
}

fn setpoint_near(r: &mut ChaCha8Rng, x: &State) -> State {
    let mut xd = *x;
    for i in 0..NX {
        xd[i] += uni(r, -2.0, 2.0);
    }
    xd[ix::PSI] = wrap_pi(xd[ix::PSI]);
    xd
}

// ---------------------------------------------------------------------------------------
// ACM
// ---------------------------------------------------------------------------------------

#[test]
fn pair_index_is_lexicographic_and_labels_match() {
    for n in 1..7 {
        let mut p = 0;
        for i in 0..n {
            for j in (i + 1)..n {
                assert_eq!(pair_index(n, i, j), Some(p), "n {n} ({i},{j})");
                p += 1;
            }
            assert_eq!(pair_index(n, i, i), None);
            if i > 0 {
                assert_eq!(pair_index(n, i, i - 1), None);
            }
        }
        assert_eq!(p, n_pairs(n));
        assert_eq!(pair_index(n, 0, n), None);
    }
    let labels = code_labels(&NAMES);
    assert_eq!(
        labels,
        vec![
            "hover",
            "fwd20",
            "fwd50",
            "hover~fwd20",
            "hover~fwd50",
            "fwd20~fwd50"
        ]
    );
    for i in 0..3 {
        for j in (i + 1)..3 {
            let a = Active::Transition {
                i,
                j,
                configured: true,
                dominant: i,
            };
            assert_eq!(
                labels[active_code(3, &a)],
                format!("{}~{}", NAMES[i], NAMES[j])
            );
        }
        assert_eq!(labels[active_code(3, &Active::Mode(i))], NAMES[i]);
    }
}

#[test]
fn acm_reproduces_membership_ratio_along_the_trajectory() {
    let ms = memberships();
    for (i, j) in [(0, 1), (1, 2), (0, 2)] {
        let acm = ActiveControlModel::train(&ms[i], &ms[j], 400, 7, 3).unwrap();
        assert_eq!(acm.inputs(), &[ix::VX]);
        // independent target on a grid finer than (and offset from) the training grid
        let mut r = ChaCha8Rng::seed_from_u64(11);
        let (mut sq, n) = (0.0, 1001);
        for k in 0..n {
            let t = k as f64 / (n - 1) as f64;
            let x_mode = ms[i].m + (ms[j].m - ms[i].m) * t;
            // the same point in membership space seen from a random heading
            let psi = uni(&mut r, -3.1, 3.1);
            let mut x = x_mode;
            x[ix::PSI] = psi;
            x[ix::VX] = psi.cos() * x_mode[ix::VX] - psi.sin() * x_mode[ix::VY];
            x[ix::VY] = psi.sin() * x_mode[ix::VX] + psi.cos() * x_mode[ix::VY];
            let (mi, mj) = (mu_direct(&ms[i], &x), mu_direct(&ms[j], &x));
            let target = mj / (mi + mj);
            let a = acm.alpha(&x);
            sq += (a - target).powi(2);
        }
        let rms = (sq / n as f64).sqrt();
        assert!(rms < 0.02, "({i},{j}): rms {rms}");
        assert!(
            acm.training_rms() < 0.02,
            "({i},{j}): training rms {}",
            acm.training_rms()
        );
        // ends: pure mode i at its centre, pure mode j at its centre
        assert!(acm.alpha_of_vector(&ms[i].m).0 < 0.03);
        assert!(acm.alpha_of_vector(&ms[j].m).0 > 0.97);
    }
}

#[test]
fn acm_offline_rls_equals_ridge_least_squares() {
    let ms = memberships();
    let cfg = AcmTrainConfig::new(300, 6, 5);
    let acm = ActiveControlModel::train_with(&ms[0], &ms[1], &cfg).unwrap();
    // rebuild the training set independently and solve (ΦᵀΦ + I/p0) θ = Φᵀ Y
    let f = acm.fnn();
    let p = f.n_regressors();
    let mut ata = DMatrix::<f64>::identity(p, p) / cfg.p0;
    let mut aty = DMatrix::<f64>::zeros(p, 2);
    let mut phi = vec![0.0; p];
    let s = ms[0].sigma[ix::VX].max(ms[1].sigma[ix::VX]);
    let c = 0.5 * (ms[0].m[ix::VX] + ms[1].m[ix::VX]);
    for k in 0..cfg.samples {
        let t = -cfg.extension + (1.0 + 2.0 * cfg.extension) * k as f64 / (cfg.samples - 1) as f64;
        let v = ms[0].m[ix::VX] + t * (ms[1].m[ix::VX] - ms[0].m[ix::VX]);
        let mut z = State::zeros();
        z[ix::VX] = v;
        let (mi, mj) = (mu_direct(&ms[0], &z), mu_direct(&ms[1], &z));
        assert_eq!(f.regressor(&[s * (v - c)], &mut phi), FnnStatus::Ok);
        let y = [mi / (mi + mj), mj / (mi + mj)];
        for a in 0..p {
            for b in 0..p {
                ata[(a, b)] += phi[a] * phi[b];
            }
            for o in 0..2 {
                aty[(a, o)] += phi[a] * y[o];
            }
        }
    }
    let theta = ata.cholesky().unwrap().solve(&aty);
    let rel = (f.consequents() - &theta).norm() / theta.norm();
    assert!(rel < 1e-6, "rel {rel}");
    assert_eq!(acm.rls().rls.updates(), cfg.samples as u64);
    assert_eq!(acm.rls().rls.lambda(), cfg.lambda_online);
}

#[test]
fn acm_blend_is_convex_for_any_state() {
    let ms = memberships();
    let acms = [
        ActiveControlModel::train(&ms[0], &ms[1], 200, 5, 1).unwrap(),
        ActiveControlModel::train(&ms[1], &ms[2], 200, 9, 2).unwrap(),
    ];
    let mut r = ChaCha8Rng::seed_from_u64(99);
    let mut sources = [0usize; 3];
    for k in 0..12_000 {
        let mut x = State::zeros();
        for i in 0..NX {
            x[i] = match r.random_range(0..10) {
                0 => uni(&mut r, -1e6, 1e6),
                1 => [1e6, -1e6, 1e300, -1e300][r.random_range(0..4)],
                2 if k % 7 == 0 => {
                    [f64::NAN, f64::INFINITY, f64::NEG_INFINITY][r.random_range(0..3)]
                }
                _ => uni(&mut r, -80.0, 80.0),
            };
        }
        for acm in &acms {
            let (a, src) = acm.alpha_of_vector(&membership_vector(&x));
            assert!(a.is_finite() && (0.0..=1.0).contains(&a), "{a} at {x:?}");
            assert_eq!(a.to_bits(), acm.alpha(&x).to_bits());
            sources[src as usize] += 1;
            // the net sees only the forward speed: NaN elsewhere (not in ψ) leaves it usable
            if !membership_vector(&x)[ix::VX].is_finite() {
                assert_ne!(src, AlphaSource::Fnn);
            }
        }
    }
    // both paths an input can take were exercised (the ratio path needs a net that
    // overflows: acm_fallback_is_the_log_domain_membership_ratio)
    assert!(
        sources[AlphaSource::Fnn as usize] > 1000 && sources[AlphaSource::Midpoint as usize] > 100,
        "{sources:?}"
    );
}

#[test]
fn acm_fallback_is_the_log_domain_membership_ratio() {
    let ms = memberships();
    let acm = ActiveControlModel::train(&ms[0], &ms[1], 100, 4, 0).unwrap();
    // NaN in a row the net ignores but the net sees a finite input: still the net
    let mut z = ms[0].m;
    z[ix::RPM] = f64::NAN;
    assert_eq!(acm.alpha_of_vector(&z).1, AlphaSource::Fnn);
    // infinite forward speed: net input not finite, exponents ∞ − ∞: midpoint
    z = ms[0].m;
    z[ix::VX] = f64::INFINITY;
    assert_eq!(acm.alpha_of_vector(&z), (0.5, AlphaSource::Midpoint));
    // the ratio itself far from both centres: defined, and equal to the direct formula nearby
    let mut far = State::zeros();
    far[ix::VX] = 1e4;
    assert_eq!(membership_ratio(&ms[0], &ms[1], &far), 1.0);
    far[ix::VX] = -1e4;
    assert_eq!(membership_ratio(&ms[0], &ms[1], &far), 0.0);
    // a net whose output overflows: α falls back to the ratio
    let mut data: AcmData = acm.clone().into();
    let big = DMatrix::from_element(data.fnn.n_regressors(), 2, 1e308);
    data.fnn.set_consequents(&big).unwrap();
    data.rls.rls.set_theta(&big).unwrap();
    let wild = ActiveControlModel::try_from(data).unwrap();
    let mut z = ms[0].m;
    for v in [-1e4, -500.0, 500.0, 1e4] {
        z[ix::VX] = v;
        let (a, src) = wild.alpha_of_vector(&z);
        assert_eq!(src, AlphaSource::MembershipRatio, "v {v}");
        assert_eq!(a.to_bits(), membership_ratio(&ms[0], &ms[1], &z).to_bits());
    }
    for v in [3.0, 10.0, 15.0] {
        let mut x = State::zeros();
        x[ix::VX] = v;
        let (mi, mj) = (mu_direct(&ms[0], &x), mu_direct(&ms[1], &x));
        assert!((membership_ratio(&ms[0], &ms[1], &x) - mj / (mi + mj)).abs() < 1e-14);
    }
}

#[test]
fn acm_rls_update_moves_alpha_toward_the_target_and_refuses_nan() {
    let ms = memberships();
    let mut acm = ActiveControlModel::train(&ms[0], &ms[1], 200, 5, 4).unwrap();
    let mut x = State::zeros();
    x[ix::VX] = 10.0;
    let a0 = acm.alpha(&x);
    assert!((a0 - 0.5).abs() < 0.05, "{a0}");
    let before = acm.clone();
    assert_eq!(acm.rls_update(&x, f64::NAN), RlsStatus::RejectedNonFinite);
    assert_eq!(
        acm.rls_update(&x, f64::INFINITY),
        RlsStatus::RejectedNonFinite
    );
    let mut xn = x;
    xn[ix::VX] = f64::NAN;
    assert_eq!(acm.rls_update(&xn, 0.5), RlsStatus::RejectedNonFinite);
    assert_eq!(acm.fnn(), before.fnn());
    for _ in 0..1000 {
        assert!(acm.rls_update(&x, 0.9).applied());
    }
    let a1 = acm.alpha(&x);
    assert!((a1 - 0.9).abs() < 0.01, "{a1}");
    // a target above 1 is clipped: α goes to 1, never beyond
    for _ in 0..1000 {
        assert!(acm.rls_update(&x, 7.0).applied());
    }
    assert!((acm.alpha(&x) - 1.0).abs() < 0.01);
    acm.validate().unwrap();
}

#[test]
fn acm_serde_round_trip_is_bit_identical() {
    let ms = memberships();
    let mut cfg = AcmTrainConfig::new(250, 6, 8);
    cfg.jitter = 0.5;
    let acm = ActiveControlModel::train_with(&ms[1], &ms[2], &cfg).unwrap();
    let json = serde_json::to_string(&acm).unwrap();
    let back: ActiveControlModel = serde_json::from_str(&json).unwrap();
    assert_eq!(back, acm);
    let mut r = ChaCha8Rng::seed_from_u64(21);
    for _ in 0..2000 {
        let v = uni(&mut r, -20.0, 90.0);
        let x = state_at_speed(&mut r, v);
        assert_eq!(acm.alpha(&x).to_bits(), back.alpha(&x).to_bits());
    }
    // tampered files are refused
    let mut data: AcmData = acm.clone().into();
    data.inputs = vec![NX];
    assert!(
        serde_json::from_str::<ActiveControlModel>(&serde_json::to_string(&data).unwrap()).is_err()
    );
    let mut data: AcmData = acm.clone().into();
    data.scale = vec![0.0];
    assert!(
        serde_json::from_str::<ActiveControlModel>(&serde_json::to_string(&data).unwrap()).is_err()
    );
    let mut data: AcmData = acm.into();
    data.offset.push(1.0);
    assert!(ActiveControlModel::try_from(data).is_err());
}

#[test]
fn acm_training_rejects_bad_options() {
    let ms = memberships();
    assert!(ActiveControlModel::train(&ms[0], &ms[1], 5, 6, 0).is_err());
    assert!(ActiveControlModel::train(&ms[0], &ms[1], 100, 0, 0).is_err());
    let mut cfg = AcmTrainConfig::new(100, 4, 0);
    cfg.extension = f64::NAN;
    assert!(ActiveControlModel::train_with(&ms[0], &ms[1], &cfg).is_err());
    let mut cfg = AcmTrainConfig::new(100, 4, 0);
    cfg.lambda_online = 1.5;
    assert!(ActiveControlModel::train_with(&ms[0], &ms[1], &cfg).is_err());
    let flat = ModeMembership::new(State::zeros(), State::zeros()).unwrap();
    assert!(ActiveControlModel::train(&flat, &flat, 100, 4, 0).is_err());
}

// ---------------------------------------------------------------------------------------
// Mode transition controller
// ---------------------------------------------------------------------------------------

fn mtc_with_one_acm() -> (
    ModeTransitionController,
    ActiveControlModel,
    Vec<LocalController>,
) {
    let ms = memberships();
    let cs = local_controllers(42);
    let acm = ActiveControlModel::train(&ms[0], &ms[1], 300, 7, 6).unwrap();
    let modes: Vec<_> = cs.iter().cloned().zip(ms).collect();
    let mtc =
        ModeTransitionController::new(modes, vec![("hover".into(), "fwd20".into(), acm.clone())])
            .unwrap();
    (mtc, acm, cs)
}

#[test]
fn mtc_output_is_the_local_blend_or_fallback_law() {
    let (mut mtc, acm, cs) = mtc_with_one_acm();
    let ms = memberships();
    assert_eq!(mtc.code_labels(), code_labels(&NAMES));
    let mut r = ChaCha8Rng::seed_from_u64(5);
    let (mut n_mode, mut n_blend, mut n_fallback) = (0, 0, 0);
    for _ in 0..4000 {
        let v = uni(&mut r, -15.0, 75.0);
        let x = state_at_speed(&mut r, v);
        let xd = setpoint_near(&mut r, &x);
        let mut u = Input::zeros();
        let out = mtc.compute(&x, &xd, &mut u);
        // independent selection from μ computed from the definition
        let mu: Vec<f64> = ms.iter().map(|m| mu_direct(m, &x)).collect();
        let mut order = [0usize, 1, 2];
        order.sort_by(|&a, &b| mu[b].total_cmp(&mu[a]));
        let local = |l: usize| {
            let mut ul = Input::zeros();
            assert_eq!(cs[l].compute(&x, &xd, &mut ul), ControlStatus::Ok);
            ul
        };
        if mu[order[0]] >= 0.5 {
            n_mode += 1;
            let l = order[0];
            assert_eq!(out.active, Active::Mode(l));
            assert_eq!(out.code, l);
            assert!(out.alpha.is_nan());
            assert_eq!(out.status, MtcStatus::Ok);
            assert_eq!(u, local(l));
        } else {
            let (i, j) = (order[0].min(order[1]), order[0].max(order[1]));
            assert_eq!(j, i + 1, "neighbours by speed");
            let code = 3 + pair_index(3, i, j).unwrap();
            assert_eq!(out.code, code);
            assert!(
                matches!(out.active, Active::Transition { i: ai, j: aj, .. } if (ai, aj) == (i, j))
            );
            if (i, j) == (0, 1) {
                n_blend += 1;
                let a = acm.alpha(&x);
                assert!((0.0..=1.0).contains(&a));
                assert_eq!(out.alpha.to_bits(), a.to_bits());
                assert_eq!(out.status, MtcStatus::Ok);
                let (ui, uj) = (local(0), local(1));
                for k in 0..5 {
                    let want = ui[k] * (1.0 - a) + uj[k] * a;
                    assert_eq!(u[k].to_bits(), want.to_bits(), "component {k}");
                }
            } else {
                n_fallback += 1;
                let dom = order[0];
                assert_eq!(out.status, MtcStatus::Unconfigured);
                assert_eq!(u, local(dom));
                assert_eq!(out.alpha, if dom == j { 1.0 } else { 0.0 });
            }
        }
    }
    assert!(
        n_mode > 100 && n_blend > 100 && n_fallback > 100,
        "{n_mode} {n_blend} {n_fallback}"
    );
    let c = mtc.counters();
    assert_eq!(c.steps, 4000);
    assert_eq!(c.blended_steps, n_blend);
    assert_eq!(c.unconfigured_steps, n_fallback);
    assert_eq!(c.non_finite_steps, 0);
    assert!(mtc.manager().unconfigured_events() > 0);
}

#[test]
fn mtc_blend_is_smooth_inside_the_transition_and_jumps_by_the_ratio_at_its_edges() {
    // Slow acceleration hover → fwd20. Inside the transition α follows the membership ratio
    // smoothly; at the edges of the regions μ ≥ 0.5 the manager switches between the local
    // controller and the blend, and the blend there is not pure: with equal σ and
    // half-width gap/3, μ_0 = ½ (e_0 = ln 2) where e_1 = 4 ln 2, so α = 1/(1 + 2³) = 1/9 on
    // entry and 8/9 on exit (a property of SPEC §6's manager + targets, not of the net).
    let (mut mtc, _, cs) = mtc_with_one_acm();
    let ms = memberships();
    let xd = ms[1].m;
    let n = 4000;
    let mut prev: Option<(Input, MtcOutput)> = None;
    let (mut max_inside, mut entries, mut exits): (f64, usize, usize) = (0.0, 0, 0);
    for k in 0..=n {
        let t = k as f64 / n as f64;
        let x = ms[0].m + (ms[1].m - ms[0].m) * t;
        let mut u = Input::zeros();
        let out = mtc.compute(&x, &xd, &mut u);
        assert_eq!(out.status, MtcStatus::Ok);
        if let Some((pu, po)) = prev {
            match (po.active, out.active) {
                (Active::Mode(0), Active::Transition { .. }) => {
                    entries += 1;
                    assert!(
                        (out.alpha - 1.0 / 9.0).abs() < 0.02,
                        "entry α {}",
                        out.alpha
                    );
                }
                (Active::Transition { .. }, Active::Mode(1)) => {
                    exits += 1;
                    assert!((po.alpha - 8.0 / 9.0).abs() < 0.02, "exit α {}", po.alpha);
                }
                (a, b) if active_code(3, &a) == active_code(3, &b) => {
                    max_inside = max_inside.max((u - pu).amax())
                }
                (a, b) => panic!("unexpected switch {a:?} -> {b:?}"),
            }
        }
        prev = Some((u, out));
        if k == 0 || k == n {
            let mut ul = Input::zeros();
            let _ = cs[if k == 0 { 0 } else { 1 }].compute(&x, &xd, &mut ul);
            assert_eq!(u, ul);
        }
    }
    assert_eq!((entries, exits), (1, 1));
    // per step (1/4000 of the way) the blend moves by a small fraction of the two laws' gap
    let x_mid = (ms[0].m + ms[1].m) * 0.5;
    let (mut u0, mut u1) = (Input::zeros(), Input::zeros());
    let _ = cs[0].compute(&x_mid, &xd, &mut u0);
    let _ = cs[1].compute(&x_mid, &xd, &mut u1);
    let gap = (u1 - u0).amax();
    assert!(
        max_inside < 0.01 * gap,
        "max step {max_inside} vs gap {gap}"
    );
}

#[test]
fn mtc_non_finite_inputs_hold_the_last_trim() {
    let (mut mtc, _, cs) = mtc_with_one_acm();
    let ms = memberships();
    let mut u = Input::zeros();
    let x = ms[2].m;
    let out = mtc.compute(&x, &x, &mut u);
    assert_eq!(out.active, Active::Mode(2));
    for bad in [f64::NAN, f64::INFINITY] {
        let mut xb = x;
        xb[ix::THETA] = bad;
        let out = mtc.compute(&xb, &x, &mut u);
        assert_eq!(out.status, MtcStatus::NonFinite);
        assert_eq!(out.code, 2);
        assert_eq!(u, cs[2].u_trim);
        let out = mtc.compute(&x, &xb, &mut u);
        assert_eq!(out.status, MtcStatus::NonFinite);
        assert_eq!(u, cs[2].u_trim);
    }
    // in a transition the last mode is the higher-μ one
    let mut xt = ms[0].m;
    xt[ix::VX] = 12.0; // nearer fwd20
    let out = mtc.compute(&xt, &xt, &mut u);
    assert!(matches!(out.active, Active::Transition { dominant: 1, .. }));
    xt[ix::VX] = f64::NAN;
    let out = mtc.compute(&xt, &xt, &mut u);
    assert_eq!(out.status, MtcStatus::NonFinite);
    assert_eq!(out.code, 3);
    assert_eq!(u, cs[1].u_trim);
    // absurd but finite states never give a non-finite u
    let mut r = ChaCha8Rng::seed_from_u64(3);
    for _ in 0..10_000 {
        let x = State::from_fn(|_, _| uni(&mut r, -1e6, 1e6));
        let xd = State::from_fn(|_, _| uni(&mut r, -1e6, 1e6));
        let out = mtc.compute(&x, &xd, &mut u);
        assert!(all_finite(&u));
        assert!(out.status != MtcStatus::NonFinite);
        if let Active::Transition { i: 0, j: 1, .. } = out.active {
            assert!((0.0..=1.0).contains(&out.alpha));
        }
    }
    assert_eq!(mtc.counters().non_finite_steps, 5);
}

#[test]
fn mtc_construction_checks_the_acms() {
    let ms = memberships();
    let cs = local_controllers(1);
    let modes = || -> Vec<(LocalController, ModeMembership)> {
        cs.iter().cloned().zip(ms.clone()).collect()
    };
    let acm01 = ActiveControlModel::train(&ms[0], &ms[1], 100, 4, 0).unwrap();
    let acm10 = ActiveControlModel::train(&ms[1], &ms[0], 100, 4, 0).unwrap();
    // reversed order
    assert!(ModeTransitionController::new(
        modes(),
        vec![("fwd20".into(), "hover".into(), acm10.clone())]
    )
    .is_err());
    // trained for other memberships
    assert!(
        ModeTransitionController::new(modes(), vec![("hover".into(), "fwd20".into(), acm10)])
            .is_err()
    );
    assert!(ModeTransitionController::new(
        modes(),
        vec![("fwd20".into(), "fwd50".into(), acm01.clone())]
    )
    .is_err());
    // unknown and duplicate
    assert!(ModeTransitionController::new(
        modes(),
        vec![("hover".into(), "cruise".into(), acm01.clone())]
    )
    .is_err());
    assert!(ModeTransitionController::new(
        modes(),
        vec![
            ("hover".into(), "fwd20".into(), acm01.clone()),
            ("hover".into(), "fwd20".into(), acm01.clone())
        ]
    )
    .is_err());
    // the training constructor accepts either order and trains in mode order
    let cfg = AcmTrainConfig::new(100, 4, 0);
    let mtc =
        ModeTransitionController::train(modes(), &[("fwd50", "fwd20"), ("hover", "fwd20")], &cfg)
            .unwrap();
    assert!(mtc.acm(0, 1).is_some() && mtc.acm(1, 2).is_some() && mtc.acm(0, 2).is_none());
    assert_eq!(mtc.acm(1, 2).unwrap().mode_i(), &ms[1]);
    assert!(mtc.manager().is_configured(2, 1));
    assert_eq!(mtc.acm(0, 1).unwrap(), &acm01);
}

// ---------------------------------------------------------------------------------------
// Gain schedule
// ---------------------------------------------------------------------------------------

#[test]
fn gain_schedule_equals_designs_and_interpolates_between() {
    let cs = local_controllers(77);
    // constructor order fwd50, hover, fwd20: codes refer to it
    let given = vec![cs[2].clone(), cs[0].clone(), cs[1].clone()];
    let mut gs = GainScheduledController::new(given.clone()).unwrap();
    let speeds: Vec<f64> = gs.designs().iter().map(|d| d.x_trim[ix::VX]).collect();
    assert_eq!(speeds, vec![0.0, 20.0, 50.0]);
    let code_of = |sorted: usize| [1usize, 2, 0][sorted];
    let mut r = ChaCha8Rng::seed_from_u64(8);
    // at each design speed (and clamped beyond the ends): that design exactly
    for (sorted, v) in [(0, 0.0), (1, 20.0), (2, 50.0), (0, -30.0), (2, 90.0)] {
        for _ in 0..50 {
            let x = state_at_speed(&mut r, v);
            let xd = setpoint_near(&mut r, &x);
            let (mut u, mut ul) = (Input::zeros(), Input::zeros());
            let (code, st) = gs.compute(&x, &xd, &mut u);
            assert_eq!(st, ControlStatus::Ok);
            assert_eq!(code, code_of(sorted));
            let _ = cs[sorted].compute(&x, &xd, &mut ul);
            // the heading transform rounds v by an ulp: exact design only at exact speeds
            let vx = membership_vector(&x)[ix::VX];
            if vx == v || !(0.0..=50.0).contains(&v) {
                assert_eq!(u, ul);
            } else {
                assert!((u - ul).amax() < 1e-9 * (1.0 + ul.amax()));
            }
        }
        let s = gs.schedule(v);
        assert_eq!(
            (s.k, s.u_trim, s.x_trim),
            (cs[sorted].k, cs[sorted].u_trim, cs[sorted].x_trim)
        );
    }
    // midpoints and random speeds against a hand interpolation
    for _ in 0..400 {
        let (lo, hi, v) = match r.random_range(0..3) {
            0 => (0, 1, 10.0),
            1 => (1, 2, 35.0),
            _ => {
                let v = uni(&mut r, 0.0, 50.0);
                if v < 20.0 {
                    (0, 1, v)
                } else {
                    (1, 2, v)
                }
            }
        };
        let w = (v - speeds[lo]) / (speeds[hi] - speeds[lo]);
        let k = cs[lo].k * (1.0 - w) + cs[hi].k * w;
        let ut = cs[lo].u_trim * (1.0 - w) + cs[hi].u_trim * w;
        let xt = cs[lo].x_trim * (1.0 - w) + cs[hi].x_trim * w;
        let s = gs.schedule(v);
        assert!(
            (s.k - k).amax() < 1e-14
                && (s.u_trim - ut).amax() < 1e-14
                && (s.x_trim - xt).amax() < 1e-12
        );
        assert_eq!((s.lower, s.upper), (code_of(lo), code_of(hi)));
        let x = state_at_speed(&mut r, v);
        let xd = setpoint_near(&mut r, &x);
        let mut u = Input::zeros();
        let (code, st) = gs.compute(&x, &xd, &mut u);
        assert_eq!(st, ControlStatus::Ok);
        // nearest by the speed the controller sees (the heading transform rounds it)
        let wv = (membership_vector(&x)[ix::VX] - speeds[lo]) / (speeds[hi] - speeds[lo]);
        assert_eq!(code, code_of(if wv <= 0.5 { lo } else { hi }));
        // the same law from scratch: e in the heading frame, interpolated gain and trim
        let (c, sn) = (x[ix::PSI].cos(), x[ix::PSI].sin());
        let mut e = xd - x;
        let (ex, ey, evx, evy) = (e[ix::X], e[ix::Y], e[ix::VX], e[ix::VY]);
        e[ix::X] = c * ex + sn * ey;
        e[ix::Y] = -sn * ex + c * ey;
        e[ix::VX] = c * evx + sn * evy;
        e[ix::VY] = -sn * evx + c * evy;
        e[ix::PSI] = wrap_pi(xd[ix::PSI] - x[ix::PSI]);
        let want = k * e + ut;
        assert!(
            (u - want).amax() < 1e-9 * (1.0 + want.amax()),
            "{u} vs {want}"
        );
    }
    // non-finite: trim of the scheduled (or slowest) design
    let mut u = Input::zeros();
    let x = State::from_element(f64::NAN);
    assert_eq!(gs.compute(&x, &x, &mut u), (1, ControlStatus::NonFinite));
    assert_eq!(u, cs[0].u_trim);
    let x = state_at_speed(&mut r, 50.0);
    let mut xd = x;
    xd[ix::Z] = f64::NAN;
    assert_eq!(gs.compute(&x, &xd, &mut u).1, ControlStatus::NonFinite);
    assert!((u - cs[2].u_trim).amax() < 1e-12);
    // duplicate speeds and empty sets are refused
    assert!(GainScheduledController::new(vec![cs[0].clone(), cs[0].clone()]).is_err());
    assert!(GainScheduledController::new(vec![]).is_err());
}

/// The same slow acceleration as above with the ACM's edge band: entering and leaving the
/// transition steps no actuator (α is exactly 0 / 1 at the edges), with and without an
/// adapted ACM and with a residual; without the band (above) the step is α = 1/9 of the gap.
#[test]
fn shaped_blend_is_continuous_at_the_transition_edges() {
    for variant in 0..3 {
        let (_, mut acm, cs) = mtc_with_one_acm();
        acm.set_edge_band(0.15).unwrap();
        if variant >= 1 {
            // an "adapted" ACM far from its training targets
            let mut z = memberships()[0].m;
            for k in 0..200 {
                z[ix::VX] = 6.0 + 8.0 * (k as f64 / 200.0);
                let _ = acm.rls_update_vector(&z, 0.9);
            }
        }
        let ms = memberships();
        let modes: Vec<_> = cs.iter().cloned().zip(ms.clone()).collect();
        let mut mtc = ModeTransitionController::new(
            modes,
            vec![("hover".into(), "fwd20".into(), acm.clone())],
        )
        .unwrap();
        let xd = ms[1].m;
        let n = 20000;
        let mut prev: Option<Input> = None;
        let mut worst: f64 = 0.0;
        let mut entered = false;
        for k in 0..=n {
            let t = k as f64 / n as f64;
            let x = ms[0].m + (ms[1].m - ms[0].m) * t;
            if variant == 2 {
                mtc.set_residual(0, 1, &Input::from_element(0.01));
            }
            let mut u = Input::zeros();
            let out = mtc.compute(&x, &xd, &mut u);
            if matches!(out.active, Active::Transition { .. }) {
                entered = true;
            }
            if let Some(pu) = prev {
                worst = worst.max((u - pu).amax());
            }
            prev = Some(u);
        }
        assert!(entered);
        let x_mid = (ms[0].m + ms[1].m) * 0.5;
        let (mut u0, mut u1) = (Input::zeros(), Input::zeros());
        let _ = cs[0].compute(&x_mid, &xd, &mut u0);
        let _ = cs[1].compute(&x_mid, &xd, &mut u1);
        let gap = (u1 - u0).amax();
        // steps of 1/20000 of the way: a continuous law moves by a tiny fraction of the gap
        assert!(
            worst < 0.003 * gap + 1e-4,
            "variant {variant}: max step {worst} vs gap {gap}"
        );
    }
    // shape_alpha itself: exactly 0 and 1 at the edges, α in the middle, zero band = identity
    let (_, mut acm, _) = mtc_with_one_acm();
    assert_eq!(acm.shape_alpha(0.37, 0.5, 0.1), 0.37);
    acm.set_edge_band(0.2).unwrap();
    assert_eq!(acm.shape_alpha(0.3, 0.5, 0.05), 0.0);
    assert_eq!(acm.shape_alpha(0.7, 0.05, 0.5), 1.0);
    assert_eq!(acm.shape_alpha(0.42, 0.2, 0.2), 0.42);
    assert_eq!(acm.edge_weight(0.5, 0.1), 0.0);
    assert!(acm.set_edge_band(f64::NAN).is_err() && acm.set_edge_band(0.5).is_err());
}

/// Integral action: one ξ shared across a mode switch (the integrator is not reset), the
/// law `K e + K_I ξ + u_trim` against its definition, and conditional integration while a
/// command is outside the actuator limits.
#[test]
fn integrator_is_shared_bumpless_and_holds_at_saturation() {
    let ms = memberships();
    let mut cs = local_controllers(42);
    for (l, c) in cs.iter_mut().enumerate() {
        c.k_i = MatKi::from_fn(|r, col| 0.01 * (1 + l + r + col) as f64);
    }
    let cfg = crate::control::IntegratorConfig {
        dt_s: 0.02,
        xi_limit: [50.0, 50.0, 50.0, 2.0],
        u_min: [-10.0; 5],
        u_max: [10.0; 5],
    };
    let modes: Vec<_> = cs.iter().cloned().zip(ms.clone()).collect();
    let mut mtc = ModeTransitionController::new(modes, vec![]).unwrap();
    mtc.set_integrator(Integrator::new(cfg.clone()).unwrap());
    let mut xi = VecXi::zeros();
    let mut xd = ms[0].m;
    xd[ix::X] = 3.0;
    xd[ix::PSI] = 0.1;
    for k in 0..400 {
        // from hover speed to fwd20 speed: the selection changes on the way
        let mut x = ms[0].m + (ms[1].m - ms[0].m) * (k as f64 / 400.0);
        x[ix::Z] = 0.5;
        let mut u = Input::zeros();
        let out = mtc.compute(&x, &xd, &mut u);
        let e = tracking_error(&x, &xd);
        let l = match out.active {
            Active::Mode(l) => l,
            Active::Transition { dominant, .. } => dominant,
        };
        let want = cs[l].k * e + cs[l].k_i * xi + cs[l].u_trim;
        assert!((u - want).amax() < 1e-12, "step {k}");
        for (c, &r) in crate::control::XI_ROWS.iter().enumerate() {
            xi[c] += 0.02 * e[r];
        }
        assert!((mtc.integrator().unwrap().xi() - xi).amax() < 1e-12);
    }
    // anti-windup: a command outside the limits holds ξ
    let mut int = Integrator::new(cfg).unwrap();
    let mut e = State::zeros();
    e[ix::X] = 1.0;
    int.update(&e, &Input::from_element(11.0));
    assert_eq!(int.xi()[0], 0.0);
    assert_eq!(int.held_steps(), 1);
    int.update(&e, &Input::zeros());
    assert!((int.xi()[0] - 0.02).abs() < 1e-15);
    // and the clamp
    for _ in 0..10_000 {
        int.update(&e, &Input::zeros());
    }
    assert_eq!(int.xi()[0], 50.0);
}
