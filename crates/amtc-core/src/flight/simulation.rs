//! The flight graph of the five boxes and the simulation that flies a scenario and
//! records its log (SPEC §1, §8).

use super::*;

/// Task counts at the end of a flight.
#[derive(Debug, Clone, Copy, Default)]
pub struct FlightCounts {
    /// Tasks sent or still queued.
    pub total: u32,
    /// Succeeded.
    pub succeeded: u32,
    /// Failed.
    pub failed: u32,
    /// Preempted by a re-plan.
    pub preempted: u32,
}

/// A flight in software-in-the-loop: the graph plus its log.
pub struct Simulation {
    pub(crate) graph: Graph,
    pub(crate) control_ticks: u64,
    pub(crate) max_ticks: u64,
    pub(crate) log: Vec<f64>,
    /// Values of the log already handed over by [`Simulation::take_log`] (a multiple of
    /// [`LOG_WIDTH`]): `log` holds the rows after them.
    pub(crate) log_taken: usize,
    pub(crate) events: Vec<(f64, String, String, String)>,
    pub(crate) id_true_state: OutputId,
    pub(crate) id_setpoint: OutputId,
    pub(crate) id_u: OutputId,
    pub(crate) id_mode: OutputId,
    pub(crate) id_task: OutputId,
    pub(crate) id_status: OutputId,
    pub(crate) id_ctrl_u: OutputId,
    pub(crate) id_adapt: Option<OutputId>,
    /// Log row, saturation, geofence and controller swaps (shared with the component host).
    pub(crate) monitor: FlightMonitor,
    pub(crate) fault: Option<String>,
    pub(crate) labels: ModeLabels,
    pub(crate) finished: bool,
    /// The validated flight (to build a swapped-in controller).
    pub(crate) parts: std::sync::Arc<FlightParts>,
}

/// The validated pieces of a flight, from which each component can be built on its own
/// (the in-process graph builds all four; a distributed run builds one per process).
pub struct FlightParts {
    pub(crate) cfg: SimConfig,
    /// Base clock (plant step), s.
    pub base_dt_s: f64,
    /// Control period in base ticks.
    pub control_ticks: u32,
    /// Planner period in base ticks.
    pub planner_ticks: u32,
    /// Start state.
    pub x0: State,
    /// Start actuators.
    pub u0: Input,
    /// Start position (geofence centre).
    pub start_pos: Vec3,
    /// The mission.
    pub mission: Mission,
    /// Mode-code labels (modes, then `a~b` pairs).
    pub labels: Vec<String>,
    /// Period of the adaptation mechanism in base ticks.
    pub adaptation_ticks: u32,
    /// The controller designs, shared by every controller box of the flight.
    pub catalog: Arc<ControllerCatalog>,
}

impl FlightParts {
    /// Validate a flight configuration.
    ///
    /// # Errors
    /// [`AmtcError::Config`] for any invalid part.
    pub fn new(cfg: &SimConfig) -> Result<FlightParts> {
        let base = cfg.substep_s;
        let ratio = cfg.dt_s / base;
        if !(base > 0.0
            && cfg.dt_s > 0.0
            && (ratio - ratio.round()).abs() < 1e-9
            && ratio.round() >= 1.0)
        {
            return Err(AmtcError::config(
                "scenario",
                "dt_s",
                cfg.dt_s,
                format!("must be a positive whole multiple of the plant step {base} s"),
            ));
        }
        if !(cfg.duration_limit_s > 0.0 && cfg.duration_limit_s <= 1e6) {
            return Err(AmtcError::config(
                "scenario",
                "duration_limit_s",
                cfg.duration_limit_s,
                "must be in (0, 1e6]",
            ));
        }
        let control_ticks = ratio.round() as u32;
        let planner_ticks = match cfg.planner_period_s {
            None => control_ticks,
            Some(p) => crate::runtime::period_ticks_from_s(p, base)?,
        };
        let adaptation_ticks = match cfg.adaptation_period_s {
            None => control_ticks,
            Some(p) => crate::runtime::period_ticks_from_s(p, base)?,
        };
        if !(cfg.adaptation.horizon >= 1 && cfg.adaptation.horizon <= 1000) {
            return Err(AmtcError::config(
                "scenario",
                "adaptation.horizon",
                cfg.adaptation.horizon,
                "must be in 1..=1000",
            ));
        }
        let x0 = State::from_column_slice(&cfg.start_state);
        let u0 = Input::from_column_slice(&cfg.start_input);
        if !all_finite(&x0) || !all_finite(&u0) {
            return Err(AmtcError::config(
                "scenario",
                "start",
                "NaN",
                "start state must be finite",
            ));
        }
        let mission = Mission::from_json(&cfg.mission_json, "mission")?;
        let mut labels: Vec<String> = cfg.modes.iter().map(|m| m.name.clone()).collect();
        for i in 0..cfg.modes.len() {
            for j in (i + 1)..cfg.modes.len() {
                labels.push(format!("{}~{}", cfg.modes[i].name, cfg.modes[j].name));
            }
        }
        let parts = FlightParts {
            cfg: cfg.clone(),
            base_dt_s: base,
            control_ticks,
            planner_ticks,
            x0,
            u0,
            start_pos: Vec3::new(x0[ix::X], x0[ix::Y], x0[ix::Z]),
            mission,
            catalog: Arc::new(
                ControllerCatalog::new(cfg.modes.clone(), cfg.transitions.clone(), labels.clone())
                    .with_feedforward(cfg.input_feedforward.as_ref())?,
            ),
            labels,
            adaptation_ticks,
        };
        // Build every component once so that any configuration error shows here.
        for name in parts.components() {
            parts.component(name)?;
        }
        Ok(parts)
    }

    /// The trim state of the slowest mode (the hover), heading 0: what a controller
    /// holds when its set point goes stale ([`stale_setpoint_hover_hold`]).
    pub fn hover_trim(&self) -> State {
        let hover = self
            .cfg
            .modes
            .iter()
            .min_by(|a, b| a.speed_ft_s.abs().total_cmp(&b.speed_ft_s.abs()));
        hover
            .map(|m| State::from_column_slice(&m.x_trim))
            .unwrap_or(self.x0)
    }

    /// The vehicle link's failsafe of this flight ([`LinkFailsafe`]): the vehicle file's
    /// `[link_failsafe]`, the flight's controller design and trajectory settings.
    ///
    /// # Errors
    /// [`AmtcError::Config`] for an invalid vehicle file, trim schedule or controller.
    pub fn link_failsafe(&self) -> Result<LinkFailsafe> {
        let cfg = &self.cfg;
        let params = VehicleParams::from_toml_str(&cfg.vehicle_toml, &cfg.vehicle_source)?;
        let ts = &cfg.trim_schedule;
        let schedule = TrimSchedule::new(
            ts.speeds_ft_s.clone(),
            ts.roll_rad.clone(),
            ts.pitch_rad.clone(),
            ts.rpm.clone(),
        )?;
        let generator = TrajectoryGenerator::new(cfg.trajectory.clone(), schedule)?;
        LinkFailsafe::new(
            params.link_failsafe(),
            Arc::clone(&self.catalog),
            &cfg.controller,
            generator,
            f64::from(self.control_ticks) * self.base_dt_s,
        )
    }

    /// True when the flight has an adaptation mechanism: the `amtc` controller with at
    /// least one transition carrying both an ACM and an APM.
    pub fn has_adaptation(&self) -> bool {
        self.cfg.controller == "amtc"
            && self
                .cfg
                .transitions
                .iter()
                .any(|t| t.acm.is_some() && t.apm.is_some())
    }

    /// The flight's components in firing order: [`COMPONENTS`], with [`ADAPTATION`] after
    /// the controller when [`Self::has_adaptation`].
    pub fn components(&self) -> Vec<&'static str> {
        let mut v = COMPONENTS.to_vec();
        if self.has_adaptation() {
            v.insert(3, ADAPTATION);
        }
        v
    }

    /// The controller implementation `name` (one of [`CONTROLLERS`]) from this flight's
    /// mode and transition designs (for a run-time swap of the controller box).
    ///
    /// # Errors
    /// [`AmtcError::Config`] for an unknown name or an invalid design.
    pub fn controller_impl(&self, name: &str) -> Result<Box<dyn Controller>> {
        self.catalog.build(name).map(|(_, c)| c)
    }

    /// A controller box flying `name` (one of [`CONTROLLERS`]) whose first output is `u0`.
    ///
    /// # Errors
    /// [`AmtcError::Config`] for an unknown name or an invalid design.
    pub fn controller_box(&self, name: &str, u0: Input) -> Result<ControllerBox> {
        ControllerBox::new(Arc::clone(&self.catalog), name, u0, self.control_ticks)
    }

    /// Swap the controller box `box_name` of `graph` to implementation `controller`,
    /// bumplessly: the new box starts from the command the old one last gave (its `u`
    /// output `u_id`). In-process and hosted flights swap through this one function.
    ///
    /// # Errors
    /// [`AmtcError::Config`] for an unknown controller or a box that does not fit; the old
    /// box then keeps flying.
    pub fn swap_controller_box(
        &self,
        graph: &mut Graph,
        box_name: &str,
        u_id: OutputId,
        controller: &str,
    ) -> Result<()> {
        let mut u_last = Input::zeros();
        u_last.copy_from_slice(graph.output_by_id(u_id));
        let b = self.controller_box(controller, u_last)?;
        graph.replace_component(box_name, Box::new(b))?;
        graph.set_output(u_id, u_last.as_slice())
    }

    /// Build one component of the flight graph by name (see [`COMPONENTS`]).
    ///
    /// # Errors
    /// [`AmtcError::Config`] for an unknown name or an invalid part of the configuration.
    pub fn component(&self, name: &str) -> Result<Box<dyn Component>> {
        let cfg = &self.cfg;
        match name {
            "high_level" => {
                let mut planner = MissionPlanner::new(
                    self.mission.geofence,
                    self.start_pos,
                    self.x0[ix::PSI],
                    cfg.failure_policy,
                );
                planner.set_fence_margin(cfg.safety.fence_margin_ft);
                planner.load(&self.mission)?;
                let mut replans = Vec::with_capacity(cfg.replans.len());
                for (i, r) in cfg.replans.iter().enumerate() {
                    let m = Mission::from_json(&r.mission_json, &format!("events[{i}].replan"))?;
                    replans.push(ScheduledReplan {
                        at_s: r.at_s,
                        how: r.how,
                        sections: m.sections,
                    });
                }
                let limits = self.mission.sections.first().map(|s| s.limits).unwrap_or(
                    crate::mission::Limits {
                        max_speed_ft_s: 10.0,
                        max_accel_ft_s2: 3.0,
                        max_climb_ft_s: None,
                    },
                );
                cfg.safety.validate()?;
                Ok(Box::new(
                    HighLevel::new(planner, replans, self.planner_ticks).with_safety(
                        cfg.safety,
                        self.start_pos,
                        limits,
                    ),
                ))
            }
            "mid_level" => {
                let ts = &cfg.trim_schedule;
                let schedule = TrimSchedule::new(
                    ts.speeds_ft_s.clone(),
                    ts.roll_rad.clone(),
                    ts.pitch_rad.clone(),
                    ts.rpm.clone(),
                )?;
                let generator = TrajectoryGenerator::new(cfg.trajectory.clone(), schedule)?;
                // Idle past two planner periods (at least 0.5 s) with a moving set point:
                // the planner is not answering; brake (at least at the link failsafe's
                // deceleration) rather than fly on.
                let planner_s = f64::from(self.planner_ticks) * self.base_dt_s;
                Ok(Box::new(
                    MidLevel::new(
                        generator,
                        self.x0,
                        self.control_ticks,
                        cfg.adaptation.horizon,
                        self.has_adaptation(),
                    )
                    .with_idle_brake_after(
                        DEFAULT_IDLE_BRAKE_AFTER_S.max(2.0 * planner_s),
                        VehicleParams::from_toml_str(&cfg.vehicle_toml, &cfg.vehicle_source)?
                            .link_failsafe()
                            .brake_accel_ft_s2,
                    ),
                ))
            }
            "controller" => Ok(Box::new(self.controller_box(&cfg.controller, self.u0)?)),
            ADAPTATION => {
                let params = VehicleParams::from_toml_str(&cfg.vehicle_toml, &cfg.vehicle_source)?;
                let lim = *Helicopter::new(params).limits();
                let u_range = lim.max - lim.min;
                Ok(Box::new(
                    AdaptationMechanism::new(
                        &cfg.modes,
                        &cfg.transitions,
                        &cfg.adaptation,
                        u_range,
                        self.adaptation_ticks,
                    )?
                    .with_feedforward(
                        self.catalog.feedforward(),
                        self.adaptation_ticks as f64 * self.base_dt_s,
                    ),
                ))
            }
            "vehicle" => {
                let params = VehicleParams::from_toml_str(&cfg.vehicle_toml, &cfg.vehicle_source)?;
                let heli = Helicopter::new(params);
                let turbulence = if cfg.wind.turbulence_intensity_ft_s > 0.0 {
                    Some(Dryden::new(
                        cfg.wind.turbulence_intensity_ft_s,
                        cfg.wind.turbulence_seed,
                    )?)
                } else if cfg.wind.turbulence_intensity_ft_s == 0.0 {
                    None
                } else {
                    return Err(AmtcError::config(
                        "scenario",
                        "wind.turbulence.intensity_ft_s",
                        cfg.wind.turbulence_intensity_ft_s,
                        "must be ≥ 0",
                    ));
                };
                let w = cfg.wind.steady_ned_ft_s;
                let wind = WindModel {
                    steady_ned_ft_s: Vec3::new(w[0], w[1], w[2]),
                    turbulence,
                };
                let vehicle = SimulatedVehicle::new(
                    heli,
                    self.x0,
                    self.u0,
                    wind,
                    PlantConfig {
                        substep_s: self.base_dt_s,
                        sensor_noise: None,
                    },
                );
                let mut payload = Vec::with_capacity(cfg.payload_events.len());
                for (i, p) in cfg.payload_events.iter().enumerate() {
                    if !(p.at_s >= 0.0 && p.delta_weight_lb.is_finite()) {
                        return Err(AmtcError::config(
                            "scenario",
                            format!("payload_events[{i}]"),
                            format!("{} lb at {} s", p.delta_weight_lb, p.at_s),
                            "time must be ≥ 0 and the weight change finite",
                        ));
                    }
                    payload.push((p.at_s, p.delta_weight_lb));
                }
                Ok(Box::new(VehicleLink::new(vehicle, payload)))
            }
            other => Err(AmtcError::config(
                "flight",
                "component",
                other,
                format!("unknown component; one of {}", COMPONENTS.join(", ")),
            )),
        }
    }
}

impl Simulation {
    /// Build a flight from its configuration.
    ///
    /// # Errors
    /// [`AmtcError::Config`] for any invalid part (vehicle file, mission, design, rates).
    pub fn new(cfg: &SimConfig) -> Result<Simulation> {
        let parts = std::sync::Arc::new(FlightParts::new(cfg)?);
        let base = parts.base_dt_s;
        let control_ticks = parts.control_ticks;
        let graph = flight_registry(&parts)?.build_graph(&parts.graph_config(), &cfg.name)?;
        let labels = parts.labels.clone();
        let monitor = FlightMonitor::new(&parts)?;
        let max_ticks = (cfg.duration_limit_s / base).ceil() as u64;
        // Room for the whole flight, so logging never allocates. Only the pages written
        // become resident: a caller taking the rows as they come (`take_log`) reuses the
        // start of the buffer, and its flight holds one stretch whatever the duration.
        let rows = (max_ticks / control_ticks as u64 + 2) as usize;
        let id = |g: &Graph, p: &str| g.output_id(p);
        Ok(Simulation {
            id_true_state: id(&graph, "vehicle.true_state")?,
            id_setpoint: id(&graph, "mid_level.setpoint")?,
            id_u: id(&graph, "vehicle.applied_u")?,
            id_mode: id(&graph, "controller.mode")?,
            id_task: id(&graph, "mid_level.task_id")?,
            id_status: id(&graph, "vehicle.status")?,
            id_ctrl_u: id(&graph, "controller.u")?,
            id_adapt: if parts.has_adaptation() {
                Some(id(&graph, "adaptation.status")?)
            } else {
                None
            },
            graph,
            control_ticks: control_ticks as u64,
            max_ticks,
            log: Vec::with_capacity(rows * LOG_WIDTH),
            log_taken: 0,
            events: Vec::new(),
            monitor,
            fault: None,
            labels: ModeLabels { labels },
            finished: false,
            parts,
        })
    }

    /// Carry out a controller swap the monitor found due (at a task boundary). The new
    /// controller box starts from the last command, so the swap is bumpless; a failure
    /// leaves the old box flying.
    pub(crate) fn swap_controller(&mut self, name: &str) {
        let result =
            self.parts
                .swap_controller_box(&mut self.graph, "controller", self.id_ctrl_u, name);
        let msg = match result {
            Ok(()) => format!("controller swapped to {name} at the task boundary"),
            Err(e) => format!("controller swap to {name} refused, the old one keeps flying: {e}"),
        };
        self.graph
            .push_event("simulation", EventKind::Reconfig, msg);
    }

    /// Run until `t_s` (simulated) or the end of the flight. Returns true when the flight
    /// has ended (mission done, duration limit, or a fault).
    pub fn advance_to(&mut self, t_s: f64) -> bool {
        let base = self.graph.base_dt_s();
        while !self.finished && (self.graph.tick() as f64) * base < t_s - 1e-12 {
            self.tick_once();
        }
        self.finished
    }

    /// Run to the end of the flight.
    pub fn run(&mut self) {
        while !self.finished {
            self.tick_once();
        }
    }

    pub(crate) fn tick_once(&mut self) {
        let tick = self.graph.tick();
        let control = tick.is_multiple_of(self.control_ticks);
        let mut x_now = State::zeros();
        if control {
            x_now.copy_from_slice(self.graph.output_by_id(self.id_true_state));
        }
        let report = self.graph.step_tick();
        self.monitor
            .on_plant_step(self.graph.output_by_id(self.id_status));
        let crash = self
            .monitor
            .check_crash(self.graph.output_by_id(self.id_true_state));
        if control {
            let apm_error = match self.id_adapt {
                Some(id) => self.graph.output_by_id(id)[0],
                None => f64::NAN,
            };
            let g = &self.graph;
            let signals = StepSignals {
                t_s: tick as f64 * g.base_dt_s(),
                x: x_now.as_slice(),
                x_d: g.output_by_id(self.id_setpoint),
                applied_u: g.output_by_id(self.id_u),
                mode: g.output_by_id(self.id_mode),
                task_id: g.output_by_id(self.id_task)[0],
                apm_error,
                commanded_u: g.output_by_id(self.id_ctrl_u),
            };
            let mut row = [0.0; LOG_WIDTH];
            self.monitor.log_row(&signals, &mut row);
            let act = self.monitor.after_step(&signals);
            self.log.extend_from_slice(&row);
            for name in &act.swaps_requested {
                self.graph.push_event(
                    "simulation",
                    EventKind::Reconfig,
                    format!("controller swap to {name} requested; at the next task boundary"),
                );
            }
            if let Some(name) = act.swap_controller {
                self.swap_controller(&name);
            }
            if let Some(why) = act.geofence_breach {
                self.graph.push_event("simulation", EventKind::Fault, why);
            }
        }
        match crash {
            Some(CrashOrLanding::Crash(why)) => {
                let why = format!("{why} at t = {:.3} s", self.graph.time_s());
                self.graph
                    .push_event("simulation", EventKind::Fault, why.clone());
                self.fault = Some(why);
                self.finished = true;
            }
            Some(CrashOrLanding::Landed(what)) => {
                let what = format!("{what} at t = {:.3} s; flight ended", self.graph.time_s());
                self.graph
                    .push_event("simulation", EventKind::Reconfig, what.clone());
                let breach = self
                    .graph
                    .component::<HighLevel>("high_level")
                    .and_then(|h| h.breach().map(str::to_string))
                    .unwrap_or_else(|| "no breach".into());
                self.fault = Some(format!("safety: {breach}; {what}"));
                self.finished = true;
            }
            None => {}
        }
        self.collect_events();
        if report.status.is_fault() {
            let who = report
                .component
                .and_then(|c| self.graph.component_name(c))
                .unwrap_or("?")
                .to_string();
            self.fault = Some(format!(
                "{who} reported a {} at t = {:.3} s",
                crate::event_text::StatusText(report.status),
                self.graph.time_s()
            ));
            self.finished = true;
        }
        let done = self
            .graph
            .component::<HighLevel>("high_level")
            .map(|h| h.planner().is_done())
            .unwrap_or(true);
        if done && self.fault.is_none() {
            self.fault = self
                .graph
                .component::<HighLevel>("high_level")
                .and_then(HighLevel::safety_end_reason);
        }
        if done || self.graph.tick() >= self.max_ticks {
            self.finished = true;
        }
    }

    pub(crate) fn collect_events(&mut self) {
        for ev in self.graph.drain_events() {
            self.events.push((
                ev.time_s,
                ev.component.to_string(),
                format!("{:?}", ev.kind),
                ev.message.to_string(),
            ));
        }
    }

    /// The log rows not yet taken by [`Simulation::take_log`] (all of them if it was
    /// never called), [`LOG_WIDTH`] columns per row, row-major.
    pub fn log(&self) -> &[f64] {
        &self.log
    }

    /// Move the rows logged since the last call into `out` (appended), so that a caller
    /// writing them out keeps the flight's memory bounded. The buffer keeps its capacity:
    /// the next rows are logged without allocating.
    pub fn take_log(&mut self, out: &mut Vec<f64>) {
        self.log_taken += self.log.len();
        out.extend_from_slice(&self.log);
        self.log.clear();
    }

    /// Events: `(t_s, component, kind, message)`.
    pub fn events(&self) -> &[(f64, String, String, String)] {
        &self.events
    }

    /// Labels of the mode codes in the log.
    pub fn mode_labels(&self) -> &[String] {
        &self.labels.labels
    }

    /// The adaptation mechanism, when the flight has one.
    pub fn adaptation(&self) -> Option<&AdaptationMechanism> {
        self.graph.component::<AdaptationMechanism>(ADAPTATION)
    }

    /// Task counts so far.
    pub fn counts(&self) -> FlightCounts {
        match self.graph.component::<HighLevel>("high_level") {
            Some(h) => {
                let c = h.planner().counts();
                let queued = h.planner().queue_len() as u32;
                FlightCounts {
                    total: c.started + queued,
                    succeeded: c.succeeded,
                    failed: c.failed,
                    preempted: c.preempted,
                }
            }
            None => FlightCounts::default(),
        }
    }

    /// Whether the mission ran out of tasks (as opposed to hitting the time limit or a fault).
    pub fn mission_done(&self) -> bool {
        self.graph
            .component::<HighLevel>("high_level")
            .map(|h| h.planner().is_done())
            .unwrap_or(false)
    }

    /// The vehicle left the geofence at some point.
    pub fn geofence_violated(&self) -> bool {
        self.monitor.geofence_violated()
    }

    /// A component fault that ended the flight, if any.
    pub fn fault(&self) -> Option<&str> {
        self.fault.as_deref()
    }

    /// Simulated time, s.
    pub fn time_s(&self) -> f64 {
        self.graph.time_s()
    }

    /// The flight graph (for inspection, commands between ticks, profiling).
    pub fn graph(&self) -> &Graph {
        &self.graph
    }

    /// The flight graph, mutable.
    pub fn graph_mut(&mut self) -> &mut Graph {
        &mut self.graph
    }

    /// Snapshot of the whole flight state (graph and log length).
    pub fn snapshot(&self) -> SimSnapshot {
        SimSnapshot {
            graph: self.graph.snapshot(),
            log_len: self.log_taken + self.log.len(),
            events_len: self.events.len(),
            monitor: self.monitor.snapshot(),
        }
    }

    /// Go back to a snapshot taken by [`Simulation::snapshot`] of this flight.
    ///
    /// # Errors
    /// As [`Graph::restore`]; nothing changes then. A snapshot taken before a controller
    /// swap restores: the controller box rebuilds the implementation that flew then. A
    /// snapshot from before rows handed over by [`Simulation::take_log`] cannot be
    /// restored (the rows after it are gone).
    pub fn restore(&mut self, snap: &SimSnapshot) -> Result<()> {
        if snap.log_len > self.log_taken + self.log.len()
            || snap.log_len < self.log_taken
            || snap.events_len > self.events.len()
        {
            return Err(AmtcError::config(
                "simulation",
                "snapshot",
                "newer",
                "the snapshot is not from this flight's past",
            ));
        }
        self.graph.restore(&snap.graph)?;
        self.log.truncate(snap.log_len - self.log_taken);
        self.events.truncate(snap.events_len);
        self.finished = false;
        self.fault = None;
        self.monitor.restore(&snap.monitor);
        Ok(())
    }
}

/// Everything needed to put a [`Simulation`] back where it was: the graph (components,
/// ports, tick), the log and event lengths, and the flight's own bookkeeping.
pub struct SimSnapshot {
    pub(crate) graph: GraphSnapshot,
    pub(crate) log_len: usize,
    pub(crate) events_len: usize,
    pub(crate) monitor: MonitorState,
}
