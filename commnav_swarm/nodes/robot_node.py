"""A robot process: senses the target, talks only through the channel proxy, moves.

Subscribes: ``tick``, ``rx/<j>`` (its Inbox: controls and beacons the proxy delivered), ``event/world``.
Publishes: ``tx/<j>`` (its Outbox: measurement or local estimate for the base, beacons), ``report/<j>``.

Lockstep: after sensing it waits for its Inbox of the step (bounded by the phase timeout), then acts. Real time: it
acts at 80 % of the step period with whatever has arrived; later packets are late, and their lateness is recorded.
"""

from __future__ import annotations

import json
import time
import uuid

from commnav_swarm.keys import WORLD, robot_node
from commnav_swarm.messages import Inbox, Tick
from commnav_swarm.nodes.common import ACT_SHARE, NodeLoop, NodeOptions, step_ok
from commnav_swarm.nodes.runtime import Inbound, Liveness, NodeRuntime, Stopped
from commnav_swarm.packet import Packet, outbox
from commnav_swarm.roles import channel, robot
from commnav_swarm.runs import prepare


class RobotNode(NodeLoop):
    def __init__(self, opts: NodeOptions, robot_id: int | None) -> None:
        self.opts = opts
        self.scn, self.env = prepare(
            opts.scenario, list(opts.overrides), robots=opts.robots, disc_cache=opts.disc_cache
        )
        self.robot_id = robot_id
        name = "unclaimed" if robot_id is None else robot_node(robot_id)
        self.rt = NodeRuntime("robot", name, opts.keys, opts.zenoh, len(self.scn.robots))
        self.ticks: dict[int, Tick] = {}
        self.inboxes: dict[int, list[Packet]] = {}
        self.complete: set[int] = set()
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
            if self.rt.stop.wait(0.2):  # no world yet: it answers as soon as it is up
                raise Stopped

    def handle(self, item: Inbound | Liveness) -> None:
        if isinstance(item, Liveness):
            return
        msg, key = item.msg, item.key
        if key == self.rt.keys.tick:
            if step_ok(self.rt, key, msg.step, self.step):
                self.ticks[msg.step] = msg
        elif key == self.rt.keys.event(WORLD):
            self.finished |= msg.event == "run_complete"
        elif isinstance(msg, Inbox):
            self.take_inbox(item, msg)

    def take_inbox(self, item: Inbound, msg: Inbox) -> None:
        me = robot_node(self.robot_id)
        if self.opts.realtime and msg.step < self.step:
            self.late.append(item.received_s - self.act_deadline(self.ticks.get(msg.step)))
        elif step_ok(self.rt, item.key, msg.step, self.step):
            if msg.step in self.complete:
                self.rt.reject("duplicate", item.key, f"second inbox for step {msg.step}")
                return
            self.inboxes.setdefault(msg.step, []).extend(channel.inbox_packets(msg, me))
            if not self.opts.realtime:
                self.complete.add(msg.step)

    def act_deadline(self, tick: Tick | None) -> float:
        if tick is None or tick.wall_time_s is None or tick.period_s is None:
            return 0.0
        return tick.wall_time_s + ACT_SHARE * tick.period_s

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
            for pattern in (rt.keys.tick, rt.keys.rx(me), rt.keys.event(WORLD)):
                rt.subscribe(pattern)
            rt.announce()
            state = robot.start(self.env, self.robot_id)
            while self.next_step():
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
        state, packets = robot.sense(state, tick, self.env)
        rt.publish(rt.keys.tx(me), outbox(k, me, "sense", packets))
        if self.opts.realtime:
            self.pump_until(lambda: False, time.monotonic() + max(0.0, self.act_deadline(tick) - time.time()))
            if self.late:
                rt.event("late", me, json.dumps({"step": k, "lateness_s": [round(x, 6) for x in self.late]}), step=k)
                self.late = []
        elif not self.pump_until(lambda: k in self.complete, time.monotonic() + self.opts.phase_timeout_s):
            rt.event("phase_timeout", me, f"acting at step {k} without the proxy's delivery", step=k)
        state, report = robot.act(state, tick, self.inboxes.pop(k, []), self.env)
        rt.publish(rt.keys.report(self.robot_id), report)
        self.complete.discard(k)
        return state


def main(opts: NodeOptions, robot_id: int | None) -> int:
    node = RobotNode(opts, robot_id)
    node.rt.install_signal_handlers()
    try:
        return node.run()
    except RuntimeError as exc:
        node.rt.log.error("%s", exc)
        return 2
