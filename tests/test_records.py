"""The roles read immutable records, not the Environment, and a step returns new state without changing the old."""

from __future__ import annotations

import ast
from pathlib import Path

from commnav_swarm import roles, scenario
from commnav_swarm.environment import Environment
from commnav_swarm.protocol.keys import BASE, robot_node
from commnav_swarm.protocol.messages import Measurement
from commnav_swarm.protocol.packets import Packet
from commnav_swarm.roles import base

PACKAGE = Path(roles.__file__).parents[1]
RECORD_READERS = [*sorted((PACKAGE / "roles").glob("*.py")), PACKAGE / "control" / "harness.py", PACKAGE / "belief.py"]


def test_no_role_and_neither_the_harness_nor_the_learner_takes_the_environment() -> None:
    """docs/design.md, *Roles take records*: nothing below the simulator and the nodes imports the Environment or
    has a parameter of that type or name."""
    for path in RECORD_READERS:
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                assert node.module != "commnav_swarm.environment", f"{path.name} imports the Environment"
            elif isinstance(node, ast.arg):
                annotation = ast.unparse(node.annotation) if node.annotation is not None else ""
                assert node.arg != "env" and "Environment" not in annotation, f"{path.name}: parameter {node.arg}"


def _uplinks(s: scenario.Scenario, k: int) -> list[Packet]:
    """Every robot's measurement at step k, arrived with an SNR (what the learner samples)."""
    out = []
    for j, r in enumerate(s.robots):
        msg = Measurement(step=k, sender=robot_node(j), robot=j, position_m=r.position_m, z_m=s.target.position_m)
        out.append(Packet(robot_node(j), BASE, msg, 20.0 + j))
    return out


def test_a_base_step_returns_its_learner_and_leaves_the_state_it_was_given_as_it_was() -> None:
    """Learned knowledge: stepping the same state twice gives the same map and estimate (a state is a value, so a
    retried or replayed step cannot learn its samples twice), and the new state holds the learner that took them."""
    s = scenario.load("fig4", ["channel.knowledge=learned"])
    env = Environment.build(s)
    records = (env.sensing, env.channel, env.control, env.knowledge)
    k = s.channel.learning.update_every
    start = base.start(env.sensing, env.knowledge, env.geometry)
    assert start.learner is not None
    seen = start.learner.seen
    first, estimate, _ = base.step(start, k, _uplinks(s, k), *records)
    again, estimate_again, _ = base.step(start, k, _uplinks(s, k), *records)
    assert start.learner.seen == seen and start.learner.belief.version == 0  # the old state is as it was
    assert first.learner is not None and again.learner is not None
    assert first.learner.seen == seen + len(s.robots)  # the new state holds the samples it took
    assert first.published is not None and first.published.version == 1
    assert first.published == again.published and estimate == estimate_again
