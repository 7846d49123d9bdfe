//! The 13-element state and 5-element actuator vector of SPEC §2.
//!
//! `x = [x, y, z, φ, θ, ψ, ẋ, ẏ, ż, φ̇, θ̇, ψ̇, Ω]`: NED position (ft), Euler angles 3-2-1
//! (rad), NED velocity (ft/s), Euler-angle rates (rad/s, not body rates), rotor speed (rpm).
//! `u = [δt, δc, δmp, δmr, δp]`: throttle (0..1), main collective, longitudinal cyclic,
//! lateral cyclic, tail collective (rad).

use nalgebra::{SMatrix, SVector, Vector3};

/// Number of state elements.
pub const NX: usize = 13;
/// Number of actuators.
pub const NU: usize = 5;

/// The 13-element state.
pub type State = SVector<f64, NX>;
/// The 5-element actuator vector.
pub type Input = SVector<f64, NU>;
/// A 3-vector (NED or body, as the name says).
pub type Vec3 = Vector3<f64>;
/// State Jacobian.
pub type MatA = SMatrix<f64, NX, NX>;
/// Input Jacobian.
pub type MatB = SMatrix<f64, NX, NU>;
/// Gain matrix `u = K e`.
pub type MatK = SMatrix<f64, NU, NX>;

/// Indices into [`State`].
pub mod ix {
    pub const X: usize = 0;
    pub const Y: usize = 1;
    pub const Z: usize = 2;
    pub const PHI: usize = 3;
    pub const THETA: usize = 4;
    pub const PSI: usize = 5;
    pub const VX: usize = 6;
    pub const VY: usize = 7;
    pub const VZ: usize = 8;
    pub const PHI_DOT: usize = 9;
    pub const THETA_DOT: usize = 10;
    pub const PSI_DOT: usize = 11;
    pub const RPM: usize = 12;
    /// Every index by name (exported to Python as `amtc._core.STATE_INDEX`).
    pub const ALL: [(&str, usize); 13] = [
        ("X", X),
        ("Y", Y),
        ("Z", Z),
        ("PHI", PHI),
        ("THETA", THETA),
        ("PSI", PSI),
        ("VX", VX),
        ("VY", VY),
        ("VZ", VZ),
        ("PHI_DOT", PHI_DOT),
        ("THETA_DOT", THETA_DOT),
        ("PSI_DOT", PSI_DOT),
        ("RPM", RPM),
    ];
}

/// Indices into [`Input`].
pub mod iu {
    pub const THROTTLE: usize = 0;
    pub const COLLECTIVE: usize = 1;
    pub const LON_CYCLIC: usize = 2;
    pub const LAT_CYCLIC: usize = 3;
    pub const PEDAL: usize = 4;
}

/// Names of the state elements, as used in logs and Python.
pub const STATE_NAMES: [&str; NX] = [
    "x_ft",
    "y_ft",
    "z_ft",
    "phi_rad",
    "theta_rad",
    "psi_rad",
    "vx_ft_s",
    "vy_ft_s",
    "vz_ft_s",
    "phi_dot_rad_s",
    "theta_dot_rad_s",
    "psi_dot_rad_s",
    "rotor_rpm",
];

/// Names of the actuators, as used in logs and Python.
pub const INPUT_NAMES: [&str; NU] = [
    "throttle",
    "collective_rad",
    "lon_cyclic_rad",
    "lat_cyclic_rad",
    "pedal_rad",
];

/// True when every element is finite.
#[inline]
pub fn all_finite<const N: usize>(v: &SVector<f64, N>) -> bool {
    v.iter().all(|a| a.is_finite())
}
