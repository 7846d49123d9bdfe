//! Statuses a component returns, the events the runtime records, and the contexts a
//! component is stepped and initialised with.

use super::*;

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
pub(crate) struct EventLog {
    pub(crate) events: Vec<Event>,
    pub(crate) dropped: u64,
}

impl EventLog {
    pub(crate) fn new() -> Self {
        EventLog {
            events: Vec::with_capacity(EVENT_LOG_RESERVE),
            dropped: 0,
        }
    }

    pub(crate) fn push(&mut self, event: Event) {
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
    pub(crate) component: &'a Arc<str>,
    pub(crate) log: &'a mut EventLog,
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
