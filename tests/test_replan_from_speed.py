"""Re-plans from any state (issue 12 item 4, SPEC §5), flown on the truth model: a
``replace_now`` while flying 50 ft/s into a section limited to 30 ft/s comes down at the
section's deceleration from the actual velocity — the set point's speed never steps (the
old profile stepped 50 → 30 ft/s in one 20 ms step: pitch 75°, 24 ft below the path, 5.6 s
saturated) — and the flight completes within 3 ft of its path with no saturation run over
0.5 s. The generator's own property test over random re-plans is
``trajectory/replan_tests.rs``."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from amtc import flight
from amtc.scenario import scenario_from_dict
from amtc.schema import POS, VEL

REPLAN_AT_S = 22.0
ACCEL = 4.5
PAPER = Path(flight.__file__).resolve().parents[1] / "scenario" / "builtin" / "paper.yaml"


def _scenario() -> Any:
    d = copy.deepcopy(yaml.safe_load(PAPER.read_text(encoding="utf-8")))
    d["name"] = "replan-from-speed"
    lim = {"max_speed_ft_s": 55, "max_accel_ft_s2": ACCEL, "max_climb_ft_s": 5}
    d["sections"] = [{"limits": lim, "commands": [
        {"hover": {"duration_s": 5}}, {"goto": {"position_ned_ft": [3000, 0, -50], "speed_ft_s": 50}}]}]
    d["events"] = [{"at_s": REPLAN_AT_S, "replan": {"how": "replace_now", "sections": [
        {"limits": {**lim, "max_speed_ft_s": 30},
         "commands": [{"goto_hover": {"position_ned_ft": [3600, 0, -50], "speed_ft_s": 30, "hover_s": 5}}]}]}}]
    return scenario_from_dict(d, source_name="replan-from-speed.yaml")


@pytest.mark.parametrize("controller", ["amtc", "gain-scheduled"])
def test_replace_now_from_50_into_a_30_ft_s_section(controller: str) -> None:
    res = flight.fly(_scenario(), controller=controller, report=False)
    s, log = res.summary, res.log
    assert log is not None
    k = int(np.searchsorted(log.t_s, REPLAN_AT_S))
    v = np.linalg.norm(log.x[:, VEL], axis=1)
    vd = np.linalg.norm(log.x_d[:, VEL], axis=1)
    assert v[k] > 48.0, v[k]  # flying 50 ft/s when the re-plan comes
    # The set point's speed never steps: at most the section's deceleration per step
    # (dt 0.02 s: a step 50 → 30 ft/s would be 20 ft/s; the section allows 0.09 ft/s).
    dv = np.abs(np.diff(vd))
    assert dv.max() <= ACCEL * 0.02 * (1.0 + 1e-6) + 1e-9, dv.max()
    # It slows to the new limit and completes the new plan.
    later = log.t_s > REPLAN_AT_S + (50.0 - 30.0) / ACCEL + 3.0  # the jerk-limited tail
    assert np.max(vd[later]) <= 30.0 + 1e-6
    assert s["completed"], s.get("reason")
    assert s["position_error_ft"]["max"] <= 3.0, s["position_error_ft"]
    assert s["longest_saturation_s"] <= 0.5, s["longest_saturation_s"]
    assert np.linalg.norm(log.x[-1, POS] - np.array([3600.0, 0.0, -50.0])) < 3.0
