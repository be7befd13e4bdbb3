"""The compose deployment, run in Linux network namespaces: one "host" per container, linked by a bridge.

There is no Docker engine on the machines this project is tested on, so the multi-host test runs the services of
``docker/compose.yaml`` as processes, each in its own network namespace with its own address, talking only over
veth links through a bridge — with exactly the command (the image's ENTRYPOINT + the service's ``command``) and
environment that ``docker-compose config`` resolves for each service. Volume targets that appear in the environment
are mapped to their host sources, and every namespace resolves the service names (``router``, ...) through
``/etc/netns/<ns>/hosts``, as Docker's DNS would. Needs root and iproute2.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from commnav_swarm.processes import ROLE

PREFIX = "cns"
SUBNET = "10.213.0"


@dataclass(frozen=True)
class Service:
    """One compose service as docker-compose resolved it."""

    name: str
    command: tuple[str, ...]
    environment: dict[str, str]
    volumes: tuple[tuple[str, str], ...]  # (source, target); named volumes have a bare name as source
    ports: tuple[str, ...] = ()


def compose_config(compose_file: Path, env: dict[str, str] | None = None) -> dict[str, Any]:
    """``docker-compose -f FILE config`` parsed (anchors merged, variables interpolated)."""
    import yaml

    exe = shutil.which("docker-compose")
    if exe is None:
        raise FileNotFoundError("docker-compose is not installed (Debian: apt-get install docker-compose)")
    proc = subprocess.run(
        [exe, "-f", str(compose_file), "config"],
        capture_output=True,
        text=True,
        check=False,
        env={**os.environ, **(env or {})},
        timeout=120,
    )
    if proc.returncode != 0:
        raise ValueError(f"{compose_file}: docker-compose config failed: {proc.stderr.strip()}")
    return yaml.safe_load(proc.stdout)


def services(compose_file: Path, env: dict[str, str] | None = None) -> dict[str, Service]:
    config = compose_config(compose_file, env)
    out = {}
    for name, svc in config["services"].items():
        vols = []
        for v in svc.get("volumes", []):
            if isinstance(v, dict):
                vols.append((str(v["source"]), str(v["target"])))
            else:
                src, target = v.split(":")[:2]
                vols.append((src, target))
        ports = tuple(str(p if not isinstance(p, dict) else p.get("target")) for p in svc.get("ports", []))
        out[name] = Service(
            name,
            tuple(svc.get("command", [])),
            {k: str(v) for k, v in (svc.get("environment") or {}).items()},
            tuple(vols),
            ports,
        )
    return out


def entrypoint(dockerfile: Path) -> tuple[str, ...]:
    """The exec-form ENTRYPOINT of a Dockerfile."""
    for line in dockerfile.read_text().splitlines():
        if line.strip().startswith("ENTRYPOINT"):
            return tuple(json.loads(line.strip()[len("ENTRYPOINT") :].strip()))
    raise ValueError(f"{dockerfile}: no ENTRYPOINT")


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, timeout=30)


@dataclass
class Host:
    """One emulated machine: a namespace with its address, and the processes started in it (several robots may
    share a host, as they share a real machine)."""

    name: str  # namespace
    address: str
    service: str
    processes: list[subprocess.Popen[bytes]] = field(default_factory=list)
    logs: list[Path] = field(default_factory=list)

    @property
    def process(self) -> subprocess.Popen[bytes] | None:
        """The first process started on this host."""
        return self.processes[0] if self.processes else None

    @property
    def log(self) -> Path | None:
        """The first process's output."""
        return self.logs[0] if self.logs else None


@dataclass
class NetnsDeployment:
    """Namespaces ``cns-*`` on a bridge ``SUBNET.0/24``; ``run`` starts a service instance in its own namespace."""

    workdir: Path
    hosts: dict[str, Host] = field(default_factory=dict)
    _volumes: dict[str, Path] = field(default_factory=dict)

    def __post_init__(self) -> None:
        existing = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
        serial = os.getpid() % 10000
        while f"{PREFIX}{serial}-" in existing:  # a stale deployment of an earlier process with the same tag
            serial = (serial + 1) % 10000
        self.tag = f"{PREFIX}{serial}"
        self.bridge_ns = f"{self.tag}-sw"
        _ip("netns", "add", self.bridge_ns)
        _ip("-n", self.bridge_ns, "link", "set", "lo", "up")
        _ip("-n", self.bridge_ns, "link", "add", "br0", "type", "bridge")
        _ip("-n", self.bridge_ns, "link", "set", "br0", "up")

    def add_host(self, label: str, service: str) -> Host:
        """A namespace with one veth on the bridge and the next free address."""
        index = len(self.hosts) + 1
        ns = f"{self.tag}-{label}"
        _ip("netns", "add", ns)
        _ip("-n", ns, "link", "set", "lo", "up")
        _ip(
            "link",
            "add",
            f"{self.tag}v{index}",
            "netns",
            ns,
            "type",
            "veth",
            "peer",
            "name",
            f"p{index}",
            "netns",
            self.bridge_ns,
        )
        _ip("-n", ns, "link", "set", f"{self.tag}v{index}", "name", "eth0")
        _ip("-n", ns, "addr", "add", f"{SUBNET}.{index}/24", "dev", "eth0")
        _ip("-n", ns, "link", "set", "eth0", "up")
        _ip("-n", self.bridge_ns, "link", "set", f"p{index}", "master", "br0")
        _ip("-n", self.bridge_ns, "link", "set", f"p{index}", "up")
        host = Host(ns, f"{SUBNET}.{index}", service)
        self.hosts[label] = host
        return host

    def write_hosts_files(self) -> None:
        """Every namespace resolves every service name (the first host running it), like Docker's DNS."""
        names: dict[str, str] = {}
        for h in self.hosts.values():
            names.setdefault(h.service, h.address)
        text = "127.0.0.1 localhost\n" + "".join(f"{addr} {name}\n" for name, addr in names.items())
        for h in self.hosts.values():
            d = Path("/etc/netns") / h.name
            d.mkdir(parents=True, exist_ok=True)
            (d / "hosts").write_text(text)

    def volume_path(self, source: str) -> Path:
        """A host path for a compose volume source (bind mounts as given, named volumes in the work directory)."""
        if source.startswith("/") or source.startswith("."):
            return Path(source)
        if source not in self._volumes:
            self._volumes[source] = Path(tempfile.mkdtemp(prefix=f"vol-{source}-", dir=self.workdir))
        return self._volumes[source]

    def run(self, label: str, svc: Service, argv0: tuple[str, ...]) -> Host:
        """Start ``svc`` (ENTRYPOINT ``argv0`` + its command, its environment) in host ``label``."""
        host = self.hosts[label]
        env = {"PATH": os.environ.get("PATH", "/usr/bin:/bin"), "HOME": str(self.workdir)}
        for key, value in svc.environment.items():
            for source, target in svc.volumes:
                if value == target or value.startswith(target.rstrip("/") + "/"):
                    value = str(self.volume_path(source)) + value[len(target) :]
            env[key] = value
        for var in ("COMMNAV_HEALTH_FILE",):
            if var in env:  # per-host /tmp: the namespaces share this machine's file system
                env[var] = str(self.workdir / f"{label}.health")
        program = shutil.which(argv0[0]) or argv0[0]
        log_path = self.workdir / (f"{label}.log" if not host.processes else f"{label}-{len(host.processes)}.log")
        host.logs.append(log_path)
        with open(log_path, "wb") as log:
            process = subprocess.Popen(
                [
                    "ip",
                    "netns",
                    "exec",
                    host.name,
                    "env",
                    "-i",
                    *(f"{k}={v}" for k, v in env.items()),
                    program,
                    *argv0[1:],
                    *svc.command,
                ],
                stdout=log,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
            )
        host.processes.append(process)
        return host

    def teardown(self) -> None:
        for h in self.hosts.values():
            for process in h.processes:
                if process.poll() is None:
                    process.terminate()
                    try:
                        process.wait(timeout=10)
                    except subprocess.TimeoutExpired:
                        process.kill()
                        process.wait()
        for h in self.hosts.values():
            subprocess.run(["ip", "netns", "del", h.name], capture_output=True, check=False)
            shutil.rmtree(Path("/etc/netns") / h.name, ignore_errors=True)
        subprocess.run(["ip", "netns", "del", self.bridge_ns], capture_output=True, check=False)


def can_run() -> str | None:
    """None if namespaces can be made here, else the reason they cannot."""
    if os.geteuid() != 0:
        return "network namespaces need root"
    if shutil.which("ip") is None:
        return "iproute2 (`ip`) is not installed"
    probe = f"{PREFIX}probe{os.getpid() % 10000}"
    made = subprocess.run(["ip", "netns", "add", probe], capture_output=True, text=True)
    if made.returncode != 0:
        return f"cannot create a network namespace: {made.stderr.strip()}"
    subprocess.run(["ip", "netns", "del", probe], capture_output=True)
    return None


def deploy(
    compose_file: Path, dockerfile: Path, workdir: Path, robots: int, env: dict[str, str] | None = None
) -> tuple[NetnsDeployment, dict[str, Service]]:
    """Start every service of the compose file — ``robots`` instances of ``robot`` — each in its own namespace."""
    svcs = services(compose_file, {**(env or {}), "COMMNAV_ROBOTS": str(robots)})
    argv0 = entrypoint(dockerfile)
    d = NetnsDeployment(workdir)  # creates only the bridge namespace, which teardown() removes
    try:
        labels = []
        for name in svcs:
            per_robot = name in ROLE and ROLE[name].per_robot  # a service per role of the table, plus the router
            for i in range(robots if per_robot else 1):
                label = f"{name}{i + 1}" if per_robot else name
                d.add_host(re.sub(r"[^a-z0-9]", "", label), name)
                labels.append((re.sub(r"[^a-z0-9]", "", label), name))
        d.write_hosts_files()
        for label, name in labels:
            d.run(label, svcs[name], argv0)
    except BaseException:
        d.teardown()
        raise
    return d, svcs
