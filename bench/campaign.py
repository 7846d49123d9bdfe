"""Campaign throughput: runs per second of ``amtc campaign`` on a local Dask cluster of 1 and
2 workers against the serial ``amtc compare`` loop, all in the same run; prints one JSON
object.

The same flights in each: the built-in ``hover-short`` scenario, controllers ``switched``
and ``gain-scheduled``, ``SEEDS`` seeds each (no varied parameters: a campaign then flies
exactly what ``compare`` flies, one design shared by all). ``compare`` flies them one after
another in this process; the campaign ships them to the cluster's worker processes. Two
figures per campaign: ``runs_per_s`` over the runs alone (the cluster already started, the
design already shipped), and ``runs_per_s_with_startup`` over the whole call (starting the
workers, which import amtc, numpy and scipy, is a fixed cost of a few seconds). Read the
ratios (``ratio_*_to_compare``, ``ratio_2_to_1_worker``), not the absolute rates: the
machine is shared. On 2 cores the 2-worker ratio is bounded by 2 and by whatever else runs.

Run with ``.venv/bin/python bench/campaign.py [SEEDS]`` (default 6 seeds: 12 runs per
measurement, about a minute in all).
"""

from __future__ import annotations

import json
import sys
import tempfile
import time
from pathlib import Path

SCENARIO = "hover-short"
CONTROLLERS = ("switched", "gain-scheduled")


def main() -> None:
    from amtc.flight import campaign as cmod
    from amtc.flight import get_design
    from amtc.flight.compare import compare
    from amtc.scenario import load_scenario

    seeds = int(sys.argv[1]) if len(sys.argv) > 1 else 6
    sc = load_scenario(SCENARIO)
    dsg = get_design(sc)  # designed (or read from the cache) once, outside every measurement
    n = len(CONTROLLERS) * seeds

    t0 = time.perf_counter()
    compare(sc, list(CONTROLLERS), seeds=seeds, design_result=dsg)
    serial_s = time.perf_counter() - t0

    out: dict[str, object] = {
        "scenario": SCENARIO,
        "controllers": list(CONTROLLERS),
        "seeds": seeds,
        "runs": n,
        "compare_serial": {"wall_s": serial_s, "runs_per_s": n / serial_s},
    }
    loaded = cmod.campaign_from_options(SCENARIO, controllers=list(CONTROLLERS), seeds=seeds, seed=1, keep_worst=0)
    for workers in (1, 2):
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            res = cmod.run_campaign(loaded, out_dir=Path(tmp), workers=workers)
            total_s = time.perf_counter() - t0
        out[f"campaign_{workers}_worker"] = {
            "workers": res["workers"],
            "runs_wall_s": res["runs_wall_time_s"],
            "runs_per_s": res["runs_per_s"],
            "wall_s": total_s,
            "runs_per_s_with_startup": n / total_s,
            "errors": res["errors"],
        }
    c1, c2 = out["campaign_1_worker"], out["campaign_2_worker"]
    base = n / serial_s
    out["ratio_1_worker_to_compare"] = c1["runs_per_s"] / base  # type: ignore[index]
    out["ratio_2_worker_to_compare"] = c2["runs_per_s"] / base  # type: ignore[index]
    out["ratio_2_to_1_worker"] = c2["runs_per_s"] / c1["runs_per_s"]  # type: ignore[index]
    out["ratio_2_worker_with_startup_to_compare"] = c2["runs_per_s_with_startup"] / base  # type: ignore[index]
    print(json.dumps(out, indent=1))


if __name__ == "__main__":  # the workers are spawned processes that import this file
    main()
