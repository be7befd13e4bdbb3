"""Plugins the Python way: controllers, multipath models and receivers that installed packages register as entry
points, or that a scenario names as ``package.module:attr`` / ``path/to/file.py:attr``.

A distribution adds names under the entry-point groups of :data:`GROUPS`, e.g. in its ``pyproject.toml``::

    [project.entry-points."commnav_swarm.controllers"]
    ring-keeper = "my_package.control:RingKeeper"     # a scenario then says controller = "ring-keeper"
    [project.entry-points."commnav_swarm.multipath"]
    blackout = "my_package.fading:Blackout"           # channel.multipath = "blackout"
    [project.entry-points."commnav_swarm.receivers"]
    erasure = "my_package.rx:Erasure"                 # channel.receiver = "erasure"

A controller entry point is what ``package.module:attr`` names in a scenario (:mod:`commnav_swarm.control.registry`):
a plain function of the observation, an object with ``controls(obs)``, or a class built with no arguments. A
multipath model is a class built with no arguments whose instances satisfy
:class:`commnav_swarm.model.channel.MultipathModel` (``per_packet``, ``map_db(ch)``, ``base_db(ch, robots,
points_m, step)``, ``robot_db(ch, pairs, a_m, b_m, step)``: gains in dB added to the mean SNR); a receiver is a
class built with the channel's parameters whose instances satisfy :class:`~commnav_swarm.model.channel.ReceiverModel`
(``floor_db``, ``delivered``, ``noise_variance_m2``). Either must be a function of the channel's seed, links,
positions and step only, so that every process draws the same channel.

The built-in names are known without reading any entry point (:data:`~commnav_swarm.model.channel.MULTIPATH_MODELS`,
:data:`~commnav_swarm.model.channel.RECEIVERS`, :func:`commnav_swarm.control.builtin.builtins`), so loading and
validating a scenario that uses them reads no package metadata; the entry points are read (once per process) only
for a name that is not a built-in, and by ``commnav plugins``. Names are found without importing the plugins; a
plugin is imported when a scenario uses it. A built-in name always wins, and of two distributions registering one
name the first in name order does: the others are listed by ``commnav plugins`` as shadowed and never loaded. Every
process of a run (and every Dask worker) needs the plugin's package (or the ``module:attr`` file) as it needs
commnav-swarm.
"""

from __future__ import annotations

import functools
import importlib
import importlib.util
import sys
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from commnav_swarm.errors import UsageError

if TYPE_CHECKING:
    from importlib.metadata import EntryPoint

Kind = Literal["controllers", "multipath", "receivers"]
ChannelKind = Literal["multipath", "receivers"]
GROUPS: dict[Kind, str] = {
    "controllers": "commnav_swarm.controllers",
    "multipath": "commnav_swarm.multipath",
    "receivers": "commnav_swarm.receivers",
}
"""Kind of plugin → its entry-point group."""
FIELDS: dict[Kind, str] = {
    "controllers": "controller",
    "multipath": "channel.multipath",
    "receivers": "channel.receiver",
}
"""Kind of plugin → the scenario field that names one."""
SPEC_FORMS = "package.module:attr or path/file.py:attr"
"""How a scenario names a user's object instead of a registered name."""
BUILT_IN = "built-in"
"""The ``source`` of the names commnav-swarm itself defines."""


@dataclass(frozen=True)
class Plugin:
    """One registered name: what it is (``target``, ``module:attr``), where it comes from (``source``: built-in,
    or the distribution and version that registered it) and, if another registration of the name wins,
    ``shadowed_by`` (that one's source)."""

    kind: Kind
    name: str
    target: str
    source: str
    shadowed_by: str | None = None

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def _builtins(kind: Kind) -> dict[str, Any]:
    if kind == "controllers":
        from commnav_swarm.control.builtin import builtins

        return dict(builtins())
    from commnav_swarm.model.channel import MULTIPATH_MODELS, RECEIVERS

    return dict(MULTIPATH_MODELS if kind == "multipath" else RECEIVERS)


def _source(ep: EntryPoint) -> str:
    dist = ep.dist
    return f"{dist.name} {dist.version}" if dist is not None else "unknown distribution"


@functools.cache
def _entry_points(kind: Kind) -> tuple[EntryPoint, ...]:
    """The group's entry points in a stable order (distribution name, then entry-point name); read once per
    process, and only when asked (reading every installed distribution's metadata costs tens of milliseconds)."""
    from importlib.metadata import entry_points

    found = entry_points(group=GROUPS[kind])
    return tuple(sorted(found, key=lambda ep: ((ep.dist.name.lower() if ep.dist else ""), ep.name)))


def registered(kind: Kind) -> list[Plugin]:
    """Every name of ``kind``: the built-ins, then the entry points (marked when shadowed)."""
    rows = [
        Plugin(kind, name, f"{cls.__module__}:{cls.__qualname__}", BUILT_IN) for name, cls in _builtins(kind).items()
    ]
    winner = {row.name: row.source for row in rows}
    for ep in _entry_points(kind):
        source = _source(ep)
        rows.append(Plugin(kind, ep.name, ep.value, source, winner.get(ep.name)))
        winner.setdefault(ep.name, source)
    return rows


def names(kind: Kind) -> list[str]:
    """The names a scenario may use for ``kind``, built-ins first (no plugin is imported)."""
    return list(dict.fromkeys(row.name for row in registered(kind)))


def entry_point(kind: Kind, name: str) -> EntryPoint | None:
    """The entry point that provides ``name`` (None for a built-in or an unknown name)."""
    if name in _builtins(kind):
        return None
    return next((ep for ep in _entry_points(kind) if ep.name == name), None)


def is_spec(spec: str) -> bool:
    """Whether ``spec`` has the form ``where:attr`` (both parts non-empty) of a user's object."""
    where, sep, attr = spec.rpartition(":")
    return bool(sep and where and attr)


def unknown_name(kind: Kind, spec: str) -> str | None:
    """Why ``spec`` names no ``kind`` (the reason, for the scenario's error line), or None if it may: a built-in
    (found without reading any entry point), a ``where:attr`` spec (imported when the run is built), or a name an
    installed package registered."""
    if spec in _builtins(kind) or is_spec(spec) or entry_point(kind, spec) is not None:
        return None
    return f"{spec!r} is not one of {', '.join(map(repr, names(kind)))}, {SPEC_FORMS}"


def load(ep: EntryPoint, kind: Kind) -> Any:
    """Import what ``ep`` names; UsageError (one line naming the entry point and its distribution) if it cannot."""
    try:
        return ep.load()
    except Exception as exc:
        raise UsageError(
            f"{FIELDS[kind]} {ep.name!r}: the entry point {ep.value} of {_source(ep)} cannot be loaded "
            f"({type(exc).__name__}: {exc})"
        ) from None


def load_spec(spec: str, field: str) -> Any:
    """The object ``package.module:attr`` or ``path/file.py:attr`` names; UsageError (one line naming ``field``,
    ``spec`` and the problem) for a missing module, file or attribute, or a file that fails to import."""
    where, _, attr = spec.rpartition(":")
    module = _import(where, spec, field)
    try:
        return getattr(module, attr)
    except AttributeError:
        raise UsageError(f"{field} {spec!r}: {where} has no attribute {attr!r}") from None


def _import(where: str, spec: str, field: str) -> Any:
    if where.endswith(".py"):
        path = Path(where).expanduser().resolve()
        if not path.is_file():
            raise UsageError(f"{field} {spec!r}: no such file {path}")
        name = f"commnav_user_module_{abs(hash(str(path)))}"  # one module per file, whichever field names it
        if name in sys.modules:
            return sys.modules[name]
        module_spec = importlib.util.spec_from_file_location(name, path)
        assert module_spec is not None and module_spec.loader is not None
        module = importlib.util.module_from_spec(module_spec)
        sys.modules[name] = module
        try:
            module_spec.loader.exec_module(module)
        except Exception as exc:
            del sys.modules[name]
            raise UsageError(f"{field} {spec!r}: {path.name} failed to import ({type(exc).__name__}: {exc})") from None
        return module
    try:
        return importlib.import_module(where)
    except Exception as exc:
        raise UsageError(f"{field} {spec!r}: cannot import {where} ({type(exc).__name__}: {exc})") from None


def _protocol(kind: ChannelKind) -> type:
    from commnav_swarm.model.channel import MultipathModel, ReceiverModel

    return MultipathModel if kind == "multipath" else ReceiverModel


def protocol_members(protocol: type) -> tuple[str, ...]:
    """The attributes and methods a :class:`typing.Protocol` asks for, in the order it declares them."""
    methods = [n for n, v in vars(protocol).items() if callable(v) and not n.startswith("_")]
    return tuple(dict.fromkeys([*getattr(protocol, "__annotations__", {}), *methods]))


def model_factory(kind: ChannelKind, spec: str) -> Callable[..., Any]:
    """What builds the model ``spec`` names for ``kind`` (``channel.multipath`` or ``channel.receiver``): a built-in
    class as it is; else a plugin's entry point or a ``where:attr`` object — a class (or factory), or an instance
    used as it is — wrapped so that what it builds is checked against the kind's protocol. UsageError (one line
    naming the field, the spec and the problem) for an unknown name or an object that cannot be loaded; the check of
    what it builds raises one too, when the channel is built."""
    field = FIELDS[kind]
    known = _builtins(kind)
    if spec in known:
        return known[spec]
    ep = entry_point(kind, spec)
    if ep is not None:
        obj, what = load(ep, kind), f"the entry point {ep.value} of {_source(ep)}"
    elif is_spec(spec):
        obj, what = load_spec(spec, field), spec.rpartition(":")[2]
    else:
        raise UsageError(f"{field}: {unknown_name(kind, spec)}")
    protocol = _protocol(kind)

    def check(model: Any) -> Any:
        missing = [m for m in protocol_members(protocol) if not hasattr(model, m)]
        if missing:
            raise UsageError(
                f"{field} {spec!r}: {what} is not a {protocol.__name__} "
                f"(commnav_swarm.model.channel): it has no {', '.join(missing)}"
            )
        return model

    if not isinstance(obj, type) and isinstance(obj, protocol):
        return lambda *args: obj  # an instance: every channel of the process shares it (it must keep no state)
    if not callable(obj):
        return lambda *args: check(obj)  # names what is missing

    def build(*args: Any) -> Any:
        try:
            model = obj(*args)
        except Exception as exc:
            raise UsageError(f"{field} {spec!r}: could not build it ({type(exc).__name__}: {exc})") from None
        return check(model)

    return build
