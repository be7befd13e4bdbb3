"""A robot process: senses the target, talks only through the channel proxy, moves.

Subscribes: ``tick``, ``rx/<j>/**`` (controls and beacons the proxy delivered), ``done/channel``, ``event/world``.
Publishes: ``tx/<j>/...`` (measurement or local estimate to the base; beacons), ``done/<j>``, ``report/<j>``.

Lockstep: after sensing it waits for the proxy's two route markers of the step and for exactly the packets they
announce for this robot (bounded by the phase timeout), then acts. Real time: it acts at 80 % of the step period with
whatever has arrived; later packets are late, and their lateness is recorded.
"""

from __future__ import annotations

import json
import time
import uuid

from commnav_swarm.keys import CHANNEL, WORLD, robot_node
from commnav_swarm.messages import PhaseDone, Tick
from commnav_swarm.nodes.common import ACT_SHARE, NodeOptions, step_ok
from commnav_swarm.nodes.runtime import Inbound, Liveness, NodeRuntime, Stopped
from commnav_swarm.packet import Packet
from commnav_swarm.roles import robot
from commnav_swarm.runs import prepare


class RobotNode:
    def __init__(self, opts: NodeOptions, robot_id: int | None) -> None:
        self.opts = opts
        self.scn, self.env = prepare(opts.scenario, list(opts.overrides))
        self.robot_id = robot_id
        name = "unclaimed" if robot_id is None else robot_node(robot_id)
        self.rt = NodeRuntime("robot", name, opts.keys, opts.zenoh, len(self.scn.robots))
        self.ticks: dict[int, Tick] = {}
        self.rx: dict[int, dict[tuple[str, str], Packet]] = {}
        self.route_done: dict[tuple[int, str], PhaseDone] = {}
        self.finished = False
        self.step = 0
        self.late: list[float] = []

    def claim_id(self) -> int:
        """Ask the world for a free robot id (retrying until the world answers)."""
        assert self.rt.bus is not None
        token = uuid.uuid4().hex
        while True:
            if self.rt.stop.is_set():
                raise Stopped
            for reply in self.rt.bus.ask(self.rt.keys.claim(token), b"", timeout_s=1.0):
                answer = json.loads(reply)
                if "robot" in answer:
                    return int(answer["robot"])
                raise RuntimeError(f"the world refused an id: {answer.get('error')}")
            time.sleep(0.2)  # no world yet: it answers as soon as it is up

    def handle(self, item: Inbound | Liveness) -> None:
        if isinstance(item, Liveness):
            return
        msg, key = item.msg, item.key
        if key == self.rt.keys.tick:
            if step_ok(self.rt, key, msg.step, self.step):
                self.ticks[msg.step] = msg
        elif key == self.rt.keys.event(WORLD):
            self.finished |= msg.event == "run_complete"
        elif key == self.rt.keys.done(CHANNEL):
            if msg.phase in ("route_up", "route_down") and step_ok(self.rt, key, msg.step, self.step):
                self.route_done[(msg.step, msg.phase)] = msg
        else:
            self.take_packet(item)

    def take_packet(self, item: Inbound) -> None:
        parsed = self.rt.keys.parse_packet(item.key)
        assert parsed is not None and parsed[0] == "rx"
        _, _dst, src, kind = parsed
        msg = item.msg
        if self.opts.realtime and msg.step < self.step:
            self.late.append(item.received_s - self.act_deadline(self.ticks.get(msg.step)))
        elif step_ok(self.rt, item.key, msg.step, self.step):
            box = self.rx.setdefault(msg.step, {})
            if (src, kind) in box:
                self.rt.reject("duplicate", item.key, f"second {kind} from {src} in step {msg.step}")
            else:
                box[(src, kind)] = Packet(src, robot_node(self.robot_id), kind, msg)

    def act_deadline(self, tick: Tick | None) -> float:
        if tick is None or tick.wall_time_s is None or tick.period_s is None:
            return 0.0
        return tick.wall_time_s + ACT_SHARE * tick.period_s

    def pump_until(self, done, deadline: float) -> bool:
        while not done():
            item = self.rt.next(deadline - time.monotonic())
            if item is None:
                return done()
            self.handle(item)
        return True

    def expected_rx(self, k: int) -> int | None:
        """Packets the proxy announced for this robot in step k, once both route markers are in."""
        markers = [self.route_done.get((k, phase)) for phase in ("route_up", "route_down")]
        if None in markers:
            return None
        me = robot_node(self.robot_id)
        return sum(m.delivered.get(me, 0) for m in markers if m is not None)

    def run(self) -> int:
        rt = self.rt
        rt.open()
        try:
            if self.robot_id is None:
                self.robot_id = self.claim_id()
                rt.rename(robot_node(self.robot_id))
            if not 0 <= self.robot_id < len(self.scn.robots):
                raise RuntimeError(f"robot id {self.robot_id} is not in the scenario (0..{len(self.scn.robots) - 1})")
            me = robot_node(self.robot_id)
            for pattern in (rt.keys.tick, rt.keys.rx_for(me), rt.keys.done(CHANNEL), rt.keys.event(WORLD)):
                rt.subscribe(pattern)
            rt.announce()
            state = robot.start(self.env, self.robot_id)
            while not self.finished:
                if not self.pump_until(lambda: self.step in self.ticks or self.finished, time.monotonic() + 3600):
                    continue
                if self.finished:
                    break
                tick = self.ticks.pop(self.step)
                if self.robot_id not in tick.robots:
                    rt.log.warning("dropped from the roster at step %d; leaving", tick.step)
                    return 3
                state = self.do_step(state, tick)
                self.step += 1
            return 0
        except Stopped:
            return 130
        finally:
            rt.close()

    def do_step(self, state: robot.RobotState, tick: Tick) -> robot.RobotState:
        rt, k, me = self.rt, tick.step, robot_node(self.robot_id)
        state, outbox = robot.sense(state, tick, self.env)
        for p in outbox:
            rt.publish(rt.keys.tx(p.src, p.dst, p.kind), p.msg)
        if not self.opts.realtime:
            rt.publish(rt.keys.done(me), PhaseDone(step=k, sender=me, phase="sense", sent=len(outbox)))

            def all_in() -> bool:
                n = self.expected_rx(k)
                return n is not None and len(self.rx.get(k, {})) >= n

            if not self.pump_until(all_in, time.monotonic() + self.opts.phase_timeout_s):
                rt.event("phase_timeout", me, f"acting at step {k} without the proxy's full delivery", step=k)
        else:
            self.pump_until(lambda: False, time.monotonic() + max(0.0, self.act_deadline(tick) - time.time()))
            if self.late:
                rt.event("late", me, json.dumps({"step": k, "lateness_s": [round(x, 6) for x in self.late]}), step=k)
                self.late = []
        inbox = list(self.rx.pop(k, {}).values())
        state, report = robot.act(state, tick, inbox, self.env)
        rt.publish(rt.keys.report(self.robot_id), report)
        for old in [s for s in self.route_done if s[0] <= k]:
            del self.route_done[old]
        return state


def main(opts: NodeOptions, robot_id: int | None) -> int:
    node = RobotNode(opts, robot_id)
    node.rt.install_signal_handlers()
    try:
        return node.run()
    except RuntimeError as exc:
        node.rt.log.error("%s", exc)
        return 2
