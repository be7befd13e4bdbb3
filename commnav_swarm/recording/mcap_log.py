"""Writing a run to MCAP, reading it back, summarising and recovering files.

Layout of a file:

* one channel per key (topic = the key below ``commnav/<swarm>``: ``/tick``, ``/tx/0``, ``/rx/base``, ``/links``,
  …), message encoding ``json`` with the bytes exactly as published, schema encoding ``jsonschema`` with the
  message type's schema (``commnav.Tick``, ...);
* ``/scene``: ``foxglove.SceneUpdate`` (JSON) per step, built from the step's messages;
* ``/metrics``: per-step figures for plots (estimation error and 2σ, share of robots connected, sweet-spot error);
* ``/_rejected``: what arrived on the swarm's keys but did not decode as that key's type — recorded for the audit
  trail, never on the channel it claimed;
* metadata ``commnav``: scenario (JSON) and its ``name``, seed, software version, swarm, clock.

Every schema declares its dialect (``$schema``, JSON Schema 2020-12), so a validator never has to guess it. One
clock stamps every message: log and publish time are both the run time of the message's step (step × dt), and a
rejected message gets the run time of the step the recording was at when it arrived — wall-clock times never mix
in, so a file's time span is its run time: K·dt for a run of K steps, from the static scene at 0 to the world's
``run_complete`` event at step K, whether ``commnav sim --record`` or the recorder of ``commnav up`` wrote it. The
wall-clock span of the ticks (router timestamps) is written as metadata ``commnav.wallclock`` when the file is
finished, for throughput figures. The sequence counts per channel.
Chunks are small (256 kB) and flushed every half second, so a writer killed with SIGKILL loses at most the last
half second; :func:`recover` rescues every complete chunk of such a file.
"""

from __future__ import annotations

import base64
import contextlib
import json
import os
import time
from collections import Counter
from collections.abc import Iterator
from pathlib import Path
from typing import Any, BinaryIO

import msgspec
from mcap.reader import make_reader
from mcap.records import Attachment, Channel, Chunk, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType, Writer

from commnav_swarm import __version__
from commnav_swarm import scenario as scenario_mod
from commnav_swarm.environment import Environment
from commnav_swarm.errors import DataError, UsageError, WriteFailed
from commnav_swarm.history import History, HistoryBuilder
from commnav_swarm.paths import input_file, output_file, write_atomically, write_failed
from commnav_swarm.protocol.keys import Keys, key_facts
from commnav_swarm.protocol.messages import (
    JSON_SCHEMA_DIALECT,
    MESSAGE_TYPES,
    NodeEvent,
    RejectedMessage,
    Tick,
    decode,
    json_schema,
)
from commnav_swarm.recording import foxglove_scene
from commnav_swarm.recording.per_step import (
    METRICS_SCHEMA,
    METRICS_SCHEMA_NAME,
    METRICS_TOPIC,
    SCENE_TOPIC,
    StepAssembler,
    StepView,
)

CHUNK_BYTES = 256 * 1024
FLUSH_EVERY_S = 0.5
REJECTED_TOPIC = "/_rejected"
METADATA_NAME = "commnav"
WALLCLOCK_METADATA = "commnav.wallclock"
RECORDER_METADATA = "commnav.recorder"
STEP_WINDOW = 8
"""Messages more than this many steps behind the latest tick are not recorded as valid (a replay, or garbage)."""
SCHEMA_PREFIX = "commnav."
_REJECTED_SCHEMA = {
    "title": "commnav.Rejected",
    "description": "bytes that arrived on a swarm key but are not a valid message of that key's type",
    "type": "object",
    "properties": {
        "key": {"type": "string"},
        "reason": {"type": "string"},
        "detail": {"type": "string"},
        "size": {"type": "integer"},
        "head_b64": {"type": "string"},
    },
}
TYPES_BY_SCHEMA = {SCHEMA_PREFIX + t.__name__: t for t in MESSAGE_TYPES}


class McapLog:
    """Streams a run's messages into an MCAP file (see the module docstring)."""

    def __init__(self, path: Path, keys: Keys, env: Environment, clock: str = "lockstep") -> None:
        self.path = Path(path)
        self.keys = keys
        self.env = env
        self.dt_ns = round(env.scenario.dt_s * 1e9)
        self.closed = False
        self._last_tick = -1
        self.failed: WriteFailed | None = None  # set once a write failed (a full disk): the file is left as it is
        try:
            self._file: BinaryIO = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        except OSError as exc:
            raise write_failed(self.path, exc, "recording") from None
        with self._writing():
            self._start(clock)

    def _start(self, clock: str) -> None:
        env, keys = self.env, self.keys
        # Every standard index: Foxglove's reader (@mcap/core) refuses a chunk index without message indexes. The
        # message indexes go to the file after each chunk; what stays in memory until the end is one chunk index
        # (with one offset per channel) per chunk - see docs/design.md for the measured growth.
        self._writer = Writer(self._file, chunk_size=CHUNK_BYTES, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library=f"commnav-swarm {__version__}")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._sequence: Counter[int] = Counter()
        self.counts: Counter[str] = Counter()  # messages written per topic
        self.rejected: Counter[str] = Counter()
        self.received_from: Counter[str] = Counter()  # decodable messages per sender (for the completeness check)
        self._writer.add_metadata(
            METADATA_NAME,
            {
                "scenario": scenario_mod.to_json(env.scenario).decode(),
                "scenario_name": env.scenario.name,
                "seed": str(env.scenario.seed),
                "software_version": __version__,
                "swarm": keys.swarm,
                "clock": clock,
                "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            },
        )
        self._scene = self._channel(SCENE_TOPIC, foxglove_scene.SCHEMA_NAME, foxglove_scene.SCHEMA)
        self._rejected = self._channel(REJECTED_TOPIC, "commnav.Rejected", _REJECTED_SCHEMA)
        self._metrics = self._channel(METRICS_TOPIC, METRICS_SCHEMA_NAME, METRICS_SCHEMA)
        self._steps = StepAssembler(env)
        self._write(self._scene, 0, 0, json.dumps(foxglove_scene.static_scene(env, 0)).encode())
        self.last_metrics: dict[str, Any] | None = None  # the figures of the latest finished step
        self._tick_wall_ns: tuple[int, int, int] | None = None  # (ticks, first, last): constant memory
        self._writer.flush()
        self._last_flush = time.monotonic()

    @contextlib.contextmanager
    def _writing(self) -> Iterator[None]:
        """Turn an OSError of the file (ENOSPC: the disk is full) into one WriteFailed; after it the file is left
        as it is on disk - every chunk written before is intact, and :func:`recover` copies them - and nothing more
        is written."""
        if self.failed is not None:
            raise self.failed
        try:
            yield
        except OSError as exc:
            raise self._failure(exc) from None

    def _failure(self, exc: OSError) -> WriteFailed:
        """The WriteFailed of a failed write (:meth:`_writing`): the file closed as it is, or removed if no step is
        in it."""
        with contextlib.suppress(OSError):
            self._file.close()
        if self._last_tick < 0:  # not a step recorded: no file is better than an empty one
            self.path.unlink(missing_ok=True)
            then = "nothing was recorded (the file was removed)"
        else:
            then = (
                f"it stopped at step {self._last_tick}: `commnav log recover {self.path} DST` with DST on a disk "
                "with space rescues what was written"
            )
        self.failed = write_failed(self.path, exc, "recording", then)
        return self.failed

    def _channel(self, topic: str, schema_name: str, schema: dict[str, Any]) -> int:
        if schema_name not in self._schemas:
            declared = {"$schema": JSON_SCHEMA_DIALECT, **schema}
            self._schemas[schema_name] = self._writer.register_schema(
                name=schema_name, encoding="jsonschema", data=json.dumps(declared).encode()
            )
        channel = self._writer.register_channel(
            topic=topic, message_encoding="json", schema_id=self._schemas[schema_name]
        )
        self._channels[topic] = channel
        return channel

    def _write(self, channel: int, log_ns: int, publish_ns: int, data: bytes) -> None:
        seq = self._sequence[channel]
        self._sequence[channel] = seq + 1
        self._writer.add_message(channel_id=channel, log_time=log_ns, data=data, publish_time=publish_ns, sequence=seq)

    def write(self, key: str, payload: bytes, publish_ns: int | None = None) -> bool:
        """Record one sample; returns whether it was a valid message of its key's type. ``publish_ns`` (the
        router's wall-clock timestamp) only feeds the ``commnav.wallclock`` metadata of the ticks."""
        topic = "/" + key_facts(self.keys.prefix, key).relative
        try:
            msg = self.keys.accept(key, payload, len(self.env.scenario.robots))
            self.received_from[msg.sender] += 1  # arrived, even if filed under /_rejected below (a stale step)
            problem = self._step_error(msg)
            if problem is not None:
                raise RejectedMessage(*problem)
        except RejectedMessage as exc:
            self.reject(key, payload, exc.reason, exc.detail)
            return False
        if self.failed is not None:
            raise self.failed
        try:  # what _writing does, without a context manager per message
            channel = self._channels.get(topic)
            if channel is None:
                channel = self._channel(topic, SCHEMA_PREFIX + type(msg).__name__, json_schema(type(msg)))
            self._write(channel, msg.step * self.dt_ns, msg.step * self.dt_ns, bytes(payload))
            if isinstance(msg, Tick):
                wall_ns = publish_ns or time.time_ns()
                n, first, last = self._tick_wall_ns or (0, wall_ns, wall_ns)
                self._tick_wall_ns = (n + 1, min(first, wall_ns), max(last, wall_ns))
            self.counts[topic] += 1
            for view in self._steps.add(msg):
                self._write_view(view)
            self.maybe_flush()
        except OSError as exc:
            raise self._failure(exc) from None
        return True

    def reject(self, key: str, payload: bytes, reason: str, detail: str, size: int | None = None) -> None:
        """File bytes that are not a valid message of their key under ``/_rejected`` (at the current run time);
        ``size``: the sample's size when ``payload`` is only its head (a relayed reject)."""
        self.rejected[reason] += 1
        record = {
            "key": key,
            "reason": reason,
            "detail": detail[:300],
            "size": len(payload) if size is None else size,
            "head_b64": base64.b64encode(payload[:256]).decode(),
        }
        run_ns = max(self._last_tick, 0) * self.dt_ns
        with self._writing():
            self._write(self._rejected, run_ns, run_ns, json.dumps(record).encode())
        self.counts[REJECTED_TOPIC] += 1

    @property
    def last_tick(self) -> int:
        """The step of the latest tick written (−1 before the first)."""
        return self._last_tick

    def _step_error(self, msg: Any) -> tuple[str, str] | None:
        """A message far from the run's current step (ticks must come in order); events are exempt."""
        if isinstance(msg, NodeEvent):
            return None
        if isinstance(msg, Tick):
            if msg.step != self._last_tick + 1 and not (self._last_tick < 0 and msg.step == 0):
                return "unexpected_step", f"tick {msg.step} after tick {self._last_tick}"
            self._last_tick = msg.step
            return None
        if not self._last_tick - STEP_WINDOW <= msg.step <= self._last_tick + 1:
            return "unexpected_step", f"step {msg.step} while the run is at step {self._last_tick}"
        return None

    def _write_view(self, view: StepView) -> None:
        """The scene and the figures of one finished step."""
        self._write(self._scene, view.log_ns, view.log_ns, _json(view.scene))
        self.counts[SCENE_TOPIC] += 1
        self._write(self._metrics, view.log_ns, view.log_ns, _json(view.metrics))
        self.counts[METRICS_TOPIC] += 1
        self.last_metrics = view.metrics

    def maybe_flush(self) -> None:
        """End the chunk and flush the file if the last flush is FLUSH_EVERY_S old (what a SIGKILL can lose)."""
        if time.monotonic() - self._last_flush >= FLUSH_EVERY_S:
            with self._writing():
                self._writer.flush()
            self._last_flush = time.monotonic()

    def close(self, recorder: dict[str, str] | None = None) -> None:
        """Emit the last scenes, write the summary and index, close the file (idempotent). ``recorder``: figures of
        the recording process itself, kept as metadata ``commnav.recorder`` (what it received, for throughput
        accounting). After a failed write it only marks the log closed (the file stays as the failure left it);
        a failure while finishing raises WriteFailed."""
        if self.closed:
            return
        self.closed = True
        if self.failed is not None:
            return
        with self._writing():
            if recorder:
                self._writer.add_metadata(RECORDER_METADATA, recorder)
            for view in self._steps.flush():
                self._write_view(view)
            if self._tick_wall_ns is not None:
                ticks, first, last = self._tick_wall_ns
                meta = {"ticks": str(ticks), "first_tick_ns": str(first), "last_tick_ns": str(last)}
                self._writer.add_metadata(WALLCLOCK_METADATA, meta)
            self._writer.finish()
            self._file.close()


_scene_encoder = msgspec.json.Encoder()


def _json(figures: dict[str, Any]) -> bytes:
    """A step's scene or figures as JSON: msgspec's encoder, several times faster than :func:`json.dumps` on these
    nested dicts and lists of floats (the recorder writes two per step); the same values when read back."""
    return _scene_encoder.encode(figures)


# --- reading -------------------------------------------------------------------------------------------------


def read_metadata(path: Path) -> dict[str, str]:
    with open(path, "rb") as f:
        for record in make_reader(f).iter_metadata():
            if record.name == METADATA_NAME:
                return dict(record.metadata)
    raise ValueError(f"{path}: no '{METADATA_NAME}' metadata: not a commnav-swarm recording")


def read_history(path: Path, env: Environment | None = None) -> History:
    """The run's History from a recorded file, through the same HistoryBuilder the simulator uses."""
    require_mcap(path)
    if env is None:
        env = Environment.build(scenario_mod.from_json(read_metadata(path)["scenario"].encode()))
    builder = HistoryBuilder(env)
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            kind = TYPES_BY_SCHEMA.get(schema.name) if schema is not None else None
            if kind is not None:
                builder.observe(channel.topic, decode(message.data, kind))
            elif channel.topic == REJECTED_TOPIC:
                builder.observe_rejected(str(json.loads(message.data).get("reason", "unknown")))
    return builder.finish()


def info(path: Path) -> dict[str, Any]:
    """Channels with message counts and schemas, time span, and metadata of a complete file."""
    require_mcap(path)
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        if summary is None or summary.statistics is None:
            raise ValueError(f"{path}: no summary section (an unfinished file? try `commnav log recover`)")
        stats = summary.statistics
        channels = []
        for cid, ch in sorted(summary.channels.items()):
            schema = summary.schemas.get(ch.schema_id)
            channels.append(
                {
                    "topic": ch.topic,
                    "schema": schema.name if schema else None,
                    "messages": stats.channel_message_counts.get(cid, 0),
                }
            )
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    return {
        "path": str(path),
        "messages": stats.message_count,
        "channels": channels,
        "duration_s": (stats.message_end_time - stats.message_start_time) / 1e9 if stats.message_count else 0.0,
        "metadata": {k: {kk: vv for kk, vv in v.items() if kk != "scenario"} for k, v in meta.items()},
    }


MCAP_MAGIC = b"\x89MCAP0\r\n"
"""The bytes an MCAP file starts and, once its writer finished it, ends with."""


def require_mcap(path: Path, what: str = "") -> Path:
    """An existing regular file that starts with MCAP's magic; else a UsageError (exit 2) naming it: a file that
    is not an MCAP at all is a wrong argument, whichever command was given it."""
    path = input_file(Path(path), what)
    label = f"{what} {path}" if what else str(path)
    try:
        with open(path, "rb") as f:
            head = f.read(len(MCAP_MAGIC))
    except OSError as exc:
        raise UsageError(f"{label}: cannot read it ({exc.strerror})") from None
    if head != MCAP_MAGIC:
        raise UsageError(f"{label}: not an MCAP file (no MCAP magic at its start)")
    return path


def is_finished(path: Path) -> bool:
    """The file exists and ends with MCAP's closing magic (its writer finished it; else try :func:`recover`)."""
    try:
        with open(path, "rb") as f:
            if f.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
                return False
            f.seek(-len(MCAP_MAGIC), os.SEEK_END)
            return f.read() == MCAP_MAGIC
    except OSError:
        return False


def recover(src: Path, dst: Path, *, force: bool = False) -> dict[str, int]:
    """Copy every record of every complete chunk of ``src`` into a new, finished ``dst``.

    A writer killed mid-file leaves no summary or footer, which the indexed reader needs; a streaming read yields
    each chunk only once it has been read whole, so everything it yields is intact. Schema and channel ids are
    re-registered (complete files repeat them in their summary, which is read first where there is one, so that the
    messages after a corrupt chunk keep their channels). A chunk whose data does not match its CRC, or does not
    decompress, is left out whole (counted in ``corrupt_chunks``): its bytes cannot be trusted, and its neighbours
    can.

    ``src`` is never written: a ``dst`` that is ``src`` (the same path, a hard link or a symlink to it) is refused,
    and so is an existing ``dst`` unless ``force``. The copy goes to a temporary file beside ``dst`` that is renamed
    only once it is complete and holds at least one message. Raises UsageError for unusable paths (including a
    ``src`` that is not an MCAP file), DataError when nothing could be recovered, and WriteFailed when the copy
    cannot be written (a full disk: no partial file is left).
    """
    src, dst = Path(src), Path(dst)
    require_mcap(src, "recover: source")
    if dst.resolve() == src.resolve() or (dst.exists() and os.path.samefile(src, dst)):
        raise UsageError(f"recover: destination {dst} is the source file itself; give a new path")
    output_file(dst, "recover: destination", overwrite=force, force_flag="--force")
    counts = (0, 0, 0)

    def write(out: BinaryIO) -> None:
        nonlocal counts
        with open(src, "rb") as f:
            try:
                counts = _copy_complete_chunks(f, out)
            except _DestinationError as exc:  # writing the copy failed: write_atomically names dst and the disk
                raise exc.args[0] from None
        if counts[0] == 0:
            raise DataError(f"recover: {src}: no complete chunk with a message in it; nothing was written")

    write_atomically(
        dst, write, binary=True, label="recover: destination", then=f"nothing was written; {src} is unchanged"
    )
    copied, channels, corrupt = counts
    return {"messages": copied, "channels": channels, "corrupt_chunks": corrupt}


def _copy_complete_chunks(f: BinaryIO, out: BinaryIO) -> tuple[int, int, int]:
    """Stream ``f``'s records into a new MCAP writer on ``out``: leave out a chunk that fails its CRC, stop at the
    first damaged record outside one. Returns (messages copied, channels, corrupt chunks left out)."""
    schemas: dict[int, int] = {0: 0}
    channels: dict[int, int] = {}
    copied = corrupt = 0
    writer = Writer(out, chunk_size=CHUNK_BYTES, compression=CompressionType.ZSTD)
    started = False

    def start(profile: str = "", library: str = f"commnav-swarm {__version__} (recovered)") -> None:
        nonlocal started
        if not started:
            writer.start(profile, library)
            started = True

    def copy(record: Any) -> None:
        try:
            _copy(record)
        except OSError as exc:  # writing the copy failed (a full disk): not a damaged source record
            raise _DestinationError(exc) from exc

    def _copy(record: Any) -> None:
        nonlocal copied
        if isinstance(record, Schema) and record.id not in schemas:
            schemas[record.id] = writer.register_schema(record.name, record.encoding, record.data)
        elif isinstance(record, Channel) and record.id not in channels:
            channels[record.id] = writer.register_channel(
                record.topic, record.message_encoding, schemas.get(record.schema_id, 0), record.metadata
            )
        elif isinstance(record, Message) and record.channel_id in channels:
            writer.add_message(
                channels[record.channel_id], record.log_time, record.data, record.publish_time, record.sequence
            )
            copied += 1
        elif isinstance(record, Metadata):
            writer.add_metadata(record.name, dict(record.metadata))
        elif isinstance(record, Attachment):
            writer.add_attachment(record.log_time, record.create_time, record.name, record.media_type, record.data)

    summary = _summary_or_none(f)
    try:
        for record in StreamReader(f, skip_magic=False, emit_chunks=True).records:
            if isinstance(record, Header):
                start(record.profile, record.library)
                if summary is not None:  # every schema and channel, whichever chunk they first came in
                    for item in (*summary.schemas.values(), *summary.channels.values()):
                        copy(item)
                continue
            start()
            if isinstance(record, Chunk):
                try:
                    inner = breakup_chunk(record, validate_crc=True)
                except Exception:  # a CRC mismatch, or data that does not decompress: leave the chunk out
                    corrupt += 1
                    continue
                for item in inner:
                    copy(item)
            elif isinstance(record, Footer):
                break
            else:
                copy(record)
    except _DestinationError:
        raise
    except Exception:  # a truncated or damaged record ends the stream; what came before is intact
        pass
    try:
        start()
        writer.finish()
    except OSError as exc:
        raise _DestinationError(exc) from exc
    return copied, len(channels), corrupt


class _DestinationError(Exception):
    """Writing the recovered copy failed (its OSError is ``args[0]``), as opposed to reading a damaged source."""


def _summary_or_none(f: BinaryIO) -> Any:
    """The summary section of ``f`` if it has a readable one (a finished file), else None; ``f`` is rewound."""
    try:
        return make_reader(f).get_summary()
    except Exception:  # an unfinished or damaged file: the stream alone tells what it holds
        return None
    finally:
        f.seek(0)


def steps_per_second(path: Path) -> float:
    """Lockstep throughput of a recorded run, from the wall-clock span of its ticks (``commnav.wallclock``)."""
    with open(path, "rb") as f:
        meta = next((dict(m.metadata) for m in make_reader(f).iter_metadata() if m.name == WALLCLOCK_METADATA), None)
    if meta is None or int(meta["ticks"]) < 2:
        raise ValueError(f"{path}: fewer than two ticks with a wall-clock time")
    return (int(meta["ticks"]) - 1) / ((int(meta["last_tick_ns"]) - int(meta["first_tick_ns"])) / 1e9)
