"""A real-time node sleeps until its phase's deadline instead of waking per input; a slow clock's sleep is long, and
the container health check (`commnav health`, a heartbeat file at most 5 s old) must keep seeing the node alive."""

from __future__ import annotations

import threading
import time
from pathlib import Path

from commnav_swarm.nodes.health import PERIOD_S, Heartbeat
from commnav_swarm.nodes.phase_node import PhaseNode
from commnav_swarm.options import NodeOptions
from commnav_swarm.processes import ROLE
from tests.integration.swarm import wait_until


def test_a_node_sleeping_to_a_far_deadline_keeps_its_heartbeat_fresh(tmp_path: Path) -> None:
    node = PhaseNode(NodeOptions(scenario="fig3", robot_id=0), ROLE["robot"])
    beat = tmp_path / "health"
    node.rt.heartbeat = Heartbeat(str(beat))
    sleep_s = 3 * PERIOD_S
    start = time.time()
    sleeper = threading.Thread(target=node.sleep_until, args=(start + sleep_s,))
    sleeper.start()
    wait_until(lambda: beat.exists() and beat.stat().st_mtime > start + 1.5 * PERIOD_S, 2 * sleep_s, "a beat mid-sleep")
    assert sleeper.is_alive()  # still asleep: the beat came from inside the sleep
    sleeper.join(timeout=2 * sleep_s)
    assert not sleeper.is_alive() and time.time() >= start + sleep_s
