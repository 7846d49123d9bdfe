//! The controller box (SPEC §6): whichever controller the flight's configuration names,
//! as a runtime component.

use super::*;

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
    pub(crate) imp: ControllerImpl,
    pub(crate) u0: Input,
    pub(crate) period_ticks: u32,
    pub(crate) last_code: f64,
    pub(crate) labels: Vec<String>,
    pub(crate) last_acm_seq: u64,
}

pub(crate) static ACM_UPDATE_ZERO: [f64; AcmUpdateMsg::SIZE] = [0.0; AcmUpdateMsg::SIZE];
pub(crate) static CT_IN: [PortSpec; 3] =
    [PortSpec::new("state", NX), PortSpec::new("setpoint", NX), PortSpec::optional("acm_update", &ACM_UPDATE_ZERO)];
pub(crate) static CT_OUT: [PortSpec; 2] = [PortSpec::new("u", NU), PortSpec::new("mode", MODE_MSG_SIZE)];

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
    pub(crate) fn apply_acm_update(&mut self, ctx: &mut StepContext<'_>, msg: &[f64]) {
        let Some((seq, pair, theta)) = AcmUpdateMsg::decode(msg) else { return };
        let residual = AcmUpdateMsg::residual(msg);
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
                c.set_residual(i, j, &residual);
            }
            None => ctx.emit(EventKind::Warning, "ACM update for a transition without ACM dropped"),
        }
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
                    crate::control::MtcStatus::NonFinite => crate::control::ControlStatus::NonFinite,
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

