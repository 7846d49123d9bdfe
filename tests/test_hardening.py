"""Hardened inputs (issue 13): each case the issue lists, reproduced, now a clean error.

Every case here gave a traceback, a hang, a multi-line message or an absurd flight before
the fix. A clean error is: exit status 2 and exactly one line on standard error,
``amtc: error: …``, naming the file (or option), the key and the value.
"""

from __future__ import annotations

import hashlib
import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from amtc import _core, flight
from amtc.cli import app
from amtc.cli.options import run
from amtc.design import file as designfile
from amtc.errors import ConfigError
from amtc.inputs import MAX_BYTES, InputError, parse_json, parse_yaml, short
from amtc.scenario import ScenarioError, load_replan, load_scenario, parse_scenario

SCENARIOS = Path(__file__).resolve().parents[1] / "python" / "amtc" / "scenario" / "builtin"
HOVER_SHORT = (SCENARIOS / "hover-short.yaml").read_text()


def amtc(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    """Run the CLI in process as the console script does; (status, stdout, stderr)."""
    rc = run(app, list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def assert_clean(rc: int, err: str, *names: str) -> str:
    assert "Traceback" not in err, err
    lines = err.strip().splitlines()
    assert rc == 2, (rc, err)
    assert len(lines) == 1, err
    assert lines[0].startswith("amtc: error: "), err
    for n in names:
        assert n in lines[0], (n, lines[0])
    return lines[0]


def scenario_data() -> dict[str, Any]:
    return yaml.safe_load(HOVER_SHORT)


def write_yaml(path: Path, data: dict[str, Any]) -> Path:
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


# ---------------------------------------------------------------- non-UTF-8 bytes


def test_non_utf8_scenario_is_one_line_naming_file_and_byte(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_bytes(HOVER_SHORT.encode() + b"\n# \xff\xfe\n")
    rc, _, err = amtc(capsys, "fly", str(bad), "--quiet", "--out", str(tmp_path / "o"))
    line = assert_clean(rc, err, str(bad), "0xff", "not UTF-8")
    assert ":" + str(HOVER_SHORT.count("\n") + 2) in line  # the line of the bad byte


def test_non_utf8_vehicle_toml(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    toml = tmp_path / "v.toml"
    toml.write_bytes(b"[mass]\nweight_lb = 207.0 # \xc3\x28\n")
    data = scenario_data()
    data["vehicle"] = "v.toml"
    rc, _, err = amtc(capsys, "fly", str(write_yaml(tmp_path / "s.yaml", data)), "--quiet", "--out", str(tmp_path / "o"))
    assert_clean(rc, err, "v.toml", "not UTF-8")
    rc, _, err = amtc(capsys, "trim", "--vehicle", str(toml))
    assert_clean(rc, err, "v.toml", "not UTF-8")


def test_non_utf8_design_file_and_replan(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    d = tmp_path / "d.json"
    d.write_bytes(b'{"format": "amtc-design\xff"}')
    rc, _, err = amtc(capsys, "fly", "hover-short", "--design", str(d), "--quiet", "--out", str(tmp_path / "o"))
    assert_clean(rc, err, "d.json", "not UTF-8")
    r = tmp_path / "r.yaml"
    r.write_bytes(b"how: append\n\xff\n")
    rc, _, err = amtc(capsys, "cmd", "replan", str(r), "--connect", "tcp/127.0.0.1:1")
    assert_clean(rc, err, "r.yaml", "not UTF-8")


# ---------------------------------------------------------------- nesting and aliases


def test_nesting_500_deep_is_refused_before_recursion() -> None:
    deep = "sections: " + "[" * 500 + "]" * 500 + "\n"
    with pytest.raises(ScenarioError, match=r"nested deeper than 32"):
        parse_scenario(deep, source_name="deep.yaml")
    with pytest.raises(InputError, match=r"nested deeper than 32"):
        parse_json("[" * 5000 + "]" * 5000, name="deep.json")
    with pytest.raises(InputError, match=r"nested deeper than 32"):
        parse_json("[" * 100 + "]" * 100, name="deep.json")


def test_alias_bomb_and_self_alias_are_refused_at_once() -> None:
    bomb = "a: &a [x, x, x, x, x, x, x, x, x]\n" + "".join(
        f"{c}: &{c} [{', '.join(['*' + p] * 9)}]\n" for p, c in zip("abcdefgh", "bcdefghi")
    ) + "name: *i\n"
    # Refused while composing, at the first anchor: nothing is expanded (the test
    # finishing at all shows it; the pre-fix loader built 9**9 leaves and hung).
    with pytest.raises(ScenarioError, match=r"anchors and aliases are not accepted") as info:
        parse_scenario(bomb, source_name="bomb.yaml")
    assert "\n" not in str(info.value) and str(info.value).startswith("bomb.yaml:1:")
    with pytest.raises(ScenarioError, match=r"anchors and aliases"):
        parse_scenario("a: &a [*a]\n", source_name="self.yaml")
    # The file is valid YAML: the plain safe loader accepts it (and would expand it).
    assert yaml.compose(bomb) is not None


def test_short_never_builds_more_than_its_limit() -> None:
    x: list[Any] = [1] * 10
    for _ in range(12):
        x = [x] * 10  # 10**13 leaves if expanded
    s = short(x)  # would never finish if it expanded first
    assert len(s) <= 60 and s.endswith("...") and s.startswith("[[[[")


# ---------------------------------------------------------------- CLI options


@pytest.mark.parametrize("dt", ["0", "-1", "nan", "inf"])
def test_linearize_dt_out_of_range(capsys: pytest.CaptureFixture[str], dt: str) -> None:
    rc, _, err = amtc(capsys, "linearize", "--dt", dt)
    assert_clean(rc, err, "--dt", dt)


def test_hold_offset_nan(capsys: pytest.CaptureFixture[str]) -> None:
    rc, out, err = amtc(capsys, "hold", "--speed", "0", "--offset-ft", "nan")
    assert_clean(rc, err, "--offset-ft", "nan", "finite")
    assert out == ""


def test_output_paths_on_special_or_wrong_files(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    rc, _, err = amtc(capsys, "design", "hover-short", "-o", "/proc/x")
    assert_clean(rc, err, "-o/--output", "/proc/x", "special file system")
    f = tmp_path / "a-file"
    f.write_text("x")
    rc, _, err = amtc(capsys, "fly", "hover-short", "--out", str(f), "--quiet")
    assert_clean(rc, err, "--out", str(f), "not a directory")
    rc, _, err = amtc(capsys, "fly", "hover-short", "--out", "/etc/hostname", "--quiet")
    assert_clean(rc, err, "--out", "/etc/hostname")
    rc, _, err = amtc(capsys, "design", "hover-short", "-o", str(tmp_path))
    assert_clean(rc, err, "-o/--output", "not a regular file")
    # -o never replaces an unrelated file (as root, /etc/hostname would be writable).
    rc, _, err = amtc(capsys, "design", "hover-short", "-o", str(f))
    assert_clean(rc, err, "-o/--output", "not an amtc-design file")
    assert f.read_text() == "x"


def test_design_from_dev_zero_is_refused_unread(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    rc, _, err = amtc(capsys, "fly", "hover-short", "--design", "/dev/zero", "--quiet", "--out", str(tmp_path))
    assert_clean(rc, err, "--design", "/dev/zero", "not a regular file")
    big = tmp_path / "big.json"
    with open(big, "wb") as fh:
        fh.truncate(MAX_BYTES["design"] + 1)
    rc, _, err = amtc(capsys, "fly", "hover-short", "--design", str(big), "--quiet", "--out", str(tmp_path))
    assert_clean(rc, err, "--design", "larger than")


@pytest.mark.parametrize("timeout", ["inf", "nan", "0", "-5"])
def test_cmd_timeout_must_be_finite_positive(capsys: pytest.CaptureFixture[str], timeout: str) -> None:
    rc, _, err = amtc(capsys, "cmd", "adapt", "on", "--timeout", timeout, "--connect", "tcp/127.0.0.1:1")
    assert_clean(rc, err, "--timeout", timeout)


@pytest.mark.parametrize("option", [["--auth", "1"], ["--tls", "1"], ["--speed-up", "2"]])
def test_distributed_only_options_without_distributed(capsys: pytest.CaptureFixture[str], tmp_path: Path,
                                                       option: list[str]) -> None:
    rc, _, err = amtc(capsys, "fly", "hover-short", *option, "--quiet", "--out", str(tmp_path))
    assert_clean(rc, err, option[0], "only with --distributed")


@pytest.mark.parametrize("value", ["", ",", " , ", "amtc,,switched"])
def test_compare_empty_controller_list(capsys: pytest.CaptureFixture[str], tmp_path: Path, value: str) -> None:
    rc, _, err = amtc(capsys, "compare", "hover-short", "--controllers", value, "--out", str(tmp_path))
    assert_clean(rc, err, "--controllers")


def test_usage_errors_are_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    rc, _, err = amtc(capsys, "linearize", "--dt", "abc")
    assert_clean(rc, err, "--dt", "abc")
    rc, _, err = amtc(capsys, "compare", "hover-short", "--seeds", "0")
    assert_clean(rc, err, "--seeds")
    rc, _, err = amtc(capsys, "no-such-command")
    assert_clean(rc, err, "no-such-command")


def test_console_script_has_the_boundary(amtc_exe: Path, tmp_path: Path) -> None:
    p = subprocess.run([str(amtc_exe), "linearize", "--dt", "nan"], capture_output=True, text=True, timeout=60)
    assert_clean(p.returncode, p.stderr, "--dt", "nan")


def test_unexpected_exception_is_one_line_exit_3(capsys: pytest.CaptureFixture[str],
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    from amtc import design

    def boom(*_a: Any, **_k: Any) -> Any:
        raise KeyError("surprise")

    monkeypatch.setattr(design, "trim", boom)
    rc = run(app, ["trim"])
    _, err = capsys.readouterr()
    assert rc == 3 and len(err.strip().splitlines()) == 1 and err.startswith("amtc: internal error: KeyError")


# ---------------------------------------------------------------- design files on physics


def _edited_design(tmp_path: Path, short_design: flight.Design, edit: Any, name: str = "d.json") -> Path:
    p = designfile.save(tmp_path / name, short_design.to_dict())
    doc = json.loads(p.read_text())
    edit(doc["design"])
    doc["checksum"] = hashlib.sha256(designfile._canonical(doc["design"]).encode()).hexdigest()
    p.write_text(json.dumps(doc))
    return p


def _scale_k(i: int, factor: float) -> Any:
    def edit(body: dict[str, Any]) -> None:
        body["modes"][i]["k"] = (np.asarray(body["modes"][i]["k"]) * factor).tolist()
    return edit


@pytest.mark.parametrize("factor", [-1.0, 100.0])
def test_design_with_negated_or_x100_gains_is_refused_naming_the_mode(
    tmp_path: Path, short_design: flight.Design, factor: float
) -> None:
    sc = load_scenario("hover-short")
    good = designfile.save(tmp_path / "good.json", short_design.to_dict())
    flight.get_design(sc, design_path=good)  # the unedited design passes the same checks
    for i, mode in enumerate(short_design.modes):
        p = _edited_design(tmp_path, short_design, _scale_k(i, factor), f"d{i}.json")
        with pytest.raises(ConfigError, match=rf"modes\[{i}\]\.k: mode {mode['name']}: closed loop .* unstable") as info:
            flight.get_design(sc, design_path=p)
        assert "\n" not in str(info.value)


def test_design_gain_edits_are_refused(tmp_path: Path, short_design: flight.Design) -> None:
    sc = load_scenario("hover-short")

    def huge(body: dict[str, Any]) -> None:
        body["modes"][1]["k"][2][4] = 1e308

    p = _edited_design(tmp_path, short_design, huge)
    with pytest.raises(ConfigError, match=r"modes\[1\]\.k\[2\]\[4\] = 1e\+308: must be finite"):
        flight.get_design(sc, design_path=p)

    def drop(body: dict[str, Any]) -> None:
        body["modes"].pop()

    p = _edited_design(tmp_path, short_design, drop)
    last = short_design.modes[-1]["name"]
    with pytest.raises(ConfigError, match=rf"mode {last} missing"):
        flight.get_design(sc, design_path=p)

    def dt(body: dict[str, Any]) -> None:
        body["dt_s"] = 0.04

    p = _edited_design(tmp_path, short_design, dt)
    with pytest.raises(ConfigError, match=r"dt_s = 0.04: the scenario's control period is 0.02"):
        flight.get_design(sc, design_path=p)

    def trim(body: dict[str, Any]) -> None:
        body["modes"][0]["u_trim"][1] += 0.05

    p = _edited_design(tmp_path, short_design, trim)
    with pytest.raises(ConfigError, match=r"modes\[0\]\.x_trim/u_trim: mode hover is not trimmed"):
        flight.get_design(sc, design_path=p)


def test_nan_gain_in_a_design_is_a_clean_error(capsys: pytest.CaptureFixture[str], tmp_path: Path,
                                               short_design: flight.Design) -> None:
    p = designfile.save(tmp_path / "d.json", short_design.to_dict())
    text = p.read_text()
    k0 = json.dumps(short_design.modes[0]["k"][0][0])
    p.write_text(text.replace(k0, "NaN", 1))
    rc, _, err = amtc(capsys, "fly", "hover-short", "--design", str(p), "--quiet", "--out", str(tmp_path / "o"))
    assert_clean(rc, err, "d.json", "NaN")


def test_signed_designs(tmp_path: Path, short_design: flight.Design, monkeypatch: pytest.MonkeyPatch) -> None:
    key = tmp_path / "key"
    key.write_text("a shared secret of some length\n")
    monkeypatch.setenv(designfile.KEY_ENV, str(key))
    p = designfile.save(tmp_path / "signed.json", short_design.to_dict())
    assert designfile.load(p)["dt_s"] == short_design.dt_s
    # An edit with a recomputed checksum is caught by the signature.
    doc = json.loads(p.read_text())
    doc["design"]["modes"][0]["k"][0][0] *= 1.01
    doc["checksum"] = hashlib.sha256(designfile._canonical(doc["design"]).encode()).hexdigest()
    p.write_text(json.dumps(doc))
    with pytest.raises(ConfigError, match=r"signature = .*does not match the key"):
        designfile.load(p)
    monkeypatch.delenv(designfile.KEY_ENV)
    unsigned = designfile.save(tmp_path / "unsigned.json", short_design.to_dict())
    monkeypatch.setenv(designfile.KEY_ENV, str(key))
    with pytest.raises(ConfigError, match=r"signature = missing"):
        designfile.load(unsigned)
    other = tmp_path / "other-key"
    other.write_text("another secret, also long enough\n")
    monkeypatch.setenv(designfile.KEY_ENV, str(other))
    with pytest.raises(ConfigError, match=r"does not match the key"):
        designfile.load(tmp_path / "signed.json")


def test_design_file_layout_checked_on_its_own_text(tmp_path: Path, short_design: flight.Design) -> None:
    """A saved design carries its content last, as the canonical text its checksum is
    over: load hashes that text (no re-encoding), reads the same content as from any
    other layout of the same document, and refuses what it refused before: an edited
    number (checksum), a number beyond the limits with a recomputed checksum (physics),
    1e999 with a recomputed checksum (finite numbers only)."""
    sc = load_scenario("hover-short")
    p = designfile.save(tmp_path / "d.json", short_design.to_dict())
    text = p.read_text()
    body_text = designfile._canonical(short_design.to_dict())
    assert text.endswith(body_text + "\n}\n") and designfile._fast_doc(text, "d") is not None
    other = tmp_path / "indented.json"
    other.write_text(json.dumps(json.loads(text), indent=2))  # another layout: read the general way
    assert designfile._fast_doc(other.read_text(), "x") is None
    assert designfile.load(p) == designfile.load(other) == short_design.to_dict()

    k = json.dumps(short_design.modes[1]["k"][2][4])
    edited = tmp_path / "edited.json"
    edited.write_text(text.replace(k, json.dumps(short_design.modes[1]["k"][2][4] * 1.01), 1))
    with pytest.raises(ConfigError, match=r"checksum = .*does not match the content"):
        designfile.load(edited)

    def rewritten(new_body_text: str, name: str) -> Path:
        head = {kk: v for kk, v in json.loads(text).items() if kk != "design"}
        head["checksum"] = hashlib.sha256(new_body_text.encode()).hexdigest()
        out = tmp_path / name
        out.write_text(designfile._layout(head, new_body_text))
        return out

    i = body_text.index(k)
    huge = rewritten(body_text[:i] + "1e308" + body_text[i + len(k):], "huge.json")
    assert designfile._fast_doc(huge.read_text(), "huge") is not None  # its checksum holds
    with pytest.raises(ConfigError, match=r"modes\[1\]\.k\[2\]\[4\] = 1e\+308: must be finite"):
        flight.get_design(sc, design_path=huge)
    inf = rewritten(body_text[:i] + "1e999" + body_text[i + len(k):], "inf.json")
    with pytest.raises(ConfigError, match=r"inf\.json: modes\[1\]\.k\[2\]\[4\] = inf: must be a finite number"):
        designfile.load(inf)


# ---------------------------------------------------------------- plausibility across events


def test_cumulative_payload_below_the_empty_weight_is_refused() -> None:
    data = scenario_data()
    # The case: three events of −100 lb (each within the field's ±100 lb).
    data["events"] = [{"at_s": 10.0 * (i + 1), "payload": {"delta_weight_lb": -100.0}} for i in range(3)]
    with pytest.raises(ScenarioError, match=r"events\[0\]\.payload\.delta_weight_lb = -100: gross weight .* 107\.0 lb"):
        parse_scenario(yaml.safe_dump(data), source_name="pay.yaml")
    # Only the sum is absurd: three of −25 lb leave 132 lb, below the empty 141 lb ...
    data["events"] = [{"at_s": 10.0 * (i + 1), "payload": {"delta_weight_lb": -25.0}} for i in range(3)]
    with pytest.raises(ScenarioError, match=r"events\[2\]\.payload\.delta_weight_lb = -25: gross weight .* 132\.0 lb"):
        parse_scenario(yaml.safe_dump(data), source_name="pay.yaml")
    # ... two of them (157 lb) are a plausible flight, and so is a pick-up then a drop.
    data["events"] = data["events"][:2]
    parse_scenario(yaml.safe_dump(data), source_name="pay.yaml")
    data["events"] = [{"at_s": 5.0, "payload": {"delta_weight_lb": 30.0}}, {"at_s": 9.0, "payload": {"delta_weight_lb": 10.0}}]
    with pytest.raises(ScenarioError, match=r"events\[1\].* 247\.0 lb"):
        parse_scenario(yaml.safe_dump(data), source_name="pay.yaml")


def test_turbulence_beyond_the_validated_range_is_refused() -> None:
    rng = _core.validated_range("rmax")
    data = scenario_data()
    data["wind"] = {"turbulence": {"intensity_ft_s": 15.0, "seed": 1}}
    with pytest.raises(ScenarioError, match=r"wind\.turbulence\.intensity_ft_s = 15: beyond the validated range"):
        parse_scenario(yaml.safe_dump(data), source_name="turb.yaml")
    data["wind"] = {"turbulence": {"intensity_ft_s": float(rng["max_turbulence_ft_s"]), "seed": 1}}
    parse_scenario(yaml.safe_dump(data), source_name="turb.yaml")
    data["wind"] = {"steady_ned_ft_s": [40.0, 0.0, 0.0]}
    with pytest.raises(ScenarioError, match=r"wind\.steady_ned_ft_s"):
        parse_scenario(yaml.safe_dump(data), source_name="wind.yaml")


def test_the_validated_range_comes_from_the_vehicle_file(tmp_path: Path) -> None:
    base = _core.Helicopter.builtin("rmax").to_toml()
    (tmp_path / "v.toml").write_text(base + "\n[validated_range]\nmax_turbulence_ft_s = 2.0\n")
    data = scenario_data()
    data["vehicle"] = "v.toml"
    data["wind"] = {"turbulence": {"intensity_ft_s": 3.0, "seed": 1}}
    with pytest.raises(ScenarioError, match=r"max_turbulence_ft_s 2"):
        scenario_from_file(tmp_path, data)
    (tmp_path / "v.toml").write_text(base + "\n[validated_range]\nmax_turbulence_ft_s = nan\n")
    with pytest.raises(ConfigError, match=r"validated_range\.max_turbulence_ft_s"):
        scenario_from_file(tmp_path, data)


def scenario_from_file(tmp_path: Path, data: dict[str, Any]) -> Any:
    return load_scenario(write_yaml(tmp_path / "s.yaml", data))


def test_commands_beyond_the_fastest_mode_are_warned(capsys: pytest.CaptureFixture[str]) -> None:
    from amtc.scenario.envelope import ScenarioWarning, speed_envelope_warnings

    data = scenario_data()
    data["sections"][0]["limits"]["max_speed_ft_s"] = 72
    data["sections"][0]["commands"][1]["goto"]["speed_ft_s"] = 70
    with pytest.warns(ScenarioWarning):
        sc = parse_scenario(yaml.safe_dump(data), source_name="fast.yaml")
    (w,) = speed_envelope_warnings(sc)
    assert "sections[0].commands[1].goto.speed_ft_s = 70" in w and "fwd50" in w
    assert speed_envelope_warnings(load_scenario("paper")) == []


# ---------------------------------------------------------------- error naming and sizes


def test_errors_of_the_design_layers_name_the_scenario(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    data = scenario_data()
    # A mode whose trim does not exist (far beyond the vehicle's top speed).
    data["modes"] = [{"name": "hover", "speed_ft_s": 0.0}, {"name": "fast", "speed_ft_s": 140.0}]
    s = write_yaml(tmp_path / "nofly.yaml", data)
    rc, _, err = amtc(capsys, "design", str(s), "-o", str(tmp_path / "d.json"))
    assert rc in (1, 2) and len(err.strip().splitlines()) == 1 and str(s) in err and "fast" in err, err


def test_a_50_mb_mission_is_refused_before_parsing(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    big = tmp_path / "big.yaml"
    cmd = "      - hover: {duration_s: 1}\n"
    with open(big, "w") as fh:
        fh.write(HOVER_SHORT)
        fh.write(cmd * (50_000_000 // len(cmd)))
    rc, _, err = amtc(capsys, "fly", str(big), "--quiet", "--out", str(tmp_path / "o"))
    assert_clean(rc, err, "big.yaml", "larger than the scenario file limit")


def test_many_commands_are_counted() -> None:
    from amtc.scenario import scenario_from_dict

    cmd = "      - hover: {duration_s: 1}\n"
    text = HOVER_SHORT + cmd * 5_000
    assert len(text) > MAX_BYTES["scenario"]
    with pytest.raises(ScenarioError, match=r"larger than the scenario file limit"):
        parse_scenario(text, source_name="many.yaml")
    # Within the size cap, the value count stops a long mission before validation ...
    text = HOVER_SHORT + "  - limits: {max_speed_ft_s: 15, max_accel_ft_s2: 3}\n    commands: [" + "{hold: {duration_s: 1}}, " * 5_000 + "]\n"
    assert len(text) < MAX_BYTES["scenario"]
    with pytest.raises(ScenarioError, match=r"more than 25000 values"):
        parse_scenario(text, source_name="many.yaml")
    # ... and a mapping built in Python is held to the command count.
    data = scenario_data()
    data["sections"][0]["commands"] += [{"hold": {"duration_s": 1.0}}] * 5_000
    with pytest.raises(ScenarioError, match=r"sections = 5003 commands: more than 5000 commands"):
        scenario_from_dict(data, source_name="many.yaml")


def test_yaml_scalars_the_constructor_cannot_build() -> None:
    for text in ("name: 2001-13-45\n", "seed: " + "9" * 5000 + "\n", "? [a, b]\n: 1\n"):
        with pytest.raises(ScenarioError) as info:
            parse_scenario(text, source_name="s.yaml")
        assert "\n" not in str(info.value)
    assert parse_yaml("a: 1\n", name="x") == {"a": 1}
    assert math.isfinite(1.0)


def test_cli_replan_file_errors_name_file_key_and_value(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    r = tmp_path / "r.yaml"
    r.write_text("how: append\nsections:\n  - limits: {max_speed_ft_s: 10, max_accel_ft_s2: 2}\n"
                 "    commands:\n      - goto: {position_ned_ft: [0, 0, -50], speed_ft_s: 20}\n")
    rc, _, err = amtc(capsys, "cmd", "replan", str(r), "--connect", "tcp/127.0.0.1:1")
    assert_clean(rc, err, "r.yaml", "sections[0].commands[0].goto.speed_ft_s = 20")


# ---------------------------------------------------------------- bus messages


def _host(name: str) -> Any:
    cfg = json.loads((Path(__file__).resolve().parents[1] / "crates" / "amtc-core" / "tests" / "data"
                      / "hover-short-amtc.simconfig.json").read_text())
    return _core.ComponentHost(json.dumps(cfg), name)


def test_absurd_bus_values_are_dropped_counted_and_logged() -> None:
    h = _host("controller")
    x = np.asarray(h.input("state"), dtype=float).copy()
    assert h.offer_input("state", x)
    far = x.copy()
    far[6] = 1e6
    assert not h.offer_input("state", far)
    assert np.array_equal(np.asarray(h.input("state")), x)
    acm = np.zeros(len(h.input("acm_update")))
    acm[:3] = [1.0, 0.0, 4.0]
    acm[3:7] = [1e6, -1e6, 1e6, -1e6]
    assert not h.offer_input("acm_update", acm)
    assert h.implausible_counts() == {"state": 1, "acm_update": 1}
    events = [e for e in h.events() if "implausible" in e[3]]
    assert len(events) == 2 and all(e[2] == "Warning" for e in events), events
    # Before the fix the same values were simply taken.
    h.set_input("state", far)
    assert np.asarray(h.input("state"))[6] == 1e6


def test_python_version_is_supported() -> None:
    assert sys.version_info >= (3, 11)


def test_found_by_fuzzing_a_null_command_and_a_long_core_message(tmp_path: Path) -> None:
    from amtc import design

    r = tmp_path / "r.yaml"
    r.write_text("how: append\nsections:\n  - limits: {max_speed_ft_s: 10, max_accel_ft_s2: 2}\n    commands:\n      - goto: null\n")
    with pytest.raises(ScenarioError, match=r"sections\[0\]\.commands\[0\].*parameters are missing"):
        load_replan(r)
    v = tmp_path / "v.toml"
    v.write_text(_core.Helicopter.builtin("rmax").to_toml() + "\n[extra]\n" + "".join(f"k{i} = {10.0 ** 300}\n" for i in range(40)))
    with pytest.raises(ConfigError) as info:
        design.load_vehicle(str(v))
    assert str(v) in str(info.value) and "\n" not in str(info.value) and len(str(info.value)) <= 400

