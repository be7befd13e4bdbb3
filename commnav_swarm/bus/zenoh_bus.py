"""The Zenoh transport: session configuration, publishing, subscriptions, liveliness and queries.

Facts this module is built on (verified on zenoh-python 1.10 here): sessions are opened only in the process that uses
them (never fork afterwards); a client waits for a router that starts later only with ``connect/timeout_ms = -1``;
multicast scouting is disabled and endpoints are explicit; shared memory is off unless a config file turns it on
(see SHARED_MEMORY); every publisher uses congestion control BLOCK, because the default DROP loses messages under
load (and puts go on declared key expressions, see ``publish_bytes``); callback subscribers run on their own
threads (zenoh-python hands every sample from Zenoh's thread to a Python thread), so a node's inputs are instead
:class:`Inlet` FIFO channels its main thread drains and blocks on (:class:`Waker` rings them for timeouts), and
sessions are always closed (an open callback thread keeps the interpreter alive).
"""

from __future__ import annotations

import contextlib
import json
import math
import re
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import zenoh

from commnav_swarm.errors import UsageError
from commnav_swarm.paths import input_file
from commnav_swarm.protocol.messages import Message, encode

DEFAULT_PORT = 7447
SHARED_MEMORY = "transport/shared_memory"
"""Off by default: zenoh 1.10 copies every message over 3 KB into a 16 MB shared-memory pool of its publisher and
maps each pool into every receiver on the host, which took the busiest nodes from ~70 MB to 110–130 MB RSS at 32
robots, for messages of a few KB that gain nothing from it (and that cross hosts in real deployments anyway)."""
CONNECT_ATTEMPT_MS = 1000
RUNTIME_ENV = "ZENOH_RUNTIME"
NODE_RUNTIME_ENV = "COMMNAV_NODE_RUNTIME"
"""Set (to a ZENOH_RUNTIME value, or empty for Zenoh's default) to override :data:`NODE_RUNTIME` for the nodes."""
NODE_RUNTIME = (
    "(rx: (handover: app), acc: (handover: app), tx: (handover: app), net: (handover: app), app: (worker_threads: 1))"
)
"""Zenoh's runtime for a node process (a client with one session): every pool hands over to one application
worker thread. Set on the nodes only — in the router it serialises every session on one thread, and a router whose
pools all hand over to application threads (two, measured) stops forwarding anything once a sample of ~1 MB
arrives (a test keeps a router forwarding such a sample)."""


def node_environment(env: dict[str, str]) -> dict[str, str]:
    """The environment of a node process: ``env`` with :data:`NODE_RUNTIME` (unless ``env`` sets ZENOH_RUNTIME
    itself, or COMMNAV_NODE_RUNTIME overrides it)."""
    out = dict(env)
    if RUNTIME_ENV in out:
        return out
    runtime = out.get(NODE_RUNTIME_ENV, NODE_RUNTIME)
    if runtime:
        out[RUNTIME_ENV] = runtime
    return out


@dataclass(frozen=True)
class ZenohOptions:
    """How a node reaches the swarm: a router to connect to, endpoints to listen on, an optional config file."""

    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    config_file: Path | None = None
    mode: str = "client"


def build_config(opts: ZenohOptions) -> zenoh.Config:
    """A zenoh.Config: the user's file (if any) first, then explicit endpoints and scouting off."""
    cfg = zenoh.Config.from_file(str(opts.config_file)) if opts.config_file else zenoh.Config()
    cfg.insert_json5("mode", json.dumps(opts.mode))
    if opts.connect:
        cfg.insert_json5("connect/endpoints", json.dumps(list(opts.connect)))
    elif opts.mode == "client" and not opts.config_file:
        cfg.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{DEFAULT_PORT}"]))
    if opts.mode == "client":
        # Give up after a second so the caller can retry (and notice a stop request) while the router is not up.
        cfg.insert_json5("connect/timeout_ms", json.dumps(CONNECT_ATTEMPT_MS))
    if opts.listen:
        cfg.insert_json5("listen/endpoints", json.dumps(list(opts.listen)))
    if cfg.get_json(SHARED_MEMORY) == zenoh.Config().get_json(SHARED_MEMORY):  # unless the user's file chose
        cfg.insert_json5(SHARED_MEMORY + "/enabled", "false")
    cfg.insert_json5("scouting/multicast/enabled", "false")
    cfg.insert_json5("scouting/gossip/enabled", "false")
    if opts.mode == "router":
        cfg.insert_json5("scouting/delay", "0")  # a router opens in ~2 ms instead of ~500 ms
    return cfg


def check_config_file(path: Path | None, option: str = "--zenoh-config") -> None:
    """Raise UsageError (one line naming ``option``) unless ``path`` is None or a Zenoh configuration file that
    exists and parses — checked before any process starts, rather than in every node that would read it."""
    if path is None:
        return
    input_file(path, option)
    try:
        zenoh.Config.from_file(str(path))
    except zenoh.ZError as exc:
        raise UsageError(f"{option} {path}: not a valid Zenoh configuration ({one_line(exc)})") from None


def one_line(exc: Exception, limit: int = 200) -> str:
    """A Zenoh error on one line: its last line (a JSON5 error's message), after the position it names, without
    the Rust source location Zenoh appends."""
    lines = [line.strip(" |") for line in str(exc).splitlines() if line.strip(" |")]
    if not lines:
        return type(exc).__name__
    reason = re.sub(r" at \S+\.rs:\d+\.?", "", lines[-1]).removeprefix("= ")
    where = next((line.removeprefix("--> ") for line in lines if line.startswith("--> ")), None)
    return (f"{where}: {reason}" if where and len(lines) > 1 else reason)[:limit]


def open_session(opts: ZenohOptions, keep_trying: Callable[[], bool] = lambda: False) -> zenoh.Session:
    """Open a session; a client retries every second while the router is unreachable and ``keep_trying()``."""
    while True:
        try:
            return zenoh.open(build_config(opts))
        except zenoh.ZError:
            if opts.mode != "client" or not keep_trying():
                raise


SampleHandler = Callable[[str, bytes, int | None], None]
"""(key, payload, publish time in ns or None)."""


def timestamp_ns(sample: zenoh.Sample) -> int | None:
    """The sample's (router-assigned) timestamp in ns since the epoch, if it has one."""
    ts = sample.timestamp
    if ts is None:
        return None
    return int(ts.get_time().timestamp() * 1e9)


WAKE = b"commnav-wake"
"""Attachment of the session-local, empty samples a :class:`Waker` puts to unblock a node waiting on an inlet."""
INLET_CAPACITY = 1 << 14
"""Samples an inlet holds before Zenoh's receiving thread waits for the node (a lockstep step puts a few per
robot; a paused node catches up from here)."""


PUT = zenoh.SampleKind.PUT
BLOCK = zenoh.CongestionControl.BLOCK


def wake_key(pattern: str) -> str:
    """A concrete key matched by ``pattern`` (every wildcard chunk becomes ``_wake``), for session-local wake-ups."""
    return "/".join("_wake" if "*" in chunk or "$" in chunk else chunk for chunk in pattern.split("/"))


class Inlet:
    """A subscriber whose samples wait in a Zenoh FIFO channel until the owning thread takes them: no Python
    callback thread and no queue hand-off between Zenoh and the node (that hop cost ~20 µs of CPU per message).

    :meth:`take` never blocks; :meth:`wait` blocks (with the GIL released) until a sample arrives — a real one or a
    wake-up from :meth:`ZenohBus.wake` — and returns it, or None for a wake-up. Only a ``stamped`` inlet reads the
    samples' publish times (the recorder's, which writes them); the others leave them None rather than convert a
    timestamp per sample that nothing reads."""

    def __init__(self, session: zenoh.Session, pattern: str, stamped: bool = False) -> None:
        self.pattern = pattern
        self.wake_key = wake_key(pattern)
        self.stamped = stamped
        self._sub = session.declare_subscriber(pattern, zenoh.handlers.FifoChannel(INLET_CAPACITY))
        self._try_recv = self._sub.handler.try_recv  # bound once: taken several times per step
        self.received = 0

    def _unpack(self, sample: zenoh.Sample) -> tuple[str, bytes, int | None] | None:
        if sample.kind != PUT:
            return None
        payload = sample.payload.to_bytes()
        if not payload:
            attachment = sample.attachment
            if attachment is not None and attachment.to_bytes() == WAKE:
                return None
        return str(sample.key_expr), payload, timestamp_ns(sample) if self.stamped else None

    def take(self) -> tuple[str, bytes, int | None] | None:
        """The next waiting sample as (key, payload, publish time ns), skipping wake-ups; None if none is waiting."""
        while True:
            sample = self._try_recv()
            if sample is None:
                return None
            item = self._unpack(sample)
            if item is not None:
                self.received += 1
                return item

    def wait(self) -> tuple[str, bytes, int | None] | None:
        """Block until a sample arrives; None if it was a wake-up."""
        item = self._unpack(self._sub.handler.recv())
        if item is not None:
            self.received += 1
        return item

    def close(self) -> None:
        with contextlib.suppress(zenoh.ZError):
            self._sub.undeclare()


class Waker:
    """A thread that rings the inlet a node's main thread is blocked on (a session-local wake-up sample) at
    requested times, when asked (:meth:`now`: a signal, a liveliness change) and at least every ``idle_s``; a
    main thread that is not blocked is not rung. An idle node costs a wake-up per ``idle_s`` and nothing else."""

    def __init__(self, bus: ZenohBus, idle_s: float = 1.0) -> None:
        self.bus = bus
        self.idle_s = idle_s
        self.blocked: Inlet | None = None  # set by the owner around Inlet.wait
        self._due: float | None = None
        self._looks_at = -math.inf  # while the thread waits: when it will next look at _due (else −inf)
        self._cond = threading.Condition()
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="commnav-waker", daemon=True)
        self._thread.start()

    def at(self, monotonic_s: float) -> None:
        """Ring no later than ``monotonic_s`` (the earliest request wins until it has rung). The thread is woken
        only for a time before the one it will look at its requests anyway (its idle ring): a lockstep node asks
        for a deadline seconds away at every wait, and waking a thread to hear it costs more than the wait."""
        with self._cond:
            if self._due is None or monotonic_s < self._due:
                self._due = monotonic_s
                if monotonic_s < self._looks_at:
                    self._cond.notify()

    def now(self) -> None:
        self.at(0.0)

    def wait(self, inlet: Inlet) -> tuple[str, bytes, int | None] | None:
        """Block on ``inlet`` until a sample arrives or this waker rings (None)."""
        self.blocked = inlet
        try:
            return inlet.wait()
        finally:
            self.blocked = None

    def _run(self) -> None:
        last = time.monotonic()
        while True:
            with self._cond:
                while not self._closed:
                    target = last + self.idle_s if self._due is None else min(self._due, last + self.idle_s)
                    remaining = target - time.monotonic()
                    if remaining <= 0:
                        break
                    self._looks_at = target
                    self._cond.wait(remaining)
                    self._looks_at = -math.inf
                if self._closed:
                    return
                last = time.monotonic()
                if self._due is not None and last >= self._due:
                    self._due = None
            blocked = self.blocked
            if blocked is not None:
                self.bus.wake(blocked)

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify()
        self._thread.join(timeout=2.0)


class ZenohBus:
    """One Zenoh session of a node, with cached publishers (BLOCK congestion control) and typed helpers."""

    def __init__(self, session: zenoh.Session) -> None:
        self.session = session
        self._publishers: dict[str, zenoh.KeyExpr] = {}
        self._keep: list[Any] = []  # declared entities live as long as the bus
        self._lock = threading.Lock()  # publishing happens from the main thread and from callbacks
        self.published = 0

    @classmethod
    def open(cls, opts: ZenohOptions, keep_trying: Callable[[], bool] = lambda: False) -> ZenohBus:
        return cls(open_session(opts, keep_trying))

    def publish(self, key: str, msg: Message) -> None:
        self.publish_bytes(key, encode(msg))

    def publish_bytes(self, key: str, data: bytes) -> None:
        # A declared key expression and session.put, not a declared Publisher: with access control enabled, the
        # router of zenoh 1.10 drops every put of a declared Publisher after its first (measured here; see
        # docs/design.md), while puts on a declared key expression pass the same rules.
        with self._lock:
            expr = self._publishers.get(key)
            if expr is None:
                expr = self.session.declare_keyexpr(key)
                self._publishers[key] = expr
            self.published += 1
        self.session.put(expr, data, congestion_control=BLOCK)

    def inlet(self, pattern: str, stamped: bool = False) -> Inlet:
        """A FIFO subscription on ``pattern`` drained by the caller (:class:`Inlet`; ``stamped``: with publish
        times)."""
        inlet = Inlet(self.session, pattern, stamped)
        self._keep.append(inlet)
        return inlet

    def wake(self, inlet: Inlet) -> None:
        """Put an empty wake-up sample that only this session's subscribers (the inlet) receive."""
        with contextlib.suppress(zenoh.ZError):
            self.session.put(inlet.wake_key, b"", attachment=WAKE, allowed_destination=zenoh.Locality.SESSION_LOCAL)

    def subscribe(self, pattern: str, handler: SampleHandler) -> None:
        """Call ``handler(key, payload, publish_time_ns)`` for every PUT on ``pattern`` (on a Zenoh thread)."""

        def on_sample(sample: zenoh.Sample) -> None:
            if sample.kind == zenoh.SampleKind.PUT:
                handler(str(sample.key_expr), sample.payload.to_bytes(), timestamp_ns(sample))

        self._keep.append(self.session.declare_subscriber(pattern, on_sample))

    def declare_token(self, key: str) -> None:
        self._keep.append(self.session.liveliness().declare_token(key))

    def routers(self) -> int:
        """How many routers this session is connected to now (a client whose router went away: 0)."""
        return len(list(self.session.info.routers_zid()))

    def live_tokens(self, pattern: str, timeout_s: float = 2.0) -> list[str]:
        """The keys of the liveliness tokens on ``pattern`` that are alive now, as the router knows them."""
        replies = self.session.liveliness().get(pattern, timeout=timeout_s)
        return sorted(str(r.ok.key_expr) for r in replies if r.ok is not None)

    def watch_liveliness(self, pattern: str, handler: Callable[[str, bool], None]) -> None:
        """Call ``handler(key, alive)`` for every token on ``pattern``, including those already present."""

        def on_change(sample: zenoh.Sample) -> None:
            handler(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)

        self._keep.append(self.session.liveliness().declare_subscriber(pattern, on_change, history=True))

    def serve(self, pattern: str, answer: Callable[[str, bytes], bytes | None]) -> None:
        """A queryable: ``answer(key, request_payload)`` returns the reply payload, or None to reply nothing."""

        def on_query(query: zenoh.Query) -> None:
            payload = query.payload.to_bytes() if query.payload is not None else b""
            reply = answer(str(query.key_expr), payload)
            if reply is not None:
                query.reply(query.key_expr, reply)

        self._keep.append(self.session.declare_queryable(pattern, on_query))

    def ask(self, key: str, payload: bytes, timeout_s: float) -> list[bytes]:
        """Query ``key`` and return every successful reply's payload."""
        return [r.ok.payload.to_bytes() for r in self.session.get(key, payload=payload, timeout=timeout_s) if r.ok]

    def close(self) -> None:
        """Close the session (which undeclares its subscribers, tokens and queryables); idempotent."""
        with contextlib.suppress(zenoh.ZError):
            self.session.close()
