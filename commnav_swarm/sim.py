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
from commnav_swarm.phases import PHASES, StepContext, runs_for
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
    the tick's roster), each taking the inputs queued for it and publishing its outputs; a row that runs ahead runs
    for the next step (none after the last), and for step 0 also right after tick 0 (every node's first step).

    Everything a phase needs that does not change from step to step is looked up once, before the first step: per
    phase its step function, and per node its contexts (one for the step, one for the next step, which the rows
    that run ahead are for), the key of its inputs (None: none) and its slot in the states; the loop then only
    moves the contexts on, takes inputs and publishes outputs."""
    n, steps = len(scenario.robots), scenario.steps
    nodes = [node for role in ROLES if role.start is not None for node in role.nodes(n)]
    slot = {node: i for i, node in enumerate(nodes)}
    state: list[Any] = [ROLE[role_of(node)].initial()(env, node) for node in nodes]
    now = [StepContext(env, keys, node, 0, None) for node in nodes]  # one per node, moved on every step
    ahead = [StepContext(env, keys, node, 1, None) for node in nodes]  # … for the step after it
    contexts = now + ahead
    inlets: list[dict[str, str | None]] = []  # per phase: node → the key of its inputs (None: none)
    for phase in PHASES:
        inlets.append({})
        for node in ROLE[phase.role].nodes(n):
            inlet = None
            if phase.waits is not None:
                inlet = f"{keys.prefix}/{keyspace.reading(phase.waits, phase.role, node)}"
                bus.subscribe(inlet)
            inlets[-1][node] = inlet
    plan = [(phase.run, "tick" in phase.publishes, phase.ahead) for phase in PHASES]
    rosters: dict[tuple[tuple[int, ...], bool], list[tuple]] = {}  # (robots, first step) → per phase its runs

    def runs_of(robots: tuple[int, ...], first: bool = False) -> list[tuple]:
        """Per phase, its runs (a node's slot, context and inputs' key) in a step whose roster is ``robots`` (a
        roster changes only when a robot leaves); ``first``: of the prologue, the rows that run ahead for the step
        itself (the others have none)."""
        if (robots, first) not in rosters:
            per_phase = []
            for p, phase in enumerate(PHASES):
                role = ROLE[phase.role]
                names = [robot_node(j) for j in robots] if role.per_robot else [role.name]
                of = ahead if phase.ahead and not first else now
                runs = tuple((slot[m], of[slot[m]], inlets[p][m]) for m in names)
                per_phase.append(runs if phase.ahead or not first else ())
            rosters[(robots, first)] = per_phase
        return rosters[(robots, first)]

    def run_all(p: int, runs: tuple) -> list:
        run, outputs = plan[p][0], []
        for i, ctx, inlet in runs:
            state[i], outputs = run(ctx, state[i], [msg for _, msg in take(inlet)] if inlet else [])
            for key, msg in outputs:
                publish(key, msg)
        return outputs

    take, publish = bus.take, bus.publish
    before_tick = runs_of(())  # before the tick: only the phases of one node have runs
    for k in range(steps):
        for ctx in now:
            ctx.step, ctx.tick = k, None
        for ctx in ahead:
            ctx.step, ctx.tick = k + 1, None
        active = before_tick
        for p, (_, opens, is_ahead) in enumerate(plan):
            if is_ahead and runs_for(PHASES[p], k, steps) is None:  # nothing is sensed after the last step
                continue
            outputs = run_all(p, active[p])
            if opens:  # the phase that publishes the tick opens the step: its roster runs the robots' phases
                tick = next(msg for _, msg in outputs if isinstance(msg, Tick))
                active = rosters.get((tick.robots, False)) or runs_of(tick.robots)
                for ctx in contexts:
                    ctx.tick = tick
                if k == 0:  # every node's first step: the rows that run ahead run for it first, on its tick
                    for q, runs in enumerate(runs_of(tick.robots, first=True)):
                        run_all(q, runs)
    bus.publish(keys.event(WORLD), world.run_complete(env.timeline))  # as the world process does: the run ends at K·dt
    return builder.finish()
