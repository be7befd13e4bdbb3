"""Everything a run derives from its scenario, computed once per process: channel fields, SNR maps, the safe disc.

Every node builds its Environment from the same scenario and seed, and the construction is deterministic, so all
processes agree on the true channel, the believed map and the safe disc (q_0, r_c) without exchanging them.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from commnav_swarm import scenario as scenario_mod
from commnav_swarm.model.channel import ChannelModel, ChannelParams
from commnav_swarm.model.filter import InfoState
from commnav_swarm.model.navigation import NavParams, NavWorld
from commnav_swarm.model.sensing import SensingParams
from commnav_swarm.model.target import TargetMotion, scripted_position
from commnav_swarm.model.workspace import NoSafeDiscError, SafeDisc, safe_disc
from commnav_swarm.scenario import Scenario, ScenarioError

DISC_CLEARANCE_M = 0.5
"""Gap kept between the safe disc's edge and the robots, the target start and straddled obstacles."""


@dataclass(frozen=True)
class Environment:
    """The derived, validated model of one run (see the module docstring)."""

    scenario: Scenario
    channel: ChannelModel
    disc: SafeDisc

    @classmethod
    def build(cls, s: Scenario, disc: SafeDisc | None = None) -> Environment:
        """Derive the channel and the safe disc; raise ScenarioError if the robots or target are not safe.

        ``disc``: the disc :meth:`build` computed for this very scenario elsewhere (``commnav up`` hands it to its
        nodes through :func:`save_disc` / :func:`load_disc`), which saves each process the distance transform.
        """
        channel = ChannelModel(channel_params(s), s.seed)
        believed = channel.believed_map_db()
        threshold = s.channel.base_threshold_db
        safe = believed > threshold
        _require_safe_start(s, channel, believed, threshold)
        if disc is not None:
            env = cls(s, channel, disc)
            env._require_trajectory_in_disc()
            return env
        robots = np.array([r.position_m for r in s.robots])
        radii = np.array([r.radius_m for r in s.robots])
        # Prefer a disc that holds the whole sweet-spot ring around the target's start (the paper assumes the sweet
        # spot stays clear of obstacles and the boundary); fall back to holding the target start only.
        ring_m = s.sensing.sweet_spot_radius_m + float(radii.max())
        centers = np.vstack([robots, s.target.position_m])
        try:
            disc = safe_disc(
                channel.grid.points_m,
                channel.grid.resolution_m,
                safe,
                s.workspace.radius_m,
                np.array([o.center_m for o in s.obstacles]).reshape(-1, 2),
                np.array([o.radius_m for o in s.obstacles]),
                [(centers, np.append(radii, ring_m)), (centers, np.append(radii, 0.0))],
                DISC_CLEARANCE_M,
            )
        except NoSafeDiscError as exc:
            raise ScenarioError(str(exc)) from None
        env = cls(s, channel, disc)
        env._require_trajectory_in_disc()
        return env

    # --- parameters of the pure models ----------------------------------------------------------------------

    @cached_property
    def sensing(self) -> SensingParams:
        p = self.scenario.sensing
        return SensingParams(p.alpha, p.epsilon_m2, p.lambda_, p.sweet_spot_radius_m)

    @cached_property
    def navigation(self) -> NavParams:
        n = self.scenario.navigation
        return NavParams(
            n.kappa, n.a, n.collision_range_m, self.scenario.sensing.sweet_spot_radius_m, n.gain, n.max_step_m
        )

    @cached_property
    def nav_world(self) -> NavWorld:
        """The M' obstacles inside the safe disc and the disc itself (Eq. 12–13)."""
        inside = [self.scenario.obstacles[i] for i in self.disc.obstacles_inside]
        return NavWorld(
            np.array([o.center_m for o in inside], dtype=float).reshape(-1, 2),
            np.array([o.radius_m for o in inside], dtype=float),
            np.array(self.disc.center_m),
            self.disc.radius_m,
        )

    @cached_property
    def target_motion(self) -> TargetMotion:
        t = self.scenario.target
        tr = t.trajectory
        return TargetMotion(
            kind=tr.kind,
            start_m=t.position_m,
            A=np.array(t.A, dtype=float),
            Q_m2=np.array(t.Q_m2, dtype=float),
            dt_s=self.scenario.dt_s,
            center_m=tr.center_m,
            period_s=tr.period_s,
            waypoints_m=tr.waypoints_m,
            speed_m_s=tr.speed_m_s,
            loop=tr.loop,
        )

    @cached_property
    def prior(self) -> InfoState:
        """The common prior of every filter: N(prior position, prior_std² I)."""
        t = self.scenario.target
        mean = t.prior_position_m if t.prior_position_m is not None else t.position_m
        return InfoState.from_moments(np.array(mean, dtype=float), np.eye(2) * t.prior_std_m**2)

    @cached_property
    def robot_radii_m(self) -> np.ndarray:
        return np.array([r.radius_m for r in self.scenario.robots], dtype=float)

    @cached_property
    def robot_radii(self) -> tuple[float, ...]:
        """Robot radii as plain floats, for per-robot arithmetic."""
        return tuple(r.radius_m for r in self.scenario.robots)

    @cached_property
    def obstacle_discs(self) -> list[tuple[float, float, float]]:
        """(x, y, radius) of every obstacle, as plain floats."""
        return [(o.center_m[0], o.center_m[1], o.radius_m) for o in self.scenario.obstacles]

    @cached_property
    def obstacle_centers_m(self) -> np.ndarray:
        return np.array([o.center_m for o in self.scenario.obstacles], dtype=float).reshape(-1, 2)

    @cached_property
    def obstacle_radii_m(self) -> np.ndarray:
        return np.array([o.radius_m for o in self.scenario.obstacles], dtype=float)

    def _require_trajectory_in_disc(self) -> None:
        m = self.target_motion
        if m.kind == "model":
            return
        center = np.array(self.disc.center_m)
        for step in range(0, self.scenario.steps + 1, max(1, self.scenario.steps // 256)):
            x = scripted_position(m, step)
            if np.linalg.norm(x - center) >= self.disc.radius_m:
                raise ScenarioError(
                    f"target.trajectory leaves the safe disc (centre {self.disc.center_m}, radius "
                    f"{self.disc.radius_m:.1f} m) at step {step}, x = ({x[0]:.1f}, {x[1]:.1f}) m"
                )


def channel_params(s: Scenario) -> ChannelParams:
    c = s.channel
    return ChannelParams(
        base_m=s.base.position_m,
        workspace_radius_m=s.workspace.radius_m,
        gamma0_db=c.gamma0_db,
        robot_gamma0_db=c.robot_gamma0_db,
        path_loss_exponent=c.path_loss_exponent,
        reference_distance_m=c.reference_distance_m,
        obstacle_centers_m=tuple(o.center_m for o in s.obstacles),
        obstacle_radii_m=tuple(o.radius_m for o in s.obstacles),
        obstacle_attenuation_db=tuple(o.attenuation_db for o in s.obstacles),
        shadowing_sigma_db=c.shadowing_sigma_db,
        decorrelation_distance_m=c.decorrelation_distance_m,
        rician_k_base=c.rician_k_base,
        rician_k_robot=c.rician_k_robot,
        multipath=c.multipath,
        carrier_hz=c.carrier_hz,
        doppler_hz=c.doppler_hz,
        scatterers=c.scatterers,
        dt_s=s.dt_s,
        base_threshold_db=c.base_threshold_db,
        robot_threshold_db=c.robot_threshold_db,
        knowledge=c.knowledge,
        map_resolution_m=c.map_resolution_m,
    )


def _require_safe_start(s: Scenario, channel: ChannelModel, believed: np.ndarray, threshold: float) -> None:
    rows, cols = channel.grid.cell_index(np.array([s.target.position_m, *(r.position_m for r in s.robots)]))
    snr = believed[rows, cols]
    if not snr[0] > threshold:
        raise ScenarioError(
            f"target starts outside the safe region: believed SNR {snr[0]:.1f} dB at target.position_m is not above "
            f"channel.base_threshold_db = {threshold:g} dB"
        )
    for i, value in enumerate(snr[1:]):
        if not value > threshold:
            raise ScenarioError(
                f"robots[{i}] starts outside the safe region: believed SNR {value:.1f} dB is not above "
                f"channel.base_threshold_db = {threshold:g} dB"
            )
    if not math.isfinite(float(np.max(believed))):
        raise ScenarioError("channel: the SNR map is not finite; check gamma0_db and path_loss_exponent")


def scenario_digest(s: Scenario) -> str:
    return hashlib.sha256(scenario_mod.to_json(s)).hexdigest()


def save_disc(env: Environment, path: Path) -> None:
    """Write the safe disc of ``env`` for nodes of the same scenario (see :meth:`Environment.build`)."""
    path.write_text(json.dumps({"scenario_sha256": scenario_digest(env.scenario), "disc": env.disc.to_dict()}))


def load_disc(s: Scenario, path: Path | None) -> SafeDisc | None:
    """The disc saved for exactly this scenario, or None (no file, or written for another scenario)."""
    if path is None or not path.is_file():
        return None
    data = json.loads(path.read_text())
    return SafeDisc.from_dict(data["disc"]) if data.get("scenario_sha256") == scenario_digest(s) else None
