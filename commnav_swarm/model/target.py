"""Target motion: the stochastic linear model of Eq. 3 and scripted trajectories.

``x[k+1] = A x[k] + w[k]`` with ``w ~ N(0, Q)`` (Eq. 3) is both how a ``model`` target moves and the process model
every information filter assumes. Scripted targets (static, circle, waypoints) follow a closed-form path of time
instead, which makes figures repeatable and keeps the target inside the safe region the paper assumes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import pairwise

import numpy as np

from commnav_swarm.model.keyed_random import Purpose, normals


@dataclass(frozen=True, slots=True)
class TargetMotion:
    """How the true target moves.

    kind: ``model`` (Eq. 3), ``static``, ``circle`` or ``waypoints``.
    start_m: x[0].
    A, Q_m2: Eq. 3 matrices (2×2); used by ``model`` and by every filter.
    center_m, period_s: circle centre and period (negative period turns clockwise); the radius is ‖start − centre‖.
    waypoints_m, speed_m_s, loop: a polyline from ``start_m`` through the waypoints at constant speed.
    """

    kind: str
    start_m: tuple[float, float]
    A: np.ndarray
    Q_m2: np.ndarray
    dt_s: float
    center_m: tuple[float, float] = (0.0, 0.0)
    period_s: float = 0.0
    waypoints_m: tuple[tuple[float, float], ...] = ()
    speed_m_s: float = 0.0
    loop: bool = False


def scripted_position(m: TargetMotion, step: int) -> np.ndarray:
    """Closed-form x[step] of a scripted trajectory (static, circle, waypoints)."""
    t_s = step * m.dt_s
    start = np.asarray(m.start_m, dtype=float)
    if m.kind == "static":
        return start
    if m.kind == "circle":
        c = np.asarray(m.center_m, dtype=float)
        rel = start - c
        radius = math.hypot(rel[0], rel[1])
        theta = math.atan2(rel[1], rel[0]) + 2.0 * math.pi * t_s / m.period_s
        return c + radius * np.array([math.cos(theta), math.sin(theta)])
    if m.kind == "waypoints":
        return _along_polyline((m.start_m, *m.waypoints_m), m.speed_m_s * t_s, m.loop)
    raise ValueError(f"target kind {m.kind!r} has no closed form")


def _along_polyline(points: tuple[tuple[float, float], ...], distance_m: float, loop: bool) -> np.ndarray:
    """The point ``distance_m`` along the polyline; holds at the end, or wraps back to the start if ``loop``."""
    pts = [np.asarray(p, dtype=float) for p in points]
    if loop:
        pts.append(pts[0])
    seg = [float(np.linalg.norm(b - a)) for a, b in pairwise(pts)]
    total = sum(seg)
    if total == 0.0:
        return pts[0]
    d = distance_m % total if loop else min(distance_m, total)
    for a, b, length in zip(pts[:-1], pts[1:], seg, strict=True):
        if d <= length and length > 0.0:
            return a + (b - a) * (d / length)
        d -= length
    return pts[-1]


def next_position(m: TargetMotion, x_m: np.ndarray, step: int, seed: int) -> np.ndarray:
    """x[step + 1] from x[step]: Eq. 3 with keyed noise for ``model``, the closed form otherwise."""
    if m.kind != "model":
        return scripted_position(m, step + 1)
    w = psd_factor(m.Q_m2) @ np.array(normals(seed, Purpose.TARGET_NOISE, 0, 0, step, 2))
    return m.A @ x_m + w


def psd_factor(M: np.ndarray) -> np.ndarray:
    """A factor L with L Lᵀ = M for a symmetric positive *semi*-definite M (Cholesky rejects singular Q)."""
    eigval, eigvec = np.linalg.eigh(M)
    return eigvec * np.sqrt(np.clip(eigval, 0.0, None))
