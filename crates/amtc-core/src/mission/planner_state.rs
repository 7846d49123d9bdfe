//! The planner's mutable state ([`PlannerState`]): the queue, the task in progress, the
//! progress counters and ids — what a snapshot holds and what a restarted planner resumes
//! from (issue 12 item 3). Not in it: the geofence, its centre and the failure policy (the
//! flight's configuration), the event log (drained each firing).

use serde::{Deserialize, Serialize};

use super::*;

/// A queued task and the context where it ends.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct QueuedTask {
    /// The task.
    pub task: Task,
    /// Where it ends (the next command is expanded from there).
    pub end: TailContext,
}

/// The mission planner's mutable state (see the module docs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlannerState {
    /// Tasks not yet sent, in order.
    pub queue: Vec<QueuedTask>,
    /// The task sent and not yet answered.
    pub current: Option<QueuedTask>,
    /// End of the most recently sent task (the start before any).
    pub head_ctx: TailContext,
    /// Id of the next task made.
    pub next_id: u32,
    /// Index of the next mission command.
    pub next_command_index: u32,
    /// Task counts.
    pub counts: TaskCounts,
    /// (id of the last retry task sent, its retry number).
    pub retry: Option<(u32, u32)>,
    /// Time of the last call, s (event stamps).
    pub last_t_s: f64,
}

impl PlannerState {
    /// Move every time in the state by `dt_s`.
    pub fn shift_times(&mut self, dt_s: f64) {
        self.last_t_s += dt_s;
    }
}

fn q_out(q: &Queued) -> QueuedTask {
    QueuedTask {
        task: q.task.clone(),
        end: q.end,
    }
}

impl MissionPlanner {
    /// The mutable state only ([`PlannerState`]).
    pub fn save_state(&self) -> PlannerState {
        let p = &self.plan;
        PlannerState {
            queue: p.queue.iter().map(q_out).collect(),
            current: p.current.as_ref().map(q_out),
            head_ctx: p.head_ctx,
            next_id: p.next_id,
            next_command_index: p.next_command_index,
            counts: p.counts,
            retry: p.retry,
            last_t_s: self.last_t_s,
        }
    }

    /// Put back a state from [`MissionPlanner::save_state`] into a planner built from the
    /// flight's configuration (its geofence and policy stay). All or nothing.
    ///
    /// # Errors
    /// [`AmtcError::Config`] (source `snapshot`): a task id not below `next_id`, a
    /// non-finite value, or a task target outside this planner's geofence (the state of
    /// another mission); the planner is then unchanged.
    pub fn load_state(&mut self, s: &PlannerState) -> Result<()> {
        let fence = &self.plan.geofence;
        let centre = &self.plan.fence_center_ned_ft;
        let all = s.current.iter().chain(&s.queue);
        for (k, q) in all.enumerate() {
            let t = &q.task;
            let what = || format!("planner.tasks[{k}] (task {})", t.id);
            if t.id >= s.next_id {
                return Err(AmtcError::config(
                    "snapshot",
                    what(),
                    t.id,
                    format!("ids must be below next_id {}", s.next_id),
                ));
            }
            let finite = t.target_pos_ned_ft.iter().all(|v| v.is_finite())
                && t.duration_s.is_finite()
                && q.end.pos_ned_ft.iter().all(|v| v.is_finite());
            if !finite {
                return Err(AmtcError::config(
                    "snapshot",
                    what(),
                    "non-finite",
                    "task targets and durations must be finite",
                ));
            }
            if let Some(why) = fence.violation(centre, &t.target_pos_ned_ft) {
                return Err(AmtcError::config(
                    "snapshot",
                    what(),
                    format!("{:?}", t.target_pos_ned_ft.as_slice()),
                    format!("the target {why} (the state of another mission)"),
                ));
            }
        }
        if !(s.last_t_s.is_finite() && s.head_ctx.pos_ned_ft.iter().all(|v| v.is_finite())) {
            return Err(AmtcError::config(
                "snapshot",
                "planner.last_t_s",
                s.last_t_s,
                "must be finite",
            ));
        }
        let q_in = |q: &QueuedTask| Queued {
            task: q.task.clone(),
            end: q.end,
        };
        let p = &mut self.plan;
        p.queue = s.queue.iter().map(q_in).collect();
        p.current = s.current.as_ref().map(q_in);
        p.head_ctx = s.head_ctx;
        p.next_id = s.next_id;
        p.next_command_index = s.next_command_index;
        p.counts = s.counts;
        p.retry = s.retry;
        self.last_t_s = s.last_t_s;
        self.events.clear();
        Ok(())
    }
}
