"""Key-expression matching with Zenoh's wildcard rules, for the in-memory bus.

``*`` matches exactly one chunk (a non-empty part between slashes); ``**`` matches zero or more chunks.
"""

from __future__ import annotations

from functools import lru_cache


def matches(pattern: str, key: str) -> bool:
    """True if the concrete ``key`` matches the key expression ``pattern``."""
    return _match(tuple(pattern.split("/")), tuple(key.split("/")))


@lru_cache(maxsize=4096)
def _match(pat: tuple[str, ...], key: tuple[str, ...]) -> bool:
    if not pat:
        return not key
    head, rest = pat[0], pat[1:]
    if head == "**":
        return any(_match(rest, key[i:]) for i in range(len(key) + 1))
    if not key:
        return False
    return (head == "*" or head == key[0]) and _match(rest, key[1:])
