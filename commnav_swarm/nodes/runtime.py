"""What every node process shares: its Zenoh session, liveliness token, inbox, input validation, signals, logging.

Incoming bytes are decoded with the one message type their key carries (:meth:`Keys.expected_type`) and their
envelope is checked (:meth:`Keys.envelope_error`: the sender the key names, robot ids in range); anything else —
malformed bytes, a valid message of the wrong type, an oversize payload, an unknown robot, a forged sender — is
rejected, counted by reason and logged once per reason, and never reaches the node's logic. Nodes add the step
check (a step from the past or future) through :meth:`commnav_swarm.nodes.common.NodeLoop.step_ok`.
Callbacks run on Zenoh threads; they only put items on a thread-safe queue that the node's main thread drains.
"""

from __future__ import annotations

import json
import logging
import queue
import signal
import sys
import threading
import time
from collections import Counter
from dataclasses import dataclass

import zenoh

from commnav_swarm.bus.zenoh_bus import ZenohBus, ZenohOptions
from commnav_swarm.health import Heartbeat
from commnav_swarm.keys import Keys
from commnav_swarm.messages import STOPPED, Message, NodeEvent, RejectedMessage
from commnav_swarm.protocol import keyspace
from commnav_swarm.protocol.names import role_of


@dataclass(frozen=True, slots=True)
class Inbound:
    """A decoded, validated message with where and when it arrived."""

    key: str
    msg: Message
    publish_ns: int | None
    received_s: float


@dataclass(frozen=True, slots=True)
class Liveness:
    """A liveliness token appeared (alive) or disappeared."""

    node: str
    alive: bool


class Stopped(Exception):
    """The node was asked to stop (SIGINT/SIGTERM) while waiting."""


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
        self.inbox: queue.SimpleQueue[Inbound | Liveness] = queue.SimpleQueue()
        self.stop = threading.Event()
        self.rejects: Counter[str] = Counter()
        self._reject_lock = threading.Lock()
        self.bus: ZenohBus | None = None
        self.heartbeat = Heartbeat()

    # --- lifecycle ---------------------------------------------------------------------------------------------

    def install_signal_handlers(self) -> None:
        """SIGINT and SIGTERM ask the node to stop; waits notice within 0.2 s and the session is closed."""

        def handle(signum: int, _frame: object) -> None:
            self.log.info("received %s, stopping", signal.Signals(signum).name)
            self.stop.set()

        signal.signal(signal.SIGINT, handle)
        signal.signal(signal.SIGTERM, handle)

    def open(self) -> ZenohBus:
        """Connect, waiting for the router as long as it takes (start order does not matter); a stop request while
        waiting raises Stopped."""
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

    def close(self, detail: dict[str, object] | None = None) -> None:
        """Publish a final ``stopped`` event (published count and rejects) and close the session."""
        if self.bus is None:
            return
        report = {"published": self.bus.published + 1, "rejected": dict(self.rejects), **(detail or {})}
        try:
            self.event(STOPPED, self.name, json.dumps(report, sort_keys=True))
        finally:
            self.bus.close()
            self.bus = None
            self.heartbeat.stop()
        self.log.info("stopped: %s", report)

    # --- inputs ------------------------------------------------------------------------------------------------

    def subscribe(self, pattern: str) -> None:
        assert self.bus is not None
        self.bus.subscribe(pattern, self._on_sample)

    def subscribe_inputs(self) -> None:
        """Subscribe to every key this node reads, as the protocol table lists them for its role and name."""
        for pattern in keyspace.subscriptions(role_of(self.name), self.name):
            self.subscribe(f"{self.keys.prefix}/{pattern}")

    def watch_liveliness(self) -> None:
        assert self.bus is not None

        def on_change(key: str, alive: bool) -> None:
            self.inbox.put(Liveness(key.rsplit("/", 1)[-1], alive))

        self.bus.watch_liveliness(self.keys.alive_all, on_change)

    def _on_sample(self, key: str, payload: bytes, publish_ns: int | None) -> None:
        try:
            msg = self.keys.accept(key, payload, self.robots)
        except RejectedMessage as exc:
            self.reject(exc.reason, key, exc.detail)
            return
        self.inbox.put(Inbound(key, msg, publish_ns, time.time()))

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
                self.event("rejected", self.name, json.dumps({"reason": reason, "key": key, "detail": detail[:200]}))

    def next(self, timeout_s: float) -> Inbound | Liveness | None:
        """The next inbox item, or None after ``timeout_s``; raises Stopped once the node is asked to stop."""
        deadline = time.monotonic() + timeout_s
        while True:
            self.heartbeat.beat()
            if self.stop.is_set():
                raise Stopped
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None
            try:
                return self.inbox.get(timeout=min(remaining, 0.2))
            except queue.Empty:
                continue

    # --- outputs -----------------------------------------------------------------------------------------------

    def publish(self, key: str, msg: Message) -> None:
        assert self.bus is not None
        self.bus.publish(key, msg)

    def event(self, event: str, node: str, detail: str = "", step: int = 0) -> None:
        """Publish a NodeEvent on ``event/<this node>``."""
        self.publish(
            self.keys.event(self.name), NodeEvent(step=step, sender=self.name, event=event, node=node, detail=detail)
        )
