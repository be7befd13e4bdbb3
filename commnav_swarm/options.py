"""Checks on the run options every entry point shares (``commnav up``, ``commnav node``, the Python API).

Light to import (no Zenoh): the CLI checks an option before any process or session starts, and the option records
(:class:`~commnav_swarm.supervisor.UpOptions`, :class:`~commnav_swarm.nodes.common.NodeOptions`) check again when
they are built from Python.
"""

from __future__ import annotations

import math

from commnav_swarm.errors import UsageError

CLOCKS = ("lockstep", "realtime")
"""lockstep: a step advances when every live node finished the previous phase; realtime: on the wall clock."""


def check_run_options(clock: str, rate_hz: float | None, phase_timeout_s: float) -> None:
    """Raise UsageError naming the option for a clock that does not exist, or a rate or timeout that is not > 0."""
    if clock not in CLOCKS:
        raise UsageError(f"--clock must be {' or '.join(CLOCKS)}, not {clock!r}")
    if rate_hz is not None and not (math.isfinite(rate_hz) and rate_hz > 0):
        raise UsageError(f"--rate must be a number of Hz > 0, not {rate_hz:g}")
    if not (math.isfinite(phase_timeout_s) and phase_timeout_s > 0):
        raise UsageError(f"--phase-timeout must be a number of seconds > 0, not {phase_timeout_s:g}")
