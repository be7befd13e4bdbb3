"""The recorder process: every message on the swarm's key space into MCAP.

Subscribes: ``commnav/<swarm>/**`` (raw bytes; validity is decided by :class:`McapLog`), liveliness ``alive/*``.
Publishes: ``event/recorder`` (its final counts).

It stops when the world has announced ``run_complete`` and every node it saw alive has said ``stopped`` (or left),
or after a grace period; on SIGINT/SIGTERM it finishes the file at once. Either way the file is complete: summary,
index and footer are written by :meth:`McapLog.close`.
"""

from __future__ import annotations

import queue
import time
from pathlib import Path

from commnav_swarm.keys import RECORDER, WORLD
from commnav_swarm.messages import NodeEvent, RejectedMessage, decode
from commnav_swarm.nodes.common import NodeOptions
from commnav_swarm.nodes.runtime import NodeRuntime
from commnav_swarm.recording.mcap_log import McapLog

GRACE_S = 10.0


class RecorderNode:
    def __init__(self, opts: NodeOptions) -> None:
        if opts.record is None:
            raise ValueError("the recorder needs an output file (--record PATH.mcap)")
        self.opts = opts
        self.scn, self.env = opts.prepare()
        self.rt = NodeRuntime("recorder", RECORDER, opts.keys, opts.zenoh, len(self.scn.robots))
        self.samples: queue.SimpleQueue[tuple[str, bytes, int | None] | tuple[str, bool]] = queue.SimpleQueue()
        self.seen_alive: set[str] = set()
        self.alive: set[str] = set()
        self.stopped: set[str] = set()
        self.complete_at: float | None = None

    def on_sample(self, key: str, payload: bytes, publish_ns: int | None) -> None:
        self.samples.put((key, payload, publish_ns))

    def on_liveliness(self, key: str, alive: bool) -> None:
        self.samples.put((key.rsplit("/", 1)[-1], alive))

    def note(self, key: str, payload: bytes) -> None:
        """Track lifecycle events (run_complete, stopped) from what is being recorded."""
        if not key.startswith(self.rt.keys.prefix + "/event/"):
            return
        try:
            event = decode(payload, NodeEvent)
        except RejectedMessage:
            return
        if event.event == "run_complete" and event.sender == WORLD:
            self.complete_at = time.monotonic()
        elif event.event == "stopped":
            self.stopped.add(event.sender)

    def finished(self) -> bool:
        if self.complete_at is None:
            return False
        waiting = (self.seen_alive - {RECORDER}) - self.stopped
        return not (waiting & self.alive) or time.monotonic() - self.complete_at > GRACE_S

    def run(self) -> int:
        rt = self.rt
        bus = rt.open()
        path = Path(self.opts.record)
        path.parent.mkdir(parents=True, exist_ok=True)
        log = McapLog(path, rt.keys, self.env, self.opts.clock)
        bus.subscribe(rt.keys.everything, self.on_sample)
        bus.watch_liveliness(rt.keys.alive_all, self.on_liveliness)
        rt.announce()
        rt.log.info("recording to %s", path)
        try:
            while not rt.stop.is_set() and not self.finished():
                rt.heartbeat.beat()
                try:
                    item = self.samples.get(timeout=0.2)
                except queue.Empty:
                    log.maybe_flush()
                    continue
                if len(item) == 2:
                    node, alive = item
                    (self.alive.add if alive else self.alive.discard)(node)
                    if alive:
                        self.seen_alive.add(node)
                    continue
                key, payload, publish_ns = item
                if log.write(key, payload, publish_ns):  # only valid messages can end the recording
                    self.note(key, payload)
            self.drain(log)
            return 0
        finally:
            log.close()
            rt.log.info(
                "wrote %s: %d messages, %d rejected", path, sum(log.counts.values()), sum(log.rejected.values())
            )
            rt.close({"written": dict(log.counts), "rejected_recorded": dict(log.rejected)})

    def drain(self, log: McapLog) -> None:
        """Write what is still queued (a stop request must not lose what already arrived)."""
        while True:
            try:
                item = self.samples.get_nowait()
            except queue.Empty:
                return
            if len(item) == 3:
                log.write(*item)


def main(opts: NodeOptions) -> int:
    node = RecorderNode(opts)
    node.rt.install_signal_handlers()
    return node.run()
