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
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np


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

    def __post_init__(self) -> None:
        object.__setattr__(self, "_static_centers", np.vstack([self.obstacle_centers_m, self.disc_center_m]))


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
    nb = np.asarray(neighbours, dtype=np.intp)
    return np.stack([np.full(nb.size, robot, dtype=np.intp), nb], axis=1)


def terms(
    q_m: np.ndarray,
    radii_m: np.ndarray,
    target_m: np.ndarray,
    selves: np.ndarray,
    pairs: np.ndarray,
    p: NavParams,
    world: NavWorld,
) -> NavTerms:
    """J, log β and gradients (Eq. 12–15, 17, 18) for robot positions ``q_m`` (N, 2).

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
    grad_J = np.zeros((n, 2))
    grad_lb = np.zeros((n, 2))
    qs = q[selves]
    rs = r[selves]

    # Sweet-spot term of J (Eq. 14): Σ (‖q_j − x‖ − r_s)²; its gradient is taken as 0 at the target itself.
    rel = qs - target_m
    dist = np.sqrt((rel * rel).sum(axis=1))
    err = dist - p.sweet_spot_radius_m
    J = float(err @ err)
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
        # Per pair: ∇ log β_ij = 2 (q_i − q_j)/β_ij and ∇g_ij = g'(r)(q_i − q_j)/r, added to i, subtracted from j.
        w_lb = 2.0 / beta_p
        w_g = -3.0 * p.a * short * short / dp
        for out, w in ((grad_lb, w_lb), (grad_J, w_g)):
            for axis, rel_axis in ((0, rx), (1, ry)):
                v = w * rel_axis
                out[:, axis] += np.bincount(pi, v, minlength=n) - np.bincount(pj, v, minlength=n)
    return NavTerms(J, log_beta, grad_J, grad_lb)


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


def saturate(u: np.ndarray, max_len_m: float) -> np.ndarray:
    """Scale each row of ``u`` down to length ``max_len_m`` if longer; direction is kept."""
    length = np.sqrt((u * u).sum(axis=-1, keepdims=True))
    return u * np.minimum(1.0, max_len_m / np.maximum(length, 1e-300))
