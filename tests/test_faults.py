"""The distributed fault matrix (issue 12): each of the five processes killed mid-flight,
and each stopped (SIGSTOP) for 3 s of wall time then continued (SIGCONT), at speed-up 1
and 5. Every flight must stay above ground and within 10 ft of its path, and complete;
the vehicle process's loss ends the flight cleanly instead, with the log and summary
written and a reason.

The mission is ``adapt-short`` (``amtc`` controller with adaptation: five processes),
faulted at t = 15 s, flying 20 ft/s along a straight path. Its path is the polyline of
its waypoints; the distance of the true position from it is an independent measure (not
the set point, which a replayed or restarted component would move along the same line).

The full matrix (20 flights, ~15 min) is ``@pytest.mark.slow`` (``make test-slow``);
``make test`` runs a bounded part at speed-up 5. The controller's loss is still open
(``NEEDS``: above ground, but not within 10 ft of the path after the hand-back).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from amtc import flight
from amtc.distributed import Kill, Pause, fly_distributed
from amtc.schema import POS
from test_distributed import _adapt_short

PROCESSES = ("high_level", "mid_level", "controller", "adaptation", "vehicle")
FAULT_AT_S = 15.0
PAUSE_WALL_S = 3.0
#: The path of adapt-short: its start and waypoints (NED, ft).
PATH = np.array([[0.0, 0.0, -50.0], [400.0, 0.0, -50.0], [500.0, 0.0, -50.0]])
MAX_PATH_DISTANCE_FT = 10.0

#: Open (issue 12): with the vehicle-link failsafe merged, the controller's loss keeps the
#: vehicle above ground but not within 10 ft of the path (measured at speed-up 5: kill
#: 40 ft at t = 42 s, pause 323 ft at t = 53 s): the hand-back after the restart or the
#: continue chases a set point that moved on. strict=False: timing decides.
NEEDS = {
    ("kill", "controller"): "open: after the controller's restart the vehicle ends 40 ft from the path",
    ("pause", "controller"): "open: after the controller's pause the vehicle ends 323 ft from the path",
}


def path_distance_ft(p: np.ndarray, path: np.ndarray = PATH) -> np.ndarray:
    """Distance of each position in ``p`` (n×3) from the polyline ``path``."""
    best = np.full(len(p), np.inf)
    for a, b in zip(path[:-1], path[1:]):
        ab = b - a
        s = np.clip(((p - a) @ ab) / float(ab @ ab), 0.0, 1.0)
        best = np.minimum(best, np.linalg.norm(p - (a + s[:, None] * ab), axis=1))
    return best


def test_path_distance_is_an_independent_measure() -> None:
    p = np.array([[200.0, 3.0, -50.0], [450.0, 0.0, -46.0], [-10.0, 0.0, -50.0], [600.0, 0.0, -50.0]])
    assert np.allclose(path_distance_ft(p), [3.0, 4.0, 10.0, 100.0])


def _fly(tmp_path: Any, design: flight.Design, fault: str, proc: str, speed_up: float) -> flight.FlightResult:
    kw: dict[str, Any] = {"kills": [Kill(proc, FAULT_AT_S)]} if fault == "kill" else \
        {"pauses": [Pause(proc, FAULT_AT_S, PAUSE_WALL_S)]}
    return fly_distributed(_adapt_short(), design_result=design, out_dir=tmp_path, speed_up=speed_up, **kw)


def check_flight(res: flight.FlightResult, fault: str, proc: str) -> None:
    s, log = res.summary, res.log
    above = -log.x[:, POS][:, 2]
    assert np.min(above) > 0.0, f"below ground: altitude {np.min(above):.1f} ft"
    d = path_distance_ft(log.x[:, POS])
    worst = int(np.argmax(d))
    assert d[worst] <= MAX_PATH_DISTANCE_FT, f"{d[worst]:.1f} ft from the path at t = {log.t_s[worst]:.2f} s"
    assert res.out_dir is not None
    for f in ("log.csv", "summary.json", "events.csv"):
        assert (res.out_dir / f).is_file(), f
    if fault == "kill" and proc == "vehicle":
        # The plant is lost: a clean end with a reason, never a completed flight.
        assert not s["completed"] and s["distributed"]["end"] == "component lost", s["distributed"]["end"]
        assert s["reason"], s
        assert log.t_s[-1] >= FAULT_AT_S - 2.0, log.t_s[-1]
        return
    assert s["completed"], (s["reason"], s["distributed"]["end"])
    if fault == "kill":
        assert s["distributed"]["restarts"][proc] == 1, s["distributed"]["restarts"]
    else:
        resync = [e for e in res.events if e["source"] == proc and "resynchronised after a pause" in e["detail"]]
        assert resync, [e["detail"] for e in res.events if e["source"] == proc]


CASES = [(f, p) for f in ("kill", "pause") for p in PROCESSES]


def _param(fault: str, proc: str, speed_up: float) -> Any:
    marks = [pytest.mark.xfail(reason=NEEDS[(fault, proc)], strict=False)] if (fault, proc) in NEEDS else []
    return pytest.param(fault, proc, speed_up, marks=marks, id=f"{fault}-{proc}-x{speed_up:g}")


@pytest.mark.slow
@pytest.mark.parametrize(("fault", "proc", "speed_up"),
                         [_param(f, p, v) for v in (1.0, 5.0) for f, p in CASES])
def test_fault_matrix(tmp_path: Any, short_design: flight.Design, fault: str, proc: str, speed_up: float) -> None:
    check_flight(_fly(tmp_path, short_design, fault, proc, speed_up), fault, proc)


#: The bounded part in ``make test`` (speed-up 5): a pause of the mid level (the issue's
#: replayed set point) and the vehicle's loss; the rest is in the slow matrix.
BOUNDED = [("pause", "mid_level"), ("kill", "vehicle")]


@pytest.mark.parametrize(("fault", "proc", "speed_up"), [_param(f, p, 5.0) for f, p in BOUNDED])
def test_fault_matrix_bounded(tmp_path: Any, short_design: flight.Design, fault: str, proc: str,
                              speed_up: float) -> None:
    check_flight(_fly(tmp_path, short_design, fault, proc, speed_up), fault, proc)
