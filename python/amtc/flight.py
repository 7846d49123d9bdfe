"""Fly a scenario in software-in-the-loop and write its log, summary and report (SPEC §8).

:func:`design_for` turns a scenario's modes into local LQR designs and a trim schedule
(design-time work in Python); :func:`fly` builds the native flight graph (planner,
trajectory generator, controller, plant — all in :mod:`amtc._core`), runs it, and
writes ``log.csv``, ``events.csv``, ``summary.json`` and ``report.html`` (+ PNGs).
"""

from __future__ import annotations

import json
import re
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from amtc import _core, design
from amtc.errors import ConfigError
from amtc.metrics import FlightLog, summarize, write_events_csv, write_log_csv, write_summary_json
from amtc.scenario import PLANT_STEP_S, STATE_NAMES, ModeSpec, Scenario, load_scenario

NX, NU = 13, 5
IX_VX = 6

#: A mode's membership width on forward speed is chosen so that μ = 0.5 one third of the
#: way to its nearest neighbour: regions μ ≥ 0.5 then never overlap, and the middle third
#: between two neighbouring modes is their transition.
MEMBERSHIP_FRACTION = 1.0 / 3.0
#: A saturation run longer than this counts as "sustained" (the flight is not completed).
SUSTAINED_SATURATION_S = 1.0
#: Extra trim-schedule speeds between the modes, ft/s (the set point's attitude and rotor
#: speed are interpolated in this table).
SCHEDULE_STEP_FT_S = 10.0


@dataclass(frozen=True)
class ModeDesignResult:
    """A mode's local controller and membership (SPEC §6)."""

    name: str
    speed_ft_s: float
    local: design.LocalDesign
    sigma: np.ndarray

    def to_core(self) -> dict[str, Any]:
        """The JSON the native ``ModeDesign`` reads."""
        return {
            "name": self.name,
            "speed_ft_s": self.speed_ft_s,
            "k": self.local.K.tolist(),
            "x_trim": self.local.trim.x.tolist(),
            "u_trim": self.local.trim.u.tolist(),
            "sigma": self.sigma.tolist(),
        }


@dataclass(frozen=True)
class Design:
    """Everything designed off line for a scenario: modes and the trim schedule."""

    modes: list[ModeDesignResult]
    schedule: dict[str, list[float]]
    dt_s: float


def default_sigma(modes: list[ModeSpec]) -> list[np.ndarray]:
    """Default membership Σ diagonals: only forward speed (heading frame) defines a mode."""
    speeds = np.array([m.speed_ft_s for m in modes])
    out = []
    for i, m in enumerate(modes):
        sigma = np.zeros(NX)
        others = np.abs(np.delete(speeds, i) - speeds[i])
        gap = float(np.min(others)) if others.size else 20.0
        sigma[IX_VX] = np.sqrt(np.log(2.0)) / (MEMBERSHIP_FRACTION * gap)
        if m.sigma:
            for key, value in m.sigma.items():
                sigma[STATE_NAMES.index(key)] = value
        out.append(sigma)
    return out


def design_for(scenario: Scenario, *, vehicle: Any = None) -> Design:
    """Design the scenario's local controllers and trim schedule.

    Raises
    ------
    InfeasibleError
        A mode has no trim.
    SolverError
        A mode's LQR problem has no stabilizing solution.
    """
    heli = vehicle if vehicle is not None else vehicle_for(scenario)
    modes = sorted(scenario.modes, key=lambda m: m.speed_ft_s)
    sigmas = default_sigma(modes)
    results = []
    for m, sigma in zip(modes, sigmas):
        Q = None if m.q is None else np.diag(m.q)
        R = None if m.r is None else np.diag(m.r)
        local = design.design_local_controller(m.name, m.speed_ft_s, dt=scenario.dt_s, Q=Q, R=R, vehicle=heli)
        results.append(ModeDesignResult(name=m.name, speed_ft_s=m.speed_ft_s, local=local, sigma=sigma))
    top = max(s.limits.max_speed_ft_s for s in scenario.sections) if scenario.sections else modes[-1].speed_ft_s
    top = min(max(top, modes[-1].speed_ft_s), heli.top_speed_ft_s)
    speeds = sorted(set(np.round(np.arange(0.0, top + 1e-9, SCHEDULE_STEP_FT_S), 6)) | {m.speed_ft_s for m in modes})
    trims = {r.speed_ft_s: r.local.trim for r in results}
    rows = []
    for v in speeds:
        tr = trims.get(v) or design.trim(v, vehicle=heli)
        rows.append((v, tr.x[3], tr.x[4], tr.x[12]))
    schedule = {
        "speeds_ft_s": [r[0] for r in rows],
        "roll_rad": [r[1] for r in rows],
        "pitch_rad": [r[2] for r in rows],
        "rpm": [r[3] for r in rows],
    }
    return Design(modes=results, schedule=schedule, dt_s=scenario.dt_s)


def vehicle_for(scenario: Scenario) -> Any:
    """The native helicopter of a scenario (built-in or file)."""
    path = scenario.vehicle_path
    return design.load_vehicle(str(path) if path is not None else scenario.vehicle)


def sim_config(scenario: Scenario, dsg: Design, *, controller: str, seed: int | None) -> dict[str, Any]:
    """The native ``SimConfig`` for a scenario, a design and the run's options."""
    heli = vehicle_for(scenario)
    start = scenario.start
    start_trim = design.trim(start.speed_ft_s, heading_deg=start.heading_deg, vehicle=heli)
    x0 = start_trim.x.copy()
    x0[0:3] = start.position_ned_ft
    turb = scenario.wind.turbulence
    turb_seed = int(seed) if seed is not None else int(turb.seed)
    replans = []
    for i, ev in enumerate(scenario.events):
        if ev.adaptation is not None or ev.controller is not None:
            what = "adaptation" if ev.adaptation is not None else "controller"
            raise ConfigError(
                f"{scenario.source}: events[{i}].{what}: this build has no adaptation mechanism or "
                "run-time controller swap yet; only replan events are flown"
            )
        if ev.replan is not None:
            replans.append({"at_s": ev.at_s, "how": ev.replan.how, "mission_json": scenario.replan_json(i)})
    policy: Any = scenario.failure_policy.kind
    if policy == "retry":
        policy = {"retry": {"max_retries": scenario.failure_policy.max_retries}}
    return {
        "name": scenario.name,
        "dt_s": scenario.dt_s,
        "substep_s": PLANT_STEP_S,
        "vehicle_toml": heli.to_toml(),
        "vehicle_source": heli.source,
        "start_state": x0.tolist(),
        "start_input": start_trim.u.tolist(),
        "wind": {
            "steady_ned_ft_s": list(scenario.wind.steady_ned_ft_s),
            "turbulence_intensity_ft_s": float(turb.intensity_ft_s),
            "turbulence_seed": turb_seed,
        },
        "mission_json": scenario.mission_json(),
        "failure_policy": policy,
        "trim_schedule": dsg.schedule,
        "controller": controller,
        "modes": [m.to_core() for m in dsg.modes],
        "replans": replans,
        "duration_limit_s": float(scenario.duration_limit_s),
    }


@dataclass
class FlightResult:
    """What a flight produced."""

    summary: dict[str, Any]
    log: FlightLog
    events: list[dict[str, Any]]
    out_dir: Path | None

    @property
    def completed(self) -> bool:
        return bool(self.summary["completed"])


_TASK_RE = re.compile(r"task=(\d+)")


def _events(raw: list[tuple[float, str, str, str]]) -> list[dict[str, Any]]:
    out = []
    for t, source, kind, msg in raw:
        m = _TASK_RE.search(msg)
        out.append({"t_s": t, "source": source, "kind": kind.lower(), "task_id": int(m.group(1)) if m else None, "detail": msg})
    return out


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
) -> FlightResult:
    """Fly a scenario and (with ``out_dir``) write log, events, summary and report.

    Parameters
    ----------
    scenario
        A scenario object, a built-in name or a file.
    controller
        Override the scenario's controller (``hover-lqr`` or ``switched``).
    seed
        Override the turbulence seed.
    out_dir
        Where to write the outputs; None writes nothing.
    report
        Also write ``report.html`` and the PNG plots.
    progress
        Called as ``progress(t_s, total_s)`` while flying.

    Raises
    ------
    ConfigError
        A bad scenario or option.
    """
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    ctrl = controller or sc.controller
    if ctrl not in _core.CONTROLLERS:
        raise ConfigError(f"--controller = {ctrl!r}: unknown controller; one of {', '.join(_core.CONTROLLERS)}")
    dsg = design_result or design_for(sc)
    cfg = sim_config(sc, dsg, controller=ctrl, seed=seed)
    wall0 = time.perf_counter()
    sim = _core.Simulation(json.dumps(cfg, allow_nan=False))
    total = float(sc.duration_limit_s)
    chunk = 2.0
    t = 0.0
    done = False
    while not done:
        t += chunk
        done = sim.advance_to(t)
        if progress is not None:
            progress(min(sim.time_s, total), total)
    wall = time.perf_counter() - wall0

    raw = np.asarray(sim.log())
    labels = sim.mode_labels()
    codes = raw[:, 32].astype(int)
    heli = vehicle_for(sc)
    lim = heli.limits()
    log = FlightLog(
        t_s=raw[:, 0].copy(),
        x=raw[:, 1:14].copy(),
        x_d=raw[:, 14:27].copy(),
        u=raw[:, 27:32].copy(),
        mode=np.array([labels[c] if 0 <= c < len(labels) else "none" for c in codes], dtype=object),
        task_id=raw[:, 34].astype(np.int64),
        alpha=raw[:, 33].copy(),
        saturated=raw[:, 35:40] > 0.5,
        u_min=np.asarray(lim["min"]),
        u_max=np.asarray(lim["max"]),
    )
    events = _events(sim.events())
    counts = dict(sim.counts())
    sustained = _longest_run_s(log.saturated.any(axis=1), sc.dt_s)
    completed = bool(
        sim.mission_done()
        and sim.fault() is None
        and not sim.geofence_violated()
        and counts["failed"] == 0
        and counts["succeeded"] == counts["total"]
        and sustained <= SUSTAINED_SATURATION_S
    )
    summary = summarize(
        log,
        scenario=sc.name,
        controller=ctrl,
        tasks={"total": counts["total"], "succeeded": counts["succeeded"], "failed": counts["failed"]},
        completed=completed,
        wall_time_s=wall,
        mode_names=tuple(m.name for m in dsg.modes),
    )
    summary["tasks"]["preempted"] = counts["preempted"]
    summary["seed"] = cfg["wind"]["turbulence_seed"]
    summary["geofence_violated"] = bool(sim.geofence_violated())
    summary["fault"] = sim.fault()
    summary["longest_saturation_s"] = sustained
    out = None
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        write_log_csv(log, out / "log.csv")
        write_events_csv(events, out / "events.csv")
        write_summary_json(summary, out / "summary.json")
        if report:
            from amtc.report import write_report

            write_report(out, log, summary, events)
    return FlightResult(summary=summary, log=log, events=events, out_dir=out)
