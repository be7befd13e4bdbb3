"""Scenario loading, overrides and validation: bad input gives an error naming the field, never a traceback."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from commnav_swarm import scenario
from commnav_swarm.presets import PAPER_PRESETS, PRESETS, SWARM_PRESETS
from commnav_swarm.runs import prepare
from commnav_swarm.scenario import ScenarioError


@pytest.mark.parametrize("name", PRESETS)
def test_presets_load_and_build(name: str) -> None:
    s, env = prepare(name)
    assert s.name == name
    assert env.disc.radius_m > 0


def test_fig_presets_match_the_paper_cases() -> None:
    fig3, fig4, fig7, fig8 = (scenario.load(n) for n in PAPER_PRESETS)
    assert fig3.mode == "centralized" and len(fig3.robots) == 4 and {r.radius_m for r in fig3.robots} == {2.0}
    assert fig3.channel.multipath == "none" and fig3.channel.knowledge == "exact"
    assert fig4.channel.rician_k_base == 2.0 and fig4.channel.multipath != "none"
    assert fig4.channel.knowledge == "no_multipath"
    assert fig7.mode == "decentralized" and fig7.channel.knowledge == "exact"
    assert fig8.mode == "decentralized" and fig8.channel.rician_k_robot == 2.0
    assert fig8.channel.knowledge == "no_multipath"


def test_rician_k_override_sets_every_link() -> None:
    s = scenario.load("fig4", ["channel.rician_k=7.5"])
    assert s.channel.rician_k_base == 7.5 and s.channel.rician_k_robot == 7.5


def test_overrides_reach_nested_fields_and_list_items() -> None:
    s = scenario.load(
        "fig3",
        [
            "robots[1].radius_m=1.5",
            "robots.2.position_m=[-18.0, 14.0]",
            "mode=decentralized",
            "target.trajectory.kind=static",
        ],
    )
    assert s.robots[1].radius_m == 1.5 and s.robots[2].position_m == (-18.0, 14.0)
    assert s.mode == "decentralized" and s.target.trajectory.kind == "static"


def test_a_file_can_extend_a_preset(tmp_path: Path) -> None:
    path = tmp_path / "mine.toml"
    path.write_text('extends = "fig3"\nname = "mine"\nsteps = 12\n[navigation]\nkappa = 12.0\n')
    s = scenario.load(path)
    assert (s.name, s.steps, s.navigation.kappa, len(s.robots)) == ("mine", 12, 12.0, 4)


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (["robots[2].radius_m=-1"], r"robots\[2\]\.radius_m: expected float > 0"),
        (["steps=many"], r"steps: expected int, got str"),
        (["navigation.kappa=0"], r"navigation\.kappa: expected float > 0"),
        (
            ["channel.multipath=sometimes"],
            r"channel\.multipath: 'sometimes' is not one of 'none', 'static_field', 'per_packet'",
        ),
        (["robots[1].position_m=[-26.0, -1.0]"], r"robots\[1\] overlaps robots\[0\]"),
        (["robots[0].position_m=[-13.0, 8.0]"], r"robots\[0\] overlaps obstacles\[0\]"),
        (["target.position_m=[40.0, 40.0]"], r"target starts outside the safe"),
        (["navigation.collision_range_m=3.0"], r"navigation\.collision_range_m must be in \(4, 20\)"),
        (["workspace.bogus=1"], r"override 'workspace.bogus=1': workspace\.bogus is not a scenario field"),
        (["seed=-4"], r"seed: expected int >= 0"),
    ],
)
def test_bad_scenarios_name_the_field(overrides: list[str], message: str) -> None:
    with pytest.raises(ScenarioError, match=message):
        prepare("fig3", overrides)


def test_malformed_toml_is_reported(tmp_path: Path) -> None:
    path = tmp_path / "broken.toml"
    path.write_text("steps = [1, 2\n")
    with pytest.raises(ScenarioError, match="not valid TOML"):
        scenario.load(path)


def test_extends_cycle_is_reported(tmp_path: Path) -> None:
    (tmp_path / "a.toml").write_text('extends = "b.toml"\n')
    (tmp_path / "b.toml").write_text('extends = "a.toml"\n')
    with pytest.raises(ScenarioError, match="cycle"):
        scenario.load(tmp_path / "a.toml")


def test_round_trip_through_json() -> None:
    s = scenario.load("fig8")
    assert scenario.from_json(scenario.to_json(s)) == s


@pytest.mark.parametrize("override", ["robots[0].radius_m=-2", "target.position_m=[45.0, 0.0]", "steps=x"])
def test_cli_reports_bad_scenarios_without_a_traceback(override: str) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "commnav_cli.app", "sim", "--set", override],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2
    assert proc.stderr.startswith("commnav: error: ")
    assert "Traceback" not in proc.stderr and proc.stdout == ""


def test_a_sweet_spot_ring_outside_the_safe_disc_is_rejected_unless_allowed() -> None:
    from commnav_swarm.environment import Environment

    far = ["target.position_m=[14.0, 2.0]", "target.trajectory.center_m=[12.0, 2.0]"]
    with pytest.raises(ScenarioError, match=r"sweet-spot ring .*r_s = 10 m.* safe disc .*partial_ring_ok"):
        Environment.build(scenario.load("fig3", far))
    env = Environment.build(scenario.load("fig3", [*far, "navigation.partial_ring_ok=true"]))
    assert not env.holds_sweet_spot_ring
    assert Environment.build(scenario.load("fig3")).holds_sweet_spot_ring


@pytest.mark.parametrize("name", SWARM_PRESETS)
def test_swarm_presets_hold_their_robots_on_a_ring_inside_the_safe_disc(name: str) -> None:
    """Every robot starts inside the sweet-spot ring (they spread outwards) and the ring fits the ring spacing the
    collision range needs; the environment check (the ring inside the safe disc) passed to build it."""
    s, env = prepare(name)
    n = len(s.robots)
    assert n == int(name.removeprefix("swarm"))
    r_s = s.sensing.sweet_spot_radius_m
    start = np.array([r.position_m for r in s.robots])
    assert (np.linalg.norm(start - np.array(s.target.position_m), axis=1) < r_s).all()
    assert 2 * np.pi * r_s / n > s.navigation.collision_range_m
    assert env.holds_sweet_spot_ring


def test_too_many_robots_for_a_figure_preset_names_the_swarm_presets() -> None:
    with pytest.raises(ScenarioError, match="swarm64"):
        prepare("fig3", robots=200)
