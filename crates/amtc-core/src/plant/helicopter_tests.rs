//! Tests of the helicopter plant: trims, power bucket, hover linearization, kinematics,
//! integrator order, actuator limits. The trim here is a small test-only Newton solver.

use nalgebra::{SMatrix, SVector, UnitQuaternion};

use crate::state::MatA;

use super::*;
use crate::plant::vehicle::VehicleParams;

type V7 = SVector<f64, 7>;

fn rmax() -> Helicopter {
    Helicopter::new(VehicleParams::builtin("rmax").unwrap())
}

/// The vehicle of issue 2: quasi-steady flapping, no hidden states.
fn rmax_qs() -> Helicopter {
    let text = include_str!("../../vehicles/rmax-quasi-steady.toml");
    Helicopter::new(VehicleParams::from_toml_str(text, "rmax-quasi-steady.toml").unwrap())
}

fn trim_state(heli: &Helicopter, z: &V7, speed: f64, psi: f64) -> (State, Input) {
    let mut x = State::zeros();
    x[ix::Z] = -100.0;
    x[ix::PHI] = z[0];
    x[ix::THETA] = z[1];
    x[ix::PSI] = psi;
    x[ix::VX] = speed * psi.cos();
    x[ix::VY] = speed * psi.sin();
    x[ix::RPM] = heli.nominal_rpm();
    let u = Input::new(z[2], z[3], z[4], z[5], z[6]);
    (x, u)
}

fn trim_residual(heli: &Helicopter, z: &V7, speed: f64, psi: f64) -> V7 {
    let (x, u) = trim_state(heli, z, speed, psi);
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

/// Level flight at `speed` ft/s along heading `psi`: solve for (φ, θ, δt, δc, δmp, δmr, δp).
fn trim(heli: &Helicopter, speed: f64, psi: f64) -> (State, Input) {
    let mut z = V7::from_column_slice(&[0.0, 0.0, 0.6, 0.15, 0.0, 0.0, 0.15]);
    for _ in 0..60 {
        let r = trim_residual(heli, &z, speed, psi);
        if r.norm() < 1e-11 {
            return trim_state(heli, &z, speed, psi);
        }
        let mut j = SMatrix::<f64, 7, 7>::zeros();
        for k in 0..7 {
            let h = 1e-6;
            let mut zp = z;
            zp[k] += h;
            let mut zm = z;
            zm[k] -= h;
            let col = (trim_residual(heli, &zp, speed, psi) - trim_residual(heli, &zm, speed, psi))
                / (2.0 * h);
            j.set_column(k, &col);
        }
        let dz = j.lu().solve(&(-r)).expect("trim Jacobian singular");
        z += dz;
    }
    let r = trim_residual(heli, &z, speed, psi);
    assert!(
        r.norm() < 1e-9,
        "trim at {speed} ft/s did not converge: residual {r:?}"
    );
    trim_state(heli, &z, speed, psi)
}

fn diag_at(heli: &Helicopter, x: &State, u: &Input) -> Diagnostics {
    let mut d = Diagnostics::default();
    heli.evaluate(x, u, &Vec3::zeros(), &mut d);
    d
}

const SPEEDS: [f64; 8] = [0.0, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0];

/// Printed with `--nocapture`: the trim table the docs quote.
#[test]
fn trims_print_table() {
    let heli = rmax();
    for &v in &SPEEDS {
        let (x, u) = trim(&heli, v, 0.0);
        let d = diag_at(&heli, &x, &u);
        eprintln!(
            "V {v:4.0}  phi {:6.2}° th {:6.2}°  dt {:.3} dc {:.4} dmp {:7.4} dmr {:7.4} dp {:.4}  T {:6.1} Ttr {:5.2} vi {:5.2} P {:5.2} hp (main {:5.2} ind {:5.2} prof {:5.2} tail {:4.2}) a1 {:6.3} b1 {:6.3}",
            x[ix::PHI].to_degrees(), x[ix::THETA].to_degrees(), u[0], u[1], u[2], u[3], u[4],
            d.main_thrust_lbf, d.tail_thrust_lbf, d.main_inflow_ft_s, d.shaft_power_hp,
            d.main_power_hp, d.main_induced_power_hp, d.main_profile_power_hp, d.tail_power_hp, d.a1_rad, d.b1_rad
        );
        let lim = heli.limits();
        for i in 0..NU {
            assert!(
                u[i] > lim.min[i] && u[i] < lim.max[i],
                "trim at {v} ft/s outside limits: {u:?}"
            );
        }
    }
}

#[test]
fn hover_power_is_rmax_like() {
    let heli = rmax();
    let p = heli.params();
    let (x, u) = trim(&heli, 0.0, 0.0);
    let d = diag_at(&heli, &x, &u);
    let rho = p.atmosphere.density_slug_ft3;
    let area = std::f64::consts::PI * p.main_rotor.radius_ft.powi(2);
    // Ideal induced power T^1.5 / sqrt(2ρA) at the weight (rmax.md: about 8.7 hp).
    let ideal_hp = |t: f64| t.powf(1.5) / (2.0 * rho * area).sqrt() / 550.0;
    assert!(
        (ideal_hp(207.0) - 8.7).abs() < 0.1,
        "ideal {}",
        ideal_hp(207.0)
    );
    assert!(
        d.shaft_power_hp > 12.0 && d.shaft_power_hp < 19.0,
        "hover shaft power {}",
        d.shaft_power_hp
    );
    assert!(u[iu::THROTTLE] < 1.0 && u[iu::THROTTLE] > 0.3);
    // Figure of merit of the main rotor at its actual thrust.
    let fm = ideal_hp(d.main_thrust_lbf) / d.main_power_hp;
    assert!(fm > 0.55 && fm < 0.75, "figure of merit {fm}");
    // Thrust carries the weight plus a small fuselage download (0–6%).
    let download = d.main_thrust_lbf / 207.0 - 1.0;
    assert!(download > 0.0 && download < 0.06, "download {download}");
    // Momentum theory: the converged inflow satisfies T = 2ρA v_i² in hover.
    assert!((d.main_thrust_lbf - 2.0 * rho * area * d.main_inflow_ft_s.powi(2)).abs() < 0.05);
    // Power balance at trim: engine power × efficiency = shaft power.
    let eta = p.engine.transmission_efficiency;
    assert!((d.engine_power_hp * eta - d.shaft_power_hp).abs() < 1e-6);
}

#[test]
fn power_bucket_and_nose_down_trend() {
    let heli = rmax();
    let mut power = Vec::new();
    let mut pitch = Vec::new();
    for &v in &SPEEDS {
        let (x, u) = trim(&heli, v, 0.0);
        power.push(diag_at(&heli, &x, &u).shaft_power_hp);
        pitch.push(x[ix::THETA]);
    }
    let (imin, pmin) =
        power.iter().enumerate().fold(
            (0, f64::INFINITY),
            |acc, (i, &p)| if p < acc.1 { (i, p) } else { acc },
        );
    assert!(
        SPEEDS[imin] >= 30.0 && SPEEDS[imin] < 70.0,
        "bucket minimum at {} ft/s: {power:?}",
        SPEEDS[imin]
    );
    assert!(
        power[power.len() - 1] > pmin && power[0] > pmin * 1.3,
        "{power:?}"
    );
    for i in 0..imin {
        assert!(
            power[i + 1] < power[i],
            "power must fall toward the bucket: {power:?}"
        );
    }
    for i in imin..power.len() - 1 {
        assert!(
            power[i + 1] > power[i],
            "power must rise after the bucket: {power:?}"
        );
    }
    for i in 0..pitch.len() - 1 {
        assert!(
            pitch[i + 1] < pitch[i],
            "pitch must go nose-down with speed: {pitch:?}"
        );
    }
    assert!(pitch[pitch.len() - 1] < -0.03);
}

/// Sign convention: the CCW main rotor's torque reaction yaws the nose right, so the tail
/// rotor pushes toward +y (starboard) to cancel it. That side force is balanced by tilting
/// the thrust to the left: the helicopter hangs left-side-low (φ < 0) and the disc is
/// tilted left relative to the shaft (δmr < 0), which also cancels the rolling moment
/// of the tail thrust acting above the CG.
#[test]
fn hover_roll_and_lateral_cyclic_balance_tail_rotor() {
    let heli = rmax();
    let (x, u) = trim(&heli, 0.0, 0.0);
    let d = diag_at(&heli, &x, &u);
    assert!(d.tail_thrust_lbf > 5.0, "tail thrust {}", d.tail_thrust_lbf);
    assert!(u[iu::PEDAL] > 0.0);
    let phi = x[ix::PHI];
    assert!(phi < 0.0 && phi > -5f64.to_radians(), "phi {phi}");
    assert!(u[iu::LAT_CYCLIC] < 0.0 && u[iu::LAT_CYCLIC] > -0.1);
    // Independent check of the lateral balance with small angles: the main-rotor side
    // force T·sin(b1) plus the weight component W·sin φ·cos θ cancels the tail thrust
    // (fuselage side force is zero in still air).
    let w = heli.params().weight_lb();
    let side =
        d.main_thrust_lbf * d.b1_rad.sin() + d.tail_thrust_lbf + w * phi.sin() * x[ix::THETA].cos();
    assert!(side.abs() < 0.05, "side-force balance {side}");
    // Yaw: the tail-rotor moment arm balances the main-rotor torque.
    let arm = heli.params().tail_rotor.arm_ft;
    assert!((d.tail_thrust_lbf * arm - d.main_torque_ft_lbf).abs() < 0.5);
}

/// The physics does not depend on heading: a trim flown along another heading has the
/// same attitude (φ, θ) and actuators.
#[test]
fn trim_is_heading_invariant() {
    let heli = rmax();
    let (x0, u0) = trim(&heli, 50.0, 0.0);
    let (x1, u1) = trim(&heli, 50.0, 2.2);
    assert!((x0[ix::PHI] - x1[ix::PHI]).abs() < 1e-8);
    assert!((x0[ix::THETA] - x1[ix::THETA]).abs() < 1e-8);
    assert!((u0 - u1).norm() < 1e-8);
}

/// Flight into a headwind at the same airspeed is the same trim as still air.
#[test]
fn air_relative_velocity_uses_wind() {
    let heli = rmax();
    let (x, u) = trim(&heli, 50.0, 0.0);
    let mut xg = x;
    xg[ix::VX] = 20.0; // ground speed 20 ft/s into a 30 ft/s headwind
    let d0 = heli.derivatives(&x, &u, &Vec3::zeros());
    let d1 = heli.derivatives(&xg, &u, &Vec3::new(-30.0, 0.0, 0.0));
    assert!((d0.fixed_rows::<7>(6) - d1.fixed_rows::<7>(6)).norm() < 1e-10);
}

fn linearize(heli: &Helicopter, x: &State, u: &Input, h: f64) -> MatA {
    let mut a = MatA::zeros();
    for k in 0..NX {
        let hk = if k == ix::RPM { h * 100.0 } else { h };
        let mut xp = *x;
        xp[k] += hk;
        let mut xm = *x;
        xm[k] -= hk;
        let col = (heli.derivatives(&xp, u, &Vec3::zeros())
            - heli.derivatives(&xm, u, &Vec3::zeros()))
            / (2.0 * hk);
        a.set_column(k, &col);
    }
    a
}

#[test]
fn hover_linearization_has_rmax_like_modes() {
    let heli = rmax();
    let (x, u) = trim(&heli, 0.0, 0.0);
    let a = linearize(&heli, &x, &u, 1e-5);
    // Smoothness: central differences with two step sizes agree (no hidden branch or
    // tolerance-based iteration exit).
    let a2 = linearize(&heli, &x, &u, 1e-4);
    for i in 0..NX {
        for j in 0..NX {
            let scale = a[(i, j)].abs().max(1e-3);
            assert!(
                (a[(i, j)] - a2[(i, j)]).abs() < 1e-5 * scale,
                "A[{i},{j}] {} vs {}",
                a[(i, j)],
                a2[(i, j)]
            );
        }
    }
    let z_w = a[(ix::VZ, ix::VZ)];
    let x_u = a[(ix::VX, ix::VX)];
    let y_v = a[(ix::VY, ix::VY)];
    let m_q = a[(ix::THETA_DOT, ix::THETA_DOT)];
    let l_p = a[(ix::PHI_DOT, ix::PHI_DOT)];
    eprintln!("Z_w {z_w:.4} X_u {x_u:.4} Y_v {y_v:.4} M_q {m_q:.3} L_p {l_p:.3} M_u {:.4} L_v {:.4} N_r {:.3}",
        a[(ix::THETA_DOT, ix::VX)], a[(ix::PHI_DOT, ix::VY)], a[(ix::PSI_DOT, ix::PSI_DOT)]);
    assert!(z_w > -1.5 && z_w < -0.2, "Z_w {z_w}");
    assert!(x_u < 0.0 && x_u > -0.3, "X_u {x_u}");
    assert!(y_v < 0.0 && y_v > -0.5, "Y_v {y_v}");
    assert!(m_q < 0.0 && l_p < 0.0);
    // Speed stability: forward speed makes the rotor blow back, nose up (M_u > 0).
    assert!(a[(ix::THETA_DOT, ix::VX)] > 0.0);
    let eig = a.complex_eigenvalues();
    let mut found = false;
    for l in eig.iter() {
        eprintln!("  λ = {:.4} {:+.4}j", l.re, l.im);
        let mag = l.norm();
        if l.im.abs() > 1e-3 && mag < 1.0 && mag > 0.05 {
            let zeta = -l.re / mag;
            if zeta < 0.2 {
                found = true;
            }
        }
    }
    assert!(
        found,
        "no low-frequency unstable/lightly damped oscillatory pair: {eig:?}"
    );
}

/// The fixed count of inflow Newton steps reproduces the converged
/// solution (so the cheap evaluation is the model, not an approximation of it).
#[test]
fn fixed_iterations_are_converged() {
    let heli = rmax_qs();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut worst: f64 = 0.0;
    for &v in &SPEEDS {
        let (x, u) = trim(&heli, v, 0.0);
        for trial in 0..20 {
            let mut xp = x;
            let mut up = u;
            if trial > 0 {
                for k in 0..NX {
                    let n: f64 = StandardNormal.sample(&mut rng);
                    let s = match k {
                        ix::VX | ix::VY | ix::VZ => 5.0,
                        ix::PHI | ix::THETA => 0.1,
                        ix::PHI_DOT | ix::THETA_DOT | ix::PSI_DOT => 0.3,
                        ix::RPM => 20.0,
                        _ => 1.0,
                    };
                    xp[k] += s * n;
                }
                for k in 0..NU {
                    let n: f64 = StandardNormal.sample(&mut rng);
                    up[k] += 0.02 * n;
                }
            }
            let mut d = Diagnostics::default();
            let fast = heli.evaluate(&xp, &up, &Vec3::zeros(), &mut d);
            let slow =
                heli.evaluate_steps(&xp, &up, &Vec3::zeros(), &mut d, InflowSolve::fixed(60));
            let err = (fast - slow).norm() / slow.norm().max(1.0);
            worst = worst.max(err);
            assert!(err < 1e-13, "V {v} trial {trial}: rel err {err:e}");
        }
    }
    eprintln!("worst relative error of the fixed iteration counts: {worst:e}");
}

#[test]
fn heave_response_to_collective_is_physical() {
    let heli = rmax();
    let (x, u) = trim(&heli, 0.0, 0.0);
    let mut up = u;
    up[iu::COLLECTIVE] += 0.01;
    let d = heli.derivatives(&x, &up, &Vec3::zeros());
    assert!(
        d[ix::VZ] < -0.5,
        "more collective must climb: {}",
        d[ix::VZ]
    );
    assert!(d[ix::RPM] < 0.0, "more collective must load the rotor");
    let mut up = u;
    up[iu::THROTTLE] += 0.05;
    assert!(heli.derivatives(&x, &up, &Vec3::zeros())[ix::RPM] > 0.0);
    let mut up = u;
    up[iu::LON_CYCLIC] += 0.01;
    let d = heli.derivatives(&x, &up, &Vec3::zeros());
    assert!(
        d[ix::THETA_DOT] < 0.0 && d[ix::VX] > 0.0,
        "forward cyclic: nose down, accelerate"
    );
    let mut up = u;
    up[iu::LAT_CYCLIC] += 0.01;
    let d = heli.derivatives(&x, &up, &Vec3::zeros());
    assert!(
        d[ix::PHI_DOT] > 0.0 && d[ix::VY] > 0.0,
        "right cyclic: roll right, move right"
    );
    let mut up = u;
    up[iu::PEDAL] += 0.01;
    assert!(
        heli.derivatives(&x, &up, &Vec3::zeros())[ix::PSI_DOT] < 0.0,
        "more tail thrust: nose left"
    );
}

/// Euler-angle kinematics of the model against an independent quaternion integration
/// of the same body-rate history.
#[test]
fn euler_kinematics_match_quaternion_integration() {
    let omega = |t: f64| {
        Vec3::new(
            0.8 * (1.3 * t).sin(),
            0.5 * (0.7 * t).cos() - 0.2,
            0.6 * (0.9 * t + 0.4).sin(),
        )
    };
    let omega_dot = |t: f64| {
        Vec3::new(
            0.8 * 1.3 * (1.3 * t).cos(),
            -0.5 * 0.7 * (0.7 * t).sin(),
            0.6 * 0.9 * (0.9 * t + 0.4).cos(),
        )
    };
    let (phi0, th0, psi0) = (0.2, -0.3, 2.5);
    let w_inv = |phi: f64, th: f64, w: &Vec3| {
        // η̇ = W⁻¹ ω (standard 3-2-1 form, written out here independently).
        let (s, c) = phi.sin_cos();
        Vec3::new(
            w.x + (w.y * s + w.z * c) * th.tan(),
            w.y * c - w.z * s,
            (w.y * s + w.z * c) / th.cos(),
        )
    };
    // Model side: state (η, η̇) with η̈ = euler_accel(η, η̇, ω̇(t)).
    let f = |t: f64, y: &SVector<f64, 6>| {
        let eta_d = Vec3::new(y[3], y[4], y[5]);
        let dd = euler_accel(y[0], y[1], &eta_d, &omega_dot(t));
        SVector::<f64, 6>::from_column_slice(&[y[3], y[4], y[5], dd.x, dd.y, dd.z])
    };
    let ed0 = w_inv(phi0, th0, &omega(0.0));
    let mut y = SVector::<f64, 6>::from_column_slice(&[phi0, th0, psi0, ed0.x, ed0.y, ed0.z]);
    // Quaternion side: q̇ = ½ q ⊗ (0, ω), body → NED, built from elementary rotations.
    let quat = |phi: f64, th: f64, psi: f64| {
        UnitQuaternion::from_axis_angle(&Vec3::z_axis(), psi)
            * UnitQuaternion::from_axis_angle(&Vec3::y_axis(), th)
            * UnitQuaternion::from_axis_angle(&Vec3::x_axis(), phi)
    };
    let mut q = quat(phi0, th0, psi0).into_inner();
    let qdot = |t: f64, q: &nalgebra::Quaternion<f64>| {
        let w = omega(t);
        q * nalgebra::Quaternion::new(0.0, w.x, w.y, w.z) * 0.5
    };
    let h = 1e-3;
    let mut t = 0.0;
    for _ in 0..3000 {
        let k1 = f(t, &y);
        let k2 = f(t + h / 2.0, &(y + k1 * (h / 2.0)));
        let k3 = f(t + h / 2.0, &(y + k2 * (h / 2.0)));
        let k4 = f(t + h, &(y + k3 * h));
        y += (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0);
        let q1 = qdot(t, &q);
        let q2 = qdot(t + h / 2.0, &(q + q1 * (h / 2.0)));
        let q3 = qdot(t + h / 2.0, &(q + q2 * (h / 2.0)));
        let q4 = qdot(t + h, &(q + q3 * h));
        q += (q1 + q2 * 2.0 + q3 * 2.0 + q4) * (h / 6.0);
        t += h;
        // The model's body rates from (η, η̇) reproduce the prescribed history.
        let w_model = body_rates(y[0], y[1], &Vec3::new(y[3], y[4], y[5]));
        assert!(
            (w_model - omega(t)).norm() < 1e-8,
            "t {t}: {w_model:?} vs {:?}",
            omega(t)
        );
    }
    let r_quat = UnitQuaternion::from_quaternion(q).to_rotation_matrix();
    let r_euler = Rotation3::from_euler_angles(y[0], y[1], y[2]);
    let r_elem = quat(y[0], y[1], y[2]).to_rotation_matrix();
    assert!(
        (r_euler.matrix() - r_elem.matrix()).norm() < 1e-12,
        "nalgebra 3-2-1 order"
    );
    assert!(
        (r_quat.matrix() - r_euler.matrix()).norm() < 1e-9,
        "attitude mismatch {:?} vs {:?}",
        r_quat,
        r_euler
    );
}

/// Translational dynamics against an independent rotation matrix: NED acceleration =
/// R(φ,θ,ψ)·F_body/m + g, and the air-relative body velocity = Rᵀ(v − wind).
#[test]
fn translational_acceleration_is_force_over_mass_plus_gravity() {
    let heli = rmax();
    let mut x = State::zeros();
    x[ix::PHI] = 0.3;
    x[ix::THETA] = -0.2;
    x[ix::PSI] = 1.1;
    x[ix::VX] = 20.0;
    x[ix::VY] = -7.0;
    x[ix::VZ] = 3.0;
    x[ix::PHI_DOT] = 0.2;
    x[ix::RPM] = 820.0;
    let u = Input::new(0.6, 0.15, 0.02, -0.01, 0.1);
    let mut d = Diagnostics::default();
    let xd = heli.evaluate(&x, &u, &Vec3::new(3.0, 1.0, 0.0), &mut d);
    // Independent rotation: NED = Rz(ψ) Ry(θ) Rx(φ) body, written out.
    let (sf, cf) = x[ix::PHI].sin_cos();
    let (st, ct) = x[ix::THETA].sin_cos();
    let (sp, cp) = x[ix::PSI].sin_cos();
    let r = nalgebra::Matrix3::new(
        ct * cp,
        sf * st * cp - cf * sp,
        cf * st * cp + sf * sp,
        ct * sp,
        sf * st * sp + cf * cp,
        cf * st * sp - sf * cp,
        -st,
        sf * ct,
        cf * ct,
    );
    let m = heli.params().mass_slug();
    let acc = r * d.force_body_lbf / m + Vec3::new(0.0, 0.0, crate::units::G_FT_S2);
    assert!((acc - Vec3::new(xd[ix::VX], xd[ix::VY], xd[ix::VZ])).norm() < 1e-10);
    let v_air = r.transpose() * (Vec3::new(20.0, -7.0, 3.0) - Vec3::new(3.0, 1.0, 0.0));
    assert!((v_air - d.air_velocity_body_ft_s).norm() < 1e-10);
}

fn perturbed_start() -> (Helicopter, State, Input) {
    let heli = rmax();
    let (mut x, mut u) = trim(&heli, 20.0, 0.0);
    x[ix::VY] += 3.0;
    x[ix::PHI_DOT] += 0.2;
    x[ix::THETA_DOT] -= 0.1;
    u[iu::LON_CYCLIC] += 0.01;
    u[iu::COLLECTIVE] += 0.005;
    (heli, x, u)
}

fn fly(heli: &Helicopter, x: &State, u: &Input, substep: f64, t: f64) -> State {
    let cfg = PlantConfig {
        substep_s: substep,
        sensor_noise: None,
    };
    let mut sim = SimulatedVehicle::new(heli.clone(), *x, *u, WindModel::calm(), cfg);
    let st = sim.step(u, t);
    assert!(!st.non_finite && st.rate_limited.iter().all(|r| !r));
    let mut s = *sim.state();
    s[ix::PSI] = wrap_pi(s[ix::PSI]);
    s
}

#[test]
fn rk4_is_fourth_order() {
    let (heli, x, u) = perturbed_start();
    let t = 2.0;
    let reference = fly(&heli, &x, &u, 0.0025, t);
    let e1 = (fly(&heli, &x, &u, 0.04, t) - reference).norm();
    let e2 = (fly(&heli, &x, &u, 0.02, t) - reference).norm();
    let ratio = e1 / e2;
    eprintln!("RK4 errors {e1:e} {e2:e} ratio {ratio}");
    assert!(ratio > 12.0 && ratio < 20.0, "ratio {ratio}");
}

#[test]
fn actuator_rate_and_position_limits_are_enforced_and_reported() {
    // The limiter itself, on the quasi-steady plant (no delay, no servo lag in between).
    let heli = rmax_qs();
    let (x, u) = trim(&heli, 0.0, 0.0);
    let lim = *heli.limits();
    let mut sim = SimulatedVehicle::new(heli, x, u, WindModel::calm(), PlantConfig::default());
    // A collective step of 0.1 rad in 0.02 s: rate-limited to 2 rad/s × 0.02 s.
    let mut cmd = u;
    cmd[iu::COLLECTIVE] += 0.1;
    let st = sim.step(&cmd, 0.02);
    assert!(st.rate_limited[iu::COLLECTIVE] && !st.position_limited[iu::COLLECTIVE]);
    assert!(st
        .rate_limited
        .iter()
        .enumerate()
        .all(|(i, &r)| r == (i == iu::COLLECTIVE)));
    let moved = sim.applied_input()[iu::COLLECTIVE] - u[iu::COLLECTIVE];
    assert!(
        (moved - lim.rate_per_s[iu::COLLECTIVE] * 0.02).abs() < 1e-12,
        "moved {moved}"
    );
    // Command beyond the limit: the applied value stops at the limit and it is reported.
    let mut cmd = *sim.applied_input();
    cmd[iu::LAT_CYCLIC] = 5.0;
    let mut last = PlantStatus::default();
    for _ in 0..20 {
        last = sim.step(&cmd, 0.02);
        assert!(last.position_limited[iu::LAT_CYCLIC]);
    }
    assert_eq!(sim.applied_input()[iu::LAT_CYCLIC], lim.max[iu::LAT_CYCLIC]);
    assert!(
        !last.rate_limited[iu::LAT_CYCLIC],
        "at rest on the limit: not rate-limited"
    );
    // Non-finite command: the last applied input is held, the state stays finite.
    let held = *sim.applied_input();
    let mut bad = cmd;
    bad[iu::PEDAL] = f64::NAN;
    let st = sim.step(&bad, 0.02);
    assert!(st.non_finite);
    assert_eq!(*sim.applied_input(), held);
    assert!(all_finite(sim.state()));
    assert!(sim.step(&cmd, f64::NAN).non_finite);
    assert!((sim.time_s() - 22.0 * 0.02).abs() < 1e-9);
}

#[test]
fn simulation_is_deterministic_and_seeded() {
    let (heli, x, u) = perturbed_start();
    let noise = |seed| SensorNoise {
        std: State::from_element(0.01),
        bias: State::zeros(),
        seed,
    };
    let wind = |seed| WindModel {
        steady_ned_ft_s: Vec3::new(5.0, 0.0, 0.0),
        turbulence: Some(crate::plant::wind::Dryden::new(2.0, seed).unwrap()),
    };
    let make = |seed| {
        SimulatedVehicle::new(
            heli.clone(),
            x,
            u,
            wind(seed),
            PlantConfig {
                substep_s: 0.002,
                sensor_noise: Some(noise(seed)),
            },
        )
    };
    let mut a = make(1);
    let mut b = make(1);
    let mut c = make(2);
    for k in 0..50 {
        a.step(&u, 0.02);
        b.step(&u, 0.02);
        c.step(&u, 0.02);
        if k == 25 {
            // A clone is a snapshot that continues identically.
            let mut snap = a.clone();
            let mut a2 = a.clone();
            snap.step(&u, 0.02);
            a2.step(&u, 0.02);
            assert_eq!(snap.state(), a2.state());
            assert_eq!(snap.measured_state(), a2.measured_state());
        }
    }
    assert_eq!(a.state(), b.state());
    assert_eq!(a.measured_state(), b.measured_state());
    assert_ne!(a.state(), c.state());
    let m = a.measured_state();
    assert!((m - a.state()).norm() > 0.0 && (m - a.state()).amax() < 0.1);
}

/// Payload change at run time: a heavier vehicle sinks with the old trim input.
#[test]
fn payload_change_at_run_time() {
    let heli = rmax();
    let (x, u) = trim(&heli, 0.0, 0.0);
    let mut sim = SimulatedVehicle::new(
        heli.clone(),
        x,
        u,
        WindModel::calm(),
        PlantConfig::default(),
    );
    sim.set_helicopter(Helicopter::new(
        heli.params().with_weight_lb(240.0).unwrap(),
    ));
    sim.step(&u, 0.5);
    assert!(
        sim.state()[ix::VZ] > 1.0,
        "heavier vehicle must sink: {}",
        sim.state()[ix::VZ]
    );
    // The lighter trim itself is a true equilibrium of the plant (stays put over 0.5 s).
    let mut sim0 = SimulatedVehicle::new(heli, x, u, WindModel::calm(), PlantConfig::default());
    sim0.step(&u, 0.5);
    assert!((sim0.state() - x).norm() < 1e-6);
}

// ---------------------------------------------------------------------------------------
// Truth model (issue 10)
// ---------------------------------------------------------------------------------------

#[test]
fn truth_tables_switch_the_hidden_states_on() {
    assert!(rmax().has_hidden_states());
    assert!(!rmax_qs().has_hidden_states());
    assert_eq!(rmax_qs().transport_delay_s(), 0.0);
    // A vehicle with only some of the tables is refused, naming the missing one.
    let text = include_str!("../../vehicles/rmax.toml").replace("[governor]", "[governor_x]");
    assert!(VehicleParams::from_toml_str(&text, "t.toml").is_err());
    let cut = include_str!("../../vehicles/rmax.toml");
    let cut = &cut[..cut.find("[servos]").unwrap()];
    match VehicleParams::from_toml_str(cut, "t.toml").unwrap_err() {
        crate::error::AmtcError::Config { field, .. } => assert_eq!(field, "servos"),
        e => panic!("{e:?}"),
    }
}

#[test]
fn truth_trim_is_an_equilibrium_of_the_full_model() {
    let heli = rmax();
    for &v in &[0.0, 50.0] {
        let (x, u) = trim(&heli, v, 0.0);
        let h = heli.equilibrium_hidden(&x, &u, &Vec3::zeros());
        let mut d = Diagnostics::default();
        let (xd, hd) = heli.evaluate_full(&x, &h, &u, &Vec3::zeros(), &mut d);
        for i in ix::VX..NX {
            assert!(xd[i].abs() < 1e-6, "V {v}: x'[{i}] = {}", xd[i]);
        }
        assert!(hd.amax() < 1e-6, "V {v}: h' = {hd:?}");
        // The governor integrator rests at zero at nominal rpm.
        assert_eq!(h[ih::GOV], 0.0);
    }
}

/// Fits the time constant of a first-order lag `τ ẏ = g·s(t) − y` to a recorded `y`,
/// driven by the recorded `s`, over a grid of `τ` (1 ms steps).
fn fit_lag(t: &[f64], s: &[f64], y: &[f64], gain: f64) -> f64 {
    let mut best = (f64::INFINITY, 0.0);
    for k in 1..200 {
        let tau = k as f64 * 0.001;
        let mut m = y[0];
        let mut err = 0.0;
        for i in 1..t.len() {
            let dt = t[i] - t[i - 1];
            m += dt / tau * (gain * s[i - 1] - m);
            err += (m - y[i]).powi(2);
        }
        if err < best.0 {
            best = (err, tau);
        }
    }
    best.1
}

#[test]
fn truth_cyclic_step_shows_delay_servo_and_flapping_lag() {
    let heli = rmax();
    let p = heli.params().clone();
    let tau_f_expected = 16.0 / (heli.lock_number() * p.nominal_omega_rad_s());
    let servo_tau = p.servos.as_ref().unwrap().time_constant_s;
    let delay = p.servos.as_ref().unwrap().transport_delay_s;
    let direct = p.stabilizer_bar.as_ref().unwrap().direct_cyclic_fraction;
    let (x, u) = trim(&heli, 0.0, 0.0);
    let mut sim = SimulatedVehicle::new(heli, x, u, WindModel::calm(), PlantConfig::default());
    let h0 = *sim.hidden_state();
    let mut cmd = u;
    cmd[iu::LAT_CYCLIC] += 0.01;
    let (mut ts, mut servo, mut b1, mut pr) = (vec![0.0], vec![0.0], vec![0.0], vec![0.0]);
    for k in 1..=150 {
        sim.step(&cmd, 0.002);
        let h = sim.hidden_state();
        ts.push(k as f64 * 0.002);
        servo.push(h[ih::SERVO + iu::LAT_CYCLIC] - h0[ih::SERVO + iu::LAT_CYCLIC]);
        b1.push(h[ih::B1] - h0[ih::B1]);
        pr.push(sim.state()[ix::PHI_DOT] - x[ix::PHI_DOT]);
    }
    // Nothing reaches the servo during the transport delay.
    let n_delay = (delay / 0.002).round() as usize;
    for i in 0..=n_delay {
        assert_eq!(servo[i], 0.0, "servo moved at {} s", ts[i]);
        assert_eq!(b1[i], 0.0);
    }
    // The servo follows a first-order lag; the disc lags the servo by τ_f (the direct
    // share of the cyclic; over the first 80 ms the bar and the roll rate barely act).
    let w = n_delay..n_delay + 40;
    let servo_cmd = vec![0.01; w.len()];
    let tau_s = fit_lag(&ts[w.clone()], &servo_cmd, &servo[w.clone()], 1.0);
    assert!(
        (tau_s - servo_tau).abs() <= 0.1 * servo_tau,
        "servo τ {tau_s}"
    );
    let tau_f = fit_lag(&ts[w.clone()], &servo[w.clone()], &b1[w.clone()], direct);
    assert!(
        (tau_f - tau_f_expected).abs() <= 0.25 * tau_f_expected,
        "flapping τ {tau_f} against {tau_f_expected}"
    );
    eprintln!("cyclic step: servo τ {tau_s} s, flapping τ {tau_f} s (16/(γΩ) = {tau_f_expected})");
    // Roll rate builds through the lag: 10 ms after the servo starts it is still small
    // against what the quasi-steady disc (b1 = servo) would have produced.
    let lb = 166.0;
    let i = n_delay + 5;
    let qs: f64 = (n_delay..i).map(|j| lb * direct * servo[j] * 0.002).sum();
    assert!(
        pr[i].abs() < 0.5 * qs.abs(),
        "p {} against quasi-steady {}",
        pr[i],
        qs
    );
    assert!(pr[150] > 0.0, "a right cyclic rolls right");
}

#[test]
fn truth_governor_holds_rpm_and_throttle_is_an_actuator_without_it() {
    let run = |gov: bool| {
        let mut p = VehicleParams::builtin("rmax").unwrap();
        p.governor.as_mut().unwrap().enabled = gov;
        let heli = Helicopter::new(p);
        let (x, u) = trim(&heli, 0.0, 0.0);
        let mut sim = SimulatedVehicle::new(heli, x, u, WindModel::calm(), PlantConfig::default());
        let mut cmd = u;
        cmd[iu::COLLECTIVE] += 0.01; // more load at the same throttle
        for _ in 0..250 {
            sim.step(&cmd, 0.02);
        }
        let rpm_load = sim.state()[ix::RPM];
        cmd[iu::THROTTLE] += 0.1;
        for _ in 0..100 {
            sim.step(&cmd, 0.02);
        }
        (rpm_load, sim.state()[ix::RPM])
    };
    let (on, on_thr) = run(true);
    let (off, off_thr) = run(false);
    assert!((on - 850.0).abs() < 1.0, "governor on: {on} rpm");
    assert!(off < 850.0 - 10.0, "governor off: {off} rpm");
    // Without the governor the throttle moves the rotor speed; with it the rpm is held.
    assert!(
        off_thr > off + 10.0,
        "throttle off-governor: {off} → {off_thr}"
    );
    assert!(
        (on_thr - 850.0).abs() < 1.0,
        "throttle with governor: {on_thr}"
    );
}

#[test]
fn truth_snapshot_includes_hidden_states_and_delay_line() {
    let heli = rmax();
    let (x, u) = trim(&heli, 20.0, 0.0);
    let mut sim = SimulatedVehicle::new(heli, x, u, WindModel::calm(), PlantConfig::default());
    let mut cmd = u;
    cmd[iu::LON_CYCLIC] += 0.01;
    cmd[iu::PEDAL] -= 0.02;
    // Mid-delay: the new command is in the line, not yet at the servos.
    for _ in 0..3 {
        sim.step(&cmd, 0.002);
    }
    let snap = sim.clone();
    let run = |mut s: SimulatedVehicle| {
        let mut out = Vec::new();
        for k in 0..200 {
            let mut c = cmd;
            c[iu::LAT_CYCLIC] += 0.001 * (k as f64 * 0.1).sin();
            s.step(&c, 0.002);
            out.push((*s.state(), *s.hidden_state()));
        }
        out
    };
    let a = run(sim);
    let b = run(snap);
    assert_eq!(a, b);
    assert!(a[199].1[ih::A1] != a[0].1[ih::A1]);
}

#[test]
fn truth_step_does_not_allocate_and_survives_bad_input() {
    use crate::runtime::tests::count_allocs;
    let heli = rmax();
    let (x, u) = trim(&heli, 50.0, 0.0);
    let mut sim = SimulatedVehicle::new(heli, x, u, WindModel::calm(), PlantConfig::default());
    let (_, n) = count_allocs(|| {
        for k in 0..500 {
            let mut c = u;
            c[iu::COLLECTIVE] += 0.01 * (k as f64 * 0.05).sin();
            sim.step(&c, 0.002);
        }
    });
    assert_eq!(n, 0);
    let mut bad = u;
    bad[iu::LAT_CYCLIC] = f64::NAN;
    assert!(sim.step(&bad, 0.02).non_finite);
    assert!(all_finite(sim.state()) && sim.hidden_state().iter().all(|v| v.is_finite()));
    assert!(sim.step(&u, f64::INFINITY).non_finite);
    let mut huge = u;
    huge[iu::PEDAL] = 1e300;
    let _ = sim.step(&huge, 0.02);
    assert!(all_finite(sim.state()));
}

#[test]
fn truth_inflow_fixed_steps_are_converged() {
    let heli = rmax();
    for &v in &SPEEDS {
        let (x, u) = trim(&heli, v, 0.0);
        let h = heli.equilibrium_hidden(&x, &u, &Vec3::zeros());
        let mut d = Diagnostics::default();
        let (fast, _) = heli.evaluate_full(&x, &h, &u, &Vec3::zeros(), &mut d);
        let (slow, _) =
            heli.evaluate_full_steps(&x, &h, &u, &Vec3::zeros(), &mut d, InflowSolve::fixed(60));
        let err = (fast - slow).norm() / slow.norm().max(1.0);
        assert!(err < 1e-12, "V {v}: rel err {err:e}");
    }
}

#[test]
fn truth_plant_state_round_trip_carries_hidden_states_and_delay_line() {
    let heli = rmax();
    let (x, u) = trim(&heli, 20.0, 0.0);
    let mut sim = SimulatedVehicle::new(heli, x, u, WindModel::calm(), PlantConfig::default());
    let mut cmd = u;
    cmd[iu::LON_CYCLIC] += 0.01;
    for _ in 0..3 {
        sim.step(&cmd, 0.002); // the new command is in the delay line, not at the servos
    }
    let saved = sim.plant_state();
    let mut other = sim.clone();
    for _ in 0..50 {
        other.step(&u, 0.002);
    }
    other.set_plant_state(&saved);
    for _ in 0..100 {
        sim.step(&cmd, 0.002);
        other.step(&cmd, 0.002);
    }
    assert_eq!(sim.state(), other.state());
    assert_eq!(sim.hidden_state(), other.hidden_state());
    assert_eq!(sim.applied_input(), other.applied_input());
}

/// States far from any trim (steep descent through the vortex-ring region, fast forward
/// flight, climb, low rotor speed, sideslip, yaw rate) around the hover and 50 ft/s trims.
fn far_from_trim_cases(heli: &Helicopter) -> Vec<(String, State, Hidden, Input)> {
    let mut out = Vec::new();
    for &v in &[0.0, 50.0] {
        let (x, u) = trim(heli, v, 0.0);
        let mut push = |name: &str, f: &dyn Fn(&mut State)| {
            let mut xp = x;
            f(&mut xp);
            let h = heli.equilibrium_hidden(&xp, &u, &Vec3::zeros());
            out.push((format!("{name} @ {v} ft/s"), xp, h, u));
        };
        push("trim", &|_| {});
        for &vz in &[8.0, 15.0, 22.0, 30.0, 45.0, -30.0] {
            push(&format!("vz {vz}"), &|x| x[ix::VZ] = vz);
        }
        for &vx in &[90.0, 120.0, -30.0] {
            push(&format!("vx {vx}"), &|x| x[ix::VX] = vx);
        }
        for &frac in &[0.8, 0.6, 0.3] {
            push(&format!("rpm {frac}"), &|x| x[ix::RPM] *= frac);
        }
        push("sideslip 40", &|x| x[ix::VY] = 40.0);
        push("yaw rate 2", &|x| x[ix::PSI_DOT] = 2.0);
        push("descent + low rpm", &|x| {
            x[ix::VZ] = 20.0;
            x[ix::RPM] *= 0.7;
        });
    }
    out
}

/// The truth model's tolerance-stopped inflow solve gives the tightly converged answer
/// (60 fixed Newton steps) far from trim too, and its finite-difference derivatives are
/// those of the converged model (a stop that left a visible error would change with the
/// state in steps and show up there). Two fixed steps — what a cheap early stop could
/// leave — fail the same check, so it can tell.
#[test]
fn truth_inflow_tolerance_is_converged_and_smooth_far_from_trim() {
    let heli = rmax();
    let w = Vec3::zeros();
    let eval = |x: &State, h: &Hidden, u: &Input, s: InflowSolve| {
        let mut d = Diagnostics::default();
        let (xd, hd) = heli.evaluate_full_forcing(x, h, u, &w, &mut d, s).0;
        (xd, hd, d)
    };
    let reference = InflowSolve::fixed(60);
    let mut worst: f64 = 0.0;
    let mut worst_two: f64 = 0.0;
    for (name, x, h, u) in far_from_trim_cases(&heli) {
        let (xd, hd, d) = eval(&x, &h, &u, InflowSolve::TRUTH);
        let (xr, hr, dr) = eval(&x, &h, &u, reference);
        let scale = xr.norm().max(1.0);
        let err = ((xd - xr).norm() / scale).max((hd - hr).norm() / hr.norm().max(1.0));
        let inflow_err = (d.main_inflow_ft_s - dr.main_inflow_ft_s)
            .abs()
            .max((d.tail_inflow_ft_s - dr.tail_inflow_ft_s).abs());
        assert!(
            err < 1e-12 && inflow_err < 1e-10,
            "{name}: rel err {err:e}, inflow err {inflow_err:e} ft/s"
        );
        worst = worst.max(err);
        let (x2, _, _) = eval(&x, &h, &u, InflowSolve::fixed(2));
        worst_two = worst_two.max((x2 - xr).norm() / scale);
        // Central differences along the velocities and the rotor speed.
        for (k, step) in [(ix::VX, 1e-4), (ix::VZ, 1e-4), (ix::RPM, 1e-2)] {
            let mut xp = x;
            let mut xm = x;
            xp[k] += step;
            xm[k] -= step;
            let fd =
                |s: InflowSolve| (eval(&xp, &h, &u, s).0 - eval(&xm, &h, &u, s).0) / (2.0 * step);
            let (a, b) = (fd(InflowSolve::TRUTH), fd(reference));
            let e = (a - b).norm() / b.norm().max(1.0);
            assert!(
                e < 1e-7,
                "{name}: d/dx[{k}] differs from the converged model's by {e:e}"
            );
        }
    }
    assert!(
        worst_two > 1e-6,
        "two Newton steps should be visibly unconverged somewhere ({worst_two:e})"
    );
    eprintln!("tolerance-stopped inflow: worst rel err {worst:e}; two fixed steps {worst_two:e}");
}

/// How many Newton steps the tolerance stop takes on the main rotor (printed with
/// `--nocapture`: the fewest fixed steps that give the same inflow bit for bit), never
/// more than the cap.
#[test]
fn truth_inflow_step_counts() {
    let heli = rmax();
    let w = Vec3::zeros();
    let inflow = |x: &State, h: &Hidden, u: &Input, s: InflowSolve| {
        let mut d = Diagnostics::default();
        let _ = heli.evaluate_full_forcing(x, h, u, &w, &mut d, s);
        d.main_inflow_ft_s
    };
    for (name, x, h, u) in far_from_trim_cases(&heli) {
        let v = inflow(&x, &h, &u, InflowSolve::TRUTH);
        let k = (1..=InflowSolve::TRUTH.steps)
            .find(|&k| inflow(&x, &h, &u, InflowSolve::fixed(k)).to_bits() == v.to_bits());
        assert!(
            k.is_some(),
            "{name}: the tolerance stop is not a fixed count ≤ the cap"
        );
        eprintln!(
            "{name}: main-rotor Newton steps {}, inflow {v:.4} ft/s",
            k.unwrap()
        );
    }
}

/// The truth model's two-lane inflow solve (`solve_rotors_truth`: main and tail rotor in
/// one loop, one division per Newton step) is the per-rotor solve (`solve_rotor` with
/// `c1 = 0`) up to rounding, at 4000 seeded operating points of both rotors far beyond
/// the flight envelope (10–130 % rotor speed, −6…17° collective, ±60 ft/s through the
/// disc, in-plane speed to 150 ft/s): each rotor's inflow and thrust agree to round-off of
/// the converged answer, the tail lane stopping by its own tolerance and cap. A solve
/// that stopped one step early (the per-rotor solve capped one step below the step count
/// it took) differs visibly somewhere, so the check can fail.
#[test]
fn two_lane_truth_inflow_is_the_per_rotor_solve() {
    let heli = rmax();
    let mut rng = ChaCha8Rng::seed_from_u64(23);
    let uni = |rng: &mut ChaCha8Rng, lo: f64, hi: f64| {
        let r: f64 = rand::Rng::random(rng);
        lo + (hi - lo) * r
    };
    let gear = heli.params.tail_rotor.gear_ratio;
    let point = |rng: &mut ChaCha8Rng, om: f64| RotorPoint {
        omega: om,
        theta0: uni(rng, -0.1, 0.3),
        w_r: uni(rng, -60.0, 60.0),
        vt2: uni(rng, 0.0, 150.0).powi(2),
    };
    let solve = InflowSolve::TRUTH;
    let mut worst: f64 = 0.0;
    let mut worst_early: f64 = 0.0;
    for _ in 0..4000 {
        let om = heli.omega_nom * uni(&mut rng, 0.1, 1.3);
        let pm = point(&mut rng, om);
        let pt = point(&mut rng, om * gear);
        let (m, t) = solve_rotors_truth(&heli.main, &heli.tail, pm, pt, solve, None);
        for (rc, p, s, two) in [
            (&heli.main, pm, solve, m),
            (&heli.tail, pt, solve.tail(), t),
        ] {
            let one = solve_rotor(rc, p.omega, p.theta0, p.w_r, 0.0, p.vt2, s);
            let tip = p.omega * rc.radius_ft;
            let dv = (two.inflow_ft_s - one.inflow_ft_s).abs() / tip;
            let dt = (two.thrust_lbf - one.thrust_lbf).abs() / one.thrust_lbf.abs().max(1.0);
            let dp =
                (two.power_ft_lbf_s - one.power_ft_lbf_s).abs() / one.power_ft_lbf_s.abs().max(1.0);
            worst = worst.max(dv).max(dt).max(dp);
            // The same solve one step short of the count the per-rotor solve took.
            let steps = (1..=s.steps)
                .find(|&k| {
                    let f = InflowSolve::fixed(k);
                    solve_rotor(rc, p.omega, p.theta0, p.w_r, 0.0, p.vt2, f)
                        .inflow_ft_s
                        .to_bits()
                        == one.inflow_ft_s.to_bits()
                })
                .unwrap_or(s.steps);
            if steps > 1 {
                let f = InflowSolve::fixed(steps - 1);
                let early = solve_rotor(rc, p.omega, p.theta0, p.w_r, 0.0, p.vt2, f);
                worst_early = worst_early.max((early.inflow_ft_s - one.inflow_ft_s).abs() / tip);
            }
        }
    }
    assert!(
        worst < 1e-12,
        "two-lane solve differs by {worst:e} (relative)"
    );
    assert!(
        worst_early > 1e-9,
        "one step fewer should differ visibly somewhere ({worst_early:e})"
    );
    eprintln!("two-lane inflow: worst rel difference {worst:e}; one step early {worst_early:e}");
}

/// The truth model's RK4 substep (`rk4_full`: the later stages start their inflow solve
/// from the inflows of the stage before) is the substep with every stage started from the
/// axial estimate, to round-off of the converged model, at the far-from-trim states
/// (descent through the vortex-ring region, 90–120 ft/s, backwards, 30–80 % rotor speed,
/// sideslip, yaw rate) and at 3000 seeded states around the hover and 50 ft/s trims
/// (velocities ±80 ft/s, rates ±1 rad/s, attitudes ±0.4 rad, rotor speed 50–110 %, the
/// command moved by ±0.05). Reusing the first stage's inflows in the later stages without
/// iterating (what a cheaper shortcut would do) fails the same bound, so it can tell.
#[test]
fn warm_started_substep_is_the_cold_substep() {
    let heli = rmax();
    let w = Vec3::zeros();
    let dt = 0.002;
    let frozen = InflowSolve {
        steps: 0,
        ..InflowSolve::TRUTH
    };
    let rel = |a: &(State, Hidden), b: &(State, Hidden)| {
        ((a.0 - b.0).norm() / b.0.norm().max(1.0)).max((a.1 - b.1).norm() / b.1.norm().max(1.0))
    };
    let mut cases: Vec<(String, State, Hidden, Input)> = far_from_trim_cases(&heli);
    let mut rng = ChaCha8Rng::seed_from_u64(41);
    let mut uni = |lo: f64, hi: f64| {
        let r: f64 = rand::Rng::random(&mut rng);
        lo + (hi - lo) * r
    };
    let trims = [trim(&heli, 0.0, 0.0), trim(&heli, 50.0, 0.0)];
    for k in 0..3000 {
        let (x0, u0) = trims[k % 2];
        let mut x = x0;
        x[ix::VX] += uni(-80.0, 80.0);
        x[ix::VY] += uni(-40.0, 40.0);
        x[ix::VZ] += uni(-40.0, 40.0);
        for i in [ix::PHI, ix::THETA] {
            x[i] += uni(-0.4, 0.4);
        }
        for i in [ix::PHI_DOT, ix::THETA_DOT, ix::PSI_DOT] {
            x[i] += uni(-1.0, 1.0);
        }
        x[ix::RPM] *= uni(0.5, 1.1);
        let mut u = u0;
        for i in 0..NU {
            u[i] += uni(-0.05, 0.05);
        }
        let u = heli.limits().clamp(&u);
        let h = heli.equilibrium_hidden(&x, &u, &w);
        cases.push((format!("seeded {k}"), x, h, u));
    }
    let (mut worst, mut worst_frozen) = (0.0_f64, 0.0_f64);
    for (name, x, h, u) in &cases {
        let warm = rk4_full(&heli, x, h, u, &w, dt, StageInflows::WARM);
        let cold = StageInflows {
            warm: false,
            ..StageInflows::WARM
        };
        let cold = rk4_full(&heli, x, h, u, &w, dt, cold);
        assert!(
            cold.0.iter().chain(cold.1.iter()).all(|v| v.is_finite()),
            "{name}: not finite"
        );
        let e = rel(&warm, &cold);
        assert!(e < 1e-12, "{name}: warm-started substep differs by {e:e}");
        worst = worst.max(e);
        let lazy = StageInflows {
            later: frozen,
            ..StageInflows::WARM
        };
        let lazy = rk4_full(&heli, x, h, u, &w, dt, lazy);
        worst_frozen = worst_frozen.max(rel(&lazy, &cold));
    }
    assert!(
        worst_frozen > 1e-9,
        "the first stage's inflows reused without iterating should differ visibly ({worst_frozen:e})"
    );
    eprintln!(
        "warm-started substep: worst rel difference {worst:e} over {} states; inflows frozen {worst_frozen:e}",
        cases.len()
    );
}
