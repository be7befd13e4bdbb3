"""The compute cost of the role functions a node calls each step, one call at a time: µs per call of a robot's
sense and act, the channel proxy's route_up and route_down, the base's step (fuse, and the centralized controller)
and the world's tick and advance, at N = 4 and N = 32 (fig3, fig7, swarm64) and N = 64 (swarm64).

Each case runs the simulator for a few warm-up steps with the role functions wrapped, keeps the arguments every
call of the last step received, then times those calls alone (best of several repeats; a robot's figure is the
mean over the swarm's robots). The arguments are real: the same states, ticks and inboxes a node hands its role.

``--against REV`` also measures the package as it was at git revision REV (its ``commnav_swarm`` extracted to a
temporary directory and imported in a child process, alternating runs of both trees) and prints before/after per
call, with the history_sha256 of each case's warm-up run from both trees (they must be equal: the work is
performance only).

Run: ``python bench/bench_roles.py [--against HEAD~1] [--steps 30]``.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import subprocess
import sys
import tarfile
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

CASES: tuple[tuple[str, str, int], ...] = (
    ("fig3 N=4", "fig3", 4),
    ("fig7 N=4", "fig7", 4),
    ("fig3 N=32", "fig3", 32),
    ("swarm64 N=32", "swarm64", 32),
    ("swarm64 N=64", "swarm64", 64),
)
"""(label, preset, robots): fig7 is fig3 decentralized (beacons, a navigation function per robot)."""

CALLS: tuple[tuple[str, str, str], ...] = (
    ("robot.sense", "robot", "sense"),
    ("robot.act", "robot", "act"),
    ("channel.route_up", "channel", "route_up"),
    ("channel.route_down", "channel", "route_down"),
    ("base.step", "base", "step"),
    ("world.tick", "world", "tick"),
    ("world.advance", "world", "advance"),
)
EXTRA_CALLS = ("robot.shield",)
"""Timed besides CALLS: a robot's shield against the tick's other robots (what its act does after planning)."""
"""(label, module of commnav_swarm.roles, function): the calls timed."""

REPO = Path(__file__).resolve().parent.parent


def _step_of(name: str, args: tuple) -> int:
    """The step a call belongs to, read from its arguments (the tick's, the base's k, the world state's)."""
    if name == "base.step":
        return int(args[1])
    if name.startswith("world."):
        return int(args[0].step)
    return int(args[1].step)  # the tick: robot.sense/act(state, tick, ...), channel.route_*(outboxes, tick, ...)


def capture(preset: str, robots: int, steps: int) -> tuple[dict[str, list[tuple]], str]:
    """Run ``preset`` with ``robots`` for ``steps`` steps; the arguments of every timed call of the last step, and
    the run's history digest."""
    from commnav_swarm import sim
    from commnav_swarm.runs import prepare

    scn, env = prepare(preset, [], robots=robots, steps=steps)
    kept: dict[str, list[tuple]] = {name: [] for name, _, _ in CALLS}
    originals: list[tuple[object, str, Callable]] = []
    for name, module_name, fn_name in CALLS:
        module = importlib.import_module(f"commnav_swarm.roles.{module_name}")
        fn = getattr(module, fn_name)
        originals.append((module, fn_name, fn))

        def wrapped(*args, _fn=fn, _name=name, **kwargs):
            if _step_of(_name, args) == steps - 1:
                kept[_name].append((args, kwargs))
            return _fn(*args, **kwargs)

        setattr(module, fn_name, wrapped)
    try:
        history = sim.run(scn, env)
    finally:
        for module, fn_name, fn in originals:
            setattr(module, fn_name, fn)
    calls = {
        name: [(getattr(m, f), a, k) for a, k in kept[name]]
        for (name, _, _), (m, f, _) in zip(CALLS, originals, strict=True)
    }
    calls["channel.route_up"] = [(_cold(fn), a, k) for fn, a, k in calls["channel.route_up"]]
    calls["robot.shield"] = _shield_calls(kept["robot.act"], env)
    return calls, history.digest()


def _cold(route_up: Callable) -> Callable:
    """route_up as a step runs it: the first base-link query of its step (the channel memoises the last query for
    the down phase, so a repeated call would time the memo)."""

    def call(outboxes, tick, channel, *rest):
        channel._memo = None
        return route_up(outboxes, tick, channel, *rest)

    return call


SHIELD_STEP_M = (0.3, 0.2)
"""The step the shield row shields (a typical length: the shield's reach grows with it)."""


def _shield_calls(acts: list[tuple], env) -> list[tuple[Callable, tuple, dict]]:
    """A robot's safety shield as its act runs it, against the tick's other robots: the bodies it is given (all of
    them, or those within reach where the model offers ``motion.robots_within_reach``) and the shield itself."""
    from commnav_swarm.model import motion

    within = getattr(motion, "robots_within_reach", None)
    geometry = env.geometry
    radii = geometry.robot_radii
    shield = env.control.shield.world
    disc = ((float(shield.disc_center_m[0]), float(shield.disc_center_m[1])), shield.disc_radius_m)
    statics = geometry.obstacle_discs

    def call(s, tick, step=SHIELD_STEP_M):
        if within is None:
            others = [(x, y, radii[j]) for j, (x, y) in zip(tick.robots, tick.positions_m, strict=True) if j != s.robot]
        else:
            others = within(s.position_m, radii[s.robot], step, s.robot, tick.robots, tick.positions_m, radii)
        return motion.shielded_step(s.position_m, radii[s.robot], step, others, statics, *disc)

    return [(call, (args[0], args[1]), {}) for args, _ in acts]


def time_calls(calls: list[tuple[Callable, tuple, dict]], budget_s: float = 0.25, repeats: int = 5) -> float:
    """µs per call: the best over ``repeats`` of the mean over loops of every captured call."""
    if not calls:
        return float("nan")
    start = time.process_time()
    for fn, args, kwargs in calls:
        fn(*args, **kwargs)
    once = max(time.process_time() - start, 1e-7)
    loops = max(1, int(budget_s / repeats / once))
    best = float("inf")
    for _ in range(repeats):
        t = time.process_time()
        for _ in range(loops):
            for fn, args, kwargs in calls:
                fn(*args, **kwargs)
        best = min(best, (time.process_time() - t) / (loops * len(calls)))
    return best * 1e6


def measure(steps: int, only: str | None = None) -> dict:
    """Every case (whose label contains ``only``): µs per call of each timed function, and the warm-up run's
    digest."""
    import commnav_swarm

    out: dict = {"package": str(Path(commnav_swarm.__file__).parent), "cases": {}}
    for label, preset, robots in CASES:
        if only is not None and only not in label:
            continue
        calls, digest = capture(preset, robots, steps)
        out["cases"][label] = {
            "digest": digest,
            "us": {name: time_calls(calls[name]) for name in [*(c for c, _, _ in CALLS), *EXTRA_CALLS]},
        }
    return out


def _child(package_root: Path | None, steps: int, only: str | None) -> dict:
    env = dict(os.environ)
    if package_root is not None:
        env["PYTHONPATH"] = f"{package_root}{os.pathsep}{env.get('PYTHONPATH', '')}"
    done = subprocess.run(
        [sys.executable, __file__, "--json", "--steps", str(steps), *(["--cases", only] if only else [])],
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(done.stdout)


def _extract(rev: str, into: Path) -> Path:
    """The ``commnav_swarm`` package of ``rev``, extracted under ``into``."""
    archive = subprocess.run(
        ["git", "-C", str(REPO), "archive", "--format=tar", rev, "commnav_swarm"], capture_output=True, check=True
    ).stdout
    tar_path = into / "pkg.tar"
    tar_path.write_bytes(archive)
    with tarfile.open(tar_path) as tar:
        tar.extractall(into, filter="data")
    return into


def _best(runs: list[dict]) -> dict:
    """Per case and call, the lowest figure over several runs of one tree (the machine is shared and noisy)."""
    first = runs[0]
    for run in runs[1:]:
        for label, case in run["cases"].items():
            for name, us in case["us"].items():
                first["cases"][label]["us"][name] = min(first["cases"][label]["us"][name], us)
    return first


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=30, help="warm-up steps per case (the last one is timed)")
    ap.add_argument("--against", metavar="REV", help="also measure the package at this git revision")
    ap.add_argument("--rounds", type=int, default=2, help="with --against: runs of each tree, alternating")
    ap.add_argument("--json", action="store_true", help="print the figures of this tree as JSON")
    ap.add_argument("--cases", help="only the cases whose label contains this text (e.g. 'N=4')")
    a = ap.parse_args()
    if a.json:
        print(json.dumps(measure(a.steps, a.cases)))
        return
    if a.against is None:
        now = measure(a.steps, a.cases)
        print(f"{'case':14} {'call':20} {'µs/call':>9}")
        for label, case in now["cases"].items():
            for name, us in case["us"].items():
                print(f"{label:14} {name:20} {us:9.1f}")
        return
    with tempfile.TemporaryDirectory() as tmp:
        old_root = _extract(a.against, Path(tmp))
        before_runs, after_runs = [], []
        for _ in range(a.rounds):
            before_runs.append(_child(old_root, a.steps, a.cases))
            after_runs.append(_child(None, a.steps, a.cases))
    before, after = _best(before_runs), _best(after_runs)
    print(f"before: {a.against} ({before['package']}); after: this tree ({after['package']})")
    print(f"{'case':14} {'call':20} {'before µs':>10} {'after µs':>9} {'ratio':>6}")
    for label, case in after["cases"].items():
        old = before["cases"][label]
        for name, us in case["us"].items():
            was = old["us"][name]
            print(f"{label:14} {name:20} {was:10.1f} {us:9.1f} {us / was:6.2f}")
        same = "equal" if case["digest"] == old["digest"] else "DIFFERENT"
        print(f"{label:14} history_sha256 {same}: {case['digest'][:16]}… (before {old['digest'][:16]}…)")


if __name__ == "__main__":
    main()
