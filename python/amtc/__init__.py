"""amtc: adaptive mode transition control for rotary-wing UAVs.

A mission planner, a trajectory generator and per-mode LQR controllers blended through
transitions, flown against a nonlinear RMax-class helicopter model in software-in-the-loop.
The control-step code lives in the native core (:mod:`amtc._core`, Rust); this package
holds design-time work (trim, linearization, LQR), scenario files, the command line and
reports.
"""

from __future__ import annotations

from amtc.errors import AmtcError, ConfigError, InfeasibleError, SolverError

__all__ = ["AmtcError", "ConfigError", "InfeasibleError", "SolverError", "__version__"]
__version__ = "0.1.0"
