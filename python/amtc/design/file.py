"""Design files: the off-line design of a scenario, saved and checked (SPEC §6).

A design holds everything computed off line for a scenario — each mode's trim, LQR gain
and membership, the trim schedule, and the trained active control models (ACMs) of the
transitions. ``amtc design SCENARIO -o FILE`` writes one; ``amtc fly --design FILE``
reads it; ``amtc fly`` without ``--design`` designs and caches.

The file is JSON with a format tag, a version and a SHA-256 checksum of its content, so
a truncated or edited file is rejected, and with the fingerprint of what it was designed
for (vehicle file, control period, mode set), so a design is never flown on a scenario it
does not fit.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from amtc import __version__
from amtc.errors import ConfigError

FORMAT = "amtc-design"
VERSION = 1


def _canonical(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)


def fingerprint(*, vehicle_toml: str, dt_s: float, modes: list[dict[str, Any]], transitions: list[list[str]]) -> str:
    """SHA-256 of what a design depends on: the vehicle, the control period, the mode set."""
    return hashlib.sha256(
        _canonical(
            {"vehicle": vehicle_toml, "dt_s": dt_s, "modes": modes, "transitions": transitions, "format": VERSION}
        ).encode()
    ).hexdigest()


def save(path: str | Path, content: dict[str, Any]) -> Path:
    """Write a design (``content`` as :func:`amtc.flight.design_to_dict` makes it)."""
    body = dict(content)
    doc = {
        "format": FORMAT,
        "version": VERSION,
        "amtc_version": __version__,
        "checksum": hashlib.sha256(_canonical(body).encode()).hexdigest(),
        "design": body,
    }
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_suffix(p.suffix + ".tmp")
    tmp.write_text(json.dumps(doc, indent=1, allow_nan=False))
    os.replace(tmp, p)  # never leave a half-written design behind
    return p


def load(path: str | Path) -> dict[str, Any]:
    """Read and check a design file; returns its ``design`` content.

    Raises
    ------
    ConfigError
        The file is missing, not JSON, of another format or version, or its checksum
        does not match its content (corrupt or edited).
    """
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read the design file ({exc.strerror})") from exc
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{p}: not a design file: invalid JSON at line {exc.lineno} ({exc.msg})") from exc
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise ConfigError(f"{p}: format = {doc.get('format') if isinstance(doc, dict) else '?'!r}: not an amtc design file")
    if doc.get("version") != VERSION:
        raise ConfigError(
            f"{p}: version = {doc.get('version')!r}: this amtc reads design version {VERSION}; re-run `amtc design`"
        )
    body = doc.get("design")
    if not isinstance(body, dict):
        raise ConfigError(f"{p}: design = missing: the file has no design content")
    digest = hashlib.sha256(_canonical(body).encode()).hexdigest()
    if digest != doc.get("checksum"):
        raise ConfigError(f"{p}: checksum = {doc.get('checksum')!r}: does not match the content (corrupt or edited file)")
    return body


def check_fits(body: dict[str, Any], *, expected_fingerprint: str, source: str) -> None:
    """Reject a design made for another vehicle, control period or mode set."""
    got = body.get("fingerprint")
    if got != expected_fingerprint:
        raise ConfigError(
            f"{source}: fingerprint = {str(got)[:12]}…: the design was made for another vehicle, "
            "control period or mode set than this scenario's; re-run `amtc design`"
        )


def cache_dir() -> Path:
    """Where ``amtc fly`` caches designs: ``$AMTC_CACHE_DIR`` or ``~/.cache/amtc``."""
    env = os.environ.get("AMTC_CACHE_DIR")
    return Path(env) if env else Path.home() / ".cache" / "amtc"


def to_jsonable(a: Any) -> Any:
    """numpy arrays and scalars to lists and floats."""
    if isinstance(a, np.ndarray):
        return a.tolist()
    if isinstance(a, (np.floating, np.integer)):
        return a.item()
    return a
