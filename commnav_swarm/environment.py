"""Everything a run derives from its scenario, computed once per process: channel fields, SNR maps, the safe disc.

Every node builds its Environment from the same scenario and seed, and the construction is deterministic, so all
processes agree on the true channel, the believed map and the safe disc (q_0, r_c) without exchanging them.

**Setup cache.** The believed map and the safe disc are pure functions of their inputs, and in a sweep most runs
share those inputs (a Rician-K sweep of fig4 changes neither: the seed only enters through the shadowing field and,
when the base knows the true channel, the multipath map). So both are memoised per process, keyed by the content of
what they are computed from (:func:`_believed_map_key`, :func:`_disc_key`) — never by the scenario's name or seed —
so a cached value is bit for bit the value a fresh computation gives. ``COMMNAV_SETUP_CACHE=off`` in the environment
turns the cache off (the bench measures the per-run path that way).

**The records the roles take.** The roles (:mod:`commnav_swarm.roles`) never see an Environment: it builds, once per
process, the immutable records their steps read (:mod:`commnav_swarm.roles.records`: :attr:`Environment.geometry`,
:attr:`~Environment.timeline`, :attr:`~Environment.sensing`, :attr:`~Environment.knowledge`,
:attr:`~Environment.control` and :attr:`~Environment.channel`), and the callers above the roles (the simulator,
the phase table, the nodes, the report) hand each step the ones it needs.
"""

from __future__ import annotations

import dataclasses
import hashlib
import inspect
import json
import math
import os
from collections import OrderedDict
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from functools import cached_property, partial
from pathlib import Path
from types import MappingProxyType
from typing import Any

import msgspec
import numpy as np

from commnav_swarm import scenario as scenario_mod
from commnav_swarm.belief import Knowledge
from commnav_swarm.control.harness import Control, ObservationFrame, Shield
from commnav_swarm.control.registry import Controller, boundary_of, load_controller
from commnav_swarm.map_belief import Belief, bilinear, map_message
from commnav_swarm.model import learning
from commnav_swarm.model.channel import ChannelModel, ChannelParams
from commnav_swarm.model.filter import InfoState
from commnav_swarm.model.learning import LearnedMap
from commnav_swarm.model.navigation import NavWorld
from commnav_swarm.model.sensing import SensingParams
from commnav_swarm.model.target import TargetMotion, scripted_position
from commnav_swarm.model.workspace import NoSafeDiscError, SafeDisc, safe_disc
from commnav_swarm.roles.records import Geometry, Sensing, Timeline, frozen_array
from commnav_swarm.scenario import Scenario, ScenarioError

DISC_CLEARANCE_M = 0.5
"""Gap kept between the safe disc's edge and the robots, the target start and straddled obstacles."""

SETUP_CACHE_ENV = "COMMNAV_SETUP_CACHE"
"""Environment variable: ``off`` turns the setup cache off (module docstring)."""
SETUP_CACHE_SIZE = 16
"""Entries kept per cached quantity (each map is ~0.5 MB at the presets' 0.5 m grid over a 60 m workspace)."""

_setup_cache: OrderedDict[tuple, Any] = OrderedDict()


def _cached(key: tuple, compute: Callable[[], Any]) -> Any:
    """``compute()``, memoised under ``key`` (least recently used out first) unless the cache is off."""
    if os.environ.get(SETUP_CACHE_ENV, "").lower() == "off":
        return compute()
    if key in _setup_cache:
        _setup_cache.move_to_end(key)
        return _setup_cache[key]
    value = compute()
    _setup_cache[key] = value
    while len(_setup_cache) > 2 * SETUP_CACHE_SIZE:
        _setup_cache.popitem(last=False)
    return value


def _content(*arrays: np.ndarray | None) -> bytes:
    """A digest of arrays' shapes, dtypes and bytes: the part of a cache key that stands for array inputs."""
    h = hashlib.blake2b(digest_size=16)
    for a in arrays:
        if a is None:
            h.update(b"none")
            continue
        a = np.ascontiguousarray(a)
        h.update(f"{a.dtype.str}{a.shape}".encode())
        h.update(a.tobytes())
    return h.digest()


def _believed_map_key(channel: ChannelModel) -> tuple:
    """What :meth:`ChannelModel.believed_map_db` depends on: the channel's parameters (which hold the geometry) and
    its seeded fields — the shadowing field, and the multipath map when the base knows the true channel."""
    multipath = channel.multipath_db if channel.params.knowledge == "exact" else None
    return ("believed_map_db", channel.params, _content(channel.shadowing_db, multipath))


def believed_map_db(channel: ChannelModel) -> np.ndarray:
    """The channel's believed map (read-only), from the setup cache (module docstring)."""

    def compute() -> np.ndarray:
        out = channel.believed_map_db()
        out.flags.writeable = False
        return out

    return _cached(_believed_map_key(channel), compute)


@dataclass(frozen=True)
class Environment:
    """The derived, validated model of one run (see the module docstring)."""

    scenario: Scenario
    channel: ChannelModel
    disc: SafeDisc
    prior_map: LearnedMap | None = None  # learned knowledge: the map of the site survey
    survey: learning.SampleBank | None = None  # learned knowledge: the site survey's samples

    @classmethod
    def build(cls, s: Scenario, disc: SafeDisc | None = None) -> Environment:
        """Derive the channel and the safe disc; raise ScenarioError if the robots or target are not safe.

        ``disc``: the disc :meth:`build` computed for this very scenario elsewhere (``commnav up`` hands it to its
        nodes through :func:`save_disc` / :func:`load_disc`), which saves each process the distance transform.
        """
        channel = channel_model(s)
        threshold = s.channel.base_threshold_db
        prior_map = survey = None
        if s.channel.knowledge == "learned":  # the map of the site survey (commnav_swarm.belief)
            survey, prior_map = learned_prior(s, channel)
            believed = prior_map.maps_db[0]
            safe = prior_map.safe_mask(threshold, s.channel.learning.confidence)
        else:
            believed = believed_map_db(channel)
            safe = believed > threshold
        _require_safe_start(s, channel, believed, threshold)
        if disc is not None:
            env = cls(s, channel, disc, prior_map, survey)
            env._require_trajectory_in_disc()
            return env
        robots = np.array([r.position_m for r in s.robots])
        path_m = target_path_m(s)
        path = ring_extremes_m(path_m)
        ring_m = ring_radius_m(s)
        with_ring, path_only = required_discs(s, robots, path)

        def find(alternatives: list[tuple[np.ndarray, np.ndarray]]) -> SafeDisc:
            return disc_in(s, channel, safe, alternatives)

        # A learned map is the base's belief, not the scenario: when it does not confirm that the ring fits, the base
        # plans with a disc that cuts it (reported in the summary) until a refit finds one that holds it.
        cut_ok = s.navigation.partial_ring_ok or prior_map is not None
        try:
            disc = find([with_ring, path_only] if cut_ok else [with_ring])
        except NoSafeDiscError as exc:
            if cut_ok:
                raise ScenarioError(str(exc)) from None
            try:
                best = find([path_only])
            except NoSafeDiscError as exc2:
                raise ScenarioError(str(exc2)) from None
            reach = float(np.linalg.norm(path - np.array(best.center_m), axis=1).max())
            raise ScenarioError(
                f"the sweet-spot ring (r_s = {s.sensing.sweet_spot_radius_m:g} m plus a robot radius, {ring_m:g} m) "
                f"around the target's path does not fit in the safe disc: the largest safe disc holding the robots "
                f"and the target's path has centre ({best.center_m[0]:.1f}, {best.center_m[1]:.1f}) m and radius "
                f"{best.radius_m:.1f} m, and the target comes within {best.radius_m - reach:.1f} m of its edge "
                f"(the ring needs {ring_m + DISC_CLEARANCE_M:g} m); move the target or the robots towards the base, "
                "or set navigation.partial_ring_ok = true to plan with a disc that cuts the ring"
            ) from None
        env = cls(s, channel, disc, prior_map, survey)
        env.__dict__["target_path_m"] = path_m  # the cached property's value, computed once above
        env._require_trajectory_in_disc()
        return env

    # --- what the nodes believe about the channel (commnav_swarm.belief) --------------------------------------

    @cached_property
    def belief(self) -> Belief:
        """The map and disc every node starts with: the scenario's fixed map, or the survey's learned map."""
        if self.prior_map is None:
            return Belief(0, self.disc, self.channel.believed_snr_bilinear_db)
        prior = self.prior_map
        msg = map_message(0, 0, prior, self.disc, int(prior.counts.sum()))
        return Belief(0, self.disc, bilinear(self.channel.grid.axis_m, lambda: prior.maps_db[0]), prior, msg)

    @cached_property
    def belief_map_db(self) -> np.ndarray:
        """The map of :attr:`belief` over the grid [dB]: the fixed believed map, or the survey's learned map."""
        return believed_map_db(self.channel) if self.prior_map is None else self.prior_map.maps_db[0]

    @cached_property
    def workspace_cells(self) -> np.ndarray:
        """(n, n): the map cells whose centre lies inside the workspace (where map errors are measured)."""
        pts = self.channel.grid.points_m
        return np.hypot(pts[..., 0], pts[..., 1]) < self.scenario.workspace.radius_m

    @cached_property
    def knowledge(self) -> Knowledge:
        """The belief record: :attr:`belief`, and what the base's learner refits it with (learned knowledge)."""
        s = self.scenario
        path = ring_extremes_m(self.target_path_m) if self.prior_map is not None else np.zeros((0, 2))
        return Knowledge(
            belief=self.belief,
            params=self.channel.params,
            axis_m=self.channel.grid.axis_m,
            learning=s.channel.learning,
            threshold_db=s.channel.base_threshold_db,
            floor_db=self.channel.receiver.floor_db(s.channel.base_threshold_db),
            robot_starts_m=tuple(r.position_m for r in s.robots),
            survey=self.survey,
            find_disc=partial(_refit_disc, s, self.channel, path),
        )

    # --- the records the roles take (commnav_swarm.roles.records) ------------------------------------------

    @cached_property
    def geometry(self) -> Geometry:
        s = self.scenario
        return Geometry(
            workspace_radius_m=s.workspace.radius_m,
            base_m=s.base.position_m,
            robot_starts_m=tuple(r.position_m for r in s.robots),
            robot_radii=tuple(r.radius_m for r in s.robots),
            robot_radii_m=frozen_array([r.radius_m for r in s.robots]),
            obstacle_discs=tuple((o.center_m[0], o.center_m[1], o.radius_m) for o in s.obstacles),
            obstacle_centers_m=frozen_array([o.center_m for o in s.obstacles]).reshape(-1, 2),
            obstacle_radii_m=frozen_array([o.radius_m for o in s.obstacles]),
        )

    @cached_property
    def timeline(self) -> Timeline:
        return Timeline(self.scenario.steps, self.scenario.dt_s, self.target_motion, self.scenario.seed)

    @cached_property
    def sensing(self) -> Sensing:
        p = self.scenario.sensing
        params = SensingParams(p.alpha, p.epsilon_m2, p.lambda_, p.sweet_spot_radius_m)
        motion = self.target_motion
        return Sensing(params, self.scenario.seed, motion.A, motion.Q_m2, self.prior, self.scenario.mode)

    @cached_property
    def control(self) -> Control:
        """The controller record: the scenario's controller (:attr:`controller`), what its observations share, the
        shield and the robots' random search."""
        s = self.scenario
        g = self.geometry
        frame = ObservationFrame(
            robots=len(s.robots),
            dt_s=s.dt_s,
            mode=s.mode,
            sweet_spot_radius_m=s.sensing.sweet_spot_radius_m,
            max_step_m=s.navigation.max_step_m,
            workspace_radius_m=s.workspace.radius_m,
            base_threshold_db=s.channel.base_threshold_db,
            radii_m=g.robot_radii_m,
            base_m=frozen_array(s.base.position_m),
            obstacle_centers_m=g.obstacle_centers_m,
            obstacle_radii_m=g.obstacle_radii_m,
            belief=self.belief,
            safe_disc_center_m=frozen_array(self.disc.center_m),
            params=self.controller_params,
        )
        return Control(s.controller, self.controller, frame, self.shield, s.navigation.search_step_m, s.seed)

    @cached_property
    def shield(self) -> Shield:
        """What the robots' safety shield guards: every obstacle and the edge of the safe disc — or of the
        workspace, for a controller that does not keep its robots in the safe disc (``boundary = "workspace"``)."""
        follows_disc = boundary_of(self.controller) != "workspace"
        if follows_disc:
            centre, radius = np.array(self.disc.center_m), self.disc.radius_m
        else:
            centre, radius = np.zeros(2), self.scenario.workspace.radius_m
        world = NavWorld(self.obstacle_centers_m, self.obstacle_radii_m, centre, radius)
        return Shield(world, self.disc, follows_disc)

    # --- parameters of the pure models, for the callers above the roles --------------------------------------

    @cached_property
    def target_motion(self) -> TargetMotion:
        return target_motion(self.scenario)

    @cached_property
    def prior(self) -> InfoState:
        """The common prior of every filter: N(prior position, prior_std² I)."""
        t = self.scenario.target
        mean = t.prior_position_m if t.prior_position_m is not None else t.position_m
        return InfoState.from_moments(np.array(mean, dtype=float), np.eye(2) * t.prior_std_m**2)

    @property
    def robot_radii_m(self) -> np.ndarray:
        """(N,) the robots' radii (read-only; :attr:`geometry`)."""
        return self.geometry.robot_radii_m

    @property
    def robot_radii(self) -> tuple[float, ...]:
        """Robot radii as plain floats, for per-robot arithmetic (:attr:`geometry`)."""
        return self.geometry.robot_radii

    @property
    def obstacle_centers_m(self) -> np.ndarray:
        """(M, 2) the obstacles' centres (read-only; :attr:`geometry`)."""
        return self.geometry.obstacle_centers_m

    @property
    def obstacle_radii_m(self) -> np.ndarray:
        """(M,) the obstacles' radii (read-only; :attr:`geometry`)."""
        return self.geometry.obstacle_radii_m

    @cached_property
    def controller(self) -> Controller:
        """The scenario's controller, loaded once per process (:mod:`commnav_swarm.control`)."""
        return load_controller(self.scenario.controller)

    @cached_property
    def controller_params(self) -> Mapping[str, Any]:
        """What a controller reads as ``obs.params``: the ``[navigation]`` table overlaid with
        ``[controller_params]``."""
        nav = msgspec.structs.asdict(self.scenario.navigation)
        return MappingProxyType({**nav, **self.scenario.controller_params})

    @cached_property
    def target_path_m(self) -> np.ndarray:
        """Points of the target's scripted path over the run (:func:`target_path_m`), computed once."""
        return target_path_m(self.scenario)

    @cached_property
    def holds_sweet_spot_ring(self) -> bool:
        """The safe disc holds the sweet-spot ring around every point of the target's path (always, unless the
        scenario sets ``navigation.partial_ring_ok``)."""
        path = self.target_path_m
        reach = np.linalg.norm(path - np.array(self.disc.center_m), axis=1).max()
        return bool(reach + ring_radius_m(self.scenario) < self.disc.radius_m)

    def _require_trajectory_in_disc(self) -> None:
        center = np.array(self.disc.center_m)
        path = self.target_path_m
        outside = np.linalg.norm(path - center, axis=1) >= self.disc.radius_m
        if outside.any():
            x = path[int(np.argmax(outside))]
            raise ScenarioError(
                f"target.trajectory leaves the safe disc (centre {self.disc.center_m}, radius "
                f"{self.disc.radius_m:.1f} m) at x = ({x[0]:.1f}, {x[1]:.1f}) m"
            )
        cut_ok = self.scenario.navigation.partial_ring_ok or self.prior_map is not None
        if not cut_ok and not self.holds_sweet_spot_ring:
            raise ScenarioError(
                f"the sweet-spot ring ({ring_radius_m(self.scenario):g} m around the target's path) leaves the safe "
                f"disc (centre {self.disc.center_m}, radius {self.disc.radius_m:.1f} m); set "
                "navigation.partial_ring_ok = true to allow it"
            )


def required_discs(
    s: Scenario, robots_m: np.ndarray, path_m: np.ndarray | None = None
) -> tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
    """What the safe disc must hold: (every robot's body and the sweet-spot ring around every extreme point of the
    target's path, every robot and the path alone). The paper assumes the robots' start and the whole trajectory of
    the target lie in the safe region, and that the sweet spot does too; only navigation.partial_ring_ok allows a
    disc that holds the path itself but cuts the ring (then reported as such in the summary)."""
    path = ring_extremes_m(target_path_m(s)) if path_m is None else path_m
    radii = np.array([r.radius_m for r in s.robots])
    centers = np.vstack([np.asarray(robots_m, dtype=float).reshape(-1, 2), path])
    with_ring = (centers, np.append(radii, np.full(len(path), ring_radius_m(s))))
    path_only = (centers, np.append(radii, np.zeros(len(path))))
    return with_ring, path_only


def disc_in(
    s: Scenario,
    channel: ChannelModel,
    safe: np.ndarray,
    alternatives: list[tuple[np.ndarray, np.ndarray]],
    cache: bool = True,
) -> SafeDisc:
    """The largest disc in the believed-safe cells ``safe`` that holds the first satisfiable alternative
    (:func:`~commnav_swarm.model.workspace.safe_disc`), from the setup cache unless ``cache`` is off (a learned
    map's refits are one-off inputs that would only push the shared ones out); raises NoSafeDiscError."""
    args = (
        channel.grid.points_m,
        channel.grid.resolution_m,
        safe,
        s.workspace.radius_m,
        np.array([o.center_m for o in s.obstacles]).reshape(-1, 2),
        np.array([o.radius_m for o in s.obstacles]),
        alternatives,
        DISC_CLEARANCE_M,
    )
    found = _cached(_disc_key(*args), lambda: _find_disc(*args)) if cache else _find_disc(*args)
    if isinstance(found, NoSafeDiscError):
        raise NoSafeDiscError(str(found))
    return found


def _refit_disc(
    s: Scenario, channel: ChannelModel, path_m: np.ndarray, safe: np.ndarray, robots_m: np.ndarray
) -> SafeDisc:
    """A learned map's disc (:attr:`Knowledge.find_disc <commnav_swarm.belief.Knowledge>`): the largest one in
    ``safe`` holding every robot at ``robots_m`` and the ring around the extremes ``path_m`` of the target's path,
    else every robot and that path (a learned map need not confirm the ring, see :meth:`Environment.build`); raises
    NoSafeDiscError."""
    return disc_in(s, channel, safe, list(required_discs(s, robots_m, path_m)), cache=False)


def learned_prior(s: Scenario, channel: ChannelModel) -> tuple[learning.SampleBank, LearnedMap]:
    """Learned knowledge: the site survey's samples and the map fitted to them, which every node starts with."""
    survey = survey_bank_of(s, channel)
    return survey, learning.learn(channel.params, survey, s.channel.learning.max_samples)


def survey_bank_of(s: Scenario, channel: ChannelModel) -> learning.SampleBank:
    """The site survey of a learned-knowledge run: ``channel.learning.prior_samples`` samples of the true channel."""
    bank = learning.SampleBank(channel.grid)
    points = learning.survey_points_m(channel.params, s.channel.learning.prior_samples, s.seed)
    bank.add(points, learning.survey_snr_db(channel, points, s.seed))
    return bank


def _disc_key(*args: Any) -> tuple:
    """Every input of :func:`~commnav_swarm.model.workspace.safe_disc` (called with ``args``), by content."""
    given = inspect.signature(safe_disc).bind(*args).arguments
    arrays = [given[k] for k in ("grid_points_m", "safe_mask", "obstacle_centers_m", "obstacle_radii_m")]
    arrays += [np.asarray(a, dtype=float) for pair in given["required"] for a in pair]
    scalars = tuple(given[k] for k in ("resolution_m", "workspace_radius_m", "clearance_m"))
    return ("safe_disc", *scalars, len(given["required"]), _content(*arrays))


def _find_disc(*args: Any) -> SafeDisc | NoSafeDiscError:
    """:func:`~commnav_swarm.model.workspace.safe_disc`, with "no disc" returned (so it is cached too) not raised."""
    try:
        return safe_disc(*args)
    except NoSafeDiscError as exc:
        return exc


def target_motion(s: Scenario) -> TargetMotion:
    """The target's motion model (Eq. 3, or a scripted path) as the scenario gives it."""
    t = s.target
    tr = t.trajectory
    return TargetMotion(
        kind=tr.kind,
        start_m=t.position_m,
        A=np.array(t.A, dtype=float),
        Q_m2=np.array(t.Q_m2, dtype=float),
        dt_s=s.dt_s,
        center_m=tr.center_m,
        period_s=tr.period_s,
        waypoints_m=tr.waypoints_m,
        speed_m_s=tr.speed_m_s,
        loop=tr.loop,
    )


def ring_radius_m(s: Scenario) -> float:
    """How far from the target a robot's body reaches on the sweet spot: r_s plus the largest robot radius."""
    return s.sensing.sweet_spot_radius_m + max(r.radius_m for r in s.robots)


def target_path_m(s: Scenario) -> np.ndarray:
    """Points of the target's scripted path over the run, (P, 2): every step for short runs, at most 512 evenly
    spread steps (plus the last) for long ones; only the start for ``model`` (a random walk has no path to plan
    for)."""
    t = s.target
    if t.trajectory.kind == "model":
        return np.array([t.position_m], dtype=float)
    motion = target_motion(s)
    steps = sorted({*range(0, s.steps + 1, max(1, s.steps // 512)), s.steps})
    return np.array([scripted_position(motion, k) for k in steps])


def ring_extremes_m(path_m: np.ndarray) -> np.ndarray:
    """The points of a path that can be farthest from any centre: the vertices of its convex hull (the path itself
    when it is too small or flat for a hull). Keeps the safe-disc search to a handful of required discs."""
    unique = np.unique(np.round(path_m, 6), axis=0)
    if len(unique) < 3:
        return unique
    from scipy.spatial import ConvexHull, QhullError  # only where a disc is searched for (not in the nodes)

    try:
        return unique[ConvexHull(unique).vertices]
    except QhullError:  # collinear: the two ends along the line are the extremes
        axis = unique[-1] - unique[0]
        order = np.argsort(unique @ axis)
        return unique[[order[0], order[-1]]]


def channel_model(s: Scenario) -> ChannelModel:
    """The true channel of ``s``, its multipath model and receiver built-in, a plugin's or a user's ``module:attr``
    (:func:`commnav_swarm.plugins.model_factory`: UsageError, one line, for one that cannot be loaded or built)."""
    from commnav_swarm.plugins import model_factory

    return ChannelModel(
        channel_params(s),
        s.seed,
        model_factory("multipath", s.channel.multipath),
        model_factory("receivers", s.channel.receiver),
    )


def channel_params(s: Scenario) -> ChannelParams:
    """The channel model's parameters: every field of the scenario's ``[channel]`` table under its own name (read
    once, not copied field by field), plus the geometry and the step the model needs from the rest of the scenario."""
    table = msgspec.structs.asdict(s.channel)
    names = {f.name for f in dataclasses.fields(ChannelParams)}
    return ChannelParams(
        **{k: v for k, v in table.items() if k in names},
        base_m=s.base.position_m,
        workspace_radius_m=s.workspace.radius_m,
        obstacle_centers_m=tuple(o.center_m for o in s.obstacles),
        obstacle_radii_m=tuple(o.radius_m for o in s.obstacles),
        obstacle_attenuation_db=tuple(o.attenuation_db for o in s.obstacles),
        dt_s=s.dt_s,
    )


def _require_safe_start(s: Scenario, channel: ChannelModel, believed: np.ndarray, threshold: float) -> None:
    rows, cols = channel.grid.cell_index(np.array([s.target.position_m, *(r.position_m for r in s.robots)]))
    snr = believed[rows, cols]
    if not snr[0] > threshold:
        raise ScenarioError(
            f"target starts outside the safe region: believed SNR {snr[0]:.1f} dB at target.position_m is not above "
            f"channel.base_threshold_db = {threshold:g} dB"
        )
    for i, value in enumerate(snr[1:]):
        if not value > threshold:
            raise ScenarioError(
                f"robots[{i}] starts outside the safe region: believed SNR {value:.1f} dB is not above "
                f"channel.base_threshold_db = {threshold:g} dB"
            )
    if not math.isfinite(float(np.max(believed))):
        raise ScenarioError("channel: the SNR map is not finite; check gamma0_db and path_loss_exponent")


def scenario_digest(s: Scenario) -> str:
    return hashlib.sha256(scenario_mod.to_json(s)).hexdigest()


def save_disc(env: Environment, path: Path) -> None:
    """Write the safe disc of ``env`` for nodes of the same scenario (see :meth:`Environment.build`)."""
    path.write_text(json.dumps({"scenario_sha256": scenario_digest(env.scenario), "disc": env.disc.to_dict()}))


def load_disc(s: Scenario, path: Path | None) -> SafeDisc | None:
    """The disc saved for exactly this scenario, or None (no file, or written for another scenario)."""
    if path is None or not path.is_file():
        return None
    data = json.loads(path.read_text())
    return SafeDisc.from_dict(data["disc"]) if data.get("scenario_sha256") == scenario_digest(s) else None
