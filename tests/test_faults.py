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
``make test`` runs a bounded part at speed-up 5, and the controller's loss in lock-step
(five hosts wired by hand, no bus: the core's logic without the machine's timing). The
controller's loss: the vehicle link flies its own hold and tells the trajectory
generator (the ``link`` port), which holds the task's progress and, at the hand-back,
plans it again from the actual state (docs/safety.md).
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np
import pytest
from amtc import _core, flight
from amtc.distributed import Kill, Pause, fly_distributed
from amtc.schema import POS
from test_distributed import _adapt_short

PROCESSES = ("high_level", "mid_level", "controller", "adaptation", "vehicle")
FAULT_AT_S = 15.0
PAUSE_WALL_S = 3.0
#: The path of adapt-short: its start and waypoints (NED, ft).
PATH = np.array([[0.0, 0.0, -50.0], [400.0, 0.0, -50.0], [500.0, 0.0, -50.0]])
MAX_PATH_DISTANCE_FT = 10.0

#: Faults still open in the matrix (none since the link's phase reaches the trajectory
#: generator; before, the controller's kill ended 40 ft and its pause 323 ft from the path).
NEEDS: dict[tuple[str, str], str] = {}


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
    d = path_distance_ft(log.x[:, POS])
    worst = int(np.argmax(d))
    # The flight's figures (shown with ``pytest -s``; the report of a matrix run).
    print(f"\n{fault}-{proc}: {d[worst]:.2f} ft from the path at t = {log.t_s[worst]:.2f} s, lowest "
          f"{np.min(above):.1f} ft, completed {s['completed']}, end {s['distributed']['end']!r} at "
          f"t = {log.t_s[-1]:.1f} s, reason {s.get('reason')!r}, restarts {s['distributed']['restarts'].get(proc)}")
    assert np.min(above) > 0.0, f"below ground: altitude {np.min(above):.1f} ft"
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


# ------------------------------------------------------------------ lock-step controller loss


def fly_lock_step(cfg_json: str, fault: str, *, lost_from_s: float, lost_s: float, floor_s: float,
                  link: bool = True, proc: str = "controller", state_dir: Any = None,
                  old_hold: bool = False) -> dict[str, Any]:
    """adapt-short flown by five hosts wired by hand in the graph's firing order (as in
    ``test_distributed``), the controller lost from ``lost_from_s`` for ``lost_s``: not
    stepped, its last command held on the vehicle's input with its age growing (the
    vehicle link's failsafe supervises it with the transport floor ``floor_s``, the
    distributed runner's stale deadline for ``u``: 0.1 s at speed-up 1, 0.5 s at 5).
    ``kill``: a fresh controller host joins after the gap; ``pause``: the same one skips
    the missed steps. The adaptation holds meanwhile (its ``mode`` input is stale in a
    distributed flight) and skips them too. ``link=False`` keeps the trajectory
    generator's ``link`` input at "passing" (the generator never hears of the hold).
    ``proc="high_level"`` loses the planner instead: it writes its state file (in
    ``state_dir``) as its process does, and a killed one is restarted from it.
    ``proc="mid_level"`` pauses the mid level (its set point held, then the missed steps
    skipped): the controller's set point goes stale after ``floor_s`` and it flies its
    fallback (``setpoint_stale``); ``old_hold=True`` gives it the former fallback instead,
    a hover at the present position (the first set point, a hover trim, moved there)."""
    names = ("high_level", "mid_level", "controller", "adaptation", "vehicle")
    hl, mid, ct, ad, veh = (_core.ComponentHost(cfg_json, n) for n in names)
    dt = float(veh.step_period_s)
    n_lost = round(lost_s / dt)
    k0 = round(lost_from_s / dt)
    xs, vd, k_last_u, k = [], [], 0, 0
    hold_sp: Any = None
    sp0 = np.zeros(13)
    nan = float("nan")
    hl_file = None if state_dir is None else str(state_dir / _core.state_file_name("high_level"))
    while k * dt < 120.0:
        t = k * dt
        x, ua = veh.output("state"), veh.output("applied_u")
        xs.append(veh.true_state())
        planner_lost = proc == "high_level" and k0 <= k < k0 + n_lost
        if not planner_lost:
            if proc == "high_level" and k == k0 + n_lost:
                if fault == "kill":
                    hl = _core.ComponentHost(cfg_json, "high_level")
                    hl.join(t)
                    assert hl_file is not None
                    hl.resume_from(hl_file, t)
                else:
                    hl.skip_steps(n_lost)
            hl.set_input("state", x)
            hl.set_input("task_status", mid.output("task_status"))
            hl.step()
            if hl_file is not None:
                hl.save_state_if_due(hl_file, hl.time_offset_s)
        mid_lost = proc == "mid_level" and k0 <= k < k0 + n_lost
        if proc == "mid_level" and k == k0 + n_lost:
            mid.skip_steps(n_lost)
        if not mid_lost:
            mid.set_input("state", x)
            mid.set_input("task", hl.output("task"))
            if link:
                mid.set_input("link", veh.output("link"))
            mid.step()
        if k == 0:
            sp0 = np.array(mid.output("setpoint"))
        vd.append(np.array(mid.output("setpoint"))[6:9])
        if proc != "controller" or not k0 <= k < k0 + n_lost:
            if proc == "controller" and k == k0 + n_lost:
                if fault == "kill":
                    ct = _core.ComponentHost(cfg_json, "controller")
                    ct.join(t)
                else:
                    ct.skip_steps(n_lost)
                ad.skip_steps(n_lost)
            ct.set_input("state", x)
            ct.set_input("setpoint", mid.output("setpoint"))
            if proc == "mid_level":
                stale = mid_lost and (k - k0) * dt > floor_s
                if stale and old_hold:
                    if hold_sp is None:
                        hold_sp = sp0.copy()
                        hold_sp[[0, 1, 2, 5]] = np.asarray(x)[[0, 1, 2, 5]]
                    ct.set_input("setpoint", hold_sp)
                elif not old_hold:
                    ct.setpoint_stale(stale)
            ct.set_input("acm_update", ad.output("acm_update"))
            ct.step()
            for port, v in (("state", x), ("applied_u", ua), ("preview", mid.output("preview")),
                            ("mode", ct.output("mode"))):
                ad.set_input(port, v)
            ad.step()
            k_last_u = k
        veh.set_input("u", ct.output("u"))
        veh.vehicle_command_age((k - k_last_u) * dt, floor_s)
        ok = veh.vehicle_step(list(mid.output("setpoint")), float(mid.output("task_id")[0]),
                              list(ct.output("mode")), nan)
        k += 1
        if hl.mission_done() or not ok:
            break
    p = np.array(xs)[:, POS]
    return {"x": np.array(xs), "v_d": np.array(vd), "done": hl.mission_done(), "counts": hl.counts(), "fault": veh.fault(),
            "t_end_s": k * dt, "distance_ft": path_distance_ft(p), "min_altitude_ft": float(np.min(-p[:, 2])),
            "events": [e[3] for e in veh.events() + mid.events() + ct.events()]}


@pytest.fixture(scope="module")
def adapt_cfg_json(short_design: flight.Design) -> str:
    return json.dumps(flight.sim_config(_adapt_short(), short_design, controller="amtc", seed=None))


@pytest.mark.parametrize("fault", ["kill", "pause"])
@pytest.mark.parametrize(("speed_up", "lost_s"), [(1.0, 3.0), (5.0, 15.0)], ids=["x1", "x5"])
def test_controller_loss_in_lock_step(adapt_cfg_json: str, fault: str, speed_up: float, lost_s: float) -> None:
    """The controller lost at 15 s for what its 3 s (wall) pause or its restart costs in
    simulated time: the link holds, the generator holds the task, and at the hand-back
    the task continues from where the vehicle is — above ground, within 10 ft of the
    path, every task completed. The same flight whose generator never hears of the hold
    chases the set point that moved on (300 ft ahead after 15 s) and crashes (pitch
    beyond 60° at the hand-back); after a 3 s loss it is 60 ft behind and catches up along
    the straight path, so only the long loss tells the two apart."""
    floor_s = 0.1 * speed_up
    r = fly_lock_step(adapt_cfg_json, fault, lost_from_s=FAULT_AT_S, lost_s=lost_s, floor_s=floor_s)
    ev = r["events"]
    assert any(m.startswith("link failsafe: no command") for m in ev), ev
    assert any("link failsafe holding: task 1 held" in m for m in ev), ev
    assert any(m == "link handed back: task 1 planned again from the actual state" for m in ev), ev
    assert any(m == "link failsafe: handed back to the commands" for m in ev), ev
    assert r["fault"] is None and r["done"] and r["counts"] == (4, 4, 0, 0), (r["fault"], r["counts"])
    assert r["min_altitude_ft"] > 0.0
    assert float(np.max(r["distance_ft"])) <= MAX_PATH_DISTANCE_FT, float(np.max(r["distance_ft"]))
    # The mission took about the time of the loss longer (42 s without it), not more.
    assert r["t_end_s"] <= 42.0 + lost_s + 5.0, r["t_end_s"]
    if lost_s < 10.0:
        return
    old = fly_lock_step(adapt_cfg_json, fault, lost_from_s=FAULT_AT_S, lost_s=lost_s, floor_s=floor_s, link=False)
    assert (old["fault"] is not None or not old["done"] or old["counts"] != (4, 4, 0, 0)
            or float(np.max(old["distance_ft"])) > MAX_PATH_DISTANCE_FT), (old["fault"], old["counts"])


# ------------------------------------------------------------------ a breach's reason, distributed

#: A descent toward the fence floor fast enough that ground contact is predicted within
#: ``safety.ground_warning_s`` (2 s): ``hold`` hovers 3 s, then the flight ends.
BREACH_SHORT = """\
name: breach-short
description: "a fast descent: ground contact predicted, breach_action hold"
vehicle: rmax
dt_s: 0.02
duration_limit_s: 60
controller: switched
start: {position_ned_ft: [0, 0, -50], heading_deg: 0, speed_ft_s: 0}
geofence: {radius_ft: 1000, min_altitude_ft: 10, max_altitude_ft: 200}
modes: default
safety: {breach_action: hold, hold_s: 3}
sections:
  - limits: {max_speed_ft_s: 12, max_accel_ft_s2: 8}
    commands:
      - hover: {duration_s: 2}
      - goto_hover: {position_ned_ft: [0, 0, -12], speed_ft_s: 12, hover_s: 5}
"""


def test_a_breach_reason_reaches_the_distributed_summary(tmp_path: Any, short_design: flight.Design) -> None:
    """The breach's action ends the mission: in process and distributed alike the flight
    is not completed and its reason (summary, ``summary.json``, the CLI's line) names the
    breach and the action, from the core's one function (``safety_end_reason``)."""
    from amtc.scenario import parse_scenario

    sc = parse_scenario(BREACH_SHORT, source_name="breach-short")
    ref = flight.fly(sc, design_result=short_design, report=False)
    res = fly_distributed(sc, design_result=short_design, out_dir=tmp_path, speed_up=5.0)
    head = "safety: ground contact predicted in 2.0 s"
    for r in (ref, res):
        s = r.summary
        assert not s["completed"] and s["reason"].startswith(head), s["reason"]
        assert "(breach_action hold: hold at" in s["reason"] and "flight ended" in s["reason"], s["reason"]
        assert np.min(-r.log.x[:, POS][:, 2]) > 0.0
    assert res.summary["distributed"]["end"] == "mission done"
    assert res.out_dir is not None
    on_disk = json.loads((res.out_dir / "summary.json").read_text(encoding="utf-8"))
    assert on_disk["reason"] == res.summary["reason"]


def test_planner_loss_in_lock_step(adapt_cfg_json: str, tmp_path: Any) -> None:
    """The planner lost at 15 s for 20 s (what its restart costs at speed-up 5) while the
    20 ft/s goto it sent ends at 400 ft (≈ 29.5 s): with no next task the set point does
    not fly on at 20 ft/s past the next waypoint (500 ft) — whose path would turn it
    round at speed, 20 → −11.5 ft/s in one step, and the vehicle crashed — but brakes to a
    hover after 0.5 s idle, and the resumed planner's next task goes on from there. The
    set point's velocity never steps (≤ 0.2 ft/s per 20 ms step: 10 ft/s², above the
    section's 3 and the braking's 6), and the flight stays within 10 ft of its path."""
    for fault in ("kill", "pause"):
        d = tmp_path / fault
        d.mkdir()
        r = fly_lock_step(adapt_cfg_json, fault, lost_from_s=FAULT_AT_S, lost_s=20.0, floor_s=0.5,
                          proc="high_level", state_dir=d)
        ev = r["events"]
        assert any(m.startswith("no task for 0.50 s with the set point at 20.0 ft/s: braking") for m in ev), ev
        assert r["fault"] is None and r["done"] and r["counts"] == (4, 4, 0, 0), (fault, r["fault"], r["counts"])
        assert r["min_altitude_ft"] > 0.0
        assert float(np.max(r["distance_ft"])) <= MAX_PATH_DISTANCE_FT, (fault, float(np.max(r["distance_ft"])))
        dv = np.linalg.norm(np.diff(r["v_d"], axis=0), axis=1)
        assert float(np.max(dv)) <= 0.2, (fault, float(np.max(dv)), int(np.argmax(dv)) * 0.02)
        assert float(np.min(r["v_d"][:, 0])) > -1.0, "the set point turned round"


def test_stale_setpoint_hold_brakes_in_lock_step(adapt_cfg_json: str) -> None:
    """The mid level paused at 15 s (20 ft/s along the path) for what its 3 s pause costs
    at speed-up 5 (15 s): the controller's set point goes stale after 0.5 s and it flies
    the vehicle link's braking path to a hover at the stopping point, then the resumed mid
    level plans on from there — above ground, within 10 ft of the path, every task done,
    tilt below 15°. The former fallback, a hover where the vehicle was when the set point
    went stale (the set point's velocity stepping 20 → 0), pitches the vehicle far more —
    in a distributed flight whose processes all stalled for a second it reached the 60°
    crash limit (docs/safety.md)."""
    r = fly_lock_step(adapt_cfg_json, "pause", lost_from_s=FAULT_AT_S, lost_s=15.0, floor_s=0.5, proc="mid_level")
    ev = r["events"]
    hold = [m for m in ev if m.startswith("hover hold at (")]
    assert hold and "braking from 19." in hold[0], ev
    assert r["fault"] is None and r["done"] and r["counts"] == (4, 4, 0, 0), (r["fault"], r["counts"])
    assert r["min_altitude_ft"] > 0.0
    assert float(np.max(r["distance_ft"])) <= MAX_PATH_DISTANCE_FT, float(np.max(r["distance_ft"]))
    tilt = np.degrees(np.max(np.abs(r["x"][:, 3:5])))
    old = fly_lock_step(adapt_cfg_json, "pause", lost_from_s=FAULT_AT_S, lost_s=15.0, floor_s=0.5, proc="mid_level",
                        old_hold=True)
    tilt_old = np.degrees(np.max(np.abs(old["x"][:, 3:5])))
    print(f"\nstale set point from 20 ft/s: braking hold tilt {tilt:.1f} deg, path {np.max(r['distance_ft']):.2f} ft; "
          f"hover where it was tilt {tilt_old:.1f} deg, path {np.max(old['distance_ft']):.2f} ft, fault {old['fault']}")
    assert tilt < 15.0, tilt
    assert tilt_old > 1.5 * tilt, (tilt, tilt_old)
