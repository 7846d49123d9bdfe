"""Progress bars of the command line (rich), always on standard error.

A bar shows what is being done, how far it is (runs, design steps or simulated seconds),
the time elapsed and an estimate of the time left. It is shown only when standard error is
a terminal and the command was not given ``--quiet``, so a command's standard output (its
``--json`` object, its table) is the same with or without a bar, and a pipe or a log file
never receives control sequences. ``AMTC_PROGRESS=always`` / ``never`` overrides the
terminal test (``always`` is for checking the bars themselves, e.g. in tests).

The bars are transient: when the work they follow ends they are removed from the screen,
before whatever comes next (a report being written, a table printed) starts.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Literal

__all__ = ["Bar", "bar", "enabled", "status"]

#: ``count``: items (runs, design steps); ``seconds``: simulated seconds.
Unit = Literal["count", "seconds"]


def _forced() -> bool:
    return os.environ.get("AMTC_PROGRESS", "").strip().lower() == "always"


def enabled(quiet: bool = False) -> bool:
    """Whether a progress bar is shown: not ``quiet``, and standard error is a terminal
    (or ``AMTC_PROGRESS=always``; ``AMTC_PROGRESS=never`` turns bars off everywhere)."""
    if quiet:
        return False
    force = os.environ.get("AMTC_PROGRESS", "").strip().lower()
    if force == "always":
        return True
    if force == "never":
        return False
    try:
        return sys.stderr.isatty()
    except (AttributeError, ValueError):  # a closed or replaced stream
        return False


class Bar:
    """One task of a rich progress display; every method is a no-op when bars are off."""

    def __init__(self, progress: object | None, task: int | None) -> None:
        self._progress = progress
        self._task = task

    def update(self, completed: float, *, total: float | None = None, description: str | None = None) -> None:
        """Set how much is done (and optionally a new total or description)."""
        if self._progress is None:
            return
        kw: dict[str, object] = {"completed": completed}
        if total is not None:
            kw["total"] = total
        if description is not None:
            kw["description"] = description
        self._progress.update(self._task, **kw)  # type: ignore[attr-defined]

    def advance(self, n: float = 1.0) -> None:
        """Add ``n`` to what is done."""
        if self._progress is not None:
            self._progress.advance(self._task, n)  # type: ignore[attr-defined]

    @property
    def active(self) -> bool:
        """Whether this bar is drawn."""
        return self._progress is not None


@contextmanager
def bar(description: str, total: float | None, *, unit: Unit = "count", quiet: bool = False) -> Iterator[Bar]:
    """A transient progress bar on standard error for the duration of the ``with`` block.

    Parameters
    ----------
    description
        What is being done (``flying hover-short``, ``campaign``).
    total
        How much there is to do (items, or simulated seconds with ``unit="seconds"``);
        None for an unknown amount (a pulsing bar without an estimate).
    unit
        ``count`` shows ``done/total``; ``seconds`` shows ``done/total s simulated``.
    quiet
        No bar (as ``--quiet``).
    """
    if not enabled(quiet):
        yield Bar(None, None)
        return
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    amount = (
        TextColumn("{task.completed:.0f}/{task.total:.0f} s simulated") if unit == "seconds" else MofNCompleteColumn()
    )
    progress = Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        amount,
        TextColumn("elapsed"),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
        console=Console(stderr=True, force_terminal=True if _forced() else None),
        transient=True,
    )
    with progress:
        task = progress.add_task(description, total=total)
        yield Bar(progress, task)


@contextmanager
def status(message: str, *, quiet: bool = False) -> Iterator[None]:
    """A transient spinner with ``message`` on standard error (work of unknown length,
    such as writing a report)."""
    if not enabled(quiet):
        yield
        return
    from rich.console import Console

    with Console(stderr=True, force_terminal=True if _forced() else None).status(message):
        yield


def _leg_s(dist_ft: float, v0: float, v1: float, v_cap: float, a: float) -> float:
    """Time of a straight leg under a trapezoidal speed profile: from ``v0`` up (at ``a``) to
    at most ``v_cap``, down to ``v1`` at the end, as late as the deceleration allows."""
    import math

    v_cap = max(v_cap, v0, v1, 1e-3)
    d_up, d_down = (v_cap**2 - v0**2) / (2 * a), (v_cap**2 - v1**2) / (2 * a)
    if d_up + d_down <= dist_ft:
        return (v_cap - v0) / a + (v_cap - v1) / a + (dist_ft - d_up - d_down) / v_cap
    peak = math.sqrt(max((2 * a * dist_ft + v0**2 + v1**2) / 2, 0.0))
    if peak >= max(v0, v1):
        return (peak - v0) / a + (peak - v1) / a
    return 2 * dist_ft / max(v0 + v1, 1e-3)  # too short to reach the end speed: a ramp


def expected_flight_s(scenario: object) -> float:
    """How long the scenario's mission should take, s (what ``amtc fly``'s bar follows).

    A kinematic estimate from the commands alone, with the trajectory generator's speed
    profile on straight legs (SPEC §5): hovers and holds last their duration; a ``goto``
    flies from the speed it starts with to its ``speed_ft_s``, never faster than the larger
    of the two nor the section's ``max_speed_ft_s``, accelerating and decelerating at the
    section's ``max_accel_ft_s2``; a ``goto_hover`` cruises at its ``speed_ft_s`` (or the speed
    it starts with), stops at the waypoint and hovers ``hover_s`` (default 5 s). Curved
    paths, jerk limits, re-plans and settling make the real flight somewhat longer (the bar
    then grows its total); the result is capped at the scenario's duration limit.
    """
    import math

    from amtc.flight import duration_limit_s

    sc = scenario
    pos = list(sc.start.position_ned_ft)  # type: ignore[attr-defined]
    v = float(sc.start.speed_ft_s)  # type: ignore[attr-defined]
    t = 0.0
    for section in sc.sections:  # type: ignore[attr-defined]
        a = float(section.limits.max_accel_ft_s2)
        vmax = float(section.limits.max_speed_ft_s)
        for cmd in section.commands:
            body = cmd.body
            if cmd.kind in ("hover", "hold"):
                if cmd.kind == "hover":
                    t += v / a
                    v = 0.0
                t += float(body.duration_s)
                continue
            target = list(body.position_ned_ft)
            dist = math.dist(pos, target)
            pos = target
            if cmd.kind == "goto_hover":
                cruise = float(body.speed_ft_s) if body.speed_ft_s is not None else (v or vmax)
                t += _leg_s(dist, v, 0.0, min(cruise, vmax), a)
                t += float(body.hover_s) if body.hover_s is not None else 5.0
                v = 0.0
            else:
                v1 = min(float(body.speed_ft_s), vmax)
                t += _leg_s(dist, v, v1, min(max(v, v1), vmax), a)
                v = v1
    return min(t, duration_limit_s(sc))  # type: ignore[arg-type]
