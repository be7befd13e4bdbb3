"""Garbage on the bus: every node survives, the run's result is unchanged, every reject is counted (property-based)."""

from __future__ import annotations

import functools
import json
from collections import Counter
from pathlib import Path

import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader

from commnav_swarm.protocol import keyspace
from commnav_swarm.protocol import messages as m
from commnav_swarm.protocol.events import Stopped
from commnav_swarm.protocol.keys import RECORDER
from commnav_swarm.recording.mcap_log import info
from tests.conftest import prepared
from tests.integration.swarm import LiveSwarm, commnav, summary_of

PREFIX = "commnav/default/"
# Every key some node subscribes to (and a few the scheme does not know).
KEYS = [
    "tick", "estimate", "tx/0", "tx/1", "tx/base", "rx/base", "rx/2", "rx/3", "report/1", "event/world", "links",
    "tx/9", "rx/7", "report/12", "nonsense/key",
]  # fmt: skip
FAR = 10**9


def audited(relative_key: str) -> bool:
    """Does garbage on this key reach the recorder (directly, or relayed by a node that reads the key)?"""
    spec = keyspace.spec_of(relative_key)
    if spec is None:
        return False
    readers = {r.role for r in spec.readers}
    return RECORDER in readers or spec.relayed_by in readers


def valid_samples() -> list[m.Message]:
    """Valid messages of every type: the wrong type for most keys, or with an impossible step, robot or sender."""
    p = (1.0, 2.0)
    meas = m.Measurement(step=FAR, sender="0", robot=0, position_m=p, z_m=p)
    ctrl = m.Control(step=FAR, sender="base", robot=3, u_m=p)
    return [
        m.Tick(step=FAR, sender="world", t_s=0.0, target_m=p, robots=(0,), positions_m=(p,), next_target_m=p),
        meas,
        m.Outbox(step=FAR, sender="0", phase="sense", packets=(m.Addressed(peer="base", msg=meas),)),
        m.Outbox(step=2, sender="1", phase="sense", packets=(m.Addressed(peer="base", msg=meas),)),  # forged packet
        m.Outbox(step=FAR, sender="base", phase="fuse", packets=(m.Addressed(peer="3", msg=ctrl),)),
        m.Outbox(
            step=1,
            sender="0",
            phase="sense",
            packets=(m.Addressed(peer="base", msg=m.Measurement(step=1, sender="0", robot=7, position_m=p, z_m=p)),),
        ),
        m.Inbox(step=FAR, sender="channel", phase="route_up", packets=(m.Addressed(peer="0", msg=meas),)),
        m.Inbox(step=1, sender="0", phase="route_down"),  # an inbox not from the channel
        m.LinkBatch(step=FAR, sender="channel", phase="route_up"),
        m.Estimate(step=FAR, sender="base", estimate_m=p, covariance_m2=((1.0, 0.0), (0.0, 1.0)), connected=(0,)),
        m.RobotReport(step=FAR, sender="1", robot=1, position_m=p, controlled=True, neighbours=()),
        m.RobotReport(step=1, sender="2", robot=1, position_m=p, controlled=True, neighbours=()),  # forged robot
        m.NodeEvent(step=0, sender="7", event="x", node="7"),
    ]


payloads = st.one_of(
    st.binary(max_size=300),
    st.sampled_from(valid_samples()).map(m.encode),
    st.sampled_from(
        [
            b"{}",
            b"[]",
            b"null",
            b'{"type":"Tick"}',
            b'{"type":"Tick","step":-3,"sender":"world"}',
            b"\xff\xfe" * 40,
            b'{"type":"Measurement","step":1e400}',
        ]
    ),
    st.just(b"{" + b" " * (m.MAX_PAYLOAD_BYTES + 10) + b"}"),
    st.dictionaries(st.text(max_size=8), st.integers() | st.text(max_size=8), max_size=5).map(
        lambda d: json.dumps(d).encode()
    ),
)
garbage = st.lists(st.tuples(st.sampled_from(KEYS), payloads), min_size=15, max_size=40)


@functools.lru_cache(maxsize=4)
def reference(scenario: str, steps: int) -> str:
    return summary_of(commnav("sim", "--scenario", scenario, "--steps", str(steps), "--json"))["history_sha256"]


# Each example is a whole swarm of processes: few examples, and no shrinking (a failure prints its full input).
@settings(
    max_examples=3,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
    derandomize=True,
    database=None,
    phases=[Phase.explicit, Phase.generate],
)
@given(scenario=st.sampled_from(["fig3", "fig8"]), items=garbage)
def test_garbage_on_every_key_changes_nothing(tmp_path_factory, scenario: str, items) -> None:
    tmp: Path = tmp_path_factory.mktemp("garbage")
    steps = 150
    swarm = LiveSwarm(tmp, "--scenario", scenario, "--steps", str(steps))
    try:
        swarm.wait_for_step(5)
        for key, payload in items:
            swarm.client.publish_bytes(PREFIX + key, payload)
        code, summary, stderr = swarm.finish()
    finally:
        swarm.close()
    assert code == 0, stderr[-3000:]  # no node died
    assert summary["history_sha256"] == reference(scenario, steps)
    rejected = Counter()
    recorded_rejects = 0
    ticks = 0
    with open(swarm.record, "rb") as f:
        for _schema, channel, msg in make_reader(f).iter_messages():
            if channel.topic == "/_rejected":
                recorded_rejects += 1
            elif channel.topic == "/tick":
                ticks += 1
            elif channel.topic.startswith("/event/"):
                event = m.decode(msg.data, m.NodeEvent)
                if (stopped := event.detail_as(Stopped)) is not None:
                    rejected.update(stopped.rejected)
    assert ticks == steps  # garbage never landed on a valid channel
    dt_s = prepared(scenario)[0].dt_s
    # One clock, garbage included: from tick 0 to the world's run_complete event at step K.
    assert info(swarm.record)["duration_s"] == pytest.approx(steps * dt_s)
    # The recorder filed every item on a key it reads, or that a relaying node reads and hands it (the proxy's
    # outboxes, the world's reports); garbage on an inbox key or outside the scheme reaches only its reader, if any.
    assert recorded_rejects == sum(1 for k, _ in items if audited(k))
    subscribed = [k for k, _ in items if not k.startswith(("estimate", "links", "nonsense/", "tx/9", "rx/7"))]
    assert sum(rejected.values()) >= len(subscribed)  # and the nodes that listen counted them
    # ... and the summary says so, per node and reason
    in_summary = summary["rejected"]
    assert sum(in_summary.pop("recorder").values()) == recorded_rejects
    assert sum(n for reasons in in_summary.values() for n in reasons.values()) == sum(rejected.values())
