"""Names of the flight's signals: the 13 state components and 5 actuators of SPEC §2 and
the columns of the flight log. One definition, shared by scenarios, metrics, reports and
the distributed runner."""

from __future__ import annotations

__all__ = ["ACTUATOR_NAMES", "LOG_COLUMNS", "STATE_NAMES"]

#: The 13 state components (SPEC §2), with units.
STATE_NAMES: tuple[str, ...] = (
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
)

#: The 5 actuators (SPEC §2), with units.
ACTUATOR_NAMES: tuple[str, ...] = (
    "throttle",
    "collective_rad",
    "lon_cyclic_rad",
    "lat_cyclic_rad",
    "pedal_rad",
)

#: Columns of the flight log CSV, in order.
LOG_COLUMNS: tuple[str, ...] = (
    ("t_s",)
    + STATE_NAMES
    + tuple(f"xd_{n}" for n in STATE_NAMES)
    + tuple(f"u_{n}" for n in ACTUATOR_NAMES)
    + ("mode", "alpha", "task_id")
    + tuple(f"sat_{i}" for i in range(5))
    + ("apm_error",)
)
