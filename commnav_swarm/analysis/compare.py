"""The comparison a sweep ends with: per combination of varied values, each run-level metric with its 95 % interval,
and the paired difference against a baseline value (``commnav sweep --baseline``), without writing pandas.

The numbers come from the run-level rows (``runs.csv``: one row per run), themselves from each run's summary, so a
reader can recompute every cell from the files. Every combination runs the same seeds (run r has the same seed
for every value: :func:`commnav_swarm.analysis.sweep.run_seed`), so a difference against the baseline is the mean
of per-seed differences with a Student-t interval — paired, as in :mod:`commnav_swarm.analysis.claims`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from commnav_swarm.analysis.stats import FRACTION, NON_NEGATIVE, decimals, interval
from commnav_swarm.errors import UsageError
from commnav_swarm.summary import Summary


@dataclass(frozen=True)
class Metric:
    """One run-level figure of the table: its runs.csv column, a label, and its range (clipped intervals)."""

    column: str
    label: str
    of_summary: Callable[[Summary], float | None]
    bounds: tuple[float, float] | None = None


def _mean(values: Sequence[float | None]) -> float | None:
    known = [float(v) for v in values if v is not None]
    return sum(known) / len(known) if known else None


METRICS = (
    Metric(
        "connected_fraction_mean",
        "connected fraction",
        lambda s: _mean(s.connected_fraction),
        FRACTION,
    ),
    Metric(
        "time_avg_sweet_spot_error_m",
        "time-avg. sweet-spot error [m]",
        lambda s: s.time_avg_sweet_spot_error_m,
        NON_NEGATIVE,
    ),
    Metric("rmse_m", "tracking RMSE [m]", lambda s: s.rmse_m, NON_NEGATIVE),
    Metric("convergence_step", "convergence step", lambda s: s.convergence_step, NON_NEGATIVE),
    Metric(
        "margin_db",
        "settled margin [dB]",
        lambda s: s.operating_point.margin_db,
    ),
    Metric(
        "shield_activations_total",
        "shield activations",
        lambda s: sum(s.shield_activations),
        NON_NEGATIVE,
    ),
)
"""The table's metrics (defined in :mod:`commnav_swarm.metrics`): the connected fraction is the mean over the
robots, shield activations the total over the robots, the settled margin the run's ``operating_point.margin_db``
(median over the robots of their median base-link margin over γ_t); convergence is over the runs that converged
(the count is beside it: a run that never converged has no step to average)."""
RUN_METRICS = (*(m.column for m in METRICS), "random_search_steps_total", "min_clearance_m", "min_disc_margin_m")
"""Columns of runs.csv after the run's identity: the table's metrics, then the rest of the run-level figures."""


def run_metrics(summary: Summary) -> dict[str, Any]:
    """The run-level figures of one run (the metric columns of runs.csv)."""
    out: dict[str, Any] = {m.column: m.of_summary(summary) for m in METRICS}
    out["random_search_steps_total"] = sum(summary.random_search_steps)
    out["min_clearance_m"] = summary.min_clearance_m
    out["min_disc_margin_m"] = summary.min_disc_margin_m
    return out


def short_name(value: str) -> str:
    """How a varied value is labelled: a controller ``path/file.py:Attr`` or ``package.module:attr`` by its
    attribute, any other path by its file name, everything else as written."""
    return value.rpartition(":")[2].rsplit("/", 1)[-1] or value


def parse_baseline(text: str | None, vary: Sequence[tuple[str, Sequence[str]]]) -> tuple[str, str] | None:
    """``--baseline`` (``VALUE`` of the first varied key, or ``KEY=VALUE``) → (key, value); the first value of the
    first varied key when ``text`` is None; None without varied keys. UsageError naming the option if the value is
    not one the sweep varies."""
    if not vary:
        if text is not None:
            raise UsageError(f"--baseline {text!r}: the sweep varies nothing (add --vary)")
        return None
    values = dict(vary)
    if text is None:
        return vary[0][0], vary[0][1][0]
    key, sep, value = text.partition("=")
    if not sep or key not in values:
        key, value = vary[0][0], text
    if value not in values[key]:
        raise UsageError(f"--baseline {text!r}: not a value of --vary {key} (expected one of {', '.join(values[key])})")
    return key, value


def comparison(
    runs: Sequence[dict[str, Any]], vary: Sequence[tuple[str, Sequence[str]]], baseline: tuple[str, str] | None
) -> dict[str, Any]:
    """The table: one group per combination of varied values (in the order given), each with every metric's
    interval over its runs and, but for the baseline's own groups, the paired difference (group − baseline, by seed)
    against the group that differs from it only in the baseline's key."""
    keys = [k for k, _ in vary]
    combos: dict[tuple[str, ...], list[dict[str, Any]]] = {}
    for row in runs:
        combos.setdefault(tuple(str(row[k]) for k in keys), []).append(row)
    groups = []
    for combo, rows in combos.items():
        values = dict(zip(keys, combo, strict=True))
        group: dict[str, Any] = {
            "values": values,
            "runs": len(rows),
            "converged_runs": sum(r["convergence_step"] not in (None, "") for r in rows),
            "metrics": {m.column: interval([_number(r[m.column]) for r in rows], m.bounds) for m in METRICS},
            "vs_baseline": None,
        }
        if baseline is not None and values[baseline[0]] != baseline[1]:
            reference = combos.get(tuple(baseline[1] if k == baseline[0] else values[k] for k in keys), [])
            group["vs_baseline"] = {m.column: _paired(reference, rows, m.column) for m in METRICS}
        groups.append(group)
    return {
        "baseline": None if baseline is None else {"key": baseline[0], "value": baseline[1]},
        "metrics": {m.column: m.label for m in METRICS},
        "groups": groups,
    }


def _number(value: Any) -> float | None:
    return None if value is None or value == "" else float(value)


def _paired(reference: Sequence[dict[str, Any]], rows: Sequence[dict[str, Any]], column: str) -> dict[str, Any]:
    """Interval of row − reference over the seeds both have a value for."""
    by_seed = {int(r["seed"]): _number(r[column]) for r in reference}
    diffs = []
    for r in rows:
        a, b = by_seed.get(int(r["seed"])), _number(r[column])
        if a is not None and b is not None:
            diffs.append(b - a)
    return interval(diffs)


def _cell(iv: dict[str, Any] | None) -> str:
    if iv is None:
        return "baseline"
    if iv["mean"] is None:
        return "—"
    lo, hi = iv["ci95"]
    d = decimals(iv["mean"], (hi - lo) / 2, at_least=1)
    return f"{iv['mean']:.{d}f} [{lo:.{d}f}, {hi:.{d}f}]"


def format_table(table: dict[str, Any]) -> str:
    """The comparison as two aligned text tables: the metrics per group, then the paired differences."""
    groups = table["groups"]
    if not groups:
        return "no finished runs to compare"
    keys = list(groups[0]["values"])
    head = [*keys, "runs", *table["metrics"].values()]

    def lines(cells_of: Callable[[dict[str, Any]], list[str]], header: list[str]) -> list[str]:
        rows = [header, *([*(short_name(g["values"][k]) for k in keys), *cells_of(g)] for g in groups)]
        widths = [max(len(r[i]) for r in rows) for i in range(len(header))]
        return ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip() for r in rows]

    def metrics(g: dict[str, Any]) -> list[str]:
        cells = [_cell(g["metrics"][c]) for c in table["metrics"]]
        cells[list(table["metrics"]).index("convergence_step")] += f" ({g['converged_runs']}/{g['runs']} converged)"
        return [str(g["runs"]), *cells]

    out = ["mean [95 % interval] per run", *lines(metrics, head)]
    if table["baseline"] is not None:
        b = table["baseline"]
        out += [
            "",
            f"paired difference (value − baseline {b['key']}={short_name(b['value'])}, same seeds) [95 % interval]",
            *lines(lambda g: [str(g["runs"]), *(_diff(g, c) for c in table["metrics"])], head),
        ]
    return "\n".join(out)


def _diff(group: dict[str, Any], column: str) -> str:
    if group["vs_baseline"] is None:
        return "baseline"
    text = _cell(group["vs_baseline"][column])
    return text if text.startswith(("-", "—")) else "+" + text
