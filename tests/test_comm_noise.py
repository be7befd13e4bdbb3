"""The communication-noise receiver (``channel.receiver = "noise"``): its law, the keyed noise on measurements, and
the base's filter weighting measurements by the noise it knows from the SNR it measured."""

from __future__ import annotations

import numpy as np
import pytest

from commnav_swarm import simulate
from commnav_swarm.environment import Environment
from commnav_swarm.recording.report import comm_noise_by_snr, write_report
from commnav_swarm.runs import resolve

NOISE = {"channel.receiver": "noise"}


def _receiver(**overrides: object):
    s = resolve("fig4", [f"{k}={v}" for k, v in {**NOISE, **overrides}.items()])
    return Environment.build(s).channel.receiver


def test_noise_receiver_keeps_packets_down_to_its_floor_with_variance_c_over_snr() -> None:
    rx = _receiver(**{"channel.noise_floor_db": 2.0, "channel.noise_variance_at_0db_m2": 10.0})
    assert rx.delivered(np.array([1.9, 2.1, 9.0, 30.0]), 10.0).tolist() == [False, True, True, True]
    assert rx.floor_db(10.0) == 2.0
    assert [rx.noise_variance_m2(g) for g in (0.0, 10.0, 20.0)] == pytest.approx([10.0, 1.0, 0.1])
    exact = Environment.build(resolve("fig4")).channel.receiver
    assert exact.delivered(np.array([9.0, 10.5]), 10.0).tolist() == [False, True]
    assert exact.noise_variance_m2(0.0) == 0.0


@pytest.fixture(scope="module")
def noisy_run():
    return simulate("fig4", overrides={**NOISE, "channel.noise_variance_at_0db_m2": 300.0}, steps=300)


def test_the_noise_on_received_measurements_follows_the_receiver_law(noisy_run) -> None:
    h = noisy_run.history
    assert h.comm_noise_snr_db.size > 1000  # about four measurements a step reach the base
    rx = h.env.channel.receiver
    sigma = np.sqrt([rx.noise_variance_m2(g) for g in h.comm_noise_snr_db])
    normalised = h.comm_noise_error_m / sigma[:, None]
    assert np.mean(normalised**2) == pytest.approx(1.0, abs=0.1)  # unit variance per axis once scaled by σ_c(γ)
    assert abs(np.mean(normalised)) < 0.1
    centres, std, count = comm_noise_by_snr(h)
    law = np.sqrt([rx.noise_variance_m2(g) for g in centres])
    well_filled = count >= 100
    assert well_filled.any() and np.allclose(std[well_filled], law[well_filled], rtol=0.3)


def test_the_base_weights_noisy_measurements_by_the_snr_it_measured(noisy_run) -> None:
    """A consistent filter has E[eᵀP⁻¹e] = 2 for a 2-D error; fusing the noisy measurements with the sensor's R
    alone (ignoring the link's σ_c²) gives ~230 in this run."""
    h = noisy_run.history
    e = h.estimate_m - h.target_m
    nees = np.einsum("ki,kij,kj->k", e, np.linalg.inv(h.covariance_m2), e)[h.steps // 2 :]
    assert 0.5 < nees.mean() < 4.0


def test_the_noise_is_keyed_and_the_threshold_receiver_is_untouched() -> None:
    a = simulate("fig4", overrides=NOISE, steps=60, seed=3)
    b = simulate("fig4", overrides=NOISE, steps=60, seed=3)
    exact = simulate("fig4", steps=60, seed=3)
    assert a.summary.history_sha256 == b.summary.history_sha256 != exact.summary.history_sha256
    assert np.array_equal(a.history.comm_noise_error_m, b.history.comm_noise_error_m)
    assert exact.history.comm_noise_snr_db.size == 0


def test_report_draws_the_noise_against_snr_only_for_a_noise_receiver(noisy_run, tmp_path) -> None:
    write_report(noisy_run.history, tmp_path / "noisy")
    assert (tmp_path / "noisy" / "comm_noise.png").stat().st_size > 0
    write_report(simulate("fig3", steps=20).history, tmp_path / "exact")
    assert not (tmp_path / "exact" / "comm_noise.png").exists()
