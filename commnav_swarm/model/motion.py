"""Robot motion (Eq. 2): applying a control, random search, and the safety shield every step passes through.

q_j[k+1] = q_j[k] + u_j[k] (Eq. 2). A robot that received no control searches randomly (Section II): a step of fixed
length in a direction drawn from its keyed stream.

The paper assumes collisions are negligible (its first assumption and footnote 4); a discrete-time swarm whose
packets drop can still collide, e.g. a searching robot that the base cannot see. So every step — controlled or
random — passes a safety shield modelled on a short-range proximity sensor: the robot shortens its step so that it
moves at most 45 % of its gap to any other robot (both may move, so the gap keeps ≥ 10 % of itself) and at most
90 % of its gap to an obstacle or the edge of the safe disc. The shield only binds close to contact and keeps every
factor of β (Eq. 13) positive by construction; it never changes the direction of a step.
"""

from __future__ import annotations

import math

from commnav_swarm.model.keyed_random import Purpose, uniforms

ROBOT_GAP_SHARE = 0.45
STATIC_GAP_SHARE = 0.9


def random_search_step(seed: int, robot: int, step: int, length_m: float) -> tuple[float, float]:
    """A random-search step of ``length_m`` in a uniformly random direction, keyed by robot and step."""
    (u,) = uniforms(seed, Purpose.RANDOM_SEARCH, robot, 0, step, 1)
    angle = 2.0 * math.pi * u
    return (length_m * math.cos(angle), length_m * math.sin(angle))


def shielded_step(
    position_m: tuple[float, float],
    radius_m: float,
    step_m: tuple[float, float],
    others: list[tuple[float, float, float]],
    statics: list[tuple[float, float, float]],
    disc_center_m: tuple[float, float],
    disc_radius_m: float,
) -> tuple[float, float]:
    """The step actually taken: ``step_m`` shortened so that no contact can occur (module docstring).

    others: (x, y, radius) of the other robots; statics: (x, y, radius) of the obstacles. Plain floats: a robot
    sees a handful of bodies, where NumPy's per-call cost would dominate.
    """
    ux, uy = step_m
    length = math.hypot(ux, uy)
    if length == 0.0:
        return (0.0, 0.0)
    qx, qy = position_m
    limit = length
    for ox, oy, r in others:
        limit = min(limit, ROBOT_GAP_SHARE * (math.hypot(ox - qx, oy - qy) - radius_m - r))
    for ox, oy, r in statics:
        limit = min(limit, STATIC_GAP_SHARE * (math.hypot(ox - qx, oy - qy) - radius_m - r))
    edge_gap = disc_radius_m - radius_m - math.hypot(qx - disc_center_m[0], qy - disc_center_m[1])
    limit = max(0.0, min(limit, STATIC_GAP_SHARE * edge_gap))
    scale = limit / length
    return (ux * scale, uy * scale)
