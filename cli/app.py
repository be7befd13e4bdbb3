"""``commnav``: parse, load the scenario, call one library function, print. Nothing else lives here."""

from __future__ import annotations

import json
import sys
from typing import Annotated, Any

import typer

from commnav_swarm import __version__
from commnav_swarm.scenario import ScenarioError

app = typer.Typer(
    name="commnav",
    help="Communication-aware multi-robot target tracking: simulate, run as a Zenoh swarm, record, report.",
    no_args_is_help=False,
    add_completion=False,
    pretty_exceptions_enable=False,
)

ScenarioOpt = Annotated[str, typer.Option("--scenario", "-s", help="Preset (fig3, fig4, fig7, fig8) or TOML path.")]
ModeOpt = Annotated[str | None, typer.Option("--mode", help="centralized or decentralized (overrides the scenario).")]
StepsOpt = Annotated[int | None, typer.Option("--steps", help="Number of steps (overrides the scenario).")]
SeedOpt = Annotated[int | None, typer.Option("--seed", help="Random seed (overrides the scenario).")]
SetOpt = Annotated[
    list[str] | None,
    typer.Option("--set", help="Override any field: dotted.path=value (repeatable), e.g. channel.rician_k=2."),
]
JsonOpt = Annotated[bool, typer.Option("--json", help="Print exactly one JSON object (the run summary).")]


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
) -> None:
    """With no command: run the default swarm (see ``commnav up --help``)."""
    if ctx.invoked_subcommand is None:
        ctx.invoke(sim)


def fail(message: str, code: int = 2) -> None:
    """Print a one-line error (no traceback) and exit with ``code``."""
    typer.echo(f"commnav: error: {message}", err=True)
    raise typer.Exit(code)


@app.command()
def sim(
    scenario: ScenarioOpt = "fig3",
    mode: ModeOpt = None,
    steps: StepsOpt = None,
    seed: SeedOpt = None,
    set_: SetOpt = None,
    json_out: JsonOpt = False,
) -> None:
    """Run a scenario in one process (deterministic) and print its summary."""
    from commnav_swarm import sim as simulator
    from commnav_swarm.history import summary
    from commnav_swarm.runs import prepare

    try:
        scn, env = prepare(scenario, set_ or [], mode=mode, steps=steps, seed=seed)
    except ScenarioError as exc:
        fail(str(exc))
    result = summary(simulator.run(scn, env))
    if json_out:
        typer.echo(json.dumps(result))
    else:
        print_summary(result)


def print_summary(s: dict[str, Any]) -> None:
    """A readable summary of a run."""
    from rich.console import Console
    from rich.table import Table

    console = Console()
    console.print(
        f"[bold]{s['scenario']}[/bold] · {s['mode']} · seed {s['seed']} · {s['steps']} steps · {s['robots']} robots"
    )
    table = Table("robot", "connected", "|‖q−x‖ − r_s| (m)", "final position (m)")
    for j, (frac, err, pos) in enumerate(
        zip(s["connected_fraction"], s["final"]["sweet_spot_error_m"], s["final"]["positions_m"], strict=True)
    ):
        shown = "lost" if err is None else f"{err:.3f}"
        where = "—" if pos[0] is None else f"({pos[0]:.2f}, {pos[1]:.2f})"
        table.add_row(str(j), f"{100 * frac:.1f} %" if frac is not None else "—", shown, where)
    console.print(table)
    rmse = s["rmse_m"]
    console.print(
        f"sweet spot r_s = {s['sweet_spot_radius_m']} m · target estimate RMSE (2nd half) = "
        f"{rmse:.3f} m · min clearance = {s['min_clearance_m']:.3f} m"
    )
    console.print(f"history sha256 {s['history_sha256']}")


def main() -> None:
    """Console-script entry point."""
    try:
        app()
    except KeyboardInterrupt:
        sys.exit(130)


if __name__ == "__main__":
    main()
