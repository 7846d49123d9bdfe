"""Geodetic coordinates at the edges: scenario waypoints given as latitude/longitude/
altitude, QGroundControl plans, MAVLink positions.

The flight itself is NED about a *home* point (SPEC §2); this module converts between
that frame and WGS-84 geodetic coordinates with ``pymap3d`` (exact ellipsoidal
geodetic ↔ ECEF ↔ local NED, the conversion ground stations use), once at load for
files and per message for MAVLink. Altitudes (``alt_ft``) are above mean sea level
(the ellipsoid height, as pymap3d and a simulator without a geoid model treat them);
NED ``z`` is down from home, so an altitude above home is ``−z``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import pymap3d

#: Feet per metre (exact by the 1959 definition of the foot).
FT_PER_M = 1.0 / 0.3048

#: The home of a flight that names none: the Georgia Tech campus (the source design's
#: flight tests flew from Georgia Tech), 1000 ft above sea level.
DEFAULT_HOME = (33.7756, -84.3963, 1000.0)


@dataclass(frozen=True)
class Home:
    """The geodetic origin of the flight's NED frame."""

    lat_deg: float
    lon_deg: float
    alt_ft: float

    def __post_init__(self) -> None:
        if not (-90.0 <= self.lat_deg <= 90.0):
            raise ValueError(f"lat_deg = {self.lat_deg}: must be in [-90, 90]")
        if not (-180.0 <= self.lon_deg <= 180.0):
            raise ValueError(f"lon_deg = {self.lon_deg}: must be in [-180, 180]")
        if not (-1500.0 <= self.alt_ft <= 60000.0):
            raise ValueError(f"alt_ft = {self.alt_ft}: must be in [-1500, 60000]")

    def to_ned_ft(self, lat_deg: float, lon_deg: float, alt_ft: float) -> tuple[float, float, float]:
        """A geodetic point (altitude above sea level, ft) in this home's NED frame, ft."""
        n, e, d = pymap3d.geodetic2ned(lat_deg, lon_deg, alt_ft / FT_PER_M, self.lat_deg, self.lon_deg,
                                       self.alt_ft / FT_PER_M)
        return (float(n) * FT_PER_M, float(e) * FT_PER_M, float(d) * FT_PER_M)

    def to_geodetic(self, north_ft: float, east_ft: float, down_ft: float) -> tuple[float, float, float]:
        """A NED point (ft) as (lat_deg, lon_deg, alt_ft above sea level)."""
        lat, lon, h = pymap3d.ned2geodetic(north_ft / FT_PER_M, east_ft / FT_PER_M, down_ft / FT_PER_M,
                                           self.lat_deg, self.lon_deg, self.alt_ft / FT_PER_M)
        return (float(lat), float(lon), float(h) * FT_PER_M)


_GEO_KEYS = ("lat_deg", "lon_deg", "alt_ft")


def _finite_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def resolve_geodetic(data: Any) -> tuple[Any, list[tuple[str, Any, str]]]:
    """Convert a scenario mapping's geodetic positions to NED, once, at load.

    ``home: {lat_deg, lon_deg, alt_ft}`` is the NED origin; ``start`` and every
    ``goto``/``goto_hover`` (also in re-plan events) may give ``lat_deg, lon_deg, alt_ft``
    instead of ``position_ned_ft``. Returns the converted mapping (the input is not
    changed) and the errors found as ``(key_path, value, reason)``; with errors the
    mapping is the input unchanged.
    """
    if not isinstance(data, dict):
        return data, []
    errors: list[tuple[str, Any, str]] = []
    home = None
    raw_home = data.get("home")
    if raw_home is not None:
        if not isinstance(raw_home, dict) or set(raw_home) != set(_GEO_KEYS):
            return data, [("home", raw_home, "must be a mapping {lat_deg, lon_deg, alt_ft}")]
        for k in _GEO_KEYS:
            if not _finite_number(raw_home[k]):
                return data, [(f"home.{k}", raw_home[k], "must be a finite number")]
        try:
            home = Home(float(raw_home["lat_deg"]), float(raw_home["lon_deg"]), float(raw_home["alt_ft"]))
        except ValueError as exc:
            key, _, why = str(exc).partition(" = ")
            return data, [(f"home.{key}", raw_home[key], why.split(": ", 1)[-1])]

    def convert(path: str, body: Any) -> Any:
        if not isinstance(body, dict) or not any(k in body for k in _GEO_KEYS):
            return body
        if "position_ned_ft" in body:
            errors.append((f"{path}.position_ned_ft", body["position_ned_ft"],
                           "give either position_ned_ft or lat_deg/lon_deg/alt_ft, not both"))
            return body
        missing = [k for k in _GEO_KEYS if k not in body]
        if missing:
            errors.append((f"{path}.{missing[0]}", "", "required with the other geodetic keys"))
            return body
        for k in _GEO_KEYS:
            if not _finite_number(body[k]):
                errors.append((f"{path}.{k}", body[k], "must be a finite number"))
                return body
        if home is None:
            errors.append((f"{path}.lat_deg", body["lat_deg"], "geodetic positions need a home: {lat_deg, lon_deg, alt_ft}"))
            return body
        out = {k: v for k, v in body.items() if k not in _GEO_KEYS}
        out["position_ned_ft"] = list(home.to_ned_ft(float(body["lat_deg"]), float(body["lon_deg"]), float(body["alt_ft"])))
        return out

    def sections(path: str, secs: Any) -> Any:
        if not isinstance(secs, list):
            return secs
        new = []
        for i, sec in enumerate(secs):
            if isinstance(sec, dict) and isinstance(sec.get("commands"), list):
                cmds = []
                for j, c in enumerate(sec["commands"]):
                    if isinstance(c, dict) and len(c) == 1:
                        (kind, body), = c.items()
                        if kind in ("goto", "goto_hover"):
                            c = {kind: convert(f"{path}[{i}].commands[{j}].{kind}", body)}
                    cmds.append(c)
                sec = {**sec, "commands": cmds}
            new.append(sec)
        return new

    out = dict(data)
    out.pop("home", None)
    if "start" in out:
        out["start"] = convert("start", out["start"])
    out["sections"] = sections("sections", out.get("sections"))
    if isinstance(out.get("events"), list):
        evs = []
        for i, ev in enumerate(out["events"]):
            if isinstance(ev, dict) and isinstance(ev.get("replan"), dict) and "sections" in ev["replan"]:
                ev = {**ev, "replan": {**ev["replan"], "sections": sections(f"events[{i}].replan.sections",
                                                                            ev["replan"]["sections"])}}
            evs.append(ev)
        out["events"] = evs
    if "sections" not in data:
        out.pop("sections")
    if errors:
        return data, errors
    if raw_home is not None:
        out["home"] = dict(raw_home)
    return out, []
