"""Node events (commnav_swarm.protocol.events): one table of kinds and detail structs, used by every producer and
reader; details travel as JSON text, and a detail that is not its kind's (free text of an earlier version, garbage)
reads as nothing rather than an error."""

from __future__ import annotations

import ast
import json
from pathlib import Path

import pytest
from mcap.reader import make_reader

import commnav_swarm
from commnav_swarm.protocol import events
from commnav_swarm.protocol.messages import NodeEvent, RejectedMessage, decode, encode
from commnav_swarm.recording.per_step import METRICS_FIELDS, METRICS_TOPIC

PACKAGE = Path(events.__file__).parent

SAMPLES: list[events.Detail] = [
    events.RunComplete(steps=40),
    events.RobotLost(reason="no report for 3 steps"),
    events.RobotMissing(),
    events.RobotRejoined(position_m=(1.5, -2.0)),
    events.ControllerFailed(error="ring.py:12: ZeroDivisionError"),
    events.Stopped(published=7, received=9, relays=1, rejected={"invalid": 2}),
    events.Rejected(reason="invalid", key="commnav/x/tx/1", detail="bad"),
    events.Skipped(missed_steps=2, resume_step=9),
    events.PhaseTimeout(waiting_for="routing route_up"),
    events.Unroutable(packets=3),
    events.Late(step=4, lateness_s=[0.01, 0.2]),
    events.InputAfterPhase(sender="2", step=5, message="Outbox", phase="route_up"),
    events.Timing(step=4, reports_on_time=3, reports_missing=1, late_reports_s=[0.3], tick_lag_s=0.001),
    events.Progress(step=3, t_s=0.3, robots_alive=4, mean_sweet_spot_error_m=1.0, max_sweet_spot_error_m=2.0),
]


def test_every_kind_has_one_detail_struct() -> None:
    assert set(events.DETAILS) == set(events.EventKind)
    assert {type(d) for d in SAMPLES} == set(events.DETAILS.values())


@pytest.mark.parametrize("detail", SAMPLES, ids=lambda d: d.kind.value)
def test_a_detail_goes_over_the_wire_and_reads_back_as_its_struct(detail: events.Detail) -> None:
    e = decode(encode(NodeEvent.of(detail, sender="world", node="1", step=3)), NodeEvent)
    assert e.event == detail.kind and (e.sender, e.node, e.step) == ("world", "1", 3)
    assert isinstance(e.detail, str)  # the recorded schema keeps a string
    assert e.detail_as(type(detail)) == detail
    other = events.Late if not isinstance(detail, events.Late) else events.Timing
    assert e.detail_as(other) is None  # another kind's struct: nothing


def test_an_unknown_kind_is_rejected_at_the_edge() -> None:
    bad = encode(NodeEvent(step=0, sender="1", event="exploded", node="1"))  # type: ignore[arg-type]
    with pytest.raises(RejectedMessage):
        decode(bad, NodeEvent)


def test_free_text_of_an_earlier_version_reads_as_no_detail() -> None:
    """Recordings before the typed details hold a lockstep ``late`` event of plain text (its count in the summary's
    late fraction: tests/test_metrics.py)."""
    text = NodeEvent(step=1, sender="channel", event=events.EventKind.LATE, node="channel", detail="outbox dropped")
    assert text.detail_as(events.Late) is None


def _calls(tree: ast.AST) -> list[ast.Call]:
    return [n for n in ast.walk(tree) if isinstance(n, ast.Call)]


def test_producers_name_no_kind_as_a_string() -> None:
    """Every event the package publishes is built from a detail struct: no ``.event("…", …)`` call with a literal
    kind and no ``NodeEvent(...)`` built by hand outside the message module."""
    offenders = []
    for path in sorted(PACKAGE.rglob("*.py")):
        for call in _calls(ast.parse(path.read_text())):
            f = call.func
            name = f.attr if isinstance(f, ast.Attribute) else f.id if isinstance(f, ast.Name) else ""
            literal = call.args and isinstance(call.args[0], ast.Constant) and isinstance(call.args[0].value, str)
            if (name == "event" and literal) or (name == "NodeEvent" and path.name != "messages.py"):
                offenders.append(f"{path.relative_to(PACKAGE)}:{call.lineno}")
    assert offenders == []


def test_the_per_step_metrics_are_the_progress_detail_with_one_name_per_figure() -> None:
    """The ``/metrics`` record and the recorder's progress event have the same fields; the per-step share of robots
    is not called like the summary's per-robot share of steps."""
    assert tuple(events.Progress.__struct_fields__) == METRICS_FIELDS
    assert "robots_connected_share" in METRICS_FIELDS and "connected_fraction" not in METRICS_FIELDS


def test_a_recorded_metrics_record_holds_the_share_of_robots_connected_in_its_step(tmp_path: Path) -> None:
    rayleigh = {"channel.rician_k_base": 0, "channel.rician_k_robot": 0}  # deep fades: some uplinks drop
    run = commnav_swarm.simulate("fig4", steps=40, overrides=rayleigh, record=tmp_path / "r.mcap")
    with open(tmp_path / "r.mcap", "rb") as f:
        records = [json.loads(m.data) for _, c, m in make_reader(f).iter_messages() if c.topic == METRICS_TOPIC]
    share = {r["step"]: r["robots_connected_share"] for r in records if "robots_connected_share" in r}
    assert len(share) >= 35 and not any("connected_fraction" in r for r in records)
    connected = run.history.connected.sum(axis=1) / run.summary.robots
    assert [share[k] for k in sorted(share)] == pytest.approx([connected[k] for k in sorted(share)])
    assert min(share.values()) < 1.0  # a step where the base missed a robot
