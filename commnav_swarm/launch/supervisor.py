"""``commnav up``: a whole swarm as separate processes on this machine, supervised, recorded, summarised.

It starts a Zenoh router in its own process (a Python session in router mode) unless told to ``--connect`` to an
existing one, spawns world, channel, base, the robots and the recorder as child processes (``commnav node …``, each
in its own session so that a terminal's Ctrl-C reaches only the supervisor; the command line is derived from the
child's :class:`~commnav_swarm.options.NodeOptions`), shows progress, and at the end computes
the run's summary from the MCAP file the recorder wrote — i.e. from what the nodes actually did. Children are spawned
before this process opens its router (with ``--connect``, after its session checked that the swarm name is free);
clients wait for the router, so start order does not matter.

A run owns its log folder (created atomically, see :func:`claim_logs`) and, unless ``--swarm`` names one, a swarm
name of its own, so that two runs never read each other's files nor share keys on one router. Every child is told
this process's pid and stops (SIGTERM, as from ``up``) when it is gone, even after ``kill -9`` (docs/design.md).

Exit codes: 0 the run completed; 3 it completed but nodes were lost (named on stderr); 1 it failed; 130 it was
interrupted (every child is stopped and the MCAP file is finished).
"""

from __future__ import annotations

import contextlib
import itertools
import os
import queue
import re
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import zenoh

from commnav_swarm import metrics
from commnav_swarm import scenario as scenario_mod
from commnav_swarm.bus.endpoints import check_listen, check_reachable
from commnav_swarm.bus.zenoh_bus import ZenohBus, ZenohOptions, check_config_file, node_environment, one_line
from commnav_swarm.control.registry import ControllerError
from commnav_swarm.environment import Environment, save_disc
from commnav_swarm.errors import UsageError
from commnav_swarm.history import History, summary
from commnav_swarm.launch.live_view import LiveView, LiveViewUnavailable, require_sdk
from commnav_swarm.launch.security import check_certs, identity, make_certs, write_profile
from commnav_swarm.nodes.health import Heartbeat
from commnav_swarm.nodes.recorder_node import WRITE_FAILED_EXIT, write_failure
from commnav_swarm.options import NodeOptions, UpOptions, node_argv
from commnav_swarm.paths import input_file, output_file, write_failed
from commnav_swarm.processes import ROLES, spawn_order
from commnav_swarm.protocol import events
from commnav_swarm.protocol.keys import RECORDER, WORLD, Keys, node_robot
from commnav_swarm.protocol.messages import NodeEvent, RejectedMessage, decode
from commnav_swarm.protocol.names import DEFAULT_SWARM, fresh_swarm_name
from commnav_swarm.runs import resolve
from commnav_swarm.summary import Summary

CORE_ROLES = tuple(r.name for r in ROLES if not r.per_robot)
"""The roles of one node each (world, channel, base, recorder): the run cannot go on without any of them."""
CONTROLLER_FAILED = ControllerError.exit_code
STOP_GRACE_S = 4.0
ROUTER_GONE_S = 5.0
"""``--connect``: how long the supervisor's session may be without its router (a restart reconnects) before the run is
stopped, rather than its nodes waiting for it for ever."""


@dataclass
class Child:
    role: str
    name: str
    process: subprocess.Popen[bytes]
    log_path: Path
    returncode: int | None = None


@dataclass
class Outcome:
    """What happened: the summary (if the run produced a readable recording), failures, where things are."""

    exit_code: int
    summary: Summary | None  # the recording's path is ``record``
    record: Path
    failures: list[str]
    logs: Path
    history: History | None = None  # what the summary was computed from (the recording read back)


def logs_folder(record: Path) -> Path:
    """Where a run's node logs (and its scenario, safe disc and run PKI) go: beside its recording."""
    return record.with_suffix(".logs")


def claim_logs(record: Path) -> Path:
    """Create the log folder of the run recording to ``record``, atomically: this run owns it, and a folder that
    exists — left by an earlier run, or in use by one running now — is refused (UsageError), since its nodes would
    read another run's scenario and write into another run's logs."""
    logs = logs_folder(record)
    if logs == record:
        raise UsageError(f"--record {record}: the recording's name must not end in .logs (that is its log folder)")
    try:
        logs.mkdir()
    except FileExistsError:
        what = "a folder left by an earlier run, or in use by a run now" if logs.is_dir() else "a file"
        raise UsageError(
            f"--record {record}: its log folder {logs} already exists ({what}); choose another --record or remove it"
        ) from None
    except OSError as exc:
        raise UsageError(f"--record {record}: cannot create its log folder {logs} ({exc.strerror})") from None
    return logs


def free_tcp_port(host: str = "127.0.0.1") -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def client_endpoint(listen: str) -> str:
    """The endpoint local children use to reach a router listening on ``listen`` (0.0.0.0 → 127.0.0.1)."""
    proto, _, rest = listen.partition("/")
    host, _, port = rest.rpartition(":")
    if host in ("0.0.0.0", "[::]", "::"):
        host = "127.0.0.1"
    return f"{proto}/{host}:{port}"


def describe_exit(code: int) -> str:
    if code < 0:
        return f"was killed by {signal.Signals(-code).name}"
    return f"exited with code {code}"


NODE_ERROR_PREFIX = "commnav: error: "
"""How a node's log line of its one-line error starts (what ``commnav`` prints for a CommnavError)."""


def node_error(path: Path) -> str | None:
    """The one-line error a node printed before exiting (its last ``commnav: error: …`` line), without the
    prefix; None if its log has none (it was killed, or failed another way)."""
    try:
        lines = path.read_text(errors="replace").splitlines()
    except OSError:
        return None
    found = [ln.removeprefix(NODE_ERROR_PREFIX) for ln in lines if ln.startswith(NODE_ERROR_PREFIX)]
    return found[-1] if found else None


def last_lines(path: Path, n: int = 3) -> str:
    try:
        lines = [ln for ln in path.read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return ""
    return " | ".join(lines[-n:])


def parse_live_address(spec: str) -> tuple[str, int]:
    """``PORT`` or ``HOST:PORT`` (port 0: any free one) → (host, port); loopback unless a host is given."""
    host, _, port = spec.rpartition(":")
    try:
        number = int(port)
    except ValueError:
        raise UsageError(f"--foxglove must be PORT or HOST:PORT, not {spec!r}") from None
    if not 0 <= number <= 65535:
        raise UsageError(f"--foxglove port must be 0..65535, not {number}")
    return host or "127.0.0.1", number


def lateness_warning(result: Summary, rate_hz: float) -> str | None:
    """The warning of a real-time run whose nodes were late for over ``LATE_WARNING_SHARE`` of its packets (the
    emulator's own losses, :func:`commnav_swarm.metrics.emulator_lateness`): what the channel seemed to lose was
    the machine's CPU. None for a run that kept time, and under lockstep."""
    late = metrics.emulator_lateness(result.late_fraction, result.uplinks.missed_fraction)
    if late is None or late <= metrics.LATE_WARNING_SHARE:
        return None
    up = result.uplinks
    return (
        f"{100 * late:.1f} % of the packets were lost because a node was late, not to the channel (uplinks never "
        f"sent in time {up.missed} of {up.due}, late envelopes {result.late_envelopes} = "
        f"{100 * (result.late_fraction or 0.0):.1f} %; the channel dropped {up.dropped} uplinks): the machine cannot "
        f"keep {result.robots} robots at {rate_hz:g} Hz; lower --rate or use --clock lockstep"
    )


class Supervisor:
    """Runs one swarm (see the module docstring)."""

    def __init__(
        self,
        opts: UpOptions,
        on_progress: Callable[[dict[str, Any]], None] | None = None,
        on_notice: Callable[[str], None] | None = None,
    ) -> None:
        self.opts = opts
        self.on_progress = on_progress or (lambda _: None)
        self.on_notice = on_notice or (lambda _: None)
        self.live_address = parse_live_address(opts.foxglove) if opts.foxglove is not None else None
        if self.live_address is not None:
            require_sdk()  # fail before any process is spawned
        self.scn = resolve(
            opts.scenario, list(opts.overrides), mode=opts.mode, steps=opts.steps, seed=opts.seed, robots=opts.robots
        )
        self.env = Environment.build(self.scn)
        stamp = time.strftime("%Y%m%d-%H%M%S")
        stem = re.sub(r"[^A-Za-z0-9._-]+", "_", self.scn.name).strip("._") or "run"  # a file name, whatever it says
        self.record = output_file(
            Path(opts.record or Path("runs") / f"{stem}-seed{self.scn.seed}-{stamp}.mcap"), "--record"
        )
        if opts.listen:
            check_listen(opts.listen)
        if opts.connect:
            check_reachable(opts.connect)
        check_config_file(opts.zenoh_config)
        if opts.secure and opts.certs is not None:
            check_certs(opts.certs, len(self.scn.robots))
        # A router of the secure profile allows the keys of one swarm name, `default` unless secure-config was told.
        self.swarm = opts.swarm or (DEFAULT_SWARM if opts.secure and opts.connect else fresh_swarm_name())
        self.keys = Keys(self.swarm)
        self.children: list[Child] = []
        self.stop = threading.Event()
        self.failures: list[str] = []
        self.reported: set[str] = set()  # children whose failure is already in `failures`
        self.announced: dict[str, str] = {}  # node → its controller's one-line error (controller_failed events)
        self.recording_failed = False  # the recorder could not write its file (a full disk), and said so
        self.events: queue.SimpleQueue[NodeEvent] = queue.SimpleQueue()
        self.router: ZenohBus | None = None
        self.monitor: ZenohBus | None = None
        self.node_configs: dict[str, Path] = {}
        self.live: LiveView | None = None
        self.logs = self.claim_logs(opts.record is None)  # the last check: nothing is left behind if one fails

    def claim_logs(self, default_name: bool) -> Path:
        """This run's own log folder (:func:`claim_logs`); a default recording name that is taken (two runs started
        in the same second) gets a numbered suffix instead."""
        base = self.record
        for n in itertools.count(2):
            try:
                return claim_logs(output_file(self.record, "--record"))
            except UsageError:
                if not default_name or n > 100:
                    raise
                self.record = base.with_stem(f"{base.stem}-{n}")
        raise AssertionError("unreachable")

    # --- processes ---------------------------------------------------------------------------------------------

    def node_command(self, role: str, name: str, endpoint: str, **changes: Any) -> list[str]:
        """The command line of one child: ``commnav node <role>`` with the options of :meth:`child_options`."""
        return [
            sys.executable,
            "-m",
            "commnav_cli.app",
            *node_argv(role, self.child_options(name, endpoint, **changes)),
        ]

    def child_options(self, name: str, endpoint: str, **changes: Any) -> NodeOptions:
        """What a child gets: every shared option of this run, except that the scenario is the file this run
        resolved (mode, steps, seed, robots and every --set already applied), with the safe disc computed here, the
        router's client endpoint, and under --secure the child's own TLS configuration; then ``changes``."""
        o = self.opts
        config = self.node_configs.get(identity(name)) if o.secure else o.zenoh_config
        resolved = {
            "scenario": str(self.scenario_file),
            "overrides": (),
            "robots": None,
            "connect": endpoint,
            "zenoh_config": config,
            "record": None,
            "disc_cache": self.disc_file,
            "swarm": self.swarm,
            "supervisor_pid": os.getpid(),  # a child stops when this process is gone (see docs/design.md)
        }
        return NodeOptions.for_child(o, **{**resolved, **changes})

    def spawn(self, role: str, name: str, endpoint: str, **changes: Any) -> None:
        log_path = self.logs / f"{role}{'' if name == role else '-' + name}.log"
        with open(log_path, "wb") as log:
            process = subprocess.Popen(
                self.node_command(role, name, endpoint, **changes),
                stdout=log,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                start_new_session=True,
                env=node_environment({**os.environ, "PYTHONUNBUFFERED": "1"}),
            )
        self.children.append(Child(role, name, process, log_path))

    def spawn_all(self, endpoint: str) -> None:
        """Every node of the role table (:mod:`commnav_swarm.processes`), in its spawn order."""
        for role in spawn_order():
            for name in role.nodes(len(self.scn.robots)):
                changes: dict[str, Any] = {}
                if role.records:
                    changes["record"] = self.record
                if role.requires:
                    changes["require"] = role.requires
                if role.per_robot:
                    changes["robot_id"] = node_robot(name)
                self.spawn(role.name, name, endpoint, **changes)

    def terminate_all(self) -> None:
        """SIGTERM every live child, wait up to STOP_GRACE_S, then SIGKILL what is left. A node that announced its
        controller's failure is exiting on its own (writing the traceback to its log): it is only waited for."""
        for c in self.children:
            if c.process.poll() is None and c.name not in self.announced:
                c.process.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + STOP_GRACE_S
        for c in self.children:
            try:
                c.process.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                c.process.kill()
                c.process.wait()
                self.failures.append(f"{c.role} {c.name} did not stop within {STOP_GRACE_S:g} s and was killed")

    def reap(self) -> list[Child]:
        """Children that exited since the last call."""
        ended = []
        for c in self.children:
            if c.returncode is None and c.process.poll() is not None:
                c.returncode = c.process.returncode
                ended.append(c)
        return ended

    def record_is_finished(self) -> bool:
        from commnav_swarm.recording.mcap_log import is_finished

        return is_finished(self.record)

    def rescue_hint(self) -> str:
        fixed = self.record.with_name(self.record.stem + "-recovered.mcap")
        return (
            f"the recording {self.record} is unfinished: `commnav log recover {self.record} {fixed}` rescues "
            "every complete chunk"
        )

    # --- monitoring --------------------------------------------------------------------------------------------

    def prepare_security(self, listen: str) -> None:
        """Certificates (made for this run unless given) and the router's and every node's TLS configuration."""
        certs = self.opts.certs
        if certs is None:
            certs = self.logs / "certs"
            make_certs(certs, len(self.scn.robots))
        self.node_configs = write_profile(
            self.logs / "zenoh", certs.resolve(), [listen], self.swarm, len(self.scn.robots)
        )

    def join_router(self) -> None:
        """``--connect``: open the monitor session before any child starts and refuse (UsageError; this run's log
        folder is removed) a swarm name that a swarm on that router already uses — any liveliness token under
        ``commnav/<swarm>/``, a node's or another ``commnav up``'s — since two swarms of one name corrupt each other."""
        o = self.opts
        assert o.connect is not None
        config = self.node_configs["supervisor"] if o.secure else o.zenoh_config
        try:
            self.monitor = ZenohBus.open(ZenohOptions(connect=(o.connect,), config_file=config))
            taken = self.monitor.live_tokens(self.keys.everything)
        except zenoh.ZError as exc:
            refusal = f"--connect {o.connect}: could not open a Zenoh session there ({one_line(exc)})"
        else:
            if not taken:
                self.monitor.declare_token(self.keys.supervisor)
                return
            refusal = (
                f"--swarm {self.swarm}: a swarm of that name is already running on {o.connect} ({len(taken)} "
                f"liveliness token(s), e.g. {self.keys.relative(taken[0])}); choose another --swarm, or leave it out "
                "for a new name"
            )
        self.close_sessions()
        shutil.rmtree(self.logs, ignore_errors=True)
        raise UsageError(refusal)

    def open_sessions(self, endpoint: str) -> None:
        o = self.opts
        if o.connect is None:
            listen = o.listen or endpoint
            config = self.node_configs["router"] if o.secure else o.zenoh_config
            self.router = ZenohBus.open(ZenohOptions(listen=(listen,), mode="router", config_file=config))
            self.monitor = self.router
            self.monitor.declare_token(self.keys.supervisor)
        assert self.monitor is not None  # --connect: opened by join_router
        # Only events: the progress display samples the recorder's ``progress`` events (a few per second) instead of
        # receiving every tick and estimate of the run.
        self.monitor.subscribe(self.keys.prefix + "/event/*", lambda _k, data, _t: self._observe(data, NodeEvent))
        if self.live_address is not None:
            self.live = LiveView(self.env, self.keys, *self.live_address)
            self.live.attach(self.monitor)
            self.on_notice(f"Foxglove live view: {self.live.url} (Open connection → Foxglove WebSocket)")

    def _observe(self, data: bytes, kind: type) -> None:
        with contextlib.suppress(RejectedMessage):  # the nodes count garbage; the display just ignores it
            self.events.put(decode(data, kind))

    def close_sessions(self) -> None:
        if self.monitor is not None and self.monitor is not self.router:
            self.monitor.close()
        if self.router is not None:
            self.router.close()
        self.monitor = self.router = None
        if self.live is not None:  # after the sessions: no sample arrives while it shows the last step
            self.live.close()

    # --- the run -----------------------------------------------------------------------------------------------

    def run(self) -> Outcome:
        self.scenario_file = self.logs / "scenario.json"
        self.disc_file = self.logs / "safe_disc.json"
        try:
            self.scenario_file.write_bytes(scenario_mod.to_json(self.scn))
            save_disc(self.env, self.disc_file)
        except OSError as exc:  # a full disk before anything started: one line, nothing to rescue
            raise write_failed(Path(exc.filename or self.logs), exc, then="no process was started") from None
        if self.opts.connect is not None:
            endpoint = self.opts.connect
        else:
            scheme = "tls" if self.opts.secure else "tcp"
            endpoint = client_endpoint(self.opts.listen or f"{scheme}/127.0.0.1:{free_tcp_port()}")
        if self.opts.secure:
            self.prepare_security(self.opts.listen or endpoint)
        if self.opts.connect is not None:
            self.join_router()  # the swarm name is checked before any child starts
        if self.opts.listen or self.opts.connect:  # nodes started by hand can join this swarm
            self.on_notice(f"swarm name: {self.swarm} (a node joining this run needs --swarm {self.swarm})")
        self.spawn_all(endpoint)  # before this process opens its own router
        interrupted = False
        try:
            self.open_sessions(self.opts.listen or endpoint)
            interrupted = not self.supervise()
        except LiveViewUnavailable as exc:
            self.failures.append(str(exc))
            interrupted = True
        except zenoh.ZError as exc:  # e.g. the port was taken between the check and the router's start
            where = (
                f"--connect {self.opts.connect}" if self.opts.connect else f"--listen {self.opts.listen or endpoint}"
            )
            self.failures.append(f"could not open the Zenoh session ({where}): {exc}")
            interrupted = True
        finally:
            self.terminate_all()
            self.close_sessions()
        self.report_late_failures()
        return self.conclude(interrupted)

    def supervise(self) -> bool:
        """Watch children and progress until the world and the recorder are done; False if interrupted/failed."""
        progress = Progress(len(self.scn.robots), self.scn.steps, self.scn.sensing.sweet_spot_radius_m)
        recorder = next(c for c in self.children if c.role == RECORDER)
        world = next(c for c in self.children if c.role == WORLD)
        router_seen_at = time.monotonic()
        while True:
            if self.stop.is_set():
                self.failures.append("interrupted")
                return False
            if self.router is None and self.monitor is not None:  # --connect: nothing ends a swarm without a router
                if self.monitor.routers() > 0:
                    router_seen_at = time.monotonic()
                elif time.monotonic() - router_seen_at > ROUTER_GONE_S:
                    self.failures.append(
                        f"the router at --connect {self.opts.connect} went away (gone > {ROUTER_GONE_S:g} s)"
                    )
                    return False
            for c in self.reap():
                if c.returncode == 0:
                    continue
                self.reported.add(c.name)
                if c.role == RECORDER and c.returncode == WRITE_FAILED_EXIT:  # a full disk: one line says it all
                    self.failures.append(write_failure(self.record, c.log_path))
                    self.recording_failed = True
                    return False
                self.failures.append(self.describe_failure(c))
                if c.role == RECORDER and not self.record_is_finished():
                    self.failures.append(self.rescue_hint())
                if c.role in CORE_ROLES or c.returncode == CONTROLLER_FAILED:
                    return False  # a failing controller stops the run, even in a robot (its message is above)
            if recorder.returncode == 0:
                # The recorder finishes once the world announced the end and the nodes stopped; the world's own
                # exit may trail it by a moment.
                if world.returncode is None:
                    with contextlib.suppress(subprocess.TimeoutExpired):
                        world.process.wait(timeout=STOP_GRACE_S)
                    self.reap()
                if world.returncode != 0:
                    self.failures.append("the recorder exited before the world finished the run")
                    return False
                return True
            try:
                event = self.events.get(timeout=0.1)
            except queue.Empty:
                continue
            failed = event.detail_as(events.ControllerFailed) if event.sender == event.node else None
            if failed is not None:
                self.announced[event.sender] = failed.error  # its line is written once it has exited
                return False  # a failing controller stops the run at once, not after the world went on without it
            if progress.observe(event):
                self.on_progress(progress.figures())

    def any_controller_failed(self) -> bool:
        return any(c.returncode == CONTROLLER_FAILED for c in self.children)

    def report_late_failures(self) -> None:
        """After the run: a controller's failure not reported yet — announced by its node (which stopped the run),
        or its node exited as the run ended — is reported now, so a user's error is never lost."""
        self.reap()
        for c in self.children:
            if c.returncode == CONTROLLER_FAILED and c.name not in self.reported:
                self.failures.append(self.describe_failure(c))
                self.reported.add(c.name)
        for name, detail in self.announced.items():  # it did not exit so, or was started by hand: say what it said
            if name not in self.reported:
                child = next((c for c in self.children if c.name == name), None)
                who = name if child is None else f"{child.role} {child.name}"
                log = "" if child is None else f" (traceback in {child.log_path})"
                self.failures.append(f"{who}: {detail}{log}")

    def describe_failure(self, c: Child) -> str:
        """One line for a child that exited with an error: its own one-line error if it printed one (a failing
        controller's names the file and line of the controller's code, and its log holds the traceback), else
        the last lines of its log."""
        why = f"{c.role}{'' if c.name == c.role else ' ' + c.name} {describe_exit(c.returncode or 0)}"
        error = node_error(c.log_path)
        if error is not None:
            traceback_note = f" (traceback in {c.log_path})" if c.returncode == CONTROLLER_FAILED else ""
            return f"{why}: {error}{traceback_note}"
        tail = last_lines(c.log_path)
        return f"{why}{': ' + tail if tail else ''}"

    def conclude(self, interrupted: bool) -> Outcome:
        from commnav_swarm.recording.mcap_log import read_history

        result = history = None
        try:
            history = read_history(self.record, self.env)
            result = summary(history)
        except Exception as exc:
            if self.recording_failed:  # an unfinished file on a full disk: the one line above says what to do
                return Outcome(1, None, self.record, self.failures, self.logs, None)
            self.failures.append(f"could not read {self.record}: {exc}")
            hint = self.rescue_hint()
            if self.record.is_file() and hint not in self.failures:
                self.failures.append(hint)
        if result is not None and (warning := lateness_warning(result, self.opts.rate_hz or 1.0 / self.scn.dt_s)):
            self.on_notice(f"commnav: warning: {warning}")
        lost = [f for f in self.failures if f != "interrupted"]
        if interrupted:
            code = 130 if "interrupted" in self.failures else 1
        elif result is None or result.steps < self.scn.steps or self.any_controller_failed():
            code = 1  # a failing controller fails the run, even if the world finished it without that node
        else:
            code = 3 if lost or result.lost_robots else 0
        return Outcome(code, result, self.record, self.failures, self.logs, history)


class Progress:
    """Live figures from the recorder's ``progress`` events (the ``/metrics`` of the latest recorded step: step,
    % of robots connected so far, mean sweet-spot error) and the world's ``robot_lost`` events."""

    def __init__(self, robots: int, steps: int, sweet_spot_radius_m: float) -> None:
        self.robots = robots
        self.steps = steps
        self.r_s = sweet_spot_radius_m
        self.step = 0
        self.connected_pct = 100.0
        self.sweet_error_m = float("nan")
        self.lost: list[str] = []

    def observe(self, event: NodeEvent) -> bool:
        if event.event == events.EventKind.PROGRESS and event.sender == RECORDER:
            figures = event.detail_as(events.Progress)
            if figures is None:
                return False
            self.step = figures.step + 1
            self.sweet_error_m = figures.mean_sweet_spot_error_m
            if figures.uplinks_connected_share_so_far is not None:
                self.connected_pct = 100.0 * figures.uplinks_connected_share_so_far
            return True
        if event.event == events.EventKind.ROBOT_LOST and event.sender == WORLD:
            self.lost.append(event.node)
            return True
        return False

    def figures(self) -> dict[str, Any]:
        return {
            "step": self.step,
            "steps": self.steps,
            "connected_pct": self.connected_pct,
            "sweet_spot_error_m": self.sweet_error_m,
            "lost": list(self.lost),
        }


def run_router(
    listen: list[str], config: Path | None, stop: threading.Event, on_ready: Callable[[], None] = lambda: None
) -> None:
    """``commnav router``: a Zenoh router until ``stop`` is set; ``on_ready()`` once it listens.

    Its endpoints (each must be free to listen on) and configuration file are checked first, and a configuration
    Zenoh refuses is reported as one too: a UsageError naming the option, before anything is opened."""
    for spec in listen:
        check_listen(spec, "--listen")
    if config is not None:
        input_file(config, "--zenoh-config")
    try:
        bus = ZenohBus.open(ZenohOptions(listen=tuple(listen), mode="router", config_file=config))
    except zenoh.ZError as exc:  # a file Zenoh cannot read, or a port taken between the check and the start
        where = f"--zenoh-config {config}" if config is not None else f"--listen {' '.join(listen)}"
        raise UsageError(f"{where}: Zenoh cannot start a router with it ({one_line(exc)})") from None
    on_ready()
    heartbeat = Heartbeat()
    try:
        while not stop.wait(0.2):
            heartbeat.beat()
    finally:
        bus.close()
        heartbeat.stop()
