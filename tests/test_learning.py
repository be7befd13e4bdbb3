"""Learned SNR maps (channel.knowledge = "learned"): the fit, the prediction, the base's learning, the robots' maps."""

from __future__ import annotations

import dataclasses

import msgspec
import numpy as np
import pytest
from scipy.stats import truncnorm

from commnav_swarm import scenario, sim
from commnav_swarm.belief import MapLearner, holds, learned_belief
from commnav_swarm.environment import Environment, channel_params
from commnav_swarm.history import summary
from commnav_swarm.model import learning
from commnav_swarm.model.channel import ChannelModel
from commnav_swarm.protocol.keys import BASE, robot_node
from commnav_swarm.protocol.messages import Tick
from commnav_swarm.protocol.packets import KINDS, Packet
from commnav_swarm.roles import base, channel, robot
from tests.integration.swarm import commnav
from tests.test_usage_errors import one_line_error


def learned(preset: str, *overrides: str) -> tuple[scenario.Scenario, Environment]:
    s = scenario.load(preset, ["channel.knowledge=learned", *overrides])
    return s, Environment.build(s)


def test_the_path_loss_fit_recovers_gamma0_and_the_exponent() -> None:
    """Data drawn with known γ0, n_p and obstacle losses plus 4 dB of noise: the fit is within 5 % of each."""
    s = scenario.load("fig3")
    params = dataclasses.replace(channel_params(s), gamma0_db=66.0, path_loss_exponent=3.2)
    rng = np.random.default_rng(7)
    points = learning.survey_points_m(params, 600, seed=3)
    losses = np.array([3.0, 3.0, 15.0, 15.0, 15.0])
    true = 66.0 - 3.2 * learning.log_distance(params, points) - learning.shadow_indicators(params, points) @ losses
    fit = learning.fit_path_loss(params, points, true + rng.normal(0.0, 4.0, len(points)))
    assert abs(fit.gamma0_db - 66.0) < 0.05 * 66.0
    assert abs(fit.path_loss_exponent - 3.2) < 0.05 * 3.2
    walls = np.array(fit.attenuation_db)[2:]
    assert np.all(np.abs(walls - 15.0) < 0.2 * 15.0)  # the deep shadows, where enough samples fall


def test_the_learned_map_error_falls_as_samples_are_added() -> None:
    s = scenario.load("fig4")
    ch = ChannelModel(channel_params(s), s.seed)
    pts = ch.grid.points_m
    inside = np.hypot(pts[..., 0], pts[..., 1]) < s.workspace.radius_m
    errors = []
    for n in (25, 200, 1600):
        bank = learning.SampleBank(ch.grid)
        points = learning.survey_points_m(ch.params, n, s.seed)
        bank.add(points, learning.survey_snr_db(ch, points, s.seed))
        mean, _ = learning.learn(ch.params, bank, 1024).maps_db
        errors.append(float(np.sqrt(np.mean((mean - ch.true_map_db())[inside] ** 2))))
    assert errors[0] > errors[1] > errors[2], errors


def test_kriging_interpolates_a_noise_free_field_and_is_unsure_far_from_data() -> None:
    s = scenario.load("fig3")
    params = channel_params(s)
    points = np.array([[0.0, 0.0], [3.0, 0.0], [0.0, 3.0], [20.0, 20.0]])
    resid = np.array([4.0, 2.0, -1.0, 3.0])
    model = learning.LearnedMap(
        params, learning.PathLossFit(70.0, 3.0, (0.0,) * 5), learning.Covariance(9.0, 3.0, 0.0), points, resid,
        np.ones(4),
    )  # fmt: skip
    mean, sd = model.predict(np.vstack([points, [[-40.0, 0.0]]]))
    trend = learning.trend_db(model.fit, params, points)
    np.testing.assert_allclose(mean[:4], trend + resid, atol=1e-3)
    assert np.all(sd[:4] < 0.01) and sd[4] == pytest.approx(3.0, rel=1e-3)


def test_a_lost_packet_enters_as_the_truncated_normal_mean() -> None:
    mean, sd, threshold = np.array([15.0, 9.0]), np.array([4.0, 2.0]), 10.0
    expected = [truncnorm.mean(-np.inf, (threshold - m) / s, loc=m, scale=s) for m, s in zip(mean, sd, strict=True)]
    got = learning.censored_mean_db(mean, sd, threshold)
    np.testing.assert_allclose(got, expected, rtol=1e-9)
    assert np.all(got < threshold)


def test_learned_runs_are_deterministic_and_the_map_improves(tmp_path) -> None:
    s, env = learned("fig4", "steps=120", "channel.learning.update_every=30")
    first = sim.run(s, env)
    again = sim.run(s, Environment.build(s))
    assert summary(first).history_sha256 == summary(again).history_sha256
    assert [m.version for m in first.maps] == [0, 1, 2, 3]
    assert [m.step for m in first.maps] == [0, 30, 60, 90]
    assert first.maps[-1].samples_seen > first.maps[0].samples_seen  # it learned from the uplinks
    kinds = first.links["kind"]
    assert (kinds == KINDS.index("map")).sum() == 3 * len(s.robots)  # every refit went to every robot
    out = summary(first)
    assert out.map_rmse_db != out.map_rmse_db_start


def test_no_robot_is_ever_outside_the_disc_it_plans_with() -> None:
    """Every map the base published holds every robot where it stood at that step (the disc never shrinks past
    a robot), and the robots' safety shield never had to act."""
    s, env = learned("fig4", "steps=150", "channel.learning.update_every=10")
    h = sim.run(s, env)
    for m in h.maps:
        disc = learned_belief(env.knowledge, m).disc
        for j in range(h.robots):
            assert holds(disc, tuple(h.positions_m[m.step + 1, j]), env.robot_radii[j]), (m.version, j)
    assert summary(h).min_clearance_m > 0


def test_a_disc_that_would_leave_a_robot_outside_is_not_adopted() -> None:
    s, env = learned("fig4")
    learner = MapLearner.start(env.knowledge)
    before = learner.belief.disc
    starts = dict(enumerate(r.position_m for r in s.robots))
    outside = dataclasses.replace(learner, known_m={**starts, 0: (45.0, 5.0)})  # behind the east wall: no disc holds it
    refitted, msg = outside.refit(s.channel.learning.update_every)
    assert msg is not None and msg.version == 1
    assert learned_belief(env.knowledge, msg).disc == before  # kept until every robot is inside a new one
    back = dataclasses.replace(refitted, known_m=starts)
    _, again = back.refit(2 * s.channel.learning.update_every)
    assert again is not None and again.version == 2
    assert holds(learned_belief(env.knowledge, again).disc, s.robots[0].position_m, 2.0)


def _tick(s: scenario.Scenario, k: int) -> Tick:
    return Tick(step=k, sender="world", t_s=0.0, target_m=s.target.position_m, robots=tuple(range(len(s.robots))),
                positions_m=tuple(r.position_m for r in s.robots))  # fmt: skip


def test_a_robot_plans_with_the_latest_map_it_received_and_keeps_its_own_when_one_is_lost() -> None:
    s, env = learned("fig8")
    _, msg = MapLearner.start(env.knowledge).refit(s.channel.learning.update_every)
    assert msg is not None
    state = robot.start(env.geometry, env.sensing, 1)
    tick = _tick(s, msg.step)
    state, _ = robot.sense(state, tick, env.sensing, env.geometry)
    records = (env.control, env.geometry, env.knowledge)
    copy = msgspec.structs.replace(msg, robot=1)
    got, _ = robot.act(state, tick, [Packet(BASE, robot_node(1), copy, 12.0)], *records)
    assert got.belief is not None and got.belief.version == 1
    lost, _ = robot.act(state, tick, [], *records)  # the proxy dropped it: the map of the start stays
    assert lost.belief is None
    elsewhere = msgspec.structs.replace(copy, disc_center_m=(40.0, 40.0), disc_radius_m=5.0, version=2)
    kept, _ = robot.act(got, tick, [Packet(BASE, robot_node(1), elsewhere, 12.0)], *records)
    assert kept.belief is got.belief  # its disc does not hold the robot: not adopted
    other = msgspec.structs.replace(msg, robot=2)
    ignored, _ = robot.act(state, tick, [Packet(BASE, robot_node(1), other, 12.0)], *records)
    assert ignored.belief is None  # a copy for another robot is not this robot's map


def test_map_packets_go_through_the_proxy_and_can_be_dropped() -> None:
    s, env = learned("fig8")
    b = base.start(env.sensing, env.knowledge, env.geometry)
    k = s.channel.learning.update_every
    tick = Tick(step=k, sender="world", t_s=0.0, target_m=s.target.position_m, robots=(0, 1, 2, 3),
                positions_m=((-26.0, -3.0), (-19.0, -3.0), (-26.0, 4.0), (45.0, 5.0)))  # fmt: skip
    b, _, downlink = base.step(b, k, [], env.sensing, env.channel, env.control, env.knowledge)
    assert b.published is not None and b.published.version == 1
    assert sorted(p.dst for p in downlink) == [robot_node(j) for j in range(4)]
    routed = channel.route_down([_outbox(k, downlink)], tick, env.channel, {})
    decisions = {d.dst: d for d in routed.decisions.decisions}
    assert {d.kind for d in decisions.values()} == {"map"}
    assert not decisions["3"].delivered and routed.inboxes["3"].packets == ()  # far behind a wall: lost
    assert decisions["0"].delivered and routed.inboxes["0"].packets[0].snr_db == decisions["0"].snr_db


def _outbox(k: int, packets: list[Packet]):
    from commnav_swarm.protocol.packets import outbox

    return outbox(k, BASE, "fuse", packets)


@pytest.mark.parametrize(
    ("setting", "mentions"),
    [
        ("channel.learning.prior_samples=3", ("channel.learning.prior_samples", ">= 10")),
        ("channel.learning.update_every=0", ("channel.learning.update_every",)),
        ("channel.learning.confidence=-1", ("channel.learning.confidence",)),
        ("channel.learning.max_samples=100000", ("channel.learning.max_samples",)),
        ("channel.learning.surveys=3", ("channel.learning.surveys", "not a scenario field")),
        ("channel.knowledge=guessed", ("channel.knowledge", "learned")),
    ],
)
def test_bad_learning_config_is_one_line(setting: str, mentions: tuple[str, ...]) -> None:
    proc = commnav("sim", "--steps", "2", "--set", "channel.knowledge=learned", "--set", setting)
    one_line_error(proc, mentions=mentions)
