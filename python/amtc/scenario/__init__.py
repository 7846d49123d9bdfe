"""Typed scenario files: vehicle, controller, start, geofence, wind, modes and the mission.

A scenario is a YAML file (SPEC §4 mission commands in sections, §6 modes, §8 run-time
re-planning, §10 the paper's reference mission). This module parses and checks it with
pydantic v2: unknown keys are rejected, every float must be finite, every number is range
checked, and the cross-field rules of SPEC §4 (a command's speed within its section's
limit, waypoints inside the geofence) are checked here as well as in the Rust planner, so
that a bad file fails at load with a message naming the file, the key path and the value::

    scenarios/bad.yaml: sections[0].commands[1].goto.speed_ft_s = 60: exceeds the section's max_speed_ft_s 55

:meth:`Scenario.mission_json` gives the mission in the form the core's planner reads.
Angles in the file are in degrees (``heading_deg``); the planner converts them to rad.
"""

from __future__ import annotations

import importlib.resources
import json
import math
from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    PrivateAttr,
    Strict,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_validator,
)

from amtc import inputs
from amtc.errors import ConfigError
from amtc.schema import STATE_NAMES

__all__ = [
    "BUILTIN_VEHICLES",
    "CONTROLLERS",
    "DEFAULT_MODES",
    "PLANT_STEP_S",
    "STATE_NAMES",
    "Command",
    "Event",
    "FailurePolicy",
    "Geofence",
    "Home",
    "GotoCommand",
    "GotoHoverCommand",
    "HoldCommand",
    "HoverCommand",
    "Limits",
    "ModeSpec",
    "Replan",
    "Scenario",
    "ScenarioError",
    "Section",
    "Start",
    "Turbulence",
    "Wind",
    "builtin_scenarios",
    "load_replan",
    "load_scenario",
    "parse_scenario",
    "scenario_from_dict",
]

#: Controller implementations a scenario may name (the plug-and-play box of SPEC §1).
CONTROLLERS: tuple[str, ...] = ("amtc", "switched", "gain-scheduled", "hover-lqr")

#: Vehicles known by name; anything else is a path to a vehicle TOML file.
BUILTIN_VEHICLES: tuple[str, ...] = ("rmax",)

#: Plant integration step, s, fixed in the core; the control period must be a multiple.
PLANT_STEP_S: float = 0.002

#: The paper's three modes (SPEC §10): name and trim forward speed, ft/s.
DEFAULT_MODES: tuple[tuple[str, float], ...] = (("hover", 0.0), ("fwd20", 20.0), ("fwd50", 50.0))

_MAX_SPEED_FT_S = 150.0
_MAX_ACCEL_FT_S2 = 32.0
_MAX_CLIMB_FT_S = 50.0
_MAX_DURATION_S = 100_000.0
_MAX_RETRIES = 10

# Floats: strict (a YAML string "5" is not a number), finite (allow_inf_nan=False in every
# model's config), and range checked with Field bounds, which NaN can never satisfy.
Float = Annotated[float, Strict()]
Int = Annotated[int, Strict()]
Vec3Ft = tuple[Float, Float, Float]
SpeedFtS = Annotated[float, Strict(), Field(gt=0.0, le=_MAX_SPEED_FT_S)]
DurationS = Annotated[float, Strict(), Field(gt=0.0, le=_MAX_DURATION_S)]
HeadingDeg = Annotated[float, Strict(), Field(ge=-360.0, le=360.0)]
Seed = Annotated[int, Strict(), Field(ge=0, lt=2**64)]
HeadingMode = Literal["absolute", "coordinated"]


class ScenarioError(ConfigError):
    """A scenario file is invalid.

    Parameters
    ----------
    file : str
        The file (or source name) the scenario came from.
    key_path : str
        Key path of the offending value, list indices in brackets
        (``sections[0].commands[1].goto.speed_ft_s``); empty for file-level errors.
    value : str
        The offending value as text; empty when there is none (missing key, YAML syntax).
    reason : str
        Why it is rejected.
    line : int or None
        1-based line of a YAML syntax error.
    """

    def __init__(
        self, file: str, key_path: str, value: str, reason: str, *, line: int | None = None
    ) -> None:
        self.file = file
        self.key_path = key_path
        self.value = value
        self.reason = reason
        self.line = line
        if line is not None:
            msg = f"{file}:{line}: {reason}"
        elif key_path and value:
            msg = f"{file}: {key_path} = {value}: {reason}"
        elif key_path:
            msg = f"{file}: {key_path}: {reason}"
        else:
            msg = f"{file}: {reason}"
        super().__init__(msg)


class _FieldError(ValueError):
    """Raised inside a validator to report a value below the validated object.

    ``rel_path`` is relative to the object whose validator raises it; the loader joins it
    to pydantic's location of that object.
    """

    def __init__(self, rel_path: str, value: Any, reason: str) -> None:
        super().__init__(reason)
        self.rel_path = rel_path
        self.value = value
        self.reason = reason


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)


# ---------------------------------------------------------------- vehicle set-up


class Start(_Model):
    """Initial state: position, heading, and speed along the heading (level flight)."""

    position_ned_ft: Vec3Ft
    heading_deg: HeadingDeg = 0.0
    speed_ft_s: Annotated[float, Strict(), Field(ge=0.0, le=_MAX_SPEED_FT_S)] = 0.0


class Home(_Model):
    """The geodetic origin of the NED frame (WGS-84; altitude above sea level, ft): what
    MAVLink positions and geodetic waypoints (``lat_deg, lon_deg, alt_ft``) refer to."""

    lat_deg: Annotated[float, Strict(), Field(ge=-90.0, le=90.0)]
    lon_deg: Annotated[float, Strict(), Field(ge=-180.0, le=180.0)]
    alt_ft: Annotated[float, Strict(), Field(ge=-1500.0, le=60000.0)]


class Geofence(_Model):
    """Horizontal circle about the start position and an altitude band (altitude = −z)."""

    radius_ft: Annotated[float, Strict(), Field(gt=0.0, le=1.0e6)]
    min_altitude_ft: Annotated[float, Strict(), Field(ge=0.0, le=1.0e5)]
    max_altitude_ft: Annotated[float, Strict(), Field(gt=0.0, le=1.0e5)]

    @model_validator(mode="after")
    def _band(self) -> Geofence:
        if not self.max_altitude_ft > self.min_altitude_ft:
            raise _FieldError(
                "max_altitude_ft",
                self.max_altitude_ft,
                f"must exceed min_altitude_ft {_fmt(self.min_altitude_ft)}",
            )
        return self


class Turbulence(_Model):
    """Dryden turbulence (MIL-F-8785C): RMS intensity and the generator's seed."""

    intensity_ft_s: Annotated[float, Strict(), Field(ge=0.0, le=50.0)] = 0.0
    seed: Seed = 1


class Wind(_Model):
    """Steady wind (NED, ft/s, the air's velocity) plus turbulence."""

    steady_ned_ft_s: Vec3Ft = (0.0, 0.0, 0.0)
    turbulence: Turbulence = Turbulence()

    @field_validator("steady_ned_ft_s")
    @classmethod
    def _bounded(cls, v: tuple[float, float, float]) -> tuple[float, float, float]:
        if not math.hypot(*v) <= 100.0:
            raise ValueError("steady wind faster than 100 ft/s")
        return v


class ModeSpec(_Model):
    """One operating mode (SPEC §6): trim forward speed, membership widths, LQR weights.

    ``sigma`` maps state names (:data:`STATE_NAMES`) to the diagonal of Σ (inverse
    deviations, 1/unit); missing components take the core's defaults. ``q`` (13) and
    ``r`` (5) are the LQR weight diagonals; omitted, the core's defaults apply.
    """

    name: Annotated[str, Strict(), Field(pattern=r"^[a-z][a-z0-9_]*$", max_length=32)]
    speed_ft_s: Annotated[float, Strict(), Field(ge=0.0, le=_MAX_SPEED_FT_S)]
    sigma: dict[Literal[STATE_NAMES], Annotated[float, Strict(), Field(ge=0.0)]] | None = None  # type: ignore[valid-type]
    q: Annotated[list[Annotated[float, Strict(), Field(ge=0.0)]], Field(min_length=13, max_length=13)] | None = None
    r: Annotated[list[Annotated[float, Strict(), Field(gt=0.0)]], Field(min_length=5, max_length=5)] | None = None


class FailurePolicy(_Model):
    """What the planner does when a task fails (SPEC §4).

    In the file: ``continue`` | ``hover`` | ``retry`` (one retry) |
    ``{retry: {max_retries: N}}``. ``max_retries`` is 0 unless the kind is ``retry``.
    """

    kind: Literal["continue", "retry", "hover"]
    max_retries: Annotated[int, Strict(), Field(ge=0, le=_MAX_RETRIES)] = 0

    @model_validator(mode="before")
    @classmethod
    def _from_file(cls, data: Any) -> Any:
        if isinstance(data, str):
            if data not in ("continue", "retry", "hover"):
                raise ValueError("must be continue, hover, retry or {retry: {max_retries: N}}")
            return {"kind": data, "max_retries": 1 if data == "retry" else 0}
        if isinstance(data, dict) and set(data) == {"retry"}:
            inner = data["retry"]
            if not isinstance(inner, dict):
                raise ValueError("retry takes a mapping {max_retries: N}")
            return {"kind": "retry", **inner}
        if isinstance(data, dict) and "kind" in data:
            return data
        raise ValueError("must be continue, hover, retry or {retry: {max_retries: N}}")

    @model_validator(mode="after")
    def _retries(self) -> FailurePolicy:
        if self.kind == "retry" and self.max_retries < 1:
            raise _FieldError("retry.max_retries", self.max_retries, "must be at least 1")
        if self.kind != "retry" and self.max_retries != 0:
            raise _FieldError("max_retries", self.max_retries, "only a retry policy retries")
        return self


# ---------------------------------------------------------------- mission


class Limits(_Model):
    """A section's kinematic constraints."""

    max_speed_ft_s: SpeedFtS
    max_accel_ft_s2: Annotated[float, Strict(), Field(gt=0.0, le=_MAX_ACCEL_FT_S2)]
    max_climb_ft_s: Annotated[float, Strict(), Field(gt=0.0, le=_MAX_CLIMB_FT_S)] | None = None


class HoverCommand(_Model):
    """Hover where the vehicle is for ``duration_s``, optionally turning to a heading."""

    duration_s: DurationS
    heading_deg: HeadingDeg | None = None


class GotoCommand(_Model):
    """Fly to a waypoint, arriving at ``speed_ft_s`` (and cruising at it)."""

    position_ned_ft: Vec3Ft
    speed_ft_s: SpeedFtS
    heading_deg: HeadingDeg | None = None
    heading_mode: HeadingMode | None = None


class HoldCommand(_Model):
    """Keep the current velocity and heading for ``duration_s``."""

    duration_s: DurationS


class GotoHoverCommand(_Model):
    """Fly to a waypoint (cruising at ``speed_ft_s``), stop, and hover there ``hover_s``."""

    position_ned_ft: Vec3Ft
    speed_ft_s: SpeedFtS | None = None
    heading_deg: HeadingDeg | None = None
    heading_mode: HeadingMode | None = None
    hover_s: Annotated[float, Strict(), Field(ge=0.0, le=_MAX_DURATION_S)] | None = None


_COMMAND_KINDS = ("hover", "goto", "hold", "goto_hover")


class Command(_Model):
    """A one-key mapping naming the command: ``{goto: {...}}``."""

    hover: HoverCommand | None = None
    goto: GotoCommand | None = None
    hold: HoldCommand | None = None
    goto_hover: GotoHoverCommand | None = None

    @model_validator(mode="before")
    @classmethod
    def _one_key(cls, data: Any) -> Any:
        if not isinstance(data, dict) or len(data) != 1:
            raise ValueError(
                "a command is a one-key mapping: one of " + ", ".join(_COMMAND_KINDS)
            )
        return data

    @model_validator(mode="after")
    def _has_body(self) -> Command:
        if all(getattr(self, k) is None for k in _COMMAND_KINDS):
            raise ValueError("the command's parameters are missing (null)")
        return self

    @property
    def kind(self) -> str:
        """The command's name (``hover``, ``goto``, ``hold`` or ``goto_hover``)."""
        return next(k for k in _COMMAND_KINDS if getattr(self, k) is not None)

    @property
    def body(self) -> HoverCommand | GotoCommand | HoldCommand | GotoHoverCommand:
        """The command's parameters."""
        return getattr(self, self.kind)  # type: ignore[no-any-return]


class Section(_Model):
    """Commands sharing one set of kinematic limits."""

    limits: Limits
    commands: Annotated[list[Command], Field(min_length=1)]


class Replan(_Model):
    """A run-time change of the task queue (SPEC §4).

    ``append``: add sections at the tail; ``replace_after_current``: drop the queue after
    the running task and add these; ``replace_now``: also abort the running task and start
    from the vehicle's actual state; ``clear``: drop the queue (takes no sections).
    """

    how: Literal["append", "replace_after_current", "replace_now", "clear"]
    sections: list[Section] | None = None

    @model_validator(mode="after")
    def _sections_match_how(self) -> Replan:
        if self.how == "clear" and self.sections is not None:
            raise _FieldError("sections", "[...]", "clear takes no sections")
        if self.how != "clear" and not self.sections:
            raise _FieldError("sections", "[]" if self.sections is not None else "",
                              f"{self.how} needs at least one section")
        return self


class AdaptationSwitch(_Model):
    """Switch control and/or plant adaptation on or off at run time (SPEC §8)."""

    control: Annotated[bool, Strict()] | None = None
    plant: Annotated[bool, Strict()] | None = None

    @model_validator(mode="after")
    def _something(self) -> AdaptationSwitch:
        if self.control is None and self.plant is None:
            raise ValueError("give control and/or plant")
        return self


class Adaptation(_Model):
    """The adaptation mechanism's options (SPEC §7; used by the ``amtc`` controller):
    control adaptation (ACM updates) and plant adaptation (APM updates) on at the start,
    the LQ horizon N (also the mid level's preview), and optionally the freeze bound on
    the APM's running relative prediction error (default 1.1)."""

    control: Annotated[bool, Strict()] = True
    plant: Annotated[bool, Strict()] = True
    #: N = 30 (0.6 s) with the terminal cost, from measurement (docs/tracking.md; the native
    #: configuration's default stays 20).
    horizon: Annotated[int, Strict(), Field(ge=1, le=200)] = 30
    #: Freeze bound on the APM's running relative one-step prediction error, from data
    #: (docs/tracking.md): turbulence alone (paper mission, design vehicle, σ = 3 and 4 ft/s,
    #: 5 seeds each) drives it to at most 0.89, so 1.1 freezes on a model error, not on gusts.
    max_prediction_error: Annotated[float, Strict(), Field(gt=0.0, le=1e6)] | None = 1.1
    #: Terminal cost of the LQ problem from the local designs' Riccati matrices (SPEC §7).
    terminal_cost: Annotated[bool, Strict()] = True
    #: Bound ρ of the residual added to the blend, fraction of each actuator's range (0: the
    #: paper's pure blend), and the per-step weight of its low-pass.
    residual_rho: Annotated[float, Strict(), Field(ge=0.0, le=1.0)] = 0.03
    residual_beta: Annotated[float, Strict(), Field(gt=0.0, le=1.0)] = 0.1
    #: Per-step weight of the low-pass of the disturbance estimate (the APM's a-priori
    #: one-step prediction error) added to Δf* in the LQ model (0: none, the paper's model);
    #: 0.2 (a 0.09 s time constant at 50 Hz) from measurement (docs/tracking.md).
    disturbance_beta: Annotated[float, Strict(), Field(ge=0.0, le=1.0)] = 0.2


class Tracking(_Model):
    """Feed-forward from the trajectory (SPEC §5; see docs/tracking.md): the half-width
    of the jerk-limiting average of the speed profile (0: off), whether the attitude
    set points carry the tilt the set point's acceleration needs, and the blend shaping at
    the transition edges."""

    jerk_window_s: Annotated[float, Strict(), Field(ge=0.0, le=10.0)] = 0.6
    attitude_feedforward: Annotated[bool, Strict()] = True
    #: Band, in membership, next to each transition edge where α is shaped to exactly 0 / 1
    #: (SPEC §6 blend continuity; 0: the paper's unshaped blend).
    blend_edge_band: Annotated[float, Strict(), Field(ge=0.0, lt=0.5)] = 0.15
    #: Integral action (LQI) in every local controller, SPEC §6 (false: ``u = K e + u_trim``).
    integral_action: Annotated[bool, Strict()] = True
    #: Input feed-forward (SPEC §5): the actuator offsets that make the design model follow
    #: the set point's attitude rates and heave (docs/tracking.md), added to every
    #: controller's command (false: off, the flights before it).
    input_feedforward: Annotated[bool, Strict()] = True
    #: How far ahead the input feed-forward extrapolates the set point, s: the truth
    #: model's command-to-rotor lag (delay, servos, flapping) the design model lacks.
    feedforward_lead_s: Annotated[float, Strict(), Field(ge=0.0, le=0.5)] = 0.0


class Safety(_Model):
    """The flight's safety functions (docs/safety.md): what a breach of the geofence or a
    predicted ground contact does (``warn``, ``hold``, ``return_to_start``, ``land``), the
    attitude beyond which the flight ends as a crash, how early a ground contact counts
    as predicted, the margin inside the fence that plans keep and holds aim for, how long
    ``hold`` and ``return_to_start`` hover before the flight ends, and the speed of the
    safety paths and of ``land``'s touchdown."""

    breach_action: Literal["warn", "hold", "return_to_start", "land"] = "hold"
    max_tilt_deg: Annotated[float, Strict(), Field(ge=10.0, le=180.0)] = 60.0
    ground_warning_s: Annotated[float, Strict(), Field(ge=0.0, le=60.0)] = 2.0
    fence_margin_ft: Annotated[float, Strict(), Field(ge=0.0, le=1000.0)] = 5.0
    hold_s: Annotated[float, Strict(), Field(ge=0.0, le=1e5)] = 10.0
    touchdown_speed_ft_s: Annotated[float, Strict(), Field(ge=0.5, le=20.0)] = 3.0


class Payload(_Model):
    """A weight change during the flight (a disturbance, SPEC §3): positive is heavier."""

    delta_weight_lb: Annotated[float, Strict(), Field(ge=-100.0, le=100.0)]


class VehicleMismatch(_Model):
    """How the flown vehicle differs from the one the controllers were designed for
    (a disturbance the adaptation is for): each a factor on the designed value."""

    inertia_scale: Annotated[float, Strict(), Field(gt=0.2, le=5.0)] = 1.0
    lift_slope_scale: Annotated[float, Strict(), Field(gt=0.5, le=2.0)] = 1.0
    engine_torque_scale: Annotated[float, Strict(), Field(gt=0.5, le=2.0)] = 1.0


EVENT_ACTIONS = ("replan", "adaptation", "controller", "payload")


class Event(_Model):
    """A run-time change at simulated time ``at_s``: exactly one of the actions.

    ``replan`` changes the mission; ``adaptation`` switches adaptation; ``controller``
    swaps the controller implementation at the next task boundary (SPEC §8); ``payload``
    changes the vehicle's weight.
    """

    at_s: Annotated[float, Strict(), Field(ge=0.0, le=_MAX_DURATION_S)]
    replan: Replan | None = None
    adaptation: AdaptationSwitch | None = None
    controller: Annotated[str, Strict()] | None = None
    payload: Payload | None = None

    @model_validator(mode="after")
    def _one_action(self) -> Event:
        given = [k for k in EVENT_ACTIONS if getattr(self, k) is not None]
        if len(given) != 1:
            raise ValueError(f"an event has at_s and exactly one of {', '.join(EVENT_ACTIONS)}")
        return self

    @field_validator("controller")
    @classmethod
    def _known_controller(cls, v: str | None) -> str | None:
        if v is not None:
            _check_controller(v)
        return v


def _check_controller(name: str) -> None:
    if name not in CONTROLLERS:
        raise ValueError(f"unknown controller; known: {', '.join(CONTROLLERS)}")


# ---------------------------------------------------------------- the scenario


class Scenario(_Model):
    """A whole scenario file. Build it with :func:`load_scenario` or :func:`parse_scenario`."""

    name: Annotated[str, Strict(), Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]*$", max_length=64)]
    description: Annotated[str, Strict()] | None = None
    vehicle: Annotated[str, Strict(), Field(min_length=1)]
    dt_s: Annotated[float, Strict(), Field(gt=0.0, le=0.1)] = 0.02
    duration_limit_s: DurationS | None = None
    controller: Annotated[str, Strict()]
    seed: Seed | None = None
    start: Start
    home: Home | None = None
    geofence: Geofence
    wind: Wind = Wind()
    vehicle_mismatch: VehicleMismatch | None = None
    adaptation: Adaptation = Adaptation()
    tracking: Tracking = Tracking()
    modes: list[ModeSpec] = Field(default_factory=lambda: _default_modes())
    failure_policy: FailurePolicy = FailurePolicy(kind="continue")
    safety: Safety = Safety()
    sections: Annotated[list[Section], Field(min_length=1)]
    events: list[Event] = Field(default_factory=list)

    _source: str = PrivateAttr(default="<scenario>")
    _vehicle_path: Path | None = PrivateAttr(default=None)

    @field_validator("controller")
    @classmethod
    def _known_controller(cls, v: str) -> str:
        _check_controller(v)
        return v

    @field_validator("vehicle")
    @classmethod
    def _vehicle(cls, v: str, info: ValidationInfo) -> str:
        if v in BUILTIN_VEHICLES:
            return v
        if not v.endswith(".toml"):
            raise ValueError(
                f"not a built-in vehicle ({', '.join(BUILTIN_VEHICLES)}) nor a .toml file"
            )
        base = (info.context or {}).get("base_dir")
        path = Path(v) if base is None else Path(base) / v
        if not path.is_file():
            raise ValueError(f"vehicle file not found: {path}")
        return v

    @field_validator("modes", mode="before")
    @classmethod
    def _default_mode_set(cls, v: Any) -> Any:
        if v == "default":
            return _default_modes()
        if isinstance(v, str):
            raise ValueError("modes is 'default' or a list of {name, speed_ft_s, ...}")
        return v

    @model_validator(mode="after")
    def _cross_checks(self, info: ValidationInfo) -> Scenario:
        steps = self.dt_s / PLANT_STEP_S
        if not abs(steps - round(steps)) <= 1e-9 * steps:
            raise _FieldError("dt_s", self.dt_s, f"not a multiple of the plant step {PLANT_STEP_S} s")
        self._check_modes()
        self._check_in_fence("start.position_ned_ft", self.start.position_ned_ft)
        self._check_sections("sections", self.sections)
        last_s = -math.inf
        for i, event in enumerate(self.events):
            if not event.at_s >= last_s:
                raise _FieldError(f"events[{i}].at_s", event.at_s,
                                  f"events not sorted by time (previous at {_fmt(last_s)})")
            if self.duration_limit_s is not None and not event.at_s <= self.duration_limit_s:
                raise _FieldError(f"events[{i}].at_s", event.at_s,
                                  f"after duration_limit_s {_fmt(self.duration_limit_s)}")
            last_s = event.at_s
            if event.replan is not None and event.replan.sections is not None:
                self._check_sections(f"events[{i}].replan.sections", event.replan.sections)
        context = info.context or {}
        self._source = str(context.get("source_name", "<scenario>"))
        base = context.get("base_dir")
        if self.vehicle not in BUILTIN_VEHICLES:
            self._vehicle_path = (Path(self.vehicle) if base is None else Path(base) / self.vehicle).resolve()
        return self

    def _check_modes(self) -> None:
        if not self.modes:
            raise _FieldError("modes", "[]", "at least one mode")
        seen_names: dict[str, int] = {}
        seen_speeds: dict[float, int] = {}
        for i, mode in enumerate(self.modes):
            if mode.name in seen_names:
                raise _FieldError(f"modes[{i}].name", mode.name,
                                  f"duplicate of modes[{seen_names[mode.name]}]")
            if mode.speed_ft_s in seen_speeds:
                raise _FieldError(f"modes[{i}].speed_ft_s", mode.speed_ft_s,
                                  f"same trim speed as modes[{seen_speeds[mode.speed_ft_s]}]")
            seen_names[mode.name] = i
            seen_speeds[mode.speed_ft_s] = i

    def _check_in_fence(self, path: str, pos: tuple[float, float, float]) -> None:
        fence = self.geofence
        north0, east0, _ = self.start.position_ned_ft
        dist_ft = math.hypot(pos[0] - north0, pos[1] - east0)
        if not dist_ft <= fence.radius_ft:
            raise _FieldError(path, list(pos),
                              f"outside the geofence: {dist_ft:.1f} ft from the start, radius_ft {_fmt(fence.radius_ft)}")
        alt_ft = -pos[2]
        if not (alt_ft >= fence.min_altitude_ft and alt_ft <= fence.max_altitude_ft):
            raise _FieldError(path, list(pos),
                              f"altitude {_fmt(alt_ft)} ft outside the geofence "
                              f"[{_fmt(fence.min_altitude_ft)}, {_fmt(fence.max_altitude_ft)}]")

    def _check_sections(self, prefix: str, sections: list[Section]) -> None:
        for i, section in enumerate(sections):
            limit = section.limits.max_speed_ft_s
            for j, command in enumerate(section.commands):
                kind = command.kind
                body = command.body
                here = f"{prefix}[{i}].commands[{j}].{kind}"
                speed = getattr(body, "speed_ft_s", None)
                if speed is not None and not speed <= limit:
                    raise _FieldError(f"{here}.speed_ft_s", speed,
                                      f"exceeds the section's max_speed_ft_s {_fmt(limit)}")
                pos = getattr(body, "position_ned_ft", None)
                if pos is not None:
                    self._check_in_fence(f"{here}.position_ned_ft", pos)

    # ------------------------------------------------------------ outputs

    @property
    def source(self) -> str:
        """The file (or source name) the scenario was read from."""
        return self._source

    @property
    def vehicle_path(self) -> Path | None:
        """Resolved path of the vehicle TOML file; ``None`` for a built-in vehicle."""
        return self._vehicle_path

    def mission_json(self) -> str:
        """The mission as the core's planner reads it.

        Returns
        -------
        str
            ``{"geofence": {...}, "sections": [...]}``; each command as a one-key object
            (``{"goto": {...}}``) with only the keys written in the file.
        """
        return _mission_json(self.geofence, self.sections)

    def replan_json(self, event_index: int) -> str:
        """The sections of a replan event, in the form of :meth:`mission_json`.

        Parameters
        ----------
        event_index : int
            Index into :attr:`events`; that event must be a replan.

        Returns
        -------
        str
            ``{"geofence": {...}, "sections": [...]}`` (empty sections for ``clear``).

        Raises
        ------
        ValueError
            If the event is not a replan.
        """
        replan = self.events[event_index].replan
        if replan is None:
            raise ValueError(f"events[{event_index}] is not a replan")
        return _mission_json(self.geofence, replan.sections or [])


def _mission_json(geofence: Geofence, sections: list[Section]) -> str:
    dump: dict[str, Any] = {
        "geofence": geofence.model_dump(mode="json", exclude_unset=True, exclude_none=True),
        "sections": [
            s.model_dump(mode="json", exclude_unset=True, exclude_none=True) for s in sections
        ],
    }
    return json.dumps(dump, separators=(",", ":"), allow_nan=False)


def _default_modes() -> list[ModeSpec]:
    return [ModeSpec(name=n, speed_ft_s=v) for n, v in DEFAULT_MODES]


# ---------------------------------------------------------------- loading


class _UniqueKeyLoader(yaml.SafeLoader):
    """Safe YAML loader that rejects a key given twice in one mapping."""


def _construct_mapping(loader: yaml.SafeLoader, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
    loader.flatten_mapping(node)
    seen: set[Any] = set()
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        if key in seen:
            raise yaml.constructor.ConstructorError(
                None, None, f"duplicate key {key!r}", key_node.start_mark
            )
        seen.add(key)
    return loader.construct_mapping(node, deep=deep)


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)


def _fmt(value: Any) -> str:
    """A value as it would be written in the file (60, not 60.0), one line, bounded
    (built piece by piece and cut at the limit: never expanded first)."""
    return inputs.short(value, 80)


def _join(loc: tuple[Any, ...], rel: str = "") -> str:
    path = ""
    for part in loc:
        if isinstance(part, int):
            path += f"[{part}]"
        elif part == "[key]":
            continue
        else:
            path += ("." if path else "") + str(part)
    if rel:
        path += rel if rel.startswith("[") or not path else "." + rel
    return path


def _to_scenario_error(exc: ValidationError, source_name: str) -> ScenarioError:
    errors = exc.errors()
    first = errors[0]
    loc = tuple(first["loc"])
    cause = (first.get("ctx") or {}).get("error")
    more = f" (and {len(errors) - 1} more)" if len(errors) > 1 else ""
    if isinstance(cause, _FieldError):
        path = _join(loc, cause.rel_path)
        return ScenarioError(source_name, path, _fmt(cause.value), cause.reason + more)
    kind = first["type"]
    if kind == "missing" and loc and isinstance(loc[-1], int):
        return ScenarioError(source_name, _join(loc[:-1]), _fmt(first["input"]), "too few items" + more)
    if kind == "missing":
        return ScenarioError(source_name, _join(loc), "", "required key missing" + more)
    if kind == "extra_forbidden":
        return ScenarioError(source_name, _join(loc), _fmt(first["input"]), "unknown key" + more)
    msg = str(first["msg"])
    msg = msg.removeprefix("Value error, ")
    if kind == "finite_number":
        msg = "must be a finite number"
    return ScenarioError(source_name, _join(loc), _fmt(first["input"]), msg[:1].lower() + msg[1:] + more)


def scenario_from_dict(
    data: Any, *, source_name: str = "<scenario>", base_dir: Path | None = None
) -> Scenario:
    """Validate an already-parsed scenario mapping.

    Parameters
    ----------
    data : Any
        The mapping (as YAML would give it).
    source_name : str
        Name used in error messages (normally the file path).
    base_dir : Path or None
        Directory a relative vehicle path is resolved against; ``None``: the working directory.

    Returns
    -------
    Scenario

    Raises
    ------
    ScenarioError
        On the first invalid value (the message says how many more there are).
    """
    if not isinstance(data, dict):
        raise ScenarioError(source_name, "", _fmt(data), "a scenario is a mapping of keys")
    from amtc.scenario.geodetic import resolve_geodetic

    data, geo_errors = resolve_geodetic(data)
    if geo_errors:
        key, value, reason = geo_errors[0]
        more = f" (and {len(geo_errors) - 1} more)" if len(geo_errors) > 1 else ""
        raise ScenarioError(source_name, key, _fmt(value) if value != "" else "", reason + more)
    try:
        sc = Scenario.model_validate(
            data, context={"source_name": source_name, "base_dir": base_dir}
        )
    except ValidationError as exc:
        raise _to_scenario_error(exc, source_name) from None
    except RecursionError:
        raise ScenarioError(source_name, "", "", f"nested deeper than {inputs.MAX_DEPTH} levels") from None
    from amtc.scenario.plausibility import check_scenario

    check_scenario(sc)

    from amtc.scenario.envelope import warn_speed_envelope  # a speed no mode covers: a warning, not an error

    warn_speed_envelope(sc)
    return sc


def parse_scenario(text: str, *, source_name: str = "<string>", base_dir: Path | None = None) -> Scenario:
    """Parse and validate scenario YAML text.

    Parameters
    ----------
    text : str
        The YAML document.
    source_name : str
        Name used in error messages.
    base_dir : Path or None
        Directory a relative vehicle path is resolved against.

    Returns
    -------
    Scenario

    Raises
    ------
    ScenarioError
        On a YAML syntax error (naming the line) or an invalid value.
    """
    if len(text) > inputs.MAX_BYTES["scenario"]:
        raise ScenarioError(source_name, "", "", f"larger than the scenario file limit of {inputs.MAX_BYTES['scenario']} bytes")
    try:
        data = inputs.parse_yaml(text, name=source_name, kind="scenario")
    except inputs.InputError as exc:
        raise _from_input_error(exc) from None
    return scenario_from_dict(data, source_name=source_name, base_dir=base_dir)


def _from_input_error(exc: inputs.InputError) -> ScenarioError:
    reason = exc.reason
    if exc.line is not None and exc.key_path:
        reason = f"{exc.key_path} = {exc.value}: {reason}" if exc.value else f"{exc.key_path}: {reason}"
    return ScenarioError(exc.file, exc.key_path, exc.value, reason, line=exc.line)


def _scenarios_dir() -> Any:
    return importlib.resources.files("amtc").joinpath("scenario", "builtin")


def builtin_scenarios() -> list[str]:
    """Names of the built-in scenarios (the YAML files in ``amtc/scenario/builtin/``), sorted."""
    directory = _scenarios_dir()
    return sorted(
        entry.name[: -len(".yaml")]
        for entry in directory.iterdir()
        if entry.name.endswith(".yaml") and entry.is_file()
    )


def load_scenario(path_or_name: str | Path) -> Scenario:
    """Load a scenario: a built-in name (``paper``) or a YAML file path.

    Parameters
    ----------
    path_or_name : str or Path
        A name from :func:`builtin_scenarios`, or a path; a relative vehicle path in the
        file is resolved against the file's directory.

    Returns
    -------
    Scenario

    Raises
    ------
    ScenarioError
        If the file does not exist, is not valid YAML, or holds an invalid value.
    """
    text_name = str(path_or_name)
    is_name = isinstance(path_or_name, str) and "/" not in text_name and not text_name.endswith((".yaml", ".yml"))
    if is_name and text_name in builtin_scenarios():
        resource = _scenarios_dir().joinpath(f"{text_name}.yaml")
        with importlib.resources.as_file(resource) as real_path:
            return parse_scenario(
                inputs.read_text(real_path, "scenario", label=f"amtc/scenario/builtin/{text_name}.yaml"),
                source_name=f"amtc/scenario/builtin/{text_name}.yaml",
                base_dir=real_path.parent,
            )
    path = Path(path_or_name)
    if not path.exists():
        known = ", ".join(builtin_scenarios())
        raise ScenarioError(text_name, "", "", f"no such file, nor a built-in scenario ({known})")
    from amtc.scenario import qgc

    if qgc.is_mission_file(path):
        return qgc.load_mission_scenario(path)
    try:
        text = inputs.read_text(path, "scenario", label=text_name)
    except inputs.InputError as exc:
        raise _from_input_error(exc) from None
    return parse_scenario(text, source_name=text_name, base_dir=path.parent)


def load_replan(path: str | Path) -> Replan:
    """Read a re-plan file (``amtc cmd replan``): YAML holding ``how`` and ``sections``
    (optionally under one ``replan`` key), as a scenario event's ``replan``; read and
    checked as a scenario is.

    Raises
    ------
    ScenarioError
        Naming the file, the key path and the value.
    """
    name = str(path)
    try:
        doc = inputs.parse_yaml(inputs.read_text(path, "replan"), name=name, kind="replan")
    except inputs.InputError as exc:
        raise _from_input_error(exc) from None
    prefix: tuple[Any, ...] = ()
    if isinstance(doc, dict) and set(doc) == {"replan"}:
        doc = doc["replan"]
        prefix = ("replan",)
    if not isinstance(doc, dict):
        raise ScenarioError(name, "", _fmt(doc), "a re-plan file is a mapping with how and sections")
    try:
        replan = Replan.model_validate(doc)
    except ValidationError as exc:
        err = _to_scenario_error(exc, name)
        path_txt = _join(prefix, err.key_path) if prefix else err.key_path
        raise ScenarioError(name, path_txt, err.value, err.reason) from None
    except RecursionError:
        raise ScenarioError(name, "", "", f"nested deeper than {inputs.MAX_DEPTH} levels") from None
    for i, section in enumerate(replan.sections or []):
        limit = section.limits.max_speed_ft_s
        for j, command in enumerate(section.commands):
            speed = getattr(command.body, "speed_ft_s", None)
            if speed is not None and not speed <= limit:
                raise ScenarioError(name, _join(prefix, f"sections[{i}].commands[{j}].{command.kind}.speed_ft_s"),
                                    _fmt(speed), f"exceeds the section's max_speed_ft_s {_fmt(limit)}")
    return replan
