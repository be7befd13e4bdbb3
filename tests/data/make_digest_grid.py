"""Write ``tests/data/digest_grid.json``: the ``history_sha256`` of a grid of short in-process runs.

The grid (presets × modes × seeds, a shortened number of steps) pins the simulator's output: a refactoring of the
step schedule must leave every digest as it was. Run it only at a commit whose model is the reference
(``python tests/data/make_digest_grid.py``); ``tests/test_digest_grid.py`` reads the same grid from the file.
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

from commnav_swarm.api import simulate

PRESETS = ("fig3", "fig4", "fig7", "fig8")
MODES = ("centralized", "decentralized")
SEEDS = (1, 7, 42)
STEPS = 60
OUT = Path(__file__).with_name("digest_grid.json")


def grid() -> dict[str, str]:
    """``"preset/mode/seed"`` → history_sha256 of that run of :data:`STEPS` steps."""
    return {
        f"{p}/{m}/{s}": simulate(p, seed=s, steps=STEPS, mode=m).summary.history_sha256
        for p in PRESETS
        for m in MODES
        for s in SEEDS
    }


if __name__ == "__main__":
    commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=True).stdout.strip()
    data = {"commit": commit, "steps": STEPS, "digests": grid()}
    OUT.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n")
    print(f"{len(data['digests'])} digests at {commit[:7]} → {OUT}")
