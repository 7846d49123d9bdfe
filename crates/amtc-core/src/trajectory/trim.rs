//! The trim schedule of the mid level (SPEC §5): roll, pitch, rotor speed and inputs at
//! trim, indexed by the set point's speed.

// `!(x > y)` is deliberate throughout: NaN must fail every range check.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use crate::error::{positive, AmtcError, Result};
use serde::{Deserialize, Serialize};

// ---------------------------------------------------------------------------------------
// Trim schedule
// ---------------------------------------------------------------------------------------

/// Speed-indexed trim attitude and rotor speed (from the trim of each mode), linearly
/// interpolated and clamped at the ends.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "TrimScheduleData")]
pub struct TrimSchedule {
    pub(super) speeds_ft_s: Vec<f64>,
    pub(super) roll_rad: Vec<f64>,
    pub(super) pitch_rad: Vec<f64>,
    pub(super) rpm: Vec<f64>,
}

/// Unvalidated form of [`TrimSchedule`] for deserialization.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct TrimScheduleData {
    pub(super) speeds_ft_s: Vec<f64>,
    pub(super) roll_rad: Vec<f64>,
    pub(super) pitch_rad: Vec<f64>,
    pub(super) rpm: Vec<f64>,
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
