"""Fly one scenario with several controllers and put the figures side by side (``amtc compare``).

Every controller flies the same design, scenario and seeds, so the differences are the
controllers'. The table is the mean over seeds of each summary figure; the JSON keeps
every run's summary; the plot overlays the position error of each controller (first seed).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from amtc.flight import Design, FlightResult, fly, get_design
from amtc.scenario import Scenario, load_scenario
from amtc.schema import POS, VEL

#: The rows of the comparison table: (label, function of a summary).
ROWS: tuple[tuple[str, Callable[[dict[str, Any]], float]], ...] = (
    ("completed (fraction)", lambda s: float(s["completed"])),
    ("position error rms (ft)", lambda s: s["position_error_ft"]["rms"]),
    ("position error max (ft)", lambda s: s["position_error_ft"]["max"]),
    ("speed error rms (ft/s)", lambda s: s["speed_error_ft_s"]["rms"]),
    ("heading error rms (deg)", lambda s: s["heading_error_deg"]["rms"]),
    ("max step change / range", lambda s: s["control"]["max_step_change_normalized"]),
    ("total variation (sum)", lambda s: float(np.sum(s["control"]["total_variation"]))),
    ("saturated fraction", lambda s: s["control"]["saturated_fraction"]),
    ("mode/transition switches", lambda s: float(s["switches"])),
    ("transition position error rms (ft)", lambda s: _num(s.get("transition_position_error_ft", {}).get("rms"))),
    ("ACM updates", lambda s: float(s.get("adaptation", {}).get("acm_updates", 0))),
)


def _num(v: Any) -> float:
    return float("nan") if v is None else float(v)


def _mean_or_none(values: list[float]) -> float | None:
    """Mean of the finite values; None when there are none (e.g. no transition flown)."""
    finite = [v for v in values if np.isfinite(v)]
    return float(np.mean(finite)) if finite else None


def compare(
    scenario: Scenario | str | Path,
    controllers: Sequence[str],
    *,
    seeds: int = 1,
    out_dir: str | Path | None = None,
    design_path: str | Path | None = None,
    adapt: bool | None = None,
    plant_adapt: bool | None = None,
    progress: Callable[[int, int], None] | None = None,
    design_result: Design | None = None,
) -> dict[str, Any]:
    """Fly ``scenario`` with each controller over ``seeds`` seeds; return the comparison.

    The seeds are the scenario's turbulence seed and the ``seeds − 1`` that follow it. A
    controller may carry a suffix (``amtc:no-adapt``, ``amtc:no-plant-adapt``) to fly the
    same controller with its adaptation switched off; ``adapt`` / ``plant_adapt`` set the
    start switches of the runs without a suffix. ``progress(done, total)`` is called after
    each flight (``total`` = controllers × seeds).
    """
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    dsg = design_result or get_design(sc, design_path=design_path)
    base = int(sc.wind.turbulence.seed)
    runs: dict[str, list[FlightResult]] = {}
    total = len(controllers) * seeds
    for ctrl in controllers:
        runs[ctrl] = []
        for k in range(seeds):
            runs[ctrl].append(
                fly(sc, controller=ctrl, seed=base + k, design_result=dsg, report=False, adapt=adapt, plant_adapt=plant_adapt)
            )
            if progress is not None:
                progress(sum(len(r) for r in runs.values()), total)
    table = {
        label: {ctrl: _mean_or_none([f(r.summary) for r in runs[ctrl]]) for ctrl in controllers} for label, f in ROWS
    }
    result = {
        "scenario": sc.name,
        "controllers": list(controllers),
        "seeds": [base + k for k in range(seeds)],
        "table": table,
        "runs": {ctrl: [r.summary for r in runs[ctrl]] for ctrl in controllers},
    }
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        (out / "compare.json").write_text(json.dumps(result, indent=1, allow_nan=False, default=str))
        _overlay(out / "compare.png", sc.name, {c: runs[c][0] for c in controllers})
    return result


def _overlay(path: Path, name: str, runs: dict[str, FlightResult]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
    for ctrl, r in runs.items():
        log = r.log
        assert log is not None  # flown with the log kept (fly's default)
        e = np.linalg.norm(log.x_d[:, POS] - log.x[:, POS], axis=1)
        axes[0].plot(log.t_s, e, lw=1, label=ctrl)
        axes[1].plot(log.t_s, np.linalg.norm(log.x[:, VEL], axis=1), lw=1, label=ctrl)
        assert log.u_max is not None and log.u_min is not None
        du = np.abs(np.diff(log.u, axis=0)) / np.maximum(log.u_max - log.u_min, 1e-12)
        axes[2].plot(log.t_s[1:], du.max(axis=1), lw=0.8, label=ctrl)
    axes[0].set_ylabel("position error (ft)")
    axes[1].set_ylabel("speed (ft/s)")
    axes[2].set_ylabel("max |Δu| / range")
    axes[2].set_xlabel("time (s)")
    axes[0].set_title(f"{name}: controllers compared")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def print_table(result: dict[str, Any]) -> None:
    """Print the comparison as a rich table."""
    from rich.console import Console
    from rich.table import Table

    seeds = result["seeds"]
    t = Table(title=f"{result['scenario']}: mean over seed(s) {', '.join(map(str, seeds))}")
    t.add_column("figure")
    for c in result["controllers"]:
        t.add_column(c, justify="right")
    for label, row in result["table"].items():
        t.add_row(label, *["-" if row[c] is None else f"{row[c]:.4g}" for c in result["controllers"]])
    Console().print(t)
