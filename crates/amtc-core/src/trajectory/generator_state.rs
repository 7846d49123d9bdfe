//! The trajectory generator's mutable state ([`GeneratorState`]): the profile of the task
//! being flown (its path grid and speed profile, computed when the task started), the plan
//! (start time, extrapolation, heading), the task in progress and a pending status. Not in
//! it: the configuration (limits, tolerances) and the trim schedule — restored into a
//! generator of another configuration, that configuration's tolerances apply from then on.

use super::*;

/// The trajectory generator's mutable state (see the module docs).
#[derive(Debug, Clone)]
pub struct GeneratorState {
    path: PathProfile,
    plan: Plan,
    active: Option<ActiveTask>,
    pending: Option<TaskStatus>,
    has_setpoint: bool,
}

impl GeneratorState {
    /// Number of `f64` values of the profile held (the path grid and its tables).
    pub fn profile_len(&self) -> usize {
        let p = &self.path;
        p.table_s.len()
            + p.s.len()
            + p.u.len()
            + p.v.len()
            + p.t.len()
            + p.cap.len()
            + p.kappa_seg.len()
            + p.tz_seg.len()
            + p.ig.len()
            + p.i2g.len()
    }

    /// Id of the task in progress, if any.
    pub fn task_id(&self) -> Option<u32> {
        self.active.map(|a| a.id)
    }
}

impl TrajectoryGenerator {
    /// The mutable state only ([`GeneratorState`]).
    pub fn save_state(&self) -> GeneratorState {
        GeneratorState {
            path: self.path.clone(),
            plan: self.plan,
            active: self.active,
            pending: self.pending,
            has_setpoint: self.has_setpoint,
        }
    }

    /// Put back a state from [`TrajectoryGenerator::save_state`] (the configuration and
    /// trim schedule stay; the profile's buffers are reused where they are large enough).
    pub fn load_state(&mut self, s: &GeneratorState) {
        self.path.clone_from(&s.path);
        self.plan = s.plan;
        self.active = s.active;
        self.pending = s.pending;
        self.has_setpoint = s.has_setpoint;
    }
}
