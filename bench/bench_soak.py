"""Soak runs of the swarm as processes — benchmarks, not CI (the long one takes tens of minutes on two cores).

1. Lockstep: ``--steps`` (default 100 000) steps of fig3; every node's resident memory is sampled once a second
   against the step the recording has reached. Goals: each node's RSS grows < 10 % from step ``--rss-from``
   (10 000) to the end; the recording passes ``commnav log info`` and every message validates against its
   channel's JSON Schema; the summary's digest equals the in-process one when ``--check-digest``.
2. Real time with faults: fig3 at its own rate, one robot SIGKILLed ``--kills`` times and restarted each time
   without ``--id`` (it claims the id that became free and the world readmits it). Goals: the run completes, the
   world records a loss and a return per kill, the recorder reports nothing missing, and every event seen on the
   bus during the run is in the recording.

Run: ``python bench/bench_soak.py [--steps 100000] [--kills 5]``.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from mcap.reader import make_reader

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the schema check of the tests, not a second one

from commnav_swarm.bus.zenoh_bus import ZenohBus, ZenohOptions
from commnav_swarm.launch.supervisor import free_tcp_port
from commnav_swarm.protocol import messages as m
from commnav_swarm.protocol.events import EventKind, Progress
from tests.test_recording_validity import validate_every_message

CLI = [sys.executable, "-m", "commnav_cli.app"]
RSS_GOAL = 0.10


def rss_mb(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        return None
    return None


def node_processes(parent: int) -> dict[str, int]:
    """Node name → pid of the ``commnav node`` children of ``parent``."""
    out = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            argv = [a.decode() for a in (entry / "cmdline").read_bytes().split(b"\0") if a]
        except (OSError, IndexError, ValueError):
            continue
        if ppid == parent and "node" in argv:
            role = argv[argv.index("node") + 1]
            out[argv[argv.index("--id") + 1] if "--id" in argv else role] = int(entry.name)
    return out


class Watch:
    """A Zenoh client on the run's router: the recorder's progress (the step it has written) and every event."""

    def __init__(self, endpoint: str) -> None:
        give_up = time.monotonic() + 60
        self.bus = ZenohBus.open(ZenohOptions(connect=(endpoint,)), lambda: time.monotonic() < give_up)
        self.step = -1
        self.events: list[m.NodeEvent] = []
        self.changed = threading.Condition()
        self.bus.subscribe("commnav/default/event/*", self._event)

    def _event(self, _key: str, data: bytes, _ts: int | None) -> None:
        try:
            event = m.decode(data, m.NodeEvent)
        except m.RejectedMessage:
            return
        with self.changed:
            self.events.append(event)
            if (progress := event.detail_as(Progress)) is not None:
                self.step = progress.step
            self.changed.notify_all()

    def wait_for(self, what: str, node: str, after: int, timeout_s: float) -> bool:
        """Wait until the ``after``+1-th event ``what`` about ``node`` was seen."""
        deadline = time.monotonic() + timeout_s
        with self.changed:
            while sum(1 for e in self.events if e.event == what and e.node == node) <= after:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return False
                self.changed.wait(remaining)
        return True

    def close(self) -> None:
        self.bus.close()


def start_up(record: Path, endpoint: str, *args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [*CLI, "up", "--listen", endpoint, "--record", str(record), "--swarm", "default", "--json", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def check_recording(record: Path) -> str:
    info = subprocess.run([*CLI, "log", "info", str(record)], capture_output=True, text=True, check=False)
    if info.returncode != 0:
        return f"commnav log info failed: {info.stderr.strip()[-300:]}"
    checked = validate_every_message(record)
    return f"commnav log info ok; {checked} messages valid against their schemas"


def recorded_events(record: Path) -> list[m.NodeEvent]:
    out = []
    with open(record, "rb") as f:
        for _schema, channel, msg in make_reader(f).iter_messages(log_time_order=False):
            if channel.topic.startswith("/event/"):
                out.append(m.decode(msg.data, m.NodeEvent))
    return out


def lockstep_soak(
    steps: int, rss_from: int, robots: int, tmp: Path, check_digest: bool, rss_csv: Path | None = None
) -> None:
    record = tmp / "soak.mcap"
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    args = ("--scenario", "fig3", "--robots", str(robots), "--steps", str(steps))
    t0 = time.monotonic()
    up = start_up(record, endpoint, *args)
    watch = Watch(endpoint)
    samples: list[tuple[int, dict[str, float]]] = []  # (step the recording reached, RSS per node)
    try:
        while up.poll() is None:
            rss = {name: v for name, pid in node_processes(up.pid).items() if (v := rss_mb(pid)) is not None}
            if rss and watch.step >= 0:
                samples.append((watch.step, rss))
            time.sleep(1.0)
    finally:
        watch.close()
    out, err = up.communicate()
    wall_s = time.monotonic() - t0
    print(f"lockstep soak, fig3, N = {robots}, {steps} steps: exit {up.returncode} after {wall_s:.0f} s")
    if up.returncode != 0:
        print("  " + err.strip()[-1500:])
        return
    summary = json.loads(out)
    print(f"  summary: {summary['steps']} steps, history_sha256 {summary['history_sha256'][:16]}…")
    if check_digest:
        sim = json.loads(subprocess.run([*CLI, "sim", *args, "--json"], capture_output=True, text=True).stdout)
        print(f"  digest equals the in-process run: {sim['history_sha256'] == summary['history_sha256']}")
    series: dict[str, list[tuple[int, float]]] = {}
    for k, rss in samples:
        for name, v in rss.items():
            series.setdefault(name, []).append((k, v))
    if rss_csv is not None:  # every sample, for a plot of where a node grew
        with open(rss_csv, "w") as f:
            f.write("step,node,rss_mb\n")
            f.writelines(f"{k},{name},{v:.2f}\n" for k, rss in samples for name, v in sorted(rss.items()))
        print(f"  RSS samples written to {rss_csv}")
    worst = None
    for name in sorted(series, key=lambda n: (not n.isdigit(), n.zfill(3))):
        points = series[name]
        base = next(((k, v) for k, v in points if k >= rss_from), None)
        end = next(((k, v) for k, v in reversed(points) if k < steps - 1), points[-1])  # before shutdown
        if base is None:
            continue
        growth = end[1] / base[1] - 1
        worst = growth if worst is None else max(worst, growth)
        print(
            f"  RSS {name:>8}: {base[1]:6.1f} MB at step {base[0]} → {end[1]:6.1f} MB at step {end[0]} "
            f"({100 * growth:+.1f} %)"
        )
    if worst is None:
        print(f"  RSS: no sample at or after step {rss_from} (the run was too short)")
    else:
        print(
            f"  RSS growth from step {rss_from} to the end, worst node: {100 * worst:+.1f} % (goal < "
            f"{100 * RSS_GOAL:.0f} %)  [{'met' if worst < RSS_GOAL else 'MISSED'}]"
        )
    print(f"  recording: {record.stat().st_size / 1e6:.0f} MB; {check_recording(record)}")


def realtime_kills(steps: int, kills: int, robots: int, every_s: float, tmp: Path) -> None:
    record = tmp / "kills.mcap"
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    up = start_up(
        record, endpoint, "--scenario", "fig3", "--robots", str(robots), "--clock", "realtime", "--steps", str(steps)
    )
    watch = Watch(endpoint)
    victim_name = str(robots - 1)
    restarted: list[subprocess.Popen[bytes]] = []
    done = 0
    try:
        while watch.step < 10 and up.poll() is None:
            time.sleep(0.2)
        victim = node_processes(up.pid)[victim_name]
        argv = [a.decode() for a in Path(f"/proc/{victim}/cmdline").read_bytes().split(b"\0") if a]
        at = argv.index("--id")
        command = [*argv[:at], *argv[at + 2 :]]  # the same options, no --id: it claims one
        for n in range(kills):
            time.sleep(every_s)
            if up.poll() is not None:
                break
            os.kill(victim, signal.SIGKILL)
            if not watch.wait_for(EventKind.ROBOT_LOST, victim_name, n, 30):
                print(f"  kill {n + 1}: the world never recorded the loss")
                break
            with open(tmp / f"restarted-{n}.log", "wb") as log:
                restarted.append(subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT))
            victim = restarted[-1].pid
            if not watch.wait_for(EventKind.ROBOT_REJOINED, victim_name, n, 60):
                print(f"  restart {n + 1}: the robot never rejoined")
                break
            done += 1
        out, err = up.communicate(timeout=steps * 2 + 300)
        codes = [p.wait(timeout=60) for p in restarted]
    finally:
        watch.close()
    summary = json.loads(out) if out.strip() else None
    events = recorded_events(record)
    lost = sum(1 for e in events if e.event == EventKind.ROBOT_LOST and e.node == victim_name)
    back = sum(1 for e in events if e.event == EventKind.ROBOT_REJOINED and e.node == victim_name)
    key = lambda e: (e.sender, e.event, e.node, e.step, e.detail)  # noqa: E731
    seen = {key(e) for e in watch.events}
    missing = seen - {key(e) for e in events} - {key(e) for e in watch.events if e.sender == "recorder"}
    print(
        f"real time, fig3, N = {robots}, {steps} steps, robot {victim_name} SIGKILLed and restarted {done}×: "
        f"exit {up.returncode}"
    )
    if summary is None:
        print("  " + err.strip()[-1500:])
        return
    incomplete = "the recording is incomplete" in err
    ok = summary["steps"] == steps and lost == back == done == kills and not missing and not incomplete
    print(
        f"  summary: {summary['steps']} steps, lost robots {summary['lost_robots']}, late_fraction "
        f"{summary.get('late_fraction')}; recorded {lost} losses and {back} returns; restarted robots exited "
        f"{codes}; events seen on the bus but not recorded: {len(missing)}; recorder reported missing messages: "
        f"{incomplete}  [{'met' if ok else 'MISSED'}]"
    )
    print(f"  recording: {check_recording(record)}")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--steps", type=int, default=100_000, help="lockstep soak length (0 skips it)")
    parser.add_argument("--rss-from", type=int, default=10_000)
    parser.add_argument("--robots", type=int, default=4)
    parser.add_argument("--check-digest", action="store_true", help="also run the soak in process and compare")
    parser.add_argument("--kills", type=int, default=5, help="real-time run: SIGKILL + restart cycles (0 skips it)")
    parser.add_argument("--kill-every-s", type=float, default=8.0)
    parser.add_argument("--realtime-steps", type=int, default=400)
    parser.add_argument("--rss-csv", type=Path, help="write every RSS sample of the lockstep soak to this CSV")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        if args.kills:
            realtime_kills(args.realtime_steps, args.kills, args.robots, args.kill_every_s, Path(tmp))
        if args.steps:
            lockstep_soak(args.steps, args.rss_from, args.robots, Path(tmp), args.check_digest, args.rss_csv)


if __name__ == "__main__":
    main()
