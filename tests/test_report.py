"""The flight report: every plot written, non-trivial, embedded in a self-contained page."""

from __future__ import annotations

import base64
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pytest
from amtc.flight.metrics import FlightLog, summarize
from amtc.flight.report import PLOTS, write_report

U_MIN = np.array([0.0, -0.1, -0.2, -0.2, -0.3])
U_MAX = np.array([1.0, 0.3, 0.2, 0.2, 0.3])


def synthetic_flight(n: int = 3000, dt_s: float = 0.02) -> FlightLog:
    """Hover, accelerate along north while turning past ±180°, with a transition label."""
    t = np.arange(n) * dt_s
    rng = np.random.default_rng(5)
    speed = np.clip((t - 10.0) * 2.0, 0.0, 30.0)
    psi_d = np.radians(170.0 + 0.5 * t)  # crosses 180° → wraps to −180°
    psi_d = (psi_d + np.pi) % (2 * np.pi) - np.pi
    x_d = np.zeros((n, 13))
    x_d[:, 0] = np.cumsum(speed) * dt_s
    x_d[:, 1] = 20.0 * np.sin(t / 10.0)
    x_d[:, 2] = -50.0 - 0.1 * t
    x_d[:, 5] = psi_d
    x_d[:, 6] = speed
    x_d[:, 12] = 850.0
    x = x_d + rng.normal(scale=[1, 1, 0.5, 0.01, 0.01, 0.02, 0.3, 0.3, 0.1, 0.01, 0.01, 0.01, 3], size=(n, 13))
    u = np.clip(0.5 * (U_MIN + U_MAX) + rng.normal(scale=0.05, size=(n, 5)), U_MIN, U_MAX)
    sat = (u <= U_MIN) | (u >= U_MAX)
    mode = np.where(t < 10, "hover", np.where(t < 25, "hover~fwd20", "fwd20"))
    alpha = np.where((t >= 10) & (t < 25), (t - 10) / 15, np.nan)
    task = np.where(t < 10, 0, np.where(t < 40, 1, 2))
    return FlightLog(t_s=t, x=x, x_d=x_d, u=u, mode=mode, task_id=task, alpha=alpha, saturated=sat,
                     u_min=U_MIN, u_max=U_MAX)


EVENTS = [
    {"t_s": 0.0, "source": "planner", "kind": "task_start", "task_id": 0, "detail": "hover <5 s>"},
    {"t_s": 10.0, "source": "traj", "kind": "task_success", "task_id": 0, "detail": ""},
    {"t_s": 40.0, "source": "traj", "kind": "task_failure", "task_id": 1, "detail": "position_tolerance"},
]


def test_report_written_self_contained(tmp_path: Path) -> None:
    log = synthetic_flight()
    summary = summarize(log, scenario="synthetic", controller="switched",
                        tasks={"total": 3, "succeeded": 1, "failed": 1}, completed=False, wall_time_s=1.5,
                        mode_names=("hover", "fwd20", "fwd50"))
    open_before = set(plt.get_fignums())
    html_path = write_report(tmp_path / "out", log, summary, EVENTS, plan_path=[[0, 0, -50], [1000, 0, -55]])
    assert set(plt.get_fignums()) == open_before  # every figure closed
    assert html_path == tmp_path / "out" / "report.html"
    page = html_path.read_text(encoding="utf-8")

    images = re.findall(r'<img [^>]*src="data:image/svg\+xml;base64,([A-Za-z0-9+/=]+)"', page)
    assert len(images) == 7 == len(PLOTS)
    # No external references: the only src/href values are data URIs.
    assert not re.search(r'(src|href)="(?!data:)', page)
    assert "http://" not in page and "https://" not in page and "<script" not in page and "<link" not in page
    # Header, summary table, events (HTML-escaped).
    assert "synthetic" in page and "switched" in page and "completed <b>no</b>" in page
    assert "position_error_ft.rms" in page and "control.max_step_change.throttle" in page
    assert "hover &lt;5 s&gt;" in page and "position_tolerance" in page

    for (name, _), b64 in zip(PLOTS, images):
        svg = tmp_path / "out" / name
        assert svg.is_file() and svg.stat().st_size > 5000, name
        assert base64.b64decode(b64) == svg.read_bytes(), name
        root = ET.fromstring(svg.read_bytes())
        assert root.tag == "{http://www.w3.org/2000/svg}svg", name
        assert float(root.get("width", "0pt").removesuffix("pt")) > 300, name
        assert float(root.get("height", "0pt").removesuffix("pt")) > 200, name
        # Not a blank canvas: texts (tick labels, axis labels) and a data curve of many points.
        texts = [t for t in root.iter("{http://www.w3.org/2000/svg}text") if "".join(t.itertext()).strip()]
        assert len(texts) >= 8, name
        paths = list(root.iter("{http://www.w3.org/2000/svg}path"))
        if name == "modes.svg":  # α is a straight ramp here: the mode spans, one colour each
            fills = {m for p in paths for m in re.findall(r"fill: (#[0-9a-f]{6})", p.get("style", ""))}
            assert len(fills - {"#ffffff"}) >= 3, (name, fills)
        else:
            assert max(p.get("d", "").count("L ") for p in paths) > 100, name
        assert b"<dc:date>" not in svg.read_bytes() and b"Matplotlib v" not in svg.read_bytes(), name


def test_report_handles_a_log_without_limits_or_events(tmp_path: Path) -> None:
    full = synthetic_flight(n=50)
    log = FlightLog(t_s=full.t_s, x=full.x, x_d=full.x_d, u=full.u, mode=np.array([""] * 50),
                    task_id=np.full(50, -1), alpha=np.full(50, np.nan), saturated=full.saturated)
    summary = summarize(log, scenario="bare", controller="hover-lqr",
                        tasks={"total": 0, "succeeded": 0, "failed": 0}, completed=True, wall_time_s=0.0)
    page = write_report(tmp_path, log, summary, []).read_text(encoding="utf-8")
    assert page.count("data:image/svg+xml;base64,") == 7
    assert "Events (0)" in page


def test_report_in_two_processes_is_the_report_in_one(tmp_path: Path) -> None:
    """The plots drawn half in a forked child give the same files, byte for byte."""
    log = synthetic_flight()
    events = [{"t_s": 12.0, "source": "high_level", "kind": "task", "task_id": 1, "detail": "task 1 failed: x"}]
    summary = {"scenario": "synthetic", "controller": "amtc", "completed": True, "flight_time_s": 60.0}
    ua = np.where(np.isfinite(log.alpha), 0.9 * log.alpha, np.nan)
    write_report(tmp_path / "one", log, summary, events, plan_path=np.zeros((2, 3)), unadapted_alpha=ua, workers=1)
    write_report(tmp_path / "two", log, summary, events, plan_path=np.zeros((2, 3)), unadapted_alpha=ua, workers=2)
    names = sorted(p.name for p in (tmp_path / "one").iterdir())
    assert names == sorted(p.name for p in (tmp_path / "two").iterdir()) and "report.html" in names
    assert len(names) == 9  # 8 plots, the page
    for name in names:
        assert (tmp_path / "one" / name).read_bytes() == (tmp_path / "two" / name).read_bytes(), name


def test_report_survives_a_failed_drawing_process(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A child that dies without drawing (here: a process exiting 1 in its place) costs
    only time: the parent draws the missing plots."""
    import os
    import subprocess

    log = synthetic_flight()
    summary = {"scenario": "synthetic", "controller": "amtc", "completed": True, "flight_time_s": 60.0}
    write_report(tmp_path / "ref", log, summary, [], workers=1)
    procs: list[subprocess.Popen[bytes]] = []
    monkeypatch.setattr(os, "fork", lambda: procs.append(subprocess.Popen(["sh", "-c", "exit 1"])) or procs[-1].pid)
    write_report(tmp_path / "out", log, summary, [], workers=2)
    assert len(procs) == 1
    procs[0].wait()  # reaped by the report already (Popen then takes it as done)
    for p in (tmp_path / "ref").iterdir():
        assert (tmp_path / "out" / p.name).read_bytes() == p.read_bytes(), p.name


def test_prepared_skeletons_draw_the_same_files(tmp_path: Path) -> None:
    """The skeletons (and tick objects) made ahead by `prepare`, as amtc fly's report
    worker makes them during the flight, give the same files byte for byte."""
    from amtc.flight import report

    log = synthetic_flight()
    summary = {"scenario": "synthetic", "controller": "amtc", "completed": True, "flight_time_s": 60.0}
    ua = np.where(np.isfinite(log.alpha), 0.9 * log.alpha, np.nan)
    write_report(tmp_path / "plain", log, summary, EVENTS, plan_path=np.zeros((2, 3)), unadapted_alpha=ua, workers=1)
    report.prepare()
    assert set(report._PREPARED) == {name for name, _ in PLOTS} | {"adaptation.svg"}
    write_report(tmp_path / "prepared", log, summary, EVENTS, plan_path=np.zeros((2, 3)), unadapted_alpha=ua, workers=1)
    assert not report._PREPARED  # every skeleton taken
    for p in (tmp_path / "plain").iterdir():
        assert (tmp_path / "prepared" / p.name).read_bytes() == p.read_bytes(), p.name


def _cut_off(monkeypatch: pytest.MonkeyPatch, log: FlightLog, modes_events: list[dict[str, object]]) -> list[str]:
    """Every plot drawn with the report's fixed layout: the texts and legends (tick
    labels, axis labels, titles) that reach beyond the figure's edge, by plot."""
    from amtc.flight import report

    figs: dict[str, object] = {}
    monkeypatch.setattr(report, "_save", lambda fig, path: figs.__setitem__(path.name, fig))
    ua = np.where(np.isfinite(log.alpha), 0.9 * log.alpha, np.nan)
    out = Path("unused")
    report._plot_path3d(log, np.zeros((2, 3)), out / "path3d.svg")
    report._plot_position_error(log, out / "position_error.svg")
    report._plot_speed(log, out / "speed.svg")
    report._plot_heading(log, out / "heading.svg")
    report._plot_modes(log, modes_events, out / "modes.svg")
    report._plot_actuators(log, out / "actuators.svg")
    report._plot_rotor(log, out / "rotor_rpm.svg")
    report._plot_adaptation(log, ua, out / "adaptation.svg")
    bad = []
    for name, fig in figs.items():
        fig.canvas.draw()  # type: ignore[attr-defined]
        r = fig.canvas.get_renderer()  # type: ignore[attr-defined]
        box = fig.bbox  # type: ignore[attr-defined]
        for ax in fig.axes:  # type: ignore[attr-defined]
            tb = ax.get_tightbbox(r)
            if tb.x0 < box.x0 - 0.5 or tb.y0 < box.y0 - 0.5 or tb.x1 > box.x1 + 0.5 or tb.y1 > box.y1 + 0.5:
                bad.append(name)
                break
        plt.close(fig)  # type: ignore[arg-type]
    return bad


def test_the_fixed_layout_cuts_nothing_off(monkeypatch: pytest.MonkeyPatch) -> None:
    """The plots' fixed margins (no tight_layout) hold their tick labels, axis labels,
    titles and legends, also for wide tick labels (values in the ten thousands, negative)
    and a long mode name in the legend; the same check finds the cut with no margins."""
    from amtc.flight import report

    log = synthetic_flight(n=600)
    wide = FlightLog(t_s=log.t_s * 100.0, x=log.x * -100.0, x_d=log.x_d * -100.0, u=log.u * -1000.0,
                     mode=np.where(log.mode == "hover~fwd20", "a_rather_long_mode_name~another_long_one", log.mode),
                     task_id=log.task_id, alpha=log.alpha, saturated=log.saturated,
                     u_min=U_MIN * -1000.0, u_max=U_MAX * -1000.0)
    assert _cut_off(monkeypatch, log, EVENTS) == []
    assert _cut_off(monkeypatch, wide, EVENTS) == []
    monkeypatch.setattr(report, "_MARGINS_IN", (0.0, 0.0, 0.0, 0.0))
    assert "speed.svg" in _cut_off(monkeypatch, log, EVENTS)


def test_fly_report_drawn_by_its_worker_is_the_report_drawn_here(tmp_path: Path, short_design, cli,
                                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    """`amtc fly` draws its report in a process forked before the flight: the files are
    those `write_report_from_files` writes in this process from the same outputs; and
    when that process fails, the command draws the report itself (the same files)."""
    import shutil

    from amtc import flight
    from amtc.cli import app
    from amtc.design import file as designfile
    from amtc.flight import reportproc
    from amtc.flight.metrics import read_events_csv
    from amtc.scenario import load_scenario

    dfile = designfile.save(tmp_path / "d.json", short_design.to_dict())
    drawn_here: list[int] = []  # calls in this process (the worker's are in its own memory)
    real = flight.write_report_from_files
    monkeypatch.setattr(flight, "write_report_from_files", lambda *a, **k: drawn_here.append(1) or real(*a, **k))
    res = cli.invoke(app, ["fly", "hover-short", "--out", str(tmp_path / "a"), "--quiet", "--design", str(dfile)])
    assert res.exit_code in (0, 1), res.output
    assert drawn_here == []  # the worker drew it
    names = [name for name, _ in PLOTS]
    assert all((tmp_path / "a" / n).is_file() for n in [*names, "report.html"])
    here = tmp_path / "here"
    shutil.copytree(tmp_path / "a", here)
    for n in [*names, "adaptation.svg", "report.html"]:
        (here / n).unlink(missing_ok=True)
    import json

    summary = json.loads((here / "summary.json").read_text(encoding="utf-8"))
    real(here, load_scenario("hover-short"), short_design, summary, read_events_csv(here / "events.csv"))
    for p in (here).iterdir():
        assert (tmp_path / "a" / p.name).read_bytes() == p.read_bytes(), p.name

    def broken(*_: object) -> None:
        raise RuntimeError("the worker fails")

    monkeypatch.setattr(reportproc, "_warm_up", broken)  # inherited by the forked worker
    res = cli.invoke(app, ["fly", "hover-short", "--out", str(tmp_path / "b"), "--quiet", "--design", str(dfile)])
    assert res.exit_code in (0, 1), res.output
    assert drawn_here == [1]  # drawn here instead
    for n in names:  # (report.html holds each run's own wall time)
        assert (tmp_path / "b" / n).read_bytes() == (tmp_path / "a" / n).read_bytes(), n
    page = (tmp_path / "b" / "report.html").read_text(encoding="utf-8")
    assert page.count("data:image/svg+xml;base64,") == sum(1 for n in [*names, "adaptation.svg"] if (tmp_path / "a" / n).is_file())
