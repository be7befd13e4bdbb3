"""The step is written once, as data: the phase table agrees with the protocol's key table, the compose file's
services are the role table's, no node branches on the clock, and the phase names are spelled in one place."""

from __future__ import annotations

import ast
import itertools
from pathlib import Path

import yaml

import commnav_swarm
from commnav_swarm.options import NodeOptions, node_argv
from commnav_swarm.phases import PHASE, PHASES, phases_of, runs_for
from commnav_swarm.processes import ROLE, ROLES, spawn_order
from commnav_swarm.protocol import keyspace
from commnav_swarm.protocol.names import ACT, ROBOT, SENSE

PACKAGE = Path(commnav_swarm.__file__).parent
COMPOSE = PACKAGE.parent / "docker" / "compose.yaml"


def test_every_phase_reads_and_publishes_what_the_key_table_allows_its_role() -> None:
    for phase in PHASES:
        name = "0" if ROLE[phase.role].per_robot else phase.role
        published = {keyspace.spec_of(p.replace("*", "x")).pattern for p in keyspace.publications(phase.role, name)}
        assert set(phase.publishes) <= published, phase.name
        if phase.waits is not None:
            assert keyspace.reading(phase.waits, phase.role, name) in keyspace.subscriptions(phase.role, name)
            assert phase.waits in PHASE[phase.after].publishes, f"{phase.name} waits for what {phase.after} publishes"
            source = PHASE[phase.after]
            if not source.ahead:  # a row that runs ahead sends in the step before, so any row may read it
                assert PHASES.index(source) < PHASES.index(phase), "inputs come from an earlier phase"


def test_every_role_with_phases_has_a_state_and_every_phase_a_role() -> None:
    assert {p.role for p in PHASES} == {r.name for r in ROLES if r.start is not None}
    assert min(p.share for p in PHASES) >= 0.0 and max(p.share for p in PHASES) <= 1.0


def test_roles_that_others_wait_for_start_first_and_those_that_wait_last() -> None:
    order = [r.name for r in spawn_order()]
    for role in ROLES:
        for required in role.requires:
            assert order.index(required) < order.index(role.name)


def test_the_compose_services_are_the_role_table() -> None:
    services = yaml.safe_load(COMPOSE.read_text())["services"]
    assert set(services) - {"router"} == set(ROLE)
    for role in ROLES:
        svc = services[role.name]
        assert svc["command"] == node_argv(role.name, NodeOptions(require=role.requires)), role.name
        assert ("COMMNAV_RECORD" in (svc.get("environment") or {})) == role.records, role.name


def _sources(folder: Path) -> dict[Path, ast.Module]:
    return {path: ast.parse(path.read_text()) for path in sorted(folder.rglob("*.py"))}


def test_no_node_branches_on_the_clock() -> None:
    """The clock object decides when a phase runs; node code never asks which clock it has. Only the factory of
    the clocks reads ``--clock``."""
    for path, tree in _sources(PACKAGE / "nodes").items():
        asks = [n.lineno for n in ast.walk(tree) if isinstance(n, ast.Attribute) and n.attr == "realtime"]
        if path.name == "clocks.py":
            assert len(asks) == 1, "clock_of chooses the clock, once"
        else:
            assert not asks, f"{path.name} branches on the clock at lines {asks}"


def test_phase_names_are_spelled_in_one_place() -> None:
    # "tick" is also the key of the ticks; "realtime", the route of the real-time clock, is also the clock's name
    names = {p.name for p in PHASES} - {"tick"}
    for path, tree in _sources(PACKAGE).items():
        if path.relative_to(PACKAGE).as_posix() == "protocol/names.py":
            continue
        spelled = [n.lineno for n in ast.walk(tree) if isinstance(n, ast.Constant) and n.value in names]
        assert not spelled, f"{path.relative_to(PACKAGE)} spells a phase name at lines {spelled}"


def test_a_robot_acts_then_senses_the_next_step_in_the_same_wake_up() -> None:
    """The robot's rows are act (waits for its inbox) then sense, run ahead for the next step: a row that runs
    ahead waits for nothing and follows a row of its own role, and it runs for no step after the last."""
    robot = phases_of(ROBOT)
    assert [(p.name, p.ahead) for p in robot] == [(ACT, False), (SENSE, True)]
    assert robot[0].waits is not None
    for phase in (p for p in PHASES if p.ahead):
        assert phase.waits is None and phase.after is None, phase.name
        assert any(p.role == phase.role for p in PHASES[: PHASES.index(phase)]), phase.name
    assert runs_for(PHASE[SENSE], 3, 10) == 4 and runs_for(PHASE[SENSE], 9, 10) is None
    assert runs_for(PHASE[ACT], 9, 10) == 9


def test_the_real_time_shares_leave_the_robots_burst_the_widest_window() -> None:
    """Real time: every phase that runs at a share with what arrived runs after the phase whose output it reads
    (the tick opens the step, the base fuses the uplinks the proxy routed on it, the robots act on the downlink,
    the world advances on their reports), and the robots' act — every robot at once, the step's largest burst of
    work — leaves itself the widest window before the world reads its reports."""
    timed = [p for p in PHASES if p.on_arrival is None and not p.ahead]
    assert [p.share for p in timed] == sorted(p.share for p in timed)
    for phase in (p for p in timed if p.after is not None):
        source = PHASE[phase.after]
        upstream = source if source.on_arrival is None else PHASE[PHASES[PHASES.index(source) - 1].name]
        assert upstream.share < phase.share, phase.name
    windows = {p.name: q.share - p.share for p, q in itertools.pairwise(timed)}
    assert max(windows, key=windows.__getitem__) == ACT, windows
