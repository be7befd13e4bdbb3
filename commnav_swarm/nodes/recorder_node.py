"""The recorder process: every message on the swarm's key space into MCAP.

Subscribes: ``commnav/<swarm>/**`` (raw bytes; validity is decided by :class:`McapLog`), liveliness ``alive/*``.
Publishes: ``event/recorder`` (its final counts).

It stops when the world has announced ``run_complete`` and every node it saw alive has either said ``stopped`` *and*
every message that node reported publishing has arrived, or left without a word (killed) a moment ago. Counting
matters because a node's liveliness token is withdrawn at control priority and can overtake its last data messages,
so "token gone" alone does not mean "everything it sent is in". After a grace period it stops anyway, names what is
missing, and exits with MISSING_EXIT so that ``commnav up`` reports an incomplete recording instead of a quietly
wrong summary. On SIGINT/SIGTERM it finishes the file at once. Either way the file is complete: summary, index and
footer are written by :meth:`McapLog.close`.
"""

from __future__ import annotations

import contextlib
import json
import time
from pathlib import Path

from commnav_swarm.keys import RECORDER, WORLD
from commnav_swarm.messages import RUN_COMPLETE, STOPPED, NodeEvent, RejectedMessage, decode
from commnav_swarm.nodes.common import TICK, NodeOptions
from commnav_swarm.nodes.runtime import Inbound, Liveness, NodeRuntime, RawSample, Stopped
from commnav_swarm.protocol import keyspace
from commnav_swarm.recording.mcap_log import McapLog

GRACE_S = 10.0
"""How long after ``run_complete`` the recorder waits for nodes that have not stopped or whose messages are missing."""
LEFT_GRACE_S = 1.0
"""How long the ``stopped`` event of a node whose token is gone may trail the token's withdrawal."""
MISSING_EXIT = 4
PROGRESS = "progress"
"""The event the recorder publishes about the run's progress (the supervisor's display samples it instead of
receiving every tick and estimate)."""
PROGRESS_EVERY_S = 0.25


class RecorderNode:
    def __init__(self, opts: NodeOptions) -> None:
        if opts.record is None:
            raise ValueError("the recorder needs an output file (--record PATH.mcap)")
        self.opts = opts
        self.scn, self.env = opts.prepare()
        self.rt = NodeRuntime("recorder", RECORDER, opts.keys, opts.zenoh, len(self.scn.robots))
        self.seen_alive: set[str] = set()
        self.alive: set[str] = set()
        self.gone_at: dict[str, float] = {}  # node → when its token was withdrawn
        self.published: dict[str, int] = {}  # node → messages it reported publishing in its ``stopped`` event
        self.complete_at: float | None = None
        self.progress_at = 0.0
        self.progress_step = -1

    def on_token(self, node: str, alive: bool) -> None:
        """A node's liveliness token appeared or was withdrawn."""
        (self.alive.add if alive else self.alive.discard)(node)
        if alive:
            self.seen_alive.add(node)
            self.gone_at.pop(node, None)
        else:
            self.gone_at[node] = time.monotonic()

    def record(self, log: McapLog, key: str, payload: bytes, publish_ns: int | None = None) -> None:
        """Write one sample; valid lifecycle events also move the recording towards its end."""
        if log.write(key, payload, publish_ns):  # only valid messages can end the recording
            self.note(key, payload)

    def note(self, key: str, payload: bytes) -> None:
        """Track lifecycle events (run_complete, stopped) from what is being recorded."""
        if not key.startswith(self.rt.keys.prefix + "/event/"):
            return
        try:
            event = decode(payload, NodeEvent)
        except RejectedMessage:
            return
        if event.event == RUN_COMPLETE and event.sender == WORLD:
            self.complete_at = time.monotonic()
        elif event.event == STOPPED:
            try:
                self.published[event.sender] = int(json.loads(event.detail)["published"])
            except (ValueError, KeyError, TypeError):
                self.published[event.sender] = 0  # a stop report without a count: nothing more to wait for

    def missing(self, log: McapLog) -> dict[str, int]:
        """Node → how many of the messages it reported publishing have not arrived (nodes that stopped)."""
        short = {node: n - log.received_from[node] for node, n in self.published.items() if node != RECORDER}
        return {node: n for node, n in short.items() if n > 0}

    def waiting_for(self, log: McapLog, now: float | None = None) -> set[str]:
        """The nodes the recording is not complete without (as of monotonic time ``now``): alive, or stopped with
        messages still on the way, or gone less than LEFT_GRACE_S ago without their ``stopped`` event."""
        now = time.monotonic() if now is None else now
        waiting = set(self.missing(log))
        for node in self.seen_alive - {RECORDER} - set(self.published):
            if node in self.alive or now - self.gone_at.get(node, now) < LEFT_GRACE_S:
                waiting.add(node)
        return waiting

    def finished(self, log: McapLog) -> bool:
        if self.complete_at is None:
            return False
        return not self.waiting_for(log) or time.monotonic() - self.complete_at > GRACE_S

    def handle(self, log: McapLog, item: RawSample | Inbound | Liveness) -> None:
        if isinstance(item, Liveness):
            self.on_token(item.node, item.alive)
        elif isinstance(item, RawSample):
            self.record(log, item.key, item.payload, item.publish_ns)
            self.report_progress(log)

    def report_progress(self, log: McapLog) -> None:
        """At most every PROGRESS_EVERY_S, publish the latest finished step's figures (``/metrics``) as an event."""
        now = time.monotonic()
        figures = log.last_metrics
        if figures is None or figures["step"] == self.progress_step or now - self.progress_at < PROGRESS_EVERY_S:
            return
        self.progress_at, self.progress_step = now, figures["step"]
        self.rt.event(PROGRESS, RECORDER, json.dumps(figures, sort_keys=True), step=int(figures["step"]))

    def run(self) -> int:
        rt = self.rt
        rt.open()
        path = Path(self.opts.record)
        path.parent.mkdir(parents=True, exist_ok=True)
        log = McapLog(path, rt.keys, self.env, self.opts.clock)
        for pattern in keyspace.subscriptions(RECORDER, RECORDER):
            rt.subscribe(pattern, raw=True)
        rt.watch_liveliness()
        rt.announce()
        rt.log.info("recording to %s", path)
        try:
            with contextlib.suppress(Stopped):
                while not self.finished(log):
                    item = rt.next(0.2, expect=TICK if TICK in rt.inlets else None)
                    if item is None:
                        log.maybe_flush()
                        continue
                    self.handle(log, item)
            for item in rt.ready():  # a stop request must not lose what already arrived
                self.handle(log, item)
            missing = self.missing(log) if not rt.stop.is_set() else {}
            if missing:
                rt.log.warning(
                    "the recording is incomplete: %s never arrived",
                    ", ".join(f"{n} message(s) from {node}" for node, n in sorted(missing.items())),
                )
                return MISSING_EXIT
            return 0
        finally:
            log.close()
            rt.log.info(
                "wrote %s: %d messages, %d rejected", path, sum(log.counts.values()), sum(log.rejected.values())
            )
            rt.close({"written": dict(log.counts), "rejected_recorded": dict(log.rejected)})


def main(opts: NodeOptions) -> int:
    node = RecorderNode(opts)
    node.rt.install_signal_handlers()
    return node.run()
