"""Where the distributed state → command latency goes: one traced flight, per-stage figures.

``python bench/dist_latency.py [--scenario hover-short] [--speed-up 5] [--no-security]
[--out DIR]`` flies ``scenario`` distributed with ``AMTC_DIST_TRACE=1`` (every
process records when each message was published and received and when each firing woke,
had its inputs, stepped and published: ``amtc.distributed.bus.Bus.trace_tx``/``trace_rx``,
``ComponentProcess.trace``; one monotonic clock for all processes) and prints one JSON
object: the latency as the flight's summary reports it, and for the step chain

    vehicle publishes x(kP) → mid level receives it → fires → publishes the set point →
    controller receives state and set point → fires → publishes u(kP) → vehicle receives u

each stage's p50/p99/max (ms) over the steps: ``hop`` (the put called → the receiver's
callback entered: Zenoh's routing, access control, TLS and transport and the wake of the
receiving thread; with the low-latency transport the put writes to the link itself),
``callback`` (decode, check, store), ``wake`` (stored → the firing running: in the same
callback, or the hand-off to the loop), ``gather`` (inputs to the host), ``step`` (the
native step), ``publish`` (to the put's call: outputs and encoding), ``put`` (the put's
own duration, overlapping the hop), the total from the start of the state's publication,
the share of firings on arrival, and the garbage collector's pauses. No bound is asserted
(a benchmark, not a test).
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

STATE, SETPOINT, U = 1, 2, 5


def _pct(v: list[float]) -> dict[str, float | int | None]:
    if not v:
        return {"p50": None, "p99": None, "max": None, "n": 0}
    a = np.asarray(v) * 1e3
    return {"p50": round(float(np.percentile(a, 50)), 4), "p99": round(float(np.percentile(a, 99)), 4),
            "max": round(float(a.max()), 4), "n": int(a.size)}


def _key(t: float) -> int:
    return int(round(t * 1e6))


def analyse(work: Path) -> dict[str, Any]:
    """The per-stage breakdown from the records of one traced flight in ``work``."""
    rec = {}
    for f in work.glob("*-0.json"):
        r = json.loads(f.read_text(encoding="utf-8"))
        rec[r["component"]] = r
    tr = {n: r["trace"] for n, r in rec.items() if "trace" in r}

    def tx(name: str, kind: int) -> dict[int, tuple[float, ...]]:
        return {_key(t): (a, b, *e) for k, _s, t, a, b, *e in tr[name]["tx"] if k == kind}

    def rx(name: str, kind: int) -> dict[int, tuple[float, float]]:
        out: dict[int, tuple[float, float]] = {}
        for k, _s, t, a, b in tr[name]["rx"]:
            if k == kind:
                out.setdefault(_key(t), (a, b))
        return out

    def firings(name: str) -> dict[int, tuple[float, ...]]:
        return {_key(row[0]): tuple(row[1:]) for row in tr[name]["firings"]}

    v_state = tx("vehicle", STATE)
    m_rx = rx("mid_level", STATE)
    m_f = firings("mid_level")
    m_sp = tx("mid_level", SETPOINT)
    c_rx_st = rx("controller", STATE)
    c_rx_sp = rx("controller", SETPOINT)
    c_f = firings("controller")
    c_u = tx("controller", U)
    v_u = rx("vehicle", U)
    st: dict[str, list[float]] = {k: [] for k in (
        "total", "vehicle_publish_state", "hop_state_to_mid", "mid_callback", "mid_wake", "mid_gather", "mid_step",
        "mid_publish", "hop_setpoint_to_controller", "hop_state_to_controller", "controller_callback",
        "controller_wake", "controller_gather", "controller_step", "controller_publish", "hop_u_to_vehicle",
        "mid_wait_for_deadline", "controller_wait_for_deadline", "controller_before_encode", "controller_encode",
        "vehicle_put_state", "mid_put_setpoint", "controller_put")}
    early = {"mid_level": [0, 0], "controller": [0, 0]}
    for k, (p0, p1, p_put) in sorted(v_state.items()):
        need = (m_rx.get(k), m_f.get(k), m_sp.get(k), c_rx_sp.get(k), c_rx_st.get(k), c_f.get(k), c_u.get(k),
                v_u.get(k))
        if any(x is None for x in need):
            continue
        mr, mf, ms, csp, cst, cf, cu, vu = need  # type: ignore[misc]
        st["total"].append(vu[0] - p0)  # from the put's start, as the flight's latency
        st["vehicle_publish_state"].append(p_put - p0)
        st["vehicle_put_state"].append(p1 - p_put)
        st["hop_state_to_mid"].append(mr[0] - p_put)
        st["mid_callback"].append(mr[1] - mr[0])
        # firing row: deadline, woken, early, gathered, stepped, published
        m_dead, m_wake, m_early, m_gath, m_step, _m_pub = mf
        early["mid_level"][0] += int(m_early > 0)
        early["mid_level"][1] += 1
        if m_early > 0:
            st["mid_wake"].append(m_wake - mr[1])
        else:
            st["mid_wait_for_deadline"].append(m_wake - mr[1])
        st["mid_gather"].append(m_gath - m_wake)
        st["mid_step"].append(m_step - m_gath)
        st["mid_publish"].append(ms[2] - m_step)
        st["mid_put_setpoint"].append(ms[1] - ms[2])
        st["hop_setpoint_to_controller"].append(csp[0] - ms[2])
        st["hop_state_to_controller"].append(cst[0] - p_put)
        st["controller_callback"].append(csp[1] - csp[0])
        c_dead, c_wake, c_early, c_gath, c_step, _c_pub = cf
        early["controller"][0] += int(c_early > 0)
        early["controller"][1] += 1
        last_in = max(csp[1], cst[1])
        if c_early > 0:
            st["controller_wake"].append(c_wake - last_in)
        else:
            st["controller_wait_for_deadline"].append(c_wake - last_in)
        st["controller_gather"].append(c_gath - c_wake)
        st["controller_step"].append(c_step - c_gath)
        st["controller_publish"].append(cu[2] - c_step)
        st["controller_before_encode"].append(cu[0] - c_step)
        st["controller_encode"].append(cu[2] - cu[0])
        st["controller_put"].append(cu[1] - cu[2])
        st["hop_u_to_vehicle"].append(vu[0] - cu[2])
    gc_pauses = {n: _pct([b - a for a, b, _g in t.get("gc", [])]) for n, t in tr.items()}
    gc_full = {n: sum(1 for _a, _b, g in t.get("gc", []) if g == 2) for n, t in tr.items()}
    lat = rec["vehicle"].get("latency_s") or []
    return {
        "latency_ms": _pct(lat),
        "stages_ms": {k: _pct(v) for k, v in st.items()},
        "fired_on_arrival": {n: (e[0] / e[1] if e[1] else None) for n, e in early.items()},
        "gc_pause_ms": gc_pauses,
        "gc_full_collections": gc_full,
    }


def main(argv: list[str] | None = None) -> int:
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="hover-short")
    ap.add_argument("--speed-up", type=float, default=5.0)
    ap.add_argument("--no-security", action="store_true")
    ap.add_argument("--out", default=None, help="keep the flight's files here")
    a = ap.parse_args(argv)
    from amtc.distributed import fly_distributed
    from amtc.scenario import load_scenario

    os.environ["AMTC_DIST_TRACE"] = "1"
    with tempfile.TemporaryDirectory(prefix="amtc-dist-lat-") as tmp:
        out = Path(a.out) if a.out else Path(tmp) / "out"
        res = fly_distributed(load_scenario(a.scenario), out_dir=out, speed_up=a.speed_up, report=False,
                              **({"auth": False} if a.no_security else {}))
        body = analyse(out / "distributed")
    body = {"scenario": a.scenario, "speed_up": a.speed_up, "secured": not a.no_security,
            "completed": res.completed, "load_avg_1_5_15": [round(x, 2) for x in os.getloadavg()], **body}
    json.dump(body, sys.stdout, indent=1)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
