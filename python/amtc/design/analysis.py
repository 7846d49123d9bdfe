"""Analysis on the truth model (issue 10): full linearization, loop margins, validation.

The controllers see only the 13-element ``x`` (SPEC §2) and are designed on the reduced
(residualized-rotor) model that :func:`amtc.design.linearize` differentiates. Their loops
are judged here on the FULL model: ``x`` plus the plant's hidden states (flapping, bar,
servos, yaw gyro, governor), with the transport delay exact in discrete time.

- :func:`linearize_full` — central-difference ``(A, B)`` of the full model about a trim,
  the hidden states at rest; ``B`` is with respect to the servo-input command.
- :func:`loop_margins` — loop-at-a-time gain and phase margins at each actuator, the loop
  broken at the plant input with the other four closed, on the zero-order-hold
  discretization at the control period with the delay as ``z⁻ⁿ`` (python-control's
  ``stability_margins``).
- :func:`validate` — hover derivatives against the identified Yamaha R-50 (Mettler,
  Tischler & Kanade, CMU-RI-TR-00-03).
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence

import numpy as np

from amtc import design
from amtc.errors import SolverError

#: Typical magnitudes of the hidden states for finite-difference steps: flapping and bar
#: 0.01 rad, servos as the inputs, gyro 0.1 rad/s, governor integrator 0.1.
HIDDEN_SCALE = np.array([0.01, 0.01, 0.01, 0.01, 0.1, 0.05, 0.05, 0.05, 0.05, 0.1, 0.1])

#: Hidden-state indices (as the native ``HIDDEN_NAMES``).
IH_A1, IH_B1, IH_BAR_C, IH_BAR_D = 0, 1, 2, 3
IH_GYRO = 9

#: Margins a loop must show on the truth model (issue 10).
MIN_GAIN_MARGIN_DB = 6.0
MIN_PHASE_MARGIN_DEG = 45.0

#: Identified R-50 hover figures (units /s², /s, s); see :func:`validate`.
R50 = {
    "L_b": 166.0,
    "M_a": 83.0,
    "tau_f": 0.046,
    "tau_s": 0.34,
    "Z_w": -0.614,
    "N_r": -4.13,
    "X_u": -0.0505,
    "Y_v": -0.154,
}
R50["L_p"] = -R50["L_b"] * R50["tau_f"]
R50["M_q"] = -R50["M_a"] * R50["tau_f"]


def full_state_names(vehicle="rmax") -> list[str]:
    heli = design.load_vehicle(vehicle)
    return list(design.STATE_NAMES) + list(heli.hidden_names)


def linearize_full(
    x: np.ndarray,
    u: np.ndarray,
    *,
    vehicle="rmax",
    wind_ned_ft_s: Sequence[float] = (0.0, 0.0, 0.0),
    rel_step: float = 1e-4,
) -> tuple[np.ndarray, np.ndarray]:
    """Continuous ``(A, B)`` of the full model at ``(x, u)`` with the hidden states at rest.

    Without the truth-model tables this is :func:`amtc.design.linearize` (13 states).
    """
    heli = design.load_vehicle(vehicle)
    if not heli.hidden_names:
        return design.linearize(x, u, vehicle=heli, wind_ned_ft_s=wind_ned_ft_s, rel_step=rel_step)
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    wind = np.asarray(wind_ned_ft_s, dtype=float)
    xf = np.concatenate([x, heli.equilibrium_hidden(x, u, wind)])
    n = xf.size
    scale = np.concatenate([design.STATE_SCALE, HIDDEN_SCALE])
    A = np.empty((n, n))
    B = np.empty((n, design.NU))
    for j in range(n):
        h = rel_step * scale[j]
        xp, xm = xf.copy(), xf.copy()
        xp[j] += h
        xm[j] -= h
        A[:, j] = (heli.derivatives_full(xp, u, wind) - heli.derivatives_full(xm, u, wind)) / (2 * h)
    for j in range(design.NU):
        h = rel_step * design.INPUT_SCALE[j]
        up, um = u.copy(), u.copy()
        up[j] += h
        um[j] -= h
        B[:, j] = (heli.derivatives_full(xf, up, wind) - heli.derivatives_full(xf, um, wind)) / (2 * h)
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B))):
        raise SolverError("linearize --full: non-finite derivative")
    return A, B


def delay_periods(delay_s: float, dt: float) -> int:
    """Whole control periods the loop carries for a transport delay (rounded up, so a
    delay that is not a multiple of ``dt`` is judged conservatively)."""
    return int(np.ceil(delay_s / dt - 1e-9)) if delay_s > 0 else 0


def loop_system(A: np.ndarray, B: np.ndarray, K: np.ndarray, dt: float, n_delay: int):
    """Discrete loop ``(Φa, Γa, Ca)``: command ``v`` → delay line → plant → ``y = K x13``,
    so that the closed loop is ``v = −y`` (the law ``u = u_trim − K δx``)."""
    Phi, Gam = design.discretize(A, B, dt)
    n, nu = Phi.shape[0], Gam.shape[1]
    nd = nu * n_delay
    Pa = np.zeros((n + nd, n + nd))
    Ga = np.zeros((n + nd, nu))
    Pa[:n, :n] = Phi
    if n_delay == 0:
        Ga[:n, :] = Gam
    else:
        Pa[:n, n + nd - nu :] = Gam  # the oldest command drives the plant
        Ga[n : n + nu, :] = np.eye(nu)  # the newest enters the line
        for i in range(1, n_delay):
            Pa[n + i * nu : n + (i + 1) * nu, n + (i - 1) * nu : n + i * nu] = np.eye(nu)
    Ca = np.zeros((nu, n + nd))
    Ca[:, : design.NX] = K
    return Pa, Ga, Ca


def loop_margins(A: np.ndarray, B: np.ndarray, K: np.ndarray, dt: float, n_delay: int) -> dict:
    """Loop-at-a-time margins at each actuator (others closed) and closed-loop stability.

    Returns ``{"loops": [{"actuator", "gain_margin_db", "phase_margin_deg",
    "crossover_rad_s"}], "closed_loop_stable": bool, "spectral_radius": float}``; a gain
    margin with no phase crossover is ``None`` (infinite), a phase margin with no gain
    crossover is ``None`` (the loop gain never reaches 1).
    """
    import control

    Pa, Ga, Ca = loop_system(A, B, K, dt, n_delay)
    nu = Ga.shape[1]
    rho = float(np.max(np.abs(np.linalg.eigvals(Pa - Ga @ Ca))))
    loops = []
    for i in range(nu):
        others = [j for j in range(nu) if j != i]
        Acl = Pa - Ga[:, others] @ Ca[others, :]
        sys_i = control.ss(Acl, Ga[:, [i]], Ca[[i], :], np.zeros((1, 1)), dt)
        # The loop's frequency response by state-space evaluation on a dense grid up to
        # Nyquist (a transfer-function form of a 30-state loop is ill-conditioned), then
        # python-control's margins on that response.
        omega = np.logspace(-3, np.log10(np.pi / dt), 4000)[:-1]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            gm, pm, _sm, wpc, wgc, _wms = control.stability_margins(control.frd(sys_i, omega))
        gm_db = None if not np.isfinite(gm) else float(20.0 * np.log10(gm)) if gm > 0 else float("-inf")
        pm_deg = None if not np.isfinite(pm) else float(pm)
        loops.append(
            {
                "actuator": design.INPUT_NAMES[i],
                "gain_margin_db": gm_db,
                "phase_margin_deg": pm_deg,
                "crossover_rad_s": None if not np.isfinite(wgc) else float(wgc),
            }
        )
    return {"loops": loops, "closed_loop_stable": rho < 1.0, "spectral_radius": rho}


def margins(
    speed_ft_s: float,
    *,
    vehicle="rmax",
    dt: float = 0.02,
    Q: np.ndarray | None = None,
    R: np.ndarray | None = None,
) -> dict:
    """Margins of the local LQR at ``speed_ft_s`` (default weights unless given) on the
    full linearization: the JSON object ``amtc margins --json`` prints."""
    heli = design.load_vehicle(vehicle)
    local = design.design_local_controller("margins", speed_ft_s, dt=dt, Q=Q, R=R, vehicle=heli)
    A, B = linearize_full(local.trim.x, local.trim.u, vehicle=heli)
    n_delay = delay_periods(heli.transport_delay_s, dt)
    out = loop_margins(A, B, local.K, dt, n_delay)
    return {
        "speed_ft_s": float(speed_ft_s),
        "dt_s": dt,
        "delay_periods": n_delay,
        "full_states": int(A.shape[0]),
        **out,
    }


def meets_margins(result: dict) -> bool:
    """Every loop ≥ :data:`MIN_GAIN_MARGIN_DB` and ≥ :data:`MIN_PHASE_MARGIN_DEG`, closed
    loop stable (an infinite margin counts as met)."""
    if not result["closed_loop_stable"]:
        return False
    for lp in result["loops"]:
        gm, pm = lp["gain_margin_db"], lp["phase_margin_deg"]
        if gm is not None and gm < MIN_GAIN_MARGIN_DB:
            return False
        if pm is not None and pm < MIN_PHASE_MARGIN_DEG:
            return False
    return True


def _schur(A: np.ndarray, keep: list[int], drop: list[int]) -> np.ndarray:
    """Residualize the states ``drop`` (set their derivatives to zero)."""
    return A[np.ix_(keep, keep)] - A[np.ix_(keep, drop)] @ np.linalg.solve(A[np.ix_(drop, drop)], A[np.ix_(drop, keep)])


def validate(vehicle="rmax") -> dict:
    """Hover derivatives of the vehicle against the identified R-50.

    - ``L_b``, ``M_a``: roll/pitch acceleration per rad of lateral/longitudinal disc tilt
      (full model, ∂φ̈/∂b1 and ∂θ̈/∂a1); ``tau_f``, ``tau_s``: −1/∂ȧ1/∂a1 and −1/∂ċ/∂c.
    - ``L_p``, ``M_q``: rate damping with the flapping residualized and the bar held
      (reference −L_b·τ_f and −M_a·τ_f from the identified figures).
    - ``Z_w``, ``X_u``, ``Y_v``, ``N_r``: the reduced (design) model's derivatives, all
      hidden states at rest; ``N_r`` includes the yaw damper.

    Without the truth-model tables, flapping is quasi-steady: ``L_b``/``M_a`` are the
    moments per rad of disc tilt of the quasi-steady model, ``tau_f`` is 16/(γΩ) and
    ``tau_s`` is 0 (no bar).
    """
    heli = design.load_vehicle(vehicle)
    tr = design.trim(0.0, vehicle=heli)
    Ar, _Br = design.linearize(tr.x, tr.u, vehicle=heli)
    nx = design.NX
    d: dict[str, float] = {}
    if heli.hidden_names:
        A, _B = linearize_full(tr.x, tr.u, vehicle=heli)
        d["L_b"] = A[9, nx + IH_B1]
        d["M_a"] = A[10, nx + IH_A1]
        d["tau_f"] = -1.0 / A[nx + IH_A1, nx + IH_A1]
        d["tau_s"] = -1.0 / A[nx + IH_BAR_C, nx + IH_BAR_C]
        flap = [nx + IH_A1, nx + IH_B1]
        keep = [i for i in range(A.shape[0]) if i not in flap]
        Ared = _schur(A, keep, flap)
        d["L_p"] = Ared[9, 9]
        d["M_q"] = Ared[10, 10]
    else:
        # Quasi-steady: the moment per rad of disc tilt, by differencing the moment in
        # the cyclic (the disc follows the cyclic one to one at rest).
        u = tr.u.copy()
        h = 1e-4
        up, um = u.copy(), u.copy()
        up[3] += h
        um[3] -= h
        dp = (heli.derivatives(tr.x, up) - heli.derivatives(tr.x, um)) / (2 * h)
        up, um = u.copy(), u.copy()
        up[2] -= h  # forward cyclic is negative a1: difference toward aft tilt
        um[2] += h
        dq = (heli.derivatives(tr.x, up) - heli.derivatives(tr.x, um)) / (2 * h)
        d["L_b"] = dp[9]
        d["M_a"] = dq[10]
        omega = heli.nominal_rpm * np.pi / 30.0
        gamma = _lock_number(heli)
        d["tau_f"] = 16.0 / (gamma * omega)
        d["tau_s"] = 0.0
        d["L_p"] = Ar[9, 9]
        d["M_q"] = Ar[10, 10]
    d["Z_w"] = Ar[8, 8]
    d["X_u"] = Ar[6, 6]
    d["Y_v"] = Ar[7, 7]
    d["N_r"] = Ar[11, 11]
    order = ["L_b", "M_a", "L_p", "M_q", "N_r", "Z_w", "tau_f", "tau_s", "X_u", "Y_v"]
    rows = []
    for name in order:
        ref = R50[name]
        val = float(d[name])
        rows.append({"name": name, "amtc": val, "reference": ref, "ratio": val / ref})
    return {"vehicle": heli.source, "derivatives": rows}


def _lock_number(heli) -> float:
    import tomllib

    p = tomllib.loads(heli.to_toml())
    mr = p["main_rotor"]
    rho = p["atmosphere"]["density_slug_ft3"]
    return rho * mr["lift_slope_per_rad"] * mr["chord_ft"] * mr["radius_ft"] ** 4 / mr["blade_flap_inertia_slug_ft2"]
