"""Shared fixtures: the built-in vehicle, cached trims and flight designs, a CLI runner.

Designs and trims are cached per session: the design step of a flight (a trim,
linearization and dlqr per mode plus the trim schedule) is the expensive part of a
test flight, and every flight of one scenario family can share it.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import pytest
from amtc import design, flight
from amtc.scenario import load_scenario
from typer.testing import CliRunner

#: The ``amtc`` console script of the interpreter running the tests (``.venv/bin/amtc``).
AMTC_EXE = Path(sys.executable).parent / "amtc"


@pytest.fixture(scope="session")
def heli() -> Any:
    """The built-in RMax-class helicopter."""
    return design.load_vehicle("rmax")


@pytest.fixture(scope="session")
def hover_trim(heli: Any) -> design.Trim:
    """Hover trim at the built-in weight (207 lb)."""
    return design.trim(0.0, vehicle=heli)


@pytest.fixture(scope="session")
def level_trims(heli: Any) -> dict[float, design.Trim]:
    """Level-flight trims at 0, 5, …, 70 ft/s, heading 0."""
    return {float(v): design.trim(float(v), vehicle=heli) for v in range(0, 75, 5)}


@pytest.fixture(scope="session")
def paper_design() -> flight.Design:
    """The designed modes and trim schedule of the built-in ``paper`` scenario."""
    return flight.design_for(load_scenario("paper"))


@pytest.fixture(scope="session")
def short_design() -> flight.Design:
    """The designed modes and trim schedule of the built-in ``hover-short`` scenario
    (the default modes; shared by the small scenarios built from it)."""
    return flight.design_for(load_scenario("hover-short"))


@pytest.fixture(scope="session")
def amtc_exe() -> Path:
    """Path of the ``amtc`` console script (for runs in a separate process)."""
    assert AMTC_EXE.is_file(), f"{AMTC_EXE}: console script not installed (make build)"
    return AMTC_EXE


@pytest.fixture()
def cli() -> CliRunner:
    """Typer's in-process runner for the ``amtc`` app (stdout and stderr separate)."""
    return CliRunner()


@pytest.fixture(scope="session", autouse=True)
def _private_design_cache(tmp_path_factory: pytest.TempPathFactory) -> None:
    """Keep the design cache of `amtc fly` inside the test session (never in ~/.cache);
    subprocesses inherit it through the environment."""
    import os

    os.environ["AMTC_CACHE_DIR"] = str(tmp_path_factory.mktemp("amtc-cache"))
