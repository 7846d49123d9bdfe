"""Design-time work on the nonlinear plant: trim, linearization, local LQR controllers.

SPEC §3 (trim and linearization) and §6 (local controllers). Everything here runs off
line on the native core's ``derivatives``; nothing runs each control step.

- :func:`trim` solves for steady level (optionally climbing) flight at speed V and any
  heading with ``scipy.optimize``; the unknowns are the roll and pitch attitudes and the
  five actuators, the equations the six accelerations and the rotor-speed derivative.
- :func:`linearize` gives continuous ``(A, B)`` by central differences with scaled steps;
  :func:`discretize` the zero-order-hold ``(Φ, Γ)`` at ``dt`` (scipy).
- :func:`design_local_controller` computes ``K`` with ``control.dlqr`` on ``(Φ, Γ)``: the
  discrete Riccati equation, not python-control's continuous ``lqr``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from amtc import _core
from amtc.errors import ConfigError, InfeasibleError, SolverError
from amtc.schema import IX

NX = 13
NU = 5
STATE_NAMES: tuple[str, ...] = tuple(_core.STATE_NAMES)
INPUT_NAMES: tuple[str, ...] = tuple(_core.INPUT_NAMES)

# State and input indices (SPEC §2).
IX_PHI, IX_THETA, IX_PSI = IX["PHI"], IX["THETA"], IX["PSI"]
IX_VX, IX_VY, IX_VZ = IX["VX"], IX["VY"], IX["VZ"]
IX_RPM = IX["RPM"]

#: Scales that make the trim residual dimensionless: accelerations per g, angular
#: accelerations per 1 rad/s², rotor acceleration per 100 rpm/s.
RESIDUAL_SCALE = np.array([32.174, 32.174, 32.174, 1.0, 1.0, 1.0, 100.0])
#: Trim residual accepted as converged (scaled, infinity norm).
TRIM_TOLERANCE = 1e-8

#: Typical magnitudes used to scale finite-difference steps (state, input).
STATE_SCALE = np.array([10.0, 10.0, 10.0, 0.1, 0.1, 0.1, 10.0, 10.0, 10.0, 0.1, 0.1, 0.1, 100.0])
INPUT_SCALE = np.array([0.1, 0.05, 0.05, 0.05, 0.05])


def load_vehicle(vehicle: str | _core.Helicopter = "rmax", *, weight_lb: float | None = None) -> _core.Helicopter:
    """Return the native helicopter for a built-in name or a vehicle TOML file.

    Parameters
    ----------
    vehicle
        A built-in name (``"rmax"``), a path to a vehicle file, or a helicopter object.
    weight_lb
        Fly at this gross weight instead of the file's.

    Raises
    ------
    ConfigError
        The name is unknown or the file is invalid (the message names the key).
    """
    from pathlib import Path

    if isinstance(vehicle, _core.Helicopter):
        heli = vehicle
    elif vehicle in _core.builtin_vehicles():
        heli = _core.Helicopter.builtin(vehicle)
    else:
        path = Path(vehicle)
        if not path.is_file():
            raise ConfigError(
                f"vehicle = {vehicle!r}: neither a built-in vehicle ({', '.join(_core.builtin_vehicles())}) nor a file"
            )
        from amtc.inputs import read_vehicle_toml

        heli = _core.Helicopter.from_toml(read_vehicle_toml(path), str(path))
    if weight_lb is not None:
        heli = heli.with_weight_lb(float(weight_lb))
    return heli


@dataclass(frozen=True)
class Trim:
    """A trimmed flight condition (SPEC §3).

    Attributes
    ----------
    speed_ft_s, heading_rad, climb_ft_s
        The condition asked for.
    x, u
        Trim state (13) and actuators (5).
    residual
        Scaled infinity norm of the trim equations at the solution.
    power_hp
        Rotor shaft power (main and tail rotors), hp.
    throttle
        Throttle setting ``u[0]``.
    """

    speed_ft_s: float
    heading_rad: float
    climb_ft_s: float
    x: np.ndarray
    u: np.ndarray
    residual: float
    power_hp: float
    throttle: float

    def to_dict(self) -> dict:
        """JSON-ready dictionary (the shape ``amtc trim --json`` prints)."""
        return {
            "speed_ft_s": self.speed_ft_s,
            "heading_deg": float(np.degrees(self.heading_rad)),
            "climb_ft_s": self.climb_ft_s,
            "x": [float(v) for v in self.x],
            "u": [float(v) for v in self.u],
            "residual": self.residual,
            "power_hp": self.power_hp,
            "throttle": self.throttle,
        }


def _trim_state(z: np.ndarray, speed: float, heading: float, climb: float, altitude_ft: float, rpm: float) -> np.ndarray:
    x = np.zeros(NX)
    x[IX["Z"]] = -altitude_ft
    x[IX_PHI], x[IX_THETA], x[IX_PSI] = z[0], z[1], heading
    x[IX_VX] = speed * np.cos(heading)
    x[IX_VY] = speed * np.sin(heading)
    x[IX_VZ] = -climb
    x[IX_RPM] = rpm
    return x


def _trim_residual(heli, z, speed, heading, climb, altitude_ft, rpm, wind):
    x = _trim_state(z, speed, heading, climb, altitude_ft, rpm)
    xdot = heli.derivatives(x, z[2:], wind)
    r = np.concatenate([xdot[IX["VX"]:IX["PSI_DOT"] + 1], xdot[IX["RPM"]:IX["RPM"] + 1]])
    return r / RESIDUAL_SCALE


def trim(
    speed_ft_s: float = 0.0,
    *,
    heading_deg: float = 0.0,
    climb_ft_s: float = 0.0,
    vehicle: str | _core.Helicopter = "rmax",
    altitude_ft: float = 50.0,
    wind_ned_ft_s: Sequence[float] = (0.0, 0.0, 0.0),
) -> Trim:
    """Trim the helicopter in steady flight at ``speed_ft_s`` along ``heading_deg``.

    Rotor speed is held at the vehicle's nominal rpm; throttle is an unknown, so the
    engine carries exactly the rotor's load. The solve is a root find (``scipy.optimize.root``)
    from a hover-like start, polished until the scaled residual is below
    :data:`TRIM_TOLERANCE`.

    Raises
    ------
    ConfigError
        Non-finite or out-of-range speed, heading or climb rate.
    InfeasibleError
        No trim within the actuator limits (the message names the actuator and its limit),
        or the equations have no solution near the start.
    """
    heli = load_vehicle(vehicle)
    for name, v in (("speed_ft_s", speed_ft_s), ("heading_deg", heading_deg), ("climb_ft_s", climb_ft_s)):
        if not np.isfinite(v):
            raise ConfigError(f"trim: {name} = {v}: must be finite")
    top = heli.top_speed_ft_s
    if not (0.0 <= speed_ft_s <= top):
        raise InfeasibleError(f"speed_ft_s = {speed_ft_s}: outside 0..{top} ft/s, the vehicle's speed range")
    heading = float(np.radians(heading_deg))
    rpm = heli.nominal_rpm
    wind = np.asarray(wind_ned_ft_s, dtype=float)
    lim = heli.limits()
    umin, umax = np.asarray(lim["min"]), np.asarray(lim["max"])

    import scipy.optimize  # only here: flying a cached design (start trim stored in it) needs none

    z0 = np.concatenate([[0.0, 0.0], _initial_guess_u(umin, umax)])
    fun = lambda z: _trim_residual(heli, z, speed_ft_s, heading, climb_ft_s, altitude_ft, rpm, wind)  # noqa: E731
    best = None
    # Continuation in speed from hover makes the root find robust at high speed.
    steps = max(1, int(np.ceil(speed_ft_s / 10.0)))
    z = z0
    for k in range(1, steps + 1):
        v = speed_ft_s * k / steps
        f = lambda zz, v=v: _trim_residual(heli, zz, v, heading, climb_ft_s, altitude_ft, rpm, wind)  # noqa: E731
        sol = scipy.optimize.root(f, z, method="hybr", options={"xtol": 1e-14})
        if not np.all(np.isfinite(sol.x)):
            break
        z = sol.x
    best = z
    # Newton polish with a central-difference Jacobian to reach the tolerance.
    for _ in range(8):
        r = fun(best)
        if np.max(np.abs(r)) <= TRIM_TOLERANCE * 1e-2:
            break
        J = _jacobian(fun, best, np.concatenate([[0.01, 0.01], INPUT_SCALE]))
        try:
            step = np.linalg.solve(J, r)
        except np.linalg.LinAlgError:
            break
        best = best - step
    res = float(np.max(np.abs(fun(best))))
    if not (res <= TRIM_TOLERANCE) or not np.all(np.isfinite(best)):
        raise InfeasibleError(
            f"no trim at {speed_ft_s} ft/s, climb {climb_ft_s} ft/s: the equations did not converge (scaled residual {res:.3g})"
        )
    u = best[2:]
    for i, name in enumerate(INPUT_NAMES):
        if not (umin[i] <= u[i] <= umax[i]):
            side = "above its maximum" if u[i] > umax[i] else "below its minimum"
            lim_v = umax[i] if u[i] > umax[i] else umin[i]
            raise InfeasibleError(
                f"no trim at {speed_ft_s} ft/s, climb {climb_ft_s} ft/s within the actuator limits: "
                f"{name} would be {u[i]:.4g}, {side} {lim_v:.4g}"
            )
    x = _trim_state(best, speed_ft_s, heading, climb_ft_s, altitude_ft, rpm)
    diag = heli.diagnostics(x, u, wind)
    return Trim(
        speed_ft_s=float(speed_ft_s),
        heading_rad=heading,
        climb_ft_s=float(climb_ft_s),
        x=x,
        u=u.copy(),
        residual=res,
        power_hp=float(diag["shaft_power_hp"]),
        throttle=float(u[0]),
    )


def _initial_guess_u(umin: np.ndarray, umax: np.ndarray) -> np.ndarray:
    """A hover-like start for the root find: throttle, collective and pedal at 60 % of
    their travel (the power and anti-torque of a hover), cyclic centred."""
    u = umin + 0.6 * (umax - umin)
    u[2] = u[3] = 0.0
    return u


def _jacobian(fun, z: np.ndarray, scale: np.ndarray, rel_step: float = 1e-5) -> np.ndarray:
    f0 = fun(z)
    J = np.empty((f0.size, z.size))
    for j in range(z.size):
        h = rel_step * scale[j]
        zp, zm = z.copy(), z.copy()
        zp[j] += h
        zm[j] -= h
        J[:, j] = (fun(zp) - fun(zm)) / (2 * h)
    return J


def linearize(
    x: np.ndarray,
    u: np.ndarray,
    *,
    vehicle: str | _core.Helicopter = "rmax",
    wind_ned_ft_s: Sequence[float] = (0.0, 0.0, 0.0),
    rel_step: float = 1e-4,
) -> tuple[np.ndarray, np.ndarray]:
    """Continuous linearization ``(A, B)`` of ``ẋ = f(x, u)`` about any ``(x, u)``.

    Central differences with steps ``rel_step`` × a typical magnitude of each state and
    input (:data:`STATE_SCALE`, :data:`INPUT_SCALE`), so that an rpm and an angle are
    perturbed by comparable fractions of their ranges.
    """
    heli = load_vehicle(vehicle)
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    wind = np.asarray(wind_ned_ft_s, dtype=float)
    A = np.empty((NX, NX))
    B = np.empty((NX, NU))
    for j in range(NX):
        h = rel_step * STATE_SCALE[j]
        xp, xm = x.copy(), x.copy()
        xp[j] += h
        xm[j] -= h
        A[:, j] = (heli.derivatives(xp, u, wind) - heli.derivatives(xm, u, wind)) / (2 * h)
    for j in range(NU):
        h = rel_step * INPUT_SCALE[j]
        up, um = u.copy(), u.copy()
        up[j] += h
        um[j] -= h
        B[:, j] = (heli.derivatives(x, up, wind) - heli.derivatives(x, um, wind)) / (2 * h)
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B))):
        raise SolverError("linearize: non-finite derivative (is the point inside the model's range?)")
    return A, B


def discretize(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretization ``(Φ, Γ)`` of ``(A, B)`` at sample time ``dt`` (s)."""
    if not (dt > 0 and np.isfinite(dt)):
        raise ConfigError(f"dt = {dt}: must be positive and finite")
    # scipy.signal.cont2discrete's "zoh" method, bit for bit (the same expm of the same
    # matrix), without importing scipy.signal (≈ 80 MB and 1 s for a cached flight's check).
    import scipy.linalg

    n, m = A.shape[0], B.shape[1]
    em = np.vstack((np.hstack((A, B)), np.hstack((np.zeros((m, n)), np.zeros((m, m))))))
    ms = scipy.linalg.expm(dt * em)[:n, :]
    Phi, Gamma = ms[:, :n], ms[:, n:]
    return Phi, Gamma


#: Default LQR weights (Bryson's rule: 1 / acceptable deviation²). Order of SPEC §2.
#: Position 1 ft horizontally and 0.5 ft vertically (tighter than this buys little and
#: costs actuator activity; looser doubles the lag error while the set point accelerates);
#: attitude 0.2 rad roll/pitch (the attitude set point is only the trim schedule, so it is
#: weighted loosely) and 0.03 rad heading (0.05 before issue 10: on the truth model the
#: torque-reaction yaw of a collective transient reaches the heading through the tail
#: servo's delay and lag, and the tighter heading loop halves that excursion at 60° of
#: phase margin); velocity 2 ft/s; Euler rates 0.5 rad/s; rotor speed 20 rpm.
DEFAULT_STATE_DEVIATION = np.array(
    [1.0, 1.0, 0.5, 0.2, 0.2, 0.03, 2.0, 2.0, 1.5, 0.5, 0.5, 0.3, 20.0]
)
#: Acceptable actuator excursions: throttle 0.2, collective 0.04 rad, longitudinal cyclic
#: 0.008 rad, lateral cyclic 0.009 rad, pedal 0.1 rad. The cyclic weights (0.05 rad before
#: issue 10) set the attitude loops' crossover near 4–5 rad/s: on the truth model the
#: swashplate reaches the disc through the delay (0.02 s), the servos (0.025 s) and the
#: flapping (0.046 s), about 0.09 s of lag, and at 0.05 rad the loops crossed over at
#: 9–13 rad/s with 7–11° of phase margin (``amtc margins``). Collective 0.05 → 0.04 rad
#: keeps its phase margin above 45° at 50 ft/s.
DEFAULT_INPUT_DEVIATION = np.array([0.2, 0.04, 0.008, 0.009, 0.1])


def default_q() -> np.ndarray:
    """Default state weight ``Q`` (13×13, diagonal), see :data:`DEFAULT_STATE_DEVIATION`."""
    return np.diag(1.0 / DEFAULT_STATE_DEVIATION**2)


def default_r() -> np.ndarray:
    """Default input weight ``R`` (5×5, diagonal), see :data:`DEFAULT_INPUT_DEVIATION`."""
    return np.diag(1.0 / DEFAULT_INPUT_DEVIATION**2)


@dataclass(frozen=True)
class LocalDesign:
    """A local LQR controller for one mode (SPEC §6): ``u = K e + u_trim``.

    Attributes
    ----------
    name
        Mode name.
    trim
        The mode's trim (heading 0).
    dt
        Sample time the gain was designed for, s.
    Phi, Gamma
        Zero-order-hold discretization at the trim.
    Q, R
        LQR weights.
    K, S, E
        ``control.dlqr``'s gain, Riccati solution and closed-loop eigenvalues.
    """

    name: str
    trim: Trim
    dt: float
    Phi: np.ndarray
    Gamma: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    K: np.ndarray
    S: np.ndarray
    E: np.ndarray = field(repr=False)


def dlqr(Phi: np.ndarray, Gamma: np.ndarray, Q: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Discrete LQR, ``K, S, E = dlqr(Φ, Γ, Q, R)`` (python-control's ``dlqr``).

    Minimizes ``Σ xᵀQx + uᵀRu`` for ``x(k+1) = Φx + Γu`` with ``u = −Kx``. Uses the
    discrete algebraic Riccati equation (``control.dlqr``), never ``control.lqr``, which on
    discrete matrices would silently solve the continuous one.

    Raises
    ------
    SolverError
        The Riccati equation has no stabilizing solution.
    """
    import control

    try:
        K, S, E = control.dlqr(Phi, Gamma, Q, R)
    except Exception as exc:  # python-control raises several types for an unsolvable DARE
        raise SolverError(f"dlqr: no stabilizing solution ({exc})") from exc
    K = np.asarray(K)
    if not np.all(np.isfinite(K)) or np.max(np.abs(E)) >= 1.0:
        raise SolverError("dlqr: closed loop is not stable")
    return K, np.asarray(S), np.asarray(E)


def design_local_controller(
    name: str,
    speed_ft_s: float,
    *,
    dt: float = 0.02,
    Q: np.ndarray | None = None,
    R: np.ndarray | None = None,
    vehicle: str | _core.Helicopter = "rmax",
) -> LocalDesign:
    """Design mode ``name``'s local LQR at the level trim of ``speed_ft_s`` (heading 0).

    The plant is linearized at the trim, discretized by zero-order hold at ``dt`` and the
    gain computed by :func:`dlqr`. Because the heading transform (SPEC §6) expresses the
    error in the vehicle's heading frame, one design at heading 0 serves every heading.

    Raises
    ------
    InfeasibleError
        The mode has no trim.
    SolverError
        The LQR problem has no stabilizing solution.
    """
    heli = load_vehicle(vehicle)
    tr = trim(speed_ft_s, vehicle=heli)
    A, B = linearize(tr.x, tr.u, vehicle=heli)
    Phi, Gamma = discretize(A, B, dt)
    Q = default_q() if Q is None else np.asarray(Q, dtype=float)
    R = default_r() if R is None else np.asarray(R, dtype=float)
    if Q.shape != (NX, NX) or R.shape != (NU, NU):
        raise ConfigError(f"mode {name}: Q must be 13×13 and R 5×5, got {Q.shape} and {R.shape}")
    K, S, E = dlqr(Phi, Gamma, Q, R)
    return LocalDesign(name=name, trim=tr, dt=dt, Phi=Phi, Gamma=Gamma, Q=Q, R=R, K=K, S=S, E=E)
