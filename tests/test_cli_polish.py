"""The command line says what it does: flags shown as flags, linearize's A and B, hold's
tables, every command in the README, version and scenario hash in summary.json, aligned
scenario list, the speed-envelope warning, progress only on a terminal and the wall time of
the whole command in fly's summary line.
"""

from __future__ import annotations

import json
import re
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from amtc import __version__, design
from amtc.cli import app
from amtc.cli import progress as prog
from amtc.flight import duration_limit_s, fly
from amtc.flight.provenance import scenario_hash
from amtc.scenario import builtin_scenarios, load_scenario, parse_scenario, scenario_from_dict
from amtc.scenario.envelope import ScenarioWarning, speed_envelope, speed_envelope_warnings
from typer.main import get_command
from typer.testing import CliRunner

ROOT = Path(__file__).resolve().parent.parent


def all_commands() -> list[tuple[list[str], Any]]:
    """Every (path, command) of the ``amtc`` app, sub-commands of groups included."""
    out: list[tuple[list[str], Any]] = []

    def walk(path: list[str], cmd: Any) -> None:
        if hasattr(cmd, "commands"):  # a group (Typer's own click)
            for name, sub in cmd.commands.items():
                walk([*path, name], sub)
        else:
            out.append((path, cmd))

    walk([], get_command(app))
    return out


# ---------------------------------------------------------------- flags


def _annotation(p: Any) -> Any:
    """The Python type of a Typer parameter (``Optional[bool]`` → ``bool``)."""
    ann = p.type_descriptor.annotation
    args = [a for a in getattr(ann, "__args__", ()) if a is not type(None)]
    return args[0] if len(args) == 1 else ann


def test_every_boolean_option_is_a_flag_and_its_help_shows_no_value(cli: CliRunner) -> None:
    seen_flags = 0
    for path, cmd in all_commands():
        for p in cmd.params:
            if p.opts[0].startswith("--") and _annotation(p) is bool:
                assert p.is_flag, f"amtc {' '.join(path)} {p.opts}: a boolean option that takes a value"
                seen_flags += 1
        res = cli.invoke(app, [*path, "--help"], terminal_width=200)
        assert res.exit_code == 0, (path, res.output)
        assert "<bool>" not in res.stdout, f"amtc {' '.join(path)} --help:\n{res.stdout}"
        # Options with a value still show their type.
        if any(p.opts[0].startswith("--") and _annotation(p) is float for p in cmd.params):
            assert "<float>" in res.stdout, path
    assert seen_flags >= 10
    help_trim = cli.invoke(app, ["trim", "--help"], terminal_width=200).stdout
    assert re.search(r"--json\s+Print one JSON object", help_trim), help_trim
    # A flag takes no value: `--json true` is an extra argument, an error (exit 2).
    assert cli.invoke(app, ["trim", "--json", "true"]).exit_code == 2


# ---------------------------------------------------------------- linearize, hold, scenarios


def parse_matrix(text: str, title: str, rows: tuple[str, ...], cols: tuple[str, ...]) -> np.ndarray:
    lines = text.splitlines()
    start = next(i for i, ln in enumerate(lines) if ln.strip().startswith(title))
    header = lines[start + 1].split()
    assert tuple(header) == cols, header
    M = []
    for k, name in enumerate(rows):
        parts = lines[start + 2 + k].split()
        assert parts[0] == name, parts
        M.append([float(v) for v in parts[1:]])
    return np.array(M)


def test_linearize_prints_A_and_B_as_its_help_promises(cli: CliRunner) -> None:
    assert "A, B" in cli.invoke(app, ["linearize", "--help"]).stdout
    res = cli.invoke(app, ["linearize", "--speed", "20"])
    assert res.exit_code == 0, res.stderr
    ref = json.loads(cli.invoke(app, ["linearize", "--speed", "20", "--json"]).stdout)
    A = parse_matrix(res.stdout, "A at 20 ft/s", design.STATE_NAMES, design.STATE_NAMES)
    B = parse_matrix(res.stdout, "B at 20 ft/s", design.STATE_NAMES, design.INPUT_NAMES)
    # Printed to 4 significant digits.
    np.testing.assert_allclose(A, np.array(ref["A"]), rtol=1e-3, atol=1e-12)
    np.testing.assert_allclose(B, np.array(ref["B"]), rtol=1e-3, atol=1e-12)
    assert np.abs(B).max() > 1.0  # a real B, not zeros
    assert "eigenvalues of A" in res.stdout


def test_hold_prints_tables_unless_json(cli: CliRunner) -> None:
    res = cli.invoke(app, ["hold", "--speed", "20", "--seconds", "5"])
    assert res.exit_code == 0, res.stderr
    with pytest.raises(json.JSONDecodeError):
        json.loads(res.stdout)
    ref = json.loads(cli.invoke(app, ["hold", "--speed", "20", "--seconds", "5", "--json"]).stdout)
    for label, key in (("position (ft)", "position_ft"), ("speed (ft/s)", "speed_ft_s"), ("heading (°)", "heading_deg")):
        line = next(ln for ln in res.stdout.splitlines() if label in ln)
        final, mx = [float(v) for v in re.findall(r"[-+]?\d[\d.]*(?:e[-+]?\d+)?", line.split(label)[1])]
        assert final == pytest.approx(ref["final"][key], rel=1e-3, abs=1e-12)
        assert mx == pytest.approx(ref["max"][key], rel=1e-3)


def test_scenarios_are_listed_aligned(cli: CliRunner) -> None:
    lines = cli.invoke(app, ["scenarios"]).stdout.strip().splitlines()
    names = builtin_scenarios()
    assert [ln.split()[0] for ln in lines] == names
    starts = {ln.index(load_scenario(n).description or "") for ln, n in zip(lines, names)}
    assert len(starts) == 1 and starts.pop() >= max(map(len, names)) + 1


def test_every_command_is_in_the_readme() -> None:
    readme = (ROOT / "README.md").read_text()
    for path, _ in all_commands():
        assert f"amtc {' '.join(path)}" in readme, f"amtc {' '.join(path)} is not in README.md"


# ---------------------------------------------------------------- provenance


def test_scenario_hash_follows_the_values_not_the_text() -> None:
    text = (ROOT / "python/amtc/scenario/builtin/hover-short.yaml").read_text()
    sc = parse_scenario(text, source_name="a")
    # Comments, key order, 5 vs 5.0 and defaults written out do not change it …
    data = yaml.safe_load(text)
    data = dict(reversed(list(data.items())))
    data["failure_policy"] = "continue"
    data["adaptation"] = {"control": True, "plant": True, "horizon": 30}
    same = scenario_from_dict(data, source_name="b")
    assert scenario_hash(same) == scenario_hash(sc)
    assert re.fullmatch(r"sha256:[0-9a-f]{64}", scenario_hash(sc))
    # … a value does.
    data["sections"][0]["commands"][0]["hover"]["duration_s"] = 21.0
    assert scenario_hash(scenario_from_dict(data, source_name="c")) != scenario_hash(sc)


def test_summary_has_version_and_scenario_hash_and_the_line_the_whole_wall_time(
    cli: CliRunner, tmp_path: Path, short_design: Any
) -> None:
    sc = load_scenario("hover-short")
    s = fly(sc, design_result=short_design, report=False).summary
    assert s["amtc_version"] == __version__ and s["scenario_hash"] == scenario_hash(sc)
    # The CLI: summary.json has both; the line's wall time is the command's (design lookup,
    # flight, outputs, report), so at least the flight's own.
    f = tmp_path / "s.yaml"
    d = yaml.safe_load((ROOT / "python/amtc/scenario/builtin/hover-short.yaml").read_text())
    d["sections"][0]["commands"] = [{"hover": {"duration_s": 3.0}}]
    f.write_text(yaml.safe_dump(d))
    res = cli.invoke(app, ["fly", str(f), "--out", str(tmp_path / "o"), "--quiet"])
    assert res.exit_code == 0, res.stdout + res.stderr
    summ = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summ["amtc_version"] == __version__ and summ["scenario_hash"] == scenario_hash(load_scenario(f))
    wall = float(re.search(r"in ([\d.]+) s wall", res.stdout).group(1))
    assert wall >= round(summ["wall_time_s"], 1)
    assert res.stderr == ""  # not a terminal: no bar


# ---------------------------------------------------------------- envelope warning


def fast_mission(speed: float) -> dict[str, Any]:
    d = yaml.safe_load((ROOT / "python/amtc/scenario/builtin/hover-short.yaml").read_text())
    d["sections"][0]["limits"]["max_speed_ft_s"] = 80.0
    d["sections"][0]["commands"][1]["goto"]["speed_ft_s"] = speed
    return d


def test_a_speed_outside_every_modes_envelope_warns_at_load() -> None:
    for name in builtin_scenarios():  # the built-ins stay inside (filterwarnings = error)
        assert speed_envelope_warnings(load_scenario(name)) == []
    sc = load_scenario("paper")
    lo, hi = speed_envelope(sc)
    # μ = 0.5 a third of the way to the neighbour: fwd50's edge is 50 + 30/3 = 60 ft/s.
    assert hi == pytest.approx(60.0) and lo == pytest.approx(-20.0 / 3.0)
    scenario_from_dict(fast_mission(59.0), source_name="ok.yaml")  # no warning
    with pytest.warns(ScenarioWarning) as rec:
        scenario_from_dict(fast_mission(70.0), source_name="fast.yaml")
    [w] = rec
    assert str(w.message).startswith("fast.yaml: sections[0].commands[1].goto.speed_ft_s = 70: outside every mode's envelope")
    # Modes without hover: the hovers are outside.
    d = fast_mission(30.0)
    d["modes"] = [{"name": "fwd20", "speed_ft_s": 20.0}, {"name": "fwd50", "speed_ft_s": 50.0}]
    with pytest.warns(ScenarioWarning) as rec:
        scenario_from_dict(d, source_name="nohover.yaml")
    assert any("sections[0].commands[0].hover (speed 0)" in str(w.message) for w in rec)


def test_the_cli_prints_the_warning_as_one_line(tmp_path: Path, amtc_exe: Path) -> None:
    f = tmp_path / "fast.yaml"
    f.write_text(yaml.safe_dump(fast_mission(70.0)))
    # A design file made for other modes: refused after the scenario (and its warning) is read.
    other = tmp_path / "other.json"
    other.write_text("{}")
    p = subprocess.run([str(amtc_exe), "fly", str(f), "--design", str(other), "--quiet"],
                       capture_output=True, text=True, check=False, timeout=120)
    lines = p.stderr.strip().splitlines()
    assert lines[0].startswith(f"amtc: warning: {f}: sections[0].commands[1].goto.speed_ft_s = 70: outside"), p.stderr
    assert p.returncode == 2 and lines[-1].startswith("amtc: error: ") and "Traceback" not in p.stderr


def test_python_m_amtc_cli_is_the_amtc_command(amtc_exe: Path) -> None:
    import sys

    # The module form (bench/run.py's fallback) and the console script say the same.
    m = subprocess.run([sys.executable, "-m", "amtc.cli", "scenarios"], capture_output=True, text=True,
                       check=False, timeout=120)
    c = subprocess.run([str(amtc_exe), "scenarios"], capture_output=True, text=True, check=False, timeout=120)
    assert m.returncode == c.returncode == 0 and m.stdout == c.stdout and "paper" in m.stdout, (m, c)
    # and its errors are the command's one line
    bad = subprocess.run([sys.executable, "-m", "amtc.cli", "fly", "--no-such"], capture_output=True, text=True,
                         check=False, timeout=120)
    assert bad.returncode == 2 and bad.stderr.startswith("amtc: error: ") and "Traceback" not in bad.stderr, bad


# ---------------------------------------------------------------- progress


def test_fly_bar_follows_the_expected_duration_not_the_limit(short_design: Any, paper_design: Any) -> None:
    for name, dsg in (("hover-short", short_design), ("paper", paper_design)):
        sc = load_scenario(name)
        est = prog.expected_flight_s(sc)
        actual = fly(sc, controller="switched", design_result=dsg, report=False).summary["flight_time_s"]
        assert 0.9 * actual <= est <= 1.1 * actual, (name, est, actual)
        # The duration limit is no estimate (2.5 and 2.3 times the flight).
        assert not (0.8 * actual <= duration_limit_s(sc) <= 1.2 * actual)


def test_progress_only_on_a_terminal_and_never_in_json_output(
    cli: CliRunner, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, short_design: Any
) -> None:
    assert prog.enabled(quiet=True) is False
    f = tmp_path / "short.yaml"
    d = yaml.safe_load((ROOT / "python/amtc/scenario/builtin/hover-short.yaml").read_text())
    d["sections"][0]["commands"] = [{"hover": {"duration_s": 2.0}}]
    f.write_text(yaml.safe_dump(d))
    args = ["compare", str(f), "--controllers", "hover-lqr", "--out", str(tmp_path / "c")]
    monkeypatch.setenv("AMTC_PROGRESS", "always")  # as on a terminal
    p = cli.invoke(app, args)
    assert p.exit_code == 0, p.stderr
    assert "comparing on hover-short" in p.stderr  # the bar, on standard error
    assert "comparing" not in p.stdout and "hover-short: mean over seed" in p.stdout
    q = cli.invoke(app, [*args, "--quiet"])
    assert q.exit_code == 0 and q.stderr == ""
    monkeypatch.delenv("AMTC_PROGRESS")
    r = cli.invoke(app, ["trim", "--json"])
    assert r.stderr == "" and json.loads(r.stdout)["residual"] < 1e-6  # not a terminal: clean


def test_fly_runs_its_start_up_without_the_garbage_collector(tmp_path: Path, short_design, cli: CliRunner,
                                                             monkeypatch: pytest.MonkeyPatch) -> None:
    """`amtc fly` loads the scenario and the design with the cyclic garbage collector
    paused, freezes what exists then and flies with the collector on; afterwards the
    collector is as it was (on, nothing frozen), also after a failing command."""
    import gc

    from amtc import flight
    from amtc.design import file as designfile

    seen: dict[str, Any] = {}
    real_design, real_fly = flight.get_design, flight.fly

    def get_design(*a: Any, **k: Any) -> Any:
        seen["design"] = gc.isenabled()
        return real_design(*a, **k)

    def fly_(*a: Any, **k: Any) -> Any:
        seen["flight"] = (gc.isenabled(), gc.get_freeze_count() > 0)
        return real_fly(*a, **k)

    monkeypatch.setattr(flight, "get_design", get_design)
    monkeypatch.setattr(flight, "fly", fly_)
    dfile = designfile.save(tmp_path / "d.json", short_design.to_dict())
    assert gc.isenabled() and gc.get_freeze_count() == 0
    res = cli.invoke(app, ["fly", "hover-short", "--out", str(tmp_path / "o"), "--quiet", "--no-report",
                           "--design", str(dfile)])
    assert res.exit_code in (0, 1), res.output
    assert seen == {"design": False, "flight": (True, True)}
    assert gc.isenabled() and gc.get_freeze_count() == 0
    res = cli.invoke(app, ["fly", str(tmp_path / "missing.yaml"), "--out", str(tmp_path / "p"), "--quiet"])
    assert res.exit_code == 2
    assert gc.isenabled() and gc.get_freeze_count() == 0

    # --distributed: the design loaded paused too, the supervisor runs with the collector on.
    import amtc.distributed
    from amtc.errors import ConfigError

    def supervisor(*_: Any, **k: Any) -> Any:
        seen["supervisor"] = (gc.isenabled(), gc.get_freeze_count() > 0, k["design_result"] is not None)
        raise ConfigError("stopped here by the test")

    seen.clear()
    monkeypatch.setattr(amtc.distributed, "fly_distributed", supervisor)
    res = cli.invoke(app, ["fly", "hover-short", "--distributed", "--out", str(tmp_path / "q"), "--design", str(dfile)])
    assert res.exit_code == 2 and "stopped here by the test" in res.stderr
    assert seen == {"design": False, "supervisor": (True, True, True)}
    assert gc.isenabled() and gc.get_freeze_count() == 0
