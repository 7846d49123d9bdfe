//! Tests of the component runtime: firing instants, zero-order hold, order within a tick,
//! determinism, snapshot/restore, build-time validation, and no allocation in the tick.

use super::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::Deserialize;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

// ---------------------------------------------------------------------------------------
// Allocation counter: counts only on the thread that armed it (tests run in parallel).
// ---------------------------------------------------------------------------------------

struct CountingAlloc;

thread_local! {
    static ARMED: Cell<bool> = const { Cell::new(false) };
    static ALLOCS: Cell<u64> = const { Cell::new(0) };
}

fn note_alloc() {
    let _ = ARMED.try_with(|armed| {
        if armed.get() {
            let _ = ALLOCS.try_with(|n| n.set(n.get() + 1));
        }
    });
}

unsafe impl GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note_alloc();
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note_alloc();
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note_alloc();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: CountingAlloc = CountingAlloc;

/// Runs `f` and returns how many allocations it made on this thread.
pub(crate) fn count_allocs<R>(f: impl FnOnce() -> R) -> (R, u64) {
    ALLOCS.with(|n| n.set(0));
    ARMED.with(|a| a.set(true));
    let r = f();
    ARMED.with(|a| a.set(false));
    (r, ALLOCS.with(|n| n.get()))
}

// ---------------------------------------------------------------------------------------
// Toy components
// ---------------------------------------------------------------------------------------

/// Writes `[tick of this firing, number of firings]`; `[-1, 0]` before its first firing.
#[derive(Clone)]
struct Clock {
    period: u32,
    offset: u32,
    count: u64,
    fired: Vec<(u64, f64, f64)>, // (tick, time_s, period_s)
}

static CLOCK_OUT: [PortSpec; 1] = [PortSpec::optional("out", &[-1.0, 0.0])];

impl Clock {
    fn new(period: u32, offset: u32) -> Self {
        Clock {
            period,
            offset,
            count: 0,
            fired: Vec::with_capacity(4096),
        }
    }
}

impl Component for Clock {
    fn inputs(&self) -> &[PortSpec] {
        &[]
    }
    fn outputs(&self) -> &[PortSpec] {
        &CLOCK_OUT
    }
    fn period_ticks(&self) -> u32 {
        self.period
    }
    fn offset_ticks(&self) -> u32 {
        self.offset
    }
    fn step(
        &mut self,
        ctx: &mut StepContext<'_>,
        _inputs: &Inputs<'_>,
        outputs: &mut Outputs<'_>,
    ) -> ComponentStatus {
        self.count += 1;
        self.fired.push((ctx.tick, ctx.time_s, ctx.period_s));
        if outputs.set(0, &[ctx.tick as f64, self.count as f64]) {
            ComponentStatus::Ok
        } else {
            ComponentStatus::Fault(1)
        }
    }
    fn snapshot(&self) -> Box<dyn Any + Send> {
        snapshot_clone(self)
    }
    fn restore(&mut self, snapshot: &dyn Any) -> Result<()> {
        restore_clone(self, snapshot)
    }
}

/// Records `(tick, x[0], x[1])` of its size-2 input at each firing.
#[derive(Clone)]
struct Recorder {
    period: u32,
    offset: u32,
    seen: Vec<(u64, f64, f64)>,
}

static RECORDER_IN: [PortSpec; 1] = [PortSpec::new("x", 2)];

impl Recorder {
    fn new(period: u32, offset: u32) -> Self {
        Recorder {
            period,
            offset,
            seen: Vec::with_capacity(4096),
        }
    }
}

impl Component for Recorder {
    fn inputs(&self) -> &[PortSpec] {
        &RECORDER_IN
    }
    fn outputs(&self) -> &[PortSpec] {
        &[]
    }
    fn period_ticks(&self) -> u32 {
        self.period
    }
    fn offset_ticks(&self) -> u32 {
        self.offset
    }
    fn step(
        &mut self,
        ctx: &mut StepContext<'_>,
        inputs: &Inputs<'_>,
        _outputs: &mut Outputs<'_>,
    ) -> ComponentStatus {
        let Some(x) = inputs.vector::<2>(0) else {
            return ComponentStatus::Fault(1);
        };
        self.seen.push((ctx.tick, x[0], x[1]));
        ComponentStatus::Ok
    }
    fn snapshot(&self) -> Box<dyn Any + Send> {
        snapshot_clone(self)
    }
    fn restore(&mut self, snapshot: &dyn Any) -> Result<()> {
        restore_clone(self, snapshot)
    }
}

/// Exact zero-order-hold step of the double integrator `p̈ = a` (shared by the component
/// and the hand-written reference loop: the tests check scheduling, not this formula).
fn double_integrator_step(pos: f64, vel: f64, accel: f64, dt_s: f64) -> (f64, f64) {
    (
        pos + vel * dt_s + 0.5 * accel * dt_s * dt_s,
        vel + accel * dt_s,
    )
}

fn pd_law(kp: f64, kd: f64, setpoint: f64, pos: f64, vel: f64) -> f64 {
    kp * (setpoint - pos) - kd * vel
}

/// The plant: `state = [pos, vel]`, integrated over its period with the held `accel`.
#[derive(Clone)]
struct DoubleIntegrator {
    pos: f64,
    vel: f64,
}

static DI_IN: [PortSpec; 1] = [PortSpec::new("accel", 1)];
static DI_OUT: [PortSpec; 1] = [PortSpec::new("state", 2)];

impl Component for DoubleIntegrator {
    fn inputs(&self) -> &[PortSpec] {
        &DI_IN
    }
    fn outputs(&self) -> &[PortSpec] {
        &DI_OUT
    }
    fn period_ticks(&self) -> u32 {
        1
    }
    fn init(&mut self, _ctx: &InitContext<'_>, outputs: &mut Outputs<'_>) -> Result<()> {
        if outputs.set(0, &[self.pos, self.vel]) {
            Ok(())
        } else {
            Err(AmtcError::config("test", "state", 0, "port"))
        }
    }
    fn step(
        &mut self,
        ctx: &mut StepContext<'_>,
        inputs: &Inputs<'_>,
        outputs: &mut Outputs<'_>,
    ) -> ComponentStatus {
        let Some(a) = inputs.scalar(0) else {
            return ComponentStatus::Fault(1);
        };
        (self.pos, self.vel) = double_integrator_step(self.pos, self.vel, a, ctx.period_s);
        if outputs.set(0, &[self.pos, self.vel]) {
            ComponentStatus::Ok
        } else {
            ComponentStatus::Fault(2)
        }
    }
    fn snapshot(&self) -> Box<dyn Any + Send> {
        snapshot_clone(self)
    }
    fn restore(&mut self, snapshot: &dyn Any) -> Result<()> {
        restore_clone(self, snapshot)
    }
}

/// Seeded sensor: `meas = truth + N(0, σ²)` per element.
#[derive(Clone)]
struct NoisySensor {
    rng: ChaCha8Rng,
    noise: Normal<f64>,
}

static SENSOR_IN: [PortSpec; 1] = [PortSpec::new("truth", 2)];
static SENSOR_OUT: [PortSpec; 1] = [PortSpec::new("meas", 2)];
const SENSOR_PERIOD: u32 = 5;
const SENSOR_OFFSET: u32 = 2;

impl NoisySensor {
    fn new(seed: u64, sigma: f64) -> Self {
        NoisySensor {
            rng: ChaCha8Rng::seed_from_u64(seed),
            noise: Normal::new(0.0, sigma).expect("sigma"),
        }
    }
}

impl Component for NoisySensor {
    fn inputs(&self) -> &[PortSpec] {
        &SENSOR_IN
    }
    fn outputs(&self) -> &[PortSpec] {
        &SENSOR_OUT
    }
    fn period_ticks(&self) -> u32 {
        SENSOR_PERIOD
    }
    fn offset_ticks(&self) -> u32 {
        SENSOR_OFFSET
    }
    fn step(
        &mut self,
        _ctx: &mut StepContext<'_>,
        inputs: &Inputs<'_>,
        outputs: &mut Outputs<'_>,
    ) -> ComponentStatus {
        let Some(truth) = inputs.vector::<2>(0) else {
            return ComponentStatus::Fault(1);
        };
        let n0 = self.noise.sample(&mut self.rng);
        let n1 = self.noise.sample(&mut self.rng);
        if outputs.set(0, &[truth[0] + n0, truth[1] + n1]) {
            ComponentStatus::Ok
        } else {
            ComponentStatus::Fault(2)
        }
    }
    fn snapshot(&self) -> Box<dyn Any + Send> {
        snapshot_clone(self)
    }
    fn restore(&mut self, snapshot: &dyn Any) -> Result<()> {
        restore_clone(self, snapshot)
    }
}

/// PD position controller at its own (slower) rate; logs once when it first settles.
#[derive(Clone)]
struct PdController {
    kp: f64,
    kd: f64,
    setpoint: f64,
    settled: bool,
}

static PD_IN: [PortSpec; 1] = [PortSpec::new("meas", 2)];
static PD_OUT: [PortSpec; 1] = [PortSpec::new("accel", 1)];
const PD_PERIOD: u32 = 10;

impl Component for PdController {
    fn kind(&self) -> &'static str {
        "PdController"
    }
    fn inputs(&self) -> &[PortSpec] {
        &PD_IN
    }
    fn outputs(&self) -> &[PortSpec] {
        &PD_OUT
    }
    fn period_ticks(&self) -> u32 {
        PD_PERIOD
    }
    fn step(
        &mut self,
        ctx: &mut StepContext<'_>,
        inputs: &Inputs<'_>,
        outputs: &mut Outputs<'_>,
    ) -> ComponentStatus {
        let Some(meas) = inputs.vector::<2>(0) else {
            return ComponentStatus::Fault(1);
        };
        if !self.settled && (self.setpoint - meas[0]).abs() < 0.05 && meas[1].abs() < 0.05 {
            self.settled = true;
            ctx.emit(EventKind::Info, "settled");
        }
        if outputs.set_scalar(0, pd_law(self.kp, self.kd, self.setpoint, meas[0], meas[1])) {
            ComponentStatus::Ok
        } else {
            ComponentStatus::Fault(2)
        }
    }
    fn snapshot(&self) -> Box<dyn Any + Send> {
        snapshot_clone(self)
    }
    fn restore(&mut self, snapshot: &dyn Any) -> Result<()> {
        restore_clone(self, snapshot)
    }
}

const LOOP_DT_S: f64 = 0.002;
const KP: f64 = 4.0;
const KD: f64 = 3.0;
const SETPOINT: f64 = 1.0;
const SIGMA: f64 = 0.01;

/// Sensor, controller, plant — in that order, so the sensor reads the plant through a
/// feedback edge and the plant integrates with this tick's command.
fn closed_loop(seed: u64) -> Graph {
    let mut b = GraphBuilder::new();
    b.add("sensor", NoisySensor::new(seed, SIGMA))
        .add(
            "pd",
            PdController {
                kp: KP,
                kd: KD,
                setpoint: SETPOINT,
                settled: false,
            },
        )
        .add("plant", DoubleIntegrator { pos: 0.0, vel: 0.0 });
    let cfg = GraphConfig::new(
        LOOP_DT_S,
        vec![
            Connection::new("plant.state", "sensor.truth"),
            Connection::new("sensor.meas", "pd.meas"),
            Connection::new("pd.accel", "plant.accel"),
        ],
    );
    b.build(&cfg).expect("closed loop builds")
}

/// `[pos, vel, accel]` after each tick, read through output handles like a logger would.
fn run_trace(g: &mut Graph, until_tick: u64) -> Vec<[f64; 3]> {
    let state = g.output_id("plant.state").expect("plant.state");
    let accel = g.output_id("pd.accel").expect("pd.accel");
    let mut trace = Vec::new();
    while g.tick() < until_tick {
        let r = g.step_tick();
        assert_eq!(r.status, ComponentStatus::Ok);
        let s = g.output_by_id(state);
        trace.push([s[0], s[1], g.output_by_id(accel)[0]]);
    }
    trace
}

fn bits(trace: &[[f64; 3]]) -> Vec<[u64; 3]> {
    trace.iter().map(|r| r.map(f64::to_bits)).collect()
}

// ---------------------------------------------------------------------------------------
// Firing instants, zero-order hold, order within a tick
// ---------------------------------------------------------------------------------------

#[test]
fn ten_hz_component_in_fifty_hz_graph_fires_every_fifth_tick_and_is_held() {
    let dt = 0.02;
    let mut b = GraphBuilder::new();
    b.add("clock10", Clock::new(5, 0))
        .add("log50", Recorder::new(1, 0));
    let cfg = GraphConfig {
        components: vec![],
        base_dt_s: dt,
        connections: vec![Connection::new("clock10.out", "log50.x")],
    };
    let mut g = b.build(&cfg).unwrap();
    assert!(!g.edges()[0].feedback);
    let n = 100u64;
    assert_eq!(
        g.run_ticks(n),
        RunOutcome {
            ticks_run: n,
            fault: None
        }
    );
    assert_eq!(g.tick(), n);
    assert_eq!(g.time_s(), n as f64 * dt);

    let clock = g.component::<Clock>("clock10").unwrap();
    let fired: Vec<u64> = clock.fired.iter().map(|f| f.0).collect();
    assert_eq!(fired, (0..n).step_by(5).collect::<Vec<_>>());
    for &(tick, time_s, period_s) in &clock.fired {
        assert_eq!(time_s, tick as f64 * dt);
        assert_eq!(period_s, 5.0 * dt);
    }

    let seen = &g.component::<Recorder>("log50").unwrap().seen;
    assert_eq!(seen.len(), n as usize);
    for (t, &(tick, last_fire, count)) in seen.iter().enumerate() {
        assert_eq!(tick, t as u64);
        // Producer fires first in the tick, so the consumer sees this tick's sample on
        // multiples of 5 and holds it for the four ticks after.
        assert_eq!(last_fire, (t / 5 * 5) as f64, "tick {t}");
        assert_eq!(count, (t / 5 + 1) as f64, "tick {t}");
    }
    // The held value changes exactly on multiples of 5.
    for t in 1..seen.len() {
        assert_eq!(seen[t].1 != seen[t - 1].1, t % 5 == 0, "tick {t}");
    }
}

/// Brute-force expectation: the producer's firing ticks listed by stepping from its offset.
fn expected_seen(p: u32, o: u32, t: u64, producer_first: bool) -> (f64, f64) {
    let mut last = -1.0;
    let mut count = 0.0;
    let mut f = u64::from(o);
    while f < t || (producer_first && f == t) {
        last = f as f64;
        count += 1.0;
        f += u64::from(p);
    }
    (last, count)
}

#[test]
fn offsets_and_order_within_a_tick_over_many_schedules() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let n = 150u64;
    let mut cases = 0;
    for p in 1..=12u32 {
        for o in 0..p {
            for producer_first in [true, false] {
                let q = rand::Rng::random_range(&mut rng, 1..=4u32);
                let r = rand::Rng::random_range(&mut rng, 0..q);
                let mut b = GraphBuilder::new();
                if producer_first {
                    b.add("src", Clock::new(p, o))
                        .add("dst", Recorder::new(q, r));
                } else {
                    b.add("dst", Recorder::new(q, r))
                        .add("src", Clock::new(p, o));
                }
                let cfg = GraphConfig {
                    components: vec![],
                    base_dt_s: 0.01,
                    connections: vec![Connection::new("src.out", "dst.x")],
                };
                let mut g = b.build(&cfg).unwrap();
                assert_eq!(g.edges()[0].feedback, !producer_first);
                g.run_ticks(n);

                let fired: Vec<u64> = g
                    .component::<Clock>("src")
                    .unwrap()
                    .fired
                    .iter()
                    .map(|f| f.0)
                    .collect();
                let want: Vec<u64> = (u64::from(o)..n).step_by(p as usize).collect();
                assert_eq!(fired, want, "p={p} o={o}");

                let seen = &g.component::<Recorder>("dst").unwrap().seen;
                let want_ticks: Vec<u64> = (u64::from(r)..n).step_by(q as usize).collect();
                assert_eq!(seen.iter().map(|s| s.0).collect::<Vec<_>>(), want_ticks);
                for &(t, last, count) in seen {
                    assert_eq!(
                        (last, count),
                        expected_seen(p, o, t, producer_first),
                        "p={p} o={o} t={t} first={producer_first}"
                    );
                }
                cases += 1;
            }
        }
    }
    assert_eq!(cases, 156);
}

/// `y = x + 1` with `x` wired to its own `y`: a self edge reads the previous sample.
#[derive(Clone)]
struct SelfCounter;
static SELF_IN: [PortSpec; 1] = [PortSpec::new("x", 1)];
static SELF_OUT: [PortSpec; 1] = [PortSpec::new("y", 1)];
impl Component for SelfCounter {
    fn inputs(&self) -> &[PortSpec] {
        &SELF_IN
    }
    fn outputs(&self) -> &[PortSpec] {
        &SELF_OUT
    }
    fn period_ticks(&self) -> u32 {
        3
    }
    fn step(
        &mut self,
        _ctx: &mut StepContext<'_>,
        inputs: &Inputs<'_>,
        outputs: &mut Outputs<'_>,
    ) -> ComponentStatus {
        let x = inputs.scalar(0).unwrap_or(f64::NAN);
        if outputs.set_scalar(0, x + 1.0) {
            ComponentStatus::Ok
        } else {
            ComponentStatus::Fault(1)
        }
    }
    fn snapshot(&self) -> Box<dyn Any + Send> {
        snapshot_clone(self)
    }
    fn restore(&mut self, snapshot: &dyn Any) -> Result<()> {
        restore_clone(self, snapshot)
    }
}

#[test]
fn self_edge_is_a_unit_delay_of_the_component_rate() {
    let mut b = GraphBuilder::new();
    b.add("c", SelfCounter);
    let mut g = b
        .build(&GraphConfig {
            components: vec![],
            base_dt_s: 0.1,
            connections: vec![Connection::new("c.y", "c.x")],
        })
        .unwrap();
    assert!(g.edges()[0].feedback);
    for t in 0..30u64 {
        g.step_tick();
        assert_eq!(g.output("c.y").unwrap(), &[(t / 3 + 1) as f64]);
    }
}

// ---------------------------------------------------------------------------------------
// Closed loop: determinism and agreement with a hand-written loop
// ---------------------------------------------------------------------------------------

/// The same closed loop written out by hand, with the documented semantics.
fn reference_loop(seed: u64, n: u64) -> Vec<[f64; 3]> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let noise = Normal::new(0.0, SIGMA).unwrap();
    let (mut pos, mut vel) = (0.0, 0.0);
    let mut meas = [0.0, 0.0];
    let mut accel = 0.0;
    let mut out = Vec::new();
    for t in 0..n {
        // Sensor: fires at 2, 7, 12, ...; sees the plant state of the start of the tick.
        if t >= u64::from(SENSOR_OFFSET)
            && (t - u64::from(SENSOR_OFFSET)) % u64::from(SENSOR_PERIOD) == 0
        {
            let n0 = noise.sample(&mut rng);
            let n1 = noise.sample(&mut rng);
            meas = [pos + n0, vel + n1];
        }
        // Controller: fires at 0, 10, 20, ...; sees this tick's measurement.
        if t % u64::from(PD_PERIOD) == 0 {
            accel = pd_law(KP, KD, SETPOINT, meas[0], meas[1]);
        }
        // Plant: every tick, with this tick's (held) command.
        (pos, vel) = double_integrator_step(pos, vel, accel, LOOP_DT_S);
        out.push([pos, vel, accel]);
    }
    out
}

#[test]
fn closed_loop_matches_hand_written_loop_and_is_deterministic() {
    let n = 5000;
    let mut g = closed_loop(42);
    let edges: Vec<bool> = g.edges().iter().map(|e| e.feedback).collect();
    assert_eq!(edges, vec![true, false, false]);
    let a = run_trace(&mut g, n);
    assert_eq!(bits(&a), bits(&reference_loop(42, n)));

    let b = run_trace(&mut closed_loop(42), n);
    assert_eq!(
        bits(&a),
        bits(&b),
        "same seed must give a bit-identical trace"
    );

    let c = run_trace(&mut closed_loop(43), n);
    assert_ne!(bits(&a), bits(&c), "another seed must change the trace");

    // It is a working loop: from 0 to the set point within 10 s (ωn = 2 rad/s, ζ = 0.75).
    let last = a[a.len() - 1];
    assert!(
        (last[0] - SETPOINT).abs() < 0.05 && last[1].abs() < 0.05,
        "{last:?}"
    );

    // The controller logged "settled" exactly once, at one of its own firing instants.
    let events: Vec<Event> = g.drain_events().collect();
    assert_eq!(
        events.len(),
        1,
        "{:?}",
        events.iter().take(3).collect::<Vec<_>>()
    );
    let e = &events[0];
    assert_eq!(
        (&*e.component, e.kind, &*e.message),
        ("pd", EventKind::Info, "settled")
    );
    assert_eq!(e.tick % u64::from(PD_PERIOD), 0);
    assert_eq!(e.time_s, e.tick as f64 * LOOP_DT_S);
    assert!(g.events().is_empty());
    let json = serde_json::to_string(e).unwrap();
    assert!(
        json.contains("\"component\":\"pd\"") && json.contains("\"kind\":\"info\""),
        "{json}"
    );
}

// ---------------------------------------------------------------------------------------
// Snapshot / restore
// ---------------------------------------------------------------------------------------

#[test]
fn snapshot_at_137_restore_and_rerun_is_bit_identical() {
    let mut g = closed_loop(5);
    run_trace(&mut g, 137);
    let snap = g.snapshot();
    assert_eq!(snap.tick(), 137);
    let first = run_trace(&mut g, 500);
    let end_state = g.output("plant.state").unwrap().to_vec();

    g.restore(&snap).unwrap();
    assert_eq!(g.tick(), 137);
    let again = run_trace(&mut g, 500);
    assert_eq!(first.len(), 363);
    assert_eq!(bits(&first), bits(&again));
    assert_eq!(g.output("plant.state").unwrap(), &end_state[..]);

    // A run that never stopped agrees too (the snapshot does not perturb the run).
    let straight = run_trace(&mut closed_loop(5), 500);
    assert_eq!(bits(&straight[137..]), bits(&first));

    // Monte-Carlo style: restore, change a parameter through the typed handle, diverge;
    // restore again, back on the original run.
    g.restore(&snap).unwrap();
    g.component_mut::<PdController>("pd").unwrap().setpoint = 2.0;
    let changed = run_trace(&mut g, 500);
    assert_ne!(bits(&changed), bits(&first));
    g.restore(&snap).unwrap();
    assert_eq!(
        g.component::<PdController>("pd").unwrap().setpoint,
        SETPOINT
    );
    assert_eq!(bits(&run_trace(&mut g, 500)), bits(&first));
}

#[test]
fn restore_rejects_a_snapshot_of_another_graph() {
    let mut g = closed_loop(1);
    let mut b = GraphBuilder::new();
    b.add("clock", Clock::new(1, 0));
    let other = b
        .build(&GraphConfig {
            components: vec![],
            base_dt_s: 0.01,
            connections: vec![],
        })
        .unwrap();
    let err = g.restore(&other.snapshot()).unwrap_err();
    assert!(
        matches!(err, AmtcError::Config { ref source_name, .. } if source_name == "snapshot"),
        "{err}"
    );

    // A component given the state of another type refuses it.
    let mut pd = PdController {
        kp: 1.0,
        kd: 1.0,
        setpoint: 0.0,
        settled: false,
    };
    let wrong: Box<dyn Any + Send> = Box::new(3.0_f64);
    assert!(pd.restore(&*wrong).is_err());
}

#[test]
fn components_are_reachable_by_name_and_type() {
    let mut g = closed_loop(1);
    assert!(g.component::<PdController>("pd").is_some());
    assert!(g.component::<DoubleIntegrator>("pd").is_none());
    assert!(g.component::<PdController>("nope").is_none());
    assert_eq!(
        g.component_dyn("pd").map(|c| c.kind()),
        Some("PdController")
    );
    assert_eq!(
        g.component_names().collect::<Vec<_>>(),
        ["sensor", "pd", "plant"]
    );
    assert_eq!(
        g.schedule_of("sensor"),
        Some((SENSOR_PERIOD, SENSOR_OFFSET))
    );
    assert_eq!(g.output_paths(), ["sensor.meas", "pd.accel", "plant.state"]);
    // The plant's initial output, written in init, is visible before any tick.
    assert_eq!(g.output("plant.state").unwrap(), &[0.0, 0.0]);
    // Writing an output from outside is held until its component writes it.
    let id = g.output_id("sensor.meas").unwrap();
    g.set_output(id, &[0.5, 0.0]).unwrap();
    assert!(g.set_output(id, &[0.5]).is_err());
    g.step_tick(); // pd fires at tick 0 on the injected measurement
    assert_eq!(
        g.output("pd.accel").unwrap(),
        &[pd_law(KP, KD, SETPOINT, 0.5, 0.0)]
    );
    assert!(g.output_id("pd.meas").is_err()); // an input, not an output
    assert!(g.output("nothing.here").is_none());
}

// ---------------------------------------------------------------------------------------
// Statuses
// ---------------------------------------------------------------------------------------

#[derive(Clone)]
struct Flaky {
    warn_from: u64,
    fault_at: u64,
}
static FLAKY_OUT: [PortSpec; 1] = [PortSpec::new("y", 1)];
impl Component for Flaky {
    fn inputs(&self) -> &[PortSpec] {
        &[]
    }
    fn outputs(&self) -> &[PortSpec] {
        &FLAKY_OUT
    }
    fn period_ticks(&self) -> u32 {
        1
    }
    fn step(
        &mut self,
        ctx: &mut StepContext<'_>,
        _inputs: &Inputs<'_>,
        _outputs: &mut Outputs<'_>,
    ) -> ComponentStatus {
        if ctx.tick >= self.fault_at {
            ComponentStatus::Fault(9)
        } else if ctx.tick >= self.warn_from {
            ComponentStatus::Warning(7)
        } else {
            ComponentStatus::Ok
        }
    }
    fn snapshot(&self) -> Box<dyn Any + Send> {
        snapshot_clone(self)
    }
    fn restore(&mut self, snapshot: &dyn Any) -> Result<()> {
        restore_clone(self, snapshot)
    }
}

#[test]
fn statuses_are_reported_logged_on_change_and_a_fault_stops_the_run() {
    let mut b = GraphBuilder::new();
    b.add("clock", Clock::new(1, 0)).add(
        "flaky",
        Flaky {
            warn_from: 10,
            fault_at: 25,
        },
    );
    let mut g = b
        .build(&GraphConfig {
            components: vec![],
            base_dt_s: 0.01,
            connections: vec![],
        })
        .unwrap();
    let out = g.run_ticks(100);
    assert_eq!(out.ticks_run, 26);
    assert_eq!(
        out.fault,
        Some(TickReport {
            tick: 25,
            status: ComponentStatus::Fault(9),
            component: Some(1)
        })
    );
    assert_eq!(g.status_of("flaky"), Some(ComponentStatus::Fault(9)));
    // The other component still fired in the faulted tick.
    assert_eq!(g.component::<Clock>("clock").unwrap().fired.len(), 26);
    let changes: Vec<(u64, EventKind)> = g.events().iter().map(|e| (e.tick, e.kind)).collect();
    assert_eq!(
        changes,
        [(10, EventKind::StatusChange), (25, EventKind::StatusChange)]
    );
    assert!(g.events()[0].message.contains("warning (code 7)"));
    let w = {
        let mut b = GraphBuilder::new();
        b.add(
            "flaky",
            Flaky {
                warn_from: 0,
                fault_at: 99,
            },
        );
        let mut g = b
            .build(&GraphConfig {
                components: vec![],
                base_dt_s: 0.01,
                connections: vec![],
            })
            .unwrap();
        g.step_tick()
    };
    assert_eq!(
        w,
        TickReport {
            tick: 0,
            status: ComponentStatus::Warning(7),
            component: Some(0)
        }
    );
}

// ---------------------------------------------------------------------------------------
// Build-time validation
// ---------------------------------------------------------------------------------------

/// A component with arbitrary ports, for the validation tests.
#[derive(Clone)]
struct Ports {
    ins: Vec<PortSpec>,
    outs: Vec<PortSpec>,
    period: u32,
    offset: u32,
}

impl Ports {
    fn new(ins: &[(&'static str, usize)], outs: &[(&'static str, usize)]) -> Self {
        Ports {
            ins: ins.iter().map(|&(n, s)| PortSpec::new(n, s)).collect(),
            outs: outs.iter().map(|&(n, s)| PortSpec::new(n, s)).collect(),
            period: 1,
            offset: 0,
        }
    }
}

impl Component for Ports {
    fn inputs(&self) -> &[PortSpec] {
        &self.ins
    }
    fn outputs(&self) -> &[PortSpec] {
        &self.outs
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
        _outputs: &mut Outputs<'_>,
    ) -> ComponentStatus {
        ComponentStatus::Ok
    }
    fn snapshot(&self) -> Box<dyn Any + Send> {
        snapshot_clone(self)
    }
    fn restore(&mut self, snapshot: &dyn Any) -> Result<()> {
        restore_clone(self, snapshot)
    }
}

fn src() -> Ports {
    Ports::new(&[], &[("state", 13), ("u", 5)])
}
fn dst() -> Ports {
    Ports::new(&[("state", 13)], &[("u", 5)])
}

fn build_err(
    components: Vec<(&str, Ports)>,
    base_dt_s: f64,
    connections: &[(&str, &str)],
) -> (String, String, String) {
    let mut b = GraphBuilder::new();
    b.source_name("scenarios/test.toml");
    for (n, c) in components {
        b.add(n, c);
    }
    let cfg = GraphConfig {
        components: vec![],
        base_dt_s,
        connections: connections
            .iter()
            .map(|&(f, t)| Connection::new(f, t))
            .collect(),
    };
    match b.build(&cfg) {
        Err(AmtcError::Config {
            source_name,
            field,
            value,
            reason,
        }) => {
            assert_eq!(source_name, "scenarios/test.toml");
            (field, value, reason)
        }
        Err(e) => panic!("expected a config error, got {e}"),
        Ok(_) => panic!("expected a config error, the graph built"),
    }
}

#[test]
fn every_build_time_error_is_a_clear_config_error() {
    let ok = [("plant.state", "ctl.state")];
    let good = || vec![("plant", src()), ("ctl", dst())];
    // The good graph builds (so each case below fails for its own reason).
    {
        let mut b = GraphBuilder::new();
        for (n, c) in good() {
            b.add(n, c);
        }
        b.build(&GraphConfig {
            components: vec![],
            base_dt_s: 0.02,
            connections: vec![Connection::new("plant.state", "ctl.state")],
        })
        .unwrap();
    }
    let check = |got: (String, String, String), field: &str, reason_part: &str| {
        assert_eq!(got.0, field, "{got:?}");
        assert!(
            got.2.contains(reason_part),
            "{got:?} should mention {reason_part:?}"
        );
    };

    for bad_dt in [0.0, -0.01, f64::NAN, f64::INFINITY] {
        check(build_err(good(), bad_dt, &ok), "base_dt_s", "positive");
    }
    check(
        build_err(vec![("plant", src()), ("plant", dst())], 0.02, &ok),
        "components.plant",
        "duplicate component",
    );
    check(
        build_err(vec![("pl.ant", src())], 0.02, &[]),
        "components.pl.ant",
        "instance name",
    );
    check(
        build_err(vec![("", src())], 0.02, &[]),
        "components.",
        "instance name",
    );

    let mut zero = dst();
    zero.period = 0;
    check(
        build_err(vec![("plant", src()), ("ctl", zero)], 0.02, &ok),
        "components.ctl.period_ticks",
        "at least 1",
    );
    let mut late = dst();
    late.period = 5;
    late.offset = 5;
    check(
        build_err(vec![("plant", src()), ("ctl", late)], 0.02, &ok),
        "components.ctl.offset_ticks",
        "below the period",
    );

    check(
        build_err(good(), 0.02, &[("plnt.state", "ctl.state")]),
        "connections[0].from",
        "unknown component `plnt`",
    );
    check(
        build_err(good(), 0.02, &[("plant.state", "ctrl.state")]),
        "connections[0].to",
        "unknown component `ctrl`",
    );
    check(
        build_err(good(), 0.02, &[("plant.stat", "ctl.state")]),
        "connections[0].from",
        "no output port `stat`",
    );
    check(
        build_err(good(), 0.02, &[("plant.state", "ctl.x")]),
        "connections[0].to",
        "no input port `x`",
    );
    check(
        build_err(good(), 0.02, &[("ctl.state", "ctl.state")]),
        "connections[0].from",
        "is an input",
    );
    check(
        build_err(good(), 0.02, &[("plant.state", "plant.u")]),
        "connections[0].to",
        "is an output",
    );
    check(
        build_err(good(), 0.02, &[("plantstate", "ctl.state")]),
        "connections[0].from",
        "component.port",
    );
    check(
        build_err(good(), 0.02, &[("plant.u", "ctl.state")]),
        "connections[0]",
        "size mismatch",
    );
    check(
        build_err(
            good(),
            0.02,
            &[("plant.state", "ctl.state"), ("plant.state", "ctl.state")],
        ),
        "connections[1].to",
        "already has a source",
    );
    let (field, _, reason) = build_err(good(), 0.02, &[]);
    assert_eq!(field, "components.ctl.inputs.state");
    assert!(
        reason.contains("no source") && reason.contains("ctl.state"),
        "{reason}"
    );

    let mut dup = dst();
    dup.ins.push(PortSpec::new("state", 13));
    check(
        build_err(vec![("plant", src()), ("ctl", dup)], 0.02, &ok),
        "components.ctl.inputs.state",
        "duplicate port",
    );
    let mut empty = dst();
    empty.outs.push(PortSpec::new("w", 0));
    check(
        build_err(vec![("plant", src()), ("ctl", empty)], 0.02, &ok),
        "components.ctl.outputs.w.size",
        "at least 1",
    );
    let mut dotted = dst();
    dotted.outs.push(PortSpec::new("a.b", 1));
    check(
        build_err(vec![("plant", src()), ("ctl", dotted)], 0.02, &ok),
        "components.ctl.outputs.a.b",
        "port name",
    );
    let mut short = dst();
    short
        .ins
        .push(PortSpec::owned("gain", 3).with_default(vec![1.0, 2.0]));
    check(
        build_err(vec![("plant", src()), ("ctl", short)], 0.02, &ok),
        "components.ctl.inputs.gain.default",
        "2 elements",
    );
    let mut nan = dst();
    nan.ins
        .push(PortSpec::owned("gain", 1).with_default(vec![f64::NAN]));
    check(
        build_err(vec![("plant", src()), ("ctl", nan)], 0.02, &ok),
        "components.ctl.inputs.gain.default",
        "finite",
    );
}

#[test]
fn optional_inputs_read_their_default_and_can_still_be_connected() {
    static OPT_IN: [PortSpec; 1] = [PortSpec::optional("x", &[3.0, 4.0])];
    #[derive(Clone)]
    struct Opt(Vec<f64>);
    impl Component for Opt {
        fn inputs(&self) -> &[PortSpec] {
            &OPT_IN
        }
        fn outputs(&self) -> &[PortSpec] {
            &[]
        }
        fn period_ticks(&self) -> u32 {
            1
        }
        fn step(
            &mut self,
            _c: &mut StepContext<'_>,
            inputs: &Inputs<'_>,
            _o: &mut Outputs<'_>,
        ) -> ComponentStatus {
            self.0.clear();
            self.0.extend_from_slice(inputs.by_name("x").unwrap_or(&[]));
            ComponentStatus::Ok
        }
        fn snapshot(&self) -> Box<dyn Any + Send> {
            snapshot_clone(self)
        }
        fn restore(&mut self, s: &dyn Any) -> Result<()> {
            restore_clone(self, s)
        }
    }
    let mut b = GraphBuilder::new();
    b.add("o", Opt(Vec::new()));
    let mut g = b
        .build(&GraphConfig {
            components: vec![],
            base_dt_s: 0.1,
            connections: vec![],
        })
        .unwrap();
    g.run_ticks(3);
    assert_eq!(g.component::<Opt>("o").unwrap().0, [3.0, 4.0]);

    let mut b = GraphBuilder::new();
    b.add("c", Clock::new(1, 0)).add("o", Opt(Vec::new()));
    let mut g = b
        .build(&GraphConfig {
            components: vec![],
            base_dt_s: 0.1,
            connections: vec![Connection::new("c.out", "o.x")],
        })
        .unwrap();
    g.run_ticks(3);
    assert_eq!(g.component::<Opt>("o").unwrap().0, [2.0, 3.0]);
}

#[test]
fn init_errors_fail_the_build() {
    #[derive(Clone)]
    struct NeedsFastClock;
    impl Component for NeedsFastClock {
        fn inputs(&self) -> &[PortSpec] {
            &[]
        }
        fn outputs(&self) -> &[PortSpec] {
            &[]
        }
        fn period_ticks(&self) -> u32 {
            1
        }
        fn init(&mut self, ctx: &InitContext<'_>, _o: &mut Outputs<'_>) -> Result<()> {
            if ctx.period_s <= 0.005 {
                Ok(())
            } else {
                Err(AmtcError::config(
                    "plant",
                    format!("{}.dt_s", ctx.name),
                    ctx.period_s,
                    "integration step too long",
                ))
            }
        }
        fn step(
            &mut self,
            _c: &mut StepContext<'_>,
            _i: &Inputs<'_>,
            _o: &mut Outputs<'_>,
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
    let build = |dt: f64| {
        let mut b = GraphBuilder::new();
        b.add("veh", NeedsFastClock);
        b.build(&GraphConfig {
            components: vec![],
            base_dt_s: dt,
            connections: vec![],
        })
    };
    assert!(build(0.002).is_ok());
    assert!(matches!(build(0.02), Err(AmtcError::Config { field, .. }) if field == "veh.dt_s"));
}

#[test]
fn graph_config_reads_toml_and_rejects_unknown_keys() {
    let text = r#"
        base_dt_s = 0.002
        connections = [
          { from = "plant.state", to = "ctl.state" },
        ]
    "#;
    let cfg = GraphConfig::from_toml_str(text, "graph.toml").unwrap();
    assert_eq!(
        cfg,
        GraphConfig {
            components: vec![],
            base_dt_s: 0.002,
            connections: vec![Connection::new("plant.state", "ctl.state")]
        }
    );
    let bad = "base_dt_s = 0.002\nconections = []\n";
    assert!(
        matches!(GraphConfig::from_toml_str(bad, "graph.toml"), Err(AmtcError::Config { source_name, .. }) if source_name == "graph.toml")
    );
    let bad_edge =
        "base_dt_s = 0.002\nconnections = [{ from = \"a.b\", to = \"c.d\", delay = 1 }]\n";
    assert!(GraphConfig::from_toml_str(bad_edge, "graph.toml").is_err());
}

#[test]
fn period_from_seconds_requires_a_whole_multiple() {
    assert_eq!(period_ticks_from_s(0.02, 0.002).unwrap(), 10);
    assert_eq!(period_ticks_from_s(0.1, 0.02).unwrap(), 5);
    assert_eq!(period_ticks_from_s(0.002, 0.002).unwrap(), 1);
    assert!(period_ticks_from_s(0.003, 0.002).is_err());
    assert!(period_ticks_from_s(0.001, 0.002).is_err());
    assert!(period_ticks_from_s(f64::NAN, 0.002).is_err());
    assert!(period_ticks_from_s(0.02, 0.0).is_err());
}

#[test]
fn port_accessors_never_panic_on_bad_indices_or_sizes() {
    let specs = [PortSpec::new("a", 2), PortSpec::new("b", 1)];
    let spans = [Span { start: 0, len: 2 }, Span { start: 2, len: 1 }];
    let data = [1.0, 2.0, 3.0];
    let ins = Inputs {
        data: &data,
        spans: &spans,
        specs: &specs,
    };
    assert_eq!(ins.get(0), &[1.0, 2.0]);
    assert_eq!(ins.get(7), &[] as &[f64]);
    assert!(ins.vector::<3>(0).is_none());
    assert_eq!(ins.vector::<2>(0).unwrap().as_slice(), &[1.0, 2.0]);
    assert_eq!(ins.scalar(1), Some(3.0));
    assert_eq!(ins.by_name("b"), Some(&[3.0][..]));
    assert!(ins.by_name("c").is_none());

    let mut buf = [0.0; 3];
    let mut outs = Outputs {
        data: &mut buf,
        spans: &spans,
        specs: &specs,
    };
    assert!(!outs.set(0, &[1.0]));
    assert!(!outs.set(5, &[1.0]));
    assert!(outs.get_mut(9).is_empty());
    assert!(outs.set(1, &[9.0]));
    assert_eq!(outs.index_of("b"), Some(1));
    assert_eq!(outs.get(1), &[9.0]);
    assert_eq!(buf, [0.0, 0.0, 9.0]);
}

// ---------------------------------------------------------------------------------------
// No allocation in the tick
// ---------------------------------------------------------------------------------------

#[test]
fn ticks_do_not_allocate() {
    // The counter works: an allocation on this thread is seen.
    let (_v, n) = count_allocs(|| vec![1.0_f64; 16]);
    assert!(n >= 1);

    let mut g = closed_loop(9);
    let state = g.output_id("plant.state").unwrap();
    let mut sum = 0.0;
    let (outcome, n) = count_allocs(|| {
        let o = g.run_ticks(3000);
        for _ in 0..2000 {
            g.step_tick();
            sum += g.output_by_id(state)[0];
        }
        o
    });
    assert_eq!(outcome.fault, None);
    assert_eq!(n, 0, "the tick allocated {n} times");
    assert!(sum.is_finite());
    // The controller did log its event during the measured ticks, within the reserved log.
    assert_eq!(g.events().len(), 1);
}

// ---------------------------------------------------------------------------------------
// Plug-and-play: registry and run-time replacement
// ---------------------------------------------------------------------------------------

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct PdParams {
    kp: f64,
    kd: f64,
    setpoint: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SensorParams {
    seed: u64,
    sigma: f64,
}

fn registry() -> ComponentRegistry {
    let mut r = ComponentRegistry::new();
    r.register("pd", |c, ctx| {
        let p: PdParams = ctx.params(c)?;
        Ok(Box::new(PdController {
            kp: p.kp,
            kd: p.kd,
            setpoint: p.setpoint,
            settled: false,
        }) as Box<dyn Component>)
    })
    .unwrap();
    r.register("sensor", |c, ctx| {
        let p: SensorParams = ctx.params(c)?;
        Ok(Box::new(NoisySensor::new(p.seed, p.sigma)) as Box<dyn Component>)
    })
    .unwrap();
    r.register("double_integrator", |_c, _ctx| {
        Ok(Box::new(DoubleIntegrator { pos: 0.0, vel: 0.0 }) as Box<dyn Component>)
    })
    .unwrap();
    r
}

const LOOP_TOML: &str = r#"
base_dt_s = 0.002
connections = [
  { from = "plant.state", to = "sensor.truth" },
  { from = "sensor.meas", to = "pd.meas" },
  { from = "pd.accel",    to = "plant.accel" },
]

[[components]]
name = "sensor"
kind = "sensor"
params = { seed = 42, sigma = 0.01 }

[[components]]
name = "pd"
kind = "pd"
params = { kp = 4.0, kd = 3.0, setpoint = 1.0 }

[[components]]
name = "plant"
kind = "double_integrator"
"#;

#[test]
fn registry_builds_the_graph_from_a_config_file() {
    let reg = registry();
    assert_eq!(
        reg.kinds().collect::<Vec<_>>(),
        ["double_integrator", "pd", "sensor"]
    );
    let cfg = GraphConfig::from_toml_str(LOOP_TOML, "loop.toml").unwrap();
    let mut g = reg.build_graph(&cfg, "loop.toml").unwrap();
    let from_file = run_trace(&mut g, 2000);
    assert_eq!(
        bits(&from_file),
        bits(&run_trace(&mut closed_loop(42), 2000))
    );

    let err_field = |text: String| match reg.build_graph(
        &GraphConfig::from_toml_str(&text, "loop.toml").unwrap(),
        "loop.toml",
    ) {
        Err(AmtcError::Config {
            source_name, field, ..
        }) => {
            assert_eq!(source_name, "loop.toml");
            field
        }
        Err(e) => panic!("{e}"),
        Ok(_) => panic!("built"),
    };
    assert_eq!(
        err_field(LOOP_TOML.replace("kind = \"pd\"", "kind = \"pid\"")),
        "components[1].kind"
    );
    assert_eq!(
        err_field(LOOP_TOML.replace("kd = 3.0", "kdd = 3.0")),
        "components.pd.params"
    );
    assert_eq!(
        err_field(LOOP_TOML.replace("name = \"pd\"", "name = \"sensor\"")),
        "components.sensor"
    );
    assert!(GraphConfig::from_toml_str(
        &LOOP_TOML.replace("kind = \"pd\"", "kind = \"pd\"\nrate = 1"),
        "x"
    )
    .is_err());

    let mut r = registry();
    assert!(r
        .register("pd", |_c, _x| Ok(
            Box::new(SelfCounter) as Box<dyn Component>
        ))
        .is_err());

    // A component list given to the plain builder must match what was added.
    let mut b = GraphBuilder::new();
    b.add("sensor", NoisySensor::new(1, 0.1));
    assert!(matches!(b.build(&cfg), Err(AmtcError::Config { field, .. }) if field == "components"));

    let ctx = FactoryContext {
        source_name: "loop.toml",
        base_dt_s: 0.002,
    };
    assert_eq!(
        ctx.period_ticks(&cfg.components[1], "period_s", 0.02)
            .unwrap(),
        10
    );
    assert!(
        matches!(ctx.period_ticks(&cfg.components[1], "period_s", 0.021),
        Err(AmtcError::Config { field, .. }) if field == "components.pd.params.period_s")
    );
}

/// Proportional-only controller: the same interface as [`PdController`], another implementation.
#[derive(Clone)]
struct PController {
    kp: f64,
    setpoint: f64,
}
impl Component for PController {
    fn inputs(&self) -> &[PortSpec] {
        &PD_IN
    }
    fn outputs(&self) -> &[PortSpec] {
        &PD_OUT
    }
    fn period_ticks(&self) -> u32 {
        PD_PERIOD
    }
    fn step(
        &mut self,
        _ctx: &mut StepContext<'_>,
        inputs: &Inputs<'_>,
        outputs: &mut Outputs<'_>,
    ) -> ComponentStatus {
        let Some(meas) = inputs.vector::<2>(0) else {
            return ComponentStatus::Fault(1);
        };
        if outputs.set_scalar(0, self.kp * (self.setpoint - meas[0])) {
            ComponentStatus::Ok
        } else {
            ComponentStatus::Fault(2)
        }
    }
    fn snapshot(&self) -> Box<dyn Any + Send> {
        snapshot_clone(self)
    }
    fn restore(&mut self, snapshot: &dyn Any) -> Result<()> {
        restore_clone(self, snapshot)
    }
}

#[test]
fn a_component_can_be_replaced_between_ticks() {
    let mut g = closed_loop(3);
    run_trace(&mut g, 200);
    let before_swap = g.snapshot();
    let held_accel = g.output("pd.accel").unwrap()[0];
    let baseline = run_trace(&mut g, 400);
    g.restore(&before_swap).unwrap();

    // Wrong interface or unknown name: refused, the old controller stays.
    assert!(g
        .replace_component("pd", Box::new(Ports::new(&[("meas", 2)], &[("accel", 2)])))
        .is_err());
    let mut slow = Ports::new(&[("meas", 2)], &[("accel", 1)]);
    slow.period = 5;
    assert!(g.replace_component("pd", Box::new(slow)).is_err());
    assert!(g
        .replace_component(
            "nope",
            Box::new(PController {
                kp: 4.0,
                setpoint: 1.0
            })
        )
        .is_err());
    assert!(g.component::<PdController>("pd").is_some());

    g.replace_component(
        "pd",
        Box::new(PController {
            kp: 4.0,
            setpoint: 1.0,
        }),
    )
    .unwrap();
    assert!(g.component::<PController>("pd").is_some());
    let ev = g.events().last().unwrap();
    assert_eq!(
        (ev.kind, ev.tick, &*ev.component),
        (EventKind::Reconfig, 200, "pd")
    );
    // Bumpless: the held command is untouched by the swap.
    assert_eq!(g.output("pd.accel").unwrap()[0], held_accel);
    // Tick 200: the new controller fires on the measurement held since tick 197.
    g.step_tick();
    let meas = g.output("sensor.meas").unwrap()[0];
    assert_eq!(g.output("pd.accel").unwrap()[0], 4.0 * (1.0 - meas));
    let swapped = run_trace(&mut g, 400);
    assert_ne!(bits(&swapped), bits(&baseline[1..]));

    // A pre-swap snapshot no longer fits, and the failed restore changes nothing.
    let tick = g.tick();
    let state = g.output("plant.state").unwrap().to_vec();
    assert!(g.restore(&before_swap).is_err());
    assert_eq!(g.tick(), tick);
    assert_eq!(g.output("plant.state").unwrap(), &state[..]);
}
