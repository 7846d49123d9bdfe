//! Tests of the trajectory generator against independent computations: the Hermite path
//! rebuilt from its basis functions, curvature from its derivatives, arc length by a fine
//! polyline, finite differences of the set points, and the limits over seeded random cases.

use super::*;
use crate::angles::angle_diff;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::PI;

fn schedule() -> TrimSchedule {
    TrimSchedule::new(
        vec![0.0, 20.0, 50.0],
        vec![0.03, 0.01, -0.01],
        vec![0.02, -0.04, -0.11],
        vec![850.0, 850.0, 865.0],
    )
    .unwrap()
}

fn generator() -> TrajectoryGenerator {
    TrajectoryGenerator::new(TrajectoryConfig::default(), schedule()).unwrap()
}

fn state(pos: Vec3, vel: Vec3, psi: f64) -> State {
    let mut x = State::zeros();
    x[ix::X] = pos.x;
    x[ix::Y] = pos.y;
    x[ix::Z] = pos.z;
    x[ix::VX] = vel.x;
    x[ix::VY] = vel.y;
    x[ix::VZ] = vel.z;
    x[ix::PSI] = psi;
    x[ix::RPM] = 850.0;
    x
}

fn pos_of(x: &State) -> Vec3 {
    Vec3::new(x[ix::X], x[ix::Y], x[ix::Z])
}
fn vel_of(x: &State) -> Vec3 {
    Vec3::new(x[ix::VX], x[ix::VY], x[ix::VZ])
}

#[allow(clippy::too_many_arguments)]
fn goto(
    id: u32,
    target: Vec3,
    dir: Vec3,
    speed: f64,
    cruise: f64,
    vmax: f64,
    amax: f64,
    climb: Option<f64>,
) -> Task {
    Task {
        id,
        command_index: id,
        kind: TaskKind::Goto,
        duration_s: 0.0,
        target_pos_ned_ft: target,
        target_dir_ned: dir,
        target_heading_rad: None,
        heading_mode: HeadingMode::Absolute,
        target_speed_ft_s: speed,
        cruise_speed_ft_s: cruise,
        max_speed_ft_s: vmax,
        max_accel_ft_s2: amax,
        max_climb_ft_s: climb,
    }
}

fn hover(id: u32, target: Vec3, duration_s: f64, heading: Option<f64>) -> Task {
    Task {
        id,
        command_index: id,
        kind: TaskKind::Hover,
        duration_s,
        target_pos_ned_ft: target,
        target_dir_ned: Vec3::x(),
        target_heading_rad: heading,
        heading_mode: HeadingMode::Absolute,
        target_speed_ft_s: 0.0,
        cruise_speed_ft_s: 0.0,
        max_speed_ft_s: 50.0,
        max_accel_ft_s2: 5.0,
        max_climb_ft_s: None,
    }
}

fn hold(id: u32, duration_s: f64) -> Task {
    Task {
        kind: TaskKind::Hold,
        duration_s,
        ..hover(id, Vec3::zeros(), duration_s, None)
    }
}

/// Independent Hermite path from the basis functions (not the generator's coefficients).
#[derive(Clone, Copy)]
struct RefPath {
    p0: Vec3,
    m0: Vec3,
    p1: Vec3,
    m1: Vec3,
}

impl RefPath {
    fn pos(&self, u: f64) -> Vec3 {
        let (u2, u3) = (u * u, u * u * u);
        self.p0 * (2.0 * u3 - 3.0 * u2 + 1.0)
            + self.m0 * (u3 - 2.0 * u2 + u)
            + self.p1 * (-2.0 * u3 + 3.0 * u2)
            + self.m1 * (u3 - u2)
    }
    fn d1(&self, u: f64) -> Vec3 {
        let u2 = u * u;
        self.p0 * (6.0 * u2 - 6.0 * u)
            + self.m0 * (3.0 * u2 - 4.0 * u + 1.0)
            + self.p1 * (-6.0 * u2 + 6.0 * u)
            + self.m1 * (3.0 * u2 - 2.0 * u)
    }
    fn d2(&self, u: f64) -> Vec3 {
        self.p0 * (12.0 * u - 6.0)
            + self.m0 * (6.0 * u - 4.0)
            + self.p1 * (-12.0 * u + 6.0)
            + self.m1 * (6.0 * u - 2.0)
    }
    fn kappa(&self, u: f64) -> f64 {
        let d1 = self.d1(u);
        d1.cross(&self.d2(u)).norm() / d1.norm().powi(3)
    }
    fn tz(&self, u: f64) -> f64 {
        let d1 = self.d1(u);
        d1.z / d1.norm()
    }
    /// Arc length from `ua` to `ub` by a polyline of `n` chords.
    fn polyline(&self, ua: f64, ub: f64, n: usize) -> f64 {
        let mut prev = self.pos(ua);
        let mut acc = 0.0;
        for k in 1..=n {
            let p = self.pos(ua + (ub - ua) * k as f64 / n as f64);
            acc += (p - prev).norm();
            prev = p;
        }
        acc
    }
    /// Parameter of the path point nearest `p`, by Newton from `u0`.
    fn nearest_u(&self, p: &Vec3, u0: f64) -> f64 {
        let mut u = u0;
        for _ in 0..50 {
            let r = self.pos(u) - p;
            let d1 = self.d1(u);
            let g = r.dot(&d1);
            let dg = d1.dot(&d1) + r.dot(&self.d2(u));
            if !(dg.abs() > 0.0) {
                break;
            }
            let un = (u - g / dg).clamp(0.0, 1.0);
            if (un - u).abs() < 1e-15 {
                u = un;
                break;
            }
            u = un;
        }
        u
    }
}

fn unit_random(rng: &mut ChaCha8Rng, max_vertical: f64) -> Vec3 {
    let az = rng.random_range(-PI..PI);
    let el = if max_vertical > 0.0 {
        rng.random_range(-max_vertical..max_vertical)
    } else {
        0.0
    };
    Vec3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin())
}

struct Case {
    task: Task,
    x0: State,
    reference: RefPath,
    v_cap: f64,
}

fn random_case(rng: &mut ChaCha8Rng, id: u32) -> Case {
    let p0 = Vec3::new(
        rng.random_range(-500.0..500.0),
        rng.random_range(-500.0..500.0),
        rng.random_range(-300.0..-50.0),
    );
    // A quarter of the cases are (nearly) collinear reversals, which have cusps.
    let reversal = rng.random_range(0.0..1.0) < 0.05;
    let (target, dir, vel) = if reversal {
        let d = unit_random(rng, 0.0);
        let dist = rng.random_range(20.0..400.0);
        let t = p0 - d * dist;
        (t, -d, d * rng.random_range(1.0..60.0))
    } else {
        let t = p0
            + Vec3::new(
                rng.random_range(-800.0..800.0),
                rng.random_range(-800.0..800.0),
                rng.random_range(-80.0..80.0),
            );
        let speed0 = if rng.random_range(0.0..1.0) < 0.2 {
            rng.random_range(0.0..0.4)
        } else {
            rng.random_range(0.0..60.0)
        };
        (t, unit_random(rng, 0.3), unit_random(rng, 0.3) * speed0)
    };
    let vmax: f64 = rng.random_range(20.0..80.0);
    let speed = if rng.random_range(0.0..1.0) < 0.4 {
        0.0
    } else {
        rng.random_range(0.0..vmax)
    };
    let cruise = speed + rng.random_range(0.0..1.0) * (vmax - speed);
    let amax = rng.random_range(2.0..10.0);
    let climb = if rng.random_range(0.0..1.0) < 0.5 {
        Some(rng.random_range(3.0..20.0))
    } else {
        None
    };
    let mut task = goto(id, target, dir, speed, cruise, vmax, amax, climb);
    if rng.random_range(0.0..1.0) < 0.5 {
        task.heading_mode = HeadingMode::Coordinated;
    }
    if rng.random_range(0.0..1.0) < 0.7 {
        task.target_heading_rad = Some(rng.random_range(-PI..PI));
    }
    let psi0 = rng.random_range(-PI..PI);
    let x0 = state(p0, vel, psi0);
    let chord = target - p0;
    let l = chord.norm();
    let sp = vel.norm();
    let d0 = if sp > TrajectoryConfig::default().hover_speed_threshold_ft_s {
        vel / sp
    } else {
        chord / l
    };
    // Tangent magnitudes as documented at `tangent_magnitudes`, recomputed here.
    let c = chord / l;
    let d1 = dir.normalize();
    let st = |v: f64| (1.0 + 3.5 * v * v / (amax * l)).max(1.0);
    // The start's 4-chord cap is lifted for a turn of more than 60° (fully at 90°).
    let turn = 2.0 * (0.5 - d0.dot(&c)).max(0.0);
    let (mut al, mut be) = (st(sp).min(4.0 + turn * st(sp)), st(speed).min(4.0));
    let r = ((al * d0.dot(&c).max(0.0)).powi(2) + (be * d1.dot(&c).max(0.0)).powi(2)).sqrt();
    if r > 3.0 {
        al *= 3.0 / r;
        be *= 3.0 / r;
    }
    let reference = RefPath {
        p0,
        m0: d0 * l * al,
        p1: target,
        m1: d1 * l * be,
    };
    let v_cap = vmax.min(cruise.max(sp).max(speed));
    Case {
        task,
        x0,
        reference,
        v_cap,
    }
}

fn smoothstep(s: f64) -> f64 {
    let s = s.clamp(0.0, 1.0);
    s * s * (3.0 - 2.0 * s)
}

/// The limits on the grid, on sampled set points, endpoints, arc length, heading and
/// finite differences, over 1200 seeded random start/target pairs.
#[test]
fn random_gotos_respect_limits_and_geometry() {
    let mut rng = ChaCha8Rng::seed_from_u64(20240611);
    let cfg = TrajectoryConfig::default();
    let yaw_rate = cfg.max_yaw_rate_deg_s * RAD_PER_DEG;
    let mut started_at_actual_speed = 0;
    let mut ended_at_target_speed = 0;
    let n_cases = 1200;
    for case_id in 0..n_cases {
        let Case {
            task,
            x0,
            reference: rp,
            v_cap,
        } = random_case(&mut rng, case_id);
        let mut g = generator();
        let t0 = rng.random_range(0.0..100.0);
        g.reset(&x0, t0).unwrap();
        let capacity = g.path.s.capacity();
        g.start_task(&task, &x0, t0)
            .unwrap_or_else(|e| panic!("case {case_id}: {e}"));
        // Planning reused the reserved buffers (no reallocation).
        assert_eq!(g.path.s.capacity(), capacity);
        assert_eq!(g.path.kappa_seg.capacity(), capacity);
        let a = task.max_accel_ft_s2;
        let p = &g.path;
        let n = p.s.len();
        assert!(n >= 17 && n <= cfg.max_grid_points, "grid size {n}");
        // Arc length against a fine polyline (total and at a few nodes).
        let l_ref = rp.polyline(0.0, 1.0, 100_000);
        assert!(
            (p.length_ft - l_ref).abs() <= 1e-6 * l_ref,
            "case {case_id}: length {} vs {l_ref}",
            p.length_ft
        );
        for _ in 0..3 {
            let i = rng.random_range(1..n);
            let s_ref = rp.polyline(0.0, p.u[i], 20_000);
            assert!(
                (p.s[i] - s_ref).abs() <= 1e-6 * l_ref,
                "case {case_id}: s[{i}] {} vs {s_ref}",
                p.s[i]
            );
        }
        // Limits on the grid, with κ from the reference derivatives.
        let start_speed = vel_of(&x0).norm();
        for i in 0..n {
            let v = p.v[i];
            // A start above the speed cap comes down along the envelope from the start
            // speed at a_max (SPEC §5: never stepped); the cap holds past it.
            let env2 = start_speed * start_speed - 2.0 * a * (p.s[i] - p.s[0]);
            let v_cap = if start_speed > v_cap && env2 > v_cap * v_cap {
                env2.sqrt()
            } else {
                v_cap
            };
            assert!(
                v >= 0.0 && v <= v_cap * (1.0 + 1e-12),
                "case {case_id}: v[{i}] = {v} > cap {v_cap}"
            );
            let k = rp.kappa(p.u[i]);
            assert!(
                !(v * v * k > a * (1.0 + 1e-6)),
                "case {case_id}: lateral {} > {a} at node {i}: v {v} k {k} kseg {:?} u {:?} cap {}",
                v * v * k,
                &p.kappa_seg[i.saturating_sub(1)..(i + 1).min(n - 1)],
                &p.u[i.saturating_sub(1)..(i + 2).min(n)],
                p.cap[i]
            );
            if let Some(c) = task.max_climb_ft_s {
                assert!(
                    (v * rp.tz(p.u[i])).abs() <= c * (1.0 + 1e-6),
                    "case {case_id}: climb at node {i}"
                );
            }
        }
        for i in 0..n - 1 {
            let ds = p.s[i + 1] - p.s[i];
            let spacing: f64 = cfg
                .grid_spacing_ft
                .max(p.length_ft / (cfg.max_grid_points / 2) as f64);
            assert!(ds >= 0.0 && ds <= 1.01 * spacing);
            if ds <= 0.0 {
                continue;
            }
            let acc = (p.v[i + 1].powi(2) - p.v[i].powi(2)) / (2.0 * ds);
            for j in [i, i + 1] {
                let lat = p.v[j].powi(2) * rp.kappa(p.u[j]);
                let lim = (a * a - lat * lat).max(0.0).sqrt();
                assert!(
                    acc.abs() <= lim + 1e-6 * a,
                    "case {case_id}: |dv/dt| {acc} > {lim} on segment {i}"
                );
            }
        }
        // Time-optimality: at every node some limit is active.
        for i in 0..n {
            let v = p.v[i];
            let rel = |x: f64, y: f64| (x - y).abs() <= 1e-9 * (1.0 + y.abs());
            let mut active = rel(v, p.cap[i]);
            if i == 0 {
                active |= rel(v, start_speed);
            }
            if i == n - 1 {
                active |= rel(v, task.target_speed_ft_s);
            }
            if i > 0 {
                let h = 2.0 * (p.s[i] - p.s[i - 1]);
                active |= rel(
                    v * v,
                    accel_limit_sq(p.v[i - 1].powi(2), h, p.kappa_seg[i - 1], a),
                );
            }
            if i + 1 < n {
                let h = 2.0 * (p.s[i + 1] - p.s[i]);
                active |= rel(
                    v * v,
                    accel_limit_sq(p.v[i + 1].powi(2), h, p.kappa_seg[i], a),
                );
            }
            assert!(
                active,
                "case {case_id}: node {i} of {n} has v = {v} with no active limit"
            );
        }
        if (p.v[0] - start_speed).abs() <= 1e-9 * (1.0 + start_speed) {
            started_at_actual_speed += 1;
        }
        if (p.v[n - 1] - task.target_speed_ft_s).abs() <= 1e-9 * (1.0 + task.target_speed_ft_s) {
            ended_at_target_speed += 1;
        }

        // Endpoints: position, direction and speed.
        let t_path = p.duration_s();
        let mut xs = [State::zeros(); 1];
        g.preview(t0, 0.0, &mut xs);
        assert!(
            (pos_of(&xs[0]) - rp.p0).norm() <= 1e-6,
            "case {case_id}: start position"
        );
        let v_start = vel_of(&xs[0]);
        assert!((v_start.norm() - p.v[0]).abs() <= 1e-9);
        if v_start.norm() > 1e-6 {
            assert!(
                (v_start.normalize() - rp.m0.normalize()).norm() <= 1e-6,
                "case {case_id}: start direction"
            );
        }
        g.preview(t0 + t_path, 0.0, &mut xs);
        assert!(
            (pos_of(&xs[0]) - rp.p1).norm() <= 1e-6,
            "case {case_id}: end position"
        );
        assert!(
            (vel_of(&xs[0]) - rp.m1.normalize() * p.v[n - 1]).norm() <= 1e-6,
            "case {case_id}: end velocity"
        );
        let t_heading = g.plan.heading.duration_s;

        // Sampled set points: on the path, within the limits, consistent derivatives.
        let course_at = |u: f64| {
            let d = rp.d1(u);
            d.y.atan2(d.x)
        };
        let horiz_frac = |u: f64| {
            let d = rp.d1(u);
            (d.x * d.x + d.y * d.y).sqrt() / d.norm()
        };
        let course0 = if horiz_frac(0.0) >= MIN_HORIZONTAL_TANGENT {
            course_at(0.0)
        } else {
            x0[ix::PSI]
        };
        let psi0 = x0[ix::PSI];
        let (h_start, h_target) = match task.heading_mode {
            HeadingMode::Absolute => (psi0, task.target_heading_rad.unwrap_or(psi0)),
            HeadingMode::Coordinated => (
                angle_diff(psi0, course0),
                task.target_heading_rad.unwrap_or(0.0),
            ),
        };
        let h_delta = angle_diff(h_target, h_start);
        let t_h_ref = t_path.max(1.5 * h_delta.abs() / yaw_rate);
        assert!((t_heading - t_h_ref).abs() <= 1e-12 * (1.0 + t_h_ref));
        let hd = 1e-6;
        for _ in 0..60 {
            let tau = rng.random_range(hd..t_path - hd);
            let mut x3 = [State::zeros(); 3];
            g.preview(t0 + tau - hd, hd, &mut x3);
            let x = x3[1];
            let pos = pos_of(&x);
            let vel = vel_of(&x);
            let v = vel.norm();
            // The node at or before tau brackets the reference Newton.
            let i =
                p.t.partition_point(|&t| t <= tau)
                    .saturating_sub(1)
                    .min(n - 2);
            let u = rp.nearest_u(&pos, 0.5 * (p.u[i] + p.u[i + 1]));
            assert!(
                (rp.pos(u) - pos).norm() <= 1e-6 * (1.0 + l_ref),
                "case {case_id}: sample off the path"
            );
            let k = rp.kappa(u);
            let lat = v * v * k;
            // Above the cap only in the start's deceleration envelope (see the grid check).
            let s_here = p.s[i];
            let env2 = start_speed * start_speed - 2.0 * a * (s_here - p.s[0]);
            let cap_here = if start_speed > v_cap && env2 > 0.0 {
                v_cap.max(env2.sqrt())
            } else {
                v_cap
            };
            assert!(
                v <= cap_here * (1.0 + 1e-9) + 1e-9,
                "case {case_id}: v {v} > {cap_here}"
            );
            assert!(
                !(lat > a * (1.0 + 1e-6)),
                "case {case_id}: sampled lateral {lat} > {a} at tau {tau}"
            );
            if let Some(c) = task.max_climb_ft_s {
                assert!(
                    vel.z.abs() <= c * (1.0 + 1e-6),
                    "case {case_id}: sampled climb {}",
                    vel.z
                );
            }
            let dvdt = (vel_of(&x3[2]).norm() - vel_of(&x3[0]).norm()) / (2.0 * hd);
            let lim = (a * a - lat * lat).max(0.0).sqrt();
            assert!(
                dvdt.abs() <= lim + 1e-6 * a + 1e-6,
                "case {case_id}: sampled |dv/dt| {dvdt} > {lim}"
            );
            // Velocity is the derivative of position.
            let fd = (pos_of(&x3[2]) - pos_of(&x3[0])) / (2.0 * hd);
            assert!(
                (fd - vel).norm() <= 1e-4 + 1e-6 * v,
                "case {case_id}: FD velocity {fd} vs {vel}"
            );
            if v > 1e-3 {
                let tangent = rp.d1(u).normalize();
                assert!(
                    (vel / v - tangent).norm() <= 1e-6,
                    "case {case_id}: velocity off the tangent"
                );
            }
            // Heading against the independent spline (and course in coordinated mode).
            let h = h_start + h_delta * smoothstep(tau / t_h_ref);
            let psi_ref = match task.heading_mode {
                HeadingMode::Absolute => h,
                HeadingMode::Coordinated => {
                    if horiz_frac(u) < MIN_HORIZONTAL_TANGENT * 1.01 {
                        continue;
                    }
                    course_at(u) + h
                }
            };
            assert!(
                angle_diff(x[ix::PSI], psi_ref).abs() <= 1e-7,
                "case {case_id}: heading"
            );
            assert!(x[ix::PSI] > -PI && x[ix::PSI] <= PI);
            let fd_psi = angle_diff(x3[2][ix::PSI], x3[0][ix::PSI]) / (2.0 * hd);
            let r = x[ix::PSI_DOT];
            assert!(
                (fd_psi - r).abs() <= 1e-4 * (1.0 + r.abs()),
                "case {case_id}: FD heading rate {fd_psi} vs {r}"
            );
            // Trim from the schedule at the commanded speed, attitude rates zero.
            let (roll, pitch, rpm) = schedule().at(v);
            assert_eq!((x[ix::PHI], x[ix::THETA], x[ix::RPM]), (roll, pitch, rpm));
            assert_eq!((x[ix::PHI_DOT], x[ix::THETA_DOT]), (0.0, 0.0));
        }
    }
    // The equality checks above are not vacuous.
    assert!(
        started_at_actual_speed > n_cases / 2,
        "{started_at_actual_speed}"
    );
    assert!(
        ended_at_target_speed > n_cases / 2,
        "{ended_at_target_speed}"
    );
}

/// A vehicle flying north with a target straight behind it, arriving southbound: the
/// path has a cusp, the vehicle stops there and reverses.
#[test]
fn collinear_reversal_stops_at_the_cusp() {
    let mut g = generator();
    let x0 = state(Vec3::new(0.0, 0.0, -100.0), Vec3::new(30.0, 0.0, 0.0), 0.0);
    g.reset(&x0, 0.0).unwrap();
    let task = goto(
        1,
        Vec3::new(-300.0, 0.0, -100.0),
        -Vec3::x(),
        0.0,
        40.0,
        50.0,
        5.0,
        None,
    );
    g.start_task(&task, &x0, 0.0).unwrap();
    let t_end = g.path.duration_s();
    assert!(t_end.is_finite() && t_end > 0.0);
    let mut xs = vec![State::zeros(); 20_001];
    g.preview(0.0, t_end / 20_000.0, &mut xs);
    let min_vx = xs.iter().map(|x| x[ix::VX]).fold(f64::INFINITY, f64::min);
    let max_x = xs
        .iter()
        .map(|x| x[ix::X])
        .fold(f64::NEG_INFINITY, f64::max);
    // Stops at the turn-around point (x = max) and flies south afterwards.
    assert!(min_vx < -20.0, "{min_vx}");
    let i_turn = xs.iter().position(|x| x[ix::X] == max_x).unwrap();
    assert!(
        vel_of(&xs[i_turn]).norm() < 1.0,
        "speed at the cusp {}",
        vel_of(&xs[i_turn]).norm()
    );
    // Kinematics: from 30 ft/s at 5 ft/s² the stop needs ≥ 90 ft.
    assert!(max_x >= 90.0 - 1e-6, "{max_x}");
    for x in &xs {
        assert!(x[ix::Y].abs() < 1e-9 && all_finite(x));
    }
}

#[test]
fn long_path_fits_the_grid() {
    let mut g = generator();
    let x0 = state(Vec3::new(0.0, 0.0, -100.0), Vec3::zeros(), 0.0);
    g.reset(&x0, 0.0).unwrap();
    let task = goto(
        1,
        Vec3::new(2000.0, 300.0, -150.0),
        Vec3::new(1.0, 0.3, 0.0),
        0.0,
        50.0,
        50.0,
        4.0,
        None,
    );
    g.start_task(&task, &x0, 0.0).unwrap();
    let p = &g.path;
    assert!(p.s.len() <= TrajectoryConfig::default().max_grid_points);
    let spacing = (p.length_ft / 4096.0).max(0.5);
    assert!(p.length_ft > 2000.0 && spacing < 0.52, "{}", p.length_ft);
    for w in p.s.windows(2) {
        assert!(w[1] - w[0] <= spacing + 1e-9);
    }
    // Cruise reached in the middle, time at least length / cruise.
    assert!(p.v.iter().cloned().fold(0.0, f64::max) >= 50.0 - 1e-9);
    assert!(p.duration_s() > p.length_ft / 50.0);
}

#[test]
fn heading_turns_the_short_way_round() {
    let cfg = TrajectoryConfig::default();
    // Hover: −179° to 179° is a 2° turn through ±180°.
    let mut g = generator();
    let x0 = state(
        Vec3::new(10.0, 0.0, -50.0),
        Vec3::zeros(),
        (-179f64).to_radians(),
    );
    g.reset(&x0, 0.0).unwrap();
    g.start_task(
        &hover(
            1,
            Vec3::new(10.0, 0.0, -50.0),
            3.0,
            Some(179f64.to_radians()),
        ),
        &x0,
        0.0,
    )
    .unwrap();
    let mut xs = vec![State::zeros(); 400];
    g.preview(0.0, 0.01, &mut xs);
    for x in &xs {
        assert!(angle_diff(x[ix::PSI], (-179f64).to_radians()).abs() <= 2f64.to_radians() + 1e-12);
        assert!(
            x[ix::PSI_DOT] <= 0.0
                && x[ix::PSI_DOT] >= -cfg.max_yaw_rate_deg_s.to_radians() * (1.0 + 1e-12)
        );
        assert!(x[ix::PSI] > -PI && x[ix::PSI] <= PI);
    }
    assert!(angle_diff(xs[399][ix::PSI], 179f64.to_radians()).abs() < 1e-12);
    // Goto in absolute mode, the same wrap.
    let mut g = generator();
    g.reset(&x0, 0.0).unwrap();
    let mut t = goto(
        2,
        Vec3::new(200.0, 50.0, -50.0),
        Vec3::x(),
        0.0,
        20.0,
        30.0,
        4.0,
        None,
    );
    t.target_heading_rad = Some(179f64.to_radians());
    g.start_task(&t, &x0, 0.0).unwrap();
    let t_end = g.path_end_time_s().unwrap();
    g.preview(0.0, t_end / 399.0, &mut xs);
    for x in &xs {
        assert!(angle_diff(x[ix::PSI], (-179f64).to_radians()).abs() <= 2f64.to_radians() + 1e-12);
    }
    assert!(angle_diff(xs[399][ix::PSI], 179f64.to_radians()).abs() < 1e-9);
    // A 90° hover turn peaks at the max yaw rate and takes 1.5·Δψ/rate.
    let mut g = generator();
    let x1 = state(Vec3::zeros(), Vec3::zeros(), 0.0);
    g.reset(&x1, 0.0).unwrap();
    g.start_task(&hover(3, Vec3::zeros(), 1.0, Some(PI / 2.0)), &x1, 0.0)
        .unwrap();
    let rate = cfg.max_yaw_rate_deg_s.to_radians();
    let t_turn = 1.5 * (PI / 2.0) / rate;
    assert!((g.path_end_time_s().unwrap() - t_turn).abs() < 1e-12);
    let mut xm = [State::zeros(); 1];
    g.preview(t_turn / 2.0, 0.0, &mut xm);
    assert!((xm[0][ix::PSI_DOT] - rate).abs() < 1e-12);
}

/// Perfect tracking through a task: step with the actual state equal to the set point.
fn run_tracking(
    g: &mut TrajectoryGenerator,
    t0: f64,
    dt: f64,
    steps: usize,
) -> (Vec<State>, Vec<(usize, TaskStatus)>) {
    let mut xs = Vec::with_capacity(steps);
    let mut statuses = Vec::new();
    let mut xd = State::zeros();
    let mut pre = [State::zeros(); 1];
    for k in 0..steps {
        let t = t0 + k as f64 * dt;
        g.preview(t, dt, &mut pre);
        if let Some(s) = g.step(t, &pre[0], &mut xd) {
            statuses.push((k, s));
        }
        xs.push(xd);
    }
    (xs, statuses)
}

#[test]
fn idle_continues_straight_and_hover_stays_put() {
    let mut g = generator();
    let x0 = state(Vec3::new(0.0, 0.0, -80.0), Vec3::new(0.0, 10.0, 0.0), 0.3);
    g.reset(&x0, 5.0).unwrap();
    let dir = Vec3::new(1.0, 1.0, -0.2).normalize();
    let mut task = goto(
        7,
        Vec3::new(300.0, 200.0, -100.0),
        dir,
        30.0,
        35.0,
        50.0,
        5.0,
        None,
    );
    task.heading_mode = HeadingMode::Coordinated;
    g.start_task(&task, &x0, 5.0).unwrap();
    let t_end = g.path_end_time_s().unwrap();
    let dt = 0.02;
    let steps = ((t_end - 5.0) / dt) as usize + 1000;
    let (xs, st) = run_tracking(&mut g, 5.0, dt, steps);
    assert_eq!(st.len(), 1);
    let (k_done, status) = st[0];
    assert_eq!(status, TaskStatus::Success { task_id: 7 });
    assert!(5.0 + k_done as f64 * dt >= t_end && 5.0 + (k_done as f64 - 1.0) * dt < t_end);
    assert_eq!(g.current_task_id(), None);
    // After the end: straight line at the target velocity, heading = course + 0 offset.
    let course = dir.y.atan2(dir.x);
    for (k, x) in xs.iter().enumerate().skip(k_done) {
        let t = 5.0 + k as f64 * dt;
        let expect = task.target_pos_ned_ft + dir * 30.0 * (t - (5.0 + g.path.duration_s()));
        assert!(
            (pos_of(x) - expect).norm() < 1e-6,
            "{}",
            (pos_of(x) - expect).norm()
        );
        assert!((vel_of(x) - dir * 30.0).norm() < 1e-9);
        assert!(angle_diff(x[ix::PSI], course).abs() < 1e-9 && x[ix::PSI_DOT].abs() < 1e-12);
    }
    // Hover, then idle: stays put at the target with zero velocity.
    let hov = hover(8, Vec3::new(50.0, 60.0, -90.0), 2.0, None);
    let t1 = 5.0 + steps as f64 * dt;
    let xa = xs[steps - 1];
    g.start_task(&hov, &xa, t1).unwrap();
    let (xs2, st2) = run_tracking(&mut g, t1, dt, 500);
    assert_eq!(st2.len(), 1);
    assert_eq!(st2[0].1, TaskStatus::Success { task_id: 8 });
    for x in &xs2 {
        assert_eq!(pos_of(x), hov.target_pos_ned_ft);
        assert_eq!(vel_of(x), Vec3::zeros());
        assert!(angle_diff(x[ix::PSI], xa[ix::PSI]).abs() < 1e-12);
    }
    // reset() is a hover at the actual position.
    let mut g = generator();
    let xr = state(Vec3::new(1.0, 2.0, -3.0), Vec3::new(5.0, 0.0, 0.0), -2.0);
    g.reset(&xr, 0.0).unwrap();
    let mut out = [State::zeros(); 3];
    g.preview(0.0, 100.0, &mut out);
    for x in &out {
        assert_eq!(pos_of(x), pos_of(&xr));
        assert_eq!(vel_of(x), Vec3::zeros());
        assert_eq!(x[ix::PSI], -2.0);
        assert_eq!(x[ix::RPM], schedule().at(0.0).2);
    }
}

#[test]
fn hold_keeps_the_set_point_velocity_and_heading() {
    let mut g = generator();
    let x0 = state(Vec3::zeros(), Vec3::zeros(), 0.0);
    g.reset(&x0, 0.0).unwrap();
    let dir = Vec3::new(0.0, 1.0, 0.0);
    let mut task = goto(
        1,
        Vec3::new(100.0, 300.0, 0.0),
        dir,
        20.0,
        20.0,
        40.0,
        5.0,
        None,
    );
    task.target_heading_rad = Some(1.0);
    g.start_task(&task, &x0, 0.0).unwrap();
    let t_end = g.path_end_time_s().unwrap();
    let (xs, st) = run_tracking(&mut g, 0.0, 0.02, ((t_end + 1.0) / 0.02) as usize);
    assert_eq!(st.len(), 1);
    let t1 = 0.02 * xs.len() as f64;
    let mut before = [State::zeros(); 1];
    g.preview(t1, 0.0, &mut before);
    g.start_task(&hold(2, 4.0), &xs[xs.len() - 1], t1).unwrap();
    let (ys, st2) = run_tracking(&mut g, t1, 0.02, 300);
    assert_eq!(st2, vec![(200, TaskStatus::Success { task_id: 2 })]);
    for (k, y) in ys.iter().enumerate() {
        let expect = pos_of(&before[0]) + dir * 20.0 * (k as f64 * 0.02);
        assert!((pos_of(y) - expect).norm() < 1e-9);
        assert!((vel_of(y) - dir * 20.0).norm() < 1e-9);
        assert!((y[ix::PSI] - 1.0).abs() < 1e-12);
    }
}

#[test]
fn completion_success_and_which_tolerance_failed() {
    let cfg = TrajectoryConfig::default();
    let dt = 0.02;
    let setup = || {
        let mut g = generator();
        let x0 = state(Vec3::zeros(), Vec3::zeros(), 0.0);
        g.reset(&x0, 0.0).unwrap();
        let mut t = goto(
            3,
            Vec3::new(60.0, 0.0, 0.0),
            Vec3::x(),
            0.0,
            10.0,
            20.0,
            4.0,
            None,
        );
        t.target_heading_rad = Some(0.5);
        g.start_task(&t, &x0, 0.0).unwrap();
        g
    };
    // Perturb the actual state relative to the set point after the path.
    let run = |perturb: &dyn Fn(&mut State, f64)| {
        let mut g = setup();
        let t_check = g.path_end_time_s().unwrap();
        let mut xd = State::zeros();
        let mut pre = [State::zeros(); 1];
        for k in 0..5000 {
            let t = k as f64 * dt;
            g.preview(t, dt, &mut pre);
            let mut xa = pre[0];
            perturb(&mut xa, t - t_check);
            if let Some(s) = g.step(t, &xa, &mut xd) {
                return (s, t - t_check);
            }
        }
        panic!("no status");
    };
    let (s, dtc) = run(&|_, _| {});
    assert_eq!(s, TaskStatus::Success { task_id: 3 });
    assert!(dtc >= 0.0 && dtc < dt);
    let pos_off = cfg.pos_tol_ft * 1.01;
    let cases: [(&str, Vec3, f64, f64, Option<FailureReason>); 6] = [
        (
            "position",
            Vec3::new(0.0, pos_off / 2f64.sqrt(), pos_off / 2f64.sqrt()),
            0.0,
            0.0,
            Some(FailureReason::PositionTolerance),
        ),
        (
            "speed",
            Vec3::zeros(),
            cfg.speed_tol_ft_s * 1.01,
            0.0,
            Some(FailureReason::SpeedTolerance),
        ),
        (
            "heading",
            Vec3::zeros(),
            0.0,
            cfg.heading_tol_deg.to_radians() * 1.01,
            Some(FailureReason::HeadingTolerance),
        ),
        (
            "pos+heading",
            Vec3::new(pos_off, 0.0, 0.0),
            0.0,
            1.0,
            Some(FailureReason::PositionTolerance),
        ),
        (
            "speed+heading",
            Vec3::zeros(),
            3.0,
            -1.0,
            Some(FailureReason::SpeedTolerance),
        ),
        (
            "inside",
            Vec3::new(0.0, 0.0, cfg.pos_tol_ft * 0.99),
            cfg.speed_tol_ft_s * 0.99,
            cfg.heading_tol_deg.to_radians() * 0.99,
            None,
        ),
    ];
    for (name, dp, dv, dpsi, expect) in cases {
        let (s, dtc) = run(&|x: &mut State, _| {
            x[ix::X] += dp.x;
            x[ix::Y] += dp.y;
            x[ix::Z] += dp.z;
            x[ix::VY] += dv;
            x[ix::PSI] = wrap_pi(x[ix::PSI] + dpsi);
        });
        match expect {
            Some(reason) => {
                assert_eq!(s, TaskStatus::Failure { task_id: 3, reason }, "{name}");
                assert!(
                    dtc >= cfg.settle_timeout_s && dtc < cfg.settle_timeout_s + dt,
                    "{name}: {dtc}"
                );
            }
            None => assert_eq!(s, TaskStatus::Success { task_id: 3 }, "{name}"),
        }
    }
    // Success as soon as within tolerance during the settle time.
    let (s, dtc) = run(&|x: &mut State, since: f64| {
        if since < 3.0 {
            x[ix::X] += 10.0;
        }
    });
    assert_eq!(s, TaskStatus::Success { task_id: 3 });
    assert!(dtc >= 3.0 && dtc < 3.0 + dt);
    // Non-finite actual state never succeeds.
    let (s, _) = run(&|x: &mut State, _| x[ix::VX] = f64::NAN);
    assert_eq!(
        s,
        TaskStatus::Failure {
            task_id: 3,
            reason: FailureReason::SpeedTolerance
        }
    );
}

#[test]
fn preview_equals_stepping() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for case_id in 0..20 {
        let Case { task, x0, .. } = random_case(&mut rng, case_id);
        let mut g = generator();
        g.reset(&x0, 1.0).unwrap();
        g.start_task(&task, &x0, 1.0).unwrap();
        let dt = 0.02;
        let horizon = ((g.path_end_time_s().unwrap() - 1.0) / dt) as usize + 100;
        let mut pv = vec![State::zeros(); horizon];
        g.preview(1.0, dt, &mut pv);
        let snapshot = g.clone();
        let (xs, st) = run_tracking(&mut g, 1.0, dt, horizon);
        assert_eq!(st.len(), 1, "case {case_id}");
        for k in 0..horizon {
            assert_eq!(xs[k], pv[k], "case {case_id} step {k}");
        }
        // A preview taken mid-way from the clone matches too (preview changed nothing).
        let mut pv2 = vec![State::zeros(); 10];
        snapshot.preview(1.0 + 50.0 * dt, dt, &mut pv2);
        for k in 0..10 {
            assert!((pv2[k] - xs[50 + k]).norm() < 1e-9, "case {case_id}");
        }
    }
}

#[test]
fn degenerate_tasks() {
    let mut g = generator();
    let x0 = state(Vec3::new(5.0, 5.0, -20.0), Vec3::new(3.0, 0.0, 0.0), 0.2);
    g.reset(&x0, 0.0).unwrap();
    let mut before = [State::zeros(); 1];
    g.preview(1.0, 0.0, &mut before);
    let mut bad = goto(
        4,
        Vec3::new(f64::NAN, 0.0, 0.0),
        Vec3::x(),
        0.0,
        10.0,
        20.0,
        4.0,
        None,
    );
    assert!(matches!(
        g.start_task(&bad, &x0, 1.0),
        Err(AmtcError::Infeasible(_))
    ));
    let mut xd = State::zeros();
    assert_eq!(
        g.step(1.0, &x0, &mut xd),
        Some(TaskStatus::Failure {
            task_id: 4,
            reason: FailureReason::Infeasible
        })
    );
    assert_eq!(xd, before[0]);
    assert_eq!(g.step(1.02, &x0, &mut xd), None);
    for t in [
        Task {
            target_dir_ned: Vec3::zeros(),
            target_pos_ned_ft: Vec3::x(),
            ..bad.clone()
        },
        Task {
            max_accel_ft_s2: 0.0,
            target_pos_ned_ft: Vec3::x(),
            ..bad.clone()
        },
        Task {
            target_speed_ft_s: 30.0,
            target_pos_ned_ft: Vec3::x(),
            ..bad.clone()
        },
        Task {
            max_climb_ft_s: Some(f64::NAN),
            target_pos_ned_ft: Vec3::x(),
            ..bad.clone()
        },
        Task {
            kind: TaskKind::Hover,
            duration_s: -1.0,
            target_pos_ned_ft: Vec3::x(),
            ..bad.clone()
        },
    ] {
        assert!(g.start_task(&t, &x0, 1.0).is_err());
        assert!(matches!(
            g.step(1.0, &x0, &mut xd),
            Some(TaskStatus::Failure {
                reason: FailureReason::Infeasible,
                ..
            })
        ));
    }
    // Zero-length goto: the completion check runs at once.
    bad.target_pos_ned_ft = pos_of(&x0);
    bad.target_speed_ft_s = 3.0;
    g.start_task(&bad, &x0, 2.0).unwrap();
    assert_eq!(
        g.step(2.0, &x0, &mut xd),
        Some(TaskStatus::Success { task_id: 4 })
    );
    assert_eq!(pos_of(&xd), pos_of(&x0));
    // A non-finite time never panics.
    let mut out = [State::zeros(); 2];
    g.preview(f64::NAN, 0.02, &mut out);
    g.step(f64::INFINITY, &x0, &mut xd);
}

#[test]
fn trim_schedule_interpolates_and_validates() {
    let s = schedule();
    assert_eq!(s.at(-5.0), (0.03, 0.02, 850.0));
    assert_eq!(s.at(80.0), (-0.01, -0.11, 865.0));
    let (r, p, n) = s.at(35.0);
    assert!((r - 0.0).abs() < 1e-15 && (p - (-0.075)).abs() < 1e-15 && (n - 857.5).abs() < 1e-12);
    assert_eq!(s.at(f64::NAN), (0.03, 0.02, 850.0));
    assert!(TrimSchedule::new(vec![], vec![], vec![], vec![]).is_err());
    assert!(TrimSchedule::new(vec![0.0, 0.0], vec![0.0; 2], vec![0.0; 2], vec![850.0; 2]).is_err());
    assert!(TrimSchedule::new(
        vec![0.0, f64::NAN],
        vec![0.0; 2],
        vec![0.0; 2],
        vec![850.0; 2]
    )
    .is_err());
    assert!(TrimSchedule::new(vec![0.0], vec![0.0; 2], vec![0.0], vec![850.0]).is_err());
    assert!(TrimSchedule::new(vec![0.0], vec![0.0], vec![0.0], vec![0.0]).is_err());
    let json = serde_json::to_string(&s).unwrap();
    assert_eq!(serde_json::from_str::<TrimSchedule>(&json).unwrap(), s);
    assert!(serde_json::from_str::<TrimSchedule>(
        r#"{"speeds_ft_s":[1,0],"roll_rad":[0,0],"pitch_rad":[0,0],"rpm":[1,1]}"#
    )
    .is_err());
    let mut c = TrajectoryConfig::default();
    assert!(c.validate().is_ok());
    c.pos_tol_ft = f64::NAN;
    assert!(
        matches!(c.validate(), Err(AmtcError::Config { ref field, .. }) if field == "pos_tol_ft")
    );
    assert!(toml::from_str::<TrajectoryConfig>("pos_tol_ft = 3.0\nbogus = 1").is_err());
    assert_eq!(
        toml::from_str::<TrajectoryConfig>("pos_tol_ft = 3.0")
            .unwrap()
            .pos_tol_ft,
        3.0
    );
}

// ---------------------------------------------------------------------------------------
// Jerk-limited profile and attitude feed-forward (SPEC §5, issue 11)
// ---------------------------------------------------------------------------------------

fn ff_generator(window_s: f64) -> TrajectoryGenerator {
    let cfg = TrajectoryConfig {
        jerk_window_s: window_s,
        attitude_feedforward: true,
        ..TrajectoryConfig::default()
    };
    TrajectoryGenerator::new(cfg, schedule()).unwrap()
}

/// Largest per-step change of the set point's acceleration over a run of `steps`
/// (perfect tracking, one task after another), and the accelerations.
fn accel_steps(g: &mut TrajectoryGenerator, t0: f64, dt: f64, steps: usize) -> (f64, Vec<Vec3>) {
    let mut a: Vec<Vec3> = Vec::with_capacity(steps);
    let mut xd = State::zeros();
    let mut pre = [State::zeros(); 1];
    let mut worst: f64 = 0.0;
    for k in 0..steps {
        let t = t0 + k as f64 * dt;
        g.preview(t, dt, &mut pre);
        let _ = g.step(t, &pre[0], &mut xd);
        let ak = g.acceleration(t);
        if let Some(prev) = a.last() {
            worst = worst.max((ak - prev).norm());
        }
        a.push(ak);
    }
    (worst, a)
}

#[test]
fn smoothed_profile_has_continuous_acceleration_and_bounded_jerk() {
    // Straight line from hover to 40 ft/s and back to a stop: the raw profile's acceleration
    // steps by a_max at every switch; the averaged one changes by at most 2·a_max/T·dt.
    let (amax, tw, dt) = (5.0, 0.6, 0.02);
    let task = goto(
        1,
        Vec3::new(800.0, 0.0, -50.0),
        Vec3::x(),
        0.0,
        40.0,
        40.0,
        amax,
        None,
    );
    let x0 = state(Vec3::new(0.0, 0.0, -50.0), Vec3::zeros(), 0.0);
    let run = |mut g: TrajectoryGenerator| {
        g.reset(&x0, 0.0).unwrap();
        g.start_task(&task, &x0, 0.0).unwrap();
        let n = ((g.path_end_time_s().unwrap() + 5.0) / dt) as usize;
        accel_steps(&mut g, 0.0, dt, n)
    };
    let (raw_step, _) = run(ff_generator(0.0));
    let (smooth_step, acc) = run(ff_generator(tw));
    let bound = 2.0 * amax / tw * dt;
    eprintln!("max |Δa| per step: raw {raw_step:.3}, smoothed {smooth_step:.4} (bound {bound:.4})");
    assert!(
        raw_step > 0.9 * amax,
        "the raw profile should step: {raw_step}"
    );
    assert!(
        smooth_step <= bound * (1.0 + 1e-6),
        "{smooth_step} > {bound}"
    );
    // the limits still hold: |a| ≤ a_max along the line
    let amax_seen = acc.iter().map(|a| a.norm()).fold(0.0, f64::max);
    assert!(amax_seen <= amax * (1.0 + 1e-9), "{amax_seen}");
    assert!(amax_seen > 0.95 * amax, "{amax_seen}");
}

#[test]
fn smoothed_set_points_are_consistent_derivatives() {
    // velocity = d(position)/dt and acceleration = d(velocity)/dt by central differences,
    // over seeded random gotos (curved paths, climbs, reversals).
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let h = 1e-3;
    for case_id in 0..40 {
        let Case { task, x0, .. } = random_case(&mut rng, case_id);
        let mut g = ff_generator(0.5);
        g.reset(&x0, 1.0).unwrap();
        if g.start_task(&task, &x0, 1.0).is_err() {
            continue;
        }
        let end = g.path_end_time_s().unwrap();
        for k in 0..200 {
            let t = 1.0 + (end - 1.0) * (k as f64 + 0.37) / 200.0;
            let (p_p, v_p, _, _, _) = g.kinematics(t + h);
            let (p_m, v_m, _, _, _) = g.kinematics(t - h);
            let (p, v, a, _, _) = g.kinematics(t);
            // The lateral acceleration steps where the path's ends meet the straight
            // extrapolation (Hermite end curvature, docs/tracking.md): skip samples whose
            // difference straddles an end.
            let near_end = |q: Vec3| (p - q).norm() <= 3.0 * h * v.norm() + 1e-6;
            if near_end(task.target_pos_ned_ft) || near_end(pos_of(&x0)) {
                continue;
            }
            let v_fd = (p_p - p_m) / (2.0 * h);
            let a_fd = (v_p - v_m) / (2.0 * h);
            let scale = 1.0 + v.norm();
            assert!(
                (v_fd - v).norm() < 2e-3 * scale,
                "case {case_id} t {t}: v {v:?} fd {v_fd:?}"
            );
            assert!(
                (a_fd - a).norm() < 2e-2 * (1.0 + a.norm()),
                "case {case_id} t {t} (end {end}): v {} a {a:?} fd {a_fd:?}, len {}, T {}",
                v.norm(),
                g.path.length_ft,
                g.path.smooth_t
            );
        }
    }
}

#[test]
fn acceleration_is_continuous_across_task_boundaries() {
    // goto at speed into a second goto that accelerates on a turn: the second path starts
    // from the actual velocity and the current set-point acceleration.
    let (dt, tw) = (0.02, 0.6);
    let mut g = ff_generator(tw);
    let x0 = state(Vec3::new(0.0, 0.0, -50.0), Vec3::new(20.0, 0.0, 0.0), 0.0);
    g.reset(&x0, 0.0).unwrap();
    // a short first leg that ends while still accelerating (too short to reach 50 ft/s)
    let t1 = goto(
        1,
        Vec3::new(60.0, 0.0, -50.0),
        Vec3::x(),
        50.0,
        50.0,
        55.0,
        5.0,
        None,
    );
    let t2 = goto(
        2,
        Vec3::new(500.0, 200.0, -50.0),
        Vec3::new(1.0, 1.0, 0.0),
        30.0,
        30.0,
        55.0,
        5.0,
        None,
    );
    g.start_task(&t1, &x0, 0.0).unwrap();
    let mut xd = State::zeros();
    let mut t = 0.0;
    let mut pre = [State::zeros(); 1];
    let mut a_prev = g.acceleration(0.0);
    let mut worst: f64 = 0.0;
    let mut switched_at = None;
    for k in 0..4000 {
        t = k as f64 * dt;
        g.preview(t, dt, &mut pre);
        let st = g.step(t, &pre[0], &mut xd);
        let a = g.acceleration(t);
        worst = worst.max((a - a_prev).norm());
        a_prev = a;
        if st.is_some() && switched_at.is_none() {
            // the next task starts from the set point (perfect tracking) at the next step
            switched_at = Some(t);
            let mut x = xd;
            x[ix::PSI] = 0.0;
            g.start_task(&t2, &x, t + dt).unwrap();
        }
        if switched_at.is_some() && g.current_task_id().is_none() {
            break;
        }
    }
    let ts = switched_at.expect("first task ended");
    eprintln!("boundary at {ts:.2} s, t end {t:.2}; max |Δa| per step {worst:.4}");
    // Curvature adds v²κ changes; the bound is the along-track jerk limit plus that margin.
    assert!(worst < 2.0 * 5.0 / tw * dt * 2.5, "{worst}");
}

#[test]
fn attitude_feedforward_is_the_tilt_and_its_rates_are_derivatives() {
    let (amax, tw, dt) = (5.0, 0.6, 0.02);
    let task = goto(
        1,
        Vec3::new(600.0, 150.0, -50.0),
        Vec3::x(),
        0.0,
        40.0,
        40.0,
        amax,
        None,
    );
    let x0 = state(Vec3::new(0.0, 0.0, -50.0), Vec3::zeros(), 0.0);
    let mut g = ff_generator(tw);
    g.reset(&x0, 0.0).unwrap();
    g.start_task(&task, &x0, 0.0).unwrap();
    let n = ((g.path_end_time_s().unwrap() + 2.0) / dt) as usize;
    let mut pv = vec![State::zeros(); n];
    g.preview(0.0, dt, &mut pv);
    let mut max_pitch_tilt: f64 = 0.0;
    let mut max_step: f64 = 0.0;
    for k in 1..n - 1 {
        let t = k as f64 * dt;
        let x = &pv[k];
        let (_, v, a, psi, _) = g.kinematics(t);
        let (r0, p0, _) = schedule().at(v.norm());
        let a_fwd = psi.cos() * a.x + psi.sin() * a.y;
        let a_right = -psi.sin() * a.x + psi.cos() * a.y;
        let g0 = crate::units::G_FT_S2;
        assert!((x[ix::THETA] - (p0 - (a_fwd / g0).atan())).abs() < 1e-12);
        assert!((x[ix::PHI] - (r0 + (a_right / g0).atan())).abs() < 1e-12);
        max_pitch_tilt = max_pitch_tilt.max((x[ix::THETA] - p0).abs());
        // rates against the set points' own finite differences over a control step
        let th_rate = (pv[k + 1][ix::THETA] - pv[k - 1][ix::THETA]) / (2.0 * dt);
        let ph_rate = (pv[k + 1][ix::PHI] - pv[k - 1][ix::PHI]) / (2.0 * dt);
        assert!(
            (th_rate - x[ix::THETA_DOT]).abs() < 0.02,
            "t {t}: {th_rate} vs {}",
            x[ix::THETA_DOT]
        );
        assert!(
            (ph_rate - x[ix::PHI_DOT]).abs() < 0.02,
            "t {t}: {ph_rate} vs {}",
            x[ix::PHI_DOT]
        );
        max_step = max_step.max((pv[k][ix::THETA] - pv[k - 1][ix::THETA]).abs());
    }
    // the tilt is there (≈ atan(5/32.2) = 8.8°) and it never steps
    assert!(max_pitch_tilt > 0.14, "{max_pitch_tilt}");
    assert!(max_step < 0.01, "{max_step}");
    // without the jerk limit the same feed-forward steps by ~atan(a_max/g) at a switch
    let mut raw = ff_generator(0.0);
    raw.reset(&x0, 0.0).unwrap();
    raw.start_task(&task, &x0, 0.0).unwrap();
    let mut pr = vec![State::zeros(); n];
    raw.preview(0.0, dt, &mut pr);
    let raw_step = (1..n)
        .map(|k| (pr[k][ix::THETA] - pr[k - 1][ix::THETA]).abs())
        .fold(0.0, f64::max);
    assert!(raw_step > 0.1, "{raw_step}");
}

#[test]
fn preview_equals_stepping_with_feedforward() {
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    for case_id in 0..10 {
        let Case { task, x0, .. } = random_case(&mut rng, case_id);
        let mut g = ff_generator(0.6);
        g.reset(&x0, 1.0).unwrap();
        if g.start_task(&task, &x0, 1.0).is_err() {
            continue;
        }
        let dt = 0.02;
        let horizon = ((g.path_end_time_s().unwrap() - 1.0) / dt) as usize + 50;
        let mut pv = vec![State::zeros(); horizon];
        g.preview(1.0, dt, &mut pv);
        let (xs, _) = run_tracking(&mut g, 1.0, dt, horizon);
        for k in 0..horizon {
            assert_eq!(xs[k], pv[k], "case {case_id} step {k}");
        }
    }
}
