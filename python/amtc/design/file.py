"""Design files: the off-line design of a scenario, saved and checked (SPEC §6).

A design holds everything computed off line for a scenario — each mode's trim, LQR gain
and membership, the trim schedule, and the trained active control models (ACMs) of the
transitions. ``amtc design SCENARIO -o FILE`` writes one; ``amtc fly --design FILE``
reads it; ``amtc fly`` without ``--design`` designs and caches.

The file is JSON with a format tag, a version and a SHA-256 checksum of its content, so
a truncated or edited file is rejected, and with the fingerprint of what it was designed
for (vehicle file, control period, mode set), so a design is never flown on a scenario it
does not fit.

A checksum only catches accidents: anyone can recompute it. So a design is also checked
on physics when it is loaded for a scenario (:func:`check_design`): its structure and
sizes, every gain finite and bounded (:data:`MAX_GAIN`), its modes and ``dt_s`` those of
the scenario, each mode's trim a trim of the scenario's vehicle, and each mode's closed
loop on its own linearization stable — spectral radius of Φ − ΓK below 1 — so a design
with negated gains, gains ×100, a dropped mode or an edited ``dt_s`` is refused naming the
mode. For designs handed between people, a design can be signed with a key the user
provides (HMAC-SHA256, :mod:`hmac`): with ``$AMTC_DESIGN_KEY`` naming a key file, ``save``
signs and ``load`` refuses an unsigned or wrongly signed design.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from amtc import __version__, _core, inputs
from amtc.errors import ConfigError

FORMAT = "amtc-design"
VERSION = 1
#: Largest |gain| accepted, actuator units (rad, throttle) per state unit. The designs
#: of the shipped scenarios stay below 2; a gain of this size saturates any actuator at
#: an error of 1e-3 of a unit.
MAX_GAIN = 1.0e3
#: Largest |value| of any other number in a design (trims, memberships, the ACM and
#: APM parameters).
MAX_VALUE = 1.0e9
#: Largest scaled trim residual (state derivatives other than position, divided by the
#: state scale of the linearization) of a mode's stored trim on the scenario's vehicle.
MAX_TRIM_RESIDUAL = 1.0e-3
#: Environment variable naming the signing key file.
KEY_ENV = "AMTC_DESIGN_KEY"
NX, NU = 13, 5


def signing_key() -> bytes | None:
    """The signing key: the bytes of the file ``$AMTC_DESIGN_KEY`` names, or None.

    Raises
    ------
    ConfigError
        The variable names no readable file, or the key is shorter than 16 bytes.
    """
    path = os.environ.get(KEY_ENV)
    if not path:
        return None
    key = inputs.read_text(path, "auth", label=f"${KEY_ENV} ({path})").strip().encode()
    if len(key) < 16:
        raise ConfigError(f"${KEY_ENV} ({path}): key of {len(key)} bytes: use at least 16")
    return key


def _mac(key: bytes, canonical: str) -> str:
    """The signature of a content whose canonical text (:func:`_canonical`) is ``canonical``."""
    return hmac.new(key, canonical.encode(), hashlib.sha256).hexdigest()


def _canonical(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)


def fingerprint(*, vehicle_toml: str, dt_s: float, modes: list[dict[str, Any]], transitions: list[list[str]]) -> str:
    """SHA-256 of what a design depends on: the vehicle, the control period, the mode set."""
    return hashlib.sha256(
        _canonical(
            {"vehicle": vehicle_toml, "dt_s": dt_s, "modes": modes, "transitions": transitions, "format": VERSION}
        ).encode()
    ).hexdigest()


def save(path: str | Path, content: dict[str, Any], *, key: bytes | None = None) -> Path:
    """Write a design (``content`` as :func:`amtc.flight.design_to_dict` makes it),
    signed with ``key`` (default: :func:`signing_key`) when there is one."""
    canonical = _canonical(dict(content))
    doc: dict[str, Any] = {
        "format": FORMAT,
        "version": VERSION,
        "amtc_version": __version__,
        "checksum": hashlib.sha256(canonical.encode()).hexdigest(),
    }
    key = signing_key() if key is None else key
    if key is not None:
        doc["signature"] = {"alg": "hmac-sha256", "mac": _mac(key, canonical)}
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_suffix(p.suffix + ".tmp")
    tmp.write_text(_layout(doc, canonical))
    os.replace(tmp, p)  # never leave a half-written design behind
    return p


#: What separates a design file's header from its content (:func:`_layout`).
_BODY_KEY = '\n "design": '


def _layout(head: dict[str, Any], canonical: str) -> str:
    """The text of a design file: the header fields ``head`` one per line, then
    ``"design"`` last, as its canonical text ``canonical`` (the one the checksum is over),
    so that :func:`load` checks the checksum on the file's own text instead of
    re-encoding the content (a design of the paper scenario: 1 MB of JSON, ≈ 70 ms to
    re-encode)."""
    return json.dumps(head, indent=1, allow_nan=False)[:-2] + "," + _BODY_KEY + canonical + "\n}\n"


def _fast_doc(text: str, name: str) -> tuple[dict[str, Any], str] | None:
    """The document of a design file laid out by :func:`_layout` and the text of its
    content, when that text's SHA-256 is the header's checksum (the content is then
    parsed from exactly the text the checksum covers); None for any other file (an older
    layout, an edited or damaged one), which :func:`load` then reads the general way."""
    i = text.find(_BODY_KEY)
    end = text.rfind("\n}")
    if i < 1 or text[i - 1] != "," or end < i or text[end:].strip() != "}":
        return None
    body_text = text[i + len(_BODY_KEY):end]
    try:
        head = json.loads(text[:i - 1] + "\n}", parse_constant=inputs._reject_constant)
    except (ValueError, RecursionError):
        return None
    if not isinstance(head, dict) or head.get("checksum") != hashlib.sha256(body_text.encode()).hexdigest():
        return None
    inputs.check_tree(head, name=name, max_nodes=inputs.MAX_NODES.get("design", 200_000))
    body = inputs.parse_json(body_text, name=name, kind="design")
    return {**head, "design": body}, body_text


def load(path: str | Path, *, key: bytes | None = None) -> dict[str, Any]:
    """Read and check a design file; returns its ``design`` content.

    The file goes through :mod:`amtc.inputs` (regular file, size cap, UTF-8, JSON with
    limits). With a signing key (``key`` or :func:`signing_key`) the file must carry a
    matching HMAC-SHA256 signature.

    Raises
    ------
    ConfigError
        The file is missing, not JSON, of another format or version, its checksum does
        not match its content (corrupt or edited), or its signature is missing or wrong.
    """
    p = Path(path)
    text = inputs.read_text(p, "design")
    fast = _fast_doc(text, str(p))
    doc: Any
    if fast is not None:
        doc, canonical = fast
    else:
        doc, canonical = inputs.parse_json(text, name=str(p), kind="design"), None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        got = inputs.short(doc.get("format")) if isinstance(doc, dict) else "?"
        raise ConfigError(f"{p}: format = {got}: not an amtc design file")
    if doc.get("version") != VERSION:
        raise ConfigError(
            f"{p}: version = {inputs.short(doc.get('version'))}: this amtc reads design version {VERSION}; re-run `amtc design`"
        )
    body = doc.get("design")
    if not isinstance(body, dict):
        raise ConfigError(f"{p}: design = missing: the file has no design content")
    if canonical is None:
        canonical = _canonical(body)
    digest = hashlib.sha256(canonical.encode()).hexdigest()
    if digest != doc.get("checksum"):
        raise ConfigError(f"{p}: checksum = {inputs.short(doc.get('checksum'), 16)}: does not match the content (corrupt or edited file)")
    key = signing_key() if key is None else key
    if key is not None:
        sig = doc.get("signature")
        mac = sig.get("mac") if isinstance(sig, dict) else None
        if not isinstance(mac, str):
            raise ConfigError(f"{p}: signature = missing: a signing key is set (${KEY_ENV}) and the design is not signed")
        if not hmac.compare_digest(mac, _mac(key, canonical)):
            raise ConfigError(f"{p}: signature = {inputs.short(mac, 16)}: does not match the key (${KEY_ENV}): "
                              "signed with another key, or edited")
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


# ---------------------------------------------------------------- physics at load


def _matrix(source: str, path: str, v: Any, rows: int, cols: int | None, bound: float) -> np.ndarray:
    """``v`` as a finite float array of shape (rows, cols) (cols None: a vector), every
    |value| ≤ bound; else a one-line ConfigError naming the key path."""
    shape = (rows,) if cols is None else (rows, cols)
    ok = isinstance(v, list) and len(v) == rows and all(
        (isinstance(r, (int, float)) and not isinstance(r, bool)) if cols is None
        else (isinstance(r, list) and len(r) == cols and all(isinstance(c, (int, float)) and not isinstance(c, bool) for c in r))
        for r in v
    )
    if not ok:
        raise ConfigError(f"{source}: {path} = {inputs.short(v)}: must be {'×'.join(map(str, shape))} numbers")
    a = np.asarray(v, dtype=float)
    bad = np.argwhere(~(np.abs(a) <= bound))
    if bad.size:
        idx = tuple(int(i) for i in bad[0])
        where = path + "".join(f"[{i}]" for i in idx)
        raise ConfigError(f"{source}: {where} = {inputs.short(float(a[idx]))}: must be finite and within ±{bound:g}")
    return a


def _numbers_within(v: Any, bound: float) -> bool:
    """Whether every float in ``v`` (nested dicts and lists) is finite and within
    ±bound, and every int too: a list of numbers is checked in one C-speed pass (``max``
    of ``abs``, and ``sum`` for NaN and infinities), a list of anything else item by item.
    False only says "look closer": :func:`_check_numbers` then walks ``v`` element by
    element (ints beyond ``bound`` are allowed there), so its verdict and message stand."""
    stack: list[Any] = [v]
    while stack:
        x = stack.pop()
        if isinstance(x, dict):
            stack.extend(x.values())
        elif isinstance(x, list):
            if not x:
                continue
            try:
                m = max(map(abs, x))
                total = sum(x)
            except TypeError:  # not only numbers: item by item
                stack.extend(x)
                continue
            if not (m <= bound and math.isfinite(total)):
                return False
        elif isinstance(x, float) and not (math.isfinite(x) and abs(x) <= bound):
            return False
    return True


def _check_numbers(source: str, path: str, v: Any, bound: float) -> None:
    if _numbers_within(v, bound):
        return
    stack: list[tuple[Any, str]] = [(v, path)]
    while stack:
        x, where = stack.pop()
        if isinstance(x, dict):
            stack.extend((item, f"{where}.{k}") for k, item in x.items())
        elif isinstance(x, list):
            stack.extend((item, f"{where}[{i}]") for i, item in enumerate(x))
        elif isinstance(x, float) and not (math.isfinite(x) and abs(x) <= bound):
            raise ConfigError(f"{source}: {where} = {inputs.short(x)}: must be finite and within ±{bound:g}")


def check_design(body: dict[str, Any], *, source: str, dt_s: float, modes: list[tuple[str, float]],
                 transitions: list[list[str]], heli: Any) -> None:
    """Check a design's content on physics for the scenario it is about to fly.

    Parameters
    ----------
    body : dict
        The design content (:func:`load`).
    source : str
        The design file (for messages).
    dt_s : float
        The scenario's control period.
    modes : list of (name, speed_ft_s)
        The scenario's modes, in any order.
    transitions : list of [name, name]
        The scenario's transitions.
    heli : amtc._core.Helicopter
        The scenario's (design) vehicle.

    Raises
    ------
    ConfigError
        One line naming the file, the key path (``modes[1].k[2][4]``), the mode and the
        value: a missing or mis-sized field, a gain not finite or beyond :data:`MAX_GAIN`,
        a mode set, transition set or ``dt_s`` that is not the scenario's, a stored trim
        that is not a trim of the vehicle, or a closed loop that is not stable.
    """
    from amtc import design as design_mod

    for k in ("modes", "schedule", "transitions", "dt_s", "fingerprint"):
        if k not in body:
            raise ConfigError(f"{source}: design.{k} = missing: the design content is incomplete")
    got_dt = body["dt_s"]
    if not (isinstance(got_dt, (int, float)) and not isinstance(got_dt, bool) and got_dt == dt_s):
        raise ConfigError(f"{source}: dt_s = {inputs.short(got_dt)}: the scenario's control period is {dt_s:g} s; "
                          "the gains were designed for another period")
    got_modes = body["modes"]
    if not isinstance(got_modes, list) or not all(isinstance(m, dict) for m in got_modes):
        raise ConfigError(f"{source}: modes = {inputs.short(got_modes)}: must be a list of modes")
    want = sorted(modes, key=lambda m: m[1])
    names = [m.get("name") for m in got_modes]
    if sorted(map(str, names)) != sorted(n for n, _ in want) or len(names) != len(want):
        missing = [n for n, _ in want if n not in names]
        extra = [str(n) for n in names if n not in {w for w, _ in want}]
        what = f"mode {missing[0]} missing" if missing else f"mode {extra[0]} not in the scenario" if extra else "a mode given twice"
        raise ConfigError(f"{source}: modes = [{inputs.short(', '.join(map(str, names)), 60)}]: {what} "
                          f"(the scenario's modes: {', '.join(n for n, _ in want)})")
    got_tr = body["transitions"]
    if not isinstance(got_tr, list) or [t.get("modes") if isinstance(t, dict) else None for t in got_tr] != transitions:
        raise ConfigError(f"{source}: transitions = {inputs.short([t.get('modes') if isinstance(t, dict) else t for t in got_tr] if isinstance(got_tr, list) else got_tr)}: "
                          f"not the scenario's transitions {inputs.short(transitions)}")
    _check_numbers(source, "transitions", got_tr, MAX_VALUE)
    _check_numbers(source, "schedule", body["schedule"], MAX_VALUE)
    speeds = dict(want)
    for i, m in enumerate(got_modes):
        name = str(m["name"])
        here = f"modes[{i}]"
        sp = m.get("speed_ft_s")
        if sp != speeds[name]:
            raise ConfigError(f"{source}: {here}.speed_ft_s = {inputs.short(sp)}: mode {name} is at "
                              f"{speeds[name]:g} ft/s in the scenario")
        K = _matrix(source, f"{here}.k", m.get("k"), NU, NX, MAX_GAIN)
        x = _matrix(source, f"{here}.x_trim", m.get("x_trim"), NX, None, MAX_VALUE)
        u = _matrix(source, f"{here}.u_trim", m.get("u_trim"), NU, None, MAX_VALUE)
        sigma = _matrix(source, f"{here}.sigma", m.get("sigma"), NX, None, MAX_VALUE)
        if not np.all(sigma >= 0.0):
            j = int(np.argmin(sigma))
            raise ConfigError(f"{source}: {here}.sigma[{j}] = {inputs.short(float(sigma[j]))}: mode {name}: must be ≥ 0")
        try:
            xdot = np.asarray(heli.derivatives(x, u), dtype=float)
        except Exception as exc:  # noqa: BLE001 — any failure of the model here is a bad trim
            raise ConfigError(f"{source}: {here}.x_trim: mode {name}: the vehicle model fails there ({inputs.one_line(str(exc), 100)})") from None
        resid = np.abs(xdot[3:]) / design_mod.STATE_SCALE[3:]
        if not np.all(resid <= MAX_TRIM_RESIDUAL):
            j = int(np.argmax(np.where(np.isfinite(resid), resid, np.inf))) + 3
            raise ConfigError(f"{source}: {here}.x_trim/u_trim: mode {name} is not trimmed on the scenario's vehicle "
                              f"(d/dt {design_mod.STATE_NAMES[j]} = {inputs.short(float(xdot[j]))}; scaled residual above {MAX_TRIM_RESIDUAL:g})")
        try:
            A, B = design_mod.linearize(x, u, vehicle=heli)
        except Exception as exc:  # noqa: BLE001
            raise ConfigError(f"{source}: {here}: mode {name}: cannot linearize at its trim ({inputs.one_line(str(exc), 100)})") from None
        # The native zero-order hold (nalgebra's expm; scipy's to ~4e-16 relative): a
        # flight of a cached design loads no scipy for this check.
        Phi, Gamma = _core.zoh_discretize(A, B, dt_s)
        rho = float(np.max(np.abs(np.linalg.eigvals(Phi - Gamma @ K))))
        if not rho < 1.0:
            raise ConfigError(f"{source}: {here}.k: mode {name}: closed loop Φ − ΓK on its own linearization is "
                              f"unstable (spectral radius {rho:.4g} ≥ 1)")
