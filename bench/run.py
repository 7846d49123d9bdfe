"""Run the amtc benchmarks and print their figures as one JSON object (``make bench``).

Builds the native ``SimConfig`` of the built-in ``paper`` scenario with the same Python
design step as ``amtc fly``, runs the release-built benchmark binaries of the
``amtc-bench`` crate, times the baselines next to them (the numpy twin of the LQ sweep,
JSBSim's ah1s helicopter at the same time step, the previous sweep inside the ``lq``
binary), flies ``amtc fly paper`` end to end, and — unless ``--quick`` (``make
bench-quick``) — a one-hour mission for the CLI's peak memory and a distributed flight for
the state → command latency. Prints one JSON object on stdout: the headline figures at the
top level (``lq``, ``adaptive_step_us``, ``plant_adaptation_step_us``, ``plant``, ``sil``,
``cli``, ``memory``, ``distributed``, ``machine``) and every detail under ``details``.
What each figure means: ``bench/README.md``.

Run with ``.venv/bin/python bench/run.py [--quick]`` from anywhere (cargo runs in the
repository root). Exits non-zero, with the failing command's stderr, if a benchmark fails.
"""

from __future__ import annotations

import json
import statistics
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


def numpy_ns_per_solve(p: dict[str, Any]) -> float:
    """Median ns per call of :func:`numpy_sweep` over 7 batches of ≈ 60 ms."""
    import time

    import numpy as np

    reps = max(4, 3000 // p["n"])
    batches = []
    for _ in range(7):
        t0 = time.perf_counter()
        for _ in range(reps):
            numpy_sweep(p)
        batches.append((time.perf_counter() - t0) / reps * 1e9)
    return float(np.median(batches))


def lq_bench(horizons: tuple[int, ...] = (5, 20, 100)) -> dict[str, Any]:
    """The library's sweep against the previous sweep (both in the ``lq`` binary) and the
    numpy recursion, on the same problems, in the same run."""
    import numpy as np

    problems = {n: lq_problem(n) for n in horizons}
    with tempfile.TemporaryDirectory(prefix="amtc-bench-") as tmp:
        paths = []
        for n, p in problems.items():
            path = Path(tmp) / f"lq{n}.json"
            path.write_text(json.dumps(p), encoding="utf-8")
            paths.append(str(path))
        rust = run_bench("lq", *paths)
    out: dict[str, Any] = {"kernel": rust["kernel"], "horizons": {}}
    for r in rust["problems"]:
        p = problems[r["n"]]
        u_np = numpy_sweep(p)
        ns_np = numpy_ns_per_solve(p)
        diff = float(np.max(np.abs(np.asarray(r["u_f"]) - u_np)) / max(np.max(np.abs(u_np)), 1e-300))
        out["horizons"][str(r["n"])] = {
            "rust_ns_per_solve": r["ns_per_solve"],
            "previous_ns_per_solve": r["previous_ns_per_solve"],
            "numpy_ns_per_solve": ns_np,
            "best_ns_per_solve": r["best_ns_per_solve"],
            "previous_best_ns_per_solve": r["previous_best_ns_per_solve"],
            "speedup_vs_numpy": ns_np / r["ns_per_solve"],
            "speedup_vs_previous": r["speedup_vs_previous"],
            "max_relative_difference_vs_numpy": diff,
            "max_relative_difference_vs_previous": r["previous_max_relative_difference"],
        }
    return out


JSBSIM_SCRIPT = r"""
import json, sys, time
import jsbsim
dt, reps, chunk = float(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
fdm = jsbsim.FGFDMExec(None)
fdm.set_debug_level(0)
if not fdm.load_model("ah1s"):
    raise SystemExit("jsbsim: cannot load ah1s")
fdm.set_dt(dt)
fdm["ic/h-sl-ft"] = 3000.0
fdm["ic/u-fps"] = 0.0
fdm.run_ic()
batches = []
for _ in range(reps):
    fdm.reset_to_initial_conditions(0)
    t0 = time.perf_counter()
    for _ in range(chunk):
        fdm.run()
    batches.append((time.perf_counter() - t0) / chunk * 1e6)
batches.sort()
sys.stderr.write("JSBSIM " + json.dumps({"us_per_step": batches[len(batches) // 2], "version": jsbsim.__version__,
                 "steps_per_rep": chunk, "repetitions": reps,
                 "rel_spread": (batches[-1] - batches[0]) / batches[len(batches) // 2]}) + "\n")
"""


def jsbsim_bench(dt_s: float) -> dict[str, Any]:
    """JSBSim's ah1s helicopter (the ``jsbsim`` package, a bench-only dependency) stepped at
    ``dt_s``: µs per ``FGFDMExec.run()`` (one time step of its whole model), median over 9
    batches of 1000 steps (2 s simulated, restarted from the initial condition each batch
    so the untrimmed helicopter stays in the air). In a child process: JSBSim writes its
    banner to the C stdout."""
    cmd = [sys.executable, "-c", JSBSIM_SCRIPT, str(dt_s), "9", "1000"]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    line = [ln for ln in proc.stderr.splitlines() if ln.startswith("JSBSIM ")]
    if proc.returncode != 0 or not line:
        sys.stderr.write(proc.stderr)
        raise SystemExit("bench/run.py: the JSBSim benchmark failed (is the `bench` extra installed?)")
    return json.loads(line[-1][len("JSBSIM "):])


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


def sil_configs() -> dict[str, dict[str, Any]]:
    """Native flight configurations of the paper mission: the amtc controller with
    adaptation (the scenario's switches), the same with control and plant adaptation off,
    and the switched controller."""
    sc = load_scenario(SCENARIO)
    dsg = flight.design_for(sc)
    adapt = flight.sim_config(sc, dsg, controller="amtc", seed=None)
    no_adapt = json.loads(json.dumps(adapt))
    no_adapt["adaptation"]["control"] = False
    no_adapt["adaptation"]["plant"] = False
    switched = flight.sim_config(sc, dsg, controller="switched", seed=None)
    return {"adapt": adapt, "no_adapt": no_adapt, "switched": switched}


def amtc_cli() -> list[str]:
    exe = Path(sys.executable).with_name("amtc")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "amtc.cli"]


#: Spawns argv[1:], waits (wait4), then prints the child's stdout and a last line of JSON:
#: wall time, exit code and peak resident set (KiB).
_LAUNCHER = """
import json, os, subprocess, sys, time
t0 = time.perf_counter()
p = subprocess.Popen(sys.argv[1:], stdout=subprocess.PIPE)
out = p.stdout.read()
_, st, ru = os.wait4(p.pid, 0)
wall = time.perf_counter() - t0
sys.stdout.write(out.decode())
if out and not out.endswith(b"\\n"):
    sys.stdout.write("\\n")
print(json.dumps({"wall_s": wall, "returncode": os.waitstatus_to_exitcode(st), "maxrss_kib": ru.ru_maxrss}))
"""


def run_cli_flight(scenario: str, out: Path, *extra: str) -> dict[str, Any]:
    """``amtc fly SCENARIO --out OUT --quiet [EXTRA]`` in a child process: wall time, the
    flight's simulated time (from its summary.json) and the child's peak resident set
    (``wait4``)."""
    cmd = [*amtc_cli(), "fly", scenario, "--out", str(out), "--quiet", *extra]
    # Linux starts a child's peak RSS (ru_maxrss) at the high-water mark of the address
    # space its exec replaced: spawned from this process (numpy, JSBSim: ~160 MB) every
    # flight measured at least this process's peak. A small launcher spawns the flight and
    # reports its wait4 figures, so the peak is the flight's own.
    launcher = [sys.executable, "-S", "-c", _LAUNCHER, *cmd]
    proc = subprocess.run(launcher, cwd=ROOT, capture_output=True, check=False)
    *out_lines, last = proc.stdout.decode().rstrip("\n").split("\n")
    fig = json.loads(last)
    wall, rss_kib = float(fig["wall_s"]), float(fig["maxrss_kib"])
    proc.returncode = int(fig["returncode"])
    stdout, stderr = "\n".join(out_lines), proc.stderr.decode()
    if proc.returncode not in (0, 1):
        sys.stderr.write(stderr)
        raise SystemExit(f"bench/run.py: `{' '.join(cmd)}` exited {proc.returncode}")
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    t_flight = float(summary.get("flight_time_s") or summary.get("duration_s") or 0.0)
    return {
        "scenario": scenario,
        "wall_s": wall,
        "flight_time_s": t_flight,
        "real_time_factor": t_flight / wall if wall > 0 else float("nan"),
        "peak_rss_mb": rss_kib / 1024.0,  # KiB on Linux
        "completed": proc.returncode == 0,
        "summary_line": stdout.strip().splitlines()[0] if stdout.strip() else "",
    }


def python_floor(repeats: int = 5) -> dict[str, float]:
    """Median wall time of `python -c pass` and `python -c "import numpy"` in child
    processes (the floor under any `amtc` command), timed like :func:`run_cli_flight`."""
    import time

    out: dict[str, float] = {}
    for key, code in (("python_start_s", "pass"), ("numpy_import_s", "import numpy")):
        walls = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-c", code], check=True)
            walls.append(time.perf_counter() - t0)
        out[key] = statistics.median(walls)
    return out


def distributed_bench(scenario: str = "hover-short", speed_up: float = 5.0, *, secured: bool = True) -> dict[str, Any]:
    """A distributed flight (one process per component over Zenoh on loopback) of
    ``scenario`` at ``speed_up``: the vehicle's state → command latency. ``secured``: the
    default security (per-role credentials, mutual TLS, access control and its audit);
    False: none (the same-run baseline of its cost)."""
    from amtc.distributed import fly_distributed

    sc = load_scenario(scenario)
    with tempfile.TemporaryDirectory(prefix="amtc-bench-") as tmp:
        res = fly_distributed(sc, out_dir=Path(tmp) / "out", speed_up=speed_up, report=False,
                              **({} if secured else {"auth": False}))
        run_file = json.loads((Path(tmp) / "out" / "distributed" / "run.json").read_text(encoding="utf-8"))
    d = res.summary["distributed"]
    return {"scenario": scenario, "speed_up": speed_up, "completed": res.completed, "end": d["end"],
            "latency_state_to_command_ms": d["latency_state_to_command_ms"], "cpu_plan": run_file.get("cpus")}


def machine() -> dict[str, Any]:
    import os
    import platform

    model = ""
    try:
        for ln in Path("/proc/cpuinfo").read_text().splitlines():
            if ln.startswith("model name"):
                model = ln.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpus": os.cpu_count(), "cpu": model, "platform": platform.platform(),
            "load_avg_1_5_15": [round(v, 2) for v in os.getloadavg()]}


def main(argv: list[str] | None = None) -> int:
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="skip the hour-long mission and the distributed flight")
    args = ap.parse_args(argv)
    m_start = machine()
    details: dict[str, Any] = {}
    plant = run_bench("plant")
    details["plant"] = plant
    sub_s = float(plant["substep_s"])
    jsb = jsbsim_bench(sub_s)
    details["jsbsim"] = jsb
    plant_us = plant["rk4_500hz"]["hover"]["ns_per_substep"] / 1e3
    sil: dict[str, float] = {}
    with tempfile.TemporaryDirectory(prefix="amtc-bench-") as tmp:
        for name, cfg in sil_configs().items():
            path = Path(tmp) / f"{SCENARIO}.{name}.simconfig.json"
            path.write_text(json.dumps(cfg, allow_nan=False), encoding="utf-8")
            fl = run_bench("flight", str(path))
            details[f"flight_{name}"] = fl
            sil[name] = fl["unprofiled"]["real_time_factor"] if "unprofiled" in fl else fl["real_time_factor"]
    lq = lq_bench()
    details["lq_sweep"] = lq
    # Three runs of the adaptive step (each 20 000 calls, ≈ 0.7 s): the median of their
    # p50s and of their p99s, so a stretch of a few tenths of a second in which the shared
    # host runs slow does not stand for the figure (every run kept in the details).
    adapt_runs = [adapt_bench() for _ in range(3)]
    details["adaptive_step_runs"] = adapt_runs
    adapt = {part: {k: statistics.median(r[part][k] for r in adapt_runs) for k in ("p50", "p99")}
             for part in ("control_step_us", "plant_step_us")}
    with tempfile.TemporaryDirectory(prefix="amtc-bench-") as tmp:
        # The first flight after a build designs the scenario (the design cache is keyed
        # on the native module): not timed, so the figure is the flight's, not the design's.
        warm = run_cli_flight(SCENARIO, Path(tmp) / "warm", "--no-report", "--log", "csv")
        # Best of 3 (the shared machine's other work only ever adds time); every run kept.
        runs = [run_cli_flight(SCENARIO, Path(tmp) / f"out{k}") for k in range(3)]
        cli = dict(min(runs, key=lambda r: r["wall_s"]), wall_s_runs=[r["wall_s"] for r in runs])
        no_report = run_cli_flight(SCENARIO, Path(tmp) / "no-report", "--no-report")
        lean = run_cli_flight(SCENARIO, Path(tmp) / "lean", "--no-report", "--log", "csv")
    floor = python_floor()
    details["cli"] = cli
    details["cli_warm_up"] = warm
    details["cli_no_report"] = no_report
    details["cli_no_report_csv"] = lean
    details["cli_floor"] = floor
    result: dict[str, Any] = {
        "lq": {
            "kernel": lq["kernel"],
            "speedup_vs_numpy": {n: h["speedup_vs_numpy"] for n, h in lq["horizons"].items()},
            "speedup_vs_previous": {n: h["speedup_vs_previous"] for n, h in lq["horizons"].items()},
            "us_per_solve": {n: h["rust_ns_per_solve"] / 1e3 for n, h in lq["horizons"].items()},
        },
        "adaptive_step_us": {k: adapt["control_step_us"][k] for k in ("p50", "p99")},
        "plant_adaptation_step_us": {k: adapt["plant_step_us"][k] for k in ("p50", "p99")},
        "plant": {"step_us": plant_us, "speedup_vs_jsbsim": jsb["us_per_step"] / plant_us,
                  "jsbsim_step_us": jsb["us_per_step"], "dt_s": sub_s},
        "sil": {"real_time_factor": sil},
        "cli": {"real_time_factor": cli["real_time_factor"], "wall_s": cli["wall_s"], "wall_s_runs": cli["wall_s_runs"],
                "flight_time_s": cli["flight_time_s"],
                "no_report": {"real_time_factor": no_report["real_time_factor"], "wall_s": no_report["wall_s"]},
                "no_report_log_csv": {"real_time_factor": lean["real_time_factor"], "wall_s": lean["wall_s"]},
                # Same-run baselines: an empty interpreter and `import numpy` (the floor of
                # any Python CLI that flies with numpy), and the command's wall over them.
                "python_start_s": floor["python_start_s"], "numpy_import_s": floor["numpy_import_s"],
                "wall_over_numpy_import": cli["wall_s"] / floor["numpy_import_s"],
                "no_report_wall_over_numpy_import": no_report["wall_s"] / floor["numpy_import_s"]},
    }
    if not args.quick:
        with tempfile.TemporaryDirectory(prefix="amtc-bench-") as tmp:
            hour = run_cli_flight(str(ROOT / "bench" / "scenarios" / "hour.yaml"), Path(tmp) / "out")
        details["hour_mission"] = hour
        result["memory"] = {"hour_mission_peak_mb": hour["peak_rss_mb"], "flight_time_s": hour["flight_time_s"],
                            "paper_peak_mb": cli["peak_rss_mb"]}
        # Three flights each, secured and not, alternating: the median of the flights' p50s
        # and of their p99s (a single flight's p99 is its ≈ 25 worst steps, and a few
        # tenths of a second of a slow host move it); every flight kept in the details.
        dists, plains = [], []
        for _ in range(3):
            dists.append(distributed_bench())
            plains.append(distributed_bench(secured=False))
        details["distributed"] = dists
        details["distributed_no_security"] = plains

        def med(flights: list[dict[str, Any]]) -> dict[str, float]:
            return {k: statistics.median(f["latency_state_to_command_ms"][k] for f in flights) for k in ("p50", "p99")}

        result["distributed"] = {"latency_ms": med(dists), "speed_up": dists[0]["speed_up"],
                                 "scenario": dists[0]["scenario"], "flights": len(dists),
                                 "latency_ms_no_security": med(plains),
                                 "p99_of_each_flight": [f["latency_state_to_command_ms"]["p99"] for f in dists]}
    result["machine"] = {**m_start, "load_avg_at_end": machine()["load_avg_1_5_15"]}
    result["details"] = details
    json.dump(result, sys.stdout, indent=2)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
