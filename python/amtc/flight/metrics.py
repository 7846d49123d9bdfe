"""Flight logs and the metrics of a run (SPEC §8 outputs, §10 metrics).

A :class:`FlightLog` holds every signal at control rate: state ``x``, set point ``x_d``,
actuators ``u``, the active mode label, task id, blending gain α and the plant's
saturation flags. :func:`summarize` reduces it to the ``summary.json`` figures;
:func:`write_log_csv` / :func:`read_log_csv` store it losslessly (floats as ``repr``, the
shortest text that reads back to the same double, so two identical runs give
byte-identical files).

Metric definitions (all over the whole log, errors are ``x_d − x``):

- position error: the 3-D norm of the NED position error, ft;
- speed error: ``| ‖v_d‖ − ‖v‖ |``, the error in speed (3-D velocity magnitude), ft/s —
  the quantity the trajectory generator's speed profile commands; a velocity direction
  error shows up in the position error;
- heading error: ``ψ_d − ψ`` wrapped to (−180°, 180°], magnitude, deg;
- time in a mode: the sample durations of the steps with that label (local modes like
  ``hover`` and transitions ``hover~fwd20``); a sample lasts until the next one, the last
  one the median step; so the times add up to ``flight_time_s``;
- control smoothness per actuator: ``max_k |u(k) − u(k−1)|`` and ``Σ_k |u(k) − u(k−1)|``;
  ``max_step_change_normalized`` is the largest per-actuator maximum divided by that
  actuator's range ``u_max − u_min``;
- ``control.applied`` / ``control.commanded``: the same per actuator, normalized by its
  range, on the applied positions (after the actuators' rate and position limits) and on
  the controller's commands (before them): a rate limit caps the applied step, so only
  the commanded one tells a stepping controller from a smooth one;
- ``transitions``: RMS and max position error per passage through a transition;
- ``saturated_fraction``: fraction of steps in which the plant reported any actuator
  clipped at a position limit.

Non-finite figures (e.g. an empty log) are written as JSON ``null``.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from amtc import _core
from amtc.errors import ConfigError
from amtc.schema import ACTUATOR_NAMES, IX, LOG_COLUMNS, POS, STATE_NAMES, VEL

__all__ = [
    "ACTUATOR_NAMES",
    "CsvLogWriter",
    "EVENT_COLUMNS",
    "LOG_COLUMNS",
    "STATE_NAMES",
    "FlightLog",
    "read_events_csv",
    "read_log_csv",
    "summarize",
    "write_events_csv",
    "write_log_csv",
    "write_summary_json",
]

#: The columns of logs written before the commanded actuators were logged: still read.
_LOG_COLUMNS_V2: tuple[str, ...] = LOG_COLUMNS[:-5]
#: The columns of logs written before the adaptation mechanism (no ``apm_error``): still read.
_LOG_COLUMNS_V1: tuple[str, ...] = _LOG_COLUMNS_V2[:-1]

#: Columns of the events CSV, in order.
EVENT_COLUMNS: tuple[str, ...] = ("t_s", "source", "kind", "task_id", "detail")

_PSI = IX["PSI"]
_NO_MODE = "none"


@dataclass(frozen=True, eq=False)
class FlightLog:
    """Every signal of a run at control rate.

    Parameters
    ----------
    t_s : ndarray, shape (n,)
        Sample times, s, increasing.
    x : ndarray, shape (n, 13)
        Measured state (SPEC §2 order).
    x_d : ndarray, shape (n, 13)
        Set point from the trajectory generator.
    u : ndarray, shape (n, 5)
        Actuator commands applied.
    mode : ndarray of str, shape (n,)
        Active mode label: a local mode (``"hover"``) or a transition (``"hover~fwd20"``);
        empty for none.
    task_id : ndarray of int, shape (n,)
        Running task, −1 for none.
    alpha : ndarray, shape (n,)
        Blending gain α of the active transition, NaN in a local mode.
    saturated : ndarray of bool, shape (n, 5)
        The plant clipped that actuator at a position limit in that step.
    apm_error : ndarray, shape (n,), optional
        Running relative one-step prediction error of the active transition's active
        plant model (SPEC §7), NaN outside adapted transitions; None (NaN column in the
        CSV) for a run without adaptation.
    u_min, u_max : ndarray, shape (5,), optional
        Actuator position limits (not stored in the CSV).
    u_cmd : ndarray, shape (n, 5), optional
        The controller's commanded actuators (before the actuators' rate and position
        limits); ``u`` holds the applied ones. None for logs that lack it.
    """

    t_s: NDArray[np.float64]
    x: NDArray[np.float64]
    x_d: NDArray[np.float64]
    u: NDArray[np.float64]
    mode: NDArray[np.str_]
    task_id: NDArray[np.int64]
    alpha: NDArray[np.float64]
    saturated: NDArray[np.bool_]
    u_min: NDArray[np.float64] | None = None
    u_max: NDArray[np.float64] | None = None
    apm_error: NDArray[np.float64] | None = None
    u_cmd: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        conv = {
            "t_s": np.asarray(self.t_s, dtype=np.float64),
            "x": np.asarray(self.x, dtype=np.float64),
            "x_d": np.asarray(self.x_d, dtype=np.float64),
            "u": np.asarray(self.u, dtype=np.float64),
            "mode": np.asarray(self.mode, dtype=np.str_),
            "task_id": np.asarray(self.task_id, dtype=np.int64),
            "alpha": np.asarray(self.alpha, dtype=np.float64),
            "saturated": np.asarray(self.saturated, dtype=np.bool_),
        }
        n = conv["t_s"].shape[0] if conv["t_s"].ndim == 1 else -1
        shapes = {"t_s": (n,), "x": (n, 13), "x_d": (n, 13), "u": (n, 5), "mode": (n,),
                  "task_id": (n,), "alpha": (n,), "saturated": (n, 5)}
        for name, value in conv.items():
            if value.shape != shapes[name]:
                raise ConfigError(f"FlightLog: {name} has shape {value.shape}, expected {shapes[name]}")
            object.__setattr__(self, name, value)
        if n > 1 and not bool(np.all(np.diff(conv["t_s"]) > 0.0)):
            raise ConfigError("FlightLog: t_s is not strictly increasing")
        for name in ("u_min", "u_max"):
            value = getattr(self, name)
            if value is not None:
                arr = np.asarray(value, dtype=np.float64)
                if arr.shape != (5,):
                    raise ConfigError(f"FlightLog: {name} has shape {arr.shape}, expected (5,)")
                object.__setattr__(self, name, arr)
        if self.apm_error is not None:
            arr = np.asarray(self.apm_error, dtype=np.float64)
            if arr.shape != (n,):
                raise ConfigError(f"FlightLog: apm_error has shape {arr.shape}, expected {(n,)}")
            object.__setattr__(self, "apm_error", arr)
        if self.u_cmd is not None:
            arr = np.asarray(self.u_cmd, dtype=np.float64)
            if arr.shape != (n, 5):
                raise ConfigError(f"FlightLog: u_cmd has shape {arr.shape}, expected {(n, 5)}")
            object.__setattr__(self, "u_cmd", arr)

    def in_transition(self) -> NDArray[np.bool_]:
        """Samples whose mode label is a transition (contains ``~``)."""
        return np.array(["~" in str(m) for m in self.mode.tolist()], dtype=bool)

    def __len__(self) -> int:
        return int(self.t_s.shape[0])

    def sample_durations_s(self) -> NDArray[np.float64]:
        """How long each sample holds: to the next sample; the last, the median step.

        Returns
        -------
        ndarray, shape (n,)
            Durations, s (zeros if fewer than two samples).
        """
        n = len(self)
        if n < 2:
            return np.zeros(n)
        steps = np.diff(self.t_s)
        return np.append(steps, np.median(steps))

    def heading_error_rad(self) -> NDArray[np.float64]:
        """``ψ_d − ψ`` wrapped to (−π, π] (SPEC §2)."""
        return wrap_pi(self.x_d[:, _PSI] - self.x[:, _PSI])

    def speed_ft_s(self) -> NDArray[np.float64]:
        """Actual speed ‖v‖ (3-D), ft/s."""
        return np.linalg.norm(self.x[:, VEL], axis=1)

    def speed_d_ft_s(self) -> NDArray[np.float64]:
        """Commanded speed ‖v_d‖ (3-D), ft/s."""
        return np.linalg.norm(self.x_d[:, VEL], axis=1)


def wrap_pi(angle_rad: NDArray[np.float64]) -> NDArray[np.float64]:
    """Wrap angles to (−π, π].

    Parameters
    ----------
    angle_rad : ndarray
        Angles, rad.

    Returns
    -------
    ndarray
        The same angles in (−π, π] (π maps to π, −π to π).
    """
    wrapped = np.remainder(np.asarray(angle_rad, dtype=np.float64) + np.pi, 2.0 * np.pi) - np.pi
    return np.where(wrapped <= -np.pi, wrapped + 2.0 * np.pi, wrapped)


def _finite_or_none(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def _rms_max(e: NDArray[np.float64]) -> dict[str, float | None]:
    if e.size == 0:
        return {"rms": None, "max": None}
    return {"rms": _finite_or_none(float(np.sqrt(np.mean(e * e)))), "max": _finite_or_none(float(np.max(np.abs(e))))}


def smoothness(u: NDArray[np.float64] | None, u_range: NDArray[np.float64] | None) -> dict[str, Any]:
    """Per-actuator smoothness of an actuator history, normalized by each actuator's range:
    ``max_step`` = max_k |Δu(k)| / range, ``total_variation`` = Σ_k |Δu(k)| / range, and
    ``max_step_any`` the largest of the per-actuator maxima (None without the data)."""
    if u is None or u_range is None or u.shape[0] < 2:
        return {"max_step": None, "total_variation": None, "max_step_any": None}
    du = np.abs(np.diff(u, axis=0)) / u_range
    ms = du.max(axis=0)
    return {
        "max_step": [_finite_or_none(v) for v in ms.tolist()],
        "total_variation": [_finite_or_none(v) for v in du.sum(axis=0).tolist()],
        "max_step_any": _finite_or_none(float(ms.max())),
    }


def transitions(log: FlightLog) -> list[dict[str, Any]]:
    """One entry per passage through a transition (a maximal run of samples with the same
    ``~`` label): ``label``, ``start_s``, ``end_s`` and the RMS / max 3-D position error
    over it, ft."""
    out: list[dict[str, Any]] = []
    m = log.in_transition()
    n = len(log)
    i = 0
    pos_err = np.linalg.norm(log.x_d[:, POS] - log.x[:, POS], axis=1)
    while i < n:
        if not m[i]:
            i += 1
            continue
        j = i
        while j + 1 < n and m[j + 1] and log.mode[j + 1] == log.mode[i]:
            j += 1
        e = _rms_max(pos_err[i : j + 1])
        out.append({"label": str(log.mode[i]), "start_s": float(log.t_s[i]), "end_s": float(log.t_s[j]),
                    "position_error_rms_ft": e["rms"], "position_error_max_ft": e["max"]})
        i = j + 1
    return out


def summarize(
    log: FlightLog,
    *,
    scenario: str,
    controller: str,
    tasks: Mapping[str, int],
    completed: bool,
    wall_time_s: float,
    mode_names: Sequence[str] = (),
) -> dict[str, Any]:
    """The metrics of a run (the content of ``summary.json``, SPEC §10).

    Parameters
    ----------
    log : FlightLog
        The run's log.
    scenario, controller : str
        Names written into the summary.
    tasks : Mapping[str, int]
        Task counts with keys ``total``, ``succeeded``, ``failed``.
    completed : bool
        Whether the mission ran to its end (queue empty) within the duration limit.
    wall_time_s : float
        Wall-clock duration of the run, s.
    mode_names : Sequence[str]
        Local modes always listed in ``time_in_s`` (with 0 if never active), first and in
        this order; other labels follow in order of first appearance.

    Returns
    -------
    dict
        Keys in a fixed order: ``scenario, controller, completed, tasks, flight_time_s,
        position_error_ft, speed_error_ft_s, heading_error_deg, time_in_s, control,
        transitions, wall_time_s, real_time_factor``; non-finite values are ``None``.

    Raises
    ------
    ConfigError
        If ``tasks`` lacks a count.
    """
    try:
        task_counts = {k: int(tasks[k]) for k in ("total", "succeeded", "failed")}
    except KeyError as exc:
        raise ConfigError(f"summarize: tasks = {dict(tasks)}: missing count {exc}") from None

    durations = log.sample_durations_s()
    flight_time_s = float(np.sum(durations))

    pos_err = np.linalg.norm(log.x_d[:, POS] - log.x[:, POS], axis=1)
    speed_err = log.speed_d_ft_s() - log.speed_ft_s()
    heading_err_deg = np.degrees(log.heading_error_rad())

    time_in: dict[str, float] = {name: 0.0 for name in mode_names}
    for label, dt in zip(log.mode.tolist(), durations.tolist()):
        key = label or _NO_MODE
        time_in[key] = time_in.get(key, 0.0) + dt

    n_act = log.u.shape[1]
    if len(log) >= 2:
        du = np.abs(np.diff(log.u, axis=0))
        max_step = du.max(axis=0)
        total_var = du.sum(axis=0)
    else:
        max_step = np.zeros(n_act)
        total_var = np.zeros(n_act)
    if log.u_min is not None and log.u_max is not None:
        normalized = float(np.max(max_step / (log.u_max - log.u_min)))
    else:
        normalized = math.nan
    sat_fraction = float(np.mean(np.any(log.saturated, axis=1))) if len(log) else math.nan
    u_range = None if log.u_min is None or log.u_max is None else log.u_max - log.u_min

    rtf = flight_time_s / wall_time_s if wall_time_s > 0.0 else math.nan
    return {
        "scenario": scenario,
        "controller": controller,
        "completed": bool(completed),
        "tasks": task_counts,
        "flight_time_s": flight_time_s,
        "position_error_ft": _rms_max(pos_err),
        "speed_error_ft_s": _rms_max(speed_err),
        "heading_error_deg": _rms_max(heading_err_deg),
        "time_in_s": time_in,
        "control": {
            "max_step_change": [_finite_or_none(v) for v in max_step.tolist()],
            "total_variation": [_finite_or_none(v) for v in total_var.tolist()],
            "saturated_fraction": _finite_or_none(sat_fraction),
            "max_step_change_normalized": _finite_or_none(normalized),
            "applied": smoothness(log.u, u_range),
            "commanded": smoothness(log.u_cmd, u_range),
        },
        "transitions": transitions(log),
        "wall_time_s": float(wall_time_s),
        "real_time_factor": _finite_or_none(rtf),
    }


def transition_position_error(log: FlightLog) -> dict[str, float | None]:
    """RMS and max 3-D position error over the samples inside a transition (mode label
    with ``~``); ``None`` when the run never was in one."""
    m = log.in_transition()
    if not m.any():
        return {"rms": None, "max": None}
    return _rms_max(np.linalg.norm(log.x_d[m, 0:3] - log.x[m, 0:3], axis=1))


def write_summary_json(summary: Mapping[str, Any], path: str | Path) -> None:
    """Write a summary as indented JSON (strict: no NaN tokens).

    Parameters
    ----------
    summary : Mapping
        From :func:`summarize`.
    path : str or Path
        Output file.
    """
    Path(path).write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n", encoding="utf-8")


# ---------------------------------------------------------------- CSV


def _f(v: float) -> str:
    # repr of a Python float is the shortest text that parses back to the same double.
    return repr(float(v))


#: Per CSV column, how it is written (``amtc._core.csv_rows``).
_CSV_KINDS: tuple[str, ...] = tuple(
    "mode" if c == "mode" else "int" if c == "task_id" else "flag" if c.startswith("sat_") else "num" for c in LOG_COLUMNS
)
#: The columns of :func:`log_rows`: the CSV's, then ``alpha_unadapted``.
ROW_COLUMNS: tuple[str, ...] = (*LOG_COLUMNS, "alpha_unadapted")
ROW_INDEX: dict[str, int] = {c: i for i, c in enumerate(ROW_COLUMNS)}


def _csv_field(text: str) -> str:
    """``text`` as the csv module writes a field (quoted when it holds , " or a line end)."""
    if any(ch in text for ch in ',"\r\n'):
        return '"' + text.replace('"', '""') + '"'
    return text


def log_rows(log: FlightLog, unadapted_alpha: NDArray[np.float64] | None = None) -> tuple[NDArray[np.float64], list[str]]:
    """The log as one float array of :data:`ROW_COLUMNS` (the values of the CSV, bit for
    bit; ``mode`` holds an index into the returned labels, the flags 0/1, absent columns
    NaN), for the native CSV and MCAP writers."""
    n = len(log)
    ix = ROW_INDEX
    a = np.empty((n, len(ROW_COLUMNS)))
    a[:, ix["t_s"]] = log.t_s
    a[:, [ix[c] for c in STATE_NAMES]] = log.x
    a[:, [ix[f"xd_{c}"] for c in STATE_NAMES]] = log.x_d
    a[:, [ix[f"u_{c}"] for c in ACTUATOR_NAMES]] = log.u
    a[:, [ix[f"ucmd_{c}"] for c in ACTUATOR_NAMES]] = log.u_cmd if log.u_cmd is not None else np.nan
    a[:, [ix[f"sat_{i}"] for i in range(len(ACTUATOR_NAMES))]] = log.saturated.astype(float)
    a[:, ix["alpha"]] = log.alpha
    a[:, ix["task_id"]] = log.task_id
    a[:, ix["apm_error"]] = log.apm_error if log.apm_error is not None else np.nan
    a[:, ix["alpha_unadapted"]] = unadapted_alpha if unadapted_alpha is not None else np.nan
    labels: dict[str, int] = {}
    codes = [labels.setdefault(str(m), len(labels)) for m in log.mode.tolist()]
    a[:, ix["mode"]] = codes
    return a, list(labels)


def write_log_csv(log: FlightLog, path: str | Path) -> None:
    """Write a flight log as CSV with the columns :data:`LOG_COLUMNS`.

    Floats are written as ``repr`` (round-trip exact, ``nan`` for NaN), saturation flags
    as 0/1, lines end in ``\\n``; the output depends only on the log's values.

    Parameters
    ----------
    log : FlightLog
        The log.
    path : str or Path
        Output file.
    """
    with CsvLogWriter(path) as w:
        w.add(log)


class CsvLogWriter:
    """``log.csv`` written as the flight goes: the header on opening, then the rows of
    each stretch of flight :meth:`add` is given (the same bytes :func:`write_log_csv`
    writes for the whole log). A context manager; :meth:`close` flushes."""

    def __init__(self, path: str | Path) -> None:
        self._fh = open(path, "w", encoding="utf-8", newline="")  # noqa: SIM115 (closed by close)
        self._writer = csv.writer(self._fh, lineterminator="\n")
        self._writer.writerow(LOG_COLUMNS)

    def add(self, log: FlightLog, rows: tuple[NDArray[np.float64], list[str]] | None = None) -> None:
        """Append the rows of ``log`` (formatted natively: ``amtc._core.csv_rows``, the
        bytes the csv module writes for the same values); ``rows``: ``log_rows(log)`` (or
        with the un-adapted α: that column is not written) when the caller has it already."""
        a, labels = rows if rows is not None else log_rows(log)
        self._fh.write(_core.csv_rows(a, list(_CSV_KINDS), [_csv_field(m) for m in labels]))

    def close(self) -> None:
        """Flush and close the file."""
        self._fh.close()

    def __enter__(self) -> CsvLogWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _read_log_rows_py(path: str | Path, columns: tuple[str, ...], mi: int, stride: int) -> tuple[NDArray[np.float64], list[str]]:
    """The numeric columns (all but ``mode``) and the mode labels of every ``stride``-th
    row of the log CSV ``path`` and its last row, parsed with ``float`` row by row (only
    the kept rows are held)."""
    with open(path, encoding="utf-8", newline="") as fh:
        reader = csv.reader(fh)
        next(reader, None)
        width = len(columns) - 1
        num = np.empty((1024, width), dtype=np.float64)
        modes: list[str] = []
        n = 0
        last: list[str] | None = None
        kept_last = False

        def keep(r: list[str]) -> None:
            nonlocal num, n
            if n == num.shape[0]:
                num = np.concatenate([num, np.empty_like(num)])
            num[n] = [float(r[i]) for i in range(len(columns)) if i != mi]
            modes.append(r[mi])
            n += 1

        try:
            for i, r in enumerate(reader):
                last, kept_last = r, i % stride == 0
                if kept_last:
                    keep(r)
            if last is not None and not kept_last:
                keep(last)
        except (ValueError, IndexError) as exc:
            raise ConfigError(f"{path}: a row does not parse: {exc}") from None
    return num[:n], modes


def read_log_csv(
    path: str | Path,
    *,
    u_min: Sequence[float] | None = None,
    u_max: Sequence[float] | None = None,
    stride: int = 1,
) -> FlightLog:
    """Read a flight log written by :func:`write_log_csv`.

    Parameters
    ----------
    path : str or Path
        The CSV file.
    u_min, u_max : sequence of 5 floats, optional
        Actuator limits to attach (the CSV does not hold them).
    stride : int
        Keep every ``stride``-th row and the last one (the report's reading of a long
        log); memory is that of the kept rows.

    Returns
    -------
    FlightLog

    Raises
    ------
    ConfigError
        If the header differs from :data:`LOG_COLUMNS` or a value does not parse.
    """
    with open(path, encoding="utf-8", newline="") as fh:
        reader = csv.reader(fh)
        header = next(reader, None)
        if header is None or tuple(header) not in (LOG_COLUMNS, _LOG_COLUMNS_V2, _LOG_COLUMNS_V1):
            got = header or []
            raise ConfigError(f"{path}: header = {','.join(got)[:80]}: not the amtc flight-log columns")
        columns = tuple(header)
        idx = {name: i for i, name in enumerate(columns)}
        mi = idx["mode"]
    try:
        # One native pass (the same values, bit for bit); what it does not take is read
        # below the Python way, which accepts what it always did and says why not.
        num, modes = _core.csv_read_log(str(path), len(columns), mi, stride)
    except ValueError:
        num, modes = _read_log_rows_py(path, columns, mi, stride)

    # Column positions in the numeric array (mode removed).
    def col(name: str) -> int:
        i = idx[name]
        return i if i < idx["mode"] else i - 1

    xs = [col(nm) for nm in STATE_NAMES]
    xds = [col(f"xd_{nm}") for nm in STATE_NAMES]
    us = [col(f"u_{nm}") for nm in ACTUATOR_NAMES]
    sats = [col(f"sat_{i}") for i in range(5)]
    return FlightLog(
        t_s=num[:, col("t_s")],
        x=num[:, xs],
        x_d=num[:, xds],
        u=num[:, us],
        mode=np.array(modes, dtype=np.str_),
        task_id=num[:, col("task_id")].astype(np.int64),
        alpha=num[:, col("alpha")],
        saturated=num[:, sats] != 0.0,
        apm_error=num[:, col("apm_error")] if "apm_error" in idx else None,
        u_cmd=num[:, [col(f"ucmd_{nm}") for nm in ACTUATOR_NAMES]] if "ucmd_throttle" in idx else None,
        u_min=None if u_min is None else np.asarray(u_min, dtype=np.float64),
        u_max=None if u_max is None else np.asarray(u_max, dtype=np.float64),
    )


def _event_cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return _f(value)
    if isinstance(value, (dict, list)):
        return json.dumps(value, sort_keys=True, separators=(",", ":"))
    return str(value)


def write_events_csv(events: Sequence[Mapping[str, Any]], path: str | Path) -> None:
    """Write events (dicts with ``t_s, source, kind, task_id, detail``) as CSV.

    ``task_id`` None is written empty; a dict/list ``detail`` as compact sorted JSON.

    Parameters
    ----------
    events : sequence of mappings
        The run's events, in time order.
    path : str or Path
        Output file.
    """
    with open(path, "w", encoding="utf-8", newline="") as fh:
        writer = csv.writer(fh, lineterminator="\n")
        writer.writerow(EVENT_COLUMNS)
        for ev in events:
            writer.writerow([_event_cell(ev.get(c)) for c in EVENT_COLUMNS])


def read_events_csv(path: str | Path) -> list[dict[str, Any]]:
    """Read an events CSV written by :func:`write_events_csv`.

    Parameters
    ----------
    path : str or Path
        The CSV file.

    Returns
    -------
    list of dict
        ``t_s`` as float, ``task_id`` as int or None, ``source``/``kind``/``detail`` as str.
    """
    with open(path, encoding="utf-8", newline="") as fh:
        reader = csv.DictReader(fh)
        out = []
        for row in reader:
            out.append({
                "t_s": float(row["t_s"]),
                "source": row["source"],
                "kind": row["kind"],
                "task_id": int(row["task_id"]) if row["task_id"] else None,
                "detail": row["detail"],
            })
    return out


def transition_region_mask(x: NDArray[np.float64], modes: Sequence[Mapping[str, Any]]) -> NDArray[np.bool_]:
    """Samples whose state lies in a transition region (no mode with μ ≥ 0.5, SPEC §6),
    from the modes' trim states and membership Σ (``x_trim``, ``sigma`` of a design): the
    same region for every controller, whatever its own mode labels say. The test is the
    mode transition manager's own (``_core.transition_region_mask``)."""
    return _core.transition_region_mask(region_modes_json(modes), np.ascontiguousarray(x, dtype=np.float64))


def region_modes_json(modes: Sequence[Mapping[str, Any]]) -> str:
    """The modes as ``_core.transition_region_mask`` takes them (names, trim states,
    membership Σ), as JSON: :func:`transition_region_mask`'s first argument, for a caller
    that asks for many masks of the same modes."""
    return json.dumps([{"name": str(m.get("name", i)), "x_trim": [float(v) for v in m["x_trim"]],
                        "sigma": [float(v) for v in m["sigma"]]} for i, m in enumerate(modes)])


def transition_region_rms(log: FlightLog, modes: Sequence[Mapping[str, Any]]) -> float | None:
    """RMS 3-D position error over the samples in a transition region
    (:func:`transition_region_mask`); None when there are none."""
    m = transition_region_mask(log.x, modes)
    if not m.any():
        return None
    e = np.linalg.norm(log.x_d[m, 0:3] - log.x[m, 0:3], axis=1)
    return _finite_or_none(float(np.sqrt(np.mean(e * e))))
