//! The middleware bridge and the component host: one box of the flight graph run on its
//! own, its inputs fed from outside (SPEC §1 (b), §8: one process per component).
//!
//! A [`ComponentHost`] is a two-node graph, `[bridge, <component>]`. The [`Bridge`] has no
//! inputs; its outputs mirror the hosted component's inputs port for port and are written
//! from outside between ticks with [`Graph::set_output`] (the zero-order hold of the
//! runtime keeps them until the next write). The bridge is added first, so every edge
//! `bridge.p → <component>.p` is a forward edge: a value set before a tick is the value
//! the component reads in that tick. The component itself is built by
//! [`FlightParts::component`] from the same [`SimConfig`] as the in-process flight, so
//! the distributed and the lock-step runs execute the same code.
//!
//! The middleware (Zenoh, in `python/amtc/distributed`) stays outside this crate: the core
//! only exposes ports as `f64` slices.
//!
//! Values that arrive from the bus are offered with [`ComponentHost::offer_input`], which
//! range-checks them against the [`Envelope`] first (a well-formed message can still be
//! absurd: a model update with ±1e6 parameters, a state far outside anything the vehicle
//! can fly); an implausible one is dropped — the port keeps its last value — counted per
//! port, and logged (the first per port as a warning event, the rest counted).

use std::any::Any;

use crate::error::{AmtcError, Result};
use crate::flight::persist::{self, ComponentState};
use crate::flight::AcmUpdateMsg;
use crate::flight::{
    stale_setpoint_hover_hold, AdaptationCounts, AdaptationMechanism, AdaptationSwitch,
    ControllerBox, CrashOrLanding, FailsafePhase, FlightMonitor, FlightParts, HighLevel,
    LinkFailsafe, ScheduledReplan, SimConfig, StepSignals, VehicleLink, LOG_WIDTH,
};
use crate::mission::{Mission, ReplanHow};
use crate::runtime::{
    restore_clone, snapshot_clone, Component, ComponentStatus, Connection, EventKind, Graph,
    GraphBuilder, GraphConfig, Inputs, OutputId, Outputs, PortSpec, StepContext,
};
use crate::state::{ix, Input, State, NU, NX};

mod timing;
pub use timing::{Pairing, PAIRING_HISTORY};

/// Name of the bridge node inside a host graph.
pub const BRIDGE_NAME: &str = "bridge";

/// A source of externally set values: no inputs, one output per port of `ports`, fires
/// every tick and writes nothing (its outputs are set by [`Graph::set_output`]).
#[derive(Clone)]
pub struct Bridge {
    outputs: Vec<PortSpec>,
}

impl Bridge {
    /// A bridge whose outputs are `ports` (names, sizes and initial values).
    pub fn new(ports: Vec<PortSpec>) -> Self {
        Bridge { outputs: ports }
    }
}

impl Component for Bridge {
    fn kind(&self) -> &'static str {
        "Bridge"
    }
    fn inputs(&self) -> &[PortSpec] {
        &[]
    }
    fn outputs(&self) -> &[PortSpec] {
        &self.outputs
    }
    fn period_ticks(&self) -> u32 {
        1
    }
    fn step(
        &mut self,
        _ctx: &mut StepContext<'_>,
        _inputs: &Inputs<'_>,
        _outputs: &mut Outputs<'_>,
    ) -> ComponentStatus {
        ComponentStatus::Ok
    }
    fn snapshot(&self) -> Box<dyn Any + Send> {
        snapshot_clone(self)
    }
    fn restore(&mut self, s: &dyn Any) -> Result<()> {
        restore_clone(self, s)
    }
}

/// Plausibility bounds of the values a host accepts from the bus (see the module docs).
///
/// Far wider than any flight: they separate "a vehicle flying, however badly" from
/// "a value nothing can produce", so a refusal is a broken or hostile sender, never a
/// hard manoeuvre. Every check is written so that NaN fails it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Envelope {
    /// Largest horizontal or vertical distance of a position from the start, ft.
    pub max_position_ft: f64,
    /// Largest |roll| and |pitch|, rad.
    pub max_tilt_rad: f64,
    /// Largest |heading|, rad (headings are wrapped; the margin admits an unwrapped one).
    pub max_heading_rad: f64,
    /// Largest |velocity component|, ft/s.
    pub max_speed_ft_s: f64,
    /// Largest |Euler-angle rate|, rad/s.
    pub max_rate_rad_s: f64,
    /// Rotor speed range, as a factor of the start state's rpm.
    pub max_rpm_factor: f64,
    /// Largest |actuator| other than throttle, rad; throttle within ±this around [0, 1].
    pub max_actuator: f64,
    /// Largest |consequent parameter| of an ACM update.
    pub max_acm_parameter: f64,
    /// Largest |value| of any other message.
    pub max_other: f64,
}

impl Default for Envelope {
    fn default() -> Self {
        Envelope {
            max_position_ft: 1.0e6,
            max_tilt_rad: std::f64::consts::PI,
            max_heading_rad: 4.0 * std::f64::consts::PI,
            max_speed_ft_s: 500.0,
            max_rate_rad_s: 50.0,
            max_rpm_factor: 3.0,
            max_actuator: 2.0,
            max_acm_parameter: 1.0e3,
            max_other: 1.0e9,
        }
    }
}

impl Envelope {
    /// Why `values` for input `port` are implausible, or `None`. `x0` is the flight's
    /// start state (the position reference and the nominal rpm); `pairs` the number of
    /// transitions (the range of an ACM update's pair index).
    pub fn check(&self, port: &str, values: &[f64], x0: &[f64], pairs: usize) -> Option<String> {
        match port {
            "state" | "setpoint" | "true_state" if values.len() == NX => {
                self.check_state(values, x0)
            }
            "preview" if values.len().is_multiple_of(NX) => values
                .chunks(NX)
                .enumerate()
                .find_map(|(i, c)| self.check_state(c, x0).map(|w| format!("point {i}: {w}"))),
            "u" | "applied_u" if values.len() == NU => {
                let t = values[0];
                if !(t >= -self.max_actuator && t <= 1.0 + self.max_actuator) {
                    return Some(format!(
                        "u[0] (throttle) = {t:e} outside [{}, {}]",
                        -self.max_actuator,
                        1.0 + self.max_actuator
                    ));
                }
                (1..NU).find_map(|i| {
                    let v = values[i];
                    (!(v.abs() <= self.max_actuator))
                        .then(|| format!("u[{i}] = {v:e} rad beyond ±{}", self.max_actuator))
                })
            }
            "acm_update" if values.len() == AcmUpdateMsg::SIZE => self.check_acm(values, pairs),
            // [code, α]: α is NaN outside a transition (nothing blended), which is no fault.
            "mode" if values.len() == crate::flight::MODE_MSG_SIZE => {
                let (code, alpha) = (values[0], values[1]);
                if !(code >= 0.0 && code <= self.max_other && code.fract() == 0.0) {
                    Some(format!("mode code = {code:e}: not a mode index"))
                } else if !(alpha.is_nan() || (0.0..=1.0).contains(&alpha)) {
                    Some(format!("mode alpha = {alpha:e}: neither NaN nor in [0, 1]"))
                } else {
                    None
                }
            }
            _ => values
                .iter()
                .position(|v| !(v.abs() <= self.max_other))
                .map(|i| format!("[{i}] = {:e} beyond ±{:e}", values[i], self.max_other)),
        }
    }

    fn check_state(&self, x: &[f64], x0: &[f64]) -> Option<String> {
        let bound = |i: usize, lo: f64, hi: f64, what: &str| -> Option<String> {
            let v = x[i];
            (!(v >= lo && v <= hi))
                .then(|| format!("x[{i}] ({what}) = {v:e} outside [{lo:e}, {hi:e}]"))
        };
        let rpm0 = x0
            .get(ix::RPM)
            .copied()
            .filter(|r| *r > 0.0)
            .unwrap_or(1.0e3);
        let c = |i: usize| x0.get(i).copied().unwrap_or(0.0);
        let (p, a, h, v, r) = (
            self.max_position_ft,
            self.max_tilt_rad,
            self.max_heading_rad,
            self.max_speed_ft_s,
            self.max_rate_rad_s,
        );
        let checks: [(usize, f64, f64, &str); NX] = [
            (ix::X, c(ix::X) - p, c(ix::X) + p, "north"),
            (ix::Y, c(ix::Y) - p, c(ix::Y) + p, "east"),
            (ix::Z, c(ix::Z) - p, c(ix::Z) + p, "down"),
            (ix::PHI, -a, a, "roll"),
            (ix::THETA, -a, a, "pitch"),
            (ix::PSI, -h, h, "heading"),
            (6, -v, v, "north velocity"),
            (7, -v, v, "east velocity"),
            (8, -v, v, "down velocity"),
            (9, -r, r, "roll rate"),
            (10, -r, r, "pitch rate"),
            (11, -r, r, "heading rate"),
            (ix::RPM, 0.0, self.max_rpm_factor * rpm0, "rotor rpm"),
        ];
        checks
            .into_iter()
            .find_map(|(i, lo, hi, what)| bound(i, lo, hi, what))
    }

    fn check_acm(&self, m: &[f64], pairs: usize) -> Option<String> {
        // m = [seq, pair, n, θ…]; all zeros is "no update yet".
        if m.iter().all(|v| *v == 0.0) {
            return None;
        }
        let (seq, pair, n) = (m[0], m[1], m[2]);
        if !((1.0..=9.0e15).contains(&seq) && seq.fract() == 0.0) {
            return Some(format!("acm_update seq = {seq:e}: not a positive integer"));
        }
        if !(pair >= 0.0 && pair < pairs as f64 && pair.fract() == 0.0) {
            return Some(format!(
                "acm_update pair = {pair:e}: not a transition index below {pairs}"
            ));
        }
        if !(n >= 0.0 && n <= AcmUpdateMsg::MAX_CONSEQUENTS as f64 && n.fract() == 0.0) {
            return Some(format!(
                "acm_update n = {n:e}: not a count up to {}",
                AcmUpdateMsg::MAX_CONSEQUENTS
            ));
        }
        m[3..3 + n as usize]
            .iter()
            .position(|v| !(v.abs() <= self.max_acm_parameter))
            .map(|i| {
                format!(
                    "acm_update θ[{i}] = {:e} beyond ±{:e}",
                    m[3 + i],
                    self.max_acm_parameter
                )
            })
    }
}

/// A port of a hosted component: name and size.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PortInfo {
    /// Port name (as in the flight graph).
    pub name: String,
    /// Number of `f64` elements.
    pub size: usize,
}

/// One flight component run by itself, its inputs set from outside.
///
/// [`ComponentHost::step`] advances one *host period*: the component's own period, except
/// for the `vehicle` (which fires every plant step) whose host period is the control
/// period — the rate at which its only input, `u`, changes.
pub struct ComponentHost {
    name: String,
    graph: Graph,
    parts: FlightParts,
    inputs: Vec<(PortInfo, OutputId)>,
    outputs: Vec<(PortInfo, OutputId)>,
    period_ticks: u32,
    step_ticks: u32,
    /// The flight monitor (the same code as the in-process simulation's): the vehicle's
    /// log rows, saturation and geofence, the controller's swaps at task boundaries.
    monitor: FlightMonitor,
    id_status: Option<OutputId>,
    id_true_state: Option<OutputId>,
    id_applied_u: Option<OutputId>,
    /// Vehicle only: the log rows, [`LOG_WIDTH`] values each.
    log: Vec<f64>,
    /// Controller only: the braking hold flown while the set point is stale.
    hold_setpoint: Option<Box<LinkFailsafe>>,
    fault: Option<String>,
    events: Vec<(f64, String, String, String)>,
    envelope: Envelope,
    /// Implausible messages dropped per input port (same order as `inputs`).
    implausible: Vec<u64>,
    /// Global time of local time 0 (`timing.rs`).
    time_offset_s: f64,
    /// Adaptation only: switches at global times, and the next one due.
    global_switches: Vec<crate::flight::AdaptationSwitch>,
    next_global: usize,
    /// Time-keyed messages per input port (same order as `inputs`; pairing by time).
    timed: Vec<timing::TimedPort>,
    /// The state's revision at the last write of the state file, and that write's local
    /// time ([`ComponentHost::save_state_if_due`]).
    persisted: Option<(StateRevision, f64)>,
    /// Vehicle only: the link's own failsafe, and the newest command from the bus (the
    /// bridge's `u` carries what the plant is to apply, which the failsafe may replace).
    failsafe: Option<LinkFailsafe>,
    command_u: Input,
    /// Vehicle only: age of the newest command and the transport's floor on the deadline
    /// ([`ComponentHost::vehicle_command_age`]); `None` until the runner supervises the link.
    command_age: Option<(f64, f64)>,
    id_state: Option<OutputId>,
}

/// What changes when a persisted component's state does (see
/// [`ComponentHost::save_state_if_due`]).
#[derive(Debug, Clone, Copy, PartialEq)]
enum StateRevision {
    HighLevel((u64, u64, usize, usize)),
    Adaptation((u64, u64, u64, bool, bool, Option<usize>, usize)),
}

impl ComponentHost {
    /// Host component `name` (one of [`crate::flight::COMPONENTS`]) of the flight `cfg`.
    ///
    /// Before the first [`ComponentHost::set_input`], an input holds a sensible start
    /// value: `state` and `setpoint` the start state, `u` the start actuators, message
    /// ports zeros ("no message yet").
    ///
    /// # Errors
    /// [`AmtcError::Config`] for an invalid configuration or an unknown component name.
    pub fn new(cfg: &SimConfig, name: &str) -> Result<ComponentHost> {
        // The adaptation's scenario switches are kept in global time by the host (its local
        // clock starts at a restart's join time; `timing.rs`), not in the box.
        let mut global_switches = Vec::new();
        let owned;
        let cfg = if name == "adaptation" {
            let mut c = cfg.clone();
            global_switches = std::mem::take(&mut c.adaptation.switches);
            global_switches.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));
            owned = c;
            &owned
        } else {
            cfg
        };
        let parts = FlightParts::new(cfg)?;
        let component = parts.component(name)?;
        let period_ticks = component.period_ticks();
        let mut bridge_ports = Vec::with_capacity(component.inputs().len());
        let mut connections = Vec::with_capacity(component.inputs().len());
        for p in component.inputs() {
            let start: Option<Vec<f64>> = match &*p.name {
                "state" | "setpoint" if p.size == parts.x0.len() => {
                    Some(parts.x0.as_slice().to_vec())
                }
                "u" | "applied_u" if p.size == NU => Some(parts.u0.as_slice().to_vec()),
                _ => None,
            };
            let mut spec = PortSpec::owned(p.name.to_string(), p.size);
            if let Some(v) = start {
                spec = spec.with_default(v);
            }
            bridge_ports.push(spec);
            connections.push(Connection::new(
                format!("{BRIDGE_NAME}.{}", p.name),
                format!("{name}.{}", p.name),
            ));
        }
        let in_specs: Vec<PortInfo> = component
            .inputs()
            .iter()
            .map(|p| PortInfo {
                name: p.name.to_string(),
                size: p.size,
            })
            .collect();
        let out_specs: Vec<PortInfo> = component
            .outputs()
            .iter()
            .map(|p| PortInfo {
                name: p.name.to_string(),
                size: p.size,
            })
            .collect();
        let mut b = GraphBuilder::new();
        b.source_name(format!("{}:{name}", cfg.name));
        b.add(BRIDGE_NAME, Bridge::new(bridge_ports));
        b.add_boxed(name, component);
        let graph = b.build(&GraphConfig::new(parts.base_dt_s, connections))?;
        let mut inputs = Vec::with_capacity(in_specs.len());
        for p in in_specs {
            let id = graph.output_id(&format!("{BRIDGE_NAME}.{}", p.name))?;
            inputs.push((p, id));
        }
        let mut outputs = Vec::with_capacity(out_specs.len());
        for p in out_specs {
            let id = graph.output_id(&format!("{name}.{}", p.name))?;
            outputs.push((p, id));
        }
        let in_count = inputs.len();
        let is_vehicle = name == "vehicle";
        let step_ticks = if is_vehicle {
            parts.control_ticks
        } else {
            period_ticks
        };
        let (id_status, id_true_state, id_applied_u) = if is_vehicle {
            (
                Some(graph.output_id("vehicle.status")?),
                Some(graph.output_id("vehicle.true_state")?),
                Some(graph.output_id("vehicle.applied_u")?),
            )
        } else {
            (None, None, None)
        };
        let monitor = FlightMonitor::new(&parts)?;
        let timed = inputs
            .iter()
            .map(|(p, _)| timing::TimedPort::new(p.size))
            .collect();
        let failsafe = if is_vehicle {
            Some(parts.link_failsafe()?)
        } else {
            None
        };
        let command_u = parts.u0;
        let id_state = if is_vehicle {
            Some(graph.output_id("vehicle.state")?)
        } else {
            None
        };
        Ok(ComponentHost {
            name: name.to_string(),
            graph,
            parts,
            inputs,
            outputs,
            period_ticks,
            step_ticks,
            monitor,
            id_status,
            id_true_state,
            id_applied_u,
            log: Vec::new(),
            hold_setpoint: None,
            fault: None,
            events: Vec::new(),
            envelope: Envelope::default(),
            implausible: vec![0; in_count],
            time_offset_s: 0.0,
            global_switches,
            next_global: 0,
            timed,
            persisted: None,
            failsafe,
            command_u,
            command_age: None,
            id_state,
        })
    }

    /// Instance name of the hosted component.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The hosted component's input ports.
    pub fn input_ports(&self) -> Vec<PortInfo> {
        self.inputs.iter().map(|(p, _)| p.clone()).collect()
    }

    /// The hosted component's output ports.
    pub fn output_ports(&self) -> Vec<PortInfo> {
        self.outputs.iter().map(|(p, _)| p.clone()).collect()
    }

    /// The component's own period, s.
    pub fn period_s(&self) -> f64 {
        f64::from(self.period_ticks) * self.parts.base_dt_s
    }

    /// The host period advanced by [`ComponentHost::step`], s.
    pub fn step_period_s(&self) -> f64 {
        f64::from(self.step_ticks) * self.parts.base_dt_s
    }

    /// Control period of the flight, s.
    pub fn control_period_s(&self) -> f64 {
        f64::from(self.parts.control_ticks) * self.parts.base_dt_s
    }

    /// Local simulated time of the host (time of the next tick), s.
    pub fn time_s(&self) -> f64 {
        self.graph.time_s()
    }

    /// Set input `port` (held until set again).
    ///
    /// # Errors
    /// [`AmtcError::Config`] for an unknown port or a wrong length.
    pub fn set_input(&mut self, port: &str, values: &[f64]) -> Result<()> {
        let Some((p, id)) = self.inputs.iter().find(|(p, _)| p.name == port) else {
            return Err(AmtcError::config(
                "host",
                format!("{}.inputs", self.name),
                port,
                "no such input port",
            ));
        };
        if values.len() != p.size {
            return Err(AmtcError::config(
                "host",
                format!("{}.{port}", self.name),
                values.len(),
                format!("expected {} values", p.size),
            ));
        }
        if self.failsafe.is_some() && port == "u" && values.len() == NU {
            self.command_u.copy_from_slice(values);
        }
        self.graph.set_output(*id, values)
    }

    /// Vehicle only: the newest command is `age_s` old (simulated time; a runner that
    /// has never received one passes the time since it started). From the first call on,
    /// every [`ComponentHost::vehicle_step`] runs the link's failsafe ([`LinkFailsafe`]):
    /// beyond `max(link_failsafe.command_deadline_s, floor_s)` the vehicle flies its own
    /// hold, and hands back bumplessly when commands are fresh again. `floor_s` is the
    /// transport's own tolerance (the distributed runner's stale deadline for `u`).
    ///
    /// # Errors
    /// [`AmtcError::Config`] when this host is not the vehicle.
    pub fn vehicle_command_age(&mut self, age_s: f64, floor_s: f64) -> Result<()> {
        if self.failsafe.is_none() {
            return Err(AmtcError::config(
                "host",
                "vehicle_command_age",
                &self.name,
                "this host does not run the vehicle",
            ));
        }
        self.command_age = Some((age_s, floor_s));
        Ok(())
    }

    /// Vehicle only: the link failsafe's phase (`None` for another host).
    pub fn failsafe_phase(&self) -> Option<FailsafePhase> {
        self.failsafe.as_ref().map(LinkFailsafe::phase)
    }

    /// Vehicle only: the link failsafe.
    pub fn link_failsafe(&self) -> Option<&LinkFailsafe> {
        self.failsafe.as_ref()
    }

    /// Vehicle only: run the failsafe for this control period and put the input the plant
    /// is to apply on the bridge's `u` (the newest command while it passes).
    fn supervise_link(&mut self, t_s: f64) {
        let (Some((age, floor)), Some(fs)) = (self.command_age, self.failsafe.as_mut()) else {
            return;
        };
        let Some(&(_, u_id)) = self.inputs.iter().find(|(p, _)| p.name == "u") else {
            return;
        };
        let Some(id_x) = self.id_state else {
            return;
        };
        let mut x = State::zeros();
        x.copy_from_slice(self.graph.output_by_id(id_x));
        let (u, event) = fs.step(t_s, &x, &self.command_u, age, floor);
        let (phase, engagements, hold) = (fs.phase(), fs.engagements(), *fs.hold_setpoint());
        if let Some((kind, msg)) = event {
            self.graph.push_event("vehicle", kind, msg);
        }
        let _ = self.graph.set_output(u_id, u.as_slice());
        // The phase reaches the trajectory generator on the `link` port (LinkMsg).
        let name = self.name.clone();
        if let Some(link) = self.graph.component_mut::<VehicleLink>(&name) {
            link.set_link_status(phase, engagements, &hold);
        }
    }

    /// Set input `port` from a bus message if its values are plausible ([`Envelope`]);
    /// otherwise drop it (the port keeps its last value), count it and log it (the first
    /// refusal on a port as a warning event, later ones only counted). Returns whether the
    /// values were taken.
    ///
    /// # Errors
    /// [`AmtcError::Config`] for an unknown port or a wrong length (as [`Self::set_input`]).
    pub fn offer_input(&mut self, port: &str, values: &[f64]) -> Result<bool> {
        let Some(k) = self.inputs.iter().position(|(p, _)| p.name == port) else {
            return Err(AmtcError::config(
                "host",
                format!("{}.inputs", self.name),
                port,
                "no such input port",
            ));
        };
        if values.len() == self.inputs[k].0.size {
            let pairs = self.parts.labels.iter().filter(|l| l.contains('~')).count();
            if let Some(why) = self
                .envelope
                .check(port, values, self.parts.x0.as_slice(), pairs)
            {
                self.implausible[k] += 1;
                if self.implausible[k] == 1 {
                    let msg =
                        format!("implausible {port} message dropped: {why} (further ones counted)");
                    self.graph.push_event("bridge", EventKind::Warning, msg);
                    self.collect_events();
                }
                return Ok(false);
            }
        }
        self.set_input(port, values)?;
        Ok(true)
    }

    /// Implausible messages dropped so far, per input port (ports without drops omitted).
    pub fn implausible_counts(&self) -> Vec<(String, u64)> {
        self.inputs
            .iter()
            .zip(&self.implausible)
            .filter(|(_, n)| **n > 0)
            .map(|((p, _), n)| (p.name.clone(), *n))
            .collect()
    }

    /// The plausibility bounds in use.
    pub fn envelope(&self) -> &Envelope {
        &self.envelope
    }

    /// Current value of input `port` (as last set).
    pub fn input(&self, port: &str) -> Option<&[f64]> {
        self.inputs
            .iter()
            .find(|(p, _)| p.name == port)
            .map(|(_, id)| self.graph.output_by_id(*id))
    }

    /// Current value of output `port`.
    pub fn output(&self, port: &str) -> Option<&[f64]> {
        self.outputs
            .iter()
            .find(|(p, _)| p.name == port)
            .map(|(_, id)| self.graph.output_by_id(*id))
    }

    /// Advance one host period (see the type's docs). Returns false once the component
    /// has faulted (it then no longer runs; see [`ComponentHost::fault`]).
    pub fn step(&mut self) -> bool {
        let n = self.step_ticks;
        self.step_ticks_n(n)
    }

    /// Advance `n` base ticks (the vehicle host uses it to read the applied input after
    /// the first plant step of a control period, as the in-process log does).
    pub fn step_ticks_n(&mut self, n: u32) -> bool {
        if self.fault.is_some() {
            return false;
        }
        if !self.global_switches.is_empty() {
            self.apply_due_global_switches();
        }
        for _ in 0..n {
            let report = self.graph.step_tick();
            if let Some(id) = self.id_status {
                self.monitor.on_plant_step(self.graph.output_by_id(id));
            }
            if let Some(id) = self.id_true_state {
                match self.monitor.check_crash(self.graph.output_by_id(id)) {
                    Some(CrashOrLanding::Crash(why)) => {
                        let why = format!("{why} at t = {:.3} s", self.graph.time_s());
                        self.graph.push_event("host", EventKind::Fault, why.clone());
                        self.fault = Some(why);
                        break;
                    }
                    Some(CrashOrLanding::Landed(what)) => {
                        let what =
                            format!("{what} at t = {:.3} s; flight ended", self.graph.time_s());
                        self.graph
                            .push_event("host", EventKind::Reconfig, what.clone());
                        self.fault = Some(what);
                        break;
                    }
                    None => {}
                }
            }
            if report.status.is_fault() {
                self.fault = Some(format!(
                    "{} reported a {} at t = {:.3} s",
                    self.name,
                    crate::event_text::StatusText(report.status),
                    self.graph.time_s()
                ));
                self.graph.push_event(
                    "host",
                    EventKind::Fault,
                    self.fault.clone().unwrap_or_default(),
                );
                break;
            }
        }
        self.check_geofence();
        self.collect_events();
        self.fault.is_none()
    }

    fn check_geofence(&mut self) {
        let Some(id) = self.id_true_state else { return };
        if let Some(why) = self.monitor.check_geofence(self.graph.output_by_id(id)) {
            self.graph.push_event("simulation", EventKind::Fault, why);
        }
    }

    /// Vehicle only: one control period as the in-process flight runs it — the first
    /// plant step, the log row of the step (the state at its start, the set point and
    /// mode the controller flew, the input the plant applied, the saturation since the
    /// last row, the adaptation's APM error; [`FlightMonitor::log_row`]), then the rest of
    /// the period. `setpoint` is the mid level's (13 values, or 14 with the task id last;
    /// `task_id` wins when given), `mode` the controller's `[code, α]`.
    ///
    /// # Errors
    /// [`AmtcError::Config`] when this host is not the vehicle or a slice is too short.
    pub fn vehicle_step(
        &mut self,
        setpoint: &[f64],
        task_id: f64,
        mode: &[f64],
        apm_error: f64,
    ) -> Result<bool> {
        let (Some(id_x), Some(id_u)) = (self.id_true_state, self.id_applied_u) else {
            return Err(AmtcError::config(
                "host",
                "vehicle_step",
                &self.name,
                "this host does not run the vehicle",
            ));
        };
        if setpoint.len() < NX || mode.len() < 2 {
            return Err(AmtcError::config(
                "host",
                "vehicle_step",
                setpoint.len(),
                "set point of 13 and mode of 2 values",
            ));
        }
        let mut x = State::zeros();
        x.copy_from_slice(self.graph.output_by_id(id_x));
        // The link's failsafe runs on the host's local clock (its events are local, as
        // every host event); the log row carries the flight's time (the host's local
        // clock stops while a pause is skipped).
        self.supervise_link(self.graph.time_s());
        let t_s = self.global_time_s();
        let ok = self.step_ticks_n(1);
        let mut row = [0.0; LOG_WIDTH];
        let signals = StepSignals {
            t_s,
            x: x.as_slice(),
            x_d: &setpoint[..NX],
            applied_u: self.graph.output_by_id(id_u),
            mode,
            task_id,
            apm_error,
            // The vehicle process does not see the controller's command before the
            // actuators; a distributed log carries NaN there.
            commanded_u: &[f64::NAN; NU],
        };
        self.monitor.log_row(&signals, &mut row);
        self.log.extend_from_slice(&row);
        let rest = self.step_ticks.saturating_sub(1);
        Ok(ok && self.step_ticks_n(rest))
    }

    /// Vehicle only: the log rows so far, [`LOG_WIDTH`] values each, row-major.
    pub fn log(&self) -> &[f64] {
        &self.log
    }

    /// Controller only: the set point input has gone stale (`true`) or is fresh again.
    /// While stale the controller flies the vehicle link's braking path to a hover at the
    /// stopping point ([`LinkFailsafe::plan_braking`]: same deceleration, heading and
    /// altitude kept; a hover where the vehicle is below 1 ft/s); the hold's start is an
    /// event.
    ///
    /// # Errors
    /// [`AmtcError::Config`] when this host is not the controller.
    pub fn setpoint_stale(&mut self, stale: bool) -> Result<()> {
        if self.graph.component::<ControllerBox>(&self.name).is_none() {
            return Err(AmtcError::config(
                "host",
                "setpoint_stale",
                &self.name,
                "this host does not run the controller box",
            ));
        }
        if !stale {
            self.hold_setpoint = None;
            return Ok(());
        }
        let x: Vec<f64> = self.input("state").map(<[f64]>::to_vec).unwrap_or_default();
        if x.len() != NX {
            return Ok(());
        }
        let xs = State::from_column_slice(&x);
        let t = self.time_s();
        if self.hold_setpoint.is_none() {
            // The vehicle link's braking path (rare: built once per hold), so a hold
            // taken at speed slows at the link failsafe's deceleration instead of
            // stepping the set point's velocity to zero where the vehicle was.
            let Ok(mut fs) = self.parts.link_failsafe() else {
                let h = stale_setpoint_hover_hold(&self.parts.hover_trim(), &x);
                return self.set_input("setpoint", h.as_slice());
            };
            let (p, speed) = fs.plan_braking(t, &xs);
            self.graph.push_event(
                "host",
                EventKind::Reconfig,
                format!(
                    "hover hold at ({:.1}, {:.1}, {:.1}) ft: braking from {:.1} ft/s at {} ft/s²",
                    p.x,
                    p.y,
                    p.z,
                    speed,
                    fs.params().brake_accel_ft_s2
                ),
            );
            self.hold_setpoint = Some(Box::new(fs));
        }
        let Some(fs) = self.hold_setpoint.as_mut() else {
            return Ok(());
        };
        let hold = fs.braking_setpoint(t, &xs);
        self.set_input("setpoint", hold.as_slice())
    }

    /// Controller only: a swap to `controller` requested (a bus command); it happens at
    /// the next task boundary ([`ComponentHost::note_task_id`]).
    ///
    /// # Errors
    /// [`AmtcError::Config`] when this host is not the controller or the name is unknown.
    pub fn request_controller_swap(&mut self, controller: &str) -> Result<()> {
        if self.graph.component::<ControllerBox>(&self.name).is_none() {
            return Err(AmtcError::config(
                "host",
                "controller",
                &self.name,
                "this host does not run the controller box",
            ));
        }
        self.parts.controller_impl(controller)?;
        self.monitor.request_swap(controller);
        Ok(())
    }

    /// Controller only: the task id that came with the set point; a change with a swap
    /// pending carries the swap out (bumpless, [`ComponentHost::replace_controller`]).
    pub fn note_task_id(&mut self, task_id: f64) {
        let old = self.monitor.snapshot().last_task_id;
        let Some(want) = self.monitor.task_boundary_swap(task_id) else {
            return;
        };
        let label = |t: f64| {
            if t < 0.0 {
                "idle".to_string()
            } else {
                format!("task {}", t as i64)
            }
        };
        let (kind, msg) = match self.replace_controller(&want) {
            Ok(()) => (
                EventKind::Reconfig,
                format!(
                    "controller swapped to {want} at the task boundary ({} -> {})",
                    label(old),
                    label(task_id)
                ),
            ),
            Err(e) => (
                EventKind::Warning,
                format!("controller swap to {want} refused: {e}"),
            ),
        };
        self.graph.push_event("host", kind, msg);
        self.collect_events();
    }

    fn collect_events(&mut self) {
        for ev in self.graph.drain_events() {
            self.events.push((
                ev.time_s,
                ev.component.to_string(),
                format!("{:?}", ev.kind),
                ev.message.to_string(),
            ));
        }
    }

    /// Events since the last call: `(local t_s, component, kind, message)`.
    pub fn drain_events(&mut self) -> Vec<(f64, String, String, String)> {
        self.collect_events();
        std::mem::take(&mut self.events)
    }

    /// The fault that stopped the component, if any.
    pub fn fault(&self) -> Option<&str> {
        self.fault.as_deref()
    }

    /// Vehicle: actuators at a position limit during the last [`ComponentHost::step`].
    pub fn saturated(&self) -> [bool; NU] {
        self.monitor.saturated()
    }

    /// Vehicle: the true state left the geofence at some point.
    pub fn geofence_violated(&self) -> bool {
        self.monitor.geofence_violated()
    }

    /// High level: why the flight ends without completing although the planner is done
    /// (a breach's action ended the mission; [`HighLevel::safety_end_reason`]).
    pub fn end_reason(&self) -> Option<String> {
        self.graph
            .component::<HighLevel>(&self.name)
            .and_then(HighLevel::safety_end_reason)
    }

    /// High level: the planner has no task left.
    pub fn mission_done(&self) -> Option<bool> {
        self.graph
            .component::<HighLevel>(&self.name)
            .map(|h| h.planner().is_done())
    }

    /// High level: `(total, succeeded, failed, preempted)` as in
    /// [`crate::flight::Simulation::counts`].
    pub fn counts(&self) -> Option<(u32, u32, u32, u32)> {
        self.graph.component::<HighLevel>(&self.name).map(|h| {
            let c = h.planner().counts();
            (
                c.started + h.planner().queue_len() as u32,
                c.succeeded,
                c.failed,
                c.preempted,
            )
        })
    }

    /// Mode-code labels of the flight (modes, then `a~b` pairs).
    pub fn mode_labels(&self) -> &[String] {
        &self.parts.labels
    }

    /// Controller only: swap the controller implementation for `controller` (one of
    /// [`crate::flight::CONTROLLERS`]) behind the same ports, between ticks.
    ///
    /// # Errors
    /// [`AmtcError::Config`] when this host is not the controller or the name is unknown.
    pub fn replace_controller(&mut self, controller: &str) -> Result<()> {
        if self.graph.component::<ControllerBox>(&self.name).is_none() {
            return Err(AmtcError::config(
                "host",
                "controller",
                &self.name,
                "this host does not run the controller box",
            ));
        }
        let Some(&(_, u_id)) = self.outputs.iter().find(|(p, _)| p.name == "u") else {
            return Err(AmtcError::config(
                "host",
                "controller",
                &self.name,
                "the controller box has no u output",
            ));
        };
        self.parts
            .swap_controller_box(&mut self.graph, &self.name, u_id, controller)?;
        self.collect_events();
        Ok(())
    }

    /// High level only: queue a re-plan (a command from the bus). `how` is one of
    /// `append`, `replace_after_current`, `replace_now`, `clear`; `mission_json` is
    /// `{"geofence": …, "sections": […]}` as [`Mission::from_json`] reads it (the
    /// geofence is ignored: the flight's stays); it applies at the planner's first firing
    /// at or after local time `at_s`. Whether the planner accepted it shows in the events
    /// of that firing (`replan rejected, queue unchanged: …` on a refusal, the planner's
    /// `Replanned` task event otherwise).
    ///
    /// # Errors
    /// [`AmtcError::Config`] when this host is not the high level, `how` is unknown, or
    /// the sections do not parse.
    pub fn schedule_replan(&mut self, how: &str, mission_json: &str, at_s: f64) -> Result<()> {
        if self.graph.component::<HighLevel>(&self.name).is_none() {
            return Err(AmtcError::config(
                "host",
                "replan",
                &self.name,
                "this host does not run the high level",
            ));
        }
        let how: ReplanHow = serde_json::from_value(serde_json::Value::String(how.to_string()))
            .map_err(|_| {
                AmtcError::config(
                    "command",
                    "replan.how",
                    how,
                    "one of append, replace_after_current, replace_now, clear",
                )
            })?;
        if !at_s.is_finite() {
            return Err(AmtcError::config(
                "command",
                "replan.at_s",
                at_s,
                "must be finite",
            ));
        }
        let m = Mission::from_json(mission_json, "command.replan")?;
        let name = self.name.clone();
        let hl = self
            .graph
            .component_mut::<HighLevel>(&name)
            .ok_or_else(|| {
                AmtcError::config(
                    "host",
                    "replan",
                    &name,
                    "this host does not run the high level",
                )
            })?;
        hl.schedule_replan(ScheduledReplan {
            at_s,
            how,
            sections: m.sections,
        });
        Ok(())
    }

    /// True when the flight has an adaptation mechanism ([`FlightParts::has_adaptation`]).
    pub fn has_adaptation(&self) -> bool {
        self.parts.has_adaptation()
    }

    /// The flight's components in firing order ([`FlightParts::components`]).
    pub fn components(&self) -> Vec<&'static str> {
        self.parts.components()
    }

    /// Adaptation only: its counters and switches `(counts, control_on, plant_on)`.
    pub fn adaptation_state(&self) -> Option<(AdaptationCounts, bool, bool)> {
        self.graph
            .component::<AdaptationMechanism>(&self.name)
            .map(|a| {
                let (c, p) = a.switches_on();
                (a.counts(), c, p)
            })
    }

    /// Adaptation only: switch control and/or plant adaptation (a bus command) at the
    /// first firing at or after local time `at_s` (logged by the box then).
    ///
    /// # Errors
    /// [`AmtcError::Config`] when this host is not the adaptation or `at_s` is not finite.
    pub fn schedule_adaptation_switch(
        &mut self,
        control: Option<bool>,
        plant: Option<bool>,
        at_s: f64,
    ) -> Result<()> {
        if !at_s.is_finite() {
            return Err(AmtcError::config(
                "command",
                "adapt.at_s",
                at_s,
                "must be finite",
            ));
        }
        let name = self.name.clone();
        let a = self
            .graph
            .component_mut::<AdaptationMechanism>(&name)
            .ok_or_else(|| {
                AmtcError::config(
                    "host",
                    "adapt",
                    &name,
                    "this host does not run the adaptation",
                )
            })?;
        a.schedule_switch(AdaptationSwitch {
            at_s,
            control,
            plant,
        });
        Ok(())
    }

    /// Adaptation only: the inputs had a gap, the next firing learns no plant sample
    /// ([`AdaptationMechanism::forget_sample`]). False for another component.
    pub fn adaptation_forget_sample(&mut self) -> bool {
        let name = self.name.clone();
        match self.graph.component_mut::<AdaptationMechanism>(&name) {
            Some(a) => {
                a.forget_sample();
                true
            }
            None => false,
        }
    }

    /// Whether this component keeps a state file ([`persist::PERSISTED_COMPONENTS`]).
    pub fn persists_state(&self) -> bool {
        persist::PERSISTED_COMPONENTS.contains(&self.name.as_str())
    }

    /// The hosted component's state, if it keeps one.
    pub fn component_state(&self) -> Option<ComponentState> {
        if let Some(h) = self.graph.component::<HighLevel>(&self.name) {
            return Some(ComponentState::HighLevel(h.save_state()));
        }
        self.graph
            .component::<AdaptationMechanism>(&self.name)
            .map(|a| ComponentState::Adaptation(a.save_state()))
    }

    fn revision(&self) -> Option<StateRevision> {
        if let Some(h) = self.graph.component::<HighLevel>(&self.name) {
            return Some(StateRevision::HighLevel(h.revision()));
        }
        self.graph
            .component::<AdaptationMechanism>(&self.name)
            .map(|a| StateRevision::Adaptation(a.revision()))
    }

    /// Write the component's state file `path` now (atomically; [`persist`]).
    /// `clock_offset_s` is the global time of this host's local time 0 (a restarted
    /// process's join time; 0 for a process that started with the flight): the file holds
    /// global times.
    ///
    /// # Errors
    /// [`AmtcError::Config`] when this component keeps no state or the file cannot be
    /// written (an old file is then intact).
    pub fn save_state(&mut self, path: &str, clock_offset_s: f64) -> Result<()> {
        let (Some(mut state), Some(rev)) = (self.component_state(), self.revision()) else {
            return Err(AmtcError::config(
                "host",
                "save_state",
                &self.name,
                "this component keeps no state file (high_level and adaptation do)",
            ));
        };
        if !clock_offset_s.is_finite() {
            return Err(AmtcError::config(
                "host",
                "save_state.clock_offset_s",
                clock_offset_s,
                "must be finite",
            ));
        }
        state.shift_times(clock_offset_s);
        let now = self.graph.time_s();
        persist::write_state_file(
            std::path::Path::new(path),
            &self.parts.cfg.name,
            &self.name,
            now + clock_offset_s,
            &state,
        )?;
        self.persisted = Some((rev, now));
        Ok(())
    }

    /// Write the state file when the state has changed since the last write: the planner
    /// at every change (a task sent, a status read, a re-plan); the adaptation at most
    /// every [`persist::ADAPTATION_PERSIST_INTERVAL_S`] of simulated time while a
    /// transition is adapted, and as soon as none is active (so the models a pass ends with
    /// are on disk). Returns whether it wrote. Call after each step.
    ///
    /// # Errors
    /// As [`ComponentHost::save_state`].
    pub fn save_state_if_due(&mut self, path: &str, clock_offset_s: f64) -> Result<bool> {
        let Some(rev) = self.revision() else {
            return Ok(false);
        };
        let due = match (self.persisted, rev) {
            (None, _) => true,
            (Some((old, _)), _) if old == rev => false,
            (Some(_), StateRevision::HighLevel(_)) => true,
            (Some((_, t_last)), StateRevision::Adaptation(r)) => {
                r.5.is_none()
                    || self.graph.time_s() - t_last >= persist::ADAPTATION_PERSIST_INTERVAL_S
            }
        };
        if due {
            self.save_state(path, clock_offset_s)?;
        }
        Ok(due)
    }

    /// Resume the component from its state file `path` (written by
    /// [`ComponentHost::save_state`] in an earlier process of this flight): the planner
    /// goes on with its current task and queue, the adaptation with the models it had
    /// adapted. `clock_offset_s` as in [`ComponentHost::save_state`]. Returns a one-line
    /// description (also logged as an event).
    ///
    /// # Errors
    /// [`AmtcError::Config`] naming the file, the field and the value (see
    /// [`persist::read_state_file`]); the component is then unchanged.
    pub fn resume_from(&mut self, path: &str, clock_offset_s: f64) -> Result<String> {
        if !clock_offset_s.is_finite() {
            return Err(AmtcError::config(
                "host",
                "resume_from.clock_offset_s",
                clock_offset_s,
                "must be finite",
            ));
        }
        let loaded =
            persist::read_state_file(std::path::Path::new(path), &self.parts.cfg.name, &self.name)?;
        let mut state = loaded.state;
        state.shift_times(-clock_offset_s);
        let name = self.name.clone();
        let what = match &state {
            ComponentState::HighLevel(s) => {
                let h = self
                    .graph
                    .component_mut::<HighLevel>(&name)
                    .ok_or_else(|| {
                        AmtcError::config(path, "component", &name, "not the high level")
                    })?;
                h.load_state(s)
                    .map_err(|e| AmtcError::config(path, "state", "does not fit", e.to_string()))?;
                let p = h.planner();
                let cur = p
                    .current()
                    .map_or_else(|| "no task".to_string(), |t| format!("task {}", t.id));
                format!(
                    "resumed the mission from {path} (saved at t = {:.3} s): {cur} in progress, {} queued",
                    loaded.saved_at_s,
                    p.queue_len()
                )
            }
            ComponentState::Adaptation(s) => {
                let a = self
                    .graph
                    .component_mut::<AdaptationMechanism>(&name)
                    .ok_or_else(|| {
                        AmtcError::config(path, "component", &name, "not the adaptation")
                    })?;
                a.load_state(s)
                    .map_err(|e| AmtcError::config(path, "state", "does not fit", e.to_string()))?;
                // The sample before the gap is stale: the first firing learns none.
                a.forget_sample();
                let c = a.counts();
                format!(
                    "resumed the adapted models from {path} (saved at t = {:.3} s): {} ACM and {} APM updates so far",
                    loaded.saved_at_s, c.acm_updates, c.apm_updates
                )
            }
        };
        let rev = self.revision();
        self.persisted = rev.map(|r| (r, self.graph.time_s()));
        self.graph
            .push_event("host", EventKind::Reconfig, what.clone());
        self.collect_events();
        Ok(what)
    }

    /// Adaptation only: the adapted ACM consequents per transition, `(label, θ)`.
    pub fn acm_consequents(&self) -> Option<Vec<(String, Vec<f64>)>> {
        self.graph
            .component::<AdaptationMechanism>(&self.name)
            .map(|a| a.save_state().acm_consequents())
    }

    /// Log an event from outside the tick (a stale input, a command), stamped now.
    pub fn push_event(&mut self, source: &str, kind: EventKind, message: String) {
        self.graph.push_event(source, kind, message);
    }
}

#[cfg(test)]
mod plausibility_tests {
    use super::*;

    fn host(name: &str) -> ComponentHost {
        let text = include_str!("../../tests/data/hover-short-amtc.simconfig.json");
        let cfg: SimConfig = serde_json::from_str(text).expect("fixture parses");
        ComponentHost::new(&cfg, name).expect("host")
    }

    #[test]
    fn a_plausible_state_is_taken_and_an_absurd_one_dropped_counted_and_logged() {
        let mut h = host("controller");
        let x0 = h.input("state").unwrap().to_vec();
        let mut x = x0.clone();
        x[ix::X] += 100.0;
        assert!(h.offer_input("state", &x).unwrap());
        assert_eq!(h.input("state").unwrap(), x.as_slice());
        let _ = h.drain_events();
        for (i, bad) in [
            (ix::X, 1e7),
            (ix::PHI, 4.0),
            (6, 1e4),
            (ix::RPM, 1e5),
            (ix::RPM, -1.0),
            (ix::PSI, f64::NAN),
        ] {
            let mut y = x.clone();
            y[i] = bad;
            assert!(!h.offer_input("state", &y).unwrap(), "x[{i}] = {bad} taken");
            assert_eq!(
                h.input("state").unwrap(),
                x.as_slice(),
                "the last plausible value stays"
            );
        }
        assert_eq!(h.implausible_counts(), vec![("state".to_string(), 6)]);
        let ev = h.drain_events();
        let warnings: Vec<_> = ev
            .iter()
            .filter(|e| e.3.contains("implausible state"))
            .collect();
        assert_eq!(
            warnings.len(),
            1,
            "the first refusal is logged, the rest counted: {ev:?}"
        );
        assert!(warnings[0].3.contains("x[0]"), "{}", warnings[0].3);
    }

    #[test]
    fn an_acm_update_with_huge_parameters_or_a_bad_pair_is_dropped() {
        let mut h = host("controller");
        let pairs = h.mode_labels().iter().filter(|l| l.contains('~')).count();
        assert!(pairs >= 1);
        let mut m = vec![0.0; AcmUpdateMsg::SIZE];
        assert!(
            h.offer_input("acm_update", &m).unwrap(),
            "all zeros is 'no update'"
        );
        assert!(AcmUpdateMsg::encode(1, 0, &[0.5; 8], &mut m));
        assert!(h.offer_input("acm_update", &m).unwrap());
        let mut big = vec![0.0; AcmUpdateMsg::SIZE];
        assert!(AcmUpdateMsg::encode(
            2,
            0,
            &[1e6, -1e6, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1],
            &mut big
        ));
        assert!(!h.offer_input("acm_update", &big).unwrap());
        let mut bad_pair = vec![0.0; AcmUpdateMsg::SIZE];
        assert!(AcmUpdateMsg::encode(3, pairs, &[0.5; 8], &mut bad_pair));
        assert!(!h.offer_input("acm_update", &bad_pair).unwrap());
        assert_eq!(h.input("acm_update").unwrap(), m.as_slice());
        assert_eq!(h.implausible_counts(), vec![("acm_update".to_string(), 2)]);
    }

    #[test]
    fn a_mode_without_blending_is_taken_and_a_bad_one_dropped() {
        let mut h = host("adaptation");
        // Outside a transition α is NaN: the adaptation must see the mode change.
        assert!(h.offer_input("mode", &[3.0, 0.4]).unwrap());
        assert!(h.offer_input("mode", &[1.0, f64::NAN]).unwrap());
        assert_eq!(h.input("mode").unwrap()[0], 1.0);
        for bad in [[f64::NAN, 0.5], [-1.0, 0.5], [1.5, f64::NAN], [3.0, 2.0]] {
            assert!(!h.offer_input("mode", &bad).unwrap(), "{bad:?} taken");
        }
        assert_eq!(h.input("mode").unwrap()[0], 1.0);
    }

    #[test]
    fn actuator_commands_beyond_any_servo_are_dropped() {
        let mut h = host("vehicle");
        let u0 = h.input("u").unwrap().to_vec();
        assert!(h.offer_input("u", &u0).unwrap());
        let mut u = u0.clone();
        u[1] = 50.0;
        assert!(!h.offer_input("u", &u).unwrap());
        let mut u = u0.clone();
        u[0] = -7.0;
        assert!(!h.offer_input("u", &u).unwrap());
        assert_eq!(h.input("u").unwrap(), u0.as_slice());
        assert!(h.offer_input("nope", &u0).is_err());
    }
}
