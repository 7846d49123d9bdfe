"""The ``amtc`` command line (typer): a thin layer over the Python API.

Exit status: 0 success; 1 a flight that failed or a trim that does not exist; 2 a bad
scenario, file or option (one-line error on standard error).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Optional

import numpy as np
import typer

from amtc.errors import AmtcError, ConfigError, InfeasibleError

app = typer.Typer(add_completion=False, no_args_is_help=True, help="amtc: adaptive mode transition control for rotary-wing UAVs.")


def _fail(exc: Exception, code: int) -> None:
    typer.echo(f"amtc: error: {exc}", err=True)
    raise typer.Exit(code)


def _print_json(obj: dict) -> None:
    typer.echo(json.dumps(obj, indent=None, allow_nan=False))


@app.command()
def trim(
    speed: float = typer.Option(0.0, "--speed", help="Level-flight speed, ft/s (0 = hover)."),
    heading: float = typer.Option(0.0, "--heading", help="Heading, deg."),
    climb: float = typer.Option(0.0, "--climb", help="Climb rate, ft/s (positive up)."),
    vehicle: str = typer.Option("rmax", "--vehicle", help="Built-in vehicle name or vehicle TOML file."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """Trim the helicopter in steady flight and print the trim state and actuators."""
    from amtc import design

    try:
        tr = design.trim(speed, heading_deg=heading, climb_ft_s=climb, vehicle=vehicle)
    except InfeasibleError as exc:
        _fail(exc, 1)
    except (ConfigError, AmtcError) as exc:
        _fail(exc, 2)
    if as_json:
        _print_json(tr.to_dict())
        return
    from rich.console import Console
    from rich.table import Table

    t = Table(title=f"Trim at {speed:g} ft/s, heading {heading:g}°, climb {climb:g} ft/s")
    t.add_column("quantity")
    t.add_column("value", justify="right")
    for name, v in zip(design.STATE_NAMES, tr.x):
        t.add_row(name, f"{v:.6g}")
    for name, v in zip(design.INPUT_NAMES, tr.u):
        t.add_row(name, f"{v:.6g}")
    t.add_row("shaft power (hp)", f"{tr.power_hp:.3f}")
    t.add_row("residual (scaled)", f"{tr.residual:.2e}")
    Console().print(t)


@app.command()
def linearize(
    speed: float = typer.Option(0.0, "--speed", help="Level-flight speed of the trim, ft/s."),
    heading: float = typer.Option(0.0, "--heading", help="Heading, deg."),
    dt: Optional[float] = typer.Option(None, "--dt", help="Also print the zero-order-hold (Phi, Gamma) at this sample time, s."),
    vehicle: str = typer.Option("rmax", "--vehicle", help="Built-in vehicle name or vehicle TOML file."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """Linearize about the trim at a speed: continuous A, B and the eigenvalues of A."""
    from amtc import design

    try:
        tr = design.trim(speed, heading_deg=heading, vehicle=vehicle)
        A, B = design.linearize(tr.x, tr.u, vehicle=vehicle)
    except InfeasibleError as exc:
        _fail(exc, 1)
    except AmtcError as exc:
        _fail(exc, 2)
    eig = np.linalg.eigvals(A)
    eig = eig[np.lexsort((eig.imag, eig.real))]
    out = {
        "speed_ft_s": speed,
        "A": A.tolist(),
        "B": B.tolist(),
        "eigenvalues": [[float(e.real), float(e.imag)] for e in eig],
        "state_names": list(design.STATE_NAMES),
        "input_names": list(design.INPUT_NAMES),
    }
    if dt is not None:
        Phi, Gamma = design.discretize(A, B, dt)
        out["dt_s"] = dt
        out["Phi"] = Phi.tolist()
        out["Gamma"] = Gamma.tolist()
    if as_json:
        _print_json(out)
        return
    typer.echo(f"eigenvalues of A at {speed:g} ft/s:")
    for re, im in out["eigenvalues"]:
        typer.echo(f"  {re:+.4f} {im:+.4f}j")


def main() -> None:  # pragma: no cover - console entry point
    app()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(app())
