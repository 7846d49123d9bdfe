//! The flight monitor: what a flight must do identically whether it runs lock-step in one
//! process or one process per component (SPEC §1, §8) — the log row and its one schema,
//! saturation accumulated over the plant steps of a control period, the geofence, the
//! controller swap at a task boundary, and the stale set-point fallback.
//!
//! The in-process [`Simulation`] and the distributed component host both own a
//! [`FlightMonitor`] and call it with the signals of one control step; the Python side of
//! a distributed flight only moves bytes between processes and reads
//! [`LOG_COLUMNS`] by name (exported as `amtc._core.LOG_COLUMNS`).

use super::*;

/// Columns of one log row: `t_s`, `x` (13), `x_d` (13), `u` (5, applied), `mode` code,
/// `alpha`, `task_id`, saturation flags (5), `apm_error` (the adaptation's running APM
/// prediction error, NaN outside an adapted transition or without adaptation), then the
/// controller's commanded `u` (5, before the actuators' rate and position limits).
pub const LOG_WIDTH: usize = 1 + NX + NX + NU + 3 + NU + 1 + NU;

/// Offsets of the column groups of a log row.
pub mod col {
    use crate::state::{NU, NX};
    /// Flight time, s.
    pub const T: usize = 0;
    /// First of the 13 state columns.
    pub const X: usize = 1;
    /// First of the 13 set-point columns.
    pub const XD: usize = X + NX;
    /// First of the 5 applied-actuator columns.
    pub const U: usize = XD + NX;
    /// Mode code (an index into the flight's mode labels).
    pub const MODE: usize = U + NU;
    /// Blending gain α (NaN outside a transition).
    pub const ALPHA: usize = MODE + 1;
    /// Task id of the mid level.
    pub const TASK: usize = ALPHA + 1;
    /// First of the 5 saturation flags.
    pub const SAT: usize = TASK + 1;
    /// The adaptation's APM prediction error.
    pub const APM_ERROR: usize = SAT + NU;
    /// First of the 5 commanded-actuator columns (the controller's `u`).
    pub const U_CMD: usize = APM_ERROR + 1;
}

const fn log_columns() -> [&'static str; LOG_WIDTH] {
    const XD: [&str; NX] = [
        "xd_x_ft",
        "xd_y_ft",
        "xd_z_ft",
        "xd_phi_rad",
        "xd_theta_rad",
        "xd_psi_rad",
        "xd_vx_ft_s",
        "xd_vy_ft_s",
        "xd_vz_ft_s",
        "xd_phi_dot_rad_s",
        "xd_theta_dot_rad_s",
        "xd_psi_dot_rad_s",
        "xd_rotor_rpm",
    ];
    const U: [&str; NU] = [
        "u_throttle",
        "u_collective_rad",
        "u_lon_cyclic_rad",
        "u_lat_cyclic_rad",
        "u_pedal_rad",
    ];
    const SAT: [&str; NU] = ["sat_0", "sat_1", "sat_2", "sat_3", "sat_4"];
    const U_CMD: [&str; NU] = [
        "ucmd_throttle",
        "ucmd_collective_rad",
        "ucmd_lon_cyclic_rad",
        "ucmd_lat_cyclic_rad",
        "ucmd_pedal_rad",
    ];
    let mut out = [""; LOG_WIDTH];
    out[col::T] = "t_s";
    let mut i = 0;
    while i < NX {
        out[col::X + i] = STATE_NAMES[i];
        out[col::XD + i] = XD[i];
        i += 1;
    }
    let mut j = 0;
    while j < NU {
        out[col::U + j] = U[j];
        out[col::SAT + j] = SAT[j];
        out[col::U_CMD + j] = U_CMD[j];
        j += 1;
    }
    out[col::MODE] = "mode";
    out[col::ALPHA] = "alpha";
    out[col::TASK] = "task_id";
    out[col::APM_ERROR] = "apm_error";
    out
}

/// Names of the log columns, in order (the CSV header; `amtc._core.LOG_COLUMNS`).
pub const LOG_COLUMNS: [&str; LOG_WIDTH] = log_columns();

/// One control step's signals, as the monitor reads them.
pub struct StepSignals<'a> {
    /// Flight time of the step, s.
    pub t_s: f64,
    /// The vehicle's state at the start of the step (13).
    pub x: &'a [f64],
    /// The set point of the step (the mid level's `setpoint` port; its first 13 values).
    pub x_d: &'a [f64],
    /// The actuator positions the plant applied (5).
    pub applied_u: &'a [f64],
    /// The controller's `mode` port: `[code, α]`.
    pub mode: &'a [f64],
    /// The mid level's task id.
    pub task_id: f64,
    /// The adaptation's APM prediction error (NaN without one).
    pub apm_error: f64,
    /// The controller's commanded actuators (5; the `u` port).
    pub commanded_u: &'a [f64],
}

/// What the monitor asks of the flight after a control step.
#[derive(Debug, Default, PartialEq)]
pub struct StepActions {
    /// The vehicle has just left the geofence (the first time): the reason.
    pub geofence_breach: Option<String>,
    /// Swap the controller box to this implementation now (a task boundary was reached
    /// with a swap pending).
    pub swap_controller: Option<String>,
    /// Swap requests that came due this step (for the event log).
    pub swaps_requested: Vec<String>,
}

/// The mutable state of a [`FlightMonitor`] (see [`FlightMonitor::snapshot`]).
#[derive(Debug, Clone, PartialEq)]
pub struct MonitorState {
    pub(crate) sat_accum: [bool; NU],
    pub(crate) geofence_violated: bool,
    pub(crate) next_swap: usize,
    pub(crate) pending_swap: Option<String>,
    pub(crate) last_task_id: f64,
    /// Altitude of the last logged set point (a set point at the ground is a landing).
    pub(crate) last_setpoint_alt_ft: f64,
    /// The crash or landing that ended the flight.
    pub(crate) ended: Option<CrashOrLanding>,
}

/// The flight monitor (module docs).
#[derive(Debug, Clone)]
pub struct FlightMonitor {
    geofence: Geofence,
    fence_center: Vec3,
    /// Controller swaps requested by time, sorted.
    swaps: Vec<ControllerEvent>,
    safety: SafetyConfig,
    state: MonitorState,
}

impl FlightMonitor {
    /// The monitor of a validated flight.
    ///
    /// # Errors
    /// [`AmtcError::Config`] for a controller swap at a bad time or to an unknown controller.
    pub fn new(parts: &FlightParts) -> Result<FlightMonitor> {
        let mut swaps = parts.cfg.controller_events.clone();
        for (i, e) in swaps.iter().enumerate() {
            if !(e.at_s >= 0.0 && e.at_s.is_finite()) {
                return Err(AmtcError::config(
                    "scenario",
                    format!("controller_events[{i}].at_s"),
                    e.at_s,
                    "must be ≥ 0",
                ));
            }
            parts.controller_impl(&e.controller).map_err(|_| {
                AmtcError::config(
                    "scenario",
                    format!("controller_events[{i}].controller"),
                    &e.controller,
                    format!("unknown controller; one of {}", CONTROLLERS.join(", ")),
                )
            })?;
        }
        swaps.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));
        parts.cfg.safety.validate()?;
        Ok(FlightMonitor {
            geofence: parts.mission.geofence,
            fence_center: parts.start_pos,
            swaps,
            safety: parts.cfg.safety,
            state: MonitorState {
                last_setpoint_alt_ft: f64::NAN,
                ended: None,
                sat_accum: [false; NU],
                geofence_violated: false,
                next_swap: 0,
                pending_swap: None,
                last_task_id: f64::NAN,
            },
        })
    }

    /// After every plant step: accumulate the plant's saturation flags (the first 5
    /// values of the vehicle's `status` port) until the next log row.
    pub fn on_plant_step(&mut self, vehicle_status: &[f64]) {
        for (acc, s) in self.state.sat_accum.iter_mut().zip(vehicle_status) {
            *acc |= *s > 0.5;
        }
    }

    /// The log row of a control step, into `row`; the saturation flags are those of the
    /// plant steps since the previous row.
    pub fn log_row(&mut self, s: &StepSignals<'_>, row: &mut [f64; LOG_WIDTH]) {
        row[col::T] = s.t_s;
        row[col::X..col::X + NX].copy_from_slice(&s.x[..NX]);
        row[col::XD..col::XD + NX].copy_from_slice(&s.x_d[..NX]);
        row[col::U..col::U + NU].copy_from_slice(&s.applied_u[..NU]);
        row[col::MODE] = s.mode[0];
        row[col::ALPHA] = s.mode[1];
        row[col::TASK] = s.task_id;
        for (i, sat) in self.state.sat_accum.iter().enumerate() {
            row[col::SAT + i] = if *sat { 1.0 } else { 0.0 };
        }
        row[col::APM_ERROR] = s.apm_error;
        row[col::U_CMD..col::U_CMD + NU].copy_from_slice(&s.commanded_u[..NU]);
        self.state.sat_accum = [false; NU];
        self.state.last_setpoint_alt_ft = -s.x_d[ix::Z];
    }

    /// After every plant step: crash detection on the true state `x` ([`SafetyConfig::crash`];
    /// the flight is landing when the last set point is at the ground). The first crash
    /// or landing is returned once; the flight is to end then.
    pub fn check_crash(&mut self, x: &[f64]) -> Option<CrashOrLanding> {
        if self.state.ended.is_some() {
            return None;
        }
        let landing = self.state.last_setpoint_alt_ft <= 0.5;
        let end = self.safety.crash(x, landing)?;
        self.state.ended = Some(end.clone());
        Some(end)
    }

    /// The crash or landing that ended the flight, if any.
    pub fn ended(&self) -> Option<&CrashOrLanding> {
        self.state.ended.as_ref()
    }

    /// After a control step's log row: the geofence and the controller-swap schedule.
    /// A swap request that has come due becomes pending; a pending swap is due when the
    /// mid level starts a new task (its task id changes).
    pub fn after_step(&mut self, s: &StepSignals<'_>) -> StepActions {
        let mut act = StepActions::default();
        if !self.swaps.is_empty() {
            let st = &mut self.state;
            while st.next_swap < self.swaps.len() && self.swaps[st.next_swap].at_s <= s.t_s + 1e-9 {
                let name = self.swaps[st.next_swap].controller.clone();
                st.next_swap += 1;
                act.swaps_requested.push(name.clone());
                st.pending_swap = Some(name);
            }
            act.swap_controller = self.task_boundary_swap(s.task_id);
        }
        act.geofence_breach = self.check_geofence(s.x);
        act
    }

    /// Request a controller swap from outside the schedule (a bus command): it waits for
    /// the next task boundary, as a scheduled one does.
    pub fn request_swap(&mut self, controller: &str) {
        self.state.pending_swap = Some(controller.to_string());
    }

    /// The swap to carry out now, if `task_id` starts a new task and one is pending.
    pub fn task_boundary_swap(&mut self, task_id: f64) -> Option<String> {
        let st = &mut self.state;
        let boundary = task_id != st.last_task_id && !st.last_task_id.is_nan();
        st.last_task_id = task_id;
        if boundary {
            st.pending_swap.take()
        } else {
            None
        }
    }

    /// The geofence breach of state `x`, the first time only.
    pub fn check_geofence(&mut self, x: &[f64]) -> Option<String> {
        if self.state.geofence_violated || x.len() <= ix::Z {
            return None;
        }
        let p = Vec3::new(x[ix::X], x[ix::Y], x[ix::Z]);
        let why = self.geofence.violation(&self.fence_center, &p)?;
        self.state.geofence_violated = true;
        Some(format!("geofence: {why}"))
    }

    /// The vehicle left the geofence at some point.
    pub fn geofence_violated(&self) -> bool {
        self.state.geofence_violated
    }

    /// The saturation flags accumulated since the last log row.
    pub fn saturated(&self) -> [bool; NU] {
        self.state.sat_accum
    }

    /// The monitor's mutable state.
    pub fn snapshot(&self) -> MonitorState {
        self.state.clone()
    }

    /// Put the monitor back to a state from [`Self::snapshot`].
    pub fn restore(&mut self, state: &MonitorState) {
        self.state = state.clone();
    }
}

/// The set point a controller holds when its set point has gone stale: a hover at the
/// present position and heading (the hover mode's trim state otherwise), so a lost mid
/// level never leaves the vehicle chasing an old path.
pub fn stale_setpoint_hover_hold(hover_trim: &State, x: &[f64]) -> State {
    let mut xd = *hover_trim;
    xd[ix::X] = x[ix::X];
    xd[ix::Y] = x[ix::Y];
    xd[ix::Z] = x[ix::Z];
    xd[ix::PSI] = x[ix::PSI];
    xd
}
