"""Small fixes to how the ``amtc`` command line presents itself (applied by :mod:`amtc.cli`).

- **Flags as flags.** Typer's rich help prints a type after every option, so a boolean
  flag reads ``--json <bool>`` as if it took a value (it does not: ``--json`` alone turns it
  on, ``--json true`` is an error). :func:`show_flags_as_flags` makes the help print no
  type for a flag (``--json``, ``--adapt/--no-adapt``, ``--help``), as click's plain help
  does; options that take a value keep theirs (``--speed <float>``).
- **Warnings as one line.** A Python warning (e.g. a scenario commanding a speed outside
  every mode's envelope, :mod:`amtc.scenario.envelope`) is printed as ``amtc: warning: …`` on
  standard error, without the file and line of the code that issued it.
"""

from __future__ import annotations

import sys
import warnings
from typing import Any

__all__ = ["show_flags_as_flags", "show_warnings_as_lines"]


def show_flags_as_flags() -> None:
    """Print no value type for flag options in the rich help (idempotent; a Typer without
    the hook is left as it is)."""
    try:
        from typer.core import TyperOption
    except ImportError:  # pragma: no cover - another typer layout
        return
    original = getattr(TyperOption, "display_type_rich", None)
    if original is None or getattr(original, "_amtc_flags", False):
        return

    def display_type_rich(self: Any, ctx: Any) -> str | None:
        if getattr(self, "is_flag", False) and self.metavar is None:
            return None
        return original(self, ctx)

    display_type_rich._amtc_flags = True  # type: ignore[attr-defined]
    TyperOption.display_type_rich = display_type_rich  # type: ignore[method-assign]


def _show_warning(message: Any, category: type[Warning], filename: str, lineno: int, file: Any = None,
                  line: str | None = None) -> None:
    stream = file if file is not None else sys.stderr
    try:
        stream.write(f"amtc: warning: {message}\n")
    except (OSError, ValueError):  # a closed stream: the warning is lost, never a crash
        pass


def show_warnings_as_lines() -> None:
    """Print warnings as ``amtc: warning: MESSAGE`` lines on standard error."""
    warnings.showwarning = _show_warning
