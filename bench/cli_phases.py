"""Where the wall time of ``amtc fly SCENARIO`` goes: a timeline of its phases.

    .venv/bin/python bench/cli_phases.py [SCENARIO] [--no-report] [--runs N]

Runs the command in this process (``amtc.cli.main``) with the phase boundaries stamped
(``time.perf_counter``, the monotonic clock every process shares), the report worker's
included (it writes its stamps to a pipe). Prints, per run, each stamp in seconds from
the start of the interpreter (``python -X importtime``'s zero is close: the interpreter's
own start, ≈ 20 ms, comes before), then the per-phase medians over the runs. The stamps
cost nothing measurable; the figures are those of a command whose imports are already
done up to ``amtc.cli`` (see the first stamp), so compare the total with
``bench/run.py``'s ``cli`` figure (a fresh process through a launcher).
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

CHILD = r"""
import os, sys, time
T0 = float(sys.argv[1]); fd = int(sys.argv[2])
def stamp(name):
    os.write(fd, f"{time.perf_counter() - T0:.4f} {os.getpid()} {name}\n".encode())
stamp("python started")
import amtc.cli as cli
stamp("amtc.cli imported")
import amtc.flight as F
from amtc.flight import reportproc, mcaplog
stamp("amtc.flight imported")
def wrap(mod, name, before=None, after=None):
    real = getattr(mod, name)
    def f(*a, **k):
        if before: stamp(before)
        r = real(*a, **k)
        if after: stamp(after)
        return r
    setattr(mod, name, f)
wrap(F, "get_design", "design: start", "design: done")
wrap(F._core, "Simulation", None, "native simulation built")
wrap(F, "stream_summary", "flight: done (summary)")
real_warm = reportproc._warm_up
def warm(*a):
    stamp("worker: warm-up start")
    real_warm(*a)
    stamp("worker: matplotlib imported, skeletons made")
    from amtc.flight import report  # imported by the warm-up (only in the worker)
    wrap(report, "_draw_all", "report: drawing", "report: plots written")
reportproc._warm_up = warm
wrap(F, "write_report_from_files", "report: start (reading log.csv)", "report: done")
wrap(mcaplog.McapLogWriter, "finish", "log.mcap: finishing", "log.mcap: done")
wrap(F, "write_summary_json", None, "events.csv, summary.json written")
real_start = reportproc.ReportWorker.start
def start(self, *a, **k):
    stamp("log.csv closed: worker started"); return real_start(self, *a, **k)
reportproc.ReportWorker.start = start
real_finish = reportproc.ReportWorker.finish
def finish(self):
    if self.pid: stamp("parent: waits for the worker")
    return real_finish(self)
reportproc.ReportWorker.finish = finish
sys.argv = ["amtc", "fly", *sys.argv[3:]]
real_exit = os._exit
def fast_exit(code):
    stamp("command returns (os._exit)"); real_exit(code)
os._exit = fast_exit
try:
    cli.main()
except SystemExit:
    stamp("command returns (sys.exit: interpreter teardown follows)")
"""


def one_run(scenario: str, extra: list[str]) -> list[tuple[float, int, str]]:
    import time

    r, w = os.pipe()
    with tempfile.TemporaryDirectory(prefix="amtc-phases-") as tmp:
        t0 = time.perf_counter()
        p = subprocess.Popen([sys.executable, "-c", CHILD, repr(t0), str(w), scenario, "--out", str(Path(tmp) / "o"),
                              "--quiet", *extra], pass_fds=(w,), stdout=subprocess.DEVNULL)
        os.close(w)
        data = b""
        while chunk := os.read(r, 65536):
            data += chunk
        p.wait()
        exited = time.perf_counter() - t0
    os.close(r)
    out = []
    for line in data.decode().splitlines():
        t, pid, name = line.split(" ", 2)
        out.append((float(t), int(pid), name))
    out.append((exited, p.pid, "process exited"))
    return out


def main() -> None:
    import argparse

    ap = argparse.ArgumentParser(description="A timeline of the phases of `amtc fly SCENARIO`.")
    ap.add_argument("scenario", nargs="?", default="paper")
    ap.add_argument("--runs", type=int, default=3)
    # Any other option (--no-report, --log csv, …) is passed on to `amtc fly`.
    opts, extra = ap.parse_known_args()
    scenario, runs = opts.scenario, opts.runs
    timelines = [one_run(scenario, extra) for _ in range(runs)]
    for k, tl in enumerate(timelines):
        parent = tl[0][1]
        print(f"run {k + 1} (load {os.getloadavg()[0]:.2f}):")
        for t, pid, name in sorted(tl):
            who = "" if pid == parent or name == "process exited" else "  [worker]"
            print(f"  {t:7.3f}  {name}{who}")
    names = [n for _, _, n in sorted(timelines[0])]
    print(f"median of {runs} runs:")
    for n in names:
        ts = [t for tl in timelines for t, _, m in tl if m == n]
        if len(ts) == runs:
            print(f"  {statistics.median(ts):7.3f}  {n}")


if __name__ == "__main__":
    main()
