"""commnav-swarm: communication-aware navigation functions for cooperative target tracking.

The Python API (:mod:`commnav_swarm.api`, documented in the README's "Python API"):

* :func:`simulate` — run a scenario in this process → :class:`Run`;
* :func:`swarm` — the same run as separate processes over Zenoh (what ``commnav up`` does) → :class:`Run`;
* :func:`sweep` — a Monte Carlo sweep → the table of results.csv;
* :func:`load` — a recording (MCAP) read back → :class:`Run`.

Every error a user can act on is importable from here too (:data:`ERRORS`): :class:`CommnavError` is the base of
all of them but :class:`RunInterrupted`, which is a :class:`KeyboardInterrupt`.

The paper's models live in :mod:`commnav_swarm.model` (pure), the roles' step functions in
:mod:`commnav_swarm.roles`, the in-process simulator in :mod:`commnav_swarm.sim`. The API is imported on first use,
so ``import commnav_swarm`` stays light for the command line and the node processes.
"""

from functools import cache
from importlib import import_module
from typing import Any

ERRORS = {
    "CommnavError": "errors",
    "UsageError": "errors",
    "ScenarioError": "scenario",
    "DataError": "errors",
    "MissingExtra": "errors",
    "ControllerError": "control.registry",
    "RunFailed": "run",
    "RunInterrupted": "run",
    "ExecutorLost": "analysis.executors",
}
"""The exceptions of the API (name → the module that defines it), documented in the README's "Python API"."""
_EXPORTS = {"simulate": "api", "swarm": "api", "sweep": "api", "load": "api", "Run": "run", **ERRORS}
__all__ = ["ERRORS", "Run", "__version__", "load", "simulate", "swarm", "sweep", *ERRORS]


@cache
def _version() -> str:
    """The installed distribution's version, read on first use: importing ``importlib.metadata`` and looking the
    distribution up costs tens of milliseconds that ``import commnav_swarm.scenario`` (every node, every Dask task)
    need not pay."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("commnav-swarm")
    except PackageNotFoundError:  # running from a source tree that was not installed
        return "0.0.0+unknown"


def __getattr__(name: str) -> Any:
    if name == "__version__":
        return _version()
    if name in _EXPORTS:
        return getattr(import_module(f"commnav_swarm.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module 'commnav_swarm' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), "__version__", *_EXPORTS})
