"""Every message the swarm exchanges: one msgspec struct each, giving the wire codec, validation and JSON Schema.

The wire format is JSON (msgspec): any Zenoh client in any language can decode it, the bytes go into MCAP unchanged
with message encoding ``json``, and the schema from :func:`json_schema` goes in beside them (encoding
``jsonschema``), so Foxglove and ``mcap`` readers can decode every channel. Every message carries ``step`` (the
index k it belongs to) and ``sender`` (the node name), and a ``type`` tag, so a valid message of the wrong type is
rejected by :func:`decode` instead of being misread.
"""

from __future__ import annotations

from typing import Annotated, Any, ClassVar, Literal, TypeVar

import msgspec

from commnav_swarm.protocol.events import Detail, EventKind, decode_detail, encode_detail
from commnav_swarm.protocol.names import FUSE, ROUTE_DOWN, ROUTE_NOW, ROUTE_UP, SENSE

Step = Annotated[int, msgspec.Meta(ge=0)]
RobotId = Annotated[int, msgspec.Meta(ge=0)]
Point = tuple[float, float]
Matrix2 = tuple[tuple[float, float], tuple[float, float]]
NodeName = Annotated[str, msgspec.Meta(min_length=1, max_length=64)]

MAX_PAYLOAD_BYTES = 1 << 20
"""Payloads above this are rejected before decoding (a robot's largest honest message is a few kB)."""


class Message(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True, tag_field="type", tag=True):
    """Fields every message carries."""

    step: Step
    sender: NodeName
    description: ClassVar[str] = ""


class Tick(Message, kw_only=True):
    """World → all, opens step k: the clock and the ground truth physical sensors read (target, robot bodies).

    It also carries x[k+1], the true target of the next step: the target's motion (Eq. 3) does not depend on the
    robots, so a robot that has acted on step k's inbox senses step k+1 in the same wake-up instead of waiting for
    the next tick (the schedule of :mod:`commnav_swarm.phases`). None in a recording made before it was sent.

    Under the real-time clock it also carries the wall-clock time it was published and the step period, from which
    every node derives its phase deadlines.
    """

    description: ClassVar[str] = "step k begins: time, true target x[k] and x[k+1], live robots and their positions"
    t_s: float
    target_m: Point
    next_target_m: Point | None = None  # x[k+1]: the truth the robots sense for the next step [m]
    robots: tuple[RobotId, ...]
    positions_m: tuple[Point, ...]
    wall_time_s: float | None = None
    period_s: float | None = None


class Measurement(Message, kw_only=True):
    """Robot → base (centralized, Eq. 4): the raw target measurement and the robot's own position."""

    description: ClassVar[str] = "raw target measurement z_j and robot position q_j"
    robot: RobotId
    position_m: Point
    z_m: Point


class LocalEstimate(Message, kw_only=True):
    """Robot → base (decentralized): the robot's local information-filter posterior (y_j, Y_j)."""

    description: ClassVar[str] = "local information filter posterior y_j [1/m], Y_j [1/m^2]"
    robot: RobotId
    position_m: Point
    y: Point
    Y: Matrix2


class Control(Message, kw_only=True):
    """Base → robot (centralized): the step u_j of the navigation function (Eq. 16–17)."""

    description: ClassVar[str] = "control step u_j for robot j"
    robot: RobotId
    u_m: Point


class Beacon(Message, kw_only=True):
    """Robot → robots (decentralized): position and radius, for obstacle avoidance among neighbours (Eq. 18)."""

    description: ClassVar[str] = "robot position and radius broadcast to neighbours"
    robot: RobotId
    position_m: Point
    radius_m: Annotated[float, msgspec.Meta(gt=0.0)]


class LinkDecision(Message, kw_only=True):
    """Channel proxy → all: what happened to one packet, so that every drop is auditable."""

    description: ClassVar[str] = "one packet's sampled SNR and the receiver's keep/drop decision"
    src: NodeName
    dst: NodeName
    kind: NodeName
    mean_snr_db: float
    snr_db: float
    threshold_db: float
    delivered: bool


class Estimate(Message, kw_only=True):
    """Base → all: the fused target estimate after step k and the connected set N_b[k]."""

    description: ClassVar[str] = "fused target estimate, covariance and connected set N_b[k]"
    estimate_m: Point
    covariance_m2: Matrix2
    connected: tuple[RobotId, ...]


MAX_MAP_SAMPLES = 4096
"""The most kriging samples a map message may carry (``channel.learning.max_samples`` is at most this)."""


class MapEstimate(Message, kw_only=True):
    """Base → robots and the log (``channel.knowledge = "learned"``): the base's learned SNR map — the fitted path
    loss (γ0, n_p, obstacle losses), the shadowing covariance and nugget, the bounded samples kriging needs
    (positions and residuals from the trend; each sample's nugget τ²/n follows from its count) and the safe disc the
    base derived from it. Any node predicts the same map from it (:mod:`commnav_swarm.model.learning`).

    On the ``map`` key ``robot`` is None; a copy sent to robot j through the proxy names it (a downlink packet).
    """

    description: ClassVar[str] = "learned SNR map: path-loss fit, shadowing covariance, kriging samples, safe disc"
    robot: RobotId | None = None
    version: Annotated[int, msgspec.Meta(ge=0)]
    gamma0_db: float
    path_loss_exponent: Annotated[float, msgspec.Meta(ge=0.0)]
    attenuation_db: tuple[Annotated[float, msgspec.Meta(ge=0.0)], ...]
    sill_db2: Annotated[float, msgspec.Meta(ge=0.0)]
    decorrelation_m: Annotated[float, msgspec.Meta(gt=0.0)]
    nugget_db2: Annotated[float, msgspec.Meta(ge=0.0)]
    samples_m: Annotated[tuple[Point, ...], msgspec.Meta(max_length=MAX_MAP_SAMPLES)]
    residual_db: Annotated[tuple[float, ...], msgspec.Meta(max_length=MAX_MAP_SAMPLES)]
    counts: Annotated[tuple[Annotated[float, msgspec.Meta(gt=0.0)], ...], msgspec.Meta(max_length=MAX_MAP_SAMPLES)]
    disc_center_m: Point
    disc_radius_m: Annotated[float, msgspec.Meta(gt=0.0)]
    disc_obstacles: tuple[Annotated[int, msgspec.Meta(ge=0)], ...]
    samples_seen: Annotated[int, msgspec.Meta(ge=0)] = 0  # measurements behind the fit (survey, uplinks, losses)


class RobotReport(Message, kw_only=True):
    """Robot → world, closes the robot's step k: its new position q_j[k+1] and what drove the move."""

    description: ClassVar[str] = "robot's position after step k, whether it was controlled, its neighbour set"
    robot: RobotId
    position_m: Point
    controlled: bool
    neighbours: tuple[RobotId, ...]
    estimate_m: Point | None = None
    shielded: bool = False  # the safety shield shortened this step (a body the planner did not know was near)


PacketMessage = Measurement | LocalEstimate | Control | Beacon | MapEstimate
"""What robots and the base send each other (through the proxy); each has its entry (kind, direction, owner) in
:mod:`commnav_swarm.protocol.packets`."""


class Addressed(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True, omit_defaults=True):
    """One packet inside an Outbox (``peer`` is its destination) or an Inbox (``peer`` is its source).

    In an Inbox ``snr_db`` is the SNR the receiver measured for the packet: a noise receiver knows from it the noise
    on the content (:mod:`commnav_swarm.model.comm_noise`), a learning base learns the map from it
    (:mod:`commnav_swarm.model.learning`). Absent in an Outbox."""

    peer: NodeName
    msg: PacketMessage
    snr_db: float | None = None  # in an Inbox: the SNR the receiver measured for this packet [dB]


class Outbox(Message, kw_only=True):
    """A node → the channel proxy: every packet it sends in one phase of step k (possibly none).

    One message per sender and phase is both the traffic and the lockstep barrier: the proxy routes a phase once
    the outbox of every live sender is in. A beacon is addressed to ``all``.
    """

    description: ClassVar[str] = "a node's packets for one phase (robot: sense, base: fuse)"
    phase: Literal[SENSE, FUSE]  # the phases that send (commnav_swarm.phases)
    packets: tuple[Addressed, ...] = ()


class LinkBatch(Message, kw_only=True):
    """The channel proxy → the log: the decision on every packet of one phase (SNR, threshold, delivered)."""

    description: ClassVar[str] = "the proxy's keep/drop decision on every packet of one phase"
    phase: Literal[ROUTE_UP, ROUTE_DOWN, ROUTE_NOW]
    decisions: tuple[LinkDecision, ...] = ()


class Inbox(Message, kw_only=True):
    """The channel proxy → one node: the packets delivered to it in a phase of step k (possibly none).

    Lockstep: the base gets one after the up phase (``route_up``); each robot gets one after the down phase
    (``route_down``) holding everything it received in the step — beacons from the up phase and its control.
    """

    description: ClassVar[str] = "the packets the proxy delivered to one node in a phase"
    phase: Literal[ROUTE_UP, ROUTE_DOWN, ROUTE_NOW]
    packets: tuple[Addressed, ...] = ()


class NodeEvent(Message, kw_only=True):
    """Any node → all: lifecycle and fault events (lost, rejected input, stopped …), for the log. The kinds and
    the struct of each kind's detail (a JSON string here) are the table of :mod:`commnav_swarm.protocol.events`."""

    description: ClassVar[str] = "node lifecycle or fault event"
    event: EventKind
    node: NodeName
    detail: str = ""

    @classmethod
    def of(cls, detail: Detail, *, sender: str, node: str, step: int = 0) -> NodeEvent:
        """The event of ``sender`` about ``node`` at ``step`` saying ``detail`` (its kind from the detail's type)."""
        return cls(step=step, sender=sender, event=detail.kind, node=node, detail=encode_detail(detail))

    def detail_as(self, expected: type[D]) -> D | None:
        """This event's detail as ``expected`` if the event is of that kind and its detail decodes so; else None."""
        return decode_detail(self.event, self.detail, expected)


class Relayed(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """One sample as it went over the bus: its key below ``commnav/<swarm>/`` and its bytes verbatim when they
    decoded as the key's message; garbage is relayed too, for the recorder to file, as the reason the relaying node
    rejected it, its size and its first bytes (base64), like the recorder's own ``/_rejected`` records."""

    key: str
    json: msgspec.Raw = msgspec.Raw(b"null")  # (a Raw field cannot be optional in msgspec: null for garbage)
    rejected: str | None = None
    size: int = 0
    head_b64: str = ""


class Relay(Message, kw_only=True):
    """The samples a node received or published on keys the recorder does not subscribe to (robots' outboxes and
    reports, the proxy's inboxes), handed to the recorder in one message per step instead of one delivery each."""

    description: ClassVar[str] = "samples of other keys, byte for byte, relayed to the recorder"
    items: tuple[Relayed, ...] = ()


MESSAGE_TYPES: tuple[type[Message], ...] = (
    Tick,
    Measurement,
    LocalEstimate,
    Control,
    Beacon,
    LinkDecision,
    Estimate,
    RobotReport,
    MapEstimate,
    Outbox,
    Inbox,
    LinkBatch,
    NodeEvent,
    Relay,
)

JSON_SCHEMA_DIALECT = "https://json-schema.org/draft/2020-12/schema"
"""The dialect of every JSON Schema the project writes (msgspec emits 2020-12: ``prefixItems`` for tuples)."""

M = TypeVar("M", bound=Message)
D = TypeVar("D", bound=Detail)
_encoder = msgspec.json.Encoder()
_decoders: dict[type, msgspec.json.Decoder[Any]] = {t: msgspec.json.Decoder(t) for t in MESSAGE_TYPES}


class RejectedMessage(ValueError):
    """Incoming bytes that are not a valid message of the expected type; ``reason`` is a short category."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
        self.detail = detail


def encode(msg: Message) -> bytes:
    return _encoder.encode(msg)


def decode(data: bytes | memoryview, expected: type[M]) -> M:
    """Decode and validate bytes as ``expected``; raise RejectedMessage (never anything else) on bad input."""
    if len(data) > MAX_PAYLOAD_BYTES:
        raise RejectedMessage("oversize", f"{len(data)} bytes > {MAX_PAYLOAD_BYTES}")
    try:
        return _decoders[expected].decode(data)
    except msgspec.ValidationError as exc:
        reason = "wrong_type" if "$.type`" in str(exc) else "invalid"
        raise RejectedMessage(reason, str(exc)) from None
    except msgspec.DecodeError as exc:
        raise RejectedMessage("malformed", str(exc)) from None


def json_schema(t: type[Message]) -> dict[str, Any]:
    """The JSON Schema of one message type (written into MCAP beside its channel), rooted at the type itself."""
    schema = msgspec.json.schema(t)
    defs = schema.get("$defs", {})
    root = dict(defs.get(t.__name__, schema))
    others = {k: v for k, v in defs.items() if k != t.__name__}
    if others:
        root["$defs"] = others
    return root
