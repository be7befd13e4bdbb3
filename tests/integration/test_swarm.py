"""The swarm as real processes over loopback Zenoh: determinism, recording, faults, clocks, interoperability."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import time
from collections import Counter
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader

from commnav_swarm.protocol import messages
from commnav_swarm.protocol.events import EventKind, RobotLost, Stopped, Timing
from commnav_swarm.recording.mcap_log import TYPES_BY_SCHEMA, info
from tests.integration.swarm import LiveSwarm, alive, commnav, summary_of, wait_until
from tests.test_recording_validity import validate_every_message

README = Path(__file__).resolve().parents[2] / "README.md"


def topic_counts(path: Path) -> Counter[str]:
    return Counter({ch["topic"]: ch["messages"] for ch in info(path)["channels"]})


def packet_kinds(path: Path) -> Counter[tuple[str, str]]:
    """Packets by envelope direction (/tx, /rx) and message type, over a whole recording."""
    out: Counter[tuple[str, str]] = Counter()
    with open(path, "rb") as f:
        for _schema, channel, msg in make_reader(f).iter_messages():
            head = channel.topic.split("/")[1]
            if head in ("tx", "rx"):
                for packet in json.loads(msg.data)["packets"]:
                    out[("/" + head, packet["msg"]["type"])] += 1
    return out


def events(path: Path) -> list[messages.NodeEvent]:
    out = []
    with open(path, "rb") as f:
        for _schema, channel, msg in make_reader(f).iter_messages():
            if channel.topic.startswith("/event/"):
                out.append(messages.decode(msg.data, messages.NodeEvent))
    return out


@pytest.fixture(scope="module")
def fig3_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict, dict, Path]:
    tmp = tmp_path_factory.mktemp("fig3")
    record = tmp / "fig3.mcap"
    up = commnav("up", "--scenario", "fig3", "--clock", "lockstep", "--steps", "200", "--record", str(record), "--json")
    assert up.returncode == 0, up.stderr[-3000:]
    sim = commnav("sim", "--scenario", "fig3", "--steps", "200", "--json")
    return summary_of(up), summary_of(sim), record


def test_lockstep_processes_reproduce_the_simulator_fig3(fig3_run) -> None:
    up, sim, _ = fig3_run
    assert up["history_sha256"] == sim["history_sha256"]
    assert {k: v for k, v in up.items() if k != "mcap"} == sim


def test_lockstep_processes_reproduce_the_simulator_fig8_with_drops(tmp_path: Path) -> None:
    up = commnav("up", "--scenario", "fig8", "--steps", "200", "--record", str(tmp_path / "fig8.mcap"), "--json")
    assert up.returncode == 0, up.stderr[-3000:]
    sim = summary_of(commnav("sim", "--scenario", "fig8", "--steps", "200", "--json"))
    result = summary_of(up)
    assert result["history_sha256"] == sim["history_sha256"]
    assert result["packets"]["delivered"] < result["packets"]["sent"]  # the channel really dropped packets
    # the margin comes from the recording's positions through the same history as the simulator's
    assert result["uplink_margin_db"] == sim["uplink_margin_db"]
    assert len(result["uplink_margin_db"]["median"]) == 4 and None not in result["uplink_margin_db"]["p5"]
    kinds = packet_kinds(tmp_path / "fig8.mcap")
    assert kinds[("/tx", "LocalEstimate")] == kinds[("/tx", "Beacon")] == 200 * 4
    assert kinds[("/rx", "Beacon")] < 200 * 4 * 3  # some beacons were dropped on robot–robot links


def test_lockstep_processes_reproduce_the_simulator_with_nlos_k(tmp_path: Path) -> None:
    """channel.nlos_k reaches the channel proxy as it reaches the simulator: robot 0 settles behind a (nearly
    transparent) obstacle, whose shadow nlos_k makes Rayleigh, and both give the same history — not the default's."""
    sets = ["--set", "obstacles[0].center_m=[-12.5,-6.5]", "--set", "obstacles[0].attenuation_db=0.5"]
    nlos = [*sets, "--set", "channel.nlos_k=0"]
    common = ("--scenario", "fig4", "--steps", "120", "--json")
    up = commnav("up", *common, "--clock", "lockstep", "--record", str(tmp_path / "nlos.mcap"), *nlos)
    assert up.returncode == 0, up.stderr[-3000:]
    sim = summary_of(commnav("sim", *common, *nlos))
    assert summary_of(up)["history_sha256"] == sim["history_sha256"]
    assert sim["history_sha256"] != summary_of(commnav("sim", *common, *sets))["history_sha256"]


def test_the_recording_holds_every_message_with_a_schema(fig3_run) -> None:
    up, _, record = fig3_run
    counts = topic_counts(record)
    kinds = packet_kinds(record)
    steps, n = up["steps"], up["robots"]
    assert counts["/tick"] == steps and counts["/estimate"] == steps
    assert counts["/links"] == 2 * steps  # one decision batch per routing phase
    assert kinds[("/tx", "Measurement")] == steps * n
    assert sum(v for t, v in counts.items() if re.fullmatch(r"/report/\d+", t)) == steps * n
    assert kinds[("/tx", "Control")] == kinds[("/rx", "Measurement")]  # a control per measurement that got through
    decisions = 0
    with open(record, "rb") as f:
        for _schema, _channel, msg in make_reader(f).iter_messages(topics=["/links"]):
            decisions += len(json.loads(msg.data)["decisions"])
    assert decisions == up["packets"]["sent"] == kinds[("/tx", "Measurement")] + kinds[("/tx", "Control")]
    assert counts["/scene"] == steps + 1  # the static scene, then one per step
    with open(record, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        for channel in summary.channels.values():
            schema = summary.schemas[channel.schema_id]
            assert schema.encoding == "jsonschema" and channel.message_encoding == "json" and schema.data
        read = sum(1 for _ in reader.iter_messages())
    assert read == summary.statistics.message_count == sum(counts.values())
    meta = info(record)["metadata"]["commnav"]
    assert meta["seed"] == str(up["seed"]) and meta["software_version"]


def test_every_message_of_a_swarm_recording_validates_against_its_schema(fig3_run) -> None:
    _, _, record = fig3_run
    assert validate_every_message(record) == info(record)["messages"]


def recorded_by_sender(record: Path) -> Counter[str]:
    """How many messages of each sender the recording holds."""
    per_sender: Counter[str] = Counter()
    with open(record, "rb") as f:
        for schema, _channel, msg in make_reader(f).iter_messages():
            if schema.name in TYPES_BY_SCHEMA:
                per_sender[json.loads(msg.data)["sender"]] += 1
    return per_sender


def test_recorder_drops_nothing(fig3_run) -> None:
    """Every node says how many messages it published; the recording holds exactly that many from each."""
    _, _, record = fig3_run
    per_sender = recorded_by_sender(record)
    stopped = {e.sender: e.detail_as(Stopped) for e in events(record) if e.event == EventKind.STOPPED}
    assert set(stopped) >= {"world", "channel", "base", "0", "1", "2", "3"}
    for sender, report in stopped.items():
        assert report is not None and per_sender[sender] == report.published, sender


def test_a_robot_wakes_once_per_step(fig3_run) -> None:
    """A robot acts on its inbox and senses the next step in the same wake-up, draining the tick that came before
    the inbox instead of blocking on it: over a 200-step lockstep run each robot's main thread blocked about once
    per step (a few more while the swarm came up and the run ended), not twice."""
    _, _, record = fig3_run
    stopped = {e.sender: e.detail_as(Stopped) for e in events(record) if e.event == EventKind.STOPPED}
    robots = {sender: report for sender, report in stopped.items() if sender.isdigit()}
    assert sorted(robots) == ["0", "1", "2", "3"]
    for sender, report in robots.items():
        assert report is not None and report.received > 2 * 200, sender  # every tick and inbox came
        assert report.waits < 1.5 * 200, f"robot {sender} blocked {report.waits} times in 200 steps"


def test_32_robots_in_lockstep_reproduce_the_simulator_with_a_complete_recording(tmp_path: Path) -> None:
    """At N = 32 (relayed outboxes, inboxes and reports; 36 processes), the same digest and summary as in process,
    and the recording holds every message each node says it published, on its own channel."""
    record = tmp_path / "n32.mcap"
    args = ("--scenario", "fig3", "--robots", "32", "--steps", "30")
    up = commnav("up", *args, "--record", str(record), "--json")
    assert up.returncode == 0, up.stderr[-3000:]
    sim = summary_of(commnav("sim", *args, "--json"))
    assert {k: v for k, v in summary_of(up).items() if k != "mcap"} == sim
    counts = topic_counts(record)
    assert all(counts[f"/{family}/{j}"] == 30 for family in ("tx", "rx", "report") for j in range(32))
    per_sender = recorded_by_sender(record)
    stopped = {e.sender: e.detail_as(Stopped) for e in events(record) if e.event == EventKind.STOPPED}
    assert set(stopped) >= {"world", "channel", "base", *map(str, range(32))}
    assert {s: per_sender[s] for s in stopped} == {s: r.published for s, r in stopped.items() if r is not None}
    assert validate_every_message(record) == info(record)["messages"]


def test_kill_9_robot_mid_run(tmp_path: Path) -> None:
    swarm = LiveSwarm(tmp_path, "--steps", "300", "--phase-timeout", "5")
    try:
        swarm.wait_for_step(40)
        victim = swarm.children()["2"]
        os.kill(victim, signal.SIGKILL)
        code, summary, stderr = swarm.finish()
    finally:
        swarm.close()
    assert code == 3, stderr[-2000:]
    assert "robot 2 was killed by SIGKILL" in stderr
    assert summary is not None and summary["steps"] == 300 and summary["lost_robots"] == [2]
    lost = [e for e in events(swarm.record) if e.event == EventKind.ROBOT_LOST]
    assert [e.node for e in lost] == ["2"] and 40 <= lost[0].step < 300
    assert summary["final"]["positions_m"][2] == [None, None]
    # Connected over the whole run: the steps after its death count as not connected; and over its live steps.
    whole, alive_only = summary["connected_fraction"][2], summary["connected_fraction_alive"][2]
    assert whole <= (lost[0].step + 1) / 300 < 1.0  # its last report may be of the step its loss was noticed
    assert whole == pytest.approx(alive_only * lost[0].step / 300, abs=2 / 300)


def test_a_killed_robot_restarted_without_id_claims_its_id_and_rejoins(tmp_path: Path) -> None:
    """SIGKILL robot 2, start a robot with the same options but no ``--id``: it claims the id that became free, the
    world readmits it where it last knew it, and the run completes with the loss and the return recorded."""
    swarm = LiveSwarm(tmp_path, "--steps", "300", "--phase-timeout", "5")
    try:
        swarm.wait_for_step(40)
        victim = swarm.children()["2"]
        argv = [a.decode() for a in Path(f"/proc/{victim}/cmdline").read_bytes().split(b"\0") if a]
        at = argv.index("--id")
        os.kill(victim, signal.SIGKILL)
        with open(tmp_path / "restarted.log", "wb") as log:
            restarted = subprocess.Popen([*argv[:at], *argv[at + 2 :]], stdout=log, stderr=subprocess.STDOUT)
        code, summary, stderr = swarm.finish()
        assert restarted.wait(timeout=60) == 0
    finally:
        swarm.close()
    assert code == 3, stderr[-2000:]  # the supervisor still reports the child it lost
    assert summary is not None and summary["steps"] == 300 and summary["lost_robots"] == [2]
    world = [e for e in events(swarm.record) if e.sender == "world" and e.node == "2"]
    assert [e.event for e in world] == [EventKind.ROBOT_LOST, EventKind.ROBOT_REJOINED]
    assert 40 <= world[0].step < world[1].step < 300
    assert summary["final"]["positions_m"][2] != [None, None]  # it moved again until the end
    assert "robot id 2 claimed" in (swarm.record.with_suffix(".logs") / "world.log").read_text()


def test_sigint_stops_every_child_and_leaves_a_complete_file(tmp_path: Path) -> None:
    swarm = LiveSwarm(tmp_path, "--steps", "100000")
    try:
        swarm.wait_for_step(30)
        children = swarm.children()
        assert len(children) == 8  # recorder, channel, base, world and four robots
        swarm.proc.send_signal(signal.SIGINT)
        t0 = time.monotonic()
        wait_until(lambda: not any(alive(pid) for pid in children.values()), 5.0, "every child to exit")
        elapsed = time.monotonic() - t0
        code, summary, _ = swarm.finish(timeout_s=30)
    finally:
        swarm.close()
    assert code == 130 and elapsed < 5.0
    # The summary covers the last complete step: every robot has a final position, and it says how far it got.
    assert summary is not None and 30 <= summary["steps"] < summary["steps_planned"] == 100000
    assert all(p[0] is not None for p in summary["final"]["positions_m"]) and summary["lost_robots"] == []
    with open(swarm.record, "rb") as f:
        reader = make_reader(f)
        assert reader.get_summary() is not None  # index and footer were written
        ticks = sum(1 for _ in reader.iter_messages(topics=["/tick"]))
    assert ticks >= 30


def test_a_dead_base_ends_the_run_with_its_name_and_a_readable_file(tmp_path: Path) -> None:
    swarm = LiveSwarm(tmp_path, "--steps", "100000")
    try:
        swarm.wait_for_step(40)
        children = swarm.children()
        os.kill(children["base"], signal.SIGKILL)
        code, _, stderr = swarm.finish(timeout_s=60)
    finally:
        swarm.close()
    assert code == 1 and "base was killed by SIGKILL" in stderr  # says which node and why
    assert not any(alive(pid) for pid in children.values())  # the rest of the swarm was stopped, not left behind
    with open(swarm.record, "rb") as f:
        reader = make_reader(f)
        assert reader.get_summary() is not None  # the recorder was stopped cleanly: index and footer written
        assert sum(1 for _ in reader.iter_messages(topics=["/tick"])) >= 40


def test_sigkill_recorder_then_recover(tmp_path: Path) -> None:
    swarm = LiveSwarm(tmp_path, "--steps", "100000")
    try:
        swarm.wait_for_step(300)  # the recorder ends a chunk every 0.5 s of wall time: up to ~100 steps behind
        os.kill(swarm.children()["recorder"], signal.SIGKILL)
        code, _, stderr = swarm.finish(timeout_s=60)
    finally:
        swarm.close()
    assert code == 1 and "recorder was killed by SIGKILL" in stderr
    assert f"commnav log recover {swarm.record}" in stderr  # says how to rescue the file
    before = swarm.record.read_bytes()
    same = commnav("log", "recover", str(swarm.record), str(swarm.record))
    assert same.returncode == 2 and "Traceback" not in same.stderr and swarm.record.read_bytes() == before
    with open(swarm.record, "rb") as f, pytest.raises(Exception):  # noqa: B017 - any reader error will do
        make_reader(f).get_summary()
    complete = 0  # messages in the chunks a streaming read can fully decode
    with open(swarm.record, "rb") as f:
        try:
            for record in StreamReader(f).records:
                complete += type(record).__name__ == "Message"
        except Exception:
            pass
    out = tmp_path / "recovered.mcap"
    rec = commnav("log", "recover", str(swarm.record), str(out))
    assert rec.returncode == 0, rec.stderr
    with open(out, "rb") as f:
        reader = make_reader(f)
        assert reader.get_summary().statistics.message_count == complete
        assert sum(1 for _ in reader.iter_messages()) == complete > 0
    assert commnav("log", "info", str(out)).returncode == 0
    report = commnav("report", str(out), "--out", str(tmp_path / "report"))
    assert report.returncode == 0, report.stderr
    recovered = json.loads((tmp_path / "report" / "summary.json").read_text())
    assert recovered["steps"] >= 100 and all(p[0] is not None for p in recovered["final"]["positions_m"])


def test_realtime_lateness_is_recorded_and_told_apart_from_channel_drops(tmp_path: Path) -> None:
    """20 Hz for 5 s; robot 2 frozen for 0.5 s misses its deadlines and sends no uplink for ~10 steps. The world
    records how late it was; the summary counts its uplinks as missed (the emulator's lateness), not as packets the
    channel dropped; and ``commnav up`` warns that the machine did not keep time (10 of 400 uplinks is over 1 %)."""
    swarm = LiveSwarm(tmp_path, "--clock", "realtime", "--rate", "20", "--steps", "100")
    try:
        swarm.wait_for_step(30)
        t0 = time.monotonic()
        victim = swarm.children()["2"]
        os.kill(victim, signal.SIGSTOP)
        time.sleep(0.5)  # the fault itself: ten periods without the robot
        os.kill(victim, signal.SIGCONT)
        code, summary, stderr = swarm.finish()
    finally:
        swarm.close()
    assert code == 0 and summary is not None, stderr[-3000:]
    assert summary["steps"] == 100 and time.monotonic() - t0 >= 3.0  # wall-clock pacing: 70 steps at 20 Hz left
    timing = [t for e in events(swarm.record) if (t := e.detail_as(Timing)) is not None]
    assert len(timing) == 100
    late = [x for t in timing for x in t.late_reports_s]
    assert any(t.reports_missing for t in timing) and late and min(late) > 0  # its reports came after the deadline
    assert sum(t.reports_on_time for t in timing) > 0.9 * 4 * 100
    assert 0 < summary["late_fraction"] < 0.2  # the frozen robot's late envelopes, among all of the run's
    uplinks, missed = summary["uplinks"], summary["missed_uplinks"]
    assert uplinks["due"] == 4 * 100
    assert missed[2] >= 8  # the frozen robot's ten periods (the others may miss some on a busy machine)
    assert uplinks["missed"] == sum(missed) and uplinks["missed_fraction"] == uplinks["missed"] / uplinks["due"]
    assert uplinks["due"] == uplinks["delivered"] + uplinks["dropped"] + uplinks["missed"]
    # a robot sends step k+1's outbox when it acts in step k, before tick k+1: the proxy routed them on that tick
    assert uplinks["delivered"] + uplinks["dropped"] > 0.9 * uplinks["due"]
    dropped = summary["packets"]["sent"] - summary["packets"]["delivered"]
    assert uplinks["dropped"] <= dropped  # the channel's drops are decisions; a missed uplink is none
    assert summary["late_envelopes"] > 0  # its queued envelopes, once it woke
    warnings = [line for line in stderr.splitlines() if line.startswith("commnav: warning: ")]
    assert len(warnings) == 1, stderr[-3000:]
    assert "the machine cannot keep 4 robots at 20 Hz; lower --rate or use --clock lockstep" in warnings[0]
    assert f"uplinks never sent in time {uplinks['missed']} of {uplinks['due']}" in warnings[0]


def test_a_realtime_robot_wakes_once_per_step(tmp_path: Path) -> None:
    """Real time, decentralized (a robot's inbox is one message per routed beacon, several per step): each robot
    sleeps until its act deadline and drains what came — the tick and every inbox — instead of waking on each, so
    over 60 steps at 20 Hz its main thread blocked about once per step; the base, which sleeps until its fusion
    deadline, and the world, which sleeps until the end of each step, too. Nothing is lost by not waking: the
    robots' uplinks of nearly every step were sent in time."""
    steps = 60
    record = tmp_path / "rt.mcap"
    up = commnav(
        "up", "--scenario", "fig3", "--mode", "decentralized", "--clock", "realtime", "--rate", "20",
        "--steps", str(steps), "--record", str(record), "--json",
    )  # fmt: skip
    assert up.returncode == 0, up.stderr[-3000:]
    summary = summary_of(up)
    stopped = {e.sender: e.detail_as(Stopped) for e in events(record) if e.event == EventKind.STOPPED}
    robots = {sender: report for sender, report in stopped.items() if sender.isdigit()}
    assert sorted(robots) == ["0", "1", "2", "3"]
    for sender, report in robots.items():
        assert report is not None and report.received > 2 * steps, sender  # every tick and several inboxes came
        assert report.waits < 1.5 * steps, f"robot {sender} blocked {report.waits} times in {steps} steps"
    for node in ("base", "world"):
        report = stopped[node]
        assert report is not None and report.waits < 2.5 * steps, f"{node} blocked {report.waits} times"
    assert summary["uplinks"]["missed"] <= 0.1 * summary["uplinks"]["due"]


def test_a_frozen_robot_is_dropped_and_only_it(tmp_path: Path) -> None:
    """A robot that stops answering but keeps its liveliness token (SIGSTOP) is dropped after the bounded wait;
    the staggered waits keep every other robot in the swarm."""
    swarm = LiveSwarm(tmp_path, "--steps", "120", "--phase-timeout", "0.5")
    try:
        swarm.wait_for_step(20)
        victim = swarm.children()["1"]
        os.kill(victim, signal.SIGSTOP)
        wait_until(
            lambda: any(e.event == EventKind.ROBOT_LOST for e in swarm.world_events), 60, "the frozen robot's loss"
        )
        os.kill(victim, signal.SIGCONT)  # it wakes up outside the roster and leaves
        code, summary, stderr = swarm.finish()
    finally:
        swarm.close()
    assert code == 3, stderr[-3000:]
    assert summary["steps"] == 120 and summary["lost_robots"] == [1]
    lost = [e for e in events(swarm.record) if e.event == EventKind.ROBOT_LOST]
    reason = lost[0].detail_as(RobotLost)
    assert [e.node for e in lost] == ["1"] and reason is not None and "no report" in reason.reason


def test_an_independent_client_decodes_the_documented_keys(tmp_path: Path) -> None:
    """A plain Zenoh client subscribes to the keys of the README's table and decodes them with the types named there."""
    table = re.findall(r"^\| `([^`]+)` \| (\w+) \|", README.read_text(), flags=re.M)
    documented = {key: getattr(messages, kind) for key, kind in table if hasattr(messages, kind)}
    assert {"tick", "estimate", "links", "report/<robot>", "tx/<src>", "rx/<dst>"} <= documented.keys()
    import zenoh

    swarm = LiveSwarm(tmp_path, "--steps", "60")
    seen: Counter[str] = Counter()
    errors: list[str] = []
    try:
        session = zenoh.open(
            zenoh.Config.from_json5(
                json.dumps(
                    {
                        "mode": "client",
                        "connect": {"endpoints": [swarm.endpoint]},
                        "scouting": {"multicast": {"enabled": False}},
                    }
                )
            )
        )
        subs = []
        for key, kind in documented.items():
            expr = "commnav/default/" + re.sub(r"<[^>]+>", "*", key)

            def on_sample(sample, key=key, kind=kind):
                try:
                    messages.decode(sample.payload.to_bytes(), kind)
                    seen[key] += 1
                except messages.RejectedMessage as exc:  # must not happen: collected and asserted below
                    errors.append(f"{key}: {exc}")

            subs.append(session.declare_subscriber(expr, on_sample))
        code, _, stderr = swarm.finish()
        session.close()
    finally:
        swarm.close()
    assert code == 0, stderr[-2000:]
    assert all(seen[key] > 0 for key in ("tick", "estimate", "links", "report/<robot>", "tx/<src>", "rx/<dst>"))
    assert errors == []
