"""Deployment: the compose file is valid and consistent, and the very same services run across network namespaces
(one per host) reproduce the single-host run."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest
import yaml

from commnav_swarm.history import summary
from commnav_swarm.launch import netns
from commnav_swarm.recording.mcap_log import read_history
from tests.integration.swarm import commnav, summary_of

ROOT = Path(__file__).resolve().parents[2]
COMPOSE = ROOT / "docker" / "compose.yaml"
DOCKERFILE = ROOT / "docker" / "Dockerfile"
ROLES = {"world", "channel", "base", "recorder", "robot"}

needs_compose = pytest.mark.skipif(
    shutil.which("docker-compose") is None, reason="docker-compose is not installed (.ci/run installs Debian's)"
)


@needs_compose
def test_compose_file_is_valid_and_consistent() -> None:
    svcs = netns.services(COMPOSE)
    assert set(svcs) == ROLES | {"router"}
    assert netns.entrypoint(DOCKERFILE) == ("commnav",)
    router = svcs["router"]
    assert router.command[0] == "router"
    listen = router.command[router.command.index("--listen") + 1]
    port = listen.rsplit(":", 1)[1]
    assert any(p.endswith(f":{port}/tcp") or p.endswith(f":{port}") or p == port for p in router.ports)
    for role in ROLES:
        svc = svcs[role]
        assert svc.command[:2] == ("node", role), role
        env = svc.environment
        assert env["COMMNAV_CONNECT"] == f"tcp/router:{port}", role  # every client dials the router it exposes
        assert any(env["COMMNAV_SCENARIO"] == target for _, target in svc.volumes), role  # the scenario is mounted
        assert env["COMMNAV_ROBOTS"] == svcs["world"].environment["COMMNAV_ROBOTS"]  # all agree on the swarm size
    assert "--id" not in svcs["robot"].command  # robots claim their ids, so the service scales
    record = svcs["recorder"].environment["COMMNAV_RECORD"]
    assert any(record.startswith(target + "/") for source, target in svcs["recorder"].volumes if "/" not in source)
    assert "recorder" in svcs["world"].command  # the world waits for the recorder before the first tick


@needs_compose
def test_compose_rejects_a_broken_file(tmp_path: Path) -> None:
    broken = tmp_path / "compose.yaml"
    broken.write_text(COMPOSE.read_text().replace("condition: service_healthy", "condition: service_happy"))
    with pytest.raises(ValueError, match="service_happy"):
        netns.services(broken)


@needs_compose
@pytest.mark.skipif(netns.can_run() is not None, reason=f"multi-host test skipped: {netns.can_run()}")
def test_multi_host_namespaces_reproduce_the_single_host_run(tmp_path: Path) -> None:
    robots = 4
    deployment, svcs = netns.deploy(COMPOSE, DOCKERFILE, tmp_path, robots)
    try:
        world = deployment.hosts["world"]
        recorder = deployment.hosts["recorder"]
        assert world.process.wait(timeout=300) == 0, world.log.read_text()[-2000:]
        assert recorder.process.wait(timeout=60) == 0, recorder.log.read_text()[-2000:]
        addresses = {h.address for h in deployment.hosts.values()}
        assert len(addresses) == len(deployment.hosts) == 5 + robots  # one host per container
    finally:
        deployment.teardown()
    record_target = svcs["recorder"].environment["COMMNAV_RECORD"]
    volume = next(src for src, target in svcs["recorder"].volumes if record_target.startswith(target + "/"))
    mcap = deployment.volume_path(volume) / Path(record_target).name
    multi_host = summary(read_history(mcap))
    scenario = next(src for src, target in svcs["world"].volumes if target.endswith("scenario.toml"))
    single_host = summary_of(commnav("sim", "--scenario", scenario, "--json"))
    assert multi_host.history_sha256 == single_host["history_sha256"]
    logs = " ".join((tmp_path / f"robot{i}.log").read_text() for i in range(1, robots + 1))
    claimed = sorted(int(j) for j in re.findall(r"alive as commnav/default/alive/(\d+)", logs))
    assert claimed == list(range(robots))  # the scaled robot service claimed every id once
    assert subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout.count(deployment.tag) == 0


SECURE = ROOT / "docker" / "secure"


@needs_compose
def test_secure_override_gives_every_node_its_own_tls_identity() -> None:
    proc = subprocess.run(
        ["docker-compose", "-f", str(COMPOSE), "-f", str(SECURE / "compose.secure.yaml"), "config"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    services = yaml.safe_load(proc.stdout)["services"]
    assert services["router"]["command"] == ["router", "--zenoh-config", "/etc/commnav/zenoh/router.json5"]
    identities = set()
    for name, svc in services.items():
        if name in ("router", "robot"):
            continue
        env = svc["environment"]
        assert env["COMMNAV_CONNECT"] == "tls/router:7447", name
        config = Path(env["COMMNAV_ZENOH_CONFIG"])
        identities.add(config.stem)
        assert (SECURE / "zenoh" / config.name).is_file(), name
    assert identities == {"world", "channel", "base", "recorder", "robot-0", "robot-1", "robot-2", "robot-3"}


def test_committed_secure_configs_are_what_the_generator_writes(tmp_path: Path) -> None:
    from commnav_swarm.launch.security import write_profile

    files = write_profile(tmp_path, Path("/etc/commnav/certs"), ["tls/0.0.0.0:7447"], "default", robots=4)
    for who, path in files.items():
        assert (SECURE / "zenoh" / path.name).read_text() == path.read_text(), who
    assert sorted(p.name for p in (SECURE / "zenoh").iterdir()) == sorted(p.name for p in files.values())
