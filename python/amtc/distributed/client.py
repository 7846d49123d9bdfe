"""Talking to a running distributed flight from outside: the discovery file, commands
with acknowledgement, and the live view of ``amtc monitor``.

The supervisor writes a *bus file* (JSON, mode 0600) when the flight has started:
``<work>/bus.json`` and, by default, :func:`default_bus_file` — ``$AMTC_BUS_DIR/<vehicle>.json``,
else ``$XDG_RUNTIME_DIR/amtc/<vehicle>.json``, else ``/tmp/amtc-<uid>/<vehicle>.json`` —
removed again at the end of the flight. It holds the vehicle name, every process's
endpoint, the security settings (paths of the user/password file and of the TLS
certificates, never a password), the speed-up, the epoch and the mode labels. A client
opens its own Zenoh session that connects to every endpoint (it listens on none) with the
same security, so with authentication on it needs read access to the password file.
"""

from __future__ import annotations

import json
import os
import threading
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from amtc.distributed import wire
from amtc.distributed.bus import Bus, Security
from amtc.distributed.wire import Kind, Message
from amtc.errors import AmtcError

BUS_FILE_FORMAT = "amtc-bus"


class BusClientError(AmtcError):
    """The running flight could not be reached, or it did not acknowledge in time."""


def default_bus_dir() -> Path:
    """Directory of the discovery files (see the module docs)."""
    if os.environ.get("AMTC_BUS_DIR"):
        return Path(os.environ["AMTC_BUS_DIR"])
    if os.environ.get("XDG_RUNTIME_DIR"):
        return Path(os.environ["XDG_RUNTIME_DIR"]) / "amtc"
    return Path("/tmp") / f"amtc-{os.getuid()}"


def default_bus_file(vehicle: str = "rmax") -> Path:
    """The discovery file of the flight of ``vehicle``."""
    return default_bus_dir() / f"{vehicle}.json"


def write_bus_file(path: Path, body: dict[str, Any]) -> None:
    """Write a discovery file atomically, readable by its owner only."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
    tmp = path.with_suffix(f".{os.getpid()}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        json.dump({"format": BUS_FILE_FORMAT, "version": 1, **body}, f, allow_nan=False)
    os.replace(tmp, path)


def remove_bus_file(path: Path) -> None:
    """Remove a discovery file if it is this process's."""
    try:
        body = json.loads(Path(path).read_text(encoding="utf-8"))
        if body.get("supervisor_pid") == os.getpid():
            Path(path).unlink()
    except (OSError, ValueError):
        pass


def read_bus_file(path: str | Path | None = None, *, vehicle: str = "rmax") -> dict[str, Any]:
    """Read a discovery file (default: :func:`default_bus_file` of ``vehicle``)."""
    from amtc.inputs import InputError, parse_json, read_text

    p = Path(path) if path is not None else default_bus_file(vehicle)
    if not p.exists():
        raise BusClientError(f"{p}: no running distributed flight (no bus file; give --bus or --connect)") from None
    try:
        body = parse_json(read_text(p, "run"), name=str(p), kind="run")
    except InputError as exc:
        raise BusClientError(f"cannot read the bus file: {exc}") from None
    if not isinstance(body, dict) or body.get("format") != BUS_FILE_FORMAT or body.get("version") != 1:
        raise BusClientError(f"{p}: not an amtc bus file of version 1")
    return body


@dataclass
class Target:
    """Where and how to reach a flight's bus."""

    vehicle: str
    endpoints: list[str]
    security: Security
    mode_labels: list[str] = field(default_factory=list)
    speed_up: float | None = None


def resolve_target(*, bus_file: str | Path | None = None, connect: list[str] | None = None,
                   vehicle: str = "rmax", auth_file: str | None = None, user: str | None = None,
                   tls_dir: str | None = None, role: str = "commander") -> Target:
    """The endpoints and security of a flight: explicit ``connect`` endpoints (with the
    explicit security options), or the bus file; explicit options override the file.
    ``role``: ``commander`` (``amtc cmd``) or ``monitor`` (``amtc monitor``) — the bus
    file holds each role's own credentials and certificate."""
    body: dict[str, Any] = {}
    if not connect or bus_file is not None:
        body = read_bus_file(bus_file, vehicle=vehicle)
    sec = Security.from_json((body.get("security_by_role") or {}).get(role) or body.get("security"))
    if auth_file is not None or user is not None or tls_dir is not None:
        af = auth_file if auth_file is not None else (sec.cred_file or sec.auth_file)
        u = user if user is not None else (sec.user or ("amtc" if af else None))
        sec = Security(cred_file=af, user=u, tls_dir=tls_dir if tls_dir is not None else sec.tls_dir,
                       allow_remote=sec.allow_remote, role=sec.role or role)
    eps = list(connect) if connect else list((body.get("endpoints") or {}).values())
    if not eps:
        raise BusClientError("no endpoint to connect to")
    return Target(vehicle=body.get("vehicle", vehicle), endpoints=eps, security=sec,
                  mode_labels=list(body.get("mode_labels") or []), speed_up=body.get("speed_up"))


def open_bus(target: Target) -> Bus:
    """A session connected to every endpoint of the target (listening on none)."""
    try:
        return Bus(target.vehicle, listen=[], connect=target.endpoints, security=target.security)
    except ValueError as exc:
        raise BusClientError(str(exc)) from None
    except Exception as exc:  # noqa: BLE001 — zenoh raises its own error type
        raise BusClientError(f"cannot open a Zenoh session: {exc}") from None


def send_command(target: Target, body: dict[str, Any], *, timeout_s: float = 5.0,
                 retry_s: float = 0.5) -> dict[str, Any]:
    """Publish a command on the flight's bus and wait for its acknowledgement.

    The command gets a unique id; it is republished every ``retry_s`` until acknowledged
    (a component applies an id once and acknowledges repeats again).

    Returns
    -------
    dict
        The acknowledgement ``{"id", "from", "cmd", "ok", "detail", …}``.

    Raises
    ------
    BusClientError
        No acknowledgement within ``timeout_s`` (not connected, not authenticated, or
        no such component).
    """
    cid = f"cli-{uuid.uuid4().hex[:12]}"
    body = dict(body, id=cid)
    got: list[dict[str, Any]] = []
    ev = threading.Event()

    def on_ack(_key: str, msg: Message) -> None:
        if msg.text.get("id") == cid:
            got.append(msg.text)
            ev.set()

    end = time.monotonic() + timeout_s
    bus = open_bus(target)
    try:
        bus.subscribe(Kind.ACK, callback=on_ack)
        # Wait (briefly) for the links, so the first put is not lost.
        while bus.peers() < 1 and time.monotonic() < end:
            time.sleep(0.02)
        if bus.peers() >= 1:
            time.sleep(0.1)  # the subscriber declaration reaches the peers
        while time.monotonic() < end:
            if bus.peers() >= 1:
                bus.publish(Kind.COMMAND, 0.0, body)
            if ev.wait(min(retry_s, max(0.0, end - time.monotonic()))):
                return got[0]
        how = "no peer reachable" if bus.peers() == 0 else "connected but nobody acknowledged"
        raise BusClientError(f"command {body.get('cmd')} not acknowledged within {timeout_s:g} s ({how})")
    finally:
        bus.close()


@dataclass
class Snapshot:
    """What ``amtc monitor`` shows."""

    t_s: float | None = None
    state: list[float] | None = None
    setpoint: list[float] | None = None
    task_id: int | None = None
    mode: str | None = None
    alpha: float | None = None
    u: list[float] | None = None
    tasks: tuple[int, int, int, int] | None = None
    done: bool = False
    components: dict[str, dict[str, float]] = field(default_factory=dict)
    acks: list[dict[str, Any]] = field(default_factory=list)
    #: The adaptation's status (a flight with adaptation): the port's values by name
    #: (:data:`amtc.distributed.wire.ADAPT_STATUS_PORT`; NaN-able ones None when absent).
    adaptation: dict[str, float | None] | None = None

    def to_json(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in ("t_s", "state", "setpoint", "task_id", "mode", "alpha", "u",
                                              "tasks", "done", "components", "acks", "adaptation")}


class Monitor:
    """Subscribes to a flight's state, set point, mode, commands and heartbeats."""

    def __init__(self, target: Target) -> None:
        self.target = target
        self.bus = open_bus(target)
        self.snap = Snapshot()
        self._lock = threading.Lock()
        self.bus.subscribe(Kind.STATE, callback=self._on_state)
        self.bus.subscribe(Kind.SETPOINT, callback=self._on_setpoint)
        self.bus.subscribe(Kind.MODE, callback=self._on_mode)
        self.bus.subscribe(Kind.U)
        self.bus.subscribe(Kind.HEARTBEAT, callback=self._on_hb)
        self.bus.subscribe(Kind.ACK, callback=self._on_ack)
        self.bus.subscribe(Kind.ADAPT_STATUS, callback=self._on_adapt)

    def _on_adapt(self, _k: str, m: Message) -> None:
        port = wire.adapt_status_from_wire(m.values)
        st = {n: (None if v != v else float(v)) for n, v in zip(wire.ADAPT_STATUS_PORT, port)}
        with self._lock:
            self.snap.adaptation = st

    def _on_state(self, _k: str, m: Message) -> None:
        with self._lock:
            self.snap.t_s, self.snap.state = m.t_s, m.values.tolist()  # type: ignore[union-attr]

    def _on_setpoint(self, _k: str, m: Message) -> None:
        v = m.values
        assert v is not None
        with self._lock:
            self.snap.setpoint = v[wire.span(Kind.SETPOINT, "x_d")].tolist()
            self.snap.task_id = int(wire.get(Kind.SETPOINT, v, "task_id"))

    def _on_mode(self, _k: str, m: Message) -> None:
        code, alpha = wire.mode_from_wire(m.values)
        labels = self.target.mode_labels
        with self._lock:
            self.snap.mode = labels[int(code)] if 0 <= int(code) < len(labels) else f"#{int(code)}"
            self.snap.alpha = None if alpha != alpha else alpha

    def _on_hb(self, key: str, m: Message) -> None:
        v = m.values
        assert v is not None
        name = key.rsplit("/", 1)[-1]

        def hb(f: str) -> float:
            return wire.get(Kind.HEARTBEAT, v, f)

        with self._lock:
            self.snap.components[name] = {f: hb(f) for f in ("incarnation", "t_s", "faulted", "dropped", "peers")}
            if name == "high_level":
                self.snap.tasks = (int(hb("total")), int(hb("succeeded")), int(hb("failed")), int(hb("preempted")))
                self.snap.done = hb("done") > 0.5

    def _on_ack(self, _k: str, m: Message) -> None:
        with self._lock:
            self.snap.acks = (self.snap.acks + [m.text])[-5:]

    def snapshot(self) -> Snapshot:
        with self._lock:
            r = self.bus.get(Kind.U)
            s = Snapshot(**{k: getattr(self.snap, k) for k in Snapshot.__dataclass_fields__})
            s.components = dict(self.snap.components)
            s.u = r.msg.values[wire.span(wire.Kind.U, "u")].tolist() if r is not None and r.msg.values is not None else None
            return s

    def close(self) -> None:
        self.bus.close()
