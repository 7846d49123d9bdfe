"""Integral action for the local controllers (LQI, SPEC §6).

Each local design is augmented with the integrated tracking error of the heading-frame
position (along-track x, cross-track y, height z) and of the heading ψ,
``ξ(k+1) = ξ(k) + dt · C e(k)`` with ``e = x_d − x`` (after the heading transform) and ``C``
picking rows :data:`XI_ROWS`. With the deviation ``δx = x − x_trim = −e`` and ``η = −ξ`` the
augmented model is ``[δx; η](k+1) = [[Φ, 0], [dt C, I]] [δx; η](k) + [[Γ], [0]] δu(k)``;
``dlqr`` on it with ``Q_a = diag(Q, Q_ξ)`` gives ``δu = −K_x δx − K_η η = K_x e + K_η ξ``,
so the law is ``u = K e + K_I ξ + u_trim`` with ``K = K_x`` and ``K_I = K_η``.

The integral weights :data:`DEFAULT_XI_DEVIATION` are deviations of ξ (ft·s, rad·s) one
would accept, as for ``Q``: large enough that the integrator removes a steady error (a
payload, a model mismatch, a steady wind) within some 10 s without eating into the phase
margin of the position loop. The run-time side (anti-windup, one ξ shared by every mode)
is in the Rust core (``control.rs``, ``Integrator``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from amtc.design import dlqr

__all__ = [
    "DEFAULT_XI_DEVIATION",
    "DEFAULT_XI_LIMIT",
    "XI_ROWS",
    "LqiDesign",
    "design_dict",
    "design_lqi",
    "integral_config_from",
]

#: Rows of the 13-state the integrator integrates: x, y, z (heading frame), ψ.
XI_ROWS: tuple[int, ...] = (0, 1, 2, 5)
#: Acceptable integrated errors, ft·s (x, y, z) and rad·s (ψ).
DEFAULT_XI_DEVIATION = np.array([6.0, 6.0, 3.0, 0.6])
#: Anti-windup bound on |ξ| per component, ft·s and rad·s.
DEFAULT_XI_LIMIT = np.array([60.0, 60.0, 40.0, 3.0])


@dataclass(frozen=True)
class LqiDesign:
    """The LQI gains of one mode: ``K`` (5×13) on the error, ``K_I`` (5×4) on ξ, the
    augmented Riccati solution ``S`` (17×17) and the closed-loop eigenvalues ``E``."""

    K: NDArray[np.float64]
    K_I: NDArray[np.float64]
    S: NDArray[np.float64]
    E: NDArray[np.complex128]


def design_lqi(
    Phi: NDArray[np.float64],
    Gamma: NDArray[np.float64],
    Q: NDArray[np.float64],
    R: NDArray[np.float64],
    dt: float,
    *,
    xi_deviation: NDArray[np.float64] | None = None,
) -> LqiDesign:
    """LQI gains for the discretized model ``(Φ, Γ)`` at sample time ``dt``.

    Raises
    ------
    SolverError
        The augmented problem has no stabilizing solution (from :func:`amtc.design.dlqr`).
    """
    nx, nu = Gamma.shape
    dev = DEFAULT_XI_DEVIATION if xi_deviation is None else np.asarray(xi_deviation, dtype=float)
    ni = len(XI_ROWS)
    C = np.zeros((ni, nx))
    for r, row in enumerate(XI_ROWS):
        C[r, row] = 1.0
    Pa = np.block([[Phi, np.zeros((nx, ni))], [dt * C, np.eye(ni)]])
    Ga = np.vstack([Gamma, np.zeros((ni, nu))])
    Qa = np.zeros((nx + ni, nx + ni))
    Qa[:nx, :nx] = Q
    Qa[nx:, nx:] = np.diag(1.0 / dev**2)
    K, S, E = dlqr(Pa, Ga, Qa, R)
    return LqiDesign(K=K[:, :nx], K_I=K[:, nx:], S=S, E=E)


def design_dict(local: Any, *, xi_deviation: NDArray[np.float64] | None = None) -> dict[str, Any]:
    """A mode's LQI design as the design file stores it (``local`` an
    :class:`amtc.design.LocalDesign`): ``k`` (5×13), ``k_i`` (5×4), ``xi_deviation`` and
    ``s``, the plain LQR's Riccati matrix (13×13, the adaptation's terminal cost)."""
    d = design_lqi(local.Phi, local.Gamma, local.Q, local.R, local.dt, xi_deviation=xi_deviation)
    dev = DEFAULT_XI_DEVIATION if xi_deviation is None else np.asarray(xi_deviation, dtype=float)
    return {
        "k": d.K.tolist(),
        "k_i": d.K_I.tolist(),
        "xi_deviation": dev.tolist(),
        "s": np.asarray(local.S).tolist(),
        "closed_loop_eigenvalues": [[float(e.real), float(e.imag)] for e in d.E],
    }


def integral_config_from(d: dict[str, Any], *, dt_s: float, u_min: Any, u_max: Any) -> dict[str, Any]:
    """The native ``ModeDesign.integral`` block from a stored :func:`design_dict`."""
    return {
        "k_i": [list(map(float, r)) for r in d["k_i"]],
        "dt_s": float(dt_s),
        "xi_limit": DEFAULT_XI_LIMIT.tolist(),
        "u_min": [float(v) for v in u_min],
        "u_max": [float(v) for v in u_max],
    }
