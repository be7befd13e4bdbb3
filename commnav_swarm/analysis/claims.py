"""The paper's claims (Figs. 3–9), each judged by a written rule on paired-seed statistics.

Every experiment runs the same ``runs`` seeds (run r has the same seed in every experiment), so a comparison between
two experiments is a mean of per-seed differences with a 95 % Student-t interval — a paired test: the seed's
luck cancels and only the difference the claim is about remains.

Every claim names the measured figures its verdict rests on (``decided_by``: keys of ``measured``, ``table.key`` for a
nested one), so a reader of ``claims.json`` or the README sees the very numbers the rule compared.

**The verdict rule.** A difference is *significant* when its 95 % interval excludes 0. A claim made of parts gets
"agrees" when every part holds, "partly" when some do, "disagrees" when none does. The parts, per figure:

* Figs. 3 and 7 (convergence with a perfect map): every run converges (``metrics.convergence_step``), and no run
  collides (clearance > 0). "partly": at least half of the runs converge and none collides.
* Fig. 4 (noisy map, centralized): robots lose the base from time to time (mean connected fraction below 1, its
  interval too), they search randomly (random-search steps significantly > 0), they take longer to converge than
  with the perfect map of Fig. 3 (paired difference significantly > 0).
* Fig. 5 (map mismatch): inside the safe disc, some of the cells the base believes safe are below γ_t in truth (mean
  share significantly > 0).
* Figs. 6 and 9 (connectivity against K; Fig. 9 "similar behavior to Fig. 6", so one rule for both):
  connectivity at the largest K exceeds that at K = 0 (paired, significant), and connectivity at K = 0 is lost
  "considerably" (at least 5 % of the time, :data:`~commnav_swarm.metrics.CONSIDERABLE_LOSS`). A gain of the
  claimed sign that is not significant makes "partly", never "agrees".
* Fig. 8 (decentralized is more robust to map uncertainty): for each metric — time disconnected, convergence step,
  time-averaged sweet-spot error, estimation RMSE — the degradation from perfect to noisy map (noisy − perfect, per
  seed) is compared between the modes (centralized − decentralized, per seed). Losing the base is part of
  robustness, so connectivity counts like the others (convergence alone would favour the decentralized mode by
  design: its robots act on their own estimates). "agrees": decentralized degrades significantly less on at least
  one metric and significantly more on none; "disagrees": significantly more on at least one and less on none;
  "partly" otherwise. Judged under each multipath model.
* Extension "learned map" (beyond the paper): a map learned by the base from a small site survey (at most
  ``SMALL_SURVEY_SHARE`` of the map cells) and the packets keeps the robots as connected and tracks as well as the
  reference map (the exact map where one can be planned with, else the map of the mean SNR the paper's base is
  given). Judged at every survey size of the experiment: a size holds when the paired difference learned −
  reference of the mean connected fraction is not significantly below 0, that of the estimation RMSE is not
  significantly above 0, and every run could start (its survey's map admitted a safe disc; a run that could not
  start counts against the size). "agrees": every size holds; "partly": some do; "disagrees": none does.
* Extension "where communication-awareness pays" (beyond the paper): the paper's navigation function
  (``paper-nf``) against the same law without the communication term (``nf-no-comm``), paired seeds, at the
  smallest settled margin of the sweep, under each K: it keeps more connectivity (paired difference of the mean
  connected fraction significantly > 0) and costs tracking error (paired difference of the time-averaged
  sweet-spot error significantly > 0). The verdict combines the parts of every K.

Every claim of ``commnav paper`` is judged at each operating point (:data:`~commnav_swarm.presets.OPERATING_POINTS`)
and carries the settled margin of its runs (``margin_db``, :func:`~commnav_swarm.metrics.operating_point`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

from commnav_swarm.analysis.stats import fraction_interval, interval, nonnegative_interval
from commnav_swarm.metrics import CONSIDERABLE_LOSS
from commnav_swarm.summary import Summary

MIN_RUNS = 10
"""Below this many paired seeds ``commnav paper`` warns: the intervals are wide, a verdict may flip with more runs."""
SMALL_SURVEY_SHARE = 0.05
"""The extension's "small" site survey: at most this share of the map cells inside the workspace."""

Summaries = list[Summary]
"""Run summaries of one experiment, in run order (run r: seed of run r)."""


def differences(a: Summaries, b: Summaries, metric: Callable[[Summary], float]) -> dict[int, float]:
    """Seed → metric(b's run) − metric(a's run), for the seeds both experiments ran."""
    by_seed = {s.seed: metric(s) for s in a}
    return {s.seed: metric(s) - by_seed[s.seed] for s in b if s.seed in by_seed}


def paired(a: Summaries, b: Summaries, metric: Callable[[Summary], float]) -> dict[str, Any]:
    """Interval of metric(b[r]) − metric(a[r]) over the runs r present in both (matched by seed)."""
    return interval(list(differences(a, b, metric).values()))


def above_zero(iv: dict[str, Any]) -> bool:
    return iv["n"] > 1 and iv["ci95"][0] is not None and iv["ci95"][0] > 0.0


def below_zero(iv: dict[str, Any]) -> bool:
    return iv["n"] > 1 and iv["ci95"][1] is not None and iv["ci95"][1] < 0.0


def decided_by(claim: dict[str, Any]) -> dict[str, Any]:
    """The measured figures (dotted path → value) the claim's verdict rests on. A path walks ``measured`` taking,
    at each level, the longest prefix that is a key there, so keys that hold dots themselves (a K of "0.5", a sweep
    point "0.3 m/s, γ0 74 dB") need no escaping."""
    out = {}
    for path in claim["decided_by"]:
        value: Any = claim["measured"]
        rest = path
        while rest:
            key = next(k for k in sorted(value, key=len, reverse=True) if rest == k or rest.startswith(k + "."))
            value, rest = value[key], rest[len(key) + 1 :]
        out[path] = value
    return out


def verdict(parts: Sequence[bool]) -> str:
    if all(parts):
        return "agrees"
    return "partly" if any(parts) else "disagrees"


# --- per-run figures -------------------------------------------------------------------------------------------


def convergence(s: Summary) -> float:
    """Convergence step, or the run length where the run never converged (censored: a lower bound)."""
    return float(s.convergence_step if s.convergence_step is not None else s.steps)


def connected(s: Summary) -> float:
    return sum(s.connected_fraction) / len(s.connected_fraction)


def worst_connected(s: Summary) -> float:
    return min(s.connected_fraction)


def searching(s: Summary) -> float:
    return float(sum(s.random_search_steps))


def avg_error(s: Summary) -> float:
    return float(s.time_avg_sweet_spot_error_m) if s.time_avg_sweet_spot_error_m is not None else math.nan


def rmse(s: Summary) -> float:
    return float(s.rmse_m) if s.rmse_m is not None else math.nan


def disconnected(s: Summary) -> float:
    """The share of the time the robots were not connected to the base (mean over the robots)."""
    return 1.0 - connected(s)


def margin(s: Summary) -> float:
    """The run's settled margin over γ_t [dB] (``operating_point.margin_db``), NaN where no robot was alive."""
    value = s.operating_point.margin_db
    return float(value) if value is not None else math.nan


DEGRADATION_METRICS: dict[str, Callable[[Summary], float]] = {
    "disconnected_fraction": disconnected,
    "convergence_step": convergence,
    "time_avg_sweet_spot_error_m": avg_error,
    "rmse_m": rmse,
}


# --- the claims --------------------------------------------------------------------------------------------------


def convergence_claim(figure: str, claim: str, runs: Summaries) -> dict[str, Any]:
    converged = sum(s.convergence_step is not None for s in runs)
    # Clear of every body and inside the safe disc (its edge is where the constraint of Eq. 15 holds): the two are
    # separate summary fields, and the claim needs both.
    clear = all((s.min_clearance_m or 0.0) > 0.0 and (s.min_disc_margin_m or 0.0) > 0.0 for s in runs)
    share = converged / max(len(runs), 1)
    return {
        "figure": figure,
        "claim": claim,
        "verdict": "agrees" if share == 1.0 and clear else ("partly" if share >= 0.5 and clear else "disagrees"),
        "runs": len(runs),
        "decided_by": ["converged_runs", "min_clearance_m", "min_disc_margin_m"],
        "measured": {
            "converged_runs": converged,
            "convergence_step": nonnegative_interval([convergence(s) for s in runs]),
            "time_avg_sweet_spot_error_m": nonnegative_interval([avg_error(s) for s in runs]),
            "min_clearance_m": min((s.min_clearance_m for s in runs), default=None),
            "min_disc_margin_m": min((s.min_disc_margin_m for s in runs), default=None),
            "shield_activations": sum(sum(s.shield_activations) for s in runs),
            "connected_fraction": fraction_interval([connected(s) for s in runs]),
        },
    }


def noisy_map_claim(perfect: Summaries, noisy: Summaries) -> dict[str, Any]:
    conn = fraction_interval([connected(s) for s in noisy])
    search = nonnegative_interval([searching(s) for s in noisy])
    slower = paired(perfect, noisy, convergence)
    loses = conn["n"] > 1 and conn["ci95"][1] is not None and conn["ci95"][1] < 1.0
    return {
        "figure": "4",
        "claim": "with Rician K = 2 and a map without multipath, robots lose the base from time to time, search "
        "randomly (jitter) and take longer to converge than in Fig. 3",
        "verdict": verdict([loses, above_zero(search), above_zero(slower)]),
        "runs": len(noisy),
        "decided_by": ["connected_fraction", "random_search_steps", "convergence_delay_steps"],
        "measured": {
            "connected_fraction": conn,
            "worst_robot_connected_fraction": fraction_interval([worst_connected(s) for s in noisy]),
            "random_search_steps": search,
            "convergence_step": nonnegative_interval([convergence(s) for s in noisy]),
            "convergence_step_fig3": nonnegative_interval([convergence(s) for s in perfect]),
            "convergence_delay_steps": slower,
        },
    }


def map_claim(shares: Sequence[float]) -> dict[str, Any]:
    iv = fraction_interval(shares)
    return {
        "figure": "5",
        "claim": "the map the base can estimate (no multipath) differs from the real one: some cells it believes "
        "safe are not",
        "verdict": verdict([above_zero(iv)]),
        "runs": len(shares),
        "decided_by": ["believed_safe_cells_really_unsafe_share"],
        "measured": {"believed_safe_cells_really_unsafe_share": iv},
    }


def k_claim(figure: str, mode: str, by_k: dict[str, Summaries]) -> dict[str, Any]:
    """Figs. 6 and 9, one rule (module docstring): a significant paired gain from the smallest to the largest K,
    and a considerable loss at the smallest."""
    ks = sorted(by_k, key=float)
    gain = paired(by_k[ks[0]], by_k[ks[-1]], connected)
    at_zero = fraction_interval([connected(s) for s in by_k[ks[0]]])
    parts = [above_zero(gain), at_zero["mean"] is not None and 1.0 - at_zero["mean"] >= CONSIDERABLE_LOSS]
    claim = (
        "centralized: connectivity is lost considerably at low K and improves as K grows"
        if figure == "6"
        else "decentralized: similar behavior to Fig. 6 (connectivity lost considerably at low K, improving as K grows)"
    )
    judged = verdict(parts)
    if judged == "disagrees" and gain["mean"] is not None and gain["mean"] > 0.0:
        judged = "partly"  # the trend has the claimed sign but is within the noise of these runs
    return {
        "figure": figure,
        "claim": claim,
        "verdict": judged,
        "runs": len(by_k[ks[0]]),
        "decided_by": [f"connected_gain_k{ks[-1]}_minus_k{ks[0]}", f"connected_fraction_by_k.{ks[0]}"],
        "mode": mode,
        "measured": {
            "connected_fraction_by_k": {k: fraction_interval([connected(s) for s in by_k[k]]) for k in ks},
            f"connected_gain_k{ks[-1]}_minus_k{ks[0]}": gain,
        },
    }


def robustness_claim(
    model: str, cent_perfect: Summaries, cent_noisy: Summaries, dec_perfect: Summaries, dec_noisy: Summaries
) -> dict[str, Any]:
    """Fig. 8: per metric, (centralized degradation) − (decentralized degradation), paired by seed."""
    measured: dict[str, Any] = {}
    less, more = [], []
    for name, metric in DEGRADATION_METRICS.items():
        cent = differences(cent_perfect, cent_noisy, metric)
        dec = differences(dec_perfect, dec_noisy, metric)
        advantage = interval([cent[k] - dec[k] for k in cent if k in dec])
        measured[name] = {
            "centralized_degradation": interval(list(cent.values())),
            "decentralized_degradation": interval(list(dec.values())),
            "centralized_minus_decentralized": advantage,
        }
        less.append(above_zero(advantage))
        more.append(below_zero(advantage))
    measured["random_search_steps"] = {
        "centralized_noisy": nonnegative_interval([searching(s) for s in cent_noisy]),
        "decentralized_noisy": nonnegative_interval([searching(s) for s in dec_noisy]),
    }
    measured["connected_fraction"] = {
        "centralized_noisy": fraction_interval([connected(s) for s in cent_noisy]),
        "decentralized_noisy": fraction_interval([connected(s) for s in dec_noisy]),
        "worst_robot_centralized_noisy": fraction_interval([worst_connected(s) for s in cent_noisy]),
        "worst_robot_decentralized_noisy": fraction_interval([worst_connected(s) for s in dec_noisy]),
    }
    if any(less) and not any(more):
        judged = "agrees"
    elif any(more) and not any(less):
        judged = "disagrees"
    else:
        judged = "partly"
    return {
        "figure": "8",
        "claim": "the decentralized mode is more robust to SNR-map uncertainty than the centralized one (it degrades "
        "less from perfect to noisy map)",
        "verdict": judged,
        "runs": len(dec_noisy),
        "decided_by": [f"{name}.centralized_minus_decentralized" for name in DEGRADATION_METRICS],
        "multipath": model,
        "measured": measured,
    }


def map_rmse(s: Summary) -> float:
    return float(s.map_rmse_db) if s.map_rmse_db is not None else math.nan


def learning_claim(
    preset: str,
    reference_name: str,
    reference: Summaries,
    by_prior: dict[str, Summaries],
    cells: int,
    not_started: dict[str, int] | None = None,
) -> dict[str, Any]:
    """The extension's claim (module docstring), judged at every survey size of ``by_prior`` (size → runs that
    started); ``not_started``: size → runs whose survey's map admitted no safe disc (they could not start and count
    against their size)."""
    failed = {n: (not_started or {}).get(n, 0) for n in by_prior}
    sizes = sorted(by_prior, key=int)
    by_survey: dict[str, Any] = {}
    holds = []
    for n in sizes:
        learned = by_prior[n]
        conn = paired(reference, learned, connected)
        err = paired(reference, learned, rmse)
        ok = bool(learned) and bool(reference) and not below_zero(conn) and not above_zero(err) and failed[n] == 0
        holds.append(ok)
        by_survey[n] = {
            "holds": ok,
            "not_started": failed[n],
            "share_of_cells": int(n) / cells,
            "connected_fraction": fraction_interval([connected(s) for s in learned]),
            "connected_learned_minus_reference": conn,
            "rmse_m": nonnegative_interval([rmse(s) for s in learned]),
            "rmse_learned_minus_reference_m": err,
            "convergence_step": nonnegative_interval([convergence(s) for s in learned]),
            "map_rmse_db_start": nonnegative_interval([float(s.map_rmse_db_start) for s in learned]),
            "map_rmse_db": nonnegative_interval([map_rmse(s) for s in learned]),
        }
    return {
        "figure": "ext. learned map",
        "claim": f"beyond the paper ({preset}): a map learned from a small site survey (≤ {100 * SMALL_SURVEY_SHARE:g} "
        "% of the map cells) and the packets keeps the robots as connected and tracks as well as the "
        f"{reference_name} map, at every survey size",
        "verdict": verdict(holds) if holds else "disagrees",
        "runs": len(reference),
        "decided_by": [
            f"by_survey.{n}.{part}"
            for n in sizes
            for part in ("connected_learned_minus_reference", "rmse_learned_minus_reference_m", "not_started")
        ],
        "not_started": sum(failed.values()),
        "preset": preset,
        "reference": reference_name,
        "survey_samples": [int(n) for n in sizes],
        "survey_share_of_cells": max((int(n) for n in sizes), default=0) / cells,
        "measured": {
            "connected_fraction_reference": fraction_interval([connected(s) for s in reference]),
            "rmse_m_reference": nonnegative_interval([rmse(s) for s in reference]),
            "convergence_step_reference": nonnegative_interval([convergence(s) for s in reference]),
            "map_rmse_db_reference": nonnegative_interval([map_rmse(s) for s in reference]),
            "by_survey": by_survey,
        },
    }


AWARE, UNAWARE = "paper-nf", "nf-no-comm"
"""The controllers the "where communication-awareness pays" claim compares (others are reported beside them)."""


def awareness_claim(by_k: dict[str, dict[str, dict[str, Summaries]]]) -> dict[str, Any]:
    """Beyond the paper (module docstring): ``by_k`` is K → sweep point (a geometry and a γ0) → controller → runs.
    Judged at the point whose :data:`AWARE` runs settled with the smallest mean margin, under each K."""
    parts: list[bool] = []
    measured: dict[str, Any] = {}
    decided: list[str] = []
    for k, by_point in by_k.items():
        rows: dict[str, Any] = {}
        for point, by_controller in by_point.items():
            aware = by_controller.get(AWARE, [])
            rows[point] = {
                "margin_db": {c: interval([margin(s) for s in runs]) for c, runs in by_controller.items()},
                "connected_fraction": {
                    c: fraction_interval([connected(s) for s in runs]) for c, runs in by_controller.items()
                },
                "time_avg_sweet_spot_error_m": {
                    c: nonnegative_interval([avg_error(s) for s in runs]) for c, runs in by_controller.items()
                },
                "connected_aware_minus_unaware": paired(by_controller.get(UNAWARE, []), aware, connected),
                "error_aware_minus_unaware_m": paired(by_controller.get(UNAWARE, []), aware, avg_error),
            }
        smallest = min(rows, key=lambda p: _mean_or_inf(rows[p]["margin_db"].get(AWARE)))
        parts += [
            above_zero(rows[smallest]["connected_aware_minus_unaware"]),
            above_zero(rows[smallest]["error_aware_minus_unaware_m"]),
        ]
        measured[k] = {"judged_at": smallest, "by_point": rows}
        decided += [
            f"{k}.by_point.{smallest}.{name}"
            for name in ("connected_aware_minus_unaware", "error_aware_minus_unaware_m")
        ]
    first = next(iter(by_k.values()), {})
    runs = len(next(iter(first.values()), {}).get(AWARE, [])) if first else 0
    return {
        "figure": "ext. awareness",
        "claim": "beyond the paper: communication-aware navigation keeps connectivity where the margin is small; it "
        "costs tracking error",
        "verdict": verdict(parts) if parts else "disagrees",
        "runs": runs,
        "decided_by": decided,
        "measured": measured,
    }


def _mean_or_inf(iv: dict[str, Any] | None) -> float:
    return iv["mean"] if iv is not None and iv["mean"] is not None else math.inf
