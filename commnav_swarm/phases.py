"""One step of a run, written once as data: the phase table and the role table.

:data:`PHASES` lists the phases of a step in the order they run. Each row names the role that runs it, its pure step
function (an adapter over :mod:`commnav_swarm.roles`), the key family it waits for and the phase that publishes
those keys (whose role says who must have sent them), the key families it publishes, and its share of the step
period under the real-time clock.

Everything that schedules a step reads these tables: the in-process simulator (:mod:`commnav_swarm.sim`) is a loop
over :data:`PHASES`; the node process (:class:`commnav_swarm.nodes.phase_node.PhaseNode`) runs its role's rows with
a lockstep or real-time clock. The roles themselves (the processes ``commnav up`` spawns, the names ``commnav node``
accepts, the services of ``docker/compose.yaml``) are the table of :mod:`commnav_swarm.processes`, which needs no
model to be read. Adding a phase is one row of :data:`PHASES` plus its step function; adding a role is one row of
:data:`commnav_swarm.processes.ROLES` (plus its phases' rows, and the function giving its state before step 0).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import msgspec

from commnav_swarm.environment import Environment
from commnav_swarm.processes import ROLE
from commnav_swarm.protocol import events
from commnav_swarm.protocol.keys import BASE, CHANNEL, WORLD, Keys, node_robot, robot_node
from commnav_swarm.protocol.messages import Inbox, Message, NodeEvent, Outbox, RobotReport, Tick
from commnav_swarm.protocol.names import ACT, ADVANCE, FUSE, ROBOT, ROUTE_DOWN, ROUTE_UP, SENSE, TICK
from commnav_swarm.protocol.packets import Packet, outbox
from commnav_swarm.roles import base, channel, robot, world

Output = tuple[str, Message]
"""One publication of a phase: the full key and the message."""


@dataclass(slots=True)
class StepContext:
    """What a step function may read besides its role's state and its inputs (read only; not frozen because a
    frozen dataclass costs a microsecond more to build, and a step builds one per node and phase). ``env`` holds
    the run's records (:mod:`commnav_swarm.roles.records`); each step function hands its role the ones it reads."""

    env: Environment
    keys: Keys
    me: str  # the node running the phase
    step: int
    tick: Tick | None  # the step's tick (None for the phase that makes it)
    late_ok: bool = False  # the clock lets inputs be late (real time): keep and adopt the last known positions
    wall: tuple[float, float] | None = None  # real time: (wall time of the step's start [s], period [s])


StepFn = Callable[[StepContext, Any, list[Message]], tuple[Any, list[Output]]]
"""``(context, state, inputs) → (state, outputs)``: pure, deterministic, the same in-process and in a node."""
ArrivalFn = Callable[[StepContext, Message], list[Output]]
"""Real time: handle one input the moment it arrives (the proxy routes each outbox at once)."""


@dataclass(frozen=True, slots=True)
class Phase:
    """One phase of a step."""

    name: str
    role: str
    run: StepFn
    waits: str | None  # key family (a pattern of the protocol's key table) of its inputs; None: none beyond the tick
    after: str | None  # the phase that publishes those inputs (its role is who must have sent them)
    publishes: tuple[str, ...]  # key families
    share: float  # real time: the fraction of the step period at which the phase runs
    on_arrival: ArrivalFn | None = None  # real time: each input handled on arrival instead of at ``share``
    ahead: bool = False  # it runs for the next step, right after its role's row before it (see below)

    def inputs_from(self, msg: Message) -> bool:
        """Is ``msg`` (of this phase's key family) an input of this phase? An outbox names the phase that sent it;
        every other family has one publishing phase."""
        return not isinstance(msg, Outbox) or msg.phase == self.after


# --- the step functions ----------------------------------------------------------------------------------------


def _tick(ctx: StepContext, w: world.WorldState, _inputs: list[Message]) -> tuple[world.WorldState, list[Output]]:
    tick = world.tick(w, ctx.env.timeline)
    if ctx.wall is not None:
        tick = msgspec.structs.replace(tick, wall_time_s=ctx.wall[0], period_s=ctx.wall[1])
    return w, [(ctx.keys.tick, tick)]


def _adopt(ctx: StepContext, s: robot.RobotState) -> robot.RobotState:
    """The world keeps a robot whose report came late where it last knew it (real time): adopt that position."""
    assert ctx.tick is not None
    if not ctx.late_ok:
        return s
    position = dict(zip(ctx.tick.robots, ctx.tick.positions_m, strict=True))[s.robot]
    return s if position == s.position_m else dataclasses.replace(s, position_m=position)


def _sense(ctx: StepContext, s: robot.RobotState, _inputs: list[Message]) -> tuple[robot.RobotState, list[Output]]:
    """Sense step ``ctx.step``: on its own tick (the robot's first step), or — the usual case — right after acting
    on the step before, on that step's tick, which carries the target this step's sensors read; then the robot is
    where it moved itself (a late report is adopted at the next act, once the tick says where the world kept it)."""
    assert ctx.tick is not None
    ahead = ctx.tick.step < ctx.step
    if not ahead:
        s = _adopt(ctx, s)
    env = ctx.env
    s, packets = robot.sense(s, ctx.tick, env.sensing, env.geometry, ahead=ahead)
    return s, [(ctx.keys.tx(ctx.me), outbox(ctx.step, ctx.me, SENSE, packets))]


def _routed(ctx: StepContext, routed: channel.Routed) -> list[Output]:
    """Inboxes first (the receivers wait for them), then the decisions for the log, then any unroutable count."""
    out: list[Output] = [(ctx.keys.rx(dst), inbox) for dst, inbox in routed.inboxes.items()]
    out.append((ctx.keys.links, routed.decisions))
    if routed.unroutable:
        unroutable = events.Unroutable(packets=routed.unroutable)
        out.append(
            (
                ctx.keys.event(CHANNEL),
                NodeEvent.of(unroutable, sender=CHANNEL, node=CHANNEL, step=routed.decisions.step),
            )
        )
    return out


def _route_up(ctx: StepContext, _held: Any, outboxes: list[Message]) -> tuple[Any, list[Output]]:
    assert ctx.tick is not None
    up = channel.route_up(outboxes, ctx.tick, ctx.env.channel)  # type: ignore[arg-type]  # the phase's inputs are Outboxes
    return up.held, _routed(ctx, up)


def _route_down(ctx: StepContext, held: Any, outboxes: list[Message]) -> tuple[Any, list[Output]]:
    assert ctx.tick is not None
    down = channel.route_down(outboxes, ctx.tick, ctx.env.channel, held or {})  # type: ignore[arg-type]
    return {}, _routed(ctx, down)


def _route_now(ctx: StepContext, box: Message) -> list[Output]:
    assert ctx.tick is not None and isinstance(box, Outbox)
    return _routed(ctx, channel.route_now(box, ctx.tick, ctx.env.channel))


def _packets(inboxes: list[Message], me: str) -> list[Packet]:
    return [p for msg in inboxes if isinstance(msg, Inbox) for p in channel.inbox_packets(msg, me)]


def _fuse(ctx: StepContext, b: base.BaseState, inboxes: list[Message]) -> tuple[base.BaseState, list[Output]]:
    env = ctx.env
    inbox = _packets(inboxes, ctx.me)
    b, estimate, downlink = base.step(b, ctx.step, inbox, env.sensing, env.channel, env.control, env.knowledge)
    out: list[Output] = [(ctx.keys.tx(BASE), outbox(ctx.step, BASE, FUSE, downlink)), (ctx.keys.estimate, estimate)]
    if b.published is not None:  # the outbox first: the proxy waits for it
        out.append((ctx.keys.map, b.published))
    return b, out


def _act(ctx: StepContext, s: robot.RobotState, inboxes: list[Message]) -> tuple[robot.RobotState, list[Output]]:
    assert ctx.tick is not None
    env = ctx.env
    s = _adopt(ctx, s)
    s, report = robot.act(s, ctx.tick, _packets(inboxes, ctx.me), env.control, env.geometry, env.knowledge)
    return s, [(ctx.keys.report(s.robot), report)]


def _advance(ctx: StepContext, w: world.WorldState, reports: list[Message]) -> tuple[world.WorldState, list[Output]]:
    by_robot = {r.robot: r for r in reports if isinstance(r, RobotReport)}
    return world.advance(w, by_robot, ctx.env.timeline, keep_missing=ctx.late_ok), []


# --- the tables ------------------------------------------------------------------------------------------------

PHASES: tuple[Phase, ...] = (
    Phase(TICK, WORLD, _tick, None, None, ("tick",), 0.0),
    Phase(ROUTE_UP, CHANNEL, _route_up, "tx/<src>", SENSE, ("rx/<dst>", "links"), 1.0, _route_now),
    Phase(FUSE, BASE, _fuse, "rx/<dst>", ROUTE_UP, ("tx/<src>", "estimate", "map"), 0.3),
    Phase(ROUTE_DOWN, CHANNEL, _route_down, "tx/<src>", FUSE, ("rx/<dst>", "links"), 1.0, _route_now),
    Phase(ACT, ROBOT, _act, "rx/<dst>", ROUTE_DOWN, ("report/<robot>",), 0.55),
    Phase(SENSE, ROBOT, _sense, None, None, ("tx/<src>",), 0.55, ahead=True),
    Phase(ADVANCE, WORLD, _advance, "report/<robot>", ACT, (), 1.0),
)  # fmt: skip
"""The phases of a step, in the order they run: name, role, step function, inputs (key family, publishing phase),
outputs, real-time share of the period, (real time) what is done with each input on arrival instead, and whether
it runs ahead.

The shares give each burst of a real-time step its window: the proxy routes the uplinks held for the tick before
the base fuses at 0.3, the base's downlink is routed before the robots act at 0.55, and the robots — all of them
at once, the largest burst — act, report and send their next outboxes before the world advances at 1.0.

A row that runs **ahead** waits for nothing and runs for step k+1, in the same wake-up as its role's row before it
in step k, with step k's tick (which carries what it needs of step k+1: the target x[k+1], ``Tick.next_target_m``),
and never after the last step; a node's first step — tick 0, or the step a restarted robot is readmitted at — runs
it for that step first, on that step's tick (the prologue). So a robot acts on step k's inbox, reports, and senses
step k+1 and sends its outbox at once: it wakes once per step, on its inbox, and finds the next tick already there
when the next inbox comes (the proxy routed with it). Its outbox of step k+1 reaches the proxy before tick k+1;
the proxy files it under step k+1 (lockstep) or holds it until that tick arrives (real time)."""

PHASE = {p.name: p for p in PHASES}


def phases_of(role: str) -> tuple[Phase, ...]:
    """The rows of ``role``, in step order."""
    return tuple(p for p in PHASES if p.role == role)


def runs_for(phase: Phase, step: int, steps: int) -> int | None:
    """The step that ``phase``, run in step ``step`` of a run of ``steps``, is for (None: it does not run then):
    the step itself, or the next one for a row that runs ahead (none after the last step)."""
    if not phase.ahead:
        return step
    return step + 1 if step + 1 < steps else None


def phase_of(name: str) -> Phase:
    return PHASE[name]


def start_robot(env: Environment, me: str) -> robot.RobotState:
    """A robot's state before step 0 (its node name is its index)."""
    j = node_robot(me)
    assert j is not None
    return robot.start(env.geometry, env.sensing, j)


def start_world(env: Environment, _me: str) -> world.WorldState:
    return world.start(env.geometry, env.timeline)


def start_base(env: Environment, _me: str) -> base.BaseState:
    return base.start(env.sensing, env.knowledge, env.geometry)


def start_channel(_env: Environment, _me: str) -> dict[str, Any]:
    return {}  # what the up phase holds for the down phase


def senders(phase: Phase, robots: Iterable[int]) -> set[str]:
    """Who must have sent the inputs of ``phase`` in a step whose roster is ``robots``: the nodes of the role that
    runs the phase they come from (a role of one node per robot: those of the roster)."""
    assert phase.after is not None
    source = ROLE[PHASE[phase.after].role]
    return {robot_node(j) for j in robots} if source.per_robot else {source.name}


def wait_factor(role: str) -> float:
    """Lockstep: how many phase timeouts a node of ``role`` waits — its rank among the roles that wait for inputs,
    in the order their first such phase runs — so that a node downstream of a silent one gives up after the node
    upstream of it did, and only the silent node is dropped (channel 1, base 2, robots 3, world 4)."""
    waiting = list(dict.fromkeys(p.role for p in PHASES if p.waits is not None))
    return float(waiting.index(role) + 1) if role in waiting else 1.0
