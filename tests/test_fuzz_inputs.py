"""Property-based fuzzing of every input (issue 13): scenario, re-plan, vehicle and design
files, CLI options, and every bus message kind.

The property: whatever the input, the reader either accepts it or raises an
:class:`~amtc.errors.ConfigError` (or, on the wire, a ``WireError`` / a refused offer)
whose message is one line naming the file (or option) — never another exception, a
hang or a crash.

Example counts are bounded for ``make test`` (hypothesis profile ``amtc-bounded``); the
long run is ``AMTC_FUZZ=1 .venv/bin/python -m pytest tests/test_fuzz_inputs.py``
(profile ``amtc-fuzz``: 2000 examples per test, or ``AMTC_FUZZ_EXAMPLES``, and the
issue's 5 s deadline per input).
"""

from __future__ import annotations

import hashlib
import json
import os
import random
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from amtc import _core, flight
from amtc.cli import app
from amtc.cli.options import run
from amtc.design import file as designfile
from amtc.distributed import wire
from amtc.errors import ConfigError
from amtc.inputs import parse_json, parse_yaml
from amtc.scenario import load_replan, load_scenario, parse_scenario
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

settings.register_profile(
    "amtc-bounded", max_examples=25, deadline=None, database=None, derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
settings.register_profile(
    "amtc-fuzz", max_examples=int(os.environ.get("AMTC_FUZZ_EXAMPLES", "2000")), deadline=5000, database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
PROFILE = "amtc-fuzz" if os.environ.get("AMTC_FUZZ") else "amtc-bounded"
bounded = settings(settings.get_profile(PROFILE))

ROOT = Path(__file__).resolve().parents[1]
HOVER_SHORT = (ROOT / "python" / "amtc" / "scenario" / "builtin" / "hover-short.yaml").read_text()
PAPER = (ROOT / "python" / "amtc" / "scenario" / "builtin" / "paper-disturbed.yaml").read_text()
RMAX_TOML = (ROOT / "crates" / "amtc-core" / "vehicles" / "rmax.toml").read_text()


def one_line_naming(exc: BaseException, name: str) -> None:
    msg = str(exc)
    assert isinstance(exc, ConfigError), f"{type(exc).__name__}: {msg}"
    assert "\n" not in msg and msg.strip(), repr(msg)
    assert name in msg, (name, msg)
    assert len(msg) <= 1000, len(msg)


# ---------------------------------------------------------------- value strategies

LEAVES = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(10**30), max_value=10**30),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0, -1, 1e308, -1e308, 1e-320, 2**64, 1e6, -100.0, 15.0, "default", "amtc", "nan", "retry"]),
    st.text(max_size=30),
)
VALUES = st.recursive(LEAVES, lambda inner: st.one_of(
    st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=8), inner, max_size=4)), max_leaves=12)


def _paths(doc: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    out = [prefix]
    if isinstance(doc, dict):
        for k, v in doc.items():
            out += _paths(v, prefix + (k,))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            out += _paths(v, prefix + (i,))
    return out


def _mutate(doc: Any, rnd: random.Random, value: Any, how: str) -> Any:
    paths = [p for p in _paths(doc) if p]
    if not paths:
        return value
    path = rnd.choice(paths)
    parent = doc
    for k in path[:-1]:
        parent = parent[k]
    last = path[-1]
    if how == "replace":
        parent[last] = value
    elif how == "delete":
        del parent[last]
    elif how == "add" and isinstance(parent, dict):
        parent[str(value)[:12] or "x"] = value
    elif how == "add" and isinstance(parent, list):
        parent.append(value)
    return doc


def _byte_mutate(text: bytes, rnd: random.Random, n: int) -> bytes:
    b = bytearray(text)
    for _ in range(n):
        op = rnd.randrange(4)
        i = rnd.randrange(len(b) + 1)
        if op == 0 and b:
            b[min(i, len(b) - 1)] = rnd.randrange(256)
        elif op == 1:
            b[i:i] = bytes([rnd.choice(b"{}[]:&*!-,#'\"\n \t|>%@`")])
        elif op == 2 and b:
            del b[i:i + rnd.randrange(1, 20)]
        else:
            j = rnd.randrange(len(b) + 1)
            b[i:i] = b[j:j + rnd.randrange(1, 40)]
    return bytes(b)


# ---------------------------------------------------------------- scenario and re-plan files


@bounded
@given(seed=st.integers(0, 2**32 - 1), value=VALUES, how=st.sampled_from(["replace", "delete", "add"]),
       base=st.sampled_from(["hover", "paper"]))
def test_fuzz_scenario_structure(seed: int, value: Any, how: str, base: str) -> None:
    rnd = random.Random(seed)
    doc = yaml.safe_load(HOVER_SHORT if base == "hover" else PAPER)
    doc = _mutate(doc, rnd, value, how)
    try:
        text = yaml.safe_dump(doc, allow_unicode=True)
    except Exception:  # noqa: BLE001 — hypothesis made something PyYAML cannot write
        return
    try:
        parse_scenario(text, source_name="fuzz.yaml")
    except Exception as exc:  # noqa: BLE001 — the property
        one_line_naming(exc, "fuzz.yaml")


@bounded
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 12))
def test_fuzz_scenario_bytes(tmp_path: Path, seed: int, n: int) -> None:
    rnd = random.Random(seed)
    p = tmp_path / "bytes.yaml"
    p.write_bytes(_byte_mutate((HOVER_SHORT if seed % 2 else PAPER).encode(), rnd, n))
    try:
        load_scenario(p)
    except Exception as exc:  # noqa: BLE001
        one_line_naming(exc, str(p))


@bounded
@given(depth=st.integers(1, 3000), kind=st.sampled_from(["[", "{a: ", "- ", "&a [*a, "]))
def test_fuzz_deep_or_aliased_yaml(depth: int, kind: str) -> None:
    if kind == "- ":
        text = "".join("  " * i + "- \n" for i in range(min(depth, 400)))
    else:
        close = {"[": "]", "{a: ": "}", "&a [*a, ": "]"}[kind]
        text = "name: " + kind * depth + "1" + close * depth + "\n"
    try:
        parse_scenario(text, source_name="deep.yaml")
    except Exception as exc:  # noqa: BLE001
        one_line_naming(exc, "deep.yaml")


@bounded
@given(seed=st.integers(0, 2**32 - 1), value=VALUES, how=st.sampled_from(["replace", "delete", "add"]))
def test_fuzz_replan_file(tmp_path: Path, seed: int, value: Any, how: str) -> None:
    doc = {"how": "append", "sections": yaml.safe_load(HOVER_SHORT)["sections"]}
    doc = _mutate(doc, random.Random(seed), value, how)
    p = tmp_path / "replan.yaml"
    try:
        p.write_text(yaml.safe_dump(doc, allow_unicode=True))
    except Exception:  # noqa: BLE001
        return
    try:
        load_replan(p)
    except Exception as exc:  # noqa: BLE001
        one_line_naming(exc, str(p))


@bounded
@given(text=st.text(max_size=200))
def test_fuzz_yaml_and_json_text(text: str) -> None:
    for parse in (parse_yaml, parse_json):
        try:
            parse(text, name="t.txt")
        except Exception as exc:  # noqa: BLE001
            one_line_naming(exc, "t.txt")


# ---------------------------------------------------------------- vehicle files


@bounded
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 6),
       value=st.sampled_from(["nan", "inf", "-1.0", "1e308", "0", "\"x\"", "[1, 2]", "{a = 1}", "true", "1e-300", "99999999999999999999"]))
def test_fuzz_vehicle_toml(tmp_path: Path, seed: int, n: int, value: str) -> None:
    from amtc import design

    rnd = random.Random(seed)
    lines = RMAX_TOML.splitlines()
    for _ in range(n):
        i = rnd.randrange(len(lines))
        op = rnd.randrange(3)
        if op == 0 and "=" in lines[i]:
            key = lines[i].split("=")[0]
            lines[i] = f"{key}= {value}"
        elif op == 1:
            del lines[i]
        else:
            lines.insert(i, rnd.choice(["[extra]", "x = 1", "[mass]", "[[a]]", "= 1", "a = [[[[[[1]]]]]]"]))
    p = tmp_path / "fuzz.toml"
    data = "\n".join(lines).encode()
    if seed % 5 == 0:
        data = _byte_mutate(data, rnd, 3)
    p.write_bytes(data)
    try:
        design.load_vehicle(str(p))
    except Exception as exc:  # noqa: BLE001
        one_line_naming(exc, str(p))


# ---------------------------------------------------------------- design files


@pytest.fixture(scope="module")
def design_doc(short_design: flight.Design, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    p = designfile.save(tmp_path_factory.mktemp("d") / "d.json", short_design.to_dict())
    return json.loads(p.read_text())


@pytest.mark.filterwarnings("ignore:Generating overly large repr")  # a design is ~1 MB; its repr is only long
@bounded
@given(seed=st.integers(0, 2**32 - 1), value=VALUES, how=st.sampled_from(["replace", "delete", "add", "scale"]),
       factor=st.sampled_from([-1.0, 100.0, 1e308, 0.0, 1.5, 1e-6]))
def test_fuzz_design_file(tmp_path: Path, design_doc: dict[str, Any], seed: int, value: Any, how: str,
                          factor: float) -> None:
    rnd = random.Random(seed)
    doc = json.loads(json.dumps(design_doc))
    body = doc["design"]
    if how == "scale":
        m = rnd.randrange(len(body["modes"]))
        with np.errstate(over="ignore"):  # 1e308 x a gain is meant to give inf: the reader must refuse it
            body["modes"][m]["k"] = (np.asarray(body["modes"][m]["k"]) * factor).tolist()
    else:
        body = _mutate(body, rnd, value, how)
        doc["design"] = body
    try:
        doc["checksum"] = hashlib.sha256(designfile._canonical(body).encode()).hexdigest()
        text = json.dumps(doc)
    except (ValueError, TypeError):
        text = json.dumps(doc, default=str)  # NaN / inf stay in the text: the reader must refuse them
    p = tmp_path / "fuzz.design.json"
    p.write_text(text)
    try:
        flight.get_design(load_scenario("hover-short"), design_path=p)
    except Exception as exc:  # noqa: BLE001
        one_line_naming(exc, str(p))


# ---------------------------------------------------------------- CLI options

NUMBER_TEXT = st.one_of(
    st.sampled_from(["nan", "inf", "-inf", "0", "-1", "1e309", "1e-400", "abc", "", "1,5", "0x10"]),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
)


@bounded
@given(option=st.sampled_from(["--dt", "--speed", "--heading"]), value=NUMBER_TEXT)
def test_fuzz_linearize_options(capsys: pytest.CaptureFixture[str], option: str, value: str) -> None:
    rc = run(app, ["linearize", option, value, "--json"])
    _, err = capsys.readouterr()
    assert rc in (0, 1, 2), (rc, err)
    assert "Traceback" not in err
    if rc:
        assert len(err.strip().splitlines()) == 1 and err.startswith("amtc: error: "), err


@bounded
@given(option=st.sampled_from(["--seconds", "--offset-ft", "--heading-error-deg", "--speed-error-ft-s", "--dt", "--speed"]),
       value=NUMBER_TEXT)
def test_fuzz_hold_options_are_checked_before_flying(capsys: pytest.CaptureFixture[str], option: str, value: str) -> None:
    try:
        v = float(value)
        valid = np.isfinite(v)
    except ValueError:
        valid = False
    if valid:
        return  # a valid value would fly the hold (seconds of work): not this test's subject
    args = ["hold", "--seconds", "0.1"] + ([] if option == "--speed" else ["--speed", "0"]) + [option, value]
    rc = run(app, args)
    out, err = capsys.readouterr()
    assert rc == 2 and out == "" and len(err.strip().splitlines()) == 1 and option in err, (rc, err)


@bounded
@given(cmd=st.sampled_from([["cmd", "adapt", "on"], ["cmd", "controller", "amtc"], ["monitor", "--once"]]),
       value=NUMBER_TEXT)
def test_fuzz_bus_command_timeouts(capsys: pytest.CaptureFixture[str], cmd: list[str], value: str) -> None:
    try:
        valid = 0 < float(value) <= 3600
    except ValueError:
        valid = False
    if valid:
        return  # a valid timeout would wait for a flight that is not there
    rc = run(app, [*cmd, "--timeout", value, "--connect", "tcp/127.0.0.1:1"])
    _, err = capsys.readouterr()
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err, (rc, err)


# Paths whose refusal writes nothing even if a check regressed (the tests may run as root:
# never offer a writable system file or directory to an output option here).
@bounded
@given(path=st.sampled_from(["/proc/x", "/proc/self/status", "/sys/kernel", "/dev/null", "/dev/zero", "/proc",
                             "/"]),
       which=st.sampled_from([["design", "hover-short", "-o"], ["fly", "hover-short", "--quiet", "--out"],
                              ["fly", "hover-short", "--quiet", "--design"], ["component", "vehicle", "--config"],
                              ["compare", "hover-short", "--out"]]))
def test_fuzz_paths(capsys: pytest.CaptureFixture[str], path: str, which: list[str]) -> None:
    rc = run(app, [*which, path])
    _, err = capsys.readouterr()
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err, (rc, err)


# ---------------------------------------------------------------- bus messages

ALL_KINDS = list(wire.Kind)


@bounded
@given(kind=st.sampled_from(ALL_KINDS), data=st.binary(max_size=300), header=st.booleans(), n=st.integers(0, 70000),
       t=st.floats(allow_nan=True, allow_infinity=True))
def test_fuzz_wire_decode_every_kind(kind: wire.Kind, data: bytes, header: bool, n: int, t: float) -> None:
    payload = data
    if header:
        payload = wire.HEADER.pack(wire.MAGIC, wire.WIRE_VERSION, int(kind), 1, t, n % 65536) + data
    try:
        msg = wire.decode(payload, kind)
    except wire.WireError as exc:
        assert "\n" not in str(exc)
        return
    assert msg.kind is kind


@pytest.fixture(scope="module")
def hosts() -> dict[str, Any]:
    cfg = (ROOT / "crates" / "amtc-core" / "tests" / "data" / "hover-short-amtc.simconfig.json").read_text()
    return {n: _core.ComponentHost(cfg, n) for n in ("high_level", "mid_level", "controller", "vehicle", "adaptation")
            if n != "adaptation" or _core.ComponentHost(cfg, "high_level").has_adaptation()}


@bounded
@given(data=st.data())
def test_fuzz_offer_every_input_port(hosts: dict[str, Any], data: Any) -> None:
    name = data.draw(st.sampled_from(sorted(hosts)))
    h = hosts[name]
    port, size = data.draw(st.sampled_from(h.input_ports()))
    before = np.asarray(h.input(port), dtype=float).copy()
    vals = data.draw(st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=size, max_size=size))
    arr = np.asarray(vals, dtype=float)
    taken = h.offer_input(port, arr)
    after = np.asarray(h.input(port), dtype=float)
    if taken:
        assert np.array_equal(after, arr, equal_nan=True)
        assert np.all(np.isfinite(arr)), "a non-finite value was taken"
    else:
        assert np.array_equal(after, before, equal_nan=True)
