"""Information filters for the target (the paper's IF [12]) and decentralized fusion at the base.

State in information form: information matrix Y = P⁻¹ and information vector y = Y x̂, with the process model of
Eq. 3 (x[k+1] = A x[k] + w, w ~ N(0, Q)).

* Prediction: P⁻ = A P Aᵀ + Q, Y⁻ = (P⁻)⁻¹, y⁻ = Y⁻ A x̂.
* Update with measurements z_j of covariance R_j (Eq. 4–5): Y = Y⁻ + Σ_j R_j⁻¹, y = y⁻ + Σ_j R_j⁻¹ z_j.
  Fusing all arrivals is a sum, so the centralized base needs nothing but the raw measurements that arrived; R_j is
  built from the filter's own predicted estimate, since nobody knows the true target.

Decentralized fusion uses **channel filters** (Grime & Durrant-Whyte, 1994): each robot runs a local IF over its own
measurements and sends its posterior (y_j, Y_j). The base keeps, per robot, the information it already holds in
common with that robot — the last posterior it received from it, propagated by the same prediction — and adds only
the difference ``Y_j − Y_common,j``. The common prior (and everything an earlier packet already delivered) is thus
never counted twice, however many robots share it. When every robot gets through every step the result equals the
centralized IF on the same measurements; with a static target (Q = 0) it equals it after any pattern of drops.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from commnav_swarm.model.linalg2 import inv2, solve2


@dataclass(frozen=True, slots=True)
class InfoState:
    """An estimate in information form: y [1/m] and Y [1/m²]."""

    y: np.ndarray
    Y: np.ndarray

    @classmethod
    def from_moments(cls, mean_m: np.ndarray, cov_m2: np.ndarray) -> InfoState:
        Y = inv2(np.asarray(cov_m2, dtype=float))
        return cls(Y @ np.asarray(mean_m, dtype=float), Y)

    @property
    def mean_m(self) -> np.ndarray:
        return solve2(self.Y, self.y)

    @property
    def cov_m2(self) -> np.ndarray:
        return inv2(self.Y)


def predict(s: InfoState, A: np.ndarray, Q: np.ndarray) -> InfoState:
    """Time update of the information filter through Eq. 3."""
    P = A @ inv2(s.Y) @ A.T + Q
    x = A @ solve2(s.Y, s.y)
    Y = inv2(P)
    return InfoState(Y @ x, _symmetric(Y))


def predict_for_step(s: InfoState, k: int, A: np.ndarray, Q: np.ndarray) -> InfoState:
    """x̂[k|k−1] from the posterior at k − 1; at k = 0 the prior already is x̂[0|−1] and is returned as is."""
    return predict(s, A, Q) if k > 0 else s


def update(s: InfoState, measurements: list[tuple[np.ndarray, np.ndarray]]) -> InfoState:
    """Measurement update: add R_j⁻¹ z_j and R_j⁻¹ for each (z_j, R_j), in the given (deterministic) order."""
    y, Y = s.y.copy(), s.Y.copy()
    for z, R in measurements:
        Rinv = inv2(R)
        y += Rinv @ z
        Y += Rinv
    return InfoState(y, _symmetric(Y))


@dataclass(frozen=True, slots=True)
class ChannelFilterFusion:
    """The base's fused estimate plus, per robot, the information it holds in common with that robot."""

    fused: InfoState
    common: tuple[InfoState, ...]

    @classmethod
    def start(cls, prior: InfoState, robots: int) -> ChannelFilterFusion:
        return cls(prior, (prior,) * robots)


def fuse_channel_filters(
    f: ChannelFilterFusion, k: int, A: np.ndarray, Q: np.ndarray, posteriors: dict[int, InfoState]
) -> ChannelFilterFusion:
    """One step at the base at index k: predict everything (as in :func:`predict_for_step`), then add each arrived
    posterior's new information.

    ``posteriors`` maps robot index → (y_j, Y_j) received this step; they are added in index order. A difference
    that the nonlinear prediction made slightly indefinite (possible after a long outage with Q > 0) is clipped to
    its positive semi-definite part, so fusion can never remove information.
    """
    fused = predict_for_step(f.fused, k, A, Q)
    common = [predict_for_step(c, k, A, Q) for c in f.common]
    y, Y = fused.y.copy(), fused.Y.copy()
    for j in sorted(posteriors):
        post = posteriors[j]
        dY = _psd_part(post.Y - common[j].Y)
        y += post.y - common[j].y
        Y += dY
        common[j] = post
    return ChannelFilterFusion(InfoState(y, _symmetric(Y)), tuple(common))


def _symmetric(M: np.ndarray) -> np.ndarray:
    return 0.5 * (M + M.T)


def _psd_part(M: np.ndarray) -> np.ndarray:
    """M's positive semi-definite part (M itself when it already is one: a 2×2 test, no eigen-decomposition)."""
    M = _symmetric(M)
    (a, b), (_, d) = M.tolist()
    if a >= 0.0 and d >= 0.0 and a * d >= b * b:
        return M
    eigval, eigvec = np.linalg.eigh(M)
    return (eigvec * np.clip(eigval, 0.0, None)) @ eigvec.T
