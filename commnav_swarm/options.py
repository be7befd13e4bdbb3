"""The run options of a swarm, defined once: ``commnav up``, ``commnav node``, the supervisor and the nodes derive
from these records.

Each option is a field of a frozen dataclass, and its command-line flags, help text and ``COMMNAV_*`` variable sit
in the field's metadata (:func:`flag`). Three records split the options by who takes them:

* :class:`SwarmOptions` — what ``commnav up`` and ``commnav node`` both take, and what every process of one swarm
  must agree on; the supervisor hands each of them to its children (:meth:`NodeOptions.for_child`);
* :class:`UpOptions` — those plus what only the supervisor needs (a local router, the run's length, TLS, …);
* :class:`NodeOptions` — those plus what only a node needs (its robot id, the world's join wait, …).

From the fields the CLI builds the options of ``up`` and ``node`` (``cli/options_cli.py``: flags, help, defaults,
and for ``node`` the environment variables docker compose sets), the supervisor builds each child's command line
(:func:`node_argv`), and the nodes read the :class:`NodeOptions` that command line parses into. Adding an option is
one field here.

Light to import (no Zenoh): the CLI checks an option before any process or session starts, and the records check
again when they are built from Python (a wrong value is one :class:`~commnav_swarm.errors.UsageError` naming the
option).
"""

from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from commnav_swarm.errors import UsageError
from commnav_swarm.presets import DEFAULT_PRESET, SCENARIO_HELP
from commnav_swarm.protocol.names import DEFAULT_SWARM, swarm_name_error
from commnav_swarm.scenario import Mode  # the type of --mode: its choices are read at run time

if TYPE_CHECKING:
    from commnav_swarm.bus.zenoh_bus import ZenohOptions
    from commnav_swarm.environment import Environment
    from commnav_swarm.protocol.keys import Keys
    from commnav_swarm.scenario import Scenario

Clock = Literal["lockstep", "realtime"]
"""lockstep: a step advances when every live node finished the previous phase; realtime: on the wall clock."""
CLOCKS: tuple[str, ...] = typing.get_args(Clock)
ENV_PREFIX = "COMMNAV_"
SWARM_HELP = "Swarm name: keys live under commnav/<swarm>/"


@dataclass(frozen=True)
class Flag:
    """How one option appears on the command line: its flags, help text, and the variable ``commnav node`` also
    reads it from (``COMMNAV_<env>``; None: none)."""

    flags: tuple[str, ...]
    help: str
    env: str | None = None
    hidden: bool = False
    metavar: str | None = None

    @property
    def envvar(self) -> str | None:
        return ENV_PREFIX + self.env if self.env else None


def flag(*flags: str, help: str, env: str | None = None, **cli: Any) -> dict[str, Flag]:
    """The metadata that makes a dataclass field a command-line option (see :class:`Flag`)."""
    return {"cli": Flag(flags, help, env, **cli)}


def check_run_options(clock: str, rate_hz: float | None, phase_timeout_s: float) -> None:
    """Raise UsageError naming the option for a clock that does not exist, or a rate or timeout that is not > 0."""
    if clock not in CLOCKS:
        raise UsageError(f"--clock must be {' or '.join(CLOCKS)}, not {clock!r}")
    if rate_hz is not None and not (math.isfinite(rate_hz) and rate_hz > 0):
        raise UsageError(f"--rate must be a number of Hz > 0, not {rate_hz:g}")
    if not (math.isfinite(phase_timeout_s) and phase_timeout_s > 0):
        raise UsageError(f"--phase-timeout must be a number of seconds > 0, not {phase_timeout_s:g}")


@dataclass(frozen=True)
class SwarmOptions:
    """The options every process of one swarm takes (``commnav up`` and ``commnav node``)."""

    scenario: str | Path = field(
        default=DEFAULT_PRESET,
        metadata=flag("--scenario", "-s", help=SCENARIO_HELP, env="SCENARIO", metavar="PRESET|FILE.toml"),
    )
    overrides: tuple[str, ...] = field(
        default=(),
        metadata=flag(
            "--set",
            help="Override any field: dotted.path=value (repeatable), e.g. channel.rician_k=2.",
            env="SET",
            metavar="PATH=VALUE",
        ),
    )
    robots: int | None = field(
        default=None,
        metadata=flag("--robots", help="Number of robots, one process each (every node must agree).", env="ROBOTS"),
    )
    swarm: str = field(default=DEFAULT_SWARM, metadata=flag("--swarm", help=SWARM_HELP + ".", env="SWARM"))
    connect: str | None = field(
        default=None,
        metadata=flag("--connect", help="Zenoh router endpoint to use, e.g. tcp/10.0.0.1:7447.", env="CONNECT"),
    )
    zenoh_config: Path | None = field(
        default=None,
        metadata=flag("--zenoh-config", help="Zenoh JSON5 config file (TLS, access control, ...).", env="ZENOH_CONFIG"),
    )
    clock: Clock = field(
        default="lockstep",
        metadata=flag("--clock", help="lockstep (deterministic) or realtime (the wall clock).", env="CLOCK"),
    )
    rate_hz: float | None = field(
        default=None, metadata=flag("--rate", help="Real-time clock rate in Hz (default 1/dt_s).", env="RATE")
    )
    phase_timeout_s: float = field(
        default=10.0,
        metadata=flag(
            "--phase-timeout", help="Lockstep: longest wait for a phase before going on [s].", env="PHASE_TIMEOUT"
        ),
    )
    record: Path | None = field(
        default=None,
        metadata=flag(
            "--record",
            help="The MCAP file to write (up: default runs/<name>-….mcap; node: the recorder's output).",
            env="RECORD",
        ),
    )

    def __post_init__(self) -> None:
        from commnav_swarm.bus.endpoints import parse_endpoint

        check_run_options(self.clock, self.rate_hz, self.phase_timeout_s)
        if self.swarm is not None and (problem := swarm_name_error(self.swarm)) is not None:
            raise UsageError(f"--swarm {problem}")
        if self.connect:
            parse_endpoint(self.connect, "--connect")


@dataclass(frozen=True)
class UpOptions(SwarmOptions):
    """Everything ``commnav up`` (and :func:`commnav_swarm.swarm`) takes."""

    swarm: str | None = field(  # type: ignore[assignment]  # None: a new name for each run
        default=None,
        metadata=flag(
            "--swarm",
            help=SWARM_HELP + " (default: a new name for each run, so that runs sharing a router never mix; with "
            f"--secure --connect {DEFAULT_SWARM!r}, the name secure-config writes the router's rules for). A name a "
            "swarm on the --connect router already uses is refused.",
        ),
    )

    mode: Mode | None = field(
        default=None, metadata=flag("--mode", help="Who calls the controller (overrides the scenario).")
    )
    steps: int | None = field(default=None, metadata=flag("--steps", help="Number of steps (overrides the scenario)."))
    seed: int | None = field(default=None, metadata=flag("--seed", help="Random seed (overrides the scenario)."))
    listen: str | None = field(
        default=None, metadata=flag("--listen", help="Endpoint for the local router, e.g. tcp/0.0.0.0:7447.")
    )
    secure: bool = field(
        default=False,
        metadata=flag("--secure", help="Mutual TLS on every link, per-node access control at the router."),
    )
    certs: Path | None = field(
        default=None,
        metadata=flag("--certs", help="--secure: certificates from make-certs.sh (default: new dev CA)."),
    )
    foxglove: str | None = field(
        default=None,
        metadata=flag(
            "--foxglove",
            help="Serve a live Foxglove view (WebSocket) of the run, e.g. 8765; needs the [foxglove] extra.",
            metavar="[HOST:]PORT",
        ),
    )

    def __post_init__(self) -> None:
        from commnav_swarm.bus.endpoints import parse_endpoint

        super().__post_init__()
        if self.listen and self.connect:
            raise UsageError("--listen starts a local router and --connect uses an existing one: give one of them")
        if self.listen:
            parse_endpoint(self.listen, "--listen")
        if self.listen and self.secure:
            from commnav_swarm.bus.endpoints import check_secure_listen

            check_secure_listen(self.listen)
        if self.certs is not None and not self.secure:
            raise UsageError(f"--certs {self.certs}: certificates are used only with --secure (add --secure)")


@dataclass(frozen=True)
class NodeOptions(SwarmOptions):
    """What one node process takes (``commnav node``; the supervisor builds it with :meth:`for_child`)."""

    robot_id: int | None = field(
        default=None, metadata=flag("--id", help="Robot id (default: claim a free one).", env="ID")
    )
    join_timeout_s: float = field(
        default=60.0,
        metadata=flag(
            "--join-timeout",
            help="World: wait this long for the swarm to join; a robot without --id: for an id [s].",
            env="JOIN_TIMEOUT",
        ),
    )
    require: tuple[str, ...] = field(
        default=(),
        metadata=flag("--require", help="World: also wait for this node (repeatable).", env="REQUIRE"),
    )
    disc_cache: Path | None = field(
        default=None,
        metadata=flag("--disc-cache", help="A safe disc saved for this scenario (commnav up passes it).", hidden=True),
    )
    supervisor_pid: int | None = field(
        default=None,
        metadata=flag(
            "--supervisor-pid", help="Stop when this process (commnav up, which passes it) is gone.", hidden=True
        ),
    )

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.robot_id is not None and self.robot_id < 0:
            raise UsageError(f"--id must be a robot index 0, 1, …, not {self.robot_id}")
        if not (math.isfinite(self.join_timeout_s) and self.join_timeout_s > 0):
            raise UsageError(f"--join-timeout must be a number of seconds > 0, not {self.join_timeout_s:g}")

    @classmethod
    def for_child(cls, up: SwarmOptions, **changes: Any) -> NodeOptions:
        """The options of one child of ``commnav up``: every shared option as ``up`` has it, then ``changes``."""
        shared = {f.name: getattr(up, f.name) for f in dataclasses.fields(SwarmOptions)}
        return cls(**{**shared, **changes})

    @property
    def zenoh(self) -> ZenohOptions:
        """How this node reaches the swarm."""
        from commnav_swarm.bus.zenoh_bus import ZenohOptions

        return ZenohOptions(connect=(self.connect,) if self.connect else (), config_file=self.zenoh_config)

    @property
    def keys(self) -> Keys:
        from commnav_swarm.protocol.keys import Keys

        return Keys(self.swarm)

    @property
    def realtime(self) -> bool:
        return self.clock == "realtime"

    def prepare(self) -> tuple[Scenario, Environment]:
        """The scenario and its environment, as every node of the swarm builds them. The controller is not loaded
        here: ``commnav up`` checked it before starting any node, and only the nodes that call it (the robots, the
        centralized base) load it — so a host without the controller's file can run the other roles."""
        from commnav_swarm.runs import prepare

        return prepare(
            self.scenario, list(self.overrides), robots=self.robots, disc_cache=self.disc_cache, controller=False
        )


def cli_fields(cls: type[SwarmOptions]) -> list[tuple[dataclasses.Field[Any], Flag, Any]]:
    """Every option of ``cls`` in declaration order: (field, its flags, its resolved type hint)."""
    hints = typing.get_type_hints(cls)
    return [(f, f.metadata["cli"], hints[f.name]) for f in dataclasses.fields(cls) if "cli" in f.metadata]


def flag_of(cls: type[SwarmOptions], name: str) -> str:
    """The command-line name of the field ``name`` of ``cls`` (its first flag): how every command spells it."""
    return next(flag.flags[0] for f, flag, _ in cli_fields(cls) if f.name == name)


def option_argv(opts: SwarmOptions) -> list[str]:
    """The command-line arguments that give ``opts`` back when parsed: every option that differs from its
    default, by its first flag (a repeatable option once per item, a switch alone)."""
    argv: list[str] = []
    for f, flag, _hint in cli_fields(type(opts)):
        value = getattr(opts, f.name)
        if value == f.default:
            continue
        name = flag.flags[0]
        if isinstance(value, bool):
            argv.append(name)
        elif isinstance(value, tuple):
            for item in value:
                argv += [name, str(item)]
        else:
            argv += [name, str(value)]
    return argv


def node_argv(role: str, opts: NodeOptions) -> list[str]:
    """``node <role> …``: the arguments of the ``commnav`` command that runs one node with ``opts``."""
    return ["node", role, *option_argv(opts)]
