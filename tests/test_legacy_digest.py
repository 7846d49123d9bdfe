"""Golden flights: the paper mission flown from a stored native flight configuration must
give, column for column, bit for bit, the log that the commit named in the digest file
produced (fa1c5d4, the last commit before the layout of issue 9).

``tests/data/legacy/paper.simconfig.json.gz`` is the complete ``SimConfig`` of that commit
(vehicle file text, design, mission); each variant overrides only the controller and the
adaptation switches. New configuration fields must default to today's behaviour, and new
log columns may be added: the stored columns are found by name.

A variant whose numerics were changed on purpose carries ``recorded_at`` (the commit that
recorded its digest again), ``reason`` and the ``history`` of its earlier figures; its
flight must still agree with the fa1c5d4 figure to round-off (the last test).
"""

from __future__ import annotations

import gzip
import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
from amtc import _core
from amtc.schema import LOG_COLUMNS, LOG_INDEX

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
    since = ref.get("recorded_at", DIGESTS["commit"][:7])
    assert differing == [], f"{variant}: columns differ from the flight recorded at {since}: {differing}"


@pytest.mark.parametrize("variant", sorted(v for v, d in DIGESTS["digests"].items() if d.get("history")))
def test_a_recorded_again_flight_differs_from_the_original_by_round_off_only(variant: str) -> None:
    ref = DIGESTS["digests"][variant]
    raw = _fly(ref["overrides"])
    x = raw[:, [LOG_INDEX[n] for n in ("x_ft", "y_ft", "z_ft")]]
    xd = raw[:, [LOG_INDEX[n] for n in ("xd_x_ft", "xd_y_ft", "xd_z_ft")]]
    rms = float(np.sqrt(np.mean(np.sum((xd - x) ** 2, axis=1))))
    original = ref["history"][0]["rms_x_ft"]
    assert abs(rms - original) <= 1e-9 * original, (rms, original)


def test_the_digest_can_fail() -> None:
    """Two controllers share the time column but no state column: a digest per column
    tells flights apart, so the comparison above is not vacuous."""
    a = DIGESTS["digests"]["switched"]["columns"]
    b = DIGESTS["digests"]["gain-scheduled"]["columns"]
    assert a["t_s"] == b["t_s"]
    assert all(a[c] != b[c] for c in ("x_ft", "vx_ft_s", "theta_rad"))
