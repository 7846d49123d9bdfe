//! The geofence on the path to be flown (issue 12): a plan whose waypoints are all inside
//! the fence but whose path (a corner's overshoot) leaves it is refused at load and at
//! re-plan, naming the task and the point, with the queue unchanged. The overshoot is
//! measured independently by flying the trajectory generator over the same task.

use crate::mission::task::Task;
use crate::mission::*;
use crate::state::{ix, State, Vec3};
use crate::trajectory::{TrajectoryConfig, TrajectoryGenerator, TrimSchedule};

const FENCE_R: f64 = 1000.0;

/// East at 50 ft/s to a waypoint 900 ft out, then back to the start: the turn-around
/// overshoots the first waypoint, past the fence's 1000 ft radius.
fn corner_json() -> String {
    format!(
        r#"{{"geofence": {{"radius_ft": {FENCE_R}, "min_altitude_ft": 10, "max_altitude_ft": 500}},
 "sections": [{{"limits": {{"max_speed_ft_s": 50, "max_accel_ft_s2": 4}},
   "commands": [
     {{"goto": {{"position_ned_ft": [0, 900, -50], "speed_ft_s": 50}}}},
     {{"goto_hover": {{"position_ned_ft": [0, 0, -50], "speed_ft_s": 50}}}}
   ]}}]}}"#
    )
}

/// The same turn-around at 20 ft/s from 600 ft out: the overshoot stays inside.
fn gentle_json() -> String {
    corner_json()
        .replace("\"speed_ft_s\": 50}", "\"speed_ft_s\": 20}")
        .replace("[0, 900, -50]", "[0, 600, -50]")
}

fn planner(m: &Mission) -> MissionPlanner {
    let mut p = MissionPlanner::new(
        m.geofence,
        Vec3::new(0.0, 0.0, -50.0),
        0.0,
        FailurePolicy::Continue,
    );
    p.set_fence_margin(5.0);
    p
}

/// The largest distance from the start the generator's set points reach flying `task`
/// from `x` (independent of the planner's check: the generator's own path and profile).
fn flown_radius(task: &Task, x: &State) -> f64 {
    let schedule = TrimSchedule::new(
        vec![0.0, 50.0],
        vec![0.0, 0.0],
        vec![0.0, 0.0],
        vec![850.0, 850.0],
    )
    .expect("schedule");
    let mut g = TrajectoryGenerator::new(TrajectoryConfig::default(), schedule).expect("gen");
    g.start_task(task, x, 0.0).expect("task plans");
    let mut xd = State::zeros();
    let mut r_max = 0.0_f64;
    for k in 0..20_000 {
        let _ = g.step(k as f64 * 0.02, &xd.clone(), &mut xd);
        r_max = r_max.max(xd[ix::X].hypot(xd[ix::Y]));
    }
    r_max
}

#[test]
fn a_plan_whose_path_leaves_the_fence_is_refused_at_load_naming_the_task_and_the_point() {
    let m = Mission::from_json(&corner_json(), "corner").expect("parses");
    // Every waypoint is inside the fence: a waypoint-only check accepts this plan.
    for s in &m.sections {
        for c in &s.commands {
            let p = match c {
                Command::Goto(g) => g.position_ned_ft,
                Command::GotoHover(g) => g.position_ned_ft,
                _ => continue,
            };
            let v = Vec3::new(p[0], p[1], p[2]);
            assert!(m
                .geofence
                .violation(&Vec3::new(0.0, 0.0, -50.0), &v)
                .is_none());
        }
    }
    // The path flown past the corner does leave it (the generator, flown).
    let wide = Mission::from_json(
        &corner_json().replace("\"radius_ft\": 1000", "\"radius_ft\": 5000"),
        "wide",
    )
    .expect("parses");
    let mut p_wide = planner(&wide);
    p_wide
        .load(&wide)
        .expect("inside a wider fence the plan loads");
    let tasks: Vec<Task> = p_wide.queue().cloned().collect();
    let second = tasks[1].clone();
    let mut x = State::zeros();
    x[ix::Y] = 900.0;
    x[ix::Z] = -50.0;
    x[ix::VY] = 50.0;
    let r = flown_radius(&second, &x);
    eprintln!("the generator's set points reach {r:.0} ft from the start (fence {FENCE_R} ft)");
    assert!(r > FENCE_R, "the fixture must overshoot: {r}");

    let mut p = planner(&m);
    let e = p.load(&m).expect_err("refused").to_string();
    eprintln!("{e}");
    assert!(e.contains("commands[1].goto_hover.position_ned_ft"), "{e}");
    assert!(e.contains("task 1 "), "{e}");
    assert!(e.contains("leaves the fence at ["), "{e}");
    assert_eq!(p.queue_len(), 0, "queue unchanged");
}

#[test]
fn a_replan_whose_path_leaves_the_fence_is_refused_with_the_queue_unchanged() {
    let ok = Mission::from_json(&gentle_json(), "gentle").expect("parses");
    let mut p = planner(&ok);
    p.load(&ok).expect("loads");
    let before: Vec<Task> = p.queue().cloned().collect();
    let bad = Mission::from_json(&corner_json(), "corner").expect("parses");
    let x = {
        let mut x = State::zeros();
        x[ix::Z] = -50.0;
        x
    };
    for how in [
        ReplanHow::Append,
        ReplanHow::ReplaceAfterCurrent,
        ReplanHow::ReplaceNow,
    ] {
        let e = p
            .replan(how, &bad.sections, &x, 1.0)
            .expect_err("refused")
            .to_string();
        assert!(e.contains("leaves the fence at ["), "{how:?}: {e}");
        let after: Vec<Task> = p.queue().cloned().collect();
        assert_eq!(after, before, "{how:?}: queue changed");
    }
    // And a re-plan from speed toward the fence edge: from 50 ft/s east at 900 ft, a
    // goto back whose path overshoots is refused too (replace_now from the actual state).
    let mut xs = State::zeros();
    xs[ix::Y] = 900.0;
    xs[ix::Z] = -50.0;
    xs[ix::VY] = 50.0;
    let back = Mission::from_json(
        r#"{"geofence": {"radius_ft": 1000, "min_altitude_ft": 10, "max_altitude_ft": 500},
        "sections": [{"limits": {"max_speed_ft_s": 50, "max_accel_ft_s2": 4},
        "commands": [{"goto_hover": {"position_ned_ft": [0, 0, -50]}}]}]}"#,
        "back",
    )
    .expect("parses");
    let e = p
        .replan(ReplanHow::ReplaceNow, &back.sections, &xs, 2.0)
        .expect_err("refused")
        .to_string();
    assert!(e.contains("leaves the fence"), "{e}");
    assert_eq!(p.queue().cloned().collect::<Vec<_>>(), before);
}
