"""A user controller: slide onto the sweet-spot ring, spread out along it, steer around other bodies, and never step
where the base's believed SNR falls below its threshold plus a margin (``snr_margin_db`` in [controller_params])."""

import numpy as np


def away(frm, centres, gaps_m, reach_m=3.0):
    """Unit vectors away from bodies whose surface is ``gaps_m`` away, weighted (reach/gap − 1) inside ``reach_m``."""
    rel = frm - centres
    dist = np.maximum(np.linalg.norm(rel, axis=1, keepdims=True), 1e-9)
    weight = np.clip(reach_m / np.maximum(gaps_m, 1e-3) - 1.0, 0.0, None)[:, None]
    return (rel / dist * weight).sum(axis=0)


class RingKeeper:
    def controls(self, obs):
        margin_db = float(obs.params.get("snr_margin_db", 3.0))
        x, q, r = obs.target_estimate_m, obs.positions_m, obs.radii_m
        steps = []
        for j in obs.controlled:
            rel = q[j] - x
            dist = max(float(np.linalg.norm(rel)), 1e-9)
            tangent = np.array([-rel[1], rel[0]]) / dist
            mates = [i for i in obs.known if i != j]
            centres = np.vstack([q[mates].reshape(-1, 2), obs.obstacle_centers_m])
            radii = np.concatenate([r[mates], obs.obstacle_radii_m]) + r[j]
            gaps = np.linalg.norm(centres - q[j], axis=1) - radii
            u = np.clip(obs.sweet_spot_radius_m - dist, -1.0, 1.0) * rel / dist  # onto the ring ...
            u = u + float(away(q[j], q[mates].reshape(-1, 2), gaps[: len(mates)], 12.0) @ tangent) * tangent  # spread
            u = u + away(q[j], centres, gaps)  # ... and around every body
            u = u * min(1.0, obs.max_step_m / max(float(np.linalg.norm(u)), 1e-9))
            if obs.believed_snr_db((q[j] + u)[None])[0] < obs.base_threshold_db + margin_db:
                u = np.zeros(2)  # that step would take the link out of its comfort zone
            steps.append(u)
        return np.array(steps)
