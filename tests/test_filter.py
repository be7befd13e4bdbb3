"""Information filter (centralized) and channel-filter fusion (decentralized)."""

from __future__ import annotations

import numpy as np
import pytest

from commnav_swarm.model import filter as f
from commnav_swarm.model.filter import ChannelFilterFusion, InfoState


def random_spd(rng: np.random.Generator, scale: float) -> np.ndarray:
    a = rng.normal(size=(2, 2))
    return scale * (a @ a.T + 0.2 * np.eye(2))


def plain_kalman(x0, P0, A, Q, batches):
    """A textbook covariance-form Kalman filter with sequential measurement updates."""
    x, P, out = x0.copy(), P0.copy(), []
    for k, batch in enumerate(batches):
        if k > 0:
            x, P = A @ x, A @ P @ A.T + Q
        for z, R in batch:
            S = P + R
            K = P @ np.linalg.inv(S)
            x = x + K @ (z - x)
            P = (np.eye(2) - K) @ P
        out.append((x.copy(), P.copy()))
    return out


def test_information_filter_equals_a_plain_kalman_filter() -> None:
    rng = np.random.default_rng(1)
    for _ in range(10):
        A = np.eye(2) + 0.05 * rng.normal(size=(2, 2))
        Q = random_spd(rng, 0.01)
        x0, P0 = rng.normal(size=2), random_spd(rng, 4.0)
        batches = [
            [(rng.normal(size=2) * 3, random_spd(rng, 0.5)) for _ in range(rng.integers(0, 5))] for _ in range(40)
        ]
        s = InfoState.from_moments(x0, P0)
        for k, (batch, (x_ref, P_ref)) in enumerate(zip(batches, plain_kalman(x0, P0, A, Q, batches), strict=True)):
            s = f.update(f.predict_for_step(s, k, A, Q), batch)
            assert np.allclose(s.mean_m, x_ref, rtol=1e-9, atol=1e-9)
            assert np.allclose(s.cov_m2, P_ref, rtol=1e-9, atol=1e-12)


def local_posteriors(rng, prior, A, Q, n, steps):
    """Per robot and step: the measurement (z, R) and the local filter's posterior."""
    meas = [[(rng.normal(size=2), random_spd(rng, 0.3)) for _ in range(n)] for _ in range(steps)]
    local = [prior] * n
    posts = []
    for k in range(steps):
        local = [f.update(f.predict_for_step(local[j], k, A, Q), [meas[k][j]]) for j in range(n)]
        posts.append(local)
    return meas, posts


def test_channel_filters_equal_the_centralized_filter_when_nothing_drops() -> None:
    rng = np.random.default_rng(2)
    A, Q = np.eye(2), random_spd(rng, 0.02)
    prior = InfoState.from_moments(np.zeros(2), np.eye(2) * 25)
    meas, posts = local_posteriors(rng, prior, A, Q, 4, 30)
    fusion, central = ChannelFilterFusion.start(prior, 4), prior
    for k in range(30):
        fusion = f.fuse_channel_filters(fusion, k, A, Q, dict(enumerate(posts[k])))
        central = f.update(f.predict_for_step(central, k, A, Q), meas[k])
        assert np.allclose(fusion.fused.Y, central.Y, rtol=1e-10)
        assert np.allclose(fusion.fused.mean_m, central.mean_m, rtol=1e-9, atol=1e-12)


def test_channel_filters_never_count_the_common_prior_twice_under_drops() -> None:
    """Static target (Q = 0): after any drop pattern the fused information is the prior plus the measurement
    information of every robot up to its last delivered posterior — the prior counted exactly once."""
    rng = np.random.default_rng(3)
    A, Q = np.eye(2), np.zeros((2, 2))
    prior = InfoState.from_moments(np.array([1.0, -2.0]), np.eye(2) * 25)
    meas, posts = local_posteriors(rng, prior, A, Q, 5, 25)
    fusion = ChannelFilterFusion.start(prior, 5)
    last = [-1] * 5
    for k in range(25):
        arrived = {j: posts[k][j] for j in range(5) if rng.random() < 0.5}
        fusion = f.fuse_channel_filters(fusion, k, A, Q, arrived)
        for j in arrived:
            last[j] = k
        expected = f.update(prior, [meas[i][j] for j in range(5) for i in range(last[j] + 1)])
        assert np.allclose(fusion.fused.Y, expected.Y, rtol=1e-10)
        assert np.allclose(fusion.fused.mean_m, expected.mean_m, rtol=1e-9, atol=1e-12)
    naive = sum(p.Y for p in posts[-1])  # summing local posteriors counts the prior five times
    assert not np.allclose(naive, fusion.fused.Y)


def test_moments_round_trip() -> None:
    s = InfoState.from_moments(np.array([3.0, 4.0]), np.array([[2.0, 0.3], [0.3, 1.0]]))
    assert s.mean_m == pytest.approx([3.0, 4.0])
    assert np.allclose(s.cov_m2, [[2.0, 0.3], [0.3, 1.0]])
