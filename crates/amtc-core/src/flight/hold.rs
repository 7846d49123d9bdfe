//! A hold under one local controller (for `amtc hold`).

use super::*;

/// Result of [`fly_hold`]: per control step time, state, applied input and saturation.
pub struct HoldRun {
    /// Times, s.
    pub t_s: Vec<f64>,
    /// States.
    pub x: Vec<State>,
    /// Set points.
    pub x_d: Vec<State>,
    /// Applied inputs.
    pub u: Vec<Input>,
    /// Any actuator at its position limit during the step.
    pub saturated: Vec<bool>,
}

/// Fly the nonlinear plant under one local controller holding the trim `x_ref` (its
/// position moving with its velocity), from `x0`, for `seconds`.
///
/// # Errors
/// [`AmtcError::Config`] for a bad time step or duration.
pub fn fly_hold(
    heli: Helicopter,
    ctrl: &LocalController,
    x0: &State,
    u0: &Input,
    x_ref: &State,
    seconds: f64,
    dt_s: f64,
    wind: WindModel,
) -> Result<HoldRun> {
    if !(dt_s > 0.0 && seconds > 0.0 && seconds <= 1e5) {
        return Err(AmtcError::config(
            "hold",
            "seconds",
            seconds,
            "must be in (0, 1e5] with dt_s > 0",
        ));
    }
    let n = (seconds / dt_s).round() as usize;
    let mut v = SimulatedVehicle::new(heli, *x0, *u0, wind, PlantConfig::default());
    let mut run = HoldRun {
        t_s: Vec::with_capacity(n + 1),
        x: Vec::with_capacity(n + 1),
        x_d: Vec::with_capacity(n + 1),
        u: Vec::with_capacity(n + 1),
        saturated: Vec::with_capacity(n + 1),
    };
    let mut u = *u0;
    for k in 0..=n {
        let t = k as f64 * dt_s;
        let mut xd = *x_ref;
        xd[ix::X] += x_ref[ix::VX] * t;
        xd[ix::Y] += x_ref[ix::VY] * t;
        xd[ix::Z] += x_ref[ix::VZ] * t;
        let x = *v.state();
        let _ = ctrl.compute(&x, &xd, &mut u);
        run.t_s.push(t);
        run.x.push(x);
        run.x_d.push(xd);
        if k == n {
            run.u.push(*v.applied_input());
            run.saturated.push(false);
            break;
        }
        let st = v.step(&u, dt_s);
        run.u.push(*v.applied_input());
        run.saturated.push(st.position_limited.iter().any(|&b| b));
        if st.non_finite {
            break;
        }
    }
    Ok(run)
}
