"""The run metrics, defined once (commnav_swarm.metrics): small cases whose values follow from the definitions."""

from __future__ import annotations

import numpy as np
import pytest

from commnav_swarm import metrics


def test_sweet_spot_error_uses_the_position_after_the_move() -> None:
    after = np.array([[[13.0, 0.0]], [[10.5, 0.0]]])  # q[1], q[2]
    target = np.array([[0.0, 0.0], [1.0, 0.0]])  # x[0], x[1]
    assert metrics.sweet_spot_errors_m(after, target, 10.0)[:, 0].tolist() == pytest.approx([3.0, 0.5])
    assert metrics.step_sweet_spot_errors_m([(10.5, 0.0)], (1.0, 0.0), 10.0) == pytest.approx([0.5])


def test_convergence_step_is_the_first_step_that_stays_converged() -> None:
    e = np.array([[2.0, 2.0], [0.1, 0.2], [0.6, 0.1], [0.1, 0.1], [0.2, np.nan]])  # NaN: a lost robot
    assert metrics.convergence_step(e, 10.0) == 3  # tolerance 0.5 m; step 2 broke the first stretch
    assert metrics.convergence_step(e[:3], 10.0) is None
    assert metrics.time_averaged_error_m(e) == pytest.approx(np.mean([0.6, 0.1, 0.1, 0.1, 0.2]))


def test_connected_fraction_counts_steps_after_a_loss_as_not_connected() -> None:
    connected = np.array([[True, True], [True, False], [False, False], [False, False]])
    alive = np.array([[True, True], [True, True], [True, False], [True, False]])
    whole, alive_only = metrics.connected_fractions(connected, alive)
    assert whole.tolist() == [0.5, 0.25] and alive_only.tolist() == [0.5, 0.5]


def test_clearance_counts_the_safe_disc_edge() -> None:
    q = np.array([[[9.0, 0.0], [-5.0, 0.0]]])
    gap = metrics.min_clearance_m(q, np.array([0.5, 0.5]), np.zeros((0, 2)), np.zeros(0), 50.0, (0.0, 0.0), 10.0)
    assert gap == pytest.approx(0.5)  # 10 − 9 − 0.5 to the disc edge, closer than the robots (13 m) or the workspace
    assert metrics.min_clearance_m(np.full((1, 2, 2), np.nan), np.ones(2), [], [], 50.0, (0, 0), 10.0) is None
