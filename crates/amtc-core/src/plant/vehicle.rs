//! Vehicle parameters of the nonlinear helicopter plant (SPEC §3).
//!
//! A [`VehicleParams`] is read from a TOML file grouped in tables (`[mass]`, `[main_rotor]`,
//! `[tail_rotor]`, `[fuselage]`, `[horizontal_stabilizer]`, `[vertical_fin]`, `[engine]`,
//! `[atmosphere]`, `[actuators]`); every key carries its unit in its name. Unknown keys,
//! missing keys, non-finite and non-physical values are rejected with an
//! [`AmtcError::Config`] that names the dotted key. The built-in `rmax` file
//! (`vehicles/rmax.toml`) gives a source for every figure.

use serde::{Deserialize, Serialize};

use crate::error::{in_range, positive, AmtcError, Result};
use crate::state::{Input, NU};
use crate::units::{FT_LBF_S_PER_HP, G_FT_S2, RAD_S_PER_RPM};

/// Mass and inertia about the centre of gravity, body axes (x fwd, y right, z down).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MassParams {
    pub weight_lb: f64,
    pub ixx_slug_ft2: f64,
    pub iyy_slug_ft2: f64,
    pub izz_slug_ft2: f64,
    /// Product of inertia, `I = [[Ixx,0,-Ixz],[0,Iyy,0],[-Ixz,0,Izz]]`.
    pub ixz_slug_ft2: f64,
}

/// Main rotor: counter-clockwise seen from above (advancing blade on the right).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MainRotorParams {
    pub radius_ft: f64,
    pub chord_ft: f64,
    pub blades: u32,
    pub nominal_rpm: f64,
    pub lift_slope_per_rad: f64,
    /// Linear blade twist, root to tip (negative = washout).
    pub twist_rad: f64,
    pub profile_drag_coeff: f64,
    /// κ ≥ 1 on induced power (non-uniform inflow, tip losses).
    pub induced_power_factor: f64,
    /// Blade flap inertia about the hub, one blade (sets the Lock number).
    pub blade_flap_inertia_slug_ft2: f64,
    /// Hub moment per radian of tip-path-plane tilt.
    pub hub_stiffness_ft_lbf_per_rad: f64,
    /// Hub position relative to the CG: forward and above.
    pub hub_forward_ft: f64,
    pub hub_height_ft: f64,
    /// Polar inertia of the whole drive train, referred to the main-rotor shaft.
    pub drive_polar_inertia_slug_ft2: f64,
}

/// Tail rotor: shaft along body y, positive thrust toward +y (starboard).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TailRotorParams {
    pub radius_ft: f64,
    pub chord_ft: f64,
    pub blades: u32,
    /// Tail-rotor speed / main-rotor speed.
    pub gear_ratio: f64,
    pub lift_slope_per_rad: f64,
    pub twist_rad: f64,
    pub profile_drag_coeff: f64,
    pub induced_power_factor: f64,
    /// Hub position relative to the CG: aft and above.
    pub arm_ft: f64,
    pub height_ft: f64,
}

/// Fuselage drag as equivalent flat-plate areas (drag = ½ρ·area·V·|V| per axis).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FuselageParams {
    pub drag_area_x_ft2: f64,
    pub drag_area_y_ft2: f64,
    pub drag_area_z_ft2: f64,
    /// Fraction of the main-rotor induced velocity seen by the fuselage (vertical axis).
    pub downwash_factor: f64,
}

/// A lifting surface (horizontal stabilizer or vertical fin).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SurfaceParams {
    pub area_ft2: f64,
    pub lift_slope_per_rad: f64,
    pub max_lift_coeff: f64,
    /// Position of its aerodynamic centre relative to the CG: aft and above.
    pub arm_ft: f64,
    pub height_ft: f64,
    /// Fraction of the main-rotor induced velocity seen by the surface.
    pub downwash_factor: f64,
}

/// Engine and transmission.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EngineParams {
    /// Power at full throttle and nominal rotor speed (torque is flat against rpm).
    pub max_power_hp: f64,
    pub transmission_efficiency: f64,
}

/// Air.
/// Performance figures used at design time (trim range, trim schedule).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PerformanceParams {
    /// Top level-flight speed, ft/s: trims are sought from 0 up to this.
    pub top_speed_ft_s: f64,
}

/// Truth model (issue 10): first-order tip-path-plane flapping. The flapping time
/// constant is `16/(γΩ)` from the Lock number (blade inertia); this table adds the
/// lateral/longitudinal cross-coupling of the flap response.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FlappingParams {
    /// `k` in `τ_f ȧ = f_a − a + k b`, `τ_f ḃ = f_b − b − k a`: the tangent of the flap
    /// response's phase shift (hub spring), dimensionless.
    pub cross_coupling: f64,
}

/// Truth model: Bell-Hiller stabilizer bar. Its flapping `c` (longitudinal) and `d`
/// (lateral) obey `τ_s ċ = −c − τ_s q − C δmp`, `τ_s ḋ = −d − τ_s p + C δmr` and add
/// `mixing_gain × (c, d)` to the main-blade cyclic; the swashplate drives the blades
/// directly by `direct_cyclic_fraction` and the bar by `C = (1 − direct)/mixing`, so the
/// steady disc tilt per rad of cyclic is 1 (trims as without the bar).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StabilizerBarParams {
    pub time_constant_s: f64,
    pub mixing_gain: f64,
    pub direct_cyclic_fraction: f64,
}

/// Truth model: yaw-rate damper (the tail gyro): `pedal += gain × r_f`,
/// `τ ṙ_f = r − r_f`, into the tail servo after the flight computer's command.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct YawDamperParams {
    pub enabled: bool,
    pub gain_rad_per_rad_s: f64,
    pub time_constant_s: f64,
}

/// Truth model: rpm governor, a PI on the rotor-speed error (fraction of nominal) that
/// adds to the throttle command (the command stays the feed-forward; with the governor
/// off the throttle is the controller's alone).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GovernorParams {
    pub enabled: bool,
    pub proportional_per_frac: f64,
    pub integral_per_frac_s: f64,
}

/// Truth model: first-order servos (all five actuators) after a transport delay.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServoParams {
    pub time_constant_s: f64,
    /// Delay between the command and the servo input (at least one control period).
    pub transport_delay_s: f64,
}

/// Longest transport delay a vehicle file may ask for, s.
pub const MAX_TRANSPORT_DELAY_S: f64 = 0.2;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AtmosphereParams {
    pub density_slug_ft3: f64,
}

/// Actuator position and rate limits, in the order of [`Input`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActuatorParams {
    pub throttle_min: f64,
    pub throttle_max: f64,
    pub throttle_rate_per_s: f64,
    pub collective_min_rad: f64,
    pub collective_max_rad: f64,
    pub collective_rate_rad_s: f64,
    pub lon_cyclic_min_rad: f64,
    pub lon_cyclic_max_rad: f64,
    pub lon_cyclic_rate_rad_s: f64,
    pub lat_cyclic_min_rad: f64,
    pub lat_cyclic_max_rad: f64,
    pub lat_cyclic_rate_rad_s: f64,
    pub pedal_min_rad: f64,
    pub pedal_max_rad: f64,
    pub pedal_rate_rad_s: f64,
}

/// The vehicle link's own failsafe (issue 12; `docs/safety.md`): what the vehicle does
/// when commands stop arriving. Optional table `[link_failsafe]`; without it the defaults
/// of [`LinkFailsafeParams::default`] apply.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LinkFailsafeParams {
    /// A command older than this (simulated time) is lost: the link flies its own hold, s.
    pub command_deadline_s: f64,
    /// Deceleration of the hold's braking path from the speed the vehicle had, ft/s².
    pub brake_accel_ft_s2: f64,
    /// Blend time between the held command and the hold law (taking over), and between
    /// the hold law and fresh commands (handing back), s.
    pub blend_s: f64,
}

impl Default for LinkFailsafeParams {
    fn default() -> Self {
        LinkFailsafeParams {
            command_deadline_s: 0.2,
            brake_accel_ft_s2: 6.0,
            blend_s: 1.0,
        }
    }
}

/// Position limits `min ≤ u ≤ max` and rate limits `|du/dt| ≤ rate_per_s`, per actuator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActuatorLimits {
    pub min: Input,
    pub max: Input,
    pub rate_per_s: Input,
}

impl ActuatorLimits {
    /// Clamp each element of `u` into `[min, max]` (NaN elements become `min`).
    pub fn clamp(&self, u: &Input) -> Input {
        let mut out = *u;
        for i in 0..NU {
            let v = u[i];
            out[i] = if v >= self.min[i] && v <= self.max[i] {
                v
            } else if v > self.max[i] {
                self.max[i]
            } else {
                self.min[i]
            };
        }
        out
    }
}

/// Every parameter of the helicopter plant.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleParams {
    pub mass: MassParams,
    pub main_rotor: MainRotorParams,
    pub tail_rotor: TailRotorParams,
    pub fuselage: FuselageParams,
    pub horizontal_stabilizer: SurfaceParams,
    pub vertical_fin: SurfaceParams,
    pub engine: EngineParams,
    pub atmosphere: AtmosphereParams,
    pub actuators: ActuatorParams,
    pub performance: PerformanceParams,
    /// Truth-model tables (issue 10): all five or none. Without them the plant is the
    /// quasi-steady model of issue 2, bit for bit.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub flapping: Option<FlappingParams>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stabilizer_bar: Option<StabilizerBarParams>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub yaw_damper: Option<YawDamperParams>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub governor: Option<GovernorParams>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub servos: Option<ServoParams>,
    /// The vehicle link's failsafe (`[link_failsafe]`, optional; defaults without it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub link_failsafe: Option<LinkFailsafeParams>,
}

/// Tables of the truth model: optional, but all or none.
const TRUTH_SECTIONS: [&str; 5] = [
    "flapping",
    "stabilizer_bar",
    "yaw_damper",
    "governor",
    "servos",
];

const SECTIONS: [&str; 10] = [
    "mass",
    "main_rotor",
    "tail_rotor",
    "fuselage",
    "horizontal_stabilizer",
    "vertical_fin",
    "engine",
    "atmosphere",
    "actuators",
    "performance",
];

/// First `` `name` `` in a serde message (the key serde complains about).
fn backticked(msg: &str) -> Option<&str> {
    let a = msg.find('`')?;
    let rest = &msg[a + 1..];
    let b = rest.find('`')?;
    Some(&rest[..b])
}

fn section<T: for<'de> Deserialize<'de>>(
    table: &toml::Table,
    name: &str,
    source_name: &str,
) -> Result<T> {
    let value = table
        .get(name)
        .ok_or_else(|| AmtcError::config(source_name, name, "<missing>", "missing table"))?;
    T::deserialize(value.clone()).map_err(|e| {
        let msg = e.to_string();
        let key = backticked(&msg).unwrap_or("?");
        let value = value
            .get(key)
            .map(|v| v.to_string())
            .unwrap_or_else(|| "<missing>".to_string());
        AmtcError::config(
            source_name,
            format!("{name}.{key}"),
            value,
            msg.trim().to_string(),
        )
    })
}

fn optional_section<T: for<'de> Deserialize<'de>>(
    table: &toml::Table,
    name: &str,
    source_name: &str,
) -> Result<Option<T>> {
    if table.contains_key(name) {
        section(table, name, source_name).map(Some)
    } else {
        Ok(None)
    }
}

impl VehicleParams {
    /// Names of the vehicles shipped with the crate.
    pub const BUILTINS: &'static [&'static str] = &["rmax"];

    /// Parse and validate a vehicle file.
    ///
    /// # Errors
    /// [`AmtcError::Config`] naming the dotted key (`main_rotor.radius_ft`) for a syntax
    /// error (`field = "<toml>"`), an unknown or missing table or key, a value of the
    /// wrong type, or a value that fails [`VehicleParams::validate`].
    pub fn from_toml_str(text: &str, source_name: &str) -> Result<VehicleParams> {
        let table: toml::Table = text.parse().map_err(|e: toml::de::Error| {
            AmtcError::config(source_name, "<toml>", "", e.to_string().trim().to_string())
        })?;
        for key in table.keys() {
            if !SECTIONS.contains(&key.as_str())
                && !TRUTH_SECTIONS.contains(&key.as_str())
                && key != super::validated_range::SECTION
                && key != "link_failsafe"
            {
                return Err(AmtcError::config(
                    source_name,
                    key.clone(),
                    table[key].to_string(),
                    format!("unknown table, expected one of {SECTIONS:?} or {TRUTH_SECTIONS:?}"),
                ));
            }
        }
        let p = VehicleParams {
            mass: section(&table, "mass", source_name)?,
            main_rotor: section(&table, "main_rotor", source_name)?,
            tail_rotor: section(&table, "tail_rotor", source_name)?,
            fuselage: section(&table, "fuselage", source_name)?,
            horizontal_stabilizer: section(&table, "horizontal_stabilizer", source_name)?,
            vertical_fin: section(&table, "vertical_fin", source_name)?,
            engine: section(&table, "engine", source_name)?,
            atmosphere: section(&table, "atmosphere", source_name)?,
            actuators: section(&table, "actuators", source_name)?,
            performance: section(&table, "performance", source_name)?,
            flapping: optional_section(&table, "flapping", source_name)?,
            stabilizer_bar: optional_section(&table, "stabilizer_bar", source_name)?,
            yaw_damper: optional_section(&table, "yaw_damper", source_name)?,
            governor: optional_section(&table, "governor", source_name)?,
            servos: optional_section(&table, "servos", source_name)?,
            link_failsafe: optional_section(&table, "link_failsafe", source_name)?,
        };
        p.validate(source_name)?;
        Ok(p)
    }

    /// A vehicle shipped with the crate: `"rmax"` (at max take-off weight, 207 lb).
    ///
    /// # Errors
    /// [`AmtcError::Config`] for an unknown name.
    pub fn builtin(name: &str) -> Result<VehicleParams> {
        match name {
            "rmax" => Self::from_toml_str(
                include_str!("../../vehicles/rmax.toml"),
                "vehicles/rmax.toml",
            ),
            _ => Err(AmtcError::config(
                "builtin vehicle",
                "name",
                name,
                "known vehicles: rmax",
            )),
        }
    }

    /// The file text (without the comments of the shipped files).
    ///
    /// # Errors
    /// [`AmtcError::Config`] if serialization fails (it does not for finite values).
    pub fn to_toml_string(&self) -> Result<String> {
        toml::to_string(self)
            .map_err(|e| AmtcError::config("VehicleParams", "<toml>", "", e.to_string()))
    }

    /// Mass, slug.
    pub fn mass_slug(&self) -> f64 {
        self.mass.weight_lb / G_FT_S2
    }

    /// Weight, lbf.
    pub fn weight_lb(&self) -> f64 {
        self.mass.weight_lb
    }

    /// Nominal main-rotor speed, rad/s.
    pub fn nominal_omega_rad_s(&self) -> f64 {
        self.main_rotor.nominal_rpm * RAD_S_PER_RPM
    }

    /// Full-throttle engine power at nominal rpm, ft·lbf/s.
    pub fn max_power_ft_lbf_s(&self) -> f64 {
        self.engine.max_power_hp * FT_LBF_S_PER_HP
    }

    /// The same vehicle at another weight, as a payload change at the CG: the inertias
    /// are kept (a compact payload at the CG adds mass, not moment of inertia).
    ///
    /// # Errors
    /// [`AmtcError::Config`] (`mass.weight_lb`) if the weight is not positive and finite.
    pub fn with_weight_lb(&self, weight_lb: f64) -> Result<VehicleParams> {
        let mut p = self.clone();
        p.mass.weight_lb = weight_lb;
        p.validate("with_weight_lb")?;
        Ok(p)
    }

    /// The same vehicle with a design-model mismatch (SPEC §3 disturbances): inertias
    /// (Ixx, Iyy, Izz, Ixz) × `inertia_scale`, main-rotor lift slope × `lift_slope_scale`,
    /// engine torque (its maximum power at the nominal rpm) × `engine_torque_scale`.
    ///
    /// # Errors
    /// [`AmtcError::Config`] naming the scale if one is not in (0, 10], or the scaled
    /// vehicle leaves its physical ranges.
    pub fn with_mismatch(
        &self,
        inertia_scale: f64,
        lift_slope_scale: f64,
        engine_torque_scale: f64,
    ) -> Result<VehicleParams> {
        for (name, v) in [
            ("inertia_scale", inertia_scale),
            ("lift_slope_scale", lift_slope_scale),
            ("engine_torque_scale", engine_torque_scale),
        ] {
            if !(v > 0.0 && v <= 10.0) {
                return Err(AmtcError::config(
                    "vehicle_mismatch",
                    name,
                    v,
                    "must be in (0, 10]",
                ));
            }
        }
        let mut p = self.clone();
        p.mass.ixx_slug_ft2 *= inertia_scale;
        p.mass.iyy_slug_ft2 *= inertia_scale;
        p.mass.izz_slug_ft2 *= inertia_scale;
        p.mass.ixz_slug_ft2 *= inertia_scale;
        p.main_rotor.lift_slope_per_rad *= lift_slope_scale;
        p.engine.max_power_hp *= engine_torque_scale;
        p.validate("vehicle_mismatch")?;
        Ok(p)
    }

    /// Actuator limits as vectors in the order of [`Input`].
    pub fn actuator_limits(&self) -> ActuatorLimits {
        let a = &self.actuators;
        ActuatorLimits {
            min: Input::new(
                a.throttle_min,
                a.collective_min_rad,
                a.lon_cyclic_min_rad,
                a.lat_cyclic_min_rad,
                a.pedal_min_rad,
            ),
            max: Input::new(
                a.throttle_max,
                a.collective_max_rad,
                a.lon_cyclic_max_rad,
                a.lat_cyclic_max_rad,
                a.pedal_max_rad,
            ),
            rate_per_s: Input::new(
                a.throttle_rate_per_s,
                a.collective_rate_rad_s,
                a.lon_cyclic_rate_rad_s,
                a.lat_cyclic_rate_rad_s,
                a.pedal_rate_rad_s,
            ),
        }
    }

    /// Check every value for finiteness and physical sense.
    ///
    /// # Errors
    /// [`AmtcError::Config`] naming the first offending key.
    #[allow(clippy::neg_cmp_op_on_partial_ord)] // `!(a > b)` is the NaN-safe form
    pub fn validate(&self, source_name: &str) -> Result<()> {
        let err = |field: &str, v: f64, reason: &str| {
            Err(AmtcError::config(source_name, field, v, reason))
        };
        // (key, value, lo, hi): NaN fails every check.
        let m = &self.mass;
        let mr = &self.main_rotor;
        let tr = &self.tail_rotor;
        let f = &self.fuselage;
        let hs = &self.horizontal_stabilizer;
        let vf = &self.vertical_fin;
        let e = &self.engine;
        let a = &self.actuators;
        let ranged: [(&str, f64, f64, f64); 56] = [
            ("mass.weight_lb", m.weight_lb, 1e-3, 1e5),
            (
                "performance.top_speed_ft_s",
                self.performance.top_speed_ft_s,
                1.0,
                1000.0,
            ),
            ("mass.ixx_slug_ft2", m.ixx_slug_ft2, 1e-6, 1e6),
            ("mass.iyy_slug_ft2", m.iyy_slug_ft2, 1e-6, 1e6),
            ("mass.izz_slug_ft2", m.izz_slug_ft2, 1e-6, 1e6),
            ("mass.ixz_slug_ft2", m.ixz_slug_ft2, -1e6, 1e6),
            ("main_rotor.radius_ft", mr.radius_ft, 1e-3, 100.0),
            ("main_rotor.chord_ft", mr.chord_ft, 1e-4, 10.0),
            ("main_rotor.blades", mr.blades as f64, 2.0, 8.0),
            ("main_rotor.nominal_rpm", mr.nominal_rpm, 1.0, 1e5),
            (
                "main_rotor.lift_slope_per_rad",
                mr.lift_slope_per_rad,
                0.5,
                7.0,
            ),
            ("main_rotor.twist_rad", mr.twist_rad, -0.6, 0.6),
            (
                "main_rotor.profile_drag_coeff",
                mr.profile_drag_coeff,
                1e-4,
                0.2,
            ),
            (
                "main_rotor.induced_power_factor",
                mr.induced_power_factor,
                1.0,
                2.0,
            ),
            (
                "main_rotor.blade_flap_inertia_slug_ft2",
                mr.blade_flap_inertia_slug_ft2,
                1e-6,
                1e5,
            ),
            (
                "main_rotor.hub_stiffness_ft_lbf_per_rad",
                mr.hub_stiffness_ft_lbf_per_rad,
                0.0,
                1e7,
            ),
            ("main_rotor.hub_forward_ft", mr.hub_forward_ft, -10.0, 10.0),
            ("main_rotor.hub_height_ft", mr.hub_height_ft, -10.0, 20.0),
            (
                "main_rotor.drive_polar_inertia_slug_ft2",
                mr.drive_polar_inertia_slug_ft2,
                1e-6,
                1e6,
            ),
            ("tail_rotor.radius_ft", tr.radius_ft, 1e-3, 30.0),
            ("tail_rotor.chord_ft", tr.chord_ft, 1e-4, 5.0),
            ("tail_rotor.blades", tr.blades as f64, 2.0, 8.0),
            ("tail_rotor.gear_ratio", tr.gear_ratio, 0.1, 50.0),
            (
                "tail_rotor.lift_slope_per_rad",
                tr.lift_slope_per_rad,
                0.5,
                7.0,
            ),
            ("tail_rotor.twist_rad", tr.twist_rad, -0.6, 0.6),
            (
                "tail_rotor.profile_drag_coeff",
                tr.profile_drag_coeff,
                1e-4,
                0.2,
            ),
            (
                "tail_rotor.induced_power_factor",
                tr.induced_power_factor,
                1.0,
                2.0,
            ),
            ("tail_rotor.arm_ft", tr.arm_ft, 1e-3, 100.0),
            ("tail_rotor.height_ft", tr.height_ft, -20.0, 20.0),
            ("fuselage.drag_area_x_ft2", f.drag_area_x_ft2, 0.0, 1e4),
            ("fuselage.drag_area_y_ft2", f.drag_area_y_ft2, 0.0, 1e4),
            ("fuselage.drag_area_z_ft2", f.drag_area_z_ft2, 0.0, 1e4),
            ("fuselage.downwash_factor", f.downwash_factor, 0.0, 2.0),
            ("horizontal_stabilizer.area_ft2", hs.area_ft2, 0.0, 1e4),
            (
                "horizontal_stabilizer.lift_slope_per_rad",
                hs.lift_slope_per_rad,
                0.0,
                7.0,
            ),
            (
                "horizontal_stabilizer.max_lift_coeff",
                hs.max_lift_coeff,
                0.05,
                3.0,
            ),
            ("horizontal_stabilizer.arm_ft", hs.arm_ft, -100.0, 100.0),
            ("horizontal_stabilizer.height_ft", hs.height_ft, -20.0, 20.0),
            (
                "horizontal_stabilizer.downwash_factor",
                hs.downwash_factor,
                0.0,
                2.0,
            ),
            ("vertical_fin.area_ft2", vf.area_ft2, 0.0, 1e4),
            (
                "vertical_fin.lift_slope_per_rad",
                vf.lift_slope_per_rad,
                0.0,
                7.0,
            ),
            ("vertical_fin.max_lift_coeff", vf.max_lift_coeff, 0.05, 3.0),
            ("vertical_fin.arm_ft", vf.arm_ft, -100.0, 100.0),
            ("vertical_fin.height_ft", vf.height_ft, -20.0, 20.0),
            ("vertical_fin.downwash_factor", vf.downwash_factor, 0.0, 2.0),
            ("engine.max_power_hp", e.max_power_hp, 1e-3, 1e5),
            (
                "engine.transmission_efficiency",
                e.transmission_efficiency,
                0.1,
                1.0,
            ),
            (
                "atmosphere.density_slug_ft3",
                self.atmosphere.density_slug_ft3,
                1e-5,
                0.01,
            ),
            ("actuators.throttle_min", a.throttle_min, 0.0, 1.0),
            ("actuators.throttle_max", a.throttle_max, 0.0, 1.0),
            (
                "actuators.collective_min_rad",
                a.collective_min_rad,
                -0.6,
                0.6,
            ),
            (
                "actuators.collective_max_rad",
                a.collective_max_rad,
                -0.6,
                0.6,
            ),
            (
                "actuators.lon_cyclic_min_rad",
                a.lon_cyclic_min_rad,
                -0.6,
                0.6,
            ),
            (
                "actuators.lon_cyclic_max_rad",
                a.lon_cyclic_max_rad,
                -0.6,
                0.6,
            ),
            (
                "actuators.lat_cyclic_min_rad",
                a.lat_cyclic_min_rad,
                -0.6,
                0.6,
            ),
            (
                "actuators.lat_cyclic_max_rad",
                a.lat_cyclic_max_rad,
                -0.6,
                0.6,
            ),
        ];
        for (key, v, lo, hi) in ranged {
            if !in_range(v, lo, hi) {
                let reason = if v.is_finite() {
                    format!("must lie in [{lo}, {hi}] (physical range)")
                } else {
                    "must be finite".to_string()
                };
                return err(key, v, &reason);
            }
        }
        for (key, v) in [
            ("actuators.pedal_min_rad", a.pedal_min_rad),
            ("actuators.pedal_max_rad", a.pedal_max_rad),
        ] {
            if !in_range(v, -0.8, 0.8) {
                return err(key, v, "must lie in [-0.8, 0.8] rad");
            }
        }
        for (key, v) in [
            ("actuators.throttle_rate_per_s", a.throttle_rate_per_s),
            ("actuators.collective_rate_rad_s", a.collective_rate_rad_s),
            ("actuators.lon_cyclic_rate_rad_s", a.lon_cyclic_rate_rad_s),
            ("actuators.lat_cyclic_rate_rad_s", a.lat_cyclic_rate_rad_s),
            ("actuators.pedal_rate_rad_s", a.pedal_rate_rad_s),
        ] {
            if !positive(v) {
                return err(key, v, "rate limit must be positive and finite");
            }
        }
        for (key, lo, hi) in [
            ("actuators.throttle_max", a.throttle_min, a.throttle_max),
            (
                "actuators.collective_max_rad",
                a.collective_min_rad,
                a.collective_max_rad,
            ),
            (
                "actuators.lon_cyclic_max_rad",
                a.lon_cyclic_min_rad,
                a.lon_cyclic_max_rad,
            ),
            (
                "actuators.lat_cyclic_max_rad",
                a.lat_cyclic_min_rad,
                a.lat_cyclic_max_rad,
            ),
            ("actuators.pedal_max_rad", a.pedal_min_rad, a.pedal_max_rad),
        ] {
            if !(hi > lo) {
                return err(key, hi, &format!("max must exceed min ({lo})"));
            }
        }
        if !(m.ixx_slug_ft2 * m.izz_slug_ft2 > m.ixz_slug_ft2 * m.ixz_slug_ft2) {
            return err(
                "mass.ixz_slug_ft2",
                m.ixz_slug_ft2,
                "inertia matrix must be positive definite (Ixx·Izz > Ixz²)",
            );
        }
        if !(mr.radius_ft > mr.chord_ft * 2.0) {
            return err(
                "main_rotor.chord_ft",
                mr.chord_ft,
                "chord must be below half the radius",
            );
        }
        if !(tr.radius_ft > tr.chord_ft * 2.0) {
            return err(
                "tail_rotor.chord_ft",
                tr.chord_ft,
                "chord must be below half the radius",
            );
        }
        let fs = self.link_failsafe();
        for (key, v, lo, hi) in [
            (
                "link_failsafe.command_deadline_s",
                fs.command_deadline_s,
                1e-3,
                60.0,
            ),
            (
                "link_failsafe.brake_accel_ft_s2",
                fs.brake_accel_ft_s2,
                0.5,
                32.0,
            ),
            ("link_failsafe.blend_s", fs.blend_s, 0.0, 10.0),
        ] {
            if !(v >= lo && v <= hi) {
                return err(key, v, &format!("must be in [{lo}, {hi}]"));
            }
        }
        self.validate_truth(source_name)
    }

    /// The vehicle link's failsafe parameters (the defaults without a `[link_failsafe]`).
    pub fn link_failsafe(&self) -> LinkFailsafeParams {
        self.link_failsafe.clone().unwrap_or_default()
    }

    /// True when the vehicle carries the truth-model tables (flapping, bar, damper,
    /// governor, servos): the plant then has hidden states.
    pub fn has_truth_model(&self) -> bool {
        self.flapping.is_some()
    }

    fn validate_truth(&self, source_name: &str) -> Result<()> {
        let present = [
            self.flapping.is_some(),
            self.stabilizer_bar.is_some(),
            self.yaw_damper.is_some(),
            self.governor.is_some(),
            self.servos.is_some(),
        ];
        if present.iter().all(|&p| !p) {
            return Ok(());
        }
        if let Some(i) = present.iter().position(|&p| !p) {
            return Err(AmtcError::config(
                source_name,
                TRUTH_SECTIONS[i],
                "<missing>",
                format!(
                    "the truth-model tables {TRUTH_SECTIONS:?} come all together or not at all"
                ),
            ));
        }
        let (Some(f), Some(b), Some(y), Some(g), Some(s)) = (
            &self.flapping,
            &self.stabilizer_bar,
            &self.yaw_damper,
            &self.governor,
            &self.servos,
        ) else {
            return Ok(());
        };
        let ranged: [(&str, f64, f64, f64); 10] = [
            ("flapping.cross_coupling", f.cross_coupling, -2.0, 2.0),
            (
                "stabilizer_bar.time_constant_s",
                b.time_constant_s,
                0.01,
                5.0,
            ),
            ("stabilizer_bar.mixing_gain", b.mixing_gain, 0.01, 2.0),
            (
                "stabilizer_bar.direct_cyclic_fraction",
                b.direct_cyclic_fraction,
                0.0,
                1.0,
            ),
            (
                "yaw_damper.gain_rad_per_rad_s",
                y.gain_rad_per_rad_s,
                0.0,
                5.0,
            ),
            ("yaw_damper.time_constant_s", y.time_constant_s, 0.001, 2.0),
            (
                "governor.proportional_per_frac",
                g.proportional_per_frac,
                0.0,
                1e3,
            ),
            (
                "governor.integral_per_frac_s",
                g.integral_per_frac_s,
                0.0,
                1e4,
            ),
            ("servos.time_constant_s", s.time_constant_s, 0.001, 1.0),
            (
                "servos.transport_delay_s",
                s.transport_delay_s,
                0.0,
                MAX_TRANSPORT_DELAY_S,
            ),
        ];
        for (key, v, lo, hi) in ranged {
            if !in_range(v, lo, hi) {
                let reason = if v.is_finite() {
                    format!("must lie in [{lo}, {hi}] (physical range)")
                } else {
                    "must be finite".to_string()
                };
                return Err(AmtcError::config(source_name, key, v, reason));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn field_of(e: AmtcError) -> String {
        match e {
            AmtcError::Config { field, .. } => field,
            other => panic!("expected a config error, got {other:?}"),
        }
    }

    #[test]
    fn builtin_rmax_loads_at_max_takeoff_weight() {
        let p = VehicleParams::builtin("rmax").unwrap();
        assert_eq!(p.weight_lb(), 207.0);
        assert!((p.mass_slug() - 207.0 / G_FT_S2).abs() < 1e-12);
        assert!(VehicleParams::builtin("nope").is_err());
    }

    #[test]
    fn every_rmax_line_has_a_unit_and_a_source() {
        let text = include_str!("../../vehicles/rmax.toml");
        for line in text.lines() {
            let t = line.trim();
            if t.is_empty() || t.starts_with('#') || t.starts_with('[') {
                continue;
            }
            let comment = t.split_once('#').map(|(_, c)| c).unwrap_or("");
            assert!(
                comment.contains("published") || comment.contains("estimate"),
                "no source on line: {line}"
            );
        }
    }

    #[test]
    fn toml_round_trip() {
        let p = VehicleParams::builtin("rmax").unwrap();
        let text = p.to_toml_string().unwrap();
        let q = VehicleParams::from_toml_str(&text, "round trip").unwrap();
        assert_eq!(p, q);
    }

    fn rmax_text() -> &'static str {
        include_str!("../../vehicles/rmax.toml")
    }

    #[test]
    fn unknown_key_is_named() {
        let text = rmax_text().replace("[main_rotor]", "[main_rotor]\nradius_m = 1.5");
        let e = VehicleParams::from_toml_str(&text, "t.toml").unwrap_err();
        assert_eq!(field_of(e), "main_rotor.radius_m");
        let text = format!("{}\n[wings]\nspan_ft = 3.0\n", rmax_text());
        let e = VehicleParams::from_toml_str(&text, "t.toml").unwrap_err();
        assert_eq!(field_of(e), "wings");
    }

    #[test]
    fn missing_key_is_named() {
        let text: String = rmax_text()
            .lines()
            .filter(|l| !l.trim_start().starts_with("chord_ft"))
            .map(|l| format!("{l}\n"))
            .collect();
        let e = VehicleParams::from_toml_str(&text, "t.toml").unwrap_err();
        assert_eq!(field_of(e), "main_rotor.chord_ft");
    }

    #[test]
    fn nan_negative_and_inverted_values_are_rejected() {
        let mut p = VehicleParams::builtin("rmax").unwrap();
        p.main_rotor.radius_ft = f64::NAN;
        let text = p.to_toml_string().unwrap();
        let e = VehicleParams::from_toml_str(&text, "t.toml").unwrap_err();
        assert_eq!(field_of(e), "main_rotor.radius_ft");

        let p0 = VehicleParams::builtin("rmax").unwrap();
        let e = p0.with_weight_lb(-3.0).unwrap_err();
        assert_eq!(field_of(e), "mass.weight_lb");
        let mut p = p0.clone();
        p.mass.iyy_slug_ft2 = 0.0;
        assert_eq!(field_of(p.validate("x").unwrap_err()), "mass.iyy_slug_ft2");
        let mut p = p0.clone();
        p.actuators.collective_min_rad = 0.4;
        p.actuators.collective_max_rad = 0.3;
        assert_eq!(
            field_of(p.validate("x").unwrap_err()),
            "actuators.collective_max_rad"
        );
        let mut p = p0.clone();
        p.actuators.pedal_rate_rad_s = 0.0;
        assert_eq!(
            field_of(p.validate("x").unwrap_err()),
            "actuators.pedal_rate_rad_s"
        );
        let mut p = p0;
        p.engine.max_power_hp = f64::INFINITY;
        assert_eq!(
            field_of(p.validate("x").unwrap_err()),
            "engine.max_power_hp"
        );
    }

    #[test]
    fn weight_change_keeps_inertia() {
        let p = VehicleParams::builtin("rmax").unwrap();
        let q = p.with_weight_lb(150.0).unwrap();
        assert_eq!(q.weight_lb(), 150.0);
        assert_eq!(q.mass.iyy_slug_ft2, p.mass.iyy_slug_ft2);
    }
}
