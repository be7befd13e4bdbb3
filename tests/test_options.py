"""Run options defined once: the command line and the COMMNAV_* variables of ``commnav node`` parse into the same
NodeOptions the supervisor's command line was built from, and every variable docker compose sets is an option."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import yaml
from commnav_cli.app import app
from typer.testing import CliRunner

from commnav_swarm.errors import UsageError
from commnav_swarm.nodes import phase_node
from commnav_swarm.options import NodeOptions, SwarmOptions, UpOptions, cli_fields, node_argv

COMPOSE = Path(__file__).resolve().parents[1] / "docker" / "compose.yaml"
SAMPLE = NodeOptions(
    scenario="/tmp/run/scenario.json",
    overrides=("channel.rician_k=2", "mode=decentralized"),
    robots=3,
    swarm="lab",
    connect="tcp/10.0.0.5:7447",
    zenoh_config=Path("/etc/commnav/zenoh/world.json5"),
    clock="realtime",
    rate_hz=2.5,
    phase_timeout_s=0.75,
    join_timeout_s=5.0,
    require=("recorder",),
    disc_cache=Path("/tmp/run/safe_disc.json"),
)


@pytest.fixture
def parsed(monkeypatch: pytest.MonkeyPatch) -> list[NodeOptions]:
    """The NodeOptions ``commnav node world`` hands to the world node (which is not started)."""
    seen: list[NodeOptions] = []

    def fake_main(opts: NodeOptions, role: str) -> int:
        assert role == "world"
        seen.append(opts)
        return 0

    monkeypatch.setattr(phase_node, "main", fake_main)
    return seen


def test_a_node_command_line_parses_back_into_its_options(parsed: list[NodeOptions]) -> None:
    argv = node_argv("world", SAMPLE)
    result = CliRunner().invoke(app, argv, env={})
    assert result.exit_code == 0, result.output
    assert parsed == [SAMPLE]
    assert node_argv("world", NodeOptions()) == ["node", "world"]  # defaults are not spelled out


def test_the_environment_gives_the_same_options(parsed: list[NodeOptions]) -> None:
    env = {
        "COMMNAV_ROLE": "world",
        "COMMNAV_SCENARIO": str(SAMPLE.scenario),
        "COMMNAV_SET": " ".join(SAMPLE.overrides),
        "COMMNAV_ROBOTS": "3",
        "COMMNAV_SWARM": "lab",
        "COMMNAV_CONNECT": "tcp/10.0.0.5:7447",
        "COMMNAV_ZENOH_CONFIG": "/etc/commnav/zenoh/world.json5",
        "COMMNAV_CLOCK": "realtime",
        "COMMNAV_RATE": "2.5",
        "COMMNAV_PHASE_TIMEOUT": "0.75",
        "COMMNAV_JOIN_TIMEOUT": "5",
        "COMMNAV_REQUIRE": "recorder",
    }
    result = CliRunner().invoke(app, ["node", "--disc-cache", str(SAMPLE.disc_cache)], env=env)
    assert result.exit_code == 0, result.output
    assert parsed == [SAMPLE]


def test_every_variable_compose_sets_is_a_node_option() -> None:
    services = yaml.safe_load(COMPOSE.read_text())["services"]
    set_by_compose = {name for svc in services.values() for name in (svc.get("environment") or {})}
    node_vars = {flag.envvar for _, flag, _ in cli_fields(NodeOptions) if flag.envvar}
    assert {"COMMNAV_CONNECT", "COMMNAV_SCENARIO", "COMMNAV_ROBOTS", "COMMNAV_RECORD"} <= set_by_compose
    assert set_by_compose - {"COMMNAV_HEALTH_FILE"} <= node_vars  # the heartbeat file is `commnav health`'s


def test_up_and_node_share_every_swarm_option() -> None:
    shared = [f.name for f in dataclasses.fields(SwarmOptions)]
    for cls in (UpOptions, NodeOptions):
        assert [f.name for f in dataclasses.fields(cls)][: len(shared)] == shared
    for cls in (UpOptions, NodeOptions):
        flags = [name for _, flag, _ in cli_fields(cls) for name in flag.flags]
        assert len(flags) == len(set(flags)), cls  # no flag means two things in one command
    only_up = {f.name for f in dataclasses.fields(UpOptions)} - set(shared)
    only_node = {f.name for f in dataclasses.fields(NodeOptions)} - set(shared)
    assert not only_up & only_node


@pytest.mark.parametrize(
    ("changes", "option"),
    [({"clock": "sometimes"}, "--clock"), ({"rate_hz": 0.0}, "--rate"), ({"phase_timeout_s": -1.0}, "--phase-timeout")],
)
def test_every_record_checks_its_values(changes: dict, option: str) -> None:
    for cls in (UpOptions, NodeOptions):
        with pytest.raises(UsageError, match=option):
            cls(**changes)


def test_up_refuses_listen_with_connect() -> None:
    with pytest.raises(UsageError, match="--listen"):
        UpOptions(listen="tcp/127.0.0.1:7447", connect="tcp/127.0.0.1:7448")
