//! Configuration of a flight: the typed `SimConfig` (vehicle, design, mission, wind,
//! events) both the in-process simulation and the distributed runner read.

use super::*;

/// One mode's design, from the Python design step (SPEC §6).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModeDesign {
    /// Mode name.
    pub name: String,
    /// Trim speed, ft/s.
    pub speed_ft_s: f64,
    /// LQR gain K (5 rows of 13).
    pub k: Vec<Vec<f64>>,
    /// Trim state (heading 0).
    pub x_trim: [f64; NX],
    /// Trim actuators.
    pub u_trim: [f64; NU],
    /// Membership Σ diagonal (13).
    pub sigma: [f64; NX],
    /// LQR state weight diagonal (13; the adaptation's LQ problem uses it).
    #[serde(default)]
    pub q: Option<Vec<f64>>,
    /// LQR input weight diagonal (5).
    #[serde(default)]
    pub r: Option<Vec<f64>>,
    /// Integral action (LQI, SPEC §6): `K_I` and the integrator settings (None: `u = K e +
    /// u_trim`, the controllers as before).
    #[serde(default)]
    pub integral: Option<crate::control::IntegralDesign>,
    /// Riccati matrix S of the mode's LQR (`dlqr`; 169, row-major), for the adaptation's
    /// terminal cost.
    #[serde(default)]
    pub s: Option<Vec<f64>>,
}

/// A transition's design: the two mode names (slower first) and its trained ACM.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TransitionDesign {
    /// The two modes.
    pub modes: [String; 2],
    /// The active control model (None: the transition uses the documented fallback).
    pub acm: Option<ActiveControlModel>,
    /// The pre-trained active plant model (None: the transition is not adapted).
    #[serde(default)]
    pub apm: Option<ActivePlantModel>,
}

/// Wind of a flight.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WindConfig {
    /// Steady wind, NED ft/s.
    pub steady_ned_ft_s: [f64; 3],
    /// Dryden turbulence intensity, ft/s (0: none).
    pub turbulence_intensity_ft_s: f64,
    /// Turbulence seed.
    pub turbulence_seed: u64,
}

/// A scheduled re-plan, as the Python scenario gives it.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReplanConfig {
    /// Time, s.
    pub at_s: f64,
    /// How.
    pub how: ReplanHow,
    /// `{"geofence": …, "sections": […]}` JSON (geofence ignored).
    pub mission_json: String,
}

/// A swap of the controller implementation, requested at a time and carried out at the
/// next task boundary (SPEC §8 run-time reconfiguration).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerEvent {
    /// Time of the request, s.
    pub at_s: f64,
    /// The implementation to swap in (one of [`CONTROLLERS`]).
    pub controller: String,
}

/// A weight change during the flight (payload picked up or dropped).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PayloadEvent {
    /// Time, s.
    pub at_s: f64,
    /// Weight change, lb (positive: heavier).
    pub delta_weight_lb: f64,
}

/// Everything a flight needs (built by the Python side from a scenario and a design).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimConfig {
    /// Scenario name.
    pub name: String,
    /// Control period, s.
    pub dt_s: f64,
    /// Plant integration substep = base clock, s.
    pub substep_s: f64,
    /// Vehicle file text and its source name.
    pub vehicle_toml: String,
    /// Where the vehicle file came from (for errors).
    pub vehicle_source: String,
    /// Start state.
    pub start_state: [f64; NX],
    /// Actuators at the start.
    pub start_input: [f64; NU],
    /// Wind.
    pub wind: WindConfig,
    /// The mission (`Mission` JSON).
    pub mission_json: String,
    /// Failure policy.
    pub failure_policy: FailurePolicy,
    /// Trim schedule: speeds (ft/s), roll and pitch (rad), rotor rpm.
    pub trim_schedule: TrimScheduleConfig,
    /// Trajectory-generator settings.
    #[serde(default)]
    pub trajectory: TrajectoryConfig,
    /// Controller name: `hover-lqr` or `switched`.
    pub controller: String,
    /// Mode designs (the first is hover for `hover-lqr`).
    pub modes: Vec<ModeDesign>,
    /// Transition designs (for `amtc`).
    #[serde(default)]
    pub transitions: Vec<TransitionDesign>,
    /// Scheduled re-plans.
    #[serde(default)]
    pub replans: Vec<ReplanConfig>,
    /// Payload (weight) changes.
    #[serde(default)]
    pub payload_events: Vec<PayloadEvent>,
    /// Controller swaps.
    #[serde(default)]
    pub controller_events: Vec<ControllerEvent>,
    /// Longest simulated time, s.
    pub duration_limit_s: f64,
    /// Planner period, s (default: the control period).
    #[serde(default)]
    pub planner_period_s: Option<f64>,
    /// Adaptation options (used by the `amtc` controller only).
    #[serde(default)]
    pub adaptation: AdaptationConfig,
    /// Period of the adaptation mechanism, s (default: the control period).
    #[serde(default)]
    pub adaptation_period_s: Option<f64>,
    /// Input feed-forward added to every controller's command (None: off, as before).
    #[serde(default)]
    pub input_feedforward: Option<crate::control::FeedForwardConfig>,
    /// Safety functions: breach action, crash limits (`docs/safety.md`).
    #[serde(default)]
    pub safety: SafetyConfig,
}

/// Trim schedule table.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrimScheduleConfig {
    /// Speeds, ft/s, ascending.
    pub speeds_ft_s: Vec<f64>,
    /// Roll, rad.
    pub roll_rad: Vec<f64>,
    /// Pitch, rad.
    pub pitch_rad: Vec<f64>,
    /// Rotor speed, rpm.
    pub rpm: Vec<f64>,
}

/// Labels of the `mode` codes: modes `0..n`, then the transitions `a~b`.
#[derive(Debug, Clone)]
pub struct ModeLabels {
    /// One label per code.
    pub labels: Vec<String>,
}

pub(crate) fn local_controller(m: &ModeDesign) -> Result<LocalController> {
    if m.k.len() != NU || m.k.iter().any(|r| r.len() != NX) {
        return Err(AmtcError::config(
            "design",
            format!("modes.{}.k", m.name),
            "shape",
            "K must be 5×13",
        ));
    }
    let k = SMatrix::<f64, NU, NX>::from_fn(|r, c| m.k[r][c]);
    let mut c = LocalController::new(
        m.name.clone(),
        k,
        State::from_column_slice(&m.x_trim),
        Input::from_column_slice(&m.u_trim),
    )?;
    if let Some(i) = &m.integral {
        c.k_i = i.gain(&m.name)?;
    }
    Ok(c)
}

/// The shared integrator of a controller built from `modes` (the first mode's settings), if
/// the design has integral action.
pub(crate) fn integrator_of(modes: &[ModeDesign]) -> Result<Option<crate::control::Integrator>> {
    match modes.first().and_then(|m| m.integral.as_ref()) {
        Some(i) => Ok(Some(crate::control::Integrator::new(i.config())?)),
        None => Ok(None),
    }
}

pub(crate) fn membership(m: &ModeDesign) -> Result<ModeMembership> {
    ModeMembership::new(
        State::from_column_slice(&m.x_trim),
        State::from_column_slice(&m.sigma),
    )
}

/// Builds one controller implementation from the flight's mode and transition designs.
pub type ControllerConstructor =
    fn(&[ModeDesign], &[TransitionDesign]) -> Result<Box<dyn Controller>>;

/// The controller implementations this build offers, by name, with their constructors.
///
/// **Registering a new controller**: write its type and `impl Controller` in one file of
/// `control/`, then add one line here (a name and a constructor from the designs).
/// [`CONTROLLERS`], [`build_controller`], swaps and snapshots all go through this table.
pub const CONTROLLER_TABLE: [(&str, ControllerConstructor); 4] = [
    ("amtc", |modes, transitions| {
        let mut set = Vec::with_capacity(modes.len());
        for m in modes {
            set.push((local_controller(m)?, membership(m)?));
        }
        let mut acms = Vec::with_capacity(transitions.len());
        for t in transitions {
            if let Some(acm) = &t.acm {
                acms.push((t.modes[0].clone(), t.modes[1].clone(), acm.clone()));
            }
        }
        let mut c = ModeTransitionController::new(set, acms)?;
        if let Some(i) = integrator_of(modes)? {
            c.set_integrator(i);
        }
        Ok(Box::new(c))
    }),
    ("switched", |modes, _| {
        let mut set = Vec::with_capacity(modes.len());
        for m in modes {
            set.push((local_controller(m)?, membership(m)?));
        }
        let mut c = SwitchedController::new(set)?;
        if let Some(i) = integrator_of(modes)? {
            c.set_integrator(i);
        }
        Ok(Box::new(c))
    }),
    ("gain-scheduled", |modes, _| {
        let mut set = Vec::with_capacity(modes.len());
        for m in modes {
            set.push(local_controller(m)?);
        }
        let mut c = GainScheduledController::new(set)?;
        if let Some(i) = integrator_of(modes)? {
            c.set_integrator(i);
        }
        Ok(Box::new(c))
    }),
    ("hover-lqr", |modes, _| match modes.first() {
        Some(hover) => {
            let mut c = HoverLqr::new(local_controller(hover)?)?;
            c.integrator = integrator_of(modes)?;
            Ok(Box::new(c))
        }
        None => Err(AmtcError::config(
            "design",
            "modes",
            "[]",
            "at least one mode is needed",
        )),
    }),
];

/// Names of the controller implementations this build offers (the names of [`CONTROLLER_TABLE`]).
pub const CONTROLLERS: [&str; CONTROLLER_TABLE.len()] = {
    let mut names = [""; CONTROLLER_TABLE.len()];
    let mut i = 0;
    while i < names.len() {
        names[i] = CONTROLLER_TABLE[i].0;
        i += 1;
    }
    names
};

/// Build the controller named `name` (one of [`CONTROLLERS`]) from the mode designs;
/// returns the table's name for it and the controller.
///
/// # Errors
/// [`AmtcError::Config`] for an unknown name, a bad gain or an overlapping mode set.
pub fn build_controller(
    name: &str,
    modes: &[ModeDesign],
    transitions: &[TransitionDesign],
) -> Result<(&'static str, Box<dyn Controller>)> {
    if modes.is_empty() {
        return Err(AmtcError::config(
            "design",
            "modes",
            "[]",
            "at least one mode is needed",
        ));
    }
    match CONTROLLER_TABLE.iter().find(|(n, _)| *n == name) {
        Some((n, build)) => Ok((*n, build(modes, transitions)?)),
        None => Err(AmtcError::config(
            "scenario",
            "controller",
            name,
            format!("unknown controller; one of {}", CONTROLLERS.join(", ")),
        )),
    }
}

/// The flight's controller designs, shared and immutable: what the controller box needs to
/// build any implementation by name (at a swap, or when a snapshot restores one that is
/// not flying). Held in an `Arc`, so neither a box nor its snapshots copy the gains.
#[derive(Debug)]
pub struct ControllerCatalog {
    modes: Vec<ModeDesign>,
    transitions: Vec<TransitionDesign>,
    labels: Vec<String>,
    feedforward: Option<crate::control::InputFeedForward>,
}

impl ControllerCatalog {
    /// From the mode and transition designs and the mode-code labels.
    pub fn new(
        modes: Vec<ModeDesign>,
        transitions: Vec<TransitionDesign>,
        labels: Vec<String>,
    ) -> Self {
        ControllerCatalog {
            modes,
            transitions,
            labels,
            feedforward: None,
        }
    }

    /// With the input feed-forward every controller box of the flight adds.
    ///
    /// # Errors
    /// As [`crate::control::InputFeedForward::new`].
    pub fn with_feedforward(
        mut self,
        config: Option<&crate::control::FeedForwardConfig>,
    ) -> Result<Self> {
        self.feedforward = match config {
            Some(c) => Some(crate::control::InputFeedForward::new(c)?),
            None => None,
        };
        Ok(self)
    }

    /// A fresh input feed-forward (its state at rest), if the flight has one.
    pub fn feedforward(&self) -> Option<crate::control::InputFeedForward> {
        self.feedforward.clone()
    }

    /// Build the implementation `name` (see [`build_controller`]).
    ///
    /// # Errors
    /// As [`build_controller`].
    pub fn build(&self, name: &str) -> Result<(&'static str, Box<dyn Controller>)> {
        build_controller(name, &self.modes, &self.transitions)
    }

    /// Labels of the mode codes (modes, then the `a~b` pairs).
    pub fn labels(&self) -> &[String] {
        &self.labels
    }
}
