"""Robots spread over several machines against one router, started by hand the way the README's "Robots on
several machines" section says: four emulated hosts (Linux network namespaces on a bridge, each with its own
address), the router and the world, channel proxy, base and recorder on one, two robots on each of the other three.
The lockstep run reproduces the single-process run."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from commnav_swarm.history import summary
from commnav_swarm.launch import netns
from commnav_swarm.recording.mcap_log import read_history
from tests.integration.swarm import commnav, summary_of

ROBOT_HOSTS = ("robotsa", "robotsb", "robotsc")
ROBOTS_PER_HOST = 2
ROBOTS = len(ROBOT_HOSTS) * ROBOTS_PER_HOST
STEPS = 120


@pytest.mark.skipif(netns.can_run() is not None, reason=f"multi-host test skipped: {netns.can_run()}")
@pytest.mark.parametrize("secure", [False, True], ids=["tcp", "secure"])
def test_robots_on_three_hosts_reproduce_the_single_host_run(tmp_path: Path, secure: bool) -> None:
    infra_address = f"{netns.SUBNET}.1"  # the first host added
    if secure:  # the README's commands: certificates and configurations made once, on a trusted machine
        made = commnav(
            "secure-config",
            "--out",
            str(tmp_path / "zenoh"),
            "--robots",
            str(ROBOTS),
            "--certs",
            str(tmp_path / "certs"),
            "--make-certs",
            str(tmp_path / "certs"),
            "--router-san",
            f"IP:{infra_address}",
        )
        assert made.returncode == 0, made.stderr
    d = netns.NetnsDeployment(tmp_path)
    record = tmp_path / "run.mcap"
    try:
        infra = d.add_host("infra", "infra")
        assert infra.address == infra_address
        for label in ROBOT_HOSTS:
            d.add_host(label, "robot")
        router = f"{'tls' if secure else 'tcp'}/{infra.address}:7447"
        common = ("--connect", router, "--scenario", "fig3", "--robots", str(ROBOTS), "--set", f"steps={STEPS}")

        def start(label: str, *argv: str, node: str | None = None) -> None:
            config = ("--zenoh-config", str(tmp_path / "zenoh" / f"{node}.json5")) if secure and node else ()
            d.run(label, netns.Service(label, (*argv, *config), {}, ()), ("commnav",))

        if secure:
            start("infra", "router", "--zenoh-config", str(tmp_path / "zenoh" / "router.json5"))
        else:
            start("infra", "router", "--listen", "tcp/0.0.0.0:7447")
        start("infra", "node", "world", *common, "--require", "recorder", node="world")
        start("infra", "node", "channel", *common, node="channel")
        start("infra", "node", "base", *common, node="base")
        start("infra", "node", "recorder", *common, "--record", str(record), node="recorder")
        for h, label in enumerate(ROBOT_HOSTS):
            for i in range(ROBOTS_PER_HOST):
                j = h * ROBOTS_PER_HOST + i  # under TLS a robot's id is its certificate's; else it claims one
                start(label, "node", "robot", *common, *(("--id", str(j)) if secure else ()), node=f"robot-{j}")
        world, recorder = infra.processes[1], infra.processes[4]
        assert world.wait(timeout=300) == 0, infra.logs[1].read_text()[-2000:]
        assert recorder.wait(timeout=60) == 0, infra.logs[4].read_text()[-2000:]
        claimed: dict[str, list[int]] = {}
        for label in ROBOT_HOSTS:
            host = d.hosts[label]
            for process, log in zip(host.processes, host.logs, strict=True):
                assert process.wait(timeout=60) == 0, log.read_text()[-2000:]
                ids = re.findall(r"alive as commnav/default/alive/(\d+)", log.read_text())
                claimed.setdefault(label, []).extend(int(j) for j in ids)
    finally:
        d.teardown()
    assert len({h.address for h in d.hosts.values()}) == 1 + len(ROBOT_HOSTS)
    assert all(len(ids) == ROBOTS_PER_HOST for ids in claimed.values())  # every robot process claimed one id
    assert sorted(j for ids in claimed.values() for j in ids) == list(range(ROBOTS))
    multi_host = summary(read_history(record))
    single_host = summary_of(
        commnav("sim", "--scenario", "fig3", "--robots", str(ROBOTS), "--steps", str(STEPS), "--json")
    )
    assert multi_host.history_sha256 == single_host["history_sha256"]
    assert multi_host.steps == STEPS and multi_host.lost_robots == []
