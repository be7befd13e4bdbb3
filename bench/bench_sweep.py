"""A Fig.-6-size sweep in-process — 6 K values × 20 runs × 1000 steps × both modes — on the fast path and the
per-run path, in parallel, in one process and on a Dask LocalCluster.

Run: ``python bench/bench_sweep.py [--runs 20] [--steps 1000] [--jobs 2]``. Prints, all measured in this run: the
sweep's wall time on the fast path (the setup cache on: the believed map and the safe disc computed once per worker
for all the runs that share them) beside the per-run path (the same code with ``COMMNAV_SETUP_CACHE=off``: every run
derives its map and disc itself, as before the cache), both on ``--jobs`` worker processes; steps per second per
core; the single-process time and the parallel efficiency (single-process time / (jobs × parallel time)); and the
Dask LocalCluster's wall time for the same sweep (``--executor dask``: cluster start and close included, each also
shown), its tasks and runs per task and the scheduler's cost per task (no-op tasks on the same cluster). Every sweep
must give the same rows. Goal (issue 12): ≤ 20 s wall on this 2-core machine.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from commnav_swarm.analysis.executors import DaskExecutor, open_executor
from commnav_swarm.analysis.sweep import SweepSpec, run_sweep
from commnav_swarm.environment import SETUP_CACHE_ENV

K_VALUES = ("0", "1", "2", "4", "8", "16")
NOOP_TASKS = 400


def task_overhead_ms(executor: DaskExecutor) -> float:
    """Milliseconds per task of ``NOOP_TASKS`` tasks that do nothing, all submitted at once: the scheduler's cost."""
    from distributed import wait

    t0 = time.perf_counter()
    wait(executor.client.map(abs, range(NOOP_TASKS), pure=False))
    return (time.perf_counter() - t0) / NOOP_TASKS * 1e3


def per_run_path(spec: SweepSpec, out: Path, jobs: int):
    """The sweep with the setup cache off in every worker (spawned workers inherit the environment variable)."""
    before = os.environ.get(SETUP_CACHE_ENV)
    os.environ[SETUP_CACHE_ENV] = "off"
    try:
        return run_sweep(spec, out, jobs=jobs)
    finally:
        if before is None:
            del os.environ[SETUP_CACHE_ENV]
        else:
            os.environ[SETUP_CACHE_ENV] = before


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--runs", type=int, default=20)
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 2)
    args = parser.parse_args()
    spec = SweepSpec(
        "fig4",
        (("channel.rician_k", K_VALUES), ("mode", ("centralized", "decentralized"))),
        args.runs,
        steps=args.steps,
    )
    total = len(K_VALUES) * 2 * args.runs
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        parallel = run_sweep(spec, Path(tmp) / "parallel", jobs=args.jobs)
        t_parallel = time.perf_counter() - t0
        t0 = time.perf_counter()
        per_run = per_run_path(spec, Path(tmp) / "per_run", args.jobs)
        t_per_run = time.perf_counter() - t0
        t0 = time.perf_counter()
        single = run_sweep(spec, Path(tmp) / "single", jobs=1)
        t_single = time.perf_counter() - t0
        t0 = time.perf_counter()
        with open_executor("dask", jobs=args.jobs) as executor:
            t_start = time.perf_counter() - t0
            on_dask = run_sweep(spec, Path(tmp) / "dask", executor=executor)
            t_swept = time.perf_counter() - t0
            overhead_ms = task_overhead_ms(executor)
            sizes = executor.last_chunk_sizes
            t1 = time.perf_counter()
        t_close = time.perf_counter() - t1
        t_dask = t_swept + t_close
    assert parallel.rows == single.rows, "parallel and single-process sweeps disagree"
    assert per_run.rows == parallel.rows, "the fast and the per-run path disagree"
    assert on_dask.rows == parallel.rows, "Dask and local sweeps disagree"
    steps = total * args.steps
    print(f"sweep: {total} runs × {args.steps} steps = {steps} steps (fig4, K × mode × runs)")
    per_core = steps / (t_parallel * args.jobs)
    print(
        f"  fast path, {args.jobs} worker processes: {t_parallel:6.1f} s wall ({t_parallel / steps * 1e6:5.0f} µs per "
        f"step; {per_core:,.0f} steps/s per core)"
    )
    print(
        f"  per-run path (setup cache off), {args.jobs} workers: {t_per_run:6.1f} s wall "
        f"({t_per_run / t_parallel:.2f}× the fast path)"
    )
    print(
        f"  fast path, one process: {t_single:6.1f} s wall ({t_single / steps * 1e6:5.0f} µs per step; "
        f"{steps / t_single:,.0f} steps/s)"
    )
    print(f"  speed-up {t_single / t_parallel:.2f}×, parallel efficiency {t_single / (args.jobs * t_parallel):.0%}")
    print(
        f"  Dask LocalCluster, {args.jobs} workers: {t_dask:6.1f} s wall ({t_dask / steps * 1e6:5.0f} µs per step; "
        f"cluster start {t_start:.1f} s, close {t_close:.1f} s)"
    )
    print(
        f"    {len(sizes)} tasks of {min(sizes)}–{max(sizes)} runs (mean {sum(sizes) / len(sizes):.1f}); "
        f"scheduling {overhead_ms:.1f} ms per task ({NOOP_TASKS} no-op tasks)"
    )
    print("goal: ≤ 20 s wall for the full size (20 runs, 1000 steps) on 2 cores")


if __name__ == "__main__":
    main()
