"""Robot motion (Eq. 2): applying a control, random search, and the safety shield every step passes through.

q_j[k+1] = q_j[k] + u_j[k] (Eq. 2). A robot that received no control searches randomly (Section II): a step of fixed
length in a direction drawn from its keyed stream.

The paper assumes collisions are negligible (its first assumption and footnote 4); a discrete-time swarm whose
packets drop can still collide, e.g. a searching robot that the base cannot see. So every step — controlled or
random — passes a safety shield modelled on a short-range proximity sensor. Moving a length L along û changes the
distance to a body in direction n by at least −L (û·n) (and never shrinks it if û·n ≤ 0), so the shield caps
L (û·n) at 45 % of the gap beyond a 10 cm safety margin for other robots (both may move: the gap stays above the
margin) and at 90 % for obstacles; towards the edge of the safe disc it caps L at 90 % of the exact distance to the
edge along û. It binds only close to contact, never changes a step's direction, and keeps every factor of β
(Eq. 13) positive by construction.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from commnav_swarm.model.keyed_random import Purpose, uniforms

ROBOT_GAP_SHARE = 0.45
STATIC_GAP_SHARE = 0.9
SAFETY_MARGIN_M = 0.1
REACH_SLACK_M = 1e-9
"""Added to every reach bound, so that a body a rounding error beyond it is still looked at (the bounds below are
exact inequalities of real numbers; float rounding moves them by far less than this)."""


def random_search_step(seed: int, robot: int, step: int, length_m: float) -> tuple[float, float]:
    """A random-search step of ``length_m`` in a uniformly random direction, keyed by robot and step."""
    (u,) = uniforms(seed, Purpose.RANDOM_SEARCH, robot, 0, step, 1)
    angle = 2.0 * math.pi * u
    return (length_m * math.cos(angle), length_m * math.sin(angle))


def reach_m(length_m: float) -> float:
    """How far beyond contact (gap = distance − both radii) a body can make the shield shorten a step of
    ``length_m``: the shield caps L (û·n) at share × (gap − margin) with û·n ≤ 1, so a body binds only if
    gap < margin + L / share (the smaller share: any body). Beyond it the shield leaves the step as it is."""
    return SAFETY_MARGIN_M + length_m / min(ROBOT_GAP_SHARE, STATIC_GAP_SHARE) + REACH_SLACK_M


def reach_box_m(length_m: Any, radius_m: Any, other_radius_m: float) -> Any:
    """Half the side of the square around a robot of ``radius_m`` outside which a body of ``other_radius_m`` (or
    less) cannot make the shield shorten a step of ``length_m``: :func:`reach_m` plus both radii. The one bounding
    box of every "within reach" test (the shield's, a robot's choice of bodies, the planner's proximity check);
    floats, or NumPy arrays of steps and radii."""
    return reach_m(length_m) + radius_m + other_radius_m + REACH_SLACK_M


def robots_within_reach(
    position_m: tuple[float, float],
    radius_m: float,
    step_m: tuple[float, float],
    me: int,
    robots: Sequence[int],
    positions_m: Sequence[tuple[float, float]],
    radii: Sequence[float],
) -> list[tuple[float, float, float]]:
    """(x, y, radius) of the robots (``robots[i]`` at ``positions_m[i]``, radius ``radii[robots[i]]``) other than
    ``me`` that the shield of a step ``step_m`` from ``position_m`` could have to look at: :func:`shielded_step`
    against these returns exactly what it returns against all of them, since a body farther than
    :func:`reach_m` beyond contact never shortens the step, and the shortest cap is a minimum (order-free).

    One bounding-box test per robot (two subtractions' worth of comparisons, no square root): a body whose
    |Δx| or |Δy| reaches the reach plus both radii is that far away. An unknown (NaN) position is kept, as the
    shield itself would look at it. In step order, so the list is what the caller would have built."""
    ux, uy = step_m
    length = math.hypot(ux, uy)
    if length == 0.0:
        return []  # the shield returns a zero step without looking at any body
    box = reach_box_m(length, radius_m, max(radii, default=0.0))
    qx, qy = position_m
    lo_x, hi_x, lo_y, hi_y = qx - box, qx + box, qy - box, qy + box
    return [
        (x, y, radii[j])
        for j, (x, y) in zip(robots, positions_m, strict=True)
        if not (x <= lo_x or x >= hi_x or y <= lo_y or y >= hi_y) and j != me
    ]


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
    sees a handful of bodies, where NumPy's per-call cost would dominate. A body whose |Δx| or |Δy| alone is beyond
    :func:`reach_m` plus both radii is skipped before any square root (it could not shorten the step).
    """
    ux, uy = step_m
    length = math.hypot(ux, uy)
    if length == 0.0:
        return (0.0, 0.0)
    qx, qy = position_m
    dx, dy = ux / length, uy / length
    limit = length
    box = reach_box_m(length, radius_m, 0.0)  # plus a body's radius: beyond, it cannot bind
    for bodies, share in ((others, ROBOT_GAP_SHARE), (statics, STATIC_GAP_SHARE)):
        for ox, oy, r in bodies:
            cx, cy = ox - qx, oy - qy
            far = box + r
            if cx >= far or cx <= -far or cy >= far or cy <= -far:
                continue  # |Δx| or |Δy| alone puts it beyond reach: skip the square root and the division
            dist = math.hypot(cx, cy)
            approach = (dx * cx + dy * cy) / dist  # û·n
            if approach > 0.0:
                room = max(0.0, dist - radius_m - r - SAFETY_MARGIN_M)
                limit = min(limit, share * room / approach)
    # Distance to the disc edge along û: largest L with |p + L û| ≤ ρ, p = q − q_0, ρ = r_c − r − margin.
    px, py = qx - disc_center_m[0], qy - disc_center_m[1]
    rho = disc_radius_m - radius_m - SAFETY_MARGIN_M
    along = px * dx + py * dy
    spare = along * along + rho * rho - (px * px + py * py)
    to_edge = -along + math.sqrt(spare) if spare > 0.0 else 0.0
    limit = max(0.0, min(limit, STATIC_GAP_SHARE * to_edge))
    if limit >= length:
        return (ux, uy)  # not shortened: the step exactly as planned
    return (dx * limit, dy * limit)
