"""Issue 10: the truth model against the identified R-50, loop margins on it, holds."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from amtc import _core, design
from amtc.design import analysis

DATA = Path(__file__).parent / "data"
LEGACY = DATA / "rmax_issue2.toml"  # today's vehicle text before issue 10 (quasi-steady)


@pytest.fixture(scope="module")
def table():
    return {d["name"]: d for d in analysis.validate("rmax")["derivatives"]}


@pytest.fixture(scope="module")
def legacy_table():
    return {d["name"]: d for d in analysis.validate(str(LEGACY))["derivatives"]}


@pytest.mark.parametrize("name", ["L_b", "M_a", "tau_f", "tau_s", "Z_w"])
def test_hover_linearization_matches_r50_within_25_percent(table, legacy_table, name):
    assert 0.75 <= table[name]["ratio"] <= 1.25, table[name]
    # The quasi-steady model of issue 2 fails the same bound (so the bound discriminates).
    assert not (0.75 <= legacy_table[name]["ratio"] <= 1.25), legacy_table[name]


def test_yaw_damper_gives_identified_yaw_damping(table, legacy_table):
    assert 0.7 <= table["N_r"]["ratio"] <= 1.3, table["N_r"]
    assert legacy_table["N_r"]["ratio"] < 0.1  # no gyro: N_r ≈ −0.17
    # Off, the damper leaves the bare airframe's damping.
    text = design.load_vehicle("rmax").to_toml().replace("[yaw_damper]\nenabled = true", "[yaw_damper]\nenabled = false")
    off = _core.Helicopter.from_toml(text, "off.toml")
    tr = design.trim(0.0, vehicle=off)
    A, _ = design.linearize(tr.x, tr.u, vehicle=off)
    assert -0.5 < A[11, 11] < 0.0


def test_rate_damping_follows_flapping_lag(table):
    for name in ("L_p", "M_q"):
        assert 0.75 <= table[name]["ratio"] <= 1.25, table[name]


def test_coupled_roll_flap_mode_near_sqrt_lb():
    """The full linearization at hover has a roll/flap mode (the oscillatory mode faster
    than 2 rad/s with the largest roll-to-pitch-rate ratio) at |λ| within ±25 % of √L_b;
    the reduced (design) model has nothing that fast."""
    heli = design.load_vehicle("rmax")
    tr = design.trim(0.0, vehicle=heli)
    A, _ = analysis.linearize_full(tr.x, tr.u, vehicle=heli)
    lb = A[9, design.NX + analysis.IH_B1]
    w, V = np.linalg.eig(A)
    cand = [k for k in range(w.size) if w[k].imag > 0.1 and abs(w[k]) > 2.0]
    k = max(cand, key=lambda k: abs(V[9, k]) / abs(V[10, k]))
    assert abs(V[design.NX + analysis.IH_B1, k]) > abs(V[design.NX + analysis.IH_A1, k])  # lateral disc tilt
    assert 0.75 * np.sqrt(lb) <= abs(w[k]) <= 1.25 * np.sqrt(lb), (w[k], np.sqrt(lb))
    Ar, _ = design.linearize(tr.x, tr.u, vehicle=heli)
    fast = [e for e in np.linalg.eigvals(Ar) if abs(e.imag) > 0.1 and abs(e) > 0.75 * np.sqrt(lb)]
    assert not fast


def test_hover_power_bucket_trims_and_rpm_keep_the_rmax_checks():
    heli = design.load_vehicle("rmax")
    powers = []
    for v in (0.0, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0):
        tr = design.trim(v, vehicle=heli)
        assert tr.x[12] == 850.0
        powers.append(tr.power_hp)
        if v == 0.0:
            assert 12.0 <= tr.power_hp <= 19.0 and tr.throttle < 1.0
            assert tr.x[3] != 0.0 and tr.u[3] != 0.0  # roll and lateral cyclic balance the tail rotor
        if v >= 20.0:
            assert tr.x[4] < prev_theta  # noqa: F821 - nose down with speed
        prev_theta = tr.x[4]  # noqa: F841
    i = int(np.argmin(powers))
    assert 30.0 <= (0, 10, 20, 30, 40, 50, 60, 70)[i] <= 70.0
    assert powers[0] > powers[i] and powers[-1] > powers[i]


def test_trim_is_an_equilibrium_of_the_full_model():
    heli = design.load_vehicle("rmax")
    for v in (0.0, 50.0):
        tr = design.trim(v, vehicle=heli)
        xf = np.concatenate([tr.x, heli.equilibrium_hidden(tr.x, tr.u)])
        d = heli.derivatives_full(xf, tr.u)
        assert np.max(np.abs(d[6:])) < 1e-6


@pytest.mark.parametrize("speed", [0.0, 20.0, 50.0])
def test_margins_on_the_truth_model(speed):
    res = analysis.margins(speed)
    assert res["full_states"] == 24 and res["delay_periods"] >= 1
    assert res["closed_loop_stable"]
    for lp in res["loops"]:
        assert lp["gain_margin_db"] is None or lp["gain_margin_db"] >= 6.0, lp
        assert lp["phase_margin_deg"] is None or lp["phase_margin_deg"] >= 45.0, lp
    assert analysis.meets_margins(res)


def test_margins_catch_the_pre_issue_tuning():
    """The cyclic weights of before (0.05 rad) fail on the truth model: the margin check
    is not one every LQR passes."""
    R = np.diag(1.0 / np.array([0.2, 0.05, 0.05, 0.05, 0.1]) ** 2)
    res = analysis.margins(0.0, R=R)
    assert not analysis.meets_margins(res)
    worst = min(lp["phase_margin_deg"] for lp in res["loops"] if lp["phase_margin_deg"] is not None)
    assert worst < 30.0


def test_margins_match_an_independent_nyquist_evaluation():
    """The lateral-cyclic loop's phase margin against a direct evaluation of L(e^{jωT})."""
    heli = design.load_vehicle("rmax")
    loc = design.design_local_controller("h", 0.0, vehicle=heli)
    A, B = analysis.linearize_full(loc.trim.x, loc.trim.u, vehicle=heli)
    res = analysis.loop_margins(A, B, loc.K, 0.02, 1)
    Pa, Ga, Ca = analysis.loop_system(A, B, loc.K, 0.02, 1)
    i = 3
    others = [j for j in range(5) if j != i]
    Acl = Pa - Ga[:, others] @ Ca[others, :]
    w = np.linspace(0.5, 20.0, 20000)
    L = np.array([(Ca[i] @ np.linalg.solve(np.exp(1j * wk * 0.02) * np.eye(Acl.shape[0]) - Acl, Ga[:, i])) for wk in w])
    k = int(np.argmin(np.abs(np.abs(L) - 1.0)))
    pm = 180.0 + np.degrees(np.angle(L[k]))
    pm = (pm + 180.0) % 360.0 - 180.0
    assert abs(pm - res["loops"][i]["phase_margin_deg"]) < 1.0
    assert abs(w[k] - res["loops"][i]["crossover_rad_s"]) < 0.05 * w[k]


@pytest.mark.parametrize("speed", [0.0, 20.0, 50.0])
def test_every_mode_holds_on_the_truth_model(speed):
    from amtc.design import hold

    r = hold.fly_hold(speed, seconds=20.0)
    d = r.to_dict()
    assert d["final"]["position_ft"] < 0.5 and d["final"]["speed_ft_s"] < 0.2 and d["final"]["heading_deg"] < 0.5


def test_cli_margins_and_validate_json():
    from amtc.cli import app
    from typer.testing import CliRunner

    r = CliRunner().invoke(app, ["margins", "--speed", "20", "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    assert d["speed_ft_s"] == 20.0 and [lp["actuator"] for lp in d["loops"]] == list(design.INPUT_NAMES)
    assert all(set(lp) >= {"actuator", "gain_margin_db", "phase_margin_deg"} for lp in d["loops"])
    r = CliRunner().invoke(app, ["validate", "rmax", "--json"])
    assert r.exit_code == 0, r.output
    names = {x["name"] for x in json.loads(r.output)["derivatives"]}
    assert names >= {"L_b", "M_a", "L_p", "M_q", "N_r", "Z_w", "tau_f", "tau_s"}
    r = CliRunner().invoke(app, ["linearize", "--full", "--json"])
    assert r.exit_code == 0
    d = json.loads(r.output)
    assert len(d["A"]) == 24 and d["state_names"][13:15] == ["a1", "b1"]
