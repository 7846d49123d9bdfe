//! Event sentences: what the planner, the trajectory generator and the runtime write into
//! the event log (`events.csv`, the MCAP log channel, MAVLink STATUSTEXT), in words a
//! flight engineer reads without the source at hand.
//!
//! Every sentence that concerns a task starts with `task <id>` (the Python side reads the
//! task id from it); numbers are printed to the precision they mean (whole feet stay
//! whole, no `110.46000000000001`). Formatting runs only when an event is logged, never in
//! the per-step path.

use std::fmt;

use crate::mission::task::{FailureReason, HeadingMode, Task, TaskKind};
use crate::mission::{PlannerEvent, PlannerEventKind, PolicyAction, ReplanHow};
use crate::runtime::ComponentStatus;
use crate::units::DEG_PER_RAD;

/// A number as a person writes it: integers without a decimal point, others to 0.1
/// (−0 prints as 0).
pub struct Num(pub f64);

impl fmt::Display for Num {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let v = self.0;
        if !v.is_finite() {
            return write!(f, "{v}");
        }
        let r = (v * 10.0).round() / 10.0;
        let r = if r == 0.0 { 0.0 } else { r };
        if (r - r.round()).abs() < 1e-9 {
            write!(f, "{}", r.round() as i64)
        } else {
            write!(f, "{r:.1}")
        }
    }
}

/// The task as it starts: `task 1 goto (600, 0, -50) ft at 20 ft/s`.
pub struct TaskLine<'a>(pub &'a Task);

impl fmt::Display for TaskLine<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let t = self.0;
        let p = &t.target_pos_ned_ft;
        let pos = format_args!("({}, {}, {}) ft", Num(p.x), Num(p.y), Num(p.z));
        match t.kind {
            TaskKind::Goto => {
                write!(
                    f,
                    "task {} goto {pos} at {} ft/s",
                    t.id,
                    Num(t.cruise_speed_ft_s)
                )?;
                if (t.target_speed_ft_s - t.cruise_speed_ft_s).abs() > 1e-9 {
                    write!(f, ", arriving at {} ft/s", Num(t.target_speed_ft_s))?;
                }
            }
            TaskKind::Hover => write!(
                f,
                "task {} hover at {pos} for {} s",
                t.id,
                Num(t.duration_s)
            )?,
            TaskKind::Hold => write!(
                f,
                "task {} hold at {} ft/s for {} s, to {pos}",
                t.id,
                Num(t.target_speed_ft_s),
                Num(t.duration_s)
            )?,
        }
        if let Some(h) = t.target_heading_rad {
            match t.heading_mode {
                HeadingMode::Absolute => write!(f, ", heading {}°", Num(h * DEG_PER_RAD))?,
                HeadingMode::Coordinated => {
                    write!(f, ", nose {}° off the path", Num(h * DEG_PER_RAD))?
                }
            }
        }
        write!(f, " (command {})", t.command_index)
    }
}

/// Why a task failed, as a clause: `its position was not within tolerance ...`.
pub fn failure_clause(reason: FailureReason) -> &'static str {
    match reason {
        FailureReason::PositionTolerance => {
            "the position was not within its tolerance (pos_tol_ft) when the settling time ran out"
        }
        FailureReason::SpeedTolerance => {
            "the speed was not within its tolerance (speed_tol_ft_s) when the settling time ran out"
        }
        FailureReason::HeadingTolerance => {
            "the heading was not within its tolerance (heading_tol_deg) when the settling time ran out"
        }
        FailureReason::Infeasible => "it could not be planned (degenerate path or non-finite input)",
        FailureReason::Preempted => "it was preempted",
    }
}

fn how_text(how: ReplanHow) -> &'static str {
    match how {
        ReplanHow::Append => "append",
        ReplanHow::ReplaceAfterCurrent => "replace after the current task",
        ReplanHow::ReplaceNow => "replace now",
        ReplanHow::Clear => "clear",
    }
}

/// The sentence of a planner event. The planner's `detail` carries the parts only it
/// knows (the started task's line, counts, the policy's outcome).
pub struct PlannerSentence<'a>(pub &'a PlannerEvent);

impl fmt::Display for PlannerSentence<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let ev = self.0;
        let id = ev.task_id.unwrap_or(u32::MAX);
        let d = ev.detail.as_str();
        match &ev.kind {
            PlannerEventKind::MissionLoaded { tasks } => {
                write!(f, "mission loaded: {tasks} tasks queued")
            }
            PlannerEventKind::TaskStarted => write!(f, "{d} started"),
            PlannerEventKind::TaskSucceeded => write!(f, "task {id} succeeded"),
            PlannerEventKind::TaskFailed {
                reason: FailureReason::Preempted,
            } => write!(f, "task {id} {d}"),
            PlannerEventKind::TaskFailed { reason } => {
                write!(f, "task {id} failed: {}", failure_clause(*reason))
            }
            PlannerEventKind::StatusIgnored => write!(f, "task {id}: {d}"),
            PlannerEventKind::Replanned { how } => {
                write!(f, "re-planned ({}): {d}", how_text(*how))
            }
            PlannerEventKind::CommandRejected { field, reason } => {
                write!(
                    f,
                    "mission command rejected, nothing changed: {field} ({d}): {reason}"
                )
            }
            PlannerEventKind::PolicyApplied { action } => match action {
                PolicyAction::Continue => write!(
                    f,
                    "task {id}: failure policy continue, going on with the next task"
                ),
                PolicyAction::Retry { .. } => write!(f, "task {id}: failure policy retry, {d}"),
                PolicyAction::RetriesExhausted => {
                    write!(f, "task {id}: failure policy retry gave up ({d}), going on with the next task")
                }
                PolicyAction::Hover => write!(f, "task {id}: failure policy hover, {d}"),
            },
            PlannerEventKind::MissionComplete => write!(f, "mission complete: {d}"),
        }
    }
}

/// A component status in words: `fault (code 3)`.
pub struct StatusText(pub ComponentStatus);

impl fmt::Display for StatusText {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.0 {
            ComponentStatus::Ok => write!(f, "ok"),
            ComponentStatus::Warning(c) => write!(f, "warning (code {c})"),
            ComponentStatus::Fault(c) => write!(f, "fault (code {c})"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_read_as_written() {
        assert_eq!(Num(400.0).to_string(), "400");
        assert_eq!(Num(-50.0).to_string(), "-50");
        assert_eq!(Num(-0.0).to_string(), "0");
        assert_eq!(Num(110.46000000000001).to_string(), "110.5");
        assert_eq!(Num(2.25).to_string(), "2.3");
        assert_eq!(Num(-0.04).to_string(), "0");
    }

    #[test]
    fn failure_sentences_name_the_task_and_the_limit() {
        let ev = PlannerEvent {
            t_s: 1.0,
            kind: PlannerEventKind::TaskFailed {
                reason: FailureReason::SpeedTolerance,
            },
            task_id: Some(3),
            detail: String::new(),
        };
        let s = PlannerSentence(&ev).to_string();
        assert!(s.starts_with("task 3 failed: the speed"), "{s}");
        assert!(s.contains("speed_tol_ft_s"), "{s}");
        assert!(!s.contains('{') && !s.contains("::"), "{s}");
    }
}
