//! The component runtime: ports, components, the graph and its deterministic multi-rate
//! scheduler (SPEC §1, §8; STYLE.md "Architecture").
//!
//! Each box of SPEC §1 (VehicleLink, HighLevel, MidLevel, controller, adaptation) is a
//! [`Component`]: it declares named, sized input and output ports and a period in ticks of
//! one base clock, and computes in [`Component::step`] from caller-owned buffers. The
//! [`Graph`] is built from data ([`GraphConfig`]: `"plant.state" -> "ctl.state"`),
//! validated once, and then owns time:
//!
//! - **Firing.** Component `c` fires at every tick `t` with `t >= offset_c` and
//!   `(t − offset_c) % period_c == 0`; `time_s = t · base_dt_s` (a product, never a running
//!   sum, so time is exact and reproducible).
//! - **Order within a tick** is the order the components were added to the
//!   [`GraphBuilder`] (the order of the config's component list). An edge from a component
//!   added earlier to one added later is a *forward* edge: the consumer sees the value the
//!   producer wrote in this same tick. Any other edge (from a later component, or a
//!   component to itself) is a *feedback* edge: the consumer sees the value as it was before
//!   the producer fired this tick, i.e. its previous sample. [`Graph::edges`] reports which is
//!   which. The usual closed loop adds the controller before the plant: the controller reads
//!   the plant state of the start of the tick (feedback) and the plant integrates the tick
//!   with this tick's command (forward).
//! - **Zero-order hold.** An output keeps the last value its component wrote until that
//!   component fires (and writes) again; an input reads its source's output when its own
//!   component fires. A 10 Hz output read by a 50 Hz consumer is seen five ticks in a row.
//! - **No allocation, no panic in the tick.** All port buffers are allocated at build time;
//!   [`Graph::step_tick`] and [`Graph::run_ticks`] only copy slices and call `step`. Statuses
//!   ([`ComponentStatus`]) are returned, never panics. The one exception is the event log
//!   ([`Event`]): events are rare, so the log is a `Vec` reserved at build time that may grow
//!   (bounded; overflow is counted, not stored).
//! - **Plug-and-play.** A [`ComponentRegistry`] maps a config's `kind` to a factory, so which
//!   implementation fills a box is data ([`ComponentRegistry::build_graph`]);
//!   [`Graph::replace_component`] swaps one between ticks behind the same ports.
//! - **Snapshots.** [`Graph::snapshot`] captures every component's state, every output
//!   buffer, the statuses and the tick; [`Graph::restore`] puts them back, so a run restored
//!   at tick k and re-run is bit-identical to the original (reset, replay, Monte-Carlo).
//! - **Profiling** (opt-in, off by default). [`Graph::set_profiling`] times every
//!   component's `step` with [`Instant`] into per-component accumulators allocated when it is
//!   switched on (a call count, total and extreme times, and a fixed log-linear histogram,
//!   so the tick still never allocates); [`Graph::profile`] reports calls, mean, p50, p99
//!   and max per component. Off, it costs one branch per firing.

use std::any::Any;
use std::borrow::Cow;
use std::ops::Range;
use std::sync::Arc;
use std::time::Instant;

use nalgebra::SVector;
use serde::ser::SerializeStruct;
use serde::{Deserialize, Serialize, Serializer};

use crate::error::{positive, AmtcError, Result};

/// Default source name in configuration errors of a graph.
const DEFAULT_SOURCE: &str = "graph";

/// Events kept before the caller drains them; further events are counted as dropped.
pub const EVENT_LOG_CAPACITY: usize = 1 << 16;

/// Events reserved at build time, so the first ones never allocate.
const EVENT_LOG_RESERVE: usize = 256;

// ---------------------------------------------------------------------------------------
// Ports
// ---------------------------------------------------------------------------------------

/// A named, sized port of a component.
///
/// For an **input**, `default` makes the port optional: left unconnected, it reads the
/// default forever. For an **output**, `default` is its value before the component first
/// writes it (zeros otherwise) — e.g. the plant's initial state, so that a consumer fired
/// before the plant at tick 0 sees `x(0)`.
#[derive(Clone, Debug, PartialEq)]
pub struct PortSpec {
    /// Port name, unique among the component's inputs (or outputs); no `.`.
    pub name: Cow<'static, str>,
    /// Number of `f64` elements (≥ 1).
    pub size: usize,
    /// Default (input) or initial (output) value; its length must equal `size`.
    pub default: Option<Cow<'static, [f64]>>,
}

impl PortSpec {
    /// A required port (usable in `const` port tables).
    pub const fn new(name: &'static str, size: usize) -> Self {
        PortSpec {
            name: Cow::Borrowed(name),
            size,
            default: None,
        }
    }

    /// A port with a default value; its size is the default's length.
    pub const fn optional(name: &'static str, default: &'static [f64]) -> Self {
        PortSpec {
            name: Cow::Borrowed(name),
            size: default.len(),
            default: Some(Cow::Borrowed(default)),
        }
    }

    /// A required port with a name built at run time.
    pub fn owned(name: impl Into<String>, size: usize) -> Self {
        PortSpec {
            name: Cow::Owned(name.into()),
            size,
            default: None,
        }
    }

    /// The same port with a default value computed at run time (e.g. an initial state).
    pub fn with_default(mut self, default: Vec<f64>) -> Self {
        self.default = Some(Cow::Owned(default));
        self
    }

    /// True when the port has a default value.
    pub fn is_optional(&self) -> bool {
        self.default.is_some()
    }
}

/// Index of the port called `name` in a port table (for generic components that bind
/// ports by name once, at construction or in [`Component::init`]).
pub fn port_index(ports: &[PortSpec], name: &str) -> Option<usize> {
    ports.iter().position(|p| p.name == name)
}

/// Number of base ticks in a component period given in seconds.
///
/// # Errors
/// [`AmtcError::Config`] when either value is not positive and finite, or when `period_s`
/// is not an integer multiple of `base_dt_s` (to 1e-9 relative).
pub fn period_ticks_from_s(period_s: f64, base_dt_s: f64) -> Result<u32> {
    if !positive(base_dt_s) {
        return Err(AmtcError::config(
            DEFAULT_SOURCE,
            "base_dt_s",
            base_dt_s,
            "must be positive and finite",
        ));
    }
    if !positive(period_s) {
        return Err(AmtcError::config(
            DEFAULT_SOURCE,
            "period_s",
            period_s,
            "must be positive and finite",
        ));
    }
    let ratio = period_s / base_dt_s;
    let n = ratio.round();
    if !((ratio - n).abs() <= 1e-9 * n && n >= 1.0 && n <= f64::from(u32::MAX)) {
        return Err(AmtcError::config(
            DEFAULT_SOURCE,
            "period_s",
            period_s,
            format!("must be a whole multiple (1 ..= u32::MAX) of base_dt_s = {base_dt_s}; ratio is {ratio}"),
        ));
    }
    Ok(n as u32)
}

/// Position of a port's elements inside a buffer.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
struct Span {
    start: usize,
    len: usize,
}

impl Span {
    fn range(self) -> Range<usize> {
        self.start..self.start + self.len
    }
}

/// The input values of one component for one firing, by port index (the order of
/// [`Component::inputs`]). Sizes are checked at build time, so for a port the component
/// declared, `get` returns exactly the declared number of elements.
pub struct Inputs<'a> {
    data: &'a [f64],
    spans: &'a [Span],
    specs: &'a [PortSpec],
}

impl<'a> Inputs<'a> {
    /// Number of input ports.
    pub fn len(&self) -> usize {
        self.spans.len()
    }

    /// True when the component has no inputs.
    pub fn is_empty(&self) -> bool {
        self.spans.is_empty()
    }

    /// Values of input `port`, or `None` if there is no such port.
    pub fn try_get(&self, port: usize) -> Option<&'a [f64]> {
        let span = self.spans.get(port)?;
        self.data.get(span.range())
    }

    /// Values of input `port`; an empty slice if there is no such port (never panics).
    pub fn get(&self, port: usize) -> &'a [f64] {
        self.try_get(port).unwrap_or(&[])
    }

    /// Input `port` as a fixed-size vector, or `None` if the port is missing or not of size `N`.
    pub fn vector<const N: usize>(&self, port: usize) -> Option<SVector<f64, N>> {
        let s = self.try_get(port)?;
        if s.len() == N {
            Some(SVector::<f64, N>::from_column_slice(s))
        } else {
            None
        }
    }

    /// First element of input `port`, or `None` if the port is missing.
    pub fn scalar(&self, port: usize) -> Option<f64> {
        self.try_get(port)?.first().copied()
    }

    /// Values of the input called `name` (a linear search: prefer indices in `step`).
    pub fn by_name(&self, name: &str) -> Option<&'a [f64]> {
        self.try_get(port_index(self.specs, name)?)
    }
}

/// The output buffers of one component for one firing, by port index (the order of
/// [`Component::outputs`]). They hold the values of the previous firing until overwritten;
/// an output not written in a firing keeps its previous value.
pub struct Outputs<'a> {
    data: &'a mut [f64],
    spans: &'a [Span],
    specs: &'a [PortSpec],
}

impl<'a> Outputs<'a> {
    /// Number of output ports.
    pub fn len(&self) -> usize {
        self.spans.len()
    }

    /// True when the component has no outputs.
    pub fn is_empty(&self) -> bool {
        self.spans.is_empty()
    }

    /// Current (previous firing's) values of output `port`.
    pub fn get(&self, port: usize) -> &[f64] {
        match self.spans.get(port) {
            Some(span) => self.data.get(span.range()).unwrap_or(&[]),
            None => &[],
        }
    }

    /// Mutable values of output `port`, or `None` if there is no such port.
    pub fn try_get_mut(&mut self, port: usize) -> Option<&mut [f64]> {
        let span = *self.spans.get(port)?;
        self.data.get_mut(span.range())
    }

    /// Mutable values of output `port`; an empty slice if there is no such port (never panics).
    pub fn get_mut(&mut self, port: usize) -> &mut [f64] {
        self.try_get_mut(port).unwrap_or(&mut [])
    }

    /// Writes output `port`. Returns `false` (and writes nothing) if the port is missing or
    /// `values` has the wrong length.
    #[must_use]
    pub fn set(&mut self, port: usize, values: &[f64]) -> bool {
        match self.try_get_mut(port) {
            Some(dst) if dst.len() == values.len() => {
                dst.copy_from_slice(values);
                true
            }
            _ => false,
        }
    }

    /// Writes output `port` from a fixed-size vector (see [`Outputs::set`]).
    #[must_use]
    pub fn set_vector<const N: usize>(&mut self, port: usize, v: &SVector<f64, N>) -> bool {
        self.set(port, v.as_slice())
    }

    /// Writes a size-1 output `port` (see [`Outputs::set`]).
    #[must_use]
    pub fn set_scalar(&mut self, port: usize, v: f64) -> bool {
        self.set(port, &[v])
    }

    /// Index of the output called `name`.
    pub fn index_of(&self, name: &str) -> Option<usize> {
        port_index(self.specs, name)
    }
}

// ---------------------------------------------------------------------------------------
// Statuses and events
// ---------------------------------------------------------------------------------------

/// What a component's `step` reports. Codes are the component's own (documented by it).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum ComponentStatus {
    /// Nominal.
    #[default]
    Ok,
    /// Degraded but usable output (e.g. a fallback controller is active).
    Warning(u32),
    /// The output cannot be trusted; [`Graph::run_ticks`] stops after the tick.
    Fault(u32),
}

impl ComponentStatus {
    /// 0 for Ok, 1 for Warning, 2 for Fault.
    pub fn severity(self) -> u8 {
        match self {
            ComponentStatus::Ok => 0,
            ComponentStatus::Warning(_) => 1,
            ComponentStatus::Fault(_) => 2,
        }
    }

    /// True for [`ComponentStatus::Fault`].
    pub fn is_fault(self) -> bool {
        matches!(self, ComponentStatus::Fault(_))
    }
}

/// Kind of an [`Event`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EventKind {
    /// Informational.
    Info,
    /// Something degraded (logged by the component).
    Warning,
    /// Something failed (logged by the component).
    Fault,
    /// A component's returned [`ComponentStatus`] changed (logged by the scheduler).
    StatusChange,
    /// A task started, succeeded or failed (mission planner / trajectory generator).
    Task,
    /// The active mode or transition changed (mode transition manager).
    Mode,
    /// A run-time reconfiguration (adaptation on/off, re-plan, controller swap).
    Reconfig,
}

/// One logged event: when, who, what.
#[derive(Clone, Debug, PartialEq)]
pub struct Event {
    /// Tick at which it happened.
    pub tick: u64,
    /// `tick · base_dt_s`.
    pub time_s: f64,
    /// Instance name of the component (or the source given to [`Graph::push_event`]).
    pub component: Arc<str>,
    /// Kind.
    pub kind: EventKind,
    /// Text for a person.
    pub message: Cow<'static, str>,
}

impl Serialize for Event {
    fn serialize<S: Serializer>(&self, serializer: S) -> std::result::Result<S::Ok, S::Error> {
        let mut s = serializer.serialize_struct("Event", 5)?;
        s.serialize_field("tick", &self.tick)?;
        s.serialize_field("time_s", &self.time_s)?;
        s.serialize_field("component", &*self.component)?;
        s.serialize_field("kind", &self.kind)?;
        s.serialize_field("message", &*self.message)?;
        s.end()
    }
}

/// The graph's event log.
struct EventLog {
    events: Vec<Event>,
    dropped: u64,
}

impl EventLog {
    fn new() -> Self {
        EventLog {
            events: Vec::with_capacity(EVENT_LOG_RESERVE),
            dropped: 0,
        }
    }

    fn push(&mut self, event: Event) {
        if self.events.len() < EVENT_LOG_CAPACITY {
            self.events.push(event);
        } else {
            self.dropped += 1;
        }
    }
}

/// What a component knows while it fires: the time, its own sample time, and where to log.
pub struct StepContext<'a> {
    /// Current tick of the base clock.
    pub tick: u64,
    /// `tick · base_dt_s`, s.
    pub time_s: f64,
    /// Base clock step, s.
    pub base_dt_s: f64,
    /// This component's sample time `period_ticks · base_dt_s`, s.
    pub period_s: f64,
    component: &'a Arc<str>,
    log: &'a mut EventLog,
}

impl StepContext<'_> {
    /// Logs an event stamped with this component and tick. A `&'static str` message does not
    /// allocate; the log itself may grow (events are rare).
    pub fn emit(&mut self, kind: EventKind, message: impl Into<Cow<'static, str>>) {
        self.log.push(Event {
            tick: self.tick,
            time_s: self.time_s,
            component: Arc::clone(self.component),
            kind,
            message: message.into(),
        });
    }

    /// Instance name of the firing component.
    pub fn component_name(&self) -> &str {
        self.component
    }
}

/// What a component knows when the graph is built (see [`Component::init`]).
pub struct InitContext<'a> {
    /// Instance name.
    pub name: &'a str,
    /// Base clock step, s.
    pub base_dt_s: f64,
    /// This component's sample time, s.
    pub period_s: f64,
}

// ---------------------------------------------------------------------------------------
// Components
// ---------------------------------------------------------------------------------------

/// A box of the control graph.
///
/// The scheduler owns time: a component never checks elapsed time itself; it is called
/// exactly at its sample instants, with `ctx.period_s` as its sample time.
pub trait Component: Any + Send {
    /// Type of the implementation, for error messages and logs (e.g. `"PdController"`).
    fn kind(&self) -> &'static str {
        std::any::type_name::<Self>()
    }

    /// Input ports, in index order. Read once, at build time.
    fn inputs(&self) -> &[PortSpec];

    /// Output ports, in index order. Read once, at build time.
    fn outputs(&self) -> &[PortSpec];

    /// Period in base-clock ticks (≥ 1). Read once, at build time.
    fn period_ticks(&self) -> u32;

    /// First tick at which the component fires (`< period_ticks`). Read once, at build time.
    fn offset_ticks(&self) -> u32 {
        0
    }

    /// Called once at build time, after the buffers exist: check the sample time, write
    /// initial outputs computed at run time.
    ///
    /// # Errors
    /// Whatever the component rejects (typically [`AmtcError::Config`]); the build fails with it.
    fn init(&mut self, ctx: &InitContext<'_>, outputs: &mut Outputs<'_>) -> Result<()> {
        let _ = (ctx, outputs);
        Ok(())
    }

    /// One firing: read `inputs`, update internal state, write `outputs`. Must not allocate
    /// (except to log an event) and must not panic: problems are returned as a status.
    fn step(
        &mut self,
        ctx: &mut StepContext<'_>,
        inputs: &Inputs<'_>,
        outputs: &mut Outputs<'_>,
    ) -> ComponentStatus;

    /// A copy of all mutable state (for a `Clone` component: [`snapshot_clone`]).
    fn snapshot(&self) -> Box<dyn Any + Send>;

    /// Puts back a state taken by [`Component::snapshot`] (for a `Clone` component:
    /// [`restore_clone`]).
    ///
    /// # Errors
    /// [`AmtcError::Config`] when `snapshot` is not of this component's type.
    fn restore(&mut self, snapshot: &dyn Any) -> Result<()>;
}

/// [`Component::snapshot`] for a component whose whole state is `Clone`.
pub fn snapshot_clone<T: Clone + Send + 'static>(component: &T) -> Box<dyn Any + Send> {
    Box::new(component.clone())
}

/// [`Component::restore`] for a component snapshotted with [`snapshot_clone`].
///
/// # Errors
/// [`AmtcError::Config`] when `snapshot` is not a `T`.
pub fn restore_clone<T: Clone + 'static>(component: &mut T, snapshot: &dyn Any) -> Result<()> {
    match snapshot.downcast_ref::<T>() {
        Some(s) => {
            component.clone_from(s);
            Ok(())
        }
        None => Err(AmtcError::config(
            "snapshot",
            std::any::type_name::<T>(),
            "?",
            "snapshot was taken from a component of another type",
        )),
    }
}

// ---------------------------------------------------------------------------------------
// Configuration
// ---------------------------------------------------------------------------------------

/// One edge: output `from = "component.port"` feeds input `to = "component.port"`.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Connection {
    /// Source output, `"instance.port"`.
    pub from: String,
    /// Destination input, `"instance.port"`.
    pub to: String,
}

impl Connection {
    /// `from -> to`.
    pub fn new(from: impl Into<String>, to: impl Into<String>) -> Self {
        Connection {
            from: from.into(),
            to: to.into(),
        }
    }
}

/// One box of a graph file: an instance name, which implementation fills it (`kind`, looked
/// up in a [`ComponentRegistry`]) and that implementation's parameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ComponentConfig {
    /// Instance name (used in connections, logs and snapshots).
    pub name: String,
    /// Implementation, e.g. `"hover_lqr"` or `"mode_transition_controller"`.
    pub kind: String,
    /// Parameters of the implementation (read with [`FactoryContext::params`]).
    #[serde(default)]
    pub params: toml::Table,
}

/// The data that defines a graph.
///
/// ```toml
/// base_dt_s = 0.002
/// connections = [
///   { from = "plant.state", to = "ctl.state" },
///   { from = "ctl.u",       to = "plant.u" },
/// ]
///
/// [[components]]          # in firing order; optional when the caller adds components itself
/// name = "ctl"
/// kind = "hover_lqr"
/// params = { period_s = 0.02 }
///
/// [[components]]
/// name = "plant"
/// kind = "rmax_plant"
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GraphConfig {
    /// Base clock step, s (every period is a whole number of these).
    pub base_dt_s: f64,
    /// The components, in firing order, for [`ComponentRegistry::build_graph`]. When given to
    /// [`GraphBuilder::build`] it must list the builder's components by name, in order.
    #[serde(default)]
    pub components: Vec<ComponentConfig>,
    /// Every edge of the graph; each input has at most one.
    #[serde(default)]
    pub connections: Vec<Connection>,
}

impl GraphConfig {
    /// A config with no component list (components added to a [`GraphBuilder`] in code).
    pub fn new(base_dt_s: f64, connections: Vec<Connection>) -> Self {
        GraphConfig {
            base_dt_s,
            components: Vec::new(),
            connections,
        }
    }

    /// Parses a TOML text (unknown keys rejected).
    ///
    /// # Errors
    /// [`AmtcError::Config`] naming `source_name` and the parser's message.
    pub fn from_toml_str(text: &str, source_name: &str) -> Result<Self> {
        toml::from_str(text)
            .map_err(|e| AmtcError::config(source_name, "graph", "(toml)", e.to_string()))
    }
}

/// Collects components (in schedule order) and builds a [`Graph`].
pub struct GraphBuilder {
    source_name: String,
    components: Vec<(String, Box<dyn Component>)>,
}

impl Default for GraphBuilder {
    fn default() -> Self {
        Self::new()
    }
}

impl GraphBuilder {
    /// An empty builder; errors name the source `"graph"`.
    pub fn new() -> Self {
        GraphBuilder {
            source_name: DEFAULT_SOURCE.to_string(),
            components: Vec::new(),
        }
    }

    /// Source name used in configuration errors (e.g. the scenario file).
    pub fn source_name(&mut self, name: impl Into<String>) -> &mut Self {
        self.source_name = name.into();
        self
    }

    /// Adds a component under an instance name. The order of `add` calls is the firing order
    /// within a tick. Names are checked in [`GraphBuilder::build`].
    pub fn add(&mut self, name: impl Into<String>, component: impl Component) -> &mut Self {
        self.components.push((name.into(), Box::new(component)));
        self
    }

    /// [`GraphBuilder::add`] for an already boxed component (from a config factory).
    pub fn add_boxed(
        &mut self,
        name: impl Into<String>,
        component: Box<dyn Component>,
    ) -> &mut Self {
        self.components.push((name.into(), component));
        self
    }

    /// Validates everything and allocates every buffer.
    ///
    /// # Errors
    /// [`AmtcError::Config`] (the first problem found, in a deterministic order) for:
    /// a bad `base_dt_s`; an empty, dotted or duplicate instance name; a period of 0 or an
    /// offset not below the period; an empty, dotted or duplicate port name, a port of size
    /// 0, a default of the wrong length or not finite; a connection endpoint that is not
    /// `instance.port`, names an unknown component, or an unknown output (for `from`) or
    /// input (for `to`); a size mismatch; an input with two sources; a required input with
    /// none. Errors returned by a component's [`Component::init`] are passed through.
    pub fn build(self, config: &GraphConfig) -> Result<Graph> {
        let src = self.source_name.as_str();
        let cfg_err = |field: String, value: &dyn std::fmt::Display, reason: String| {
            AmtcError::config(src, field, value, reason)
        };
        if !positive(config.base_dt_s) {
            return Err(cfg_err(
                "base_dt_s".into(),
                &config.base_dt_s,
                "must be positive and finite".into(),
            ));
        }
        let base_dt_s = config.base_dt_s;
        if !config.components.is_empty() {
            let listed: Vec<&str> = config.components.iter().map(|c| c.name.as_str()).collect();
            let held: Vec<&str> = self.components.iter().map(|(n, _)| n.as_str()).collect();
            if listed != held {
                return Err(cfg_err(
                    "components".into(),
                    &listed.join(", "),
                    format!(
                        "the config lists other components than were added ({})",
                        held.join(", ")
                    ),
                ));
            }
        }

        // Components and their ports.
        let mut nodes: Vec<Node> = Vec::with_capacity(self.components.len());
        let mut out_len = 0usize;
        let mut in_len = 0usize;
        for (name, component) in self.components {
            let field = format!("components.{name}");
            if name.is_empty() || name.contains('.') || name.chars().any(char::is_whitespace) {
                return Err(cfg_err(
                    field,
                    &format!("{name:?}"),
                    "instance name must be non-empty, without '.' or whitespace".into(),
                ));
            }
            if nodes.iter().any(|n| &*n.name == name.as_str()) {
                return Err(cfg_err(field, &name, "duplicate component name".into()));
            }
            let period = component.period_ticks();
            let offset = component.offset_ticks();
            if period == 0 {
                return Err(cfg_err(
                    format!("{field}.period_ticks"),
                    &period,
                    "period must be at least 1 tick".into(),
                ));
            }
            if offset >= period {
                return Err(cfg_err(
                    format!("{field}.offset_ticks"),
                    &offset,
                    format!("offset must be below the period ({period} ticks)"),
                ));
            }
            let in_specs = component.inputs().to_vec();
            let out_specs = component.outputs().to_vec();
            check_ports(&in_specs, &format!("{field}.inputs"), &cfg_err)?;
            check_ports(&out_specs, &format!("{field}.outputs"), &cfg_err)?;
            let (in_ports, in_total) = layout(&in_specs);
            let (out_ports, out_total) = layout(&out_specs);
            nodes.push(Node {
                name: Arc::from(name.as_str()),
                component,
                period,
                offset,
                in_span: Span {
                    start: in_len,
                    len: in_total,
                },
                out_span: Span {
                    start: out_len,
                    len: out_total,
                },
                in_specs,
                out_specs,
                in_ports,
                out_ports,
                copies: Span::default(),
                status: ComponentStatus::Ok,
            });
            in_len += in_total;
            out_len += out_total;
        }

        // Connections: resolve, check sizes and single sources.
        // source[node][input port] = (connection index, source node, source output port)
        let mut sources: Vec<Vec<Option<(usize, usize, usize)>>> =
            nodes.iter().map(|n| vec![None; n.in_specs.len()]).collect();
        let mut edges = Vec::with_capacity(config.connections.len());
        for (ci, conn) in config.connections.iter().enumerate() {
            let (fn_, fp) = resolve(
                &nodes,
                &conn.from,
                PortDir::Output,
                &format!("connections[{ci}].from"),
                &cfg_err,
            )?;
            let (tn, tp) = resolve(
                &nodes,
                &conn.to,
                PortDir::Input,
                &format!("connections[{ci}].to"),
                &cfg_err,
            )?;
            let from_size = nodes[fn_].out_specs[fp].size;
            let to_size = nodes[tn].in_specs[tp].size;
            if from_size != to_size {
                return Err(cfg_err(
                    format!("connections[{ci}]"),
                    &format!("{} -> {}", conn.from, conn.to),
                    format!("size mismatch: output has {from_size} elements, input has {to_size}"),
                ));
            }
            if let Some((prev, _, _)) = sources[tn][tp] {
                return Err(cfg_err(
                    format!("connections[{ci}].to"),
                    &conn.to,
                    format!(
                        "input already has a source: connections[{prev}] = {}",
                        config.connections[prev].from
                    ),
                ));
            }
            sources[tn][tp] = Some((ci, fn_, fp));
            edges.push(EdgeInfo {
                from: conn.from.clone(),
                to: conn.to.clone(),
                feedback: fn_ >= tn,
            });
        }

        // Buffers: outputs start at their declared initial value (zeros otherwise); unconnected
        // optional inputs hold their default forever, connected ones are refreshed on firing.
        let mut outputs = vec![0.0; out_len];
        let mut inputs = vec![0.0; in_len];
        let mut copies = Vec::new();
        let source_spans: Vec<(Span, Vec<Span>)> = nodes
            .iter()
            .map(|n| (n.out_span, n.out_ports.clone()))
            .collect();
        for (ni, node) in nodes.iter_mut().enumerate() {
            let copies_start = copies.len();
            for (p, spec) in node.out_specs.iter().enumerate() {
                if let Some(d) = &spec.default {
                    let r = offset_span(node.out_span, node.out_ports[p]).range();
                    outputs[r].copy_from_slice(d);
                }
            }
            for (p, spec) in node.in_specs.iter().enumerate() {
                let dst = offset_span(node.in_span, node.in_ports[p]);
                match sources[ni][p] {
                    Some((_, sn, sp)) => {
                        let (src_base, src_rel) = &source_spans[sn];
                        let src_span = offset_span(*src_base, src_rel[sp]);
                        copies.push(PortCopy { src: src_span.start, dst: dst.start, len: dst.len });
                    }
                    None => match &spec.default {
                        Some(d) => inputs[dst.range()].copy_from_slice(d),
                        None => {
                            return Err(cfg_err(
                                format!("components.{}.inputs.{}", node.name, spec.name),
                                &"(unconnected)",
                                format!(
                                    "input has no source and no default: connect it (`<component>.<output> -> {}.{}`) or declare it optional",
                                    node.name, spec.name
                                ),
                            ))
                        }
                    },
                }
            }
            node.copies = Span {
                start: copies_start,
                len: copies.len() - copies_start,
            };
        }

        let mut graph = Graph {
            base_dt_s,
            tick: 0,
            nodes,
            outputs,
            inputs,
            copies,
            edges,
            events: EventLog::new(),
            profiling: false,
            profiles: Vec::new(),
        };

        for node in graph.nodes.iter_mut() {
            let ctx = InitContext {
                name: &node.name,
                base_dt_s,
                period_s: f64::from(node.period) * base_dt_s,
            };
            let mut out = Outputs {
                data: &mut graph.outputs[node.out_span.range()],
                spans: &node.out_ports,
                specs: &node.out_specs,
            };
            node.component.init(&ctx, &mut out)?;
        }
        Ok(graph)
    }
}

fn check_ports(
    specs: &[PortSpec],
    field: &str,
    cfg_err: &dyn Fn(String, &dyn std::fmt::Display, String) -> AmtcError,
) -> Result<()> {
    for (i, p) in specs.iter().enumerate() {
        let f = format!("{field}.{}", p.name);
        if p.name.is_empty() || p.name.contains('.') || p.name.chars().any(char::is_whitespace) {
            return Err(cfg_err(
                f,
                &format!("{:?}", p.name),
                "port name must be non-empty, without '.' or whitespace".into(),
            ));
        }
        if specs[..i].iter().any(|q| q.name == p.name) {
            return Err(cfg_err(f, &p.name, "duplicate port name".into()));
        }
        if p.size == 0 {
            return Err(cfg_err(
                format!("{f}.size"),
                &p.size,
                "port size must be at least 1".into(),
            ));
        }
        if let Some(d) = &p.default {
            if d.len() != p.size {
                return Err(cfg_err(
                    format!("{f}.default"),
                    &d.len(),
                    format!("default has {} elements, port size is {}", d.len(), p.size),
                ));
            }
            if let Some(v) = d.iter().find(|v| !v.is_finite()) {
                return Err(cfg_err(
                    format!("{f}.default"),
                    v,
                    "default values must be finite".into(),
                ));
            }
        }
    }
    Ok(())
}

fn layout(specs: &[PortSpec]) -> (Vec<Span>, usize) {
    let mut start = 0;
    let spans = specs
        .iter()
        .map(|p| {
            let s = Span { start, len: p.size };
            start += p.size;
            s
        })
        .collect();
    (spans, start)
}

fn offset_span(base: Span, rel: Span) -> Span {
    Span {
        start: base.start + rel.start,
        len: rel.len,
    }
}

#[derive(Clone, Copy, PartialEq)]
enum PortDir {
    Input,
    Output,
}

fn resolve(
    nodes: &[Node],
    path: &str,
    dir: PortDir,
    field: &str,
    cfg_err: &dyn Fn(String, &dyn std::fmt::Display, String) -> AmtcError,
) -> Result<(usize, usize)> {
    let Some((comp, port)) = path.split_once('.') else {
        return Err(cfg_err(
            field.into(),
            &path,
            "expected `component.port`".into(),
        ));
    };
    let Some(ni) = nodes.iter().position(|n| &*n.name == comp) else {
        let names: Vec<&str> = nodes.iter().map(|n| &*n.name).collect();
        return Err(cfg_err(
            field.into(),
            &path,
            format!(
                "unknown component `{comp}` (components: {})",
                names.join(", ")
            ),
        ));
    };
    let node = &nodes[ni];
    let (ports, other, what, other_what) = match dir {
        PortDir::Output => (&node.out_specs, &node.in_specs, "output", "an input"),
        PortDir::Input => (&node.in_specs, &node.out_specs, "input", "an output"),
    };
    match port_index(ports, port) {
        Some(p) => Ok((ni, p)),
        None => {
            let names: Vec<&str> = ports.iter().map(|p| &*p.name).collect();
            let hint = if port_index(other, port).is_some() {
                format!(" (`{port}` is {other_what})")
            } else {
                String::new()
            };
            Err(cfg_err(
                field.into(),
                &path,
                format!(
                    "component `{comp}` ({}) has no {what} port `{port}`{hint}; its {what}s: {}",
                    node.component.kind(),
                    names.join(", ")
                ),
            ))
        }
    }
}

// ---------------------------------------------------------------------------------------
// Plug-and-play: building components from config
// ---------------------------------------------------------------------------------------

/// What a factory knows besides the component's own config.
pub struct FactoryContext<'a> {
    /// File or object the graph config came from (for error messages).
    pub source_name: &'a str,
    /// Base clock step, s (to turn a `period_s` parameter into ticks with
    /// [`period_ticks_from_s`]).
    pub base_dt_s: f64,
}

impl FactoryContext<'_> {
    /// Deserializes `config.params` into the implementation's parameter struct (give it
    /// `#[serde(deny_unknown_fields)]` so misspelt keys are rejected).
    ///
    /// # Errors
    /// [`AmtcError::Config`] with field `components.<name>.params` and the parser's message.
    pub fn params<T: serde::de::DeserializeOwned>(&self, config: &ComponentConfig) -> Result<T> {
        toml::Value::Table(config.params.clone())
            .try_into::<T>()
            .map_err(|e| {
                AmtcError::config(
                    self.source_name,
                    format!("components.{}.params", config.name),
                    &config.kind,
                    e.to_string(),
                )
            })
    }

    /// [`period_ticks_from_s`] with the error naming `components.<name>.params.<key>`.
    ///
    /// # Errors
    /// [`AmtcError::Config`] when `period_s` is not a whole multiple of the base step.
    pub fn period_ticks(&self, config: &ComponentConfig, key: &str, period_s: f64) -> Result<u32> {
        period_ticks_from_s(period_s, self.base_dt_s).map_err(|e| match e {
            AmtcError::Config { value, reason, .. } => AmtcError::config(
                self.source_name,
                format!("components.{}.params.{key}", config.name),
                value,
                reason,
            ),
            other => other,
        })
    }
}

/// Makes a component from its config.
pub type ComponentFactory =
    Box<dyn Fn(&ComponentConfig, &FactoryContext<'_>) -> Result<Box<dyn Component>> + Send + Sync>;

/// Which implementation a `kind` names: the table that makes the graph plug-and-play.
#[derive(Default)]
pub struct ComponentRegistry {
    factories: std::collections::BTreeMap<String, ComponentFactory>,
}

impl ComponentRegistry {
    /// An empty registry.
    pub fn new() -> Self {
        Self::default()
    }

    /// Registers the factory of `kind`.
    ///
    /// # Errors
    /// [`AmtcError::Config`] when `kind` is already registered.
    pub fn register<F>(&mut self, kind: impl Into<String>, factory: F) -> Result<()>
    where
        F: Fn(&ComponentConfig, &FactoryContext<'_>) -> Result<Box<dyn Component>>
            + Send
            + Sync
            + 'static,
    {
        let kind = kind.into();
        if self.factories.contains_key(&kind) {
            return Err(AmtcError::config(
                "registry",
                "kind",
                &kind,
                "kind registered twice",
            ));
        }
        self.factories.insert(kind, Box::new(factory));
        Ok(())
    }

    /// Registered kinds, sorted.
    pub fn kinds(&self) -> impl Iterator<Item = &str> {
        self.factories.keys().map(String::as_str)
    }

    /// Makes one component.
    ///
    /// # Errors
    /// [`AmtcError::Config`] for an unknown kind (field `field.kind`); the factory's errors.
    pub fn create(
        &self,
        config: &ComponentConfig,
        field: &str,
        ctx: &FactoryContext<'_>,
    ) -> Result<Box<dyn Component>> {
        match self.factories.get(&config.kind) {
            Some(f) => f(config, ctx),
            None => Err(AmtcError::config(
                ctx.source_name,
                format!("{field}.kind"),
                &config.kind,
                format!(
                    "unknown component kind; known: {}",
                    self.kinds().collect::<Vec<_>>().join(", ")
                ),
            )),
        }
    }

    /// Makes every component of `config.components` and builds the graph.
    ///
    /// # Errors
    /// As [`ComponentRegistry::create`] and [`GraphBuilder::build`].
    pub fn build_graph(&self, config: &GraphConfig, source_name: &str) -> Result<Graph> {
        if !positive(config.base_dt_s) {
            return Err(AmtcError::config(
                source_name,
                "base_dt_s",
                config.base_dt_s,
                "must be positive and finite",
            ));
        }
        let ctx = FactoryContext {
            source_name,
            base_dt_s: config.base_dt_s,
        };
        let mut builder = GraphBuilder::new();
        builder.source_name(source_name);
        for (i, c) in config.components.iter().enumerate() {
            let component = self.create(c, &format!("components[{i}]"), &ctx)?;
            builder.add_boxed(c.name.clone(), component);
        }
        builder.build(config)
    }
}

// ---------------------------------------------------------------------------------------
// The graph
// ---------------------------------------------------------------------------------------

struct Node {
    name: Arc<str>,
    component: Box<dyn Component>,
    period: u32,
    offset: u32,
    in_specs: Vec<PortSpec>,
    out_specs: Vec<PortSpec>,
    /// Port spans relative to `in_span` / `out_span`.
    in_ports: Vec<Span>,
    out_ports: Vec<Span>,
    /// This component's slices of the graph's input and output buffers.
    in_span: Span,
    out_span: Span,
    /// This component's entries in `Graph::copies`.
    copies: Span,
    status: ComponentStatus,
}

/// Before a component fires: `inputs[dst..dst+len] = outputs[src..src+len]`.
#[derive(Clone, Copy)]
struct PortCopy {
    src: usize,
    dst: usize,
    len: usize,
}

/// One edge of the built graph, for documentation and logs.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct EdgeInfo {
    /// Source output, `"instance.port"`.
    pub from: String,
    /// Destination input, `"instance.port"`.
    pub to: String,
    /// True when the consumer sees the source's previous sample (the source fires at or
    /// after the consumer in a tick); false when it sees this tick's value.
    pub feedback: bool,
}

/// Handle to an output port for fast reading (see [`Graph::output_id`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct OutputId {
    span: Span,
}

/// What a tick reported: the worst status and the first component that returned it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TickReport {
    /// The tick that ran.
    pub tick: u64,
    /// Worst status returned in the tick (Fault > Warning > Ok).
    pub status: ComponentStatus,
    /// Index (add order) of the first component that returned `status`; `None` when all were Ok.
    pub component: Option<usize>,
}

/// What [`Graph::run_ticks`] did.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RunOutcome {
    /// Ticks run.
    pub ticks_run: u64,
    /// The tick that faulted, if the run stopped on a fault.
    pub fault: Option<TickReport>,
}

/// Everything needed to put a graph back to an earlier tick (see [`Graph::restore`]).
pub struct GraphSnapshot {
    tick: u64,
    names: Vec<Arc<str>>,
    kinds: Vec<&'static str>,
    outputs: Vec<f64>,
    states: Vec<Box<dyn Any + Send>>,
    statuses: Vec<ComponentStatus>,
}

impl GraphSnapshot {
    /// Tick at which it was taken (the next tick to run after a restore).
    pub fn tick(&self) -> u64 {
        self.tick
    }
}

/// A built, validated component graph and its scheduler.
pub struct Graph {
    base_dt_s: f64,
    tick: u64,
    nodes: Vec<Node>,
    /// Every output port of every component, contiguous per component.
    outputs: Vec<f64>,
    /// Every input port of every component, contiguous per component.
    inputs: Vec<f64>,
    copies: Vec<PortCopy>,
    edges: Vec<EdgeInfo>,
    events: EventLog,
    /// True while [`Graph::set_profiling`] is on.
    profiling: bool,
    /// One accumulator per node (add order); empty until profiling is first switched on.
    profiles: Vec<StepProfile>,
}

#[inline]
fn fires(tick: u64, period: u32, offset: u32) -> bool {
    tick >= u64::from(offset)
        && (tick - u64::from(offset)).checked_rem(u64::from(period)) == Some(0)
}

impl Graph {
    /// Base clock step, s.
    pub fn base_dt_s(&self) -> f64 {
        self.base_dt_s
    }

    /// The next tick to run (ticks run so far).
    pub fn tick(&self) -> u64 {
        self.tick
    }

    /// Time of the next tick, `tick() · base_dt_s`, s. After a tick, an output of a component
    /// that integrates over its period (the plant) is the value at this time.
    pub fn time_s(&self) -> f64 {
        self.tick as f64 * self.base_dt_s
    }

    /// Runs one tick: every component due fires, in add order. Never allocates except to log
    /// an event (a component's own, or a change of its returned status).
    pub fn step_tick(&mut self) -> TickReport {
        let tick = self.tick;
        let time_s = tick as f64 * self.base_dt_s;
        let mut report = TickReport {
            tick,
            status: ComponentStatus::Ok,
            component: None,
        };
        for (ni, node) in self.nodes.iter_mut().enumerate() {
            if !fires(tick, node.period, node.offset) {
                continue;
            }
            let profile = if self.profiling {
                self.profiles.get_mut(ni)
            } else {
                None
            };
            let status = fire(
                node,
                &self.copies,
                &mut self.inputs,
                &mut self.outputs,
                &mut self.events,
                tick,
                time_s,
                self.base_dt_s,
                profile,
            );
            if status != node.status {
                self.events.push(Event {
                    tick,
                    time_s,
                    component: Arc::clone(&node.name),
                    kind: EventKind::StatusChange,
                    message: Cow::Owned(format!("status {:?} -> {:?}", node.status, status)),
                });
                node.status = status;
            }
            if status.severity() > report.status.severity() {
                report.status = status;
                report.component = Some(ni);
            }
        }
        self.tick += 1;
        report
    }

    /// Runs `n` ticks, stopping after a tick in which a component returned a Fault.
    pub fn run_ticks(&mut self, n: u64) -> RunOutcome {
        for i in 0..n {
            let r = self.step_tick();
            if r.status.is_fault() {
                return RunOutcome {
                    ticks_run: i + 1,
                    fault: Some(r),
                };
            }
        }
        RunOutcome {
            ticks_run: n,
            fault: None,
        }
    }

    /// Instance names in firing order.
    pub fn component_names(&self) -> impl Iterator<Item = &str> {
        self.nodes.iter().map(|n| &*n.name)
    }

    /// Instance name of component `index` (add order).
    pub fn component_name(&self, index: usize) -> Option<&str> {
        self.nodes.get(index).map(|n| &*n.name)
    }

    /// Index (add order) of the component called `name`.
    pub fn component_index(&self, name: &str) -> Option<usize> {
        self.nodes.iter().position(|n| &*n.name == name)
    }

    /// Period and offset (ticks) of the component called `name`.
    pub fn schedule_of(&self, name: &str) -> Option<(u32, u32)> {
        self.nodes
            .iter()
            .find(|n| &*n.name == name)
            .map(|n| (n.period, n.offset))
    }

    /// Status the component returned at its last firing (Ok before it first fires).
    pub fn status_of(&self, name: &str) -> Option<ComponentStatus> {
        self.nodes
            .iter()
            .find(|n| &*n.name == name)
            .map(|n| n.status)
    }

    /// The component called `name`, if it is a `T` (to read its state between ticks).
    pub fn component<T: Component>(&self, name: &str) -> Option<&T> {
        let node = self.nodes.iter().find(|n| &*n.name == name)?;
        let any: &dyn Any = &*node.component;
        any.downcast_ref::<T>()
    }

    /// The component called `name`, if it is a `T`, mutably (to inject a command, e.g. a
    /// re-plan, between ticks).
    pub fn component_mut<T: Component>(&mut self, name: &str) -> Option<&mut T> {
        let node = self.nodes.iter_mut().find(|n| &*n.name == name)?;
        let any: &mut dyn Any = &mut *node.component;
        any.downcast_mut::<T>()
    }

    /// The component called `name`, whatever its type.
    pub fn component_dyn(&self, name: &str) -> Option<&dyn Component> {
        self.nodes
            .iter()
            .find(|n| &*n.name == name)
            .map(|n| &*n.component)
    }

    /// Every edge, with whether it is a feedback edge (see the module docs).
    pub fn edges(&self) -> &[EdgeInfo] {
        &self.edges
    }

    /// Every output as `"instance.port"`, in buffer order (for log headers).
    pub fn output_paths(&self) -> Vec<String> {
        self.nodes
            .iter()
            .flat_map(|n| {
                n.out_specs
                    .iter()
                    .map(move |p| format!("{}.{}", n.name, p.name))
            })
            .collect()
    }

    /// A handle to output `"instance.port"`, resolved once for fast reads in a logging loop.
    ///
    /// # Errors
    /// [`AmtcError::Config`] when the path is malformed or names no output.
    pub fn output_id(&self, path: &str) -> Result<OutputId> {
        let cfg_err = |field: String, value: &dyn std::fmt::Display, reason: String| {
            AmtcError::config(DEFAULT_SOURCE, field, value, reason)
        };
        let (ni, p) = resolve(&self.nodes, path, PortDir::Output, "output", &cfg_err)?;
        let node = &self.nodes[ni];
        Ok(OutputId {
            span: offset_span(node.out_span, node.out_ports[p]),
        })
    }

    /// Current values of an output; empty for a handle of another graph.
    pub fn output_by_id(&self, id: OutputId) -> &[f64] {
        self.outputs.get(id.span.range()).unwrap_or(&[])
    }

    /// Current values of output `"instance.port"` (a name lookup: use [`Graph::output_id`] in loops).
    pub fn output(&self, path: &str) -> Option<&[f64]> {
        self.output_id(path).ok().map(|id| self.output_by_id(id))
    }

    /// Overwrites an output between ticks (for bridges and tests); it is held until its
    /// component next writes it.
    ///
    /// # Errors
    /// [`AmtcError::Config`] when `values` has the wrong length or the handle is foreign.
    pub fn set_output(&mut self, id: OutputId, values: &[f64]) -> Result<()> {
        match self.outputs.get_mut(id.span.range()) {
            Some(dst) if dst.len() == values.len() => {
                dst.copy_from_slice(values);
                Ok(())
            }
            _ => Err(AmtcError::config(
                DEFAULT_SOURCE,
                "output",
                values.len(),
                "wrong number of values for this output",
            )),
        }
    }

    /// Events logged since the last drain, oldest first.
    pub fn events(&self) -> &[Event] {
        &self.events.events
    }

    /// Removes and yields the logged events (the log keeps its capacity).
    pub fn drain_events(&mut self) -> std::vec::Drain<'_, Event> {
        self.events.events.drain(..)
    }

    /// Events not stored because the log held [`EVENT_LOG_CAPACITY`] undrained events.
    pub fn events_dropped(&self) -> u64 {
        self.events.dropped
    }

    /// Logs an event from outside the tick (e.g. a re-plan injected by the caller), stamped
    /// with the current tick.
    pub fn push_event(
        &mut self,
        source: &str,
        kind: EventKind,
        message: impl Into<Cow<'static, str>>,
    ) {
        self.events.push(Event {
            tick: self.tick,
            time_s: self.time_s(),
            component: Arc::from(source),
            kind,
            message: message.into(),
        });
    }

    /// Swaps the implementation of a box between ticks (e.g. the controller between tasks).
    /// The new component must declare the same ports, period and offset; its
    /// [`Component::init`] sees the current outputs (for a bumpless start) and may overwrite
    /// them. A [`EventKind::Reconfig`] event is logged. Snapshots taken before the swap no
    /// longer restore (the implementation differs).
    ///
    /// # Errors
    /// [`AmtcError::Config`] for an unknown name or a different interface; the new
    /// component's `init` errors. On error the old component stays, outputs unchanged.
    pub fn replace_component(
        &mut self,
        name: &str,
        mut component: Box<dyn Component>,
    ) -> Result<()> {
        let base_dt_s = self.base_dt_s;
        let tick = self.tick;
        let Some(node) = self.nodes.iter_mut().find(|n| &*n.name == name) else {
            return Err(AmtcError::config(
                DEFAULT_SOURCE,
                "components",
                name,
                "no component of this name",
            ));
        };
        let field = format!("components.{name}");
        if component.inputs() != node.in_specs.as_slice()
            || component.outputs() != node.out_specs.as_slice()
        {
            return Err(AmtcError::config(
                DEFAULT_SOURCE,
                field,
                component.kind(),
                format!(
                    "replacement must declare the same ports as {}",
                    node.component.kind()
                ),
            ));
        }
        if component.period_ticks() != node.period || component.offset_ticks() != node.offset {
            return Err(AmtcError::config(
                DEFAULT_SOURCE,
                field,
                component.kind(),
                format!(
                    "replacement must have period {} and offset {} ticks",
                    node.period, node.offset
                ),
            ));
        }
        let Some(out) = self.outputs.get_mut(node.out_span.range()) else {
            return Err(AmtcError::Solver(format!(
                "runtime: output buffer of `{name}` out of range"
            )));
        };
        let saved = out.to_vec();
        let ctx = InitContext {
            name,
            base_dt_s,
            period_s: f64::from(node.period) * base_dt_s,
        };
        let mut outs = Outputs {
            data: out,
            spans: &node.out_ports,
            specs: &node.out_specs,
        };
        if let Err(e) = component.init(&ctx, &mut outs) {
            outs.data.copy_from_slice(&saved);
            return Err(e);
        }
        let message = format!("{} replaced by {}", node.component.kind(), component.kind());
        node.component = component;
        node.status = ComponentStatus::Ok;
        let event = Event {
            tick,
            time_s: tick as f64 * base_dt_s,
            component: Arc::clone(&node.name),
            kind: EventKind::Reconfig,
            message: Cow::Owned(message),
        };
        self.events.push(event);
        Ok(())
    }

    /// Captures the tick, every output buffer, every component's state and status.
    /// Events are not part of it (they are the caller's history).
    pub fn snapshot(&self) -> GraphSnapshot {
        GraphSnapshot {
            tick: self.tick,
            names: self.nodes.iter().map(|n| Arc::clone(&n.name)).collect(),
            kinds: self.nodes.iter().map(|n| n.component.kind()).collect(),
            outputs: self.outputs.clone(),
            states: self.nodes.iter().map(|n| n.component.snapshot()).collect(),
            statuses: self.nodes.iter().map(|n| n.status).collect(),
        }
    }

    /// Puts the graph back to a snapshot of this graph (or of one built identically);
    /// running on from it reproduces the original run bit for bit.
    ///
    /// # Errors
    /// [`AmtcError::Config`] when the snapshot comes from a graph with other components or
    /// buffers (nothing is changed), or a component rejects its state (the graph is then
    /// partly restored: restore a good snapshot before running on).
    pub fn restore(&mut self, snapshot: &GraphSnapshot) -> Result<()> {
        let same_layout = snapshot.names.len() == self.nodes.len()
            && snapshot
                .names
                .iter()
                .zip(&self.nodes)
                .all(|(a, n)| **a == *n.name)
            && snapshot.kinds.len() == self.nodes.len()
            && snapshot
                .kinds
                .iter()
                .zip(&self.nodes)
                .all(|(k, n)| *k == n.component.kind())
            && snapshot.outputs.len() == self.outputs.len()
            && snapshot.states.len() == self.nodes.len()
            && snapshot.statuses.len() == self.nodes.len();
        if !same_layout {
            let names: Vec<&str> = snapshot.names.iter().map(|n| &**n).collect();
            return Err(AmtcError::config(
                "snapshot",
                "components",
                names.join(", "),
                "snapshot was taken from a graph with other components, implementations or ports",
            ));
        }
        for ((node, state), status) in self
            .nodes
            .iter_mut()
            .zip(&snapshot.states)
            .zip(&snapshot.statuses)
        {
            node.component.restore(&**state).map_err(|e| match e {
                AmtcError::Config { reason, value, .. } => AmtcError::config(
                    "snapshot",
                    format!("components.{}", node.name),
                    value,
                    reason,
                ),
                other => other,
            })?;
            node.status = *status;
        }
        self.outputs.copy_from_slice(&snapshot.outputs);
        self.tick = snapshot.tick;
        Ok(())
    }
}

/// Fires one component: refresh its inputs from their sources, then step it.
#[allow(clippy::too_many_arguments)]
#[inline]
fn fire(
    node: &mut Node,
    copies: &[PortCopy],
    inputs: &mut [f64],
    outputs: &mut [f64],
    log: &mut EventLog,
    tick: u64,
    time_s: f64,
    base_dt_s: f64,
    profile: Option<&mut StepProfile>,
) -> ComponentStatus {
    // Spans were built from the same buffers; a failed lookup would be a runtime bug, and is
    // reported as a fault rather than a panic.
    const INTERNAL: ComponentStatus = ComponentStatus::Fault(u32::MAX);
    for c in copies.get(node.copies.range()).unwrap_or(&[]) {
        match (
            outputs.get(c.src..c.src + c.len),
            inputs.get_mut(c.dst..c.dst + c.len),
        ) {
            (Some(s), Some(d)) => d.copy_from_slice(s),
            _ => return INTERNAL,
        }
    }
    let (Some(in_data), Some(out_data)) = (
        inputs.get(node.in_span.range()),
        outputs.get_mut(node.out_span.range()),
    ) else {
        return INTERNAL;
    };
    let ins = Inputs {
        data: in_data,
        spans: &node.in_ports,
        specs: &node.in_specs,
    };
    let mut outs = Outputs {
        data: out_data,
        spans: &node.out_ports,
        specs: &node.out_specs,
    };
    let mut ctx = StepContext {
        tick,
        time_s,
        base_dt_s,
        period_s: f64::from(node.period) * base_dt_s,
        component: &node.name,
        log,
    };
    match profile {
        None => node.component.step(&mut ctx, &ins, &mut outs),
        Some(p) => {
            let t0 = Instant::now();
            let status = node.component.step(&mut ctx, &ins, &mut outs);
            p.record(t0.elapsed());
            status
        }
    }
}

// ---------------------------------------------------------------------------------------
// Profiling
// ---------------------------------------------------------------------------------------

/// Sub-bins per octave of the step-time histogram is `2^PROFILE_SUB_BITS`: a quantile is
/// reported to within 1/32 of its value (half a sub-bin).
const PROFILE_SUB_BITS: u32 = 4;
const PROFILE_SUB: usize = 1 << PROFILE_SUB_BITS;
/// Step times of `2^PROFILE_MAX_EXP` ns (≈ 18 min) and above share the last bin.
const PROFILE_MAX_EXP: u32 = 40;
/// Bins: exact below `PROFILE_SUB` ns, then `PROFILE_SUB` per octave up to `PROFILE_MAX_EXP`.
const PROFILE_BINS: usize = PROFILE_SUB * (PROFILE_MAX_EXP - PROFILE_SUB_BITS + 1) as usize;

/// Histogram bin of a step time in ns (log-linear, like HdrHistogram).
#[inline]
fn profile_bin(ns: u64) -> usize {
    if ns < PROFILE_SUB as u64 {
        return ns as usize;
    }
    let e = 63 - ns.leading_zeros(); // ns in [2^e, 2^(e+1)), e >= PROFILE_SUB_BITS
    if e >= PROFILE_MAX_EXP {
        return PROFILE_BINS - 1;
    }
    let sub = (ns >> (e - PROFILE_SUB_BITS)) as usize - PROFILE_SUB;
    PROFILE_SUB * (e - PROFILE_SUB_BITS + 1) as usize + sub
}

/// `(lowest value, width)` in ns of histogram bin `bin`.
fn profile_bin_range(bin: usize) -> (u64, u64) {
    if bin < PROFILE_SUB {
        return (bin as u64, 1);
    }
    let shift = (bin / PROFILE_SUB - 1) as u32; // = e - PROFILE_SUB_BITS
    let sub = (bin % PROFILE_SUB) as u64;
    ((PROFILE_SUB as u64 + sub) << shift, 1 << shift)
}

/// Step-time accumulator of one component: allocated when profiling is switched on, so
/// [`StepProfile::record`] never allocates.
#[derive(Clone, Debug)]
struct StepProfile {
    calls: u64,
    total_ns: u64,
    min_ns: u64,
    max_ns: u64,
    hist: Box<[u64]>,
}

impl StepProfile {
    fn new() -> Self {
        StepProfile {
            calls: 0,
            total_ns: 0,
            min_ns: u64::MAX,
            max_ns: 0,
            hist: vec![0; PROFILE_BINS].into_boxed_slice(),
        }
    }

    fn clear(&mut self) {
        self.calls = 0;
        self.total_ns = 0;
        self.min_ns = u64::MAX;
        self.max_ns = 0;
        self.hist.fill(0);
    }

    #[inline]
    fn record(&mut self, elapsed: std::time::Duration) {
        let ns = u64::try_from(elapsed.as_nanos()).unwrap_or(u64::MAX);
        self.calls = self.calls.saturating_add(1);
        self.total_ns = self.total_ns.saturating_add(ns);
        self.min_ns = self.min_ns.min(ns);
        self.max_ns = self.max_ns.max(ns);
        if let Some(c) = self.hist.get_mut(profile_bin(ns)) {
            *c += 1;
        }
    }

    /// The `q`-quantile (0 < q ≤ 1) in ns: the middle of the bin holding the sample of rank
    /// `ceil(q · calls)`, kept inside the observed `[min, max]`; 0 with no calls.
    fn quantile_ns(&self, q: f64) -> f64 {
        if self.calls == 0 {
            return 0.0;
        }
        let rank = ((q * self.calls as f64).ceil() as u64).clamp(1, self.calls);
        let mut seen = 0u64;
        for (bin, &n) in self.hist.iter().enumerate() {
            seen += n;
            if seen >= rank {
                let (lo, width) = profile_bin_range(bin);
                let mid = lo as f64 + (width - 1) as f64 / 2.0;
                return mid.clamp(self.min_ns as f64, self.max_ns as f64);
            }
        }
        self.max_ns as f64
    }
}

/// Step times of one component while profiling was on (see [`Graph::set_profiling`]).
/// Times are of [`Component::step`] alone (not the input copies), wall clock, and include
/// the cost of reading the clock (some tens of ns). Quantiles come from a log-linear
/// histogram and are within 1/32 of the exact sample quantile.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ComponentProfile {
    /// Instance name.
    pub name: String,
    /// Timed firings.
    pub calls: u64,
    /// Sum of the step times, s.
    pub total_s: f64,
    /// Mean step time, µs (0 with no calls).
    pub mean_us: f64,
    /// Median step time, µs.
    pub p50_us: f64,
    /// 99th-percentile step time, µs.
    pub p99_us: f64,
    /// Longest step time, µs.
    pub max_us: f64,
}

impl Graph {
    /// Switches step-time profiling on or off (off after build). The first switch-on
    /// allocates one fixed-size accumulator per component; after that, ticks still never
    /// allocate. Switching off keeps the figures (read them with [`Graph::profile`]);
    /// switching on again adds to them; [`Graph::reset_profile`] zeroes them. Profiles are
    /// measurements, not state: snapshots neither capture nor restore them, and a
    /// [`Graph::replace_component`] keeps the box's accumulator.
    pub fn set_profiling(&mut self, on: bool) {
        if on && self.profiles.len() != self.nodes.len() {
            self.profiles = self.nodes.iter().map(|_| StepProfile::new()).collect();
        }
        self.profiling = on;
    }

    /// True while profiling is on.
    pub fn is_profiling(&self) -> bool {
        self.profiling
    }

    /// Zeroes every component's profile (no allocation).
    pub fn reset_profile(&mut self) {
        for p in &mut self.profiles {
            p.clear();
        }
    }

    /// One entry per component, in firing order: the step times recorded while profiling
    /// was on (all zero if it never was).
    pub fn profile(&self) -> Vec<ComponentProfile> {
        const US: f64 = 1e-3;
        self.nodes
            .iter()
            .enumerate()
            .map(|(i, node)| {
                let name = node.name.to_string();
                match self.profiles.get(i).filter(|p| p.calls > 0) {
                    Some(p) => ComponentProfile {
                        name,
                        calls: p.calls,
                        total_s: p.total_ns as f64 * 1e-9,
                        mean_us: p.total_ns as f64 / p.calls as f64 * US,
                        p50_us: p.quantile_ns(0.5) * US,
                        p99_us: p.quantile_ns(0.99) * US,
                        max_us: p.max_ns as f64 * US,
                    },
                    None => ComponentProfile {
                        name,
                        calls: 0,
                        total_s: 0.0,
                        mean_us: 0.0,
                        p50_us: 0.0,
                        p99_us: 0.0,
                        max_us: 0.0,
                    },
                }
            })
            .collect()
    }
}

#[cfg(test)]
#[path = "runtime_tests.rs"]
pub(crate) mod tests;

#[cfg(test)]
mod profile_tests {
    //! Profiling counts (never wall-clock times) and the histogram's quantile arithmetic.

    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Counts its own firings and writes the count.
    #[derive(Clone)]
    struct Counter {
        period: u32,
        offset: u32,
        fired: u64,
    }

    static COUNTER_OUT: [PortSpec; 1] = [PortSpec::new("count", 1)];

    impl Component for Counter {
        fn inputs(&self) -> &[PortSpec] {
            &[]
        }
        fn outputs(&self) -> &[PortSpec] {
            &COUNTER_OUT
        }
        fn period_ticks(&self) -> u32 {
            self.period
        }
        fn offset_ticks(&self) -> u32 {
            self.offset
        }
        fn step(
            &mut self,
            _ctx: &mut StepContext<'_>,
            _inputs: &Inputs<'_>,
            outputs: &mut Outputs<'_>,
        ) -> ComponentStatus {
            self.fired += 1;
            let _ = outputs.set_scalar(0, self.fired as f64);
            ComponentStatus::Ok
        }
        fn snapshot(&self) -> Box<dyn Any + Send> {
            snapshot_clone(self)
        }
        fn restore(&mut self, s: &dyn Any) -> Result<()> {
            restore_clone(self, s)
        }
    }

    const SCHEDULES: [(&str, u32, u32); 3] = [("fast", 1, 0), ("slow", 5, 2), ("slower", 7, 3)];

    fn graph() -> Graph {
        let mut b = GraphBuilder::new();
        for (name, period, offset) in SCHEDULES {
            b.add(
                name,
                Counter {
                    period,
                    offset,
                    fired: 0,
                },
            );
        }
        b.build(&GraphConfig::new(0.01, Vec::new()))
            .expect("graph builds")
    }

    /// Firings of a (period, offset) component in ticks `[from, to)`, by enumeration.
    fn firings(period: u32, offset: u32, from: u64, to: u64) -> u64 {
        (from..to)
            .filter(|&t| t >= u64::from(offset) && (t - u64::from(offset)) % u64::from(period) == 0)
            .count() as u64
    }

    fn calls(g: &Graph) -> Vec<u64> {
        g.profile().iter().map(|p| p.calls).collect()
    }

    fn fired(g: &Graph) -> Vec<u64> {
        SCHEDULES
            .iter()
            .map(|(n, _, _)| g.component::<Counter>(n).map(|c| c.fired).unwrap_or(0))
            .collect()
    }

    #[test]
    fn profiling_counts_exactly_the_firings_while_it_is_on() {
        let mut g = graph();
        assert!(!g.is_profiling());
        let names: Vec<String> = g.profile().into_iter().map(|p| p.name).collect();
        assert_eq!(names, ["fast", "slow", "slower"]);

        // Off by default: nothing is recorded.
        g.run_ticks(100);
        assert_eq!(calls(&g), [0, 0, 0]);

        // On for ticks 100..237: one call per firing, equal to the components' own counts.
        let before = fired(&g);
        g.set_profiling(true);
        g.run_ticks(137);
        let expected: Vec<u64> = SCHEDULES
            .iter()
            .map(|&(_, p, o)| firings(p, o, 100, 237))
            .collect();
        assert_eq!(expected, [137, 27, 20]);
        assert_eq!(calls(&g), expected);
        let delta: Vec<u64> = fired(&g).iter().zip(&before).map(|(a, b)| a - b).collect();
        assert_eq!(delta, expected);
        for p in g.profile() {
            // Orderings only: the values are wall-clock and never compared with a number.
            assert!(p.p50_us <= p.p99_us && p.p99_us <= p.max_us, "{p:?}");
            assert!(
                p.mean_us <= p.max_us && p.mean_us >= 0.0 && p.total_s >= 0.0,
                "{p:?}"
            );
        }

        // Off again: the figures stay, and do not grow.
        g.set_profiling(false);
        g.run_ticks(50);
        assert_eq!(calls(&g), expected);

        // On again: they accumulate; a snapshot/restore does not touch them.
        let snap = g.snapshot();
        g.set_profiling(true);
        g.run_ticks(30);
        let more: Vec<u64> = SCHEDULES
            .iter()
            .zip(&expected)
            .map(|(&(_, p, o), e)| e + firings(p, o, 287, 317))
            .collect();
        assert_eq!(calls(&g), more);
        g.restore(&snap).expect("restores");
        assert_eq!(calls(&g), more);

        g.reset_profile();
        assert_eq!(calls(&g), [0, 0, 0]);
        assert!(g.is_profiling());
        g.step_tick(); // tick 287 again, after the restore
        assert_eq!(
            calls(&g),
            [1, firings(5, 2, 287, 288), firings(7, 3, 287, 288)]
        );
    }

    #[test]
    fn histogram_bins_tile_the_range_and_contain_their_values() {
        let mut next = 0u64;
        for bin in 0..PROFILE_BINS {
            let (lo, width) = profile_bin_range(bin);
            assert_eq!(
                lo,
                next,
                "bin {bin} starts where bin {} ends",
                bin.wrapping_sub(1)
            );
            assert!(
                width == 1 || width * PROFILE_SUB as u64 <= lo,
                "bin {bin}: width {width}, lo {lo}"
            );
            assert_eq!(profile_bin(lo), bin);
            assert_eq!(profile_bin(lo + width - 1), bin);
            next = lo + width;
        }
        assert_eq!(next, 1 << PROFILE_MAX_EXP);
        assert_eq!(profile_bin(u64::MAX), PROFILE_BINS - 1);
    }

    #[test]
    fn quantiles_match_the_sorted_samples_to_one_thirty_second() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for case in 0..50 {
            let n = rng.random_range(1..5000usize);
            // Log-uniform between 3 ns and 30 ms, sometimes with a heavy tail.
            let mut ns: Vec<u64> = (0..n)
                .map(|_| {
                    let e: f64 = rng.random_range(0.5..7.5);
                    let tail = if rng.random_bool(0.02) { 1000.0 } else { 1.0 };
                    (10f64.powf(e) * tail) as u64
                })
                .collect();
            let mut p = StepProfile::new();
            for &v in &ns {
                p.record(std::time::Duration::from_nanos(v));
            }
            ns.sort_unstable();
            assert_eq!(p.calls, n as u64);
            assert_eq!(p.total_ns, ns.iter().sum::<u64>());
            for q in [0.01, 0.5, 0.9, 0.99, 1.0] {
                let rank = ((q * n as f64).ceil() as usize).clamp(1, n);
                let exact = ns[rank - 1] as f64;
                let got = p.quantile_ns(q);
                assert!(
                    (got - exact).abs() <= exact / 32.0 + 0.5,
                    "case {case}, n {n}, q {q}: histogram {got} ns, exact {exact} ns"
                );
            }
        }
    }
}
