"""Multipath models and receivers behind typed protocols: a user's model named ``path/file.py:attr`` runs in
``commnav sim`` (the real command line), one that cannot be loaded is one usage error, and importing the scenario
reads no entry point (only a name that is not a built-in makes validation read them)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from tests.test_plugins import BLACKOUT

MODELS = (
    '''
import numpy as np

from commnav_swarm.model.channel import SumOfSinusoids, ThresholdReceiver


class MySinusoids(SumOfSinusoids):
    """The built-in Clarke/Jakes field as a user's class: the run must be the built-in's, bit for bit."""


'''
    + BLACKOUT
    + '''

class Deaf(ThresholdReceiver):
    """A receiver that keeps no packet."""

    def delivered(self, snr_db, threshold_db):
        return np.zeros(np.shape(snr_db), dtype=bool) if np.ndim(snr_db) else False
'''
)


@pytest.fixture
def models(tmp_path: Path) -> Path:
    """A folder holding the user's models.py."""
    (tmp_path / "models.py").write_text(MODELS)
    return tmp_path


def commnav(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["commnav", *args], capture_output=True, text=True, timeout=120, cwd=cwd)


def sim(*sets: str, cwd: Path, scenario: str = "fig4") -> dict:
    proc = commnav("sim", "--scenario", scenario, "--steps", "20", "--json", *(f"--set={s}" for s in sets), cwd=cwd)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


def test_a_users_multipath_model_and_receiver_run_in_commnav_sim(models: Path) -> None:
    built_in = sim("channel.multipath=sum_of_sinusoids", cwd=models)
    mine = sim(f"channel.multipath={models / 'models.py'}:MySinusoids", cwd=models.parent)
    assert mine["history_sha256"] == built_in["history_sha256"]  # the user's class is what the run used
    assert built_in["connected_fraction"] != [0.0] * built_in["robots"]
    # A scenario file names its model relative to itself, whatever the working directory.
    (models / "dark.toml").write_text('extends = "fig4"\n[channel]\nmultipath = "models.py:Blackout"\n')
    dark = sim(cwd=Path("/"), scenario=str(models / "dark.toml"))
    assert dark["connected_fraction"] == [0.0] * dark["robots"]
    deaf = sim("channel.receiver=models.py:Deaf", cwd=models)  # --set: relative to the working directory
    assert deaf["packets"] != built_in["packets"] and deaf["connected_fraction"] == [0.0] * deaf["robots"]


@pytest.mark.parametrize(
    ("setting", "line"),
    [
        (
            "channel.multipath=nosuch",
            "override 'channel.multipath=nosuch': channel.multipath: 'nosuch' is not one of 'none', 'static_field', "
            "'per_packet', 'sum_of_sinusoids', package.module:attr or path/file.py:attr",
        ),
        (
            "channel.multipath=models.py:Nope",
            "channel.multipath '{dir}/models.py:Nope': {dir}/models.py has no attribute 'Nope'",
        ),
        ("channel.multipath=gone.py:Model", "channel.multipath '{dir}/gone.py:Model': no such file {dir}/gone.py"),
        (
            "channel.multipath=no_such_package.fading:Model",
            "channel.multipath 'no_such_package.fading:Model': cannot import no_such_package.fading "
            "(ModuleNotFoundError: No module named 'no_such_package')",
        ),
        (
            "channel.receiver=models.py:np",
            "channel.receiver '{dir}/models.py:np': np is not a ReceiverModel (commnav_swarm.model.channel): it has "
            "no floor_db, delivered, noise_variance_m2",
        ),
        (
            "channel.multipath=models.py:Deaf",
            "channel.multipath '{dir}/models.py:Deaf': could not build it (TypeError: "
            "ThresholdReceiver.__init__() missing 1 required positional argument: 'params')",
        ),
    ],
)
def test_a_channel_model_that_cannot_be_loaded_is_one_usage_error(models: Path, setting: str, line: str) -> None:
    proc = commnav("sim", "--steps", "5", "--set", setting, cwd=models)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [f"commnav: error: {line.format(dir=models.resolve())}"]


def test_importing_the_scenario_reads_no_entry_point() -> None:
    """A scenario of built-in models is imported and validated without reading any package's entry points; a name
    that is not a built-in makes validation read the group it could come from."""
    code = """
import importlib.metadata as md, json
groups = []
real = md.entry_points
def counting(**kw):
    groups.append(kw.get("group"))
    return real(**kw)
md.entry_points = counting
import commnav_swarm.scenario as sc
sc.load("fig4", ["channel.multipath=sum_of_sinusoids", "channel.receiver=noise", "controller=cbf-connectivity"])
built_ins = list(groups)
try:
    sc.load("fig4", ["channel.multipath=nosuch"])
except sc.ScenarioError:
    pass
print(json.dumps([built_ins, groups]))
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=60)
    built_ins, groups = json.loads(out.stdout)
    assert built_ins == []
    assert groups == ["commnav_swarm.multipath"]


def test_no_code_outside_the_channel_model_names_a_built_in_model_class() -> None:
    """What a part of the code needs to know of a model is a protocol attribute (``multipath.per_packet``), never a
    test of its class: such a test is false for a user's model that behaves the same (or a subclass)."""
    import ast

    import commnav_swarm
    from commnav_swarm.model.channel import MULTIPATH_MODELS, RECEIVERS

    classes = {getattr(cls, "__name__", "") for cls in (*MULTIPATH_MODELS.values(), *RECEIVERS.values())}
    package = Path(commnav_swarm.__file__).parent
    found = []
    for path in sorted(package.rglob("*.py")):
        if path == package / "model" / "channel.py":
            continue
        for node in ast.walk(ast.parse(path.read_text("utf-8"))):
            if isinstance(node, ast.Name):
                named = node.id
            elif isinstance(node, ast.Attribute):
                named = node.attr
            elif isinstance(node, ast.alias):
                named = node.name
            else:
                continue
            if named in classes:
                found.append(f"{path.relative_to(package)}:{node.lineno}: {named}")
    assert found == []
