//! Configuration of the trajectory generator (SPEC §5): limits, preview, completion and
//! feed-forward settings, checked on load.

// `!(x > y)` is deliberate throughout: NaN must fail every range check.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use crate::error::{in_range, positive, AmtcError, Result};
use serde::{Deserialize, Serialize};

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
