//! The graph as data ([`GraphConfig`]: components and connections) and the
//! [`GraphBuilder`] that validates it once and lays out every port buffer.

use super::*;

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
    pub(crate) source_name: String,
    pub(crate) components: Vec<(String, Box<dyn Component>)>,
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

pub(crate) fn check_ports(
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

pub(crate) fn layout(specs: &[PortSpec]) -> (Vec<Span>, usize) {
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

pub(crate) fn offset_span(base: Span, rel: Span) -> Span {
    Span {
        start: base.start + rel.start,
        len: rel.len,
    }
}

#[derive(Clone, Copy, PartialEq)]
pub(crate) enum PortDir {
    Input,
    Output,
}

pub(crate) fn resolve(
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
