//! Opt-in profiling of every component's `step`: call counts, total and extreme times
//! and a fixed log-linear histogram, so the tick never allocates.

use super::*;

/// Sub-bins per octave of the step-time histogram is `2^PROFILE_SUB_BITS`: a quantile is
/// reported to within 1/32 of its value (half a sub-bin).
pub(crate) const PROFILE_SUB_BITS: u32 = 4;
pub(crate) const PROFILE_SUB: usize = 1 << PROFILE_SUB_BITS;
/// Step times of `2^PROFILE_MAX_EXP` ns (≈ 18 min) and above share the last bin.
pub(crate) const PROFILE_MAX_EXP: u32 = 40;
/// Bins: exact below `PROFILE_SUB` ns, then `PROFILE_SUB` per octave up to `PROFILE_MAX_EXP`.
pub(crate) const PROFILE_BINS: usize =
    PROFILE_SUB * (PROFILE_MAX_EXP - PROFILE_SUB_BITS + 1) as usize;

/// Histogram bin of a step time in ns (log-linear, like HdrHistogram).
#[inline]
pub(crate) fn profile_bin(ns: u64) -> usize {
    if ns < PROFILE_SUB as u64 {
        return ns as usize;
    }
    let e = 63 - ns.leading_zeros(); // ns in [2^e, 2^(e+1)), e >= PROFILE_SUB_BITS
    if e >= PROFILE_MAX_EXP {
        return PROFILE_BINS - 1;
    }
    let sub = (ns >> (e - PROFILE_SUB_BITS)) as usize - PROFILE_SUB;
    PROFILE_SUB * (e - PROFILE_SUB_BITS + 1) as usize + sub
}

/// `(lowest value, width)` in ns of histogram bin `bin`.
pub(crate) fn profile_bin_range(bin: usize) -> (u64, u64) {
    if bin < PROFILE_SUB {
        return (bin as u64, 1);
    }
    let shift = (bin / PROFILE_SUB - 1) as u32; // = e - PROFILE_SUB_BITS
    let sub = (bin % PROFILE_SUB) as u64;
    ((PROFILE_SUB as u64 + sub) << shift, 1 << shift)
}

/// Step-time accumulator of one component: allocated when profiling is switched on, so
/// [`StepProfile::record`] never allocates.
#[derive(Clone, Debug)]
pub(crate) struct StepProfile {
    pub(crate) calls: u64,
    pub(crate) total_ns: u64,
    pub(crate) min_ns: u64,
    pub(crate) max_ns: u64,
    pub(crate) hist: Box<[u64]>,
}

impl StepProfile {
    pub(crate) fn new() -> Self {
        StepProfile {
            calls: 0,
            total_ns: 0,
            min_ns: u64::MAX,
            max_ns: 0,
            hist: vec![0; PROFILE_BINS].into_boxed_slice(),
        }
    }

    pub(crate) fn clear(&mut self) {
        self.calls = 0;
        self.total_ns = 0;
        self.min_ns = u64::MAX;
        self.max_ns = 0;
        self.hist.fill(0);
    }

    #[inline]
    pub(crate) fn record(&mut self, elapsed: std::time::Duration) {
        let ns = u64::try_from(elapsed.as_nanos()).unwrap_or(u64::MAX);
        self.calls = self.calls.saturating_add(1);
        self.total_ns = self.total_ns.saturating_add(ns);
        self.min_ns = self.min_ns.min(ns);
        self.max_ns = self.max_ns.max(ns);
        if let Some(c) = self.hist.get_mut(profile_bin(ns)) {
            *c += 1;
        }
    }

    /// The `q`-quantile (0 < q ≤ 1) in ns: the middle of the bin holding the sample of rank
    /// `ceil(q · calls)`, kept inside the observed `[min, max]`; 0 with no calls.
    pub(crate) fn quantile_ns(&self, q: f64) -> f64 {
        if self.calls == 0 {
            return 0.0;
        }
        let rank = ((q * self.calls as f64).ceil() as u64).clamp(1, self.calls);
        let mut seen = 0u64;
        for (bin, &n) in self.hist.iter().enumerate() {
            seen += n;
            if seen >= rank {
                let (lo, width) = profile_bin_range(bin);
                let mid = lo as f64 + (width - 1) as f64 / 2.0;
                return mid.clamp(self.min_ns as f64, self.max_ns as f64);
            }
        }
        self.max_ns as f64
    }
}

/// Step times of one component while profiling was on (see [`Graph::set_profiling`]).
/// Times are of [`Component::step`] alone (not the input copies), wall clock, and include
/// the cost of reading the clock (some tens of ns). Quantiles come from a log-linear
/// histogram and are within 1/32 of the exact sample quantile.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ComponentProfile {
    /// Instance name.
    pub name: String,
    /// Timed firings.
    pub calls: u64,
    /// Sum of the step times, s.
    pub total_s: f64,
    /// Mean step time, µs (0 with no calls).
    pub mean_us: f64,
    /// Median step time, µs.
    pub p50_us: f64,
    /// 99th-percentile step time, µs.
    pub p99_us: f64,
    /// Longest step time, µs.
    pub max_us: f64,
}

impl Graph {
    /// Switches step-time profiling on or off (off after build). The first switch-on
    /// allocates one fixed-size accumulator per component; after that, ticks still never
    /// allocate. Switching off keeps the figures (read them with [`Graph::profile`]);
    /// switching on again adds to them; [`Graph::reset_profile`] zeroes them. Profiles are
    /// measurements, not state: snapshots neither capture nor restore them, and a
    /// [`Graph::replace_component`] keeps the box's accumulator.
    pub fn set_profiling(&mut self, on: bool) {
        if on && self.profiles.len() != self.nodes.len() {
            self.profiles = self.nodes.iter().map(|_| StepProfile::new()).collect();
        }
        self.profiling = on;
    }

    /// True while profiling is on.
    pub fn is_profiling(&self) -> bool {
        self.profiling
    }

    /// Zeroes every component's profile (no allocation).
    pub fn reset_profile(&mut self) {
        for p in &mut self.profiles {
            p.clear();
        }
    }

    /// One entry per component, in firing order: the step times recorded while profiling
    /// was on (all zero if it never was).
    pub fn profile(&self) -> Vec<ComponentProfile> {
        const US: f64 = 1e-3;
        self.nodes
            .iter()
            .enumerate()
            .map(|(i, node)| {
                let name = node.name.to_string();
                match self.profiles.get(i).filter(|p| p.calls > 0) {
                    Some(p) => ComponentProfile {
                        name,
                        calls: p.calls,
                        total_s: p.total_ns as f64 * 1e-9,
                        mean_us: p.total_ns as f64 / p.calls as f64 * US,
                        p50_us: p.quantile_ns(0.5) * US,
                        p99_us: p.quantile_ns(0.99) * US,
                        max_us: p.max_ns as f64 * US,
                    },
                    None => ComponentProfile {
                        name,
                        calls: 0,
                        total_s: 0.0,
                        mean_us: 0.0,
                        p50_us: 0.0,
                        p99_us: 0.0,
                        max_us: 0.0,
                    },
                }
            })
            .collect()
    }
}
