"""The two clocks a node can run its phases by. A clock decides when a phase may run and what an input that comes
too late is; the node (:class:`commnav_swarm.nodes.phase_node.PhaseNode`) asks it at the same points of every step
and never asks which clock it has.

- :class:`Lockstep`: a phase runs once the inputs of every live sender of the step are in, within a bounded wait (a
  phase that gives up records ``phase_timeout``; the world drops the robots that stayed silent). Inputs of a phase
  that already ran are late and dropped (a ``late`` event); a second input from one sender is a duplicate.
- :class:`RealTime`: a phase runs at its share of the step period (the tick's wall clock) with whatever has arrived;
  inputs of a step that is over are dropped and their lateness recorded; a phase with an arrival function (the
  proxy's routing) handles each input as it arrives instead. A node sleeps until its phase's deadline and then
  drains what came meanwhile — it does not wake per input — and a node that knows the period (from an earlier tick)
  sleeps through the tick too: a robot wakes once per step, at its act deadline.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Protocol

from commnav_swarm.nodes.runtime import Inbound, NodeRuntime
from commnav_swarm.options import NodeOptions
from commnav_swarm.phases import Phase
from commnav_swarm.protocol import events
from commnav_swarm.protocol.messages import Message, Tick


class ClockedNode(Protocol):
    """What a clock reads and calls of its node."""

    rt: NodeRuntime
    step: int
    finished: bool
    ticks: dict[int, Tick]
    ran: set[tuple[int, str]]

    @property
    def wait_s(self) -> float: ...

    def pump_until(self, done: Callable[[], bool], deadline: float, expect: str | None = None) -> bool: ...

    def missing(self, phase: Phase, step: int) -> set[str]: ...

    def timed_out(self, phase: Phase, step: int) -> None: ...

    def deadline(self, step: int, share: float) -> float: ...

    def predicted_deadline(self, step: int, share: float) -> float | None: ...

    def sleep_until(self, wall_s: float) -> None: ...

    def drain(self) -> None: ...

    def note_late(self, step: int, share: float, received_s: float) -> None: ...

    def flush_late(self, step: int) -> None: ...


class Lockstep:
    """A phase runs when the inputs of the step from every live sender are in (bounded wait); deterministic: the
    processes reproduce the in-process simulator bit for bit."""

    late_ok = False
    inputs_follow_tick = True  # a phase's inputs of a step come only after its tick, from every live sender

    def begin(self) -> None:
        pass

    def rest(self, node: ClockedNode, phases: tuple[Phase, ...], step: int) -> None:
        pass

    def wall(self, node: ClockedNode, step: int) -> tuple[float, float] | None:
        return None

    def runs(self, phase: Phase) -> bool:
        return True

    def wait(self, node: ClockedNode, phase: Phase, step: int) -> None:
        if phase.waits is None:
            return
        if not node.pump_until(lambda: not node.missing(phase, step), time.monotonic() + node.wait_s):
            node.timed_out(phase, step)

    def closed(self, node: ClockedNode, phase: Phase, step: int) -> bool:
        """Is the phase of ``step`` over for inputs?"""
        return (step, phase.name) in node.ran

    def late(self, node: ClockedNode, phase: Phase, item: Inbound, msg: Message) -> None:
        after = events.InputAfterPhase(sender=msg.sender, step=msg.step, message=type(msg).__name__, phase=phase.name)
        node.rt.event(after, step=msg.step)

    def on_arrival(self, phase: Phase) -> bool:
        return False

    def one_per_sender(self) -> bool:
        return True

    def after(self, node: ClockedNode, phase: Phase, step: int) -> None:
        pass


class RealTime:
    """A phase runs at its share of the step period (the tick's wall clock) with whatever has arrived."""

    late_ok = True
    inputs_follow_tick = False  # a robot whose packets were all dropped gets no inbox: wait for the tick itself

    def __init__(self, period_s: float) -> None:
        self.period_s = period_s
        self.t0 = time.time()

    def begin(self) -> None:
        """The run starts now (the world, once the swarm is up)."""
        self.t0 = time.time()

    def wall(self, node: ClockedNode, step: int) -> tuple[float, float] | None:
        """The clock source (the world): step ``step`` starts at ``t0 + step · period``."""
        return (self.t0 + step * self.period_s, self.period_s)

    def runs(self, phase: Phase) -> bool:
        return phase.on_arrival is None  # phases handled on arrival have nothing left to do at their share

    def rest(self, node: ClockedNode, phases: tuple[Phase, ...], step: int) -> None:
        """Before waiting for the tick of ``step``: a node whose next phase runs at a share with the inputs that
        came (a robot's act, the base's fusion) sleeps until that deadline, predicted from the latest tick's wall
        clock, and drains what came meanwhile — the tick among it — instead of waking on the tick and on each
        input. A node whose first phase handles inputs on arrival (the proxy), or that knows no period yet (its
        first tick), waits for the tick as before."""
        first = next((p for p in phases if not p.ahead), None)
        if first is None or first.on_arrival is not None or first.waits is None or step in node.ticks:
            return
        end = node.predicted_deadline(step, first.share)
        if end is not None:
            node.sleep_until(end)
            node.drain()

    def wait(self, node: ClockedNode, phase: Phase, step: int) -> None:
        end = node.deadline(step, phase.share)
        if phase.on_arrival is not None:  # the proxy routes each input the moment it comes: block on them
            node.pump_until(
                lambda: step + 1 in node.ticks or node.finished, time.monotonic() + max(0.0, end - time.time())
            )
            return
        node.drain()  # a node that is behind (the next tick is in) runs at once
        if step + 1 not in node.ticks and not node.finished:
            node.sleep_until(end)
            node.drain()

    def closed(self, node: ClockedNode, phase: Phase, step: int) -> bool:
        return step < node.step or (step, phase.name) in node.ran

    def late(self, node: ClockedNode, phase: Phase, item: Inbound, msg: Message) -> None:
        node.note_late(msg.step, phase.share, item.received_s)

    def on_arrival(self, phase: Phase) -> bool:
        return phase.on_arrival is not None

    def one_per_sender(self) -> bool:
        return False  # the proxy sends an Inbox per routed outbox

    def after(self, node: ClockedNode, phase: Phase, step: int) -> None:
        if phase.waits is not None:  # the lateness of its inputs, measured until it ran
            node.flush_late(step)


Clock = Lockstep | RealTime


def clock_of(opts: NodeOptions, dt_s: float) -> Clock:
    """The clock ``--clock`` names (real time at ``--rate``, default one step per ``dt_s``)."""
    return RealTime(1.0 / opts.rate_hz if opts.rate_hz else dt_s) if opts.realtime else Lockstep()
