"""Preparing a run from user input: scenario source, convenience options and ``--set`` overrides, in one place.

Every command that starts a run (``sim``, ``up``, ``node``, ``sweep``) builds its scenario here, so the options mean
the same everywhere and every error is a :class:`~commnav_swarm.scenario.ScenarioError`.
"""

from __future__ import annotations

from pathlib import Path

from commnav_swarm import scenario as scenario_mod
from commnav_swarm.environment import Environment
from commnav_swarm.scenario import Scenario


def prepare(
    source: str | Path = scenario_mod.DEFAULT_PRESET,
    overrides: list[str] | tuple[str, ...] = (),
    *,
    mode: str | None = None,
    steps: int | None = None,
    seed: int | None = None,
) -> tuple[Scenario, Environment]:
    """Load, override, validate and derive the environment; raises ScenarioError naming what is wrong."""
    extra = [
        f"{k}={v!r}" if isinstance(v, str) else f"{k}={v}"
        for k, v in (("mode", mode), ("steps", steps), ("seed", seed))
        if v is not None
    ]
    s = scenario_mod.load(source, [*overrides, *extra])
    return s, Environment.build(s)
