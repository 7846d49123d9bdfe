"""Flight metrics against hand-computed values, and the log CSV round trip."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from amtc.errors import ConfigError
from amtc.flight.metrics import (
    EVENT_COLUMNS,
    LOG_COLUMNS,
    FlightLog,
    read_events_csv,
    read_log_csv,
    summarize,
    wrap_pi,
    write_events_csv,
    write_log_csv,
    write_summary_json,
)

U_MIN = np.array([0.0, -0.1, -0.2, -0.2, -0.3])
U_MAX = np.array([1.0, 0.3, 0.2, 0.2, 0.3])
TASKS = {"total": 3, "succeeded": 2, "failed": 1}


def make_log(n: int = 1000, dt_s: float = 0.02, seed: int = 0) -> FlightLog:
    rng = np.random.default_rng(seed)
    t = np.arange(n) * dt_s
    x = rng.normal(size=(n, 13))
    x_d = x.copy()
    u = rng.uniform(U_MIN, U_MAX, size=(n, 5))
    mode = np.array(["hover"] * n, dtype=np.str_)
    alpha = np.full(n, np.nan)
    return FlightLog(t_s=t, x=x, x_d=x_d, u=u, mode=mode, task_id=np.zeros(n, dtype=np.int64), alpha=alpha,
                     saturated=np.zeros((n, 5), dtype=bool), u_min=U_MIN, u_max=U_MAX)


def summary_of(log: FlightLog, **kw: object) -> dict:
    args: dict = {"scenario": "s", "controller": "switched", "tasks": TASKS, "completed": True, "wall_time_s": 2.0}
    args.update(kw)
    return summarize(log, **args)


def test_sinusoid_position_error_rms_is_amplitude_over_sqrt2() -> None:
    # Whole periods of a sinusoid on a uniform grid: mean of sin² is exactly 1/2.
    n, dt = 1000, 0.02
    log = make_log(n, dt)
    t = log.t_s
    amp = 3.0
    freq_hz = 5 / (n * dt)  # 5 whole periods in the log
    e = amp * np.sin(2 * np.pi * freq_hz * t + 0.3)
    # Split the error over the axes with a fixed unit direction: the norm is |e|.
    direction = np.array([2.0, -1.0, 2.0]) / 3.0
    log.x_d[:, 0:3] = log.x[:, 0:3] + e[:, None] * direction
    s = summary_of(log)
    assert s["position_error_ft"]["rms"] == pytest.approx(amp / math.sqrt(2), rel=1e-12)
    assert s["position_error_ft"]["max"] == pytest.approx(np.max(np.abs(e)), rel=1e-12)
    assert s["position_error_ft"]["max"] <= amp
    assert s["speed_error_ft_s"] == {"rms": 0.0, "max": 0.0}


def test_speed_error_is_difference_of_magnitudes() -> None:
    log = make_log(4)
    log.x[:, 6:9] = [[3, 4, 0], [0, 0, 5], [1, 0, 0], [0, 0, 0]]
    log.x_d[:, 6:9] = [[0, 0, 5], [6, 8, 0], [0, 2, 0], [0, 0, -2]]  # same speed, +5, +1, +2
    s = summary_of(log)
    assert s["speed_error_ft_s"]["max"] == pytest.approx(5.0)
    assert s["speed_error_ft_s"]["rms"] == pytest.approx(math.sqrt((0 + 25 + 1 + 4) / 4))


def test_heading_error_wraps() -> None:
    log = make_log(3)
    log.x[:, 5] = np.radians([359.0, -179.0, 10.0])
    log.x_d[:, 5] = np.radians([1.0, 179.0, 10.0])  # +2°, −2°, 0°
    s = summary_of(log)
    assert s["heading_error_deg"]["max"] == pytest.approx(2.0, abs=1e-9)
    assert s["heading_error_deg"]["rms"] == pytest.approx(math.sqrt(8 / 3), abs=1e-9)


def test_wrap_pi_range_and_identity_mod_2pi() -> None:
    rng = np.random.default_rng(3)
    a = rng.uniform(-50, 50, 10_000)
    w = wrap_pi(a)
    assert np.all(w > -np.pi) and np.all(w <= np.pi)
    k = (a - w) / (2 * np.pi)
    assert np.allclose(k, np.round(k), atol=1e-9)
    assert wrap_pi(np.array([np.pi, -np.pi]))[0] == np.pi and wrap_pi(np.array([-np.pi]))[0] == np.pi


def test_time_in_modes_sum_to_flight_time() -> None:
    n, dt = 100, 0.02
    log = make_log(n, dt)
    labels = ["hover"] * 30 + ["hover~fwd20"] * 20 + ["fwd20"] * 45 + ["hover"] * 5
    log = FlightLog(t_s=log.t_s, x=log.x, x_d=log.x_d, u=log.u, mode=np.array(labels), task_id=log.task_id,
                    alpha=log.alpha, saturated=log.saturated, u_min=U_MIN, u_max=U_MAX)
    s = summary_of(log, mode_names=("hover", "fwd20", "fwd50"))
    assert list(s["time_in_s"]) == ["hover", "fwd20", "fwd50", "hover~fwd20"]
    assert s["time_in_s"]["hover"] == pytest.approx(35 * dt)
    assert s["time_in_s"]["fwd20"] == pytest.approx(45 * dt)
    assert s["time_in_s"]["fwd50"] == 0.0
    assert s["time_in_s"]["hover~fwd20"] == pytest.approx(20 * dt)
    assert s["flight_time_s"] == pytest.approx(n * dt)
    assert sum(s["time_in_s"].values()) == pytest.approx(s["flight_time_s"])
    assert s["real_time_factor"] == pytest.approx(n * dt / 2.0)


def test_control_smoothness_and_saturation() -> None:
    n = 500
    log = make_log(n, seed=7)
    du = np.abs(np.diff(log.u, axis=0))
    log.saturated[[3, 3, 10, 400], [0, 4, 2, 1]] = True  # 3 distinct steps
    s = summary_of(log)
    c = s["control"]
    # Independent computation with plain loops.
    for j in range(5):
        steps = [abs(log.u[k, j] - log.u[k - 1, j]) for k in range(1, n)]
        assert c["max_step_change"][j] == pytest.approx(max(steps), rel=1e-15)
        assert c["total_variation"][j] == pytest.approx(math.fsum(steps), rel=1e-12)
    assert c["saturated_fraction"] == pytest.approx(3 / n)
    assert c["max_step_change_normalized"] == pytest.approx(float(np.max(du.max(axis=0) / (U_MAX - U_MIN))))
    assert 0.0 < c["max_step_change_normalized"] <= 1.0


def test_summary_keys_and_strict_json(tmp_path: Path) -> None:
    log = make_log(1)
    log = FlightLog(t_s=log.t_s, x=log.x, x_d=log.x_d, u=log.u, mode=log.mode, task_id=log.task_id,
                    alpha=log.alpha, saturated=log.saturated)  # no limits
    s = summary_of(log, wall_time_s=0.0)
    assert list(s) == ["scenario", "controller", "completed", "tasks", "flight_time_s", "position_error_ft",
                       "speed_error_ft_s", "heading_error_deg", "time_in_s", "control", "transitions", "wall_time_s",
                       "real_time_factor"]
    assert list(s["control"]) == ["max_step_change", "total_variation", "saturated_fraction",
                                  "max_step_change_normalized", "applied", "commanded"]
    assert s["tasks"] == TASKS and s["real_time_factor"] is None
    assert s["control"]["max_step_change_normalized"] is None
    write_summary_json(s, tmp_path / "summary.json")
    assert json.loads((tmp_path / "summary.json").read_text()) == s
    with pytest.raises(ConfigError):
        summary_of(log, tasks={"total": 1})


def test_log_validation() -> None:
    log = make_log(5)
    with pytest.raises(ConfigError, match="x has shape"):
        FlightLog(t_s=log.t_s, x=log.x[:, :12], x_d=log.x_d, u=log.u, mode=log.mode, task_id=log.task_id,
                  alpha=log.alpha, saturated=log.saturated)
    with pytest.raises(ConfigError, match="increasing"):
        FlightLog(t_s=log.t_s[::-1], x=log.x, x_d=log.x_d, u=log.u, mode=log.mode, task_id=log.task_id,
                  alpha=log.alpha, saturated=log.saturated)


def test_csv_round_trip_bit_exact(tmp_path: Path) -> None:
    log = make_log(300, seed=11)
    log.x[5, 2] = -0.0
    log.x[6, 3] = 1e-300
    log.x_d[7, 4] = np.nextafter(1.0, 2.0)
    log.alpha[100:200] = np.random.default_rng(2).uniform(0, 1, 100)
    log.saturated[50, 3] = True
    log.task_id[:10] = -1
    mode = log.mode.copy()
    mode[100:200] = "hover~fwd20"
    log = FlightLog(t_s=log.t_s, x=log.x, x_d=log.x_d, u=log.u, mode=mode, task_id=log.task_id,
                    alpha=log.alpha, saturated=log.saturated)
    p1, p2 = tmp_path / "a.csv", tmp_path / "b.csv"
    write_log_csv(log, p1)
    back = read_log_csv(p1, u_min=U_MIN, u_max=U_MAX)
    for name in ("t_s", "x", "x_d", "u", "alpha"):
        a, b = getattr(log, name), getattr(back, name)
        assert a.tobytes() == b.tobytes() or np.array_equal(a, b, equal_nan=True) and np.array_equal(
            np.isnan(a), np.isnan(b)), name
        assert np.array_equal(np.signbit(a), np.signbit(b)), name
    assert np.array_equal(back.mode, log.mode) and np.array_equal(back.task_id, log.task_id)
    assert np.array_equal(back.saturated, log.saturated)
    write_log_csv(back, p2)
    assert p1.read_bytes() == p2.read_bytes()
    header = p1.read_text().splitlines()[0].split(",")
    assert tuple(header) == LOG_COLUMNS and len(header) == 1 + 13 + 13 + 5 + 3 + 5 + 1 + 5  # + apm_error, commanded u
    assert header[1:4] == ["x_ft", "y_ft", "z_ft"] and header[14] == "xd_x_ft" and header[27] == "u_throttle"
    (tmp_path / "bad.csv").write_text("t_s,x\n0,1\n")
    with pytest.raises(ConfigError, match="header"):
        read_log_csv(tmp_path / "bad.csv")


def test_events_csv_round_trip(tmp_path: Path) -> None:
    events = [
        {"t_s": 0.0, "source": "planner", "kind": "task_start", "task_id": 0, "detail": "hover"},
        {"t_s": 12.34, "source": "mtc", "kind": "fallback", "task_id": None, "detail": {"pair": "a~b", "n": 1}},
        {"t_s": 20.0, "source": "traj", "kind": "task_failure", "task_id": 1, "detail": "position, tolerance"},
    ]
    write_events_csv(events, tmp_path / "e.csv")
    lines = (tmp_path / "e.csv").read_text().splitlines()
    assert lines[0] == ",".join(EVENT_COLUMNS)
    back = read_events_csv(tmp_path / "e.csv")
    assert back[0] == events[0] and back[2] == events[2]
    assert back[1]["task_id"] is None and json.loads(back[1]["detail"]) == events[1]["detail"]


def test_the_transition_region_is_the_managers_test_on_many_states() -> None:
    """The mask (the core's mode transition manager test, μ ≥ 0.5 ⇔ exponent ≤ ln 2 on the
    heading-frame membership vector) against an independent numpy twin of SPEC §6 on
    states spread around and between two modes, at random headings."""
    from amtc.flight.metrics import transition_region_mask
    from amtc.schema import IX

    rng = np.random.default_rng(3)
    sig = np.zeros(13)
    sig[IX["VX"]] = 0.08
    sig[IX["VZ"]] = 0.2
    a = np.zeros(13)
    b = np.zeros(13)
    b[IX["VX"]] = 30.0
    modes = [{"name": "hover", "x_trim": a, "sigma": sig}, {"name": "cruise", "x_trim": b, "sigma": sig}]
    x = rng.normal(0.0, 1.0, (4000, 13))
    x[:, IX["VX"]] = rng.uniform(-10.0, 40.0, 4000)
    x[:, IX["VY"]] = rng.uniform(-10.0, 10.0, 4000)
    x[:, IX["PSI"]] = rng.uniform(-np.pi, np.pi, 4000)
    # heading frame: rotate the NED horizontal velocity by −ψ (SPEC §6's membership vector)
    c, s = np.cos(x[:, IX["PSI"]]), np.sin(x[:, IX["PSI"]])
    u = c * x[:, IX["VX"]] + s * x[:, IX["VY"]]
    w = x[:, IX["VZ"]]
    inside = np.zeros(4000, dtype=bool)
    for m in modes:
        expo = (sig[IX["VX"]] * (u - m["x_trim"][IX["VX"]])) ** 2 + (sig[IX["VZ"]] * w) ** 2
        inside |= expo <= np.log(2.0)
    got = transition_region_mask(x, modes)
    assert got.dtype == bool
    assert 0.2 < got.mean() < 0.8  # both outcomes well represented
    np.testing.assert_array_equal(got, ~inside)
