"""The noise receiver across real processes: lockstep `commnav up` over loopback Zenoh reproduces the in-process run
(the proxy process corrupts the same measurements with the same keyed draws), and the recording holds the noise."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from commnav_swarm import simulate
from commnav_swarm.recording.mcap_log import read_history
from tests.integration.swarm import commnav, summary_of

NOISE = ("--set", "channel.receiver=noise", "--set", "channel.noise_variance_at_0db_m2=300")


def test_lockstep_noise_receiver_reproduces_the_simulator(tmp_path: Path) -> None:
    record = tmp_path / "noise.mcap"
    up = commnav("up", "--scenario", "fig4", "--steps", "120", *NOISE, "--record", str(record), "--json")
    assert up.returncode == 0, up.stderr[-3000:]
    sim = summary_of(commnav("sim", "--scenario", "fig4", "--steps", "120", *NOISE, "--json"))
    assert summary_of(up)["history_sha256"] == sim["history_sha256"]
    recorded = read_history(record)
    in_process = simulate(
        "fig4", steps=120, overrides={"channel.receiver": "noise", "channel.noise_variance_at_0db_m2": 300}
    ).history
    assert recorded.comm_noise_snr_db.size > 300
    assert np.array_equal(recorded.comm_noise_error_m, in_process.comm_noise_error_m)
