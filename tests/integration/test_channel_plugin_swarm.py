"""A user's multipath model across real processes: every node of a lockstep `commnav up` over loopback Zenoh loads
the model a scenario file names (``fading.py:attr``, relative to that file) and the run reproduces `commnav sim`."""

from __future__ import annotations

from pathlib import Path

from tests.integration.swarm import commnav, summary_of

MODEL = '''
from commnav_swarm.model.channel import PerPacket


class Flicker(PerPacket):
    """Per-packet Rician fading 6 dB deeper than the built-in's: a model only this file has."""

    def base_db(self, ch, robots, points_m, step):
        return super().base_db(ch, robots, points_m, step) - 6.0
'''


def test_lockstep_processes_load_a_users_multipath_model_and_reproduce_the_simulator(tmp_path: Path) -> None:
    (tmp_path / "fading.py").write_text(MODEL)
    scenario = tmp_path / "flicker.toml"
    scenario.write_text('extends = "fig4"\n[channel]\nmultipath = "fading.py:Flicker"\n')
    common = ("--scenario", str(scenario), "--steps", "60", "--json")
    up = commnav("up", *common, "--clock", "lockstep", "--record", str(tmp_path / "flicker.mcap"))
    assert up.returncode == 0, up.stderr[-3000:]
    sim = summary_of(commnav("sim", *common))
    assert summary_of(up)["history_sha256"] == sim["history_sha256"]
    built_in = summary_of(commnav("sim", *common, "--set", "channel.multipath=per_packet"))
    assert sim["history_sha256"] != built_in["history_sha256"]  # the file's model, not a built-in
