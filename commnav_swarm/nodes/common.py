"""Options every node takes, and the checks every node applies to what it receives."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

from commnav_swarm.bus.zenoh_bus import ZenohOptions
from commnav_swarm.keys import Keys
from commnav_swarm.nodes.runtime import NodeRuntime

CLOCKS = ("lockstep", "realtime")
SENSE_SHARE = 0.0
FUSE_SHARE = 0.4
ACT_SHARE = 0.8
"""Real-time clock: fractions of the step period at which the base fuses and the robots act."""


@dataclass(frozen=True)
class NodeOptions:
    """What ``commnav node`` and ``commnav up`` hand to a node process."""

    scenario: str | Path = "fig3"
    overrides: tuple[str, ...] = ()
    swarm: str = "default"
    zenoh: ZenohOptions = field(default_factory=ZenohOptions)
    clock: str = "lockstep"
    rate_hz: float | None = None
    phase_timeout_s: float = 10.0
    join_timeout_s: float = 60.0
    require: tuple[str, ...] = ()  # extra nodes the world waits for (e.g. "recorder")
    record: Path | None = None  # recorder output
    disc_cache: Path | None = None  # the safe disc computed by the supervisor for this scenario
    robots: int | None = None  # resize the scenario's robot list (every node of a swarm must agree)

    @property
    def keys(self) -> Keys:
        return Keys(self.swarm)

    @property
    def realtime(self) -> bool:
        return self.clock == "realtime"


class NodeLoop:
    """The waiting loop every node shares: feed inbox items to ``handle`` until a condition holds or a deadline.

    Subclasses provide ``rt`` (their NodeRuntime), ``handle(item)``, and the ``step``, ``ticks`` and ``finished``
    attributes that :meth:`next_step` reads.
    """

    rt: NodeRuntime
    step: int
    ticks: dict
    finished: bool

    def handle(self, item) -> None:  # pragma: no cover - every node overrides it
        raise NotImplementedError

    def pump_until(self, done, deadline: float) -> bool:
        """Handle inbox items until ``done()`` or the monotonic ``deadline``; returns whether ``done()`` held."""
        while not done():
            item = self.rt.next(deadline - time.monotonic())
            if item is None:
                return done()
            self.handle(item)
        return True

    def next_step(self) -> bool:
        """Wait for the tick of the current step; False once the world has announced the end of the run."""
        while not self.finished and self.step not in self.ticks:
            self.pump_until(lambda: self.step in self.ticks or self.finished, time.monotonic() + 3600)
        return not self.finished


def step_ok(rt: NodeRuntime, key: str, step: int, current: int) -> bool:
    """Accept messages of the current or the next step; count anything older or further ahead as rejected."""
    if step < current:
        rt.reject("stale_step", key, f"step {step} < current {current}")
        return False
    if step > current + 1:
        rt.reject("future_step", key, f"step {step} > current {current} + 1")
        return False
    return True
