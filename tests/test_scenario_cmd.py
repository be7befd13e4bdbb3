"""``commnav scenario schema`` and ``commnav scenario show``: the schema editors validate scenario files with, and a
preset printed with everything it inherits, which runs as the preset itself."""

from __future__ import annotations

import copy
import json
import subprocess
import tomllib
from importlib import resources
from pathlib import Path

import jsonschema
import msgspec
import pytest

from commnav_swarm import scenario as scenario_mod
from commnav_swarm.presets import PRESETS

ROOT = Path(__file__).resolve().parents[1]
SCENARIO_FILES = [ROOT / "examples" / "ring_keeper.toml", ROOT / "docker" / "scenario.toml"]


def commnav(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["commnav", *args], capture_output=True, text=True, timeout=300, cwd=cwd)


def preset_file(name: str) -> dict:
    return tomllib.loads(resources.files("commnav_swarm.presets").joinpath(f"{name}.toml").read_text("utf-8"))


@pytest.fixture(scope="module")
def validator() -> jsonschema.Draft202012Validator:
    proc = commnav("scenario", "schema")
    assert proc.returncode == 0, proc.stderr
    schema = json.loads(proc.stdout)
    jsonschema.Draft202012Validator.check_schema(schema)
    return jsonschema.Draft202012Validator(schema)


@pytest.mark.parametrize("name", PRESETS)
def test_every_preset_after_inheritance_is_valid_under_the_schema(validator, name: str) -> None:
    resolved = json.loads(scenario_mod.to_json(scenario_mod.load(name)))
    assert list(validator.iter_errors(resolved)) == []


@pytest.mark.parametrize("path", [*(f"preset:{p}" for p in PRESETS), *map(str, SCENARIO_FILES)])
def test_scenario_files_as_written_are_valid_under_the_schema(validator, path: str) -> None:
    """A file as an editor sees it: with `extends` it holds only what differs; aliases (rician_k) are allowed."""
    tree = (
        preset_file(path.removeprefix("preset:"))
        if path.startswith("preset:")
        else tomllib.loads(Path(path).read_text())
    )
    assert list(validator.iter_errors(tree)) == []


def _set(tree: dict, dotted: str, value) -> dict:
    tree = copy.deepcopy(tree)
    *tables, key = dotted.split(".")
    node = tree
    for part in tables:
        node = node[int(part)] if isinstance(node, list) else node.setdefault(part, {})
    node[key] = value
    return tree


@pytest.mark.parametrize(
    ("dotted", "value", "why"),
    [
        ("robots.0.radius_m", -1.0, "less than or equal to the minimum"),
        ("channel.multipath", "nosuch", "is not valid under any of the given schemas"),  # a name, nor where:attr
        ("channel.nosuch_db", 1.0, "Additional properties"),
        ("steps", "many", "is not of type 'integer'"),
        ("channel.rician_k", "two", "is not of type 'number'"),
    ],
)
def test_a_malformed_scenario_fails_the_schema(validator, dotted: str, value, why: str) -> None:
    fig4 = json.loads(scenario_mod.to_json(scenario_mod.load("fig4")))
    errors = [e.message for e in validator.iter_errors(_set(fig4, dotted, value))]
    assert errors and any(why in e for e in errors), errors
    with pytest.raises(scenario_mod.ScenarioError):  # what the schema refuses, loading refuses too
        scenario_mod.from_builtins(_set(fig4, dotted, value))


def test_the_schema_offers_the_channel_models_and_accepts_a_users(validator) -> None:
    """An editor completes channel.multipath and channel.receiver from the registered names and accepts a user's
    ``where:attr`` model."""
    channel = scenario_mod.json_schema()["$defs"]["Channel"]["properties"]
    assert {"none", "static_field", "per_packet", "sum_of_sinusoids"} <= set(channel["multipath"]["anyOf"][0]["enum"])
    assert {"threshold", "noise"} <= set(channel["receiver"]["anyOf"][0]["enum"])
    fig4 = json.loads(scenario_mod.to_json(scenario_mod.load("fig4")))
    mine = _set(_set(fig4, "channel.multipath", "models/fade.py:Fade"), "channel.receiver", "my_rx:Erasure")
    assert [e.message for e in validator.iter_errors(mine)] == []


def test_a_whole_scenario_without_extends_needs_its_required_tables(validator) -> None:
    without_robots = {k: v for k, v in preset_file("fig3").items() if k != "robots"}
    assert any("'robots' is a required property" in e.message for e in validator.iter_errors(without_robots))


def test_show_fig4_prints_the_values_it_inherits(tmp_path: Path) -> None:
    proc = commnav("scenario", "show", "fig4")
    assert proc.returncode == 0, proc.stderr
    shown = tomllib.loads(proc.stdout)
    own, parent = preset_file("fig4"), preset_file("fig3")
    assert own["extends"] == "fig3" and "extends" not in shown
    for table, key in [("workspace", "radius_m"), ("channel", "gamma0_db")]:
        assert key not in own.get(table, {})  # fig4.toml does not set it: it comes from fig3.toml
        assert shown[table][key] == parent[table][key]
    radius = next(f.default for f in msgspec.structs.fields(scenario_mod.RobotSpec) if f.name == "radius_m")
    assert shown["robots"] == [{"radius_m": radius, **r} for r in parent["robots"]]  # with the field's default
    assert shown["channel"]["multipath"] == own["channel"]["multipath"]  # fig4's own value wins
    assert shown["navigation"]["kappa"] == scenario_mod.Navigation().kappa  # and the defaults are there
    as_json = json.loads(commnav("scenario", "show", "fig4", "--json").stdout)
    assert scenario_mod.from_builtins(as_json) == scenario_mod.from_builtins(shown) == scenario_mod.load("fig4")


def test_show_output_saved_as_a_file_runs_as_the_preset(tmp_path: Path) -> None:
    saved = tmp_path / "fig4-shown.toml"
    saved.write_text(commnav("scenario", "show", "fig4").stdout)
    digests = []
    for source in (str(saved), "fig4"):
        proc = commnav("sim", "--scenario", source, "--steps", "40", "--json")
        assert proc.returncode == 0, proc.stderr
        digests.append(json.loads(proc.stdout)["history_sha256"])
    assert digests[0] == digests[1]


def test_show_applies_set_and_names_a_wrong_scenario_in_one_line(tmp_path: Path) -> None:
    shown = tomllib.loads(commnav("scenario", "show", "fig4", "--set", "channel.rician_k=8").stdout)
    assert shown["channel"]["rician_k_base"] == shown["channel"]["rician_k_robot"] == 8
    with_null = tmp_path / "null.json"  # a JSON scenario may hold a null TOML has no form for
    with_null.write_text(
        json.dumps(
            {**json.loads(scenario_mod.to_json(scenario_mod.load("fig3"))), "controller_params": {"a": [1, None]}}
        )
    )
    assert json.loads(commnav("scenario", "show", str(with_null), "--json").stdout)["controller_params"] == {
        "a": [1, None]
    }
    for args in (("nosuch",), ("fig4", "--set", "channel.rician_k=x"), (str(with_null),)):
        proc = commnav("scenario", "show", *args)
        assert proc.returncode == 2 and proc.stdout == ""
        assert proc.stderr.startswith("commnav: error: ") and len(proc.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("name", PRESETS)
def test_every_preset_printed_as_toml_loads_back_to_itself(name: str) -> None:
    s = scenario_mod.load(name)
    assert scenario_mod.from_builtins(tomllib.loads(scenario_mod.to_toml(s))) == s


def test_controller_params_of_any_shape_survive_toml() -> None:
    params = {
        "gains": [0.5, 1e-20, 3e16],
        "label": 'a "quoted" ünïcode\nline',
        "nested": {"on": True, "levels": [[1, 2], [3]], "deeper": {"x": -0.0}},
        "table list": [{"k": 1}, {"k": 2, "sub": {"y": 1.5}}],
        "mixed": [1, {"z": "w"}],
    }
    raw = json.loads(scenario_mod.to_json(scenario_mod.load("fig3")))
    raw["controller_params"] = params
    s = scenario_mod.from_builtins(raw)
    assert tomllib.loads(scenario_mod.to_toml(s))["controller_params"] == params
