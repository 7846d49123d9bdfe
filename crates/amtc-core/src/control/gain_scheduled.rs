//! The gain-scheduled LQR baseline (SPEC §6's comparison): `K`, `u_trim`, `x_trim` linearly
//! interpolated in the heading-frame forward speed between neighbouring designs, with the
//! shared LQI integrator.

use crate::control::{
    membership_vector, tracking_error, ControlStatus, Integrator, LocalController, MatKi,
};
use crate::error::{AmtcError, Result};
use crate::state::{all_finite, ix, Input, MatK, State};
use serde::{Deserialize, Serialize};

// ---------------------------------------------------------------------------------------
// Gain-scheduled baseline
// ---------------------------------------------------------------------------------------

/// The gains and trims a [`GainScheduledController`] uses at one forward speed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Schedule {
    /// `K(v)`.
    pub k: MatK,
    /// `u_trim(v)`.
    pub u_trim: Input,
    /// `K_I(v)`.
    pub k_i: MatKi,
    /// `x_trim(v)`.
    pub x_trim: State,
    /// Design index (constructor order) of the lower neighbour.
    pub lower: usize,
    /// Design index of the upper neighbour (= `lower` when clamped at an end).
    pub upper: usize,
    /// Interpolation weight of `upper`, in [0, 1].
    pub weight: f64,
    /// Design index of the nearest design (`lower` on a tie).
    pub nearest: usize,
}

/// Classical gain-scheduled LQR: the local designs sorted by trim forward speed
/// `x_trim[VX]` (trimmed at ψ = 0, so the heading-frame forward speed), scheduled on the
/// vehicle's heading-frame forward speed `v = membership_vector(x)[VX]`; `K`, `u_trim` and
/// `x_trim` are linear in `v` between the two neighbouring designs and held at the end
/// designs beyond them; `u = K(v) e + u_trim(v)` with `e = tracking_error(x, x_d)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GainScheduledController {
    /// Designs, ascending trim speed.
    pub(super) designs: Vec<LocalController>,
    /// Constructor index of each sorted design (the code reported).
    pub(super) index: Vec<usize>,
    /// Integral action (None: off).
    #[serde(default)]
    pub(super) integrator: Option<Integrator>,
}

impl GainScheduledController {
    /// Build from local designs in any order (codes refer to this order).
    ///
    /// # Errors
    /// [`AmtcError::Config`] (source `gain schedule`): no designs, a bad controller, or two
    /// designs with the same trim speed.
    pub fn new(designs: Vec<LocalController>) -> Result<Self> {
        if designs.is_empty() {
            return Err(AmtcError::config(
                "gain schedule",
                "modes",
                "[]",
                "at least one design is required",
            ));
        }
        for c in &designs {
            c.validate()?;
        }
        let mut order: Vec<usize> = (0..designs.len()).collect();
        order.sort_by(|&a, &b| designs[a].x_trim[ix::VX].total_cmp(&designs[b].x_trim[ix::VX]));
        for w in order.windows(2) {
            let (a, b) = (&designs[w[0]], &designs[w[1]]);
            if a.x_trim[ix::VX] >= b.x_trim[ix::VX] {
                return Err(AmtcError::config(
                    "gain schedule",
                    "x_trim[6]",
                    format!("{} & {}", a.name, b.name),
                    "two designs with the same trim speed",
                ));
            }
        }
        let sorted = order.iter().map(|&k| designs[k].clone()).collect();
        Ok(GainScheduledController {
            designs: sorted,
            index: order,
            integrator: None,
        })
    }

    /// Switch integral action on (ξ = 0), `K_I` scheduled like `K`.
    pub fn set_integrator(&mut self, integrator: Integrator) {
        self.integrator = Some(integrator);
    }

    /// The integrator, when integral action is on.
    pub fn integrator(&self) -> Option<&Integrator> {
        self.integrator.as_ref()
    }

    /// The designs, ascending trim speed.
    pub fn designs(&self) -> &[LocalController] {
        &self.designs
    }
    /// Trim speed of sorted design `k`, ft/s.
    pub(super) fn speed(&self, k: usize) -> f64 {
        self.designs
            .get(k)
            .map(|d| d.x_trim[ix::VX])
            .unwrap_or(f64::NAN)
    }

    /// Gains and trims at forward speed `speed_ft_s` (a NaN speed gives the slowest design).
    /// Allocation-free.
    pub fn schedule(&self, speed_ft_s: f64) -> Schedule {
        let n = self.designs.len();
        let last = n.saturating_sub(1);
        // find the segment [lo, lo+1] holding v; clamped ends have weight 0
        let (lo, hi, w) = if speed_ft_s.is_nan() || speed_ft_s <= self.speed(0) {
            (0, 0, 0.0)
        } else if speed_ft_s >= self.speed(last) {
            (last, last, 0.0)
        } else {
            let mut lo = 0;
            while lo + 1 < last && speed_ft_s >= self.speed(lo + 1) {
                lo += 1;
            }
            let (s0, s1) = (self.speed(lo), self.speed(lo + 1));
            (lo, lo + 1, ((speed_ft_s - s0) / (s1 - s0)).clamp(0.0, 1.0))
        };
        let orig = |k: usize| self.index.get(k).copied().unwrap_or(0);
        let nearest = if w <= 0.5 { lo } else { hi };
        let (Some(a), Some(b)) = (self.designs.get(lo), self.designs.get(hi)) else {
            // unreachable: the constructor refuses an empty design list
            return Schedule {
                k: MatK::zeros(),
                k_i: MatKi::zeros(),
                u_trim: Input::zeros(),
                x_trim: State::zeros(),
                lower: 0,
                upper: 0,
                weight: 0.0,
                nearest: 0,
            };
        };
        let (k, u_trim, x_trim, k_i) = if w == 0.0 {
            (a.k, a.u_trim, a.x_trim, a.k_i)
        } else {
            (
                a.k * (1.0 - w) + b.k * w,
                a.u_trim * (1.0 - w) + b.u_trim * w,
                a.x_trim * (1.0 - w) + b.x_trim * w,
                a.k_i * (1.0 - w) + b.k_i * w,
            )
        };
        Schedule {
            k,
            k_i,
            u_trim,
            x_trim,
            lower: orig(lo),
            upper: orig(hi),
            weight: w,
            nearest: orig(nearest),
        }
    }

    /// `u = K(v) e + u_trim(v)`; returns the nearest design's index (constructor order) and
    /// the status. A non-finite state, set point or result gives `u = u_trim(v)` (the slowest
    /// design's if `v` itself is not finite) and [`ControlStatus::NonFinite`]. Allocation-free.
    pub fn compute(&mut self, x: &State, x_d: &State, u: &mut Input) -> (usize, ControlStatus) {
        let v = membership_vector(x)[ix::VX];
        let s = self.schedule(v);
        if !(all_finite(x) && all_finite(x_d)) {
            *u = s.u_trim;
            return (s.nearest, ControlStatus::NonFinite);
        }
        if let Some(int) = self.integrator.as_mut() {
            let e = tracking_error(x, x_d);
            let out = s.k * e + s.k_i * int.xi() + s.u_trim;
            if all_finite(&out) {
                *u = out;
                int.update(&e, u);
                return (s.nearest, ControlStatus::Ok);
            }
            *u = s.u_trim;
            return (s.nearest, ControlStatus::NonFinite);
        }
        let out = s.k * tracking_error(x, x_d) + s.u_trim;
        if all_finite(&out) {
            *u = out;
            (s.nearest, ControlStatus::Ok)
        } else {
            *u = s.u_trim;
            (s.nearest, ControlStatus::NonFinite)
        }
    }
}
