//! Tests of control.rs: heading transform against nalgebra rotations, tracking error wrap,
//! local controller sign convention, membership invariance, disjointness (exact test vs a
//! brute-force grid), mode transition manager along a speed sweep.

use super::*;
use nalgebra::{Rotation2, Vector2};
use rand::Rng;
use std::f64::consts::PI;

fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

fn random_state(r: &mut ChaCha8Rng) -> State {
    State::from_fn(|_, _| r.random::<f64>() * 200.0 - 100.0)
}

#[test]
fn heading_transform_is_a_rotation_into_the_heading_frame() {
    let mut r = rng(1);
    for _ in 0..500 {
        let x = random_state(&mut r);
        let psi_x = r.random::<f64>() * 20.0 - 10.0;
        let t = heading_transform(&x, psi_x);
        // A(ψ) = [[c, s], [−s, c]] is the rotation by −ψ.
        let rot = Rotation2::new(-psi_x);
        let p = rot * Vector2::new(x[ix::X], x[ix::Y]);
        let v = rot * Vector2::new(x[ix::VX], x[ix::VY]);
        assert!((t[ix::X] - p.x).abs() < 1e-12 && (t[ix::Y] - p.y).abs() < 1e-12);
        assert!((t[ix::VX] - v.x).abs() < 1e-12 && (t[ix::VY] - v.y).abs() < 1e-12);
        let dpsi = t[ix::PSI] - (x[ix::PSI] - psi_x);
        assert!(t[ix::PSI] > -PI && t[ix::PSI] <= PI);
        assert!(((dpsi / (2.0 * PI)).round() * 2.0 * PI - dpsi).abs() < 1e-9);
        for k in [
            ix::Z,
            ix::PHI,
            ix::THETA,
            ix::VZ,
            ix::PHI_DOT,
            ix::THETA_DOT,
            ix::PSI_DOT,
            ix::RPM,
        ] {
            assert_eq!(t[k], x[k]);
        }
    }
}

#[test]
fn flying_along_the_heading_is_forward_speed() {
    for deg in [-179.0f64, -90.0, 0.0, 37.0, 135.0, 180.0] {
        let psi = deg.to_radians();
        let mut x = State::zeros();
        x[ix::PSI] = psi;
        x[ix::VX] = 20.0 * psi.cos();
        x[ix::VY] = 20.0 * psi.sin();
        let z = membership_vector(&x);
        assert!((z[ix::VX] - 20.0).abs() < 1e-12 && z[ix::VY].abs() < 1e-12 && z[ix::PSI] == 0.0);
    }
}

#[test]
fn tracking_error_wraps_heading_and_uses_actual_heading() {
    let mut r = rng(2);
    for _ in 0..500 {
        let x = random_state(&mut r);
        let x_d = random_state(&mut r);
        let e = tracking_error(&x, &x_d);
        let rot = Rotation2::new(-x[ix::PSI]);
        let dp = rot * Vector2::new(x_d[ix::X] - x[ix::X], x_d[ix::Y] - x[ix::Y]);
        assert!((e[ix::X] - dp.x).abs() < 1e-9 && (e[ix::Y] - dp.y).abs() < 1e-9);
        assert!((e[ix::PSI] - wrap_pi(x_d[ix::PSI] - x[ix::PSI])).abs() < 1e-12);
        assert!((e[ix::RPM] - (x_d[ix::RPM] - x[ix::RPM])).abs() < 1e-12);
    }
    let mut x = State::zeros();
    let mut x_d = State::zeros();
    x[ix::PSI] = 179f64.to_radians();
    x_d[ix::PSI] = (-179f64).to_radians();
    assert!((tracking_error(&x, &x_d)[ix::PSI] - 2f64.to_radians()).abs() < 1e-12);
}

#[test]
fn local_controller_is_lqr_on_the_deviation() {
    let mut r = rng(3);
    let k = MatK::from_fn(|_, _| r.random::<f64>() - 0.5);
    let x_trim = {
        let mut s = State::zeros();
        s[ix::VX] = 20.0;
        s[ix::THETA] = -0.05;
        s[ix::RPM] = 850.0;
        s
    };
    let u_trim = Input::from_fn(|i, _| 0.1 * i as f64);
    let c = LocalController::new("fwd20", k, x_trim, u_trim).unwrap();
    let mut u = Input::zeros();
    assert_eq!(c.compute(&x_trim, &x_trim, &mut u), ControlStatus::Ok);
    assert!((u - u_trim).norm() < 1e-12);
    // Deviation without heading/position rows: u = u_trim − K δx.
    let mut dx = State::from_fn(|_, _| r.random::<f64>() - 0.5);
    dx[ix::X] = 0.0;
    dx[ix::Y] = 0.0;
    dx[ix::PSI] = 0.0;
    dx[ix::VY] = 0.0;
    let x = x_trim + dx;
    let _ = c.compute(&x, &x_trim, &mut u);
    assert!((u - (u_trim - k * dx)).norm() < 1e-12);
    let mut bad = x;
    bad[ix::RPM] = f64::NAN;
    assert_eq!(c.compute(&bad, &x_trim, &mut u), ControlStatus::NonFinite);
    assert_eq!(u, u_trim);
    assert!(LocalController::new("bad", k, bad, u_trim).is_err());
}

fn speed_mode(speed_ft_s: f64, sigma_v: f64) -> ModeMembership {
    let mut m = State::zeros();
    m[ix::VX] = speed_ft_s;
    let mut s = State::zeros();
    s[ix::VX] = sigma_v;
    s[ix::VY] = sigma_v;
    s[ix::VZ] = sigma_v;
    ModeMembership::new(m, s).unwrap()
}

#[test]
fn membership_values_and_heading_invariance() {
    let m = speed_mode(20.0, 0.1);
    let mut x = State::zeros();
    x[ix::VX] = 20.0;
    assert_eq!(m.mu(&x), 1.0);
    x[ix::VX] = 20.0 + LN_2.sqrt() / 0.1;
    assert!((m.mu(&x) - 0.5).abs() < 1e-12);
    // Same flight condition at any heading and position: same μ.
    let mut r = rng(4);
    for _ in 0..200 {
        let psi = r.random::<f64>() * 2.0 * PI - PI;
        let (fwd, side) = (r.random::<f64>() * 40.0, r.random::<f64>() * 10.0 - 5.0);
        let mut y = State::zeros();
        y[ix::PSI] = psi;
        y[ix::X] = r.random::<f64>() * 1e4;
        y[ix::VX] = fwd * psi.cos() - side * psi.sin();
        y[ix::VY] = fwd * psi.sin() + side * psi.cos();
        let expect = (-(0.1f64 * (fwd - 20.0)).powi(2) - (0.1f64 * side).powi(2)).exp();
        assert!((m.mu(&y) - expect).abs() < 1e-12);
    }
    let mut s = State::zeros();
    s[ix::PSI] = 1.0;
    assert!(ModeMembership::new(State::zeros(), s).is_err());
    s[ix::PSI] = 0.0;
    s[ix::VX] = -1.0;
    assert!(ModeMembership::new(State::zeros(), s).is_err());
    s[ix::VX] = f64::NAN;
    assert!(ModeMembership::new(State::zeros(), s).is_err());
}

#[test]
fn paper_modes_are_disjoint_and_overlaps_are_named() {
    let modes = [
        ("hover", speed_mode(0.0, 0.125)),
        ("fwd20", speed_mode(20.0, 0.1)),
        ("fwd50", speed_mode(50.0, 0.05)),
    ];
    check_modes_disjoint(&modes).unwrap();
    let bad = [
        ("hover", speed_mode(0.0, 0.125)),
        ("fwd10", speed_mode(10.0, 0.1)),
    ];
    match check_modes_disjoint(&bad) {
        Err(AmtcError::Config { field, value, .. }) => {
            assert_eq!(field, "modes");
            assert!(
                value.contains("hover") && value.contains("fwd10"),
                "{value}"
            );
        }
        other => panic!("expected overlap error, got {other:?}"),
    }
}

#[test]
fn overlap_off_the_segment_is_found() {
    // A constrains only vx, B only vz: the segment between centres misses the overlap at
    // (vx = 0, vz = 10), the exact test finds it.
    let ma = State::zeros();
    let mut sa = State::zeros();
    sa[ix::VX] = 0.5;
    let mut mb = State::zeros();
    mb[ix::VX] = 10.0;
    mb[ix::VZ] = 10.0;
    let mut sb = State::zeros();
    sb[ix::VZ] = 0.5;
    let a = ModeMembership::new(ma, sa).unwrap();
    let b = ModeMembership::new(mb, sb).unwrap();
    for p in 0..=1000 {
        let z = a.m + (b.m - a.m) * (p as f64 / 1000.0);
        assert!(!(a.mu_of_vector(&z) >= 0.5 && b.mu_of_vector(&z) >= 0.5));
    }
    assert!(check_modes_disjoint(&[("a", a), ("b", b)]).is_err());
}

#[test]
fn exact_disjointness_agrees_with_a_brute_force_grid() {
    // Random axis-aligned pairs in (vx, vz); brute force on a fine grid decides overlap.
    let mut r = rng(5);
    let mut agree = 0;
    let mut n_overlap = 0;
    for _ in 0..300 {
        let mk = |r: &mut ChaCha8Rng| {
            let mut m = State::zeros();
            let mut s = State::zeros();
            m[ix::VX] = r.random::<f64>() * 10.0;
            m[ix::VZ] = r.random::<f64>() * 10.0;
            s[ix::VX] = if r.random::<f64>() < 0.15 {
                0.0
            } else {
                0.2 + r.random::<f64>()
            };
            s[ix::VZ] = if r.random::<f64>() < 0.15 {
                0.0
            } else {
                0.2 + r.random::<f64>()
            };
            ModeMembership::new(m, s).unwrap()
        };
        let (a, b) = (mk(&mut r), mk(&mut r));
        // min over the grid of max(f_a, f_b)
        let mut best = f64::INFINITY;
        let mut z = State::zeros();
        for p in 0..=400 {
            for q in 0..=400 {
                z[ix::VX] = -10.0 + 30.0 * p as f64 / 400.0;
                z[ix::VZ] = -10.0 + 30.0 * q as f64 / 400.0;
                best = best.min(a.exponent_of_vector(&z).max(b.exponent_of_vector(&z)));
            }
        }
        let zm = minimax_point(&a, &b);
        let exact = a.exponent_of_vector(&zm).max(b.exponent_of_vector(&zm));
        assert!(
            exact <= best + 1e-9,
            "minimax {exact} worse than grid {best}"
        );
        if (best - LN_2).abs() < 0.05 {
            continue; // too close to the boundary for the grid to decide
        }
        let grid_overlap = best <= LN_2;
        let ok = check_modes_disjoint(&[("a", a.clone()), ("b", b.clone())]).is_ok();
        assert_eq!(ok, !grid_overlap);
        agree += 1;
        n_overlap += grid_overlap as usize;
    }
    assert!(
        agree > 200 && n_overlap > 20 && n_overlap < agree - 20,
        "{agree} {n_overlap}"
    );
}

fn manager(transitions: &[(&str, &str)]) -> ModeTransitionManager {
    let modes = [
        ("hover", speed_mode(0.0, 0.125)),
        ("fwd20", speed_mode(20.0, 0.1)),
        ("fwd50", speed_mode(50.0, 0.05)),
    ];
    ModeTransitionManager::new(&modes, transitions).unwrap()
}

#[test]
fn manager_follows_a_speed_sweep() {
    let mut mgr = manager(&[("hover", "fwd20")]);
    let modes = mgr.modes().to_vec();
    let psi = 2.9; // near 180°, flying along the heading
    let mut seen = Vec::new();
    for p in 0..=600 {
        let v = p as f64 * 0.1 + 0.0137; // off the exact μ ties (v = 30)
        let mut x = State::zeros();
        x[ix::PSI] = psi;
        x[ix::VX] = v * psi.cos();
        x[ix::VY] = v * psi.sin();
        let a = mgr.update(&x);
        // independent: μ per mode on forward speed
        let mu: Vec<f64> = modes
            .iter()
            .map(|m| (-(m.sigma[ix::VX] * (v - m.m[ix::VX])).powi(2)).exp())
            .collect();
        for l in 0..3 {
            assert!((mgr.mu()[l] - mu[l]).abs() < 1e-9);
        }
        let mut order: Vec<usize> = (0..3).collect();
        order.sort_by(|&a, &b| mu[b].partial_cmp(&mu[a]).unwrap());
        let expect = if mu[order[0]] >= 0.5 {
            Active::Mode(order[0])
        } else {
            let (i, j) = (order[0].min(order[1]), order[0].max(order[1]));
            Active::Transition {
                i,
                j,
                configured: (i, j) == (0, 1),
                dominant: order[0],
            }
        };
        assert_eq!(a, expect, "v = {v}");
        let d = std::mem::discriminant(&a);
        if seen.last() != Some(&d) {
            seen.push(d);
        }
    }
    // hover, transition, fwd20, transition, fwd50
    assert_eq!(seen.len(), 5);
    assert_eq!(mgr.unconfigured_events(), 1);
    let mut bad = State::zeros();
    bad[ix::VX] = f64::NAN;
    let before = mgr.active();
    assert_eq!(mgr.update(&bad), before);
    assert_eq!(mgr.rejected_samples(), 1);
    assert!(ModeTransitionManager::new(&[("a", speed_mode(0.0, 0.1))], &[("a", "b")]).is_err());
}

#[test]
fn switched_controller_uses_highest_mu_mode() {
    let mut r = rng(6);
    let mk = |name: &str, v: f64, r: &mut ChaCha8Rng| {
        let k = MatK::from_fn(|_, _| r.random::<f64>() - 0.5);
        let mut xt = State::zeros();
        xt[ix::VX] = v;
        (
            LocalController::new(name, k, xt, Input::from_element(v)).unwrap(),
            speed_mode(v, 0.1),
        )
    };
    let modes = vec![
        mk("hover", 0.0, &mut r),
        mk("fwd20", 20.0, &mut r),
        mk("fwd50", 50.0, &mut r),
    ];
    let ctrls: Vec<LocalController> = modes.iter().map(|m| m.0.clone()).collect();
    let mut sc = SwitchedController::new(modes).unwrap();
    for p in 0..=60 {
        let v = p as f64;
        let mut x = State::zeros();
        x[ix::VX] = v;
        let x_d = State::from_fn(|_, _| r.random::<f64>());
        let mut u = Input::zeros();
        let (l, st) = sc.compute(&x, &x_d, &mut u);
        let expect = [0.0, 20.0, 50.0]
            .iter()
            .enumerate()
            .min_by(|a, b| (a.1 - v).abs().partial_cmp(&(b.1 - v).abs()).unwrap())
            .unwrap()
            .0;
        assert_eq!(l, expect);
        assert_eq!(st, ControlStatus::Ok);
        let mut u2 = Input::zeros();
        let _ = ctrls[l].compute(&x, &x_d, &mut u2);
        assert_eq!(u, u2);
    }
}

// ------------------------------------------------------------------ input feed-forward

fn ff_point(speed: f64, r: &mut ChaCha8Rng) -> FeedForwardPoint {
    let mut x_trim = [0.0; NX];
    x_trim[ix::VX] = speed;
    x_trim[ix::THETA] = -0.01 * speed / 10.0;
    x_trim[ix::RPM] = 850.0;
    FeedForwardPoint {
        speed_ft_s: speed,
        x_trim,
        p: (0..NU)
            .map(|_| (0..NU).map(|_| r.random::<f64>() - 0.5).collect())
            .collect(),
        pa: (0..NU)
            .map(|_| (0..NX).map(|_| r.random::<f64>() - 0.5).collect())
            .collect(),
    }
}

fn ff_config(points: Vec<FeedForwardPoint>) -> FeedForwardConfig {
    FeedForwardConfig {
        points,
        dt_s: 0.02,
        lead_s: 0.0,
        limit: [10.0; NU],
    }
}

/// A set point given in its own heading frame (`h`, ψ row ignored) at heading `psi`, in NED.
fn ned_of(h: &State, psi: f64) -> State {
    let mut x = heading_transform(h, -psi);
    x[ix::PSI] = psi;
    x
}

#[test]
fn feedforward_is_zero_on_a_steady_trim_set_point_at_any_heading() {
    let mut r = rng(21);
    let pts = vec![
        ff_point(0.0, &mut r),
        ff_point(20.0, &mut r),
        ff_point(50.0, &mut r),
    ];
    for psi in [0.0, 0.7, -2.5, 3.1] {
        let mut ff = InputFeedForward::new(&ff_config(pts.clone())).unwrap();
        let h = State::from_column_slice(&pts[1].x_trim);
        for k in 0..20 {
            let mut xd = ned_of(&h, psi);
            // moving along at the trim velocity: positions change, nothing else
            xd[ix::X] += 20.0 * psi.cos() * 0.02 * k as f64;
            xd[ix::Y] += 20.0 * psi.sin() * 0.02 * k as f64;
            let u = ff.compute(&xd);
            assert!(u.norm() < 1e-9, "{psi} {k} {u}");
        }
    }
}

#[test]
fn feedforward_inverts_the_rows_against_a_hand_computation() {
    let mut r = rng(22);
    let pt = ff_point(20.0, &mut r);
    let p = SMatrix::<f64, NU, NU>::from_fn(|i, j| pt.p[i][j]);
    let pa = MatK::from_fn(|i, j| pt.pa[i][j]);
    let x_trim = State::from_column_slice(&pt.x_trim);
    let psi = 0.9;
    let mut ff = InputFeedForward::new(&ff_config(vec![pt])).unwrap();
    // a set point off trim in pitch rate, roll and heave, its heave velocity ramping
    let a_down = 1.5;
    let mut out = Input::zeros();
    let mut h = x_trim;
    for k in 0..5 {
        h = x_trim;
        h[ix::THETA_DOT] = 0.1;
        h[ix::PHI] = 0.05;
        h[ix::VZ] = a_down * 0.02 * k as f64;
        out = ff.compute(&ned_of(&h, psi));
    }
    let mut dx = h - x_trim;
    dx[ix::PSI] = 0.0;
    // the heave acceleration is not fed forward (see `InputFeedForward::compute`)
    let _ = p;
    let want = -(pa * dx);
    assert!(
        (out - want).norm() < 1e-9 * (1.0 + want.norm()),
        "{out} vs {want}"
    );
}

#[test]
fn feedforward_interpolates_in_speed_limits_and_survives_nan() {
    let mut r = rng(23);
    let (a, b) = (ff_point(20.0, &mut r), ff_point(50.0, &mut r));
    let mut h = State::zeros();
    h[ix::VX] = 35.0;
    h[ix::THETA_DOT] = 0.2;
    let one = |pts: Vec<FeedForwardPoint>, h: &State| {
        let mut ff = InputFeedForward::new(&ff_config(pts)).unwrap();
        ff.compute(h)
    };
    // the two matrices and trims each interpolated halfway: not the mean of the two
    // outputs in general, so compare with a point made of the halfway values
    let mid = FeedForwardPoint {
        speed_ft_s: 35.0,
        x_trim: std::array::from_fn(|i| 0.5 * (a.x_trim[i] + b.x_trim[i])),
        p: (0..NU)
            .map(|i| (0..NU).map(|j| 0.5 * (a.p[i][j] + b.p[i][j])).collect())
            .collect(),
        pa: (0..NU)
            .map(|i| (0..NX).map(|j| 0.5 * (a.pa[i][j] + b.pa[i][j])).collect())
            .collect(),
    };
    let got = one(vec![a.clone(), b.clone()], &h);
    let want = one(vec![mid], &h);
    assert!((got - want).norm() < 1e-12, "{got} vs {want}");
    // limits
    let mut c = ff_config(vec![a.clone()]);
    c.limit = [1e-3; NU];
    let mut ff = InputFeedForward::new(&c).unwrap();
    let mut big = h;
    big[ix::THETA_DOT] = 50.0;
    let u = ff.compute(&big);
    assert!(u.iter().all(|v| v.abs() <= 1e-3));
    // NaN in, zero out, and the next finite set point is served again
    let mut ff = InputFeedForward::new(&ff_config(vec![a.clone()])).unwrap();
    let mut bad = h;
    bad[ix::PHI] = f64::NAN;
    assert_eq!(ff.compute(&bad), Input::zeros());
    assert!(all_finite(&ff.compute(&h)));
    // configuration errors name the field
    let mut c = ff_config(vec![b, a]);
    assert!(InputFeedForward::new(&c)
        .unwrap_err()
        .to_string()
        .contains("speed"));
    c.points.clear();
    assert!(InputFeedForward::new(&c).is_err());
    let mut c = ff_config(vec![ff_point(0.0, &mut r)]);
    c.lead_s = f64::NAN;
    assert!(InputFeedForward::new(&c)
        .unwrap_err()
        .to_string()
        .contains("lead_s"));
}
