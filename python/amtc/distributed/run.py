"""The supervisor of a distributed flight (SPEC §1 (b), §8): one process per component
over Zenoh on loopback, paced by the wall clock, and the same outputs as an in-process
run (``log.csv``, ``events.csv``, ``summary.json``, optionally ``report.html``).

:func:`fly_distributed` designs the scenario (the design cache is shared with
:func:`amtc.flight.fly`), writes a run file, starts ``python -m amtc.distributed.component
NAME`` once per component (four, five with an adaptation mechanism), waits until every process is connected to all others, publishes the
start (the shared epoch: simulated time = ``speed_up`` × (wall − epoch)), restarts a
component process that dies (except the vehicle, whose physical state would be lost),
stops everything when the planner reports the mission done (or at the duration limit),
and assembles the vehicle's log with everyone's events.
"""

from __future__ import annotations

import itertools
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from amtc import flight
from amtc.distributed import wire
from amtc.distributed.bus import (
    Bus,
    Security,
    access_control,
    endpoint,
    free_tcp_ports,
    make_test_certificates,
    write_auth_file,
)
from amtc.distributed.client import remove_bus_file, write_bus_file
from amtc.distributed.component import BASE_COMPONENTS, usable_cpus
from amtc.distributed.wire import Kind, Message
from amtc.errors import AmtcError, ConfigError
from amtc.flight.metrics import FlightLog

#: Longest wait for every process to start and connect, wall s.
STARTUP_TIMEOUT_S = 60.0
#: Niceness of a restarted component process (its start-up yields to the running flight).
RESTART_NICENESS = 10
#: Components off the path from a state to its command, started at niceness
#: :data:`OFF_PATH_NICENESS` (``AMTC_OFF_PATH_NICENESS`` overrides; 0: none). The
#: adaptation is not one of them: its update is due at the controller's next firing.
OFF_PATH_COMPONENTS = frozenset({"high_level"})
OFF_PATH_NICENESS = int(os.environ.get("AMTC_OFF_PATH_NICENESS", "10"))
#: Each component process runs on one CPU of :func:`cpu_plan` (``AMTC_PIN_CPUS=0``: the
#: kernel places them, as before; docs/distributed.md, Latency).
PIN_CPUS = os.environ.get("AMTC_PIN_CPUS", "1") != "0"
#: Time between the start command and simulated t = 0, wall s.
START_LEAD_S = 0.5
#: Longest wait for the processes to exit after the stop command, wall s.
STOP_TIMEOUT_S = 10.0
#: A running component whose heartbeat has been silent this long (wall s) is hung: it is
#: killed and restarted (the vehicle: the flight ends). A SIGSTOP of 3 s is a pause, not
#: a hang: the process resynchronises when continued.
HANG_WALL_S = 10.0


def cpu_plan(components: Sequence[str], cpus: Sequence[int]) -> dict[str, int]:
    """The CPU each component process runs on, from the CPUs this process may use.

    The path from a state to its command (vehicle → mid level → controller → vehicle)
    alternates between the first two CPUs: the vehicle and the controller on the first,
    the mid level on the second, so each hop wakes a process whose CPU is free and the
    last one (the controller's command) lands where the vehicle waits. The components off
    that path (high level, adaptation) take the remaining CPUs in turn, or the second one
    when there are only two. No plan (the kernel places the processes) with fewer than two
    CPUs, or with at least one per process: then each can have a CPU of its own, and
    flights run side by side are not crowded onto the same two."""
    cs = sorted(set(cpus))
    if not 2 <= len(cs) < len(components):
        return {}
    off_path = itertools.cycle(cs[2:] or [cs[1]])
    return {name: cs[0] if name in ("vehicle", "controller") else cs[1] if name == "mid_level" else next(off_path)
            for name in components}


class DistributedError(AmtcError):
    """The distributed run could not be set up or supervised (processes, bus)."""


@dataclass(frozen=True)
class Kill:
    """Fault injection: SIGKILL ``component`` at simulated time ``at_s``."""

    component: str
    at_s: float


@dataclass(frozen=True)
class Pause:
    """Fault injection: SIGSTOP ``component`` at simulated time ``at_s``, SIGCONT after
    ``wall_s`` seconds of wall time (it then resynchronises: no replay)."""

    component: str
    at_s: float
    wall_s: float = 3.0


@dataclass(frozen=True)
class Command:
    """A command published on ``amtc/<vehicle>/command`` at simulated time ``at_s``:
    ``cmd`` one of ``replan`` (``{"file": …}``), ``adapt`` (``{"on": bool}``),
    ``controller`` (``{"name": …}``); ``target`` the component that acts on it."""

    at_s: float
    cmd: str
    target: str
    args: dict[str, Any] = field(default_factory=dict)


#: ``adapt``/``plant_adapt`` addressed to the controller (as ``amtc cmd`` does) are taken by
#: the adaptation process when the flight has one, else answered by the controller.
_DEFAULT_TARGET = {"replan": "high_level", "adapt": "controller", "plant_adapt": "controller",
                   "controller": "controller"}


def command(at_s: float, cmd: str, **args: Any) -> Command:
    """A :class:`Command` with its usual target."""
    if cmd not in _DEFAULT_TARGET:
        raise ConfigError(f"command {cmd!r}: one of {', '.join(_DEFAULT_TARGET)}")
    return Command(at_s=at_s, cmd=cmd, target=_DEFAULT_TARGET[cmd], args=dict(args))


def _bad_messages(vehicle: str, components: Sequence[str] = BASE_COMPONENTS, *,
                  preview_size: int = wire.DEFAULT_PREVIEW_SIZE) -> list[tuple[str, bytes]]:
    """One of each corruption on every key of the flight: garbage, wrong version, NaN,
    wrong size."""
    kinds = wire.flight_kinds("adaptation" in components)
    keys = [(wire.key(vehicle, k), k) for k in kinds]
    keys += [(wire.key(vehicle, Kind.HEARTBEAT, c), Kind.HEARTBEAT) for c in components]
    out = []
    for key_expr, kind in keys:
        n = (preview_size if kind is Kind.PREVIEW else wire.BODY_SIZE[kind]) or 2
        good = wire.HEADER.pack(wire.MAGIC, wire.WIRE_VERSION, int(kind), 1, 0.0, n)
        out.append((key_expr, b"\x00garbage\xff" * 3))
        out.append((key_expr, wire.HEADER.pack(wire.MAGIC, 99, int(kind), 1, 0.0, n) + b"\x00" * (8 * n)))
        if wire.BODY_SIZE[kind] is None:
            out.append((key_expr, good + b"{}"[:1] + b"\xff"))
        else:
            out.append((key_expr, good + np.full(n, np.nan, dtype="<f8").tobytes()))
        # A header that announces one value, and one value: the wrong size for the kind.
        out.append((key_expr, wire.HEADER.pack(wire.MAGIC, wire.WIRE_VERSION, int(kind), 1, 0.0, 1) + b"\x00" * 8))
    return out


class _Proc:
    def __init__(self, name: str, popen: subprocess.Popen[bytes], incarnation: int, log: Any) -> None:
        self.name, self.popen, self.incarnation, self.log = name, popen, incarnation, log


class Supervisor:
    """Starts, watches, restarts and stops the component processes of one flight."""

    def __init__(self, sim_cfg: dict[str, Any], *, work_dir: Path, vehicle: str, speed_up: float,
                 stale_periods: float, min_stale_wall_s: float, max_restarts: int,
                 python: str, security: Security | None = None, bus_file: Path | None = None) -> None:
        if not (speed_up > 0.0 and speed_up <= 100.0):
            raise ConfigError(f"speed_up = {speed_up}: must be in (0, 100]")
        self.sim_cfg = sim_cfg
        self.work = work_dir
        self.vehicle = vehicle
        self.speed_up = float(speed_up)
        self.python = python
        self.max_restarts = int(max_restarts)
        self.security = security or Security()
        from amtc import _core

        probe = _core.ComponentHost(json.dumps(sim_cfg, allow_nan=False), "controller")
        #: The flight's components in firing order (with ``adaptation`` when it has one).
        self.components: tuple[str, ...] = tuple(probe.components())
        self.labels = list(probe.mode_labels())
        self.preview_size = int(dict(_core.ComponentHost(json.dumps(sim_cfg, allow_nan=False), "mid_level")
                                     .output_ports()).get("preview", wire.DEFAULT_PREVIEW_SIZE))
        ports = free_tcp_ports(1 + len(self.components))
        tls = self.security.tls
        self.endpoints = {"supervisor": endpoint(ports[0], tls=tls)}
        self.endpoints.update({n: endpoint(p, tls=tls) for n, p in zip(self.components, ports[1:])})
        #: Where each process listens now (a restarted one on a fresh port).
        self.live_endpoints = dict(self.endpoints)
        self.bus_files = [self.work / "bus.json"] + ([bus_file] if bus_file is not None else [])
        self.run_file = self.work / "run.json"
        self.wall_limit_s = float(sim_cfg["duration_limit_s"]) / self.speed_up + 60.0
        self.run_body: dict[str, Any] = {
            "format": "amtc-distributed-run",
            "version": 1,
            "vehicle": vehicle,
            "sim_config": sim_cfg,
            "speed_up": self.speed_up,
            "endpoints": self.endpoints,
            "out_dir": str(self.work),
            "components": list(self.components),
            "adaptation_commands": [],
            "stale_periods": float(stale_periods),
            "min_stale_wall_s": float(min_stale_wall_s),
            "wall_limit_s": self.wall_limit_s,
            "security": self.security.to_json(),
            "cpus": cpu_plan(self.components, usable_cpus()) if PIN_CPUS else {},
        }
        self._run_lock = threading.Lock()
        self._write_run()
        self.procs: dict[str, _Proc] = {}
        self.restarts: dict[str, int] = {n: 0 for n in self.components}
        self.paused: dict[str, float] = {}
        self.spawned: dict[str, float] = {}
        self.events: list[dict[str, Any]] = []
        self.heartbeats: dict[str, tuple[Message, float]] = {}
        self.acks: list[dict[str, Any]] = []
        self.epoch: float | None = None
        self.bus = Bus(vehicle, listen=[self.endpoints["supervisor"]],
                       connect=[v for k, v in self.endpoints.items() if k != "supervisor"],
                       security=self.security.for_role("supervisor"))
        self.bus.subscribe(Kind.HEARTBEAT, callback=self._on_heartbeat)
        self.bus.subscribe(Kind.ACK, callback=self._on_ack)
        self._cmd_seq = 0
        self.injected = 0
        #: Fault injection: sessions presenting each publisher's role (with access control
        #: on, a corrupt message must come from the key's own publisher to reach the
        #: receiver's checks at all).
        self._injectors: dict[str, Bus] = {}

    def inject(self, key_expr: str, kind: Kind, payload: bytes) -> None:
        """Publish raw bytes on a key as its publisher would (fault injection)."""
        roles = wire.PUBLISHERS[kind]
        role = key_expr.rsplit("/", 1)[-1] if kind is Kind.HEARTBEAT else roles[0]
        if self.security.acl is None or role == "supervisor":
            self.bus.put_raw(key_expr, payload)
            return
        bus = self._injectors.get(role)
        if bus is None:
            bus = Bus(self.vehicle, listen=[], connect=list(self.live_endpoints.values()),
                      security=self.security.for_role(role, listener=False))
            self._injectors[role] = bus
        bus.put_raw(key_expr, payload)

    def _write_run(self) -> None:
        with self._run_lock:
            tmp = self.run_file.with_suffix(".tmp")
            tmp.write_text(json.dumps(self.run_body, allow_nan=False), encoding="utf-8")
            os.replace(tmp, self.run_file)

    def write_bus_files(self) -> None:
        """The discovery file of the running flight (``amtc cmd``, ``amtc monitor``)."""
        # A client presents the commander's credentials (``amtc cmd``) or the monitor's
        # (``amtc monitor``), never the dictionary of every password.
        roles = {r: self.security.for_role(r, listener=False).to_json() for r in ("commander", "monitor")}
        body = {"vehicle": self.vehicle, "endpoints": self.live_endpoints,
                "security": roles["commander"], "security_by_role": roles,
                "speed_up": self.speed_up, "epoch": self.epoch, "run_file": str(self.run_file),
                "mode_labels": self.labels, "components": list(self.components), "supervisor_pid": os.getpid()}
        for f in self.bus_files:
            write_bus_file(f, body)

    # ---------------------------------------------------------------- bus callbacks
    def _on_heartbeat(self, key_expr: str, msg: Message) -> None:
        name = key_expr.rsplit("/", 1)[-1]
        if name in self.components:
            self.heartbeats[name] = (msg, time.time())

    def _on_ack(self, _key: str, msg: Message) -> None:
        a = dict(msg.text, t_s=msg.t_s)
        self.acks.append(a)
        if a.get("from") == "adaptation" and a.get("ok") and a.get("cmd") in ("adapt", "plant_adapt") \
                and isinstance(a.get("on"), bool) and math.isfinite(msg.t_s):
            # A restarted adaptation process starts with the switches commanded so far.
            what = "control" if a["cmd"] == "adapt" else "plant"
            seen = {json.dumps(c.get("id")) for c in self.run_body["adaptation_commands"]}
            if json.dumps(a.get("id")) not in seen:
                self.run_body["adaptation_commands"].append({"at_s": float(msg.t_s), what: a["on"], "id": a.get("id")})
                self._write_run()

    # ---------------------------------------------------------------- processes
    def now_sim(self) -> float:
        return 0.0 if self.epoch is None else self.speed_up * (time.time() - self.epoch)

    def event(self, kind: str, detail: str) -> None:
        self.events.append({"t_s": self.now_sim(), "source": "supervisor", "kind": kind, "detail": detail})

    def spawn(self, name: str, incarnation: int) -> None:
        args = [self.python, "-m", "amtc.distributed.component", name, "--config", str(self.run_file),
                "--incarnation", str(incarnation)]
        if incarnation > 0:
            # A restarted process listens on a fresh port and connects to everyone.
            port = free_tcp_ports(1)[0]
            self.live_endpoints[name] = endpoint(port, tls=self.security.tls)
            args += ["--listen", self.live_endpoints[name]]
            for k, v in self.live_endpoints.items():
                if k != name:
                    args += ["--connect", v]
            if self.epoch is not None:
                self.write_bus_files()
        if incarnation == 0 and name in OFF_PATH_COMPONENTS and OFF_PATH_NICENESS \
                and (nice := shutil.which("nice")) is not None:
            # The planner fires every control step a quarter period before the controller's
            # instant: in the middle of the path from a state to its command (vehicle → mid
            # level → controller → vehicle). At a lower priority it takes the CPU the others
            # leave and its wake-ups do not preempt theirs (docs/distributed.md, Latency).
            args = [nice, "-n", str(OFF_PATH_NICENESS), *args]
        if incarnation > 0 and (nice := shutil.which("nice")) is not None:
            # A replacement's start-up (interpreter, imports, Zenoh session, the core's
            # host: about a second of CPU) must not take the running flight's: on two
            # cores it held the mid level two or three steps late and the vehicle logged
            # stale set points (docs/distributed.md). At niceness RESTART_NICENESS it only
            # takes CPU the others leave; its steps afterwards are short, and niceness
            # only matters under contention.
            args = [nice, "-n", str(RESTART_NICENESS), *args]
        log = open(self.work / f"{name}-{incarnation}.stderr", "wb")  # noqa: SIM115 — closed in stop()
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        popen = subprocess.Popen(args, stdout=log, stderr=subprocess.STDOUT, env=env)
        self.procs[name] = _Proc(name, popen, incarnation, log)
        self.spawned[name] = time.time()

    def start(self) -> None:
        for name in self.components:
            self.spawn(name, 0)
        deadline = time.time() + STARTUP_TIMEOUT_S
        need = len(self.components)  # the other components and the supervisor
        while True:
            ready = [n for n in self.components
                     if n in self.heartbeats and wire.get(Kind.HEARTBEAT, self.heartbeats[n][0].values, "peers") >= need]
            if len(ready) == len(self.components):
                break
            for p in self.procs.values():
                if p.popen.poll() is not None:
                    raise DistributedError(f"{p.name} exited with {p.popen.returncode} during start-up; "
                                           f"see {self.work / f'{p.name}-0.stderr'}")
            if time.time() > deadline:
                raise DistributedError(f"components not connected after {STARTUP_TIMEOUT_S:.0f} s: "
                                       f"ready {ready}")
            time.sleep(0.05)
        self.epoch = time.time() + START_LEAD_S
        self.run_body["epoch"] = self.epoch
        self._write_run()
        for _ in range(3):
            self.publish_command({"cmd": "start", "target": "all", "epoch": self.epoch}, kind=Kind.SUPERVISOR)
            time.sleep(0.02)
        self.write_bus_files()
        self.event("info", f"all components connected; started at speed_up {self.speed_up:g}")

    def publish_command(self, body: dict[str, Any], *, kind: Kind = Kind.COMMAND) -> int:
        """Publish a command: ``start``/``stop`` on the supervisor's key (only the
        supervisor may publish there), the flight's scheduled commands on ``command``."""
        self._cmd_seq += 1
        body = dict(body, id=self._cmd_seq)
        self.bus.publish(kind, self.now_sim(), body)
        return self._cmd_seq

    def watch(self) -> list[str]:
        """Restart dead components; returns the names of those that cannot be restarted."""
        lost = []
        for name, p in list(self.procs.items()):
            rc = p.popen.poll()
            if rc is None:
                continue
            p.log.close()
            if name == "vehicle":
                self.event("fault", f"vehicle process exited ({rc}); the plant state is lost, flight ends")
                lost.append(name)
                del self.procs[name]
                continue
            if self.restarts[name] >= self.max_restarts:
                self.event("fault", f"{name} process exited ({rc}); restart budget of {self.max_restarts} spent")
                lost.append(name)
                del self.procs[name]
                continue
            self.restarts[name] += 1
            inc = p.incarnation + 1
            self.event("fault", f"{name} process exited ({rc}); restarting (incarnation {inc})")
            self.spawn(name, inc)
        return lost

    def pause(self, name: str) -> bool:
        """SIGSTOP a component (fault injection); True if it was running."""
        import signal

        p = self.procs.get(name)
        if p is None or p.popen.poll() is not None:
            return False
        os.kill(p.popen.pid, signal.SIGSTOP)
        self.paused[name] = time.time()
        self.event("fault", f"fault injection: {name} (pid {p.popen.pid}) stopped (SIGSTOP)")
        return True

    def resume(self, name: str) -> None:
        """SIGCONT a paused component."""
        import signal

        p = self.procs.get(name)
        self.paused.pop(name, None)
        if p is not None and p.popen.poll() is None:
            os.kill(p.popen.pid, signal.SIGCONT)
            self.event("info", f"fault injection: {name} (pid {p.popen.pid}) continued (SIGCONT)")

    def check_hung(self) -> None:
        """Kill a started component whose heartbeat is silent for :data:`HANG_WALL_S`
        (not one paused by fault injection); :meth:`watch` then restarts it."""
        if self.epoch is None or time.time() < self.epoch:
            return
        now = time.time()
        for name, p in self.procs.items():
            hb = self.heartbeats.get(name)
            if name in self.paused or hb is None or p.popen.poll() is not None:
                continue
            if now - hb[1] > HANG_WALL_S and now - self.spawned.get(name, 0.0) > HANG_WALL_S:
                p.popen.kill()
                self.event("fault", f"{name} (pid {p.popen.pid}) silent for {now - hb[1]:.1f} s: hung, killed")

    def kill(self, name: str) -> None:
        p = self.procs.get(name)
        if p is not None and p.popen.poll() is None:
            p.popen.kill()
            self.event("fault", f"fault injection: {name} (pid {p.popen.pid}) killed")

    def stop(self, reason: str) -> None:
        self.event("info", f"stop: {reason}")
        for name in list(self.paused):
            self.resume(name)
        # Repeat the stop until everyone is gone (a process still starting up has not
        # subscribed yet); SIGTERM (a clean stop too) after STOP_TIMEOUT_S / 2.
        deadline = time.time() + STOP_TIMEOUT_S
        while time.time() < deadline and any(p.popen.poll() is None for p in self.procs.values()):
            self.publish_command({"cmd": "stop", "target": "all", "reason": reason}, kind=Kind.SUPERVISOR)
            if time.time() > deadline - STOP_TIMEOUT_S / 2:
                for p in self.procs.values():
                    if p.popen.poll() is None:
                        p.popen.terminate()
            time.sleep(0.1)
        for p in self.procs.values():
            try:
                p.popen.wait(timeout=0.1)
            except subprocess.TimeoutExpired:
                p.popen.kill()
                try:
                    p.popen.wait(timeout=2.0)
                except subprocess.TimeoutExpired:
                    p.popen.kill()
                    p.popen.wait(timeout=2.0)
                self.event("warning", f"{p.name} did not stop in time and was terminated")
            p.log.close()
        for f in self.bus_files[1:]:
            remove_bus_file(f)
        for b in self._injectors.values():
            b.close()
        self.bus.close()


def _adaptation_summary(records: list[dict[str, Any]], log: FlightLog, events: list[dict[str, Any]]) -> dict[str, Any]:
    """``summary["adaptation"]`` as in process (switches at the end, counts over every
    incarnation, the APM's running prediction error), plus the distributed figures: ACM
    updates received by the controller, steps the adaptation held (stale inputs) or
    skipped (late inputs), the time of the last ACM update sent."""
    ad = sorted((r for r in records if r["component"] == "adaptation"), key=lambda r: r["incarnation"])
    if not ad:
        return {"control": False, "plant": False, "acm_updates": 0, "apm_updates": 0, "frozen_events": 0,
                "apm_error": {"mean": None, "max": None}}
    last = ad[-1].get("adaptation") or {}
    out: dict[str, Any] = {"control": bool(last.get("control")), "plant": bool(last.get("plant"))}
    for k in ("acm_updates", "apm_updates", "frozen_events"):
        out[k] = int(sum((r.get("adaptation") or {}).get(k, 0) for r in ad))
    apm = log.apm_error if log.apm_error is not None else np.full(len(log), np.nan)
    finite = apm[np.isfinite(apm)]
    out["apm_error"] = {"mean": float(np.mean(finite)) if finite.size else None,
                        "max": float(np.max(finite)) if finite.size else None}
    out["frozen_reasons"] = [e["detail"] for e in events if "frozen:" in e["detail"]]
    times = sorted(t for r in ad for t in r.get("acm_update_t_s", []))
    out["last_acm_update_t_s"] = times[-1] if times else None
    out["acm_update_t_s"] = times
    out["acm_updates_received"] = int(sum(r.get("acm_updates_received", 0) for r in records
                                          if r["component"] == "controller"))
    out["steps_held"] = int(sum(r.get("steps_held", 0) for r in ad))
    out["steps_late"] = int(sum(r.get("steps_late", 0) for r in ad))
    late: dict[str, int] = {}
    for r in ad:
        for k, n in (r.get("steps_late_by_input") or {}).items():
            late[k] = late.get(k, 0) + int(n)
    out["steps_late_by_input"] = late
    return out


def _sum_by_key(records: list[dict[str, Any]], field_name: str) -> dict[str, int]:
    out: dict[str, int] = {}
    for r in records:
        for k, n in (r.get(field_name) or {}).items():
            out[k] = out.get(k, 0) + int(n)
    return dict(sorted(out.items()))


def _percentile_ms(v: Sequence[float], q: float) -> float | None:
    return float(np.percentile(np.asarray(v) * 1e3, q)) if len(v) else None


def fly_distributed(
    scenario: Any,
    *,
    controller: str | None = None,
    seed: int | None = None,
    out_dir: str | Path | None = None,
    speed_up: float = 5.0,
    report: bool = False,
    vehicle_name: str = "rmax",
    kills: Sequence[Kill] = (),
    commands: Sequence[Command] = (),
    inject_bad_messages: bool = False,
    pauses: Sequence[Pause] = (),
    stale_periods: float = 3.0,
    min_stale_wall_s: float = 0.1,
    max_restarts: int = 3,
    design_result: flight.Design | None = None,
    python: str | None = None,
    auth: bool | str | Path | None = None,
    tls: bool | str | Path | None = None,
    bus_file: str | Path | None | bool = True,
    log_format: str = "both",
) -> flight.FlightResult:
    """Fly a scenario with one process per component over Zenoh (loopback) and write the
    same outputs as :func:`amtc.flight.fly`.

    Parameters
    ----------
    scenario, controller, seed, out_dir, report, design_result
        As :func:`amtc.flight.fly`.
    speed_up
        Simulated seconds per wall second.
    vehicle_name
        The key space ``amtc/<vehicle_name>/…``.
    kills, commands, pauses
        Fault injections (SIGKILL; SIGSTOP then SIGCONT) and bus commands at simulated
        times.
    inject_bad_messages
        Publish garbage, wrong-version, NaN and wrong-size messages on every key during
        the flight (each receiver must drop and count them).
    stale_periods, min_stale_wall_s
        An input is stale after ``max(stale_periods · source period, min_stale_wall_s ·
        speed_up)`` simulated seconds.
    max_restarts
        Restarts allowed per component.
    python
        Interpreter for the component processes (default: this one).
    auth
        Zenoh user/password authentication on every link: True (a fresh random
        password in ``<work>/auth.txt``) or the path of a dictionary file (lines
        ``user:password``; the first user is the one the processes present). Default:
        the environment variable ``AMTC_BUS_AUTH`` (``1`` or a path), else off.
    tls
        Mutual TLS on every link: True (a throw-away CA and certificate made with
        ``openssl`` in ``<work>/tls``) or a directory with ``ca.pem``, ``node.pem``,
        ``node.key``. Default: ``AMTC_BUS_TLS`` (``1`` or a directory), else off.
    bus_file
        Where to write the discovery file for ``amtc cmd`` / ``amtc monitor``: True for
        the default (:func:`amtc.distributed.client.default_bus_file`), a path, or
        False/None for ``<work>/bus.json`` only.
    log_format
        ``csv``, ``mcap`` or ``both`` (see :func:`amtc.flight.write_outputs`).

    Raises
    ------
    ConfigError
        A bad scenario or option.
    DistributedError
        The processes could not be started or connected.
    """
    from amtc import _core
    from amtc.scenario import Scenario, load_scenario

    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    ctrl = controller or sc.controller
    if ctrl not in _core.CONTROLLERS:
        raise ConfigError(f"--controller = {ctrl!r}: unknown controller; one of {', '.join(_core.CONTROLLERS)}")
    dsg = design_result or flight.get_design(sc)
    cfg = flight.sim_config(sc, dsg, controller=ctrl, seed=seed)
    out = Path(out_dir) if out_dir is not None else None
    tmp_ctx = tempfile.TemporaryDirectory(prefix="amtc-dist-") if out is None else None
    work = Path(tmp_ctx.name) if tmp_ctx is not None else out / "distributed"  # type: ignore[operator]
    work.mkdir(parents=True, exist_ok=True)
    for f in work.glob("*"):
        if f.is_file():
            f.unlink()
    if auth is None and os.environ.get("AMTC_BUS_AUTH"):
        env = os.environ["AMTC_BUS_AUTH"]
        auth = True if env == "1" else (False if env == "0" else env)
    if tls is None and os.environ.get("AMTC_BUS_TLS"):
        env = os.environ["AMTC_BUS_TLS"]
        tls = True if env == "1" else (False if env == "0" else env)
    # On by default: per-flight credentials and certificates, one per role, and access
    # control (docs/distributed.md, Security).
    auth = True if auth is None else auth
    tls = (auth is True) if tls is None else tls
    from amtc import _core as _c

    probe = _c.ComponentHost(json.dumps(cfg, allow_nan=False), "controller")
    comps = tuple(probe.components())
    roles = (*comps, *wire.BUS_ROLES)
    sec = Security()
    acl: dict[str, Any] | None = None
    if auth is True:
        sec = write_auth_file(work / "auth.txt", roles=roles)
    elif auth:
        from amtc.inputs import read_text

        text = read_text(auth, "auth", label=f"auth = {auth}") if Path(auth).exists() else ""
        first = next((ln.split(":", 1)[0] for ln in text.splitlines() if ":" in ln), None)
        if first is None:
            raise ConfigError(f"auth = {auth}: not a user/password file (lines user:password)")
        sec = Security(auth_file=str(Path(auth).resolve()), user=first)
    if tls is True:
        try:
            tls_dir = make_test_certificates(work / "tls", roles=roles)
        except (OSError, subprocess.CalledProcessError) as exc:
            raise DistributedError(f"cannot make TLS certificates with openssl: {exc}") from exc
        sec = Security(auth_file=sec.auth_file, user=sec.user, tls_dir=str(tls_dir))
        acl = access_control(vehicle_name, comps)
    elif tls:
        d = Path(tls)
        missing = [f for f in ("ca.pem", "node.pem", "node.key") if not (d / f).is_file()]
        if missing:
            raise ConfigError(f"tls = {tls}: missing {', '.join(missing)}")
        sec = Security(auth_file=sec.auth_file, user=sec.user, tls_dir=str(d.resolve()))
        if all((d / f"{r}.pem").is_file() and (d / f"{r}.key").is_file() for r in roles):
            acl = access_control(vehicle_name, comps)
    if acl is not None:
        sec = Security(auth_file=sec.auth_file, user=sec.user, tls_dir=sec.tls_dir, acl=acl)
    from amtc.distributed.client import default_bus_file

    bfile = default_bus_file(vehicle_name) if bus_file is True else (Path(bus_file) if bus_file else None)
    try:
        return _fly(sc, dsg, cfg, ctrl, work=work, out=out, speed_up=speed_up, report=report, security=sec,
                    bus_file=bfile,
                    vehicle_name=vehicle_name, kills=kills, commands=commands, pauses=pauses,
                    inject_bad_messages=inject_bad_messages, stale_periods=stale_periods,
                    min_stale_wall_s=min_stale_wall_s, max_restarts=max_restarts,
                    python=python or sys.executable, log_format=log_format)
    finally:
        if tmp_ctx is not None:
            tmp_ctx.cleanup()


def _fly(sc: Any, dsg: flight.Design, cfg: dict[str, Any], ctrl: str, *, work: Path, out: Path | None,
         speed_up: float, report: bool, vehicle_name: str, kills: Sequence[Kill], commands: Sequence[Command],
         pauses: Sequence[Pause],
         inject_bad_messages: bool, stale_periods: float, min_stale_wall_s: float, max_restarts: int,
         python: str, security: Security, bus_file: Path | None, log_format: str = "both") -> flight.FlightResult:
    wall0 = time.perf_counter()
    sup = Supervisor(cfg, work_dir=work, vehicle=vehicle_name, speed_up=speed_up, stale_periods=stale_periods,
                     min_stale_wall_s=min_stale_wall_s, max_restarts=max_restarts, python=python,
                     security=security, bus_file=bus_file)
    pending_kills = sorted(kills, key=lambda k: k.at_s)
    pending_pauses = sorted(pauses, key=lambda k: k.at_s)
    resume_at: dict[str, float] = {}
    pending_cmds = sorted(commands, key=lambda c: c.at_s)
    bad = _bad_messages(vehicle_name, sup.components, preview_size=sup.preview_size) if inject_bad_messages else []
    reason = "?"
    fault: str | None = None
    done_t: float | None = None
    try:
        sup.start()
        wall_start = time.perf_counter()
        duration = float(cfg["duration_limit_s"])
        next_bad = 0
        while True:
            t = sup.now_sim()
            while pending_kills and pending_kills[0].at_s <= t:
                sup.kill(pending_kills.pop(0).component)
            while pending_pauses and pending_pauses[0].at_s <= t:
                pz = pending_pauses.pop(0)
                if sup.pause(pz.component):
                    resume_at[pz.component] = time.time() + pz.wall_s
            for name, at in list(resume_at.items()):
                if time.time() >= at:
                    del resume_at[name]
                    sup.resume(name)
            sup.check_hung()
            while pending_cmds and pending_cmds[0].at_s <= t:
                c = pending_cmds.pop(0)
                cid = sup.publish_command({"cmd": c.cmd, "target": c.target, **c.args})
                sup.event("reconfig", f"command {c.cmd} id={cid} to {c.target} {json.dumps(c.args)}")
            if bad and t > 0.0:
                for _ in range(2):
                    k, payload = bad[next_bad % len(bad)]
                    sup.inject(k, wire.kind_of_key(vehicle_name, k) or Kind.COMMAND, payload)
                    next_bad += 1
                    sup.injected += 1
            lost = sup.watch()
            if lost:
                fault, reason = f"component lost: {', '.join(lost)}", "component lost"
                break
            hl = sup.heartbeats.get("high_level")
            if hl is not None and wire.get(Kind.HEARTBEAT, hl[0].values, "done") > 0.5:
                done_t, reason = float(hl[0].t_s), "mission done"
                break
            faulted = [n for n, (m, _) in sup.heartbeats.items() if wire.get(Kind.HEARTBEAT, m.values, "faulted") > 0.5]
            if faulted:
                fault, reason = f"{', '.join(faulted)} faulted", "component fault"
                break
            if t >= duration:
                reason = "duration limit"
                break
            if time.perf_counter() - wall_start > sup.wall_limit_s:
                fault, reason = "wall-clock limit of the supervisor", "wall-clock limit"
                break
            time.sleep(0.01)
    finally:
        sup.stop(reason)
    wall = time.perf_counter() - wall0

    # ------------------------------------------------------------ assemble the outputs
    records = []
    for f in sorted(work.glob("*-*.json")):
        try:
            records.append(json.loads(f.read_text(encoding="utf-8")))
        except (OSError, ValueError):
            sup.event("warning", f"record {f.name} unreadable")
    by = {(r["component"], r["incarnation"]): r for r in records}
    veh = by.get(("vehicle", 0))
    if veh is None:
        raise DistributedError(f"the vehicle process left no record; see {work / 'vehicle-0.stderr'}")
    hl_recs = sorted((r for r in records if r["component"] == "high_level"), key=lambda r: r["incarnation"])
    hl = hl_recs[-1] if hl_recs else None
    npy = work / "vehicle-0-log.npy"
    if npy.is_file():
        raw = np.load(npy)
    else:
        # The vehicle process died: the rows it appended (at every heartbeat; a row cut
        # by the kill is dropped).
        from amtc import _core as _c

        flat = np.fromfile(work / "vehicle-0-log.f64", dtype="<f8")
        raw = flat[: len(flat) - len(flat) % _c.LOG_WIDTH].reshape(-1, _c.LOG_WIDTH)
    if done_t is not None:
        raw = raw[raw[:, 0] <= done_t + 1e-9]
    log = flight.log_from_rows(raw, list(sup.labels), flight.vehicle_for(sc).limits())
    events = []
    for r in records:
        events += r["events"]
        if r.get("fault"):
            fault = fault or r["fault"]
    events += sup.events
    events.sort(key=lambda e: e["t_s"])
    for e in events:
        m = flight._TASK_RE.search(e["detail"])
        e["task_id"] = int(m.group(1)) if m else None
        e["t_s"] = flight.event_time_s(e["t_s"])
    events = [{k: e[k] for k in ("t_s", "source", "kind", "task_id", "detail")} for e in events]
    counts = (hl or {}).get("counts") or {"total": 0, "succeeded": 0, "failed": 0, "preempted": 0}
    mission_done = bool((hl or {}).get("mission_done"))
    geofence = bool(veh.get("geofence_violated"))
    summary = flight.flight_summary(
        sc, dsg, cfg, controller=ctrl, log=log, events=events, counts=counts, mission_done=mission_done,
        fault=fault, geofence_violated=geofence, wall_time_s=wall, adaptation=_adaptation_summary(records, log, events),
    )
    dropped: dict[str, int] = {}
    for r in records:
        for k, n in r["dropped_by_key"].items():
            dropped[k] = dropped.get(k, 0) + int(n)
    for k, n in sup.bus.drops.by_key.items():
        dropped[k] = dropped.get(k, 0) + int(n)
    lat = veh.get("latency_s") or []
    summary["distributed"] = {
        "speed_up": speed_up,
        "end": reason,
        "restarts": dict(sup.restarts),
        "messages_injected": sup.injected,
        "dropped_total": int(sum(dropped.values())),
        "dropped_by_key": dict(sorted(dropped.items())),
        "acks": sup.acks,
        "security": {"auth": security.auth, "tls": security.tls, "acl": security.acl is not None},
        "refused_total": int(sum(int(r.get("refused_total", 0)) for r in records)),
        "refused_by_key": _sum_by_key(records, "refused_by_key"),
        "latency_state_to_command_ms": {"p50": _percentile_ms(lat, 50), "p99": _percentile_ms(lat, 99),
                                        "max": _percentile_ms(lat, 100), "samples": len(lat)},
    }
    written = flight.write_outputs(out, sc, dsg, log, summary, events, report=report, log_format=log_format)
    return flight.FlightResult(summary=summary, log=log, events=events, out_dir=written)
