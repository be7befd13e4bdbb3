"""The channel-proxy role: sample each packet's instantaneous SNR from the true channel, keep or drop it.

Base links (one end is the base) use K_b and γ_t; robot–robot links use K_r and γ_r. The SNR is evaluated at the
endpoints' true positions at step k (from the world's Tick), with the keyed multipath of the link (a draw of
(link, step), or a field keyed by the link evaluated at those positions and step), so the proxy process and the
simulator make the same decision for the same packet. A beacon addressed to ``all`` fans out to every other live
robot, one decision per link.

A lockstep step has two routing phases. Up: the robots' outboxes; what reaches the base goes out at once in the
base's Inbox, what reaches robots (beacons) is held. Down: the base's outbox; every live robot then gets one Inbox
with all it received in the step. Real time: each outbox is routed when it arrives and delivered at once.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import msgspec
import numpy as np

from commnav_swarm.model import comm_noise
from commnav_swarm.model.channel import ChannelModel
from commnav_swarm.protocol.keys import BASE, BROADCAST, CHANNEL, node_robot, robot_node
from commnav_swarm.protocol.messages import Addressed, Inbox, LinkBatch, LinkDecision, Measurement, Outbox, Tick
from commnav_swarm.protocol.names import ROUTE_DOWN, ROUTE_NOW, ROUTE_UP
from commnav_swarm.protocol.packets import BY_TYPE, Packet, node_code


@dataclass(frozen=True)
class Routed:
    """One routing phase: the decisions to log, the inboxes to publish now, robot packets held for later."""

    decisions: LinkBatch
    inboxes: dict[str, Inbox]
    held: dict[str, list[Addressed]] = field(default_factory=dict)
    unroutable: int = 0


def unpack(outboxes: list[Outbox]) -> list[Packet]:
    """The packets of some outboxes, in sender order (robots by index, the base last)."""
    order = sorted(outboxes, key=lambda o: (o.sender == BASE, int(o.sender) if o.sender.isdigit() else 0))
    return [Packet(o.sender, a.peer, a.msg) for o in order for a in o.packets]


def expand(packets: list[Packet], tick: Tick) -> list[Packet]:
    """Packets with broadcasts fanned out to every other live robot (in robot order)."""
    out: list[Packet] = []
    nodes: list[str] | None = None  # the live robots' node names, made once
    for p in packets:
        if p.dst == BROADCAST:
            if nodes is None:
                nodes = [robot_node(j) for j in tick.robots]
            src, msg = p.src, p.msg
            out.extend([Packet(src, node, msg) for node in nodes if node != src])
        else:
            out.append(p)
    return out


def routable(p: Packet, tick: Tick) -> bool:
    """Both ends are the base or a live robot, and they differ."""
    return _Endpoints(tick).routable(p)


class _Endpoints:
    """Which node names are the base or a live robot of a tick, each name looked up once per routing phase
    (:func:`routable` for every packet of the phase without rebuilding the live set per packet)."""

    __slots__ = ("known", "live")

    def __init__(self, tick: Tick) -> None:
        self.live = set(tick.robots)
        self.known: dict[str, bool] = {BASE: True}

    def ok(self, node: str) -> bool:
        found = self.known.get(node)
        if found is None:
            found = self.known[node] = node_robot(node) in self.live
        return found

    def routable(self, p: Packet) -> bool:
        src, dst = p.src, p.dst
        return src != dst and self.ok(src) and self.ok(dst) and (src == BASE) + (dst == BASE) <= 1


def route(packets: list[Packet], tick: Tick, channel: ChannelModel) -> list[tuple[Packet, LinkDecision]]:
    """Decide every (already expanded, routable) packet of one phase; decisions in input order."""
    positions = dict(zip(tick.robots, tick.positions_m, strict=True))
    k = tick.step
    params = channel.params
    out: list[tuple[Packet, LinkDecision] | None] = [None] * len(packets)
    base_idx: list[int] = []
    robot_idx: list[int] = []
    for i, p in enumerate(packets):
        (base_idx if p.src == BASE or p.dst == BASE else robot_idx).append(i)

    if base_idx:
        robots = [_robot_end(packets[i]) for i in base_idx]
        mean, snr = channel.base_snr_db(robots, np.array([positions[j] for j in robots]), k)
        _decide(out, packets, base_idx, k, mean, snr, params.base_threshold_db, channel)

    if robot_idx:
        pairs = [(int(packets[i].src), int(packets[i].dst)) for i in robot_idx]
        a = np.array([positions[i] for i, _ in pairs])
        b = np.array([positions[j] for _, j in pairs])
        mean, snr = channel.robot_snr_db(pairs, a, b, k)
        _decide(out, packets, robot_idx, k, mean, snr, params.robot_threshold_db, channel)
    return [d for d in out if d is not None]


def _decide(
    out: list,
    packets: list[Packet],
    rows: list[int],
    k: int,
    mean_db: np.ndarray,
    snr_db: np.ndarray,
    threshold_db: float,
    channel: ChannelModel,
) -> None:
    """The decisions on ``packets[rows]`` (SNRs in row order) into ``out[rows]``: one receiver call for the batch
    (its methods take arrays, :class:`~commnav_swarm.model.channel.ReceiverModel`) and one LinkDecision per packet."""
    receiver = channel.receiver
    floor_db = receiver.floor_db(threshold_db)
    kept = receiver.delivered(snr_db, threshold_db)
    kept = kept.tolist() if isinstance(kept, np.ndarray) and kept.shape == (len(rows),) else [bool(kept)] * len(rows)
    means = np.asarray(mean_db, dtype=float).tolist()
    snrs = np.asarray(snr_db, dtype=float).tolist()
    for i, m, s, d in zip(rows, means, snrs, kept, strict=True):
        p = packets[i]
        decision = LinkDecision(
            step=k,
            sender=CHANNEL,
            src=p.src,
            dst=p.dst,
            kind=BY_TYPE[type(p.msg)].kind,
            mean_snr_db=m,
            snr_db=s,
            threshold_db=floor_db,
            delivered=bool(d),
        )
        out[i] = (p, decision)


def process(packets: list[Packet], tick: Tick, channel: ChannelModel) -> tuple[list[tuple[Packet, LinkDecision]], int]:
    """Fan out broadcasts, drop unroutable packets, decide the rest; also how many were unroutable (an unknown or
    dead endpoint)."""
    expanded = expand(packets, tick)
    ends = _Endpoints(tick)
    known, ok_node = ends.known, ends.ok
    ok = [
        p
        for p in expanded
        if p.src != p.dst
        and (known.get(p.src) or ok_node(p.src))
        and (known.get(p.dst) or ok_node(p.dst))
        and (p.src == BASE) + (p.dst == BASE) <= 1
    ]
    return route(ok, tick, channel), len(expanded) - len(ok)


def route_up(outboxes: list[Outbox], tick: Tick, channel: ChannelModel) -> Routed:
    """The robots' outboxes of step k: the base's Inbox now, robot-bound deliveries held for the down phase."""
    decisions, unroutable = process(unpack(outboxes), tick, channel)
    to_base, held = [], {}
    for p, d in decisions:
        if d.delivered:
            item = received(p, d, channel)
            (to_base.append(item) if p.dst == BASE else held.setdefault(p.dst, []).append(item))
    k = tick.step
    inbox = Inbox(step=k, sender=CHANNEL, phase=ROUTE_UP, packets=tuple(to_base))
    return Routed(_batch(k, ROUTE_UP, decisions), {BASE: inbox}, held, unroutable)


def route_down(outboxes: list[Outbox], tick: Tick, channel: ChannelModel, held: dict[str, list[Addressed]]) -> Routed:
    """The base's outbox of step k: every live robot's Inbox with all it received in the step."""
    decisions, unroutable = process(unpack(outboxes), tick, channel)
    box = {robot_node(j): list(held.get(robot_node(j), [])) for j in tick.robots}
    for p, d in decisions:
        if d.delivered and p.dst in box:
            box[p.dst].append(received(p, d, channel))
    k = tick.step
    inboxes = {dst: Inbox(step=k, sender=CHANNEL, phase=ROUTE_DOWN, packets=tuple(items)) for dst, items in box.items()}
    return Routed(_batch(k, ROUTE_DOWN, decisions), inboxes, {}, unroutable)


def route_now(outbox: Outbox, tick: Tick, channel: ChannelModel) -> Routed:
    """Real time: one outbox routed on arrival; an Inbox for every node that received something."""
    decisions, unroutable = process(unpack([outbox]), tick, channel)
    box: dict[str, list[Addressed]] = {}
    for p, d in decisions:
        if d.delivered:
            box.setdefault(p.dst, []).append(received(p, d, channel))
    k = tick.step
    inboxes = {dst: Inbox(step=k, sender=CHANNEL, phase=ROUTE_NOW, packets=tuple(items)) for dst, items in box.items()}
    return Routed(_batch(k, ROUTE_NOW, decisions), inboxes, {}, unroutable)


def received(p: Packet, d: LinkDecision, channel: ChannelModel) -> Addressed:
    """A delivered packet as its receiver gets it: exact from a threshold receiver; from a noise receiver with its
    measurement content corrupted by the keyed draw of this link and step, and the SNR the receiver measured."""
    variance_m2 = channel.receiver.noise_variance_m2(d.snr_db)
    if variance_m2 == 0.0:  # the SNR goes with it all the same: a receiver measures it for every packet
        return Addressed(peer=p.src, msg=p.msg, snr_db=d.snr_db)
    n = comm_noise.displacement_m(channel.seed, node_code(p.src), node_code(p.dst), d.step, variance_m2)
    msg = p.msg
    if isinstance(msg, Measurement):
        msg = msgspec.structs.replace(msg, z_m=(msg.z_m[0] + float(n[0]), msg.z_m[1] + float(n[1])))
    return Addressed(peer=p.src, msg=msg, snr_db=d.snr_db)


def inbox_packets(inbox: Inbox, me: str) -> list[Packet]:
    """An Inbox as the packets a role's step takes."""
    return [Packet(a.peer, me, a.msg, a.snr_db) for a in inbox.packets]


def _batch(k: int, phase: str, decisions: list[tuple[Packet, LinkDecision]]) -> LinkBatch:
    return LinkBatch(step=k, sender=CHANNEL, phase=phase, decisions=tuple(d for _, d in decisions))


def _robot_end(p: Packet) -> int:
    node = p.dst if p.src == BASE else p.src
    robot = node_robot(node)
    assert robot is not None
    return robot
