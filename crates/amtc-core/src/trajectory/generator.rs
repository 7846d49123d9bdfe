//! Trajectory generator: the mid level of SPEC §5 (task → set points `x_d(k)`, preview
//! `x_d(k..k+N)`).
//!
//! A goto builds a cubic Hermite path from the actual position to the target, leaving along
//! the actual velocity (toward the target when hovering), arriving along the target
//! flight-path direction, parameterized by arc length (Gauss–Legendre per spline-parameter
//! segment, s → u by a table and safeguarded Newton). The speed profile is the exact
//! forward–backward pass over an arc-length grid under `v²κ ≤ a_max`,
//! `|dv/dt| ≤ sqrt(a_max² − (v²κ)²)`, `v ≤ v_max` and `|v t_z| ≤ climb_max`, with the
//! curvature of each grid segment bounded from above over the whole segment (not only at
//! the nodes), so every sampled set point honours the limits, not only the grid points.
//! Heading: a zero-rate cubic (smoothstep) from the actual heading to the target, the short
//! way round; coordinated mode adds it, as an offset, to the path's course. Roll, pitch and
//! rotor speed come from a speed-indexed [`TrimSchedule`]. After the path (and with no
//! task), set points are extrapolated at constant velocity and heading, so a hover stays a
//! hover and the set point never jumps when a task ends.
//!
//! `step` and `preview` allocate nothing and never panic; `start_task` reuses buffers
//! reserved at construction.

// `!(x > y)` is deliberate throughout: NaN must fail every range check.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use super::config::*;
use super::path::*;
use super::trim::*;
use crate::angles::{angle_diff, wrap_pi};
use crate::error::{positive, AmtcError, Result};
use crate::mission::task::{FailureReason, HeadingMode, Task, TaskKind, TaskStatus};
use crate::state::{all_finite, ix, State, Vec3};
use crate::units::{G_FT_S2, RAD_PER_DEG};

/// Half-step of the central difference that gives the attitude-rate feed-forward, s.
const FF_DIFF_S: f64 = 1e-3;

// ---------------------------------------------------------------------------------------
// Plan: what the set point is as a function of time
// ---------------------------------------------------------------------------------------

/// Heading (absolute mode) or offset from the course (coordinated mode):
/// `start + delta · (3σ² − 2σ³)`, `σ = τ / duration` clamped to [0, 1] (zero rate at both
/// ends, so a heading change never starts with a step in yaw rate).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct HeadingPlan {
    pub(super) mode: HeadingMode,
    pub(super) start_rad: f64,
    pub(super) delta_rad: f64,
    pub(super) duration_s: f64,
    /// Course used where the path is (nearly) vertical and has none.
    pub(super) course_fallback_rad: f64,
}

impl HeadingPlan {
    pub(super) fn constant(psi: f64) -> Self {
        HeadingPlan {
            mode: HeadingMode::Absolute,
            start_rad: psi,
            delta_rad: 0.0,
            duration_s: 0.0,
            course_fallback_rad: psi,
        }
    }
    #[inline]
    pub(super) fn value_rate(&self, tau: f64) -> (f64, f64) {
        if !(self.duration_s > 0.0) || self.delta_rad == 0.0 {
            return (self.start_rad + self.delta_rad, 0.0);
        }
        let sg = (tau / self.duration_s).clamp(0.0, 1.0);
        let h = sg * sg * (3.0 - 2.0 * sg);
        let dh = 6.0 * sg * (1.0 - sg) / self.duration_s;
        (self.start_rad + self.delta_rad * h, self.delta_rad * dh)
    }
}

/// The set point as a function of time since `t0_s`: the path while it lasts, then
/// constant-velocity extrapolation from its end (`end_*`); heading from `heading`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Plan {
    pub(super) t0_s: f64,
    pub(super) has_path: bool,
    pub(super) path_duration_s: f64,
    /// Half-width of the jerk-limiting average of this path, s (0: raw profile). The path
    /// branch lasts `path_duration_s + smooth_s`; the extrapolation after it starts at
    /// `path_duration_s` (they agree where the average window has left the grid).
    pub(super) smooth_s: f64,
    pub(super) end_pos_ned_ft: Vec3,
    pub(super) end_vel_ned_ft_s: Vec3,
    pub(super) end_course_rad: f64,
    pub(super) heading: HeadingPlan,
}

impl Plan {
    /// Constant velocity and heading from a set point at `t_s` (idle, hold).
    pub(super) fn extrapolate_from(x: &State, t_s: f64) -> Self {
        Plan {
            t0_s: t_s,
            has_path: false,
            path_duration_s: 0.0,
            smooth_s: 0.0,
            end_pos_ned_ft: Vec3::new(x[ix::X], x[ix::Y], x[ix::Z]),
            end_vel_ned_ft_s: Vec3::new(x[ix::VX], x[ix::VY], x[ix::VZ]),
            end_course_rad: x[ix::PSI],
            heading: HeadingPlan::constant(x[ix::PSI]),
        }
    }
}

/// The task being executed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct ActiveTask {
    pub(super) id: u32,
    /// Time since the plan start at which the completion check begins, s.
    pub(super) check_from_s: f64,
}

/// The trajectory generator (SPEC §5). `Clone` snapshots it completely.
#[derive(Debug, Clone)]
pub struct TrajectoryGenerator {
    pub(super) config: TrajectoryConfig,
    pub(super) schedule: TrimSchedule,
    pub(super) path: PathProfile,
    pub(super) plan: Plan,
    pub(super) active: Option<ActiveTask>,
    /// A status decided at `start_task` (infeasible task), returned by the next `step`.
    pub(super) pending: Option<TaskStatus>,
    /// False until the first `reset` (or lazy reset in `step`): no set point exists yet.
    pub(super) has_setpoint: bool,
}

/// Why a task's inputs are not usable.
pub(super) fn infeasible(task: &Task, what: &str) -> AmtcError {
    AmtcError::Infeasible(format!(
        "task {} (command {}): {what}",
        task.id, task.command_index
    ))
}

impl TrajectoryGenerator {
    /// A generator with its buffers reserved; it hovers at the origin until `reset`.
    ///
    /// # Errors
    /// [`AmtcError::Config`] if `config` fails [`TrajectoryConfig::validate`].
    pub fn new(config: TrajectoryConfig, schedule: TrimSchedule) -> Result<Self> {
        config.validate()?;
        let path = PathProfile::with_capacity(config.max_grid_points);
        Ok(TrajectoryGenerator {
            config,
            schedule,
            path,
            plan: Plan::extrapolate_from(&State::zeros(), 0.0),
            active: None,
            pending: None,
            has_setpoint: false,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &TrajectoryConfig {
        &self.config
    }

    /// Drop any task and hover at the actual position and heading.
    ///
    /// # Errors
    /// [`AmtcError::Infeasible`] if the position or heading of `x_actual` or `t_s` is not
    /// finite; the generator is left unchanged.
    pub fn reset(&mut self, x_actual: &State, t_s: f64) -> Result<()> {
        let p = Vec3::new(x_actual[ix::X], x_actual[ix::Y], x_actual[ix::Z]);
        let psi = x_actual[ix::PSI];
        if !(all_finite(&p) && psi.is_finite() && t_s.is_finite()) {
            return Err(AmtcError::Infeasible(
                "reset from a non-finite state or time".into(),
            ));
        }
        let mut x = State::zeros();
        x[ix::X] = p.x;
        x[ix::Y] = p.y;
        x[ix::Z] = p.z;
        x[ix::PSI] = wrap_pi(psi);
        self.plan = Plan::extrapolate_from(&x, t_s);
        self.active = None;
        self.pending = None;
        self.has_setpoint = true;
        Ok(())
    }

    /// Start `task` at `t_s` from the actual state (at a task boundary, or at once for a
    /// "replace now"). Any running task is dropped without a status (the caller reports
    /// it as preempted). Allocates nothing once constructed (buffers are reused).
    ///
    /// A goto whose target is within `min_path_length_ft` of the start is a zero-length
    /// path: the set point is the target with the target velocity, and the completion
    /// check starts at once (after the heading turn, if any).
    ///
    /// # Errors
    /// [`AmtcError::Infeasible`] if the task or the actual state is not usable (non-finite
    /// values, non-positive limits, target speed above the max speed, a zero target
    /// direction, a profile that stops). The generator then extrapolates the previous set
    /// point and the next `step` returns `Failure { reason: Infeasible }`, so the
    /// planner's protocol holds whether or not the caller forwards the error.
    pub fn start_task(&mut self, task: &Task, x_actual: &State, t_s: f64) -> Result<()> {
        let x_prev = if self.has_setpoint {
            self.sample(t_s)
        } else {
            *x_actual
        };
        let a_prev = if self.has_setpoint {
            self.kinematics(t_s).2
        } else {
            Vec3::zeros()
        };
        self.active = None;
        self.pending = None;
        let planned = if !t_s.is_finite() {
            Err(infeasible(task, "start time is not finite"))
        } else {
            match task.kind {
                TaskKind::Goto => self.plan_goto(task, x_actual, &a_prev, t_s),
                TaskKind::Hover => self.plan_hover(task, x_actual, t_s),
                TaskKind::Hold => self.plan_hold(task, &x_prev, t_s),
            }
        };
        match planned {
            Ok(check_from_s) => {
                self.active = Some(ActiveTask {
                    id: task.id,
                    check_from_s,
                });
                self.has_setpoint = true;
                Ok(())
            }
            Err(e) => {
                if all_finite(&x_prev) && t_s.is_finite() {
                    self.plan = Plan::extrapolate_from(&x_prev, t_s);
                    self.has_setpoint = true;
                }
                self.pending = Some(TaskStatus::Failure {
                    task_id: task.id,
                    reason: FailureReason::Infeasible,
                });
                Err(e)
            }
        }
    }

    pub(super) fn yaw_turn_time_s(&self, delta_rad: f64) -> f64 {
        // Smoothstep peak rate is 1.5 Δψ / T.
        1.5 * delta_rad.abs() / (self.config.max_yaw_rate_deg_s * RAD_PER_DEG)
    }

    /// Plans a goto; returns the time from start at which the completion check begins.
    pub(super) fn plan_goto(
        &mut self,
        task: &Task,
        x: &State,
        a_prev: &Vec3,
        t_s: f64,
    ) -> Result<f64> {
        let p0 = Vec3::new(x[ix::X], x[ix::Y], x[ix::Z]);
        let v0 = Vec3::new(x[ix::VX], x[ix::VY], x[ix::VZ]);
        let psi0 = x[ix::PSI];
        if !(all_finite(&p0) && all_finite(&v0) && psi0.is_finite()) {
            return Err(infeasible(task, "actual state is not finite"));
        }
        let p1 = task.target_pos_ned_ft;
        if !all_finite(&p1) {
            return Err(infeasible(task, "target position is not finite"));
        }
        let dir_norm = task.target_dir_ned.norm();
        if !(dir_norm > 1e-9 && dir_norm.is_finite()) {
            return Err(infeasible(task, "target direction is zero or not finite"));
        }
        let d1 = task.target_dir_ned / dir_norm;
        if !positive(task.max_speed_ft_s) {
            return Err(infeasible(task, "max speed is not positive"));
        }
        if !positive(task.max_accel_ft_s2) {
            return Err(infeasible(task, "max acceleration is not positive"));
        }
        if !(task.target_speed_ft_s >= 0.0 && task.target_speed_ft_s <= task.max_speed_ft_s) {
            return Err(infeasible(task, "target speed outside [0, max speed]"));
        }
        if !(task.cruise_speed_ft_s >= 0.0 && task.cruise_speed_ft_s.is_finite()) {
            return Err(infeasible(task, "cruise speed is negative or not finite"));
        }
        if let Some(c) = task.max_climb_ft_s {
            if !positive(c) {
                return Err(infeasible(task, "max climb rate is not positive"));
            }
        }
        if let Some(h) = task.target_heading_rad {
            if !h.is_finite() {
                return Err(infeasible(task, "target heading is not finite"));
            }
        }
        let chord = p1 - p0;
        let chord_len = chord.norm();
        let start_speed = v0.norm();
        let v_end = task.target_speed_ft_s;
        let end_course = course_of(&d1, &Vec3::zeros()).map_or(psi0, |(c, _)| c);

        // The path's end speed is below the target when the path is too short to reach it;
        // the extrapolation after the path continues at the end speed actually reached.
        let (has_path, path_duration_s, course0, v_path_end, smooth_s) =
            if chord_len < self.config.min_path_length_ft {
                (false, 0.0, end_course, v_end, 0.0)
            } else {
                let (cubic, dir0) = goto_cubic(
                    p0,
                    &v0,
                    p1,
                    d1,
                    v_end,
                    task.max_accel_ft_s2,
                    self.config.hover_speed_threshold_ft_s,
                );
                let length = self.path.build_table(cubic);
                if !(length.is_finite() && length > 0.0) {
                    return Err(infeasible(task, "path length is not finite and positive"));
                }
                let v_cap = task
                    .max_speed_ft_s
                    .min(task.cruise_speed_ft_s.max(start_speed).max(v_end));
                // Jerk limiting: the raw profile first continues the previous set point's
                // along-track acceleration for T (the average then starts at the actual
                // speed with that acceleration), then runs the forward–backward profile.
                let mut tt = self.config.jerk_window_s;
                let (mut s_start, mut v_startp) = (0.0, start_speed);
                let (mut pv0, mut pa0, mut pc) = (0.0, 0.0, 0.0);
                if tt > 0.0 {
                    let a_along = if start_speed > self.config.hover_speed_threshold_ft_s {
                        a_prev.dot(&dir0)
                    } else {
                        0.0
                    };
                    // The pre-motion must not reverse within ±T or exceed the limit.
                    // The previous set point's acceleration is continued even when it is
                    // above the new section's limit (a re-plan into a gentler section):
                    // the average then brings it within the limit over T, never a step.
                    let lim = (start_speed / tt).min(task.max_accel_ft_s2.max(a_along.abs()));
                    let a0 = if a_along.is_finite() {
                        a_along.max(-lim).min(lim)
                    } else {
                        0.0
                    };
                    let c = a0 * tt * tt / 12.0;
                    let s1 = start_speed * tt + 0.5 * a0 * tt * tt - c;
                    if s1 >= 0.0 && s1 < 0.5 * length {
                        s_start = s1;
                        v_startp = start_speed + a0 * tt;
                        pv0 = start_speed;
                        pa0 = a0;
                        pc = c;
                    } else {
                        tt = 0.0;
                    }
                }
                let dur = self
                    .path
                    .build_profile(
                        s_start,
                        self.config.grid_spacing_ft,
                        self.config.max_grid_points,
                        v_startp,
                        v_end,
                        v_cap,
                        task.max_accel_ft_s2,
                        task.max_climb_ft_s,
                    )
                    .map_err(|e| infeasible(task, &e.to_string()))?;
                self.path.smooth_t = tt;
                self.path.pre_v0 = pv0;
                self.path.pre_a0 = pa0;
                self.path.pre_c = pc;
                let c0 = course_of(&cubic.d1(0.0), &cubic.d2(0.0)).map_or(psi0, |(c, _)| c);
                (
                    true,
                    dur + tt,
                    c0,
                    self.path.v.last().copied().unwrap_or(v_end),
                    tt,
                )
            };

        let (start, target) = match task.heading_mode {
            HeadingMode::Absolute => (psi0, task.target_heading_rad.unwrap_or(psi0)),
            HeadingMode::Coordinated => (
                angle_diff(psi0, course0),
                task.target_heading_rad.unwrap_or(0.0),
            ),
        };
        let start = wrap_pi(start);
        let delta = angle_diff(target, start);
        let heading_dur = (path_duration_s + smooth_s).max(self.yaw_turn_time_s(delta));
        self.plan = Plan {
            t0_s: t_s,
            has_path,
            path_duration_s,
            smooth_s,
            end_pos_ned_ft: p1,
            end_vel_ned_ft_s: d1 * v_path_end,
            end_course_rad: end_course,
            heading: HeadingPlan {
                mode: task.heading_mode,
                start_rad: start,
                delta_rad: delta,
                duration_s: heading_dur,
                course_fallback_rad: psi0,
            },
        };
        Ok(heading_dur)
    }

    /// Plans a hover at the task's target; returns the check time (duration or turn time).
    pub(super) fn plan_hover(&mut self, task: &Task, x: &State, t_s: f64) -> Result<f64> {
        let psi0 = x[ix::PSI];
        if !psi0.is_finite() {
            return Err(infeasible(task, "actual heading is not finite"));
        }
        if !all_finite(&task.target_pos_ned_ft) {
            return Err(infeasible(task, "target position is not finite"));
        }
        if !(task.duration_s >= 0.0 && task.duration_s.is_finite()) {
            return Err(infeasible(task, "duration is negative or not finite"));
        }
        if let Some(h) = task.target_heading_rad {
            if !h.is_finite() {
                return Err(infeasible(task, "target heading is not finite"));
            }
        }
        let target = match task.heading_mode {
            HeadingMode::Absolute => task.target_heading_rad.unwrap_or(psi0),
            HeadingMode::Coordinated => {
                // Face the direction of the last motion, plus the offset.
                let course = if all_finite(&task.target_dir_ned) {
                    course_of(&task.target_dir_ned, &Vec3::zeros()).map_or(psi0, |(c, _)| c)
                } else {
                    psi0
                };
                course + task.target_heading_rad.unwrap_or(0.0)
            }
        };
        let start = wrap_pi(psi0);
        let delta = angle_diff(target, start);
        let turn = self.yaw_turn_time_s(delta);
        self.plan = Plan {
            t0_s: t_s,
            has_path: false,
            path_duration_s: 0.0,
            smooth_s: 0.0,
            end_pos_ned_ft: task.target_pos_ned_ft,
            end_vel_ned_ft_s: Vec3::zeros(),
            end_course_rad: start,
            heading: HeadingPlan {
                mode: HeadingMode::Absolute,
                start_rad: start,
                delta_rad: delta,
                duration_s: turn,
                course_fallback_rad: start,
            },
        };
        Ok(task.duration_s.max(turn))
    }

    /// Plans a hold of the previous set point's velocity and heading.
    pub(super) fn plan_hold(&mut self, task: &Task, x_prev: &State, t_s: f64) -> Result<f64> {
        if !all_finite(x_prev) {
            return Err(infeasible(task, "previous set point is not finite"));
        }
        if !(task.duration_s >= 0.0 && task.duration_s.is_finite()) {
            return Err(infeasible(task, "duration is negative or not finite"));
        }
        let mut x = *x_prev;
        x[ix::PSI] = wrap_pi(x[ix::PSI]);
        self.plan = Plan::extrapolate_from(&x, t_s);
        Ok(task.duration_s)
    }

    /// Position, velocity, acceleration (NED), heading and heading rate of the set point at
    /// `t_s` (pure function of the generator's state).
    pub(super) fn kinematics(&self, t_s: f64) -> (Vec3, Vec3, Vec3, f64, f64) {
        let plan = &self.plan;
        let tau = t_s - plan.t0_s;
        let (pos, vel, acc, course) =
            if plan.has_path && !(tau >= plan.path_duration_s + plan.smooth_s) {
                let ps = if plan.smooth_s > 0.0 {
                    self.path.sample_smoothed(tau.max(0.0))
                } else {
                    self.path.sample(tau.max(0.0))
                };
                (
                    ps.pos,
                    ps.vel,
                    ps.acc,
                    ps.course.unwrap_or((plan.heading.course_fallback_rad, 0.0)),
                )
            } else {
                let dt = tau - plan.path_duration_s;
                (
                    plan.end_pos_ned_ft + plan.end_vel_ned_ft_s * dt,
                    plan.end_vel_ned_ft_s,
                    Vec3::zeros(),
                    (plan.end_course_rad, 0.0),
                )
            };
        let (h, h_rate) = plan.heading.value_rate(tau);
        let (psi, psi_rate) = match plan.heading.mode {
            HeadingMode::Absolute => (wrap_pi(h), h_rate),
            HeadingMode::Coordinated => (wrap_pi(course.0 + h), course.1 + h_rate),
        };
        (pos, vel, acc, psi, psi_rate)
    }

    /// Trim roll and pitch at the set point's speed plus the tilt its acceleration needs
    /// (SPEC §5, first order in the heading frame), and the rotor speed.
    pub(super) fn attitude_ff(&self, vel: &Vec3, acc: &Vec3, psi: f64) -> (f64, f64, f64) {
        let (roll, pitch, rpm) = self.schedule.at(vel.norm());
        let (sn, cs) = psi.sin_cos();
        let a_fwd = cs * acc.x + sn * acc.y;
        let a_right = -sn * acc.x + cs * acc.y;
        (
            roll + (a_right / G_FT_S2).atan(),
            pitch - (a_fwd / G_FT_S2).atan(),
            rpm,
        )
    }

    /// The set point at `t_s` (pure function of the generator's state).
    pub(super) fn sample(&self, t_s: f64) -> State {
        let (pos, vel, acc, psi, psi_rate) = self.kinematics(t_s);
        if self.config.attitude_feedforward {
            let (roll, pitch, rpm) = self.attitude_ff(&vel, &acc, psi);
            // Rates differentiated along the profile (central difference of the same
            // function: continuous wherever the jerk-limited acceleration is).
            let at = |t: f64| {
                let (_, v, a, p, _) = self.kinematics(t);
                let (r, th, _) = self.attitude_ff(&v, &a, p);
                (r, th)
            };
            let (r_p, th_p) = at(t_s + FF_DIFF_S);
            let (r_m, th_m) = at(t_s - FF_DIFF_S);
            let mut x = State::zeros();
            x[ix::X] = pos.x;
            x[ix::Y] = pos.y;
            x[ix::Z] = pos.z;
            x[ix::PHI] = roll;
            x[ix::THETA] = pitch;
            x[ix::PSI] = psi;
            x[ix::VX] = vel.x;
            x[ix::VY] = vel.y;
            x[ix::VZ] = vel.z;
            x[ix::PHI_DOT] = (r_p - r_m) / (2.0 * FF_DIFF_S);
            x[ix::THETA_DOT] = (th_p - th_m) / (2.0 * FF_DIFF_S);
            x[ix::PSI_DOT] = psi_rate;
            x[ix::RPM] = rpm;
            return x;
        }
        let speed = vel.norm();
        // Trim attitude and rotor speed at the commanded speed; their rates are set to zero
        // (the schedule's slope times the acceleration is small and would put the
        // profile's acceleration steps into the attitude-rate set points as jerks).
        let (roll, pitch, rpm) = self.schedule.at(speed);
        let mut x = State::zeros();
        x[ix::X] = pos.x;
        x[ix::Y] = pos.y;
        x[ix::Z] = pos.z;
        x[ix::PHI] = roll;
        x[ix::THETA] = pitch;
        x[ix::PSI] = psi;
        x[ix::VX] = vel.x;
        x[ix::VY] = vel.y;
        x[ix::VZ] = vel.z;
        x[ix::PHI_DOT] = 0.0;
        x[ix::THETA_DOT] = 0.0;
        x[ix::PSI_DOT] = psi_rate;
        x[ix::RPM] = rpm;
        x
    }

    /// Which tolerance `x_actual` misses against the set point `x_d` (position first,
    /// then speed, then heading), or `None` when all are met (NaN misses).
    pub(super) fn tolerance_miss(&self, x_actual: &State, x_d: &State) -> Option<FailureReason> {
        let c = &self.config;
        let dp = Vec3::new(
            x_actual[ix::X] - x_d[ix::X],
            x_actual[ix::Y] - x_d[ix::Y],
            x_actual[ix::Z] - x_d[ix::Z],
        );
        if !(dp.norm() <= c.pos_tol_ft) {
            return Some(FailureReason::PositionTolerance);
        }
        let va = Vec3::new(x_actual[ix::VX], x_actual[ix::VY], x_actual[ix::VZ]).norm();
        let vd = Vec3::new(x_d[ix::VX], x_d[ix::VY], x_d[ix::VZ]).norm();
        if !((va - vd).abs() <= c.speed_tol_ft_s) {
            return Some(FailureReason::SpeedTolerance);
        }
        if !(angle_diff(x_actual[ix::PSI], x_d[ix::PSI]).abs() <= c.heading_tol_deg * RAD_PER_DEG) {
            return Some(FailureReason::HeadingTolerance);
        }
        None
    }

    /// One control step: writes `x_d(t_s)` and, when the running task ends, its status.
    ///
    /// Once the path (goto) or duration (hover, hold) and the heading turn are over, the
    /// actual state is compared with the set point (for a goto that is the target, moving
    /// on at the target velocity after arrival): success as soon as position, speed and
    /// heading are within tolerance; failure naming the first missed tolerance (position,
    /// speed, heading) if that has not happened `settle_timeout_s` later. Set points go on
    /// unchanged after the status (idle extrapolation). Before any `reset`, the first call
    /// resets to `x_actual`. Allocates nothing and never panics.
    pub fn step(&mut self, t_s: f64, x_actual: &State, x_d: &mut State) -> Option<TaskStatus> {
        if !self.has_setpoint {
            // A non-finite state leaves the origin hover in place.
            let _ = self.reset(x_actual, t_s);
        }
        *x_d = self.sample(t_s);
        self.step_status(t_s, x_actual, x_d)
    }

    /// [`TrajectoryGenerator::step`] for a caller that already holds this step's set point
    /// `x_d` = `x_d(t_s)` (a preview taken under the same plan, bit for bit): the same
    /// status, without sampling the set point again. Only valid once the generator has a
    /// set point (a reset or a task); before that it returns `None`
    /// and the caller must use `step`.
    pub(crate) fn step_with_setpoint(
        &mut self,
        t_s: f64,
        x_actual: &State,
        x_d: &State,
    ) -> Option<Option<TaskStatus>> {
        if !self.has_setpoint {
            return None;
        }
        Some(self.step_status(t_s, x_actual, x_d))
    }

    /// The task bookkeeping of a step whose set point `x_d(t_s)` is known.
    fn step_status(&mut self, t_s: f64, x_actual: &State, x_d: &State) -> Option<TaskStatus> {
        if let Some(status) = self.pending.take() {
            return Some(status);
        }
        let task = self.active?;
        let tau = t_s - self.plan.t0_s;
        if !(tau >= task.check_from_s) {
            return None;
        }
        match self.tolerance_miss(x_actual, x_d) {
            None => {
                self.active = None;
                Some(TaskStatus::Success { task_id: task.id })
            }
            Some(reason) if tau >= task.check_from_s + self.config.settle_timeout_s => {
                self.active = None;
                Some(TaskStatus::Failure {
                    task_id: task.id,
                    reason,
                })
            }
            Some(_) => None,
        }
    }

    /// Writes `x_d(t_s + k·dt_s)` into `out[k]` for every k, without changing the generator
    /// (the adaptation mechanism's reference preview). Equal, bit for bit, to the set
    /// points `step` will produce at those times. Allocates nothing and never panics.
    pub fn preview(&self, t_s: f64, dt_s: f64, out: &mut [State]) {
        for (k, x) in out.iter_mut().enumerate() {
            *x = self.sample(t_s + k as f64 * dt_s);
        }
    }

    /// Acceleration of the set point at `t_s`, NED ft/s² (zero outside a path).
    pub fn acceleration(&self, t_s: f64) -> Vec3 {
        self.kinematics(t_s).2
    }

    /// Id of the task being executed, if any.
    pub fn current_task_id(&self) -> Option<u32> {
        self.active.map(|a| a.id)
    }

    /// Time at which the running task's path (goto) or duration (hover, hold) and heading
    /// turn are over and its completion check begins, s; `None` when idle.
    pub fn path_end_time_s(&self) -> Option<f64> {
        self.active.map(|a| self.plan.t0_s + a.check_from_s)
    }
}

#[cfg(test)]
#[path = "generator_tests.rs"]
mod tests;

#[path = "generator_state.rs"]
mod state;
pub use state::*;
