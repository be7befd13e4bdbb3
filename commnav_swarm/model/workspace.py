"""Workspace geometry: the safe communication region Λ > 0 (Eq. 11) and its conservative disc approximation.

The safe region is where the *believed* SNR to the base exceeds γ_t. Its boundary is ragged, so (as in the paper)
it is replaced by a disc (centre q_0, radius r_c) that lies inside the safe region and the workspace, contains every
robot's initial disc and the target's start, and has each obstacle either wholly inside (those are the M' obstacles
that enter β, Eq. 12–13) or wholly outside. Obstacle interiors count as allowed for the disc, since β keeps robots
out of them.

The largest admissible disc is found with a Euclidean distance transform (scipy): at every cell it gives the radius
of the largest disc centred there that avoids every unsafe cell; obstacles straddling that disc shrink it; the
admissible centre with the largest radius wins.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, slots=True)
class SafeDisc:
    """The disc approximation of the safe region, and the obstacles (indices into the scenario's) inside it."""

    center_m: tuple[float, float]
    radius_m: float
    obstacles_inside: tuple[int, ...]

    def to_dict(self) -> dict[str, object]:
        return {
            "center_m": list(self.center_m),
            "radius_m": self.radius_m,
            "obstacles_inside": list(self.obstacles_inside),
        }

    @classmethod
    def from_dict(cls, d: dict) -> SafeDisc:
        cx, cy = d["center_m"]
        return cls((float(cx), float(cy)), float(d["radius_m"]), tuple(int(i) for i in d["obstacles_inside"]))


class NoSafeDiscError(ValueError):
    """No disc inside the believed safe region contains all the required discs."""


def safe_disc(
    grid_points_m: np.ndarray,
    resolution_m: float,
    safe_mask: np.ndarray,
    workspace_radius_m: float,
    obstacle_centers_m: np.ndarray,
    obstacle_radii_m: np.ndarray,
    required: list[tuple[np.ndarray, np.ndarray]],
    clearance_m: float,
) -> SafeDisc:
    """The largest disc inside the safe region (plus obstacle interiors) containing all required discs.

    grid_points_m: (n, n, 2) cell centres; safe_mask: (n, n) cells where the believed SNR exceeds γ_t.
    required: alternatives in order of preference, each (centres (K, 2), radii (K,)) of the discs that must lie
    inside (e.g. the robots' initial discs and the target's sweet-spot ring, else the target start alone); the
    first alternative that some disc satisfies wins.
    clearance_m: gap kept between the disc edge and straddled obstacles or required discs.
    Raises NoSafeDiscError naming the reason when no centre qualifies for any alternative.
    """
    centers = np.asarray(obstacle_centers_m, dtype=float).reshape(-1, 2)
    radii = np.asarray(obstacle_radii_m, dtype=float).reshape(-1)
    gx, gy = grid_points_m[..., 0], grid_points_m[..., 1]
    r_cell = np.hypot(gx, gy)
    to_obstacle = [np.hypot(gx - c[0], gy - c[1]) for c in centers]  # distance maps, computed once
    in_obstacle = np.zeros(safe_mask.shape, dtype=bool)
    for d, r in zip(to_obstacle, radii, strict=True):
        in_obstacle |= d < r
    allowed = (safe_mask | in_obstacle) & (r_cell < workspace_radius_m)
    # Distance to the nearest disallowed cell centre, less one cell so that the disc edge never covers one.
    from scipy import ndimage  # imported here: a node given a precomputed disc never pays its ~25 MB

    radius = ndimage.distance_transform_edt(allowed, sampling=resolution_m) - resolution_m
    radius = np.minimum(radius, workspace_radius_m - r_cell)
    # Obstacles that would straddle the disc edge shrink it to pass outside them; repeat until stable (shrinking
    # can only turn a straddled obstacle into an outside one, so this ends within M passes).
    for _ in range(len(radii) + 1):
        changed = False
        for d, r in zip(to_obstacle, radii, strict=True):
            straddles = (radius > d - r - clearance_m) & (radius < d + r + clearance_m)
            if straddles.any():
                radius = np.where(straddles, d - r - clearance_m, radius)
                changed = True
        if not changed:
            break
    # A centre is feasible when its radius reaches past every required disc. Cells are dropped as soon as one disc
    # does not fit, so each further disc is tested on the survivors only (a target path brings hundreds of discs).
    flat_radius, flat_x, flat_y = radius.ravel(), gx.ravel(), gy.ravel()
    for centers_req, radii_req in required:
        alive = np.flatnonzero(flat_radius > 0.0)
        for c, r in zip(np.asarray(centers_req, dtype=float), np.asarray(radii_req, dtype=float), strict=True):
            reach = np.hypot(flat_x[alive] - c[0], flat_y[alive] - c[1]) + r + clearance_m
            alive = alive[flat_radius[alive] >= reach]
            if alive.size == 0:
                break
        feasible = np.zeros(flat_radius.size, dtype=bool)
        feasible[alive] = True
        feasible = feasible.reshape(radius.shape)
        if feasible.any():
            break
    else:
        raise NoSafeDiscError(
            "no disc inside the believed safe region (SNR above the base threshold) contains every robot and "
            "the target start; move them closer to the base, lower channel.base_threshold_db or raise gamma0_db"
        )
    score = np.where(feasible, radius, -np.inf)
    row, col = np.unravel_index(int(np.argmax(score)), score.shape)
    center = grid_points_m[row, col]
    r_c = float(radius[row, col])
    inside = tuple(
        i for i, (c, r) in enumerate(zip(centers, radii, strict=True)) if np.linalg.norm(c - center) + r < r_c
    )
    return SafeDisc((float(center[0]), float(center[1])), r_c, inside)
