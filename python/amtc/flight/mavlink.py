"""Live MAVLink 2 telemetry of a flight, for a ground station (QGroundControl, Mission
Planner, MAVProxy): ``amtc fly ... --mavlink udpout:127.0.0.1:14550 [--realtime]``.

Written with ``pymavlink`` (the MAVLink project's own Python implementation: message
packing, CRC, MAVLink 2 framing and the connection strings every MAVLink tool uses).
The streamer reads the flight's log as the core produces it and sends, per sample at
``rate_hz`` of flight time: ATTITUDE (Euler angles; body rates from the Euler rates),
LOCAL_POSITION_NED (m, m/s), GLOBAL_POSITION_INT (NED → WGS-84 about ``home`` with
pymap3d), VFR_HUD (ground speed also as airspeed: the log holds no air data), and
MISSION_CURRENT (the mission command of the running task); once per second of flight
time HEARTBEAT (``MAV_TYPE_HELICOPTER``, armed, auto) and SYS_STATUS; every event as
STATUSTEXT (faults as errors, warnings and failed tasks as warnings, others info;
longer than 50 characters in chunks, MAVLink 2's ``id``/``chunk_seq``).

Pacing: each sample leaves no earlier than ``t / speed_up`` wall seconds after the start
(``--realtime``: ``speed_up`` = 1), so a ground station sees the flight as it would fly.
The flight is computed ahead in chunks; pacing never changes it (same log, bit for bit).
"""

from __future__ import annotations

import math
import os
import re
import time
from typing import Any

import numpy as np

from amtc.errors import ConfigError
from amtc.scenario.geodetic import FT_PER_M, Home
from amtc.schema import LOG_INDEX, STATE_NAMES

#: Where the stream reads the log rows (the core's one log schema).
_T = LOG_INDEX["t_s"]
_X = np.array([LOG_INDEX[n] for n in STATE_NAMES])
_THROTTLE = LOG_INDEX["u_throttle"]

__all__ = ["MavlinkStream", "check_url"]

_URL = re.compile(r"^(udpout|udpin|udp|tcp|tcpin):([A-Za-z0-9][A-Za-z0-9.-]*):(\d{1,5})$")
#: MAV_SEVERITY.
SEVERITY = {"error": 3, "warning": 4, "info": 6}
_CMD_RE = re.compile(r"\(command (\d+)\)")


def check_url(url: str) -> str:
    """A pymavlink connection string ``udpout:HOST:PORT`` (also udpin, udp, tcp, tcpin).

    Raises
    ------
    ConfigError
        Any other form (named in the message).
    """
    m = _URL.match(url)
    if not m or not 0 < int(m.group(3)) < 65536:
        raise ConfigError(f"--mavlink = {url!r}: expected udpout:HOST:PORT (or udpin/udp/tcp/tcpin), e.g. udpout:127.0.0.1:14550")
    return url


def _mavutil() -> Any:
    # MAVLink 2 framing (pymavlink reads this when it loads its dialect).
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    return mavutil


class MavlinkStream:
    """Sends a flight's telemetry as it is computed (see the module docstring).

    Parameters
    ----------
    url : str
        pymavlink connection string, e.g. ``udpout:127.0.0.1:14550``.
    home : Home
        Geodetic origin of the flight's NED frame.
    speed_up : float
        Flight seconds per wall second (1 = real time); ``inf`` sends unpaced.
    rate_hz : float
        Telemetry rate in flight time (heartbeat and SYS_STATUS at 1 Hz).
    system_id, component_id : int
        MAVLink ids of the simulated vehicle (1, 1: what a ground station expects of the
        first vehicle's autopilot).
    """

    def __init__(self, url: str, home: Home, *, speed_up: float = 1.0, rate_hz: float = 10.0,
                 system_id: int = 1, component_id: int = 1) -> None:
        check_url(url)
        if not speed_up > 0:
            raise ConfigError(f"speed-up = {speed_up}: must be positive")
        if not (0.5 <= rate_hz <= 100.0):
            raise ConfigError(f"rate_hz = {rate_hz}: must be in [0.5, 100]")
        mavutil = _mavutil()
        self._m = mavutil.mavlink
        try:
            self._conn = mavutil.mavlink_connection(url, source_system=system_id, source_component=component_id,
                                                    dialect="common", autoreconnect=True)
        except OSError as exc:
            raise ConfigError(f"--mavlink = {url!r}: cannot open ({exc.strerror or exc})") from None
        self.home = home
        self.speed_up = float(speed_up)
        self.period_s = 1.0 / rate_hz
        self._events_done = 0
        self._next_t = 0.0
        self._next_hb = 0.0
        self._wall0: float | None = None
        self._command = -1
        self._statustext_id = 0
        self.sent: dict[str, int] = {}

    # ------------------------------------------------------------------ pacing

    def _pace(self, t_s: float) -> None:
        if self._wall0 is None:
            self._wall0 = time.monotonic()
        if math.isinf(self.speed_up):
            return
        due = self._wall0 + t_s / self.speed_up
        while True:
            now = time.monotonic()
            if now >= due:
                return
            time.sleep(min(due - now, 0.2))

    def _count(self, name: str) -> None:
        self.sent[name] = self.sent.get(name, 0) + 1

    # ------------------------------------------------------------------ messages

    def _heartbeat(self, active: bool) -> None:
        m = self._m
        base = m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | m.MAV_MODE_FLAG_AUTO_ENABLED | m.MAV_MODE_FLAG_SAFETY_ARMED
        state = m.MAV_STATE_ACTIVE if active else m.MAV_STATE_STANDBY
        self._conn.mav.heartbeat_send(m.MAV_TYPE_HELICOPTER, m.MAV_AUTOPILOT_GENERIC, base, 0, state)
        self._count("HEARTBEAT")
        self._conn.mav.sys_status_send(0, 0, 0, 0, 65535, -1, -1, 0, 0, 0, 0, 0, 0)
        self._count("SYS_STATUS")

    def _sample(self, row: np.ndarray) -> None:
        """One log row (columns :data:`amtc.schema.LOG_COLUMNS`)."""
        mav = self._conn.mav
        t = float(row[_T])
        ms = int(round(t * 1000.0))
        x = row[_X]
        n, e, d, phi, theta, psi = (float(v) for v in x[0:6])
        vn, ve, vd = (float(v) for v in x[6:9])
        phid, thetad, psid = (float(v) for v in x[9:12])
        # Body rates from the 3-2-1 Euler rates (SPEC §2 logs Euler-angle derivatives).
        p = phid - psid * math.sin(theta)
        q = thetad * math.cos(phi) + psid * math.sin(phi) * math.cos(theta)
        r = -thetad * math.sin(phi) + psid * math.cos(phi) * math.cos(theta)
        mav.attitude_send(ms, phi, theta, psi, p, q, r)
        self._count("ATTITUDE")
        m_ = 1.0 / FT_PER_M
        mav.local_position_ned_send(ms, n * m_, e * m_, d * m_, vn * m_, ve * m_, vd * m_)
        self._count("LOCAL_POSITION_NED")
        lat, lon, alt_ft = self.home.to_geodetic(n, e, d)
        hdg_deg = math.degrees(psi) % 360.0
        mav.global_position_int_send(
            ms, int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt_ft * m_ * 1000.0)),
            int(round(-d * m_ * 1000.0)), int(round(vn * m_ * 100.0)), int(round(ve * m_ * 100.0)),
            int(round(vd * m_ * 100.0)), int(round(hdg_deg * 100.0)) % 36000)
        self._count("GLOBAL_POSITION_INT")
        gs = math.hypot(vn, ve) * m_
        throttle = int(round(min(max(float(row[_THROTTLE]), 0.0), 1.0) * 100.0))
        mav.vfr_hud_send(gs, gs, int(hdg_deg) % 360, throttle, alt_ft * m_, -vd * m_)
        self._count("VFR_HUD")
        if self._command >= 0:
            mav.mission_current_send(self._command)
            self._count("MISSION_CURRENT")

    def _event(self, ev: tuple[float, str, str, str]) -> None:
        _t, _source, kind, text = ev
        m = _CMD_RE.search(text)
        if m and text.endswith(" started"):
            self._command = int(m.group(1))
        from amtc.flight.mcaplog import LOG_LEVEL, event_level

        level = event_level({"kind": kind, "detail": text})
        sev = SEVERITY["error"] if level >= LOG_LEVEL["error"] else (
            SEVERITY["warning"] if level == LOG_LEVEL["warning"] else SEVERITY["info"])
        data = text.encode("utf-8")[:50 * 8]
        chunks = [data[i:i + 50] for i in range(0, len(data), 50)] or [b""]
        self._statustext_id = self._statustext_id % 65535 + 1
        for seq, c in enumerate(chunks):
            self._conn.mav.statustext_send(sev, c, id=self._statustext_id if len(chunks) > 1 else 0, chunk_seq=seq)
            self._count("STATUSTEXT")

    # ------------------------------------------------------------------ feeding

    def feed(self, sim: Any) -> None:
        """Send what the flight has computed since the last call (call after each
        ``advance_to``, before the runner takes the stretch's rows with ``take_log``: the
        simulation's log then holds exactly the new rows), paced to the wall clock."""
        rows = np.asarray(sim.log())
        events = sim.events()
        evs = events[self._events_done:]
        ei = 0
        for row in rows:
            t = float(row[_T])
            if ei < len(evs) and evs[ei][0] <= t + 1e-9:
                self._pace(t)
                while ei < len(evs) and evs[ei][0] <= t + 1e-9:
                    self._event(evs[ei])
                    ei += 1
            if t + 1e-9 >= self._next_t:
                self._pace(t)
                if t + 1e-9 >= self._next_hb:
                    self._heartbeat(True)
                    self._next_hb += 1.0
                self._sample(row)
                self._next_t += self.period_s
        for ev in evs[ei:]:
            self._event(ev)
        self._events_done = len(events)

    def close(self) -> None:
        """A last heartbeat (standby: the flight is over) and the socket closed."""
        try:
            self._heartbeat(False)
        finally:
            self._conn.close()
