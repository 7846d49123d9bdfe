"""Adaptive mode transition control in flight (SPEC §7, issue 5): the adaptation box in the
graph, its switches, its freeze guard, what it buys under disturbances, design files with
active plant models."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from amtc import _core, flight
from amtc.design import file as designfile
from amtc.errors import ConfigError
from amtc.scenario import load_scenario, parse_scenario

PAPER_YAML = Path(flight.__file__).parent.parent / "scenario" / "builtin" / "paper.yaml"
SEEDS = 5


@pytest.fixture(scope="module")
def paper_design() -> flight.Design:
    return flight.get_design(load_scenario("paper"))


def _paper_with(extra: str) -> object:
    return parse_scenario(PAPER_YAML.read_text() + "\n" + extra, source_name="paper+test")


def test_paper_with_adaptation_keeps_part1_accuracy(paper_design: flight.Design) -> None:
    res = flight.fly("paper", design_result=paper_design, report=False)
    s = res.summary
    assert s["completed"]
    # Truth model (issue 10): attitude loops at 4–5 rad/s for ≥ 45° of phase margin through
    # delay, servos and flapping (9–13 rad/s before), so about twice part 1's 1.5 / 4 ft.
    assert s["position_error_ft"]["rms"] <= 3.0 and s["position_error_ft"]["max"] <= 8.0
    assert s["longest_saturation_s"] <= flight.SUSTAINED_SATURATION_S
    ad = s["adaptation"]
    assert ad["control"] and ad["plant"]
    assert ad["acm_updates"] > 100 and ad["apm_updates"] > 100 and ad["frozen_events"] == 0
    # apm_error is finite exactly inside the adapted transitions, and small there (calm air,
    # the design vehicle): the running relative one-step error stays under 0.2.
    inside = res.log.in_transition()
    assert np.all(np.isnan(res.log.apm_error[~inside]))
    assert np.all(np.isfinite(res.log.apm_error[inside][1:]))
    assert np.nanmax(res.log.apm_error) < 0.2
    tr = s["transition_position_error_ft"]
    assert tr["rms"] is not None and tr["rms"] <= tr["max"] <= s["position_error_ft"]["max"]


def test_disturbed_adaptation_never_worse_than_5_percent(capsys: pytest.CaptureFixture[str]) -> None:
    sc = load_scenario("paper-disturbed")
    dsg = flight.get_design(sc)
    base = int(sc.wind.turbulence.seed)
    ratios = []
    for k in range(SEEDS):
        on = flight.fly(sc, design_result=dsg, seed=base + k, report=False).summary
        off = flight.fly(sc, design_result=dsg, seed=base + k, controller="amtc:no-adapt", report=False).summary
        assert on["completed"] and off["completed"]
        assert off["adaptation"]["acm_updates"] == 0 and on["adaptation"]["acm_updates"] > 100
        ratios.append(on["transition_position_error_ft"]["rms"] / off["transition_position_error_ft"]["rms"])
    with capsys.disabled():
        print(f"\npaper-disturbed transition RMS on/off per seed: {[round(r, 4) for r in ratios]}, "
              f"mean {np.mean(ratios):.4f}")
    assert max(ratios) <= 1.05


def test_switch_off_and_on_mid_flight_is_logged(paper_design: flight.Design) -> None:
    sc = _paper_with("events:\n  - at_s: 20\n    adaptation: {control: false, plant: false}\n"
                     "  - at_s: 60\n    adaptation: {control: true}\n")
    res = flight.fly(sc, design_result=paper_design, report=False)
    assert res.completed
    sw = [e for e in res.events if e["source"] == "adaptation" and e["detail"].startswith("adaptation: control")]
    assert [(round(e["t_s"], 2), e["detail"]) for e in sw] == [
        (20.0, "adaptation: control off, plant off"),
        (60.0, "adaptation: control on, plant off"),
    ]
    ad = res.summary["adaptation"]
    assert ad["control"] and not ad["plant"]
    # Off from 20 s: the first transition (hover~fwd20 after the 15 s hover) gets fewer
    # updates than in the flight that keeps adaptation on, later transitions still adapt.
    full = flight.fly("paper", design_result=paper_design, report=False).summary["adaptation"]
    assert 0 < ad["acm_updates"] < full["acm_updates"]
    assert ad["apm_updates"] == 0 or ad["apm_updates"] < full["apm_updates"]


def test_frozen_adaptation_flies_on_last_good_acm(paper_design: flight.Design) -> None:
    # A prediction-error bound no model meets: the guard freezes each transition's
    # adaptation once the APM has its minimum samples.
    # (no blend shaping at the edges: the logged α is then the frozen ACM's own)
    sc = _paper_with("adaptation: {max_prediction_error: 1.0e-9}\ntracking: {blend_edge_band: 0.0}\n")
    cfg = flight.sim_config(sc, paper_design, controller="amtc", seed=None)
    sim = _core.Simulation(json.dumps(cfg, allow_nan=False))
    labels = sim.mode_labels()
    t = 0.0
    frozen_acm = None
    while frozen_acm is None:
        assert not sim.advance_to(t := t + 0.02), "flight ended before any freeze"
        c = sim.adaptation_counts()
        if c["frozen_events"] >= 1:
            frozen_acm = sim.adaptation_acm(0, 1)
            t_freeze = sim.time_s
    assert c["acm_updates"] > 0  # it adapted before the guard acted
    while not sim.advance_to(t := t + 5.0):
        pass
    log = np.asarray(sim.log())
    codes = log[:, 32].astype(int)
    trans = labels.index("hover~fwd20")
    k0 = int(np.searchsorted(log[:, 0], t_freeze + 0.05))  # after the last update reached the controller
    k1 = k0
    while codes[k1] == trans:
        k1 += 1
    assert k1 - k0 > 20, "the freeze should leave a stretch of the transition to fly"
    expect = np.array([_core.acm_alpha(frozen_acm, log[k, 1:14]) for k in range(k0, k1)])
    np.testing.assert_allclose(log[k0:k1, 33], expect, rtol=0, atol=1e-12)
    frozen = [e for e in sim.events() if "frozen:" in e[3]]
    assert frozen and "PredictionError" in frozen[0][3]
    assert sim.mission_done() and sim.fault() is None
    assert sim.counts()["failed"] == 0


def test_design_file_with_apms_round_trips(tmp_path: Path, paper_design: flight.Design) -> None:
    assert all(t["apm"] is not None for t in paper_design.transitions)
    p = designfile.save(tmp_path / "paper.design.json", paper_design.to_dict())
    back = flight.Design.from_dict(designfile.load(p), source=str(p))
    assert back.transitions == paper_design.transitions
    cfg = flight.sim_config(load_scenario("paper"), back, controller="amtc", seed=None)
    sim = _core.Simulation(json.dumps(cfg, allow_nan=False))
    assert sim.adaptation_counts() == {"control": True, "plant": True, "acm_updates": 0, "apm_updates": 0,
                                       "frozen_events": 0,
                                       "residual": {"max_normalized": 0.0, "rms_normalized": 0.0}}
    # Without the APM (a design made before issue 5) the flight has no adaptation box.
    old = [{k: v for k, v in t.items() if k != "apm"} for t in paper_design.transitions]
    d2 = flight.Design(modes=back.modes, schedule=back.schedule, transitions=old, dt_s=back.dt_s,
                       fingerprint=back.fingerprint)
    cfg2 = flight.sim_config(load_scenario("paper"), d2, controller="amtc", seed=None)
    assert _core.Simulation(json.dumps(cfg2, allow_nan=False)).adaptation_counts() is None


def test_apm_predicts_transition_increments(paper_design: flight.Design) -> None:
    heli = flight.vehicle_for(load_scenario("paper"))
    by = {m["name"]: m for m in paper_design.modes}
    for t in paper_design.transitions:
        a, b = (by[n] for n in t["modes"])
        f = lambda m, k: np.asarray(m[k], dtype=float)  # noqa: E731
        err = _core.apm_relative_error(json.dumps(t["apm"]), heli, f(a, "x_trim"), f(a, "u_trim"),
                                       f(b, "x_trim"), f(b, "u_trim"), 0.02)
        assert err < 0.1, (t["modes"], err)


def test_adaptation_keys_and_controller_suffixes() -> None:
    with pytest.raises(ConfigError, match="adaptation"):
        _paper_with("adaptation: {control: true, bogus: 1}\n")
    assert flight.parse_controller("amtc:no-adapt") == ("amtc", False, False)
    assert flight.parse_controller("amtc:no-plant-adapt") == ("amtc", None, False)
    with pytest.raises(ConfigError, match="suffix"):
        flight.parse_controller("switched:no-adapt")
