"""The base-station process: fuses what the proxy delivered and (centralized) sends every connected robot its control.

Subscribes: ``tick``, ``rx/base/**`` (measurements or local estimates), ``done/channel``, ``event/world``.
Publishes: ``estimate``, ``tx/base/<j>/ctrl``, ``done/base``.

Lockstep: it fuses step k once the proxy's up-route marker is in and exactly the packets it announced for the base
have arrived (bounded by the phase timeout). Real time: it fuses at 40 % of the step period with what has arrived.
"""

from __future__ import annotations

import json
import time

from commnav_swarm.keys import BASE, CHANNEL, WORLD, node_robot
from commnav_swarm.messages import PhaseDone, Tick
from commnav_swarm.nodes.common import FUSE_SHARE, NodeOptions, step_ok
from commnav_swarm.nodes.runtime import Inbound, Liveness, NodeRuntime, Stopped
from commnav_swarm.packet import Packet
from commnav_swarm.roles import base
from commnav_swarm.runs import prepare


class BaseNode:
    def __init__(self, opts: NodeOptions) -> None:
        self.opts = opts
        self.scn, self.env = prepare(opts.scenario, list(opts.overrides))
        self.rt = NodeRuntime("base", BASE, opts.keys, opts.zenoh, len(self.scn.robots))
        self.ticks: dict[int, Tick] = {}
        self.rx: dict[int, dict[tuple[str, str], Packet]] = {}
        self.route_up: dict[int, PhaseDone] = {}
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
        elif key == keys.done(CHANNEL):
            if msg.phase == "route_up" and step_ok(self.rt, key, msg.step, self.step):
                self.route_up[msg.step] = msg
        else:
            self.take_packet(item)

    def take_packet(self, item: Inbound) -> None:
        parsed = self.rt.keys.parse_packet(item.key)
        assert parsed is not None and parsed[0] == "rx"
        _, _dst, src, kind = parsed
        msg = item.msg
        if node_robot(src) is None or kind not in ("meas", "info"):
            self.rt.reject("unexpected_packet", item.key, f"{kind} from {src} is not an uplink")
        elif self.opts.realtime and msg.step < self.step:
            tick = self.ticks.get(msg.step)
            if tick is not None and tick.wall_time_s is not None:
                self.late.append(item.received_s - (tick.wall_time_s + FUSE_SHARE * tick.period_s))
        elif step_ok(self.rt, item.key, msg.step, self.step):
            box = self.rx.setdefault(msg.step, {})
            if (src, kind) in box:
                self.rt.reject("duplicate", item.key, f"second {kind} from {src} in step {msg.step}")
            else:
                box[(src, kind)] = Packet(src, BASE, kind, msg)

    def pump_until(self, done, deadline: float) -> bool:
        while not done():
            item = self.rt.next(deadline - time.monotonic())
            if item is None:
                return done()
            self.handle(item)
        return True

    def run(self) -> int:
        rt = self.rt
        rt.open()
        for pattern in (rt.keys.tick, rt.keys.rx_for(BASE), rt.keys.done(CHANNEL), rt.keys.event(WORLD)):
            rt.subscribe(pattern)
        rt.announce()
        state = base.start(self.env)
        try:
            while not self.finished:
                if not self.pump_until(lambda: self.step in self.ticks or self.finished, time.monotonic() + 3600):
                    continue
                if self.finished:
                    break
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
        else:

            def all_in() -> bool:
                marker = self.route_up.get(k)
                return marker is not None and len(self.rx.get(k, {})) >= marker.delivered.get(BASE, 0)

            if not self.pump_until(all_in, time.monotonic() + self.opts.phase_timeout_s):
                rt.event("phase_timeout", BASE, f"fusing step {k} without the proxy's full delivery", step=k)
        inbox = list(self.rx.pop(k, {}).values())
        state, estimate, downlink = base.step(state, k, inbox, self.env)
        rt.publish(rt.keys.estimate, estimate)
        for p in downlink:
            rt.publish(rt.keys.tx(p.src, p.dst, p.kind), p.msg)
        if not self.opts.realtime:
            rt.publish(rt.keys.done(BASE), PhaseDone(step=k, sender=BASE, phase="fuse", sent=len(downlink)))
        self.route_up.pop(k, None)
        return state


def main(opts: NodeOptions) -> int:
    node = BaseNode(opts)
    node.rt.install_signal_handlers()
    return node.run()
