"""Means with 95 % intervals, the one statistic every table, figure and claim of the analysis prints.

A mean of a few paired runs is reported with its Student-t interval; a share's interval is clipped to [0, 1] and
an error's at 0, so that no printed interval claims more than the quantity can be. Printing keeps
:data:`SIGNIFICANT` digits of the smallest number a verdict rests on.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any


def mean_ci95(values: list[float]) -> tuple[float, float]:
    """Mean and the half-width of its 95 % confidence interval (Student t)."""
    import numpy as np
    from scipy import stats

    a = np.asarray(values, dtype=float)
    if a.size < 2:
        return float(a.mean()), 0.0
    return float(a.mean()), float(stats.t.ppf(0.975, a.size - 1) * a.std(ddof=1) / np.sqrt(a.size))


def ci_bars(stats: list[tuple[float, float]]) -> list[list[float]]:
    """Asymmetric error bars in % for (mean, 95 % half-width) of fractions, clipped to [0, 100] %."""
    return [[100 * min(h, m) for m, h in stats], [100 * min(h, 1 - m) for m, h in stats]]


FRACTION = (0.0, 1.0)
"""The range of a share (connected fraction, share of cells): its interval is clipped to it."""
NON_NEGATIVE = (0.0, math.inf)
"""The range of an error, a step or a count: its interval is clipped at 0 (a difference's is not)."""


SIGNIFICANT = 2
"""A printed interval shows at least this many significant digits of its mean and of its half-width, so a verdict
that rests on 2.6 mm is not printed as 0.00."""
MAX_DECIMALS = 6


def decimals(*values: float, at_least: int = 0) -> int:
    """Decimals that show :data:`SIGNIFICANT` significant digits of the smallest non-zero |value|."""
    sizes = [abs(v) for v in values if v is not None and math.isfinite(v)]
    sizes = [v for v in sizes if v > 1e-9 * max(sizes, default=0.0)]  # 0, and rounding noise such as 1e-18
    if not sizes:
        return at_least
    return min(MAX_DECIMALS, max(at_least, SIGNIFICANT - 1 - math.floor(math.log10(min(sizes)))))


def interval(values: Sequence[float], bounds: tuple[float, float] | None = None) -> dict[str, Any]:
    """Mean, 95 % interval and count of finite values; the interval clipped to ``bounds`` (the quantity's range:
    the Student-t interval of shares near 1 would otherwise claim more than 100 %)."""
    finite = [float(v) for v in values if v is not None and math.isfinite(float(v))]
    if not finite:
        return {"mean": None, "ci95": [None, None], "n": 0}
    mean, half = mean_ci95(finite)
    low, high = mean - half, mean + half
    if bounds is not None:
        low, high = max(low, bounds[0]), min(high, bounds[1])
    return {"mean": mean, "ci95": [low, high], "n": len(finite)}


def nonnegative_interval(values: Sequence[float]) -> dict[str, Any]:
    """:func:`interval` of a quantity that cannot be negative (an error, a step, a count), clipped at 0."""
    return interval(values, NON_NEGATIVE)


def fraction_interval(values: Sequence[float]) -> dict[str, Any]:
    """:func:`interval` of shares, clipped to [0, 1]."""
    return interval(values, FRACTION)
