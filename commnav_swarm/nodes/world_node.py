"""The world process: owns the clock, the true target and the roster; hands out robot ids.

Subscribes: ``report/*`` (robots' new positions), liveliness ``alive/*``.
Publishes: ``tick`` (opens each step), ``event/world`` (robot joined/lost, timing, run_complete), ``log/world``
(before each tick, the reports of the step before, relayed to the recorder).
Serves: ``claim/*`` (a robot without ``--id`` asks for a free one).

Lockstep: tick k is published once every live robot has reported step k − 1 (a robot whose token disappears, or
that stays silent past the bounded wait, is dropped from the roster and the loss recorded). A lost robot whose token
comes back (restarted, with ``--id`` or claiming the id that became free) rejoins the roster at the next tick.
Real time: ticks follow the wall clock at ``rate_hz``; a report that misses its tick is late (its lateness is
recorded) and the world keeps the robot where it last knew it (the robot adopts that position from the next tick).
"""

from __future__ import annotations

import json
import threading
import time

import msgspec

from commnav_swarm import events
from commnav_swarm.keys import BASE, CHANNEL, WORLD, node_robot, robot_node
from commnav_swarm.messages import RobotReport
from commnav_swarm.nodes.common import SETTLE_S, NodeLoop, NodeOptions, main_of
from commnav_swarm.nodes.runtime import Inbound, Liveness
from commnav_swarm.roles import world


class WorldNode(NodeLoop):
    role = "world"

    def __init__(self, opts: NodeOptions) -> None:
        super().__init__(opts, WORLD)
        self.alive: set[str] = set()
        self.claimed: dict[str, int] = {}  # claim token → robot id
        self.lock = threading.Lock()  # claims are answered on a Zenoh thread
        self.started = False
        self.done = False  # the run is complete (robots leaving now are not lost)
        self.reports: dict[int, RobotReport] = {}
        self.state: world.WorldState | None = None
        self.period_s = 1.0 / opts.rate_hz if opts.rate_hz else self.scn.dt_s
        self.t0 = 0.0
        self.last_positions: dict[int, tuple[float, float]] = {}  # where each lost robot was last known
        self.rejoining: set[int] = set()  # lost robots whose token is back: into the roster at the next tick

    # --- robot ids ---------------------------------------------------------------------------------------------

    def answer_claim(self, key: str, _payload: bytes) -> bytes | None:
        """Give the lowest robot id that is neither alive nor already claimed (same token → same id). Once the run
        has started, only the id of a robot that was lost and has not come back is free: a restarted robot rejoins
        under it (at the next tick, where the world last knew it)."""
        token = key.rsplit("/", 1)[-1]
        with self.lock:
            if token in self.claimed:
                return json.dumps({"robot": self.claimed[token]}).encode()
            taken = set(self.claimed.values()) | {node_robot(n) for n in self.alive if node_robot(n) is not None}
            if self.started:
                taken |= set(range(len(self.scn.robots))) - set(self.last_positions)
            free = [j for j in range(len(self.scn.robots)) if j not in taken]
            if not free:
                return json.dumps({"error": "no free robot id (the swarm is full)"}).encode()
            self.claimed[token] = free[0]
        self.rt.log.info("robot id %d claimed by %s", free[0], token)
        return json.dumps({"robot": free[0]}).encode()

    # --- inputs ------------------------------------------------------------------------------------------------

    def on_liveness(self, item: Liveness) -> None:
        with self.lock:
            (self.alive.add if item.alive else self.alive.discard)(item.node)
        robot = node_robot(item.node)
        if robot is None or self.state is None:
            return
        if self.done:  # robots leave once the run is complete: no loss
            return
        if not item.alive and robot in self.state.positions_m:
            self.lose(robot, "its liveliness token disappeared")
        elif item.alive and robot in self.last_positions:
            self.rejoining.add(robot)
        elif not item.alive:
            self.rejoining.discard(robot)

    def on_message(self, item: Inbound) -> None:
        msg = item.msg
        if not isinstance(msg, RobotReport):
            return
        if self.state is None or msg.robot not in self.state.positions_m:
            self.rt.reject("unknown_robot", item.key, f"robot {msg.robot} is not in the roster")
        elif msg.step == self.step:
            self.reports[msg.robot] = msg
        elif self.opts.realtime and msg.step < self.step:
            self.late.append(time.time() - self.tick_deadline(msg.step))
        else:
            self.rt.reject(
                "stale_step" if msg.step < self.step else "future_step",
                item.key,
                f"report for step {msg.step} during step {self.step}",
            )

    def lose(self, robot: int, why: str) -> None:
        assert self.state is not None
        self.last_positions[robot] = self.state.positions_m[robot]
        with self.lock:  # its id may be claimed again
            self.claimed = {t: j for t, j in self.claimed.items() if j != robot}
        self.state = world.without(self.state, robot)
        self.reports.pop(robot, None)
        self.rt.log.warning("robot %d lost at step %d: %s", robot, self.step, why)
        self.rt.event(events.RobotLost(reason=why), robot_node(robot), step=self.step)

    # --- the run -----------------------------------------------------------------------------------------------

    def wait_for_swarm(self) -> list[int]:
        """Wait until channel, base, required nodes and every scenario robot are alive (or the join timeout)."""
        needed = {CHANNEL, BASE, *self.opts.require}
        robots = {robot_node(j) for j in range(len(self.scn.robots))}

        def alive() -> set[str]:
            with self.lock:
                return set(self.alive)

        self.pump_until(lambda: needed | robots <= alive(), time.monotonic() + self.opts.join_timeout_s)
        with self.lock:
            self.started = True  # from here on, no more ids are handed out
            present_nodes = set(self.alive)
        missing_nodes = needed - present_nodes
        if missing_nodes:
            raise RuntimeError(f"nodes never came up within {self.opts.join_timeout_s:g} s: {sorted(missing_nodes)}")
        present = sorted(node_robot(n) for n in present_nodes & robots)
        if not present:
            raise RuntimeError("no robot joined the swarm")
        for j in sorted(set(range(len(self.scn.robots))) - set(present)):
            self.rt.event(events.RobotMissing(), robot_node(j), step=0)
        return present

    def readmit(self) -> None:
        """Put robots that were lost and are alive again back into the roster, where the world last knew them."""
        assert self.state is not None
        for robot in sorted(self.rejoining):
            position = self.last_positions.pop(robot)
            positions = {**self.state.positions_m, robot: position}
            self.state = world.WorldState(self.state.step, self.state.target_m, dict(sorted(positions.items())))
            self.rt.log.info("robot %d rejoins at step %d", robot, self.step)
            self.rt.event(
                events.RobotRejoined(position_m=(float(position[0]), float(position[1]))),
                robot_node(robot),
                step=self.step,
            )
        self.rejoining.clear()

    def tick_deadline(self, step: int) -> float:
        return self.t0 + (step + 1) * self.period_s

    def run_node(self) -> int:
        rt = self.rt
        bus = rt.open()
        rt.subscribe_inputs()
        rt.watch_liveliness()
        bus.serve(rt.keys.claim_all, self.answer_claim)
        rt.announce()
        present = self.wait_for_swarm()
        self.state = world.start(self.env, present)
        rt.log.info("starting %d steps with robots %s (%s clock)", self.scn.steps, present, self.opts.clock)
        self.t0 = time.time()
        for k in range(self.scn.steps):
            self.step = k
            self.reports = {}
            self.readmit()
            tick = world.tick(self.state, self.env)
            if self.opts.realtime:
                tick = msgspec.structs.replace(tick, wall_time_s=self.t0 + k * self.period_s, period_s=self.period_s)
            rt.flush_relay(max(k - 1, 0))  # step k − 1's reports reach the recorder before tick k
            rt.publish(rt.keys.tick, tick)
            self.close_step(k)
        rt.flush_relay(self.scn.steps - 1)
        self.done = True
        rt.publish(rt.keys.event(WORLD), world.run_complete(self.env))
        rt.log.info("run complete")

        def robots_left() -> bool:
            with self.lock:
                return not any(node_robot(n) is not None for n in self.alive)

        # Reports still on the way (late ones under the real-time clock) are relayed to the recorder on close.
        self.pump_until(robots_left, time.monotonic() + SETTLE_S)
        return 0

    def close_step(self, k: int) -> None:
        """Collect step k's reports (lockstep: all live robots; real time: until the next tick), then advance."""
        assert self.state is not None

        def roster() -> set[int]:  # re-read: losses shrink it while waiting
            assert self.state is not None
            return set(self.state.positions_m)

        if self.opts.realtime:
            deadline_wall = self.tick_deadline(k)
            self.pump_until(lambda: False, time.monotonic() + max(0.0, deadline_wall - time.time()))
            on_time = set(self.reports)
            self.rt.event(
                events.Timing(
                    step=k,
                    reports_on_time=len(on_time),
                    reports_missing=len(roster() - on_time),
                    late_reports_s=[round(x, 6) for x in self.late],
                    tick_lag_s=round(time.time() - deadline_wall, 6),
                ),
                step=k,
            )
            self.late = []
            self.state = world.advance(self.state, self.reports, self.env, keep_missing=True)
            return
        if not self.pump_until(lambda: roster() <= set(self.reports), time.monotonic() + self.wait_s):
            for robot in sorted(roster() - set(self.reports)):
                self.lose(robot, f"no report within {self.wait_s:g} s")
        self.state = world.advance(self.state, self.reports, self.env)


main = main_of(WorldNode)
