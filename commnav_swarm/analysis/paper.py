"""``commnav paper``: the paper's experiments (Figs. 3–9) regenerated from the presets, with claims vs numbers.

Figures 3, 4, 7 and 8 are single runs of their presets (trajectories); Fig. 5 is the true and believed SNR maps of
the Fig. 4 run; Figs. 6 and 9 are Monte Carlo sweeps over the Rician K-factor of the noisy-map presets (fig4:
centralized, fig8: decentralized), ``runs`` seeds per value. ``DIR/README.md`` puts each claim of the paper beside
the numbers measured here and says plainly where the emulation disagrees.
"""

from __future__ import annotations

import shutil
from collections.abc import Callable
from itertools import pairwise
from pathlib import Path
from typing import Any

import numpy as np

from commnav_swarm import sim
from commnav_swarm.analysis import report
from commnav_swarm.analysis.sweep import Point, SweepSpec, ci_bars, mean_ci95, run_sweep
from commnav_swarm.history import History
from commnav_swarm.runs import prepare

K_VALUES = ("0", "1", "2", "4", "8", "16")


def convergence_step(h: History, share: float = 0.05) -> int | None:
    """First step from which every live robot stays within ``share`` × r_s of the sweet spot to the end."""
    r_s = h.env.scenario.sensing.sweet_spot_radius_m
    err = np.abs(np.linalg.norm(h.positions_m[1:] - h.target_m[:, None, :], axis=2) - r_s)
    ok = np.where(h.alive, err < share * r_s, True).all(axis=1)
    if not ok[-1]:
        return None
    bad = np.flatnonzero(~ok)
    return int(bad[-1] + 1) if bad.size else 0


def run_figure(preset: str, steps: int | None) -> History:
    scn, env = prepare(preset, [f"steps={steps}"] if steps else [])
    return sim.run(scn, env)


def map_mismatch(h: History) -> dict[str, float]:
    """Inside the safe disc: the share of cells the base believes safe that are below γ_t in truth."""
    env = h.env
    pts = env.channel.grid.points_m
    inside = np.hypot(pts[..., 0] - env.disc.center_m[0], pts[..., 1] - env.disc.center_m[1]) < env.disc.radius_m
    threshold = env.scenario.channel.base_threshold_db
    believed_safe = inside & (env.channel.believed_map_db() > threshold)
    really_unsafe = believed_safe & (env.channel.true_map_db() <= threshold)
    return {
        "believed_safe_cells": int(believed_safe.sum()),
        "really_unsafe_share": float(really_unsafe.sum() / max(believed_safe.sum(), 1)),
    }


def _connected_by_k(rows: list[dict[str, Any]]) -> dict[str, tuple[float, float]]:
    return {
        k: mean_ci95([float(r["connected_fraction"]) for r in rows if r["channel.rician_k"] == k]) for k in K_VALUES
    }


def _error_by_k(rows: list[dict[str, Any]]) -> dict[str, tuple[float, float]]:
    return {
        k: mean_ci95([float(r["final_sweet_spot_error_m"]) for r in rows if r["channel.rician_k"] == k])
        for k in K_VALUES
    }


def make_paper(
    out: Path,
    runs: int = 20,
    steps: int | None = None,
    jobs: int | None = None,
    on_progress: Callable[[str, int, int, Point | None], None] | None = None,
) -> dict[str, Any]:
    """Write fig3.png … fig9.png, fig6.csv, fig9.csv and README.md into ``out``; return the measured numbers."""
    out.mkdir(parents=True, exist_ok=True)
    progress = on_progress or (lambda *_: None)
    runs_ = {}
    for fig, preset in (("fig3", "fig3"), ("fig4", "fig4"), ("fig7", "fig7"), ("fig8", "fig8")):
        progress(f"{fig} run", 0, 1, None)
        h = run_figure(preset, steps)
        runs_[fig] = h
        titles = {
            "fig3": "Fig. 3 (emulated): centralized, perfect SNR map",
            "fig4": "Fig. 4 (emulated): centralized, Rician K = 2, noisy SNR map",
            "fig7": "Fig. 7 (emulated): decentralized, perfect SNR map",
            "fig8": "Fig. 8 (emulated): decentralized, K = 2, noisy SNR map",
        }
        _save(report.plot_trajectories(h, titles[fig]), out / f"{fig}.png")
        progress(f"{fig} run", 1, 1, None)
    _save(
        report.plot_snr_maps(
            runs_["fig4"],
            "Fig. 5 (emulated): real SNR map (left) and the estimate the base uses (right); black = packets dropped",
        ),
        out / "fig5.png",
    )
    sweeps = {}
    for fig, preset in (("fig6", "fig4"), ("fig9", "fig8")):
        spec = SweepSpec(preset, (("channel.rician_k", K_VALUES),), runs, base_seed=0, steps=steps)
        outcome = run_sweep(
            spec,
            out / f"{fig}-sweep",
            jobs,
            lambda done, total, point, fig=fig: progress(f"{fig} sweep", done, total, point),
        )
        sweeps[fig] = outcome.rows
        shutil.copyfile(out / f"{fig}-sweep" / "results.csv", out / f"{fig}.csv")
        _plot_k_sweep(
            outcome.rows,
            out / f"{fig}.png",
            f"Fig. {fig[-1]} (emulated): time connected vs K ({'centralized' if fig == 'fig6' else 'decentralized'}"
            f", noisy map, {runs} runs per K)",
        )
    numbers = _numbers(runs_, sweeps)
    (out / "README.md").write_text(_readme(numbers, runs, steps))
    return numbers


def _save(fig, path: Path) -> None:
    import matplotlib.pyplot as plt

    fig.savefig(path, dpi=report.DPI, bbox_inches="tight")
    plt.close(fig)


def _plot_k_sweep(rows: list[dict[str, Any]], path: Path, title: str) -> None:
    """Fig. 6 / 9: mean time connected per robot vs K, 95 % CI, K on a symmetric-log axis."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 4.8))
    ks = [float(k) for k in K_VALUES]
    for j in sorted({int(r["robot"]) for r in rows}):
        stats = [
            mean_ci95(
                [float(r["connected_fraction"]) for r in rows if r["channel.rician_k"] == k and int(r["robot"]) == j]
            )
            for k in K_VALUES
        ]
        ax.errorbar(ks, [100 * m for m, _ in stats], yerr=ci_bars(stats), marker="o", capsize=3, label=f"robot {j}")
    ax.set_xscale("symlog", linthresh=1)
    ax.set_xticks(ks, K_VALUES)
    ax.set_xlabel("Rician K-factor")
    ax.set_ylabel("time connected to the base (%)")
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    _save(fig, path)


def _numbers(runs_: dict[str, History], sweeps: dict[str, list[dict[str, Any]]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for fig, h in runs_.items():
        s = report.run_summary(h)
        r_s = s["sweet_spot_radius_m"]
        out[fig] = {
            "max_final_error_share": max(e for e in s["final"]["sweet_spot_error_m"] if e is not None) / r_s,
            "min_clearance_m": s["min_clearance_m"],
            "connected_fraction": s["connected_fraction"],
            "convergence_step": convergence_step(h),
            "random_search_steps": int((~h.controlled & h.alive).sum()) if h.env.scenario.mode == "centralized" else 0,
            "rmse_m": s["rmse_m"],
            "steps": s["steps"],
        }
    out["fig5"] = map_mismatch(runs_["fig4"])
    for fig, rows in sweeps.items():
        out[fig] = {"connected_by_k": _connected_by_k(rows), "final_error_by_k": _error_by_k(rows)}
    return out


def _pct(x: float) -> str:
    return f"{100 * x:.1f} %"


def _verdict(ok: bool, partly: bool = False) -> str:
    return "agrees" if ok else ("partly" if partly else "**disagrees**")


def _readme(n: dict[str, Any], runs: int, steps: int | None) -> str:
    f3, f4, f7, f8, f5 = n["fig3"], n["fig4"], n["fig7"], n["fig8"], n["fig5"]
    c6, c9 = n["fig6"]["connected_by_k"], n["fig9"]["connected_by_k"]
    e6, e9 = n["fig6"]["final_error_by_k"], n["fig9"]["final_error_by_k"]

    def k_row(c: dict[str, tuple[float, float]]) -> str:
        return " · ".join(f"K={k}: {100 * m:.1f} ± {100 * h:.1f} %" for k, (m, h) in c.items())

    def rising(c: dict[str, tuple[float, float]]) -> tuple[bool, bool]:
        means = [m for m, _ in c.values()]
        return means[-1] > means[0], all(b >= a - 0.005 for a, b in pairwise(means))

    f4_drops = min(f4["connected_fraction"]) < 1.0
    f4_slower = (f4["convergence_step"] or 10**9) >= (f3["convergence_step"] or 0)
    f7_close = f7["max_final_error_share"] < 0.1
    up6, mono6 = rising(c6)
    up9, mono9 = rising(c9)
    loss6 = 1 - c6["0"][0]
    conv = lambda x: "never (within the run)" if x is None else f"step {x}"  # noqa: E731
    lines = [
        "# The paper's figures, emulated",
        "",
        f"Generated by `commnav paper` ({runs} runs per K value"
        + (f", {steps} steps per run" if steps else ", preset step counts")
        + "). Every number below was measured "
        "in this run; the figures are `fig3.png` … `fig9.png`, the sweep data `fig6.csv` and `fig9.csv`.",
        "",
        "| figure | the paper's claim | measured here | verdict |",
        "|---|---|---|---|",
        f"| Fig. 3 | centralized, perfect map: the robots converge to the sweet-spot radius, without collision | "
        f"largest final error {_pct(f3['max_final_error_share'])} of r_s; converged at {conv(f3['convergence_step'])}"
        f"; min clearance {f3['min_clearance_m']:.2f} m; always connected: "
        f"{all(c == 1.0 for c in f3['connected_fraction'])} | {_verdict(f3['max_final_error_share'] < 0.05)} |",
        f"| Fig. 4 | with Rician K = 2 and a map that cannot see multipath, robots lose the base from time to time, "
        f"search randomly (jitter), and take longer to converge | connected "
        f"{', '.join(_pct(c) for c in f4['connected_fraction'])}; {f4['random_search_steps']} random-search steps; "
        f"converged at {conv(f4['convergence_step'])} vs {conv(f3['convergence_step'])} in Fig. 3 | "
        f"{_verdict(f4_drops and f4_slower, f4_drops)} |",
        f"| Fig. 5 | the mismatch between the real map and its estimate can be drastic | of the cells inside the safe "
        f"disc that the base believes safe, {_pct(f5['really_unsafe_share'])} are below γ_t in truth | "
        f"{_verdict(f5['really_unsafe_share'] > 0.1, f5['really_unsafe_share'] > 0.01)} |",
        f"| Fig. 6 | centralized: connectivity is lost considerably at low K and improves as K grows | {k_row(c6)} | "
        f"{_verdict(up6 and mono6 and loss6 > 0.1, up6)} |",
        f"| Fig. 7 | decentralized, perfect map: the robots converge too | largest final error "
        f"{_pct(f7['max_final_error_share'])} of r_s; converged at {conv(f7['convergence_step'])}; min clearance "
        f"{f7['min_clearance_m']:.2f} m | {_verdict(f7['max_final_error_share'] < 0.05, f7_close)} |",
        f"| Fig. 8 | decentralized with K = 2 and the noisy map is more robust to map uncertainty than centralized "
        f"| final sweet-spot error at K = 2 over {runs} runs: decentralized {e9['2'][0]:.3f} ± {e9['2'][1]:.3f} m vs "
        f"centralized {e6['2'][0]:.3f} ± {e6['2'][1]:.3f} m; single runs converged at {conv(f8['convergence_step'])}"
        f" (Fig. 8) vs {conv(f4['convergence_step'])} (Fig. 4) | {_verdict(e9['2'][0] < e6['2'][0])} |",
        f"| Fig. 9 | decentralized: similar behaviour to Fig. 6 | {k_row(c9)} | {_verdict(up9 and mono9, up9)} |",
        "",
        "## Where the emulation departs from the paper",
        "",
        "* The paper gives no geometry or channel constants; the presets' choices (commented in "
        "`commnav_swarm/presets/*.toml` and `scenario.py`) put the robots' sweet spot well inside the safe region, so "
        f"the connectivity lost at K = 0 here ({_pct(loss6)} of the time, centralized) is milder than the paper's "
        '"considerable" loss: a claim about the trend more than the size.',
        "* Multipath on base links is a static spatial field (the paper's Fig. 5 shows a fixed noisy map): a robot "
        "that stops in a deep fade stays disconnected until random search moves it, which makes single runs "
        "heavy-tailed; the 95 % intervals above show it.",
        "* Robots keep a short-range safety shield (never in the paper) that shortens any step that could touch "
        "another body; without it, random search by robots the base cannot see produced collisions.",
        "* Decentralized robots steer by their own filters and never search for the base (the paper's random search "
        "is for robots without a control): one that settles in a deep fade of the static multipath field stays "
        "disconnected, which is why Fig. 9's connectivity at low K can be lower and noisier than Fig. 6's here.",
        "",
    ]
    return "\n".join(lines)
