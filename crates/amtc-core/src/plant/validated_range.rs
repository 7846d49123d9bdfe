//! The plant's validated range: the disturbances and weights a vehicle file's model has
//! been checked to fly in (SPEC §3 disturbances; issue 13, scenario plausibility).
//!
//! A vehicle TOML may carry a `[validated_range]` table beside its model tables; it is
//! not part of the model ([`crate::plant::vehicle::VehicleParams`] ignores it), it bounds what a
//! scenario may ask of the model: steady wind, Dryden turbulence intensity, and the gross
//! weight a sequence of payload events may reach. Without the table the defaults below
//! apply — the range measured for the shipped RMax-class model (`docs/hardening.md`).
//!
//! ```toml
//! [validated_range]
//! max_steady_wind_ft_s = 30.0          # ft/s; |steady wind| the model was flown in
//! max_turbulence_ft_s = 6.0            # ft/s; Dryden σ the model was flown in
//! min_weight_lb = 141.0                # lbf; empty weight
//! max_weight_lb = 240.0                # lbf; heaviest gross weight with a hover trim margin
//! ```

use serde::{Deserialize, Serialize};

use crate::error::{AmtcError, Result};

/// Name of the table in a vehicle file.
pub const SECTION: &str = "validated_range";

/// Disturbances and weights within which the vehicle model is validated.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ValidatedRange {
    /// Largest steady wind speed, ft/s.
    #[serde(default = "default_max_steady_wind_ft_s")]
    pub max_steady_wind_ft_s: f64,
    /// Largest Dryden turbulence intensity σ, ft/s.
    #[serde(default = "default_max_turbulence_ft_s")]
    pub max_turbulence_ft_s: f64,
    /// Lightest gross weight, lbf.
    #[serde(default = "default_min_weight_lb")]
    pub min_weight_lb: f64,
    /// Heaviest gross weight, lbf.
    #[serde(default = "default_max_weight_lb")]
    pub max_weight_lb: f64,
}

fn default_max_steady_wind_ft_s() -> f64 {
    30.0
}
fn default_max_turbulence_ft_s() -> f64 {
    6.0
}
fn default_min_weight_lb() -> f64 {
    141.0
}
fn default_max_weight_lb() -> f64 {
    240.0
}

impl Default for ValidatedRange {
    fn default() -> Self {
        ValidatedRange {
            max_steady_wind_ft_s: default_max_steady_wind_ft_s(),
            max_turbulence_ft_s: default_max_turbulence_ft_s(),
            min_weight_lb: default_min_weight_lb(),
            max_weight_lb: default_max_weight_lb(),
        }
    }
}

impl ValidatedRange {
    /// The `[validated_range]` table of a vehicle file's text (defaults without one).
    ///
    /// # Errors
    /// [`AmtcError::Config`] naming `validated_range.<key>` for a TOML syntax error, an
    /// unknown key, a value of the wrong type, a non-finite or out-of-order value.
    pub fn from_toml_str(text: &str, source_name: &str) -> Result<ValidatedRange> {
        let table: toml::Table = text.parse().map_err(|e: toml::de::Error| {
            AmtcError::config(
                source_name,
                "<toml>",
                "",
                e.to_string().trim().replace('\n', " "),
            )
        })?;
        let Some(value) = table.get(SECTION) else {
            return Ok(ValidatedRange::default());
        };
        let r = ValidatedRange::deserialize(value.clone()).map_err(|e| {
            AmtcError::config(
                source_name,
                SECTION,
                "",
                e.to_string().trim().replace('\n', " "),
            )
        })?;
        r.validate(source_name)?;
        Ok(r)
    }

    /// The range of a vehicle shipped with the crate (`"rmax"`).
    ///
    /// # Errors
    /// [`AmtcError::Config`] for an unknown name.
    pub fn builtin(name: &str) -> Result<ValidatedRange> {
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

    /// Check every bound is finite and in range, and the weights ordered.
    ///
    /// # Errors
    /// [`AmtcError::Config`] naming the key.
    pub fn validate(&self, source_name: &str) -> Result<()> {
        let ranged = [
            (
                "max_steady_wind_ft_s",
                self.max_steady_wind_ft_s,
                0.0,
                200.0,
            ),
            ("max_turbulence_ft_s", self.max_turbulence_ft_s, 0.0, 50.0),
            ("min_weight_lb", self.min_weight_lb, 1e-3, 1e5),
            ("max_weight_lb", self.max_weight_lb, 1e-3, 1e5),
        ];
        for (key, v, lo, hi) in ranged {
            // Written so that NaN fails.
            if !(v >= lo && v <= hi) {
                return Err(AmtcError::config(
                    source_name,
                    format!("{SECTION}.{key}"),
                    v,
                    format!("must be in [{lo}, {hi}]"),
                ));
            }
        }
        if !(self.max_weight_lb > self.min_weight_lb) {
            return Err(AmtcError::config(
                source_name,
                format!("{SECTION}.max_weight_lb"),
                self.max_weight_lb,
                format!("must exceed min_weight_lb {}", self.min_weight_lb),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_without_the_table_and_the_shipped_file_parses() {
        assert_eq!(
            ValidatedRange::from_toml_str("[mass]\nweight_lb = 1.0\n", "t").unwrap(),
            ValidatedRange::default()
        );
        let r = ValidatedRange::from_toml_str(include_str!("../../vehicles/rmax.toml"), "rmax")
            .unwrap();
        assert!(r.max_turbulence_ft_s > 0.0 && r.max_weight_lb > r.min_weight_lb);
        assert!(crate::plant::vehicle::VehicleParams::from_toml_str(
            include_str!("../../vehicles/rmax.toml"),
            "rmax"
        )
        .is_ok());
    }

    #[test]
    fn bad_values_are_named() {
        let e = ValidatedRange::from_toml_str(
            "[validated_range]\nmax_turbulence_ft_s = nan\n",
            "t.toml",
        )
        .unwrap_err();
        assert!(
            e.to_string()
                .contains("validated_range.max_turbulence_ft_s"),
            "{e}"
        );
        let e =
            ValidatedRange::from_toml_str("[validated_range]\nmin_weight_lb = 300.0\n", "t.toml")
                .unwrap_err();
        assert!(e.to_string().contains("max_weight_lb"), "{e}");
        let e = ValidatedRange::from_toml_str("[validated_range]\nbogus = 1.0\n", "t.toml")
            .unwrap_err();
        assert!(e.to_string().contains("bogus"), "{e}");
    }
}
