//! The [`Controller`] trait: what fills the controller box (SPEC §6), whichever
//! implementation the flight names — `amtc` ([`ModeTransitionController`]), `switched`
//! ([`SwitchedController`]), `gain-scheduled` ([`GainScheduledController`]) and
//! `hover-lqr` ([`HoverLqr`]).
//!
//! One output ([`ControllerOutput`]) for all of them; the controller box
//! (`flight::ControllerBox`) only delegates through this trait.
//!
//! **State, not parameters.** A controller separates its design (gains, trims, memberships,
//! ACM premises: fixed for the flight) from its mutable state (the last mode flown, the
//! manager's selection, counters, the adapted ACM consequents). [`Controller::save_state`]
//! captures only the latter, as a small implementation-defined value; the design is rebuilt
//! from the flight's configuration by name (`flight::ControllerCatalog`). So a snapshot of the
//! controller box restores across a controller swap and never carries the gains.
//!
//! **A new controller** is one file here (the type and its `impl Controller`) and one line
//! in the name → constructor table `CONTROLLER_TABLE` in `flight/config.rs`.

use std::any::Any;

use crate::control::{
    ControlStatus, GainScheduledController, HoverLqr, Integrator, ModeTransitionController,
    MtcState, MtcStatus, SwitchedController,
};
use crate::error::{AmtcError, Result};
use crate::state::{Input, State};

/// What one control step produced.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControllerOutput {
    /// The actuator command.
    pub u: Input,
    /// Mode code (modes `0..n`, then the transitions, see `control::transition`): the mode
    /// whose controller ran, or the transition being blended.
    pub code: usize,
    /// Blending gain of the transition's later mode; NaN when nothing is blended.
    pub alpha: f64,
    /// `NonFinite` when the state, set point or result was not finite (`u` is then a trim).
    pub status: ControlStatus,
}

/// What became of an ACM update offered to a controller ([`Controller::apply_acm_update`]).
#[derive(Debug)]
pub enum AcmUpdateOutcome {
    /// The consequents were replaced.
    Applied,
    /// This controller has no ACMs: the update does not concern it.
    Ignored,
    /// No transition has this pair index.
    UnknownTransition,
    /// The transition has no ACM.
    NoAcm,
    /// The ACM refused the consequents (wrong length, non-finite); it is unchanged.
    Refused(AmtcError),
}

/// A controller that can fly in the controller box.
///
/// Every method called while flying (`compute`, `apply_acm_update`) must not allocate or
/// panic: problems are returned in the status. `save_state`/`load_state` run between ticks.
pub trait Controller: Any + Send {
    /// One control step: the command for state `x` and set point `x_d` (NED).
    fn compute(&mut self, x: &State, x_d: &State) -> ControllerOutput;

    /// Offer new consequents `theta` for the ACM of transition `pair` (pair index, see
    /// [`crate::control::pair_index`]). Default: [`AcmUpdateOutcome::Ignored`].
    /// `residual` is the adaptation's bounded residual for that transition (SPEC §7 step 8).
    fn apply_acm_update(
        &mut self,
        pair: usize,
        theta: &[f64],
        residual: &Input,
    ) -> AcmUpdateOutcome {
        let _ = (pair, theta, residual);
        AcmUpdateOutcome::Ignored
    }

    /// A copy of the mutable state only (none of the design).
    fn save_state(&self) -> Box<dyn Any + Send>;

    /// Put back a state from [`Controller::save_state`] of an implementation of the same type
    /// built from the same modes and transitions (its gains may differ).
    ///
    /// # Errors
    /// [`AmtcError::Config`] when the state is of another type or does not fit; the
    /// controller is then unchanged.
    fn load_state(&mut self, state: &dyn Any) -> Result<()>;
}

/// A controller's saved state: its own, plus the integrator ξ of SPEC §6 (integral action)
/// and, for amtc, the adaptation's residual per transition — both mutable state.
pub struct Saved<S> {
    /// The implementation's own state.
    pub inner: S,
    /// The integrator (ξ, its hold count and its small settings), when integral action is on.
    pub integrator: Option<Integrator>,
    /// amtc: the residual per transition (pair order); empty otherwise.
    pub residual: Vec<Input>,
}

fn saved<S: Send + 'static>(
    inner: S,
    integrator: Option<&Integrator>,
    residual: Vec<Input>,
) -> Box<dyn Any + Send> {
    Box::new(Saved {
        inner,
        integrator: integrator.cloned(),
        residual,
    })
}

fn wrong_state(which: &str) -> AmtcError {
    AmtcError::config(
        "snapshot",
        "controller",
        which,
        "state was taken from another controller type",
    )
}

impl Controller for HoverLqr {
    fn compute(&mut self, x: &State, x_d: &State) -> ControllerOutput {
        let mut u = Input::zeros();
        let status = HoverLqr::compute(self, x, x_d, &mut u);
        ControllerOutput {
            u,
            code: 0,
            alpha: f64::NAN,
            status,
        }
    }
    /// Stateless: the state is `()`.
    fn save_state(&self) -> Box<dyn Any + Send> {
        saved((), self.integrator.as_ref(), Vec::new())
    }
    fn load_state(&mut self, state: &dyn Any) -> Result<()> {
        let s = state
            .downcast_ref::<Saved<()>>()
            .ok_or_else(|| wrong_state("hover-lqr"))?;
        self.integrator.clone_from(&s.integrator);
        Ok(())
    }
}

/// State of a [`SwitchedController`]: the mode flown at the last step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SwitchedState {
    /// Mode index.
    pub last_mode: usize,
}

impl Controller for SwitchedController {
    fn compute(&mut self, x: &State, x_d: &State) -> ControllerOutput {
        let mut u = Input::zeros();
        let (code, status) = SwitchedController::compute(self, x, x_d, &mut u);
        ControllerOutput {
            u,
            code,
            alpha: f64::NAN,
            status,
        }
    }
    fn save_state(&self) -> Box<dyn Any + Send> {
        saved(
            SwitchedState {
                last_mode: self.last_mode(),
            },
            self.integrator(),
            Vec::new(),
        )
    }
    fn load_state(&mut self, state: &dyn Any) -> Result<()> {
        let s = state
            .downcast_ref::<Saved<SwitchedState>>()
            .ok_or_else(|| wrong_state("switched"))?;
        self.set_last_mode(s.inner.last_mode)?;
        if let Some(i) = &s.integrator {
            self.set_integrator(i.clone());
        }
        Ok(())
    }
}

impl Controller for GainScheduledController {
    fn compute(&mut self, x: &State, x_d: &State) -> ControllerOutput {
        let mut u = Input::zeros();
        let (code, status) = GainScheduledController::compute(self, x, x_d, &mut u);
        ControllerOutput {
            u,
            code,
            alpha: f64::NAN,
            status,
        }
    }
    /// Stateless (the schedule is a function of the state): the state is `()`.
    fn save_state(&self) -> Box<dyn Any + Send> {
        saved((), self.integrator(), Vec::new())
    }
    fn load_state(&mut self, state: &dyn Any) -> Result<()> {
        let s = state
            .downcast_ref::<Saved<()>>()
            .ok_or_else(|| wrong_state("gain-scheduled"))?;
        if let Some(i) = &s.integrator {
            self.set_integrator(i.clone());
        }
        Ok(())
    }
}

impl Controller for ModeTransitionController {
    fn compute(&mut self, x: &State, x_d: &State) -> ControllerOutput {
        let mut u = Input::zeros();
        let out = ModeTransitionController::compute(self, x, x_d, &mut u);
        let status = match out.status {
            MtcStatus::NonFinite => ControlStatus::NonFinite,
            _ => ControlStatus::Ok,
        };
        ControllerOutput {
            u,
            code: out.code,
            alpha: out.alpha,
            status,
        }
    }

    fn apply_acm_update(
        &mut self,
        pair: usize,
        theta: &[f64],
        residual: &Input,
    ) -> AcmUpdateOutcome {
        let Some((i, j)) = pair_of_index(self.n_modes(), pair) else {
            return AcmUpdateOutcome::UnknownTransition;
        };
        let outcome = match self.acm_mut(i, j) {
            Some(acm) => match acm.set_consequents(theta) {
                Ok(()) => AcmUpdateOutcome::Applied,
                Err(e) => AcmUpdateOutcome::Refused(e),
            },
            None => return AcmUpdateOutcome::NoAcm,
        };
        self.set_residual(i, j, residual);
        outcome
    }

    fn save_state(&self) -> Box<dyn Any + Send> {
        let n = self.n_modes();
        let mut residual = Vec::new();
        for i in 0..n {
            for j in (i + 1)..n {
                residual.push(self.residual(i, j).copied().unwrap_or_else(Input::zeros));
            }
        }
        saved(self.state(), self.integrator(), residual)
    }
    fn load_state(&mut self, state: &dyn Any) -> Result<()> {
        let s = state
            .downcast_ref::<Saved<MtcState>>()
            .ok_or_else(|| wrong_state("amtc"))?;
        self.set_state(&s.inner)?;
        if let Some(i) = &s.integrator {
            self.set_integrator(i.clone());
        }
        let n = self.n_modes();
        let mut k = 0;
        for i in 0..n {
            for j in (i + 1)..n {
                if let Some(r) = s.residual.get(k) {
                    self.set_residual(i, j, r);
                }
                k += 1;
            }
        }
        Ok(())
    }
}

/// The transition `(i, j)`, `i < j`, of pair index `p` among `n` modes (inverse of
/// [`crate::control::pair_index`]).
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
