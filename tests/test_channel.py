"""Channel model (Eq. 9–10): Rician statistics, shadowing field, obstacle losses, packet-dropping receiver."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy import stats

from commnav_swarm.environment import channel_params
from commnav_swarm.model.channel import ChannelModel, Grid, correlated_shadowing_db, delivered
from tests.conftest import prepared


def model(**changes) -> ChannelModel:
    scn, _ = prepared("fig3")
    return ChannelModel(dataclasses.replace(channel_params(scn), **changes), seed=5)


@pytest.mark.parametrize("k_factor", [0.0, 2.0, 10.0])
def test_per_packet_rician_snr_follows_eq9(k_factor: float) -> None:
    """γ·2(K+1)/γ̄ is non-central χ² with 2 degrees of freedom and non-centrality 2K (the pdf of Eq. 9)."""
    ch = model(multipath="per_packet", rician_k_base=k_factor)
    point = np.array([[0.0, 0.0]])
    samples = []
    for step in range(4000):
        mean_db, snr_db = ch.base_snr_db([0], point, step)
        samples.append(10 ** ((snr_db[0] - mean_db[0]) / 10))
    scaled = np.array(samples) * 2 * (k_factor + 1)
    result = stats.kstest(scaled, stats.ncx2(df=2, nc=2 * k_factor).cdf)
    assert result.pvalue > 0.01
    assert np.mean(samples) == pytest.approx(1.0, abs=0.06)  # the gain is normalised: E[γ] = γ̄


def test_static_multipath_field_has_the_same_distribution_and_is_fixed_in_time() -> None:
    ch = model(multipath="static_field", rician_k_base=2.0)
    gains = 10 ** (ch.multipath_db.ravel()[:20000] / 10) * 2 * 3
    assert stats.kstest(gains, stats.ncx2(df=2, nc=4).cdf).pvalue > 0.01
    point = np.array([[3.0, 4.0]])
    assert ch.base_snr_db([0], point, 1)[1][0] == ch.base_snr_db([0], point, 99)[1][0]


def test_both_directions_of_a_link_share_one_fading_draw() -> None:
    ch = model(multipath="per_packet", rician_k_robot=1.0)
    a, b = np.array([[0.0, 0.0]]), np.array([[5.0, 1.0]])
    forward = ch.robot_snr_db([(1, 2)], a, b, 7)[1]
    backward = ch.robot_snr_db([(2, 1)], b, a, 7)[1]
    assert forward[0] == backward[0]
    assert ch.robot_snr_db([(1, 2)], a, b, 8)[1][0] != forward[0]


def test_path_loss_follows_eq10() -> None:
    ch = model(obstacle_centers_m=(), obstacle_radii_m=(), obstacle_attenuation_db=(), shadowing_sigma_db=0.0)
    base = np.array(ch.params.base_m)
    for d in (2.0, 10.0, 40.0):
        snr = ch.base_mean_snr_db((base + np.array([d, 0.0]))[None, :])[0]
        assert snr == pytest.approx(ch.params.gamma0_db - 10 * ch.params.path_loss_exponent * np.log10(d))


def test_obstacle_in_the_line_of_sight_costs_its_attenuation() -> None:
    ch = model(
        shadowing_sigma_db=0.0,
        obstacle_centers_m=((0.0, 0.0),),
        obstacle_radii_m=(2.0,),
        obstacle_attenuation_db=(9.0,),
        base_m=(-10.0, 0.0),
    )
    behind = np.array([[10.0, 0.0]])  # 20 m from the base, straight through the obstacle
    clear = np.array([[-10.0 + 20.0 * np.cos(0.5), 20.0 * np.sin(0.5)]])  # 20 m, passes 4.8 m from it
    assert ch.base_mean_snr_db(clear)[0] - ch.base_mean_snr_db(behind)[0] == pytest.approx(9.0)


def test_correlated_shadowing_has_the_requested_variance_and_correlation() -> None:
    grid = Grid.covering(60.0, 0.5)
    fields = np.stack([correlated_shadowing_db(grid, 3.2, 3.09, seed) for seed in range(6)])
    assert fields.std() == pytest.approx(3.2, rel=0.1)
    lag = 6  # cells = 3 m
    corr = np.mean(fields[:, :, :-lag] * fields[:, :, lag:]) / fields.var()
    assert corr == pytest.approx(np.exp(-3.0 / 3.09), abs=0.08)


def test_packet_dropping_receiver_keeps_only_packets_above_threshold() -> None:
    assert delivered(10.0001, 10.0) and not delivered(10.0, 10.0) and not delivered(-3.0, 10.0)


def test_noisy_map_differs_from_the_true_map_only_by_multipath() -> None:
    ch = model(multipath="static_field", rician_k_base=2.0, knowledge="no_multipath")
    exact = model(multipath="static_field", rician_k_base=2.0, knowledge="exact")
    assert np.array_equal(ch.believed_map_db(), ch.mean_map_db())
    assert np.array_equal(exact.believed_map_db(), exact.true_map_db())
    assert np.allclose(ch.true_map_db() - ch.believed_map_db(), ch.multipath_db)
