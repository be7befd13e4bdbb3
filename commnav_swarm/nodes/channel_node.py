"""The channel-proxy process: the only path between communicating nodes.

Subscribes: ``tick`` (true positions for the SNR), ``tx/*`` (every node's Outbox), ``event/world``, liveliness.
Publishes: ``rx/<dst>`` (an Inbox per receiving node), ``links`` (the decision on every packet of a phase),
``log/channel`` (once per step, every outbox it received and every inbox it sent, relayed to the recorder).

Routing is :mod:`commnav_swarm.roles.channel` — the same functions the simulator calls, with the same keyed random
streams. Lockstep: the up phase is routed once the outbox of every live robot of the tick is in, the down phase once
the base's is (each bounded; a node whose token disappears is not waited for; an outbox that arrives after its phase
was routed is dropped and recorded as late). Real time: each outbox is routed as it arrives; one that arrives after
its step is over is dropped and its lateness recorded.
"""

from __future__ import annotations

import time

from commnav_swarm import events
from commnav_swarm.keys import BASE, CHANNEL, robot_node
from commnav_swarm.messages import Outbox, Tick
from commnav_swarm.nodes.common import SETTLE_S, NodeLoop, NodeOptions, main_of
from commnav_swarm.nodes.runtime import Inbound, Liveness
from commnav_swarm.roles import channel


class ChannelNode(NodeLoop):
    role = "channel"

    def __init__(self, opts: NodeOptions) -> None:
        super().__init__(opts, CHANNEL)
        self.gone: set[str] = set()  # nodes whose liveliness token was withdrawn (and has not come back)
        self.outboxes: dict[tuple[int, str], Outbox] = {}  # (step, sender)
        self.routed: set[tuple[int, str]] = set()  # (step, phase) already routed
        self.roster: set[str] = set()  # the senders of the latest step (waited for after the run)

    def on_liveness(self, item: Liveness) -> None:
        (self.gone.discard if item.alive else self.gone.add)(item.node)

    def on_message(self, item: Inbound) -> None:
        msg = item.msg
        if not isinstance(msg, Outbox):
            return
        if (msg.sender == BASE) != (msg.phase == "fuse"):
            self.rt.reject("wrong_phase", item.key, f"{msg.phase} outbox from {msg.sender}")
        elif self.opts.realtime:
            self.route_realtime(msg, item.received_s)
        elif (msg.step, "route_down" if msg.sender == BASE else "route_up") in self.routed:
            self.rt.event(events.OutboxAfterRouting(sender=msg.sender, step=msg.step), step=msg.step)
        elif self.step_ok(item.key, msg.step):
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
            self.rt.event(events.Unroutable(packets=routed.unroutable), step=routed.decisions.step)

    def collect(self, k: int, phase: str, senders: set[str]) -> list[Outbox]:
        """Wait (bounded) for the outboxes of every sender not known to be gone, then take exactly those senders'
        ones. "Not gone" rather than "seen alive": the tick's roster says who takes part, and this node may learn of
        a token after the first tick (liveliness reaches each node on its own schedule)."""
        self.wait_phase(lambda: all((k, s) in self.outboxes for s in senders - self.gone), f"routing {phase}")
        self.routed.add((k, phase))
        return [self.outboxes.pop((k, s)) for s in sorted(senders) if (k, s) in self.outboxes]

    def route_realtime(self, outbox: Outbox, received_s: float) -> None:
        tick = self.ticks.get(outbox.step)
        if outbox.step < self.step or tick is None:
            self.note_late(outbox.step, 1.0, received_s)  # its step is over (or not begun: an unknown tick)
            return
        self.publish(channel.route_now(outbox, tick, self.env))

    def run_node(self) -> int:
        rt = self.rt
        rt.open()
        rt.subscribe_inputs()
        rt.watch_liveliness()
        rt.announce()
        while self.next_step():
            tick = self.ticks[self.step]
            if self.opts.realtime:
                self.run_realtime_step(tick)
            else:
                k = self.step
                robots = {robot_node(j) for j in tick.robots}
                up = channel.route_up(self.collect(k, "route_up", robots), tick, self.env)
                self.publish(up)
                self.publish(channel.route_down(self.collect(k, "route_down", {BASE}), tick, self.env, up.held))
                self.rt.flush_relay(k)  # the step's outboxes and inboxes, for the recorder
            self.ticks.pop(self.step, None)
            self.routed = {r for r in self.routed if r[0] >= self.step}
            self.roster = {robot_node(j) for j in tick.robots} | {BASE}
            self.step += 1
        # Outboxes still on the way (late ones under the real-time clock) are relayed to the recorder on close.
        self.pump_until(lambda: self.roster <= self.gone, time.monotonic() + SETTLE_S)
        return 0

    def run_realtime_step(self, tick: Tick) -> None:
        """Outboxes are routed as they arrive; the step ends at its deadline (or when the next tick comes)."""
        end = self.deadline(tick.step, 1.0)
        self.pump_until(
            lambda: self.step + 1 in self.ticks or self.finished, time.monotonic() + max(0.0, end - time.time())
        )
        self.flush_late(tick.step)
        self.rt.flush_relay(tick.step)


main = main_of(ChannelNode)
