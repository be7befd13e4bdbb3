"""Deployment costs: lockstep steps/s across network namespaces (one per host, as in docker/compose.yaml) and with
mutual TLS + access control, beside the plain loopback run — all measured in this invocation.

Run (root, for the namespaces): ``python bench/bench_deploy.py [--steps 600] [--repeats 3]``.
Goal (issue 5): TLS costs ≤ 1.5× in step time.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import tempfile
from pathlib import Path

from commnav_swarm.launch import netns
from commnav_swarm.recording.mcap_log import steps_per_second

ROOT = Path(__file__).resolve().parents[1]


def up(tmp: Path, name: str, steps: int, *extra: str) -> float:
    record = tmp / f"{name}.mcap"
    proc = subprocess.run(
        ["commnav", "up", "--steps", str(steps), "--record", str(record), "--json", *extra],
        capture_output=True,
        text=True,
        timeout=1200,
    )
    if proc.returncode != 0:
        raise RuntimeError(f"{name}: commnav up failed: {proc.stderr[-1500:]}")
    return steps_per_second(record)


def namespaces(tmp: Path, steps: int) -> float:
    scenario = tmp / "scenario.toml"
    scenario.write_text(f'extends = "fig3"\nsteps = {steps}\n')
    deployment, svcs = netns.deploy(
        ROOT / "docker" / "compose.yaml",
        ROOT / "docker" / "Dockerfile",
        tmp,
        4,
        env={"COMMNAV_SCENARIO_FILE": str(scenario)},
    )
    try:
        if deployment.hosts["world"].process.wait(timeout=1200) != 0:
            raise RuntimeError("the world failed in the namespaces")
        deployment.hosts["recorder"].process.wait(timeout=120)
    finally:
        deployment.teardown()
    target = svcs["recorder"].environment["COMMNAV_RECORD"]
    volume = next(src for src, dst in svcs["recorder"].volumes if target.startswith(dst + "/"))
    return steps_per_second(deployment.volume_path(volume) / Path(target).name)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--steps", type=int, default=600)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    results: dict[str, list[float]] = {"plain loopback": [], "secure (mTLS + ACL)": [], "network namespaces": []}
    reason = netns.can_run()
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        for i in range(args.repeats):  # interleaved, so slow phases of the shared machine hit every variant
            results["plain loopback"].append(up(tmp, f"plain{i}", args.steps))
            results["secure (mTLS + ACL)"].append(up(tmp, f"secure{i}", args.steps, "--secure"))
            if reason is None:
                run_dir = tmp / f"netns{i}"
                run_dir.mkdir()
                results["network namespaces"].append(namespaces(run_dir, args.steps))
    plain = statistics.median(results["plain loopback"])
    print(f"fig3 lockstep, 4 robots, {args.steps} steps, median of {args.repeats} interleaved runs:")
    for name, rates in results.items():
        if not rates:
            print(f"  {name:22s} skipped: {reason}")
            continue
        rate = statistics.median(rates)
        print(
            f"  {name:22s} {rate:6.1f} steps/s = {1e3 / rate:5.2f} ms/step = {plain / rate:4.2f}× the plain step time"
        )
    print("goal: the secure run's step time ≤ 1.5× the plain run's")


if __name__ == "__main__":
    main()
