"""Choosing a controller: a built-in name, a name an installed package registered (:mod:`commnav_swarm.plugins`),
``package.module:attr`` or ``path/to/file.py:attr``.

``attr`` is an object with a ``controls(obs)`` method, a class whose instances have one (built with no arguments),
or a plain function of the observation. It returns an array (len(obs.controlled), 2): the displacement in metres
each controlled robot should make this step. A controller may set ``boundary = "workspace"`` if it does not keep
its robots inside the safe disc itself (e.g. a baseline without communication awareness): the robots' safety shield
then guards only the physical bodies and the workspace edge.
"""

from __future__ import annotations

import sysconfig
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any, Literal

import numpy as np

from commnav_swarm.control.builtin import builtins
from commnav_swarm.control.observation import Controller, Observation
from commnav_swarm.errors import CommnavError, UsageError

Boundary = Literal["safe_disc", "workspace"]


class ControllerError(CommnavError):
    """A controller raised, returned something that is not finite, or returned the wrong shape (exit code 5; a
    robot node that exits so stops the whole run under ``commnav up``).

    For an exception the controller raised, the message ends with the file and line of the controller's code that
    raised it (``at path/file.py:12 in controls``) and :attr:`traceback_text` holds the controller's part of the
    traceback — the frames from its entry point down, without the harness that called it — which ``commnav
    --debug`` prints and a node always writes to its log."""

    exit_code = 5

    def __init__(self, message: str, *, traceback_text: str | None = None) -> None:
        super().__init__(message)
        self.traceback_text = traceback_text

    @classmethod
    def raised(cls, name: str, exc: BaseException) -> ControllerError:
        """The error for an exception ``exc`` that controller ``name`` raised, naming where in its code."""
        frames = traceback.extract_tb(exc.__traceback__)
        own = frames[_first_controller_frame(frames) :]
        where = _user_frame(own)
        at = f" (at {where.filename}:{where.lineno} in {where.name})" if where is not None else ""
        text = "".join(
            [
                "Traceback of the controller (most recent call last):\n",
                *traceback.format_list(own),
                *traceback.format_exception_only(type(exc), exc),
            ]
        )
        return cls(f"controller {name!r} raised {type(exc).__name__}: {exc}{at}", traceback_text=text)


class _FunctionController:
    def __init__(self, fn: Callable[[Observation], Any]) -> None:
        self.fn = fn
        self.boundary: Boundary = getattr(fn, "boundary", "safe_disc")

    def controls(self, obs: Observation) -> np.ndarray:
        return np.asarray(self.fn(obs), dtype=float)


def load_controller(spec: str) -> Controller:
    """The controller ``spec`` names; UsageError (one line) if it cannot be found or has no ``controls``."""
    known = builtins()
    if spec in known:
        return known[spec]()
    from commnav_swarm import plugins

    entry_point = plugins.entry_point("controllers", spec)  # a name an installed package registered
    if entry_point is not None:
        obj, attr = plugins.load(entry_point, "controllers"), entry_point.value
    else:
        if not plugins.is_spec(spec):
            raise UsageError(
                f"controller {spec!r}: expected one of {', '.join(plugins.names('controllers'))}, {plugins.SPEC_FORMS}"
            )
        obj, attr = plugins.load_spec(spec, "controller"), spec.rpartition(":")[2]
    if isinstance(obj, type):
        try:
            obj = obj()
        except Exception as exc:
            raise UsageError(f"controller {spec!r}: could not build it ({type(exc).__name__}: {exc})") from None
    if hasattr(obj, "controls"):
        return obj
    if callable(obj):
        return _FunctionController(obj)
    raise UsageError(f"controller {spec!r}: {attr} is neither a function nor has a controls(obs) method")


def check_controller(spec: str) -> None:
    """Raise UsageError (one line naming ``spec`` and the problem) if the controller cannot be loaded: an unknown
    name, a missing module, file or attribute, a file that fails to import, a class that cannot be built without
    arguments, an object that cannot control. Run when a scenario is prepared, so a mistake is found before any run
    or process starts rather than by the first step that calls the controller.

    The controller is built as :func:`load_controller` builds it and dropped: a run builds its own (a controller may
    keep state from step to step, so one instance must not serve two runs)."""
    load_controller(spec)


_HARNESS_FILES = (str(Path(__file__).resolve().parent / "harness.py"), str(Path(__file__).resolve()))
_LIBRARY_PATHS = tuple(
    {str(Path(p).resolve()) for key in ("stdlib", "platstdlib", "purelib", "platlib") if (p := sysconfig.get_path(key))}
)


def _first_controller_frame(frames: traceback.StackSummary) -> int:
    """The index of the first frame that is the controller's own: after the harness that called it (and the
    wrapper that calls a plain function)."""
    start = 0
    for i, frame in enumerate(frames):
        if str(Path(frame.filename).resolve()) in _HARNESS_FILES:
            start = i + 1
    return start


def _user_frame(frames: list[traceback.FrameSummary]) -> traceback.FrameSummary | None:
    """The innermost frame in the controller's own code: not in Python's library or an installed dependency
    (numpy raising inside a user's call names the user's line), else the innermost frame."""
    for frame in reversed(frames):
        if not str(Path(frame.filename).resolve()).startswith(_LIBRARY_PATHS):
            return frame
    return frames[-1] if frames else None


def boundary_of(controller: Controller) -> Boundary:
    return getattr(controller, "boundary", "safe_disc")
