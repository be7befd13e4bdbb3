"""A run inside a sweep (in one process, its setup cached) has the digest of the same run as a lockstep swarm of
processes — both modes, with packets dropping and robots searching."""

from __future__ import annotations

from pathlib import Path

from commnav_swarm.analysis.sweep import SweepSpec, point_overrides, points, run_sweep
from tests.integration.swarm import commnav, summary_of

SWEEP = SweepSpec(
    "fig4",
    (("mode", ("centralized", "decentralized")),),
    runs=2,
    steps=150,
    overrides=("channel.rician_k_base=0", "channel.rician_k_robot=0"),  # Rayleigh fading: deep fades, drops
)


def test_sweep_runs_equal_lockstep_swarms(tmp_path: Path) -> None:
    outcome = run_sweep(SWEEP, tmp_path / "sweep", jobs=1)
    assert not outcome.failures
    inside = {p.id: s for p, s in outcome.summaries}
    searched = 0
    for point in points(SWEEP)[::2] + points(SWEEP)[1:2]:  # both modes, two seeds of the centralized one
        args = ["up", "--scenario", SWEEP.scenario, "--clock", "lockstep", "--json"]
        args += ["--record", str(tmp_path / f"{point.id}.mcap")]
        for item in point_overrides(point):
            args += ["--set", item]
        up = summary_of(commnav(*args))
        assert up["history_sha256"] == inside[point.id].history_sha256, point.label
        assert up["packets"]["delivered"] < up["packets"]["sent"], point.label  # packets really dropped
        searched += sum(up["random_search_steps"])
    assert searched > 0  # and some centralized robot searched randomly
