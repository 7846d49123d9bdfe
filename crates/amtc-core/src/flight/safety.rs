//! Safety functions of a flight (issue 12, `docs/safety.md`): the geofence and the ground
//! as limits that act, and crash detection.
//!
//! - A **breach** — the vehicle outside the geofence, or ground contact predicted within
//!   [`SafetyConfig::ground_warning_s`] at the present descent rate — triggers the
//!   configured [`BreachAction`] once per flight (the planner box carries it out, in
//!   process and distributed alike: it sees the state).
//! - A **crash** — the vehicle at or below the ground (altitude `−z ≤ 0`), or roll or
//!   pitch beyond [`SafetyConfig::max_tilt_deg`] — ends the flight with the reason, at the
//!   plant step it happens (the flight monitor checks every plant step), instead of
//!   flying on. A touchdown of the `land` action at no more than
//!   [`SafetyConfig::touchdown_speed_ft_s`] is a landing, not a crash.

use serde::{Deserialize, Serialize};

use crate::error::{AmtcError, Result};
use crate::mission::Geofence;
use crate::state::{ix, Vec3};

/// What a breach of the geofence or a predicted ground contact does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum BreachAction {
    /// Log it and fly on (crash detection still ends the flight).
    Warn,
    /// Clear the queue and hover at the nearest point inside the fence (margin
    /// [`SafetyConfig::fence_margin_ft`]) for [`SafetyConfig::hold_s`]; the flight then ends.
    #[default]
    Hold,
    /// Clear the queue, fly back to the start position (its altitude kept inside the
    /// fence) and hover there for [`SafetyConfig::hold_s`]; the flight then ends.
    ReturnToStart,
    /// Clear the queue and descend where the vehicle is to the ground at
    /// [`SafetyConfig::touchdown_speed_ft_s`]; the flight ends at touchdown.
    Land,
}

impl BreachAction {
    /// The snake_case name (as in a scenario file).
    pub fn as_str(self) -> &'static str {
        match self {
            BreachAction::Warn => "warn",
            BreachAction::Hold => "hold",
            BreachAction::ReturnToStart => "return_to_start",
            BreachAction::Land => "land",
        }
    }
}

/// The safety settings of a flight (scenario `safety`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SafetyConfig {
    /// What a breach does.
    pub breach_action: BreachAction,
    /// Roll or pitch beyond this is a crash (loss of control), deg.
    pub max_tilt_deg: f64,
    /// Ground contact predicted within this time at the present descent rate is a
    /// breach, s.
    pub ground_warning_s: f64,
    /// Plans are checked with the fence shrunk by this margin (the tracking error a path
    /// is flown with); the hold point lies this far inside the fence, ft.
    pub fence_margin_ft: f64,
    /// How long `hold` and `return_to_start` hover before the flight ends, s.
    pub hold_s: f64,
    /// Speed of the safety actions' paths (capped by the mission's first section), and the
    /// descent rate of `land`, which is also the fastest touchdown that is not a crash,
    /// ft/s.
    pub touchdown_speed_ft_s: f64,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        SafetyConfig {
            breach_action: BreachAction::Hold,
            max_tilt_deg: 60.0,
            ground_warning_s: 2.0,
            fence_margin_ft: 5.0,
            hold_s: 10.0,
            touchdown_speed_ft_s: 3.0,
        }
    }
}

impl SafetyConfig {
    /// Check every field (NaN fails).
    ///
    /// # Errors
    /// [`AmtcError::Config`] naming `safety.<field>`.
    pub fn validate(&self) -> Result<()> {
        for (key, v, lo, hi) in [
            ("safety.max_tilt_deg", self.max_tilt_deg, 10.0, 180.0),
            ("safety.ground_warning_s", self.ground_warning_s, 0.0, 60.0),
            ("safety.fence_margin_ft", self.fence_margin_ft, 0.0, 1000.0),
            ("safety.hold_s", self.hold_s, 0.0, 1.0e5),
            (
                "safety.touchdown_speed_ft_s",
                self.touchdown_speed_ft_s,
                0.5,
                20.0,
            ),
        ] {
            if !(v >= lo && v <= hi) {
                return Err(AmtcError::config(
                    "scenario",
                    key,
                    v,
                    format!("must be in [{lo}, {hi}]"),
                ));
            }
        }
        Ok(())
    }

    /// Why the state `x` is a breach — outside the fence about `center`, or ground contact
    /// predicted within [`Self::ground_warning_s`] — or `None`.
    pub fn breach(&self, fence: &Geofence, center: &Vec3, x: &[f64]) -> Option<String> {
        if x.len() <= ix::VZ {
            return None;
        }
        let p = Vec3::new(x[ix::X], x[ix::Y], x[ix::Z]);
        if let Some(why) = fence.violation(center, &p) {
            return Some(format!("geofence: {why}"));
        }
        let alt = -x[ix::Z];
        let descent = x[ix::VZ];
        if descent > 0.0 && alt < descent * self.ground_warning_s {
            return Some(format!(
                "ground contact predicted in {:.1} s (altitude {alt:.1} ft, descending at {descent:.1} ft/s)",
                alt / descent
            ));
        }
        None
    }

    /// Why the state `x` is a crash — at or below the ground, roll or pitch beyond the
    /// limit — or `None`. `landing`: the `land` action is descending, so a touchdown at no
    /// more than [`Self::touchdown_speed_ft_s`] is `Ok(Landed)` rather than a crash.
    pub fn crash(&self, x: &[f64], landing: bool) -> Option<CrashOrLanding> {
        if x.len() <= ix::VZ {
            return None;
        }
        let alt = -x[ix::Z];
        let (phi, theta) = (x[ix::PHI], x[ix::THETA]);
        let lim = self.max_tilt_deg.to_radians();
        // NaN fails every check: a non-finite state is a crash too.
        if !(alt > 0.0) {
            let w = x[ix::VZ];
            let v = Vec3::new(x[ix::VX], x[ix::VY], w).norm();
            if landing && v <= self.touchdown_speed_ft_s * 1.5 {
                return Some(CrashOrLanding::Landed(format!(
                    "landed: touchdown at {v:.1} ft/s"
                )));
            }
            return Some(CrashOrLanding::Crash(format!(
                "crash: ground contact at {v:.1} ft/s (descending at {w:.1} ft/s)"
            )));
        }
        if !(phi.abs() <= lim && theta.abs() <= lim) {
            return Some(CrashOrLanding::Crash(format!(
                "crash: attitude beyond the {} deg limit (roll {:.0} deg, pitch {:.0} deg)",
                self.max_tilt_deg,
                phi.to_degrees(),
                theta.to_degrees()
            )));
        }
        None
    }
}

/// The end of a flight at the ground or beyond the attitude limits.
#[derive(Debug, Clone, PartialEq)]
pub enum CrashOrLanding {
    /// A crash: the flight ends with this reason (a fault).
    Crash(String),
    /// The `land` action touched down gently: the flight ends, not a fault.
    Landed(String),
}
