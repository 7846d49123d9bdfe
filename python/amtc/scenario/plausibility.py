"""Scenario plausibility across fields and events, against the vehicle's validated range.

Each field of a scenario is range-checked by its model (:mod:`amtc.scenario`); some
absurdities only show across fields or events, or against the vehicle: three payload
events of −100 lb each are each within ±100 lb, yet leave the vehicle at −93 lb; a
turbulence intensity the field allows may lie far outside what the plant model was
validated for (15 ft/s runs the RMax model's rotor to 23,800 rpm). This module checks,
at load:

* element counts: at most :data:`MAX_COMMANDS` commands and :data:`MAX_EVENTS` events;
* steady wind and turbulence within the vehicle's ``[validated_range]``
  (``crates/amtc-core/src/validated_range.rs``; defaults without the table);
* the gross weight after every payload event, in time order, within the range's
  ``[min_weight_lb, max_weight_lb]``;

Warnings for commands beyond the modes' envelope are :mod:`amtc.scenario.envelope`'s.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

from amtc import inputs

if TYPE_CHECKING:
    from amtc.scenario import Scenario

__all__ = ["MAX_COMMANDS", "MAX_EVENTS", "check_scenario", "vehicle_range"]

#: Most commands in a scenario (sections and re-plans together).
MAX_COMMANDS = 5_000
#: Most events in a scenario.
MAX_EVENTS = 5_000
#: A commanded speed this far above the fastest mode's trim speed is warned about, ft/s.


def vehicle_range(sc: Scenario) -> tuple[dict[str, float], float, str]:
    """The validated range, the design gross weight (lb) and the name of the vehicle of
    ``sc``.

    Raises
    ------
    ConfigError
        The vehicle file cannot be read or is invalid (naming the file and key).
    """
    from amtc import _core

    path = sc.vehicle_path
    if path is None:
        return dict(_core.validated_range(sc.vehicle)), float(_core.Helicopter.builtin(sc.vehicle).weight_lb), sc.vehicle
    text = inputs.read_vehicle_toml(path)
    rng = dict(_core.validated_range(str(path), text))
    return rng, float(_core.Helicopter.from_toml(text, str(path)).weight_lb), str(path)


def _commands(sc: Scenario) -> list[tuple[str, Any]]:
    out: list[tuple[str, Any]] = []
    groups: list[tuple[str, list[Any]]] = [("sections", list(sc.sections))]
    for i, ev in enumerate(sc.events):
        if ev.replan is not None and ev.replan.sections:
            groups.append((f"events[{i}].replan.sections", list(ev.replan.sections)))
    for prefix, sections in groups:
        for i, section in enumerate(sections):
            for j, command in enumerate(section.commands):
                out.append((f"{prefix}[{i}].commands[{j}].{command.kind}", command))
    return out


def check_scenario(sc: Scenario) -> None:
    """Check ``sc`` across fields and events (see the module docs).

    Raises
    ------
    ScenarioError
        Naming the file, the key path and the value.
    """
    from amtc.scenario import ScenarioError, _fmt

    src = sc.source
    n_commands = sum(len(s.commands) for s in sc.sections) + sum(
        len(s.commands) for ev in sc.events if ev.replan is not None for s in (ev.replan.sections or [])
    )
    if n_commands > MAX_COMMANDS:
        raise ScenarioError(src, "sections", f"{n_commands} commands", f"more than {MAX_COMMANDS} commands")
    if len(sc.events) > MAX_EVENTS:
        raise ScenarioError(src, "events", f"{len(sc.events)} events", f"more than {MAX_EVENTS} events")
    rng, weight_lb, vehicle = vehicle_range(sc)
    where = f"the validated range of vehicle {vehicle}"
    wind = math.hypot(*sc.wind.steady_ned_ft_s)
    if not wind <= rng["max_steady_wind_ft_s"]:
        raise ScenarioError(src, "wind.steady_ned_ft_s", _fmt(list(sc.wind.steady_ned_ft_s)),
                            f"{wind:.1f} ft/s is beyond {where} (max_steady_wind_ft_s {_fmt(rng['max_steady_wind_ft_s'])})")
    turb = sc.wind.turbulence.intensity_ft_s
    if not turb <= rng["max_turbulence_ft_s"]:
        raise ScenarioError(src, "wind.turbulence.intensity_ft_s", _fmt(turb),
                            f"beyond {where} (max_turbulence_ft_s {_fmt(rng['max_turbulence_ft_s'])})")
    lo, hi = rng["min_weight_lb"], rng["max_weight_lb"]
    w = weight_lb
    for i, ev in sorted(enumerate(sc.events), key=lambda e: e[1].at_s):
        if ev.payload is None:
            continue
        w += ev.payload.delta_weight_lb
        if not (w >= lo and w <= hi):
            raise ScenarioError(src, f"events[{i}].payload.delta_weight_lb", _fmt(ev.payload.delta_weight_lb),
                                f"gross weight after the payload events up to this one is {w:.1f} lb, outside "
                                f"{where} [{_fmt(lo)}, {_fmt(hi)}] lb (design weight {_fmt(weight_lb)} lb)")


