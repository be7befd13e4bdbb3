"""The node process of every role that has phases (world, channel, base, robots): its rows of the phase table, run
with a clock (:mod:`commnav_swarm.nodes.clocks`: lockstep or real time).

Each step the node runs its role's phases (:func:`commnav_swarm.phases.phases_of`) in order. Before a phase it asks
its clock whether the phase may run; an input (``tx/*``, ``rx/<me>``, ``report/*``) is filed under the phase that
reads it (by its key family and, for an outbox, the phase that sent it) and the step it belongs to, or handled at
once, or counted late, as the clock says; the phase's pure step function gets those inputs and its outputs are
published. A robot runs a step only when the tick's roster lists it; a robot without ``--id`` claims one first.

The world opens each step (its phase publishes the tick); what it does besides — hand out robot ids, keep the
roster, drop silent robots and readmit restarted ones, report the real-time clock's timing — is its
:class:`~commnav_swarm.nodes.roster.Roster`, which this node consults at the same points of every step.

Subscribes and publishes what the protocol table lists for the role (:func:`keyspace.subscriptions`).
"""

from __future__ import annotations

import functools
import json
import time
import uuid
from collections.abc import Callable
from typing import Any

from commnav_swarm.control.registry import ControllerError
from commnav_swarm.errors import UsageError
from commnav_swarm.nodes.clocks import clock_of
from commnav_swarm.nodes.common import SETTLE_S, TICK, TICK_WINDOW
from commnav_swarm.nodes.health import PERIOD_S as HEARTBEAT_PERIOD_S
from commnav_swarm.nodes.roster import Roster
from commnav_swarm.nodes.runtime import Inbound, Liveness, NodeRuntime, Stopped
from commnav_swarm.options import NodeOptions
from commnav_swarm.phases import PHASE, Phase, StepContext, phases_of, runs_for, senders, wait_factor
from commnav_swarm.processes import ROLE, Role
from commnav_swarm.protocol import events, keyspace
from commnav_swarm.protocol.keys import WORLD, node_robot, robot_node
from commnav_swarm.protocol.messages import Message, Outbox, Tick
from commnav_swarm.protocol.names import role_of

DROPPED_EXIT = 3
"""A robot that the world dropped from the roster (silent too long) leaves with this code."""


class ClaimFailed(RuntimeError):
    """A robot without ``--id`` got no id from the world."""


# --- the node --------------------------------------------------------------------------------------------------


class PhaseNode:
    """One node of a role with phases: the ticks of the current step and the next few, the inputs of each phase,
    the role's state, the clock; waits are bounded by a condition or a deadline."""

    def __init__(self, opts: NodeOptions, role: Role) -> None:
        self.opts = opts
        self.role = role
        self.scn, self.env = opts.prepare()
        robots = len(self.scn.robots)
        name = role.name
        if role.per_robot:
            if opts.robot_id is not None and not 0 <= opts.robot_id < robots:  # before waiting for any router
                raise UsageError(f"--id {opts.robot_id}: the scenario has robots 0..{robots - 1} (--robots)")
            name = "unclaimed" if opts.robot_id is None else robot_node(opts.robot_id)
        self.rt = NodeRuntime(role.name, name, opts.keys, opts.zenoh, robots)
        self.clock = clock_of(opts, self.scn.dt_s)
        self.phases = phases_of(role.name)
        self.source = any(TICK in p.publishes for p in self.phases)  # this role opens each step (the world)
        self.state: Any = None
        self.ticks: dict[int, Tick] = {}
        self.periods: dict[int, tuple[float, float]] = {}  # step → (wall time of its start, period) in real time
        self.step = 0
        self.finished = False
        self.seen_tick = False
        self.late: list[float] = []
        self.inputs: dict[tuple[int, str], dict[str, list[Message]]] = {}  # (step, phase) → sender → inputs
        self.early: dict[int, list[tuple[Phase, Inbound]]] = {}  # real time: inputs of a step whose tick is to come
        self.ran: set[tuple[int, str]] = set()  # (step, phase) already run
        self.gone: set[str] = set()  # nodes whose liveliness token was withdrawn (and has not come back)
        self.last_tick: Tick | None = None
        self.arrived_from: set[str] = set()  # the senders whose inputs the latest phase ran with
        self.roster = Roster(self) if self.source else None  # the node that opens each step keeps the roster

    @functools.cached_property
    def wait_s(self) -> float:
        """This role's bounded wait for a lockstep phase (worked out once: it is asked at every phase)."""
        return wait_factor(self.role.name) * self.opts.phase_timeout_s

    # --- inputs ------------------------------------------------------------------------------------------------

    def handle(self, item: Inbound | Liveness) -> None:
        if isinstance(item, Liveness):
            (self.gone.add if not item.alive else self.gone.discard)(item.node)
            if self.roster is not None:
                self.roster.on_liveness(item)
            return
        msg, key = item.msg, item.key
        if key == self.rt.keys.tick:
            if msg.step < self.step:
                self.rt.reject("stale_step", key, f"tick {msg.step} during step {self.step}")
            elif msg.step > self.step + TICK_WINDOW and self.seen_tick:  # a node (re)started mid-run joins at once
                self.rt.reject("future_step", key, f"tick {msg.step} during step {self.step}")
            else:
                self.seen_tick = True
                self.ticks[msg.step] = msg  # type: ignore[assignment]
                if msg.wall_time_s is not None and msg.period_s is not None:  # type: ignore[attr-defined]
                    self.periods[msg.step] = (msg.wall_time_s, msg.period_s)  # type: ignore[attr-defined]
                for phase, early in self.early.pop(msg.step, []):  # held until their step's tick came: now
                    self.arrive(phase, early.msg, msg)  # type: ignore[arg-type]
        elif key == self.rt.keys.event(WORLD):
            self.finished |= msg.event == events.EventKind.RUN_COMPLETE  # type: ignore[attr-defined]
        else:
            self.take_input(item)

    def phase_for(self, item: Inbound) -> Phase | None:
        """The phase of this role that reads ``item`` (None: not an input of any; a wrong outbox is rejected)."""
        spec = keyspace.spec_of(self.rt.keys.relative(item.key))
        msg = item.msg
        if isinstance(msg, Outbox) and (msg.phase not in PHASE or PHASE[msg.phase].role != role_of(msg.sender)):
            self.rt.reject("wrong_phase", item.key, f"{msg.phase} outbox from {msg.sender}")
            return None
        return next(
            (p for p in self.phases if spec is not None and p.waits == spec.pattern and p.inputs_from(msg)), None
        )

    def take_input(self, item: Inbound) -> None:
        """File an input under its phase and step, or (the clock decides) handle it now, or count it late."""
        phase = self.phase_for(item)
        if phase is None or (self.roster is not None and not self.roster.admits(item)):
            return
        msg = item.msg
        if self.clock.closed(self, phase, msg.step):
            self.clock.late(self, phase, item, msg)
        elif self.clock.on_arrival(phase):
            tick = self.ticks.get(msg.step)
            if tick is not None:
                self.arrive(phase, msg, tick)
            elif msg.step <= self.step + TICK_WINDOW:  # sent ahead of its step's tick (a robot's outbox): hold it
                self.early.setdefault(msg.step, []).append((phase, item))
            else:
                self.clock.late(self, phase, item, msg)
        elif self.step_ok(item.key, msg.step):
            box = self.inputs.setdefault((msg.step, phase.name), {})
            if msg.sender in box and self.clock.one_per_sender():
                self.rt.reject("duplicate", item.key, f"second {type(msg).__name__} from {msg.sender}")
            else:
                box.setdefault(msg.sender, []).append(msg)

    def arrive(self, phase: Phase, msg: Message, tick: Tick) -> None:
        """Handle an input of a phase with an arrival function now (real time: the proxy routes an outbox)."""
        assert phase.on_arrival is not None
        self.publish(phase.on_arrival(self.context(msg.step, tick), msg))

    def step_ok(self, key: str, step: int) -> bool:
        """Accept messages of the current or the next step; count anything older or further ahead as rejected."""
        if step < self.step:
            self.rt.reject("stale_step", key, f"step {step} < current {self.step}")
            return False
        if step > self.step + 1:
            self.rt.reject("future_step", key, f"step {step} > current {self.step} + 1")
            return False
        return True

    def senders(self, phase: Phase, step: int) -> frozenset[str]:
        """Who sends the inputs of ``phase`` in ``step``: the nodes of the tick's roster (the world: its roster now,
        which shrinks when a robot is lost while it waits)."""
        robots = self.roster.robots() if self.roster is not None else self.ticks[step].robots
        return _senders(phase.name, robots)

    def expected(self, phase: Phase, step: int) -> frozenset[str]:
        """The senders of ``phase`` less any node known to be gone. "Not gone" rather than "seen alive": the tick
        says who takes part, and this node may learn of a token after the first tick (liveliness reaches each node
        on its own schedule)."""
        return self.senders(phase, step) - self.gone

    def missing(self, phase: Phase, step: int) -> set[str]:
        return set(self.expected(phase, step)).difference(self.inputs.get((step, phase.name), ()))

    def timed_out(self, phase: Phase, step: int) -> None:
        """Lockstep: the phase gave up waiting; the world drops the silent robots, any other node records it."""
        if self.roster is not None:
            self.roster.silent(self.missing(phase, step), self.wait_s)
            return
        self.rt.event(events.PhaseTimeout(waiting_for=f"{phase.name} at step {step}"), step=self.step)

    # --- waiting -----------------------------------------------------------------------------------------------

    @property
    def phase_input(self) -> str | None:
        """The input a phase of this node waits for (``rx/<me>``, ``tx/*``, ``report/*``): its first subscription
        other than the tick and the world's events — the inlet to block on while a phase is open."""
        return next((p for p in self.rt.inlets if p != TICK and not p.startswith("event/")), None)

    def pump_until(self, done: Callable[[], bool], deadline: float, expect: str | None = None) -> bool:
        """Handle inputs until ``done()`` or the monotonic ``deadline``; returns whether ``done()`` held. While
        nothing is waiting the node blocks on inlet ``expect`` (default: :attr:`phase_input`)."""
        expect = expect or self.phase_input
        while not done():
            item = self.rt.next(deadline - time.monotonic(), expect)
            if item is None:
                return done()
            self.handle(item)  # type: ignore[arg-type]  # nodes subscribe decoded inlets only
        return True

    def next_step(self) -> bool:
        """Wait for the tick of the current step (skipping ahead if it was missed while this node was paused);
        False once the world has announced the end of the run."""
        if self.step < self.scn.steps:
            self.clock.rest(self, self.phases, self.step)
        while not self.finished and self.step not in self.ticks:
            later = [k for k in self.ticks if k > self.step]
            if later:
                skipped = min(later) - self.step
                self.rt.event(events.Skipped(missed_steps=skipped, resume_step=min(later)), step=self.step)
                self.step = min(later)
                break
            self.pump_until(
                lambda: self.step in self.ticks or self.finished or any(k > self.step for k in self.ticks),
                time.monotonic() + 3600,
                expect=self.tick_inlet(),
            )
        return not self.finished

    def tick_inlet(self) -> str:
        """The inlet to block on while the current step's tick is still to come: the tick's — except for a node
        that already ran its rows ahead for this step (a robot that sensed it right after acting on the last one),
        whose next input is its first phase's, which the clock may say comes only after the tick (lockstep: the
        proxy routes a step with its tick, and sends every live robot an inbox). The node then blocks once, on that
        input, and drains the tick on the way: one wake-up per step. After the last step no tick comes: it blocks
        on the world's events, which announce the end of the run."""
        if self.step >= self.scn.steps:
            end = self.rt.keys.relative(self.rt.keys.event(WORLD))
            if end in self.rt.inlets:
                return end
        first = self.phases[0]
        ahead = any(p.ahead and (self.step, p.name) in self.ran for p in self.phases)
        if ahead and first.waits is not None and self.clock.inputs_follow_tick and self.phase_input is not None:
            return self.phase_input
        return TICK

    # --- real-time bookkeeping ---------------------------------------------------------------------------------

    def deadline(self, step: int, share: float) -> float:
        """Wall-clock time at ``share`` of step ``step``'s period (0 if its tick carried no wall clock)."""
        wall, period = self.periods.get(step, (0.0, 0.0))
        return wall + share * period

    def predicted_deadline(self, step: int, share: float) -> float | None:
        """Wall-clock time at ``share`` of step ``step``, from the latest tick's wall clock (the world's steps start
        one period apart); None before any tick carried one."""
        if not self.periods:
            return None
        known = max(self.periods)
        wall, period = self.periods[known]
        return wall + (step - known + share) * period

    def sleep_until(self, wall_s: float) -> None:
        """Sleep until the wall-clock time ``wall_s`` without waking for inputs (they wait in the inlets); a stop
        request ends the sleep at once (raises Stopped). Counted as one of the node's blocking waits."""
        remaining = wall_s - time.time()
        self.rt.heartbeat.beat()
        if remaining <= 0:
            return
        self.rt.waits += 1
        while remaining > 0:  # in slices of the heartbeat's period: a slow clock's node stays healthy meanwhile
            if self.rt.stop.wait(min(remaining, HEARTBEAT_PERIOD_S)):
                raise Stopped
            self.rt.heartbeat.beat()
            remaining = wall_s - time.time()

    def drain(self) -> None:
        """Handle every input that is already here, without blocking."""
        self.pump_until(lambda: False, time.monotonic())

    def note_late(self, step: int, share: float, received_s: float) -> None:
        """An input of a step already closed: record how late it was against its deadline."""
        if step in self.periods:
            self.late.append(received_s - self.deadline(step, share))

    def flush_late(self, step: int) -> None:
        """Publish this step's lateness measurements (if any) as a ``late`` event (the world: its timing event);
        forget old deadlines."""
        if self.roster is not None:
            self.roster.timing(step)
        elif self.late:
            self.rt.event(events.Late(step=step, lateness_s=[round(x, 6) for x in self.late]), step=step)
        self.late = []
        for old in [k for k in self.periods if k < step - TICK_WINDOW]:
            del self.periods[old]

    # --- the run -----------------------------------------------------------------------------------------------

    def context(self, step: int, tick: Tick | None) -> StepContext:
        wall = self.periods.get(step) if self.source else None
        return StepContext(self.env, self.rt.keys, self.rt.name, step, tick, self.clock.late_ok, wall)

    def publish(self, outputs: list[tuple[str, Message]]) -> None:
        for key, msg in outputs:
            self.rt.publish(key, msg)
            if isinstance(msg, Tick):
                self.ticks[msg.step] = msg

    def run_phase(self, phase: Phase, step: int) -> None:
        self.clock.wait(self, phase, step)
        if self.clock.runs(phase):
            inputs = self.inputs.pop((step, phase.name), {})
            self.arrived_from = set(inputs) & self.senders(phase, step) if phase.waits is not None else set()
            arrived = [msg for sender in sorted(self.arrived_from) for msg in inputs[sender]]
            self.state, outputs = phase.run(self.context(step, self.ticks.get(step)), self.state, arrived)
            self.publish(outputs)
        self.ran.add((step, phase.name))
        self.clock.after(self, phase, step)

    def run_ahead(self, phase: Phase, step: int, tick: Tick) -> None:
        """A row that runs ahead, for ``step``, on ``tick`` (the tick of the step before, or the step's own in the
        prologue): it waits for nothing and runs in the wake-up of the row before it."""
        self.state, outputs = phase.run(self.context(step, tick), self.state, [])
        self.publish(outputs)
        self.ran.add((step, phase.name))

    def run_step(self, step: int) -> None:
        if self.source:
            wall = self.clock.wall(self, step)
            if wall is not None:
                self.periods[step] = wall
        tick = self.ticks.get(step)
        for phase in self.phases:  # the prologue: this node's first step (or the first after it missed some)
            if phase.ahead and (step, phase.name) not in self.ran and tick is not None:
                self.run_ahead(phase, step, tick)
        for phase in self.phases:
            target = runs_for(phase, step, self.scn.steps)
            if target is None:
                continue
            if phase.ahead and tick is not None:
                self.run_ahead(phase, target, tick)
            elif not phase.ahead:
                self.run_phase(phase, step)
        self.rt.flush_relay(step)  # what this node relays of the step, for the recorder
        self.last_tick = self.ticks.pop(step, self.last_tick)
        self.ran = {r for r in self.ran if r[0] >= step}
        self.inputs = {k: v for k, v in self.inputs.items() if k[0] > step}
        for k in [k for k in self.early if k <= step]:  # their step's tick never came here: late
            for phase, item in self.early.pop(k):
                self.clock.late(self, phase, item, item.msg)
        self.step = step + 1

    def start(self) -> None:
        """Connect, claim an id if this is a robot without one, subscribe, announce."""
        rt = self.rt
        rt.open()
        if self.role.per_robot and self.opts.robot_id is None:
            rt.rename(robot_node(self.claim_id()))
        rt.subscribe_inputs()
        if self.role.name in keyspace.token_watchers():
            rt.watch_liveliness()
        if self.roster is not None:
            self.roster.serve_claims()
        rt.announce()

    def run_node(self) -> int:
        self.start()
        assert self.role.start is not None
        if self.roster is not None:
            return self.roster.run()
        self.state = self.role.initial()(self.env, self.rt.name)
        self.clock.begin()
        me = node_robot(self.rt.name)
        joined = False  # a robot (re)started during a run is in the roster only from the tick the world readmits it
        while self.next_step():
            tick = self.ticks[self.step]
            if me is not None and me not in tick.robots:
                if joined:
                    self.rt.log.warning("dropped from the roster at step %d; leaving", tick.step)
                    return DROPPED_EXIT
                self.ticks.pop(self.step)
                self.step += 1
                continue
            joined = True
            self.run_step(self.step)
        self.settle()
        return 0

    def settle(self) -> None:
        """After the run, a node that relays to the recorder keeps receiving until the nodes it relays for have
        left (at most SETTLE_S), so that their last samples — late ones under the real-time clock — still reach
        the recording (they are relayed when the session closes)."""
        if not self.rt.relaying or self.last_tick is None:
            return
        relayed_for = {
            node
            for spec in keyspace.KEYS
            if spec.relayed_by == self.role.name
            for role in spec.publishers
            if role != self.role.name
            for node in _nodes_of(ROLE[role], self.last_tick)
        }
        self.pump_until(lambda: relayed_for <= self.gone, time.monotonic() + SETTLE_S)

    def claim_id(self) -> int:
        """Ask the world for a free robot id, retrying until it answers — for ``--join-timeout`` seconds at most (a
        robot under the secure profile may not claim at all: its certificate names its id, so it needs ``--id``)."""
        assert self.rt.bus is not None
        token = uuid.uuid4().hex
        give_up = time.monotonic() + self.opts.join_timeout_s
        while True:
            if time.monotonic() > give_up:
                raise ClaimFailed(
                    f"no world answered the id claim within {self.opts.join_timeout_s:g} s (--join-timeout); start "
                    "the world, or give this robot --id j (which a robot of the secure profile must)"
                )
            self.rt.heartbeat.beat()
            for reply in self.rt.bus.ask(self.rt.keys.claim(token), b"", timeout_s=1.0):
                answer = json.loads(reply)
                if "robot" in answer:
                    return int(answer["robot"])
                raise ClaimFailed(f"the world refused an id: {answer.get('error')}")
            if self.rt.stop.wait(0.2):  # no world yet: it answers as soon as it is up
                raise Stopped

    # --- lifecycle ---------------------------------------------------------------------------------------------

    def serve(self) -> int:
        """Run the node with the exit-code convention: 0 done, 130 stopped; a failing controller is announced (a
        ``controller_failed`` event) and its ControllerError raised on (exit code 5)."""
        try:
            return self.run_node()
        except Stopped:
            return 130
        except ControllerError as exc:  # said on the bus before the session closes: the run stops at once
            if self.rt.bus is not None:
                self.rt.event(events.ControllerFailed(error=str(exc)), step=self.step)
            raise
        finally:
            self.rt.close()


@functools.lru_cache(maxsize=256)
def _senders(phase: str, robots: tuple[int, ...]) -> frozenset[str]:
    """:func:`senders` of a phase and roster, worked out once per roster: a phase asks after every input whether
    its senders are in, and a roster changes only when a robot leaves or joins."""
    return frozenset(senders(PHASE[phase], robots))


def _nodes_of(role: Role, tick: Tick) -> list[str]:
    return [robot_node(j) for j in tick.robots] if role.per_robot else [role.name]


def main(opts: NodeOptions, role: str) -> int:
    """``commnav node ROLE`` for a role of the phase table: build the node, install the signal handlers, serve."""
    node = PhaseNode(opts, ROLE[role])
    node.rt.install_signal_handlers(opts.supervisor_pid)
    try:
        return node.serve()
    except ClaimFailed as exc:
        node.rt.log.error("%s", exc)
        return 2
