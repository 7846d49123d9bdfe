//! Unit conversions, used only at I/O edges (SPEC §2: ft, slug, lbf, s, rad, rpm inside).

/// Feet per metre.
pub const FT_PER_M: f64 = 1.0 / 0.3048;
/// Radians per degree.
pub const RAD_PER_DEG: f64 = std::f64::consts::PI / 180.0;
/// Degrees per radian.
pub const DEG_PER_RAD: f64 = 180.0 / std::f64::consts::PI;
/// (rad/s) per rpm.
pub const RAD_S_PER_RPM: f64 = 2.0 * std::f64::consts::PI / 60.0;
/// rpm per (rad/s).
pub const RPM_PER_RAD_S: f64 = 60.0 / (2.0 * std::f64::consts::PI);
/// ft·lbf/s per horsepower.
pub const FT_LBF_S_PER_HP: f64 = 550.0;
/// Standard gravity, ft/s².
pub const G_FT_S2: f64 = 32.174;
/// Sea-level standard air density, slug/ft³.
pub const RHO_SL_SLUG_FT3: f64 = 0.002_376_9;
/// Pounds (mass, at standard gravity) per slug: weight in lbf = mass in slug × g.
pub const LB_PER_SLUG: f64 = G_FT_S2;
