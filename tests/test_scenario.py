"""Scenario files: parsing, range and cross-field checks, error messages, mission JSON."""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path
from typing import Any

import pytest
import yaml
from amtc.errors import ConfigError
from amtc.scenario import (
    CONTROLLERS,
    DEFAULT_MODES,
    ScenarioError,
    builtin_scenarios,
    load_scenario,
    parse_scenario,
    scenario_from_dict,
)

BASE: dict[str, Any] = {
    "name": "t",
    "vehicle": "rmax",
    "dt_s": 0.02,
    "duration_limit_s": 300,
    "controller": "switched",
    "start": {"position_ned_ft": [0, 0, -50], "heading_deg": 0, "speed_ft_s": 0},
    "geofence": {"radius_ft": 5000, "min_altitude_ft": 10, "max_altitude_ft": 500},
    "sections": [
        {
            "limits": {"max_speed_ft_s": 55, "max_accel_ft_s2": 5},
            "commands": [
                {"hover": {"duration_s": 5}},
                {"goto": {"position_ned_ft": [400, 0, -50], "speed_ft_s": 20}},
                {"goto": {"position_ned_ft": [1500, 0, -50], "speed_ft_s": 50, "heading_mode": "coordinated"}},
                {"hold": {"duration_s": 10}},
                {"goto_hover": {"position_ned_ft": [2200, 300, -60], "heading_deg": 90, "heading_mode": "absolute"}},
            ],
        }
    ],
}


def with_change(path: str, value: Any) -> dict[str, Any]:
    """BASE with the value at a dotted path (indices as ints) replaced; None deletes it."""
    data = copy.deepcopy(BASE)
    parts: list[Any] = [int(p) if p.isdigit() else p for p in path.split(".")]
    node: Any = data
    for part in parts[:-1]:
        node = node[part]
    if value is None:
        del node[parts[-1]]
    else:
        node[parts[-1]] = value
    return data


def error_of(data: Any, source: str = "scenarios/bad.yaml") -> ScenarioError:
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict(data, source_name=source)
    return info.value


def test_base_is_valid_and_defaults_apply() -> None:
    s = scenario_from_dict(BASE)
    assert [(m.name, m.speed_ft_s) for m in s.modes] == [(n, v) for n, v in DEFAULT_MODES]
    assert s.failure_policy.kind == "continue" and s.failure_policy.max_retries == 0
    assert s.wind.steady_ned_ft_s == (0.0, 0.0, 0.0)
    assert s.sections[0].commands[1].kind == "goto"
    assert s.vehicle_path is None


def test_error_message_form_speed_over_section_limit() -> None:
    err = error_of(with_change("sections.0.commands.1.goto.speed_ft_s", 60))
    assert str(err) == (
        "scenarios/bad.yaml: sections[0].commands[1].goto.speed_ft_s = 60: "
        "exceeds the section's max_speed_ft_s 55"
    )
    assert (err.file, err.key_path, err.value) == ("scenarios/bad.yaml", "sections[0].commands[1].goto.speed_ft_s", "60")
    assert isinstance(err, ConfigError) and isinstance(err, ValueError)
    assert "\n" not in str(err)


@pytest.mark.parametrize(
    ("path", "value", "key_path", "reason_part"),
    [
        ("dt_s", 0.0, "dt_s", "greater than 0"),
        ("dt_s", 0.2, "dt_s", "less than or equal to 0.1"),
        ("dt_s", 0.021, "dt_s", "multiple of the plant step"),
        ("dt_s", float("nan"), "dt_s", "finite"),
        ("dt_s", "0.02", "dt_s", "valid number"),
        ("start.position_ned_ft", [0, float("inf"), -50], "start.position_ned_ft[1]", "finite"),
        ("start.position_ned_ft", [0, 0], "start.position_ned_ft", ""),
        ("controller", "pid", "controller", "unknown controller"),
        ("sections.0.commands.1.goto.speed_ft_s", float("nan"), "sections[0].commands[1].goto.speed_ft_s", "finite"),
        ("sections.0.commands.0.hover.duration_s", -1, "sections[0].commands[0].hover.duration_s", "greater than 0"),
        ("sections.0.commands.2.goto.heading_mode", "relative", "sections[0].commands[2].goto.heading_mode", "absolute"),
        ("sections.0.limits.max_accel_ft_s2", 0, "sections[0].limits.max_accel_ft_s2", "greater than 0"),
        ("sections.0.limits.max_speed_ft_s", None, "sections[0].limits.max_speed_ft_s", "required key missing"),
        ("sections.0.commands", [], "sections[0].commands", "at least 1"),
        ("geofence.max_altitude_ft", 5, "geofence.max_altitude_ft", "must exceed min_altitude_ft 10"),
        ("vehicle", "gtmax", "vehicle", "not a built-in vehicle"),
        ("vehicle", "nowhere/vehicle.toml", "vehicle", "not found"),
        ("failure_policy", "panic", "failure_policy", "must be continue"),
        ("failure_policy", {"retry": {"max_retries": 0}}, "failure_policy.retry.max_retries", "at least 1"),
        ("modes", "paper", "modes", "default"),
        ("wind", {"steady_ned_ft_s": [200, 0, 0]}, "wind.steady_ned_ft_s", "100 ft/s"),
    ],
)
def test_range_checks_name_the_key(path: str, value: Any, key_path: str, reason_part: str) -> None:
    err = error_of(with_change(path, value))
    assert err.key_path == key_path, str(err)
    assert reason_part in err.reason, str(err)
    assert str(err).startswith(f"scenarios/bad.yaml: {key_path}")


def test_unknown_keys_are_rejected_everywhere() -> None:
    err = error_of(with_change("sections.0.commands.1.goto.speeed_ft_s", 20))
    assert err.key_path == "sections[0].commands[1].goto.speeed_ft_s" and err.reason == "unknown key"
    err = error_of(with_change("colour", "red"))
    assert err.key_path == "colour"
    err = error_of(with_change("sections.0.commands.1", {"fly": {"speed_ft_s": 3}}))
    assert err.key_path == "sections[0].commands[1].fly"


def test_command_must_be_one_key_mapping() -> None:
    two = {"hover": {"duration_s": 1}, "hold": {"duration_s": 1}}
    err = error_of(with_change("sections.0.commands.0", two))
    assert err.key_path == "sections[0].commands[0]" and "one-key mapping" in err.reason


def test_geofence_checks_use_distance_from_start() -> None:
    # 3000 ft east of a start at north 4000: 5000 ft from the start, on the boundary: accepted.
    data = with_change("start.position_ned_ft", [4000, 0, -50])
    data["sections"][0]["commands"] = [{"goto": {"position_ned_ft": [4000, 5000, -50], "speed_ft_s": 20}}]
    scenario_from_dict(data)
    data["sections"][0]["commands"] = [{"goto": {"position_ned_ft": [4000, 5000.5, -50], "speed_ft_s": 20}}]
    err = error_of(data)
    assert err.key_path == "sections[0].commands[0].goto.position_ned_ft"
    assert "outside the geofence" in err.reason and err.value == "[4000, 5000.5, -50]"
    # Altitude band: −z must be within [10, 500].
    for z, ok in ((-10, True), (-500, True), (-9.9, False), (-500.1, False), (5, False)):
        data = with_change("sections.0.commands.4.goto_hover.position_ned_ft", [2200, 300, z])
        if ok:
            scenario_from_dict(data)
        else:
            assert "altitude" in error_of(data).reason
    assert error_of(with_change("start.position_ned_ft", [0, 0, 0])).key_path == "start.position_ned_ft"


def test_events_sorted_within_limit_and_checked() -> None:
    replan = {"how": "append", "sections": [{"limits": {"max_speed_ft_s": 30, "max_accel_ft_s2": 3},
                                            "commands": [{"goto": {"position_ned_ft": [0, 0, -50], "speed_ft_s": 10}}]}]}
    ok = with_change("events", [{"at_s": 10, "replan": replan}, {"at_s": 20, "replan": {"how": "clear"}},
                                {"at_s": 20, "adaptation": {"control": False}}, {"at_s": 30, "controller": "hover-lqr"}])
    s = scenario_from_dict(ok)
    assert json.loads(s.replan_json(1)) == {"geofence": BASE["geofence"], "sections": []}
    assert json.loads(s.replan_json(0))["sections"][0]["commands"] == [
        {"goto": {"position_ned_ft": [0, 0, -50], "speed_ft_s": 10}}]
    unsorted = with_change("events", [{"at_s": 20, "replan": replan}, {"at_s": 10, "replan": replan}])
    err = error_of(unsorted)
    assert err.key_path == "events[1].at_s" and "not sorted" in err.reason
    late = with_change("events", [{"at_s": 301, "replan": replan}])
    assert "duration_limit_s 300" in error_of(late).reason
    bad = copy.deepcopy(replan)
    bad["sections"][0]["commands"][0]["goto"]["speed_ft_s"] = 40
    err = error_of(with_change("events", [{"at_s": 1, "replan": bad}]))
    assert err.key_path == "events[0].replan.sections[0].commands[0].goto.speed_ft_s"
    err = error_of(with_change("events", [{"at_s": 1, "replan": {"how": "clear", "sections": replan["sections"]}}]))
    assert err.key_path == "events[0].replan.sections"
    err = error_of(with_change("events", [{"at_s": 1, "replan": {"how": "replace_now"}}]))
    assert err.key_path == "events[0].replan.sections"
    err = error_of(with_change("events", [{"at_s": 1, "controller": "magic"}]))
    assert err.key_path == "events[0].controller"


def test_failure_policy_forms() -> None:
    assert scenario_from_dict(with_change("failure_policy", "retry")).failure_policy.max_retries == 1
    fp = scenario_from_dict(with_change("failure_policy", {"retry": {"max_retries": 3}})).failure_policy
    assert (fp.kind, fp.max_retries) == ("retry", 3)
    assert scenario_from_dict(with_change("failure_policy", "hover")).failure_policy.kind == "hover"


def test_custom_modes_checked() -> None:
    modes = [{"name": "hover", "speed_ft_s": 0, "q": [1.0] * 13, "r": [1.0] * 5, "sigma": {"vx_ft_s": 0.1}},
             {"name": "fast", "speed_ft_s": 40}]
    s = scenario_from_dict(with_change("modes", modes))
    assert s.modes[0].sigma == {"vx_ft_s": 0.1} and s.modes[1].q is None
    assert error_of(with_change("modes", [modes[0], {**modes[1], "speed_ft_s": 0}])).key_path == "modes[1].speed_ft_s"
    assert error_of(with_change("modes", [modes[0], {**modes[1], "name": "hover"}])).key_path == "modes[1].name"
    assert error_of(with_change("modes", [{**modes[0], "q": [1.0] * 12}])).key_path == "modes[0].q"
    assert error_of(with_change("modes", [{**modes[0], "r": [1.0, 1, 1, 1, 0]}])).key_path == "modes[0].r[4]"
    assert error_of(with_change("modes", [{**modes[0], "sigma": {"speed": 1.0}}])).key_path == "modes[0].sigma.speed"
    assert error_of(with_change("modes", [{**modes[0], "name": "a~b"}])).key_path == "modes[0].name"


def test_mission_json_has_only_written_keys() -> None:
    s = scenario_from_dict(BASE)
    mission = json.loads(s.mission_json())
    assert list(mission) == ["geofence", "sections"]
    # Same content as the file (numbers compare equal as floats), no defaults added.
    assert mission == {"geofence": BASE["geofence"], "sections": BASE["sections"]}
    assert "heading_deg" not in mission["sections"][0]["commands"][1]["goto"]


def test_controllers_tuple_is_the_one_source() -> None:
    for name in CONTROLLERS:
        assert scenario_from_dict(with_change("controller", name)).controller == name


def test_builtins_load_and_paper_is_the_reference_mission() -> None:
    names = builtin_scenarios()
    assert {"paper", "hover-short"} <= set(names)
    for name in names:
        assert load_scenario(name).name == name
    paper = load_scenario("paper")
    cmds = [c for sec in paper.sections for c in sec.commands]
    speeds = [c.body.speed_ft_s for c in cmds if c.kind == "goto"]
    assert speeds == [20.0, 50.0, 20.0]  # up through both transitions, down through both
    assert cmds[0].kind == "hover" and cmds[-1].kind in ("hover", "goto_hover")
    modes = {getattr(c.body, "heading_mode", None) for c in cmds}
    assert {"absolute", "coordinated"} <= modes
    alts = [-c.body.position_ned_ft[2] for c in cmds if hasattr(c.body, "position_ned_ft")]
    assert all(50 <= a <= 60 for a in alts)
    # Rough flight time: hovers/holds plus path length at a mean of the leg's speeds.
    pos = paper.start.position_ned_ft
    total_s, speed_prev = 0.0, 0.0
    for c in cmds:
        b = c.body
        if hasattr(b, "duration_s"):
            total_s += b.duration_s
        if hasattr(b, "position_ned_ft"):
            dist = math.dist(pos, b.position_ned_ft)
            end = getattr(b, "speed_ft_s", None) if c.kind == "goto" else 0.0
            cruise = b.speed_ft_s or 10.0
            total_s += dist / max(0.5 * (speed_prev + cruise), 1.0)
            total_s += getattr(b, "hover_s", 0.0) or 0.0
            pos, speed_prev = b.position_ned_ft, end or 0.0
    assert 150 <= total_s <= 250, total_s


def test_load_file_relative_vehicle_and_yaml_errors(tmp_path: Path) -> None:
    (tmp_path / "v").mkdir()
    # A real vehicle file: the scenario's plausibility check reads it at load.
    from amtc import _core

    (tmp_path / "v" / "heavy.toml").write_text("# vehicle\n" + _core.Helicopter.builtin("rmax").to_toml())
    data = with_change("vehicle", "v/heavy.toml")
    f = tmp_path / "s.yaml"
    f.write_text(yaml.safe_dump(data))
    s = load_scenario(f)
    assert s.vehicle_path == (tmp_path / "v" / "heavy.toml").resolve()
    assert s.source == str(f)
    f.write_text("name: t\nvehicle: rmax\nstart: {position_ned_ft: [0, 0\n")
    with pytest.raises(ScenarioError) as info:
        load_scenario(f)
    assert str(info.value).startswith(f"{f}:") and info.value.line is not None
    f.write_text("name: t\nname: u\n")
    with pytest.raises(ScenarioError) as info:
        load_scenario(f)
    assert info.value.line == 2 and "duplicate key" in str(info.value)
    with pytest.raises(ScenarioError, match="no such file"):
        load_scenario(tmp_path / "missing.yaml")
    with pytest.raises(ScenarioError, match="mapping"):
        parse_scenario("- 1\n- 2\n")
