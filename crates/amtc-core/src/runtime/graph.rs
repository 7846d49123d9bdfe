//! The [`Graph`]: the deterministic multi-rate scheduler that owns time (firing,
//! forward and feedback edges, zero-order hold), component replacement and snapshots.

use super::*;

pub(crate) struct Node {
    pub(crate) name: Arc<str>,
    pub(crate) component: Box<dyn Component>,
    pub(crate) period: u32,
    pub(crate) offset: u32,
    pub(crate) in_specs: Vec<PortSpec>,
    pub(crate) out_specs: Vec<PortSpec>,
    /// Port spans relative to `in_span` / `out_span`.
    pub(crate) in_ports: Vec<Span>,
    pub(crate) out_ports: Vec<Span>,
    /// This component's slices of the graph's input and output buffers.
    pub(crate) in_span: Span,
    pub(crate) out_span: Span,
    /// This component's entries in `Graph::copies`.
    pub(crate) copies: Span,
    pub(crate) status: ComponentStatus,
}

/// Before a component fires: `inputs[dst..dst+len] = outputs[src..src+len]`.
#[derive(Clone, Copy)]
pub(crate) struct PortCopy {
    pub(crate) src: usize,
    pub(crate) dst: usize,
    pub(crate) len: usize,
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
    pub(crate) span: Span,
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
    pub(crate) tick: u64,
    pub(crate) names: Vec<Arc<str>>,
    pub(crate) kinds: Vec<&'static str>,
    pub(crate) outputs: Vec<f64>,
    pub(crate) states: Vec<Box<dyn Any + Send>>,
    pub(crate) statuses: Vec<ComponentStatus>,
}

impl GraphSnapshot {
    /// Tick at which it was taken (the next tick to run after a restore).
    pub fn tick(&self) -> u64 {
        self.tick
    }
}

/// A built, validated component graph and its scheduler.
pub struct Graph {
    pub(crate) base_dt_s: f64,
    pub(crate) tick: u64,
    pub(crate) nodes: Vec<Node>,
    /// Every output port of every component, contiguous per component.
    pub(crate) outputs: Vec<f64>,
    /// Every input port of every component, contiguous per component.
    pub(crate) inputs: Vec<f64>,
    pub(crate) copies: Vec<PortCopy>,
    pub(crate) edges: Vec<EdgeInfo>,
    pub(crate) events: EventLog,
    /// True while [`Graph::set_profiling`] is on.
    pub(crate) profiling: bool,
    /// One accumulator per node (add order); empty until profiling is first switched on.
    pub(crate) profiles: Vec<StepProfile>,
}

#[inline]
pub(crate) fn fires(tick: u64, period: u32, offset: u32) -> bool {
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
                    message: Cow::Owned(format!(
                        "status {} -> {}",
                        crate::event_text::StatusText(node.status),
                        crate::event_text::StatusText(status)
                    )),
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
    /// them. A [`EventKind::Reconfig`] event is logged. Snapshots taken before the swap
    /// restore only if the new component has the same [`Component::kind`] and accepts the
    /// old one's state (as the flight's controller box does).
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
        let message = format!(
            "{} replaced by {}",
            node.component.implementation(),
            component.implementation()
        );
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
pub(crate) fn fire(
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
