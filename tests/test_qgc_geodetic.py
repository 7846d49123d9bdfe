"""QGroundControl missions (.plan, QGC WPL 110) and geodetic scenario files (issue 15)."""

from __future__ import annotations

import copy
import importlib.resources
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from amtc import flight
from amtc.cli import app
from amtc.scenario import ScenarioError, load_scenario, scenario_from_dict
from amtc.scenario.geodetic import FT_PER_M, Home
from amtc.scenario.qgc import fence_radius_ft, plan_to_scenario_dict

PLAN = Path(__file__).resolve().parents[1] / "docs" / "missions" / "campus-loop.plan"
R_EARTH_M = 6371008.8  # mean Earth radius (IUGG), for the independent haversine check


def _plan() -> dict[str, Any]:
    return json.loads(PLAN.read_text())


def _write(tmp_path: Path, doc: dict[str, Any] | str, name: str = "m.plan") -> Path:
    p = tmp_path / name
    p.write_text(doc if isinstance(doc, str) else json.dumps(doc, indent=2))
    return p


def _haversine_m(lat1: float, lon1: float, lat2: float, lon2: float) -> float:
    p1, p2 = math.radians(lat1), math.radians(lat2)
    dp, dl = p2 - p1, math.radians(lon2 - lon1)
    a = math.sin(dp / 2) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(dl / 2) ** 2
    return 2 * R_EARTH_M * math.asin(math.sqrt(a))


def test_ned_geodetic_round_trip_and_distances() -> None:
    home = Home(33.7756, -84.3963, 984.0)
    rng = np.random.default_rng(3)
    for _ in range(50):
        n, e, d = rng.uniform(-6000, 6000), rng.uniform(-6000, 6000), rng.uniform(-400, 0)
        lat, lon, alt = home.to_geodetic(n, e, d)
        back = home.to_ned_ft(lat, lon, alt)
        np.testing.assert_allclose(back, (n, e, d), atol=1e-6)
        # Horizontal distance against the haversine on a sphere (ellipsoid vs sphere: < 0.5 %).
        dist_ft = _haversine_m(home.lat_deg, home.lon_deg, lat, lon) * FT_PER_M
        assert dist_ft == pytest.approx(math.hypot(n, e), rel=5e-3)
        # North is north: latitude grows with n, longitude with e.
        assert (lat > home.lat_deg) == (n > 0) and (lon > home.lon_deg) == (e > 0)


def test_shipped_plan_imports_and_flies_to_completion(tmp_path: Path, cli: Any, short_design: flight.Design) -> None:
    out = tmp_path / "campus.yaml"
    res = cli.invoke(app, ["import", str(PLAN), "-o", str(out)])
    assert res.exit_code == 0, res.stderr
    from_yaml = load_scenario(out)
    from_plan = load_scenario(str(PLAN))
    assert from_yaml.sections == from_plan.sections and from_yaml.start == from_plan.start
    assert from_yaml.home == from_plan.home
    doc = _plan()
    home = doc["mission"]["plannedHomePosition"]
    assert (from_plan.home.lat_deg, from_plan.home.lon_deg) == (home[0], home[1])
    assert from_plan.home.alt_ft == pytest.approx(home[2] * FT_PER_M)
    # Items: takeoff, wp, speed, wp, speed, wp(hold 5 s), loiter 10 s, land -> 6 commands.
    cmds = from_plan.sections[0].commands
    assert [c.kind for c in cmds] == ["hover", "goto", "goto", "goto_hover", "goto_hover", "goto_hover"]
    items = doc["mission"]["items"]
    assert cmds[1].body.speed_ft_s == pytest.approx(doc["mission"]["hoverSpeed"] * FT_PER_M)
    assert cmds[2].body.speed_ft_s == pytest.approx(items[2]["params"][1] * FT_PER_M)
    assert cmds[3].body.speed_ft_s == pytest.approx(items[4]["params"][1] * FT_PER_M)
    assert cmds[3].body.hover_s == items[5]["params"][0] and cmds[4].body.hover_s == items[6]["params"][0]
    # Waypoint positions: distance from home as the haversine gives it, altitude above home.
    for c, it in zip(cmds[1:5], [items[1], items[3], items[5], items[6]]):
        lat, lon, alt = it["params"][4:7]
        p = c.body.position_ned_ft
        assert math.hypot(p[0], p[1]) == pytest.approx(_haversine_m(home[0], home[1], lat, lon) * FT_PER_M, rel=5e-3)
        assert -p[2] == pytest.approx(alt * FT_PER_M, abs=1e-3)
    # Landing: a hover over the landing point at the altitude flown there.
    assert cmds[5].body.position_ned_ft[2] == cmds[4].body.position_ned_ft[2]
    # Start: in hover at home at the take-off altitude.
    assert from_plan.start.position_ned_ft == (0.0, 0.0, pytest.approx(-items[0]["params"][6] * FT_PER_M, abs=1e-3))
    # The fence: the plan's inclusion circle about home (2000 m).
    assert from_plan.geofence.radius_ft == pytest.approx(2000 * FT_PER_M, rel=1e-9)
    r = flight.fly(from_plan, design_result=short_design, out_dir=tmp_path / "fly", report=False, log_format="csv")
    assert r.completed, r.summary["reason"]
    assert r.summary["tasks"]["failed"] == 0
    end = np.asarray(cmds[5].body.position_ned_ft)
    assert np.linalg.norm(r.log.x[-1, 0:3] - end) < 5.0


def test_wpl_file_reads_as_the_same_mission(tmp_path: Path) -> None:
    doc = _plan()
    home = doc["mission"]["plannedHomePosition"]
    lines = ["QGC WPL 110", "\t".join(["0", "1", "0", "16", "0", "0", "0", "0", *map(repr, home), "1"])]
    # A WPL file has no hoverSpeed: the plan's goes first as a DO_CHANGE_SPEED.
    speed = doc["mission"]["hoverSpeed"]
    lines.append("\t".join(["1", "0", "2", "178", "1", str(speed), "-1", "0", "0", "0", "0", "1"]))
    for i, it in enumerate(doc["mission"]["items"], start=2):
        p = [0.0 if v is None else v for v in it["params"]]
        if it["params"][3] is None:
            p[3] = "nan"
        lines.append("\t".join([str(i), "0", str(it["frame"]), str(it["command"]), *map(str, p), "1"]))
    wpl = _write(tmp_path, "\n".join(lines) + "\n", "m.waypoints")
    a, _ = plan_to_scenario_dict(PLAN)
    b, _ = plan_to_scenario_dict(wpl)
    assert a["sections"] == b["sections"] and a["start"] == b["start"] and a["home"] == b["home"]


def _import_error(cli: Any, tmp_path: Path, doc: dict[str, Any] | str) -> str:
    src = _write(tmp_path, doc)
    out = tmp_path / "out.yaml"
    res = cli.invoke(app, ["import", str(src), "-o", str(out)])
    assert res.exit_code == 2, (res.stdout, res.stderr)
    err = res.stderr.strip()
    assert err.startswith("amtc: error: ") and "\n" not in err and "Traceback" not in res.stderr
    assert not out.exists() and not (tmp_path / "out.yaml.part").exists()  # nothing half-imported
    fly = cli.invoke(app, ["fly", str(src), "--out", str(tmp_path / "fly"), "--quiet"])
    assert fly.exit_code == 2 and fly.stderr.strip() == err
    return err


def test_unsupported_command_exits_2_naming_index_and_id(tmp_path: Path, cli: Any) -> None:
    doc = _plan()
    doc["mission"]["items"].insert(3, {"autoContinue": True, "command": 177, "doJumpId": 9, "frame": 2,
                                       "params": [1, 2, 0, 0, 0, 0, 0], "type": "SimpleItem"})
    err = _import_error(cli, tmp_path, doc)
    assert "mission.items[3]" in err and "177" in err and "DO_JUMP" in err


@pytest.mark.parametrize(
    ("change", "expect"),
    [
        (lambda d: d["mission"].pop("plannedHomePosition"), "plannedHomePosition"),
        (lambda d: d["mission"]["items"][1].update(type="ComplexItem", complexItemType="survey"), "mission.items[1]"),
        (lambda d: d["mission"]["items"][1].update(frame=10), "mission.items[1].frame"),
        (lambda d: d["mission"]["items"][1]["params"].__setitem__(1, 0.5), "mission.items[1].params[1]"),
        (lambda d: d["mission"]["items"][1]["params"].pop(), "mission.items[1].params"),
        (lambda d: d["geoFence"]["circles"][0].update(inclusion=False), "geoFence.circles[0].inclusion"),
        (lambda d: d["geoFence"]["circles"][0]["circle"].update(radius=300), "mission item 3"),
        (lambda d: d.update(fileType="Mission"), "fileType"),
    ],
)
def test_bad_plans_exit_2_naming_the_item(tmp_path: Path, cli: Any, change: Any, expect: str) -> None:
    doc = _plan()
    change(doc)
    assert expect in _import_error(cli, tmp_path, doc)


def test_malformed_file_exits_2_naming_the_line(tmp_path: Path, cli: Any) -> None:
    text = PLAN.read_text()
    err = _import_error(cli, tmp_path, text[: len(text) // 2])
    assert "line " in err and "not JSON" in err


def test_fence_zones_map_to_the_largest_circle_about_home() -> None:
    home = Home(47.0, 8.0, 1500.0)

    def ll(n_m: float, e_m: float) -> list[float]:
        lat, lon, _ = home.to_geodetic(n_m * FT_PER_M, e_m * FT_PER_M, 0.0)
        return [lat, lon]

    # A square ±1000 m north/east with home 200 m off its centre: the nearest edge is 800 m.
    square = [ll(800, -1000), ll(800, 1000), ll(-1200, 1000), ll(-1200, -1000)]
    r = fence_radius_ft({"polygons": [{"polygon": square, "inclusion": True, "version": 1}]}, home)
    assert r == pytest.approx(800 * FT_PER_M, rel=1e-3)
    # A circle of 500 m whose centre is 100 m north of home: 400 m about home.
    circle = {"circle": {"center": ll(100, 0), "radius": 500}, "inclusion": True, "version": 1}
    assert fence_radius_ft({"circles": [circle]}, home) == pytest.approx(400 * FT_PER_M, rel=1e-3)
    # Both: inside at least one zone, so the larger.
    both = {"circles": [circle], "polygons": [{"polygon": square, "inclusion": True}]}
    assert fence_radius_ft(both, home) == pytest.approx(800 * FT_PER_M, rel=1e-3)
    # Home outside a zone: refused.
    from amtc.scenario.qgc import PlanError

    far = {"circle": {"center": ll(3000, 0), "radius": 500}, "inclusion": True}
    with pytest.raises(PlanError, match="outside"):
        fence_radius_ft({"circles": [far]}, home)


# ------------------------------------------------------------------ geodetic scenarios


def _hover_short() -> dict[str, Any]:
    text = importlib.resources.files("amtc").joinpath("scenario/builtin/hover-short.yaml").read_text()
    return yaml.safe_load(text)


def test_geodetic_waypoints_convert_once_at_load() -> None:
    ned = _hover_short()
    home = Home(33.7756, -84.3963, 1000.0)
    geo = copy.deepcopy(ned)
    geo["home"] = {"lat_deg": home.lat_deg, "lon_deg": home.lon_deg, "alt_ft": home.alt_ft}
    for c in geo["sections"][0]["commands"]:
        (kind, body), = c.items()
        if "position_ned_ft" in body:
            lat, lon, alt = home.to_geodetic(*body.pop("position_ned_ft"))
            body.update(lat_deg=lat, lon_deg=lon, alt_ft=alt)
    a = scenario_from_dict(ned)
    b = scenario_from_dict(geo)
    assert b.home is not None and b.home.alt_ft == 1000.0
    for ca, cb in zip(a.sections[0].commands, b.sections[0].commands):
        if hasattr(ca.body, "position_ned_ft"):
            np.testing.assert_allclose(cb.body.position_ned_ft, ca.body.position_ned_ft, atol=1e-6)
    assert json.loads(b.mission_json())["sections"][0]["commands"][1]["goto"].keys() == {"position_ned_ft", "speed_ft_s"}


@pytest.mark.parametrize(
    ("edit", "key"),
    [
        (lambda d: d["sections"][0]["commands"][1]["goto"].update(lat_deg=33.0, lon_deg=-84.0, alt_ft=1050.0),
         "sections[0].commands[1].goto.position_ned_ft"),
        (lambda d: (d["sections"][0]["commands"][1]["goto"].pop("position_ned_ft"),
                    d["sections"][0]["commands"][1]["goto"].update(lat_deg=33.0, lon_deg=-84.0, alt_ft=1050.0)),
         "sections[0].commands[1].goto.lat_deg"),
        (lambda d: d.update(home={"lat_deg": 95.0, "lon_deg": 0.0, "alt_ft": 0.0}), "home.lat_deg"),
        (lambda d: d.update(home={"lat_deg": float("nan"), "lon_deg": 0.0, "alt_ft": 0.0}), "home.lat_deg"),
    ],
)
def test_bad_geodetic_input_names_the_key(edit: Any, key: str) -> None:
    d = _hover_short()
    edit(d)
    with pytest.raises(ScenarioError) as exc:
        scenario_from_dict(d, source_name="s.yaml")
    assert exc.value.key_path == key, str(exc.value)
