"""The paper's controller (Eq. 16–18) and its baseline without the communication constraint.

``paper-nf``: u = −μ₀ (∇J − (J/κ)∇log β) of the navigation function over the caller's robots — centralized, the
connected set N_b[k] (Eq. 17); decentralized, robot j and the neighbours it heard (Eq. 18) — with β including the
edge of the safe disc and the M' obstacles inside it, each step made safe by backtracking
(:func:`commnav_swarm.model.navigation.safe_step`). ``nf-no-comm``: the same function with β over the robots, every
obstacle and the workspace edge only — no connectivity constraint —, the baseline that shows what communication
awareness buys; its robots' shield guards the workspace edge, not the safe disc.

Parameters: the scenario's ``[navigation]`` table (κ, a, d, μ₀, the maximum step), which ``[controller_params]``
may override.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from commnav_swarm.control.observation import Observation
from commnav_swarm.model import navigation as nav


def nav_params(obs: Observation) -> nav.NavParams:
    p = obs.params
    return _nav_params(
        float(p["kappa"]),
        float(p["a"]),
        float(p["collision_range_m"]),
        obs.sweet_spot_radius_m,
        float(p["gain"]),
        obs.max_step_m,
    )


_nav_params = lru_cache(maxsize=64)(nav.NavParams)
"""NavParams are frozen values: one object per distinct set of parameters (a run asks every step)."""


def safe_disc_world(obs: Observation) -> nav.NavWorld:
    """The M' obstacles wholly inside the safe disc, and the disc (Eq. 12–13)."""
    return _world(
        obs.obstacle_centers_m.tobytes(),
        obs.obstacle_radii_m.tobytes(),
        obs.safe_disc_obstacles,
        tuple(obs.safe_disc_center_m.tolist()),
        obs.safe_disc_radius_m,
    )


def workspace_world(obs: Observation) -> nav.NavWorld:
    """Every obstacle and the workspace edge: the geometry without the communication constraint."""
    every = tuple(range(len(obs.obstacle_radii_m)))
    return _world(
        obs.obstacle_centers_m.tobytes(), obs.obstacle_radii_m.tobytes(), every, (0.0, 0.0), obs.workspace_radius_m
    )


@lru_cache(maxsize=64)
def _world(
    centers: bytes, radii: bytes, inside: tuple[int, ...], disc_center_m: tuple[float, float], disc_radius_m: float
) -> nav.NavWorld:
    """The NavWorld of the obstacles ``inside`` (by index; the obstacles' arrays as bytes) and a disc: a pure
    function of its arguments, built once per distinct geometry instead of every step."""
    idx = list(inside)
    arrays = (
        np.frombuffer(centers, dtype=float).reshape(-1, 2)[idx].reshape(-1, 2),
        np.frombuffer(radii, dtype=float)[idx],
        np.array(disc_center_m, dtype=float),
    )
    for a in arrays:
        a.flags.writeable = False  # shared by every call with this geometry
    return nav.NavWorld(*arrays, disc_radius_m)


class PaperNavigationFunction:
    """``paper-nf`` (module docstring)."""

    boundary = "safe_disc"

    def world(self, obs: Observation) -> nav.NavWorld:
        return safe_disc_world(obs)

    def controls(self, obs: Observation) -> np.ndarray | None:
        controlled = np.asarray(obs.controlled, dtype=np.intp)
        if obs.mode == "centralized":
            selves, pairs = controlled, nav.all_pairs(controlled)
        else:
            (me,) = obs.controlled
            neighbours = np.array([j for j in obs.known if j != me], dtype=np.intp)
            selves, pairs = controlled, nav.star_pairs(me, neighbours)
        p, world = nav_params(obs), self.world(obs)
        q = np.array(obs.positions_m)
        try:
            t = nav.terms(q, obs.radii_m, obs.target_estimate_m, selves, pairs, p, world)
        except nav.CollisionError:
            # Positions that touch can only come from a faulty or lying robot (the shield keeps honest ones apart):
            # no control this step rather than acting on them.
            return None
        return nav.safe_step(t, q, obs.radii_m, obs.target_estimate_m, selves, pairs, controlled, p, world).u_m


class NoCommNavigationFunction(PaperNavigationFunction):
    """``nf-no-comm`` (module docstring)."""

    boundary = "workspace"

    def world(self, obs: Observation) -> nav.NavWorld:
        return workspace_world(obs)
