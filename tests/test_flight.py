"""Flights on the native flight graph (SPEC §4, §5, §8, §10).

- the paper mission through the command line: outputs, summary keys, every task
  succeeded, the set point follows the plan, the summary's RMS figures recomputed from
  ``log.csv`` with this file's own parser;
- ``hover-lqr`` flies ``hover-short``;
- determinism: the same seed with turbulence on gives a byte-identical ``log.csv`` (in
  this process and in a separate one); another seed or calm air gives another flight;
- run-time re-plans (``append``, ``replace_after_current``, ``replace_now``, ``clear``)
  in a small scenario, compared with the same flight without the re-plan.
"""

from __future__ import annotations

import copy
import csv
import importlib.resources
import json
import math
import re
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from amtc import flight
from amtc.flight.metrics import LOG_COLUMNS
from amtc.scenario import load_scenario, scenario_from_dict

PLOT_FILES = ("path3d.svg", "position_error.svg", "speed.svg", "heading.svg", "modes.svg", "actuators.svg", "rotor_rpm.svg")
POS_TOL_FT = 5.0  # the trajectory generator's completion tolerance
PAPER_MAX_POS_ERR_FT = 8.0  # largest tracking error on the paper mission (truth model)
SUMMARY_KEYS = (
    "scenario", "controller", "completed", "tasks", "flight_time_s", "position_error_ft",
    "speed_error_ft_s", "heading_error_deg", "time_in_s", "control", "wall_time_s", "real_time_factor",
)


def read_log(path: Path) -> tuple[list[str], dict[str, np.ndarray]]:
    """log.csv parsed with the csv module: header and one array per column."""
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    header, body = rows[0], rows[1:]
    cols: dict[str, np.ndarray] = {}
    for i, name in enumerate(header):
        values = [r[i] for r in body]
        cols[name] = np.array(values, dtype=object if name == "mode" else float)
    return header, cols


def wrap_deg(a: np.ndarray) -> np.ndarray:
    w = np.remainder(a + 180.0, 360.0) - 180.0
    return np.where(w <= -180.0, w + 360.0, w)


# ---------------------------------------------------------------- the paper mission


@pytest.fixture(scope="module")
def paper_run(tmp_path_factory: pytest.TempPathFactory, amtc_exe: Path) -> tuple[subprocess.CompletedProcess[str], Path]:
    out = tmp_path_factory.mktemp("paper")
    proc = subprocess.run(
        [str(amtc_exe), "fly", "paper", "--controller", "switched", "--out", str(out), "--quiet"],
        capture_output=True, text=True, timeout=300,
    )
    return proc, out


def test_paper_cli_exit_and_outputs(paper_run: tuple[subprocess.CompletedProcess[str], Path]) -> None:
    proc, out = paper_run
    assert proc.returncode == 0, proc.stderr
    assert "completed" in proc.stdout and "NOT completed" not in proc.stdout
    for name in ("log.csv", "events.csv", "summary.json", "report.html", *PLOT_FILES):
        f = out / name
        assert f.is_file() and f.stat().st_size > 0, name
    for name in PLOT_FILES:
        assert (out / name).read_bytes().startswith(b"<?xml") and b"<svg " in (out / name).read_bytes(), name
    html = (out / "report.html").read_text()
    assert html.count("data:image/svg+xml;base64,") >= len(PLOT_FILES)


def test_paper_summary_keys_and_tasks(paper_run: tuple[subprocess.CompletedProcess[str], Path]) -> None:
    _, out = paper_run
    s = json.loads((out / "summary.json").read_text())
    for key in SUMMARY_KEYS:
        assert key in s, key
    assert s["scenario"] == "paper" and s["controller"] == "switched"
    assert s["completed"] is True
    t = s["tasks"]
    assert t["total"] == t["succeeded"] > 0 and t["failed"] == 0
    for key in ("position_error_ft", "speed_error_ft_s", "heading_error_deg"):
        assert set(s[key]) >= {"rms", "max"}
        assert 0.0 <= s[key]["rms"] <= s[key]["max"]
    for mode in ("hover", "fwd20", "fwd50"):
        assert s["time_in_s"][mode] > 5.0, mode
    assert sum(s["time_in_s"].values()) == pytest.approx(s["flight_time_s"], rel=1e-9)
    c = s["control"]
    assert len(c["max_step_change"]) == 5 and len(c["total_variation"]) == 5
    assert 0.0 <= c["saturated_fraction"] < 0.05
    assert s["wall_time_s"] > 0 and s["real_time_factor"] == pytest.approx(s["flight_time_s"] / s["wall_time_s"], rel=1e-9)
    # Events: every started task ended in success.
    with open(out / "events.csv", newline="") as fh:
        events = list(csv.DictReader(fh))
    started = [e for e in events if re.match(r"task \d+ .* started$", e["detail"])]
    succeeded = [e for e in events if re.fullmatch(r"task \d+ succeeded", e["detail"])]
    assert len(started) == len(succeeded) == t["total"]
    assert not [e for e in events if re.match(r"task \d+ (failed|preempted)", e["detail"])]


def test_paper_log_follows_plan_and_rms_recomputes(paper_run: tuple[subprocess.CompletedProcess[str], Path]) -> None:
    _, out = paper_run
    header, c = read_log(out / "log.csv")
    assert tuple(header) == LOG_COLUMNS
    s = json.loads((out / "summary.json").read_text())
    sc = load_scenario("paper")
    names = ("x_ft", "y_ft", "z_ft")
    pos = np.column_stack([c[n] for n in names])
    pos_d = np.column_stack([c["xd_" + n] for n in names])
    vel = np.column_stack([c[n] for n in ("vx_ft_s", "vy_ft_s", "vz_ft_s")])
    vel_d = np.column_stack([c["xd_" + n] for n in ("vx_ft_s", "vy_ft_s", "vz_ft_s")])
    t = c["t_s"]
    assert np.all(np.diff(t) == pytest.approx(sc.dt_s, rel=1e-6))
    # The set-point path visits every waypoint of the plan in order, within tolerance.
    waypoints = [np.array(cmd.body.position_ned_ft) for sec in sc.sections for cmd in sec.commands
                 if getattr(cmd.body, "position_ned_ft", None) is not None]
    assert len(waypoints) == 4
    last_k = -1
    for wp in waypoints:
        dist = np.linalg.norm(pos_d - wp, axis=1)
        dist[: last_k + 1] = np.inf
        k = int(np.argmin(dist))
        assert dist[k] < POS_TOL_FT, f"x_d never reaches {wp}"
        last_k = k
    # The final hover is at the last waypoint (set point and vehicle), heading 45°.
    final = waypoints[-1]
    assert np.linalg.norm(pos_d[-1] - final) < POS_TOL_FT
    assert np.linalg.norm(pos[-1] - final) < POS_TOL_FT
    assert np.linalg.norm(vel[-1]) < 1.0
    assert abs(wrap_deg(np.degrees(c["xd_psi_rad"][-1]) - 45.0)) < 1.0
    assert abs(wrap_deg(np.degrees(c["psi_rad"][-1]) - 45.0)) < 5.0
    # The set point reached 50 ft/s on the way.
    assert np.max(np.linalg.norm(vel_d, axis=1)) == pytest.approx(50.0, abs=0.5)
    # Summary figures recomputed independently.
    e_pos = np.linalg.norm(pos_d - pos, axis=1)
    assert s["position_error_ft"]["rms"] == pytest.approx(math.sqrt(np.mean(e_pos**2)), rel=1e-9)
    assert s["position_error_ft"]["max"] == pytest.approx(e_pos.max(), rel=1e-9)
    e_spd = np.linalg.norm(vel_d, axis=1) - np.linalg.norm(vel, axis=1)
    assert s["speed_error_ft_s"]["rms"] == pytest.approx(math.sqrt(np.mean(e_spd**2)), rel=1e-9)
    e_hdg = wrap_deg(np.degrees(c["xd_psi_rad"] - c["psi_rad"]))
    assert s["heading_error_deg"]["rms"] == pytest.approx(math.sqrt(np.mean(e_hdg**2)), rel=1e-9)
    assert s["flight_time_s"] == pytest.approx(t[-1] - t[0] + sc.dt_s, rel=1e-9)
    # The paper's accuracy: a few feet at most. On the truth model (issue 10) the attitude
    # loops cross over at 4–5 rad/s (≥ 45° of phase margin through delay, servos and
    # flapping) instead of 9–13, and the peak error while accelerating roughly doubles.
    assert s["position_error_ft"]["max"] < PAPER_MAX_POS_ERR_FT


def test_hover_lqr_flies_hover_short(cli: Any, tmp_path: Path) -> None:
    from amtc.cli import app

    res = cli.invoke(app, ["fly", "hover-short", "--controller", "hover-lqr", "--out", str(tmp_path), "--quiet"])
    assert res.exit_code == 0, res.stderr
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["controller"] == "hover-lqr" and s["completed"] is True
    assert s["tasks"]["failed"] == 0 and s["tasks"]["succeeded"] == s["tasks"]["total"] == 4
    _, c = read_log(tmp_path / "log.csv")
    assert set(c["mode"]) == {"hover"}  # one controller for the whole flight
    end = np.array([c["x_ft"][-1], c["y_ft"][-1], c["z_ft"][-1]])
    assert np.linalg.norm(end - np.array([150.0, 0.0, -50.0])) < POS_TOL_FT


# ---------------------------------------------------------------- determinism


def turbulent_hover_short(seed: int = 7) -> dict[str, Any]:
    text = importlib.resources.files("amtc").joinpath("scenario/builtin/hover-short.yaml").read_text()
    data = yaml.safe_load(text)
    data["wind"] = {"steady_ned_ft_s": [0, 0, 0], "turbulence": {"intensity_ft_s": 3, "seed": seed}}
    return data


@pytest.fixture(scope="module")
def turbulent_runs(tmp_path_factory: pytest.TempPathFactory, short_design: flight.Design) -> dict[str, Path]:
    sc = scenario_from_dict(turbulent_hover_short())
    calm = load_scenario("hover-short")
    runs = {"a": (sc, None), "b": (sc, None), "seed8": (sc, 8), "calm": (calm, None)}
    out = {}
    for name, (scen, seed) in runs.items():
        d = tmp_path_factory.mktemp(name)
        res = flight.fly(scen, seed=seed, out_dir=d, report=False, design_result=short_design)
        assert res.completed, name
        out[name] = d
    return out


def test_same_seed_gives_byte_identical_log(turbulent_runs: dict[str, Path]) -> None:
    a = (turbulent_runs["a"] / "log.csv").read_bytes()
    b = (turbulent_runs["b"] / "log.csv").read_bytes()
    assert len(a) > 100_000
    assert a == b
    assert (turbulent_runs["a"] / "events.csv").read_bytes() == (turbulent_runs["b"] / "events.csv").read_bytes()


def test_same_seed_identical_in_a_separate_process(turbulent_runs: dict[str, Path], tmp_path: Path, amtc_exe: Path) -> None:
    scen = tmp_path / "turb.yaml"
    scen.write_text(yaml.safe_dump(turbulent_hover_short(seed=1)))
    out = tmp_path / "out"
    proc = subprocess.run([str(amtc_exe), "fly", str(scen), "--seed", "7", "--out", str(out), "--quiet"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert (out / "log.csv").read_bytes() == (turbulent_runs["a"] / "log.csv").read_bytes()
    assert json.loads((out / "summary.json").read_text())["seed"] == 7


def test_other_seed_and_calm_differ(turbulent_runs: dict[str, Path]) -> None:
    _, a = read_log(turbulent_runs["a"] / "log.csv")
    _, s8 = read_log(turbulent_runs["seed8"] / "log.csv")
    _, calm = read_log(turbulent_runs["calm"] / "log.csv")
    assert (turbulent_runs["a"] / "log.csv").read_bytes() != (turbulent_runs["seed8"] / "log.csv").read_bytes()
    n = min(len(a["t_s"]), len(s8["t_s"]), len(calm["t_s"]))
    vel = ("vx_ft_s", "vy_ft_s", "vz_ft_s")

    def vel_rms(p: dict[str, np.ndarray], q: dict[str, np.ndarray]) -> float:
        return float(np.sqrt(np.mean([(p[k][:n] - q[k][:n]) ** 2 for k in vel])))

    assert vel_rms(a, s8) > 0.02
    assert vel_rms(a, calm) > 0.02
    # Calm hover is perfectly still; gusts move the attitude rates.
    hover = (calm["t_s"][:n] > 2.0) & (calm["t_s"][:n] < 18.0)
    assert np.std(calm["phi_dot_rad_s"][:n][hover]) < 1e-9
    assert np.std(a["phi_dot_rad_s"][:n][hover]) > 1e-3


# ---------------------------------------------------------------- re-plans

REPLAN_BASE: dict[str, Any] = {
    "name": "replan",
    "vehicle": "rmax",
    "dt_s": 0.02,
    "duration_limit_s": 120,
    "controller": "switched",
    "start": {"position_ned_ft": [0, 0, -50], "heading_deg": 0, "speed_ft_s": 0},
    "geofence": {"radius_ft": 1000, "min_altitude_ft": 10, "max_altitude_ft": 200},
    "sections": [{
        "limits": {"max_speed_ft_s": 15, "max_accel_ft_s2": 3},
        "commands": [
            {"hover": {"duration_s": 5}},
            {"goto_hover": {"position_ned_ft": [100, 0, -50], "speed_ft_s": 10, "hover_s": 5}},
            {"hover": {"duration_s": 3}},
        ],
    }],
}
NEW_WP = np.array([0.0, 80.0, -50.0])
NEW_SECTIONS = [{
    "limits": {"max_speed_ft_s": 15, "max_accel_ft_s2": 3},
    "commands": [{"goto_hover": {"position_ned_ft": NEW_WP.tolist(), "speed_ft_s": 10, "hover_s": 5}}],
}]
OLD_WP = np.array([100.0, 0.0, -50.0])


def fly_replan(design_result: flight.Design, how: str | None, at_s: float = 0.0) -> flight.FlightResult:
    data = copy.deepcopy(REPLAN_BASE)
    if how is not None:
        replan: dict[str, Any] = {"how": how}
        if how != "clear":
            replan["sections"] = copy.deepcopy(NEW_SECTIONS)
        data["events"] = [{"at_s": at_s, "replan": replan}]
    return flight.fly(scenario_from_dict(data, source_name=f"replan-{how}.yaml"), design_result=design_result, report=False)


def started(res: flight.FlightResult) -> list[tuple[float, int, np.ndarray]]:
    """(time, task id, target) of each "task N ... started" event."""
    out = []
    for e in res.events:
        m = re.match(r"task (\d+) .*?\(([^)]+)\) ft.* started$", e["detail"])
        if m:
            out.append((e["t_s"], int(m.group(1)), np.array([float(v) for v in m.group(2).split(",")])))
    return out


def details(res: flight.FlightResult, prefix: str) -> list[dict[str, Any]]:
    return [e for e in res.events if e["detail"].startswith(prefix)]


@pytest.fixture(scope="module")
def baseline(short_design: flight.Design) -> flight.FlightResult:
    res = fly_replan(short_design, None)
    assert res.completed
    return res


def first_divergence_s(a: flight.FlightResult, b: flight.FlightResult) -> float:
    n = min(len(a.log), len(b.log))
    diff = np.any(a.log.x_d[:n] != b.log.x_d[:n], axis=1) | np.any(a.log.x[:n] != b.log.x[:n], axis=1)
    k = int(np.argmax(diff)) if diff.any() else n
    return float(a.log.t_s[k]) if k < n else math.inf


def test_replan_append_runs_after_the_queue(short_design: flight.Design, baseline: flight.FlightResult) -> None:
    res = fly_replan(short_design, "append", at_s=2.0)
    assert res.completed
    assert details(res, "re-planned (append)")
    st = started(res)
    base_st = started(baseline)
    # The original tasks run unchanged, then the new ones.
    assert [s[1] for s in st[: len(base_st)]] == [s[1] for s in base_st]
    for (t1, _, w1), (t0, _, w0) in zip(st, base_st):
        assert t1 == pytest.approx(t0) and np.array_equal(w1, w0)
    assert np.array_equal(st[len(base_st)][2], NEW_WP)
    assert st[len(base_st)][0] == pytest.approx(baseline.log.t_s[-1], abs=0.1)
    assert np.linalg.norm(res.log.x[-1, 0:3] - NEW_WP) < POS_TOL_FT
    # It did visit the old waypoint first.
    assert np.min(np.linalg.norm(res.log.x[:, 0:3] - OLD_WP, axis=1)) < POS_TOL_FT


def test_replan_replace_after_current(short_design: flight.Design, baseline: flight.FlightResult) -> None:
    res = fly_replan(short_design, "replace_after_current", at_s=2.0)
    assert res.completed
    st = started(res)
    # The running hover finishes as planned; next is the new waypoint; the old never starts.
    assert st[0][1] == 0
    assert st[1][0] == pytest.approx(started(baseline)[1][0])
    assert np.array_equal(st[1][2], NEW_WP)
    assert not any(np.array_equal(s[2], OLD_WP) for s in st)
    assert first_divergence_s(res, baseline) >= st[1][0] - 1e-9
    assert np.max(res.log.x[:, 0]) < POS_TOL_FT  # never went north toward the old waypoint
    assert np.linalg.norm(res.log.x[-1, 0:3] - NEW_WP) < POS_TOL_FT


def test_replan_replace_now_turns_at_once(short_design: flight.Design, baseline: flight.FlightResult) -> None:
    at = 10.0  # mid-way through the goto to the old waypoint, flying north at ~10 ft/s
    res = fly_replan(short_design, "replace_now", at_s=at)
    log = res.log
    pre = details(res, "task 1 preempted")
    assert len(pre) == 1 and pre[0]["task_id"] == 1 and pre[0]["t_s"] == pytest.approx(at, abs=0.1)
    assert res.summary["tasks"]["failed"] == 0 and res.summary["tasks"]["preempted"] == 1
    st = [s for s in started(res) if s[0] >= at - 1e-9]
    assert st and np.array_equal(st[0][2], NEW_WP) and st[0][0] == pytest.approx(at, abs=0.1)
    # Identical flight up to the re-plan, different right after it.
    t_div = first_divergence_s(res, baseline)
    assert at - 1e-9 <= t_div <= at + 0.1
    # The new path starts from the vehicle's actual state.
    k = int(np.searchsorted(log.t_s, t_div - 1e-9))
    np.testing.assert_allclose(log.x_d[k, 0:3], log.x[k, 0:3], atol=1e-6)
    assert log.task_id[k] == st[0][1]
    # Before: straight north (no east set-point velocity); right after: turning toward the
    # new waypoint (east velocity grows, north velocity drops below the old cruise).
    before = log.t_s < at
    assert np.max(np.abs(log.x_d[before, 7])) < 1e-6
    soon = (log.t_s > at) & (log.t_s <= at + 1.0)
    assert log.x_d[soon, 7][-1] > 0.5
    assert np.all(np.diff(log.x_d[soon, 7]) >= -1e-9)
    later = (log.t_s > at + 2.0) & (log.t_s <= at + 3.0)
    assert np.max(log.x_d[later, 6]) < 9.0
    # It ends hovering at the new waypoint, never having reached the old one.
    assert np.linalg.norm(log.x[-1, 0:3] - NEW_WP) < POS_TOL_FT
    assert np.min(np.linalg.norm(log.x[:, 0:3] - OLD_WP, axis=1)) > 20.0


def test_replan_clear_queued_tasks_never_start(short_design: flight.Design, baseline: flight.FlightResult) -> None:
    res = fly_replan(short_design, "clear", at_s=2.0)
    assert details(res, "re-planned (clear)")
    st = started(res)
    assert [s[1] for s in st] == [0]  # only the running hover
    assert set(np.unique(res.log.task_id)) <= {0, -1}
    assert res.summary["tasks"] == {"total": 1, "succeeded": 1, "failed": 0, "preempted": 0}
    # The running hover finished at its planned time; the vehicle never left the spot.
    end = details(res, "task 0 succeeded")
    assert end and end[0]["t_s"] == pytest.approx(started(baseline)[1][0])
    assert np.max(np.linalg.norm(res.log.x[:, 0:3] - np.array([0.0, 0.0, -50.0]), axis=1)) < 1.0


# ---------------------------------------------------------------- the stored start trim (issue 14)


def test_stored_start_trim_is_the_solved_trim_bit_for_bit(short_design: flight.Design, monkeypatch: pytest.MonkeyPatch) -> None:
    from amtc import design

    sc = load_scenario("hover-short")
    heli = flight.vehicle_for(sc)
    solved = design.trim(sc.start.speed_ft_s, heading_deg=sc.start.heading_deg, vehicle=heli)
    calls: list[float] = []
    real = design.trim
    monkeypatch.setattr(design, "trim", lambda *a, **k: calls.append(1) or real(*a, **k))
    x, u = flight.start_trim(sc, short_design, heli)
    assert calls == [] and np.array_equal(x, solved.x) and np.array_equal(u, solved.u)
    # So the flight's native configuration is the same as with the trim solved now.
    cfg = flight.sim_config(sc, short_design, controller="amtc", seed=None)
    assert calls == [] and cfg["start_input"] == solved.u.tolist()
    import dataclasses

    bare = dataclasses.replace(short_design, start_trims=[])
    assert flight.sim_config(sc, bare, controller="amtc", seed=None) == cfg and calls == [1]


def test_stored_start_trim_is_used_only_where_it_belongs(short_design: flight.Design, monkeypatch: pytest.MonkeyPatch) -> None:
    """Another start, another vehicle (the fingerprint) or a stored trim that is not a trim
    of the vehicle: solved again, never flown from the stored one."""
    import dataclasses

    from amtc import design

    sc = load_scenario("hover-short")
    heli = flight.vehicle_for(sc)
    calls: list[float] = []
    real = design.trim
    monkeypatch.setattr(design, "trim", lambda *a, **k: calls.append(1) or real(*a, **k))
    entry = short_design.start_trims[0]
    turned = sc.model_copy(update={"start": sc.start.model_copy(update={"heading_deg": 30.0})})
    x, _ = flight.start_trim(turned, short_design, heli)
    assert calls == [1] and x[5] == pytest.approx(math.radians(30.0))
    other = dataclasses.replace(short_design, fingerprint="0" * 64)
    flight.start_trim(sc, other, heli)
    assert calls == [1, 1]
    bad = dataclasses.replace(short_design, start_trims=[{**entry, "u": [v * 1.05 for v in entry["u"]]}])
    _, u = flight.start_trim(sc, bad, heli)
    assert calls == [1, 1, 1] and u.tolist() != bad.start_trims[0]["u"]
    nan = dataclasses.replace(short_design, start_trims=[{**entry, "x": [math.nan] * 13}])
    flight.start_trim(sc, nan, heli)
    assert len(calls) == 4


def test_cached_flight_imports_no_scipy_and_the_report_no_more(tmp_path: Path, amtc_exe: Path) -> None:
    """A flight of a cached design (its start trim stored, the check's ZOH native) loads
    neither scipy nor, with --no-report, matplotlib nor the pure-Python MCAP writer."""
    import os
    import sys

    env = {**os.environ, "AMTC_CACHE_DIR": str(tmp_path / "cache")}
    # (opt.run, the console script's body: main() itself ends the process with os._exit
    # after a flight, before anything could be printed here.)
    code = (
        "import sys\nfrom amtc.cli import app\nfrom amtc.cli.options import run\n"
        f"run(app, ['fly', 'hover-short', '--out', {str(tmp_path / 'o')!r}, '--quiet', '--no-report'])\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] in ('scipy', 'matplotlib', 'mcap')))\n"
    )
    first = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert "scipy" in first.stdout  # the first flight designs (and caches)
    again = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert again.stdout.strip().splitlines()[-1] == "[]", again.stdout
    assert (tmp_path / "o" / "log.mcap").is_file() and (tmp_path / "o" / "summary.json").is_file()


def test_native_zoh_is_scipys_and_discretize_is_cont2discrete_bit_for_bit() -> None:
    import scipy.signal
    from amtc import _core, design

    for v in (0.0, 20.0, 50.0):
        tr = design.trim(v)
        A, B = design.linearize(tr.x, tr.u)
        Phi, Gamma = design.discretize(A, B, 0.02)
        ref = scipy.signal.cont2discrete((A, B, np.zeros((1, 13)), np.zeros((1, 5))), 0.02, method="zoh")
        assert np.array_equal(Phi, ref[0]) and np.array_equal(Gamma, ref[1])
        P2, G2 = _core.zoh_discretize(A, B, 0.02)
        np.testing.assert_allclose(P2, Phi, rtol=0, atol=1e-13 * np.abs(Phi).max())
        np.testing.assert_allclose(G2, Gamma, rtol=0, atol=1e-13 * np.abs(Gamma).max())
        # A first-order hold-less guess (Φ ≈ I + A dt) is far from it: the check would see it.
        assert np.abs(np.eye(13) + A * 0.02 - Phi).max() > 1e-6
    with pytest.raises(ValueError):
        _core.zoh_discretize(np.zeros((3, 3)), np.zeros((2, 1)), 0.02)
