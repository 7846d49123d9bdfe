"""``amtc margins`` and ``amtc validate`` (issue 10): loop margins of the local LQRs on the
truth model's full linearization, and the hover derivatives against the identified R-50."""

from __future__ import annotations

import json

import typer

from amtc.errors import AmtcError, InfeasibleError


def _fail(exc: Exception, code: int) -> None:
    typer.echo(f"error: {exc}", err=True)
    raise typer.Exit(code)


def _fmt(v, spec: str) -> str:
    return "∞" if v is None else format(v, spec)


def register(app: typer.Typer) -> None:
    @app.command()
    def margins(
        speed: float = typer.Option(0.0, "--speed", help="Trim speed of the local LQR, ft/s."),
        dt: float = typer.Option(0.02, "--dt", help="Control period, s."),
        vehicle: str = typer.Option("rmax", "--vehicle", help="Built-in vehicle name or vehicle TOML file."),
        as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
    ) -> None:
        """Loop-at-a-time gain and phase margins of the local LQR at each actuator, broken at
        the plant input, on the full (truth-model) linearization with the transport delay."""
        from amtc.design import analysis

        try:
            res = analysis.margins(speed, vehicle=vehicle, dt=dt)
        except InfeasibleError as exc:
            _fail(exc, 1)
        except AmtcError as exc:
            _fail(exc, 2)
        if as_json:
            typer.echo(json.dumps(res))
        else:
            from rich.console import Console
            from rich.table import Table

            t = Table(title=f"loop margins at {speed:g} ft/s ({res['full_states']} states, delay {res['delay_periods']} period(s))")
            for c in ("actuator", "gain margin (dB)", "phase margin (deg)", "crossover (rad/s)"):
                t.add_column(c, justify="right" if c != "actuator" else "left")
            for lp in res["loops"]:
                t.add_row(lp["actuator"], _fmt(lp["gain_margin_db"], ".1f"), _fmt(lp["phase_margin_deg"], ".1f"), _fmt(lp["crossover_rad_s"], ".2f"))
            Console().print(t)
            typer.echo(f"closed loop stable: {res['closed_loop_stable']} (spectral radius {res['spectral_radius']:.4f})")
        if not analysis.meets_margins(res):
            raise typer.Exit(1)

    @app.command()
    def validate(
        name: str = typer.Argument("rmax", help="Built-in vehicle name or vehicle TOML file."),
        as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
    ) -> None:
        """Hover derivatives against the identified Yamaha R-50 (Mettler, Tischler & Kanade,
        CMU-RI-TR-00-03): amtc, reference, ratio."""
        from amtc.design import analysis

        try:
            res = analysis.validate(name)
        except InfeasibleError as exc:
            _fail(exc, 1)
        except AmtcError as exc:
            _fail(exc, 2)
        if as_json:
            typer.echo(json.dumps(res))
            return
        from rich.console import Console
        from rich.table import Table

        t = Table(title=f"{res['vehicle']} at hover against the identified R-50")
        for c in ("derivative", "amtc", "R-50", "ratio"):
            t.add_column(c, justify="right" if c != "derivative" else "left")
        for d in res["derivatives"]:
            t.add_row(d["name"], f"{d['amtc']:.4g}", f"{d['reference']:.4g}", f"{d['ratio']:.2f}")
        Console().print(t)
