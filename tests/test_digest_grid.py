"""The simulator's output is pinned: a grid of short runs (fig3/fig4/fig7/fig8 × both modes × three seeds) gives
the ``history_sha256`` recorded in ``tests/data/digest_grid.json`` at the reference commit. A change to how the step
is scheduled (the phase table, the simulator's loop) must leave every digest as it was."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from commnav_swarm.api import simulate

GRID = json.loads((Path(__file__).parent / "data" / "digest_grid.json").read_text())


@pytest.mark.parametrize("point", sorted(GRID["digests"]))
def test_the_digest_of_each_grid_point_is_unchanged(point: str) -> None:
    preset, mode, seed = point.split("/")
    run = simulate(preset, seed=int(seed), steps=GRID["steps"], mode=mode)
    assert run.summary.history_sha256 == GRID["digests"][point]


def test_the_grid_tells_its_points_apart() -> None:
    """Within a preset, every mode and seed has its own digest: a grid whose runs collapsed to one history would pin
    nothing. (fig7 is fig3 decentralized and fig8 is fig4 decentralized, so across presets some points coincide.)"""
    for preset in {point.split("/")[0] for point in GRID["digests"]}:
        mine = [d for point, d in GRID["digests"].items() if point.startswith(preset + "/")]
        assert len(set(mine)) == len(mine) == 6, preset
