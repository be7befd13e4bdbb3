"""Shared fixtures: prepared presets are built once per session (building the SNR maps takes ~0.1 s each)."""

from __future__ import annotations

import functools
from pathlib import Path

import pytest

from commnav_swarm.environment import Environment
from commnav_swarm.runs import prepare
from commnav_swarm.scenario import Scenario
from tests.integration.engine import NOT_ASKED, container_tests_asked

SUMMARY_KEYS = {
    "scenario",
    "mode",
    "seed",
    "steps",
    "robots",
    "sweet_spot_radius_m",
    "final",
    "connected_fraction",
    "min_clearance_m",
    "min_disc_margin_m",
    "uplink_margin_db",
    "operating_point",
    "rmse_m",
    "history_sha256",
}
"""The keys every run summary has (``commnav sim --json``, ``commnav up --json``, ``summary.json``)."""


@functools.lru_cache(maxsize=64)
def prepared(source: str, *overrides: str) -> tuple[Scenario, Environment]:
    """A validated scenario and its environment, memoised (both are immutable)."""
    return prepare(source, list(overrides))


@pytest.fixture(scope="session")
def fig3() -> tuple[Scenario, Environment]:
    return prepared("fig3")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Skip the container test unless asked for (tests/integration/engine.py): the default ``pytest`` must not touch
    the host's container engine. Skipped here, before any fixture, nothing of it runs."""
    if container_tests_asked(config.getoption("markexpr") or ""):
        return
    skip = pytest.mark.skip(reason=NOT_ASKED)
    for item in items:
        if item.get_closest_marker("container") is not None:
            item.add_marker(skip)


@pytest.fixture(scope="session")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A short fig3 recording made by ``commnav sim --record`` (tests that read one and must never change it)."""
    from tests.integration.swarm import commnav

    path = tmp_path_factory.mktemp("rec") / "run.mcap"
    proc = commnav("sim", "--steps", "30", "--record", str(path), "--json")
    assert proc.returncode == 0, proc.stderr
    return path
