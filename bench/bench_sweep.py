"""A Fig.-6-size sweep in-process — 6 K values × 20 runs × 1000 steps × both modes — in parallel, in one process and
on a Dask LocalCluster.

Run: ``python bench/bench_sweep.py [--runs 20] [--steps 1000] [--jobs 2]``. Prints the wall times, measured in this
run, the parallel efficiency (single-process time / (jobs × parallel time)) and the Dask LocalCluster's wall time for
the same sweep (``--executor dask``: cluster start and close included, each also shown), its tasks and runs per task
and the scheduler's cost per task (no-op tasks on the same cluster). Goal (issue 4): ≤ 20 s wall on this 2-core
machine.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from commnav_swarm.analysis.executors import DaskExecutor, open_executor
from commnav_swarm.analysis.sweep import SweepSpec, run_sweep

K_VALUES = ("0", "1", "2", "4", "8", "16")
NOOP_TASKS = 400


def task_overhead_ms(executor: DaskExecutor) -> float:
    """Milliseconds per task of ``NOOP_TASKS`` tasks that do nothing, all submitted at once: the scheduler's cost."""
    from distributed import wait

    t0 = time.perf_counter()
    wait(executor.client.map(abs, range(NOOP_TASKS), pure=False))
    return (time.perf_counter() - t0) / NOOP_TASKS * 1e3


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
    assert on_dask.rows == parallel.rows, "Dask and local sweeps disagree"
    steps = total * args.steps
    print(f"sweep: {total} runs × {args.steps} steps = {steps} steps (fig4, K × mode × runs)")
    print(f"  {args.jobs} worker processes: {t_parallel:6.1f} s wall ({t_parallel / steps * 1e6:5.0f} µs per step)")
    print(f"  one process:        {t_single:6.1f} s wall ({t_single / steps * 1e6:5.0f} µs per step)")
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
