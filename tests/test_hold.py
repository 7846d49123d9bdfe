"""Local LQR holds on the nonlinear plant (``amtc.design.hold.fly_hold``, SPEC §6).

From a start 5 ft, 5° and 2 ft/s off the trim, each mode's local controller must bring
the helicopter back within 20 s, without sustained saturation, at any heading; and the
heading error is wrapped (SPEC §2): a start at −179° commanded to 179° turns 2°, not 358°.
Errors are recomputed here from the returned state and set point, not read from the
result's own error arrays.
"""

from __future__ import annotations

import numpy as np
import pytest
from amtc.design import hold

DT_S = 0.02


def wrap_deg(a: np.ndarray) -> np.ndarray:
    """Wrap degrees to (−180, 180]."""
    w = np.remainder(np.asarray(a, dtype=float) + 180.0, 360.0) - 180.0
    return np.where(w <= -180.0, w + 360.0, w)


def longest_run_s(flags: np.ndarray) -> float:
    best = run = 0
    for f in flags:
        run = run + 1 if f else 0
        best = max(best, run)
    return best * DT_S


def errors(r: hold.HoldResult) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    pos = np.linalg.norm(r.x[:, 0:3] - r.x_d[:, 0:3], axis=1)
    vel = np.linalg.norm(r.x[:, 6:9] - r.x_d[:, 6:9], axis=1)
    hdg = np.abs(wrap_deg(np.degrees(r.x[:, 5] - r.x_d[:, 5])))
    return pos, vel, hdg


@pytest.mark.parametrize("heading", [0.0, 135.0, -90.0])
@pytest.mark.parametrize("speed", [0.0, 20.0, 50.0])
def test_hold_recovers_from_default_perturbation(speed: float, heading: float) -> None:
    r = hold.fly_hold(speed, seconds=20.0, heading_deg=heading)
    assert r.t_s[-1] == pytest.approx(20.0)
    assert np.all(np.isfinite(r.x))
    pos, vel, hdg = errors(r)
    # The start really is perturbed as documented (5 ft, 5°, 2 ft/s along the heading).
    assert pos[0] == pytest.approx(5.0, rel=1e-9)
    assert hdg[0] == pytest.approx(5.0, rel=1e-9)
    assert vel[0] == pytest.approx(2.0, rel=1e-9)
    # The set point is the trim at that heading, its position moving with its velocity.
    psi = np.radians(heading)
    np.testing.assert_allclose(r.x_d[:, 6:8], np.tile(speed * np.array([np.cos(psi), np.sin(psi)]), (len(r.t_s), 1)), atol=1e-9)
    np.testing.assert_allclose(r.x_d[:, 0:2] - r.x_d[0, 0:2], np.outer(r.t_s, r.x_d[0, 6:8]), atol=1e-6)
    # Final errors.
    assert pos[-1] < 0.5
    assert vel[-1] < 0.2
    assert hdg[-1] < 1.0
    # Settled, not passing through: the last 2 s are within the bounds too.
    tail = r.t_s >= 18.0
    assert pos[tail].max() < 0.5 and vel[tail].max() < 0.2 and hdg[tail].max() < 1.0
    # Bounded transient: no large excursion on the way.
    assert pos.max() < 10.0
    # No sustained saturation.
    assert longest_run_s(r.saturated) <= 1.0
    assert r.saturated_fraction < 0.05
    # The result's own summary agrees with the recomputation.
    d = r.to_dict()
    assert d["final"]["position_ft"] == pytest.approx(pos[-1], abs=1e-12)
    assert d["final"]["heading_deg"] == pytest.approx(hdg[-1], abs=1e-9)


@pytest.mark.parametrize("speed", [0.0, 20.0])
def test_heading_wrap_turns_the_short_way(speed: float) -> None:
    r = hold.fly_hold(speed, seconds=20.0, heading_deg=179.0, heading_error_deg=-2.0)
    psi_deg = np.degrees(r.x[:, 5])
    assert psi_deg[0] == pytest.approx(-179.0, abs=1e-9)
    assert np.degrees(r.x_d[0, 5]) == pytest.approx(179.0, abs=1e-9)
    _, _, hdg = errors(r)
    assert hdg[0] == pytest.approx(2.0, abs=1e-9)
    # The long way round would pass 180°. On the truth model (issue 10) the start's
    # collective transient yaws the nose through the tail servo's delay and lag before the
    # heading loop catches it: up to ≈ 3.5° at hover (2.5° was the quasi-steady plant's).
    assert hdg.max() <= 4.0
    assert hdg[-1] < 1.0
    # The short way from −179° to 179° is a 2° turn to the LEFT (ψ decreasing through ±180°).
    psi_unwrapped = np.degrees(np.unwrap(r.x[:, 5]))
    turn = psi_unwrapped - psi_unwrapped[0]
    assert turn[-1] == pytest.approx(-2.0, abs=0.5)
    assert np.max(np.abs(turn)) < 2.5
    yaw_rate = r.x[:, 11]
    assert yaw_rate[r.t_s <= 2.0].mean() < 0.0
    assert np.min(yaw_rate) < -1e-3  # it actually turns
    # Never a sustained turn the long way: on the truth model the start's torque-reaction
    # yaw (see above) turns the nose the wrong way for at most a few tenths of a second and
    # by less than 2°, never toward the 358° of the long way.
    assert np.sum(yaw_rate > 0.01) * 0.02 <= 0.3
    assert np.max(turn) < 2.0
    # The wrapped angle crosses ±180°: it leaves −179°, ends near +179°.
    assert psi_deg[-1] == pytest.approx(179.0, abs=1.0)


def test_hold_diverges_without_feedback_so_the_test_can_fail() -> None:
    """Sanity of the test setup: the hover trim alone (the perturbed start flown open
    loop, K = 0) does not meet the bounds; the controller is what brings it back."""
    import amtc._core as core
    from amtc import design

    heli = design.load_vehicle("rmax")
    tr = design.trim(0.0, vehicle=heli)
    x0 = tr.x.copy()
    x0[0:3] += 5.0 / np.sqrt(3.0)
    x0[5] -= np.radians(5.0)
    x0[6] += 2.0
    run = core.fly_hold(heli, np.zeros((5, 13)), tr.x, tr.u, x0, tr.x, 20.0, DT_S)
    x, xd = np.asarray(run["x"]), np.asarray(run["x_d"])
    pos = np.linalg.norm(x[:, 0:3] - xd[:, 0:3], axis=1)
    assert pos[-1] > 0.5
