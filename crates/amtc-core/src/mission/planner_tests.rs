//! Tests of the mission planner (SPEC §4). Expected values are computed here from the
//! mission's numbers and kinematics, independently of the expansion code.

use super::*;
use crate::mission::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::{FRAC_PI_2, PI};

/// The paper example as the Python scenario loader writes it (`json.dumps` of the YAML).
const PAPER_JSON: &str = r#"{"geofence": {"radius_ft": 5000, "min_altitude_ft": 10, "max_altitude_ft": 500},
 "sections": [{"limits": {"max_speed_ft_s": 55, "max_accel_ft_s2": 5},
   "commands": [
     {"hover": {"duration_s": 5}},
     {"goto": {"position_ned_ft": [400, 0, -50], "speed_ft_s": 20}},
     {"goto": {"position_ned_ft": [1500, 0, -50], "speed_ft_s": 50, "heading_mode": "coordinated"}},
     {"hold": {"duration_s": 10}},
     {"goto_hover": {"position_ned_ft": [2200, 300, -60], "heading_deg": 90, "heading_mode": "absolute"}}
   ]}]}"#;

const START: [f64; 3] = [0.0, 0.0, -50.0];

fn start() -> Vec3 {
    Vec3::new(START[0], START[1], START[2])
}

fn paper() -> Mission {
    Mission::from_json(PAPER_JSON, "paper.yaml").expect("paper mission parses")
}

fn planner(policy: FailurePolicy) -> MissionPlanner {
    MissionPlanner::new(paper().geofence, start(), 0.0, policy)
}

fn loaded(policy: FailurePolicy) -> MissionPlanner {
    let mut p = planner(policy);
    p.load(&paper()).expect("paper mission loads");
    p
}

fn state(pos: [f64; 3], vel: [f64; 3], psi: f64) -> State {
    let mut x = State::zeros();
    x[ix::X] = pos[0];
    x[ix::Y] = pos[1];
    x[ix::Z] = pos[2];
    x[ix::VX] = vel[0];
    x[ix::VY] = vel[1];
    x[ix::VZ] = vel[2];
    x[ix::PSI] = psi;
    x[ix::RPM] = 850.0;
    x
}

fn assert_vec(a: &Vec3, b: &Vec3, tol: f64, what: &str) {
    assert!((a - b).norm() <= tol, "{what}: {a:?} != {b:?}");
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * (1.0 + b.abs())
}

fn config_field(e: &AmtcError) -> (&str, &str, &str, &str) {
    match e {
        AmtcError::Config {
            source_name,
            field,
            value,
            reason,
        } => (source_name, field, value, reason),
        other => panic!("expected a Config error, got {other:?}"),
    }
}

// ------------------------------------------------------------------ expansion

#[test]
fn paper_example_expands_to_six_tasks() {
    let p = loaded(FailurePolicy::Continue);
    let t: Vec<&Task> = p.queue().collect();
    assert_eq!(t.len(), 6);
    assert_eq!(paper().task_count(), 6);
    let kinds: Vec<TaskKind> = t.iter().map(|t| t.kind).collect();
    use TaskKind::*;
    assert_eq!(kinds, [Hover, Goto, Goto, Hold, Goto, Hover]);
    let ids: Vec<u32> = t.iter().map(|t| t.id).collect();
    assert_eq!(ids, [0, 1, 2, 3, 4, 5]);
    let cmds: Vec<u32> = t.iter().map(|t| t.command_index).collect();
    assert_eq!(cmds, [0, 1, 2, 3, 4, 4]);
    let a = 5.0;
    let x = Vec3::x();

    // 0: hover 5 s at the start, keeping the heading.
    assert_vec(&t[0].target_pos_ned_ft, &start(), 0.0, "hover pos");
    assert_eq!(
        (
            t[0].duration_s,
            t[0].target_speed_ft_s,
            t[0].target_heading_rad
        ),
        (5.0, 0.0, None)
    );
    assert_eq!(t[0].heading_mode, HeadingMode::Absolute);

    // 1: goto 400 ft north at 20 ft/s from rest: accelerate 20/a s over 20²/(2a) ft, cruise the rest.
    assert_vec(
        &t[1].target_pos_ned_ft,
        &Vec3::new(400.0, 0.0, -50.0),
        0.0,
        "goto1 pos",
    );
    assert_vec(&t[1].target_dir_ned, &x, 1e-15, "goto1 dir");
    assert_eq!(
        (t[1].target_speed_ft_s, t[1].cruise_speed_ft_s),
        (20.0, 20.0)
    );
    assert_eq!(
        (t[1].target_heading_rad, t[1].heading_mode),
        (None, HeadingMode::Absolute)
    );
    assert!(close(
        t[1].duration_s,
        20.0 / a + (400.0 - 400.0 / (2.0 * a)) / 20.0,
        1e-12
    ));

    // 2: 1100 ft more at 50 ft/s, coordinated with a zero offset.
    assert_vec(
        &t[2].target_pos_ned_ft,
        &Vec3::new(1500.0, 0.0, -50.0),
        0.0,
        "goto2 pos",
    );
    assert_vec(&t[2].target_dir_ned, &x, 1e-15, "goto2 dir");
    assert_eq!(
        (
            t[2].target_speed_ft_s,
            t[2].heading_mode,
            t[2].target_heading_rad
        ),
        (50.0, HeadingMode::Coordinated, None)
    );
    let d_acc = (50.0f64.powi(2) - 20.0f64.powi(2)) / (2.0 * a);
    assert!(close(
        t[2].duration_s,
        30.0 / a + (1100.0 - d_acc) / 50.0,
        1e-12
    ));

    // 3: hold 10 s at 50 ft/s north: ends 500 ft further.
    assert_vec(
        &t[3].target_pos_ned_ft,
        &Vec3::new(2000.0, 0.0, -50.0),
        1e-12,
        "hold pos",
    );
    assert_vec(&t[3].target_dir_ned, &x, 1e-15, "hold dir");
    assert_eq!(
        (
            t[3].duration_s,
            t[3].target_speed_ft_s,
            t[3].target_heading_rad
        ),
        (10.0, 50.0, None)
    );

    // 4: goto_hover: arrive at rest, cruise = tail speed 50, heading 90° absolute.
    let wp = Vec3::new(2200.0, 300.0, -60.0);
    let d = wp - Vec3::new(2000.0, 0.0, -50.0);
    assert_vec(&t[4].target_pos_ned_ft, &wp, 0.0, "goto_hover pos");
    assert_vec(
        &t[4].target_dir_ned,
        &(d / d.norm()),
        1e-15,
        "goto_hover dir",
    );
    assert_eq!(
        (t[4].target_speed_ft_s, t[4].cruise_speed_ft_s),
        (0.0, 50.0)
    );
    assert_eq!(t[4].heading_mode, HeadingMode::Absolute);
    assert!((t[4].target_heading_rad.unwrap() - FRAC_PI_2).abs() < 1e-15);
    assert!(close(
        t[4].duration_s,
        50.0 / a + (d.norm() - 2500.0 / (2.0 * a)) / 50.0,
        1e-12
    ));

    // 5: settle hover at the waypoint, default hover_s, holding 90°.
    assert_vec(&t[5].target_pos_ned_ft, &wp, 0.0, "settle pos");
    assert_eq!(
        (t[5].kind, t[5].duration_s, t[5].target_speed_ft_s),
        (Hover, DEFAULT_GOTO_HOVER_S, 0.0)
    );
    assert!((t[5].target_heading_rad.unwrap() - FRAC_PI_2).abs() < 1e-15);
    assert_vec(
        &t[5].target_dir_ned,
        &(d / d.norm()),
        1e-15,
        "settle dir = last motion",
    );

    for task in &t {
        assert_eq!(
            (
                task.max_speed_ft_s,
                task.max_accel_ft_s2,
                task.max_climb_ft_s
            ),
            (55.0, 5.0, None)
        );
    }
    let tail = p.tail();
    assert_vec(&tail.pos_ned_ft, &wp, 0.0, "tail pos");
    assert_eq!(tail.speed_ft_s, 0.0);
    assert!((tail.heading_rad - FRAC_PI_2).abs() < 1e-15);
}

#[test]
fn coordinated_offset_and_absolute_headings() {
    let json = r#"{"geofence": {"radius_ft": 5000, "min_altitude_ft": 10, "max_altitude_ft": 500},
      "sections": [{"limits": {"max_speed_ft_s": 55, "max_accel_ft_s2": 5, "max_climb_ft_s": 10},
       "commands": [
        {"goto": {"position_ned_ft": [0, 300, -50], "speed_ft_s": 20, "heading_deg": 30, "heading_mode": "coordinated"}},
        {"hover": {"duration_s": 2}},
        {"goto_hover": {"position_ned_ft": [-300, 300, -50], "speed_ft_s": 10, "heading_mode": "coordinated", "hover_s": 3}},
        {"hover": {"duration_s": 1, "heading_deg": -170}},
        {"goto": {"position_ned_ft": [-300, 0, -50], "speed_ft_s": 10, "heading_deg": 270}}
       ]}]}"#;
    let m = Mission::from_json(json, "t").unwrap();
    let mut p = MissionPlanner::new(m.geofence, start(), 0.0, FailurePolicy::Continue);
    p.load(&m).unwrap();
    let t: Vec<Task> = p.queue().cloned().collect();
    assert_eq!(t.len(), 6);
    // Offset stays an offset in the task; the tail heading is course (east, 90°) + 30°.
    assert_eq!(t[0].heading_mode, HeadingMode::Coordinated);
    assert!((t[0].target_heading_rad.unwrap() - 30f64.to_radians()).abs() < 1e-15);
    // The hover keeps the heading (None); the goto_hover's settle hover holds course west (180°) + 0.
    assert_eq!(t[1].target_heading_rad, None);
    assert_eq!(t[2].target_heading_rad, None);
    assert_eq!(t[3].kind, TaskKind::Hover);
    assert!((t[3].target_heading_rad.unwrap().abs() - PI).abs() < 1e-12);
    assert_eq!(t[3].duration_s, 3.0);
    // -170° stays -170°; 270° wraps to -90°.
    assert!((t[4].target_heading_rad.unwrap() - (-170f64).to_radians()).abs() < 1e-15);
    assert!((t[5].target_heading_rad.unwrap() - (-FRAC_PI_2)).abs() < 1e-15);
    assert!((p.tail().heading_rad + FRAC_PI_2).abs() < 1e-15);
    assert_eq!(t[5].max_climb_ft_s, Some(10.0));
}

#[test]
fn leg_time_matches_integrated_profile() {
    // Independent: integrate dt = ds / v(s) over the bang–coast–bang profile.
    let cases = [
        (400.0, 0.0, 20.0, 20.0, 5.0),
        (1100.0, 20.0, 50.0, 50.0, 5.0),
        (360.0, 50.0, 50.0, 0.0, 5.0),
        (100.0, 0.0, 50.0, 0.0, 5.0),  // triangle: cruise not reached
        (500.0, 50.0, 10.0, 0.0, 4.0), // slow down to a low cruise, then stop
        (300.0, 30.0, 10.0, 10.0, 3.0),
    ];
    for &(l, v0, vc, v1, a) in &cases {
        let n = 400_000;
        let h = l / n as f64;
        let mut t = 0.0;
        for k in 0..n {
            let s = (k as f64 + 0.5) * h;
            let v_start = if v0 <= vc {
                (v0 * v0 + 2.0 * a * s).sqrt().min(vc)
            } else {
                (v0 * v0 - 2.0 * a * s).max(0.0).sqrt().max(vc)
            };
            let v = v_start.min((v1 * v1 + 2.0 * a * (l - s)).sqrt());
            t += h / v;
        }
        let est = leg_time_s(l, v0, vc, v1, a);
        assert!(
            (est - t).abs() < 2e-3 * t,
            "L={l} v0={v0} vc={vc} v1={v1}: {est} vs {t}"
        );
    }
}

// ------------------------------------------------------------------ rejection

/// Load a first valid mission (so there is something to keep), then the bad one, and
/// check the error's key path and that the plan is exactly as before.
fn assert_rejected(bad: &Mission, field: &str, reason_has: &str) -> AmtcError {
    // A first mission that ends where it starts (a hover at the start, heading 0), with
    // one task outstanding and one queued, so the bad mission expands as on a fresh planner.
    let mut p = planner(FailurePolicy::Continue);
    let mut first = paper();
    first.sections[0].commands = vec![
        Command::Hover(HoverCmd {
            duration_s: 1.0,
            heading_deg: None
        });
        2
    ];
    p.load(&first).unwrap();
    let _ = p.next_task(1.0);
    assert_eq!(p.tail(), TailContext::hover(start(), 0.0));
    let before = p.plan.clone();
    let n_events = p.events().len();
    let e = p.load(bad).expect_err("must be rejected");
    let (src, f, _, reason) = config_field(&e);
    assert_eq!(src, "mission");
    assert_eq!(f, field, "reason: {reason}");
    assert!(
        reason.contains(reason_has),
        "reason {reason:?} lacks {reason_has:?}"
    );
    assert_eq!(p.plan, before, "plan changed by a rejected load");
    assert_eq!(p.events().len(), n_events + 1);
    match &p.events()[n_events].kind {
        PlannerEventKind::CommandRejected { field: ef, .. } => assert_eq!(ef, field),
        k => panic!("expected CommandRejected, got {k:?}"),
    }
    // The rejected mission also fails on a fresh planner, leaving it empty.
    let mut fresh = planner(FailurePolicy::Continue);
    let before = fresh.plan.clone();
    assert!(fresh.load(bad).is_err());
    assert_eq!(fresh.plan, before);
    e
}

fn with_cmd(i: usize, c: Command) -> Mission {
    let mut m = paper();
    m.sections[0].commands[i] = c;
    m
}

fn goto_cmd(pos: [f64; 3], speed: f64) -> Command {
    Command::Goto(GotoCmd {
        position_ned_ft: pos,
        speed_ft_s: speed,
        heading_deg: None,
        heading_mode: None,
    })
}

#[test]
fn speed_over_limit_is_rejected_with_key_path() {
    let e = assert_rejected(
        &with_cmd(2, goto_cmd([1500.0, 0.0, -50.0], 60.0)),
        "sections[0].commands[2].goto.speed_ft_s",
        "exceeds the section's max_speed_ft_s 55",
    );
    assert_eq!(config_field(&e).2, "60");
    // At the limit exactly is fine.
    let mut p = planner(FailurePolicy::Continue);
    p.load(&with_cmd(2, goto_cmd([1500.0, 0.0, -50.0], 55.0)))
        .unwrap();
}

#[test]
fn non_finite_and_non_positive_values_are_rejected() {
    let gp = "sections[0].commands[1].goto";
    assert_rejected(
        &with_cmd(1, goto_cmd([f64::NAN, 0.0, -50.0], 20.0)),
        &format!("{gp}.position_ned_ft"),
        "finite",
    );
    assert_rejected(
        &with_cmd(1, goto_cmd([400.0, 0.0, f64::INFINITY], 20.0)),
        &format!("{gp}.position_ned_ft"),
        "finite",
    );
    assert_rejected(
        &with_cmd(1, goto_cmd([400.0, 0.0, -50.0], f64::NAN)),
        &format!("{gp}.speed_ft_s"),
        "finite",
    );
    assert_rejected(
        &with_cmd(1, goto_cmd([400.0, 0.0, -50.0], f64::INFINITY)),
        &format!("{gp}.speed_ft_s"),
        "finite",
    );
    assert_rejected(
        &with_cmd(1, goto_cmd([400.0, 0.0, -50.0], 0.0)),
        &format!("{gp}.speed_ft_s"),
        "> 0",
    );
    assert_rejected(
        &with_cmd(1, goto_cmd([400.0, 0.0, -50.0], -5.0)),
        &format!("{gp}.speed_ft_s"),
        "> 0",
    );
    let hp = "sections[0].commands[0].hover";
    for d in [f64::NAN, 0.0, -1.0, f64::INFINITY] {
        assert_rejected(
            &with_cmd(
                0,
                Command::Hover(HoverCmd {
                    duration_s: d,
                    heading_deg: None,
                }),
            ),
            &format!("{hp}.duration_s"),
            "> 0",
        );
        assert_rejected(
            &with_cmd(3, Command::Hold(HoldCmd { duration_s: d })),
            "sections[0].commands[3].hold.duration_s",
            "> 0",
        );
    }
    assert_rejected(
        &with_cmd(
            0,
            Command::Hover(HoverCmd {
                duration_s: 1.0,
                heading_deg: Some(f64::NAN),
            }),
        ),
        &format!("{hp}.heading_deg"),
        "finite",
    );
    let mut m = paper();
    if let Command::GotoHover(g) = &mut m.sections[0].commands[4] {
        g.hover_s = Some(f64::NAN);
    }
    assert_rejected(&m, "sections[0].commands[4].goto_hover.hover_s", "> 0");
    if let Command::GotoHover(g) = &mut m.sections[0].commands[4] {
        g.hover_s = None;
        g.speed_ft_s = Some(f64::NAN);
    }
    assert_rejected(
        &m,
        "sections[0].commands[4].goto_hover.speed_ft_s",
        "finite",
    );
}

#[test]
fn geofence_violations_are_rejected() {
    let path = "sections[0].commands[4].goto_hover.position_ned_ft";
    let gh = |pos| {
        Command::GotoHover(GotoHoverCmd {
            position_ned_ft: pos,
            speed_ft_s: None,
            heading_deg: None,
            heading_mode: None,
            hover_s: None,
        })
    };
    // 3000² + 4000² = 5000²: on the radius is inside, just beyond is out.
    let mut p = planner(FailurePolicy::Continue);
    p.load(&with_cmd(4, gh([3000.0, 4000.0, -60.0]))).unwrap();
    assert_rejected(&with_cmd(4, gh([3000.0, 4000.1, -60.0])), path, "radius");
    assert_rejected(
        &with_cmd(4, gh([2200.0, 300.0, -9.9])),
        path,
        "below the geofence min_altitude_ft 10",
    );
    assert_rejected(
        &with_cmd(4, gh([2200.0, 300.0, -500.1])),
        path,
        "above the geofence max_altitude_ft 500",
    );
    // A hold that would carry the vehicle out of the fence.
    assert_rejected(
        &with_cmd(3, Command::Hold(HoldCmd { duration_s: 80.0 })),
        "sections[0].commands[3].hold.duration_s",
        "radius",
    );
    // NaN is outside on every axis (the check itself, apart from the finiteness check).
    let g = paper().geofence;
    for p in [
        Vec3::new(f64::NAN, 0.0, -50.0),
        Vec3::new(0.0, f64::NAN, -50.0),
        Vec3::new(0.0, 0.0, f64::NAN),
    ] {
        assert!(g.violation(&start(), &p).is_some(), "{p:?}");
    }
    assert!(g.violation(&start(), &Vec3::new(0.0, 0.0, -50.0)).is_none());
    // The radius is about the start position, not the origin.
    let shifted = Vec3::new(4000.0, 0.0, -50.0);
    let mut p = MissionPlanner::new(paper().geofence, shifted, 0.0, FailurePolicy::Continue);
    let mut m = paper();
    m.sections[0].commands = vec![goto_cmd([8500.0, 0.0, -50.0], 20.0)];
    p.load(&m).unwrap();
}

#[test]
fn bad_limits_and_geofence_are_rejected() {
    let mut m = paper();
    m.sections[0].limits.max_speed_ft_s = 0.0;
    assert_rejected(&m, "sections[0].limits.max_speed_ft_s", "> 0");
    let mut m = paper();
    m.sections[0].limits.max_accel_ft_s2 = f64::NAN;
    assert_rejected(&m, "sections[0].limits.max_accel_ft_s2", "> 0");
    let mut m = paper();
    m.sections[0].limits.max_climb_ft_s = Some(-1.0);
    assert_rejected(&m, "sections[0].limits.max_climb_ft_s", "> 0");
    let mut m = paper();
    m.geofence.radius_ft = f64::NAN;
    assert_rejected(&m, "geofence.radius_ft", "> 0");
    let mut m = paper();
    m.geofence.max_altitude_ft = 5.0;
    assert_rejected(
        &m,
        "geofence.max_altitude_ft",
        "greater than min_altitude_ft",
    );
}

#[test]
fn kinematic_violations_are_rejected() {
    // Second section with a lower speed limit: the hold would keep 50 ft/s.
    let mut m = paper();
    let rest = m.sections[0].commands.split_off(3);
    m.sections.push(Section {
        limits: Limits {
            max_speed_ft_s: 40.0,
            max_accel_ft_s2: 5.0,
            max_climb_ft_s: None,
        },
        commands: rest,
    });
    assert_rejected(&m, "sections[1].commands[0].hold", "max_speed_ft_s 40");
    // Climb-rate limit: 100 ft up over a 100 ft north leg at 20 ft/s climbs at 20/√2.
    let mut m = paper();
    m.sections[0].limits.max_climb_ft_s = Some(10.0);
    m.sections[0].commands[1] = goto_cmd([100.0, 0.0, -150.0], 20.0);
    assert_rejected(
        &m,
        "sections[0].commands[1].goto.speed_ft_s",
        "max_climb_ft_s 10",
    );
    // Not enough room to reach 50 ft/s from 20: needs 210 ft.
    assert_rejected(
        &with_cmd(2, goto_cmd([600.0, 0.0, -50.0], 50.0)),
        "sections[0].commands[2].goto.speed_ft_s",
        "needs 210.0 ft",
    );
    // Not enough room to stop from 50 ft/s (needs 250 ft) after the hold.
    let gh = Command::GotoHover(GotoHoverCmd {
        position_ned_ft: [2200.0, 0.0, -50.0],
        speed_ft_s: None,
        heading_deg: None,
        heading_mode: None,
        hover_s: None,
    });
    assert_rejected(
        &with_cmd(4, gh),
        "sections[0].commands[4].goto_hover.position_ned_ft",
        "needs 250.0 ft",
    );
    // Zero-length leg and a vertical coordinated leg.
    assert_rejected(
        &with_cmd(1, goto_cmd([0.0, 0.0, -50.0], 1.0)),
        "sections[0].commands[1].goto.position_ned_ft",
        "at least",
    );
    let vertical = Command::Goto(GotoCmd {
        position_ned_ft: [0.0, 0.0, -150.0],
        speed_ft_s: 5.0,
        heading_deg: None,
        heading_mode: Some(HeadingMode::Coordinated),
    });
    assert_rejected(
        &with_cmd(1, vertical),
        "sections[0].commands[1].goto.heading_mode",
        "not vertical",
    );
}

#[test]
fn mission_is_all_or_nothing() {
    // Only the third command is bad; the first two must not be queued either.
    let mut p = planner(FailurePolicy::Continue);
    let before = p.plan.clone();
    let e = p
        .load(&with_cmd(2, goto_cmd([1500.0, 0.0, -50.0], 56.0)))
        .unwrap_err();
    assert_eq!(
        config_field(&e).1,
        "sections[0].commands[2].goto.speed_ft_s"
    );
    assert_eq!(p.plan, before);
    assert_eq!(p.queue().count(), 0);
    // Ids and command indices were not consumed.
    p.load(&paper()).unwrap();
    assert_eq!(
        p.queue().next().map(|t| (t.id, t.command_index)),
        Some((0, 0))
    );
    assert!(matches!(
        p.events()[1].kind,
        PlannerEventKind::MissionLoaded { tasks: 6 }
    ));
}

// ------------------------------------------------------------------ JSON

#[test]
fn json_errors_name_the_key() {
    let sub = |from: &str, to: &str| {
        assert!(PAPER_JSON.contains(from));
        PAPER_JSON.replacen(from, to, 1)
    };
    let cases = [
        (
            sub(r#""speed_ft_s": 50"#, r#""speeed_ft_s": 50"#),
            "sections[0].commands[2].goto.speeed_ft_s",
            "unknown field",
        ),
        (
            sub(r#""speed_ft_s": 50"#, r#""speed_ft_s": "fast""#),
            "sections[0].commands[2].goto.speed_ft_s",
            "f64",
        ),
        (
            sub(r#"{"hold": "#, r#"{"loiter": "#),
            "sections[0].commands[3].loiter",
            "unknown command",
        ),
        (
            sub(
                r#""max_accel_ft_s2": 5"#,
                r#""max_accel_ft_s2": 5, "jerk": 1"#,
            ),
            "sections[0].limits.jerk",
            "unknown field",
        ),
        (
            sub(r#""radius_ft": 5000, "#, ""),
            "geofence.radius_ft",
            "missing",
        ),
        (
            sub(r#"[400, 0, -50]"#, r#"[400, 0]"#),
            "sections[0].commands[1].goto.position_ned_ft",
            "length",
        ),
        (
            sub(
                r#""heading_mode": "coordinated""#,
                r#""heading_mode": "sideways""#,
            ),
            "sections[0].commands[2].goto.heading_mode",
            "unknown variant",
        ),
        (sub(r#""geofence""#, r#""fence""#), "fence", "unknown field"),
        (
            sub(
                r#"{"hover": {"duration_s": 5}}"#,
                r#"{"hover": {"duration_s": 5}, "hold": {"duration_s": 1}}"#,
            ),
            "sections[0].commands[0]",
            "exactly one key",
        ),
    ];
    for (json, field, reason_has) in &cases {
        let e = Mission::from_json(json, "scenarios/paper.yaml").unwrap_err();
        let (src, f, _, reason) = config_field(&e);
        assert_eq!(src, "scenarios/paper.yaml");
        assert_eq!(f, *field, "{reason}");
        assert!(
            reason.contains(reason_has),
            "{f}: {reason:?} lacks {reason_has:?}"
        );
    }
    // Python's json.dumps writes NaN as a bare token, which is not JSON.
    let e = Mission::from_json(&sub("[400, 0, -50]", "[NaN, 0, -50]"), "s").unwrap_err();
    assert!(config_field(&e).3.contains("invalid JSON"));
}

#[test]
fn json_round_trip_and_shape() {
    let m = paper();
    let back = Mission::from_json(&m.to_json(), "x").unwrap();
    assert_eq!(back, m);
    // Optional fields left out are not written back as nulls; nulls are accepted.
    assert!(!m.to_json().contains("null"));
    let with_nulls = PAPER_JSON.replacen(
        r#"{"duration_s": 5}"#,
        r#"{"duration_s": 5, "heading_deg": null}"#,
        1,
    );
    assert_eq!(Mission::from_json(&with_nulls, "x").unwrap(), m);
    let policy: FailurePolicy = serde_json::from_str(r#"{"retry": {"max_retries": 2}}"#).unwrap();
    assert_eq!(policy, FailurePolicy::Retry { max_retries: 2 });
    assert_eq!(
        serde_json::from_str::<FailurePolicy>(r#""hover""#).unwrap(),
        FailurePolicy::Hover
    );
    assert_eq!(
        serde_json::from_str::<ReplanHow>(r#""replace_after_current""#).unwrap(),
        ReplanHow::ReplaceAfterCurrent
    );
}

// ------------------------------------------------------------------ protocol

#[test]
fn protocol_one_task_at_a_time() {
    let mut p = loaded(FailurePolicy::Continue);
    let x = state(START, [0.0; 3], 0.0);
    let t0 = p.next_task(0.0).unwrap();
    assert_eq!(t0.id, 0);
    assert_eq!(p.current().map(|t| t.id), Some(0));
    assert!(p.next_task(0.1).is_none(), "a task is outstanding");
    assert_eq!(p.queue().count(), 5);
    // A status for another task is ignored and logged.
    let snapshot = p.plan.clone();
    p.on_status(TaskStatus::Success { task_id: 3 }, &x, 0.2);
    assert_eq!(p.plan, snapshot);
    assert_eq!(
        p.events().last().map(|e| (&e.kind, e.task_id)),
        Some((&PlannerEventKind::StatusIgnored, Some(3)))
    );
    assert!(p.next_task(0.3).is_none());
    for id in 0..6 {
        if id > 0 {
            assert_eq!(p.next_task(id as f64).map(|t| t.id), Some(id));
        }
        assert!(!p.is_done());
        p.on_status(TaskStatus::Success { task_id: id }, &x, id as f64 + 0.5);
        assert!(p.current().is_none());
    }
    assert!(p.is_done());
    assert!(p.next_task(9.0).is_none());
    let c = p.counts();
    assert_eq!(
        (c.started, c.succeeded, c.failed, c.preempted),
        (6, 6, 0, 0)
    );
    let kinds: Vec<PlannerEventKind> = p.events().iter().map(|e| e.kind.clone()).collect();
    assert_eq!(kinds.last(), Some(&PlannerEventKind::MissionComplete));
    let starts = kinds
        .iter()
        .filter(|k| **k == PlannerEventKind::TaskStarted)
        .count();
    assert_eq!(starts, 6);
    // Each start is followed by its success before the next start.
    let seq: Vec<(u32, bool)> = p
        .events()
        .iter()
        .filter_map(|e| match e.kind {
            PlannerEventKind::TaskStarted => Some((e.task_id.unwrap(), true)),
            PlannerEventKind::TaskSucceeded => Some((e.task_id.unwrap(), false)),
            _ => None,
        })
        .collect();
    let expect: Vec<(u32, bool)> = (0..6).flat_map(|i| [(i, true), (i, false)]).collect();
    assert_eq!(seq, expect);
    // A late duplicate status is ignored.
    p.on_status(TaskStatus::Success { task_id: 5 }, &x, 10.0);
    assert_eq!(p.counts().succeeded, 6);
    assert_eq!(p.drain_events().count(), kinds.len() + 1);
    assert!(p.events().is_empty());
}

// ------------------------------------------------------------------ re-plans

fn one_section(commands: Vec<Command>) -> Vec<Section> {
    vec![Section {
        limits: Limits {
            max_speed_ft_s: 55.0,
            max_accel_ft_s2: 5.0,
            max_climb_ft_s: None,
        },
        commands,
    }]
}

#[test]
fn replan_append_extends_from_the_tail() {
    let mut p = loaded(FailurePolicy::Continue);
    let _ = p.next_task(0.0);
    let old: Vec<Task> = p.queue().cloned().collect();
    let x = state([9.0, 9.0, -40.0], [1.0, 2.0, 3.0], 1.0); // ignored by append
    let eff = p
        .replan(
            ReplanHow::Append,
            &one_section(vec![goto_cmd([2200.0, 1300.0, -60.0], 30.0)]),
            &x,
            1.0,
        )
        .unwrap();
    assert_eq!(
        eff,
        ReplanEffect {
            abort_current: false,
            tasks_added: 1
        }
    );
    let now: Vec<Task> = p.queue().cloned().collect();
    assert_eq!(&now[..5], &old[..]);
    assert_eq!(now[5].id, 6);
    assert_eq!(now[5].command_index, 5);
    assert_vec(
        &now[5].target_dir_ned,
        &Vec3::y(),
        1e-15,
        "from the settle hover at (2200, 300)",
    );
    assert_eq!(p.current().map(|t| t.id), Some(0));
    assert!(matches!(
        p.events().last().unwrap().kind,
        PlannerEventKind::Replanned {
            how: ReplanHow::Append
        }
    ));
}

#[test]
fn replan_replace_after_current_keeps_the_outstanding_task() {
    let mut p = loaded(FailurePolicy::Continue);
    let x = state(START, [0.0; 3], 0.0);
    let _ = p.next_task(0.0);
    p.on_status(TaskStatus::Success { task_id: 0 }, &x, 5.0);
    let t1 = p.next_task(5.0).unwrap(); // goto (400, 0, -50) outstanding
    let eff = p
        .replan(
            ReplanHow::ReplaceAfterCurrent,
            &one_section(vec![goto_cmd([400.0, 400.0, -50.0], 20.0)]),
            &x,
            6.0,
        )
        .unwrap();
    assert!(!eff.abort_current);
    assert_eq!(p.current(), Some(&t1));
    let q: Vec<&Task> = p.queue().collect();
    assert_eq!(q.len(), 1);
    // Expanded from where the outstanding goto ends: at (400, 0) moving north at 20 ft/s.
    assert_vec(&q[0].target_dir_ned, &Vec3::y(), 1e-15, "dir");
    assert!(close(q[0].duration_s, 400.0 / 20.0, 1e-12));
    // With nothing outstanding it replaces the whole queue, from the last task's end.
    p.on_status(TaskStatus::Success { task_id: t1.id }, &x, 20.0);
    let _ = p.next_task(20.0);
    p.on_status(TaskStatus::Success { task_id: 6 }, &x, 40.0);
    assert!(p.is_done());
    p.replan(
        ReplanHow::ReplaceAfterCurrent,
        &one_section(vec![goto_cmd([0.0, 400.0, -50.0], 20.0)]),
        &x,
        41.0,
    )
    .unwrap();
    assert_vec(
        &p.queue().next().unwrap().target_dir_ned,
        &(-Vec3::x()),
        1e-15,
        "from (400, 400)",
    );
}

#[test]
fn replan_replace_now_preempts_and_expands_from_actual_state() {
    let mut p = loaded(FailurePolicy::Continue);
    let x0 = state(START, [0.0; 3], 0.0);
    let _ = p.next_task(0.0);
    p.on_status(TaskStatus::Success { task_id: 0 }, &x0, 5.0);
    let t1 = p.next_task(5.0).unwrap();
    let x = state([100.0, 10.0, -52.0], [15.0, 0.0, 0.0], 0.1);
    let target = [300.0, 10.0, -52.0];
    let gh = Command::GotoHover(GotoHoverCmd {
        position_ned_ft: target,
        speed_ft_s: Some(20.0),
        heading_deg: None,
        heading_mode: None,
        hover_s: Some(2.0),
    });
    let eff = p
        .replan(ReplanHow::ReplaceNow, &one_section(vec![gh]), &x, 12.0)
        .unwrap();
    assert_eq!(
        eff,
        ReplanEffect {
            abort_current: true,
            tasks_added: 2
        }
    );
    assert!(p.current().is_none());
    let c = p.counts();
    assert_eq!((c.preempted, c.failed), (1, 0));
    assert!(p.events().iter().any(|e| e.task_id == Some(t1.id)
        && e.kind
            == PlannerEventKind::TaskFailed {
                reason: FailureReason::Preempted
            }));
    let q: Vec<Task> = p.queue().cloned().collect();
    assert_eq!(q.len(), 2);
    assert_vec(
        &q[0].target_dir_ned,
        &Vec3::x(),
        1e-15,
        "from the actual position",
    );
    // Duration from the actual speed 15 ft/s: accelerate to 20, cruise, stop.
    let a = 5.0;
    let (d1, d2) = ((400.0 - 225.0) / (2.0 * a), 400.0 / (2.0 * a));
    assert!(close(
        q[0].duration_s,
        5.0 / a + 20.0 / a + (200.0 - d1 - d2) / 20.0,
        1e-12
    ));
    // The settle hover holds nothing (the goto set no heading): heading kept.
    assert_eq!(q[1].target_heading_rad, None);
    // A late status of the preempted task is ignored.
    p.on_status(
        TaskStatus::Failure {
            task_id: t1.id,
            reason: FailureReason::Preempted,
        },
        &x,
        12.1,
    );
    assert_eq!(
        p.events().last().unwrap().kind,
        PlannerEventKind::StatusIgnored
    );
    assert_eq!(p.counts().preempted, 1);
    assert_eq!(p.next_task(12.2).unwrap().id, q[0].id);
    // A rejected replace_now changes nothing, not even the outstanding task.
    let before = p.plan.clone();
    let bad = one_section(vec![goto_cmd([300.0, 10.0, -52.0], 99.0)]);
    let e = p.replan(ReplanHow::ReplaceNow, &bad, &x, 13.0).unwrap_err();
    assert_eq!(
        config_field(&e).1,
        "sections[0].commands[0].goto.speed_ft_s"
    );
    assert_eq!(p.plan, before);
    let mut nan_x = x;
    nan_x[ix::VX] = f64::NAN;
    let e = p
        .replan(ReplanHow::ReplaceNow, &one_section(vec![]), &nan_x, 13.0)
        .unwrap_err();
    assert_eq!(config_field(&e).1, "x_actual");
    assert_eq!(p.plan, before);
}

#[test]
fn replan_clear_empties_the_queue_and_lets_the_current_task_finish() {
    let mut p = loaded(FailurePolicy::Continue);
    let x = state(START, [0.0; 3], 0.0);
    let t0 = p.next_task(0.0).unwrap();
    let before = p.plan.clone();
    assert!(p
        .replan(ReplanHow::Clear, &one_section(vec![]), &x, 1.0)
        .is_err());
    assert_eq!(p.plan, before);
    let eff = p.replan(ReplanHow::Clear, &[], &x, 1.0).unwrap();
    assert_eq!(
        eff,
        ReplanEffect {
            abort_current: false,
            tasks_added: 0
        }
    );
    assert_eq!(p.queue().count(), 0);
    assert_eq!(p.current(), Some(&t0));
    assert!(!p.is_done());
    p.on_status(TaskStatus::Success { task_id: t0.id }, &x, 5.0);
    assert!(p.is_done());
    assert_eq!(
        p.events().last().unwrap().kind,
        PlannerEventKind::MissionComplete
    );
    // Appending afterwards expands from where the finished task ended.
    p.replan(
        ReplanHow::Append,
        &one_section(vec![goto_cmd([0.0, -300.0, -50.0], 10.0)]),
        &x,
        6.0,
    )
    .unwrap();
    assert_vec(
        &p.queue().next().unwrap().target_dir_ned,
        &(-Vec3::y()),
        1e-15,
        "from the start hover",
    );
}

// ------------------------------------------------------------------ failure policies

/// Run to the outstanding goto (400, 0, -50) (task 1).
fn at_first_goto(policy: FailurePolicy) -> MissionPlanner {
    let mut p = loaded(policy);
    let _ = p.next_task(0.0);
    p.on_status(
        TaskStatus::Success { task_id: 0 },
        &state(START, [0.0; 3], 0.0),
        5.0,
    );
    assert_eq!(p.next_task(5.0).unwrap().id, 1);
    p
}

#[test]
fn policy_continue_sends_the_next_task() {
    let mut p = at_first_goto(FailurePolicy::Continue);
    let x = state([380.0, 5.0, -50.0], [20.0, 0.0, 0.0], 0.0);
    p.on_status(
        TaskStatus::Failure {
            task_id: 1,
            reason: FailureReason::PositionTolerance,
        },
        &x,
        27.0,
    );
    assert_eq!(p.counts().failed, 1);
    let ev: Vec<&PlannerEventKind> = p.events().iter().rev().take(2).map(|e| &e.kind).collect();
    assert_eq!(
        ev[0],
        &PlannerEventKind::PolicyApplied {
            action: PolicyAction::Continue
        }
    );
    assert_eq!(
        ev[1],
        &PlannerEventKind::TaskFailed {
            reason: FailureReason::PositionTolerance
        }
    );
    assert_eq!(p.next_task(27.0).unwrap().id, 2);
}

#[test]
fn policy_retry_resends_from_the_actual_state_then_gives_up() {
    let mut p = at_first_goto(FailurePolicy::Retry { max_retries: 2 });
    let original: Task = p.current().unwrap().clone();
    let fail = |id| TaskStatus::Failure {
        task_id: id,
        reason: FailureReason::PositionTolerance,
    };
    let x = state([350.0, 30.0, -50.0], [10.0, 0.0, 0.0], 0.0);
    let mut id = 1;
    for attempt in 1..=2u32 {
        p.on_status(fail(id), &x, 10.0 * attempt as f64);
        assert_eq!(
            p.events().last().unwrap().kind,
            PlannerEventKind::PolicyApplied {
                action: PolicyAction::Retry { attempt }
            }
        );
        let r = p.next_task(10.0 * attempt as f64).unwrap();
        assert_ne!(r.id, id);
        assert_eq!(
            (r.kind, r.target_pos_ned_ft, r.target_dir_ned),
            (
                original.kind,
                original.target_pos_ned_ft,
                original.target_dir_ned
            )
        );
        let leg = (original.target_pos_ned_ft - Vec3::new(350.0, 30.0, -50.0)).norm();
        // From 10 ft/s: accelerate to 20 (30 ft), cruise the rest.
        assert!(close(r.duration_s, 10.0 / 5.0 + (leg - 30.0) / 20.0, 1e-12));
        id = r.id;
    }
    p.on_status(fail(id), &x, 40.0);
    assert_eq!(
        p.events().last().unwrap().kind,
        PlannerEventKind::PolicyApplied {
            action: PolicyAction::RetriesExhausted
        }
    );
    assert_eq!(p.next_task(40.0).unwrap().id, 2, "gives up and continues");
    let c = p.counts();
    assert_eq!((c.failed, c.retries, c.started), (3, 2, 5));
    // Retrying a hold keeps its velocity, from the actual position.
    p.on_status(TaskStatus::Success { task_id: 2 }, &x, 60.0);
    let hold = p.next_task(60.0).unwrap();
    assert_eq!(hold.kind, TaskKind::Hold);
    p.on_status(
        fail(hold.id),
        &state([1990.0, 20.0, -55.0], [49.0, 1.0, 0.0], 0.0),
        70.0,
    );
    let r = p.next_task(70.0).unwrap();
    assert_eq!(r.kind, TaskKind::Hold);
    assert_vec(
        &r.target_pos_ned_ft,
        &Vec3::new(1990.0 + 500.0, 20.0, -55.0),
        1e-9,
        "retried hold target",
    );
    // A non-finite actual state cannot be retried from: continue.
    let mut bad = state([0.0; 3], [0.0; 3], 0.0);
    bad[ix::X] = f64::NAN;
    p.on_status(fail(r.id), &bad, 80.0);
    assert_eq!(
        p.events().last().unwrap().kind,
        PlannerEventKind::PolicyApplied {
            action: PolicyAction::RetriesExhausted
        }
    );
    assert_eq!(p.next_task(80.0).unwrap().id, 4);
}

#[test]
fn policy_hover_clears_the_queue_and_hovers_at_the_actual_position() {
    let mut p = at_first_goto(FailurePolicy::Hover);
    let x = state([250.0, -12.0, -48.0], [18.0, 0.5, 0.0], 0.3);
    p.on_status(
        TaskStatus::Failure {
            task_id: 1,
            reason: FailureReason::HeadingTolerance,
        },
        &x,
        20.0,
    );
    assert_eq!(
        p.events().last().unwrap().kind,
        PlannerEventKind::PolicyApplied {
            action: PolicyAction::Hover
        }
    );
    let q: Vec<&Task> = p.queue().collect();
    assert_eq!(q.len(), 1);
    let h = p.next_task(20.0).unwrap();
    assert_eq!(
        (
            h.kind,
            h.duration_s,
            h.target_speed_ft_s,
            h.target_heading_rad
        ),
        (TaskKind::Hover, POLICY_HOVER_S, 0.0, None)
    );
    assert_vec(
        &h.target_pos_ned_ft,
        &Vec3::new(250.0, -12.0, -48.0),
        0.0,
        "hover at actual",
    );
    assert!(p.next_task(20.1).is_none());
    p.on_status(TaskStatus::Success { task_id: h.id }, &x, 25.0);
    assert!(p.is_done());
    assert_eq!(
        p.events().last().unwrap().kind,
        PlannerEventKind::MissionComplete
    );
    assert_vec(
        &p.tail().pos_ned_ft,
        &Vec3::new(250.0, -12.0, -48.0),
        0.0,
        "tail = hover",
    );
    assert_eq!(p.tail().speed_ft_s, 0.0);
}

#[test]
fn snapshot_restores_the_planner() {
    let mut p = at_first_goto(FailurePolicy::Retry { max_retries: 1 });
    let snap = p.clone();
    let x = state([350.0, 30.0, -50.0], [10.0, 0.0, 0.0], 0.0);
    p.on_status(
        TaskStatus::Failure {
            task_id: 1,
            reason: FailureReason::SpeedTolerance,
        },
        &x,
        10.0,
    );
    let a = p.next_task(10.0);
    let mut q = snap.clone();
    q.on_status(
        TaskStatus::Failure {
            task_id: 1,
            reason: FailureReason::SpeedTolerance,
        },
        &x,
        10.0,
    );
    assert_eq!(q.next_task(10.0), a);
    assert_eq!(q, p);
}

// ------------------------------------------------------------------ property test

/// Random valid mission, with the expected target of every task computed by a simple
/// independent replay (position and velocity only).
fn random_mission(rng: &mut ChaCha8Rng) -> (Mission, Vec<(TaskKind, Vec3)>) {
    let geofence = Geofence {
        radius_ft: 1.0e6,
        min_altitude_ft: 10.0,
        max_altitude_ft: 1.0e5,
    };
    let mut pos = start();
    let mut vel = Vec3::zeros();
    let mut expected = Vec::new();
    let mut sections = Vec::new();
    for _ in 0..rng.random_range(1..4) {
        let max_speed = rng.random_range(10.0..70.0);
        let a = rng.random_range(2.0..8.0);
        let climb = if rng.random_bool(0.5) {
            Some(rng.random_range(5.0..15.0))
        } else {
            None
        };
        let limits = Limits {
            max_speed_ft_s: max_speed,
            max_accel_ft_s2: a,
            max_climb_ft_s: climb,
        };
        let mut commands = Vec::new();
        for _ in 0..rng.random_range(0..8) {
            let v0: f64 = vel.norm();
            let heading_deg = rng
                .random_bool(0.5)
                .then(|| rng.random_range(-360.0..360.0));
            let heading_mode = match rng.random_range(0..3) {
                0 => None,
                1 => Some(HeadingMode::Absolute),
                _ => Some(HeadingMode::Coordinated),
            };
            // A waypoint far enough for any speed change, mostly level, within the climb limit.
            let speed = rng.random_range(1.0..=max_speed);
            let waypoint = |rng: &mut ChaCha8Rng, v: f64| {
                let leg = v0.max(v).powi(2) / a + rng.random_range(5.0..800.0);
                let psi: f64 = rng.random_range(-PI..PI);
                let z = if climb.is_none() && rng.random_bool(0.3) {
                    (pos.z + rng.random_range(-0.2..0.2) * leg).clamp(-5000.0, -200.0)
                } else {
                    pos.z
                };
                [pos.x + leg * psi.cos(), pos.y + leg * psi.sin(), z]
            };
            match rng.random_range(0..4) {
                0 => {
                    let d = rng.random_range(0.5..20.0);
                    commands.push(Command::Hover(HoverCmd {
                        duration_s: d,
                        heading_deg,
                    }));
                    expected.push((TaskKind::Hover, pos));
                    vel = Vec3::zeros();
                }
                1 => {
                    let p = waypoint(rng, speed);
                    commands.push(Command::Goto(GotoCmd {
                        position_ned_ft: p,
                        speed_ft_s: speed,
                        heading_deg,
                        heading_mode,
                    }));
                    let t = Vec3::from(p);
                    vel = (t - pos).normalize() * speed;
                    pos = t;
                    expected.push((TaskKind::Goto, pos));
                }
                2 => {
                    let given = rng.random_bool(0.5).then_some(speed);
                    let cruise = given.unwrap_or(if v0 > 0.0 {
                        v0.min(max_speed)
                    } else {
                        max_speed
                    });
                    let p = waypoint(rng, cruise);
                    let hover_s = rng.random_bool(0.5).then(|| rng.random_range(0.5..10.0));
                    commands.push(Command::GotoHover(GotoHoverCmd {
                        position_ned_ft: p,
                        speed_ft_s: given,
                        heading_deg,
                        heading_mode,
                        hover_s,
                    }));
                    pos = Vec3::from(p);
                    vel = Vec3::zeros();
                    expected.push((TaskKind::Goto, pos));
                    expected.push((TaskKind::Hover, pos));
                }
                _ => {
                    // Only a hold the section allows (speed and climb rate).
                    let ok = v0 <= max_speed && climb.is_none_or(|c| vel.z.abs() <= c);
                    if ok {
                        let d = rng.random_range(0.5..20.0);
                        commands.push(Command::Hold(HoldCmd { duration_s: d }));
                        pos += vel * d;
                        expected.push((TaskKind::Hold, pos));
                    }
                }
            }
        }
        sections.push(Section { limits, commands });
    }
    (Mission { geofence, sections }, expected)
}

#[test]
fn random_missions_chain_targets_and_count_tasks() {
    let mut rng = ChaCha8Rng::seed_from_u64(0x5eed_4a17);
    let mut total = 0;
    for case in 0..400 {
        let (m, expected) = random_mission(&mut rng);
        let m = Mission::from_json(&m.to_json(), "random")
            .unwrap_or_else(|e| panic!("case {case}: {e}"));
        let mut p = MissionPlanner::new(
            m.geofence,
            start(),
            rng.random_range(-PI..PI),
            FailurePolicy::Continue,
        );
        p.load(&m).unwrap_or_else(|e| panic!("case {case}: {e}"));
        let tasks: Vec<Task> = p.queue().cloned().collect();
        assert_eq!(tasks.len(), expected.len(), "case {case}");
        assert_eq!(tasks.len(), m.task_count());
        let mut prev = start();
        let mut prev_speed = 0.0f64;
        for (k, (t, (kind, target))) in tasks.iter().zip(&expected).enumerate() {
            assert_eq!(t.id, k as u32);
            assert_eq!(t.kind, *kind, "case {case} task {k}");
            assert!(
                (t.target_pos_ned_ft - target).norm() <= 1e-9 * (1.0 + target.norm()),
                "case {case} task {k}: {:?} vs {target:?}",
                t.target_pos_ned_ft
            );
            assert!((t.target_dir_ned.norm() - 1.0).abs() < 1e-12);
            if t.kind == TaskKind::Goto {
                let d = t.target_pos_ned_ft - prev;
                assert!(
                    (t.target_dir_ned - d / d.norm()).norm() < 1e-12,
                    "dir chains from the previous target"
                );
                // The estimate is at least the leg at the cruise speed and finite.
                let vmax = t.cruise_speed_ft_s.max(prev_speed);
                assert!(
                    t.duration_s.is_finite() && t.duration_s >= d.norm() / vmax * (1.0 - 1e-12)
                );
                assert!(t.cruise_speed_ft_s > 0.0 && t.cruise_speed_ft_s <= t.max_speed_ft_s);
            } else {
                assert!(t.duration_s > 0.0);
            }
            if let Some(h) = t.target_heading_rad {
                assert!(h > -PI && h <= PI);
            }
            prev = t.target_pos_ned_ft;
            prev_speed = t.target_speed_ft_s;
        }
        let tail = p.tail();
        assert_eq!(tail.pos_ned_ft, prev);
        total += tasks.len();
    }
    assert!(
        total > 1000,
        "the generator produced too few tasks: {total}"
    );
}
