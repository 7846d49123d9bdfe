"""The report drawn by a process forked before the flight (``amtc fly``).

:class:`ReportWorker` forks a child as the flight starts. While the parent flies (the
flight runs with the GIL released, on its own core), the child imports matplotlib, loads
its fonts and makes the plots' skeletons (:func:`amtc.flight.report.prepare`): ≈ 0.45 s
of import and ≈ 0.25 s of drawing that came after the flight before.
When the flight's summary is known and ``log.csv`` is complete, :meth:`ReportWorker.start`
hands the child the summary and the events (pickled through a pipe; the scenario and
the design it inherited at the fork) and the child writes the report with
:func:`amtc.flight.write_report_from_files`, the same function and arguments the parent
would call, so the files are the same bytes. Meanwhile the parent finishes the MCAP file,
``events.csv`` and ``summary.json``.

Whatever the child did not do (it failed, was killed, or the platform has no
``os.fork``) the parent does afterwards (:meth:`ReportWorker.finish` returns False and
the caller draws the report itself): the result never depends on the child.
"""

from __future__ import annotations

import os
import pickle
import select
from collections.abc import Callable
from typing import Any

__all__ = ["ReportWorker"]


def _read_all(fd: int) -> bytes:
    parts: list[bytes] = []
    while True:
        b = os.read(fd, 1 << 20)
        if not b:
            return b"".join(parts)
        parts.append(b)


def _warm_up(job_ready: Any = None) -> None:
    """Import matplotlib and the report, load the font (one small text drawn), and make
    the plots' skeletons (:func:`amtc.flight.report.prepare`) until ``job_ready()`` says
    the flight is over (a loaded machine: the drawing then starts at once and makes the
    rest itself), so that the real plots start drawing at once."""
    import matplotlib.pyplot as plt
    import mpl_toolkits.mplot3d  # noqa: F401 - the path plot's axes

    from amtc.flight import report

    fig = plt.figure(figsize=(1, 1))
    fig.text(0.5, 0.5, "0.5 α", fontsize="small")
    fig.canvas.draw()
    plt.close(fig)
    report.prepare(stop=job_ready)


class ReportWorker:
    """A child process forked now that draws a report when :meth:`start` gives it the
    summary and events; ``draw(summary, events)`` is called in the child (it inherited
    every other argument at the fork).

    ``active`` is False when there is no ``os.fork``: :meth:`finish` then returns False.
    """

    def __init__(self, draw: Callable[[dict[str, Any], list[dict[str, Any]]], None]) -> None:
        self.pid = 0
        self._w = -1
        if not hasattr(os, "fork"):
            return
        r, w = os.pipe()
        pid = os.fork()
        if pid == 0:  # pragma: no cover - the child (coverage does not follow it)
            code = 1
            try:
                os.close(w)
                _warm_up(lambda: bool(select.select([r], [], [], 0)[0]))
                data = _read_all(r)
                if data:
                    summary, events = pickle.loads(data)
                    draw(summary, events)
                    code = 0
            except BaseException:  # noqa: BLE001, S110 - the parent draws what is missing
                code = 1
            os._exit(code)
        os.close(r)
        self.pid, self._w = pid, w

    @property
    def active(self) -> bool:
        return self.pid != 0

    def start(self, summary: dict[str, Any], events: list[dict[str, Any]]) -> None:
        """Have the child draw the report of ``summary`` and ``events`` (returns at once)."""
        if self._w < 0:
            return
        data = pickle.dumps((summary, events), protocol=pickle.HIGHEST_PROTOCOL)
        try:
            view = memoryview(data)
            while view:
                view = view[os.write(self._w, view):]
        except OSError:
            pass  # the child is gone: finish() reports it
        finally:
            os.close(self._w)
            self._w = -1

    def finish(self) -> bool:
        """Wait for the child; True when it drew the report (else the caller draws it).
        Without :meth:`start` the child is told there is nothing to draw."""
        if self._w >= 0:
            os.close(self._w)  # end of file: the child exits without drawing
            self._w = -1
        if not self.pid:
            return False
        _, status = os.waitpid(self.pid, 0)
        self.pid = 0
        return os.waitstatus_to_exitcode(status) == 0
