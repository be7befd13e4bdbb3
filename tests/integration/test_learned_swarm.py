"""Learned maps across processes: lockstep ``commnav up`` equals the simulator, the map travels as packets and on
its own key, and the recording holds every map."""

from __future__ import annotations

from pathlib import Path

import pytest

from commnav_swarm.recording.mcap_log import read_history
from tests.integration.swarm import commnav, summary_of
from tests.integration.test_swarm import packet_kinds, topic_counts

LEARNED = ("--set", "channel.knowledge=learned", "--set", "channel.learning.update_every=10")


@pytest.mark.parametrize("preset", ["fig4", "fig8"])  # centralized, decentralized
def test_learned_knowledge_in_lockstep_processes_equals_the_simulator(preset: str, tmp_path: Path) -> None:
    record = tmp_path / "run.mcap"
    up = commnav("up", "--scenario", preset, "--clock", "lockstep", "--steps", "45", *LEARNED, "--record",
                 str(record), "--json")  # fmt: skip
    assert up.returncode == 0, up.stderr[-3000:]
    sim = summary_of(commnav("sim", "--scenario", preset, "--steps", "45", *LEARNED, "--json"))
    result = summary_of(up)
    assert result["history_sha256"] == sim["history_sha256"]
    assert result["map_rmse_db"] == sim["map_rmse_db"] and result["map_rmse_db_start"] == sim["map_rmse_db_start"]
    assert topic_counts(record)["/map"] == 5  # the map of the start and the refits at steps 10, 20, 30, 40
    kinds = packet_kinds(record)
    assert kinds[("/tx", "MapEstimate")] == 4 * 4  # every refit, to every robot
    assert 0 < kinds[("/rx", "MapEstimate")] <= 4 * 4
    assert [m.version for m in read_history(record).maps] == [0, 1, 2, 3, 4]
