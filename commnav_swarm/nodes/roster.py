"""What the node that opens each step (the world) keeps besides its phases: the roster of robots.

It hands out robot ids (``claim/*``: a robot without ``--id`` asks for a free one), waits until the swarm is up
before step 0, drops a robot whose liveliness token disappears or that stays silent past the lockstep clock's bounded
wait (the loss is recorded), readmits a lost robot whose token comes back (restarted, with ``--id`` or claiming the
id that became free) at the next tick where the world last knew it, reports the real-time clock's timing of each
step, and announces the end of the run. Under the real-time clock a report that misses its step is late (its
lateness is recorded in the timing event) and the world keeps the robot where it last knew it.
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable
from typing import Any, Protocol

from commnav_swarm.environment import Environment
from commnav_swarm.nodes.runtime import Inbound, Liveness, NodeRuntime
from commnav_swarm.options import NodeOptions
from commnav_swarm.protocol import events
from commnav_swarm.protocol.keys import BASE, CHANNEL, WORLD, node_robot, robot_node
from commnav_swarm.protocol.messages import RobotReport
from commnav_swarm.roles import world
from commnav_swarm.scenario import Scenario


class RosterNode(Protocol):
    """What the roster reads and calls of the node that owns it (:class:`~commnav_swarm.nodes.phase_node.PhaseNode`)."""

    rt: NodeRuntime
    opts: NodeOptions
    scn: Scenario
    env: Environment
    clock: Any
    state: Any
    step: int
    late: list[float]
    arrived_from: set[str]

    def pump_until(self, done: Callable[[], bool], deadline: float, expect: str | None = None) -> bool: ...

    def deadline(self, step: int, share: float) -> float: ...

    def run_step(self, step: int) -> None: ...

    def settle(self) -> None: ...


class Roster:
    """The world's robots: ids claimed, alive, in the roster, lost and rejoining."""

    def __init__(self, node: RosterNode) -> None:
        self.node = node
        self.alive: set[str] = set()
        self.claimed: dict[str, int] = {}  # claim token → robot id
        self.lock = threading.Lock()  # claims are answered on a Zenoh thread
        self.started = False
        self.done = False  # the run is complete (robots leaving now are not lost)
        self.last_positions: dict[int, tuple[float, float]] = {}  # where each lost robot was last known
        self.rejoining: set[int] = set()  # lost robots whose token is back: into the roster at the next tick

    @property
    def state(self) -> world.WorldState | None:
        return self.node.state

    def robots(self) -> tuple[int, ...]:
        """The roster now (it shrinks when a robot is lost)."""
        return tuple(sorted(self.state.positions_m)) if self.state is not None else ()

    # --- robot ids ---------------------------------------------------------------------------------------------

    def serve_claims(self) -> None:
        rt = self.node.rt
        assert rt.bus is not None
        rt.bus.serve(rt.keys.claim_all, self.answer_claim)

    def answer_claim(self, key: str, _payload: bytes) -> bytes | None:
        """Give the lowest robot id that is neither alive nor already claimed (same token → same id). Once the run
        has started, only the id of a robot that was lost and has not come back is free: a restarted robot rejoins
        under it (at the next tick, where the world last knew it)."""
        token = key.rsplit("/", 1)[-1]
        n = len(self.node.scn.robots)
        with self.lock:
            if token in self.claimed:
                return json.dumps({"robot": self.claimed[token]}).encode()
            taken = set(self.claimed.values()) | {node_robot(a) for a in self.alive if node_robot(a) is not None}
            if self.started:
                taken |= set(range(n)) - set(self.last_positions)
            free = [j for j in range(n) if j not in taken]
            if not free:
                return json.dumps({"error": "no free robot id (the swarm is full)"}).encode()
            self.claimed[token] = free[0]
        self.node.rt.log.info("robot id %d claimed by %s", free[0], token)
        return json.dumps({"robot": free[0]}).encode()

    # --- inputs ------------------------------------------------------------------------------------------------

    def on_liveness(self, item: Liveness) -> None:
        with self.lock:
            (self.alive.add if item.alive else self.alive.discard)(item.node)
        robot = node_robot(item.node)
        if robot is None or self.state is None or self.done:  # robots leave once the run is complete: no loss
            return
        if not item.alive and robot in self.state.positions_m:
            self.lose(robot, "its liveliness token disappeared")
        elif item.alive and robot in self.last_positions:
            self.rejoining.add(robot)
        elif not item.alive:
            self.rejoining.discard(robot)

    def admits(self, item: Inbound) -> bool:
        """A report from a robot not in the roster is rejected."""
        msg = item.msg
        if isinstance(msg, RobotReport) and (self.state is None or msg.robot not in self.state.positions_m):
            self.node.rt.reject("unknown_robot", item.key, f"robot {msg.robot} is not in the roster")
            return False
        return True

    def lose(self, robot: int, why: str) -> None:
        assert self.state is not None
        self.last_positions[robot] = self.state.positions_m[robot]
        with self.lock:  # its id may be claimed again
            self.claimed = {t: j for t, j in self.claimed.items() if j != robot}
        self.node.state = world.without(self.state, robot)
        self.node.rt.log.warning("robot %d lost at step %d: %s", robot, self.node.step, why)
        self.node.rt.event(events.RobotLost(reason=why), robot_node(robot), step=self.node.step)

    def silent(self, nodes: set[str], wait_s: float) -> None:
        """Lockstep: these robots did not report within the bounded wait: they are lost."""
        for robot in sorted(j for j in map(node_robot, nodes) if j is not None):
            self.lose(robot, f"no report within {wait_s:g} s")

    # --- the run -----------------------------------------------------------------------------------------------

    def wait_for_swarm(self) -> list[int]:
        """Wait until channel, base, required nodes and every scenario robot are alive (or the join timeout)."""
        node, opts = self.node, self.node.opts
        needed = {CHANNEL, BASE, *opts.require}
        robots = {robot_node(j) for j in range(len(node.scn.robots))}

        def alive() -> set[str]:
            with self.lock:
                return set(self.alive)

        node.pump_until(lambda: needed | robots <= alive(), time.monotonic() + opts.join_timeout_s)
        with self.lock:
            self.started = True  # from here on, no more ids are handed out
            present_nodes = set(self.alive)
        missing_nodes = needed - present_nodes
        if missing_nodes:
            raise RuntimeError(f"nodes never came up within {opts.join_timeout_s:g} s: {sorted(missing_nodes)}")
        present = sorted(node_robot(n) for n in present_nodes & robots)
        if not present:
            raise RuntimeError("no robot joined the swarm")
        for j in sorted(set(range(len(node.scn.robots))) - set(present)):
            node.rt.event(events.RobotMissing(), robot_node(j), step=0)
        return present  # type: ignore[return-value]

    def readmit(self) -> None:
        """Put robots that were lost and are alive again back into the roster, where the world last knew them."""
        assert self.state is not None
        for robot in sorted(self.rejoining):
            position = self.last_positions.pop(robot)
            self.node.state = world.with_positions(self.state, {**self.state.positions_m, robot: position})
            self.node.rt.log.info("robot %d rejoins at step %d", robot, self.node.step)
            rejoined = events.RobotRejoined(position_m=(float(position[0]), float(position[1])))
            self.node.rt.event(rejoined, robot_node(robot), step=self.node.step)
        self.rejoining.clear()

    def timing(self, step: int) -> None:
        """Real time: how step ``step`` went — reports on time and missing, late ones of earlier steps, how late
        the world is against its own clock."""
        node = self.node
        on_time = {node_robot(n) for n in node.arrived_from}
        node.rt.event(
            events.Timing(
                step=step,
                reports_on_time=len(on_time),
                reports_missing=len(set(self.robots()) - on_time),
                late_reports_s=[round(x, 6) for x in node.late],
                tick_lag_s=round(time.time() - node.deadline(step, 1.0), 6),
            ),
            step=step,
        )

    def run(self) -> int:
        """The world's run: wait for the swarm, then every step (readmissions first), then the end of the run."""
        node, rt = self.node, self.node.rt
        present = self.wait_for_swarm()
        node.state = world.start(node.env.geometry, node.env.timeline, present)
        rt.log.info("starting %d steps with robots %s (%s clock)", node.scn.steps, present, node.opts.clock)
        node.clock.begin()
        for k in range(node.scn.steps):
            node.step = k
            self.readmit()
            node.run_step(k)
        self.done = True
        rt.publish(rt.keys.event(WORLD), world.run_complete(node.env.timeline))
        rt.log.info("run complete")
        node.settle()  # reports still on the way (late ones in real time) are relayed to the recorder on close
        return 0
