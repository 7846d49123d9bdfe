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


def lq_problem(n: int, seed: int = 7) -> dict[str, Any]:
    """A seeded random finite-horizon LQ problem of the adaptation's size (13 states, 5
    inputs), with a non-zero affine term Δf*; Φ from a real design (the paper's fwd20
    mode) so it is representative, Γ, Q, R from that design too."""
    import numpy as np

    rng = np.random.default_rng(seed)
    sc = load_scenario(SCENARIO)
    from amtc import design

    loc = design.design_local_controller("fwd20", 20.0, dt=sc.dt_s)
    return {
        "phi": loc.Phi.tolist(),
        "gamma": loc.Gamma.tolist(),
        "q": loc.Q.tolist(),
        "r": loc.R.tolist(),
        "df": (rng.normal(size=13) * 0.01).tolist(),
        "dx_d": (rng.normal(size=(n + 1, 13)) * 0.5).tolist(),
        "n": n,
    }


def numpy_sweep(p: dict[str, Any]) -> Any:
    """The same recursion (SPEC §7 steps 4–5) written straightforwardly with numpy."""
    import numpy as np

    Phi, G, Q, R = (np.asarray(p[k]) for k in ("phi", "gamma", "q", "r"))
    df = np.asarray(p["df"])
    dxd = np.asarray(p["dx_d"])
    n = p["n"]
    S = np.zeros((13, 13))
    g = np.zeros(13)
    u_f = None
    for i in range(n - 1, -1, -1):
        M = R + G.T @ S @ G
        Minv_GT = np.linalg.solve(M, G.T)
        u_f = -Minv_GT @ (g + S @ df)
        L = Phi - G @ (Minv_GT @ S @ Phi)
        g_new = L.T @ (g + S @ df) - Q @ dxd[i]
        S = Q + Phi.T @ S @ L
        g = g_new
    return u_f


def lq_bench(n: int = 20) -> dict[str, Any]:
    """Rust sweep against the numpy recursion on the same problem, in the same run."""
    import time

    import numpy as np

    p = lq_problem(n)
    with tempfile.TemporaryDirectory(prefix="amtc-bench-") as tmp:
        path = Path(tmp) / "lq.json"
        path.write_text(json.dumps(p), encoding="utf-8")
        rust = run_bench("lq", str(path))
    u_np = numpy_sweep(p)
    reps, batches = 200, []
    for _ in range(7):
        t0 = time.perf_counter()
        for _ in range(reps):
            numpy_sweep(p)
        batches.append((time.perf_counter() - t0) / reps * 1e9)
    ns_np = float(np.median(batches))
    diff = float(np.max(np.abs(np.asarray(rust["u_f"]) - u_np)) / max(np.max(np.abs(u_np)), 1e-300))
    return {
        "horizon": n,
        "rust_ns_per_solve": rust["ns_per_solve"],
        "numpy_ns_per_solve": ns_np,
        "speedup_vs_numpy": ns_np / rust["ns_per_solve"],
        "max_relative_difference": diff,
    }


def adapt_bench() -> dict[str, Any]:
    """One full adaptive control step (``ControlAdaptation::step`` at N = 20, and the plant
    adaptation step before it) on the ``paper`` design's hover~fwd20 transition: p50, p99
    and mean µs per call (``bench/src/bin/adapt.rs``)."""
    sc = load_scenario(SCENARIO)
    cfg = flight.sim_config(sc, flight.design_for(sc), controller="amtc", seed=None)
    with tempfile.TemporaryDirectory(prefix="amtc-bench-") as tmp:
        path = Path(tmp) / "adapt.simconfig.json"
        path.write_text(json.dumps(cfg, allow_nan=False), encoding="utf-8")
        return run_bench("adapt", str(path))


def main() -> int:
    cfg = paper_sim_config()
    with tempfile.TemporaryDirectory(prefix="amtc-bench-") as tmp:
        path = Path(tmp) / f"{SCENARIO}.simconfig.json"
        path.write_text(json.dumps(cfg, allow_nan=False), encoding="utf-8")
        plant = run_bench("plant")
        fl = run_bench("flight", str(path))
    lq = lq_bench()
    adapt = adapt_bench()
    json.dump({"plant": plant, "flight": fl, "lq_sweep": lq, "adaptive_step": adapt}, sys.stdout, indent=2)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
