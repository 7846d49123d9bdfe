"""Distributed flights: one process per component over Eclipse Zenoh (SPEC §1 (b), §8).

- :mod:`amtc.distributed.wire` — key expressions and the versioned message encoding;
- :mod:`amtc.distributed.bus` — Zenoh session (peer mode, loopback, no scouting);
- :mod:`amtc.distributed.component` — one component process (``run_component``);
- :mod:`amtc.distributed.run` — the supervisor (``fly_distributed``);
- :mod:`amtc.distributed.client` — bus file, commands with acknowledgement, monitor.

See ``docs/distributed.md``.
"""

from __future__ import annotations

from amtc.distributed.component import run_component
from amtc.distributed.run import Command, DistributedError, Kill, Pause, command, fly_distributed

__all__ = ["Command", "DistributedError", "Kill", "Pause", "command", "fly_distributed", "run_component"]
