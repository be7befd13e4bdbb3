"""Typer parameters generated from the option records of :mod:`commnav_swarm.options`.

A command declares only what is its own (``node``'s role argument, ``--json``) and takes the run options as one
record: ``@options_command(UpOptions, "up")`` on ``def up(opts: UpOptions, json_out: …)`` gives ``up`` one Typer
option per field of :class:`~commnav_swarm.options.UpOptions` — its flags, help, default and, for ``node``, its
``COMMNAV_*`` variable — and calls the function with the record built from what was parsed (so the record's own
checks run, and a bad value is one :class:`~commnav_swarm.errors.UsageError`).
"""

from __future__ import annotations

import functools
import inspect
import types
import typing
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any, TypeVar

import typer

from commnav_swarm.options import Flag, SwarmOptions, cli_fields

F = TypeVar("F", bound=Callable[..., Any])
WITH_ENV = ("node",)
"""Commands whose options can also come from ``COMMNAV_*`` variables (what docker compose sets)."""


def _cli_type(hint: Any) -> tuple[Any, bool]:
    """The type Typer parses a field as, and whether the field is a tuple (a repeatable option, given as a list)."""
    if typing.get_origin(hint) is tuple:
        return list[typing.get_args(hint)[0]] | None, True
    if typing.get_origin(hint) in (typing.Union, types.UnionType) and set(typing.get_args(hint)) == {str, Path}:
        return str, False  # a preset name or a path: taken as text, resolved by the scenario loader
    return hint, False


def option_annotation(flag: Flag, hint: Any, command: str) -> Any:
    """``Annotated[type, typer.Option(...)]`` for one option of ``command``."""
    cli_type, _ = _cli_type(hint)
    option = typer.Option(
        *flag.flags,
        help=flag.help,
        envvar=flag.envvar if command in WITH_ENV else None,
        hidden=flag.hidden,
        metavar=flag.metavar,
    )
    return Annotated[cli_type, option]


def shared_option(cls: type[SwarmOptions], name: str, command: str = "") -> Any:
    """The Typer annotation of the field ``name`` of ``cls``, for a command that takes it without the record
    (``sim`` and ``sweep`` take ``--scenario``, ``--set``, ``--steps`` … as ``up`` does)."""
    for f, flag, hint in cli_fields(cls):
        if f.name == name:
            return option_annotation(flag, hint, command)
    raise KeyError(name)


def options_command(cls: type[SwarmOptions], command: str) -> Callable[[F], F]:
    """Give a Typer command one option per field of ``cls`` and call it with ``opts=cls(...)`` (module docstring)."""
    fields = cli_fields(cls)

    def decorate(func: F) -> F:
        own = [p for p in inspect.signature(func, eval_str=True).parameters.values() if p.name != "opts"]
        taken = {p.name for p in own}
        generated = []
        repeatable = set()
        for f, flag, hint in fields:
            if f.name in taken:
                raise TypeError(f"{func.__name__}: parameter {f.name!r} is also an option of {cls.__name__}")
            _, is_tuple = _cli_type(hint)
            if is_tuple:
                repeatable.add(f.name)
            generated.append(
                inspect.Parameter(
                    f.name,
                    inspect.Parameter.KEYWORD_ONLY,
                    default=None if is_tuple else f.default,
                    annotation=option_annotation(flag, hint, command),
                )
            )
        names = {f.name for f, _, _ in fields}

        @functools.wraps(func)
        def command_function(**values: Any) -> Any:
            parsed = {name: values.pop(name) for name in names}
            for name in repeatable:
                parsed[name] = tuple(parsed[name] or ())
            return func(opts=cls(**parsed), **values)

        own = [p.replace(kind=inspect.Parameter.KEYWORD_ONLY) for p in own]
        command_function.__signature__ = inspect.Signature([*generated, *own])  # type: ignore[attr-defined]
        command_function.__annotations__ = {}  # the signature above is the whole truth; no strings to resolve
        return typing.cast(F, command_function)

    return decorate
