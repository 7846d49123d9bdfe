"""Input feed-forward from the trajectory (SPEC §5; issue 11 on the truth model).

The attitude set point carries the tilt an acceleration needs; what it cannot carry is the
actuator offset that makes the vehicle FOLLOW an attitude rate: the rotor's rate damping
(flapping, hub spring, stabilizer bar) needs a steady cyclic per rad/s, which a law
``u = K e + u_trim`` only produces through an attitude-rate error. The feed-forward is the
design model's inverse on five rows of ``ẋ`` — heave, the three Euler accelerations and the
rotor-speed derivative, one per actuator — ``δu_ff = B_r⁻¹ (ẋ_d,r − A_r δx_d)``, with
``(A, B)`` the continuous linearization at each mode's trim (:func:`amtc.design.linearize`)
interpolated in the set point's speed at run time. The forward and lateral accelerations are
left to the attitude set point (they follow from the tilt).

The run-time side (extrapolation by ``lead_s``, heading frame, limits) is the Rust core's
``InputFeedForward``, added to every controller's command in the controller box, so every
controller gets the same feed-forward.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from amtc import design
from amtc.schema import IX

__all__ = ["FF_ROWS", "DEFAULT_LIMIT_FRACTION", "feedforward_point", "feedforward_config"]

#: Rows of ``ẋ`` inverted (as the native ``FF_ROWS``): heave, Euler accelerations, rotor speed.
FF_ROWS: tuple[int, ...] = (IX["VZ"], IX["PHI_DOT"], IX["THETA_DOT"], IX["PSI_DOT"], IX["RPM"])
#: Bound on |δu_ff| per actuator as a fraction of its range.
DEFAULT_LIMIT_FRACTION = 0.1


def feedforward_point(x_trim: Any, u_trim: Any, speed_ft_s: float, *, vehicle: Any) -> dict[str, Any]:
    """One design point: ``P = B_r⁻¹`` and ``PA = B_r⁻¹ A_r`` at the trim ``(x_trim, u_trim)``."""
    A, B = design.linearize(np.asarray(x_trim, dtype=float), np.asarray(u_trim, dtype=float), vehicle=vehicle)
    rows = list(FF_ROWS)
    P = np.linalg.inv(B[rows, :])
    return {
        "speed_ft_s": float(speed_ft_s),
        "x_trim": [float(v) for v in x_trim],
        "p": P.tolist(),
        "pa": (P @ A[rows, :]).tolist(),
    }


def feedforward_config(modes: list[dict[str, Any]], *, vehicle: Any, dt_s: float, lead_s: float,
                       limit_fraction: float = DEFAULT_LIMIT_FRACTION) -> dict[str, Any]:
    """The native ``input_feedforward`` block from a design's modes (``x_trim``, ``u_trim``,
    ``speed_ft_s``), ascending in speed."""
    heli = design.load_vehicle(vehicle)
    lim = heli.limits()
    span = np.asarray(lim["max"], dtype=float) - np.asarray(lim["min"], dtype=float)
    pts = [feedforward_point(m["x_trim"], m["u_trim"], m["speed_ft_s"], vehicle=heli)
           for m in sorted(modes, key=lambda m: m["speed_ft_s"])]
    return {
        "points": pts,
        "dt_s": float(dt_s),
        "lead_s": float(lead_s),
        "limit": (limit_fraction * span).tolist(),
    }
