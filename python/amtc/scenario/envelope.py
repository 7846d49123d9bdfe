"""The speed envelope of a scenario's modes, and a warning at load for a mission that
commands a speed outside it.

Mode i covers the forward speeds where its membership is at least 0.5 (SPEC §6), i.e.
``|v − v_i| ≤ sqrt(ln 2) / σ_i`` with σ_i its Σ entry on forward speed (the default widths
of :func:`amtc.flight.default_sigma`, or the file's); between two modes adjacent in speed
is their transition. A speed beyond the slowest or fastest mode's edge is flown by a local
controller far from its design point: a flight engineer wants to know at load, not from a
poor flight. It is a warning, not an error: the mission may mean it (a short dash), and
the planner's and the vehicle's own limits still apply.
"""

from __future__ import annotations

import math
import warnings
from typing import Any

__all__ = ["ScenarioWarning", "speed_envelope", "speed_envelope_warnings", "warn_speed_envelope"]


class ScenarioWarning(UserWarning):
    """A scenario that is valid but probably not what was meant."""


def speed_envelope(scenario: Any) -> tuple[float, float]:
    """(lowest, highest) forward speed, ft/s, inside some mode's μ ≥ 0.5 region or a
    transition between two of them; ±inf where a mode does not depend on speed."""
    from amtc.flight import default_sigma
    from amtc.schema import IX

    modes = sorted(scenario.modes, key=lambda m: m.speed_ft_s)
    sigmas = default_sigma(modes)
    lo, hi = math.inf, -math.inf
    for m, sigma in zip(modes, sigmas):
        s = float(sigma[IX["VX"]])
        half = math.inf if s <= 0.0 else math.sqrt(math.log(2.0)) / s
        lo, hi = min(lo, m.speed_ft_s - half), max(hi, m.speed_ft_s + half)
    return lo, hi


def _commanded(prefix: str, sections: Any) -> list[tuple[str, float]]:
    out: list[tuple[str, float]] = []
    for i, section in enumerate(sections):
        for j, cmd in enumerate(section.commands):
            here = f"{prefix}[{i}].commands[{j}].{cmd.kind}"
            speed = getattr(cmd.body, "speed_ft_s", None)
            if speed is not None:
                out.append((f"{here}.speed_ft_s", float(speed)))
            if cmd.kind in ("hover", "goto_hover"):
                out.append((here, 0.0))
    return out


def speed_envelope_warnings(scenario: Any) -> list[str]:
    """One message per commanded speed (start, goto, goto_hover cruise, every hover's 0)
    outside :func:`speed_envelope`, naming the file, the key path and the value."""
    lo, hi = speed_envelope(scenario)
    items = [("start.speed_ft_s", float(scenario.start.speed_ft_s))]
    items += _commanded("sections", scenario.sections)
    for k, ev in enumerate(scenario.events):
        if ev.replan is not None and ev.replan.sections:
            items += _commanded(f"events[{k}].replan.sections", ev.replan.sections)
    modes = ", ".join(f"{m.name} {m.speed_ft_s:g}" for m in sorted(scenario.modes, key=lambda m: m.speed_ft_s))
    out = []
    seen: set[str] = set()
    for path, v in items:
        if lo - 1e-9 <= v <= hi + 1e-9 or path in seen:
            continue
        seen.add(path)
        value = f" = {v:g}" if path.endswith("speed_ft_s") else f" (speed {v:g})"
        out.append(f"{scenario.source}: {path}{value}: outside every mode's envelope "
                   f"({lo:.4g} to {hi:.4g} ft/s; modes {modes} ft/s)")
    return out


def warn_speed_envelope(scenario: Any) -> None:
    """Issue a :class:`ScenarioWarning` per message of :func:`speed_envelope_warnings`."""
    for msg in speed_envelope_warnings(scenario):
        warnings.warn(msg, ScenarioWarning, stacklevel=3)
