"""What every node shares: its options (:class:`~commnav_swarm.options.NodeOptions`), and the loop that feeds it
messages, ticks and deadlines."""

from __future__ import annotations

import time
from collections.abc import Callable

from commnav_swarm import events
from commnav_swarm.control.registry import ControllerError
from commnav_swarm.keys import WORLD
from commnav_swarm.messages import Inbox, Tick
from commnav_swarm.nodes.inbox import InboxBuffer
from commnav_swarm.nodes.runtime import Inbound, Liveness, NodeRuntime, Stopped
from commnav_swarm.options import NodeOptions  # the options record lives with every other run option

FUSE_SHARE = 0.4
ACT_SHARE = 0.8
"""Real-time clock: fractions of the step period at which the base fuses and the robots act."""

# Lockstep: how many phase timeouts each role waits, in the order the phases run, so that a node downstream of a
# silent one gives up after the node upstream of it did, and only the silent node is dropped.
WAIT_FACTOR = {"channel": 1.0, "base": 2.0, "robot": 3.0, "world": 4.0}
SETTLE_S = 3.0
"""After the run, a node that relays to the recorder keeps receiving until the nodes it relays for have left (at
most this long), so that their last samples — late ones under the real-time clock — still reach the recording."""
TICK = "tick"
"""The relative key of the world's ticks (the inlet a node blocks on between steps)."""
TICK_WINDOW = 8
"""Ticks this many steps ahead are kept (a node that was paused catches up); further ones are rejected."""


class NodeLoop:
    """The loop every node runs: the session, the ticks of the current step and the next few, the end of the run,
    real-time deadlines and lateness, and waits bounded by a condition or a deadline.

    Subclasses call ``super().__init__`` and implement :meth:`on_message` for what is specific to their role.
    """

    role = "node"

    def __init__(self, opts: NodeOptions, name: str) -> None:
        self.opts = opts
        self.scn, self.env = opts.prepare()
        self.rt = NodeRuntime(self.role, name, opts.keys, opts.zenoh, len(self.scn.robots))
        self.ticks: dict[int, Tick] = {}
        self.periods: dict[int, tuple[float, float]] = {}  # step → (tick wall time, period) under real time
        self.step = 0
        self.finished = False
        self.seen_tick = False
        self.late: list[float] = []

    @property
    def wait_s(self) -> float:
        """This role's bounded wait for a lockstep phase."""
        return WAIT_FACTOR.get(self.role, 1.0) * self.opts.phase_timeout_s

    # --- inputs ------------------------------------------------------------------------------------------------

    def handle(self, item: Inbound | Liveness) -> None:
        if isinstance(item, Liveness):
            self.on_liveness(item)
            return
        msg, key = item.msg, item.key
        if key == self.rt.keys.tick:
            if msg.step < self.step:
                self.rt.reject("stale_step", key, f"tick {msg.step} during step {self.step}")
            elif msg.step > self.step + TICK_WINDOW and self.seen_tick:  # a node (re)started mid-run joins at once
                self.rt.reject("future_step", key, f"tick {msg.step} during step {self.step}")
            else:
                self.seen_tick = True
                self.ticks[msg.step] = msg
                if msg.wall_time_s is not None and msg.period_s is not None:
                    self.periods[msg.step] = (msg.wall_time_s, msg.period_s)
        elif key == self.rt.keys.event(WORLD):
            self.finished |= msg.event == events.EventKind.RUN_COMPLETE
        else:
            self.on_message(item)

    def on_message(self, item: Inbound) -> None:  # pragma: no cover - overridden where a node has more inputs
        pass

    def on_liveness(self, item: Liveness) -> None:
        pass

    def step_ok(self, key: str, step: int) -> bool:
        """Accept messages of the current or the next step; count anything older or further ahead as rejected."""
        if step < self.step:
            self.rt.reject("stale_step", key, f"step {step} < current {self.step}")
            return False
        if step > self.step + 1:
            self.rt.reject("future_step", key, f"step {step} > current {self.step} + 1")
            return False
        return True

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
                expect=TICK,
            )
        return not self.finished

    def wait_phase(self, done: Callable[[], bool], what: str) -> None:
        """Lockstep: wait (bounded) for ``done``; on timeout record it and carry on without."""
        if not self.pump_until(done, time.monotonic() + self.wait_s):
            self.rt.event(events.PhaseTimeout(waiting_for=what), step=self.step)

    def wait_until_share(self, step: int, share: float) -> None:
        """Real time: handle inputs until ``share`` of step ``step``'s period has passed on the wall clock."""
        self.pump_until(lambda: False, time.monotonic() + max(0.0, self.deadline(step, share) - time.time()))

    # --- real-time bookkeeping ---------------------------------------------------------------------------------

    def deadline(self, step: int, share: float) -> float:
        """Wall-clock time at ``share`` of step ``step``'s period (0 if its tick carried no wall clock)."""
        wall, period = self.periods.get(step, (0.0, 0.0))
        return wall + share * period

    def note_late(self, step: int, share: float, received_s: float) -> None:
        """A packet of a step already closed: record how late it was against its deadline."""
        if step in self.periods:
            self.late.append(received_s - self.deadline(step, share))

    def flush_late(self, step: int) -> None:
        """Publish this step's lateness measurements (if any) as a ``late`` event; forget old deadlines."""
        if self.late:
            self.rt.event(events.Late(step=step, lateness_s=[round(x, 6) for x in self.late]), step=step)
            self.late = []
        for old in [k for k in self.periods if k < step - TICK_WINDOW]:
            del self.periods[old]

    # --- lifecycle ---------------------------------------------------------------------------------------------

    def serve(self) -> int:
        """Run the node (``run_node``) with the exit-code convention: 0 done, 130 stopped; a failing controller is
        announced (a ``controller_failed`` event) and its ControllerError raised on (exit code 5)."""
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

    def run_node(self) -> int:  # pragma: no cover - every node overrides it
        raise NotImplementedError


class InboxNode(NodeLoop):
    """A node that receives the proxy's Inboxes (the base and the robots) into ``self.inbox``."""

    inbox: InboxBuffer

    def on_message(self, item: Inbound) -> None:
        if isinstance(item.msg, Inbox):
            self.inbox.take(item, item.msg)


def main_of(node_class: type[NodeLoop]) -> Callable[[NodeOptions], int]:
    """The ``main(opts)`` of a node class: build it, install the signal handlers, serve."""

    def main(opts: NodeOptions) -> int:
        node = node_class(opts)
        node.rt.install_signal_handlers(opts.supervisor_pid)
        return node.serve()

    return main
