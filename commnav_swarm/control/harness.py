"""Calling a controller inside the run: build its Observation, check what it returns, make the step safe.

The same functions run in ``commnav sim``, in the base and robot processes of ``commnav up`` and in sweeps, so a
user's controller is deterministic wherever it runs (given a deterministic controller). What comes back is checked
— the shape (len(obs.controlled), 2) and finite values, else :class:`ControllerError` naming the controller — then
saturated at the maximum step and, robot by robot, halved until its own proximity check passes against every body
the caller knows (the check the safety shield applies, :func:`commnav_swarm.model.navigation.proximity_ok`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from commnav_swarm.control.observation import Observation
from commnav_swarm.control.registry import ControllerError
from commnav_swarm.model import navigation as nav
from commnav_swarm.model.workspace import SafeDisc

if TYPE_CHECKING:
    from commnav_swarm.environment import Environment
    from commnav_swarm.map_belief import Belief
    from commnav_swarm.model.filter import InfoState

Point = tuple[float, float]


def observe(
    env: Environment,
    step: int,
    controlled: tuple[int, ...],
    positions_m: dict[int, Point],
    estimate: InfoState,
    connected: tuple[int, ...],
    radii_m: dict[int, float] | None = None,
    belief: Belief | None = None,
) -> Observation:
    """The Observation of a caller that knows ``positions_m`` (robot → q_j[k]) and estimates the target as
    ``estimate``; ``radii_m`` overrides the scenario's radii (a robot takes its neighbours' from their beacons);
    ``belief``: the caller's map and safe disc, if they are not the run's fixed ones (a learned map)."""
    s = env.scenario
    b = env.belief if belief is None else belief
    const = env.observation_constants
    rows: list = [_UNKNOWN] * len(s.robots)
    for j, p in positions_m.items():
        rows[j] = p
    radii = const["radii_m"]
    if radii_m:
        radii = radii.copy()
        for j, r in radii_m.items():
            radii[j] = r
    return Observation(
        step=step,
        dt_s=s.dt_s,
        mode=s.mode,
        controlled=tuple(int(j) for j in controlled),
        known=tuple(sorted(positions_m)),
        connected=tuple(connected),
        positions_m=np.array(rows, dtype=float),
        radii_m=radii,
        target_estimate_m=np.array(estimate.mean_m),
        target_covariance_m2=np.array(estimate.cov_m2),
        sweet_spot_radius_m=s.sensing.sweet_spot_radius_m,
        max_step_m=s.navigation.max_step_m,
        base_m=const["base_m"],
        safe_disc_center_m=const["safe_disc_center_m"] if b.disc == env.disc else np.array(b.disc.center_m),
        safe_disc_radius_m=b.disc.radius_m,
        safe_disc_obstacles=b.disc.obstacles_inside,
        workspace_radius_m=s.workspace.radius_m,
        obstacle_centers_m=const["obstacle_centers_m"],
        obstacle_radii_m=const["obstacle_radii_m"],
        base_threshold_db=s.channel.base_threshold_db,
        believed_snr_db=b.snr_db,
        params=env.controller_params,
    )


_UNKNOWN = (float("nan"), float("nan"))
"""The position row of a robot the caller does not know."""


def plan(env: Environment, obs: Observation) -> np.ndarray | None:
    """The controlled robots' steps (rows in ``obs.controlled`` order), or None: no control this step."""
    name = env.scenario.controller
    controller = env.controller  # outside the try: a controller that cannot be loaded is a UsageError, not its own
    try:
        raw = controller.controls(obs)
    except ControllerError:
        raise
    except Exception as exc:
        raise ControllerError.raised(name, exc) from None
    if raw is None:
        return None
    try:
        u = np.array(raw, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ControllerError(f"controller {name!r} returned something that is not an array: {exc}") from None
    expected = (len(obs.controlled), 2)
    if u.shape != expected:
        raise ControllerError(f"controller {name!r} returned shape {u.shape}, expected {expected}")
    if not np.isfinite(u).all():
        raise ControllerError(f"controller {name!r} returned a step that is not finite: {u.tolist()}")
    u = np.array([nav.saturated(ux, uy, obs.max_step_m) for ux, uy in u.tolist()], dtype=float).reshape(-1, 2)
    disc = SafeDisc(tuple(obs.safe_disc_center_m.tolist()), obs.safe_disc_radius_m, obs.safe_disc_obstacles)
    world = env.shield_world_for(disc)
    known = np.asarray(obs.known, dtype=np.intp)
    q = np.asarray(obs.positions_m)
    controlled = np.asarray(obs.controlled, dtype=np.intp)
    if nav.proximity_ok(q, obs.radii_m, u, controlled, known, world):
        return u  # every robot's step passes as it is (each robot is checked on its own, so one call suffices)
    for row, j in enumerate(obs.controlled):
        for _ in range(nav.MAX_HALVINGS + 1):
            if nav.proximity_ok(q, obs.radii_m, u[row : row + 1], np.array([j]), known, world):
                break
            u[row] *= 0.5
        else:
            u[row] = 0.0
    return u
