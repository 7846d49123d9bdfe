"""QGroundControl missions: ``.plan`` JSON files and ``QGC WPL 110`` text files, read
into a scenario (``amtc fly mission.plan``, ``amtc import mission.plan -o scenario.yaml``).

How plan items map onto amtc's mission commands (SPEC §4) — all or nothing: the first
item that does not map stops the import with an error naming its index and command id:

- ``MAV_CMD_NAV_WAYPOINT`` (16): a ``goto`` at the current speed; with a hold time
  (param 1 > 0) a ``goto_hover`` that hovers that long; the mission's last waypoint
  always stops (a helicopter's mission ends in hover). The acceptance radius (param 2)
  is met by the trajectory generator's own end-of-task tolerance (``pos_tol_ft``, 5 ft),
  which is tighter than any radius of 5 ft or more (0 = the firmware default); a radius
  below 5 ft cannot be promised and is refused. Param 4 (yaw) is an absolute heading;
  empty/NaN keeps the heading. A pass radius (param 3) is refused.
- ``MAV_CMD_NAV_LOITER_TIME`` (19): fly to the point and hover there param 1 seconds
  (a helicopter loiters by hovering; the loiter radius is not flown).
- ``MAV_CMD_DO_CHANGE_SPEED`` (178): param 2 (m/s, −1 = unchanged) is the speed of the
  waypoints after it.
- ``MAV_CMD_NAV_TAKEOFF`` (22) and ``MAV_CMD_NAV_LAND`` (21): the simulator has no
  ground contact, so the flight starts in hover at home at the take-off altitude, a
  take-off is a hover there (``TAKEOFF_HOVER_S``), and a landing is a hover at the
  current altitude over the landing point (``LAND_HOVER_S``).
- Frames: ``MAV_FRAME_GLOBAL`` (0, altitude above sea level), ``..._RELATIVE_ALT`` (3,
  above home) and their ``_INT`` variants (5, 6); ``MAV_FRAME_MISSION`` (2) for DO
  commands. Terrain frames are refused.
- ``plannedHomePosition`` is the scenario's ``home`` (required). The geofence: amtc's
  fence is a circle about the start (home) and an altitude band. Each *inclusion*
  circle and polygon that contains home gives the largest circle about home inside it
  (circle: radius − distance of its centre; polygon: the distance to its nearest edge),
  and the fence is the largest of those (inside at least one zone, as QGC requires); a
  zone that does not contain home, and any exclusion zone, is refused. Without a fence,
  the radius is the farthest waypoint plus ``FENCE_MARGIN_FT``. The altitude band is
  ``MIN_ALTITUDE_FT`` to the highest waypoint plus ``FENCE_MARGIN_FT``.
- Speeds are in m/s (``mission.hoverSpeed`` is the first), positions in degrees and m.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path
from typing import Any

from amtc.scenario.geodetic import FT_PER_M, Home

__all__ = ["PlanError", "is_mission_file", "load_mission_scenario", "plan_to_scenario_dict", "read_mission"]

MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_NAV_LOITER_TIME = 19
MAV_CMD_NAV_LAND = 21
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_DO_CHANGE_SPEED = 178
_NAMES = {16: "NAV_WAYPOINT", 17: "NAV_LOITER_UNLIM", 18: "NAV_LOITER_TURNS", 19: "NAV_LOITER_TIME",
          20: "NAV_RETURN_TO_LAUNCH", 21: "NAV_LAND", 22: "NAV_TAKEOFF", 84: "NAV_VTOL_TAKEOFF",
          85: "NAV_VTOL_LAND", 93: "NAV_DELAY", 112: "CONDITION_DELAY", 177: "DO_JUMP", 178: "DO_CHANGE_SPEED",
          183: "DO_SET_SERVO", 189: "DO_LAND_START", 201: "DO_SET_ROI", 203: "DO_DIGICAM_CONTROL",
          206: "DO_SET_CAM_TRIGG_DIST", 530: "SET_CAMERA_MODE", 2000: "IMAGE_START_CAPTURE"}
_FRAMES_ABS = {0, 5}
_FRAMES_REL = {3, 6}
_FRAME_MISSION = 2

TAKEOFF_HOVER_S = 5.0
LAND_HOVER_S = 10.0
FENCE_MARGIN_FT = 300.0
MIN_ALTITUDE_FT = 10.0
#: The trajectory generator's end-of-task position tolerance (TrajectoryConfig::pos_tol_ft).
POS_TOL_FT = 5.0
#: Kinematic limits of the imported section (those of the paper mission).
MAX_ACCEL_FT_S2 = 4.5
MAX_CLIMB_FT_S = 5.0


class PlanError(ValueError):
    """Raised inside the reader; turned into a ScenarioError naming the file."""

    def __init__(self, where: str, value: Any, reason: str) -> None:
        super().__init__(reason)
        self.where, self.value, self.reason = where, value, reason


def is_mission_file(path: Path) -> bool:
    """A ``.plan`` / ``.waypoints`` / ``.mission`` file, or a text file that starts with ``QGC WPL``."""
    if path.suffix.lower() in (".plan", ".waypoints", ".mission"):
        return True
    if path.suffix.lower() in (".yaml", ".yml"):
        return False
    try:
        with open(path, "rb") as fh:
            return fh.read(8) == b"QGC WPL "
    except OSError:
        return False


def _num(v: Any) -> float:
    """A param as a float; None (QGC writes NaN as null) is NaN."""
    if v is None:
        return math.nan
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise TypeError(v)
    return float(v)


def _item(index: int, where: str, command: Any, frame: Any, params: Any) -> dict[str, Any]:
    if not isinstance(command, int) or isinstance(command, bool):
        raise PlanError(f"{where}.command", command, "must be an integer MAV_CMD id")
    if not isinstance(frame, int) or isinstance(frame, bool):
        raise PlanError(f"{where}.frame", frame, "must be an integer MAV_FRAME id")
    if not isinstance(params, list) or len(params) != 7:
        raise PlanError(f"{where}.params", params, "must be a list of 7 numbers (null for NaN)")
    try:
        p = [_num(v) for v in params]
    except TypeError as exc:
        raise PlanError(f"{where}.params", exc.args[0], "a param is not a number") from None
    return {"index": index, "where": where, "command": command, "frame": frame, "p": p}


def read_mission(path: Path) -> tuple[tuple[float, float, float] | None, list[dict[str, Any]], dict[str, Any], float | None]:
    """Read a plan file: ``(home (lat, lon, alt_m AMSL) or None, items, geoFence, hoverSpeed m/s)``.

    Raises
    ------
    PlanError
        Malformed JSON/text or a malformed item (naming it).
    """
    text = path.read_text(encoding="utf-8", errors="replace")
    if text.startswith("QGC WPL"):
        return _read_wpl(text)
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise PlanError(f"line {exc.lineno}", "", f"not JSON ({exc.msg}) nor a QGC WPL file") from None
    if not isinstance(doc, dict) or doc.get("fileType") != "Plan":
        raise PlanError("fileType", doc.get("fileType") if isinstance(doc, dict) else "", 'must be "Plan"')
    mission = doc.get("mission")
    if not isinstance(mission, dict) or not isinstance(mission.get("items"), list):
        raise PlanError("mission.items", "", "required: the list of mission items")
    home = mission.get("plannedHomePosition")
    if home is not None:
        if not (isinstance(home, list) and len(home) == 3 and all(isinstance(v, (int, float)) and
                                                                  not isinstance(v, bool) and math.isfinite(v)
                                                                  for v in home)):
            raise PlanError("mission.plannedHomePosition", home, "must be [latitude, longitude, altitude]")
        home = (float(home[0]), float(home[1]), float(home[2]))
    items = []
    for i, it in enumerate(mission["items"]):
        where = f"mission.items[{i}]"
        if not isinstance(it, dict):
            raise PlanError(where, it, "must be an object")
        if it.get("type") != "SimpleItem":
            kind = it.get("complexItemType", it.get("type"))
            raise PlanError(where, kind, f"unsupported item type {kind!r} (only SimpleItem)")
        items.append(_item(i, where, it.get("command"), it.get("frame"), it.get("params")))
    fence = doc.get("geoFence") or {}
    if not isinstance(fence, dict):
        raise PlanError("geoFence", fence, "must be an object")
    speed = mission.get("hoverSpeed")
    if speed is not None and not (isinstance(speed, (int, float)) and speed > 0 and math.isfinite(speed)):
        raise PlanError("mission.hoverSpeed", speed, "must be a positive number (m/s)")
    return home, items, fence, None if speed is None else float(speed)


def _read_wpl(text: str) -> tuple[tuple[float, float, float] | None, list[dict[str, Any]], dict[str, Any], None]:
    lines = text.splitlines()
    if not re.fullmatch(r"QGC WPL 110\s*", lines[0]):
        raise PlanError("line 1", lines[0][:40], "only QGC WPL 110 is read")
    home = None
    items: list[Any] = []
    for ln, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        f = line.split()
        where = f"line {ln}"
        if len(f) != 12:
            raise PlanError(where, line[:60], f"has {len(f)} fields, expected 12")
        try:
            seq, _cur, frame, cmd = (int(v) for v in f[:4])
            params = [float(v) for v in f[4:11]]
        except ValueError:
            raise PlanError(where, line[:60], "a field is not a number") from None
        if seq == 0 and home is None and not items:
            # By convention item 0 of a WPL file is the home position.
            home = (params[4], params[5], params[6])
            continue
        items.append(_item(seq, f"{where} (item {seq})", cmd, frame, params))
    return home, items, {}, None


def _cmd_name(c: int) -> str:
    return _NAMES.get(c, "unknown")


def _unsupported(it: dict[str, Any], why: str = "") -> PlanError:
    c = it["command"]
    return PlanError(it["where"], f"command {c}", f"unsupported MAV_CMD {c} ({_cmd_name(c)}){': ' + why if why else ''}")


def _point_in_polygon(px: float, py: float, poly: list[tuple[float, float]]) -> bool:
    inside = False
    n = len(poly)
    for i in range(n):
        (x1, y1), (x2, y2) = poly[i], poly[(i + 1) % n]
        if (y1 > py) != (y2 > py) and px < (x2 - x1) * (py - y1) / (y2 - y1) + x1:
            inside = not inside
    return inside


def _dist_to_segment(px: float, py: float, a: tuple[float, float], b: tuple[float, float]) -> float:
    dx, dy = b[0] - a[0], b[1] - a[1]
    L2 = dx * dx + dy * dy
    t = 0.0 if L2 == 0 else max(0.0, min(1.0, ((px - a[0]) * dx + (py - a[1]) * dy) / L2))
    return math.hypot(px - a[0] - t * dx, py - a[1] - t * dy)


def _latlon(where: str, v: Any) -> tuple[float, float]:
    if not (isinstance(v, list) and len(v) >= 2 and all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                                       and math.isfinite(x) for x in v[:2])):
        raise PlanError(where, v, "must be [latitude, longitude]")
    return float(v[0]), float(v[1])


def fence_radius_ft(fence: dict[str, Any], home: Home) -> float | None:
    """The largest circle about home inside the plan's inclusion zones (module docstring)."""
    radii = []
    circles = fence.get("circles") or []
    polygons = fence.get("polygons") or []
    for key, zones in (("circles", circles), ("polygons", polygons)):
        if not isinstance(zones, list):
            raise PlanError(f"geoFence.{key}", zones, "must be a list")
    for i, z in enumerate(circles):
        where = f"geoFence.circles[{i}]"
        if not isinstance(z, dict) or not isinstance(z.get("circle"), dict):
            raise PlanError(where, z, "must be {circle: {center, radius}, inclusion}")
        if not z.get("inclusion", True):
            raise PlanError(f"{where}.inclusion", "false", "exclusion zones are not supported (amtc's fence is one circle about home)")
        cn, ce, _ = home.to_ned_ft(*_latlon(f"{where}.circle.center", z["circle"].get("center")), home.alt_ft)
        r = z["circle"].get("radius")
        if not (isinstance(r, (int, float)) and not isinstance(r, bool) and r > 0 and math.isfinite(r)):
            raise PlanError(f"{where}.circle.radius", r, "must be a positive number (m)")
        inner = r * FT_PER_M - math.hypot(cn, ce)
        if not inner > 0:
            raise PlanError(where, "", "home is outside this inclusion circle")
        radii.append(inner)
    for i, z in enumerate(polygons):
        where = f"geoFence.polygons[{i}]"
        if not isinstance(z, dict) or not isinstance(z.get("polygon"), list) or len(z["polygon"]) < 3:
            raise PlanError(where, "", "must be {polygon: [[lat, lon], ...] (3 or more), inclusion}")
        if not z.get("inclusion", True):
            raise PlanError(f"{where}.inclusion", "false", "exclusion zones are not supported (amtc's fence is one circle about home)")
        pts = []
        for j, v in enumerate(z["polygon"]):
            n, e, _ = home.to_ned_ft(*_latlon(f"{where}.polygon[{j}]", v), home.alt_ft)
            pts.append((n, e))
        if not _point_in_polygon(0.0, 0.0, pts):
            raise PlanError(where, "", "home is outside this inclusion polygon")
        radii.append(min(_dist_to_segment(0.0, 0.0, pts[k], pts[(k + 1) % len(pts)]) for k in range(len(pts))))
    return max(radii) if radii else None


def plan_to_scenario_dict(path: Path) -> tuple[dict[str, Any], list[int]]:
    """A plan file as a scenario mapping (NED positions, ``home`` kept), and for each
    mission command the plan item index it came from.

    Raises
    ------
    PlanError
        On the first item that does not map (naming its index and command id), a
        malformed file, or a plan without home.
    """
    home_t, items, fence, hover_speed = read_mission(path)
    if home_t is None:
        raise PlanError("mission.plannedHomePosition", "", "the plan has no home position (required: amtc flies NED about home)")
    try:
        home = Home(home_t[0], home_t[1], home_t[2] * FT_PER_M)
    except ValueError as exc:
        raise PlanError("mission.plannedHomePosition", list(home_t), str(exc)) from None
    if not items:
        raise PlanError("mission.items", "[]", "the plan has no mission items")
    speed_ft_s = (hover_speed if hover_speed is not None else 5.0) * FT_PER_M
    pos = None  # last commanded NED point
    start_alt = None
    cmds: list[dict[str, Any]] = []
    origin: list[int] = []
    speeds = [speed_ft_s]

    def point(it: dict[str, Any], alt_default: float | None) -> tuple[float, float, float]:
        p = it["p"]
        if it["frame"] not in _FRAMES_ABS | _FRAMES_REL:
            raise PlanError(f"{it['where']}.frame", it["frame"],
                            f"unsupported MAV_FRAME {it['frame']} for command {it['command']} (0, 3, 5 or 6)")
        lat, lon, alt = p[4], p[5], p[6]
        horizontal_given = math.isfinite(lat) and math.isfinite(lon) and not (lat == 0.0 and lon == 0.0)
        if not math.isfinite(alt):
            if alt_default is None:
                raise PlanError(f"{it['where']}.params[6]", "null", f"command {it['command']}: altitude required")
            alt_ft_home = alt_default
        else:
            alt_ft_home = alt * FT_PER_M - (home.alt_ft if it["frame"] in _FRAMES_ABS else 0.0)
        if horizontal_given:
            n, e, _ = home.to_ned_ft(lat, lon, home.alt_ft)
        elif pos is not None:
            n, e = pos[0], pos[1]
        else:
            n, e = 0.0, 0.0
        # 0.1 mm: the conversion's numerical noise (1e-11 ft) does not reach the file.
        return (round(n, 4) + 0.0, round(e, 4) + 0.0, round(-alt_ft_home, 4) + 0.0)

    nav = [it for it in items if it["command"] in (16, 19, 21, 22)]
    last_nav = nav[-1]["index"] if nav else None
    for it in items:
        c, p = it["command"], it["p"]
        if c == MAV_CMD_DO_CHANGE_SPEED:
            if it["frame"] not in {_FRAME_MISSION} | _FRAMES_ABS | _FRAMES_REL:
                raise PlanError(f"{it['where']}.frame", it["frame"], "unsupported MAV_FRAME for DO_CHANGE_SPEED")
            if math.isfinite(p[1]) and p[1] != -1.0:
                if not p[1] > 0:
                    raise PlanError(f"{it['where']}.params[1]", p[1], "speed must be positive (m/s) or -1")
                speed_ft_s = p[1] * FT_PER_M
                speeds.append(speed_ft_s)
            continue
        if c == MAV_CMD_NAV_TAKEOFF:
            q = point(it, None)
            if pos is None:
                start_alt = -q[2]
                pos = (0.0, 0.0, q[2])
                cmds.append({"hover": {"duration_s": TAKEOFF_HOVER_S}})
            else:
                pos = (pos[0], pos[1], q[2])
                cmds.append({"goto_hover": {"position_ned_ft": list(pos), "speed_ft_s": speed_ft_s,
                                            "hover_s": TAKEOFF_HOVER_S}})
            origin.append(it["index"])
            continue
        if c == MAV_CMD_NAV_LAND:
            cur_alt = -pos[2] if pos is not None else None
            q = point(it, cur_alt)
            q = (q[0], q[1], pos[2] if pos is not None else q[2])
            if pos is None:
                start_alt = -q[2]
            pos = q
            cmds.append({"goto_hover": {"position_ned_ft": list(q), "speed_ft_s": speed_ft_s, "hover_s": LAND_HOVER_S}})
            origin.append(it["index"])
            continue
        if c in (MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_LOITER_TIME):
            if c == MAV_CMD_NAV_WAYPOINT:
                hold = 0.0 if not math.isfinite(p[0]) else p[0]
                if hold < 0:
                    raise PlanError(f"{it['where']}.params[0]", p[0], "hold time must be ≥ 0 s")
                accept = 0.0 if not math.isfinite(p[1]) else p[1]
                if accept < 0 or (accept > 0 and accept * FT_PER_M < POS_TOL_FT):
                    raise PlanError(f"{it['where']}.params[1]", p[1],
                                    f"acceptance radius {accept:g} m is tighter than the trajectory generator's "
                                    f"{POS_TOL_FT:g} ft tolerance (0 or ≥ {POS_TOL_FT / FT_PER_M:.3f} m)")
                if math.isfinite(p[2]) and p[2] != 0.0:
                    raise _unsupported(it, "a pass radius (param 3) is not flown")
            else:
                hold = p[0] if math.isfinite(p[0]) else -1.0
                if not hold >= 0:
                    raise PlanError(f"{it['where']}.params[0]", p[0], "loiter time must be ≥ 0 s")
            q = point(it, -pos[2] if pos is not None else None)
            if pos is None:
                # The flight starts in hover at home at the first point's altitude.
                start_alt = -q[2]
            pos = q
            body: dict[str, Any] = {"position_ned_ft": list(q), "speed_ft_s": speed_ft_s}
            yaw = p[3] if c == MAV_CMD_NAV_WAYPOINT else math.nan  # LOITER_TIME's param 4 is xtrack
            if math.isfinite(yaw):
                body["heading_deg"] = ((yaw + 180.0) % 360.0) - 180.0
                body["heading_mode"] = "absolute"
            if hold > 0 or c == MAV_CMD_NAV_LOITER_TIME or it["index"] == last_nav:
                body["hover_s"] = hold
                cmds.append({"goto_hover": body})
            else:
                cmds.append({"goto": body})
            origin.append(it["index"])
            continue
        raise _unsupported(it)
    if not cmds or start_alt is None:
        raise PlanError("mission.items", "", "the plan has no waypoint, loiter, take-off or landing item")
    positions = [c[k]["position_ned_ft"] for c in cmds for k in c if "position_ned_ft" in c[k]]
    far = max([math.hypot(q[0], q[1]) for q in positions] + [0.0])
    radius = fence_radius_ft(fence, home)
    if radius is None:
        radius = far + FENCE_MARGIN_FT
    top = max([-q[2] for q in positions] + [start_alt])
    name = re.sub(r"[^A-Za-z0-9_.-]", "-", path.stem)[:64] or "plan"
    if not name[0].isalnum():
        name = "plan-" + name
    scenario = {
        "name": name,
        "description": f"imported from {path.name} (QGroundControl plan)",
        "vehicle": "rmax",
        "dt_s": 0.02,
        "controller": "amtc",
        "seed": 1,
        "home": {"lat_deg": home.lat_deg, "lon_deg": home.lon_deg, "alt_ft": home.alt_ft},
        "start": {"position_ned_ft": [0.0, 0.0, -start_alt], "heading_deg": 0.0, "speed_ft_s": 0.0},
        "geofence": {"radius_ft": float(radius), "min_altitude_ft": MIN_ALTITUDE_FT,
                     "max_altitude_ft": float(top + FENCE_MARGIN_FT)},
        "modes": "default",
        "failure_policy": "continue",
        "sections": [{"limits": {"max_speed_ft_s": float(max(speeds)), "max_accel_ft_s2": MAX_ACCEL_FT_S2,
                                 "max_climb_ft_s": MAX_CLIMB_FT_S},
                      "commands": cmds}],
    }
    return scenario, origin


def load_mission_scenario(path: str | Path) -> Any:
    """A QGC plan / WPL file as a validated :class:`~amtc.scenario.Scenario`.

    Raises
    ------
    ScenarioError
        Naming the file and the plan item (index and command id) or field at fault.
    """
    from amtc.scenario import ScenarioError, _fmt, scenario_from_dict

    path = Path(path)
    try:
        data, origin = plan_to_scenario_dict(path)
    except PlanError as exc:
        raise ScenarioError(str(path), exc.where, _fmt(exc.value) if exc.value != "" else "", exc.reason) from None
    except OSError as exc:
        raise ScenarioError(str(path), "", "", f"cannot read: {exc.strerror}") from None
    try:
        return scenario_from_dict(data, source_name=str(path))
    except ScenarioError as exc:
        m = re.match(r"sections\[0\]\.commands\[(\d+)\]", exc.key_path)
        if m:
            raise ScenarioError(str(path), f"mission item {origin[int(m.group(1))]}", exc.value,
                                f"{exc.key_path.split('.', 2)[-1]}: {exc.reason}") from None
        raise


def write_scenario_yaml(path: str | Path, plan: str | Path) -> dict[str, Any]:
    """``amtc import``: check the plan flies as a scenario (all or nothing), then write it
    as scenario YAML (written whole, then renamed into place)."""
    import yaml

    load_mission_scenario(plan)  # validates; raises before anything is written
    data, _ = plan_to_scenario_dict(Path(plan))
    out = Path(path)
    tmp = out.with_name(out.name + ".part")
    header = f"# Imported by `amtc import` from {Path(plan).name}; positions NED ft about home.\n"
    tmp.write_text(header + yaml.safe_dump(data, sort_keys=False, default_flow_style=None), encoding="utf-8")
    tmp.replace(out)
    return data
