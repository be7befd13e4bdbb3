"""Each claim rule of :mod:`commnav_swarm.analysis.claims` on synthetic run summaries whose verdict is known.

The summaries carry only the fields the rules read; seeds pair the runs of two experiments. Nothing here runs a
scenario, so no test depends on how a controller comes out on a preset.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import msgspec
import numpy as np
import pytest

from commnav_swarm import metrics
from commnav_swarm.analysis import claims
from commnav_swarm.summary import OperatingPoint, Summary, from_builtins

SEEDS = range(12)


TEMPLATE = from_builtins(json.loads((Path(__file__).parent / "data" / "fig3_summary_60.json").read_text()))
"""A real summary whose fields the synthetic runs replace (every rule reads a Summary, as sweeps hand them)."""


def run(seed: int, connected: float = 1.0, error_m: float = 0.1, rmse_m: float = 0.05, converged: int | None = 50,
        margin_db: float = 6.0, robots: int = 4, map_rmse_db: float = 3.0) -> Summary:  # fmt: skip
    """A summary with the fields the rules read; ``connected`` is every robot's connected fraction."""
    jitter = 1e-3 * ((seed * 7919) % 13 - 6)  # per-seed noise, so an interval has a width
    return msgspec.structs.replace(
        TEMPLATE,
        seed=seed,
        steps=300,
        connected_fraction=[min(1.0, max(0.0, connected + jitter))] * robots,
        time_avg_sweet_spot_error_m=error_m + jitter,
        rmse_m=rmse_m + jitter,
        convergence_step=converged,
        random_search_steps=[3] * robots,
        min_clearance_m=0.5,
        min_disc_margin_m=0.5,
        shield_activations=[0] * robots,
        map_rmse_db_start=map_rmse_db + 1.0,
        map_rmse_db=map_rmse_db,
        operating_point=OperatingPoint(**metrics.operating_point([margin_db] * robots)),
    )


def runs(**kw) -> list[dict]:
    return [run(s, **kw) for s in SEEDS]


@pytest.mark.parametrize(
    ("at_zero", "at_sixteen", "expected"),
    [
        (0.80, 0.95, "agrees"),  # considerable loss at K = 0 and a significant gain
        (0.98, 0.999, "partly"),  # a significant gain, but the loss at K = 0 is not considerable
        (0.80, 0.80, "partly"),  # a considerable loss that K does not cure
        (0.98, 0.98, "disagrees"),
    ],
)
@pytest.mark.parametrize(("figure", "mode"), [("6", "centralized"), ("9", "decentralized")])
def test_figs_6_and_9_share_one_rule(figure: str, mode: str, at_zero: float, at_sixteen: float, expected: str) -> None:
    by_k = {
        "0": runs(connected=at_zero),
        "2": runs(connected=(at_zero + at_sixteen) / 2),
        "16": runs(connected=at_sixteen),
    }
    c = claims.k_claim(figure, mode, by_k)
    assert c["verdict"] == expected
    assert set(claims.decided_by(c)) == {"connected_gain_k16_minus_k0", "connected_fraction_by_k.0"}


def test_fig_8_counts_a_connectivity_degradation() -> None:
    perfect_c, perfect_d = runs(connected=1.0), runs(connected=1.0)
    # Both modes degrade equally on every metric but connectivity, where the decentralized one loses less.
    noisy_c = runs(connected=0.80, error_m=0.2, rmse_m=0.1, converged=80)
    noisy_d = runs(connected=0.95, error_m=0.2, rmse_m=0.1, converged=80)
    c = claims.robustness_claim("sum_of_sinusoids", perfect_c, noisy_c, perfect_d, noisy_d)
    assert c["verdict"] == "agrees"
    gap = c["measured"]["disconnected_fraction"]["centralized_minus_decentralized"]
    assert gap["ci95"][0] > 0 and math.isclose(gap["mean"], 0.15, abs_tol=0.01)
    assert "disconnected_fraction.centralized_minus_decentralized" in c["decided_by"]
    # The decentralized mode converging sooner does not outweigh it losing the base more.
    worse = claims.robustness_claim(
        "sum_of_sinusoids", perfect_c, runs(connected=0.95, converged=90), perfect_d, runs(connected=0.80, converged=60)
    )
    assert worse["verdict"] == "partly"
    same = claims.robustness_claim("sum_of_sinusoids", perfect_c, noisy_c, perfect_d, noisy_c)
    assert same["verdict"] == "partly"  # no significant difference either way
    only_worse = claims.robustness_claim("static_field", perfect_c, noisy_d, perfect_d, noisy_c)
    assert only_worse["verdict"] == "disagrees"


def test_convergence_and_noisy_map_rules() -> None:
    assert claims.convergence_claim("3", "c", runs())["verdict"] == "agrees"
    half = runs()[:6] + runs(converged=None)[6:]
    assert claims.convergence_claim("3", "c", half)["verdict"] == "partly"
    crossed = [msgspec.structs.replace(s, min_disc_margin_m=-1.0) for s in runs()]
    assert claims.convergence_claim("7", "c", crossed)["verdict"] == "disagrees"  # left the safe disc
    perfect = runs(converged=40)
    assert claims.noisy_map_claim(perfect, runs(connected=0.9, converged=60))["verdict"] == "agrees"
    never_lost = [
        msgspec.structs.replace(s, random_search_steps=[0] * 4, connected_fraction=[1.0] * 4) for s in perfect
    ]
    assert claims.noisy_map_claim(perfect, never_lost)["verdict"] == "disagrees"


def test_learned_map_is_judged_at_every_survey_size_and_counts_runs_that_could_not_start() -> None:
    reference = runs(connected=0.95)
    good = {n: runs(connected=0.95) for n in ("25", "100", "400", "2000")}
    assert claims.learning_claim("fig4", "no_multipath", reference, good, 45_000)["verdict"] == "agrees"
    # The smallest survey loses connectivity: judged at 2000 alone this would agree.
    small_fails = dict(good, **{"25": runs(connected=0.7)})
    c = claims.learning_claim("fig4", "no_multipath", reference, small_fails, 45_000)
    assert c["verdict"] == "partly" and not c["measured"]["by_survey"]["25"]["holds"]
    # Two runs of a size that could not start make that size fail, even if the rest are as good.
    c = claims.learning_claim("fig4", "no_multipath", reference, good, 45_000, {"100": 2})
    assert c["verdict"] == "partly" and c["not_started"] == 2 and claims.decided_by(c)["by_survey.100.not_started"] == 2
    bad = {n: runs(connected=0.7) for n in good}
    assert claims.learning_claim("fig4", "no_multipath", reference, bad, 45_000)["verdict"] == "disagrees"


def awareness_runs(aware_gain: float, aware_cost_m: float) -> dict:
    """K → γ0 → controller → runs: at the smallest margin the aware controller gains ``aware_gain`` of connected
    fraction and ``aware_cost_m`` of error over the unaware one; at the wide point they are equal."""
    out = {}
    for k in ("0", "2"):
        out[k] = {
            "74": {
                claims.AWARE: runs(connected=0.8 + aware_gain, error_m=0.1 + aware_cost_m, margin_db=5.0),
                claims.UNAWARE: runs(connected=0.8, error_m=0.1, margin_db=4.0),
            },
            "86": {
                claims.AWARE: runs(connected=0.99, margin_db=17.0),
                claims.UNAWARE: runs(connected=0.99, margin_db=17.0),
            },
        }
    return out


@pytest.mark.parametrize(
    ("gain", "cost", "expected"), [(0.1, 0.05, "agrees"), (0.1, 0.0, "partly"), (0.0, 0.0, "disagrees")]
)
def test_awareness_claim_is_judged_at_the_smallest_margin(gain: float, cost: float, expected: str) -> None:
    c = claims.awareness_claim(awareness_runs(gain, cost))
    assert c["verdict"] == expected
    assert {c["measured"][k]["judged_at"] for k in ("0", "2")} == {"74"}
    assert set(claims.decided_by(c)) == {
        f"{k}.by_point.74.{name}"
        for k in ("0", "2")
        for name in ("connected_aware_minus_unaware", "error_aware_minus_unaware_m")
    }
    figures = claims.decided_by(c)  # a K or a point holding a dot is still one key
    assert (
        figures["0.by_point.74.connected_aware_minus_unaware"]
        is c["measured"]["0"]["by_point"]["74"]["connected_aware_minus_unaware"]
    )


def test_operating_point_follows_the_rayleigh_loss_at_the_settled_margin() -> None:
    wide, constrained = metrics.operating_point([17.0, 18.0, 16.0]), metrics.operating_point([6.0, 5.0, 7.0])
    assert wide["regime"] == "wide" and constrained["regime"] == "constrained"
    assert wide["margin_db"] == 17.0 and constrained["margin_db"] == 6.0  # the median over the robots
    # The same loss as the Rician formula at K = 0, and the border is where it reaches a considerable share.
    assert math.isclose(constrained["rayleigh_loss"], float(metrics.still_robot_loss_probability(6.0, 0.0)))
    border = -10.0 * np.log10(-np.log(1.0 - metrics.CONSIDERABLE_LOSS))
    assert metrics.operating_point([border - 0.01])["regime"] == "constrained"
    assert metrics.operating_point([border + 0.01])["regime"] == "wide"
    assert metrics.operating_point([None, None])["regime"] is None
