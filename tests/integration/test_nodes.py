"""Nodes started one by one, as users on several hosts start them: any order, robots claiming their ids."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

from commnav_swarm.history import summary
from commnav_swarm.recording.mcap_log import read_history
from tests.integration.swarm import commnav, free_port, summary_of


def start(*args: str, log: Path) -> subprocess.Popen[bytes]:
    with open(log, "wb") as out:
        return subprocess.Popen(["commnav", *args], stdout=out, stderr=subprocess.STDOUT)


def test_nodes_in_any_order_and_robots_claim_free_ids(tmp_path: Path) -> None:
    scenario = tmp_path / "two.toml"
    scenario.write_text(
        'extends = "fig3"\nsteps = 60\n[[robots]]\nposition_m = [-26.0, -3.0]\n[[robots]]\nposition_m = [-19.0, 4.0]\n'
    )
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    record = tmp_path / "run.mcap"
    common = ["--scenario", str(scenario), "--connect", endpoint]
    procs = {
        # robots and the world first: they wait for the router, which starts last
        "robot-a": start("node", "robot", *common, log=tmp_path / "robot-a.log"),
        "robot-b": start("node", "robot", *common, log=tmp_path / "robot-b.log"),
        "world": start("node", "world", *common, "--require", "recorder", log=tmp_path / "world.log"),
        "channel": start("node", "channel", *common, log=tmp_path / "channel.log"),
        "base": start("node", "base", *common, log=tmp_path / "base.log"),
        "recorder": start("node", "recorder", *common, "--record", str(record), log=tmp_path / "recorder.log"),
    }
    router = start("router", "--listen", endpoint, log=tmp_path / "router.log")
    try:
        codes = {name: p.wait(timeout=180) for name, p in procs.items()}
    finally:
        for p in [*procs.values(), router]:
            if p.poll() is None:
                p.terminate()
                p.wait(timeout=30)
    assert codes == dict.fromkeys(procs, 0), {n: (tmp_path / f"{n}.log").read_text()[-800:] for n in procs}
    claimed = sorted(int(j) for j in re.findall(r"robot id (\d+) claimed by", (tmp_path / "world.log").read_text()))
    assert claimed == [0, 1]
    history = read_history(record)
    assert history.steps == 60 and history.alive.all()  # both robots took part in every step
    sim = summary_of(commnav("sim", "--scenario", str(scenario), "--json"))
    assert summary(history).history_sha256 == sim["history_sha256"]
