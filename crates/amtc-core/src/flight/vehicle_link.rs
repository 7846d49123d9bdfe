//! VehicleLink: the simulated plant (SPEC §3) as a runtime component.

use super::*;

/// The vehicle box (SPEC §1), here the simulated plant. Input: `u` (5). Outputs: `state`
/// (measured, 13), `true_state` (13), `applied_u` (5), `status` ([`PLANT_STATUS_SIZE`]).
#[derive(Clone)]
pub struct VehicleLink {
    pub(crate) vehicle: SimulatedVehicle,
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
pub(crate) static VL_OUT: [PortSpec; 4] = [
    PortSpec::new("state", NX),
    PortSpec::new("true_state", NX),
    PortSpec::new("applied_u", NU),
    PortSpec::new("status", PLANT_STATUS_SIZE),
];

impl VehicleLink {
    /// Wrap a simulated vehicle (it fires every base tick); `payload` lists weight
    /// changes `(at_s, delta_weight_lb)` applied during the flight.
    pub fn new(vehicle: SimulatedVehicle, mut payload: Vec<(f64, f64)>) -> Self {
        payload.sort_by(|a, b| a.0.total_cmp(&b.0));
        VehicleLink {
            vehicle,
            payload,
            next_payload: 0,
        }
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
