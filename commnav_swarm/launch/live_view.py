"""A live Foxglove view of a running swarm: ``commnav up --foxglove PORT``.

Serves Foxglove's WebSocket protocol (the ``foxglove-sdk`` package, extra ``[foxglove]``) from the supervisor: the
same ``/scene`` (``foxglove.SceneUpdate``) and ``/metrics`` channels as a recording, built by the same
:class:`~commnav_swarm.recording.per_step.StepAssembler` from the ticks, estimates, reports and link decisions seen
on the bus. In Foxglove: *Open connection → Foxglove WebSocket → ws://HOST:PORT*, then import the shipped layout.
The view only listens: it never publishes on the swarm's keys, so watching a run cannot change it.
"""

from __future__ import annotations

import json
import threading
import time
from typing import Any

from commnav_swarm.bus.zenoh_bus import ZenohBus
from commnav_swarm.environment import Environment
from commnav_swarm.protocol.keys import Keys
from commnav_swarm.protocol.messages import RejectedMessage
from commnav_swarm.recording import foxglove_scene, per_step

STATIC_EVERY_S = 1.0
"""The static scene (workspace, disc, obstacles, base) is re-sent this often, so a viewer that connects late sees it."""


class LiveViewUnavailable(RuntimeError):
    """The live view cannot start (the optional package is missing, or the port is taken)."""


def require_sdk() -> Any:
    """The ``foxglove`` module, or LiveViewUnavailable saying how to install it."""
    try:
        import foxglove
    except ImportError as exc:
        raise LiveViewUnavailable(
            "the live Foxglove view needs the foxglove-sdk package: pip install 'commnav-swarm[foxglove]'"
        ) from exc
    return foxglove


class LiveView:
    """A Foxglove WebSocket server fed from a Zenoh session's view of the swarm."""

    def __init__(self, env: Environment, keys: Keys, host: str = "127.0.0.1", port: int = 8765) -> None:
        foxglove = require_sdk()
        self.keys = keys
        try:
            self._server = foxglove.start_server(name="commnav-swarm", host=host, port=port)
        except Exception as exc:  # the SDK raises its own error types for a taken or invalid address
            raise LiveViewUnavailable(f"cannot serve the live view on {host}:{port}: {exc}") from exc
        self.host = host
        self.port = int(self._server.port)
        self._scene = self._channel(foxglove, per_step.SCENE_TOPIC, foxglove_scene.SCHEMA_NAME, foxglove_scene.SCHEMA)
        self._metrics = self._channel(
            foxglove, per_step.METRICS_TOPIC, per_step.METRICS_SCHEMA_NAME, per_step.METRICS_SCHEMA
        )
        self._static = foxglove_scene.static_scene(env, 0)
        self._steps = per_step.StepAssembler(env)
        self._robots = len(env.scenario.robots)
        self._lock = threading.Lock()  # samples arrive on Zenoh's threads
        self._static_sent_at = -STATIC_EVERY_S

    @staticmethod
    def _channel(foxglove: Any, topic: str, name: str, schema: dict[str, Any]) -> Any:
        return foxglove.Channel(
            topic,
            schema=foxglove.Schema(name=name, encoding="jsonschema", data=json.dumps(schema).encode()),
            message_encoding="json",
        )

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def attach(self, bus: ZenohBus) -> None:
        """Listen on ``bus`` to what the scene is made of."""
        for pattern in (self.keys.tick, self.keys.estimate, self.keys.reports, self.keys.links):
            bus.subscribe(pattern, self.on_sample)

    def on_sample(self, key: str, payload: bytes, _publish_ns: int | None) -> None:
        """Decode and check one sample like the recorder does; garbage is ignored here (the nodes count it)."""
        try:
            msg = self.keys.accept(key, payload, self._robots)
        except RejectedMessage:
            return
        with self._lock:
            for view in self._steps.add(msg):
                self._show(view)

    def _show(self, view: per_step.StepView) -> None:
        now = time.monotonic()
        if now - self._static_sent_at >= STATIC_EVERY_S:
            self._scene.log(self._static, log_time=view.log_ns)
            self._static_sent_at = now
        self._scene.log(view.scene, log_time=view.log_ns)
        self._metrics.log(view.metrics, log_time=view.log_ns)

    def close(self) -> None:
        """Show the last step and stop serving."""
        with self._lock:
            for view in self._steps.flush():
                self._show(view)
        self._server.stop()
