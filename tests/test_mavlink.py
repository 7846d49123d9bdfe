"""Live MAVLink 2 telemetry, received by a pymavlink listener on 127.0.0.1 as a ground
station would (issue 15). Bounded: a 48 s flight paced at 20× (about 2.5 s)."""

from __future__ import annotations

import math
import os
import socket
import threading
import time
from typing import Any

import numpy as np
import pytest
from amtc import flight
from amtc.cli import app
from amtc.flight.mavlink import MavlinkStream
from amtc.scenario.geodetic import FT_PER_M, Home

SPEED_UP = 20.0
RATE_HZ = 10.0


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture(scope="module")
def received(short_design: flight.Design) -> dict[str, Any]:
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    port = _free_udp_port()
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, dialect="common")
    msgs: list[tuple[float, Any]] = []
    stop = threading.Event()

    def listen() -> None:
        while not stop.is_set():
            m = gcs.recv_match(blocking=True, timeout=0.2)
            if m is not None and m.get_type() != "BAD_DATA":
                msgs.append((time.monotonic(), m))

    th = threading.Thread(target=listen, daemon=True)
    th.start()
    home = Home(33.7756, -84.3963, 1000.0)
    stream = MavlinkStream(f"udpout:127.0.0.1:{port}", home, speed_up=SPEED_UP, rate_hz=RATE_HZ)
    wall0 = time.monotonic()
    try:
        res = flight.fly("hover-short", design_result=short_design, on_advance=stream.feed)
    finally:
        stream.close()
    wall = time.monotonic() - wall0
    time.sleep(0.5)
    stop.set()
    th.join(timeout=5.0)
    gcs.close()
    assert not th.is_alive()
    return {"msgs": msgs, "res": res, "home": home, "wall_s": wall, "sent": dict(stream.sent)}


def _of(received: dict[str, Any], kind: str) -> list[tuple[float, Any]]:
    return [(t, m) for t, m in received["msgs"] if m.get_type() == kind]


def test_heartbeats_at_least_1_hz_as_a_helicopter(received: dict[str, Any]) -> None:
    hb = _of(received, "HEARTBEAT")
    flight_s = received["res"].summary["flight_time_s"]
    assert len(hb) >= math.floor(flight_s), (len(hb), flight_s)
    assert all(m.type == 4 and m.get_srcSystem() == 1 for _, m in hb)  # MAV_TYPE_HELICOPTER
    wall = np.array([t for t, _ in hb])
    # At least 1 Hz on the wall clock (paced at 20x: about 20 Hz), over the whole flight.
    assert np.max(np.diff(wall)) < 1.0
    # Paced: the stream took at least the flight time over the speed-up (never faster).
    assert wall[-1] - wall[0] >= 0.9 * flight_s / SPEED_UP
    assert hb[-1][1].system_status == 3  # MAV_STATE_STANDBY after the flight
    assert len(_of(received, "SYS_STATUS")) == len(hb)
    # MAVLink 2 framing.
    assert all(m.get_msgbuf()[0] == 0xFD for _, m in hb)


def test_positions_match_the_log_within_one_message_period(received: dict[str, Any]) -> None:
    log = received["res"].log
    home: Home = received["home"]
    pos = _of(received, "LOCAL_POSITION_NED")
    expected = math.floor(log.t_s[-1] * RATE_HZ) + 1
    assert len(pos) >= 0.95 * expected, (len(pos), expected)
    period_steps = int(round(1.0 / RATE_HZ / 0.02))
    worst = 0.0
    for _, m in pos:
        k = int(round(m.time_boot_ms / 20.0))
        assert abs(log.t_s[k] * 1000.0 - m.time_boot_ms) < 0.5
        got = np.array([m.x, m.y, m.z]) * FT_PER_M
        worst = max(worst, float(np.max(np.abs(got - log.x[k, 0:3]))))
        vel = np.array([m.vx, m.vy, m.vz]) * FT_PER_M
        np.testing.assert_allclose(vel, log.x[k, 6:9], atol=1e-3)
    assert worst < 1e-3  # float32 metres: sub-millimetre
    # One message period off would not pass: the vehicle moves by more than that.
    moved = np.max(np.linalg.norm(log.x[period_steps:, 0:3] - log.x[:-period_steps, 0:3], axis=1))
    assert moved > 100 * max(worst, 1e-4)
    glob = _of(received, "GLOBAL_POSITION_INT")
    assert len(glob) == len(pos)
    for _, m in glob[:: max(1, len(glob) // 60)]:
        k = int(round(m.time_boot_ms / 20.0))
        n, e, d = home.to_ned_ft(m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3 * FT_PER_M)
        # 1e-7 deg is 1.1 cm north, 0.9 cm east; altitude in mm.
        np.testing.assert_allclose([n, e, d], log.x[k, 0:3], atol=0.06)
        assert m.relative_alt * 1e-3 * FT_PER_M == pytest.approx(-log.x[k, 2], abs=0.01)
        assert m.hdg == round(math.degrees(log.x[k, 5]) % 360.0 * 100) % 36000
    att = _of(received, "ATTITUDE")
    assert len(att) == len(pos)
    for _, m in att[::25]:
        k = int(round(m.time_boot_ms / 20.0))
        np.testing.assert_allclose([m.roll, m.pitch, m.yaw], log.x[k, 3:6], atol=1e-6)
    hud = _of(received, "VFR_HUD")
    assert len(hud) == len(pos)


def test_events_arrive_as_statustext_and_mission_current_follows_the_tasks(received: dict[str, Any]) -> None:
    texts = [m.text for _, m in _of(received, "STATUSTEXT")]
    events = [e["detail"] for e in received["res"].events]
    short = [e for e in events if len(e.encode()) <= 50]
    for e in short:
        assert e in texts
    assert any(t.startswith("task 0 hover at (0, 0, -50) ft") for t in texts)
    seqs = [m.seq for _, m in _of(received, "MISSION_CURRENT")]
    assert seqs and seqs == sorted(seqs) and set(seqs) == {0, 1, 2}  # the 3 mission commands


def test_bad_mavlink_options_exit_2(cli: Any, tmp_path: Any) -> None:
    for args, needle in [
        (["--mavlink", "udp://127.0.0.1:14550"], "--mavlink = 'udp://127.0.0.1:14550'"),
        (["--realtime"], "--realtime paces a --mavlink stream"),
        (["--mavlink", "udpout:127.0.0.1:14550", "--home", "33.7,nope,10"], "--home = '33.7,nope,10'"),
        (["--mavlink", "udpout:127.0.0.1:14550", "--distributed"], "--mavlink streams in-process flights"),
    ]:
        res = cli.invoke(app, ["fly", "hover-short", "--out", str(tmp_path / "o"), "--quiet", *args])
        assert res.exit_code == 2 and needle in res.stderr and "\n" not in res.stderr.strip(), (args, res.stderr)
    assert not (tmp_path / "o").exists()
