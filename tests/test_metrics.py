"""The run metrics, defined once (commnav_swarm.metrics): small cases whose values follow from the definitions."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from commnav_swarm import metrics, scenario, sim
from commnav_swarm.environment import Environment
from commnav_swarm.history import HistoryBuilder, summary
from commnav_swarm.launch.supervisor import lateness_warning
from commnav_swarm.model.channel import rician_gain
from commnav_swarm.protocol.events import EventKind
from commnav_swarm.protocol.messages import (
    Estimate,
    Inbox,
    LinkBatch,
    LinkDecision,
    NodeEvent,
    Outbox,
    RobotReport,
    Tick,
)
from commnav_swarm.runs import prepare
from commnav_swarm.summary import Packets, Summary, Uplinks

COV = ((1.0, 0.0), (0.0, 1.0))


def world_tick(k: int, positions_m: tuple[tuple[float, float], ...], wall_time_s: float | None = None) -> Tick:
    """The world's tick of step ``k`` of a fig3 run (dt 0.25 s, the target at (2, 0)), robots 0…n−1 at
    ``positions_m``."""
    return Tick(step=k, sender="world", t_s=k * 0.25, target_m=(2.0, 0.0), robots=tuple(range(len(positions_m))),
                positions_m=positions_m, wall_time_s=wall_time_s, period_s=0.25)  # fmt: skip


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


def test_a_step_without_a_live_robot_is_not_converged() -> None:
    on_ring = np.array([[0.1, np.nan], [0.2, np.nan]])
    assert metrics.convergence_step(on_ring, 10.0) == 0  # the robot that is known stayed on the ring
    lost = np.vstack([on_ring, [[np.nan, np.nan]]])  # then every robot was lost
    assert metrics.convergence_step(lost, 10.0) is None
    assert metrics.convergence_step(np.full((3, 2), np.nan), 10.0) is None


def _swarm_lost_at_step(lost_at: int | None, steps: int = 3) -> Summary:
    """A run of robot 0 standing on the sweet-spot ring (r_s = 10 m around the target at (2, 0)), fed to the
    recorder's HistoryBuilder; from step ``lost_at`` on the world's roster is empty: the swarm was lost."""
    env = Environment.build(scenario.load("fig3", [f"steps={steps}"]))
    builder = HistoryBuilder(env)
    for k in range(steps):
        roster = (0,) if lost_at is None or k < lost_at else ()
        builder.observe("", world_tick(k, ((12.0, 0.0),) * len(roster)))
        if roster:
            report = RobotReport(step=k, sender="0", robot=0, position_m=(12.0, 0.0), controlled=True, neighbours=())
            builder.observe("", report)
    return summary(builder.finish())


def test_convergence_step_is_null_for_a_lost_swarm() -> None:
    assert _swarm_lost_at_step(None).convergence_step == 0  # on the ring from the first step to the end
    lost = _swarm_lost_at_step(2)
    assert lost.steps == 3 and lost.convergence_step is None  # was 0: "converged at step 0"


def test_connected_fraction_counts_steps_after_a_loss_as_not_connected() -> None:
    connected = np.array([[True, True], [True, False], [False, False], [False, False]])
    alive = np.array([[True, True], [True, True], [True, False], [True, False]])
    whole, alive_only = metrics.connected_fractions(connected, alive)
    assert whole.tolist() == [0.5, 0.25] and alive_only.tolist() == [0.5, 0.5]


def test_body_clearance_ignores_the_safe_disc_and_the_disc_margin_is_its_own_field() -> None:
    # Two robots of radius 0.5 m at x = 9 and x = -5, a disc of radius 10 m about the origin, a 50 m workspace.
    q = np.array([[[9.0, 0.0], [-5.0, 0.0]]])
    radii = np.array([0.5, 0.5])
    body = metrics.min_clearance_m(q, radii, np.zeros((0, 2)), np.zeros(0), 50.0)
    assert body == pytest.approx(14.0 - 1.0)  # the robots' gap (14 m apart) is closer than the workspace (40.5 m)
    assert metrics.min_disc_margin_m(q, radii, (0.0, 0.0), 10.0) == pytest.approx(10.0 - 9.0 - 0.5)


def test_a_robot_outside_the_disc_has_a_negative_disc_margin_and_a_positive_body_clearance() -> None:
    # The robot ignores the disc (radius 5 m) and stands 20 m out, 0.1 m from an obstacle's edge: no collision.
    q = np.array([[[0.0, 0.0]], [[20.0, 0.0]]])
    radii = np.array([0.4])
    body = metrics.min_clearance_m(q, radii, np.array([[22.0, 0.0]]), np.array([1.5]), 50.0)
    assert body == pytest.approx(2.0 - 1.5 - 0.4)
    assert metrics.min_disc_margin_m(q, radii, (0.0, 0.0), 5.0) == pytest.approx(5.0 - 20.0 - 0.4)


def test_body_clearance_counts_the_workspace_boundary_and_overlap_is_negative() -> None:
    near_edge = np.array([[[0.0, 49.0], [10.0, 0.0]]])
    assert metrics.min_clearance_m(near_edge, np.array([0.5, 0.5]), [], [], 50.0) == pytest.approx(0.5)
    overlapping = np.array([[[0.0, 0.0], [0.6, 0.0]]])
    assert metrics.min_clearance_m(overlapping, np.array([0.5, 0.5]), [], [], 50.0) == pytest.approx(-0.4)


def test_clearances_are_none_without_a_known_position() -> None:
    unknown = np.full((1, 2, 2), np.nan)
    assert metrics.min_clearance_m(unknown, np.ones(2), [], [], 50.0) is None
    assert metrics.min_disc_margin_m(unknown, np.ones(2), (0, 0), 10.0) is None


def test_uplink_margin_is_over_the_second_half_and_the_live_steps() -> None:
    # 4 steps, 2 robots, γ_t = 10 dB: the first half (k = 0, 1) is ignored; robot 1 is not alive at the end.
    snr = np.array([[0.0, 0.0], [0.0, 0.0], [30.0, 16.0], [20.0, np.nan]])
    m = metrics.uplink_margin_db(snr, 10.0)
    assert m["median"] == pytest.approx([15.0, 6.0])
    assert m["p5"] == pytest.approx([10.0 + 0.05 * 10.0, 6.0])  # linear interpolation between 10 and 20 dB
    assert metrics.uplink_margin_db(np.full((2, 1), np.nan), 10.0) == {"median": [None], "p5": [None]}


def _realtime_history(late_events: list[NodeEvent], wall_time_s: float | None) -> Summary:
    """A two-step run of one robot, fed to the recorder's HistoryBuilder: each step a tick, the robot's outbox, its
    inbox and its report (four envelopes per step counting the base's outbox), then ``late_events``."""
    env = Environment.build(scenario.load("fig3", ["steps=2"]))
    builder = HistoryBuilder(env)
    for k in range(2):
        builder.observe("", world_tick(k, ((-26.0, -3.0),), wall_time_s))
        builder.observe("", Outbox(step=k, sender="0", phase="sense"))
        builder.observe("", Outbox(step=k, sender="base", phase="fuse"))
        builder.observe("", Inbox(step=k, sender="channel", phase="route_down"))
        builder.observe(
            "", RobotReport(step=k, sender="0", robot=0, position_m=(-26.0, -3.0), controlled=True, neighbours=())
        )
    for e in late_events:
        builder.observe("", e)
    return summary(builder.finish())


def test_a_robot_that_sent_no_uplink_in_time_is_counted_and_named(capsys: pytest.CaptureFixture[str]) -> None:
    """Real time: robot 1's outboxes of steps 1 and 2 missed their deadline, so the proxy decided on no uplink of
    it there: neither delivered nor dropped, yet not connected — counted per robot, and named in the summary."""
    from commnav_cli.app import print_summary

    env = Environment.build(scenario.load("fig3", ["steps=3"]))
    builder = HistoryBuilder(env)
    for k in range(3):
        positions = ((-26.0, -3.0), (-20.0, 5.0))
        builder.observe("", world_tick(k, positions, 1.0e9 + k))
        senders = ("0", "1") if k == 0 else ("0",)
        decisions = tuple(
            LinkDecision(
                step=k,
                sender="channel",
                src=j,
                dst="base",
                kind="meas",
                mean_snr_db=30.0,
                snr_db=30.0,
                threshold_db=10.0,
                delivered=True,
            )
            for j in senders
        )
        builder.observe("", LinkBatch(step=k, sender="channel", phase="realtime", decisions=decisions))
        fused = tuple(int(j) for j in senders)  # N_b[k]: the base fused what reached it
        builder.observe("", Estimate(step=k, sender="base", estimate_m=(2.0, 0.0), covariance_m2=COV, connected=fused))
        for j, p in enumerate(positions):
            builder.observe(
                "", RobotReport(step=k, sender=str(j), robot=j, position_m=p, controlled=True, neighbours=())
            )
    s = summary(builder.finish())
    assert s.missed_uplinks == [0, 2, 0, 0]
    assert s.packets == Packets(sent=4, delivered=4)  # the missed ones are no packets at all
    assert s.connected_fraction[:2] == pytest.approx([1.0, 1 / 3])
    print_summary(s)
    printed = capsys.readouterr().out
    assert "missed uplinks (not sent in time) · robot 1: 2 steps" in printed
    assert s.uplinks == Uplinks(due=6, delivered=4, dropped=0, missed=2, missed_fraction=pytest.approx(2 / 6))
    assert "uplinks · 6 due · 4 delivered · 0 dropped by the channel · 2 missed (a node was late)" in printed
    warning = lateness_warning(s, 4.0)
    assert warning is not None and "cannot keep 4 robots at 4 Hz; lower --rate or use --clock lockstep" in warning
    lockstep = summary(sim.run(*prepare("fig3", ["steps=10"])))
    assert lockstep.missed_uplinks == [0, 0, 0, 0]
    assert lockstep.uplinks.missed == 0 and lockstep.late_envelopes is None
    assert lateness_warning(lockstep, 4.0) is None  # lockstep keeps no deadlines, so it is never late


def test_uplink_fates_separate_the_channels_drops_from_the_uplinks_never_sent() -> None:
    """3 steps × 3 robots: robot 2 leaves the roster after step 0 (a decision for it then owes nothing); robot 1
    sent nothing at step 1 (a late node) and the channel dropped robot 0's uplink at step 2."""
    alive = np.array([[1, 1, 1], [1, 1, 0], [1, 1, 0]], dtype=bool)
    sent = np.array([[1, 1, 1], [1, 0, 1], [1, 1, 0]], dtype=bool)
    delivered = np.array([[1, 1, 1], [1, 0, 1], [0, 1, 0]], dtype=bool)
    fates = metrics.uplink_fates(alive, sent, delivered)
    assert fates == {"due": 7, "delivered": 5, "dropped": 1, "missed": 1, "missed_fraction": pytest.approx(1 / 7)}
    assert fates["missed"] == metrics.missed_uplinks(alive, sent).sum()
    none_due = metrics.uplink_fates(np.zeros((2, 2), bool), np.ones((2, 2), bool), np.ones((2, 2), bool))
    assert none_due == {"due": 0, "delivered": 0, "dropped": 0, "missed": 0, "missed_fraction": None}


def test_emulator_lateness_counts_the_uplinks_never_sent_beside_the_late_envelopes() -> None:
    """The issue's measurement: 0.6 % of the envelopes late, yet 17.5 % of the uplinks never sent — the lateness is
    the larger; above 1 % ``commnav up`` warns. Lockstep (no late fraction) has none."""
    assert metrics.emulator_lateness(0.006, 0.175) == pytest.approx(0.175)
    assert metrics.emulator_lateness(0.03, 0.0) == pytest.approx(0.03)
    assert metrics.emulator_lateness(0.0, None) == 0.0
    assert metrics.emulator_lateness(None, 0.5) is None
    assert metrics.emulator_lateness(0.006, 0.009) <= metrics.LATE_WARNING_SHARE


def test_late_fraction_counts_late_envelopes_of_a_realtime_run() -> None:
    late = NodeEvent(
        step=1, sender="0", event=EventKind.LATE, node="0", detail=json.dumps({"step": 1, "lateness_s": [0.01, 0.02]})
    )
    timing = NodeEvent(
        step=1,
        sender="world",
        event=EventKind.TIMING,
        node="world",
        detail=json.dumps(
            {"step": 1, "reports_on_time": 0, "reports_missing": 1, "late_reports_s": [0.3], "tick_lag_s": 0.0}
        ),
    )
    lockstep_text = NodeEvent(step=1, sender="channel", event=EventKind.LATE, node="channel", detail="outbox dropped")
    realtime = _realtime_history([late, timing, lockstep_text], 1.0e9)
    assert realtime.late_fraction == pytest.approx(3 / 8) and realtime.late_envelopes == 3
    assert _realtime_history([], 1.0e9).late_fraction == 0.0
    lockstep = _realtime_history([late], None)
    assert lockstep.late_fraction is None and lockstep.late_envelopes is None  # lockstep: no deadlines


@pytest.mark.parametrize("k_factor", [0.0, 2.0, 8.0])
def test_still_robot_loss_is_the_rician_cdf_at_the_margin(k_factor: float) -> None:
    from scipy.stats import rice

    margin_db = np.array([-3.0, 0.0, 3.0, 6.5, 10.0, 13.0, 20.0])
    loss = metrics.still_robot_loss_probability(margin_db, k_factor)
    threshold_gain = 10.0 ** (-margin_db / 10.0)
    # scipy's Rice amplitude with b = √(2K) and unit per-axis variance is |h|·√(2(K+1)) for a unit-mean gain
    amplitude = np.sqrt(2.0 * (k_factor + 1.0) * threshold_gain)
    assert loss == pytest.approx(rice.cdf(amplitude, np.sqrt(2.0 * k_factor)), rel=1e-9, abs=1e-15)
    if k_factor == 0.0:
        assert loss == pytest.approx(1.0 - np.exp(-threshold_gain), rel=1e-12)  # Rayleigh
    # and the channel's own sampler of Eq. 9 loses that share of packets
    rng = np.random.default_rng(7)
    gains = rician_gain(k_factor, rng.standard_normal(200_000), rng.standard_normal(200_000))
    sampled = (gains[None, :] <= threshold_gain[:, None]).mean(axis=1)
    assert sampled == pytest.approx(loss, abs=0.004)


def test_the_readmes_margin_table_follows_from_the_loss_formula() -> None:
    from scipy.optimize import brentq

    text = (Path(__file__).resolve().parents[1] / "README.md").read_text(encoding="utf-8")
    section = text[text.index("### Link margin") :]
    header = next(line for line in section.splitlines() if line.startswith("| loss |"))
    k_factors = [0.0 if "Rayleigh" in cell else float(cell.split("=")[1]) for cell in header.split("|")[2:-1]]
    rows = re.findall(r"^\| (\d+) % \|(.*)\|$", section, flags=re.MULTILINE)
    assert len(rows) >= 3 and k_factors == [0.0, 2.0, 8.0]
    for percent, cells in rows:
        for k_factor, cell in zip(k_factors, cells.split("|"), strict=True):
            loss = int(percent) / 100
            needed = brentq(lambda m, k=k_factor, p=loss: metrics.still_robot_loss_probability(m, k) - p, -30, 60)
            assert float(cell.strip().removesuffix(" dB")) == pytest.approx(needed, abs=0.05), (percent, k_factor)
