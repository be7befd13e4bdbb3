"""Position-based sonar sensing model (Eq. 4–8) and the information a measurement contributes.

A robot at ``q_j`` observes the target ``x`` as ``z_j = x + v_j`` with ``v_j ~ N(0, R_j)`` (Eq. 4), where

    R_j = T(φ_j)ᵀ diag(Ξ(r), λ Ξ(r)) T(φ_j)        (Eq. 5–7)
    Ξ(r) = α (r − r_s)² + ε                           (Eq. 8)

with ``r = ‖q_j − x‖`` and ``φ_j`` the bearing of ``q_j − x``. The range variance is smallest at the sweet-spot
radius ``r_s``; ``λ`` scales the cross-range variance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from commnav_swarm.model.keyed_random import Purpose, normals


@dataclass(frozen=True, slots=True)
class SensingParams:
    """Constants of Eq. 6 and 8: α [1] (variance per squared metre of range error), ε [m²], λ [1], r_s [m]."""

    alpha: float
    epsilon_m2: float
    lambda_: float
    sweet_spot_radius_m: float


def range_variance_m2(range_m: float, p: SensingParams) -> float:
    """Ξ(r) of Eq. 8: the range-noise variance at distance ``range_m`` from the target."""
    return p.alpha * (range_m - p.sweet_spot_radius_m) ** 2 + p.epsilon_m2


def noise_covariance(robot_m: np.ndarray, target_m: np.ndarray, p: SensingParams) -> np.ndarray:
    """R_j of Eq. 5: the 2×2 observation-noise covariance of a robot at ``robot_m`` seeing ``target_m``.

    The range variance ξ lies along the line of sight and λξ across it. Eq. 5 writes T(φ)ᵀ R̃ T(φ) with φ "the
    angle between q_j − x and the x-axis", measured from the vector to the axis (−bearing); with the bearing
    θ that is T(θ) R̃ T(θ)ᵀ, which is what is computed here. At r = 0 the bearing is undefined and θ = 0 is
    used (the covariance is then diag(ξ, λξ), still positive definite). Either argument may be any pair of
    numbers (an array, a tuple).
    """
    a, off, d = _covariance_entries(robot_m, target_m, p)
    return np.array([[a, off], [off, d]])


def _covariance_entries(robot_m, target_m, p: SensingParams) -> tuple[float, float, float]:
    """R_j's entries (xx, xy, yy) on plain floats: :func:`noise_covariance` without the array."""
    dx = float(robot_m[0] - target_m[0])
    dy = float(robot_m[1] - target_m[1])
    r = math.hypot(dx, dy)
    xi = range_variance_m2(r, p)
    c, s = (dx / r, dy / r) if r > 0.0 else (1.0, 0.0)
    lxi = p.lambda_ * xi
    off = c * s * (xi - lxi)
    return c * c * xi + s * s * lxi, off, s * s * xi + c * c * lxi


def measure(
    robot_m: np.ndarray, target_m: np.ndarray, p: SensingParams, seed: int, robot: int, step: int
) -> tuple[float, float]:
    """Draw z_j = x + v_j (Eq. 4), v_j ~ N(0, R_j) built from the *true* target position, keyed by robot and step.

    R_j's Cholesky factor on plain floats: the operations of :func:`~commnav_swarm.model.linalg2.cholesky2` on the
    entries :func:`noise_covariance` holds, without building either array."""
    a, b, d = _covariance_entries(robot_m, target_m, p)
    l00 = math.sqrt(a)
    l10 = b / l00
    l11 = math.sqrt(d - l10 * l10)
    n0, n1 = normals(seed, Purpose.SENSING_NOISE, robot, 0, step, 2)
    return (float(target_m[0]) + l00 * n0, float(target_m[1]) + l10 * n0 + l11 * n1)
