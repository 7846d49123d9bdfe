//! Mission planner: the high level of SPEC §4.
//!
//! A [`Mission`] is a geofence and a list of sections, each carrying kinematic limits and
//! a list of high-level commands (hover, goto, goto_hover, hold). The [`MissionPlanner`]
//! expands each command into [`Task`]s appended to the tail of its queue, keeping the
//! "tail context" (where the queued tasks end: position, flight-path direction, speed,
//! heading) to expand the next command. Validation is all-or-nothing: a rejected command
//! leaves the queue, the tail context and the id counters exactly as they were, and the
//! error names the command's full key path (`sections[1].commands[2].goto.speed_ft_s`).
//!
//! At run time the planner hands the head task to the mid level (`next_task`), waits for
//! its status (`on_status`), applies the configured [`FailurePolicy`] on a failure, and
//! accepts re-plans ([`ReplanHow`]); every step is logged as a [`PlannerEvent`].
//!
//! Degrees appear only in the mission file; tasks carry radians (SPEC §2, I/O edge).

// Range checks are written `!(v <= max)` on purpose: NaN must fail them.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

use crate::angles::wrap_pi;
use crate::error::{in_range, positive, AmtcError, Result};
use crate::mission::task::{FailureReason, HeadingMode, Task, TaskKind, TaskStatus};
use crate::state::{ix, State, Vec3};
use crate::units::RAD_PER_DEG;

/// `source_name` of the errors raised while validating commands.
const SOURCE: &str = "mission";

/// Settle hover after a `goto_hover` when `hover_s` is not given, s.
pub const DEFAULT_GOTO_HOVER_S: f64 = 5.0;
/// Duration of the hover commanded by [`FailurePolicy::Hover`], s. When it ends the mid
/// level keeps extrapolating its last set point, and a hover stays a hover (SPEC §5).
pub const POLICY_HOVER_S: f64 = 5.0;
/// Shortest goto leg, ft: below it the flight-path direction to the waypoint is undefined.
pub const MIN_LEG_FT: f64 = 1.0;
/// Below this speed an actual state counts as hovering, ft/s: its velocity direction is
/// noise, so the heading direction is used instead.
pub const HOVER_SPEED_FT_S: f64 = 0.5;
/// Relative slack on the kinematic checks, so that a limit met exactly is not rejected by
/// rounding.
const REL_SLACK: f64 = 1e-9;

// ---------------------------------------------------------------------------------------
// Mission file types
// ---------------------------------------------------------------------------------------

/// Where the vehicle may fly: a horizontal radius about the planner's start position and
/// an altitude band (altitude = −z, ft).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Geofence {
    /// Horizontal radius about the start position, ft.
    pub radius_ft: f64,
    /// Lowest allowed altitude (−z), ft.
    pub min_altitude_ft: f64,
    /// Highest allowed altitude (−z), ft.
    pub max_altitude_ft: f64,
}

impl Geofence {
    /// Check the geofence itself; `prefix` is its key path (e.g. `geofence`).
    ///
    /// # Errors
    /// [`AmtcError::Config`] if the radius is not positive and finite, an altitude is not
    /// finite, or `max_altitude_ft <= min_altitude_ft`.
    pub fn validate(&self, prefix: &str) -> Result<()> {
        if !positive(self.radius_ft) {
            return Err(cfg(
                format!("{prefix}.radius_ft"),
                self.radius_ft,
                "must be a finite number > 0",
            ));
        }
        if !self.min_altitude_ft.is_finite() {
            return Err(cfg(
                format!("{prefix}.min_altitude_ft"),
                self.min_altitude_ft,
                "must be a finite number",
            ));
        }
        if !self.max_altitude_ft.is_finite() {
            return Err(cfg(
                format!("{prefix}.max_altitude_ft"),
                self.max_altitude_ft,
                "must be a finite number",
            ));
        }
        if !(self.max_altitude_ft > self.min_altitude_ft) {
            return Err(cfg(
                format!("{prefix}.max_altitude_ft"),
                self.max_altitude_ft,
                format!(
                    "must be greater than min_altitude_ft {}",
                    self.min_altitude_ft
                ),
            ));
        }
        Ok(())
    }

    /// Why `p` is outside the fence centred (horizontally) on `center`, or `None` if inside.
    /// NaN coordinates are outside.
    pub fn violation(&self, center: &Vec3, p: &Vec3) -> Option<String> {
        let r = (p.x - center.x).hypot(p.y - center.y);
        if !(r <= self.radius_ft) {
            return Some(format!(
                "is {r:.1} ft from the start position, beyond the geofence radius_ft {}",
                self.radius_ft
            ));
        }
        let alt = -p.z;
        if !(alt >= self.min_altitude_ft) {
            return Some(format!(
                "altitude {alt:.1} ft is below the geofence min_altitude_ft {}",
                self.min_altitude_ft
            ));
        }
        if !(alt <= self.max_altitude_ft) {
            return Some(format!(
                "altitude {alt:.1} ft is above the geofence max_altitude_ft {}",
                self.max_altitude_ft
            ));
        }
        None
    }
}

/// Kinematic limits of a section (SPEC §4).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Limits {
    /// Maximum speed along the path, ft/s.
    pub max_speed_ft_s: f64,
    /// Maximum acceleration (lateral and longitudinal combined), ft/s².
    pub max_accel_ft_s2: f64,
    /// Maximum climb/descent rate, ft/s (`None`: unlimited).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_climb_ft_s: Option<f64>,
}

impl Limits {
    /// Check the limits; `prefix` is their key path (e.g. `sections[0].limits`).
    ///
    /// # Errors
    /// [`AmtcError::Config`] if any limit is not positive and finite.
    pub fn validate(&self, prefix: &str) -> Result<()> {
        if !positive(self.max_speed_ft_s) {
            return Err(cfg(
                format!("{prefix}.max_speed_ft_s"),
                self.max_speed_ft_s,
                "must be a finite number > 0",
            ));
        }
        if !positive(self.max_accel_ft_s2) {
            return Err(cfg(
                format!("{prefix}.max_accel_ft_s2"),
                self.max_accel_ft_s2,
                "must be a finite number > 0",
            ));
        }
        if let Some(c) = self.max_climb_ft_s {
            if !positive(c) {
                return Err(cfg(
                    format!("{prefix}.max_climb_ft_s"),
                    c,
                    "must be a finite number > 0",
                ));
            }
        }
        Ok(())
    }
}

/// `hover`: hold the tail position for `duration_s`, optionally turning to `heading_deg`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HoverCmd {
    /// Hover time, s.
    pub duration_s: f64,
    /// Absolute heading, deg (`None`: keep the heading).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub heading_deg: Option<f64>,
}

/// `goto`: fly to a waypoint, arriving (and cruising) at `speed_ft_s`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GotoCmd {
    /// Waypoint, NED ft.
    pub position_ned_ft: [f64; 3],
    /// Cruise and arrival speed, ft/s.
    pub speed_ft_s: f64,
    /// Heading, deg: absolute, or the offset from the course in coordinated mode.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub heading_deg: Option<f64>,
    /// `absolute` (default) or `coordinated`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub heading_mode: Option<HeadingMode>,
}

/// `goto_hover`: fly to a waypoint, stop there and hover for `hover_s`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GotoHoverCmd {
    /// Waypoint, NED ft.
    pub position_ned_ft: [f64; 3],
    /// Cruise speed, ft/s. Default: the tail speed if moving (capped at the section's
    /// max speed), else the section's max speed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub speed_ft_s: Option<f64>,
    /// Heading, deg: absolute, or the offset from the course in coordinated mode.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub heading_deg: Option<f64>,
    /// `absolute` (default) or `coordinated`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub heading_mode: Option<HeadingMode>,
    /// Settle hover at the waypoint, s (default [`DEFAULT_GOTO_HOVER_S`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hover_s: Option<f64>,
}

/// `hold`: keep the tail velocity and heading for `duration_s`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HoldCmd {
    /// Hold time, s.
    pub duration_s: f64,
}

/// One high-level command; JSON `{"goto": {...}}` (externally tagged, snake_case).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Command {
    /// Hover for a duration.
    Hover(HoverCmd),
    /// Fly to a waypoint at a speed.
    Goto(GotoCmd),
    /// Fly to a waypoint and hover there.
    GotoHover(GotoHoverCmd),
    /// Keep velocity and heading for a duration.
    Hold(HoldCmd),
}

impl Command {
    /// The command's key in the mission file.
    pub fn name(&self) -> &'static str {
        match self {
            Command::Hover(_) => "hover",
            Command::Goto(_) => "goto",
            Command::GotoHover(_) => "goto_hover",
            Command::Hold(_) => "hold",
        }
    }

    /// Number of tasks the command expands into.
    pub fn task_count(&self) -> usize {
        match self {
            Command::GotoHover(_) => 2,
            _ => 1,
        }
    }
}

/// A section: commands flown under one set of limits.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Section {
    /// Kinematic limits of every command in the section.
    pub limits: Limits,
    /// The commands, in order.
    pub commands: Vec<Command>,
}

/// A whole mission.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Mission {
    /// Where the vehicle may fly.
    pub geofence: Geofence,
    /// The sections, in order.
    pub sections: Vec<Section>,
}

impl Mission {
    /// Parse a mission from JSON (as the Python scenario loader writes it).
    ///
    /// # Errors
    /// [`AmtcError::Config`] with `source_name` and the key path of the offending field
    /// (unknown field, missing field, wrong type) when it can be located; otherwise the
    /// key path is empty and the reason is serde's message. Semantic checks (limits,
    /// geofence, speeds) happen in [`MissionPlanner::load`].
    pub fn from_json(text: &str, source_name: &str) -> Result<Mission> {
        let value: serde_json::Value = serde_json::from_str(text).map_err(|e| {
            AmtcError::config(source_name, "", "(document)", format!("invalid JSON: {e}"))
        })?;
        match Mission::deserialize(&value) {
            Ok(m) => Ok(m),
            Err(e) => Err(match schema::locate(&value) {
                Some((field, v, reason)) => AmtcError::config(source_name, field, v, reason),
                None => AmtcError::config(source_name, "", "(document)", e.to_string()),
            }),
        }
    }

    /// The mission as JSON (the shape [`Mission::from_json`] reads).
    pub fn to_json(&self) -> String {
        // Serializing plain structs of f64/Option/Vec cannot fail; NaN becomes `null`.
        serde_json::to_string(self).unwrap_or_default()
    }

    /// Total number of tasks the mission expands into.
    pub fn task_count(&self) -> usize {
        self.sections
            .iter()
            .flat_map(|s| s.commands.iter())
            .map(Command::task_count)
            .sum()
    }
}

/// Locating serde errors by key path: serde_json's messages name an unknown or missing
/// field but not where it is, and a type error names no field at all. This walks the
/// JSON value along the mission schema and re-checks each field on its own.
mod schema {
    use super::HeadingMode;
    use serde::Deserialize;
    use serde_json::Value;

    #[derive(Clone, Copy)]
    enum Kind {
        Number,
        OptNumber,
        Vec3,
        OptHeadingMode,
    }

    type Fields = &'static [(&'static str, Kind, bool)];

    const GEOFENCE: Fields = &[
        ("radius_ft", Kind::Number, true),
        ("min_altitude_ft", Kind::Number, true),
        ("max_altitude_ft", Kind::Number, true),
    ];
    const LIMITS: Fields = &[
        ("max_speed_ft_s", Kind::Number, true),
        ("max_accel_ft_s2", Kind::Number, true),
        ("max_climb_ft_s", Kind::OptNumber, false),
    ];
    const HOVER: Fields = &[
        ("duration_s", Kind::Number, true),
        ("heading_deg", Kind::OptNumber, false),
    ];
    const GOTO: Fields = &[
        ("position_ned_ft", Kind::Vec3, true),
        ("speed_ft_s", Kind::Number, true),
        ("heading_deg", Kind::OptNumber, false),
        ("heading_mode", Kind::OptHeadingMode, false),
    ];
    const GOTO_HOVER: Fields = &[
        ("position_ned_ft", Kind::Vec3, true),
        ("speed_ft_s", Kind::OptNumber, false),
        ("heading_deg", Kind::OptNumber, false),
        ("heading_mode", Kind::OptHeadingMode, false),
        ("hover_s", Kind::OptNumber, false),
    ];
    const HOLD: Fields = &[("duration_s", Kind::Number, true)];
    const COMMANDS: &[(&str, Fields)] = &[
        ("hover", HOVER),
        ("goto", GOTO),
        ("goto_hover", GOTO_HOVER),
        ("hold", HOLD),
    ];

    type Found = Option<(String, String, String)>;

    fn short(v: &Value) -> String {
        let s = v.to_string();
        if s.len() > 80 {
            format!(
                "{}…",
                &s[..s.char_indices().nth(77).map_or(s.len(), |(i, _)| i)]
            )
        } else {
            s
        }
    }

    fn check_kind(kind: Kind, v: &Value) -> Option<String> {
        let r = match kind {
            Kind::Number => f64::deserialize(v).map(|_| ()),
            Kind::OptNumber => Option::<f64>::deserialize(v).map(|_| ()),
            Kind::Vec3 => <[f64; 3]>::deserialize(v).map(|_| ()),
            Kind::OptHeadingMode => Option::<HeadingMode>::deserialize(v).map(|_| ()),
        };
        r.err().map(|e| e.to_string())
    }

    fn object(path: &str, v: &Value, fields: Fields) -> Found {
        let Some(map) = v.as_object() else {
            return Some((path.to_string(), short(v), "expected a mapping".into()));
        };
        for (k, val) in map {
            match fields.iter().find(|f| f.0 == k) {
                None => {
                    let expected: Vec<&str> = fields.iter().map(|f| f.0).collect();
                    return Some((
                        format!("{path}.{k}"),
                        short(val),
                        format!("unknown field, expected one of: {}", expected.join(", ")),
                    ));
                }
                Some(&(_, kind, _)) => {
                    if let Some(msg) = check_kind(kind, val) {
                        return Some((format!("{path}.{k}"), short(val), msg));
                    }
                }
            }
        }
        fields
            .iter()
            .find(|f| f.2 && !map.contains_key(f.0))
            .map(|f| {
                (
                    format!("{path}.{}", f.0),
                    "(missing)".to_string(),
                    "missing required field".to_string(),
                )
            })
    }

    fn list<'a>(path: &str, v: Option<&'a Value>) -> std::result::Result<&'a Vec<Value>, Found> {
        match v {
            None => Err(Some((
                path.to_string(),
                "(missing)".into(),
                "missing required field".into(),
            ))),
            Some(Value::Array(a)) => Ok(a),
            Some(other) => Err(Some((
                path.to_string(),
                short(other),
                "expected a list".into(),
            ))),
        }
    }

    fn command(path: &str, v: &Value) -> Found {
        let Some(map) = v.as_object().filter(|m| m.len() == 1) else {
            return Some((
                path.to_string(),
                short(v),
                "expected a mapping with exactly one key: hover, goto, goto_hover or hold".into(),
            ));
        };
        let (k, inner) = map.iter().next()?;
        match COMMANDS.iter().find(|c| c.0 == k) {
            None => Some((
                format!("{path}.{k}"),
                short(inner),
                "unknown command, expected one of: hover, goto, goto_hover, hold".into(),
            )),
            Some(&(_, fields)) => object(&format!("{path}.{k}"), inner, fields),
        }
    }

    /// The first offending field of a mission JSON value: (key path, value, reason).
    pub(super) fn locate(root: &Value) -> Found {
        let Some(map) = root.as_object() else {
            return Some((
                String::new(),
                short(root),
                "expected a mapping with geofence and sections".into(),
            ));
        };
        for (k, v) in map {
            if k != "geofence" && k != "sections" {
                return Some((
                    k.clone(),
                    short(v),
                    "unknown field, expected one of: geofence, sections".into(),
                ));
            }
        }
        match map.get("geofence") {
            None => {
                return Some((
                    "geofence".into(),
                    "(missing)".into(),
                    "missing required field".into(),
                ))
            }
            Some(g) => {
                if let Some(f) = object("geofence", g, GEOFENCE) {
                    return Some(f);
                }
            }
        }
        let sections = match list("sections", map.get("sections")) {
            Ok(a) => a,
            Err(f) => return f,
        };
        for (i, s) in sections.iter().enumerate() {
            let sp = format!("sections[{i}]");
            let Some(smap) = s.as_object() else {
                return Some((
                    sp,
                    short(s),
                    "expected a mapping with limits and commands".into(),
                ));
            };
            for (k, v) in smap {
                if k != "limits" && k != "commands" {
                    return Some((
                        format!("{sp}.{k}"),
                        short(v),
                        "unknown field, expected one of: limits, commands".into(),
                    ));
                }
            }
            match smap.get("limits") {
                None => {
                    return Some((
                        format!("{sp}.limits"),
                        "(missing)".into(),
                        "missing required field".into(),
                    ))
                }
                Some(l) => {
                    if let Some(f) = object(&format!("{sp}.limits"), l, LIMITS) {
                        return Some(f);
                    }
                }
            }
            let commands = match list(&format!("{sp}.commands"), smap.get("commands")) {
                Ok(a) => a,
                Err(f) => return f,
            };
            for (j, c) in commands.iter().enumerate() {
                if let Some(f) = command(&format!("{sp}.commands[{j}]"), c) {
                    return Some(f);
                }
            }
        }
        None
    }
}

// ---------------------------------------------------------------------------------------
// Planner types
// ---------------------------------------------------------------------------------------

/// What the planner does when a task fails (SPEC §4; logged either way).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum FailurePolicy {
    /// Log the failure and send the next task.
    #[default]
    Continue,
    /// Re-send the failed task, re-planned from the actual state, up to `max_retries`
    /// times; then continue.
    Retry {
        /// Retries per task before giving up on it.
        max_retries: u32,
    },
    /// Clear the queue and command a hover at the actual position.
    Hover,
}

/// How a re-plan changes the queue (SPEC §4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ReplanHow {
    /// Append the new tasks to the tail of the queue.
    Append,
    /// Keep the outstanding task, replace everything queued after it.
    ReplaceAfterCurrent,
    /// Preempt the outstanding task and replace the queue, expanding from the actual state.
    ReplaceNow,
    /// Empty the queue (the outstanding task finishes). Takes no sections.
    Clear,
}

/// What a re-plan asks of the caller.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ReplanEffect {
    /// The mid level must abandon its current task now (`ReplaceNow` with a task
    /// outstanding); the planner has already marked it preempted.
    pub abort_current: bool,
    /// Tasks added to the queue.
    pub tasks_added: u32,
}

/// Where the queued tasks end: the state the next command is expanded from.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TailContext {
    /// Position, NED ft.
    pub pos_ned_ft: Vec3,
    /// Flight-path direction (unit vector, NED); when hovering, the last motion's
    /// direction (or the heading direction if there was none).
    pub dir_ned: Vec3,
    /// Speed, ft/s.
    pub speed_ft_s: f64,
    /// Heading, rad, in (−π, π].
    pub heading_rad: f64,
}

impl TailContext {
    /// A hover at `pos` with heading `heading_rad`, facing along the heading.
    pub fn hover(pos_ned_ft: Vec3, heading_rad: f64) -> Self {
        let h = wrap_pi(heading_rad);
        TailContext {
            pos_ned_ft,
            dir_ned: Vec3::new(h.cos(), h.sin(), 0.0),
            speed_ft_s: 0.0,
            heading_rad: h,
        }
    }

    /// The context of an actual state (position, velocity, heading). Below
    /// [`HOVER_SPEED_FT_S`] the state counts as a hover.
    pub fn from_state(x: &State) -> Self {
        let pos = Vec3::new(x[ix::X], x[ix::Y], x[ix::Z]);
        let v = Vec3::new(x[ix::VX], x[ix::VY], x[ix::VZ]);
        let speed = v.norm();
        let mut c = TailContext::hover(pos, x[ix::PSI]);
        if speed >= HOVER_SPEED_FT_S {
            c.dir_ned = v / speed;
            c.speed_ft_s = speed;
        }
        c
    }
}

/// A task status in words, for the event log.
fn status_word(status: &TaskStatus) -> &'static str {
    match status {
        TaskStatus::Success { .. } => "success",
        TaskStatus::Failure { reason, .. } => reason.as_str(),
    }
}

/// What happened, for the event log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PlannerEventKind {
    /// A mission was loaded (its tasks appended).
    MissionLoaded {
        /// Tasks appended.
        tasks: u32,
    },
    /// A task was sent to the mid level.
    TaskStarted,
    /// The mid level reported success.
    TaskSucceeded,
    /// The task failed (or was preempted: `reason == Preempted`, not a mission failure).
    TaskFailed {
        /// Why.
        reason: FailureReason,
    },
    /// A status arrived for a task that is not outstanding; it was ignored.
    StatusIgnored,
    /// The queue was re-planned.
    Replanned {
        /// How.
        how: ReplanHow,
    },
    /// A command (of a load or a re-plan) was rejected; nothing changed.
    CommandRejected {
        /// Key path of the offending field.
        field: String,
        /// Why.
        reason: String,
    },
    /// The failure policy acted.
    PolicyApplied {
        /// What it did.
        action: PolicyAction,
    },
    /// The last task ended and the queue is empty.
    MissionComplete,
}

/// What the failure policy did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PolicyAction {
    /// Went on with the next task.
    Continue,
    /// Re-sent the task (attempt 1 is the first retry).
    Retry {
        /// Retry number.
        attempt: u32,
    },
    /// Retries used up (or the retry could not be planned); went on with the next task.
    RetriesExhausted,
    /// Cleared the queue and commanded a hover at the actual position.
    Hover,
}

/// One entry of the planner's event log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlannerEvent {
    /// Time, s.
    pub t_s: f64,
    /// What happened.
    pub kind: PlannerEventKind,
    /// Task concerned, if any.
    pub task_id: Option<u32>,
    /// Human-readable detail.
    pub detail: String,
}

/// Task counts (SPEC §10: tasks completed/failed).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct TaskCounts {
    /// Tasks sent to the mid level (retries included).
    pub started: u32,
    /// Tasks that ended in success.
    pub succeeded: u32,
    /// Tasks that ended in failure (preemptions excluded).
    pub failed: u32,
    /// Tasks preempted by a `ReplaceNow` re-plan (or reported preempted by the mid level).
    pub preempted: u32,
    /// Retries sent by [`FailurePolicy::Retry`].
    pub retries: u32,
}

/// A queued task and the context where it ends.
#[derive(Debug, Clone, PartialEq)]
struct Queued {
    task: Task,
    end: TailContext,
}

/// Everything that defines the plan; the event log is kept apart.
#[derive(Debug, Clone, PartialEq)]
struct PlanState {
    geofence: Geofence,
    fence_center_ned_ft: Vec3,
    policy: FailurePolicy,
    queue: VecDeque<Queued>,
    current: Option<Queued>,
    /// End of the most recently sent task (the start before any); the base of the tail
    /// when the queue is empty.
    head_ctx: TailContext,
    next_id: u32,
    next_command_index: u32,
    counts: TaskCounts,
    /// (id of the last retry task sent, its retry number).
    retry: Option<(u32, u32)>,
}

impl PlanState {
    fn tail(&self) -> TailContext {
        self.queue.back().map_or(self.head_ctx, |q| q.end)
    }

    /// Where the outstanding task ends (or the head context if none is outstanding).
    fn current_end(&self) -> TailContext {
        self.current.as_ref().map_or(self.head_ctx, |q| q.end)
    }
}

/// The high-level mission planner (SPEC §4). `Clone` gives a snapshot.
#[derive(Debug, Clone, PartialEq)]
pub struct MissionPlanner {
    plan: PlanState,
    events: Vec<PlannerEvent>,
    last_t_s: f64,
}

impl MissionPlanner {
    /// A planner with an empty queue, the vehicle at `start_pos_ned_ft` hovering with
    /// heading `start_heading_rad`. The geofence is centred (horizontally) on the start
    /// position; it is checked with every command.
    pub fn new(
        geofence: Geofence,
        start_pos_ned_ft: Vec3,
        start_heading_rad: f64,
        policy: FailurePolicy,
    ) -> Self {
        MissionPlanner {
            plan: PlanState {
                geofence,
                fence_center_ned_ft: start_pos_ned_ft,
                policy,
                queue: VecDeque::new(),
                current: None,
                head_ctx: TailContext::hover(start_pos_ned_ft, start_heading_rad),
                next_id: 0,
                next_command_index: 0,
                counts: TaskCounts::default(),
                retry: None,
            },
            events: Vec::new(),
            last_t_s: 0.0,
        }
    }

    /// Validate a whole mission, adopt its geofence and append all its tasks. All or
    /// nothing: on error nothing changes (a `CommandRejected` event is logged).
    ///
    /// # Errors
    /// [`AmtcError::Config`] naming the key path of the first offending field.
    pub fn load(&mut self, mission: &Mission) -> Result<()> {
        let t_s = self.last_t_s;
        let result = mission.geofence.validate("geofence").and_then(|()| {
            let mut ex = Expander::new(&mission.geofence, &self.plan, self.plan.tail());
            ex.sections(&mission.sections)?;
            Ok(ex)
        });
        match result {
            Ok(ex) => {
                let n = ex.out.len() as u32;
                self.plan.next_id = ex.next_id;
                self.plan.next_command_index = ex.next_command_index;
                self.plan.queue.extend(ex.out);
                self.plan.geofence = mission.geofence;
                self.log(
                    t_s,
                    PlannerEventKind::MissionLoaded { tasks: n },
                    None,
                    format!("{n} tasks appended"),
                );
                Ok(())
            }
            Err(e) => Err(self.reject(t_s, e)),
        }
    }

    /// Change the queue at run time (SPEC §4). `Append` and `ReplaceAfterCurrent` take
    /// effect at the next task boundary; `ReplaceNow` at once, expanding from `x_actual`
    /// and preempting the outstanding task (the caller must then abandon it:
    /// [`ReplanEffect::abort_current`]); `Clear` empties the queue and takes no sections.
    /// All or nothing: on error nothing changes (a `CommandRejected` event is logged).
    /// Key paths index `sections` from 0.
    ///
    /// # Errors
    /// [`AmtcError::Config`] naming the offending field; for `ReplaceNow`, also when
    /// `x_actual` is not finite.
    pub fn replan(
        &mut self,
        how: ReplanHow,
        sections: &[Section],
        x_actual: &State,
        t_s: f64,
    ) -> Result<ReplanEffect> {
        self.last_t_s = t_s;
        let base = match how {
            ReplanHow::Append => self.plan.tail(),
            ReplanHow::ReplaceAfterCurrent => self.plan.current_end(),
            ReplanHow::ReplaceNow => {
                if !x_actual.iter().all(|v| v.is_finite()) {
                    let e = cfg(
                        "x_actual",
                        "(non-finite)",
                        "the actual state must be finite to re-plan from it",
                    );
                    return Err(self.reject(t_s, e));
                }
                TailContext::from_state(x_actual)
            }
            ReplanHow::Clear => {
                if !sections.is_empty() {
                    let e = cfg(
                        "sections",
                        sections.len(),
                        "clear takes no sections (use replace_after_current)",
                    );
                    return Err(self.reject(t_s, e));
                }
                self.plan.current_end()
            }
        };
        let geofence = self.plan.geofence;
        let result = geofence.validate("geofence").and_then(|()| {
            let mut ex = Expander::new(&geofence, &self.plan, base);
            ex.sections(sections)?;
            Ok(ex)
        });
        let ex = match result {
            Ok(ex) => ex,
            Err(e) => return Err(self.reject(t_s, e)),
        };
        let tasks_added = ex.out.len() as u32;
        self.plan.next_id = ex.next_id;
        self.plan.next_command_index = ex.next_command_index;
        let mut abort_current = false;
        match how {
            ReplanHow::Append => {}
            ReplanHow::ReplaceAfterCurrent | ReplanHow::Clear => self.plan.queue.clear(),
            ReplanHow::ReplaceNow => {
                self.plan.queue.clear();
                if let Some(q) = self.plan.current.take() {
                    abort_current = true;
                    self.plan.counts.preempted += 1;
                    self.log(
                        t_s,
                        PlannerEventKind::TaskFailed {
                            reason: FailureReason::Preempted,
                        },
                        Some(q.task.id),
                        "preempted by replace_now".into(),
                    );
                }
                self.plan.head_ctx = base;
            }
        }
        self.plan.queue.extend(ex.out);
        self.log(
            t_s,
            PlannerEventKind::Replanned { how },
            None,
            format!(
                "{tasks_added} tasks added, {} queued",
                self.plan.queue.len()
            ),
        );
        if abort_current && self.is_done() {
            self.log(t_s, PlannerEventKind::MissionComplete, None, self.summary());
        }
        Ok(ReplanEffect {
            abort_current,
            tasks_added,
        })
    }

    /// A safety action's re-plan (`crate::flight::safety`): `replace_now` with `sections`
    /// from `x_actual`, outside the geofence's checks (the vehicle may be outside the
    /// fence already, and `land` aims at the ground).
    ///
    /// # Errors
    /// As [`Self::replan`]; nothing changes then.
    pub fn safety_replace(
        &mut self,
        sections: &[Section],
        x_actual: &State,
        t_s: f64,
    ) -> Result<ReplanEffect> {
        let fence = self.plan.geofence;
        self.plan.geofence = Geofence {
            radius_ft: 1.0e12,
            min_altitude_ft: -1.0e12,
            max_altitude_ft: 1.0e12,
        };
        let r = self.replan(ReplanHow::ReplaceNow, sections, x_actual, t_s);
        self.plan.geofence = fence;
        r
    }

    /// Remove the head task, mark it outstanding and return it for the mid level. `None`
    /// while a task is outstanding or when the queue is empty.
    pub fn next_task(&mut self, t_s: f64) -> Option<Task> {
        self.last_t_s = t_s;
        if self.plan.current.is_some() {
            return None;
        }
        let q = self.plan.queue.pop_front()?;
        let task = q.task.clone();
        self.plan.head_ctx = q.end;
        self.plan.current = Some(q);
        self.plan.counts.started += 1;
        let detail = crate::event_text::TaskLine(&task).to_string();
        self.log(t_s, PlannerEventKind::TaskStarted, Some(task.id), detail);
        Some(task)
    }

    /// The mid level's answer for the outstanding task. A status for any other task id is
    /// ignored (and logged). On a failure the [`FailurePolicy`] is applied, re-planning
    /// from `x_actual` where it needs to.
    pub fn on_status(&mut self, status: TaskStatus, x_actual: &State, t_s: f64) {
        self.last_t_s = t_s;
        let id = status.task_id();
        let Some(q) = self.plan.current.take_if(|q| q.task.id == id) else {
            let detail = match &self.plan.current {
                Some(q) => format!(
                    "its status ({}) was ignored: task {} is outstanding",
                    status_word(&status),
                    q.task.id
                ),
                None => format!(
                    "its status ({}) was ignored: no task is outstanding",
                    status_word(&status)
                ),
            };
            self.log(t_s, PlannerEventKind::StatusIgnored, Some(id), detail);
            return;
        };
        match status {
            TaskStatus::Success { .. } => {
                self.plan.counts.succeeded += 1;
                self.log(
                    t_s,
                    PlannerEventKind::TaskSucceeded,
                    Some(id),
                    String::new(),
                );
            }
            TaskStatus::Failure {
                reason: FailureReason::Preempted,
                ..
            } => {
                self.plan.counts.preempted += 1;
                let kind = PlannerEventKind::TaskFailed {
                    reason: FailureReason::Preempted,
                };
                self.log(t_s, kind, Some(id), "preempted by the mid level".into());
            }
            TaskStatus::Failure { reason, .. } => {
                self.plan.counts.failed += 1;
                self.log(
                    t_s,
                    PlannerEventKind::TaskFailed { reason },
                    Some(id),
                    reason.as_str().into(),
                );
                self.apply_policy(&q, x_actual, t_s);
            }
        }
        if self.is_done() {
            self.log(t_s, PlannerEventKind::MissionComplete, None, self.summary());
        }
    }

    fn apply_policy(&mut self, failed: &Queued, x_actual: &State, t_s: f64) {
        let id = failed.task.id;
        let finite = x_actual.iter().all(|v| v.is_finite());
        match self.plan.policy {
            FailurePolicy::Continue => {
                self.log(
                    t_s,
                    PlannerEventKind::PolicyApplied {
                        action: PolicyAction::Continue,
                    },
                    Some(id),
                    String::new(),
                );
            }
            FailurePolicy::Retry { max_retries } => {
                let attempt = match self.plan.retry {
                    Some((rid, n)) if rid == id => n + 1,
                    _ => 1,
                };
                let retried = if !finite {
                    Err("the actual state is not finite".to_string())
                } else if attempt > max_retries {
                    Err(format!("{max_retries} retries used up"))
                } else {
                    self.retry_task(failed, x_actual)
                };
                match retried {
                    Ok(q) => {
                        let new_id = q.task.id;
                        self.plan.queue.push_front(q);
                        self.plan.retry = Some((new_id, attempt));
                        self.plan.counts.retries += 1;
                        let action = PolicyAction::Retry { attempt };
                        let detail = format!("retry {attempt} of {max_retries} as task {new_id}");
                        self.log(
                            t_s,
                            PlannerEventKind::PolicyApplied { action },
                            Some(id),
                            detail,
                        );
                    }
                    Err(why) => {
                        let action = PolicyAction::RetriesExhausted;
                        self.log(
                            t_s,
                            PlannerEventKind::PolicyApplied { action },
                            Some(id),
                            why,
                        );
                    }
                }
            }
            FailurePolicy::Hover => {
                // Without a usable actual state, hover at the failed task's target.
                let ctx = if finite {
                    TailContext::from_state(x_actual)
                } else {
                    TailContext::hover(failed.task.target_pos_ned_ft, failed.end.heading_rad)
                };
                let end = TailContext {
                    speed_ft_s: 0.0,
                    ..ctx
                };
                let task = Task {
                    id: self.plan.next_id,
                    command_index: failed.task.command_index,
                    kind: TaskKind::Hover,
                    duration_s: POLICY_HOVER_S,
                    target_pos_ned_ft: ctx.pos_ned_ft,
                    target_dir_ned: ctx.dir_ned,
                    target_heading_rad: None,
                    heading_mode: HeadingMode::Absolute,
                    target_speed_ft_s: 0.0,
                    cruise_speed_ft_s: 0.0,
                    max_speed_ft_s: failed.task.max_speed_ft_s,
                    max_accel_ft_s2: failed.task.max_accel_ft_s2,
                    max_climb_ft_s: failed.task.max_climb_ft_s,
                };
                self.plan.next_id += 1;
                let dropped = self.plan.queue.len();
                self.plan.queue.clear();
                let detail = format!(
                    "{dropped} queued tasks dropped; hover task {} at ({}, {}, {}) ft",
                    task.id,
                    crate::event_text::Num(ctx.pos_ned_ft.x),
                    crate::event_text::Num(ctx.pos_ned_ft.y),
                    crate::event_text::Num(ctx.pos_ned_ft.z)
                );
                self.plan.queue.push_back(Queued { task, end });
                self.log(
                    t_s,
                    PlannerEventKind::PolicyApplied {
                        action: PolicyAction::Hover,
                    },
                    Some(id),
                    detail,
                );
            }
        }
    }

    /// The failed task again, with a new id, re-planned from the actual state: a goto
    /// keeps its target and arrival direction (the queued tasks after it were expanded
    /// from them) and gets a new duration estimate from the actual distance and speed; a
    /// hover is repeated whole; a hold keeps the velocity it was to hold, from the actual
    /// position, and must stay inside the geofence.
    fn retry_task(&mut self, failed: &Queued, x: &State) -> std::result::Result<Queued, String> {
        let actual = TailContext::from_state(x);
        let mut task = failed.task.clone();
        let mut end = failed.end;
        match task.kind {
            TaskKind::Goto => {
                let leg = (task.target_pos_ned_ft - actual.pos_ned_ft).norm();
                task.duration_s = leg_time_s(
                    leg,
                    actual.speed_ft_s,
                    task.cruise_speed_ft_s,
                    task.target_speed_ft_s,
                    task.max_accel_ft_s2,
                );
            }
            TaskKind::Hover => {}
            TaskKind::Hold => {
                let target = actual.pos_ned_ft
                    + task.target_dir_ned * (task.target_speed_ft_s * task.duration_s);
                if let Some(why) = self
                    .plan
                    .geofence
                    .violation(&self.plan.fence_center_ned_ft, &target)
                {
                    return Err(format!("the re-planned hold's end {why}"));
                }
                task.target_pos_ned_ft = target;
                end.pos_ned_ft = target;
            }
        }
        task.id = self.plan.next_id;
        self.plan.next_id += 1;
        Ok(Queued { task, end })
    }

    /// The queued tasks, head first (the outstanding task is not among them).
    pub fn queue(&self) -> impl Iterator<Item = &Task> {
        self.plan.queue.iter().map(|q| &q.task)
    }

    /// Number of queued tasks.
    pub fn queue_len(&self) -> usize {
        self.plan.queue.len()
    }

    /// The outstanding task (sent, no status yet).
    pub fn current(&self) -> Option<&Task> {
        self.plan.current.as_ref().map(|q| &q.task)
    }

    /// Where the queued tasks end: the context the next appended command expands from.
    pub fn tail(&self) -> TailContext {
        self.plan.tail()
    }

    /// The geofence in force.
    pub fn geofence(&self) -> &Geofence {
        &self.plan.geofence
    }

    /// The failure policy.
    pub fn policy(&self) -> FailurePolicy {
        self.plan.policy
    }

    /// Set the failure policy (applies to the next failure).
    pub fn set_policy(&mut self, policy: FailurePolicy) {
        self.plan.policy = policy;
    }

    /// The event log since the last drain.
    pub fn events(&self) -> &[PlannerEvent] {
        &self.events
    }

    /// Take the event log since the last drain.
    pub fn drain_events(&mut self) -> std::vec::Drain<'_, PlannerEvent> {
        self.events.drain(..)
    }

    /// Task counts.
    pub fn counts(&self) -> TaskCounts {
        self.plan.counts
    }

    /// No task outstanding and none queued.
    pub fn is_done(&self) -> bool {
        self.plan.current.is_none() && self.plan.queue.is_empty()
    }

    fn summary(&self) -> String {
        let c = self.plan.counts;
        format!(
            "{} started, {} succeeded, {} failed, {} preempted, {} retries",
            c.started, c.succeeded, c.failed, c.preempted, c.retries
        )
    }

    fn log(&mut self, t_s: f64, kind: PlannerEventKind, task_id: Option<u32>, detail: String) {
        self.events.push(PlannerEvent {
            t_s,
            kind,
            task_id,
            detail,
        });
    }

    fn reject(&mut self, t_s: f64, e: AmtcError) -> AmtcError {
        if let AmtcError::Config {
            field,
            value,
            reason,
            ..
        } = &e
        {
            let kind = PlannerEventKind::CommandRejected {
                field: field.clone(),
                reason: reason.clone(),
            };
            self.log(t_s, kind, None, format!("value {value}"));
        }
        e
    }
}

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

fn cfg(
    field: impl Into<String>,
    value: impl std::fmt::Display,
    reason: impl Into<String>,
) -> AmtcError {
    AmtcError::config(SOURCE, field, value, reason)
}

fn fmt_vec3(p: &[f64; 3]) -> String {
    format!("[{}, {}, {}]", p[0], p[1], p[2])
}

fn course_of(dir: &Vec3) -> Option<f64> {
    (dir.x.hypot(dir.y) > 1e-6).then(|| dir.y.atan2(dir.x))
}

/// Expands sections into tasks from a tail context into a scratch list; the planner
/// commits the list only when every command passed.
struct Expander<'a> {
    geofence: &'a Geofence,
    center: Vec3,
    ctx: TailContext,
    next_id: u32,
    next_command_index: u32,
    /// Limits of the section being expanded.
    limits: Limits,
    out: Vec<Queued>,
}

impl<'a> Expander<'a> {
    fn new(geofence: &'a Geofence, plan: &PlanState, base: TailContext) -> Self {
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
        }
    }

    fn sections(&mut self, sections: &[Section]) -> Result<()> {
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

    fn command(&mut self, c: &Command, path: &str) -> Result<()> {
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

    fn hover(&mut self, duration_s: f64, heading: Option<f64>) {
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
    fn goto(&mut self, g: &GotoLeg, path: &str) -> Result<bool> {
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
struct GotoLeg {
    position: [f64; 3],
    cruise: f64,
    end_speed: f64,
    heading_deg: Option<f64>,
    mode: HeadingMode,
    speed_given: bool,
}

fn check_duration(v: f64, field: &str) -> Result<()> {
    if positive(v) {
        Ok(())
    } else {
        Err(cfg(field, v, "must be a finite number > 0"))
    }
}

fn check_speed(v: f64, limits: &Limits, field: &str) -> Result<()> {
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

fn check_climb(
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
fn check_heading(deg: Option<f64>, field: &str) -> Result<Option<f64>> {
    match deg {
        None => Ok(None),
        Some(d) if d.is_finite() => Ok(Some(wrap_pi(d * RAD_PER_DEG))),
        Some(d) => Err(cfg(field, d, "must be a finite number")),
    }
}

#[cfg(test)]
#[path = "planner_tests.rs"]
mod tests;
