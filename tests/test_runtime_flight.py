"""The flight graph as a whole: snapshot/restore reproduces the rest of a run bit for bit,
and the log's structure matches the scheduler's rates (SPEC §8)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from amtc import _core
from amtc.flight import design_for, sim_config
from amtc.scenario import load_scenario


@pytest.fixture(scope="module")
def hover_short_config() -> str:
    sc = load_scenario("hover-short")
    cfg = sim_config(sc, design_for(sc), controller="switched", seed=7)
    cfg["wind"]["turbulence_intensity_ft_s"] = 3.0  # exercise the random generator too
    return json.dumps(cfg)


def _run_to_end(sim: _core.Simulation) -> None:
    t = sim.time_s
    while not sim.advance_to(t + 5.0):
        t += 5.0


def test_snapshot_restore_reproduces_the_rest_of_the_run(hover_short_config: str) -> None:
    sim = _core.Simulation(hover_short_config)
    sim.advance_to(23.7)
    snap = sim.snapshot()
    n_before = sim.log().shape[0]
    _run_to_end(sim)
    first = sim.log().copy()
    events_first = sim.events()
    sim.restore(snap)
    assert sim.log().shape[0] == n_before
    _run_to_end(sim)
    second = sim.log()
    assert first.shape == second.shape
    assert first.tobytes() == second.tobytes()  # bit for bit, NaN alpha included
    assert sim.events() == events_first


def test_uninterrupted_run_equals_snapshotted_run(hover_short_config: str) -> None:
    a = _core.Simulation(hover_short_config)
    _run_to_end(a)
    b = _core.Simulation(hover_short_config)
    b.advance_to(11.0)
    snap = b.snapshot()
    b.advance_to(30.0)  # wander off, then go back
    b.restore(snap)
    _run_to_end(b)
    assert a.log().tobytes() == b.log().tobytes()


def test_log_is_at_control_rate_and_time_is_exact(hover_short_config: str) -> None:
    sim = _core.Simulation(hover_short_config)
    _run_to_end(sim)
    log = sim.log()
    dt = json.loads(hover_short_config)["dt_s"]
    k = np.arange(log.shape[0])
    # Times are tick × base step, computed as products: no drift over the flight.
    np.testing.assert_allclose(log[:, 0], k * dt, rtol=0, atol=1e-9)
    # The set point (x_d, a 50 Hz output) and the state change between rows.
    assert np.all(np.isfinite(log[:, 1:32]))
    assert sim.mission_done()


def test_controller_swap_event_happens_at_the_next_task_boundary(short_design) -> None:
    from amtc import flight
    from amtc.scenario import scenario_from_dict

    data = load_scenario("hover-short").model_dump(mode="json", exclude_none=True)
    data["controller"] = "switched"
    data["events"] = [{"at_s": 5.0, "controller": "hover-lqr"}]
    sc = scenario_from_dict(data, source_name="swap.yaml")
    r = flight.fly(sc, design_result=short_design, report=False)
    assert r.summary["completed"]
    req = [e for e in r.events if "requested" in e["detail"]]
    done = [e for e in r.events if "swapped to hover-lqr" in e["detail"]]
    assert len(req) == 1 and req[0]["t_s"] == pytest.approx(5.0, abs=0.021)
    assert len(done) == 1
    # The swap waits for the boundary: the first task (a 20 s hover) ends after 5 s.
    starts = [e["t_s"] for e in r.events if e["detail"].startswith("task ") and e["detail"].endswith(" started")]
    t_swap = done[0]["t_s"]
    assert any(abs(t_swap - s) <= 0.05 for s in starts[1:]), (t_swap, starts)
    # Before the swap the switched controller ran the forward modes; after it, hover-lqr
    # reports the hover mode only.
    after = r.log.mode[r.log.t_s > t_swap + 0.05]
    assert set(after) == {"hover"}
    before = r.log.mode[r.log.t_s < t_swap]
    assert before[0] == "hover"
    # Bumpless: no actuator jumps more than the ordinary flight does at the swap.
    k = int(np.searchsorted(r.log.t_s, t_swap))
    du = np.abs(np.diff(r.log.u[k - 5 : k + 5], axis=0)) / (r.log.u_max - r.log.u_min)
    assert du.max() < 0.05


def test_unknown_controller_in_a_swap_event_is_rejected(short_design) -> None:
    from amtc.scenario import ScenarioError, scenario_from_dict

    data = load_scenario("hover-short").model_dump(mode="json", exclude_none=True)
    data["events"] = [{"at_s": 5.0, "controller": "pid"}]
    with pytest.raises(ScenarioError, match=r"events\[0\]\.controller"):
        scenario_from_dict(data, source_name="swap.yaml")
