"""Trim, linearization, discretization and dlqr (SPEC §3, §6) against physics and
independent computations.

Physics (reference/rmax.md "checks any RMax-class model should pass"): hover power and
figure of merit, the power bucket, the nose-down pitch trend, the hover roll/lateral
cyclic that balances the tail rotor, heading invariance, climb power. Numerics: the trim
is an equilibrium of the model re-evaluated here, ``linearize`` matches a Richardson
extrapolation of this file's own central differences, ``discretize`` matches the matrix
exponential of the augmented matrix, ``dlqr`` matches scipy's DARE and differs from the
continuous ``lqr`` (the trap of calling it on discrete matrices).
"""

from __future__ import annotations

from typing import Any

import control
import numpy as np
import pytest
import scipy.linalg
from amtc import _core, design
from amtc.errors import ConfigError, InfeasibleError

G_FT_S2 = 32.174
FT_LBF_S_PER_HP = 550.0
SPEEDS = [float(v) for v in range(0, 75, 5)]


def gravity_body_lbf(weight_lb: float, phi: float, theta: float) -> np.ndarray:
    """Weight in body axes for 3-2-1 Euler angles (NED gravity (0, 0, W) rotated into body)."""
    return weight_lb * np.array([-np.sin(theta), np.sin(phi) * np.cos(theta), np.cos(phi) * np.cos(theta)])


# ---------------------------------------------------------------- physics


def test_hover_power_in_rmax_range_with_throttle_below_full(heli: Any, hover_trim: design.Trim) -> None:
    assert heli.weight_lb == pytest.approx(207.0)
    assert 12.0 <= hover_trim.power_hp <= 19.0
    assert 0.0 < hover_trim.throttle < 1.0
    assert hover_trim.throttle == hover_trim.u[0]
    # Independent figure of merit: ideal induced power T^1.5 / sqrt(2 rho A) over the main
    # rotor's shaft power, with the rotor's own thrust; a real rotor is 0.5..0.8.
    d = heli.diagnostics(hover_trim.x, hover_trim.u)
    rho, radius = 0.0023769, 5.11
    thrust = d["main_thrust_lbf"]
    ideal_hp = thrust**1.5 / np.sqrt(2.0 * rho * np.pi * radius**2) / FT_LBF_S_PER_HP
    assert 0.5 < ideal_hp / d["main_power_hp"] < 0.8
    # Engine delivers what the rotors absorb (steady rotor speed), through the transmission.
    assert d["engine_power_hp"] * 0.92 == pytest.approx(d["shaft_power_hp"], rel=1e-6)
    assert d["main_power_hp"] + d["tail_power_hp"] == pytest.approx(hover_trim.power_hp, rel=1e-12)


def test_power_bucket(level_trims: dict[float, design.Trim]) -> None:
    power = np.array([level_trims[v].power_hp for v in SPEEDS])
    k = int(np.argmin(power))
    v_min = SPEEDS[k]
    assert 30.0 <= v_min < 70.0, f"minimum power at {v_min} ft/s"
    assert np.all(np.diff(power[: k + 1]) < 0.0), "power must fall from hover to the bucket"
    assert np.all(np.diff(power[k:]) > 0.0), "power must rise past the bucket"
    assert power[0] - power[k] > 3.0  # a real bucket, not a flat line (hover 14 hp vs ~8 hp)
    # Throttle follows power at constant rpm.
    throttle = np.array([level_trims[v].throttle for v in SPEEDS])
    assert int(np.argmin(throttle)) == k
    assert np.all(throttle < 1.0)


def test_trim_pitch_goes_nose_down_with_speed(level_trims: dict[float, design.Trim]) -> None:
    theta = np.array([level_trims[v].x[4] for v in SPEEDS])
    # From 10 ft/s on strictly nose-down; below that the horizontal stabilizer leaving the
    # rotor wake gives a pitch-up of a few hundredths of a degree (see the next test).
    i10 = SPEEDS.index(10.0)
    assert np.all(np.diff(theta[i10:]) < 0.0)
    assert np.all(theta[i10:] < theta[0])
    assert np.max(theta[:i10 + 1]) - theta[0] < np.radians(0.05)
    assert np.degrees(theta[0] - theta[-1]) > 2.0  # several degrees nose-down at 70 ft/s


def test_trim_pitch_strictly_nose_down_without_stabilizer() -> None:
    """Without the horizontal stabilizer the low-speed pitch-up goes away: the whole curve
    is monotone, which pins the small bump of the full model on the stabilizer."""
    text = _core.Helicopter.builtin("rmax").to_toml()
    hs = text.index("[horizontal_stabilizer]")
    text = text[:hs] + text[hs:].replace("area_ft2 = 0.8", "area_ft2 = 0.0", 1)
    heli = _core.Helicopter.from_toml(text, "no-stabilizer.toml")
    theta = np.array([design.trim(v, vehicle=heli).x[4] for v in SPEEDS])
    assert np.all(np.diff(theta) < 0.0)


def test_hover_roll_and_lateral_cyclic_balance_tail_rotor(heli: Any, hover_trim: design.Trim) -> None:
    x, u = hover_trim.x, hover_trim.u
    phi, theta = x[3], x[4]
    d = heli.diagnostics(x, u)
    tail = d["tail_thrust_lbf"]
    # CCW main rotor: the tail rotor pushes toward +y (plant.rs conventions).
    assert tail > 0.0
    # Small, nonzero left roll, and lateral cyclic tilting the disc left (−y).
    assert 0.1 < abs(np.degrees(phi)) < 5.0
    assert phi < 0.0
    assert u[3] < 0.0
    # In hover the fin and fuselage carry no side force, so the main rotor's side force
    # is the total minus the tail's: it must push left, against the tail rotor.
    force = np.asarray(d["force_body_lbf"])
    assert force[1] - tail < 0.0
    # Equilibrium: aerodynamic force plus weight is zero in every body axis, and (no
    # rates in hover) the moment about the CG is zero.
    total = force + gravity_body_lbf(heli.weight_lb, phi, theta)
    assert np.max(np.abs(total)) < 1e-7 * heli.weight_lb
    assert np.max(np.abs(d["moment_body_ft_lbf"])) < 1e-7 * heli.weight_lb
    # The side-force balance in words: weight component along y cancels the net side force.
    assert force[1] == pytest.approx(-heli.weight_lb * np.sin(phi) * np.cos(theta), rel=1e-8)


@pytest.mark.parametrize("speed", [0.0, 20.0, 50.0])
def test_trim_is_heading_invariant(heli: Any, speed: float) -> None:
    ref = design.trim(speed, vehicle=heli)
    for heading in (45.0, 135.0, -90.0, -179.0, 179.0):
        tr = design.trim(speed, heading_deg=heading, vehicle=heli)
        np.testing.assert_allclose(tr.u, ref.u, rtol=0, atol=1e-9)
        np.testing.assert_allclose(tr.x[3:5], ref.x[3:5], rtol=0, atol=1e-9)
        assert _core.wrap_pi(tr.x[5] - np.radians(heading)) == pytest.approx(0.0, abs=1e-12)
        psi = np.radians(heading)
        np.testing.assert_allclose(tr.x[6:8], speed * np.array([np.cos(psi), np.sin(psi)]), atol=1e-9)
        assert tr.power_hp == pytest.approx(ref.power_hp, rel=1e-9)


@pytest.mark.parametrize("speed", [0.0, 20.0, 50.0])
def test_climb_needs_more_power(heli: Any, level_trims: dict[float, design.Trim], speed: float) -> None:
    level = level_trims[speed]
    climb = design.trim(speed, climb_ft_s=5.0, vehicle=heli)
    assert climb.x[8] == pytest.approx(-5.0)  # NED: climbing is negative ż
    extra_hp = climb.power_hp - level.power_hp
    # Energy: lifting W at Vc costs W·Vc; induced power drops a little in a climb (hover:
    # about half of W·Vc extra at small Vc), so the extra power is a large part of it.
    work_hp = heli.weight_lb * 5.0 / FT_LBF_S_PER_HP
    assert 0.4 * work_hp < extra_hp < 1.3 * work_hp
    assert climb.throttle > level.throttle


# ---------------------------------------------------------------- trim residual


@pytest.mark.parametrize("speed", [float(v) for v in range(0, 80, 10)])
def test_trim_residual_and_independent_equilibrium(heli: Any, speed: float) -> None:
    tr = design.trim(speed, vehicle=heli)
    assert tr.residual <= design.TRIM_TOLERANCE
    xdot = heli.derivatives(tr.x, tr.u)
    # Kinematics: position moves with the trim velocity, attitude stays.
    np.testing.assert_allclose(xdot[0:3], tr.x[6:9], atol=1e-12)
    np.testing.assert_allclose(xdot[3:6], 0.0, atol=1e-12)
    # Dynamics: linear accelerations (ft/s²), angular (rad/s²) and rotor (rpm/s) zero.
    assert np.max(np.abs(xdot[6:9])) < 1e-7
    assert np.max(np.abs(xdot[9:12])) < 1e-7
    assert abs(xdot[12]) < 1e-5
    lim = heli.limits()
    assert np.all(tr.u >= lim["min"]) and np.all(tr.u <= lim["max"])
    assert tr.x[12] == heli.nominal_rpm
    assert tr.x[6] == pytest.approx(speed)


# ---------------------------------------------------------------- linearization


def central_difference(heli: Any, x: np.ndarray, u: np.ndarray, rel: float) -> tuple[np.ndarray, np.ndarray]:
    """This test's own central differences, steps ``rel`` × the design scales."""
    A = np.empty((13, 13))
    B = np.empty((13, 5))
    for j in range(13):
        h = rel * design.STATE_SCALE[j]
        e = np.zeros(13)
        e[j] = h
        A[:, j] = (heli.derivatives(x + e, u) - heli.derivatives(x - e, u)) / (2.0 * h)
    for j in range(5):
        h = rel * design.INPUT_SCALE[j]
        e = np.zeros(5)
        e[j] = h
        B[:, j] = (heli.derivatives(x, u + e) - heli.derivatives(x, u - e)) / (2.0 * h)
    return A, B


def columnwise_relative_error(M: np.ndarray, ref: np.ndarray) -> float:
    """max over columns of ‖M_j − ref_j‖ / ‖ref_j‖, with a floor of 1e-6 ‖ref‖_F for
    columns that are (numerically) zero, e.g. the position columns."""
    floor = 1e-6 * np.linalg.norm(ref)
    return max(np.linalg.norm(M[:, j] - ref[:, j]) / max(np.linalg.norm(ref[:, j]), floor) for j in range(M.shape[1]))


@pytest.mark.parametrize("speed", [0.0, 20.0, 50.0])
def test_linearize_matches_richardson(heli: Any, speed: float) -> None:
    tr = design.trim(speed, vehicle=heli)
    A, B = design.linearize(tr.x, tr.u, vehicle=heli)
    h = 3e-3  # a different step than linearize's 1e-4
    A1, B1 = central_difference(heli, tr.x, tr.u, h)
    A2, B2 = central_difference(heli, tr.x, tr.u, h / 2)
    RA = (4.0 * A2 - A1) / 3.0
    RB = (4.0 * B2 - B1) / 3.0
    assert columnwise_relative_error(A, RA) < 1e-5
    assert columnwise_relative_error(B, RB) < 1e-5
    # Structure: ẋ_pos = velocity and Euler angle rates are states.
    np.testing.assert_allclose(A[0:6, 6:12], np.eye(6), rtol=0, atol=1e-9)
    np.testing.assert_array_equal(A[:, 0:2], 0.0)


def test_hover_linearization_physics(hover_trim: design.Trim) -> None:
    A, _ = design.linearize(hover_trim.x, hover_trim.u)
    assert -1.5 <= A[8, 8] <= -0.2, f"heave damping Z_w = {A[8, 8]}"
    assert -0.5 < A[6, 6] < 0.0, f"X_u = {A[6, 6]}"
    assert -0.5 < A[7, 7] < 0.0, f"Y_v = {A[7, 7]}"
    eig = np.linalg.eigvals(A)
    low = [e for e in eig if abs(e) < 1.0 and abs(e.imag) > 1e-3]
    zeta = [-e.real / abs(e) for e in low]
    assert any(e.real > 0.0 or z < 0.2 for e, z in zip(low, zeta)), f"no hover phugoid among {eig}"
    # Its conjugate is there too (a real matrix).
    for e in low:
        assert np.min(np.abs(eig - np.conj(e))) < 1e-9


def test_discretize_equals_expm_of_augmented_matrix(hover_trim: design.Trim) -> None:
    A, B = design.linearize(hover_trim.x, hover_trim.u)
    for dt in (0.02, 0.1):
        Phi, Gamma = design.discretize(A, B, dt)
        M = np.zeros((18, 18))
        M[:13, :13] = A
        M[:13, 13:] = B
        E = scipy.linalg.expm(M * dt)
        np.testing.assert_allclose(Phi, E[:13, :13], rtol=0, atol=1e-12)
        np.testing.assert_allclose(Gamma, E[:13, 13:], rtol=0, atol=1e-12)
    with pytest.raises(ConfigError, match="dt"):
        design.discretize(A, B, float("nan"))


@pytest.mark.parametrize("speed", [0.0, 50.0])
def test_dlqr_matches_discrete_riccati_not_continuous_lqr(speed: float) -> None:
    tr = design.trim(speed)
    A, B = design.linearize(tr.x, tr.u)
    Phi, Gamma = design.discretize(A, B, 0.02)
    Q, R = design.default_q(), design.default_r()
    K, S, E = design.dlqr(Phi, Gamma, Q, R)
    X = scipy.linalg.solve_discrete_are(Phi, Gamma, Q, R)
    K_ref = np.linalg.solve(R + Gamma.T @ X @ Gamma, Gamma.T @ X @ Phi)
    np.testing.assert_allclose(K, K_ref, rtol=1e-8, atol=1e-10 * np.abs(K_ref).max())
    np.testing.assert_allclose(S, X, rtol=1e-8, atol=1e-10 * np.abs(X).max())
    closed = np.linalg.eigvals(Phi - Gamma @ K_ref)
    assert np.max(np.abs(closed)) < 1.0
    np.testing.assert_allclose(np.sort_complex(np.asarray(E)), np.sort_complex(closed), atol=1e-8)
    # The trap: python-control's continuous lqr on the same (discrete) matrices.
    K_cont, _, _ = control.lqr(Phi, Gamma, Q, R)
    assert np.linalg.norm(np.asarray(K_cont) - K) > 10.0 * np.linalg.norm(K)
    # And the designed local controller is this gain.
    loc = design.design_local_controller("m", speed, dt=0.02)
    np.testing.assert_allclose(loc.K, K_ref, rtol=1e-8, atol=1e-10 * np.abs(K_ref).max())


# ---------------------------------------------------------------- bad input


def vehicle_toml(**replace: str) -> str:
    """The built-in vehicle TOML with ``old=new`` line replacements (each must match)."""
    text = _core.Helicopter.builtin("rmax").to_toml()
    for old, new in replace.items():
        assert old in text
        text = text.replace(old, new, 1)
    return text


@pytest.mark.parametrize(
    ("old", "new", "key"),
    [
        ("weight_lb = 207.0", "weight_lb = 207.0\nwingspan_ft = 3.0", "wingspan_ft"),
        ("weight_lb = 207.0", "weight_lb = nan", "mass.weight_lb"),
        ("weight_lb = 207.0", "weight_lb = -207.0", "mass.weight_lb"),
        ("nominal_rpm = 850.0", "nominal_rpm = inf", "main_rotor.nominal_rpm"),
        ("max_power_hp = 21.0", "max_power_hp = -21.0", "engine.max_power_hp"),
    ],
)
def test_bad_vehicle_file_is_config_error_naming_key(tmp_path: Any, old: str, new: str, key: str) -> None:
    text = vehicle_toml(**{old: new})
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=key) as err:
        design.load_vehicle(str(path))
    assert str(path) in str(err.value)
    assert "\n" not in str(err.value)
    with pytest.raises(ConfigError, match=key):
        design.trim(0.0, vehicle=str(path))


def test_weak_engine_has_no_hover_trim(tmp_path: Any) -> None:
    path = tmp_path / "weak.toml"
    path.write_text(vehicle_toml(**{"max_power_hp = 21.0": "max_power_hp = 5.0"}))
    with pytest.raises(InfeasibleError, match="throttle") as err:
        design.trim(0.0, vehicle=str(path))
    assert "maximum" in str(err.value)


def test_excessive_climb_is_infeasible_and_bad_numbers_are_config_errors() -> None:
    with pytest.raises(InfeasibleError, match="climb 40"):
        design.trim(0.0, climb_ft_s=40.0)
    with pytest.raises(InfeasibleError, match="speed_ft_s"):
        design.trim(200.0)
    with pytest.raises(ConfigError, match="speed_ft_s"):
        design.trim(float("nan"))
    with pytest.raises(ConfigError, match="climb_ft_s"):
        design.trim(0.0, climb_ft_s=float("inf"))
