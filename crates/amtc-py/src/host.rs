//! `amtc._core.ComponentHost`: one flight component run on its own (see
//! `amtc_core::flight::host`). Converts types and delegates; the middleware lives in Python.

use numpy::{PyArray1, PyArrayMethods, PyReadonlyArray1};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use std::sync::{Mutex, MutexGuard, PoisonError};

use amtc_core::flight::host;
use amtc_core::flight::SimConfig;
use amtc_core::runtime::EventKind;

use crate::{to_py_err, ConfigError};

/// One component of a flight (`high_level`, `mid_level`, `controller` or `vehicle`) in a
/// graph of its own, its inputs set from outside before each `step()`.
///
/// Usable from any thread (a distributed component may fire from its bus callback): the
/// host sits behind a mutex, taken by every method (never contended: the caller
/// serialises its firings; Python's GIL serialises the calls anyway).
#[pyclass(module = "amtc._core")]
pub struct ComponentHost {
    inner: Mutex<host::ComponentHost>,
}

impl ComponentHost {
    /// The host (a poisoned lock is taken as it is: no method panics while holding it).
    fn h(&self) -> MutexGuard<'_, host::ComponentHost> {
        self.inner.lock().unwrap_or_else(PoisonError::into_inner)
    }
}

#[pymethods]
impl ComponentHost {
    #[new]
    fn new(config_json: &str, name: &str) -> PyResult<Self> {
        let cfg: SimConfig = serde_json::from_str(config_json)
            .map_err(|e| ConfigError::new_err(format!("simulation config: {e}")))?;
        Ok(ComponentHost {
            inner: Mutex::new(host::ComponentHost::new(&cfg, name).map_err(to_py_err)?),
        })
    }

    /// Name of the hosted component.
    #[getter]
    fn name(&self) -> String {
        self.h().name().to_string()
    }

    /// Input ports as `[(name, size), …]`.
    fn input_ports(&self) -> Vec<(String, usize)> {
        self.h()
            .input_ports()
            .into_iter()
            .map(|p| (p.name, p.size))
            .collect()
    }

    /// Output ports as `[(name, size), …]`.
    fn output_ports(&self) -> Vec<(String, usize)> {
        self.h()
            .output_ports()
            .into_iter()
            .map(|p| (p.name, p.size))
            .collect()
    }

    /// Set input `port` (held until set again).
    fn set_input(&mut self, port: &str, values: PyReadonlyArray1<'_, f64>) -> PyResult<()> {
        let s = values
            .as_slice()
            .map_err(|_| PyValueError::new_err("values: array must be contiguous"))?;
        self.h().set_input(port, s).map_err(to_py_err)
    }

    /// Set input `port` from a bus message if plausible (the core's `Envelope`); an
    /// implausible one is dropped, counted and logged. Returns whether it was taken.
    fn offer_input(&mut self, port: &str, values: PyReadonlyArray1<'_, f64>) -> PyResult<bool> {
        let s = values
            .as_slice()
            .map_err(|_| PyValueError::new_err("values: array must be contiguous"))?;
        self.h().offer_input(port, s).map_err(to_py_err)
    }

    /// Implausible messages dropped so far: `{port: count}`.
    fn implausible_counts(&self) -> std::collections::BTreeMap<String, u64> {
        self.h().implausible_counts().into_iter().collect()
    }

    /// Current value of input `port`.
    fn input<'py>(&self, py: Python<'py>, port: &str) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let h = self.h();
        let v = h
            .input(port)
            .ok_or_else(|| ConfigError::new_err(format!("no input port {port:?}")))?;
        Ok(PyArray1::from_slice(py, v))
    }

    /// Current value of output `port`.
    fn output<'py>(&self, py: Python<'py>, port: &str) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let h = self.h();
        let v = h
            .output(port)
            .ok_or_else(|| ConfigError::new_err(format!("no output port {port:?}")))?;
        Ok(PyArray1::from_slice(py, v))
    }

    /// Advance one host period (the component's period; the control period for the
    /// vehicle). False once the component has faulted.
    fn step(&mut self) -> bool {
        self.h().step()
    }

    /// Advance `n` base ticks. False once the component has faulted.
    fn step_ticks(&mut self, n: u32) -> bool {
        self.h().step_ticks_n(n)
    }

    /// Local simulated time (of the next tick), s.
    #[getter]
    fn time_s(&self) -> f64 {
        self.h().time_s()
    }

    /// The component's own period, s.
    #[getter]
    fn period_s(&self) -> f64 {
        self.h().period_s()
    }

    /// The period one `step()` advances, s.
    #[getter]
    fn step_period_s(&self) -> f64 {
        self.h().step_period_s()
    }

    /// Control period of the flight, s.
    #[getter]
    fn control_period_s(&self) -> f64 {
        self.h().control_period_s()
    }

    /// Events since the last call: `[(local t_s, component, kind, message), …]`.
    fn events(&mut self) -> Vec<(f64, String, String, String)> {
        self.h().drain_events()
    }

    /// Log an event (kind `info`, `warning`, `fault` or `reconfig`), stamped now.
    fn push_event(&mut self, source: &str, kind: &str, message: String) -> PyResult<()> {
        let k = match kind {
            "info" => EventKind::Info,
            "warning" => EventKind::Warning,
            "fault" => EventKind::Fault,
            "reconfig" => EventKind::Reconfig,
            other => {
                return Err(ConfigError::new_err(format!(
                    "event kind {other:?}: one of info, warning, fault, reconfig"
                )))
            }
        };
        self.h().push_event(source, k, message);
        Ok(())
    }

    /// The fault that stopped the component, if any.
    fn fault(&self) -> Option<String> {
        self.h().fault().map(str::to_string)
    }

    /// Vehicle: the true state (13).
    fn true_state<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        self.output(py, "true_state")
    }

    /// Vehicle: one control period with its log row (the flight monitor's, as in process):
    /// the set point (13 or 14 values), its task id, the controller's mode `[code, α]`
    /// and the adaptation's APM error. False once the vehicle has faulted.
    fn vehicle_step(
        &mut self,
        setpoint: Vec<f64>,
        task_id: f64,
        mode: Vec<f64>,
        apm_error: f64,
    ) -> PyResult<bool> {
        self.h()
            .vehicle_step(&setpoint, task_id, &mode, apm_error)
            .map_err(to_py_err)
    }

    /// Vehicle: the newest command is `age_s` old (simulated s); from the first call on the
    /// link's failsafe supervises every vehicle step (deadline: the vehicle file's, at
    /// least `floor_s`).
    fn vehicle_command_age(&mut self, age_s: f64, floor_s: f64) -> PyResult<()> {
        self.h()
            .vehicle_command_age(age_s, floor_s)
            .map_err(to_py_err)
    }

    /// Vehicle: the link failsafe's phase, `"passing"`, `"holding"` or `"handing_back"`
    /// (None for another component).
    fn failsafe_phase(&self) -> Option<&'static str> {
        use amtc_core::flight::FailsafePhase;
        self.h().failsafe_phase().map(|p| match p {
            FailsafePhase::Passing => "passing",
            FailsafePhase::Holding => "holding",
            FailsafePhase::HandingBack => "handing_back",
        })
    }

    /// Vehicle: the log rows so far as an (n, LOG_WIDTH) array.
    fn log<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, numpy::PyArray2<f64>>> {
        let h = self.h();
        let flat = h.log();
        let n = flat.len() / amtc_core::flight::LOG_WIDTH;
        let a = PyArray1::from_slice(py, flat);
        a.reshape([n, amtc_core::flight::LOG_WIDTH])
    }

    /// Vehicle: the log rows from row `start` on (a checkpoint appends only new rows).
    fn log_rows<'py>(
        &self,
        py: Python<'py>,
        start: usize,
    ) -> PyResult<Bound<'py, numpy::PyArray2<f64>>> {
        let w = amtc_core::flight::LOG_WIDTH;
        let h = self.h();
        let flat = h.log();
        let from = (start * w).min(flat.len());
        let a = PyArray1::from_slice(py, &flat[from..]);
        a.reshape([(flat.len() - from) / w, w])
    }

    /// Controller: the set point input is stale (a braking hold to a hover: the vehicle
    /// link's braking path) or
    /// fresh again.
    fn setpoint_stale(&mut self, stale: bool) -> PyResult<()> {
        self.h().setpoint_stale(stale).map_err(to_py_err)
    }

    /// Controller: swap to `controller` at the next task boundary (a bus command).
    fn request_controller_swap(&mut self, controller: &str) -> PyResult<()> {
        self.h()
            .request_controller_swap(controller)
            .map_err(to_py_err)
    }

    /// Controller: the task id that came with the set point (a change carries out a
    /// pending swap).
    fn note_task_id(&mut self, task_id: f64) {
        self.h().note_task_id(task_id)
    }

    /// Vehicle: actuators at a position limit since the last log row (5 bools).
    fn saturated(&self) -> Vec<bool> {
        self.h().saturated().to_vec()
    }

    /// Vehicle: the true state left the geofence.
    fn geofence_violated(&self) -> bool {
        self.h().geofence_violated()
    }

    /// High level: the planner has no task left (None for another component).
    fn mission_done(&self) -> Option<bool> {
        self.h().mission_done()
    }

    /// High level: why the flight ends without completing although the planner is done
    /// (``safety: <breach>; flight ended``), else None.
    fn end_reason(&self) -> Option<String> {
        self.h().end_reason()
    }

    /// High level: `(total, succeeded, failed, preempted)` (None for another component).
    fn counts(&self) -> Option<(u32, u32, u32, u32)> {
        self.h().counts()
    }

    /// Labels of the mode codes.
    fn mode_labels(&self) -> Vec<String> {
        self.h().mode_labels().to_vec()
    }

    /// Controller: swap the implementation (`hover-lqr`, `switched`, …) between ticks.
    fn replace_controller(&mut self, controller: &str) -> PyResult<()> {
        self.h().replace_controller(controller).map_err(to_py_err)
    }
    /// True when the flight has an adaptation mechanism (a fifth component).
    fn has_adaptation(&self) -> bool {
        self.h().has_adaptation()
    }

    /// The flight's components in firing order (with `adaptation` when it has one).
    fn components(&self) -> Vec<String> {
        self.h()
            .components()
            .into_iter()
            .map(str::to_string)
            .collect()
    }

    /// Adaptation: dict `control`, `plant` (switches now), `acm_updates`, `apm_updates`,
    /// `frozen_events`; None for another component.
    fn adaptation_counts<'py>(
        &self,
        py: Python<'py>,
    ) -> PyResult<Option<Bound<'py, pyo3::types::PyDict>>> {
        let Some((c, control, plant)) = self.h().adaptation_state() else {
            return Ok(None);
        };
        let d = pyo3::types::PyDict::new(py);
        d.set_item("control", control)?;
        d.set_item("plant", plant)?;
        d.set_item("acm_updates", c.acm_updates)?;
        d.set_item("apm_updates", c.apm_updates)?;
        d.set_item("frozen_events", c.frozen_events)?;
        Ok(Some(d))
    }

    /// Adaptation: switch control and/or plant adaptation (None: unchanged) at the first
    /// firing at or after local time `at_s`.
    #[pyo3(signature = (control, plant, at_s))]
    fn schedule_adaptation_switch(
        &mut self,
        control: Option<bool>,
        plant: Option<bool>,
        at_s: f64,
    ) -> PyResult<()> {
        self.h()
            .schedule_adaptation_switch(control, plant, at_s)
            .map_err(to_py_err)
    }

    /// Adaptation: the inputs had a gap; the next firing learns no plant sample.
    fn adaptation_forget_sample(&mut self) -> bool {
        self.h().adaptation_forget_sample()
    }

    /// Global time of the host's local time 0, s (see `join`, `skip_steps`).
    #[getter]
    fn time_offset_s(&self) -> f64 {
        self.h().time_offset_s()
    }

    /// The flight's time of the next tick (offset + local time), s.
    #[getter]
    fn global_time_s(&self) -> f64 {
        self.h().global_time_s()
    }

    /// Join the flight: the next step stands for global time `t_s`.
    fn join(&mut self, t_s: f64) -> PyResult<()> {
        self.h().join(t_s).map_err(to_py_err)
    }

    /// `n` steps not fired (inputs not ready, or a resync after a pause): the global
    /// clock moves on, the local one stays.
    fn skip_steps(&mut self, n: u32) {
        self.h().skip_steps(n)
    }

    /// Adaptation: switches at global times, JSON `[{"at_s", "control"?, "plant"?}, …]`
    /// (those commanded before a restart), merged with the scenario's.
    fn add_global_switches(&mut self, switches_json: &str) -> PyResult<()> {
        let sw: Vec<amtc_core::adaptation::AdaptationSwitch> = serde_json::from_str(switches_json)
            .map_err(|e| ConfigError::new_err(format!("adaptation switches: {e}")))?;
        self.h().add_global_switches(&sw).map_err(to_py_err)
    }

    /// A message for input `port` kept with its time (pairing by time, `pair_inputs`).
    fn offer_timed_input(
        &mut self,
        port: &str,
        t_s: f64,
        values: PyReadonlyArray1<'_, f64>,
    ) -> PyResult<()> {
        let s = values
            .as_slice()
            .map_err(|_| PyValueError::new_err("values: array must be contiguous"))?;
        self.h().offer_timed_input(port, t_s, s).map_err(to_py_err)
    }

    /// A message older than `deadline_s` (simulated) on `port` is stale.
    fn set_input_deadline(&mut self, port: &str, deadline_s: f64) -> PyResult<()> {
        self.h()
            .set_input_deadline(port, deadline_s)
            .map_err(to_py_err)
    }

    /// Pair the inputs of the step at global time `t_s`: `("ready", None)` with the
    /// inputs set, else `("late" | "stale" | "missing", port)` and nothing set.
    fn pair_inputs(&mut self, t_s: f64, first_start: bool) -> (String, Option<String>) {
        let p = self.h().pair_inputs(t_s, first_start);
        (p.label().to_string(), p.port().map(str::to_string))
    }

    /// High level: queue a re-plan (`how`: append, replace_after_current, replace_now,
    /// clear; `mission_json`: `{"geofence": …, "sections": […]}`) applied at the first
    /// firing at or after local time `at_s`; the planner's verdict is in that firing's
    /// events (`replan rejected, …` on a refusal).
    fn schedule_replan(&mut self, how: &str, mission_json: &str, at_s: f64) -> PyResult<()> {
        self.h()
            .schedule_replan(how, mission_json, at_s)
            .map_err(to_py_err)
    }

    /// Whether this component keeps a state file (`high_level`, `adaptation`).
    fn persists_state(&self) -> bool {
        self.h().persists_state()
    }

    /// Write the component's state file `path` now, atomically; `clock_offset_s` is the
    /// global time of this host's local time 0 (the file holds global times).
    fn save_state(&mut self, path: &str, clock_offset_s: f64) -> PyResult<()> {
        self.h().save_state(path, clock_offset_s).map_err(to_py_err)
    }

    /// Write the state file if the state changed and a write is due (the planner at each
    /// change, the adaptation at most once a simulated second while adapting and when a
    /// transition ends). Returns whether it wrote.
    fn save_state_if_due(&mut self, path: &str, clock_offset_s: f64) -> PyResult<bool> {
        self.h()
            .save_state_if_due(path, clock_offset_s)
            .map_err(to_py_err)
    }

    /// Resume from the state file `path` of an earlier process of this flight; returns a
    /// one-line description (also an event). Raises ConfigError naming the file, field
    /// and value when the file does not fit (nothing changes then).
    fn resume_from(&mut self, path: &str, clock_offset_s: f64) -> PyResult<String> {
        self.h()
            .resume_from(path, clock_offset_s)
            .map_err(to_py_err)
    }

    /// Adaptation: the adapted ACM consequents `{transition: [θ…]}`; None otherwise.
    fn acm_consequents(&self) -> Option<std::collections::BTreeMap<String, Vec<f64>>> {
        self.h().acm_consequents().map(|v| v.into_iter().collect())
    }
}

/// File name of a component's state file in the run directory.
#[pyfunction]
fn state_file_name(component: &str) -> String {
    amtc_core::flight::persist::state_file_name(component)
}

/// Add the host's classes to `amtc._core`.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<ComponentHost>()?;
    m.add_function(wrap_pyfunction!(state_file_name, m)?)?;
    m.add(
        "STATE_FILE_VERSION",
        amtc_core::flight::persist::STATE_VERSION,
    )?;
    m.add(
        "PERSISTED_COMPONENTS",
        amtc_core::flight::persist::PERSISTED_COMPONENTS.to_vec(),
    )?;
    Ok(())
}
