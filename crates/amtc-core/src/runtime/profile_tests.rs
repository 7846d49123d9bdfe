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
