"""The channel-proxy process: the only path between communicating nodes.

Subscribes: ``tick`` (true positions for the SNR), ``tx/**`` (every packet), ``done/*`` (senders' markers),
liveliness ``alive/*``.
Publishes: ``rx/<dst>/<src>/<kind>`` (delivered packets, bytes unchanged), ``link/<src>/<dst>`` (every decision),
``done/channel`` (lockstep: how many packets each node was given).

Each packet's SNR is sampled by :func:`commnav_swarm.roles.channel.process` — the same function the simulator calls,
with the same keyed random streams. Lockstep: a phase is routed once every live sender has said how many packets it
sent and they have all arrived (bounded by the phase timeout). Real time: each packet is routed as it arrives; one
that arrives after its step is over is dropped as late and its lateness recorded.
"""

from __future__ import annotations

import json
import time

from commnav_swarm.keys import BASE, BROADCAST, CHANNEL
from commnav_swarm.messages import PhaseDone, Tick, encode
from commnav_swarm.nodes.common import NodeOptions, step_ok
from commnav_swarm.nodes.runtime import Inbound, Liveness, NodeRuntime, Stopped
from commnav_swarm.packet import Packet
from commnav_swarm.roles import channel
from commnav_swarm.runs import prepare

UP, DOWN = "route_up", "route_down"
SENDER_PHASE = {UP: "sense", DOWN: "fuse"}


class ChannelNode:
    def __init__(self, opts: NodeOptions) -> None:
        self.opts = opts
        self.scn, self.env = prepare(opts.scenario, list(opts.overrides))
        self.rt = NodeRuntime("channel", CHANNEL, opts.keys, opts.zenoh, len(self.scn.robots))
        self.alive: set[str] = set()
        self.ticks: dict[int, Tick] = {}
        self.tx: dict[int, dict[tuple[str, str, str], Packet]] = {}
        self.done: dict[tuple[int, str, str], PhaseDone] = {}  # (step, phase, sender)
        self.step = 0
        self.finished = False
        self.late: list[float] = []

    def handle(self, item: Inbound | Liveness) -> None:
        if isinstance(item, Liveness):
            (self.alive.add if item.alive else self.alive.discard)(item.node)
            return
        msg, key = item.msg, item.key
        keys = self.rt.keys
        if key == keys.tick:
            if step_ok(self.rt, key, msg.step, self.step):
                self.ticks[msg.step] = msg
        elif key == keys.event("world"):
            self.finished |= msg.event == "run_complete"
        elif key == keys.done(CHANNEL):
            pass  # its own markers
        elif key.startswith(keys.prefix + "/done/"):
            if step_ok(self.rt, key, msg.step, self.step):
                self.done[(msg.step, msg.phase, msg.sender)] = msg
        else:
            self.take_packet(item)

    def take_packet(self, item: Inbound) -> None:
        parsed = self.rt.keys.parse_packet(item.key)
        assert parsed is not None and parsed[0] == "tx"
        _, src, dst, kind = parsed
        msg = item.msg
        known = (BASE, BROADCAST, *(str(j) for j in range(len(self.scn.robots))))
        if src not in known or dst not in known or src == BROADCAST:
            self.rt.reject("unknown_node", item.key, f"{src} -> {dst}")
        elif self.opts.realtime:
            self.route_now(Packet(src, dst, kind, msg), item.received_s)
        elif step_ok(self.rt, item.key, msg.step, self.step):
            box = self.tx.setdefault(msg.step, {})
            if (src, dst, kind) in box:
                self.rt.reject("duplicate", item.key, f"second {kind} {src}->{dst} in step {msg.step}")
            else:
                box[(src, dst, kind)] = Packet(src, dst, kind, msg)

    def pump_until(self, done, deadline: float) -> bool:
        while not done():
            item = self.rt.next(deadline - time.monotonic())
            if item is None:
                return done()
            self.handle(item)
        return True

    def deliver(self, packets: list[Packet], tick: Tick) -> tuple[dict[str, int], list]:
        """Decide every packet and publish the deliveries; return deliveries per destination and the decisions
        (published by :meth:`log_decisions` once the receivers have what they wait for)."""
        keys, delivered = self.rt.keys, {}
        decisions, unroutable = channel.process(packets, tick, self.env)
        if unroutable:
            self.rt.event(
                "unroutable", CHANNEL, f"{unroutable} packet(s) to or from a node not in the roster", step=tick.step
            )
        for packet, decision in decisions:
            if decision.delivered:
                self.rt.bus.publish_bytes(keys.rx(packet.dst, packet.src, packet.kind), encode(packet.msg))
                delivered[packet.dst] = delivered.get(packet.dst, 0) + 1
        return delivered, decisions

    def senders(self, phase: str, tick: Tick) -> set[str]:
        """Who must report this phase: live robots of the roster (up) or the base (down)."""
        if phase == DOWN:
            return {BASE} & self.alive
        return {str(j) for j in tick.robots} & self.alive

    def phase_ready(self, k: int, phase: str, tick: Tick) -> bool:
        sender_phase = SENDER_PHASE[phase]
        packets = self.tx.get(k, {})
        for sender in self.senders(phase, tick):
            marker = self.done.get((k, sender_phase, sender))
            if marker is None or sum(1 for key in packets if key[0] == sender) < marker.sent:
                return False
        return True

    def route_phase(self, k: int, phase: str, tick: Tick) -> None:
        if not self.pump_until(lambda: self.phase_ready(k, phase, tick), time.monotonic() + self.opts.phase_timeout_s):
            self.rt.event("phase_timeout", CHANNEL, f"routing {phase} of step {k} without every sender", step=k)
        from_base = phase == DOWN
        box = self.tx.get(k, {})
        chosen = sorted((key for key in box if (key[0] == BASE) == from_base), key=_packet_order)
        packets = [box.pop(key) for key in chosen]
        delivered, decisions = self.deliver(packets, tick)
        self.rt.publish(self.rt.keys.done(CHANNEL), PhaseDone(step=k, sender=CHANNEL, phase=phase, delivered=delivered))
        self.log_decisions(decisions)

    def log_decisions(self, decisions: list) -> None:
        for packet, decision in decisions:
            self.rt.publish(self.rt.keys.link(packet.src, packet.dst), decision)

    def route_now(self, packet: Packet, received_s: float) -> None:
        """Real time: route one packet at once, if its step is the current one."""
        tick = self.ticks.get(packet.msg.step)
        if tick is None or packet.msg.step < self.step:
            if tick is not None and tick.wall_time_s is not None and tick.period_s is not None:
                self.late.append(received_s - (tick.wall_time_s + tick.period_s))
            return
        self.log_decisions(self.deliver([packet], tick)[1])

    def run(self) -> int:
        rt = self.rt
        rt.open()
        for pattern in (rt.keys.tick, rt.keys.tx_all, rt.keys.done_all, rt.keys.event("world")):
            rt.subscribe(pattern)
        rt.watch_liveliness()
        rt.announce()
        try:
            while not self.finished:
                if not self.pump_until(lambda: self.step in self.ticks or self.finished, time.monotonic() + 3600):
                    continue
                if self.finished:
                    break
                tick = self.ticks[self.step]
                if self.opts.realtime:
                    self.run_realtime_step(tick)
                else:
                    self.route_phase(self.step, UP, tick)
                    self.route_phase(self.step, DOWN, tick)
                self.forget(self.step)
                self.step += 1
            return 0
        except Stopped:
            return 130
        finally:
            rt.close()

    def run_realtime_step(self, tick: Tick) -> None:
        """Packets are routed as they arrive; the step ends at its deadline (or when the next tick comes)."""
        assert tick.wall_time_s is not None and tick.period_s is not None
        end = tick.wall_time_s + tick.period_s
        self.pump_until(
            lambda: self.step + 1 in self.ticks or self.finished, time.monotonic() + max(0.0, end - time.time())
        )
        if self.late:
            self.rt.event("late", CHANNEL, json.dumps({"step": tick.step, "lateness_s": self.late}), step=tick.step)
            self.late = []

    def forget(self, k: int) -> None:
        self.ticks.pop(k, None)
        self.tx.pop(k, None)
        for key in [key for key in self.done if key[0] <= k]:
            del self.done[key]


def _packet_order(key: tuple[str, str, str]) -> tuple[int, int, str]:
    """Route in the simulator's order: by sender (base last), then destination."""
    src, dst, kind = key
    code = lambda node: 1 << 30 if node in (BASE, BROADCAST) else int(node)  # noqa: E731
    return code(src), code(dst), kind


def main(opts: NodeOptions) -> int:
    node = ChannelNode(opts)
    node.rt.install_signal_handlers()
    return node.run()
