"""The swarm as processes: lockstep steps/s against the cost of bare Zenoh hops, CPU per robot per step, real time
at scale, proxy throughput, recorder completeness and memory per node — all measured in this run (the machine is
shared and noisy).

Run: ``python bench/bench_swarm.py [--steps 400] [--robots 4,32] [--realtime-steps 150] [--large-steps 100]``.
Goals, each printed beside its figure:

* CPU per robot per step ≤ 0.3 ms at N = 32 (lockstep fig3; the robots' CPU from /proc over the run / N / steps);
* lockstep fig3: N = 4 ≥ 500 steps/s, N = 32 ≥ 100 steps/s;
* real time: swarm64 at 10 Hz and swarm128 at 5 Hz with ≤ 1 % late — the summary's ``late_fraction`` or, if larger,
  ``uplinks.missed_fraction`` (the uplinks a late node never sent) — and a connected fraction within 1 point of the
  same scenario, seed and steps in lockstep (run here too);
* no regression: every lockstep run's ``history_sha256`` equals ``commnav sim``'s (computed in this process), peak RSS
  ≤ 80 MB per node.

Every run also prints the CPU each process spent per step (from /proc, between the first and the last tick) and
the deliveries per step (what the nodes say they received), so the remaining time is attributable.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import statistics
import subprocess
import sys
import tempfile
import textwrap
import time
from collections import Counter
from pathlib import Path

import numpy as np
from mcap.reader import make_reader

from commnav_swarm import metrics, sim
from commnav_swarm.bus.zenoh_bus import NODE_RUNTIME_ENV
from commnav_swarm.launch.supervisor import free_tcp_port
from commnav_swarm.protocol.messages import encode
from commnav_swarm.recording.mcap_log import RECORDER_METADATA, TYPES_BY_SCHEMA, WALLCLOCK_METADATA, steps_per_second
from commnav_swarm.roles import channel, robot, world
from commnav_swarm.runs import prepare

CLOCK_TICKS = os.sysconf("SC_CLK_TCK")
CENTRALIZED_HOPS = 5  # tick → proxy → base → proxy → robots → world (report; the robots' outboxes went with theirs)

SERVE_UNTIL_SIGTERM = """
print("READY", flush=True)
stop = threading.Event()
signal.signal(signal.SIGTERM, lambda *_: stop.set())
while not stop.wait(0.2):
    pass
bus.close()
"""

PONG = (
    textwrap.dedent("""
    import sys, threading, signal
    from commnav_swarm.bus.zenoh_bus import ZenohBus, ZenohOptions
    mode, endpoint = sys.argv[1], sys.argv[2]
    opts = ZenohOptions(listen=(endpoint,), mode="peer") if mode == "listen" else ZenohOptions(connect=(endpoint,))
    bus = ZenohBus.open(opts)
    bus.subscribe("bench/ping", lambda _k, data, _t: bus.publish_bytes("bench/pong", data))
""")
    + SERVE_UNTIL_SIGTERM
)

PING = textwrap.dedent("""
    import sys, json, threading, time
    from commnav_swarm.bus.zenoh_bus import ZenohBus, ZenohOptions
    mode, endpoint, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
    opts = ZenohOptions(connect=(endpoint,), mode="peer" if mode == "listen" else "client")
    bus = ZenohBus.open(opts)
    got = threading.Event()
    bus.subscribe("bench/pong", lambda *_: got.set())
    payload = b"x" * 200
    rtts = []
    for i in range(n + 200):
        got.clear()
        t = time.perf_counter()
        bus.publish_bytes("bench/ping", payload)
        if not got.wait(2.0):
            continue  # the pong side is not subscribed yet
        if i >= 200:
            rtts.append(time.perf_counter() - t)
    bus.close()
    print(json.dumps(rtts))
""")

ROUTER = (
    textwrap.dedent("""
    import sys, threading, signal
    from commnav_swarm.bus.zenoh_bus import ZenohBus, ZenohOptions
    bus = ZenohBus.open(ZenohOptions(listen=(sys.argv[1],), mode="router"))
""")
    + SERVE_UNTIL_SIGTERM
)


def spawn(code: str, *args: str) -> subprocess.Popen[str]:
    p = subprocess.Popen([sys.executable, "-c", code, *args], stdout=subprocess.PIPE, text=True)
    assert p.stdout is not None and p.stdout.readline().strip() == "READY"
    return p


def cpu_s(pid: int) -> float:
    """User + system CPU seconds a live process has used so far."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLOCK_TICKS


def ping_pong(relay: bool, n: int) -> tuple[list[float], dict[str, float]]:
    """Round-trip times of a 200-byte ping-pong between two processes, direct or through one router, and the CPU
    the pong process (and the router) spent per round trip, warm-up included."""
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    helpers = []
    if relay:
        helpers.append(spawn(ROUTER, endpoint))
        helpers.append(spawn(PONG, "connect", endpoint))
        mode = "connect"
    else:
        helpers.append(spawn(PONG, "listen", endpoint))
        mode = "listen"
    try:
        before = [cpu_s(h.pid) for h in helpers]
        out = subprocess.run(
            [sys.executable, "-c", PING, mode, endpoint, str(n)],
            capture_output=True,
            text=True,
            timeout=300,
            check=True,
        )
        rtts = json.loads(out.stdout)
        spent = [cpu_s(h.pid) - b for h, b in zip(helpers, before, strict=True)]
        trips = n + 200
        cpu = {"pong": spent[-1] / trips} | ({"router": spent[0] / trips} if relay else {})
        return rtts, cpu
    finally:
        for h in helpers:
            h.terminate()
            h.wait(timeout=10)


def node_rss_mb(pid: int) -> float:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return 0.0


def children_of(pid: int) -> dict[int, str]:
    out = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
                argv = [a.decode() for a in (entry / "cmdline").read_bytes().split(b"\0") if a]
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid and "node" in argv:
                role = argv[argv.index("node") + 1]
                out[int(entry.name)] = role + (f" {argv[argv.index('--id') + 1]}" if "--id" in argv else "")
    return out


def role_of(name: str) -> str:
    return "robot" if name.startswith("robot") else name


def cpu_per_step(samples: list[tuple[float, dict[str, float]]], first_s: float, last_s: float, steps: int) -> dict:
    """CPU seconds per step of each node between the first and the last tick (interpolated between /proc samples
    taken every ~0.1 s), so start-up and shutdown are left out."""

    def at(t: float, name: str) -> float:
        pts = [(ts, c[name]) for ts, c in samples if name in c]
        if not pts:
            return 0.0
        times = [ts for ts, _ in pts]
        return float(np.interp(t, times, [c for _, c in pts]))

    names = {n for _, c in samples for n in c}
    return {n: (at(last_s, n) - at(first_s, n)) / max(steps, 1) for n in sorted(names)}


def swarm_run(steps: int, tmp: Path, extra: tuple[str, ...] = (), env: dict | None = None) -> dict:
    """One `commnav up` run: steps/s from the router timestamps of the ticks, peak RSS and CPU per step of every
    process (router + supervisor included), publications (relays included) and deliveries per step (what the nodes
    and the recorder say they received; the supervisor's few events are not counted), drop check."""
    record = tmp / f"run{len(list(tmp.glob('*.mcap')))}.mcap"
    argv = [sys.executable, "-m", "commnav_cli.app", "up", "--steps", str(steps), "--record", str(record), "--json"]
    proc = subprocess.Popen(
        [*argv, *extra],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    peak: dict[str, float] = {}
    samples: list[tuple[float, dict[str, float]]] = []
    while proc.poll() is None:
        now = time.time()
        cpu: dict[str, float] = {}
        with contextlib.suppress(OSError, IndexError):
            cpu["router+supervisor"] = cpu_s(proc.pid)
        for pid, name in children_of(proc.pid).items():
            peak[name] = max(peak.get(name, 0.0), node_rss_mb(pid))
            with contextlib.suppress(OSError, IndexError):
                cpu[name] = cpu_s(pid)
        samples.append((now, cpu))
        time.sleep(0.1)
    out, err = proc.communicate()
    if proc.returncode != 0:
        raise RuntimeError(f"commnav up failed ({proc.returncode}): {err[-2000:]}")
    per_sender, stopped, received, relays = Counter(), {}, Counter(), Counter()
    with open(record, "rb") as f:
        reader = make_reader(f)
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        wall = meta[WALLCLOCK_METADATA]
        received["recorder"] = int(meta.get(RECORDER_METADATA, {}).get("received", 0))
        for schema, _channel, msg in reader.iter_messages(log_time_order=False):
            if schema.name not in TYPES_BY_SCHEMA:
                continue
            data = json.loads(msg.data)
            per_sender[data["sender"]] += 1
            if data.get("event") == "stopped":
                detail = json.loads(data["detail"])
                stopped[data["sender"]] = detail["published"]
                received[data["sender"]] = detail.get("received", 0)
                relays[data["sender"]] = detail.get("relays", 0)
    missing = {s: n - per_sender[s] for s, n in stopped.items() if per_sender[s] != n}
    first_s, last_s = int(wall["first_tick_ns"]) / 1e9, int(wall["last_tick_ns"]) / 1e9
    per_node = cpu_per_step(samples, first_s, last_s, int(wall["ticks"]) - 1)
    per_role: Counter[str] = Counter()
    for name, c in per_node.items():
        per_role[role_of(name)] += c
    return {
        "steps_per_s": steps_per_second(record),
        "peak_rss_mb": peak,
        "dropped_by_recorder": missing,
        "publications_per_step": (sum(stopped.values()) + sum(relays.values())) / steps,
        "deliveries_per_step": sum(received.values()) / steps,
        "cpu_per_step_s": dict(per_role),
        "summary": json.loads(out),
    }


def print_cpu(label: str, cpu: dict[str, float]) -> None:
    total = sum(cpu.values())
    parts = ", ".join(f"{k} {v * 1e3:.2f}" for k, v in sorted(cpu.items(), key=lambda kv: -kv[1]))
    print(f"  {label}: CPU per step {total * 1e3:.2f} ms = {parts} (ms)")


def proxy_throughput(phases: int) -> float:
    """Packets/s of the proxy's work per packet: keyed SNR sampling, the keep/drop decision, and encoding the
    decision and the forwarded bytes (Zenoh I/O excluded; the process run above includes it)."""
    _scn, env = prepare("fig8", [], robots=16)
    w = world.start(env.geometry, env.timeline)
    tick = world.tick(w, env.timeline)
    packets = []
    for j in tick.robots:
        _, out = robot.sense(robot.start(env.geometry, env.sensing, j), tick, env.sensing, env.geometry)
        packets.extend(out)
    t0 = time.perf_counter()
    done = 0
    for _ in range(phases):
        decisions, _ = channel.process(packets, tick, env.channel)
        for packet, decision in decisions:
            encode(decision)
            if decision.delivered:
                encode(packet.msg)
        done += len(decisions)
    return done / (time.perf_counter() - t0)


def scale_run(label: str, robots: int | None, steps: int, tmp: Path, *extra: str, env: dict | None = None) -> dict:
    """One swarm run, printed with its throughput, deliveries, memory and CPU per process per step."""
    args = tuple(extra) + (() if robots is None else ("--robots", str(robots)))
    r = swarm_run(steps, tmp, args, env)
    rss = r["peak_rss_mb"]
    print(
        f"{label}: {r['steps_per_s']:6.1f} steps/s = {1e3 / r['steps_per_s']:6.2f} ms/step; "
        f"{r['publications_per_step']:.0f} publications, {r['deliveries_per_step']:.0f} deliveries per step; "
        f"peak RSS per node max {max(rss.values()):.0f} MB (median {statistics.median(rss.values()):.0f} MB); "
        f"recorder dropped {sum(r['dropped_by_recorder'].values())} messages"
    )
    print_cpu(label, r["cpu_per_step_s"])
    return r


def goal(text: str, met: bool) -> str:
    return f"{text}  [{'met' if met else 'MISSED'}]"


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument("--robots", default="4,32", help="lockstep fig3 runs (N = 4 and 32 give the goals)")
    parser.add_argument("--pings", type=int, default=2000)
    parser.add_argument(
        "--realtime-steps", type=int, default=150, help="swarm64 at 10 Hz and swarm128 at 5 Hz (0 skips them)"
    )
    parser.add_argument("--large-steps", type=int, default=100, help="N = 128 lockstep (0 skips it)")
    parser.add_argument(
        "--runtime-ab", action="store_true", help="also run N = 4 and 32 with Zenoh's default runtime in the nodes"
    )
    args = parser.parse_args()

    direct, _ = ping_pong(relay=False, n=args.pings)
    relayed, relay_cpu = ping_pong(relay=True, n=args.pings)
    one_way_relay = statistics.median(relayed) / 2
    print("bare Zenoh ping-pong, 200 B, two processes (median / p99 round trip):")
    print(f"  direct        {statistics.median(direct) * 1e6:7.0f} µs / {np.percentile(direct, 99) * 1e6:7.0f} µs")
    print(f"  through relay {statistics.median(relayed) * 1e6:7.0f} µs / {np.percentile(relayed, 99) * 1e6:7.0f} µs")
    print(
        f"  CPU per relayed round trip: {relay_cpu['pong'] * 1e6:.0f} µs in the pong process (one receive, one "
        f"publish), {relay_cpu['router'] * 1e6:.0f} µs in the router (two forwards)"
    )
    critical = CENTRALIZED_HOPS * one_way_relay
    print(
        f"critical path of a centralized lockstep step: {CENTRALIZED_HOPS} relayed hops = {critical * 1e3:.2f} ms "
        f"(≤ {1 / critical:.0f} steps/s at best)"
    )

    goals: list[str] = []
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        runs = {}
        for n in (int(x) for x in args.robots.split(",") if x):
            runs[n] = scale_run(f"fig3 lockstep, N = {n:>3}", n, args.steps, tmp, "--scenario", "fig3")
            goals.append(same_digest(f"fig3 lockstep, N = {n}", runs[n], "fig3", n, args.steps))
        if args.runtime_ab:
            default_env = {**os.environ, NODE_RUNTIME_ENV: ""}
            for n in (4, 32):
                scale_run(
                    f"fig3 lockstep, N = {n:>3}, Zenoh's default runtime in the nodes",
                    n,
                    args.steps,
                    tmp,
                    "--scenario",
                    "fig3",
                    env=default_env,
                )
        if 4 in runs:
            rate = runs[4]["steps_per_s"]
            ratio = (1 / rate) / critical
            print(f"N = 4 lockstep step = {ratio:.1f}× the critical path of bare hops")
            goals.append(goal(f"N = 4 lockstep: {rate:.0f} steps/s (goal ≥ 500)", rate >= 500))
        if 32 in runs:
            rate = runs[32]["steps_per_s"]
            goals.append(goal(f"N = 32 lockstep: {rate:.0f} steps/s (goal ≥ 100)", rate >= 100))
            per_robot_ms = 1e3 * runs[32]["cpu_per_step_s"].get("robot", 0.0) / 32
            goals.append(
                goal(f"N = 32 lockstep: CPU per robot per step {per_robot_ms:.2f} ms (goal ≤ 0.3)", per_robot_ms <= 0.3)
            )
        for preset, rate_hz, steps in (("swarm64", 10, args.realtime_steps), ("swarm128", 5, args.realtime_steps)):
            if steps:
                goals.extend(realtime_goals(preset, rate_hz, steps, tmp))
        if args.large_steps:
            r = scale_run("swarm128 lockstep, N = 128", None, args.large_steps, tmp, "--scenario", "swarm128")
            worst = max(r["peak_rss_mb"].values())
            done = r["summary"]["steps"] == args.large_steps
            goals.append(
                goal(
                    f"N = 128 lockstep completed {r['summary']['steps']} steps, peak RSS per node ≤ {worst:.0f} MB "
                    "(goal: completes, ≤ 80 MB)",
                    done and worst <= 80,
                )
            )
    rate = proxy_throughput(phases=40)
    print(f"proxy work per packet (SNR sampling + decision + encoding): {rate / 1e3:.0f} k packets/s")
    print("scale goals (issue 24), measured in this run:")
    for line in goals:
        print("  " + line)


def same_digest(label: str, r: dict, preset: str, robots: int | None, steps: int) -> str:
    """The lockstep run's digest against the in-process simulator's for the same scenario (no regression)."""
    scn, env = prepare(preset, steps=steps, robots=robots)
    expected = sim.run(scn, env).digest()
    return goal(f"{label}: history_sha256 equals commnav sim's", r["summary"]["history_sha256"] == expected)


def realtime_goals(preset: str, rate_hz: int, steps: int, tmp: Path) -> list[str]:
    """``preset`` in real time at ``rate_hz``: the emulator's own lateness (≤ 1 %) and its connected fraction
    against the same run in lockstep (within 1 point)."""
    label = f"{preset} real time {rate_hz} Hz"
    r = scale_run(label, None, steps, tmp, "--scenario", preset, "--clock", "realtime", "--rate", str(rate_hz))
    lock = scale_run(f"{preset} lockstep (reference)", None, steps, tmp, "--scenario", preset)
    s = r["summary"]  # late: the envelopes past their deadline and the uplinks a late node never sent
    late = metrics.emulator_lateness(s.get("late_fraction"), s.get("uplinks", {}).get("missed_fraction"))
    ok = late is not None and late <= metrics.LATE_WARNING_SHARE and s["steps"] == steps
    late_text = "n/a" if late is None else f"{100 * late:.2f} %"
    connected = statistics.fmean(s["connected_fraction"])
    reference = statistics.fmean(lock["summary"]["connected_fraction"])
    gap = 100 * abs(connected - reference)
    return [
        goal(f"{label}: {s['steps']} steps, late packets {late_text} (goal ≤ 1 %)", ok),
        goal(
            f"{label}: connected fraction {connected:.3f} against {reference:.3f} in lockstep, {gap:.1f} points "
            "apart (goal ≤ 1)",
            gap <= 1.0,
        ),
    ]


if __name__ == "__main__":
    main()
