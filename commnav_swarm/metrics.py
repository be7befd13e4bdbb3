"""The figures a run is judged by, defined once: every summary, per-step metric, progress bar, report and paper
claim calls these.

Definitions (k = 0 … K−1 are the steps of a run, q_j[k] robot j's position when step k begins, x[k] the true
target then; q_j[k+1] is where step k's move took the robot):

* **sweet-spot error** of robot j after step k: e_j[k] = | ‖q_j[k+1] − x[k]‖ − r_s | — where the robot stands after
  acting on step k, against the target it was tracking in step k. The "final" error is e_j[K−1].
* **time-averaged sweet-spot error**: the mean of e_j[k] over the live robots and the second half of the run
  (k ≥ K/2), after the transient of the approach.
* **convergence step**: the first k from which every live robot keeps e_j[k] < ``CONVERGENCE_SHARE`` × r_s to the
  end of the run; None if that never happens — also when no robot is known at the end (a lost swarm has not
  converged: a step without a live robot never counts as converged).
* **estimation RMSE**: of the base's estimate x̂[k|k] against x[k] over the second half of the run.
* **connected fraction** of robot j: the share of all K steps in which its uplink reached the base (a lost robot's
  steps after its loss count as not connected); over its live steps only: ``connected_fraction_alive``.
* **map RMSE** [dB]: the root-mean-square difference between the map the base plans with and the true SNR map
  (path loss, shadowing and the multipath at the cell centres) over the cells inside the workspace;
  ``map_rmse_db_start`` for the map of step 0, ``map_rmse_db`` for the last one (the same unless the map is learned).
* **body clearance** (``min_clearance_m``): the smallest gap over the run between a robot's body and another
  robot's, an obstacle or the workspace boundary (negative: the bodies overlap or a robot crosses the boundary — a
  collision). The safe disc is not a body and does not count here.
* **disc margin** (``min_disc_margin_m``): the smallest gap over the run between a robot's body and the edge of the
  safe disc, inside it (negative: the robot's body left the disc, which a controller that ignores the
  communication constraint may do without touching anything).
* **uplink margin** [dB] of robot j at step k: m_j[k] = γ̄_b(q_j[k]) − γ_t, the mean SNR of the TRUE channel at
  the position the robot sends its uplink from (Eq. 10: path loss, obstacle losses and the shadowing field, no
  multipath) above the base threshold γ_t (``channel.base_threshold_db``). Summarised per robot by its median and
  5th percentile (linear interpolation) over the second half of the run (k ≥ K/2) and the steps it was alive.
  Under a fading channel it is what sets the loss: for a still robot under Rayleigh fading
  P(loss) = 1 − exp(−10^(−m/10)) (README: "Link margin").
* **late fraction** (real-time clock only): the share of the envelopes with a step deadline that arrived after it.
* **missed uplinks** of robot j: the steps it was in the world's roster but sent the base no uplink the channel
  could decide on (under the real-time clock: its outbox was late or missing); 0 under lockstep. Such a step
  counts as not connected, though no packet was dropped.
* **uplinks** (``uplinks``): every robot-step in the roster owes the base one uplink, which the channel delivered,
  dropped (the channel's loss) or never decided on (a missed uplink: the emulator's loss, a node was late);
  ``missed_fraction`` = missed / due. With ``late_fraction`` it is the emulator's lateness: ``commnav up`` warns
  when either exceeds ``LATE_WARNING_SHARE``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

CONVERGENCE_SHARE = 0.05
"""A robot has converged when it stays within 5 % of r_s of the sweet-spot ring (0.5 m in the presets)."""


def sweet_spot_errors_m(after_m: np.ndarray, target_m: np.ndarray, sweet_spot_radius_m: float) -> np.ndarray:
    """e_j[k] = | ‖q_j[k+1] − x[k]‖ − r_s |: ``after_m`` (K, N, 2) positions after each step's move, ``target_m``
    (K, 2); NaN where a robot's position is unknown (lost)."""
    rel = np.asarray(after_m, dtype=float) - np.asarray(target_m, dtype=float)[:, None, :]
    return np.abs(np.sqrt((rel * rel).sum(axis=-1)) - sweet_spot_radius_m)


def step_sweet_spot_errors_m(
    after_m: list[tuple[float, float]] | tuple[tuple[float, float], ...],
    target_m: tuple[float, float],
    sweet_spot_radius_m: float,
) -> list[float]:
    """e_j[k] of one step (the live views see one step at a time), as plain floats."""
    if not after_m:
        return []
    after = np.asarray(after_m, dtype=float)[None]
    return sweet_spot_errors_m(after, np.asarray([target_m], dtype=float), sweet_spot_radius_m)[0].tolist()


def convergence_step(errors_m: np.ndarray, sweet_spot_radius_m: float) -> int | None:
    """The first step k from which every known e_j[k'] (k' ≥ k) is below ``CONVERGENCE_SHARE`` × r_s; None if
    none is. A step at which no robot is known (NaN: lost) is not converged, so a run whose robots were all lost
    by its end never converged (not "converged at step 0")."""
    errors = np.asarray(errors_m, dtype=float)
    known = ~np.isnan(errors)
    within = np.where(known, errors < CONVERGENCE_SHARE * sweet_spot_radius_m, True).all(axis=1)
    ok = within & known.any(axis=1)
    if not ok.size or not ok[-1]:
        return None
    bad = np.flatnonzero(~ok)
    return int(bad[-1] + 1) if bad.size else 0


def time_averaged_error_m(errors_m: np.ndarray) -> float | None:
    """Mean of the known e_j[k] over the second half of the run (k ≥ K/2); None for an empty run."""
    errors = np.asarray(errors_m, dtype=float)
    half = errors[errors.shape[0] // 2 :]
    return float(np.nanmean(half)) if half.size and not np.isnan(half).all() else None


def estimation_rmse_m(estimate_m: np.ndarray, target_m: np.ndarray) -> float | None:
    """RMSE of the base's estimate x̂[k|k] against x[k] over the second half of the run (the tracking phase)."""
    K = len(target_m)
    err = np.linalg.norm(np.asarray(estimate_m)[K // 2 :] - np.asarray(target_m)[K // 2 :], axis=1)
    return float(np.sqrt(np.nanmean(err**2))) if err.size and not np.isnan(err).all() else None


def connected_fractions(connected: np.ndarray, alive: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(over all K steps, over each robot's live steps — NaN if it was never alive) from (K, N) booleans."""
    connected = np.asarray(connected, dtype=bool)
    K = connected.shape[0]
    hits = connected.sum(axis=0)
    live = np.asarray(alive, dtype=bool).sum(axis=0)
    whole = hits / max(K, 1)
    alive_only = np.where(live > 0, hits / np.maximum(live, 1), np.nan)
    return whole, alive_only


def map_rmse_db(believed_db: np.ndarray, true_db: np.ndarray, cells: np.ndarray) -> float:
    """RMSE [dB] of a believed map against the true map over the boolean mask ``cells`` (the workspace)."""
    diff = (np.asarray(believed_db, dtype=float) - np.asarray(true_db, dtype=float))[cells]
    return float(np.sqrt(np.mean(diff * diff)))


def min_clearance_m(
    positions_m: np.ndarray,
    radii_m: np.ndarray,
    obstacle_centers_m: np.ndarray,
    obstacle_radii_m: np.ndarray,
    workspace_radius_m: float,
) -> float | None:
    """Body clearance: the smallest gap over every state of ``positions_m`` (T, N, 2; NaN rows = unknown) between
    a robot's body and another robot's, an obstacle or the workspace boundary (a circle of radius
    ``workspace_radius_m`` about the origin) [m]; None if no position is known. Negative means a collision."""
    q = np.asarray(positions_m, dtype=float)
    r = np.asarray(radii_m, dtype=float)
    gaps = [workspace_radius_m - np.linalg.norm(q, axis=-1) - r]
    n = q.shape[1]
    if n > 1:
        i, j = np.triu_indices(n, 1)
        gaps.append(np.linalg.norm(q[:, i] - q[:, j], axis=-1) - r[i] - r[j])
    oc = np.asarray(obstacle_centers_m, dtype=float).reshape(-1, 2)
    if len(oc):
        d = np.linalg.norm(q[:, :, None, :] - oc[None, None, :, :], axis=-1)
        gaps.append(d - r[None, :, None] - np.asarray(obstacle_radii_m, dtype=float)[None, None, :])
    flat = np.concatenate([g.ravel() for g in gaps])
    flat = flat[~np.isnan(flat)]
    return float(flat.min()) if flat.size else None


def min_disc_margin_m(
    positions_m: np.ndarray, radii_m: np.ndarray, disc_center_m: tuple[float, float], disc_radius_m: float
) -> float | None:
    """Disc margin: the smallest r_c − ‖q_j − q_0‖ − ρ_j over every known state of ``positions_m`` (T, N, 2) [m],
    the gap between a robot's body and the safe disc's edge (negative: outside the disc); None if no position is
    known."""
    q = np.asarray(positions_m, dtype=float)
    gap = disc_radius_m - np.linalg.norm(q - np.asarray(disc_center_m, dtype=float), axis=-1) - np.asarray(radii_m)
    gap = gap[~np.isnan(gap)]
    return float(gap.min()) if gap.size else None


MARGIN_PERCENTILE = 5.0
"""The low percentile of the uplink margin the summary reports beside its median (``p5``)."""


def uplink_margin_db(mean_snr_db: np.ndarray, threshold_db: float) -> dict[str, list[float | None]]:
    """Per robot, the median and the :data:`MARGIN_PERCENTILE`-th percentile of γ̄_b(q_j[k]) − γ_t over the second
    half of the run (k ≥ K/2): ``mean_snr_db`` (K, N) holds the mean SNR at each robot's position at each step,
    NaN where the robot was not alive. ``{"median": [...], "p5": [...]}``, one entry per robot (None for a robot
    never alive in the second half)."""
    snr = np.asarray(mean_snr_db, dtype=float)
    half = snr[snr.shape[0] // 2 :] - threshold_db
    out: dict[str, list[float | None]] = {"median": [], "p5": []}
    for j in range(half.shape[1]):
        known = half[:, j][~np.isnan(half[:, j])]
        out["median"].append(float(np.median(known)) if known.size else None)
        out["p5"].append(float(np.percentile(known, MARGIN_PERCENTILE)) if known.size else None)
    return out


CONSIDERABLE_LOSS = 0.05
"""A "considerable" loss of connectivity (Fig. 6's word), as a share of the time or of the packets."""


def operating_point(margin_median_db: list[float | None]) -> dict[str, Any]:
    """Which regime the run is in: ``margin_db``, the median over the robots of their settled margins
    (:func:`uplink_margin_db`'s medians); ``rayleigh_loss``, the share of packets a still robot at that margin loses
    under Rayleigh fading (K = 0, the worst case Figs. 6 and 9 sweep); ``regime`` "constrained" where that loss is
    :data:`CONSIDERABLE_LOSS` or more (margin ≲ 12.9 dB: there the communication constraint binds and fading
    costs connectivity), else "wide". It is a property of where the robots settle, not of the run's own multipath
    model, so a run without fading and its faded sibling share a regime. None where no robot was alive."""
    known = [m for m in margin_median_db if m is not None]
    if not known:
        return {"margin_db": None, "rayleigh_loss": None, "regime": None}
    margin = float(np.median(known))
    loss = float(still_robot_loss_probability(margin, 0.0))
    return {
        "margin_db": margin,
        "rayleigh_loss": loss,
        "regime": "constrained" if loss >= CONSIDERABLE_LOSS else "wide",
    }


def still_robot_loss_probability(margin_db: np.ndarray | float, k_factor: float) -> np.ndarray:
    """P(γ ≤ γ_t) for a robot whose mean SNR is ``margin_db`` above γ_t under Rician fading of K-factor
    ``k_factor`` normalised to E[g] = 1 (Eq. 9): 2(K+1)·g is non-central χ² with 2 degrees of freedom and
    non-centrality 2K, so P = F(2(K+1)·10^(−m/10)). K = 0 (Rayleigh): 1 − exp(−10^(−m/10)).

    The loss per packet under ``per_packet`` multipath; under a static field (``static_field``, or
    ``sum_of_sinusoids`` without Doppler) the share of places where a robot standing still is cut off."""
    x = 2.0 * (k_factor + 1.0) * 10.0 ** (-np.asarray(margin_db, dtype=float) / 10.0)
    if k_factor <= 0.0:
        return -np.expm1(-x / 2.0)
    from scipy.stats import ncx2  # only for K > 0 (the documentation's table and its callers): it costs ~25 MB

    return ncx2.cdf(x, 2, 2.0 * k_factor)


def late_fraction(late: int, envelopes: int) -> float | None:
    """Real-time runs: the share of the envelopes with a step deadline (outboxes to the channel proxy, inboxes from
    it, reports to the world) that arrived after it; None when there were none. A late envelope is not used in its
    step (its packets count as lost there), so this is the clock's share of the losses beside the channel's."""
    return late / envelopes if envelopes else None


def missed_uplinks(alive: np.ndarray, sent: np.ndarray) -> np.ndarray:
    """Per robot: the steps it was alive (K, N booleans) without an uplink decision (``sent``, K × N)."""
    return (np.asarray(alive, dtype=bool) & ~np.asarray(sent, dtype=bool)).sum(axis=0)


def uplink_fates(alive: np.ndarray, sent: np.ndarray, delivered: np.ndarray) -> dict[str, Any]:
    """Where the uplinks due went (K × N booleans each: in the roster, decided on by the channel, delivered): the
    counts ``due = delivered + dropped + missed`` and ``missed_fraction`` = missed / due (None when none was due).
    Only the steps a robot was alive count: a decision for a robot outside the roster owes nothing."""
    live = np.asarray(alive, dtype=bool)
    decided = live & np.asarray(sent, dtype=bool)
    reached = decided & np.asarray(delivered, dtype=bool)
    due, missed = int(live.sum()), int((live & ~decided).sum())
    return {
        "due": due,
        "delivered": int(reached.sum()),
        "dropped": int((decided & ~reached).sum()),
        "missed": missed,
        "missed_fraction": missed / due if due else None,
    }


LATE_WARNING_SHARE = 0.01
"""``commnav up`` warns when the emulator's lateness (:func:`emulator_lateness`) exceeds this share."""


def emulator_lateness(late_fraction: float | None, missed_fraction: float | None) -> float | None:
    """Real-time runs: the emulator's own share of the losses — the larger of the envelopes that came after their
    deadline and the uplinks a late node never put before the channel (the two overlap: an outbox past the proxy's
    deadline is both; a robot that skipped a step sent nothing, so only the second sees it). None under lockstep
    (no late fraction), whose runs have no deadlines to miss."""
    if late_fraction is None:
        return None
    return max(late_fraction, missed_fraction or 0.0)
