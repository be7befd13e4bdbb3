"""A Foxglove scene of the swarm: ``foxglove.SceneUpdate`` messages (JSON) built from a step's messages.

Foxglove recognises its well-known types by schema name; the JSON Schema below describes the subset of
``foxglove.SceneUpdate`` this module emits (entities with cubes, cylinders, spheres, lines and texts; poses, colours,
``{sec, nsec}`` timestamps), written from Foxglove's published message reference.

Scene contents per step: the workspace edge and the safe disc (line loops), obstacles (grey cylinders), the base
station (cube), each robot (blue cylinder; orange while it searches without a control), the true target (green
sphere), the base's estimate (magenta sphere), and one line per link decision of the step, green if delivered and
red if dropped.
"""

from __future__ import annotations

import math
from typing import Any

from commnav_swarm.environment import Environment
from commnav_swarm.protocol.messages import Estimate, LinkDecision, RobotReport, Tick

SCHEMA_NAME = "foxglove.SceneUpdate"
FRAME = "world"


def _obj(props: dict[str, Any], required: list[str] | None = None) -> dict[str, Any]:
    return {"type": "object", "properties": props, "required": required or list(props)}


_NUM = {"type": "number"}
_VEC3 = _obj({"x": _NUM, "y": _NUM, "z": _NUM})
_POSE = _obj({"position": _VEC3, "orientation": _obj({"x": _NUM, "y": _NUM, "z": _NUM, "w": _NUM})})
_COLOR = _obj({"r": _NUM, "g": _NUM, "b": _NUM, "a": _NUM})
_TIME = _obj({"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0}})
_DURATION = _obj({"sec": {"type": "integer"}, "nsec": {"type": "integer", "minimum": 0}})
_ARRAY = {"type": "array", "items": {"type": "object"}}
SCHEMA: dict[str, Any] = {
    "title": SCHEMA_NAME,
    "description": "A visual scene update (subset of Foxglove's SceneUpdate emitted by commnav-swarm)",
    **_obj(
        {
            "deletions": {
                "type": "array",
                "items": _obj({"timestamp": _TIME, "type": {"type": "integer"}, "id": {"type": "string"}}),
            },
            "entities": {
                "type": "array",
                "items": _obj(
                    {
                        "timestamp": _TIME,
                        "frame_id": {"type": "string"},
                        "id": {"type": "string"},
                        "lifetime": _DURATION,
                        "frame_locked": {"type": "boolean"},
                        "metadata": {
                            "type": "array",
                            "items": _obj({"key": {"type": "string"}, "value": {"type": "string"}}),
                        },
                        "arrows": _ARRAY,
                        "cubes": {"type": "array", "items": _obj({"pose": _POSE, "size": _VEC3, "color": _COLOR})},
                        "spheres": {"type": "array", "items": _obj({"pose": _POSE, "size": _VEC3, "color": _COLOR})},
                        "cylinders": {
                            "type": "array",
                            "items": _obj(
                                {"pose": _POSE, "size": _VEC3, "bottom_scale": _NUM, "top_scale": _NUM, "color": _COLOR}
                            ),
                        },
                        "lines": {
                            "type": "array",
                            "items": _obj(
                                {
                                    "type": {"type": "integer"},
                                    "pose": _POSE,
                                    "thickness": _NUM,
                                    "scale_invariant": {"type": "boolean"},
                                    "points": {"type": "array", "items": _VEC3},
                                    "color": _COLOR,
                                    "colors": {"type": "array", "items": _COLOR},
                                    "indices": {"type": "array", "items": {"type": "integer"}},
                                }
                            ),
                        },
                        "triangles": _ARRAY,
                        "texts": {
                            "type": "array",
                            "items": _obj(
                                {
                                    "pose": _POSE,
                                    "billboard": {"type": "boolean"},
                                    "font_size": _NUM,
                                    "scale_invariant": {"type": "boolean"},
                                    "color": _COLOR,
                                    "text": {"type": "string"},
                                }
                            ),
                        },
                        "models": _ARRAY,
                    }
                ),
            },
        }
    ),
}

GREY = (0.55, 0.55, 0.55, 1.0)
BLUE = (0.2, 0.45, 0.9, 1.0)
ORANGE = (0.95, 0.55, 0.1, 1.0)
GREEN = (0.1, 0.75, 0.2, 1.0)
RED = (0.9, 0.15, 0.15, 0.8)
MAGENTA = (0.85, 0.2, 0.85, 1.0)
BLACK = (0.1, 0.1, 0.1, 1.0)
CYAN = (0.1, 0.7, 0.8, 1.0)


def _time(ns: int) -> dict[str, int]:
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _pose(x: float, y: float, z: float = 0.0) -> dict[str, Any]:
    return {"position": {"x": x, "y": y, "z": z}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}


def _color(c: tuple[float, float, float, float]) -> dict[str, float]:
    return {"r": c[0], "g": c[1], "b": c[2], "a": c[3]}


def _circle(cx: float, cy: float, r: float, n: int = 96) -> list[dict[str, float]]:
    return [
        {"x": cx + r * math.cos(2 * math.pi * i / n), "y": cy + r * math.sin(2 * math.pi * i / n), "z": 0.0}
        for i in range(n)
    ]


def _entity(entity_id: str, ns: int, **shapes: list[dict[str, Any]]) -> dict[str, Any]:
    base = {
        "timestamp": _time(ns),
        "frame_id": FRAME,
        "id": entity_id,
        "lifetime": {"sec": 0, "nsec": 0},
        "frame_locked": False,
        "metadata": [],
        "arrows": [],
        "cubes": [],
        "spheres": [],
        "cylinders": [],
        "lines": [],
        "triangles": [],
        "texts": [],
        "models": [],
    }
    base.update(shapes)
    return base


def _cylinder(x: float, y: float, radius: float, height: float, color) -> dict[str, Any]:
    return {
        "pose": _pose(x, y, height / 2),
        "size": {"x": 2 * radius, "y": 2 * radius, "z": height},
        "bottom_scale": 1.0,
        "top_scale": 1.0,
        "color": _color(color),
    }


def _sphere(x: float, y: float, diameter: float, color) -> dict[str, Any]:
    return {
        "pose": _pose(x, y, diameter / 2),
        "size": {"x": diameter, "y": diameter, "z": diameter},
        "color": _color(color),
    }


def _line_loop(points: list[dict[str, float]], color, thickness: float = 0.15) -> dict[str, Any]:
    return {
        "type": 1,
        "pose": _pose(0.0, 0.0),
        "thickness": thickness,
        "scale_invariant": False,
        "points": points,
        "color": _color(color),
        "colors": [],
        "indices": [],
    }


def static_scene(env: Environment, ns: int) -> dict[str, Any]:
    """Workspace, safe disc, obstacles and base: what never moves."""
    s = env.scenario
    cx, cy = env.disc.center_m
    obstacles = [_cylinder(o.center_m[0], o.center_m[1], o.radius_m, 2.0, GREY) for o in s.obstacles]
    bx, by = s.base.position_m
    entities = [
        _entity("workspace", ns, lines=[_line_loop(_circle(0.0, 0.0, s.workspace.radius_m), BLACK)]),
        _entity("safe_disc", ns, lines=[_line_loop(_circle(cx, cy, env.disc.radius_m), CYAN)]),
        _entity("obstacles", ns, cylinders=obstacles),
        _entity(
            "base",
            ns,
            cubes=[{"pose": _pose(bx, by, 1.0), "size": {"x": 2.0, "y": 2.0, "z": 2.0}, "color": _color(BLACK)}],
        ),
    ]
    return {"deletions": [], "entities": entities}


def step_scene(
    env: Environment,
    ns: int,
    tick: Tick,
    estimate: Estimate | None,
    reports: list[RobotReport],
    links: list[LinkDecision],
) -> dict[str, Any]:
    """The moving part of step k: robots, target truth and estimate, and every link decision of the step."""
    radii = env.robot_radii
    searching = {r.robot for r in reports if not r.controlled}
    positions = dict(zip(tick.robots, tick.positions_m, strict=True))
    robots = [_cylinder(x, y, radii[j], 1.0, ORANGE if j in searching else BLUE) for j, (x, y) in positions.items()]
    labels = [
        {
            "pose": _pose(x, y, 2.5),
            "billboard": True,
            "font_size": 14.0,
            "scale_invariant": True,
            "color": _color(BLACK),
            "text": f"robot {j}",
        }
        for j, (x, y) in positions.items()
    ]
    tx, ty = tick.target_m
    spheres = [_sphere(tx, ty, 1.0, GREEN)]
    if estimate is not None:
        spheres.append(_sphere(estimate.estimate_m[0], estimate.estimate_m[1], 0.8, MAGENTA))
    base = env.scenario.base.position_m

    def where(node: str) -> tuple[float, float] | None:
        return base if node == "base" else positions.get(int(node)) if node.isdigit() else None

    lines = []
    for d in links:
        a, b = where(d.src), where(d.dst)
        if a is not None and b is not None:
            lines.append(
                {
                    "type": 2,
                    "pose": _pose(0.0, 0.0),
                    "thickness": 0.08,
                    "scale_invariant": False,
                    "points": [{"x": a[0], "y": a[1], "z": 0.5}, {"x": b[0], "y": b[1], "z": 0.5}],
                    "color": _color(GREEN if d.delivered else RED),
                    "colors": [],
                    "indices": [],
                }
            )
    entities = [
        _entity("robots", ns, cylinders=robots, texts=labels),
        _entity("target", ns, spheres=spheres),
        _entity("links", ns, lines=lines),
    ]
    return {"deletions": [], "entities": entities}
