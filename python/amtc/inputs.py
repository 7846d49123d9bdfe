"""One reading path for every input file: bytes checked, parsed with limits, one-line errors.

Every file amtc reads from a user — scenario YAML, vehicle TOML, design JSON, the re-plan
file of ``amtc cmd replan``, the run file of a distributed component — goes through
:func:`read_text` and one of :func:`parse_yaml`, :func:`parse_json`, :func:`check_toml`
before any model sees it:

1. the path must name a regular file (not a directory, FIFO or device: ``/dev/zero``
   would otherwise be read until memory runs out) no larger than the kind's size cap;
2. the bytes must be UTF-8 (a decode error names the byte offset);
3. the parser runs with limits: nesting depth :data:`MAX_DEPTH`, at most
   :data:`MAX_NODES` values, and, for YAML, no anchors or aliases at all (an alias bomb
   is refused while composing, before anything is expanded; the project's files never
   need them);
4. the result is handed to the typed validators (pydantic for scenarios, the core for
   vehicles, :mod:`amtc.design.file` for designs), whose errors name the key path.

Every refusal is an :class:`InputError` (a :class:`~amtc.errors.ConfigError`) whose
message is one line: ``FILE[:LINE]: KEY.PATH = VALUE: reason``, the value shortened by
:func:`short` — which stops building the text at its limit, so a huge value is never
expanded to be printed. The limits are documented in ``docs/hardening.md``.
"""

from __future__ import annotations

import json
import math
import os
import stat
import tomllib
from pathlib import Path
from typing import Any

import yaml

from amtc.errors import ConfigError

__all__ = [
    "MAX_BYTES",
    "MAX_DEPTH",
    "MAX_NODES",
    "InputError",
    "check_regular_file",
    "check_toml",
    "parse_json",
    "parse_yaml",
    "read_text",
    "read_vehicle_toml",
    "short",
]

#: Size cap per kind of file, bytes. A scenario or re-plan is a few kB (the paper
#: mission is 3 kB); a design file of the paper's three modes is 1.4 MB; a run file
#: carries the SimConfig with the design inside. Each cap keeps the worst case of
#: reading, parsing and validating well inside the issue's 5 s (docs/hardening.md).
MAX_BYTES: dict[str, int] = {
    "scenario": 128 << 10,
    "replan": 128 << 10,
    "vehicle": 256 << 10,
    "design": 8 << 20,
    "run": 32 << 20,
    "auth": 64 << 10,
}
#: Deepest nesting of mappings and lists (a scenario needs 7).
MAX_DEPTH = 32
#: Most values (scalars, mappings and lists) in one YAML or JSON document. The paper
#: mission holds about 400; a design file of the paper's modes about 42 000 numbers.
MAX_NODES: dict[str, int] = {"scenario": 25_000, "replan": 25_000, "design": 1_000_000, "run": 2_000_000}
#: Longest value text in an error message.
SHORT_CHARS = 60


class InputError(ConfigError):
    """An input file is refused: the message is one line naming the file, the key path and
    the value.

    Parameters
    ----------
    file : str
        The file.
    key_path : str
        Key path of the offending value (``sections[0].limits``); empty for the whole file.
    value : str
        The offending value, already shortened; empty when there is none.
    reason : str
        Why it is refused.
    line : int or None
        1-based line, when the parser knows it.
    """

    def __init__(self, file: str, key_path: str, value: str, reason: str, *, line: int | None = None) -> None:
        self.file = file
        self.key_path = key_path
        self.value = value
        self.reason = reason
        self.line = line
        where = f"{file}:{line}" if line is not None else file
        if key_path and value:
            msg = f"{where}: {key_path} = {value}: {reason}"
        elif key_path:
            msg = f"{where}: {key_path}: {reason}"
        else:
            msg = f"{where}: {reason}"
        super().__init__(one_line(msg))


def one_line(text: str, limit: int = 400) -> str:
    """``text`` on one line (newlines and tabs as spaces), at most ``limit`` characters."""
    flat = " ".join(str(text).split())
    return flat if len(flat) <= limit else flat[: limit - 3] + "..."


def short(value: Any, limit: int = SHORT_CHARS) -> str:
    """``value`` as written in a file (60, not 60.0), one line, at most ``limit`` characters.

    The text is built piece by piece and abandoned at the limit, so a deeply nested or a
    shared (aliased) structure costs at most ``limit`` characters of work.
    """
    out: list[str] = []
    budget = [limit + 1]

    def put(s: str) -> bool:
        out.append(s[: budget[0]])
        budget[0] -= len(s)
        return budget[0] > 0

    def walk(v: Any, depth: int) -> bool:
        if depth > 8:
            return put("...")
        if isinstance(v, bool):
            return put("true" if v else "false")
        if isinstance(v, float):
            if math.isfinite(v) and v.is_integer() and abs(v) < 1e15:
                return put(str(int(v)))
            return put(repr(v))
        if isinstance(v, int):
            return put(str(v) if v.bit_length() < 200 else f"<integer of {v.bit_length()} bits>")
        if isinstance(v, (list, tuple)):
            if not put("["):
                return False
            for i, item in enumerate(v):
                if (i and not put(", ")) or not walk(item, depth + 1):
                    return False
            return put("]")
        if isinstance(v, dict):
            if not put("{"):
                return False
            for i, (k, item) in enumerate(v.items()):
                if (i and not put(", ")) or not walk(k, depth + 1) or not put(": ") or not walk(item, depth + 1):
                    return False
            return put("}")
        if isinstance(v, str):
            s = v[: limit + 1]
            return put(s if s and not any(c.isspace() for c in s) and s.isprintable() else json.dumps(s))
        if v is None:
            return put("null")
        return put(type(v).__name__)

    walk(value, 0)
    text = "".join(out)
    return text if len(text) <= limit else text[: limit - 3] + "..."


# ---------------------------------------------------------------- bytes


def check_regular_file(path: str | Path, kind: str, *, label: str | None = None) -> int:
    """Check that ``path`` is a readable regular file within the cap of ``kind``.

    Returns
    -------
    int
        The file's size, bytes.

    Raises
    ------
    InputError
        Missing, not a regular file (directory, device, FIFO), or larger than the cap.
    """
    name = label or str(path)
    try:
        st = os.stat(path)
    except OSError as exc:
        raise InputError(name, "", "", f"cannot read the {kind} file ({exc.strerror or exc})") from None
    if stat.S_ISDIR(st.st_mode):
        raise InputError(name, "", "", f"is a directory, not a {kind} file")
    if not stat.S_ISREG(st.st_mode):
        raise InputError(name, "", "", f"is not a regular file (a device, FIFO or socket), not a {kind} file")
    cap = MAX_BYTES[kind]
    if st.st_size > cap:
        raise InputError(name, "", "", f"{st.st_size} bytes: larger than the {kind} file limit of {cap} bytes")
    return int(st.st_size)


def read_text(path: str | Path, kind: str, *, label: str | None = None) -> str:
    """Read a whole input file as UTF-8 text, checked (:func:`check_regular_file`).

    Raises
    ------
    InputError
        As :func:`check_regular_file`, or for bytes that are not UTF-8 (naming the offset).
    """
    name = label or str(path)
    check_regular_file(path, kind, label=label)
    cap = MAX_BYTES[kind]
    try:
        with open(path, "rb") as f:
            data = f.read(cap + 1)  # the file may have grown since the stat
    except OSError as exc:
        raise InputError(name, "", "", f"cannot read the {kind} file ({exc.strerror or exc})") from None
    return decode_text(data, kind, name)


def decode_text(data: bytes, kind: str, name: str) -> str:
    """Check size and UTF-8 of bytes already read (a file's or a built-in resource's)."""
    cap = MAX_BYTES[kind]
    if len(data) > cap:
        raise InputError(name, "", "", f"larger than the {kind} file limit of {cap} bytes")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise InputError(name, f"byte {exc.start}", f"0x{data[exc.start]:02x}", "not UTF-8 text",
                         line=line) from None
    if "\x00" in text:
        line = text.count("\n", 0, text.index("\x00")) + 1
        raise InputError(name, "", "", "NUL character: not a text file", line=line)
    return text.removeprefix("\ufeff")


# ---------------------------------------------------------------- YAML


class _Refused(Exception):
    def __init__(self, reason: str, mark: Any) -> None:
        super().__init__(reason)
        self.reason = reason
        self.line = mark.line + 1 if mark is not None else None


_Base: Any = getattr(yaml, "CSafeLoader", yaml.SafeLoader)  # libyaml when PyYAML has it


class LimitedLoader(_Base):  # type: ignore[misc, valid-type]
    """The safe YAML loader (libyaml's when available) that refuses a key given twice in
    one mapping or a key that is not a plain value. Use it through :func:`parse_yaml`,
    which first checks the event stream for anchors, aliases, depth and counts."""

    def construct_mapping(self, node: Any, deep: bool = False) -> Any:
        if isinstance(node, yaml.MappingNode):
            seen: set[Any] = set()
            for key_node, _ in node.value:
                key = self.construct_object(key_node, deep=deep)
                try:
                    dup = key in seen
                    seen.add(key)
                except TypeError:
                    raise _Refused(f"a key must be a plain value, not {type(key).__name__}", key_node.start_mark) from None
                if dup:
                    raise _Refused(f"duplicate key {short(key, 30)}", key_node.start_mark)
        return super().construct_mapping(node, deep=deep)


LimitedLoader.add_constructor(
    yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, lambda loader, node: loader.construct_mapping(node)
)


def _scan_events(text: str, max_nodes: int) -> None:
    """Walk the parser's events (no composing, nothing expanded): refuse an anchor or an
    alias, nesting deeper than :data:`MAX_DEPTH`, more than ``max_nodes`` values."""
    depth = 0
    nodes = 0
    for event in yaml.parse(text, Loader=_Base):
        if isinstance(event, yaml.AliasEvent):
            raise _Refused(f"YAML alias *{short(event.anchor, 20)}: anchors and aliases are not accepted",
                           event.start_mark)
        if isinstance(event, yaml.NodeEvent):
            if event.anchor is not None:
                raise _Refused(f"YAML anchor &{short(event.anchor, 20)}: anchors and aliases are not accepted",
                               event.start_mark)
            nodes += 1
            if nodes > max_nodes:
                raise _Refused(f"more than {max_nodes} values", event.start_mark)
            if isinstance(event, yaml.CollectionStartEvent):
                depth += 1
                if depth > MAX_DEPTH:
                    raise _Refused(f"nested deeper than {MAX_DEPTH} levels", event.start_mark)
        elif isinstance(event, yaml.CollectionEndEvent):
            depth -= 1


def parse_yaml(text: str, *, name: str, kind: str = "scenario") -> Any:
    """Parse YAML text with limits: the event stream is checked first (no anchors or
    aliases, depth, counts), then the document is built by :class:`LimitedLoader`.

    Raises
    ------
    InputError
        Syntax error, an anchor or alias, too deep, too many values, a duplicate or
        unhashable key, or a scalar the safe constructor cannot build (naming the line).
    """
    try:
        _scan_events(text, MAX_NODES.get(kind, 100_000))
        return yaml.load(text, Loader=LimitedLoader)  # noqa: S506 — a safe loader
    except _Refused as exc:
        raise InputError(name, "", "", exc.reason, line=exc.line) from None
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line = mark.line + 1 if mark is not None else None
        problem = exc.problem or exc.context or "YAML error"
        raise InputError(name, "", "", f"YAML syntax error: {one_line(problem, 160)}", line=line) from None
    except yaml.YAMLError as exc:
        raise InputError(name, "", "", f"YAML error: {one_line(str(exc), 120)}") from None
    except (ValueError, TypeError, OverflowError, RecursionError) as exc:
        # A scalar the constructor cannot build (an integer of 5000 digits, a date 2001-13-45).
        raise InputError(name, "", "", f"invalid value ({one_line(str(exc), 120)})") from None


# ---------------------------------------------------------------- JSON


def _reject_constant(token: str) -> Any:
    raise ValueError(f"{token} is not a number amtc accepts")


def parse_json(text: str, *, name: str, kind: str = "design") -> Any:
    """Parse JSON text with limits: finite numbers only (no NaN/Infinity), nesting depth
    :data:`MAX_DEPTH`, at most ``MAX_NODES[kind]`` values.

    Raises
    ------
    InputError
        Syntax error (naming the line), a non-finite constant, too deep, too many values.
    """
    try:
        doc = json.loads(text, parse_constant=_reject_constant)
    except json.JSONDecodeError as exc:
        raise InputError(name, "", "", f"invalid JSON ({exc.msg})", line=exc.lineno) from None
    except RecursionError:
        raise InputError(name, "", "", f"nested deeper than {MAX_DEPTH} levels") from None
    except (ValueError, OverflowError) as exc:
        raise InputError(name, "", "", f"invalid JSON value ({one_line(str(exc), 120)})") from None
    check_tree(doc, name=name, max_nodes=MAX_NODES.get(kind, 200_000))
    return doc


def check_tree(doc: Any, *, name: str, max_nodes: int, max_depth: int = MAX_DEPTH) -> None:
    """Walk a parsed document without recursion; refuse a too deep or too large one and a
    non-finite float (JSON's ``1e999``, TOML's ``nan``/``inf``). Scalars are checked in
    one pass per container, only containers are pushed."""
    stack: list[tuple[Any, int, str]] = [(doc, 1, "")]
    nodes = 1
    finite = math.isfinite
    while stack:
        v, depth, path = stack.pop()
        if depth > max_depth:
            raise InputError(name, path, "", f"nested deeper than {max_depth} levels")
        if isinstance(v, dict):
            items: Any = v.items()
            label = lambda k, path=path: f"{path}.{k}" if path else str(k)  # noqa: E731
        elif isinstance(v, list):
            items = enumerate(v)
            label = lambda i, path=path: f"{path}[{i}]"  # noqa: E731
        else:
            if isinstance(v, float) and not finite(v):
                raise InputError(name, path, short(v), "must be a finite number")
            continue
        nodes += len(v)
        if nodes > max_nodes:
            raise InputError(name, "", "", f"more than {max_nodes} values")
        if isinstance(v, list):
            try:
                # A list of numbers only, all finite (a finite sum; a design's gains and
                # models are ≈ 200 000 of them): nothing to look at one by one.
                if finite(sum(v)):
                    continue
            except (TypeError, OverflowError):  # not only numbers (or huge ints): item by item
                pass
        for k, item in items:
            t = type(item)
            if t is float:
                if not finite(item):
                    raise InputError(name, label(k), short(item), "must be a finite number")
            elif t is dict or t is list:
                stack.append((item, depth + 1, label(k)))


# ---------------------------------------------------------------- TOML


def check_toml(text: str, *, name: str) -> dict[str, Any]:
    """Parse TOML text with the standard library (limits: depth, values, finite floats)
    before the core parses it again for the vehicle model; returns the tables.

    Raises
    ------
    InputError
        Syntax error (naming the line and column), too deep, too many values, nan/inf.
    """
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(name, "<toml>", "", f"TOML syntax error: {one_line(str(exc), 160)}") from None
    except RecursionError:
        raise InputError(name, "<toml>", "", f"nested deeper than {MAX_DEPTH} levels") from None
    except (ValueError, OverflowError) as exc:
        raise InputError(name, "<toml>", "", f"invalid value ({one_line(str(exc), 120)})") from None
    check_tree(doc, name=name, max_nodes=20_000)
    return doc


def read_vehicle_toml(path: str | Path, *, label: str | None = None) -> str:
    """Read a vehicle TOML file through the checks above (size, UTF-8, TOML limits); the
    text for the core's parser.

    Raises
    ------
    InputError
    """
    name = label or str(path)
    text = read_text(path, "vehicle", label=label)
    check_toml(text, name=name)
    return text
