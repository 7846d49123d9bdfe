//! PyO3 bindings: `amtc._core`. Converts types and delegates to amtc-core; no algorithms
//! live here. Errors of the core become the Python exceptions of `amtc.errors`.

mod csv_log;
mod host;
mod mcap_log;
mod zoh;

use numpy::{PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use amtc_core::control::LocalController;
use amtc_core::flight::{self, SimConfig};
use amtc_core::plant::vehicle::VehicleParams;
use amtc_core::plant::wind::WindModel;
use amtc_core::plant::{Diagnostics, Helicopter as CoreHelicopter};
use amtc_core::state::{
    Input, MatK, State, Vec3, INPUT_NAMES as CORE_INPUT_NAMES, NU, NX,
    STATE_NAMES as CORE_STATE_NAMES,
};
use amtc_core::AmtcError;

pyo3::import_exception!(amtc.errors, ConfigError);
pyo3::import_exception!(amtc.errors, InfeasibleError);
pyo3::import_exception!(amtc.errors, SolverError);

fn to_py_err(e: AmtcError) -> PyErr {
    // One line (a serde or toml message can span several), as every amtc error is.
    let mut msg = e
        .to_string()
        .split_whitespace()
        .collect::<Vec<_>>()
        .join(" ");
    if msg.chars().count() > 400 {
        msg = msg.chars().take(397).collect::<String>() + "...";
    }
    match &e {
        AmtcError::Config { .. } => ConfigError::new_err(msg),
        AmtcError::Infeasible(_) => InfeasibleError::new_err(msg),
        AmtcError::Solver(_) => SolverError::new_err(msg),
    }
}

fn vec_n<const N: usize>(
    a: &PyReadonlyArray1<'_, f64>,
    what: &str,
) -> PyResult<nalgebra::SVector<f64, N>> {
    let s = a
        .as_slice()
        .map_err(|_| PyValueError::new_err(format!("{what}: array must be contiguous")))?;
    if s.len() != N {
        return Err(ConfigError::new_err(format!(
            "{what}: expected {N} elements, got {}",
            s.len()
        )));
    }
    Ok(nalgebra::SVector::<f64, N>::from_column_slice(s))
}

/// The optional `wind_ned_ft_s` argument (3 values; none is calm air).
fn wind_arg(w: Option<&PyReadonlyArray1<'_, f64>>) -> PyResult<Vec3> {
    match w {
        Some(w) => vec_n::<3>(w, "wind_ned_ft_s"),
        None => Ok(Vec3::zeros()),
    }
}

fn to_np<'py, const N: usize>(
    py: Python<'py>,
    v: &nalgebra::SVector<f64, N>,
) -> Bound<'py, PyArray1<f64>> {
    PyArray1::from_slice(py, v.as_slice())
}

/// The nonlinear helicopter (SPEC §3): derivatives, diagnostics, actuator limits.
#[pyclass(module = "amtc._core", frozen)]
#[derive(Clone)]
struct Helicopter {
    inner: CoreHelicopter,
    source: String,
}

#[pymethods]
impl Helicopter {
    /// A built-in vehicle by name (`"rmax"`).
    #[staticmethod]
    fn builtin(name: &str) -> PyResult<Self> {
        let p = VehicleParams::builtin(name).map_err(to_py_err)?;
        Ok(Helicopter {
            inner: CoreHelicopter::new(p),
            source: name.to_string(),
        })
    }

    /// A vehicle from TOML text; `source_name` names the file in errors.
    #[staticmethod]
    fn from_toml(text: &str, source_name: &str) -> PyResult<Self> {
        let p = VehicleParams::from_toml_str(text, source_name).map_err(to_py_err)?;
        Ok(Helicopter {
            inner: CoreHelicopter::new(p),
            source: source_name.to_string(),
        })
    }

    /// The same vehicle at another gross weight, lb.
    fn with_weight_lb(&self, weight_lb: f64) -> PyResult<Self> {
        let p = self
            .inner
            .params()
            .with_weight_lb(weight_lb)
            .map_err(to_py_err)?;
        Ok(Helicopter {
            inner: CoreHelicopter::new(p),
            source: self.source.clone(),
        })
    }

    /// The same vehicle with a design-model mismatch: inertias, main-rotor lift slope
    /// and engine torque scaled.
    fn with_mismatch(
        &self,
        inertia_scale: f64,
        lift_slope_scale: f64,
        engine_torque_scale: f64,
    ) -> PyResult<Self> {
        let p = self
            .inner
            .params()
            .with_mismatch(inertia_scale, lift_slope_scale, engine_torque_scale)
            .map_err(to_py_err)?;
        Ok(Helicopter {
            inner: CoreHelicopter::new(p),
            source: format!("{} (mismatched)", self.source),
        })
    }

    /// The vehicle's parameters as TOML text.
    fn to_toml(&self) -> PyResult<String> {
        self.inner.params().to_toml_string().map_err(to_py_err)
    }

    /// Where the vehicle came from (built-in name or file).
    #[getter]
    fn source(&self) -> String {
        self.source.clone()
    }

    /// Nominal rotor speed, rpm.
    #[getter]
    fn nominal_rpm(&self) -> f64 {
        self.inner.nominal_rpm()
    }

    /// Gross weight, lb.
    #[getter]
    fn weight_lb(&self) -> f64 {
        self.inner.params().weight_lb()
    }

    /// Top level-flight speed the vehicle is trimmed up to, ft/s.
    #[getter]
    fn top_speed_ft_s(&self) -> f64 {
        self.inner.params().performance.top_speed_ft_s
    }

    /// `ẋ = f(x, u, wind)`: the 13 state derivatives.
    #[pyo3(signature = (x, u, wind_ned_ft_s=None))]
    fn derivatives<'py>(
        &self,
        py: Python<'py>,
        x: PyReadonlyArray1<'py, f64>,
        u: PyReadonlyArray1<'py, f64>,
        wind_ned_ft_s: Option<PyReadonlyArray1<'py, f64>>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let x = vec_n::<NX>(&x, "x")?;
        let u = vec_n::<NU>(&u, "u")?;
        let w = wind_arg(wind_ned_ft_s.as_ref())?;
        Ok(to_np(py, &self.inner.derivatives(&x, &u, &w)))
    }

    /// Names of the truth model's hidden states (empty without the truth-model tables).
    #[getter]
    fn hidden_names(&self) -> Vec<&'static str> {
        if self.inner.has_hidden_states() {
            amtc_core::plant::HIDDEN_NAMES.to_vec()
        } else {
            Vec::new()
        }
    }

    /// Transport delay between command and servo input, s (0 without the truth model).
    #[getter]
    fn transport_delay_s(&self) -> f64 {
        self.inner.transport_delay_s()
    }

    /// Quasi-steady hidden states at `(x, u)` (the residualized model's).
    #[pyo3(signature = (x, u, wind_ned_ft_s=None))]
    fn equilibrium_hidden<'py>(
        &self,
        py: Python<'py>,
        x: PyReadonlyArray1<'py, f64>,
        u: PyReadonlyArray1<'py, f64>,
        wind_ned_ft_s: Option<PyReadonlyArray1<'py, f64>>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let x = vec_n::<NX>(&x, "x")?;
        let u = vec_n::<NU>(&u, "u")?;
        let w = wind_arg(wind_ned_ft_s.as_ref())?;
        Ok(to_np(py, &self.inner.equilibrium_hidden(&x, &u, &w)))
    }

    /// The truth model's derivatives at the full state `xf = [x (13), hidden]` with the
    /// servo-input command `u`: `[ẋ, ḣ]`.
    #[pyo3(signature = (xf, u, wind_ned_ft_s=None))]
    fn derivatives_full<'py>(
        &self,
        py: Python<'py>,
        xf: PyReadonlyArray1<'py, f64>,
        u: PyReadonlyArray1<'py, f64>,
        wind_ned_ft_s: Option<PyReadonlyArray1<'py, f64>>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        use amtc_core::plant::{Hidden, NXF};
        let xf = vec_n::<NXF>(&xf, "xf")?;
        let u = vec_n::<NU>(&u, "u")?;
        let w = wind_arg(wind_ned_ft_s.as_ref())?;
        let x = State::from_fn(|i, _| xf[i]);
        let h = Hidden::from_fn(|i, _| xf[NX + i]);
        let mut d = Diagnostics::default();
        let (xd, hd) = self.inner.evaluate_full(&x, &h, &u, &w, &mut d);
        let out =
            nalgebra::SVector::<f64, NXF>::from_fn(|i, _| if i < NX { xd[i] } else { hd[i - NX] });
        Ok(to_np(py, &out))
    }

    /// Forces, moments, powers and rotor quantities at `(x, u)` as a dict.
    #[pyo3(signature = (x, u, wind_ned_ft_s=None))]
    fn diagnostics<'py>(
        &self,
        py: Python<'py>,
        x: PyReadonlyArray1<'py, f64>,
        u: PyReadonlyArray1<'py, f64>,
        wind_ned_ft_s: Option<PyReadonlyArray1<'py, f64>>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let x = vec_n::<NX>(&x, "x")?;
        let u = vec_n::<NU>(&u, "u")?;
        let w = wind_arg(wind_ned_ft_s.as_ref())?;
        let mut d = Diagnostics::default();
        self.inner.evaluate(&x, &u, &w, &mut d);
        let out = PyDict::new(py);
        out.set_item("main_thrust_lbf", d.main_thrust_lbf)?;
        out.set_item("main_inflow_ft_s", d.main_inflow_ft_s)?;
        out.set_item("main_torque_ft_lbf", d.main_torque_ft_lbf)?;
        out.set_item("main_power_hp", d.main_power_hp)?;
        out.set_item("main_induced_power_hp", d.main_induced_power_hp)?;
        out.set_item("main_profile_power_hp", d.main_profile_power_hp)?;
        out.set_item("tail_thrust_lbf", d.tail_thrust_lbf)?;
        out.set_item("tail_power_hp", d.tail_power_hp)?;
        out.set_item("shaft_power_hp", d.shaft_power_hp)?;
        out.set_item("engine_power_hp", d.engine_power_hp)?;
        out.set_item("advance_ratio", d.advance_ratio)?;
        out.set_item("force_body_lbf", d.force_body_lbf.as_slice().to_vec())?;
        out.set_item(
            "moment_body_ft_lbf",
            d.moment_body_ft_lbf.as_slice().to_vec(),
        )?;
        Ok(out)
    }

    /// Actuator limits: dict with `min`, `max`, `rate_per_s` (5 each).
    fn limits<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let l = self.inner.limits();
        let out = PyDict::new(py);
        out.set_item("min", to_np(py, &l.min))?;
        out.set_item("max", to_np(py, &l.max))?;
        out.set_item("rate_per_s", to_np(py, &l.rate_per_s))?;
        Ok(out)
    }
}

/// The flight graph of a `SimConfig` as data: `{"boxes": [{"name", "kind", "period_s",
/// "phase"}, …] (firing order), "links": [{"from_box", "from_port", "to_box", "to_port",
/// "wire_kind"}, …]}`.
#[pyfunction]
fn flight_graph<'py>(py: Python<'py>, config_json: &str) -> PyResult<Bound<'py, PyDict>> {
    let cfg: SimConfig = serde_json::from_str(config_json)
        .map_err(|e| ConfigError::new_err(format!("simulation config: {e}")))?;
    let parts = flight::FlightParts::new(&cfg).map_err(to_py_err)?;
    let g = parts.graph_description().map_err(to_py_err)?;
    let out = PyDict::new(py);
    let boxes = pyo3::types::PyList::empty(py);
    for (b, period) in &g.boxes {
        let d = PyDict::new(py);
        d.set_item("name", b.name)?;
        d.set_item("kind", b.kind)?;
        d.set_item("period_s", *period)?;
        d.set_item("phase", b.phase)?;
        d.set_item("required", b.required.to_vec())?;
        d.set_item("fires_on", b.fires_on.to_vec())?;
        boxes.append(d)?;
    }
    let links = pyo3::types::PyList::empty(py);
    for l in &g.links {
        let d = PyDict::new(py);
        d.set_item("from_box", &l.from_box)?;
        d.set_item("from_port", &l.from_port)?;
        d.set_item("to_box", &l.to_box)?;
        d.set_item("to_port", &l.to_port)?;
        d.set_item("wire_kind", l.wire_kind)?;
        links.append(d)?;
    }
    out.set_item("boxes", boxes)?;
    out.set_item("links", links)?;
    Ok(out)
}

/// Mode memberships from JSON `[{"name", "x_trim" (13), "sigma" (13)}, …]`.
fn parse_modes(modes_json: &str) -> PyResult<Vec<(String, amtc_core::control::ModeMembership)>> {
    #[derive(serde::Deserialize)]
    struct M {
        name: String,
        x_trim: [f64; NX],
        sigma: [f64; NX],
    }
    let modes: Vec<M> = serde_json::from_str(modes_json)
        .map_err(|e| ConfigError::new_err(format!("modes: {e}")))?;
    let mut set = Vec::with_capacity(modes.len());
    for m in &modes {
        let mm = amtc_core::control::ModeMembership::new(
            State::from_column_slice(&m.x_trim),
            State::from_column_slice(&m.sigma),
        )
        .map_err(to_py_err)?;
        set.push((m.name.clone(), mm));
    }
    Ok(set)
}

/// Check a mode set at load (SPEC §6): the regions μ ≥ 0.5 must not overlap. Takes JSON
/// `[{"name", "x_trim" (13), "sigma" (13)}, …]`; raises `ConfigError` naming the two modes.
#[pyfunction]
fn check_modes_disjoint(modes_json: &str) -> PyResult<()> {
    let set = parse_modes(modes_json)?;
    amtc_core::control::check_modes_disjoint(&set).map_err(to_py_err)
}

/// For each row of `x` (N × 13, NED states): True when no mode's region μ ≥ 0.5 holds it —
/// the transition region, by the mode transition manager's own test (SPEC §6).
#[pyfunction]
fn transition_region_mask<'py>(
    py: Python<'py>,
    modes_json: &str,
    x: PyReadonlyArray2<'py, f64>,
) -> PyResult<Bound<'py, PyArray1<bool>>> {
    let set = parse_modes(modes_json)?;
    let x = x.as_array();
    if x.ncols() != NX {
        return Err(ConfigError::new_err(format!(
            "x: {} columns, expected {NX}",
            x.ncols()
        )));
    }
    let out: Vec<bool> = x
        .rows()
        .into_iter()
        .map(|r| {
            let s = State::from_iterator(r.iter().copied());
            !set.iter().any(|(_, m)| m.in_region(&s))
        })
        .collect();
    Ok(PyArray1::from_vec(py, out))
}

/// Train the active control model of the transition between two modes (SPEC §6): JSON
/// `{"name", "x_trim", "sigma"}` for each; returns the ACM as JSON (design files keep it).
#[pyfunction]
#[pyo3(signature = (mode_i_json, mode_j_json, samples=400, n_rules=7, seed=1))]
fn train_acm(
    mode_i_json: &str,
    mode_j_json: &str,
    samples: usize,
    n_rules: usize,
    seed: u64,
) -> PyResult<String> {
    #[derive(serde::Deserialize)]
    struct M {
        #[allow(dead_code)]
        name: String,
        x_trim: [f64; NX],
        sigma: [f64; NX],
    }
    let parse = |t: &str| -> PyResult<amtc_core::control::ModeMembership> {
        let m: M =
            serde_json::from_str(t).map_err(|e| ConfigError::new_err(format!("mode: {e}")))?;
        amtc_core::control::ModeMembership::new(
            State::from_column_slice(&m.x_trim),
            State::from_column_slice(&m.sigma),
        )
        .map_err(to_py_err)
    };
    let (mi, mj) = (parse(mode_i_json)?, parse(mode_j_json)?);
    let acm = amtc_core::control::ActiveControlModel::train(&mi, &mj, samples, n_rules, seed)
        .map_err(to_py_err)?;
    serde_json::to_string(&acm).map_err(|e| SolverError::new_err(format!("acm: {e}")))
}

/// Pre-train the active plant model of a transition (SPEC §7) on the design vehicle
/// around the two mode trims `(x_i, u_i)`, `(x_j, u_j)`; returns the APM as JSON (design
/// files keep it) — see `ActivePlantModel::pretrain`.
#[pyfunction]
#[pyo3(signature = (heli, x_i, u_i, x_j, u_j, dt_s, samples=3000, n_rules=6, seed=1))]
#[allow(clippy::too_many_arguments)]
fn pretrain_apm<'py>(
    py: Python<'py>,
    heli: &Helicopter,
    x_i: PyReadonlyArray1<'py, f64>,
    u_i: PyReadonlyArray1<'py, f64>,
    x_j: PyReadonlyArray1<'py, f64>,
    u_j: PyReadonlyArray1<'py, f64>,
    dt_s: f64,
    samples: usize,
    n_rules: usize,
    seed: u64,
) -> PyResult<String> {
    let trims = [
        (vec_n::<NX>(&x_i, "x_i")?, vec_n::<NU>(&u_i, "u_i")?),
        (vec_n::<NX>(&x_j, "x_j")?, vec_n::<NU>(&u_j, "u_j")?),
    ];
    let h = heli.inner.clone();
    let apm = py
        .detach(|| {
            amtc_core::adaptation::ActivePlantModel::pretrain(
                &h, &trims, dt_s, samples, n_rules, seed,
            )
        })
        .map_err(to_py_err)?;
    serde_json::to_string(&apm).map_err(|e| SolverError::new_err(format!("apm: {e}")))
}

/// Relative one-step prediction error of an APM (JSON) on fresh plant data around the two
/// trims (`generate_plant_data` with `seed`): RMS error over RMS increment (for tests).
#[pyfunction]
#[pyo3(signature = (apm_json, heli, x_i, u_i, x_j, u_j, dt_s, samples=500, seed=99))]
#[allow(clippy::too_many_arguments)]
fn apm_relative_error<'py>(
    apm_json: &str,
    heli: &Helicopter,
    x_i: PyReadonlyArray1<'py, f64>,
    u_i: PyReadonlyArray1<'py, f64>,
    x_j: PyReadonlyArray1<'py, f64>,
    u_j: PyReadonlyArray1<'py, f64>,
    dt_s: f64,
    samples: usize,
    seed: u64,
) -> PyResult<f64> {
    let apm: amtc_core::adaptation::ActivePlantModel =
        serde_json::from_str(apm_json).map_err(|e| ConfigError::new_err(format!("apm: {e}")))?;
    let trims = [
        (vec_n::<NX>(&x_i, "x_i")?, vec_n::<NU>(&u_i, "u_i")?),
        (vec_n::<NX>(&x_j, "x_j")?, vec_n::<NU>(&u_j, "u_j")?),
    ];
    let data = amtc_core::adaptation::generate_plant_data(
        &heli.inner,
        &trims,
        dt_s,
        samples,
        seed,
        &amtc_core::adaptation::PerturbationConfig::default(),
    )
    .map_err(to_py_err)?;
    Ok(apm.relative_error(&data))
}

/// Blending gain α of a trained ACM (JSON) at state `x` (for tests and reports).
#[pyfunction]
fn acm_alpha(acm_json: &str, x: PyReadonlyArray1<'_, f64>) -> PyResult<f64> {
    let acm: amtc_core::control::ActiveControlModel =
        serde_json::from_str(acm_json).map_err(|e| ConfigError::new_err(format!("acm: {e}")))?;
    Ok(acm.alpha(&vec_n::<NX>(&x, "x")?))
}

/// α of a trained ACM (JSON, read once) at each row of `x` (n × 13) where `mask` is
/// true, NaN elsewhere: [`acm_alpha`] row by row, in one call (the report's and the MCAP
/// log's "α without adaptation" curve).
#[pyfunction]
fn acm_alpha_rows<'py>(
    py: Python<'py>,
    acm_json: &str,
    x: PyReadonlyArray2<'_, f64>,
    mask: PyReadonlyArray1<'_, bool>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let acm: amtc_core::control::ActiveControlModel =
        serde_json::from_str(acm_json).map_err(|e| ConfigError::new_err(format!("acm: {e}")))?;
    let a = x.as_array();
    let m = mask.as_array();
    if a.ncols() != NX || m.len() != a.nrows() {
        return Err(ConfigError::new_err(format!(
            "x: expected n × {NX} rows and n flags, got {:?} and {}",
            a.dim(),
            m.len()
        )));
    }
    let out: Vec<f64> = a
        .rows()
        .into_iter()
        .zip(m.iter())
        .map(|(row, &on)| {
            if on {
                acm.alpha(&nalgebra::SVector::<f64, NX>::from_iterator(
                    row.iter().copied(),
                ))
            } else {
                f64::NAN
            }
        })
        .collect();
    Ok(PyArray1::from_vec(py, out))
}

/// Names of the built-in vehicles.
#[pyfunction]
fn builtin_vehicles() -> Vec<&'static str> {
    VehicleParams::BUILTINS.to_vec()
}

/// The validated range of a vehicle (its file's `[validated_range]` table, or the
/// defaults): `{max_steady_wind_ft_s, max_turbulence_ft_s, min_weight_lb, max_weight_lb}`.
/// `toml_text` None: the built-in vehicle `name`.
#[pyfunction]
#[pyo3(signature = (name, toml_text=None))]
fn validated_range(
    name: &str,
    toml_text: Option<&str>,
) -> PyResult<std::collections::BTreeMap<&'static str, f64>> {
    use amtc_core::plant::validated_range::ValidatedRange;
    let r = match toml_text {
        Some(t) => ValidatedRange::from_toml_str(t, name),
        None => ValidatedRange::builtin(name),
    }
    .map_err(to_py_err)?;
    Ok([
        ("max_steady_wind_ft_s", r.max_steady_wind_ft_s),
        ("max_turbulence_ft_s", r.max_turbulence_ft_s),
        ("min_weight_lb", r.min_weight_lb),
        ("max_weight_lb", r.max_weight_lb),
    ]
    .into_iter()
    .collect())
}

/// Wrap an angle to (−π, π].
#[pyfunction]
fn wrap_pi(a: f64) -> f64 {
    amtc_core::angles::wrap_pi(a)
}

fn mat_k(k: &PyReadonlyArray2<'_, f64>) -> PyResult<MatK> {
    let a = k.as_array();
    if a.shape() != [NU, NX] {
        return Err(ConfigError::new_err(format!(
            "K: expected shape (5, 13), got {:?}",
            a.shape()
        )));
    }
    Ok(MatK::from_fn(|r, c| a[[r, c]]))
}

/// Fly a hold under one local controller (`amtc hold`): returns dict of arrays
/// `t_s` (n), `x` (n×13), `x_d` (n×13), `u` (n×5), `saturated` (n).
#[pyfunction]
#[pyo3(signature = (heli, k, x_trim, u_trim, x0, x_ref, seconds, dt_s))]
#[allow(clippy::too_many_arguments)]
fn fly_hold<'py>(
    py: Python<'py>,
    heli: &Helicopter,
    k: PyReadonlyArray2<'py, f64>,
    x_trim: PyReadonlyArray1<'py, f64>,
    u_trim: PyReadonlyArray1<'py, f64>,
    x0: PyReadonlyArray1<'py, f64>,
    x_ref: PyReadonlyArray1<'py, f64>,
    seconds: f64,
    dt_s: f64,
) -> PyResult<Bound<'py, PyDict>> {
    let ctrl = LocalController::new(
        "hold",
        mat_k(&k)?,
        vec_n::<NX>(&x_trim, "x_trim")?,
        vec_n::<NU>(&u_trim, "u_trim")?,
    )
    .map_err(to_py_err)?;
    let x0 = vec_n::<NX>(&x0, "x0")?;
    let x_ref = vec_n::<NX>(&x_ref, "x_ref")?;
    let u0: Input = ctrl.u_trim;
    let heli = heli.inner.clone();
    let run = py
        .detach(|| {
            flight::fly_hold(
                heli,
                &ctrl,
                &x0,
                &u0,
                &x_ref,
                seconds,
                dt_s,
                WindModel::calm(),
            )
        })
        .map_err(to_py_err)?;
    let n = run.t_s.len();
    let rows =
        |v: &Vec<State>| -> Vec<Vec<f64>> { v.iter().map(|s| s.as_slice().to_vec()).collect() };
    let out = PyDict::new(py);
    out.set_item("t_s", PyArray1::from_slice(py, &run.t_s))?;
    out.set_item("x", PyArray2::from_vec2(py, &rows(&run.x))?)?;
    out.set_item("x_d", PyArray2::from_vec2(py, &rows(&run.x_d))?)?;
    let us: Vec<Vec<f64>> = run.u.iter().map(|s| s.as_slice().to_vec()).collect();
    out.set_item("u", PyArray2::from_vec2(py, &us)?)?;
    out.set_item("saturated", run.saturated.clone())?;
    let _ = n;
    Ok(out)
}

/// A software-in-the-loop flight (SPEC §8) built from a JSON configuration (see
/// `amtc.fly`). Step it with `advance_to`, then read `log()` and `events()`.
#[pyclass(module = "amtc._core", unsendable)]
struct Simulation {
    inner: flight::Simulation,
}

#[pymethods]
impl Simulation {
    #[new]
    fn new(config_json: &str) -> PyResult<Self> {
        let cfg: SimConfig = serde_json::from_str(config_json)
            .map_err(|e| ConfigError::new_err(format!("simulation config: {e}")))?;
        Ok(Simulation {
            inner: flight::Simulation::new(&cfg).map_err(to_py_err)?,
        })
    }

    /// Run to simulated time `t_s` or the end of the flight; True when the flight ended.
    fn advance_to(&mut self, py: Python<'_>, t_s: f64) -> bool {
        let inner = &mut self.inner;
        py.detach(|| inner.advance_to(t_s))
    }

    /// Simulated time, s.
    #[getter]
    fn time_s(&self) -> f64 {
        self.inner.time_s()
    }

    /// The log rows not yet taken by `take_log` as an (n, LOG_WIDTH) array.
    fn log<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let flat = self.inner.log();
        let n = flat.len() / flight::LOG_WIDTH;
        let a = PyArray1::from_slice(py, flat);
        a.reshape([n, flight::LOG_WIDTH])
    }

    /// The rows logged since the last call, as an (n, LOG_WIDTH) array; the simulation
    /// keeps none of them (bounded memory for a long flight written out as it goes).
    fn take_log<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let mut flat = Vec::new();
        self.inner.take_log(&mut flat);
        let n = flat.len() / flight::LOG_WIDTH;
        let a = PyArray1::from_vec(py, flat);
        a.reshape([n, flight::LOG_WIDTH])
    }

    /// Events as a list of `(t_s, component, kind, message)`.
    fn events(&self) -> Vec<(f64, String, String, String)> {
        self.inner.events().to_vec()
    }

    /// Labels of the mode codes in the log.
    fn mode_labels(&self) -> Vec<String> {
        self.inner.mode_labels().to_vec()
    }

    /// Task counts: dict total, succeeded, failed, preempted.
    fn counts<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let c = self.inner.counts();
        let d = PyDict::new(py);
        d.set_item("total", c.total)?;
        d.set_item("succeeded", c.succeeded)?;
        d.set_item("failed", c.failed)?;
        d.set_item("preempted", c.preempted)?;
        Ok(d)
    }

    /// The mission ran out of tasks.
    fn mission_done(&self) -> bool {
        self.inner.mission_done()
    }

    /// The vehicle left the geofence.
    fn geofence_violated(&self) -> bool {
        self.inner.geofence_violated()
    }

    /// A snapshot of the whole flight (all component states, ports, log length).
    fn snapshot(&self) -> SimSnapshot {
        SimSnapshot {
            inner: self.inner.snapshot(),
        }
    }

    /// Go back to a snapshot of this flight.
    fn restore(&mut self, snap: &SimSnapshot) -> PyResult<()> {
        self.inner.restore(&snap.inner).map_err(to_py_err)
    }

    /// The fault that ended the flight, if any.
    fn fault(&self) -> Option<String> {
        self.inner.fault().map(str::to_string)
    }

    /// The adaptation mechanism's state: dict `control`, `plant` (switches now),
    /// `acm_updates`, `apm_updates`, `frozen_events`, `residual` (`max_normalized`,
    /// `rms_normalized`: |r|/range of SPEC §7 step 8); None without adaptation.
    fn adaptation_counts<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        let Some(a) = self.inner.adaptation() else {
            return Ok(None);
        };
        let c = a.counts();
        let (control, plant) = a.switches_on();
        let d = PyDict::new(py);
        d.set_item("control", control)?;
        d.set_item("plant", plant)?;
        d.set_item("acm_updates", c.acm_updates)?;
        d.set_item("apm_updates", c.apm_updates)?;
        d.set_item("frozen_events", c.frozen_events)?;
        let (r_max, r_rms) = a.residual_stats();
        let r = PyDict::new(py);
        r.set_item("max_normalized", r_max)?;
        r.set_item("rms_normalized", r_rms)?;
        d.set_item("residual", r)?;
        Ok(Some(d))
    }

    /// The adaptation mechanism's current (adapted) ACM of transition `(i, j)` (mode
    /// indices, i < j) as JSON; None without adaptation of that transition.
    fn adaptation_acm(&self, i: usize, j: usize) -> PyResult<Option<String>> {
        let Some(acm) = self.inner.adaptation().and_then(|a| a.acm(i, j)) else {
            return Ok(None);
        };
        serde_json::to_string(acm)
            .map(Some)
            .map_err(|e| SolverError::new_err(format!("acm: {e}")))
    }
}

/// An opaque snapshot of a [`Simulation`].
#[pyclass(module = "amtc._core", unsendable)]
struct SimSnapshot {
    inner: amtc_core::flight::SimSnapshot,
}

/// The adaptation's `status` port (8 values, NaN-able ones included) as its wire body.
#[pyfunction]
fn adapt_status_to_wire(port: Vec<f64>) -> PyResult<Vec<f64>> {
    let mut body = vec![0.0; flight::wire::ADAPT_STATUS_FIELDS.len()];
    if !flight::wire::adapt_status_to_wire(&port, &mut body) {
        return Err(ConfigError::new_err(format!(
            "adaptation status: {} values, expected {}",
            port.len(),
            flight::wire::ADAPT_STATUS_PORT.len()
        )));
    }
    Ok(body)
}

/// Inverse of `adapt_status_to_wire` (NaN where the body's flag is off).
#[pyfunction]
fn adapt_status_from_wire(body: Vec<f64>) -> PyResult<Vec<f64>> {
    let mut port = vec![0.0; flight::wire::ADAPT_STATUS_PORT.len()];
    if !flight::wire::adapt_status_from_wire(&body, &mut port) {
        return Err(ConfigError::new_err(format!(
            "adaptation status body: {} values, expected {}",
            body.len(),
            flight::wire::ADAPT_STATUS_FIELDS.len()
        )));
    }
    Ok(port)
}

/// The controller's mode port `[code, α]` as the MODE body `[code, has_alpha, alpha]`.
#[pyfunction]
fn mode_to_wire(mode: Vec<f64>) -> Vec<f64> {
    flight::wire::mode_to_wire(&mode).to_vec()
}

/// Inverse of `mode_to_wire`: `[code, α]` (α NaN without the flag).
#[pyfunction]
fn mode_from_wire(body: Vec<f64>) -> Vec<f64> {
    flight::wire::mode_from_wire(&body).to_vec()
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    host::register(m)?;
    mcap_log::register(m)?;
    csv_log::register(m)?;
    zoh::register(m)?;
    m.add_class::<Helicopter>()?;
    m.add_class::<Simulation>()?;
    m.add_class::<SimSnapshot>()?;
    m.add_function(wrap_pyfunction!(builtin_vehicles, m)?)?;
    m.add_function(wrap_pyfunction!(validated_range, m)?)?;
    m.add_function(wrap_pyfunction!(wrap_pi, m)?)?;
    m.add_function(wrap_pyfunction!(fly_hold, m)?)?;
    m.add_function(wrap_pyfunction!(check_modes_disjoint, m)?)?;
    m.add_function(wrap_pyfunction!(transition_region_mask, m)?)?;
    m.add_function(wrap_pyfunction!(flight_graph, m)?)?;
    m.add(
        "FLIGHT_BOXES",
        flight::BOXES.iter().map(|b| b.name).collect::<Vec<_>>(),
    )?;
    m.add_function(wrap_pyfunction!(train_acm, m)?)?;
    m.add_function(wrap_pyfunction!(acm_alpha, m)?)?;
    m.add_function(wrap_pyfunction!(acm_alpha_rows, m)?)?;
    m.add_function(wrap_pyfunction!(pretrain_apm, m)?)?;
    m.add_function(wrap_pyfunction!(apm_relative_error, m)?)?;
    m.add("STATE_NAMES", CORE_STATE_NAMES.to_vec())?;
    m.add("INPUT_NAMES", CORE_INPUT_NAMES.to_vec())?;
    m.add("LOG_WIDTH", flight::LOG_WIDTH)?;
    m.add("LOG_COLUMNS", flight::LOG_COLUMNS.to_vec())?;
    let kinds = pyo3::types::PyList::empty(m.py());
    for k in flight::wire::WIRE_KINDS {
        let d = PyDict::new(m.py());
        d.set_item("name", k.name)?;
        d.set_item("code", k.code)?;
        d.set_item("topic", k.topic)?;
        d.set_item(
            "size",
            if k.text || k.variable {
                None
            } else {
                Some(k.size)
            },
        )?;
        d.set_item("variable", k.variable)?;
        d.set_item("text", k.text)?;
        let fields = PyDict::new(m.py());
        for fl in k.fields {
            fields.set_item(fl.name, (fl.offset, fl.len))?;
        }
        d.set_item("fields", fields)?;
        d.set_item("publishers", flight::wire::wire_publishers(k.name))?;
        kinds.append(d)?;
    }
    let header = pyo3::types::PyList::empty(m.py());
    for f in flight::wire::WIRE_HEADER {
        header.append((f.name, f.offset, f.len, f.ty))?;
    }
    m.add("WIRE_HEADER", header)?;
    m.add("WIRE_HEADER_SIZE", flight::wire::WIRE_HEADER_SIZE)?;
    m.add("BUS_ROLES", flight::wire::BUS_ROLES.to_vec())?;
    m.add(
        "ADAPT_STATUS_PORT",
        flight::wire::ADAPT_STATUS_PORT.to_vec(),
    )?;
    m.add_function(wrap_pyfunction!(adapt_status_to_wire, m)?)?;
    m.add_function(wrap_pyfunction!(adapt_status_from_wire, m)?)?;
    m.add_function(wrap_pyfunction!(mode_to_wire, m)?)?;
    m.add_function(wrap_pyfunction!(mode_from_wire, m)?)?;
    m.add("WIRE_KINDS", kinds)?;
    m.add("WIRE_VERSION", flight::wire::WIRE_VERSION)?;
    m.add(
        "WIRE_MAGIC",
        pyo3::types::PyBytes::new(m.py(), flight::wire::WIRE_MAGIC),
    )?;
    let ix = PyDict::new(m.py());
    for (name, i) in amtc_core::state::ix::ALL {
        ix.set_item(name, i)?;
    }
    m.add("STATE_INDEX", ix)?;
    m.add("CONTROLLERS", flight::CONTROLLERS.to_vec())?;
    Ok(())
}
