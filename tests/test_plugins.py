"""Plugins the Python way: a pip-installed package adds controllers, multipath models and receivers through entry
points, `commnav plugins` lists them with where they come from, and a scenario uses them by name."""

from __future__ import annotations

import base64
import hashlib
import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

DIST, VERSION = "commnav-tinyplug", "0.1"
BLACKOUT = '''
class Blackout:
    """Multipath that fades every base link by 200 dB (robot links untouched): no uplink ever arrives."""

    per_packet = False  # a function of position (trivially), not a fresh draw per packet

    def map_db(self, ch):
        n = ch.grid.axis_m.size
        return np.zeros((n, n))

    def base_db(self, ch, robots, points_m, step):
        return np.full(len(np.atleast_2d(points_m)), -200.0)

    def robot_db(self, ch, pairs, a_m, b_m, step):
        return np.zeros(len(pairs))
'''
"""A multipath model (source) that no uplink survives; the plugin package and a user's models file both hold it."""
MODULE = (
    '''
import numpy as np


def still(obs):
    """Every controlled robot stays where it is."""
    return np.zeros((len(obs.controlled), 2))


'''
    + BLACKOUT
    + '''

class Deaf:
    """A receiver that keeps no packet."""

    def __init__(self, params):
        self.params = params

    def floor_db(self, threshold_db):
        return threshold_db

    def delivered(self, snr_db, threshold_db):
        return np.zeros(np.shape(snr_db), dtype=bool) if np.ndim(snr_db) else False

    def noise_variance_m2(self, snr_db):
        return 0.0


class Partial:
    """A multipath model written before the protocol had per_packet, without robot_db."""

    def map_db(self, ch):
        return 0.0

    def base_db(self, ch, robots, points_m, step):
        return 0.0
'''
)
ENTRY_POINTS = """\
[commnav_swarm.controllers]
still = commnav_tinyplug:still
paper-nf = commnav_tinyplug:still

[commnav_swarm.multipath]
blackout = commnav_tinyplug:Blackout
broken = commnav_tinyplug:NoSuchModel
partial = commnav_tinyplug:Partial

[commnav_swarm.receivers]
deaf = commnav_tinyplug:Deaf
"""


def build_wheel(out: Path) -> Path:
    """A minimal pure-Python wheel of the test package: the module, METADATA, WHEEL, entry_points.txt, RECORD."""
    info = f"{DIST.replace('-', '_')}-{VERSION}.dist-info"
    files = {
        "commnav_tinyplug.py": MODULE,
        f"{info}/METADATA": f"Metadata-Version: 2.1\nName: {DIST}\nVersion: {VERSION}\n",
        f"{info}/WHEEL": "Wheel-Version: 1.0\nGenerator: tests\nRoot-Is-Purelib: true\nTag: py3-none-any\n",
        f"{info}/entry_points.txt": ENTRY_POINTS,
    }
    record = []
    for name, text in files.items():
        digest = base64.urlsafe_b64encode(hashlib.sha256(text.encode()).digest()).rstrip(b"=").decode()
        record.append(f"{name},sha256={digest},{len(text.encode())}")
    files[f"{info}/RECORD"] = "\n".join([*record, f"{info}/RECORD,,"]) + "\n"
    wheel = out / f"{DIST.replace('-', '_')}-{VERSION}-py3-none-any.whl"
    with zipfile.ZipFile(wheel, "w") as z:
        for name, text in files.items():
            z.writestr(name, text)
    return wheel


@pytest.fixture(scope="module")
def plugin_env(tmp_path_factory: pytest.TempPathFactory) -> dict[str, str]:
    """The environment of a shell in which the test package is pip-installed (into its own target folder)."""
    tmp = tmp_path_factory.mktemp("plugin")
    target = tmp / "site"
    wheel = build_wheel(tmp)
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-index", "--target", str(target), str(wheel)],
        check=True,
        capture_output=True,
        timeout=120,
    )
    return {**os.environ, "PYTHONPATH": str(target)}


def commnav(env: dict[str, str], *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["commnav", *args], capture_output=True, text=True, timeout=120, env=env)


def test_commnav_plugins_lists_what_is_registered_and_where_from(plugin_env: dict[str, str]) -> None:
    proc = commnav(plugin_env, "plugins", "--json")
    assert proc.returncode == 0, proc.stderr
    rows = {(r["kind"], r["name"], r["source"]): r for r in json.loads(proc.stdout)}
    source = f"{DIST} {VERSION}"
    assert rows["controllers", "still", source]["target"] == "commnav_tinyplug:still"
    assert rows["controllers", "still", source]["shadowed_by"] is None
    assert rows["multipath", "blackout", source]["target"] == "commnav_tinyplug:Blackout"
    assert rows["receivers", "noise", "built-in"]["target"] == "commnav_swarm.model.channel:NoiseReceiver"
    assert rows["receivers", "deaf", source]["target"] == "commnav_tinyplug:Deaf"
    assert rows["controllers", "paper-nf", source]["shadowed_by"] == "built-in"  # a built-in name always wins
    assert rows["controllers", "paper-nf", "built-in"]["shadowed_by"] is None
    text = commnav(plugin_env, "plugins").stdout
    assert "still" in text and source in text and "shadowed by built-in" in text
    assert "still" not in commnav({**plugin_env, "PYTHONPATH": ""}, "plugins").stdout  # not installed: not there


def test_a_scenario_names_a_plugins_controller_and_multipath_model(plugin_env: dict[str, str]) -> None:
    def summary(*overrides: str) -> dict:
        proc = commnav(plugin_env, "sim", "--steps", "5", "--json", *(f"--set={o}" for o in overrides))
        assert proc.returncode == 0, proc.stderr
        return json.loads(proc.stdout)

    by_name = summary("controller=still")
    assert by_name["history_sha256"] == summary("controller=commnav_tinyplug:still")["history_sha256"]
    assert by_name["history_sha256"] != summary()["history_sha256"]  # paper-nf: the built-in, not the shadow
    assert summary("channel.multipath=blackout")["connected_fraction"] == [0.0] * by_name["robots"]
    assert summary("channel.receiver=deaf")["connected_fraction"] == [0.0] * by_name["robots"]


def test_a_plugin_that_cannot_load_is_one_usage_error(plugin_env: dict[str, str]) -> None:
    proc = commnav(plugin_env, "sim", "--steps", "5", "--set", "channel.multipath=broken")
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines() == [
        f"commnav: error: channel.multipath 'broken': the entry point commnav_tinyplug:NoSuchModel of {DIST} "
        f"{VERSION} cannot be loaded (AttributeError: module 'commnav_tinyplug' has no attribute 'NoSuchModel')"
    ]
    partial = commnav(plugin_env, "sim", "--steps", "5", "--set", "channel.multipath=partial")
    assert partial.returncode == 2 and partial.stderr.strip().splitlines() == [
        f"commnav: error: channel.multipath 'partial': the entry point commnav_tinyplug:Partial of {DIST} {VERSION} "
        "is not a MultipathModel (commnav_swarm.model.channel): it has no per_packet, robot_db"
    ]
    unknown = commnav(plugin_env, "sim", "--steps", "5", "--set", "controller=nosuch")
    assert "controller 'nosuch': expected one of paper-nf, nf-no-comm, cbf-connectivity, still," in unknown.stderr
