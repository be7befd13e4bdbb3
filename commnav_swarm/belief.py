"""What a node believes about its links to the base: the SNR map it plans with and the safe disc derived from it.

With ``channel.knowledge = "exact"`` or ``"no_multipath"`` the belief is fixed for the run and every node derives
it from the scenario (:attr:`Environment.belief`). With ``"learned"`` it changes:

* **The base learns** (:class:`MapLearner`). It starts from the site survey (``channel.learning.prior_samples``,
  :func:`~commnav_swarm.model.learning.survey_points_m`), adds the position and measured SNR of every uplink that
  reaches it and — ``channel.learning.censored`` — every lost uplink as a censored observation: the first uplink a
  robot loses after one that arrived says "SNR < γ_t" at the robot's last known position (moved by the control the
  base sent it, centralized; a robot moves at most one step, ~one map cell, in between). It enters the samples as
  the truncated normal's mean E[γ | γ < γ_t] (γ_t: a noise receiver's floor, if it has one) under the current
  prediction N(μ, σ² + τ²) — a single-imputation E-step: a lost packet pulls the map down where it was lost, by
  as much as the current map says such a loss implies. Later losses of the same outage carry no position, so they
  add nothing.
* Every ``channel.learning.update_every`` steps the base refits (trend, variogram, kriging samples), derives a new
  safe disc from ``mean − z σ > γ_t`` (``z = channel.learning.confidence``) and sends the new map (a
  :class:`~commnav_swarm.protocol.messages.MapEstimate`) to every robot as a downlink packet — the proxy may drop
  it — and on its ``map`` key for the log.
* **The disc never leaves a robot outside.** A new disc must hold every robot where the base last knew it (and the
  sweet-spot ring around the target's path, as at the start); when the new map admits no such disc — it shrank past
  a robot — the base keeps its disc until one exists. A robot adopts a received map only if its own body lies inside
  the map's disc, else it keeps the map it has (its position may have changed since the base last heard it).
  Every node therefore plans with a disc that holds it, so β (Eq. 13) stays positive.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np

from commnav_swarm.map_belief import Belief, bilinear, map_message
from commnav_swarm.model import learning
from commnav_swarm.model.learning import Covariance, LearnedMap, PathLossFit, SampleBank
from commnav_swarm.model.workspace import NoSafeDiscError, SafeDisc
from commnav_swarm.protocol.keys import BASE
from commnav_swarm.protocol.messages import MapEstimate

if TYPE_CHECKING:
    from commnav_swarm.environment import Environment


def learned_belief(env: Environment, msg: MapEstimate) -> Belief:
    """The belief a map message gives, built once per process and message content (the base and every robot of an
    in-process run share it)."""
    key = (msg.version, msg.step)
    cache = env.learned_beliefs
    found = cache.get(key)
    if found is not None and found.message == _unaddressed(msg):
        return found
    model = map_from_message(env, msg)
    disc = SafeDisc(tuple(msg.disc_center_m), msg.disc_radius_m, tuple(msg.disc_obstacles))  # type: ignore[arg-type]
    belief = Belief(msg.version, disc, bilinear(env.channel.grid.axis_m, lambda: model.maps_db[0]), model,
                    _unaddressed(msg))  # fmt: skip
    cache[key] = belief
    return belief


def _unaddressed(msg: MapEstimate) -> MapEstimate:
    import msgspec

    return msg if msg.robot is None else msgspec.structs.replace(msg, robot=None, sender=BASE)


def map_from_message(env: Environment, msg: MapEstimate) -> LearnedMap:
    """The prediction a map message describes (its nugget per sample: τ²/count)."""
    return LearnedMap(
        env.channel.params,
        PathLossFit(msg.gamma0_db, msg.path_loss_exponent, tuple(msg.attenuation_db)),
        Covariance(msg.sill_db2, msg.decorrelation_m, msg.nugget_db2),
        np.asarray(msg.samples_m, dtype=float).reshape(-1, 2),
        np.asarray(msg.residual_db, dtype=float),
        np.asarray(msg.counts, dtype=float),
    )


def holds(disc: SafeDisc, position_m: tuple[float, float], radius_m: float) -> bool:
    """The robot's body lies inside the disc (every factor β_i0 of Eq. 13 positive)."""
    return math.hypot(position_m[0] - disc.center_m[0], position_m[1] - disc.center_m[1]) + radius_m < disc.radius_m


def adopt(current: Belief, received: Belief, position_m: tuple[float, float], radius_m: float) -> Belief:
    """A robot's belief after a map arrived: the newer map if its disc holds the robot, else the one it has."""
    if received.version <= current.version or not holds(received.disc, position_m, radius_m):
        return current
    return received


@dataclass
class MapLearner:
    """The base's learning state (module docstring): its samples, where it last heard each robot, its belief."""

    env: Environment
    bank: SampleBank
    belief: Belief
    known_m: dict[int, tuple[float, float]]  # robot → where the base last knew it
    heard: dict[int, int] = field(default_factory=dict)  # robot → the last step its uplink arrived
    seen: int = 0

    @classmethod
    def start(cls, env: Environment) -> MapLearner:
        from commnav_swarm.environment import survey_bank_of

        bank = survey_bank_of(env.scenario, env.channel)
        known = {j: r.position_m for j, r in enumerate(env.scenario.robots)}
        return cls(env, bank, env.belief, known, seen=bank.total)

    @cached_property
    def _threshold_db(self) -> float:
        """Below this SNR an uplink is lost: γ_t, or a noise receiver's floor."""
        return self.env.channel.receiver.floor_db(self.env.scenario.channel.base_threshold_db)

    def observe(self, k: int, arrived: dict[int, tuple[tuple[float, float], float | None]],
                moved_m: dict[int, tuple[float, float]]) -> None:  # fmt: skip
        """Take step k's uplinks: robot → (position, measured SNR). ``moved_m``: robot → the control the base sent
        it at step k − 1 (centralized), which moves the last known position of a robot whose uplink is lost now."""
        points, values = [], []
        for j, (q, snr) in sorted(arrived.items()):
            self.known_m[j] = q
            self.heard[j] = k
            if snr is not None:
                points.append(q)
                values.append(snr)
        lost = [j for j, last in sorted(self.heard.items()) if last == k - 1 and j not in arrived]
        if lost and self.env.scenario.channel.learning.censored and self.belief.learned is not None:
            where = np.array([_moved(self.known_m[j], moved_m.get(j)) for j in lost])
            mean, sd = self.belief.learned.predict(where)
            sd_total = np.sqrt(sd * sd + self.belief.learned.covariance.nugget_db2)
            points.extend(map(tuple, where))
            values.extend(learning.censored_mean_db(mean, sd_total, self._threshold_db).tolist())
        if points:
            self.bank.add(np.array(points, dtype=float), np.array(values, dtype=float))
            self.seen += len(points)

    def refit(self, k: int) -> MapEstimate | None:
        """At every ``update_every``-th step: the new map, its disc (module docstring) and its message."""
        env = self.env
        lrn = env.scenario.channel.learning
        if k == 0 or k % lrn.update_every:
            return None
        model = learning.learn(env.channel.params, self.bank, lrn.max_samples)
        safe = model.safe_mask(env.scenario.channel.base_threshold_db, lrn.confidence)
        robots = np.array([self.known_m[j] for j in range(len(env.scenario.robots))], dtype=float)
        from commnav_swarm.environment import find_disc, required_discs, ring_extremes_m

        try:
            disc = find_disc(env, safe, required_discs(env.scenario, robots, ring_extremes_m(env.target_path_m)))
        except NoSafeDiscError:
            disc = self.belief.disc  # the new map holds no disc around every robot: keep the one they are in
        msg = map_message(k, self.belief.version + 1, model, disc, self.seen)
        self.belief = learned_belief(env, msg)
        return msg


def _moved(q: tuple[float, float], u: tuple[float, float] | None) -> tuple[float, float]:
    return q if u is None else (q[0] + u[0], q[1] + u[1])
