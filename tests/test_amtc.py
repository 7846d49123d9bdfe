"""Adaptive mode transition control, part 1 (SPEC §6): trained active control models,
the blended controller on the paper mission, and the comparison with the classical ways."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from amtc import _core, flight
from amtc.design import file as designfile
from amtc.errors import ConfigError, InfeasibleError
from amtc.flight.compare import compare
from amtc.scenario import load_scenario, scenario_from_dict


def _mu(mode: dict[str, Any], z: np.ndarray) -> float:
    """μ = exp(−‖Σ (z − m)‖²), computed here independently of the core."""
    d = np.asarray(mode["sigma"]) * (z - np.asarray(mode["x_trim"]))
    return float(np.exp(-np.dot(d, d)))


def _modes(dsg: flight.Design) -> dict[str, dict[str, Any]]:
    return {m["name"]: m for m in dsg.modes}


def test_every_transition_has_a_trained_acm(paper_design: flight.Design) -> None:
    pairs = [t["modes"] for t in paper_design.transitions]
    assert pairs == [["hover", "fwd20"], ["fwd20", "fwd50"]]
    assert all(t["acm"] is not None for t in paper_design.transitions)


@pytest.mark.parametrize("k", [0, 1])
def test_acm_reproduces_its_targets_along_the_transition(paper_design: flight.Design, k: int) -> None:
    t = paper_design.transitions[k]
    mi, mj = (_modes(paper_design)[n] for n in t["modes"])
    acm = json.dumps(t["acm"])
    xi, xj = np.asarray(mi["x_trim"]), np.asarray(mj["x_trim"])
    errs = []
    for s in np.linspace(0.0, 1.0, 401):
        z = (1 - s) * xi + s * xj  # the hypothetical transition trajectory (heading 0)
        a, b = _mu(mi, z), _mu(mj, z)
        target = b / (a + b)  # μ_j/(μ_i+μ_j) — SPEC §9, not μ_j/(μ_j+μ_j)
        errs.append(_core.acm_alpha(acm, z) - target)
    rms = float(np.sqrt(np.mean(np.square(errs))))
    assert rms <= 0.02, rms
    # The blend really moves from mode i to mode j along the way.
    assert _core.acm_alpha(acm, xi) < 0.1 < 0.9 < _core.acm_alpha(acm, xj)


def test_acm_blend_is_convex_for_any_input(paper_design: flight.Design) -> None:
    rng = np.random.default_rng(11)
    for t in paper_design.transitions:
        acm = json.dumps(t["acm"])
        for scale in (1.0, 1e3, 1e6, 1e300):
            for _ in range(300):
                x = rng.normal(size=13) * scale
                a = _core.acm_alpha(acm, x)
                assert np.isfinite(a) and 0.0 <= a <= 1.0
        for bad in (np.nan, np.inf, -np.inf):
            x = np.zeros(13)
            x[6] = bad
            a = _core.acm_alpha(acm, x)
            assert np.isfinite(a) and 0.0 <= a <= 1.0


@pytest.fixture(scope="module")
def paper_runs(paper_design: flight.Design) -> dict[str, flight.FlightResult]:
    sc = load_scenario("paper")
    return {c: flight.fly(sc, controller=c, design_result=paper_design, report=False) for c in ("amtc", "switched", "gain-scheduled")}


def _visits(mode: np.ndarray) -> list[str]:
    seq = [mode[0]]
    for m in mode[1:]:
        if m != seq[-1]:
            seq.append(m)
    return seq


def test_amtc_flies_the_paper_mission_through_both_transitions_both_ways(paper_runs: dict[str, flight.FlightResult]) -> None:
    r = paper_runs["amtc"]
    s = r.summary
    assert s["completed"] and s["tasks"]["failed"] == 0
    assert s["tasks"]["succeeded"] == s["tasks"]["total"]
    seq = _visits(r.log.mode)
    # Each transition entered from both of its modes (accelerating and decelerating).
    for a, b in (("hover", "fwd20"), ("fwd20", "fwd50")):
        t = f"{a}~{b}"
        entries = {seq[i - 1] for i in range(1, len(seq)) if seq[i] == t}
        assert entries == {a, b}, (t, seq)
        assert s["time_in_s"][t] > 0.0
    # Truth model (issue 10): attitude loops at 4–5 rad/s for ≥ 45° of phase margin through
    # delay, servos and flapping (9–13 rad/s before), so about twice the 1.5 / 4 ft of before.
    assert s["position_error_ft"]["rms"] <= 3.0
    assert s["position_error_ft"]["max"] <= 8.0
    assert s["longest_saturation_s"] <= 1.0
    # α is defined exactly in the transitions and blends there.
    in_tr = np.array(["~" in m for m in r.log.mode])
    assert np.all(np.isfinite(r.log.alpha[in_tr])) and np.all(np.isnan(r.log.alpha[~in_tr]))
    assert np.all((r.log.alpha[in_tr] >= 0) & (r.log.alpha[in_tr] <= 1))
    assert np.ptp(r.log.alpha[in_tr]) > 0.5


def test_amtc_is_smoother_than_switching_and_as_accurate_as_gain_scheduling(paper_runs: dict[str, flight.FlightResult]) -> None:
    a, sw, gs = (paper_runs[c].summary for c in ("amtc", "switched", "gain-scheduled"))
    # Truth model (issue 10): the re-tuned, lower-gain cyclic loops halved the switched
    # controller's jump at a mode switch (0.125 → 0.062 of the range) while amtc's largest
    # step (0.04 → 0.031, set by tracking, not by the blend) barely moved: 0.6 (was 0.5).
    assert a["control"]["max_step_change_normalized"] <= 0.6 * sw["control"]["max_step_change_normalized"]
    # Input feed-forward (issue 11 on the truth model): every controller follows the attitude
    # rates now; gain scheduling, which interpolates gains and trims in the actual speed
    # everywhere, gained most (0.385 -> 0.089 ft RMS; amtc, a mode's constant trim inside a
    # mode, 0.333 -> 0.116): amtc is within 1.35x of it (was 1.10x; hover-lqr is 4.6x).
    assert a["position_error_ft"]["rms"] <= 1.35 * gs["position_error_ft"]["rms"]


def test_compare_writes_table_json_and_plot(tmp_path: Path, paper_design: flight.Design) -> None:
    path = tmp_path / "design.json"
    designfile.save(path, paper_design.to_dict())
    res = compare("hover-short", ["amtc", "switched"], seeds=2, out_dir=tmp_path, design_path=None)
    assert set(res["table"]["position error rms (ft)"]) == {"amtc", "switched"}
    assert res["seeds"] == [1, 2]
    data = json.loads((tmp_path / "compare.json").read_text())
    assert len(data["runs"]["amtc"]) == 2
    assert (tmp_path / "compare.png").stat().st_size > 10_000
    # The table is the mean of the runs.
    rms = [r["position_error_ft"]["rms"] for r in data["runs"]["switched"]]
    assert res["table"]["position error rms (ft)"]["switched"] == pytest.approx(np.mean(rms))


def test_design_file_round_trip_flies_identically(tmp_path: Path, paper_design: flight.Design) -> None:
    path = tmp_path / "paper.design.json"
    designfile.save(path, paper_design.to_dict())
    sc = load_scenario("paper")
    a = flight.fly(sc, controller="amtc", design_result=paper_design, out_dir=tmp_path / "a", report=False)
    flight.fly(sc, controller="amtc", design_path=path, out_dir=tmp_path / "b", report=False)
    assert a.summary["completed"]
    assert (tmp_path / "a" / "log.csv").read_bytes() == (tmp_path / "b" / "log.csv").read_bytes()


def test_corrupt_wrong_version_and_mismatched_design_files_are_rejected(tmp_path: Path, paper_design: flight.Design) -> None:
    path = tmp_path / "d.json"
    designfile.save(path, paper_design.to_dict())
    doc = json.loads(path.read_text())
    # Corrupt: one gain edited.
    doc["design"]["modes"][0]["k"][0][0] += 1e-3
    bad = tmp_path / "corrupt.json"
    bad.write_text(json.dumps(doc))
    with pytest.raises(ConfigError, match="checksum"):
        designfile.load(bad)
    # Truncated file.
    trunc = tmp_path / "trunc.json"
    trunc.write_text(path.read_text()[:500])
    with pytest.raises(ConfigError, match="invalid JSON"):
        designfile.load(trunc)
    # Another version.
    doc = json.loads(path.read_text())
    doc["version"] = 99
    other = tmp_path / "v99.json"
    other.write_text(json.dumps(doc))
    with pytest.raises(ConfigError, match="version = 99"):
        designfile.load(other)
    # A design made for another control period does not fit.
    data = load_scenario("paper").model_dump(mode="json", exclude_none=True)
    data["dt_s"] = 0.01
    sc = scenario_from_dict(data, source_name="dt10.yaml")
    with pytest.raises(ConfigError, match="fingerprint"):
        flight.get_design(sc, design_path=path)


def _short(**changes: Any) -> Any:
    data = load_scenario("hover-short").model_dump(mode="json", exclude_none=True)
    data.update(changes)
    return scenario_from_dict(data, source_name="custom.yaml")


def test_overlapping_mode_set_is_rejected_naming_both_modes() -> None:
    sc = _short(
        modes=[
            {"name": "hover", "speed_ft_s": 0.0, "sigma": {"vx_ft_s": 0.05}},
            {"name": "slow", "speed_ft_s": 10.0, "sigma": {"vx_ft_s": 0.05}},
        ]
    )
    with pytest.raises(ConfigError) as err:
        flight.design_for(sc)
    assert "hover" in str(err.value) and "slow" in str(err.value)


def test_mode_with_no_trim_is_rejected_naming_the_mode() -> None:
    sc = _short(modes=[{"name": "hover", "speed_ft_s": 0.0}, {"name": "dash", "speed_ft_s": 120.0}])
    with pytest.raises(InfeasibleError, match="mode dash"):
        flight.design_for(sc)


def test_cli_rejects_a_corrupt_design_file(tmp_path: Path, cli: Any) -> None:
    from amtc.cli import app

    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "amtc-design", "version": 1, "checksum": "0", "design": {}}')
    r = cli.invoke(app, ["fly", "hover-short", "--design", str(bad), "--out", str(tmp_path / "o"), "--quiet"])
    assert r.exit_code == 2
    assert "checksum" in r.output
