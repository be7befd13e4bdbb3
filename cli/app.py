"""``commnav``: parse, load the scenario, call one library function, print. Nothing else lives here."""

from __future__ import annotations

import json
import re
import sys
import threading
from pathlib import Path
from typing import Annotated, Any

import typer
from commnav_cli.channel_cmd import channel_app
from commnav_cli.options_cli import options_command, shared_option
from commnav_cli.scenario_cmd import scenario_app

from commnav_swarm import __version__
from commnav_swarm.analysis.executors import ExecutorName
from commnav_swarm.analysis.sweep import TransportName
from commnav_swarm.control.registry import ControllerError
from commnav_swarm.errors import CommnavError, DataError
from commnav_swarm.options import NodeOptions, SwarmOptions, UpOptions, flag_of
from commnav_swarm.paths import input_file, output_dir, output_file
from commnav_swarm.presets import DEFAULT_PRESET
from commnav_swarm.processes import ROLE, role_names
from commnav_swarm.scenario import MAX_ROBOTS, ScenarioError
from commnav_swarm.summary import Summary
from commnav_swarm.summary import to_json as summary_json

app = typer.Typer(
    name="commnav",
    help="Communication-aware multi-robot target tracking: simulate, run as a Zenoh swarm, record, report.",
    no_args_is_help=False,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,  # help texts are plain: "[foxglove]" is an extra's name, not markup
)

# Options `sim` and `sweep` share with `up`: one definition each, in commnav_swarm.options.
ScenarioOpt = shared_option(UpOptions, "scenario")
ModeOpt = shared_option(UpOptions, "mode")
StepsOpt = shared_option(UpOptions, "steps")
SeedOpt = shared_option(UpOptions, "seed")
SetOpt = shared_option(UpOptions, "overrides")
SwarmOpt = shared_option(NodeOptions, "swarm")  # up names each run anew; the others default to `default`
JsonOpt = Annotated[bool, typer.Option("--json", help="Print exactly one JSON object (the run summary).")]
RobotsOpt = Annotated[
    int | None, typer.Option("--robots", help="Number of robots (as `commnav up --robots`; default: the scenario's).")
]
ForceOpt = Annotated[bool, typer.Option("--force", help="Replace the files of an earlier run in --out.")]


def _version(value: bool) -> None:
    if value:
        typer.echo(f"commnav {__version__}")
        raise typer.Exit()


@app.callback(invoke_without_command=True)
def root(
    ctx: typer.Context,
    version: Annotated[
        bool, typer.Option("--version", callback=_version, is_eager=True, help="Show the version and exit.")
    ] = False,
    debug: Annotated[
        bool,
        typer.Option(
            "--debug",
            envvar="COMMNAV_DEBUG",
            help="On a controller's error, also print its traceback (the file and line of each call in its code) "
            "before the one-line error.",
        ),
    ] = False,
) -> None:
    """With no command: run the default swarm (see ``commnav up --help``)."""
    _SESSION["debug"] = debug
    if ctx.invoked_subcommand is None:
        ctx.invoke(up)


_SESSION: dict[str, bool] = {"debug": False}
"""What the root options asked for, read by :func:`main` when it prints an error."""


ZENOH_CONFIG_FLAG = flag_of(SwarmOptions, "zenoh_config")
CERTS_FLAG = flag_of(UpOptions, "certs")


def renamed(value: Any, old_value: Any, old: str, new: str) -> Any:
    """The value of an option given by its new name ``new`` or its old, hidden one ``old`` (kept so that scripts
    keep working; a warning names the new one); both at once is a usage error."""
    if old_value is None:
        return value
    if value is not None:
        fail(f"{old} is the old name of {new}: give {new} once")
    typer.echo(f"commnav: warning: {old} is deprecated, use {new}", err=True)
    return old_value


def fail(message: str, code: int = 2) -> None:
    """Print a one-line error (no traceback) and exit with ``code``."""
    typer.echo(f"commnav: error: {message}", err=True)
    raise typer.Exit(code)


class Activity:
    """A transient spinner on stderr while a command works (``sim``, ``report``): shown only on a terminal, only
    once the work has taken more than :attr:`DELAY_S`, never with ``--json``; it is gone before anything else is
    printed, so an error stays one line."""

    DELAY_S = 1.0

    def __init__(self, text: str, enabled: bool = True) -> None:
        from rich.console import Console

        self.console = Console(stderr=True)
        self.text = text
        self.enabled = enabled and self.console.is_terminal
        self.lock = threading.Lock()
        self.status: Any = None
        self.timer: threading.Timer | None = None
        self.stopped = False

    def __enter__(self) -> Activity:
        if self.enabled:
            self.timer = threading.Timer(self.DELAY_S, self._show)
            self.timer.daemon = True
            self.timer.start()
        return self

    def _show(self) -> None:
        with self.lock:
            if not self.stopped:
                self.status = self.console.status(self.text)
                self.status.start()

    def __exit__(self, *_exc: object) -> None:
        with self.lock:
            self.stopped = True
            if self.timer is not None:
                self.timer.cancel()
            if self.status is not None:
                self.status.stop()


def bar_enabled(json_out: bool = False) -> bool:
    """Whether a progress bar may be drawn on stderr: on a terminal, and not with --json."""
    return not json_out and sys.stderr.isatty()


@app.command()
def sim(
    scenario: ScenarioOpt = DEFAULT_PRESET,
    mode: ModeOpt = None,
    steps: StepsOpt = None,
    seed: SeedOpt = None,
    set_: SetOpt = None,
    robots: RobotsOpt = None,
    record: Annotated[Path | None, typer.Option("--record", help="Also write the run to this MCAP file.")] = None,
    json_out: JsonOpt = False,
) -> None:
    """Run a scenario in one process (deterministic) and print its summary."""
    from commnav_swarm.api import simulate

    with Activity(f"simulating {scenario}", enabled=not json_out):
        run = simulate(scenario, seed=seed, steps=steps, robots=robots, overrides=set_, mode=mode, record=record)
    if json_out:
        typer.echo(summary_json(run.summary))
    else:
        print_summary(run.summary)


@app.command()
@options_command(UpOptions, "up")
def up(opts: UpOptions, json_out: JsonOpt = False) -> None:
    """Run the swarm as separate processes over Zenoh, record it to MCAP, print the summary."""
    from commnav_swarm.api import run_swarm
    from commnav_swarm.launch.supervisor import logs_folder
    from commnav_swarm.run import RunFailed, RunInterrupted

    try:
        run = run_swarm(opts, on_progress=_PROGRESS, on_notice=lambda text: typer.echo(text, err=True))
        code = 3 if run.failures or run.summary.lost_robots else 0
        failures, record = list(run.failures), run.source
    except (RunFailed, RunInterrupted) as exc:
        run, code, failures, record = exc.run, exc.exit_code, exc.failures, exc.record
        if isinstance(exc, RunInterrupted):
            failures = [*failures, "interrupted"]
    finally:
        _PROGRESS.close()
    for failure in failures:  # one line each: a node's own error, not its log's tail
        typer.echo(f"commnav: {failure}", err=True)
    if run is not None:
        done, planned = run.summary.steps, run.summary.steps_planned
        if done < planned:
            typer.echo(
                f"commnav: the run stopped early: {done} of {planned} steps completed (the summary covers those)",
                err=True,
            )
        if json_out:
            typer.echo(summary_json(run.summary, mcap=str(run.source)))
        else:
            print_summary(run.summary)
    typer.echo(f"MCAP: {record}  (node logs: {logs_folder(record)})", err=json_out)
    raise typer.Exit(code)


class _Progress:
    """A rich progress bar on stderr, fed with the supervisor's live figures."""

    def __init__(self) -> None:
        self.bar = None

    def __call__(self, figures: dict[str, Any]) -> None:
        from rich.console import Console
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

        if self.bar is None:
            self.bar = Progress(
                TextColumn("[bold]swarm"),
                BarColumn(),
                MofNCompleteColumn(),
                TextColumn("{task.fields[figures]}"),
                TimeElapsedColumn(),
                console=Console(stderr=True),
                transient=True,
            )
            self.bar.start()
            self.task = self.bar.add_task("run", total=figures["steps"], figures="")
        lost = f" · lost {','.join(figures['lost'])}" if figures["lost"] else ""
        text = f"connected {figures['connected_pct']:.0f} % · sweet-spot error {figures['sweet_spot_error_m']:.2f} m"
        self.bar.update(self.task, completed=figures["step"], figures=text + lost)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.stop()
            self.bar = None


_PROGRESS = _Progress()


@app.command()
@options_command(NodeOptions, "node")
def node(
    opts: NodeOptions,
    role: Annotated[str, typer.Argument(help=f"{role_names()}", envvar="COMMNAV_ROLE")],
) -> None:
    """Run one role of the swarm in the foreground (what `up`, docker compose and remote hosts run)."""
    from commnav_swarm.nodes.runtime import Stopped

    if role not in ROLE:
        fail(f"unknown role {role!r}: expected {role_names()}")
    if ROLE[role].records:
        if opts.record is None:
            fail(f"the {role} needs --record PATH.mcap")
        output_file(opts.record, "--record")
    try:
        code = ROLE[role].main()(opts, role)
    except Stopped:  # asked to stop before the node was up (e.g. while waiting for the router)
        code = 130
    except ControllerError as exc:  # the node's log always keeps the controller's traceback; its last line is one
        if exc.traceback_text and not _SESSION["debug"]:  # (with --debug, main prints it)
            typer.echo(exc.traceback_text.rstrip(), err=True)
        raise
    except ScenarioError as exc:
        fail(str(exc))
    except RuntimeError as exc:
        fail(str(exc), code=1)
    raise typer.Exit(code)


@app.command()
def router(
    listen: Annotated[list[str] | None, typer.Option("--listen", help="Endpoint(s), e.g. tcp/0.0.0.0:7447.")] = None,
    config: Annotated[
        Path | None, typer.Option(ZENOH_CONFIG_FLAG, help="Zenoh JSON5 router configuration (TLS, access control).")
    ] = None,
    old_config: Annotated[Path | None, typer.Option("--config", hidden=True, help="Old name of the above.")] = None,
) -> None:
    """A Zenoh router (a Python session in router mode), for hosts that do not run the official image."""
    import signal as signals

    from commnav_swarm.launch.supervisor import run_router

    config = renamed(config, old_config, "--config", ZENOH_CONFIG_FLAG)

    stop = threading.Event()
    for signum in (signals.SIGINT, signals.SIGTERM):
        signals.signal(signum, lambda *_: stop.set())
    endpoints = listen or ([] if config else ["tcp/0.0.0.0:7447"])
    where = ", ".join(endpoints) or "the configured endpoints"
    run_router(endpoints, config, stop, on_ready=lambda: typer.echo(f"commnav router listening on {where}", err=True))


@app.command()
def report(
    run: Annotated[Path, typer.Argument(help="An MCAP recording (commnav up, or commnav sim --record).")],
    out: Annotated[Path, typer.Option("--out", help="Directory for the figures and summary.json.")] = Path("report"),
    force: ForceOpt = False,
) -> None:
    """Figures (trajectories, SNR maps, connectivity, tracking) and summary.json of one recorded run."""
    from commnav_swarm.api import load
    from commnav_swarm.recording.report import FIGURES, OUTPUTS

    output_dir(out, "--out", keep=() if force else OUTPUTS)  # before any work
    problem: DataError | None = None
    with Activity(f"reading {run} and drawing its figures"):  # gone before anything below is printed
        try:
            recorded = load(run)
        except DataError as exc:
            problem = exc
        else:
            recorded.report(out)
    if problem is not None:
        fail(f"cannot report: {problem}", code=1)
    typer.echo(f"wrote {', '.join(FIGURES)} and summary.json to {out}")


ExecutorOpt = Annotated[
    ExecutorName,
    typer.Option(
        "--executor",
        help="local (worker processes on this machine) or dask (dask.distributed, the [dask] extra: a LocalCluster, "
        "or the cluster of --scheduler).",
    ),
]
SchedulerOpt = Annotated[
    str | None,
    typer.Option("--scheduler", help="With --executor dask: a running Dask scheduler, tcp://HOST:8786."),
]
JobsOpt = Annotated[
    int | None,
    typer.Option("--jobs", help="Worker processes of the local pool or the Dask LocalCluster (default: all cores)."),
]


@app.command()
def sweep(
    scenario: ScenarioOpt = DEFAULT_PRESET,
    vary: Annotated[
        list[str] | None,
        typer.Option("--vary", metavar="PATH=V1,V2,…", help="key=v1,v2,… (repeatable; the product is swept)."),
    ] = None,
    runs: Annotated[int, typer.Option("--runs", help="Runs (seeds) per combination.")] = 20,
    jobs: JobsOpt = None,
    out: Annotated[Path, typer.Option("--out", help="Output directory (re-use it to resume).")] = Path("sweep"),
    steps: StepsOpt = None,
    seed: Annotated[int, typer.Option("--seed", help="Base seed; run r uses a seed derived from it and r.")] = 0,
    set_: SetOpt = None,
    transport: Annotated[
        TransportName, typer.Option("--transport", help="In each worker's process, or as a swarm of processes.")
    ] = "inprocess",
    executor: ExecutorOpt = "local",
    scheduler: SchedulerOpt = None,
    baseline: Annotated[
        str | None,
        typer.Option("--baseline", help="VALUE (of the first --vary key) or KEY=VALUE to compare against."),
    ] = None,
    json_out: Annotated[bool, typer.Option("--json", help="Print the comparison table as one JSON object.")] = False,
    robots: RobotsOpt = None,
    mode: ModeOpt = None,
) -> None:
    """Monte Carlo sweep over scenario values × runs → a comparison table per varied value (95 % intervals, paired
    differences against --baseline), results.csv (per run × robot), runs.csv (per run) and sweep.png. An --out
    folder of an earlier sweep is resumed: its finished runs are reused, only the missing ones are computed."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    from commnav_swarm.analysis.compare import comparison, format_table, parse_baseline
    from commnav_swarm.api import describe_failure, run_sweep, vary_items

    varied = vary_items(vary or [])
    against = parse_baseline(baseline, varied)  # a wrong --baseline stops the sweep before any run

    bars: list[Progress] = []  # started with the first figures: a usage error found before them prints alone

    def progress(done: int, total: int, point) -> None:
        if not bar_enabled(json_out):
            return
        if not bars:
            bars.append(
                Progress(
                    TextColumn("[bold]sweep"),
                    BarColumn(),
                    MofNCompleteColumn(),
                    TextColumn("ETA"),
                    TimeRemainingColumn(),
                    TextColumn("{task.fields[last]}"),
                    console=Console(stderr=True),
                    transient=True,  # the closing line says what was done; an error after it stays one line
                )
            )
            bars[0].start()
            bars[0].add_task("sweep", total=None, last="")
        bars[0].update(bars[0].task_ids[0], completed=done, total=total, last=point.label if point else "")

    try:
        outcome = run_sweep(
            scenario,
            vary=vary or [],
            runs=runs,
            seed=seed,
            executor=executor,
            scheduler=scheduler,
            out=out,
            steps=steps,
            overrides=set_,
            transport=transport,
            jobs=jobs,
            on_progress=progress,
            robots=robots,
            mode=mode,
        )
    except KeyboardInterrupt:
        saved = len(list((out / "runs").glob("*.json")))
        typer.echo(f"commnav: interrupted; {saved} finished runs are saved in {out}: run again to resume", err=True)
        raise typer.Exit(130) from None
    finally:
        for bar in bars:
            bar.stop()
    for failure in outcome.failures:
        typer.echo(f"commnav: {describe_failure(failure)}", err=True)
    table = comparison(outcome.runs, varied, against)
    typer.echo(json.dumps(table) if json_out else format_table(table))
    typer.echo(
        f"{outcome.computed} runs computed, {outcome.reused} reused, {len(outcome.failures)} failed; "
        f"wrote {out / 'results.csv'}, {out / 'runs.csv'}" + (f" and {out / 'sweep.png'}" if vary else ""),
        err=json_out,  # with --json, stdout is the one JSON object
    )
    raise typer.Exit(3 if outcome.failures else 0)


@app.command()
def paper(
    out: Annotated[Path, typer.Option("--out", help="Output directory.")] = Path("paper"),
    runs: Annotated[int, typer.Option("--runs", help="Paired seeds per experiment (each preset, model, K).")] = 20,
    steps: StepsOpt = None,
    jobs: JobsOpt = None,
    executor: ExecutorOpt = "local",
    scheduler: SchedulerOpt = None,
    seed: Annotated[
        int | None,
        typer.Option(
            "--seed",
            help="Base seed of the paired runs (run r's seed is derived from it and r; default 0), and the seed of "
            "the single runs Figs. 3, 4, 5, 7 and 8 draw (default: each preset's own).",
        ),
    ] = None,
    set_: SetOpt = None,
) -> None:
    """Regenerate the paper's Figs. 3–9 and judge each of its claims on paired seeds at both operating points (the
    paper's presets, ~17 dB above γ_t, and their constrained siblings, ~6 dB), with two extensions beyond the paper
    (claims.json, README.md). An --out folder of an earlier call is resumed: its finished runs are reused."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    from commnav_swarm.analysis.claims import MIN_RUNS
    from commnav_swarm.analysis.executors import open_executor
    from commnav_swarm.analysis.paper import check_options, claim_label, few_runs_warning, make_paper, margin_text

    overrides = tuple(set_ or ())
    check_options(runs, steps, overrides)  # before the folder is made
    if runs < MIN_RUNS:
        typer.echo(f"commnav: warning: {few_runs_warning(runs)}", err=True)
    output_dir(out, "--out")
    with (
        open_executor(executor, scheduler, jobs) as runner,
        Progress(
            TextColumn("[bold]{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TimeRemainingColumn(),
            console=Console(stderr=True),
            transient=True,  # the closing lines say what was done
            disable=not bar_enabled(),
        ) as bar,
    ):
        tasks: dict[str, Any] = {}

        def progress(stage: str, done: int, total: int, _point) -> None:
            if stage not in tasks:
                tasks[stage] = bar.add_task(stage, total=total)
            bar.update(tasks[stage], completed=done, total=total)

        found = make_paper(out, runs, steps, on_progress=progress, executor=runner, seed=seed, overrides=overrides)
    for c in found:
        typer.echo(f"{claim_label(c)} [{c['operating_point']}, margin {margin_text(c)}]: {c['verdict']}")
    typer.echo(f"wrote the figures (fig3.png … fig9.png and _constrained), claims.json and README.md to {out}")


NODE_CERTS = Path("/etc/commnav/certs")
"""Where ``secure-config``'s configurations expect the certificates by default (the containers' mount point)."""


@app.command("secure-config")
def secure_config(
    out: Annotated[Path, typer.Option("--out", help="Directory for router.json5 and <node>.json5.")],
    robots: Annotated[
        int, typer.Option("--robots", help=f"Number of robots (robot-0 … robot-N−1), 1 to {MAX_ROBOTS}.")
    ] = 4,
    swarm: SwarmOpt = "default",
    listen: Annotated[
        str, typer.Option("--listen", help="The router's TLS endpoint (tls/HOST:PORT or quic/HOST:PORT).")
    ] = "tls/0.0.0.0:7447",
    certs_dir: Annotated[
        Path | None,
        typer.Option(CERTS_FLAG, help=f"Where the certificates are, as the nodes see them (default {NODE_CERTS})."),
    ] = None,
    old_certs_dir: Annotated[Path | None, typer.Option("--certs-dir", hidden=True, help="Old name of --certs.")] = None,
    make_certs_in: Annotated[
        Path | None, typer.Option("--make-certs", help="Also create a development CA and certificates here.")
    ] = None,
    router_san: Annotated[
        list[str] | None,
        typer.Option(
            "--router-san",
            help="--make-certs: another name the router is reached by, e.g. IP:10.0.0.5 or DNS:base.lab (repeatable).",
        ),
    ] = None,
    force: Annotated[bool, typer.Option("--force", help="Replace the configurations of an earlier call in --out.")] = (
        False
    ),
) -> None:
    """Write the secure profile: a TLS router with per-node access control, and each node's TLS configuration."""
    from commnav_swarm.launch.security import (
        check_certs_folder,
        check_profile,
        make_certs,
        profile_files,
        write_profile,
    )

    certs_dir = renamed(certs_dir, old_certs_dir, "--certs-dir", CERTS_FLAG) or NODE_CERTS

    names = router_san or []
    bad = [n for n in names if not re.fullmatch(r"(IP|DNS):[A-Za-z0-9.:*-]+", n)]
    if bad:
        fail(f"--router-san {bad[0]!r}: expected IP:<address> or DNS:<name>")
    if names and make_certs_in is None:
        fail("--router-san names the router in certificates: use it with --make-certs")
    check_profile([listen], swarm, robots)  # every option before any file or folder is made
    if make_certs_in is not None:
        check_certs_folder(make_certs_in)
        output_dir(make_certs_in, "--make-certs")
    output_dir(out, "--out", keep=() if force else profile_files(robots))
    if make_certs_in is not None:
        make_certs(make_certs_in, robots, ",".join(names))
    files = write_profile(out, certs_dir, [listen], swarm, robots)
    typer.echo(f"wrote {len(files)} configurations to {out} (certificates expected in {certs_dir})")


@app.command()
def health(
    file: Annotated[Path | None, typer.Option("--file", envvar="COMMNAV_HEALTH_FILE", help="Heartbeat file.")] = None,
    max_age: Annotated[float, typer.Option("--max-age", help="Healthy if refreshed within this many seconds.")] = 5.0,
) -> None:
    """Exit 0 if the node or router of this container is connected (its heartbeat file is fresh), else 1."""
    from commnav_swarm.nodes.health import healthy

    if file is None:
        fail("no heartbeat file: set COMMNAV_HEALTH_FILE or pass --file", code=1)
    raise typer.Exit(0 if healthy(file, max_age) else 1)


@app.command()
def plugins(
    json_out: Annotated[bool, typer.Option("--json", help="Print one JSON list of the names.")] = False,
) -> None:
    """List the controllers, multipath models and receivers a scenario can name: built-in, or registered by an
    installed package (entry points commnav_swarm.controllers, commnav_swarm.multipath, commnav_swarm.receivers),
    and where each comes from."""
    from commnav_swarm.plugins import GROUPS, registered

    rows = [row for kind in GROUPS for row in registered(kind)]
    if json_out:
        typer.echo(json.dumps([row.as_dict() for row in rows]))
        return
    width = max(len(row.name) for row in rows)
    for kind, group in GROUPS.items():
        typer.echo(f"{kind} (entry points {group}):")
        for row in (r for r in rows if r.kind == kind):
            note = f"  (shadowed by {row.shadowed_by}: not used)" if row.shadowed_by else ""
            typer.echo(f"  {row.name:<{width}}  {row.source}: {row.target}{note}")


log_app = typer.Typer(help="Inspect and repair MCAP recordings.", no_args_is_help=True)
app.add_typer(log_app, name="log")
app.add_typer(channel_app, name="channel")
app.add_typer(scenario_app, name="scenario")


@log_app.command("info")
def log_info(
    path: Annotated[Path, typer.Argument(help="An MCAP file.")],
    json_out: JsonOpt = False,
) -> None:
    """Channels, message counts, duration and metadata of a recording."""
    from commnav_swarm.recording.mcap_log import info

    input_file(path)
    try:
        data = info(path)
    except CommnavError:
        raise
    except (OSError, ValueError) as exc:
        fail(str(exc), code=1)
    except Exception as exc:
        fail(f"{path}: not a readable MCAP file ({type(exc).__name__}: {exc}); try `commnav log recover`", code=1)
    if json_out:
        typer.echo(json.dumps(data))
        return
    typer.echo(f"{data['path']}: {data['messages']} messages over {data['duration_s']:.2f} s of run time")
    for ch in data["channels"]:
        typer.echo(f"  {ch['messages']:>8}  {ch['topic']}  [{ch['schema']}]")
    for name, meta in data["metadata"].items():
        typer.echo(f"  metadata {name}: " + ", ".join(f"{k}={v}" for k, v in meta.items()))


@log_app.command("recover")
def log_recover(
    src: Annotated[Path, typer.Argument(help="A damaged MCAP file (its writer was killed); never modified.")],
    dst: Annotated[Path, typer.Argument(help="Where to write the recovered file (a new path).")],
    force: Annotated[bool, typer.Option("--force", help="Replace DST if it exists (never SRC itself).")] = False,
) -> None:
    """Rescue every complete chunk of a file whose writer was killed into a new, finished file."""
    from commnav_swarm.recording.mcap_log import recover

    result = recover(src, dst, force=force)
    corrupt = result["corrupt_chunks"]
    left_out = f"; left out {corrupt} corrupt chunk{'s' if corrupt != 1 else ''} (CRC mismatch)" if corrupt else ""
    typer.echo(f"recovered {result['messages']} messages on {result['channels']} channels into {dst}{left_out}")


def print_summary(s: Summary) -> None:
    """A readable summary of a run."""
    from rich.console import Console
    from rich.table import Table

    console = Console(soft_wrap=True)
    if not console.is_terminal:  # piped: no terminal width to fit, so never wrap a header or a line
        console = Console(soft_wrap=True, width=200)
    planned = s.steps_planned
    steps = f"{s.steps} steps" if s.steps == planned else f"{s.steps} of {planned} steps completed"
    console.print(f"[bold]{s.scenario}[/bold] · {s.mode} · seed {s.seed} · {steps} · {s.robots} robots")
    whole, alive = s.connected_fraction, s.connected_fraction_alive
    percent = lambda x: "—" if x is None else f"{100 * x:.1f} %"  # noqa: E731
    columns = ["robot", "connected", "|‖q−x‖ − r_s| (m)", "final position (m)", "uplink margin median / p5 (dB)"]
    margin = s.uplink_margin_db
    db = lambda x: "—" if x is None else f"{x:.1f}"  # noqa: E731
    if whole != alive:  # a robot was lost: show its share of the steps it was alive for too
        columns.insert(2, "while alive")
    table = Table(*columns)
    for j, (frac, err, pos) in enumerate(zip(whole, s.final.sweet_spot_error_m, s.final.positions_m, strict=True)):
        shown = "lost" if err is None else f"{err:.3f}"
        where = "—" if pos[0] is None else f"({pos[0]:.2f}, {pos[1]:.2f})"
        cells = [
            str(j),
            percent(frac),
            shown,
            where,
            f"{db(margin.median[j])} / {db(margin.p5[j])}",
        ]
        if whole != alive:
            cells.insert(2, percent(alive[j]))
        table.add_row(*cells)
    console.print(table)
    missed = {j: n for j, n in enumerate(s.missed_uplinks) if n}
    if missed:  # real-time: a robot that did not send in time is neither delivered nor dropped
        named = ", ".join(f"robot {j}: {n} steps" for j, n in missed.items())
        console.print(f"missed uplinks (not sent in time) · {named}")
    up = s.uplinks
    if s.late_fraction is not None:  # real time: the channel's losses apart from the emulator's own lateness
        console.print(
            f"uplinks · {up.due} due · {up.delivered} delivered · {up.dropped} dropped by the channel · "
            f"{up.missed} missed (a node was late) · late envelopes {s.late_envelopes} ({percent(s.late_fraction)})"
        )
    if s.rejected:
        counts = "; ".join(
            f"{node}: " + ", ".join(f"{n} {reason}" for reason, n in reasons.items())
            for node, reasons in s.rejected.items()
        )
        console.print(f"rejected input · {counts}")
    rmse, clearance = s.rmse_m, s.min_clearance_m
    number = lambda x: "—" if x is None else f"{x:.3f}"  # noqa: E731
    console.print(
        f"sweet spot r_s = {s.sweet_spot_radius_m} m · target estimate RMSE (2nd half) = "
        f"{number(rmse)} m · min clearance (bodies) = {number(clearance)} m · "
        f"min safe-disc margin = {number(s.min_disc_margin_m)} m"
    )
    converged = s.convergence_step
    shield = sum(s.shield_activations)
    console.print(
        f"converged at step {converged}" if converged is not None else "not converged within the run",
        f"· shield activations {shield}",
    )
    point = s.operating_point
    if point.regime is not None:
        console.print(
            f"operating point: {point.regime} (settled margin {point.margin_db:.1f} dB above γ_t; a still robot "
            f"there loses {100 * point.rayleigh_loss:.1f} % of its packets under Rayleigh fading)"
        )
    console.print(f"history sha256 {s.history_sha256}")


# The option parser's exceptions (Typer's click, vendored or not), reached through the one class Typer exports.
_PARSER_ERRORS = {cls.__name__: cls for cls in typer.BadParameter.__mro__}
ClickException: type[Exception] = _PARSER_ERRORS["ClickException"]


def parser_error(exc: Exception) -> str:
    """A usage error of the option parser (a bad value for its type, an unknown option or command, a missing
    option or argument) as the project's one line: click's message and where to read the usage."""
    message = "; ".join(line.strip() for line in exc.format_message().splitlines() if line.strip())  # type: ignore[attr-defined]
    ctx = getattr(exc, "ctx", None)
    where = ctx.command_path if ctx is not None else "commnav"
    return f"{message.rstrip('.')} (see {where} --help)"


def main() -> None:
    """Console-script entry point: a user's mistake is one line on stderr and its exit code, never a traceback.

    The parser runs in click's non-standalone mode, so its usage errors come here too and are printed as the
    project's one line (``commnav: error: …``, exit 2) instead of click's usage box, for every command at once."""
    try:
        code = app(prog_name="commnav", standalone_mode=False)
    except KeyboardInterrupt:
        sys.exit(130)
    except typer.Abort:  # click's name for an interrupt (or end of input) while it was parsing or prompting
        sys.exit(130)
    except CommnavError as exc:
        detail = getattr(exc, "traceback_text", None)
        if detail and _SESSION["debug"]:  # asked for: the traceback first, the one line stays the last
            typer.echo(detail.rstrip(), err=True)
        typer.echo(f"commnav: error: {exc}", err=True)
        sys.exit(exc.exit_code)
    except ClickException as exc:
        if type(exc).__name__ == "NoArgsIsHelpError":  # a command group given no command: its help, as asked for
            exc.show()  # type: ignore[attr-defined]
        else:
            typer.echo(f"commnav: error: {parser_error(exc)}", err=True)
        sys.exit(exc.exit_code)  # type: ignore[attr-defined]
    sys.exit(code if isinstance(code, int) else 0)


if __name__ == "__main__":
    main()
