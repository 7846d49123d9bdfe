//! Tests of the adaptation mechanism: APM one-step prediction on held-out plant data, APM
//! linearization against the plant's own (finite differences + ZOH by the matrix
//! exponential), α against an independent KKT solution of the LQ problem, guards, switches.
//! The trim is the small test-only Newton solver of `plant_tests.rs`.

use super::*;
use crate::control::ActiveControlModel;

use crate::adaptation::*;
use crate::control::ModeMembership;
use crate::plant::vehicle::VehicleParams;
use crate::plant::wind::WindModel;
use crate::plant::PlantConfig;
use crate::plant::SimulatedVehicle;
use crate::state::Vec3;
use nalgebra::{DMatrix, DVector, SVector};
use std::sync::OnceLock;

type V7 = SVector<f64, 7>;
const DT_S: f64 = 0.02;

fn rmax() -> Helicopter {
    Helicopter::new(VehicleParams::builtin("rmax").unwrap())
}

fn trim_state(heli: &Helicopter, z: &V7, speed: f64) -> (State, Input) {
    let mut x = State::zeros();
    x[ix::Z] = -100.0;
    x[ix::PHI] = z[0];
    x[ix::THETA] = z[1];
    x[ix::VX] = speed;
    x[ix::RPM] = heli.nominal_rpm();
    (x, Input::new(z[2], z[3], z[4], z[5], z[6]))
}

fn trim_residual(heli: &Helicopter, z: &V7, speed: f64) -> V7 {
    let (x, u) = trim_state(heli, z, speed);
    let d = heli.derivatives(&x, &u, &Vec3::zeros());
    V7::from_column_slice(&[
        d[ix::VX],
        d[ix::VY],
        d[ix::VZ],
        d[ix::PHI_DOT],
        d[ix::THETA_DOT],
        d[ix::PSI_DOT],
        d[ix::RPM] / 100.0,
    ])
}

/// Level flight at `speed` ft/s, heading 0.
fn trim(heli: &Helicopter, speed: f64) -> (State, Input) {
    let mut z = V7::from_column_slice(&[0.0, 0.0, 0.6, 0.15, 0.0, 0.0, 0.15]);
    for _ in 0..60 {
        let r = trim_residual(heli, &z, speed);
        if r.norm() < 1e-11 {
            break;
        }
        let mut j = SMatrix::<f64, 7, 7>::zeros();
        for k in 0..7 {
            let h = 1e-6;
            let (mut zp, mut zm) = (z, z);
            zp[k] += h;
            zm[k] -= h;
            j.set_column(
                k,
                &((trim_residual(heli, &zp, speed) - trim_residual(heli, &zm, speed)) / (2.0 * h)),
            );
        }
        z += j.lu().solve(&(-trim_residual(heli, &z, speed))).unwrap();
    }
    assert!(trim_residual(heli, &z, speed).norm() < 1e-9);
    trim_state(heli, &z, speed)
}

struct Fixture {
    heli: Helicopter,
    trims: [(State, Input); 3], // hover, fwd20, fwd50
    apm: [ActivePlantModel; 2], // hover~fwd20, fwd20~fwd50
}

const TRAIN_SAMPLES: usize = 3000;
const N_RULES: usize = 6;

fn fixture() -> &'static Fixture {
    static F: OnceLock<Fixture> = OnceLock::new();
    F.get_or_init(|| {
        let heli = rmax();
        let trims = [trim(&heli, 0.0), trim(&heli, 20.0), trim(&heli, 50.0)];
        let a0 = ActivePlantModel::pretrain(&heli, &trims[0..2], DT_S, TRAIN_SAMPLES, N_RULES, 11)
            .unwrap();
        let a1 = ActivePlantModel::pretrain(&heli, &trims[1..3], DT_S, TRAIN_SAMPLES, N_RULES, 12)
            .unwrap();
        Fixture {
            heli,
            trims,
            apm: [a0, a1],
        }
    })
}

// ---------------------------------------------------------------------------------------
// APM
// ---------------------------------------------------------------------------------------

/// Held-out figure: relative one-step error (each increment element weighted by its RMS),
/// on fresh perturbed data (other seed) and on the unperturbed transition.
#[test]
fn apm_predicts_held_out_plant_data() {
    let f = fixture();
    for (p, apm) in f.apm.iter().enumerate() {
        let trims = &f.trims[p..p + 2];
        let held = generate_plant_data(
            &f.heli,
            trims,
            DT_S,
            600,
            1000 + p as u64,
            &PerturbationConfig::default(),
        )
        .unwrap();
        let e_held = apm.relative_error(&held);
        let calm = PerturbationConfig {
            state_amplitude: State::zeros(),
            input_amplitude: Input::zeros(),
            ..Default::default()
        };
        let along = generate_plant_data(&f.heli, trims, DT_S, 200, 2000 + p as u64, &calm).unwrap();
        let e_along = apm.relative_error(&along);
        // plain (unweighted) norm too: ‖Δ̂ − Δ‖ / ‖Δ‖ over the set, via predict() in NED
        let (mut en, mut dn) = (0.0, 0.0);
        for s in &held {
            let xp = apm.predict(&s.x, &s.u);
            let mut e = xp - s.x_next;
            e[ix::PSI] = wrap_pi(e[ix::PSI]);
            let mut d = s.x_next - s.x;
            d[ix::PSI] = wrap_pi(d[ix::PSI]);
            en += e.norm_squared();
            dn += d.norm_squared();
        }
        let e_plain = (en / dn).sqrt();
        // per element: RMS error / RMS increment (where the remaining error sits)
        let mut per = State::zeros();
        for k in 0..NX {
            let (mut a, mut b) = (0.0, 0.0);
            for s in &held {
                let mut d = State::zeros();
                let _ = apm.increment(&s.x, &s.u, &mut d);
                let t = tracking_error(&s.x, &s.x_next);
                a += (d[k] - t[k]).powi(2);
                b += t[k].powi(2);
            }
            per[k] = (a / b).sqrt();
        }
        eprintln!("APM {p}: per-element relative error {:.3?}", per.as_slice());
        eprintln!(
            "APM {p}: training {:.4}, held-out {e_held:.4}, along transition {e_along:.4}, plain-norm held-out {e_plain:.2e}",
            apm.training_error()
        );
        assert!(e_held < 0.06, "APM {p}: held-out relative error {e_held}");
        assert!(
            e_along < 0.06,
            "APM {p}: along-transition relative error {e_along}"
        );
        assert!(
            e_plain < 0.05,
            "APM {p}: plain-norm relative error {e_plain}"
        );
        // (a model predicting Δ = 0 scores 1.0: the figure is not vacuous)
    }
}

/// The plant's own linearization: central differences of `derivatives` (13 + 5 columns),
/// ZOH-discretized with the exponential of the augmented 18×18 matrix.
fn plant_zoh(heli: &Helicopter, x: &State, u: &Input, dt_s: f64) -> (MatA, MatB) {
    let w = Vec3::zeros();
    let mut m = SMatrix::<f64, 18, 18>::zeros();
    for j in 0..NX {
        let h = 1e-6 * x[j].abs().max(1.0);
        let (mut xp, mut xm) = (*x, *x);
        xp[j] += h;
        xm[j] -= h;
        let col = (heli.derivatives(&xp, u, &w) - heli.derivatives(&xm, u, &w)) / (2.0 * h);
        m.fixed_view_mut::<NX, 1>(0, j).copy_from(&col);
    }
    for j in 0..NU {
        let h = 1e-6;
        let (mut up, mut um) = (*u, *u);
        up[j] += h;
        um[j] -= h;
        let col = (heli.derivatives(x, &up, &w) - heli.derivatives(x, &um, &w)) / (2.0 * h);
        m.fixed_view_mut::<NX, 1>(0, NX + j).copy_from(&col);
    }
    let e = (m * dt_s).exp();
    (
        e.fixed_view::<NX, NX>(0, 0).into_owned(),
        e.fixed_view::<NX, NU>(0, NX).into_owned(),
    )
}

/// Relative Frobenius error of `a` against `b` after scaling rows by `row` and columns by
/// `col` (dimensionless: a typical perturbation's share of a typical increment), over the rows
/// in `rows`.
fn scaled_rel<const C: usize>(
    a: &SMatrix<f64, NX, C>,
    b: &SMatrix<f64, NX, C>,
    row: &State,
    col: &SVector<f64, C>,
    rows: std::ops::Range<usize>,
) -> f64 {
    let (mut e, mut n) = (0.0, 0.0);
    for i in rows {
        for j in 0..C {
            let s = col[j] / row[i];
            e += ((a[(i, j)] - b[(i, j)]) * s).powi(2);
            n += (b[(i, j)] * s).powi(2);
        }
    }
    (e / n).sqrt()
}

#[test]
fn apm_linearization_matches_plant_near_the_modes() {
    let f = fixture();
    let pert = PerturbationConfig::default();
    let mut sx = pert.state_amplitude;
    sx[ix::X] = 1.0;
    sx[ix::Y] = 1.0;
    sx[ix::PSI] = 0.05;
    let su = pert.input_amplitude;
    let mut worst = [0.0f64; 4];
    for (p, apm) in f.apm.iter().enumerate() {
        for end in [p, p + 1] {
            let (x, u) = f.trims[end];
            let (phi_p, gam_p) = plant_zoh(&f.heli, &x, &u, DT_S);
            let (mut phi, mut gam, mut fs) = (MatA::zeros(), MatB::zeros(), State::zeros());
            assert_eq!(
                apm.linearize(&x, &u, &mut phi, &mut gam, &mut fs),
                ApmStatus::Ok
            );
            let id = MatA::identity();
            let row = apm.delta_rms();
            let e_phi = scaled_rel(&(phi - id), &(phi_p - id), row, &sx, 0..NX);
            let e_gam = scaled_rel(&gam, &gam_p, row, &su, 0..NX);
            // the dynamic rows only (accelerations, rpm): kinematics (Δpos ≈ v dt) are easy
            let e_phi_dyn = scaled_rel(&(phi - id), &(phi_p - id), row, &sx, ix::VX..NX);
            let e_gam_dyn = scaled_rel(&gam, &gam_p, row, &su, ix::VX..NX);
            eprintln!(
                "APM {p} at trim {end}: Φ−I rel {e_phi:.3} (dynamic rows {e_phi_dyn:.3}), Γ rel {e_gam:.3} (dynamic rows {e_gam_dyn:.3})"
            );
            for (w, e) in worst.iter_mut().zip([e_phi, e_phi_dyn, e_gam, e_gam_dyn]) {
                *w = w.max(e);
            }
            // f* agrees with the plant's one-step prediction from the trim
            let mut veh = SimulatedVehicle::new(
                f.heli.clone(),
                x,
                u,
                WindModel::calm(),
                PlantConfig::default(),
            );
            let _ = veh.step(&u, DT_S);
            let truth = tracking_error(&x, veh.state());
            let e_f = ((fs - membership_vector(&x)) - truth)
                .component_div(row)
                .norm()
                / (NX as f64).sqrt();
            assert!(e_f < 0.05, "APM {p} trim {end}: f* error {e_f}");
        }
    }
    eprintln!(
        "worst: Φ−I {:.3} (dyn {:.3}), Γ {:.3} (dyn {:.3})",
        worst[0], worst[1], worst[2], worst[3]
    );
    assert!(
        worst[0] < 0.10 && worst[1] < 0.25,
        "Φ disagreement {worst:?}"
    );
    assert!(
        worst[2] < 0.10 && worst[3] < 0.25,
        "Γ disagreement {worst:?}"
    );
}

/// The ψ column that invariance implies: compare the APM's Φ column ψ with central
/// differences of the APM's own NED prediction w.r.t. heading (independent of the chain
/// rule in `linearize`), at a heading-frame state with a sideslip.
#[test]
fn apm_heading_column_matches_its_own_finite_difference() {
    let f = fixture();
    let apm = &f.apm[1];
    let (mut x, u) = f.trims[1];
    x[ix::VY] = 2.0;
    x[ix::VX] = 35.0;
    let (mut phi, mut gam, mut fs) = (MatA::zeros(), MatB::zeros(), State::zeros());
    assert_eq!(
        apm.linearize(&x, &u, &mut phi, &mut gam, &mut fs),
        ApmStatus::Ok
    );
    let h = 1e-6;
    let (mut xp, mut xm) = (x, x);
    xp[ix::PSI] += h;
    xm[ix::PSI] -= h;
    // prediction of the state at ψ ± h, expressed in the frame of x (ψ = 0): NED here
    let fd = (apm.predict(&xp, &u) - apm.predict(&xm, &u)) / (2.0 * h);
    for i in 0..NX {
        let tol = 1e-5 * (1.0 + fd[i].abs());
        assert!(
            (phi[(i, ix::PSI)] - fd[i]).abs() < tol,
            "row {i}: {} vs {}",
            phi[(i, ix::PSI)],
            fd[i]
        );
    }
    // and for the other columns (velocity rows of interest)
    for j in [ix::PHI, ix::THETA, ix::VX, ix::VY, ix::RPM] {
        let hj = 1e-6 * x[j].abs().max(1.0);
        let (mut xp, mut xm) = (x, x);
        xp[j] += hj;
        xm[j] -= hj;
        let fd = (apm.predict(&xp, &u) - apm.predict(&xm, &u)) / (2.0 * hj);
        for i in 0..NX {
            let tol = 1e-5 * (1.0 + fd[i].abs());
            assert!(
                (phi[(i, j)] - fd[i]).abs() < tol,
                "({i},{j}): {} vs {}",
                phi[(i, j)],
                fd[i]
            );
        }
    }
}

#[test]
fn apm_is_heading_and_position_invariant_and_round_trips() {
    let f = fixture();
    let apm = &f.apm[0];
    let (x0, u) = f.trims[1];
    let mut d0 = State::zeros();
    assert_eq!(apm.increment(&x0, &u, &mut d0), ApmStatus::Ok);
    for (psi, px) in [(1.0, 300.0), (-3.0, -50.0), (std::f64::consts::PI, 7.0)] {
        let mut x = heading_to_ned(&x0, psi);
        x[ix::X] += px;
        let mut d = State::zeros();
        assert_eq!(apm.increment(&x, &u, &mut d), ApmStatus::Ok);
        assert!((d - d0).amax() < 1e-9 * (1.0 + d0.amax()), "psi {psi}");
    }
    let json = serde_json::to_string(apm).unwrap();
    let back: ActivePlantModel = serde_json::from_str(&json).unwrap();
    assert_eq!(&back, apm);
    let mut d = State::zeros();
    assert_eq!(back.increment(&x0, &u, &mut d), ApmStatus::Ok);
    assert!(d
        .iter()
        .zip(d0.iter())
        .all(|(a, b)| a.to_bits() == b.to_bits()));
    // non-finite input: status, no panic, outputs untouched
    let mut bad = x0;
    bad[ix::THETA] = f64::NAN;
    let mut keep = State::from_element(7.0);
    assert_eq!(
        apm.increment(&bad, &u, &mut keep),
        ApmStatus::NonFiniteInput
    );
    assert_eq!(keep, State::from_element(7.0));
    assert!(apm.predict(&bad, &u).iter().all(|v| v.is_nan()));
}

#[test]
fn pretrain_is_deterministic_and_plant_adaptation_learns() {
    let f = fixture();
    let a = ActivePlantModel::pretrain(&f.heli, &f.trims[0..2], DT_S, 300, 3, 5).unwrap();
    let b = ActivePlantModel::pretrain(&f.heli, &f.trims[0..2], DT_S, 300, 3, 5).unwrap();
    assert_eq!(
        serde_json::to_string(&a).unwrap(),
        serde_json::to_string(&b).unwrap()
    );
    let c = ActivePlantModel::pretrain(&f.heli, &f.trims[0..2], DT_S, 300, 3, 6).unwrap();
    assert_ne!(
        serde_json::to_string(&a).unwrap(),
        serde_json::to_string(&c).unwrap()
    );
    // a heavier vehicle: on-line RLS reduces the running error; with plant adaptation off
    // the model is kept bit for bit
    let heavy = Helicopter::new(
        VehicleParams::builtin("rmax")
            .unwrap()
            .with_weight_lb(240.0)
            .unwrap(),
    );
    let data = generate_plant_data(
        &heavy,
        &f.trims[0..2],
        DT_S,
        1500,
        77,
        &PerturbationConfig::default(),
    )
    .unwrap();
    let test = generate_plant_data(
        &heavy,
        &f.trims[0..2],
        DT_S,
        300,
        78,
        &PerturbationConfig::default(),
    )
    .unwrap();
    let mut on = f.apm[0].clone();
    let mut off = f.apm[0].clone();
    let before = on.relative_error(&test);
    let mut ca = ControlAdaptation::new(test_config(1.0)).unwrap();
    for s in &data {
        assert!(
            matches!(ca.plant_step(&mut on, &s.x, &s.u, &s.x_next), PlantUpdate::Updated(st) if st.applied())
        );
    }
    ca.set_plant_adaptation(false);
    for s in &data {
        assert_eq!(
            ca.plant_step(&mut off, &s.x, &s.u, &s.x_next),
            PlantUpdate::Observed
        );
    }
    assert_eq!(off.fnn(), f.apm[0].fnn());
    assert_eq!(off.prediction_samples(), data.len() as u64);
    let after = on.relative_error(&test);
    eprintln!("heavier vehicle: relative error {before:.4} before, {after:.4} after on-line RLS; running error off {:.4}, on {:.4}", off.prediction_error(), on.prediction_error());
    assert!(after < 0.7 * before, "{before} -> {after}");
    assert!(off.prediction_error() > on.prediction_error());
    let mut bad = data[0];
    bad.x_next[ix::VX] = f64::NAN;
    assert_eq!(
        ca.plant_step(&mut off, &bad.x, &bad.u, &bad.x_next),
        PlantUpdate::Rejected
    );
}

// ---------------------------------------------------------------------------------------
// Control adaptation with a known linear model
// ---------------------------------------------------------------------------------------

fn lcg(seed: &mut u64) -> f64 {
    *seed = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    ((*seed >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
}

fn test_config(r_scale: f64) -> AdaptConfig {
    let mut q = MatA::identity();
    q[(ix::RPM, ix::RPM)] = 1e-3;
    let r = SMatrix::<f64, NU, NU>::from_diagonal(&Input::new(1.0, 2.0, 3.0, 4.0, 5.0)) * r_scale;
    let mut c = AdaptConfig::new(q, r, Input::from_element(10.0));
    c.horizon = 6;
    c
}

/// An ACM for a transition along the forward speed (0 → 20 ft/s).
fn acm() -> ActiveControlModel {
    let m0 = State::zeros();
    let mut m1 = State::zeros();
    m1[ix::VX] = 20.0;
    let mut s = State::zeros();
    s[ix::VX] = std::f64::consts::LN_2.sqrt() / (20.0 / 3.0);
    let a = ModeMembership::new(m0, s).unwrap();
    let b = ModeMembership::new(m1, s).unwrap();
    ActiveControlModel::train(&a, &b, 200, 5, 1).unwrap()
}

/// Independent solution: the KKT system of the finite-horizon problem (unknowns Δu(0..N−1),
/// Δx(1..N)), with Δx_d computed by a separate heading rotation.
#[allow(clippy::needless_range_loop)] // block indices, not element iteration
fn kkt_first_input(
    phi: &MatA,
    gamma: &MatB,
    df: &State,
    q: &MatA,
    r: &SMatrix<f64, NU, NU>,
    dxd: &[State],
    n: usize,
) -> Input {
    let nw = n * NU + n * NX;
    let nc = n * NX;
    let ux = |i: usize| i * NU; // Δu(i)
    let xx = |i: usize| n * NU + (i - 1) * NX; // Δx(i), i ≥ 1
    let mut k = DMatrix::<f64>::zeros(nw + nc, nw + nc);
    let mut rhs = DVector::<f64>::zeros(nw + nc);
    for i in 0..n {
        k.view_mut((ux(i), ux(i)), (NU, NU)).copy_from(r);
        if i >= 1 {
            k.view_mut((xx(i), xx(i)), (NX, NX)).copy_from(q);
            rhs.rows_mut(xx(i), NX).copy_from(&(q * dxd[i]));
        }
    }
    for i in 0..n {
        // Δx(i+1) − Φ Δx(i) − Γ Δu(i) = Δf*
        let row = nw + i * NX;
        k.view_mut((row, xx(i + 1)), (NX, NX))
            .copy_from(&MatA::identity());
        if i >= 1 {
            k.view_mut((row, xx(i)), (NX, NX)).copy_from(&(-phi));
        }
        k.view_mut((row, ux(i)), (NX, NU)).copy_from(&(-gamma));
        rhs.rows_mut(row, NX).copy_from(df);
    }
    for a in 0..nc {
        for b in 0..nw {
            k[(b, nw + a)] = k[(nw + a, b)];
        }
    }
    let sol = k.lu().solve(&rhs).unwrap();
    Input::from_fn(|c, _| sol[ux(0) + c])
}

fn rotate_setpoint(x: &State, xd: &State) -> State {
    let psi = x[ix::PSI];
    let (s, c) = psi.sin_cos();
    let mut e = *xd - *x;
    let (ex, ey, evx, evy) = (e[ix::X], e[ix::Y], e[ix::VX], e[ix::VY]);
    e[ix::X] = c * ex + s * ey;
    e[ix::Y] = -s * ex + c * ey;
    e[ix::VX] = c * evx + s * evy;
    e[ix::VY] = -s * evx + c * evy;
    let mut d = (xd[ix::PSI] - psi) % (2.0 * std::f64::consts::PI);
    if d > std::f64::consts::PI {
        d -= 2.0 * std::f64::consts::PI;
    } else if d <= -std::f64::consts::PI {
        d += 2.0 * std::f64::consts::PI;
    }
    e[ix::PSI] = d;
    e
}

struct Case {
    x: State,
    u_prev: Input,
    preview: Vec<State>,
    phi: MatA,
    gamma: MatB,
    f_star: State,
}

fn random_case(seed: &mut u64, n: usize) -> Case {
    let mut phi = MatA::identity();
    for v in phi.iter_mut() {
        *v += 0.05 * lcg(seed);
    }
    let gamma = MatB::from_fn(|_, _| 0.3 * lcg(seed));
    let mut x = State::from_fn(|_, _| lcg(seed));
    x[ix::X] *= 100.0;
    x[ix::Y] *= 100.0;
    x[ix::VX] = 10.0 + 10.0 * lcg(seed);
    x[ix::PSI] = 3.1 * lcg(seed);
    x[ix::RPM] = 850.0;
    let z = membership_vector(&x);
    let f_star = z + State::from_fn(|_, _| 0.1 * lcg(seed));
    let preview = (0..n + 1)
        .map(|_| {
            let mut xd = x + State::from_fn(|_, _| 0.5 * lcg(seed));
            xd[ix::PSI] = wrap_pi(x[ix::PSI] + 3.0 * lcg(seed)); // crosses ±π often
            xd
        })
        .collect();
    Case {
        x,
        u_prev: Input::from_fn(|_, _| 0.1 * lcg(seed)),
        preview,
        phi,
        gamma,
        f_star,
    }
}

#[test]
fn alpha_is_the_optimal_blend_of_a_perfect_linear_model() {
    let mut seed = 42u64;
    for weighted in [false, true] {
        let mut cfg = test_config(0.5);
        if weighted {
            cfg.inner_product = AlphaInnerProduct::RWeighted;
        }
        let w = if weighted { cfg.r } else { SMatrix::identity() };
        let n = cfg.horizon;
        let mut ca = ControlAdaptation::new(cfg.clone()).unwrap();
        let mut model = acm();
        for case_no in 0..60 {
            let c = random_case(&mut seed, n);
            let z = membership_vector(&c.x);
            let dxd: Vec<State> = c
                .preview
                .iter()
                .map(|xd| rotate_setpoint(&c.x, xd))
                .collect();
            let du0 = kkt_first_input(&c.phi, &c.gamma, &(c.f_star - z), &cfg.q, &cfg.r, &dxd, n);
            let u_opt = c.u_prev + du0;
            // constructed: u_opt = u_i + a d + (component ⟂_W d), known optimal a
            let a_true = 1.6 * lcg(&mut seed) + 0.5; // in (−1.1, 2.1): clipping exercised
            let d = Input::from_fn(|_, _| 0.2 * lcg(&mut seed));
            let mut perp = Input::from_fn(|_, _| 0.05 * lcg(&mut seed));
            let wd = w * d;
            perp -= d * (wd.dot(&perp) / wd.dot(&d)); // ⟨perp, d⟩_W = 0
            let u_i = u_opt - d * a_true - perp;
            let u_j = u_i + d;
            let st = ca.step_with_model(
                &c.x, &c.u_prev, &c.preview, &u_i, &u_j, &mut model, &c.phi, &c.gamma, &c.f_star,
            );
            assert!(
                matches!(st, AdaptStatus::Updated(_)),
                "case {case_no}: {st:?}"
            );
            let rec = ca.last();
            assert!(
                (rec.u_star_k - u_opt).amax() < 1e-9 * (1.0 + u_opt.amax()),
                "u*(k) vs KKT: {:?} {:?}",
                rec.u_star_k,
                u_opt
            );
            let a_exp = a_true.clamp(0.0, 1.0);
            assert!(
                (rec.alpha - a_exp).abs() < 1e-8,
                "case {case_no} weighted {weighted}: α {} vs {a_exp}",
                rec.alpha
            );
            // α minimizes ‖(1−α)u_i + α u_j − u*(k)‖_W over [0, 1] (grid check)
            let cost = |a: f64| {
                let e = u_i * (1.0 - a) + u_j * a - u_opt;
                e.dot(&(w * e))
            };
            let best = (0..=1000).map(|k| k as f64 / 1000.0).fold(0.0, |b, a| {
                if cost(a) < cost(b) {
                    a
                } else {
                    b
                }
            });
            assert!(
                (best - rec.alpha).abs() <= 1.01e-3,
                "grid {best} vs {}",
                rec.alpha
            );
        }
        assert_eq!(ca.counters().updates, 60);
    }
}

#[test]
fn disturbance_estimate_enters_the_lq_model_as_a_constant_drift() {
    // With an estimated one-step disturbance w the problem's drift is Δf* + w: u*(k) is the
    // KKT optimum of that problem (independent solver), and differs from the one without it.
    let mut seed = 11u64;
    let cfg = test_config(0.5);
    let n = cfg.horizon;
    let mut ca = ControlAdaptation::new(cfg.clone()).unwrap();
    let mut model = acm();
    for _ in 0..20 {
        let c = random_case(&mut seed, n);
        let z = membership_vector(&c.x);
        let w = State::from_fn(|_, _| 0.05 * lcg(&mut seed));
        let dxd: Vec<State> = c
            .preview
            .iter()
            .map(|xd| rotate_setpoint(&c.x, xd))
            .collect();
        let with = c.u_prev
            + kkt_first_input(
                &c.phi,
                &c.gamma,
                &(c.f_star - z + w),
                &cfg.q,
                &cfg.r,
                &dxd,
                n,
            );
        let without =
            c.u_prev + kkt_first_input(&c.phi, &c.gamma, &(c.f_star - z), &cfg.q, &cfg.r, &dxd, n);
        let (u_i, u_j) = (Input::zeros(), Input::from_element(1.0));
        ca.set_disturbance(&w);
        let _ = ca.step_with_model(
            &c.x, &c.u_prev, &c.preview, &u_i, &u_j, &mut model, &c.phi, &c.gamma, &c.f_star,
        );
        let got = ca.last().u_star_k;
        assert!(
            (got - with).amax() < 1e-9 * (1.0 + with.amax()),
            "{got:?} vs {with:?}"
        );
        assert!((with - without).amax() > 1e-6);
        // a non-finite estimate is ignored (zero drift added)
        let mut bad = w;
        bad[ix::VY] = f64::NAN;
        ca.set_disturbance(&bad);
        let _ = ca.step_with_model(
            &c.x, &c.u_prev, &c.preview, &u_i, &u_j, &mut model, &c.phi, &c.gamma, &c.f_star,
        );
        let got = ca.last().u_star_k;
        assert!(
            (got - without).amax() < 1e-9 * (1.0 + without.amax()),
            "{got:?} vs {without:?}"
        );
    }
}

#[test]
fn repeated_updates_move_the_acm_toward_alpha() {
    let mut seed = 7u64;
    let cfg = test_config(1.0);
    let mut ca = ControlAdaptation::new(cfg.clone()).unwrap();
    let mut model = acm();
    let c = random_case(&mut seed, cfg.horizon);
    let z = membership_vector(&c.x);
    let dxd: Vec<State> = c
        .preview
        .iter()
        .map(|xd| rotate_setpoint(&c.x, xd))
        .collect();
    let u_opt = c.u_prev
        + kkt_first_input(
            &c.phi,
            &c.gamma,
            &(c.f_star - z),
            &cfg.q,
            &cfg.r,
            &dxd,
            cfg.horizon,
        );
    let d = Input::new(0.1, -0.05, 0.02, 0.03, -0.04);
    let u_i = u_opt - d * 0.8;
    let u_j = u_i + d;
    let before = model.alpha(&c.x);
    for _ in 0..200 {
        assert!(matches!(
            ca.step_with_model(
                &c.x, &c.u_prev, &c.preview, &u_i, &u_j, &mut model, &c.phi, &c.gamma, &c.f_star
            ),
            AdaptStatus::Updated(_)
        ));
    }
    let after = model.alpha(&c.x);
    // λ = 0.995 forgetting over 200 samples: most of the way, not all
    assert!(
        (after - 0.8).abs() < 0.2 * (before - 0.8).abs(),
        "{before} -> {after}"
    );
}

fn acm_bits(a: &ActiveControlModel) -> String {
    serde_json::to_string(a).unwrap()
}

#[test]
fn non_finite_inputs_freeze_and_never_reach_the_acm() {
    let mut seed = 3u64;
    let cfg = test_config(1.0);
    let n = cfg.horizon;
    let d = Input::new(0.1, 0.05, -0.02, 0.03, 0.01);
    let u_i = Input::from_element(0.1);
    let u_j = u_i + d;
    type Corrupt = fn(&mut Case, &mut Input, &mut Input);
    let cases: [(Corrupt, FreezeReason); 7] = [
        (
            |c, _, _| c.x[ix::THETA] = f64::NAN,
            FreezeReason::NonFiniteInput,
        ),
        (
            |c, _, _| c.u_prev[2] = f64::INFINITY,
            FreezeReason::NonFiniteInput,
        ),
        (|_, ui, _| ui[0] = f64::NAN, FreezeReason::NonFiniteInput),
        (
            |_, _, uj| uj[4] = f64::NEG_INFINITY,
            FreezeReason::NonFiniteInput,
        ),
        (
            |c, _, _| c.preview[3][ix::PSI] = f64::NAN,
            FreezeReason::NonFiniteInput,
        ),
        (
            |c, _, _| c.phi[(4, 7)] = f64::NAN,
            FreezeReason::NonFiniteModel,
        ),
        (
            |c, _, _| c.gamma[(2, 1)] = 1e9,
            FreezeReason::ModelOutOfBounds,
        ),
    ];
    for (k, (corrupt, reason)) in cases.iter().enumerate() {
        let mut ca = ControlAdaptation::new(cfg.clone()).unwrap();
        let mut model = acm();
        let good = random_case(&mut seed, n);
        let mut bad = random_case(&mut seed, n);
        let (mut ui, mut uj) = (u_i, u_j);
        corrupt(&mut bad, &mut ui, &mut uj);
        let snap = acm_bits(&model);
        let st = ca.step_with_model(
            &bad.x,
            &bad.u_prev,
            &bad.preview,
            &ui,
            &uj,
            &mut model,
            &bad.phi,
            &bad.gamma,
            &bad.f_star,
        );
        assert_eq!(st, AdaptStatus::Frozen(*reason), "case {k}");
        assert_eq!(acm_bits(&model), snap, "case {k}: ACM changed");
        // latched: a good step is refused too, the ACM still as it was
        let st = ca.step_with_model(
            &good.x,
            &good.u_prev,
            &good.preview,
            &u_i,
            &u_j,
            &mut model,
            &good.phi,
            &good.gamma,
            &good.f_star,
        );
        assert_eq!(st, AdaptStatus::Frozen(*reason));
        assert_eq!(acm_bits(&model), snap);
        assert_eq!(model.rls().rls.updates(), acm().rls().rls.updates());
        // explicit unfreeze: adaptation resumes
        ca.unfreeze();
        let st = ca.step_with_model(
            &good.x,
            &good.u_prev,
            &good.preview,
            &u_i,
            &u_j,
            &mut model,
            &good.phi,
            &good.gamma,
            &good.f_star,
        );
        assert!(matches!(st, AdaptStatus::Updated(_)), "case {k}: {st:?}");
        assert_ne!(acm_bits(&model), snap);
        assert_eq!(ca.counters().freezes, 1);
    }
}

#[test]
fn guards_switches_and_skips() {
    let mut seed = 9u64;
    let cfg = test_config(1.0);
    let n = cfg.horizon;
    let c = random_case(&mut seed, n);
    let u_i = Input::from_element(0.1);
    let u_j = u_i + Input::new(0.1, 0.05, -0.02, 0.03, 0.01);
    // control adaptation off: ACM untouched
    let mut ca = ControlAdaptation::new(cfg.clone()).unwrap();
    let mut model = acm();
    let snap = acm_bits(&model);
    ca.set_control_adaptation(false);
    for _ in 0..5 {
        assert_eq!(
            ca.step_with_model(
                &c.x, &c.u_prev, &c.preview, &u_i, &u_j, &mut model, &c.phi, &c.gamma, &c.f_star
            ),
            AdaptStatus::Disabled
        );
    }
    assert_eq!(acm_bits(&model), snap);
    ca.set_control_adaptation(true);
    // degenerate d: skipped, not frozen
    assert_eq!(
        ca.step_with_model(
            &c.x, &c.u_prev, &c.preview, &u_i, &u_i, &mut model, &c.phi, &c.gamma, &c.f_star
        ),
        AdaptStatus::Skipped(SkipReason::Degenerate)
    );
    assert_eq!(
        ca.step_with_model(
            &c.x,
            &c.u_prev,
            &c.preview[..n - 1],
            &u_i,
            &u_j,
            &mut model,
            &c.phi,
            &c.gamma,
            &c.f_star
        ),
        AdaptStatus::Skipped(SkipReason::PreviewTooShort)
    );
    assert_eq!(ca.frozen(), None);
    assert_eq!(acm_bits(&model), snap);
    // u*(k) beyond the actuator range: a set point 1e5 ft away
    let mut far = c.preview.clone();
    for xd in far.iter_mut() {
        xd[ix::X] += 1e5;
    }
    let mut tight = cfg.clone();
    tight.guards.u_range = Input::from_element(0.5);
    let mut ca2 = ControlAdaptation::new(tight).unwrap();
    assert_eq!(
        ca2.step_with_model(
            &c.x, &c.u_prev, &far, &u_i, &u_j, &mut model, &c.phi, &c.gamma, &c.f_star
        ),
        AdaptStatus::Frozen(FreezeReason::InputOutOfBounds)
    );
    assert_eq!(acm_bits(&model), snap);
    ca2.reset();
    assert_eq!(ca2.frozen(), None);
    assert_eq!(ca2.counters(), AdaptCounters::default());
    // bad configs are rejected
    let mut bad = cfg.clone();
    bad.r[(1, 1)] = -1.0;
    assert!(ControlAdaptation::new(bad).is_err());
    let mut bad = cfg.clone();
    bad.horizon = 0;
    assert!(ControlAdaptation::new(bad).is_err());
    let mut bad = cfg;
    bad.guards.max_prediction_error = f64::NAN;
    assert!(ControlAdaptation::new(bad).is_err());
}

/// Full step on the pre-trained APM near the hover~fwd20 transition; a prediction-error
/// freeze when the APM sees a plant it does not know.
#[test]
fn full_step_with_apm_and_prediction_error_guard() {
    let f = fixture();
    let mut apm = f.apm[0].clone();
    let (x0, u0) = f.trims[0];
    let (x1, u1) = f.trims[1];
    let mut x = x0 + (x1 - x0) * 0.5;
    x[ix::PSI] = 2.5;
    let (s, c) = 2.5f64.sin_cos();
    let v = x[ix::VX];
    x[ix::VX] = c * v;
    x[ix::VY] = s * v;
    let u_prev = (u0 + u1) * 0.5;
    let mut q = MatA::zeros();
    for (i, w) in [
        (ix::X, 0.01),
        (ix::Y, 0.01),
        (ix::Z, 0.01),
        (ix::VX, 1.0),
        (ix::VY, 1.0),
        (ix::VZ, 1.0),
        (ix::PHI, 1.0),
        (ix::THETA, 1.0),
        (ix::PSI, 1.0),
    ] {
        q[(i, i)] = w;
    }
    let r = SMatrix::<f64, NU, NU>::from_diagonal_element(100.0);
    let lim = f.heli.limits();
    let mut ca = ControlAdaptation::new(AdaptConfig::new(q, r, lim.max - lim.min)).unwrap();
    // preview: accelerate along the heading from the current speed
    let preview: Vec<State> = (0..=20)
        .map(|k| {
            let mut xd = x;
            let t = k as f64 * DT_S;
            xd[ix::X] += c * (v * t + 0.5 * 2.0 * t * t);
            xd[ix::Y] += s * (v * t + 0.5 * 2.0 * t * t);
            xd[ix::VX] = c * (v + 2.0 * t);
            xd[ix::VY] = s * (v + 2.0 * t);
            xd
        })
        .collect();
    let mut model = acm();
    let st = ca.step(&x, &u_prev, &preview, &u0, &u1, &mut model, &apm);
    assert!(matches!(st, AdaptStatus::Updated(_)), "{st:?}");
    let rec = *ca.last();
    eprintln!(
        "full step: α {:.3}, u_f {:?}",
        rec.alpha,
        rec.u_f.as_slice()
    );
    assert!(rec.alpha >= 0.0 && rec.alpha <= 1.0);
    // same result as step_with_model on the APM's linearization (bit for bit)
    let (phi, gam, fs) = {
        let (a, b, c) = ca.last_linearization();
        (*a, *b, *c)
    };
    let mut ca_b = ControlAdaptation::new(ca.config().clone()).unwrap();
    let mut model_b = acm();
    let _ = ca_b.step_with_model(
        &x,
        &u_prev,
        &preview,
        &u0,
        &u1,
        &mut model_b,
        &phi,
        &gam,
        &fs,
    );
    assert_eq!(ca_b.last().alpha.to_bits(), rec.alpha.to_bits());
    assert_eq!(acm_bits(&model_b), acm_bits(&model));
    // a plant the APM does not know (400 lb instead of 207, larger inputs): the running error grows
    let mut wrong = PerturbationConfig::default();
    wrong.input_amplitude *= 3.0;
    let heavy = Helicopter::new(
        VehicleParams::builtin("rmax")
            .unwrap()
            .with_weight_lb(400.0)
            .unwrap(),
    );
    let data = generate_plant_data(&heavy, &f.trims[0..2], DT_S, 100, 5, &wrong).unwrap();
    for sm in &data {
        let _ = apm.observe(&sm.x, &sm.u, &sm.x_next);
    }
    eprintln!(
        "running error on a 400 lb vehicle: {:.3}",
        apm.prediction_error()
    );
    assert!(apm.prediction_error() > ca.config().guards.max_prediction_error);
    let snap = acm_bits(&model);
    assert_eq!(
        ca.step(&x, &u_prev, &preview, &u0, &u1, &mut model, &apm),
        AdaptStatus::Frozen(FreezeReason::PredictionError)
    );
    assert_eq!(acm_bits(&model), snap);
    // the guard itself, independent of how large the error got: a bound below it freezes
    let mut strict = ca.config().clone();
    strict.guards.max_prediction_error = 0.5 * apm.prediction_error();
    let mut ca3 = ControlAdaptation::new(strict).unwrap();
    let snap = acm_bits(&model);
    assert_eq!(
        ca3.step(&x, &u_prev, &preview, &u0, &u1, &mut model, &apm),
        AdaptStatus::Frozen(FreezeReason::PredictionError)
    );
    assert_eq!(acm_bits(&model), snap);
}
