"""Garbage on the bus: every node survives, the run's result is unchanged, every reject is counted (property-based)."""

from __future__ import annotations

import functools
import json
from collections import Counter
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader

from commnav_swarm import messages as m
from tests.integration.swarm import LiveSwarm, commnav, summary_of

PREFIX = "commnav/default/"
# Every key some node subscribes to (and a few the scheme does not know).
KEYS = [
    "tick",
    "estimate",
    "tx/0/base/meas",
    "tx/1/all/beacon",
    "tx/2/base/info",
    "tx/base/3/ctrl",
    "rx/base/0/meas",
    "rx/base/1/info",
    "rx/2/base/ctrl",
    "rx/3/0/beacon",
    "done/0",
    "done/base",
    "done/channel",
    "report/1",
    "event/world",
    "link/0/base",
    "tx/9/base/meas",
    "rx/base/7/meas",
    "report/12",
    "nonsense/key",
]
FAR = 10**9


def valid_samples() -> list[m.Message]:
    """One valid message of every type (as the wrong type for most keys, or with an impossible step or robot)."""
    p = (1.0, 2.0)
    return [
        m.Tick(step=FAR, sender="world", t_s=0.0, target_m=p, robots=(0,), positions_m=(p,)),
        m.Measurement(step=FAR, sender="0", robot=0, position_m=p, z_m=p),
        m.Measurement(step=1, sender="0", robot=7, position_m=p, z_m=p),
        m.LocalEstimate(step=FAR, sender="2", robot=2, position_m=p, y=p, Y=((1.0, 0.0), (0.0, 1.0))),
        m.Control(step=FAR, sender="base", robot=3, u_m=p),
        m.Beacon(step=FAR, sender="1", robot=1, position_m=p, radius_m=2.0),
        m.LinkDecision(
            step=FAR,
            sender="channel",
            src="0",
            dst="base",
            kind="meas",
            mean_snr_db=1.0,
            snr_db=1.0,
            threshold_db=10.0,
            delivered=True,
        ),
        m.Estimate(step=FAR, sender="base", estimate_m=p, covariance_m2=((1.0, 0.0), (0.0, 1.0)), connected=(0,)),
        m.RobotReport(step=FAR, sender="1", robot=1, position_m=p, controlled=True, neighbours=()),
        m.PhaseDone(step=FAR, sender="channel", phase="route_up", delivered={"base": 4}),
        m.Measurement(step=3, sender="base", robot=0, position_m=p, z_m=p),  # forged sender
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


@settings(max_examples=3, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture], derandomize=True)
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
                if event.event == "stopped":
                    rejected.update(json.loads(event.detail)["rejected"])
    assert ticks == steps  # garbage never landed on a valid channel
    assert recorded_rejects == len(items)  # the recorder filed every item as rejected
    subscribed = [k for k, _ in items if not k.startswith(("estimate", "link/", "nonsense/", "report/12"))]
    assert sum(rejected.values()) >= len(subscribed)  # and the nodes that listen counted them
