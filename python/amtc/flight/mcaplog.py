"""The flight log as MCAP, for Foxglove (and any MCAP reader): typed JSON channels.

Written by the ``mcap`` crate (Rust, the format's reference implementation, LZ4
chunks) through :class:`amtc._core.McapWriter`: the per-sample messages of a stretch of
rows are formatted and written in one native call (a pure-Python writer spent ≈ 20 µs on
each of the ≈ 11 messages per control step). Read back with the ``mcap`` Python library.
``foxglove-sdk`` would also write MCAP, but it encodes its built-in types as protobuf
and pulls in a native extension; JSON-encoded messages keep every value exactly as the
CSV's shortest-repr floats (a test reads both and compares them bit for bit), and
Foxglove reads ``jsonschema`` channels natively.

One log schema: the numeric channels are built from :data:`amtc.metrics.LOG_COLUMNS`
(the CSV's columns); each channel is a named group of those columns, and its fields
carry the column names. A column that no channel takes is an error at import time.
Time stamps are flight time (0 at the start of the flight, ns). NaN, which JSON cannot
hold, is written as ``null``.

Channels (see :data:`CHANNELS`, ``docs/foxglove-layout.json`` uses them):

- ``/vehicle/state`` state x (13), ``/setpoint`` set point x_d (13),
  ``/actuators/applied`` u as the plant applied it (5), ``/actuators/command`` the
  controller's command before the rate limits (5; null where a log has none),
  ``/actuators/saturated`` clipped at a position limit (5),
  ``/mode`` active mode or transition label, ``/task`` running task id,
  ``/alpha`` α (adapted, as flown) and ``alpha_unadapted`` (the design's ACM at the
  same states), ``/adaptation/apm_error``, ``/rotor`` rotor rpm and its set point;
- ``/vehicle/pose`` ``foxglove.PoseInFrame`` and ``/tf`` ``foxglove.FrameTransform``
  (frame ``ned`` under an ENU ``world``, so Foxglove's 3-D panel draws z up), ``/plan``
  ``foxglove.PosesInFrame`` (the planned waypoints, once at t = 0); positions in ft;
- ``/task/status`` every start, success, failure and preemption of a task;
- ``/events`` ``foxglove.Log`` with a level per event.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from amtc import _core
from amtc.errors import ConfigError
from amtc.flight.metrics import ROW_INDEX, FlightLog, log_rows
from amtc.schema import ACTUATOR_NAMES, LOG_COLUMNS, STATE_NAMES

__all__ = ["CHANNELS", "DERIVED_CHANNELS", "McapLogWriter", "read_mcap_log", "write_mcap_log"]

#: Numeric channels: topic -> (schema name, CSV columns it carries).
CHANNELS: dict[str, tuple[str, tuple[str, ...]]] = {
    "/vehicle/state": ("amtc.VehicleState", STATE_NAMES),
    "/setpoint": ("amtc.SetPoint", tuple(f"xd_{n}" for n in STATE_NAMES)),
    "/actuators/applied": ("amtc.ActuatorApplied", tuple(f"u_{n}" for n in ACTUATOR_NAMES)),
    "/actuators/command": ("amtc.ActuatorCommand", tuple(f"ucmd_{n}" for n in ACTUATOR_NAMES)),
    "/actuators/saturated": ("amtc.ActuatorSaturation", tuple(f"sat_{i}" for i in range(5))),
    "/mode": ("amtc.Mode", ("mode",)),
    "/task": ("amtc.Task", ("task_id",)),
    "/alpha": ("amtc.Alpha", ("alpha",)),
    "/adaptation/apm_error": ("amtc.ApmError", ("apm_error",)),
}
_COVERED = {c for _, cols in CHANNELS.values() for c in cols}
if _COVERED | {"t_s"} != set(LOG_COLUMNS):  # pragma: no cover - a schema change without this module
    raise ImportError(f"amtc.flight.mcaplog: log columns without a channel: {sorted(set(LOG_COLUMNS) - _COVERED - {'t_s'})}")

#: Channels computed from the log (not a second copy of a column).
DERIVED_CHANNELS: dict[str, str] = {
    "/rotor": "amtc.Rotor",
    "/vehicle/pose": "foxglove.PoseInFrame",
    "/tf": "foxglove.FrameTransform",
    "/plan": "foxglove.PosesInFrame",
    "/task/status": "amtc.TaskStatus",
    "/events": "foxglove.Log",
}

#: LZ4 level of the chunks (0: LZ4's fast default). LZ4 rather than zstd keeps the native
#: module's build short (zstd's C library was the longest step of a fresh build); the
#: file is larger (docs/performance.md), and compressing takes less time.
LZ4_LEVEL = 0

_STRING_COLUMNS = {"mode"}
_INT_COLUMNS = {"task_id"} | {f"sat_{i}" for i in range(5)}
#: foxglove.Log levels.
LOG_LEVEL = {"debug": 1, "info": 2, "warning": 3, "error": 4, "fatal": 5}
#: NED expressed in an ENU world: x_enu = east, y_enu = north, z_enu = up (180° about (1, 1, 0)/√2).
_NED_IN_ENU = {"x": math.sqrt(0.5), "y": math.sqrt(0.5), "z": 0.0, "w": 0.0}

_TIME = {
    "type": "object",
    "properties": {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0}},
}
_VEC3 = {"type": "object", "properties": {k: {"type": "number"} for k in "xyz"}}
_QUAT = {"type": "object", "properties": {k: {"type": "number"} for k in "xyzw"}}
_POSE = {"type": "object", "properties": {"position": _VEC3, "orientation": _QUAT}}


def _field_schema(col: str) -> dict[str, Any]:
    if col in _STRING_COLUMNS:
        return {"type": "string"}
    if col in _INT_COLUMNS:
        return {"type": "integer"}
    return {"type": ["number", "null"]}


def _object(title: str, props: Mapping[str, Any], description: str = "") -> bytes:
    body = {"title": title, "type": "object", "properties": dict(props)}
    if description:
        body["description"] = description
    return json.dumps(body, separators=(",", ":")).encode()


def _schemas() -> dict[str, bytes]:
    out = {}
    for _topic, (name, cols) in CHANNELS.items():
        props = {"timestamp": _TIME, **{c: _field_schema(c) for c in cols}}
        if name == "amtc.Alpha":
            props["alpha_unadapted"] = {"type": ["number", "null"]}
        out[name] = _object(name, props, "Columns of amtc's log.csv at control rate (units in the names); null = NaN")
    out["amtc.Rotor"] = _object("amtc.Rotor", {"timestamp": _TIME, "rotor_rpm": {"type": "number"},
                                               "xd_rotor_rpm": {"type": "number"}})
    out["amtc.TaskStatus"] = _object("amtc.TaskStatus", {
        "timestamp": _TIME, "task_id": {"type": "integer"},
        "status": {"type": "string", "enum": ["started", "succeeded", "failed", "preempted"]},
        "text": {"type": "string"}})
    out["foxglove.PoseInFrame"] = _object("foxglove.PoseInFrame", {
        "timestamp": _TIME, "frame_id": {"type": "string"}, "pose": _POSE})
    out["foxglove.PosesInFrame"] = _object("foxglove.PosesInFrame", {
        "timestamp": _TIME, "frame_id": {"type": "string"}, "poses": {"type": "array", "items": _POSE}})
    out["foxglove.FrameTransform"] = _object("foxglove.FrameTransform", {
        "timestamp": _TIME, "parent_frame_id": {"type": "string"}, "child_frame_id": {"type": "string"},
        "translation": _VEC3, "rotation": _QUAT})
    out["foxglove.Log"] = _object("foxglove.Log", {
        "timestamp": _TIME,
        "level": {"type": "integer", "description": "0 unknown, 1 debug, 2 info, 3 warning, 4 error, 5 fatal"},
        "message": {"type": "string"}, "name": {"type": "string"}, "file": {"type": "string"},
        "line": {"type": "integer", "minimum": 0}})
    return out


def _json_number(v: float) -> str:
    """A float as json.dumps writes it, NaN and infinities as ``null``."""
    return float.__repr__(v) if math.isfinite(v) else "null"


#: How each kind of column is written in a message's JSON text.
_TEXT: dict[str, Any] = {"num": _json_number, "int": int.__repr__, "str": json.dumps}


def _field_kinds() -> dict[str, list[tuple[str, str, str]]]:
    """Per numeric channel: ``(",\"name\":", column, kind)`` for each field, in order."""
    out: dict[str, list[tuple[str, str, str]]] = {}
    for topic, (name, ccols) in CHANNELS.items():
        fields = []
        for c in ccols:
            kind = "str" if c in _STRING_COLUMNS else "int" if c in _INT_COLUMNS else "num"
            fields.append(("," + json.dumps(c) + ":", c, kind))
        if name == "amtc.Alpha":
            fields.append((',"alpha_unadapted":', "alpha_unadapted", "num"))
        out[topic] = fields
    return out


def _ns(t_s: float) -> int:
    return max(0, int(round(t_s * 1e9)))


def _stamp(ns: int) -> dict[str, int]:
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _num(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


_WARNING_RE = re.compile(r"^(task \d+ failed|task \d+: failure policy|mission command rejected)")


def event_level(ev: Mapping[str, Any]) -> int:
    """The foxglove.Log level of an event: faults are errors, warnings and failed tasks
    warnings, everything else info."""
    kind = str(ev.get("kind", "")).lower()
    detail = str(ev.get("detail", ""))
    if kind == "fault" or " reported a fault " in detail:
        return LOG_LEVEL["error"]
    if kind == "warning" or _WARNING_RE.match(detail):
        return LOG_LEVEL["warning"]
    return LOG_LEVEL["info"]


def task_status_of(ev: Mapping[str, Any]) -> str | None:
    """``started``/``succeeded``/``failed``/``preempted`` for a planner event about a task."""
    if str(ev.get("kind", "")).lower() != "task" or ev.get("task_id") is None:
        return None
    d = str(ev["detail"])
    head = f"task {ev['task_id']} "
    if not d.startswith(head):
        return None
    rest = d[len(head):]
    for word in ("succeeded", "failed", "preempted"):
        if rest.startswith(word):
            return word
    return "started" if d.endswith(" started") else None


def _columns(log: FlightLog, unadapted_alpha: np.ndarray | None) -> dict[str, list[Any]]:
    """Every CSV column of the log as a list (the same values write_log_csv writes)."""
    n = len(log)
    cols: dict[str, list[Any]] = {"t_s": log.t_s.tolist()}
    for i, nm in enumerate(STATE_NAMES):
        cols[nm] = log.x[:, i].tolist()
        cols[f"xd_{nm}"] = log.x_d[:, i].tolist()
    ucmd = log.u_cmd if log.u_cmd is not None else np.full((n, len(ACTUATOR_NAMES)), np.nan)
    for i, nm in enumerate(ACTUATOR_NAMES):
        cols[f"u_{nm}"] = log.u[:, i].tolist()
        cols[f"ucmd_{nm}"] = ucmd[:, i].tolist()
    for i in range(5):
        cols[f"sat_{i}"] = log.saturated[:, i].astype(int).tolist()
    cols["mode"] = [str(m) for m in log.mode.tolist()]
    cols["alpha"] = log.alpha.tolist()
    cols["task_id"] = log.task_id.tolist()
    cols["apm_error"] = (log.apm_error if log.apm_error is not None else np.full(n, np.nan)).tolist()
    cols["alpha_unadapted"] = (unadapted_alpha if unadapted_alpha is not None else np.full(n, np.nan)).tolist()
    return cols


def write_mcap_log(
    log: FlightLog,
    events: Sequence[Mapping[str, Any]],
    path: str | Path,
    *,
    plan_ned_ft: np.ndarray | None = None,
    unadapted_alpha: np.ndarray | None = None,
    metadata: Mapping[str, str] | None = None,
) -> None:
    """Write a flight's log and events as MCAP (channels: module docstring).

    Parameters
    ----------
    log : FlightLog
        The flight's log (the same object ``log.csv`` is written from).
    events : sequence of mappings
        The flight's events (``t_s, source, kind, task_id, detail``).
    path : str or Path
        Output file (written whole, then renamed into place).
    plan_ned_ft : ndarray, shape (m, 3), optional
        Planned waypoints for ``/plan``.
    unadapted_alpha : ndarray, shape (n,), optional
        α of the design's ACMs at the logged states (``/alpha`` field ``alpha_unadapted``).
    metadata : mapping, optional
        Written as the file's ``amtc`` metadata record (scenario, controller, ...).
    """
    w = McapLogWriter(path, plan_ned_ft=plan_ned_ft)
    try:
        w.add(log, events, unadapted_alpha=unadapted_alpha)
        w.finish(metadata=metadata)
    finally:
        w.close()


class McapLogWriter:
    """An MCAP flight log written as the flight goes: :meth:`add` takes the rows (and the
    events) of the latest stretch of flight, :meth:`finish` writes the rest and renames the
    file into place. Memory stays bounded (the writer compresses chunk by chunk); the file
    is the one :func:`write_mcap_log` writes for the whole log at once, byte for byte (an
    event goes before the first sample at or after its time, whichever call brought it).

    Parameters
    ----------
    path : str or Path
        Output file (written as ``PATH.part`` until :meth:`finish`).
    plan_ned_ft : ndarray, shape (m, 3), optional
        Planned waypoints for ``/plan``.
    """

    def __init__(self, path: str | Path, *, plan_ned_ft: np.ndarray | None = None) -> None:
        self.path = Path(path)
        self._tmp = self.path.with_name(self.path.name + ".part")
        self._pending: list[Mapping[str, Any]] = []
        self._dumps = json.JSONEncoder(separators=(",", ":"), allow_nan=False).encode
        w = _core.McapWriter(str(self._tmp), "amtc (mcap-rs)", LZ4_LEVEL)
        self._w = w
        try:
            sid = {name: w.add_schema(name, "jsonschema", data) for name, data in _schemas().items()}
            self._ch: dict[str, int] = {}
            for topic, (name, _cols) in CHANNELS.items():
                self._ch[topic] = w.add_channel(topic, sid[name], "json")
            for topic, name in DERIVED_CHANNELS.items():
                self._ch[topic] = w.add_channel(topic, sid[name], "json")
            # Per sample, in this order: the numeric channels, /rotor, /vehicle/pose.
            for topic, fields in _FIELDS.items():
                w.plan_fields(self._ch[topic], [(json.dumps(c), ROW_INDEX[c], "mode" if kind == "str" else kind)
                                                for _key, c, kind in fields])
            w.plan_fields(self._ch["/rotor"], [(json.dumps(c), ROW_INDEX[c], "num") for c in ("rotor_rpm", "xd_rotor_rpm")])
            w.plan_pose(self._ch["/vehicle/pose"], [ROW_INDEX[c] for c in ("x_ft", "y_ft", "z_ft")],
                        [ROW_INDEX[c] for c in ("phi_rad", "theta_rad", "psi_rad")])
        except BaseException:
            w.close()
            raise
        self._plan = plan_ned_ft
        self._started = False

    def _put(self, topic: str, ns: int, msg: dict[str, Any]) -> None:
        self._w.message(self._ch[topic], ns, self._dumps(msg).encode())

    def _start(self) -> None:
        if self._started:
            return
        self._started = True
        self._put("/tf", 0, {"timestamp": _stamp(0), "parent_frame_id": "world", "child_frame_id": "ned",
                             "translation": {"x": 0.0, "y": 0.0, "z": 0.0}, "rotation": _NED_IN_ENU})
        plan = self._plan
        if plan is not None and len(plan):
            ident = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
            poses = [{"position": {"x": float(p[0]), "y": float(p[1]), "z": float(p[2])}, "orientation": ident}
                     for p in np.asarray(plan, dtype=float)]
            self._put("/plan", 0, {"timestamp": _stamp(0), "frame_id": "ned", "poses": poses})

    def add(
        self,
        log: FlightLog,
        events: Sequence[Mapping[str, Any]] = (),
        *,
        unadapted_alpha: np.ndarray | None = None,
        rows: tuple[np.ndarray, list[str]] | None = None,
    ) -> None:
        """Write the samples of ``log`` (the next stretch of the flight) with the events
        that happened up to them; later events wait for the next call or :meth:`finish`.
        ``rows``: ``log_rows(log, unadapted_alpha)`` when the caller has it already."""
        self._start()
        table, labels = rows if rows is not None else log_rows(log, unadapted_alpha)
        texts = [json.dumps(m) for m in labels]
        n = len(table)
        times = np.maximum(0, np.rint(table[:, 0] * 1e9)).astype(np.int64)  # _ns of each row
        # Time-ordered: per sample every channel (natively, a run of rows at a time), an
        # event before the first sample at or after its time.
        ev_sorted = sorted([*self._pending, *events], key=lambda e: float(e["t_s"]))
        ei, k0 = 0, 0
        while ei < len(ev_sorted):
            k = int(np.searchsorted(times, _ns(float(ev_sorted[ei]["t_s"])), side="left"))
            if k >= n:
                break
            self._w.rows(table, 0, texts, k0, k)
            k0 = k
            _put_event(self._put, ev_sorted[ei])
            ei += 1
        self._w.rows(table, 0, texts, k0, n)
        self._pending = ev_sorted[ei:]

    def finish(self, *, metadata: Mapping[str, str] | None = None) -> None:
        """Write the events still waiting and the ``amtc`` metadata record (scenario,
        controller, completion: known at the end), close the file and rename it into place."""
        self._start()
        for ev in self._pending:
            _put_event(self._put, ev)
        self._pending = []
        if metadata:
            self._w.metadata("amtc", {str(k): str(v) for k, v in metadata.items()})
        self._w.finish()
        self._tmp.replace(self.path)

    def close(self) -> None:
        """Close without finishing (after a failure): the ``.part`` file is left."""
        self._w.close()


def _put_event(put: Any, ev: Mapping[str, Any]) -> None:
    ns = _ns(float(ev["t_s"]))
    st = _stamp(ns)
    text = str(ev["detail"])
    put("/events", ns, {"timestamp": st, "level": event_level(ev), "message": text,
                        "name": str(ev.get("source", "")), "file": "", "line": 0})
    status = task_status_of(ev)
    if status is not None:
        put("/task/status", ns, {"timestamp": st, "task_id": int(ev["task_id"]), "status": status, "text": text})


def read_mcap_log(path: str | Path) -> dict[str, list[dict[str, Any]]]:
    """Read an MCAP log back: topic -> decoded JSON messages in log-time order, each
    with ``log_time_ns`` added (``null`` fields stay ``None``).

    Raises
    ------
    ConfigError
        The file is not a readable MCAP log.
    """
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    out: dict[str, list[dict[str, Any]]] = {}
    try:
        with open(path, "rb") as fh:
            reader = make_reader(fh)
            for _schema, channel, message in reader.iter_messages(log_time_order=True):
                msg = json.loads(message.data)
                msg["log_time_ns"] = message.log_time
                out.setdefault(channel.topic, []).append(msg)
    except (OSError, McapError, ValueError) as exc:
        raise ConfigError(f"{path}: not a readable MCAP log ({exc})") from None
    return out


#: The numeric channels' fields (after the column sets they depend on).
_FIELDS = _field_kinds()
