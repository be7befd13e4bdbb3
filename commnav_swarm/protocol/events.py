"""Node event kinds and their details, in one table: what a ``NodeEvent`` on ``event/<node>`` may say (beside the
message types of :mod:`.messages`, which import it; it imports nothing of the package).

A :class:`~commnav_swarm.protocol.messages.NodeEvent` names its kind (:class:`EventKind`, validated on the wire) and
carries its detail as a JSON string (the recorded schema of the event keeps a string there, so a recording stays
readable whatever a detail holds). Every kind has one detail struct (:data:`DETAILS`); a producer builds the struct and
``NodeEvent.of`` makes the message (the kind follows from the detail's type); a consumer reads it back with
``NodeEvent.detail_as`` (:func:`decode_detail`), which answers None for an event of another kind or a detail that
does not decode as its kind's (a recording of an earlier version whose detail was free text, a node's garbage).
"""

from __future__ import annotations

from enum import StrEnum
from typing import ClassVar, TypeVar

import msgspec


class EventKind(StrEnum):
    """Every kind of node event (its value is what the recording holds in ``NodeEvent.event``)."""

    RUN_COMPLETE = "run_complete"
    ROBOT_LOST = "robot_lost"
    ROBOT_MISSING = "robot_missing"
    ROBOT_REJOINED = "robot_rejoined"
    CONTROLLER_FAILED = "controller_failed"
    STOPPED = "stopped"
    REJECTED = "rejected"
    SKIPPED = "skipped"
    PHASE_TIMEOUT = "phase_timeout"
    UNROUTABLE = "unroutable"
    LATE = "late"
    INPUT_AFTER_PHASE = "input_after_phase"
    TIMING = "timing"
    PROGRESS = "progress"


class Detail(msgspec.Struct, frozen=True, kw_only=True):
    """The detail of one kind of event; ``kind`` names it. Unknown fields are ignored on reading (a newer node's
    addition does not hide what an older reader knows)."""

    kind: ClassVar[EventKind]


class RunComplete(Detail, frozen=True, kw_only=True):
    """The world, at step K: every step of the run closed."""

    kind: ClassVar[EventKind] = EventKind.RUN_COMPLETE
    steps: int
    """The steps of the run, K [count]."""


class RobotLost(Detail, frozen=True, kw_only=True):
    """The world: a robot (the event's ``node``) left the roster — its process died or stalled."""

    kind: ClassVar[EventKind] = EventKind.ROBOT_LOST
    reason: str
    """Why, in words (its token went away, no report for so long …)."""


class RobotMissing(Detail, frozen=True, kw_only=True):
    """The world, at the start: a robot of the scenario (the event's ``node``) never joined the swarm."""

    kind: ClassVar[EventKind] = EventKind.ROBOT_MISSING
    reason: str = "never joined"


class RobotRejoined(Detail, frozen=True, kw_only=True):
    """The world: a lost robot (the event's ``node``) is alive again and back in the roster."""

    kind: ClassVar[EventKind] = EventKind.ROBOT_REJOINED
    position_m: tuple[float, float]
    """Where the world put it back: where it last knew it [m]."""


class ControllerFailed(Detail, frozen=True, kw_only=True):
    """A robot or the base whose controller failed (and which then exits); ``commnav up`` stops the run on it."""

    kind: ClassVar[EventKind] = EventKind.CONTROLLER_FAILED
    error: str
    """The one-line error, naming the controller's file and line."""


class Stopped(Detail, frozen=True, kw_only=True):
    """A node's last event: what it published and what it rejected."""

    kind: ClassVar[EventKind] = EventKind.STOPPED
    published: int
    """Messages it published, relays not counted [count]."""
    received: int = 0
    """Samples it received [count]."""
    relays: int = 0
    """Relay envelopes it sent the recorder [count]."""
    rejected: dict[str, int] = {}
    """Reason → count of the inputs it rejected."""
    waits: int = 0
    """Times its main thread blocked waiting for an input, each ended by a wake-up [count] (a robot: about one per
    step, on its inbox)."""
    written: dict[str, int] | None = None
    """The recorder: topic → messages written."""
    rejected_recorded: dict[str, int] | None = None
    """The recorder: reason → count of what it filed under ``/_rejected``."""
    write_failed: str | None = None
    """The recorder: why writing the file failed (a full disk), if it did."""


class Rejected(Detail, frozen=True, kw_only=True):
    """A node rejected an input (logged for the first few of each reason; every one is counted in ``stopped``)."""

    kind: ClassVar[EventKind] = EventKind.REJECTED
    reason: str
    """Its category (``invalid``, ``oversize``, ``wrong_sender`` …)."""
    key: str
    """The key it came on."""
    detail: str = ""
    """What was wrong, cut to 200 characters."""


class Skipped(Detail, frozen=True, kw_only=True):
    """A node missed ticks (it was paused) and resumes at a later step."""

    kind: ClassVar[EventKind] = EventKind.SKIPPED
    missed_steps: int
    """Steps it missed [count]."""
    resume_step: int
    """The step it resumes at."""


class PhaseTimeout(Detail, frozen=True, kw_only=True):
    """Lockstep: a node waited for a phase's inputs as long as it may and carries on without the rest."""

    kind: ClassVar[EventKind] = EventKind.PHASE_TIMEOUT
    waiting_for: str
    """What it was waiting for (``routing route_up``, ``inbox`` …)."""


class Unroutable(Detail, frozen=True, kw_only=True):
    """The channel proxy: packets to or from a node not in the roster, dropped without a decision."""

    kind: ClassVar[EventKind] = EventKind.UNROUTABLE
    packets: int
    """Packets dropped so [count]."""


class Late(Detail, frozen=True, kw_only=True):
    """Real-time clock: envelopes that reached this node after their step's deadline."""

    kind: ClassVar[EventKind] = EventKind.LATE
    step: int
    """The step whose deadline they missed."""
    lateness_s: list[float]
    """One lateness per late envelope [s]."""


class InputAfterPhase(Detail, frozen=True, kw_only=True):
    """Lockstep: an input (an outbox at the proxy, an inbox at a robot or the base, a report at the world) arrived
    after the phase that reads it had run for its step, and was dropped."""

    kind: ClassVar[EventKind] = EventKind.INPUT_AFTER_PHASE
    sender: str
    """The node that sent it."""
    step: int
    """Its step."""
    message: str = ""
    """Its message type (``Outbox``, ``Inbox``, ``RobotReport``)."""
    phase: str = ""
    """The phase that had already run (``route_up``, ``act`` …)."""


class Timing(Detail, frozen=True, kw_only=True):
    """The world under the real-time clock, once per step."""

    kind: ClassVar[EventKind] = EventKind.TIMING
    step: int
    reports_on_time: int
    """Reports that arrived before the step's deadline [count]."""
    reports_missing: int
    """Robots of the roster without a report in time [count]."""
    late_reports_s: list[float]
    """One lateness per late report of the step before [s]."""
    tick_lag_s: float
    """How long after the deadline the world closed the step [s]."""


class Progress(Detail, frozen=True, kw_only=True, omit_defaults=True):
    """The recorder, now and then: the figures of the latest recorded step (its ``/metrics`` record,
    :mod:`commnav_swarm.recording.per_step`)."""

    kind: ClassVar[EventKind] = EventKind.PROGRESS
    step: int
    t_s: float
    """Run time of the step [s]."""
    robots_alive: int
    """Robots in the step's roster [count]."""
    mean_sweet_spot_error_m: float
    """Mean over the reporting robots of | ‖q_j − x‖ − r_s | [m]."""
    max_sweet_spot_error_m: float
    """The largest of them [m]."""
    estimation_error_m: float | None = None
    """‖x̂ − x‖ of the base's estimate [m] (None before the step's estimate was recorded)."""
    estimation_2sigma_m: float | None = None
    """Twice the square root of the estimate covariance's largest eigenvalue [m]."""
    robots_connected_share: float | None = None
    """The share of the step's robots whose uplink reached the base [0…1] (not the summary's per-robot
    ``connected_fraction``, the share of steps)."""
    uplinks_connected_share_so_far: float | None = None
    """The share of all uplinks of the run so far that reached the base [0…1]."""


DETAILS: dict[EventKind, type[Detail]] = {
    d.kind: d
    for d in (
        RunComplete,
        RobotLost,
        RobotMissing,
        RobotRejoined,
        ControllerFailed,
        Stopped,
        Rejected,
        Skipped,
        PhaseTimeout,
        Unroutable,
        Late,
        InputAfterPhase,
        Timing,
        Progress,
    )
}
"""The table: each event kind and the struct of its detail (every kind has exactly one)."""

D = TypeVar("D", bound=Detail)
_encoder = msgspec.json.Encoder(order="deterministic")
_decoders: dict[type[Detail], msgspec.json.Decoder] = {t: msgspec.json.Decoder(t) for t in DETAILS.values()}


def encode_detail(detail: Detail) -> str:
    """The JSON text of a detail, as ``NodeEvent.detail`` holds it."""
    return _encoder.encode(detail).decode()


def decode_detail(kind: str, text: str, expected: type[D]) -> D | None:
    """The detail ``text`` of an event of ``kind`` as ``expected`` if the kind is ``expected``'s and the text
    decodes so; else None."""
    if kind != expected.kind:
        return None
    try:
        return _decoders[expected].decode(text)  # type: ignore[no-any-return]
    except msgspec.DecodeError:  # (ValidationError is one) free text of an earlier version, or garbage
        return None
