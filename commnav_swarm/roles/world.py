"""The world role: the clock, the true target (Eq. 3) and the roster of live robots with their true positions.

The world integrates nothing on the robots' behalf: robots own their state (Eq. 2) and report it each step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from commnav_swarm.model.target import next_position
from commnav_swarm.protocol import events
from commnav_swarm.protocol.keys import WORLD
from commnav_swarm.protocol.messages import NodeEvent, RobotReport, Tick
from commnav_swarm.roles.records import Geometry, Timeline

Point = tuple[float, float]


@dataclass(frozen=True, slots=True)
class WorldState:
    """Step k about to begin, x[k], x[k+1] (the target's motion does not depend on the robots, so the next step's
    truth is known now and goes out with this step's tick), and q_j[k] of every live robot (keys sorted)."""

    step: int
    target_m: Point
    positions_m: dict[int, Point]
    next_target_m: Point


def start(geometry: Geometry, timeline: Timeline, robots: list[int] | None = None) -> WorldState:
    """Step 0 with the given robots (default: every robot of the scenario) at their initial positions."""
    ids = range(geometry.robots) if robots is None else robots
    starts = geometry.robot_starts_m
    x0 = timeline.target.start_m
    return WorldState(0, x0, {j: starts[j] for j in sorted(ids)}, _next_target(timeline, x0, 0))


def with_positions(w: WorldState, positions_m: dict[int, Point]) -> WorldState:
    """The same step with another roster (a robot left, or rejoined where it was last known)."""
    return WorldState(w.step, w.target_m, dict(sorted(positions_m.items())), w.next_target_m)


def without(w: WorldState, robot: int) -> WorldState:
    """The roster without a robot that left the swarm."""
    return with_positions(w, {j: p for j, p in w.positions_m.items() if j != robot})


def _next_target(timeline: Timeline, x_m: Point, step: int) -> Point:
    """x[k+1] from x[k] (Eq. 3, keyed by the step and the run's seed)."""
    x = next_position(timeline.target, np.asarray(x_m), step, timeline.seed)
    return (float(x[0]), float(x[1]))


def tick(w: WorldState, timeline: Timeline) -> Tick:
    """The Tick that opens step k: time, true target x[k] and x[k+1], and the live robots' true positions."""
    robots = tuple(sorted(w.positions_m))
    return Tick(
        step=w.step,
        sender=WORLD,
        t_s=w.step * timeline.dt_s,
        target_m=w.target_m,
        next_target_m=w.next_target_m,
        robots=robots,
        positions_m=tuple(w.positions_m[j] for j in robots),
    )


def advance(
    w: WorldState, reports: dict[int, RobotReport], timeline: Timeline, keep_missing: bool = False
) -> WorldState:
    """Close step k: move the target to x[k+1] and take each live robot's reported q_j[k+1].

    A live robot without a report for this step has left the swarm (it died, or was removed by the lockstep clock's
    bounded wait) and is dropped from the roster — unless ``keep_missing`` (the real-time clock, where a report
    can simply be late): then it stays where it was.
    """
    positions = {
        j: reports[j].position_m if j in reports else w.positions_m[j]
        for j in sorted(w.positions_m)
        if j in reports or keep_missing
    }
    x = w.next_target_m
    return WorldState(w.step + 1, x, positions, _next_target(timeline, x, w.step + 1))


def run_complete(timeline: Timeline) -> NodeEvent:
    """The event that closes a run of K steps, at step K: the world after its last step, at run time K·dt, which is
    where a recording's time span ends (the simulator and the world process publish the same event)."""
    steps = timeline.steps
    return NodeEvent.of(events.RunComplete(steps=steps), sender=WORLD, node=WORLD, step=steps)
