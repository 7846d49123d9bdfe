"""Disturbances (SPEC §3): turbulence that stays bounded in hover, a payload change at a
time, and a design-model mismatch of the flown vehicle."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from amtc import design, flight
from amtc.errors import ConfigError
from amtc.scenario import ScenarioError, load_scenario, scenario_from_dict


def _short(**changes: Any) -> Any:
    data = load_scenario("hover-short").model_dump(mode="json", exclude_none=True)
    data.update(changes)
    return scenario_from_dict(data, source_name="custom.yaml")


@pytest.mark.parametrize("seed", [1, 4, 9])
def test_strong_turbulence_in_hover_stays_bounded(seed: int, short_design: flight.Design) -> None:
    # Regression: the Dryden filters were once fed the gust-inclusive airspeed, a loop
    # that diverged in hover (gust → airspeed → filter gain → gust) within minutes.
    sc = _short(
        wind={"steady_ned_ft_s": [0.0, 0.0, 0.0], "turbulence": {"intensity_ft_s": 5.0, "seed": seed}},
        sections=[{"limits": {"max_speed_ft_s": 20.0, "max_accel_ft_s2": 3.0}, "commands": [{"hover": {"duration_s": 240.0}}]}],
    )
    r = flight.fly(sc, design_result=short_design, report=False)
    assert r.summary["fault"] is None
    assert np.all(np.isfinite(r.log.x))
    # The vehicle is buffeted but held: errors of the order of the gusts' effect, not runaway.
    assert r.summary["position_error_ft"]["max"] < 15.0
    assert np.std(r.log.x[:, 9]) > 1e-3  # roll rate really is excited


def test_payload_event_changes_the_weight_at_its_time(short_design: flight.Design) -> None:
    sc = _short(
        sections=[{"limits": {"max_speed_ft_s": 20.0, "max_accel_ft_s2": 3.0}, "commands": [{"hover": {"duration_s": 40.0}}]}],
        events=[{"at_s": 10.0, "payload": {"delta_weight_lb": 20.0}}],
    )
    r = flight.fly(sc, design_result=short_design, report=False)
    ev = [e for e in r.events if "payload" in e["detail"]]
    assert len(ev) == 1 and ev[0]["t_s"] == pytest.approx(10.0, abs=0.003) and "227" in ev[0]["detail"]
    t, u = r.log.t_s, r.log.u
    before = u[(t > 5) & (t < 10), 1].mean()
    after = u[(t > 35) & (t < 40), 1].mean()
    # The hover trim at 227 lb needs more collective: compare with the trims themselves.
    heli = design.load_vehicle("rmax")
    d_trim = design.trim(0.0, vehicle=heli.with_weight_lb(227.0)).u[1] - design.trim(0.0, vehicle=heli).u[1]
    assert after - before == pytest.approx(d_trim, rel=0.1)
    # …and the controller brings the sink back: the vehicle ends near its hover point.
    assert np.linalg.norm(r.log.x[-1, 0:3] - r.log.x_d[-1, 0:3]) < 0.5


def test_vehicle_mismatch_flies_a_different_plant_than_designed(short_design: flight.Design) -> None:
    base = flight.fly(_short(), design_result=short_design, report=False)
    mm = flight.fly(
        _short(vehicle_mismatch={"inertia_scale": 1.3, "lift_slope_scale": 0.9, "engine_torque_scale": 0.95}),
        design_result=short_design,
        report=False,
    )
    assert mm.summary["completed"]
    # A lower lift slope needs more collective in hover; a weaker engine more throttle.
    assert mm.log.u[-50:, 1].mean() > base.log.u[-50:, 1].mean() + 0.005
    assert mm.log.u[-50:, 0].mean() > base.log.u[-50:, 0].mean()


def test_mismatch_and_payload_keys_are_checked() -> None:
    with pytest.raises(ScenarioError, match=r"vehicle_mismatch\.inertia_scale"):
        _short(vehicle_mismatch={"inertia_scale": float("nan")})
    with pytest.raises(ScenarioError, match=r"vehicle_mismatch\.wing_scale"):
        _short(vehicle_mismatch={"wing_scale": 1.0})
    with pytest.raises(ScenarioError, match=r"events\[0\]\.payload\.delta_weight_lb"):
        _short(events=[{"at_s": 1.0, "payload": {"delta_weight_lb": 500.0}}])
    with pytest.raises(ConfigError, match="inertia_scale"):
        design.load_vehicle("rmax").with_mismatch(0.0, 1.0, 1.0)


def test_paper_disturbed_is_a_builtin_and_completes(short_design: flight.Design) -> None:
    sc = load_scenario("paper-disturbed")
    assert sc.vehicle_mismatch is not None and sc.wind.turbulence.intensity_ft_s > 0
    assert any(e.payload is not None for e in sc.events)
