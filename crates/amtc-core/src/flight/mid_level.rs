//! MidLevel: the trajectory generator (SPEC §5) as a runtime component.

use super::*;

/// The trajectory generator box (SPEC §5). Inputs: `state` (13), `task` ([`TaskMsg`]),
/// `link` ([`LinkMsg`]: the vehicle link's failsafe; see [`MidLevel::step`]).
/// Outputs: `setpoint` (13), `task_status` ([`StatusMsg`]), `task_id` (1, −1 when idle),
/// `preview` (`(N+1)·13`: the set points `x_d(k), x_d(k+1), …, x_d(k+N)` one control
/// period apart, flattened row by row — the adaptation mechanism's horizon, SPEC §5, §7).
///
/// The preview is incremental: entry `j` is the set point at base tick
/// `tick + j·period_ticks`, sampled at `(tick + j·period_ticks)·base_dt_s` — the time the
/// step at that tick will have — so one step later every entry but the last is already
/// known, bit for bit, and only the new end of the horizon is sampled. Any new plan (a
/// task started, a reset) drops what is kept.
#[derive(Clone)]
pub struct MidLevel {
    pub(crate) generator: TrajectoryGenerator,
    pub(crate) x0: State,
    pub(crate) period_ticks: u32,
    pub(crate) outputs: Vec<PortSpec>,
    pub(crate) preview: Vec<State>,
    /// Base tick of `preview[0]`, when `preview` holds the present plan's set points.
    pub(crate) preview_tick: Option<u64>,
    /// Whether anything reads the preview (the adaptation mechanism): computing it costs
    /// N + 1 set-point evaluations per step, so it is skipped when nothing does.
    pub(crate) publish_preview: bool,
    pub(crate) last_task_seq: u64,
    pub(crate) status_seq: u64,
    /// The last task ended in success (so the next one may chain from the set point).
    pub(crate) last_succeeded: bool,
    /// The last task started (re-planned from the actual state after a link hold).
    pub(crate) task: Option<Task>,
    /// The vehicle link flies its own hold: the generator's progress is held.
    pub(crate) link_hold: bool,
    /// The host skipped steps (a pause): plan the running task again from the actual
    /// state at the next step, as after a link hold.
    pub(crate) resync: bool,
    /// Idle longer than this with a moving set point brakes it to a hover, s
    /// ([`MidLevel::with_idle_brake_after`]).
    pub(crate) idle_brake_after_s: f64,
    /// The idle braking's deceleration floor, ft/s² (the vehicle link failsafe's).
    pub(crate) idle_brake_accel_ft_s2: f64,
    /// Since when the generator has had no task (`None` while one runs).
    pub(crate) idle_since_s: Option<f64>,
    /// The idle set point has been braked (or needed no braking) in this idle period.
    pub(crate) idle_braked: bool,
    /// Steps whose set point was the kept preview entry (not sampled again): a measure,
    /// not state (tests check that the reuse happens).
    pub(crate) setpoints_from_preview: u64,
}

/// The task id of the mid level's own braking path when no task comes (never one of the
/// planner's; its status goes nowhere).
pub const IDLE_BRAKE_TASK_ID: u32 = u32::MAX - 1;
/// Default idle time after which a moving set point brakes, s.
pub const DEFAULT_IDLE_BRAKE_AFTER_S: f64 = 0.5;

pub(crate) static ML_IN: [PortSpec; 3] = [
    PortSpec::new("state", NX),
    PortSpec::new("task", TaskMsg::SIZE),
    PortSpec::new("link", LinkMsg::SIZE),
];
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
            preview_tick: None,
            publish_preview,
            last_task_seq: 0,
            status_seq: 0,
            last_succeeded: true,
            task: None,
            link_hold: false,
            resync: false,
            idle_brake_after_s: DEFAULT_IDLE_BRAKE_AFTER_S,
            idle_brake_accel_ft_s2: 3.0,
            idle_since_s: None,
            idle_braked: false,
            setpoints_from_preview: 0,
        }
    }

    /// After a task ends the set point moves on at the task's end velocity (bumpless
    /// chaining into the next task, which the planner sends within one of its periods).
    /// When no task has come for `seconds` (the planner restarting) the set point brakes
    /// to a hover instead of flying on — past the next waypoint, whose path would then
    /// turn the set point round at speed — at the last task's acceleration limit or
    /// `accel_ft_s2`, whichever is larger (a stop, not a manoeuvre of the mission).
    pub fn with_idle_brake_after(mut self, seconds: f64, accel_ft_s2: f64) -> Self {
        self.idle_brake_after_s = seconds;
        self.idle_brake_accel_ft_s2 = accel_ft_s2;
        self
    }

    /// Idle for [`MidLevel::idle_brake_after_s`] with a moving set point: brake it along
    /// its velocity to a hover at the last task's acceleration limit, jerk-limited,
    /// continuing from the set point itself (no step). A rare event.
    pub(crate) fn brake_idle(&mut self, ctx: &mut StepContext<'_>, t: f64) {
        self.idle_braked = true;
        let mut now = [State::zeros()];
        self.generator.preview(t, 0.0, &mut now);
        let xd = now[0];
        let v = Vec3::new(xd[ix::VX], xd[ix::VY], xd[ix::VZ]);
        let speed = v.norm();
        if !(speed > 1.0 && all_finite(&xd)) {
            return;
        }
        let a = self
            .task
            .as_ref()
            .map_or(0.0, |k| k.max_accel_ft_s2)
            .max(self.idle_brake_accel_ft_s2)
            .clamp(0.5, 20.0);
        // The failsafe's stopping distance: at the deceleration, plus the jerk window's
        // ramp-in and a margin.
        let d = speed * speed / (2.0 * a) * 1.2 + speed * self.generator.config().jerk_window_s;
        let dir = v / speed;
        let p = Vec3::new(xd[ix::X], xd[ix::Y], xd[ix::Z]);
        let brake = Task {
            id: IDLE_BRAKE_TASK_ID,
            command_index: u32::MAX,
            kind: TaskKind::Goto,
            duration_s: d / speed,
            target_pos_ned_ft: p + dir * d,
            target_dir_ned: dir,
            target_heading_rad: None,
            heading_mode: HeadingMode::Absolute,
            target_speed_ft_s: 0.0,
            cruise_speed_ft_s: speed,
            max_speed_ft_s: speed,
            max_accel_ft_s2: a,
            max_climb_ft_s: None,
        };
        self.preview_tick = None;
        let what = match self.generator.start_task(&brake, &xd, t) {
            Ok(()) => format!(
                "no task for {:.2} s with the set point at {speed:.1} ft/s: braking to a hover at ({:.1}, {:.1}, {:.1}) ft",
                t - self.idle_since_s.unwrap_or(t),
                brake.target_pos_ned_ft.x,
                brake.target_pos_ned_ft.y,
                brake.target_pos_ned_ft.z
            ),
            Err(e) => {
                let _ = self.generator.reset(&xd, t);
                format!("no task: braking path refused ({e}); hovering at the set point")
            }
        };
        ctx.emit(EventKind::Reconfig, what);
    }

    /// While the vehicle link flies its own hold ([`LinkMsg`] phase "holding"): the
    /// generator does not step (the running task's progress is held, no status), and the
    /// set point and the whole preview are the link's hold set point (the actual state if
    /// the message carries none), so a controller that comes back tracks what the link
    /// flies. Returns the set point.
    pub(crate) fn hold_for_link(
        &mut self,
        ctx: &mut StepContext<'_>,
        x: &State,
        hold: Option<State>,
        outputs: &mut Outputs<'_>,
    ) -> State {
        if !self.link_hold {
            self.link_hold = true;
            let what = self
                .generator
                .current_task_id()
                .map_or_else(|| "idle".to_string(), |i| format!("task {i}"));
            ctx.emit(
                EventKind::Reconfig,
                format!(
                    "link failsafe holding: {what} held, the set point follows the link's hold"
                ),
            );
        }
        let xd = hold.unwrap_or(*x);
        self.preview_tick = None;
        if self.publish_preview {
            let out = outputs.get_mut(3);
            for chunk in out.chunks_exact_mut(NX) {
                chunk.copy_from_slice(xd.as_slice());
            }
        }
        xd
    }

    /// The link handed back (or is handing back) after its hold: the running task is
    /// planned again from the actual state (position, velocity: SPEC §5's re-plan from
    /// any state), so it continues from where the vehicle is; idle, the generator hovers
    /// where the vehicle is.
    pub(crate) fn resume_after_link_hold(&mut self, ctx: &mut StepContext<'_>, x: &State, t: f64) {
        self.resume_from_actual(ctx, x, t, "link handed back");
    }

    /// Plan the running task again from the actual state (after a link hold, or after
    /// the host skipped steps: the vehicle flew the controller's braking hold meanwhile,
    /// so the plan's own progress no longer says where it is). `why` heads the event.
    pub(crate) fn resume_from_actual(
        &mut self,
        ctx: &mut StepContext<'_>,
        x: &State,
        t: f64,
        why: &str,
    ) {
        self.link_hold = false;
        self.resync = false;
        self.preview_tick = None;
        let running = self.generator.current_task_id();
        let msg = match (&self.task, running) {
            (Some(task), Some(id)) if task.id == id => {
                let task = task.clone();
                match self.generator.start_task(&task, x, t) {
                    Ok(()) => format!("{why}: task {id} planned again from the actual state"),
                    Err(e) => format!("{why}: task {id} cannot be flown: {e}"),
                }
            }
            _ => {
                let _ = self.generator.reset(x, t);
                format!("{why}: hovering where the vehicle is")
            }
        };
        ctx.emit(EventKind::Reconfig, msg);
    }

    /// Fill the preview for the step at `tick` (see the type's docs): keep the entries the
    /// last preview of the same plan already holds, sample the rest.
    pub(crate) fn publish_preview(&mut self, tick: u64, base_dt_s: f64, outputs: &mut Outputs<'_>) {
        if !self.publish_preview {
            return;
        }
        let n = self.preview.len();
        let period = u64::from(self.period_ticks.max(1));
        let kept = match self.preview_tick {
            Some(t0) if tick >= t0 && (tick - t0).is_multiple_of(period) => {
                let shift = ((tick - t0) / period).min(n as u64) as usize;
                self.preview.rotate_left(shift);
                n - shift
            }
            _ => 0,
        };
        for j in kept..n {
            let t_j = (tick + j as u64 * period) as f64 * base_dt_s;
            self.generator
                .preview(t_j, 0.0, std::slice::from_mut(&mut self.preview[j]));
        }
        self.preview_tick = Some(tick);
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
    pub(crate) fn path_start(&self, x: &State, abort: bool, t_s: f64) -> State {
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
            for i in [
                ix::X,
                ix::Y,
                ix::Z,
                ix::PSI,
                ix::VX,
                ix::VY,
                ix::VZ,
                ix::PSI_DOT,
            ] {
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
        "trajectory_generator"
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
        self.preview_tick = None;
        self.generator.reset(&self.x0, 0.0)?;
        let mut xd = State::zeros();
        self.generator.step(0.0, &self.x0, &mut xd);
        let _ = outputs.set_vector(0, &xd);
        let _ = outputs.set_scalar(2, -1.0);
        self.publish_preview(0, ctx.base_dt_s, outputs);
        Ok(())
    }

    fn step(
        &mut self,
        ctx: &mut StepContext<'_>,
        inputs: &Inputs<'_>,
        outputs: &mut Outputs<'_>,
    ) -> ComponentStatus {
        let Some(x) = inputs.vector::<NX>(0) else {
            return ComponentStatus::Fault(1);
        };
        let t = ctx.time_s;
        let msg = inputs.get(1);
        if msg.len() >= TaskMsg::SIZE
            && msg[0] >= 1.0
            && msg[0].is_finite()
            && msg[0] as u64 != self.last_task_seq
        {
            self.last_task_seq = msg[0] as u64;
            // A new plan: nothing of the last preview holds.
            self.preview_tick = None;
            if msg[3] == 3.0 {
                // "Replace now" with nothing to fly: drop the task, hover where the vehicle is.
                let _ = self.generator.reset(&x, t);
            } else {
                match TaskMsg::decode(msg) {
                    Some((_, task, abort)) => {
                        let start = self.path_start(&x, abort, t);
                        if let Err(e) = self.generator.start_task(&task, &start, t) {
                            ctx.emit(
                                EventKind::Warning,
                                format!("task {} cannot be flown: {e}", task.id),
                            );
                        }
                        self.task = Some(task);
                        self.idle_since_s = None;
                        self.idle_braked = false;
                    }
                    None => ctx.emit(EventKind::Warning, "malformed task message dropped"),
                }
            }
        }
        let (link_phase, link_xd) = LinkMsg::decode(inputs.get(2));
        if link_phase == FailsafePhase::Holding {
            let xd = self.hold_for_link(ctx, &x, link_xd, outputs);
            let _ = outputs.set_vector(0, &xd);
            let id = self
                .generator
                .current_task_id()
                .map(|i| i as f64)
                .unwrap_or(-1.0);
            let _ = outputs.set_scalar(2, id);
            return if all_finite(&xd) {
                ComponentStatus::Ok
            } else {
                ComponentStatus::Fault(2)
            };
        }
        if self.link_hold {
            self.resume_after_link_hold(ctx, &x, t);
        } else if self.resync {
            self.resume_from_actual(ctx, &x, t, "resynchronised after a pause");
        }
        match self.generator.current_task_id() {
            None | Some(IDLE_BRAKE_TASK_ID) => {
                let since = *self.idle_since_s.get_or_insert(t);
                if !self.idle_braked && t - since >= self.idle_brake_after_s {
                    self.brake_idle(ctx, t);
                }
            }
            Some(_) => {
                self.idle_since_s = None;
                self.idle_braked = false;
            }
        }
        // This step's set point is entry `j` of the kept preview when that was taken
        // under the present plan for a tick `j` periods back and this step's time is its
        // tick's (bit for bit what `step` would sample): then it is not sampled again.
        let kept = self.preview_tick.and_then(|t0| {
            let p = u64::from(self.period_ticks.max(1));
            let on_grid = (ctx.tick as f64 * ctx.base_dt_s).to_bits() == t.to_bits();
            if !(on_grid && ctx.tick >= t0 && (ctx.tick - t0).is_multiple_of(p)) {
                return None;
            }
            self.preview.get(((ctx.tick - t0) / p) as usize).copied()
        });
        let mut xd = State::zeros();
        let status = match kept {
            Some(known) => match self.generator.step_with_setpoint(t, &x, &known) {
                Some(status) => {
                    xd = known;
                    self.setpoints_from_preview += 1;
                    status
                }
                None => self.generator.step(t, &x, &mut xd),
            },
            None => self.generator.step(t, &x, &mut xd),
        };
        if let Some(status) = status {
            // The mid level's own braking path reports to nobody.
            if status.task_id() != IDLE_BRAKE_TASK_ID {
                self.last_succeeded = matches!(status, TaskStatus::Success { .. });
                self.status_seq += 1;
                StatusMsg::encode(&status, self.status_seq, outputs.get_mut(1));
            }
        }
        // The step's own set point is preview entry 0 of this tick: if it is not the one
        // kept, the plan changed inside the generator (a first reset there), so resample.
        if self.preview_tick.is_some_and(|t0| {
            let p = u64::from(self.period_ticks.max(1));
            ctx.tick >= t0 && (ctx.tick - t0).is_multiple_of(p) && {
                let j = ((ctx.tick - t0) / p) as usize;
                j >= self.preview.len() || self.preview[j] != xd
            }
        }) {
            self.preview_tick = None;
        }
        let _ = outputs.set_vector(0, &xd);
        let id = self
            .generator
            .current_task_id()
            .filter(|i| *i != IDLE_BRAKE_TASK_ID)
            .map(|i| i as f64)
            .unwrap_or(-1.0);
        let _ = outputs.set_scalar(2, id);
        self.publish_preview(ctx.tick, ctx.base_dt_s, outputs);
        if all_finite(&xd) {
            ComponentStatus::Ok
        } else {
            ComponentStatus::Fault(2)
        }
    }

    /// The mutable state only ([`MidLevelState`]): the current profile and task, the
    /// message sequence numbers.
    fn snapshot(&self) -> Box<dyn Any + Send> {
        Box::new(self.save_state())
    }
    /// Puts the state back ([`MidLevel::load_state`]).
    fn restore(&mut self, s: &dyn Any) -> Result<()> {
        let Some(s) = s.downcast_ref::<MidLevelState>() else {
            return Err(AmtcError::config(
                "snapshot",
                "mid_level",
                "?",
                "snapshot was taken from a component of another type",
            ));
        };
        self.load_state(s);
        Ok(())
    }
}

/// The trajectory generator box's mutable state: the generator's current profile, plan and
/// task ([`crate::trajectory::GeneratorState`]) and the message bookkeeping. Not in it: the
/// generator's configuration and trim schedule, the start state, the preview's workspace.
#[derive(Debug, Clone)]
pub struct MidLevelState {
    /// The generator's profile, plan and task.
    pub generator: crate::trajectory::GeneratorState,
    /// Sequence number of the last task message read.
    pub last_task_seq: u64,
    /// Sequence number of the last status sent.
    pub status_seq: u64,
    /// The last task ended in success.
    pub last_succeeded: bool,
    /// The last task started.
    pub task: Option<Task>,
    /// The link's hold holds the generator's progress.
    pub link_hold: bool,
    /// Since when no task has run.
    pub idle_since_s: Option<f64>,
    /// The idle set point has been braked.
    pub idle_braked: bool,
}

impl MidLevel {
    /// The mutable state only ([`MidLevelState`]).
    pub fn save_state(&self) -> MidLevelState {
        MidLevelState {
            generator: self.generator.save_state(),
            last_task_seq: self.last_task_seq,
            status_seq: self.status_seq,
            last_succeeded: self.last_succeeded,
            task: self.task.clone(),
            link_hold: self.link_hold,
            idle_since_s: self.idle_since_s,
            idle_braked: self.idle_braked,
        }
    }

    /// Put back a state from [`MidLevel::save_state`] (the configuration stays).
    pub fn load_state(&mut self, s: &MidLevelState) {
        self.generator.load_state(&s.generator);
        self.last_task_seq = s.last_task_seq;
        self.status_seq = s.status_seq;
        self.last_succeeded = s.last_succeeded;
        self.task = s.task.clone();
        self.link_hold = s.link_hold;
        self.idle_since_s = s.idle_since_s;
        self.idle_braked = s.idle_braked;
    }
}
