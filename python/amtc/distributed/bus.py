"""The Zenoh side of a distributed flight: session configuration and a small bus that
publishes encoded messages and keeps the latest valid message per key.

Peer mode on loopback only: every process listens on its own ``tcp/127.0.0.1:<port>``
and connects to the others' endpoints explicitly; multicast and gossip scouting are off,
so nothing leaves the machine and nothing is discovered that was not configured.
"""

from __future__ import annotations

import json
import socket
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable

from amtc.distributed import wire
from amtc.distributed.wire import DropCounter, Kind, Message, WireError


def free_tcp_ports(n: int) -> list[int]:
    """``n`` distinct TCP ports free on 127.0.0.1 now (the OS's choice)."""
    socks, ports = [], []
    try:
        for _ in range(n):
            s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            s.bind(("127.0.0.1", 0))
            socks.append(s)
            ports.append(int(s.getsockname()[1]))
    finally:
        for s in socks:
            s.close()
    return ports


def endpoint(port: int) -> str:
    """The Zenoh locator of a loopback TCP port."""
    return f"tcp/127.0.0.1:{int(port)}"


def check_loopback(locator: str) -> None:
    """Refuse any endpoint that is not TCP on 127.0.0.1 (the loopback-only policy)."""
    if not locator.startswith("tcp/127.0.0.1:"):
        raise ValueError(f"endpoint {locator!r}: only tcp/127.0.0.1:<port> is allowed")


def zenoh_config(listen: list[str], connect: list[str]) -> Any:
    """A peer-mode Zenoh configuration with explicit endpoints and no scouting."""
    import zenoh

    for loc in [*listen, *connect]:
        check_loopback(loc)
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("listen/endpoints", json.dumps(listen))
    conf.insert_json5("connect/endpoints", json.dumps(connect))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "false")
    return conf


@dataclass
class Received:
    """The latest valid message on a key and when it arrived (``time.perf_counter``)."""

    msg: Message
    wall_s: float


class Bus:
    """One Zenoh session: publishers by key, and subscribers that decode, check and keep
    the latest valid message per key (a bad message is dropped and counted, never raised).

    Parameters
    ----------
    vehicle
        The vehicle name of the key space (``amtc/<vehicle>/…``).
    listen, connect
        Loopback endpoints.
    """

    def __init__(self, vehicle: str, *, listen: list[str], connect: list[str]) -> None:
        import zenoh

        self.vehicle = vehicle
        self.drops = DropCounter()
        self.latest: dict[str, Received] = {}
        self._lock = threading.Lock()
        self._pub_lock = threading.Lock()
        self._session = zenoh.open(zenoh_config(listen, connect))
        self._pubs: dict[str, Any] = {}
        self._subs: list[Any] = []
        self._seq: dict[str, int] = {}
        self._drop_hooks: list[Callable[[str, str, int], None]] = []

    # ---------------------------------------------------------------- publishing
    def publish(self, kind: Kind, t_s: float, values: Any, *, component: str | None = None) -> int:
        """Publish one message on the kind's key; returns its sequence number."""
        k = wire.key(self.vehicle, kind, component)
        with self._pub_lock:
            pub = self._pubs.get(k)
            if pub is None:
                import zenoh

                pub = self._session.declare_publisher(k, express=True, congestion_control=zenoh.CongestionControl.DROP)
                self._pubs[k] = pub
            seq = self._seq.get(k, 0) + 1
            self._seq[k] = seq
            payload = wire.encode(kind, seq, t_s, values)
        pub.put(payload)
        return seq

    def put_raw(self, key_expr: str, payload: bytes) -> None:
        """Publish raw bytes (fault injection in tests)."""
        self._session.put(key_expr, payload)

    # ---------------------------------------------------------------- receiving
    def on_drop(self, hook: Callable[[str, str, int], None]) -> None:
        """Call ``hook(key, reason, count_on_key)`` for every dropped message."""
        self._drop_hooks.append(hook)

    def subscribe(self, kind: Kind, *, component: str | None = None,
                  callback: Callable[[str, Message], None] | None = None) -> None:
        """Receive messages of ``kind`` (heartbeats: of ``component``, or all with None).
        Valid ones are stored in :attr:`latest` and passed to ``callback``."""
        if kind is Kind.HEARTBEAT:
            k = wire.key(self.vehicle, kind, component or "*")
        else:
            k = wire.key(self.vehicle, kind)

        def handle(sample: Any) -> None:
            key_expr = str(sample.key_expr)
            now = time.perf_counter()
            try:
                payload = sample.payload.to_bytes()
                msg = wire.decode(payload, kind)
            except WireError as exc:
                n = self.drops.count(key_expr, str(exc))
                for h in self._drop_hooks:
                    h(key_expr, str(exc), n)
                return
            except Exception as exc:  # noqa: BLE001 — a receiver must never die of a message
                n = self.drops.count(key_expr, f"undecodable ({type(exc).__name__})")
                for h in self._drop_hooks:
                    h(key_expr, str(exc), n)
                return
            with self._lock:
                self.latest[key_expr] = Received(msg, now)
            if callback is not None:
                try:
                    callback(key_expr, msg)
                except Exception as exc:  # noqa: BLE001
                    n = self.drops.count(key_expr, f"rejected by handler ({type(exc).__name__})")
                    for h in self._drop_hooks:
                        h(key_expr, str(exc), n)

        self._subs.append(self._session.declare_subscriber(k, handle))

    def get(self, kind: Kind, component: str | None = None) -> Received | None:
        """The latest valid message of a kind (None before the first)."""
        with self._lock:
            return self.latest.get(wire.key(self.vehicle, kind, component))

    def peers(self) -> int:
        """Number of connected peers."""
        return len(list(self._session.info.peers_zid()))

    def close(self) -> None:
        """Undeclare everything and close the session."""
        try:
            self._session.close()
        except Exception:  # noqa: BLE001 — closing at exit is best effort
            pass
