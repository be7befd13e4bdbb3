"""A node's belief about its links to the base as a value: the SNR map it plans with and the safe disc derived from
it (:class:`Belief`), and the map message a fitted map travels in (:func:`map_message`).

Below :mod:`commnav_swarm.environment`, which builds the belief every node starts with (:attr:`Environment.belief
<commnav_swarm.environment.Environment.belief>`), and below :mod:`commnav_swarm.belief`, where the base learns a new
one during the run and a node adopts it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from commnav_swarm.model.learning import LearnedMap
from commnav_swarm.model.workspace import SafeDisc
from commnav_swarm.protocol.keys import BASE
from commnav_swarm.protocol.messages import MapEstimate


@dataclass(frozen=True)
class Belief:
    """One node's map and safe disc; ``version`` counts the base's refits (0: the map of the start)."""

    version: int
    disc: SafeDisc
    snr_db: Callable[[np.ndarray], np.ndarray]  # (P, 2) → (P,) believed base-link SNR [dB], bilinear in the map
    learned: LearnedMap | None = None
    message: MapEstimate | None = None  # learned: the message this belief was built from


def bilinear(axis_m: np.ndarray, map_db: Callable[[], np.ndarray]) -> Callable[[np.ndarray], np.ndarray]:
    """A map interpolated bilinearly between cell centres (held constant beyond the outer centres), built on first
    use: most controllers never ask (``paper-nf`` plans with the disc alone)."""
    held: list = []

    def snr_db(points_m: np.ndarray) -> np.ndarray:
        if not held:
            from scipy.interpolate import RegularGridInterpolator

            held.append(
                RegularGridInterpolator(
                    (axis_m, axis_m), map_db(), method="linear", bounds_error=False, fill_value=None
                )
            )
        pts = np.atleast_2d(np.asarray(points_m, dtype=float))
        return held[0](np.clip(pts[:, ::-1], axis_m[0], axis_m[-1]))  # the map is indexed [y, x]

    return snr_db


def map_message(step: int, version: int, model: LearnedMap, disc: SafeDisc, seen: int) -> MapEstimate:
    """The map message of a fitted model and its disc (on the ``map`` key: no addressee)."""
    return MapEstimate(
        step=step,
        sender=BASE,
        version=version,
        gamma0_db=model.fit.gamma0_db,
        path_loss_exponent=model.fit.path_loss_exponent,
        attenuation_db=model.fit.attenuation_db,
        sill_db2=model.covariance.sill_db2,
        decorrelation_m=model.covariance.decorrelation_m,
        nugget_db2=model.covariance.nugget_db2,
        samples_m=tuple((float(x), float(y)) for x, y in model.points_m),
        residual_db=tuple(float(r) for r in model.residual_db),
        counts=tuple(float(n) for n in model.counts),
        disc_center_m=disc.center_m,
        disc_radius_m=disc.radius_m,
        disc_obstacles=disc.obstacles_inside,
        samples_seen=seen,
    )
