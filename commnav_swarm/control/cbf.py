"""``cbf-connectivity``: a nominal go-to-the-sweet-spot step made minimally safe by a small QP with discrete-time
control-barrier constraints (beyond the paper; a common alternative to navigation functions).

Nominal step: u_nom = −μ₀ ∇J with the paper's J (Eq. 14: the sweet-spot term and the pairwise g_ij), saturated.
The step u (all controlled robots at once) minimises ‖u − u_nom‖² subject to, for every barrier h ≥ 0 of the
current configuration, the linearised discrete-time condition h(q + u) ≥ (1 − α) h(q), i.e. ∇h·u ≥ −α h(q):

* connectivity: h = believed SNR(q_j) − γ_t − margin (bilinear in the believed map, gradient by central
  differences of one map cell);
* collisions with every robot the caller knows: h = ‖q_i − q_j‖² − (r_i + r_j + m)²;
* obstacles: h = ‖q_i − c‖² − (r_i + r_o + m)², and the workspace edge: h = (R − r_i − m)² − ‖q_i‖²;
* |u_x|, |u_y| ≤ the maximum step.

Solved with scipy's SLSQP (deterministic for the same inputs); if it fails the robots stand still, which keeps
every barrier as it is. The connectivity barrier replaces the safe disc, so the shield guards only the workspace.

Parameters (``[controller_params]``, defaults in brackets): ``cbf_rate`` α [0.5], ``snr_margin_db`` [3.0],
``clearance_m`` m [0.3], ``gain`` μ₀ [from ``[navigation]``].
"""

from __future__ import annotations

import numpy as np

from commnav_swarm.control.navigation_functions import nav_params
from commnav_swarm.control.observation import Observation
from commnav_swarm.model import navigation as nav


class CbfConnectivity:
    boundary = "workspace"

    def controls(self, obs: Observation) -> np.ndarray:
        from scipy.optimize import minimize  # only where this controller runs

        p = obs.params
        alpha = float(p.get("cbf_rate", 0.5))
        margin_db = float(p.get("snr_margin_db", 3.0))
        gap_m = float(p.get("clearance_m", 0.3))
        params = nav_params(obs)
        controlled = np.asarray(obs.controlled, dtype=np.intp)
        known = np.asarray(obs.known, dtype=np.intp)
        q = np.array(obs.positions_m)
        r = obs.radii_m
        n = len(controlled)
        pairs = nav.all_pairs(controlled) if obs.mode == "centralized" else np.zeros((0, 2), dtype=np.intp)
        world = nav.NavWorld(np.zeros((0, 2)), np.zeros(0), np.zeros(2), 1e9)  # J alone: no barrier factors
        t = nav.terms(q, r, obs.target_estimate_m, controlled, pairs, params, world)
        nominal = nav.saturate(-params.gain * t.grad_J[controlled], obs.max_step_m).ravel()

        rows: list[np.ndarray] = []  # A u ≥ b, u = (u_0x, u_0y, u_1x, ...)
        bounds: list[float] = []

        def add(row: int, grad: np.ndarray, h: float, other: int | None = None, other_grad: np.ndarray | None = None):
            a = np.zeros(2 * n)
            a[2 * row : 2 * row + 2] = grad
            if other is not None and other_grad is not None:
                a[2 * other : 2 * other + 2] = other_grad
            rows.append(a)
            bounds.append(-alpha * h)

        step = 0.5  # one map cell: the believed map is piecewise bilinear between cell centres
        for row, i in enumerate(controlled):
            qi = q[i]
            probes = qi + np.array([[0.0, 0.0], [step, 0.0], [-step, 0.0], [0.0, step], [0.0, -step]])
            snr = obs.believed_snr_db(probes)
            grad = np.array([snr[1] - snr[2], snr[3] - snr[4]]) / (2 * step)
            add(row, grad, float(snr[0] - obs.base_threshold_db - margin_db))
            for c, ro in zip(obs.obstacle_centers_m, obs.obstacle_radii_m, strict=True):
                rel = qi - c
                add(row, 2 * rel, float(rel @ rel - (r[i] + ro + gap_m) ** 2))
            add(row, -2 * qi, float((obs.workspace_radius_m - r[i] - gap_m) ** 2 - qi @ qi))
            for j in known:
                if j == i or (j in controlled and int(np.flatnonzero(controlled == j)[0]) < row):
                    continue  # each controlled pair once
                rel = qi - q[j]
                h = float(rel @ rel - (r[i] + r[j] + gap_m) ** 2)
                other = int(np.flatnonzero(controlled == j)[0]) if j in controlled else None
                add(row, 2 * rel, h, other, -2 * rel if other is not None else None)
        A, b = np.array(rows), np.array(bounds)
        result = minimize(
            lambda u: float((u - nominal) @ (u - nominal)),
            x0=np.zeros(2 * n),
            jac=lambda u: 2 * (u - nominal),
            constraints=[{"type": "ineq", "fun": lambda u: A @ u - b, "jac": lambda _u: A}],
            bounds=[(-obs.max_step_m, obs.max_step_m)] * (2 * n),
            method="SLSQP",
            options={"maxiter": 100, "ftol": 1e-10},
        )
        if not result.success or not np.all(A @ result.x - b >= -1e-7):
            return np.zeros((n, 2))
        return result.x.reshape(n, 2)
