"""The channel-proxy process: the only path between communicating nodes.

Subscribes: ``tick`` (true positions for the SNR), ``tx/*`` (every node's Outbox), ``event/world``, liveliness.
Publishes: ``rx/<dst>`` (an Inbox per receiving node), ``links`` (the decision on every packet of a phase).

Routing is :mod:`commnav_swarm.roles.channel` — the same functions the simulator calls, with the same keyed random
streams. Lockstep: the up phase is routed once the outbox of every live robot of the tick is in, the down phase once
the base's is (each bounded by the phase timeout; a node whose token disappears is not waited for). Real time: each
outbox is routed as it arrives; one that arrives after its step is over is late, and its lateness is recorded.
"""

from __future__ import annotations

import json
import time

from commnav_swarm.keys import BASE, CHANNEL, WORLD, robot_node
from commnav_swarm.messages import Outbox, Tick
from commnav_swarm.nodes.common import NodeLoop, NodeOptions, step_ok
from commnav_swarm.nodes.runtime import Inbound, Liveness, NodeRuntime, Stopped
from commnav_swarm.roles import channel
from commnav_swarm.runs import prepare


class ChannelNode(NodeLoop):
    def __init__(self, opts: NodeOptions) -> None:
        self.opts = opts
        self.scn, self.env = prepare(
            opts.scenario, list(opts.overrides), robots=opts.robots, disc_cache=opts.disc_cache
        )
        self.rt = NodeRuntime("channel", CHANNEL, opts.keys, opts.zenoh, len(self.scn.robots))
        self.alive: set[str] = set()
        self.ticks: dict[int, Tick] = {}
        self.outboxes: dict[tuple[int, str], Outbox] = {}  # (step, sender)
        self.step = 0
        self.finished = False
        self.late: list[float] = []

    def handle(self, item: Inbound | Liveness) -> None:
        if isinstance(item, Liveness):
            (self.alive.add if item.alive else self.alive.discard)(item.node)
            return
        msg, key, keys = item.msg, item.key, self.rt.keys
        if key == keys.tick:
            if step_ok(self.rt, key, msg.step, self.step):
                self.ticks[msg.step] = msg
        elif key == keys.event(WORLD):
            self.finished |= msg.event == "run_complete"
        elif isinstance(msg, Outbox):
            self.take_outbox(item, msg)

    def take_outbox(self, item: Inbound, msg: Outbox) -> None:
        if (msg.sender == BASE) != (msg.phase == "fuse"):
            self.rt.reject("wrong_phase", item.key, f"{msg.phase} outbox from {msg.sender}")
        elif self.opts.realtime:
            self.route_realtime(msg, item.received_s)
        elif step_ok(self.rt, item.key, msg.step, self.step):
            if (msg.step, msg.sender) in self.outboxes:
                self.rt.reject("duplicate", item.key, f"second outbox from {msg.sender} in step {msg.step}")
            else:
                self.outboxes[(msg.step, msg.sender)] = msg

    def publish(self, routed: channel.Routed) -> None:
        """Inboxes first (the receivers wait for them), then the decisions for the log."""
        keys = self.rt.keys
        for dst, inbox in routed.inboxes.items():
            self.rt.publish(keys.rx(dst), inbox)
        self.rt.publish(keys.links, routed.decisions)
        if routed.unroutable:
            self.rt.event(
                "unroutable",
                CHANNEL,
                f"{routed.unroutable} packet(s) to or from a node not in the roster",
                step=routed.decisions.step,
            )

    def collect(self, k: int, senders: set[str]) -> list[Outbox]:
        """Wait for the outboxes of every sender still alive (bounded: a sender whose token disappears is not
        waited for), then take them."""

        def ready() -> bool:
            return all((k, s) in self.outboxes for s in senders & self.alive)

        if not self.pump_until(ready, time.monotonic() + self.opts.phase_timeout_s):
            missing = sorted(senders & self.alive - {s for (step, s) in self.outboxes if step == k})
            self.rt.event("phase_timeout", CHANNEL, f"routing step {k} without outboxes from {missing}", step=k)
        return [self.outboxes.pop(key) for key in sorted(key for key in self.outboxes if key[0] == k)]

    def route_realtime(self, outbox: Outbox, received_s: float) -> None:
        tick = self.ticks.get(outbox.step)
        if tick is None or outbox.step < self.step:
            if tick is not None and tick.wall_time_s is not None and tick.period_s is not None:
                self.late.append(received_s - (tick.wall_time_s + tick.period_s))
            return
        self.publish(channel.route_now(outbox, tick, self.env))

    def run(self) -> int:
        rt = self.rt
        rt.open()
        for pattern in (rt.keys.tick, rt.keys.tx_all, rt.keys.event(WORLD)):
            rt.subscribe(pattern)
        rt.watch_liveliness()
        rt.announce()
        try:
            while self.next_step():
                tick = self.ticks[self.step]
                if self.opts.realtime:
                    self.run_realtime_step(tick)
                else:
                    k = self.step
                    robots = {robot_node(j) for j in tick.robots}
                    up = channel.route_up(self.collect(k, robots), tick, self.env)
                    self.publish(up)
                    down = channel.route_down(self.collect(k, {BASE}), tick, self.env, up.held)
                    self.publish(down)
                self.ticks.pop(self.step, None)
                self.step += 1
            return 0
        except Stopped:
            return 130
        finally:
            rt.close()

    def run_realtime_step(self, tick: Tick) -> None:
        """Outboxes are routed as they arrive; the step ends at its deadline (or when the next tick comes)."""
        assert tick.wall_time_s is not None and tick.period_s is not None
        end = tick.wall_time_s + tick.period_s
        self.pump_until(
            lambda: self.step + 1 in self.ticks or self.finished, time.monotonic() + max(0.0, end - time.time())
        )
        if self.late:
            self.rt.event("late", CHANNEL, json.dumps({"step": tick.step, "lateness_s": self.late}), step=tick.step)
            self.late = []


def main(opts: NodeOptions) -> int:
    node = ChannelNode(opts)
    node.rt.install_signal_handlers()
    return node.run()
