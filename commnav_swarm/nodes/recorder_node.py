"""The recorder process: every message on the swarm's key space into MCAP.

Subscribes: ``commnav/<swarm>/**`` (raw bytes; validity is decided by :class:`McapLog`), liveliness ``alive/*``.
Publishes: ``event/recorder`` (its final counts).

It stops when the world has announced ``run_complete`` and every node it saw alive has either said ``stopped`` *and*
every message that node reported publishing has arrived, or left without a word (killed) a moment ago. Counting
matters because a node's liveliness token is withdrawn at control priority and can overtake its last data messages,
so "token gone" alone does not mean "everything it sent is in". After a grace period it stops anyway, names what is
missing, and exits with MISSING_EXIT so that ``commnav up`` reports an incomplete recording instead of a quietly
wrong summary. On SIGINT/SIGTERM it finishes the file at once. Either way the file is complete: summary, index and
footer are written by :meth:`McapLog.close`. A write that fails (a full disk) stops it at once with
WRITE_FAILED_EXIT, the file left with every chunk written before it (``commnav log recover`` rescues them).
"""

from __future__ import annotations

import base64
import contextlib
import errno
import heapq
import itertools
import os
import shutil
import time
from collections import deque
from pathlib import Path

import msgspec

from commnav_swarm.errors import WriteFailed
from commnav_swarm.nodes.common import TICK, NodeOptions
from commnav_swarm.nodes.runtime import Inbound, Liveness, NodeRuntime, RawSample, Stopped
from commnav_swarm.paths import mount_of, write_failed
from commnav_swarm.protocol import events, keyspace
from commnav_swarm.protocol.keys import RECORDER, WORLD
from commnav_swarm.protocol.messages import NodeEvent, RejectedMessage, Relay, decode
from commnav_swarm.protocol.names import role_of
from commnav_swarm.recording.mcap_log import McapLog

GRACE_S = 10.0
"""How long after ``run_complete`` the recorder waits for nodes that have not stopped or whose messages are missing."""
LEFT_GRACE_S = 1.0
"""How long the ``stopped`` event of a node whose token is gone may trail the token's withdrawal."""
MISSING_EXIT = 4
WRITE_FAILED_EXIT = 6
"""The recorder's exit code when its file could not be written (a full disk): it stopped at once and left the file
as :func:`commnav_swarm.recording.mcap_log.recover` can rescue it; ``commnav up`` says so in one line
(:func:`write_failure`)."""
FULL_BELOW_BYTES = 1 << 20
"""Free space under which a recorder's failed write is put down to a full disk."""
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
        self.relay_prefix = self.rt.keys.prefix + "/log/"
        self.event_prefix = self.rt.keys.prefix + "/event/"
        self.ticks: deque[RawSample] = deque()
        self.held: list[tuple[int, int, RawSample]] = []  # (step, arrival, sample) waiting for their tick
        self.arrival = itertools.count()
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
        """Write one sample; valid lifecycle events also move the recording towards its end. A relay
        (``log/<node>``) is unpacked: each sample it carries is written as if it had arrived on its own key."""
        if key.startswith(self.relay_prefix):
            self.unpack(log, key, payload)
        elif log.write(key, payload, publish_ns):  # only valid messages can end the recording
            self.note(key, payload)

    def unpack(self, log: McapLog, key: str, payload: bytes) -> None:
        """The samples of a relay, each on its own channel (checked and ordered like any other sample); a relay that
        does not decode, or a sample of a family its sender does not relay, is filed as rejected."""
        prefix = self.rt.keys.prefix
        try:
            relay = self.rt.keys.accept(key, payload, len(self.scn.robots))
        except RejectedMessage as exc:
            log.reject(key, payload, exc.reason, exc.detail)
            return
        assert isinstance(relay, Relay)
        allowed = keyspace.relayed_by(role_of(relay.sender))
        for item in relay.items:
            key = f"{prefix}/{item.key}"
            if item.key.split("/", 1)[0] not in allowed:
                log.reject(key, bytes(item.json), "not_relayed", f"{relay.sender} does not relay this key")
                continue
            if item.rejected is not None:
                try:
                    head = base64.b64decode(item.head_b64, validate=True)
                except ValueError:
                    head = b""
                log.reject(key, head, item.rejected, f"rejected by {relay.sender}", size=item.size)
                continue
            # In step order like a sample of its own: a relay of step k carries the robots' outboxes of step k+1
            # (their sense row runs ahead), which must wait for tick k if this recorder is a tick behind.
            self.order(log, RawSample(f"{prefix}/{item.key}", bytes(item.json), None))

    def note(self, key: str, payload: bytes) -> None:
        """Track lifecycle events (run_complete, stopped) from what is being recorded."""
        if not key.startswith(self.rt.keys.prefix + "/event/"):
            return
        try:
            event = decode(payload, NodeEvent)
        except RejectedMessage:
            return
        if event.event == events.EventKind.RUN_COMPLETE and event.sender == WORLD:
            self.complete_at = time.monotonic()
        elif event.event == events.EventKind.STOPPED:
            stopped = event.detail_as(events.Stopped)
            # a stop report without a count: nothing more to wait for
            self.published[event.sender] = stopped.published if stopped is not None else 0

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
            self.order(log, item)
            self.report_progress(log)

    def order(self, log: McapLog, item: RawSample | None) -> None:
        """Write samples in step order across the recorder's inlets: ticks in their order, and every other sample
        once the tick of its step (or the one before) is written — separate inlets do not keep the order in which
        the router forwarded samples of different keys, and a recorder that fell behind drains one inlet at a time.
        Events and samples whose step cannot be read are written at once; ``item`` None writes everything held
        (the end of the recording)."""
        if item is not None and item.key == self.rt.keys.tick:
            self.ticks.append(item)
        elif item is not None:
            step = None if item.key.startswith(self.event_prefix) else _step_of(item.payload)
            if step is None:
                self.record(log, item.key, item.payload, item.publish_ns)
            else:
                heapq.heappush(self.held, (step, next(self.arrival), item))
        while True:
            while self.held and (self.held[0][0] <= log.last_tick + 1 or (item is None and not self.ticks)):
                held = heapq.heappop(self.held)[2]
                self.record(log, held.key, held.payload, held.publish_ns)
            if not self.ticks:
                return
            tick = self.ticks.popleft()
            self.record(log, tick.key, tick.payload, tick.publish_ns)

    def report_progress(self, log: McapLog) -> None:
        """At most every PROGRESS_EVERY_S, publish the latest finished step's figures (``/metrics``) as an event."""
        now = time.monotonic()
        figures = log.last_metrics
        if figures is None or figures["step"] == self.progress_step or now - self.progress_at < PROGRESS_EVERY_S:
            return
        self.progress_at, self.progress_step = now, figures["step"]
        self.rt.event(msgspec.convert(figures, events.Progress), step=int(figures["step"]))

    def run(self) -> int:
        rt = self.rt
        rt.open()
        path = Path(self.opts.record)
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            log = McapLog(path, rt.keys, self.env, self.opts.clock)
        except (WriteFailed, OSError) as exc:
            rt.log.error("%s", exc)
            rt.close({"write_failed": str(exc)})
            return WRITE_FAILED_EXIT
        for pattern in keyspace.subscriptions(RECORDER, RECORDER):
            rt.subscribe(pattern, raw=True)
        rt.watch_liveliness()
        rt.announce()
        rt.log.info("recording to %s", path)
        code, failure = 1, None
        try:
            code = self.record_until_done(log)
        except WriteFailed as exc:  # the disk is full: stop at once, the file keeps every chunk written before
            code, failure = WRITE_FAILED_EXIT, exc
        finally:
            try:
                log.close({"received": str(rt.received)})
            except WriteFailed as exc:  # finishing the file failed
                code, failure = WRITE_FAILED_EXIT, exc
            finally:
                if failure is not None:
                    rt.log.error("%s", failure)
                else:
                    rt.log.info(
                        "wrote %s: %d messages, %d rejected",
                        path,
                        sum(log.counts.values()),
                        sum(log.rejected.values()),
                    )
                written = {"written": dict(log.counts), "rejected_recorded": dict(log.rejected)}
                rt.close({**written, **({"write_failed": str(failure)} if failure else {})})
        return code

    def record_until_done(self, log: McapLog) -> int:
        """Record until the run is complete (or a stop request); 0, or MISSING_EXIT if messages never arrived."""
        rt = self.rt
        with contextlib.suppress(Stopped):
            while not self.finished(log):
                # Everything that arrived on other keys before the next tick goes first: the router forwards in
                # order, but each key has its own inlet here.
                for item in rt.take_others(TICK):
                    self.handle(log, item)
                tick = rt.take_from(TICK)
                if tick is not None:
                    self.handle(log, tick)
                    continue
                rt.block_on(TICK, 0.2)
                log.maybe_flush()
        for item in rt.ready():  # a stop request must not lose what already arrived
            self.handle(log, item)
        self.order(log, None)
        missing = self.missing(log) if not rt.stop.is_set() else {}
        if missing:
            rt.log.warning(
                "the recording is incomplete: %s never arrived",
                ", ".join(f"{n} message(s) from {node}" for node, n in sorted(missing.items())),
            )
            return MISSING_EXIT
        return 0


def write_failure(record: Path, log_path: Path | None = None) -> str:
    """The one line ``commnav up`` prints when its recorder exited with WRITE_FAILED_EXIT: which file, which disk,
    how to rescue it. The recorder's own message may not reach its log on a full disk, so this is derived here."""
    mount = mount_of(record)
    try:
        full = shutil.disk_usage(mount).free < FULL_BELOW_BYTES
    except OSError:
        full = False
    cause = OSError(errno.ENOSPC, os.strerror(errno.ENOSPC)) if full else OSError(errno.EIO, "the write was refused")
    see = f"; the recorder's log: {log_path}" if log_path is not None and not full else ""
    rescue = (
        f"the recording stopped: `commnav log recover {record} DST` with DST on a disk with space rescues it"
        if record.is_file()
        else "nothing was recorded"
    )
    return str(write_failed(record, cause, "recording", rescue + see))


class _Stepped(msgspec.Struct):
    step: int


_step_decoder = msgspec.json.Decoder(_Stepped)


def _step_of(payload: bytes) -> int | None:
    """The ``step`` of a JSON message (None if the bytes are not a JSON object with an integer step)."""
    try:
        return _step_decoder.decode(payload).step
    except (msgspec.DecodeError, msgspec.ValidationError):
        return None


def main(opts: NodeOptions, role: str = RECORDER) -> int:
    """``commnav node recorder`` (``role`` as the role table's entry points take it)."""
    node = RecorderNode(opts)
    node.rt.install_signal_handlers(opts.supervisor_pid)
    return node.run()
