"""Communication-aware navigation functions (Eq. 12–18) with analytic gradients evaluated in log space.

Notation (module-local, as in the paper): robots i, j with centres q and radii r; M' obstacles inside the safe
disc; the disc has centre q_0 and radius r_c; x is the (estimated) target; r_s the sweet-spot radius.

    β_ij = ‖q_i − q_j‖² − (r_i + r_j)²           robot–robot or robot–obstacle          (Eq. 13)
    β_i0 = (r_c − r_i)² − ‖q_i − q_0‖²            robot–boundary of the safe disc        (Eq. 13)
    g(r) = a (d − r)³ for r < d, else 0                                                   (Eq. 15)
    J    = Σ_j (‖q_j − x‖ − r_s)² + Σ_{i<j} g(‖q_i − q_j‖)                                (Eq. 14)
    φ    = J / (J^κ + β)^{1/κ}                                                            (Eq. 16)

Which factors enter is described by two index sets, which covers every form in the paper with one code path:
``selves`` — robots whose sweet-spot term, obstacle factors and boundary factor count — and ``pairs`` — robot
pairs whose β_ij and g_ij count. The centralized function over the connected set N_b[k] (Eq. 17) has selves = N_b
and pairs = all pairs in N_b; the decentralized function of robot j (Eq. 18) has selves = {j} and pairs =
{(j, i) : i ∈ N_j[k]}.

β is a product of O(N²) factors, which under- or overflows a float long before N = 256, so only log β and
∇ log β = Σ ∇β_f / β_f are formed. Differentiating Eq. 16,

    ∇φ = c · (∇J − (J/κ) ∇log β),      c = β (J^κ + β)^{−1−1/κ} > 0,

so the direction d = ∇J − (J/κ)∇log β is finite and well scaled for any N while c may underflow. The control
law u = −μ∇φ of the paper with the gain-scheduled μ[k] = μ₀ / c[k] (footnote 5 allows a time-varying gain) is
u = −μ₀ d; each robot's step is then saturated at the maximum step length, which keeps it a descent direction of φ
(a positive diagonal rescaling of −∇φ).

**Safe discrete steps (beyond the paper).** The paper's guarantees are for continuous time; a discrete step of up to
0.5 m can cross the barrier β = 0 (without a check a fig7 robot left the safe disc in 20 of 20 seeds). So
:func:`safe_step` halves the step (backtracking on μ) until (a) every moved robot's proximity check — the same
:func:`~commnav_swarm.model.motion.shielded_step` its safety shield applies — leaves the step unchanged against
every body the planner knows (the robots in its function, the obstacles, the edge of the safe disc), which keeps
every factor of β above a 10 cm margin, and (b) φ decreases at the same target estimate (tested on :func:`merit`,
which orders configurations as φ does but does not round to 1 far from the goal). After
``MAX_HALVINGS`` halvings the robot stands still. The shield then only acts for bodies the planner cannot see (a
robot the base has lost, a neighbour whose beacon dropped).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from commnav_swarm.model.motion import reach_box_m, reach_m, robots_within_reach, shielded_step

MAX_HALVINGS = 12
"""Backtracking halvings of a step before the robot stands still (0.5 m / 2¹² ≈ 0.1 mm)."""


class CollisionError(ValueError):
    """A factor of β is not positive: a robot touches another, an obstacle, or the edge of the safe disc."""


@dataclass(frozen=True, slots=True)
class NavParams:
    """κ (Eq. 16), a and d (Eq. 15, d in metres), r_s [m], gain μ₀ [1] and the maximum step length [m]."""

    kappa: float
    a: float
    collision_range_m: float
    sweet_spot_radius_m: float
    gain: float
    max_step_m: float


@dataclass(frozen=True)
class NavWorld:
    """Static geometry of the navigation function: the M' obstacles inside the safe disc and the disc itself."""

    obstacle_centers_m: np.ndarray  # (M', 2)
    obstacle_radii_m: np.ndarray  # (M',)
    disc_center_m: np.ndarray  # (2,)
    disc_radius_m: float

    @property
    def static_centers_m(self) -> np.ndarray:
        """Obstacle centres with the disc centre appended, (M'+1, 2): the static factors of β in one array."""
        return self._static_centers

    @property
    def obstacle_discs(self) -> tuple[tuple[float, float, float], ...]:
        """(x, y, radius) of every obstacle as plain floats, for the per-robot checks."""
        return self._obstacle_discs

    def __post_init__(self) -> None:
        object.__setattr__(self, "_static_centers", np.vstack([self.obstacle_centers_m, self.disc_center_m]))
        discs = zip(
            np.reshape(self.obstacle_centers_m, (-1, 2)).tolist(), np.ravel(self.obstacle_radii_m).tolist(), strict=True
        )
        object.__setattr__(self, "_obstacle_discs", tuple((x, y, r) for (x, y), r in discs))
        object.__setattr__(self, "_disc_center", tuple(float(v) for v in np.ravel(self.disc_center_m)))


@dataclass(frozen=True, slots=True)
class NavTerms:
    """J, log β and their gradients with respect to every robot position (rows of uninvolved robots are 0)."""

    J: float
    log_beta: float
    grad_J: np.ndarray
    grad_log_beta: np.ndarray


def all_pairs(robots: np.ndarray) -> np.ndarray:
    """Every unordered pair (i < j) of the given robot indices, shape (P, 2): the pair set of Eq. 17."""
    robots = np.asarray(robots, dtype=np.intp)
    return robots[_upper_pairs(robots.size)]


@lru_cache(maxsize=64)
def _upper_pairs(n: int) -> np.ndarray:
    i, j = np.triu_indices(n, 1)
    out = np.stack([i, j], axis=1)
    out.flags.writeable = False
    return out


def star_pairs(robot: int, neighbours: np.ndarray) -> np.ndarray:
    """Pairs (robot, i) for i in the neighbour set: the pair set of Eq. 18."""
    nb = np.asarray(neighbours, dtype=np.intp).ravel().tolist()
    return np.array([(robot, i) for i in nb], dtype=np.intp).reshape(-1, 2)


def terms(
    q_m: np.ndarray,
    radii_m: np.ndarray,
    target_m: np.ndarray,
    selves: np.ndarray,
    pairs: np.ndarray,
    p: NavParams,
    world: NavWorld,
    gradients: bool = True,
) -> NavTerms:
    """J, log β and gradients (Eq. 12–15, 17, 18) for robot positions ``q_m`` (N, 2); with ``gradients=False``
    only J and log β (the gradients are left zero: what the safe step's merit test needs, at a third less cost).

    Rows of ``q_m`` for robots in neither ``selves`` nor ``pairs`` are never read (they may be NaN: unknown).
    Raises CollisionError if any factor of β is not positive.

    Every factor of β has the form s (‖q_a − c‖² − ρ²): obstacles and pairs with s = +1, ρ = r_a + r_b, the disc
    edge with c = q_0, s = −1, ρ = r_c − r_a; so ∇_a log β_f = 2 (q_a − c) / (‖q_a − c‖² − ρ²) for all of them,
    and the obstacles and the edge share one vectorised path.
    """
    q = np.asarray(q_m, dtype=float)
    r = np.asarray(radii_m, dtype=float)
    n = q.shape[0]
    selves = np.asarray(selves, dtype=np.intp)
    pairs = np.asarray(pairs, dtype=np.intp).reshape(-1, 2)
    if _on_floats(selves.size, len(pairs), world):
        tx, ty = np.asarray(target_m, dtype=float).ravel().tolist()
        try:
            return _terms_floats(q.tolist(), r.tolist(), tx, ty, selves.tolist(), pairs.tolist(), p, world, gradients)
        except CollisionError:
            pass  # the array form below raises it with its description
    grad_J = np.zeros((n, 2))
    grad_lb = np.zeros((n, 2))
    qs = q[selves]
    rs = r[selves]

    # Sweet-spot term of J (Eq. 14): Σ (‖q_j − x‖ − r_s)²; its gradient is taken as 0 at the target itself.
    rel = qs - target_m
    dist = np.sqrt((rel * rel).sum(axis=1))
    err = dist - p.sweet_spot_radius_m
    J = float(err @ err)
    if gradients:
        scale = 2.0 * err / np.where(dist > 0.0, dist, np.inf)
        grad_J[selves] = scale[:, None] * rel

    # Static factors (Eq. 13): each self against every M' obstacle and the edge of the safe disc.
    rel_c = qs[:, None, :] - world.static_centers_m[None, :, :]
    gap2 = (rel_c * rel_c).sum(axis=2)
    rho = np.empty_like(gap2)
    rho[:, :-1] = rs[:, None] + world.obstacle_radii_m[None, :]
    rho[:, -1] = world.disc_radius_m - rs
    diff = gap2 - rho * rho
    diff[:, -1] *= -1.0
    if diff.min() <= 0.0 or rho[:, -1].min() <= 0.0:
        raise CollisionError(_describe_static_collision(selves, diff))
    log_beta = float(np.log(diff).sum())
    if gradients:
        diff[:, -1] *= -1.0
        grad_lb[selves] = 2.0 * (rel_c / diff[:, :, None]).sum(axis=1)

    # Robot–robot factors β_ij and the collision-avoidance terms g_ij (Eq. 13, 15), on contiguous x and y columns
    # (gathers and bincounts of 1-D arrays are several times faster than on strided (P, 2) views at N = 256).
    if pairs.size:
        pi, pj = pairs[:, 0], pairs[:, 1]
        x, y = q[:, 0].copy(), q[:, 1].copy()
        rx = x[pi] - x[pj]
        ry = y[pi] - y[pj]
        d2 = rx * rx + ry * ry
        rsum = r[pi] + r[pj]
        beta_p = d2 - rsum * rsum
        if beta_p.min() <= 0.0:
            k = int(beta_p.argmin())
            raise CollisionError(f"robots {int(pi[k])} and {int(pj[k])} overlap (β = {beta_p[k]:.3g} m²)")
        log_beta += float(np.log(beta_p).sum())
        dp = np.sqrt(d2)
        short = np.maximum(p.collision_range_m - dp, 0.0)
        J += p.a * float((short * short * short).sum())
        if not gradients:
            return NavTerms(J, log_beta, grad_J, grad_lb)
        # Per pair: ∇ log β_ij = 2 (q_i − q_j)/β_ij and ∇g_ij = g'(r)(q_i − q_j)/r, added to i, subtracted from j.
        w_lb = 2.0 / beta_p
        w_g = -3.0 * p.a * short * short / dp
        for out, w in ((grad_lb, w_lb), (grad_J, w_g)):
            for axis, rel_axis in ((0, rx), (1, ry)):
                v = w * rel_axis
                out[:, axis] += np.bincount(pi, v, minlength=n) - np.bincount(pj, v, minlength=n)
    return NavTerms(J, log_beta, grad_J, grad_lb)


FLOAT_PATH_MAX_SELVES = 12
FLOAT_PATH_MAX_PAIRS = 66
"""Up to these many selves and pairs (N = 12 centralized) :func:`terms` computes on plain floats, where NumPy's
fixed cost per call dominates (N = 4: ~4× faster); above, on arrays. Both forms perform the same floating-point
operations in the same order — each sum as NumPy's pairwise summation orders it (:func:`_pairwise_sum`), the dot
product as BLAS does below 16 terms — so they return the same bits and the digests do not depend on the form
(``tests/test_fast_path.py`` compares them bit for bit)."""
_PAIRWISE_BLOCK = 128
"""NumPy's pairwise-summation block: sums of at most this many terms are one block of eight accumulators."""


def _pairwise_sum(values: list[float]) -> float:
    """Σ values in NumPy's order for a contiguous float64 array of ≤ 128 terms (``ndarray.sum``: sequential below
    eight terms, else eight interleaved accumulators combined as a tree, then the rest in order)."""
    n = len(values)
    if n < 8:
        total = 0.0
        for v in values:
            total += v
        return total
    acc = values[:8]
    i = 8
    end = n - n % 8
    while i < end:
        for j in range(8):
            acc[j] += values[i + j]
        i += 8
    total = ((acc[0] + acc[1]) + (acc[2] + acc[3])) + ((acc[4] + acc[5]) + (acc[6] + acc[7]))
    for v in values[i:]:
        total += v
    return total


def _on_floats(selves: int, pairs: int, world: NavWorld) -> bool:
    """Does :func:`terms` take the plain-float form for this many selves and pairs (:data:`FLOAT_PATH_MAX_SELVES`)?"""
    return (
        0 < selves <= FLOAT_PATH_MAX_SELVES
        and pairs <= FLOAT_PATH_MAX_PAIRS
        and selves * (len(world.obstacle_discs) + 1) <= _PAIRWISE_BLOCK
    )


def _terms_floats(
    ql: list[list[float]],
    rl: list[float],
    tx: float,
    ty: float,
    selves: list[int],
    pairs: list[list[int]],
    p: NavParams,
    world: NavWorld,
    gradients: bool,
) -> NavTerms:
    """:func:`terms` on plain floats (positions ``ql`` as rows [x, y], radii ``rl``, the target (tx, ty)),
    operation for operation (see :data:`FLOAT_PATH_MAX_SELVES`); raises a bare CollisionError (the caller
    describes it)."""
    n = len(ql)
    r_s = p.sweet_spot_radius_m
    gJ = [[0.0, 0.0] for _ in range(n)]
    gL = [[0.0, 0.0] for _ in range(n)]
    J = 0.0
    for a in selves:
        dx, dy = ql[a][0] - tx, ql[a][1] - ty
        dist = math.sqrt(dx * dx + dy * dy)
        err = dist - r_s
        J += err * err
        if gradients:
            scale = 2.0 * err / (dist if dist > 0.0 else math.inf)
            gJ[a] = [scale * dx, scale * dy]

    obstacles = world.obstacle_discs
    cx0, cy0 = world._disc_center
    r_c = world.disc_radius_m
    logs: list[float] = []  # log arguments: the static factors, then the pairs
    rel_static: list[tuple[int, list[tuple[float, float, float]]]] = []
    for a in selves:
        qx, qy = ql[a]
        ra = rl[a]
        rows = []
        for ox, oy, ro in obstacles:
            rx, ry = qx - ox, qy - oy
            rho = ra + ro
            diff = (rx * rx + ry * ry) - rho * rho
            if not diff > 0.0:
                raise CollisionError
            logs.append(diff)
            rows.append((rx, ry, diff))
        rx, ry = qx - cx0, qy - cy0
        rho = r_c - ra
        diff = (rx * rx + ry * ry) - rho * rho
        if not -diff > 0.0 or not rho > 0.0:
            raise CollisionError
        logs.append(-diff)
        rows.append((rx, ry, diff))
        rel_static.append((a, rows))
    n_static = len(logs)
    pair_rel = []
    for i, j in pairs:
        qi, qj = ql[i], ql[j]
        rx = qi[0] - qj[0]
        ry = qi[1] - qj[1]
        d2 = rx * rx + ry * ry
        rsum = rl[i] + rl[j]
        beta = d2 - rsum * rsum
        if not beta > 0.0:
            raise CollisionError
        logs.append(beta)
        pair_rel.append((i, j, rx, ry, d2, beta))
    log_values = np.log(logs).tolist()  # one NumPy call: the same logarithm as the array form
    log_beta = _pairwise_sum(log_values[:n_static])
    if gradients:
        for a, rows in rel_static:
            sx = sy = 0.0
            for rx, ry, diff in rows:
                sx += rx / diff
                sy += ry / diff
            gL[a] = [2.0 * sx, 2.0 * sy]
    if pair_rel:
        log_beta += _pairwise_sum(log_values[n_static:])
        d_c = p.collision_range_m
        cubes = []
        if gradients:
            a3 = -3.0 * p.a
            # Per pair: ∇ log β_ij = 2 (q_i − q_j)/β_ij and ∇g_ij = g'(r)(q_i − q_j)/r, summed per robot in pair order
            # into what is added to i and what is subtracted from j (as np.bincount does), then applied.
            add_l = [[0.0, 0.0] for _ in range(n)]
            sub_l = [[0.0, 0.0] for _ in range(n)]
            add_j = [[0.0, 0.0] for _ in range(n)]
            sub_j = [[0.0, 0.0] for _ in range(n)]
            for i, j, rx, ry, d2, beta in pair_rel:
                dp = math.sqrt(d2)
                short = max(d_c - dp, 0.0)
                cubes.append(short * short * short)
                w = 2.0 / beta
                vx, vy = w * rx, w * ry
                add_l[i][0] += vx
                add_l[i][1] += vy
                sub_l[j][0] += vx
                sub_l[j][1] += vy
                w = a3 * short * short / dp
                vx, vy = w * rx, w * ry
                add_j[i][0] += vx
                add_j[i][1] += vy
                sub_j[j][0] += vx
                sub_j[j][1] += vy
            for k in range(n):
                gk, ak, sk = gL[k], add_l[k], sub_l[k]
                gk[0] += ak[0] - sk[0]
                gk[1] += ak[1] - sk[1]
                gk, ak, sk = gJ[k], add_j[k], sub_j[k]
                gk[0] += ak[0] - sk[0]
                gk[1] += ak[1] - sk[1]
        else:
            for *_, d2, _ in pair_rel:
                short = max(d_c - math.sqrt(d2), 0.0)
                cubes.append(short * short * short)
        J += p.a * _pairwise_sum(cubes)
    if not gradients:
        return NavTerms(J, log_beta, np.zeros((n, 2)), np.zeros((n, 2)))
    return NavTerms(J, log_beta, np.array(gJ), np.array(gL))


def _describe_static_collision(selves: np.ndarray, diff: np.ndarray) -> str:
    i, f = np.unravel_index(int(diff.argmin()), diff.shape)
    if f < diff.shape[1] - 1:
        return f"robot {int(selves[i])} overlaps obstacle {int(f)} of the safe disc (β = {diff[i, f]:.3g} m²)"
    return f"robot {int(selves[i])} touches the edge of the safe disc (β = {diff[i, f]:.3g} m²)"


def log_phi(t: NavTerms, kappa: float) -> float:
    """log φ (Eq. 16) = log J − (1/κ) log(J^κ + β), formed from log J and log β so nothing overflows."""
    if t.J == 0.0:
        return -np.inf
    log_j = np.log(t.J)
    return float(log_j - np.logaddexp(kappa * log_j, t.log_beta) / kappa)


def merit(t: NavTerms, kappa: float) -> float:
    """F = log J − (log β)/κ, which orders configurations exactly as φ does: φ^(−κ) = 1 + exp(−κF) (Eq. 16).

    Far from the goal φ = 1 − O(β/J^κ) is 1 to machine precision, so a decrease of φ cannot be seen in φ itself;
    F changes by O(1) there. d = ∇J − (J/κ)∇log β = J ∇F, so −d is a descent direction of F too."""
    if t.J == 0.0:
        return -np.inf
    return float(np.log(t.J) - t.log_beta / kappa)


def descent_direction(t: NavTerms, kappa: float) -> np.ndarray:
    """d = ∇J − (J/κ)∇log β, the gradient of φ up to its positive scalar factor c (module docstring)."""
    return t.grad_J - (t.J / kappa) * t.grad_log_beta


def gradient(t: NavTerms, kappa: float) -> np.ndarray:
    """∇φ = c·d with log c = log β − (1 + 1/κ) log(J^κ + β); exact, but c underflows to 0 for large N."""
    log_j = np.log(t.J) if t.J > 0.0 else -np.inf
    log_c = t.log_beta - (1.0 + 1.0 / kappa) * np.logaddexp(kappa * log_j, t.log_beta)
    return np.exp(log_c) * descent_direction(t, kappa)


def controls(t: NavTerms, robots: np.ndarray, p: NavParams) -> np.ndarray:
    """Steps u = −μ₀ d for ``robots`` (rows in the same order), each saturated at ``max_step_m``."""
    u = -p.gain * descent_direction(t, p.kappa)[np.asarray(robots, dtype=np.intp)]
    return saturate(u, p.max_step_m)


@dataclass(frozen=True, slots=True)
class SafeStep:
    """Steps for the controlled robots (rows in their order) and how many halvings they needed."""

    u_m: np.ndarray
    halvings: int


def safe_step(
    t: NavTerms,
    q_m: np.ndarray,
    radii_m: np.ndarray,
    target_m: np.ndarray,
    selves: np.ndarray,
    pairs: np.ndarray,
    robots: np.ndarray,
    p: NavParams,
    world: NavWorld,
) -> SafeStep:
    """u = −μ₀ d for ``robots``, saturated, then halved until it is safe and decreases φ (module docstring).

    ``t`` are the terms at ``q_m`` for ``selves`` and ``pairs`` (as from :func:`terms`); the planner knows the
    positions of the robots in ``selves`` and ``pairs`` only, and checks the step against those and ``world``.
    """
    robots = np.asarray(robots, dtype=np.intp)
    start = merit(t, p.kappa)
    if not math.isfinite(start):  # J = 0: already at a minimum, nothing decreases φ
        return SafeStep(np.zeros((robots.size, 2)), 0)
    # u = −μ₀ d saturated (:func:`controls`), on plain floats: the same operations as on the arrays.
    d = descent_direction(t, p.kappa)[robots].tolist()
    u = [saturated(-p.gain * dx, -p.gain * dy, p.max_step_m) for dx, dy in d]
    selves = np.asarray(selves, dtype=np.intp)
    pairs = np.asarray(pairs, dtype=np.intp).reshape(-1, 2)
    sl, pl = selves.tolist(), pairs.tolist()
    known = sorted({*sl, *pairs.ravel().tolist()})
    q = np.asarray(q_m, dtype=float)
    ql, rl = q.tolist(), np.asarray(radii_m, dtype=float).tolist()
    tx, ty = np.asarray(target_m, dtype=float).ravel().tolist()
    floats = _on_floats(len(sl), len(pl), world)
    rows = robots.tolist()
    candidates = _candidates(ql, rl, u, rows, known)  # for the longest steps: a superset for every halving
    for halvings in range(MAX_HALVINGS + 1):
        if _proximity_ok(ql, rl, u, rows, known, world, candidates):
            try:
                if floats:  # the same terms as below (FLOAT_PATH_MAX_SELVES), without building arrays
                    moved = list(ql)
                    for i, (ux, uy) in zip(rows, u, strict=True):
                        moved[i] = [ql[i][0] + ux, ql[i][1] + uy]
                    trial = _terms_floats(moved, rl, tx, ty, sl, pl, p, world, gradients=False)
                else:
                    moved_m = q.copy()
                    moved_m[robots] += u
                    trial = terms(moved_m, radii_m, target_m, selves, pairs, p, world, gradients=False)
                after = merit(trial, p.kappa)
            except CollisionError:
                after = np.inf
            if after < start:
                return SafeStep(np.array(u, dtype=float).reshape(-1, 2), halvings)
        u = [(0.5 * ux, 0.5 * uy) for ux, uy in u]
    return SafeStep(np.zeros((robots.size, 2)), MAX_HALVINGS + 1)


def saturated(ux: float, uy: float, max_len_m: float) -> tuple[float, float]:
    """One row ``(ux, uy)`` of :func:`saturate` on plain floats (the same operations, so the same bits)."""
    scale = min(1.0, max_len_m / max(math.sqrt(ux * ux + uy * uy), 1e-300))
    return (ux * scale, uy * scale)


def proximity_ok(
    q: np.ndarray, radii: np.ndarray, u: np.ndarray, robots: np.ndarray, known: np.ndarray, world: NavWorld
) -> bool:
    """Would every robot's shield leave its step unchanged against the bodies the planner knows (``known``, and
    the obstacles and edge of ``world``)?

    A pre-test skips the exact check where no body is near enough for the shield to bind: it can only shorten a
    step of length L towards a body closer than margin + L / share, or towards the disc edge closer than
    margin + L / share (shares from :mod:`~commnav_swarm.model.motion`). Plain floats: a robot sees a handful of
    bodies, where NumPy's fixed cost per call would dominate."""
    return _proximity_ok(
        np.asarray(q, dtype=float).tolist(),
        np.asarray(radii, dtype=float).tolist(),
        np.asarray(u, dtype=float).reshape(-1, 2).tolist(),
        np.asarray(robots, dtype=np.intp).ravel().tolist(),
        np.asarray(known, dtype=np.intp).ravel().tolist(),
        world,
    )


def _proximity_ok(
    ql: list[list[float]],
    rl: list[float],
    u: list,
    robots: list[int],
    known_l: list[int],
    world: NavWorld,
    candidates: list[list[Body]] | None = None,
) -> bool:
    """:func:`proximity_ok` on plain floats and index lists (rows of ``u`` are (ux, uy)).

    Each robot looks only at the known bodies that pass a bounding-box test (:func:`_candidates`): a body it
    leaves out is beyond the reach of the step (:func:`~commnav_swarm.model.motion.reach_m`), so it neither makes
    the robot "near" nor shortens its step, and the answer is the one a check against every known body gives —
    at a cost that grows with the bodies near each robot instead of with all of them. ``candidates``: those of
    steps at least as long in the same directions (a superset, so still exact: what :func:`safe_step` passes as it
    halves its steps); None: computed here."""
    statics = world.obstacle_discs
    cx0, cy0 = world._disc_center
    r_c = world.disc_radius_m
    if candidates is None:
        candidates = _candidates(ql, rl, u, robots, known_l)
    for (ux, uy), i, others in zip(u, robots, candidates, strict=True):
        length = math.sqrt(ux * ux + uy * uy)
        if length == 0.0:
            continue
        reach = reach_m(length)
        qx, qy = ql[i]
        ri = rl[i]
        # "not gap > reach" (not "gap <= reach"): an unknown (NaN) gap takes the exact check.
        near = not r_c - ri - math.hypot(qx - cx0, qy - cy0) > reach
        if not near:
            for ox, oy, ro in statics:
                if not math.hypot(ox - qx, oy - qy) - ro - ri > reach:
                    near = True
                    break
        if not near and not others:
            continue  # nothing within reach: the shield leaves this step as it is
        if not near:
            for ox, oy, ro in others:
                if not math.hypot(ox - qx, oy - qy) - ro - ri > reach:
                    near = True
                    break
        if near and shielded_step((qx, qy), ri, (ux, uy), others, statics, (cx0, cy0), r_c) != (ux, uy):
            return False
    return True


CANDIDATES_ALL_UP_TO = 16
"""Up to this many (robot, known body) pairs :func:`_candidates` keeps every known body (N = 4): the exact check
then looks at a handful of bodies, which costs less than testing them first."""
CANDIDATES_ON_ARRAYS = 256
"""From this many (robot, known body) pairs :func:`_candidates` runs its test on arrays (one NumPy pass instead of
a Python comparison per pair: ~10× faster at N = 64); below, on plain floats. Both keep the same bodies."""


Body = tuple[float, float, float]
"""A body the shield looks at: (x, y, radius)."""


def _candidates(
    ql: list[list[float]], rl: list[float], u: list, robots: list[int], known_l: list[int]
) -> list[list[Body]]:
    """Per robot (row of ``u``), the known bodies j ≠ i, in ``known_l`` order, that its shield may have to look at:
    those inside the step's reach box (:func:`~commnav_swarm.model.motion.reach_box_m`; NaN positions kept) — the
    bodies :func:`~commnav_swarm.model.motion.robots_within_reach` gives a robot, on arrays for many pairs."""
    if not known_l:
        return [[] for _ in robots]
    if len(robots) * len(known_l) <= CANDIDATES_ALL_UP_TO:  # a handful of bodies: the box test would cost more
        return [[(ql[j][0], ql[j][1], rl[j]) for j in known_l if j != i] for i in robots]
    if len(robots) * len(known_l) < CANDIDATES_ON_ARRAYS:
        known_q = [ql[j] for j in known_l]
        return [
            robots_within_reach(ql[i], rl[i], (ux, uy), i, known_l, known_q, rl)
            for (ux, uy), i in zip(u, robots, strict=True)
        ]
    q = np.array(ql, dtype=float)
    known = np.array(known_l, dtype=np.intp)
    rows = np.array(robots, dtype=np.intp)
    steps = np.array(u, dtype=float).reshape(-1, 2)
    length = np.sqrt(steps[:, 0] * steps[:, 0] + steps[:, 1] * steps[:, 1])
    box = reach_box_m(length, np.array(rl)[rows], max(rl[j] for j in known_l))[:, None]
    dx = np.abs(q[known, 0][None, :] - q[rows, 0][:, None])
    dy = np.abs(q[known, 1][None, :] - q[rows, 1][:, None])
    keep = ~((dx >= box) | (dy >= box)) & (known[None, :] != rows[:, None]) & (length[:, None] > 0.0)
    out: list[list[Body]] = [[] for _ in robots]
    hit_rows, hit_cols = np.nonzero(keep)
    for r, j in zip(hit_rows.tolist(), known[hit_cols].tolist(), strict=True):
        out[r].append((ql[j][0], ql[j][1], rl[j]))
    return out


def saturate(u: np.ndarray, max_len_m: float) -> np.ndarray:
    """Scale each row of ``u`` down to length ``max_len_m`` if longer; direction is kept."""
    length = np.sqrt((u * u).sum(axis=-1, keepdims=True))
    return u * np.minimum(1.0, max_len_m / np.maximum(length, 1e-300))
