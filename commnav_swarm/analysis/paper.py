"""``commnav paper``: the paper's experiments (Figs. 3–9) regenerated from the presets, with claims vs numbers.

Figures 3, 4, 7 and 8 are single runs of their presets (trajectories); Fig. 5 is the true and believed SNR maps of
the Fig. 4 run; Figs. 6 and 9 are Monte Carlo sweeps over the Rician K-factor of the noisy-map presets (fig4:
centralized, fig8: decentralized), ``runs`` seeds per value. Beyond the paper, ``ext_learning.png`` measures the
learned map (:func:`learning_extension`). ``DIR/README.md`` puts each claim of the paper beside
the numbers measured here and says plainly where the emulation disagrees.
"""

from __future__ import annotations

import json
import math
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from commnav_swarm import sim
from commnav_swarm.analysis import claims, stats
from commnav_swarm.analysis.executors import Executor
from commnav_swarm.analysis.stats import ci_bars, mean_ci95
from commnav_swarm.analysis.sweep import Point, SweepSpec, run_sweep
from commnav_swarm.errors import UsageError
from commnav_swarm.history import History
from commnav_swarm.presets import OPERATING_POINTS, PAPER_PRESETS, RECEDING_PRESETS
from commnav_swarm.recording import report
from commnav_swarm.runs import prepare, resolve

K_VALUES = ("0", "1", "2", "4", "8", "16")
WIDE = next(iter(OPERATING_POINTS))
"""The operating point of the paper's own presets (its files keep the paper's names)."""
KNOWLEDGE = ("no_multipath", "exact")
"""The fixed maps the learned one is measured against (``channel.knowledge``)."""
SURVEY_SAMPLES = ("25", "100", "400", "2000")
"""``channel.learning.prior_samples`` of the extension: 0.06 % to 4.4 % of the presets' 45 239 workspace cells."""


PAPER_SETS = ("seed", "steps", "channel.multipath", "channel.rician_k", "channel.knowledge",
              "channel.learning.prior_samples")  # fmt: skip
"""The fields the paper's experiments set or vary themselves: a ``--set`` of one of them is refused."""


def check_options(runs: int, steps: int | None, overrides: tuple[str, ...] = ()) -> None:
    """Raise UsageError naming the option for fewer than 2 ``runs`` (the figures show 95 % confidence intervals),
    ``steps`` a paper preset refuses (``--steps 0``), or a ``--set`` that is wrong or sets a field the experiments
    set themselves (:data:`PAPER_SETS`) — before any folder is made or any run starts."""
    from commnav_swarm.scenario import ScenarioError, same_field

    if runs < 2:
        raise UsageError("--runs must be at least 2 (the figures show 95 % confidence intervals)")
    for item in overrides:
        taken = next((key for key in PAPER_SETS if same_field(item.partition("=")[0].strip(), key)), None)
        if taken is not None:
            raise UsageError(f"--set {item}: the paper's experiments set {taken} themselves")
    for preset in (*(p for point in OPERATING_POINTS.values() for p in point), *RECEDING_PRESETS):
        try:
            resolve(preset, overrides, steps=steps)
        except ScenarioError as exc:
            raise UsageError(str(exc).replace("override '", "--set '")) from None


def run_figure(preset: str, steps: int | None, seed: int | None = None, overrides: tuple[str, ...] = ()) -> History:
    """The single run a figure draws: the preset's own seed unless ``seed`` is given, with ``overrides``."""
    scn, env = prepare(preset, list(overrides), steps=steps, seed=seed)
    return sim.run(scn, env)


MULTIPATH_MODELS = ("sum_of_sinusoids", "static_field", "per_packet")
"""Fig. 8 is judged under each multipath model; the presets use the first."""
TITLES = {
    "fig3": "Fig. 3 (emulated): centralized, perfect SNR map",
    "fig4": "Fig. 4 (emulated): centralized, Rician K = 2, noisy SNR map",
    "fig7": "Fig. 7 (emulated): decentralized, perfect SNR map",
    "fig8": "Fig. 8 (emulated): decentralized, K = 2, noisy SNR map",
}
AWARENESS_PRESET = RECEDING_PRESETS[0]
"""The "where communication-awareness pays" figure: the centralized constrained geometry whose target recedes."""
AWARENESS_SPEEDS_M_S = ("0.1", "0.2", "0.3")
"""``target.trajectory.speed_m_s`` of that figure (the geometry swept): at the preset's 0.1 m/s the ring stays in
the safe disc; at 0.2 and 0.3 m/s the target walks 15 and 22 m out in the run's 75 s and its ring leaves the disc
(``navigation.partial_ring_ok``), so tracking it means leaving the region the base can reach."""
AWARENESS_WAYPOINT_M = "[[20.0, 13.5]]"
"""Where the receding target walks to: along the base–target line, far enough for 0.3 m/s × 75 s."""
AWARENESS_GAMMA0_DB = ("74", "86")
"""``channel.gamma0_db`` of that figure: the preset's 74 dB (settling ~6 dB above γ_t) and a fig4-like margin."""
AWARENESS_K = ("0", "2")
AWARENESS_CONTROLLERS = (claims.AWARE, claims.UNAWARE, "cbf-connectivity")


def suffixed(stem: str, point: str) -> str:
    """A file or folder of ``point``: the wide point keeps the paper's names (fig6.csv), others add ``_<point>``."""
    return stem if point == WIDE else f"{stem}_{point}"


def make_paper(
    out: Path,
    runs: int = 20,
    steps: int | None = None,
    jobs: int | None = None,
    on_progress: Callable[[str, int, int, Point | None], None] | None = None,
    executor: Executor | None = None,
    seed: int | None = None,
    overrides: tuple[str, ...] = (),
) -> list[dict[str, Any]]:
    """Write the figures (fig3.png … fig9.png, and ``_constrained`` ones), the sweep tables, claims.json and
    README.md into ``out``; return the claims.

    Every claim is judged at each operating point of :data:`~commnav_swarm.presets.OPERATING_POINTS` (the paper's
    presets and their constrained siblings) and carries its point and settled margin; beyond the paper come the
    learned-map extension and the "where communication-awareness pays" figure (``ext_awareness.png``). Every
    experiment uses the same ``runs`` seeds (paired seeds, see :mod:`commnav_swarm.analysis.claims`); its runs are
    kept under ``out/runs/<point>/<experiment>/``, so an interrupted ``commnav paper`` resumes. The runs go to
    ``executor`` (default: ``jobs`` local worker processes; see :func:`run_sweep`). ``seed`` is the base seed of the
    paired runs (run r's seed is derived from it and r, as in a sweep; default 0) and the seed of the single runs
    the trajectory figures draw (default: each preset's own); ``overrides`` (``--set`` items) apply to every run."""
    check_options(runs, steps, overrides)
    base_seed = 0 if seed is None else seed
    out.mkdir(parents=True, exist_ok=True)
    progress = on_progress or (lambda *_: None)

    def experiment(name: str, preset: str, vary: tuple[tuple[str, tuple[str, ...]], ...], extra: tuple[str, ...] = ()):
        spec = SweepSpec(preset, vary, runs, base_seed=base_seed, steps=steps, overrides=(*overrides, *extra))
        return run_sweep(spec, out / "runs" / name, jobs, lambda d, t, p, n=name: progress(n, d, t, p), executor)

    found: list[dict[str, Any]] = []
    for point, presets in OPERATING_POINTS.items():
        found += judge_point(out, point, presets, runs, steps, seed, overrides, experiment, progress)
    found.append(awareness_extension(out, runs, experiment))
    (out / "claims.json").write_text(json.dumps(found, indent=2))
    (out / "README.md").write_text(_readme(found, runs, steps, seed, overrides))
    return found


Experiment = Callable[..., Any]
"""``experiment(name, preset, vary, extra_overrides)`` → the sweep's outcome (runs resumable under ``runs/name``)."""


def judge_point(
    out: Path,
    point: str,
    presets: tuple[str, ...],
    runs: int,
    steps: int | None,
    seed: int | None,
    overrides: tuple[str, ...],
    experiment: Experiment,
    progress: Callable[[str, int, int, Point | None], None],
) -> list[dict[str, Any]]:
    """The paper's claims (Figs. 3–9) and the learned-map extension at one operating point, each tagged with the
    point and the settled margin of the runs it judged; the trajectory figures and the K sweeps of that point."""
    preset_of = dict(zip(PAPER_PRESETS, presets, strict=True))
    for fig, preset in preset_of.items():
        progress(f"{preset} run", 0, 1, None)
        h = run_figure(preset, steps, seed, overrides)
        title = TITLES[fig] + ("" if point == WIDE else f" — {point} operating point ({preset})")
        _save(report.plot_trajectories(h, title), out / f"{suffixed(fig, point)}.png")
        if fig == "fig4":
            title = "Fig. 5 (emulated): real SNR map (left) and the estimate the base uses (right); black = dropped"
            _save(report.plot_snr_maps(h, title), out / f"{suffixed('fig5', point)}.png")
        progress(f"{preset} run", 1, 1, None)

    def done(name: str, fig: str, vary: tuple[tuple[str, tuple[str, ...]], ...] = ()) -> list:
        outcome = experiment(f"{point}/{name}", preset_of[fig], vary)
        if outcome.failures:
            raise RuntimeError(f"{name}: {len(outcome.failures)} runs failed, e.g. {outcome.failures[0]['error']}")
        return outcome.summaries

    perfect = {fig: [s for _, s in done(fig, fig)] for fig in ("fig3", "fig7")}
    noisy: dict[str, dict[str, claims.Summaries]] = {}
    for fig in ("fig4", "fig8"):
        by = done(fig, fig, (("channel.multipath", MULTIPATH_MODELS),))
        noisy[fig] = {m: [s for p, s in by if dict(p.values)["channel.multipath"] == m] for m in MULTIPATH_MODELS}
    by_k: dict[str, dict[str, claims.Summaries]] = {}
    for fig, preset in (("fig6", "fig4"), ("fig9", "fig8")):
        by = done(fig, preset, (("channel.rician_k", K_VALUES),))
        by_k[fig] = {k: [s for p, s in by if dict(p.values)["channel.rician_k"] == k] for k in K_VALUES}
        shutil.copyfile(out / "runs" / point / fig / "results.csv", out / f"{suffixed(fig, point)}.csv")
        mode = "centralized" if fig == "fig6" else "decentralized"
        _plot_k_sweep(
            by_k[fig],
            out / f"{suffixed(fig, point)}.png",
            f"Fig. {fig[-1]} (emulated): time connected vs K ({mode}, noisy map, {runs} runs per K; {point} point)",
        )
    default = MULTIPATH_MODELS[0]
    judged: list[tuple[dict[str, Any], claims.Summaries]] = [
        (
            claims.convergence_claim(
                "3",
                "centralized, perfect map: the robots converge to the sweet-spot radius without collision",
                perfect["fig3"],
            ),
            perfect["fig3"],
        ),
        (claims.noisy_map_claim(perfect["fig3"], noisy["fig4"][default]), noisy["fig4"][default]),
        (
            claims.map_claim(
                [map_mismatch_share(preset_of["fig4"], s.seed, overrides) for s in noisy["fig4"][default]]
            ),
            noisy["fig4"][default],
        ),
        (claims.k_claim("6", "centralized", by_k["fig6"]), [s for r in by_k["fig6"].values() for s in r]),
        (
            claims.convergence_claim("7", "decentralized, perfect map: the robots converge too", perfect["fig7"]),
            perfect["fig7"],
        ),
        *(
            (
                claims.robustness_claim(m, perfect["fig3"], noisy["fig4"][m], perfect["fig7"], noisy["fig8"][m]),
                noisy["fig4"][m] + noisy["fig8"][m],
            )
            for m in MULTIPATH_MODELS
        ),
        (claims.k_claim("9", "decentralized", by_k["fig9"]), [s for r in by_k["fig9"].values() for s in r]),
        *learning_extension(out, point, preset_of, runs, experiment, overrides),
    ]
    for claim, summaries in judged:
        claim["operating_point"] = point
        claim["margin_db"] = stats.interval([claims.margin(s) for s in summaries])
    return [claim for claim, _ in judged]


def learning_extension(
    out: Path,
    point: str,
    preset_of: dict[str, str],
    runs: int,
    experiment: Experiment,
    overrides: tuple[str, ...] = (),
) -> list[tuple[dict[str, Any], claims.Summaries]]:
    """Beyond the paper: what a learned map buys at one operating point (``ext_learning.png``/``.csv``, suffixed
    for points other than the wide one; one claim per mode, with the learned runs it judged). fig4 and fig8 (of the
    point) with ``channel.knowledge`` = no_multipath and exact, and learned × the site-survey sizes of
    :data:`SURVEY_SAMPLES`, on the same paired seeds. A knowledge that cannot start a run (the exact map of these
    presets samples the multipath at the cell centres, and its fades may leave no safe disc) is reported, not
    hidden; a learned run that cannot start counts against its survey size."""
    found = []
    results: dict[str, dict[str, Any]] = {}
    for fig in ("fig4", "fig8"):
        preset = preset_of[fig]
        fixed = experiment(f"{point}/ext_{fig}_knowledge", preset, (("channel.knowledge", KNOWLEDGE),))
        name = f"{point}/ext_{fig}_learned"
        learned = experiment(
            name, preset, (("channel.learning.prior_samples", SURVEY_SAMPLES),), ("channel.knowledge=learned",)
        )
        unplannable = [f for f in learned.failures if f["error"].startswith("ScenarioError")]
        if len(unplannable) < len(learned.failures):  # anything but a map that admits no safe disc is a fault
            raise RuntimeError(f"{name}: {len(learned.failures)} runs failed, e.g. {learned.failures[0]['error']}")
        by_knowledge = {
            k: [s for p, s in fixed.summaries if dict(p.values)["channel.knowledge"] == k] for k in KNOWLEDGE
        }
        failed = {f["channel.knowledge"]: f["error"] for f in fixed.failures}
        by_prior = {
            n: [s for p, s in learned.summaries if dict(p.values)["channel.learning.prior_samples"] == n]
            for n in SURVEY_SAMPLES
        }
        reference = "exact" if len(by_knowledge["exact"]) == runs else "no_multipath"
        _, env = prepare(preset, list(overrides))
        not_started = {n: sum(f["channel.learning.prior_samples"] == n for f in unplannable) for n in SURVEY_SAMPLES}
        claim = claims.learning_claim(
            preset, reference, by_knowledge[reference], by_prior, int(env.workspace_cells.sum()), not_started
        )
        claim["not_runnable"] = {k: failed[k] for k in KNOWLEDGE if k in failed and not by_knowledge[k]}
        claim["mode"] = env.scenario.mode
        found.append((claim, [s for r in by_prior.values() for s in r]))
        results[preset] = {"fixed": by_knowledge, "learned": by_prior}
    _plot_learning(results, out / f"{suffixed('ext_learning', point)}.png", runs)
    _learning_csv(results, out / f"{suffixed('ext_learning', point)}.csv")
    return found


def awareness_extension(out: Path, runs: int, experiment: Experiment) -> dict[str, Any]:
    """Beyond the paper: where communication-awareness pays (``ext_awareness.png``/``.csv`` and one claim).
    :data:`AWARENESS_PRESET` with its target's speed swept over :data:`AWARENESS_SPEEDS_M_S` (the geometry: a ring
    inside the safe disc, then leaving it) and γ0 over :data:`AWARENESS_GAMMA0_DB` (the margin), under
    ``sum_of_sinusoids`` at each K of :data:`AWARENESS_K`, for each controller of :data:`AWARENESS_CONTROLLERS`, on
    the paired seeds. A ``--set controller=…`` of the user does not apply here: the experiment is the comparison of
    these three."""
    vary = (
        ("target.trajectory.speed_m_s", AWARENESS_SPEEDS_M_S),
        ("channel.gamma0_db", AWARENESS_GAMMA0_DB),
        ("channel.rician_k", AWARENESS_K),
        ("controller", AWARENESS_CONTROLLERS),
    )
    fixed = (
        "channel.multipath=sum_of_sinusoids",
        f"target.trajectory.waypoints_m={AWARENESS_WAYPOINT_M}",
        "navigation.partial_ring_ok=true",
    )
    outcome = experiment("ext_awareness", AWARENESS_PRESET, vary, fixed)
    if outcome.failures:
        raise RuntimeError(f"ext_awareness: {len(outcome.failures)} runs failed, e.g. {outcome.failures[0]['error']}")
    by_k: dict[str, dict[str, dict[str, claims.Summaries]]] = {k: {} for k in AWARENESS_K}
    for p, s in outcome.summaries:
        v = dict(p.values)
        point = f"{v['target.trajectory.speed_m_s']} m/s, γ0 {v['channel.gamma0_db']} dB"
        by_k[v["channel.rician_k"]].setdefault(point, {c: [] for c in AWARENESS_CONTROLLERS})[v["controller"]].append(s)
    claim = claims.awareness_claim(by_k)
    claim["preset"] = AWARENESS_PRESET
    claim["swept"] = ["target.trajectory.speed_m_s", "channel.gamma0_db"]
    every = [s for _, s in outcome.summaries]
    claim["margin_db"] = stats.interval([claims.margin(s) for s in every])
    claim["operating_point"] = "swept"
    shutil.copyfile(out / "runs" / "ext_awareness" / "results.csv", out / "ext_awareness.csv")
    _save(awareness_figure(by_k, runs), out / "ext_awareness.png")
    return claim


def awareness_figure(by_k: dict[str, dict[str, dict[str, claims.Summaries]]], runs: int):
    """Per K (rows): mean connected fraction and time-averaged sweet-spot error against each controller's own
    settled margin (mean over the runs of a sweep point), with 95 % intervals on both axes; one marker per point."""
    fig, axes = report.subplots(len(by_k), 2, figsize=(12, 4.2 * len(by_k)), squeeze=False, constrained_layout=True)
    panels = (("time connected (%)", lambda s: 100 * claims.connected(s)), ("sweet-spot error (m)", claims.avg_error))
    for row, (k, by_point) in enumerate(by_k.items()):
        for col, (label, metric) in enumerate(panels):
            ax = axes[row, col]
            for controller in AWARENESS_CONTROLLERS:
                xs = [mean_ci95([claims.margin(s) for s in by_point[g][controller]]) for g in by_point]
                ys = [mean_ci95([metric(s) for s in by_point[g][controller]]) for g in by_point]
                ax.errorbar([m for m, _ in xs], [m for m, _ in ys], xerr=[h for _, h in xs], yerr=[h for _, h in ys],
                            marker="o", ls="none", capsize=3, label=controller)  # fmt: skip
            ax.set_xlabel("settled margin over γ_t (dB)")
            ax.set_ylabel(label)
            ax.set_title(f"K = {k}: {label}", fontsize=10)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7)
    fig.suptitle(
        f"Beyond the paper: where communication-awareness pays ({AWARENESS_PRESET}: target speed and γ0 swept, "
        f"{runs} paired seeds)"
    )
    return fig


def _learning_csv(results: dict[str, dict[str, Any]], path: Path) -> None:
    import csv

    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["preset", "knowledge", "prior_samples", "seed", "connected_fraction", "rmse_m", "convergence_step",
                    "map_rmse_db_start", "map_rmse_db"])  # fmt: skip
        for preset, r in results.items():
            arms = [(k, "", runs) for k, runs in r["fixed"].items()] + [
                ("learned", n, v) for n, v in r["learned"].items()
            ]
            for knowledge, n, runs in arms:
                for s in runs:
                    row = [preset, knowledge, n, s.seed, claims.connected(s), s.rmse_m, s.convergence_step]
                    w.writerow([*row, s.map_rmse_db_start, s.map_rmse_db])


def _plot_learning(results: dict[str, dict[str, Any]], path: Path, runs: int) -> None:
    """Per preset (rows): mean connected fraction, estimation RMSE and map RMSE (start and end of the run) against
    the site-survey size of the learned map, with 95 % intervals; the fixed maps as horizontal bands."""
    metrics_ = (
        ("time connected (%)", lambda s: 100 * claims.connected(s)),
        ("target RMSE (m)", claims.rmse),
        ("map RMSE vs the true map (dB)", claims.map_rmse),
    )
    fig, axes = report.subplots(
        len(results), 3, figsize=(15, 4.2 * len(results)), squeeze=False, constrained_layout=True
    )
    colors = {"no_multipath": "tab:orange", "exact": "tab:green"}
    for row, (preset, r) in enumerate(results.items()):
        xs = [int(n) for n in r["learned"]]
        for col, (label, metric) in enumerate(metrics_):
            ax = axes[row, col]
            learned = [mean_ci95([metric(s) for s in r["learned"][n]]) for n in r["learned"]]
            ax.errorbar(xs, [m for m, _ in learned], yerr=[h for _, h in learned], marker="o", capsize=3,
                        label="learned (end of run)")  # fmt: skip
            if col == 2:
                start = [mean_ci95([float(s.map_rmse_db_start) for s in r["learned"][n]]) for n in r["learned"]]
                survey = {"marker": "s", "capsize": 3, "ls": "--", "color": "0.4", "label": "learned (survey only)"}
                ax.errorbar(xs, [m for m, _ in start], yerr=[h for _, h in start], **survey)
            for k, summaries in r["fixed"].items():
                if summaries:
                    m, h = mean_ci95([metric(s) for s in summaries])
                    ax.axhspan(m - h, m + h, color=colors[k], alpha=0.2)
                    ax.axhline(m, color=colors[k], label=f"{k} map")
            ax.set_xscale("log")
            ax.set_xlabel("site-survey samples (channel.learning.prior_samples)")
            ax.set_ylabel(label)
            ax.set_title(f"{preset}: {label}", fontsize=10)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7)
    fig.suptitle(f"Extension beyond the paper: what a learned SNR map buys ({runs} paired seeds per point)")
    _save(fig, path)


def map_mismatch_share(preset: str, seed: int, overrides: tuple[str, ...] = ()) -> float:
    """Inside the safe disc: the share of cells the base believes safe that are below γ_t in truth."""
    _, env = prepare(preset, [*overrides, f"seed={seed}"])
    pts = env.channel.grid.points_m
    inside = np.hypot(pts[..., 0] - env.disc.center_m[0], pts[..., 1] - env.disc.center_m[1]) < env.disc.radius_m
    threshold = env.scenario.channel.base_threshold_db
    believed_safe = inside & (env.channel.believed_map_db() > threshold)
    really_unsafe = believed_safe & (env.channel.true_map_db() <= threshold)
    return float(really_unsafe.sum() / max(believed_safe.sum(), 1))


def _save(fig, path: Path) -> None:
    fig.savefig(path, dpi=report.DPI, bbox_inches="tight")


def _plot_k_sweep(by_k: dict[str, claims.Summaries], path: Path, title: str) -> None:
    _save(k_sweep_figure(by_k, title), path)


def k_sweep_figure(by_k: dict[str, claims.Summaries], title: str):
    """Figs. 6 and 9: mean time connected per robot against K with 95 % intervals (clipped to 100 %), K on a
    symmetric-log axis. The y axis is fitted to the data, as the paper's figures are (from just below the lowest
    interval, in steps of 5 %, to 100 %): on a 0–100 % axis the differences the claims are about would vanish."""
    fig, ax = report.subplots(figsize=(7.5, 4.8))
    ks = list(by_k)
    robots = len(by_k[ks[0]][0].connected_fraction)
    lowest = 1.0
    for j in range(robots):
        per_k = [mean_ci95([s.connected_fraction[j] for s in by_k[k]]) for k in ks]
        lowest = min(lowest, *(max(m - h, 0.0) for m, h in per_k))
        ax.errorbar(
            [float(k) for k in ks],
            [100 * m for m, _ in per_k],
            yerr=ci_bars(per_k),
            marker="o",
            capsize=3,
            label=f"robot {j}",
        )
    ax.set_xscale("symlog", linthresh=1)
    ax.set_xticks([float(k) for k in ks], ks)
    ax.set_ylim(max(0.0, 5 * math.floor((100 * lowest - 1) / 5)), 100.5)
    ax.set_xlabel("Rician K-factor")
    ax.set_ylabel("time connected to the base (%)")
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    return fig


def _number(iv: dict[str, Any], unit: str = "", scale: float = 1.0, digits: int = 2) -> str:
    """``mean [low, high]`` of an interval, scaled, with at least ``digits`` decimals and more where the mean or the
    half-width needs them."""
    if iv.get("mean") is None:
        return "—"
    lo, hi = iv["ci95"]
    mean = scale * iv["mean"]
    d = stats.decimals(mean, scale * (hi - lo) / 2, at_least=digits)
    return f"{mean:.{d}f}{unit} [{scale * lo:.{d}f}, {scale * hi:.{d}f}]"


def _deciding_text(c: dict[str, Any]) -> str:
    """The figures the verdict rests on (``decided_by``), each with enough digits to see which side of the rule
    it falls on."""
    parts = []
    for key, value in claims.decided_by(c).items():
        if isinstance(value, dict):
            parts.append(f"`{key}` = {_number(value, digits=0)} (n = {value['n']})")
        elif isinstance(value, float):
            parts.append(f"`{key}` = {value:.{stats.decimals(value)}f}")
        else:
            parts.append(f"`{key}` = {value}")
    return "; ".join(parts)


def _measured_text(c: dict[str, Any]) -> str:
    m = c["measured"]
    fig = c["figure"]
    if fig in ("3", "7"):
        return (
            f"{m['converged_runs']}/{c['runs']} runs converged, at step {_number(m['convergence_step'], digits=1)}; "
            f"time-averaged sweet-spot error {_number(m['time_avg_sweet_spot_error_m'], ' m', digits=3)}; min "
            f"clearance {m['min_clearance_m']:.2f} m; shield activations {m['shield_activations']}"
        )
    if fig == "4":
        return (
            f"connected {_number(m['connected_fraction'], ' %', 100, 1)} (worst robot "
            f"{_number(m['worst_robot_connected_fraction'], ' %', 100, 1)}); random-search steps "
            f"{_number(m['random_search_steps'], digits=1)}; converges at step "
            f"{_number(m['convergence_step'], digits=1)} vs "
            f"{_number(m['convergence_step_fig3'], digits=1)} in Fig. 3 (paired delay "
            f"{_number(m['convergence_delay_steps'], digits=1)})"
        )
    if fig == "5":
        return (
            f"{_number(m['believed_safe_cells_really_unsafe_share'], ' %', 100, 1)} of the believed-safe cells "
            "in the disc are unsafe in truth"
        )
    if fig == "ext. learned map":
        sizes = " · ".join(
            f"{n} samples ({100 * by['share_of_cells']:.2f} % of the cells): connected "
            f"{_number(by['connected_fraction'], ' %', 100, 1)} (paired "
            f"{_number(by['connected_learned_minus_reference'], ' %', 100, 1)}), RMSE "
            f"{_number(by['rmse_m'], ' m', digits=3)}, map RMSE {_number(by['map_rmse_db_start'], ' dB')} → "
            f"{_number(by['map_rmse_db'], ' dB')}, {by['not_started']} runs could not start"
            + ("" if by["holds"] else " **(fails)**")
            for n, by in m["by_survey"].items()
        )
        return (
            f"**extension, not in the paper** — {c['reference']} map: connected "
            f"{_number(m['connected_fraction_reference'], ' %', 100, 1)}, RMSE "
            f"{_number(m['rmse_m_reference'], ' m', digits=3)}, map RMSE {_number(m['map_rmse_db_reference'], ' dB')};"
            f" learned, by survey size: {sizes}"
            + "".join(f"; {k} not runnable: {e}" for k, e in c.get("not_runnable", {}).items())
        )
    if fig == "ext. awareness":
        parts = []
        for k, at in m.items():
            row = at["by_point"][at["judged_at"]]
            controllers = ", ".join(
                f"{name} {_number(row['connected_fraction'][name], ' %', 100, 1)} connected, error "
                f"{_number(row['time_avg_sweet_spot_error_m'][name], ' m', digits=3)} at "
                f"{_number(row['margin_db'][name], ' dB', digits=1)}"
                for name in row["connected_fraction"]
            )
            parts.append(
                f"K = {k}, {at['judged_at']} (smallest margin): {controllers}; paired {claims.AWARE} − "
                f"{claims.UNAWARE}: connected {_number(row['connected_aware_minus_unaware'], ' %', 100, 1)}, error "
                f"{_number(row['error_aware_minus_unaware_m'], ' m', digits=3)}"
            )
        return "**extension, not in the paper** — " + "; ".join(parts) + " (every γ0: `ext_awareness.csv`)"
    if fig in ("6", "9"):
        by_k = " · ".join(f"K={k}: {_number(iv, ' %', 100, 1)}" for k, iv in m["connected_fraction_by_k"].items())
        gain = next(v for k, v in m.items() if k.startswith("connected_gain"))
        return f"{by_k}; paired gain {_number(gain, ' %', 100, 1)}"
    parts = []
    for name, label in (
        ("disconnected_fraction", "time disconnected"),
        ("convergence_step", "convergence step"),
        ("time_avg_sweet_spot_error_m", "avg error [m]"),
        ("rmse_m", "RMSE [m]"),
    ):
        d = m[name]
        parts.append(
            f"{label}: degradation cent. {_number(d['centralized_degradation'], digits=2)} vs dec. "
            f"{_number(d['decentralized_degradation'], digits=2)} (cent. − dec. "
            f"{_number(d['centralized_minus_decentralized'], digits=2)})"
        )
    conn = m["connected_fraction"]
    parts.append(
        f"connected (noisy) cent. {_number(conn['centralized_noisy'], ' %', 100, 1)} vs dec. "
        f"{_number(conn['decentralized_noisy'], ' %', 100, 1)}"
    )
    return f"multipath {c['multipath']}: " + "; ".join(parts)


def few_runs_warning(runs: int) -> str:
    """What ``commnav paper`` says when it judges the claims on fewer than :data:`claims.MIN_RUNS` seeds."""
    return (
        f"only {runs} paired seeds per experiment (fewer than {claims.MIN_RUNS}): the 95 % intervals are wide and a "
        "verdict may change with more runs (--runs)"
    )


def _readme(
    found: list[dict[str, Any]],
    runs: int,
    steps: int | None,
    seed: int | None = None,
    overrides: tuple[str, ...] = (),
) -> str:
    settings = "".join(f", --set {item}" for item in overrides) + (f", --seed {seed}" if seed is not None else "")
    points = list(OPERATING_POINTS)
    lines = [
        "# The paper's claims, judged on the emulation",
        "",
        f"Generated by `commnav paper` ({runs} paired seeds per experiment"
        + (f", {steps} steps per run" if steps is not None else ", preset step counts")
        + settings
        + "). Numbers are means with 95 % intervals `[low, high]` over the seeds; every claim, its numbers and its "
        "verdict are also in `claims.json`. The rule that turns numbers into a verdict is written in "
        "`commnav_swarm/analysis/claims.py` and in the project README (*The paper's claims*).",
        "",
        "Every claim is judged at two operating points: **wide** (the paper's presets fig3…fig8: the robots start "
        "between the base and the target) and **constrained** (the same world, the robots coming from the far side "
        "of the target: fig3-constrained…fig8-constrained). The margin is the settled mean-SNR margin over γ_t of the "
        "runs the verdict rests on (`operating_point.margin_db`).",
        "",
        "| figure | the paper's claim | " + " | ".join(f"{p}: verdict (margin)" for p in points) + " |",
        "|---|---|" + "---|" * len(points),
    ]
    if runs < claims.MIN_RUNS:
        lines[4:4] = [f"**Warning: {few_runs_warning(runs)}.**", ""]
    rows: dict[tuple[str, str], dict[str, dict[str, Any]]] = {}
    for c in found:
        if c["operating_point"] in points:
            rows.setdefault(claim_label(c), {})[c["operating_point"]] = c
    for by_point in rows.values():
        first = next(iter(by_point.values()))
        cells = [f"{_verdict(by_point[p])} ({margin_text(by_point[p])})" if p in by_point else "—" for p in points]
        lines.append(f"| {claim_label(first)} | {first['claim']} | " + " | ".join(cells) + " |")
    swept = [c for c in found if c["operating_point"] not in points]
    if swept:
        lines += ["", "Swept over the margin instead of judged at a point:", ""]
        lines += [f"* {claim_label(c)}: {c['claim']} — {_verdict(c)} (margins {margin_text(c)})" for c in swept]
    lines += [
        "",
        "## Measured, per operating point",
        "",
        "| figure | point | margin | measured here | verdict | decided by |",
        "|---|---|---|---|---|---|",
    ]
    for c in found:
        lines.append(
            f"| {claim_label(c)} | {c['operating_point']} | {margin_text(c)} | {_measured_text(c)} | "
            f"{_verdict(c)} | {_deciding_text(c)} |"
        )
    lines += [
        "",
        "Figures: `fig3.png` … `fig9.png` (wide point) and `fig3_constrained.png` … `fig9_constrained.png`; sweep "
        "data `fig6.csv`, `fig9.csv` (and `_constrained`); every run under `runs/<point>/`.",
        "",
        "The rows marked *Ext.* are beyond the paper: `ext_learning.png` / `ext_learning.csv` (and `_constrained`) "
        'measure what a map the base learns (site survey, then every packet; `channel.knowledge = "learned"`) buys '
        "against the fixed maps; `ext_awareness.png` / `ext_awareness.csv` put connectivity and tracking error of "
        f"{', '.join(AWARENESS_CONTROLLERS)} against the settled margin ({AWARENESS_PRESET}: the target's speed — "
        "its ring inside the safe disc, then leaving it — and γ0 swept).",
        "",
    ]
    return "\n".join(lines)


def claim_label(c: dict[str, Any]) -> str:
    """How the README and ``commnav paper`` name a claim: ``Fig. 8 (static_field)``, ``Ext. learned map
    (centralized)``."""
    where = f"Ext. {c['figure'][5:]}" if c["figure"].startswith("ext. ") else f"Fig. {c['figure']}"
    detail = c.get("multipath") or (c.get("mode") if c["figure"].startswith("ext. learned") else None)
    return f"{where} ({detail})" if detail else where


def margin_text(c: dict[str, Any]) -> str:
    """The settled margin of a claim's runs: ``6.2 dB [5.9, 6.5]``."""
    iv = c.get("margin_db")
    if not iv or iv.get("mean") is None:
        return "—"
    return f"{iv['mean']:.1f} dB [{iv['ci95'][0]:.1f}, {iv['ci95'][1]:.1f}]"


def _verdict(c: dict[str, Any]) -> str:
    return c["verdict"] if c["verdict"] == "agrees" else f"**{c['verdict']}**"
