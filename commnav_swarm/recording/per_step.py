"""What a viewer shows per step, assembled from the step's messages: the Foxglove scene and the plotted figures.

The recorder (``/scene`` and ``/metrics`` in MCAP) and the live Foxglove view of ``commnav up --foxglove`` feed the
same messages through one :class:`StepAssembler`, so a live view and a recording of the same run look the same.
A step is complete once the tick of a later step arrives (or at the end of the run).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import msgspec

from commnav_swarm import metrics
from commnav_swarm.environment import Environment
from commnav_swarm.model.linalg2 import largest_eigenvalue
from commnav_swarm.protocol import events
from commnav_swarm.protocol.messages import Estimate, LinkBatch, LinkDecision, Message, RobotReport, Tick
from commnav_swarm.recording import foxglove_scene

SCENE_TOPIC = "/scene"
METRICS_TOPIC = "/metrics"
METRICS_SCHEMA_NAME = "commnav.Metrics"
METRICS_FIELDS = tuple(f.name for f in msgspec.structs.fields(events.Progress))
"""The figures of a ``/metrics`` record, which the recorder's ``progress`` event repeats (defined, with units, by
:class:`commnav_swarm.protocol.events.Progress`)."""
METRICS_SCHEMA: dict[str, Any] = {
    "title": METRICS_SCHEMA_NAME,
    "description": "per-step figures derived from the recorded messages, for plotting",
    "type": "object",
    "properties": {name: {"type": "number"} for name in METRICS_FIELDS},
}


@dataclass
class _Step:
    tick: Tick | None = None
    estimate: Estimate | None = None
    reports: list[RobotReport] = field(default_factory=list)
    links: list[LinkDecision] = field(default_factory=list)


@dataclass(frozen=True)
class StepView:
    """One finished step: its log time, its ``foxglove.SceneUpdate`` and its figures."""

    log_ns: int
    scene: dict[str, Any]
    metrics: dict[str, Any]


class StepAssembler:
    """Collects ticks, estimates, reports and link decisions (already validated) into per-step views."""

    def __init__(self, env: Environment) -> None:
        self.env = env
        self.dt_ns = round(env.scenario.dt_s * 1e9)
        self._steps: dict[int, _Step] = {}
        self._connected = 0
        self._possible = 0

    def add(self, msg: Message) -> list[StepView]:
        """Take one message; return the views of the steps it completed (a tick completes every earlier step)."""
        if not isinstance(msg, Tick | Estimate | RobotReport | LinkBatch):
            return []
        box = self._steps.setdefault(msg.step, _Step())
        if isinstance(msg, Tick):
            box.tick = msg
            return [v for k in sorted(k for k in self._steps if k < msg.step) if (v := self._finish(k)) is not None]
        if isinstance(msg, Estimate):
            box.estimate = msg
        elif isinstance(msg, RobotReport):
            box.reports.append(msg)
        else:
            box.links.extend(msg.decisions)
        return []

    def flush(self) -> list[StepView]:
        """The views of every step still open (the end of the run)."""
        return [v for k in sorted(self._steps) if (v := self._finish(k)) is not None]

    def _finish(self, step: int) -> StepView | None:
        box = self._steps.pop(step)
        if box.tick is None:
            return None
        ns = step * self.dt_ns
        scene = foxglove_scene.step_scene(self.env, ns, box.tick, box.estimate, box.reports, box.links)
        return StepView(ns, scene, self._metrics(box.tick, box.estimate, box.reports))

    def _metrics(self, tick: Tick, est: Estimate | None, reports: list[RobotReport]) -> dict[str, Any]:
        """Plottable figures of one step: estimation error and its 2σ (largest eigenvalue of P), the fraction of
        robots connected (this step and so far), and the sweet-spot error e_j[k] of the robots that reported
        (:mod:`commnav_swarm.metrics`)."""
        tx, ty = tick.target_m
        r_s = self.env.scenario.sensing.sweet_spot_radius_m
        sweet = metrics.step_sweet_spot_errors_m([r.position_m for r in reports], tick.target_m, r_s)
        robots = max(len(tick.robots), 1)
        figures = events.Progress(
            step=tick.step,
            t_s=tick.t_s,
            robots_alive=len(tick.robots),
            mean_sweet_spot_error_m=sum(sweet) / len(sweet) if sweet else 0.0,
            max_sweet_spot_error_m=max(sweet, default=0.0),
        )
        if est is not None:
            (pxx, pxy), (_, pyy) = est.covariance_m2
            largest = float(largest_eigenvalue(pxx, pxy, pyy))
            self._connected += len(est.connected)
            self._possible += robots
            figures = msgspec.structs.replace(
                figures,
                estimation_error_m=math.hypot(est.estimate_m[0] - tx, est.estimate_m[1] - ty),
                estimation_2sigma_m=2.0 * math.sqrt(max(largest, 0.0)),
                robots_connected_share=len(est.connected) / robots,
                uplinks_connected_share_so_far=self._connected / self._possible,
            )
        out: dict[str, Any] = msgspec.to_builtins(figures)  # the figures of an estimate-less step are left out
        return out
