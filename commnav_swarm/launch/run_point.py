"""Run one point as a swarm of processes over Zenoh — what ``commnav up``, :func:`commnav_swarm.api.swarm` and a
sweep's ``--transport zenoh`` all do — and return its :class:`~commnav_swarm.run.Run`.

It sits below both the API and the analysis, so a sweep runs a swarm without importing the API above it.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Callable, Iterator
from typing import Any

from commnav_swarm.errors import MissingExtra
from commnav_swarm.options import UpOptions
from commnav_swarm.run import Run, RunFailed, RunInterrupted


def run_swarm(
    opts: UpOptions,
    on_progress: Callable[[dict[str, Any]], None] | None = None,
    on_notice: Callable[[str], None] | None = None,
) -> Run:
    """:func:`commnav_swarm.api.swarm` for an options record (what ``commnav up`` parsed)."""
    from commnav_swarm.launch.live_view import LiveViewUnavailable
    from commnav_swarm.launch.supervisor import Supervisor

    try:
        sup = Supervisor(opts, on_progress=on_progress, on_notice=on_notice)
    except LiveViewUnavailable as exc:  # before any process starts: only the SDK can be missing here
        raise MissingExtra(str(exc)) from None
    with _signals_stop(sup.stop):
        outcome = sup.run()
    run = Run.of(outcome.history, outcome.record, tuple(outcome.failures)) if outcome.history is not None else None
    if outcome.exit_code == RunInterrupted.exit_code:
        raise RunInterrupted([f for f in outcome.failures if f != "interrupted"], run, outcome.record)
    if run is None or outcome.exit_code == RunFailed.exit_code:
        raise RunFailed(outcome.failures, run, outcome.record)
    return run


@contextlib.contextmanager
def _signals_stop(stop: threading.Event) -> Iterator[None]:
    """While the swarm runs, SIGINT, SIGTERM and SIGHUP (its terminal closed) ask it to stop cleanly (children
    stopped, the recording finished) instead of raising in the middle of the supervisor, or killing it without
    cleanup; the previous handlers come back afterwards. Signals can be handled only on the main thread: elsewhere
    nothing changes."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {signum: signal.getsignal(signum) for signum in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
    for signum in previous:
        signal.signal(signum, lambda *_: stop.set())
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
