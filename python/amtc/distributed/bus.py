"""The Zenoh side of a distributed flight: session configuration and a small bus that
publishes encoded messages and keeps the latest valid message per key.

Peer mode on loopback by default: every process listens on its own ``tcp/127.0.0.1:<port>``
and connects to the others' endpoints explicitly; multicast and gossip scouting are off,
so nothing leaves the machine and nothing is discovered that was not configured.
:class:`Security` adds Zenoh's user/password authentication and mutual TLS on every link.
"""

from __future__ import annotations

import json
import os
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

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


def endpoint(port: int, *, tls: bool = False, host: str = "127.0.0.1") -> str:
    """The Zenoh locator of a TCP (or TLS) port, loopback by default."""
    return f"{'tls' if tls else 'tcp'}/{host}:{int(port)}"


def check_endpoint(locator: str, *, allow_remote: bool = False) -> None:
    """Refuse an endpoint that is not TCP/TLS on 127.0.0.1, unless ``allow_remote``
    (then any ``tcp/`` or ``tls/`` locator is accepted)."""
    if locator.startswith(("tcp/127.0.0.1:", "tls/127.0.0.1:")):
        return
    if allow_remote and locator.startswith(("tcp/", "tls/")):
        return
    raise ValueError(f"endpoint {locator!r}: only tcp/127.0.0.1:<port> or tls/127.0.0.1:<port> is allowed "
                     "(set allow_remote in the run file to bind elsewhere)")


def check_loopback(locator: str) -> None:
    """Refuse any endpoint that is not on 127.0.0.1 (the loopback-only policy)."""
    check_endpoint(locator, allow_remote=False)


@dataclass(frozen=True)
class Security:
    """Link security of every session of a flight (Zenoh's own mechanisms).

    ``auth_file``: a Zenoh user/password dictionary (lines ``user:password``); every
    listener accepts only peers presenting one of its pairs, and every process presents
    ``user`` with its password from that file. ``tls_dir``: ``ca.pem``, ``node.pem``,
    ``node.key`` — every link is TLS with mutual certificate authentication against that
    CA (endpoints ``tls/…``). ``allow_remote``: accept endpoints off loopback.
    """

    auth_file: str | None = None
    user: str | None = None
    tls_dir: str | None = None
    allow_remote: bool = False

    @property
    def auth(self) -> bool:
        return self.auth_file is not None

    @property
    def tls(self) -> bool:
        return self.tls_dir is not None

    def to_json(self) -> dict[str, Any]:
        return {"auth_file": self.auth_file, "user": self.user, "tls_dir": self.tls_dir,
                "allow_remote": self.allow_remote}

    @classmethod
    def from_json(cls, body: dict[str, Any] | None) -> Security:
        body = body or {}
        return cls(auth_file=body.get("auth_file"), user=body.get("user"), tls_dir=body.get("tls_dir"),
                   allow_remote=bool(body.get("allow_remote", False)))

    def password(self) -> str:
        """The password of :attr:`user` in :attr:`auth_file`."""
        assert self.auth_file is not None
        for line in Path(self.auth_file).read_text(encoding="utf-8").splitlines():
            u, sep, pw = line.partition(":")
            if sep and u == self.user:
                return pw
        raise ValueError(f"{self.auth_file}: no entry for user {self.user!r}")


def write_auth_file(path: Path, user: str = "amtc") -> Security:
    """Create a user/password dictionary with one random password (mode 0600)."""
    import secrets

    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        f.write(f"{user}:{secrets.token_urlsafe(24)}\n")
    return Security(auth_file=str(path), user=user)


def make_test_certificates(directory: Path) -> Path:
    """A throw-away CA and one node certificate for 127.0.0.1/localhost (``openssl``),
    good for 30 days: ``ca.pem``, ``node.pem``, ``node.key`` in ``directory``."""
    import subprocess

    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    (d / "ext.cnf").write_text("subjectAltName=IP:127.0.0.1,DNS:localhost\nbasicConstraints=CA:FALSE\n"
                               "keyUsage=digitalSignature\nextendedKeyUsage=serverAuth,clientAuth\n")
    ec = ["-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes"]
    run = lambda *a: subprocess.run(["openssl", *a], cwd=d, check=True, capture_output=True)  # noqa: E731
    run("req", "-x509", *ec, "-keyout", "ca.key", "-out", "ca.pem", "-days", "30", "-subj", "/CN=amtc-ca")
    run("req", *ec, "-keyout", "node.key", "-out", "node.csr", "-subj", "/CN=localhost")
    run("x509", "-req", "-in", "node.csr", "-CA", "ca.pem", "-CAkey", "ca.key", "-CAcreateserial",
        "-out", "node.pem", "-days", "30", "-extfile", "ext.cnf")
    for f in ("ca.key", "node.key"):
        os.chmod(d / f, 0o600)
    return d


def zenoh_config(listen: list[str], connect: list[str], security: Security | None = None) -> Any:
    """A peer-mode Zenoh configuration with explicit endpoints, no scouting, and the
    link security of ``security``."""
    import zenoh

    sec = security or Security()
    for loc in [*listen, *connect]:
        check_endpoint(loc, allow_remote=sec.allow_remote)
        if sec.tls != loc.startswith("tls/"):
            raise ValueError(f"endpoint {loc!r}: {'tls/' if sec.tls else 'tcp/'} expected with this security setting")
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("listen/endpoints", json.dumps(listen))
    conf.insert_json5("connect/endpoints", json.dumps(connect))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "false")
    if sec.auth:
        conf.insert_json5("transport/auth/usrpwd", json.dumps(
            {"user": sec.user, "password": sec.password(), "dictionary_file": sec.auth_file}))
    if sec.tls:
        d = Path(sec.tls_dir)  # type: ignore[arg-type]
        conf.insert_json5("transport/link/tls", json.dumps({
            "root_ca_certificate": str(d / "ca.pem"), "enable_mtls": True, "verify_name_on_connect": True,
            "listen_private_key": str(d / "node.key"), "listen_certificate": str(d / "node.pem"),
            "connect_private_key": str(d / "node.key"), "connect_certificate": str(d / "node.pem"),
        }))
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
    security
        User/password authentication and TLS (:class:`Security`); none by default.
    """

    def __init__(self, vehicle: str, *, listen: list[str], connect: list[str],
                 security: Security | None = None) -> None:
        import zenoh

        self.vehicle = vehicle
        self.drops = DropCounter()
        self.latest: dict[str, Received] = {}
        self._lock = threading.Lock()
        self._pub_lock = threading.Lock()
        self._session = zenoh.open(zenoh_config(listen, connect, security))
        self._pubs: dict[str, Any] = {}
        self._subs: list[Any] = []
        self._seq: dict[str, int] = {}
        self._drop_hooks: list[Callable[[str, str, int], None]] = []

    # ---------------------------------------------------------------- publishing
    def publish(self, kind: Kind, t_s: float, values: Any, *, component: str | None = None,
                size: int | None = None) -> int:
        """Publish one message on the kind's key (``size``: the flight's body length of a
        variable-size kind); returns its sequence number."""
        k = wire.key(self.vehicle, kind, component)
        with self._pub_lock:
            pub = self._pubs.get(k)
            if pub is None:
                import zenoh

                pub = self._session.declare_publisher(k, express=True, congestion_control=zenoh.CongestionControl.DROP)
                self._pubs[k] = pub
            seq = self._seq.get(k, 0) + 1
            self._seq[k] = seq
            payload = wire.encode(kind, seq, t_s, values, size=size)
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
                  callback: Callable[[str, Message], None] | None = None, size: int | None = None) -> None:
        """Receive messages of ``kind`` (heartbeats: of ``component``, or all with None;
        ``size``: the flight's body length of a variable-size kind). Valid ones are
        stored in :attr:`latest` and passed to ``callback``."""
        if kind is Kind.HEARTBEAT:
            k = wire.key(self.vehicle, kind, component or "*")
        else:
            k = wire.key(self.vehicle, kind)

        def handle(sample: Any) -> None:
            key_expr = str(sample.key_expr)
            now = time.perf_counter()
            try:
                payload = sample.payload.to_bytes()
                msg = wire.decode(payload, kind, size=size)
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
