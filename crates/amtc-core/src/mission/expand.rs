//! Expansion of high-level commands into tasks (SPEC §4): each command becomes tasks at
//! the tail of the queue, from the tail context (where the queued tasks end), checked
//! all-or-nothing against the section's limits and the geofence.

// Range checks are written `!(v <= max)` on purpose: NaN must fail them.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use super::file::{Command, Geofence, Limits, Section};
use super::planner::{
    PlanState, Queued, TailContext, DEFAULT_GOTO_HOVER_S, MIN_LEG_FT, REL_SLACK, SOURCE,
};
use crate::angles::wrap_pi;
use crate::error::{in_range, positive, AmtcError, Result};
use crate::mission::task::{HeadingMode, Task, TaskKind};
use crate::state::Vec3;
use crate::trajectory::goto_path_leaves;
use crate::units::RAD_PER_DEG;

// ---------------------------------------------------------------------------------------
// Expansion
// ---------------------------------------------------------------------------------------

/// Straight-leg time estimate, s: speed `v0` → `cruise` → `v1` at `accel` over `leg_ft`
/// (trapezoid, or triangle if the leg is too short to reach the cruise speed). Equals the
/// leg length over the profile's mean speed. Never NaN for positive inputs; if the leg is
/// too short for the speed change at all, the time of the speed change alone.
pub fn leg_time_s(leg_ft: f64, v0: f64, cruise: f64, v1: f64, accel: f64) -> f64 {
    let a = accel;
    let d1 = (cruise * cruise - v0 * v0).abs() / (2.0 * a);
    let d2 = (cruise * cruise - v1 * v1).abs() / (2.0 * a);
    if d1 + d2 <= leg_ft && cruise > 0.0 {
        return (cruise - v0).abs() / a + (cruise - v1).abs() / a + (leg_ft - d1 - d2) / cruise;
    }
    let vp2 = (2.0 * a * leg_ft + v0 * v0 + v1 * v1) / 2.0;
    let vmax = v0.max(v1);
    if vp2 >= vmax * vmax {
        let vp = vp2.sqrt();
        (vp - v0) / a + (vp - v1) / a
    } else {
        (v0 - v1).abs() / a
    }
}

pub(super) fn cfg(
    field: impl Into<String>,
    value: impl std::fmt::Display,
    reason: impl Into<String>,
) -> AmtcError {
    AmtcError::config(SOURCE, field, value, reason)
}

pub(super) fn fmt_vec3(p: &[f64; 3]) -> String {
    format!("[{}, {}, {}]", p[0], p[1], p[2])
}

pub(super) fn course_of(dir: &Vec3) -> Option<f64> {
    (dir.x.hypot(dir.y) > 1e-6).then(|| dir.y.atan2(dir.x))
}

/// Expands sections into tasks from a tail context into a scratch list; the planner
/// commits the list only when every command passed.
pub(super) struct Expander<'a> {
    pub(super) geofence: &'a Geofence,
    pub(super) center: Vec3,
    pub(super) ctx: TailContext,
    pub(super) next_id: u32,
    pub(super) next_command_index: u32,
    /// Limits of the section being expanded.
    pub(super) limits: Limits,
    pub(super) out: Vec<Queued>,
    /// The path check's margin inside the fence, ft (`MissionPlanner::set_fence_margin`).
    pub(super) fence_margin_ft: f64,
}

impl<'a> Expander<'a> {
    pub(super) fn new(geofence: &'a Geofence, plan: &PlanState, base: TailContext) -> Self {
        Expander {
            geofence,
            center: plan.fence_center_ned_ft,
            ctx: base,
            next_id: plan.next_id,
            next_command_index: plan.next_command_index,
            limits: Limits {
                max_speed_ft_s: 0.0,
                max_accel_ft_s2: 0.0,
                max_climb_ft_s: None,
            },
            out: Vec::new(),
            fence_margin_ft: plan.fence_margin_ft,
        }
    }

    pub(super) fn sections(&mut self, sections: &[Section]) -> Result<()> {
        for (i, s) in sections.iter().enumerate() {
            s.limits.validate(&format!("sections[{i}].limits"))?;
            self.limits = s.limits;
            for (j, c) in s.commands.iter().enumerate() {
                self.command(c, &format!("sections[{i}].commands[{j}].{}", c.name()))?;
                self.next_command_index += 1;
            }
        }
        Ok(())
    }

    fn push(
        &mut self,
        kind: TaskKind,
        duration_s: f64,
        heading: Option<f64>,
        mode: HeadingMode,
        end: TailContext,
        cruise: f64,
    ) {
        let limits = self.limits;
        let task = Task {
            id: self.next_id,
            command_index: self.next_command_index,
            kind,
            duration_s,
            target_pos_ned_ft: end.pos_ned_ft,
            target_dir_ned: end.dir_ned,
            target_heading_rad: heading,
            heading_mode: mode,
            target_speed_ft_s: end.speed_ft_s,
            cruise_speed_ft_s: cruise,
            max_speed_ft_s: limits.max_speed_ft_s,
            max_accel_ft_s2: limits.max_accel_ft_s2,
            max_climb_ft_s: limits.max_climb_ft_s,
        };
        self.next_id += 1;
        self.out.push(Queued { task, end });
        self.ctx = end;
    }

    pub(super) fn command(&mut self, c: &Command, path: &str) -> Result<()> {
        // A copy, since the expansion below mutates `self`.
        let limits = &self.limits.clone();
        match c {
            Command::Hover(h) => {
                check_duration(h.duration_s, &format!("{path}.duration_s"))?;
                let heading = check_heading(h.heading_deg, &format!("{path}.heading_deg"))?;
                self.hover(h.duration_s, heading);
                Ok(())
            }
            Command::Goto(g) => {
                check_speed(g.speed_ft_s, limits, &format!("{path}.speed_ft_s"))?;
                let leg = GotoLeg {
                    position: g.position_ned_ft,
                    cruise: g.speed_ft_s,
                    end_speed: g.speed_ft_s,
                    heading_deg: g.heading_deg,
                    mode: g.heading_mode.unwrap_or_default(),
                    speed_given: true,
                };
                self.goto(&leg, path).map(|_| ())
            }
            Command::GotoHover(g) => {
                let cruise = match g.speed_ft_s {
                    Some(v) => {
                        check_speed(v, limits, &format!("{path}.speed_ft_s"))?;
                        v
                    }
                    None if self.ctx.speed_ft_s > 0.0 => {
                        self.ctx.speed_ft_s.min(limits.max_speed_ft_s)
                    }
                    None => limits.max_speed_ft_s,
                };
                let hover_s = g.hover_s.unwrap_or(DEFAULT_GOTO_HOVER_S);
                check_duration(hover_s, &format!("{path}.hover_s"))?;
                let leg = GotoLeg {
                    position: g.position_ned_ft,
                    cruise,
                    end_speed: 0.0,
                    heading_deg: g.heading_deg,
                    mode: g.heading_mode.unwrap_or_default(),
                    speed_given: g.speed_ft_s.is_some(),
                };
                let heading_set = self.goto(&leg, path)?;
                // Hold the heading the goto ends with, if it set one; else keep whatever
                // heading the vehicle arrives with.
                let heading = heading_set.then_some(self.ctx.heading_rad);
                self.hover(hover_s, heading);
                Ok(())
            }
            Command::Hold(h) => {
                check_duration(h.duration_s, &format!("{path}.duration_s"))?;
                let c = self.ctx;
                if !(c.speed_ft_s <= limits.max_speed_ft_s) {
                    return Err(cfg(
                        path,
                        c.speed_ft_s,
                        format!(
                            "holds the speed the queue ends at, over the section's max_speed_ft_s {}",
                            limits.max_speed_ft_s
                        ),
                    ));
                }
                check_climb(c.speed_ft_s * c.dir_ned.z.abs(), limits, path, c.speed_ft_s)?;
                let target = c.pos_ned_ft + c.dir_ned * (c.speed_ft_s * h.duration_s);
                if let Some(why) = self.geofence.violation(&self.center, &target) {
                    return Err(cfg(
                        format!("{path}.duration_s"),
                        h.duration_s,
                        format!(
                            "the hold ends at [{}, {}, {}] ft, which {why}",
                            target.x, target.y, target.z
                        ),
                    ));
                }
                let end = TailContext {
                    pos_ned_ft: target,
                    ..c
                };
                self.push(
                    TaskKind::Hold,
                    h.duration_s,
                    None,
                    HeadingMode::Absolute,
                    end,
                    c.speed_ft_s,
                );
                Ok(())
            }
        }
    }

    pub(super) fn hover(&mut self, duration_s: f64, heading: Option<f64>) {
        let c = self.ctx;
        let end = TailContext {
            speed_ft_s: 0.0,
            heading_rad: heading.unwrap_or(c.heading_rad),
            ..c
        };
        self.push(
            TaskKind::Hover,
            duration_s,
            heading,
            HeadingMode::Absolute,
            end,
            0.0,
        );
    }

    /// Push a goto task; returns whether it commands a heading (absolute with a heading,
    /// or coordinated).
    pub(super) fn goto(&mut self, g: &GotoLeg, path: &str) -> Result<bool> {
        // A copy, since the expansion below mutates `self`.
        let limits = &self.limits.clone();
        let pos_field = format!("{path}.position_ned_ft");
        let speed_field = format!("{path}.speed_ft_s");
        let p = &g.position;
        if !p.iter().all(|v| v.is_finite()) {
            return Err(cfg(pos_field, fmt_vec3(p), "must be three finite numbers"));
        }
        let target = Vec3::new(p[0], p[1], p[2]);
        if let Some(why) = self.geofence.violation(&self.center, &target) {
            return Err(cfg(pos_field, fmt_vec3(p), format!("the waypoint {why}")));
        }
        let offset = check_heading(g.heading_deg, &format!("{path}.heading_deg"))?;
        let c = self.ctx;
        let delta = target - c.pos_ned_ft;
        let leg = delta.norm();
        if !(leg >= MIN_LEG_FT) {
            return Err(cfg(
                pos_field,
                fmt_vec3(p),
                format!("is {leg:.3} ft from where the queue ends; a goto leg must be at least {MIN_LEG_FT} ft"),
            ));
        }
        let dir = delta / leg;
        // The path to be flown (the trajectory generator's cubic, with a corner's
        // overshoot), not only the waypoint: inside the fence shrunk by the margin, except
        // within the margin of the leg's ends (which the mission placed).
        let m = self.fence_margin_ft;
        let fence = *self.geofence;
        let inner = Geofence {
            radius_ft: (fence.radius_ft - m).max(0.0),
            min_altitude_ft: fence.min_altitude_ft + m,
            max_altitude_ft: fence.max_altitude_ft - m,
        };
        let (start, center) = (c.pos_ned_ft, self.center);
        let a_path = limits.max_accel_ft_s2;
        let leaves = goto_path_leaves(
            start,
            &(c.dir_ned * c.speed_ft_s),
            target,
            dir,
            g.end_speed,
            a_path,
            |q| {
                let near_end = (q - start).norm() < m || (q - target).norm() < m;
                if near_end {
                    fence.violation(&center, q)
                } else {
                    inner.violation(&center, q)
                }
            },
        );
        if let Some((q, why)) = leaves {
            return Err(cfg(
                pos_field,
                fmt_vec3(p),
                format!(
                    "task {} (the path to this waypoint) leaves the fence at [{:.1}, {:.1}, {:.1}] ft: the point {why} (margin {m} ft)",
                    self.next_id, q.x, q.y, q.z
                ),
            ));
        }
        // Which field to blame for a kinematic violation: the speed if the mission gave it.
        let (kin_field, kin_value) = if g.speed_given {
            (speed_field, g.cruise.to_string())
        } else {
            (pos_field.clone(), fmt_vec3(p))
        };
        check_climb(g.cruise * dir.z.abs(), limits, &kin_field, &kin_value)?;
        // Straight-line necessary condition: the speed change must fit in the leg.
        let a = limits.max_accel_ft_s2;
        let needed_ft = (g.end_speed * g.end_speed - c.speed_ft_s * c.speed_ft_s).abs() / (2.0 * a);
        if !(needed_ft <= leg * (1.0 + REL_SLACK)) {
            return Err(cfg(
                kin_field,
                kin_value,
                format!(
                    "changing speed from {} to {} ft/s at the section's max_accel_ft_s2 {a} needs {needed_ft:.1} ft; the leg is {leg:.1} ft",
                    c.speed_ft_s, g.end_speed
                ),
            ));
        }
        let (heading_task, heading_end, heading_set) = match g.mode {
            HeadingMode::Absolute => (offset, offset.unwrap_or(c.heading_rad), offset.is_some()),
            HeadingMode::Coordinated => {
                let Some(course) = course_of(&dir) else {
                    return Err(cfg(
                        format!("{path}.heading_mode"),
                        "coordinated",
                        "a coordinated heading needs a flight path that is not vertical",
                    ));
                };
                (offset, wrap_pi(course + offset.unwrap_or(0.0)), true)
            }
        };
        let duration_s = leg_time_s(leg, c.speed_ft_s, g.cruise, g.end_speed, a);
        let end = TailContext {
            pos_ned_ft: target,
            dir_ned: dir,
            speed_ft_s: g.end_speed,
            heading_rad: heading_end,
        };
        self.push(
            TaskKind::Goto,
            duration_s,
            heading_task,
            g.mode,
            end,
            g.cruise,
        );
        Ok(heading_set)
    }
}

/// The parts of a goto or goto_hover that expand into a Goto task.
pub(super) struct GotoLeg {
    pub(super) position: [f64; 3],
    pub(super) cruise: f64,
    pub(super) end_speed: f64,
    pub(super) heading_deg: Option<f64>,
    pub(super) mode: HeadingMode,
    pub(super) speed_given: bool,
}

pub(super) fn check_duration(v: f64, field: &str) -> Result<()> {
    if positive(v) {
        Ok(())
    } else {
        Err(cfg(field, v, "must be a finite number > 0"))
    }
}

pub(super) fn check_speed(v: f64, limits: &Limits, field: &str) -> Result<()> {
    if !v.is_finite() {
        return Err(cfg(field, v, "must be a finite number"));
    }
    if !(v > 0.0) {
        return Err(cfg(field, v, "must be > 0"));
    }
    if !in_range(v, 0.0, limits.max_speed_ft_s) {
        return Err(cfg(
            field,
            v,
            format!(
                "exceeds the section's max_speed_ft_s {}",
                limits.max_speed_ft_s
            ),
        ));
    }
    Ok(())
}

pub(super) fn check_climb(
    rate_ft_s: f64,
    limits: &Limits,
    field: &str,
    value: impl std::fmt::Display,
) -> Result<()> {
    match limits.max_climb_ft_s {
        Some(c) if !(rate_ft_s <= c * (1.0 + REL_SLACK)) => Err(cfg(
            field,
            value,
            format!("gives a climb/descent rate of {rate_ft_s:.2} ft/s, over the section's max_climb_ft_s {c}"),
        )),
        _ => Ok(()),
    }
}

/// Degrees → radians (wrapped to (−π, π]); `None` stays `None`.
pub(super) fn check_heading(deg: Option<f64>, field: &str) -> Result<Option<f64>> {
    match deg {
        None => Ok(None),
        Some(d) if d.is_finite() => Ok(Some(wrap_pi(d * RAD_PER_DEG))),
        Some(d) => Err(cfg(field, d, "must be a finite number")),
    }
}
