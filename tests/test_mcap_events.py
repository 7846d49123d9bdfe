"""MCAP logs for Foxglove, the Foxglove layout, and human event sentences (issue 15)."""

from __future__ import annotations

import copy
import importlib.resources
import json
import math
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from amtc import flight
from amtc.cli import app
from amtc.flight.mcaplog import CHANNELS, DERIVED_CHANNELS, read_mcap_log
from amtc.flight.metrics import read_events_csv, read_log_csv
from amtc.scenario import PLANT_STEP_S, load_scenario, scenario_from_dict
from amtc.schema import ACTUATOR_NAMES, LOG_COLUMNS, STATE_NAMES

LAYOUT = Path(__file__).resolve().parents[1] / "docs" / "foxglove-layout.json"


@pytest.fixture(scope="module")
def paper_out(tmp_path_factory: pytest.TempPathFactory, paper_design: flight.Design) -> Path:
    out = tmp_path_factory.mktemp("paper")
    res = flight.fly("paper", design_result=paper_design, out_dir=out, report=False)
    assert res.completed
    return out


@pytest.fixture(scope="module")
def paper_mcap(paper_out: Path) -> dict[str, list[dict[str, Any]]]:
    return read_mcap_log(paper_out / "log.mcap")


def _col(msgs: list[dict[str, Any]], key: str) -> np.ndarray:
    return np.array([math.nan if m[key] is None else m[key] for m in msgs], dtype=float)


def test_mcap_reproduces_every_csv_column_exactly(paper_out: Path, paper_mcap: dict[str, list[dict[str, Any]]]) -> None:
    log = read_log_csv(paper_out / "log.csv")
    n = len(log)
    with open(paper_out / "log.csv", encoding="utf-8") as fh:
        header = fh.readline().strip().split(",")
    assert tuple(header) == LOG_COLUMNS
    csv_cols: dict[str, np.ndarray] = {"t_s": log.t_s, "alpha": log.alpha, "task_id": log.task_id.astype(float),
                                       "apm_error": log.apm_error}
    for i, nm in enumerate(STATE_NAMES):
        csv_cols[nm] = log.x[:, i]
        csv_cols[f"xd_{nm}"] = log.x_d[:, i]
    assert log.u_cmd is not None
    for i, nm in enumerate(ACTUATOR_NAMES):
        csv_cols[f"u_{nm}"] = log.u[:, i]
        csv_cols[f"ucmd_{nm}"] = log.u_cmd[:, i]
    for i in range(5):
        csv_cols[f"sat_{i}"] = log.saturated[:, i].astype(float)
    checked = set()
    for topic, (_schema, cols) in CHANNELS.items():
        msgs = paper_mcap[topic]
        assert len(msgs) == n, topic
        t = np.array([m["timestamp"]["sec"] + m["timestamp"]["nsec"] * 1e-9 for m in msgs])
        np.testing.assert_allclose(t, log.t_s, rtol=0, atol=1e-9)
        assert [m["log_time_ns"] for m in msgs] == [round(v * 1e9) for v in log.t_s.tolist()]
        for c in cols:
            if c == "mode":
                assert [m["mode"] for m in msgs] == log.mode.tolist()
            else:
                got = _col(msgs, c)
                assert np.array_equal(got, csv_cols[c], equal_nan=True), c
            checked.add(c)
    assert checked | {"t_s"} == set(LOG_COLUMNS)
    # The comparison is bit for bit: a float32 channel (as many loggers write) would fail it.
    assert np.any(log.x.astype(np.float32).astype(float) != log.x)


def test_mcap_pose_is_the_logged_attitude(paper_out: Path, paper_mcap: dict[str, list[dict[str, Any]]]) -> None:
    log = read_log_csv(paper_out / "log.csv")
    poses = paper_mcap["/vehicle/pose"]
    assert len(poses) == len(log)
    for k in range(0, len(log), 97):
        q = poses[k]["pose"]["orientation"]
        x, y, z, w = q["x"], q["y"], q["z"], q["w"]
        # Body x axis in NED from the quaternion ...
        fwd = np.array([1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y)])
        # ... and from the 3-2-1 Euler angles (first column of the body-to-NED DCM).
        phi, th, psi = log.x[k, 3:6]
        expect = np.array([math.cos(th) * math.cos(psi), math.cos(th) * math.sin(psi), -math.sin(th)])
        np.testing.assert_allclose(fwd, expect, atol=1e-12)
        p = poses[k]["pose"]["position"]
        assert (p["x"], p["y"], p["z"]) == tuple(log.x[k, 0:3].tolist())
    tf = paper_mcap["/tf"][0]
    assert tf["parent_frame_id"] == "world" and tf["child_frame_id"] == "ned"
    plan = paper_mcap["/plan"][0]["poses"]
    np.testing.assert_array_equal([[p["position"][a] for a in "xyz"] for p in plan],
                                  flight.plan_waypoints(load_scenario("paper")))


def test_mcap_events_are_the_csv_events_with_levels(paper_out: Path, paper_mcap: dict[str, list[dict[str, Any]]]) -> None:
    events = read_events_csv(paper_out / "events.csv")
    logs = paper_mcap["/events"]
    assert [m["message"] for m in logs] == [e["detail"] for e in events]
    assert [m["log_time_ns"] for m in logs] == [round(e["t_s"] * 1e9) for e in events]
    assert {m["level"] for m in logs} == {2}  # a clean flight: info only
    status = paper_mcap["/task/status"]
    started = [m for m in status if m["status"] == "started"]
    done = [m for m in status if m["status"] == "succeeded"]
    summary = json.loads((paper_out / "summary.json").read_text())
    assert len(started) == len(done) == summary["tasks"]["total"]
    assert [m["task_id"] for m in started] == list(range(summary["tasks"]["total"]))


def _layout_refs(layout: dict[str, Any]) -> list[str]:
    """Every message path a layout's panels read: plot/state-transition paths, 3-D
    topics, the log panel's topic and raw-message topics."""
    refs = []
    for cfg in layout["configById"].values():
        for p in cfg.get("paths", []):
            refs.append(p["value"])
        refs += list(cfg.get("topics", {}))
        for key in ("topicToRender", "topicPath"):
            if key in cfg:
                refs.append(cfg[key])
    return refs


def _missing(refs: list[str], mcap: dict[str, list[dict[str, Any]]]) -> list[str]:
    bad = []
    for ref in refs:
        topic, _, field = ref.partition(".")
        if topic not in mcap:
            bad.append(ref)
        elif field and field.split(".")[0] not in mcap[topic][0]:
            bad.append(ref)
    return bad


def test_layout_references_only_channels_that_exist(paper_mcap: dict[str, list[dict[str, Any]]]) -> None:
    layout = json.loads(LAYOUT.read_text(encoding="utf-8"))
    refs = _layout_refs(layout)
    # It opens the log on a 3-D path, plots and the event list.
    kinds = {k.split("!")[0] for k in layout["configById"]}
    assert {"3D", "Plot", "RosOut"} <= kinds
    assert "/vehicle/pose" in refs and "/plan" in refs and "/events" in refs
    assert len(refs) >= 20
    assert _missing(refs, paper_mcap) == []
    # Every panel of the mosaic exists and every configured panel is placed.
    placed = set(re.findall(r'"([A-Za-z0-9]+![a-z]+)"', json.dumps(layout["layout"])))
    assert placed == set(layout["configById"])
    # The checker catches a wrong topic and a wrong field.
    assert _missing(["/vehicle/stat.x_ft", "/vehicle/state.x_m"], paper_mcap) == ["/vehicle/stat.x_ft",
                                                                                 "/vehicle/state.x_m"]
    assert set(paper_mcap) == set(CHANNELS) | set(DERIVED_CHANNELS)


def test_log_option_selects_the_files(tmp_path: Path, short_design: flight.Design, cli: Any) -> None:
    flight.fly("hover-short", design_result=short_design, out_dir=tmp_path / "csv", report=False, log_format="csv")
    flight.fly("hover-short", design_result=short_design, out_dir=tmp_path / "mcap", report=False, log_format="mcap")
    assert (tmp_path / "csv" / "log.csv").is_file() and not (tmp_path / "csv" / "log.mcap").exists()
    assert (tmp_path / "mcap" / "log.mcap").is_file() and not (tmp_path / "mcap" / "log.csv").exists()
    res = cli.invoke(app, ["fly", "hover-short", "--out", str(tmp_path / "bad"), "--quiet", "--log", "parquet"])
    assert res.exit_code == 2 and "--log = 'parquet'" in res.stderr and "\n" not in res.stderr.strip()
    assert not (tmp_path / "bad").exists()


# ------------------------------------------------------------------ event sentences

_DEBUG = re.compile(r"[{}]|::|task=|\b[A-Z][a-z]+[A-Z][A-Za-z]*\b|\b\d+\.\d{4,}\b")


def test_events_are_sentences_at_plant_step_times(paper_out: Path) -> None:
    events = read_events_csv(paper_out / "events.csv")
    assert events
    for e in events:
        assert not _DEBUG.search(e["detail"]), e["detail"]
        steps = e["t_s"] / PLANT_STEP_S
        assert abs(steps - round(steps)) < 1e-6, e
        assert len(repr(e["t_s"]).split(".")[-1]) <= 3, e
    text = (paper_out / "events.csv").read_text()
    assert "000000000" not in text and "99999999" not in text
    # Each start names the task, its kind, target and speed as planned.
    sc = load_scenario("paper")
    starts = [e for e in events if e["detail"].endswith(" started")]
    goto = [e for e in starts if " goto " in e["detail"]][0]
    assert goto["detail"] == "task 1 goto (600, 0, -50) ft at 20 ft/s (command 1) started"
    assert goto["task_id"] == 1
    wp = sc.sections[0].commands[1].body.position_ned_ft
    assert f"({wp[0]:g}, {wp[1]:g}, {wp[2]:g}) ft" in goto["detail"]
    assert events[0]["detail"] == "mission loaded: 8 tasks queued"
    assert events[-1]["detail"].startswith("mission complete: 8 started, 8 succeeded, 0 failed")


def _short(**changes: Any) -> dict[str, Any]:
    text = importlib.resources.files("amtc").joinpath("scenario/builtin/hover-short.yaml").read_text()
    data = yaml.safe_load(text)
    data = copy.deepcopy(data)
    data.update(changes)
    return data


def test_duration_limit_states_the_reason(tmp_path: Path, short_design: flight.Design, cli: Any) -> None:
    sc = scenario_from_dict(_short(duration_limit_s=25))
    res = flight.fly(sc, design_result=short_design, out_dir=tmp_path, report=False)
    assert not res.completed
    reason = res.summary["reason"]
    assert reason == "the duration limit 25 s was reached with task 1 still running and 3 tasks not done", reason
    assert json.loads((tmp_path / "summary.json").read_text())["reason"] == reason
    # The CLI's one-line summary says it too.
    scen = tmp_path / "s.yaml"
    scen.write_text(yaml.safe_dump(_short(duration_limit_s=25)))
    out = cli.invoke(app, ["fly", str(scen), "--out", str(tmp_path / "cli"), "--quiet", "--log", "csv"])
    assert out.exit_code == 1
    line = out.stdout.splitlines()[0]
    assert "NOT completed" in line and line.endswith("reason: " + reason)


def test_completed_flight_has_no_reason(paper_out: Path) -> None:
    assert json.loads((paper_out / "summary.json").read_text())["reason"] is None


def test_reason_names_the_failed_task_and_the_saturated_actuator(short_design: flight.Design) -> None:
    sc = load_scenario("hover-short")
    n = 200
    t = np.arange(n) * sc.dt_s
    sat = np.zeros((n, 5), dtype=bool)
    sat[40:40 + 60, 1] = True  # collective at a limit for 1.2 s from t = 0.8 s
    sat[150:170, 3] = True  # lateral cyclic for 0.4 s: not sustained
    log = flight.FlightLog(t_s=t, x=np.zeros((n, 13)), x_d=np.zeros((n, 13)), u=np.zeros((n, 5)),
                           mode=np.array(["hover"] * n), task_id=np.ones(n, dtype=int), alpha=np.full(n, np.nan),
                           saturated=sat)
    events = [{"t_s": 3.0, "source": "high_level", "kind": "task", "task_id": 1,
               "detail": "task 1 failed: the speed was not within its tolerance (speed_tol_ft_s) when the settling "
                         "time ran out"}]
    counts = {"total": 4, "succeeded": 3, "failed": 1, "preempted": 0}
    reason = flight.non_completion_reason(sc, log, events, counts=counts, mission_done=True, fault=None,
                                          geofence_violated=False)
    assert reason.startswith("task 1 failed: the speed was not within its tolerance (speed_tol_ft_s)")
    assert "(t = 3 s)" in reason
    assert "collective_rad held at a position limit for 1.20 s from t = 0.80 s" in reason
    assert "lat_cyclic" not in reason
