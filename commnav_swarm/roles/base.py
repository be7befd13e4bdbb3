"""The base-station role: fuse what arrived (information filter) and, centralized, compute every connected robot's
control with the scenario's controller (by default the time-varying navigation function over N_b[k], Eq. 16–17).

Centralized: the raw measurements that arrived are fused with R_j built from the base's own predicted estimate (plus
the link's noise σ_c² I under a noise receiver, :mod:`commnav_swarm.model.comm_noise`);
N_b[k] is the set of robots whose measurement arrived, and only they receive a control. Decentralized: the arrived
local posteriors are fused with channel filters (:mod:`commnav_swarm.model.filter`); robots steer themselves.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from commnav_swarm.control import harness
from commnav_swarm.environment import Environment
from commnav_swarm.keys import BASE, robot_node
from commnav_swarm.messages import Control, Estimate, LocalEstimate, Measurement
from commnav_swarm.model import comm_noise
from commnav_swarm.model import filter as info_filter
from commnav_swarm.model.filter import ChannelFilterFusion, InfoState
from commnav_swarm.model.sensing import noise_covariance
from commnav_swarm.packet import Packet


@dataclass(frozen=True, slots=True)
class BaseState:
    """The base's estimate after the last step: a plain IF (centralized) or channel-filter fusion."""

    estimate: InfoState
    fusion: ChannelFilterFusion | None


def start(env: Environment) -> BaseState:
    if env.scenario.mode == "decentralized":
        fusion = ChannelFilterFusion.start(env.prior, len(env.scenario.robots))
        return BaseState(env.prior, fusion)
    return BaseState(env.prior, None)


def step(s: BaseState, k: int, inbox: list[Packet], env: Environment) -> tuple[BaseState, Estimate, list[Packet]]:
    """Fuse step k's delivered uplinks; return the new state, the Estimate to publish and the downlink packets."""
    A, Q = env.target_motion.A, env.target_motion.Q_m2
    if s.fusion is not None:
        posteriors = {
            p.msg.robot: InfoState(np.asarray(p.msg.y), np.asarray(p.msg.Y))
            for p in inbox
            if isinstance(p.msg, LocalEstimate)
        }
        fusion = info_filter.fuse_channel_filters(s.fusion, k, A, Q, posteriors)
        state = BaseState(fusion.fused, fusion)
        return state, _estimate(k, fusion.fused, tuple(sorted(posteriors))), []

    packets = {p.msg.robot: p for p in inbox if isinstance(p.msg, Measurement)}
    arrived = {j: p.msg for j, p in packets.items()}
    connected = tuple(sorted(arrived))
    predicted = info_filter.predict_for_step(s.estimate, k, A, Q)
    x_pred = predicted.mean_m
    measurements = [
        (
            np.asarray(arrived[j].z_m),
            comm_noise.measurement_covariance_m2(
                noise_covariance(np.asarray(arrived[j].position_m), x_pred, env.sensing), link_noise_m2(packets[j], env)
            ),
        )
        for j in connected
    ]
    posterior = info_filter.update(predicted, measurements)
    downlink = _controls(k, posterior, arrived, env)
    return BaseState(posterior, None), _estimate(k, posterior, connected), downlink


def link_noise_m2(p: Packet, env: Environment) -> float:
    """σ_c² of a received packet's content, from the SNR the receiver measured (0 for an exact packet)."""
    return 0.0 if p.snr_db is None else env.channel.receiver.noise_variance_m2(p.snr_db)


def _controls(k: int, posterior: InfoState, arrived: dict[int, Measurement], env: Environment) -> list[Packet]:
    """u_j for every j in N_b[k] from the scenario's controller (``paper-nf``: Eq. 17 at x̂[k|k]); the base knows
    the positions of the robots whose measurement arrived, and only those."""
    if not arrived:
        return []
    connected = tuple(sorted(arrived))
    obs = harness.observe(env, k, connected, {j: m.position_m for j, m in arrived.items()}, posterior, connected)
    u = harness.plan(env, obs)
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
