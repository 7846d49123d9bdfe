//! Messages between the boxes of the flight graph: the planner ↔ trajectory-generator
//! protocol of SPEC §4 as fixed-size messages with sequence numbers, and the sizes of the
//! other flight messages, so the same components run unchanged when a middleware carries
//! the ports.

use super::*;

/// A task on the `task` port: `[seq, id, command_index, kind, duration_s, target_pos(3),
/// target_dir(3), has_heading, heading_rad, heading_mode, target_speed, cruise_speed,
/// max_speed, max_accel, has_climb, max_climb, abort]`. `seq` 0 means "no task yet";
/// `abort` 1 tells the mid level to drop the running task (a "replace now").
pub struct TaskMsg;

impl TaskMsg {
    /// Size of the message, f64 elements.
    pub const SIZE: usize = 21;

    /// Encode `task` with sequence number `seq`.
    pub fn encode(task: &Task, seq: u64, abort: bool, out: &mut [f64]) {
        if out.len() < Self::SIZE {
            return;
        }
        out[0] = seq as f64;
        out[1] = task.id as f64;
        out[2] = task.command_index as f64;
        out[3] = match task.kind {
            TaskKind::Goto => 0.0,
            TaskKind::Hover => 1.0,
            TaskKind::Hold => 2.0,
        };
        out[4] = task.duration_s;
        out[5..8].copy_from_slice(task.target_pos_ned_ft.as_slice());
        out[8..11].copy_from_slice(task.target_dir_ned.as_slice());
        out[11] = if task.target_heading_rad.is_some() {
            1.0
        } else {
            0.0
        };
        out[12] = task.target_heading_rad.unwrap_or(0.0);
        out[13] = match task.heading_mode {
            HeadingMode::Absolute => 0.0,
            HeadingMode::Coordinated => 1.0,
        };
        out[14] = task.target_speed_ft_s;
        out[15] = task.cruise_speed_ft_s;
        out[16] = task.max_speed_ft_s;
        out[17] = task.max_accel_ft_s2;
        out[18] = if task.max_climb_ft_s.is_some() {
            1.0
        } else {
            0.0
        };
        out[19] = task.max_climb_ft_s.unwrap_or(0.0);
        out[20] = if abort { 1.0 } else { 0.0 };
    }

    /// Decode a message; `None` for a malformed one. Returns `(seq, task, abort)`.
    pub fn decode(m: &[f64]) -> Option<(u64, Task, bool)> {
        if m.len() < Self::SIZE || !m.iter().all(|v| v.is_finite()) || m[0] < 1.0 {
            return None;
        }
        let kind = match m[3] as i64 {
            0 => TaskKind::Goto,
            1 => TaskKind::Hover,
            2 => TaskKind::Hold,
            _ => return None,
        };
        let task = Task {
            id: m[1] as u32,
            command_index: m[2] as u32,
            kind,
            duration_s: m[4],
            target_pos_ned_ft: Vec3::new(m[5], m[6], m[7]),
            target_dir_ned: Vec3::new(m[8], m[9], m[10]),
            target_heading_rad: if m[11] > 0.5 { Some(m[12]) } else { None },
            heading_mode: if m[13] > 0.5 {
                HeadingMode::Coordinated
            } else {
                HeadingMode::Absolute
            },
            target_speed_ft_s: m[14],
            cruise_speed_ft_s: m[15],
            max_speed_ft_s: m[16],
            max_accel_ft_s2: m[17],
            max_climb_ft_s: if m[18] > 0.5 { Some(m[19]) } else { None },
        };
        Some((m[0] as u64, task, m[20] > 0.5))
    }
}

/// A task status on the `task_status` port: `[seq, task_id, code, reason]`, code 1 success,
/// 2 failure; reason the index of [`FailureReason`] (0 when none).
pub struct StatusMsg;

impl StatusMsg {
    /// Size of the message, f64 elements.
    pub const SIZE: usize = 4;

    pub(crate) fn reason_code(r: FailureReason) -> f64 {
        match r {
            FailureReason::PositionTolerance => 1.0,
            FailureReason::SpeedTolerance => 2.0,
            FailureReason::HeadingTolerance => 3.0,
            FailureReason::Infeasible => 4.0,
            FailureReason::Preempted => 5.0,
        }
    }

    /// Encode `status` with sequence number `seq`.
    pub fn encode(status: &TaskStatus, seq: u64, out: &mut [f64]) {
        if out.len() < Self::SIZE {
            return;
        }
        out[0] = seq as f64;
        out[1] = status.task_id() as f64;
        match *status {
            TaskStatus::Success { .. } => {
                out[2] = 1.0;
                out[3] = 0.0;
            }
            TaskStatus::Failure { reason, .. } => {
                out[2] = 2.0;
                out[3] = Self::reason_code(reason);
            }
        }
    }

    /// Decode a message; `None` for "no status yet" or a malformed one.
    pub fn decode(m: &[f64]) -> Option<(u64, TaskStatus)> {
        if m.len() < Self::SIZE || !m.iter().all(|v| v.is_finite()) || m[0] < 1.0 {
            return None;
        }
        let task_id = m[1] as u32;
        let status = match m[2] as i64 {
            1 => TaskStatus::Success { task_id },
            2 => {
                let reason = match m[3] as i64 {
                    1 => FailureReason::PositionTolerance,
                    2 => FailureReason::SpeedTolerance,
                    3 => FailureReason::HeadingTolerance,
                    4 => FailureReason::Infeasible,
                    5 => FailureReason::Preempted,
                    _ => return None,
                };
                TaskStatus::Failure { task_id, reason }
            }
            _ => return None,
        };
        Some((m[0] as u64, status))
    }
}

/// Size of the controller's `mode` port: `[code, alpha]`, code as in [`ModeLabels`].
pub const MODE_MSG_SIZE: usize = 2;
/// Size of the vehicle's `status` port: 5 position-limited flags, 5 rate-limited flags,
/// a non-finite flag (1.0 = set).
pub const PLANT_STATUS_SIZE: usize = 2 * NU + 1;

/// The vehicle link's failsafe on the `link` port (vehicle → trajectory generator; issue
/// 12, `docs/safety.md`): `[phase, engagements, x_d(13)]` — phase 0 passing (commands
/// arrive), 1 holding (the link flies its own hold), 2 handing back; the number of
/// take-overs so far; the hold's set point (zeros while passing). In process the link
/// always passes (the lock-step graph never loses a command).
pub struct LinkMsg;

impl LinkMsg {
    /// Size of the message, f64 elements.
    pub const SIZE: usize = 2 + NX;

    /// The phase code of `phase`.
    pub fn phase_code(phase: FailsafePhase) -> f64 {
        match phase {
            FailsafePhase::Passing => 0.0,
            FailsafePhase::Holding => 1.0,
            FailsafePhase::HandingBack => 2.0,
        }
    }

    /// Encode the failsafe's phase, take-over count and hold set point.
    pub fn encode(phase: FailsafePhase, engagements: u32, hold_x_d: &State, out: &mut [f64]) {
        if out.len() < Self::SIZE {
            return;
        }
        out[0] = Self::phase_code(phase);
        out[1] = f64::from(engagements);
        if phase == FailsafePhase::Passing {
            out[2..Self::SIZE].fill(0.0);
        } else {
            out[2..Self::SIZE].copy_from_slice(hold_x_d.as_slice());
        }
    }

    /// Decode: the phase (a malformed or short message reads as passing) and the hold's
    /// set point when it is finite.
    pub fn decode(m: &[f64]) -> (FailsafePhase, Option<State>) {
        if m.len() < Self::SIZE || !m[0].is_finite() {
            return (FailsafePhase::Passing, None);
        }
        let phase = match m[0].round() as i64 {
            1 => FailsafePhase::Holding,
            2 => FailsafePhase::HandingBack,
            _ => FailsafePhase::Passing,
        };
        let x = State::from_column_slice(&m[2..Self::SIZE]);
        (phase, all_finite(&x).then_some(x))
    }
}
