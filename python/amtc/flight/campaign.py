"""Monte-Carlo campaigns (``amtc campaign``): one scenario flown by several controllers over
many seeded, randomized runs on a Dask cluster, with per-run rows, statistics and plots.

A campaign names a scenario, controllers (``amtc`` and ``amtc:no-adapt`` are separate
entries), a number of seeds, a campaign seed and parameter distributions or grids
(turbulence intensity, steady wind, payload weight and time, vehicle-mismatch scales,
start offsets). Sample ``k`` (0 … seeds − 1) draws its turbulence seed and every random
parameter from ``numpy.random.SeedSequence(campaign_seed, spawn_key=(k, i))``, ``i`` fixed
per parameter (:data:`PARAMETERS`), never from a worker or a clock: a campaign gives the
same rows run for run whatever the worker count, and every controller (and every grid
case) flies the same samples, so pairs of controllers are compared on the same seeds.

Each run is one in-process flight (:func:`amtc.flight.fly`) of the design computed once on
the client and shipped to the workers. Results (see :func:`run_campaign`):
``runs.parquet`` / ``runs.csv`` (one row per run), ``stats.json`` (per controller and
figure: n, mean, std, p95, worst), ``paired.json`` (per pair of controllers and figure:
the ratio distribution and Wilcoxon signed-rank tests), ``plots/campaign.png`` (box and
violin per figure and controller), ``worst/`` (the full log, events, summary and report of each
controller's worst runs, flown again: a flight is deterministic) and ``campaign.json``.
Why Dask and not Ray: ``docs/campaign.md``.
"""

from __future__ import annotations

import itertools
import json
import math
import time
import uuid
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, Strict, ValidationError, field_validator, model_validator

from amtc.errors import AmtcError, ConfigError
from amtc.scenario import (
    Scenario,
    ScenarioError,
    _fmt,
    _to_scenario_error,
    _UniqueKeyLoader,
    load_scenario,
    scenario_from_dict,
)

__all__ = [
    "FIGURES",
    "PARAMETERS",
    "Campaign",
    "CampaignError",
    "Distribution",
    "campaign_from_options",
    "flatten_summary",
    "load_campaign",
    "paired_statistics",
    "plan_runs",
    "run_campaign",
    "sample_parameters",
]

#: Parameters a campaign can vary, in a fixed order (the order fixes each parameter's
#: stream ``spawn_key=(k, 1 + index)``; the turbulence seed is stream 0), with the range a
#: drawn value must lie in (the scenario's own bounds) and what it does.
PARAMETERS: dict[str, tuple[float, float, str]] = {
    "turbulence_intensity_ft_s": (0.0, 50.0, "Dryden RMS intensity (wind.turbulence.intensity_ft_s)"),
    "wind_speed_ft_s": (0.0, 100.0, "steady horizontal wind speed (replaces wind.steady_ned_ft_s)"),
    "wind_from_deg": (-360.0, 360.0, "direction the steady wind blows from, deg clockwise from north"),
    "payload_delta_weight_lb": (-100.0, 100.0, "a payload event: weight change, lb (positive heavier)"),
    "payload_at_s": (0.0, 100_000.0, "time of that payload event, s"),
    "inertia_scale": (0.2, 5.0, "vehicle_mismatch.inertia_scale (flown ≠ designed)"),
    "lift_slope_scale": (0.5, 2.0, "vehicle_mismatch.lift_slope_scale"),
    "engine_torque_scale": (0.5, 2.0, "vehicle_mismatch.engine_torque_scale"),
    "start_offset_north_ft": (-1000.0, 1000.0, "start position offset, north, ft"),
    "start_offset_east_ft": (-1000.0, 1000.0, "start position offset, east, ft"),
    "start_offset_down_ft": (-1000.0, 1000.0, "start position offset, down, ft (negative is higher)"),
}

#: The figures of the statistics, the plots and the paired comparison, as row columns.
FIGURES: tuple[str, ...] = (
    "completed",
    "position_error_rms_ft",
    "position_error_max_ft",
    "transition_position_error_rms_ft",
    "speed_error_rms_ft_s",
    "heading_error_rms_deg",
    "control_max_step_change_normalized",
    "control_saturated_fraction",
    "switches",
)
#: Figures for which a higher value is better (the worst run is the lowest).
HIGHER_IS_BETTER: frozenset[str] = frozenset({"completed", "tasks_succeeded"})
#: Figures compared pairwise (a lower value is better for each).
PAIRED_FIGURES: tuple[str, ...] = (
    "position_error_rms_ft",
    "position_error_max_ft",
    "transition_position_error_rms_ft",
    "speed_error_rms_ft_s",
    "heading_error_rms_deg",
    "control_max_step_change_normalized",
)
#: Columns that identify a run (before the sampled parameters and the figures).
KEY_COLUMNS: tuple[str, ...] = ("run", "case", "sample", "controller", "seed")
#: Summary entries not in the rows: wall-clock figures (they differ between identical
#: runs; the campaign's timing is in campaign.json) and text lists.
_NOT_IN_ROWS = frozenset({"wall_time_s", "real_time_factor", "scenario", "controller", "seed", "amtc_version"})
_UNITS = ("_ft_s", "_ft", "_deg", "_s", "_lb")
_MAX_SEEDS = 100_000
_MAX_RUNS = 1_000_000


class CampaignRunError(AmtcError):
    """The cluster failed under a campaign (a worker lost, a task cancelled)."""


class CampaignError(ScenarioError):
    """A campaign file or option is invalid (names the file or option, the field, the value)."""


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)


Float = Annotated[float, Strict()]


class Normal(_Model):
    """A normal distribution truncated to ``[min, max]`` (sampled by inverse CDF)."""

    mean: Float
    std: Annotated[float, Strict(), Field(gt=0.0)]
    min: Float
    max: Float

    @model_validator(mode="after")
    def _interval(self) -> Normal:
        if not self.max > self.min:
            raise ValueError(f"max {_fmt(self.max)} must exceed min {_fmt(self.min)}")
        return self


class Distribution(_Model):
    """How one parameter varies: exactly one of

    - ``value: X`` (or just ``X``): the same in every run;
    - ``uniform: [LO, HI]``: uniform on [LO, HI];
    - ``normal: {mean, std, min, max}``: normal, truncated to [min, max];
    - ``choice: [A, B, …]``: one of the values, equally likely;
    - ``grid: [A, B, …]``: every value in turn; the grids of all parameters are crossed and
      every case of the grid is flown with every seed (and every controller).
    """

    value: Float | None = None
    uniform: tuple[Float, Float] | None = None
    normal: Normal | None = None
    choice: Annotated[list[Float], Field(min_length=1, max_length=10_000)] | None = None
    grid: Annotated[list[Float], Field(min_length=1, max_length=10_000)] | None = None

    @model_validator(mode="before")
    @classmethod
    def _shorthand(cls, data: Any) -> Any:
        if isinstance(data, bool):
            raise ValueError("a number or one of value, uniform, normal, choice, grid")
        if isinstance(data, (int, float)):
            return {"value": float(data)}
        if not isinstance(data, dict) or len(data) != 1:
            raise ValueError("a number or a one-key mapping: value, uniform, normal, choice or grid")
        return data

    @model_validator(mode="after")
    def _ordered(self) -> Distribution:
        if self.uniform is not None and not self.uniform[1] >= self.uniform[0]:
            raise ValueError(f"uniform [{_fmt(self.uniform[0])}, {_fmt(self.uniform[1])}]: HI below LO")
        return self

    @property
    def kind(self) -> str:
        return next(k for k in ("value", "uniform", "normal", "choice", "grid") if getattr(self, k) is not None)

    def support(self) -> tuple[float, float]:
        """The smallest and largest value this distribution can give."""
        if self.value is not None:
            return self.value, self.value
        if self.uniform is not None:
            return self.uniform
        if self.normal is not None:
            return self.normal.min, self.normal.max
        vals = self.choice if self.choice is not None else self.grid
        assert vals is not None
        return min(vals), max(vals)

    def draw(self, ss: np.random.SeedSequence) -> float:
        """One value from the stream ``ss`` (a grid parameter is not drawn)."""
        if self.value is not None:
            return float(self.value)
        rng = np.random.default_rng(ss)
        if self.uniform is not None:
            lo, hi = self.uniform
            return float(lo + (hi - lo) * rng.random())
        if self.normal is not None:
            from scipy.stats import truncnorm

            n = self.normal
            a, b = (n.min - n.mean) / n.std, (n.max - n.mean) / n.std
            v = float(truncnorm.ppf(rng.random(), a, b, loc=n.mean, scale=n.std))
            return min(max(v, n.min), n.max)
        if self.choice is not None:
            return float(self.choice[int(rng.integers(len(self.choice)))])
        raise ValueError("a grid parameter is not drawn")


class Parameters(_Model):
    """The varied parameters (see :data:`PARAMETERS`); an absent one keeps the scenario's."""

    turbulence_intensity_ft_s: Distribution | None = None
    wind_speed_ft_s: Distribution | None = None
    wind_from_deg: Distribution | None = None
    payload_delta_weight_lb: Distribution | None = None
    payload_at_s: Distribution | None = None
    inertia_scale: Distribution | None = None
    lift_slope_scale: Distribution | None = None
    engine_torque_scale: Distribution | None = None
    start_offset_north_ft: Distribution | None = None
    start_offset_east_ft: Distribution | None = None
    start_offset_down_ft: Distribution | None = None

    @model_validator(mode="after")
    def _in_range(self) -> Parameters:
        for name, (lo, hi, _) in PARAMETERS.items():
            d = getattr(self, name)
            if d is None:
                continue
            a, b = d.support()
            if not (a >= lo and b <= hi):
                raise ValueError(f"{name}: {d.kind} reaches [{_fmt(a)}, {_fmt(b)}], outside [{_fmt(lo)}, {_fmt(hi)}]")
        if (self.payload_delta_weight_lb is None) != (self.payload_at_s is None):
            raise ValueError("payload_delta_weight_lb and payload_at_s go together")
        if self.wind_from_deg is not None and self.wind_speed_ft_s is None:
            raise ValueError("wind_from_deg needs wind_speed_ft_s")
        return self

    def given(self) -> dict[str, Distribution]:
        return {name: getattr(self, name) for name in PARAMETERS if getattr(self, name) is not None}


class Campaign(_Model):
    """A campaign file (YAML)::

        scenario: hover-short            # built-in name or a scenario file (relative to this file)
        controllers: [amtc, amtc:no-adapt, gain-scheduled]
        seeds: 100                       # samples per grid case
        seed: 1                          # campaign seed: every run's seeds derive from it
        keep_worst: 2                    # full logs of each controller's worst runs
        parameters:
          turbulence_intensity_ft_s: {uniform: [0, 6]}
          payload_delta_weight_lb: {normal: {mean: 10, std: 5, min: 0, max: 25}}
          payload_at_s: {uniform: [10, 30]}
          wind_speed_ft_s: {grid: [0, 10]}
    """

    scenario: Annotated[str, Strict(), Field(min_length=1)]
    controllers: Annotated[list[Annotated[str, Strict()]], Field(min_length=1, max_length=32)]
    seeds: Annotated[int, Strict(), Field(ge=1, le=_MAX_SEEDS)] = 10
    seed: Annotated[int, Strict(), Field(ge=0, lt=2**63)] = 1
    keep_worst: Annotated[int, Strict(), Field(ge=0, le=100)] = 2
    parameters: Parameters = Parameters()

    @field_validator("controllers")
    @classmethod
    def _known(cls, v: list[str]) -> list[str]:
        from amtc.flight import parse_controller

        for i, name in enumerate(v):
            try:
                parse_controller(name)
            except ConfigError:
                from amtc import _core

                raise ValueError(f"[{i}] {name!r}: not a controller; one of {', '.join(_core.CONTROLLERS)} "
                                 "(amtc also as amtc:no-adapt, amtc:no-plant-adapt)") from None
            if name in v[:i]:
                raise ValueError(f"[{i}] {name!r}: given twice")
        return v

    def grid_cases(self) -> list[dict[str, float]]:
        """The cases of the crossed grids (one empty case without grids), in file order."""
        grids = [(n, d.grid) for n, d in self.parameters.given().items() if d.grid is not None]
        if not grids:
            return [{}]
        names = [n for n, _ in grids]
        return [dict(zip(names, combo)) for combo in itertools.product(*(g for _, g in grids))]


def _campaign_error(exc: ValidationError, source: str) -> CampaignError:
    e = _to_scenario_error(exc, source)
    return CampaignError(e.file, e.key_path, e.value, e.reason)


def campaign_from_dict(data: Any, *, source_name: str = "<campaign>") -> Campaign:
    """Validate a campaign mapping (errors name the source, the key path and the value)."""
    if not isinstance(data, dict):
        raise CampaignError(source_name, "", _fmt(data), "a campaign is a mapping of keys")
    try:
        camp = Campaign.model_validate(data)
    except ValidationError as exc:
        raise _campaign_error(exc, source_name) from None
    n = len(camp.grid_cases()) * camp.seeds * len(camp.controllers)
    if n > _MAX_RUNS:
        raise CampaignError(source_name, "seeds", str(camp.seeds), f"{n} runs with the grid and controllers; at most {_MAX_RUNS}")
    return camp


@dataclass(frozen=True)
class LoadedCampaign:
    """A checked campaign with its scenario resolved."""

    campaign: Campaign
    scenario: Scenario
    source: str


def load_campaign(path: str | Path) -> LoadedCampaign:
    """Read and check a campaign file and the scenario it names (a relative scenario path
    is resolved against the campaign file's directory)."""
    p = Path(path)
    if not p.is_file():
        raise CampaignError(str(path), "", "", "no such campaign file")
    try:
        data = yaml.load(p.read_text(encoding="utf-8"), Loader=_UniqueKeyLoader)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        raise CampaignError(str(path), "", "", f"YAML syntax error: {exc.problem or exc.context}",
                            line=mark.line + 1 if mark is not None else None) from None
    except yaml.YAMLError as exc:
        raise CampaignError(str(path), "", "", f"YAML error: {exc}") from None
    camp = campaign_from_dict(data, source_name=str(path))
    ref = camp.scenario
    local = p.parent / ref
    sc = load_scenario(local if (ref.endswith((".yaml", ".yml")) and local.is_file()) else ref)
    loaded = LoadedCampaign(camp, sc, str(path))
    plan_runs(loaded)  # every run's scenario is checked before anything flies
    return loaded


def parse_vary(option: str) -> tuple[str, Any]:
    """``--vary NAME=SPEC``: ``NAME=X``, ``NAME=uniform:LO:HI``, ``NAME=normal:MEAN:STD:MIN:MAX``,
    ``NAME=choice:A,B,…`` or ``NAME=grid:A,B,…``; returns (name, the file form)."""
    name, sep, spec = option.partition("=")
    name = name.strip()
    if not sep or name not in PARAMETERS:
        raise CampaignError("options", "--vary", option, f"NAME=SPEC with NAME one of {', '.join(PARAMETERS)}")
    kind, _, rest = spec.partition(":")
    try:
        if not rest:
            return name, float(kind)
        nums = [float(v) for v in rest.replace(",", ":").split(":") if v.strip()]
    except ValueError:
        raise CampaignError("options", "--vary", option, "not a number where one is expected") from None
    if kind == "uniform" and len(nums) == 2:
        return name, {"uniform": nums}
    if kind == "normal" and len(nums) == 4:
        return name, {"normal": dict(zip(("mean", "std", "min", "max"), nums))}
    if kind in ("choice", "grid") and nums:
        return name, {kind: nums}
    raise CampaignError("options", "--vary", option,
                        "SPEC is X, uniform:LO:HI, normal:MEAN:STD:MIN:MAX, choice:A,B,… or grid:A,B,…")


def campaign_from_options(
    scenario: str, *, controllers: Sequence[str], seeds: int, seed: int = 1, keep_worst: int = 2,
    vary: Sequence[str] = (),
) -> LoadedCampaign:
    """A campaign from command-line options (``amtc campaign SCENARIO --controllers … --seeds …``)."""
    params: dict[str, Any] = {}
    for opt in vary:
        name, spec = parse_vary(opt)
        if name in params:
            raise CampaignError("options", "--vary", opt, f"{name} given twice")
        params[name] = spec
    data = {"scenario": scenario, "controllers": list(controllers), "seeds": seeds, "seed": seed,
            "keep_worst": keep_worst, "parameters": params}
    camp = campaign_from_dict(data, source_name="options")
    loaded = LoadedCampaign(camp, load_scenario(scenario), "options")
    plan_runs(loaded)
    return loaded


# ---------------------------------------------------------------- the runs


def sample_parameters(camp: Campaign, sample: int, case: dict[str, float]) -> tuple[int, dict[str, float]]:
    """The turbulence seed and the parameter values of sample ``sample`` in grid case ``case``.

    Depends only on the campaign seed, the sample index and the parameter's fixed index
    in :data:`PARAMETERS` (so adding a parameter changes no other draw).
    """
    seed_ss = np.random.SeedSequence(camp.seed, spawn_key=(sample, 0))
    turb_seed = int(seed_ss.generate_state(1, dtype=np.uint32)[0])
    values: dict[str, float] = {}
    for i, name in enumerate(PARAMETERS):
        d = getattr(camp.parameters, name)
        if d is None:
            continue
        if d.grid is not None:
            values[name] = float(case[name])
        else:
            values[name] = d.draw(np.random.SeedSequence(camp.seed, spawn_key=(sample, 1 + i)))
    return turb_seed, values


def apply_parameters(base: dict[str, Any], values: dict[str, float]) -> dict[str, Any]:
    """The scenario mapping ``base`` (a validated scenario dumped) with ``values`` applied."""
    d = json.loads(json.dumps(base))
    wind = d.setdefault("wind", {})
    if "turbulence_intensity_ft_s" in values:
        wind.setdefault("turbulence", {})["intensity_ft_s"] = values["turbulence_intensity_ft_s"]
    if "wind_speed_ft_s" in values:
        s, frm = values["wind_speed_ft_s"], math.radians(values.get("wind_from_deg", 0.0))
        # The air moves *toward* the opposite of where it comes from.
        wind["steady_ned_ft_s"] = [-s * math.cos(frm), -s * math.sin(frm), 0.0]
    scales = ("inertia_scale", "lift_slope_scale", "engine_torque_scale")
    if any(k in values for k in scales):
        mm = dict(d.get("vehicle_mismatch") or {})
        mm.update({k: values[k] for k in scales if k in values})
        d["vehicle_mismatch"] = mm
    offsets = ("start_offset_north_ft", "start_offset_east_ft", "start_offset_down_ft")
    if any(k in values for k in offsets):
        pos = list(d["start"]["position_ned_ft"])
        d["start"]["position_ned_ft"] = [p + values.get(k, 0.0) for p, k in zip(pos, offsets)]
    if "payload_delta_weight_lb" in values:
        ev = {"at_s": values["payload_at_s"], "payload": {"delta_weight_lb": values["payload_delta_weight_lb"]}}
        events = list(d.get("events") or [])
        at = next((i for i, e in enumerate(events) if e["at_s"] > ev["at_s"]), len(events))
        events.insert(at, ev)
        d["events"] = events
    return d


@dataclass(frozen=True)
class RunSpec:
    """One run: what a worker needs to fly it (plain data, cheap to send)."""

    run: int
    case: int
    sample: int
    controller: str
    seed: int
    values: dict[str, float]
    scenario: dict[str, Any]
    source: str
    base_dir: str | None


def _scenario_dump(sc: Scenario) -> dict[str, Any]:
    return sc.model_dump(mode="json", exclude_none=True)


def plan_runs(loaded: LoadedCampaign) -> list[RunSpec]:
    """Every run of the campaign, in run order (case, sample, controller), each with its
    scenario already checked (a sampled value that makes the scenario invalid, e.g. a start
    offset that puts a waypoint outside the geofence, fails here naming the run)."""
    camp, sc = loaded.campaign, loaded.scenario
    base = _scenario_dump(sc)
    base_dir = str(sc.vehicle_path.parent) if sc.vehicle_path is not None else None
    specs: list[RunSpec] = []
    checked: dict[str, None] = {}
    run = 0
    for c, case in enumerate(camp.grid_cases()):
        for k in range(camp.seeds):
            turb_seed, values = sample_parameters(camp, k, case)
            scen = apply_parameters(base, values)
            key = json.dumps(scen, sort_keys=True)
            if key not in checked:
                where = f"{loaded.source}: case {c} sample {k} ({', '.join(f'{n}={v:g}' for n, v in values.items())})"
                try:
                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore")  # the base scenario's warnings were shown at its load
                        scenario_from_dict(scen, source_name=sc.source, base_dir=Path(base_dir) if base_dir else None)
                except ScenarioError as exc:
                    raise CampaignError(where, exc.key_path, exc.value, exc.reason) from None
                checked[key] = None
            for ctrl in camp.controllers:
                specs.append(RunSpec(run, c, k, ctrl, turb_seed, values, scen, sc.source, base_dir))
                run += 1
    return specs


def flatten_summary(summary: dict[str, Any]) -> dict[str, Any]:
    """The summary's figures as flat columns: ``position_error_ft.rms`` →
    ``position_error_rms_ft`` (the unit stays last), ``time_in_s.hover`` →
    ``time_in_hover_s``, ``control.max_step_change`` (5) → ``control_max_step_change_<actuator>``;
    text lists are left out, booleans and numbers kept, None stays None."""
    from amtc.schema import ACTUATOR_NAMES

    out: dict[str, Any] = {}

    def split_unit(key: str) -> tuple[str, str]:
        for u in _UNITS:
            if key.endswith(u) and len(key) > len(u):
                return key[: -len(u)], u
        return key, ""

    def put(prefix: str, unit: str, value: Any) -> None:
        if isinstance(value, dict):
            for k, v in value.items():
                stem, u = split_unit(str(k).replace("~", "_to_"))
                put(f"{prefix}_{stem}" if prefix else stem, u or unit, v)
        elif isinstance(value, (list, tuple)):
            if len(value) == len(ACTUATOR_NAMES) and all(v is None or isinstance(v, (int, float)) for v in value):
                for name, v in zip(ACTUATOR_NAMES, value):
                    out[f"{prefix}_{name}{unit}"] = v
        elif value is None or isinstance(value, (bool, int, float, str)):
            out[f"{prefix}{unit}"] = value

    for key, value in summary.items():
        if key in _NOT_IN_ROWS:
            continue
        stem, unit = split_unit(key)
        put(stem, unit, value)
    return out


def _row(spec: RunSpec, summary: dict[str, Any] | None, error: str | None) -> dict[str, Any]:
    row: dict[str, Any] = {"run": spec.run, "case": spec.case, "sample": spec.sample, "controller": spec.controller,
                           "seed": spec.seed}
    row.update(spec.values)
    row["error"] = error
    if summary is not None:
        row.update(flatten_summary(summary))
    else:
        row["completed"] = False
    return row


def fly_run(spec: RunSpec, dsg: Any, *, keep_log: bool = False) -> dict[str, Any] | tuple[dict[str, Any], Any]:
    """Fly one run (on a worker): its row; with ``keep_log`` also the FlightResult.

    A run that fails with an error gives a row with ``error`` set and no figures, so one bad
    run does not stop the campaign.
    """
    from amtc.errors import AmtcError
    from amtc.flight import fly

    try:
        sc = scenario_from_dict(spec.scenario, source_name=spec.source,
                                base_dir=Path(spec.base_dir) if spec.base_dir else None)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # a scenario warning was shown once on the client
            res = fly(sc, controller=spec.controller, seed=spec.seed, design_result=dsg, report=False)
    except AmtcError as exc:
        row = _row(spec, None, f"{type(exc).__name__}: {exc}")
        return (row, None) if keep_log else row
    row = _row(spec, res.summary, None)
    return (row, res) if keep_log else row


# ---------------------------------------------------------------- the cluster


class _Cluster:
    """A Dask client on a local cluster (``workers`` processes, one thread each) or on an
    existing scheduler (``address``); closed on exit."""

    def __init__(self, *, workers: int | None, address: str | None) -> None:
        self.workers = workers
        self.address = address
        self.client: Any = None
        self.cluster: Any = None

    def __enter__(self) -> _Cluster:
        import logging
        import os

        from dask.distributed import Client, LocalCluster

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            if self.address is not None:
                try:
                    self.client = Client(self.address, timeout="10s")
                except (OSError, TimeoutError, ValueError) as exc:
                    raise ConfigError(f"--address = {self.address}: cannot join a Dask scheduler there ({exc})") from None
                try:
                    self.client.wait_for_workers(1, timeout=30)
                except (OSError, TimeoutError) as exc:
                    self.client.close()
                    raise ConfigError(f"--address = {self.address}: the scheduler has no worker after 30 s ({exc})") from None
            else:
                import dask

                n = self.workers or len(os.sched_getaffinity(0)) or 1
                # No statistical profiler on the workers: it costs CPU on a small machine and
                # holds frames past their return.
                dask.config.set({"distributed.worker.profile.enabled": False})
                self.cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                            dashboard_address=None, silence_logs=logging.ERROR)
                self.client = Client(self.cluster)
        return self

    @property
    def n_workers(self) -> int:
        return len(self.client.scheduler_info().get("workers", {}))

    def __exit__(self, *exc: object) -> None:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            if self.client is not None:
                self.client.close()
            if self.cluster is not None:
                self.cluster.close()


def _warm_up() -> str:
    """Import what a run needs (on a worker), so the first run is not also the import."""
    import amtc._core  # noqa: F401
    from amtc import flight  # noqa: F401

    return "ok"


def _map(cluster: _Cluster, fn: Callable[..., Any], specs: list[RunSpec], dsg_future: Any,
         on_done: Callable[[], None] | None, *, tag: str, **kw: Any) -> list[Any]:
    """Run ``fn(spec, dsg, **kw)`` for every spec on the cluster (``dsg_future``: the design,
    scattered once); results in spec order."""
    from dask.distributed import as_completed

    client = cluster.client
    futures = [client.submit(fn, s, dsg_future, key=f"amtc-{tag}-{s.run}", pure=False, **kw) for s in specs]
    index = {f.key: i for i, f in enumerate(futures)}
    out: list[Any] = [None] * len(futures)
    for fut in as_completed(futures):
        out[index[fut.key]] = fut.result()
        fut.release()
        if on_done is not None:
            on_done()
    return out


# ---------------------------------------------------------------- statistics


def _column(rows: list[dict[str, Any]], name: str) -> np.ndarray:
    return np.array([np.nan if r.get(name) is None else float(r[name]) for r in rows], dtype=float)


def figure_statistics(rows: list[dict[str, Any]], name: str) -> dict[str, Any]:
    """n (finite values), mean, std (sample, ddof = 1), p95, min, max, worst and its run."""
    v = _column(rows, name)
    ok = np.isfinite(v)
    if not ok.any():
        return {"n": 0, "mean": None, "std": None, "p95": None, "min": None, "max": None, "worst": None, "worst_run": None}
    f = v[ok]
    runs = np.array([r["run"] for r in rows])[ok]
    worst_i = int(np.argmin(f)) if name in HIGHER_IS_BETTER else int(np.argmax(f))
    return {
        "n": int(f.size),
        "mean": float(np.mean(f)),
        "std": float(np.std(f, ddof=1)) if f.size > 1 else 0.0,
        "p95": float(np.percentile(f, 95)),
        "min": float(np.min(f)),
        "max": float(np.max(f)),
        "worst": float(f[worst_i]),
        "worst_run": int(runs[worst_i]),
    }


def _numeric_columns(rows: list[dict[str, Any]]) -> list[str]:
    skip = set(KEY_COLUMNS) | set(PARAMETERS) | {"error"}
    cols: dict[str, None] = {}
    for r in rows:
        for k, v in r.items():
            if k not in skip and (v is None or isinstance(v, (bool, int, float))):
                cols[k] = None
    return [c for c in cols if any(isinstance(r.get(c), (bool, int, float)) for r in rows)]


def controller_statistics(rows: list[dict[str, Any]], controllers: Sequence[str]) -> dict[str, Any]:
    """``stats.json``: per controller and figure (every numeric column) the statistics of
    :func:`figure_statistics`."""
    cols = _numeric_columns(rows)
    return {c: {name: figure_statistics([r for r in rows if r["controller"] == c], name) for name in cols}
            for c in controllers}


def paired_statistics(rows: list[dict[str, Any]], a: str, b: str, figures: Sequence[str] = PAIRED_FIGURES) -> dict[str, Any]:
    """Controller ``b`` against ``a`` on the same (case, sample): per figure the ratio
    ``b / a`` (n, mean, median, p5, p95, min, max), the fraction of runs where ``b`` is
    lower (better), and Wilcoxon signed-rank tests of the differences (scipy.stats.wilcoxon):
    ``p_b_better`` one-sided (b < a), ``p_two_sided``. Runs where either is non-finite are
    left out; ties (zero differences) are dropped by the test (``zero_method="wilcox"``)."""
    from scipy.stats import wilcoxon

    by = {c: {(r["case"], r["sample"]): r for r in rows if r["controller"] == c} for c in (a, b)}
    keys = sorted(set(by[a]) & set(by[b]))
    out: dict[str, Any] = {"a": a, "b": b, "pairs": len(keys), "figures": {}}
    for name in figures:
        xa = np.array([np.nan if by[a][k].get(name) is None else float(by[a][k][name]) for k in keys])
        xb = np.array([np.nan if by[b][k].get(name) is None else float(by[b][k][name]) for k in keys])
        ok = np.isfinite(xa) & np.isfinite(xb)
        xa, xb = xa[ok], xb[ok]
        entry: dict[str, Any] = {"n": int(xa.size)}
        pos = xa > 0
        ratio = xb[pos] / xa[pos]
        entry["ratio_b_over_a"] = None if ratio.size == 0 else {
            "n": int(ratio.size), "mean": float(np.mean(ratio)), "median": float(np.median(ratio)),
            "p5": float(np.percentile(ratio, 5)), "p95": float(np.percentile(ratio, 95)),
            "min": float(np.min(ratio)), "max": float(np.max(ratio)),
        }
        entry["fraction_b_better"] = float(np.mean(xb < xa)) if xa.size else None
        diff = xb - xa
        if np.count_nonzero(diff) < 1:
            entry["wilcoxon"] = None  # no non-zero difference: nothing to test
        else:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # scipy's notes on ties and small samples
                less = wilcoxon(xb, xa, zero_method="wilcox", alternative="less")
                two = wilcoxon(xb, xa, zero_method="wilcox", alternative="two-sided")
            entry["wilcoxon"] = {"statistic": float(two.statistic), "p_b_better": float(less.pvalue),
                                 "p_two_sided": float(two.pvalue), "nonzero_pairs": int(np.count_nonzero(diff))}
        out["figures"][name] = entry
    return out


# ---------------------------------------------------------------- outputs


def _columns(rows: list[dict[str, Any]]) -> list[str]:
    cols: dict[str, None] = {c: None for c in KEY_COLUMNS}
    for name in PARAMETERS:
        if any(name in r for r in rows):
            cols[name] = None
    for c in ("completed", "position_error_rms_ft", "position_error_max_ft", "transition_position_error_rms_ft"):
        cols[c] = None
    for r in rows:
        for k in r:
            cols.setdefault(k, None)
    return list(cols)


def rows_table(rows: list[dict[str, Any]]) -> Any:
    """The rows as a pyarrow Table with a fixed column order and types (ints, floats,
    booleans, strings; a missing value is null)."""
    import pyarrow as pa

    cols = _columns(rows)
    arrays = {}
    for c in cols:
        vals = [r.get(c) for r in rows]
        present = [v for v in vals if v is not None]
        if present and all(isinstance(v, bool) for v in present):
            typ = pa.bool_()
        elif present and all(isinstance(v, int) and not isinstance(v, bool) for v in present) and c not in PARAMETERS:
            typ = pa.int64()
        elif present and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in present):
            typ = pa.float64()
            vals = [None if v is None else float(v) for v in vals]
        else:
            typ = pa.string()
            vals = [None if v is None else str(v) for v in vals]
        arrays[c] = pa.array(vals, type=typ)
    return pa.table(arrays)


def write_rows(rows: list[dict[str, Any]], out: Path) -> None:
    """``runs.parquet`` and ``runs.csv``."""
    import pyarrow.csv as pacsv
    import pyarrow.parquet as pq

    table = rows_table(rows)
    pq.write_table(table, out / "runs.parquet")
    pacsv.write_csv(table, out / "runs.csv")


def write_plots(rows: list[dict[str, Any]], controllers: Sequence[str], out: Path, title: str) -> list[Path]:
    """``plots/campaign.png``: one panel per figure of :data:`FIGURES` (those with a finite
    value), in each a violin (the distribution) and a box (quartiles, whiskers at 1.5 IQR,
    outliers as points) per controller. One figure, one file: a PNG per figure would cost
    a second each on a small machine."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = []
    for name in FIGURES:
        data = []
        for c in controllers:
            v = _column([r for r in rows if r["controller"] == c], name)
            data.append(v[np.isfinite(v)])
        if any(d.size for d in data):
            panels.append((name, data))
    if not panels:
        return []
    out.mkdir(parents=True, exist_ok=True)
    ncol = 3 if len(panels) > 4 else len(panels)
    nrow = -(-len(panels) // ncol)
    width = max(3.2, 1.1 * len(controllers) + 1.5)
    fig, axes = plt.subplots(nrow, ncol, figsize=(width * ncol, 3.0 * nrow), squeeze=False)
    pos = np.arange(1, len(controllers) + 1)
    for ax, (name, data) in zip(axes.flat, panels):
        for i, (p, d) in enumerate(zip(pos, data)):
            if d.size > 1 and np.ptp(d) > 0:
                parts = ax.violinplot([d], positions=[p], showextrema=False, widths=0.8)
                for body in parts["bodies"]:
                    body.set_facecolor(f"C{i}")  # one colour per controller in every panel
                    body.set_alpha(0.3)
        ax.boxplot([d if d.size else np.array([np.nan]) for d in data], positions=pos, widths=0.25)
        ax.set_xticks(pos, controllers, fontsize=8, rotation=15 if len(controllers) > 2 else 0)
        ax.set_title(f"{name} (n = {', '.join(str(d.size) for d in data)})", fontsize=8)
        ax.tick_params(axis="y", labelsize=8)
        ax.grid(alpha=0.3, axis="y")
    for ax in list(axes.flat)[len(panels):]:
        ax.set_visible(False)
    fig.suptitle(f"{title}: {len(rows)} runs", fontsize=10)
    fig.tight_layout()
    path = out / "campaign.png"
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return [path]


def _worst_runs(rows: list[dict[str, Any]], controllers: Sequence[str], k: int) -> list[int]:
    """Each controller's ``k`` worst runs: errors first, then not completed, then by
    position error RMS (largest first)."""
    picked: list[int] = []
    for c in controllers:
        mine = [r for r in rows if r["controller"] == c]

        def badness(r: dict[str, Any]) -> tuple[int, int, float]:
            rms = r.get("position_error_rms_ft")
            return (r.get("error") is not None, not r.get("completed"), -math.inf if rms is None else float(rms))

        picked += [r["run"] for r in sorted(mine, key=badness, reverse=True)[:k]]
    return picked


# ---------------------------------------------------------------- the campaign


def run_campaign(
    loaded: LoadedCampaign,
    *,
    out_dir: str | Path,
    workers: int | None = None,
    address: str | None = None,
    design_path: str | Path | None = None,
    progress: Callable[[int, int], None] | None = None,
    report: bool = False,
) -> dict[str, Any]:
    """Fly every run of a campaign on a Dask cluster and write the results to ``out_dir``.

    Parameters
    ----------
    loaded
        From :func:`load_campaign` or :func:`campaign_from_options`.
    out_dir
        Gets ``runs.parquet``, ``runs.csv``, ``stats.json``, ``paired.json``, ``plots/``,
        ``worst/`` and ``campaign.json``.
    workers
        Worker processes of the local cluster (default: all cores).
    address
        Join the Dask scheduler at this address (``tcp://host:8786``) instead; its workers
        must have the same amtc installed.
    design_path
        Design file to fly (default: designed once, or the cache).
    progress
        Called as ``progress(done, total)`` after every finished run (and re-flown worst run).
    report
        Also write the HTML report (and its PNGs) of each kept worst run (a few seconds each).

    Returns
    -------
    dict
        ``campaign.json``'s content, with ``rows`` (the per-run rows) added.
    """
    from amtc import __version__
    from amtc.flight import get_design, write_outputs
    from amtc.flight.provenance import scenario_hash

    t0 = time.perf_counter()
    camp, sc = loaded.campaign, loaded.scenario
    specs = plan_runs(loaded)
    dsg = get_design(sc, design_path=design_path)
    out = Path(out_dir)
    worst_n = camp.keep_worst * len(camp.controllers)
    total = len(specs) + min(worst_n, len(specs))
    done = 0

    def tick() -> None:
        nonlocal done
        done += 1
        if progress is not None:
            progress(done, total)

    with _Cluster(workers=workers, address=address) as cluster:
        try:
            cluster.client.run(_warm_up)  # imports on every worker count as start-up, not as runs
        except Exception as exc:  # noqa: BLE001 - a worker that cannot import amtc
            raise CampaignRunError(f"campaign: a Dask worker cannot load amtc ({type(exc).__name__}: {exc})") from None
        t_start = time.perf_counter()
        n_workers = cluster.n_workers
        try:
            [dsg_future] = cluster.client.scatter([dsg], broadcast=True)
            rows = _map(cluster, fly_run, specs, dsg_future, tick, tag=f"run-{uuid.uuid4().hex[:8]}")
            t_runs = time.perf_counter() - t_start
            worst = _worst_runs(rows, camp.controllers, camp.keep_worst)
            kept = (_map(cluster, fly_run, [specs[i] for i in worst], dsg_future, tick,
                         tag=f"worst-{uuid.uuid4().hex[:8]}", keep_log=True) if worst else [])
        except (AmtcError, KeyboardInterrupt):
            raise
        except Exception as exc:  # the cluster, not a flight: a lost worker, a cancelled task
            raise CampaignRunError(f"campaign: the Dask cluster failed ({type(exc).__name__}: {exc}); nothing written") from None

    out.mkdir(parents=True, exist_ok=True)  # only now: a campaign that failed leaves nothing
    write_rows(rows, out)
    stats = controller_statistics(rows, camp.controllers)
    (out / "stats.json").write_text(json.dumps(stats, indent=1, allow_nan=False))
    pairs = [paired_statistics(rows, a, b) for a, b in itertools.combinations(camp.controllers, 2)]
    (out / "paired.json").write_text(json.dumps(pairs, indent=1, allow_nan=False))
    plots = write_plots(rows, camp.controllers, out / "plots", sc.name)
    worst_dirs = []
    for i, (row, res) in zip(worst, kept):
        d = out / "worst" / f"run-{i:05d}-{rows[i]['controller'].replace(':', '-')}"
        if res is not None:
            spec = specs[i]
            wsc = scenario_from_dict(spec.scenario, source_name=spec.source,
                                     base_dir=Path(spec.base_dir) if spec.base_dir else None)
            write_outputs(d, wsc, dsg, res.log, res.summary, res.events, report=report)
        else:
            d.mkdir(parents=True, exist_ok=True)
            (d / "error.txt").write_text(str(row.get("error")) + "\n")
        worst_dirs.append(str(d))
    wall = time.perf_counter() - t0
    import dask

    meta = {
        "amtc_version": __version__,
        "dask_version": dask.__version__,
        "scenario": sc.name,
        "scenario_hash": scenario_hash(sc),
        "source": loaded.source,
        "campaign": camp.model_dump(mode="json", exclude_none=True),
        "grid_cases": camp.grid_cases(),
        "runs": len(rows),
        "errors": sum(r.get("error") is not None for r in rows),
        "workers": n_workers,
        "address": address,
        "wall_time_s": wall,
        "runs_wall_time_s": t_runs,
        "runs_per_s": len(rows) / t_runs if t_runs > 0 else None,
        "worst_runs": worst_dirs,
        "plots": [str(p) for p in plots],
        "outputs": {k: str(out / k) for k in ("runs.parquet", "runs.csv", "stats.json", "paired.json")},
    }
    (out / "campaign.json").write_text(json.dumps(meta, indent=1, allow_nan=False))
    return {**meta, "rows": rows, "stats": stats, "paired": pairs}
