//! Path geometry and speed profile (SPEC §5): the cubic Hermite path parameterized by arc
//! length, its curvature, and the jerk-limited forward–backward speed profile along it.

// `!(x > y)` is deliberate throughout: NaN must fail every range check.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use crate::error::{AmtcError, Result};
use crate::state::Vec3;

/// Number of uniform spline-parameter segments of the arc-length table.
pub(super) const ARC_TABLE_SEGMENTS: usize = 512;
/// Five-point Gauss–Legendre abscissae on [−1, 1].
pub(super) const GL_X: [f64; 5] = [
    0.0,
    -0.538_469_310_105_683_1,
    0.538_469_310_105_683_1,
    -0.906_179_845_938_664,
    0.906_179_845_938_664,
];
/// Five-point Gauss–Legendre weights.
pub(super) const GL_W: [f64; 5] = [
    0.568_888_888_888_888_9,
    0.478_628_670_499_366_5,
    0.478_628_670_499_366_5,
    0.236_926_885_056_189_1,
    0.236_926_885_056_189_1,
];
/// Bisection depth limit when refining a grid segment whose curvature bound is loose.
pub(super) const MAX_REFINE_DEPTH: usize = 24;
/// A segment's curvature bound is accepted when the guaranteed lower bound of |r'| over
/// the segment is at least this fraction of |r'| at its midpoint.
pub(super) const TIGHT_SPEED_FRACTION: f64 = 0.9;
/// A node where |r'| is below this fraction of the path's coefficient scale is at a cusp
/// (r' = 0 up to rounding, curvature meaningless): the speed there is zero.
pub(super) const CUSP_SPEED_FRACTION: f64 = 1e-5;
/// Longest grid segment that may be crossed at zero speed in zero time (the sliver
/// around a cusp, where both nodes have zero speed), ft.
pub(super) const CUSP_SLIVER_FT: f64 = 1e-6;
/// The course is defined where the horizontal part of the unit tangent is at least this.
pub(super) const MIN_HORIZONTAL_TANGENT: f64 = 0.05;
// ---------------------------------------------------------------------------------------
// Path geometry
// ---------------------------------------------------------------------------------------

/// A cubic `r(u) = a + b u + c u² + d u³`, u ∈ [0, 1].
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Cubic {
    pub(super) a: Vec3,
    pub(super) b: Vec3,
    pub(super) c: Vec3,
    pub(super) d: Vec3,
}

impl Cubic {
    /// Hermite cubic through `p0` (tangent `m0`) and `p1` (tangent `m1`).
    pub(super) fn hermite(p0: Vec3, m0: Vec3, p1: Vec3, m1: Vec3) -> Self {
        Cubic {
            a: p0,
            b: m0,
            c: 3.0 * (p1 - p0) - 2.0 * m0 - m1,
            d: 2.0 * (p0 - p1) + m0 + m1,
        }
    }
    #[inline]
    pub(super) fn pos(&self, u: f64) -> Vec3 {
        self.a + (self.b + (self.c + self.d * u) * u) * u
    }
    #[inline]
    pub(super) fn d1(&self, u: f64) -> Vec3 {
        self.b + (2.0 * self.c + 3.0 * u * self.d) * u
    }
    #[inline]
    pub(super) fn d2(&self, u: f64) -> Vec3 {
        2.0 * self.c + 6.0 * u * self.d
    }
    #[inline]
    pub(super) fn d3(&self) -> Vec3 {
        6.0 * self.d
    }
    /// Arc length between `ua` and `ub` by 5-point Gauss–Legendre.
    #[inline]
    pub(super) fn arc(&self, ua: f64, ub: f64) -> f64 {
        let half = 0.5 * (ub - ua);
        let mid = 0.5 * (ub + ua);
        let mut acc = 0.0;
        for k in 0..5 {
            acc += GL_W[k] * self.d1(mid + half * GL_X[k]).norm();
        }
        acc * half
    }
    /// Arc length between `ua` and `ub` by adaptive 5-point Gauss–Legendre (halving where
    /// the halves disagree with the whole: |r'| has a kink at a cusp).
    pub(super) fn arc_adaptive(&self, ua: f64, ub: f64) -> f64 {
        const DEPTH: usize = 30;
        let tol = 1e-13 * (self.b.norm() + self.c.norm() + self.d.norm());
        let mut stack = [(0.0f64, 0.0f64, 0.0f64, 0usize); DEPTH + 2];
        stack[0] = (ua, ub, self.arc(ua, ub), 0);
        let mut sp = 1;
        let mut acc = 0.0;
        while sp > 0 {
            sp -= 1;
            let (a, b, whole, depth) = stack[sp];
            let m = 0.5 * (a + b);
            let (left, right) = (self.arc(a, m), self.arc(m, b));
            if (left + right - whole).abs() <= tol || depth >= DEPTH || sp + 2 > stack.len() {
                acc += left + right;
            } else {
                stack[sp] = (m, b, right, depth + 1);
                stack[sp + 1] = (a, m, left, depth + 1);
                sp += 2;
            }
        }
        acc
    }
    /// Curvature |r'×r''|/|r'|³ at `u` (∞ where r' = 0).
    pub(super) fn curvature(&self, u: f64) -> f64 {
        let d1 = self.d1(u);
        let sp = d1.norm();
        if sp > 0.0 {
            d1.cross(&self.d2(u)).norm() / (sp * sp * sp)
        } else {
            f64::INFINITY
        }
    }

    /// Upper bounds of the curvature and of |t_z| (vertical part of the unit tangent) over
    /// `[ua, ub]`, and whether they are tight. Taylor expansions about the midpoint are
    /// exact for a cubic: r' is quadratic and r'×r'' is quadratic (its third derivative is
    /// r'''×r''' = 0), so the bounds hold for every u in the segment.
    pub(super) fn segment_bounds(&self, ua: f64, ub: f64) -> (f64, f64, bool) {
        let um = 0.5 * (ua + ub);
        let dl = 0.5 * (ub - ua);
        let d1 = self.d1(um);
        let d2 = self.d2(um);
        let d3 = self.d3();
        let sp_m = d1.norm();
        let sp_lb = sp_m - d2.norm() * dl - 0.5 * d3.norm() * dl * dl;
        let tight = sp_lb >= TIGHT_SPEED_FRACTION * sp_m && sp_m > 0.0;
        if sp_lb > 0.0 {
            let cross_ub = d1.cross(&d2).norm()
                + d1.cross(&d3).norm() * dl
                + 0.5 * d2.cross(&d3).norm() * dl * dl;
            let vz_ub = d1.z.abs() + d2.z.abs() * dl + 0.5 * d3.z.abs() * dl * dl;
            // A hair of inflation so that rounding never makes the bound undercut the value.
            let kappa = cross_ub / (sp_lb * sp_lb * sp_lb) * (1.0 + 1e-9);
            let tz = (vz_ub / sp_lb * (1.0 + 1e-9)).min(1.0);
            (kappa, tz, tight)
        } else {
            // Only a sliver of width ~2^-MAX_REFINE_DEPTH around a cusp ends here, and its
            // nodes get zero speed (CUSP_SPEED_FRACTION); the sampled curvature with a
            // margin stands in for the bound.
            let mut k: f64 = 0.0;
            for u in [ua, um, ub] {
                let ku = self.curvature(u);
                if ku.is_finite() {
                    k = k.max(ku);
                }
            }
            let k = (2.0 * k).max(0.0);
            (if k > 0.0 { k } else { f64::INFINITY }, 1.0, false)
        }
    }
}

/// `u` in `[ua, ub]` with arc length `s` from 0, given `S(ua) = sa`, `S(ub) = sb`:
/// Newton on `S(u) − s` (S' = |r'|), bisection when a step leaves the bracket.
/// `adaptive` selects the adaptive quadrature (for spans that may hold a cusp).
pub(super) fn invert_arc(
    cubic: &Cubic,
    ua: f64,
    sa: f64,
    ub: f64,
    sb: f64,
    s: f64,
    adaptive: bool,
) -> f64 {
    if !(sb > sa) {
        return ua;
    }
    let frac = ((s - sa) / (sb - sa)).clamp(0.0, 1.0);
    if frac.is_nan() {
        return ua;
    }
    let (mut lo, mut hi) = (ua, ub);
    let mut u = ua + frac * (ub - ua);
    let tol = 1e-13 * (1.0 + sb.abs());
    for _ in 0..30 {
        let f =
            sa + if adaptive {
                cubic.arc_adaptive(ua, u)
            } else {
                cubic.arc(ua, u)
            } - s;
        if f.abs() <= tol || !f.is_finite() {
            break;
        }
        if f > 0.0 {
            hi = u;
        } else {
            lo = u;
        }
        let dfdu = cubic.d1(u).norm();
        let mut un = u - f / dfdu;
        if !(un > lo && un < hi) {
            un = 0.5 * (lo + hi);
        }
        if un == u || hi - lo <= 1e-16 {
            break;
        }
        u = un;
    }
    u
}

/// Largest `w = v_next²` with `(w − c)/h ≤ sqrt(a² − (κ w)²)`, `c = v²`, `h = 2Δs`:
/// the larger root of `(1 + h²κ²) w² − 2 c w + c² − h² a² = 0`.
#[inline]
pub(super) fn accel_limit_sq(c: f64, h: f64, kappa: f64, a: f64) -> f64 {
    let hk2 = h * h * kappa * kappa;
    let disc = (a * a * (1.0 + hk2) - kappa * kappa * c * c).max(0.0);
    (c + h * disc.sqrt()) / (1.0 + hk2)
}

/// Hermite tangent magnitudes `(m0, m1)`, ft, for leaving along `dir0` at `v0` and
/// arriving along `dir1` at `v1` over a chord of `chord_ft` along `chord_dir`.
///
/// The base is the chord length (the usual choice: a circular arc is matched closely).
/// A fast start or end stretches its tangent to `chord · (1 + 3.5 v²/(a_max · chord))`,
/// at most 4 chords, so the path leaves room to turn (start radius ≈ m²/(6·chord) ≥ v²/a)
/// and, when the target is behind, to stop (the overshoot is ≈ 0.11–0.15 of m): then
/// the profile can start at the actual speed instead of clipping it. A start that turns
/// by more than 60° lifts the 4-chord cap (fully at 90°: `m0 ≈ chord + 3.5 v0²/a_max`,
/// an overshoot about the stopping distance `v0²/(2·a_max)`), so a re-plan into a sharp
/// turn at speed brakes before it turns (docs/safety.md; `replan_tests`). Where both
/// tangents point along the chord, their along-chord parts are scaled so that
/// `α² + β² ≤ 9` (Fritsch–Carlson), which keeps the path from overshooting the target.
pub(super) fn tangent_magnitudes(
    chord_dir: Vec3,
    dir0: Vec3,
    v0: f64,
    dir1: Vec3,
    v1: f64,
    a_max: f64,
    chord_ft: f64,
) -> (f64, f64) {
    let stretch = |v: f64| (1.0 + 3.5 * v * v / (a_max * chord_ft)).max(1.0);
    // A start that turns by more than 60° from its velocity lifts the 4-chord cap
    // (continuously: none left at 90°), so the path runs on ahead while it brakes.
    let turn = 2.0 * (0.5 - dir0.dot(&chord_dir)).max(0.0);
    let alpha = stretch(v0).min(4.0 + turn * stretch(v0));
    let beta = stretch(v1).min(4.0);
    let ac = alpha * dir0.dot(&chord_dir).max(0.0);
    let bc = beta * dir1.dot(&chord_dir).max(0.0);
    let r2 = ac * ac + bc * bc;
    let f = if r2 > 9.0 { 3.0 / r2.sqrt() } else { 1.0 };
    (alpha * f * chord_ft, beta * f * chord_ft)
}

/// The cubic Hermite path of a goto (SPEC §5) from `p0`, moving at `v0`, to `p1`,
/// arriving along the unit vector `d1` at `v_end`, and the start direction: along the
/// velocity, or toward the target below `hover_speed_ft_s`. The trajectory generator flies
/// this path and the planner checks it against the geofence ([`goto_path_leaves`]).
pub(super) fn goto_cubic(
    p0: Vec3,
    v0: &Vec3,
    p1: Vec3,
    d1: Vec3,
    v_end: f64,
    a_max: f64,
    hover_speed_ft_s: f64,
) -> (Cubic, Vec3) {
    let chord = p1 - p0;
    let chord_len = chord.norm();
    let start_speed = v0.norm();
    let dir0 = if start_speed > hover_speed_ft_s {
        v0 / start_speed
    } else {
        chord / chord_len
    };
    let (m0, m1) = tangent_magnitudes(
        chord / chord_len,
        dir0,
        start_speed,
        d1,
        v_end,
        a_max,
        chord_len,
    );
    (Cubic::hermite(p0, dir0 * m0, p1, d1 * m1), dir0)
}

/// Samples of the path a goto flies (see [`goto_cubic`]; the hover threshold is the
/// trajectory generator's default) per [`PATH_CHECK_SAMPLES`]: the first sample past the
/// start for which `outside` gives a reason, with that point. The planner's check of a
/// plan on its path, not only its waypoints (a corner's overshoot).
#[allow(clippy::too_many_arguments)]
pub fn goto_path_leaves(
    p0: Vec3,
    v0: &Vec3,
    p1: Vec3,
    d1: Vec3,
    v_end: f64,
    a_max: f64,
    mut outside: impl FnMut(&Vec3) -> Option<String>,
) -> Option<(Vec3, String)> {
    if !((p1 - p0).norm() > 0.0) {
        return None;
    }
    let thr = super::TrajectoryConfig::default().hover_speed_threshold_ft_s;
    let (cubic, _) = goto_cubic(p0, v0, p1, d1, v_end, a_max, thr);
    (1..=PATH_CHECK_SAMPLES).find_map(|i| {
        let q = cubic.pos(i as f64 / PATH_CHECK_SAMPLES as f64);
        outside(&q).map(|w| (q, w))
    })
}

/// Samples of a goto's path in the planner's geofence check (uniform in the spline
/// parameter; at the longest legs of the test missions, a sample every few feet).
pub const PATH_CHECK_SAMPLES: usize = 400;

/// Horizontal course of a tangent, its rate per unit u, or `None` where the tangent is
/// (nearly) vertical.
#[inline]
pub(super) fn course_of(d1: &Vec3, d2: &Vec3) -> Option<(f64, f64)> {
    let h2 = d1.x * d1.x + d1.y * d1.y;
    let n2 = h2 + d1.z * d1.z;
    if h2 > 0.0 && h2 >= MIN_HORIZONTAL_TANGENT * MIN_HORIZONTAL_TANGENT * n2 {
        Some((d1.y.atan2(d1.x), (d1.x * d2.y - d1.y * d2.x) / h2))
    } else {
        None
    }
}

/// The current goto's path and speed profile (buffers reserved once).
#[derive(Debug, Clone)]
pub(super) struct PathProfile {
    pub(super) cubic: Cubic,
    pub(super) length_ft: f64,
    /// Arc length at u = j / ARC_TABLE_SEGMENTS.
    pub(super) table_s: Vec<f64>,
    /// Grid: arc length, spline parameter, speed, time from the path start, per node.
    pub(super) s: Vec<f64>,
    pub(super) u: Vec<f64>,
    pub(super) v: Vec<f64>,
    pub(super) t: Vec<f64>,
    /// Speed cap per node (max speed, lateral and climb limits of the adjacent segments).
    pub(super) cap: Vec<f64>,
    /// Curvature and |t_z| upper bounds per segment (node i to i+1).
    pub(super) kappa_seg: Vec<f64>,
    pub(super) tz_seg: Vec<f64>,
    /// ∫ s dt and ∫∫ s dt² from the grid's start to each node (the jerk-limiting average).
    pub(super) ig: Vec<f64>,
    pub(super) i2g: Vec<f64>,
    /// Half-width T of the triangular average, s (0: the raw profile is flown).
    pub(super) smooth_t: f64,
    /// Motion before the grid (raw time σ ≤ T): `s = v0 σ + ½ a0 σ² − c`.
    pub(super) pre_v0: f64,
    pub(super) pre_a0: f64,
    pub(super) pre_c: f64,
}

/// One sample of the path at a time.
#[derive(Debug, Clone, Copy)]
pub(super) struct PathSample {
    pub(super) pos: Vec3,
    pub(super) vel: Vec3,
    /// Acceleration, NED ft/s² (along-track plus centripetal).
    pub(super) acc: Vec3,
    pub(super) course: Option<(f64, f64)>,
}

/// Curvature vector `d²r/ds²` of the cubic from `r'` and `r''` (zero where r' = 0).
#[inline]
pub(super) fn curvature_vector(d1: &Vec3, d2: &Vec3) -> Vec3 {
    let sp2 = d1.norm_squared();
    if sp2 > 1e-24 {
        (d2 - d1 * (d1.dot(d2) / sp2)) / sp2
    } else {
        Vec3::zeros()
    }
}

impl PathProfile {
    pub(super) fn with_capacity(n: usize) -> Self {
        PathProfile {
            cubic: Cubic {
                a: Vec3::zeros(),
                b: Vec3::zeros(),
                c: Vec3::zeros(),
                d: Vec3::zeros(),
            },
            length_ft: 0.0,
            table_s: Vec::with_capacity(ARC_TABLE_SEGMENTS + 1),
            s: Vec::with_capacity(n),
            u: Vec::with_capacity(n),
            v: Vec::with_capacity(n),
            t: Vec::with_capacity(n),
            cap: Vec::with_capacity(n),
            kappa_seg: Vec::with_capacity(n),
            tz_seg: Vec::with_capacity(n),
            ig: Vec::with_capacity(n),
            i2g: Vec::with_capacity(n),
            smooth_t: 0.0,
            pre_v0: 0.0,
            pre_a0: 0.0,
            pre_c: 0.0,
        }
    }

    pub(super) fn clear(&mut self) {
        self.table_s.clear();
        self.s.clear();
        self.u.clear();
        self.v.clear();
        self.t.clear();
        self.cap.clear();
        self.kappa_seg.clear();
        self.tz_seg.clear();
        self.ig.clear();
        self.i2g.clear();
        self.smooth_t = 0.0;
        self.length_ft = 0.0;
    }

    /// Arc-length table of `cubic`; returns the total length.
    pub(super) fn build_table(&mut self, cubic: Cubic) -> f64 {
        self.clear();
        self.cubic = cubic;
        let m = ARC_TABLE_SEGMENTS as f64;
        let mut acc = 0.0;
        self.table_s.push(0.0);
        for j in 0..ARC_TABLE_SEGMENTS {
            acc += cubic.arc_adaptive(j as f64 / m, (j + 1) as f64 / m);
            self.table_s.push(acc);
        }
        self.length_ft = acc;
        acc
    }

    /// Spline parameter at arc length `s` (table + Newton).
    pub(super) fn u_of_s(&self, s: f64) -> f64 {
        let tab = &self.table_s;
        let n = tab.len();
        if n < 2 {
            return 0.0;
        }
        if !(s > 0.0) {
            return 0.0;
        }
        if s >= tab[n - 1] {
            return 1.0;
        }
        let (mut lo, mut hi) = (0, n - 1);
        while hi - lo > 1 {
            let mid = (lo + hi) / 2;
            if tab[mid] <= s {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        let m = (n - 1) as f64;
        invert_arc(
            &self.cubic,
            lo as f64 / m,
            tab[lo],
            hi as f64 / m,
            tab[hi],
            s,
            true,
        )
    }

    /// Append the grid segment ending at (ub, sb) to the grid, bisecting it in u while its
    /// curvature bound is loose and room remains (`reserve` nodes are kept for later).
    pub(super) fn push_refined(
        &mut self,
        ua: f64,
        sa: f64,
        ub: f64,
        sb: f64,
        reserve: usize,
        max_points: usize,
    ) {
        let mut stack = [(0.0f64, 0.0f64, 0.0f64, 0.0f64, 0usize); MAX_REFINE_DEPTH + 2];
        let mut sp = 0usize;
        stack[sp] = (ua, sa, ub, sb, 0);
        sp += 1;
        while sp > 0 {
            sp -= 1;
            let (a, s_a, b, s_b, depth) = stack[sp];
            let (kappa, tz, tight) = self.cubic.segment_bounds(a, b);
            let room = self.s.len() + sp + 2 + reserve < max_points;
            if !tight && depth < MAX_REFINE_DEPTH && room && sp + 2 <= stack.len() {
                let m = 0.5 * (a + b);
                let s_m = s_a + self.cubic.arc_adaptive(a, m);
                // Right half below the left one: the left half is emitted first.
                stack[sp] = (m, s_m, b, s_b, depth + 1);
                stack[sp + 1] = (a, s_a, m, s_m, depth + 1);
                sp += 2;
            } else {
                // Rounding must not make the grid run backwards.
                let s_last = self.s.last().copied().unwrap_or(0.0);
                self.kappa_seg.push(kappa);
                self.tz_seg.push(tz);
                self.s.push(s_b.max(s_last));
                self.u.push(b);
            }
        }
    }

    /// Grid, caps, forward–backward pass and times. Returns the path duration.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn build_profile(
        &mut self,
        s_start: f64,
        spacing_ft: f64,
        max_points: usize,
        v_start: f64,
        v_end: f64,
        v_cap: f64,
        a_max: f64,
        climb_max: Option<f64>,
    ) -> Result<f64> {
        let length = self.length_ft;
        let max_base = (max_points / 2).max(16);
        // With s_start = 0 this is the grid of the raw profile, bit for bit.
        let span = length - s_start;
        let n_base = ((span / spacing_ft).ceil() as usize).clamp(16, max_base);
        let u_start = self.u_of_s(s_start);
        self.s.push(s_start);
        self.u.push(u_start);
        let (mut ua, mut sa) = (u_start, s_start);
        for i in 1..=n_base {
            let (sb, ub) = if i == n_base {
                (length, 1.0)
            } else {
                let sb = s_start + span * i as f64 / n_base as f64;
                (sb, self.u_of_s(sb))
            };
            self.push_refined(ua, sa, ub, sb, n_base - i, max_points);
            ua = ub;
            sa = sb;
        }
        let n = self.s.len();
        let nseg = n - 1;
        let cusp_speed =
            CUSP_SPEED_FRACTION * (self.cubic.b.norm() + self.cubic.c.norm() + self.cubic.d.norm());
        // Node caps from the adjacent segments. A start above the speed cap (a re-plan
        // from a speed over the new section's limit) lifts the speed cap to the envelope
        // that comes down from the start speed at a_max, so the profile starts at the
        // actual speed and slows instead of stepping down (SPEC §5); the curvature and
        // climb caps stay.
        let fast_start = v_start > v_cap && v_start.is_finite();
        for i in 0..n {
            let mut c = v_cap;
            if fast_start {
                let env2 = v_start * v_start - 2.0 * a_max * (self.s[i] - self.s[0]);
                if env2 > v_cap * v_cap {
                    c = env2.sqrt();
                }
            }
            for j in [i.wrapping_sub(1), i] {
                if j < nseg {
                    let k = self.kappa_seg[j];
                    if k.is_infinite() {
                        c = 0.0;
                    } else if k > 0.0 {
                        c = c.min((a_max / k).sqrt());
                    }
                    if let Some(climb) = climb_max {
                        let tz = self.tz_seg[j];
                        if tz > 0.0 {
                            c = c.min(climb / tz);
                        }
                    }
                }
            }
            if self.cubic.d1(self.u[i]).norm() < cusp_speed {
                c = 0.0;
            }
            self.cap.push(c.max(0.0));
        }
        // Forward pass (acceleration limits), then backward (deceleration limits). A segment
        // is either accelerating (kept by the forward pass, only relaxed by the backward
        // one) or decelerating (set by the backward pass), so both limits hold at the end.
        self.v.push(v_start.min(self.cap[0]).max(0.0));
        for i in 0..nseg {
            let h = 2.0 * (self.s[i + 1] - self.s[i]);
            let vi = self.v[i];
            let w = accel_limit_sq(vi * vi, h, self.kappa_seg[i], a_max);
            self.v.push(self.cap[i + 1].min(w.max(0.0).sqrt()));
        }
        self.v[nseg] = self.v[nseg].min(v_end.max(0.0));
        for i in (0..nseg).rev() {
            let h = 2.0 * (self.s[i + 1] - self.s[i]);
            let vn = self.v[i + 1];
            let w = accel_limit_sq(vn * vn, h, self.kappa_seg[i], a_max);
            self.v[i] = self.v[i].min(w.max(0.0).sqrt());
        }
        // Constant acceleration between nodes: Δt = 2Δs / (v_i + v_{i+1}).
        self.t.push(0.0);
        let mut t = 0.0;
        for i in 0..nseg {
            let h = 2.0 * (self.s[i + 1] - self.s[i]);
            if h > 0.0 {
                let vsum = self.v[i] + self.v[i + 1];
                if !(vsum > 0.0) && h <= 2.0 * CUSP_SLIVER_FT {
                    // A sliver at a cusp: crossed in no time (position steps ≤ 1e-6 ft).
                    self.t.push(t);
                    continue;
                }
                if !(vsum > 0.0) {
                    return Err(AmtcError::Infeasible(format!(
                        "speed profile stops at s = {:.3} ft of a {:.3} ft path",
                        self.s[i], length
                    )));
                }
                t += h / vsum;
            }
            self.t.push(t);
        }
        if !(t.is_finite() && t > 0.0) {
            return Err(AmtcError::Infeasible(format!(
                "path duration {t} s is not finite and positive"
            )));
        }
        // Prefix integrals of s(t) over the grid (constant acceleration per segment).
        let (mut i1, mut i2) = (0.0, 0.0);
        self.ig.push(0.0);
        self.i2g.push(0.0);
        for i in 0..nseg {
            let d = self.t[i + 1] - self.t[i];
            let (s0, v0) = (self.s[i], self.v[i]);
            let a = self.seg_accel(i);
            i2 += i1 * d + s0 * d * d / 2.0 + v0 * d * d * d / 6.0 + a * d * d * d * d / 24.0;
            i1 += s0 * d + v0 * d * d / 2.0 + a * d * d * d / 6.0;
            self.ig.push(i1);
            self.i2g.push(i2);
        }
        Ok(t)
    }

    /// Constant acceleration of grid segment i, ft/s².
    #[inline]
    pub(super) fn seg_accel(&self, i: usize) -> f64 {
        let ds = self.s[i + 1] - self.s[i];
        if ds > 0.0 {
            (self.v[i + 1] * self.v[i + 1] - self.v[i] * self.v[i]) / (2.0 * ds)
        } else {
            0.0
        }
    }

    /// Grid segment holding grid time t (index of its first node), t within [0, D].
    #[inline]
    pub(super) fn seg_at(&self, t: f64, n: usize) -> usize {
        let (mut lo, mut hi) = (0, n - 1);
        while hi - lo > 1 {
            let mid = (lo + hi) / 2;
            if self.t[mid] <= t {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        lo
    }

    /// Raw profile at raw time σ (the pre-motion for σ ≤ T, then the grid from σ = T, then
    /// constant speed): `(s, v, ∫s, ∫∫s)`, the integrals from σ = 0 (polynomial pieces).
    pub(super) fn raw(&self, sigma: f64) -> (f64, f64, f64, f64) {
        let tt = self.smooth_t;
        let (v0, a0, c) = (self.pre_v0, self.pre_a0, self.pre_c);
        let pre = |x: f64| {
            (
                v0 * x + 0.5 * a0 * x * x - c,
                v0 + a0 * x,
                v0 * x * x / 2.0 + a0 * x * x * x / 6.0 - c * x,
                v0 * x * x * x / 6.0 + a0 * x * x * x * x / 24.0 - c * x * x / 2.0,
            )
        };
        let n = self
            .t
            .len()
            .min(self.s.len())
            .min(self.v.len())
            .min(self.ig.len())
            .min(self.i2g.len());
        if !(sigma > tt) || n < 2 {
            return pre(sigma);
        }
        let (s_t, _, i_t, i2_t) = pre(tt);
        let t = sigma - tt;
        let dur = self.t[n - 1];
        let (s, v, ig, i2g) = if t >= dur {
            let d = t - dur;
            let (l, ve) = (self.s[n - 1], self.v[n - 1]);
            let (g1, g2) = (self.ig[n - 1], self.i2g[n - 1]);
            (
                l + ve * d,
                ve,
                g1 + l * d + ve * d * d / 2.0,
                g2 + g1 * d + l * d * d / 2.0 + ve * d * d * d / 6.0,
            )
        } else {
            let i = self.seg_at(t, n);
            let d = (t - self.t[i]).max(0.0);
            let a = self.seg_accel(i);
            let (s0, v0) = (self.s[i], self.v[i]);
            let (g1, g2) = (self.ig[i], self.i2g[i]);
            (
                s0 + v0 * d + 0.5 * a * d * d,
                v0 + a * d,
                g1 + s0 * d + v0 * d * d / 2.0 + a * d * d * d / 6.0,
                g2 + g1 * d + s0 * d * d / 2.0 + v0 * d * d * d / 6.0 + a * d * d * d * d / 24.0,
            )
        };
        // The grid's s starts at s(T); its integrals restart at σ = T.
        let _ = s_t;
        (s, v, i_t + ig, i2_t + i_t * t + i2g)
    }

    /// The jerk-limited path at plan time τ: the raw profile averaged by the triangle of
    /// half-width T, `s̃ = (I₂(τ+T) − 2I₂(τ) + I₂(τ−T))/T²`, `ṽ`, `ã` likewise from ∫s and s.
    pub(super) fn sample_smoothed(&self, tau: f64) -> PathSample {
        let tt = self.smooth_t;
        let inv = 1.0 / (tt * tt);
        let (sp, vp, ip, i2p) = self.raw(tau + tt);
        let (s0, _v0, i0, i20) = self.raw(tau);
        let (sm, vm, im, i2m) = self.raw(tau - tt);
        let _ = (vp, vm);
        let s = (i2p - 2.0 * i20 + i2m) * inv;
        let v = ((ip - 2.0 * i0 + im) * inv).max(0.0);
        let a = (sp - 2.0 * s0 + sm) * inv;
        let l = self.length_ft;
        let (pos, tangent, kvec, course) = if s < 0.0 || s > l {
            let (u, base) = if s < 0.0 { (0.0, s) } else { (1.0, s - l) };
            let d1 = self.cubic.d1(u);
            let t = d1 / d1.norm().max(1e-300);
            let c = course_of(&d1, &Vec3::zeros());
            (self.cubic.pos(u) + t * base, t, Vec3::zeros(), c)
        } else {
            let u = self.u_of_s(s);
            let d1 = self.cubic.d1(u);
            let d2 = self.cubic.d2(u);
            let sp1 = d1.norm();
            let t = if sp1 > 1e-12 { d1 / sp1 } else { Vec3::zeros() };
            let c = course_of(&d1, &d2)
                .map(|(c, rate_u)| (c, if sp1 > 0.0 { rate_u * v / sp1 } else { 0.0 }));
            (self.cubic.pos(u), t, curvature_vector(&d1, &d2), c)
        };
        PathSample {
            pos,
            vel: tangent * v,
            acc: tangent * a + kvec * (v * v),
            course,
        }
    }

    /// Duration of the path, s.
    #[cfg(test)]
    pub(super) fn duration_s(&self) -> f64 {
        self.t.last().copied().unwrap_or(0.0)
    }

    /// The path at time `tau` from its start (clamped to [0, duration]).
    pub(super) fn sample(&self, tau: f64) -> PathSample {
        let n = self
            .t
            .len()
            .min(self.s.len())
            .min(self.u.len())
            .min(self.v.len());
        if n < 2 {
            let p = self.cubic.pos(0.0);
            return PathSample {
                pos: p,
                vel: Vec3::zeros(),
                acc: Vec3::zeros(),
                course: None,
            };
        }
        let (mut lo, mut hi) = (0, n - 1);
        while hi - lo > 1 {
            let mid = (lo + hi) / 2;
            if self.t[mid] <= tau {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        let (s0, s1, v0, v1) = (self.s[lo], self.s[hi], self.v[lo], self.v[hi]);
        // min/max rather than clamp: clamp panics on inverted bounds.
        let dt = (tau - self.t[lo])
            .max(0.0)
            .min((self.t[hi] - self.t[lo]).max(0.0));
        let ds = s1 - s0;
        let (s, v, acc_s) = if ds > 0.0 {
            let acc = (v1 * v1 - v0 * v0) / (2.0 * ds);
            let s = (s0 + v0 * dt + 0.5 * acc * dt * dt).max(s0).min(s1);
            let v = (v0 + acc * dt).max(v0.min(v1)).min(v0.max(v1));
            (s, v, acc)
        } else {
            (s0, v0, 0.0)
        };
        let u = invert_arc(&self.cubic, self.u[lo], s0, self.u[hi], s1, s, false);
        let d1 = self.cubic.d1(u);
        let d2 = self.cubic.d2(u);
        let sp = d1.norm();
        // At an exact cusp r' = 0 and the tangent is the limit of r'', which is where v = 0.
        let tangent = if sp > 1e-12 {
            d1 / sp
        } else {
            let n2 = d2.norm();
            if n2 > 0.0 {
                d2 / n2
            } else {
                Vec3::zeros()
            }
        };
        let course = course_of(&d1, &d2)
            .map(|(c, rate_u)| (c, if sp > 0.0 { rate_u * v / sp } else { 0.0 }));
        PathSample {
            pos: self.cubic.pos(u),
            vel: tangent * v,
            acc: tangent * acc_s + curvature_vector(&d1, &d2) * (v * v),
            course,
        }
    }
}
