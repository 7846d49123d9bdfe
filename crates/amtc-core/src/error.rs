//! The crate's one error enum. The Python bindings map it onto
//! `AmtcError` → `ConfigError(ValueError)`, `InfeasibleError`, `SolverError(ArithmeticError)`.

use thiserror::Error;

/// Every error amtc-core returns.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum AmtcError {
    /// A configuration value (vehicle file, scenario, mode set, command) is invalid.
    /// `field` is a dotted key path (e.g. `rotor.radius_ft` or `sections[0].commands[2].goto.speed_ft_s`).
    #[error("{source_name}: {field} = {value}: {reason}")]
    Config {
        /// File or object the value came from (e.g. `vehicles/rmax.toml`, `mission`).
        source_name: String,
        /// Dotted key path of the offending field.
        field: String,
        /// The offending value, as text.
        value: String,
        /// Why it is rejected.
        reason: String,
    },
    /// A problem has no solution within the limits (e.g. no trim).
    #[error("infeasible: {0}")]
    Infeasible(String),
    /// A numerical solver failed (singular matrix, non-finite result).
    #[error("solver: {0}")]
    Solver(String),
}

impl AmtcError {
    /// Shorthand for a [`AmtcError::Config`] error.
    pub fn config(
        source_name: impl Into<String>,
        field: impl Into<String>,
        value: impl std::fmt::Display,
        reason: impl Into<String>,
    ) -> Self {
        AmtcError::Config {
            source_name: source_name.into(),
            field: field.into(),
            value: value.to_string(),
            reason: reason.into(),
        }
    }
}

/// Result with [`AmtcError`].
pub type Result<T> = std::result::Result<T, AmtcError>;

/// Range check written so that NaN fails: `lo <= v && v <= hi`.
#[inline]
pub fn in_range(v: f64, lo: f64, hi: f64) -> bool {
    v >= lo && v <= hi
}

/// `v > 0` and finite (NaN and ±∞ fail).
#[inline]
pub fn positive(v: f64) -> bool {
    v > 0.0 && v.is_finite()
}
