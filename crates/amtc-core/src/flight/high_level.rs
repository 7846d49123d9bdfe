//! HighLevel: the mission planner (SPEC §4) as a runtime component.

use super::*;
use crate::mission::{Command, GotoHoverCmd, HoverCmd};

/// A re-plan scheduled at a time (a scenario event) or injected by a command.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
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
    pub(crate) planner: MissionPlanner,
    pub(crate) replans: Vec<ScheduledReplan>,
    pub(crate) next_replan: usize,
    pub(crate) period_ticks: u32,
    pub(crate) task_seq: u64,
    pub(crate) last_status_seq: u64,
    pub(crate) abort_pending: bool,
    /// Safety functions: the breach check and its action ([`crate::flight::safety`]).
    pub(crate) safety: SafetyConfig,
    pub(crate) fence_center: Vec3,
    /// Limits of the safety action's paths (the mission's first section).
    pub(crate) safety_limits: crate::mission::Limits,
    /// The first breach and the action taken (`None`: no breach yet).
    pub(crate) breach: Option<String>,
}

pub(crate) static HL_IN: [PortSpec; 2] = [
    PortSpec::new("state", NX),
    PortSpec::new("task_status", StatusMsg::SIZE),
];
pub(crate) static HL_OUT: [PortSpec; 1] = [PortSpec::new("task", TaskMsg::SIZE)];

impl HighLevel {
    /// A planner box firing every `period_ticks`, with re-plans sorted by time.
    pub fn new(
        planner: MissionPlanner,
        mut replans: Vec<ScheduledReplan>,
        period_ticks: u32,
    ) -> Self {
        replans.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));
        HighLevel {
            planner,
            replans,
            next_replan: 0,
            period_ticks,
            task_seq: 0,
            last_status_seq: 0,
            abort_pending: false,
            safety: SafetyConfig::default(),
            fence_center: Vec3::zeros(),
            safety_limits: crate::mission::Limits {
                max_speed_ft_s: 10.0,
                max_accel_ft_s2: 3.0,
                max_climb_ft_s: None,
            },
            breach: None,
        }
    }

    /// The safety functions to apply: `safety`, the fence centred on `fence_center`, the
    /// action's paths flown within `limits`.
    pub fn with_safety(
        mut self,
        safety: SafetyConfig,
        fence_center: Vec3,
        limits: crate::mission::Limits,
    ) -> Self {
        self.safety = safety;
        self.fence_center = fence_center;
        self.safety_limits = limits;
        self
    }

    /// The first breach of the flight and the action taken, if any.
    pub fn breach(&self) -> Option<&str> {
        self.breach.as_deref()
    }

    /// Why the flight ends without completing although the planner is done: a breach
    /// whose action (anything but `warn`) ended the mission — `safety: <breach>; flight
    /// ended`. `None` while tasks remain or without such a breach. The in-process flight
    /// and the distributed one (the high level's host) give this one reason.
    pub fn safety_end_reason(&self) -> Option<String> {
        if !self.planner.is_done() || self.safety.breach_action == BreachAction::Warn {
            return None;
        }
        self.breach().map(|b| format!("safety: {b}; flight ended"))
    }

    /// The breach check on state `x` at `t_s`; the first breach applies the action
    /// (a rare event: it allocates). Returns the event text.
    fn check_breach(&mut self, x: &State, t_s: f64) -> Option<String> {
        if self.breach.is_some() {
            return None;
        }
        let fence = *self.planner.geofence();
        let why = self
            .safety
            .breach(&fence, &self.fence_center, x.as_slice())?;
        let action = self.safety.breach_action;
        let m = self.safety.fence_margin_ft;
        let p = Vec3::new(x[ix::X], x[ix::Y], x[ix::Z]);
        // The nearest point inside the fence, `m` inside its edges.
        let inside = |q: Vec3| -> Vec3 {
            let mut r = q;
            let (dx, dy) = (q.x - self.fence_center.x, q.y - self.fence_center.y);
            let rad = dx.hypot(dy);
            let lim = (fence.radius_ft - m).max(0.0);
            if rad > lim && rad > 0.0 {
                r.x = self.fence_center.x + dx * lim / rad;
                r.y = self.fence_center.y + dy * lim / rad;
            }
            let (lo, hi) = (fence.min_altitude_ft + m, fence.max_altitude_ft - m);
            let alt = (-q.z).max(lo.min(hi)).min(hi.max(lo));
            r.z = -alt;
            r
        };
        let lim = self.safety_limits;
        // NaN-safe (a validated section's speed is finite and positive).
        let speed = if lim.max_speed_ft_s > 20.0 {
            20.0
        } else if lim.max_speed_ft_s > 1.0 {
            lim.max_speed_ft_s
        } else {
            1.0
        };
        let goto_hover = |to: Vec3, speed: f64, hover_s: f64| {
            Command::GotoHover(GotoHoverCmd {
                position_ned_ft: [to.x, to.y, to.z],
                speed_ft_s: Some(speed),
                heading_deg: None,
                heading_mode: None,
                hover_s: Some(hover_s),
            })
        };
        let (what, section) = match action {
            BreachAction::Warn => {
                self.breach = Some(format!("{why} (breach_action warn: flying on)"));
                return Some(format!("safety: {why}; breach_action warn: flying on"));
            }
            BreachAction::Hold => {
                let to = inside(p);
                // Inside the fence already (a predicted ground contact): hover where it is.
                let cmd = if (to - p).norm() < 1.0 {
                    Command::Hover(HoverCmd {
                        duration_s: self.safety.hold_s,
                        heading_deg: None,
                    })
                } else {
                    goto_hover(to, speed, self.safety.hold_s)
                };
                (
                    format!(
                        "hold at ({:.1}, {:.1}, {:.1}) ft for {} s",
                        to.x, to.y, to.z, self.safety.hold_s
                    ),
                    Section {
                        limits: lim,
                        commands: vec![cmd],
                    },
                )
            }
            BreachAction::ReturnToStart => {
                let to = inside(self.fence_center);
                (
                    format!(
                        "return to the start ({:.1}, {:.1}, {:.1}) ft",
                        to.x, to.y, to.z
                    ),
                    Section {
                        limits: lim,
                        commands: vec![goto_hover(to, speed, self.safety.hold_s)],
                    },
                )
            }
            BreachAction::Land => {
                let v = self.safety.touchdown_speed_ft_s;
                // Aim 1 ft below the ground so the set point meets the ground moving.
                let to = Vec3::new(p.x, p.y, 1.0);
                (
                    format!("land at ({:.1}, {:.1}) ft at {v} ft/s", to.x, to.y),
                    Section {
                        limits: crate::mission::Limits {
                            max_speed_ft_s: lim.max_speed_ft_s.max(v),
                            max_accel_ft_s2: lim.max_accel_ft_s2,
                            max_climb_ft_s: Some(v),
                        },
                        commands: vec![goto_hover(to, v, 1.0e5)],
                    },
                )
            }
        };
        let text = match self
            .planner
            .safety_replace(std::slice::from_ref(&section), x, t_s)
        {
            Ok(effect) => {
                if effect.abort_current {
                    self.abort_pending = true;
                }
                format!("safety: {why}; breach_action {}: {what}", action.as_str())
            }
            Err(e) => format!(
                "safety: {why}; breach_action {} could not be planned ({e}): flying on",
                action.as_str()
            ),
        };
        self.breach = Some(format!("{why} (breach_action {}: {what})", action.as_str()));
        Some(text)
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

    pub(crate) fn forward_events(&mut self, ctx: &mut StepContext<'_>) {
        for ev in self.planner.drain_events() {
            ctx.emit(EventKind::Task, planner_event_text(&ev));
        }
    }
}

/// One sentence for a planner event (see [`crate::event_text`]).
pub(crate) fn planner_event_text(ev: &PlannerEvent) -> String {
    crate::event_text::PlannerSentence(ev).to_string()
}

impl Component for HighLevel {
    fn kind(&self) -> &'static str {
        "mission_planner"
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
        if let Some(text) = self.check_breach(&x, t) {
            ctx.emit(EventKind::Fault, text);
        }
        // Scheduled re-plans whose time has come (SPEC §4 run-time changes).
        while self.next_replan < self.replans.len()
            && self.replans[self.next_replan].at_s <= t + 1e-9
        {
            let r = &self.replans[self.next_replan];
            if self.breach.is_some() && self.safety.breach_action != BreachAction::Warn {
                ctx.emit(
                    EventKind::Warning,
                    "replan refused, queue unchanged: a safety action is in force",
                );
                self.next_replan += 1;
                continue;
            }
            match self.planner.replan(r.how, &r.sections, &x, t) {
                Ok(effect) => {
                    if effect.abort_current {
                        self.abort_pending = true;
                    }
                }
                Err(e) => ctx.emit(
                    EventKind::Warning,
                    format!("replan rejected, queue unchanged: {e}"),
                ),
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

    /// The mutable state only ([`HighLevelState`]): queue, progress, pending re-plans.
    fn snapshot(&self) -> Box<dyn Any + Send> {
        Box::new(self.save_state())
    }
    /// Puts the state back ([`HighLevel::load_state`]); on error nothing changes.
    fn restore(&mut self, s: &dyn Any) -> Result<()> {
        let Some(s) = s.downcast_ref::<HighLevelState>() else {
            return Err(AmtcError::config(
                "snapshot",
                "high_level",
                "?",
                "snapshot was taken from a component of another type",
            ));
        };
        self.load_state(s)
    }
}

/// The planner box's mutable state: the planner's queue and progress
/// ([`crate::mission::PlannerState`]), the re-plans not yet applied, and the message
/// sequence numbers. Not in it: the geofence, its centre and the failure policy (the
/// flight's configuration).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HighLevelState {
    /// Queue, current task, counts, ids.
    pub planner: crate::mission::PlannerState,
    /// Re-plans still to apply (times in the box's clock).
    pub pending_replans: Vec<ScheduledReplan>,
    /// Sequence number of the last task message sent.
    pub task_seq: u64,
    /// Sequence number of the last task status read.
    pub last_status_seq: u64,
    /// A "replace now" waiting to be sent with the next task.
    pub abort_pending: bool,
}

impl HighLevelState {
    /// Move every time in the state by `dt_s` (from one clock to another: a restarted
    /// process's clock starts at its join time).
    pub fn shift_times(&mut self, dt_s: f64) {
        for r in &mut self.pending_replans {
            r.at_s += dt_s;
        }
        self.planner.shift_times(dt_s);
    }
}

impl HighLevel {
    /// The mutable state only ([`HighLevelState`]).
    pub fn save_state(&self) -> HighLevelState {
        HighLevelState {
            planner: self.planner.save_state(),
            pending_replans: self.replans[self.next_replan..].to_vec(),
            task_seq: self.task_seq,
            last_status_seq: self.last_status_seq,
            abort_pending: self.abort_pending,
        }
    }

    /// Put back a state from [`HighLevel::save_state`] into a planner box built from the
    /// flight's configuration (its geofence and policy stay). All or nothing.
    ///
    /// # Errors
    /// [`AmtcError::Config`] (source `snapshot`) when the planner state does not fit
    /// ([`MissionPlanner::load_state`]); the box is then unchanged.
    pub fn load_state(&mut self, s: &HighLevelState) -> Result<()> {
        self.planner.load_state(&s.planner)?;
        self.replans = s.pending_replans.clone();
        self.next_replan = 0;
        self.task_seq = s.task_seq;
        self.last_status_seq = s.last_status_seq;
        self.abort_pending = s.abort_pending;
        Ok(())
    }

    /// What changes when the planner's state does (a task sent, a status read, a re-plan
    /// applied or queued): the component host persists the state when this changes.
    pub(crate) fn revision(&self) -> (u64, u64, usize, usize) {
        (
            self.task_seq,
            self.last_status_seq,
            self.next_replan,
            self.replans.len(),
        )
    }
}
