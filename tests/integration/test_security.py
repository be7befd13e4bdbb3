"""The security profile on loopback: mutual TLS keeps strangers out, access control keeps robots to their own keys."""

from __future__ import annotations

import json
import subprocess
import time
from pathlib import Path

import pytest
import zenoh
from mcap.reader import make_reader

from commnav_swarm.bus.zenoh_bus import ZenohBus, ZenohOptions
from commnav_swarm.launch.security import make_certs, write_profile
from commnav_swarm.protocol import messages as m
from commnav_swarm.protocol.events import Stopped
from tests.integration.swarm import LiveSwarm, commnav, free_port, summary_of

FORGED = 4242.0  # a value no honest message carries


@pytest.fixture(scope="module")
def pki(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    base = tmp_path_factory.mktemp("pki")
    make_certs(base / "swarm", robots=4)
    make_certs(base / "other", robots=4)  # a second, unrelated CA
    return base / "swarm", base / "other"


def open_client(endpoint: str, tls: dict | None) -> zenoh.Session:
    cfg = {
        "mode": "client",
        "connect": {"endpoints": [endpoint], "timeout_ms": 3000},
        "scouting": {"multicast": {"enabled": False}},
    }
    if tls is not None:
        cfg["transport"] = {"link": {"tls": tls}}
    return zenoh.open(zenoh.Config.from_json5(json.dumps(cfg)))


def test_clients_without_a_certificate_of_the_swarm_ca_are_refused(pki, tmp_path: Path) -> None:
    swarm_ca, other_ca = pki
    endpoint = f"tls/127.0.0.1:{free_port()}"
    files = write_profile(tmp_path, swarm_ca, [endpoint], "default", robots=4)
    router = subprocess.Popen(["commnav", "router", "--zenoh-config", str(files["router"])], stderr=subprocess.DEVNULL)
    try:
        trust = {"root_ca_certificate": str(swarm_ca / "ca.crt")}
        member = None
        deadline = time.monotonic() + 30
        while member is None:  # the robot's own certificate gets in (once the router is up)
            try:
                member = open_client(
                    endpoint,
                    {
                        **trust,
                        "connect_private_key": str(swarm_ca / "robot-0.key"),
                        "connect_certificate": str(swarm_ca / "robot-0.crt"),
                        "enable_mtls": True,
                    },
                )
            except zenoh.ZError:
                assert time.monotonic() < deadline, "the TLS router never accepted a valid client"
        member.close()
        with pytest.raises(zenoh.ZError):  # no client certificate at all
            open_client(endpoint, trust)
        with pytest.raises(zenoh.ZError):  # a certificate signed by another CA
            open_client(
                endpoint,
                {
                    **trust,
                    "connect_private_key": str(other_ca / "robot-0.key"),
                    "connect_certificate": str(other_ca / "robot-0.crt"),
                    "enable_mtls": True,
                },
            )
        with pytest.raises(zenoh.ZError):  # plain TCP to the TLS port
            open_client(endpoint.replace("tls/", "tcp/"), None)
    finally:
        router.terminate()
        router.wait(timeout=30)


def test_a_robot_cannot_speak_for_another_and_secure_runs_match_plain_ones(pki, tmp_path: Path) -> None:
    swarm_ca, _ = pki
    steps = 150
    plain = summary_of(commnav("sim", "--scenario", "fig3", "--steps", str(steps), "--json"))
    swarm = LiveSwarm(
        tmp_path,
        "--secure",
        "--certs",
        str(swarm_ca),
        "--steps",
        str(steps),
        scheme="tls",
        client_config=write_profile(tmp_path / "watcher", swarm_ca, [], "default", 4)["supervisor"],
    )
    attacker_cfg = write_profile(tmp_path / "attacker", swarm_ca, [], "default", 4)["robot-2"]
    try:
        give_up = time.monotonic() + 60
        attacker = ZenohBus.open(
            ZenohOptions(connect=(swarm.endpoint,), config_file=attacker_cfg), lambda: time.monotonic() < give_up
        )
        swarm.wait_for_step(10)
        p = (FORGED, FORGED)
        for step in range(swarm.last_step, swarm.last_step + 5):
            meas = m.Measurement(step=step, sender="1", robot=1, position_m=p, z_m=p)
            attacker.publish(
                "commnav/default/tx/1",
                m.Outbox(step=step, sender="1", phase="sense", packets=(m.Addressed(peer="base", msg=meas),)),
            )
            attacker.publish(
                "commnav/default/report/1",
                m.RobotReport(step=step, sender="1", robot=1, position_m=p, controlled=True, neighbours=()),
            )
            attacker.publish(
                "commnav/default/rx/base",
                m.Inbox(step=step, sender="channel", phase="route_up", packets=(m.Addressed(peer="1", msg=meas),)),
            )
        attacker.publish_bytes("commnav/default/tx/2", b"robot-2 may use its own key")  # allowed, and garbage
        # A robot's certificate names its id: it may not claim one (the world would answer anyone who may ask).
        claim_replies = attacker.ask("commnav/default/claim/attacker", b"", timeout_s=1.0)
        code, summary, stderr = swarm.finish()
        attacker.close()
    finally:
        swarm.close()
    assert code == 0, stderr[-3000:]
    assert summary["history_sha256"] == plain["history_sha256"]  # the forgeries changed nothing
    assert claim_replies == []  # the router never let robot-2's claim reach the world
    forged, own_key_garbage, base_rejects = 0, 0, None
    with open(swarm.record, "rb") as f:
        for _schema, channel, msg in make_reader(f).iter_messages():
            forged += str(FORGED) in msg.data.decode()
            if channel.topic == "/_rejected":
                own_key_garbage += json.loads(msg.data)["key"].endswith("/tx/2")
            if channel.topic == "/event/base":
                event = m.decode(msg.data, m.NodeEvent)
                if (stopped := event.detail_as(Stopped)) is not None:
                    base_rejects = stopped.rejected
    assert forged == 0  # the router dropped every forgery: nobody, not even the recorder, received one
    assert base_rejects == {}  # the base never saw one to reject
    assert own_key_garbage == 1  # …while robot-2's own key still went through (the rules are per key)


def test_run_certificates_keep_no_ca_key(tmp_path: Path) -> None:
    """`commnav up --secure` makes a CA for the run and deletes its key: the run folder can mint no identity."""
    record = tmp_path / "run.mcap"
    proc = commnav("up", "--secure", "--robots", "2", "--steps", "5", "--record", str(record), "--json")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert summary_of(proc)["steps"] == 5
    certs = record.with_suffix(".logs") / "certs"
    names = {p.name for p in certs.iterdir()}
    assert {"ca.crt", "robot-0.crt", "robot-0.key", "supervisor.key"} <= names  # the run used these…
    assert "ca.key" not in names and "ca.srl" not in names  # …and nothing that signs more
    signed = subprocess.run(
        ["openssl", "verify", "-CAfile", str(certs / "ca.crt"), str(certs / "robot-1.crt")],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert signed.returncode == 0, signed.stderr  # the leaves are still valid under the kept CA certificate
