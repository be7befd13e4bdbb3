"""What a controller sees in one step (a frozen record, every quantity with its unit in its name) and what a
controller is (:class:`Controller`).

Centralized, the base builds one for the robots whose uplink arrived (N_b[k]) and asks for all their steps at once;
decentralized, each robot builds one for itself from its own position and the beacons it heard (N_j[k]).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Literal, Protocol

import numpy as np


@dataclass(frozen=True)
class Observation:
    """One step's view of the caller (the base, or one robot).

    Arrays are read-only NumPy arrays; robot j's row is ``positions_m[j]`` (NaN where the caller does not know where
    robot j is).
    """

    step: int
    """k, the index of this step."""
    dt_s: float
    """The step period."""
    mode: Literal["centralized", "decentralized"]
    """Whether the base plans for every robot or each robot for itself."""
    controlled: tuple[int, ...]
    """The robots to return a step for, in this order."""
    known: tuple[int, ...]
    """The robots whose position the caller knows this step (controlled ones included)."""
    connected: tuple[int, ...]
    """Centralized: N_b[k] (uplinks that arrived); decentralized: N_j[k] (beacons heard)."""
    positions_m: np.ndarray
    """(N, 2) q_j[k]."""
    radii_m: np.ndarray
    """(N,) r_j."""
    target_estimate_m: np.ndarray
    """(2,) x̂[k|k] of the caller."""
    target_covariance_m2: np.ndarray
    """(2, 2) the error covariance of that estimate."""
    sweet_spot_radius_m: float
    """r_s of the sensing model (Eq. 8)."""
    max_step_m: float
    """The longest step a robot takes (longer ones are shortened)."""
    base_m: np.ndarray
    """(2,) q_b."""
    safe_disc_center_m: np.ndarray
    """(2,) q_0 of the believed safe region's disc (Eq. 11–13)."""
    safe_disc_radius_m: float
    """r_c, the safe disc's radius."""
    safe_disc_obstacles: tuple[int, ...]
    """The M' obstacles wholly inside the safe disc (Eq. 12), by index."""
    workspace_radius_m: float
    """R, the workspace's radius."""
    obstacle_centers_m: np.ndarray
    """(M, 2) the centres of every obstacle."""
    obstacle_radii_m: np.ndarray
    """(M,) their radii."""
    base_threshold_db: float
    """γ_t: a base link below it loses the packet."""
    believed_snr_db: Callable[[np.ndarray], np.ndarray]
    """(P, 2) positions → (P,) believed base-link SNR [dB]."""
    params: Mapping[str, Any]
    """The scenario's ``[navigation]`` table overlaid with ``[controller_params]``."""

    def __post_init__(self) -> None:
        for name in ("positions_m", "radii_m", "target_estimate_m", "target_covariance_m2", "base_m",
                     "safe_disc_center_m", "obstacle_centers_m", "obstacle_radii_m"):  # fmt: skip
            value = getattr(self, name)
            if isinstance(value, np.ndarray) and value.flags.writeable:
                value.flags.writeable = False


class Controller(Protocol):
    """What a controller is: ``controls(obs)`` → the displacement of each controlled robot this step, an array
    (len(obs.controlled), 2) [m] (:mod:`commnav_swarm.control.registry` loads one)."""

    def controls(self, obs: Observation) -> np.ndarray: ...
