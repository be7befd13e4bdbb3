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

import dataclasses
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import msgspec
import numpy as np

from commnav_swarm.map_belief import Belief, bilinear, map_message
from commnav_swarm.model import learning
from commnav_swarm.model.channel import ChannelParams
from commnav_swarm.model.learning import Covariance, LearnedMap, PathLossFit, SampleBank
from commnav_swarm.model.workspace import NoSafeDiscError, SafeDisc
from commnav_swarm.protocol.keys import BASE
from commnav_swarm.protocol.messages import MapEstimate
from commnav_swarm.scenario import Learning

Point = tuple[float, float]


@dataclass(frozen=True, slots=True)
class Knowledge:
    """The belief record of a run: what every node believes about its links to the base at the start, and what
    the base's learner needs to refit it (learned knowledge), built once from the scenario by
    :class:`~commnav_swarm.environment.Environment`.

    ``find_disc(safe, robots_m)``: the largest disc in the believed-safe cells ``safe`` holding every robot at
    ``robots_m`` (N, 2) and the sweet-spot ring, else every robot and the target's path; raises NoSafeDiscError
    (the search of :meth:`Environment.build <commnav_swarm.environment.Environment.build>`, for a refit).
    ``memo``: the beliefs map messages gave, (version, step) → Belief, so a process builds each learned map once
    (the base and every robot of an in-process run share them); a cache of a pure function, it never changes what
    :func:`learned_belief` returns.
    """

    belief: Belief
    params: ChannelParams  # the channel's: the geometry a learned map is predicted over
    axis_m: np.ndarray  # the map grid's cell centres along each axis
    learning: Learning  # the scenario's channel.learning table
    threshold_db: float  # γ_t, the base link's planning threshold
    floor_db: float  # below this SNR an uplink is lost: γ_t, or a noise receiver's floor
    robot_starts_m: tuple[Point, ...]
    survey: SampleBank | None  # learned knowledge: the site survey's samples (never changed: a learner copies them)
    find_disc: Callable[[np.ndarray, np.ndarray], SafeDisc]
    memo: dict[tuple[int, int], Belief] = field(default_factory=dict)

    @property
    def disc(self) -> SafeDisc:
        """The safe disc every node starts with."""
        return self.belief.disc


def learned_belief(knowledge: Knowledge, msg: MapEstimate) -> Belief:
    """The belief a map message gives, built once per process and message content (:attr:`Knowledge.memo`)."""
    key = (msg.version, msg.step)
    found = knowledge.memo.get(key)
    if found is not None and found.message == _unaddressed(msg):
        return found
    model = map_from_message(knowledge.params, msg)
    disc = SafeDisc(tuple(msg.disc_center_m), msg.disc_radius_m, tuple(msg.disc_obstacles))  # type: ignore[arg-type]
    belief = Belief(msg.version, disc, bilinear(knowledge.axis_m, lambda: model.maps_db[0]), model,
                    _unaddressed(msg))  # fmt: skip
    knowledge.memo[key] = belief
    return belief


def _unaddressed(msg: MapEstimate) -> MapEstimate:
    return msg if msg.robot is None else msgspec.structs.replace(msg, robot=None, sender=BASE)


def map_from_message(params: ChannelParams, msg: MapEstimate) -> LearnedMap:
    """The prediction a map message describes over the channel of ``params`` (its nugget per sample: τ²/count)."""
    return LearnedMap(
        params,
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


@dataclass(frozen=True, slots=True)
class MapLearner:
    """The base's learning state (module docstring): its samples, where it last heard each robot, its belief.

    Immutable: :meth:`observe` and :meth:`refit` return a new learner, so a step that returns a new
    :class:`~commnav_swarm.roles.base.BaseState` leaves the old state (and its learner) as it was. The cost is
    copy-on-write: an observation copies the sample bank's cell table (one dict entry per occupied map cell, the
    cells' sums themselves are shared) and the two per-robot tables; a refit copies nothing.
    """

    knowledge: Knowledge
    bank: SampleBank
    belief: Belief
    known_m: Mapping[int, Point]  # robot → where the base last knew it (never changed: observe copies it)
    heard: Mapping[int, int] = field(default_factory=dict)  # robot → the last step its uplink arrived (likewise)
    seen: int = 0

    @classmethod
    def start(cls, knowledge: Knowledge) -> MapLearner:
        """The learner before step 0: the site survey's samples, every robot where it starts, the start belief."""
        assert knowledge.survey is not None, "a learner needs the site survey of learned knowledge"
        bank = knowledge.survey
        return cls(knowledge, bank, knowledge.belief, dict(enumerate(knowledge.robot_starts_m)), {}, bank.total)

    def observe(
        self, k: int, arrived: dict[int, tuple[Point, float | None]], moved_m: Mapping[int, Point]
    ) -> MapLearner:
        """The learner after step k's uplinks: robot → (position, measured SNR). ``moved_m``: robot → the control
        the base sent it at step k − 1 (centralized), which moves the last known position of a robot whose uplink
        is lost now."""
        known, heard = {**self.known_m}, {**self.heard}
        points, values = [], []
        for j, (q, snr) in sorted(arrived.items()):
            known[j] = q
            heard[j] = k
            if snr is not None:
                points.append(q)
                values.append(snr)
        lost = [j for j, last in sorted(heard.items()) if last == k - 1 and j not in arrived]
        learned = self.belief.learned
        if lost and self.knowledge.learning.censored and learned is not None:
            where = np.array([_moved(known[j], moved_m.get(j)) for j in lost])
            mean, sd = learned.predict(where)
            sd_total = np.sqrt(sd * sd + learned.covariance.nugget_db2)
            points.extend(map(tuple, where))
            values.extend(learning.censored_mean_db(mean, sd_total, self.knowledge.floor_db).tolist())
        bank, seen = self.bank, self.seen
        if points:
            bank = bank.added(np.array(points, dtype=float), np.array(values, dtype=float))
            seen += len(points)
        return MapLearner(self.knowledge, bank, self.belief, known, heard, seen)

    def refit(self, k: int) -> tuple[MapLearner, MapEstimate | None]:
        """At every ``update_every``-th step: the learner with the new map, its disc (module docstring), and the
        map's message; at any other step this learner and None."""
        kn = self.knowledge
        lrn = kn.learning
        if k == 0 or k % lrn.update_every:
            return self, None
        model = learning.learn(kn.params, self.bank, lrn.max_samples)
        safe = model.safe_mask(kn.threshold_db, lrn.confidence)
        robots = np.array([self.known_m[j] for j in range(len(kn.robot_starts_m))], dtype=float)
        try:
            disc = kn.find_disc(safe, robots)
        except NoSafeDiscError:
            disc = self.belief.disc  # the new map holds no disc around every robot: keep the one they are in
        msg = map_message(k, self.belief.version + 1, model, disc, self.seen)
        return dataclasses.replace(self, belief=learned_belief(kn, msg)), msg


def _moved(q: tuple[float, float], u: tuple[float, float] | None) -> tuple[float, float]:
    return q if u is None else (q[0] + u[0], q[1] + u[1])
