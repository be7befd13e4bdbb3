"""The Python API: run a scenario in process or as a swarm of processes, sweep it, load a recording.

Importable from the package root (``commnav_swarm.simulate`` …). The ``commnav`` commands ``sim``, ``up``,
``sweep`` and ``report`` are thin layers over these functions, so a script or a notebook gets the same runs, the
same files and the same one-line errors (:mod:`commnav_swarm.errors`: a :class:`~commnav_swarm.errors.UsageError`
— a :class:`~commnav_swarm.scenario.ScenarioError` names the field — for a wrong argument, a
:class:`~commnav_swarm.errors.DataError` for an unusable file) as a CLI user.

Scenario settings are given as ``overrides``: a mapping of the dotted paths ``--set`` takes to Python values
(``{"channel.rician_k": 2, "target.trajectory.kind": "static"}``), turned into ``--set`` items by
:func:`commnav_swarm.runs.override_items`.
"""

from __future__ import annotations

import contextlib
import tempfile
import typing
import warnings
from collections.abc import Callable, Iterable, Iterator, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from commnav_swarm.errors import CommnavError, DataError, UsageError
from commnav_swarm.launch.run_point import run_swarm
from commnav_swarm.options import UpOptions
from commnav_swarm.paths import input_file, output_dir, output_file
from commnav_swarm.presets import DEFAULT_PRESET
from commnav_swarm.run import Run
from commnav_swarm.runs import override_items, prepare, read_value, setting_text
from commnav_swarm.scenario import Mode

if TYPE_CHECKING:
    import pandas

    from commnav_swarm.analysis.sweep import Outcome, Point

Overrides = Mapping[str, Any] | Iterable[str] | None
"""Scenario settings: ``{"dotted.path": value}``, or ``--set`` items as text (``["channel.rician_k=2"]``)."""


def simulate(
    scenario: str | Path = DEFAULT_PRESET,
    *,
    seed: int | None = None,
    steps: int | None = None,
    robots: int | None = None,
    overrides: Overrides = None,
    mode: str | None = None,
    record: str | Path | None = None,
) -> Run:
    """Run a scenario in this process (deterministic: the same scenario and seed give the same run).

    ``scenario`` is a preset (``fig3``, ``fig4``, ``fig7``, ``fig8``) or a TOML file; ``seed``, ``steps`` (of
    ``dt_s`` each), ``robots`` (the number of robots), ``mode`` (``centralized``/``decentralized``) and
    ``overrides`` change it as ``commnav sim`` does. ``record`` also writes the run to that MCAP file (a new path).
    """
    scn, env = prepare(scenario, override_items(overrides), mode=mode, steps=steps, seed=seed, robots=robots)
    target = output_file(Path(record), "--record") if record is not None else None
    from commnav_swarm import sim

    return Run.of(sim.run(scn, env, record=target), source=target)


def swarm(
    scenario: str | Path = DEFAULT_PRESET,
    *,
    seed: int | None = None,
    steps: int | None = None,
    robots: int | None = None,
    overrides: Overrides = None,
    mode: str | None = None,
    clock: str = "lockstep",
    rate_hz: float | None = None,
    record: str | Path | None = None,
    on_progress: Callable[[dict[str, Any]], None] | None = None,
    on_notice: Callable[[str], None] | None = None,
    **options: Any,
) -> Run:
    """Run a scenario as a swarm of processes over Zenoh — what ``commnav up`` does — and return when it is done.

    A router runs in this process; world, channel proxy, base, one process per robot and the recorder are child
    processes, and the Run is read back from the recording (``record``: a new MCAP path; default
    ``runs/<scenario>-seed<seed>-<time>.mcap``, node logs beside it). With ``clock="lockstep"`` the run equals
    :func:`simulate` of the same scenario and seed; ``"realtime"`` ticks at ``rate_hz`` (default 1/dt_s) on the wall
    clock. ``options`` are the other fields of :class:`~commnav_swarm.options.UpOptions` (``listen``, ``connect``,
    ``phase_timeout_s``, ``secure``, ``foxglove`` …). ``on_progress`` gets live figures (step, % connected, mean
    sweet-spot error [m]) and ``on_notice`` messages such as the live view's address.

    Returns the Run when every step completed (``run.failures`` names a node that was lost on the way). Raises
    :class:`~commnav_swarm.run.RunFailed` if the run did not complete, and on Ctrl-C (SIGINT) or SIGTERM stops
    every child, finishes the recording and raises :class:`~commnav_swarm.run.RunInterrupted` (a
    KeyboardInterrupt) holding the steps that completed.
    """
    opts = UpOptions(
        scenario=scenario,
        overrides=tuple(override_items(overrides)),
        mode=mode,
        robots=robots,
        steps=steps,
        seed=seed,
        clock=clock,
        rate_hz=rate_hz,
        record=Path(record) if record is not None else None,
        **options,
    )
    return run_swarm(opts, on_progress, on_notice)


def load(path: str | Path) -> Run:
    """A recording read back (an MCAP file of ``commnav up``, :func:`swarm`, or a run recorded in process), through
    the same history the simulator builds. Raises DataError for a file that is not a readable recording."""
    path = input_file(Path(path))
    from commnav_swarm.recording.mcap_log import read_history

    try:
        history = read_history(path)
    except CommnavError:
        raise
    except Exception as exc:
        raise DataError(f"{path}: not a readable commnav recording ({type(exc).__name__}: {exc})") from exc
    return Run.of(history, source=path)


def sweep(
    scenario: str | Path = DEFAULT_PRESET,
    *,
    vary: Mapping[str, Iterable[Any]] | Iterable[str],
    runs: int = 20,
    seed: int = 0,
    executor: str = "local",
    scheduler: str | None = None,
    out: str | Path | None = None,
    steps: int | None = None,
    overrides: Overrides = None,
    transport: str = "inprocess",
    jobs: int | None = None,
    on_progress: Callable[[int, int, Point | None], None] | None = None,
    per: str = "robot",
    robots: int | None = None,
    mode: str | None = None,
) -> pandas.DataFrame | list[dict[str, Any]]:
    """A Monte Carlo sweep: every combination of the ``vary`` values × ``runs`` seeds; the table of results.csv.

    ``vary`` maps dotted paths to the values to try (``{"channel.rician_k": [0, 2, 8]}``), or is a list of
    ``--vary`` items (``["channel.rician_k=0,2,8"]``). Run r's seed is derived from ``seed`` and r (the same for
    every combination); ``steps`` and ``overrides`` apply to every run. ``executor`` says where the runs go:
    ``local`` (``jobs`` worker processes, default one per core) or ``dask`` (dask.distributed, the ``[dask]``
    extra: a LocalCluster of ``jobs`` workers, or the cluster of ``scheduler``, ``tcp://HOST:8786``).
    ``transport="zenoh"`` runs each point as a swarm of processes (:func:`swarm`). With ``out`` (a folder) every
    finished run is saved there at once, with results.csv, failures.csv and sweep.png, and calling again with the
    same arguments computes only what is missing; without it, a temporary folder is used and removed.
    ``on_progress(done, total, point)`` is called as runs finish. ``robots`` and ``mode`` set every run's number of
    robots and mode (as ``--robots`` and ``--mode``; default: the scenario's).

    Returns one row per run × robot (``per="robot"``: the columns of results.csv) or per run (``per="run"``: the
    run-level figures of runs.csv — RMSE, convergence, time-averaged error …), varied values as the scenario read
    them, so numbers are numbers: a pandas DataFrame when pandas is installed (the ``[analysis]`` extra), else a
    list of dicts. A run that fails is left out with a RuntimeWarning naming its parameters and the error.
    """
    if per not in ("robot", "run"):
        raise UsageError(f"per must be 'robot' (results.csv) or 'run' (runs.csv), not {per!r}")
    with _sweep_folder(out) as folder:
        outcome = run_sweep(
            scenario,
            vary=vary,
            runs=runs,
            seed=seed,
            executor=executor,
            scheduler=scheduler,
            out=folder,
            steps=steps,
            overrides=overrides,
            transport=transport,
            jobs=jobs,
            on_progress=on_progress,
            robots=robots,
            mode=mode,
        )
    for failure in outcome.failures:
        warnings.warn(f"sweep: {describe_failure(failure)}", RuntimeWarning, stacklevel=2)
    varied = [key for key, _ in vary_items(vary)]
    if per == "run":
        return results_table(outcome.runs, varied, run_columns=True)
    return results_table(outcome.rows, varied)


def run_sweep(
    scenario: str | Path,
    *,
    vary: Mapping[str, Iterable[Any]] | Iterable[str],
    runs: int,
    seed: int,
    executor: str,
    scheduler: str | None,
    out: Path,
    steps: int | None,
    overrides: Overrides,
    transport: str,
    jobs: int | None,
    on_progress: Callable[[int, int, Point | None], None] | None,
    robots: int | None = None,
    mode: str | None = None,
) -> Outcome:
    """:func:`sweep` into the folder ``out``, returning what ``commnav sweep`` reports: the rows, how many runs were
    computed and reused, and the failures."""
    from commnav_swarm.analysis import sweep as sweeps
    from commnav_swarm.analysis.executors import open_executor

    if transport not in sweeps.TRANSPORTS:
        raise UsageError(f"--transport must be one of {', '.join(sweeps.TRANSPORTS)}, not {transport!r}")
    if runs < 1:
        raise UsageError("--runs must be at least 1")
    modes = typing.get_args(Mode)
    if mode is not None and mode not in modes:
        raise UsageError(f"--mode must be {' or '.join(modes)}, not {mode!r}")
    items = (*override_items(overrides), *([f"mode={mode}"] if mode is not None else []))
    spec = sweeps.SweepSpec(str(scenario), vary_items(vary), runs, seed, steps, items, transport, robots)
    spec.check()  # every varied and overridden value against the scenario, before any run starts
    folder = output_dir(Path(out), "--out")
    with open_executor(executor, scheduler, jobs) as runner:
        return sweeps.run_sweep(spec, folder, on_progress=on_progress, executor=runner)


def vary_items(vary: Mapping[str, Iterable[Any]] | Iterable[str]) -> tuple[tuple[str, tuple[str, ...]], ...]:
    """The varied keys and their values as ``--vary`` texts, from a mapping of Python values or ``--vary`` items."""
    from commnav_swarm.analysis.sweep import parse_vary

    if isinstance(vary, str):
        raise UsageError(f"vary: expected a mapping of dotted paths to values or a list of items, not {vary!r}")
    if not isinstance(vary, Mapping):
        return parse_vary(list(vary))
    out = []
    for key, values in vary.items():
        texts = tuple(setting_text(v) for v in ([values] if isinstance(values, str) else values))
        if not texts:
            raise UsageError(f"vary {key!r}: give at least one value")
        out.append((key, texts))
    return tuple(out)


def results_table(
    rows: list[dict[str, Any]], varied: list[str], run_columns: bool = False
) -> pandas.DataFrame | list[dict[str, Any]]:
    """The rows of results.csv (or of runs.csv), varied values read back as the scenario read them (``"2"`` → 2);
    a DataFrame when pandas is installed."""
    from commnav_swarm.analysis import sweep as sweeps

    typed = [{**row, **{k: read_value(str(row[k])) for k in varied if k in row}} for row in rows]
    try:
        import pandas
    except ImportError:
        return typed
    return pandas.DataFrame(typed, columns=(sweeps.run_columns if run_columns else sweeps.columns)(varied))


def describe_failure(failure: dict[str, Any]) -> str:
    """One failed sweep run: its parameters, then the error."""
    where = ", ".join(f"{k}={v}" for k, v in failure.items() if k != "error")
    return f"run failed ({where}): {failure['error']}"


@contextlib.contextmanager
def _sweep_folder(out: str | Path | None) -> Iterator[Path]:
    if out is not None:
        yield Path(out)
        return
    with tempfile.TemporaryDirectory(prefix="commnav-sweep-") as tmp:
        yield Path(tmp)
