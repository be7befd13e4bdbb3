"""Calling a controller inside the run: build its Observation, check what it returns, make the step safe.

The same functions run in ``commnav sim``, in the base and robot processes of ``commnav up`` and in sweeps, so a
user's controller is deterministic wherever it runs (given a deterministic controller). What comes back is checked
— the shape (len(obs.controlled), 2) and finite values, else :class:`ControllerError` naming the controller — then
saturated at the maximum step and, robot by robot, halved until its own proximity check passes against every body
the caller knows (the check the safety shield applies, :func:`commnav_swarm.model.navigation.proximity_ok`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from commnav_swarm.control.observation import Observation
from commnav_swarm.control.registry import Controller, ControllerError
from commnav_swarm.model import navigation as nav
from commnav_swarm.model.navigation import NavWorld
from commnav_swarm.model.workspace import SafeDisc

if TYPE_CHECKING:
    from commnav_swarm.map_belief import Belief
    from commnav_swarm.model.filter import InfoState

Point = tuple[float, float]


@dataclass(frozen=True, slots=True)
class Shield:
    """What the robots' safety shield guards: every obstacle and the edge of the run's safe disc — or of the
    workspace, for a controller that does not keep its robots in the safe disc (``boundary = "workspace"``)."""

    world: NavWorld  # the run's: the obstacles and the boundary of the disc the run starts with
    disc: SafeDisc  # that disc
    follows_disc: bool  # the boundary is the safe disc's, so a node planning with a learned disc is kept in that one

    def world_for(self, disc: SafeDisc) -> NavWorld:
        """The world a node that plans with ``disc`` (a learned map's, which changes) is shielded in."""
        if disc == self.disc or not self.follows_disc:
            return self.world
        w = self.world
        return NavWorld(w.obstacle_centers_m, w.obstacle_radii_m, np.array(disc.center_m), disc.radius_m)


@dataclass(frozen=True, slots=True)
class ObservationFrame:
    """What every :class:`Observation` of a run shares: the scenario's constants, read-only arrays built once
    (robot radii, the base, the obstacles, the start disc's centre) and the map and disc the run starts with."""

    robots: int
    dt_s: float
    mode: Literal["centralized", "decentralized"]
    sweet_spot_radius_m: float
    max_step_m: float
    workspace_radius_m: float
    base_threshold_db: float
    radii_m: np.ndarray
    base_m: np.ndarray
    obstacle_centers_m: np.ndarray
    obstacle_radii_m: np.ndarray
    belief: Belief  # the map and disc every node starts with (a caller's own, if it has one, overrides it)
    safe_disc_center_m: np.ndarray  # the centre of that belief's disc
    params: Mapping[str, Any]  # obs.params: the [navigation] table overlaid with [controller_params]


@dataclass(frozen=True, slots=True)
class Control:
    """The controller record of a run: the scenario's controller, loaded once per process (it may keep state from
    step to step), the name it is named by in errors, what its observations share, the safety shield, and the
    random search of a centralized robot that received no control (its step length and the run's seed)."""

    name: str
    controller: Controller
    frame: ObservationFrame
    shield: Shield
    search_step_m: float
    seed: int


def observe(
    frame: ObservationFrame,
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
    b = frame.belief if belief is None else belief
    rows: list = [_UNKNOWN] * frame.robots
    for j, p in positions_m.items():
        rows[j] = p
    radii = frame.radii_m
    if radii_m:
        radii = radii.copy()
        for j, r in radii_m.items():
            radii[j] = r
    return Observation(
        step=step,
        dt_s=frame.dt_s,
        mode=frame.mode,
        controlled=tuple(int(j) for j in controlled),
        known=tuple(sorted(positions_m)),
        connected=tuple(connected),
        positions_m=np.array(rows, dtype=float),
        radii_m=radii,
        target_estimate_m=np.array(estimate.mean_m),
        target_covariance_m2=np.array(estimate.cov_m2),
        sweet_spot_radius_m=frame.sweet_spot_radius_m,
        max_step_m=frame.max_step_m,
        base_m=frame.base_m,
        safe_disc_center_m=frame.safe_disc_center_m if b.disc == frame.belief.disc else np.array(b.disc.center_m),
        safe_disc_radius_m=b.disc.radius_m,
        safe_disc_obstacles=b.disc.obstacles_inside,
        workspace_radius_m=frame.workspace_radius_m,
        obstacle_centers_m=frame.obstacle_centers_m,
        obstacle_radii_m=frame.obstacle_radii_m,
        base_threshold_db=frame.base_threshold_db,
        believed_snr_db=b.snr_db,
        params=frame.params,
    )


_UNKNOWN = (float("nan"), float("nan"))
"""The position row of a robot the caller does not know."""


def plan(controller: Controller, obs: Observation, shield: Shield, name: str) -> np.ndarray | None:
    """The controlled robots' steps (rows in ``obs.controlled`` order), or None: no control this step. ``shield``:
    what the steps are checked against (for the disc ``obs`` plans with); ``name``: the controller's, for errors."""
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
    world = shield.world_for(disc)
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
