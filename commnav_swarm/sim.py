"""The in-process simulator: the role steps of :mod:`commnav_swarm.roles` over the in-memory bus.

Every packet between robots and base goes through the channel role (tx → proxy → rx), exactly as between the Zenoh
processes; the history is assembled from what was published. Deterministic: same scenario and seed, same history.
"""

from __future__ import annotations

from commnav_swarm.bus.memory import MemoryBus
from commnav_swarm.environment import Environment
from commnav_swarm.history import History, HistoryBuilder
from commnav_swarm.keys import BASE, Keys, robot_node
from commnav_swarm.messages import Message, Tick
from commnav_swarm.packet import Packet
from commnav_swarm.roles import base, channel, robot, world
from commnav_swarm.scenario import Scenario


def run(scenario: Scenario, env: Environment | None = None) -> History:
    """Run ``scenario`` for its ``steps`` and return the full history."""
    env = env or Environment.build(scenario)
    keys = Keys()
    bus = MemoryBus()
    builder = HistoryBuilder(env)
    bus.observe(keys.everything, builder.observe)
    bus.subscribe(keys.tx_all)
    bus.subscribe(keys.rx_for(BASE))
    n = len(scenario.robots)
    for j in range(n):
        bus.subscribe(keys.rx_for(robot_node(j)))

    w = world.start(env)
    robots = {j: robot.start(env, j) for j in range(n)}
    b = base.start(env)
    for k in range(scenario.steps):
        tick = world.tick(w, env)
        bus.publish(keys.tick, tick)
        for j in tick.robots:
            robots[j], outbox = robot.sense(robots[j], tick, env)
            _send(bus, keys, outbox)
        _channel_phase(bus, keys, tick, env)
        b, estimate, downlink = base.step(b, k, _packets(bus, keys, keys.rx_for(BASE)), env)
        bus.publish(keys.estimate, estimate)
        _send(bus, keys, downlink)
        _channel_phase(bus, keys, tick, env)
        reports = {}
        for j in tick.robots:
            robots[j], reports[j] = robot.act(robots[j], tick, _packets(bus, keys, keys.rx_for(robot_node(j))), env)
            bus.publish(keys.report(j), reports[j])
        w = world.advance(w, reports, env)
    return builder.finish()


def _send(bus: MemoryBus, keys: Keys, packets: list[Packet]) -> None:
    for p in packets:
        bus.publish(keys.tx(p.src, p.dst, p.kind), p.msg)


def _packets(bus: MemoryBus, keys: Keys, pattern: str) -> list[Packet]:
    """Queued rx (or tx) messages as packets, with endpoints read from their keys."""
    out = []
    for key, msg in bus.take(pattern):
        parsed = keys.parse_packet(key)
        assert parsed is not None
        direction, a, b, kind = parsed
        src, dst = (a, b) if direction == "tx" else (b, a)
        out.append(Packet(src, dst, kind, msg))
    return out


def _channel_phase(bus: MemoryBus, keys: Keys, tick: Tick, env: Environment) -> None:
    decisions, _unroutable = channel.process(_packets(bus, keys, keys.tx_all), tick, env)
    for packet, decision in decisions:
        bus.publish(keys.link(packet.src, packet.dst), decision)
        if decision.delivered:
            msg: Message = packet.msg
            bus.publish(keys.rx(packet.dst, packet.src, packet.kind), msg)
