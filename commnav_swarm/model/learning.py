"""A learned SNR map: path loss fitted by least squares, shadowing by kriging, multipath as the nugget.

The base's model of its links (Eq. 10, after Malmirchegini & Mostofi, "On the spatial predictability of
communication channels", IEEE TWC 2012), in dB::

    γ(q) = γ0 − 10 n_p log10(max(‖q − q_b‖, d0)) − Σ_o A_o [line of sight crosses obstacle o] + s(q) + m(q)

* **Trend.** γ0, n_p and the obstacle losses A_o are fitted by bounded linear least squares
  (:func:`fit_path_loss`, ``scipy.optimize.lsq_linear``; n_p ≥ 0, A_o ≥ 0) on the measured SNRs. The obstacles'
  positions and sizes are the geometry every node already plans with; only their losses are learned, and an
  obstacle whose shadow holds fewer than :data:`MIN_SHADOW_SAMPLES` samples keeps A_o = 0 (nothing measured there).
* **Shadowing** s: a zero-mean Gaussian field with exponential covariance σ² exp(−h/d_c), and **multipath** m
  its nugget τ² (uncorrelated from one place to the next at map scale). σ², d_c and τ² are fitted
  (``scipy.optimize.least_squares``) to the empirical semivariogram of the trend's residuals
  (:func:`empirical_variogram`, :func:`fit_variogram`).
* **Prediction** (:class:`LearnedMap`): simple kriging of the residuals (Cholesky, ``scipy.linalg.cho_factor`` /
  ``cho_solve``) gives the mean of γ̄ = trend + s at every map cell and its variance; the believed map is that mean,
  and σ(q) is the kriging standard deviation of γ̄ — the uncertainty of the map, without the multipath, which no
  map predicts (the paper's safe region is a region of the mean SNR γ̄ too). Kriging uses the
  :data:`NEIGHBOURS` samples nearest to each :data:`TILE_M` tile of the map (a moving neighbourhood), so the cost
  per map is bounded whatever the number of samples.

Samples (:class:`SampleBank`) are aggregated per map cell (count, summed position and SNR), and each occupied cell
is one observation — in the fit and in kriging, whatever its count: a robot that stands still sends hundreds of
packets from one spot, and with multipath that is static in time they all carry the same fade, so they are not
independent (weighting by count made the map worse as a run went on). The data a prediction needs are bounded by
coarsening the cells (merged 2×2 at a time) until at most ``max_samples`` remain; an aggregate of n cells carries
the nugget τ²/n. Everything here is deterministic
arithmetic on its inputs, so any process that is given the same samples predicts the same map.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from functools import cached_property, lru_cache

import numpy as np

from commnav_swarm.model.channel import (
    ChannelModel,
    ChannelParams,
    Grid,
    link_k_factor,
    los_attenuation_db,
    rician_gain,
)
from commnav_swarm.model.keyed_random import Purpose, field_generator

NEIGHBOURS = 40
"""Samples in each tile's kriging neighbourhood: the cost of a map is O(tiles · NEIGHBOURS³)."""
TILE_M = 6.0
"""Side of the square tiles that share one kriging neighbourhood [m] (twice the indoor decorrelation distance)."""
MIN_SHADOW_SAMPLES = 3
"""An obstacle's loss A_o is fitted only when at least this many samples lie in its shadow."""
VARIOGRAM_POINTS = 800
"""At most this many aggregated samples enter the empirical variogram (≈ 320 000 pairs)."""
VARIOGRAM_BINS = 20
MIN_PAIRS_PER_BIN = 30
VARIOGRAM_MAX_LAG_M = 20.0
"""The empirical variogram's bins span lags up to this (or half the largest pair distance, if shorter): 1 m bins
resolve decorrelation distances of a few metres (3.09 m indoors); beyond ~20 m the trend explains the rest."""
MAX_PATH_LOSS_EXPONENT = 10.0
MAX_OBSTACLE_LOSS_DB = 100.0
_JITTER_DB2 = 1e-6
"""Added to the kriging matrix's diagonal, so that two samples at one place keep it positive definite."""


# --- the trend: path loss and obstacle losses ------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class PathLossFit:
    """γ0 [dB], n_p and the losses A_o [dB] of every obstacle (0 where none was learned)."""

    gamma0_db: float
    path_loss_exponent: float
    attenuation_db: tuple[float, ...]


def shadow_indicators(params: ChannelParams, points_m: np.ndarray) -> np.ndarray:
    """(P, M): 1 where the line of sight from the base to the point crosses obstacle o (the geometry of
    :func:`~commnav_swarm.model.channel.los_attenuation_db`, one obstacle at a time with unit loss)."""
    pts = np.atleast_2d(np.asarray(points_m, dtype=float))
    base = np.broadcast_to(np.asarray(params.base_m, dtype=float), pts.shape)
    cols = []
    for c, r in zip(params.obstacle_centers_m, params.obstacle_radii_m, strict=True):
        one = dataclasses.replace(
            params, obstacle_centers_m=(c,), obstacle_radii_m=(r,), obstacle_attenuation_db=(1.0,)
        )
        cols.append(los_attenuation_db(base, pts, one))
    return np.stack(cols, axis=1) if cols else np.zeros((len(pts), 0))


def log_distance(params: ChannelParams, points_m: np.ndarray) -> np.ndarray:
    """10 log10(max(‖q − q_b‖, d0)) at every point (the regressor of n_p)."""
    rel = np.atleast_2d(np.asarray(points_m, dtype=float)) - np.asarray(params.base_m, dtype=float)
    d = np.sqrt((rel * rel).sum(axis=-1))
    return 10.0 * np.log10(np.maximum(d, params.reference_distance_m))


def trend_db(fit: PathLossFit, params: ChannelParams, points_m: np.ndarray) -> np.ndarray:
    """γ0 − 10 n_p log10 d − Σ_o A_o b_o(q): the fitted trend at every point."""
    out = fit.gamma0_db - fit.path_loss_exponent * log_distance(params, points_m)
    if fit.attenuation_db:
        out = out - (shadow_indicators(params, points_m) * np.asarray(fit.attenuation_db)).sum(axis=1)
    return out


def fit_path_loss(
    params: ChannelParams, points_m: np.ndarray, snr_db: np.ndarray, weights: np.ndarray | None = None
) -> PathLossFit:
    """γ0, n_p and the obstacle losses by weighted, bounded least squares (module docstring).

    ``weights``: samples per row (an aggregate of n samples weighs n); n_p is kept in [0, 10] and A_o in
    [0, 100] dB, so a handful of samples cannot make an obstacle amplify the signal.
    """
    from scipy.optimize import lsq_linear

    pts = np.atleast_2d(np.asarray(points_m, dtype=float))
    y = np.asarray(snr_db, dtype=float)
    w = np.sqrt(np.ones(len(y)) if weights is None else np.asarray(weights, dtype=float))
    shadows = shadow_indicators(params, pts)
    learnable = np.flatnonzero(shadows.sum(axis=0) >= MIN_SHADOW_SAMPLES)
    X = np.column_stack([np.ones(len(y)), -log_distance(params, pts), -shadows[:, learnable]])
    lower = np.r_[-np.inf, 0.0, np.zeros(learnable.size)]
    upper = np.r_[np.inf, MAX_PATH_LOSS_EXPONENT, np.full(learnable.size, MAX_OBSTACLE_LOSS_DB)]
    sol = lsq_linear(X * w[:, None], y * w, bounds=(lower, upper), method="bvls")
    losses = np.zeros(shadows.shape[1])
    losses[learnable] = sol.x[2:]
    return PathLossFit(float(sol.x[0]), max(0.0, float(sol.x[1])), tuple(max(0.0, float(a)) for a in losses))


# --- the residual field: variogram and covariance ----------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Covariance:
    """Exponential covariance of the shadowing, σ² exp(−h/d_c), and the nugget τ² of the multipath [dB², m]."""

    sill_db2: float
    decorrelation_m: float
    nugget_db2: float

    def of(self, h_m: np.ndarray) -> np.ndarray:
        return self.sill_db2 * np.exp(-np.asarray(h_m) / self.decorrelation_m)


def empirical_variogram(
    points_m: np.ndarray, residuals_db: np.ndarray, bins: int = VARIOGRAM_BINS
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(lag [m], semivariance [dB²], pairs) per distance bin: γ(h) = ½ mean (r_i − r_j)² over pairs at lag h, for
    lags up to :data:`VARIOGRAM_MAX_LAG_M` or half the largest pair distance (where a bin still has pairs spread
    over the area), whichever is shorter."""
    from scipy.spatial.distance import pdist

    pts = np.atleast_2d(np.asarray(points_m, dtype=float))
    r = np.asarray(residuals_db, dtype=float)
    h = pdist(pts)
    g = 0.5 * pdist(r[:, None], "sqeuclidean")
    if h.size == 0:
        return np.zeros(0), np.zeros(0), np.zeros(0, dtype=np.int64)
    edges = np.linspace(0.0, min(VARIOGRAM_MAX_LAG_M, 0.5 * float(h.max())), bins + 1)
    which = np.digitize(h, edges[1:-1])
    keep = h <= edges[-1]
    counts = np.bincount(which[keep], minlength=bins)
    sums = np.bincount(which[keep], weights=g[keep], minlength=bins)
    lags = np.bincount(which[keep], weights=h[keep], minlength=bins)
    ok = counts > 0
    return lags[ok] / counts[ok], sums[ok] / counts[ok], counts[ok]


def fit_variogram(
    lags_m: np.ndarray,
    semivariance_db2: np.ndarray,
    pairs: np.ndarray,
    variance_db2: float,
    min_range_m: float,
    max_range_m: float,
) -> Covariance:
    """τ² + σ²(1 − exp(−h/d_c)) fitted to an empirical variogram by least squares with Cressie's weights
    N(h)/γ(h)² (``scipy.optimize.least_squares``, bounded: τ², σ² in [0, 4 var], d_c in [min_range, max_range]).

    ``min_range_m`` is the variogram's lag resolution: a correlation that decays within it cannot be told from the
    nugget by these data, so a fit that ends at that bound is all nugget. Bins with fewer than
    :data:`MIN_PAIRS_PER_BIN` pairs are left out (the usual rule of thumb for a usable lag); with fewer than three
    bins left the residual variance is all nugget.
    """
    v = max(float(variance_db2), 1e-6)
    usable = np.asarray(pairs) >= MIN_PAIRS_PER_BIN
    lags_m, semivariance_db2, pairs = lags_m[usable], semivariance_db2[usable], np.asarray(pairs)[usable]
    if len(lags_m) < 3:
        return Covariance(0.0, min_range_m, v)
    from scipy.optimize import least_squares

    n = np.asarray(pairs, dtype=float)

    def residual(x: np.ndarray) -> np.ndarray:
        nugget, sill, rng = x
        model = nugget + sill * (1.0 - np.exp(-lags_m / rng))
        return np.sqrt(n) * (semivariance_db2 / np.maximum(model, 1e-3 * v) - 1.0)

    x0 = np.array([0.5 * v, 0.5 * v, float(np.clip(0.25 * max_range_m, min_range_m, max_range_m))])
    sol = least_squares(residual, x0, bounds=([0.0, 0.0, min_range_m], [4 * v, 4 * v, max_range_m]))
    nugget, sill, rng = (float(a) for a in sol.x)
    if rng <= min_range_m * (1.0 + 1e-3):  # decays within one lag bin: indistinguishable from the nugget
        return Covariance(0.0, min_range_m, nugget + sill)
    return Covariance(sill, rng, nugget)


# --- samples ----------------------------------------------------------------------------------------------------


_EMPTY_CELL = (0.0, 0.0, 0.0, 0.0)


@dataclass
class SampleBank:
    """Every SNR sample the base holds, aggregated per map cell: count, Σx, Σy, Σ SNR (dB) — in insertion order of
    the cells, so that any process that adds the same samples in the same order holds the same bank."""

    grid: Grid
    cells: dict[tuple[int, int], tuple[float, float, float, float]] = field(default_factory=dict)

    def add(self, points_m: np.ndarray, snr_db: np.ndarray) -> None:
        """Add samples to this bank in place (building a bank no one else holds yet; see :meth:`added`)."""
        self.cells = self.added(points_m, snr_db).cells

    def added(self, points_m: np.ndarray, snr_db: np.ndarray) -> SampleBank:
        """A new bank holding these samples too, this one unchanged (copy-on-write: the cell table is copied, and
        the cells the samples fall in get new sums; the sums of the others are shared, and never changed)."""
        cells = dict(self.cells)
        pts = np.atleast_2d(np.asarray(points_m, dtype=float))
        rows, cols = self.grid.cell_index(pts)
        for r, c, p, y in zip(rows.tolist(), cols.tolist(), pts.tolist(), np.asarray(snr_db, float).tolist(),
                              strict=True):  # fmt: skip
            n, sx, sy, sv = cells.get((r, c), _EMPTY_CELL)
            cells[(r, c)] = (n + 1.0, sx + p[0], sy + p[1], sv + y)
        return SampleBank(self.grid, cells)

    @property
    def total(self) -> int:
        return int(sum(c[0] for c in self.cells.values()))

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(mean positions (C, 2), mean SNR (C,), counts (C,)) of the occupied cells, in cell order (row, col)."""
        keys = sorted(self.cells)
        data = np.array([self.cells[k] for k in keys], dtype=float).reshape(-1, 4)
        n = data[:, 0]
        return data[:, 1:3] / n[:, None], data[:, 3] / n, n


def coarsen(
    points_m: np.ndarray, values: np.ndarray, counts: np.ndarray, cell_m: float, max_samples: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Merge samples into square bins of ``cell_m`` · 2^m (the smallest m leaving at most ``max_samples``),
    averaging positions and values weighted by count; bins in (row, col) order."""
    pts, vals, n = points_m, values, counts
    size = cell_m
    while len(vals) > max_samples:
        size *= 2.0
        idx = np.floor(points_m / size).astype(np.int64)
        keys, inverse = np.unique(idx, axis=0, return_inverse=True)
        inverse = inverse.reshape(-1)
        n = np.bincount(inverse, weights=counts, minlength=len(keys))
        pts = np.stack([np.bincount(inverse, weights=counts * points_m[:, i], minlength=len(keys)) for i in (0, 1)],
                       axis=1) / n[:, None]  # fmt: skip
        vals = np.bincount(inverse, weights=counts * values, minlength=len(keys)) / n
    return pts, vals, n


def survey_points_m(params: ChannelParams, n: int, seed: int) -> np.ndarray:
    """``n`` site-survey positions uniform over the workspace outside the obstacles (rejection sampling from a
    generator keyed by (seed, SITE_SURVEY): the same survey in every process)."""
    rng = field_generator(seed, Purpose.SITE_SURVEY)
    R = params.workspace_radius_m
    centres = np.asarray(params.obstacle_centers_m, dtype=float).reshape(-1, 2)
    radii = np.asarray(params.obstacle_radii_m, dtype=float)
    found: list[np.ndarray] = []
    have = 0
    while have < n:
        p = rng.uniform(-R, R, (2 * (n - have) + 8, 2))
        ok = np.hypot(p[:, 0], p[:, 1]) < R
        if len(centres):
            ok &= (np.linalg.norm(p[:, None, :] - centres[None], axis=-1) > radii[None]).all(axis=1)
        found.append(p[ok][: n - have])
        have += len(found[-1])
    return np.concatenate(found) if found else np.zeros((0, 2))


def survey_snr_db(channel: ChannelModel, points_m: np.ndarray, seed: int) -> np.ndarray:
    """The SNR a site survey measures at ``points_m``: the true channel with its multipath (Eq. 9–10) — the
    multipath model's value at each point (a model whose
    :attr:`~commnav_swarm.model.channel.MultipathModel.per_packet` is set draws a fresh Rician gain per point
    instead, keyed by (seed, SITE_SURVEY_FADING))."""
    pts = np.atleast_2d(np.asarray(points_m, dtype=float))
    mean = channel.base_mean_snr_db(pts)
    if channel.multipath.per_packet:
        rng = field_generator(seed, Purpose.SITE_SURVEY_FADING)
        k = link_k_factor(channel.params.rician_k_base, np.asarray([channel.params.base_m]), pts, channel.params)
        g = rician_gain(k, rng.standard_normal(len(pts)), rng.standard_normal(len(pts)))
        return mean + 10.0 * np.log10(np.maximum(g, 1e-300))
    return mean + channel.multipath.base_db(channel, [], pts, 0)


def censored_mean_db(mean_db: np.ndarray, sd_db: np.ndarray, threshold_db: float) -> np.ndarray:
    """E[γ | γ < γ_t] for γ ~ N(mean, sd²): the truncated normal's mean, mean − sd φ(α)/Φ(α), α = (γ_t − mean)/sd —
    what a lost packet says about the SNR where it was sent, under the current prediction."""
    from scipy.special import log_ndtr

    mu = np.asarray(mean_db, dtype=float)
    sd = np.maximum(np.asarray(sd_db, dtype=float), 1e-9)
    a = (threshold_db - mu) / sd
    log_pdf = -0.5 * a * a - 0.5 * math.log(2.0 * math.pi)
    return mu - sd * np.exp(log_pdf - log_ndtr(a))


@lru_cache(maxsize=4)
def _grid_regressors(params: ChannelParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The map's cell centres (n², 2) and their trend regressors (log distance, shadow indicators): the same for
    every refit of a run, so computed once per process."""
    grid = Grid.covering(params.workspace_radius_m, params.map_resolution_m)
    pts = grid.points_m.reshape(-1, 2)
    return pts, log_distance(params, pts), shadow_indicators(params, pts)


def _distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """‖a − b‖ over the last axis, broadcast."""
    d = a - b
    return np.sqrt(d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1])


# --- the prediction ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class LearnedMap:
    """Trend + kriged shadowing from bounded data: everything a node needs to predict the map (module docstring).

    ``points_m`` (S, 2), ``residual_db`` (S,): the aggregated samples' residuals from the trend; ``counts`` (S,):
    how many map cells each aggregates (its nugget is τ²/n).
    """

    params: ChannelParams
    fit: PathLossFit
    covariance: Covariance
    points_m: np.ndarray
    residual_db: np.ndarray
    counts: np.ndarray

    @cached_property
    def noise_db2(self) -> np.ndarray:
        """Each aggregate's nugget τ²/n [dB²]."""
        return self.covariance.nugget_db2 / np.asarray(self.counts, dtype=float)

    def predict(self, points_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(mean of γ̄ [dB], kriging standard deviation [dB]) at ``points_m`` (P, 2)."""
        pts = np.atleast_2d(np.asarray(points_m, dtype=float))
        mean, var = self._krige(pts)
        return trend_db(self.fit, self.params, pts) + mean, np.sqrt(var)

    def _krige(self, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Simple kriging of the residuals at ``pts``: per tile, the weights K⁻¹c of its neighbourhood give the mean
        c·K⁻¹r and the variance σ² − c·K⁻¹c. Tiles are solved as one batch (NumPy's stacked solve): many small
        LAPACK calls one by one cost far more in call and thread overhead than the arithmetic."""
        cov = self.covariance
        mean = np.zeros(len(pts))
        var = np.full(len(pts), cov.sill_db2)
        S = len(self.residual_db)
        if S == 0 or cov.sill_db2 <= 0.0 or len(pts) == 0:
            return mean, var
        from scipy.spatial import cKDTree

        tiles = np.floor(pts / TILE_M).astype(np.int64)
        flat = (tiles[:, 0] - tiles[:, 0].min()) * (int(np.ptp(tiles[:, 1])) + 1) + (tiles[:, 1] - tiles[:, 1].min())
        first, inverse, counts = np.unique(flat, return_index=True, return_inverse=True, return_counts=True)[1:]
        keys = tiles[first]
        k = min(NEIGHBOURS, S)
        _, near = cKDTree(self.points_m).query((keys + 0.5) * TILE_M, k=k)
        near = np.sort(np.asarray(near).reshape(len(keys), k), axis=1)  # (T, k) neighbourhoods in sample order
        order = np.argsort(inverse, kind="stable")
        width = int(counts.max())
        starts = np.r_[0, np.cumsum(counts)[:-1]]
        slot = np.arange(len(pts)) - np.repeat(starts, counts)  # position of each sorted point within its tile
        rows = np.repeat(order[starts][:, None], width, axis=1)  # padding repeats each tile's first point
        rows[inverse[order], slot] = order
        p = self.points_m[near]  # (T, k, 2)
        K = cov.of(_distance(p[:, :, None], p[:, None]))
        K += np.eye(k)[None] * (self.noise_db2[near] + _JITTER_DB2)[:, :, None]
        c = cov.of(_distance(p[:, :, None], pts[rows][:, None]))  # (T, k, width)
        weights = np.linalg.solve(K, c)  # (T, k, width): K⁻¹ c
        tile_mean = (weights * self.residual_db[near][:, :, None]).sum(axis=1)
        tile_var = cov.sill_db2 - (weights * c).sum(axis=1)
        mean[order] = tile_mean[inverse[order], slot]
        var[order] = tile_var[inverse[order], slot]
        return mean, np.maximum(var, 0.0)

    @cached_property
    def maps_db(self) -> tuple[np.ndarray, np.ndarray]:
        """(mean, σ) over every cell of the channel's grid, (n, n) each, indexed [row = y, column = x]; outside the
        workspace the trend and the sill."""
        pts, log_d, shadows = _grid_regressors(self.params)
        n = math.isqrt(len(pts))
        mean = self.fit.gamma0_db - self.fit.path_loss_exponent * log_d
        if self.fit.attenuation_db:
            mean = mean - (shadows * np.asarray(self.fit.attenuation_db)).sum(axis=1)
        var = np.full(len(pts), self.covariance.sill_db2)
        inside = np.hypot(pts[:, 0], pts[:, 1]) < self.params.workspace_radius_m  # cells outside are never used
        kriged, kriged_var = self._krige(pts[inside])
        mean[inside] += kriged
        var[inside] = kriged_var
        return mean.reshape(n, n), np.sqrt(var).reshape(n, n)

    def safe_mask(self, threshold_db: float, confidence: float) -> np.ndarray:
        """Cells believed safe with confidence z: predicted mean − z σ > γ_t."""
        mean, sd = self.maps_db
        return mean - confidence * sd > threshold_db


def learn(params: ChannelParams, bank: SampleBank, max_samples: int) -> LearnedMap:
    """Fit the trend and the covariance to every sample in ``bank`` and keep at most ``max_samples`` aggregated
    residuals for kriging (module docstring)."""
    pts, snr, _ = bank.arrays()
    cells = np.ones(len(snr))  # one observation per cell (see the module docstring)
    fit = fit_path_loss(params, pts, snr, cells)
    resid = snr - trend_db(fit, params, pts)
    step = max(1, math.ceil(len(resid) / VARIOGRAM_POINTS))
    lags, semi, pairs = empirical_variogram(pts[::step], resid[::step])
    variance = float(np.mean(resid**2)) if len(resid) else 0.0
    cov = fit_variogram(lags, semi, pairs, variance, VARIOGRAM_MAX_LAG_M / VARIOGRAM_BINS, VARIOGRAM_MAX_LAG_M)
    kpts, kres, kn = coarsen(pts, resid, cells, params.map_resolution_m, max_samples)
    return LearnedMap(params, fit, cov, kpts, kres, kn)
