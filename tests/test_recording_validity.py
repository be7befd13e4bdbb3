"""Recordings a standard tool accepts: every message validates against its channel's declared JSON Schema, one clock
stamps everything, and a history read from a cut-off stream ends on its last complete step."""

from __future__ import annotations

import json
from pathlib import Path

import jsonschema
import msgspec
import pytest
from mcap.reader import make_reader

from commnav_swarm.history import HistoryBuilder, summary
from commnav_swarm.protocol.keys import Keys
from commnav_swarm.protocol.messages import Message, NodeEvent, Tick, decode, encode
from commnav_swarm.recording import report
from commnav_swarm.recording.mcap_log import REJECTED_TOPIC, TYPES_BY_SCHEMA, McapLog, info
from tests.conftest import prepared
from tests.integration.swarm import commnav


def validate_every_message(path: Path) -> int:
    """Validate each message against its channel's schema, with the validator of the dialect the schema declares;
    return how many were checked. Fails on the first invalid message or undeclared dialect."""
    validators: dict[int, jsonschema.protocols.Validator] = {}
    checked = 0
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            assert schema is not None and schema.encoding == "jsonschema", channel.topic
            if schema.id not in validators:
                doc = json.loads(schema.data)
                assert "$schema" in doc, f"{schema.name} declares no dialect"
                cls = jsonschema.validators.validator_for(doc, default=None)
                assert cls is not None, f"{schema.name}: unknown dialect {doc['$schema']}"
                cls.check_schema(doc)
                validators[schema.id] = cls(doc)
            errors = list(validators[schema.id].iter_errors(json.loads(message.data)))
            assert not errors, f"{channel.topic}: {errors[0].message}"
            checked += 1
    return checked


@pytest.mark.parametrize("scenario", ["fig3", "fig8"])
def test_every_message_of_a_sim_recording_validates(tmp_path: Path, scenario: str) -> None:
    path = tmp_path / "run.mcap"
    proc = commnav("sim", "--scenario", scenario, "--steps", "25", "--record", str(path))
    assert proc.returncode == 0, proc.stderr
    assert validate_every_message(path) == info(path)["messages"] > 25 * 8


def test_a_draft_07_validator_is_never_needed_to_guess(tmp_path: Path) -> None:
    """The failure seen before: 2-vectors use 2020-12's prefixItems/items:false, which draft-07 rejects."""
    path = tmp_path / "run.mcap"
    assert commnav("sim", "--steps", "3", "--record", str(path)).returncode == 0
    with open(path, "rb") as f:
        summary_ = make_reader(f).get_summary()
    dialects = {json.loads(s.data).get("$schema") for s in summary_.schemas.values()}
    assert dialects == {"https://json-schema.org/draft/2020-12/schema"}


def test_one_clock_even_for_rejected_input(tmp_path: Path) -> None:
    """Garbage arriving between ticks is stamped with the run time of the recording's step, not the wall clock."""
    scn, env = prepared("fig3")
    keys = Keys()
    path = tmp_path / "attacked.mcap"
    log = McapLog(path, keys, env)
    steps = 12
    for k in range(steps):
        tick = Tick(
            step=k,
            sender="world",
            t_s=k * scn.dt_s,
            target_m=(0.0, 0.0),
            robots=(),
            positions_m=(),
            next_target_m=(0.0, 0.0),
        )
        assert log.write(keys.tick, encode(tick), publish_ns=1_700_000_000_000_000_000 + k)
        assert not log.write(keys.tick, b"\xff garbage", publish_ns=1_800_000_000_000_000_000)
    log.close()
    data = info(path)
    assert data["duration_s"] == pytest.approx((steps - 1) * scn.dt_s)
    with open(path, "rb") as f:
        stamps = [
            (m.log_time, m.publish_time)
            for _s, ch, m in make_reader(f).iter_messages(log_time_order=False)
            if ch.topic == REJECTED_TOPIC
        ]
    assert len(stamps) == steps
    assert all(log_ns == pub_ns <= (steps - 1) * round(scn.dt_s * 1e9) for log_ns, pub_ns in stamps)


def recorded_messages(path: Path) -> list[tuple[str, Message]]:
    out = []
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=True):
            kind = TYPES_BY_SCHEMA.get(schema.name)
            if kind is not None:
                out.append((channel.topic, decode(message.data, kind)))
    return out


def test_a_cut_off_stream_ends_on_its_last_complete_step(tmp_path: Path) -> None:
    """What an interrupted run leaves: the last tick out, one robot's report of that step missing, and no
    ``run_complete`` from the world."""
    path = tmp_path / "run.mcap"
    assert commnav("sim", "--steps", "20", "--record", str(path)).returncode == 0
    _scn, env = prepared("fig3", "steps=20")
    full = HistoryBuilder(env)
    cut = HistoryBuilder(env)
    for topic, msg in recorded_messages(path):
        full.observe(topic, msg)
        if not (topic == "/report/2" and msg.step == 19) and not isinstance(msg, NodeEvent):
            cut.observe(topic, msg)
    complete, partial = summary(full.finish()), summary(cut.finish())
    assert complete.steps == 20 and partial.steps == 19 and partial.steps_planned == 20
    assert all(p[0] is not None for p in partial.final.positions_m)  # no robot shown as lost
    assert all(e is not None for e in partial.final.sweet_spot_error_m)


def test_an_uplink_the_base_did_not_fuse_in_its_step_does_not_count_as_connected(tmp_path: Path) -> None:
    """Real time: an uplink can reach the base after the base fused its step (the channel delivered it, the base
    planned without it). N_b[k] is the base's own list; the connected fraction counts that, not the deliveries."""
    path = tmp_path / "run.mcap"
    assert commnav("sim", "--steps", "4", "--record", str(path)).returncode == 0
    _scn, env = prepared("fig3", "steps=4")
    honest = HistoryBuilder(env)
    for topic, msg in recorded_messages(path):
        if topic == "/estimate" and msg.step == 1:  # the base fused step 1 before robot 0's uplink came
            msg = msgspec.structs.replace(msg, connected=tuple(j for j in msg.connected if j != 0))
        honest.observe(topic, msg)
    h = honest.finish()
    assert h.uplink_delivered()[1, 0]  # the channel did deliver it
    s = summary(h)
    assert s.connected_fraction[0] == pytest.approx(3 / 4) and s.connected_fraction[1:] == [1.0, 1.0, 1.0]
    drawn = report.plot_connectivity(h)  # the report's "fraction connected so far" ends where the summary's is
    assert [ax.lines[0].get_ydata()[-1] for ax in drawn.axes] == pytest.approx(s.connected_fraction_alive)
