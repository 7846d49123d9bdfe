"""The flight report: the plots a person looks at after a run (SPEC §8), and one HTML page.

:func:`write_report` draws, with matplotlib (no display needed; the Agg backend only
measures the modes plot's legend, the files are written by the SVG backend):
``path3d.svg`` (flown path vs set-point path), ``position_error.svg``, ``speed.svg``,
``heading.svg``, ``modes.svg`` (mode/transition timeline, blending gain α, task
boundaries), ``actuators.svg`` and ``rotor_rpm.svg``; then ``report.html``, a single
self-contained file (the plots embedded as base64 data URIs, no external references) with
the run's header, the summary figures, the plots and the events table.

The plots are SVG (vector graphics, opened by every browser) with their texts as text
(``svg.fonttype: none``, laid out with matplotlib's DejaVu Sans metrics and shown in the
viewer's sans-serif font): that skips rasterizing the glyphs and the lines and encoding
the pixels, ≈ 40 % of the report's drawing time as PNG (``docs/performance.md``), and the
files are smaller. Their bytes are the same on every run (no date, a fixed id salt).
"""

from __future__ import annotations

import base64
import html
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")  # before pyplot: never needs a display

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.artist import Artist  # noqa: E402
from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402
from numpy.typing import ArrayLike  # noqa: E402

from amtc.flight.metrics import ACTUATOR_NAMES, FlightLog, wrap_pi  # noqa: E402
from amtc.schema import IX, POS  # noqa: E402

__all__ = ["ADAPTATION_PLOT", "PLOTS", "write_report"]

#: The report's plots, in page order: file name and caption.
PLOTS: tuple[tuple[str, str], ...] = (
    ("path3d.svg", "Flown path and set-point path"),
    ("position_error.svg", "Position error (set point − actual)"),
    ("speed.svg", "Speed: actual and commanded"),
    ("heading.svg", "Heading: actual and commanded"),
    ("modes.svg", "Active mode / transition, blending gain α, task boundaries"),
    ("actuators.svg", "Actuators and their limits"),
    ("rotor_rpm.svg", "Rotor speed"),
)

#: Added after :data:`PLOTS` when the run had an adaptation mechanism.
ADAPTATION_PLOT: tuple[str, str] = (
    "adaptation.svg",
    "Adaptation: α flown (adapted ACM) and α of the design's ACM at the same states; APM prediction error",
)

_ACTUATOR_LABELS = ("throttle [-]", "collective [rad]", "lon. cyclic [rad]", "lat. cyclic [rad]", "pedal [rad]")
_DPI = 100
#: Fixed margins of the 2-D plots, inches (left, right, bottom, top): room for tick
#: labels of up to 8 characters and the axis labels (a test checks nothing is cut off).
#: A fixed layout costs nothing; tight_layout measured every text once more before the
#: real drawing (≈ 30 % of the report's drawing time).
_MARGINS_IN = (0.95, 0.15, 0.6, 0.15)


def _agg(fig: Figure) -> FigureCanvasAgg:
    """The figure's Agg canvas (``matplotlib.use("Agg")`` above)."""
    canvas = fig.canvas
    assert isinstance(canvas, FigureCanvasAgg)
    return canvas


def _save(fig: Figure, path: Path) -> None:
    """Draw ``fig`` and write it as SVG: texts as SVG text (glyph outlines cost ≈ 0.2 s more
    for the paper flight's report), ids from a fixed salt, no date and no software tag (the
    same bytes on every run and machine)."""
    with matplotlib.rc_context({"svg.fonttype": "none", "svg.hashsalt": "amtc-report"}):
        fig.savefig(path, format="svg", metadata={"Date": None, "Creator": None})
    plt.close(fig)


def _layout(fig: Figure, *, right_in: float | None = None, top_in: float | None = None, hspace_in: float = 0.0) -> None:
    """Place the axes of ``fig`` with the fixed margins :data:`_MARGINS_IN` (``right_in``,
    ``top_in``: other right / top margins, inches; ``hspace_in``: gap between stacked
    axes, inches)."""
    w, h = fig.get_size_inches()
    left, right, bottom, top = _MARGINS_IN
    right = right if right_in is None else right_in
    top = top if top_in is None else top_in
    rows = max(1, len(fig.axes))
    axes_h = (h - bottom - top - (rows - 1) * hspace_in) / rows
    fig.subplots_adjust(left=left / w, right=1.0 - right / w, bottom=bottom / h, top=1.0 - top / h,
                        hspace=hspace_in / axes_h if rows > 1 else 0.2)


# ---------------------------------------------------------------- figures
#
# Each plot's figure is made in two steps: its skeleton (figure, axes, axis labels, grid:
# what does not depend on the flight) by ``_new_*``, then its data by ``_plot_*``. A
# process that knows a report is coming (``amtc fly``'s report worker, while the flight
# runs) makes the skeletons and their axes' tick objects beforehand (:func:`prepare`), and
# the real drawing after the flight costs less. The files are the same either way (a
# test compares them byte for byte).


def _new_path3d() -> tuple[Figure, Any]:
    fig = plt.figure(figsize=(8, 6.5), dpi=_DPI)
    ax = fig.add_subplot(projection="3d")
    ax.set_xlabel("north [ft]")
    ax.set_ylabel("east [ft]")
    ax.set_zlabel("altitude [ft]")
    return fig, ax


def _new_two(top_ylabel: str, bottom_ylabel: str) -> tuple[Figure, Any]:
    """Two stacked axes over a shared time axis."""
    fig, (ax0, ax1) = plt.subplots(2, 1, figsize=(9, 6), sharex=True, dpi=_DPI)
    ax0.set_ylabel(top_ylabel)
    ax0.grid(True, alpha=0.3)
    ax1.set_ylabel(bottom_ylabel)
    ax1.set_xlabel("time [s]")
    ax1.grid(True, alpha=0.3)
    _layout(fig, hspace_in=0.3)
    return fig, (ax0, ax1)


def _new_one(ylabel: str) -> tuple[Figure, Any]:
    fig, ax = plt.subplots(figsize=(9, 4), dpi=_DPI)
    ax.set_xlabel("time [s]")
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    _layout(fig)
    return fig, ax


def _new_modes() -> tuple[Figure, Any]:
    fig, ax = plt.subplots(figsize=(10, 4.5), dpi=_DPI)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("α [-]")
    return fig, ax


def _new_actuators() -> tuple[Figure, Any]:
    fig, axes = plt.subplots(5, 1, figsize=(9, 10), sharex=True, dpi=_DPI)
    for j, ax in enumerate(axes):
        ax.set_ylabel(_ACTUATOR_LABELS[j], fontsize="small")
        ax.grid(True, alpha=0.3)
    axes[0].set_title("dashed: position limits")
    axes[-1].set_xlabel("time [s]")
    _layout(fig, top_in=0.4, hspace_in=0.2)
    return fig, axes


#: Every plot's skeleton.
_SKELETONS: dict[str, Any] = {
    "path3d.svg": _new_path3d,
    "position_error.svg": lambda: _new_two("‖e‖ 3-D [ft]", "error per axis [ft]"),
    "speed.svg": lambda: _new_one("speed [ft/s]"),
    "heading.svg": lambda: _new_one("heading [deg] (unwrapped)"),
    "modes.svg": _new_modes,
    "actuators.svg": _new_actuators,
    "rotor_rpm.svg": lambda: _new_one("rotor speed [rpm]"),
    "adaptation.svg": lambda: _new_two("blending gain α", "prediction error [-]"),
}
#: Skeletons made ahead by :func:`prepare`, taken by the plots that need them.
_PREPARED: dict[str, tuple[Figure, Any]] = {}
#: Tick objects made ahead per axis: the paper flight's plots draw 9–10 on the time (and
#: the 3-D) axes and 6–8 on the others (more are made when a plot needs them).
_TICKS_AHEAD = {"x": 10, "y": 8, "z": 10}


def prepare(stop: Any = None) -> None:
    """Make every plot's skeleton and its axes' tick objects now, for the report this
    process is about to draw (:func:`write_report` takes them), until ``stop()`` (if
    given) says the data is there: the skeletons not made yet are then made by the plots
    themselves. Measured on the paper flight's report: ≈ 0.4 s of CPU here, ≈ 0.25 s less
    in the drawing afterwards (the tick objects are most of it; drawing the skeletons
    once as well, for the renderer and the fixed texts, cost ≈ 0.35 s more and saved
    ≈ 0.02 s, so it is not done)."""
    for name, new in _SKELETONS.items():
        if stop is not None and stop():
            return
        if name in _PREPARED:
            continue
        fig, axes = new()
        for ax in fig.axes:
            is3d = hasattr(ax, "zaxis")
            for key, axis in (("x", ax.xaxis), ("y", ax.yaxis), ("z", getattr(ax, "zaxis", None))):
                if axis is not None:
                    axis.get_major_ticks(_TICKS_AHEAD["z" if is3d else key])
        _PREPARED[name] = (fig, axes)


def _figure(name: str) -> tuple[Figure, Any]:
    """The skeleton of plot ``name``: the prepared one if there is one, else made now."""
    made = _PREPARED.pop(name, None)
    return made if made is not None else _SKELETONS[name]()


def _plot_path3d(log: FlightLog, plan_ned_ft: np.ndarray | None, path: Path) -> None:
    fig, ax = _figure("path3d.svg")
    # North, east, altitude (−z): the picture a pilot expects, not z-down.
    n, e, h = log.x[:, IX["X"]], log.x[:, IX["Y"]], -log.x[:, IX["Z"]]
    nd, ed, hd = log.x_d[:, IX["X"]], log.x_d[:, IX["Y"]], -log.x_d[:, IX["Z"]]
    ax.plot(n, e, h, "-", color="tab:blue", lw=1.5, label="flown")
    ax.plot(nd, ed, hd, "--", color="tab:orange", lw=1.2, label="set point")
    if plan_ned_ft is not None and len(plan_ned_ft):
        ax.plot(plan_ned_ft[:, 0], plan_ned_ft[:, 1], -plan_ned_ft[:, 2], ":", marker="D", ms=5,
                color="tab:gray", lw=0.8, label="plan")
    if len(log):
        ax.scatter([n[0]], [e[0]], [h[0]], color="tab:green", s=50, marker="o", label="start", depthshade=False)
        ax.scatter([n[-1]], [e[-1]], [h[-1]], color="tab:red", s=60, marker="X", label="end", depthshade=False)
        pts = np.concatenate([np.column_stack([n, e, h]), np.column_stack([nd, ed, hd])])
        pts = pts[np.all(np.isfinite(pts), axis=1)]
        if len(pts):
            lo, hi = pts.min(axis=0), pts.max(axis=0)
            span = np.maximum(hi - lo, 1.0)
            # Equal scale horizontally; altitude exaggerated up to 4× so a 10 ft climb
            # over a mile is still visible.
            horiz = max(span[0], span[1])
            mid = 0.5 * (lo + hi)
            ax.set_xlim(mid[0] - horiz / 2, mid[0] + horiz / 2)
            ax.set_ylim(mid[1] - horiz / 2, mid[1] + horiz / 2)
            # Altitude gets its own scale (a 10 ft climb over a mile must show): the box
            # is a third as tall as wide, and the title says how much it is stretched.
            vert = max(1.4 * span[2], 10.0)
            ax.set_zlim(mid[2] - vert / 2, mid[2] + vert / 2)
            ax.set_box_aspect((1, 1, 1 / 3))
            stretch = (horiz / 3) / vert
            if stretch > 1.5:
                ax.set_title(f"altitude stretched ×{stretch:.0f}", fontsize=9)
    ax.legend(loc="upper left")
    _save(fig, path)


def _plot_position_error(log: FlightLog, path: Path) -> None:
    err = log.x_d[:, POS] - log.x[:, POS]
    fig, (ax0, ax1) = _figure("position_error.svg")
    ax0.plot(log.t_s, np.linalg.norm(err, axis=1), color="k", lw=1.2)
    for i, label in enumerate(("north", "east", "down")):
        ax1.plot(log.t_s, err[:, i], lw=1.0, label=label)
    ax1.legend(loc="upper right", ncol=3)
    _save(fig, path)


def _plot_speed(log: FlightLog, path: Path) -> None:
    fig, ax = _figure("speed.svg")
    ax.plot(log.t_s, log.speed_ft_s(), color="tab:blue", label="actual ‖v‖")
    ax.plot(log.t_s, log.speed_d_ft_s(), "--", color="tab:orange", label="commanded ‖v_d‖")
    ax.legend(loc="upper right")
    _save(fig, path)


def _plot_heading(log: FlightLog, path: Path) -> None:
    # Unwrap the command, then draw the actual heading as command − wrapped error, so the
    # two curves stay together across ±180° instead of jumping by 360°.
    psi_d = np.unwrap(log.x_d[:, IX["PSI"]]) if len(log) else log.x_d[:, IX["PSI"]]
    psi = psi_d - wrap_pi(log.x_d[:, IX["PSI"]] - log.x[:, IX["PSI"]])
    fig, ax = _figure("heading.svg")
    ax.plot(log.t_s, np.degrees(psi), color="tab:blue", label="actual ψ")
    ax.plot(log.t_s, np.degrees(psi_d), "--", color="tab:orange", label="commanded ψ_d")
    ax.legend(loc="upper right")
    _save(fig, path)


def _runs(labels: Sequence[str]) -> list[tuple[int, int, str]]:
    """Maximal runs of equal labels: (first index, last index + 1, label)."""
    out: list[tuple[int, int, str]] = []
    start = 0
    for k in range(1, len(labels) + 1):
        if k == len(labels) or labels[k] != labels[start]:
            out.append((start, k, labels[start]))
            start = k
    return out


def _plot_modes(log: FlightLog, events: Sequence[Mapping[str, Any]], path: Path) -> None:
    labels = [lab or "none" for lab in log.mode.tolist()]
    # Local modes first, then transitions, each in order of first appearance: stable colours.
    order = list(dict.fromkeys(lab for lab in labels if "~" not in lab))
    order += list(dict.fromkeys(lab for lab in labels if "~" in lab))
    cmap = plt.get_cmap("tab20")
    colours = {lab: cmap(i % 20) for i, lab in enumerate(order)}
    fig, ax = _figure("modes.svg")
    t = log.t_s
    dur = log.sample_durations_s()
    for a, b, lab in _runs(labels):
        ax.axvspan(t[a], t[b - 1] + dur[b - 1], color=colours[lab], alpha=0.35, lw=0)
    ax.plot(t, log.alpha, color="k", lw=1.3, label="α (blending gain)")
    # Task boundaries: where the running task changes in the log.
    if len(log) > 1:
        for k in np.flatnonzero(np.diff(log.task_id) != 0) + 1:
            ax.axvline(t[k], color="tab:gray", lw=0.8, ls="--")
    for ev in events:
        kind = str(ev.get("kind", ""))
        if "fail" in kind or "preempt" in kind:
            ax.axvline(float(ev.get("t_s", math.nan)), color="tab:red", lw=1.2)
    ax.set_ylim(-0.05, 1.05)
    handles: list[Artist] = [Patch(color=colours[lab], alpha=0.35, label=lab) for lab in order]
    handles.append(Line2D([], [], color="k", label="α"))
    handles.append(Line2D([], [], color="tab:gray", ls="--", label="task boundary"))
    handles.append(Line2D([], [], color="tab:red", label="task failure"))
    leg = ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small")
    # The legend sits right of the axes, from 1 % of their width on (bbox_to_anchor): the
    # right margin is its width (measured: only its few texts are laid out) and some air.
    w = fig.get_size_inches()[0]
    legend_in = leg.get_window_extent(_agg(fig).get_renderer()).width / fig.dpi
    _layout(fig, right_in=(0.01 * (w - _MARGINS_IN[0]) + legend_in + 0.1) / 1.01)
    _save(fig, path)


def _plot_actuators(log: FlightLog, path: Path) -> None:
    fig, axes = _figure("actuators.svg")
    for j, ax in enumerate(axes):
        ax.plot(log.t_s, log.u[:, j], color="tab:blue", lw=1.0)
        sat = log.saturated[:, j]
        if np.any(sat):
            ax.plot(log.t_s[sat], log.u[sat, j], ".", color="tab:red", ms=3, label="saturated")
            ax.legend(loc="upper right", fontsize="small")
        if log.u_min is not None and log.u_max is not None:
            ax.axhline(log.u_min[j], color="tab:red", ls="--", lw=0.8)
            ax.axhline(log.u_max[j], color="tab:red", ls="--", lw=0.8)
    _save(fig, path)


def _plot_rotor(log: FlightLog, path: Path) -> None:
    fig, ax = _figure("rotor_rpm.svg")
    ax.plot(log.t_s, log.x[:, IX["RPM"]], color="tab:blue", label="actual Ω")
    ax.plot(log.t_s, log.x_d[:, IX["RPM"]], "--", color="tab:orange", label="set point Ω_d")
    ax.legend(loc="upper right")
    _save(fig, path)


def _plot_adaptation(log: FlightLog, unadapted_alpha: np.ndarray | None, path: Path) -> None:
    fig, (ax0, ax1) = _figure("adaptation.svg")
    ax0.plot(log.t_s, log.alpha, color="k", lw=1.2, label="α flown (with adaptation)")
    if unadapted_alpha is not None:
        ax0.plot(log.t_s, unadapted_alpha, "--", color="tab:orange", lw=1.0, label="α of the design ACM (without)")
    ax0.set_ylim(-0.05, 1.05)
    ax0.legend(loc="upper right")
    apm = log.apm_error if log.apm_error is not None else np.full(len(log), np.nan)
    ax1.plot(log.t_s, apm, color="tab:red", lw=1.0, label="APM running relative one-step error")
    ax1.legend(loc="upper right")
    _save(fig, path)


#: Drawing cost of each plot, s (the paper flight's, measured after :func:`prepare`: the
#: 5-panel actuators plot is the dearest), for splitting them between two processes.
_COST = {"actuators.svg": 0.121, "path3d.svg": 0.085, "modes.svg": 0.079, "adaptation.svg": 0.061,
         "position_error.svg": 0.060, "heading.svg": 0.036, "rotor_rpm.svg": 0.038, "speed.svg": 0.038}


def _draw(drawers: Mapping[str, Any], names: Sequence[str], out: Path) -> None:
    for name in names:
        before = set(plt.get_fignums())
        try:
            drawers[name](out / name)
        finally:
            # A drawer that raised leaves its figure open; close only ours.
            for num in set(plt.get_fignums()) - before:
                plt.close(num)


def _draw_all(drawers: Mapping[str, Any], names: Sequence[str], out: Path, *, workers: int) -> None:
    """Draw the plots ``names`` into ``out``: with ``workers`` ≥ 2 (and ``os.fork``), the
    costlier share in a forked child while this process draws the rest. The child
    inherits the log and the imported matplotlib (no pickling, no second import) and only
    writes plot files; whatever it did not write (it failed or was killed) is drawn here
    afterwards, so the result never depends on it."""
    import os

    if workers < 2 or not hasattr(os, "fork") or len(names) < 2:
        _draw(drawers, names, out)
        return
    # Greedy split by cost: the child takes the dearest plot first.
    mine: list[str] = []
    theirs: list[str] = []
    load = [0.0, 0.0]
    for name in sorted(names, key=lambda n: -_COST.get(n, 0.1)):
        side = 0 if load[0] <= load[1] else 1
        (theirs if side == 0 else mine).append(name)
        load[side] += _COST.get(name, 0.1)
    for name in theirs:
        (out / name).unlink(missing_ok=True)
    # The garbage collector's passes would write to every object's header in both
    # processes (copy-on-write of the whole heap, pages faulted while drawing): what
    # exists now is left out of them (gc.freeze, undone when the child is done).
    import gc

    gc.freeze()
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the child (coverage does not follow it)
        code = 0
        try:
            _draw(drawers, theirs, out)
        except BaseException:  # noqa: BLE001 - the parent draws what is missing
            code = 1
        os._exit(code)
    try:
        _draw(drawers, mine, out)
    finally:
        _, status = os.waitpid(pid, 0)
        gc.unfreeze()
    if os.waitstatus_to_exitcode(status) != 0 or not all((out / n).is_file() for n in theirs):
        _draw(drawers, [n for n in theirs], out)


def _flatten(prefix: str, value: Any, out: list[tuple[str, str]]) -> None:
    if isinstance(value, Mapping):
        for k, v in value.items():
            _flatten(f"{prefix}.{k}" if prefix else str(k), v, out)
    elif isinstance(value, (list, tuple)):
        if prefix.startswith("control.") and len(value) == len(ACTUATOR_NAMES):
            for name, v in zip(ACTUATOR_NAMES, value):
                _flatten(f"{prefix}.{name}", v, out)
        else:
            out.append((prefix, ", ".join(_num(v) for v in value)))
    else:
        out.append((prefix, _num(value)))


def _num(v: Any) -> str:
    if v is None:
        return "—"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def _html(summary: Mapping[str, Any], events: Sequence[Mapping[str, Any]], images: list[tuple[str, str, bytes]]) -> str:
    esc = html.escape
    rows: list[tuple[str, str]] = []
    _flatten("", summary, rows)
    head = (
        f"<h1>amtc flight report: {esc(str(summary.get('scenario', '?')))}</h1>\n"
        f"<p>controller <b>{esc(str(summary.get('controller', '?')))}</b> · completed "
        f"<b>{esc(_num(summary.get('completed')))}</b> · flight time {esc(_num(summary.get('flight_time_s')))} s</p>\n"
    )
    table = "<table>\n<tr><th>metric</th><th>value</th></tr>\n" + "".join(
        f"<tr><td>{esc(k)}</td><td>{esc(v)}</td></tr>\n" for k, v in rows
    ) + "</table>\n"
    figs = "".join(
        f'<figure><img alt="{esc(name)}" src="data:image/svg+xml;base64,{base64.b64encode(data).decode("ascii")}">'
        f"<figcaption>{esc(caption)}</figcaption></figure>\n"
        for name, caption, data in images
    )
    ev_rows = "".join(
        "<tr>"
        + "".join(
            f"<td>{esc(_event_text(ev.get(c)))}</td>" for c in ("t_s", "source", "kind", "task_id", "detail")
        )
        + "</tr>\n"
        for ev in events
    )
    ev_table = (
        "<table>\n<tr><th>t [s]</th><th>source</th><th>kind</th><th>task</th><th>detail</th></tr>\n"
        + ev_rows
        + "</table>\n"
    )
    style = (
        "body{font-family:sans-serif;max-width:1100px;margin:1em auto;padding:0 1em}"
        "table{border-collapse:collapse;margin:0.5em 0}td,th{border:1px solid #ccc;padding:2px 8px;"
        "text-align:left;font-size:0.9em}figure{margin:1em 0}img{max-width:100%}"
    )
    return (
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
        f"<title>amtc report: {esc(str(summary.get('scenario', '?')))}</title>\n"
        f"<style>{style}</style>\n</head>\n<body>\n"
        + head
        + "<h2>Summary</h2>\n"
        + table
        + "<h2>Plots</h2>\n"
        + figs
        + f"<h2>Events ({len(events)})</h2>\n"
        + ev_table
        + "</body>\n</html>\n"
    )


def _event_text(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return f"{v:.3f}"
    if isinstance(v, (dict, list)):
        return json.dumps(v, sort_keys=True)
    return str(v)


def write_report(
    out_dir: str | Path,
    log: FlightLog,
    summary: Mapping[str, Any],
    events: Sequence[Mapping[str, Any]],
    plan_path: ArrayLike | None = None,
    unadapted_alpha: ArrayLike | None = None,
    *,
    workers: int = 2,
) -> Path:
    """Write the plots and ``report.html`` of a run into ``out_dir``.

    Parameters
    ----------
    out_dir : str or Path
        Output directory (created if missing).
    log : FlightLog
        The run's log.
    summary : Mapping
        From :func:`amtc.flight.metrics.summarize`.
    events : sequence of mappings
        The run's events (``t_s, source, kind, task_id, detail``).
    plan_path : array_like, shape (m, 3), optional
        Planned waypoints, NED ft (e.g. the start and the mission's waypoints), drawn as
        markers in ``path3d.svg``; the set-point path itself comes from ``log.x_d``.
    unadapted_alpha : array_like, shape (n,), optional
        α the design's (un-adapted) ACMs give at the logged states. With it, or with a
        finite ``log.apm_error``, the report adds :data:`ADAPTATION_PLOT`.
    workers : int
        Processes that draw the plots: 2 (the default) draws about half of them in a
        forked child process (:func:`_draw_all`); 1 draws them all here. The files are
        the same either way.

    Returns
    -------
    Path
        The ``report.html`` written.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    plan = None if plan_path is None else np.asarray(plan_path, dtype=np.float64).reshape(-1, 3)
    drawers = {
        "path3d.svg": lambda p: _plot_path3d(log, plan, p),
        "position_error.svg": lambda p: _plot_position_error(log, p),
        "speed.svg": lambda p: _plot_speed(log, p),
        "heading.svg": lambda p: _plot_heading(log, p),
        "modes.svg": lambda p: _plot_modes(log, events, p),
        "actuators.svg": lambda p: _plot_actuators(log, p),
        "rotor_rpm.svg": lambda p: _plot_rotor(log, p),
    }
    plots = list(PLOTS)
    ua = None if unadapted_alpha is None else np.asarray(unadapted_alpha, dtype=np.float64).reshape(-1)
    has_apm = log.apm_error is not None and bool(np.isfinite(log.apm_error).any())
    if ua is not None or has_apm:
        drawers[ADAPTATION_PLOT[0]] = lambda p: _plot_adaptation(log, ua, p)
        plots.append(ADAPTATION_PLOT)
    _draw_all(drawers, [name for name, _ in plots], out, workers=workers)
    images = [(name, caption, (out / name).read_bytes()) for name, caption in plots]
    html_path = out / "report.html"
    html_path.write_text(_html(summary, events, images), encoding="utf-8")
    return html_path

