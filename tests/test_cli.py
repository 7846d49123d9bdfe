"""The ``amtc`` command line: exit codes, one-line errors naming the key, JSON outputs.

Exit status (README): 0 success; 1 a trim that does not exist or a flight that did not
complete; 2 a bad scenario, file or option, with a one-line ``amtc: error: …`` message.
"""

from __future__ import annotations

import copy
import importlib.resources
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from amtc import _core, design
from amtc.cli import app
from typer.testing import CliRunner


def hover_short() -> dict[str, Any]:
    text = importlib.resources.files("amtc").joinpath("scenario/builtin/hover-short.yaml").read_text()
    return yaml.safe_load(text)


def one_line_error(res: Any) -> str:
    err = res.stderr.strip()
    assert err.startswith("amtc: error: "), res.stderr
    assert "\n" not in err, res.stderr
    assert "Traceback" not in res.stderr
    return err


def fly_file(cli: CliRunner, tmp_path: Path, data: dict[str, Any] | str, *extra: str) -> Any:
    scen = tmp_path / "scenario.yaml"
    scen.write_text(data if isinstance(data, str) else yaml.safe_dump(data))
    out = tmp_path / "out"
    return cli.invoke(app, ["fly", str(scen), "--out", str(out), "--quiet", *extra])


def modified(path: str, value: Any) -> dict[str, Any]:
    """hover-short with the value at a dotted path (ints index lists) replaced."""
    data = copy.deepcopy(hover_short())
    parts: list[Any] = [int(p) if p.isdigit() else p for p in path.split(".")]
    node = data
    for p in parts[:-1]:
        node = node[p]
    node[parts[-1]] = value
    return data


# ---------------------------------------------------------------- bad scenarios


@pytest.mark.parametrize(
    ("path", "value", "key", "why"),
    [
        ("start.colour", "red", "start.colour", "unknown key"),
        ("sections.0.commands.1.goto.speed_ft_s", 20, "sections[0].commands[1].goto.speed_ft_s", "max_speed_ft_s"),
        ("sections.0.commands.1.goto.position_ned_ft", [5000, 0, -50], "sections[0].commands[1].goto.position_ned_ft", "geofence"),
        ("sections.0.commands.2.goto_hover.position_ned_ft", [150, 0, -500], "sections[0].commands[2].goto_hover.position_ned_ft", "altitude"),
        ("controller", "pid", "controller", "unknown controller"),
    ],
)
def test_bad_scenario_exits_2_naming_the_key(cli: CliRunner, tmp_path: Path, path: str, value: Any, key: str, why: str) -> None:
    res = fly_file(cli, tmp_path, modified(path, value))
    assert res.exit_code == 2
    err = one_line_error(res)
    assert key in err and why in err
    assert "scenario.yaml" in err
    assert not (tmp_path / "out").exists()  # nothing flown, nothing written


def test_nan_in_yaml_exits_2(cli: CliRunner, tmp_path: Path) -> None:
    text = importlib.resources.files("amtc").joinpath("scenario/builtin/hover-short.yaml").read_text()
    assert "hover: {duration_s: 20}" in text
    res = fly_file(cli, tmp_path, text.replace("hover: {duration_s: 20}", "hover: {duration_s: .nan}"))
    assert res.exit_code == 2
    err = one_line_error(res)
    assert "sections[0].commands[0].hover.duration_s" in err and "nan" in err.lower()


def test_unknown_controller_option_exits_2(cli: CliRunner, tmp_path: Path) -> None:
    res = cli.invoke(app, ["fly", "hover-short", "--controller", "pid", "--out", str(tmp_path / "out"), "--quiet"])
    assert res.exit_code == 2
    err = one_line_error(res)
    assert "--controller" in err and "pid" in err


def test_unknown_scenario_exits_2(cli: CliRunner, tmp_path: Path) -> None:
    res = cli.invoke(app, ["fly", "no-such-mission", "--out", str(tmp_path / "out"), "--quiet"])
    assert res.exit_code == 2
    assert "no-such-mission" in one_line_error(res)


# ---------------------------------------------------------------- trim


def test_trim_json(cli: CliRunner, heli: Any) -> None:
    res = cli.invoke(app, ["trim", "--speed", "20", "--json"])
    assert res.exit_code == 0, res.stderr
    out = json.loads(res.stdout)
    for key in ("speed_ft_s", "x", "u", "residual", "power_hp", "throttle"):
        assert key in out, key
    assert len(out["x"]) == 13 and len(out["u"]) == 5
    assert out["speed_ft_s"] == 20.0
    assert out["residual"] <= design.TRIM_TOLERANCE
    assert out["throttle"] == out["u"][0]
    # The printed trim is an equilibrium of the model (checked here, not trusted).
    xdot = heli.derivatives(np.array(out["x"]), np.array(out["u"]))
    assert np.max(np.abs(xdot[6:12])) < 1e-7
    assert out["power_hp"] == pytest.approx(heli.diagnostics(np.array(out["x"]), np.array(out["u"]))["shaft_power_hp"], rel=1e-12)


def test_trim_json_heading_and_climb(cli: CliRunner) -> None:
    level = json.loads(cli.invoke(app, ["trim", "--speed", "20", "--json"]).stdout)
    res = cli.invoke(app, ["trim", "--speed", "20", "--heading", "135", "--climb", "5", "--json"])
    assert res.exit_code == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["x"][8] == pytest.approx(-5.0)
    assert out["x"][5] == pytest.approx(np.radians(135.0))
    assert out["power_hp"] > level["power_hp"]


@pytest.mark.parametrize("args", [["--climb", "40"], ["--speed", "200"]])
def test_infeasible_trim_exits_1(cli: CliRunner, args: list[str]) -> None:
    res = cli.invoke(app, ["trim", *args, "--json"])
    assert res.exit_code == 1
    assert res.stdout == ""
    err = one_line_error(res)
    assert "trim" in err or "speed_ft_s" in err


def test_weak_engine_vehicle_exits_1_with_reason(cli: CliRunner, tmp_path: Path) -> None:
    text = _core.Helicopter.builtin("rmax").to_toml()
    assert "max_power_hp = 21.0" in text
    path = tmp_path / "weak.toml"
    path.write_text(text.replace("max_power_hp = 21.0", "max_power_hp = 5.0"))
    res = cli.invoke(app, ["trim", "--vehicle", str(path)])
    assert res.exit_code == 1
    err = one_line_error(res)
    assert "throttle" in err and "maximum" in err


@pytest.mark.parametrize(
    ("old", "new", "key"),
    [
        ("weight_lb = 207.0", "weight_lb = -207.0", "mass.weight_lb"),
        ("weight_lb = 207.0", "weight_lb = nan", "mass.weight_lb"),
        ("[mass]\n", "[mass]\nwingspan_ft = 3.0\n", "wingspan_ft"),
    ],
)
def test_bad_vehicle_file_exits_2(cli: CliRunner, tmp_path: Path, old: str, new: str, key: str) -> None:
    text = _core.Helicopter.builtin("rmax").to_toml()
    assert old in text
    path = tmp_path / "bad.toml"
    path.write_text(text.replace(old, new, 1))
    res = cli.invoke(app, ["trim", "--vehicle", str(path)])
    assert res.exit_code == 2
    err = one_line_error(res)
    assert key in err and str(path) in err


def test_bad_trim_option_exits_2(cli: CliRunner) -> None:
    res = cli.invoke(app, ["trim", "--speed", "nan"])
    assert res.exit_code == 2
    assert "--speed = nan" in one_line_error(res)  # the option as typed, checked before any work


# ---------------------------------------------------------------- linearize


def test_linearize_json(cli: CliRunner, hover_trim: design.Trim) -> None:
    res = cli.invoke(app, ["linearize", "--speed", "0", "--json"])
    assert res.exit_code == 0, res.stderr
    out = json.loads(res.stdout)
    A, B = np.array(out["A"]), np.array(out["B"])
    assert A.shape == (13, 13) and B.shape == (13, 5)
    A_ref, B_ref = design.linearize(hover_trim.x, hover_trim.u)
    np.testing.assert_allclose(A, A_ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(B, B_ref, rtol=0, atol=1e-12)
    eig = out["eigenvalues"]
    assert len(eig) == 13 and all(len(p) == 2 for p in eig)
    got = np.sort_complex(np.array([complex(re, im) for re, im in eig]))
    np.testing.assert_allclose(got, np.sort_complex(np.linalg.eigvals(A)), atol=1e-9)
    # The hover phugoid shows in the printed eigenvalues.
    assert any(abs(complex(re, im)) < 1.0 and abs(im) > 1e-3 and re > 0.0 for re, im in eig)


def test_linearize_json_with_dt(cli: CliRunner) -> None:
    out = json.loads(cli.invoke(app, ["linearize", "--speed", "50", "--dt", "0.02", "--json"]).stdout)
    Phi, Gamma = design.discretize(np.array(out["A"]), np.array(out["B"]), 0.02)
    np.testing.assert_allclose(np.array(out["Phi"]), Phi, atol=1e-12)
    np.testing.assert_allclose(np.array(out["Gamma"]), Gamma, atol=1e-12)


def test_hold_json(cli: CliRunner) -> None:
    res = cli.invoke(app, ["hold", "--speed", "20", "--seconds", "10", "--json"])
    assert res.exit_code == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["seconds"] == pytest.approx(10.0)
    assert out["final"]["position_ft"] < 0.5
    assert out["max"]["position_ft"] >= 5.0 - 1e-9
