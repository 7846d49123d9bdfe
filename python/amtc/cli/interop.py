"""The command-line side of the interoperability features: ``amtc import`` (QGroundControl
plans to scenario YAML) and the checks behind ``amtc fly --log/--mavlink/--home``."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import typer

from amtc.errors import AmtcError, ConfigError


def check_log_format(log_format: str) -> str:
    """``--log``: one of csv, mcap, both.

    Raises
    ------
    ConfigError
        Anything else.
    """
    from amtc.flight import LOG_FORMATS

    if log_format not in LOG_FORMATS:
        raise ConfigError(f"--log = {log_format!r}: one of {', '.join(LOG_FORMATS)}")
    return log_format


def parse_home(text: str) -> Any:
    """``--home LAT,LON,ALT_FT`` as a :class:`amtc.scenario.geodetic.Home`.

    Raises
    ------
    ConfigError
        Not three finite numbers in range.
    """
    from amtc.scenario.geodetic import Home

    parts = text.split(",")
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        vals = []
    if len(vals) != 3 or not all(math.isfinite(v) for v in vals):
        raise ConfigError(f"--home = {text!r}: expected LAT_DEG,LON_DEG,ALT_FT (three numbers)")
    try:
        return Home(*vals)
    except ValueError as exc:
        raise ConfigError(f"--home = {text!r}: {exc}") from None


def mavlink_stream(scenario: str, url: str | None, *, realtime: bool, speed_up: float, home: str | None,
                   distributed: bool) -> Any:
    """The :class:`amtc.flight.mavlink.MavlinkStream` of ``amtc fly --mavlink``, or None without it.

    Raises
    ------
    ConfigError
        A bad URL, home or speed-up, or ``--mavlink`` with ``--distributed``.
    """
    if url is None:
        if realtime:
            raise ConfigError("--realtime paces a --mavlink stream; give --mavlink too")
        return None
    if distributed:
        raise ConfigError("--mavlink streams in-process flights; fly without --distributed (or watch with amtc monitor)")
    from amtc.flight.mavlink import MavlinkStream, check_url
    from amtc.scenario import load_scenario
    from amtc.scenario.geodetic import DEFAULT_HOME, Home

    check_url(url)
    pace = 1.0 if realtime else speed_up
    if not (pace > 0 and pace <= 100):
        raise ConfigError(f"--speed-up = {speed_up}: must be in (0, 100]")
    if home is not None:
        h = parse_home(home)
    else:
        sc = load_scenario(scenario)
        h = Home(sc.home.lat_deg, sc.home.lon_deg, sc.home.alt_ft) if sc.home is not None else Home(*DEFAULT_HOME)
    return MavlinkStream(url, h, speed_up=pace)


def register(app: typer.Typer) -> None:
    """Add ``amtc import`` to the command line."""

    @app.command(name="import")
    def import_cmd(
        plan: Path = typer.Argument(..., help="QGroundControl .plan file (or QGC WPL 110 text file)."),
        output: Path = typer.Option(..., "-o", "--output", help="Scenario YAML to write."),
    ) -> None:
        """Import a QGroundControl mission as a scenario file (all items or nothing).

        Exit status 0 when written; 2 when an item is not supported or the file is
        malformed (the message names the item's index and command id; nothing is written).
        """
        from amtc.scenario.qgc import write_scenario_yaml

        try:
            if not plan.is_file():
                raise ConfigError(f"{plan}: no such file")
            data = write_scenario_yaml(output, plan)
        except AmtcError as exc:
            typer.echo(f"amtc: error: {exc}", err=True)
            raise typer.Exit(2) from None
        n = sum(len(s["commands"]) for s in data["sections"])
        typer.echo(f"{plan} -> {output}: {n} mission commands, home {data['home']['lat_deg']:.7f}, "
                   f"{data['home']['lon_deg']:.7f}, {data['home']['alt_ft']:.1f} ft; fence radius "
                   f"{data['geofence']['radius_ft']:.0f} ft")
