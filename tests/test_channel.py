"""Channel model (Eq. 9–10): Rician statistics, shadowing field, obstacle losses, packet-dropping receiver."""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest
from scipy import special, stats

from commnav_swarm.environment import channel_params
from commnav_swarm.model.channel import (
    ChannelModel,
    Grid,
    correlated_shadowing_db,
    delivered,
    sum_of_sinusoids_field,
    sum_of_sinusoids_waves,
    wave_number,
)
from commnav_swarm.scenario import ScenarioError, load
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


# --- sum-of-sinusoids multipath: a Rician field of continuous position and time ---------------------------------

M_WAVES = 32
K_2_4_GHZ = wave_number(2.4e9)
LAMBDA_M = 2 * np.pi / K_2_4_GHZ
FIELDS = 4000  # independent fields (seeds) ...
STARTS = 5  # ... each sampled at 5 points 10 m apart (|J0(k·10 m)|² ≈ 1e-3: as good as independent)
Z = 4.0  # tolerances are Z standard errors of the estimate from these samples: a two-sided 6e-5 chance to fail


@functools.lru_cache(maxsize=4)
def ensemble(a: int, b: int, doppler_hz: float = 0.0) -> np.ndarray:
    """The waves of FIELDS independent fields keyed (seed, a, b) as in production, seeds 0…FIELDS−1: (FIELDS, 6, M)."""
    return np.stack([sum_of_sinusoids_waves(seed, a, b, M_WAVES, 2.4e9, doppler_hz) for seed in range(FIELDS)])


def base_field(k_factor: float, points_m: np.ndarray, t_s: float = 0.0, doppler_hz: float = 0.0) -> np.ndarray:
    """h of every field of the ensemble (a base at the origin) at its STARTS points (FIELDS, STARTS, 2)."""
    waves, origin = ensemble(0, 0, doppler_hz), np.zeros((1, 2))
    columns = [sum_of_sinusoids_field(waves, k_factor, K_2_4_GHZ, origin, points_m[:, s], t_s) for s in range(STARTS)]
    return np.stack(columns, axis=1)


def sample_points(rng: np.random.Generator) -> np.ndarray:
    """For every field, STARTS points 10 m apart along a line, 5–45 m from a base at the origin: (FIELDS, STARTS, 2)."""
    start = rng.uniform(5.0, 10.0, (FIELDS, 1, 2))
    return start + 10.0 * np.arange(STARTS)[None, :, None] * np.array([0.6, 0.8])


def step_away(rng: np.random.Generator, points_m: np.ndarray, d_m: float) -> np.ndarray:
    """Each point moved by d_m in a random direction."""
    angle = rng.uniform(0.0, 2 * np.pi, points_m.shape[:-1])
    return points_m + d_m * np.stack([np.cos(angle), np.sin(angle)], axis=-1)


def fading_depth(k_factor: float) -> float:
    """Var g / (E g)² of M equal-power waves: (2K + 1 − 1/M)/(K + 1)², the Gaussian field's (2K + 1)/(K + 1)² less
    the 1/M of a finite sum."""
    return (2 * k_factor + 1 - 1 / M_WAVES) / (k_factor + 1) ** 2


def k_factor_by_moments(g: np.ndarray) -> float:
    """K from the mean and variance of power samples alone (the moment method), inverting :func:`fading_depth` on
    its decreasing branch K ≥ 1/M (below that, K and 2/M − K give the same depth)."""
    v = g.var() / g.mean() ** 2
    x = (1.0 + np.sqrt(max(1.0 - v * (1.0 + 1.0 / M_WAVES), 0.0))) / v  # x = K + 1
    return float(x - 1.0)


def k_factor_coherent(rotated: np.ndarray) -> float:
    """K as defined, power of the coherent (line-of-sight) part over the scattered power, from complex samples whose
    line-of-sight phase has been removed."""
    coherent = rotated.mean()
    return float(abs(coherent) ** 2 / np.mean(np.abs(rotated - coherent) ** 2))


def batch_se(values: np.ndarray, estimator, batches: int = 20) -> tuple[float, float]:
    """The estimate from all samples and its standard error: the std of the estimates of 20 batches of whole
    fields, over √20."""
    parts = [estimator(b) for b in np.array_split(values, batches)]
    return estimator(values), float(np.std(parts, ddof=1) / np.sqrt(batches))


def mean_within(samples: np.ndarray, expected: float) -> bool:
    """The sample mean lies within Z standard errors of ``expected`` (the samples independent)."""
    return bool(abs(samples.mean() - expected) < Z * samples.std() / np.sqrt(samples.size))


@pytest.mark.parametrize("k_factor", [0.0, 2.0, 10.0])
def test_sum_of_sinusoids_field_has_unit_mean_gain_and_the_rician_k_factor(k_factor: float) -> None:
    """Eq. 9 as a field, over FIELDS·STARTS samples: E[g] = 1; the K-factor measured as coherent over scattered
    power is K; the fading depth Var g/(E g)² is the Rician one, so the moment method on power samples alone
    recovers K too (K ≥ 1/M)."""
    points = sample_points(np.random.default_rng(11))
    h = base_field(k_factor, points)
    g = np.abs(h) ** 2
    assert mean_within(g, 1.0), g.mean()
    rotated = h * np.exp(-1j * K_2_4_GHZ * np.hypot(points[..., 0], points[..., 1]))  # line-of-sight phase removed
    k_hat, se = batch_se(rotated, lambda b: k_factor_coherent(b.ravel()))
    assert abs(k_hat - k_factor) < Z * se + 1e-3, (k_hat, se)  # + the 1/n bias of |mean|² at K = 0
    depth, se = batch_se(g, lambda b: float(b.var() / b.mean() ** 2))
    assert abs(depth - fading_depth(k_factor)) < Z * se, (depth, fading_depth(k_factor), se)
    if k_factor >= 1.0:
        k_hat, se = batch_se(g, lambda b: k_factor_by_moments(b.ravel()))
        assert abs(k_hat - k_factor) < Z * se, (k_hat, se)


@pytest.mark.parametrize("d_over_lambda", [0.1, 0.25, 0.383, 0.5, 1.0])
def test_diffuse_part_decorrelates_as_j0_with_distance(d_over_lambda: float) -> None:
    """K = 0: E[h(q) h*(q + d)] = J0(2πd/λ) (Clarke), and the power gain's autocovariance is (1 − 1/M) J0² exactly
    for M waves of random direction and phase."""
    d_m = d_over_lambda * LAMBDA_M
    rng = np.random.default_rng(12)
    points = sample_points(rng)
    h1, h2 = base_field(0.0, points), base_field(0.0, step_away(rng, points, d_m))
    j0 = special.j0(K_2_4_GHZ * d_m)
    assert mean_within((h1 * np.conj(h2)).real, j0)
    assert mean_within((np.abs(h1) ** 2 - 1.0) * (np.abs(h2) ** 2 - 1.0), (1 - 1 / M_WAVES) * j0**2)


@pytest.mark.parametrize("d_over_lambda", [0.1, 0.25, 0.5])
def test_rician_power_autocovariance_has_its_line_of_sight_term(d_over_lambda: float) -> None:
    """K = 2: Cov(g(q), g(q + d)) = σ⁴ (1 − 1/M) J0²(kd) + 2 s² σ² J0(kd) cos(k Δd_LOS), s² = K/(K+1), σ² = 1/(K+1):
    the line-of-sight phase makes the power pattern depend on the direction to the base."""
    k_factor, d_m = 2.0, d_over_lambda * LAMBDA_M
    rng = np.random.default_rng(12)
    points = sample_points(rng)
    moved = step_away(rng, points, d_m)
    h1, h2 = base_field(k_factor, points), base_field(k_factor, moved)
    d_los = np.hypot(moved[..., 0], moved[..., 1]) - np.hypot(points[..., 0], points[..., 1])
    s2, sigma2 = k_factor / (k_factor + 1), 1 / (k_factor + 1)
    j0 = special.j0(K_2_4_GHZ * d_m)
    theory = sigma2**2 * (1 - 1 / M_WAVES) * j0**2 + 2 * s2 * sigma2 * j0 * np.cos(K_2_4_GHZ * d_los)
    assert mean_within((np.abs(h1) ** 2 - 1.0) * (np.abs(h2) ** 2 - 1.0) - theory, 0.0)


@pytest.mark.parametrize("tau_s", [0.01, 0.03822, 0.05])
def test_moving_scatterers_decorrelate_a_fixed_place_as_j0_in_time(tau_s: float) -> None:
    """f_D = 10 Hz, K = 0: E[h(t) h*(t + τ)] = J0(2π f_D τ) at a fixed place (0.03822 s is the first zero)."""
    points, t0 = sample_points(np.random.default_rng(13)), 37.3
    h1 = base_field(0.0, points, t0, doppler_hz=10.0)
    h2 = base_field(0.0, points, t0 + tau_s, doppler_hz=10.0)
    assert mean_within((h1 * np.conj(h2)).real, special.j0(2 * np.pi * 10.0 * tau_s))


def test_robot_link_field_decorrelates_with_each_end_as_j0_times_j0() -> None:
    """Robot–robot links (both ends move): E[h(a, b) h*(a + Δa, b + Δb)] = J0(k‖Δa‖) J0(k‖Δb‖) (Akki–Haber)."""
    rng = np.random.default_rng(14)
    da, db = 0.15 * LAMBDA_M, 0.3 * LAMBDA_M
    waves = ensemble(1, 2)  # the key of the link between robots 0 and 1
    corr = []
    for _ in range(STARTS):
        a = rng.uniform(-20.0, 20.0, (FIELDS, 2))
        b = a + rng.uniform(5.0, 10.0, (FIELDS, 2))
        h1 = sum_of_sinusoids_field(waves, 0.0, K_2_4_GHZ, a, b, 0.0)
        h2 = sum_of_sinusoids_field(waves, 0.0, K_2_4_GHZ, step_away(rng, a, da), step_away(rng, b, db), 0.0)
        corr.append((h1 * np.conj(h2)).real)
    assert mean_within(np.concatenate(corr), special.j0(K_2_4_GHZ * da) * special.j0(K_2_4_GHZ * db))


def sos_model(**changes) -> ChannelModel:
    return model(multipath="sum_of_sinusoids", rician_k_base=2.0, rician_k_robot=2.0, **changes)


def test_sum_of_sinusoids_base_links_are_a_map_of_the_place_static_in_time_without_doppler() -> None:
    ch = sos_model()
    here = np.array([[3.0, 4.0]])
    first = ch.base_snr_db([0], here, 1)[1][0]
    assert ch.base_snr_db([0], here, 99)[1][0] == first  # f_D = 0: a robot that does not move keeps its fade
    assert ch.base_snr_db([2], here, 5)[1][0] == first  # any robot standing there sees the same channel
    near = ch.base_snr_db([0], here + np.array([[0.02, 0.0]]), 1)[1][0]
    far = ch.base_snr_db([0], here + np.array([[0.5, 0.0]]), 1)[1][0]
    assert near != first and far != first  # a function of continuous position, not of a map cell
    moving = sos_model(doppler_hz=5.0)
    assert moving.base_snr_db([0], here, 1)[1][0] != moving.base_snr_db([0], here, 2)[1][0]


def test_sum_of_sinusoids_values_depend_on_the_key_only() -> None:
    """Bit-identical whatever the batch, the order of queries or the model instance (every process agrees)."""
    one, other = sos_model(doppler_hz=3.0), sos_model(doppler_hz=3.0)
    pts = np.array([[3.0, 4.0], [-10.0, 2.5], [20.0, -7.0], [0.1, 0.2], [5.0, 5.0]])
    batch = one.base_snr_db([0, 1, 2, 3, 4], pts, 17)[1]
    alone = [other.base_snr_db([j], pts[j : j + 1], 17)[1][0] for j in (4, 2, 0, 3, 1)]
    assert np.array_equal(batch, np.array(alone)[[2, 4, 1, 3, 0]])
    pairs = [(0, 1), (1, 0), (2, 3), (3, 1), (0, 2)]
    a, b = pts[[0, 1, 2, 3, 0]], pts[[1, 0, 3, 1, 2]]
    all_at_once = one.robot_snr_db(pairs, a, b, 9)[1]
    for n in reversed(range(len(pairs))):
        assert other.robot_snr_db([pairs[n]], a[n : n + 1], b[n : n + 1], 9)[1][0] == all_at_once[n]
    assert all_at_once[0] == all_at_once[1]  # reciprocal: both directions of a link see one value


def test_sum_of_sinusoids_maps_sample_the_field_at_the_cell_centres() -> None:
    ch = sos_model(knowledge="no_multipath")
    centres = ch.grid.points_m.reshape(-1, 2)[::997]
    true = ch.base_snr_db(list(range(len(centres))), centres, 0)[1]
    rows, cols = ch.grid.cell_index(centres)
    assert np.allclose(ch.true_map_db()[rows, cols], true)
    assert np.array_equal(ch.believed_map_db(), ch.mean_map_db())  # the noisy map: no multipath
    assert np.array_equal(ch.believed_snr_db(centres), ch.mean_map_db()[rows, cols])


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("channel.carrier_hz=0", r"channel\.carrier_hz: expected float > 0\.0"),
        ("channel.doppler_hz=-1.0", r"channel\.doppler_hz: expected float >= 0\.0"),
        ("channel.scatterers=0", r"channel\.scatterers: expected int >= 1"),
        ("channel.scatterers=2.5", r"channel\.scatterers: expected int"),
        ("channel.multipath=jakes", r"'jakes' is not one of .*'sum_of_sinusoids'"),
    ],
)
def test_sum_of_sinusoids_fields_are_validated(override: str, message: str) -> None:
    with pytest.raises(ScenarioError, match=message):
        load("fig4", [override])


def test_the_noisy_map_does_not_know_the_random_shadowing_field() -> None:
    """knowledge = no_multipath plans with path loss and obstacle losses: a base cannot know the log-normal field."""
    from commnav_swarm.environment import channel_params
    from commnav_swarm.model.channel import ChannelModel
    from commnav_swarm.scenario import load

    s = load("fig4", ["channel.shadowing_sigma_db=3.2"])
    model = ChannelModel(channel_params(s), s.seed)
    believed, mean = model.believed_map_db(), model.mean_map_db()
    assert np.abs(mean - believed).max() > 1.0  # the field is there in truth ...
    assert np.allclose(believed, mean - model.shadowing_db)  # ... and absent from the believed map
    without = load("fig4")
    plain = ChannelModel(channel_params(without), without.seed)
    assert np.array_equal(plain.believed_map_db(), plain.mean_map_db())  # σ = 0: nothing to leave out


def test_channel_models_and_receivers_are_registered_by_name() -> None:
    """The scenario accepts every registered name and refuses another; each built-in satisfies its protocol and
    gives finite gains of the right shape."""
    from commnav_swarm.environment import channel_params
    from commnav_swarm.model.channel import (
        MULTIPATH_MODELS,
        RECEIVERS,
        ChannelModel,
        MultipathModel,
        ReceiverModel,
    )
    from commnav_swarm.scenario import ScenarioError, load

    points = np.array([[0.0, 0.0], [3.0, 4.0]])
    for name in MULTIPATH_MODELS:
        s = load("fig4", [f"channel.multipath={name}"])
        model = ChannelModel(channel_params(s), s.seed)
        assert isinstance(model.multipath, MultipathModel)
        mean, snr = model.base_snr_db([0, 1], points, 7)
        _, robot = model.robot_snr_db([(0, 1)], points[:1], points[1:], 7)
        assert snr.shape == mean.shape == (2,) and robot.shape == (1,) and np.isfinite([*snr, *robot]).all()
        assert model.multipath_db.shape == model.mean_map_db().shape
    for name in RECEIVERS:
        s = load("fig4", [f"channel.receiver={name}"])
        assert isinstance(ChannelModel(channel_params(s), s.seed).receiver, ReceiverModel)
    with pytest.raises(ScenarioError, match=r"channel\.receiver: 'nosuch' is not one of 'threshold', 'noise'"):
        load("fig4", ["channel.receiver=nosuch"])


def test_only_the_per_packet_model_draws_base_gains_per_packet() -> None:
    """``per_packet`` is the property a site survey asks of a model, instead of testing its type: a per-packet draw
    is keyed by the link, so two robots at one place differ; a model of position gives them one gain."""
    points = np.array([[3.0, 4.0], [3.0, 4.0]])
    for name in ("none", "static_field", "per_packet", "sum_of_sinusoids"):
        ch = model(multipath=name, rician_k_base=2.0)
        gains = ch.base_snr_db([0, 1], points, 3)[1]
        assert ch.multipath.per_packet == (name == "per_packet") == (gains[0] != gains[1])


# --- channel.nlos_k: the K of links whose line of sight an obstacle blocks ---------------------------------------


def shadowed(**changes) -> ChannelModel:
    """One 6 m obstacle 10 m east of a base at (−10, 0), no shadowing field: a shadow behind it along the x-axis."""
    return model(
        shadowing_sigma_db=0.0,
        obstacle_centers_m=((0.0, 0.0),),
        obstacle_radii_m=(6.0,),
        obstacle_attenuation_db=(9.0,),
        base_m=(-10.0, 0.0),
        **changes,
    )


BEHIND = np.array([[20.0, 0.0]])  # the base's line of sight crosses the obstacle
CLEAR = np.array([[20.0, 30.0]])  # passes 7.1 m from its centre


def per_packet_gains(ch: ChannelModel, point: np.ndarray, steps: int = 4000) -> np.ndarray:
    rows = [ch.base_snr_db([0], point, step) for step in range(steps)]
    return np.array([10 ** ((snr[0] - mean[0]) / 10) for mean, snr in rows])


def test_nlos_k_gives_blocked_base_links_its_rician_statistics_and_leaves_clear_links_alone() -> None:
    """Per-packet draws behind the obstacle follow Eq. 9 with K = nlos_k (0: Rayleigh, exponential power), those in
    line of sight are the very draws of a channel without nlos_k."""
    ch = shadowed(multipath="per_packet", rician_k_base=10.0, nlos_k=0.0)
    plain = shadowed(multipath="per_packet", rician_k_base=10.0)
    blocked = per_packet_gains(ch, BEHIND)
    assert stats.kstest(blocked, stats.expon.cdf).pvalue > 0.01
    assert stats.kstest(per_packet_gains(plain, BEHIND) * 22, stats.ncx2(df=2, nc=20).cdf).pvalue > 0.01
    assert np.array_equal(per_packet_gains(ch, CLEAR, 200), per_packet_gains(plain, CLEAR, 200))


def test_nlos_k_applies_to_robot_links_through_an_obstacle() -> None:
    ch = shadowed(multipath="per_packet", rician_k_robot=10.0, nlos_k=2.0)
    a, b = np.array([[-10.0, 1.0]]), np.array([[10.0, -1.0]])  # through the obstacle
    gains = np.array(
        [10 ** ((lambda m, s: s[0] - m[0])(*ch.robot_snr_db([(0, 1)], a, b, k)) / 10) for k in range(4000)]
    )
    assert stats.kstest(gains * 6, stats.ncx2(df=2, nc=4).cdf).pvalue > 0.01


def test_nlos_k_changes_the_static_field_only_in_the_obstacles_shadow() -> None:
    ch = shadowed(multipath="static_field", rician_k_base=10.0, nlos_k=0.0)
    plain = shadowed(multipath="static_field", rician_k_base=10.0)
    pts = ch.grid.points_m.reshape(-1, 2)
    rel = pts - np.array([-10.0, 0.0])
    # blocked iff the segment from the base passes within 6 m of the obstacle's centre (0, 0)
    t = np.clip((rel @ np.array([10.0, 0.0])) / np.maximum((rel * rel).sum(axis=1), 1e-18), 0.0, 1.0)
    off = np.array([-10.0, 0.0]) + t[:, None] * rel
    in_shadow = (off * off).sum(axis=1) < 36.0
    mine, theirs = ch.multipath_db.ravel(), plain.multipath_db.ravel()
    assert np.array_equal(mine[~in_shadow], theirs[~in_shadow])
    assert in_shadow.sum() > 2000
    assert stats.kstest(10 ** (mine[in_shadow] / 10), stats.expon.cdf).pvalue > 0.01


def test_nlos_k_sets_the_sample_k_factor_of_the_sum_of_sinusoids_field_in_the_shadow() -> None:
    """Behind the obstacle the field's power samples (points spread over metres: independent) give K = nlos_k by the
    moment method; in line of sight the field is the one without nlos_k, value for value."""
    ch = shadowed(multipath="sum_of_sinusoids", rician_k_base=10.0, nlos_k=2.0)
    plain = shadowed(multipath="sum_of_sinusoids", rician_k_base=10.0)
    rng = np.random.default_rng(3)
    behind = np.column_stack([rng.uniform(15.0, 45.0, 20000), rng.uniform(-2.0, 2.0, 20000)])
    g = 10 ** ((ch.base_snr_db(list(range(len(behind))), behind, 0)[1] - ch.base_mean_snr_db(behind)) / 10)
    k_hat, se = batch_se(g, k_factor_by_moments)
    assert abs(k_hat - 2.0) < Z * se, (k_hat, se)
    clear = np.column_stack([rng.uniform(-45.0, -20.0, 500), rng.uniform(-20.0, 20.0, 500)])  # away from it
    robots = list(range(len(clear)))
    assert np.array_equal(ch.base_snr_db(robots, clear, 3)[1], plain.base_snr_db(robots, clear, 3)[1])
