"""``commnav up --foxglove``: a Foxglove WebSocket client sees the running swarm, and watching changes nothing."""

from __future__ import annotations

import json
import struct
import subprocess
import time
from pathlib import Path

from websockets.exceptions import WebSocketException
from websockets.sync.client import ClientConnection, connect

from tests.integration.swarm import commnav, free_port, summary_of

STEPS = 1500
MESSAGE_DATA = 0x01  # Foxglove WebSocket protocol: binary opcode of a message on a subscribed channel


def connect_when_up(port: int, proc: subprocess.Popen, timeout_s: float = 60) -> ClientConnection:
    """The supervisor serves the view once its router is open: retry until it accepts (or the run has ended)."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"], open_timeout=2)
        except (OSError, WebSocketException):
            if proc.poll() is not None or time.monotonic() > deadline:
                raise
            time.sleep(0.05)


def test_a_foxglove_client_sees_the_swarm_live_and_the_run_is_unchanged(tmp_path: Path) -> None:
    port = free_port()
    record = str(tmp_path / "run.mcap")
    proc = subprocess.Popen(
        ["commnav", "up", "--steps", str(STEPS), "--foxglove", str(port), "--record", record, "--json"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    scenes: list[dict] = []
    metrics: list[dict] = []
    try:
        with connect_when_up(port, proc) as ws:
            channels: dict[str, dict] = {}
            while not {"/scene", "/metrics"} <= set(channels):
                msg = json.loads(ws.recv(timeout=30))
                if msg["op"] == "advertise":
                    channels.update({c["topic"]: c for c in msg["channels"]})
            assert channels["/scene"]["schemaName"] == "foxglove.SceneUpdate"
            subscriptions = {1: "/scene", 2: "/metrics"}
            ws.send(
                json.dumps(
                    {
                        "op": "subscribe",
                        "subscriptions": [{"id": i, "channelId": channels[t]["id"]} for i, t in subscriptions.items()],
                    }
                )
            )
            deadline = time.monotonic() + 60
            while (len(scenes) < 20 or not metrics) and time.monotonic() < deadline:
                frame = ws.recv(timeout=30)
                if isinstance(frame, bytes) and frame[0] == MESSAGE_DATA:
                    sub_id, _log_ns = struct.unpack_from("<IQ", frame, 1)
                    body = json.loads(frame[13:])
                    (scenes if subscriptions[sub_id] == "/scene" else metrics).append(body)
        out, err = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err[-3000:]
    assert f"Foxglove live view: ws://127.0.0.1:{port}" in err
    entities = {e["id"]: e for scene in scenes for e in scene["entities"]}
    assert len(entities["robots"]["cylinders"]) == 4  # the default swarm, robot by robot
    assert {"obstacles", "safe_disc", "target", "links"} <= set(entities)
    fractions = [m["robots_connected_share"] for m in metrics if "robots_connected_share" in m]
    assert fractions and all(0.0 <= f <= 1.0 for f in fractions)  # steps with an estimate carry the figure
    reference = summary_of(commnav("sim", "--steps", str(STEPS), "--json"))
    assert json.loads(out)["history_sha256"] == reference["history_sha256"]  # watching changed nothing
