"""Keyed randomness: draws depend on their key only, and have the right distributions."""

from __future__ import annotations

import numpy as np
from scipy import stats

from commnav_swarm.model.keyed_random import Purpose, normals, uniforms


def test_a_draw_depends_only_on_its_key() -> None:
    a = normals(9, Purpose.FADING, 1, 2, 50, 2)
    assert normals(9, Purpose.FADING, 1, 2, 50, 2) == a
    assert normals(9, Purpose.FADING, 1, 2, 51, 2) != a
    assert normals(9, Purpose.SENSING_NOISE, 1, 2, 50, 2) != a
    assert normals(10, Purpose.FADING, 1, 2, 50, 2) != a


def test_uniforms_and_normals_have_the_right_distribution() -> None:
    u = np.array([x for k in range(3000) for x in uniforms(1, Purpose.RANDOM_SEARCH, 0, 0, k, 3)])
    assert u.min() >= 0.0 and u.max() < 1.0
    assert stats.kstest(u, "uniform").pvalue > 0.01
    z = np.array([x for k in range(3000) for x in normals(1, Purpose.SENSING_NOISE, 3, 0, k, 2)])
    assert stats.kstest(z, "norm").pvalue > 0.01
    pairs = z.reshape(-1, 2)
    assert abs(np.corrcoef(pairs[:, 0], pairs[:, 1])[0, 1]) < 0.05
