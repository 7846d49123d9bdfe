"""Option types and validators of the ``amtc`` command line, and its error boundary.

Every option is checked by type and range before any work starts (SPEC's standard: bad
input gets a one-line error naming the option and the value, and leaves nothing
half-done; NaN fails every range check):

* numbers: finite, and in the option's range (:func:`number`);
* output paths: not a special file system (``/proc``, ``/sys``, ``/dev``), an existing
  path of the right type (a directory for ``--out``, a regular file for ``-o``), and a
  writable nearest existing directory (:func:`output_dir`, :func:`output_file`);
* input files: a readable regular file within the size cap of its kind
  (:func:`input_file`; ``--design /dev/zero`` is refused, not read);
* lists: not empty (:func:`nonempty_list`);
* options of another mode are errors (:func:`only_with`).

The error boundary: :class:`GuardedTyper` wraps every command so that an
:class:`~amtc.errors.AmtcError` becomes ``amtc: error: <one line>`` and exit status 2, an
:class:`OSError` the same naming the path, and any other exception
``amtc: internal error: <type>: <one line>`` and exit status 3 — never a traceback.
:func:`run` is the console entry point: it also turns the command-line parser's usage
errors into one line (exit status 2).
"""

from __future__ import annotations

import functools
import math
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import typer

from amtc.errors import AmtcError, ConfigError
from amtc.inputs import check_regular_file, one_line, short

__all__ = [
    "EXIT_BAD_INPUT",
    "EXIT_INTERNAL",
    "GuardedTyper",
    "OptionError",
    "guard",
    "input_file",
    "named",
    "naming",
    "nonempty_list",
    "number",
    "only_with",
    "output_dir",
    "output_file",
    "run",
]

#: Exit status of a bad scenario, file or option.
EXIT_BAD_INPUT = 2
#: Exit status of an unexpected internal error (a bug: please report it).
EXIT_INTERNAL = 3

#: Directories of special (kernel) file systems no output may go to.
_SPECIAL_ROOTS = ("/proc", "/sys", "/dev")
_SPECIAL_ALLOWED = ("/dev/shm",)


class OptionError(ConfigError):
    """A command-line option is refused: ``--name = value: reason`` on one line."""

    def __init__(self, option: str, value: Any, reason: str) -> None:
        self.option = option
        self.value = value
        self.reason = reason
        super().__init__(one_line(f"{option} = {short(value) if not isinstance(value, str) else short(value, 80)}: {reason}"))


# ---------------------------------------------------------------- validators


def number(option: str, value: float | int | None, *, lo: float | None = None, hi: float | None = None,
           lo_open: bool = False, hi_open: bool = False) -> None:
    """Check a numeric option: finite and within ``[lo, hi]`` (``lo_open``/``hi_open``:
    exclusive). ``None`` (an option not given) passes.

    Raises
    ------
    OptionError
        Not finite, or out of range (NaN always fails).
    """
    if value is None:
        return
    v = float(value)
    if not math.isfinite(v):
        raise OptionError(option, value, "must be a finite number")
    ok_lo = lo is None or (v > lo if lo_open else v >= lo)
    ok_hi = hi is None or (v < hi if hi_open else v <= hi)
    if not (ok_lo and ok_hi):
        left = "(" if lo_open else "["
        right = ")" if hi_open else "]"
        lo_s = "-inf" if lo is None else f"{lo:g}"
        hi_s = "inf" if hi is None else f"{hi:g}"
        raise OptionError(option, value, f"must be in {left}{lo_s}, {hi_s}{right}")


def _is_special(p: Path) -> bool:
    real = os.path.realpath(p)
    return any(real == r or real.startswith(r + "/") for r in _SPECIAL_ROOTS) and not any(
        real == a or real.startswith(a + "/") for a in _SPECIAL_ALLOWED
    )


#: System directories no output goes into (running as root would otherwise allow it).
_SYSTEM_ROOTS = ("/etc", "/usr", "/bin", "/sbin", "/boot", "/lib", "/lib64", "/lib32")


def _is_system(p: Path) -> bool:
    real = os.path.realpath(p)
    return real == "/" or any(real == r or real.startswith(r + "/") for r in _SYSTEM_ROOTS)


def _writable_ancestor(option: str, p: Path) -> None:
    a = p.absolute()
    while not a.exists():
        if a.parent == a:
            break
        a = a.parent
    if not a.is_dir():
        raise OptionError(option, str(p), f"{a} is not a directory")
    if not os.access(a, os.W_OK | os.X_OK):
        raise OptionError(option, str(p), f"directory {a} is not writable")


def output_dir(option: str, path: Path | str | None) -> None:
    """Check an output directory: not on a special file system; a directory if it
    exists; else creatable in a writable directory.

    Raises
    ------
    OptionError
    """
    if path is None:
        return
    if not str(path).strip():
        raise OptionError(option, str(path), "empty path")
    p = Path(path)
    if _is_special(p):
        raise OptionError(option, str(p), "is on a special file system (/proc, /sys, /dev), not an output directory")
    if _is_system(p):
        raise OptionError(option, str(p), "is the root or a system directory, not an output directory")
    if p.exists() and not p.is_dir():
        raise OptionError(option, str(p), "exists and is not a directory")
    _writable_ancestor(option, p)


def output_file(option: str, path: Path | str | None, *, replaces: str | None = None) -> None:
    """Check an output file: not on a special file system; a regular file if it exists;
    its directory existing or creatable, and writable. With ``replaces`` (a format tag
    such as ``amtc-design``), an existing file is replaced only if it carries that tag
    near its start — ``-o`` never overwrites an unrelated file.

    Raises
    ------
    OptionError
    """
    if path is None:
        return
    if not str(path).strip():
        raise OptionError(option, str(path), "empty path")
    p = Path(path)
    if _is_special(p):
        raise OptionError(option, str(p), "is on a special file system (/proc, /sys, /dev), not an output file")
    if _is_system(p):
        raise OptionError(option, str(p), "is the root or in a system directory, not an output file")
    if p.exists() and not p.is_file():
        raise OptionError(option, str(p), "exists and is not a regular file")
    if str(path).endswith(("/", os.sep)):
        raise OptionError(option, str(p), "names a directory, not a file")
    if replaces is not None and p.is_file() and p.stat().st_size > 0:
        try:
            with open(p, "rb") as f:
                head = f.read(512)
        except OSError as exc:
            raise OptionError(option, str(p), f"cannot read the existing file ({exc.strerror})") from None
        if f'"format": "{replaces}"'.encode() not in head and f'"format":"{replaces}"'.encode() not in head:
            raise OptionError(option, str(p), f"exists and is not an {replaces} file: refusing to replace it")
    _writable_ancestor(option, p.parent if str(p.parent) else Path("."))


def input_file(option: str, path: Path | str | None, kind: str) -> None:
    """Check an input file: readable, regular (not a device or FIFO), within the size cap
    of ``kind`` (see :data:`amtc.inputs.MAX_BYTES`).

    Raises
    ------
    ConfigError
        Naming the file (and the option).
    """
    if path is None:
        return
    if not str(path).strip():
        raise OptionError(option, str(path), "empty path")
    try:
        check_regular_file(path, kind)
    except ConfigError as exc:
        raise OptionError(option, str(path), str(exc).removeprefix(f"{path}: ")) from None


def nonempty_list(option: str, text: str) -> list[str]:
    """Split a comma-separated option; refuse an empty list or an empty item.

    Raises
    ------
    OptionError
    """
    items = [c.strip() for c in text.split(",")]
    if not any(items):
        raise OptionError(option, text, "give at least one name")
    if not all(items):
        raise OptionError(option, text, "empty name in the list")
    return items


def only_with(mode: str, given: dict[str, bool]) -> None:
    """Refuse options that apply only to ``mode`` when it is not selected.

    Parameters
    ----------
    mode : str
        The mode's flag (``--distributed``).
    given : dict
        Option name → whether the user gave it.

    Raises
    ------
    OptionError
        Naming the first option given without ``mode``.
    """
    for option, was_given in given.items():
        if was_given:
            raise OptionError(option, "given", f"applies only with {mode}")


# ---------------------------------------------------------------- error boundary


class naming:
    """Context manager: an :class:`AmtcError` raised inside that does not name ``source``
    is re-raised (same type) with ``source:`` in front, so that errors of the planner,
    trim and LQR layers name the scenario file they came from."""

    def __init__(self, source: str | Path) -> None:
        self.source = str(source)

    def __enter__(self) -> naming:
        return self

    def __exit__(self, et: Any, exc: BaseException | None, tb: Any) -> None:
        if isinstance(exc, AmtcError) and self.source not in str(exc):
            raise named(self.source, exc) from None


def named(source: str | Path, exc: AmtcError) -> AmtcError:
    """``exc`` itself if its message names ``source``, else the same type of error with
    ``source:`` in front (see :class:`naming`)."""
    src = str(source)
    if src in str(exc):
        return exc
    new = type(exc).__new__(type(exc))
    Exception.__init__(new, f"{src}: {one_line(str(exc))}")
    return new


def _echo_error(prefix: str, text: str) -> None:
    typer.echo(f"amtc: {prefix}: {one_line(text, 600)}", err=True)


def guard(f: Callable[..., Any]) -> Callable[..., Any]:
    """Wrap a command: AmtcError → one line, exit 2; OSError → one line naming the path,
    exit 2; KeyboardInterrupt → exit 130; anything else → one-line internal error, exit 3."""

    @functools.wraps(f)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return f(*args, **kwargs)
        except (typer.Exit, typer.Abort, typer.TyperException, SystemExit):
            raise
        except AmtcError as exc:
            _echo_error("error", str(exc))
            raise typer.Exit(EXIT_BAD_INPUT) from None
        except OSError as exc:
            where = exc.filename if exc.filename is not None else ""
            _echo_error("error", f"{where}: {exc.strerror or exc}" if where else str(exc))
            raise typer.Exit(EXIT_BAD_INPUT) from None
        except KeyboardInterrupt:
            _echo_error("error", "interrupted")
            raise typer.Exit(130) from None
        except Exception as exc:  # noqa: BLE001 — the boundary: no traceback reaches a user
            _echo_error("internal error", f"{type(exc).__name__}: {exc} (a bug in amtc; please report it)")
            raise typer.Exit(EXIT_INTERNAL) from None

    return wrapper


class GuardedTyper(typer.Typer):
    """A :class:`typer.Typer` whose commands run inside :func:`guard`."""

    def command(self, *args: Any, **kwargs: Any) -> Callable[[Callable[..., Any]], Callable[..., Any]]:  # type: ignore[override]
        register = super().command(*args, **kwargs)

        def decorator(f: Callable[..., Any]) -> Callable[..., Any]:
            register(guard(f))
            return f

        return decorator


def _given(exc: Exception, args: list[str]) -> str:
    """`` (given: VALUE)`` for a bad option value the parser refused, else empty."""
    param = getattr(exc, "param", None)
    opts = list(getattr(param, "opts", []) or []) + list(getattr(param, "secondary_opts", []) or [])
    for i, a in enumerate(args):
        for o in opts:
            if a == o and i + 1 < len(args):
                return f" (given: {short(args[i + 1], 60)})"
            if a.startswith(o + "="):
                return f" (given: {short(a[len(o) + 1:], 60)})"
    return ""


def run(app: typer.Typer, argv: Sequence[str] | None = None) -> int:
    """Run ``app`` as the console script does, with one-line usage errors; returns the
    exit status (0 ok, 1 flight failed / refused, 2 bad input, 3 internal error)."""
    command = typer.main.get_command(app)
    args = list(sys.argv[1:] if argv is None else argv)
    try:
        rv = command.main(args=args, prog_name="amtc", standalone_mode=False)
    except typer.TyperException as exc:  # the parser's usage errors (typer's click)
        ctx = getattr(exc, "ctx", None)
        if type(exc).__name__ == "NoArgsIsHelpError" and ctx is not None:
            typer.echo(ctx.get_help())
            return 0
        where = f"{ctx.command_path}: " if ctx is not None else ""
        _echo_error("error", where + exc.format_message() + _given(exc, args))
        return int(getattr(exc, "exit_code", EXIT_BAD_INPUT))
    except typer.Abort:
        _echo_error("error", "interrupted")
        return 130
    except typer.Exit as exc:
        return int(exc.exit_code)
    except Exception as exc:  # noqa: BLE001 — outside any command (e.g. while parsing)
        _echo_error("internal error", f"{type(exc).__name__}: {exc} (a bug in amtc; please report it)")
        return EXIT_INTERNAL
    return int(rv) if isinstance(rv, int) else 0
