"""Tracking that earns the architecture (issue 11): feed-forward from the trajectory,
integral action, continuous blends, the adaptation's terminal cost and bounded residual,
and the fair metrics — each figure against the alternative that must fail it.

Flights are memoized per (scenario, controller, seed, tracking/adaptation override) so the
tests share them; all fly the ``paper`` design (the three scenarios share the designed
vehicle, the control period and the modes).
"""

from __future__ import annotations

from functools import cache, lru_cache
from typing import Any

import numpy as np
import pytest
from amtc import flight
from amtc.flight.metrics import FlightLog, smoothness, summarize, transitions
from amtc.scenario import Scenario, load_scenario

SEEDS = (1, 2, 3, 4, 5)

#: Everything issue 11 adds switched off: the flights as before it (golden-flight numerics).
BEFORE = {"tracking": {"jerk_window_s": 0.0, "attitude_feedforward": False, "blend_edge_band": 0.0,
                       "integral_action": False, "input_feedforward": False}}
#: Everything on except the input feed-forward (the state before it, on the truth model).
NO_INPUT_FF = {"tracking": {"input_feedforward": False}}
#: The paper's pure blend, S(k+N) = 0 and the APM's Δf* alone, everything else on.
PAPER_BLEND = {"adaptation": {"terminal_cost": False, "residual_rho": 0.0, "disturbance_beta": 0.0}}
#: The LQ model without the disturbance estimate (Δf* of the APM alone), everything else on.
NO_DISTURBANCE = {"adaptation": {"disturbance_beta": 0.0}}


@lru_cache(maxsize=1)
def _design() -> flight.Design:
    return flight.design_for(load_scenario("paper"))


def _scenario(name: str, override: tuple[tuple[str, tuple[tuple[str, Any], ...]], ...]) -> Scenario:
    sc = load_scenario(name)
    for block, fields in override:
        sc = sc.model_copy(update={block: getattr(sc, block).model_copy(update=dict(fields))})
    return sc


def _key(override: dict[str, dict[str, Any]] | None) -> tuple[tuple[str, tuple[tuple[str, Any], ...]], ...]:
    return tuple((b, tuple(sorted(f.items()))) for b, f in sorted((override or {}).items()))


@cache
def _fly(name: str, controller: str, seed: int, override: tuple[tuple[str, tuple[tuple[str, Any], ...]], ...] = ()) -> dict[str, Any]:
    res = flight.fly(_scenario(name, override), controller=controller, seed=seed, report=False,
                     design_result=_design())
    return res.summary


def fly(name: str, controller: str, seed: int = 1, override: dict[str, dict[str, Any]] | None = None) -> dict[str, Any]:
    return _fly(name, controller, seed, _key(override))


def _commanded_step(s: dict[str, Any]) -> float:
    return float(s["control"]["commanded"]["max_step_any"])


# ---------------------------------------------------------------- metrics


def _log(u: np.ndarray, u_cmd: np.ndarray, mode: list[str]) -> FlightLog:
    n = u.shape[0]
    x = np.zeros((n, 13))
    x_d = np.zeros((n, 13))
    x_d[:, 0] = np.arange(n) * 0.1  # a growing along-track error
    return FlightLog(t_s=np.arange(n) * 0.02, x=x, x_d=x_d, u=u, mode=np.array(mode), task_id=np.zeros(n, int),
                     alpha=np.full(n, np.nan), saturated=np.zeros((n, 5), bool), u_cmd=u_cmd,
                     u_min=np.array([0.0, -0.1, -0.2, -0.2, -0.3]), u_max=np.array([1.0, 0.2, 0.2, 0.2, 0.3]))


def test_smoothness_on_commanded_and_applied_positions() -> None:
    n = 50
    u_cmd = np.zeros((n, 5))
    u_cmd[25:, 4] = 0.3  # a commanded pedal step of half its range
    u = np.zeros((n, 5))
    u[25:, 4] = np.minimum(0.3, 0.06 * np.arange(1, n - 24))  # the rate limit spreads it
    log = _log(u, u_cmd, ["hover"] * n)
    s = summarize(log, scenario="t", controller="c", tasks={"total": 0, "succeeded": 0, "failed": 0},
                  completed=True, wall_time_s=1.0)
    cmd, app = s["control"]["commanded"], s["control"]["applied"]
    assert cmd["max_step"][4] == pytest.approx(0.5) and cmd["max_step_any"] == pytest.approx(0.5)
    assert app["max_step"][4] == pytest.approx(0.1)  # the applied step sees the rate limit only
    assert cmd["total_variation"][4] == pytest.approx(0.5) == app["total_variation"][4]
    assert cmd["max_step"][:4] == [0.0] * 4
    assert smoothness(None, None)["max_step_any"] is None


def test_transition_rms_per_passage() -> None:
    n = 40
    modes = ["hover"] * 10 + ["hover~fwd20"] * 10 + ["fwd20"] * 5 + ["hover~fwd20"] * 15
    log = _log(np.zeros((n, 5)), np.zeros((n, 5)), modes)
    tr = transitions(log)
    assert [t["label"] for t in tr] == ["hover~fwd20", "hover~fwd20"]
    e = np.arange(n) * 0.1
    assert tr[0]["position_error_rms_ft"] == pytest.approx(float(np.sqrt(np.mean(e[10:20] ** 2))))
    assert tr[1]["position_error_max_ft"] == pytest.approx(e[-1])
    assert tr[1]["start_s"] == pytest.approx(25 * 0.02)


# ---------------------------------------------------------------- paper


def test_paper_tracking_with_feedforward_and_the_alternative_fails() -> None:
    # On the truth model (issue 10: flapping, bar, servos, delay; attitude loops cross over
    # at 4-5 rad/s for 45 deg of margin) feed-forward and integral action take the paper
    # mission from 2.48 to 0.12 ft RMS (max 6.9 -> 0.53 ft).
    amtc = fly("paper", "amtc")
    pe = amtc["position_error_ft"]
    assert pe["rms"] <= 0.4 and pe["max"] <= 1.25, pe
    # the same mission without feed-forward, integral action and blend shaping misses both
    before = fly("paper", "amtc", override=BEFORE)["position_error_ft"]
    assert before["rms"] > 1.0 and before["max"] > 1.25, before


def test_paper_tracking_meets_the_issue_11_target_on_the_truth_model() -> None:
    # The issue's bound on the truth model, reached with the input feed-forward (the design
    # model's inverse on heave, Euler accelerations and rotor speed: 0.33 -> 0.12 ft RMS).
    pe = fly("paper", "amtc")["position_error_ft"]
    assert pe["rms"] <= 0.25 and pe["max"] <= 1.2, pe
    # the alternatives miss it: amtc without the input feed-forward (everything else on),
    # and the hover design everywhere (with the same feed-forward)
    no_ff = fly("paper", "amtc", override=NO_INPUT_FF)["position_error_ft"]
    assert no_ff["rms"] > 0.25, no_ff
    hover = fly("paper", "hover-lqr")["position_error_ft"]
    assert hover["rms"] > 0.25, hover


def test_paper_commanded_steps_against_switched_and_gain_scheduled() -> None:
    amtc = _commanded_step(fly("paper", "amtc"))
    switched = _commanded_step(fly("paper", "switched"))
    gs = _commanded_step(fly("paper", "gain-scheduled"))
    assert amtc <= 0.3 * switched, (amtc, switched)
    assert amtc <= gs + 0.005, (amtc, gs)
    # before: α stepped at the region edges (no shaping): amtc's commanded step was far
    # above gain scheduling's, so the second bound can fail
    b_amtc = _commanded_step(fly("paper", "amtc", override=BEFORE))
    b_gs = _commanded_step(fly("paper", "gain-scheduled", override=BEFORE))
    assert b_amtc > b_gs + 0.005, (b_amtc, b_gs)


# ---------------------------------------------------------------- paper-disturbed


def _ratio_on_off(override: dict[str, dict[str, Any]] | None = None) -> np.ndarray:
    on = [fly("paper-disturbed", "amtc", s, override)["transition_region_rms_ft"] for s in SEEDS]
    off = [fly("paper-disturbed", "amtc:no-adapt", s, override)["transition_region_rms_ft"] for s in SEEDS]
    return np.asarray(on) / np.asarray(off)


def test_paper_disturbed_adaptation_helps_in_the_transitions() -> None:
    r = _ratio_on_off()
    print("paper-disturbed transition RMS on/off per seed:", np.round(r, 3), "mean", round(float(r.mean()), 3))
    # with the disturbance estimate in the LQ model: 0.738 0.619 0.804 0.549 0.707, mean 0.683
    assert r.mean() <= 0.8 and r.max() <= 1.0, r
    # without it (everything else on) seed 5 is worse with the adaptation than without and
    # the mean misses (0.779 0.697 0.995 0.699 1.014, mean 0.837): the bound fails
    r1 = _ratio_on_off(NO_DISTURBANCE)
    print("no disturbance estimate:", np.round(r1, 3), "mean", round(float(r1.mean()), 3))
    assert not (r1.mean() <= 0.8 and r1.max() <= 1.0), r1
    # the paper's pure blend with S(k+N) = 0 (same integral action) misses the mean bound
    r0 = _ratio_on_off(PAPER_BLEND)
    print("pure blend, no terminal cost:", np.round(r0, 3), "mean", round(float(r0.mean()), 3))
    assert r0.mean() > 0.8, r0


# ---------------------------------------------------------------- envelope


def _envelope_bound_holds(amtc: np.ndarray, gs: np.ndarray) -> bool:
    return bool(np.all(amtc < gs) and amtc.mean() <= 0.9 * gs.mean())


def test_envelope_amtc_beats_gain_scheduling_in_the_transitions() -> None:
    gs = np.asarray([fly("envelope", "gain-scheduled", s)["transition_region_rms_ft"] for s in SEEDS])
    amtc = np.asarray([fly("envelope", "amtc", s)["transition_region_rms_ft"] for s in SEEDS])
    print("envelope transition RMS amtc", np.round(amtc, 3), "gain-scheduled", np.round(gs, 3),
          "ratio", np.round(amtc / gs, 3), "mean ratio", round(float(amtc.mean() / gs.mean()), 3))
    # amtc 0.833 0.373 0.435 0.445 0.442 against 0.880 0.667 0.680 0.755 0.697 (0.69x on the mean)
    assert np.all(amtc < gs), (amtc, gs)
    assert amtc.mean() <= 0.9 * gs.mean(), (amtc.mean(), gs.mean())
    # the same controller with the adaptation off fails the bound (0.759 mean, 1.03x)
    off = np.asarray([fly("envelope", "amtc:no-adapt", s)["transition_region_rms_ft"] for s in SEEDS])
    print("amtc:no-adapt", np.round(off, 3))
    assert not _envelope_bound_holds(off, gs), off
    # and so does the adaptation with the N = 20 horizon (seed 1 1.004x gain scheduling's)
    n20 = np.asarray([fly("envelope", "amtc", s, {"adaptation": {"horizon": 20}})["transition_region_rms_ft"]
                      for s in SEEDS])
    print("N = 20", np.round(n20, 3))
    assert not _envelope_bound_holds(n20, gs), n20


# ---------------------------------------------------------------- every scenario, every controller


@pytest.mark.parametrize("name", ["hover-short", "paper", "paper-disturbed", "envelope"])
@pytest.mark.parametrize("controller", ["amtc", "switched", "gain-scheduled", "hover-lqr"])
def test_every_builtin_scenario_completes_with_every_controller(name: str, controller: str) -> None:
    s = fly(name, controller)
    assert s["completed"], (name, controller, s.get("fault"))
    assert not s["geofence_violated"]
    assert s["tasks"]["failed"] == 0, s["tasks"]
