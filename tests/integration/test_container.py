"""The compose deployment for real: the project's image, built offline, run by Docker with docker/compose.yaml.

The test starts its own Docker daemon (own data root, exec root, pid file and socket; the clients reach it through
DOCKER_HOST), builds ``commnav-swarm:latest`` with ``docker/build-image.sh --offline`` (wheels built on this host, a
Debian base made by mmdebstrap and cached under ``$COMMNAV_BASE_CACHE``, default /var/cache/commnav-swarm/), and
then runs the swarm three times with that one image:

* ``docker-compose -f docker/compose.yaml up --scale robot=4``: the recording copied out of the ``runs`` volume has
  the same ``history_sha256`` as ``commnav sim`` on docker/scenario.toml (both read and run by the image's code, so
  that the comparison holds the code fixed even while the working tree changes under a long test);
* the same with docker/secure/compose.secure.yaml (mutual TLS, access control), where every container holds ca.crt
  and its own certificate and key only, and a robot container cannot read another node's key;
* a robot container killed (``docker kill``) mid-run: the run completes and the recording reports that robot lost.

The daemon runs with ``--iptables=false --ip6tables=false --ip-forward=false --bridge=none``: it adds no firewall
tables, no ``docker0`` bridge and leaves ``net.ipv4.ip_forward`` alone (containers of one compose network talk over
its bridge, which ``docker-compose down`` removes; published ports go through docker-proxy). Teardown stops the
daemon, deletes its directories, removes whatever of those it left anyway, and fails if the machine's links, sysctl
or firewall differ from before. Where no daemon can be started the tests skip with the reason — under CI (CI=true)
they fail instead.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import tempfile
import time
import tomllib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from commnav_swarm.bus.zenoh_bus import ZenohBus, ZenohOptions
from tests.integration.swarm import free_port, wait_until

pytestmark = [pytest.mark.container, pytest.mark.timeout(900)]

ROOT = Path(__file__).resolve().parents[2]
DOCKER_DIR = ROOT / "docker"
COMPOSE = DOCKER_DIR / "compose.yaml"
SECURE = DOCKER_DIR / "secure" / "compose.secure.yaml"
SCENARIO = DOCKER_DIR / "scenario.toml"
ROBOTS = 4
RUN_TIMEOUT_S = 300
IMAGE = "commnav-swarm:latest"
IP_FORWARD = Path("/proc/sys/net/ipv4/ip_forward")
# Paths dockerd 20.10 and its containerd write whatever their roots: the trust key, the plugin and shim socket dirs.
DAEMON_LINKS = ("docker0", "br-", "veth")
DAEMON_FILES = (Path("/etc/docker/key.json"), Path("/run/docker"), Path("/run/containerd"))


def unavailable(reason: str) -> None:
    """Skip with ``reason`` — or, under CI, fail: CI must run the containers."""
    if os.environ.get("CI", "").lower() == "true":
        pytest.fail(f"container test cannot run under CI: {reason}")
    pytest.skip(reason)


@dataclass(frozen=True)
class MachineState:
    """What a Docker daemon may change on the host: network links, IPv4 forwarding, firewall tables, its files."""

    links: frozenset[str]  # docker0, br-* (compose networks), veth* (containers' ends)
    ip_forward: str
    firewall: str
    files: frozenset[Path]

    @staticmethod
    def now() -> MachineState:
        out = subprocess.run(["ip", "-o", "link", "show"], capture_output=True, text=True, check=True).stdout
        names = re.findall(r"^\d+: ([^:@]+)", out, flags=re.M)
        links = frozenset(n for n in names if n.startswith(DAEMON_LINKS))
        files = frozenset(p for p in DAEMON_FILES if p.exists())
        return MachineState(links, IP_FORWARD.read_text().strip(), firewall_rules(), files)


def firewall_rules() -> str:
    """The host's nftables ruleset (nft) or iptables rules (iptables-save), whichever tool exists; "" if neither."""
    if shutil.which("nft"):
        return subprocess.run(["nft", "list", "ruleset"], capture_output=True, text=True).stdout
    out = []
    for tool in ("iptables-save", "ip6tables-save"):
        if shutil.which(tool):
            lines = subprocess.run([tool], capture_output=True, text=True).stdout.splitlines()
            out += [line for line in lines if not line.startswith("#")]  # comments carry timestamps
    return "\n".join(out)


@dataclass
class Engine:
    """A private dockerd and the clients pointed at it."""

    state_dir: Path
    before: MachineState
    process: subprocess.Popen[bytes] | None = None
    projects: list[str] = field(default_factory=list)

    @property
    def env(self) -> dict[str, str]:
        return {**os.environ, "DOCKER_HOST": f"unix://{self.state_dir / 'docker.sock'}"}

    def start(self) -> str | None:
        """Start dockerd; None once it answers, else why it could not be started."""
        d = self.state_dir
        log = open(d / "dockerd.log", "wb")  # noqa: SIM115 (kept open for the daemon's lifetime)
        paths = {"--data-root": d / "data", "--exec-root": d / "exec", "--pidfile": d / "dockerd.pid"}
        argv = ["dockerd", "-H", f"unix://{d / 'docker.sock'}", *(a for k, v in paths.items() for a in (k, str(v)))]
        argv += ["--iptables=false", "--ip6tables=false", "--ip-forward=false", "--bridge=none"]  # see above
        self.process = subprocess.Popen(
            argv,
            stdout=log,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            start_new_session=True,
        )
        log.close()
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                return f"dockerd exited with {self.process.returncode}: {self.log_tail()}"
            if (d / "docker.sock").exists() and self.docker("version", check=False).returncode == 0:
                return None
            time.sleep(0.2)
        return f"dockerd did not answer within 60 s: {self.log_tail()}"

    def log_tail(self, chars: int = 1500) -> str:
        return (self.state_dir / "dockerd.log").read_text(errors="replace")[-chars:]

    def docker(self, *args: str, check: bool = True, timeout: float = 120) -> subprocess.CompletedProcess[str]:
        proc = subprocess.run(["docker", *args], capture_output=True, text=True, env=self.env, timeout=timeout)
        if check:
            assert proc.returncode == 0, f"docker {' '.join(args)}: {proc.stderr[-2000:]}"
        return proc

    def compose(
        self, project: str, files: tuple[Path, ...], env: dict[str, str], *args: str, check: bool = True
    ) -> subprocess.CompletedProcess[str]:
        if project not in self.projects:
            self.projects.append(project)
        argv = ["docker-compose", "-p", project, *(a for f in files for a in ("-f", str(f))), *args]
        proc = subprocess.run(argv, capture_output=True, text=True, env={**self.env, **env}, timeout=RUN_TIMEOUT_S)
        if check:
            assert proc.returncode == 0, f"{' '.join(argv[3:])}: {proc.stderr[-3000:]}"
        return proc

    def stop(self) -> None:
        """Stop the daemon, delete its state, undo what it did to the host; fail if the host is not as it was."""
        try:
            if self.process is not None and self.process.poll() is None:
                for project in self.projects:  # containers, networks and volumes the runs left (normally none)
                    subprocess.run(
                        ["docker-compose", "-p", project, "-f", str(COMPOSE), "down", "-v", "--remove-orphans"],
                        capture_output=True,
                        env=self.env,
                        timeout=120,
                    )
                ids = self.docker("ps", "-aq", check=False).stdout.split()
                if ids:
                    self.docker("rm", "-f", "-v", *ids, check=False)
                self.process.send_signal(signal.SIGTERM)
                try:
                    self.process.wait(timeout=60)
                except subprocess.TimeoutExpired:
                    os.killpg(self.process.pid, signal.SIGKILL)
                    self.process.wait(timeout=30)
        finally:
            mounts = Path("/proc/mounts").read_text().split("\n")
            inside = [line.split()[1] for line in mounts if line and line.split()[1].startswith(str(self.state_dir))]
            for mountpoint in sorted(inside, key=len, reverse=True):  # anything the daemon left mounted
                subprocess.run(["umount", "-l", mountpoint], capture_output=True)
            shutil.rmtree(self.state_dir, ignore_errors=True)
            self.restore_host()

    def restore_host(self) -> None:
        after = MachineState.now()
        for link in after.links - self.before.links:
            subprocess.run(["ip", "link", "delete", link], capture_output=True)
        for path in after.files - self.before.files:
            if path.is_dir():
                shutil.rmtree(path, ignore_errors=True)
            else:
                path.unlink(missing_ok=True)
        if IP_FORWARD.read_text().strip() != self.before.ip_forward:
            IP_FORWARD.write_text(self.before.ip_forward + "\n")
        restored = MachineState.now()
        assert restored == self.before, f"the daemon left the host changed: {restored} (before: {self.before})"


def engine_unavailable() -> str | None:
    """Why no private Docker daemon can be run here, or None."""
    if os.geteuid() != 0:
        return "starting dockerd needs root"
    for tool in ("dockerd", "docker", "docker-compose", "ip"):
        if shutil.which(tool) is None:
            return f"{tool} is not installed (.ci/run installs docker.io, docker-compose and mmdebstrap)"
    return None


@pytest.fixture(scope="module")
def engine() -> Iterator[Engine]:
    """A private dockerd with commnav-swarm:latest built offline; stopped and cleaned up after the module."""
    reason = engine_unavailable()
    if reason is not None:
        unavailable(reason)
    eng = Engine(Path(tempfile.mkdtemp(prefix="commnav-dockerd-")), MachineState.now())
    try:
        reason = eng.start()
        if reason is not None:
            unavailable(reason)
        cache = Path(os.environ.get("COMMNAV_BASE_CACHE", "/var/cache/commnav-swarm"))
        if not (cache / "bookworm-python3.tar").is_file() and shutil.which("mmdebstrap") is None:
            unavailable(f"no cached base image in {cache} and mmdebstrap is not installed")
        started = time.monotonic()
        build = subprocess.run(
            [str(DOCKER_DIR / "build-image.sh"), "--offline", "--make-base"],
            capture_output=True,
            text=True,
            env=eng.env,
            timeout=600,
        )
        assert build.returncode == 0, f"offline image build failed: {build.stderr[-3000:]}"
        print(f"offline image build: {time.monotonic() - started:.1f} s")
        yield eng
    finally:
        eng.stop()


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
        """``up -d`` with the image already built; on failure, say why with the containers' logs."""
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
        proc = self.engine.docker("wait", self.container(service), timeout=RUN_TIMEOUT_S)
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
from commnav_swarm.history import summary
from commnav_swarm.recording.mcap_log import read_history
h = read_history(Path(sys.argv[1]))
print(json.dumps({"summary": summary(h), "alive_steps": [int(n) for n in h.alive.sum(axis=0)]}))
"""


def recording_facts(engine: Engine, mcap: Path) -> dict:
    """The recording's summary and, per robot, the steps it was in the roster — read by the image's code."""
    proc = engine.docker(
        "run", "--rm", "--network", "none", "-v", f"{mcap}:/tmp/run.mcap:ro", "--entrypoint", "python3", IMAGE,
        "-c", FACTS, "/tmp/run.mcap",
    )  # fmt: skip
    return json.loads(proc.stdout)


def sim_digest(engine: Engine, scenario: Path) -> str:
    """``commnav sim`` on the scenario, in the image (the code that ran the containers)."""
    proc = engine.docker(
        "run", "--rm", "--network", "none", "-v", f"{scenario}:/etc/commnav/scenario.toml:ro", IMAGE,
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
