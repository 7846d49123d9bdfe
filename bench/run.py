"""Run the amtc benchmarks and print their figures as one JSON object (``make bench``).

Builds the native ``SimConfig`` of the built-in ``paper`` scenario (switched controller,
the scenario's own turbulence seed) with the same Python design step as ``amtc fly``,
writes it to a temporary file, runs the two release-built benchmark binaries of the
``amtc-bench`` crate and prints ``{"plant": {...}, "flight": {...}}`` on stdout. What
each figure means: ``bench/README.md``.

Run with ``.venv/bin/python bench/run.py`` from anywhere (cargo runs in the repository
root). Exits non-zero, with the failing command's stderr, if a benchmark fails.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

from amtc import flight
from amtc.scenario import load_scenario

ROOT = Path(__file__).resolve().parent.parent
SCENARIO = "paper"
CONTROLLER = "switched"


def paper_sim_config() -> dict[str, Any]:
    """The native flight configuration of the ``paper`` scenario, as ``amtc fly`` builds it."""
    sc = load_scenario(SCENARIO)
    dsg = flight.design_for(sc)
    return flight.sim_config(sc, dsg, controller=CONTROLLER, seed=None)


def run_bench(binary: str, *args: str) -> dict[str, Any]:
    """Run ``cargo run --release -q -p amtc-bench --bin BINARY ARGS`` and parse its JSON."""
    cmd = ["cargo", "run", "--release", "-q", "-p", "amtc-bench", "--bin", binary, "--", *args]
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        sys.stderr.write(proc.stderr)
        raise SystemExit(f"bench/run.py: `{' '.join(cmd)}` exited {proc.returncode}")
    try:
        return json.loads(proc.stdout)
    except json.JSONDecodeError as e:
        raise SystemExit(f"bench/run.py: `{binary}` printed no JSON object ({e}): {proc.stdout[:200]!r}") from e


def main() -> int:
    cfg = paper_sim_config()
    with tempfile.TemporaryDirectory(prefix="amtc-bench-") as tmp:
        path = Path(tmp) / f"{SCENARIO}.simconfig.json"
        path.write_text(json.dumps(cfg, allow_nan=False), encoding="utf-8")
        plant = run_bench("plant")
        fl = run_bench("flight", str(path))
    json.dump({"plant": plant, "flight": fl}, sys.stdout, indent=2)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
