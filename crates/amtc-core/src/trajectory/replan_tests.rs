//! Re-plans from any state (SPEC §5, issue 12): a new path starts from the actual velocity
//! and the set point's acceleration, and a speed above the new section's limit comes down
//! at the allowed deceleration. Property test over seeded random re-plans.

use super::*;
use crate::mission::task::{HeadingMode, Task, TaskKind};
use crate::state::{ix, State, Vec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn goto(id: u32, to: Vec3, dir: Vec3, v_end: f64, v_max: f64, a_max: f64) -> Task {
    Task {
        id,
        command_index: id,
        kind: TaskKind::Goto,
        duration_s: 10.0,
        target_pos_ned_ft: to,
        target_dir_ned: dir,
        target_heading_rad: None,
        heading_mode: HeadingMode::Absolute,
        target_speed_ft_s: v_end,
        cruise_speed_ft_s: v_max,
        max_speed_ft_s: v_max,
        max_accel_ft_s2: a_max,
        max_climb_ft_s: None,
    }
}

fn speed(x: &State) -> f64 {
    Vec3::new(x[ix::VX], x[ix::VY], x[ix::VZ]).norm()
}

/// Random re-plans: a first goto at up to 55 ft/s, re-planned at a random time into a
/// random section (max speed 10–55 ft/s, acceleration 2–6 ft/s², a target 300–1500 ft
/// away in any horizontal direction). The set point is the vehicle (perfect tracking).
/// Per 20 ms step, the set point's speed may change by at most 1.5·a_max·dt and its
/// along-track acceleration by at most 3·(2·a_max/T)·dt — a_max the larger of the two
/// sections', T the jerk window, 2·a_max/T the profile's jerk bound. Measured over the
/// 300 cases: at most 0.75 and 0.45 of these bounds. Before the start tangent of a sharp
/// turn was let grow past 4 chords, 11 of the 300 (turns of 69–159° from 40–54 ft/s)
/// exceeded the speed bound by up to 8 %: the path turned before the set point could
/// brake, and the jerk window's average of the clipped start decelerated beyond a_max
/// (docs/safety.md). The old profile clipped a start above the limit in one step: up to
/// 42 ft/s here, 300 times the bound.
#[test]
fn replans_at_random_times_into_random_sections_never_step_speed_or_acceleration() {
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    let cfg = TrajectoryConfig {
        jerk_window_s: 0.6,
        attitude_feedforward: true,
        ..TrajectoryConfig::default()
    };
    let schedule = TrimSchedule::new(
        vec![0.0, 20.0, 50.0],
        vec![0.0, 0.0, 0.0],
        vec![0.0, -0.02, -0.08],
        vec![850.0, 850.0, 850.0],
    )
    .expect("schedule");
    let dt = 0.02;
    let tt = cfg.jerk_window_s;
    let n_cases = 300;
    let (mut fast_starts, mut worst_dv, mut worst_da) = (0, 0.0_f64, 0.0_f64);
    let mut worst_vec = 0.0_f64;
    let mut old_steps = Vec::new();
    let mut failures: Vec<String> = Vec::new();
    for case in 0..n_cases {
        let mut g = TrajectoryGenerator::new(cfg.clone(), schedule.clone()).expect("gen");
        let v1 = rng.random_range(20.0..55.0);
        let a1 = rng.random_range(3.0..6.0);
        let mut x = State::zeros();
        x[ix::Z] = -100.0;
        x[ix::RPM] = 850.0;
        g.reset(&x, 0.0).expect("reset");
        let far = Vec3::new(3000.0, 0.0, -100.0);
        g.start_task(&goto(0, far, Vec3::new(1.0, 0.0, 0.0), v1, v1, a1), &x, 0.0)
            .expect("first task");
        let t_r: f64 = rng.random_range(2.0..25.0);
        let k_r = (t_r / dt).round() as usize;
        let v2 = rng.random_range(10.0..55.0);
        let a2 = rng.random_range(2.0..6.0);
        let bearing = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
        let dist = rng.random_range(300.0..1500.0);
        let v_end = if rng.random_bool(0.5) {
            0.0
        } else {
            rng.random_range(0.0..v2)
        };
        let mut xs = Vec::new();
        for k in 0..k_r + (6.0 / dt) as usize {
            let t = k as f64 * dt;
            // The vehicle (perfect tracking) is where the set point is now.
            let x_prev = x;
            let _ = g.step(t, &x_prev, &mut x);
            if k == k_r {
                let p = Vec3::new(x[ix::X], x[ix::Y], x[ix::Z]);
                let to = p + Vec3::new(bearing.cos(), bearing.sin(), 0.0) * dist;
                let dir = Vec3::new(bearing.cos(), bearing.sin(), 0.0);
                let s0 = speed(&x);
                if s0 > v2 + 1.0 {
                    fast_starts += 1;
                    // What the old profile did: the speed clipped to the cap at once.
                    old_steps.push(s0 - v2);
                }
                // The planner refuses a re-plan whose straight-line speed change does not
                // fit (mission::expand); so do we.
                if (s0 * s0 - v_end * v_end).abs() / (2.0 * a2) > dist {
                    break;
                }
                g.start_task(&goto(1, to, dir, v_end, v2, a2), &x, t)
                    .unwrap_or_else(|e| panic!("case {case}: {e}"));
                let x_act = x;
                let _ = g.step(t, &x_act, &mut x);
            }
            xs.push(x);
        }
        let a_max = a1.max(a2);
        let jerk = 2.0 * a_max / tt;
        // Around the re-plan: 1 s before to 3 s after.
        let lo = k_r.saturating_sub((1.0 / dt) as usize).max(2);
        let hi = (k_r + (3.0 / dt) as usize).min(xs.len() - 1);
        for k in lo..hi {
            let dv = (speed(&xs[k + 1]) - speed(&xs[k])).abs();
            let vel = |i: usize| Vec3::new(xs[i][ix::VX], xs[i][ix::VY], xs[i][ix::VZ]);
            let acc0 = (vel(k) - vel(k - 1)) / dt;
            let acc1 = (vel(k + 1) - vel(k)) / dt;
            let da_vec = (acc1 - acc0).norm();
            // Along-track acceleration (the speed profile's, which the jerk limit smooths).
            let along = |i: usize| (speed(&xs[i + 1]) - speed(&xs[i])) / dt;
            let da = (along(k) - along(k - 1)).abs();
            worst_vec = worst_vec.max(da_vec);
            let (dv_b, da_b) = (a_max * dt * 1.5 + 1e-9, 3.0 * jerk * dt);
            worst_dv = worst_dv.max(dv / dv_b);
            worst_da = worst_da.max(da / da_b);
            if dv > dv_b || da > da_b {
                failures.push(format!(
                    "case {case}: at t = {:.2} s (re-plan at {t_r:.2} s, {:.1} -> limit {v2:.1} ft/s, a {a2:.1}, bearing {:.0}°, {dist:.0} ft, end {v_end:.1}): speed step {dv:.3} (bound {dv_b:.3}), acceleration step {da:.3} (bound {da_b:.3})",
                    k as f64 * dt,
                    speed(&xs[k_r.min(xs.len() - 1)]),
                    bearing.to_degrees()
                ));
                break;
            }
        }
    }
    assert!(
        failures.is_empty(),
        "{} of {n_cases} re-plans step:\n{}",
        failures.len(),
        failures.join("\n")
    );
    let old_worst = old_steps.iter().copied().fold(0.0, f64::max);
    eprintln!(
        "{n_cases} re-plans, {fast_starts} from above the new limit; worst vector acceleration step {worst_vec:.3} ft/s²; worst speed step {worst_dv:.2} \
         and acceleration step {worst_da:.2} of their bounds; the old profile would have stepped \
         the speed by up to {old_worst:.1} ft/s in one step"
    );
    // The property is exercised where the old behaviour failed it: many re-plans start
    // above the new limit, where clipping steps the speed far beyond a_max·dt.
    assert!(fast_starts >= n_cases / 5, "only {fast_starts} fast starts");
    let bound_max = 6.0 * 0.02 * 1.5;
    assert!(
        old_steps.iter().filter(|s| **s > 10.0 * bound_max).count() >= fast_starts / 2,
        "the old steps would mostly fail the bound"
    );
}
