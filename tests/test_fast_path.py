"""The fast path is the same model: plain-float navigation terms equal the array form bit for bit, the setup cache
returns what a fresh computation does, and a run inside a sweep has the digest of the same run alone."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from commnav_swarm import environment
from commnav_swarm.analysis.sweep import SweepSpec, point_overrides, points, run_sweep
from commnav_swarm.model import motion
from commnav_swarm.model import navigation as nav
from commnav_swarm.model.motion import robots_within_reach, shielded_step
from commnav_swarm.runs import prepare
from commnav_swarm.scenario import ScenarioError
from tests.test_navigation import PARAMS, random_world


def bits(t: nav.NavTerms) -> tuple:
    """Everything of the terms as bytes: equal bits, signs of zeros included."""
    return (
        np.float64(t.J).tobytes(),
        np.float64(t.log_beta).tobytes(),
        np.ascontiguousarray(t.grad_J).tobytes(),
        np.ascontiguousarray(t.grad_log_beta).tobytes(),
    )


def both_forms(monkeypatch: pytest.MonkeyPatch, *args, **kwargs) -> tuple[tuple, tuple]:
    """The terms on plain floats (the default below the thresholds) and on arrays (thresholds forced to 0)."""
    fast = bits(nav.terms(*args, **kwargs))
    with monkeypatch.context() as m:
        m.setattr(nav, "FLOAT_PATH_MAX_SELVES", 0)
        slow = bits(nav.terms(*args, **kwargs))
    return fast, slow


@pytest.mark.parametrize("n", [1, 2, 4, 7, 12])
@pytest.mark.parametrize("m", [0, 1, 5, 9])
def test_float_terms_equal_the_array_form_bit_for_bit(monkeypatch: pytest.MonkeyPatch, n: int, m: int) -> None:
    rng = np.random.default_rng(100 * n + m)
    p = nav.NavParams(kappa=30.0, **PARAMS)
    for trial in range(6):
        q, radii, x, world = random_world(rng, n, m)
        if trial % 2:  # crowd some robots inside the collision range so the g_ij terms are not all zero
            q = q * 0.15
            q, radii = q[: max(1, n // 2)], radii[: max(1, n // 2)]
        k = len(q)
        everyone = np.arange(k)
        cases = [(everyone, nav.all_pairs(everyone))]
        if k > 1:
            cases.append((np.array([0]), nav.star_pairs(0, np.arange(1, k))))
            cases.append((np.array([k - 1]), nav.star_pairs(k - 1, np.arange(k - 1))))
        for selves, pairs in cases:
            for gradients in (True, False):
                try:
                    fast, slow = both_forms(monkeypatch, q, radii, x, selves, pairs, p, world, gradients=gradients)
                except nav.CollisionError:
                    continue
                assert fast == slow, (n, m, trial, selves.tolist(), gradients)


def test_unknown_robots_and_a_target_on_a_robot_agree_bit_for_bit(monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(7)
    q, radii, _, world = random_world(rng, 5, 3)
    q[3] = np.nan  # a robot the caller does not know (in neither selves nor pairs): never read
    p = nav.NavParams(kappa=30.0, **PARAMS)
    selves = np.array([0, 1, 2, 4])
    fast, slow = both_forms(monkeypatch, q, radii, q[1].copy(), selves, nav.all_pairs(selves), p, world)
    assert fast == slow
    assert np.isnan(q[3]).all()


def test_a_collision_is_reported_the_same_way_by_both_forms(monkeypatch: pytest.MonkeyPatch) -> None:
    p = nav.NavParams(kappa=30.0, **PARAMS)
    world = nav.NavWorld(np.array([[10.0, 0.0]]), np.array([2.0]), np.zeros(2), 40.0)
    radii = np.ones(3)
    for q in (
        np.array([[0.0, 0.0], [1.5, 0.0], [0.0, 8.0]]),  # robots 0 and 1 overlap
        np.array([[0.0, 0.0], [9.0, 0.5], [0.0, 8.0]]),  # robot 1 inside the obstacle
        np.array([[0.0, 0.0], [5.0, 0.0], [0.0, 39.5]]),  # robot 2 across the disc edge
    ):
        messages = []
        for limit in (nav.FLOAT_PATH_MAX_SELVES, 0):
            monkeypatch.setattr(nav, "FLOAT_PATH_MAX_SELVES", limit)
            with pytest.raises(nav.CollisionError) as err:
                nav.terms(q, radii, np.zeros(2), np.arange(3), nav.all_pairs(np.arange(3)), p, world)
            messages.append(str(err.value))
        assert messages[0] == messages[1] and messages[0]


# --- setup cache --------------------------------------------------------------------------------------------------

CACHE_CASES = [
    ("fig3", []),
    ("fig4", []),
    ("fig7", []),
    ("fig3", ["channel.shadowing_sigma_db=3.2"]),  # the seed enters the believed map through the shadowing field
    ("fig4", ["channel.knowledge=exact"]),  # ... and through the multipath map the base then knows
    ("fig4", ["channel.knowledge=exact", "channel.multipath=static_field"]),
]


def built(source: str, overrides: list[str]):
    """(disc, believed map) of a scenario, or the error that rejects it."""
    try:
        _, env = prepare(source, overrides)
    except ScenarioError as exc:
        return str(exc)
    return env.disc, environment.believed_map_db(env.channel).tobytes()


@pytest.mark.parametrize(("source", "extra"), CACHE_CASES)
def test_the_setup_cache_returns_what_a_fresh_build_does(
    monkeypatch: pytest.MonkeyPatch, source: str, extra: list[str]
) -> None:
    seeds = (11, 12, 13)
    warm = [built(source, [*extra, f"seed={s}"]) for s in seeds]  # later seeds may find the first one's entries
    monkeypatch.setenv(environment.SETUP_CACHE_ENV, "off")
    fresh = [built(source, [*extra, f"seed={s}"]) for s in seeds]
    assert warm == fresh


def test_the_seed_changes_the_disc_when_it_changes_the_map() -> None:
    """A key without the seed would be wrong here: with a shadowing field the believed map is the seed's."""
    maps = {built("fig3", ["channel.shadowing_sigma_db=3.2", f"seed={s}"])[1] for s in (21, 22)}
    assert len(maps) == 2


# --- a run inside a sweep is the same run alone --------------------------------------------------------------------

SWEEP = SweepSpec(
    "fig4",
    (("channel.rician_k_base", ("0", "2")), ("mode", ("centralized", "decentralized"))),
    runs=2,
    steps=150,
    overrides=("channel.rician_k_robot=0",),
)


def sim_alone(overrides: list[str]) -> dict:
    """``commnav sim`` in a fresh process (nothing cached), as a user runs it."""
    args = [str(Path(sys.executable).with_name("commnav")), "sim", "--scenario", SWEEP.scenario, "--json"]
    for item in overrides:
        args += ["--set", item]
    proc = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(proc.stdout)


def test_a_run_inside_a_sweep_has_the_digest_of_the_same_run_alone(tmp_path) -> None:
    outcome = run_sweep(SWEEP, tmp_path / "sweep", jobs=1)  # one process: every run after the first hits the cache
    assert not outcome.failures
    summaries = dict((p.id, s) for p, s in outcome.summaries)
    searched = dropped = 0
    for point in points(SWEEP):
        alone = sim_alone(point_overrides(point))
        inside = summaries[point.id]
        assert inside.history_sha256 == alone["history_sha256"], point.label
        searched += sum(alone["random_search_steps"])
        dropped += alone["packets"]["sent"] - alone["packets"]["delivered"]
    assert searched > 0 and dropped > 0  # the grid holds runs where packets drop and robots search


def _crowd(rng: np.random.Generator, n: int, pitch_m: float, obstacles: int) -> tuple:
    """n robots (radius 0.3–0.9 m) jittered about a square lattice of ``pitch_m`` (no two in contact when the pitch
    is at least 2 m), ``obstacles`` obstacles beyond it, and the safe disc around them all."""
    side = math.ceil(math.sqrt(n))
    cells = np.array([(i % side, i // side) for i in range(n)], dtype=float)
    radii = rng.uniform(0.3, 0.9, n)
    slack = np.maximum(pitch_m / 2 - radii - 0.05, 0.0)[:, None]
    q = (cells - (side - 1) / 2) * pitch_m + rng.uniform(-1.0, 1.0, (n, 2)) * slack
    span = side * pitch_m / 2 + 2.0
    angles = rng.uniform(0, 2 * math.pi, obstacles)
    centres = np.stack([np.cos(angles), np.sin(angles)], axis=1) * (span + 2.0)
    world = nav.NavWorld(centres.reshape(-1, 2), np.full(obstacles, 1.0), np.zeros(2), span + 6.0)
    return q, radii, world


def _steps(rng: np.random.Generator, n: int, scale_m: float = 1.5) -> np.ndarray:
    """Random steps of up to ~2 × ``scale_m`` (a sixth of them zero): at the default, long enough that the shield
    often binds in a crowd."""
    u = rng.normal(size=(n, 2)) * rng.uniform(0.0, scale_m, (n, 1))
    u[rng.uniform(size=n) < 1 / 6] = 0.0
    return u


@pytest.mark.parametrize("on_arrays", [False, True])
@pytest.mark.parametrize("n", [2, 5, 16, 40])
def test_the_proximity_check_near_bodies_only_answers_as_against_every_body(
    monkeypatch: pytest.MonkeyPatch, on_arrays: bool, n: int
) -> None:
    """The planner's proximity check looks only at the bodies within reach of each step, yet answers exactly what
    the shield against every known body answers: each robot's step passes unchanged, or the check fails."""
    monkeypatch.setattr(nav, "CANDIDATES_ON_ARRAYS", 0 if on_arrays else 10**9)
    rng = np.random.default_rng(n)
    answers = set()
    for trial in range(40):
        q, radii, world = _crowd(rng, n, 2.0 + trial % 3, trial % 4)
        u = _steps(rng, n, (1.5, 0.2, 0.02)[trial % 3])
        robots = rng.permutation(n)[: max(1, n // 2)]
        known = np.sort(rng.permutation(n)[: max(1, (3 * n) // 4)])
        statics = list(world.obstacle_discs)
        centre = (float(world.disc_center_m[0]), float(world.disc_center_m[1]))
        everyone = all(
            _shield_looking_at_every_body(
                tuple(q[i]),
                float(radii[i]),
                tuple(u[i]),
                [(q[j][0], q[j][1], float(radii[j])) for j in known.tolist() if j != i],
                statics,
                centre,
                world.disc_radius_m,
            )
            == tuple(u[i])
            for i in robots.tolist()
        )
        ok = nav.proximity_ok(q, radii, u[robots], robots, known, world)
        assert ok == everyone
        answers.add(ok)
    assert answers == {True, False}  # the trials exercise both answers


def _shield_looking_at_every_body(position_m, radius_m, step_m, others, statics, disc_center_m, disc_radius_m):
    """The safety shield as the model states it (motion's module docstring), every body looked at in full: what the
    shield's shortcuts must reproduce bit for bit."""
    ux, uy = step_m
    length = math.hypot(ux, uy)
    if length == 0.0:
        return (0.0, 0.0)
    qx, qy = position_m
    dx, dy = ux / length, uy / length
    limit = length
    for bodies, share in ((others, motion.ROBOT_GAP_SHARE), (statics, motion.STATIC_GAP_SHARE)):
        for ox, oy, r in bodies:
            cx, cy = ox - qx, oy - qy
            dist = math.hypot(cx, cy)
            approach = (dx * cx + dy * cy) / dist
            if approach > 0.0:
                room = max(0.0, dist - radius_m - r - motion.SAFETY_MARGIN_M)
                limit = min(limit, share * room / approach)
    px, py = qx - disc_center_m[0], qy - disc_center_m[1]
    rho = disc_radius_m - radius_m - motion.SAFETY_MARGIN_M
    along = px * dx + py * dy
    spare = along * along + rho * rho - (px * px + py * py)
    to_edge = -along + math.sqrt(spare) if spare > 0.0 else 0.0
    limit = max(0.0, min(limit, motion.STATIC_GAP_SHARE * to_edge))
    if limit >= length:
        return (ux, uy)
    return (dx * limit, dy * limit)


@pytest.mark.parametrize("n", [2, 8, 32, 64])
def test_the_shield_against_the_robots_within_reach_is_the_shield_against_all(n: int) -> None:
    """A robot's shield skips far bodies, and may take the others from its tick through a cheap reach test: the step
    it takes is bit for bit the step the shield looking at every body in full takes, in crowds where it binds and
    in sparse swarms where it does not."""
    rng = np.random.default_rng(1000 + n)
    shortened = 0
    for trial in range(30):
        q, radii, world = _crowd(rng, n, 2.0 + 2.0 * (trial % 5), trial % 3)
        u = _steps(rng, n)
        ids = tuple(range(n))
        positions = tuple((float(x), float(y)) for x, y in q)
        radius = tuple(float(r) for r in radii)
        centre = (float(world.disc_center_m[0]), float(world.disc_center_m[1]))
        for i in ids:
            step = (float(u[i, 0]), float(u[i, 1]))
            every = [(x, y, radius[j]) for j, (x, y) in zip(ids, positions, strict=True) if j != i]
            near = robots_within_reach(positions[i], radius[i], step, i, ids, positions, radius)
            args = (positions[i], radius[i], step)
            rest = (list(world.obstacle_discs), centre, world.disc_radius_m)
            taken = _shield_looking_at_every_body(*args, every, *rest)
            for bodies in (every, near):
                assert np.float64(shielded_step(*args, bodies, *rest)).tobytes() == np.float64(taken).tobytes()
            assert len(near) <= len(every)
            shortened += taken != step
    assert shortened > 0


def test_a_measurement_draws_through_the_cholesky_factor_of_its_covariance_bit_for_bit() -> None:
    """z_j = x + L n with L L^T = R_j (Eq. 4-8): the sensor's float-only draw gives the bits the array form gives
    (R_j as an array, its 2x2 Cholesky factor, the keyed normals), also at the target itself (r = 0)."""
    from commnav_swarm.model.keyed_random import Purpose, normals
    from commnav_swarm.model.linalg2 import cholesky2
    from commnav_swarm.model.sensing import SensingParams, measure, noise_covariance

    p = SensingParams(alpha=0.01, epsilon_m2=0.01, lambda_=0.5, sweet_spot_radius_m=10.0)
    rng = np.random.default_rng(7)
    targets = rng.uniform(-30, 30, (50, 2))
    robots = rng.uniform(-30, 30, (50, 2))
    robots[0] = targets[0]  # r = 0: the bearing is undefined
    for k, (q, x) in enumerate(zip(robots, targets, strict=True)):
        (l00, _), (l10, l11) = cholesky2(noise_covariance(q, x, p)).tolist()
        n0, n1 = normals(3, Purpose.SENSING_NOISE, k % 4, 0, k, 2)
        expected = (float(x[0]) + l00 * n0, float(x[1]) + l10 * n0 + l11 * n1)
        z = measure(q, x, p, 3, k % 4, k)
        assert np.float64(z).tobytes() == np.float64(expected).tobytes()
        assert z != tuple(x)  # the noise is there
