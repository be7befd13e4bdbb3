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
from commnav_swarm.keys import WORLD, Keys, robot_node
from commnav_swarm.messages import Tick, encode
from commnav_swarm.phases import PHASES, StepContext
from commnav_swarm.processes import ROLE, ROLES
from commnav_swarm.protocol import keyspace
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
    inlet: dict[tuple[str, str], str] = {}  # (phase, node) → the pattern its inputs are queued on
    for phase in PHASES:
        if phase.waits is not None:
            for node in ROLE[phase.role].nodes(n):
                inlet[(phase.name, node)] = f"{keys.prefix}/{keyspace.reading(phase.waits, phase.role, node)}"
                bus.subscribe(inlet[(phase.name, node)])
    state: dict[str, Any] = {
        node: role.initial()(env, node) for role in ROLES if role.start is not None for node in role.nodes(n)
    }
    plan = [(phase, ROLE[phase.role].per_robot) for phase in PHASES]
    for k in range(scenario.steps):
        tick: Tick | None = None
        for phase, per_robot in plan:
            nodes = [robot_node(j) for j in tick.robots] if per_robot and tick is not None else [phase.role]
            for node in nodes:
                inputs = [] if phase.waits is None else [msg for _, msg in bus.take(inlet[(phase.name, node)])]
                state[node], outputs = phase.run(StepContext(env, keys, node, k, tick), state[node], inputs)
                for key, msg in outputs:
                    bus.publish(key, msg)
                    if isinstance(msg, Tick):
                        tick = msg
    bus.publish(keys.event(WORLD), world.run_complete(env))  # as the world process does: the run ends at K·dt
    return builder.finish()
