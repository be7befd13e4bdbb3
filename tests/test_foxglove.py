"""The shipped Foxglove layout points at channels and fields that a recording really has."""

from __future__ import annotations

import json
from pathlib import Path

from mcap.reader import make_reader

from commnav_swarm import sim
from tests.conftest import prepared

LAYOUT = Path(__file__).resolve().parents[1] / "foxglove" / "commnav-layout.json"


def leaves(tree) -> list[str]:
    return [tree] if isinstance(tree, str) else leaves(tree["first"]) + leaves(tree["second"])


def test_layout_panels_read_recorded_topics_and_fields(tmp_path: Path) -> None:
    layout = json.loads(LAYOUT.read_text())
    panels = leaves(layout["layout"])
    assert set(panels) == set(layout["configById"])  # every panel in the tree has a configuration
    scn, env = prepared("fig4", "steps=20")
    sim.run(scn, env, record=tmp_path / "run.mcap")
    last: dict[str, dict] = {}
    schemas: dict[str, str] = {}
    with open(tmp_path / "run.mcap", "rb") as f:
        for schema, channel, msg in make_reader(f).iter_messages():
            last[channel.topic] = json.loads(msg.data)
            schemas[channel.topic] = schema.name
    three_d = [p for p in panels if p.startswith("3D!")]
    assert three_d and all(t in last for p in three_d for t in layout["configById"][p]["topics"])
    assert schemas["/scene"] == "foxglove.SceneUpdate"
    scene = last["/scene"]
    assert {e["frame_id"] for e in scene["entities"]} == {layout["configById"][three_d[0]]["followTf"]}
    plots = [p for p in panels if p.startswith("Plot!")]
    assert len(plots) >= 2
    for p in plots:
        for path in layout["configById"][p]["paths"]:
            topic, _, field = path["value"].partition(".")
            assert isinstance(last[topic][field], float | int), path["value"]
