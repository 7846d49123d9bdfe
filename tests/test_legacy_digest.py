"""Golden flights: the paper mission flown from a stored native flight configuration must
give, column for column, bit for bit, the log that the commit named in the digest file
produced (fa1c5d4, the last commit before the layout of issue 9).

``tests/data/legacy/paper.simconfig.json.gz`` is the complete ``SimConfig`` of that commit
(vehicle file text, design, mission); each variant overrides only the controller and the
adaptation switches. New configuration fields must default to today's behaviour, and new
log columns may be added: the stored columns are found by name.
"""

from __future__ import annotations

import gzip
import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from amtc import _core
from amtc.flight.metrics import LOG_COLUMNS

DATA = Path(__file__).parent / "data" / "legacy"
DIGESTS = json.loads((DATA / "paper.digests.json").read_text())


def _fly(overrides: dict[str, object]) -> np.ndarray:
    with gzip.open(DATA / "paper.simconfig.json.gz", "rt") as f:
        cfg = json.load(f)
    cfg["controller"] = overrides["controller"]
    cfg["adaptation"]["control"] = overrides["adaptation.control"]
    cfg["adaptation"]["plant"] = overrides["adaptation.plant"]
    sim = _core.Simulation(json.dumps(cfg, allow_nan=False))
    t = 0.0
    while not sim.advance_to(t := t + 5.0):
        pass
    return np.ascontiguousarray(np.asarray(sim.log(), dtype=np.float64))


@pytest.mark.parametrize("variant", sorted(DIGESTS["digests"]))
def test_paper_flight_is_bit_for_bit_the_recorded_one(variant: str) -> None:
    ref = DIGESTS["digests"][variant]
    raw = _fly(ref["overrides"])
    assert raw.shape[0] == ref["rows"]
    index = {name: i for i, name in enumerate(LOG_COLUMNS)}
    differing = [
        name
        for name, digest in ref["columns"].items()
        if hashlib.sha256(np.ascontiguousarray(raw[:, index[name]]).tobytes()).hexdigest() != digest
    ]
    assert differing == [], f"{variant}: columns differ from commit {DIGESTS['commit'][:7]}: {differing}"


def test_the_digest_can_fail() -> None:
    """Two controllers share the time column but no state column: a digest per column
    tells flights apart, so the comparison above is not vacuous."""
    a = DIGESTS["digests"]["switched"]["columns"]
    b = DIGESTS["digests"]["gain-scheduled"]["columns"]
    assert a["t_s"] == b["t_s"]
    assert all(a[c] != b[c] for c in ("x_ft", "vx_ft_s", "theta_rad"))
