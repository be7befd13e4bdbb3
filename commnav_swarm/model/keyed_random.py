"""Keyed (counter-based) randomness: every draw is a pure function of its key.

A key is ``(seed, purpose, a, b, step)``: the scenario seed, what the draw is for (sensing noise, fading, random
search, ...), the node or link it belongs to, and the step index. Because a draw depends on its key only — never on
how many draws happened before it — the same seed gives the same history whatever the order in which messages
arrive or which process draws the number. This is what makes a lockstep multi-process run bit-identical to the
in-process run.

Small per-step draws use BLAKE2b (from :mod:`hashlib`) as a pseudo-random function over the packed key: 64 bytes of
digest give eight 53-bit uniforms, and normals come from the Box–Muller transform. That costs about a microsecond,
where building a keyed NumPy generator costs ~15 µs, which matters at ~10 draws per step. Large one-off fields
(shadowing, a static multipath map, the plane waves of a sum-of-sinusoids field) use a NumPy generator seeded from
the same key via :func:`field_generator`.
"""

from __future__ import annotations

import hashlib
import math
import struct
from enum import IntEnum

import numpy as np

_INV_TWO_POW_53 = 1.0 / 9007199254740992.0  # 2**-53: a 53-bit integer → [0, 1)
_KEY = struct.Struct("<6q")
_U64X8 = struct.Struct("<8Q")


class Purpose(IntEnum):
    """What a random draw is for; part of every key so that streams never collide."""

    TARGET_NOISE = 1
    SENSING_NOISE = 2
    FADING = 3
    RANDOM_SEARCH = 4
    SHADOWING_FIELD = 5
    MULTIPATH_FIELD = 6
    MULTIPATH_WAVES = 7
    COMM_NOISE = 8
    SITE_SURVEY = 16  # the learned map's a-priori measurement positions
    SITE_SURVEY_FADING = 17  # their per-packet fading draws


def uniforms(seed: int, purpose: Purpose, a: int, b: int, step: int, n: int) -> list[float]:
    """Return ``n`` independent uniforms in [0, 1) for the key ``(seed, purpose, a, b, step)``."""
    if n <= 8:  # one block (almost every draw): the loop below, unrolled
        digest = hashlib.blake2b(_KEY.pack(seed, purpose, a, b, step, 0), digest_size=64).digest()
        return [(w >> 11) * _INV_TWO_POW_53 for w in _U64X8.unpack(digest)[:n]]
    out: list[float] = []
    block = 0
    while len(out) < n:
        digest = hashlib.blake2b(_KEY.pack(seed, purpose, a, b, step, block), digest_size=64).digest()
        out.extend([(w >> 11) * _INV_TWO_POW_53 for w in _U64X8.unpack(digest)])
        block += 1
    del out[n:]
    return out


def normals(seed: int, purpose: Purpose, a: int, b: int, step: int, n: int) -> list[float]:
    """Return ``n`` independent standard normals for the key, by the Box–Muller transform."""
    u = uniforms(seed, purpose, a, b, step, 2 * ((n + 1) // 2))
    out: list[float] = []
    for i in range(0, len(u), 2):
        radius = math.sqrt(-2.0 * math.log(1.0 - u[i]))  # 1 - u is in (0, 1]: log is finite
        angle = 2.0 * math.pi * u[i + 1]
        out.append(radius * math.cos(angle))
        out.append(radius * math.sin(angle))
    return out[:n]


def field_generator(seed: int, purpose: Purpose, a: int = 0, b: int = 0) -> np.random.Generator:
    """A NumPy generator for one-off bulk draws (spatial fields), keyed like every other draw."""
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence([seed, int(purpose), a, b])))


def link_id(node_a: int, node_b: int) -> tuple[int, int]:
    """Unordered link key: the pair sorted, so both directions of a link share one fading draw (footnote 2)."""
    return (node_a, node_b) if node_a <= node_b else (node_b, node_a)
