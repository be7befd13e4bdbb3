"""Navigation functions (Eq. 12–18): analytic gradients against finite differences, log-space numerics at scale."""

from __future__ import annotations

import numpy as np
import pytest

from commnav_swarm.model import navigation as nav
from commnav_swarm.model.motion import shielded_step

PARAMS = dict(a=1.0, collision_range_m=3.0, sweet_spot_radius_m=6.0, gain=0.2, max_step_m=0.5)


def random_world(rng: np.random.Generator, n: int, m: int, disc_radius_m: float = 40.0):
    """n robots (radius 0.5–1.5) and m obstacles placed without contact inside a disc, and a target."""
    world_centers, world_radii, q, radii = [], [], [], []

    def free(p: np.ndarray, r: float) -> bool:
        if np.linalg.norm(p) + r >= disc_radius_m - 0.5:
            return False
        bodies = list(zip(world_centers, world_radii, strict=True)) + list(zip(q, radii, strict=True))
        return all(np.linalg.norm(p - c) > r + rc + 0.3 for c, rc in bodies)

    while len(world_centers) < m:
        p, r = rng.uniform(-disc_radius_m, disc_radius_m, 2), rng.uniform(1.0, 4.0)
        if free(p, r):
            world_centers.append(p)
            world_radii.append(r)
    while len(q) < n:
        p, r = rng.uniform(-disc_radius_m, disc_radius_m, 2), rng.uniform(0.5, 1.5)
        if free(p, r):
            q.append(p)
            radii.append(r)
    world = nav.NavWorld(np.array(world_centers).reshape(-1, 2), np.array(world_radii), np.zeros(2), disc_radius_m)
    return np.array(q), np.array(radii), rng.uniform(-5, 5, 2), world


def central_fd(f, q: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """Central differences of scalar f(q) for the given robot rows, Richardson-extrapolated (error O(h⁴))."""

    def diff(i: int, a: int, h: float) -> float:
        qp, qm = q.copy(), q.copy()
        qp[i, a] += h
        qm[i, a] -= h
        return (f(qp) - f(qm)) / (2 * h)

    out = np.zeros_like(q)
    for i in rows:
        for a in range(2):
            h = 1e-3
            out[i, a] = (4 * diff(i, a, h / 2) - diff(i, a, h)) / 3
    return out


def random_sets(rng: np.random.Generator, n: int, decentralized: bool):
    """A time-varying subset: N_b[k] for the centralized form, or robot j and N_j[k] for the decentralized one."""
    if decentralized:
        j = int(rng.integers(n))
        others = np.array([i for i in range(n) if i != j and rng.random() < 0.6], dtype=np.intp)
        return np.array([j]), nav.star_pairs(j, others)
    connected = np.flatnonzero(rng.random(n) < 0.7)
    if connected.size == 0:
        connected = np.array([0])
    return connected, nav.all_pairs(connected)


@pytest.mark.parametrize("decentralized", [False, True], ids=["centralized", "decentralized"])
@pytest.mark.parametrize("kappa", [1.0, 2.0, 4.0])
def test_gradient_of_phi_matches_finite_differences(decentralized: bool, kappa: float) -> None:
    rng = np.random.default_rng(7 + int(kappa) + 100 * decentralized)
    p = nav.NavParams(kappa=kappa, **PARAMS)
    checked = 0
    while checked < 20:
        q, radii, x, world = random_world(rng, int(rng.integers(2, 7)), int(rng.integers(0, 4)))
        selves, pairs = random_sets(rng, len(q), decentralized)
        rows = np.unique(np.concatenate([selves, pairs.ravel()]))

        def phi(qq: np.ndarray, radii=radii, x=x, selves=selves, pairs=pairs, world=world) -> float:
            return float(np.exp(nav.log_phi(nav.terms(qq, radii, x, selves, pairs, p, world), kappa)))

        if phi(q) > 0.99:
            continue  # φ ≈ 1 − ε is flat to float64: its finite differences carry no digits (see the next test)
        analytic = nav.gradient(nav.terms(q, radii, x, selves, pairs, p, world), kappa)
        numeric = central_fd(phi, q, rows)
        assert np.abs(analytic - numeric).max() / np.abs(numeric).max() < 1e-6
        checked += 1


@pytest.mark.parametrize("decentralized", [False, True], ids=["centralized", "decentralized"])
def test_log_space_direction_matches_finite_differences_at_large_kappa(decentralized: bool) -> None:
    """With κ = 30, φ is within 1e-50 of 1 far from the goal (its finite differences vanish in float64), so the
    quantity the controller uses is checked instead: d = (J/κ) ∇(κ log J − log β)."""
    rng = np.random.default_rng(11 + decentralized)
    kappa = 30.0
    p = nav.NavParams(kappa=kappa, **PARAMS)
    for _ in range(20):
        q, radii, x, world = random_world(rng, int(rng.integers(2, 12)), int(rng.integers(0, 5)))
        selves, pairs = random_sets(rng, len(q), decentralized)
        rows = np.unique(np.concatenate([selves, pairs.ravel()]))
        t = nav.terms(q, radii, x, selves, pairs, p, world)

        def psi(qq: np.ndarray, radii=radii, x=x, selves=selves, pairs=pairs, world=world) -> float:
            tt = nav.terms(qq, radii, x, selves, pairs, p, world)
            return kappa * np.log(tt.J) - tt.log_beta

        numeric = (t.J / kappa) * central_fd(psi, q, rows)
        analytic = nav.descent_direction(t, kappa)
        assert np.abs(analytic - numeric).max() / np.abs(numeric).max() < 1e-6


def test_uninvolved_robots_are_never_read() -> None:
    rng = np.random.default_rng(3)
    q, radii, x, world = random_world(rng, 5, 2)
    q[4] = np.nan  # a robot the base cannot hear
    selves = np.array([0, 1, 2])
    t = nav.terms(q, radii, x, selves, nav.all_pairs(selves), nav.NavParams(kappa=2.0, **PARAMS), world)
    assert np.isfinite(t.J) and np.isfinite(t.log_beta)
    assert np.all(t.grad_J[3:] == 0) and np.all(t.grad_log_beta[3:] == 0)


def test_collision_is_an_error_not_a_nan() -> None:
    world = nav.NavWorld(np.zeros((0, 2)), np.zeros(0), np.zeros(2), 20.0)
    q = np.array([[0.0, 0.0], [1.5, 0.0]])
    selves = np.array([0, 1])
    with pytest.raises(nav.CollisionError, match="robots 0 and 1 overlap"):
        nav.terms(
            q,
            np.array([1.0, 1.0]),
            np.zeros(2),
            selves,
            nav.all_pairs(selves),
            nav.NavParams(kappa=2.0, **PARAMS),
            world,
        )


@pytest.mark.parametrize("n", [64, 256])
def test_log_space_is_finite_and_collision_free_for_large_swarms(n: int) -> None:
    """β of N = 256 robots is a product of ~33 000 factors: far outside float64, yet log β, the control direction
    and every step stay finite and collision-free."""
    spacing_m = 6.0
    side = int(np.ceil(np.sqrt(n)))
    grid = np.array([(i, j) for i in range(side) for j in range(side)][:n], dtype=float) * spacing_m
    q = grid - grid.mean(axis=0) + np.array([30.0, 0.0])
    radii = np.full(n, 1.0)
    disc_radius_m = float(np.abs(q).max() * 1.5 + 40)
    world = nav.NavWorld(np.array([[-20.0, 15.0]]), np.array([3.0]), np.zeros(2), disc_radius_m)
    p = nav.NavParams(kappa=30.0, a=1.0, collision_range_m=4.0, sweet_spot_radius_m=60.0, gain=0.2, max_step_m=0.5)
    selves = np.arange(n)
    pairs = nav.all_pairs(selves)
    first = nav.terms(q, radii, np.zeros(2), selves, pairs, p, world)
    factors = np.linalg.norm(q[pairs[:, 0]] - q[pairs[:, 1]], axis=1) ** 2 - 4.0
    with np.errstate(over="ignore"):
        assert not np.isfinite(np.prod(factors))  # the naive product overflows
    assert np.isfinite(first.log_beta) and np.isfinite(nav.log_phi(first, p.kappa))
    statics = [(-20.0, 15.0, 3.0)]
    for _ in range(15):
        t = nav.terms(q, radii, np.zeros(2), selves, pairs, p, world)  # raises CollisionError on contact
        u = nav.controls(t, selves, p)
        assert np.all(np.isfinite(u)) and np.abs(u).max() > 0
        moved = q.copy()
        for j in range(n):
            others = [(q[i, 0], q[i, 1], 1.0) for i in range(n) if i != j and np.abs(q[i] - q[j]).max() < 10]
            dx, dy = shielded_step(tuple(q[j]), 1.0, tuple(u[j]), others, statics, (0.0, 0.0), disc_radius_m)
            moved[j] += (dx, dy)
        q = moved
    d = np.linalg.norm(q[pairs[:, 0]] - q[pairs[:, 1]], axis=1)
    assert d.min() > 2.0


def test_controls_are_saturated_descent_steps() -> None:
    rng = np.random.default_rng(5)
    p = nav.NavParams(kappa=3.0, **PARAMS)
    for _ in range(20):
        q, radii, x, world = random_world(rng, 4, 2)
        selves = np.arange(4)
        t = nav.terms(q, radii, x, selves, nav.all_pairs(selves), p, world)
        u = nav.controls(t, selves, p)
        assert np.all(np.linalg.norm(u, axis=1) <= p.max_step_m + 1e-12)
        grad = nav.gradient(t, p.kappa)
        assert float(np.sum(grad * u)) < 0  # u is a descent direction of φ


def test_safe_step_keeps_a_robot_inside_the_disc_and_decreases_phi() -> None:
    """A robot pulled towards a goal beyond the safe disc: the raw step would cross the edge, the safe step does
    not, and φ (through its monotone merit F) decreases."""
    world = nav.NavWorld(np.zeros((0, 2)), np.zeros(0), np.zeros(2), 10.0)
    p = nav.NavParams(kappa=30.0, a=1.0, collision_range_m=3.0, sweet_spot_radius_m=1.0, gain=5.0, max_step_m=0.5)
    q = np.array([[8.6, 0.0]])
    radii = np.array([1.0])
    target = np.array([14.0, 0.0])  # its sweet-spot ring lies outside the disc
    selves, pairs = np.array([0]), nav.star_pairs(0, np.array([], dtype=np.intp))
    t = nav.terms(q, radii, target, selves, pairs, p, world)
    raw = nav.controls(t, selves, p)
    assert np.linalg.norm(q[0] + raw[0]) + radii[0] > world.disc_radius_m  # the plain step leaves the disc
    step = nav.safe_step(t, q, radii, target, selves, pairs, selves, p, world)
    after = q + step.u_m
    assert step.halvings > 0 and np.linalg.norm(after[0]) + radii[0] < world.disc_radius_m - 0.09
    moved = nav.terms(after, radii, target, selves, pairs, p, world)
    assert nav.merit(moved, p.kappa) < nav.merit(t, p.kappa)
    taken = shielded_step(tuple(q[0]), 1.0, tuple(step.u_m[0]), [], [], (0.0, 0.0), world.disc_radius_m)
    assert taken == tuple(step.u_m[0])  # the shield has nothing left to do


def test_merit_orders_configurations_as_phi_does() -> None:
    rng = np.random.default_rng(11)
    p = nav.NavParams(kappa=3.0, **PARAMS)
    for _ in range(30):
        q, radii, x, world = random_world(rng, 3, 1)
        selves = np.arange(3)
        a = nav.terms(q, radii, x, selves, nav.all_pairs(selves), p, world)
        u = 0.05 * rng.standard_normal(q.shape)
        try:
            b = nav.terms(q + u, radii, x, selves, nav.all_pairs(selves), p, world)
        except nav.CollisionError:
            continue
        assert (nav.merit(b, p.kappa) < nav.merit(a, p.kappa)) == (nav.log_phi(b, p.kappa) < nav.log_phi(a, p.kappa))


@pytest.mark.parametrize("preset", ["fig3", "fig7"])
def test_the_shield_never_has_to_act_in_the_presets(preset: str) -> None:
    from commnav_swarm import sim
    from commnav_swarm.history import summary
    from tests.conftest import prepared

    s = summary(sim.run(*prepared(preset)))
    assert s.shield_activations == [0] * s.robots
    assert s.min_clearance_m > 0.1  # robots, obstacles and the workspace
    assert s.min_disc_margin_m > 0.1  # and the safe disc's edge, which the shield also guards
    assert s.convergence_step is not None and s.safe_disc.holds_sweet_spot_ring
