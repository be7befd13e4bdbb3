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
from commnav_swarm.protocol.keys import WORLD, Keys, node_robot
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
    the tick's roster), each taking the inputs queued for it and publishing its outputs.

    Everything a phase needs that does not change from step to step is looked up once, before the first step: per
    phase its step function, and per node its context, the key of its inputs (None: none) and its slot in the
    states; the loop then only moves the contexts on, takes inputs and publishes outputs."""
    n = len(scenario.robots)
    nodes = [node for role in ROLES if role.start is not None for node in role.nodes(n)]
    slot = {node: i for i, node in enumerate(nodes)}
    state: list[Any] = [ROLE[role_of(node)].initial()(env, node) for node in nodes]
    contexts = [StepContext(env, keys, node, 0, None) for node in nodes]  # one per node, moved on every step
    plan = []  # per phase: its step function and whether it opens the step
    fixed: list[tuple] = []  # per phase of one node: its run (the node's slot, context and inputs' key); else ()
    per_robot: dict[int, dict[int, tuple]] = {}  # per phase of the robots: robot → its run
    for p, phase in enumerate(PHASES):
        role = ROLE[phase.role]
        runs = {}
        for node in role.nodes(n):
            inlet = None
            if phase.waits is not None:
                inlet = f"{keys.prefix}/{keyspace.reading(phase.waits, phase.role, node)}"
                bus.subscribe(inlet)
            runs[node] = (slot[node], contexts[slot[node]], inlet)
        plan.append((phase.run, "tick" in phase.publishes))
        fixed.append(() if role.per_robot else tuple(runs.values()))
        if role.per_robot:
            per_robot[p] = {node_robot(node): run for node, run in runs.items()}
    rosters: dict[tuple[int, ...], list[tuple]] = {}  # a tick's robots → per phase the runs of that step

    def runs_of(robots: tuple[int, ...]) -> list[tuple]:
        """Per phase, the runs of a step whose roster is ``robots`` (a roster changes only when a robot leaves)."""
        if robots not in rosters:
            rosters[robots] = [
                tuple(per_robot[p][j] for j in robots) if p in per_robot else f for p, f in enumerate(fixed)
            ]
        return rosters[robots]

    take, publish = bus.take, bus.publish
    for k in range(scenario.steps):
        for ctx in contexts:
            ctx.step, ctx.tick = k, None
        active = fixed  # before the tick: only the phases of one node have runs
        for p, (run, opens) in enumerate(plan):
            for i, ctx, inlet in active[p]:
                state[i], outputs = run(ctx, state[i], [msg for _, msg in take(inlet)] if inlet else [])
                for key, msg in outputs:
                    publish(key, msg)
            if opens:  # the phase that publishes the tick opens the step: its roster runs the robots' phases
                tick = next(msg for _, msg in outputs if isinstance(msg, Tick))
                active = rosters.get(tick.robots) or runs_of(tick.robots)
                for ctx in contexts:
                    ctx.tick = tick
    bus.publish(keys.event(WORLD), world.run_complete(env.timeline))  # as the world process does: the run ends at K·dt
    return builder.finish()
