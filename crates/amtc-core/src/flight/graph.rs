//! The flight graph of the five boxes as data (SPEC §1, §8): the boxes in firing order
//! with the component kind that fills each, how their ports connect, the message kind
//! each connection carries on the wire, and the registry that builds the boxes. The
//! in-process [`Simulation`] builds its graph from [`FlightParts::graph_config`] through
//! [`flight_registry`]; the distributed runner reads the same description
//! ([`FlightParts::graph_description`], exported as `amtc._core.flight_graph`) to know
//! which process feeds which input.

use std::sync::Arc;

use super::*;
use crate::runtime::{ComponentConfig, ComponentRegistry};

/// One box of the flight graph.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoxSpec {
    /// Instance name (in connections, logs, snapshots, process names).
    pub name: &'static str,
    /// Component kind in the registry.
    pub kind: &'static str,
    /// Firing phase of the box's process within its period, in periods (distributed
    /// flights: the vehicle integrates `[kP, (k+1)P]` at ½ and publishes `x((k+1)P)`;
    /// planner and trajectory generator fire at −¼ (they need that state), the controller
    /// at 0 (it needs state and set point), the adaptation ¼ control period after it).
    pub phase: f64,
    /// Inputs the box's process must have heard before its first firing (distributed
    /// flights: a mid level that has not heard the planner would publish the idle hover
    /// at the start position after a restart).
    pub required: &'static [&'static str],
    /// Inputs whose messages of the step fire the box's process as soon as they have
    /// arrived (event-driven; at the phase instant at the latest). `acm_update` is the
    /// previous adaptation step's (the feedback edge).
    pub fires_on: &'static [&'static str],
}

/// The boxes, in firing order (the adaptation only in a flight that has one).
pub const BOXES: [BoxSpec; 5] = [
    BoxSpec {
        name: "high_level",
        kind: "mission_planner",
        phase: -0.25,
        required: &["state"],
        fires_on: &[],
    },
    BoxSpec {
        name: "mid_level",
        kind: "trajectory_generator",
        phase: -0.25,
        required: &["task", "state"],
        fires_on: &["state"],
    },
    BoxSpec {
        name: "controller",
        kind: "controller_box",
        phase: 0.0,
        required: &["state"],
        fires_on: &["state", "setpoint", "acm_update"],
    },
    BoxSpec {
        name: ADAPTATION,
        kind: "adaptation_mechanism",
        phase: 0.25,
        required: &[],
        fires_on: &[],
    },
    BoxSpec {
        name: "vehicle",
        kind: "vehicle_link",
        phase: 0.5,
        required: &[],
        fires_on: &[],
    },
];

/// The wire message kind ([`crate::flight::wire::WIRE_KINDS`]) of each output that
/// crosses between processes.
pub const OUTPUT_WIRE_KINDS: [(&str, &str); 11] = [
    ("vehicle.state", "STATE"),
    ("vehicle.applied_u", "APPLIED_U"),
    ("vehicle.link", "LINK"),
    ("high_level.task", "TASK"),
    ("mid_level.task_status", "TASK_STATUS"),
    ("mid_level.setpoint", "SETPOINT"),
    ("mid_level.preview", "PREVIEW"),
    ("controller.u", "U"),
    ("controller.mode", "MODE"),
    ("adaptation.acm_update", "ACM_UPDATE"),
    ("adaptation.status", "ADAPT_STATUS"),
];

/// Default connections of the flight graph.
pub fn default_connections() -> Vec<Connection> {
    [
        ("vehicle.state", "high_level.state"),
        ("mid_level.task_status", "high_level.task_status"),
        ("vehicle.state", "mid_level.state"),
        ("high_level.task", "mid_level.task"),
        // The link failsafe's phase: the trajectory generator holds its progress while
        // the link flies its own hold and re-plans from the actual state at hand-back.
        ("vehicle.link", "mid_level.link"),
        ("vehicle.state", "controller.state"),
        ("mid_level.setpoint", "controller.setpoint"),
        ("controller.u", "vehicle.u"),
    ]
    .into_iter()
    .map(|(a, b)| Connection::new(a, b))
    .collect()
}

/// Names of the flight graph's components, in firing order (the adaptation mechanism,
/// [`ADAPTATION`], joins them between `controller` and `vehicle` when the flight has one:
/// see [`FlightParts::components`]).
pub const COMPONENTS: [&str; 4] = ["high_level", "mid_level", "controller", "vehicle"];

/// Name of the adaptation mechanism component.
pub const ADAPTATION: &str = "adaptation";

/// Connections of the adaptation mechanism (added when the flight has one). State and
/// applied actuators come from the vehicle (feedback: x(k) and u(k−1) at tick k), the
/// preview and the mode from this tick's mid level and controller; `acm_update` goes back
/// to the controller (feedback: applied at the next control step).
pub fn adaptation_connections() -> Vec<Connection> {
    [
        ("vehicle.state", "adaptation.state"),
        ("vehicle.applied_u", "adaptation.applied_u"),
        ("mid_level.preview", "adaptation.preview"),
        ("controller.mode", "adaptation.mode"),
        ("adaptation.acm_update", "controller.acm_update"),
    ]
    .into_iter()
    .map(|(a, b)| Connection::new(a, b))
    .collect()
}

/// One connection of the flight graph as the distributed runner sees it.
#[derive(Debug, Clone, PartialEq)]
pub struct Link {
    /// Producing box.
    pub from_box: String,
    /// Its output port.
    pub from_port: String,
    /// Consuming box.
    pub to_box: String,
    /// Its input port.
    pub to_port: String,
    /// The wire message kind the connection carries.
    pub wire_kind: &'static str,
}

/// The flight graph as the distributed runner reads it: the boxes of this flight in
/// firing order with their periods, and every connection.
#[derive(Debug, Clone, PartialEq)]
pub struct GraphDescription {
    /// `(box, period_s)` in firing order.
    pub boxes: Vec<(BoxSpec, f64)>,
    /// The connections.
    pub links: Vec<Link>,
}

impl FlightParts {
    /// The graph of this flight as data: the boxes in firing order (each of its
    /// [`BoxSpec::kind`]) and the connections.
    pub fn graph_config(&self) -> GraphConfig {
        let mut connections = default_connections();
        if self.has_adaptation() {
            connections.extend(adaptation_connections());
        }
        let mut g = GraphConfig::new(self.base_dt_s, connections);
        g.components = self
            .components()
            .into_iter()
            .filter_map(|n| BOXES.iter().find(|b| b.name == n))
            .map(|b| ComponentConfig {
                name: b.name.to_string(),
                kind: b.kind.to_string(),
                params: Default::default(),
            })
            .collect();
        g
    }

    /// The flight graph as the distributed runner reads it.
    ///
    /// # Errors
    /// [`AmtcError::Config`] when a component cannot be built or a connection crosses no
    /// wire kind.
    pub fn graph_description(&self) -> Result<GraphDescription> {
        let cfg = self.graph_config();
        let mut boxes = Vec::with_capacity(cfg.components.len());
        for c in &cfg.components {
            let spec = *BOXES.iter().find(|b| b.name == c.name).ok_or_else(|| {
                AmtcError::config(
                    "flight",
                    "components",
                    &c.name,
                    "not a box of the flight graph",
                )
            })?;
            let period = f64::from(self.component(&c.name)?.period_ticks()) * self.base_dt_s;
            boxes.push((spec, period));
        }
        let mut links = Vec::with_capacity(cfg.connections.len());
        for c in &cfg.connections {
            let (from_box, from_port) = c.from.split_once('.').unwrap_or((&c.from, ""));
            let (to_box, to_port) = c.to.split_once('.').unwrap_or((&c.to, ""));
            let wire_kind = OUTPUT_WIRE_KINDS
                .iter()
                .find(|(o, _)| *o == c.from)
                .map(|(_, k)| *k)
                .ok_or_else(|| {
                    AmtcError::config(
                        "flight",
                        "connections",
                        &c.from,
                        "output without a wire kind",
                    )
                })?;
            links.push(Link {
                from_box: from_box.to_string(),
                from_port: from_port.to_string(),
                to_box: to_box.to_string(),
                to_port: to_port.to_string(),
                wire_kind,
            });
        }
        Ok(GraphDescription { boxes, links })
    }
}

/// The registry of the flight's component kinds, each built from `parts` (the flight's
/// validated configuration). A new box is one registration here plus its [`BoxSpec`].
///
/// # Errors
/// Never for the built-in kinds (a kind registered twice would be a programming error,
/// reported as [`AmtcError::Config`]).
pub fn flight_registry(parts: &Arc<FlightParts>) -> Result<ComponentRegistry> {
    let mut reg = ComponentRegistry::new();
    for b in BOXES {
        let p = Arc::clone(parts);
        reg.register(
            b.kind,
            move |c: &ComponentConfig, _ctx: &FactoryContext<'_>| {
                let comp = p.component(&c.name)?;
                // The kind a component reports (snapshots, errors) is the kind it is
                // registered under: one name per box.
                if comp.kind() != b.kind {
                    return Err(AmtcError::config(
                        "flight graph",
                        format!("{}.kind", c.name),
                        comp.kind(),
                        format!("registered as {:?}", b.kind),
                    ));
                }
                Ok(comp)
            },
        )?;
    }
    Ok(reg)
}
