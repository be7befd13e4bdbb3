"""The immutable records a role's step reads besides its own state and inputs, built once per run from the scenario.

Each role takes only the records it needs (``robot.sense(state, tick, sensing, geometry)``), never the whole
:class:`~commnav_swarm.environment.Environment`, which builds them (its ``geometry``, ``timeline``, ``sensing``,
``knowledge``, ``control`` and ``channel``) for the callers above the roles: the simulator, the phase table, the
nodes and the report. The records of one run are:

* :class:`Geometry`: the world's shape — workspace, obstacles, base, the robots' bodies and start positions;
* :class:`Timeline`: the clock (K steps of dt) and the true target's motion with the run's seed (the world's);
* :class:`Sensing`: the sensor (Eq. 5–8), the filter's motion model and prior, and the estimation mode;
* :class:`~commnav_swarm.belief.Knowledge`: what the nodes believe about the channel — the map and safe disc they
  start with, and what the base's learner needs to refit them;
* :class:`~commnav_swarm.control.harness.Control`: the scenario's controller loaded once, what all of its
  observations share, and the safety shield;
* :class:`~commnav_swarm.model.channel.ChannelModel`: the true channel (the proxy's).

The last three live next to the code that reads them (the learner, the controller harness, the channel model), so
that none of those imports a layer above it; they are named here so that the records can be found in one place.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from commnav_swarm.belief import Knowledge
from commnav_swarm.control.harness import Control, Shield
from commnav_swarm.model.channel import ChannelModel
from commnav_swarm.model.filter import InfoState
from commnav_swarm.model.sensing import SensingParams
from commnav_swarm.model.target import TargetMotion

__all__ = ["ChannelModel", "Control", "Geometry", "Knowledge", "Sensing", "Shield", "Timeline"]

Point = tuple[float, float]


@dataclass(frozen=True, slots=True)
class Geometry:
    """The world's shape: the workspace disc, the obstacles, the base, and every robot's body and start position.

    The arrays are read-only (every caller shares them); the tuples hold the same values as plain floats, for
    per-robot arithmetic in the hot path.
    """

    workspace_radius_m: float
    base_m: Point
    robot_starts_m: tuple[Point, ...]
    robot_radii: tuple[float, ...]
    robot_radii_m: np.ndarray  # (N,), read-only
    obstacle_discs: tuple[tuple[float, float, float], ...]  # (x, y, radius) of every obstacle
    obstacle_centers_m: np.ndarray  # (M, 2), read-only
    obstacle_radii_m: np.ndarray  # (M,), read-only

    @property
    def robots(self) -> int:
        """N, the number of robots of the scenario."""
        return len(self.robot_starts_m)


@dataclass(frozen=True, slots=True)
class Timeline:
    """The world's clock and truth: K steps of dt_s, and the target's motion x[k] (Eq. 3, or a script) drawn with
    the run's seed."""

    steps: int
    dt_s: float
    target: TargetMotion
    seed: int


@dataclass(frozen=True, slots=True)
class Sensing:
    """What a sensor and its filter need: the constants of Eq. 6 and 8, the run's seed (the measurement noise is
    keyed by it), the filter's motion model (Eq. 3's A and Q) and common prior, and whether the robots filter
    locally (decentralized) or send raw measurements to the base (centralized)."""

    params: SensingParams
    seed: int
    A: np.ndarray
    Q_m2: np.ndarray
    prior: InfoState
    mode: Literal["centralized", "decentralized"]


def frozen_array(values: object) -> np.ndarray:
    """A read-only float array of ``values``: shared by every caller of a run, so none may write to it."""
    out = np.array(values, dtype=float)
    out.flags.writeable = False
    return out
