"""Hold a trim under one local controller on the nonlinear plant (``amtc hold``).

The local LQR of the speed's mode (SPEC §6) flies the plant from a start perturbed in
position, heading and speed; the set point is the trim, its position moving with the
trim velocity. The loop itself runs in the native core (:func:`amtc._core.fly_hold`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from amtc import _core, design
from amtc.schema import IX, POS, VEL


@dataclass(frozen=True)
class HoldResult:
    """Error magnitudes of a hold: at the end and the largest over the run."""

    t_s: np.ndarray
    x: np.ndarray
    x_d: np.ndarray
    u: np.ndarray
    saturated: np.ndarray
    position_error_ft: np.ndarray
    speed_error_ft_s: np.ndarray
    heading_error_deg: np.ndarray

    @property
    def saturated_fraction(self) -> float:
        return float(np.mean(self.saturated)) if self.saturated.size else 0.0

    def to_dict(self) -> dict:
        """The JSON object ``amtc hold --json`` prints."""
        return {
            "final": {
                "position_ft": float(self.position_error_ft[-1]),
                "speed_ft_s": float(self.speed_error_ft_s[-1]),
                "heading_deg": float(self.heading_error_deg[-1]),
            },
            "max": {
                "position_ft": float(np.max(self.position_error_ft)),
                "speed_ft_s": float(np.max(self.speed_error_ft_s)),
                "heading_deg": float(np.max(self.heading_error_deg)),
            },
            "saturated_fraction": self.saturated_fraction,
            "seconds": float(self.t_s[-1]),
        }


def fly_hold(
    speed_ft_s: float,
    *,
    seconds: float = 20.0,
    heading_deg: float = 0.0,
    offset_ft: float = 5.0,
    heading_error_deg: float = 5.0,
    speed_error_ft_s: float = 2.0,
    dt: float = 0.02,
    vehicle: str = "rmax",
) -> HoldResult:
    """Hold the trim at ``speed_ft_s`` and ``heading_deg`` from a perturbed start.

    The start is the trim moved by ``offset_ft`` (split equally over north, east and
    down), turned to ``heading_deg − heading_error_deg``, and flying ``speed_error_ft_s``
    faster along the reference heading. Errors are magnitudes: 3-D position distance,
    velocity-vector difference, and wrapped heading difference.
    """
    heli = design.load_vehicle(vehicle)
    local = design.design_local_controller("hold", speed_ft_s, dt=dt, vehicle=heli)
    ref = design.trim(speed_ft_s, heading_deg=heading_deg, vehicle=heli)
    x_ref = ref.x.copy()
    x0 = x_ref.copy()
    x0[POS] += offset_ft / np.sqrt(3.0)
    psi_ref = np.radians(heading_deg)
    x0[IX["PSI"]] = _core.wrap_pi(psi_ref - np.radians(heading_error_deg))
    x0[IX["VX"]] += speed_error_ft_s * np.cos(psi_ref)
    x0[7] += speed_error_ft_s * np.sin(psi_ref)
    run = _core.fly_hold(heli, local.K, local.trim.x, local.trim.u, x0, x_ref, float(seconds), float(dt))
    x, xd = np.asarray(run["x"]), np.asarray(run["x_d"])
    pos = np.linalg.norm(x[:, POS] - xd[:, POS], axis=1)
    spd = np.linalg.norm(x[:, VEL] - xd[:, VEL], axis=1)
    hdg = np.abs(np.degrees([_core.wrap_pi(a) for a in x[:, IX["PSI"]] - xd[:, IX["PSI"]]]))
    return HoldResult(
        t_s=np.asarray(run["t_s"]),
        x=x,
        x_d=xd,
        u=np.asarray(run["u"]),
        saturated=np.asarray(run["saturated"], dtype=bool),
        position_error_ft=pos,
        speed_error_ft_s=spd,
        heading_error_deg=hdg,
    )
