"""In-process performance of the core: µs per simulator step, and ∇φ against a plain-Python double loop.

Run: ``python bench/bench_core.py [--breakdown]``. Prints figures measured in this run only (the machine is shared and
noisy, so every figure is the best of several repeats and every ratio compares numbers from the same run).
``--breakdown`` also prints where a step's time goes, by phase of the step (the share of each role call under
``cProfile``, whose own overhead inflates the many small calls a little; the shares, not the absolute figures, are
the result), for the presets a Fig.-6 sweep runs.
Goals (issues 2 and 12): fig3 ≤ 150 µs per step; ∇φ at N = 256, M = 5: ≤ 2 ms and ≥ 15× the double loop.
"""

from __future__ import annotations

import argparse
import cProfile
import math
import pstats
import time

import numpy as np

from commnav_swarm import sim
from commnav_swarm.model import navigation as nav
from commnav_swarm.runs import prepare


def best_of(fn, repeats: int, inner: int = 1) -> float:
    """Best wall time of ``fn`` in seconds, per inner call."""
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(inner):
            fn()
        best = min(best, (time.perf_counter() - t0) / inner)
    return best


def reference_direction(q, radii, x, p: nav.NavParams, world: nav.NavWorld) -> np.ndarray:
    """The centralized descent direction d = ∇J − (J/κ)∇log β over all robots, by plain Python loops."""
    n = len(q)
    gJ = [[0.0, 0.0] for _ in range(n)]
    gL = [[0.0, 0.0] for _ in range(n)]
    J = 0.0
    for i in range(n):
        dx, dy = q[i][0] - x[0], q[i][1] - x[1]
        d = math.hypot(dx, dy)
        e = d - p.sweet_spot_radius_m
        J += e * e
        gJ[i][0] += 2 * e * dx / d
        gJ[i][1] += 2 * e * dy / d
        for (cx, cy), r in zip(world.obstacle_centers_m.tolist(), world.obstacle_radii_m.tolist(), strict=True):
            rx, ry = q[i][0] - cx, q[i][1] - cy
            b = rx * rx + ry * ry - (radii[i] + r) ** 2
            gL[i][0] += 2 * rx / b
            gL[i][1] += 2 * ry / b
        rx, ry = q[i][0] - world.disc_center_m[0], q[i][1] - world.disc_center_m[1]
        b = (world.disc_radius_m - radii[i]) ** 2 - (rx * rx + ry * ry)
        gL[i][0] -= 2 * rx / b
        gL[i][1] -= 2 * ry / b
        for j in range(i + 1, n):
            rx, ry = q[i][0] - q[j][0], q[i][1] - q[j][1]
            d2 = rx * rx + ry * ry
            b = d2 - (radii[i] + radii[j]) ** 2
            for g, sign in ((gL[i], 1), (gL[j], -1)):
                g[0] += sign * 2 * rx / b
                g[1] += sign * 2 * ry / b
            d = math.sqrt(d2)
            if d < p.collision_range_m:
                short = p.collision_range_m - d
                J += p.a * short**3
                w = -3 * p.a * short * short / d
                for g, sign in ((gJ[i], 1), (gJ[j], -1)):
                    g[0] += sign * w * rx
                    g[1] += sign * w * ry
    return np.array([[gJ[i][k] - J / p.kappa * gL[i][k] for k in range(2)] for i in range(n)])


def gradient_figures() -> None:
    rng = np.random.default_rng(0)
    p = nav.NavParams(kappa=30.0, a=1.0, collision_range_m=3.0, sweet_spot_radius_m=20.0, gain=0.2, max_step_m=0.5)
    centers = np.array([[-60.0, 0.0], [60.0, 10.0], [0.0, 70.0], [10.0, -65.0], [-40.0, -50.0]])
    world = nav.NavWorld(centers, np.full(5, 3.0), np.zeros(2), 150.0)
    print("∇φ (centralized, all pairs), M = 5 obstacles:")
    print(f"{'N':>5} {'terms()':>12} {'python loop':>12} {'speed-up':>9}  form of terms()")
    for n in (4, 16, 64, 256):
        side = math.ceil(math.sqrt(n))
        grid = np.array([(i, j) for i in range(side) for j in range(side)][:n], dtype=float) * 5.0
        q = grid - grid.mean(axis=0) + rng.uniform(-1, 1, size=(n, 2))
        radii = np.full(n, 1.0)
        x = np.array([3.0, -2.0])
        selves = np.arange(n)
        pairs = nav.all_pairs(selves)

        def vectorised(q=q, radii=radii, x=x, selves=selves, pairs=pairs) -> np.ndarray:
            return nav.descent_direction(nav.terms(q, radii, x, selves, pairs, p, world), p.kappa)

        ref_q, ref_r = q.tolist(), radii.tolist()
        assert np.allclose(vectorised(), reference_direction(ref_q, ref_r, x, p, world), rtol=1e-9, atol=1e-9)
        inner = max(1, 2000 // (n * n // 8 + 1))
        t_vec = best_of(vectorised, 7, inner)
        t_ref = best_of(lambda ref_q=ref_q, ref_r=ref_r, x=x: reference_direction(ref_q, ref_r, x, p, world), 5)
        form = "plain floats" if n <= nav.FLOAT_PATH_MAX_SELVES else "arrays"
        print(f"{n:>5} {t_vec * 1e3:>9.3f} ms {t_ref * 1e3:>9.3f} ms {t_ref / t_vec:>8.1f}×  {form}")
    print("goal at N = 256: ≤ 2 ms and ≥ 15× the loop")


def step_figures() -> None:
    print("in-process simulator, µs per step (best of 5 runs of 400 steps; the preset's own mode first):")
    for preset in ("fig3", "fig4", "fig7", "fig8"):
        figures = []
        own = prepare(preset, ["steps=400"])[0].mode
        for mode in (own, *({"centralized", "decentralized"} - {own})):
            scn, env = prepare(preset, ["steps=400", f"mode={mode}"])
            t = best_of(lambda scn=scn, env=env: sim.run(scn, env), 5)
            figures.append(f"{mode} {t / scn.steps * 1e6:7.1f}")
        print(f"  {preset}: " + " | ".join(figures))
    print("goal for fig3 (centralized): ≤ 150 µs/step")


PHASES = (
    # (label, file of the functions, their names, only calls made from this file or None, a phase nested inside)
    ("world: tick and advance", "roles/world.py", ("tick", "advance"), None, None),
    ("robots: sense (measure, local filter)", "roles/robot.py", ("sense",), None, None),
    ("channel proxy: route up and down (SNR, decisions)", "roles/channel.py", ("route_up", "route_down"), None, None),
    ("base: fusion (filter)", "model/filter.py", ("fuse_channel_filters", "update", "predict_for_step"),
     "roles/base.py", None),
    ("base: controller (observe, ∇φ, checks)", "roles/base.py", ("_controls",), None, None),
    ("robots: decentralized controller", "roles/robot.py", ("_decentralized_control",), None, None),
    ("robots: act (shield, search, report)", "roles/robot.py", ("act",), None, "robots: decentralized controller"),
    ("summary and history digest", "history.py", ("finish",), None, None),
)  # fmt: skip
"""Phases of a step, each the cumulative time of role functions. The base's fusion counts only the filter calls
made by the base (the robots' own filter updates are in sense); the robots' act excludes their controller, a phase
of its own. The remainder is the in-process bus, the history observer and the loop."""


def phase_seconds(stats: dict, suffix: str, names: tuple[str, ...], caller: str | None) -> float:
    """Cumulative seconds of the functions ``names`` of the file ending ``suffix`` in pstats ``stats`` (only their
    calls from the file ending ``caller``, if given)."""
    out = 0.0
    for (file, _line, name), (_cc, _nc, _tt, cumulative, callers) in stats.items():
        if not file.endswith(suffix) or name not in names:
            continue
        if caller is None:
            out += cumulative
        else:
            out += sum(c[3] for (cf, _l, _n), c in callers.items() if cf.endswith(caller))
    return out


def breakdown_figures(steps: int = 1000) -> None:
    """Where a step's time goes, by phase (see PHASES), for fig4 in both modes (the presets of a Fig.-6 sweep)."""
    print(f"where a step's time goes (fig4, {steps} steps, shares under cProfile):")
    for mode in ("centralized", "decentralized"):
        scn, env = prepare("fig4", [f"steps={steps}", f"mode={mode}"])
        sim.run(scn, env)  # warm: the setup cache and first-call costs
        prof = cProfile.Profile()
        prof.runcall(sim.run, scn, env)
        stats = pstats.Stats(prof).stats  # (file, line, name) → (calls, ncalls, tottime, cumtime, callers)
        total = sum(v[2] for v in stats.values())
        figures = {label: phase_seconds(stats, suffix, names, caller) for label, suffix, names, caller, _ in PHASES}
        for label, *_, nested in PHASES:
            if nested is not None:
                figures[label] -= figures[nested]
        rest = total - sum(figures.values())
        print(f"  {mode}: {total / steps * 1e6:.0f} µs per step under cProfile")
        for label, t in (*figures.items(), ("in-process bus, history observer, loop", rest)):
            if t > 0:
                print(f"    {t / total:6.1%}  {label}")


if __name__ == "__main__":
    parser = argparse.ArgumentParser()
    parser.add_argument("--breakdown", action="store_true", help="also print where a step's time goes, by phase")
    args = parser.parse_args()
    step_figures()
    gradient_figures()
    if args.breakdown:
        breakdown_figures()
