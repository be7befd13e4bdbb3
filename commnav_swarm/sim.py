"""The in-process simulator: the phase table (:mod:`commnav_swarm.phases`) run over the in-memory bus.

Every packet between robots and base goes through the channel role (an Outbox on ``tx/<src>`` → the proxy's
decisions → an Inbox on ``rx/<dst>``), exactly as between the Zenoh processes, and the history is assembled from
what was published. Deterministic: same scenario and seed, same history.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from commnav_swarm.bus.memory import MemoryBus
from commnav_swarm.environment import Environment
from commnav_swarm.history import History, HistoryBuilder
from commnav_swarm.phases import PHASES, StepContext
from commnav_swarm.processes import ROLE, ROLES
from commnav_swarm.protocol import keyspace
from commnav_swarm.protocol.keys import WORLD, Keys, robot_node
from commnav_swarm.protocol.messages import Tick, encode
from commnav_swarm.protocol.names import role_of
from commnav_swarm.roles import world
from commnav_swarm.scenario import Scenario


def run(scenario: Scenario, env: Environment | None = None, record: Path | None = None) -> History:
    """Run ``scenario`` for its ``steps`` and return the full history; ``record`` also writes every message to an
    MCAP file exactly as the Zenoh recorder would (same channels, schemas and scene)."""
    env = env or Environment.build(scenario)
    keys = Keys()
    bus = MemoryBus()
    builder = HistoryBuilder(env)
    bus.observe(keys.everything, builder.observe)
    log = None
    if record is not None:
        from commnav_swarm.recording.mcap_log import McapLog

        log = McapLog(record, keys, env, clock="inprocess")
        bus.observe(keys.everything, lambda key, msg: log.write(key, encode(msg)))
    try:
        return _run(scenario, env, keys, bus, builder)
    finally:
        if log is not None:
            log.close()


def _run(scenario: Scenario, env: Environment, keys: Keys, bus: MemoryBus, builder: HistoryBuilder) -> History:
    """The step as the phase table writes it: every phase in order, run by every node of its role (the robots of
    the tick's roster), each taking the inputs queued for it and publishing its outputs."""
    n = len(scenario.robots)
    nodes = [node for role in ROLES if role.start is not None for node in role.nodes(n)]
    state: dict[str, Any] = {node: ROLE[role_of(node)].initial()(env, node) for node in nodes}
    context = {node: StepContext(env, keys, node, 0, None) for node in nodes}  # one per node, moved on every step
    plan = []  # per phase: the row, whether it runs per robot, the pattern of each node's inputs, whether it ticks
    for phase in PHASES:
        inlet = {}
        if phase.waits is not None:
            for node in ROLE[phase.role].nodes(n):
                inlet[node] = f"{keys.prefix}/{keyspace.reading(phase.waits, phase.role, node)}"
                bus.subscribe(inlet[node])
        plan.append((phase, ROLE[phase.role].per_robot, inlet, "tick" in phase.publishes))
    for k in range(scenario.steps):
        for ctx in context.values():
            ctx.step, ctx.tick = k, None
        robots: list[str] = []
        for phase, per_robot, inlet, opens in plan:
            for node in robots if per_robot else (phase.role,):
                inputs = [msg for _, msg in bus.take(inlet[node])] if inlet else []
                state[node], outputs = phase.run(context[node], state[node], inputs)
                for key, msg in outputs:
                    bus.publish(key, msg)
            if opens:  # the phase that publishes the tick opens the step: its roster runs the robots' phases
                tick = next(msg for _, msg in outputs if isinstance(msg, Tick))
                robots = [robot_node(j) for j in tick.robots]
                for ctx in context.values():
                    ctx.tick = tick
    bus.publish(keys.event(WORLD), world.run_complete(env.timeline))  # as the world process does: the run ends at K·dt
    return builder.finish()
