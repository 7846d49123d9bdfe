"""Distributed flights (SPEC §1 (b), §8): the component host, the wire format, and one
process per component over Zenoh on loopback.

The host is checked against the in-process graph bit for bit (four hosts wired by hand
in lock-step reproduce ``amtc.flight.fly``); the wire format against every corruption;
the distributed runs against the in-process run of the same seed, under bad messages on
every key, with the mid level killed mid-flight, and (one authenticated TLS flight) with
``amtc cmd`` / ``amtc monitor`` from outside and refused unauthenticated peers. A short
flight with adaptation (``adapt-short``, built from ``hover-short``: through hover~fwd20 to
20 ft/s and back) runs the adaptation as a fifth process, under bad messages, with
adaptation switched off by command and the adaptation process killed and restarted. Each
distributed flight at speed-up 5 takes ~20–25 s of wall time; every process is bounded by
the supervisor's wall-clock limit.
"""

from __future__ import annotations

import json
import math
import os
import time
from typing import Any

import numpy as np
import pytest
import zenoh  # noqa: F401 — a dependency of amtc: its absence is an error, not a skip
from amtc import _core, flight
from amtc.distributed import Kill, command, fly_distributed, wire
from amtc.distributed.component import BASE_COMPONENTS
from amtc.distributed.run import cpu_plan
from amtc.distributed.wire import Kind, WireError
from amtc.scenario import load_scenario, parse_scenario
from amtc.schema import POS, STATE_NAMES

SPEED_UP = 5.0
#: The flight with adaptation compares with the in-process flight closely: see its test.
ADAPT_SPEED_UP = 1.0


@pytest.fixture(scope="module")
def short_cfg(short_design: flight.Design) -> dict[str, Any]:
    return flight.sim_config(load_scenario("hover-short"), short_design, controller="switched", seed=None)


@pytest.fixture(scope="module")
def in_process(short_design: flight.Design) -> flight.FlightResult:
    return flight.fly("hover-short", design_result=short_design, report=False)


#: ``hover-short`` with the ``amtc`` controller and a goto to 20 ft/s and back: through the
#: adapted hover~fwd20 transition twice (≈ 7.3–9.5 s and 32.3–34.5 s), ≈ 42 s of flight.
ADAPT_SHORT = """\
name: adapt-short
description: "hover-short through hover~fwd20 to 20 ft/s and back, with adaptation"
vehicle: rmax
dt_s: 0.02
duration_limit_s: 120
controller: amtc
seed: 1
start: {position_ned_ft: [0, 0, -50], heading_deg: 0, speed_ft_s: 0}
geofence: {radius_ft: 2000, min_altitude_ft: 10, max_altitude_ft: 200}
modes: default
failure_policy: continue
sections:
  - limits: {max_speed_ft_s: 25, max_accel_ft_s2: 3}
    commands:
      - hover: {duration_s: 5}
      - goto: {position_ned_ft: [400, 0, -50], speed_ft_s: 20}
      - goto_hover: {position_ned_ft: [500, 0, -50], speed_ft_s: 10, hover_s: 5}
"""
#: Adaptation off between the two passes (the in-process twin of the bus commands).
ADAPT_OFF_AT_S = 12.0


def _adapt_short(events: str = "") -> Any:
    return parse_scenario(ADAPT_SHORT + events, source_name="adapt-short")


@pytest.fixture(scope="module")
def adapt_cfg(short_design: flight.Design) -> dict[str, Any]:
    return flight.sim_config(_adapt_short(), short_design, controller="amtc", seed=None)


# ------------------------------------------------------------------ component host


def test_hosts_in_lock_step_reproduce_the_in_process_flight(short_cfg: dict[str, Any],
                                                            in_process: flight.FlightResult) -> None:
    """Four hosts, their ports wired by hand in the firing order of the flight graph,
    fly the same trajectory as the one-graph simulation, bit for bit."""
    text = json.dumps(short_cfg)
    hl, mid, ct, veh = (_core.ComponentHost(text, n) for n in ("high_level", "mid_level", "controller", "vehicle"))
    # (``acm_update`` as well, once the adaptation box exists: it holds "no update".)
    assert [p for p, _ in ct.input_ports()][:2] == ["state", "setpoint"]
    assert veh.step_period_s == pytest.approx(0.02) and veh.period_s == pytest.approx(0.002)
    xs = []
    for _ in range(len(in_process.log)):
        x = veh.output("state")
        xs.append(veh.true_state())
        hl.set_input("state", x)
        hl.set_input("task_status", mid.output("task_status"))
        hl.step()
        mid.set_input("state", x)
        mid.set_input("task", hl.output("task"))
        mid.step()
        ct.set_input("state", x)
        ct.set_input("setpoint", mid.output("setpoint"))
        ct.step()
        veh.set_input("u", ct.output("u"))
        veh.step()
        if hl.mission_done():
            break
    xs_a = np.array(xs)
    assert xs_a.shape == in_process.log.x.shape
    assert np.array_equal(xs_a, in_process.log.x)
    assert hl.counts() == (4, 4, 0, 0)


def test_five_hosts_in_lock_step_reproduce_the_flight_with_adaptation(adapt_cfg: dict[str, Any],
                                                                     short_design: flight.Design) -> None:
    """With adaptation, the fifth host (fired after the controller; its ACM update fed
    back to the controller's next firing) reproduces the in-process flight bit for bit,
    its ACM updates and APM prediction error included."""
    ref = flight.fly(_adapt_short(), design_result=short_design, report=False)
    text = json.dumps(adapt_cfg)
    hl, mid, ct, ad, veh = (_core.ComponentHost(text, n)
                            for n in ("high_level", "mid_level", "controller", "adaptation", "vehicle"))
    assert ct.components() == ["high_level", "mid_level", "controller", "adaptation", "vehicle"]
    assert ct.has_adaptation() and not _core.ComponentHost(json.dumps(
        flight.sim_config(load_scenario("hover-short"), short_design, controller="switched", seed=None)),
        "controller").has_adaptation()
    assert [p for p, _ in ad.input_ports()] == ["state", "applied_u", "preview", "mode"]
    assert dict(ad.output_ports()) == {"acm_update": wire.BODY_SIZE[wire.Kind.ACM_UPDATE], "status": 8}
    xs, apm = [], []
    for _ in range(len(ref.log)):
        x, ua = veh.output("state"), veh.output("applied_u")
        xs.append(veh.true_state())
        hl.set_input("state", x)
        hl.set_input("task_status", mid.output("task_status"))
        hl.step()
        mid.set_input("state", x)
        mid.set_input("task", hl.output("task"))
        mid.step()
        ct.set_input("state", x)
        ct.set_input("setpoint", mid.output("setpoint"))
        ct.set_input("acm_update", ad.output("acm_update"))
        ct.step()
        for port, v in (("state", x), ("applied_u", ua), ("preview", mid.output("preview")), ("mode", ct.output("mode"))):
            ad.set_input(port, v)
        ad.step()
        apm.append(ad.output("status")[0])
        veh.set_input("u", ct.output("u"))
        veh.step()
        if hl.mission_done():
            break
    assert np.array_equal(np.array(xs), ref.log.x)
    assert np.array_equal(np.array(apm), ref.log.apm_error, equal_nan=True)
    c = ad.adaptation_counts()
    assert c["acm_updates"] == ref.summary["adaptation"]["acm_updates"] > 100, c
    # A bus command switches it between firings (applied and logged at the next one).
    ad.schedule_adaptation_switch(False, None, ad.time_s)
    ad.step()
    assert ad.adaptation_counts()["control"] is False and ad.adaptation_counts()["plant"] is True
    assert any(m == "adaptation: control off, plant on" for *_, m in ad.events())


def test_host_rejects_unknown_ports_and_sizes(short_cfg: dict[str, Any]) -> None:
    from amtc.errors import ConfigError

    h = _core.ComponentHost(json.dumps(short_cfg), "controller")
    with pytest.raises(ConfigError, match="no such input"):
        h.set_input("nope", np.zeros(13))
    with pytest.raises(ConfigError, match="expected 13"):
        h.set_input("state", np.zeros(5))
    with pytest.raises(ConfigError, match="unknown component"):
        _core.ComponentHost(json.dumps(short_cfg), "adaptation_of_nothing")


# ------------------------------------------------------------------ wire format


@pytest.mark.parametrize("kind", [k for k in Kind if wire.BODY_SIZE[k] is not None])
def test_wire_round_trip_and_every_corruption_rejected(kind: Kind) -> None:
    n = wire.BODY_SIZE[kind]
    assert n is not None
    v = np.arange(n, dtype=float) * 0.5 - 1.0
    good = wire.encode(kind, 7, 1.25, v)
    assert len(good) == wire.HEADER_SIZE + 8 * n
    m = wire.decode(good, kind)
    assert (m.kind, m.seq, m.t_s) == (kind, 7, 1.25) and np.array_equal(m.values, v)
    bad = {
        "garbage": b"\x13\x37" * 20,
        "short": good[:10],
        "magic": b"XXXX" + good[4:],
        "version": good[:4] + bytes([wire.WIRE_VERSION + 1]) + good[5:],
        "kind": good[:5] + bytes([(int(kind) % 9) + 1]) + good[6:],
        "truncated": good[:-8],
        "extra": good + b"\x00" * 8,
        "nan": good[: wire.HEADER_SIZE] + np.full(n, np.nan).astype("<f8").tobytes(),
        "inf_time": wire.HEADER.pack(wire.MAGIC, wire.WIRE_VERSION, int(kind), 1, math.inf, n) + good[24:],
    }
    for what, payload in bad.items():
        with pytest.raises(WireError):
            wire.decode(payload, kind)
        assert what  # every corruption above raised


def test_wire_adaptation_kinds() -> None:
    """The preview's length is the flight's (13·(N+1)); the adaptation status carries its
    NaN fields as flags; every adaptation key is in the flight's kinds."""
    v = np.arange(13 * 6, dtype=float)
    m = wire.decode(wire.encode(Kind.PREVIEW, 1, 0.5, v, size=v.size), Kind.PREVIEW, size=v.size)
    assert np.array_equal(m.values, v)
    with pytest.raises(WireError):  # a preview of another horizon
        wire.decode(wire.encode(Kind.PREVIEW, 1, 0.5, v, size=v.size), Kind.PREVIEW, size=13 * 21)
    with pytest.raises(ValueError):
        wire.encode(Kind.PREVIEW, 1, 0.5, v[:-1], size=v.size - 1)
    st = [math.nan, 1.0, 0.0, 0.0, 5.0, 7.0, 0.0, math.nan]
    body = wire.adapt_status_to_wire(st)
    assert len(body) == wire.BODY_SIZE[Kind.ADAPT_STATUS] and all(math.isfinite(b) for b in body)
    assert np.array_equal(wire.adapt_status_from_wire(body), st, equal_nan=True)
    st[0], st[7] = 0.03, 0.4
    assert wire.adapt_status_from_wire(wire.adapt_status_to_wire(st)) == st
    assert set(wire.flight_kinds(True)) - set(wire.flight_kinds(False)) == set(wire.ADAPTATION_KINDS)
    assert wire.key("rmax", Kind.ACM_UPDATE) == "amtc/rmax/acm_update"
    assert wire.kind_of_key("rmax", "amtc/rmax/adaptation_status") is Kind.ADAPT_STATUS


def test_wire_small_bodies_are_the_numpy_encoding() -> None:
    """The struct path (bodies of up to ``SMALL_BODY`` values) writes the bytes numpy
    writes (``HEADER.pack`` + ``tobytes``), over many seeded bodies of every kind with
    magnitudes from 1e-300 to 1e300 and signed zeros, and refuses every non-finite value
    on both ends; a wrong size is refused too."""
    rng = np.random.default_rng(14)
    cases = 0
    for kind in Kind:
        n = wire.BODY_SIZE[kind]
        if n is None:
            continue
        for i in range(50):
            v = rng.normal(size=n) * 10.0 ** rng.integers(-300, 300, size=n)
            v[rng.random(n) < 0.2] = -0.0
            ref = wire.HEADER.pack(wire.MAGIC, wire.WIRE_VERSION, int(kind), i, 0.25 * i, n) + v.astype("<f8").tobytes()
            assert wire.encode(kind, i, 0.25 * i, v) == ref
            assert wire.encode(kind, i, 0.25 * i, list(v)) == ref
            v32 = rng.normal(size=n).astype(np.float32)
            assert wire.encode(kind, i, 0.25 * i, v32) == (
                wire.HEADER.pack(wire.MAGIC, wire.WIRE_VERSION, int(kind), i, 0.25 * i, n) + v32.astype("<f8").tobytes())
            m = wire.decode(ref, kind)
            assert np.array_equal(m.values, v) and np.array_equal(np.signbit(m.values), np.signbit(v))
            for bad in (math.nan, math.inf, -math.inf):
                w = v.copy()
                w[rng.integers(n)] = bad
                with pytest.raises(ValueError):
                    wire.encode(kind, 1, 0.0, w)
                with pytest.raises(WireError):
                    wire.decode(ref[: wire.HEADER_SIZE] + w.astype("<f8").tobytes(), kind)
            cases += 1
        with pytest.raises(ValueError):
            wire.encode(kind, 1, 0.0, np.zeros(n + 1))
    assert wire.build_list(Kind.SETPOINT, x_d=np.arange(13.0), task_id=3.0) == \
        list(wire.build(Kind.SETPOINT, x_d=np.arange(13.0), task_id=3.0))
    assert cases >= 500


def test_lazy_subscription_runs_nothing_until_read_then_all_in_order() -> None:
    """A lazy subscription (the inputs nothing waits on) runs no handler as messages
    arrive; reading the kind handles every message since, in order: the valid ones reach
    the handler and ``latest`` (the newest), each bad one is counted. The same stream on
    a handler subscription gives the same results."""
    from amtc.distributed.bus import Bus, endpoint, free_tcp_ports

    pa, pb, pc = free_tcp_ports(3)
    ea, eb, ec = endpoint(pa), endpoint(pb), endpoint(pc)
    pub = Bus("lz", listen=[ea], connect=[eb, ec])
    lazy = Bus("lz", listen=[eb], connect=[ea, ec])
    eager = Bus("lz", listen=[ec], connect=[ea, eb])
    try:
        seen: dict[str, list[int]] = {"lazy": [], "eager": []}
        lazy.subscribe(Kind.STATE, callback=lambda _k, m: seen["lazy"].append(m.seq), lazy=True)
        eager.subscribe(Kind.STATE, callback=lambda _k, m: seen["eager"].append(m.seq))
        time.sleep(1.0)  # the declarations reach the publisher
        key = wire.key("lz", Kind.STATE)
        bad = 0
        for i in range(1, 121):
            if i % 10 == 0:
                pub.put_raw(key, b"AMTC" + b"\x00" * 30)  # not a message
                bad += 1
            pub.publish(Kind.STATE, 0.01 * i, np.full(13, float(i)))
            # Paced, as a flight publishes (a state every 4 ms at speed-up 5): a burst of 132
            # puts under CPU load can fill a link's queue, and the bus drops there by design
            # (congestion control DROP), which is not what this test is about.
            time.sleep(0.002)
        deadline = time.time() + 5.0
        while len(seen["eager"]) < 120 and time.time() < deadline:
            time.sleep(0.01)
        assert seen["lazy"] == [] and lazy.get(Kind.STATE) is not None  # read now
        assert seen["lazy"] == seen["eager"] == list(range(1, 121))
        r = lazy.get(Kind.STATE)
        assert r is not None and r.msg.seq == 120 and np.array_equal(r.msg.values, np.full(13, 120.0))
        assert lazy.drops.by_key == eager.drops.by_key == {key: bad}
    finally:
        for b in (pub, lazy, eager):
            b.close()


def test_cpu_plan_alternates_the_path_from_a_state_to_its_command() -> None:
    every = ("high_level", "mid_level", "controller", "adaptation", "vehicle")
    # Two CPUs: vehicle and controller share the first, the mid level and everything off
    # the path the second (the order of the usable set does not matter).
    assert cpu_plan(every, [1, 0]) == {"vehicle": 0, "controller": 0, "mid_level": 1, "high_level": 1,
                                       "adaptation": 1}
    # More, but fewer than the processes: the off-path components take the others in
    # turn, never a path CPU.
    p = cpu_plan(every, [7, 3, 5, 4])
    assert (p["vehicle"], p["controller"], p["mid_level"]) == (3, 3, 4)
    assert {p["high_level"], p["adaptation"]} == {5, 7}
    four = ("high_level", "mid_level", "controller", "vehicle")
    assert cpu_plan(four, [2, 9, 4])["high_level"] == 9
    # One CPU (or none known), or one per process: no plan; the kernel places them.
    assert cpu_plan(every, [0]) == {} and cpu_plan(every, []) == {}
    assert cpu_plan(four, [0, 1, 2, 3]) == {} and cpu_plan(every, range(8)) == {}


def test_wire_text_messages_and_keys() -> None:
    msg = wire.decode(wire.encode(Kind.COMMAND, 1, 0.0, {"cmd": "adapt", "on": True}), Kind.COMMAND)
    assert msg.text == {"cmd": "adapt", "on": True}
    nan_json = wire.HEADER.pack(wire.MAGIC, 1, int(Kind.ACK), 1, 0.0, 9) + b'{"x":NaN}'
    with pytest.raises(WireError):
        wire.decode(nan_json, Kind.ACK)
    with pytest.raises(ValueError):
        wire.encode(Kind.STATE, 1, 0.0, np.full(13, np.nan))
    assert wire.key("rmax", Kind.STATE) == "amtc/rmax/state"
    assert wire.key("rmax", Kind.HEARTBEAT, "vehicle") == "amtc/rmax/heartbeat/vehicle"
    assert wire.kind_of_key("rmax", "amtc/rmax/task_status") is Kind.TASK_STATUS
    assert wire.kind_of_key("rmax", "amtc/other/state") is None


# ------------------------------------------------------------------ distributed flights


def _kinds(events: list[dict[str, Any]], needle: str) -> list[dict[str, Any]]:
    return [e for e in events if needle in e["detail"]]


def test_distributed_hover_short_matches_in_process(tmp_path: Any, short_design: flight.Design,
                                                    in_process: flight.FlightResult) -> None:
    res = fly_distributed("hover-short", design_result=short_design, out_dir=tmp_path, speed_up=SPEED_UP)
    s = res.summary
    assert s["completed"], s
    assert s["tasks"] == in_process.summary["tasks"]
    rms, ref = s["position_error_ft"]["rms"], in_process.summary["position_error_ft"]["rms"]
    assert abs(rms - ref) <= 0.25 * ref, (rms, ref)
    lat = s["distributed"]["latency_state_to_command_ms"]
    assert lat["samples"] > 0.9 * len(res.log)
    print(f"\nlatency state -> command: p50 {lat['p50']:.2f} ms, p99 {lat['p99']:.2f} ms; RMS {rms:.3f} vs {ref:.3f} ft")
    for f in ("log.csv", "log.mcap", "events.csv", "summary.json"):
        assert (tmp_path / f).is_file()
    assert s["distributed"]["dropped_total"] == 0
    # Each process ran on its CPU of the plan (docs/distributed.md, Latency).
    plan = json.loads((tmp_path / "distributed" / "run.json").read_text(encoding="utf-8"))["cpus"]
    usable = sorted(os.sched_getaffinity(0))
    assert plan == cpu_plan(BASE_COMPONENTS, usable)
    for name in BASE_COMPONENTS:
        rec = json.loads((tmp_path / "distributed" / f"{name}-0.json").read_text(encoding="utf-8"))
        assert rec["cpus"] == ([plan[name]] if plan else usable), (name, rec["cpus"])
    # One flight monitor (the core's, in both): the same columns on the same time grid,
    # and rows that agree wherever the messages were on time — to round-off over the
    # first task (a state message late by a period changes a hover's state by ~1e-17
    # only), within a few feet after the task hand-overs, whose timing the wall clock sets.
    a, b = in_process.log, res.log
    n = min(len(a), len(b))
    assert n > 0.95 * len(a)
    assert np.array_equal(a.t_s[:n], b.t_s[:n])
    first = np.flatnonzero(a.task_id[:n] != a.task_id[0])[0]
    assert first > 100
    assert np.allclose(a.x[:first], b.x[:first], rtol=0, atol=1e-6)
    assert np.allclose(a.x_d[:first], b.x_d[:first], rtol=0, atol=1e-6)
    assert np.allclose(a.u[:first], b.u[:first], rtol=0, atol=1e-9)
    assert (a.mode[:first] == b.mode[:first]).all() and (a.saturated[:n] == b.saturated[:n]).all()
    assert list(np.unique(a.task_id)) == list(np.unique(b.task_id))
    pos_gap = np.max(np.linalg.norm(a.x[:n, POS] - b.x[:n, POS], axis=1))
    assert pos_gap < 5.0, pos_gap
    # The same MCAP as an in-process flight: the state channel is the CSV's state.
    from amtc.flight.mcaplog import read_mcap_log

    state = read_mcap_log(tmp_path / "log.mcap")["/vehicle/state"]
    assert len(state) == len(res.log)
    assert np.array_equal(np.array([[m[c] for c in STATE_NAMES] for m in state]), res.log.x)


@pytest.mark.slow  # make test's time: the same ground is covered by the flight with adaptation / the fault matrix
def test_bad_messages_on_every_key_are_dropped_and_counted(tmp_path: Any, short_design: flight.Design,
                                                           in_process: flight.FlightResult) -> None:
    cmds = [command(5.0, "controller", name="hover-lqr"), command(6.0, "adapt", on=True),
            command(7.0, "replan", file="x.yaml"), command(8.0, "controller", name="no-such")]
    res = fly_distributed("hover-short", design_result=short_design, out_dir=tmp_path, speed_up=SPEED_UP,
                          inject_bad_messages=True, commands=cmds)
    s, d = res.summary, res.summary["distributed"]
    assert s["completed"], s
    assert d["messages_injected"] > 100
    every_key = {wire.key("rmax", k) for k in wire.flight_kinds(adaptation=False)}
    every_key |= {wire.key("rmax", Kind.HEARTBEAT, c) for c in ("high_level", "mid_level", "controller", "vehicle")}
    missing = every_key - {k for k, n in d["dropped_by_key"].items() if n > 0}
    assert not missing, missing
    # Commands were acknowledged: the swap accepted, adaptation and replan refused.
    acks = {a["cmd"] + ":" + str(a.get("name", "")): a for a in d["acks"]}
    by_cmd = {a["cmd"]: [] for a in d["acks"]}
    for a in d["acks"]:
        by_cmd[a["cmd"]].append(a["ok"])
    assert by_cmd.get("controller") == [True, False], d["acks"]
    assert by_cmd.get("adapt") == [False] and by_cmd.get("replan") == [False], acks
    swaps = _kinds(res.events, "controller swapped to hover-lqr")
    assert len(swaps) == 1 and swaps[0]["t_s"] == pytest.approx(20.0, abs=0.2), swaps


@pytest.mark.slow  # make test's time: the same ground is covered by the flight with adaptation / the fault matrix
def test_killed_mid_level_is_restarted_and_the_mission_completes(tmp_path: Any,
                                                                 short_design: flight.Design) -> None:
    res = fly_distributed("hover-short", design_result=short_design, out_dir=tmp_path, speed_up=SPEED_UP,
                          kills=[Kill("mid_level", 25.0)])
    s, ev = res.summary, res.events
    assert s["completed"], s
    assert s["distributed"]["restarts"]["mid_level"] == 1
    # The replacement runs on the mid level's CPU of the plan, as the first process did.
    plan = json.loads((tmp_path / "distributed" / "run.json").read_text(encoding="utf-8"))["cpus"]
    for i in (0, 1):
        rec = json.loads((tmp_path / "distributed" / f"mid_level-{i}.json").read_text(encoding="utf-8"))
        assert rec["cpus"] == ([plan["mid_level"]] if plan else sorted(os.sched_getaffinity(0))), (i, rec["cpus"])
    killed = _kinds(ev, "mid_level (pid")
    # (A stall of 0.1 s wall on a loaded machine may make an earlier, momentary hold.)
    hold = [e for e in _kinds(ev, "hover hold at") if killed and e["t_s"] >= killed[0]["t_s"]]
    resumed = _kinds(ev, "resumed task 1")
    assert killed and hold and resumed, [e["detail"] for e in ev]
    assert killed[0]["t_s"] < hold[0]["t_s"] < resumed[0]["t_s"]
    # While the set points were stale the controller braked the vehicle to a hover: it
    # moved no farther than its hold point (the stopping distance ahead) and a margin.
    t0, t1 = hold[0]["t_s"], resumed[0]["t_s"]
    seg = (res.log.t_s >= t0) & (res.log.t_s <= t1)
    p = res.log.x[seg, 0:3]
    q = np.array([float(v) for v in hold[0]["detail"].split("(")[1].split(")")[0].split(",")])
    assert np.max(np.linalg.norm(p - p[0], axis=1)) < np.linalg.norm(q - p[0]) + 15.0


def test_distributed_flight_with_adaptation(tmp_path: Any, short_design: flight.Design) -> None:
    """``adapt-short`` with the adaptation as a fifth process, bad messages on every key
    of the flight, ``adapt off`` and ``plant_adapt off`` by command between the two passes
    through hover~fwd20, and the adaptation process killed after them: flies as the
    in-process flight does (same switches as scenario events; RMS and max within 5 %, the
    APM's prediction error within 25 %); ACM updates arrive in the first pass and none is
    sent after the acknowledged switch; the restarted process starts with the commanded
    switches.

    At speed-up 1 (20 ms of wall time per control step): at 5 (4 ms) six Python processes
    on two cores miss some firings, a command reaches the vehicle a step late, and the
    flight drifts from the in-process one by timing alone (measured RMS +4 … +27 %, max
    up to 3.6×, depending on the machine's load); at 2 the replacement process's start-up
    still held the mid level late in 1 of 5 flights (the vehicle logged a set point two
    steps old: max 0.76 ft against 0.42); at 1 it matched to 0.05 % (docs/distributed.md)."""
    ref = flight.fly(_adapt_short(f"events:\n  - at_s: {ADAPT_OFF_AT_S}\n    adaptation: {{control: false, "
                                  "plant: false}\n"), design_result=short_design, report=False)
    cmds = [command(ADAPT_OFF_AT_S, "adapt", on=False), command(ADAPT_OFF_AT_S + 0.5, "plant_adapt", on=False)]
    res = fly_distributed(_adapt_short(), design_result=short_design, out_dir=tmp_path, speed_up=ADAPT_SPEED_UP,
                          commands=cmds, kills=[Kill("adaptation", 15.0)], inject_bad_messages=True)
    s, d, ad = res.summary, res.summary["distributed"], res.summary["adaptation"]
    assert s["completed"], s
    err, ref_err = s["position_error_ft"], ref.summary["position_error_ft"]
    for k in ("rms", "max"):
        assert abs(err[k] - ref_err[k]) <= 0.05 * ref_err[k], (k, err, ref_err)
    # The bound tells an adaptation that acted from one that did not: the same flight in
    # process without adaptation is outside it.
    none = flight.fly(_adapt_short(), design_result=short_design, report=False, adapt=False, plant_adapt=False)
    assert abs(none.summary["position_error_ft"]["rms"] - ref_err["rms"]) > 0.05 * ref_err["rms"]
    # ACM updates were computed, sent and applied by the controller (first pass).
    assert ad["acm_updates"] > 50 and ad["apm_updates"] > 50 and ad["acm_updates_received"] > 50, ad
    # ... from the first entry into hover~fwd20, as in process
    t_enter = float(ref.log.t_s[np.flatnonzero(ref.log.mode == "hover~fwd20")[0]])
    assert ad["acm_update_t_s"][0] == pytest.approx(t_enter, abs=0.5), (ad["acm_update_t_s"][0], t_enter)
    # No freeze, and the APM learnt as in process (its prediction error's peak).
    ref_apm = ref.summary["adaptation"]["apm_error"]["max"]
    assert ad["frozen_events"] == 0 and ad["apm_error"]["max"] <= 1.25 * ref_apm, (ad, ref_apm)
    # Both switches acknowledged by the adaptation process; no update sent after them,
    # although the vehicle went through hover~fwd20 again.
    acks = {a["cmd"]: a for a in d["acks"]}
    assert acks["adapt"]["ok"] and acks["adapt"]["from"] == "adaptation", d["acks"]
    assert acks["plant_adapt"]["ok"] and acks["plant_adapt"]["from"] == "adaptation", d["acks"]
    assert ad["last_acm_update_t_s"] < acks["adapt"]["t_s"], (ad["last_acm_update_t_s"], acks["adapt"])
    second = (res.log.t_s > 25.0) & (res.log.mode == "hover~fwd20")
    assert np.count_nonzero(second) > 50
    assert not ad["control"] and not ad["plant"]
    # The adaptation process was restarted, with the switches commanded before its death;
    # meanwhile the controller flew its last ACM.
    assert d["restarts"]["adaptation"] == 1
    joined = _kinds(res.events, "joined at")
    assert joined and joined[0]["source"] == "adaptation", [e["detail"] for e in res.events]
    assert _kinds(res.events, "input acm_update from adaptation stale")
    # The restarted process re-applies the commanded switches at its first firing; the
    # supervisor stamps "joined" by its own view of the clock, which may come a little
    # after that firing on a loaded machine, hence the one-second allowance.
    assert any(e["source"] == "adaptation" and e["detail"] == "adaptation: control off, plant off"
               and e["t_s"] >= joined[0]["t_s"] - 1.0 for e in res.events), [
        (e["t_s"], e["source"], e["detail"]) for e in res.events if e["source"] == "adaptation"]
    # Every key of the flight dropped garbage, and counted it.
    every_key = {wire.key("rmax", k) for k in wire.flight_kinds(adaptation=True)}
    every_key |= {wire.key("rmax", Kind.HEARTBEAT, c)
                  for c in ("high_level", "mid_level", "controller", "adaptation", "vehicle")}
    missing = every_key - {k for k, n in d["dropped_by_key"].items() if n > 0}
    assert not missing, missing
    lat = d["latency_state_to_command_ms"]
    print(f"\nwith adaptation: RMS {err['rms']:.3f} vs {ref_err['rms']:.3f} ft in process; latency p50 {lat['p50']:.2f} ms, "
          f"p99 {lat['p99']:.2f} ms; ACM updates {ad['acm_updates']} sent, {ad['acm_updates_received']} received, "
          f"steps late {ad['steps_late']}, held {ad['steps_held']}")


# ------------------------------------------------------------------ commands, monitor and security


REPLAN_APPEND = """\
how: append
sections:
  - limits: {max_speed_ft_s: 15, max_accel_ft_s2: 3}
    commands:
      - hover: {duration_s: 3}
"""
REPLAN_OUTSIDE = """\
how: append
sections:
  - limits: {max_speed_ft_s: 15, max_accel_ft_s2: 3}
    commands:
      - goto: {position_ned_ft: [5000, 0, -50], speed_ft_s: 10}
"""


def test_cli_commands_monitor_and_authentication_during_a_flight(tmp_path: Any, short_design: flight.Design) -> None:
    """One flight with user/password authentication and mutual TLS (hover-lqr at the
    start) and, while it flies, from outside: ``amtc cmd adapt off`` (a real process),
    ``controller switched``, two re-plans (one applied, one refused by the planner),
    ``amtc monitor --once``, and commands from peers without the password, with a wrong
    one, or with a certificate of another CA (they cannot connect: no acknowledgement)."""
    import subprocess
    import sys
    import threading
    import time
    from pathlib import Path

    from amtc.cli import app
    from amtc.distributed.bus import Security
    from amtc.distributed.client import BusClientError, Target, read_bus_file, send_command
    from typer.testing import CliRunner

    bus_file = tmp_path / "bus-rmax.json"
    out = tmp_path / "flight"
    box: dict[str, Any] = {}

    def fly() -> None:
        try:
            box["res"] = fly_distributed("hover-short", design_result=short_design, out_dir=out, speed_up=SPEED_UP,
                                         controller="hover-lqr", auth=True, tls=True, bus_file=bus_file)
        except BaseException as exc:  # noqa: BLE001 — re-raised in the test thread
            box["err"] = exc

    th = threading.Thread(target=fly, daemon=True)
    th.start()
    t_end = time.monotonic() + 90.0
    while not bus_file.is_file() and th.is_alive() and time.monotonic() < t_end:
        time.sleep(0.1)
    assert bus_file.is_file(), box
    info = read_bus_file(bus_file)
    # The bus file gives a client its role's own password file and certificate (the
    # commander's for ``amtc cmd``), never the dictionary of every password.
    assert info["security"]["cred_file"] and info["security"]["auth_file"] is None
    assert info["security"]["role"] == "commander" and info["security_by_role"]["monitor"]["role"] == "monitor"
    assert all(ep.startswith("tls/127.0.0.1:") for ep in info["endpoints"].values())
    assert (Path(info["security"]["cred_file"]).stat().st_mode & 0o077) == 0
    exe = Path(sys.executable).parent / "amtc"
    runner = CliRunner()
    (tmp_path / "append.yaml").write_text(REPLAN_APPEND)
    (tmp_path / "outside.yaml").write_text(REPLAN_OUTSIDE)
    try:
        t0 = time.monotonic()
        p = subprocess.run([str(exe), "cmd", "adapt", "off", "--bus", str(bus_file), "--json"],
                           capture_output=True, text=True, timeout=60)
        cli_s = time.monotonic() - t0
        assert p.returncode == 0, p.stderr
        ack = json.loads(p.stdout)
        assert ack["ok"] and ack["from"] == "controller" and ack["cmd"] == "adapt", ack
        r = runner.invoke(app, ["cmd", "controller", "switched", "--bus", str(bus_file)])
        assert r.exit_code == 0 and "controller: applied" in r.output, r.output
        r = runner.invoke(app, ["cmd", "adapt", "on", "--bus", str(bus_file)])
        assert r.exit_code == 1 and "not supported" in r.output, r.output
        r = runner.invoke(app, ["cmd", "replan", str(tmp_path / "append.yaml"), "--bus", str(bus_file), "--json"])
        assert r.exit_code == 0, r.output
        assert json.loads(r.output)["ok"] and "1 tasks added" in json.loads(r.output)["detail"], r.output
        r = runner.invoke(app, ["cmd", "replan", str(tmp_path / "outside.yaml"), "--bus", str(bus_file)])
        assert r.exit_code == 1 and "refused by the planner" in r.output, r.output
        r = runner.invoke(app, ["monitor", "--once", "--json", "--bus", str(bus_file)])
        assert r.exit_code == 0, r.output
        snap = json.loads(r.output)
        assert len(snap["state"]) == 13 and snap["mode"] and snap["tasks"][0] == 5, snap
        # Peers without the password, with a wrong one, or with a certificate of another
        # CA cannot even connect.
        from amtc.distributed.bus import make_test_certificates

        eps = list(info["endpoints"].values())
        good = Security.from_json(info["security"])
        bad_pw = tmp_path / "wrong.txt"
        bad_pw.write_text("amtc:not-the-password\n")
        (tmp_path / "commander-wrong.txt").write_text("commander:not-the-password\n")
        other_ca = make_test_certificates(tmp_path / "other-ca")
        for sec in (Security(tls_dir=good.tls_dir, role="commander"),
                    Security(cred_file=str(bad_pw), user="amtc", tls_dir=good.tls_dir, role="commander"),
                    Security(cred_file=str(bad_pw).replace("wrong", "commander-wrong"), user="commander",
                             tls_dir=good.tls_dir, role="commander"),
                    Security(cred_file=good.cred_file, user=good.user, tls_dir=str(other_ca))):
            t1 = time.monotonic()
            with pytest.raises(BusClientError, match="not acknowledged.*no peer reachable"):
                send_command(Target("rmax", eps, sec), {"cmd": "controller", "target": "controller",
                                                        "name": "amtc"}, timeout_s=1.5)
            assert time.monotonic() - t1 < 5.0
        print(f"\n`amtc cmd adapt off` as a process: {cli_s:.2f} s wall (start-up, connect, ack)")
    finally:
        th.join(timeout=120)
    assert not th.is_alive() and "err" not in box, box
    res = box["res"]
    s, d = res.summary, res.summary["distributed"]
    assert s["completed"], s
    assert d["security"] == {"auth": True, "tls": True, "acl": True}
    assert s["tasks"]["total"] == 5 and s["tasks"]["succeeded"] == 5, s["tasks"]
    from_cli = [a for a in d["acks"] if str(a["id"]).startswith("cli-")]
    assert [(a["cmd"], a["ok"]) for a in from_cli] == [("adapt", True), ("controller", True), ("adapt", False),
                                                       ("replan", True), ("replan", False)], from_cli
    assert not any(a.get("name") == "amtc" for a in d["acks"])  # the unauthenticated commands never arrived
    # The swap took effect at the first task boundary after its acknowledgement.
    swaps = _kinds(res.events, "controller swapped to switched")
    assert len(swaps) == 1 and swaps[0]["t_s"] > from_cli[1]["t_s"], (swaps, from_cli)
    nxt = min(e["t_s"] for e in res.events if e["detail"].startswith("task ") and e["detail"].endswith(" started") and e["t_s"] > from_cli[1]["t_s"])
    assert swaps[0]["t_s"] <= nxt + 0.1 and "task boundary" in swaps[0]["detail"], (swaps, nxt)
    print(f"acks at t = {[round(a['t_s'], 2) for a in from_cli]} s; swap at {swaps[0]['t_s']:.2f} s")
    assert not bus_file.exists()  # removed at the end of the flight


def _acl_line(thread: str, text: str) -> bytes:
    """A line of Zenoh 1.10's access-control trace as a component's audit reads it."""
    return (f"\x1b[2m2026-12-17T21:38:59.450518Z\x1b[0m \x1b[35mTRACE\x1b[0m  rx-0 ThreadId({thread}) "
            f"\x1b[2mzenoh::net::routing::interceptor::access_control\x1b[0m\x1b[2m:\x1b[0m {text}").encode()


def test_acl_audit_counts_each_refused_put_once() -> None:
    """The audit's reading of Zenoh's trace (lines in Zenoh 1.10's format, from a flight):
    a cache's block is no message; a put on a cached key is one line; an uncached put
    (a heartbeat: a declared prefix and a suffix) is one line per subject of the sender,
    a refusal only when no subject allows — the monitor's spoofed heartbeat (two lines,
    its ``any`` and ``role:monitor``) counts once, the high level's own heartbeat (refused
    by ``any``, allowed by its role) not at all."""
    from amtc.distributed.bus import AclLogParser, access_control

    acl = access_control("rmax", ["high_level", "mid_level", "controller", "vehicle"])
    mon, hl = "5b52ba2bd6cf61aa2c2a0d90e8a04e8b", "55460da8033d858fa26a5b64d1fa137d"
    subj = lambda z, cn: f"{z} on Interface(lo)+CertCommonName({cn})+Username({cn})+Transport(Tls)+{z}"  # noqa: E731
    hb, sup = "amtc/rmax/heartbeat/high_level", "amtc/rmax/supervisor"
    lines = [_acl_line("05", "ACL (ingress): caching permissions for `amtc/rmax/heartbeat` ...")]
    for act in ("Query", "Reply", "Put", "Delete", "Declare/Undeclare Subscriber"):
        for _ in range(2):
            lines.append(_acl_line("05", f"{subj(mon, 'monitor')} is unauthorized to {act} (ingress) on amtc/rmax/heartbeat"))
    spoofed = 5
    for _ in range(spoofed):
        lines += [_acl_line("11", f"{subj(mon, 'monitor')} is unauthorized to Put (ingress) on {hb}")] * 2
        lines += [_acl_line("14", f"{subj(hl, 'high_level')} is unauthorized to Put (ingress) on {hb}"),
                  _acl_line("14", f"{subj(hl, 'high_level')} is authorized to Put (ingress) on {hb}")]
        lines.append(_acl_line("11", f"Using cached result: {mon} is unauthorized to Put (ingress) on {sup}"))
    p = AclLogParser(acl)
    hits = [h for h in (p.feed(x) for x in lines) if h is not None]
    assert hits.count((hb, "monitor")) == spoofed and hits.count((sup, "monitor")) == spoofed, hits
    assert len(hits) == 2 * spoofed, hits
    assert p.allowed[hb] == {"high_level"} and "monitor" not in p.allowed[sup]


def test_commands_only_from_who_may_give_them(tmp_path: Any, short_design: flight.Design) -> None:
    """Security on by default (no option given): while ``hover-short`` flies, a peer
    holding the *monitor*'s credentials publishes ``stop`` on the supervisor's key and on
    the command key, high-level heartbeats saying "mission done" after one task, and a
    controller swap; a *commander* publishes ``stop`` on the supervisor's key and on the
    command key. All are refused (Zenoh's access control, or the component for a ``stop``
    on the command key), counted by every component and logged (the first per key); the
    flight completes every task (an accepted heartbeat would have ended it as "mission
    done" after one); the commander's ``amtc cmd`` is acknowledged."""
    import threading
    import time

    from amtc.distributed.bus import Security
    from amtc.distributed.client import Target, open_bus, read_bus_file, resolve_target, send_command

    bus_file = tmp_path / "bus-rmax.json"
    box: dict[str, Any] = {}

    def fly() -> None:
        try:
            box["res"] = fly_distributed("hover-short", design_result=short_design, out_dir=tmp_path / "flight",
                                         speed_up=SPEED_UP, bus_file=bus_file)
        except BaseException as exc:  # noqa: BLE001 — re-raised in the test thread
            box["err"] = exc

    th = threading.Thread(target=fly, daemon=True)
    th.start()
    t_end = time.monotonic() + 90.0
    while not bus_file.is_file() and th.is_alive() and time.monotonic() < t_end:
        time.sleep(0.1)
    assert bus_file.is_file(), box
    info = read_bus_file(bus_file)
    eps = list(info["endpoints"].values())
    spoofed = 5
    try:
        time.sleep(2.0)
        mon = open_bus(Target("rmax", eps, Security.from_json(info["security_by_role"]["monitor"])))
        com = open_bus(Target("rmax", eps, Security.from_json(info["security_by_role"]["commander"])))
        try:
            t_wait = time.monotonic() + 10.0
            while (mon.peers() < len(eps) or com.peers() < len(eps)) and time.monotonic() < t_wait:
                time.sleep(0.05)
            time.sleep(0.3)
            done = wire.build(Kind.HEARTBEAT, done=1.0, t_s=5.0, total=4.0, succeeded=1.0, peers=4.0)
            for i in range(spoofed):
                mon.publish(Kind.SUPERVISOR, 1.0, {"cmd": "stop", "target": "all", "id": f"m-stop-{i}"})
                mon.publish(Kind.COMMAND, 1.0, {"cmd": "stop", "target": "all", "id": f"m-cstop-{i}"})
                mon.publish(Kind.HEARTBEAT, 5.0, done, component="high_level")
                mon.publish(Kind.COMMAND, 1.0, {"cmd": "controller", "target": "controller", "name": "hover-lqr",
                                                "id": f"m-swap-{i}"})
                com.publish(Kind.SUPERVISOR, 1.0, {"cmd": "stop", "target": "all", "id": f"c-stop-{i}"})
                com.publish(Kind.COMMAND, 1.0, {"cmd": "stop", "target": "all", "id": f"c-cstop-{i}"})
                time.sleep(0.05)
        finally:
            mon.close()
            com.close()
        # The commander's own command is acknowledged (the CLI's path: the bus file's role).
        ack = send_command(resolve_target(bus_file=bus_file), {"cmd": "controller", "target": "controller",
                                                               "name": "switched"}, timeout_s=10.0)
        assert ack["ok"] and ack["from"] == "controller", ack
    finally:
        th.join(timeout=120)
    assert not th.is_alive() and "err" not in box, box
    res = box["res"]
    s, d = res.summary, res.summary["distributed"]
    assert d["security"] == {"auth": True, "tls": True, "acl": True}
    assert s["completed"] and d["end"] == "mission done", (s["reason"], d["end"])
    assert s["tasks"]["succeeded"] == s["tasks"]["total"] == 4, s["tasks"]
    # Nothing the monitor sent was acted on: no swap to hover-lqr, no early stop.
    assert not any(a.get("name") == "hover-lqr" for a in d["acks"]), d["acks"]
    assert not _kinds(res.events, "swapped to hover-lqr")
    # Every refused message counted, per key, at the components that subscribe to it.
    by = d["refused_by_key"]
    sup_key, cmd_key = wire.key("rmax", Kind.SUPERVISOR), wire.key("rmax", Kind.COMMAND)
    hb_key = wire.key("rmax", Kind.HEARTBEAT, "high_level")
    n_comp = 4
    assert by.get(sup_key, 0) >= 2 * spoofed * n_comp - 4, by  # monitor's and commander's stops
    assert by.get(cmd_key, 0) >= 3 * spoofed * n_comp - 6, by  # monitor's 2 kinds + commander's stop
    # The spoofed "mission done" heartbeats were refused (the flight flew every task, above)
    # and counted by every component, which watches the heartbeats (docs/distributed.md).
    assert by.get(hb_key, 0) >= spoofed * n_comp - 4, by
    assert d["refused_total"] == sum(by.values())
    refusals = _kinds(res.events, "message refused on")
    assert {sup_key, cmd_key, hb_key} <= {e["detail"].split()[3].rstrip(":") for e in refusals}, refusals
    assert any("access control" in e["detail"] for e in refusals), refusals
    print(f"\nrefused: {by}")
