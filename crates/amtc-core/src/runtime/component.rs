//! The [`Component`] trait: ports, period, `step` from caller-owned buffers, and
//! snapshots of the component's mutable state.

use super::*;

/// A box of the control graph.
///
/// The scheduler owns time: a component never checks elapsed time itself; it is called
/// exactly at its sample instants, with `ctx.period_s` as its sample time.
pub trait Component: Any + Send {
    /// Type of the implementation, for error messages and logs (e.g. `"PdController"`).
    fn kind(&self) -> &'static str {
        std::any::type_name::<Self>()
    }

    /// What fills the component, for logs (e.g. the controller flying in a box whose
    /// [`Component::kind`] stays the same across swaps). Default: the kind.
    fn implementation(&self) -> &str {
        self.kind()
    }

    /// Input ports, in index order. Read once, at build time.
    fn inputs(&self) -> &[PortSpec];

    /// Output ports, in index order. Read once, at build time.
    fn outputs(&self) -> &[PortSpec];

    /// Period in base-clock ticks (≥ 1). Read once, at build time.
    fn period_ticks(&self) -> u32;

    /// First tick at which the component fires (`< period_ticks`). Read once, at build time.
    fn offset_ticks(&self) -> u32 {
        0
    }

    /// Called once at build time, after the buffers exist: check the sample time, write
    /// initial outputs computed at run time.
    ///
    /// # Errors
    /// Whatever the component rejects (typically [`AmtcError::Config`]); the build fails with it.
    fn init(&mut self, ctx: &InitContext<'_>, outputs: &mut Outputs<'_>) -> Result<()> {
        let _ = (ctx, outputs);
        Ok(())
    }

    /// One firing: read `inputs`, update internal state, write `outputs`. Must not allocate
    /// (except to log an event) and must not panic: problems are returned as a status.
    fn step(
        &mut self,
        ctx: &mut StepContext<'_>,
        inputs: &Inputs<'_>,
        outputs: &mut Outputs<'_>,
    ) -> ComponentStatus;

    /// A copy of all mutable state (for a `Clone` component: [`snapshot_clone`]). Parameters
    /// that do not change while running need not be in it (the restoring component keeps
    /// its own), so a snapshot can restore into a component built anew from the same
    /// configuration.
    fn snapshot(&self) -> Box<dyn Any + Send>;

    /// Puts back a state taken by [`Component::snapshot`] (for a `Clone` component:
    /// [`restore_clone`]).
    ///
    /// # Errors
    /// [`AmtcError::Config`] when `snapshot` is not of this component's type.
    fn restore(&mut self, snapshot: &dyn Any) -> Result<()>;
}

/// [`Component::snapshot`] for a component whose whole state is `Clone`.
pub fn snapshot_clone<T: Clone + Send + 'static>(component: &T) -> Box<dyn Any + Send> {
    Box::new(component.clone())
}

/// [`Component::restore`] for a component snapshotted with [`snapshot_clone`].
///
/// # Errors
/// [`AmtcError::Config`] when `snapshot` is not a `T`.
pub fn restore_clone<T: Clone + 'static>(component: &mut T, snapshot: &dyn Any) -> Result<()> {
    match snapshot.downcast_ref::<T>() {
        Some(s) => {
            component.clone_from(s);
            Ok(())
        }
        None => Err(AmtcError::config(
            "snapshot",
            std::any::type_name::<T>(),
            "?",
            "snapshot was taken from a component of another type",
        )),
    }
}
