"""Names of the flight's signals: the 13 state components and 5 actuators of SPEC §2 and
the columns of the flight log. One definition, shared by scenarios, metrics, reports and
the distributed runner."""

from __future__ import annotations

__all__ = ["ACTUATOR_NAMES", "EULER", "IX", "LOG_COLUMNS", "LOG_INDEX", "POS", "RATES", "STATE_NAMES", "VEL", "log_columns"]

from amtc import _core

#: The 13 state components (SPEC §2), with units (from the native core).
STATE_NAMES: tuple[str, ...] = tuple(_core.STATE_NAMES)
#: The 5 actuators (SPEC §2), with units.
ACTUATOR_NAMES: tuple[str, ...] = tuple(_core.INPUT_NAMES)
#: Columns of the flight log, in order (the native flight monitor's one schema).
LOG_COLUMNS: tuple[str, ...] = tuple(_core.LOG_COLUMNS)
#: Index of each log column.
LOG_INDEX: dict[str, int] = {n: i for i, n in enumerate(LOG_COLUMNS)}
#: Index of each state element by name (``IX["PSI"]``).
IX: dict[str, int] = dict(_core.STATE_INDEX)
#: Slices of the state: NED position, Euler angles, NED velocity, Euler-angle rates.
POS = slice(IX["X"], IX["Z"] + 1)
EULER = slice(IX["PHI"], IX["PSI"] + 1)
VEL = slice(IX["VX"], IX["VZ"] + 1)
RATES = slice(IX["PHI_DOT"], IX["PSI_DOT"] + 1)


def log_columns(prefix: str, names: tuple[str, ...]) -> list[int]:
    """Indices of the log columns ``prefix + name`` for each name."""
    return [LOG_INDEX[prefix + n] for n in names]
