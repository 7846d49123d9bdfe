"""Fly a scenario in software-in-the-loop and write its log, summary and report (SPEC §8).

:func:`design_for` turns a scenario's modes into local LQR designs and a trim schedule
(design-time work in Python); :func:`fly` builds the native flight graph (planner,
trajectory generator, controller, plant — all in :mod:`amtc._core`), runs it, and
writes ``log.csv``, ``events.csv``, ``summary.json`` and ``report.html`` (+ PNGs).
"""

from __future__ import annotations

import json
import math
import re
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from amtc import _core, design
from amtc.design import feedforward, lqi
from amtc.errors import ConfigError
from amtc.flight.metrics import (
    FlightLog,
    summarize,
    transition_position_error,
    transition_region_rms,
    write_events_csv,
    write_log_csv,
    write_summary_json,
)
from amtc.flight.stream import FlightStats
from amtc.scenario import PLANT_STEP_S, ModeSpec, Scenario, load_scenario
from amtc.schema import ACTUATOR_NAMES, IX, LOG_INDEX, POS, STATE_NAMES, log_columns

NX = len(STATE_NAMES)

#: A mode's membership width on forward speed is chosen so that μ = 0.5 one third of the
#: way to its nearest neighbour: regions μ ≥ 0.5 then never overlap, and the middle third
#: between two neighbouring modes is their transition.
MEMBERSHIP_FRACTION = 1.0 / 3.0
#: A saturation run longer than this counts as "sustained" (the flight is not completed).
SUSTAINED_SATURATION_S = 1.0
#: Extra trim-schedule speeds between the modes, ft/s (the set point's attitude and rotor
#: speed are interpolated in this table).
SCHEDULE_STEP_FT_S = 10.0
#: Pre-training of each transition's active plant model (SPEC §7): plant samples around
#: the two mode trims, fuzzy rules, seed. 3000 one-step samples and 6 rules train in well
#: under a second and predict the increments to a few per cent (see docs/design-notes.md).
APM_SAMPLES = 3000
APM_RULES = 6
APM_SEED = 7
#: Suffixes of a controller name that switch the adaptation off (``amtc:no-adapt``:
#: neither control nor plant adaptation; ``amtc:no-plant-adapt``: control adaptation on a
#: fixed plant model).
CONTROLLER_SUFFIXES = ("no-adapt", "no-plant-adapt")
#: What ``amtc fly --log`` writes: the CSV, the MCAP file, or both.
LOG_FORMATS = ("csv", "mcap", "both")


@dataclass(frozen=True)
class Design:
    """Everything designed off line for a scenario (SPEC §6), in the form the native core
    and the design file take.

    Attributes
    ----------
    modes
        Per mode: ``name``, ``speed_ft_s``, ``k`` (5×13), ``x_trim``, ``u_trim``,
        ``sigma`` (13), and for the record ``q``, ``r`` (diagonals) and
        ``closed_loop_eigenvalues`` (``[re, im]`` pairs of dlqr's E).
    schedule
        Trim schedule: ``speeds_ft_s``, ``roll_rad``, ``pitch_rad``, ``rpm``.
    transitions
        Per transition: ``modes`` (the two names, slower first), ``acm`` (the trained
        active control model, as the core serializes it) or None, and ``apm`` (the
        pre-trained active plant model) or None (absent in designs made before it: such
        a transition is flown without adaptation).
    dt_s
        Control period the gains were designed for.
    fingerprint
        What the design depends on (see :func:`amtc.design.file.fingerprint`).
    start_trims
        Trims of start conditions, stored so that flying needs no trim solve (and no
        scipy): per entry ``speed_ft_s``, ``heading_deg``, ``x`` (13), ``u`` (5), as
        :func:`amtc.design.trim` gives them on the design's vehicle (:func:`start_trim`).
        Empty in designs made before them.
    """

    modes: list[dict[str, Any]]
    schedule: dict[str, list[float]]
    transitions: list[dict[str, Any]]
    dt_s: float
    fingerprint: str
    start_trims: list[dict[str, Any]] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return {
            "modes": self.modes,
            "schedule": self.schedule,
            "transitions": self.transitions,
            "dt_s": self.dt_s,
            "fingerprint": self.fingerprint,
            "start_trims": self.start_trims,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any], *, source: str) -> Design:
        try:
            return cls(
                modes=list(d["modes"]),
                schedule=dict(d["schedule"]),
                transitions=list(d["transitions"]),
                dt_s=float(d["dt_s"]),
                fingerprint=str(d["fingerprint"]),
                start_trims=list(d.get("start_trims") or []),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise ConfigError(f"{source}: design content is incomplete ({exc})") from exc

    def core_modes(self) -> list[dict[str, Any]]:
        """The modes as the native ``ModeDesign`` reads them."""
        keys = ("name", "speed_ft_s", "k", "x_trim", "u_trim", "sigma", "q", "r")
        return [{k: m[k] for k in keys if k in m} for m in self.modes]


def default_sigma(modes: list[ModeSpec]) -> list[np.ndarray]:
    """Default membership Σ diagonals: only forward speed (heading frame) defines a mode."""
    speeds = np.array([m.speed_ft_s for m in modes])
    out = []
    for i, m in enumerate(modes):
        sigma = np.zeros(NX)
        others = np.abs(np.delete(speeds, i) - speeds[i])
        gap = float(np.min(others)) if others.size else 20.0
        sigma[IX["VX"]] = np.sqrt(np.log(2.0)) / (MEMBERSHIP_FRACTION * gap)
        if m.sigma:
            for key, value in m.sigma.items():
                sigma[STATE_NAMES.index(key)] = value
        out.append(sigma)
    return out


def transition_pairs(modes: list[ModeSpec]) -> list[list[str]]:
    """The transitions of a mode set: between modes adjacent in trim speed (SPEC §10:
    hover~fwd20 and fwd20~fwd50 for the default set)."""
    ordered = sorted(modes, key=lambda m: m.speed_ft_s)
    return [[a.name, b.name] for a, b in zip(ordered, ordered[1:])]


def _mode_fingerprint_data(modes: list[ModeSpec]) -> list[dict[str, Any]]:
    return [m.model_dump(mode="json") for m in sorted(modes, key=lambda m: m.speed_ft_s)]


def scenario_fingerprint(scenario: Scenario, heli: Any) -> str:
    """The fingerprint a design for ``scenario`` must carry."""
    from amtc.design import file as designfile

    return designfile.fingerprint(
        vehicle_toml=heli.to_toml(),
        dt_s=scenario.dt_s,
        modes=_mode_fingerprint_data(list(scenario.modes)),
        transitions=transition_pairs(list(scenario.modes)),
    )


def design_for(scenario: Scenario, *, vehicle: Any = None, progress: Callable[[int, int], None] | None = None) -> Design:
    """Design the scenario's local controllers, memberships, trim schedule and ACMs
    (``progress(done, total)`` after each mode and each transition, if given).

    Raises
    ------
    InfeasibleError
        A mode has no trim (the message names the mode).
    SolverError
        A mode's LQR problem has no stabilizing solution.
    ConfigError
        The mode set's μ ≥ 0.5 regions overlap (the message names the two modes).
    """
    from amtc.errors import InfeasibleError

    heli = vehicle if vehicle is not None else vehicle_for(scenario)
    modes = sorted(scenario.modes, key=lambda m: m.speed_ft_s)
    sigmas = default_sigma(modes)
    results = []
    steps = len(modes) + len(transition_pairs(modes)) + 1
    for m, sigma in zip(modes, sigmas):
        Q = None if m.q is None else np.diag(m.q)
        R = None if m.r is None else np.diag(m.r)
        try:
            local = design.design_local_controller(m.name, m.speed_ft_s, dt=scenario.dt_s, Q=Q, R=R, vehicle=heli)
        except InfeasibleError as exc:
            raise InfeasibleError(f"mode {m.name} ({m.speed_ft_s:g} ft/s) has no trim: {exc}") from exc
        results.append(
            {
                "name": m.name,
                "speed_ft_s": m.speed_ft_s,
                "k": local.K.tolist(),
                "x_trim": local.trim.x.tolist(),
                "u_trim": local.trim.u.tolist(),
                "sigma": sigma.tolist(),
                "q": np.diag(local.Q).tolist(),
                "r": np.diag(local.R).tolist(),
                "closed_loop_eigenvalues": [[float(e.real), float(e.imag)] for e in local.E],
                "lqi": lqi.design_dict(local),
            }
        )
        if progress is not None:
            progress(len(results), steps)
    _core.check_modes_disjoint(json.dumps([{k: r[k] for k in ("name", "x_trim", "sigma")} for r in results]))
    top = max(s.limits.max_speed_ft_s for s in scenario.sections) if scenario.sections else modes[-1].speed_ft_s
    top = min(max(top, modes[-1].speed_ft_s), heli.top_speed_ft_s)
    speeds = sorted(set(np.round(np.arange(0.0, top + 1e-9, SCHEDULE_STEP_FT_S), 6)) | {m.speed_ft_s for m in modes})
    by_speed = {r["speed_ft_s"]: r for r in results}
    rows = []
    for v in speeds:
        if v in by_speed:
            x = by_speed[v]["x_trim"]
        else:
            x = design.trim(v, vehicle=heli).x.tolist()
        rows.append((float(v), x[IX["PHI"]], x[IX["THETA"]], x[IX["RPM"]]))
    schedule = {
        "speeds_ft_s": [r[0] for r in rows],
        "roll_rad": [r[1] for r in rows],
        "pitch_rad": [r[2] for r in rows],
        "rpm": [r[3] for r in rows],
    }
    if progress is not None:
        progress(len(results) + 1, steps)
    by_name = {r["name"]: r for r in results}
    transitions = []
    for a, b in transition_pairs(modes):
        transitions.append(
            {
                "modes": [a, b],
                "acm": _train_acm(by_name[a], by_name[b]),
                "apm": _pretrain_apm(heli, by_name[a], by_name[b], scenario.dt_s),
            }
        )
        if progress is not None:
            progress(len(results) + 1 + len(transitions), steps)
    return Design(
        modes=results,
        schedule=schedule,
        transitions=transitions,
        dt_s=scenario.dt_s,
        fingerprint=scenario_fingerprint(scenario, heli),
        start_trims=[_start_trim_entry(scenario, heli)],
    )


def _start_trim_entry(scenario: Scenario, heli: Any) -> dict[str, Any]:
    """The stored trim of the scenario's start (:attr:`Design.start_trims`)."""
    st = scenario.start
    tr = design.trim(st.speed_ft_s, heading_deg=st.heading_deg, vehicle=heli)
    return {"speed_ft_s": float(st.speed_ft_s), "heading_deg": float(st.heading_deg), "x": tr.x.tolist(),
            "u": tr.u.tolist()}


def start_trim(scenario: Scenario, dsg: Design, heli: Any) -> tuple[np.ndarray, np.ndarray]:
    """The trim ``(x, u)`` of the scenario's start on ``heli`` (its design vehicle): the one
    stored in the design when the design is this scenario's (its fingerprint: the same
    vehicle, period and modes), the entry is for this start speed and heading, and it is a
    trim of the vehicle (the design-file check on its derivatives); else solved now with
    :func:`amtc.design.trim` (scipy). The stored one is what the solve gives, bit for bit."""
    from amtc.design import file as designfile

    st = scenario.start
    if dsg.start_trims and dsg.fingerprint == scenario_fingerprint(scenario, heli):
        for e in dsg.start_trims:
            try:
                if float(e["speed_ft_s"]) != float(st.speed_ft_s) or float(e["heading_deg"]) != float(st.heading_deg):
                    continue
                x = np.asarray(e["x"], dtype=float)
                u = np.asarray(e["u"], dtype=float)
            except (KeyError, TypeError, ValueError):
                continue
            if x.shape != (NX,) or u.shape != (5,) or not (np.all(np.isfinite(x)) and np.all(np.isfinite(u))):
                continue
            resid = np.abs(np.asarray(heli.derivatives(x, u), dtype=float)[3:]) / design.STATE_SCALE[3:]
            if np.all(resid <= designfile.MAX_TRIM_RESIDUAL):
                return x, u
    tr = design.trim(st.speed_ft_s, heading_deg=st.heading_deg, vehicle=heli)
    return tr.x, tr.u


def _code_fingerprint() -> str:
    """Hash of the code that computes designs (native core and design modules), so a
    cached design is never reused by a build that would design differently."""
    import hashlib

    h = hashlib.sha256()
    for f in (Path(_core.__file__), Path(design.__file__), Path(lqi.__file__), Path(__file__)):
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


def get_design(
    scenario: Scenario, *, design_path: str | Path | None = None, use_cache: bool = True,
    progress: Callable[[int, int], None] | None = None,
) -> Design:
    """The design to fly ``scenario`` with: read from ``design_path`` (checked to fit the
    scenario), else from the cache, else designed now (and cached).

    Raises
    ------
    ConfigError
        A design file that is corrupt, of another version, or made for another vehicle,
        control period or mode set.
    """
    from amtc.design import file as designfile

    heli = vehicle_for(scenario)
    fp = scenario_fingerprint(scenario, heli)
    if design_path is not None:
        body = designfile.load(design_path)
        designfile.check_fits(body, expected_fingerprint=fp, source=str(design_path))
        _check_design_physics(body, scenario, heli, str(design_path))
        return Design.from_dict(body, source=str(design_path))
    cached = designfile.cache_dir() / "designs" / f"{fp[:24]}-{_code_fingerprint()}.json"
    if use_cache and cached.is_file():
        try:
            body = designfile.load(cached)
            designfile.check_fits(body, expected_fingerprint=fp, source=str(cached))
            _check_design_physics(body, scenario, heli, str(cached))
            dsg = Design.from_dict(body, source=str(cached))
        except ConfigError:
            pass  # a damaged cache entry is simply designed again
        else:
            st = scenario.start
            if not any(e.get("speed_ft_s") == st.speed_ft_s and e.get("heading_deg") == st.heading_deg
                       for e in dsg.start_trims if isinstance(e, dict)):
                # Same vehicle and modes, another start: its trim joins the cache entry.
                dsg.start_trims.append(_start_trim_entry(scenario, heli))
                try:
                    designfile.save(cached, dsg.to_dict())
                except OSError:
                    pass
            return dsg
    dsg = design_for(scenario, vehicle=heli, progress=progress)
    if use_cache:
        try:
            designfile.save(cached, dsg.to_dict())
        except OSError:
            pass  # a read-only home directory only costs the cache
    return dsg


def _check_design_physics(body: dict[str, Any], scenario: Scenario, heli: Any, source: str) -> None:
    """A loaded design on physics, for this scenario (:func:`amtc.design.file.check_design`)."""
    from amtc.design import file as designfile

    modes = list(scenario.modes)
    designfile.check_design(body, source=source, dt_s=scenario.dt_s, modes=[(m.name, m.speed_ft_s) for m in modes],
                            transitions=transition_pairs(modes), heli=heli)


def _train_acm(mode_i: dict[str, Any], mode_j: dict[str, Any]) -> Any:
    """Train the active control model of the transition ``mode_i ~ mode_j`` (SPEC §6)."""
    train = getattr(_core, "train_acm", None)
    if train is None:
        return None
    keys = ("name", "x_trim", "sigma")
    return json.loads(train(json.dumps({k: mode_i[k] for k in keys}), json.dumps({k: mode_j[k] for k in keys})))


def _pretrain_apm(heli: Any, mode_i: dict[str, Any], mode_j: dict[str, Any], dt_s: float) -> Any:
    """Pre-train the active plant model of the transition ``mode_i ~ mode_j`` on the design
    vehicle around the two mode trims (SPEC §7)."""
    f = lambda m, k: np.asarray(m[k], dtype=float)  # noqa: E731
    text = _core.pretrain_apm(
        heli, f(mode_i, "x_trim"), f(mode_i, "u_trim"), f(mode_j, "x_trim"), f(mode_j, "u_trim"), dt_s,
        samples=APM_SAMPLES, n_rules=APM_RULES, seed=APM_SEED,
    )
    return json.loads(text)


def parse_controller(name: str) -> tuple[str, bool | None, bool | None]:
    """Split ``amtc:no-adapt`` into the controller and the adaptation switches it forces
    (``(controller, control, plant)``, None = as the scenario says).

    Raises
    ------
    ConfigError
        An unknown controller or suffix, or a suffix on a controller without adaptation.
    """
    base, sep, suffix = name.partition(":")
    if base not in _core.CONTROLLERS:
        raise ConfigError(f"--controller = {name!r}: unknown controller; one of {', '.join(_core.CONTROLLERS)}")
    if not sep:
        return base, None, None
    if suffix not in CONTROLLER_SUFFIXES or base != "amtc":
        raise ConfigError(
            f"--controller = {name!r}: unknown suffix; only amtc takes :{' or :'.join(CONTROLLER_SUFFIXES)}"
        )
    return (base, False, False) if suffix == "no-adapt" else (base, None, False)


def vehicle_for(scenario: Scenario) -> Any:
    """The native helicopter of a scenario (built-in or file)."""
    path = scenario.vehicle_path
    return design.load_vehicle(str(path) if path is not None else scenario.vehicle)


def sim_config(
    scenario: Scenario,
    dsg: Design,
    *,
    controller: str,
    seed: int | None,
    adapt: bool | None = None,
    plant_adapt: bool | None = None,
) -> dict[str, Any]:
    """The native ``SimConfig`` for a scenario, a design and the run's options.

    ``adapt`` / ``plant_adapt`` override the scenario's ``adaptation.control`` /
    ``adaptation.plant`` at the start (scenario events still switch them later)."""
    heli = vehicle_for(scenario)
    flown = heli
    mm = scenario.vehicle_mismatch
    if mm is not None:
        flown = heli.with_mismatch(mm.inertia_scale, mm.lift_slope_scale, mm.engine_torque_scale)
    start = scenario.start
    x_start, u_start = start_trim(scenario, dsg, heli)
    x0 = x_start.copy()
    x0[POS] = start.position_ned_ft
    turb = scenario.wind.turbulence
    turb_seed = int(seed) if seed is not None else int(turb.seed)
    replans = []
    payloads = []
    swaps: list[dict[str, Any]] = []
    switches = []
    for i, ev in enumerate(scenario.events):
        if ev.payload is not None:
            payloads.append({"at_s": ev.at_s, "delta_weight_lb": ev.payload.delta_weight_lb})
            continue
        if ev.adaptation is not None:
            switches.append({"at_s": ev.at_s, "control": ev.adaptation.control, "plant": ev.adaptation.plant})
            continue
        if ev.controller is not None:
            swaps.append({"at_s": ev.at_s, "controller": ev.controller})
            continue
        if ev.replan is not None:
            replans.append({"at_s": ev.at_s, "how": ev.replan.how, "mission_json": scenario.replan_json(i)})
    ad = scenario.adaptation
    policy: Any = scenario.failure_policy.kind
    if policy == "retry":
        policy = {"retry": {"max_retries": scenario.failure_policy.max_retries}}
    return {
        "name": scenario.name,
        "dt_s": scenario.dt_s,
        "substep_s": PLANT_STEP_S,
        "vehicle_toml": flown.to_toml(),
        "vehicle_source": flown.source,
        "start_state": x0.tolist(),
        "start_input": u_start.tolist(),
        "wind": {
            "steady_ned_ft_s": list(scenario.wind.steady_ned_ft_s),
            "turbulence_intensity_ft_s": float(turb.intensity_ft_s),
            "turbulence_seed": turb_seed,
        },
        "mission_json": scenario.mission_json(),
        "failure_policy": policy,
        "trim_schedule": dsg.schedule,
        "trajectory": {
            "jerk_window_s": float(scenario.tracking.jerk_window_s),
            "attitude_feedforward": bool(scenario.tracking.attitude_feedforward),
        },
        "controller": controller,
        "modes": _with_riccati(_modes_for(scenario, dsg, heli), dsg) if scenario.adaptation.terminal_cost else _modes_for(scenario, dsg, heli),
        "transitions": [
            {"modes": t["modes"], "acm": _acm_with_band(t["acm"], scenario.tracking.blend_edge_band), "apm": t.get("apm")}
            for t in dsg.transitions
        ],
        "adaptation": {
            "control": bool(ad.control if adapt is None else adapt),
            "plant": bool(ad.plant if plant_adapt is None else plant_adapt),
            "horizon": int(ad.horizon),
            "max_prediction_error": ad.max_prediction_error,
            "terminal_cost": bool(ad.terminal_cost),
            "residual_rho": float(ad.residual_rho),
            "residual_beta": float(ad.residual_beta),
            "disturbance_beta": float(ad.disturbance_beta),
            "switches": switches,
        },
        "replans": replans,
        "payload_events": payloads,
        "controller_events": swaps,
        "duration_limit_s": duration_limit_s(scenario),
        "input_feedforward": (
            feedforward.feedforward_config(dsg.modes, vehicle=heli, dt_s=dsg.dt_s, lead_s=scenario.tracking.feedforward_lead_s)
            if scenario.tracking.input_feedforward else None
        ),
        "safety": scenario.safety.model_dump(),
    }


def _modes_for(scenario: Scenario, dsg: Design, heli: Any) -> list[dict[str, Any]]:
    """The native mode designs: with integral action (scenario ``tracking.integral_action``)
    each mode flies its LQI gains ``K``, ``K_I`` (:mod:`amtc.lqi`)."""
    modes = dsg.core_modes()
    if not scenario.tracking.integral_action:
        return modes
    lim = heli.limits()
    out = []
    for core, full in zip(modes, dsg.modes):
        d = full.get("lqi")
        if d is None:
            raise ConfigError(f"design of mode {core['name']}: no LQI gains (a design made before integral action); redesign")
        out.append({**core, "k": d["k"], "integral": lqi.integral_config_from(d, dt_s=dsg.dt_s, u_min=lim["min"], u_max=lim["max"])})
    return out


def _with_riccati(modes: list[dict[str, Any]], dsg: Design) -> list[dict[str, Any]]:
    """The modes with their LQR Riccati matrix ``s`` (169, row-major) for the adaptation's
    terminal cost (SPEC §7)."""
    out = []
    for core, full in zip(modes, dsg.modes):
        d = full.get("lqi")
        if d is None or "s" not in d:
            raise ConfigError(f"design of mode {core['name']}: no Riccati matrix (a design made before the terminal cost); redesign")
        out.append({**core, "s": [float(v) for row in d["s"] for v in row]})
    return out


def _acm_with_band(acm: Any, band: float) -> Any:
    """The design's ACM with the scenario's blend edge band (SPEC §6), None kept."""
    if acm is None:
        return None
    return {**acm, "edge_band": float(band)}


def plan_waypoints(scenario: Scenario) -> np.ndarray:
    """The planned path as the report draws it: the start, then every goto/goto_hover
    waypoint and the end of every hold (flown on at the speed and direction the previous
    leg ends with) of the mission, not its re-plans; NED ft."""
    pts = [np.asarray(scenario.start.position_ned_ft, dtype=float)]
    direction, speed = np.zeros(3), float(scenario.start.speed_ft_s)
    for sec in scenario.sections:
        for c in sec.commands:
            if c.kind in ("goto", "goto_hover"):
                p = np.asarray(c.body.position_ned_ft, dtype=float)  # type: ignore[union-attr]
                leg = p - pts[-1]
                if np.linalg.norm(leg) > 0:
                    direction = leg / np.linalg.norm(leg)
                speed = 0.0 if c.kind == "goto_hover" else float(c.body.speed_ft_s)  # type: ignore[union-attr, arg-type]
                pts.append(p)
            elif c.kind == "hold" and speed > 0:
                pts.append(pts[-1] + direction * speed * float(c.body.duration_s))  # type: ignore[union-attr]
    return np.asarray(pts)


#: Simulated-time limit of a scenario that gives none, s.
DEFAULT_DURATION_LIMIT_S = 1800.0


def duration_limit_s(scenario: Scenario) -> float:
    """The scenario's simulated-time limit (:data:`DEFAULT_DURATION_LIMIT_S` if it gives none)."""
    return float(scenario.duration_limit_s) if scenario.duration_limit_s is not None else DEFAULT_DURATION_LIMIT_S


@dataclass
class FlightResult:
    """What a flight produced."""

    summary: dict[str, Any]
    #: The whole log, or None for a flight flown with ``keep_log=False``.
    log: FlightLog | None
    events: list[dict[str, Any]]
    out_dir: Path | None

    @property
    def completed(self) -> bool:
        return bool(self.summary["completed"])


#: The task an event sentence is about: ``task 3 ...`` (older texts: ``task=3``).
_TASK_RE = re.compile(r"\btask[= ](\d+)\b")


def event_time_s(t_s: float) -> float:
    """An event time rounded to the plant step (``110.46``, not ``110.46000000000001``)."""
    steps = round(float(t_s) / PLANT_STEP_S)
    return round(steps * PLANT_STEP_S, 6)


def _events(raw: list[tuple[float, str, str, str]]) -> list[dict[str, Any]]:
    out = []
    for t, source, kind, msg in raw:
        m = _TASK_RE.search(msg)
        out.append({"t_s": event_time_s(t), "source": source, "kind": kind.lower(),
                    "task_id": int(m.group(1)) if m else None, "detail": msg})
    return out


def log_from_rows(raw: np.ndarray, labels: list[str], limits: dict[str, Any]) -> FlightLog:
    """A :class:`FlightLog` from the flight monitor's rows (columns by name, ``LOG_COLUMNS``),
    the flight's mode labels and the vehicle's actuator limits."""
    ix = LOG_INDEX
    codes = raw[:, ix["mode"]].astype(int)
    return FlightLog(
        t_s=raw[:, ix["t_s"]].copy(),
        x=raw[:, log_columns("", STATE_NAMES)].copy(),
        x_d=raw[:, log_columns("xd_", STATE_NAMES)].copy(),
        u=raw[:, log_columns("u_", ACTUATOR_NAMES)].copy(),
        mode=np.array([labels[c] if 0 <= c < len(labels) else "none" for c in codes], dtype=object),
        task_id=raw[:, ix["task_id"]].astype(np.int64),
        alpha=raw[:, ix["alpha"]].copy(),
        saturated=raw[:, log_columns("sat_", tuple(str(i) for i in range(len(ACTUATOR_NAMES))))] > 0.5,
        u_min=np.asarray(limits["min"]),
        u_max=np.asarray(limits["max"]),
        apm_error=raw[:, ix["apm_error"]].copy(),
        u_cmd=raw[:, log_columns("ucmd_", ACTUATOR_NAMES)].copy() if "ucmd_throttle" in ix else None,
    )


def _longest_run_s(flags: np.ndarray, dt: float) -> float:
    best = run = 0
    for f in flags:
        run = run + 1 if f else 0
        best = max(best, run)
    return best * dt


def fly(
    scenario: Scenario | str | Path,
    *,
    controller: str | None = None,
    seed: int | None = None,
    out_dir: str | Path | None = None,
    report: bool = True,
    progress: Callable[[float, float], None] | None = None,
    design_result: Design | None = None,
    design_path: str | Path | None = None,
    adapt: bool | None = None,
    plant_adapt: bool | None = None,
    log_format: str = "both",
    on_advance: Callable[[Any], None] | None = None,
    keep_log: bool = True,
    report_scratch: bool = False,
    on_csv_closed: Callable[[dict[str, Any], list[dict[str, Any]]], None] | None = None,
) -> FlightResult:
    """Fly a scenario and (with ``out_dir``) write log, events, summary and report.

    Parameters
    ----------
    scenario
        A scenario object, a built-in name or a file.
    controller
        Override the scenario's controller (one of ``_core.CONTROLLERS``, ``amtc`` optionally
        with a suffix ``:no-adapt`` or ``:no-plant-adapt``, see :func:`parse_controller`).
    seed
        Override the turbulence seed.
    out_dir
        Where to write the outputs; None writes nothing.
    report
        Also write ``report.html`` and the PNG plots.
    progress
        Called as ``progress(t_s, total_s)`` while flying.
    design_result, design_path
        Fly this design (object, or file written by ``amtc design``) instead of the cached
        or freshly computed one.
    adapt, plant_adapt
        Switch control / plant adaptation on or off at the start (None: as the scenario
        says; a controller suffix wins).
    log_format
        ``csv``, ``mcap`` or ``both`` (see :func:`write_outputs`).
    on_advance
        Called with the native simulation after each advance (e.g.
        :meth:`amtc.flight.mavlink.MavlinkStream.feed`, which streams and paces the flight).
    keep_log
        Keep the whole log in memory (``FlightResult.log``). False: nothing of it is kept
        (memory bounded whatever the duration; ``FlightResult.log`` is None), the summary
        comes from running statistics (:class:`amtc.flight.stream.FlightStats`) and the
        report is drawn from ``log.csv``. Either way the log files are written as the
        flight goes.
    report_scratch
        With ``keep_log=False``, ``report=False`` and an MCAP-only ``log_format``: still
        write the scratch CSV :func:`write_report_from_files` draws a report from later.
    on_csv_closed
        Called as ``on_csv_closed(summary, events)`` once the summary is formed and the
        CSV log (or the report's scratch CSV) is complete on disk, before the MCAP file is
        finished (``amtc fly`` starts drawing its report there,
        :class:`amtc.flight.reportproc.ReportWorker`).

    Raises
    ------
    ConfigError
        A bad scenario or option.
    """
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    label = controller or sc.controller
    ctrl, c_on, p_on = parse_controller(label)
    adapt = c_on if c_on is not None else adapt
    plant_adapt = p_on if p_on is not None else plant_adapt
    if c_on is False:
        plant_adapt = False
    if log_format not in LOG_FORMATS:
        raise ConfigError(f"--log = {log_format!r}: one of {', '.join(LOG_FORMATS)}")
    dsg = design_result or get_design(sc, design_path=design_path)
    cfg = sim_config(sc, dsg, controller=ctrl, seed=seed, adapt=adapt, plant_adapt=plant_adapt)
    wall0 = time.perf_counter()
    sim = _core.Simulation(json.dumps(cfg, allow_nan=False))
    labels = list(sim.mode_labels())
    limits = vehicle_for(sc).limits()
    out = Path(out_dir) if out_dir is not None else None
    sink = None
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        sink = _LogSink(out, sc, dsg, log_format=log_format, report_csv=(report or report_scratch) and not keep_log)
    stats = FlightStats(dsg.modes, limits["min"], limits["max"]) if not keep_log else None
    chunks: list[np.ndarray] = []
    seen: list[dict[str, Any]] = []  # the events converted so far (the sink's)
    total = duration_limit_s(sc)
    t = 0.0
    done = False
    try:
        while not done:
            t += ADVANCE_CHUNK_S
            done = sim.advance_to(t)
            if on_advance is not None:
                on_advance(sim)
            # The rows of this stretch leave the core now: to the files at once, and
            # either kept (the in-memory log) or folded into the running statistics.
            raw = np.asarray(sim.take_log())
            if len(raw):
                if keep_log:
                    chunks.append(raw)
                part = log_from_rows(raw, labels, limits)
                if stats is not None:
                    stats.add(part)
                if sink is not None:
                    # Only the events new since the last stretch are converted.
                    raw_events = sim.events()
                    seen.extend(_events(raw_events[len(seen):]))
                    sink.add(part, seen)
            if progress is not None:
                progress(min(sim.time_s, total), total)
        wall = time.perf_counter() - wall0
        events = _events(sim.events())
        kw = dict(counts=dict(sim.counts()), mission_done=sim.mission_done(), fault=sim.fault(),
                  geofence_violated=sim.geofence_violated(), wall_time_s=wall)
        if keep_log:
            raw_all = np.concatenate(chunks) if chunks else np.zeros((0, len(LOG_INDEX)))
            log: FlightLog | None = log_from_rows(raw_all, labels, limits)
            del chunks, raw_all
            assert log is not None
            summary = flight_summary(sc, dsg, cfg, controller=label, log=log, events=events,
                                     adaptation=_adaptation_summary(sim, log.apm_error, events), **kw)  # type: ignore[arg-type]
        else:
            log = None
            assert stats is not None
            summary = stream_summary(sc, dsg, cfg, controller=label, stats=stats, events=events,
                                     adaptation=_adaptation_summary(sim, None, events, stats=stats), **kw)  # type: ignore[arg-type]
        # Drop the native Simulation here, on this thread: it is not Send, and a frame kept
        # alive elsewhere (a Dask worker's profiler samples frames) would drop it on another.
        del sim
        if sink is not None:
            sink.finish(summary, events, on_csv_closed=on_csv_closed)
            sink = None
        elif on_csv_closed is not None:
            on_csv_closed(summary, events)
    finally:
        if sink is not None:
            sink.close()
    if out is not None:
        write_events_csv(events, out / "events.csv")
        write_summary_json(summary, out / "summary.json")
        if report:  # from the file only when the log was not kept
            write_report_from_files(out, sc, dsg, summary, events, log_format=log_format, log=log)
    return FlightResult(summary=summary, log=log, events=events, out_dir=out)


#: Simulated seconds per advance of the native flight: the rows of each stretch are then
#: written out (and the progress bar moves).
ADVANCE_CHUNK_S = 2.0
#: The scratch log an MCAP-only flight's report is drawn from (removed afterwards).
REPORT_SCRATCH_CSV = ".report-log.csv"


class _LogSink:
    """``log.csv`` and/or ``log.mcap`` written stretch by stretch during a flight, by a
    writer thread: the native writers format and compress with the GIL released, so the
    files are written while the next stretch is flown (the MCAP file is ≈ 0.2 s of CPU
    for the paper flight). Each stretch is written whole and in order, as it would be on
    the flight's own thread (the same bytes); at most a few stretches wait."""

    def __init__(self, out: Path, sc: Scenario, dsg: Design, *, log_format: str, report_csv: bool) -> None:
        import queue
        import threading

        from amtc.flight.mcaplog import McapLogWriter
        from amtc.flight.metrics import CsvLogWriter

        self.dsg = dsg
        # An MCAP-only flight whose report is drawn from the file gets a scratch CSV.
        csv_path = out / "log.csv" if log_format in ("csv", "both") else out / REPORT_SCRATCH_CSV
        self.csv = CsvLogWriter(csv_path) if log_format in ("csv", "both") or report_csv else None
        try:
            self.mcap = McapLogWriter(out / "log.mcap", plan_ned_ft=plan_waypoints(sc)) if log_format in ("mcap", "both") else None
        except BaseException:
            if self.csv is not None:
                self.csv.close()
            raise
        self.sc = sc
        self.n_events = 0
        self._error: BaseException | None = None
        self._queue: queue.Queue[tuple[FlightLog, list[dict[str, Any]]] | None] = queue.Queue(maxsize=4)
        self._thread: threading.Thread | None = threading.Thread(target=self._run, name="amtc-log-writer", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            if self._error is not None:
                continue  # a write failed: the rest is dropped, the flight's thread raises
            try:
                self._write(*item)
            except BaseException as exc:  # noqa: BLE001 - raised on the flight's thread
                self._error = exc

    def _write(self, part: FlightLog, new_events: list[dict[str, Any]]) -> None:
        from amtc.flight.metrics import log_rows

        # One row array for both files (the CSV writes its columns, not alpha_unadapted).
        ua = _unadapted_alpha(part, self.dsg) if self.mcap is not None else None
        rows = log_rows(part, ua)
        if self.csv is not None:
            self.csv.add(part, rows)
        if self.mcap is not None:
            self.mcap.add(part, new_events, unadapted_alpha=ua, rows=rows)

    def _raise(self) -> None:
        if self._error is not None:
            err, self._error = self._error, None
            raise err

    def _join(self) -> None:
        """Wait until every stretch handed over is written."""
        if self._thread is not None:
            self._queue.put(None)
            self._thread.join()
            self._thread = None

    def add(self, part: FlightLog, events: list[dict[str, Any]]) -> None:
        self._raise()
        new = events[self.n_events:]
        self.n_events = len(events)
        self._queue.put((part, new))

    def finish(self, summary: dict[str, Any], events: list[dict[str, Any]], *,
               on_csv_closed: Callable[[dict[str, Any], list[dict[str, Any]]], None] | None = None) -> None:
        self._join()
        self._raise()
        if self.csv is not None:
            self.csv.close()
        if on_csv_closed is not None:
            on_csv_closed(summary, events)
        if self.mcap is not None:
            meta = {"scenario": self.sc.name, "controller": str(summary.get("controller", "")),
                    "completed": str(summary.get("completed")), "reason": str(summary.get("reason") or "")}
            self.mcap.add(FlightLog(t_s=np.zeros(0), x=np.zeros((0, 13)), x_d=np.zeros((0, 13)), u=np.zeros((0, 5)),
                                    mode=np.zeros(0, dtype=str), task_id=np.zeros(0, dtype=np.int64),
                                    alpha=np.zeros(0), saturated=np.zeros((0, 5), dtype=bool)),
                          events[self.n_events:])
            self.mcap.finish(metadata=meta)

    def close(self) -> None:
        self._join()
        self._error = None
        if self.csv is not None:
            self.csv.close()
        if self.mcap is not None:
            self.mcap.close()


def write_report_from_files(out: Path, sc: Scenario, dsg: Design, summary: dict[str, Any],
                            events: list[dict[str, Any]], *, log_format: str = "both",
                            log: FlightLog | None = None, remove_scratch: bool = True) -> None:
    """The report of a flight whose log was streamed to ``out``: drawn from ``log.csv``
    (every k-th row of a long flight, :func:`amtc.flight.stream.read_log_for_report`), or
    from ``log`` when the flight kept it in memory. An MCAP-only flight without ``log``
    gets no report (the MCAP file is for Foxglove). Its scratch CSV is removed afterwards
    unless ``remove_scratch`` is False."""
    from amtc.flight.report import write_report
    from amtc.flight.stream import read_log_for_report

    limits = vehicle_for(sc).limits()
    scratch = out / REPORT_SCRATCH_CSV
    try:
        src = out / "log.csv" if log_format in ("csv", "both") else scratch
        if log is None and src.is_file():
            n = int(round(summary["flight_time_s"] / sc.dt_s)) + 1
            log = read_log_for_report(src, n, u_min=limits["min"], u_max=limits["max"])
        if log is None:
            return
        write_report(out, log, summary, events, plan_path=plan_waypoints(sc),
                     unadapted_alpha=_unadapted_alpha(log, dsg))
    finally:
        if remove_scratch:
            scratch.unlink(missing_ok=True)


def _completed(counts: dict[str, int], mission_done: bool, fault: str | None, geofence_violated: bool,
               sustained: float) -> bool:
    """A flight is completed when the mission ran out of tasks, every task succeeded (a
    preempted one does not count against it), no component faulted, the vehicle never left
    the geofence, and no actuator stayed at a position limit longer than
    :data:`SUSTAINED_SATURATION_S`."""
    return bool(
        mission_done
        and fault is None
        and not geofence_violated
        and counts["failed"] == 0
        and counts["succeeded"] + counts["preempted"] == counts["total"]
        and sustained <= SUSTAINED_SATURATION_S
    )


def _mode_names(dsg: Design) -> tuple[str, ...]:
    return tuple(m["name"] for m in dsg.modes) + tuple("~".join(t["modes"]) for t in dsg.transitions)


def _bookkeeping(summary: dict[str, Any], sc: Scenario, cfg: dict[str, Any], *, counts: dict[str, int],
                 fault: str | None, geofence_violated: bool, sustained: float, adaptation: dict[str, Any],
                 transition_position_error: Any, transition_region_rms: Any) -> None:
    """The summary's fields that do not come from the log's metrics (both summaries)."""
    from amtc.flight.provenance import scenario_hash, version

    summary["tasks"]["preempted"] = counts["preempted"]
    summary["seed"] = cfg["wind"]["turbulence_seed"]
    summary["geofence_violated"] = bool(geofence_violated)
    summary["fault"] = fault
    summary["longest_saturation_s"] = sustained
    summary["transition_position_error_ft"] = transition_position_error
    summary["transition_region_rms_ft"] = transition_region_rms
    summary["adaptation"] = adaptation
    summary["amtc_version"] = version()
    summary["scenario_hash"] = scenario_hash(sc)


def stream_summary(
    sc: Scenario,
    dsg: Design,
    cfg: dict[str, Any],
    *,
    controller: str,
    stats: FlightStats,
    events: list[dict[str, Any]],
    counts: dict[str, int],
    mission_done: bool,
    fault: str | None,
    geofence_violated: bool,
    wall_time_s: float,
    adaptation: dict[str, Any],
) -> dict[str, Any]:
    """:func:`flight_summary` from the running statistics of a streamed log."""
    sustained = stats.sat_best_any * sc.dt_s
    completed = _completed(counts, mission_done, fault, geofence_violated, sustained)
    summary = stats.summarize(
        scenario=sc.name, controller=controller,
        tasks={"total": counts["total"], "succeeded": counts["succeeded"], "failed": counts["failed"]},
        completed=completed, wall_time_s=wall_time_s,
        mode_names=_mode_names(dsg),
    )
    summary["switches"] = stats.switches if len(stats) > 1 else 0
    _bookkeeping(summary, sc, cfg, counts=counts, fault=fault, geofence_violated=geofence_violated,
                 sustained=sustained, adaptation=adaptation,
                 transition_position_error=stats.in_transition_pos.result(),
                 transition_region_rms=stats.region.result()["rms"])
    sat_runs = [(stats.sat_best[i], stats.sat_best_start_s[i]) for i in range(5)]
    summary["reason"] = None if completed else _reason(
        sc, events, counts=counts, mission_done=mission_done, fault=fault, geofence_violated=geofence_violated,
        sat_runs=sat_runs, last_task=stats.task_last if len(stats) else -1)
    return summary


def flight_summary(
    sc: Scenario,
    dsg: Design,
    cfg: dict[str, Any],
    *,
    controller: str,
    log: FlightLog,
    events: list[dict[str, Any]],
    counts: dict[str, int],
    mission_done: bool,
    fault: str | None,
    geofence_violated: bool,
    wall_time_s: float,
    adaptation: dict[str, Any],
) -> dict[str, Any]:
    """The ``summary.json`` of a flight, in process or distributed: the metrics of
    :func:`amtc.flight.metrics.summarize` plus completion and the flight's bookkeeping.

    A flight is *completed* when the mission ran out of tasks, every task succeeded (a
    preempted one does not count against it), no component faulted, the vehicle never left
    the geofence, and no actuator stayed at a position limit longer than
    :data:`SUSTAINED_SATURATION_S`.
    """
    sustained = _longest_run_s(np.asarray(log.saturated.any(axis=1)), sc.dt_s)
    completed = _completed(counts, mission_done, fault, geofence_violated, sustained)
    summary = summarize(
        log,
        scenario=sc.name,
        controller=controller,
        tasks={"total": counts["total"], "succeeded": counts["succeeded"], "failed": counts["failed"]},
        completed=completed,
        wall_time_s=wall_time_s,
        mode_names=_mode_names(dsg),
    )
    summary["switches"] = int(np.count_nonzero(log.mode[1:] != log.mode[:-1])) if len(log) > 1 else 0
    # The same transition regions for every controller (by the state, not by the mode
    # labels only amtc emits): the figure controllers are compared on.
    _bookkeeping(summary, sc, cfg, counts=counts, fault=fault, geofence_violated=geofence_violated,
                 sustained=sustained, adaptation=adaptation,
                 transition_position_error=transition_position_error(log),
                 transition_region_rms=transition_region_rms(log, dsg.modes))
    summary["reason"] = None if completed else non_completion_reason(
        sc, log, events, counts=counts, mission_done=mission_done, fault=fault,
        geofence_violated=geofence_violated)
    return summary


def non_completion_reason(
    sc: Scenario,
    log: FlightLog,
    events: list[dict[str, Any]],
    *,
    counts: dict[str, int],
    mission_done: bool,
    fault: str | None,
    geofence_violated: bool,
) -> str:
    """Why a flight did not complete, in one line: each cause that applies (a fault, the
    geofence, every failed task with its reason, a sustained saturation with the actuator,
    its start and length, the duration limit with the task that was running), joined
    by ``; ``. The texts come from the core's event sentences and from the log."""
    sat_runs = []
    for i in range(len(ACTUATOR_NAMES)):
        best, start, run = 0, 0, 0
        for k, f in enumerate(log.saturated[:, i].tolist()):
            run = run + 1 if f else 0
            if run > best:
                best, start = run, k - run + 1
        sat_runs.append((best, float(log.t_s[start]) if best else math.nan))
    return _reason(sc, events, counts=counts, mission_done=mission_done, fault=fault,
                   geofence_violated=geofence_violated, sat_runs=sat_runs,
                   last_task=int(log.task_id[-1]) if len(log) else -1)


def _reason(
    sc: Scenario,
    events: list[dict[str, Any]],
    *,
    counts: dict[str, int],
    mission_done: bool,
    fault: str | None,
    geofence_violated: bool,
    sat_runs: list[tuple[int, float]],
    last_task: int,
) -> str:
    """:func:`non_completion_reason` from the longest saturation run per actuator
    (samples, start time) and the task running at the end."""
    parts: list[str] = []
    if fault is not None:
        parts.append(fault)
    if geofence_violated:
        fence = [e for e in events if e["detail"].startswith("geofence:")]
        parts.append(f"left the geofence at t = {fence[0]['t_s']:g} s ({fence[0]['detail'][10:]})" if fence
                     else "left the geofence")
    failed = [e for e in events if re.match(r"task \d+ failed:", e["detail"])]
    for e in failed[:3]:
        parts.append(f"{e['detail']} (t = {e['t_s']:g} s)")
    if len(failed) > 3:
        parts.append(f"{len(failed) - 3} more tasks failed")
    dt = sc.dt_s
    for name, (best, start_s) in zip(ACTUATOR_NAMES, sat_runs):
        if best * dt > SUSTAINED_SATURATION_S:
            parts.append(f"{name} held at a position limit for {best * dt:.2f} s from t = {start_s:.2f} s "
                         f"(more than {SUSTAINED_SATURATION_S:g} s)")
    if not mission_done and fault is None:
        running = last_task
        left = counts["total"] - counts["succeeded"] - counts["failed"] - counts["preempted"]
        what = f"task {running} still running" if running >= 0 else "no task running"
        parts.append(f"the duration limit {duration_limit_s(sc):g} s was reached with {what} and {left} tasks not done")
    if not parts:
        parts.append(f"{counts['total'] - counts['succeeded'] - counts['preempted']} of {counts['total']} tasks "
                     "did not succeed")
    return "; ".join(parts)


def write_outputs(
    out_dir: str | Path | None,
    sc: Scenario,
    dsg: Design,
    log: FlightLog,
    summary: dict[str, Any],
    events: list[dict[str, Any]],
    *,
    report: bool,
    log_format: str = "both",
) -> Path | None:
    """Write ``log.csv`` and/or ``log.mcap`` (``log_format``: ``csv``, ``mcap`` or
    ``both``), ``events.csv``, ``summary.json`` and (with ``report``) the report into
    ``out_dir``; the log first, so that a failure later still leaves it."""
    if out_dir is None:
        return None
    if log_format not in LOG_FORMATS:
        raise ConfigError(f"--log = {log_format!r}: one of {', '.join(LOG_FORMATS)}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    unadapted = _unadapted_alpha(log, dsg)
    if log_format in ("csv", "both"):
        write_log_csv(log, out / "log.csv")
    if log_format in ("mcap", "both"):
        from amtc.flight.mcaplog import write_mcap_log

        meta = {"scenario": sc.name, "controller": str(summary.get("controller", "")),
                "completed": str(summary.get("completed")), "reason": str(summary.get("reason") or "")}
        write_mcap_log(log, events, out / "log.mcap", plan_ned_ft=plan_waypoints(sc), unadapted_alpha=unadapted,
                       metadata=meta)
    write_events_csv(events, out / "events.csv")
    write_summary_json(summary, out / "summary.json")
    if report:
        from amtc.flight.report import write_report

        write_report(out, log, summary, events, plan_path=plan_waypoints(sc), unadapted_alpha=unadapted)
    return out


def _adaptation_summary(sim: Any, apm_error: np.ndarray | None, events: list[dict[str, Any]], *,
                        stats: FlightStats | None = None) -> dict[str, Any]:
    """``summary["adaptation"]``: the switches at the end, counts, and the APM's running
    prediction error inside the adapted transitions (mean, max), from the log's
    ``apm_error`` column or the running statistics of a streamed log."""
    counts = sim.adaptation_counts()
    if counts is None:
        return {"control": False, "plant": False, "acm_updates": 0, "apm_updates": 0, "frozen_events": 0,
                "apm_error": {"mean": None, "max": None}}
    out = dict(counts)
    if stats is not None:
        out["apm_error"] = stats.apm_error()
    else:
        apm = apm_error if apm_error is not None else np.zeros(0)
        finite = apm[np.isfinite(apm)]
        out["apm_error"] = {
            "mean": float(np.mean(finite)) if finite.size else None,
            "max": float(np.max(finite)) if finite.size else None,
        }
    out["frozen_reasons"] = [e["detail"] for e in events if "frozen:" in e["detail"]]
    return out


def _acm_text(dsg: Design, label: str) -> str:
    """The JSON text of the design's ACM of transition ``label`` (``a~b``), made once per
    design (the log writer asks for it at every stretch of flight)."""
    global _ACM_TEXTS
    if _ACM_TEXTS is None or _ACM_TEXTS[0] is not dsg:
        _ACM_TEXTS = (dsg, {"~".join(t["modes"]): json.dumps(t["acm"]) for t in dsg.transitions
                            if t.get("acm") is not None})
    return _ACM_TEXTS[1][label]


#: The last design asked of :func:`_acm_text` and its ACMs' JSON texts.
_ACM_TEXTS: tuple[Design, dict[str, str]] | None = None


def _unadapted_alpha(log: FlightLog, dsg: Design) -> np.ndarray | None:
    """α the design's (un-adapted) ACMs give at the logged states, NaN outside the
    transitions: the "without adaptation" curve of the report (no second flight needed;
    it is the blend the same states would have got, not a second trajectory)."""
    by_label = {"~".join(t["modes"]): t.get("acm") for t in dsg.transitions}
    if not any(by_label.values()):
        return None
    out = np.full(len(log), np.nan)
    modes = log.mode
    for k, acm in by_label.items():
        if acm is None:
            continue
        mask = np.asarray(modes == k, dtype=bool)
        if mask.any():
            alpha = _core.acm_alpha_rows(_acm_text(dsg, k), np.ascontiguousarray(log.x, dtype=np.float64), mask)
            out[mask] = alpha[mask]
    return out
