"""The Zenoh transport: session configuration, publishing, subscriptions, liveliness and queries.

Facts this module is built on (verified on zenoh-python 1.10 here): sessions are opened only in the process that uses
them (never fork afterwards); a client waits for a router that starts later only with ``connect/timeout_ms = -1``;
multicast scouting is disabled and endpoints are explicit; shared memory is off unless a config file turns it on
(see SHARED_MEMORY); every publisher uses congestion control BLOCK, because the default DROP loses messages under
load (and puts go on declared key expressions, see ``publish_bytes``); callback subscribers run on their own
threads, so everything is handed to the owning node through a thread-safe queue, and sessions are always closed (an
open callback thread keeps the interpreter alive).
"""

from __future__ import annotations

import contextlib
import json
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import zenoh

from commnav_swarm.messages import Message, encode

DEFAULT_PORT = 7447
SHARED_MEMORY = "transport/shared_memory"
"""Off by default: zenoh 1.10 copies every message over 3 KB into a 16 MB shared-memory pool of its publisher and
maps each pool into every receiver on the host, which took the busiest nodes from ~70 MB to 110–130 MB RSS at 32
robots, for messages of a few KB that gain nothing from it (and that cross hosts in real deployments anyway)."""
CONNECT_ATTEMPT_MS = 1000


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
        self.session.put(expr, data, congestion_control=zenoh.CongestionControl.BLOCK)

    def subscribe(self, pattern: str, handler: SampleHandler) -> None:
        """Call ``handler(key, payload, publish_time_ns)`` for every PUT on ``pattern`` (on a Zenoh thread)."""

        def on_sample(sample: zenoh.Sample) -> None:
            if sample.kind == zenoh.SampleKind.PUT:
                handler(str(sample.key_expr), sample.payload.to_bytes(), timestamp_ns(sample))

        self._keep.append(self.session.declare_subscriber(pattern, on_sample))

    def declare_token(self, key: str) -> None:
        self._keep.append(self.session.liveliness().declare_token(key))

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
