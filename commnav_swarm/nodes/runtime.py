"""What every node process shares: its Zenoh session, liveliness token, inbox, input validation, signals, logging.

Incoming bytes are decoded with the one message type their key carries (:meth:`Keys.expected_type`) and their
envelope is checked (:meth:`Keys.envelope_error`: the sender the key names, robot ids in range); anything else —
malformed bytes, a valid message of the wrong type, an oversize payload, an unknown robot, a forged sender — is
rejected, counted by reason and logged once per reason, and never reaches the node's logic. Nodes add the step
check (a step from the past or future) through :meth:`commnav_swarm.nodes.phase_node.PhaseNode.step_ok`.
Inputs arrive in :class:`~commnav_swarm.bus.zenoh_bus.Inlet` FIFO channels that the main thread drains, decoding
there; while nothing is waiting it blocks on the inlet it expects next, and a
:class:`~commnav_swarm.bus.zenoh_bus.Waker` rings that inlet at deadlines, on signals and every second. Liveliness
changes still come on a Zenoh callback thread; they only put an item on a queue and ring the waker. A node that
relays (:func:`~commnav_swarm.protocol.keyspace.relayed_by`) keeps the samples of the relayed families it received
or published and hands them to the recorder in one ``log/<name>`` message per step (:meth:`NodeRuntime.flush_relay`).
"""

from __future__ import annotations

import base64
import contextlib
import cProfile
import ctypes
import logging
import os
import queue
import signal
import sys
import threading
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import msgspec
import zenoh

from commnav_swarm.bus.zenoh_bus import Inlet, Waker, ZenohBus, ZenohOptions, check_config_file
from commnav_swarm.nodes.health import Heartbeat
from commnav_swarm.protocol import events, keyspace
from commnav_swarm.protocol.keys import Keys, key_facts
from commnav_swarm.protocol.messages import Message, NodeEvent, RejectedMessage, Relay, Relayed, encode
from commnav_swarm.protocol.names import role_of


class Inbound(NamedTuple):
    """A decoded, validated message with where and when (wall clock) it arrived. Its publish time is not read: only
    the recorder's raw samples carry one (:class:`RawSample`). A tuple: one is made per input, and a frozen
    dataclass costs several times as much to build."""

    key: str
    msg: Message
    received_s: float


class RawSample(NamedTuple):
    """Bytes as they arrived on a raw inlet (the recorder decides their validity itself); a tuple, as
    :class:`Inbound`."""

    key: str
    payload: bytes
    publish_ns: int | None


@dataclass(frozen=True, slots=True)
class Liveness:
    """A liveliness token appeared (alive) or disappeared."""

    node: str
    alive: bool


RELAY_BYTES = 256 * 1024
"""A relay is sent early once it holds this many bytes (a step of a large swarm, or a burst of garbage)."""
REJECTED_HEAD_BYTES = 256
"""How much of a rejected sample is relayed (as the recorder keeps of its own rejects)."""
PROFILE_ENV = "COMMNAV_PROFILE_DIR"
"""Set to a folder and every node profiles its main thread (cProfile) from start to stop, writing
``<folder>/<role>-<name>.prof`` when it closes: the thread's CPU time per call in a real run (the profiler's own
overhead inflates the many small calls)."""


STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
"""The signals that stop a node cleanly (its session closed, the recorder's file finished)."""
PR_SET_PDEATHSIG = 1
"""prctl(2): the signal this process gets when the thread that started it ends."""
SUPERVISOR_POLL_S = 0.5
"""Where the kernel cannot tell (another platform, or a node whose parent is not its supervisor): how often the node
checks that its supervisor is still there."""


def process_alive(pid: int) -> bool:
    """Is process ``pid`` running (not gone, and on Linux not a zombie waiting to be reaped)?"""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process: it exists
        return True
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return not sys.platform.startswith("linux")  # no /proc: trust the signal check


def stop_with_supervisor(supervisor_pid: int) -> None:
    """Have this process sent SIGTERM once ``supervisor_pid`` (the ``commnav up`` that runs the swarm) is gone —
    even killed with ``kill -9``, which lets it clean nothing up. For its own children, on Linux, the kernel does it
    (``prctl(PR_SET_PDEATHSIG, SIGTERM)``; then :func:`os.getppid` is checked once, in case the parent died before
    the request). Elsewhere, or for a node started by someone else with these options (a robot restarted by hand), a
    daemon thread polls the supervisor. Why this and not a liveliness token: docs/design.md."""
    me = os.getpid()
    if os.getppid() == supervisor_pid and sys.platform.startswith("linux"):
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0) != 0:
            raise OSError(ctypes.get_errno(), "prctl(PR_SET_PDEATHSIG) failed")
        if os.getppid() != supervisor_pid:  # it died between the two checks
            os.kill(me, signal.SIGTERM)
        return

    def watch() -> None:
        while process_alive(supervisor_pid):
            time.sleep(SUPERVISOR_POLL_S)
        os.kill(me, signal.SIGTERM)

    threading.Thread(target=watch, name="commnav-supervisor-watch", daemon=True).start()


class Stopped(Exception):
    """The node was asked to stop (a signal of STOP_SIGNALS, or its parent ``commnav up`` is gone) while waiting."""


def setup_logging(role: str, name: str) -> logging.Logger:
    """stderr logging with the node's role and id on every line."""
    logger = logging.getLogger(f"commnav.{role}.{name}")
    if not logger.handlers:
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(logging.Formatter(f"%(asctime)s {role}[{name}] %(levelname)s %(message)s"))
        logger.addHandler(handler)
        logger.setLevel(logging.INFO)
        logger.propagate = False
    return logger


class NodeRuntime:
    """The session, inbox and bookkeeping of one node process."""

    def __init__(self, role: str, name: str, keys: Keys, opts: ZenohOptions, robots: int) -> None:
        self.role = role
        self.robots = robots
        self.name = name
        self.keys = keys
        self.opts = opts
        self.log = setup_logging(role, name)
        self.side: queue.SimpleQueue[Liveness] = queue.SimpleQueue()  # from Zenoh callback threads
        self.inlets: dict[str, Inlet] = {}  # relative pattern → inlet, in subscription order
        self.raw: set[str] = set()  # patterns whose samples are returned undecoded
        self._held: tuple[str, Inlet, tuple[str, bytes, int | None]] | None = None  # (pattern, inlet, sample)
        self.waker: Waker | None = None
        self.relaying = frozenset(keyspace.relayed_by(role))  # key families this node relays to the recorder
        self.relay: list[Relayed] = []  # samples of those families since the last flush_relay
        self.relays_sent = 0
        self.relay_bytes = 0
        self.last_step = 0  # the step of the latest message this node published (stamps its last relay)
        self.stop = threading.Event()
        self.rejects: Counter[str] = Counter()
        self.waits = 0  # times the main thread blocked on an inlet (each ends in a wake-up)
        self._reject_lock = threading.Lock()
        self.bus: ZenohBus | None = None
        self.heartbeat = Heartbeat()
        self.profile: cProfile.Profile | None = None
        if os.environ.get(PROFILE_ENV):
            self.profile = cProfile.Profile(time.thread_time_ns, 1e-9)  # CPU time: a shared machine preempts
            self.profile.enable()

    # --- lifecycle ---------------------------------------------------------------------------------------------

    def install_signal_handlers(self, supervisor_pid: int | None = None) -> None:
        """SIGINT, SIGTERM and SIGHUP ask the node to stop; a wait notices at once (the handler rings the waker;
        Zenoh's blocking receive runs Python's signal handlers every 0.1 s) and the session is closed. With
        ``supervisor_pid`` (``commnav up`` passes its own), the end of that process is one more SIGTERM
        (:func:`stop_with_supervisor`)."""

        def handle(signum: int, _frame: object) -> None:
            self.log.info("received %s, stopping", signal.Signals(signum).name)
            self.stop.set()
            if self.waker is not None:  # a main thread blocked on an inlet wakes now
                self.waker.now()

        for signum in STOP_SIGNALS:
            signal.signal(signum, handle)
        if supervisor_pid is not None:
            stop_with_supervisor(supervisor_pid)

    def open(self) -> ZenohBus:
        """Connect, waiting for the router as long as it takes (start order does not matter); a stop request while
        waiting raises Stopped. A configuration file that is missing or malformed is a UsageError at once."""
        check_config_file(self.opts.config_file)
        self.log.info("connecting (%s)", ", ".join(self.opts.connect) or "default endpoint")
        attempts = 0

        def keep_trying() -> bool:
            nonlocal attempts
            attempts += 1
            if attempts == 3:
                self.log.info("no router yet; still trying")
            return not self.stop.is_set()

        try:
            self.bus = ZenohBus.open(self.opts, keep_trying)
        except zenoh.ZError:
            if self.stop.is_set():
                raise Stopped from None
            raise
        self.waker = Waker(self.bus)
        self.heartbeat.beat()
        return self.bus

    def rename(self, name: str) -> None:
        """Take the node name decided after connecting (a robot that claimed its id)."""
        self.name = name
        self.log = setup_logging(self.role, name)

    def announce(self) -> None:
        """Declare the liveliness token ``alive/<name>``; call it after the subscriptions, so that a node seen alive
        is already listening."""
        assert self.bus is not None
        self.bus.declare_token(self.keys.alive(self.name))
        self.log.info("alive as %s", self.keys.alive(self.name))

    def close(self, detail: dict[str, Any] | None = None) -> None:
        """Publish a final ``stopped`` event (published count and rejects) and close the session."""
        if self.bus is None:
            return
        self.flush_relay(self.last_step)
        report = events.Stopped(
            published=self.bus.published - self.relays_sent + 1,  # relays are envelopes, not messages
            received=self.received,
            relays=self.relays_sent,
            rejected=dict(self.rejects),
            waits=self.waits,
            **(detail or {}),
        )
        try:
            self.event(report)
        finally:
            if self.waker is not None:
                self.waker.close()
            self.bus.close()
            self.bus = None
            self.heartbeat.stop()
            self.dump_profile()
        self.log.info("stopped: %s", report)

    def dump_profile(self) -> None:
        """Write the main thread's profile (:data:`PROFILE_ENV`), if one was asked for."""
        if self.profile is None:
            return
        self.profile.disable()
        folder = Path(os.environ[PROFILE_ENV])
        folder.mkdir(parents=True, exist_ok=True)
        self.profile.dump_stats(folder / f"{self.role}-{self.name}.prof")
        self.profile = None

    # --- inputs ------------------------------------------------------------------------------------------------

    @property
    def received(self) -> int:
        """Samples delivered to this node's inlets so far (wake-ups not counted)."""
        return sum(inlet.received for inlet in self.inlets.values())

    def subscribe(self, pattern: str, raw: bool = False) -> None:
        """An inlet on ``pattern`` (relative to the swarm's prefix); ``raw``: hand its samples over undecoded."""
        assert self.bus is not None and self.waker is not None
        inlet = self.bus.inlet(f"{self.keys.prefix}/{pattern}", stamped=raw)  # only raw samples keep publish times
        self.inlets[pattern] = inlet
        if raw:
            self.raw.add(pattern)

    def subscribe_inputs(self) -> None:
        """Subscribe to every key this node reads, as the protocol table lists them for its role and name."""
        for pattern in keyspace.subscriptions(role_of(self.name), self.name):
            self.subscribe(pattern)

    def watch_liveliness(self) -> None:
        assert self.bus is not None

        def on_change(key: str, alive: bool) -> None:
            self.side.put(Liveness(key.rsplit("/", 1)[-1], alive))
            if self.waker is not None:
                self.waker.now()

        self.bus.watch_liveliness(self.keys.alive_all, on_change)

    def _accept(self, pattern: str, sample: tuple[str, bytes, int | None]) -> Inbound | RawSample | None:
        key, payload, publish_ns = sample
        if pattern in self.raw:
            return RawSample(key, payload, publish_ns)
        try:
            msg = self.keys.accept(key, payload, self.robots)
        except RejectedMessage as exc:
            relayed = self._relayed_as(key)
            if relayed is not None:  # garbage too: the recorder files it
                head = base64.b64encode(payload[:REJECTED_HEAD_BYTES]).decode()
                self._relay(Relayed(key=relayed, rejected=exc.reason, size=len(payload), head_b64=head), 0)
            self.reject(exc.reason, key, exc.detail)
            return None
        relayed = self._relayed_as(key)
        if relayed is not None:
            self._relay(Relayed(key=relayed, json=msgspec.Raw(payload)), len(payload))
        return Inbound(key, msg, time.time())

    def _relayed_as(self, key: str) -> str | None:
        """The key (below the swarm's prefix) under which this node relays a sample of ``key`` to the recorder;
        None if it does not relay that family (a node that relays nothing does not look at the key)."""
        if not self.relaying:
            return None
        facts = key_facts(self.keys.prefix, key)
        return facts.relative if facts.head in self.relaying else None

    def _take(self) -> Inbound | RawSample | Liveness | None:
        """The next input that is already here: liveliness first, then every inlet but the one a blocking wait
        returned from, then that wait's sample (so a tick that woke the node is handled after what preceded it on
        other keys), then the rest."""
        if not self.side.empty():  # only this thread takes from it, so it stays non-empty
            return self.side.get_nowait()
        held = self._held
        for pattern, inlet in self.inlets.items():
            if held is not None and inlet is held[1]:
                continue
            while (sample := inlet.take()) is not None:
                item = self._accept(pattern, sample)
                if item is not None:
                    return item
        if held is not None:
            self._held = None
            item = self._accept(held[0], held[2])
            if item is not None:
                return item
            return self._take()
        return None

    def take_from(self, pattern: str) -> Inbound | RawSample | None:
        """The next input already waiting on inlet ``pattern`` (None if none)."""
        inlet = self.inlets[pattern]
        if self._held is not None and self._held[1] is inlet:
            sample, self._held = self._held[2], None
            item = self._accept(pattern, sample)
            if item is not None:
                return item
        while (sample := inlet.take()) is not None:
            item = self._accept(pattern, sample)
            if item is not None:
                return item
        return None

    def take_others(self, pattern: str) -> list[Inbound | RawSample | Liveness]:
        """Every input already waiting anywhere but on inlet ``pattern`` (liveliness first)."""
        out: list[Inbound | RawSample | Liveness] = []
        with contextlib.suppress(queue.Empty):
            while True:
                out.append(self.side.get_nowait())
        for other in self.inlets:
            if other != pattern:
                while (item := self.take_from(other)) is not None:
                    out.append(item)
        return out

    def block_on(self, pattern: str, timeout_s: float) -> None:
        """Wait (GIL released) until a sample arrives on inlet ``pattern`` or the waker rings (at the latest after
        ``timeout_s``); the sample stays for :meth:`take_from`. Raises Stopped once the node is asked to stop."""
        self.heartbeat.beat()
        if self.stop.is_set():
            raise Stopped
        assert self.waker is not None
        self.waker.at(time.monotonic() + timeout_s)
        inlet = self.inlets[pattern]
        if self._held is None:
            self.waits += 1
            sample = self.waker.wait(inlet)
            if sample is not None:
                self._held = (pattern, inlet, sample)

    def ready(self) -> list[Inbound | RawSample | Liveness]:
        """Every input that is already here, without blocking (a stopping node keeps what arrived)."""
        out = []
        while (item := self._take()) is not None:
            out.append(item)
        return out

    def next(self, timeout_s: float, expect: str | None = None) -> Inbound | RawSample | Liveness | None:
        """The next input, or None after ``timeout_s``; raises Stopped once the node is asked to stop. While
        nothing is waiting, it blocks on the inlet ``expect`` (a relative pattern; default the first)."""
        deadline = time.monotonic() + timeout_s
        while True:
            self.heartbeat.beat()
            if self.stop.is_set():
                raise Stopped
            item = self._take()
            if item is not None:
                return item
            remaining = deadline - time.monotonic()
            if remaining <= 0 or not self.inlets:
                if remaining > 0:
                    self.stop.wait(min(remaining, 0.2))
                    continue
                return None
            assert self.waker is not None
            self.waker.at(deadline)
            pattern = expect if expect is not None and expect in self.inlets else next(iter(self.inlets))
            inlet = self.inlets[pattern]
            self.waits += 1
            sample = self.waker.wait(inlet)
            if sample is not None:
                self._held = (pattern, inlet, sample)

    def reject(self, reason: str, key: str, detail: str) -> None:
        """Count one rejected input; the first of each reason is logged (and published as an event)."""
        with self._reject_lock:
            self.rejects[reason] += 1
            first = self.rejects[reason] == 1
        if first:
            self.log.warning(
                "rejected input (%s) on %s: %s; further %s rejects are only counted", reason, key, detail[:200], reason
            )
            if self.bus is not None:
                self.event(events.Rejected(reason=reason, key=key, detail=detail[:200]))

    # --- outputs -----------------------------------------------------------------------------------------------

    def publish(self, key: str, msg: Message) -> None:
        assert self.bus is not None
        if msg.step > self.last_step:
            self.last_step = msg.step
        data = encode(msg)
        self.bus.publish_bytes(key, data)
        relayed = self._relayed_as(key)
        if relayed is not None:
            self._relay(Relayed(key=relayed, json=msgspec.Raw(data)), len(data))

    def _relay(self, item: Relayed, size: int) -> None:
        self.relay.append(item)
        self.relay_bytes += size + REJECTED_HEAD_BYTES
        if self.relay_bytes > RELAY_BYTES:  # keep every relay well below MAX_PAYLOAD_BYTES
            self.flush_relay(self.last_step)

    def flush_relay(self, step: int) -> None:
        """Hand the recorder what this node relays (:func:`keyspace.relayed_by`) since the last flush, in one
        ``log/<name>`` message (nothing if there was nothing)."""
        if not self.relay:
            return
        items, self.relay, self.relay_bytes = tuple(self.relay), [], 0
        self.relays_sent += 1
        self.publish(self.keys.prefix + f"/log/{self.name}", Relay(step=step, sender=self.name, items=items))

    def event(self, detail: events.Detail, node: str | None = None, step: int = 0) -> None:
        """Publish a NodeEvent saying ``detail`` about ``node`` (default: this node) on ``event/<this node>``."""
        self.publish(
            self.keys.event(self.name), NodeEvent.of(detail, sender=self.name, node=node or self.name, step=step)
        )
