"""Options every node takes, and the checks every node applies to what it receives."""

from __future__ import annotations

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

    @property
    def keys(self) -> Keys:
        return Keys(self.swarm)

    @property
    def realtime(self) -> bool:
        return self.clock == "realtime"


def step_ok(rt: NodeRuntime, key: str, step: int, current: int) -> bool:
    """Accept messages of the current or the next step; count anything older or further ahead as rejected."""
    if step < current:
        rt.reject("stale_step", key, f"step {step} < current {current}")
        return False
    if step > current + 1:
        rt.reject("future_step", key, f"step {step} > current {current} + 1")
        return False
    return True
