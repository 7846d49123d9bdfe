"""Restarts that resume (issue 12 item 3): the planner and the adaptation keep their state
in the run directory (``<component>.state.json``, the core's ``flight::persist``) and a
restarted process resumes from it.

Two distributed flights at speed-up 5, each with one process killed mid-flight and
restarted by the supervisor: the planner during the goto of ``hover-short`` (the restarted
one must go on with that task — without its state file it starts the mission again from
task 0 and the set point jumps back to the start), and the adaptation between its two
passes through hover~fwd20 (the restarted one must fly on with the ACM it had adapted, not
the design's). Criteria are in simulated time and on the log; wall-clock time only bounds
the runs (the supervisor's limit).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from amtc import _core, flight
from amtc.distributed import Kill, fly_distributed
from amtc.scenario import parse_scenario

SPEED_UP = 5.0
DT = 0.02

#: ``hover-short`` with ``amtc`` and a long 20 ft/s leg: through hover~fwd20 at ≈ 7–10 s
#: (accelerating) and again ≈ 15 s before the end (slowing down), ≈ 60 s of flight. The
#: adaptation is killed between the passes, with room for its restart before the second.
ADAPT_LONG = """\
name: adapt-long
description: "hover, 700 ft at 20 ft/s and back to a hover, with adaptation"
vehicle: rmax
dt_s: 0.02
duration_limit_s: 150
controller: amtc
seed: 1
start: {position_ned_ft: [0, 0, -50], heading_deg: 0, speed_ft_s: 0}
geofence: {radius_ft: 2000, min_altitude_ft: 10, max_altitude_ft: 200}
modes: default
failure_policy: continue
sections:
  - limits: {max_speed_ft_s: 25, max_accel_ft_s2: 3}
    commands:
      - hover: {duration_s: 5}
      - goto: {position_ned_ft: [700, 0, -50], speed_ft_s: 20}
      - goto_hover: {position_ned_ft: [800, 0, -50], speed_ft_s: 10, hover_s: 5}
"""
ADAPT_KILL_AT_S = 20.0
#: ``hover-short`` with a long goto (≈ 80 s at 10 ft/s): the planner is killed early in it
#: and its restart (≈ 15 s of simulated time at speed-up 5 on a loaded machine, most of it
#: the new process's start-up) comes while the goto still flies. A planner that starts
#: again sends the 5 s hover at the start position (task 0): the set point jumps back.
PLANNER_LONG = """\
name: planner-long
description: "5 s hover, 800 ft at 10 ft/s, stop and hover"
vehicle: rmax
dt_s: 0.02
duration_limit_s: 200
controller: switched
seed: 1
start: {position_ned_ft: [0, 0, -50], heading_deg: 0, speed_ft_s: 0}
geofence: {radius_ft: 2000, min_altitude_ft: 10, max_altitude_ft: 200}
modes: default
failure_policy: continue
sections:
  - limits: {max_speed_ft_s: 15, max_accel_ft_s2: 3}
    commands:
      - hover: {duration_s: 5}
      - goto: {position_ned_ft: [800, 0, -50], speed_ft_s: 10}
      - goto_hover: {position_ned_ft: [850, 0, -50], speed_ft_s: 10, hover_s: 5}
"""
PLANNER_KILL_AT_S = 15.0


def _kinds(events: list[dict[str, Any]], needle: str) -> list[dict[str, Any]]:
    return [e for e in events if needle in e["detail"]]


def _record(work: Path, component: str, incarnation: int) -> dict[str, Any]:
    rec: dict[str, Any] = json.loads((work / f"{component}-{incarnation}.json").read_text(encoding="utf-8"))
    return rec


def _flat(acm: dict[str, list[float]]) -> np.ndarray:
    return np.concatenate([np.asarray(acm[k], dtype=float) for k in sorted(acm)])


def test_a_restarted_planner_resumes_the_current_task_and_the_set_point_does_not_jump(
        tmp_path: Path, short_design: flight.Design) -> None:
    sc = parse_scenario(PLANNER_LONG, source_name="planner-long")
    res = fly_distributed(sc, design_result=short_design, out_dir=tmp_path, speed_up=SPEED_UP,
                          kills=[Kill("high_level", PLANNER_KILL_AT_S)])
    s, ev, log = res.summary, res.events, res.log
    assert s["completed"], s
    assert s["distributed"]["restarts"]["high_level"] == 1
    # It resumed the goto it was killed in (task 1: the hover was task 0), while it flew.
    resumed = _kinds(ev, "resumed the mission")
    assert resumed and "task 1 in progress" in resumed[0]["detail"], [e["detail"] for e in ev]
    t_resume = resumed[0]["t_s"]
    ended = _kinds(ev, "task 1 succeeded")
    assert ended and ended[0]["t_s"] > t_resume, "the goto was still flying at the resume (else this shows nothing)"
    assert not _kinds(ev, "state file not resumed")
    # The mid level never went back: task ids only grow (a planner that starts again sends
    # task 0 after task 1).
    ids = log.task_id[log.task_id >= 0]
    assert ids.size and np.all(np.diff(ids) >= 0) and ids.max() == 3, np.unique(ids)
    # The set point does not jump: over 0.1 s windows its position moves no more than the
    # section's speed limit allows and its velocity no more than the acceleration limit
    # (2× slack for a late message held and caught up; the in-process flight's largest
    # velocity change is exactly a_max · 0.1 s; restarting the mission would jump the set
    # point back to the start).
    lim = sc.sections[0].limits
    w = 5
    dp = np.linalg.norm(log.x_d[w:, 0:3] - log.x_d[:-w, 0:3], axis=1)
    dv = np.linalg.norm(log.x_d[w:, 6:9] - log.x_d[:-w, 6:9], axis=1)
    assert dp.max() <= 2.0 * lim.max_speed_ft_s * w * DT, dp.max()
    assert dv.max() <= 2.0 * lim.max_accel_ft_s2 * w * DT, dv.max()
    # Above ground, near the path, and the mission's counts are whole.
    assert np.min(-log.x[:, 2]) > 30.0
    assert s["position_error_ft"]["max"] < 10.0, s["position_error_ft"]
    # The state file on disk is the last one written: all four tasks answered.
    st = json.loads((tmp_path / "distributed" / _core.state_file_name("high_level")).read_text(encoding="utf-8"))
    assert st["format"] == "amtc-component-state" and st["version"] == _core.STATE_FILE_VERSION
    assert st["state"]["planner"]["counts"]["succeeded"] == 4, st["state"]["planner"]["counts"]
    print(f"\nplanner restart: resumed '{resumed[0]['detail']}'; max set-point move per 0.1 s "
          f"{dp.max():.3f} ft, velocity change {dv.max():.3f} ft/s")


def test_a_restarted_adaptation_flies_on_with_the_acm_it_had_adapted(tmp_path: Path,
                                                                   short_design: flight.Design) -> None:
    sc = parse_scenario(ADAPT_LONG, source_name="adapt-long")
    cfg = flight.sim_config(sc, short_design, controller="amtc", seed=None)
    design_acm = _core.ComponentHost(json.dumps(cfg, allow_nan=False), "adaptation").acm_consequents()
    assert design_acm
    res = fly_distributed(sc, design_result=short_design, out_dir=tmp_path, speed_up=SPEED_UP,
                          kills=[Kill("adaptation", ADAPT_KILL_AT_S)])
    s, d, ev, log = res.summary, res.summary["distributed"], res.events, res.log
    assert s["completed"], s
    assert d["restarts"]["adaptation"] == 1
    work = tmp_path / "distributed"
    first, second = _record(work, "adaptation", 0), _record(work, "adaptation", 1)
    # The first pass adapted the ACM (far from the design's), and the killed process's last
    # checkpoint (between the passes: the ACM no longer changes) holds it.
    t_pass1 = first["acm_update_t_s"]
    assert len(t_pass1) > 50 and t_pass1[-1] < ADAPT_KILL_AT_S - 5.0, t_pass1[-3:]
    before = _flat(first["acm"])
    design = _flat(design_acm)
    moved = float(np.linalg.norm(before - design))
    assert moved > 1e-3 * float(np.linalg.norm(design)), moved
    # The restarted process resumed exactly that ACM (not the design's) ...
    assert _kinds(ev, "resumed the adapted models"), [e["detail"] for e in ev if e["source"] == "adaptation"]
    assert second["acm_resumed"] is not None
    resumed = _flat(second["acm_resumed"])
    assert np.array_equal(resumed, before), float(np.max(np.abs(resumed - before)))
    # ... and flew on from it: its first update in the second pass is one RLS step away from
    # the resumed ACM, much closer than the design's is.
    assert second["acm_first_sent"] is not None, "the second pass adapted"
    assert second["acm_update_t_s"][0] > ADAPT_KILL_AT_S
    step = float(np.linalg.norm(_flat(second["acm_first_sent"]) - resumed))
    assert step < 0.2 * moved, (step, moved)
    # The flight: above ground, near its path.
    assert np.min(-log.x[:, 2]) > 30.0
    assert s["position_error_ft"]["max"] < 10.0, s["position_error_ft"]
    print(f"\nadaptation restart: ACM moved {moved:.4f} from the design in the first pass, resumed bit for bit; "
          f"first update after the restart {step:.2e} from it; {len(second['acm_update_t_s'])} updates after")


@pytest.mark.parametrize("component", ["high_level", "adaptation"])
def test_a_state_file_that_does_not_fit_is_refused_naming_the_file(tmp_path: Path, short_design: flight.Design,
                                                                   component: str) -> None:
    cfg = flight.sim_config(parse_scenario(ADAPT_LONG, source_name="adapt-long"), short_design, controller="amtc",
                            seed=None)
    text = json.dumps(cfg, allow_nan=False)
    h = _core.ComponentHost(text, component)
    assert h.persists_state()
    path = tmp_path / _core.state_file_name(component)
    h.save_state(str(path), 0.0)
    body = json.loads(path.read_text(encoding="utf-8"))
    assert body["component"] == component and body["flight"] == "adapt-long"
    h2 = _core.ComponentHost(text, component)
    assert "resumed" in h2.resume_from(str(path), 0.0)
    body["version"] = 99
    path.write_text(json.dumps(body), encoding="utf-8")
    with pytest.raises(ValueError, match=r"version = 99") as e:
        h2.resume_from(str(path), 0.0)
    assert str(path) in str(e.value)
    assert not _core.ComponentHost(text, "controller").persists_state()
