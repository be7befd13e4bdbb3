"""Helpers for integration tests: run ``commnav`` as users do, watch a live swarm from a second Zenoh client."""

from __future__ import annotations

import contextlib
import json
import os
import queue
import signal
import socket
import subprocess
import time
from collections.abc import Callable, Iterator
from pathlib import Path

from commnav_swarm.bus.zenoh_bus import ZenohBus, ZenohOptions
from commnav_swarm.protocol.messages import NodeEvent, RejectedMessage, Tick, decode


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextlib.contextmanager
def taken_port() -> Iterator[int]:
    """A loopback TCP port that something is listening on for as long as the block runs (a port in use)."""
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        yield int(taken.getsockname()[1])


def wait_until(condition: Callable[[], bool], timeout_s: float, what: str) -> None:
    """Poll ``condition`` until it holds; fail the test with ``what`` after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(0.02)


def commnav(*args: str, timeout_s: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["commnav", *args], capture_output=True, text=True, timeout=timeout_s)


def summary_of(proc: subprocess.CompletedProcess[str]) -> dict:
    assert proc.stdout.strip(), f"no JSON on stdout; stderr: {proc.stderr[-2000:]}"
    return json.loads(proc.stdout)


class LiveSwarm:
    """``commnav up … --listen`` in the background, plus a test client on the same router."""

    def __init__(
        self,
        tmp: Path,
        *args: str,
        scheme: str = "tcp",
        client_config: Path | None = None,
        swarm: str = "default",
    ) -> None:
        self.port = free_port()
        self.endpoint = f"{scheme}/127.0.0.1:{self.port}"
        self.record = tmp / "run.mcap"
        self.prefix = f"commnav/{swarm}"  # named, so that the test client knows the keys
        self.proc = subprocess.Popen(
            [
                "commnav",
                "up",
                "--listen",
                self.endpoint,
                "--record",
                str(self.record),
                "--swarm",
                swarm,
                "--json",
                *args,
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        give_up = time.monotonic() + 60  # the supervisor opens its router after spawning the nodes
        self.client = ZenohBus.open(
            ZenohOptions(connect=(self.endpoint,), config_file=client_config), lambda: time.monotonic() < give_up
        )
        self.ticks: queue.SimpleQueue[int] = queue.SimpleQueue()
        self.last_step = -1
        self.client.subscribe(f"{self.prefix}/tick", lambda _k, data, _t: self._tick(data))
        self.world_events: list[NodeEvent] = []
        self.client.subscribe(f"{self.prefix}/event/world", lambda _k, data, _t: self._event(data))

    def _tick(self, data: bytes) -> None:
        with contextlib.suppress(RejectedMessage):  # tests publish garbage on this key too
            self.last_step = max(self.last_step, decode(data, Tick).step)

    def _event(self, data: bytes) -> None:
        with contextlib.suppress(RejectedMessage):
            self.world_events.append(decode(data, NodeEvent))

    def wait_for_step(self, step: int, timeout_s: float = 120) -> None:
        wait_until(lambda: self.last_step >= step or self.proc.poll() is not None, timeout_s, f"step {step}")
        assert self.last_step >= step, f"the swarm ended before step {step}: {self.proc.stderr.read()[-2000:]}"

    def children(self) -> dict[str, int]:
        """Node name → pid of the supervisor's children (found through /proc)."""
        found = {}
        for entry in Path("/proc").iterdir():
            if not entry.name.isdigit():
                continue
            try:
                argv = (entry / "cmdline").read_bytes().split(b"\0")
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            ppid = int(stat.rsplit(")", 1)[1].split()[1])
            if ppid != self.proc.pid or b"node" not in argv:
                continue
            args = [a.decode() for a in argv if a]
            role = args[args.index("node") + 1]
            name = args[args.index("--id") + 1] if "--id" in args else role
            found[name] = int(entry.name)
        return found

    def finish(self, timeout_s: float = 300) -> tuple[int, dict | None, str]:
        out, err = self.proc.communicate(timeout=timeout_s)
        self.client.close()
        return self.proc.returncode, (json.loads(out) if out.strip() else None), err

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            self.proc.wait(timeout=30)
        self.client.close()


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:  # gone between the signal check and the read
        return False
    return state != "Z"
