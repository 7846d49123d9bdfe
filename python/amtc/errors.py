"""The amtc exception hierarchy (STYLE.md: typed errors across the boundary).

The native core's one error enum maps onto these: a configuration error becomes
:class:`ConfigError`, an infeasible problem :class:`InfeasibleError`, a numerical failure
:class:`SolverError`.
"""

from __future__ import annotations


class AmtcError(Exception):
    """Base of every error amtc raises on purpose."""


class ConfigError(AmtcError, ValueError):
    """A configuration value (scenario, vehicle file, mode set, design file, option) is invalid."""


class InfeasibleError(AmtcError):
    """The problem has no solution within the limits (e.g. no trim inside the actuator limits)."""


class SolverError(AmtcError, ArithmeticError):
    """A numerical solver failed (singular matrix, no convergence, non-finite result)."""
