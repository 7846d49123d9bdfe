"""Distributed flights (SPEC §1 (b), §8): the component host, the wire format, and one
process per component over Zenoh on loopback.

The host is checked against the in-process graph bit for bit (four hosts wired by hand
in lock-step reproduce ``amtc.flight.fly``); the wire format against every corruption;
the distributed runs against the in-process run of the same seed, under bad messages on
every key, and with the mid level killed mid-flight. Each distributed flight of
``hover-short`` at speed-up 5 takes ~25 s of wall time; every process is bounded by the
supervisor's wall-clock limit.
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np
import pytest
from amtc import _core, flight
from amtc.distributed import Kill, command, fly_distributed, wire
from amtc.distributed.wire import Kind, WireError
from amtc.scenario import load_scenario

import zenoh  # noqa: F401 — a dependency of amtc: its absence is an error, not a skip

SPEED_UP = 5.0


@pytest.fixture(scope="module")
def short_cfg(short_design: flight.Design) -> dict[str, Any]:
    return flight.sim_config(load_scenario("hover-short"), short_design, controller="switched", seed=None)


@pytest.fixture(scope="module")
def in_process(short_design: flight.Design) -> flight.FlightResult:
    return flight.fly("hover-short", design_result=short_design, report=False)


# ------------------------------------------------------------------ component host


def test_hosts_in_lock_step_reproduce_the_in_process_flight(short_cfg: dict[str, Any],
                                                            in_process: flight.FlightResult) -> None:
    """Four hosts, their ports wired by hand in the firing order of the flight graph,
    fly the same trajectory as the one-graph simulation, bit for bit."""
    text = json.dumps(short_cfg)
    hl, mid, ct, veh = (_core.ComponentHost(text, n) for n in ("high_level", "mid_level", "controller", "vehicle"))
    assert [p for p, _ in ct.input_ports()] == ["state", "setpoint"]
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
    for f in ("log.csv", "events.csv", "summary.json"):
        assert (tmp_path / f).is_file()
    assert s["distributed"]["dropped_total"] == 0


def test_bad_messages_on_every_key_are_dropped_and_counted(tmp_path: Any, short_design: flight.Design,
                                                           in_process: flight.FlightResult) -> None:
    cmds = [command(5.0, "controller", name="hover-lqr"), command(6.0, "adapt", on=True),
            command(7.0, "replan", file="x.yaml"), command(8.0, "controller", name="no-such")]
    res = fly_distributed("hover-short", design_result=short_design, out_dir=tmp_path, speed_up=SPEED_UP,
                          inject_bad_messages=True, commands=cmds)
    s, d = res.summary, res.summary["distributed"]
    assert s["completed"], s
    assert d["messages_injected"] > 100
    every_key = {wire.key("rmax", k) for k in Kind if k is not Kind.HEARTBEAT}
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


def test_killed_mid_level_is_restarted_and_the_mission_completes(tmp_path: Any,
                                                                 short_design: flight.Design) -> None:
    res = fly_distributed("hover-short", design_result=short_design, out_dir=tmp_path, speed_up=SPEED_UP,
                          kills=[Kill("mid_level", 25.0)])
    s, ev = res.summary, res.events
    assert s["completed"], s
    assert s["distributed"]["restarts"]["mid_level"] == 1
    killed = _kinds(ev, "mid_level (pid")
    hold = _kinds(ev, "hover hold at")
    resumed = _kinds(ev, "resumed task=1")
    assert killed and hold and resumed, [e["detail"] for e in ev]
    assert killed[0]["t_s"] < hold[0]["t_s"] < resumed[0]["t_s"]
    # While the set points were stale the controller held the vehicle near where it was.
    t0, t1 = hold[0]["t_s"], resumed[0]["t_s"]
    seg = (res.log.t_s >= t0) & (res.log.t_s <= t1)
    p = res.log.x[seg, 0:3]
    assert np.max(np.linalg.norm(p - p[0], axis=1)) < 15.0
