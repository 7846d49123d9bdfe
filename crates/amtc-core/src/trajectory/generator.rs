//! Trajectory generator: the mid level of SPEC §5 (task → set points `x_d(k)`, preview
//! `x_d(k..k+N)`).
//!
//! A goto builds a cubic Hermite path from the actual position to the target, leaving along
//! the actual velocity (toward the target when hovering), arriving along the target
//! flight-path direction, parameterized by arc length (Gauss–Legendre per spline-parameter
//! segment, s → u by a table and safeguarded Newton). The speed profile is the exact
//! forward–backward pass over an arc-length grid under `v²κ ≤ a_max`,
//! `|dv/dt| ≤ sqrt(a_max² − (v²κ)²)`, `v ≤ v_max` and `|v t_z| ≤ climb_max`, with the
//! curvature of each grid segment bounded from above over the whole segment (not only at
//! the nodes), so every sampled set point honours the limits, not only the grid points.
//! Heading: a zero-rate cubic (smoothstep) from the actual heading to the target, the short
//! way round; coordinated mode adds it, as an offset, to the path's course. Roll, pitch and
//! rotor speed come from a speed-indexed [`TrimSchedule`]. After the path (and with no
//! task), set points are extrapolated at constant velocity and heading, so a hover stays a
//! hover and the set point never jumps when a task ends.
//!
//! `step` and `preview` allocate nothing and never panic; `start_task` reuses buffers
//! reserved at construction.

// `!(x > y)` is deliberate throughout: NaN must fail every range check.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use crate::angles::{angle_diff, wrap_pi};
use crate::error::{in_range, positive, AmtcError, Result};
use crate::mission::task::{FailureReason, HeadingMode, Task, TaskKind, TaskStatus};
use crate::state::{all_finite, ix, State, Vec3};
use crate::units::{G_FT_S2, RAD_PER_DEG};
use serde::{Deserialize, Serialize};

/// Number of uniform spline-parameter segments of the arc-length table.
const ARC_TABLE_SEGMENTS: usize = 512;
/// Five-point Gauss–Legendre abscissae on [−1, 1].
const GL_X: [f64; 5] = [
    0.0,
    -0.538_469_310_105_683_1,
    0.538_469_310_105_683_1,
    -0.906_179_845_938_664,
    0.906_179_845_938_664,
];
/// Five-point Gauss–Legendre weights.
const GL_W: [f64; 5] = [
    0.568_888_888_888_888_9,
    0.478_628_670_499_366_5,
    0.478_628_670_499_366_5,
    0.236_926_885_056_189_1,
    0.236_926_885_056_189_1,
];
/// Bisection depth limit when refining a grid segment whose curvature bound is loose.
const MAX_REFINE_DEPTH: usize = 24;
/// A segment's curvature bound is accepted when the guaranteed lower bound of |r'| over
/// the segment is at least this fraction of |r'| at its midpoint.
const TIGHT_SPEED_FRACTION: f64 = 0.9;
/// A node where |r'| is below this fraction of the path's coefficient scale is at a cusp
/// (r' = 0 up to rounding, curvature meaningless): the speed there is zero.
const CUSP_SPEED_FRACTION: f64 = 1e-5;
/// Longest grid segment that may be crossed at zero speed in zero time (the sliver
/// around a cusp, where both nodes have zero speed), ft.
const CUSP_SLIVER_FT: f64 = 1e-6;
/// The course is defined where the horizontal part of the unit tangent is at least this.
const MIN_HORIZONTAL_TANGENT: f64 = 0.05;
/// Half-step of the central difference that gives the attitude-rate feed-forward, s.
const FF_DIFF_S: f64 = 1e-3;

// ---------------------------------------------------------------------------------------
// Trim schedule
// ---------------------------------------------------------------------------------------

/// Speed-indexed trim attitude and rotor speed (from the trim of each mode), linearly
/// interpolated and clamped at the ends.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "TrimScheduleData")]
pub struct TrimSchedule {
    speeds_ft_s: Vec<f64>,
    roll_rad: Vec<f64>,
    pitch_rad: Vec<f64>,
    rpm: Vec<f64>,
}

/// Unvalidated form of [`TrimSchedule`] for deserialization.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct TrimScheduleData {
    speeds_ft_s: Vec<f64>,
    roll_rad: Vec<f64>,
    pitch_rad: Vec<f64>,
    rpm: Vec<f64>,
}

impl TryFrom<TrimScheduleData> for TrimSchedule {
    type Error = AmtcError;
    fn try_from(d: TrimScheduleData) -> Result<Self> {
        TrimSchedule::new(d.speeds_ft_s, d.roll_rad, d.pitch_rad, d.rpm)
    }
}

impl TrimSchedule {
    /// A schedule from the trims of the modes: speed (ft/s, strictly ascending, ≥ 0) →
    /// roll (rad), pitch (rad), rotor speed (rpm).
    ///
    /// # Errors
    /// [`AmtcError::Config`] if the table is empty, the lengths differ, a value is not
    /// finite, a speed is negative, the speeds are not strictly ascending or an rpm is not
    /// positive.
    pub fn new(
        speeds_ft_s: Vec<f64>,
        roll_rad: Vec<f64>,
        pitch_rad: Vec<f64>,
        rpm: Vec<f64>,
    ) -> Result<Self> {
        const SRC: &str = "trim_schedule";
        let n = speeds_ft_s.len();
        if n == 0 {
            return Err(AmtcError::config(
                SRC,
                "speeds_ft_s",
                "[]",
                "needs at least one trim",
            ));
        }
        for (name, len) in [
            ("roll_rad", roll_rad.len()),
            ("pitch_rad", pitch_rad.len()),
            ("rpm", rpm.len()),
        ] {
            if len != n {
                return Err(AmtcError::config(
                    SRC,
                    name,
                    format!("{len} entries"),
                    format!("must have as many entries as speeds_ft_s ({n})"),
                ));
            }
        }
        for i in 0..n {
            let s = speeds_ft_s[i];
            if !(s >= 0.0 && s.is_finite()) {
                return Err(AmtcError::config(
                    SRC,
                    format!("speeds_ft_s[{i}]"),
                    s,
                    "must be finite and ≥ 0",
                ));
            }
            if i > 0 && !(s > speeds_ft_s[i - 1]) {
                return Err(AmtcError::config(
                    SRC,
                    format!("speeds_ft_s[{i}]"),
                    s,
                    "speeds must be strictly ascending",
                ));
            }
            if !roll_rad[i].is_finite() {
                return Err(AmtcError::config(
                    SRC,
                    format!("roll_rad[{i}]"),
                    roll_rad[i],
                    "must be finite",
                ));
            }
            if !pitch_rad[i].is_finite() {
                return Err(AmtcError::config(
                    SRC,
                    format!("pitch_rad[{i}]"),
                    pitch_rad[i],
                    "must be finite",
                ));
            }
            if !positive(rpm[i]) {
                return Err(AmtcError::config(
                    SRC,
                    format!("rpm[{i}]"),
                    rpm[i],
                    "must be finite and > 0",
                ));
            }
        }
        Ok(TrimSchedule {
            speeds_ft_s,
            roll_rad,
            pitch_rad,
            rpm,
        })
    }

    /// `(roll_rad, pitch_rad, rpm)` at `speed_ft_s`, interpolated linearly, clamped at the
    /// ends (a NaN speed gives the first entry).
    pub fn at(&self, speed_ft_s: f64) -> (f64, f64, f64) {
        let s = &self.speeds_ft_s;
        let n = s
            .len()
            .min(self.roll_rad.len())
            .min(self.pitch_rad.len())
            .min(self.rpm.len());
        if n == 0 {
            return (0.0, 0.0, 0.0);
        }
        let entry = |i: usize| (self.roll_rad[i], self.pitch_rad[i], self.rpm[i]);
        if !(speed_ft_s > s[0]) {
            return entry(0);
        }
        if speed_ft_s >= s[n - 1] {
            return entry(n - 1);
        }
        // s[lo] < speed < s[hi] is kept by the bisection.
        let (mut lo, mut hi) = (0, n - 1);
        while hi - lo > 1 {
            let mid = (lo + hi) / 2;
            if s[mid] <= speed_ft_s {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        let w = (speed_ft_s - s[lo]) / (s[hi] - s[lo]);
        let (r0, p0, n0) = entry(lo);
        let (r1, p1, n1) = entry(hi);
        (r0 + w * (r1 - r0), p0 + w * (p1 - p0), n0 + w * (n1 - n0))
    }

    /// The speeds of the table, ft/s.
    pub fn speeds_ft_s(&self) -> &[f64] {
        &self.speeds_ft_s
    }
}

// ---------------------------------------------------------------------------------------
// Configuration
// ---------------------------------------------------------------------------------------

/// Tolerances and numerics of the trajectory generator.
///
/// Defaults: 5 ft position, 2 ft/s speed and 5° heading at the end of a task are what a
/// well-tuned LQR on an RMax-class vehicle holds in light turbulence; 10 s settle time is
/// a few closed-loop time constants of the position loop; 20°/s is a gentle yaw rate for
/// the vehicle (well inside its tail-rotor authority).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrajectoryConfig {
    /// 3D position tolerance at the end of a task, ft.
    pub pos_tol_ft: f64,
    /// Speed tolerance (|‖v‖ − ‖v_d‖|) at the end of a task, ft/s.
    pub speed_tol_ft_s: f64,
    /// Heading tolerance at the end of a task, deg.
    pub heading_tol_deg: f64,
    /// After the path or duration is over, how long to wait for the vehicle to come
    /// within tolerance before reporting failure, s.
    pub settle_timeout_s: f64,
    /// Below this speed the vehicle counts as hovering: a goto then leaves toward the
    /// target instead of along the velocity, ft/s.
    pub hover_speed_threshold_ft_s: f64,
    /// Peak yaw rate of a heading spline, deg/s (sets the turn time of a hover; a goto's
    /// heading spline lasts at least as long as this rate needs).
    pub max_yaw_rate_deg_s: f64,
    /// Arc-length spacing of the speed-profile grid, ft.
    pub grid_spacing_ft: f64,
    /// Capacity of the speed-profile grid (uniform points plus refinement near high
    /// curvature). The uniform part uses at most half of it, so a path longer than
    /// `grid_spacing_ft · max_grid_points / 2` gets a coarser uniform spacing.
    pub max_grid_points: usize,
    /// A goto whose target is closer than this to the start is a zero-length path: the
    /// set point jumps to the target and the completion check starts at once, ft.
    pub min_path_length_ft: f64,
    /// Jerk limit of the speed profile (SPEC §5): the forward–backward profile is averaged
    /// in time by a triangular kernel of this half-width, s (0: off, the raw profile with
    /// piecewise-constant acceleration). With it the set point's acceleration is
    /// continuous, jerk ≤ 2·a_max/T, and a new path starts from the actual velocity and the
    /// previous set point's acceleration (see docs/tracking.md).
    pub jerk_window_s: f64,
    /// Add the tilt the set point's acceleration needs to the trim roll and pitch
    /// (`Δθ = −atan(a_fwd/g)`, `Δφ = atan(a_right/g)` in the heading frame), with roll and
    /// pitch rates differentiated along the profile (false: trim attitude, zero rates).
    pub attitude_feedforward: bool,
}

impl Default for TrajectoryConfig {
    fn default() -> Self {
        TrajectoryConfig {
            pos_tol_ft: 5.0,
            speed_tol_ft_s: 2.0,
            heading_tol_deg: 5.0,
            settle_timeout_s: 10.0,
            hover_speed_threshold_ft_s: 0.5,
            max_yaw_rate_deg_s: 20.0,
            grid_spacing_ft: 0.5,
            max_grid_points: 8192,
            min_path_length_ft: 0.01,
            jerk_window_s: 0.0,
            attitude_feedforward: false,
        }
    }
}

impl TrajectoryConfig {
    /// Check every field.
    ///
    /// # Errors
    /// [`AmtcError::Config`] naming the first field that is out of range (NaN fails).
    pub fn validate(&self) -> Result<()> {
        const SRC: &str = "trajectory";
        let pos = [
            ("pos_tol_ft", self.pos_tol_ft),
            ("speed_tol_ft_s", self.speed_tol_ft_s),
            ("heading_tol_deg", self.heading_tol_deg),
            ("max_yaw_rate_deg_s", self.max_yaw_rate_deg_s),
            ("grid_spacing_ft", self.grid_spacing_ft),
            ("min_path_length_ft", self.min_path_length_ft),
        ];
        for (name, v) in pos {
            if !positive(v) {
                return Err(AmtcError::config(SRC, name, v, "must be finite and > 0"));
            }
        }
        if !(self.settle_timeout_s >= 0.0 && self.settle_timeout_s.is_finite()) {
            return Err(AmtcError::config(
                SRC,
                "settle_timeout_s",
                self.settle_timeout_s,
                "must be finite and ≥ 0",
            ));
        }
        if !in_range(self.hover_speed_threshold_ft_s, 0.0, 1e3) {
            return Err(AmtcError::config(
                SRC,
                "hover_speed_threshold_ft_s",
                self.hover_speed_threshold_ft_s,
                "must be in [0, 1000]",
            ));
        }
        if !(self.heading_tol_deg <= 180.0) {
            return Err(AmtcError::config(
                SRC,
                "heading_tol_deg",
                self.heading_tol_deg,
                "must be ≤ 180",
            ));
        }
        if !in_range(self.jerk_window_s, 0.0, 10.0) {
            return Err(AmtcError::config(
                SRC,
                "jerk_window_s",
                self.jerk_window_s,
                "must be in [0, 10]",
            ));
        }
        if !(64..=1 << 20).contains(&self.max_grid_points) {
            return Err(AmtcError::config(
                SRC,
                "max_grid_points",
                self.max_grid_points,
                "must be in [64, 1048576]",
            ));
        }
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------
// Path geometry
// ---------------------------------------------------------------------------------------

/// A cubic `r(u) = a + b u + c u² + d u³`, u ∈ [0, 1].
#[derive(Debug, Clone, Copy, PartialEq)]
struct Cubic {
    a: Vec3,
    b: Vec3,
    c: Vec3,
    d: Vec3,
}

impl Cubic {
    /// Hermite cubic through `p0` (tangent `m0`) and `p1` (tangent `m1`).
    fn hermite(p0: Vec3, m0: Vec3, p1: Vec3, m1: Vec3) -> Self {
        Cubic {
            a: p0,
            b: m0,
            c: 3.0 * (p1 - p0) - 2.0 * m0 - m1,
            d: 2.0 * (p0 - p1) + m0 + m1,
        }
    }
    #[inline]
    fn pos(&self, u: f64) -> Vec3 {
        self.a + (self.b + (self.c + self.d * u) * u) * u
    }
    #[inline]
    fn d1(&self, u: f64) -> Vec3 {
        self.b + (2.0 * self.c + 3.0 * u * self.d) * u
    }
    #[inline]
    fn d2(&self, u: f64) -> Vec3 {
        2.0 * self.c + 6.0 * u * self.d
    }
    #[inline]
    fn d3(&self) -> Vec3 {
        6.0 * self.d
    }
    /// Arc length between `ua` and `ub` by 5-point Gauss–Legendre.
    #[inline]
    fn arc(&self, ua: f64, ub: f64) -> f64 {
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
    fn arc_adaptive(&self, ua: f64, ub: f64) -> f64 {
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
    fn curvature(&self, u: f64) -> f64 {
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
    fn segment_bounds(&self, ua: f64, ub: f64) -> (f64, f64, bool) {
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
fn invert_arc(cubic: &Cubic, ua: f64, sa: f64, ub: f64, sb: f64, s: f64, adaptive: bool) -> f64 {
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
fn accel_limit_sq(c: f64, h: f64, kappa: f64, a: f64) -> f64 {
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
/// the profile can usually start at the actual speed instead of clipping it. Where both
/// tangents point along the chord, their along-chord parts are scaled so that
/// `α² + β² ≤ 9` (Fritsch–Carlson), which keeps the path from overshooting the target.
fn tangent_magnitudes(
    chord_dir: Vec3,
    dir0: Vec3,
    v0: f64,
    dir1: Vec3,
    v1: f64,
    a_max: f64,
    chord_ft: f64,
) -> (f64, f64) {
    let stretch = |v: f64| (1.0 + 3.5 * v * v / (a_max * chord_ft)).clamp(1.0, 4.0);
    let (alpha, beta) = (stretch(v0), stretch(v1));
    let ac = alpha * dir0.dot(&chord_dir).max(0.0);
    let bc = beta * dir1.dot(&chord_dir).max(0.0);
    let r2 = ac * ac + bc * bc;
    let f = if r2 > 9.0 { 3.0 / r2.sqrt() } else { 1.0 };
    (alpha * f * chord_ft, beta * f * chord_ft)
}

/// Horizontal course of a tangent, its rate per unit u, or `None` where the tangent is
/// (nearly) vertical.
#[inline]
fn course_of(d1: &Vec3, d2: &Vec3) -> Option<(f64, f64)> {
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
struct PathProfile {
    cubic: Cubic,
    length_ft: f64,
    /// Arc length at u = j / ARC_TABLE_SEGMENTS.
    table_s: Vec<f64>,
    /// Grid: arc length, spline parameter, speed, time from the path start, per node.
    s: Vec<f64>,
    u: Vec<f64>,
    v: Vec<f64>,
    t: Vec<f64>,
    /// Speed cap per node (max speed, lateral and climb limits of the adjacent segments).
    cap: Vec<f64>,
    /// Curvature and |t_z| upper bounds per segment (node i to i+1).
    kappa_seg: Vec<f64>,
    tz_seg: Vec<f64>,
    /// ∫ s dt and ∫∫ s dt² from the grid's start to each node (the jerk-limiting average).
    ig: Vec<f64>,
    i2g: Vec<f64>,
    /// Half-width T of the triangular average, s (0: the raw profile is flown).
    smooth_t: f64,
    /// Motion before the grid (raw time σ ≤ T): `s = v0 σ + ½ a0 σ² − c`.
    pre_v0: f64,
    pre_a0: f64,
    pre_c: f64,
}

/// One sample of the path at a time.
#[derive(Debug, Clone, Copy)]
struct PathSample {
    pos: Vec3,
    vel: Vec3,
    /// Acceleration, NED ft/s² (along-track plus centripetal).
    acc: Vec3,
    course: Option<(f64, f64)>,
}

/// Curvature vector `d²r/ds²` of the cubic from `r'` and `r''` (zero where r' = 0).
#[inline]
fn curvature_vector(d1: &Vec3, d2: &Vec3) -> Vec3 {
    let sp2 = d1.norm_squared();
    if sp2 > 1e-24 {
        (d2 - d1 * (d1.dot(d2) / sp2)) / sp2
    } else {
        Vec3::zeros()
    }
}

impl PathProfile {
    fn with_capacity(n: usize) -> Self {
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

    fn clear(&mut self) {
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
    fn build_table(&mut self, cubic: Cubic) -> f64 {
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
    fn u_of_s(&self, s: f64) -> f64 {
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
    fn push_refined(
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
    fn build_profile(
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
        // Node caps from the adjacent segments.
        for i in 0..n {
            let mut c = v_cap;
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
    fn seg_accel(&self, i: usize) -> f64 {
        let ds = self.s[i + 1] - self.s[i];
        if ds > 0.0 {
            (self.v[i + 1] * self.v[i + 1] - self.v[i] * self.v[i]) / (2.0 * ds)
        } else {
            0.0
        }
    }

    /// Grid segment holding grid time t (index of its first node), t within [0, D].
    #[inline]
    fn seg_at(&self, t: f64, n: usize) -> usize {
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
    fn raw(&self, sigma: f64) -> (f64, f64, f64, f64) {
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
    fn sample_smoothed(&self, tau: f64) -> PathSample {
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
    fn duration_s(&self) -> f64 {
        self.t.last().copied().unwrap_or(0.0)
    }

    /// The path at time `tau` from its start (clamped to [0, duration]).
    fn sample(&self, tau: f64) -> PathSample {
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

// ---------------------------------------------------------------------------------------
// Plan: what the set point is as a function of time
// ---------------------------------------------------------------------------------------

/// Heading (absolute mode) or offset from the course (coordinated mode):
/// `start + delta · (3σ² − 2σ³)`, `σ = τ / duration` clamped to [0, 1] (zero rate at both
/// ends, so a heading change never starts with a step in yaw rate).
#[derive(Debug, Clone, Copy, PartialEq)]
struct HeadingPlan {
    mode: HeadingMode,
    start_rad: f64,
    delta_rad: f64,
    duration_s: f64,
    /// Course used where the path is (nearly) vertical and has none.
    course_fallback_rad: f64,
}

impl HeadingPlan {
    fn constant(psi: f64) -> Self {
        HeadingPlan {
            mode: HeadingMode::Absolute,
            start_rad: psi,
            delta_rad: 0.0,
            duration_s: 0.0,
            course_fallback_rad: psi,
        }
    }
    #[inline]
    fn value_rate(&self, tau: f64) -> (f64, f64) {
        if !(self.duration_s > 0.0) || self.delta_rad == 0.0 {
            return (self.start_rad + self.delta_rad, 0.0);
        }
        let sg = (tau / self.duration_s).clamp(0.0, 1.0);
        let h = sg * sg * (3.0 - 2.0 * sg);
        let dh = 6.0 * sg * (1.0 - sg) / self.duration_s;
        (self.start_rad + self.delta_rad * h, self.delta_rad * dh)
    }
}

/// The set point as a function of time since `t0_s`: the path while it lasts, then
/// constant-velocity extrapolation from its end (`end_*`); heading from `heading`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Plan {
    t0_s: f64,
    has_path: bool,
    path_duration_s: f64,
    /// Half-width of the jerk-limiting average of this path, s (0: raw profile). The path
    /// branch lasts `path_duration_s + smooth_s`; the extrapolation after it starts at
    /// `path_duration_s` (they agree where the average window has left the grid).
    smooth_s: f64,
    end_pos_ned_ft: Vec3,
    end_vel_ned_ft_s: Vec3,
    end_course_rad: f64,
    heading: HeadingPlan,
}

impl Plan {
    /// Constant velocity and heading from a set point at `t_s` (idle, hold).
    fn extrapolate_from(x: &State, t_s: f64) -> Self {
        Plan {
            t0_s: t_s,
            has_path: false,
            path_duration_s: 0.0,
            smooth_s: 0.0,
            end_pos_ned_ft: Vec3::new(x[ix::X], x[ix::Y], x[ix::Z]),
            end_vel_ned_ft_s: Vec3::new(x[ix::VX], x[ix::VY], x[ix::VZ]),
            end_course_rad: x[ix::PSI],
            heading: HeadingPlan::constant(x[ix::PSI]),
        }
    }
}

/// The task being executed.
#[derive(Debug, Clone, Copy, PartialEq)]
struct ActiveTask {
    id: u32,
    /// Time since the plan start at which the completion check begins, s.
    check_from_s: f64,
}

/// The trajectory generator (SPEC §5). `Clone` snapshots it completely.
#[derive(Debug, Clone)]
pub struct TrajectoryGenerator {
    config: TrajectoryConfig,
    schedule: TrimSchedule,
    path: PathProfile,
    plan: Plan,
    active: Option<ActiveTask>,
    /// A status decided at `start_task` (infeasible task), returned by the next `step`.
    pending: Option<TaskStatus>,
    /// False until the first `reset` (or lazy reset in `step`): no set point exists yet.
    has_setpoint: bool,
}

/// Why a task's inputs are not usable.
fn infeasible(task: &Task, what: &str) -> AmtcError {
    AmtcError::Infeasible(format!(
        "task {} (command {}): {what}",
        task.id, task.command_index
    ))
}

impl TrajectoryGenerator {
    /// A generator with its buffers reserved; it hovers at the origin until `reset`.
    ///
    /// # Errors
    /// [`AmtcError::Config`] if `config` fails [`TrajectoryConfig::validate`].
    pub fn new(config: TrajectoryConfig, schedule: TrimSchedule) -> Result<Self> {
        config.validate()?;
        let path = PathProfile::with_capacity(config.max_grid_points);
        Ok(TrajectoryGenerator {
            config,
            schedule,
            path,
            plan: Plan::extrapolate_from(&State::zeros(), 0.0),
            active: None,
            pending: None,
            has_setpoint: false,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &TrajectoryConfig {
        &self.config
    }

    /// Drop any task and hover at the actual position and heading.
    ///
    /// # Errors
    /// [`AmtcError::Infeasible`] if the position or heading of `x_actual` or `t_s` is not
    /// finite; the generator is left unchanged.
    pub fn reset(&mut self, x_actual: &State, t_s: f64) -> Result<()> {
        let p = Vec3::new(x_actual[ix::X], x_actual[ix::Y], x_actual[ix::Z]);
        let psi = x_actual[ix::PSI];
        if !(all_finite(&p) && psi.is_finite() && t_s.is_finite()) {
            return Err(AmtcError::Infeasible(
                "reset from a non-finite state or time".into(),
            ));
        }
        let mut x = State::zeros();
        x[ix::X] = p.x;
        x[ix::Y] = p.y;
        x[ix::Z] = p.z;
        x[ix::PSI] = wrap_pi(psi);
        self.plan = Plan::extrapolate_from(&x, t_s);
        self.active = None;
        self.pending = None;
        self.has_setpoint = true;
        Ok(())
    }

    /// Start `task` at `t_s` from the actual state (at a task boundary, or at once for a
    /// "replace now"). Any running task is dropped without a status (the caller reports
    /// it as preempted). Allocates nothing once constructed (buffers are reused).
    ///
    /// A goto whose target is within `min_path_length_ft` of the start is a zero-length
    /// path: the set point is the target with the target velocity, and the completion
    /// check starts at once (after the heading turn, if any).
    ///
    /// # Errors
    /// [`AmtcError::Infeasible`] if the task or the actual state is not usable (non-finite
    /// values, non-positive limits, target speed above the max speed, a zero target
    /// direction, a profile that stops). The generator then extrapolates the previous set
    /// point and the next `step` returns `Failure { reason: Infeasible }`, so the
    /// planner's protocol holds whether or not the caller forwards the error.
    pub fn start_task(&mut self, task: &Task, x_actual: &State, t_s: f64) -> Result<()> {
        let x_prev = if self.has_setpoint {
            self.sample(t_s)
        } else {
            *x_actual
        };
        let a_prev = if self.has_setpoint {
            self.kinematics(t_s).2
        } else {
            Vec3::zeros()
        };
        self.active = None;
        self.pending = None;
        let planned = if !t_s.is_finite() {
            Err(infeasible(task, "start time is not finite"))
        } else {
            match task.kind {
                TaskKind::Goto => self.plan_goto(task, x_actual, &a_prev, t_s),
                TaskKind::Hover => self.plan_hover(task, x_actual, t_s),
                TaskKind::Hold => self.plan_hold(task, &x_prev, t_s),
            }
        };
        match planned {
            Ok(check_from_s) => {
                self.active = Some(ActiveTask {
                    id: task.id,
                    check_from_s,
                });
                self.has_setpoint = true;
                Ok(())
            }
            Err(e) => {
                if all_finite(&x_prev) && t_s.is_finite() {
                    self.plan = Plan::extrapolate_from(&x_prev, t_s);
                    self.has_setpoint = true;
                }
                self.pending = Some(TaskStatus::Failure {
                    task_id: task.id,
                    reason: FailureReason::Infeasible,
                });
                Err(e)
            }
        }
    }

    fn yaw_turn_time_s(&self, delta_rad: f64) -> f64 {
        // Smoothstep peak rate is 1.5 Δψ / T.
        1.5 * delta_rad.abs() / (self.config.max_yaw_rate_deg_s * RAD_PER_DEG)
    }

    /// Plans a goto; returns the time from start at which the completion check begins.
    fn plan_goto(&mut self, task: &Task, x: &State, a_prev: &Vec3, t_s: f64) -> Result<f64> {
        let p0 = Vec3::new(x[ix::X], x[ix::Y], x[ix::Z]);
        let v0 = Vec3::new(x[ix::VX], x[ix::VY], x[ix::VZ]);
        let psi0 = x[ix::PSI];
        if !(all_finite(&p0) && all_finite(&v0) && psi0.is_finite()) {
            return Err(infeasible(task, "actual state is not finite"));
        }
        let p1 = task.target_pos_ned_ft;
        if !all_finite(&p1) {
            return Err(infeasible(task, "target position is not finite"));
        }
        let dir_norm = task.target_dir_ned.norm();
        if !(dir_norm > 1e-9 && dir_norm.is_finite()) {
            return Err(infeasible(task, "target direction is zero or not finite"));
        }
        let d1 = task.target_dir_ned / dir_norm;
        if !positive(task.max_speed_ft_s) {
            return Err(infeasible(task, "max speed is not positive"));
        }
        if !positive(task.max_accel_ft_s2) {
            return Err(infeasible(task, "max acceleration is not positive"));
        }
        if !(task.target_speed_ft_s >= 0.0 && task.target_speed_ft_s <= task.max_speed_ft_s) {
            return Err(infeasible(task, "target speed outside [0, max speed]"));
        }
        if !(task.cruise_speed_ft_s >= 0.0 && task.cruise_speed_ft_s.is_finite()) {
            return Err(infeasible(task, "cruise speed is negative or not finite"));
        }
        if let Some(c) = task.max_climb_ft_s {
            if !positive(c) {
                return Err(infeasible(task, "max climb rate is not positive"));
            }
        }
        if let Some(h) = task.target_heading_rad {
            if !h.is_finite() {
                return Err(infeasible(task, "target heading is not finite"));
            }
        }
        let chord = p1 - p0;
        let chord_len = chord.norm();
        let start_speed = v0.norm();
        let v_end = task.target_speed_ft_s;
        let end_course = course_of(&d1, &Vec3::zeros()).map_or(psi0, |(c, _)| c);

        // The path's end speed is below the target when the path is too short to reach it;
        // the extrapolation after the path continues at the end speed actually reached.
        let (has_path, path_duration_s, course0, v_path_end, smooth_s) =
            if chord_len < self.config.min_path_length_ft {
                (false, 0.0, end_course, v_end, 0.0)
            } else {
                let dir0 = if start_speed > self.config.hover_speed_threshold_ft_s {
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
                    task.max_accel_ft_s2,
                    chord_len,
                );
                let cubic = Cubic::hermite(p0, dir0 * m0, p1, d1 * m1);
                let length = self.path.build_table(cubic);
                if !(length.is_finite() && length > 0.0) {
                    return Err(infeasible(task, "path length is not finite and positive"));
                }
                let v_cap = task
                    .max_speed_ft_s
                    .min(task.cruise_speed_ft_s.max(start_speed).max(v_end));
                // Jerk limiting: the raw profile first continues the previous set point's
                // along-track acceleration for T (the average then starts at the actual
                // speed with that acceleration), then runs the forward–backward profile.
                let mut tt = self.config.jerk_window_s;
                let (mut s_start, mut v_startp) = (0.0, start_speed);
                let (mut pv0, mut pa0, mut pc) = (0.0, 0.0, 0.0);
                if tt > 0.0 {
                    let a_along = if start_speed > self.config.hover_speed_threshold_ft_s {
                        a_prev.dot(&dir0)
                    } else {
                        0.0
                    };
                    // The pre-motion must not reverse within ±T or exceed the limit.
                    let lim = (start_speed / tt).min(task.max_accel_ft_s2);
                    let a0 = if a_along.is_finite() {
                        a_along.max(-lim).min(lim)
                    } else {
                        0.0
                    };
                    let c = a0 * tt * tt / 12.0;
                    let s1 = start_speed * tt + 0.5 * a0 * tt * tt - c;
                    if s1 >= 0.0 && s1 < 0.5 * length {
                        s_start = s1;
                        v_startp = start_speed + a0 * tt;
                        pv0 = start_speed;
                        pa0 = a0;
                        pc = c;
                    } else {
                        tt = 0.0;
                    }
                }
                let dur = self
                    .path
                    .build_profile(
                        s_start,
                        self.config.grid_spacing_ft,
                        self.config.max_grid_points,
                        v_startp,
                        v_end,
                        v_cap,
                        task.max_accel_ft_s2,
                        task.max_climb_ft_s,
                    )
                    .map_err(|e| infeasible(task, &e.to_string()))?;
                self.path.smooth_t = tt;
                self.path.pre_v0 = pv0;
                self.path.pre_a0 = pa0;
                self.path.pre_c = pc;
                let c0 = course_of(&cubic.d1(0.0), &cubic.d2(0.0)).map_or(psi0, |(c, _)| c);
                (
                    true,
                    dur + tt,
                    c0,
                    self.path.v.last().copied().unwrap_or(v_end),
                    tt,
                )
            };

        let (start, target) = match task.heading_mode {
            HeadingMode::Absolute => (psi0, task.target_heading_rad.unwrap_or(psi0)),
            HeadingMode::Coordinated => (
                angle_diff(psi0, course0),
                task.target_heading_rad.unwrap_or(0.0),
            ),
        };
        let start = wrap_pi(start);
        let delta = angle_diff(target, start);
        let heading_dur = (path_duration_s + smooth_s).max(self.yaw_turn_time_s(delta));
        self.plan = Plan {
            t0_s: t_s,
            has_path,
            path_duration_s,
            smooth_s,
            end_pos_ned_ft: p1,
            end_vel_ned_ft_s: d1 * v_path_end,
            end_course_rad: end_course,
            heading: HeadingPlan {
                mode: task.heading_mode,
                start_rad: start,
                delta_rad: delta,
                duration_s: heading_dur,
                course_fallback_rad: psi0,
            },
        };
        Ok(heading_dur)
    }

    /// Plans a hover at the task's target; returns the check time (duration or turn time).
    fn plan_hover(&mut self, task: &Task, x: &State, t_s: f64) -> Result<f64> {
        let psi0 = x[ix::PSI];
        if !psi0.is_finite() {
            return Err(infeasible(task, "actual heading is not finite"));
        }
        if !all_finite(&task.target_pos_ned_ft) {
            return Err(infeasible(task, "target position is not finite"));
        }
        if !(task.duration_s >= 0.0 && task.duration_s.is_finite()) {
            return Err(infeasible(task, "duration is negative or not finite"));
        }
        if let Some(h) = task.target_heading_rad {
            if !h.is_finite() {
                return Err(infeasible(task, "target heading is not finite"));
            }
        }
        let target = match task.heading_mode {
            HeadingMode::Absolute => task.target_heading_rad.unwrap_or(psi0),
            HeadingMode::Coordinated => {
                // Face the direction of the last motion, plus the offset.
                let course = if all_finite(&task.target_dir_ned) {
                    course_of(&task.target_dir_ned, &Vec3::zeros()).map_or(psi0, |(c, _)| c)
                } else {
                    psi0
                };
                course + task.target_heading_rad.unwrap_or(0.0)
            }
        };
        let start = wrap_pi(psi0);
        let delta = angle_diff(target, start);
        let turn = self.yaw_turn_time_s(delta);
        self.plan = Plan {
            t0_s: t_s,
            has_path: false,
            path_duration_s: 0.0,
            smooth_s: 0.0,
            end_pos_ned_ft: task.target_pos_ned_ft,
            end_vel_ned_ft_s: Vec3::zeros(),
            end_course_rad: start,
            heading: HeadingPlan {
                mode: HeadingMode::Absolute,
                start_rad: start,
                delta_rad: delta,
                duration_s: turn,
                course_fallback_rad: start,
            },
        };
        Ok(task.duration_s.max(turn))
    }

    /// Plans a hold of the previous set point's velocity and heading.
    fn plan_hold(&mut self, task: &Task, x_prev: &State, t_s: f64) -> Result<f64> {
        if !all_finite(x_prev) {
            return Err(infeasible(task, "previous set point is not finite"));
        }
        if !(task.duration_s >= 0.0 && task.duration_s.is_finite()) {
            return Err(infeasible(task, "duration is negative or not finite"));
        }
        let mut x = *x_prev;
        x[ix::PSI] = wrap_pi(x[ix::PSI]);
        self.plan = Plan::extrapolate_from(&x, t_s);
        Ok(task.duration_s)
    }

    /// Position, velocity, acceleration (NED), heading and heading rate of the set point at
    /// `t_s` (pure function of the generator's state).
    fn kinematics(&self, t_s: f64) -> (Vec3, Vec3, Vec3, f64, f64) {
        let plan = &self.plan;
        let tau = t_s - plan.t0_s;
        let (pos, vel, acc, course) =
            if plan.has_path && !(tau >= plan.path_duration_s + plan.smooth_s) {
                let ps = if plan.smooth_s > 0.0 {
                    self.path.sample_smoothed(tau.max(0.0))
                } else {
                    self.path.sample(tau.max(0.0))
                };
                (
                    ps.pos,
                    ps.vel,
                    ps.acc,
                    ps.course.unwrap_or((plan.heading.course_fallback_rad, 0.0)),
                )
            } else {
                let dt = tau - plan.path_duration_s;
                (
                    plan.end_pos_ned_ft + plan.end_vel_ned_ft_s * dt,
                    plan.end_vel_ned_ft_s,
                    Vec3::zeros(),
                    (plan.end_course_rad, 0.0),
                )
            };
        let (h, h_rate) = plan.heading.value_rate(tau);
        let (psi, psi_rate) = match plan.heading.mode {
            HeadingMode::Absolute => (wrap_pi(h), h_rate),
            HeadingMode::Coordinated => (wrap_pi(course.0 + h), course.1 + h_rate),
        };
        (pos, vel, acc, psi, psi_rate)
    }

    /// Trim roll and pitch at the set point's speed plus the tilt its acceleration needs
    /// (SPEC §5, first order in the heading frame), and the rotor speed.
    fn attitude_ff(&self, vel: &Vec3, acc: &Vec3, psi: f64) -> (f64, f64, f64) {
        let (roll, pitch, rpm) = self.schedule.at(vel.norm());
        let (sn, cs) = psi.sin_cos();
        let a_fwd = cs * acc.x + sn * acc.y;
        let a_right = -sn * acc.x + cs * acc.y;
        (
            roll + (a_right / G_FT_S2).atan(),
            pitch - (a_fwd / G_FT_S2).atan(),
            rpm,
        )
    }

    /// The set point at `t_s` (pure function of the generator's state).
    fn sample(&self, t_s: f64) -> State {
        let (pos, vel, acc, psi, psi_rate) = self.kinematics(t_s);
        if self.config.attitude_feedforward {
            let (roll, pitch, rpm) = self.attitude_ff(&vel, &acc, psi);
            // Rates differentiated along the profile (central difference of the same
            // function: continuous wherever the jerk-limited acceleration is).
            let at = |t: f64| {
                let (_, v, a, p, _) = self.kinematics(t);
                let (r, th, _) = self.attitude_ff(&v, &a, p);
                (r, th)
            };
            let (r_p, th_p) = at(t_s + FF_DIFF_S);
            let (r_m, th_m) = at(t_s - FF_DIFF_S);
            let mut x = State::zeros();
            x[ix::X] = pos.x;
            x[ix::Y] = pos.y;
            x[ix::Z] = pos.z;
            x[ix::PHI] = roll;
            x[ix::THETA] = pitch;
            x[ix::PSI] = psi;
            x[ix::VX] = vel.x;
            x[ix::VY] = vel.y;
            x[ix::VZ] = vel.z;
            x[ix::PHI_DOT] = (r_p - r_m) / (2.0 * FF_DIFF_S);
            x[ix::THETA_DOT] = (th_p - th_m) / (2.0 * FF_DIFF_S);
            x[ix::PSI_DOT] = psi_rate;
            x[ix::RPM] = rpm;
            return x;
        }
        let speed = vel.norm();
        // Trim attitude and rotor speed at the commanded speed; their rates are set to zero
        // (the schedule's slope times the acceleration is small and would put the
        // profile's acceleration steps into the attitude-rate set points as jerks).
        let (roll, pitch, rpm) = self.schedule.at(speed);
        let mut x = State::zeros();
        x[ix::X] = pos.x;
        x[ix::Y] = pos.y;
        x[ix::Z] = pos.z;
        x[ix::PHI] = roll;
        x[ix::THETA] = pitch;
        x[ix::PSI] = psi;
        x[ix::VX] = vel.x;
        x[ix::VY] = vel.y;
        x[ix::VZ] = vel.z;
        x[ix::PHI_DOT] = 0.0;
        x[ix::THETA_DOT] = 0.0;
        x[ix::PSI_DOT] = psi_rate;
        x[ix::RPM] = rpm;
        x
    }

    /// Which tolerance `x_actual` misses against the set point `x_d` (position first,
    /// then speed, then heading), or `None` when all are met (NaN misses).
    fn tolerance_miss(&self, x_actual: &State, x_d: &State) -> Option<FailureReason> {
        let c = &self.config;
        let dp = Vec3::new(
            x_actual[ix::X] - x_d[ix::X],
            x_actual[ix::Y] - x_d[ix::Y],
            x_actual[ix::Z] - x_d[ix::Z],
        );
        if !(dp.norm() <= c.pos_tol_ft) {
            return Some(FailureReason::PositionTolerance);
        }
        let va = Vec3::new(x_actual[ix::VX], x_actual[ix::VY], x_actual[ix::VZ]).norm();
        let vd = Vec3::new(x_d[ix::VX], x_d[ix::VY], x_d[ix::VZ]).norm();
        if !((va - vd).abs() <= c.speed_tol_ft_s) {
            return Some(FailureReason::SpeedTolerance);
        }
        if !(angle_diff(x_actual[ix::PSI], x_d[ix::PSI]).abs() <= c.heading_tol_deg * RAD_PER_DEG) {
            return Some(FailureReason::HeadingTolerance);
        }
        None
    }

    /// One control step: writes `x_d(t_s)` and, when the running task ends, its status.
    ///
    /// Once the path (goto) or duration (hover, hold) and the heading turn are over, the
    /// actual state is compared with the set point (for a goto that is the target, moving
    /// on at the target velocity after arrival): success as soon as position, speed and
    /// heading are within tolerance; failure naming the first missed tolerance (position,
    /// speed, heading) if that has not happened `settle_timeout_s` later. Set points go on
    /// unchanged after the status (idle extrapolation). Before any `reset`, the first call
    /// resets to `x_actual`. Allocates nothing and never panics.
    pub fn step(&mut self, t_s: f64, x_actual: &State, x_d: &mut State) -> Option<TaskStatus> {
        if !self.has_setpoint {
            // A non-finite state leaves the origin hover in place.
            let _ = self.reset(x_actual, t_s);
        }
        *x_d = self.sample(t_s);
        if let Some(status) = self.pending.take() {
            return Some(status);
        }
        let task = self.active?;
        let tau = t_s - self.plan.t0_s;
        if !(tau >= task.check_from_s) {
            return None;
        }
        match self.tolerance_miss(x_actual, x_d) {
            None => {
                self.active = None;
                Some(TaskStatus::Success { task_id: task.id })
            }
            Some(reason) if tau >= task.check_from_s + self.config.settle_timeout_s => {
                self.active = None;
                Some(TaskStatus::Failure {
                    task_id: task.id,
                    reason,
                })
            }
            Some(_) => None,
        }
    }

    /// Writes `x_d(t_s + k·dt_s)` into `out[k]` for every k, without changing the generator
    /// (the adaptation mechanism's reference preview). Equal, bit for bit, to the set
    /// points `step` will produce at those times. Allocates nothing and never panics.
    pub fn preview(&self, t_s: f64, dt_s: f64, out: &mut [State]) {
        for (k, x) in out.iter_mut().enumerate() {
            *x = self.sample(t_s + k as f64 * dt_s);
        }
    }

    /// Acceleration of the set point at `t_s`, NED ft/s² (zero outside a path).
    pub fn acceleration(&self, t_s: f64) -> Vec3 {
        self.kinematics(t_s).2
    }

    /// Id of the task being executed, if any.
    pub fn current_task_id(&self) -> Option<u32> {
        self.active.map(|a| a.id)
    }

    /// Time at which the running task's path (goto) or duration (hover, hold) and heading
    /// turn are over and its completion check begins, s; `None` when idle.
    pub fn path_end_time_s(&self) -> Option<f64> {
        self.active.map(|a| self.plan.t0_s + a.check_from_s)
    }
}

#[cfg(test)]
#[path = "generator_tests.rs"]
mod tests;

#[path = "generator_state.rs"]
mod state;
pub use state::*;
