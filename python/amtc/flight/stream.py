"""A flight's log streamed to disk as it is flown, in bounded memory whatever the duration.

:class:`LogStream` takes the rows the native simulation hands over after each advance
(:meth:`amtc._core.Simulation.take_log`), writes them to ``log.csv`` / ``log.mcap`` at
once (:class:`~amtc.flight.metrics.CsvLogWriter`, :class:`~amtc.flight.mcaplog.McapLogWriter`)
and folds them into :class:`FlightStats`: running sums, maxima and runs from which the
``summary.json`` figures of :func:`amtc.flight.flight_summary` are formed without the
whole log. Nothing of the log stays in memory but the last row. The report is then drawn
from the file (:func:`read_log_for_report`, every k-th row once the log is longer than
:data:`REPORT_MAX_ROWS`: a plot has fewer pixels than that).

The figures equal those of :func:`amtc.flight.metrics.summarize` on the whole log up to
the order of summation (sums are accumulated per stretch; counts, maxima, runs and times
are the same), which a test checks on a flight.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from amtc import _core
from amtc.flight.metrics import FlightLog, _finite_or_none, region_modes_json, wrap_pi
from amtc.schema import IX, POS, VEL

__all__ = ["REPORT_MAX_ROWS", "FlightStats", "read_log_for_report"]

#: The report draws at most about this many samples per curve (every k-th row beyond).
REPORT_MAX_ROWS = 20_000


class _RmsMax:
    """Running RMS and max |e| with NaN propagation (as ``_rms_max`` on the whole array)."""

    def __init__(self) -> None:
        self.n = 0
        self.sumsq = 0.0
        self.max = -math.inf
        self.nan = False

    def add(self, e: np.ndarray) -> None:
        if e.size == 0:
            return
        self.n += int(e.size)
        self.sumsq += float(np.sum(e * e))
        m = float(np.max(np.abs(e)))
        if math.isnan(m):
            self.nan = True
        else:
            self.max = max(self.max, m)

    def result(self) -> dict[str, float | None]:
        if self.n == 0:
            return {"rms": None, "max": None}
        if self.nan:
            return {"rms": None, "max": None}
        return {"rms": _finite_or_none(math.sqrt(self.sumsq / self.n)), "max": _finite_or_none(self.max)}


class _Smooth:
    """Running ``max_k |Δu(k)|`` and ``Σ_k |Δu(k)|`` per actuator, raw and per range."""

    def __init__(self, n_act: int, u_range: np.ndarray | None) -> None:
        self.last: np.ndarray | None = None
        self.max = np.zeros(n_act)
        self.sum = np.zeros(n_act)
        self.sum_norm = np.zeros(n_act)
        self.steps = 0
        self.range = u_range

    def add(self, u: np.ndarray) -> None:
        if len(u) == 0:
            return
        full = u if self.last is None else np.vstack([self.last[None, :], u])
        self.last = u[-1].copy()
        if len(full) < 2:
            return
        du = np.abs(np.diff(full, axis=0))
        self.steps += len(du)
        self.max = np.maximum(self.max, du.max(axis=0)) if self.steps > len(du) else du.max(axis=0)
        self.sum = self.sum + du.sum(axis=0)
        if self.range is not None:
            self.sum_norm = self.sum_norm + (du / self.range).sum(axis=0)

    def smoothness(self) -> dict[str, Any]:
        if self.range is None or self.steps < 1:
            return {"max_step": None, "total_variation": None, "max_step_any": None}
        ms = self.max / self.range
        return {
            "max_step": [_finite_or_none(v) for v in ms.tolist()],
            "total_variation": [_finite_or_none(v) for v in self.sum_norm.tolist()],
            "max_step_any": _finite_or_none(float(ms.max())),
        }


class FlightStats:
    """Everything ``summary.json`` needs from a flight's log, accumulated stretch by stretch.

    Parameters
    ----------
    modes : sequence of mappings
        The design's modes (``x_trim``, ``sigma``) for the transition regions.
    u_min, u_max : array_like, shape (5,)
        Actuator position limits.
    """

    def __init__(self, modes: Sequence[Mapping[str, Any]], u_min: Any, u_max: Any) -> None:
        self.modes = list(modes)
        # The transition regions' test (transition_region_mask's), its modes encoded once.
        self._modes_json = region_modes_json(self.modes)
        self.u_min = np.asarray(u_min, dtype=np.float64)
        self.u_max = np.asarray(u_max, dtype=np.float64)
        u_range = self.u_max - self.u_min
        self.n = 0
        self.t_last = math.nan
        self.label_last: str | None = None
        self.task_last = -1
        self.sum_steps = 0.0
        self.steps: Counter[float] = Counter()
        self.time_in: dict[str, float] = {}
        self.pos, self.speed, self.heading = _RmsMax(), _RmsMax(), _RmsMax()
        self.in_transition_pos = _RmsMax()
        self.region = _RmsMax()
        self.applied = _Smooth(5, u_range)
        self.commanded = _Smooth(5, u_range)
        self.has_ucmd = True
        self.sat_any = 0
        self.sat_run_any = 0
        self.sat_best_any = 0
        self.sat_run = [0] * 5
        self.sat_run_start_s = [math.nan] * 5
        self.sat_best = [0] * 5
        self.sat_best_start_s = [math.nan] * 5
        self.switches = 0
        self.passages: list[dict[str, Any]] = []
        self._open: dict[str, Any] | None = None
        self.apm_n = 0
        self.apm_sum = 0.0
        self.apm_max = -math.inf

    def __len__(self) -> int:
        return self.n

    def add(self, log: FlightLog) -> None:
        """Fold in the next stretch of the log."""
        k = len(log)
        if k == 0:
            return
        t = log.t_s
        labels = [str(m) for m in log.mode.tolist()]
        # Sample durations: each sample lasts to the next and its step goes to its label's
        # time; the very last one gets the median step at the end, so the last sample of a
        # stretch is counted when the next stretch (or the end) comes. The median step
        # comes from a histogram of the exact steps (they are a whole number of control
        # periods up to round-off in the times, so few distinct values occur).
        dts = np.diff(t).tolist()
        owners: list[str | None] = list(labels[:-1])
        if self.n:
            dts.insert(0, float(t[0]) - self.t_last)
            owners = [self.label_last, *owners]
        self.steps.update(dts)
        total = self.sum_steps
        time_in = self.time_in
        for lab, dt in zip(owners, dts):
            total += dt
            key = lab or "none"
            time_in[key] = time_in.get(key, 0.0) + dt
        self.sum_steps = total
        if self.label_last is not None:
            self.switches += int(labels[0] != self.label_last)
        self.switches += sum(1 for a, b in zip(labels[:-1], labels[1:]) if a != b)

        pos_err = np.linalg.norm(log.x_d[:, POS] - log.x[:, POS], axis=1)
        self.pos.add(pos_err)
        self.speed.add(np.linalg.norm(log.x_d[:, VEL], axis=1) - np.linalg.norm(log.x[:, VEL], axis=1))
        self.heading.add(np.degrees(wrap_pi(log.x_d[:, IX["PSI"]] - log.x[:, IX["PSI"]])))
        trans = np.array(["~" in lab for lab in labels], dtype=bool)
        self.in_transition_pos.add(pos_err[trans])
        region = _core.transition_region_mask(self._modes_json, np.ascontiguousarray(log.x, dtype=np.float64))
        self.region.add(pos_err[region])

        # Passages through a transition (maximal runs of one "~" label), across stretches.
        for i, lab in enumerate(labels):
            op = self._open
            if op is not None and lab != op["label"]:
                self.passages.append(op)
                self._open = op = None
            if trans[i]:
                if op is None:
                    op = self._open = {"label": lab, "start_s": float(t[i]), "end_s": float(t[i]), "rm": _RmsMax()}
                op["end_s"] = float(t[i])
                op["rm"].add(pos_err[i : i + 1])

        self.applied.add(log.u)
        if log.u_cmd is None:
            self.has_ucmd = False
        else:
            self.commanded.add(log.u_cmd)

        sat = log.saturated
        any_sat = np.asarray(sat.any(axis=1), dtype=bool)
        self.sat_any += int(np.count_nonzero(any_sat))
        for f in any_sat.tolist():
            self.sat_run_any = self.sat_run_any + 1 if f else 0
            self.sat_best_any = max(self.sat_best_any, self.sat_run_any)
        for j in range(sat.shape[1]):
            for i, f in enumerate(sat[:, j].tolist()):
                if f:
                    if self.sat_run[j] == 0:
                        self.sat_run_start_s[j] = float(t[i])
                    self.sat_run[j] += 1
                    if self.sat_run[j] > self.sat_best[j]:
                        self.sat_best[j] = self.sat_run[j]
                        self.sat_best_start_s[j] = self.sat_run_start_s[j]
                else:
                    self.sat_run[j] = 0

        if log.apm_error is not None:
            a = log.apm_error[np.isfinite(log.apm_error)]
            if a.size:
                self.apm_n += int(a.size)
                self.apm_sum += float(np.sum(a))
                self.apm_max = max(self.apm_max, float(np.max(a)))

        self.n += k
        self.t_last = float(t[-1])
        self.label_last = labels[-1]
        self.task_last = int(log.task_id[-1])

    def median_step_s(self) -> float:
        """Median of the sample steps (0 for fewer than two samples)."""
        total = sum(self.steps.values())
        if total == 0:
            return 0.0
        ordered = sorted(self.steps.items())
        lo_i, hi_i = (total - 1) // 2, total // 2
        seen, lo, hi = 0, math.nan, math.nan
        for v, c in ordered:
            if seen <= lo_i < seen + c:
                lo = v
            if seen <= hi_i < seen + c:
                hi = v
                break
            seen += c
        return 0.5 * (lo + hi)

    def time_in_s(self, mode_names: Sequence[str]) -> dict[str, float]:
        """Time per label, the local modes ``mode_names`` first (0 if never active)."""
        out: dict[str, float] = {name: 0.0 for name in mode_names}
        for k, v in self.time_in.items():
            out[k] = out.get(k, 0.0) + v
        if self.n >= 2 and self.label_last is not None:
            key = self.label_last or "none"
            out[key] = out.get(key, 0.0) + self.median_step_s()
        return out

    def flight_time_s(self) -> float:
        return self.sum_steps + self.median_step_s() if self.n >= 2 else 0.0

    def transitions(self) -> list[dict[str, Any]]:
        out = []
        for p in [*self.passages, *([self._open] if self._open is not None else [])]:
            e = p["rm"].result()
            out.append({"label": p["label"], "start_s": p["start_s"], "end_s": p["end_s"],
                        "position_error_rms_ft": e["rms"], "position_error_max_ft": e["max"]})
        return out

    def summarize(self, *, scenario: str, controller: str, tasks: Mapping[str, int], completed: bool,
                  wall_time_s: float, mode_names: Sequence[str] = ()) -> dict[str, Any]:
        """What :func:`amtc.flight.metrics.summarize` returns for the whole log."""
        task_counts = {k: int(tasks[k]) for k in ("total", "succeeded", "failed")}
        flight_time_s = self.flight_time_s()
        app = self.applied
        if self.n >= 2:
            max_step, total_var = app.max, app.sum
        else:
            max_step, total_var = np.zeros(5), np.zeros(5)
        normalized = float(np.max(max_step / (self.u_max - self.u_min)))
        sat_fraction = self.sat_any / self.n if self.n else math.nan
        rtf = flight_time_s / wall_time_s if wall_time_s > 0.0 else math.nan
        return {
            "scenario": scenario,
            "controller": controller,
            "completed": bool(completed),
            "tasks": task_counts,
            "flight_time_s": flight_time_s,
            "position_error_ft": self.pos.result(),
            "speed_error_ft_s": self.speed.result(),
            "heading_error_deg": self.heading.result(),
            "time_in_s": self.time_in_s(mode_names),
            "control": {
                "max_step_change": [_finite_or_none(v) for v in max_step.tolist()],
                "total_variation": [_finite_or_none(v) for v in total_var.tolist()],
                "saturated_fraction": _finite_or_none(sat_fraction),
                "max_step_change_normalized": _finite_or_none(normalized),
                "applied": app.smoothness(),
                "commanded": self.commanded.smoothness() if self.has_ucmd else _Smooth(5, None).smoothness(),
            },
            "transitions": self.transitions(),
            "wall_time_s": float(wall_time_s),
            "real_time_factor": _finite_or_none(rtf),
        }

    def apm_error(self) -> dict[str, float | None]:
        """Mean and max of the finite APM prediction errors."""
        if self.apm_n == 0:
            return {"mean": None, "max": None}
        return {"mean": self.apm_sum / self.apm_n, "max": self.apm_max}


def read_log_for_report(path: str | Path, n_rows: int, *, u_min: Any = None, u_max: Any = None,
                        max_rows: int = REPORT_MAX_ROWS) -> FlightLog:
    """The log of ``path`` (a ``log.csv`` of about ``n_rows`` rows) for the report: every
    row when ``n_rows`` ≤ ``max_rows``, else every k-th row (k = ⌈n_rows / max_rows⌉) and
    the last one, so that memory is bounded by ``max_rows``."""
    from amtc.flight.metrics import read_log_csv

    stride = max(1, math.ceil(n_rows / max_rows))
    return read_log_csv(path, u_min=u_min, u_max=u_max, stride=stride)
