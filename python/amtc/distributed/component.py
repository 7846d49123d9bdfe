"""One flight component as a process on the bus (SPEC §1 (b), §8).

``python -m amtc.distributed.component NAME --config FILE [--listen EP] [--connect EP …]
[--incarnation N]`` hosts component NAME (``high_level``, ``mid_level``, ``controller``,
``adaptation``, ``vehicle``) in a :class:`amtc._core.ComponentHost`, feeds its inputs from
the latest valid messages on the bus and publishes its outputs, paced by the wall clock:
simulated time = ``speed_up`` × (wall time − epoch).

Step ``k`` of a component with host period ``P`` stands for simulated time ``k·P`` and
fires at ``(k + phase)·P``: the vehicle integrates ``[kP, (k+1)P]`` at phase ½ and
publishes ``x((k+1)P)``; trajectory generator and planner fire at −¼ (they need that
state), the controller at 0 (it needs state and set point), the adaptation (a flight with
adaptation only) a quarter control period after the controller (it needs this step's state,
applied input, preview and mode; its ACM update reaches the controller's next firing, as
the feedback edge of the lock-step graph does). With the messages on time,
each component sees exactly what it sees in the lock-step graph; a late message is
replaced by the previous one (zero-order hold), a stale one by the component's fallback.

Freshness: an input is stale when its newest message is older (in simulated time) than
``max(stale_periods · P_source, min_stale_wall_s · speed_up)``. Fallbacks: the controller
holds a hover at the position where its set point went stale; the vehicle holds the last
command until the link's own failsafe (the core's, docs/safety.md) flies its hold; the
adaptation holds (it neither learns nor sends; the controller keeps flying its last ACM);
the others keep their last inputs. Each change is an event.
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import json
import math
import os
import signal
import sys
import threading
import time
from collections import OrderedDict
from pathlib import Path
from typing import Any

import numpy as np

from amtc import _core
from amtc.distributed import wire
from amtc.distributed.bus import LAZY_INPUTS, Bus, Security
from amtc.distributed.wire import Kind, Message

#: Every box a process can host, in firing order (the flight graph of the native core).
COMPONENT_NAMES: tuple[str, ...] = tuple(_core.FLIGHT_BOXES)
#: The boxes of a flight without adaptation.
BASE_COMPONENTS: tuple[str, ...] = tuple(n for n in COMPONENT_NAMES if n != "adaptation")
#: How long the adaptation waits past its firing instant for this step's inputs, in
#: control periods (its output is needed at the controller's next firing; later, it is
#: applied one control step late, which the learning does not mind).
ADAPT_WAIT_PERIODS = 1.5
#: A process this many of its own stale deadlines behind its schedule (a SIGSTOP, a
#: long stall) resynchronises: it skips to the current step instead of replaying the
#: missed ones (their messages would all be stale on arrival; replaying them would jump
#: the set point ahead). A shorter lag is caught up step by step.
RESYNC_DEADLINES = 1.0
#: ... and at least this much wall time behind: a shorter stall (a loaded machine) is
#: caught up, keeping the time grid of the log.
RESYNC_WALL_S = 0.5
#: Event-driven components fire in the bus callback of the arrival that completes a
#: step's inputs (``AMTC_FIRE_IN_LOOP=1``: the loop fires, woken by the callback).
FIRE_IN_CALLBACK = os.environ.get("AMTC_FIRE_IN_LOOP") != "1"
HOUSEKEEP_IN_CALLBACK = os.environ.get("AMTC_HK_IN_LOOP") != "1"


def flight_graph(sim_config: dict[str, Any]) -> dict[str, Any]:
    """The flight graph of a ``SimConfig`` as the native core describes it (boxes in firing
    order with period and phase, and every connection with its wire kind)."""
    graph: dict[str, Any] = _core.flight_graph(json.dumps(sim_config, allow_nan=False))
    return graph


def inputs_of(name: str, graph: dict[str, Any]) -> dict[str, tuple[Kind, str]]:
    """The bus inputs of box ``name``: input port → (wire kind, source box)."""
    return {ln["to_port"]: (Kind[ln["wire_kind"]], ln["from_box"]) for ln in graph["links"] if ln["to_box"] == name}


def flight_components(run: dict[str, Any]) -> tuple[str, ...]:
    """The components of the flight of a run file."""
    return tuple(run.get("components") or BASE_COMPONENTS)
#: Sequence numbers inside TASK/TASK_STATUS bodies are offset by incarnation × this, so
#: a restarted publisher's messages are never mistaken for old ones.
INCARNATION_SEQ_STRIDE = 1_000_000
HEARTBEAT_WALL_S = 0.1
#: The loop runs a young-generation collection between firings once this many container
#: objects have been allocated (CPython's own threshold for generation 0).
GC_GEN0_ALLOCATIONS = 700
#: Period of a component's checkpoint record, wall s.
RECORD_WALL_S = 1.0


def usable_cpus() -> list[int]:
    """The CPUs this process may run on (empty where the platform does not say)."""
    return sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []


def load_run_config(path: str | Path) -> dict[str, Any]:
    """Read a run file written by the supervisor (see :mod:`amtc.distributed.run`)."""
    from amtc.errors import ConfigError
    from amtc.inputs import parse_json, read_text

    body = parse_json(read_text(path, "run"), name=str(path), kind="run")
    if not isinstance(body, dict) or body.get("format") != "amtc-distributed-run" or body.get("version") != 1:
        raise ConfigError(f"{path}: not an amtc distributed run file of version 1")
    for k in ("vehicle", "sim_config", "speed_up", "endpoints", "out_dir"):
        if k not in body:
            raise ConfigError(f"{path}: missing key {k!r}")
    return body


class ComponentProcess:
    """The loop of one component process (see the module docs)."""

    def __init__(self, name: str, run: dict[str, Any], *, listen: list[str], connect: list[str],
                 incarnation: int = 0) -> None:
        from amtc import _core

        if name not in COMPONENT_NAMES:
            raise ValueError(f"component {name!r}: one of {', '.join(COMPONENT_NAMES)}")
        self.name = name
        self.run = run
        self.incarnation = int(incarnation)
        self.speed_up = float(run["speed_up"])
        self.out_dir = Path(run["out_dir"])
        cfg = run["sim_config"]
        self.host = _core.ComponentHost(json.dumps(cfg, allow_nan=False), name)
        self.has_adaptation = bool(self.host.has_adaptation())
        if name == "adaptation" and not self.has_adaptation:
            raise ValueError("component 'adaptation': this flight has no adaptation mechanism")
        if name == "adaptation":
            # The host keeps the scenario's switches in global time; a restarted process
            # also applies those commanded on the bus before (from the run file).
            cmds = [{k: w[k] for k in ("at_s", "control", "plant") if k in w} for w in run.get("adaptation_commands", [])]
            self.host.add_global_switches(json.dumps(cmds, allow_nan=False))
        self.graph = flight_graph(cfg)
        self.inputs = inputs_of(name, self.graph)
        box = next(b for b in self.graph["boxes"] if b["name"] == name)
        self.phase = float(box["phase"])
        #: Event-driven firing (issue 14; the core's graph, ``fires_on``): fire as soon as
        #: the messages of the step have arrived on these inputs (the mid level on the
        #: state x(kP), the controller on x(kP), the set point of step k and the previous
        #: ACM update), at the phase instant at the latest with what there is then.
        self.fires_on: tuple[str, ...] = tuple(box["fires_on"])
        self.required: frozenset[str] = frozenset(box["required"])
        self.box_period = {b["name"]: float(b["period_s"]) for b in self.graph["boxes"]}
        sizes = dict(self.host.input_ports()) | dict(self.host.output_ports())
        self.preview_size = int(sizes.get("preview", wire.DEFAULT_PREVIEW_SIZE))
        self.P = float(self.host.step_period_s)
        self.control_P = float(self.host.control_period_s)
        self.labels = list(self.host.mode_labels())
        # (kind, how far its message of the step lags the step): the ACM update is the
        # previous adaptation step's (the feedback edge).
        self._fires_on_kinds: tuple[tuple[Kind, float], ...] = tuple(
            (self.inputs[p][0], self._source_period("adaptation") if p == "acm_update" else 0.0)
            for p in self.fires_on if p in self.inputs)
        #: Mid level and controller (no state file): publish right after the step, before
        #: collecting events (the planner saves its state before it publishes).
        self._publish_first = name in ("mid_level", "controller") and not self.host.persists_state()
        # This process presents its own role (user, password file, certificate).
        self.security = Security.from_json(run.get("security")).for_role(name)
        self.bus = Bus(run["vehicle"], listen=listen, connect=connect, security=self.security)
        # Commands: acknowledgements by command id (a repeated id is re-acknowledged,
        # never applied twice); re-plans wait for the main loop (the host is not
        # thread-safe) and are acknowledged after the planner firing that applied them.
        self._cmd_lock = threading.Lock()
        self._acks: dict[str, dict[str, Any] | None] = {}
        self._replans: list[tuple[dict[str, Any], str, str]] = []
        self._replan_waiting: dict[str, Any] | None = None
        self.events: list[dict[str, Any]] = []
        self.stop = threading.Event()
        self.started = threading.Event()
        self.epoch: float | None = run.get("epoch")
        self.k = 0
        self.k0 = 0
        self._resumed = False
        stale_periods = float(run.get("stale_periods", 3.0))
        min_wall = float(run.get("min_stale_wall_s", 0.1))
        self.deadline_s = {
            port: max(stale_periods * self._source_period(src), min_wall * self.speed_up)
            for port, (_, src) in self.inputs.items()
        }
        if name == "adaptation":
            for port, d in self.deadline_s.items():
                self.host.set_input_deadline(port, d)
        #: Lag beyond which the loop resynchronises instead of replaying, simulated s.
        self.resync_s = max(RESYNC_DEADLINES * max(stale_periods * self.control_P, min_wall * self.speed_up),
                            RESYNC_WALL_S * self.speed_up)
        self.resyncs = 0
        self.fired_on_arrival = 0
        self.stale: dict[str, bool] = {port: False for port in self.inputs}
        #: The message last offered to the host, by input port.
        self._offered: dict[str, Message] = {}
        self.ever: dict[str, bool] = {port: False for port in self.inputs}
        # Adaptation: queued switch commands, steps held (stale) or skipped (late),
        # times of the ACM updates sent. Controller: ACM updates received and applied.
        self._adapt_cmds: list[tuple[dict[str, Any], bool | None, bool | None]] = []
        self._adapt_acks: list[tuple[dict[str, Any], str]] = []
        self.adapt_held = 0
        self.adapt_late = 0
        self.adapt_late_ports: dict[str, int] = {}
        self.acm_update_t: list[float] = []
        self._last_acm_seq = 0.0
        self.acm_received = 0
        self.apm_errors: OrderedDict[float, float] = OrderedDict()
        # Adaptation: messages received (Zenoh's threads) for the host's pairing by time
        # (handed over by the main loop: the host is not thread-safe).
        self._timed: list[tuple[str, float, Any]] = []
        self._timed_lock = threading.Lock()
        self._arrived = threading.Event()
        #: Held by whoever fires a step or touches the host: the loop, or a bus callback
        #: firing on the arrival that completes a step's inputs.
        self._fire_lock = threading.Lock()
        # Controller: a swap commanded on the bus, and the task id of the last set point.
        self.pending_controller: str | None = None
        self.last_task_id_rx: float | None = None
        # Vehicle: latency.
        self.state_pub_wall: OrderedDict[int, float] = OrderedDict()
        self.latency_s: list[float] = []
        self.setpoints: OrderedDict[float, np.ndarray] = OrderedDict()
        self.modes: OrderedDict[float, np.ndarray] = OrderedDict()
        self.done_t: float | None = None
        #: Latency trace (``AMTC_DIST_TRACE=1``, ``bench/dist_latency.py``): per firing
        #: ``(t, deadline, woken, early, inputs gathered, stepped, published)``, perf s.
        self.trace: list[tuple[float, ...]] | None = [] if os.environ.get("AMTC_DIST_TRACE") == "1" else None
        self._t_gathered = self._t_stepped = 0.0
        self.epoch_perf = 0.0
        self.gc_trace: list[tuple[float, float, int]] = []
        if self.trace is not None:
            import gc

            def on_gc(phase: str, info: dict[str, Any], _t: list[float] = [0.0]) -> None:  # noqa: B006
                if phase == "start":
                    _t[0] = time.perf_counter()
                else:
                    self.gc_trace.append((_t[0], time.perf_counter(), int(info["generation"])))
            gc.callbacks.append(on_gc)
        self._wire_subscriptions()

    # ---------------------------------------------------------------- set-up
    def _source_period(self, src: str) -> float:
        # A process publishes once per host period: the box's, the control period for the
        # vehicle (whose box fires every plant step).
        return max(self.box_period.get(src, self.control_P), self.control_P)

    def _phase_s(self) -> float:
        """Offset of the firing instant from the step time, simulated s."""
        return self.phase * (self.control_P if self.name == "adaptation" else self.P)

    def _wire_subscriptions(self) -> None:
        b = self.bus
        b.on_drop(self._on_drop)
        b.on_refuse(self._on_refuse)
        for port, (kind, _src) in self.inputs.items():
            cb: Any = self._on_u if kind is Kind.U else None
            if port in self.fires_on:
                cb = self._on_arrival
            if self.name == "adaptation":
                cb = self._timed_callback(port, kind)
            # An input nothing waits on is read when the component gathers its inputs: no
            # Python runs as it arrives (the high level's state, the mid level's task and
            # link phase).
            b.subscribe(kind, callback=cb, size=self.preview_size if kind is Kind.PREVIEW else None,
                        lazy=cb is None and LAZY_INPUTS)
        if self.name == "vehicle":
            # The log's set point and mode, read at the vehicle's next step (the set point
            # arrives while the controller computes the command: the vehicle's process
            # stays asleep).
            b.subscribe(Kind.SETPOINT, callback=self._on_setpoint_log, lazy=LAZY_INPUTS)
            b.subscribe(Kind.MODE, callback=self._on_mode_log, lazy=LAZY_INPUTS)
            if self.has_adaptation:
                b.subscribe(Kind.ADAPT_STATUS, callback=self._on_adapt_status_log, lazy=LAZY_INPUTS)
        b.subscribe(Kind.COMMAND, callback=self._on_command)
        b.subscribe(Kind.SUPERVISOR, callback=self._on_supervisor)
        # The heartbeats (which the supervisor acts on: "done" ends the flight) reach this
        # process's access control too, so a spoofed one is refused and counted here
        # (the supervisor's process has no audit).
        b.watch(Kind.HEARTBEAT)

    def _step_inputs_arrived(self) -> bool:
        """Event-driven components: every input of ``fires_on`` has the message of the
        step about to fire (its time is the step's, or later)."""
        waits = self._fires_on_kinds
        if not waits:
            return False
        t = self.t_global() - 1e-6
        get = self.bus.get
        for kind, lag in waits:
            r = get(kind)
            if r is None or r.msg.t_s < t - lag:
                return False
        return True

    def _timed_callback(self, port: str, kind: Kind) -> Any:
        def on_msg(_key: str, msg: Message) -> None:
            v = np.asarray(wire.mode_from_wire(msg.values)) if kind is Kind.MODE else msg.values
            with self._timed_lock:
                self._timed.append((port, msg.t_s, v))
        return on_msg

    def _feed_timed(self) -> None:
        """Adaptation, main loop: hand the messages received to the host's pairing."""
        with self._timed_lock:
            batch, self._timed = self._timed, []
        for port, t_s, v in batch:
            self.host.offer_timed_input(port, t_s, np.ascontiguousarray(v, dtype=float))

    @property
    def t_offset(self) -> float:
        """Global time of the host's local time 0 (the host's clock)."""
        return float(self.host.time_offset_s)

    def _on_refuse(self, key_expr: str, reason: str, n: int) -> None:
        # Every refusal is counted (the record, the summary); the first per key is an event.
        if n == 1:
            self.event("warning", f"message refused on {key_expr}: {reason} (further ones counted)")

    def _on_drop(self, key_expr: str, reason: str, n: int) -> None:
        # The first drop on a key is an event; the rest are counted (see the summary).
        if n == 1:
            self.event("warning", f"bad message dropped on {key_expr}: {reason} (further ones counted)")

    # ---------------------------------------------------------------- time
    def now_sim(self) -> float:
        assert self.epoch is not None
        return self.speed_up * (time.time() - self.epoch)

    def t_global(self) -> float:
        return float(self.host.global_time_s)

    def event(self, kind: str, detail: str, *, t_s: float | None = None, source: str | None = None) -> None:
        t = t_s if t_s is not None else (self.now_sim() if self.epoch is not None else 0.0)
        self.events.append({"t_s": float(t), "source": source or self.name, "kind": kind, "detail": detail})

    # ---------------------------------------------------------------- callbacks
    def _on_supervisor(self, _key: str, msg: Message) -> None:
        """``start`` and ``stop``: only on the supervisor's key, where only the
        supervisor may publish (access control)."""
        c = msg.text
        cmd = c.get("cmd")
        if cmd == "start":
            epoch = float(c["epoch"])
            if not math.isfinite(epoch):
                raise ValueError("epoch not finite")
            if self.epoch is None:
                self.epoch = epoch
            self.started.set()
            return
        if cmd == "stop":
            self.stop.set()
            return
        self.bus.refuse(_key, f"{cmd!r} is not a supervisor command")

    def _on_command(self, key: str, msg: Message) -> None:
        c = msg.text
        target = c.get("target", "all")
        cmd = c.get("cmd")
        if cmd in ("start", "stop"):
            # Only the supervisor starts and stops a flight, on its own key.
            self.bus.refuse(key, f"{cmd} on the command key (only the supervisor's key carries it)")
            return
        if target == "all" or not self._handles(cmd, target):
            return
        cid = json.dumps(c.get("id"))
        with self._cmd_lock:
            if cid in self._acks:
                # A retry of a command already seen: acknowledge again, never re-apply.
                done = self._acks[cid]
                if done is not None:
                    self.bus.publish(Kind.ACK, self.now_sim() if self.epoch else 0.0, done)
                return
            self._acks[cid] = None
        if cmd in ("adapt", "plant_adapt") and self.name == "adaptation":
            on = c.get("on")
            if not isinstance(on, bool):
                self._ack(c, False, "'on' must be true or false")
                return
            with self._cmd_lock:
                self._adapt_cmds.append((c, on if cmd == "adapt" else None, on if cmd == "plant_adapt" else None))
            return  # switched and acknowledged by the main loop
        if cmd == "replan" and self.name == "high_level":
            try:
                how, mission_json = self._parse_replan(c)
            except Exception as exc:  # noqa: BLE001 — any bad body is a refusal
                self._ack(c, False, f"refused: {exc}")
                return
            with self._cmd_lock:
                self._replans.append((c, how, mission_json))
            return  # acknowledged by the main loop once the planner has applied it
        ok, detail = self._apply_command(cmd, c)
        self._ack(c, ok, detail)

    def _handles(self, cmd: Any, target: Any) -> bool:
        """Whether this process acts on (and acknowledges) a command. ``adapt`` and
        ``plant_adapt`` go to the adaptation process when the flight has one, whether
        addressed to ``adaptation`` or (as ``amtc cmd`` does) to ``controller``; in a
        flight without adaptation the controller answers them."""
        if cmd in ("adapt", "plant_adapt") and target in ("adaptation", "controller"):
            return self.name == ("adaptation" if self.has_adaptation else "controller")
        return target == self.name

    def _ack(self, c: dict[str, Any], ok: bool, detail: str) -> None:
        cmd = c.get("cmd")
        body = {"id": c.get("id"), "from": self.name, "cmd": cmd, "ok": bool(ok), "detail": detail}
        for k in ("name", "on", "how"):
            if k in c:
                body[k] = c[k]
        with self._cmd_lock:
            self._acks[json.dumps(c.get("id"))] = body
        self.bus.publish(Kind.ACK, self.now_sim() if self.epoch else 0.0, body)
        self.event("reconfig", f"command {cmd} id={c.get('id')}: {'ok' if ok else 'refused'}: {detail}")

    def _parse_replan(self, c: dict[str, Any]) -> tuple[str, str]:
        """Check a re-plan command body with the scenario model; the planner's mission
        JSON of its sections, inside the flight's geofence."""
        from pydantic import ValidationError

        from amtc.scenario import Replan

        if "sections" not in c and c.get("how") != "clear":
            raise ValueError("a replan command carries 'how' and 'sections' (see `amtc cmd replan FILE`)")
        try:
            r = Replan.model_validate({k: c[k] for k in ("how", "sections") if k in c})
        except ValidationError as exc:
            first = exc.errors()[0]
            where = ".".join(str(p) for p in first.get("loc", ()))
            raise ValueError(f"{where}: {first.get('msg')}" if where else str(first.get("msg"))) from None
        fence = json.loads(self.run["sim_config"]["mission_json"])["geofence"]
        sections = [s.model_dump(mode="json", exclude_unset=True, exclude_none=True) for s in (r.sections or [])]
        return r.how, json.dumps({"geofence": fence, "sections": sections}, allow_nan=False)

    def _start_replan(self) -> None:
        """High level, main loop, before a firing: hand one queued re-plan to the planner."""
        if self._replan_waiting is not None:
            return
        with self._cmd_lock:
            if not self._replans:
                return
            c, how, mission_json = self._replans.pop(0)
        try:
            self.host.schedule_replan(how, mission_json, float(self.host.time_s))
        except Exception as exc:  # noqa: BLE001 — the planner refused the sections
            self._ack(c, False, f"refused: {exc}")
            return
        self._replan_waiting = c

    def _finish_replan(self, new_events: list[dict[str, Any]], t: float) -> None:
        """High level, main loop, after a firing: acknowledge the re-plan it applied."""
        c = self._replan_waiting
        if c is None:
            return
        self._replan_waiting = None
        for e in new_events:
            if "replan rejected" in e["detail"]:
                self._ack(c, False, f"refused by the planner: {e['detail'].split(': ', 1)[-1]}")
                return
        applied = [e["detail"] for e in new_events if e["detail"].startswith("re-planned")]
        self._ack(c, True, f"applied at t = {t:.3f} s" + (f": {applied[0].split(': ', 1)[-1]}" if applied else ""))

    def _apply_command(self, cmd: str | None, c: dict[str, Any]) -> tuple[bool, str]:
        from amtc import _core

        if self.name == "controller" and cmd == "controller":
            want = str(c.get("name", ""))
            if want not in _core.CONTROLLERS:
                return False, f"unknown controller {want!r}; one of {', '.join(_core.CONTROLLERS)}"
            self.pending_controller = want  # handed to the host by the main loop (not thread-safe)
            return True, f"swap to {want} at the next task boundary"
        if self.name == "controller" and cmd in ("adapt", "plant_adapt"):
            what = "control" if cmd == "adapt" else "plant"
            on = c.get("on")
            if not isinstance(on, bool):
                return False, "'on' must be true or false"
            if on:
                return False, f"not supported: this flight has no adaptation mechanism (controller " \
                              f"{self.run['sim_config'].get('controller')}, or no transition with an ACM and an APM)"
            return True, f"{what} adaptation is off (this flight has no adaptation mechanism; it never runs)"
        return False, f"command {cmd!r} not understood by {self.name}"

    def _on_u(self, _key: str, msg: Message) -> None:
        assert msg.values is not None
        seq = int(wire.get(Kind.U, msg.values, "state_seq"))
        t_pub = self.state_pub_wall.pop(seq, None)  # the first command for a state counts
        if t_pub is not None:
            self.latency_s.append(time.perf_counter() - t_pub)
            if seq == self._last_state_seq:
                self._u_for_last_state = True
                self._arrived.set()

    def _on_setpoint_log(self, _key: str, msg: Message) -> None:
        self.setpoints[round(msg.t_s, 6)] = msg.values  # type: ignore[assignment]
        while len(self.setpoints) > 64:
            self.setpoints.popitem(last=False)

    def _on_mode_log(self, _key: str, msg: Message) -> None:
        self.modes[round(msg.t_s, 6)] = msg.values  # type: ignore[assignment]
        while len(self.modes) > 64:
            self.modes.popitem(last=False)

    def _on_adapt_status_log(self, _key: str, msg: Message) -> None:
        self.apm_errors[round(msg.t_s, 6)] = wire.adapt_status_from_wire(msg.values)[0]
        while len(self.apm_errors) > 64:
            self.apm_errors.popitem(last=False)

    # ---------------------------------------------------------------- inputs
    def _gather_inputs(self, t: float) -> bool:
        """Set the host's inputs from the bus at global time ``t``; False if the
        component cannot step yet (a required input never arrived)."""
        ready = True
        for port, (kind, src) in self.inputs.items():
            r = self.bus.get(kind)
            fresh = r is not None and (t - r.msg.t_s) <= self.deadline_s[port]
            if r is None and self.k0 == 0 and t <= self.deadline_s[port]:
                # First start: the bridge holds the in-process start values (x0, u0)
                # until the first message; a restart has no such grace.
                fresh = True
            if r is not None:
                if not self.ever[port]:
                    self.ever[port] = True
                vals = r.msg.values
                assert vals is not None
                if kind is Kind.SETPOINT:
                    self.last_task_id_rx = wire.get(kind, vals, "task_id")
                    vals = vals[wire.span(kind, "x_d")]
                elif kind is Kind.U:
                    vals = vals[wire.span(kind, "u")]
                elif kind is Kind.ACM_UPDATE and wire.get(kind, vals, "seq") >= 1.0 \
                        and wire.get(kind, vals, "seq") != self._last_acm_seq:
                    self._last_acm_seq = wire.get(kind, vals, "seq")
                    self.acm_received += 1
                if (fresh or self.name != "controller" or port != "setpoint") and r.msg is not self._offered.get(port):
                    # Range-checked in the core; an implausible one is dropped, counted, logged.
                    # (The bridge holds an input until it is set again: a message already
                    # offered is not offered again.)
                    self.host.offer_input(port, np.ascontiguousarray(vals, dtype=float))
                    self._offered[port] = r.msg
            if not fresh and not self.stale[port]:
                self.stale[port] = True
                age = "never received" if r is None else f"age {t - r.msg.t_s:.3f} s"
                self.event("fault", f"input {port} from {src} stale ({age}); {self._fallback(port)}", t_s=t)
            elif fresh and self.stale[port]:
                self.stale[port] = False
                self.event("info", f"input {port} from {src} fresh again", t_s=t)
            if r is None and self._required(port):
                ready = False
        if self.name == "controller":
            self._controller_fallback(t)
        if self.stale.get("state") and self.ever.get("state") and self.name != "vehicle":
            # The vehicle's state stopped (its process paused or the link is down): hold
            # — do not advance along the path or integrate on an old state; resume where
            # this stopped when the state is fresh again (the vehicle link flies its own
            # failsafe meanwhile).
            return False
        return ready

    def _required(self, port: str) -> bool:
        return port in self.required

    def _fallback(self, port: str) -> str:
        if self.name == "controller" and port == "setpoint":
            return "braking to a hover hold (the vehicle link's braking path)"
        if self.name == "vehicle":
            return "holding the last command until the link failsafe takes over"
        if self.name == "controller" and port == "acm_update":
            return "no ACM updates; flying the last ACM"
        if self.name == "adaptation":
            return "holding: no learning, no ACM updates (the controller flies its last ACM)"
        return "keeping the last value"

    def _controller_fallback(self, t: float) -> None:
        # The braking hold is the core's (ComponentHost.setpoint_stale); its start is an event.
        self.host.setpoint_stale(bool(self.stale["setpoint"]))
        self._collect_host_events()

    # ---------------------------------------------------------------- outputs
    def _seq_offset(self, kind: Kind, body: np.ndarray) -> np.ndarray:
        seq = wire.span(kind, "seq").start
        if self.incarnation and body[seq] >= 1.0:
            body = body.copy()
            body[seq] += self.incarnation * INCARNATION_SEQ_STRIDE
        return body

    def _publish_outputs(self, t: float) -> None:
        h, b = self.host, self.bus
        if self.name == "high_level":
            b.publish(Kind.TASK, t, self._seq_offset(Kind.TASK, np.asarray(h.output("task"))))
            if h.mission_done() and self.done_t is None:
                self.done_t = t
                self.event("info", "mission done: no task left", t_s=t)
        elif self.name == "mid_level":
            task_id = float(h.output("task_id")[0])
            sp = wire.build_list(Kind.SETPOINT, x_d=h.output("setpoint"), task_id=task_id)
            if self.k0 > 0 and not self._resumed and task_id >= 0:
                self._resumed = True
                self.event("reconfig", f"resumed task {int(task_id)} from the actual state; the progress "
                           "along its path before the restart is lost", t_s=t)
            b.publish(Kind.SETPOINT, t, sp)
            b.publish(Kind.TASK_STATUS, t, self._seq_offset(Kind.TASK_STATUS, np.asarray(h.output("task_status"))))
            if self.has_adaptation:
                b.publish(Kind.PREVIEW, t, np.asarray(h.output("preview")), size=self.preview_size)
        elif self.name == "controller":
            r = self.bus.get(Kind.STATE)
            state_seq = float(r.msg.seq) if r is not None else 0.0
            b.publish(Kind.U, t, wire.build_list(Kind.U, u=h.output("u"), state_seq=state_seq))
            b.publish(Kind.MODE, t, wire.mode_to_wire(h.output("mode")))

    def _vehicle_step(self, t: float) -> bool:
        # One control period with its log row: the flight monitor of the core, as in process.
        h = self.host
        key = round(t, 6)
        for kind in (Kind.SETPOINT, Kind.MODE, Kind.ADAPT_STATUS):
            self.bus.poll(kind)  # the lazy log subscriptions
        sp = self.setpoints.get(key)
        if sp is None:
            r = self.bus.get(Kind.SETPOINT)
            sp = r.msg.values if r is not None else wire.build(Kind.SETPOINT, x_d=np.asarray(h.true_state()), task_id=-1.0)
        md = self.modes.get(key)
        if md is None:
            r = self.bus.get(Kind.MODE)
            md = r.msg.values if r is not None else wire.build(Kind.MODE)
        assert sp is not None and md is not None
        apm_error = self.apm_errors.get(key, math.nan)
        # The link's own failsafe (core): the newest command's age, the transport's floor.
        ru = self.bus.get(Kind.U)
        h.vehicle_command_age(t - (ru.msg.t_s if ru is not None else self.t_offset), self.deadline_s["u"])
        ok = bool(h.vehicle_step(list(sp[wire.span(Kind.SETPOINT, "x_d")]), wire.get(Kind.SETPOINT, sp, "task_id"),
                                 wire.mode_from_wire(md), apm_error))
        self._u_for_last_state = False
        # The link failsafe's phase (the trajectory generator's `link` input), before the
        # state the mid level fires on.
        self.bus.publish(Kind.LINK, t + self.P, np.asarray(h.output("link")))
        # The latency runs from the start of the state's publication (a put may deliver to
        # its receivers before it returns: Zenoh's low-latency transport writes in the call).
        t_pub = time.perf_counter()
        seq = self.bus.publish(Kind.STATE, t + self.P, np.asarray(h.output("state")))
        self._last_state_seq = seq
        self.state_pub_wall[seq] = t_pub
        if self.has_adaptation:
            # x((k+1)P) and the input applied over the last plant step (u(k) after any
            # rate limit), stamped with the step they are the adaptation's inputs of
            # (after the state: the state is on the way to the command, this is not).
            self.bus.publish(Kind.APPLIED_U, t + self.P, np.asarray(h.output("applied_u")))
        while len(self.state_pub_wall) > 256:
            self.state_pub_wall.popitem(last=False)
        return ok

    _last_state_seq = -1

    # ---------------------------------------------------------------- main loop
    def heartbeat(self) -> None:
        counts = self.host.counts() or (0, 0, 0, 0)
        done = 1.0 if self.done_t is not None else 0.0
        faulted = 1.0 if self.host.fault() is not None else 0.0
        t = self.t_global() if self.epoch is not None else 0.0
        ht = self.done_t if self.done_t is not None else t
        total, succeeded, failed, preempted = map(float, counts)
        body = wire.build(Kind.HEARTBEAT, incarnation=float(self.incarnation), t_s=t, done=done, faulted=faulted,
                          dropped=float(self.bus.drops.total), total=total, succeeded=succeeded, failed=failed,
                          preempted=preempted, peers=float(self.bus.peers()))
        self.bus.publish(Kind.HEARTBEAT, ht, body, component=self.name)

    def loop(self, *, wall_limit_s: float) -> None:
        wall_end = time.time() + wall_limit_s
        # Before the start command: heartbeat (with peer count readiness) only.
        while not self.started.is_set() and self.epoch is None and not self.stop.is_set():
            if time.time() > wall_end:
                return
            self._heartbeat_if_due(time.perf_counter())
            time.sleep(0.02)
        if self.epoch is None:
            return  # stopped before the start

        # A (re)started process joins at the next step instant.
        self.epoch_perf = self.epoch - time.time() + time.perf_counter()
        now = self.now_sim()
        phase_s = self._phase_s()
        self.k = max(0, math.ceil((now - phase_s) / self.P - 1e-9))
        self.host.join(self.k * self.P)
        self.k0 = self.k
        if self.k > 0:
            self.event("info", f"joined at t = {self.t_offset:.3f} s (incarnation {self.incarnation})")
        self._resume_state()
        self._freeze_gc()
        while not self.stop.is_set():
            if time.time() > wall_end:
                self.event("fault", "wall-clock limit reached; stopping")
                break
            idle_s = 0.0
            with self._fire_lock:
                # (Held while the loop touches the host: a bus callback fires a step only
                # while the loop is waiting for it, `_armed`.)
                self._armed = False
                if self._callback_error is not None:
                    raise self._callback_error
                if self._callback_fired:
                    # A callback fired the step (and did the housekeeping after it).
                    self._callback_fired = False
                    if self._callback_stopped:
                        break
                    if not HOUSEKEEP_IN_CALLBACK:
                        self._housekeeping()
                    continue
                fire_sim = self.k * self.P + phase_s
                wait = fire_sim / self.speed_up + self.epoch - time.time()
                if wait > 0:
                    self._arrived.clear()
                    if self._step_inputs_arrived():
                        self.fired_on_arrival += 1
                    else:
                        if self._hk_pending:
                            # The vehicle's housekeeping waits for the command computed from
                            # the state it has just published (or half a period): it is not
                            # done while that command is on its way.
                            now = time.perf_counter()
                            if self._u_for_last_state or now >= self._hk_at:
                                self._hk_pending = False
                                self._housekeeping()
                                continue
                            wait = min(wait, self._hk_at - now)
                        # Woken (or fired) by the subscriber callback of an input the
                        # firing waits for.
                        self._armed = bool(self.fires_on) and FIRE_IN_CALLBACK
                        idle_s = min(wait, HEARTBEAT_WALL_S)
                elif -wait * self.speed_up > self.resync_s:
                    self._resync(-wait * self.speed_up, phase_s)
                    continue
                if idle_s == 0.0:
                    if not self._fire(fire_sim, wait > 0):
                        break
                    if self.name == "vehicle":
                        if self._hk_pending:
                            self._housekeeping()  # behind its schedule: no wait to do it in
                        self._hk_pending = True
                        self._hk_at = time.perf_counter() + 0.5 * self.P / self.speed_up
                    else:
                        # Right after a firing: the time until the next step's inputs is idle.
                        self._housekeeping()
                    continue
            if self.fires_on or self._hk_pending:
                self._arrived.wait(idle_s)
            else:
                time.sleep(idle_s)
        with self._fire_lock:
            self._armed = False  # no callback fires once the loop has ended (the record, the close)

    def _fire(self, fire_sim: float, early: bool) -> bool:
        """One firing of step ``k`` (inputs, step, outputs; the loop's or, on the arrival
        that completes its inputs, a bus callback's, holding ``_fire_lock``); False when
        the component stopped."""
        tr = self.trace
        t_wake = time.perf_counter() if tr is not None else 0.0
        t = self.t_global()
        if self.name == "adaptation":
            if not self._adaptation_fire(t, fire_sim):
                self._heartbeat_if_due(time.perf_counter(), force=True)
                return False
        elif self._gather_inputs(t):
            self._maybe_swap_controller(t)
            if self.name == "high_level":
                self._start_replan()
            if tr is not None:
                self._t_gathered = time.perf_counter()
            ok = self._vehicle_step(t) if self.name == "vehicle" else self.host.step()
            if tr is not None:
                self._t_stepped = time.perf_counter()
            if ok and self._publish_first:
                # On the way from a state to its command: the outputs go out first.
                self._publish_outputs(t)
            n_ev = len(self.events)
            self._collect_host_events()
            if self.name == "high_level":
                self._finish_replan(self.events[n_ev:], t)
            if not ok:
                self.event("fault", f"component stopped: {self.host.fault()}", t_s=t)
                self._heartbeat_if_due(time.perf_counter(), force=True)
                return False
            self._save_state()
            if self.name != "vehicle" and not self._publish_first:
                self._publish_outputs(t)  # after the state file (the planner's resume)
            if tr is not None:
                tr.append((t, self.epoch_perf + fire_sim / self.speed_up, t_wake, float(early), self._t_gathered,
                           self._t_stepped, time.perf_counter()))
        else:
            # Not ready: keep the local clock in step with the global one.
            self.host.skip_steps(1)
        self.k += 1
        return True

    def _on_arrival(self, _key: str, _msg: Message) -> None:
        """An input a firing waits for has arrived (a Zenoh thread): fire the step here
        when this completes its inputs and the loop is waiting for them (no hand-off to
        the loop's thread), else wake the loop."""
        if self._armed and self._fire_lock.acquire(blocking=False):
            try:
                if self._armed and self._step_inputs_arrived():
                    self._armed = False
                    self.fired_on_arrival += 1
                    self._callback_fired = True
                    self._callback_stopped = not self._fire(self.k * self.P + self._phase_s(), True)
                    if not self._callback_stopped and HOUSEKEEP_IN_CALLBACK:
                        # The idle time after a firing, here too: the loop's thread is not
                        # woken while the command is on its way (it wakes at the step's
                        # instant, finds the step fired and waits for the next).
                        self._housekeeping()
                        return
            except BaseException as exc:  # noqa: BLE001 — re-raised by the loop (a crash, as there)
                self._callback_error = exc
            finally:
                self._fire_lock.release()
        self._arrived.set()

    _armed = False
    _callback_fired = False
    _callback_stopped = False
    _callback_error: BaseException | None = None

    _last_hb = 0.0
    _hk_pending = False
    _hk_at = 0.0
    _u_for_last_state = False

    def _housekeeping(self) -> None:
        """Heartbeat, checkpoint record and the garbage collector, between firings (off
        the path from a state to its command; see ``docs/distributed.md``, Latency)."""
        self._heartbeat_if_due(time.perf_counter())
        c0, c1, c2 = gc.get_count()
        if c0 >= GC_GEN0_ALLOCATIONS:
            gc.collect(2 if c2 >= 10 else 1 if c1 >= 10 else 0)

    def _freeze_gc(self) -> None:
        """After start-up: everything built so far (modules, the host, the session) is
        moved out of the collector's generations (``gc.freeze``) and automatic collection
        is off; the loop collects the young generations itself between firings
        (:meth:`_housekeeping`), so no collection lands on a message's way."""
        gc.collect()
        gc.freeze()
        gc.disable()

    def _resync(self, lag_s: float, phase_s: float) -> None:
        """The process was stopped (SIGSTOP) or stalled ``lag_s`` simulated seconds: skip
        to the current step without replaying the missed ones (the host's global clock
        moves on, its local one stays: the component resumes where it stopped)."""
        k_now = max(self.k, math.ceil((self.now_sim() - phase_s) / self.P - 1e-9))
        n = k_now - self.k
        t_from = self.t_global()
        self.host.skip_steps(n)
        self.k = k_now
        self.resyncs += 1
        self.event("warning", f"resynchronised after a pause of {lag_s:.2f} s (simulated): {n} steps from "
                   f"t = {t_from:.3f} s skipped, not replayed", t_s=t_from)
    # ---------------------------------------------------------------- state files
    def _state_path(self) -> Path | None:
        """This component's state file in the run directory (the core's format and policy,
        ``amtc_core::flight::persist``), or None for a component that keeps none."""
        return self.out_dir / _core.state_file_name(self.name) if self.host.persists_state() else None

    def _resume_state(self) -> None:
        """A restarted process resumes from its state file, if one exists."""
        path = self._state_path()
        if path is None or self.incarnation == 0 or not path.exists():
            return
        try:
            self.host.resume_from(str(path), self.t_offset)
        except ValueError as exc:  # a typed ConfigError naming file, field and value
            self.event("warning", f"state file not resumed, starting afresh: {exc}", t_s=self.t_offset)
        self._collect_host_events()
        self.acm_resumed = self.host.acm_consequents()

    def _save_state(self) -> None:
        path = self._state_path()
        if path is None:
            return
        try:
            self.host.save_state_if_due(str(path), self.t_offset)
        except ValueError as exc:
            if not self._state_error:
                self._state_error = True
                self.event("warning", f"state file not written (further failures not logged): {exc}")

    _state_error = False
    acm_resumed: dict[str, list[float]] | None = None
    acm_first_sent: dict[str, list[float]] | None = None

    # ---------------------------------------------------------------- adaptation
    def _adaptation_inputs(self, t: float) -> tuple[str, str | None]:
        """The adaptation's inputs for step ``t``, paired by time in the host: ``ready``
        (set) when every one is this step's message (the lock-step graph's values), else
        ``late`` (some are older but fresh), ``stale`` or ``missing``, and the port."""
        self._feed_timed()
        status, port = self.host.pair_inputs(t, self.k0 == 0)
        return status, port

    def _adaptation_fire(self, t: float, fire_sim: float) -> bool:
        """One firing of the adaptation at step time ``t``: wait (up to
        :data:`ADAPT_WAIT_PERIODS`) for this step's inputs, then step and publish; with
        late or stale inputs hold (forget the last sample, send nothing). Also applies
        the switches due (scenario, commands). False when the host faulted."""
        limit = self.epoch + (fire_sim + ADAPT_WAIT_PERIODS * self.control_P) / self.speed_up  # type: ignore[operator]
        while True:
            status, late_port = self._adaptation_inputs(t)
            if status == "ready" or time.time() >= limit or self.stop.is_set():
                break
            time.sleep(0.0003)
        # Freshness events per port (an input older than its deadline is stale).
        for port, (kind, src) in self.inputs.items():
            r = self.bus.get(kind)
            fresh = (r is not None and (t - r.msg.t_s) <= self.deadline_s[port]) or \
                    (r is None and self.k0 == 0 and t <= self.deadline_s[port])
            if not fresh and not self.stale[port]:
                self.stale[port] = True
                age = "never received" if r is None else f"age {t - r.msg.t_s:.3f} s"
                self.event("fault", f"input {port} from {src} stale ({age}); {self._fallback(port)}", t_s=t)
            elif fresh and self.stale[port]:
                self.stale[port] = False
                self.event("info", f"input {port} from {src} fresh again", t_s=t)
        local = float(self.host.time_s)
        with self._cmd_lock:
            cmds, self._adapt_cmds = self._adapt_cmds, []
        for c, control, plant in cmds:
            self.host.schedule_adaptation_switch(control, plant, local)
            self._adapt_acks.append((c, "control" if control is not None else "plant"))
        if status != "ready":
            # Hold: no step (a gap: the next firing learns no plant sample from it).
            self.host.skip_steps(1)
            if status == "late":
                self.adapt_late += 1
                lp = late_port or "?"
                self.adapt_late_ports[lp] = self.adapt_late_ports.get(lp, 0) + 1
            else:
                self.adapt_held += 1
            for c, what in self._adapt_acks:
                on = c.get("on")
                self._ack(c, True, f"{what} adaptation {'on' if on else 'off'} from the adaptation's next firing "
                          f"(holding now: inputs {status})")
            self._adapt_acks = []
            return True
        ok = self.host.step()
        self._collect_host_events()
        if not ok:
            self.event("fault", f"component stopped: {self.host.fault()}", t_s=t)
            return False
        self._save_state()
        acm = self._seq_offset(Kind.ACM_UPDATE, np.asarray(self.host.output("acm_update"), dtype=float))
        seq = wire.get(Kind.ACM_UPDATE, acm, "seq")
        if seq >= 1.0 and seq != self._last_acm_seq:
            self._last_acm_seq = seq
            self.acm_update_t.append(t)
            if self.k0 > 0 and self.acm_first_sent is None:
                self.acm_first_sent = self.host.acm_consequents()
        self.bus.publish(Kind.ACM_UPDATE, t, acm)
        self.bus.publish(Kind.ADAPT_STATUS, t, wire.adapt_status_to_wire(self.host.output("status")))
        st = self.host.adaptation_counts() or {}
        for c, what in self._adapt_acks:
            on = bool(c.get("on"))
            now_on = bool(st.get(what))
            if now_on == on:
                self._ack(c, True, f"{what} adaptation {'on' if on else 'off'} at t = {t:.3f} s")
            else:
                self._ack(c, False, f"{what} adaptation still {'on' if now_on else 'off'} after the switch")
        self._adapt_acks = []
        return True

    def _heartbeat_if_due(self, now: float, *, force: bool = False) -> None:
        if force or now - self._last_hb >= HEARTBEAT_WALL_S:
            self._last_hb = now
            self.heartbeat()
            if self.epoch is not None:
                if self.name == "vehicle":
                    self._append_log()
                self._record_if_due(now)

    def _maybe_swap_controller(self, t: float) -> None:
        # A pending swap happens at the task boundary (the core's flight monitor).
        if self.name != "controller":
            return
        want, self.pending_controller = self.pending_controller, None
        if want is not None:
            self.host.request_controller_swap(want)
        if self.last_task_id_rx is not None:
            self.host.note_task_id(self.last_task_id_rx)
            self._collect_host_events()

    def _collect_host_events(self) -> None:
        for t_local, source, kind, msg in self.host.events():
            self.events.append({"t_s": self.t_offset + float(t_local), "source": source if source != "host" else self.name,
                                "kind": kind.lower(), "detail": msg})

    def finish(self) -> None:
        """Write this process's record (events, drops, log) and close the session."""
        self._collect_host_events()
        self.write_record(final=True)
        self.bus.close()

    _last_record = 0.0
    _log_rows_written = 0

    def _append_log(self) -> None:
        """The vehicle's log rows since the last append, to ``<name>-<incarnation>-log.f64``
        (a killed vehicle leaves its log up to its last heartbeat: 0.1 s of wall time)."""
        self.out_dir.mkdir(parents=True, exist_ok=True)
        new = np.asarray(self.host.log_rows(self._log_rows_written), dtype="<f8")
        if len(new):
            with open(self.out_dir / f"{self.name}-{self.incarnation}-log.f64", "ab") as f:
                f.write(new.tobytes())
            self._log_rows_written += len(new)

    def _record_if_due(self, now: float) -> None:
        # A process killed outright leaves its last checkpoint (events and counts up to
        # about a second before), not nothing; the vehicle appends its new log rows.
        if now - self._last_record >= RECORD_WALL_S:
            self._last_record = now
            self._collect_host_events()
            self.write_record(final=False)

    def write_record(self, *, final: bool) -> None:
        """Write this process's record ``<name>-<incarnation>.json`` (atomically)."""
        self.out_dir.mkdir(parents=True, exist_ok=True)
        stem = f"{self.name}-{self.incarnation}"
        rec: dict[str, Any] = {
            "component": self.name,
            "incarnation": self.incarnation,
            "events": self.events,
            "dropped_by_key": self.bus.drops.by_key,
            "dropped_by_reason": self.bus.drops.by_reason,
            "refused_total": self.bus.refused.total,
            "refused_by_key": self.bus.refused.by_key,
            "implausible_by_port": dict(self.host.implausible_counts()),
            # A breach's action that ended the mission is the flight's reason (the core's).
            "fault": self.host.fault() or self.host.end_reason(),
            "done_t_s": self.done_t,
            "resyncs": self.resyncs,
            "fired_on_arrival": self.fired_on_arrival,
            "cpus": usable_cpus(),
        }
        if self.name == "high_level":
            c = self.host.counts()
            rec["counts"] = dict(zip(("total", "succeeded", "failed", "preempted"), c)) if c else None
            rec["mission_done"] = bool(self.host.mission_done())
        if self.name == "adaptation":
            rec["adaptation"] = self.host.adaptation_counts()
            rec["acm_update_t_s"] = self.acm_update_t
            rec["steps_held"] = self.adapt_held
            rec["steps_late"] = self.adapt_late
            rec["steps_late_by_input"] = self.adapt_late_ports
            rec["acm"] = self.host.acm_consequents()
            rec["acm_resumed"] = self.acm_resumed
            rec["acm_first_sent"] = self.acm_first_sent
        if self.name == "controller":
            rec["acm_updates_received"] = self.acm_received
        if self.name == "vehicle":
            rec["geofence_violated"] = bool(self.host.geofence_violated())
            rec["latency_s"] = self.latency_s
            self._append_log()
            if final:
                np.save(self.out_dir / f"{stem}-log.npy", np.asarray(self.host.log()))
        if final and self.trace is not None:
            rec["trace"] = {"firings": self.trace, "tx": self.bus.trace_tx, "rx": self.bus.trace_rx,
                            "gc": self.gc_trace}
        rec["final"] = final
        tmp = self.out_dir / f"{stem}.json.tmp"
        tmp.write_text(json.dumps(rec, allow_nan=False, default=_json_default), encoding="utf-8")
        os.replace(tmp, self.out_dir / f"{stem}.json")


def _json_default(o: Any) -> Any:
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    raise TypeError(type(o).__name__)


def run_component(name: str, config_path: str | Path, *, listen: list[str] | None = None,
                  connect: list[str] | None = None, incarnation: int = 0, pin_cpu: bool = False) -> int:
    """Run component ``name`` of the run file ``config_path`` until the supervisor's stop
    command (or the run's wall-clock limit). Endpoints default to the run file's.
    ``pin_cpu``: run on the CPU the run file's plan gives this component (the processes
    the supervisor starts on its own machine; not a component started by hand, perhaps
    on another machine, nor a caller's own process).

    Returns
    -------
    int
        Exit code: 0 after a stop, 1 if the component faulted.
    """
    run = load_run_config(config_path)
    cpu = (run.get("cpus") or {}).get(name) if pin_cpu else None
    if cpu is not None and hasattr(os, "sched_setaffinity"):
        # Before any thread starts (Zenoh's, the audit's): they inherit it.
        with contextlib.suppress(OSError, ValueError):  # a CPU gone since the plan: unpinned
            os.sched_setaffinity(0, {int(cpu)})
    eps = run["endpoints"]
    listen = listen if listen is not None else [eps[name]]
    connect = connect if connect is not None else [v for k, v in eps.items() if k != name]
    holder: list[ComponentProcess] = []
    if (run.get("security") or {}).get("acl") is not None:
        from amtc.distributed.bus import AclAudit

        def refused(key_expr: str, who: str) -> None:
            if holder:
                holder[0].bus.refuse(key_expr, f"access control: the sender ({who}) may not publish here")
        AclAudit(refused, run["security"]["acl"]).start()
    proc = ComponentProcess(name, run, listen=listen, connect=connect, incarnation=incarnation)
    holder.append(proc)
    signal.signal(signal.SIGTERM, lambda *_: proc.stop.set())
    try:
        proc.loop(wall_limit_s=float(run.get("wall_limit_s", 600.0)))
    finally:
        proc.finish()
    return 1 if proc.host.fault() is not None else 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m amtc.distributed.component", description=__doc__.split("\n")[0])
    p.add_argument("name", choices=COMPONENT_NAMES)
    p.add_argument("--config", required=True, help="run file written by the supervisor")
    p.add_argument("--listen", action="append", default=None, help="tcp/127.0.0.1:PORT (repeatable)")
    p.add_argument("--connect", action="append", default=None, help="tcp/127.0.0.1:PORT (repeatable)")
    p.add_argument("--incarnation", type=int, default=0, help="restart count (offsets message sequence numbers)")
    a = p.parse_args(argv)
    # The supervisor's own processes (this entry point): on the CPUs of its plan.
    return run_component(a.name, a.config, listen=a.listen, connect=a.connect, incarnation=a.incarnation,
                         pin_cpu=True)


if __name__ == "__main__":
    sys.exit(main())
