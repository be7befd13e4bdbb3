"""When the recorder may close its file: only once every stopped node's published messages are all in.

A liveliness token is withdrawn at control priority and can overtake a node's last data messages, so the recorder
must not take "token gone" or even "stopped" as "everything arrived". These drive the recorder's bookkeeping with
the messages it would receive, in the order that once lost data, without a Zenoh session.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import msgspec

from commnav_swarm.nodes.common import NodeOptions
from commnav_swarm.nodes.recorder_node import LEFT_GRACE_S, RecorderNode
from commnav_swarm.nodes.runtime import RawSample
from commnav_swarm.protocol.keys import Keys
from commnav_swarm.protocol.messages import NodeEvent, Relay, Relayed, RobotReport, Tick, encode
from commnav_swarm.protocol.names import SENSE
from commnav_swarm.protocol.packets import outbox
from commnav_swarm.recording.mcap_log import McapLog

KEYS = Keys()


def event(sender: str, name: str, detail: str = "", step: int = 0) -> bytes:
    return encode(NodeEvent(step=step, sender=sender, event=name, node=sender, detail=detail))


def tick(step: int) -> bytes:
    return encode(
        Tick(
            step=step,
            sender="world",
            t_s=0.1 * step,
            target_m=(0.0, 0.0),
            robots=(),
            positions_m=(),
            next_target_m=(0.0, 0.0),
        )
    )


def recorder(tmp_path: Path) -> tuple[RecorderNode, McapLog]:
    node = RecorderNode(NodeOptions(scenario="fig3", record=tmp_path / "run.mcap"))
    return node, McapLog(tmp_path / "run.mcap", KEYS, node.env)


def test_waits_for_messages_a_stopped_node_reported_but_that_are_still_on_the_way(tmp_path: Path) -> None:
    node, log = recorder(tmp_path)
    node.on_token("world", True)
    node.record(log, KEYS.tick, tick(0))
    node.record(log, KEYS.event("world"), event("world", "run_complete", step=1))
    node.on_token("world", False)  # the token overtook the world's last tick and its stop report
    assert not node.finished(log)
    node.record(log, KEYS.event("world"), event("world", "stopped", json.dumps({"published": 4})))
    assert not node.finished(log)  # three of four messages are in
    assert node.missing(log) == {"world": 1}
    node.record(log, KEYS.tick, tick(1))
    assert node.finished(log)
    assert node.missing(log) == {}
    log.close()


def test_a_node_that_vanished_without_a_stop_report_is_not_waited_for_long(tmp_path: Path) -> None:
    node, log = recorder(tmp_path)
    for name in ("world", "3"):
        node.on_token(name, True)
    node.record(log, KEYS.event("world"), event("world", "run_complete", step=1))
    node.record(log, KEYS.event("world"), event("world", "stopped", json.dumps({"published": 2})))
    node.on_token("world", False)
    assert node.waiting_for(log) == {"3"}  # robot 3 is still alive
    node.on_token("3", False)  # killed: no stop report will come
    assert node.waiting_for(log) == {"3"}  # its report may still trail the token for a moment
    assert node.waiting_for(log, now=time.monotonic() + LEFT_GRACE_S) == set()
    log.close()


def test_a_stale_message_is_filed_as_rejected_but_still_counts_as_arrived(tmp_path: Path) -> None:
    node, log = recorder(tmp_path)
    for name in ("world", "1"):
        node.on_token(name, True)
    for k in range(20):
        node.record(log, KEYS.tick, tick(k))
    late = RobotReport(step=2, sender="1", robot=1, position_m=(1.0, 2.0), controlled=False, neighbours=())
    node.record(log, KEYS.report(1), encode(late))  # a robot that was paused catches up with an old step
    assert log.rejected["unexpected_step"] == 1
    node.record(log, KEYS.event("world"), event("world", "run_complete", step=20))
    node.record(log, KEYS.event("1"), event("1", "stopped", json.dumps({"published": 2})))
    node.record(log, KEYS.event("world"), event("world", "stopped", json.dumps({"published": 22})))
    assert node.missing(log) == {}
    assert node.finished(log)  # the world's token is still up, but everything it sent is in
    log.close()


def test_garbage_from_a_stranger_does_not_end_the_recording(tmp_path: Path) -> None:
    node, log = recorder(tmp_path)
    node.on_token("world", True)
    node.record(log, KEYS.event("world"), b"{not json")
    node.record(log, KEYS.event("world"), event("base", "run_complete", step=1))  # forged: wrong sender for key
    assert not node.finished(log)
    assert log.received_from["world"] == 0
    log.close()


def test_a_relayed_outbox_of_the_step_ahead_waits_for_its_tick_instead_of_being_rejected(tmp_path: Path) -> None:
    """A robot sends its outbox of step k+1 during step k (its sense row runs ahead), so the proxy's relay of step k
    carries it; a recorder one tick behind the proxy (real time, a swarm waking at once) unpacks that relay while
    its last tick is k−1. The outbox must be written once tick k is in, not filed as an unexpected step."""
    node, log = recorder(tmp_path)
    node.on_token("world", True)
    for k in (0, 1):
        node.order(log, RawSample(KEYS.tick, tick(k), None))
    ahead = outbox(3, "0", SENSE, [])
    relay = Relay(step=2, sender="channel", items=(Relayed(key="tx/0", json=msgspec.Raw(encode(ahead))),))
    node.order(log, RawSample(KEYS.prefix + "/log/channel", encode(relay), None))
    node.order(log, RawSample(KEYS.tick, tick(2), None))
    node.order(log, None)  # the end of the recording: everything held is written
    assert dict(log.rejected) == {}
    assert log.counts["/tx/0"] == 1
    log.close()
