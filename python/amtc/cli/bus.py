"""``amtc cmd …`` and ``amtc monitor``: commands to, and a live view of, a running
distributed flight (``amtc fly SCENARIO --distributed``) over its Zenoh bus.

The flight is found through the discovery file its supervisor writes (see
:mod:`amtc.distributed.client`; ``--bus FILE`` to give one, ``--vehicle`` to pick the
default file of another vehicle) or explicit ``--connect`` endpoints. Exit status: 0
acknowledged and applied, 1 refused by the component or not acknowledged in time (one
line on standard error), 2 a bad file or option.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import typer

from amtc.cli import options as opt
from amtc.errors import AmtcError, ConfigError
from amtc.inputs import one_line
from amtc.schema import EULER, IX, POS, VEL

cmd_app = opt.GuardedTyper(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False,
                      help="Send a run-time command to a running distributed flight and wait for its acknowledgement.")

_BUS = typer.Option(None, "--bus", help="Bus file of the flight (default: the one the supervisor writes for --vehicle).")
_CONNECT = typer.Option(None, "--connect", help="Endpoint of a flight process (tcp/127.0.0.1:PORT), repeatable; instead of the bus file.")
_VEHICLE = typer.Option("rmax", "--vehicle", help="Vehicle name of the key space amtc/<vehicle>/….")
_AUTH = typer.Option(None, "--auth-file", help="User/password file (lines user:password) when the flight uses authentication (default: from the bus file).")
_USER = typer.Option(None, "--user", help="User to present (default: from the bus file, else the first of --auth-file).")
_TLS = typer.Option(None, "--tls-dir", help="Directory with ca.pem, node.pem, node.key when the flight uses TLS (default: from the bus file).")
_TIMEOUT = typer.Option(5.0, "--timeout", help="Seconds to wait for the acknowledgement.")
_JSON = typer.Option(False, "--json", help="Print the acknowledgement as one JSON object.")


def _err(msg: str, code: int) -> None:
    typer.echo(f"amtc: error: {one_line(msg, 600)}", err=True)
    raise typer.Exit(code)


def _target(bus: Path | None, connect: list[str] | None, vehicle: str, auth_file: Path | None,
            user: str | None, tls_dir: Path | None, role: str = "commander") -> Any:
    from amtc.distributed.client import resolve_target
    from amtc.inputs import read_text

    opt.input_file("--bus", bus, "run")
    opt.input_file("--auth-file", auth_file, "auth")
    if user is None and auth_file is not None:
        user = next((ln.split(":", 1)[0] for ln in read_text(auth_file, "auth").splitlines() if ":" in ln), None)
    return resolve_target(bus_file=bus, connect=connect or None, vehicle=vehicle,
                          auth_file=str(auth_file) if auth_file is not None else None, user=user,
                          tls_dir=str(tls_dir) if tls_dir is not None else None, role=role)


def _send(body: dict[str, Any], bus: Path | None, connect: list[str] | None, vehicle: str,
          auth_file: Path | None, user: str | None, tls_dir: Path | None, timeout: float,
          as_json: bool) -> None:
    from amtc.distributed.client import BusClientError, send_command

    opt.number("--timeout", timeout, lo=0.0, hi=3600.0, lo_open=True)
    try:
        target = _target(bus, connect, vehicle, auth_file, user, tls_dir)
        ack = send_command(target, body, timeout_s=timeout)
    except BusClientError as exc:
        _err(str(exc), 1)
    except (AmtcError, OSError, ValueError) as exc:
        _err(str(exc), 2)
    if as_json:
        typer.echo(json.dumps(ack, allow_nan=False))
    else:
        typer.echo(f"{ack.get('from')}: {'applied' if ack.get('ok') else 'refused'}: {ack.get('detail')}")
    if not ack.get("ok"):
        raise typer.Exit(1)


def _on_off(value: str) -> bool:
    v = value.strip().lower()
    if v not in ("on", "off"):
        raise typer.BadParameter(f"{value!r}: on or off")
    return v == "on"


def load_replan_file(path: Path) -> dict[str, Any]:
    """Read a re-plan file (YAML, like a scenario's ``events[].replan``: ``how`` and
    ``sections``) and check it with the scenario model; the command body."""
    from amtc.scenario import load_replan

    r = load_replan(path)
    body: dict[str, Any] = {"cmd": "replan", "target": "high_level", "how": r.how}
    if r.sections is not None:
        body["sections"] = [s.model_dump(mode="json", exclude_unset=True, exclude_none=True) for s in r.sections]
    return body


@cmd_app.command("replan")
def replan(
    file: Path = typer.Argument(..., help="YAML file: how (append, replace_after_current, replace_now, clear) and sections, as a scenario event's replan."),
    bus: Path | None = _BUS, connect: list[str] | None = _CONNECT, vehicle: str = _VEHICLE,
    auth_file: Path | None = _AUTH, user: str | None = _USER, tls_dir: Path | None = _TLS,
    timeout: float = _TIMEOUT, as_json: bool = _JSON,
) -> None:
    """Change the mission of the running flight (the planner applies it at its next firing)."""
    try:
        body = load_replan_file(file)
    except ConfigError as exc:
        _err(str(exc), 2)
    _send(body, bus, connect, vehicle, auth_file, user, tls_dir, timeout, as_json)


@cmd_app.command("adapt")
def adapt(
    state: str = typer.Argument(..., help="on or off"),
    bus: Path | None = _BUS, connect: list[str] | None = _CONNECT, vehicle: str = _VEHICLE,
    auth_file: Path | None = _AUTH, user: str | None = _USER, tls_dir: Path | None = _TLS,
    timeout: float = _TIMEOUT, as_json: bool = _JSON,
) -> None:
    """Switch control adaptation on or off."""
    _send({"cmd": "adapt", "target": "controller", "on": _on_off(state)}, bus, connect, vehicle, auth_file,
          user, tls_dir, timeout, as_json)


@cmd_app.command("plant-adapt")
def plant_adapt(
    state: str = typer.Argument(..., help="on or off"),
    bus: Path | None = _BUS, connect: list[str] | None = _CONNECT, vehicle: str = _VEHICLE,
    auth_file: Path | None = _AUTH, user: str | None = _USER, tls_dir: Path | None = _TLS,
    timeout: float = _TIMEOUT, as_json: bool = _JSON,
) -> None:
    """Switch plant (model) adaptation on or off."""
    _send({"cmd": "plant_adapt", "target": "controller", "on": _on_off(state)}, bus, connect, vehicle,
          auth_file, user, tls_dir, timeout, as_json)


@cmd_app.command("controller")
def controller(
    name: str = typer.Argument(..., help="Controller implementation: amtc, switched, gain-scheduled, hover-lqr."),
    bus: Path | None = _BUS, connect: list[str] | None = _CONNECT, vehicle: str = _VEHICLE,
    auth_file: Path | None = _AUTH, user: str | None = _USER, tls_dir: Path | None = _TLS,
    timeout: float = _TIMEOUT, as_json: bool = _JSON,
) -> None:
    """Swap the controller implementation at the next task boundary (plug-and-play)."""
    _send({"cmd": "controller", "target": "controller", "name": name}, bus, connect, vehicle, auth_file, user,
          tls_dir, timeout, as_json)


def _table(snap: Any, vehicle: str) -> Any:
    from rich.table import Table

    t = Table(title=f"amtc/{vehicle}" + (f"  t = {snap.t_s:.2f} s" if snap.t_s is not None else "  (no state yet)"))
    t.add_column("quantity")
    t.add_column("value")
    if snap.state is not None:
        x = snap.state
        t.add_row("position NED, ft", " ".join(f"{v:9.2f}" for v in x[POS]))
        t.add_row("velocity NED, ft/s", " ".join(f"{v:8.2f}" for v in x[VEL]))
        t.add_row("roll, pitch, yaw, deg", " ".join(f"{v * 57.29577951308232:8.2f}" for v in x[EULER]))
        t.add_row("rotor speed", f"{x[IX['RPM']]:.1f}")
    if snap.setpoint is not None:
        e = [a - b for a, b in zip((snap.state or snap.setpoint)[POS], snap.setpoint[POS])]
        t.add_row("position error, ft", f"{sum(v * v for v in e) ** 0.5:.2f}")
    t.add_row("mode", "-" if snap.mode is None else snap.mode + (f" (α {snap.alpha:.2f})" if snap.alpha is not None else ""))
    t.add_row("task", "idle" if snap.task_id is None or snap.task_id < 0 else str(snap.task_id))
    if snap.tasks is not None:
        total, ok, failed, pre = snap.tasks
        t.add_row("tasks", f"{ok}/{total} done, {failed} failed, {pre} preempted" + ("  (mission done)" if snap.done else ""))
    if snap.adaptation is not None:
        t.add_row("adaptation", _adaptation_line(snap.adaptation))
    for name, hb in sorted(snap.components.items()):
        t.add_row(f"  {name}", f"inc {int(hb['incarnation'])}, t {hb['t_s']:.1f} s, peers {int(hb['peers'])}, "
                  f"dropped {int(hb['dropped'])}" + (", FAULTED" if hb["faulted"] > 0.5 else ""))
    for a in snap.acks[-3:]:
        t.add_row("  ack", f"{a.get('from')} {a.get('cmd')}: {'ok' if a.get('ok') else 'refused'}: {a.get('detail')}")
    return t


def _adaptation_line(a: dict[str, Any]) -> str:
    """The adaptation's state in one line: switches, frozen, updates, APM error, α target."""
    def on(k: str) -> str:
        return "on" if (a.get(k) or 0.0) > 0.5 else "off"

    s = f"control {on('control_on')}, plant {on('plant_on')}"
    s += ", FROZEN" if (a.get("frozen") or 0.0) > 0.5 else ""
    s += f"; {int(a.get('acm_updates') or 0)} ACM / {int(a.get('apm_updates') or 0)} APM updates"
    s += f", {int(a.get('frozen_events') or 0)} frozen events"
    if a.get("apm_error") is not None:
        s += f"; APM error {a['apm_error']:.3f}"
    if a.get("alpha_target") is not None:
        s += f"; α target {a['alpha_target']:.2f}"
    return s


def monitor(
    bus: Path | None = _BUS, connect: list[str] | None = _CONNECT, vehicle: str = _VEHICLE,
    auth_file: Path | None = _AUTH, user: str | None = _USER, tls_dir: Path | None = _TLS,
    seconds: float | None = typer.Option(None, "--seconds", help="Stop after this many seconds (default: until the flight ends or Ctrl-C)."),
    once: bool = typer.Option(False, "--once", help="Print one snapshot as soon as a state arrives (or after --timeout) and exit."),
    timeout: float = typer.Option(5.0, "--timeout", help="With --once: longest wait for the first state, s."),
    as_json: bool = typer.Option(False, "--json", help="With --once: print the snapshot as one JSON object."),
) -> None:
    """Live view of a running distributed flight: state, mode, task, adaptation, components, acknowledgements."""
    opt.number("--seconds", seconds, lo=0.0, hi=1e6, lo_open=True)
    opt.number("--timeout", timeout, lo=0.0, hi=3600.0, lo_open=True)
    if not once:
        opt.only_with("--once", {"--json": as_json})
    from rich.console import Console
    from rich.live import Live

    from amtc.distributed.client import BusClientError, Monitor

    try:
        mon = Monitor(_target(bus, connect, vehicle, auth_file, user, tls_dir, role="monitor"))
    except BusClientError as exc:
        _err(str(exc), 1)
    except (AmtcError, OSError, ValueError) as exc:
        _err(str(exc), 2)
    console = Console()
    try:
        if once:
            deadline = time.monotonic() + timeout
            while mon.snapshot().state is None and time.monotonic() < deadline:
                time.sleep(0.05)
            time.sleep(0.15)  # the other keys and heartbeats
            snap = mon.snapshot()
            if as_json:
                typer.echo(json.dumps(snap.to_json(), allow_nan=False))
            else:
                console.print(_table(snap, mon.target.vehicle))
            if snap.state is None:
                _err(f"no state received within {timeout:g} s (flight not running or not reachable)", 1)
            return
        end = time.monotonic() + seconds if seconds is not None else None
        with Live(_table(mon.snapshot(), mon.target.vehicle), console=console, refresh_per_second=4) as live:
            while end is None or time.monotonic() < end:
                time.sleep(0.25)
                snap = mon.snapshot()
                live.update(_table(snap, mon.target.vehicle))
                if snap.done and end is None:
                    break
    except KeyboardInterrupt:
        pass
    finally:
        mon.close()


def register(app: typer.Typer) -> None:
    """Add ``cmd`` (replan, adapt, plant-adapt, controller) and ``monitor`` to ``app``."""
    app.add_typer(cmd_app, name="cmd")
    app.command("monitor")(monitor)
