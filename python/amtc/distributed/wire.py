"""Wire format of a distributed flight: key expressions and the message encoding.

Every port message is one Zenoh sample whose payload is a fixed 24-byte little-endian
header followed by a body::

    offset size  field
    0      4     magic   b"AMTC"
    4      1     version (WIRE_VERSION = 1)
    5      1     kind    (Kind)
    6      8     seq     u64, per publisher, increasing
    14     8     t_s     f64, simulated time the value belongs to
    22     2     n       u16, number of body elements
    24     8·n   body    n × f64 (port kinds) — or n bytes of UTF-8 JSON (COMMAND, ACK)

The body length of every port kind is fixed, except PREVIEW whose length depends on
the flight's horizon N (13·(N+1)): its receivers and senders pass the flight's size.

A receiver checks every message (:func:`decode`): magic, version, the kind expected on
that key, the exact size (header + body), the body length the kind requires, and that
``t_s`` and every value are finite; a bad message raises :class:`WireError` and the
receiving component drops and counts it (:class:`DropCounter`) instead of acting on it.
The format is documented in ``docs/distributed.md``.
"""

from __future__ import annotations

import enum
import functools
import json
import math
import struct
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from amtc import _core

#: The layout of every kind, from the native core (``flight/wire.rs``): the one definition.
_LAYOUT: dict[str, dict[str, Any]] = {k["name"]: k for k in _core.WIRE_KINDS}
MAGIC: bytes = _core.WIRE_MAGIC
WIRE_VERSION: int = _core.WIRE_VERSION
#: ``struct`` codes of the header's field types (the fields themselves are the core's).
_STRUCT_CODE = {"bytes": "s", "u8": "B", "u16": "H", "u64": "Q", "f64": "d"}


def _header_struct() -> struct.Struct:
    fmt, at = "<", 0
    for name, offset, size, ty in _core.WIRE_HEADER:
        if offset != at:
            raise RuntimeError(f"wire header field {name} at {offset}, expected {at}")
        fmt += (f"{size}s" if ty == "bytes" else _STRUCT_CODE[ty])
        at += size
    st = struct.Struct(fmt)
    if st.size != _core.WIRE_HEADER_SIZE:
        raise RuntimeError(f"wire header of {st.size} bytes, the core says {_core.WIRE_HEADER_SIZE}")
    return st


#: The header (fields, offsets and types from the native core, ``flight/wire.rs``).
HEADER = _header_struct()
HEADER_SIZE: int = _core.WIRE_HEADER_SIZE
#: Longest JSON body of a command or acknowledgement, bytes.
MAX_TEXT_BYTES = 65535

NX, NU = len(_core.STATE_NAMES), len(_core.INPUT_NAMES)


def _code(name: str) -> int:
    return int(_LAYOUT[name]["code"])


class Kind(enum.IntEnum):
    """Message kinds (the header's ``kind`` byte), codes from the native core."""

    STATE = _code("STATE")
    SETPOINT = _code("SETPOINT")
    TASK = _code("TASK")
    TASK_STATUS = _code("TASK_STATUS")
    U = _code("U")
    MODE = _code("MODE")
    COMMAND = _code("COMMAND")
    SUPERVISOR = _code("SUPERVISOR")
    ACK = _code("ACK")
    HEARTBEAT = _code("HEARTBEAT")
    APPLIED_U = _code("APPLIED_U")
    PREVIEW = _code("PREVIEW")
    ACM_UPDATE = _code("ACM_UPDATE")
    ADAPT_STATUS = _code("ADAPT_STATUS")
    LINK = _code("LINK")


#: The mid level's preview of a flight with a native configuration's default horizon N = 20
#: (13·(N+1); scenarios default to N = 30, and a flight passes its own size).
DEFAULT_PREVIEW_SIZE = NX * 21
#: Body length (f64 elements) each port kind must carry; None = text (JSON) body. The
#: preview's is the flight's (:data:`VARIABLE_SIZE`; :data:`DEFAULT_PREVIEW_SIZE` here).
BODY_SIZE: dict[Kind, int | None] = {
    k: (DEFAULT_PREVIEW_SIZE if _LAYOUT[k.name]["variable"] else _LAYOUT[k.name]["size"]) for k in Kind
}
#: Kinds whose body length is the flight's (a multiple of NX), passed as ``size``.
VARIABLE_SIZE = {k for k in Kind if _LAYOUT[k.name]["variable"]}
#: Topic (last key segment) of each kind; heartbeats are ``heartbeat/<component>``.
TOPIC: dict[Kind, str] = {k: str(_LAYOUT[k.name]["topic"]) for k in Kind}
#: Kinds on the wire of every flight (heartbeats aside), and those added by an
#: adaptation process.
BASE_KINDS = (Kind.STATE, Kind.SETPOINT, Kind.TASK, Kind.TASK_STATUS, Kind.U, Kind.MODE, Kind.COMMAND,
              Kind.SUPERVISOR, Kind.ACK, Kind.LINK)
#: Who may publish each kind (the core's table; ``"<own>"``: a heartbeat's own component).
PUBLISHERS: dict[Kind, tuple[str, ...]] = {k: tuple(_LAYOUT[k.name]["publishers"]) for k in Kind}
#: Roles on the bus besides the components: supervisor, commander, monitor.
BUS_ROLES: tuple[str, ...] = tuple(_core.BUS_ROLES)
ADAPTATION_KINDS = (Kind.APPLIED_U, Kind.PREVIEW, Kind.ACM_UPDATE, Kind.ADAPT_STATUS)


def span(kind: Kind, name: str) -> slice:
    """The values of field ``name`` of a ``kind`` body (offsets from the native core)."""
    off, n = _LAYOUT[kind.name]["fields"][name]
    return slice(int(off), int(off) + int(n))


def get(kind: Kind, body: Any, name: str) -> float:
    """The one value of field ``name`` in a ``kind`` body."""
    return float(body[span(kind, name).start])


def build_list(kind: Kind, **fields: Any) -> list[float]:
    """A ``kind`` body from its named fields (missing ones are 0) as a list of floats
    (what :func:`encode` packs without numpy)."""
    size = BODY_SIZE[kind]
    assert size is not None
    out = [0.0] * size
    for name, v in fields.items():
        sl = span(kind, name)
        if sl.stop - sl.start == 1 and not isinstance(v, (np.ndarray, list, tuple)):
            out[sl.start] = float(v)
        else:
            out[sl] = v.tolist() if isinstance(v, np.ndarray) else [float(x) for x in v]
    return out


def build(kind: Kind, **fields: Any) -> NDArray[np.float64]:
    """A ``kind`` body from its named fields (missing ones are 0)."""
    size = BODY_SIZE[kind]
    assert size is not None
    out = np.zeros(size)
    for name, v in fields.items():
        out[span(kind, name)] = v
    return out


def flight_kinds(adaptation: bool) -> tuple[Kind, ...]:
    """The kinds (heartbeats aside) a flight puts on the wire and receives."""
    return BASE_KINDS + (ADAPTATION_KINDS if adaptation else ())


#: The adaptation's ``status`` port in order (names; the core's ``ADAPT_STATUS_PORT``).
ADAPT_STATUS_PORT: tuple[str, ...] = tuple(name for name, _ in _core.ADAPT_STATUS_PORT)


def adapt_status_to_wire(status: Any) -> NDArray[np.float64]:
    """The adaptation's ``status`` port (NaN fields) as its wire body (finite; the core's
    conversion: a NaN-able value travels as a ``has_<name>`` flag and the value)."""
    return np.asarray(_core.adapt_status_to_wire([float(x) for x in status]))


def adapt_status_from_wire(body: Any) -> list[float]:
    """Inverse of :func:`adapt_status_to_wire` (the port's values, NaN restored)."""
    return list(_core.adapt_status_from_wire([float(x) for x in body]))


def mode_to_wire(mode: Any) -> NDArray[np.float64]:
    """The controller's ``mode`` port ``[code, α]`` (α NaN outside a transition) as its
    wire body (a flag and α, finite; the core's conversion)."""
    return np.asarray(_core.mode_to_wire([float(x) for x in mode]))


def mode_from_wire(body: Any) -> list[float]:
    """Inverse of :func:`mode_to_wire`: ``[code, α]``."""
    return list(_core.mode_from_wire([float(x) for x in body]))


KIND_OF_TOPIC: dict[str, Kind] = {v: k for k, v in TOPIC.items()}


class WireError(ValueError):
    """A received message that does not follow the wire format (dropped and counted)."""


def key(vehicle: str, kind: Kind, component: str | None = None) -> str:
    """Key expression of a message kind: ``amtc/<vehicle>/<topic>`` (heartbeats
    ``amtc/<vehicle>/heartbeat/<component>``)."""
    if not vehicle or "/" in vehicle or "*" in vehicle:
        raise ValueError(f"vehicle name {vehicle!r}: must be non-empty, without '/' or '*'")
    base = f"amtc/{vehicle}/{TOPIC[kind]}"
    if kind is Kind.HEARTBEAT:
        if not component:
            raise ValueError("a heartbeat key needs the component name")
        return f"{base}/{component}"
    return base


def kind_of_key(vehicle: str, key_expr: str) -> Kind | None:
    """The kind a key carries, or None for a key outside this vehicle's scheme."""
    prefix = f"amtc/{vehicle}/"
    if not key_expr.startswith(prefix):
        return None
    rest = key_expr[len(prefix):].split("/")
    if rest[0] == "heartbeat":
        return Kind.HEARTBEAT if len(rest) == 2 and rest[1] else None
    return KIND_OF_TOPIC.get(rest[0]) if len(rest) == 1 else None


@dataclass(frozen=True)
class Message:
    """A decoded message: ``values`` for port kinds, ``text`` (parsed JSON) for
    commands and acknowledgements."""

    kind: Kind
    seq: int
    t_s: float
    values: NDArray[np.float64] | None = None
    text: Any = None


def encode(kind: Kind, seq: int, t_s: float, values: Any, *, size: int | None = None) -> bytes:
    """Encode a port message (``values``: array-like of the kind's body size — ``size``
    for a kind of :data:`VARIABLE_SIZE`) or, for COMMAND/ACK, a JSON-serializable object.

    Raises
    ------
    ValueError
        A wrong body size, a non-finite value or time, or a too-long text.
    """
    if not math.isfinite(t_s):
        raise ValueError(f"t_s = {t_s}: must be finite")
    size = _size(kind, size)
    if size is None:
        body = json.dumps(values, allow_nan=False, separators=(",", ":")).encode("utf-8")
        if len(body) > MAX_TEXT_BYTES:
            raise ValueError(f"{kind.name} text of {len(body)} bytes exceeds {MAX_TEXT_BYTES}")
        return HEADER.pack(MAGIC, WIRE_VERSION, int(kind), int(seq), float(t_s), len(body)) + body
    if size <= SMALL_BODY:
        # The kinds on the way from a state to its command: plain floats and one struct
        # (each numpy call costs several µs when its code is cold, as it is between steps).
        try:
            vals = values.ravel().tolist() if isinstance(values, np.ndarray) else [float(v) for v in values]
        except TypeError:
            vals = np.ascontiguousarray(values, dtype="<f8").reshape(-1).tolist()
        if len(vals) != size:
            raise ValueError(f"{kind.name}: {len(vals)} values, expected {size}")
        if not all(map(math.isfinite, vals)):
            raise ValueError(f"{kind.name}: non-finite value")
        return _message_struct(size).pack(MAGIC, WIRE_VERSION, int(kind), int(seq), float(t_s), size, *vals)
    arr = np.ascontiguousarray(values, dtype="<f8").reshape(-1)
    if arr.size != size:
        raise ValueError(f"{kind.name}: {arr.size} values, expected {size}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{kind.name}: non-finite value")
    return HEADER.pack(MAGIC, WIRE_VERSION, int(kind), int(seq), float(t_s), size) + arr.tobytes()


#: Bodies up to this many values are encoded and checked with ``struct`` and ``math``
#: (larger ones, the preview and the ACM update, with numpy).
SMALL_BODY = 64


@functools.cache
def _message_struct(n: int) -> struct.Struct:
    """Header and ``n`` float64 values."""
    return struct.Struct(HEADER.format + f"{n}d")


@functools.cache
def _body_struct(n: int) -> struct.Struct:
    """``n`` little-endian float64 values."""
    return struct.Struct(f"<{n}d")


def _size(kind: Kind, size: int | None) -> int | None:
    if kind in VARIABLE_SIZE and size is not None:
        if not (size >= 2 * NX and size % NX == 0 and size <= 65535):
            raise ValueError(f"{kind.name}: body size {size} is not a multiple of {NX} in [{2 * NX}, 65535]")
        return int(size)
    return BODY_SIZE[kind]


def decode(payload: bytes, expected: Kind, *, size: int | None = None) -> Message:
    """Decode and check one message received on a key of kind ``expected`` (``size``: the
    flight's body length of a kind of :data:`VARIABLE_SIZE`).

    Raises
    ------
    WireError
        Bad magic, version, kind, size or a non-finite number (the reason is the message).
    """
    if len(payload) < HEADER_SIZE:
        raise WireError(f"short message ({len(payload)} bytes)")
    magic, version, kind, seq, t_s, n = HEADER.unpack_from(payload, 0)
    if magic != MAGIC:
        raise WireError("bad magic")
    if version != WIRE_VERSION:
        raise WireError(f"wire version {version}, expected {WIRE_VERSION}")
    if kind != int(expected):
        raise WireError(f"kind {kind} on a {expected.name} key")
    if not math.isfinite(t_s):
        raise WireError("non-finite time")
    size = _size(expected, size)
    if size is None:
        if len(payload) != HEADER_SIZE + n:
            raise WireError(f"size {len(payload)} bytes, header says {HEADER_SIZE + n}")
        try:
            text = json.loads(payload[HEADER_SIZE:].decode("utf-8"), parse_constant=_reject_constant)
        except (UnicodeDecodeError, ValueError) as exc:
            raise WireError(f"bad JSON body ({exc})") from None
        if not isinstance(text, dict):
            raise WireError("JSON body is not an object")
        return Message(kind=expected, seq=seq, t_s=t_s, text=text)
    if n != size or len(payload) != HEADER_SIZE + 8 * n:
        raise WireError(f"{n} values in {len(payload)} bytes, expected {size} values in {HEADER_SIZE + 8 * size}")
    if n <= SMALL_BODY:
        if not all(map(math.isfinite, _body_struct(n).unpack_from(payload, HEADER_SIZE))):
            raise WireError("non-finite value")
    # A read-only view of the (immutable) payload: no copy per message.
    values = np.frombuffer(payload, dtype="<f8", count=n, offset=HEADER_SIZE)
    if n > SMALL_BODY and not np.isfinite(values).all():
        raise WireError("non-finite value")
    return Message(kind=expected, seq=seq, t_s=t_s, values=values)


def _reject_constant(name: str) -> Any:
    raise ValueError(f"{name} is not allowed")


@dataclass
class DropCounter:
    """Messages dropped by a receiver, by key and by reason."""

    by_key: dict[str, int] = field(default_factory=dict)
    by_reason: dict[str, int] = field(default_factory=dict)

    def count(self, key_expr: str, reason: str) -> int:
        """Count one dropped message; returns how many were dropped on this key."""
        self.by_key[key_expr] = self.by_key.get(key_expr, 0) + 1
        short = reason.split(" (")[0]
        self.by_reason[short] = self.by_reason.get(short, 0) + 1
        return self.by_key[key_expr]

    @property
    def total(self) -> int:
        return sum(self.by_key.values())
