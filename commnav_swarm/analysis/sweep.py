"""Monte Carlo sweeps: the Cartesian product of varied scenario values × runs, in parallel, resumable.

Each point is one run of a scenario with some ``--set`` overrides and a seed derived from the base seed and the run
index (the same run index gets the same seed whatever the varied values: common random numbers make comparisons
across values sharper). A finished point is saved as ``DIR/runs/<id>.json`` the moment it completes, so a sweep that
is interrupted and started again with the same ``--out`` computes only what is missing. A point that fails is
recorded with its parameters and the error; the rest of the sweep goes on.

``DIR/results.csv`` is tidy — one row per run × robot, the per-robot figures — and ``DIR/runs.csv`` has one row per
run with the run-level figures (:data:`commnav_swarm.analysis.compare.RUN_METRICS`), which results.csv does not
repeat on every robot's row. ``DIR/sweep.png`` plots every metric of the comparison table
(:mod:`commnav_swarm.analysis.compare`) against the first varied value with 95 % intervals: a number as a line, a
category (a controller) as points in the order given, labelled by its short name.
"""

from __future__ import annotations

import csv
import hashlib
import json
import tempfile
from collections.abc import Callable
from contextlib import closing
from dataclasses import asdict, dataclass, field, replace
from itertools import product
from pathlib import Path
from typing import Any, Literal, get_args

import msgspec

from commnav_swarm.analysis.executors import Executor, LocalExecutor
from commnav_swarm.errors import UsageError
from commnav_swarm.paths import write_atomically
from commnav_swarm.summary import Summary, from_builtins, to_builtins

TransportName = Literal["inprocess", "zenoh"]
"""How a sweep runs each point: in its worker's process, or as a swarm of processes over Zenoh."""
TRANSPORTS: tuple[str, ...] = get_args(TransportName)
ROW_METRICS = (
    "connected_fraction",
    "final_sweet_spot_error_m",
    "random_search_steps",
    "shield_activations",
    "uplink_margin_db_median",
    "uplink_margin_db_p5",
)
"""Columns of results.csv from each run's summary (defined in :mod:`commnav_swarm.metrics`), one value per robot.
The run-level figures are in runs.csv (:func:`run_row`)."""


@dataclass(frozen=True)
class SweepSpec:
    """What to sweep: a scenario, the varied keys and their values, how many runs of each combination."""

    scenario: str
    vary: tuple[tuple[str, tuple[str, ...]], ...]
    runs: int
    base_seed: int = 0
    steps: int | None = None
    overrides: tuple[str, ...] = ()
    transport: str = "inprocess"
    robots: int | None = None  # every run with this many robots (as `--robots`); None: the scenario's

    @property
    def keys(self) -> list[str]:
        return [k for k, _ in self.vary]

    def check(self) -> None:
        """Resolve the scenario of every combination of ``--vary`` values (with ``--set`` and ``--steps``; no maps
        are built, so this is cheap), so that a wrong key or value stops the sweep with one UsageError naming it
        before any run starts — never a sweep of failed runs."""
        from commnav_swarm.runs import resolve
        from commnav_swarm.scenario import ScenarioError

        self.check_fields()
        for point in points(replace(self, runs=1)):
            try:
                resolve(point.scenario, point_overrides(point), robots=point.robots)  # and checks the controller
            except ScenarioError as exc:
                message = str(exc).replace(f"override 'steps={self.steps}': ", f"--steps {self.steps}: ")
                for key, value in point.values:
                    message = message.replace(f"override '{key}={value}'", f"--vary {key}={value}")
                raise UsageError(message.replace("override '", "--set '")) from None

    def check_fields(self) -> None:
        """A UsageError if two settings of the sweep set one scenario field: a key varied twice (only the last
        ``--vary`` would count), a varied key that a ``--set`` also sets (the ``--set`` would be ignored), or that
        the sweep sets itself (each run's ``seed``; ``steps`` with ``--steps``)."""
        from commnav_swarm.scenario import same_field

        for i, (key, values) in enumerate(self.vary):
            varied = f"--vary {key}={','.join(values)}"
            for other, other_values in self.vary[:i]:
                if other == key:
                    raise UsageError(
                        f"--vary {key} is given twice ({other}={','.join(other_values)} and {key}={','.join(values)})"
                        f": give all its values in one --vary {key}={','.join((*other_values, *values))}"
                    )
                if same_field(other, key):
                    raise UsageError(
                        f"--vary {other}={','.join(other_values)} and {varied} set the same field: vary it once"
                    )
            if same_field("seed", key):
                raise UsageError(f"{varied}: the sweep sets each run's seed itself (from --seed and the run index)")
            if self.steps is not None and same_field("steps", key):
                raise UsageError(f"{varied} and --steps {self.steps} both set steps: drop one of them")
            for item in self.overrides:
                if same_field(item.partition("=")[0], key):
                    raise UsageError(f"{varied} and --set {item} set the same field (the --set would be ignored)")


@dataclass(frozen=True)
class Point:
    """One run of a sweep."""

    values: tuple[tuple[str, str], ...]  # (varied key, value as written)
    run: int
    seed: int
    scenario: str
    steps: int | None
    overrides: tuple[str, ...]
    transport: str
    robots: int | None = None

    @property
    def id(self) -> str:
        """The point's name in a sweep folder (a hash of everything that makes its run): a run is reused when the
        same point is asked for again. ``robots`` counts only when it is given, so folders of earlier sweeps keep
        their names."""
        fields = asdict(self)
        if fields["robots"] is None:
            del fields["robots"]
        return hashlib.sha256(json.dumps(fields, sort_keys=True).encode()).hexdigest()[:16]

    @property
    def label(self) -> str:
        return ", ".join(f"{k}={v}" for k, v in self.values) + f", run {self.run} (seed {self.seed})"


@dataclass
class Outcome:
    """What a sweep did: rows written, points computed now, points reused, failures."""

    rows: list[dict[str, Any]]
    computed: int
    reused: int
    failures: list[dict[str, Any]] = field(default_factory=list)
    summaries: list[tuple[Point, Summary]] = field(default_factory=list)  # every finished run's, in point order
    runs: list[dict[str, Any]] = field(default_factory=list)  # the rows of runs.csv, in point order


def parse_vary(items: list[str]) -> tuple[tuple[str, tuple[str, ...]], ...]:
    """``key=v1,v2,…`` items → ((key, (v1, v2, …)), …); raises ValueError naming the bad item."""
    out = []
    for item in items:
        key, sep, values = item.partition("=")
        vals = tuple(v.strip() for v in values.split(",") if v.strip())
        if not sep or not key.strip() or not vals:
            raise UsageError(f"--vary {item!r}: expected key=value1,value2,… e.g. channel.rician_k=0,2,16")
        out.append((key.strip(), vals))
    return tuple(out)


def run_seed(base_seed: int, run: int) -> int:
    """The seed of run ``run``: a hash of (base seed, run index), so runs are independent yet reproducible."""
    digest = hashlib.blake2b(f"{base_seed}/{run}".encode(), digest_size=8).digest()
    return int.from_bytes(digest, "little") >> 2  # < 2**62: a valid scenario seed


def points(spec: SweepSpec) -> list[Point]:
    """Every (combination of varied values) × run, in a stable order."""
    combos = product(*[[(k, v) for v in values] for k, values in spec.vary]) if spec.vary else [()]
    return [
        Point(
            tuple(combo),
            run,
            run_seed(spec.base_seed, run),
            spec.scenario,
            spec.steps,
            spec.overrides,
            spec.transport,
            spec.robots,
        )
        for combo in combos
        for run in range(spec.runs)
    ]


def point_overrides(point: Point) -> list[str]:
    """The ``--set`` items that make a point's scenario: the sweep's own, the varied values, seed and steps."""
    overrides = [*point.overrides, *(f"{k}={v}" for k, v in point.values), f"seed={point.seed}"]
    if point.steps is not None:
        overrides.append(f"steps={point.steps}")
    return overrides


def run_point(point: Point) -> Summary:
    """Run one point (in this process, or as a swarm of processes over Zenoh) and return its summary."""
    overrides = point_overrides(point)
    if point.transport == "zenoh":
        from commnav_swarm.launch.run_point import run_swarm
        from commnav_swarm.options import UpOptions

        with tempfile.TemporaryDirectory() as tmp:  # a run that failed raises RunFailed, kept as this point's error
            opts = UpOptions(
                scenario=point.scenario, overrides=tuple(overrides), robots=point.robots, record=Path(tmp) / "run.mcap"
            )
            return run_swarm(opts).summary
    from commnav_swarm import sim
    from commnav_swarm.history import summary
    from commnav_swarm.runs import prepare

    scn, env = prepare(point.scenario, overrides, robots=point.robots)
    return summary(sim.run(scn, env))


def _safe_run(point: Point) -> dict[str, Any]:
    """Worker entry: a summary, or the error — a failing point must not take the sweep down."""
    try:
        return {"ok": True, "summary": run_point(point)}
    except Exception as exc:
        return {"ok": False, "error": f"{type(exc).__name__}: {exc}"}


def _identity(point: Point, summary: Summary) -> dict[str, Any]:
    """The columns that say which run a row belongs to (scenario, mode, varied values, run, seed, steps, transport)."""
    values = dict(point.values)
    base: dict[str, Any] = {"scenario": summary.scenario, "mode": summary.mode}
    base.update({k: v for k, v in values.items() if k not in base})
    base.update({"run": point.run, "seed": point.seed, "steps": summary.steps, "transport": point.transport})
    return base


def run_row(point: Point, summary: Summary) -> dict[str, Any]:
    """The run's row of runs.csv: its identity and run-level figures."""
    from commnav_swarm.analysis.compare import run_metrics

    return {**_identity(point, summary), **run_metrics(summary)}


def rows_of(point: Point, summary: Summary) -> list[dict[str, Any]]:
    """One tidy row per robot (the columns :data:`ROW_METRICS`)."""
    base = _identity(point, summary)
    return [
        {
            **base,
            "robot": j,
            "connected_fraction": summary.connected_fraction[j],
            "final_sweet_spot_error_m": summary.final.sweet_spot_error_m[j],
            "random_search_steps": summary.random_search_steps[j],
            "shield_activations": summary.shield_activations[j],
            "uplink_margin_db_median": summary.uplink_margin_db.median[j],
            "uplink_margin_db_p5": summary.uplink_margin_db.p5[j],
        }
        for j in range(summary.robots)
    ]


def _saved_run(path: Path) -> Summary | None:
    """The summary a finished point saved, or None when it must be computed again: a file an earlier version
    wrote whose summary lacks a field of :class:`~commnav_swarm.summary.Summary` (or holds one of another type)."""
    try:
        return from_builtins(json.loads(path.read_text())["summary"])
    except (msgspec.ValidationError, KeyError, TypeError):
        return None


def run_sweep(
    spec: SweepSpec,
    out_dir: Path,
    jobs: int | None = None,
    on_progress: Callable[[int, int, Point | None], None] | None = None,
    executor: Executor | None = None,
) -> Outcome:
    """Run every missing point, then write results.csv, failures and sweep.png.

    The points run on ``executor`` (:mod:`commnav_swarm.analysis.executors`; default: ``jobs`` local worker
    processes). Whatever runs them, each finished run is saved at once and the files are built from the saved runs in
    point order, so results.csv is the same for every executor and degree of parallelism."""
    out_dir.mkdir(parents=True, exist_ok=True)
    done_dir = out_dir / "runs"
    done_dir.mkdir(exist_ok=True)
    todo_all = points(spec)
    finished: dict[str, Summary] = {}
    for p in todo_all:
        f = done_dir / f"{p.id}.json"
        saved = _saved_run(f) if f.is_file() else None
        if saved is not None:
            finished[p.id] = saved
    todo = [p for p in todo_all if p.id not in finished]
    reused = len(todo_all) - len(todo)
    progress = on_progress or (lambda *_: None)
    progress(reused, len(todo_all), None)
    failed: dict[str, dict[str, Any]] = {}

    def keep(p: Point, result: dict[str, Any]) -> None:
        if result["ok"]:
            record = {"point": asdict(p), "summary": to_builtins(result["summary"])}
            # atomic: an interrupted or failed write (a full disk) leaves no half file
            write_atomically(done_dir / f"{p.id}.json", lambda f: f.write(json.dumps(record)))
            finished[p.id] = result["summary"]
        else:
            failed[p.id] = {**dict(p.values), "run": p.run, "seed": p.seed, "error": result["error"]}

    completed = reused
    # closing(): an interrupt while this loop saves a run still shuts the executor's work down at once.
    with closing((executor or LocalExecutor(jobs)).map_unordered(_safe_run, todo)) as results:
        for p, result in results:
            keep(p, result)
            completed += 1
            progress(completed, len(todo_all), p)

    done = [(p, finished[p.id]) for p in todo_all if p.id in finished]
    rows = [r for p, s in done for r in rows_of(p, s)]
    failures = [failed[p.id] for p in todo if p.id in failed]  # in point order, as the rows, whatever finished first
    run_rows = [run_row(p, s) for p, s in done]
    write_csv(out_dir / "results.csv", rows, spec.keys)
    write_csv(out_dir / "runs.csv", run_rows, spec.keys, run_columns(spec.keys))
    write_failures(out_dir / "failures.csv", failures)
    if rows and spec.vary:
        plot_sweep(run_rows, spec.vary, out_dir / "sweep.png", title=f"{spec.scenario}: {spec.runs} runs per value")
    return Outcome(rows, len(todo) - len(failures), reused, failures, done, run_rows)


def _identity_columns(varied: list[str]) -> list[str]:
    cols = ["scenario", "mode"] + [k for k in varied if k not in ("scenario", "mode")]
    return [*cols, "run", "seed", "steps", "transport"]


def columns(varied: list[str]) -> list[str]:
    """The columns of results.csv."""
    return [*_identity_columns(varied), "robot", *ROW_METRICS]


def run_columns(varied: list[str]) -> list[str]:
    """The columns of runs.csv."""
    from commnav_swarm.analysis.compare import RUN_METRICS

    return [*_identity_columns(varied), *RUN_METRICS]


def write_csv(path: Path, rows: list[dict[str, Any]], varied: list[str], fieldnames: list[str] | None = None) -> None:
    """results.csv (or, with ``fieldnames``, another table of the sweep's rows such as runs.csv), replaced only once
    complete (a full disk leaves the previous one, never a partial file)."""

    def write(f: Any) -> None:
        writer = csv.DictWriter(f, fieldnames=fieldnames or columns(varied))
        writer.writeheader()
        writer.writerows(rows)

    write_atomically(path, write)


def write_failures(path: Path, failures: list[dict[str, Any]]) -> None:
    if not failures:
        path.unlink(missing_ok=True)
        return
    names = list(dict.fromkeys(k for f in failures for k in f))

    def write(f: Any) -> None:
        writer = csv.DictWriter(f, fieldnames=names)
        writer.writeheader()
        writer.writerows(failures)

    write_atomically(path, write)


def _number(text: Any) -> float | str:
    try:
        return float(text)
    except (TypeError, ValueError):
        return str(text)


def plot_sweep(
    runs: list[dict[str, Any]], vary: tuple[tuple[str, tuple[str, ...]], ...], path: Path, title: str = ""
) -> None:
    """sweep.png: :func:`sweep_figure`, replaced only once complete."""
    fig = sweep_figure(runs, vary, title)
    write_atomically(path, lambda f: fig.savefig(f, format="png", dpi=110), binary=True)


def sweep_figure(runs: list[dict[str, Any]], vary: tuple[tuple[str, tuple[str, ...]], ...], title: str = "") -> Any:
    """Every metric of the comparison table (one panel each) against the first varied value, mean and 95 % interval
    over the runs; one series per combination of the other varied values. A numeric value is a position on the x
    axis joined by a line; a category (a controller, a mode) is a group of points in the order given, labelled by
    its short name, the series side by side. Drawn without pyplot: the caller's backend and figures are untouched."""
    from commnav_swarm.analysis.compare import METRICS, comparison, short_name
    from commnav_swarm.recording.report import subplots

    table = comparison(runs, vary, None)
    (x_key, xs), others = vary[0], [k for k, _ in vary[1:]]
    numeric = all(isinstance(_number(x), float) for x in xs)
    series = list(dict.fromkeys(tuple(g["values"][k] for k in others) for g in table["groups"]))
    cols = min(3, len(METRICS))
    rows_ = -(-len(METRICS) // cols)
    fig, axes = subplots(rows_, cols, figsize=(5.2 * cols, 4.0 * rows_), constrained_layout=True, squeeze=False)
    width = 0.6 / max(len(series), 1)
    for ax, metric in zip(axes.ravel(), METRICS, strict=False):
        for i, other in enumerate(series):
            points = []
            for rank, x in enumerate(xs):
                group = next(
                    (g for g in table["groups"] if g["values"] == {x_key: x, **dict(zip(others, other, strict=True))}),
                    None,
                )
                iv = group["metrics"][metric.column] if group else None
                if iv and iv["mean"] is not None:
                    at = float(x) if numeric else rank + (i - (len(series) - 1) / 2) * width
                    points.append((at, iv["mean"], iv["mean"] - iv["ci95"][0], iv["ci95"][1] - iv["mean"]))
            if numeric:
                points.sort()
            label = ", ".join(f"{k}={short_name(v)}" for k, v in zip(others, other, strict=True)) or None
            ax.errorbar(
                [p[0] for p in points],
                [p[1] for p in points],
                yerr=[[p[2] for p in points], [p[3] for p in points]],
                marker="o",
                capsize=3,
                ls="-" if numeric else "none",
                label=label,
            )
        if not numeric:
            ax.set_xticks(range(len(xs)), [short_name(x) for x in xs])
            ax.set_xlim(-0.5, len(xs) - 0.5)
        ax.set_xlabel(x_key)
        ax.set_ylabel(metric.label)
        ax.grid(alpha=0.3)
        if series != [()]:
            ax.legend(fontsize=7)
    for ax in axes.ravel()[len(METRICS) :]:
        ax.set_visible(False)
    if title:
        fig.suptitle(title)
    return fig
