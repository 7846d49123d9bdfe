"""What a result was made by: the amtc version and a hash of the scenario as flown.

``summary.json`` carries both (``amtc_version``, ``scenario_hash``), so two summaries can be
told to come from the same scenario whatever its file looked like: the hash is the SHA-256
of the *validated* scenario in a canonical JSON form (keys sorted, defaults filled in), not
of the file's text, so comments, key order and spelling (``5`` or ``5.0``) do not change it,
while any value that changes the flight does. A vehicle given as a file enters with its
content.
"""

from __future__ import annotations

import hashlib
import json

from amtc.scenario import Scenario

__all__ = ["scenario_hash", "version"]


def version() -> str:
    """The installed amtc version."""
    from amtc import __version__

    return __version__


def scenario_hash(scenario: Scenario) -> str:
    """``sha256:<hex>`` of the validated scenario's canonical JSON."""
    body = json.dumps(scenario.model_dump(mode="json"), sort_keys=True, separators=(",", ":"), allow_nan=False)
    h = hashlib.sha256(body.encode("utf-8"))
    if scenario.vehicle_path is not None and scenario.vehicle_path.is_file():
        h.update(b"\0vehicle\0")
        h.update(scenario.vehicle_path.read_bytes())
    return "sha256:" + h.hexdigest()
