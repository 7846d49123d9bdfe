//! The controller box (SPEC §6): whichever controller the flight's configuration names,
//! as a runtime component.

use super::*;

pub use crate::control::pair_of_index;

/// The controller box (SPEC §6). Inputs: `state` (13), `setpoint` (13), optional
/// `acm_update` ([`AcmUpdateMsg`], default zeros = "no update": a graph without the
/// adaptation mechanism still builds). Outputs: `u` (5), `mode` (`[code, alpha]`).
///
/// It only delegates to the [`Controller`] flying (`amtc`, `switched`, `gain-scheduled`,
/// `hover-lqr`: see [`CONTROLLER_TABLE`]); each new ACM update goes to the controller's
/// [`Controller::apply_acm_update`] (a no-op for controllers without ACMs).
///
/// Its snapshot ([`ControllerBoxState`]) holds the name of the implementation flying and the
/// mutable state only; the gains stay in the shared [`ControllerCatalog`]. Restoring a
/// snapshot taken while another implementation flew (before a controller swap) rebuilds that
/// one from the catalogue. Its kind is `"controller_box"` (the registry kind of [`crate::flight::BOXES`]) whichever implementation flies.
pub struct ControllerBox {
    pub(crate) catalog: Arc<ControllerCatalog>,
    pub(crate) name: &'static str,
    pub(crate) imp: Box<dyn Controller>,
    pub(crate) u0: Input,
    pub(crate) period_ticks: u32,
    pub(crate) last_code: f64,
    pub(crate) last_acm_seq: u64,
}

/// The snapshot of a [`ControllerBox`]: which implementation flies and the mutable state
/// (no gains, trims or memberships: those are rebuilt from the flight's configuration).
pub struct ControllerBoxState {
    /// Name of the implementation flying (one of [`CONTROLLERS`]).
    pub implementation: &'static str,
    /// Mode code of the last step (−1 before the first).
    pub last_code: f64,
    /// Sequence number of the last ACM update applied (0: none).
    pub last_acm_seq: u64,
    /// The implementation's own state ([`Controller::save_state`]).
    pub controller: Box<dyn Any + Send>,
}

pub(crate) static ACM_UPDATE_ZERO: [f64; AcmUpdateMsg::SIZE] = [0.0; AcmUpdateMsg::SIZE];
pub(crate) static CT_IN: [PortSpec; 3] = [
    PortSpec::new("state", NX),
    PortSpec::new("setpoint", NX),
    PortSpec::optional("acm_update", &ACM_UPDATE_ZERO),
];
pub(crate) static CT_OUT: [PortSpec; 2] =
    [PortSpec::new("u", NU), PortSpec::new("mode", MODE_MSG_SIZE)];

impl ControllerBox {
    /// A controller box flying the implementation `name` of `catalog`; `u0` is the output
    /// before the first firing.
    ///
    /// # Errors
    /// As [`build_controller`] (unknown name, bad design).
    pub fn new(
        catalog: Arc<ControllerCatalog>,
        name: &str,
        u0: Input,
        period_ticks: u32,
    ) -> Result<Self> {
        let (name, imp) = catalog.build(name)?;
        Ok(ControllerBox {
            catalog,
            name,
            imp,
            u0,
            period_ticks,
            last_code: -1.0,
            last_acm_seq: 0,
        })
    }

    /// Name of the implementation flying (one of [`CONTROLLERS`]).
    pub fn implementation_name(&self) -> &'static str {
        self.name
    }

    /// The implementation flying (downcast with `as &dyn Any` to read its own state).
    pub fn controller(&self) -> &dyn Controller {
        &*self.imp
    }

    /// Offer a new ACM update message to the controller flying.
    pub(crate) fn apply_acm_update(&mut self, ctx: &mut StepContext<'_>, msg: &[f64]) {
        let Some((seq, pair, theta)) = AcmUpdateMsg::decode(msg) else {
            return;
        };
        let residual = AcmUpdateMsg::residual(msg);
        if seq == self.last_acm_seq {
            return;
        }
        self.last_acm_seq = seq;
        match self.imp.apply_acm_update(pair, theta, &residual) {
            AcmUpdateOutcome::Applied | AcmUpdateOutcome::Ignored => {}
            AcmUpdateOutcome::UnknownTransition => ctx.emit(
                EventKind::Warning,
                "ACM update for an unknown transition dropped",
            ),
            AcmUpdateOutcome::NoAcm => ctx.emit(
                EventKind::Warning,
                "ACM update for a transition without ACM dropped",
            ),
            AcmUpdateOutcome::Refused(e) => {
                ctx.emit(EventKind::Warning, format!("ACM update refused: {e}"))
            }
        }
    }
}

/// An ACM update on the adaptation's `acm_update` port (SPEC §1, "ACM updates"):
/// `[seq, pair, n, θ_1 … θ_n, 0 …]` — `seq` ≥ 1 increasing (0: none yet), `pair` the
/// transition's pair index ([`crate::control::pair_index`], = mode code − number of modes),
/// `n` the number of consequent parameters, θ the ACM's consequents column-major
/// ([`ActiveControlModel::consequents`]); fixed size [`AcmUpdateMsg::SIZE`]. The last
/// [`NU`] elements carry the adaptation's bounded residual `r(k)` (SPEC §7 step 8; zeros
/// without one).
pub struct AcmUpdateMsg;

impl AcmUpdateMsg {
    /// Size of the message, f64 elements (room for 253 consequents).
    pub const SIZE: usize = 256;
    /// Largest number of consequents a message carries.
    pub const MAX_CONSEQUENTS: usize = Self::SIZE - 3 - NU;
    /// Offset of the residual (the last [`NU`] elements).
    pub const RESIDUAL: usize = Self::SIZE - NU;

    /// Write the residual into an encoded message.
    pub fn set_residual(out: &mut [f64], r: &Input) {
        if out.len() >= Self::SIZE {
            out[Self::RESIDUAL..Self::SIZE].copy_from_slice(r.as_slice());
        }
    }

    /// The residual of a message (zeros for a short or non-finite one).
    pub fn residual(m: &[f64]) -> Input {
        match m.get(Self::RESIDUAL..Self::SIZE) {
            Some(r) if r.iter().all(|v| v.is_finite()) => Input::from_column_slice(r),
            _ => Input::zeros(),
        }
    }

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
        "controller_box"
    }
    fn implementation(&self) -> &str {
        self.name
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

    fn step(
        &mut self,
        ctx: &mut StepContext<'_>,
        inputs: &Inputs<'_>,
        outputs: &mut Outputs<'_>,
    ) -> ComponentStatus {
        let (Some(x), Some(xd)) = (inputs.vector::<NX>(0), inputs.vector::<NX>(1)) else {
            return ComponentStatus::Fault(1);
        };
        self.apply_acm_update(ctx, inputs.get(2));
        let out = self.imp.compute(&x, &xd);
        let code = out.code;
        let _ = outputs.set_vector(0, &out.u);
        let _ = outputs.set(1, &[code as f64, out.alpha]);
        if code as f64 != self.last_code {
            self.last_code = code as f64;
            let name = self
                .catalog
                .labels()
                .get(code)
                .map(String::as_str)
                .unwrap_or("?");
            ctx.emit(EventKind::Mode, format!("active {name}"));
        }
        match out.status {
            ControlStatus::Ok => ComponentStatus::Ok,
            ControlStatus::NonFinite => ComponentStatus::Warning(1),
        }
    }

    /// The implementation's name and mutable state only ([`ControllerBoxState`]).
    fn snapshot(&self) -> Box<dyn Any + Send> {
        Box::new(ControllerBoxState {
            implementation: self.name,
            last_code: self.last_code,
            last_acm_seq: self.last_acm_seq,
            controller: self.imp.save_state(),
        })
    }

    /// Puts the state back; when the snapshot was taken while another implementation flew,
    /// that one is rebuilt from the catalogue first. On error the box is unchanged.
    fn restore(&mut self, s: &dyn Any) -> Result<()> {
        let Some(s) = s.downcast_ref::<ControllerBoxState>() else {
            return Err(AmtcError::config(
                "snapshot",
                "controller",
                "?",
                "snapshot was taken from a component of another type",
            ));
        };
        if s.implementation == self.name {
            self.imp.load_state(&*s.controller)?;
        } else {
            let (name, mut imp) = self.catalog.build(s.implementation)?;
            imp.load_state(&*s.controller)?;
            self.name = name;
            self.imp = imp;
        }
        self.last_code = s.last_code;
        self.last_acm_seq = s.last_acm_seq;
        Ok(())
    }
}
