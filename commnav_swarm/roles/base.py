"""The base-station role: fuse what arrived (information filter) and, centralized, compute every connected robot's
control with the scenario's controller (by default the time-varying navigation function over N_b[k], Eq. 16–17).

Centralized: the raw measurements that arrived are fused with R_j built from the base's own predicted estimate (plus
the link's noise σ_c² I under a noise receiver, :mod:`commnav_swarm.model.comm_noise`);
N_b[k] is the set of robots whose measurement arrived, and only they receive a control. Decentralized: the arrived
local posteriors are fused with channel filters (:mod:`commnav_swarm.model.filter`); robots steer themselves.

Learned knowledge (:mod:`commnav_swarm.belief`): the base also learns its map from the uplinks (their positions and
measured SNR) and the lost ones, refits every ``channel.learning.update_every`` steps — before it plans that step —
and sends the new map to every robot with the step's downlink; ``published`` is the map to put on the ``map`` key.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import msgspec
import numpy as np

from commnav_swarm.belief import Knowledge, MapLearner
from commnav_swarm.control import harness
from commnav_swarm.map_belief import Belief
from commnav_swarm.model import comm_noise
from commnav_swarm.model import filter as info_filter
from commnav_swarm.model.channel import ChannelModel
from commnav_swarm.model.filter import ChannelFilterFusion, InfoState
from commnav_swarm.model.sensing import noise_covariance
from commnav_swarm.protocol.keys import BASE, robot_node
from commnav_swarm.protocol.messages import Control, Estimate, LocalEstimate, MapEstimate, Measurement
from commnav_swarm.protocol.packets import Packet
from commnav_swarm.roles import records
from commnav_swarm.roles.records import Geometry, Sensing


@dataclass(frozen=True, slots=True)
class BaseState:
    """The base's estimate after the last step: a plain IF (centralized) or channel-filter fusion; with learned
    knowledge its learner (an immutable value: a step returns the state with the new one), the controls it sent
    last step and the map it published this step (None: none)."""

    estimate: InfoState
    fusion: ChannelFilterFusion | None
    learner: MapLearner | None = None
    sent_m: dict[int, tuple[float, float]] = field(default_factory=dict)
    published: MapEstimate | None = None


def start(sensing: Sensing, knowledge: Knowledge, geometry: Geometry) -> BaseState:
    """The base before step 0: the common prior; decentralized, a channel filter per robot; learned knowledge,
    the learner holding the site survey."""
    learner = MapLearner.start(knowledge) if knowledge.survey is not None else None
    fusion = None
    if sensing.mode == "decentralized":
        fusion = ChannelFilterFusion.start(sensing.prior, geometry.robots)
    return BaseState(sensing.prior, fusion, learner)


def belief_of(s: BaseState, knowledge: Knowledge) -> Belief:
    """The map and disc the base plans with."""
    return knowledge.belief if s.learner is None else s.learner.belief


def _learn(
    s: BaseState, k: int, inbox: list[Packet], robots: int
) -> tuple[MapLearner | None, MapEstimate | None, list[Packet]]:
    """Feed step k's uplinks to the learner: the new learner; at a refit step, the new map and its copies for every
    robot."""
    if s.learner is None:
        return None, None, []
    arrived = {
        p.msg.robot: (p.msg.position_m, p.snr_db) for p in inbox if isinstance(p.msg, Measurement | LocalEstimate)
    }
    learner, msg = s.learner.observe(k, arrived, s.sent_m).refit(k)
    if msg is None:  # the map of the start goes on the map key with step 0 (every node built it already)
        return learner, (learner.belief.message if k == 0 else None), []
    copies = [Packet(BASE, robot_node(j), msgspec.structs.replace(msg, robot=j)) for j in range(robots)]
    return learner, msg, copies


def step(
    s: BaseState,
    k: int,
    inbox: list[Packet],
    sensing: Sensing,
    channel: ChannelModel,
    control: records.Control,
    knowledge: Knowledge,
) -> tuple[BaseState, Estimate, list[Packet]]:
    """Fuse step k's delivered uplinks; return the new state (with the learner's new value), the Estimate to
    publish and the downlink packets."""
    A, Q = sensing.A, sensing.Q_m2
    learner, published, maps = _learn(s, k, inbox, control.frame.robots)
    if s.fusion is not None:
        posteriors = {
            p.msg.robot: InfoState(np.asarray(p.msg.y), np.asarray(p.msg.Y))
            for p in inbox
            if isinstance(p.msg, LocalEstimate)
        }
        fusion = info_filter.fuse_channel_filters(s.fusion, k, A, Q, posteriors)
        state = BaseState(fusion.fused, fusion, learner, {}, published)
        return state, _estimate(k, fusion.fused, tuple(sorted(posteriors))), maps

    packets = {p.msg.robot: p for p in inbox if isinstance(p.msg, Measurement)}
    arrived = {j: p.msg for j, p in packets.items()}
    connected = tuple(sorted(arrived))
    predicted = info_filter.predict_for_step(s.estimate, k, A, Q)
    x_pred = predicted.mean_m
    measurements = [
        (
            np.asarray(arrived[j].z_m),
            comm_noise.measurement_covariance_m2(
                noise_covariance(arrived[j].position_m, x_pred, sensing.params),
                link_noise_m2(packets[j], channel),
            ),
        )
        for j in connected
    ]
    posterior = info_filter.update(predicted, measurements)
    belief = knowledge.belief if learner is None else learner.belief
    downlink = _controls(k, posterior, arrived, control, belief)
    sent = {p.msg.robot: p.msg.u_m for p in downlink} if learner is not None else {}
    state = BaseState(posterior, None, learner, sent, published)
    return state, _estimate(k, posterior, connected), downlink + maps


def link_noise_m2(p: Packet, channel: ChannelModel) -> float:
    """σ_c² of a received packet's content, from the SNR the receiver measured (0 for an exact packet)."""
    return 0.0 if p.snr_db is None else channel.receiver.noise_variance_m2(p.snr_db)


def _controls(
    k: int, posterior: InfoState, arrived: dict[int, Measurement], control: records.Control, belief: Belief
) -> list[Packet]:
    """u_j for every j in N_b[k] from the scenario's controller (``paper-nf``: Eq. 17 at x̂[k|k]); the base knows
    the positions of the robots whose measurement arrived, and only those."""
    if not arrived:
        return []
    connected = tuple(sorted(arrived))
    positions = {j: m.position_m for j, m in arrived.items()}
    obs = harness.observe(control.frame, k, connected, positions, posterior, connected, belief=belief)
    u = harness.plan(control.controller, obs, control.shield, control.name)
    if u is None:  # the controller chose not to control this step: the robots search
        return []
    return [
        Packet(BASE, robot_node(j), Control(step=k, sender=BASE, robot=j, u_m=(float(uj[0]), float(uj[1]))))
        for j, uj in zip(connected, u, strict=True)
    ]


def _estimate(k: int, s: InfoState, connected: tuple[int, ...]) -> Estimate:
    x = s.mean_m
    P = s.cov_m2
    return Estimate(
        step=k,
        sender=BASE,
        estimate_m=(float(x[0]), float(x[1])),
        covariance_m2=((float(P[0, 0]), float(P[0, 1])), (float(P[1, 0]), float(P[1, 1]))),
        connected=connected,
    )
