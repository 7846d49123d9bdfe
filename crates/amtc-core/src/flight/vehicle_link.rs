//! VehicleLink: the simulated plant (SPEC §3) as a runtime component.

use super::*;

/// The vehicle box (SPEC §1), here the simulated plant. Input: `u` (5). Outputs: `state`
/// (measured, 13), `true_state` (13), `applied_u` (5), `status` ([`PLANT_STATUS_SIZE`]),
/// `link` ([`LinkMsg`]: the link failsafe's phase; passing in process, set by the
/// component host in a distributed flight, where the failsafe runs).
#[derive(Clone)]
pub struct VehicleLink {
    pub(crate) vehicle: SimulatedVehicle,
    /// The `link` port's value ([`VehicleLink::set_link_status`]).
    pub(crate) link: [f64; LinkMsg::SIZE],
    /// Payload changes still to come: (time, weight change lb), sorted by time.
    pub(crate) payload: Vec<(f64, f64)>,
    pub(crate) next_payload: usize,
}

/// The snapshot of a [`VehicleLink`]: the plant's mutable state, the gross weight (payload
/// changes alter it) and how many payload changes are done; no vehicle parameters.
pub struct VehicleLinkState {
    pub(crate) plant: PlantState,
    pub(crate) weight_lb: f64,
    pub(crate) next_payload: usize,
}

pub(crate) static VL_IN: [PortSpec; 1] = [PortSpec::new("u", NU)];
pub(crate) static VL_OUT: [PortSpec; 5] = [
    PortSpec::new("state", NX),
    PortSpec::new("true_state", NX),
    PortSpec::new("applied_u", NU),
    PortSpec::new("status", PLANT_STATUS_SIZE),
    PortSpec::new("link", LinkMsg::SIZE),
];

impl VehicleLink {
    /// Wrap a simulated vehicle (it fires every base tick); `payload` lists weight
    /// changes `(at_s, delta_weight_lb)` applied during the flight.
    pub fn new(vehicle: SimulatedVehicle, mut payload: Vec<(f64, f64)>) -> Self {
        payload.sort_by(|a, b| a.0.total_cmp(&b.0));
        VehicleLink {
            vehicle,
            link: [0.0; LinkMsg::SIZE],
            payload,
            next_payload: 0,
        }
    }

    /// The link failsafe's phase, take-overs and hold set point for the `link` port
    /// (published from the next step on).
    pub fn set_link_status(&mut self, phase: FailsafePhase, engagements: u32, hold_x_d: &State) {
        LinkMsg::encode(phase, engagements, hold_x_d, &mut self.link);
    }

    /// Apply the payload changes whose time has come (a rare event: it may allocate).
    pub(crate) fn apply_payload(&mut self, ctx: &mut StepContext<'_>) {
        while self.next_payload < self.payload.len()
            && self.payload[self.next_payload].0 <= ctx.time_s + 1e-9
        {
            let dw = self.payload[self.next_payload].1;
            self.next_payload += 1;
            let p = self.vehicle.helicopter().params();
            let w = p.weight_lb() + dw;
            match p.with_weight_lb(w) {
                Ok(np) => {
                    self.vehicle.set_helicopter(Helicopter::new(np));
                    ctx.emit(
                        EventKind::Reconfig,
                        format!("payload {dw:+} lb: gross weight now {w} lb"),
                    );
                }
                Err(e) => ctx.emit(EventKind::Warning, format!("payload change refused: {e}")),
            }
        }
    }

    /// The simulated vehicle inside.
    pub fn vehicle(&self) -> &SimulatedVehicle {
        &self.vehicle
    }

    pub(crate) fn publish(&mut self, outputs: &mut Outputs<'_>) {
        let xm = self.vehicle.measured_state();
        let _ = outputs.set_vector(0, &xm);
        let _ = outputs.set_vector(1, self.vehicle.state());
        let _ = outputs.set_vector(2, self.vehicle.applied_input());
        let _ = outputs.set(4, &self.link);
    }
}

impl Component for VehicleLink {
    fn kind(&self) -> &'static str {
        "vehicle_link"
    }
    fn inputs(&self) -> &[PortSpec] {
        &VL_IN
    }
    fn outputs(&self) -> &[PortSpec] {
        &VL_OUT
    }
    fn period_ticks(&self) -> u32 {
        1
    }

    fn init(&mut self, _ctx: &InitContext<'_>, outputs: &mut Outputs<'_>) -> Result<()> {
        self.publish(outputs);
        Ok(())
    }

    fn step(
        &mut self,
        ctx: &mut StepContext<'_>,
        inputs: &Inputs<'_>,
        outputs: &mut Outputs<'_>,
    ) -> ComponentStatus {
        let u = inputs
            .vector::<NU>(0)
            .unwrap_or_else(|| *self.vehicle.applied_input());
        if self.next_payload < self.payload.len() {
            self.apply_payload(ctx);
        }
        let st = self.vehicle.step(&u, ctx.period_s);
        self.publish(outputs);
        let out = outputs.get_mut(3);
        if out.len() == PLANT_STATUS_SIZE {
            for i in 0..NU {
                out[i] = if st.position_limited[i] { 1.0 } else { 0.0 };
                out[NU + i] = if st.rate_limited[i] { 1.0 } else { 0.0 };
            }
            out[2 * NU] = if st.non_finite { 1.0 } else { 0.0 };
        }
        if st.non_finite {
            ComponentStatus::Fault(1)
        } else {
            ComponentStatus::Ok
        }
    }

    /// The plant's mutable state, its gross weight and the payload changes done
    /// ([`VehicleLinkState`]); not the vehicle's parameters.
    fn snapshot(&self) -> Box<dyn Any + Send> {
        Box::new(VehicleLinkState {
            plant: self.vehicle.plant_state(),
            weight_lb: self.vehicle.helicopter().params().weight_lb(),
            next_payload: self.next_payload,
        })
    }

    /// Puts the state back; a gross weight that differs (a payload change since) rebuilds
    /// the helicopter at the snapshot's weight. On error the vehicle is unchanged.
    fn restore(&mut self, s: &dyn Any) -> Result<()> {
        let Some(s) = s.downcast_ref::<VehicleLinkState>() else {
            return Err(AmtcError::config(
                "snapshot",
                "vehicle",
                "?",
                "snapshot was taken from a component of another type",
            ));
        };
        if s.next_payload > self.payload.len() {
            return Err(AmtcError::config(
                "snapshot",
                "vehicle.payload",
                s.next_payload,
                "snapshot of a flight with more payload changes",
            ));
        }
        let params = self.vehicle.helicopter().params();
        if params.weight_lb().to_bits() != s.weight_lb.to_bits() {
            let heli = Helicopter::new(params.with_weight_lb(s.weight_lb)?);
            self.vehicle.set_helicopter(heli);
        }
        self.vehicle.set_plant_state(&s.plant);
        self.next_payload = s.next_payload;
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------
// The vehicle link's own failsafe (issue 12, docs/safety.md)
// ---------------------------------------------------------------------------------------

/// Where the vehicle link's failsafe is ([`LinkFailsafe`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FailsafePhase {
    /// Commands arrive: they pass through unchanged, bit for bit.
    Passing,
    /// Commands are lost: the link flies its own hold (blending in from the held command).
    Holding,
    /// Fresh commands again: the link blends from its hold to them.
    HandingBack,
}

/// The vehicle link's failsafe: when the newest command is older than the vehicle file's
/// `link_failsafe.command_deadline_s`, the link stops holding that command and flies its
/// own hold — the flight's controller design (rebuilt, no adapted state) tracking a
/// braking path from the actual position and velocity to a hover at the stopping point,
/// at the vehicle file's `brake_accel_ft_s2` (the trajectory generator's jerk-limited
/// profile, trim-schedule attitude). Taking over and handing back are linear blends over
/// `blend_s`, so no actuator steps; each change of phase is an event with its reason.
///
/// [`LinkFailsafe::step`] runs once per control period; it allocates only when it takes
/// over (a rare event: the hold controller is rebuilt from the catalogue).
pub struct LinkFailsafe {
    params: crate::plant::vehicle::LinkFailsafeParams,
    catalog: Arc<ControllerCatalog>,
    controller_name: String,
    controller: Box<dyn Controller>,
    generator: TrajectoryGenerator,
    control_dt_s: f64,
    phase: FailsafePhase,
    /// Take-over blend (0: the held command, 1: the hold law).
    beta: f64,
    /// Hand-back blend (0: the failsafe's output, 1: the fresh command).
    gamma: f64,
    /// The command held when the failsafe took over (or its output when it re-took).
    blend_from: Input,
    u_out: Input,
    x_d: State,
    hold_point: Vec3,
    since_s: f64,
    engagements: u32,
}

/// The hold's task id (never one of the planner's: they count up from 0).
const FAILSAFE_TASK_ID: u32 = u32::MAX;
/// Below this horizontal speed the hold is a hover where the vehicle is, ft/s.
const FAILSAFE_HOVER_SPEED_FT_S: f64 = 1.0;
/// Duration of the hold's hover task: the hold lasts until commands return, s.
const FAILSAFE_HOVER_S: f64 = 1.0e6;

impl LinkFailsafe {
    /// A failsafe flying `controller_name` of `catalog` at the control period
    /// `control_dt_s`, its braking path from `generator`.
    ///
    /// # Errors
    /// [`AmtcError::Config`] for an unknown controller or a bad control period.
    pub fn new(
        params: crate::plant::vehicle::LinkFailsafeParams,
        catalog: Arc<ControllerCatalog>,
        controller_name: &str,
        generator: TrajectoryGenerator,
        control_dt_s: f64,
    ) -> Result<LinkFailsafe> {
        if !(control_dt_s > 0.0 && control_dt_s.is_finite()) {
            return Err(AmtcError::config(
                "failsafe",
                "dt_s",
                control_dt_s,
                "must be positive",
            ));
        }
        let (_, controller) = catalog.build(controller_name)?;
        Ok(LinkFailsafe {
            params,
            catalog,
            controller_name: controller_name.to_string(),
            controller,
            generator,
            control_dt_s,
            phase: FailsafePhase::Passing,
            beta: 0.0,
            gamma: 0.0,
            blend_from: Input::zeros(),
            u_out: Input::zeros(),
            x_d: State::zeros(),
            hold_point: Vec3::zeros(),
            since_s: 0.0,
            engagements: 0,
        })
    }

    /// The phase now.
    pub fn phase(&self) -> FailsafePhase {
        self.phase
    }

    /// The parameters (from the vehicle file).
    pub fn params(&self) -> &crate::plant::vehicle::LinkFailsafeParams {
        &self.params
    }

    /// Where the hold brings the vehicle to a hover (meaningful once it has taken over).
    pub fn hold_point(&self) -> Vec3 {
        self.hold_point
    }

    /// The hold's set point of the last step (meaningful while holding or handing back).
    pub fn hold_setpoint(&self) -> &State {
        &self.x_d
    }

    /// How many times the failsafe has taken over.
    pub fn engagements(&self) -> u32 {
        self.engagements
    }

    fn blend_step(&self) -> f64 {
        if self.params.blend_s > 0.0 {
            self.control_dt_s / self.params.blend_s
        } else {
            1.0
        }
    }

    /// Plan the hold's braking path from state `x` at `t_s` (the trajectory generator's
    /// jerk-limited goto to a hover at the stopping point, or a hover where the vehicle
    /// is below 1 ft/s) without taking over the command: the controller's own fallback
    /// when its set point goes stale flies it too ([`LinkFailsafe::braking_setpoint`]).
    /// Returns the hold point and the horizontal speed braked from.
    pub fn plan_braking(&mut self, t_s: f64, x: &State) -> (Vec3, f64) {
        let p = Vec3::new(x[ix::X], x[ix::Y], x[ix::Z]);
        let v_h = Vec3::new(x[ix::VX], x[ix::VY], 0.0);
        let speed = v_h.norm();
        let a = self.params.brake_accel_ft_s2;
        let mut task = Task {
            id: FAILSAFE_TASK_ID,
            command_index: u32::MAX,
            kind: TaskKind::Hover,
            duration_s: FAILSAFE_HOVER_S,
            target_pos_ned_ft: p,
            target_dir_ned: Vec3::new(1.0, 0.0, 0.0),
            target_heading_rad: None,
            heading_mode: HeadingMode::Absolute,
            target_speed_ft_s: 0.0,
            cruise_speed_ft_s: 0.0,
            max_speed_ft_s: speed.max(FAILSAFE_HOVER_SPEED_FT_S),
            max_accel_ft_s2: a,
            max_climb_ft_s: None,
        };
        if speed > FAILSAFE_HOVER_SPEED_FT_S {
            // Stopping distance at the braking deceleration, plus the distance the jerk
            // limit's ramp-in adds (≈ v · window) and a margin: the path must not need
            // more than the allowed deceleration.
            let window = self.generator.config().jerk_window_s;
            let d = speed * speed / (2.0 * a) * 1.2 + speed * window;
            let dir = v_h / speed;
            task.kind = TaskKind::Goto;
            task.target_pos_ned_ft = p + dir * d;
            task.target_dir_ned = dir;
            task.cruise_speed_ft_s = speed;
            task.duration_s = d / speed;
        }
        let planned = self.generator.start_task(&task, x, t_s);
        if planned.is_err() {
            // Never without a hold: a hover where the vehicle is.
            let _ = self.generator.reset(x, t_s);
            task.target_pos_ned_ft = p;
        }
        self.hold_point = task.target_pos_ned_ft;
        (self.hold_point, speed)
    }

    /// The braking path's set point at `t_s` for the measured state `x` (after
    /// [`LinkFailsafe::plan_braking`]).
    pub fn braking_setpoint(&mut self, t_s: f64, x: &State) -> State {
        let mut x_d = State::zeros();
        let _ = self.generator.step(t_s, x, &mut x_d);
        self.x_d = x_d;
        x_d
    }

    /// Take over at `t_s` from state `x`, blending in from `from`.
    fn take_over(&mut self, t_s: f64, x: &State, from: &Input) -> String {
        if let Ok((_, c)) = self.catalog.build(&self.controller_name) {
            self.controller = c;
        }
        let (_, speed) = self.plan_braking(t_s, x);
        let a = self.params.brake_accel_ft_s2;
        self.blend_from = *from;
        self.beta = 0.0;
        self.phase = FailsafePhase::Holding;
        self.since_s = t_s;
        self.engagements += 1;
        format!(
            "hover hold to ({:.1}, {:.1}, {:.1}) ft from {:.1} ft/s, braking at {} ft/s²",
            self.hold_point.x, self.hold_point.y, self.hold_point.z, speed, a
        )
    }

    /// One control period at `t_s`: the input the plant is to apply, given the measured
    /// state `x`, the newest command `u_cmd` and its age. The command is lost when
    /// `command_age_s` exceeds `max(command_deadline_s, floor_s)` (the floor is the
    /// transport's own tolerance: a distributed run passes its stale deadline). Returns an
    /// event (kind, message) when the phase changes.
    pub fn step(
        &mut self,
        t_s: f64,
        x: &State,
        u_cmd: &Input,
        command_age_s: f64,
        floor_s: f64,
    ) -> (Input, Option<(EventKind, String)>) {
        let deadline = self.params.command_deadline_s.max(floor_s);
        // NaN age counts as lost.
        let lost = !(command_age_s <= deadline);
        let mut event = None;
        match self.phase {
            FailsafePhase::Passing => {
                if !lost {
                    self.u_out = *u_cmd;
                    return (self.u_out, None);
                }
                let what = self.take_over(t_s, x, u_cmd);
                event = Some((
                    EventKind::Fault,
                    format!(
                        "link failsafe: no command for {command_age_s:.2} s (deadline {deadline:.2} s); {what}"
                    ),
                ));
            }
            FailsafePhase::Holding => {
                if !lost {
                    self.phase = FailsafePhase::HandingBack;
                    self.gamma = 0.0;
                    event = Some((
                        EventKind::Reconfig,
                        format!(
                            "link failsafe: commands fresh again after {:.2} s; handing back over {} s",
                            t_s - self.since_s,
                            self.params.blend_s
                        ),
                    ));
                }
            }
            FailsafePhase::HandingBack => {
                if lost {
                    let from = self.u_out;
                    self.phase = FailsafePhase::Holding;
                    self.blend_from = from;
                    self.beta = 0.0;
                    self.since_s = t_s;
                    self.engagements += 1;
                    event = Some((
                        EventKind::Fault,
                        format!(
                            "link failsafe: commands lost again during hand-back (age {command_age_s:.2} s); holding"
                        ),
                    ));
                }
            }
        }
        // The hold law (running in both Holding and HandingBack).
        let mut x_d = State::zeros();
        let _ = self.generator.step(t_s, x, &mut x_d);
        self.x_d = x_d;
        let out = self.controller.compute(x, &x_d);
        let u_hold = if all_finite(&out.u) {
            out.u
        } else {
            self.blend_from
        };
        self.beta = (self.beta + self.blend_step()).min(1.0);
        let u_fs = self.blend_from + (u_hold - self.blend_from) * self.beta;
        if self.phase == FailsafePhase::HandingBack {
            self.gamma = (self.gamma + self.blend_step()).min(1.0);
            self.u_out = u_fs + (u_cmd - u_fs) * self.gamma;
            if self.gamma >= 1.0 {
                self.phase = FailsafePhase::Passing;
                self.u_out = *u_cmd;
                event = Some((
                    EventKind::Reconfig,
                    "link failsafe: handed back to the commands".to_string(),
                ));
            }
        } else {
            self.u_out = u_fs;
        }
        (self.u_out, event)
    }
}
