"""A Fig.-6-size sweep in-process — 6 K values × 20 runs × 1000 steps × both modes — in parallel and in one process.

Run: ``python bench/bench_sweep.py [--runs 20] [--steps 1000] [--jobs 2]``. Prints both wall times, measured in this
run, and the parallel efficiency (single-process time / (jobs × parallel time)). Goal (issue 4): ≤ 20 s wall on this
2-core machine.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from commnav_swarm.analysis.sweep import SweepSpec, run_sweep

K_VALUES = ("0", "1", "2", "4", "8", "16")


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
    assert parallel.rows == single.rows, "parallel and single-process sweeps disagree"
    steps = total * args.steps
    print(f"sweep: {total} runs × {args.steps} steps = {steps} steps (fig4, K × mode × runs)")
    print(f"  {args.jobs} worker processes: {t_parallel:6.1f} s wall ({t_parallel / steps * 1e6:5.0f} µs per step)")
    print(f"  one process:        {t_single:6.1f} s wall ({t_single / steps * 1e6:5.0f} µs per step)")
    print(f"  speed-up {t_single / t_parallel:.2f}×, parallel efficiency {t_single / (args.jobs * t_parallel):.0%}")
    print("goal: ≤ 20 s wall for the full size (20 runs, 1000 steps) on 2 cores")


if __name__ == "__main__":
    main()
