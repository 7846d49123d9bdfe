//! The host's global clock and the adaptation's time-keyed inputs (a distributed flight).
//!
//! A host's graph keeps its own local time, which starts at 0 when the process starts —
//! at the flight's start, or at a restart's join time. [`ComponentHost::join`] sets the
//! global time of local 0, and [`ComponentHost::skip_steps`] moves it on by steps the
//! component did not fire (inputs not ready, a pause it resynchronises from), so
//! `global_time_s = time_offset_s + time_s` always names the flight's time.
//!
//! Adaptation switches (the scenario's, and those commanded on the bus before a restart)
//! are kept in global time and handed to the box at its first firing at or after their
//! time; several due at once (a restart's join) make one switch, their net effect.
//!
//! The adaptation learns from the four inputs of one step — state and applied input of the
//! vehicle, preview of the mid level, mode of the controller — and a mismatched sample
//! would corrupt its RLS, so its inputs are paired by time: every message is offered with
//! its time ([`ComponentHost::offer_timed_input`]), the last [`PAIRING_HISTORY`] per port
//! are kept, and [`ComponentHost::pair_inputs`] sets the inputs of a step only when each
//! port has the message of exactly that step.

use super::ComponentHost;
use crate::adaptation::{AdaptationMechanism, AdaptationSwitch};
use crate::error::{AmtcError, Result};

/// Messages kept per input port for pairing by time.
pub const PAIRING_HISTORY: usize = 32;

/// Two message times closer than this are the same step, s.
const SAME_STEP_S: f64 = 5.0e-7;
/// A mid level that skipped at least this much simulated time (a pause) plans its running
/// task again from the actual state at its next step, s.
const RESYNC_REPLAN_S: f64 = 0.1;

/// The verdict of [`ComponentHost::pair_inputs`] for one step.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Pairing {
    /// Every input has this step's message; the inputs are set.
    Ready,
    /// Some input's newest message is older than the step but within its deadline.
    Late(String),
    /// Some input's newest message is older than its deadline.
    Stale(String),
    /// Some input never had a message.
    Missing(String),
}

impl Pairing {
    /// `ready`, `late`, `stale` or `missing`.
    pub fn label(&self) -> &'static str {
        match self {
            Pairing::Ready => "ready",
            Pairing::Late(_) => "late",
            Pairing::Stale(_) => "stale",
            Pairing::Missing(_) => "missing",
        }
    }

    /// The input that made it not ready.
    pub fn port(&self) -> Option<&str> {
        match self {
            Pairing::Ready => None,
            Pairing::Late(p) | Pairing::Stale(p) | Pairing::Missing(p) => Some(p),
        }
    }
}

/// The time-keyed history of one input port (a ring of preallocated slots).
#[derive(Debug, Clone)]
pub(super) struct TimedPort {
    times: Vec<f64>,
    values: Vec<Vec<f64>>,
    next: usize,
    len: usize,
    newest_t: f64,
    deadline_s: f64,
}

impl TimedPort {
    pub(super) fn new(size: usize) -> Self {
        TimedPort {
            times: vec![f64::NAN; PAIRING_HISTORY],
            values: vec![vec![0.0; size]; PAIRING_HISTORY],
            next: 0,
            len: 0,
            newest_t: f64::NEG_INFINITY,
            deadline_s: f64::INFINITY,
        }
    }

    fn offer(&mut self, t_s: f64, v: &[f64]) {
        // A repeat of a step replaces it (the newest message of a step wins).
        if let Some(i) = self.find(t_s) {
            self.values[i].copy_from_slice(v);
            return;
        }
        self.times[self.next] = t_s;
        self.values[self.next].copy_from_slice(v);
        self.next = (self.next + 1) % PAIRING_HISTORY;
        self.len = (self.len + 1).min(PAIRING_HISTORY);
        if t_s > self.newest_t {
            self.newest_t = t_s;
        }
    }

    fn find(&self, t_s: f64) -> Option<usize> {
        (0..PAIRING_HISTORY).find(|&i| (self.times[i] - t_s).abs() <= SAME_STEP_S)
    }
}

impl ComponentHost {
    /// Global time of the host's local time 0, s.
    pub fn time_offset_s(&self) -> f64 {
        self.time_offset_s
    }

    /// The flight's time of the host's next tick: local time plus the offset, s.
    pub fn global_time_s(&self) -> f64 {
        self.time_offset_s + self.time_s()
    }

    /// The process joins the flight: its next step stands for global time `t_global_s`
    /// (0 at the flight's start, the next step instant after a restart). Switches of the
    /// adaptation due by then apply at its first firing, as one switch.
    ///
    /// # Errors
    /// [`AmtcError::Config`] for a non-finite time.
    pub fn join(&mut self, t_global_s: f64) -> Result<()> {
        if !t_global_s.is_finite() {
            return Err(AmtcError::config(
                "host",
                "join.t_s",
                t_global_s,
                "must be finite",
            ));
        }
        self.time_offset_s = t_global_s - self.time_s();
        Ok(())
    }
    /// `n` steps the component did not fire (its inputs were not ready, or it
    /// resynchronised after a pause): the local clock stays, the global one moves on.
    /// The adaptation then learns no plant sample across the gap; the mid level plans
    /// its running task again from the actual state at its next step.
    pub fn skip_steps(&mut self, n: u32) {
        self.time_offset_s += f64::from(n) * self.step_period_s();
        let name = self.name.clone();
        if let Some(a) = self.graph.component_mut::<AdaptationMechanism>(&name) {
            a.forget_sample();
        }
        // A gap shorter than the shortest stale deadline (0.1 s) never let the controller
        // fall back to its braking hold: the plan's progress still holds.
        if f64::from(n) * self.step_period_s() >= RESYNC_REPLAN_S {
            if let Some(m) = self.graph.component_mut::<crate::flight::MidLevel>(&name) {
                m.resync = true;
            }
        }
    }

    /// Adaptation only: switches at global times (e.g. those commanded on the bus before
    /// a restart), merged with the scenario's; each applies at the box's first firing at
    /// or after its time.
    ///
    /// # Errors
    /// [`AmtcError::Config`] when this host is not the adaptation or a time is not finite.
    pub fn add_global_switches(&mut self, switches: &[AdaptationSwitch]) -> Result<()> {
        if self
            .graph
            .component::<AdaptationMechanism>(&self.name)
            .is_none()
        {
            return Err(AmtcError::config(
                "host",
                "adaptation_commands",
                &self.name,
                "this host does not run the adaptation",
            ));
        }
        for (k, s) in switches.iter().enumerate() {
            if !s.at_s.is_finite() {
                return Err(AmtcError::config(
                    "run",
                    format!("adaptation_commands[{k}].at_s"),
                    s.at_s,
                    "must be finite",
                ));
            }
        }
        let mut all: Vec<AdaptationSwitch> = self.global_switches[self.next_global..].to_vec();
        all.extend_from_slice(switches);
        all.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));
        self.global_switches = all;
        self.next_global = 0;
        Ok(())
    }

    /// Before a firing of the adaptation: the global switches due, as one switch.
    pub(super) fn apply_due_global_switches(&mut self) {
        let now = self.global_time_s();
        let (mut control, mut plant) = (None, None);
        while let Some(s) = self.global_switches.get(self.next_global) {
            if s.at_s > now + 1e-9 {
                break;
            }
            control = s.control.or(control);
            plant = s.plant.or(plant);
            self.next_global += 1;
        }
        if control.is_none() && plant.is_none() {
            return;
        }
        let at_s = self.time_s();
        let name = self.name.clone();
        if let Some(a) = self.graph.component_mut::<AdaptationMechanism>(&name) {
            a.schedule_switch(AdaptationSwitch {
                at_s,
                control,
                plant,
            });
        }
    }

    /// The deadline of input `port`: a message older than this (simulated s) is stale.
    ///
    /// # Errors
    /// [`AmtcError::Config`] for an unknown port or a deadline that is not positive.
    pub fn set_input_deadline(&mut self, port: &str, deadline_s: f64) -> Result<()> {
        let k = self.input_index(port)?;
        if !(deadline_s > 0.0) {
            return Err(AmtcError::config(
                "host",
                format!("{port}.deadline_s"),
                deadline_s,
                "must be positive",
            ));
        }
        self.timed[k].deadline_s = deadline_s;
        Ok(())
    }

    /// Keep a message for input `port` with the time it belongs to (pairing by time;
    /// [`ComponentHost::pair_inputs`]). Nothing is set yet.
    ///
    /// # Errors
    /// [`AmtcError::Config`] for an unknown port, a wrong length or a non-finite time.
    pub fn offer_timed_input(&mut self, port: &str, t_s: f64, values: &[f64]) -> Result<()> {
        let k = self.input_index(port)?;
        let size = self.inputs[k].0.size;
        if values.len() != size || !t_s.is_finite() {
            return Err(AmtcError::config(
                "host",
                format!("{}.{port}", self.name),
                values.len(),
                format!("expected {size} values at a finite time"),
            ));
        }
        self.timed[k].offer(t_s, values);
        Ok(())
    }

    /// Pair the inputs of the step at global time `t_s`: [`Pairing::Ready`] (and the
    /// inputs set, each range-checked as by [`ComponentHost::offer_input`]) when every
    /// port has a message of that step; otherwise the first port missing, or the worst
    /// of late and stale (a message older than the port's deadline), and nothing set.
    /// At the flight's first step (`first_start`, `t_s` = 0) `state` and `applied_u`
    /// hold their start values (x(0) and u(0) are never published).
    pub fn pair_inputs(&mut self, t_s: f64, first_start: bool) -> Pairing {
        let mut worst = Pairing::Ready;
        for (k, (p, _)) in self.inputs.iter().enumerate() {
            let tp = &self.timed[k];
            if tp.len == 0 {
                if first_start && t_s < 1e-9 && matches!(&*p.name, "state" | "applied_u") {
                    continue;
                }
                return Pairing::Missing(p.name.clone());
            }
            if tp.find(t_s).is_none() {
                let age = t_s - tp.newest_t;
                if !(age <= tp.deadline_s) {
                    worst = Pairing::Stale(p.name.clone());
                } else if worst == Pairing::Ready {
                    worst = Pairing::Late(p.name.clone());
                }
            }
        }
        if worst != Pairing::Ready {
            return worst;
        }
        for k in 0..self.inputs.len() {
            if let Some(i) = self.timed[k].find(t_s) {
                let port = self.inputs[k].0.name.clone();
                let v = std::mem::take(&mut self.timed[k].values[i]);
                // Range-checked like any bus value; an implausible one is dropped and counted.
                let _ = self.offer_input(&port, &v);
                self.timed[k].values[i] = v;
            }
        }
        Pairing::Ready
    }

    fn input_index(&self, port: &str) -> Result<usize> {
        self.inputs
            .iter()
            .position(|(p, _)| p.name == port)
            .ok_or_else(|| {
                AmtcError::config(
                    "host",
                    format!("{}.inputs", self.name),
                    port,
                    "no such input port",
                )
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::flight::SimConfig;

    fn adaptation_host() -> ComponentHost {
        let text = include_str!("../../../tests/data/hover-short-amtc.simconfig.json");
        let cfg: SimConfig = serde_json::from_str(text).expect("fixture parses");
        ComponentHost::new(&cfg, "adaptation").expect("host")
    }

    #[test]
    fn inputs_pair_only_with_every_message_of_the_step() {
        let mut h = adaptation_host();
        let ports: Vec<(String, usize)> = h
            .input_ports()
            .into_iter()
            .map(|p| (p.name, p.size))
            .collect();
        for (p, _) in &ports {
            h.set_input_deadline(p, 0.1).unwrap();
        }
        assert_eq!(h.pair_inputs(0.04, false).label(), "missing");
        let x0 = h.input("state").unwrap().to_vec();
        let u0 = h.input("applied_u").unwrap().to_vec();
        let pv = h.input("preview").unwrap().to_vec();
        let value = |p: &str, sz: usize| match p {
            "state" => x0.clone(),
            "applied_u" => u0.clone(),
            "preview" => pv.clone(),
            _ => vec![0.0; sz],
        };
        for (p, sz) in &ports {
            for k in 0..3 {
                h.offer_timed_input(p, 0.02 * f64::from(k), &value(p, *sz))
                    .unwrap();
            }
        }
        assert_eq!(h.pair_inputs(0.04, false), Pairing::Ready);
        // One port one step behind: late; far behind its deadline: stale.
        let (p0, sz0) = ports[0].clone();
        for (p, sz) in &ports[1..] {
            h.offer_timed_input(p, 0.06, &value(p, *sz)).unwrap();
        }
        assert_eq!(h.pair_inputs(0.06, false), Pairing::Late(p0.clone()));
        assert_eq!(h.pair_inputs(0.5, false).label(), "stale");
        h.offer_timed_input(&p0, 0.06, &value(&p0, sz0)).unwrap();
        assert_eq!(h.pair_inputs(0.06, false), Pairing::Ready);
        assert!(h
            .offer_timed_input(&p0, f64::NAN, &value(&p0, sz0))
            .is_err());
    }

    #[test]
    fn global_switches_apply_once_at_their_time_and_skips_keep_the_global_clock() {
        let mut h = adaptation_host();
        h.join(10.0).unwrap();
        assert!((h.global_time_s() - 10.0).abs() < 1e-12);
        h.add_global_switches(&[
            AdaptationSwitch {
                at_s: 4.0,
                control: Some(false),
                plant: None,
            },
            AdaptationSwitch {
                at_s: 6.0,
                control: None,
                plant: Some(false),
            },
            AdaptationSwitch {
                at_s: 10.5,
                control: Some(true),
                plant: None,
            },
        ])
        .unwrap();
        let p = h.step_period_s();
        h.skip_steps(3);
        assert!((h.global_time_s() - (10.0 + 3.0 * p)).abs() < 1e-12);
        assert!(h.time_s().abs() < 1e-12, "the local clock stays");
        h.step();
        assert_eq!(
            h.adaptation_state().map(|s| (s.1, s.2)),
            Some((false, false))
        );
        while h.global_time_s() < 10.5 - 1e-9 {
            h.step();
        }
        h.step();
        assert_eq!(
            h.adaptation_state().map(|s| (s.1, s.2)),
            Some((true, false))
        );
    }
}
