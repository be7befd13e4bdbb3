"""Communication noise (``channel.receiver = "noise"``): the keyed draw of the noise on a kept packet and how a
receiver that measured the packet's SNR weights what it got.

The receiver law is σ_c²(γ) = c / γ per axis (:class:`~commnav_swarm.model.channel.NoiseReceiver`). Noisy content
is the raw target measurement a robot sends the base (centralized; the channel proxy applies it,
:func:`commnav_swarm.roles.channel.received`): z_j arrives as z_j + n, n ~ N(0, σ_c² I). The base knows σ_c² from
the SNR it measured and fuses it with covariance R_j + σ_c² I (Eq. 4–5 with the channel's noise added to the
sensor's, the two being independent).

Every other packet — controls, beacons, and the local posteriors of the decentralized mode — is kept or lost by the
floor only, its content exact: it is state a real link protects with a checksum and drops when corrupted. (Noise on
a posterior's mean cannot be fused by the channel filter at all: the base adds the *difference* between successive
posteriors, so two independent draws on their means would enter as Y_j (n[k] − n[k−1]) against a small information
increment. A first attempt that did so raised fig8's RMSE from 0.04 m to 1.35 m.) The draw is keyed by (seed, the
directed link, step): the proxy process and the simulator corrupt the same packet identically.
"""

from __future__ import annotations

import numpy as np

from commnav_swarm.model.keyed_random import Purpose, normals


def displacement_m(seed: int, src: int, dst: int, step: int, variance_m2: float) -> np.ndarray:
    """σ_c·n, n ~ N(0, I): the noise on the packet from node ``src`` to ``dst`` at ``step`` (base = −1)."""
    return np.sqrt(variance_m2) * np.array(normals(seed, Purpose.COMM_NOISE, src, dst, step, 2))


def measurement_covariance_m2(R_m2: np.ndarray, variance_m2: float) -> np.ndarray:
    """R_j + σ_c² I: the covariance of a measurement that crossed a noisy link (R_j itself when σ_c² = 0)."""
    return R_m2 + variance_m2 * np.eye(2) if variance_m2 > 0.0 else R_m2
