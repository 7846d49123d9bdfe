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
import re
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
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
    """Link security and access control of every session of a flight (Zenoh's own
    mechanisms; ``docs/distributed.md``, Security).

    ``auth_file``: a Zenoh user/password dictionary (lines ``user:password``); every
    listener accepts only peers presenting one of its pairs. ``user`` is the user this
    session presents, with its password from ``cred_file`` (one ``user:password`` line:
    what a client holds) or else from ``auth_file``. ``tls_dir``: ``ca.pem`` and the
    certificate of this session's ``role`` (``<role>.pem``, ``<role>.key``; else
    ``node.pem``, ``node.key``) — every link is TLS with mutual certificate
    authentication against that CA (endpoints ``tls/…``). ``acl``: the Zenoh
    ``access_control`` block (:func:`access_control`), the same in every session of the
    flight. ``allow_remote``: accept endpoints off loopback.
    """

    auth_file: str | None = None
    user: str | None = None
    tls_dir: str | None = None
    allow_remote: bool = False
    cred_file: str | None = None
    role: str | None = None
    acl: dict[str, Any] | None = None

    @property
    def auth(self) -> bool:
        return self.auth_file is not None or self.cred_file is not None

    @property
    def tls(self) -> bool:
        return self.tls_dir is not None

    def to_json(self) -> dict[str, Any]:
        return {"auth_file": self.auth_file, "user": self.user, "tls_dir": self.tls_dir,
                "allow_remote": self.allow_remote, "cred_file": self.cred_file, "role": self.role, "acl": self.acl}

    @classmethod
    def from_json(cls, body: dict[str, Any] | None) -> Security:
        body = body or {}
        return cls(auth_file=body.get("auth_file"), user=body.get("user"), tls_dir=body.get("tls_dir"),
                   allow_remote=bool(body.get("allow_remote", False)), cred_file=body.get("cred_file"),
                   role=body.get("role"), acl=body.get("acl"))

    def for_role(self, role: str, *, listener: bool = True) -> Security:
        """This flight's security as presented by ``role`` (a component, the supervisor,
        a commander or a monitor): its own user, password file and certificate. A
        client (``listener=False``) does not get the dictionary of every password."""
        if self.tls_dir is not None and not (Path(self.tls_dir) / f"{role}.pem").is_file() and self.acl is not None:
            raise ValueError(f"{self.tls_dir}: no certificate {role}.pem for role {role!r}")
        cred = None
        if self.auth_file is not None or self.cred_file is not None:
            base = Path(self.auth_file or self.cred_file or ".").parent
            c = base / "cred" / f"{role}.txt"
            cred = str(c) if c.is_file() else self.cred_file
        user = role if cred is not None and Path(cred).name == f"{role}.txt" else self.user
        return replace(self, auth_file=self.auth_file if listener else None, cred_file=cred, user=user, role=role)

    def password(self) -> str:
        """The password of :attr:`user` (from :attr:`cred_file`, else :attr:`auth_file`)."""
        src = self.cred_file or self.auth_file
        assert src is not None
        for line in Path(src).read_text(encoding="utf-8").splitlines():
            u, sep, pw = line.partition(":")
            if sep and u == self.user:
                return pw
        raise ValueError(f"{src}: no entry for user {self.user!r}")


def _write_secret(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        f.write(text)


def write_auth_file(path: Path, user: str = "amtc", *, roles: tuple[str, ...] = ()) -> Security:
    """Create a user/password dictionary with a random password per user (mode 0600):
    ``user``, or one per role with its own file ``cred/<role>.txt`` next to it."""
    import secrets

    users = roles or (user,)
    pw = {u: secrets.token_urlsafe(24) for u in users}
    _write_secret(path, "".join(f"{u}:{pw[u]}\n" for u in users))
    for u in roles:
        _write_secret(path.parent / "cred" / f"{u}.txt", f"{u}:{pw[u]}\n")
    return Security(auth_file=str(path), user=users[0])


def make_test_certificates(directory: Path, roles: tuple[str, ...] = ()) -> Path:
    """A throw-away CA and node certificates for 127.0.0.1/localhost (``openssl``), good
    for 30 days: ``ca.pem``, ``node.pem``, ``node.key``, and ``<role>.pem``/``<role>.key``
    (common name = the role, the identity the access control matches) per role."""
    import subprocess

    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True, mode=0o700)
    (d / "ext.cnf").write_text("subjectAltName=IP:127.0.0.1,DNS:localhost\nbasicConstraints=CA:FALSE\n"
                               "keyUsage=digitalSignature\nextendedKeyUsage=serverAuth,clientAuth\n")
    ec = ["-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes"]
    run = lambda *a: subprocess.run(["openssl", *a], cwd=d, check=True, capture_output=True)  # noqa: E731
    run("req", "-x509", *ec, "-keyout", "ca.key", "-out", "ca.pem", "-days", "30", "-subj", "/CN=amtc-ca")
    for stem, cn in [("node", "localhost"), *((r, r) for r in roles)]:
        run("req", *ec, "-keyout", f"{stem}.key", "-out", f"{stem}.csr", "-subj", f"/CN={cn}")
        run("x509", "-req", "-in", f"{stem}.csr", "-CA", "ca.pem", "-CAkey", "ca.key", "-CAcreateserial",
            "-out", f"{stem}.pem", "-days", "30", "-extfile", "ext.cnf")
        os.chmod(d / f"{stem}.key", 0o600)
    os.chmod(d / "ca.key", 0o600)
    return d


def access_control(vehicle: str, components: tuple[str, ...] | list[str]) -> dict[str, Any]:
    """The Zenoh ``access_control`` block of a flight: nothing is allowed but what a role
    may do. Every session may subscribe to the flight's keys; a publication (``put``,
    ``delete``) on a key is accepted, on ingress, only from the roles the core allows to
    publish that kind (:data:`amtc.distributed.wire.PUBLISHERS`; a heartbeat only from
    its own component); a monitor publishes nothing. Peers are identified by the common
    name of their certificate (mutual TLS authenticates both ends of every link, the
    user/password only the connecting one)."""
    roles = [*components, *wire.BUS_ROLES]
    subjects = [{"id": "any"}] + [{"id": f"role:{r}", "cert_common_names": [r]} for r in roles]
    # Every session checks what it receives (ingress); its own publications and
    # subscriptions may leave (egress: the receivers decide).
    rules: list[dict[str, Any]] = [{"id": "subscribe", "permission": "allow", "flows": ["ingress", "egress"],
                                    "messages": ["declare_subscriber"], "key_exprs": [f"amtc/{vehicle}/**"]},
                                   {"id": "publish-own", "permission": "allow", "flows": ["egress"],
                                    "messages": ["put"], "key_exprs": [f"amtc/{vehicle}/**"]}]
    policies: list[dict[str, Any]] = [{"id": "everyone", "rules": ["subscribe", "publish-own"], "subjects": ["any"]}]
    for kind in Kind:
        pubs = wire.PUBLISHERS[kind]
        if kind is Kind.HEARTBEAT:
            for c in components:
                rid = f"put:heartbeat/{c}"
                rules.append({"id": rid, "permission": "allow", "flows": ["ingress"], "messages": ["put"],
                              "key_exprs": [wire.key(vehicle, kind, c)]})
                policies.append({"id": rid, "rules": [rid], "subjects": [f"role:{c}"]})
            continue
        who = [r for r in pubs if r in roles]
        if not who:
            continue
        rid = f"put:{wire.TOPIC[kind]}"
        rules.append({"id": rid, "permission": "allow", "flows": ["ingress"], "messages": ["put"],
                      "key_exprs": [wire.key(vehicle, kind)]})
        policies.append({"id": rid, "rules": [rid], "subjects": [f"role:{r}" for r in who]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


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
        usrpwd: dict[str, Any] = {"user": sec.user, "password": sec.password()}
        if sec.auth_file is not None:
            usrpwd["dictionary_file"] = sec.auth_file
        conf.insert_json5("transport/auth/usrpwd", json.dumps(usrpwd))
    if sec.tls:
        d = Path(sec.tls_dir)  # type: ignore[arg-type]
        stem = sec.role if sec.role is not None and (d / f"{sec.role}.pem").is_file() else "node"
        conf.insert_json5("transport/link/tls", json.dumps({
            "root_ca_certificate": str(d / "ca.pem"), "enable_mtls": True, "verify_name_on_connect": True,
            "listen_private_key": str(d / f"{stem}.key"), "listen_certificate": str(d / f"{stem}.pem"),
            "connect_private_key": str(d / f"{stem}.key"), "connect_certificate": str(d / f"{stem}.pem"),
        }))
    if sec.acl is not None:
        conf.insert_json5("access_control", json.dumps(sec.acl))
    return conf


#: Zenoh's log filter while access control is on: its decisions are traced, the rest
#: errors only (``RUST_LOG`` overrides).
ACL_LOG_FILTER = "error,zenoh::net::routing::interceptor::access_control=trace"
_ANSI = re.compile(rb"\x1b\[[0-9;]*m")
_REFUSED = re.compile(rb"Using cached result: ([0-9a-f]+) is unauthorized to Put \(ingress\) on (\S+)")
_SUBJECT = re.compile(rb"([0-9a-f]+) on \S*CertCommonName\(([^)]*)\)")
_DECIDED = re.compile(rb"([0-9a-f]+) on (\S+) is unauthorized to Put \(ingress\) on (\S+)")
_THREAD = re.compile(rb"ThreadId\((\d+)\)")


class AclLogParser:
    """Turns Zenoh 1.x's access-control trace (one line at a time) into refused
    publications ``(key, sender's common name)``.

    Zenoh decides a put on ingress in one of two ways. On a key whose permissions it
    cached (a key expression the sender declared) it writes one line, "Using cached
    result: <zid> is unauthorized to Put (ingress) on <key>". Otherwise (a key sent as a
    declared prefix plus a suffix, as the heartbeats are) it evaluates the sender's
    subjects in turn, one line each ("<zid> on <subject> is (un)authorized to …"), up to
    the first that allows: a refused put is as many "unauthorized" lines as the sender
    has subjects (``any`` and its role: :func:`access_control`), an accepted one may begin
    with some too. So an uncached line counts only when the sender's role may not publish
    on the key (``acl``'s ingress-put rules), once per that many lines; the lines that
    fill a cache ("caching permissions for …", up to its Delete line) are no messages.
    """

    def __init__(self, acl: dict[str, Any] | None) -> None:
        self._names: dict[bytes, str] = {}
        self._caching: set[bytes] = set()
        self._uncached: dict[tuple[bytes, bytes], int] = {}
        subjects = (acl or {}).get("subjects", [])
        self._cn_subjects: dict[str, int] = {}
        for sub in subjects:
            for cn in sub.get("cert_common_names", []):
                self._cn_subjects[cn] = self._cn_subjects.get(cn, 0) + 1
        self._n_any = sum(1 for sub in subjects if not any(k != "id" for k in sub))
        cns = {sub["id"]: sub.get("cert_common_names", []) for sub in subjects}
        rules = {r["id"]: r for r in (acl or {}).get("rules", [])}
        #: Exact key -> the common names that may put on it (ingress).
        self.allowed: dict[str, set[str]] = {}
        for pol in (acl or {}).get("policies", []):
            for rid in pol.get("rules", []):
                r = rules.get(rid, {})
                if r.get("permission") != "allow" or "ingress" not in r.get("flows", []) \
                        or "put" not in r.get("messages", []):
                    continue
                for k in r.get("key_exprs", []):
                    for sid in pol.get("subjects", []):
                        self.allowed.setdefault(k, set()).update(cns.get(sid, []))

    def feed(self, raw: bytes) -> tuple[str, str] | None:
        """One line of the trace: the refused publication it reports, if any."""
        if b"access_control" not in raw:
            return None
        line = _ANSI.sub(b"", raw)
        t = _THREAD.search(line)
        thread = t.group(1) if t is not None else b""
        if b"ACL (ingress): caching permissions for" in line:
            self._caching.add(thread)
            return None
        if thread in self._caching:
            if b" Delete (ingress)" in line:
                self._caching.discard(thread)
            s = _SUBJECT.search(line)
            if s is not None:
                self._names[s.group(1)] = s.group(2).decode("utf-8", "replace")
            return None
        m = _REFUSED.search(line)
        if m is not None:
            return m.group(2).decode("utf-8", "replace"), self._names.get(m.group(1), "?")
        s = _SUBJECT.search(line)
        if s is not None:
            self._names[s.group(1)] = s.group(2).decode("utf-8", "replace")
        d = _DECIDED.search(line)
        if d is None:
            return None
        zid, key = d.group(1), d.group(3).decode("utf-8", "replace")
        who = self._names.get(zid, "?")
        if who in self.allowed.get(key, set()):
            return None  # an allowed sender's first subject(s) deny, a later one allows
        n_lines = self._n_any + self._cn_subjects.get(who, 0)
        seen = self._uncached.get((zid, d.group(3)), 0) + 1
        self._uncached[(zid, d.group(3))] = seen
        if (seen - 1) % max(n_lines, 1) != 0:
            return None
        return key, who


#: The audit reads Zenoh's trace at most this often, wall s (refusals are counted late by
#: at most this much).
AUDIT_POLL_S = 0.05


class AclAudit:
    """Counts the messages Zenoh's access control refused in this process.

    Zenoh drops a refused publication before any subscriber sees it and says so only in
    its trace log (Rust, on file descriptor 1): this redirects descriptor 1 to a pipe,
    turns Zenoh's log on with :data:`ACL_LOG_FILTER` and reads it on a thread, calling
    ``on_refused(key, who)`` for every refused publication (``who``: the common name of
    the sender's certificate, when seen; :class:`AclLogParser`, with the flight's
    ``acl`` block). Warnings and errors pass through to the original output; Python's
    ``sys.stdout`` is pointed there directly. Call :meth:`start` before the first Zenoh
    session of the process.
    """

    def __init__(self, on_refused: Callable[[str, str], None], acl: dict[str, Any] | None = None) -> None:
        self.on_refused = on_refused
        self.parser = AclLogParser(acl)

    def start(self) -> None:
        import sys

        import zenoh

        r, w = os.pipe()
        try:  # a deep pipe: Zenoh's receiving threads must never wait on this reader
            import fcntl

            fcntl.fcntl(w, getattr(fcntl, "F_SETPIPE_SZ", 1031), 1 << 20)
        except OSError:
            pass
        self._out = os.dup(1)
        os.dup2(w, 1)
        os.close(w)
        sys.stdout = os.fdopen(os.dup(self._out), "w", buffering=1, encoding="utf-8")
        zenoh.init_log_from_env_or(ACL_LOG_FILTER)
        threading.Thread(target=self._pump, args=(r,), daemon=True, name="acl-audit").start()

    def _pump(self, fd: int) -> None:
        buf = b""
        while True:
            try:
                chunk = os.read(fd, 1 << 16)
            except OSError:
                return
            if not chunk:
                return
            if len(chunk) < 1 << 16:
                # Read in batches: a wake per traced decision (one per message) would take
                # the interpreter from the receiving threads at every arrival. The pipe
                # (1 MiB) holds far more than a pause's worth of the trace.
                time.sleep(AUDIT_POLL_S)
            buf += chunk
            if b"unauthorized" not in buf and b"caching permissions" not in buf and b"WARN" not in buf \
                    and b"ERROR" not in buf:
                # Nothing of interest (the allowed decisions): keep only the last partial line.
                buf = buf[buf.rfind(b"\n") + 1:]
                continue
            *lines, buf = buf.split(b"\n")
            for line in lines:
                if b"unauthorized" in line or b"caching permissions" in line:
                    # (A cache's block ends with its Delete line, which every role is refused.)
                    hit = self.parser.feed(line)
                    if hit is not None:
                        self.on_refused(*hit)
                    continue
                if b"WARN" in line or b"ERROR" in line:
                    try:
                        os.write(self._out, line + b"\n")
                    except OSError:
                        pass


#: Run the subscribers' handlers on Zenoh's receiving thread (see :meth:`Bus.subscribe`).
DIRECT_CALLBACKS = os.environ.get("AMTC_ZENOH_INDIRECT") != "1"
#: Samples a lazy subscription keeps between two polls (the oldest go first): far more
#: than arrive between two firings of the slowest reader.
LAZY_RING = 256
#: Kinds published without Zenoh's ``express`` flag: batched with the express message that
#: follows them at once on the same priority (the vehicle's link phase, put just before the
#: state: one write and one wake of the mid level's receiving thread instead of two). The
#: others are flushed at once.
RIDE_ALONG_KINDS = frozenset({Kind.LINK} if os.environ.get("AMTC_BUS_RIDE_ALONG") != "0" else ())
#: Lazy subscriptions in the components (``AMTC_BUS_LAZY=0``: a handler per message).
LAZY_INPUTS = os.environ.get("AMTC_BUS_LAZY") != "0"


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
        #: Key expression by (kind, component): formatted and checked once, not per message.
        self._keys: dict[tuple[Kind, str | None], str] = {}
        self._pubs: dict[str, Any] = {}
        self._subs: list[Any] = []
        #: Lazy subscriptions (:meth:`subscribe`): key -> (subscriber, handler).
        self._lazy: dict[str, tuple[Any, Callable[[Any], None]]] = {}
        self._lazy_lock = threading.Lock()
        self._seq: dict[str, int] = {}
        self._drop_hooks: list[Callable[[str, str, int], None]] = []
        #: Messages refused: by Zenoh's access control (:class:`AclAudit`) or by this
        #: process (a command on a key that may not carry it), by key and by reason.
        self.refused = DropCounter()
        self._refuse_hooks: list[Callable[[str, str, int], None]] = []
        #: Latency trace (``AMTC_DIST_TRACE=1``; ``bench/dist_latency.py``): every message
        #: published ``(kind, seq, t_s, perf before encoding, perf after the put)`` and
        #: received ``(kind, seq, t_s, perf at the callback's entry, perf once decoded and stored)``
        #: (``time.perf_counter``: CLOCK_MONOTONIC, one clock for every process).
        self.trace_tx: list[tuple[int, int, float, float, float, float]] | None = None
        self.trace_rx: list[tuple[int, int, float, float, float]] | None = None
        if os.environ.get("AMTC_DIST_TRACE") == "1":
            self.trace_tx, self.trace_rx = [], []

    def _key(self, kind: Kind, component: str | None = None) -> str:
        k = self._keys.get((kind, component))
        if k is None:
            k = self._keys[(kind, component)] = wire.key(self.vehicle, kind, component)
        return k

    # ---------------------------------------------------------------- publishing
    def publish(self, kind: Kind, t_s: float, values: Any, *, component: str | None = None,
                size: int | None = None) -> int:
        """Publish one message on the kind's key (``size``: the flight's body length of a
        variable-size kind); returns its sequence number."""
        t0 = time.perf_counter()
        k = self._key(kind, component)
        with self._pub_lock:
            pub = self._pubs.get(k)
            if pub is None:
                import zenoh

                pub = self._session.declare_publisher(k, express=kind not in RIDE_ALONG_KINDS,
                                                      congestion_control=zenoh.CongestionControl.DROP)
                self._pubs[k] = pub
            seq = self._seq.get(k, 0) + 1
            self._seq[k] = seq
            payload = wire.encode(kind, seq, t_s, values, size=size)
        t_enc = time.perf_counter()
        pub.put(payload)
        if self.trace_tx is not None:
            self.trace_tx.append((int(kind), seq, float(t_s), t0, time.perf_counter(), t_enc))
        return seq

    def put_raw(self, key_expr: str, payload: bytes) -> None:
        """Publish raw bytes (fault injection in tests)."""
        self._session.put(key_expr, payload)

    # ---------------------------------------------------------------- receiving
    def on_drop(self, hook: Callable[[str, str, int], None]) -> None:
        """Call ``hook(key, reason, count_on_key)`` for every dropped message."""
        self._drop_hooks.append(hook)

    def on_refuse(self, hook: Callable[[str, str, int], None]) -> None:
        """Call ``hook(key, reason, count_on_key)`` for every refused message."""
        self._refuse_hooks.append(hook)

    def refuse(self, key_expr: str, reason: str) -> None:
        """Count (and report to the hooks) one refused message."""
        n = self.refused.count(key_expr, reason)
        for h in self._refuse_hooks:
            h(key_expr, reason, n)

    def subscribe(self, kind: Kind, *, component: str | None = None,
                  callback: Callable[[str, Message], None] | None = None, size: int | None = None,
                  lazy: bool = False) -> None:
        """Receive messages of ``kind`` (heartbeats: of ``component``, or all with None;
        ``size``: the flight's body length of a variable-size kind). Valid ones are
        stored in :attr:`latest` and passed to ``callback``.

        ``lazy``: no Python per message as it arrives — Zenoh keeps the samples in a ring
        of :data:`LAZY_RING` (in Rust, without the interpreter's lock), and they are
        decoded, checked, stored and passed to ``callback``, in order, when :meth:`get`
        or :meth:`poll` asks for the kind. For the inputs nothing waits on: a process
        on the critical path is not woken (nor its lock taken) by a message it reads
        later."""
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
            self.latest[key_expr] = Received(msg, now)
            if self.trace_rx is not None:
                # (Before the handler, which may fire the component's step.)
                self.trace_rx.append((int(kind), msg.seq, msg.t_s, now, time.perf_counter()))
            if callback is not None:
                try:
                    callback(key_expr, msg)
                except Exception as exc:  # noqa: BLE001
                    n = self.drops.count(key_expr, f"rejected by handler ({type(exc).__name__})")
                    for h in self._drop_hooks:
                        h(key_expr, str(exc), n)

        if lazy:
            import zenoh

            sub = self._session.declare_subscriber(k, zenoh.handlers.RingChannel(LAZY_RING))
            self._subs.append(sub)
            self._lazy[k] = (sub, handle)
            return
        # Called on Zenoh's receiving thread (``indirect=False``), not handed to a thread of
        # its own first: one thread wake less per message (the handler is short; it may
        # fire the component's step, see ``component.ComponentProcess._on_arrival``).
        from zenoh.handlers import Callback

        self._subs.append(self._session.declare_subscriber(k, Callback(handle, indirect=not DIRECT_CALLBACKS)))

    def poll(self, kind: Kind, component: str | None = None) -> None:
        """Handle what arrived on a lazy subscription (:meth:`subscribe`) since the last poll."""
        lz = self._lazy.get(self._key(kind, component))
        if lz is None:
            return
        sub, handle = lz
        with self._lazy_lock:
            while (sample := sub.try_recv()) is not None:
                handle(sample)

    def watch(self, kind: Kind) -> None:
        """Subscribe to every key of ``kind`` and ignore what arrives. Zenoh's access control
        decides on ingress, at the sessions a publication is routed to (those that
        subscribe): a watching session's :class:`AclAudit` then sees, and counts, every
        refused publication on those keys even where the process has no use for them."""
        import zenoh

        k = wire.key(self.vehicle, kind, "*") if kind is Kind.HEARTBEAT else wire.key(self.vehicle, kind)
        # A ring of one sample kept in Rust: no Python callback, so no GIL taken per message.
        self._subs.append(self._session.declare_subscriber(k, zenoh.handlers.RingChannel(1)))

    def get(self, kind: Kind, component: str | None = None) -> Received | None:
        """The latest valid message of a kind (None before the first)."""
        k = self._key(kind, component)
        if k in self._lazy:
            self.poll(kind, component)
        # One dict read: atomic under the GIL (the callbacks replace entries, never mutate them).
        return self.latest.get(k)

    def peers(self) -> int:
        """Number of connected peers."""
        return len(list(self._session.info.peers_zid()))

    def close(self) -> None:
        """Undeclare everything and close the session."""
        try:
            self._session.close()
        except Exception:  # noqa: BLE001 — closing at exit is best effort
            pass
