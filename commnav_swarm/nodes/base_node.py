"""The base-station process: fuses what the proxy delivered and (centralized) sends every connected robot its control.

Subscribes: ``tick``, ``rx/base`` (its Inbox: measurements or local estimates), ``event/world``.
Publishes: ``estimate``, ``tx/base`` (its Outbox: the controls; empty when decentralized).

Lockstep: it fuses step k when its up-phase Inbox arrives (bounded by the phase timeout). Real time: it fuses at 40 %
of the step period with whatever has arrived; later packets are late, and their lateness is recorded.
"""

from __future__ import annotations

import json
import time

from commnav_swarm.keys import BASE, WORLD
from commnav_swarm.messages import Inbox, Tick
from commnav_swarm.nodes.common import FUSE_SHARE, NodeLoop, NodeOptions, step_ok
from commnav_swarm.nodes.runtime import Inbound, Liveness, NodeRuntime, Stopped
from commnav_swarm.packet import Packet, outbox
from commnav_swarm.roles import base, channel
from commnav_swarm.runs import prepare


class BaseNode(NodeLoop):
    def __init__(self, opts: NodeOptions) -> None:
        self.opts = opts
        self.scn, self.env = prepare(
            opts.scenario, list(opts.overrides), robots=opts.robots, disc_cache=opts.disc_cache
        )
        self.rt = NodeRuntime("base", BASE, opts.keys, opts.zenoh, len(self.scn.robots))
        self.ticks: dict[int, Tick] = {}
        self.inboxes: dict[int, list[Packet]] = {}
        self.complete: set[int] = set()  # steps whose lockstep Inbox arrived
        self.step = 0
        self.finished = False
        self.late: list[float] = []

    def handle(self, item: Inbound | Liveness) -> None:
        if isinstance(item, Liveness):
            return
        msg, key, keys = item.msg, item.key, self.rt.keys
        if key == keys.tick:
            if step_ok(self.rt, key, msg.step, self.step):
                self.ticks[msg.step] = msg
        elif key == keys.event(WORLD):
            self.finished |= msg.event == "run_complete"
        elif isinstance(msg, Inbox):
            self.take_inbox(item, msg)

    def take_inbox(self, item: Inbound, msg: Inbox) -> None:
        if any(a.peer == BASE or type(a.msg).__name__ == "Control" for a in msg.packets):
            self.rt.reject("unexpected_packet", item.key, "the base only receives uplinks from robots")
        elif self.opts.realtime and msg.step < self.step:
            tick = self.ticks.get(msg.step)
            if tick is not None and tick.wall_time_s is not None and tick.period_s is not None:
                self.late.append(item.received_s - (tick.wall_time_s + FUSE_SHARE * tick.period_s))
        elif step_ok(self.rt, item.key, msg.step, self.step):
            if msg.step in self.complete:
                self.rt.reject("duplicate", item.key, f"second inbox for step {msg.step}")
                return
            self.inboxes.setdefault(msg.step, []).extend(channel.inbox_packets(msg, BASE))
            if not self.opts.realtime:
                self.complete.add(msg.step)

    def run(self) -> int:
        rt = self.rt
        rt.open()
        for pattern in (rt.keys.tick, rt.keys.rx(BASE), rt.keys.event(WORLD)):
            rt.subscribe(pattern)
        rt.announce()
        state = base.start(self.env)
        try:
            while self.next_step():
                state = self.do_step(state, self.ticks.pop(self.step))
                self.step += 1
            return 0
        except Stopped:
            return 130
        finally:
            rt.close()

    def do_step(self, state: base.BaseState, tick: Tick) -> base.BaseState:
        rt, k = self.rt, tick.step
        if self.opts.realtime:
            deadline = tick.wall_time_s + FUSE_SHARE * tick.period_s
            self.pump_until(lambda: False, time.monotonic() + max(0.0, deadline - time.time()))
            if self.late:
                rt.event("late", BASE, json.dumps({"step": k, "lateness_s": self.late}), step=k)
                self.late = []
        elif not self.pump_until(lambda: k in self.complete, time.monotonic() + self.opts.phase_timeout_s):
            rt.event("phase_timeout", BASE, f"fusing step {k} without the proxy's delivery", step=k)
        state, estimate, downlink = base.step(state, k, self.inboxes.pop(k, []), self.env)
        rt.publish(rt.keys.tx(BASE), outbox(k, BASE, "fuse", downlink))
        rt.publish(rt.keys.estimate, estimate)
        self.complete.discard(k)
        return state


def main(opts: NodeOptions) -> int:
    node = BaseNode(opts)
    node.rt.install_signal_handlers()
    return node.run()
