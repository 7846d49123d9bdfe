"""The report drawn by a process forked at the start of ``amtc fly``.

:class:`ReportWorker` forks a child before the parent imports the flight's modules.
While the parent loads the scenario and the design and flies (the flight runs with the
GIL released, on its own core), the child imports matplotlib, loads its fonts and, once
the parent has sent the scenario and the design (:meth:`ReportWorker.context`), makes
the plots' skeletons (:func:`amtc.flight.report.prepare`): ≈ 0.45 s of import and
≈ 0.25 s of drawing that came after the flight before. When the flight's summary is known
and ``log.csv`` is complete, :meth:`ReportWorker.start` hands the child the summary and
the events (pickled through a pipe) and the child writes the report with
:func:`amtc.flight.write_report_from_files`, the same function and arguments the parent
would call, so the files are the same bytes. Meanwhile the parent finishes the MCAP file,
``events.csv`` and ``summary.json``.

Whatever the child did not do (it failed, was killed, or the platform has no
``os.fork``) the parent does afterwards (:meth:`ReportWorker.finish` returns False and
the caller draws the report itself): the result never depends on the child.
"""

from __future__ import annotations

import gc
import os
import pickle
import select
from collections.abc import Callable
from typing import Any

__all__ = ["ReportWorker"]


def _read_exactly(fd: int, n: int) -> bytes | None:
    parts: list[bytes] = []
    while n:
        b = os.read(fd, min(n, 1 << 20))
        if not b:
            return None
        parts.append(b)
        n -= len(b)
    return b"".join(parts)


def _read_message(fd: int) -> Any:
    """The next pickled message of the pipe (length first), or None at its end."""
    head = _read_exactly(fd, 8)
    if head is None:
        return None
    body = _read_exactly(fd, int.from_bytes(head, "little"))
    return None if body is None else pickle.loads(body)


def _warm_up() -> None:
    """Import matplotlib and the report, and load the font (one small text drawn)."""
    import matplotlib.pyplot as plt
    import mpl_toolkits.mplot3d  # noqa: F401 - the path plot's axes

    import amtc.flight.report  # noqa: F401 - pyplot on Agg

    fig = plt.figure(figsize=(1, 1))
    fig.text(0.5, 0.5, "0.5 α", fontsize="small")
    fig.canvas.draw()
    plt.close(fig)


class ReportWorker:
    """A child process forked now that draws a report: :meth:`context` gives it what the
    report is of (the scenario and the design, as soon as the parent has them),
    :meth:`start` the summary and the events; the child then calls
    ``draw(context, summary, events)``. Between the two it makes the plots' skeletons
    (:func:`amtc.flight.report.prepare`) until the summary arrives.

    ``active`` is False when there is no ``os.fork``: :meth:`finish` then returns False.
    """

    def __init__(self, draw: Callable[[Any, dict[str, Any], list[dict[str, Any]]], None]) -> None:
        self.pid = 0
        self._w = -1
        self._sender: Any = None
        self._started = False
        if not hasattr(os, "fork"):
            return
        r, w = os.pipe()
        pid = os.fork()
        if pid == 0:  # pragma: no cover - the child (coverage does not follow it)
            code = 1
            try:
                os.close(w)
                # No cyclic garbage collection in this short-lived process (it ends with
                # os._exit once the report is written): matplotlib's import, the
                # skeletons and the drawing make a few hundred thousand objects, and the
                # collector's passes over them cost ≈ 25 % of its work and free little
                # (the figures' cycles: a few MB, docs/performance.md, session 9).
                gc.disable()
                _warm_up()
                context = _read_message(r)
                if context is not None:
                    from amtc.flight import report

                    report.prepare(stop=lambda: bool(select.select([r], [], [], 0)[0]))
                    job = _read_message(r)
                    if job is not None:
                        draw(context, *job)
                        code = 0
            except BaseException:  # noqa: BLE001, S110 - the parent draws what is missing
                code = 1
            os._exit(code)
        os.close(r)
        self.pid, self._w = pid, w

    @property
    def active(self) -> bool:
        return self.pid != 0

    def _send(self, obj: Any) -> None:
        if self._w < 0:
            return
        data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
        try:
            view = memoryview(len(data).to_bytes(8, "little") + data)
            while view:
                view = view[os.write(self._w, view):]
        except OSError:  # the child is gone: finish() reports it
            pass

    def context(self, context: Any) -> None:
        """What the report is of. Returns at once: a thread writes it (the child reads it
        once matplotlib is imported, and a pipe holds 64 KiB)."""
        import threading

        if self._w >= 0:
            self._sender = threading.Thread(target=self._send, args=(context,), name="amtc-report-context", daemon=True)
            self._sender.start()

    def _sent(self) -> None:
        if self._sender is not None:
            self._sender.join()
            self._sender = None

    def start(self, summary: dict[str, Any], events: list[dict[str, Any]]) -> None:
        """Have the child draw the report of ``summary`` and ``events`` (returns at once)."""
        self._sent()
        self._started = True
        self._send((summary, events))
        if self._w >= 0:
            os.close(self._w)
            self._w = -1

    def finish(self) -> bool:
        """Wait for the child; True when it drew the report (else the caller draws it).
        Without :meth:`start` (the command failed) the child is stopped."""
        if not self.pid:
            return False
        if not self._started:
            import signal

            os.kill(self.pid, signal.SIGKILL)  # (it writes nothing before start)
        self._sent()  # (returns: the pipe's reader is gone or reads the context)
        if self._w >= 0:
            os.close(self._w)
            self._w = -1
        _, status = os.waitpid(self.pid, 0)
        self.pid = 0
        return os.waitstatus_to_exitcode(status) == 0
