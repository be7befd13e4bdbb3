"""The compose deployment for real: the project's image, built offline, run by Docker with docker/compose.yaml.

Runs only when asked (``COMMNAV_CONTAINER_TESTS=1``, ``CI=true`` or ``pytest -m container``; .ci/run asks): the
default ``pytest`` skips it at collection and touches no container engine. The engine is the host's running one
(``DOCKER_HOST`` or the default socket) or, where none runs, a private dockerd started for the test; what either
changes on the host is undone and checked afterwards (tests/integration/engine.py). ``commnav-swarm:<tag>`` is built
with ``docker/build-image.sh --offline`` (wheels built on this host, a Debian base made by mmdebstrap and cached
under ``$COMMNAV_BASE_CACHE``, default /var/cache/commnav-swarm/), and the swarm runs three times with that image:

* ``docker-compose -f docker/compose.yaml up --scale robot=4``: the recording copied out of the ``runs`` volume has
  the same ``history_sha256`` as ``commnav sim`` on docker/scenario.toml (both read and run by the image's code, so
  that the comparison holds the code fixed even while the working tree changes under a long test);
* the same with docker/secure/compose.secure.yaml (mutual TLS, access control), where every container holds ca.crt
  and its own certificate and key only, and a robot container cannot read another node's key;
* a robot container killed (``docker kill``) mid-run: the run completes and the recording reports that robot lost.

Where no engine can be used the tests skip with the reason; under CI (CI=true) they fail instead.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import time
import tomllib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from commnav_swarm.bus.zenoh_bus import ZenohBus, ZenohOptions
from tests.integration.engine import (
    BASE_TARBALL,
    BUILD_S,
    COMPOSE,
    COMPOSE_S,
    ROOT,
    Engine,
    Unavailable,
    open_engine,
    signals_interrupt,
    unavailable,
)
from tests.integration.swarm import free_port, wait_until

# A test's timeout covers its fixtures: the first one's includes the image build.
pytestmark = [pytest.mark.container, pytest.mark.timeout(BUILD_S + 2 * COMPOSE_S)]

DOCKER_DIR = ROOT / "docker"
SECURE = DOCKER_DIR / "secure" / "compose.secure.yaml"
SCENARIO = DOCKER_DIR / "scenario.toml"
ROBOTS = 4


@pytest.fixture(scope="module")
def engine() -> Iterator[Engine]:
    """The engine with ``commnav-swarm:<tag>`` built offline; everything undone (and checked) after the module."""
    with signals_interrupt():
        try:
            eng = open_engine()
        except Unavailable as why:
            unavailable(str(why))
        try:
            if not BASE_TARBALL.is_file() and shutil.which("mmdebstrap") is None:
                unavailable(f"no cached base image {BASE_TARBALL} and mmdebstrap is not installed")
            started = time.monotonic()
            print(eng.build(), f"in {time.monotonic() - started:.1f} s ({'private' if eng.private else 'host'} engine)")
            yield eng
        finally:
            eng.close()


@dataclass
class Run:
    """One compose project of a test: its files, environment and the containers it started."""

    engine: Engine
    project: str
    files: tuple[Path, ...]
    env: dict[str, str]

    def compose(self, *args: str, check: bool = True) -> subprocess.CompletedProcess[str]:
        return self.engine.compose(self.project, self.files, self.env, *args, check=check)

    def up(self, *args: str) -> None:
        """``up -d`` with the image already built, the project's networks opened first (``Engine.open_networks``);
        on failure, say why with the containers' logs."""
        created = self.compose("up", "--no-start", "--no-build", *args, check=False)
        assert created.returncode == 0, f"compose up --no-start failed: {created.stderr[-1500:]}"
        self.engine.open_networks(self.project)
        proc = self.compose("up", "-d", "--no-build", *args, check=False)
        assert proc.returncode == 0, f"compose up failed: {proc.stderr[-1500:]}\n{self.logs()}"

    def container(self, service: str, index: int = 1) -> str:
        """The id of the service's ``index``-th container (compose's labels, read with the fast docker client)."""
        project = f"label=com.docker.compose.project={self.project}"
        fmt = '{{.ID}} {{.Label "com.docker.compose.service"}} {{.Label "com.docker.compose.container-number"}}'
        rows = [
            r.split() for r in self.engine.docker("ps", "-a", "--filter", project, "--format", fmt).stdout.splitlines()
        ]
        found = [cid for cid, svc, number in rows if svc == service and number == str(index)]
        assert len(found) == 1, f"no container {index} of {service}: {rows}"
        return found[0]

    def logs(self) -> str:
        return self.compose("logs", "--no-color", "--tail", "40", check=False).stdout[-6000:]

    def wait_exit(self, service: str) -> int:
        """``docker wait`` for the service's container; its exit code."""
        proc = self.engine.docker("wait", self.container(service), timeout=COMPOSE_S)
        return int(proc.stdout.strip())

    def finish(self, tmp: Path) -> Path:
        """Wait for world and recorder to exit 0; the recording copied out of the ``runs`` volume."""
        for service in ("world", "recorder"):
            code = self.wait_exit(service)
            assert code == 0, f"{service} exited with {code}:\n{self.logs()}"
        mcap = tmp / f"{self.project}.mcap"
        self.engine.docker("cp", f"{self.container('recorder')}:/data/run.mcap", str(mcap))
        return mcap

    def down(self) -> None:
        self.compose("down", "-v", "--remove-orphans", check=False)
        leftovers = self.engine.docker("ps", "-aq", "--filter", f"label=com.docker.compose.project={self.project}")
        volumes = self.engine.docker(
            "volume", "ls", "-q", "--filter", f"label=com.docker.compose.project={self.project}"
        )
        assert leftovers.stdout.strip() == volumes.stdout.strip() == "", "compose down left containers or volumes"


def compose_run(engine: Engine, name: str, files: tuple[Path, ...], env: dict[str, str] | None = None) -> Run:
    project = f"cnt{os.getpid()}{name}"
    return Run(engine, project, files, {"COMMNAV_ROUTER_PORT": str(free_port()), **(env or {})})


# Both sides of the comparison run the image's own code: the recording's summary and `commnav sim`.
FACTS = """import json, sys
from pathlib import Path
import msgspec
from commnav_swarm.history import summary
from commnav_swarm.recording.mcap_log import read_history
h = read_history(Path(sys.argv[1]))
print(json.dumps({"summary": msgspec.to_builtins(summary(h)), "alive_steps": [int(n) for n in h.alive.sum(axis=0)]}))
"""


def recording_facts(engine: Engine, mcap: Path) -> dict:
    """The recording's summary and, per robot, the steps it was in the roster — read by the image's code."""
    proc = engine.docker(
        "run", "--rm", "--network", "none", "-v", f"{mcap}:/tmp/run.mcap:ro", "--entrypoint", "python3", engine.image,
        "-c", FACTS, "/tmp/run.mcap",
    )  # fmt: skip
    return json.loads(proc.stdout)


def sim_digest(engine: Engine, scenario: Path) -> str:
    """``commnav sim`` on the scenario, in the image (the code that ran the containers)."""
    proc = engine.docker(
        "run", "--rm", "--network", "none", "-v", f"{scenario}:/etc/commnav/scenario.toml:ro", engine.image,
        "sim", "--scenario", "/etc/commnav/scenario.toml", "--json",
    )  # fmt: skip
    return json.loads(proc.stdout)["history_sha256"]


def test_compose_swarm_in_containers_reproduces_the_simulation(engine: Engine, tmp_path: Path) -> None:
    run = compose_run(engine, "plain", (COMPOSE,), {"COMMNAV_ROBOTS": str(ROBOTS)})
    started = time.monotonic()
    try:
        run.up("--scale", f"robot={ROBOTS}")
        mcap = run.finish(tmp_path)
        robot_logs = run.compose("logs", "--no-color", "robot").stdout
    finally:
        run.down()
    print(f"plain compose run: {time.monotonic() - started:.1f} s")
    claimed = sorted(int(j) for j in re.findall(r"alive as commnav/default/alive/(\d+)", robot_logs))
    assert claimed == list(range(ROBOTS))  # the scaled service's replicas claimed every id once
    assert recording_facts(engine, mcap)["summary"]["history_sha256"] == sim_digest(engine, SCENARIO)


CERT_MOUNTS = (
    '{{range .Mounts}}{{if eq (printf "%.17s" .Destination) "/etc/commnav/cert"}}{{.Destination}} {{end}}{{end}}'
)


# Run in robot 0's container: its uid, the head of its own key, every file holding a line of any of the swarm's keys
# (its own, the CA's, every other node's: one grep through the whole file system), reads of other nodes' key paths.
KEY_PROBE = """id -u; head -c 27 /etc/commnav/certs/robot-0.key; echo
for line in "$@"; do set -- "$@" -e "$line"; shift; done
held=$(grep -rlF "$@" / --exclude-dir=proc --exclude-dir=sys --exclude-dir=dev 2>/dev/null | tr '\\n' ' ')
echo "holding keys: $held"
cat /etc/commnav/certs/robot-1.key /etc/commnav/certs/ca.key /etc/commnav/certs/base.key 2>&1 || true
"""


def fingerprint(key: Path) -> str:
    """A line of a PEM key that no other file holds (its first line of base64)."""
    return key.read_text().splitlines()[1]


def test_secure_compose_swarm_gives_each_container_only_its_own_identity(engine: Engine, tmp_path: Path) -> None:
    certs = tmp_path / "certs"
    subprocess.run(
        ["bash", str(DOCKER_DIR / "secure" / "make-certs.sh"), str(certs), str(ROBOTS)],
        env={**os.environ, "KEY_OWNER": "10001:10001"},  # as the compose file's comment says
        check=True,
        capture_output=True,
        timeout=120,
    )
    keys = {k.name: k.stat() for k in certs.glob("*.key")}
    assert {oct(st.st_mode & 0o777) for st in keys.values()} == {"0o600"}  # readable by their owner only…
    assert keys.pop("ca.key").st_uid == os.geteuid()  # …the CA's staying with whoever made it
    assert {st.st_uid for st in keys.values()} == {10001}  # …and the nodes' given to the image's user
    run = compose_run(engine, "secure", (COMPOSE, SECURE), {"COMMNAV_ROBOTS": str(ROBOTS), "COMMNAV_CERTS": str(certs)})
    started = time.monotonic()
    try:
        run.up()
        mcap = run.finish(tmp_path)
        held = {}
        for service in ("router", "world", "channel", "base", "recorder", *(f"robot{j}" for j in range(ROBOTS))):
            mounts = engine.docker("inspect", "--format", CERT_MOUNTS, run.container(service)).stdout.split()
            held[service] = sorted(Path(m).name for m in mounts)
        probe = run.compose(
            "run", "--rm", "--no-deps", "--entrypoint", "sh", "robot0", "-c", KEY_PROBE,
            "probe", *(fingerprint(k) for k in sorted(certs.glob("*.key"))),
        )  # fmt: skip
    finally:
        run.down()
    print(f"secure compose run: {time.monotonic() - started:.1f} s")
    for service, names in held.items():
        who = "robot-" + service[len("robot") :] if service.startswith("robot") else service
        assert names == sorted(["ca.crt", f"{who}.crt", f"{who}.key"]), service
    uid, own, holding, *refused = probe.stdout.strip().splitlines()
    assert uid == "10001"
    assert own == "-----BEGIN PRIVATE KEY-----"  # robot 0 can read its own key…
    assert holding.split(": ", 1)[1].split() == ["/etc/commnav/certs/robot-0.key"]  # …the only key in its file system
    assert len(refused) == 3 and all("No such file" in line for line in refused), refused
    assert recording_facts(engine, mcap)["summary"]["history_sha256"] == sim_digest(engine, SCENARIO)


def longer_scenario(tmp: Path, steps: int) -> Path:
    """docker/scenario.toml with more steps (so that a robot can be killed while the run is under way)."""
    text = SCENARIO.read_text()
    assert "steps" not in tomllib.loads(text), "docker/scenario.toml sets steps: override it differently"
    path = tmp / "scenario.toml"
    path.write_text(f"{text.rstrip()}\nsteps = {steps}\n")
    path.chmod(0o644)  # read by the containers' user
    return path


def test_a_robot_container_killed_mid_run_is_reported_lost(engine: Engine, tmp_path: Path) -> None:
    steps, kill_at = 1500, 30  # a loaded 2-core machine ran ~470 steps between seeing step 30 and the kill landing
    scenario = longer_scenario(tmp_path, steps)
    run = compose_run(
        engine, "kill", (COMPOSE,), {"COMMNAV_ROBOTS": str(ROBOTS), "COMMNAV_SCENARIO_FILE": str(scenario)}
    )
    started = time.monotonic()
    ticks = [0]  # ticks seen (one per step); counted, not decoded: the host's code need not be the image's

    def on_tick(_key: str, _data: bytes, _t: object) -> None:
        ticks[0] += 1

    try:
        run.up("--scale", f"robot={ROBOTS}")
        give_up = time.monotonic() + 120
        watcher = ZenohBus.open(
            ZenohOptions(connect=(f"tcp/127.0.0.1:{run.env['COMMNAV_ROUTER_PORT']}",)),
            lambda: time.monotonic() < give_up,
        )
        try:
            watcher.subscribe("commnav/default/tick", on_tick)
            victim = run.container("robot", 2)
            claimed: list[str] = []

            def victim_claimed() -> bool:  # robots claim their ids before the first step
                logs = engine.docker("logs", victim)
                claimed[:] = re.findall(r"alive as commnav/default/alive/(\d+)", logs.stdout + logs.stderr)
                return bool(claimed)

            wait_until(victim_claimed, 180, "the robot container to claim an id")
            victim_id = int(claimed[0])
            wait_until(lambda: ticks[0] >= kill_at, 180, f"step {kill_at} of the compose run")
            asked_at = ticks[0]
            engine.docker("kill", victim)
            killed_at = ticks[0]
        finally:
            watcher.close()
        mcap = run.finish(tmp_path)
        assert engine.docker("inspect", "--format", "{{.State.ExitCode}}", victim).stdout.strip() == "137"  # SIGKILL
    finally:
        run.down()
    took = time.monotonic() - started
    print(f"compose run with a killed robot: {took:.1f} s (kill asked at step ~{asked_at}, done by ~{killed_at})")
    facts = recording_facts(engine, mcap)
    result, alive_steps = facts["summary"], facts["alive_steps"]
    assert result["steps"] == steps  # the run completed…
    assert result["lost_robots"] == [victim_id]  # …with the killed robot reported lost, and only that one
    assert kill_at <= alive_steps[victim_id] < steps  # lost mid-run, not at the start or the end
    assert all(alive_steps[j] == steps for j in range(ROBOTS) if j != victim_id)
