"""The wireless channel: path loss, shadowing and Rician multipath (Eq. 9–10), SNR maps, packet-dropping receivers.

Average SNR of a link (Eq. 10), in dB::

    γ̄ = γ0 − 10 n_p log10(max(d, d0)) − Σ_o A_o [line of sight crosses obstacle o] + s(q)

The obstacle term is the paper's "sum of the degradations caused by the obstacles"; ``s(q)`` is an optional
zero-mean Gaussian field in dB with exponential spatial correlation (Gudmundson's model), sampled once per run by
circulant embedding. Base-station links use γ0 = ``gamma0_db`` and the field; robot–robot links use
``robot_gamma0_db`` and no field (the field is a map of positions relative to the fixed base).

The instantaneous SNR γ = γ̄·g, with g the power gain of a Rician channel of K-factor K normalised to E[g] = 1, has
exactly the pdf of Eq. 9: ``γ·2(K+1)/γ̄`` is non-central χ² with 2 degrees of freedom and non-centrality 2K.
``multipath`` chooses how g varies:

* ``static_field``: base links get one gain per map cell, fixed for the run (the "noisy map" of Fig. 5);
  robot–robot links draw per packet.
* ``per_packet``: every link draws afresh per packet and step, whatever the positions.
* ``sum_of_sinusoids`` (Clarke/Jakes): g = |h|² of a field that is a function of continuous position and time,

      h = √(K/(K+1)) e^{j k d_ab} + √(1/((K+1) M)) Σ_i exp(j (k u_i·q_a + k v_i·q_b + θ_i + 2π f_D cos β_i t))

  with k = 2π f_c / c, d_ab = ‖q_b − q_a‖ the line of sight between the link's ends, M = ``scatterers`` plane waves
  of equal power, directions u_i, v_i, phases θ_i and Doppler angles β_i uniform on [0, 2π), and t = step·dt_s.
  Averaged over the random waves E[g] = 1 and the line-of-sight to diffuse power ratio is exactly K, and the
  diffuse part at one end decorrelates with distance d as J0(k d) = J0(2π d/λ) (≈ 0 at 0.38 λ, 4.8 cm at
  2.4 GHz); in time, at a fixed place, as J0(2π f_D τ). Each wave's Doppler angle β_i is drawn independently of its
  arrival angle: the scatterers move, not the receiver (the receiver's own motion is already the change of q), and
  tying β_i to u_i would make the field a rigid copy of itself sliding along the x-axis. f_D = 0 gives a field
  that is static in time.

  *Base links*: one field per run, keyed by (seed, the base); q_a is the fixed base, so h is a map of the place q_b
  where a robot stands — every robot standing there sees the same channel, as with ``static_field``.
  *Robot–robot links* (two moving ends): one field per unordered link, keyed by (seed, lo, hi), evaluated at both
  ends' positions with q_a the lower-numbered robot. Its directions u_i (departure, at q_a) and v_i (arrival, at
  q_b) are independent, so moving one end by Δa and the other by Δb decorrelates the diffuse part as
  J0(k‖Δa‖)·J0(k‖Δb‖), the mobile-to-mobile correlation of Akki and Haber, and both directions of the link see the
  same value (reciprocity). Two robots moving together do not keep their fade, unlike a field of the displacement
  q_b − q_a would. Different links have independent fields (a simplification: two pairs occupying the same two
  spots would physically share one channel).

  The maps (:meth:`ChannelModel.true_map_db`) sample the field at the cell centres at t = 0; a 0.5 m map cannot
  resolve a pattern that decorrelates over centimetres, so ``knowledge = "exact"`` with this model believes those
  samples, not the field.

``nlos_k`` (optional): the K of a link whose straight line between its ends crosses an obstacle (see
:func:`link_k_factor`); unset, a link has the same K in an obstacle's shadow as in line of sight.

A per-packet draw is keyed by the unordered link and the step, so both directions of a link see the same SNR in a
step (the paper's footnote 2); every field is a pure function of its key, so any process that evaluates it agrees.

``receiver`` chooses what a receiver does with a packet:

* ``threshold`` (the paper's packet-dropping receiver): keeps a packet iff γ > γ_t (γ_r for robot–robot links), and
  what it keeps is exact.
* ``noise`` (communication noise, the paper's open problem): keeps every packet down to a hard floor γ_f
  (``noise_floor_db``: below it the receiver cannot detect the packet at all), and the measurement content of a
  kept packet is noisy, with a per-axis variance that grows as the received SNR falls,

      σ_c²(γ) = c / γ       (γ in linear units, c = ``noise_variance_at_0db_m2``, the variance at 0 dB),

  the law of a quantity sent over an additive white Gaussian noise channel (received noise power / signal power =
  1/γ, scaled to the quantity's units). With the default c = 10 m², σ_c is 1 m at γ_t = 10 dB, 0.32 m at 20 dB and
  0.1 m at 30 dB (the sensing noise at the sweet spot). See :mod:`commnav_swarm.model.comm_noise` for which
  content is noisy and how receivers weight it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cached_property, lru_cache
from typing import Protocol, runtime_checkable

import numpy as np

from commnav_swarm.model.keyed_random import Purpose, field_generator, link_id, normals

BASE_NODE = -1
"""Node id of the base station in link keys; robots are 0..N−1."""

SPEED_OF_LIGHT_M_S = 299_792_458.0

_MAP_CHUNK = 4096
"""Grid points per batch when a sum-of-sinusoids field is sampled onto the map (bounds the transient memory)."""


@dataclass(frozen=True, slots=True)
class ChannelParams:
    """Everything the channel needs; see the module docstring for the model."""

    base_m: tuple[float, float]
    workspace_radius_m: float
    gamma0_db: float
    robot_gamma0_db: float
    path_loss_exponent: float
    reference_distance_m: float
    obstacle_centers_m: tuple[tuple[float, float], ...]
    obstacle_radii_m: tuple[float, ...]
    obstacle_attenuation_db: tuple[float, ...]
    shadowing_sigma_db: float
    decorrelation_distance_m: float
    rician_k_base: float
    rician_k_robot: float
    multipath: str  # a name in MULTIPATH_MODELS, of a plugin, or module:attr (see MultipathModel)
    receiver: str  # a name in RECEIVERS, of a plugin, or module:attr (see ReceiverModel)
    carrier_hz: float
    doppler_hz: float
    scatterers: int
    dt_s: float
    base_threshold_db: float
    robot_threshold_db: float
    noise_floor_db: float
    noise_variance_at_0db_m2: float
    knowledge: str
    map_resolution_m: float
    nlos_k: float | None = None  # K of links whose line of sight crosses an obstacle; None: the link's own K


@dataclass(frozen=True, slots=True)
class Grid:
    """Square grid of cell centres covering [−R, R]²; ``axis_m[i]`` is the i-th centre on both axes."""

    axis_m: np.ndarray
    resolution_m: float

    @classmethod
    def covering(cls, radius_m: float, resolution_m: float) -> Grid:
        n = math.ceil(2.0 * radius_m / resolution_m)
        return cls(-radius_m + resolution_m * (np.arange(n) + 0.5), resolution_m)

    @property
    def points_m(self) -> np.ndarray:
        """All cell centres, shape (n, n, 2), indexed [row = y, column = x]."""
        xx, yy = np.meshgrid(self.axis_m, self.axis_m)
        return np.stack([xx, yy], axis=-1)

    def fractional_index(self, points_m: np.ndarray) -> np.ndarray:
        """(row, col) fractional indices of points, shape (2, P), for interpolation."""
        p = np.atleast_2d(points_m)
        origin = self.axis_m[0]
        return np.stack([(p[:, 1] - origin) / self.resolution_m, (p[:, 0] - origin) / self.resolution_m])

    def cell_index(self, points_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(row, col) of the cell containing each point, clipped to the grid."""
        f = np.rint(self.fractional_index(points_m)).astype(np.intp)
        n = self.axis_m.size - 1
        return np.clip(f[0], 0, n), np.clip(f[1], 0, n)


def correlated_shadowing_db(grid: Grid, sigma_db: float, decorrelation_m: float, seed: int) -> np.ndarray:
    """A zero-mean Gaussian field with covariance σ² exp(−d/d_c) on the grid (Gudmundson), by circulant embedding.

    The covariance is laid on a periodic grid twice the size, so its FFT is the spectrum of a circulant matrix; the
    real part of the FFT of √(spectrum)·complex white noise is then an exact sample (negative eigenvalues from the
    embedding are clipped to zero, a negligible error for d_c much smaller than the grid).
    """
    n = grid.axis_m.size
    if sigma_db == 0.0:
        return np.zeros((n, n))
    m = 2 * n
    lag = np.minimum(np.arange(m), m - np.arange(m)) * grid.resolution_m
    dist = np.hypot(lag[:, None], lag[None, :])
    spectrum = np.fft.fft2(sigma_db**2 * np.exp(-dist / decorrelation_m)).real
    rng = field_generator(seed, Purpose.SHADOWING_FIELD)
    white = rng.standard_normal((m, m)) + 1j * rng.standard_normal((m, m))
    field = np.fft.fft2(np.sqrt(np.clip(spectrum, 0.0, None) / (m * m)) * white)
    return field.real[:n, :n]


def rician_gain(k_factor: float, n1: np.ndarray | float, n2: np.ndarray | float) -> np.ndarray | float:
    """Unit-mean power gain |h|² of a Rician channel from two standard normals (Eq. 9 up to the mean γ̄).

    h = √(K/(K+1)) + (n1 + i n2)/√(2(K+1)); for K = 0 this is Rayleigh (exponential power gain). ``k_factor`` may
    be an array of one K per draw (see :func:`link_k_factor`).
    """
    los = (
        np.sqrt(k_factor / (k_factor + 1.0))
        if isinstance(k_factor, np.ndarray)
        else math.sqrt(k_factor / (k_factor + 1.0))
    )
    scale = 1.0 / (
        np.sqrt(2.0 * (k_factor + 1.0)) if isinstance(k_factor, np.ndarray) else math.sqrt(2.0 * (k_factor + 1.0))
    )
    return (los + scale * n1) ** 2 + (scale * n2) ** 2


def wave_number(carrier_hz: float) -> float:
    """k = 2π f_c / c = 2π/λ [rad/m]."""
    return 2.0 * math.pi * carrier_hz / SPEED_OF_LIGHT_M_S


def sum_of_sinusoids_waves(
    seed: int, a: int, b: int, scatterers: int, carrier_hz: float, doppler_hz: float
) -> np.ndarray:
    """The plane waves of one sum-of-sinusoids field (see the module docstring), shape (6, M).

    Rows: k cos u_i, k sin u_i (at end a), k cos v_i, k sin v_i (at end b) [rad/m], θ_i [rad], 2π f_D cos β_i
    [rad/s]. A pure function of (seed, a, b) and the parameters: drawn from a generator keyed by
    (seed, MULTIPATH_WAVES, a, b), always in the same order, so every process builds the same waves.
    """
    rng = field_generator(seed, Purpose.MULTIPATH_WAVES, a, b)
    u, v, theta, beta = rng.uniform(0.0, 2.0 * math.pi, (4, scatterers))
    k = wave_number(carrier_hz)
    omega = 2.0 * math.pi * doppler_hz * np.cos(beta)
    return np.stack([k * np.cos(u), k * np.sin(u), k * np.cos(v), k * np.sin(v), theta, omega])


def sum_of_sinusoids_field(
    waves: np.ndarray, k_factor: float, k_rad_m: float, a_m: np.ndarray, b_m: np.ndarray, t_s: float
) -> np.ndarray:
    """Complex gain h of a sum-of-sinusoids Rician field (Eq. 9 as a field) between ends ``a_m`` and ``b_m``.

    ``k_rad_m``: the wave number of the line-of-sight phase (the waves carry theirs). ``k_factor``: one K, or one per
    row (P,) (see :func:`link_k_factor`).

    ``waves``: one field (6, M) for every row, or one per row (P, 6, M); ``a_m``, ``b_m``: (P, 2) or (1, 2) for an
    end shared by every row (the base). Elementwise arithmetic and a sum along each row's waves only (no BLAS
    product), so a row's value does not depend on how many rows share the batch.
    """
    a = np.atleast_2d(a_m)
    b = np.atleast_2d(b_m)
    w = waves if waves.ndim == 3 else waves[None]
    at_a = w[:, 0] * a[:, :1] + w[:, 1] * a[:, 1:] + w[:, 4] + w[:, 5] * t_s  # (1, M) when a is the base
    phase = w[:, 2] * b[:, :1] + w[:, 3] * b[:, 1:] + at_a
    root = np.sqrt if isinstance(k_factor, np.ndarray) else math.sqrt
    diffuse = np.exp(1j * phase).sum(axis=1) / root((k_factor + 1.0) * w.shape[-1])
    rel = b - a
    los = root(k_factor / (k_factor + 1.0)) * np.exp(1j * k_rad_m * np.sqrt((rel * rel).sum(axis=-1)))
    return los + diffuse


def gain_db(h: np.ndarray) -> np.ndarray:
    """10 log10 |h|², floored far below any threshold so a perfect null stays finite."""
    return 10.0 * np.log10(np.maximum(h.real * h.real + h.imag * h.imag, 1e-300))


@lru_cache(maxsize=16)
def _obstacle_arrays(
    centers_m: tuple[tuple[float, float], ...], radii_m: tuple[float, ...], attenuation_db: tuple[float, ...]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The obstacles as read-only arrays — centres (1, M, 2), squared radii (1, M), attenuations (M,) — built once
    per geometry instead of from the parameters' tuples on every link batch."""
    arrays = (
        np.asarray(centers_m, dtype=float).reshape(1, -1, 2),
        np.square(radii_m)[None, :],
        np.asarray(attenuation_db, dtype=float),
    )
    for a in arrays:
        a.flags.writeable = False
    return arrays


def _obstacles(p: ChannelParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return _obstacle_arrays(p.obstacle_centers_m, p.obstacle_radii_m, p.obstacle_attenuation_db)


def los_blocked(a_m: np.ndarray, b_m: np.ndarray, p: ChannelParams) -> np.ndarray:
    """Whether the segment a→b crosses each obstacle's disc; a, b of shape (P, 2), result (P, obstacles)."""
    a_m = np.atleast_2d(np.asarray(a_m, dtype=float))
    b_m = np.atleast_2d(np.asarray(b_m, dtype=float))
    c, radii2, _ = _obstacles(p)  # (1, M, 2), (1, M)
    a = a_m[:, None, :]
    ab = (b_m - a_m)[:, None, :]
    len2 = np.maximum((ab * ab).sum(axis=-1), 1e-18)
    t = np.minimum(np.maximum(((c - a) * ab).sum(axis=-1) / len2, 0.0), 1.0)
    off = a + t[..., None] * ab - c
    return (off * off).sum(axis=-1) < radii2


def link_k_factor(k_factor: float, a_m: np.ndarray, b_m: np.ndarray, p: ChannelParams) -> float | np.ndarray:
    """The Rician K of links a→b whose line-of-sight K is ``k_factor``: with ``nlos_k`` unset, ``k_factor`` itself
    (the same K in an obstacle's shadow as in line of sight); otherwise one K per link (P,), ``nlos_k`` where the
    straight line between the ends crosses an obstacle (its direct path is blocked, the channel closer to
    Rayleigh) and ``k_factor`` elsewhere."""
    if p.nlos_k is None:
        return k_factor
    rows_a, rows_b = len(np.atleast_2d(a_m)), len(np.atleast_2d(b_m))
    n = rows_b if rows_a == 1 else rows_a  # a single a is shared by every row (the base)
    if not p.obstacle_centers_m:
        return np.full(n, float(k_factor))
    blocked = los_blocked(a_m, b_m, p).any(axis=1)
    return np.where(np.broadcast_to(blocked, (n,)), float(p.nlos_k), float(k_factor))


def los_attenuation_db(a_m: np.ndarray, b_m: np.ndarray, p: ChannelParams) -> np.ndarray:
    """Σ of obstacle attenuations whose disc the segment a→b crosses; a, b of shape (P, 2), result (P,)."""
    if not p.obstacle_centers_m:
        return np.zeros(len(a_m))
    blocked = los_blocked(a_m, b_m, p)
    # A plain row sum, not a BLAS product: its rounding must not depend on how many links share a batch.
    return (blocked * _obstacles(p)[2]).sum(axis=1)


class ChannelModel:
    """The true channel of one run (fields drawn once from the seed) and the map the nodes believe.

    Pure and deterministic: every process that builds it from the same scenario and seed gets identical fields.
    """

    def __init__(
        self,
        params: ChannelParams,
        seed: int,
        multipath: Callable[[], MultipathModel] | None = None,
        receiver: Callable[[ChannelParams], ReceiverModel] | None = None,
    ) -> None:
        """``multipath`` and ``receiver`` build the models ``params.multipath`` and ``params.receiver`` name (a
        class, or any factory); left out, the name must be a built-in (:data:`MULTIPATH_MODELS`,
        :data:`RECEIVERS`). A plugin's or a ``module:attr`` model is resolved outside the model, by
        :func:`commnav_swarm.plugins.model_factory`."""
        self.params = params
        self.seed = seed
        self.grid = Grid.covering(params.workspace_radius_m, params.map_resolution_m)
        self._believed_interpolator = None
        self.shadowing_db = correlated_shadowing_db(
            self.grid, params.shadowing_sigma_db, params.decorrelation_distance_m, seed
        )
        self._base = np.asarray(params.base_m, dtype=float)
        self._memo: tuple[tuple, tuple[np.ndarray, np.ndarray]] | None = None
        self.wave_number = wave_number(params.carrier_hz)
        self._waves: dict[tuple[int, int], np.ndarray] = {}
        self._pair_waves: tuple[tuple, np.ndarray, np.ndarray] | None = None
        self.multipath: MultipathModel = (multipath or _built_in(MULTIPATH_MODELS, "multipath", params.multipath))()
        self.receiver: ReceiverModel = (receiver or _built_in(RECEIVERS, "receiver", params.receiver))(params)

    @cached_property
    def multipath_db(self) -> np.ndarray:
        """10 log10 g of the base links at every cell centre, as the multipath model makes it (zero for per-packet
        and no multipath). Built on first use: nodes that plan with the map without multipath never need it."""
        return self.multipath.map_db(self)

    def waves(self, a: int, b: int) -> np.ndarray:
        """The plane waves of field (a, b), drawn once and kept: (0, 0) is the base field, (lo + 1, hi + 1) the
        robot–robot link lo < hi (key components must be non-negative)."""
        key = (a, b)
        found = self._waves.get(key)
        if found is None:
            p = self.params
            found = sum_of_sinusoids_waves(self.seed, a, b, p.scatterers, p.carrier_hz, p.doppler_hz)
            self._waves[key] = found
        return found

    def _base_field_db(self, points_m: np.ndarray, step: int) -> np.ndarray:
        """10 log10 g of the base links' sum-of-sinusoids field at ``points_m`` (P, 2) and ``step``."""
        p = self.params
        k = link_k_factor(p.rician_k_base, self._base[None], points_m, p)
        h = sum_of_sinusoids_field(self.waves(0, 0), k, self.wave_number, self._base[None], points_m, step * p.dt_s)
        return gain_db(h)

    def _robot_field_db(self, pairs: list[tuple[int, int]], a_m: np.ndarray, b_m: np.ndarray, step: int) -> np.ndarray:
        """10 log10 g of robot–robot links' sum-of-sinusoids fields, each evaluated with its lower-numbered end
        first, so both directions of a link see the same value."""
        key = tuple(pairs)
        if self._pair_waves is None or self._pair_waves[0] != key:  # the same pairs, step after step
            swap = np.array([i > j for i, j in pairs])[:, None]
            stacked = np.stack([self.waves(min(i, j) + 1, max(i, j) + 1) for i, j in pairs])
            self._pair_waves = (key, swap, stacked)
        _, swap, stacked = self._pair_waves
        a = np.atleast_2d(a_m)
        b = np.atleast_2d(b_m)
        p = self.params
        k = link_k_factor(p.rician_k_robot, a, b, p)
        h = sum_of_sinusoids_field(
            stacked, k, self.wave_number, np.where(swap, b, a), np.where(swap, a, b), step * p.dt_s
        )
        return gain_db(h)

    # --- average SNR (Eq. 10) -------------------------------------------------------------------------------

    def path_loss_db(self, d_m: np.ndarray) -> np.ndarray:
        """10 n_p log10(max(d, d0)): the distance-dependent part of Eq. 10 (d0 keeps it finite at the antenna)."""
        return 10.0 * self.params.path_loss_exponent * np.log10(np.maximum(d_m, self.params.reference_distance_m))

    def base_mean_snr_db(self, points_m: np.ndarray) -> np.ndarray:
        """γ̄_b of Eq. 10 at robot positions ``points_m`` (P, 2): path loss, obstacle shadowing and the field."""
        pts = np.atleast_2d(np.asarray(points_m, dtype=float))
        base = np.broadcast_to(self._base, pts.shape)
        rel = pts - base
        d = np.sqrt((rel * rel).sum(axis=-1))
        snr = self.params.gamma0_db - self.path_loss_db(d) - los_attenuation_db(base, pts, self.params)
        if self.params.shadowing_sigma_db > 0.0:
            from scipy import ndimage  # imported only when there is a field: it costs every process ~25 MB

            idx = self.grid.fractional_index(pts)
            snr += ndimage.map_coordinates(self.shadowing_db, idx, order=1, mode="nearest")
        return snr

    def robot_mean_snr_db(self, a_m: np.ndarray, b_m: np.ndarray) -> np.ndarray:
        """γ̄ of robot–robot links between rows of ``a_m`` and ``b_m`` (P, 2)."""
        a = np.atleast_2d(np.asarray(a_m, dtype=float))
        b = np.atleast_2d(np.asarray(b_m, dtype=float))
        rel = a - b
        d = np.sqrt((rel * rel).sum(axis=-1))
        return self.params.robot_gamma0_db - self.path_loss_db(d) - los_attenuation_db(a, b, self.params)

    # --- instantaneous SNR (Eq. 9) --------------------------------------------------------------------------

    def fading_db(self, node_a: int, node_b: int, step: int, k_factor: float) -> float:
        """10 log10 g of one per-packet Rician draw, keyed by the unordered link and the step."""
        lo, hi = link_id(node_a, node_b)
        n1, n2 = normals(self.seed, Purpose.FADING, lo, hi, step, 2)
        return 10.0 * math.log10(max(rician_gain(k_factor, n1, n2), 1e-300))

    def base_snr_db(self, robots: list[int], points_m: np.ndarray, step: int) -> tuple[np.ndarray, np.ndarray]:
        """(mean, instantaneous) SNR in dB of the links between the base and ``robots`` at ``points_m``.

        Both directions of a link in a step see the same value; the last query is memoised because the downlink
        of a step asks exactly what its uplink asked.
        """
        memo_key = (step, tuple(robots), np.asarray(points_m, dtype=float).tobytes())
        if self._memo is not None and self._memo[0] == memo_key:
            return self._memo[1]
        result = self._base_snr_db(robots, points_m, step)
        self._memo = (memo_key, result)
        return result

    def _base_snr_db(self, robots: list[int], points_m: np.ndarray, step: int) -> tuple[np.ndarray, np.ndarray]:
        mean = self.base_mean_snr_db(points_m)
        return mean, mean + self.multipath.base_db(self, robots, np.asarray(points_m, dtype=float), step)

    def robot_snr_db(
        self, pairs: list[tuple[int, int]], a_m: np.ndarray, b_m: np.ndarray, step: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """(mean, instantaneous) SNR in dB of robot–robot links ``pairs`` with endpoints ``a_m``, ``b_m``."""
        mean = self.robot_mean_snr_db(a_m, b_m)
        return mean, mean + self.multipath.robot_db(self, pairs, a_m, b_m, step)

    # --- maps -----------------------------------------------------------------------------------------------

    def mean_map_db(self) -> np.ndarray:
        """γ̄_b over the grid (no multipath): the map a base that cannot estimate multipath believes."""
        pts = self.grid.points_m.reshape(-1, 2)
        return self.base_mean_snr_db(pts).reshape(self.shadowing_db.shape)

    def true_map_db(self) -> np.ndarray:
        """The SNR a robot standing in each cell really has to the base (mean map plus :attr:`multipath_db`; for
        per-packet multipath this is the mean, since the instantaneous value changes every packet)."""
        return self.mean_map_db() + self.multipath_db

    def modelled_map_db(self) -> np.ndarray:
        """What a base can compute from the geometry alone (Section II: "by using the information of the
        obstacles"): path loss and the obstacles' losses, without the random shadowing field and the multipath."""
        return self.mean_map_db() - self.shadowing_db

    def believed_map_db(self) -> np.ndarray:
        """The map the base and robots plan with: the true map (``exact``) or the modelled map (``no_multipath``:
        neither the multipath nor the random shadowing field, which a base cannot know without measuring)."""
        return self.true_map_db() if self.params.knowledge == "exact" else self.modelled_map_db()

    def believed_snr_db(self, points_m: np.ndarray) -> np.ndarray:
        """The believed map at the cells holding ``points_m`` (P, 2): the SNR the nodes plan with there."""
        rows, cols = self.grid.cell_index(np.atleast_2d(np.asarray(points_m, dtype=float)))
        return self.believed_map_db()[rows, cols]

    def believed_snr_bilinear_db(self, points_m: np.ndarray) -> np.ndarray:
        """The believed map interpolated bilinearly between cell centres at ``points_m`` (P, 2) (held constant
        beyond the outer centres): a continuous map, for controllers that differentiate it."""
        if self._believed_interpolator is None:
            from scipy.interpolate import RegularGridInterpolator  # only for controllers that ask

            axis = self.grid.axis_m
            self._believed_interpolator = RegularGridInterpolator(
                (axis, axis), self.believed_map_db(), method="linear", bounds_error=False, fill_value=None
            )
        pts = np.atleast_2d(np.asarray(points_m, dtype=float))
        lo, hi = self.grid.axis_m[0], self.grid.axis_m[-1]
        return self._believed_interpolator(np.clip(pts[:, ::-1], lo, hi))  # the map is indexed [y, x]


def delivered(snr_db: np.ndarray | float, threshold_db: float) -> np.ndarray | bool:
    """Packet-dropping receiver: a packet survives iff its instantaneous SNR exceeds the threshold (Eq. 11)."""
    return np.asarray(snr_db) > threshold_db


# --- multipath models and receivers: the protocols, and the built-ins registered by name --------------------------


@runtime_checkable
class MultipathModel(Protocol):
    """How the Rician gain g of Eq. 9 varies (``channel.multipath``): given a batch of links, both ends' positions
    and the step, the gain of each link in dB (10 log10 g, g of unit mean) that the channel adds to its mean SNR.

    ``ch`` is the run's :class:`ChannelModel` (its ``seed``, ``params`` and ``grid``). Every method is vectorised
    over the batch and must be a pure function of the seed, the links, the positions and the step (draw with
    :mod:`commnav_swarm.model.keyed_random`), so every process that evaluates a link agrees, whatever else it
    evaluated before. A model is a class built with no arguments, one per channel; a class that subclasses this
    protocol inherits the attributes' defaults.
    """

    per_packet: bool = False
    """Whether a base link's gain is a fresh draw per packet and step, keyed by the link (True), rather than a
    function of where the robot stands (False: every robot at one place and step sees one gain, and ``base_db``
    does not read ``robots``). A site survey (``knowledge = "learned"``) measures a model of position where it
    stands, and draws gains of its own for a per-packet one; the true map holds 0 dB for a per-packet model."""

    def map_db(self, ch: ChannelModel) -> np.ndarray:
        """The base links' gain at every cell centre of ``ch.grid`` at step 0, (n, n) indexed [row = y, col = x]:
        the multipath part of the true map (zeros for a per-packet model: its mean)."""
        ...

    def base_db(self, ch: ChannelModel, robots: Sequence[int], points_m: np.ndarray, step: int) -> np.ndarray:
        """The gains (P,) of the links between the base and ``robots`` standing at ``points_m`` (P, 2)."""
        ...

    def robot_db(
        self, ch: ChannelModel, pairs: Sequence[tuple[int, int]], a_m: np.ndarray, b_m: np.ndarray, step: int
    ) -> np.ndarray:
        """The gains (P,) of robot–robot links ``pairs`` (i, j) with ends at ``a_m`` and ``b_m`` (P, 2); both
        directions of a link must see one value."""
        ...


@runtime_checkable
class ReceiverModel(Protocol):
    """What a receiver does with a packet (``channel.receiver``); a class built with the channel's
    :class:`ChannelParams`. Pure functions of their arguments, like a :class:`MultipathModel`."""

    def floor_db(self, threshold_db: float) -> float:
        """The SNR a packet must exceed to be kept, on a link whose planning threshold is ``threshold_db``."""
        ...

    def delivered(self, snr_db: np.ndarray | float, threshold_db: float) -> np.ndarray | bool:
        """Whether packets received at ``snr_db`` are kept, on a link of planning threshold ``threshold_db``."""
        ...

    def noise_variance_m2(self, snr_db: float) -> float:
        """Per-axis variance of the noise on a kept packet's measurement content at ``snr_db`` (0: exact)."""
        ...


class NoMultipath:
    """No fading: the instantaneous SNR is the mean of Eq. 10."""

    per_packet = False

    def map_db(self, ch: ChannelModel) -> np.ndarray:
        n = ch.grid.axis_m.size
        return np.zeros((n, n))

    def base_db(self, ch: ChannelModel, robots: Sequence[int], points_m: np.ndarray, step: int) -> np.ndarray:
        return np.zeros(len(np.atleast_2d(points_m)))

    def robot_db(self, ch: ChannelModel, pairs: Sequence[tuple[int, int]], a_m, b_m, step: int) -> np.ndarray:
        return np.zeros(len(pairs))


class PerPacket(NoMultipath):
    """A fresh Rician draw (Eq. 9) per packet and step on every link."""

    per_packet = True

    def base_db(self, ch: ChannelModel, robots: Sequence[int], points_m: np.ndarray, step: int) -> np.ndarray:
        k = np.broadcast_to(link_k_factor(ch.params.rician_k_base, ch._base[None], points_m, ch.params), len(robots))
        return np.array([ch.fading_db(BASE_NODE, j, step, float(kj)) for j, kj in zip(robots, k, strict=True)])

    def robot_db(self, ch: ChannelModel, pairs: Sequence[tuple[int, int]], a_m, b_m, step: int) -> np.ndarray:
        k = np.broadcast_to(link_k_factor(ch.params.rician_k_robot, a_m, b_m, ch.params), len(pairs))
        return np.array([ch.fading_db(i, j, step, float(kj)) for (i, j), kj in zip(pairs, k, strict=True)])


class StaticField(PerPacket):
    """Base links: one Rician gain per map cell, fixed for the run (the "noisy map" of Fig. 5); robot–robot links
    draw per packet."""

    per_packet = False

    def map_db(self, ch: ChannelModel) -> np.ndarray:
        n = ch.grid.axis_m.size
        rng = field_generator(ch.seed, Purpose.MULTIPATH_FIELD)
        pts = ch.grid.points_m.reshape(-1, 2)
        k = link_k_factor(ch.params.rician_k_base, ch._base[None], pts, ch.params)
        k = k.reshape(n, n) if isinstance(k, np.ndarray) else k
        gain = rician_gain(k, rng.standard_normal((n, n)), rng.standard_normal((n, n)))
        return 10.0 * np.log10(np.maximum(gain, 1e-300))

    def base_db(self, ch: ChannelModel, robots: Sequence[int], points_m: np.ndarray, step: int) -> np.ndarray:
        rows, cols = ch.grid.cell_index(np.atleast_2d(points_m))
        return ch.multipath_db[rows, cols]


class SumOfSinusoids:
    """Clarke/Jakes fields of continuous position and time (module docstring)."""

    per_packet = False

    def map_db(self, ch: ChannelModel) -> np.ndarray:
        n = ch.grid.axis_m.size
        pts = ch.grid.points_m.reshape(-1, 2)
        chunks = [ch._base_field_db(pts[i : i + _MAP_CHUNK], 0) for i in range(0, len(pts), _MAP_CHUNK)]
        return np.concatenate(chunks).reshape(n, n)

    def base_db(self, ch: ChannelModel, robots: Sequence[int], points_m: np.ndarray, step: int) -> np.ndarray:
        return ch._base_field_db(points_m, step)

    def robot_db(self, ch: ChannelModel, pairs: Sequence[tuple[int, int]], a_m, b_m, step: int) -> np.ndarray:
        return ch._robot_field_db(list(pairs), a_m, b_m, step)


class ThresholdReceiver:
    """The paper's packet-dropping receiver: a packet survives iff its SNR exceeds the threshold (Eq. 11), and what
    survives is exact."""

    def __init__(self, params: ChannelParams) -> None:
        self.params = params

    def floor_db(self, threshold_db: float) -> float:
        """The SNR a packet must exceed to be kept, on a link whose planning threshold is ``threshold_db``."""
        return threshold_db

    def delivered(self, snr_db: np.ndarray | float, threshold_db: float) -> np.ndarray | bool:
        return delivered(snr_db, self.floor_db(threshold_db))

    def noise_variance_m2(self, snr_db: float) -> float:
        """Per-axis variance of the noise on a kept packet's measurement content: none."""
        return 0.0


class NoiseReceiver(ThresholdReceiver):
    """Communication-noise receiver: keeps packets down to the hard floor ``noise_floor_db`` whatever the link's
    threshold; their measurement content carries noise of variance σ_c²(γ) = c / γ (module docstring)."""

    def floor_db(self, threshold_db: float) -> float:
        return self.params.noise_floor_db

    def noise_variance_m2(self, snr_db: float) -> float:
        return self.params.noise_variance_at_0db_m2 * 10.0 ** (-snr_db / 10.0)


MULTIPATH_MODELS: dict[str, Callable[[], MultipathModel]] = {
    "none": NoMultipath,
    "static_field": StaticField,
    "per_packet": PerPacket,
    "sum_of_sinusoids": SumOfSinusoids,
}
"""The built-in multipath models by name (``channel.multipath``): the one place they are registered. Installed
packages add more by entry point and a scenario may name a user's ``module:attr`` (:mod:`commnav_swarm.plugins`)."""

RECEIVERS: dict[str, Callable[[ChannelParams], ReceiverModel]] = {
    "threshold": ThresholdReceiver,
    "noise": NoiseReceiver,
}
"""The built-in receivers by name (``channel.receiver``), each built with the channel's parameters; installed
packages and ``module:attr`` add more as for :data:`MULTIPATH_MODELS`."""


def _built_in(table: dict[str, Callable], field: str, name: str) -> Callable:
    """The built-in ``table[name]``; ValueError naming the field for a name that needs the plugin registry."""
    try:
        return table[name]
    except KeyError:
        raise ValueError(
            f"channel.{field} {name!r} is not a built-in ({', '.join(table)}): build the channel with its factory "
            "from commnav_swarm.plugins.model_factory"
        ) from None
