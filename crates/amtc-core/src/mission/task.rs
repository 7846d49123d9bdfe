//! Tasks: what the mission planner sends the trajectory generator (SPEC §4), and the
//! status the trajectory generator answers with.
//!
//! All quantities inside are in the internal units (ft, s, rad); the planner converts
//! the degrees of the mission file at expansion.

use crate::state::Vec3;
use serde::{Deserialize, Serialize};

/// How the task's heading is commanded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum HeadingMode {
    /// ψ_d from the heading spline (target heading is absolute).
    #[default]
    Absolute,
    /// ψ_d = course (path direction) + the spline's offset (target heading is an offset).
    Coordinated,
}

/// What kind of motion the task asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TaskKind {
    /// Fly a path to `target_pos_ned_ft`, arriving along `target_dir_ned` at `target_speed_ft_s`.
    Goto,
    /// Hold position `target_pos_ned_ft` for `duration_s` (turning to the target heading).
    Hover,
    /// Keep the current velocity and heading for `duration_s`.
    Hold,
}

/// One task of the queue (SPEC §4).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Task {
    /// Unique, increasing id given by the planner.
    pub id: u32,
    /// Index of the mission command the task came from (for logs and errors).
    pub command_index: u32,
    /// Kind of motion.
    pub kind: TaskKind,
    /// Time to complete, s: the duration of a hover or hold; for a goto the planner's
    /// estimate (the trajectory generator computes the real one).
    pub duration_s: f64,
    /// Target position, NED ft.
    pub target_pos_ned_ft: Vec3,
    /// Target flight-path direction at arrival (unit vector, NED); for a hover the
    /// direction of the last motion (used only for coordinated heading).
    pub target_dir_ned: Vec3,
    /// Target heading, rad: absolute heading in `Absolute` mode, offset from the course in
    /// `Coordinated` mode; `None` keeps the heading the task starts with (absolute mode)
    /// or a zero offset (coordinated mode).
    pub target_heading_rad: Option<f64>,
    /// Heading mode.
    pub heading_mode: HeadingMode,
    /// Speed at the end of the task, ft/s (0 for goto_hover and hover).
    pub target_speed_ft_s: f64,
    /// Cruise speed along the path, ft/s (≥ target speed for a goto_hover).
    pub cruise_speed_ft_s: f64,
    /// Section's maximum speed, ft/s.
    pub max_speed_ft_s: f64,
    /// Section's maximum acceleration, ft/s².
    pub max_accel_ft_s2: f64,
    /// Section's maximum climb/descent rate, ft/s (`None`: unlimited).
    pub max_climb_ft_s: Option<f64>,
}

/// Why a task failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FailureReason {
    /// Position not within tolerance at the end of the task.
    PositionTolerance,
    /// Speed not within tolerance at the end of the task.
    SpeedTolerance,
    /// Heading not within tolerance at the end of the task.
    HeadingTolerance,
    /// The task could not be planned (degenerate path, non-finite input).
    Infeasible,
    /// The task was preempted by a "replace now" re-plan or a clear.
    Preempted,
}

impl FailureReason {
    /// Short snake_case name, as written in event logs.
    pub fn as_str(self) -> &'static str {
        match self {
            FailureReason::PositionTolerance => "position_tolerance",
            FailureReason::SpeedTolerance => "speed_tolerance",
            FailureReason::HeadingTolerance => "heading_tolerance",
            FailureReason::Infeasible => "infeasible",
            FailureReason::Preempted => "preempted",
        }
    }
}

/// The mid level's answer for a task.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum TaskStatus {
    /// The task ended within its tolerances.
    Success { task_id: u32 },
    /// The task ended outside a tolerance or could not be executed.
    Failure { task_id: u32, reason: FailureReason },
}

impl TaskStatus {
    /// The id of the task this status answers.
    pub fn task_id(&self) -> u32 {
        match *self {
            TaskStatus::Success { task_id } | TaskStatus::Failure { task_id, .. } => task_id,
        }
    }
}
