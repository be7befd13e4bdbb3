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


def test_nlos_k_is_unset_by_default_and_can_be_set_and_round_tripped() -> None:
    assert scenario.load("fig4").channel.nlos_k is None
    s = scenario.load("fig4", ["channel.nlos_k=0"])
    assert s.channel.nlos_k == 0.0
    assert scenario.from_json(scenario.to_json(s)) == s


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


# --- every number finite and in range, the dotted path named (the generic check) ------------------------------


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("channel.rician_k=inf", r"'channel\.rician_k=inf': channel\.rician_k: expected a finite number, got inf"),
        ("channel.rician_k=1e400", r"channel\.rician_k: expected a finite number, got inf"),  # TOML reads it as inf
        ("channel.noise_floor_db=nan", r"channel\.noise_floor_db: expected a finite number, got nan"),
        ("target.A=[[nan,0],[0,1]]", r"target\.A\[0\]\[0\]: expected a finite number, got nan"),
        ("base.position_m=[nan,0]", r"base\.position_m\[0\]: expected a finite number, got nan"),
        ("robots[2].position_m=[0, -inf]", r"robots\[2\]\.position_m\[1\]: expected a finite number, got -inf"),
        ("target.trajectory.period_s=nan", r"target\.trajectory\.period_s: expected a finite number, got nan"),
        ("target.trajectory.period_s=1e-300", r"target\.trajectory\.period_s must be .*at least 2 dt_s = 0\.5 s"),
        ("controller_params.gain=inf", r"controller_params\.gain: expected a finite number, got inf"),
        ("dt_s=nan", r"dt_s: expected a finite number, got nan"),
        ("dt_s=1e308", r"dt_s: expected float <= 3600(\.0)?, got 1e\+308"),
        ("channel.gamma0_db=1e300", r"channel\.gamma0_db: expected float <= 300"),
        ("channel.rician_k=-1", r"channel\.rician_k: expected float >= 0\.0, got -1"),
        ("workspace.radius_m=1e6", r"workspace\.radius_m .*channel\.map_resolution_m"),
        ("channel.nlos_k=-1", r"channel\.nlos_k: expected float >= 0\.0, got -1"),
        ("channel.nlos_k=nan", r"channel\.nlos_k: expected a finite number, got nan"),
    ],
)
def test_numbers_must_be_finite_and_in_range(override: str, message: str) -> None:
    with pytest.raises(ScenarioError, match=message) as caught:
        scenario.load("fig3", [override])
    assert "rician_k_base" not in str(caught.value) and "target starts" not in str(caught.value)


def test_a_non_finite_number_in_a_file_names_its_field(tmp_path: Path) -> None:
    path = tmp_path / "mine.toml"
    path.write_text('extends = "fig3"\n[channel]\nnoise_floor_db = nan\n')
    with pytest.raises(ScenarioError, match=r"^channel\.noise_floor_db: expected a finite number, got nan$"):
        scenario.load(path)


def test_the_python_api_refuses_non_finite_numbers_before_running() -> None:
    import commnav_swarm
    from commnav_swarm.errors import UsageError

    with pytest.raises(UsageError, match=r"channel\.rician_k: expected a finite number"):
        commnav_swarm.simulate(overrides={"channel.rician_k": float("inf")})
    with pytest.raises(UsageError, match=r"target\.A\[1\]\[1\]: expected a finite number, got nan"):
        commnav_swarm.simulate(overrides={"target.A": [[1.0, 0.0], [0.0, float("nan")]]})


# --- the rician_k alias in files as on the command line --------------------------------------------------------


def test_a_file_may_use_the_rician_k_alias(tmp_path: Path) -> None:
    path = tmp_path / "k.toml"
    path.write_text('extends = "fig4"\n[channel]\nrician_k = 7.5\n')
    s = scenario.load(path)
    assert (s.channel.rician_k_base, s.channel.rician_k_robot) == (7.5, 7.5)
    assert s == scenario.load("fig4", ["channel.rician_k=7.5"])


def test_a_file_alias_overrides_its_parent_and_a_set_overrides_the_file(tmp_path: Path) -> None:
    (tmp_path / "parent.toml").write_text('extends = "fig4"\n[channel]\nrician_k_base = 3.0\n')
    (tmp_path / "child.toml").write_text('extends = "parent.toml"\n[channel]\nrician_k = 5.0\n')
    s = scenario.load(tmp_path / "child.toml")
    assert (s.channel.rician_k_base, s.channel.rician_k_robot) == (5.0, 5.0)
    t = scenario.load(tmp_path / "child.toml", ["channel.rician_k_robot=1.0"])
    assert (t.channel.rician_k_base, t.channel.rician_k_robot) == (5.0, 1.0)


def test_file_alias_errors_name_the_alias(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('extends = "fig3"\n[channel]\nrician_k = "high"\n')
    with pytest.raises(ScenarioError, match=r"channel\.rician_k: expected float, got str") as caught:
        scenario.load(bad)
    assert "rician_k_base" not in str(caught.value)
    both = tmp_path / "both.toml"
    both.write_text('extends = "fig3"\n[channel]\nrician_k = 2.0\nrician_k_base = 3.0\n')
    with pytest.raises(ScenarioError, match=r"channel\.rician_k sets channel\.rician_k_base.*not both"):
        scenario.load(both)


# --- unreadable files and controllers: usage errors found when the scenario is prepared ------------------------


def test_a_binary_scenario_file_is_a_usage_error(tmp_path: Path) -> None:
    path = tmp_path / "binary.toml"
    path.write_bytes(bytes(range(128, 256)) * 4)
    with pytest.raises(ScenarioError, match=r"binary\.toml: not a text file"):
        scenario.load(path)


USER_CONTROLLERS = {
    "syntax.py": "def controls(obs)\n    return None\n",
    "needs_args.py": "class Needy:\n    def __init__(self, gain):\n        self.gain = gain\n\n"
    "    def controls(self, obs):\n        return None\n",
}


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("nosuch", r"controller 'nosuch': expected one of paper-nf"),
        ("nosuch_module_xyz:f", r"controller 'nosuch_module_xyz:f': cannot import nosuch_module_xyz"),
        ("{tmp}/missing.py:f", r"controller '.*missing\.py:f': no such file"),
        ("{tmp}/syntax.py:controls", r"controller '.*syntax\.py:controls': syntax\.py failed to import \(SyntaxError"),
        ("{tmp}/needs_args.py:Needy", r"controller '.*needs_args\.py:Needy': could not build it \(TypeError"),
        ("{tmp}/needs_args.py:Missing", r"controller '.*needs_args\.py:Missing': .* has no attribute 'Missing'"),
    ],
)
def test_controller_mistakes_are_usage_errors_when_the_scenario_is_prepared(
    tmp_path: Path, spec: str, message: str
) -> None:
    import commnav_swarm
    from commnav_swarm.control.registry import ControllerError
    from commnav_swarm.errors import UsageError

    for name, text in USER_CONTROLLERS.items():
        (tmp_path / name).write_text(text)
    spec = spec.format(tmp=tmp_path)
    with pytest.raises(UsageError, match=message):
        prepare("fig3", [f"controller={spec}"])
    with pytest.raises(UsageError, match=message) as caught:
        commnav_swarm.simulate(steps=3, overrides={"controller": spec})
    assert not isinstance(caught.value, ControllerError)
