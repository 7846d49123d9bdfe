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
use crate::error::{AmtcError, Result};
use crate::mission::task::{FailureReason, HeadingMode, Task, TaskKind, TaskStatus};
use crate::state::{ix, State, Vec3};

use super::expand::{cfg, leg_time_s, Expander};
use super::file::{Geofence, Mission, Section};

/// `source_name` of the errors raised while validating commands.
pub(super) const SOURCE: &str = "mission";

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
pub(super) const REL_SLACK: f64 = 1e-9;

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
pub(super) struct Queued {
    pub(super) task: Task,
    pub(super) end: TailContext,
}

/// Everything that defines the plan; the event log is kept apart.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct PlanState {
    pub(super) geofence: Geofence,
    pub(super) fence_center_ned_ft: Vec3,
    pub(super) policy: FailurePolicy,
    pub(super) queue: VecDeque<Queued>,
    pub(super) current: Option<Queued>,
    /// End of the most recently sent task (the start before any); the base of the tail
    /// when the queue is empty.
    pub(super) head_ctx: TailContext,
    pub(super) next_id: u32,
    pub(super) next_command_index: u32,
    pub(super) counts: TaskCounts,
    /// (id of the last retry task sent, its retry number).
    pub(super) retry: Option<(u32, u32)>,
    /// Margin inside the fence that a plan's path keeps, ft.
    pub(super) fence_margin_ft: f64,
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
                fence_margin_ft: 0.0,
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

    /// The margin inside the geofence that every plan's path keeps (checked at load and
    /// at every re-plan; `crate::flight::safety`), ft; 0 until set. A negative or NaN
    /// margin is taken as 0.
    pub fn set_fence_margin(&mut self, margin_ft: f64) {
        self.plan.fence_margin_ft = if margin_ft > 0.0 { margin_ft } else { 0.0 };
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

#[cfg(test)]
#[path = "planner_tests.rs"]
mod tests;

#[path = "planner_state.rs"]
mod state;
pub use state::*;
