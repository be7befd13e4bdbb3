"""An in-memory pub/sub bus with Zenoh's key semantics, used by the in-process simulator.

Nodes publish to keys and drain what arrived on the key expressions they subscribe to, exactly as the Zenoh nodes
do; the simulator's observers (the history) see every message in publication order, like the recorder does.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Callable

from commnav_swarm.bus.keyexpr import matches
from commnav_swarm.protocol.messages import Message

Observer = Callable[[str, Message], None]


class MemoryBus:
    """Queues per subscription; ``take`` drains one subscription in arrival order."""

    def __init__(self) -> None:
        self._queues: dict[str, list[tuple[str, Message]]] = defaultdict(list)
        self._patterns: list[str] = []
        self._observers: list[tuple[str, Observer]] = []
        self._routes: dict[str, tuple[list[str], list[Observer]]] = {}

    def subscribe(self, pattern: str) -> None:
        """Start queueing messages whose key matches ``pattern`` (drained by :meth:`take`)."""
        if pattern not in self._queues:
            self._queues[pattern] = []
            self._patterns.append(pattern)
            self._routes.clear()

    def observe(self, pattern: str, observer: Observer) -> None:
        """Call ``observer(key, msg)`` synchronously for every message on ``pattern``."""
        self._observers.append((pattern, observer))
        self._routes.clear()

    def publish(self, key: str, msg: Message) -> None:
        route = self._routes.get(key)
        if route is None:  # keys repeat every step: match each new key once
            route = (
                [p for p in self._patterns if matches(p, key)],
                [o for p, o in self._observers if matches(p, key)],
            )
            self._routes[key] = route
        for pattern in route[0]:
            self._queues[pattern].append((key, msg))
        for observer in route[1]:
            observer(key, msg)

    def take(self, pattern: str) -> list[tuple[str, Message]]:
        """Everything queued on ``pattern`` since the last take, in arrival order."""
        queued = self._queues[pattern]
        self._queues[pattern] = []
        return queued
