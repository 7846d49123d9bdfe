"""Monte-Carlo campaigns (``amtc campaign``): seed derivation, distributions, the campaign
file's checks, the statistics, and a small campaign flown on local Dask clusters of 1 and 2
workers giving the same rows as each other and as the same flights flown one by one here.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
import pytest
import yaml
from amtc.cli import app
from amtc.flight import campaign as cmod
from amtc.flight import fly, get_design
from amtc.scenario import load_scenario, scenario_from_dict
from scipy import stats as sps

#: A ~10 s flight: a hover, then 30 ft to a hover at 8 ft/s, which crosses into the
#: hover~fwd20 transition (so amtc's blend and adaptation are flown).
TINY: dict[str, Any] = {
    "name": "tiny",
    "description": "2 s hover, 30 ft to a hover at 8 ft/s",
    "vehicle": "rmax",
    "dt_s": 0.02,
    "duration_limit_s": 40.0,
    "controller": "switched",
    "start": {"position_ned_ft": [0.0, 0.0, -50.0], "heading_deg": 0.0, "speed_ft_s": 0.0},
    "geofence": {"radius_ft": 1000.0, "min_altitude_ft": 10.0, "max_altitude_ft": 200.0},
    "sections": [{
        "limits": {"max_speed_ft_s": 10.0, "max_accel_ft_s2": 3.0},
        "commands": [{"hover": {"duration_s": 2.0}},
                     {"goto_hover": {"position_ned_ft": [30.0, 0.0, -50.0], "speed_ft_s": 8.0, "hover_s": 2.0}}],
    }],
}

PARAMS: dict[str, Any] = {
    "turbulence_intensity_ft_s": {"uniform": [0.5, 4.0]},
    "payload_delta_weight_lb": {"uniform": [5.0, 20.0]},
    "payload_at_s": {"uniform": [3.0, 8.0]},
}


@pytest.fixture(scope="module")
def tiny_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("campaign")
    (d / "tiny.yaml").write_text(yaml.safe_dump(TINY))
    return d / "tiny.yaml"


def campaign_file(tmp_path: Path, scenario: Path, **over: Any) -> Path:
    body = {"scenario": str(scenario), "controllers": ["amtc", "gain-scheduled"], "seeds": 2, "seed": 7,
            "keep_worst": 1, "parameters": PARAMS, **over}
    p = tmp_path / "c.yaml"
    p.write_text(yaml.safe_dump(body))
    return p


# ---------------------------------------------------------------- seeds and draws


def camp(**params: Any) -> cmod.Campaign:
    return cmod.campaign_from_dict({"scenario": "hover-short", "controllers": ["switched"], "seeds": 5, "seed": 11,
                                    "parameters": params})


def test_each_sample_draws_from_its_own_stream_of_the_campaign_seed() -> None:
    c = camp(**PARAMS)
    a = [cmod.sample_parameters(c, k, {}) for k in range(50)]
    # Same (seed, k) → the same draw, in any order (a worker's draw is this function's).
    assert [cmod.sample_parameters(c, k, {}) for k in reversed(range(50))][::-1] == a
    seeds = [s for s, _ in a]
    assert len(set(seeds)) == 50  # every sample its own turbulence seed
    # The values are numpy's SeedSequence(seed, spawn_key=(k, 1 + index)) streams.
    i = list(cmod.PARAMETERS).index("turbulence_intensity_ft_s")
    u = np.random.default_rng(np.random.SeedSequence(11, spawn_key=(7, 1 + i))).random()
    assert a[7][1]["turbulence_intensity_ft_s"] == pytest.approx(0.5 + 3.5 * u, rel=0, abs=1e-15)
    # Another campaign seed gives other draws.
    other = cmod.campaign_from_dict({"scenario": "hover-short", "controllers": ["switched"], "seed": 12, "parameters": PARAMS})
    assert cmod.sample_parameters(other, 7, {}) != a[7]


def test_adding_a_parameter_changes_no_other_draw() -> None:
    one = camp(turbulence_intensity_ft_s={"uniform": [0.0, 5.0]})
    two = camp(turbulence_intensity_ft_s={"uniform": [0.0, 5.0]}, inertia_scale={"uniform": [0.9, 1.1]})
    for k in range(20):
        s1, v1 = cmod.sample_parameters(one, k, {})
        s2, v2 = cmod.sample_parameters(two, k, {})
        assert s1 == s2 and v1["turbulence_intensity_ft_s"] == v2["turbulence_intensity_ft_s"]
        assert set(v2) == {"turbulence_intensity_ft_s", "inertia_scale"}


def test_uniform_normal_and_choice_have_their_distributions() -> None:
    n = 2000
    c = camp(turbulence_intensity_ft_s={"uniform": [1.0, 3.0]},
             payload_delta_weight_lb={"normal": {"mean": 10.0, "std": 5.0, "min": 0.0, "max": 18.0}},
             payload_at_s={"choice": [5.0, 6.0, 9.0]})
    draws = [cmod.sample_parameters(c, k, {})[1] for k in range(n)]
    u = np.array([d["turbulence_intensity_ft_s"] for d in draws])
    assert u.min() >= 1.0 and u.max() <= 3.0
    assert sps.kstest(u, sps.uniform(loc=1.0, scale=2.0).cdf).pvalue > 1e-3
    w = np.array([d["payload_delta_weight_lb"] for d in draws])
    assert w.min() >= 0.0 and w.max() <= 18.0
    tn = sps.truncnorm((0.0 - 10.0) / 5.0, (18.0 - 10.0) / 5.0, loc=10.0, scale=5.0)
    assert sps.kstest(w, tn.cdf).pvalue > 1e-3
    # …and not an untruncated normal, nor a clipped one (atoms at the bounds).
    assert sps.kstest(w, sps.norm(loc=10.0, scale=5.0).cdf).pvalue < 1e-4
    assert np.count_nonzero(w == 18.0) == 0
    t = np.array([d["payload_at_s"] for d in draws])
    counts = [np.count_nonzero(t == v) for v in (5.0, 6.0, 9.0)]
    assert sum(counts) == n and sps.chisquare(counts).pvalue > 1e-3


def test_grids_are_crossed_and_share_the_samples() -> None:
    c = cmod.campaign_from_dict({"scenario": "hover-short", "controllers": ["switched", "hover-lqr"], "seeds": 4, "seed": 3,
                                 "parameters": {"wind_speed_ft_s": {"grid": [0.0, 10.0]},
                                                "wind_from_deg": {"grid": [0.0, 90.0, 180.0]},
                                                "turbulence_intensity_ft_s": {"uniform": [0.0, 2.0]}}})
    cases = c.grid_cases()
    assert len(cases) == 6 and {(d["wind_speed_ft_s"], d["wind_from_deg"]) for d in cases} == {
        (s, a) for s in (0.0, 10.0) for a in (0.0, 90.0, 180.0)}
    specs = cmod.plan_runs(cmod.LoadedCampaign(c, load_scenario("hover-short"), "t"))
    assert len(specs) == 6 * 4 * 2 and [s.run for s in specs] == list(range(48))
    # Sample k has the same turbulence seed and intensity in every case and for every controller.
    for k in range(4):
        mine = [s for s in specs if s.sample == k]
        assert len({s.seed for s in mine}) == 1
        assert len({s.values["turbulence_intensity_ft_s"] for s in mine}) == 1


def test_parameters_are_applied_to_the_scenario() -> None:
    from amtc.scenario import builtin_scenarios

    for name in builtin_scenarios():  # the dump round-trips to the same scenario and mission
        sc = load_scenario(name)
        again = scenario_from_dict(cmod._scenario_dump(sc), source_name="x")
        assert again.model_dump() == sc.model_dump() and again.mission_json() == sc.mission_json()
        assert [again.replan_json(i) for i, e in enumerate(sc.events) if e.replan] == [
            sc.replan_json(i) for i, e in enumerate(sc.events) if e.replan]
    sc = load_scenario("hover-short")
    base = cmod._scenario_dump(sc)
    d = cmod.apply_parameters(base, {"wind_speed_ft_s": 10.0, "wind_from_deg": 90.0, "payload_delta_weight_lb": 12.0,
                                     "payload_at_s": 30.0, "inertia_scale": 1.2, "start_offset_north_ft": 5.0,
                                     "start_offset_down_ft": -2.0, "turbulence_intensity_ft_s": 3.0})
    got = scenario_from_dict(d, source_name="x")
    # Wind from the east: the air moves west.
    assert got.wind.steady_ned_ft_s == pytest.approx((0.0, -10.0, 0.0), abs=1e-12)
    assert got.wind.turbulence.intensity_ft_s == 3.0
    assert [(e.at_s, e.payload.delta_weight_lb) for e in got.events if e.payload] == [(30.0, 12.0)]
    assert got.vehicle_mismatch is not None and got.vehicle_mismatch.inertia_scale == 1.2
    assert got.vehicle_mismatch.lift_slope_scale == 1.0
    assert got.start.position_ned_ft == (5.0, 0.0, -52.0)
    assert base == cmod._scenario_dump(sc)  # the base is not changed


# ---------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    ("over", "expect"),
    [
        ({"colour": "red"}, "c.yaml: colour = red: unknown key"),
        ({"seeds": 0}, "c.yaml: seeds = 0:"),
        ({"controllers": ["amtc", "pid"]}, "c.yaml: controllers = [amtc, pid]: [1] 'pid': not a controller"),
        ({"controllers": ["amtc", "amtc"]}, "given twice"),
        ({"parameters": {"turbulence_intensity_ft_s": {"uniform": [3.0, 1.0]}}}, "HI below LO"),
        ({"parameters": {"turbulence_intensity_ft_s": {"uniform": [0.0, 80.0]}}}, "outside [0, 50]"),
        ({"parameters": {"turbulence_intensity_ft_s": {"uniform": [0.0, float("nan")]}}}, "finite"),
        ({"parameters": {"turbulence_intensity_ft_s": {"gaussian": [0.0, 1.0]}}}, "gaussian = [0, 1]: unknown key"),
        ({"parameters": {"payload_delta_weight_lb": 10.0}}, "payload_delta_weight_lb and payload_at_s go together"),
        ({"parameters": {"wind_gust": 10.0}}, "parameters.wind_gust = 10: unknown key"),
        ({"parameters": {"start_offset_down_ft": -160.0}}, "start.position_ned_ft = [0, 0, -210]: altitude 210 ft outside the geofence"),
    ],
)
def test_bad_campaign_files_fail_naming_file_field_and_value(tmp_path: Path, tiny_file: Path, over: dict, expect: str) -> None:
    path = campaign_file(tmp_path, tiny_file, **over)
    with pytest.raises(cmod.CampaignError) as err:
        cmod.load_campaign(path)
    msg = str(err.value)
    assert expect in msg and "\n" not in msg, msg
    assert str(path) in msg


def test_bad_campaign_option_exits_2_with_one_line(cli: Any, tmp_path: Path, tiny_file: Path) -> None:
    for args, expect in (
        (["--vary", "turbulence_intensity_ft_s=uniform:0"], "--vary"),
        (["--vary", "gust=3"], "NAME=SPEC"),
        (["--controllers", "amtc,pid"], "'pid': not a controller"),
    ):
        res = cli.invoke(app, ["campaign", str(tiny_file), "--seeds", "2", "--out", str(tmp_path / "o"), *args])
        assert res.exit_code == 2, res.output
        err = res.stderr.strip()
        assert err.startswith("amtc: error: ") and "\n" not in err and expect in err, err
        assert not (tmp_path / "o").exists()  # nothing half-done


# ---------------------------------------------------------------- statistics


def rows_of(a: np.ndarray, b: np.ndarray) -> list[dict[str, Any]]:
    rows = []
    for k, (x, y) in enumerate(zip(a, b)):
        rows.append({"run": 2 * k, "case": 0, "sample": k, "controller": "A", "position_error_rms_ft": float(x), "completed": True})
        rows.append({"run": 2 * k + 1, "case": 0, "sample": k, "controller": "B", "position_error_rms_ft": float(y),
                     "completed": bool(k % 4)})
    return rows


def test_paired_statistics_detect_a_better_controller_and_not_a_tie() -> None:
    rng = np.random.default_rng(5)
    a = rng.uniform(1.0, 3.0, 30)
    better = cmod.paired_statistics(rows_of(a, 0.9 * a), "A", "B", ["position_error_rms_ft"])["figures"]["position_error_rms_ft"]
    r = better["ratio_b_over_a"]
    assert r["median"] == pytest.approx(0.9) and r["min"] == pytest.approx(0.9) and r["max"] == pytest.approx(0.9)
    assert better["fraction_b_better"] == 1.0
    assert better["wilcoxon"]["p_b_better"] < 1e-6 and better["wilcoxon"]["p_two_sided"] < 1e-5
    worse = cmod.paired_statistics(rows_of(a, 1.1 * a), "A", "B", ["position_error_rms_ft"])["figures"]["position_error_rms_ft"]
    assert worse["wilcoxon"]["p_b_better"] > 0.99 and worse["fraction_b_better"] == 0.0
    noise = a * np.exp(rng.normal(0.0, 0.05, a.size))
    tie = cmod.paired_statistics(rows_of(a, noise), "A", "B", ["position_error_rms_ft"])["figures"]["position_error_rms_ft"]
    assert tie["wilcoxon"]["p_two_sided"] > 0.01
    same = cmod.paired_statistics(rows_of(a, a), "A", "B", ["position_error_rms_ft"])["figures"]["position_error_rms_ft"]
    assert same["wilcoxon"] is None and same["ratio_b_over_a"]["median"] == 1.0


def test_figure_statistics_match_numpy_and_pick_the_worst() -> None:
    rng = np.random.default_rng(2)
    a, b = rng.gamma(2.0, 1.0, 40), rng.gamma(2.0, 1.0, 40)
    rows = rows_of(a, b)
    s = cmod.controller_statistics(rows, ["A", "B"])
    e = s["B"]["position_error_rms_ft"]
    assert e["n"] == 40 and e["mean"] == pytest.approx(np.mean(b)) and e["std"] == pytest.approx(np.std(b, ddof=1))
    assert e["p95"] == pytest.approx(np.percentile(b, 95)) and e["worst"] == pytest.approx(b.max())
    assert rows[e["worst_run"]]["position_error_rms_ft"] == b.max()
    c = s["B"]["completed"]  # higher is better: the worst is a failure
    assert c["worst"] == 0.0 and c["mean"] == pytest.approx(0.75) and rows[c["worst_run"]]["completed"] is False


def test_flatten_summary_names() -> None:
    s = {"completed": True, "position_error_ft": {"rms": 1.0, "max": 2.0}, "speed_error_ft_s": {"rms": 0.5, "max": 1.0},
         "time_in_s": {"hover": 3.0, "hover~fwd20": 1.0}, "control": {"max_step_change": [1, 2, 3, 4, 5]},
         "transition_position_error_ft": {"rms": None, "max": None}, "wall_time_s": 3.0,
         "adaptation": {"frozen_reasons": ["x"], "acm_updates": 4}}
    f = cmod.flatten_summary(s)
    assert f == {"completed": True, "position_error_rms_ft": 1.0, "position_error_max_ft": 2.0, "speed_error_rms_ft_s": 0.5,
                 "speed_error_max_ft_s": 1.0, "time_in_hover_s": 3.0, "time_in_hover_to_fwd20_s": 1.0,
                 "control_max_step_change_throttle": 1, "control_max_step_change_collective_rad": 2,
                 "control_max_step_change_lon_cyclic_rad": 3, "control_max_step_change_lat_cyclic_rad": 4,
                 "control_max_step_change_pedal_rad": 5, "transition_position_error_rms_ft": None,
                 "transition_position_error_max_ft": None, "adaptation_acm_updates": 4}


# ---------------------------------------------------------------- flown on the cluster


REQUIRED = ("controller", "seed", "turbulence_intensity_ft_s", "payload_delta_weight_lb", "payload_at_s", "completed",
            "position_error_rms_ft", "position_error_max_ft", "transition_position_error_rms_ft")


def test_a_campaign_gives_the_same_rows_on_1_and_2_workers_as_flown_here(cli: Any, tmp_path: Path, tiny_file: Path) -> None:
    # 2 workers, from the command line in its minimal form (plus the parameters).
    out2 = tmp_path / "w2"
    vary = [f"--vary={k}=uniform:{v['uniform'][0]}:{v['uniform'][1]}" for k, v in PARAMS.items()]
    res = cli.invoke(app, ["campaign", str(tiny_file), "--controllers", "amtc,gain-scheduled", "--seeds", "2", "--seed", "7",
                           "--keep-worst", "1", "--workers", "2", "--out", str(out2), "--json", *vary])
    assert res.exit_code == 0, res.output + res.stderr
    meta = json.loads(res.stdout)  # the JSON output is clean: no progress, no table
    assert meta["workers"] == 2 and meta["runs"] == 4 and meta["errors"] == 0
    # 1 worker, from a campaign file with the same content.
    loaded = cmod.load_campaign(campaign_file(tmp_path, tiny_file))
    out1 = tmp_path / "w1"
    r1 = cmod.run_campaign(loaded, out_dir=out1, workers=1)
    assert r1["workers"] == 1
    t1, t2 = pq.read_table(out1 / "runs.parquet"), pq.read_table(out2 / "runs.parquet")
    assert t1.column_names == t2.column_names and t1.column_names[: len(cmod.KEY_COLUMNS)] == list(cmod.KEY_COLUMNS)
    assert t1.equals(t2)  # bit for bit, every column
    assert (out1 / "runs.csv").read_bytes() == (out2 / "runs.csv").read_bytes()

    rows = t1.to_pylist()
    assert [(r["sample"], r["controller"]) for r in rows] == [(k, c) for k in range(2) for c in ("amtc", "gain-scheduled")]
    for name in REQUIRED:
        assert name in t1.column_names, name
    # Each row is the flight of its own scenario, flown here one by one (an independent path:
    # the scenario built by hand from the sampled values, flown with amtc.flight.fly).
    sc = load_scenario(tiny_file)
    dsg = get_design(sc)
    for r in rows:
        d = json.loads(json.dumps(TINY))
        d["wind"] = {"turbulence": {"intensity_ft_s": r["turbulence_intensity_ft_s"]}}
        d["events"] = [{"at_s": r["payload_at_s"], "payload": {"delta_weight_lb": r["payload_delta_weight_lb"]}}]
        own = fly(scenario_from_dict(d, source_name="here"), controller=r["controller"], seed=r["seed"], design_result=dsg,
                  report=False).summary
        assert r["position_error_rms_ft"] == own["position_error_ft"]["rms"]
        assert r["position_error_max_ft"] == own["position_error_ft"]["max"]
        assert r["transition_position_error_rms_ft"] == own["transition_position_error_ft"]["rms"]
        assert r["completed"] == own["completed"] and r["scenario_hash"] == own["scenario_hash"]
    # The samples differ (their own turbulence and payload), so equal rows are no accident.
    amtc_rms = [r["position_error_rms_ft"] for r in rows if r["controller"] == "amtc"]
    assert len(set(amtc_rms)) == 2
    gs = [r for r in rows if r["controller"] == "gain-scheduled"]
    assert gs[0]["transition_position_error_rms_ft"] is None or math.isfinite(gs[0]["transition_position_error_rms_ft"])

    # stats.json from the rows in runs.csv (read with the csv module).
    with open(out2 / "runs.csv", newline="") as fh:
        table = list(csv.DictReader(fh))
    stats = json.loads((out2 / "stats.json").read_text())
    for c in ("amtc", "gain-scheduled"):
        v = np.array([float(t["position_error_rms_ft"]) for t in table if t["controller"] == c])
        s = stats[c]["position_error_rms_ft"]
        assert s["mean"] == pytest.approx(v.mean(), rel=1e-12) and s["std"] == pytest.approx(v.std(ddof=1), rel=1e-9)
        assert s["p95"] == pytest.approx(np.percentile(v, 95), rel=1e-12) and s["worst"] == v.max()
    paired = json.loads((out2 / "paired.json").read_text())
    assert [(p["a"], p["b"], p["pairs"]) for p in paired] == [("amtc", "gain-scheduled", 2)]
    # Plots, and the worst run of each controller kept in full (its log reproduces its row).
    assert (out2 / "plots" / "campaign.png").stat().st_size > 10_000
    kept = sorted((out2 / "worst").iterdir())
    assert len(kept) == 2
    for d in kept:
        summ = json.loads((d / "summary.json").read_text())
        run = int(d.name.split("-")[1])
        assert rows[run]["position_error_rms_ft"] == summ["position_error_ft"]["rms"]
        assert rows[run]["position_error_rms_ft"] == max(r["position_error_rms_ft"] for r in rows
                                                        if r["controller"] == rows[run]["controller"])
        assert (d / "log.csv").stat().st_size > 10_000
