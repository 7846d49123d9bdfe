//! Mission files (SPEC §4): the geofence, section limits, the high-level commands and the
//! [`Mission`] they make, read from JSON with every error located by its key path.

// Range checks are written `!(v <= max)` on purpose: NaN must fail them.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use serde::{Deserialize, Serialize};

use crate::error::{positive, AmtcError, Result};
use crate::mission::task::HeadingMode;
use crate::state::Vec3;

use super::expand::cfg;

// ---------------------------------------------------------------------------------------
// Mission file types
// ---------------------------------------------------------------------------------------

/// Where the vehicle may fly: a horizontal radius about the planner's start position and
/// an altitude band (altitude = −z, ft).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Geofence {
    /// Horizontal radius about the start position, ft.
    pub radius_ft: f64,
    /// Lowest allowed altitude (−z), ft.
    pub min_altitude_ft: f64,
    /// Highest allowed altitude (−z), ft.
    pub max_altitude_ft: f64,
}

impl Geofence {
    /// Check the geofence itself; `prefix` is its key path (e.g. `geofence`).
    ///
    /// # Errors
    /// [`AmtcError::Config`] if the radius is not positive and finite, an altitude is not
    /// finite, or `max_altitude_ft <= min_altitude_ft`.
    pub fn validate(&self, prefix: &str) -> Result<()> {
        if !positive(self.radius_ft) {
            return Err(cfg(
                format!("{prefix}.radius_ft"),
                self.radius_ft,
                "must be a finite number > 0",
            ));
        }
        if !self.min_altitude_ft.is_finite() {
            return Err(cfg(
                format!("{prefix}.min_altitude_ft"),
                self.min_altitude_ft,
                "must be a finite number",
            ));
        }
        if !self.max_altitude_ft.is_finite() {
            return Err(cfg(
                format!("{prefix}.max_altitude_ft"),
                self.max_altitude_ft,
                "must be a finite number",
            ));
        }
        if !(self.max_altitude_ft > self.min_altitude_ft) {
            return Err(cfg(
                format!("{prefix}.max_altitude_ft"),
                self.max_altitude_ft,
                format!(
                    "must be greater than min_altitude_ft {}",
                    self.min_altitude_ft
                ),
            ));
        }
        Ok(())
    }

    /// Why `p` is outside the fence centred (horizontally) on `center`, or `None` if inside.
    /// NaN coordinates are outside.
    pub fn violation(&self, center: &Vec3, p: &Vec3) -> Option<String> {
        let r = (p.x - center.x).hypot(p.y - center.y);
        if !(r <= self.radius_ft) {
            return Some(format!(
                "is {r:.1} ft from the start position, beyond the geofence radius_ft {}",
                self.radius_ft
            ));
        }
        let alt = -p.z;
        if !(alt >= self.min_altitude_ft) {
            return Some(format!(
                "altitude {alt:.1} ft is below the geofence min_altitude_ft {}",
                self.min_altitude_ft
            ));
        }
        if !(alt <= self.max_altitude_ft) {
            return Some(format!(
                "altitude {alt:.1} ft is above the geofence max_altitude_ft {}",
                self.max_altitude_ft
            ));
        }
        None
    }
}

/// Kinematic limits of a section (SPEC §4).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Limits {
    /// Maximum speed along the path, ft/s.
    pub max_speed_ft_s: f64,
    /// Maximum acceleration (lateral and longitudinal combined), ft/s².
    pub max_accel_ft_s2: f64,
    /// Maximum climb/descent rate, ft/s (`None`: unlimited).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_climb_ft_s: Option<f64>,
}

impl Limits {
    /// Check the limits; `prefix` is their key path (e.g. `sections[0].limits`).
    ///
    /// # Errors
    /// [`AmtcError::Config`] if any limit is not positive and finite.
    pub fn validate(&self, prefix: &str) -> Result<()> {
        if !positive(self.max_speed_ft_s) {
            return Err(cfg(
                format!("{prefix}.max_speed_ft_s"),
                self.max_speed_ft_s,
                "must be a finite number > 0",
            ));
        }
        if !positive(self.max_accel_ft_s2) {
            return Err(cfg(
                format!("{prefix}.max_accel_ft_s2"),
                self.max_accel_ft_s2,
                "must be a finite number > 0",
            ));
        }
        if let Some(c) = self.max_climb_ft_s {
            if !positive(c) {
                return Err(cfg(
                    format!("{prefix}.max_climb_ft_s"),
                    c,
                    "must be a finite number > 0",
                ));
            }
        }
        Ok(())
    }
}

/// `hover`: hold the tail position for `duration_s`, optionally turning to `heading_deg`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HoverCmd {
    /// Hover time, s.
    pub duration_s: f64,
    /// Absolute heading, deg (`None`: keep the heading).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub heading_deg: Option<f64>,
}

/// `goto`: fly to a waypoint, arriving (and cruising) at `speed_ft_s`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GotoCmd {
    /// Waypoint, NED ft.
    pub position_ned_ft: [f64; 3],
    /// Cruise and arrival speed, ft/s.
    pub speed_ft_s: f64,
    /// Heading, deg: absolute, or the offset from the course in coordinated mode.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub heading_deg: Option<f64>,
    /// `absolute` (default) or `coordinated`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub heading_mode: Option<HeadingMode>,
}

/// `goto_hover`: fly to a waypoint, stop there and hover for `hover_s`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GotoHoverCmd {
    /// Waypoint, NED ft.
    pub position_ned_ft: [f64; 3],
    /// Cruise speed, ft/s. Default: the tail speed if moving (capped at the section's
    /// max speed), else the section's max speed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub speed_ft_s: Option<f64>,
    /// Heading, deg: absolute, or the offset from the course in coordinated mode.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub heading_deg: Option<f64>,
    /// `absolute` (default) or `coordinated`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub heading_mode: Option<HeadingMode>,
    /// Settle hover at the waypoint, s (default [`DEFAULT_GOTO_HOVER_S`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hover_s: Option<f64>,
}

/// `hold`: keep the tail velocity and heading for `duration_s`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HoldCmd {
    /// Hold time, s.
    pub duration_s: f64,
}

/// One high-level command; JSON `{"goto": {...}}` (externally tagged, snake_case).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Command {
    /// Hover for a duration.
    Hover(HoverCmd),
    /// Fly to a waypoint at a speed.
    Goto(GotoCmd),
    /// Fly to a waypoint and hover there.
    GotoHover(GotoHoverCmd),
    /// Keep velocity and heading for a duration.
    Hold(HoldCmd),
}

impl Command {
    /// The command's key in the mission file.
    pub fn name(&self) -> &'static str {
        match self {
            Command::Hover(_) => "hover",
            Command::Goto(_) => "goto",
            Command::GotoHover(_) => "goto_hover",
            Command::Hold(_) => "hold",
        }
    }

    /// Number of tasks the command expands into.
    pub fn task_count(&self) -> usize {
        match self {
            Command::GotoHover(_) => 2,
            _ => 1,
        }
    }
}

/// A section: commands flown under one set of limits.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Section {
    /// Kinematic limits of every command in the section.
    pub limits: Limits,
    /// The commands, in order.
    pub commands: Vec<Command>,
}

/// A whole mission.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Mission {
    /// Where the vehicle may fly.
    pub geofence: Geofence,
    /// The sections, in order.
    pub sections: Vec<Section>,
}

impl Mission {
    /// Parse a mission from JSON (as the Python scenario loader writes it).
    ///
    /// # Errors
    /// [`AmtcError::Config`] with `source_name` and the key path of the offending field
    /// (unknown field, missing field, wrong type) when it can be located; otherwise the
    /// key path is empty and the reason is serde's message. Semantic checks (limits,
    /// geofence, speeds) happen in [`MissionPlanner::load`].
    pub fn from_json(text: &str, source_name: &str) -> Result<Mission> {
        let value: serde_json::Value = serde_json::from_str(text).map_err(|e| {
            AmtcError::config(source_name, "", "(document)", format!("invalid JSON: {e}"))
        })?;
        match Mission::deserialize(&value) {
            Ok(m) => Ok(m),
            Err(e) => Err(match schema::locate(&value) {
                Some((field, v, reason)) => AmtcError::config(source_name, field, v, reason),
                None => AmtcError::config(source_name, "", "(document)", e.to_string()),
            }),
        }
    }

    /// The mission as JSON (the shape [`Mission::from_json`] reads).
    pub fn to_json(&self) -> String {
        // Serializing plain structs of f64/Option/Vec cannot fail; NaN becomes `null`.
        serde_json::to_string(self).unwrap_or_default()
    }

    /// Total number of tasks the mission expands into.
    pub fn task_count(&self) -> usize {
        self.sections
            .iter()
            .flat_map(|s| s.commands.iter())
            .map(Command::task_count)
            .sum()
    }
}

/// Locating serde errors by key path: serde_json's messages name an unknown or missing
/// field but not where it is, and a type error names no field at all. This walks the
/// JSON value along the mission schema and re-checks each field on its own.
mod schema {
    use super::HeadingMode;
    use serde::Deserialize;
    use serde_json::Value;

    #[derive(Clone, Copy)]
    enum Kind {
        Number,
        OptNumber,
        Vec3,
        OptHeadingMode,
    }

    type Fields = &'static [(&'static str, Kind, bool)];

    const GEOFENCE: Fields = &[
        ("radius_ft", Kind::Number, true),
        ("min_altitude_ft", Kind::Number, true),
        ("max_altitude_ft", Kind::Number, true),
    ];
    const LIMITS: Fields = &[
        ("max_speed_ft_s", Kind::Number, true),
        ("max_accel_ft_s2", Kind::Number, true),
        ("max_climb_ft_s", Kind::OptNumber, false),
    ];
    const HOVER: Fields = &[
        ("duration_s", Kind::Number, true),
        ("heading_deg", Kind::OptNumber, false),
    ];
    const GOTO: Fields = &[
        ("position_ned_ft", Kind::Vec3, true),
        ("speed_ft_s", Kind::Number, true),
        ("heading_deg", Kind::OptNumber, false),
        ("heading_mode", Kind::OptHeadingMode, false),
    ];
    const GOTO_HOVER: Fields = &[
        ("position_ned_ft", Kind::Vec3, true),
        ("speed_ft_s", Kind::OptNumber, false),
        ("heading_deg", Kind::OptNumber, false),
        ("heading_mode", Kind::OptHeadingMode, false),
        ("hover_s", Kind::OptNumber, false),
    ];
    const HOLD: Fields = &[("duration_s", Kind::Number, true)];
    const COMMANDS: &[(&str, Fields)] = &[
        ("hover", HOVER),
        ("goto", GOTO),
        ("goto_hover", GOTO_HOVER),
        ("hold", HOLD),
    ];

    type Found = Option<(String, String, String)>;

    fn short(v: &Value) -> String {
        let s = v.to_string();
        if s.len() > 80 {
            format!(
                "{}…",
                &s[..s.char_indices().nth(77).map_or(s.len(), |(i, _)| i)]
            )
        } else {
            s
        }
    }

    fn check_kind(kind: Kind, v: &Value) -> Option<String> {
        let r = match kind {
            Kind::Number => f64::deserialize(v).map(|_| ()),
            Kind::OptNumber => Option::<f64>::deserialize(v).map(|_| ()),
            Kind::Vec3 => <[f64; 3]>::deserialize(v).map(|_| ()),
            Kind::OptHeadingMode => Option::<HeadingMode>::deserialize(v).map(|_| ()),
        };
        r.err().map(|e| e.to_string())
    }

    fn object(path: &str, v: &Value, fields: Fields) -> Found {
        let Some(map) = v.as_object() else {
            return Some((path.to_string(), short(v), "expected a mapping".into()));
        };
        for (k, val) in map {
            match fields.iter().find(|f| f.0 == k) {
                None => {
                    let expected: Vec<&str> = fields.iter().map(|f| f.0).collect();
                    return Some((
                        format!("{path}.{k}"),
                        short(val),
                        format!("unknown field, expected one of: {}", expected.join(", ")),
                    ));
                }
                Some(&(_, kind, _)) => {
                    if let Some(msg) = check_kind(kind, val) {
                        return Some((format!("{path}.{k}"), short(val), msg));
                    }
                }
            }
        }
        fields
            .iter()
            .find(|f| f.2 && !map.contains_key(f.0))
            .map(|f| {
                (
                    format!("{path}.{}", f.0),
                    "(missing)".to_string(),
                    "missing required field".to_string(),
                )
            })
    }

    fn list<'a>(path: &str, v: Option<&'a Value>) -> std::result::Result<&'a Vec<Value>, Found> {
        match v {
            None => Err(Some((
                path.to_string(),
                "(missing)".into(),
                "missing required field".into(),
            ))),
            Some(Value::Array(a)) => Ok(a),
            Some(other) => Err(Some((
                path.to_string(),
                short(other),
                "expected a list".into(),
            ))),
        }
    }

    fn command(path: &str, v: &Value) -> Found {
        let Some(map) = v.as_object().filter(|m| m.len() == 1) else {
            return Some((
                path.to_string(),
                short(v),
                "expected a mapping with exactly one key: hover, goto, goto_hover or hold".into(),
            ));
        };
        let (k, inner) = map.iter().next()?;
        match COMMANDS.iter().find(|c| c.0 == k) {
            None => Some((
                format!("{path}.{k}"),
                short(inner),
                "unknown command, expected one of: hover, goto, goto_hover, hold".into(),
            )),
            Some(&(_, fields)) => object(&format!("{path}.{k}"), inner, fields),
        }
    }

    /// The first offending field of a mission JSON value: (key path, value, reason).
    pub(super) fn locate(root: &Value) -> Found {
        let Some(map) = root.as_object() else {
            return Some((
                String::new(),
                short(root),
                "expected a mapping with geofence and sections".into(),
            ));
        };
        for (k, v) in map {
            if k != "geofence" && k != "sections" {
                return Some((
                    k.clone(),
                    short(v),
                    "unknown field, expected one of: geofence, sections".into(),
                ));
            }
        }
        match map.get("geofence") {
            None => {
                return Some((
                    "geofence".into(),
                    "(missing)".into(),
                    "missing required field".into(),
                ))
            }
            Some(g) => {
                if let Some(f) = object("geofence", g, GEOFENCE) {
                    return Some(f);
                }
            }
        }
        let sections = match list("sections", map.get("sections")) {
            Ok(a) => a,
            Err(f) => return f,
        };
        for (i, s) in sections.iter().enumerate() {
            let sp = format!("sections[{i}]");
            let Some(smap) = s.as_object() else {
                return Some((
                    sp,
                    short(s),
                    "expected a mapping with limits and commands".into(),
                ));
            };
            for (k, v) in smap {
                if k != "limits" && k != "commands" {
                    return Some((
                        format!("{sp}.{k}"),
                        short(v),
                        "unknown field, expected one of: limits, commands".into(),
                    ));
                }
            }
            match smap.get("limits") {
                None => {
                    return Some((
                        format!("{sp}.limits"),
                        "(missing)".into(),
                        "missing required field".into(),
                    ))
                }
                Some(l) => {
                    if let Some(f) = object(&format!("{sp}.limits"), l, LIMITS) {
                        return Some(f);
                    }
                }
            }
            let commands = match list(&format!("{sp}.commands"), smap.get("commands")) {
                Ok(a) => a,
                Err(f) => return f,
            };
            for (j, c) in commands.iter().enumerate() {
                if let Some(f) = command(&format!("{sp}.commands[{j}]"), c) {
                    return Some(f);
                }
            }
        }
        None
    }
}
