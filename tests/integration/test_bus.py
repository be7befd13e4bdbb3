"""The bus a node waits on: a waker rings on time whatever it was asked before, a router forwards the largest sample,
and every node of a run profiles itself when asked."""

from __future__ import annotations

import os
import pstats
import subprocess
import time

from commnav_swarm.bus.zenoh_bus import Waker, ZenohBus, ZenohOptions
from commnav_swarm.launch.supervisor import free_tcp_port
from commnav_swarm.protocol.messages import MAX_PAYLOAD_BYTES
from tests.integration.swarm import wait_until


def local_bus() -> ZenohBus:
    """A session of its own (a peer that listens nowhere and scouts for nobody)."""
    return ZenohBus.open(ZenohOptions(mode="peer"))


def test_a_near_deadline_rings_although_a_far_one_was_asked_first() -> None:
    bus = local_bus()
    waker = Waker(bus, idle_s=30.0)
    try:
        inlet = bus.inlet("test/wake")
        waker.at(time.monotonic() + 20.0)  # a lockstep phase's bounded wait
        time.sleep(0.05)  # the waker thread is asleep until then
        start = time.monotonic()
        waker.at(start + 0.2)  # a real-time deadline
        assert waker.wait(inlet) is None  # woken, not by a sample
        assert 0.15 <= time.monotonic() - start < 5.0
    finally:
        waker.close()
        bus.close()


def test_a_far_deadline_is_heard_at_the_next_idle_ring() -> None:
    bus = local_bus()
    waker = Waker(bus, idle_s=0.3)
    try:
        inlet = bus.inlet("test/wake")
        waker.at(time.monotonic() + 0.6)  # later than the idle ring: nothing wakes the thread to hear it
        start = time.monotonic()
        assert waker.wait(inlet) is None  # the idle ring
        assert waker.wait(inlet) is None  # and the deadline, heard at that ring
        assert 0.4 <= time.monotonic() - start < 5.0
    finally:
        waker.close()
        bus.close()


def test_a_router_forwards_the_largest_sample_and_keeps_forwarding(tmp_path) -> None:
    """A sample of the largest allowed size (garbage does come that big) reaches every client through the router of
    ``commnav router``, and what follows it does too: a router whose pools all hand over to application threads
    stopped forwarding anything after one."""
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    env = {k: v for k, v in os.environ.items() if k != "ZENOH_RUNTIME"}
    router = subprocess.Popen(["commnav", "router", "--listen", endpoint], env=env, stderr=subprocess.DEVNULL)
    clients: list[ZenohBus] = []
    try:
        give_up = time.monotonic() + 30  # the router takes a moment to listen

        def keep_trying() -> bool:
            return time.monotonic() < give_up and router.poll() is None

        clients = [ZenohBus.open(ZenohOptions(connect=(endpoint,)), keep_trying) for _ in range(3)]
        readers, writer = clients[:2], clients[2]
        inlets = [c.inlet("test/**") for c in readers]
        wait_until(lambda: all(c.routers() for c in clients), 30, "the clients to reach the router")
        big = b"{" + b" " * (MAX_PAYLOAD_BYTES - 2) + b"}"
        got: list[list[int]] = [[] for _ in inlets]

        def arrived() -> bool:
            writer.publish_bytes("test/ping", b"ping")  # until the readers' subscriptions have reached the router
            for seen, inlet in zip(got, inlets, strict=True):
                seen.extend(len(s[1]) for s in iter(inlet.take, None))
            return all(4 in seen for seen in got)

        wait_until(arrived, 30, "a first sample through the router")
        for seen in got:
            seen.clear()
        for _ in range(2):
            writer.publish_bytes("test/big", big)
            writer.publish_bytes("test/small", b"after")
        wait_until(lambda: arrived() and all(s.count(len(big)) == 2 and 5 in s for s in got), 30, "the samples")
    finally:
        for c in clients:
            c.close()
        router.terminate()
        router.wait(timeout=30)


def test_every_node_of_a_run_writes_its_profile_when_asked(tmp_path) -> None:
    """``COMMNAV_PROFILE_DIR``: one profile per node process of a real run, with the edge check's calls in it."""
    folder = tmp_path / "profiles"
    argv = ["commnav", "up", "--steps", "6", "--robots", "2", "--record", str(tmp_path / "run.mcap"), "--json"]
    env = {**os.environ, "COMMNAV_PROFILE_DIR": str(folder)}
    proc = subprocess.run(argv, capture_output=True, text=True, timeout=120, env=env)
    assert proc.returncode == 0, proc.stderr[-2000:]
    names = sorted(p.name for p in folder.iterdir())
    assert names == sorted(
        f"{n}.prof" for n in ("world-world", "channel-channel", "base-base", "robot-0", "robot-1", "recorder-recorder")
    )
    stats = pstats.Stats(str(folder / "robot-0.prof")).stats  # type: ignore[attr-defined]
    accepted = sum(calls for (file, _line, fn), (_cc, calls, *_rest) in stats.items() if fn == "accept")
    assert accepted >= 6  # a tick per step at least
