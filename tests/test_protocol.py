"""The protocol table is the one source: the README's key table, the edge checks, the access rules and the history
codes all follow it, and what it does not know is rejected, never a crash."""

from __future__ import annotations

from pathlib import Path

import msgspec
import pytest

from commnav_swarm.launch.security import access_control
from commnav_swarm.protocol import KEYS, KINDS, PACKETS, keyspace, readme_table
from commnav_swarm.protocol import messages as m
from commnav_swarm.protocol.keys import Keys

README = Path(__file__).resolve().parents[1] / "README.md"
KEYS_ = Keys()


def test_the_readme_key_table_is_the_protocol_table() -> None:
    assert readme_table() in README.read_text()


def test_every_message_type_has_a_key_or_is_a_packet_or_part_of_one() -> None:
    on_keys = {k.message for k in KEYS if k.message is not None}
    packets = {p.message for p in PACKETS}
    assert set(m.MESSAGE_TYPES) == on_keys | packets | {m.LinkDecision}


def test_a_link_decision_of_an_unknown_kind_is_rejected() -> None:
    decision = m.LinkDecision(
        step=1, sender="channel", src="0", dst="base", kind="telepathy", mean_snr_db=20.0, snr_db=20.0,
        threshold_db=10.0, delivered=True,
    )  # fmt: skip
    batch = m.LinkBatch(step=1, sender="channel", phase="route_up", decisions=(decision,))
    with pytest.raises(m.RejectedMessage) as caught:
        KEYS_.accept(KEYS_.links, m.encode(batch), 4)
    assert caught.value.reason == "unknown_kind"


def test_a_packet_of_a_type_that_is_no_packet_kind_is_rejected() -> None:
    payload = (
        b'{"type":"Outbox","step":1,"sender":"0","phase":"sense","packets":[{"peer":"base","msg":'
        b'{"type":"Tick","step":1,"sender":"0","t_s":0.0,"target_m":[0,0],"robots":[],"positions_m":[]}}]}'
    )
    with pytest.raises(m.RejectedMessage):
        KEYS_.accept(KEYS_.tx("0"), payload, 4)


@pytest.mark.parametrize(
    ("packet", "peer", "sender", "reason"),
    [
        (m.Control(step=1, sender="0", robot=0, u_m=(0.0, 0.0)), "base", "0", "wrong_direction"),
        (m.Beacon(step=1, sender="0", robot=0, position_m=(0.0, 0.0), radius_m=1.0), "base", "0", "wrong_direction"),
        (m.Measurement(step=1, sender="1", robot=0, position_m=(0, 0), z_m=(0, 0)), "base", "1", "sender_mismatch"),
    ],
)
def test_packet_direction_and_owner_follow_the_packet_table(packet, peer: str, sender: str, reason: str) -> None:
    box = m.Outbox(step=1, sender=sender, phase="sense", packets=(m.Addressed(peer=peer, msg=packet),))
    with pytest.raises(m.RejectedMessage) as caught:
        KEYS_.accept(KEYS_.tx(sender), m.encode(box), 4)
    assert caught.value.reason == reason


def test_the_access_rules_are_the_table_s_publications_and_subscriptions() -> None:
    acl = access_control("default", robots=2)
    rules = {r["id"]: r["key_exprs"] for r in acl["rules"]}
    for role, name, who in (("robot", "1", "robot-1"), ("base", "base", "base"), ("channel", "channel", "channel")):
        assert rules[f"{who}-publish"] == [f"{KEYS_.prefix}/{p}" for p in keyspace.publications(role, name)]
        assert rules[f"{who}-subscribe"] == [f"{KEYS_.prefix}/{p}" for p in keyspace.subscriptions(role, name)]
    assert f"{KEYS_.prefix}/rx/0" not in rules["robot-1-subscribe"]  # a robot reads only its own inbox


def test_history_codes_are_the_packet_table_order() -> None:
    assert tuple(p.kind for p in PACKETS) == KINDS == ("meas", "info", "ctrl", "beacon", "map")  # hashed: append only


@pytest.mark.parametrize(
    ("key", "msg"),
    [
        (
            KEYS_.tick,
            m.Tick(
                step=1,
                sender="world",
                t_s=0.1,
                target_m=(0, 0),
                robots=(0, 4),
                positions_m=((0, 0),) * 2,
                next_target_m=(0, 0),
            ),
        ),
        (
            KEYS_.report(1),
            m.RobotReport(step=1, sender="1", robot=1, position_m=(0, 0), controlled=True, neighbours=(0, 7)),
        ),
        (
            KEYS_.report(5),
            m.RobotReport(step=1, sender="5", robot=5, position_m=(0, 0), controlled=True, neighbours=()),
        ),
    ],
)
def test_a_robot_id_outside_the_swarm_is_rejected_wherever_it_is_named(key: str, msg: m.Message) -> None:
    with pytest.raises(m.RejectedMessage) as caught:
        KEYS_.accept(key, m.encode(msg), 4)
    assert caught.value.reason == "unknown_robot"
    assert KEYS_.accept(key, m.encode(msg), 8) == msg  # the same message is valid in a swarm of 8


P = (1.0, 2.0)
PD = ((2.0, 0.5), (0.5, 1.0))


B = m.Beacon(step=1, sender="5", robot=5, position_m=P, radius_m=1.0)  # from robot 5 of 4
ESTIMATE = m.Estimate(step=1, sender="world", estimate_m=P, covariance_m2=PD, connected=())
TICK_FROM_0 = m.Tick(step=1, sender="0", t_s=0.0, target_m=P, robots=(), positions_m=())
TICK_FROM_WORLD = m.Tick(step=1, sender="world", t_s=0.0, target_m=P, robots=(), positions_m=(), next_target_m=P)


def _outbox(packet: m.Message, peer: str = "base", step: int = 1, sender: str = "0") -> m.Outbox:
    return m.Outbox(step=step, sender=sender, phase="sense", packets=(m.Addressed(peer=peer, msg=packet),))


def _estimate(Y: m.Matrix2, step: int = 1, sender: str = "0", robot: int = 0) -> m.LocalEstimate:
    return m.LocalEstimate(step=step, sender=sender, robot=robot, position_m=P, y=P, Y=Y)


@pytest.mark.parametrize(
    ("key", "payload", "reason"),
    [
        (KEYS_.tick, b"\xff\xfe not json", "malformed"),
        (KEYS_.tick, b"{" + b" " * m.MAX_PAYLOAD_BYTES + b"}", "oversize"),
        (KEYS_.tick, m.encode(ESTIMATE), "wrong_type"),
        (KEYS_.prefix + "/nonsense", b"{}", "unknown_key"),
        (KEYS_.tick, m.encode(TICK_FROM_0), "sender_mismatch"),
        (KEYS_.tick, m.encode(msgspec.structs.replace(TICK_FROM_WORLD, next_target_m=None)), "invalid"),  # older world
        (KEYS_.tx("0"), m.encode(_outbox(_estimate(PD), sender="1")), "sender_mismatch"),
        (KEYS_.rx("9"), m.encode(m.Inbox(step=1, sender="channel", phase="route_down")), "unknown_robot"),
        (KEYS_.tx("0"), m.encode(_outbox(_estimate(((1.0, 0.0), (0.0, -1.0))))), "invalid"),
        (KEYS_.tx("0"), m.encode(_outbox(_estimate(((1.0, 0.2), (0.3, 1.0))))), "invalid"),
        (KEYS_.tx("0"), m.encode(_outbox(_estimate(PD, step=2))), "step_mismatch"),
        (KEYS_.tx("0"), m.encode(_outbox(_estimate(PD, robot=1))), "sender_mismatch"),
        (
            KEYS_.rx("1"),
            m.encode(m.Inbox(step=1, sender="channel", phase="route_down", packets=(m.Addressed(peer="5", msg=B),))),
            "unknown_robot",
        ),
        (
            KEYS_.report(1),
            m.encode(m.RobotReport(step=1, sender="1", robot=2, position_m=P, controlled=True, neighbours=())),
            "sender_mismatch",
        ),
        (
            KEYS_.estimate,
            m.encode(m.Estimate(step=1, sender="base", estimate_m=P, covariance_m2=PD, connected=(0, 6))),
            "unknown_robot",
        ),
    ],
)  # fmt: skip
def test_every_rejection_rule_holds_at_the_edge(key: str, payload: bytes, reason: str) -> None:
    """Garbage, oversize, the wrong type, a forged sender (of the message or of a packet), a robot out of range (in
    the key, a packet's peer, the connected set), a packet of another step, an information matrix that is not
    symmetric positive definite: each is rejected for its own reason, whichever shortcut the check takes."""
    with pytest.raises(m.RejectedMessage) as caught:
        KEYS_.accept(key, payload, 4)
    assert caught.value.reason == reason


def test_the_verdict_on_a_key_depends_on_the_swarm_it_is_checked_for() -> None:
    """What is worked out once per key does not carry one swarm's size or name into another's check."""
    inbox = m.encode(m.Inbox(step=1, sender="channel", phase="route_down"))
    other = Keys("other")
    with pytest.raises(m.RejectedMessage):
        KEYS_.accept(KEYS_.rx("5"), inbox, 4)
    assert KEYS_.accept(KEYS_.rx("5"), inbox, 6) == m.decode(inbox, m.Inbox)
    with pytest.raises(m.RejectedMessage) as caught:
        other.accept(KEYS_.rx("5"), inbox, 6)  # a key of another swarm is no key of this one
    assert caught.value.reason == "unknown_key"
    assert other.accept(other.rx("5"), inbox, 6) == m.decode(inbox, m.Inbox)
