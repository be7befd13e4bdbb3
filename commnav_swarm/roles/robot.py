"""The robot role: sense the target (Eq. 4–8), talk through the channel, move (Eq. 2).

* sense: measure the true target with the noise of Eq. 5–8. Centralized: send the raw measurement to the base.
  Decentralized: update the local information filter, send its posterior to the base and a beacon to the others.
* act: centralized — apply the control the base sent, or search randomly if none arrived; decentralized — descend
  the robot's own navigation function (Eq. 18) over the neighbours whose beacons arrived, with a step made safe by
  backtracking (:func:`commnav_swarm.model.navigation.safe_step`). Every step passes the safety shield
  (:mod:`commnav_swarm.model.motion`), which reads the true positions of nearby bodies from the Tick as a
  proximity sensor would; the report says whether it had to shorten the step.

Learned knowledge: a robot plans and shields with the latest map the base sent it whose disc holds it
(:func:`commnav_swarm.belief.adopt`); a lost map packet leaves it with the map it had.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from commnav_swarm.belief import Knowledge, adopt, learned_belief
from commnav_swarm.control import harness
from commnav_swarm.map_belief import Belief
from commnav_swarm.model import filter as info_filter
from commnav_swarm.model.filter import InfoState
from commnav_swarm.model.motion import random_search_step, robots_within_reach, shielded_step
from commnav_swarm.model.sensing import measure, noise_covariance
from commnav_swarm.protocol.keys import BASE, BROADCAST, robot_node
from commnav_swarm.protocol.messages import Beacon, Control, LocalEstimate, MapEstimate, Measurement, RobotReport, Tick
from commnav_swarm.protocol.packets import Packet
from commnav_swarm.roles import records
from commnav_swarm.roles.records import Geometry, Sensing

Point = tuple[float, float]


@dataclass(frozen=True, slots=True)
class RobotState:
    """q_j[k], in the decentralized mode the local filter's posterior after the last sense, and the map and safe
    disc the robot plans with (None: the run's fixed ones, :attr:`Knowledge.belief`)."""

    robot: int
    position_m: Point
    local: InfoState | None
    belief: Belief | None = None


def start(geometry: Geometry, sensing: Sensing, robot: int) -> RobotState:
    """Robot ``robot`` before step 0: at its start, with the common prior as its local filter (decentralized)."""
    local = sensing.prior if sensing.mode == "decentralized" else None
    return RobotState(robot, geometry.robot_starts_m[robot], local)


def receive_map(s: RobotState, inbox: list[Packet], knowledge: Knowledge, geometry: Geometry) -> RobotState:
    """The state after this step's map packets (the base's, naming this robot), if any arrived."""
    maps = [p.msg for p in inbox if isinstance(p.msg, MapEstimate) and p.src == BASE and p.msg.robot == s.robot]
    if not maps:
        return s
    current = knowledge.belief if s.belief is None else s.belief
    received = learned_belief(knowledge, max(maps, key=lambda m: m.version))
    chosen = adopt(current, received, s.position_m, float(geometry.robot_radii_m[s.robot]))
    return s if chosen is current else replace(s, belief=chosen)


def sense(
    s: RobotState, tick: Tick, sensing: Sensing, geometry: Geometry, *, ahead: bool = False
) -> tuple[RobotState, list[Packet]]:
    """Measure x[k] and emit step k's uplink packets (and beacons when decentralized), k the tick's step; ``ahead``:
    step k+1's, measuring the x[k+1] the tick carries (a robot that has just acted on step k senses the next step
    at once, from its new position, without waiting for the next tick)."""
    k = tick.step + 1 if ahead else tick.step
    truth = tick.next_target_m if ahead else tick.target_m
    assert truth is not None  # the edge check rejects a tick without it (a world of an earlier version)
    me = robot_node(s.robot)
    q = np.asarray(s.position_m)
    z_m = measure(q, np.asarray(truth), sensing.params, sensing.seed, s.robot, k)
    if s.local is None:
        msg = Measurement(step=k, sender=me, robot=s.robot, position_m=s.position_m, z_m=z_m)
        return s, [Packet(me, BASE, msg)]
    predicted = info_filter.predict_for_step(s.local, k, sensing.A, sensing.Q_m2)
    R = noise_covariance(q, predicted.mean_m, sensing.params)  # built from the robot's own estimate
    local = info_filter.update(predicted, [(np.asarray(z_m), R)])
    info = LocalEstimate(
        step=k,
        sender=me,
        robot=s.robot,
        position_m=s.position_m,
        y=_point(local.y),
        Y=((float(local.Y[0, 0]), float(local.Y[0, 1])), (float(local.Y[1, 0]), float(local.Y[1, 1]))),
    )
    beacon = Beacon(
        step=k, sender=me, robot=s.robot, position_m=s.position_m, radius_m=float(geometry.robot_radii_m[s.robot])
    )
    state = replace(s, local=local)
    return state, [Packet(me, BASE, info), Packet(me, BROADCAST, beacon)]


def act(
    s: RobotState, tick: Tick, inbox: list[Packet], control: records.Control, geometry: Geometry, knowledge: Knowledge
) -> tuple[RobotState, RobotReport]:
    """Move once from what was delivered this step, through the safety shield, and report q_j[k+1]."""
    k = tick.step
    s = receive_map(s, inbox, knowledge, geometry)
    neighbours: tuple[int, ...] = ()
    if s.local is None:
        controls = [p.msg for p in inbox if isinstance(p.msg, Control) and p.src == BASE and p.msg.robot == s.robot]
        controlled = bool(controls)
        u = controls[-1].u_m if controlled else random_search_step(control.seed, s.robot, k, control.search_step_m)
        estimate = None
    else:
        beacons = {p.msg.robot: p.msg for p in inbox if isinstance(p.msg, Beacon) and p.msg.robot != s.robot}
        neighbours = tuple(sorted(beacons))
        u = _decentralized_control(s, beacons, control, k)
        controlled = True
        mean = s.local.mean_m
        estimate = _point(mean)
    radii = geometry.robot_radii
    step_m = (float(u[0]), float(u[1]))
    others = robots_within_reach(s.position_m, radii[s.robot], step_m, s.robot, tick.robots, tick.positions_m, radii)
    shield = control.shield.world if s.belief is None else control.shield.world_for(s.belief.disc)
    dx, dy = shielded_step(
        s.position_m,
        radii[s.robot],
        step_m,
        others,
        geometry.obstacle_discs,
        (float(shield.disc_center_m[0]), float(shield.disc_center_m[1])),
        shield.disc_radius_m,
    )
    new_q = (s.position_m[0] + dx, s.position_m[1] + dy)
    shielded = (dx, dy) != step_m
    report = RobotReport(
        step=k,
        sender=robot_node(s.robot),
        robot=s.robot,
        position_m=new_q,
        controlled=controlled,
        neighbours=neighbours,
        estimate_m=estimate,
        shielded=shielded,
    )
    return replace(s, position_m=new_q), report


def _decentralized_control(s: RobotState, beacons: dict[int, Beacon], control: records.Control, k: int) -> np.ndarray:
    """u_j from the scenario's controller for this robot alone (``paper-nf``: its own navigation function φ_j,
    Eq. 18, at its local estimate x̂_j[k|k]), knowing itself and the neighbours whose beacons arrived."""
    assert s.local is not None
    positions = {s.robot: s.position_m, **{j: b.position_m for j, b in beacons.items()}}
    radii = {j: b.radius_m for j, b in beacons.items()}
    neighbours = tuple(sorted(beacons))
    obs = harness.observe(control.frame, k, (s.robot,), positions, s.local, neighbours, radii, belief=s.belief)
    u = harness.plan(control.controller, obs, control.shield, control.name)
    return np.zeros(2) if u is None else u[0]


def _point(v: np.ndarray) -> Point:
    return (float(v[0]), float(v[1]))
