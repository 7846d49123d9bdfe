//! Software-in-the-loop flight: the boxes of SPEC §1 as runtime components, the graph
//! that connects them, and the simulation that flies a scenario and records its log.
//!
//! Components (SPEC §1, §8), in firing order within a base-clock tick:
//! `high_level` (mission planner, [`HighLevel`]) → `mid_level` (trajectory generator,
//! [`MidLevel`]) → `controller` ([`ControllerBox`]) → `vehicle` ([`VehicleLink`], the
//! simulated plant). Edges toward a later component carry this tick's value; the others
//! (state → everything, task status → planner) are feedback edges and carry the value of
//! the previous tick, so at a control tick `t` the controller sees `x(t)` and the plant
//! then integrates `[t, t + h]` with `u(t)`.
//!
//! The planner ↔ mid-level protocol of SPEC §4 crosses ports as fixed-size messages
//! ([`TaskMsg`], [`StatusMsg`]) carrying a sequence number, so the same components run
//! unchanged when a middleware carries the ports.

use std::any::Any;

use nalgebra::SMatrix;
use serde::Deserialize;

use crate::adaptation::{ActivePlantModel, AdaptConfig, AdaptStatus, ControlAdaptation};
use crate::control::{HoverLqr, LocalController, ModeMembership, SwitchedController};
use crate::mtc::{ActiveControlModel, GainScheduledController, ModeTransitionController};
use crate::error::{AmtcError, Result};
use crate::mission::{FailurePolicy, Geofence, Mission, MissionPlanner, PlannerEvent, ReplanHow, Section};
use crate::plant::{Helicopter, PlantConfig, SimulatedVehicle};
use crate::runtime::{
    restore_clone, snapshot_clone, Component, ComponentStatus, Connection, EventKind, Graph, GraphBuilder,
    GraphConfig, GraphSnapshot, InitContext, Inputs, OutputId, Outputs, PortSpec, StepContext,
};
use crate::state::{all_finite, ix, Input, State, Vec3, NU, NX};
use crate::task::{FailureReason, HeadingMode, Task, TaskKind, TaskStatus};
use crate::trajectory::{TrajectoryConfig, TrajectoryGenerator, TrimSchedule};
use crate::vehicle::VehicleParams;
use crate::wind::{Dryden, WindModel};

// ---------------------------------------------------------------------------------------
// Messages between the planner and the trajectory generator
// ---------------------------------------------------------------------------------------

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
        out[11] = if task.target_heading_rad.is_some() { 1.0 } else { 0.0 };
        out[12] = task.target_heading_rad.unwrap_or(0.0);
        out[13] = match task.heading_mode {
            HeadingMode::Absolute => 0.0,
            HeadingMode::Coordinated => 1.0,
        };
        out[14] = task.target_speed_ft_s;
        out[15] = task.cruise_speed_ft_s;
        out[16] = task.max_speed_ft_s;
        out[17] = task.max_accel_ft_s2;
        out[18] = if task.max_climb_ft_s.is_some() { 1.0 } else { 0.0 };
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
            heading_mode: if m[13] > 0.5 { HeadingMode::Coordinated } else { HeadingMode::Absolute },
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

    fn reason_code(r: FailureReason) -> f64 {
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

// ---------------------------------------------------------------------------------------
// HighLevel: the mission planner as a component
// ---------------------------------------------------------------------------------------

/// A re-plan scheduled at a time (a scenario event) or injected by a command.
#[derive(Debug, Clone)]
pub struct ScheduledReplan {
    /// Simulated time at which it applies, s.
    pub at_s: f64,
    /// How it changes the queue.
    pub how: ReplanHow,
    /// The new sections (empty for `clear`).
    pub sections: Vec<Section>,
}

/// The mission planner box (SPEC §4). Inputs: `state` (13), `task_status` (4). Output:
/// `task` ([`TaskMsg`]).
#[derive(Clone)]
pub struct HighLevel {
    planner: MissionPlanner,
    replans: Vec<ScheduledReplan>,
    next_replan: usize,
    period_ticks: u32,
    task_seq: u64,
    last_status_seq: u64,
    abort_pending: bool,
}

static HL_IN: [PortSpec; 2] = [PortSpec::new("state", NX), PortSpec::new("task_status", StatusMsg::SIZE)];
static HL_OUT: [PortSpec; 1] = [PortSpec::new("task", TaskMsg::SIZE)];

impl HighLevel {
    /// A planner box firing every `period_ticks`, with re-plans sorted by time.
    pub fn new(planner: MissionPlanner, mut replans: Vec<ScheduledReplan>, period_ticks: u32) -> Self {
        replans.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));
        HighLevel { planner, replans, next_replan: 0, period_ticks, task_seq: 0, last_status_seq: 0, abort_pending: false }
    }

    /// The planner inside.
    pub fn planner(&self) -> &MissionPlanner {
        &self.planner
    }

    /// Queue a re-plan (a command from outside the graph, e.g. over the bus); it applies
    /// at the first firing at or after `r.at_s`, in time order with the scheduled ones.
    pub fn schedule_replan(&mut self, r: ScheduledReplan) {
        let pos = self.replans[self.next_replan..]
            .iter()
            .position(|q| q.at_s > r.at_s)
            .map(|p| p + self.next_replan)
            .unwrap_or(self.replans.len());
        self.replans.insert(pos, r);
    }

    fn forward_events(&mut self, ctx: &mut StepContext<'_>) {
        for ev in self.planner.drain_events() {
            ctx.emit(EventKind::Task, planner_event_text(&ev));
        }
    }
}

/// One line for a planner event: `kind task=<id> <detail>`.
fn planner_event_text(ev: &PlannerEvent) -> String {
    let id = ev.task_id.map(|i| i.to_string()).unwrap_or_else(|| "-".into());
    format!("{:?} task={} {}", ev.kind, id, ev.detail)
}

impl Component for HighLevel {
    fn kind(&self) -> &'static str {
        "HighLevel"
    }
    fn inputs(&self) -> &[PortSpec] {
        &HL_IN
    }
    fn outputs(&self) -> &[PortSpec] {
        &HL_OUT
    }
    fn period_ticks(&self) -> u32 {
        self.period_ticks
    }

    fn step(&mut self, ctx: &mut StepContext<'_>, inputs: &Inputs<'_>, outputs: &mut Outputs<'_>) -> ComponentStatus {
        let Some(x) = inputs.vector::<NX>(0) else { return ComponentStatus::Fault(1) };
        let t = ctx.time_s;
        // Scheduled re-plans whose time has come (SPEC §4 run-time changes).
        while self.next_replan < self.replans.len() && self.replans[self.next_replan].at_s <= t + 1e-9 {
            let r = &self.replans[self.next_replan];
            match self.planner.replan(r.how, &r.sections, &x, t) {
                Ok(effect) => {
                    if effect.abort_current {
                        self.abort_pending = true;
                    }
                }
                Err(e) => ctx.emit(EventKind::Warning, format!("replan rejected, queue unchanged: {e}")),
            }
            self.next_replan += 1;
        }
        if let Some((seq, status)) = StatusMsg::decode(inputs.get(1)) {
            if seq != self.last_status_seq {
                self.last_status_seq = seq;
                self.planner.on_status(status, &x, t);
            }
        }
        if let Some(task) = self.planner.next_task(t) {
            self.task_seq += 1;
            TaskMsg::encode(&task, self.task_seq, self.abort_pending, outputs.get_mut(0));
            self.abort_pending = false;
        } else if self.abort_pending {
            // "replace now" with nothing to fly: tell the mid level to drop the task.
            let out = outputs.get_mut(0);
            self.task_seq += 1;
            out[0] = self.task_seq as f64;
            out[3] = 3.0;
            out[20] = 1.0;
            self.abort_pending = false;
        }
        self.forward_events(ctx);
        ComponentStatus::Ok
    }

    fn snapshot(&self) -> Box<dyn Any + Send> {
        snapshot_clone(self)
    }
    fn restore(&mut self, s: &dyn Any) -> Result<()> {
        restore_clone(self, s)
    }
}

// ---------------------------------------------------------------------------------------
// MidLevel: the trajectory generator as a component
// ---------------------------------------------------------------------------------------

/// The trajectory generator box (SPEC §5). Inputs: `state` (13), `task` ([`TaskMsg`]).
/// Outputs: `setpoint` (13), `task_status` ([`StatusMsg`]), `task_id` (1, −1 when idle),
/// `preview` (`(N+1)·13`: the set points `x_d(k), x_d(k+1), …, x_d(k+N)` one control
/// period apart, flattened row by row — the adaptation mechanism's horizon, SPEC §5, §7).
#[derive(Clone)]
pub struct MidLevel {
    generator: TrajectoryGenerator,
    x0: State,
    period_ticks: u32,
    outputs: Vec<PortSpec>,
    preview: Vec<State>,
    /// Whether anything reads the preview (the adaptation mechanism): computing it costs
    /// N + 1 set-point evaluations per step, so it is skipped when nothing does.
    publish_preview: bool,
    last_task_seq: u64,
    status_seq: u64,
    /// The last task ended in success (so the next one may chain from the set point).
    last_succeeded: bool,
}

static ML_IN: [PortSpec; 2] = [PortSpec::new("state", NX), PortSpec::new("task", TaskMsg::SIZE)];
/// Default preview horizon N of the mid level and the adaptation mechanism (SPEC §7).
pub const DEFAULT_HORIZON: usize = 20;

impl MidLevel {
    /// A trajectory generator box hovering at `x0` until its first task, with a preview
    /// port of `horizon` steps (N; the port holds N + 1 set points), filled each step when
    /// `publish_preview` (a flight with an adaptation mechanism) and left at zeros otherwise.
    pub fn new(
        generator: TrajectoryGenerator,
        x0: State,
        period_ticks: u32,
        horizon: usize,
        publish_preview: bool,
    ) -> Self {
        let outputs = vec![
            PortSpec::new("setpoint", NX),
            PortSpec::new("task_status", StatusMsg::SIZE),
            PortSpec::new("task_id", 1),
            PortSpec::new("preview", (horizon + 1) * NX),
        ];
        MidLevel {
            generator,
            x0,
            period_ticks,
            outputs,
            preview: vec![State::zeros(); horizon + 1],
            publish_preview,
            last_task_seq: 0,
            status_seq: 0,
            last_succeeded: true,
        }
    }

    fn publish_preview(&mut self, t_s: f64, dt_s: f64, outputs: &mut Outputs<'_>) {
        if !self.publish_preview {
            return;
        }
        self.generator.preview(t_s, dt_s, &mut self.preview);
        let out = outputs.get_mut(3);
        for (chunk, x) in out.chunks_exact_mut(NX).zip(&self.preview) {
            chunk.copy_from_slice(x.as_slice());
        }
    }

    /// Where a new task's path starts. SPEC §5 builds it from the actual state; after a
    /// task that succeeded, with the vehicle within the position tolerance of its set
    /// point, it starts from the set point instead (position, velocity, heading): the
    /// reference stays continuous across task boundaries, so the controller sees no step
    /// (bumpless task chaining) and the tracking error left at the boundary is removed by
    /// feedback, not by a jump. After a failure, a "replace now" or a larger error the
    /// path starts from the actual state, as SPEC §5 says.
    fn path_start(&self, x: &State, abort: bool, t_s: f64) -> State {
        let tol = self.generator.config().pos_tol_ft;
        // The set point the generator would give now (idle extrapolation since the last
        // task ended), not the one of the previous step: a stale one would stall the
        // reference for a step.
        let mut now = [State::zeros()];
        self.generator.preview(t_s, 0.0, &mut now);
        let xd_now = now[0];
        let dp = ((x[ix::X] - xd_now[ix::X]).powi(2)
            + (x[ix::Y] - xd_now[ix::Y]).powi(2)
            + (x[ix::Z] - xd_now[ix::Z]).powi(2))
        .sqrt();
        if !abort && self.last_succeeded && dp <= tol && all_finite(&xd_now) {
            let mut s = *x;
            for i in [ix::X, ix::Y, ix::Z, ix::PSI, ix::VX, ix::VY, ix::VZ, ix::PSI_DOT] {
                s[i] = xd_now[i];
            }
            s
        } else {
            *x
        }
    }

    /// The generator inside.
    pub fn generator(&self) -> &TrajectoryGenerator {
        &self.generator
    }
}

impl Component for MidLevel {
    fn kind(&self) -> &'static str {
        "MidLevel"
    }
    fn inputs(&self) -> &[PortSpec] {
        &ML_IN
    }
    fn outputs(&self) -> &[PortSpec] {
        &self.outputs
    }
    fn period_ticks(&self) -> u32 {
        self.period_ticks
    }

    fn init(&mut self, ctx: &InitContext<'_>, outputs: &mut Outputs<'_>) -> Result<()> {
        self.generator.reset(&self.x0, 0.0)?;
        let mut xd = State::zeros();
        self.generator.step(0.0, &self.x0, &mut xd);
        let _ = outputs.set_vector(0, &xd);
        let _ = outputs.set_scalar(2, -1.0);
        self.publish_preview(0.0, ctx.period_s, outputs);
        Ok(())
    }

    fn step(&mut self, ctx: &mut StepContext<'_>, inputs: &Inputs<'_>, outputs: &mut Outputs<'_>) -> ComponentStatus {
        let Some(x) = inputs.vector::<NX>(0) else { return ComponentStatus::Fault(1) };
        let t = ctx.time_s;
        let msg = inputs.get(1);
        if msg.len() >= TaskMsg::SIZE && msg[0] >= 1.0 && msg[0].is_finite() && msg[0] as u64 != self.last_task_seq {
            self.last_task_seq = msg[0] as u64;
            if msg[3] == 3.0 {
                // "Replace now" with nothing to fly: drop the task, hover where the vehicle is.
                let _ = self.generator.reset(&x, t);
            } else {
                match TaskMsg::decode(msg) {
                    Some((_, task, abort)) => {
                        let start = self.path_start(&x, abort, t);
                        if let Err(e) = self.generator.start_task(&task, &start, t) {
                            ctx.emit(EventKind::Warning, format!("task {} cannot be flown: {e}", task.id));
                        }
                    }
                    None => ctx.emit(EventKind::Warning, "malformed task message dropped"),
                }
            }
        }
        let mut xd = State::zeros();
        if let Some(status) = self.generator.step(t, &x, &mut xd) {
            self.last_succeeded = matches!(status, TaskStatus::Success { .. });
            self.status_seq += 1;
            StatusMsg::encode(&status, self.status_seq, outputs.get_mut(1));
        }
        let _ = outputs.set_vector(0, &xd);
        let id = self.generator.current_task_id().map(|i| i as f64).unwrap_or(-1.0);
        let _ = outputs.set_scalar(2, id);
        self.publish_preview(t, ctx.period_s, outputs);
        if all_finite(&xd) {
            ComponentStatus::Ok
        } else {
            ComponentStatus::Fault(2)
        }
    }

    fn snapshot(&self) -> Box<dyn Any + Send> {
        snapshot_clone(self)
    }
    fn restore(&mut self, s: &dyn Any) -> Result<()> {
        restore_clone(self, s)
    }
}

// ---------------------------------------------------------------------------------------
// The controller box
// ---------------------------------------------------------------------------------------

/// Which implementation fills the controller box (plug-and-play, chosen by name).
#[derive(Clone)]
pub enum ControllerImpl {
    /// One LQR designed at hover (`hover-lqr`).
    HoverLqr(HoverLqr),
    /// The local LQR of the highest-membership mode, switched hard (`switched`).
    Switched(SwitchedController),
    /// The mode transition controller: local LQRs in the modes, blended by the active
    /// control models in the transitions (`amtc`).
    Amtc(Box<ModeTransitionController>),
    /// K, u_trim and x_trim interpolated in forward speed between the local designs
    /// (`gain-scheduled`, the classical peer).
    GainScheduled(GainScheduledController),
}

/// The controller box (SPEC §6). Inputs: `state` (13), `setpoint` (13), optional
/// `acm_update` ([`AcmUpdateMsg`], default zeros = "no update": a graph without the
/// adaptation mechanism still builds). Outputs: `u` (5), `mode` (`[code, alpha]`).
/// An `amtc` box applies each new ACM update to its ACM (other implementations ignore it).
#[derive(Clone)]
pub struct ControllerBox {
    imp: ControllerImpl,
    u0: Input,
    period_ticks: u32,
    last_code: f64,
    labels: Vec<String>,
    last_acm_seq: u64,
}

static ACM_UPDATE_ZERO: [f64; AcmUpdateMsg::SIZE] = [0.0; AcmUpdateMsg::SIZE];
static CT_IN: [PortSpec; 3] =
    [PortSpec::new("state", NX), PortSpec::new("setpoint", NX), PortSpec::optional("acm_update", &ACM_UPDATE_ZERO)];
static CT_OUT: [PortSpec; 2] = [PortSpec::new("u", NU), PortSpec::new("mode", MODE_MSG_SIZE)];

impl ControllerBox {
    /// A controller box; `u0` is the output before the first firing; `labels` name the
    /// mode codes (for events).
    pub fn new(imp: ControllerImpl, u0: Input, period_ticks: u32, labels: Vec<String>) -> Self {
        ControllerBox { imp, u0, period_ticks, last_code: -1.0, labels, last_acm_seq: 0 }
    }

    /// The implementation inside.
    pub fn implementation(&self) -> &ControllerImpl {
        &self.imp
    }

    /// Apply a new ACM update message to the `amtc` implementation's ACM.
    fn apply_acm_update(&mut self, ctx: &mut StepContext<'_>, msg: &[f64]) {
        let Some((seq, pair, theta)) = AcmUpdateMsg::decode(msg) else { return };
        if seq == self.last_acm_seq {
            return;
        }
        self.last_acm_seq = seq;
        let ControllerImpl::Amtc(c) = &mut self.imp else { return };
        let n = c.n_modes();
        let Some((i, j)) = pair_of_index(n, pair) else {
            ctx.emit(EventKind::Warning, "ACM update for an unknown transition dropped");
            return;
        };
        match c.acm_mut(i, j) {
            Some(acm) => {
                if let Err(e) = acm.set_consequents(theta) {
                    ctx.emit(EventKind::Warning, format!("ACM update refused: {e}"));
                }
            }
            None => ctx.emit(EventKind::Warning, "ACM update for a transition without ACM dropped"),
        }
    }
}

/// The transition `(i, j)`, `i < j`, of pair index `p` among `n` modes (inverse of
/// [`crate::mtc::pair_index`]).
pub fn pair_of_index(n: usize, p: usize) -> Option<(usize, usize)> {
    let mut k = 0;
    for i in 0..n {
        for j in (i + 1)..n {
            if k == p {
                return Some((i, j));
            }
            k += 1;
        }
    }
    None
}

/// An ACM update on the adaptation's `acm_update` port (SPEC §1, "ACM updates"):
/// `[seq, pair, n, θ_1 … θ_n, 0 …]` — `seq` ≥ 1 increasing (0: none yet), `pair` the
/// transition's pair index ([`crate::mtc::pair_index`], = mode code − number of modes),
/// `n` the number of consequent parameters, θ the ACM's consequents column-major
/// ([`ActiveControlModel::consequents`]); fixed size [`AcmUpdateMsg::SIZE`].
pub struct AcmUpdateMsg;

impl AcmUpdateMsg {
    /// Size of the message, f64 elements (room for 253 consequents).
    pub const SIZE: usize = 256;
    /// Largest number of consequents a message carries.
    pub const MAX_CONSEQUENTS: usize = Self::SIZE - 3;

    /// Encode; false (nothing written) when θ does not fit.
    pub fn encode(seq: u64, pair: usize, theta: &[f64], out: &mut [f64]) -> bool {
        if out.len() < Self::SIZE || theta.len() > Self::MAX_CONSEQUENTS {
            return false;
        }
        out[0] = seq as f64;
        out[1] = pair as f64;
        out[2] = theta.len() as f64;
        out[3..3 + theta.len()].copy_from_slice(theta);
        true
    }

    /// Decode: `(seq, pair, θ)`; `None` for "no update yet" or a malformed message.
    pub fn decode(m: &[f64]) -> Option<(u64, usize, &[f64])> {
        if m.len() < Self::SIZE || !(m[0] >= 1.0 && m[1] >= 0.0 && m[2] >= 0.0) {
            return None;
        }
        let n = m[2] as usize;
        if n > Self::MAX_CONSEQUENTS {
            return None;
        }
        Some((m[0] as u64, m[1] as usize, &m[3..3 + n]))
    }
}

impl Component for ControllerBox {
    fn kind(&self) -> &'static str {
        match self.imp {
            ControllerImpl::HoverLqr(_) => "HoverLqr",
            ControllerImpl::Switched(_) => "SwitchedController",
            ControllerImpl::Amtc(_) => "ModeTransitionController",
            ControllerImpl::GainScheduled(_) => "GainScheduledController",
        }
    }
    fn inputs(&self) -> &[PortSpec] {
        &CT_IN
    }
    fn outputs(&self) -> &[PortSpec] {
        &CT_OUT
    }
    fn period_ticks(&self) -> u32 {
        self.period_ticks
    }

    fn init(&mut self, _ctx: &InitContext<'_>, outputs: &mut Outputs<'_>) -> Result<()> {
        let _ = outputs.set_vector(0, &self.u0);
        let _ = outputs.set(1, &[0.0, f64::NAN]);
        Ok(())
    }

    fn step(&mut self, ctx: &mut StepContext<'_>, inputs: &Inputs<'_>, outputs: &mut Outputs<'_>) -> ComponentStatus {
        let (Some(x), Some(xd)) = (inputs.vector::<NX>(0), inputs.vector::<NX>(1)) else {
            return ComponentStatus::Fault(1);
        };
        self.apply_acm_update(ctx, inputs.get(2));
        let mut u = Input::zeros();
        let mut alpha = f64::NAN;
        let (code, status) = match &mut self.imp {
            ControllerImpl::HoverLqr(c) => (0usize, c.compute(&x, &xd, &mut u)),
            ControllerImpl::Switched(c) => c.compute(&x, &xd, &mut u),
            ControllerImpl::GainScheduled(c) => c.compute(&x, &xd, &mut u),
            ControllerImpl::Amtc(c) => {
                let out = c.compute(&x, &xd, &mut u);
                alpha = out.alpha;
                let st = match out.status {
                    crate::mtc::MtcStatus::NonFinite => crate::control::ControlStatus::NonFinite,
                    _ => crate::control::ControlStatus::Ok,
                };
                (out.code, st)
            }
        };
        let _ = outputs.set_vector(0, &u);
        let _ = outputs.set(1, &[code as f64, alpha]);
        if code as f64 != self.last_code {
            self.last_code = code as f64;
            let name = self.labels.get(code).map(String::as_str).unwrap_or("?");
            ctx.emit(EventKind::Mode, format!("active {name}"));
        }
        match status {
            crate::control::ControlStatus::Ok => ComponentStatus::Ok,
            crate::control::ControlStatus::NonFinite => ComponentStatus::Warning(1),
        }
    }

    fn snapshot(&self) -> Box<dyn Any + Send> {
        snapshot_clone(self)
    }
    fn restore(&mut self, s: &dyn Any) -> Result<()> {
        restore_clone(self, s)
    }
}

// ---------------------------------------------------------------------------------------
// AdaptationMechanism: APMs, finite-horizon LQ, RLS of APM and ACM (SPEC §1, §7)
// ---------------------------------------------------------------------------------------

/// Size of the adaptation's `status` port: `[apm_error, control_on, plant_on, frozen,
/// acm_updates, apm_updates, frozen_events, alpha_target]` — `apm_error` the active
/// transition's running relative one-step prediction error
/// ([`ActivePlantModel::prediction_error`]) and `alpha_target` the last α of SPEC §7
/// step 6, both NaN outside a transition with adaptation; `frozen` 1 while that
/// transition's adaptation is frozen.
pub const ADAPT_STATUS_SIZE: usize = 8;

/// A switch of control and/or plant adaptation at a time (scenario event or bus command).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AdaptationSwitch {
    /// Simulated time, s.
    pub at_s: f64,
    /// New state of control adaptation (None: unchanged).
    #[serde(default)]
    pub control: Option<bool>,
    /// New state of plant adaptation (None: unchanged).
    #[serde(default)]
    pub plant: Option<bool>,
}

fn default_true() -> bool {
    true
}
fn default_horizon() -> usize {
    DEFAULT_HORIZON
}

/// Adaptation options of a flight (scenario key `adaptation:`).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AdaptationConfig {
    /// Control adaptation (ACM updates) on at the start.
    #[serde(default = "default_true")]
    pub control: bool,
    /// Plant adaptation (APM updates) on at the start.
    #[serde(default = "default_true")]
    pub plant: bool,
    /// Horizon N of the LQ problem and of the mid level's preview.
    #[serde(default = "default_horizon")]
    pub horizon: usize,
    /// Override of the freeze bound on the APM's running prediction error (default
    /// [`AdaptGuards::new`]'s 0.5).
    #[serde(default)]
    pub max_prediction_error: Option<f64>,
    /// Switches at run time.
    #[serde(default)]
    pub switches: Vec<AdaptationSwitch>,
}

impl Default for AdaptationConfig {
    fn default() -> Self {
        AdaptationConfig {
            control: true,
            plant: true,
            horizon: DEFAULT_HORIZON,
            max_prediction_error: None,
            switches: Vec::new(),
        }
    }
}

/// One adapted transition: its models and its control adaptation.
#[derive(Clone)]
struct AdaptSlot {
    i: usize,
    j: usize,
    pair: usize,
    label: String,
    acm: ActiveControlModel,
    apm: ActivePlantModel,
    ca: ControlAdaptation,
}

/// Counters of the adaptation box.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct AdaptationCounts {
    /// ACM updates sent.
    pub acm_updates: u64,
    /// APM RLS updates applied.
    pub apm_updates: u64,
    /// Freezes (each logged with its reason).
    pub frozen_events: u64,
}

/// The adaptation mechanism box (SPEC §1, §7). Inputs: `state` (13, x(k)), `applied_u`
/// (5, the vehicle's applied actuators over the last step = u(k−1)), `preview`
/// (`(N+1)·13`, the mid level's), `mode` (`[code, alpha]`, the controller's). Outputs:
/// `acm_update` ([`AcmUpdateMsg`]) and `status` ([`ADAPT_STATUS_SIZE`]).
///
/// While a transition with an ACM and an APM is active it runs, each firing: plant
/// adaptation on the sample `(x(k−1), u(k−1), x(k))` ([`ControlAdaptation::plant_step`]),
/// then control adaptation ([`ControlAdaptation::step`]) on its own copies of the two
/// local controllers, the ACM and the APM, and sends each updated ACM's consequents to
/// the controller. A freeze (latched, the controller keeps the last good ACM) lasts until
/// the transition is next entered or control adaptation is switched on again. Events:
/// each freeze with its reason, each switch. Allocation-free per step except events.
#[derive(Clone)]
pub struct AdaptationMechanism {
    period_ticks: u32,
    n_modes: usize,
    locals: Vec<LocalController>,
    slots: Vec<AdaptSlot>,
    /// Pair index → slot.
    by_pair: Vec<Option<usize>>,
    inputs: Vec<PortSpec>,
    preview: Vec<State>,
    x_prev: State,
    has_prev: bool,
    active: Option<usize>,
    control_on: bool,
    plant_on: bool,
    switches: Vec<AdaptationSwitch>,
    next_switch: usize,
    seq: u64,
    counts: AdaptationCounts,
}

static AD_OUT: [PortSpec; 2] =
    [PortSpec::new("acm_update", AcmUpdateMsg::SIZE), PortSpec::new("status", ADAPT_STATUS_SIZE)];

impl AdaptationMechanism {
    /// The adaptation box over `modes` (local designs, with `q`, `r`) and the transitions
    /// that carry both an ACM and an APM; `u_range` the actuator ranges (max − min).
    ///
    /// # Errors
    /// [`AmtcError::Config`] for a bad design (missing weights, an ACM too large for the
    /// message, bad options).
    pub fn new(
        modes: &[ModeDesign],
        transitions: &[TransitionDesign],
        cfg: &AdaptationConfig,
        u_range: Input,
        period_ticks: u32,
    ) -> Result<Self> {
        let n = modes.len();
        let mut locals = Vec::with_capacity(n);
        for m in modes {
            locals.push(local_controller(m)?);
        }
        let mut slots = Vec::new();
        let mut by_pair = vec![None; crate::mtc::n_pairs(n)];
        for (t_idx, t) in transitions.iter().enumerate() {
            let (Some(acm), Some(apm)) = (&t.acm, &t.apm) else { continue };
            let find = |name: &str| modes.iter().position(|m| m.name == name);
            let (Some(a), Some(b)) = (find(&t.modes[0]), find(&t.modes[1])) else {
                return Err(AmtcError::config("design", format!("transitions[{t_idx}].modes"), t.modes.join("~"), "unknown mode"));
            };
            let (i, j) = if a < b { (a, b) } else { (b, a) };
            if acm.consequents().len() > AcmUpdateMsg::MAX_CONSEQUENTS {
                return Err(AmtcError::config(
                    "design",
                    format!("transitions[{t_idx}].acm"),
                    acm.consequents().len(),
                    format!("at most {} consequents fit an ACM update", AcmUpdateMsg::MAX_CONSEQUENTS),
                ));
            }
            let (qi, ri) = weights(&modes[i])?;
            let (qj, rj) = weights(&modes[j])?;
            let mut ac = AdaptConfig::blended(&qi, &ri, &qj, &rj, u_range);
            ac.horizon = cfg.horizon;
            if let Some(e) = cfg.max_prediction_error {
                ac.guards.max_prediction_error = e;
            }
            let mut ca = ControlAdaptation::new(ac)?;
            ca.set_control_adaptation(cfg.control);
            ca.set_plant_adaptation(cfg.plant);
            let pair = crate::mtc::pair_index(n, i, j).ok_or_else(|| {
                AmtcError::config("design", format!("transitions[{t_idx}]"), t.modes.join("~"), "not a pair of modes")
            })?;
            by_pair[pair] = Some(slots.len());
            slots.push(AdaptSlot {
                i,
                j,
                pair,
                label: format!("{}~{}", modes[i].name, modes[j].name),
                acm: acm.clone(),
                apm: apm.clone(),
                ca,
            });
        }
        let mut switches = cfg.switches.clone();
        for (k, s) in switches.iter().enumerate() {
            if !(s.at_s >= 0.0 && s.at_s.is_finite()) {
                return Err(AmtcError::config("scenario", format!("adaptation.switches[{k}].at_s"), s.at_s, "must be ≥ 0"));
            }
        }
        switches.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));
        let h = cfg.horizon;
        let inputs = vec![
            PortSpec::new("state", NX),
            PortSpec::new("applied_u", NU),
            PortSpec::new("preview", (h + 1) * NX),
            PortSpec::new("mode", MODE_MSG_SIZE),
        ];
        Ok(AdaptationMechanism {
            period_ticks,
            n_modes: n,
            locals,
            slots,
            by_pair,
            inputs,
            preview: vec![State::zeros(); h + 1],
            x_prev: State::zeros(),
            has_prev: false,
            active: None,
            control_on: cfg.control,
            plant_on: cfg.plant,
            switches,
            next_switch: 0,
            seq: 0,
            counts: AdaptationCounts::default(),
        })
    }

    /// Counters so far.
    pub fn counts(&self) -> AdaptationCounts {
        self.counts
    }

    /// Control and plant adaptation switched on?
    pub fn switches_on(&self) -> (bool, bool) {
        (self.control_on, self.plant_on)
    }

    /// The adapted ACM of transition (i, j), if this box adapts it.
    pub fn acm(&self, i: usize, j: usize) -> Option<&ActiveControlModel> {
        self.slots.iter().find(|s| s.i == i && s.j == j).map(|s| &s.acm)
    }

    /// The APM of transition (i, j), if this box adapts it.
    pub fn apm(&self, i: usize, j: usize) -> Option<&ActivePlantModel> {
        self.slots.iter().find(|s| s.i == i && s.j == j).map(|s| &s.apm)
    }

    /// Switch control and/or plant adaptation (a scenario event or a command from the bus);
    /// switching control adaptation on clears a freeze. Logged.
    pub fn switch(&mut self, ctx: &mut StepContext<'_>, control: Option<bool>, plant: Option<bool>) {
        if let Some(c) = control {
            self.control_on = c;
            for s in &mut self.slots {
                s.ca.set_control_adaptation(c);
                if c {
                    s.ca.unfreeze();
                }
            }
        }
        if let Some(p) = plant {
            self.plant_on = p;
            for s in &mut self.slots {
                s.ca.set_plant_adaptation(p);
            }
        }
        let on = |b: bool| if b { "on" } else { "off" };
        ctx.emit(
            EventKind::Reconfig,
            format!("adaptation: control {}, plant {}", on(self.control_on), on(self.plant_on)),
        );
    }

    /// Queue a switch (a command from the bus) applied, and logged, at the first firing
    /// at or after `s.at_s` (local time), after the switches already due by then.
    pub fn schedule_switch(&mut self, s: AdaptationSwitch) {
        let rest = &self.switches[self.next_switch..];
        let pos = self.next_switch + rest.partition_point(|w| w.at_s <= s.at_s);
        self.switches.insert(pos, s);
    }

    /// Forget the previous sample x(k−1): the next firing learns no plant sample (the
    /// inputs had a gap, e.g. a late or missing message on a distributed bus).
    pub fn forget_sample(&mut self) {
        self.has_prev = false;
    }
}

fn weights(m: &ModeDesign) -> Result<(crate::state::MatA, SMatrix<f64, NU, NU>)> {
    let (Some(q), Some(r)) = (&m.q, &m.r) else {
        return Err(AmtcError::config("design", format!("modes.{}.q", m.name), "missing", "the adaptation needs each mode's Q and R diagonals"));
    };
    if q.len() != NX || r.len() != NU {
        return Err(AmtcError::config("design", format!("modes.{}.q", m.name), "shape", "Q needs 13 and R 5 diagonal elements"));
    }
    let q = crate::state::MatA::from_diagonal(&State::from_column_slice(q));
    let r = SMatrix::<f64, NU, NU>::from_diagonal(&Input::from_column_slice(r));
    Ok((q, r))
}

impl Component for AdaptationMechanism {
    fn kind(&self) -> &'static str {
        "AdaptationMechanism"
    }
    fn inputs(&self) -> &[PortSpec] {
        &self.inputs
    }
    fn outputs(&self) -> &[PortSpec] {
        &AD_OUT
    }
    fn period_ticks(&self) -> u32 {
        self.period_ticks
    }

    fn init(&mut self, _ctx: &InitContext<'_>, outputs: &mut Outputs<'_>) -> Result<()> {
        let out = outputs.get_mut(1);
        out[0] = f64::NAN;
        out[1] = if self.control_on { 1.0 } else { 0.0 };
        out[2] = if self.plant_on { 1.0 } else { 0.0 };
        out[7] = f64::NAN;
        Ok(())
    }

    fn step(&mut self, ctx: &mut StepContext<'_>, inputs: &Inputs<'_>, outputs: &mut Outputs<'_>) -> ComponentStatus {
        let (Some(x), Some(u_prev)) = (inputs.vector::<NX>(0), inputs.vector::<NU>(1)) else {
            return ComponentStatus::Fault(1);
        };
        while self.next_switch < self.switches.len() && self.switches[self.next_switch].at_s <= ctx.time_s + 1e-9 {
            let s = self.switches[self.next_switch];
            self.next_switch += 1;
            self.switch(ctx, s.control, s.plant);
        }
        for (slot, chunk) in self.preview.iter_mut().zip(inputs.get(2).chunks_exact(NX)) {
            slot.copy_from_slice(chunk);
        }
        let mode = inputs.get(3);
        let code = mode.first().copied().unwrap_or(-1.0);
        let slot = if code.is_finite() && code >= self.n_modes as f64 {
            self.by_pair.get(code as usize - self.n_modes).copied().flatten()
        } else {
            None
        };
        if slot != self.active {
            if let Some(k) = slot {
                // A new passage through the transition: a freeze of the last one is lifted.
                let s = &mut self.slots[k];
                if s.ca.frozen().is_some() {
                    s.ca.unfreeze();
                    ctx.emit(EventKind::Reconfig, format!("adaptation of {} resumed", s.label));
                }
            }
            self.active = slot;
        }
        let mut apm_error = f64::NAN;
        let mut alpha_target = f64::NAN;
        let mut frozen = false;
        if let Some(k) = slot {
            let s = &mut self.slots[k];
            if self.has_prev {
                if let crate::adaptation::PlantUpdate::Updated(st) = s.ca.plant_step(&mut s.apm, &self.x_prev, &u_prev, &x) {
                    if st.applied() {
                        self.counts.apm_updates += 1;
                    }
                }
            }
            apm_error = s.apm.prediction_error();
            let (mut u_i, mut u_j) = (Input::zeros(), Input::zeros());
            let xd = self.preview[0];
            let _ = self.locals[s.i].compute(&x, &xd, &mut u_i);
            let _ = self.locals[s.j].compute(&x, &xd, &mut u_j);
            let was_frozen = s.ca.frozen().is_some();
            match s.ca.step(&x, &u_prev, &self.preview, &u_i, &u_j, &mut s.acm, &s.apm) {
                AdaptStatus::Updated(_) => {
                    self.seq += 1;
                    self.counts.acm_updates += 1;
                    alpha_target = s.ca.last().alpha;
                    let _ = AcmUpdateMsg::encode(self.seq, s.pair, s.acm.consequents(), outputs.get_mut(0));
                }
                AdaptStatus::Frozen(r) if !was_frozen => {
                    self.counts.frozen_events += 1;
                    ctx.emit(
                        EventKind::Warning,
                        format!(
                            "adaptation of {} frozen: {r:?} (prediction error {:.3}); the last good ACM keeps flying",
                            s.label, apm_error
                        ),
                    );
                }
                _ => {}
            }
            frozen = s.ca.frozen().is_some();
        }
        self.x_prev = x;
        self.has_prev = true;
        let out = outputs.get_mut(1);
        if out.len() == ADAPT_STATUS_SIZE {
            out[0] = apm_error;
            out[1] = if self.control_on { 1.0 } else { 0.0 };
            out[2] = if self.plant_on { 1.0 } else { 0.0 };
            out[3] = if frozen { 1.0 } else { 0.0 };
            out[4] = self.counts.acm_updates as f64;
            out[5] = self.counts.apm_updates as f64;
            out[6] = self.counts.frozen_events as f64;
            out[7] = alpha_target;
        }
        ComponentStatus::Ok
    }

    fn snapshot(&self) -> Box<dyn Any + Send> {
        snapshot_clone(self)
    }
    fn restore(&mut self, s: &dyn Any) -> Result<()> {
        restore_clone(self, s)
    }
}

// ---------------------------------------------------------------------------------------
// VehicleLink: the simulated plant as a component
// ---------------------------------------------------------------------------------------

/// The vehicle box (SPEC §1), here the simulated plant. Input: `u` (5). Outputs: `state`
/// (measured, 13), `true_state` (13), `applied_u` (5), `status` ([`PLANT_STATUS_SIZE`]).
#[derive(Clone)]
pub struct VehicleLink {
    vehicle: SimulatedVehicle,
    /// Payload changes still to come: (time, weight change lb), sorted by time.
    payload: Vec<(f64, f64)>,
    next_payload: usize,
}

static VL_IN: [PortSpec; 1] = [PortSpec::new("u", NU)];
static VL_OUT: [PortSpec; 4] = [
    PortSpec::new("state", NX),
    PortSpec::new("true_state", NX),
    PortSpec::new("applied_u", NU),
    PortSpec::new("status", PLANT_STATUS_SIZE),
];

impl VehicleLink {
    /// Wrap a simulated vehicle (it fires every base tick); `payload` lists weight
    /// changes `(at_s, delta_weight_lb)` applied during the flight.
    pub fn new(vehicle: SimulatedVehicle, mut payload: Vec<(f64, f64)>) -> Self {
        payload.sort_by(|a, b| a.0.total_cmp(&b.0));
        VehicleLink { vehicle, payload, next_payload: 0 }
    }

    /// Apply the payload changes whose time has come (a rare event: it may allocate).
    fn apply_payload(&mut self, ctx: &mut StepContext<'_>) {
        while self.next_payload < self.payload.len() && self.payload[self.next_payload].0 <= ctx.time_s + 1e-9 {
            let dw = self.payload[self.next_payload].1;
            self.next_payload += 1;
            let p = self.vehicle.helicopter().params();
            let w = p.weight_lb() + dw;
            match p.with_weight_lb(w) {
                Ok(np) => {
                    self.vehicle.set_helicopter(Helicopter::new(np));
                    ctx.emit(EventKind::Reconfig, format!("payload {dw:+} lb: gross weight now {w} lb"));
                }
                Err(e) => ctx.emit(EventKind::Warning, format!("payload change refused: {e}")),
            }
        }
    }

    /// The simulated vehicle inside.
    pub fn vehicle(&self) -> &SimulatedVehicle {
        &self.vehicle
    }

    fn publish(&mut self, outputs: &mut Outputs<'_>) {
        let xm = self.vehicle.measured_state();
        let _ = outputs.set_vector(0, &xm);
        let _ = outputs.set_vector(1, self.vehicle.state());
        let _ = outputs.set_vector(2, self.vehicle.applied_input());
    }
}

impl Component for VehicleLink {
    fn kind(&self) -> &'static str {
        "VehicleLink"
    }
    fn inputs(&self) -> &[PortSpec] {
        &VL_IN
    }
    fn outputs(&self) -> &[PortSpec] {
        &VL_OUT
    }
    fn period_ticks(&self) -> u32 {
        1
    }

    fn init(&mut self, _ctx: &InitContext<'_>, outputs: &mut Outputs<'_>) -> Result<()> {
        self.publish(outputs);
        Ok(())
    }

    fn step(&mut self, ctx: &mut StepContext<'_>, inputs: &Inputs<'_>, outputs: &mut Outputs<'_>) -> ComponentStatus {
        let u = inputs.vector::<NU>(0).unwrap_or_else(|| *self.vehicle.applied_input());
        if self.next_payload < self.payload.len() {
            self.apply_payload(ctx);
        }
        let st = self.vehicle.step(&u, ctx.period_s);
        self.publish(outputs);
        let out = outputs.get_mut(3);
        if out.len() == PLANT_STATUS_SIZE {
            for i in 0..NU {
                out[i] = if st.position_limited[i] { 1.0 } else { 0.0 };
                out[NU + i] = if st.rate_limited[i] { 1.0 } else { 0.0 };
            }
            out[2 * NU] = if st.non_finite { 1.0 } else { 0.0 };
        }
        if st.non_finite {
            ComponentStatus::Fault(1)
        } else {
            ComponentStatus::Ok
        }
    }

    fn snapshot(&self) -> Box<dyn Any + Send> {
        snapshot_clone(self)
    }
    fn restore(&mut self, s: &dyn Any) -> Result<()> {
        restore_clone(self, s)
    }
}

// ---------------------------------------------------------------------------------------
// Configuration of a flight
// ---------------------------------------------------------------------------------------

/// One mode's design, from the Python design step (SPEC §6).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModeDesign {
    /// Mode name.
    pub name: String,
    /// Trim speed, ft/s.
    pub speed_ft_s: f64,
    /// LQR gain K (5 rows of 13).
    pub k: Vec<Vec<f64>>,
    /// Trim state (heading 0).
    pub x_trim: [f64; NX],
    /// Trim actuators.
    pub u_trim: [f64; NU],
    /// Membership Σ diagonal (13).
    pub sigma: [f64; NX],
    /// LQR state weight diagonal (13; the adaptation's LQ problem uses it).
    #[serde(default)]
    pub q: Option<Vec<f64>>,
    /// LQR input weight diagonal (5).
    #[serde(default)]
    pub r: Option<Vec<f64>>,
}

/// A transition's design: the two mode names (slower first) and its trained ACM.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TransitionDesign {
    /// The two modes.
    pub modes: [String; 2],
    /// The active control model (None: the transition uses the documented fallback).
    pub acm: Option<ActiveControlModel>,
    /// The pre-trained active plant model (None: the transition is not adapted).
    #[serde(default)]
    pub apm: Option<ActivePlantModel>,
}

/// Wind of a flight.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WindConfig {
    /// Steady wind, NED ft/s.
    pub steady_ned_ft_s: [f64; 3],
    /// Dryden turbulence intensity, ft/s (0: none).
    pub turbulence_intensity_ft_s: f64,
    /// Turbulence seed.
    pub turbulence_seed: u64,
}

/// A scheduled re-plan, as the Python scenario gives it.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReplanConfig {
    /// Time, s.
    pub at_s: f64,
    /// How.
    pub how: ReplanHow,
    /// `{"geofence": …, "sections": […]}` JSON (geofence ignored).
    pub mission_json: String,
}

/// A swap of the controller implementation, requested at a time and carried out at the
/// next task boundary (SPEC §8 run-time reconfiguration).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerEvent {
    /// Time of the request, s.
    pub at_s: f64,
    /// The implementation to swap in (one of [`CONTROLLERS`]).
    pub controller: String,
}

/// A weight change during the flight (payload picked up or dropped).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PayloadEvent {
    /// Time, s.
    pub at_s: f64,
    /// Weight change, lb (positive: heavier).
    pub delta_weight_lb: f64,
}

/// Everything a flight needs (built by the Python side from a scenario and a design).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimConfig {
    /// Scenario name.
    pub name: String,
    /// Control period, s.
    pub dt_s: f64,
    /// Plant integration substep = base clock, s.
    pub substep_s: f64,
    /// Vehicle file text and its source name.
    pub vehicle_toml: String,
    /// Where the vehicle file came from (for errors).
    pub vehicle_source: String,
    /// Start state.
    pub start_state: [f64; NX],
    /// Actuators at the start.
    pub start_input: [f64; NU],
    /// Wind.
    pub wind: WindConfig,
    /// The mission (`Mission` JSON).
    pub mission_json: String,
    /// Failure policy.
    pub failure_policy: FailurePolicy,
    /// Trim schedule: speeds (ft/s), roll and pitch (rad), rotor rpm.
    pub trim_schedule: TrimScheduleConfig,
    /// Trajectory-generator settings.
    #[serde(default)]
    pub trajectory: TrajectoryConfig,
    /// Controller name: `hover-lqr` or `switched`.
    pub controller: String,
    /// Mode designs (the first is hover for `hover-lqr`).
    pub modes: Vec<ModeDesign>,
    /// Transition designs (for `amtc`).
    #[serde(default)]
    pub transitions: Vec<TransitionDesign>,
    /// Scheduled re-plans.
    #[serde(default)]
    pub replans: Vec<ReplanConfig>,
    /// Payload (weight) changes.
    #[serde(default)]
    pub payload_events: Vec<PayloadEvent>,
    /// Controller swaps.
    #[serde(default)]
    pub controller_events: Vec<ControllerEvent>,
    /// Longest simulated time, s.
    pub duration_limit_s: f64,
    /// Planner period, s (default: the control period).
    #[serde(default)]
    pub planner_period_s: Option<f64>,
    /// Adaptation options (used by the `amtc` controller only).
    #[serde(default)]
    pub adaptation: AdaptationConfig,
    /// Period of the adaptation mechanism, s (default: the control period).
    #[serde(default)]
    pub adaptation_period_s: Option<f64>,
}

/// Trim schedule table.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrimScheduleConfig {
    /// Speeds, ft/s, ascending.
    pub speeds_ft_s: Vec<f64>,
    /// Roll, rad.
    pub roll_rad: Vec<f64>,
    /// Pitch, rad.
    pub pitch_rad: Vec<f64>,
    /// Rotor speed, rpm.
    pub rpm: Vec<f64>,
}

/// Names of the controller implementations this build offers.
pub const CONTROLLERS: [&str; 4] = ["amtc", "switched", "gain-scheduled", "hover-lqr"];

/// Labels of the `mode` codes: modes `0..n`, then the transitions `a~b`.
#[derive(Debug, Clone)]
pub struct ModeLabels {
    /// One label per code.
    pub labels: Vec<String>,
}

fn local_controller(m: &ModeDesign) -> Result<LocalController> {
    if m.k.len() != NU || m.k.iter().any(|r| r.len() != NX) {
        return Err(AmtcError::config("design", format!("modes.{}.k", m.name), "shape", "K must be 5×13"));
    }
    let k = SMatrix::<f64, NU, NX>::from_fn(|r, c| m.k[r][c]);
    LocalController::new(m.name.clone(), k, State::from_column_slice(&m.x_trim), Input::from_column_slice(&m.u_trim))
}

fn membership(m: &ModeDesign) -> Result<ModeMembership> {
    ModeMembership::new(State::from_column_slice(&m.x_trim), State::from_column_slice(&m.sigma))
}

/// Build the controller box named `name` from the mode designs.
///
/// # Errors
/// [`AmtcError::Config`] for an unknown name, a bad gain or an overlapping mode set.
pub fn build_controller(name: &str, modes: &[ModeDesign], transitions: &[TransitionDesign]) -> Result<ControllerImpl> {
    if modes.is_empty() {
        return Err(AmtcError::config("design", "modes", "[]", "at least one mode is needed"));
    }
    match name {
        "hover-lqr" => Ok(ControllerImpl::HoverLqr(HoverLqr::new(local_controller(&modes[0])?)?)),
        "switched" => {
            let mut set = Vec::with_capacity(modes.len());
            for m in modes {
                set.push((local_controller(m)?, membership(m)?));
            }
            Ok(ControllerImpl::Switched(SwitchedController::new(set)?))
        }
        "gain-scheduled" => {
            let mut set = Vec::with_capacity(modes.len());
            for m in modes {
                set.push(local_controller(m)?);
            }
            Ok(ControllerImpl::GainScheduled(GainScheduledController::new(set)?))
        }
        "amtc" => {
            let mut set = Vec::with_capacity(modes.len());
            for m in modes {
                set.push((local_controller(m)?, membership(m)?));
            }
            let mut acms = Vec::with_capacity(transitions.len());
            for t in transitions {
                if let Some(acm) = &t.acm {
                    acms.push((t.modes[0].clone(), t.modes[1].clone(), acm.clone()));
                }
            }
            Ok(ControllerImpl::Amtc(Box::new(ModeTransitionController::new(set, acms)?)))
        }
        other => Err(AmtcError::config(
            "scenario",
            "controller",
            other,
            format!("unknown controller; one of {}", CONTROLLERS.join(", ")),
        )),
    }
}

// ---------------------------------------------------------------------------------------
// The simulation
// ---------------------------------------------------------------------------------------

/// Columns of one log row: `t_s`, `x` (13), `x_d` (13), `u` (5, applied), `mode` code,
/// `alpha`, `task_id`, saturation flags (5), `apm_error` (the adaptation's running APM
/// prediction error, NaN outside an adapted transition or without adaptation).
pub const LOG_WIDTH: usize = 1 + NX + NX + NU + 3 + NU + 1;

/// Task counts at the end of a flight.
#[derive(Debug, Clone, Copy, Default)]
pub struct FlightCounts {
    /// Tasks sent or still queued.
    pub total: u32,
    /// Succeeded.
    pub succeeded: u32,
    /// Failed.
    pub failed: u32,
    /// Preempted by a re-plan.
    pub preempted: u32,
}

/// A flight in software-in-the-loop: the graph plus its log.
pub struct Simulation {
    graph: Graph,
    control_ticks: u64,
    max_ticks: u64,
    log: Vec<f64>,
    events: Vec<(f64, String, String, String)>,
    id_true_state: OutputId,
    id_setpoint: OutputId,
    id_u: OutputId,
    id_mode: OutputId,
    id_task: OutputId,
    id_status: OutputId,
    id_ctrl_u: OutputId,
    id_adapt: Option<OutputId>,
    sat_accum: [bool; NU],
    geofence: Geofence,
    fence_center: Vec3,
    geofence_violated: bool,
    fault: Option<String>,
    labels: ModeLabels,
    finished: bool,
    /// The validated flight (to build a swapped-in controller).
    parts: FlightParts,
    /// Controller swaps requested by time, sorted; the next one to request.
    swaps: Vec<ControllerEvent>,
    next_swap: usize,
    /// A swap requested and waiting for the next task boundary.
    pending_swap: Option<String>,
    /// The mid level's task id at the previous control step (a change is a task boundary).
    last_task_id: f64,
}

/// Default connections of the flight graph.
pub fn default_connections() -> Vec<Connection> {
    [
        ("vehicle.state", "high_level.state"),
        ("mid_level.task_status", "high_level.task_status"),
        ("vehicle.state", "mid_level.state"),
        ("high_level.task", "mid_level.task"),
        ("vehicle.state", "controller.state"),
        ("mid_level.setpoint", "controller.setpoint"),
        ("controller.u", "vehicle.u"),
    ]
    .into_iter()
    .map(|(a, b)| Connection::new(a, b))
    .collect()
}

/// Names of the flight graph's components, in firing order (the adaptation mechanism,
/// [`ADAPTATION`], joins them between `controller` and `vehicle` when the flight has one:
/// see [`FlightParts::components`]).
pub const COMPONENTS: [&str; 4] = ["high_level", "mid_level", "controller", "vehicle"];

/// Name of the adaptation mechanism component.
pub const ADAPTATION: &str = "adaptation";

/// Connections of the adaptation mechanism (added when the flight has one). State and
/// applied actuators come from the vehicle (feedback: x(k) and u(k−1) at tick k), the
/// preview and the mode from this tick's mid level and controller; `acm_update` goes back
/// to the controller (feedback: applied at the next control step).
pub fn adaptation_connections() -> Vec<Connection> {
    [
        ("vehicle.state", "adaptation.state"),
        ("vehicle.applied_u", "adaptation.applied_u"),
        ("mid_level.preview", "adaptation.preview"),
        ("controller.mode", "adaptation.mode"),
        ("adaptation.acm_update", "controller.acm_update"),
    ]
    .into_iter()
    .map(|(a, b)| Connection::new(a, b))
    .collect()
}

/// The validated pieces of a flight, from which each component can be built on its own
/// (the in-process graph builds all four; a distributed run builds one per process).
pub struct FlightParts {
    cfg: SimConfig,
    /// Base clock (plant step), s.
    pub base_dt_s: f64,
    /// Control period in base ticks.
    pub control_ticks: u32,
    /// Planner period in base ticks.
    pub planner_ticks: u32,
    /// Start state.
    pub x0: State,
    /// Start actuators.
    pub u0: Input,
    /// Start position (geofence centre).
    pub start_pos: Vec3,
    /// The mission.
    pub mission: Mission,
    /// Mode-code labels (modes, then `a~b` pairs).
    pub labels: Vec<String>,
    /// Period of the adaptation mechanism in base ticks.
    pub adaptation_ticks: u32,
}

impl FlightParts {
    /// Validate a flight configuration.
    ///
    /// # Errors
    /// [`AmtcError::Config`] for any invalid part.
    pub fn new(cfg: &SimConfig) -> Result<FlightParts> {
        let base = cfg.substep_s;
        let ratio = cfg.dt_s / base;
        if !(base > 0.0 && cfg.dt_s > 0.0 && (ratio - ratio.round()).abs() < 1e-9 && ratio.round() >= 1.0) {
            return Err(AmtcError::config(
                "scenario",
                "dt_s",
                cfg.dt_s,
                format!("must be a positive whole multiple of the plant step {base} s"),
            ));
        }
        if !(cfg.duration_limit_s > 0.0 && cfg.duration_limit_s <= 1e6) {
            return Err(AmtcError::config("scenario", "duration_limit_s", cfg.duration_limit_s, "must be in (0, 1e6]"));
        }
        let control_ticks = ratio.round() as u32;
        let planner_ticks = match cfg.planner_period_s {
            None => control_ticks,
            Some(p) => crate::runtime::period_ticks_from_s(p, base)?,
        };
        let adaptation_ticks = match cfg.adaptation_period_s {
            None => control_ticks,
            Some(p) => crate::runtime::period_ticks_from_s(p, base)?,
        };
        if !(cfg.adaptation.horizon >= 1 && cfg.adaptation.horizon <= 1000) {
            return Err(AmtcError::config("scenario", "adaptation.horizon", cfg.adaptation.horizon, "must be in 1..=1000"));
        }
        let x0 = State::from_column_slice(&cfg.start_state);
        let u0 = Input::from_column_slice(&cfg.start_input);
        if !all_finite(&x0) || !all_finite(&u0) {
            return Err(AmtcError::config("scenario", "start", "NaN", "start state must be finite"));
        }
        let mission = Mission::from_json(&cfg.mission_json, "mission")?;
        let mut labels: Vec<String> = cfg.modes.iter().map(|m| m.name.clone()).collect();
        for i in 0..cfg.modes.len() {
            for j in (i + 1)..cfg.modes.len() {
                labels.push(format!("{}~{}", cfg.modes[i].name, cfg.modes[j].name));
            }
        }
        let parts = FlightParts {
            cfg: cfg.clone(),
            base_dt_s: base,
            control_ticks,
            planner_ticks,
            x0,
            u0,
            start_pos: Vec3::new(x0[ix::X], x0[ix::Y], x0[ix::Z]),
            mission,
            labels,
            adaptation_ticks,
        };
        // Build every component once so that any configuration error shows here.
        for name in parts.components() {
            parts.component(name)?;
        }
        Ok(parts)
    }

    /// True when the flight has an adaptation mechanism: the `amtc` controller with at
    /// least one transition carrying both an ACM and an APM.
    pub fn has_adaptation(&self) -> bool {
        self.cfg.controller == "amtc" && self.cfg.transitions.iter().any(|t| t.acm.is_some() && t.apm.is_some())
    }

    /// The flight's components in firing order: [`COMPONENTS`], with [`ADAPTATION`] after
    /// the controller when [`Self::has_adaptation`].
    pub fn components(&self) -> Vec<&'static str> {
        let mut v = COMPONENTS.to_vec();
        if self.has_adaptation() {
            v.insert(3, ADAPTATION);
        }
        v
    }

    /// The controller implementation `name` (one of [`CONTROLLERS`]) from this flight's
    /// mode and transition designs (for a run-time swap of the controller box).
    ///
    /// # Errors
    /// [`AmtcError::Config`] for an unknown name or an invalid design.
    pub fn controller_impl(&self, name: &str) -> Result<ControllerImpl> {
        build_controller(name, &self.cfg.modes, &self.cfg.transitions)
    }

    /// Build one component of the flight graph by name (see [`COMPONENTS`]).
    ///
    /// # Errors
    /// [`AmtcError::Config`] for an unknown name or an invalid part of the configuration.
    pub fn component(&self, name: &str) -> Result<Box<dyn Component>> {
        let cfg = &self.cfg;
        match name {
            "high_level" => {
                let mut planner =
                    MissionPlanner::new(self.mission.geofence.clone(), self.start_pos, self.x0[ix::PSI], cfg.failure_policy);
                planner.load(&self.mission)?;
                let mut replans = Vec::with_capacity(cfg.replans.len());
                for (i, r) in cfg.replans.iter().enumerate() {
                    let m = Mission::from_json(&r.mission_json, &format!("events[{i}].replan"))?;
                    replans.push(ScheduledReplan { at_s: r.at_s, how: r.how, sections: m.sections });
                }
                Ok(Box::new(HighLevel::new(planner, replans, self.planner_ticks)))
            }
            "mid_level" => {
                let ts = &cfg.trim_schedule;
                let schedule =
                    TrimSchedule::new(ts.speeds_ft_s.clone(), ts.roll_rad.clone(), ts.pitch_rad.clone(), ts.rpm.clone())?;
                let generator = TrajectoryGenerator::new(cfg.trajectory.clone(), schedule)?;
                Ok(Box::new(MidLevel::new(
                    generator,
                    self.x0,
                    self.control_ticks,
                    cfg.adaptation.horizon,
                    self.has_adaptation(),
                )))
            }
            "controller" => {
                let controller = build_controller(&cfg.controller, &cfg.modes, &cfg.transitions)?;
                Ok(Box::new(ControllerBox::new(controller, self.u0, self.control_ticks, self.labels.clone())))
            }
            ADAPTATION => {
                let params = VehicleParams::from_toml_str(&cfg.vehicle_toml, &cfg.vehicle_source)?;
                let lim = Helicopter::new(params).limits().clone();
                let u_range = lim.max - lim.min;
                Ok(Box::new(AdaptationMechanism::new(
                    &cfg.modes,
                    &cfg.transitions,
                    &cfg.adaptation,
                    u_range,
                    self.adaptation_ticks,
                )?))
            }
            "vehicle" => {
                let params = VehicleParams::from_toml_str(&cfg.vehicle_toml, &cfg.vehicle_source)?;
                let heli = Helicopter::new(params);
                let turbulence = if cfg.wind.turbulence_intensity_ft_s > 0.0 {
                    Some(Dryden::new(cfg.wind.turbulence_intensity_ft_s, cfg.wind.turbulence_seed)?)
                } else if cfg.wind.turbulence_intensity_ft_s == 0.0 {
                    None
                } else {
                    return Err(AmtcError::config(
                        "scenario",
                        "wind.turbulence.intensity_ft_s",
                        cfg.wind.turbulence_intensity_ft_s,
                        "must be ≥ 0",
                    ));
                };
                let w = cfg.wind.steady_ned_ft_s;
                let wind = WindModel { steady_ned_ft_s: Vec3::new(w[0], w[1], w[2]), turbulence };
                let vehicle = SimulatedVehicle::new(
                    heli,
                    self.x0,
                    self.u0,
                    wind,
                    PlantConfig { substep_s: self.base_dt_s, sensor_noise: None },
                );
                let mut payload = Vec::with_capacity(cfg.payload_events.len());
                for (i, p) in cfg.payload_events.iter().enumerate() {
                    if !(p.at_s >= 0.0 && p.delta_weight_lb.is_finite()) {
                        return Err(AmtcError::config(
                            "scenario",
                            format!("payload_events[{i}]"),
                            format!("{} lb at {} s", p.delta_weight_lb, p.at_s),
                            "time must be ≥ 0 and the weight change finite",
                        ));
                    }
                    payload.push((p.at_s, p.delta_weight_lb));
                }
                Ok(Box::new(VehicleLink::new(vehicle, payload)))
            }
            other => Err(AmtcError::config(
                "flight",
                "component",
                other,
                format!("unknown component; one of {}", COMPONENTS.join(", ")),
            )),
        }
    }
}

impl Simulation {
    /// Build a flight from its configuration.
    ///
    /// # Errors
    /// [`AmtcError::Config`] for any invalid part (vehicle file, mission, design, rates).
    pub fn new(cfg: &SimConfig) -> Result<Simulation> {
        let parts = FlightParts::new(cfg)?;
        let base = parts.base_dt_s;
        let control_ticks = parts.control_ticks;
        let mut b = GraphBuilder::new();
        b.source_name(cfg.name.clone());
        let mut connections = default_connections();
        for name in parts.components() {
            b.add_boxed(name, parts.component(name)?);
        }
        if parts.has_adaptation() {
            connections.extend(adaptation_connections());
        }
        let graph = b.build(&GraphConfig::new(base, connections))?;
        let mission = &parts.mission;
        let start_pos = parts.start_pos;
        let labels = parts.labels.clone();

        let max_ticks = (cfg.duration_limit_s / base).ceil() as u64;
        let rows = (max_ticks / control_ticks as u64 + 2) as usize;
        let mut swaps = cfg.controller_events.clone();
        for (i, e) in swaps.iter().enumerate() {
            if !(e.at_s >= 0.0 && e.at_s.is_finite()) {
                return Err(AmtcError::config("scenario", format!("controller_events[{i}].at_s"), e.at_s, "must be ≥ 0"));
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
        let id = |g: &Graph, p: &str| g.output_id(p);
        Ok(Simulation {
            id_true_state: id(&graph, "vehicle.true_state")?,
            id_setpoint: id(&graph, "mid_level.setpoint")?,
            id_u: id(&graph, "vehicle.applied_u")?,
            id_mode: id(&graph, "controller.mode")?,
            id_task: id(&graph, "mid_level.task_id")?,
            id_status: id(&graph, "vehicle.status")?,
            id_ctrl_u: id(&graph, "controller.u")?,
            id_adapt: if parts.has_adaptation() { Some(id(&graph, "adaptation.status")?) } else { None },
            graph,
            control_ticks: control_ticks as u64,
            max_ticks,
            log: Vec::with_capacity(rows * LOG_WIDTH),
            events: Vec::new(),
            sat_accum: [false; NU],
            geofence: mission.geofence.clone(),
            fence_center: start_pos,
            geofence_violated: false,
            fault: None,
            labels: ModeLabels { labels },
            finished: false,
            parts,
            swaps,
            next_swap: 0,
            pending_swap: None,
            last_task_id: f64::NAN,
        })
    }

    /// Requests that have come due become pending; a pending swap is carried out when the
    /// mid level starts a new task (its task id changes). The new controller box starts
    /// from the last command, so the swap is bumpless; a failure leaves the old box flying.
    fn controller_swaps(&mut self, t: f64) {
        while self.next_swap < self.swaps.len() && self.swaps[self.next_swap].at_s <= t + 1e-9 {
            let name = self.swaps[self.next_swap].controller.clone();
            self.next_swap += 1;
            self.graph.push_event(
                "simulation",
                EventKind::Reconfig,
                format!("controller swap to {name} requested; at the next task boundary"),
            );
            self.pending_swap = Some(name);
        }
        let task = self.graph.output_by_id(self.id_task)[0];
        let boundary = task != self.last_task_id && !self.last_task_id.is_nan();
        self.last_task_id = task;
        if !boundary {
            return;
        }
        let Some(name) = self.pending_swap.take() else { return };
        let mut u_last = Input::zeros();
        u_last.copy_from_slice(self.graph.output_by_id(self.id_ctrl_u));
        let result = self.parts.controller_impl(&name).and_then(|imp| {
            let b = ControllerBox::new(imp, u_last, self.parts.control_ticks, self.parts.labels.clone());
            self.graph.replace_component("controller", Box::new(b))?;
            self.graph.set_output(self.id_ctrl_u, u_last.as_slice())
        });
        let msg = match result {
            Ok(()) => format!("controller swapped to {name} at the task boundary"),
            Err(e) => format!("controller swap to {name} refused, the old one keeps flying: {e}"),
        };
        self.graph.push_event("simulation", EventKind::Reconfig, msg);
    }

    /// Run until `t_s` (simulated) or the end of the flight. Returns true when the flight
    /// has ended (mission done, duration limit, or a fault).
    pub fn advance_to(&mut self, t_s: f64) -> bool {
        let base = self.graph.base_dt_s();
        while !self.finished && (self.graph.tick() as f64) * base < t_s - 1e-12 {
            self.tick_once();
        }
        self.finished
    }

    /// Run to the end of the flight.
    pub fn run(&mut self) {
        while !self.finished {
            self.tick_once();
        }
    }

    fn tick_once(&mut self) {
        let tick = self.graph.tick();
        let control = tick % self.control_ticks == 0;
        let mut x_now = State::zeros();
        if control {
            x_now.copy_from_slice(self.graph.output_by_id(self.id_true_state));
        }
        let report = self.graph.step_tick();
        let st = self.graph.output_by_id(self.id_status);
        for i in 0..NU {
            self.sat_accum[i] |= st[i] > 0.5;
        }
        if control {
            let t = tick as f64 * self.graph.base_dt_s();
            self.log.push(t);
            self.log.extend_from_slice(x_now.as_slice());
            self.log.extend_from_slice(self.graph.output_by_id(self.id_setpoint));
            self.log.extend_from_slice(self.graph.output_by_id(self.id_u));
            let mode = self.graph.output_by_id(self.id_mode);
            self.log.push(mode[0]);
            self.log.push(mode[1]);
            self.log.push(self.graph.output_by_id(self.id_task)[0]);
            for i in 0..NU {
                self.log.push(if self.sat_accum[i] { 1.0 } else { 0.0 });
            }
            let apm_error = match self.id_adapt {
                Some(id) => self.graph.output_by_id(id)[0],
                None => f64::NAN,
            };
            self.log.push(apm_error);
            self.sat_accum = [false; NU];
            if !self.swaps.is_empty() {
                self.controller_swaps(t);
            }
            let p = Vec3::new(x_now[ix::X], x_now[ix::Y], x_now[ix::Z]);
            if !self.geofence_violated {
                if let Some(why) = self.geofence.violation(&self.fence_center, &p) {
                    self.geofence_violated = true;
                    self.graph.push_event("simulation", EventKind::Fault, format!("geofence: {why}"));
                }
            }
        }
        self.collect_events();
        if report.status.is_fault() {
            let who = report.component.and_then(|c| self.graph.component_name(c)).unwrap_or("?").to_string();
            self.fault = Some(format!("{who} faulted ({:?}) at t = {:.3} s", report.status, self.graph.time_s()));
            self.finished = true;
        }
        let done = self
            .graph
            .component::<HighLevel>("high_level")
            .map(|h| h.planner().is_done())
            .unwrap_or(true);
        if done || self.graph.tick() >= self.max_ticks {
            self.finished = true;
        }
    }

    fn collect_events(&mut self) {
        for ev in self.graph.drain_events() {
            self.events.push((ev.time_s, ev.component.to_string(), format!("{:?}", ev.kind), ev.message.to_string()));
        }
    }

    /// The log, [`LOG_WIDTH`] columns per row, row-major.
    pub fn log(&self) -> &[f64] {
        &self.log
    }

    /// Events: `(t_s, component, kind, message)`.
    pub fn events(&self) -> &[(f64, String, String, String)] {
        &self.events
    }

    /// Labels of the mode codes in the log.
    pub fn mode_labels(&self) -> &[String] {
        &self.labels.labels
    }

    /// The adaptation mechanism, when the flight has one.
    pub fn adaptation(&self) -> Option<&AdaptationMechanism> {
        self.graph.component::<AdaptationMechanism>(ADAPTATION)
    }

    /// Task counts so far.
    pub fn counts(&self) -> FlightCounts {
        match self.graph.component::<HighLevel>("high_level") {
            Some(h) => {
                let c = h.planner().counts();
                let queued = h.planner().queue_len() as u32;
                FlightCounts {
                    total: c.started + queued,
                    succeeded: c.succeeded,
                    failed: c.failed,
                    preempted: c.preempted,
                }
            }
            None => FlightCounts::default(),
        }
    }

    /// Whether the mission ran out of tasks (as opposed to hitting the time limit or a fault).
    pub fn mission_done(&self) -> bool {
        self.graph.component::<HighLevel>("high_level").map(|h| h.planner().is_done()).unwrap_or(false)
    }

    /// The vehicle left the geofence at some point.
    pub fn geofence_violated(&self) -> bool {
        self.geofence_violated
    }

    /// A component fault that ended the flight, if any.
    pub fn fault(&self) -> Option<&str> {
        self.fault.as_deref()
    }

    /// Simulated time, s.
    pub fn time_s(&self) -> f64 {
        self.graph.time_s()
    }

    /// The flight graph (for inspection, commands between ticks, profiling).
    pub fn graph(&self) -> &Graph {
        &self.graph
    }

    /// The flight graph, mutable.
    pub fn graph_mut(&mut self) -> &mut Graph {
        &mut self.graph
    }

    /// Snapshot of the whole flight state (graph and log length).
    pub fn snapshot(&self) -> SimSnapshot {
        SimSnapshot {
            graph: self.graph.snapshot(),
            log_len: self.log.len(),
            events_len: self.events.len(),
            geofence_violated: self.geofence_violated,
            sat_accum: self.sat_accum,
            next_swap: self.next_swap,
            pending_swap: self.pending_swap.clone(),
            last_task_id: self.last_task_id,
        }
    }

    /// Go back to a snapshot taken by [`Simulation::snapshot`] of this flight.
    ///
    /// # Errors
    /// As [`Graph::restore`] (e.g. a snapshot taken before a controller swap); nothing
    /// changes then.
    pub fn restore(&mut self, snap: &SimSnapshot) -> Result<()> {
        if snap.log_len > self.log.len() || snap.events_len > self.events.len() {
            return Err(AmtcError::config("simulation", "snapshot", "newer", "the snapshot is not from this flight's past"));
        }
        self.graph.restore(&snap.graph)?;
        self.log.truncate(snap.log_len);
        self.events.truncate(snap.events_len);
        self.finished = false;
        self.fault = None;
        self.geofence_violated = snap.geofence_violated;
        self.sat_accum = snap.sat_accum;
        self.next_swap = snap.next_swap;
        self.pending_swap = snap.pending_swap.clone();
        self.last_task_id = snap.last_task_id;
        Ok(())
    }
}

/// Everything needed to put a [`Simulation`] back where it was: the graph (components,
/// ports, tick), the log and event lengths, and the flight's own bookkeeping.
pub struct SimSnapshot {
    graph: GraphSnapshot,
    log_len: usize,
    events_len: usize,
    geofence_violated: bool,
    sat_accum: [bool; NU],
    next_swap: usize,
    pending_swap: Option<String>,
    last_task_id: f64,
}

// ---------------------------------------------------------------------------------------
// A hold under one local controller (for `amtc hold`)
// ---------------------------------------------------------------------------------------

/// Result of [`fly_hold`]: per control step time, state, applied input and saturation.
pub struct HoldRun {
    /// Times, s.
    pub t_s: Vec<f64>,
    /// States.
    pub x: Vec<State>,
    /// Set points.
    pub x_d: Vec<State>,
    /// Applied inputs.
    pub u: Vec<Input>,
    /// Any actuator at its position limit during the step.
    pub saturated: Vec<bool>,
}

/// Fly the nonlinear plant under one local controller holding the trim `x_ref` (its
/// position moving with its velocity), from `x0`, for `seconds`.
///
/// # Errors
/// [`AmtcError::Config`] for a bad time step or duration.
pub fn fly_hold(
    heli: Helicopter,
    ctrl: &LocalController,
    x0: &State,
    u0: &Input,
    x_ref: &State,
    seconds: f64,
    dt_s: f64,
    wind: WindModel,
) -> Result<HoldRun> {
    if !(dt_s > 0.0 && seconds > 0.0 && seconds <= 1e5) {
        return Err(AmtcError::config("hold", "seconds", seconds, "must be in (0, 1e5] with dt_s > 0"));
    }
    let n = (seconds / dt_s).round() as usize;
    let mut v = SimulatedVehicle::new(heli, *x0, *u0, wind, PlantConfig::default());
    let mut run = HoldRun {
        t_s: Vec::with_capacity(n + 1),
        x: Vec::with_capacity(n + 1),
        x_d: Vec::with_capacity(n + 1),
        u: Vec::with_capacity(n + 1),
        saturated: Vec::with_capacity(n + 1),
    };
    let mut u = *u0;
    for k in 0..=n {
        let t = k as f64 * dt_s;
        let mut xd = *x_ref;
        xd[ix::X] += x_ref[ix::VX] * t;
        xd[ix::Y] += x_ref[ix::VY] * t;
        xd[ix::Z] += x_ref[ix::VZ] * t;
        let x = *v.state();
        let _ = ctrl.compute(&x, &xd, &mut u);
        run.t_s.push(t);
        run.x.push(x);
        run.x_d.push(xd);
        if k == n {
            run.u.push(*v.applied_input());
            run.saturated.push(false);
            break;
        }
        let st = v.step(&u, dt_s);
        run.u.push(*v.applied_input());
        run.saturated.push(st.position_limited.iter().any(|&b| b));
        if st.non_finite {
            break;
        }
    }
    Ok(run)
}

#[cfg(test)]
#[path = "sim_tests.rs"]
mod tests;
