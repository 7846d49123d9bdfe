"""The ``amtc`` command line (typer): a thin layer over the Python API.

Exit status: 0 success; 1 a flight that failed or a trim that does not exist; 2 a bad
scenario, file or option (one-line error on standard error); 3 an internal error (a bug:
one line on standard error, never a traceback). Options are checked by type and range
before any work (:mod:`amtc.cli.options`).
"""

from __future__ import annotations

import gc

# The cyclic garbage collector is paused while this module's imports run (numpy, typer,
# pydantic: some 100 000 objects, each pass of the collector over the growing heap is
# wasted work here) and turned back on at the module's end; `amtc fly` pauses it for
# its start-up too (:class:`_StartUpGc`).
_GC_ON_AT_IMPORT = gc.isenabled()
gc.disable()

import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable, Sequence  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import typer  # noqa: E402

from amtc.cli import options as opt  # noqa: E402
from amtc.errors import AmtcError, ConfigError, InfeasibleError  # noqa: E402
from amtc.inputs import one_line  # noqa: E402

app = opt.GuardedTyper(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False, help="amtc: adaptive mode transition control for rotary-wing UAVs.")

from amtc.cli.support import show_flags_as_flags, show_warnings_as_lines  # noqa: E402

show_flags_as_flags()  # `--json`, not `--json <bool>`
show_warnings_as_lines()  # `amtc: warning: …` on standard error


def _fail(exc: Exception, code: int) -> None:
    typer.echo(f"amtc: error: {one_line(str(exc), 600)}", err=True)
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
    opt.number("--speed", speed, lo=0.0, hi=500.0)
    opt.number("--heading", heading, lo=-360.0, hi=360.0)
    opt.number("--climb", climb, lo=-50.0, hi=50.0)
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
    dt: float | None = typer.Option(None, "--dt", help="Also print the zero-order-hold (Phi, Gamma) at this sample time, s."),
    vehicle: str = typer.Option("rmax", "--vehicle", help="Built-in vehicle name or vehicle TOML file."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
    full: bool = typer.Option(False, "--full", help="The truth model with its hidden states (flapping, bar, servos, gyro, governor)."),
) -> None:
    """Linearize about the trim at a speed: continuous A, B and the eigenvalues of A."""
    opt.number("--speed", speed, lo=0.0, hi=500.0)
    opt.number("--heading", heading, lo=-360.0, hi=360.0)
    opt.number("--dt", dt, lo=0.0, hi=1.0, lo_open=True)
    from amtc import design
    from amtc.design import analysis

    try:
        tr = design.trim(speed, heading_deg=heading, vehicle=vehicle)
        if full:
            A, B = analysis.linearize_full(tr.x, tr.u, vehicle=vehicle)
        else:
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
        "state_names": analysis.full_state_names(vehicle) if full else list(design.STATE_NAMES),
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
    _print_matrix(f"A at {speed:g} ft/s (continuous)", A, design.STATE_NAMES, design.STATE_NAMES)
    _print_matrix(f"B at {speed:g} ft/s (continuous)", B, design.STATE_NAMES, design.INPUT_NAMES)
    if dt is not None:
        _print_matrix(f"Phi at dt = {dt:g} s", np.asarray(out["Phi"]), design.STATE_NAMES, design.STATE_NAMES)
        _print_matrix(f"Gamma at dt = {dt:g} s", np.asarray(out["Gamma"]), design.STATE_NAMES, design.INPUT_NAMES)
    typer.echo(f"eigenvalues of A at {speed:g} ft/s:")
    for re, im in out["eigenvalues"]:
        typer.echo(f"  {re:+.4f} {im:+.4f}j")


def _print_matrix(title: str, M: np.ndarray, rows: Sequence[str], cols: Sequence[str]) -> None:
    """A matrix as a rich table with its row and column names (wide: rich folds it to the terminal)."""
    from rich.console import Console
    from rich.table import Table

    t = Table(title=title, box=None, pad_edge=False)
    t.add_column("")
    for c in cols:
        t.add_column(c, justify="right")
    for name, row in zip(rows, M):
        t.add_row(name, *[f"{v:.4g}" for v in row])
    Console(width=max(200, 12 * (len(cols) + 2))).print(t)


@app.command()
def hold(
    speed: float = typer.Option(..., "--speed", help="Trim speed to hold, ft/s."),
    seconds: float = typer.Option(20.0, "--seconds", help="Flight time, s."),
    heading: float = typer.Option(0.0, "--heading", help="Heading to hold, deg."),
    offset_ft: float = typer.Option(5.0, "--offset-ft", help="Start position error, ft (split equally on the three axes)."),
    heading_error_deg: float = typer.Option(5.0, "--heading-error-deg", help="Start heading error, deg (start heading = heading − E)."),
    speed_error_ft_s: float = typer.Option(2.0, "--speed-error-ft-s", help="Start speed error along the heading, ft/s."),
    dt: float = typer.Option(0.02, "--dt", help="Control period, s."),
    vehicle: str = typer.Option("rmax", "--vehicle", help="Built-in vehicle name or vehicle TOML file."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """Fly the nonlinear plant under one speed's local LQR from a perturbed start."""
    opt.number("--speed", speed, lo=0.0, hi=500.0)
    opt.number("--seconds", seconds, lo=0.0, hi=3600.0, lo_open=True)
    opt.number("--heading", heading, lo=-360.0, hi=360.0)
    opt.number("--offset-ft", offset_ft, lo=0.0, hi=1000.0)
    opt.number("--heading-error-deg", heading_error_deg, lo=-180.0, hi=180.0)
    opt.number("--speed-error-ft-s", speed_error_ft_s, lo=-100.0, hi=100.0)
    opt.number("--dt", dt, lo=0.0, hi=0.1, lo_open=True)
    from amtc.design import hold as hold_mod

    try:
        res = hold_mod.fly_hold(
            speed,
            seconds=seconds,
            heading_deg=heading,
            offset_ft=offset_ft,
            heading_error_deg=heading_error_deg,
            speed_error_ft_s=speed_error_ft_s,
            dt=dt,
            vehicle=vehicle,
        )
    except InfeasibleError as exc:
        _fail(exc, 1)
    except AmtcError as exc:
        _fail(exc, 2)
    d = res.to_dict()
    if as_json:
        _print_json(d)
        return
    from rich.console import Console
    from rich.table import Table

    t = Table(title=f"Hold of the {speed:g} ft/s trim under its local LQR, {d['seconds']:g} s "
                    f"(start {offset_ft:g} ft, {heading_error_deg:g}°, {speed_error_ft_s:g} ft/s off)")
    t.add_column("error")
    t.add_column("final", justify="right")
    t.add_column("max", justify="right")
    for key, label in (("position_ft", "position (ft)"), ("speed_ft_s", "speed (ft/s)"), ("heading_deg", "heading (°)")):
        t.add_row(label, f"{d['final'][key]:.4g}", f"{d['max'][key]:.4g}")
    t.add_row("saturated fraction", f"{d['saturated_fraction']:.3f}", "")
    Console().print(t)


@app.command()
def scenarios() -> None:
    """List the built-in scenarios."""
    from amtc.scenario import builtin_scenarios, load_scenario

    names = builtin_scenarios()
    width = max((len(n) for n in names), default=0)
    for name in names:
        sc = load_scenario(name)
        typer.echo(f"{name:<{width}}  {sc.description or ''}".rstrip())


def _design_with_progress(sc, *, design: Path | None, quiet: bool):
    """The scenario's design (file, cache or designed now), with a bar while it is designed."""
    from amtc.cli import progress as prog
    from amtc.flight import get_design

    with prog.bar(f"designing {sc.name}", None, quiet=quiet) as bar:
        return get_design(sc, design_path=design, progress=lambda done, total: bar.update(done, total=total))


class _StartUpGc:
    """The garbage collector paused for ``amtc fly``'s start-up (the flight's modules, the
    scenario, the cached design: the heap grows from nothing to a few hundred thousand
    objects, and every pass of the collector over it finds nothing to free). Before the
    flight, :meth:`resume` freezes what exists then out of the collector's passes
    (``gc.freeze``: those objects live as long as the command anyway) and turns the
    collector back on, so the flight and the rest of the command collect as usual;
    :meth:`close` undoes both (an in-process caller such as a test gets its collector
    back as it was). Measured in docs/performance.md (session 9)."""

    def __init__(self) -> None:
        self._was_on = gc.isenabled()
        self._frozen = False
        gc.disable()

    def resume(self) -> None:
        if self._was_on and not gc.isenabled():
            gc.freeze()
            self._frozen = True
            gc.enable()

    def close(self) -> None:
        self.resume()
        if self._frozen:
            gc.unfreeze()
            self._frozen = False


def _report_worker(out: Path, log_format: str):
    """The process that draws ``amtc fly``'s report (:class:`amtc.flight.reportproc.ReportWorker`),
    forked before the flight's modules are imported. (The scratch CSV of an MCAP-only flight
    stays for the parent to draw from if the worker fails; the parent removes it.)"""
    from amtc.flight.reportproc import ReportWorker

    def draw(context, summary, events) -> None:
        from amtc.flight import write_report_from_files

        sc, dsg = context
        write_report_from_files(out, sc, dsg, summary, events, log_format=log_format, remove_scratch=False)

    return ReportWorker(draw)


def _fly_with_progress(
    scenario: str, *, out: Path, controller: str | None, seed: int | None, quiet: bool, design: Path | None = None,
    adapt: bool | None = None, plant_adapt: bool | None = None, log_format: str = "both", on_advance=None,
    report: bool = True, worker=None, before_flight: Callable[[], None] | None = None,
):
    """Fly with a bar that follows the mission's expected duration (not the duration limit).
    The log streams to ``out`` during the flight and is not kept in memory; the report is
    drawn from the file afterwards (a spinner meanwhile). ``before_flight`` is called once
    the scenario and the design are loaded, just before the flight starts."""
    import dataclasses

    if report and worker is None:
        worker = _report_worker(out, log_format)
    from amtc.cli import progress as prog
    from amtc.flight import REPORT_SCRATCH_CSV, parse_controller, write_report_from_files
    from amtc.flight import fly as fly_fn
    from amtc.scenario import load_scenario

    try:
        sc = load_scenario(scenario)
        parse_controller(controller or sc.controller)  # a bad --controller fails before the design
        dsg = _design_with_progress(sc, design=design, quiet=quiet)
        if worker is not None:
            worker.context((sc, dsg))
        expected = prog.expected_flight_s(sc)
        if before_flight is not None:
            before_flight()
        with prog.bar(f"flying {sc.name}", expected, unit="seconds", quiet=quiet) as bar:

            def cb(t: float, total: float) -> None:
                # A flight that runs past the estimate grows the total rather than sit at 100 %.
                bar.update(t, total=min(max(expected, t + 2.0), total))

            res = fly_fn(sc, controller=controller, seed=seed, out_dir=out, report=False, progress=cb, design_result=dsg,
                         adapt=adapt, plant_adapt=plant_adapt, on_advance=on_advance, log_format=log_format,
                         keep_log=False, report_scratch=report, on_csv_closed=None if worker is None else worker.start)
            bar.update(res.summary["flight_time_s"], total=res.summary["flight_time_s"])
        if report:
            with prog.status(f"writing {out / 'report.html'}", quiet=quiet):
                # Drawn by the worker; whatever it did not do is done here.
                if worker is None or not worker.finish():
                    write_report_from_files(out, sc, dsg, res.summary, res.events, log_format=log_format)
    finally:
        if worker is not None:
            worker.finish()
            if report:
                (out / REPORT_SCRATCH_CSV).unlink(missing_ok=True)
    return dataclasses.replace(res, out_dir=out)


def _summary_line(s: dict, wall_s: float | None = None) -> str:
    """The one-line summary; ``wall_s`` is the whole command's wall time (design, flight,
    outputs), the flight's own is in summary.json."""
    pe = s["position_error_ft"]
    return (
        f"{s['scenario']} with {s['controller']}: {'completed' if s['completed'] else 'NOT completed'}; "
        f"tasks {s['tasks']['succeeded']}/{s['tasks']['total']} succeeded; "
        f"position error rms {pe['rms']:.2f} ft, max {pe['max']:.2f} ft; "
        f"flight {s['flight_time_s']:.1f} s in {s['wall_time_s'] if wall_s is None else wall_s:.1f} s wall"
        + (f"; reason: {s['reason']}" if s.get("reason") else "")
    )


@app.command()
def fly(
    scenario: str = typer.Argument(..., help="Built-in scenario name (see `amtc scenarios`) or a scenario YAML file."),
    out: Path = typer.Option(Path("out"), "--out", help="Output directory."),
    controller: str | None = typer.Option(None, "--controller", help="Controller implementation (overrides the scenario)."),
    seed: int | None = typer.Option(None, "--seed", help="Turbulence seed (overrides the scenario)."),
    design: Path | None = typer.Option(None, "--design", help="Design file from `amtc design` (default: design and cache)."),
    distributed: bool = typer.Option(False, "--distributed", help="One process per component over Zenoh (loopback), paced by the wall clock."),
    speed_up: float | None = typer.Option(None, "--speed-up", help="With --distributed: simulated seconds per wall second (default 1)."),
    auth: str | None = typer.Option(None, "--auth", help="With --distributed: Zenoh user/password on every link (default on: per-role passwords, mutual TLS and access control; '0' = off, or a password file)."),
    tls: str | None = typer.Option(None, "--tls", help="With --distributed: mutual TLS on every link (default: on with --auth; '0' = off, or a certificate directory)."),
    quiet: bool = typer.Option(False, "--quiet", help="No progress bar."),
    adapt: bool | None = typer.Option(None, "--adapt/--no-adapt", help="Control adaptation on/off at the start (amtc; default: the scenario's)."),
    plant_adapt: bool | None = typer.Option(None, "--plant-adapt/--no-plant-adapt", help="Plant adaptation on/off at the start (amtc; default: the scenario's)."),
    log_format: str = typer.Option("both", "--log", help="Flight log format: csv, mcap (Foxglove) or both."),
    no_report: bool = typer.Option(False, "--no-report", help="Skip report.html and its plots (log, events and summary only)."),
    mavlink: str | None = typer.Option(None, "--mavlink", help="Stream MAVLink 2 telemetry live, e.g. udpout:127.0.0.1:14550 (QGroundControl); paced by --speed-up."),
    realtime: bool = typer.Option(False, "--realtime", help="With --mavlink: pace the flight to the wall clock (--speed-up 1)."),
    home: str | None = typer.Option(None, "--home", help="Geodetic home LAT,LON,ALT_FT of the NED origin for --mavlink (default: the scenario's home, else Georgia Tech)."),
) -> None:
    """Fly a scenario (YAML, built-in name, or a QGroundControl .plan / QGC WPL file) in simulation;
    write log.csv, log.mcap, events.csv, summary.json and report.html.

    Exit status 0 when the flight completed, 1 when it failed (outputs still written),
    2 for a bad scenario or option.
    """
    t0 = time.perf_counter()
    opt.output_dir("--out", out)
    opt.input_file("--design", design, "design")
    opt.number("--seed", seed, lo=0, hi=2**64, hi_open=True)
    opt.number("--speed-up", speed_up, lo=0.0, hi=100.0, lo_open=True)
    if not distributed:
        opt.only_with("--distributed", {"--speed-up": speed_up is not None, "--auth": auth is not None,
                                        "--tls": tls is not None})
    speed_up = 1.0 if speed_up is None else speed_up
    start_up = _StartUpGc()
    worker = None
    try:
        # The report's process is forked first (before the flight's modules are imported and
        # while no other thread runs): it imports matplotlib while this one prepares and flies.
        worker = _report_worker(out, log_format) if not (no_report or distributed) else None
        from amtc.cli.interop import check_log_format, mavlink_stream

        check_log_format(log_format)
        stream = mavlink_stream(scenario, mavlink, realtime=realtime, speed_up=speed_up, home=home,
                                distributed=distributed)
        if distributed:
            from amtc.distributed import fly_distributed
            from amtc.flight import get_design
            from amtc.scenario import load_scenario

            sc = load_scenario(scenario)
            dsg = get_design(sc, design_path=design)
            start_up.resume()
            res = fly_distributed(
                sc, controller=controller, seed=seed, out_dir=out, speed_up=speed_up, report=not no_report,
                design_result=dsg,
                auth=None if auth is None else {"1": True, "0": False}.get(auth, auth),
                tls=None if tls is None else {"1": True, "0": False}.get(tls, tls), log_format=log_format,
            )
        else:
            try:
                res = _fly_with_progress(scenario, out=out, controller=controller, seed=seed, quiet=quiet or stream is not None,
                                         design=design, adapt=adapt, plant_adapt=plant_adapt, log_format=log_format,
                                         on_advance=None if stream is None else stream.feed, report=not no_report,
                                         worker=worker, before_flight=start_up.resume)
            finally:
                if stream is not None:
                    stream.close()
    except AmtcError as exc:
        _fail(opt.named(scenario, exc), 2)
    finally:
        start_up.close()
        if worker is not None:
            worker.finish()  # (after a failure: the worker is stopped)
    typer.echo(_summary_line(res.summary, time.perf_counter() - t0))
    if not no_report:
        typer.echo(f"report: {out / 'report.html'}")
    # Every output is written and closed, the report's process reaped, the log writer's
    # thread joined: the console script may leave without the interpreter's teardown.
    global _DONE_IN_PROCESS
    _DONE_IN_PROCESS = not distributed
    if not res.completed:
        raise typer.Exit(1)


@app.command()
def component(
    name: str = typer.Argument(..., help="Component: high_level, mid_level, controller, adaptation or vehicle."),
    config: Path = typer.Option(..., "--config", help="Run file written by the supervisor of a distributed flight."),
    listen: list[str] | None = typer.Option(None, "--listen", help="Zenoh endpoint to listen on (tcp/127.0.0.1:PORT), repeatable."),
    connect: list[str] | None = typer.Option(None, "--connect", help="Zenoh endpoint to connect to, repeatable."),
) -> None:
    """Run one component of a distributed flight by itself (so components can sit on different machines)."""
    from amtc.distributed import run_component

    opt.input_file("--config", config, "run")

    try:
        code = run_component(name, config, listen=listen, connect=connect)
    except AmtcError as exc:
        _fail(exc, 2)
    raise typer.Exit(code)


@app.command(name="design")
def design_cmd(
    scenario: str = typer.Argument(..., help="Built-in scenario name or scenario YAML file."),
    output: Path = typer.Option(..., "-o", "--output", help="Design file to write (JSON)."),
    quiet: bool = typer.Option(False, "--quiet", help="No progress bar."),
) -> None:
    """Design a scenario off line (trims, LQR gains, memberships, ACMs) and write the design file."""
    from amtc.cli import progress as prog
    from amtc.design import file as designfile
    from amtc.flight import design_for
    from amtc.scenario import load_scenario

    opt.output_file("-o/--output", output, replaces="amtc-design")
    try:
        sc = load_scenario(scenario)
        with opt.naming(sc.source), prog.bar(f"designing {sc.name}", None, quiet=quiet) as bar:
            dsg = design_for(sc, progress=lambda done, total: bar.update(done, total=total))
        designfile.save(output, dsg.to_dict())
    except InfeasibleError as exc:
        _fail(exc, 1)
    except AmtcError as exc:
        _fail(exc, 2)
    names = ", ".join(m["name"] for m in dsg.modes)
    typer.echo(f"design of {scenario} ({names}; {len(dsg.transitions)} transitions) written to {output}")


@app.command()
def compare(
    scenario: str = typer.Argument(..., help="Built-in scenario name or scenario YAML file."),
    controllers: str = typer.Option("amtc,switched,gain-scheduled", "--controllers", help="Comma-separated controller names; amtc:no-adapt / amtc:no-plant-adapt fly amtc without (plant) adaptation."),
    seeds: int = typer.Option(1, "--seeds", min=1, max=100, help="Number of seeds (the scenario's and the ones after it)."),
    out: Path = typer.Option(Path("out/compare"), "--out", help="Output directory for compare.json and compare.png."),
    design: Path | None = typer.Option(None, "--design", help="Design file from `amtc design`."),
    adapt: bool | None = typer.Option(None, "--adapt/--no-adapt", help="Control adaptation on/off at the start for every amtc run without a suffix."),
    plant_adapt: bool | None = typer.Option(None, "--plant-adapt/--no-plant-adapt", help="Plant adaptation on/off at the start for every amtc run without a suffix."),
    quiet: bool = typer.Option(False, "--quiet", help="No progress bar."),
) -> None:
    """Fly a scenario with several controllers, same design and seeds; print and write the figures side by side."""
    from amtc import _core
    from amtc.cli import progress as prog
    from amtc.flight import parse_controller
    from amtc.flight.compare import compare as compare_fn
    from amtc.flight.compare import print_table

    names = opt.nonempty_list("--controllers", controllers)
    opt.output_dir("--out", out)
    opt.input_file("--design", design, "design")
    for c in names:
        if c.partition(":")[0] not in _core.CONTROLLERS:
            _fail(ConfigError(f"--controllers: {c!r} is not a controller; one of {', '.join(_core.CONTROLLERS)}"), 2)
        try:
            parse_controller(c)
        except ConfigError as exc:
            _fail(exc, 2)
    try:
        from amtc.scenario import load_scenario

        sc = load_scenario(scenario)
        dsg = _design_with_progress(sc, design=design, quiet=quiet)
        with prog.bar(f"comparing on {sc.name}", len(names) * seeds, quiet=quiet) as bar:
            result = compare_fn(sc, names, seeds=seeds, out_dir=out, design_path=design, adapt=adapt, plant_adapt=plant_adapt,
                                progress=lambda done, total: bar.update(done, total=total), design_result=dsg)
    except AmtcError as exc:
        _fail(opt.named(scenario, exc), 2)
    print_table(result)
    typer.echo(f"written: {out / 'compare.json'}, {out / 'compare.png'}")


@app.command()
def demo(out: Path = typer.Option(Path("out"), "--out", help="Output directory.")) -> None:
    """Hold each mode under its local LQR, fly the paper mission with amtc, compare the controllers."""
    opt.output_dir("--out", out)
    from rich.console import Console
    from rich.table import Table

    from amtc.design import hold as hold_mod

    console = Console()
    t = Table(title="Local LQR holds on the nonlinear plant (start 5 ft, 5°, 2 ft/s off; 20 s)")
    for col in ("mode", "final pos (ft)", "final speed (ft/s)", "final heading (°)", "max pos (ft)", "saturated"):
        t.add_column(col, justify="right")
    for name, v in (("hover", 0.0), ("fwd20", 20.0), ("fwd50", 50.0)):
        r = hold_mod.fly_hold(v).to_dict()
        f, m = r["final"], r["max"]
        t.add_row(name, f"{f['position_ft']:.3f}", f"{f['speed_ft_s']:.3f}", f"{f['heading_deg']:.3f}",
                  f"{m['position_ft']:.2f}", f"{r['saturated_fraction']:.3f}")
    console.print(t)
    from amtc.flight.compare import compare as compare_fn
    from amtc.flight.compare import print_table

    try:
        res = _fly_with_progress("paper", out=out, controller="amtc", seed=None, quiet=False)
        cmp = compare_fn("paper", ["amtc", "switched", "gain-scheduled", "hover-lqr"], out_dir=out / "compare")
    except AmtcError as exc:
        _fail(exc, 2)
    console.print(_summary_line(res.summary))
    print_table(cmp)
    console.print(f"report: {(out / 'report.html').resolve()}")
    console.print(f"comparison: {(out / 'compare' / 'compare.json').resolve()}, {(out / 'compare' / 'compare.png').resolve()}")
    if not res.completed:
        raise typer.Exit(1)


# The bus commands (`amtc cmd …`, `amtc monitor`) of distributed flights.
from amtc.cli.bus import register as _register_bus  # noqa: E402

_register_bus(app)
# `amtc campaign`: Monte-Carlo campaigns on a Dask cluster.
from amtc.cli.campaign import register as _register_campaign  # noqa: E402

_register_campaign(app)

# QGroundControl missions (`amtc import`).
from amtc.cli.interop import register as _register_interop  # noqa: E402

_register_interop(app)

# `amtc margins`, `amtc validate` (truth-model analysis, issue 10).
from amtc.cli.analysis import register as _register_analysis  # noqa: E402

_register_analysis(app)


if _GC_ON_AT_IMPORT:
    gc.enable()  # (paused for this module's imports, above)

#: Set by an in-process ``amtc fly`` once its outputs are complete (see :func:`main`).
_DONE_IN_PROCESS = False


def main() -> None:  # pragma: no cover - console entry point
    """The ``amtc`` console script: one-line errors for bad options too (exit status 2).

    After an in-process ``amtc fly`` (its files closed, no thread or child left) the
    process ends with ``os._exit`` once standard output and error are flushed: the
    interpreter's teardown (freeing some 40 000 objects and 400 modules one by one) took
    0.1–0.2 s of the command's wall time and has nothing left to do for it."""
    code = opt.run(app)
    if _DONE_IN_PROCESS:
        import os

        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    sys.exit(code)


if __name__ == "__main__":  # pragma: no cover
    main()
