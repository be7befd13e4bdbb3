"""The in-process simulator: the paper's outcomes, safety over many seeds, determinism."""

from __future__ import annotations

import numpy as np
import pytest

from commnav_swarm import sim
from commnav_swarm.history import BASE_CODE, summary
from commnav_swarm.presets import PAPER_PRESETS, SWARM_PRESETS
from commnav_swarm.summary import Summary
from tests.conftest import prepared


def run(source: str, *overrides: str) -> Summary:
    scn, env = prepared(source, *overrides)
    return summary(sim.run(scn, env))


def test_fig3_robots_converge_to_the_sweet_spot_without_collision() -> None:
    s = run("fig3")
    r_s = s.sweet_spot_radius_m
    assert max(s.final.sweet_spot_error_m) < 0.05 * r_s
    assert s.min_clearance_m > 0
    assert s.connected_fraction == [1.0] * 4  # perfect map, no multipath: never disconnected
    assert s.rmse_m < 0.5


def test_fig7_decentralized_robots_converge_too() -> None:
    s = run("fig7")
    assert max(s.final.sweet_spot_error_m) < 0.1 * s.sweet_spot_radius_m
    assert s.min_clearance_m > 0


def test_same_seed_same_history_different_seed_different_history() -> None:
    a, b, c = run("fig8", "steps=80"), run("fig8", "steps=80"), run("fig8", "steps=80", "seed=2")
    assert a.history_sha256 == b.history_sha256
    assert a.history_sha256 != c.history_sha256


def test_history_records_every_link_and_the_connected_sets() -> None:
    scn, env = prepared("fig8", "steps=40")
    h = sim.run(scn, env)
    n = len(scn.robots)
    # per step: n uplinks (info) and n(n−1) robot–robot beacons, all decided by the channel
    assert h.links["step"].size == 40 * (n + n * (n - 1))
    assert np.array_equal(h.connected, h.uplink_delivered())
    beacons = h.links["kind"] == 3
    delivered_pairs = {
        (int(k), int(d), int(s_))
        for k, s_, d, ok in zip(
            h.links["step"][beacons],
            h.links["src"][beacons],
            h.links["dst"][beacons],
            h.links["delivered"][beacons],
            strict=True,
        )
        if ok
    }
    for k, j, i in zip(*np.nonzero(h.neighbours), strict=True):
        assert (int(k), int(j), int(i)) in delivered_pairs  # N_j[k] are exactly the robots j heard at step k
    assert len(delivered_pairs) == int(h.neighbours.sum())


@pytest.mark.parametrize("preset", ["fig4", "fig8"])
def test_no_collision_and_no_nan_over_a_few_seeds(preset: str) -> None:
    """The fast representative of the 200-seed test below (with drops and random search)."""
    for seed in range(8):
        s = summary(sim.run(*prepared(preset, f"seed={seed}", "steps=60")))
        assert s.min_clearance_m > 0 and all(p[0] is not None for p in s.final.positions_m), seed


@pytest.mark.slow
@pytest.mark.parametrize("preset", PAPER_PRESETS)
def test_no_collision_and_no_nan_over_200_seeds(preset: str) -> None:
    for seed in range(200):
        scn, env = prepared(preset, f"seed={seed}", "steps=100")
        h = sim.run(scn, env)
        s = summary(h)
        assert s.min_clearance_m > 0, f"{preset} seed {seed}"
        assert np.isfinite(h.positions_m).all() and np.isfinite(h.estimate_m).all(), f"{preset} seed {seed}"


@pytest.mark.slow
def test_noisy_map_connectivity_rises_with_k_factor() -> None:
    """Fig. 6: with the map that cannot see multipath, the connected fraction averaged over 20 runs rises with K."""
    ks = (0.0, 2.0, 16.0)
    means = []
    for k in ks:
        fractions = [
            np.mean(run("fig4", f"channel.rician_k={k}", f"seed={seed}", "steps=200").connected_fraction)
            for seed in range(20)
        ]
        means.append(float(np.mean(fractions)))
    assert means[0] < means[1] < means[2], means


@pytest.mark.slow
@pytest.mark.parametrize("preset", SWARM_PRESETS)
def test_swarm_presets_converge(preset: str) -> None:
    """64 and 128 robots reach the sweet-spot ring and stay there, every robot connected, no collision."""
    scn, env = prepared(preset)
    s = summary(sim.run(scn, env))
    assert s.convergence_step is not None and s.convergence_step < 0.8 * scn.steps
    assert s.min_clearance_m > 0 and min(s.connected_fraction) == 1.0


def _independent_mean_snr_db(s, shadowing_db: np.ndarray, axis_m: np.ndarray, points_m: np.ndarray) -> np.ndarray:
    """Eq. 10 written out again from the scenario: γ0 − 10 n_p log10(max(d, d0)) − Σ A_o [the segment base→q crosses
    obstacle o] + the shadowing field interpolated bilinearly between its cell centres."""
    from scipy.interpolate import RegularGridInterpolator

    c = s.channel
    base = np.asarray(s.base.position_m, dtype=float)
    d = np.linalg.norm(points_m - base, axis=1)
    snr = c.gamma0_db - 10.0 * c.path_loss_exponent * np.log10(np.maximum(d, c.reference_distance_m))
    for o in s.obstacles:
        seg = points_m - base
        t = np.clip(((np.asarray(o.center_m) - base) @ seg.T) / np.maximum((seg * seg).sum(axis=1), 1e-18), 0, 1)
        closest = base + t[:, None] * seg
        snr -= np.where(np.linalg.norm(closest - np.asarray(o.center_m), axis=1) < o.radius_m, o.attenuation_db, 0.0)
    field = RegularGridInterpolator((axis_m, axis_m), shadowing_db)  # indexed [y, x]
    return snr + field(np.clip(points_m[:, ::-1], axis_m[0], axis_m[-1]))


def test_uplink_margin_matches_an_independent_computation_from_the_map_and_the_positions() -> None:
    scn, env = prepared("fig4", "steps=60", "channel.shadowing_sigma_db=3.2")
    h = sim.run(scn, env)
    margin = summary(h).uplink_margin_db
    K = h.steps
    threshold = scn.channel.base_threshold_db
    for j in range(h.robots):
        q = h.positions_m[K // 2 : K, j]  # where robot j sent its uplinks of the second half from
        mine = _independent_mean_snr_db(scn, env.channel.shadowing_db, env.channel.grid.axis_m, q) - threshold
        assert margin.median[j] == pytest.approx(np.median(mine), abs=1e-9)
        assert margin.p5[j] == pytest.approx(np.percentile(mine, 5), abs=1e-9)
        # and the channel's own record of the uplinks' mean SNR, decision by decision, agrees
        lk = h.links
        up = (lk["src"] == j) & (lk["dst"] == BASE_CODE) & (lk["step"] >= K // 2)
        assert np.median(lk["mean_snr_db"][up]) - threshold == pytest.approx(margin.median[j], abs=1e-9)
    assert np.ptp(margin.median) > 0.0  # the robots really stand at different margins


@pytest.mark.parametrize("preset", ["fig3", "fig4", "fig8"])
def test_nlos_k_equal_to_the_line_of_sight_k_reproduces_the_default_history(preset: str) -> None:
    """Setting channel.nlos_k to the links' own K takes the per-link path of the model yet must give the default
    run bit for bit."""
    default = run(preset, "steps=80")
    k = prepared(preset)[0].channel.rician_k_base
    same_k = run(preset, "steps=80", f"channel.nlos_k={k}", f"channel.rician_k={k}")
    assert same_k.history_sha256 == default.history_sha256


# a (nearly transparent) obstacle between the base (−16, −12) and where robot 0 settles on the ring
SHADOWING_RING = ("steps=120", "obstacles[0].center_m=[-12.5,-6.5]", "obstacles[0].attenuation_db=0.5")


@pytest.mark.parametrize("preset", ["fig4", "fig8"])
def test_nlos_k_changes_a_run_whose_links_cross_an_obstacle(preset: str) -> None:
    default = run(preset, *SHADOWING_RING)
    assert run(preset, *SHADOWING_RING, "channel.nlos_k=0").history_sha256 != default.history_sha256


def test_nlos_k_changes_nothing_without_multipath() -> None:
    assert run("fig3", *SHADOWING_RING, "channel.nlos_k=0") == run("fig3", *SHADOWING_RING)


def test_a_robot_senses_the_next_step_right_after_acting_and_never_after_the_last(tmp_path) -> None:
    """The simulator runs the phase table's schedule: each robot's outbox of step k+1 is published right after its
    report of step k and before tick k+1 (the tick of step k carried the target it senses), step 0's on tick 0,
    and none after the last step."""
    from mcap.reader import make_reader

    from commnav_swarm.protocol.messages import Outbox, RobotReport, Tick, decode

    scn, env = prepared("fig7", "steps=12")  # decentralized: outboxes hold the local estimate and a beacon
    sim.run(scn, env, record=tmp_path / "run.mcap")
    order: list[tuple[str, int, str]] = []  # (what, step, robot or "") in the order the messages were written
    ticks: dict[int, Tick] = {}
    with open(tmp_path / "run.mcap", "rb") as f:
        for _schema, channel, msg in make_reader(f).iter_messages(log_time_order=False):
            family = channel.topic.split("/")[1]
            if family == "tick":
                tick = decode(msg.data, Tick)
                ticks[tick.step] = tick
                order.append(("tick", tick.step, ""))
            elif family == "tx" and channel.topic != "/tx/base":
                order.append(("tx", decode(msg.data, Outbox).step, channel.topic.split("/")[2]))
            elif family == "report":
                order.append(("report", decode(msg.data, RobotReport).step, channel.topic.split("/")[2]))
    robots = [str(j) for j in range(len(scn.robots))]
    assert sorted(ticks) == list(range(12))
    assert all(ticks[k].next_target_m == ticks[k + 1].target_m for k in range(11))  # x[k+1], sent a step early
    for j in robots:
        mine = [(what, k) for what, k, who in order if who in ("", j)]
        assert mine[:2] == [("tick", 0), ("tx", 0)]  # the prologue: step 0's sense on tick 0
        for k in range(11):
            at = mine.index(("report", k))
            assert mine[at + 1 : at + 3] == [("tx", k + 1), ("tick", k + 1)], (j, k)
        assert ("tx", 12) not in mine and mine[-1] == ("report", 11)
