//! Plant data for the APM's offline pre-training (SPEC §7): one-step samples of the
//! simulated vehicle at states interpolated between the trims, with seeded perturbations,
//! and the training options.

use crate::angles::wrap_pi;
use crate::control::membership_vector;
use crate::error::{AmtcError, Result};
use crate::plant::wind::WindModel;
use crate::plant::{Helicopter, PlantConfig, SimulatedVehicle};
use crate::state::{all_finite, ix, Input, State, NU, NX};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Seeded uniform perturbations of the pre-training data: each element of the state
/// (heading frame) and input gets `± amplitude` around the interpolated trim.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PerturbationConfig {
    /// ± amplitude per state element (SPEC §2 units). x, y and ψ are ignored: heading and
    /// horizontal position are drawn at random anyway (the model must not depend on them).
    pub state_amplitude: State,
    /// ± amplitude per actuator; the perturbed input is clamped into the position limits.
    pub input_amplitude: Input,
    /// Interpolation runs over `t ∈ [−extension, 1 + extension]` of the trim polyline.
    pub extension: f64,
    /// Horizontal position drawn uniformly in ± this (ft), heading uniformly in (−π, π].
    pub position_range_ft: f64,
}

impl Default for PerturbationConfig {
    /// Amplitudes about a moderate gust / manoeuvre around the transition: altitude ±10 ft,
    /// φ, θ ±0.05 rad (≈3°), horizontal velocity ±3 ft/s, vertical ±2 ft/s, Euler rates
    /// ±0.2 rad/s, rotor ±20 rpm; throttle ±0.05, collective ±0.01 rad, cyclics ±0.01 rad,
    /// pedal ±0.02 rad; ±10 % extension beyond the trims; position in ±500 ft.
    fn default() -> Self {
        let mut s = State::zeros();
        s[ix::Z] = 10.0;
        s[ix::PHI] = 0.05;
        s[ix::THETA] = 0.05;
        s[ix::VX] = 3.0;
        s[ix::VY] = 3.0;
        s[ix::VZ] = 2.0;
        s[ix::PHI_DOT] = 0.2;
        s[ix::THETA_DOT] = 0.2;
        s[ix::PSI_DOT] = 0.2;
        s[ix::RPM] = 20.0;
        PerturbationConfig {
            state_amplitude: s,
            input_amplitude: Input::new(0.05, 0.01, 0.01, 0.01, 0.02),
            extension: 0.1,
            position_range_ft: 500.0,
        }
    }
}

impl PerturbationConfig {
    pub(super) fn validate(&self) -> Result<()> {
        let src = "apm perturbation";
        if !self
            .state_amplitude
            .iter()
            .all(|v| *v >= 0.0 && v.is_finite())
        {
            return Err(AmtcError::config(
                src,
                "state_amplitude",
                "",
                "must be finite and >= 0",
            ));
        }
        if !self
            .input_amplitude
            .iter()
            .all(|v| *v >= 0.0 && v.is_finite())
        {
            return Err(AmtcError::config(
                src,
                "input_amplitude",
                "",
                "must be finite and >= 0",
            ));
        }
        if !(self.extension >= 0.0 && self.extension <= 1.0) {
            return Err(AmtcError::config(
                src,
                "extension",
                self.extension,
                "must be in [0, 1]",
            ));
        }
        if !(self.position_range_ft >= 0.0 && self.position_range_ft.is_finite()) {
            return Err(AmtcError::config(
                src,
                "position_range_ft",
                self.position_range_ft,
                "must be finite and >= 0",
            ));
        }
        Ok(())
    }
}

/// One plant sample `(x(k), u(k), x(k+1))`, NED states.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PlantSample {
    /// State at k (NED).
    pub x: State,
    /// Input held over the step (inside the position limits).
    pub u: Input,
    /// State at k+1 (NED, ψ wrapped).
    pub x_next: State,
}

/// `x_h` (heading frame, ψ row = relative heading) placed at heading `psi` in NED.
pub(super) fn heading_to_ned(x_h: &State, psi: f64) -> State {
    let (s, c) = psi.sin_cos();
    let mut x = *x_h;
    // A(ψ)ᵀ = [[c, −s], [s, c]] takes heading-frame vectors to NED
    x[ix::X] = c * x_h[ix::X] - s * x_h[ix::Y];
    x[ix::Y] = s * x_h[ix::X] + c * x_h[ix::Y];
    x[ix::VX] = c * x_h[ix::VX] - s * x_h[ix::VY];
    x[ix::VY] = s * x_h[ix::VX] + c * x_h[ix::VY];
    x[ix::PSI] = wrap_pi(x_h[ix::PSI] + psi);
    x
}

/// Plant data around a transition: `samples` one-step ZOH responses of a fresh
/// [`SimulatedVehicle`] (calm air, default substep) from states interpolated on the
/// polyline of `trims` (each taken in its own heading frame), perturbed per `pert`, at a
/// random heading and position. The input is applied from the start of the step (the
/// vehicle is created with it), so no rate limit acts. Deterministic for a seed.
///
/// # Errors
/// [`AmtcError::Config`] (source `apm training`): fewer than 2 trims, a non-finite trim,
/// `dt_s` not finite and > 0, no samples, a bad perturbation option.
pub fn generate_plant_data(
    heli: &Helicopter,
    trims: &[(State, Input)],
    dt_s: f64,
    samples: usize,
    seed: u64,
    pert: &PerturbationConfig,
) -> Result<Vec<PlantSample>> {
    let src = "apm training";
    if trims.len() < 2 {
        return Err(AmtcError::config(
            src,
            "trims",
            trims.len(),
            "need >= 2 trims",
        ));
    }
    if !trims.iter().all(|(x, u)| all_finite(x) && all_finite(u)) {
        return Err(AmtcError::config(
            src,
            "trims",
            "non-finite",
            "trims must be finite",
        ));
    }
    if !(dt_s > 0.0 && dt_s.is_finite()) {
        return Err(AmtcError::config(
            src,
            "dt_s",
            dt_s,
            "must be finite and > 0",
        ));
    }
    if samples == 0 {
        return Err(AmtcError::config(src, "samples", 0, "must be >= 1"));
    }
    pert.validate()?;
    let heading: Vec<(State, Input)> = trims
        .iter()
        .map(|(x, u)| {
            let mut z = membership_vector(x);
            z[ix::X] = 0.0;
            z[ix::Y] = 0.0;
            (z, *u)
        })
        .collect();
    let n_seg = heading.len() - 1;
    let lim = *heli.limits();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let sym = |a: f64, rng: &mut ChaCha8Rng| a * (2.0 * rng.random::<f64>() - 1.0);
    let mut out = Vec::with_capacity(samples);
    for _ in 0..samples {
        let t = -pert.extension + (1.0 + 2.0 * pert.extension) * rng.random::<f64>();
        // piecewise-linear along the polyline, extrapolating the end segments
        let s = t * n_seg as f64;
        let seg = (s.floor().max(0.0) as usize).min(n_seg - 1);
        let w = s - seg as f64;
        let (x0, u0) = &heading[seg];
        let (x1, u1) = &heading[seg + 1];
        let mut x_h = x0 + (x1 - x0) * w;
        let mut u = u0 + (u1 - u0) * w;
        for i in 0..NX {
            x_h[i] += sym(pert.state_amplitude[i], &mut rng);
        }
        x_h[ix::X] = sym(pert.position_range_ft, &mut rng);
        x_h[ix::Y] = sym(pert.position_range_ft, &mut rng);
        x_h[ix::PSI] = 0.0;
        for i in 0..NU {
            u[i] += sym(pert.input_amplitude[i], &mut rng);
        }
        let u = lim.clamp(&u);
        let psi = sym(std::f64::consts::PI, &mut rng);
        let x = heading_to_ned(&x_h, psi);
        let mut veh = SimulatedVehicle::new(
            heli.clone(),
            x,
            u,
            WindModel::calm(),
            PlantConfig::default(),
        );
        let st = veh.step(&u, dt_s);
        if st.non_finite {
            return Err(AmtcError::Solver(format!(
                "apm training: plant step not finite at state {x:?}"
            )));
        }
        out.push(PlantSample {
            x,
            u,
            x_next: *veh.state(),
        });
    }
    Ok(out)
}
